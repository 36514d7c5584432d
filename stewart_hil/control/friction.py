"""Friction estimators: the projection of eq. (10) and the adaptation laws (11), (13), (14).

The estimated parameters are per leg and bounded by boxes (intervals per component) and the rate
matrices are diagonal, so the projection acts per component:

  proj(theta_hat, Gamma tau) =
    Gamma tau                                       theta_hat inside Omega_t (or on its boundary)
    Gamma tau + eps Gamma a                         theta_hat outside Omega_t          (branch 3)
  followed by (branch 2, the standard projection at the outer, fixed bound Omega_max):
    component i set to 0 where theta_hat_i is on the outer bound and the update points outward.

Branch 3 (the paper's vector a "synthesized later"): a = Gamma^-1 (P(theta_hat) - theta_hat),
P the nearest point of Omega_t, and eps = pull_rate (1/s), so that eps Gamma a = pull_rate (P -
theta_hat): the estimate is pulled back into the moving set exponentially with time constant
1 / pull_rate. For a box and a diagonal Gamma, every component of a points from theta_hat towards
Omega_t, so a is the normal of a hyperplane separating theta_hat from Omega_t (eq. 12) and
theta_tilde^T a <= 0 whenever the true theta lies in Omega_t: P2 holds and P3 follows.

In discrete time (period T) a step is theta <- clip(theta + T Gamma tau + (1 - exp(-pull_rate
T)) (P - theta), Omega_max): the exact discretisation of the pull, and the clip is the discrete
form of branch 2, so P1 (theta always in Omega_max) holds exactly.

Adaptation laws (eq. 33 with the Lyapunov function (28) read with Gamma^-1): the terms of
dV1/dt in the estimation errors are [dFc_hat/dt^T Gamma1^-1 + s^T sgn(y_dot)] Fc_tilde and
[dFv_hat/dt^T Gamma2^-1 + s^T Y_dot] Fv_tilde, s = e_dot + S1 e, so they vanish for
    dFc_hat/dt = proj(-Gamma1 sgn(y_dot) s),   dFv_hat/dt = proj(-Gamma2 Y_dot s),
the sign of eqs. (13)-(14): a leg that lags behind a positive motion (s < 0, sgn > 0) raises its
Coulomb estimate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


def proj(theta: ArrayLike, gtau: ArrayLike, lo_t: ArrayLike, hi_t: ArrayLike,
         lo_max: ArrayLike, hi_max: ArrayLike, pull_rate: float) -> F64:
    """Continuous-time projection (eq. 10) for box sets: d theta_hat / dt given Gamma tau.

    theta, gtau, bounds: arrays of one shape. The moving set [lo_t, hi_t] is clipped into the
    outer set [lo_max, hi_max] first."""
    theta = np.asarray(theta, dtype=float)
    lo_m = np.asarray(lo_max, dtype=float)
    hi_m = np.asarray(hi_max, dtype=float)
    lo = np.clip(lo_t, lo_m, hi_m)
    hi = np.clip(hi_t, lo_m, hi_m)
    d = np.array(gtau, dtype=float)
    d += pull_rate * (np.clip(theta, lo, hi) - theta)       # branch 3 (zero inside Omega_t)
    d[(theta >= hi_m) & (d > 0.0)] = 0.0                    # branch 2 at the outer bound
    d[(theta <= lo_m) & (d < 0.0)] = 0.0
    return d


def sign_band(v: F64, band: float, out: F64) -> F64:
    """sgn(v), or the smooth sat(v / band) when band > 0. Writes into ``out``."""
    if band > 0.0:
        np.multiply(v, 1.0 / band, out=out)
        np.minimum(np.maximum(out, -1.0, out=out), 1.0, out=out)     # = np.clip, cheaper
    else:
        np.sign(v, out=out)
    return out


LAW_FIELDS = ("coulomb_offset_n", "coulomb_load_slope", "slope_lo", "slope_hi",
              "viscous_ns_per_m", "viscous_lo", "viscous_hi")


@dataclass(frozen=True, eq=False)
class FrictionLaw:
    """The nominal (identified) friction law of the cylinder, eqs. (2)-(3) and section 4.1:
    Fc = offset + slope |F_L| within [offset + slope_lo |F_L|, offset + slope_hi |F_L|],
    viscous Fv within [fv_lo, fv_hi]. N, N s/m.

    Every field is either one number (one law for every leg, the paper's protocol) or an array
    with one value per leg (per-cylinder identification, ``cylinder.friction.legs``): the
    estimator's arithmetic broadcasts either way. :meth:`from_legs` builds the per-leg form."""

    coulomb_offset_n: float | F64
    coulomb_load_slope: float | F64
    slope_lo: float | F64
    slope_hi: float | F64
    viscous_ns_per_m: float | F64
    viscous_lo: float | F64
    viscous_hi: float | F64

    def __post_init__(self) -> None:
        vals = [np.asarray(getattr(self, k), dtype=float) for k in LAW_FIELDS]
        if any(v.ndim > 0 for v in vals):
            n = max(v.size for v in vals)
            for k, v in zip(LAW_FIELDS, vals):
                if v.ndim > 1 or v.size not in (1, n):
                    raise ValueError(f"FrictionLaw.{k}: expected one value or {n}, got shape "
                                     f"{v.shape}")
                object.__setattr__(self, k, np.broadcast_to(v.reshape(-1), (n,)).copy())
        else:
            for k, v in zip(LAW_FIELDS, vals):
                object.__setattr__(self, k, float(v))

    @staticmethod
    def from_legs(legs: "list[FrictionLaw]") -> "FrictionLaw":
        """One law per leg (scalar laws) as a per-leg law."""
        return FrictionLaw(*(np.array([float(getattr(g, k)) for g in legs]) for k in LAW_FIELDS))

    @property
    def per_leg(self) -> bool:
        return np.ndim(self.coulomb_offset_n) > 0

    def leg(self, i: int) -> "FrictionLaw":
        """Leg i's law (the law itself if it is one for all legs)."""
        if not self.per_leg:
            return self
        return FrictionLaw(*(float(getattr(self, k)[i]) for k in LAW_FIELDS))

    def coulomb(self, load_n: ArrayLike) -> F64:
        return self.coulomb_offset_n + self.coulomb_load_slope * np.abs(np.asarray(load_n, float))

    def describe(self) -> dict[str, Any]:
        """For records (compare.json): the law, per leg when it is per leg."""
        def val(x: Any) -> Any:
            return np.asarray(x).tolist()
        return {"per_leg": self.per_leg,
                "coulomb_offset_n": val(self.coulomb_offset_n),
                "coulomb_load_slope": val(self.coulomb_load_slope),
                "slope_bounds": [val(self.slope_lo), val(self.slope_hi)],
                "viscous_ns_per_m": val(self.viscous_ns_per_m),
                "viscous_bounds": [val(self.viscous_lo), val(self.viscous_hi)]}


def coulomb_bounds(law: FrictionLaw, load_range_n: tuple[float, float], load_n: ArrayLike,
                   moving: bool = True) -> tuple[F64, F64]:
    """The Coulomb set the estimator projects on, per leg (N): the fast estimator's moving set
    Omega_t = [a + b_lo |F_L|, a + b_hi |F_L|] clipped into Omega_max = [a + b_lo L_min,
    a + b_hi L_max] (``moving``), or Omega_max itself (the conservative estimator). The same
    arithmetic as :meth:`FrictionEstimator.step` (for a view of the bounds from the recorded load
    estimates: the live monitor)."""
    lmin, lmax = load_range_n
    load = np.abs(np.asarray(load_n, dtype=float))
    lo_max = np.broadcast_to(law.coulomb_offset_n + law.slope_lo * lmin, load.shape)
    hi_max = np.broadcast_to(law.coulomb_offset_n + law.slope_hi * lmax, load.shape)
    if not moving:
        return lo_max.copy(), hi_max.copy()
    lo = np.clip(law.coulomb_offset_n + law.slope_lo * load, lo_max, hi_max)
    hi = np.clip(law.coulomb_offset_n + law.slope_hi * load, lo_max, hi_max)
    return lo, hi


class FrictionEstimator:
    """Per-leg Coulomb and viscous estimates with the projection of eq. (10).

    ``moving=True`` is the paper's fast estimator: the Coulomb set Omega_t = [a + b_lo |F_L|,
    a + b_hi |F_L|] follows the load estimate given to :meth:`step`, inside the outer set
    Omega_max = [a + b_lo L_min, a + b_hi L_max]. ``moving=False`` is the conservative estimator
    (Xu 2008): the standard projection on the fixed set Omega_max. The viscous estimate has the
    fixed set [fv_lo, fv_hi] in both. With a per-leg law (one a, b_lo, b_hi, fv_lo, fv_hi per
    leg) every set is per leg: leg i's Omega_t, Omega_max and viscous set use leg i's law.

    gamma1 in N per adaptation unit, gamma2 in (N s/m) per (m/s x adaptation unit): the error
    signal passed to :meth:`step` is s expressed in that unit per second.
    """

    def __init__(self, law: FrictionLaw, gamma1: ArrayLike, gamma2: ArrayLike,
                 load_range_n: tuple[float, float], period_s: float, *, moving: bool,
                 pull_rate_per_s: float = 0.0) -> None:
        self.law = law
        self.moving = moving
        self.gamma1 = np.asarray(gamma1, dtype=float).copy()
        self.gamma2 = np.asarray(gamma2, dtype=float).copy()
        self.period = float(period_s)
        self.pull_rate = float(pull_rate_per_s)
        self._pull = 1.0 - math.exp(-self.pull_rate * self.period) if moving else 0.0
        lmin, lmax = load_range_n
        n = self.gamma1.shape[0]
        # scalar law: the same for every leg; per-leg law: one value per leg (shape (n,))
        def legs(x: Any) -> F64:
            return np.broadcast_to(np.asarray(x, dtype=float), (n,)).copy()

        self.fc_lo_max = legs(law.coulomb_offset_n + law.slope_lo * lmin)
        self.fc_hi_max = legs(law.coulomb_offset_n + law.slope_hi * lmax)
        self.fv_lo = legs(law.viscous_lo)
        self.fv_hi = legs(law.viscous_hi)
        self.fc = np.zeros(n)
        self.fv = np.zeros(n)
        self.fc_lo_t = self.fc_lo_max.copy()
        self.fc_hi_t = self.fc_hi_max.copy()
        self._w = np.zeros(n)
        self._w2 = np.zeros(n)

    def reset(self, fc0: ArrayLike, fv0: ArrayLike) -> None:
        np.clip(np.asarray(fc0, float), self.fc_lo_max, self.fc_hi_max, out=self.fc)
        np.clip(np.asarray(fv0, float), self.fv_lo, self.fv_hi, out=self.fv)
        self.fc_lo_t[:] = self.fc_lo_max
        self.fc_hi_t[:] = self.fc_hi_max

    def step(self, s_adapt: F64, sgn: F64, vel: F64, load_n: F64 | None) -> None:
        """One period of dFc/dt = proj(-Gamma1 sgn s), dFv/dt = proj(-Gamma2 v s).

        s_adapt: s = e_dot + S1 e in adaptation units per second; sgn: the (smooth) sign used in
        u1; vel: the leg velocity used in u1, m/s; load_n: the load estimate (moving set only)."""
        T = self.period
        w = self._w
        # Coulomb
        np.multiply(sgn, s_adapt, out=w)
        w *= -T
        w *= self.gamma1
        self.fc += w
        if self.moving and load_n is not None:
            law = self.law
            lo, hi, w2 = self.fc_lo_t, self.fc_hi_t, self._w2
            np.abs(load_n, out=w2)
            np.multiply(w2, law.slope_lo, out=lo)
            lo += law.coulomb_offset_n
            np.multiply(w2, law.slope_hi, out=hi)
            hi += law.coulomb_offset_n
            # np.clip as maximum then minimum (the same values, a fifth of the call's cost)
            np.minimum(np.maximum(lo, self.fc_lo_max, out=lo), self.fc_hi_max, out=lo)
            np.minimum(np.maximum(hi, self.fc_lo_max, out=hi), self.fc_hi_max, out=hi)
            # branch 3, evaluated at the estimate before this step (explicit Euler)
            np.minimum(np.maximum(self.fc - w, lo, out=w2), hi, out=w2)
            w2 -= self.fc - w
            w2 *= self._pull
            self.fc += w2
        np.minimum(np.maximum(self.fc, self.fc_lo_max, out=self.fc), self.fc_hi_max,
                   out=self.fc)
        # viscous (fixed bounds)
        np.multiply(vel, s_adapt, out=w)
        w *= -T
        w *= self.gamma2
        self.fv += w
        np.minimum(np.maximum(self.fv, self.fv_lo, out=self.fv), self.fv_hi, out=self.fv)
