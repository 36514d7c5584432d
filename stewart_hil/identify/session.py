"""One identification end to end: plan and check, run over CAN (in-process rig or an external
drive), analyse, fit, write the outputs. The CLI and the tests call :func:`identify`.
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from stewart_hil.config.loader import Config
from stewart_hil.identify.analysis import (
    FitResult,
    Point,
    Recording,
    RecordingBuilder,
    extract_points,
    fit_friction,
)
from stewart_hil.identify.protocol import Plan, describe, load_plan
from stewart_hil.identify.runner import Runner, StrokeHook
from stewart_hil.identify.weights import InteractiveWeightChanger, RigWeightChanger, WeightChanger
from stewart_hil.transport import in_process as in_process_interface

_channels = itertools.count()


@dataclass
class Outcome:
    plan: Plan
    fit: FitResult
    points: list[Point]
    recording: Recording
    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    timing: dict[str, float] = field(default_factory=dict)
    truth: dict[str, float] | None = None
    info: dict[str, Any] = field(default_factory=dict)


def rig_truth(cfg: Config) -> dict[str, float]:
    """The emulated single-cylinder rig's true friction law (rig.friction with the spread of
    the cylinder it carries): for reporting against, never used by the identification."""
    f = cfg["rig"]["friction"]
    s = float(f["spread"][cfg["rig"]["single"]["cylinder_index"]])
    return {"coulomb_offset_n": f["coulomb_offset_n"] * s,
            "coulomb_load_slope": f["coulomb_load_slope"] * s,
            "viscous_ns_per_m": f["viscous_ns_per_m"] * s}


class _LockedRigChanger(RigWeightChanger):
    """set_weight under the rig's lock (its receive thread steps the plant)."""

    def __init__(self, rig: Any) -> None:
        super().__init__(rig.plant)
        self.rig = rig

    def begin(self, weight_kg: float, series: int, total: int) -> None:
        with self.rig.lock:
            super().begin(weight_kg, series, total)


class _ApplyingChanger(WeightChanger):
    """prompt mode with the in-process rig: ask the operator, then put the answer on the rig."""

    def __init__(self, ask: WeightChanger, rig: WeightChanger) -> None:
        self.ask, self.rig = ask, rig

    def begin(self, weight_kg: float, series: int, total: int) -> None:
        self.ask.begin(weight_kg, series, total)
        self._series = (series, total)

    def poll(self) -> float | None:
        got = self.ask.poll()
        if got is not None:
            self.rig.begin(got, *self._series)
        return got

    def close(self) -> None:
        self.ask.close()


def default_out_dir(cfg: Config) -> Path:
    return Path(cfg["run"]["out_dir"]) / f"identify-{time.strftime('%Y%m%d-%H%M%S')}"


def identify(cfg: Config, out_dir: str | Path | None = None, *, in_process: bool | None = None,
             lockstep: bool | None = None, changer: WeightChanger | None = None,
             on_stroke: StrokeHook | None = None, echo: Callable[[str], None] | None = None,
             plots: bool = True, wrap_changer: Callable[[WeightChanger], WeightChanger] | None
             = None, on_finish: Callable[[Any, Any], None] | None = None,
             monitor: Any = None) -> Outcome:
    """Plan, check (refuses before anything moves), run, analyse, fit and write the outputs.

    ``in_process`` (default: ``can.interface`` is ``virtual``): start the single-cylinder rig in
    this process on a private virtual channel and change its weight directly; otherwise talk to
    ``can.interface``/``can.channel`` (an external rig process or a real drive) and ask the
    operator at each weight change. ``lockstep`` (default: ``in_process``): SYNC as soon as the
    TPDOs are in; otherwise SYNC paced at ``identify.period_s``. ``on_finish(rig, drive)`` is
    called after the last stroke, before anything is stopped (tests inspect the rig there; rig
    is None for an external drive). ``monitor`` (a :class:`stewart_hil.monitor.MonitorAddress`):
    the live view in Foxglove (stewart_hil.monitor.identify), listening before anything moves."""
    plan = load_plan(cfg)                       # ProtocolRefused before anything moves
    live = _start_monitor(cfg, plan, monitor)   # ConfigError (--monitor) before anything moves
    try:
        return _identify(cfg, plan, out_dir, in_process, lockstep, changer, on_stroke, echo,
                         plots, wrap_changer, on_finish, live)
    finally:
        if live is not None:
            live[0].stop()
            live[1].close()


