"""``inprocess``: a python-can bus between parties of one process, delivered in the sender's thread.

    can.Bus(interface="inprocess", channel="stewart-hil-sim-1")

Every bus opened on the same ``channel`` in this process sees every frame the others send (not
its own, unless ``receive_own_messages``), in send order, as python-can's ``virtual`` bus does. Two
things differ, and they are why this interface exists (docs/runtime.md, "Lockstep"):

- **No copy per receiver.** The receiver gets the sender's :class:`can.Message` object itself
  (``virtual`` deep-copies it for every receiver: about 8 us a frame). The bus sets its
  ``timestamp`` (``time.time()``) and ``channel`` on send. The contract: **a sender never
  changes a Message after passing it to** ``send()`` (build a new one per frame: about 1 us).
- **Delivery in the sender's thread.** A receiver may install a handler,
  :meth:`InProcessBus.set_handler`: a callable with no argument, called in the sending thread once
  frames are queued for it and before ``send()`` returns; it drains its bus with ``recv(0)``
  (through any wrapper it holds, e.g. a fault injector). So when a master's SYNC ``send()``
  returns, an in-process rig that installed a handler has handled the SYNC and queued every TPDO it answered
  with: nothing waits on a clock, a poll slice or a thread hand-over, and a frame that did not come
  is known to be missing at once. :attr:`InProcessBus.synchronous` tells a sender whether that
  holds (every other party of the channel has a handler).

Frames are delivered in order and one at a time: a handler is never re-entered, and frames sent
from inside a handler (the rig's TPDOs) are queued and handled after it returns, by the same
dispatch loop, so a party sees frames strictly in send order, as on a bus. When another thread is
dispatching, a sender without a handler of its own waits until that dispatch (which handles its
frame too) is done, so ``synchronous`` holds across threads as well (a party with a handler,
such as a rig's timer thread, never waits: it may hold what its own handler needs). A bus
without a handler is read with ``recv`` (blocking with a timeout, no busy wait), like any
python-can bus.

It is not a CAN bus either: no arbitration, no bit timing, no error frames, unbounded queues.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any, Callable

from can import BusABC, CanInitializationError, CanOperationError, Message
from can.typechecking import CanFilters

INTERFACE = "inprocess"
_time = time.time
_get_ident = threading.get_ident

Handler = Callable[[], None]


class _Hub:
    """One channel: its members, the dispatch state and the lock that guards both."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.lock = threading.Lock()
        self.idle = threading.Condition(self.lock)   # signalled when a dispatch ends
        self.members: list[InProcessBus] = []
        self.dispatcher: int | None = None           # thread id of the running dispatch loop
        self.waiters = 0                             # plain senders waiting for it to end
        #: the members that have a handler (rebuilt with every change of membership/handler)
        self.handled: tuple[InProcessBus, ...] = ()

    def refresh(self) -> None:
        """Recompute each member's peers and the handled members (called with the lock)."""
        for m in self.members:
            m._peers = tuple(p for p in self.members if p is not m)
        self.handled = tuple(m for m in self.members if m._handler is not None)


_hubs: dict[str, _Hub] = {}
_hubs_lock = threading.Lock()


def _hub(name: str) -> _Hub:
    with _hubs_lock:
        hub = _hubs.get(name)
        if hub is None:
            hub = _hubs[name] = _Hub(name)
        return hub


def _leave(hub: _Hub, bus: "InProcessBus") -> None:
    with _hubs_lock, hub.lock:
        if bus in hub.members:
            hub.members.remove(bus)
            hub.refresh()
        if not hub.members and _hubs.get(hub.name) is hub:
            del _hubs[hub.name]


