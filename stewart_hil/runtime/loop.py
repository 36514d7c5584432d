"""The controller process: commission, move to start, run the motion, stop; one record.

:func:`run` is the lifecycle (in the manner of the ros2_control controller manager): everything
that can refuse does so before anything moves (exit status 2), then :class:`CycleLoop` runs, then
one stop path and one record, whatever ended the loop. The loop is a small state machine of
:class:`Phase` states with one cycle::

    [real time: wait for the absolute deadline]   SYNC
    [real time: the last cycle's FK, checks and record row, while the TPDOs are on their way]
    wait for this SYNC's TPDOs (the pacing decides how: runtime.pacing)
    m = hw.read()                 leg lengths (m), statuswords, ages, events
    u = controller.update(k, y)   leg forces (N); the law sees no CAN, no clock, no files
    hw.write(u)                   per-mille torque RPDOs (applied by the drives on the next SYNC)
    [lockstep: FK of the measured legs (warm-started), safety checks, one record row]

The difference between real time and lockstep lives in one place, the pacing object
(:class:`~stewart_hil.runtime.pacing.RealtimePacing`, :class:`~stewart_hil.runtime.pacing.
LockstepPacing`). In real time the last step of cycle k runs in cycle k + 1, right after its
SYNC, while the TPDOs are on their way (time the loop would only wait): the critical path of a
cycle is SYNC -> TPDOs -> read -> law -> RPDOs. A fault those checks find gives zero force in
cycle k + 1 and the safe stop (quick stop) at the top of cycle k + 2, one cycle later than in
lockstep.

Phases (the ``phase`` column of run.csv): ENABLE (the drives walk the CiA 402 machine inside the
loop, SYNC never pauses, zero torque) -> START (the move from the measured pose to the motion's
start) -> MOTION -> STOP (a smooth ramp to hold, on the end of the motion, ``--cycles``,
Ctrl-C/SIGTERM) -> HOLD -> done; from any of them SAFE_STOP (any fault
:class:`~stewart_hil.runtime.safety.SafetyMonitor` reports, or an error in the loop: quick stop of
every drive at once, SYNC cycles go on with zero torque until every drive that still answers
shows its torque off, at most ``drive.quick_stop_max_s``). Before the loop, a few SYNC cycles
with the drives disabled (every TPDO must answer; the legs within their soft limits), FK to the
current pose, the move to the start planned and checked, the PDO maps read back.

Then 402 disable and NMT stop, the record (run.bin streamed during the run, run.json with the
reason, run.csv and plots for short runs) and the CAN log are closed. Exit status: 0 normal, 1
safe stop, 2 refused (raised; the CLI prints one line), 128 + n when signal n stopped the run.
docs/safety.md lists every reaction, docs/runtime.md the timing.
"""

from __future__ import annotations

import enum
import json
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from stewart_hil import cia402
from stewart_hil.errors import CommsError, StewartError
from stewart_hil.runtime.pacing import (
    LockstepPacing,
    RealtimePacing,
    RealtimeReport,
    apply_realtime,
    release_realtime,
)
from stewart_hil.runtime.quality import WindowSamples
from stewart_hil.runtime.record import Distribution, LegErrors, PoseErrors, RunRecord
from stewart_hil.runtime.safety import (
    FLAG_BAD_FRAME,
    FLAG_TX_ERROR,
    TORQUE_OFF_STATES,
    SafeStop,
    SafetyMonitor,
    check_interface,
    check_start_legs,
    exit_code_for_signal,
    jsonable_events,
    verify_pdo_maps,
)
from stewart_hil.units import pose_to_report

if TYPE_CHECKING:
    import can

    from stewart_hil.config.loader import Config


class Phase(enum.IntEnum):
    """The loop's states; the values are the ``phase`` column of run.csv."""

    START = 0        # the move to the start (the motion's first rows follow)
    MOTION = 1
    STOP = 2         # the smooth ramp to hold
    HOLD = 3
    SAFE_STOP = 4
    ENABLE = 5


PHASES = {p.name.lower(): int(p) for p in Phase}
N_LEGS = 6


def record_columns() -> list[str]:
    cols = ["cycle", "t", "phase"]
    for name in ("q_d", "q", "y_d", "y", "u", "fc_hat", "fv_hat", "fl_hat"):
        cols += [f"{name}{i}" for i in range(N_LEGS)]
    cols += ["fk_ok", "fk_iter", "max_age", "status", "lateness_s", "compute_s",
             "tpdo_latency_s", "rpdo_send_s", "cycle_s", "window"]
    # appended by the safety work: the SYNC count (the fault injectors' cycle), flags
    # (runtime.safety.FLAG_*), and the age of each leg's TPDO in cycles
    cols += ["sync", "flags"] + [f"age{i}" for i in range(N_LEGS)]
    # each drive's statusword as the master saw it in that cycle
    cols += [f"sw{i}" for i in range(N_LEGS)]
    return cols


_COLS = {c: i for i, c in enumerate(record_columns())}


def _span(prefix: str) -> slice:
    i = _COLS[f"{prefix}0"]
    return slice(i, i + N_LEGS)


_Q_D, _Q, _Y_D, _Y, _U = _span("q_d"), _span("q"), _span("y_d"), _span("y"), _span("u")
_FC, _FV, _FL, _AGE, _SW = (_span("fc_hat"), _span("fv_hat"), _span("fl_hat"), _span("age"),
                            _span("sw"))
(_CYCLE, _T, _PHASE, _FK_OK, _FK_ITER, _MAX_AGE, _STATUS, _LATE, _COMPUTE, _TPDO_LAT, _RPDO_SEND,
 _CYCLE_S, _WINDOW, _SYNC, _FLAGS) = (_COLS[c] for c in (
     "cycle", "t", "phase", "fk_ok", "fk_iter", "max_age", "status", "lateness_s", "compute_s",
     "tpdo_latency_s", "rpdo_send_s", "cycle_s", "window", "sync", "flags"))


