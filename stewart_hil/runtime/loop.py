"""The controller process: commission, move to start, run the motion, stop; one record.

One cycle (read -> update -> write, time sampled once per tick)::

    [real time: wait for the absolute deadline]   SYNC
    wait for the TPDOs (lockstep: all of them; real time: until a fraction of the period)
    m = hw.read()                 leg lengths (m), statuswords, ages, events
    u = controller.update(k, y)   leg forces (N); the law sees no CAN, no clock, no files
    hw.write(u)                   per-mille torque RPDOs (applied by the drives on the next SYNC)
    FK of the measured legs (warm-started), safety checks, one record row

Every exit path (end of motion, Ctrl-C/SIGTERM, a fault, an exception) goes through the same
stop: a smooth ramp to hold where the loop is still healthy, 402 disable, NMT stop, then the
record (run.csv, run.json, plots) and the CAN log are written and closed.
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

from stewart_hil.errors import StewartError
from stewart_hil.runtime.pacing import Pacer, RealtimeReport, apply_realtime, release_realtime
from stewart_hil.runtime.record import RunRecord, percentiles, tracking_errors
from stewart_hil.units import pose_to_report

if TYPE_CHECKING:
    import can

    from stewart_hil.config.loader import Config

PHASES = {"start": 0, "motion": 1, "stop": 2, "hold": 3}


def record_columns() -> list[str]:
    cols = ["cycle", "t", "phase"]
    for name in ("q_d", "q", "y_d", "y", "u", "fc_hat", "fv_hat", "fl_hat"):
        cols += [f"{name}{i}" for i in range(6)]
    cols += ["fk_ok", "fk_iter", "max_age", "status", "lateness_s", "compute_s",
             "tpdo_latency_s", "rpdo_send_s", "cycle_s", "window"]
    return cols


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
    tpdo_wait_fraction: float = 0.6    # real time: wait for TPDOs up to this fraction of T
    handle_signals: bool = True
    plots: bool = True
    fault_hook: Callable[[int], None] | None = None   # called every cycle (fault campaigns)


@dataclass
class RunResult:
    exit_code: int
    out_dir: Path
    summary: dict[str, Any] = field(default_factory=dict)


class _StopRequest:
    def __init__(self) -> None:
        self.reason: str | None = None
        self.fault: bool = False

    def request(self, reason: str, fault: bool = False) -> None:
        if self.reason is None or (fault and not self.fault):
            self.reason = reason
            self.fault = fault or self.fault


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
    (one line); everything after commissioning ends in a record and an exit code."""
    from stewart_hil.bus.hardware import DriveInterface
    from stewart_hil.control.laws import make_controller
    from stewart_hil.model import Model, forward_kinematics
    from stewart_hil.trajectory import Sequence, load_trajectory, move, prepare, stop_from

    period = float(cfg["run"]["period_s"])
    model = Model.from_config(cfg)
    # -- everything checked before anything moves ---------------------------------------------
    motion = load_trajectory(opts.trajectory, cfg)
    prepare(motion, cfg, model)                      # the motion itself within the workspace
    controller = make_controller(opts.controller, cfg, model)
    out_dir = Path(opts.out_dir) if opts.out_dir is not None else _default_out_dir(cfg, opts)
    out_dir.mkdir(parents=True, exist_ok=True)

    hw = DriveInterface(cfg, bus=bus, log_path=out_dir / "can", echo=echo)
    stop = _StopRequest()
    rt_report = RealtimeReport()
    record: RunRecord | None = None
    events: list[dict[str, Any]] = []
    exit_code = 0
    old_handlers: dict[int, Any] = {}
    summary: dict[str, Any] = {}

    def on_signal(signum: int, _frame: Any) -> None:
        stop.request(f"signal {signal.Signals(signum).name}")

    try:
        hw.configure()                               # budget, commissioning (raises: exit 2)
        # -- read the legs, FK to the current pose, plan the move to the start ----------------
        y0 = _initial_lengths(hw)
        fk0 = forward_kinematics(model, y0, np.zeros(6))
        if not fk0.ok:
            raise StewartError(f"forward kinematics of the initial leg lengths "
                               f"{np.round(y0, 4).tolist()} failed: {fk0.reason}")
        q0 = fk0.q
        echo("initial pose     " + " ".join(f"{v:.3f}" for v in pose_to_report(q0))
             + "  (mm, deg)")
        move_s = float(cfg["run"]["move_to_start_s"])
        full = Sequence([move(q0, motion.start_pose, move_s), motion],
                        name=f"{motion.name} with move-to-start")
        # the move is workspace-checked too, against the bare limits: it starts where the
        # platform happens to rest, which may be inside the motion's margin
        bare = cfg.with_overrides(["control.workspace.leg_margin_m=0"])
        table = prepare(full, bare, model)
        controller.reset(table, y0=y0)
        n_cycles = len(table) if opts.max_cycles is None else min(len(table), opts.max_cycles)
        stop_n = int(math.ceil(float(cfg["run"]["stop_ramp_s"]) / period))
        hold_n = int(math.ceil(opts.hold_s / period))
        record = RunRecord(out_dir, record_columns(), n_cycles + stop_n + hold_n + 8)
        if opts.handle_signals and threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                old_handlers[s] = signal.signal(s, on_signal)

        if not opts.dry_run:
            hw.activate()
            echo("drives           operation enabled (CST)")
        else:
            echo("drives           left disabled: dry run, torques recorded, not sent")
        hw.begin_cyclic()
        rt_report = apply_realtime(cfg["run"]["realtime"], enable=not opts.lockstep)
        for line in rt_report.lines():
            echo(f"realtime         {line}")
        exit_code = _cycle_loop(bare, opts, hw, controller, model, table, n_cycles, record, stop,
                                events, stop_from, prepare, stop_n, hold_n, q0)
    except KeyboardInterrupt:
        stop.request("interrupted")
    except StewartError:
        if record is None:      # refused before motion: nothing moved, no record
            _close_quietly(hw)
            raise
        stop.request("error", fault=True)
        exit_code = 1
        raise
    finally:
        release_realtime()
        for s, h in old_handlers.items():
            signal.signal(s, h)
        problems = []
        if hw.state.value in ("active", "fault"):
            problems += hw.deactivate(quick_stop=stop.fault)
        hw.end_cyclic()
        problems += hw.close()
        if record is not None:
            summary = _summary(cfg, opts, hw, controller, record, stop, events, rt_report,
                               problems)
            record.close(summary)
            if opts.plots:
                _plots(record, out_dir, period, f"{opts.trajectory} / {opts.controller}")
    if stop.fault and exit_code == 0:
        exit_code = 1
    return RunResult(exit_code, out_dir, summary)


