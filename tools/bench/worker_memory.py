"""Memory of a long-lived campaign worker: what one process's resident size does over many
runs. Prints ONE JSON object (docs/study.md, "Memory of a long-lived worker").

A Ray worker of ``stewart-hil campaign`` or ``stewart-hil tune`` runs hundreds of runs in one
process. This bench runs ``--runs`` runs of :func:`stewart_hil.study.campaign.execute` in this
process, exactly as a worker does (each a different drawn rig, the shortened roll of the tuning,
tuned-procedure overrides), and reads the process's resident size (``/proc/self/statm``) after
each. ``rss_growth_mb_per_run``: the least-squares slope of the resident size over the second
half of the runs (the first half fills the motion tables' cache and the allocator's pools).
Measured before the fix of 24 Dec 2026: 3.5-8 MB a run (a worker of the 100-rig study reached
4 GB); goal: at most 0.5 MB a run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from _verdict import Verdict  # noqa: E402

GOAL_MB_PER_RUN = 0.5


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=24)
    ap.add_argument("--controller", default="RJTSC")
    ap.add_argument("--seed", type=int, default=11, help="the rigs' draw seed")
    ap.add_argument("--smoke", action="store_true", help="4 runs (the growth is not judged)")
    args = ap.parse_args(argv)
    from stewart_hil.config import load_config
    from stewart_hil.study import tune
    from stewart_hil.study.campaign import RunSpec, execute
    from stewart_hil.study.uncertainty import rig_config_text

    runs = 4 if args.smoke else max(4, args.runs)
    cfg = load_config()
    motion = tune.tuning_motions(cfg, ["roll"])[0]
    sets = tune.TUNE_SETS + (("run.stop_ramp_s=0.1",) if args.smoke else ())
    t0 = time.perf_counter()
    sizes, statuses, walls = [], [], []
    start = rss_mb()
    for i in range(runs):
        spec = RunSpec(rig_index=i, config_text=rig_config_text(cfg, args.seed, i, "bench"),
                       controller=args.controller, motion=motion.label,
                       motion_source="roll.yaml", motion_text=motion.text, overrides=sets,
                       max_cycles=400 if args.smoke else None)
        row = execute(spec)
        statuses.append(row["status"])
        walls.append(row["wall_s"])
        sizes.append(rss_mb())
        print(f"run {i}: {row['status']}, {sizes[-1]:.0f} MB", file=sys.stderr)
    half = sizes[len(sizes) // 2:]
    slope = float(np.polyfit(np.arange(len(half)), half, 1)[0]) if len(half) >= 2 else None
    v = Verdict(smoke=bool(args.smoke))
    v.check("every_run_ok", all(s == "ok" for s in statuses), "==", True, kind="correctness",
            source="a run that fails measures nothing")
    if args.smoke:
        v.not_judged("rss_growth_mb_per_run", "<=", GOAL_MB_PER_RUN,
                     "smoke: 4 tiny runs do not show a growth", measured=slope,
                     kind="correctness",
                     source="docs/study.md: a long-lived worker's size is flat")
    else:
        v.check("rss_growth_mb_per_run", None if slope is None else round(slope, 3), "<=",
                GOAL_MB_PER_RUN, kind="correctness",
                source="docs/study.md: a long-lived worker's size is flat")
    print(json.dumps({
        "runs": runs, "controller": args.controller,
        "rss_start_mb": round(start, 1), "rss_after_mb": [round(s, 1) for s in sizes],
        "rss_growth_mb_per_run": None if slope is None else round(slope, 3),
        "run_wall_s_median": round(float(np.median(walls)), 3),
        "smoke": bool(args.smoke), "load_avg": [round(x, 2) for x in os.getloadavg()],
        "wall_s": round(time.perf_counter() - t0, 1), "verdict": v.as_dict()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