@dataclass
class RunOptions:
    trajectory: str = "roll"
    controller: str = "RJTSC"
    lockstep: bool = False
    out_dir: Path | None = None
    dry_run: bool = False
    live: bool = False
    #: serve the live view in Foxglove here (``--monitor``: stewart_hil.monitor.live)
    monitor: Any = None
    #: run.mcap (stewart_hil.monitor.mcap): None: as ``run.record.mcap`` says; False: not
    #: written (campaigns, as ``text=False``; ``stewart-hil export`` writes it)
    mcap: bool | None = None
    max_cycles: int | None = None      # stop (smoothly) after this many cycles: tests, benches
    hold_s: float = 0.1                # hold after the stop ramp before disabling
    #: real time: wait for the TPDOs up to this fraction of T (None: run.tpdo_wait_fraction)
    tpdo_wait_fraction: float | None = None
    handle_signals: bool = True
    plots: bool = True
    #: run.csv and the CAN log in its text format at close: None: when the run is no longer
    #: than run.record.text_max_s; True/False: always/never (run.bin and the CAN spool stay)
    text: bool | None = None
    fault_hook: Callable[[int], None] | None = None   # called every cycle (fault campaigns)
    # -- safety and fault injection (docs/safety.md) --
    #: fault spec for the bus run() opens itself (compact string, docs/faults.md); None: the
    #: configuration's faults: section. Ignored when a bus is passed in (the caller wraps it).
    faults: str | None = None
    #: (side, FaultyBus) pairs whose injected-fault logs go into run.json
    injectors: list[tuple[str, Any]] = field(default_factory=list)
    #: lockstep on a bus that cannot answer inside send() (another process): wait this long
    #: for the first TPDO of a cycle, then as long as frames keep coming at most
    #: ``lockstep_gap_s`` apart (a missing TPDO costs one gap, not a timeout)
    lockstep_first_s: float = 0.5
    lockstep_gap_s: float = 0.02
    #: a leg that moves more than this times the cylinder's speed limit in one cycle is an
    #: implausible measurement (safe stop)
    leg_rate_margin: float = 1.5
    #: SYNC cycles with the drives disabled before enabling (all TPDOs must answer)
    pre_cycles: int = 3
    verify_maps: bool = True           # read every PDO map back before enabling


@dataclass
class RunResult:
    exit_code: int
    out_dir: Path
    summary: dict[str, Any] = field(default_factory=dict)


class _StopRequest:
    def __init__(self) -> None:
        self.reason: str | None = None
        self.fault: bool = False
        self.safe: SafeStop | None = None
        #: ``listener(cycle or None, fault, text)`` on every new reason (the monitor's events)
        self.listener: Callable[[int | None, bool, str], None] | None = None

    def request(self, reason: str, fault: bool = False) -> None:
        if self.reason is None or (fault and not self.fault):
            self.reason = reason
            self.fault = fault or self.fault
            self._tell(None, self.fault, f"stop requested: {reason}")

    def safe_stop(self, s: SafeStop) -> None:
        if self.safe is None:
            self.safe = s
            self.reason = f"safe stop: {s.message}"
            self.fault = True
            self._tell(s.cycle, True, s.line())

    def _tell(self, cycle: int | None, fault: bool, text: str) -> None:
        if self.listener is not None:
            try:
                self.listener(cycle, fault, text)
            except Exception:  # noqa: BLE001 - a view must never break a stop
                pass


def _default_out_dir(cfg: "Config", opts: RunOptions) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    base = Path(cfg["run"]["out_dir"])
    out = base / f"{stamp}-{Path(opts.trajectory).stem}-{opts.controller}"
    n = 1
    while out.exists():
        n += 1
        out = base / f"{stamp}-{Path(opts.trajectory).stem}-{opts.controller}-{n}"
    return out


