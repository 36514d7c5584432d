"""The master's CAN link: one bus, one send path, one reader, and canopen fed by hand.

One reader per bus. python-can buses are not meant to be read by two threads, and a frame read by
one reader is gone for the other. canopen normally reads through a :class:`can.Notifier` thread
that ``Network.connect()`` starts; here the :class:`canopen.Network` is built on our bus *without*
``connect()``, so no Notifier exists, and :meth:`CanLink.dispatch` is the only place frames enter:

- PDO frames (COB-IDs registered with :meth:`CanLink.set_fast`) go straight to the hot-path
  decoders; canopen never sees them.
- Everything else (SDO responses, EMCY, heartbeats and boot-ups, NMT) is passed on with
  ``network.notify(can_id, data, timestamp)``, exactly what canopen's own listener would do, after
  the link's watchers (heartbeat states, EMCY events) have looked at it.
- Unknown ids, remote and extended frames are counted and ignored; error frames are counted.

Who calls ``dispatch`` depends on the phase, and exactly one party does at a time:

- *Service mode* (commissioning, shutdown, idle): a background reader thread loops on
  ``bus.recv(0.05)``. canopen's blocking SDO calls wait on their response queue, which this thread
  fills.
- *Cyclic mode* (:meth:`CanLink.enter_cyclic` .. :meth:`CanLink.leave_cyclic`): the reader thread is
  stopped and joined first, then the control thread reads inline (``pump``) while it waits for its
  TPDOs and at each ``read()``. This saves a thread hand-off per frame and per cycle. Non-PDO
  frames keep flowing to canopen from the control thread, so an SDO call from another thread still
  works while the loop runs (the response arrives the next time the loop pumps).

Every outgoing frame, canopen's included (``Network.send_message`` is overridden), passes through
:meth:`CanLink.send`: one lock, one place that records to the CAN log.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import can
import canopen

from stewart_hil import cia402
from stewart_hil.errors import CommsError

if TYPE_CHECKING:
    from stewart_hil.bus.trace import Recorder
    from stewart_hil.config.loader import Config

logger = logging.getLogger(__name__)

FastHandler = Callable[[bytearray], None]
Watcher = Callable[[int, bytearray, float], None]

READER_POLL_S = 0.05  # the background reader's recv timeout: how fast it notices a stop request


@dataclass
class Counters:
    rx: int = 0
    tx: int = 0
    unknown_id: int = 0       # data frames nobody listens to (also remote and extended frames)
    bad_length: int = 0       # PDO frames whose length does not match the mapping
    error_frames: int = 0
    tx_errors: int = 0        # bus.send failed in the hot path (counted, not raised)
    handler_errors: int = 0   # exceptions raised by canopen callbacks (logged, not raised)

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def open_bus(cfg: "Config") -> can.BusABC:
    """``can.Bus`` from ``can.interface`` / ``can.channel`` / ``can.bitrate``; transport details
    stay behind python-can."""
    c = cfg["can"]
    try:
        return can.Bus(interface=c["interface"], channel=c["channel"], bitrate=c["bitrate"])
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise CommsError(f"cannot open CAN bus interface={c['interface']} "
                         f"channel={c['channel']}: {exc}") from exc


class _Network(canopen.Network):
    """canopen's Network on our bus: no Notifier, outgoing frames through the link."""

    def __init__(self, link: "CanLink") -> None:
        super().__init__(link.bus)
        self._link = link

    def send_message(self, can_id: int, data: bytes, remote: bool = False) -> None:
        self._link.send_checked(can_id, bytes(data), remote)


