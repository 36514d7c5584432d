"""The virtual rig: six (or one) emulated drives on one plant, one receive thread on one bus.

One python-can bus, one thread blocking in ``bus.recv(timeout)`` (never busy-waiting: that would
starve a master in the same process through the GIL). Frames are dispatched by COB-ID through one
dict. A SYNC samples every leg's encoder (``Scaling.length_to_counts``, velocity plus the rig's
seeded noise ``rig.velocity_noise_mps``); every drive latches its sample and sends its TPDOs
(:meth:`drives.cia402.Drive.sync_latch`, all drives before any goes on, as real drives answer in
parallel), then each activates its latched targets (``sync_apply``), and only then the plant
advances exactly one interpolation period with the torques now active (:meth:`Rig.sync`). The
recv timeout doubles as the drives' timer: heartbeats and watchdogs run when their deadline
passes, even with a silent bus. The rig process freezes its garbage collector's heap after boot
(:func:`run_rig`), so that a full collection cannot stall the drives for tens of milliseconds.

All transport details stay behind ``can.Bus``: :func:`run_rig` opens whatever interface the
configuration or the command line names.
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import math
import signal
import sys
import threading
import time
from typing import TYPE_CHECKING, Any, Callable, Protocol, Sequence

import can
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drives.cia402.drive import Drive
from drives.cia402.od import load_dictionary
from stewart_hil import cia402
from stewart_hil.units import INT32_MAX, Scaling

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

logger = logging.getLogger(__name__)

#: Longest block in recv, so that stop() is noticed promptly.
_MAX_BLOCK_S = 0.05
#: A receive or a frame that took this much longer than it should means the rig's thread was not
#: running; before its timers are judged, the other side then gets _STALL_GRACE_S to send what
#: fell due while everything stood still. Emulation robustness, not physics: without a stall the
#: timers act exactly at their deadlines.
_STALL_S = 0.15
_STALL_GRACE_S = 0.1
#: Most frames handled in one drain before the timers run.
_DRAIN_MAX = 10000


class Plant(Protocol):
    t: float

    def reset(self, pose: Any = None) -> None: ...
    def advance(self, motor_torque_nm: ArrayLike, dt: float) -> None: ...
    def leg_lengths(self) -> NDArray[np.float64]: ...
    def leg_velocities(self) -> NDArray[np.float64]: ...
    def axial_loads(self) -> NDArray[np.float64]: ...
    def pose(self) -> NDArray[np.float64]: ...


class Rig:
    """Emulated drives on node ids ``can.node_ids`` (all six, or the first one with
    ``single_cylinder``) on ``plant`` (default: the real PlatformPlant / SingleCylinderPlant,
    imported lazily), talking on ``bus``. The bus stays the caller's (not shut down here).

    ``lockstep`` (default ``run.lockstep``) selects the wall-clock SYNC watchdog
    ``drive.lockstep_timeout_s`` instead of ``drive.sync_timeout_periods`` periods.
    """

    def __init__(self, cfg: "Config", bus: can.BusABC, *, single_cylinder: bool = False,
                 plant: Plant | None = None, lockstep: bool | None = None,
                 profile: str | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.cfg = cfg
        self.bus = bus
        # a SYNC's TPDOs leave together where the bus can (udp_loopback: one datagram)
        b = getattr(bus, "burst", None) if cfg["can"]["burst"] else None
        self._burst: "contextlib.AbstractContextManager[None]" = (
            b() if callable(b) else contextlib.nullcontext())
        self.single_cylinder = single_cylinder
        ids = list(cfg["can"]["node_ids"])
        self.node_ids = ids[:1] if single_cylinder else ids
        if plant is None:
            if single_cylinder:
                from drives.plant.single import SingleCylinderPlant
                plant = SingleCylinderPlant(cfg)
            else:
                from drives.plant.platform import PlatformPlant
                plant = PlatformPlant(cfg)
        self.plant = plant
        self.scaling = Scaling.from_config(cfg)
        self._l0 = float(self.scaling.length_at_zero_m)
        self._mpc = float(self.scaling.metres_per_count)
        self.velocity_noise = float(cfg["rig"]["velocity_noise_mps"])
        step = cfg["rig"]["load_step"]
        #: rig time (s) of the configured load change (None: none), and its extra mass (kg)
        self.load_step_at = None if step["at_s"] is None else float(step["at_s"])
        self.load_step_kg = float(step["mass_kg"])
        self._rng = np.random.default_rng(int(cfg["rig"]["seed"]))
        self._clock = clock
        self.lock = threading.RLock()
        eds = cfg.path("drive.eds")
        self.drives: list[Drive] = []
        for n in self.node_ids:
            d = Drive(n, cfg, self._send, dictionary=load_dictionary(eds, n), clock=clock,
                      lockstep=lockstep, profile=profile)
            d.lock = self.lock
            d.on_handlers_changed = self._mark_dirty
            d.on_deadline = self._on_deadline
            self.drives.append(d)
        self.by_node = {d.node_id: d for d in self.drives}
        self._torque = np.zeros(len(self.drives))
        #: frames no drive listens to; frames that were malformed for their service
        self.unknown_frames = 0
        self.bad_frames = 0
        self.errors = 0
        self.cycles = 0
        self.sim_time_s = 0.0
        self._table: dict[int, Callable[[bytes], None]] = {}
        self._dirty = True
        self._next_poll = math.inf
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._send_errors = 0
        self._cpu_total = 0.0
        #: frames are handled in the sender's thread (set by start())
        self.synchronous = False
        #: seconds spent in the bus handler (synchronous mode: drives, plant, the rig's own
        #: dispatch; all inside the senders' calls) and in the plant's advance alone
        self.handler_s = 0.0
        self.plant_s = 0.0
        self._last_frames = -math.inf
        #: the encoder sample of the next SYNC, taken right after the last advance (None: take
        #: it at the SYNC)
        self._next_sample: tuple[list[int], list[int]] | None = None

    # -- transmit ----------------------------------------------------------------------------

    def _send(self, cob_id: int, data: bytes) -> None:
        # A new Message per frame (about 1 us): the in-process bus hands the sender's object to
        # the receiver without copying it, so a sent Message is never changed again.
        msg = can.Message(arbitration_id=cob_id, is_extended_id=False, data=data)
        try:
            self.bus.send(msg)
        except can.CanError as exc:                    # a full queue must not kill the rig
            self._send_failed(1, f"0x{cob_id:03X}", exc)

    def _send_failed(self, frames: int, what: str, exc: BaseException) -> None:
        """Count a failed send (the first three are logged): the rig keeps answering."""
        self._send_errors += frames
        if self._send_errors <= 3:
            logger.warning("rig: send of %s failed: %s", what, exc)

    # -- dispatch ----------------------------------------------------------------------------

    def _mark_dirty(self) -> None:
        self._dirty = True

    def _on_deadline(self, t: float) -> None:
        if t < self._next_poll:
            self._next_poll = t

    def _build_table(self) -> None:
        lists: dict[int, list[Callable[[bytes], None]]] = {}
        self._sync_cobs = {d.sync_cob for d in self.drives}
        for d in self.drives:
            for cob, h in d.handlers.items():
                if cob in self._sync_cobs or cob == cia402.COB_NMT:
                    continue
                lists.setdefault(cob, []).append(h)
        table: dict[int, Callable[[bytes], None]] = {}
        for cob, hs in lists.items():
            table[cob] = hs[0] if len(hs) == 1 else _fan_out(tuple(hs))
        table[cia402.COB_NMT] = self._on_nmt
        for cob in self._sync_cobs:
            table[cob] = self._sync_handler(cob)
        self._table = table
        self._dirty = False

    def _on_nmt(self, data: bytes) -> None:
        for d in self.drives:
            d.on_nmt(data)

    def _sync_handler(self, cob: int) -> Callable[[bytes], None]:
        def on_sync(data: bytes) -> None:
            if len(data) > 1:
                self.bad_frames += 1
                return
            self.sync(cob)
        return on_sync

    def sync(self, cob: int | None = None) -> None:
        """One SYNC, as a real drive handles it: latch the encoders (the plant state at this
        SYNC, sampled when the last advance ended: it does not move in between), send the
        TPDOs and activate the latched targets first, then advance the plant one period with
        the torques now active. The TPDOs leave before the plant's work, so the
        master sees them within the transport's latency, not after the physics; the numbers are
        the same as advancing at the start of the next SYNC (the torque activated at SYNC k
        drives the interval up to SYNC k + 1 either way). A torque change between two SYNCs
        (a fault, a quick stop) takes effect from the next SYNC: the plant's time step is the
        drive's interpolation period."""
        drives = self.drives
        # the encoders as the last advance left them (sampled then, off this path: the plant
        # only moves in advance, and a weight or payload change keeps its state)
        sample, self._next_sample = self._next_sample, None
        counts, cps = sample if sample is not None else self._sample()
        now = self._clock()
        # every drive's TPDOs first (real drives answer a SYNC in parallel; here in one burst),
        # then each applies its latched targets
        latched: list[Drive] = []
        try:
            with self._burst:
                latched = [d for d, c, w in zip(drives, counts, cps)
                           if (cob is None or d.sync_cob == cob) and d.sync_latch(now, c, w)]
        except can.CanError as exc:                    # the burst's send
            self._send_failed(int(getattr(exc, "frames", 1)), "a SYNC's TPDOs", exc)
        for d in latched:
            d.sync_apply()
        tq = self._torque
        for i, d in enumerate(drives):
            tq[i] = d.torque_nm
        dt = drives[0].period_s
        if self.load_step_at is not None and self.sim_time_s >= self.load_step_at:
            self.plant.set_payload(self.load_step_kg)   # type: ignore[attr-defined]
            self.load_step_at = None
        t0 = time.perf_counter()
        self.plant.advance(tq, dt)
        self.plant_s += time.perf_counter() - t0
        self.cycles += 1
        self.sim_time_s += dt
        self._next_sample = self._sample()      # the next SYNC's encoders (and its noise draw)

    def _sample(self) -> tuple[list[int], list[int]]:
        """Every leg's encoder now: position counts and velocity counts/s (with the rig's
        seeded velocity noise). Scaling.length_to_counts / velocity_to_counts_per_s per value
        (floor, and round half to even as np.rint; clipped to INTEGER32)."""
        l0, mpc, hi = self._l0, self._mpc, INT32_MAX
        counts = [max(-hi, min(hi, math.floor((x - l0) / mpc)))
                  for x in self.plant.leg_lengths().tolist()]
        v = self.plant.leg_velocities()
        if self.velocity_noise > 0.0:
            v = v + self.velocity_noise * self._rng.standard_normal(len(self.drives))
        return counts, [max(-hi, min(hi, round(x / mpc))) for x in v.tolist()]

    def dispatch(self, msg: can.Message) -> None:
        """Handle one received frame (the receive thread calls this; tests may too)."""
        if self._dirty:
            self._build_table()
        if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
            self.unknown_frames += 1
            return
        h = self._table.get(msg.arbitration_id)
        if h is None:
            self.unknown_frames += 1
            return
        h(msg.data)

    def poll(self, now: float | None = None) -> None:
        """Run every drive's timers due at ``now``."""
        now = self._clock() if now is None else now
        nxt = math.inf
        for d in self.drives:
            t = d.poll(now)
            if t < nxt:
                nxt = t
        self._next_poll = nxt

    # -- life cycle ---------------------------------------------------------------------------

    def boot(self) -> None:
        """Boot-up message of every drive (start() does this after the thread runs)."""
        with self.lock:
            counts = self.scaling.length_to_counts(self.plant.leg_lengths()).tolist()
            for d, c in zip(self.drives, counts):
                d.position_actual = c       # 0x6064 reads the encoder before the first SYNC
                d.boot()
            self._build_table()
            self.poll()

    def start(self) -> "Rig":
        """Start receiving: in the sender's thread where the bus can (an ``inprocess`` bus,
        possibly behind a fault injector that passes frames on at once: :attr:`synchronous`),
        with a thread that only runs the drives' timers while the bus is silent; otherwise with
        one receive thread. Then boot the drives."""
        if self._thread is not None:
            raise RuntimeError("rig already started")
        self._stop.clear()
        set_handler = getattr(self.bus, "set_handler", None)
        self.synchronous = bool(callable(set_handler) and set_handler(self._on_frames))
        target = self._run_timers if self.synchronous else self._run
        self._thread = threading.Thread(target=target, name="stewart-hil-rig", daemon=True)
        self._thread.start()
        self.boot()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        t = self._thread
        if t is None:
            return
        if self.synchronous:
            self.bus.set_handler(None)
            self.synchronous = False
        self._stop.set()
        t.join(timeout)
        self._thread = None

    def __enter__(self) -> "Rig":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def cpu_time_s(self) -> float:
        """CPU time used so far by the receive thread (plant included), seconds; after stop()
        the thread's total."""
        t = self._thread
        if t is None or t.ident is None or not t.is_alive():
            return self._cpu_total
        try:
            return time.clock_gettime(time.pthread_getcpuclockid(t.ident))
        except (OSError, AttributeError, OverflowError):
            return math.nan

    def _receive(self, timeout: float) -> can.Message | None:
        try:
            return self.bus.recv(timeout)
        except (can.CanError, ValueError, OSError) as exc:
            if self._stop.is_set():
                return None
            self.errors += 1
            logger.error("rig: receive failed: %s", exc)
            time.sleep(0.01)
            return None

    def _handle(self, msg: can.Message) -> None:
        with self.lock:
            try:
                self.dispatch(msg)
            except Exception:                          # never let one frame kill the rig
                self.errors += 1
                logger.exception("rig: frame 0x%03X %s failed", msg.arbitration_id,
                                 bytes(msg.data).hex())

    def _drain(self, first_wait: float) -> None:
        """Handle every frame already received (after waiting up to ``first_wait`` for one)."""
        msg = self._receive(first_wait)
        n = 0
        while msg is not None and n < _DRAIN_MAX:
            self._handle(msg)
            n += 1
            msg = self._receive(0.0)
        if msg is not None:
            self._handle(msg)

    def _on_frames(self) -> None:
        """The bus's handler (synchronous mode): every frame queued for the rig, handled in the
        sender's thread, then the drives' timers that fell due."""
        t0 = time.perf_counter()
        with self.lock:
            recv = self.bus.recv
            dispatch = self.dispatch
            n = 0
            try:
                while True:
                    msg = recv(0.0)
                    if msg is None:
                        break
                    n += 1
                    try:
                        dispatch(msg)
                    except Exception:                  # never let one frame kill the rig
                        self.errors += 1
                        logger.exception("rig: frame 0x%03X %s failed", msg.arbitration_id,
                                         bytes(msg.data).hex())
            except (can.CanError, ValueError, OSError) as exc:
                if not self._stop.is_set():
                    self.errors += 1
                    logger.error("rig: receive failed: %s", exc)
            now = self._clock()
            if now >= self._next_poll:
                self.poll(now)
            self._last_frames = now
        self.handler_s += time.perf_counter() - t0

    def _run_timers(self) -> None:
        """Synchronous mode: frames are handled in the senders' threads (:meth:`_on_frames`,
        which also runs the timers then); this thread runs them only when a deadline has passed
        and no frame came for _STALL_GRACE_S (a silent bus: watchdogs, heartbeats). It never
        spins: while frames flow it sleeps until the grace after the last one is over."""
        clock = self._clock
        stop = self._stop
        try:
            while True:
                now = clock()
                due, last = self._next_poll, self._last_frames
                if now < due:
                    wake = due + _STALL_GRACE_S    # the handler has the first chance
                elif now - last < _STALL_GRACE_S:
                    wake = last + _STALL_GRACE_S   # frames flow: the next one runs the timers
                else:
                    with self.lock:
                        now = clock()
                        if now >= self._next_poll and now - self._last_frames >= _STALL_GRACE_S:
                            self.poll(now)
                    wake = now                     # at least a millisecond before the next look
                if stop.wait(min(_MAX_BLOCK_S, max(wake - now, 0.001))):
                    return
        finally:
            self._cpu_total = time.thread_time()

    def _run(self) -> None:
        clock = self._clock
        stop = self._stop
        receive = self._receive
        handle = self._handle
        stalled = False
        try:
            while not stop.is_set():
                now = clock()
                if now >= self._next_poll:
                    # Judge the timers only on the frames that had arrived by now. If this thread
                    # was not running for a while (host stall, GC, the GIL held elsewhere), the
                    # master most likely stood still too: give it _STALL_GRACE_S to send what fell
                    # due before a heartbeat or SYNC watchdog is judged.
                    self._drain(_STALL_GRACE_S if stalled else 0.0)
                    stalled = False
                    now = clock()
                    with self.lock:
                        self.poll(now)
                wait = self._next_poll - now
                timeout = _MAX_BLOCK_S if wait > _MAX_BLOCK_S else (wait if wait > 0 else 0.0)
                msg = receive(timeout)
                t = clock()
                if t - now > timeout + _STALL_S:
                    stalled = True
                if msg is not None:
                    handle(msg)
                    if clock() - t > _STALL_S:
                        stalled = True
        finally:
            self._cpu_total = time.thread_time()

    # -- conveniences -------------------------------------------------------------------------

    def drive(self, node_id: int) -> Drive:
        return self.by_node[node_id]

    def inject_fault(self, node_id: int, code: int, detail: int = 0) -> None:
        """Raise fault ``code`` (an EMCY error code) on one node, as the drive would."""
        self.by_node[node_id].inject_fault(code, detail)

    def accounts(self) -> dict[str, float]:
        """Seconds spent so far, for a run's parts (runtime.loop: ``timing.parts_us``): in
        synchronous mode ``rig_drives`` (the handler less the plant) and ``plant``, both inside
        the master's sends."""
        if not self.synchronous:
            return {"plant": self.plant_s}
        return {"rig_drives": self.handler_s - self.plant_s, "plant": self.plant_s,
                "_inside_master": self.handler_s}

    def counters(self) -> dict[str, int]:
        out = {"cycles": self.cycles, "unknown_frames": self.unknown_frames,
               "bad_frames": self.bad_frames, "errors": self.errors,
               "send_errors": self._send_errors}
        out["drive_unknown_frames"] = sum(d.unknown_frames for d in self.drives)
        out["drive_bad_length_frames"] = sum(d.bad_length_frames for d in self.drives)
        return out