def run(cfg: "Config", opts: RunOptions, *, bus: "can.BusABC | None" = None,
        echo: Callable[[str], None] = print,
        accounts: Callable[[], dict[str, float]] | None = None) -> RunResult:
    """Run one motion with one controller against the drives behind ``bus`` (or the bus of
    ``can.interface``/``can.channel``). Configuration errors and refusals before motion raise
    (one line); everything after the drives are enabled ends in a record and an exit code.
    ``accounts()``: seconds an in-process rig spent so far, by part (its ``_inside_master``
    share is taken out of the drive interface's time), for ``timing.parts_us``."""
    from stewart_hil.bus.hardware import DriveInterface
    from stewart_hil.control.laws import make_controller
    from stewart_hil.model import Model, forward_kinematics
    from stewart_hil.trajectory import load_trajectory, move, prepare
    from stewart_hil.trajectory.table import concat

    period = float(cfg["run"]["period_s"])
    model = Model.from_config(cfg)
    # -- everything checked before anything moves ---------------------------------------------
    motion = load_trajectory(opts.trajectory, cfg)
    motion_table = prepare(motion, cfg, model)       # the motion itself within the workspace
    controller = make_controller(opts.controller, cfg, model)
    injectors = list(opts.injectors)
    own_bus = None
    if bus is None:
        from stewart_hil.inject import as_plan, plan_from_config

        plan = as_plan(opts.faults, source="--faults") if opts.faults is not None \
            else plan_from_config(cfg)
        check_interface(cfg)
        if plan:
            from stewart_hil.bus.link import open_bus
            from stewart_hil.inject import wrap

            own_bus = bus = wrap(open_bus(cfg), plan)
            injectors.append(("master", own_bus))
    out_dir = Path(opts.out_dir) if opts.out_dir is not None else _default_out_dir(cfg, opts)
    out_dir.mkdir(parents=True, exist_ok=True)

    hw = DriveInterface(cfg, bus=bus, log_path=out_dir / "can", echo=echo)
    stop = _StopRequest()
    rt_report = RealtimeReport()
    loop: CycleLoop | None = None
    record: RunRecord | None = None
    mcap_proc: Any = None
    stop_events: list[tuple[int, int, str]] = []
    event_ring: Any = None
    if opts.monitor is not None:
        from stewart_hil.monitor.channels import EVENT
        from stewart_hil.spool import Ring

        event_ring = Ring(EVENT.size, 256, name="events")
    mcap_mode = "never"
    sync0 = 0
    monitor: Any = None
    stats = RunStats(cfg)
    old_handlers: dict[int, Any] = {}
    summary: dict[str, Any] = {}
    acc0: dict[str, float] = {}
    pending: BaseException | None = None
    refusal: BaseException | None = None
    problems: list[str] = []
    final_states: dict[str, str | None] = {}
    t_end = math.nan

    def on_signal(signum: int, _frame: Any) -> None:
        stop.request(f"signal {signal.Signals(signum).name}")

    if opts.handle_signals and threading.current_thread() is threading.main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):   # from here on a signal only asks to stop
            old_handlers[s] = signal.signal(s, on_signal)
    try:
        hw.configure()                               # budget, commissioning (raises: exit 2)
        if opts.verify_maps and cfg.get("can.commissioning") != "verify":
            verify_pdo_maps(hw)      # what was written, read back (verify mode read it all)
        hw.begin_cyclic()
        pacing: RealtimePacing | LockstepPacing = LockstepPacing(
            opts.lockstep_first_s, opts.lockstep_gap_s) if opts.lockstep else RealtimePacing(
            period, float(cfg["run"]["spin_s"]),
            (opts.tpdo_wait_fraction if opts.tpdo_wait_fraction is not None
             else float(cfg["run"]["tpdo_wait_fraction"])) * period,
            adaptive=bool(cfg["run"]["spin_adaptive"]),
            tolerance=float(cfg["run"]["spin_tolerance_s"]))
        # -- a few SYNCs with the drives disabled: every TPDO answers, the legs are measured --
        y0 = _pre_cycles(hw, opts)
        check_start_legs(cfg, y0)
        fk0 = forward_kinematics(model, y0, np.zeros(6))
        if not fk0.ok:
            raise StewartError(f"forward kinematics of the initial leg lengths "
                               f"{np.round(y0, 4).tolist()} failed: {fk0.reason}")
        q0 = fk0.q
        echo("initial pose     " + " ".join(f"{v:.3f}" for v in pose_to_report(q0))
             + "  (mm, deg)")
        move_s = float(cfg["run"]["move_to_start_s"])
        # the move is workspace-checked too, against the bare limits: it starts where the
        # platform happens to rest, which may be inside the motion's margin. Only the move is
        # computed here (the drives' heartbeat consumers run from now on: no long computation)
        bare = cfg.with_overrides(["control.workspace.leg_margin_m=0"])
        table = concat(prepare(move(q0, motion.start_pose, move_s), bare, model), motion_table,
                       name=f"{motion.name} with move-to-start")
        controller.reset(table, y0=y0)
        if stop.reason is not None:          # a signal during the start-up: nothing moved
            raise KeyboardInterrupt
        record = RunRecord(out_dir, record_columns(), stats.update)
        # the stop's reasons, for the monitor (a small ring it maps) and run.mcap (at finish):
        # the one thing a view needs that the rows do not hold; cold path, never per cycle
        stop.listener = _stop_listener(stop_events, lambda: loop.cycle if loop is not None
                                       else 0, event_ring)
        mcap_mode = _mcap_mode(cfg, opts)
        sync0 = int(hw.cycle)
        if mcap_mode == "during":
            mcap_proc = _start_mcap(cfg, opts, hw, record, period, sync0)
        monitor = _start_monitor(cfg, opts, hw, record, echo, event_ring)   # ConfigError
        rt_report = apply_realtime(cfg["run"]["realtime"], enable=not opts.lockstep)
        for line in rt_report.lines():
            echo(f"realtime         {line}")
        if opts.dry_run:
            echo("drives           left disabled: dry run, torques recorded, not sent")
        loop = CycleLoop(bare, opts, hw, controller, model, table, record, stop, pacing, q0, y0,
                         echo)
        acc0 = accounts() if accounts is not None else {}   # the loop's share only
        from stewart_hil.runtime.live import LiveView

        with LiveView(opts.live, f"{opts.trajectory} / {opts.controller}", record,
                      hw.budget.fraction, period, float(cfg["run"]["late_fraction"])):
            loop.run()
    except KeyboardInterrupt:
        stop.request("interrupted")
    except Exception as exc:  # noqa: BLE001 - every error after commissioning ends in a record
        if record is None or loop is None or not loop.moving:   # refused: nothing moved
            refusal = exc
            if record is None:
                _close_quietly(hw)
                if own_bus is not None:
                    own_bus.shutdown()
                raise
            stop.request(f"refused: {exc}")
        else:
            s = SafeStop("error", f"{type(exc).__name__}: {exc}" if not isinstance(
                exc, StewartError) else str(exc), loop.cycle, loop.sync, loop.cycle * period)
            stop.safe_stop(s)
            echo(s.line())
            if not isinstance(exc, StewartError):
                pending = exc   # a bug: re-raised (with its traceback) once all is closed
    finally:
        t_end = time.perf_counter()
        acc1 = accounts() if accounts is not None and loop is not None else {}
        release_realtime()
        for s_, h in old_handlers.items():
            signal.signal(s_, h)
        if loop is not None:
            loop.close_row()
        if monitor is not None:
            monitor.stop()          # it publishes the rows it has not read yet, then ends
        text = opts.text if opts.text is not None else (
            record is not None and record.n * period <= float(cfg["run"]["record"]["text_max_s"]))
        if mcap_mode == "close" and record is not None and mcap_proc is None and \
                record.n * period <= float(cfg["run"]["record"]["text_max_s"]):
            # no deadline any more: run.mcap is written while the run shuts down and closes
            mcap_proc = _start_mcap(cfg, opts, hw, record, period, sync0)
        try:
            if hw.state.value in ("active", "fault"):
                problems += hw.deactivate(quick_stop=stop.fault)
            hw.end_cyclic()
            if record is not None:
                final_states = _final_states(hw, problems)
        finally:
            hw.end_cyclic()
            problems += hw.close(text_log=bool(text))
            if own_bus is not None:
                own_bus.shutdown()
            if record is not None:
                summary = _summary(cfg, opts, hw, controller, stats, record, stop, loop,
                                   rt_report, problems, final_states, injectors)
                if loop is not None:
                    summary["timing"].update(_parts(loop, acc0, acc1))
                summary["exit_code"] = _exit_code(stop, refusal)
                record.close(summary, text=bool(text), on_rows_final=lambda: _finish_mcap(
                    mcap_proc, mcap_mode, stop_events))
                if opts.plots:
                    _plots(out_dir, period, f"{opts.trajectory} / {opts.controller}")
                summary["close_s"] = time.perf_counter() - t_end
        if event_ring is not None:
            event_ring.close()
    if pending is not None:
        raise pending
    if refusal is not None:
        raise refusal
    return RunResult(_exit_code(stop, refusal), out_dir, summary)


