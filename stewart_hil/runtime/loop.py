"""The controller process: commission, move to start, run the motion, stop; one record.

One cycle (read -> update -> write, time sampled once per tick)::

    [real time: wait for the absolute deadline]   SYNC
    wait for the TPDOs (lockstep: all of them, or until they stop coming; real time: until a
                        fraction of the period)
    m = hw.read()                 leg lengths (m), statuswords, ages, events
    u = controller.update(k, y)   leg forces (N); the law sees no CAN, no clock, no files
    hw.write(u)                   per-mille torque RPDOs (applied by the drives on the next SYNC)
    FK of the measured legs (warm-started), safety checks, one record row

In real time the last step of cycle k runs in cycle k + 1, right after its SYNC, while the
TPDOs are on their way (time the loop would only wait): the critical path of a cycle is SYNC ->
TPDOs -> read -> law -> RPDOs. A fault those checks find gives zero force in cycle k + 1 and the
safe stop (quick stop) at the top of cycle k + 2, one cycle later than in lockstep, where the
order is as above.

Start (everything that can refuse does so before anything moves; exit status 2): the trajectory
and its workspace, the CAN interface, commissioning (nodes, identity, PDO maps, bus budget), a few
SYNC cycles with the drives disabled (every TPDO must answer; the legs within their soft limits),
FK to the current pose, the move to the start planned and checked, the PDO maps read back. Then
the drives are enabled and the loop runs.

Every exit path goes through one stop:

- a normal stop (end of motion, ``--cycles``, Ctrl-C/SIGTERM): a smooth ramp to hold, a short
  hold, 402 disable, NMT stop;
- a safe stop (any fault :class:`~stewart_hil.runtime.safety.SafetyMonitor` reports, or an error
  in the loop): quick stop of every drive at once (the drives brake on their own), SYNC cycles go
  on with zero torque until every drive that still answers shows its torque off (at most
  ``drive.quick_stop_max_s``), then 402 disable and NMT stop; exit status 1.

Then the record (run.csv with every cycle, run.json with the reason, plots) and the CAN log are
written and closed. Exit status: 0 normal, 1 safe stop, 2 refused (raised; the CLI prints one
line), 128 + n when signal n stopped the run. docs/safety.md lists every reaction.
"""

from __future__ import annotations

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
from stewart_hil.runtime.pacing import Pacer, RealtimeReport, apply_realtime, release_realtime
from stewart_hil.runtime.quality import run_force_quality
from stewart_hil.runtime.record import (RunRecord, leg_tracking_errors, percentiles,
                                        tracking_errors)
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

PHASES = {"start": 0, "motion": 1, "stop": 2, "hold": 3, "safe_stop": 4, "enable": 5}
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
    return cols


_COLS = {c: i for i, c in enumerate(record_columns())}


def _span(prefix: str) -> slice:
    i = _COLS[f"{prefix}0"]
    return slice(i, i + N_LEGS)


_Q_D, _Q, _Y_D, _Y, _U = _span("q_d"), _span("q"), _span("y_d"), _span("y"), _span("u")
_FC, _FV, _FL, _AGE = _span("fc_hat"), _span("fv_hat"), _span("fl_hat"), _span("age")
(_FK_OK, _FK_ITER, _MAX_AGE, _STATUS, _LATE, _COMPUTE, _TPDO_LAT, _RPDO_SEND, _CYCLE_S, _WINDOW,
 _SYNC, _FLAGS) = (_COLS[c] for c in (
     "fk_ok", "fk_iter", "max_age", "status", "lateness_s", "compute_s", "tpdo_latency_s",
     "rpdo_send_s", "cycle_s", "window", "sync", "flags"))