def _fan_out(handlers: tuple[Callable[[bytes], None], ...]) -> Callable[[bytes], None]:
    def all_of(data: bytes) -> None:
        for h in handlers:
            h(data)
    return all_of


# ------------------------------------------------------------------------------------------------
# The rig process


def run_rig(cfg: "Config", interface: str, channel: str, single_cylinder: bool = False, *,
            lockstep: bool | None = None, stop: threading.Event | None = None,
            ready: Callable[[Rig], None] | None = None, plant: Plant | None = None) -> int:
    """Open ``can.Bus(interface=..., channel=...)``, run the rig until SIGINT/SIGTERM (or
    ``stop`` is set), shut everything down; returns the exit status (0; 1 if the receive thread
    died). ``ready(rig)`` is called once the drives have booted; ``plant`` replaces the default
    plant (tests)."""
    stop = stop or threading.Event()
    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, lambda *_: stop.set())
    try:
        try:
            opened = can.Bus(interface=interface, channel=channel,
                             bitrate=int(cfg["can"]["bitrate"]))
        except (can.CanError, OSError, ValueError, ImportError) as exc:
            from stewart_hil.errors import CommsError

            raise CommsError(f"cannot open CAN bus interface={interface} channel={channel}: "
                             f"{exc}") from exc
        with opened as bus:
            rig = Rig(cfg, bus, single_cylinder=single_cylinder, lockstep=lockstep, plant=plant)
            # everything built so far (MuJoCo, numpy, the drives) leaves the collector's scans:
            # a full collection of this heap took ~20 ms, a dozen SYNC periods of silent drives
            gc.collect()
            gc.freeze()
            with rig:
                d0 = rig.drives[0]
                print(f"stewart-hil rig: {len(rig.drives)} drive(s), nodes "
                      f"{','.join(map(str, rig.node_ids))}, on {interface} {channel}; profile "
                      f"{d0.profile_name}, {'lockstep' if d0.lockstep else 'real-time'} "
                      f"watchdog; {'single cylinder' if single_cylinder else 'platform'} plant",
                      flush=True)
                if ready is not None:
                    ready(rig)
                while not stop.wait(0.2):
                    if not rig.running:
                        print("stewart-hil rig: receive thread ended", file=sys.stderr)
                        return 1
            c = rig.counters()
            print(f"stewart-hil rig: stopped after {c['cycles']} SYNC cycles "
                  f"({c['unknown_frames']} unknown, {c['bad_frames']} + "
                  f"{c['drive_bad_length_frames']} malformed frames)", flush=True)
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m drives.rig --config FILE --interface socketcan --channel vcan0``."""
    from stewart_hil.config import load_config
    from stewart_hil.errors import StewartError

    p = argparse.ArgumentParser(prog="stewart-hil rig", description="run the virtual rig: "
                                "emulated CiA 402 drives on the plant")
    p.add_argument("--config", metavar="FILE", help="YAML file merged over the defaults")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[])
    p.add_argument("--interface", help="python-can interface; default can.interface")
    p.add_argument("--channel", help="CAN channel; default can.channel")
    p.add_argument("--single-cylinder", action="store_true",
                   help="one drive on the single-cylinder friction rig")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--lockstep", dest="lockstep", action="store_true", default=None,
                   help="wall-clock SYNC watchdog (drive.lockstep_timeout_s); default run.lockstep")
    g.add_argument("--real-time", dest="lockstep", action="store_false",
                   help="SYNC watchdog of drive.sync_timeout_periods periods")
    args = p.parse_args(argv)
    try:
        cfg = load_config(args.config, list(args.set))
        return run_rig(cfg, args.interface or cfg["can"]["interface"],
                       args.channel or cfg["can"]["channel"], args.single_cylinder,
                       lockstep=args.lockstep)
    except StewartError as exc:
        print(f"stewart-hil rig: {exc}", file=sys.stderr)
        return 2
    except can.CanError as exc:
        print(f"stewart-hil rig: CAN: {exc}", file=sys.stderr)
        return 2
