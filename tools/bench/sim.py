#!/usr/bin/env python3
"""Lockstep speed, cost per part, memory and closing cost of `stewart-hil sim`, and the wall time
of `stewart-hil compare`.

    .venv/bin/python tools/bench/sim.py [--smoke] [--repeats 3] [--no-compare] [--no-numpy]

Prints one JSON object:

- ``realtime_factor``: rig time over loop wall time of the default ``stewart-hil sim`` (RJTSC on
  the paper's roll test against the in-process rig, lockstep), from its own run.json (``timing``:
  ``cycles`` x ``period_s`` / ``loop_wall_s``, the cyclic phase from the first cycle to the
  last: start-up, commissioning and closing are not in it); the median of ``--repeats`` runs of
  the command as a user starts it (a subprocess each), all of them in ``runs``. Goal >= 5,
  stretch 10.
- ``cycles_per_s``: the same, in cycles per wall second.
- ``parts_us``: mean wall time per cycle of each part (run.json ``timing.parts_us``, the median
  run): ``master`` (the drive interface's calls: SYNC, TPDO dispatch, read, write, the rig's
  share taken out), ``rig_drives`` (the six emulated drives and the rig's dispatch), ``plant``
  (MuJoCo and the friction law), ``control`` (``controller.update``), ``forward_kinematics``,
  ``safety`` (the per-cycle checks) and ``record`` (the row, the incremental statistics, the CAN
  log's commit).
- ``overhead_ratio``: loop wall time per cycle over the sum of the parts (the loop's own
  bookkeeping). Goal <= 1.15.
- ``cpu_us_per_cycle``: the sim process's CPU (user + system, every thread) over the loop, per
  cycle: compared with the wall per cycle it shows whether the loop waited on anything.
- ``numpy``: the same default sim with the compiled parts off (``STEWART_HIL_NATIVE=0``: the
  control laws' cycle, stewart_hil/control/_lawc.c, and the forward kinematics steps,
  stewart_hil/model/_fkc.c, in numpy), one run after each of the above: its median
  ``realtime_factor`` and ``parts_us``, ``speedup_median`` (the paired ratio of the realtime
  factors) and the largest difference of the roll tracking error between the pairs.
  Informational; ``--no-numpy`` skips it.
- ``compare_wall_s``: wall time of ``stewart-hil compare`` with its defaults (three laws, six
  motions, two jobs), as a user starts it. Goal <= 40 s.
- ``rss_growth_mb_per_hour``: the resident memory of a process running a long lockstep run
  (``--long-s`` of rig time, the roll motion repeated), sampled every 2000 cycles from inside the
  loop; the least-squares slope over the second half of the samples, per hour of rig time.
  Goal <= 100.
- ``close_s_per_hour``: the time from the loop's end to the run's return (drives disabled, CAN
  log and record closed, summary, plots), for a run of ``--long-s`` and one of a fifth of it,
  both in the binary-only record (the form a run longer than ``run.record.text_max_s`` takes):
  the slope of that time over the run's length, per hour of run. ``close_s`` gives both. Goal
  <= 10 (the text formats cost about 80 s (CSV) + 4 min (ASC) per hour and are written only for
  short runs or on request: ``stewart-hil export``).
- ``verdict``: each goal, the measured value, passed or not (``ok``: all judged goals passed);
  ``--smoke`` shrinks every run (a few seconds each) and marks the verdict ``smoke``: its speed
  figures are not judged.

The machine is shared (2 vCPUs): ``load_before`` is the 1-minute load average before the runs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from _host import reference_us  # noqa: E402
from _verdict import Verdict  # noqa: E402

EXE = Path(sys.executable).with_name("stewart-hil")
GOALS = {"realtime_factor": (">=", 5.0), "overhead_ratio": ("<=", 1.15),
         "compare_wall_s": ("<=", 40.0), "rss_growth_mb_per_hour": ("<=", 100.0),
         "close_s_per_hour": ("<=", 10.0)}
STRETCH = {"realtime_factor": 10.0}


def _cmd() -> list[str]:
    return [str(EXE)] if EXE.exists() else [sys.executable, "-m", "stewart_hil.cli"]


def _env() -> dict[str, str]:
    return dict(os.environ, MPLBACKEND="Agg", PYTHONPATH=str(ROOT))


def sim_runs(work: Path, repeats: int, cycles: int | None, numpy_: bool = False
             ) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """``stewart-hil sim`` as a user runs it; the loop's figures from each run.json. With
    ``numpy_`` each run is followed by one with the compiled parts off (STEWART_HIL_NATIVE=0),
    interleaved so that the host's drift falls on both alike: (runs, numpy runs)."""
    runs: list[dict[str, Any]] = []
    nruns: list[dict[str, Any]] = []
    for i in range(repeats):
        runs.append(_sim_run(work / f"sim{i}", cycles, {}))
        if numpy_:
            nruns.append(_sim_run(work / f"sim{i}-numpy", cycles, {"STEWART_HIL_NATIVE": "0"}))
    return runs, nruns