@dataclass
class RunOptions:
    trajectory: str = "roll"
    controller: str = "RJTSC"
    lockstep: bool = False
    out_dir: Path | None = None
    dry_run: bool = False
    live: bool = False
    max_cycles: int | None = None      # stop (smoothly) after this many cycles: tests, benches
    hold_s: float = 0.1                # hold after the stop ramp before disabling
    #: real time: wait for the TPDOs up to this fraction of T (None: run.tpdo_wait_fraction)
    tpdo_wait_fraction: float | None = None
    handle_signals: bool = True
    plots: bool = True
    fault_hook: Callable[[int], None] | None = None   # called every cycle (fault campaigns)
    # -- safety and fault injection (docs/safety.md) --
    #: fault spec for the bus run() opens itself (compact string, docs/faults.md); None: the
    #: configuration's faults: section. Ignored when a bus is passed in (the caller wraps it).
    faults: str | None = None
    #: (side, FaultyBus) pairs whose injected-fault logs go into run.json
    injectors: list[tuple[str, Any]] = field(default_factory=list)
    #: lockstep: wait this long for the first TPDO of a cycle, then as long as frames keep
    #: coming at most ``lockstep_gap_s`` apart (a missing TPDO costs one gap, not a timeout)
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

    def request(self, reason: str, fault: bool = False) -> None:
        if self.reason is None or (fault and not self.fault):
            self.reason = reason
            self.fault = fault or self.fault

    def safe_stop(self, s: SafeStop) -> None:
        if self.safe is None:
            self.safe = s
            self.reason = f"safe stop: {s.message}"
            self.fault = True


class _Cycle:
    """Where the loop is (so an exception mid-cycle still leaves that cycle's row)."""

    def __init__(self) -> None:
        self.cycle = 0          # loop cycle (record row)
        self.sync = 0           # hw.cycle of the current cycle
        self.phase = PHASES["start"]
        self.row_pending = False
        self.sync0 = 0          # hw.cycle before the first loop cycle
        self.moving = False     # the drives are enabled (or a dry run has begun its motion)
        self.pacer: Pacer | None = None   # real time: its count of skipped deadlines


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
        echo: Callable[[str], None] = print) -> RunResult:
    """Run one motion with one controller against the drives behind ``bus`` (or the bus of
    ``can.interface``/``can.channel``). Configuration errors and refusals before motion raise
    (one line); everything after the drives are enabled ends in a record and an exit code."""
    from stewart_hil.bus.hardware import DriveInterface
    from stewart_hil.control.laws import make_controller
    from stewart_hil.model import Model, forward_kinematics
    from stewart_hil.trajectory import load_trajectory, move, prepare, stop_from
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
    cyc = _Cycle()
    rt_report = RealtimeReport()
    record: RunRecord | None = None
    events: list[dict[str, Any]] = []
    old_handlers: dict[int, Any] = {}
    summary: dict[str, Any] = {}
    pending: BaseException | None = None
    refusal: BaseException | None = None
    problems: list[str] = []
    final_states: dict[str, str | None] = {}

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
        # -- a few SYNCs with the drives disabled: every TPDO answers, the legs are measured --
        y0 = _pre_cycles(hw, opts, float(cfg["drive"]["lockstep_timeout_s"]))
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
        n_cycles = len(table) if opts.max_cycles is None else min(len(table), opts.max_cycles)
        stop_n = int(math.ceil(float(cfg["run"]["stop_ramp_s"]) / period))
        hold_n = int(math.ceil(opts.hold_s / period))
        qs_n = _quick_stop_cycles(cfg)
        if stop.reason is not None:          # a signal during the start-up: nothing moved
            raise KeyboardInterrupt
        enable_n = _enable_cycles(cfg)
        record = RunRecord(out_dir, record_columns(),
                           n_cycles + stop_n + hold_n + qs_n + enable_n + 8)
        rt_report = apply_realtime(cfg["run"]["realtime"], enable=not opts.lockstep)
        for line in rt_report.lines():
            echo(f"realtime         {line}")
        if opts.dry_run:
            echo("drives           left disabled: dry run, torques recorded, not sent")
        cyc.sync0 = hw.cycle
        from stewart_hil.runtime.live import LiveView

        with LiveView(opts.live, f"{opts.trajectory} / {opts.controller}") as live:
            _cycle_loop(bare, opts, hw, controller, model, table, n_cycles, record, stop,
                        events, stop_from, prepare, stop_n, hold_n, qs_n, q0, y0, cyc, echo,
                        live if opts.live else None)
    except KeyboardInterrupt:
        stop.request("interrupted")
    except Exception as exc:  # noqa: BLE001 - every error after commissioning ends in a record
        if record is None or not cyc.moving:   # refused before motion: nothing moved
            refusal = exc
            if record is None:
                _close_quietly(hw)
                if own_bus is not None:
                    own_bus.shutdown()
                raise
            stop.request(f"refused: {exc}")
        else:
            s = SafeStop("error", f"{type(exc).__name__}: {exc}" if not isinstance(
                exc, StewartError) else str(exc), cyc.cycle, cyc.sync, cyc.cycle * period)
            stop.safe_stop(s)
            echo(s.line())
            if not isinstance(exc, StewartError):
                pending = exc   # a bug: re-raised (with its traceback) once all is closed
    finally:
        release_realtime()
        for s_, h in old_handlers.items():
            signal.signal(s_, h)
        if record is not None and cyc.row_pending:
            _partial_row(record, cyc, period)
        try:
            if hw.state.value in ("active", "fault"):
                problems += hw.deactivate(quick_stop=stop.fault)
            hw.end_cyclic()
            if record is not None:
                final_states = _final_states(hw, problems)
        finally:
            hw.end_cyclic()
            problems += hw.close()
            if own_bus is not None:
                own_bus.shutdown()
            if record is not None:
                summary = _summary(cfg, opts, hw, controller, record, stop, events, rt_report,
                                   problems, cyc, final_states, injectors)
                summary["exit_code"] = _exit_code(stop, refusal)
                record.close(summary)
                if opts.plots:
                    _plots(record, out_dir, period, f"{opts.trajectory} / {opts.controller}")
    if pending is not None:
        raise pending
    if refusal is not None:
        raise refusal
    return RunResult(_exit_code(stop, refusal), out_dir, summary)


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