def _initial_lengths(hw: Any) -> np.ndarray:
    """Leg lengths read by SDO (0x6064) before anything moves."""
    from stewart_hil import cia402

    com = hw.commissioner
    counts = [com.read(n, cia402.OD_POSITION_ACTUAL, 0, "i32", "position actual")
              for n in hw.node_ids]
    return np.asarray(hw.scaling.counts_to_length(counts), dtype=float)


def _close_quietly(hw: Any) -> None:
    try:
        hw.close()
    except Exception:  # noqa: BLE001 - already failing; the first error is what the user sees
        pass


def _cycle_loop(cfg: "Config", opts: RunOptions, hw: Any, controller: Any, model: Any,
                table: Any, n_cycles: int, record: RunRecord, stop: _StopRequest,
                events: list[dict[str, Any]], stop_from: Any, prepare: Any, stop_n: int,
                hold_n: int, q0: np.ndarray) -> int:
    from stewart_hil.model import forward_kinematics

    period = float(cfg["run"]["period_s"])
    lockstep = opts.lockstep
    late_limit = float(cfg["run"]["late_fraction"]) * period
    wait_rt = opts.tpdo_wait_fraction * period
    wait_lock = float(cfg["drive"]["lockstep_timeout_s"]) * 0.5
    g = cfg["platform"]["geometry"]
    soft_lo, soft_hi = g["leg_min_m"], g["leg_max_m"]
    stale_limit = int(cfg["can"]["stale_cycles"])
    pacer = Pacer(period, float(cfg["run"]["spin_s"]))
    q_prev = q0.copy()
    phase = PHASES["start"]
    motion_start = int(round(float(cfg["run"]["move_to_start_s"]) / period))
    k = 0                 # row of the active table
    cycle = 0
    stopping = False
    hold_left = hold_n
    if not lockstep:
        pacer.start()
    perf = time.perf_counter
    while True:
        if stop.reason is not None and not stopping:
            # one stop path: smooth ramp to hold from the current desired state
            stopping = True
            kk = min(k, len(table) - 1)
            seg = stop_from(table.q_d[kk], table.q_d_dot[kk], table.q_d_ddot[kk],
                            float(cfg["run"]["stop_ramp_s"]))
            if stop.fault:
                break     # unhealthy loop: no ramp, straight to disable
            try:
                table = prepare(seg, cfg, model)
            except StewartError as exc:
                stop.request(f"stop ramp refused: {exc}", fault=True)
                break
            controller.bind(table)
            k = 0
            phase = PHASES["stop"]
        if not stopping and k >= n_cycles:
            stop.request("end of motion")
            continue
        if stopping and k >= len(table):
            if hold_left <= 0:
                break
            hold_left -= 1
            phase = PHASES["hold"]
        lateness = math.nan
        if not lockstep:
            _, lateness = pacer.wait()
        t_sync = perf()
        hw.sync()
        if opts.fault_hook is not None:
            opts.fault_hook(cycle)
        complete = hw.wait_tpdos(wait_lock if lockstep else wait_rt)
        t_rx = perf()
        m = hw.read()
        y = m.lengths_m
        kk = min(k, len(table) - 1)
        u = controller.update(kk, y)
        t_c = perf()
        hw.write(u)
        t_w = perf()
        # -- after the command is out: FK, safety, record -------------------------------------
        fk = forward_kinematics(model, y, q_prev, tol=1e-10, max_iter=8)
        if fk.ok:
            q_prev = fk.q
        max_age = int(m.age_cycles.max()) if len(m.age_cycles) else 0
        if m.events:
            for ev in m.events:
                events.append({"cycle": cycle, "kind": ev.kind, "node": ev.node,
                               "code": ev.code, "message": str(ev)})
            stop.request(f"drive event: {m.events[0]}", fault=True)
        elif max_age > stale_limit:
            stale_legs = [i + 1 for i in np.flatnonzero(m.stale)]
            stop.request(f"TPDO of leg(s) {stale_legs} older than {stale_limit} cycles",
                         fault=True)
        elif np.any(m.faulted):
            stop.request(f"drive fault in statusword of leg(s) "
                         f"{[i + 1 for i in np.flatnonzero(m.faulted)]}", fault=True)
        elif not fk.ok:
            stop.request(f"forward kinematics failed: {fk.reason}", fault=True)
        elif np.any(y < soft_lo) or np.any(y > soft_hi):
            bad = [i + 1 for i in np.flatnonzero((y < soft_lo) | (y > soft_hi))]
            stop.request(f"leg(s) {bad} outside the soft limits [{soft_lo}, {soft_hi}] m",
                         fault=True)
        elif controller.fault:
            stop.request("controller fault (non-finite input or output)", fault=True)
        elif not complete and lockstep:
            stop.request("lockstep: TPDOs missing after the timeout", fault=True)
        row = record.row()
        row[0] = cycle
        row[1] = cycle * period
        row[2] = phase
        row[3:9] = table.q_d[kk]
        row[9:15] = fk.q if fk.ok else np.nan
        row[15:21] = table.y_d[kk]
        row[21:27] = y
        row[27:33] = u
        rec = controller.record()
        row[33:39] = rec["Fc_hat"]
        row[39:45] = rec["Fv_hat"]
        row[45:51] = rec["F_L_hat"]
        row[51] = 1.0 if fk.ok else 0.0
        row[52] = fk.iterations
        row[53] = max_age
        row[54] = controller.status
        row[55] = lateness
        row[56] = t_c - t_rx
        row[57] = t_rx - t_sync
        row[58] = t_w - t_c
        row[59] = perf() - t_sync
        row[60] = 1.0 if (phase == PHASES["motion"] and table.window[kk]) else 0.0
        if not stopping:
            if k + 1 >= motion_start:
                phase = PHASES["motion"]
        k += 1
        cycle += 1
        if not lockstep and not math.isnan(lateness) and lateness > late_limit:
            pass  # counted in the summary
    return 1 if stop.fault else 0


