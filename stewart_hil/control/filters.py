"""Leg velocity from sampled leg positions (the drives send positions only in the default map).

Two estimators, both parametrised by a bandwidth f (Hz) at the control period T:

- ``alpha_beta`` (default): a critically damped alpha-beta tracker (the steady-state Kalman
  filter of a constant-velocity model). Predict p- = p + v T, innovation r = y - p-, correct
  p = p- + alpha r, v = v + (beta / T) r. The error dynamics have the characteristic polynomial
  z^2 - (2 - alpha - beta) z + (1 - alpha); both roots at lambda = exp(-2 pi f T) give
  alpha = 1 - lambda^2 and beta = (1 - lambda)^2. It follows a ramp without lag (type 2) and
  its phase lag at the paper's 0.2-0.4 Hz is below 0.01 deg.
- ``difference``: the backward difference (y_k - y_{k-1}) / T through a first-order low-pass
  v += a (d - v), a = 1 - exp(-2 pi f T) (a lag of about 1/(2 pi f) on a ramp).

Both are preallocated and allocation-free per call; ``update`` returns an internal buffer that is
overwritten by the next call.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

KINDS = ("alpha_beta", "difference")


class VelocityFilter:
    def __init__(self, kind: str, bandwidth_hz: float, period_s: float, n: int = 6) -> None:
        if kind not in KINDS:
            raise ValueError(f"unknown velocity filter {kind!r} (choose {', '.join(KINDS)})")
        if not (bandwidth_hz > 0 and period_s > 0):
            raise ValueError("bandwidth and period must be > 0")
        self.kind = kind
        self.bandwidth_hz = float(bandwidth_hz)
        self.period = float(period_s)
        lam = math.exp(-2.0 * math.pi * bandwidth_hz * period_s)
        self.alpha = 1.0 - lam * lam
        self.beta = (1.0 - lam) ** 2
        self.a = 1.0 - lam
        self.p = np.zeros(n)
        self.v = np.zeros(n)
        self._r = np.zeros(n)

    def reset(self, y0: ArrayLike, v0: ArrayLike | None = None) -> None:
        self.p[:] = y0
        self.v[:] = 0.0 if v0 is None else v0

    def update(self, y: F64) -> F64:
        r = self._r
        if self.kind == "alpha_beta":
            # r = y - (p + v T)
            np.multiply(self.v, self.period, out=r)
            np.add(self.p, r, out=self.p)
            np.subtract(y, self.p, out=r)
            self.p += self.alpha * r
            self.v += (self.beta / self.period) * r
        else:
            np.subtract(y, self.p, out=r)
            r *= 1.0 / self.period
            r -= self.v
            self.v += self.a * r
            self.p[:] = y
        return self.v
