"""``FaultyBus``: a python-can bus that wraps any other bus and injects faults into its traffic.

The wrapper sits between a CAN user (the master, or the rig's drives) and its bus and is a
:class:`can.BusABC` itself, so neither side can tell it is there until a fault fires. It works
the same on either side and over any interface; ``docs/faults.md`` gives the grammar and the
semantics of every fault kind. In short:

- **Cycle counter.** Every SYNC frame (COB-ID ``plan.sync_id``, 0x080 by default) that passes
  through the wrapper, sent or received, counts one cycle (``bus.cycle``), *before* any fault acts
  on it: a SYNC that a fault drops, or whose send bus-off refuses, still counts. Own echoes
  (``msg.is_rx`` false, with ``receive_own_messages``) do not count twice. ``at=N`` means "from
  the N-th SYNC on, that SYNC included": deterministic in lockstep. ``t=S`` is seconds on
  :func:`time.monotonic` since the wrapper was created.
- **Order on one frame:** bus-off, silent node, drop, corrupt, duplicate, delay.
- **Delays** hold frames and deliver them in order of due time (ties in arrival order). A frame
  delayed by ``syncs=N`` is released by the N-th SYNC after it, right after that SYNC. A frame
  delayed by ``ms`` is, on rx, returned by the first ``recv`` at or after its due time (a
  blocking ``recv`` wakes for it); on tx, sent by the first ``send``/``recv`` call on this
  wrapper at or after its due time (no timer thread: deterministic for a given call pattern).
- **Injections** (EMCY) and released frames follow the frame that triggered them.
- Every injected fault is appended to ``bus.events`` as a :class:`FaultEvent` ``(cycle, t, kind,
  cob_id, detail)`` and, with ``log_jsonl``, to a JSONL file.
- **Hooks** ``on_fault(kind, node, cycle, code)`` are called (outside the wrapper's lock) for
  ``emcy``, ``kill_rig`` and the start/end of ``silent`` (``silent_end``) and ``busoff``
  (``busoff_end``): a rig in the same process registers one to put a drive really into fault.

With no faults configured the wrapper only counts SYNCs and delegates (one comparison per frame).
"""

from __future__ import annotations

import heapq
import itertools
import json
import os
import random
import signal
import threading
import time
from collections import deque
from dataclasses import replace
from typing import IO, Any, Callable, Iterable, NamedTuple, Protocol

import can
from can import BusABC, BusState, CanInitializationError, CanOperationError, Message

from stewart_hil.cia402 import error_register_for
from stewart_hil.inject.spec import FaultPlan, FaultSpec, as_plan, node_cob_ids

TX = "tx"
RX = "rx"
_CHAIN_ORDER = ("silent", "drop", "corrupt", "dup", "delay")
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class FaultEvent(NamedTuple):
    """One injected fault: the cycle and monotonic time it acted, its kind, the COB-ID of the
    frame it acted on (``None`` for bus-wide events) and a short human-readable detail."""

    cycle: int
    t: float
    kind: str
    cob_id: int | None
    detail: str


class FaultHook(Protocol):
    """What a rig (or a campaign) registers with :meth:`FaultyBus.add_hook`.

    ``kind`` is ``"emcy"``, ``"kill_rig"``, ``"silent"``, ``"silent_end"``, ``"busoff"`` or
    ``"busoff_end"``; ``node`` the node id (``None`` for bus-wide kinds); ``cycle`` the wrapper's
    cycle counter; ``code`` the EMCY error code (``None`` otherwise). An exception from a hook
    propagates out of the ``send``/``recv`` call that fired it (the frame is not lost).
    """

    def __call__(self, kind: str, node: int | None, cycle: int, code: int | None) -> None: ...


def emcy_frame(node: int, code: int, reg: int | None = None, msef: bytes = bytes(5)) -> Message:
    """The CiA 301 EMCY frame node ``node`` sends: COB-ID 0x80 + node, 8 bytes: error code
    (UNSIGNED16, little-endian), error register (0x1001; derived from the code when ``None``),
    5 bytes manufacturer-specific error field."""
    if reg is None:
        reg = error_register_for(code)
    data = code.to_bytes(2, "little") + bytes([reg]) + bytes(msef).ljust(5, b"\0")[:5]
    return Message(arbitration_id=0x080 + node, data=data, is_extended_id=False,
                   timestamp=time.time())