class _LinkBurst:
    """:meth:`CanLink.burst`: the bus's own burst (or nothing), its send error counted."""

    __slots__ = ("link", "inner", "depth")

    def __init__(self, link: "CanLink", inner: "contextlib.AbstractContextManager[None] | None"
                 ) -> None:
        self.link = link
        self.inner = inner
        self.depth = 0

    def __enter__(self) -> None:
        inner = self.inner
        if inner is None:
            return
        link = self.link
        with link._send_lock:
            self.depth += 1
            if self.depth == 1 and link.recorder is not None:
                link._burst_sent = []
        inner.__enter__()

    def __exit__(self, *exc: object) -> None:
        inner = self.inner
        if inner is None:
            return
        link = self.link
        with link._send_lock:
            self.depth -= 1
            sent = link._burst_sent if not self.depth else None
            if not self.depth:
                link._burst_sent = None
        try:
            inner.__exit__(*exc)      # not under the send lock: an in-process bus dispatches here
        except can.CanError as err:
            n = int(getattr(err, "frames", 1))
            with link._send_lock:
                c = link.counters
                c.tx_errors += n
                c.tx -= n
            if sent and link.recorder is not None:
                for ts, can_id in sent[-n:]:
                    link.recorder.retract(ts, can_id)
            logger.debug("burst of %d frame(s) failed: %s", n, err)