class InProcessBus(BusABC):
    """One party on an in-process channel (see the module)."""

    def __init__(self, channel: Any = "stewart-hil", can_filters: CanFilters | None = None, *,
                 receive_own_messages: bool = False, **kwargs: object) -> None:
        if channel is None or not str(channel).strip():
            raise CanInitializationError(f"{INTERFACE}: channel must be a non-empty name")
        self.channel = str(channel)
        self.channel_info = f"{INTERFACE} {self.channel}"
        self._own = bool(receive_own_messages)
        self._queue: collections.deque[Message] = collections.deque()
        self._handler: Handler | None = None
        self._peers: tuple[InProcessBus, ...] = ()
        self._holding = False
        self._burst = _Burst(self)
        self._waiting = 0
        self._closed = False
        hub = self._hub = _hub(self.channel)
        self._ready = threading.Condition(hub.lock)
        with hub.lock:
            hub.members.append(self)
            hub.refresh()
        #: frames sent through this bus
        self.stats = {"sent": 0}
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    # -- the in-process extras -------------------------------------------------------------

    def set_handler(self, handler: Handler | None) -> bool:
        """Handle this bus's frames in the sender's thread: ``handler()`` is called once frames
        are queued for this bus (it reads them with ``recv(0)``), before the sender's ``send()``
        returns. ``None`` removes it (back to plain ``recv``). Returns True: in-process delivery
        is in effect (a wrapper that cannot pass frames on at once returns False instead)."""
        with self._hub.lock:
            self._handler = handler
            self._hub.refresh()
        return True

    def burst(self) -> "_Burst":
        """A context manager: frames this bus sends inside the block are queued and handed to
        the handlers together when it ends (one handler call for a cycle's RPDOs instead of one
        per frame); ``send()`` returns before they are handled, the block's end after."""
        return self._burst

    def _end_burst(self) -> None:
        hub = self._hub
        with hub.lock:
            if not any(m._queue for m in hub.handled) or self._join_dispatch(hub):
                return
        self._dispatch(hub)

    def _join_dispatch(self, hub: _Hub) -> bool:
        """With the hub's lock: when a dispatch loop runs, it delivers what this bus just
        queued too. Sent from inside a handler (this thread's loop), or by a party that has a
        handler itself (its own timer thread, which may hold locks its handler needs): return at
        once. A plain party (the master) waits until that loop is done, so that `synchronous`
        holds for it. True when a loop ran; otherwise this thread becomes the dispatcher (the
        caller runs :meth:`_dispatch`)."""
        d = hub.dispatcher
        if d is None:
            hub.dispatcher = _get_ident()
            return False
        if d != _get_ident() and self._handler is None:
            hub.waiters += 1
            try:
                while hub.dispatcher is not None:
                    hub.idle.wait()
            finally:
                hub.waiters -= 1
        return True

    @property
    def synchronous(self) -> bool:
        """True when every other party of the channel handles frames in the sender's thread:
        a ``send()`` then returns only after they have handled it (and queued their answers)."""
        with self._hub.lock:
            peers = [m for m in self._hub.members if m is not self]
            return bool(peers) and all(m._handler is not None for m in peers)

    # -- BusABC ----------------------------------------------------------------------------

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if self._closed:
            raise CanOperationError(f"{INTERFACE}: send on a bus that is shut down")
        hub = self._hub
        msg.timestamp = _time()
        msg.channel = self.channel
        with hub.lock:
            for m in self._peers:
                m._queue.append(msg)
                if m._waiting:
                    m._ready.notify()
            if self._own:
                self._echo(msg)
            self.stats["sent"] += 1
            if hub.dispatcher is None and (self._holding or not hub.handled):
                return                      # a burst, or nobody handles frames in this thread
            if self._join_dispatch(hub):
                return
        self._dispatch(hub)

    def _echo(self, msg: Message) -> None:
        """``receive_own_messages``: a copy marked as transmitted (is_rx False)."""
        self._queue.append(Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                   is_extended_id=msg.is_extended_id,
                                   is_remote_frame=msg.is_remote_frame,
                                   is_error_frame=msg.is_error_frame, channel=self.channel,
                                   dlc=msg.dlc, data=msg.data, is_fd=msg.is_fd, is_rx=False,
                                   check=False))
        if self._waiting:
            self._ready.notify()

    @staticmethod
    def _dispatch(hub: _Hub) -> None:
        """Call the handlers of the parties with queued frames until none has any (this thread
        owns the dispatch; handlers may send, which only queues)."""
        try:
            handled = hub.handled
            while True:
                ran = False
                for m in handled:
                    if m._queue:
                        h = m._handler
                        if h is not None:
                            h()
                            ran = True
                if not ran:
                    with hub.lock:
                        if not any(m._queue for m in hub.handled):
                            return
                    handled = hub.handled
        finally:
            with hub.lock:
                hub.dispatcher = None
                if hub.waiters:
                    hub.idle.notify_all()

    def recv(self, timeout: float | None = None) -> Message | None:
        """As :meth:`can.BusABC.recv`; a frame already queued (and no filter set) is returned
        without BusABC's timeout loop (the hot path of an in-process handler)."""
        q = self._queue
        if self._filters is None:
            if q:
                return q.popleft()
            if timeout is not None and timeout <= 0.0 and not self._closed:
                return None
        return super().recv(timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        q = self._queue
        if q:
            return q.popleft(), False
        if self._closed:
            raise CanOperationError(f"{INTERFACE}: recv on a bus that is shut down")
        if timeout is not None and timeout <= 0.0:
            return None, False
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._hub.lock:
            self._waiting += 1
            try:
                while not q:
                    if self._closed:
                        raise CanOperationError(f"{INTERFACE}: bus shut down while receiving")
                    if deadline is None:
                        self._ready.wait()
                    else:
                        rest = deadline - time.monotonic()
                        if rest <= 0.0:
                            return None, False
                        self._ready.wait(rest)
            finally:
                self._waiting -= 1
            return q.popleft(), False

    def shutdown(self) -> None:
        """Leave the channel (idempotent); a receiver blocked in another thread wakes up and gets
        :class:`can.CanOperationError`."""
        if self._is_shutdown:
            return
        super().shutdown()
        hub = self._hub
        with hub.lock:
            self._closed = True
            self._handler = None
            hub.refresh()
            self._ready.notify_all()
        _leave(hub, self)
        self._queue.clear()

    @staticmethod
    def _detect_available_configs() -> list[dict[str, Any]]:
        return []


class _Burst:
    """:meth:`InProcessBus.burst` (a plain class: reused every cycle, no generator)."""

    __slots__ = ("bus", "outer")

    def __init__(self, bus: InProcessBus) -> None:
        self.bus = bus
        self.outer = False

    def __enter__(self) -> None:
        self.outer = not self.bus._holding
        self.bus._holding = True

    def __exit__(self, *exc: object) -> None:
        if self.outer:
            self.bus._holding = False
            self.bus._end_burst()


def register_interface(name: str = INTERFACE) -> None:
    """Make ``can.Bus(interface="inprocess", ...)`` work in this process even when the package's
    ``can.interface`` entry point is not installed (a checkout not reinstalled)."""
    import can
    import can.interfaces
    import can.util

    can.interfaces.BACKENDS.setdefault(name, (__name__, "InProcessBus"))
    valid = frozenset(can.interfaces.BACKENDS)
    for mod in (can.interfaces, can.util, can):
        if name not in getattr(mod, "VALID_INTERFACES", frozenset()):
            mod.VALID_INTERFACES = valid  # type: ignore[attr-defined]


__all__ = ["INTERFACE", "InProcessBus", "register_interface"]
