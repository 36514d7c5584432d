"""The campaign engine's throughput: runs per hour on one and two Ray workers, the scaling from one
to two, and Ray's overhead per run against the bare run; prints ONE JSON object (docs/study.md,
"Throughput").

    .venv/bin/python tools/bench/campaign.py                 # the paper's roll test, 3 rounds
    .venv/bin/python tools/bench/campaign.py --rounds 5 --motion pitch
    .venv/bin/python tools/bench/campaign.py --smoke         # seconds: a short motion, 1 round

This 2-core machine is shared: what else runs on it changes a run's wall time by 20 % and more
within minutes (``load_avg`` says how busy it was). So the three ways of running are measured in
interleaved rounds, each round on new rigs of the same population, after a warm-up (the first
runs of a process pay imports and first-use caches, a campaign once per worker, not per run):

- bare: :func:`stewart_hil.study.campaign.execute` in this process, no Ray;
- one worker: the engine (:func:`evaluate` with its SQLite store, as a campaign runs) on a local
  Ray of 2 CPUs bound to 127.0.0.1, one task in flight;
- two workers: the same engine, two runs at once.

``runs_per_hour``: 3600 x runs / wall time, per way; ``scaling``: two workers' runs per hour over
twice one worker's (goal >= 0.85 on 2 cores); ``overhead_fraction``: one worker's wall time per
run over the bare run's, minus 1 (goal <= 0.05); both also as the median of the per-round
ratios (``*_rounds``); ``engine_overhead_fraction``: the engine's wall time (submit, wait, fetch,
the store's commit) over the run's own wall time inside its worker, minus 1 (the rest of
``overhead_fraction`` is the run itself being slower or faster in a worker process);
``verdict`` (tools/bench/_verdict.py): the two goals judged from the totals measured here (not
judged in a smoke run: one round of short runs is noise), and every run ended normally.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _verdict import Verdict  # noqa: E402

from stewart_hil.config import load_config  # noqa: E402
from stewart_hil.study.campaign import (RunSpec, evaluate, execute, motion_spec,  # noqa: E402
                                        ray_session)
from stewart_hil.study.store import Store  # noqa: E402
from stewart_hil.study.uncertainty import draw, parameter_columns, rig_config_text  # noqa: E402

GOAL_SCALING = 0.85
GOAL_OVERHEAD = 0.05
#: untimed runs per worker before the rounds
WARM = 2

SMOKE_MOTION = """\
trajectory:
  description: "bench smoke: a short roll"
  sines:
    - {dof: roll, amplitude: 1.0, frequency_hz: 2.0}
  periods: 1
  ramp_in_s: 0.2
  ramp_out_s: 0.1
  hold_start_s: 0.05
  hold_end_s: 0.05
