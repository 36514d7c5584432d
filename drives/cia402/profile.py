"""Drive profiles: which interpolation periods (0x60C2) a drive accepts.

A profile is one entry of ``drive.profiles`` in config/drive.yaml::

    period_rule: any | whole_ms     # whole_ms: the Kollmorgen AKD rule (multiples of 1 ms only)
    min_period_s: ...
    max_period_s: ...

The period is ``value * 10**index`` seconds (0x60C2 sub 1 value, sub 2 index, CiA 402).
"""

from __future__ import annotations

from typing import Any, Mapping

#: Relative tolerance when comparing a decimal period with the rule's grid and bounds.
_TOL = 1e-9


def interpolation_period_s(value: int, index: int) -> float:
    return value * 10.0 ** index


def period_problem(profile: Mapping[str, Any], value: int, index: int) -> str | None:
    """None if the profile accepts ``value * 10**index`` s, else why it refuses it."""
    period = interpolation_period_s(value, index)
    lo, hi = profile["min_period_s"], profile["max_period_s"]
    if not lo * (1 - _TOL) <= period <= hi * (1 + _TOL):
        return f"period {period * 1e3:g} ms outside [{lo * 1e3:g}, {hi * 1e3:g}] ms"
    if profile["period_rule"] == "whole_ms":
        ms = period * 1e3
        if abs(ms - round(ms)) > _TOL * max(1.0, ms):
            return f"period {ms:g} ms is not a whole number of milliseconds"
    return None