class CycleLoop:
    """The cyclic phase of a run as a state machine: :meth:`step` is one transition (if due) and
    one cycle (:meth:`cycle`: read -> update -> write -> record). :meth:`run` steps until done."""

    def __init__(self, cfg: "Config", opts: RunOptions, hw: Any, controller: Any, model: Any,
                 table: Any, record: RunRecord, stop: _StopRequest,
                 pacing: RealtimePacing | LockstepPacing, q0: np.ndarray, y0: np.ndarray,
                 echo: Callable[[str], None]) -> None:
        from stewart_hil.model import ForwardKinematicsTracker

        self.cfg = cfg
        self.opts = opts
        self.hw = hw
        self.controller = controller
        self.model = model
        self.record = record
        self.stop = stop
        self.pacing = pacing
        self.echo = echo
        #: the measured pose, cycle after cycle (warm, chord Newton: model.kinematics)
        self._fk = ForwardKinematicsTracker(model, q0, tol=1e-10, max_iter=8)
        self.period = float(cfg["run"]["period_s"])
        self.table = table
        self.n_cycles = len(table) if opts.max_cycles is None else min(len(table),
                                                                        opts.max_cycles)
        self.hold_n = int(math.ceil(opts.hold_s / self.period))
        self.qs_n = _quick_stop_cycles(cfg)
        self.stale_limit = int(cfg["can"]["stale_cycles"])
        #: the first row of the motion (the move's table minus its end point: table.concat)
        self.motion_start = int(math.ceil(float(cfg["run"]["move_to_start_s"]) / self.period
                                          - 1e-9))
        self.enabled = not opts.dry_run           # the drives are enabled by this run
        self.monitor = SafetyMonitor(
            cfg, hw.node_ids, rate_margin=opts.leg_rate_margin, enabled=self.enabled,
            not_sent_reason=lambda: f"drive interface {hw.state.value}: {hw.fault_reason}")
        self.counters = hw.link.counters
        self.monitor.arm(y0, self.counters.tx_errors,
                         self.counters.bad_length + self.counters.unknown_id)
        self.events: list[dict[str, Any]] = []
        self._law = controller.record()           # views of the law's arrays (updated in place)
        self._per_leg = len(hw.layout.sync_tpdos)
        self._zeros = np.zeros(N_LEGS)
        # -- state --
        self.phase = Phase.ENABLE if self.enabled else Phase.START
        self.moving = not self.enabled            # the drives enabled (or a dry run began)
        self.done = False
        self.k = 0                                # row of the active table
        self.cycle = 0                            # loop cycle (record row)
        self.sync = 0                             # hw.cycle of the current cycle
        self.sync0 = hw.cycle                     # hw.cycle before the first loop cycle
        self.hold_left = self.hold_n
        self.safe_left = 0
        self.safe_cycles = 0
        self.expect: int | None = None            # safe stop, silent legs: TPDOs to expect
        self.row_open = False                     # a row begun, not finished (on errors)
        self._pending: tuple[Any, ...] | None = None   # real time: the row finished next cycle
        #: seconds per part of the cycles so far (``timing.parts_us`` of run.json): ``hw`` is
        #: the drive interface's calls (SYNC, TPDO wait, read, write), anything an in-process rig
        #: does inside them included
        self.parts = dict.fromkeys(("hw", "control", "forward_kinematics", "safety", "record"),
                                   0.0)
        self.wall_s = 0.0                         # from the first cycle to the loop's end
        self.cpu_s = 0.0                          # the process's CPU over the same span

    # -- the state machine ----------------------------------------------------------------------

    @property
    def stopping(self) -> bool:
        return self.phase in (Phase.STOP, Phase.HOLD)

    @property
    def safe(self) -> bool:
        return self.phase is Phase.SAFE_STOP

    def run(self) -> None:
        self.hw.take_heartbeat()                  # no thread of the master runs from now on
        if self.enabled:
            self.monitor.enabled = False
            self.hw.request_enable()              # the drives walk CiA 402 inside the loop
        self.pacing.start()
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            while not self.done:
                self.step()
        finally:
            self.wall_s = time.perf_counter() - t0
            self.cpu_s = time.process_time() - c0
            if self._pending is not None:   # real time: the last row, no checks, the record
                try:
                    self.flush_pending(check=False)
                except Exception:  # noqa: BLE001 - already leaving; the first error is the one
                    pass

    def step(self) -> None:
        """The transition due before this cycle, then the cycle (unless the loop is done)."""
        stop = self.stop
        if self.phase is Phase.ENABLE:
            state = self.hw.state.value
            if state == "active":
                self._enter_start()
            elif state == "fault":
                raise CommsError(f"enabling the drives failed: {self.hw.fault_reason}")
            elif stop.reason is not None:
                self.done = True                  # a signal while enabling: nothing moved yet
                return
        if stop.reason is not None and not self.safe and (stop.fault or not self.stopping):
            if stop.fault or not self._enter_stop():
                self._enter_safe_stop()
                if self.done:
                    return
        if not self.stopping and not self.safe and self.k >= self.n_cycles:
            stop.request("end of motion" if self.n_cycles >= len(self.table) else
                         f"cycle limit ({self.n_cycles} cycles)")
            return                                # the stop ramp is entered next step
        if self.stopping and self.k >= len(self.table):
            if self.hold_left <= 0:
                self.done = True
                return
            self.hold_left -= 1
            self.phase = Phase.HOLD
        self.cycle_once()

    def _enter_start(self) -> None:
        self.moving = True
        self.monitor.enabled = True
        self.phase = Phase.START
        self.echo(f"drives           operation enabled (CST) after {self.cycle} cycles")

    def _enter_stop(self) -> bool:
        """One stop path: a smooth ramp to hold from the current desired state. False when the
        ramp is refused (then it is a safe stop)."""
        from stewart_hil.trajectory import prepare, stop_from

        kk = min(self.k, len(self.table) - 1)
        tab = self.table
        seg = stop_from(tab.q_d[kk], tab.q_d_dot[kk], tab.q_d_ddot[kk],
                        float(self.cfg["run"]["stop_ramp_s"]))
        try:
            table = prepare(seg, self.cfg, self.model)
        except StewartError as exc:
            s = SafeStop("stop_ramp", f"stop ramp refused: {exc}", self.cycle, self.hw.cycle,
                         self.cycle * self.period)
            self.stop.safe_stop(s)
            self.echo(s.line())
            return False
        self.table = table
        self.controller.bind(table)
        self.k = 0
        self.phase = Phase.STOP
        return True

    def _enter_safe_stop(self) -> None:
        self.phase = Phase.SAFE_STOP
        self.safe_left = self.qs_n
        if not self.enabled:
            self.done = True                      # nothing is enabled: nothing to stop
            return
        self.hw.quick_stop(self.stop.reason or "safe stop")

    # -- one cycle -------------------------------------------------------------------------------

    def cycle_once(self) -> None:
        """read -> update -> write -> record, and the phase bookkeeping after it."""
        hw = self.hw
        perf = time.perf_counter
        lateness = self.pacing.wait()
        t_sync = perf()
        self.sync = hw.sync()
        t_a = perf()
        self.row_open = True
        if self.opts.fault_hook is not None:
            self.opts.fault_hook(self.cycle)
        self.flush_pending()          # real time: the last cycle's FK, checks and row, now
        t_b = perf()
        self.pacing.wait_tpdos(hw, t_sync, self.expect)
        t_rx = perf()
        m = hw.read()
        t_r = perf()
        kk = min(self.k, len(self.table) - 1)
        # a fault the last cycle's deferred checks found: zero force now, the safe stop (quick
        # stop) at the top of the next cycle
        enabling = self.phase is Phase.ENABLE
        hold_off = self.safe or enabling or self.stop.fault
        u = self._zeros if hold_off else self.controller.update(kk, m.lengths_m)
        t_c = perf()
        sent = hw.write(u)
        t_w = perf()
        parts = self.parts
        parts["hw"] += (t_a - t_sync) + (t_r - t_b) + (t_w - t_c)
        parts["control"] += t_c - t_r
        work = (self.cycle, self.sync, int(self.phase), self.table, kk, m, u, sent, self.safe,
                enabling, lateness, t_sync, t_rx, t_c, t_w)
        if self.pacing.defer_rows:
            self._pending = work
            self.row_open = False     # its row is `_pending` (written on every way out)
        else:
            self._finish(*work, immediate=True)
        self._after_cycle(m)

    def _after_cycle(self, m: Any) -> None:
        if self.safe:
            self.safe_cycles += 1
            self.safe_left -= 1
            # done when every drive shows its torque off; a drive that does not answer any more
            # gets the whole quick-stop time (it brakes on its own while SYNC goes on); when
            # none answers, SYNC stops at once and the drives' own watchdogs take over
            alive = m.age_cycles <= self.stale_limit
            n_alive = int(alive.sum())
            self.expect = n_alive * self._per_leg if n_alive < len(alive) else None
            if n_alive == 0 or self.safe_left <= 0 or (
                    self.safe_cycles > 1 and n_alive == len(alive)
                    and _all_stopped(m.statuswords, alive)):
                self.cycle += 1
                self.done = True
                return
            if self.safe_cycles % (self.stale_limit + 1) == 0:
                self.hw.quick_stop(self.stop.reason or "safe stop")   # in case it was lost
        elif self.phase is Phase.ENABLE:
            self.cycle += 1
            return                        # the table starts once the drives are enabled
        elif not self.stopping and self.k + 1 >= self.motion_start:
            self.phase = Phase.MOTION
        self.k += 1
        self.cycle += 1

    def _finish(self, c_cycle: int, c_sync: int, c_phase: int, tab: Any, kk: int, m: Any,
                u: Any, sent: bool, c_safe: bool, c_enabling: bool, lateness: float,
                t_sync: float, t_rx: float, t_c: float, t_w: float, *, immediate: bool,
                check: bool = True) -> None:
        """FK of the measured legs, the safety checks and the record row of one cycle (its
        values as they were in that cycle: the law's and the table's arrays do not change
        before the next update)."""
        perf = time.perf_counter
        t0 = perf()
        y = m.lengths_m
        fk = self._fk.solve(y)
        t1 = perf()
        ages = m.age_cycles
        max_age = int(ages.max())
        if m.events:
            for ev in m.events:
                self.events.append({"cycle": c_cycle, "sync": c_sync, "kind": ev.kind,
                                    "node": ev.node, "code": ev.code, "message": str(ev)})
        t_now = c_cycle * self.period
        found = None
        monitor = self.monitor
        counters = self.counters
        if check:
            armed = monitor.enabled
            if c_enabling:
                monitor.enabled = False     # as it was in that cycle (the drives enabling)
            try:
                found = monitor.check(c_cycle, c_sync, t_now, m, y, max_age, fk.ok,
                                      fk.reason if not fk.ok else "",
                                      self.controller.fault, sent or c_safe, counters.tx_errors,
                                      counters.bad_length + counters.unknown_id)
            finally:
                monitor.enabled = armed
        t2 = perf()
        refuse = found is not None and not c_safe and c_enabling
        if found is not None and not c_safe and not c_enabling:
            self.stop.safe_stop(found)
        law = self._law
        row = self.record.row()
        row[_CYCLE] = c_cycle
        row[_T] = t_now
        row[_PHASE] = c_phase
        row[_Q_D] = tab.q_d[kk]
        if fk.ok:
            row[_Q] = fk.q
        row[_Y_D] = tab.y_d[kk]
        row[_Y] = y
        row[_U] = u
        row[_FC] = law["Fc_hat"]
        row[_FV] = law["Fv_hat"]
        row[_FL] = law["F_L_hat"]
        row[_FK_OK] = 1.0 if fk.ok else 0.0
        row[_FK_ITER] = fk.iterations
        row[_MAX_AGE] = max_age
        row[_STATUS] = self.controller.status
        row[_LATE] = lateness
        row[_COMPUTE] = t_c - t_rx
        row[_TPDO_LAT] = t_rx - t_sync
        row[_RPDO_SEND] = t_w - t_c
        # lockstep: SYNC to the end of this row; real time: SYNC to the RPDOs sent (this row
        # is finished inside the next cycle's TPDO wait)
        row[_CYCLE_S] = (time.perf_counter() if immediate else t_w) - t_sync
        row[_WINDOW] = 1.0 if (c_phase == Phase.MOTION and tab.window[kk]) else 0.0
        row[_SYNC] = c_sync
        row[_FLAGS] = monitor.flags
        row[_AGE] = ages
        row[_SW] = m.statuswords
        self.hw.commit_log()
        parts = self.parts
        parts["forward_kinematics"] += t1 - t0
        parts["safety"] += t2 - t1
        parts["record"] += perf() - t2
        if immediate:
            self.row_open = False
        if refuse:
            assert found is not None
            if immediate:
                self.cycle += 1
            raise CommsError(f"while enabling the drives: {found.message}")
        if found is not None and not c_safe:
            self.echo(found.line())      # once: the cycle is complete, nothing waits on it

    def flush_pending(self, check: bool = True) -> None:
        """Real time: finish the last cycle's row (now, inside this cycle's TPDO wait)."""
        work, self._pending = self._pending, None
        if work is not None:
            self._finish(*work, immediate=False, check=check)

    def close_row(self) -> None:
        """On the way out: a row begun but not finished, completed with what is known (cycle,
        t, phase, sync)."""
        if self.row_open:
            row = self.record.row()
            row[_CYCLE] = self.cycle
            row[_T] = self.cycle * self.period
            row[_PHASE] = int(self.phase)
            row[_SYNC] = self.sync
            self.row_open = False
            self.cycle += 1


