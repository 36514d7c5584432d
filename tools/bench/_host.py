"""The host's speed, for benches on a shared VM whose CPU speed moves by 2x within an hour at a
load average below 1 (measured on 24 Dec 2026: RJTSC's update took 38 us at 19:13 and 89 us at
19:30): a figure measured next to :func:`reference_us` carries the speed it was measured at."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

_REF: list[Any] = []


def reference_us(n: int = 400, blocks: int = 5) -> float:
    """The host's speed now: the median over ``blocks`` of the mean time of RJTSC's
    ``update`` in its numpy form on the roll table (a fixed, deterministic Python + numpy
    workload like the master's; the compiled form, stewart_hil/control/_lawc.c, is not used, so
    the reference means what it meant before it), in us. This shared VM's speed moves by 2x
    within an hour while its load average stays below 1 (measured: 38 us at 19:13, 89 us at
    19:30 on 24 Dec 2026), so a case's CPU figures compare with another's only next to it."""
    if not _REF:
        from stewart_hil.config import load_config
        from stewart_hil.control.laws import make_controller
        from stewart_hil.model import Model
        from stewart_hil.trajectory import prepare

        cfg = load_config()
        model = Model.from_config(cfg)
        tab = prepare("roll", cfg, model)
        law = make_controller("RJTSC", cfg, model)
        law.use_native(False)   # the numpy form: the same workload as before the compiled laws
        law.bind(tab)
        ys = tab.y_d + np.random.default_rng(1).normal(0.0, 2e-4, tab.y_d.shape)
        _REF.extend((law, ys))
    law, ys = _REF
    times = []
    for b in range(blocks):
        t0 = time.perf_counter()
        for k in range(b * n, (b + 1) * n):
            law.update(k % len(ys), ys[k % len(ys)])
        times.append((time.perf_counter() - t0) / n * 1e6)
    return round(float(statistics.median(times)), 2)