def kill_process_hook(pid: int, sig: int = signal.SIGKILL) -> FaultHook:
    """A hook that sends ``sig`` to process ``pid`` when a ``kill_rig`` fault fires."""
    def hook(kind: str, node: int | None, cycle: int, code: int | None) -> None:
        if kind == "kill_rig":
            os.kill(pid, sig)
    return hook


def _clone(msg: Message, data: bytes | bytearray | None = None) -> Message:
    d = msg.data if data is None else data
    return Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                   is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                   is_error_frame=msg.is_error_frame, channel=msg.channel,
                   dlc=len(d) if data is not None else msg.dlc, data=bytearray(d), is_fd=msg.is_fd,
                   is_rx=msg.is_rx, bitrate_switch=msg.bitrate_switch,
                   error_state_indicator=msg.error_state_indicator, check=False)


class _Fault:
    """The runtime state of one :class:`FaultSpec` (its random streams, burst and trigger
    counts, id matcher and window)."""

    __slots__ = ("spec", "kind", "rngs", "burst_left", "triggers", "id_set", "id_ranges",
                 "dirs", "timed", "t_lo", "t_hi", "c_lo", "c_hi")

    def __init__(self, spec: FaultSpec, index: int, seed: int, t0: float) -> None:
        self.spec = spec
        self.kind = spec.kind
        s = spec.seed if spec.seed is not None else seed
        # One stream per direction: tx and rx may run in different threads, and each stays
        # deterministic on its own. String seeds are hashed with SHA-512 (stable across runs).
        self.rngs = {d: random.Random(f"stewart-hil/{s}/{index}/{d}") for d in (TX, RX)}
        self.burst_left = {TX: 0, RX: 0}
        self.triggers = 0
        ranges = spec.ids
        if spec.kind == "silent":
            ranges = tuple((c, c) for n in spec.nodes for c in node_cob_ids(n))
        self.id_set: frozenset[int] | None = None
        self.id_ranges: tuple[tuple[int, int], ...] | None = None
        if ranges is not None:
            if sum(hi - lo + 1 for lo, hi in ranges) <= 8192:
                self.id_set = frozenset(i for lo, hi in ranges for i in range(lo, hi + 1))
            else:
                self.id_ranges = ranges
        self.dirs = (TX, RX) if spec.dir == "both" else (spec.dir,)
        self.timed = spec.uses_time
        self.t_lo = t0 + (spec.t or 0.0)
        self.t_hi = t0 + spec.t_until if spec.t_until is not None else float("inf")
        self.c_lo = spec.at or 0
        self.c_hi = spec.until if spec.until is not None else float("inf")

    def in_window(self, cycle: int, now: float) -> bool:
        if self.timed:
            return self.t_lo <= now < self.t_hi
        return self.c_lo <= cycle < self.c_hi

    def matches(self, arb_id: int) -> bool:
        if self.id_set is not None:
            return arb_id in self.id_set
        if self.id_ranges is not None:
            return any(lo <= arb_id <= hi for lo, hi in self.id_ranges)
        return True

    def draw(self, d: str) -> bool:
        """One trigger decision for a matching frame (counts against ``count``)."""
        s = self.spec
        if s.count is not None and self.triggers >= s.count:
            return False
        if s.rate >= 1.0 or (s.rate > 0.0 and self.rngs[d].random() < s.rate):
            self.triggers += 1
            return True
        return False


