#!/usr/bin/env python3
"""CPU time per control update of each law (RJTSC, RJSC, PIDJSC); prints one JSON object.

Each law runs `update(k, y)` over the paper's roll table (tabulated once, before timing, as in a
run) with measured legs = desired + a small deterministic disturbance, after a warm-up.
`update_us`: mean CPU time per update (CLOCK_THREAD_CPUTIME_ID over the whole loop, divided by
the number of updates), microseconds. `update_wall_us`: per-call wall-clock p50/p99/max.
Goal (issue 4): RJTSC <= 100 us.

    .venv/bin/python tools/bench/control.py [--cycles N] [--config FILE] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import sys
import time

import numpy as np

from stewart_hil.config import load_config
from stewart_hil.control import make_controller
from stewart_hil.model import Model
from stewart_hil.trajectory import prepare

NAMES = ("RJTSC", "RJSC", "PIDJSC")


def bench(name: str, cfg, model, table, cycles: int) -> dict:
    ctrl = make_controller(name, cfg, model)
    n = len(table)
    rng = np.random.default_rng(7)
    noise = 2e-4 * np.sin(np.arange(n)[:, None] * 0.01 + np.arange(6)) + 1e-6 * rng.standard_normal(
        (n, 6))
    ys = table.y_d + noise
    ctrl.reset(table, y0=ys[0])
    for k in range(min(2000, n)):                      # warm-up
        ctrl.update(k, ys[k])
    ctrl.reset(table, y0=ys[0])
    wall = np.empty(cycles)
    gc.disable()
    try:
        c0 = time.thread_time_ns()
        for i in range(cycles):
            k = i % n
            t0 = time.perf_counter_ns()
            ctrl.update(k, ys[k])
            wall[i] = time.perf_counter_ns() - t0
        cpu = (time.thread_time_ns() - c0) / cycles / 1e3
    finally:
        gc.enable()
    assert not ctrl.fault
    return {"cpu_mean_us": cpu, "wall_p50_us": float(np.percentile(wall, 50)) / 1e3,
            "wall_p99_us": float(np.percentile(wall, 99)) / 1e3,
            "wall_max_us": float(wall.max()) / 1e3}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--config")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    cfg = load_config(a.config, a.set)
    model = Model.from_config(cfg)
    table = prepare("roll", cfg, model)
    res = {name: bench(name, cfg, model, table, a.cycles) for name in NAMES}
    out = {
        "update_us": {k: round(v["cpu_mean_us"], 2) for k, v in res.items()},
        "update_wall_us": {k: {q: round(v[f"wall_{q}_us"], 2) for q in ("p50", "p99", "max")}
                           for k, v in res.items()},
        "goal_rjtsc_us": 100.0,
        "rjtsc_within_goal": res["RJTSC"]["cpu_mean_us"] <= 100.0,
        "cycles": a.cycles,
        "table_rows": len(table),
        "period_s": cfg["run"]["period_s"],
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