def _enable_cycles(cfg: "Config") -> int:
    """The most cycles the in-loop enabling may take (hw.request_enable: can.state_timeout_s)."""
    period = float(cfg["run"]["period_s"])
    return max(10, int(float(cfg["can"]["state_timeout_s"]) / period)) + 4


def _wait_tpdos(hw: Any, lockstep: bool, wait_rt: float, first_s: float, gap_s: float,
                t_sync: float, expect: int | None = None) -> bool:
    """Real time: wait up to ``wait_rt``. Lockstep: wait up to ``first_s`` for the first TPDO
    of the cycle, then as long as TPDOs keep coming at most ``gap_s`` apart (a missing TPDO costs
    one gap, not a timeout); with ``expect`` (fewer than all: legs known silent), return once
    that many are in. True when every synchronous TPDO of this cycle is in."""
    if not lockstep:
        return bool(hw.wait_tpdos(wait_rt))
    slice_s = min(gap_s, 0.002)
    if hw.wait_tpdos(slice_s):          # the usual case: all in within the first slice
        return True
    perf = time.perf_counter
    seen = hw.fresh_tpdos
    last = perf()
    while True:
        if expect is not None and seen >= expect:
            return False                # every leg that still answers is in
        if hw.wait_tpdos(slice_s):
            return True
        now = perf()
        n = hw.fresh_tpdos
        if n != seen:
            seen, last = n, now
        elif (seen > 0 and now - last >= gap_s) or now - t_sync >= first_s:
            return False


def _pre_cycles(hw: Any, opts: RunOptions, timeout_s: float) -> np.ndarray:
    """SYNC cycles with the drives disabled until every synchronous TPDO answered in one cycle
    (at least ``opts.pre_cycles``); returns the measured legs. Refuses (CommsError) when a node's
    TPDOs never come."""
    first = max(opts.lockstep_first_s, 0.05)
    n_min = max(1, opts.pre_cycles)
    m = None
    complete_runs = 0
    for k in range(n_min + 10):
        t0 = time.perf_counter()
        hw.sync()
        ok = _wait_tpdos(hw, True, 0.0, first, max(opts.lockstep_gap_s, 0.01), t0)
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


def _send_quick_stop(hw: Any, reason: str) -> None:
    """Every drive to quick stop now (the event RPDO that maps 0x6040; hot-path safe)."""
    hw.quick_stop(reason)


def _partial_row(record: RunRecord, cyc: _Cycle, period: float) -> None:
    row = record.row()
    row[_COLS["cycle"]] = cyc.cycle
    row[_COLS["t"]] = cyc.cycle * period
    row[_COLS["phase"]] = cyc.phase
    row[_COLS["sync"]] = cyc.sync
    cyc.row_pending = False
    cyc.cycle += 1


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


