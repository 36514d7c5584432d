"""The hardware interface in the style of ros2_control: the control law sees legs, never CAN.

One cycle (lockstep)::

    hw.sync()                 # SYNC: the drives sample, send their TPDOs, apply the last RPDO
    hw.wait_tpdos(timeout)    # all synchronous TPDOs of this cycle are in (or the timeout)
    m = hw.read()             # Measurement: leg lengths m, velocities m/s, statuswords, ages
    hw.write(forces_n)        # leg forces N -> per-mille torque (once, via Scaling) -> RPDOs

A real-time loop calls ``read()`` at its deadline instead of ``wait_tpdos`` (the TPDOs of the
previous SYNC are in by then) and ``sync()`` after ``write()``.

Lifecycle (:class:`Lifecycle`): UNCONFIGURED -> ``configure()`` (bus budget, bus, commissioning up
to NMT operational; with ``can.commissioning: verify`` read back instead of written) -> INACTIVE
-> ``activate()`` (CiA 402 to operation enabled) -> ACTIVE;
``deactivate()`` back to INACTIVE; any drive fault (EMCY, statusword fault bit, unexpected boot-up)
or a non-finite force command latches FAULT. Commands reach the drives only when ACTIVE; otherwise
``write()`` sends zero torque. ``close()`` (idempotent, also the context-manager exit) disables the
drives, stops them by NMT and closes the CAN log and the bus on every exit path.
"""

from __future__ import annotations

import collections
import contextlib
import enum
import logging
import math
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Iterator

import can
import numpy as np
from numpy.typing import ArrayLike, NDArray

from stewart_hil import cia402
from stewart_hil.bus.budget import Budget, check_budget, compute_budget
from stewart_hil.bus.commission import Commissioner, HeartbeatMonitor
from stewart_hil.bus.link import CanLink, open_bus
from stewart_hil.bus.pdo import (
    SYNC_COB_ID,
    PdoLayout,
    RpdoPacker,
    RxTable,
    TpdoDecoder,
    command_table,
)
from stewart_hil.bus.trace import Recorder
from stewart_hil.errors import CommsError
from stewart_hil.units import INT16_MAX, Scaling

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

logger = logging.getLogger(__name__)


class Lifecycle(enum.Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"


@dataclass(frozen=True)
class BusEvent:
    """Something a drive (or the master) reported between two reads."""

    kind: str        # "emcy", "fault" (statusword), "bootup", "command" (master-side)
    node: int        # node id (0: the master itself)
    leg: int | None  # leg index of the node
    code: int        # EMCY error code / statusword / 0
    cycle: int       # the master's cycle count when it was seen
    message: str

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True)
class Measurement:
    """What the drives reported, per leg (arrays of length n_legs, SI units).

    ``age_cycles``: cycles since the leg's oldest synchronous TPDO arrived (0 = answered the latest
    SYNC; a leg that never answered has age cycle + 1); ``stale``: age > ``can.stale_cycles``.
    Lengths are NaN for a leg whose position never arrived; velocities / torques / forces are NaN
    where the object is not mapped."""

    cycle: int
    lengths_m: NDArray[np.float64]
    velocities_mps: NDArray[np.float64]
    torques_nm: NDArray[np.float64]
    forces_n: NDArray[np.float64]
    statuswords: NDArray[np.int64]
    age_cycles: NDArray[np.int64]
    stale: NDArray[np.bool_]
    events: tuple[BusEvent, ...]
    lifecycle: Lifecycle

    @property
    def any_stale(self) -> bool:
        return bool(self.stale.any())

    @property
    def faulted(self) -> NDArray[np.bool_]:
        """Per leg: the statusword shows FAULT or FAULT_REACTION_ACTIVE."""
        return (self.statuswords & cia402.SW_FAULT) != 0


def _stderr(line: str) -> None:
    print(line, file=sys.stderr)