class FaultyBus(BusABC):
    """A :class:`can.BusABC` that passes every frame to and from ``inner``, injecting the faults
    of a :class:`~stewart_hil.inject.spec.FaultPlan`.

    :param channel: the inner bus's channel (when the wrapper opens it).
    :param inner: an already-open bus to wrap, or ``None`` to open
        ``can.Bus(interface=inner_interface, channel=channel, **inner_kwargs)``.
    :param faults: a compact spec string, a FaultPlan, FaultSpecs, a ``faults:`` mapping or a
        loaded Config (see :func:`~stewart_hil.inject.spec.as_plan`); ``None`` = no faults.
    :param seed: overrides the plan's seed.
    :param sync_id: overrides the plan's SYNC COB-ID (the cycle counter's frame).
    :param log_jsonl: overrides the plan's JSONL event file ("" = none); appended to.
    :param hooks: :class:`FaultHook` callables (also :meth:`add_hook`).
    :param close_inner: shut the inner bus down with the wrapper (default True).
    :param clock: the fault clock (``t=`` windows, ``ms`` delays, event times); monotonic
        seconds by default, a fake one in tests.
    """

    def __init__(self, channel: Any = None, can_filters: Any = None, *, inner: BusABC | None = None,
                 inner_interface: str | None = None, faults: Any = None, seed: int | None = None,
                 sync_id: int | str | None = None, log_jsonl: str | os.PathLike[str] | None = None,
                 hooks: Iterable[FaultHook] = (), close_inner: bool = True,
                 clock: Callable[[], float] = time.monotonic, **inner_kwargs: Any) -> None:
        plan = as_plan(faults, seed=seed)
        if sync_id is not None:
            sid = int(sync_id, 0) if isinstance(sync_id, str) else int(sync_id)
            if not 0 <= sid <= 0x7FF:
                raise CanInitializationError(f"faulty: sync_id 0x{sid:X} is not an 11-bit id")
            plan = replace(plan, sync_id=sid)
        if log_jsonl is not None:
            plan = replace(plan, log_jsonl=os.fspath(log_jsonl) or None)
        opened = False
        if inner is None:
            if not inner_interface:
                raise CanInitializationError(
                    "faulty: give inner_interface=NAME (the bus to wrap) or inner=BUS")
            if inner_interface == "faulty":
                raise CanInitializationError("faulty: inner_interface cannot be 'faulty' itself")
            inner = can.Bus(channel=channel, interface=inner_interface, **inner_kwargs)
            opened = True
        elif inner_interface is not None or inner_kwargs:
            extra = sorted(inner_kwargs) + (["inner_interface"] if inner_interface else [])
            raise CanInitializationError(
                f"faulty: {', '.join(extra)} given with an already-open inner bus")
        try:
            self._setup(inner, plan, list(hooks), close_inner, clock)
            super().__init__(channel=channel, can_filters=can_filters)
        except BaseException:
            if opened:
                inner.shutdown()
            raise

    def _setup(self, inner: BusABC, plan: FaultPlan, hooks: list[FaultHook],
               close_inner: bool, clock: Callable[[], float]) -> None:
        self._inner = inner
        self._close_inner = close_inner
        self.plan = plan
        self.channel_info = f"faulty over {inner.channel_info}"
        self._can_protocol = inner.protocol
        self._sync_id = plan.sync_id
        self._lock = threading.RLock()
        self._clock = clock
        self._t0 = clock()
        #: Number of SYNC frames seen so far (sent or received): the cycle counter.
        self.cycle = 0
        #: Every injected fault, in order.
        self.events: list[FaultEvent] = []
        self._hooks: list[FaultHook] = hooks
        self._passthrough = not plan.faults
        self._seq = itertools.count()
        self._ready: deque[Message] = deque()                       # rx: deliver next
        self._rx_heap: list[tuple[float, int, Message]] = []        # rx: delayed by ms
        self._tx_heap: list[tuple[float, int, Message]] = []        # tx: delayed by ms
        self._sync_held: dict[str, list[tuple[int, int, Message]]] = {TX: [], RX: []}
        self._inject_after: list[tuple[str, Message]] = []
        faults = [_Fault(f, i, plan.seed, self._t0) for i, f in enumerate(plan.faults)]
        self._busoffs = [f for f in faults if f.kind == "busoff"]
        self._chain: dict[str, list[_Fault]] = {
            d: sorted((f for f in faults if f.kind in _CHAIN_ORDER and d in f.dirs),
                      key=lambda f: _CHAIN_ORDER.index(f.kind)) for d in (TX, RX)}
        self._ctrig: list[tuple[int, int, Callable[[float, list[Any]], None]]] = []
        self._ttrig: list[tuple[float, int, Callable[[float, list[Any]], None]]] = []
        for f in faults:
            self._schedule(f)
        self._ctrig.sort(key=lambda x: x[:2])
        self._ttrig.sort(key=lambda x: x[:2])
        self._ci = self._ti = 0
        self._has_timed = bool(self._ttrig) or any(f.timed for f in self._busoffs)
        self._sync_safe = not any(f.timed or (f.kind == "delay" and f.spec.ms is not None)
                                  for f in faults)
        self._log_file: IO[str] | None = None
        if plan.log_jsonl:
            self._log_file = open(plan.log_jsonl, "a", buffering=1, encoding="utf-8")

    # ------------------------------------------------------------------------------------------
    # Public extras.

    @property
    def inner(self) -> BusABC:
        """The wrapped bus."""
        return self._inner

    def add_hook(self, hook: FaultHook) -> None:
        """Register ``hook(kind, node, cycle, code)`` (see :class:`FaultHook`)."""
        with self._lock:
            self._hooks.append(hook)

    def remove_hook(self, hook: FaultHook) -> None:
        with self._lock:
            self._hooks.remove(hook)

    @property
    def pending(self) -> int:
        """Frames held by the wrapper (delayed, duplicated or injected, not yet delivered)."""
        with self._lock:
            return (len(self._ready) + len(self._rx_heap) + len(self._tx_heap)
                    + len(self._sync_held[TX]) + len(self._sync_held[RX]))

    # -- the in-process transport's synchronous delivery (stewart_hil.transport.inproc) --------

    @property
    def synchronous(self) -> bool:
        """The inner bus's ``synchronous`` (its peers answer inside ``send()``), unless a fault
        of this plan acts on wall time (``ms`` delays, ``t=`` windows): then an answer may come
        later, and a lockstep master must wait for it as on any other bus."""
        return self._sync_safe and bool(getattr(self._inner, "synchronous", False))

    def set_handler(self, handler: Callable[[], None] | None) -> bool:
        """Install ``handler`` on the inner in-process bus (frames are handled in the sender's
        thread, read through this wrapper), unless a fault of this plan acts on wall time: then
        False, and the caller reads with its own thread."""
        fn = getattr(self._inner, "set_handler", None)
        if not callable(fn) or (handler is not None and not self._sync_safe):
            return False
        return bool(fn(handler))

    @property
    def bus_off(self) -> bool:
        """True while an injected bus-off is active."""
        return bool(self._busoffs) and self._busoff_active(self._clock())

    # ------------------------------------------------------------------------------------------
    # BusABC.

    def send(self, msg: Message, timeout: float | None = None) -> None:
        if self._passthrough:
            if msg.arbitration_id == self._sync_id and self._is_sync(msg):
                with self._lock:
                    self.cycle += 1
            self._inner.send(msg, timeout)
            return
        hooks: list[Any] = []
        error: CanOperationError | None = None
        try:
            with self._lock:
                now = self._clock()
                sync = self._is_sync(msg)
                if sync:
                    self.cycle += 1
                if self._ci < len(self._ctrig) or self._ti < len(self._ttrig):
                    self._fire_triggers(now, hooks)
                if self._tx_heap:
                    self._flush_tx(now, timeout)
                if self._busoffs and self._busoff_active(now):
                    self._log("busoff", msg.arbitration_id, "tx refused", now)
                    error = CanOperationError("bus-off (injected fault)")
                else:
                    out = self._process(msg, TX, now)
                    if out is not None:
                        self._emit_tx(out[0], out[1], now, timeout)
                if sync:
                    self._release_sync(now, timeout)
                if self._inject_after:
                    self._flush_injections(now, timeout)
        finally:
            self._call_hooks(hooks)
        if error is not None:
            raise error

    def _recv_internal(self, timeout: float | None) -> tuple[Message | None, bool]:
        # Filters are applied here, in software, and never pushed down to the inner bus: the
        # cycle counter must see every SYNC, and a rejected frame must not end a poll
        # (timeout=0) while matching frames are still queued (BusABC.recv would).
        if self._passthrough and self._filters is None:
            msg = self._inner.recv(timeout)
            if (msg is not None and msg.arbitration_id == self._sync_id and msg.is_rx
                    and self._is_sync(msg)):
                with self._lock:
                    self.cycle += 1
            return msg, True
        deadline = None if timeout is None else time.monotonic() + timeout
        if self._passthrough:
            while True:
                wait = None if deadline is None else max(0.0, deadline - time.monotonic())
                msg = self._inner.recv(wait)
                if msg is None:
                    return None, True
                if msg.arbitration_id == self._sync_id and msg.is_rx and self._is_sync(msg):
                    with self._lock:
                        self.cycle += 1
                if self._matches_filters(msg):
                    return msg, True
        while True:
            wake = None
            if (self._ready or self._rx_heap or self._tx_heap or self._has_timed
                    or (self._ci < len(self._ctrig) and self._ctrig[self._ci][0] <= self.cycle)):
                hooks: list[Any] = []
                try:
                    with self._lock:
                        now = self._clock()
                        self._fire_triggers(now, hooks)
                        self._flush_tx(now, None)
                        self._flush_injections(now, None)
                        ready = self._pop_ready(now)
                        wake = self._next_wake()
                finally:
                    self._call_hooks(hooks)
                if ready is not None and self._matches_filters(ready):
                    return ready, True
                if ready is not None:
                    continue
            # the deadline is real time; due times are on the fault clock
            wait = None if deadline is None else max(0.0, deadline - time.monotonic())
            if wake is not None:
                until_wake = max(0.0, wake - self._clock())
                wait = until_wake if wait is None else min(wait, until_wake)
            msg = self._inner.recv(wait)
            if msg is None:
                if deadline is not None and time.monotonic() >= deadline:
                    with self._lock:    # a frame that fell due exactly now
                        ready = self._pop_ready(self._clock())
                    if ready is not None and not self._matches_filters(ready):
                        continue
                    return ready, True
                continue
            hooks = []
            with self._lock:
                out = self._on_rx(msg, self._clock(), hooks)
            try:
                self._call_hooks(hooks)
            except BaseException:
                if out is not None:     # keep the frame for the next recv
                    with self._lock:
                        self._ready.appendleft(out)
                raise
            if out is not None and self._matches_filters(out):
                return out, True
            # the frame was swallowed (or filtered out): go on until the deadline (a poll,
            # timeout=0, still drains what the inner bus already holds)

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        super().shutdown()
        with self._lock:
            self._ready.clear()
            self._rx_heap.clear()
            self._tx_heap.clear()
            self._sync_held[TX].clear()
            self._sync_held[RX].clear()
            if self._log_file is not None:
                self._log_file.close()
                self._log_file = None
        if self._close_inner:
            self._inner.shutdown()

    def flush_tx_buffer(self) -> None:
        with self._lock:
            self._tx_heap.clear()
            self._sync_held[TX].clear()
        self._inner.flush_tx_buffer()

    @property
    def state(self) -> BusState:
        if self._busoffs and self._busoff_active(self._clock()):
            return BusState.ERROR
        return self._inner.state

    @state.setter
    def state(self, new_state: BusState) -> None:
        self._inner.state = new_state

    def fileno(self) -> int:
        return self._inner.fileno()

    def __getattr__(self, name: str) -> Any:
        # Backend-specific attributes (e.g. socketcan's .socket) come from the inner bus.
        if name.startswith("_"):
            raise AttributeError(name)
        inner = self.__dict__.get("_inner")
        if inner is None:
            raise AttributeError(name)
        return getattr(inner, name)

    # ------------------------------------------------------------------------------------------
    # The machinery (all called with self._lock held).

    def _is_sync(self, msg: Message) -> bool:
        return (msg.arbitration_id == self._sync_id and not msg.is_extended_id
                and not msg.is_error_frame and not msg.is_remote_frame)

    def _log(self, kind: str, cob_id: int | None, detail: str, now: float) -> None:
        ev = FaultEvent(self.cycle, now, kind, cob_id, detail)
        self.events.append(ev)
        if self._log_file is not None:
            self._log_file.write(json.dumps(ev._asdict()) + "\n")

    def _busoff_active(self, now: float) -> bool:
        cycle = self.cycle
        return any(f.in_window(cycle, now) for f in self._busoffs)

    def _schedule(self, f: _Fault) -> None:
        s = f.spec

        def add(start: bool, fn: Callable[[float, list[Any]], None]) -> None:
            if f.timed:
                when = f.t_lo if start else f.t_hi
                self._ttrig.append((when, next(self._seq), fn))
            else:
                self._ctrig.append(((s.at or 0) if start else s.until, next(self._seq), fn))

        if s.kind in ("busoff", "silent"):
            name = s.kind
            nodes: tuple[int | None, ...] = s.nodes or (None,)
            what = f" node {'|'.join(map(str, s.nodes))}" if s.nodes else ""

            def start(now: float, hooks: list[Any]) -> None:
                self._log(name, None, f"start{what}", now)
                hooks.extend((name, n, self.cycle, None) for n in nodes)

            def end(now: float, hooks: list[Any]) -> None:
                self._log(name, None, f"end{what}", now)
                hooks.extend((f"{name}_end", n, self.cycle, None) for n in nodes)

            add(True, start)
            if s.until is not None or s.t_until is not None:
                add(False, end)
        elif s.kind == "emcy":
            node = s.nodes[0]

            def emcy(now: float, hooks: list[Any]) -> None:
                frame = emcy_frame(node, s.code, s.reg)
                parts = [f"node {node} code 0x{s.code:04X} reg 0x{frame.data[2]:02X}"]
                if s.frame:
                    frame.is_rx = s.dir == RX
                    self._inject_after.append((s.dir, frame))
                    parts.append(f"frame {s.dir}")
                if s.hook:
                    hooks.append(("emcy", node, self.cycle, s.code))
                    parts.append(f"hooks {len(self._hooks)}")
                self._log("emcy", 0x080 + node, ", ".join(parts), now)

            add(True, emcy)
        elif s.kind == "kill_rig":
            def kill(now: float, hooks: list[Any]) -> None:
                hooks.append(("kill_rig", None, self.cycle, None))
                self._log("kill_rig", None, f"hooks {len(self._hooks)}" if self._hooks
                          else "no hook registered", now)

            add(True, kill)

    def _fire_triggers(self, now: float, hooks: list[Any]) -> None:
        ct = self._ctrig
        while self._ci < len(ct) and ct[self._ci][0] <= self.cycle:
            self._ci += 1
            ct[self._ci - 1][2](now, hooks)
        tt = self._ttrig
        while self._ti < len(tt) and tt[self._ti][0] <= now:
            self._ti += 1
            tt[self._ti - 1][2](now, hooks)

    def _call_hooks(self, calls: list[Any]) -> None:
        if not calls:
            return
        hooks = list(self._hooks)
        for kind, node, cycle, code in calls:
            for hook in hooks:
                hook(kind, node, cycle, code)

    def _next_wake(self) -> float | None:
        """The monotonic time the wrapper next has something to do on its own."""
        cands = []
        if self._rx_heap:
            cands.append(self._rx_heap[0][0])
        if self._tx_heap:
            cands.append(self._tx_heap[0][0])
        if self._ti < len(self._ttrig):
            cands.append(self._ttrig[self._ti][0])
        now = self._clock()
        for f in self._busoffs:    # a bus-off window opening or closing changes what recv does
            if f.timed:
                cands.extend(x for x in (f.t_lo, f.t_hi) if x > now)
        return min(cands) if cands else None

    def _process(self, msg: Message, d: str, now: float
                 ) -> tuple[list[Message], tuple[str, float] | None] | None:
        """Apply silent/drop/corrupt/dup/delay to one frame: None if dropped, else the frames
        to deliver (the original or corrupted one, then copies) and the delay, if any."""
        chain = self._chain[d]
        if not chain:
            return [msg], None
        cycle = self.cycle
        arb = msg.arbitration_id
        frame = msg
        copies = 0
        delay: tuple[str, float] | None = None
        for f in chain:
            if f.id_set is not None:
                if arb not in f.id_set:
                    continue
            elif f.id_ranges is not None and not f.matches(arb):
                continue
            if f.timed:
                if not f.t_lo <= now < f.t_hi:
                    continue
            elif not f.c_lo <= cycle < f.c_hi:
                continue
            kind = f.kind
            s = f.spec
            if kind == "silent":
                self._log("silent", arb, f"{d} node {'|'.join(map(str, s.nodes))}", now)
                return None
            if kind == "drop":
                if f.burst_left[d] > 0:
                    f.burst_left[d] -= 1
                    self._log("drop", arb, f"{d} burst {s.burst - f.burst_left[d]}/{s.burst}",
                              now)
                    return None
                if f.draw(d):
                    f.burst_left[d] = s.burst - 1
                    self._log("drop", arb, f"{d} burst 1/{s.burst}" if s.burst > 1 else d, now)
                    return None
            elif kind == "corrupt":
                if _corruptible(frame, s) and f.draw(d):
                    frame, detail = _corrupt(frame, s, f.rngs[d])
                    self._log("corrupt", arb, f"{d} {detail}", now)
            elif kind == "dup":
                if f.draw(d):
                    copies += s.copies
                    self._log("dup", arb, f"{d} +{s.copies}", now)
            elif kind == "delay":
                if delay is None and f.draw(d):
                    if s.syncs is not None:
                        delay = ("syncs", float(s.syncs))
                        self._log("delay", arb, f"{d} +{s.syncs} syncs", now)
                    else:
                        assert s.ms is not None
                        lo, hi = s.ms
                        ms = lo if lo == hi else f.rngs[d].uniform(lo, hi)
                        delay = ("ms", ms / 1000.0)
                        self._log("delay", arb, f"{d} +{ms:.3f} ms", now)
        frames = [frame] + [_clone(frame) for _ in range(copies)]
        return frames, delay

    def _hold(self, d: str, frames: list[Message], delay: tuple[str, float], now: float) -> None:
        how, amount = delay
        for fr in frames:
            if how == "syncs":
                heapq.heappush(self._sync_held[d], (self.cycle + int(amount), next(self._seq), fr))
            else:
                heap = self._tx_heap if d == TX else self._rx_heap
                heapq.heappush(heap, (now + amount, next(self._seq), fr))

    def _emit_tx(self, frames: list[Message], delay: tuple[str, float] | None, now: float,
                 timeout: float | None) -> None:
        if delay is not None:
            self._hold(TX, frames, delay, now)
            return
        for fr in frames:
            self._inner.send(fr, timeout)

    def _tx_out(self, msg: Message, now: float, timeout: float | None, what: str) -> None:
        if self._busoffs and self._busoff_active(now):
            self._log("busoff", msg.arbitration_id, f"tx lost ({what})", now)
        else:
            self._inner.send(msg, timeout)

    def _flush_tx(self, now: float, timeout: float | None) -> None:
        heap = self._tx_heap
        while heap and heap[0][0] <= now:
            self._tx_out(heapq.heappop(heap)[2], now, timeout, "delayed")

    def _release_sync(self, now: float, timeout: float | None) -> None:
        """After a SYNC (sent or received): release the frames of both directions whose
        ``syncs`` delay is over (a master sends SYNC and receives the delayed TPDOs)."""
        cycle = self.cycle
        held = self._sync_held[TX]
        while held and held[0][0] <= cycle:
            self._tx_out(heapq.heappop(held)[2], now, timeout, "delayed")
        held = self._sync_held[RX]
        while held and held[0][0] <= cycle:
            self._ready.append(heapq.heappop(held)[2])

    def _flush_injections(self, now: float, timeout: float | None) -> None:
        if not self._inject_after:
            return
        items, self._inject_after = self._inject_after, []
        for d, fr in items:
            if d == TX:
                self._tx_out(fr, now, timeout, "injected")
            else:
                self._ready.append(fr)

    def _pop_ready(self, now: float) -> Message | None:
        while True:
            if self._ready:
                fr = self._ready.popleft()
            elif self._rx_heap and self._rx_heap[0][0] <= now:
                fr = heapq.heappop(self._rx_heap)[2]
            else:
                return None
            if self._busoffs and self._busoff_active(now):
                self._log("busoff", fr.arbitration_id, "rx lost (held)", now)
                continue
            return fr

    def _on_rx(self, msg: Message, now: float, hooks: list[Any]) -> Message | None:
        """A frame from the inner bus: count, fire, fault it; return what recv returns now."""
        sync = msg.is_rx and self._is_sync(msg)
        if sync:
            self.cycle += 1
        if self._ci < len(self._ctrig) or self._ti < len(self._ttrig):
            self._fire_triggers(now, hooks)
        out: Message | None = None
        if self._busoffs and self._busoff_active(now):
            self._log("busoff", msg.arbitration_id, "rx lost", now)
        else:
            res = self._process(msg, RX, now)
            if res is not None:
                frames, delay = res
                if delay is not None:
                    self._hold(RX, frames, delay, now)
                else:
                    out = frames[0]
                    self._ready.extend(frames[1:])
        if sync:
            self._release_sync(now, None)
        if self._inject_after:
            self._flush_injections(now, None)
        if out is None and (self._ready or self._rx_heap):
            out = self._pop_ready(now)
        return out