# ------------------------------------------------------------------------------------------------
# Start-up and shutdown helpers


def _monitor_settings(cfg: "Config", opts: RunOptions) -> Any:
    from stewart_hil.monitor.channels import MonitorSettings

    return MonitorSettings.from_config(cfg, opts.controller)


def _mcap_mode(cfg: "Config", opts: RunOptions) -> str:
    """When run.mcap is written (``run.record.mcap``, docs/monitor.md): ``during`` the run by a
    process that follows run.bin and the CAN spool, at ``close`` (the same process, started when
    the loop ends, for runs no longer than ``run.record.text_max_s``), ``never`` (``stewart-hil
    export`` writes it). ``auto`` is ``close``: measured on a 2-core machine, the writer during
    the run costs a real-time run a fifth to a quarter of a core and slows a lockstep run's loop
    by half, for about the same total time. ``opts.mcap`` False: never (campaigns)."""
    if opts.mcap is False:
        return "never"
    mode = str(cfg["run"]["record"]["mcap"])
    return "close" if mode == "auto" else mode


def _start_mcap(cfg: "Config", opts: RunOptions, hw: Any, record: RunRecord,
                period: float, sync0: int) -> Any:
    """run.mcap's writer process (stewart_hil.monitor.mcap): it follows run.bin and the CAN
    spool from their start (started before the loop, or when the loop has ended)."""
    from stewart_hil.monitor.mcap import McapProcess

    rec = hw.recorder
    return McapProcess(record.dir, _monitor_settings(cfg, opts),
                       rec.spool_path if rec is not None else None, sync0,
                       float(cfg["run"]["monitor"]["rate_hz"]),
                       {"trajectory": str(opts.trajectory), "controller": opts.controller,
                        "period_s": repr(period), "lockstep": str(bool(opts.lockstep)),
                        "dry_run": str(bool(opts.dry_run))})


