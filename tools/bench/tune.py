"""The tuning's throughput and whether its budget was enough: trials per hour (measured), the
hours one law's tuning takes at a budget, and for each tuning store given the best cost against
the trial count; prints ONE JSON object (docs/tuning.md, "How long it takes").

    .venv/bin/python tools/bench/tune.py                    # measure: 2 trials, 2 rigs, six motions
    .venv/bin/python tools/bench/tune.py --store runs/tune-rjtsc --store runs/tune-rjsc \\
        --store runs/tune-pidjsc --no-measure               # the three curves, nothing run
    .venv/bin/python tools/bench/tune.py --smoke            # seconds: a tiny motion, one rig

**Measured** (unless ``--no-measure``): a real ``stewart_hil.study.tune.run_tune`` of
``--controller`` (RJTSC: its runs are the slowest) with ``--rigs`` rigs, ``--trials`` trials and
the paper's six tuning motions, no margins, on a local Ray of ``--cpus`` workers (default one per
core), in a temporary directory. ``trials_per_hour``: 3600 x trials / wall time;
``s_per_run``: the mean wall time of a run inside its worker; ``run_s_effective``: the tuning's
wall time per run (what the engine achieves with its workers). ``budget``: the hours a tuning of
``--budget-rigs`` x 6 runs per trial and ``--budget-trials`` trials takes at the measured
``run_s_effective`` (trials only, and with the margins of ``--budget-candidates`` candidates,
each 5 x the trial's runs, the worst case). Goal: one law in about an hour here (issue 15).

**The curves** (``--store DIR``, repeatable, one per law): the running minimum of the trials'
values, the total improvement (first trial - best) and ``late_improvement``: the improvement of
the running minimum over the last third of the trials over the total (docs/tuning.md). The
curve **flattens** when ``late_improvement <= 0.10`` (a tenth or less of the gain came in the
last third: more trials would buy little). The store's own trials per hour (its trials'
durations: what the real tuning achieved) is reported too.

This 2-core machine is shared (``load_avg`` says how busy it was): judge the speed on a quiet
machine.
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

#: the curve flattens when the last third of the trials brought at most this fraction of the
#: total improvement
FLAT_THRESHOLD = 0.10
#: one law's tuning should take about this long here (issue 15)
GOAL_HOURS = 1.0
#: the recommended budget (docs/tuning.md)
BUDGET_RIGS, BUDGET_TRIALS, BUDGET_CANDIDATES = 4, 60, 2

SMOKE_MOTION = """\
trajectory:
  description: "bench smoke: a tiny roll"
  sines:
    - {dof: roll, amplitude: 0.5, frequency_hz: 4.0}
  periods: 1
  ramp_in_s: 0.1
  ramp_out_s: 0.1
  hold_start_s: 0.02
  hold_end_s: 0.02