class CanLink:
    def __init__(self, bus: can.BusABC, recorder: "Recorder | None" = None, *,
                 burst: bool = True) -> None:
        self.bus = bus
        self._use_burst = burst
        self.recorder = recorder
        self._record = recorder.record if recorder is not None else None
        self.network = _Network(self)
        self.counters = Counters()
        # reentrant: an in-process bus may dispatch an answer inside send() (handler mode)
        self._send_lock = threading.RLock()
        self._fast: dict[int, FastHandler] = {}
        self._fast_len: dict[int, int] = {}
        self._watch: dict[int, Watcher] = {}
        self._reader: threading.Thread | None = None
        self._handler_mode = False
        self._reader_stop = threading.Event()
        self._reader_error: BaseException | None = None
        self._hb_thread: threading.Thread | None = None
        self._hb_stop = threading.Event()
        self._hb_period = 0.0              # 0: no heartbeat produced
        self._hb_inline = False            # the control thread sends it (take_heartbeat)
        self._burst: "_LinkBurst | None" = None
        #: (timestamp, can_id) of the frames recorded inside the current burst (None: no burst)
        self._burst_sent: list[tuple[float, int]] | None = None
        self._hb_next = 0.0
        self._hb_cob = 0
        self._hb_data = b""
        self.cyclic = False
        #: cyclic mode on an in-process bus whose peers answer inside send() (enter_cyclic)
        self.synchronous = False
        self._closed = False

    # -- registration --------------------------------------------------------------------------

    def set_fast(self, can_id: int, length: int, handler: FastHandler) -> None:
        """Frames with ``can_id`` of ``length`` bytes go to ``handler(data)`` (hot path)."""
        self._fast[can_id] = handler
        self._fast_len[can_id] = length

    def watch(self, can_id: int, watcher: Watcher) -> None:
        """``watcher(can_id, data, timestamp)`` sees a non-PDO frame before canopen does."""
        self._watch[can_id] = watcher

    # -- sending -------------------------------------------------------------------------------

    def send(self, can_id: int, data: bytes) -> bool:
        """Send a standard data frame (hot path: errors are counted, not raised)."""
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=False)
        with self._send_lock:
            ts = time.time()
            # recorded before the send: an in-process peer may answer inside send() (its answer
            # is recorded during it), and the log keeps the order of the bus
            if self._record is not None:
                self._record(ts, can_id, data, False)
                if self._burst_sent is not None:
                    self._burst_sent.append((ts, can_id))
            try:
                self.bus.send(msg)
            except can.CanError as exc:
                self.counters.tx_errors += 1
                if self.recorder is not None:
                    self.recorder.retract(ts, can_id)
                logger.debug("send 0x%03X failed: %s", can_id, exc)
                return False
            self.counters.tx += 1
        return True

    def burst(self) -> "_LinkBurst":
        """A block of hot-path sends the bus may deliver together (an in-process bus: one
        handler call for a cycle's RPDOs; ``udp_loopback``: one datagram); any other bus, or
        ``burst=False`` (``can.burst``), sends each at once. A burst the bus fails to send at
        the block's end is counted as that many ``tx_errors`` (and its frames taken back from
        the CAN log), never raised: a hot path."""
        cm = self._burst
        if cm is None:
            b = getattr(self.bus, "burst", None) if self._use_burst else None
            cm = self._burst = _LinkBurst(self, b() if callable(b) else None)
        return cm

    def send_checked(self, can_id: int, data: bytes, remote: bool = False) -> None:
        """Send for the service paths (canopen, NMT): errors are raised as ``can.CanError``."""
        msg = can.Message(arbitration_id=can_id, data=data, is_extended_id=can_id > 0x7FF,
                          is_remote_frame=remote)
        with self._send_lock:
            ts = time.time()
            if self._record is not None:          # before the send, as in send()
                if remote or can_id > 0x7FF:
                    rec = can.Message(timestamp=ts, arbitration_id=can_id, data=data,
                                      is_extended_id=can_id > 0x7FF, is_remote_frame=remote,
                                      is_rx=False)
                    self.recorder.record_msg(rec)  # type: ignore[union-attr]
                else:
                    self._record(ts, can_id, data, False)
            try:
                self.bus.send(msg)
            except BaseException:
                if self.recorder is not None:
                    self.recorder.retract(ts, can_id)
                raise
            self.counters.tx += 1

    # -- receiving -----------------------------------------------------------------------------

    def dispatch(self, msg: can.Message) -> None:
        """Route one received frame (the only entry point for received frames)."""
        c = self.counters
        c.rx += 1
        if msg.is_error_frame:
            c.error_frames += 1
            return
        if msg.is_remote_frame or msg.is_extended_id:
            c.unknown_id += 1
            if self.recorder is not None:
                self.recorder.record_msg(msg)
            return
        cid = msg.arbitration_id
        data = msg.data
        if self._record is not None:
            self._record(msg.timestamp, cid, bytes(data), True)
        handler = self._fast.get(cid)
        if handler is not None:
            if len(data) != self._fast_len[cid]:
                c.bad_length += 1
                return
            handler(data)
            return
        watcher = self._watch.get(cid)
        if watcher is not None:
            try:
                watcher(cid, data, msg.timestamp)
            except Exception:  # a malformed frame must never stop the reader
                c.handler_errors += 1
                logger.exception("watcher for 0x%03X failed", cid)
        if cid in self.network.subscribers:
            try:
                self.network.notify(cid, data, msg.timestamp)
            except Exception:
                c.handler_errors += 1
                logger.exception("canopen callback for 0x%03X failed", cid)
        elif watcher is None:
            c.unknown_id += 1

    def pump(self, timeout: float) -> int:
        """Cyclic mode: read and dispatch frames until none arrives within ``timeout`` (the first
        wait; later reads do not block). Returns the number of frames. The master's heartbeat,
        when due, goes out from here (cyclic mode has no heartbeat thread)."""
        if self._hb_inline and time.monotonic() >= self._hb_next:
            self._beat()
        recv = self.bus.recv
        n = 0
        msg = recv(timeout)
        while msg is not None:
            self.dispatch(msg)
            n += 1
            msg = recv(0.0)
        return n

    # -- the background reader (service mode) ---------------------------------------------------

    def start_reader(self) -> None:
        """Service mode: frames are read and dispatched as they come. On a bus that can hand
        frames to a handler in the sender's thread (``inprocess``: ``set_handler``), that
        handler is the reader (an SDO answer is dispatched before the request's send returns:
        no thread, no hand-over); on any other bus, a reader thread."""
        if self._reader is not None or self._handler_mode:
            return
        set_handler = getattr(self.bus, "set_handler", None)
        if callable(set_handler) and set_handler(self._drain):
            self._handler_mode = True
            self._drain()                         # whatever arrived before
            return
        self._reader_stop.clear()
        self._reader = threading.Thread(target=self._read_loop, name="can-reader", daemon=True)
        self._reader.start()

    def stop_reader(self) -> None:
        if self._handler_mode:
            self.bus.set_handler(None)
            self._handler_mode = False
            return
        t = self._reader
        if t is None:
            return
        self._reader_stop.set()
        t.join()
        self._reader = None

    def _drain(self) -> None:
        """The bus's handler in service mode: dispatch every frame queued."""
        recv = self.bus.recv
        while True:
            try:
                msg = recv(0.0)
            except (can.CanError, OSError, ValueError) as exc:
                if not self._closed:
                    self._reader_error = exc
                    logger.error("CAN receive failed: %s", exc)
                return
            if msg is None:
                return
            self.dispatch(msg)

    def _read_loop(self) -> None:
        recv = self.bus.recv
        while not self._reader_stop.is_set():
            try:
                msg = recv(READER_POLL_S)
            except (can.CanError, OSError, ValueError) as exc:
                if self._reader_stop.is_set() or self._closed:
                    return
                self._reader_error = exc
                logger.error("CAN receive failed: %s", exc)
                time.sleep(READER_POLL_S)
                continue
            if msg is not None:
                self.dispatch(msg)

    def enter_cyclic(self) -> None:
        """Hand the bus to the control thread: stop the reader thread, read inline from now on.
        ``synchronous`` is read from the bus now: True when every frame an in-process peer
        answers with is queued when ``send()`` returns (:mod:`stewart_hil.transport.inproc`).
        The heartbeat stays on its thread until :meth:`take_heartbeat`."""
        self.stop_reader()
        self.synchronous = bool(getattr(self.bus, "synchronous", False))
        self.cyclic = True

    def take_heartbeat(self) -> None:
        """Cyclic mode, from the first cycle of a loop on: the heartbeat thread stops and the
        control thread sends the heartbeat (:meth:`pump`), so it is the only thread of the link
        that runs. (Until then the thread keeps the drives' heartbeat consumers fed through the
        start-up's computations.)"""
        if self.cyclic:
            self._stop_hb_thread()
            self._hb_inline = True

    def leave_cyclic(self) -> None:
        """Back to service mode: frames waiting in the bus are read by the reader thread, the
        heartbeat by its thread."""
        self.cyclic = False
        self.synchronous = False
        self._hb_inline = False
        if not self._closed:
            self.start_reader()
            if self._hb_period:
                self._start_hb_thread()

    # -- the master's heartbeat producer -------------------------------------------------------

    def start_heartbeat(self, node_id: int, period_s: float,
                        state: int = cia402.HB_OPERATIONAL) -> None:
        """Produce the master's heartbeat (0x700 + node_id) every ``period_s``: on a thread in
        service mode, from :meth:`pump` in cyclic mode."""
        if self._hb_period or period_s <= 0:
            return
        self._hb_cob = cia402.COB_HEARTBEAT + node_id
        self._hb_data = bytes([state])
        self._hb_period = float(period_s)
        self._hb_next = time.monotonic()
        if not self._hb_inline:
            self._start_hb_thread()

    def _beat(self) -> None:
        """Send one heartbeat now; the next one a period later. When this one is late (the
        process starved) the next is a period after it, never a catch-up burst."""
        self.send(self._hb_cob, self._hb_data)
        now = time.monotonic()
        nxt = self._hb_next + self._hb_period
        self._hb_next = nxt if nxt > now else now + self._hb_period

    def _start_hb_thread(self) -> None:
        if self._hb_thread is not None:
            return
        self._hb_stop.clear()

        def run() -> None:
            while True:
                if time.monotonic() >= self._hb_next:
                    self._beat()
                if self._hb_stop.wait(max(0.0, self._hb_next - time.monotonic())):
                    return

        self._hb_thread = threading.Thread(target=run, name="can-master-heartbeat", daemon=True)
        self._hb_thread.start()

    def _stop_hb_thread(self) -> None:
        t = self._hb_thread
        if t is None:
            return
        self._hb_stop.set()
        t.join()
        self._hb_thread = None

    def stop_heartbeat(self) -> None:
        self._stop_hb_thread()
        self._hb_period = 0.0
        self._hb_inline = False

    def close(self) -> None:
        """Stop the threads (the bus itself belongs to whoever opened it)."""
        self._closed = True
        self.stop_heartbeat()
        self.stop_reader()