def _cycle_loop(cfg: "Config", opts: RunOptions, hw: Any, controller: Any, model: Any,
                table: Any, n_cycles: int, record: RunRecord, stop: _StopRequest,
                events: list[dict[str, Any]], stop_from: Any, prepare: Any, stop_n: int,
                hold_n: int, qs_n: int, q0: np.ndarray, y0: np.ndarray, cyc: _Cycle,
                echo: Callable[[str], None], live: Any = None) -> None:
    from stewart_hil.model import forward_kinematics

    period = float(cfg["run"]["period_s"])
    lockstep = opts.lockstep
    late_limit = float(cfg["run"]["late_fraction"]) * period
    wait_rt = (opts.tpdo_wait_fraction if opts.tpdo_wait_fraction is not None
               else float(cfg["run"]["tpdo_wait_fraction"])) * period
    first_s, gap_s = opts.lockstep_first_s, opts.lockstep_gap_s
    stale_limit = int(cfg["can"]["stale_cycles"])
    enabled = not opts.dry_run
    monitor = SafetyMonitor(cfg, hw.node_ids, rate_margin=opts.leg_rate_margin, enabled=enabled,
                            not_sent_reason=lambda: f"drive interface {hw.state.value}: "
                                                    f"{hw.fault_reason}")
    counters = hw.link.counters
    monitor.arm(y0, counters.tx_errors, counters.bad_length + counters.unknown_id)
    pacer = Pacer(period, float(cfg["run"]["spin_s"]))
    if not lockstep:
        cyc.pacer = pacer
    zeros = np.zeros(N_LEGS)
    # the first row of the motion (the move's table minus its end point: trajectory.table.concat)
    motion_start = int(math.ceil(float(cfg["run"]["move_to_start_s"]) / period - 1e-9))
    k = 0                 # row of the active table
    stopping = False      # smooth stop (ramp, hold)
    safe = False          # safe stop (quick stop, zero torque)
    safe_left = 0
    safe_cycles = 0
    hold_left = hold_n
    if not lockstep:
        pacer.start()
    perf = time.perf_counter
    rec = controller.record()      # views of the law's arrays (updated in place)
    per_leg = len(hw.layout.sync_tpdos)
    expect: int | None = None      # safe stop with silent legs: the TPDOs still to expect
    # the drives are enabled inside the loop (SYNC never pauses, so no drive's SYNC watchdog
    # can fire while they walk the CiA 402 machine); zero torque until all are enabled
    enabling = enabled
    if enabling:
        monitor.enabled = False
        hw.request_enable()
        cyc.phase = PHASES["enable"]
    else:
        cyc.moving = True
    q_prev_box = [q0.copy()]
    pending: tuple[Any, ...] | None = None

    def finish(c_cycle: int, c_sync: int, c_phase: int, tab: Any, kk: int, m: Any, y: Any,
               u: Any, sent: bool, c_safe: bool, c_enabling: bool, lateness: float,
               t_sync: float, t_rx: float, t_c: float, t_w: float, immediate: bool,
               check: bool = True) -> None:
        """FK of the measured legs, the safety checks and the record row of one cycle (its
        values as they were in that cycle: the law's and the table's arrays do not change
        before the next update)."""
        fk = forward_kinematics(model, y, q_prev_box[0], tol=1e-10, max_iter=8)
        if fk.ok:
            q_prev_box[0] = fk.q
        ages = m.age_cycles
        max_age = int(ages.max())
        if m.events:
            for ev in m.events:
                events.append({"cycle": c_cycle, "sync": c_sync, "kind": ev.kind,
                               "node": ev.node, "code": ev.code, "message": str(ev)})
        t_now = c_cycle * period
        found = None
        if check:
            armed = monitor.enabled
            if c_enabling:
                monitor.enabled = False     # as it was in that cycle (the drives enabling)
            try:
                found = monitor.check(c_cycle, c_sync, t_now, m, y, max_age, fk.ok,
                                      fk.reason if not fk.ok else "",
                                      controller.fault, sent or c_safe, counters.tx_errors,
                                      counters.bad_length + counters.unknown_id)
            finally:
                monitor.enabled = armed
        refuse = found is not None and not c_safe and c_enabling
        if found is not None and not c_safe and not c_enabling:
            stop.safe_stop(found)
        row = record.row()
        row[0] = c_cycle
        row[1] = t_now
        row[2] = c_phase
        row[_Q_D] = tab.q_d[kk]
        row[_Q] = fk.q if fk.ok else np.nan
        row[_Y_D] = tab.y_d[kk]
        row[_Y] = y
        row[_U] = u
        row[_FC] = rec["Fc_hat"]
        row[_FV] = rec["Fv_hat"]
        row[_FL] = rec["F_L_hat"]
        row[_FK_OK] = 1.0 if fk.ok else 0.0
        row[_FK_ITER] = fk.iterations
        row[_MAX_AGE] = max_age
        row[_STATUS] = controller.status
        row[_LATE] = lateness
        row[_COMPUTE] = t_c - t_rx
        row[_TPDO_LAT] = t_rx - t_sync
        row[_RPDO_SEND] = t_w - t_c
        # lockstep: SYNC to the end of this row; real time: SYNC to the RPDOs sent (this row
        # is finished inside the next cycle's TPDO wait)
        row[_CYCLE_S] = (perf() if immediate else t_w) - t_sync
        row[_WINDOW] = 1.0 if (c_phase == PHASES["motion"] and tab.window[kk]) else 0.0
        row[_SYNC] = c_sync
        row[_FLAGS] = monitor.flags
        row[_AGE] = ages
        if immediate:
            cyc.row_pending = False
        if refuse:
            assert found is not None
            if immediate:
                cyc.cycle += 1
            raise CommsError(f"while enabling the drives: {found.message}")
        if found is not None and not c_safe:
            echo(found.line())          # once: the cycle is complete, nothing waits on it
        if live is not None and c_cycle % 64 == 63:
            _live_snapshot(live, record, cyc, hw, m, period, late_limit)

    try:
        while True:
            if enabling:
                state = hw.state.value
                if state == "active":
                    enabling = False
                    cyc.moving = True
                    monitor.enabled = True
                    cyc.phase = PHASES["start"]
                    echo(f"drives           operation enabled (CST) after {cyc.cycle} cycles")
                elif state == "fault":
                    raise CommsError(f"enabling the drives failed: {hw.fault_reason}")
                elif stop.reason is not None:
                    break               # a signal while enabling: nothing moved yet
            if stop.reason is not None and not safe and (stop.fault or not stopping):
                if stop.fault:
                    safe = True
                else:
                    # one stop path: smooth ramp to hold from the current desired state
                    stopping = True
                    kk = min(k, len(table) - 1)
                    seg = stop_from(table.q_d[kk], table.q_d_dot[kk], table.q_d_ddot[kk],
                                    float(cfg["run"]["stop_ramp_s"]))
                    try:
                        table = prepare(seg, cfg, model)
                    except StewartError as exc:
                        s = SafeStop("stop_ramp", f"stop ramp refused: {exc}", cyc.cycle, hw.cycle,
                                     cyc.cycle * period)
                        stop.safe_stop(s)
                        echo(s.line())
                        safe = True
                    else:
                        controller.bind(table)
                        k = 0
                        cyc.phase = PHASES["stop"]
                if safe:
                    cyc.phase = PHASES["safe_stop"]
                    safe_left = qs_n
                    if not enabled:
                        break         # nothing is enabled: nothing to stop
                    _send_quick_stop(hw, stop.reason or "safe stop")
            if not stopping and not safe and k >= n_cycles:
                stop.request("end of motion" if n_cycles >= len(table) else
                             f"cycle limit ({n_cycles} cycles)")
                continue
            if stopping and not safe and k >= len(table):
                if hold_left <= 0:
                    break
                hold_left -= 1
                cyc.phase = PHASES["hold"]
            lateness = math.nan
            if not lockstep:
                _, lateness = pacer.wait()
            t_sync = perf()
            cyc.sync = hw.sync()
            cyc.row_pending = True
            if opts.fault_hook is not None:
                opts.fault_hook(cyc.cycle)
            wait = wait_rt
            if pending is not None:       # real time: the last cycle's FK, checks and row
                last, pending = pending, None
                finish(*last, False)
                wait = max(0.0, wait_rt - (perf() - t_sync))
            _wait_tpdos(hw, lockstep, wait, first_s, gap_s, t_sync, expect)
            t_rx = perf()
            m = hw.read()
            y = m.lengths_m
            kk = min(k, len(table) - 1)
            # a fault the last cycle's deferred checks found: zero force now, the safe stop
            # (quick stop) at the top of the next cycle
            hold_off = safe or enabling or stop.fault
            u = zeros if hold_off else controller.update(kk, y)
            t_c = perf()
            sent = hw.write(u)
            t_w = perf()
            # -- after the command is out: FK, safety, record ---------------------------------
            # lockstep: now; real time: deferred into the next cycle's TPDO wait (after its
            # SYNC), where the loop would only wait: the critical path is SYNC -> read -> law ->
            # RPDOs
            ages = m.age_cycles
            if lockstep:
                finish(cyc.cycle, cyc.sync, cyc.phase, table, kk, m, y, u, sent, safe, enabling,
                       lateness, t_sync, t_rx, t_c, t_w, True)
            else:
                pending = (cyc.cycle, cyc.sync, cyc.phase, table, kk, m, y, u, sent, safe,
                           enabling, lateness, t_sync, t_rx, t_c, t_w)
                cyc.row_pending = False     # its row is `pending` (written on every way out)
            if safe:
                safe_cycles += 1
                safe_left -= 1
                # done when every drive shows its torque off; a drive that does not answer any
                # more gets the whole quick-stop time (it brakes on its own while SYNC goes on);
                # when none answers, SYNC stops at once and the drives' own watchdogs take over
                alive = ages <= stale_limit
                n_alive = int(alive.sum())
                expect = n_alive * per_leg if n_alive < len(alive) else None
                if n_alive == 0 or safe_left <= 0 or (
                        safe_cycles > 1 and n_alive == len(alive)
                        and _all_stopped(m.statuswords, alive)):
                    cyc.cycle += 1
                    break
                if safe_cycles % (stale_limit + 1) == 0:
                    _send_quick_stop(hw, stop.reason or "safe stop")    # in case it was lost
            elif enabling:
                cyc.cycle += 1
                continue                # the table starts once the drives are enabled
            elif not stopping and k + 1 >= motion_start:
                cyc.phase = PHASES["motion"]
            k += 1
            cyc.cycle += 1

    finally:
        if pending is not None:   # the last cycle's row (real time): no checks, just the record
            try:
                finish(*pending, False, check=False)
            except Exception:  # noqa: BLE001 - already leaving; the first error is the one
                pass