def _stop_listener(events: list[tuple[int, int, str]], cycle: Callable[[], int],
                   ring: Any) -> Callable[[int | None, bool, str], None]:
    """Keeps the stop's reasons (cycle, foxglove.Log level, text) and puts each into the
    monitor's event ring (stewart_hil.monitor.channels.EVENT)."""
    def listen(at: int | None, fault: bool, text: str) -> None:
        c = cycle() if at is None else int(at)
        level = 4 if fault else 2
        events.append((c, level, text))
        if ring is not None:
            from stewart_hil.monitor.channels import pack_event

            ring.put(pack_event(c, level, text))
    return listen


def _start_monitor(cfg: "Config", opts: RunOptions, hw: Any, record: RunRecord,
                   echo: Callable[[str], None], event_ring: Any = None) -> Any:
    """The live view in Foxglove (``opts.monitor``): another process that reads the rows' and
    the CAN log's rings. Its server listens before the drives are enabled, or the run is refused
    (ConfigError, one line naming ``--monitor``)."""
    if opts.monitor is None:
        return None
    from stewart_hil.monitor.live import Monitor

    from stewart_hil.monitor.mcap import t0_ns_of

    mon = cfg["run"]["monitor"]
    rec = hw.recorder
    monitor = Monitor(opts.monitor, record.spool.fd, record.columns, _monitor_settings(cfg, opts),
                      can_fd=rec.ring_fd if rec is not None else None, t0_ns=t0_ns_of(record.dir),
                      event_fd=event_ring.fd if event_ring is not None else None,
                      rate_hz=float(mon["rate_hz"]), queue=int(mon["queue"]),
                      client_backlog=int(mon["client_backlog"]),
                      title=f"stewart-hil {Path(str(opts.trajectory)).stem} / {opts.controller}")
    monitor.start()
    echo(f"monitor          Foxglove live view on ws://{opts.monitor.host}:{monitor.port} "
         f"(docs/monitor.md)")
    return monitor


def _finish_mcap(proc: Any, mode: str, events: list[tuple[int, int, str]] | None = None
                 ) -> dict[str, Any]:
    """run.bin and the CAN spool are final: let run.mcap's writer finish, with the stop's
    reasons as events (run.json ``record``)."""
    if proc is None:
        note = {"mcap_note": "run longer than run.record.text_max_s: stewart-hil export DIR "
                             "writes run.mcap"} if mode == "close" else {}
        return {"mcap": None, "mcap_mode": mode, **note}
    res = proc.finish(events or [])
    return {"mcap": "run.mcap" if res.get("file") else None, "mcap_mode": mode,
            "mcap_writer": res}


def _exit_code(stop: _StopRequest, refusal: BaseException | None) -> int:
    """0 normal, 1 safe stop, 2 refused, 128 + n stopped by signal n (130: interrupted)."""
    if refusal is not None:
        return 2
    if stop.fault:
        return 1
    return exit_code_for_signal(stop.reason) or 0


def _quick_stop_cycles(cfg: "Config") -> int:
    """The longest a safe stop waits for the drives' quick stops (drive.quick_stop_max_s, plus
    the stale tolerance to see the statusword that confirms it)."""
    period = float(cfg["run"]["period_s"])
    return int(math.ceil(float(cfg["drive"]["quick_stop_max_s"]) / period)) + \
        int(cfg["can"]["stale_cycles"]) + 2