class DriveInterface:
    """The six (or n) CiA 402 drives behind one python-can bus."""

    def __init__(self, cfg: "Config", bus: can.BusABC | None = None,
                 log_path: str | Path | None = None,
                 echo: Callable[[str], None] | None = _stderr) -> None:
        self.cfg = cfg
        self.layout = PdoLayout.from_config(cfg)
        self.budget: Budget = compute_budget(cfg, self.layout)
        self.scaling = Scaling.from_config(cfg)
        self.node_ids = self.layout.node_ids
        self.n = len(self.node_ids)
        c = cfg["can"]
        self._stale_cycles = int(c["stale_cycles"])
        self._echo = echo or (lambda line: None)
        self._bus_given = bus
        self._bus: can.BusABC | None = None
        self._log_path = log_path
        self.recorder: Recorder | None = None
        self.link: CanLink | None = None
        self.commissioner: Commissioner | None = None
        self.monitor = HeartbeatMonitor(self.node_ids, self._on_bootup)
        self._state = Lifecycle.UNCONFIGURED
        self._events: collections.deque[BusEvent] = collections.deque()
        self._cycle = 0
        self._fresh = 0
        self._all_in = threading.Event()
        # tables the hot path reads and writes
        self._rx = RxTable(self.layout)
        self._cmd = command_table(self.layout)
        self._expected = len(self.layout.sync_tpdos) * self.n
        self._sync_packers: list[RpdoPacker] = []
        self._event_packers: dict[int, list[RpdoPacker]] = {}
        self._last_sw = [0] * self.n
        self._sdo_sw = [0] * self.n
        self._pos = self._rx.values[cia402.OD_POSITION_ACTUAL]
        self._pos_cobs = [spec.cob_id(node) for node in self.node_ids
                          for spec in self.layout.sync_tpdos
                          if spec.maps(cia402.OD_POSITION_ACTUAL)]
        self._nan = np.full(self.n, np.nan)
        self._nan.setflags(write=False)
        self._l0 = float(self.scaling.length_at_zero_m)
        self._mpc = float(self.scaling.metres_per_count)
        self._fpp = float(self.scaling.force_per_permille)
        self._pos_all_seen = False
        vals = self._rx.values
        self._sw_tab = vals.get(cia402.OD_STATUSWORD)
        self._vel_tab = vals.get(cia402.OD_VELOCITY_ACTUAL)
        self._trq_tab = vals.get(cia402.OD_TORQUE_ACTUAL)
        self._one_sync_tpdo = all(len(c) == 1 for c in self._rx.leg_sync_cobs)
        self._leg_cob = [c[0] if c else -1 for c in self._rx.leg_sync_cobs]
        self.fault_reason: str | None = None
        self._closed = False
        # in-loop enabling (request_enable): last controlword sent per leg and when
        self._enabling = False
        self._en_sent: list[int | None] = [None] * self.n
        self._en_at = [0] * self.n
        self._en_deadline = 0

    # -- properties -----------------------------------------------------------------------------

    @property
    def state(self) -> Lifecycle:
        return self._state

    @property
    def cycle(self) -> int:
        return self._cycle

    @property
    def counters(self) -> dict[str, int]:
        return self.link.counters.as_dict() if self.link is not None else {}

    @property
    def log_path(self) -> Path | None:
        return self.recorder.path if self.recorder is not None else None

    # -- lifecycle ------------------------------------------------------------------------------

    def configure(self) -> None:
        """UNCONFIGURED -> INACTIVE: budget check, bus, CAN log, commissioning to NMT
        operational. Raises ConfigError (budget, period), CommsError / CommsTimeout (a node)."""
        if self._state is not Lifecycle.UNCONFIGURED or self._closed:
            raise CommsError("configure() on a drive interface that is "
                             + ("closed" if self._closed else self._state.value))
        for line in self.budget.lines():
            self._echo(line)
        warning = check_budget(self.cfg, self.budget)   # raises above can.budget_refuse
        if warning:
            self._echo(warning)
            logger.warning(warning)
        c = self.cfg["can"]
        try:
            self._bus = self._bus_given if self._bus_given is not None else open_bus(self.cfg)
            path = self._log_path
            if path is None:
                stamp = time.strftime("%Y%m%d-%H%M%S")
                path = Path(self.cfg["run"]["out_dir"]) / f"can-{stamp}"
            self.recorder = Recorder(path, c["log_format"], str(c["channel"]),
                                     float(c["log_flush_s"]))
            self.link = CanLink(self._bus, self.recorder, burst=bool(self.cfg["can"]["burst"]))
            self._install_handlers()
            self.link.start_reader()
            self.commissioner = Commissioner(self.link, self.cfg, self.layout, self.monitor)
            hb = (int(c["master_node_id"]), self.cfg["drive"]["master_heartbeat_ms"] * 1e-3)
            if c["commissioning"] == "verify":
                # read back, write nothing; the master's heartbeat only once the drives hold
                # the configuration, so a refused start leaves no armed consumer (0x1016) behind
                self.commissioner.verify_all()      # DriveConfigMismatch: one line, exit 2
                self.link.start_heartbeat(*hb)
                self.commissioner.start_all()
            else:
                # the drives' heartbeat consumers (0x1016) watch the master from commissioning on
                self.link.start_heartbeat(*hb)
                self.commissioner.configure_all()
            for i, n in enumerate(self.node_ids):
                self._sdo_sw[i] = self.commissioner.statusword(n)
                self._echo(self.commissioner.reports[n].line())
        except BaseException:
            self._teardown(disable=False)
            raise
        self._state = Lifecycle.INACTIVE

    def activate(self) -> None:
        """INACTIVE (or FAULT) -> ACTIVE: fault reset where needed, then shutdown, switch on,
        enable operation (SDO writes of 0x6040, each confirmed on 0x6041)."""
        if self._state not in (Lifecycle.INACTIVE, Lifecycle.FAULT):
            raise CommsError(f"activate() in state {self._state.value}")
        assert self.commissioner is not None and self.link is not None
        with self._service_mode():
            sws = self.commissioner.enable_all()
        for i, n in enumerate(self.node_ids):
            self._sdo_sw[i] = sws[n]
        self._set_controlword_table(cia402.CW_ENABLE_OPERATION_CMD)
        self._last_sw = [self._sw_now(i) for i in range(self.n)]
        self.fault_reason = None
        self._state = Lifecycle.ACTIVE

    def deactivate(self, quick_stop: bool = False) -> list[str]:
        """ACTIVE/FAULT -> INACTIVE: torque off (disable operation, or quick stop), power stage
        off. Best effort: returns the problems instead of raising."""
        if self._state not in (Lifecycle.ACTIVE, Lifecycle.FAULT) or self.commissioner is None:
            return []
        self._zero_torque()
        with self._service_mode():
            problems = self.commissioner.disable_all(quick_stop)
        self._set_controlword_table(cia402.CW_DISABLE_VOLTAGE if quick_stop
                                    else cia402.CW_SHUTDOWN)
        self._state = Lifecycle.INACTIVE
        return problems

    def request_enable(self) -> None:
        """Enable the drives from inside the cyclic loop: from the next ``write()`` on, each cycle
        sends each drive the controlword that moves it one CiA 402 transition towards operation
        enabled (by the event RPDO mapping 0x6040), judged on its statusword (the event TPDO
        mapping 0x6041), with a fault reset where needed; ACTIVE once all are enabled. SYNC never
        pauses, so no drive's SYNC watchdog can fire meanwhile (``activate()`` pauses it for its
        SDO round trips). Not done within ``can.state_timeout_s`` of cycles: FAULT."""
        if self._state not in (Lifecycle.INACTIVE, Lifecycle.FAULT):
            raise CommsError(f"request_enable() in state {self._state.value}")
        if not self._event_packers.get(cia402.OD_CONTROLWORD) or self._sw_tab is None:
            raise CommsError("request_enable() needs an event RPDO mapping 0x6040 and a TPDO "
                             "mapping 0x6041 (can.pdo)")
        self._enabling = True
        self._en_sent = [None] * self.n
        self._en_at = [self._cycle] * self.n
        period = float(self.cfg["run"]["period_s"])
        self._en_deadline = self._cycle + max(10, int(self.cfg["can"]["state_timeout_s"] / period))

    def sdo_read(self, node: int, index: int, subindex: int, fmt: str, what: str = "") -> int:
        """One SDO upload (``fmt`` u8/i8/u16/i16/u32/i32), with ``can.sdo_timeout_s``; safe in
        cyclic mode (switches to service mode for the round trip)."""
        com = self._require_commissioner()
        with self._service_mode():
            return com.read(node, index, subindex, fmt, what or f"0x{index:04X}")

    def sdo_write(self, node: int, index: int, subindex: int, fmt: str, value: int,
                  what: str = "") -> None:
        """One SDO download; errors are one-line CommsError/CommsTimeout naming node and object."""
        com = self._require_commissioner()
        with self._service_mode():
            com.write(node, index, subindex, fmt, value, what or f"0x{index:04X}")

    def close(self, text_log: bool = True) -> list[str]:
        """Disable, NMT stop, stop the heartbeat and the reader, close the CAN log (in its text
        format with ``text_log``, else its spool is the log) and (if we opened it) the bus.
        Idempotent; safe on every exit path. Returns the problems seen."""
        if self._closed:
            return []
        self._closed = True
        return self._teardown(disable=True, text_log=text_log)

    def commit_log(self) -> None:
        """Hand the frames recorded since the last call to the CAN log's writer process (the
        loop calls this once per cycle, after the cycle's critical path)."""
        if self.recorder is not None:
            self.recorder.commit()

    def _teardown(self, disable: bool, text_log: bool = True) -> list[str]:
        problems: list[str] = []
        try:
            if self.link is not None and self.link.cyclic:
                self.link.leave_cyclic()
            if disable and self.commissioner is not None and self._state is not \
                    Lifecycle.UNCONFIGURED:
                try:
                    if self._state in (Lifecycle.ACTIVE, Lifecycle.FAULT):
                        problems += self.deactivate()
                    problems += self.commissioner.stop_all()
                except Exception as exc:  # never let shutdown mask the log and bus closing
                    problems.append(f"shutdown: {exc}")
        finally:
            if self.link is not None:
                self.link.close()
            if self.recorder is not None:
                try:
                    self.recorder.close(text=text_log)
                except OSError as exc:
                    problems.append(str(exc))
            if self._bus is not None and self._bus_given is None:
                self._bus.shutdown()
            self._bus = None
            self._state = Lifecycle.UNCONFIGURED
        for p in problems:
            logger.warning("%s", p)
        return problems

    def __enter__(self) -> "DriveInterface":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- cyclic mode: the control thread is the bus reader -------------------------------------

    def begin_cyclic(self) -> None:
        """From now on the calling thread reads the bus (inside wait_tpdos/read); the background
        reader is stopped first, so there is exactly one reader."""
        self._require_link().enter_cyclic()

    def take_heartbeat(self) -> None:
        """From now on (the loop's first cycle) the control thread sends the master's heartbeat
        (the link's heartbeat thread stops): the only thread of the master that runs."""
        self._require_link().take_heartbeat()

    def end_cyclic(self) -> None:
        if self.link is not None and self.link.cyclic:
            self.link.leave_cyclic()

    @contextlib.contextmanager
    def cyclic(self) -> Iterator["DriveInterface"]:
        self.begin_cyclic()
        try:
            yield self
        finally:
            self.end_cyclic()

    @contextlib.contextmanager
    def _service_mode(self) -> Iterator[None]:
        """Blocking SDO work needs the reader thread: leave cyclic mode for its duration."""
        link = self._require_link()
        was = link.cyclic
        if was:
            link.leave_cyclic()
        try:
            yield
        finally:
            if was:
                link.enter_cyclic()

    # -- the hot path ---------------------------------------------------------------------------

    def sync(self) -> int:
        """Start a cycle: send SYNC (COB-ID 0x080, no data). Returns the new cycle number."""
        link = self._require_link()
        if link.cyclic:
            link.pump(0.0)  # late frames of the last cycle keep that cycle's stamp
        self._cycle += 1
        self._fresh = 0
        if not link.cyclic:
            self._all_in.clear()
        link.send(SYNC_COB_ID, b"")
        if link.synchronous:
            link.pump(0.0)  # in-process peers answered inside send(): every TPDO is here now
        return self._cycle

    def wait_tpdos(self, timeout: float) -> bool:
        """Lockstep: return True once every synchronous TPDO of this cycle has arrived, False when
        ``timeout`` (s) expires first."""
        if self._fresh >= self._expected:
            return True
        link = self._require_link()
        if not link.cyclic:
            return self._all_in.wait(timeout)
        recv = link.bus.recv
        dispatch = link.dispatch
        deadline = time.perf_counter() + timeout
        while self._fresh < self._expected:
            rest = deadline - time.perf_counter()
            if rest <= 0:
                return False
            msg = recv(rest)
            if msg is None:
                return False
            dispatch(msg)
        return True

    def read(self) -> Measurement:
        """The latest values of every leg, converted to SI once, with ages and events."""
        link = self._require_link()
        if link.cyclic:
            link.pump(0.0)
        cycle = self._cycle
        stamp = self._rx.stamp
        if self._one_sync_tpdo:
            ages = np.array([cycle - stamp[c] for c in self._leg_cob], dtype=np.int64)
        else:
            ages = np.array([cycle - min(stamp[c] for c in cobs)
                             for cobs in self._rx.leg_sync_cobs], dtype=np.int64)
        sc = self.scaling
        lengths = self._l0 + np.array(self._pos, dtype=float) * self._mpc  # counts_to_length
        if not self._pos_all_seen:
            never = np.array([stamp[c] < 0 for c in self._pos_cobs])
            self._pos_all_seen = not never.any()
            lengths[never] = np.nan
        sw_tab = self._sw_tab
        sw_list = list(self._sdo_sw) if sw_tab is None else \
            [w if w else d for w, d in zip(sw_tab, self._sdo_sw)]
        if sw_list != self._last_sw:
            self._check_statuswords(sw_list, cycle)
        events: tuple[BusEvent, ...] = ()
        q = self._events
        if q:
            got = []
            while q:
                got.append(q.popleft())
            events = tuple(got)
        vel, trq = self._vel_tab, self._trq_tab
        nan = self._nan            # read-only: objects the layout does not map
        return Measurement(
            cycle=cycle,
            lengths_m=lengths,
            velocities_mps=sc.counts_per_s_to_velocity(vel) if vel is not None else nan,
            torques_nm=sc.permille_to_torque(trq) if trq is not None else nan,
            forces_n=sc.permille_to_force(trq) if trq is not None else nan,
            statuswords=np.array(sw_list, dtype=np.int64),
            age_cycles=ages,
            stale=ages > self._stale_cycles,
            events=events,
            lifecycle=self._state,
        )

    def write(self, forces_n: ArrayLike) -> bool:
        """Leg forces in N -> per-mille torque (Scaling, rounded and clipped to INTEGER16) -> the
        synchronous RPDOs. Only when ACTIVE; otherwise zero torque is sent. A non-finite force is
        never sent: zero torque goes out instead, a "command" event is raised and, when ACTIVE, the
        interface latches FAULT and requests a quick stop. Returns True iff ``forces_n`` was sent
        as given."""
        link = self._require_link()
        f = np.asarray(forces_n, dtype=float)
        if f.shape != (self.n,):
            raise ValueError(f"write() expects {self.n} leg forces, got shape {f.shape}")
        tq = self._cmd[cia402.OD_TARGET_TORQUE]
        ok = False
        if not math.isfinite(f.dot(f)) and not np.isfinite(f).all():
            bad = [int(i) + 1 for i in np.flatnonzero(~np.isfinite(f))]
            msg = f"non-finite force command on leg(s) {bad}: zero torque sent instead"
            self._events.append(BusEvent("command", 0, None, 0, self._cycle, msg))
            tq[:] = [0] * self.n
            if self._state is Lifecycle.ACTIVE:
                self._latch_fault(msg, quick_stop=True)
        elif self._state is Lifecycle.ACTIVE:
            # Scaling.force_to_permille, per value: round half to even like np.rint, clipped
            fpp = self._fpp
            tq[:] = [max(-INT16_MAX, min(INT16_MAX, round(v / fpp))) for v in f.tolist()]
            ok = True
        else:
            tq[:] = [0] * self.n
        send = link.send
        with link.burst():
            for p in self._sync_packers:
                send(p.cob_id, p.data())
        if self._enabling:
            self._step_enable()
        return ok

    def quick_stop(self, reason: str = "quick stop requested") -> None:
        """Latch FAULT (if not latched already) and send the quick-stop controlword to every
        drive by the event RPDO (hot-path safe), whatever latched the fault first."""
        self._latch_fault(reason)
        self._send_controlword(cia402.CW_QUICK_STOP)

    @property
    def synchronous(self) -> bool:
        """Cyclic mode on a bus whose peers answer inside ``send()`` (an in-process rig): after
        ``sync()`` every TPDO that will come for this SYNC is in, and one that is not is missing
        (no wait can bring it)."""
        return self.link is not None and self.link.synchronous

    @property
    def fresh_tpdos(self) -> int:
        """How many synchronous TPDOs of the current cycle have arrived so far."""
        return self._fresh

    # -- internals ------------------------------------------------------------------------------

    def _require_link(self) -> CanLink:
        if self.link is None:
            raise CommsError("the drive interface is not configured (call configure())")
        return self.link

    def _install_handlers(self) -> None:
        link = self.link
        assert link is not None
        rx = self._rx
        for leg, node in enumerate(self.node_ids):
            for spec in self.layout.tpdos:
                dec = TpdoDecoder(spec, node, leg, rx)
                link.set_fast(dec.cob_id, dec.length,
                              self._sync_handler(dec) if spec.synchronous else dec.decode)
            for spec in self.layout.rpdos:
                p = RpdoPacker(spec, node, leg, self._cmd)
                if spec.synchronous:
                    self._sync_packers.append(p)
                else:
                    for e in spec.entries:
                        self._event_packers.setdefault(e.index, []).append(p)
            link.watch(cia402.COB_EMCY + node, self._on_emcy)

    def _require_commissioner(self) -> Commissioner:
        if self.commissioner is None:
            raise CommsError("the drive interface is not configured (call configure())")
        return self.commissioner

    def _step_enable(self) -> None:
        """One cycle of request_enable(): a controlword to every drive not yet enabled, sent
        when it differs from the last one sent to that drive (or that one is 20 cycles old)."""
        target = cia402.State.OPERATION_ENABLED
        cws = self._cmd[cia402.OD_CONTROLWORD]
        packers = self._event_packers[cia402.OD_CONTROLWORD]
        done = 0
        for i in range(self.n):
            state = cia402.decode_state(self._sw_now(i))
            if state is target:
                done += 1
                continue
            cw = cia402.controlword_towards(state, target)
            last = self._en_sent[i]
            if cw == cia402.CW_FAULT_RESET and (last is None or last & cia402.CW_FAULT_RESET_BIT):
                cw = cia402.CW_DISABLE_VOLTAGE    # bit 7 low first: the reset is its 0 -> 1 edge
            if cw != last or self._cycle - self._en_at[i] >= 20:
                cws[i] = cw
                self._en_sent[i] = cw
                self._en_at[i] = self._cycle
                for p in packers:
                    if p.leg == i:
                        self.link.send(p.cob_id, p.data())  # type: ignore[union-attr]
        if done == self.n:
            self._enabling = False
            cws[:] = [cia402.CW_ENABLE_OPERATION_CMD] * self.n
            self._last_sw = [self._sw_now(i) for i in range(self.n)]
            self.fault_reason = None
            self._state = Lifecycle.ACTIVE
        elif self._cycle > self._en_deadline:
            self._enabling = False
            i = next(i for i in range(self.n)
                     if cia402.decode_state(self._sw_now(i)) is not target)
            self._state = Lifecycle.INACTIVE   # so that the fault latches
            self._latch_fault(f"node {self.node_ids[i]}: statusword "
                              f"{cia402.state_name(self._sw_now(i))} did not reach "
                              f"OPERATION_ENABLED within can.state_timeout_s of cycles")

    def _sync_handler(self, dec: TpdoDecoder) -> Callable[[bytearray], None]:
        decode = dec.decode
        cob = dec.cob_id
        stamp = self._rx.stamp

        def on_tpdo(data: bytearray) -> None:
            decode(data)
            if stamp[cob] != self._cycle:
                stamp[cob] = self._cycle
                self._fresh += 1
                if self._fresh == self._expected and not self.link.cyclic:  # type: ignore
                    self._all_in.set()      # service mode: wait_tpdos waits on the event

        return on_tpdo

    def _sw_now(self, i: int) -> int:
        """Leg ``i``'s statusword: from the TPDO once one arrived, else the last SDO read."""
        sw = self._sw_tab
        return sw[i] if sw is not None and sw[i] else self._sdo_sw[i]

    def _check_statuswords(self, sws: list[int], cycle: int) -> None:
        for i, sw in enumerate(sws):
            if sw & cia402.SW_FAULT and not self._last_sw[i] & cia402.SW_FAULT:
                node = self.node_ids[i]
                msg = f"node {node}: statusword {cia402.state_name(sw)}"
                self._events.append(BusEvent("fault", node, i, sw, cycle, msg))
                self._latch_fault(msg)
            self._last_sw[i] = sw

    def _on_emcy(self, can_id: int, data: bytearray, timestamp: float) -> None:
        node = can_id - cia402.COB_EMCY
        if len(data) < 3:
            return
        code = data[0] | data[1] << 8
        leg = self.node_ids.index(node)
        msg = cia402.emcy_text(node, code, data[2])
        self._events.append(BusEvent("emcy", node, leg, code, self._cycle, msg))
        if code != cia402.EMCY_NO_ERROR:
            self._latch_fault(msg)

    def _on_bootup(self, node: int, timestamp: float) -> None:
        if self._state is Lifecycle.UNCONFIGURED:
            return  # expected while commissioning
        msg = f"node {node}: unexpected boot-up (the drive reset and lost its configuration)"
        self._events.append(BusEvent("bootup", node, self.node_ids.index(node), 0, self._cycle,
                                     msg))
        self._latch_fault(msg)

    def _latch_fault(self, reason: str, quick_stop: bool = False) -> None:
        was = self._state
        if was in (Lifecycle.ACTIVE, Lifecycle.INACTIVE):
            self._state = Lifecycle.FAULT
            self.fault_reason = reason
            logger.error("drive interface fault: %s", reason)
            if quick_stop and was is Lifecycle.ACTIVE:
                self._send_controlword(cia402.CW_QUICK_STOP)

    def _set_controlword_table(self, cw: int) -> None:
        tab = self._cmd.get(cia402.OD_CONTROLWORD)
        if tab is not None:
            tab[:] = [cw] * self.n

    def _send_controlword(self, cw: int) -> None:
        """Send ``cw`` to every drive by the event RPDO that maps 0x6040 (if any)."""
        self._set_controlword_table(cw)
        if self.link is None:
            return
        for p in self._event_packers.get(cia402.OD_CONTROLWORD, []):
            self.link.send(p.cob_id, p.data())

    def _zero_torque(self) -> None:
        tq = self._cmd[cia402.OD_TARGET_TORQUE]
        tq[:] = [0] * self.n