_PHASE_NAMES = {v: k for k, v in PHASES.items()}


def _live_snapshot(live: Any, record: RunRecord, cyc: _Cycle, hw: Any, m: Any,
                   period: float, late_limit: float) -> None:
    """Every 64 cycles, after the row: what the live view shows (its thread formats it)."""
    n = record.n
    rows = record.data[max(0, n - 64): n]
    e = pose_to_report(rows[:, _Q] - rows[:, _Q_D])
    prev = live.snapshot.get("max_err")
    err = np.nanmax(np.abs(e), axis=0) if np.isfinite(e).any() else np.zeros(6)
    if prev is not None:
        err = np.fmax(err, prev)
    lat = rows[:, _LATE]
    live.snapshot = {
        "t": cyc.cycle * period, "cycle": cyc.cycle, "phase": _PHASE_NAMES.get(cyc.phase, "?"),
        "max_err": err, "stale": int(live.snapshot.get("stale", 0))
        + int(np.sum(rows[:, _MAX_AGE] > 0)),
        "late": int(live.snapshot.get("late", 0)) + int(np.sum(lat > late_limit)),
        "overruns": int(live.snapshot.get("overruns", 0))         # real time only (paced)
        + (int(np.sum(rows[:, _CYCLE_S] > period)) if np.isfinite(lat).any() else 0),
        "bus_load": hw.budget.fraction,
        "drives": [cia402.state_name(int(w)).split()[-1].lower() for w in m.statuswords],
    }


