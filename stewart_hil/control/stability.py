"""The sampled-loop limit of the robust term's boundary-layer gain.

Inside the boundary layer of eq. (27) the robust term is linear: u2 = -(rho_1^2 / eps_1) s, a
damping D = rho_1^2 / eps_1 on e_dot plus a stiffness S1 D on e. In continuous time any D is
stable; in the real loop the force acts one period late (cyclic synchronous torque), is held for
a period, and e_dot comes out of a velocity filter, so there is a largest D beyond which the
loop oscillates (on the virtual rig with rho_1 = 140 + 1e5 ||e|| N, eps_1 = 2 and a 60 Hz filter
it limit-cycled at 40 Hz, +-60 um). :func:`gain_limit` finds that D for one joint-space mode
of mass m: the exact discretisation (zero-order hold) of m y_ddot = u, the velocity filter, the
delay and the law's own Kp, Kv, S1 -- the linear part of eqs. (26)-(27) -- and a bisection on
the spectral radius of the closed loop. The smallest mass (the lowest eigenvalue of M1 at home,
about 28 kg with the reflected rotor inertia) is the critical mode.

The laws use it to widen the boundary layer where rho_1 grows: eps_eff = max(eps_1,
rho_1^2 / (fraction * D_limit)), so the layer gain never exceeds ``fraction`` of the limit. With
a state-dependent eps_eff the proof of Theorem 1 goes through unchanged (eq. 35 holds with
eps_eff), so the ultimate bound R_z grows with eps_eff while rho_1 is large, and equals the paper's
when rho_1^2 / eps_1 is below the limit.
"""

from __future__ import annotations

import math

import numpy as np


def _closed_loop(D: float, mass: float, period: float, kind: str, bandwidth_hz: float,
                 s1: float, kp: float, kv: float, delay: int) -> np.ndarray:
    T = period
    lam = math.exp(-2.0 * math.pi * bandwidth_hz * T)
    # state: y, v, p_hat, v_hat, then `delay` queued commands (oldest first)
    n = 4 + delay
    A = np.zeros((n, n))
    P = np.zeros(n)
    V = np.zeros(n)
    if kind == "alpha_beta":
        a, b = 1.0 - lam * lam, (1.0 - lam) ** 2
        P[0], P[2], P[3] = a, 1.0 - a, (1.0 - a) * T
        V[0], V[2], V[3] = b / T, -b / T, 1.0 - b
    else:
        af = 1.0 - lam
        P[0] = 1.0
        V[0], V[2], V[3] = af / T, -af / T, 1.0 - af
    U = -(D + kv) * V
    U[0] -= D * s1 + kp
    ua = np.zeros(n)
    if delay:
        ua[4] = 1.0
    else:
        ua = U
    A[0] = np.eye(n)[0] + T * np.eye(n)[1] + T * T / (2.0 * mass) * ua
    A[1] = np.eye(n)[1] + T / mass * ua
    A[2] = P
    A[3] = V
    for i in range(delay):
        A[4 + i] = np.eye(n)[5 + i] if i + 1 < delay else U
    return A


def spectral_radius(D: float, mass: float, period: float, kind: str, bandwidth_hz: float,
                    s1: float, kp: float, kv: float, delay: int = 1) -> float:
    A = _closed_loop(D, mass, period, kind, bandwidth_hz, s1, kp, kv, delay)
    return float(np.max(np.abs(np.linalg.eigvals(A))))


def gain_limit(mass: float, period: float, kind: str, bandwidth_hz: float, s1: float,
               kp: float, kv: float, delay: int = 1, d_max: float = 1e8) -> float:
    """The largest layer gain D (N s/m) for which the sampled loop of one mode of mass ``mass``
    (kg) is stable (spectral radius < 1); relative accuracy 1e-4."""
    if spectral_radius(0.0, mass, period, kind, bandwidth_hz, s1, kp, kv, delay) >= 1.0:
        return 0.0
    lo, hi = 0.0, d_max
    if spectral_radius(hi, mass, period, kind, bandwidth_hz, s1, kp, kv, delay) < 1.0:
        return hi
    while hi - lo > 1e-4 * hi:
        mid = 0.5 * (lo + hi)
        if spectral_radius(mid, mass, period, kind, bandwidth_hz, s1, kp, kv, delay) < 1.0:
            lo = mid
        else:
            hi = mid
    return lo
