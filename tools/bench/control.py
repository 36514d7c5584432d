#!/usr/bin/env python3
"""CPU time per control update of each law (RJTSC, RJSC, PIDJSC); prints one JSON object.

Each law runs `update(k, y)` over the paper's roll table (tabulated once, before timing, as in a
run) with measured legs = desired + a small deterministic disturbance, after a warm-up of up to
2000 updates (`--warmup`). `update_us`: mean CPU time per update (CLOCK_THREAD_CPUTIME_ID over
the whole timed loop, divided by the number of updates), microseconds. `update_wall_us`:
per-call wall-clock p50/p99/max. `healthy`: per law, every command of the warm-up was finite
and the law's fault status was never set (warm-up and timed loop).
Goals (tools/bench/README.md): RJTSC <= 100 us (issue 4, performance); every law healthy
(correctness). `--smoke`: 2000 timed updates after 500 warm-up updates per law (about 1 s).

    .venv/bin/python tools/bench/control.py [--cycles N] [--smoke] [--config FILE] [--set k=v]
"""

from __future__ import annotations

import argparse
import gc
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _verdict import Verdict

from stewart_hil.config import load_config
from stewart_hil.control import make_controller
from stewart_hil.model import Model
from stewart_hil.trajectory import prepare

NAMES = ("RJTSC", "RJSC", "PIDJSC")


def bench(name: str, cfg: Any, model: Any, table: Any, cycles: int, warmup: int
          ) -> dict[str, Any]:
    """One law: warm-up (checked), then ``cycles`` timed updates."""
    ctrl = make_controller(name, cfg, model)
    n = len(table)
    rng = np.random.default_rng(7)
    noise = 2e-4 * np.sin(np.arange(n)[:, None] * 0.01 + np.arange(6)) + 1e-6 * rng.standard_normal(
        (n, 6))
    ys = table.y_d + noise
    ctrl.reset(table, y0=ys[0])
    finite = True
    faulted = False
    for k in range(min(warmup, n)):                    # warm-up, checked (not timed)
        u = ctrl.update(k, ys[k])
        finite = finite and bool(np.isfinite(u).all())
        faulted = faulted or ctrl.fault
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
    faulted = faulted or ctrl.fault
    return {"cpu_mean_us": cpu, "healthy": finite and not faulted,
            "wall_p50_us": float(np.percentile(wall, 50)) / 1e3,
            "wall_p99_us": float(np.percentile(wall, 99)) / 1e3,
            "wall_max_us": float(wall.max()) / 1e3}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    ap.add_argument("--warmup", type=int, default=2000)
    ap.add_argument("--smoke", action="store_true", help="2000 timed updates, 500 warm-up")
    ap.add_argument("--config")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args(argv)
    if a.smoke:
        a.cycles, a.warmup = 2000, 500
    cfg = load_config(a.config, a.set)
    model = Model.from_config(cfg)
    table = prepare("roll", cfg, model)
    res = {name: bench(name, cfg, model, table, a.cycles, a.warmup) for name in NAMES}
    out: dict[str, Any] = {
        "bench": "control",
        "smoke": a.smoke,
        "update_us": {k: round(v["cpu_mean_us"], 2) for k, v in res.items()},
        "update_wall_us": {k: {q: round(v[f"wall_{q}_us"], 2) for q in ("p50", "p99", "max")}
                           for k, v in res.items()},
        "healthy": {k: v["healthy"] for k, v in res.items()},
        "cycles": a.cycles,
        "warmup": a.warmup,
        "table_rows": len(table),
        "period_s": cfg["run"]["period_s"],
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    v = Verdict(a.smoke)
    v.check("rjtsc_update_us", res["RJTSC"]["cpu_mean_us"], "<=", 100.0,
            source="issue 4: RJTSC <= 100 us per update")
    for name in NAMES:
        v.check(f"{name.lower()}_healthy", res[name]["healthy"], "==", True, kind="correctness",
                source="finite commands, no fault status on a nominal table")
    out["verdict"] = v.as_dict()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