"""


def measure(controller: str, rigs: int, trials: int, cpus: int | None,
            smoke: bool) -> dict[str, Any]:
    """A real tuning (no margins) in a temporary directory: its wall time per trial and run."""
    from stewart_hil.config import load_config
    from stewart_hil.study import tune
    from stewart_hil.study.campaign import ray_session
    from stewart_hil.study.store import Store

    work = Path(tempfile.mkdtemp(prefix="bench-tune-"))
    try:
        sets = ["rig.initial_pose=[0, 0, 0, 0, 0, 0]"] if smoke else []
        cfg = load_config(sets=sets)
        motions = None
        run_sets = tune.TUNE_SETS
        if smoke:
            (work / "tiny.yaml").write_text(SMOKE_MOTION)
            motions = [str(work / "tiny.yaml")]
            run_sets = ("run.move_to_start_s=0.1", "run.stop_ramp_s=0.1")
        with ray_session(cpus=cpus):           # started before the clock: not a trial's time
            t0 = time.perf_counter()
            res = tune.run_tune(cfg, work / "t", controller=controller, rigs=rigs,
                                trials=trials, seed=0, hw_cfg=tune.hardware_config(None, sets),
                                motions=motions, sets=run_sets,
                                margins=tune.MarginSettings(candidates=0),
                                echo=lambda line: print(line, file=sys.stderr))
            wall = time.perf_counter() - t0
        with Store(work / "t") as st:
            rows = st.rows()
        study = tune.open_study(work / "t", controller, create=False)
        values = [t.value for t in tune.completed(study)]
    finally:
        shutil.rmtree(work, ignore_errors=True)
    runs = len(rows)
    return {
        "controller": controller, "rigs": rigs, "trials": res.trials,
        "motions": "tiny" if smoke else "the paper's six, shortened",
        "runs": runs, "runs_per_trial": runs // max(res.trials, 1),
        "wall_s": round(wall, 1),
        # the study's own time (Ray's start excluded): per trial and per run
        "trials_per_hour": round(3600.0 * res.trials / wall, 1),
        "s_per_trial": round(wall / max(res.trials, 1), 2),
        "s_per_run": round(statistics.mean(float(r["wall_s"]) for r in rows), 3) if rows
        else None,
        "run_s_effective": round(wall / max(runs, 1), 3),
        "statuses": sorted({str(r["status"]) for r in rows}),
        "values": values,
    }


def curve(directory: Path) -> dict[str, Any]:
    """The curve of one tuning store (nothing run)."""
    from stewart_hil.study import tune

    study = tune.open_study(directory, None, create=False)
    trials = tune.completed(study)
    values = [float(t.value) for t in trials]
    best = tune.running_best(values)
    durations = [(t.datetime_complete - t.datetime_start).total_seconds() for t in trials
                 if t.datetime_complete and t.datetime_start]
    # a trial resumed after a kill started long before: leave out durations > 10 x the median
    if durations:
        med = statistics.median(durations)
        durations = [d for d in durations if d <= 10 * med]
    late = tune.flattening(values)
    margins = study.user_attrs.get("margins") or []
    acc = next((m for m in margins if m.get("accepted")), None)
    return {
        "dir": str(directory), "controller": study.user_attrs["settings"]["controller"],
        "trials": len(values), "first": values[0] if values else None,
        "best_value": best[-1] if best else None, "best": best,
        "total_improvement": (values[0] - best[-1]) if values else None,
        "late_improvement": late, "flattens": None if late is None else late <= FLAT_THRESHOLD,
        "trials_per_hour_in_store": round(3600.0 * len(durations) / sum(durations), 1)
        if durations and sum(durations) > 0 else None,
        "accepted_trial": acc["trial"] if acc else None,
        "edge_hits": tune.edge_hits(study.user_attrs["settings"]["controller"],
                                    dict(tune.ranking(study)[0].params)) if trials else [],
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="seconds: a tiny motion, one rig")
    ap.add_argument("--controller", default="RJTSC", choices=("RJTSC", "RJSC", "PIDJSC"))
    ap.add_argument("--rigs", type=int, default=2, help="training rigs of the measurement")
    ap.add_argument("--trials", type=int, default=2, help="trials of the measurement")
    ap.add_argument("--cpus", type=int, help="workers of the local Ray (default one per core)")
    ap.add_argument("--store", action="append", default=[], metavar="DIR",
                    help="a tuning directory (repeatable, one per law): its curve")
    ap.add_argument("--no-measure", action="store_true", help="run nothing: the curves only")
    ap.add_argument("--budget-rigs", type=int, default=BUDGET_RIGS)
    ap.add_argument("--budget-trials", type=int, default=BUDGET_TRIALS)
    ap.add_argument("--budget-candidates", type=int, default=BUDGET_CANDIDATES)
    args = ap.parse_args(argv)
    for opt in ("rigs", "trials", "budget_rigs", "budget_trials"):
        if getattr(args, opt) < 1:
            ap.error(f"--{opt.replace('_', '-')} must be >= 1")
    if args.no_measure and not args.store:
        ap.error("--no-measure needs --store")
    for d in args.store:
        if not (Path(d) / "tune.sqlite").is_file():
            ap.error(f"--store {d}: no tune.sqlite in this directory")
    t0 = time.perf_counter()
    rigs, trials = (1, 2) if args.smoke else (args.rigs, args.trials)
    m = None if args.no_measure else measure(args.controller, rigs, trials, args.cpus,
                                             args.smoke)
    laws = {}
    for d in args.store:
        c = curve(Path(d))
        if c["controller"] in laws:
            ap.error(f"--store {d}: a second store of {c['controller']} (one per law)")
        laws[c["controller"]] = c
    v = Verdict(smoke=bool(args.smoke))
    budget = None
    if m is not None:
        per_trial = args.budget_rigs * 6
        trial_h = args.budget_trials * per_trial * m["run_s_effective"] / 3600.0
        margin_h = args.budget_candidates * 5 * per_trial * m["run_s_effective"] / 3600.0
        budget = {"rigs": args.budget_rigs, "trials": args.budget_trials,
                  "candidates": args.budget_candidates, "runs_per_trial": per_trial,
                  "hours_trials": round(trial_h, 3), "hours_with_margins": round(
                      trial_h + margin_h, 3)}
        if args.smoke:
            v.not_judged("hours_per_law", "<=", GOAL_HOURS, "smoke: tiny runs say nothing of "
                         "the real runs' time", measured=budget["hours_with_margins"],
                         source="issue 15: tuning one law fits in about an hour here")
        else:
            v.check("hours_per_law", budget["hours_with_margins"], "<=", GOAL_HOURS,
                    source="issue 15: tuning one law fits in about an hour here")
        v.check("every_trial_has_a_value", len(m["values"]) == m["trials"] == trials
                and all(isinstance(x, float) for x in m["values"]), "==", True,
                kind="correctness", source="docs/tuning.md: a trial's value is the p90 of its "
                                           "runs' costs, 10 for a failed run")
    for law, c in laws.items():
        if c["late_improvement"] is None:
            v.not_judged(f"{law}_flattens", "<=", FLAT_THRESHOLD, "fewer than 3 trials",
                         kind="correctness", source="docs/tuning.md: the budget was enough")
        else:
            v.check(f"{law}_flattens", round(c["late_improvement"], 4), "<=", FLAT_THRESHOLD,
                    kind="correctness", source="docs/tuning.md: the budget was enough when "
                                               "the last third of the trials gained little")
    if not laws:
        v.not_judged("curves_flatten", "<=", FLAT_THRESHOLD, "no --store given",
                     kind="correctness", source="docs/tuning.md: the budget was enough")
    out = {
        "trials_per_hour": m["trials_per_hour"] if m else None,
        "measure": m, "budget": budget, "laws": laws,
        "flat_threshold": FLAT_THRESHOLD,
        "verdict": v.as_dict(),
        "smoke": bool(args.smoke), "cpus": os.cpu_count(),
        "load_avg": [round(x, 2) for x in os.getloadavg()],
        "wall_s": round(time.perf_counter() - t0, 1),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