def _corruptible(msg: Message, s: FaultSpec) -> bool:
    if msg.is_remote_frame or msg.is_error_frame:
        return False
    return s.mode == "dlc" or len(msg.data) > 0


def _corrupt(msg: Message, s: FaultSpec, rng: random.Random) -> tuple[Message, str]:
    data = bytearray(msg.data)
    if s.mode == "bit":
        bits = sorted(rng.sample(range(8 * len(data)), min(s.n, 8 * len(data))))
        for b in bits:
            data[b // 8] ^= 1 << (b % 8)
        return _clone(msg, data), "bits " + "|".join(map(str, bits))
    if s.mode == "byte":
        pos = sorted(rng.sample(range(len(data)), min(s.n, len(data))))
        for p in pos:
            data[p] = (data[p] + rng.randrange(1, 256)) & 0xFF
        return _clone(msg, data), "bytes " + "|".join(map(str, pos))
    old = len(data)
    if s.dlc is not None and s.dlc != old:
        new = s.dlc
    else:
        pool = [n for n in (_FD_LENGTHS if msg.is_fd else range(9)) if n != old]
        new = rng.choice(pool)
    data = data[:new] + bytearray(max(0, new - old))
    return _clone(msg, data), f"dlc {old}->{new}"


def wrap(bus: BusABC, spec_or_cfg: Any = None, *, seed: int | None = None,
         hooks: Iterable[FaultHook] = (), log_jsonl: str | os.PathLike[str] | None = None,
         sync_id: int | None = None, close_inner: bool = True,
         clock: Callable[[], float] = time.monotonic) -> FaultyBus:
    """Wrap an open bus: ``wrap(can.Bus(interface="virtual", channel="x"), "drop:rate=0.1",
    seed=1)``. ``spec_or_cfg`` is anything :func:`~stewart_hil.inject.spec.as_plan` accepts (a
    compact string, a FaultPlan, a ``faults:`` mapping, a loaded Config, or None)."""
    return FaultyBus(inner=bus, faults=spec_or_cfg, seed=seed, hooks=hooks, log_jsonl=log_jsonl,
                     sync_id=sync_id, close_inner=close_inner, clock=clock)


def register_interface(name: str = "faulty") -> None:
    """Make ``can.Bus(interface="faulty", ...)`` work in this process even when the package's
    ``can.interface`` entry point is not installed (e.g. a checkout not reinstalled)."""
    import can.interfaces
    import can.util

    can.interfaces.BACKENDS.setdefault(name, (__name__, "FaultyBus"))
    valid = frozenset(can.interfaces.BACKENDS)
    for mod in (can.interfaces, can.util, can):
        if name not in getattr(mod, "VALID_INTERFACES", frozenset()):
            mod.VALID_INTERFACES = valid  # type: ignore[attr-defined]


__all__ = ["FaultEvent", "FaultHook", "FaultyBus", "emcy_frame", "kill_process_hook",
           "register_interface", "wrap"]