def _pre_cycles(hw: Any, opts: RunOptions) -> np.ndarray:
    """SYNC cycles with the drives disabled until every synchronous TPDO answered in one cycle
    (at least ``opts.pre_cycles``); returns the measured legs. Refuses (CommsError) when a node's
    TPDOs never come."""
    pacing = LockstepPacing(max(opts.lockstep_first_s, 0.05), max(opts.lockstep_gap_s, 0.01))
    n_min = max(1, opts.pre_cycles)
    m = None
    complete_runs = 0
    for _ in range(n_min + 10):
        t0 = time.perf_counter()
        hw.sync()
        ok = pacing.wait_tpdos(hw, t0, None)
        hw.write(np.zeros(hw.n))
        m = hw.read()
        complete_runs = complete_runs + 1 if ok and int(m.age_cycles.max()) == 0 else 0
        if complete_runs >= n_min:
            return np.array(m.lengths_m, dtype=float)
    assert m is not None
    missing = [hw.node_ids[i] for i, a in enumerate(m.age_cycles) if a > 0]
    raise CommsError(f"node(s) {missing}: synchronous TPDO not answering SYNC before enabling "
                     f"({n_min + 10} SYNCs sent); check the PDO configuration and the wiring")


def _close_quietly(hw: Any) -> None:
    try:
        hw.close()
    except Exception:  # noqa: BLE001 - already failing; the first error is what the user sees
        pass


def _final_states(hw: Any, problems: list[str]) -> dict[str, str | None]:
    """Each drive's CiA 402 state after the stop, read by SDO (None: no answer)."""
    out: dict[str, str | None] = {}
    if hw.commissioner is None:
        return out
    for n in hw.node_ids:
        if any(p.startswith(f"node {n}:") for p in problems):
            out[str(n)] = None
            continue
        out[str(n)] = None
        for _attempt in range(2):      # one retry: a loaded host can miss one SDO timeout
            try:
                sw = hw.commissioner.read(n, cia402.OD_STATUSWORD, 0, "u16", "statusword")
            except (StewartError, OSError):
                continue
            st = cia402.decode_state(sw)
            out[str(n)] = st.name if st is not None else f"0x{sw:04X}"
            break
    return out


_TORQUE_OFF_NAMES = frozenset(s.name for s in TORQUE_OFF_STATES)


def _all_stopped(statuswords: Any, alive: Any) -> bool:
    """Every drive that still answers shows its torque off (cold path: safe stop only)."""
    for sw, ok in zip(statuswords, alive):
        if ok and cia402.decode_state(int(sw)) not in TORQUE_OFF_STATES:
            return False
    return True


# ------------------------------------------------------------------------------------------------
# The summary: statistics kept block by block while the run goes (record.RunRecord.on_block)


class RunStats:
    """run.json's figures, accumulated over the record's blocks of rows: memory and cost do not
    grow with the run's length (percentiles from 1 us histograms: runtime.record.Distribution)."""

    def __init__(self, cfg: "Config") -> None:
        period = float(cfg["run"]["period_s"])
        self.period = period
        self.late_limit = float(cfg["run"]["late_fraction"]) * period
        self.pose = PoseErrors()
        self.legs = LegErrors()
        self.quality = WindowSamples(cfg)      # force quality (issue 14)
        self.timing = {name: Distribution() for name in (
            "lateness_us", "compute_us", "tpdo_latency_us", "rpdo_send_us", "cycle_us")}
        self.n = 0
        self.evaluated = 0
        self.fk_failures = 0
        self.late = 0
        self.overruns = 0
        self.stale_cycles = 0
        self.max_age = 0.0
        self.bad_frame_cycles = 0
        self.tx_error_cycles = 0
        self.safe_stop_cycles = 0

    def update(self, rows: np.ndarray) -> None:
        n = rows.shape[0]
        if n == 0:
            return
        self.n += n
        win = rows[:, _WINDOW] == 1.0
        if win.any():
            w = rows[win]
            self.pose.update(w[:, _Q] - w[:, _Q_D])
            self.legs.update(w[:, _Y] - w[:, _Y_D])
            self.quality.update(w[:, _U], w[:, _Y])
            self.evaluated += int(win.sum())
        self.fk_failures += int(np.sum(rows[:, _FK_OK] == 0))
        lat = rows[:, _LATE]
        cyc = rows[:, _CYCLE_S]
        t = self.timing
        t["lateness_us"].update(lat)
        t["compute_us"].update(rows[:, _COMPUTE])
        t["tpdo_latency_us"].update(rows[:, _TPDO_LAT])
        t["rpdo_send_us"].update(rows[:, _RPDO_SEND])
        t["cycle_us"].update(cyc)
        self.late += int(np.sum(lat > self.late_limit))
        self.overruns += int(np.sum(cyc > self.period))
        ages = np.nan_to_num(rows[:, _AGE], nan=0.0)
        amax = ages.max(axis=1)
        self.stale_cycles += int(np.sum(amax > 0))
        self.max_age = max(self.max_age, float(amax.max()))
        flags = np.nan_to_num(rows[:, _FLAGS], nan=0.0).astype(np.int64)
        self.bad_frame_cycles += int(np.sum((flags & FLAG_BAD_FRAME) != 0))
        self.tx_error_cycles += int(np.sum((flags & FLAG_TX_ERROR) != 0))
        self.safe_stop_cycles += int(np.sum(rows[:, _PHASE] == Phase.SAFE_STOP))