def _sim_run(out: Path, cycles: int | None, env_extra: dict[str, str]) -> dict[str, Any]:
    args = _cmd() + ["sim", "--out", str(out), "--no-live"]
    if cycles is not None:
        args += ["--cycles", str(cycles)]
    t0 = time.perf_counter()
    p = subprocess.run(args, cwd=out.parent, env={**_env(), **env_extra},
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"sim failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    rj = json.loads((out / "run.json").read_text())
    tm = rj["timing"]
    return {"wall_s": wall, "cycles": tm["cycles"], "loop_wall_s": tm["loop_wall_s"],
            "ended_normally": rj.get("exit_code") == 0 and not rj.get("fault"),
            "realtime_factor": tm["cycles"] * tm["period_s"] / tm["loop_wall_s"],
            "parts_us": tm["parts_us"], "overhead_ratio": tm["overhead_ratio"],
            "cpu_us_per_cycle": tm.get("loop_cpu_s", math.nan) / tm["cycles"] * 1e6,
            "tracking_roll_deg": (rj.get("tracking_errors") or {}).get(
                "roll", {}).get("max_abs_error")}


def compare_wall(work: Path, smoke: bool) -> float:
    args = _cmd() + ["compare", "--out", str(work / "cmp")]
    if smoke:                                   # one law on one short roll motion
        short = work / "roll-short.yaml"
        short.write_text("trajectory:\n  periods: 1\n  ramp_in_s: 0.2\n  ramp_out_s: 0.2\n"
                         "  sines:\n    - {dof: roll, amplitude: 3.0, frequency_hz: 1.0}\n")
        args += ["--controllers", "RJTSC", "--motions", str(short), "--set",
                 "run.move_to_start_s=0.5"]
    t0 = time.perf_counter()
    p = subprocess.run(args, cwd=work, env=_env(), capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"compare failed ({p.returncode}): {p.stderr.strip()[-400:]}")
    return time.perf_counter() - t0


def _long_trajectory(path: Path, seconds: float) -> None:
    freq = 0.3
    periods = max(1, int(math.ceil(seconds * freq)))
    path.write_text("# tools/bench/sim.py: config/trajectories/roll.yaml, repeated\n"
                    "trajectory:\n"
                    f"  description: \"roll 7.0 deg / {freq} Hz, {periods} periods (bench)\"\n"
                    f"  periods: {periods}\n"
                    "  sines:\n"
                    f"    - {{dof: roll, amplitude: 7.0, frequency_hz: {freq}}}\n")


def long_run(work: Path, seconds: float, tag: str) -> dict[str, Any]:
    """One long lockstep run in this process (binary record only), its RSS sampled from the
    loop every 2000 cycles, and its closing time."""
    from stewart_hil.config import load_config
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.sim import simulate

    traj = work / f"long-{tag}.yaml"
    _long_trajectory(traj, seconds)
    cfg = load_config(None, [])
    page = os.sysconf("SC_PAGE_SIZE")
    samples: list[tuple[int, float]] = []

    def sample(cycle: int) -> None:
        if cycle % 2000 == 0:
            with open("/proc/self/statm") as fh:
                samples.append((cycle, int(fh.read().split()[1]) * page / 1e6))

    opts = RunOptions(trajectory=str(traj), controller="RJTSC", lockstep=True,
                      out_dir=work / f"long-{tag}", plots=True, live=False,
                      handle_signals=False, text=False, mcap=False, fault_hook=sample)
    res = simulate(cfg, opts, echo=lambda line: None)
    if res.exit_code != 0:
        raise SystemExit(f"long run ({tag}) ended with {res.exit_code}: "
                         f"{res.summary.get('stop_reason')}")
    tm = res.summary["timing"]
    period = float(tm["period_s"])
    half = samples[len(samples) // 2:]
    slope = math.nan
    if len(half) >= 3:
        c = np.array([s[0] for s in half], dtype=float) * period / 3600.0   # hours of run
        m = np.array([s[1] for s in half])
        slope = float(np.polyfit(c, m, 1)[0])
    return {"run_s": tm["cycles"] * period, "close_s": res.summary.get("close_s"),
            "rss_mb_first": samples[0][1] if samples else None,
            "rss_mb_last": samples[-1][1] if samples else None,
            "rss_slope_mb_per_hour": slope, "realtime_factor": tm["cycles"] * period /
            tm["loop_wall_s"]}


def verdict(res: dict[str, Any], smoke: bool) -> dict[str, Any]:
    """Issue 13's goals for these figures (tools/bench/_verdict.py); a smoke run's tiny runs
    show that the code paths work, their speed is not judged."""
    v = Verdict(smoke=smoke)
    for key, (op, goal) in GOALS.items():
        if smoke:
            v.not_judged(key, op, goal, "smoke: tiny runs", measured=res.get(key),
                         source="issue 13")
        else:
            v.check(key, res.get(key), op, goal, source="issue 13")
    for key, goal in STRETCH.items():
        if smoke:
            v.not_judged(f"{key}_stretch", ">=", goal, "smoke: tiny runs",
                         measured=res.get(key), source="issue 13", stretch=True)
        else:
            v.check(f"{key}_stretch", res.get(key), ">=", goal, source="issue 13", stretch=True)
    runs = res.get("runs") or []
    v.check("every_sim_run_ended_normally", all(r.get("ended_normally") for r in runs), "==",
            True, kind="correctness", source="issue 13")
    return v.as_dict()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="tiny runs (seconds), not judged")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--long-s", type=float, default=240.0,
                    help="rig time of the long run (memory, closing cost)")
    ap.add_argument("--no-compare", action="store_true")
    ap.add_argument("--no-numpy", action="store_true",
                    help="skip the reference runs with the compiled parts off "
                         "(STEWART_HIL_NATIVE=0)")
    ap.add_argument("--keep", metavar="DIR", help="keep the runs in DIR")
    args = ap.parse_args(argv)
    smoke = args.smoke
    repeats = 1 if smoke else args.repeats
    long_s = 12.0 if smoke else args.long_s
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench-sim-"))
    work.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {"load_before": os.getloadavg()[0], "smoke": smoke,
                           "reference_us": {"before": reference_us()}}
    runs, nruns = sim_runs(work, repeats, 400 if smoke else None, not args.no_numpy)
    res["reference_us"]["after_sim_runs"] = reference_us()
    med = sorted(runs, key=lambda r: r["realtime_factor"])[len(runs) // 2]
    if nruns:
        nmed = sorted(nruns, key=lambda r: r["realtime_factor"])[len(nruns) // 2]
        res["numpy"] = {
            "realtime_factor": nmed["realtime_factor"], "parts_us": nmed["parts_us"],
            "speedup_median": float(np.median([a["realtime_factor"] / b["realtime_factor"]
                                               for a, b in zip(runs, nruns)])),
            # the laws' two forms give the same commands to the bit; the forward kinematics'
            # agree to rounding, so the FK-measured tracking error may differ by that much
            "tracking_roll_deg_max_delta": max(
                (abs(a["tracking_roll_deg"] - b["tracking_roll_deg"]) for a, b in zip(runs, nruns)
                 if a["tracking_roll_deg"] is not None and b["tracking_roll_deg"] is not None),
                default=None),
            "runs": nruns}
    res.update({"realtime_factor": med["realtime_factor"],
                "cycles_per_s": med["cycles"] / med["loop_wall_s"],
                "parts_us": med["parts_us"], "overhead_ratio": med["overhead_ratio"],
                "cpu_us_per_cycle": med["cpu_us_per_cycle"],
                "sim_command_wall_s": med["wall_s"], "runs": runs})
    res["compare_wall_s"] = None if args.no_compare else compare_wall(work, smoke)
    short = long_run(work, long_s / 5.0, "short")
    long = long_run(work, long_s, "long")
    res["rss_growth_mb_per_hour"] = long["rss_slope_mb_per_hour"]
    dt = long["run_s"] - short["run_s"]
    res["close_s_per_hour"] = (long["close_s"] - short["close_s"]) / dt * 3600.0 if dt > 0 \
        else None
    res["close_s"] = {"short": short, "long": long}
    res["verdict"] = verdict(res, smoke)
    print(json.dumps(res))
    if not args.keep:
        import shutil

        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
