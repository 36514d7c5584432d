"""A repeatable gain-tuning procedure (used for PIDJSC; the paper tuned its PID by experiment).

``tune_gains(simulate, initial)`` is a deterministic coordinate search on a logarithmic grid:

1. cost0 = simulate(initial). A cost is any non-negative number, lower is better; a non-finite
   cost (or an exception) counts as unstable (+inf).
2. For each gain in the order given, try gain * f for every factor f in ``factors`` (the others
   held); keep the best if it lowers the cost by more than ``rel_tol`` (relative).
3. Repeat step 2 (a "round") until a round changes nothing or ``rounds`` rounds are done; then
   refine once with the square roots of the factors (a finer grid), same rule.

The search never calls the clock or random numbers: the same ``simulate`` gives the same gains.
``simulate`` is where the rig lives: on the virtual rig over CAN (``stewart-hil compare``) it runs
the controller on the motions and returns, e.g., the largest max-|error| over the six motions,
each divided by the paper's bound for its DOF (0.1 deg rotation, 0.7 mm translation), so that
rotation and translation weigh alike. :func:`pid_overrides` turns a gains mapping into
``--set`` overrides of ``control.pid``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping

Gains = dict[str, float]


@dataclass
class TuneResult:
    gains: Gains
    cost: float
    evaluations: int
    history: list[tuple[Gains, float]] = field(default_factory=list)


def _safe(simulate: Callable[[Gains], float], g: Gains) -> float:
    try:
        c = float(simulate(dict(g)))
    except (ArithmeticError, ValueError, FloatingPointError):
        return math.inf
    return c if math.isfinite(c) and c >= 0.0 else math.inf


def tune_gains(simulate: Callable[[Gains], float], initial: Mapping[str, float], *,
               factors: tuple[float, ...] = (0.5, 0.7071, 1.4142, 2.0), rounds: int = 4,
               rel_tol: float = 0.02, refine: bool = True) -> TuneResult:
    """Coordinate search from ``initial`` (see the module docstring)."""
    best: Gains = {k: float(v) for k, v in initial.items()}
    if any(not v > 0 for v in best.values()):
        raise ValueError("initial gains must be > 0 (the grid is multiplicative)")
    cost = _safe(simulate, best)
    hist: list[tuple[Gains, float]] = [(dict(best), cost)]
    grids = [factors] + ([tuple(math.sqrt(f) for f in factors)] if refine else [])
    for grid in grids:
        for _ in range(rounds):
            changed = False
            for name in list(best):
                trial_best, trial_cost = None, cost
                for f in grid:
                    g = dict(best)
                    g[name] = best[name] * f
                    c = _safe(simulate, g)
                    hist.append((g, c))
                    if c < trial_cost:
                        trial_best, trial_cost = g, c
                if trial_best is not None and trial_cost < cost * (1.0 - rel_tol):
                    best, cost, changed = trial_best, trial_cost, True
            if not changed:
                break
    return TuneResult(best, cost, len(hist), hist)


def pid_overrides(gains: Mapping[str, float]) -> list[str]:
    """``--set`` overrides for scalar PID gains (per gain unit) on all six legs, keys kp/ki/kd."""
    out = []
    for k in ("kp", "ki", "kd"):
        if k in gains:
            v = float(gains[k])
            out.append(f"control.pid.{k}=[{', '.join([repr(v)] * 6)}]")
    return out