"""


def _specs(cfg: Any, motion: tuple[str, str, str | None], controller: str, first: int,
           n: int, seed: int) -> list[RunSpec]:
    label, source, text = motion
    return [RunSpec(i, rig_config_text(cfg, seed, i), controller, label, source, text, (),
                    parameter_columns(draw(cfg, seed, i))) for i in range(first, first + n)]


def _engine(specs: list[RunSpec], directory: Path, max_in_flight: int,
            statuses: list[str]) -> tuple[float, float]:
    """(the engine's wall time, the mean wall time of a run inside its worker), s; every
    row's status goes to ``statuses``."""
    with Store(directory) as st:
        ev = evaluate(specs, st, max_in_flight=max_in_flight)
    bad = [r for r in ev.rows.values() if r.get("status") == "error"]
    if bad:
        raise RuntimeError(f"a bench run failed: {bad[0].get('reason')}")
    statuses += [str(r["status"]) for r in ev.rows.values()]
    inside = [float(r["wall_s"]) for r in ev.rows.values()]
    return ev.wall_s, sum(inside) / len(inside)


def _bare(spec: RunSpec, statuses: list[str]) -> float:
    t = time.perf_counter()
    row = execute(spec)
    if row["status"] == "error":
        raise RuntimeError(f"a bare run failed: {row.get('reason')}")
    statuses.append(str(row["status"]))
    return time.perf_counter() - t


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="seconds: a short motion, one round")
    ap.add_argument("--rounds", type=int, default=3,
                    help="timed rounds (each: one bare run, one on one worker, two on two)")
    ap.add_argument("--motion", default="roll", help="a motion name or file (default roll)")
    ap.add_argument("--controller", default="RJTSC", choices=("RJTSC", "RJSC", "PIDJSC"))
    ap.add_argument("--seed", type=int, default=0, help="study seed of the rigs (default 0)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be >= 1")
    rounds = 1 if args.smoke else args.rounds
    work = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    t0 = time.perf_counter()
    try:
        cfg = load_config(sets=["run.move_to_start_s=0.6"] if args.smoke else [])
        motion_arg = args.motion
        if args.smoke:
            motion_arg = str(work / "smoke.yaml")
            Path(motion_arg).write_text(SMOKE_MOTION)
        motion = motion_spec(motion_arg, cfg)

        def specs(first: int, n: int) -> list[RunSpec]:
            return _specs(cfg, motion, args.controller, first, n, args.seed)

        bare, one, two, inside1, inside2 = [], [], [], [], []
        statuses: list[str] = []
        with ray_session(cpus=2):
            for s in specs(0, WARM):                                   # warm-up, untimed
                execute(s)
            _engine(specs(100, 2 * WARM), work / "warm", 2, [])
            for r in range(rounds):
                k = 1000 + 10 * r
                bare.append(_bare(specs(k, 1)[0], statuses))
                w, i = _engine(specs(k + 1, 1), work / f"one{r}", 1, statuses)
                one.append(w)
                inside1.append(i)
                w, i = _engine(specs(k + 2, 2), work / f"two{r}", 2, statuses)
                two.append(w)
                inside2.append(i)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    rph = {"bare": 3600.0 * rounds / sum(bare), "1": 3600.0 * rounds / sum(one),
           "2": 3600.0 * 2 * rounds / sum(two)}
    scaling = rph["2"] / (2.0 * rph["1"])
    overhead = sum(one) / sum(bare) - 1.0
    v = Verdict(smoke=bool(args.smoke))
    for name, measured, op, goal in (("scaling", scaling, ">=", GOAL_SCALING),
                                     ("overhead_fraction", overhead, "<=", GOAL_OVERHEAD)):
        if args.smoke:
            v.not_judged(name, op, goal, "smoke: one round of short runs is noise",
                         measured=round(measured, 4), source="issue 14")
        else:
            v.check(name, round(measured, 4), op, goal, source="issue 14")
    v.check("every_run_ended_normally", all(s == "ok" for s in statuses) and bool(statuses),
            "==", True, kind="correctness",
            source="issue 14: the bench's runs are fault-free lockstep runs")
    out = {
        "runs_per_hour": {k: round(v, 1) for k, v in rph.items()},
        "scaling": round(scaling, 3),
        "overhead_fraction": round(overhead, 4),
        "scaling_rounds": round(statistics.median(o / t for o, t in zip(one, two)), 3),
        "overhead_rounds": round(statistics.median(o / b - 1.0 for o, b in zip(one, bare)), 4),
        # the engine alone (submit, wait, fetch, store): its wall time over the run's own in the
        # worker; the rest of overhead_fraction is the run being slower inside a Ray worker
        "engine_overhead_fraction": round(sum(one) / sum(inside1) - 1.0, 4),
        "bare_s_per_run": round(sum(bare) / rounds, 3),
        "ray_s_per_run": {"1": round(sum(one) / rounds, 3), "2": round(sum(two) / (2 * rounds), 3)},
        "run_s_inside_worker": {"1": round(sum(inside1) / rounds, 3),
                                "2": round(sum(inside2) / rounds, 3)},
        "verdict": v.as_dict(),
        "rounds": rounds, "motion": motion[0], "controller": args.controller,
        "smoke": bool(args.smoke), "cpus": os.cpu_count(),
        "load_avg": [round(x, 2) for x in os.getloadavg()],
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