def _summary(cfg: "Config", opts: RunOptions, hw: Any, controller: Any, stats: RunStats,
             record: RunRecord, stop: _StopRequest, loop: CycleLoop | None, rt: RealtimeReport,
             problems: list[str], final_states: dict[str, str | None],
             injectors: list[tuple[str, Any]]) -> dict[str, Any]:
    record.hand_over()                # the rows not yet in a complete block
    period = stats.period
    n = record.n
    timing = {
        "period_s": period,
        "lockstep": opts.lockstep,
        "cycles": n,
        **{k: d.percentiles(1e6) for k, d in stats.timing.items()},
        "late_cycles": stats.late if not opts.lockstep else 0,
        "late_limit_us": stats.late_limit * 1e6,
        "overruns": stats.overruns if not opts.lockstep else 0,
        # deadlines the pacer skipped after an overrun of more than a period (no SYNC was sent
        # for them, so they have no row and no lateness)
        "skipped_deadlines": int(loop.pacing.skipped) if loop is not None else 0,
    }
    if loop is not None and hasattr(loop.pacing, "report"):
        timing["pacing"] = loop.pacing.report()     # real-time runs: the pacer's spin
    sync0 = loop.sync0 if loop is not None else 0
    syncs_in_loop = max(0, int(hw.cycle) - int(sync0)) if loop is not None else 0
    safety = {
        "stale_cycles_limit": int(cfg["can"]["stale_cycles"]),
        "cycles_with_stale_tpdo": stats.stale_cycles,
        "max_tpdo_age": stats.max_age if n else None,
        "cycles_with_bad_frames": stats.bad_frame_cycles,
        "cycles_with_tx_errors": stats.tx_error_cycles,
        "startup_syncs": int(sync0),
        "cycles_in_safe_stop": stats.safe_stop_cycles,
        "syncs_in_loop": syncs_in_loop,
        "rows_lost": syncs_in_loop - n if loop is not None else 0,
        "final_drive_states": final_states,
        "drives_disabled": bool(final_states) and all(
            v in _TORQUE_OFF_NAMES for v in final_states.values()),
    }
    evaluated = stats.evaluated
    return {
        "trajectory": opts.trajectory,
        "controller": opts.controller,
        "dry_run": opts.dry_run,
        "stop_reason": stop.reason,
        "fault": stop.fault,
        "safe_stop": stop.safe.as_dict() if stop.safe is not None else None,
        "tracking_errors": stats.pose.result() if evaluated else None,
        "leg_tracking_errors": stats.legs.result() if evaluated else None,
        "evaluated_cycles": evaluated,
        # --- force quality (issue 14: stewart_hil/runtime/quality.py, docs/study.md) ---
        "force_quality": stats.quality.result(cfg) if evaluated else None,
        # --- end force quality ---
        "fk_failures": stats.fk_failures,
        "timing": timing,
        "safety": safety,
        "realtime": rt.items,
        "bus_load": hw.budget.fraction,
        "bus_counters": hw.counters,
        "events": loop.events if loop is not None else [],
        "faults_injected": {side: jsonable_events(b.events) for side, b in injectors},
        "shutdown_problems": problems,
        "can_log": str(hw.log_path) if hw.log_path else None,
        "controller_settings": controller.describe(),
        "config": cfg.to_dict(),
    }


def _parts(loop: CycleLoop, acc0: dict[str, float], acc1: dict[str, float]) -> dict[str, Any]:
    """Mean wall time per cycle of each part of the loop (us), the loop's wall time and the
    share of it no part accounts for (the loop's own bookkeeping)."""
    n = max(loop.cycle, 1)
    parts = dict(loop.parts)
    rig = {k: acc1.get(k, 0.0) - acc0.get(k, 0.0) for k in acc1}
    inside = rig.pop("_inside_master", 0.0)
    parts["master"] = parts.pop("hw") - inside
    parts.update(rig)
    total = sum(parts.values())
    return {"loop_wall_s": loop.wall_s, "loop_cpu_s": loop.cpu_s,
            "parts_us": {k: v / n * 1e6 for k, v in parts.items()},
            "parts_total_us": total / n * 1e6,
            "overhead_ratio": loop.wall_s / total if total > 0 else None,
            # which parts ran compiled (setup.py's optional C extensions; the same numbers)
            "compiled": {"control": bool(getattr(loop.controller, "native", False)),
                         "forward_kinematics": bool(loop._fk.native)}}


#: the plots show at most this many points per series (a long run is decimated)
PLOT_POINTS = 20000


def _plots(out_dir: Path, period: float, title: str) -> None:
    """tracking.png and timing.png from run.bin (decimated for long runs)."""
    from stewart_hil.runtime.plots import plot_timing, plot_tracking
    from stewart_hil.runtime.record import read_rows

    cols, rows = read_rows(out_dir, mmap=True)
    if rows.shape[0] == 0:
        return
    step = max(1, rows.shape[0] // PLOT_POINTS)
    r = np.asarray(rows[::step])
    del rows
    t = r[:, _T]
    plot_tracking(out_dir / "tracking.png", t, r[:, _Q_D], r[:, _Q], title)
    plot_timing(out_dir / "timing.png", t, {
        "lateness": r[:, _LATE], "compute": r[:, _COMPUTE],
        "SYNC->last TPDO": r[:, _TPDO_LAT], "cycle": r[:, _CYCLE_S]}, period)


def print_summary(summary: dict[str, Any], echo: Callable[[str], None] = print) -> None:
    te = summary.get("tracking_errors") or {}
    ss = summary.get("safe_stop")
    if ss:
        echo(f"stop: SAFE STOP ({ss['title']}) at cycle {ss['cycle']}: {ss['message']}")
    else:
        echo(f"stop: {summary.get('stop_reason')}   fault: {summary.get('fault')}")
    if te:
        echo("tracking error over the evaluated window (FK pose - desired):")
        for dof, v in te.items():
            if v["max_abs_error"] is None:
                continue
            echo(f"  {dof:6s} max {v['max_abs_error']:8.4f} {v['unit']:3s}  "
                 f"rms {v['rms_error']:8.4f} {v['unit']}")
    lg = summary.get("leg_tracking_errors") or {}
    if lg.get("max_abs_error") is not None:
        echo(f"  legs   max {lg['max_abs_error']:8.4f} {lg['unit']:3s}  "
             f"rms {lg['rms_error']:8.4f} {lg['unit']}  (joint space: y - y_d)")
    tm = summary.get("timing", {})
    if tm:
        lat = tm.get("lateness_us", {})
        echo(f"timing: {tm.get('cycles')} cycles, compute p50 "
             f"{_fmt(tm['compute_us']['p50'])} us p99 {_fmt(tm['compute_us']['p99'])} us; "
             f"lateness p99 {_fmt(lat.get('p99'))} us max {_fmt(lat.get('max'))} us; "
             f"late {tm.get('late_cycles')} overruns {tm.get('overruns')}")
    sf = summary.get("safety", {})
    if sf:
        states = sf.get("final_drive_states") or {}
        echo(f"safety: {sf.get('cycles_with_stale_tpdo')} cycles with a stale TPDO (max age "
             f"{_fmt(sf.get('max_tpdo_age'))}), rows lost {sf.get('rows_lost')}, drives "
             + ("disabled" if sf.get("drives_disabled") else
                "NOT confirmed disabled: " + ", ".join(f"{k} {v}" for k, v in states.items())))
    echo(f"bus load: {summary.get('bus_load', 0) * 100:.1f} % of the period")
    rec = summary.get("record") or {}
    if rec and not rec.get("csv"):
        echo("record: run.bin (run.csv not written for a run this long: stewart-hil export DIR)")


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.0f}"


def dump_json(path: Path, obj: Any) -> None:
    from stewart_hil.runtime.record import _clean

    path.write_text(json.dumps(_clean(obj), indent=2) + "\n")