def _start_monitor(cfg: Config, plan: Plan, addr: Any) -> tuple[Any, Any] | None:
    """The live view's ring and monitor process (None without an address)."""
    if addr is None:
        return None
    from stewart_hil.identify.analysis import COLUMNS
    from stewart_hil.monitor.identify import IdentifySettings
    from stewart_hil.monitor.live import Monitor
    from stewart_hil.spool import Ring

    ring = Ring(8 * len(COLUMNS), name="identify")
    mon = cfg["run"]["monitor"]
    m = Monitor(addr, ring.fd, list(COLUMNS), IdentifySettings.from_plan(cfg, plan),
                rate_hz=float(mon["rate_hz"]), queue=int(mon["queue"]),
                client_backlog=int(mon["client_backlog"]), kind="identify",
                title="stewart-hil identify-friction")
    try:
        m.start()
    except BaseException:
        ring.close()
        raise
    return m, ring


class _TappedBuilder(RecordingBuilder):
    """The runner's recording, each sample also put into the live view's ring (ten float64
    copied into shared memory on the loop's thread: about a microsecond)."""

    def __init__(self, capacity: int, ring: Any) -> None:
        super().__init__(capacity)
        self._ring = ring
        self._pack = struct.Struct("<10d").pack

    def append(self, t: float, stroke: int, phase: int, v_cmd: float, x: float, v: float,
               force: float, torque_pm: int, statusword: int, weight: float) -> None:
        super().append(t, stroke, phase, v_cmd, x, v, force, torque_pm, statusword, weight)
        self._ring.put(self._pack(t, stroke, phase, v_cmd, x, v, force, torque_pm, statusword,
                                  weight))


def _identify(cfg: Config, plan: Plan, out_dir: str | Path | None, in_process: bool | None,
              lockstep: bool | None, changer: WeightChanger | None, on_stroke: StrokeHook | None,
              echo: Callable[[str], None] | None, plots: bool,
              wrap_changer: Callable[[WeightChanger], WeightChanger] | None,
              on_finish: Callable[[Any, Any], None] | None, live: tuple[Any, Any] | None
              ) -> Outcome:
    p = plan.protocol
    out = Path(out_dir) if out_dir is not None else default_out_dir(cfg)
    out.mkdir(parents=True, exist_ok=True)
    if in_process is None:
        in_process = in_process_interface(cfg["can"]["interface"])
    if lockstep is None:
        lockstep = in_process
    echo = echo or (lambda line: None)

    import can

    from stewart_hil.identify.drive import VelocityDrive, protocol_config

    rig = None
    rig_bus = None
    bus = None
    truth = None
    run_cfg = cfg
    if in_process:
        from drives.rig import Rig

        channel = f"stewart-hil-identify-{os.getpid()}-{next(_channels)}"
        run_cfg = _with(cfg, {"can.interface": "inprocess", "can.channel": channel})
        pcfg = protocol_config(run_cfg)
        # the rig boots with the first weight on (it holds by friction before the drive is on)
        pcfg.data["rig"]["single"]["weight_kg"] = p.weights_kg[0]
        rig_bus = can.Bus(interface="inprocess", channel=channel)
        bus = can.Bus(interface="inprocess", channel=channel)
        rig = Rig(pcfg, rig_bus, single_cylinder=True, lockstep=True)
        truth = rig_truth(cfg)
    pacer = None
    if not lockstep:
        from stewart_hil.runtime.pacing import Pacer

        pacer = Pacer(p.period_s, float(cfg["run"]["spin_s"]), bool(cfg["run"]["spin_adaptive"]),
                      float(cfg["run"]["spin_tolerance_s"]))
    if changer is None:
        if in_process:
            changer = _LockedRigChanger(rig)
            if p.weight_change == "prompt":
                changer = _ApplyingChanger(InteractiveWeightChanger(), changer)
        else:
            changer = InteractiveWeightChanger()
    if wrap_changer is not None:
        changer = wrap_changer(changer)
    drive = VelocityDrive(run_cfg, bus, log_path=out / "identify", pacer=pacer, echo=echo)
    asks = not in_process or p.weight_change == "prompt"
    idle = (lambda: time.sleep(p.period_s)) if (lockstep and asks) else None
    runner = Runner(plan, drive, changer, on_stroke=on_stroke, idle=idle)
    if live is not None:
        runner.rec = _TappedBuilder(runner.rec.buf.shape[0], live[1])
    t0 = time.perf_counter()
    rec: Recording | None = None
    error: BaseException | None = None
    try:
        if rig is not None:
            rig.start()
        rec = runner.run()
        if on_finish is not None:
            on_finish(rig, drive)
    except BaseException as exc:
        error = exc
        raise
    finally:
        problems = drive.stop()
        if rig is not None:
            rig.stop()
        for b in (bus, rig_bus):
            if b is not None:
                b.shutdown()
        wall = time.perf_counter() - t0
        partial = rec if rec is not None else runner.recording()
        from stewart_hil.identify.report import write_samples_csv

        write_samples_csv(out / "samples.csv", partial)
        if error is not None:
            (out / "identify.json").write_text(json.dumps(_clean({
                "error": str(error), "plan": describe(plan), "strokes_completed":
                runner.completed, "shutdown_problems": problems}), indent=2) + "\n")
    assert rec is not None
    timing = {"wall_s": wall, "simulated_s": len(rec) * p.period_s, "cycles": len(rec),
              "realtime_factor": len(rec) * p.period_s / wall if wall > 0 else float("nan"),
              "us_per_cycle": wall / max(1, len(rec)) * 1e6}
    outcome = analyse(plan, rec, out, truth=truth, plots=plots,
                      info={"mode": ("in-process rig, lockstep" if in_process else
                                     f"{cfg['can']['interface']} {cfg['can']['channel']}, "
                                     + ("lockstep" if lockstep else "real-time")),
                            "CAN log": str(drive.log_path) if drive.log_path else "-",
                            "bus load": f"{drive.budget.fraction * 100:.1f} % of the period"},
                      timing=timing)
    outcome.info["shutdown_problems"] = problems
    return outcome


