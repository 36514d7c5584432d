"""The verdict every benchmark of tools/bench/ puts into its JSON (tools/bench/README.md).

    v = Verdict(smoke=args.smoke)
    v.check("lockstep_cycles_per_s", measured, ">=", 1900, kind="performance", source="issue 3")
    v.not_judged("campaign_runs", ">=", 200, "a smoke run is one run per kind", source="issue 7")
    out["verdict"] = v.as_dict()

A goal is judged from a figure the benchmark measured in this run, never from a number written
by hand. ``kind`` is ``performance`` (it depends on the machine's speed and load: judged, but a
test never asserts it) or ``correctness`` (it does not: the smoke test asserts it). A measured
``None`` (the thing never happened: an estimate that never converged) fails its goal; a goal
the run cannot judge (a smoke run, a missing kernel feature) is ``None`` in ``passed`` with its
reason in ``not_judged``. ``stretch`` goals are judged and reported but do not count in ``ok``.
"""

from __future__ import annotations

import math
from typing import Any

OPS = (">=", "<=", "==")
KINDS = ("performance", "correctness")


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


class Verdict:
    """The goals of one benchmark run and whether the measured figures meet them."""

    def __init__(self, smoke: bool) -> None:
        self.smoke = bool(smoke)
        self.goals: dict[str, dict[str, Any]] = {}
        self.passed: dict[str, bool | None] = {}
        self.reasons: dict[str, str] = {}

    def _goal(self, name: str, measured: Any, op: str, target: Any, kind: str, source: str,
              stretch: bool) -> None:
        if op not in OPS:
            raise ValueError(f"{name}: op {op!r} is not one of {OPS}")
        if kind not in KINDS:
            raise ValueError(f"{name}: kind {kind!r} is not one of {KINDS}")
        if name in self.goals:
            raise ValueError(f"goal {name!r} given twice")
        self.goals[name] = {"measured": measured, "op": op, "target": target, "kind": kind,
                            "source": source, "stretch": bool(stretch)}

    def check(self, name: str, measured: Any, op: str, target: Any, *,
              kind: str = "performance", source: str = "", stretch: bool = False) -> bool:
        """Judge ``measured op target``; returns the result (also stored)."""
        self._goal(name, measured, op, target, kind, source, stretch)
        if measured is None:
            ok = False
        elif op == "==":
            ok = bool(measured == target)
        elif isinstance(measured, bool) or not _finite(measured):
            ok = False                      # NaN, inf or a non-number never meets a bound
        elif op == ">=":
            ok = bool(measured >= target)
        else:
            ok = bool(measured <= target)
        self.passed[name] = ok
        return ok

    def not_judged(self, name: str, op: str, target: Any, why: str, *,
                   measured: Any = None, kind: str = "performance", source: str = "",
                   stretch: bool = False) -> None:
        """A goal this run cannot judge (``why``); ``measured`` may still be shown."""
        self._goal(name, measured, op, target, kind, source, stretch)
        self.passed[name] = None
        self.reasons[name] = why

    def as_dict(self) -> dict[str, Any]:
        failed = [k for k, p in self.passed.items()
                  if p is False and not self.goals[k]["stretch"]]
        return {"smoke": self.smoke, "goals": self.goals, "passed": dict(self.passed),
                "not_judged": dict(self.reasons), "failed": failed, "ok": not failed}