def _summary(cfg: "Config", opts: RunOptions, hw: Any, controller: Any, record: RunRecord,
             stop: _StopRequest, events: list[dict[str, Any]], rt: RealtimeReport,
             problems: list[str]) -> dict[str, Any]:
    period = float(cfg["run"]["period_s"])
    n = record.n
    mask = record.col("window") == 1.0
    q_d = record.cols("q_d")
    q = record.cols("q")
    lat = record.col("lateness_s")
    cyc = record.col("cycle_s")
    late_limit = float(cfg["run"]["late_fraction"]) * period
    timing = {
        "period_s": period,
        "lockstep": opts.lockstep,
        "cycles": n,
        "lateness_us": percentiles(lat, 1e6),
        "compute_us": percentiles(record.col("compute_s"), 1e6),
        "tpdo_latency_us": percentiles(record.col("tpdo_latency_s"), 1e6),
        "rpdo_send_us": percentiles(record.col("rpdo_send_s"), 1e6),
        "cycle_us": percentiles(cyc, 1e6),
        "late_cycles": int(np.sum(lat > late_limit)) if not opts.lockstep else 0,
        "late_limit_us": late_limit * 1e6,
        "overruns": int(np.sum(cyc > period)) if not opts.lockstep else 0,
    }
    return {
        "trajectory": opts.trajectory,
        "controller": opts.controller,
        "dry_run": opts.dry_run,
        "stop_reason": stop.reason,
        "fault": stop.fault,
        "tracking_errors": tracking_errors(q_d, q, mask) if mask.any() else None,
        "evaluated_cycles": int(mask.sum()),
        "fk_failures": int(np.sum(record.col("fk_ok") == 0)),
        "timing": timing,
        "realtime": rt.items,
        "bus_load": hw.budget.fraction,
        "bus_counters": hw.counters,
        "events": events,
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
    echo(f"stop: {summary.get('stop_reason')}   fault: {summary.get('fault')}")
    if te:
        echo("tracking error over the evaluated window (FK pose - desired):")
        for dof, v in te.items():
            if v["max_abs_error"] is None:
                continue
            echo(f"  {dof:6s} max {v['max_abs_error']:8.4f} {v['unit']:3s}  "
                 f"rms {v['rms_error']:8.4f} {v['unit']}")
    tm = summary.get("timing", {})
    if tm:
        lat = tm.get("lateness_us", {})
        echo(f"timing: {tm.get('cycles')} cycles, compute p50 "
             f"{_fmt(tm['compute_us']['p50'])} us p99 {_fmt(tm['compute_us']['p99'])} us; "
             f"lateness p99 {_fmt(lat.get('p99'))} us max {_fmt(lat.get('max'))} us; "
             f"late {tm.get('late_cycles')} overruns {tm.get('overruns')}")
    echo(f"bus load: {summary.get('bus_load', 0) * 100:.1f} % of the period")


def _fmt(v: Any) -> str:
    return "-" if v is None else f"{v:.0f}"


def dump_json(path: Path, obj: Any) -> None:
    from stewart_hil.runtime.record import _clean

    path.write_text(json.dumps(_clean(obj), indent=2) + "\n")