_TORQUE_OFF_NAMES = frozenset(s.name for s in TORQUE_OFF_STATES)


def _all_stopped(statuswords: Any, alive: Any) -> bool:
    """Every drive that still answers shows its torque off (cold path: safe stop only)."""
    for sw, ok in zip(statuswords, alive):
        if ok and cia402.decode_state(int(sw)) not in TORQUE_OFF_STATES:
            return False
    return True


def _summary(cfg: "Config", opts: RunOptions, hw: Any, controller: Any, record: RunRecord,
             stop: _StopRequest, events: list[dict[str, Any]], rt: RealtimeReport,
             problems: list[str], cyc: _Cycle, final_states: dict[str, str | None],
             injectors: list[tuple[str, Any]]) -> dict[str, Any]:
    period = float(cfg["run"]["period_s"])
    n = record.n
    mask = record.col("window") == 1.0
    q_d = record.cols("q_d")
    q = record.cols("q")
    lat = record.col("lateness_s")
    cyc_s = record.col("cycle_s")
    late_limit = float(cfg["run"]["late_fraction"]) * period
    timing = {
        "period_s": period,
        "lockstep": opts.lockstep,
        "cycles": n,
        "lateness_us": percentiles(lat, 1e6),
        "compute_us": percentiles(record.col("compute_s"), 1e6),
        "tpdo_latency_us": percentiles(record.col("tpdo_latency_s"), 1e6),
        "rpdo_send_us": percentiles(record.col("rpdo_send_s"), 1e6),
        "cycle_us": percentiles(cyc_s, 1e6),
        "late_cycles": int(np.sum(lat > late_limit)) if not opts.lockstep else 0,
        "late_limit_us": late_limit * 1e6,
        "overruns": int(np.sum(cyc_s > period)) if not opts.lockstep else 0,
        # deadlines the pacer skipped after an overrun of more than a period (no SYNC was sent
        # for them, so they have no row and no lateness)
        "skipped_deadlines": int(cyc.pacer.skipped) if cyc.pacer is not None else 0,
    }
    ages = np.nan_to_num(record.cols("age"), nan=0.0)
    flags = np.nan_to_num(record.col("flags"), nan=0.0).astype(np.int64)
    syncs_in_loop = max(0, int(hw.cycle) - int(cyc.sync0)) if cyc.sync0 else 0
    safety = {
        "stale_cycles_limit": int(cfg["can"]["stale_cycles"]),
        "cycles_with_stale_tpdo": int(np.sum(ages.max(axis=1) > 0)) if n else 0,
        "max_tpdo_age": float(ages.max()) if n else None,
        "cycles_with_bad_frames": int(np.sum((flags & FLAG_BAD_FRAME) != 0)),
        "cycles_with_tx_errors": int(np.sum((flags & FLAG_TX_ERROR) != 0)),
        "startup_syncs": int(cyc.sync0),
        "cycles_in_safe_stop": int(np.sum(record.col("phase") == PHASES["safe_stop"])),
        "syncs_in_loop": syncs_in_loop,
        "rows_lost": syncs_in_loop - n if cyc.sync0 else 0,
        "final_drive_states": final_states,
        "drives_disabled": bool(final_states) and all(
            v in _TORQUE_OFF_NAMES for v in final_states.values()),
    }
    return {
        "trajectory": opts.trajectory,
        "controller": opts.controller,
        "dry_run": opts.dry_run,
        "stop_reason": stop.reason,
        "fault": stop.fault,
        "safe_stop": stop.safe.as_dict() if stop.safe is not None else None,
        "tracking_errors": tracking_errors(q_d, q, mask) if mask.any() else None,
        "leg_tracking_errors": (leg_tracking_errors(record.cols("y_d"), record.cols("y"), mask)
                                if mask.any() else None),
        "evaluated_cycles": int(mask.sum()),
        # --- force quality (issue 14: stewart_hil/runtime/quality.py, docs/study.md) ---
        "force_quality": run_force_quality(cfg, record.cols("u"), record.cols("y"), mask),
        # --- end force quality ---
        "fk_failures": int(np.sum(record.col("fk_ok") == 0)),
        "timing": timing,
        "safety": safety,
        "realtime": rt.items,
        "bus_load": hw.budget.fraction,
        "bus_counters": hw.counters,
        "events": events,
        "faults_injected": {side: jsonable_events(b.events) for side, b in injectors},
        "shutdown_problems": problems,
        "can_log": str(hw.log_path) if hw.log_path else None,
        "controller_settings": controller.describe(),
        "config": cfg.to_dict(),
    }


def _plots(record: RunRecord, out_dir: Path, period: float, title: str) -> None:
    from stewart_hil.runtime.plots import plot_timing, plot_tracking

    t = record.col("t")
    if record.n == 0:
        return
    plot_tracking(out_dir / "tracking.png", t, record.cols("q_d"), record.cols("q"), title)
    plot_timing(out_dir / "timing.png", t, {
        "lateness": record.col("lateness_s"), "compute": record.col("compute_s"),
        "SYNC->last TPDO": record.col("tpdo_latency_s"), "cycle": record.col("cycle_s")},
        period)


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


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.0f}"


def dump_json(path: Path, obj: Any) -> None:
    from stewart_hil.runtime.record import _clean

    path.write_text(json.dumps(_clean(obj), indent=2) + "\n")