def analyse(plan: Plan, rec: Recording, out: Path, *, truth: dict[str, float] | None = None,
            plots: bool = True, info: dict[str, Any] | None = None,
            timing: dict[str, float] | None = None) -> Outcome:
    """Points, fit and every output file from a recording (also for re-analysing samples.csv)."""
    from stewart_hil.identify import report

    points = extract_points(rec, plan)
    fit = fit_friction(points, plan.protocol)
    info = dict(info or {})
    timing = dict(timing or {})
    if timing:
        info["timing"] = (f"{timing['simulated_s']:.1f} s of protocol in {timing['wall_s']:.1f} s "
                          f"({timing['realtime_factor']:.1f}x real time, {timing['cycles']} "
                          f"SYNC cycles)")
    files = {
        "friction.yaml": report.write_friction_yaml(out / "friction.yaml", fit),
        "points.csv": report.write_points_csv(out / "points.csv", fit.points),
    }
    if not (out / "samples.csv").exists():
        files["samples.csv"] = report.write_samples_csv(out / "samples.csv", rec)
    else:
        files["samples.csv"] = out / "samples.csv"
    md = report.summary_markdown(plan, fit, info, truth)
    (out / "summary.md").write_text(md)
    files["summary.md"] = out / "summary.md"
    if plots:
        files["friction.png"] = report.plot_friction(out / "friction.png", plan, fit)
        files["windows.png"] = report.plot_windows(out / "windows.png", plan, rec, fit.points)
        files["window_detail.png"] = report.plot_stroke_details(out / "window_detail.png", plan,
                                                                rec, fit.points)
    summary = {"plan": describe(plan), "friction": fit.friction_yaml(), "timing": timing,
               "truth": truth, "info": info,
               "relative_error": ({k: getattr(fit, k) / v - 1.0 for k, v in truth.items() if v}
                                  if truth else None)}
    (out / "identify.json").write_text(json.dumps(_clean(summary), indent=2) + "\n")
    files["identify.json"] = out / "identify.json"
    return Outcome(plan, fit, fit.points, rec, out, files, timing, truth, info)


def _with(cfg: Config, values: dict[str, Any]) -> Config:
    data = copy.deepcopy(cfg.data)
    for key, v in values.items():
        node = data
        parts = key.split(".")
        for part in parts[:-1]:
            node = node[part]
        node[parts[-1]] = v
    return Config(data, dict(cfg.sources), cfg.root)


def _clean(obj: Any) -> Any:
    from stewart_hil.runtime.record import _clean as clean

    return clean(obj)
