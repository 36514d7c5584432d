"""Properties P1-P3 of the projection (Lemma 2) on random inputs (hypothesis, derandomized)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from stewart_hil.control import FrictionEstimator, FrictionLaw, proj

T = 0.00157
LAW = FrictionLaw(94.0, 0.204, 0.19, 0.22, 142.8, 100.0, 200.0)
SETTINGS = settings(max_examples=300, deadline=None, derandomize=True)

fin = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)
unit = st.floats(min_value=0.0, max_value=1.0)


@st.composite
def case(draw, n: int = 6):
    """Outer box [lo_m, hi_m], moving box [lo_t, hi_t] inside it, theta_hat in the outer box,
    the true theta in the moving box, any tau, a diagonal positive Gamma, a pull rate."""
    lo_m = np.array([draw(st.floats(0.0, 200.0)) for _ in range(n)])
    width = np.array([draw(st.floats(1e-3, 300.0)) for _ in range(n)])
    hi_m = lo_m + width
    a = np.array([draw(unit) for _ in range(n)])
    b = np.array([draw(unit) for _ in range(n)])
    lo_t = lo_m + np.minimum(a, b) * width
    hi_t = lo_m + np.maximum(a, b) * width
    # theta_hat anywhere in the outer box, including exactly on its bounds
    pos = [draw(st.one_of(unit, st.sampled_from([0.0, 1.0]))) for _ in range(n)]
    theta_hat = lo_m + np.array(pos) * width
    c = np.array([draw(unit) for _ in range(n)])
    theta = lo_t + c * (hi_t - lo_t)
    tau = np.array([draw(fin) for _ in range(n)])
    gamma = np.array([draw(st.floats(1e-3, 1e3)) for _ in range(n)])
    rate = draw(st.floats(1e-3, 200.0))
    return theta_hat, theta, tau, gamma, lo_t, hi_t, lo_m, hi_m, rate


@SETTINGS
@given(case())
def test_p2_on_random_inputs(c):
    """theta_tilde^T [Gamma^-1 proj(Gamma tau) - tau] <= 0 whenever the true theta is in the
    moving set: the projection never adds to dV/dt."""
    th_hat, th, tau, gamma, lo_t, hi_t, lo_m, hi_m, rate = c
    d = proj(th_hat, gamma * tau, lo_t, hi_t, lo_m, hi_m, rate)
    val = float((th_hat - th) @ (d / gamma - tau))
    scale = 1e-9 * (1.0 + float(np.abs(th_hat - th) @ (np.abs(tau) + rate * hi_m / gamma)))
    assert val <= scale, val


@SETTINGS
@given(case())
def test_p1_outward_update_on_the_outer_bound_is_stopped(c):
    """Continuous P1: on the outer bound the projected update never points outward."""
    th_hat, _, tau, gamma, lo_t, hi_t, lo_m, hi_m, rate = c
    d = proj(th_hat, gamma * tau, lo_t, hi_t, lo_m, hi_m, rate)
    assert np.all(d[th_hat >= hi_m] <= 0.0) and np.all(d[th_hat <= lo_m] >= 0.0)
    inside = (th_hat > lo_t) & (th_hat < hi_t) & (th_hat > lo_m) & (th_hat < hi_m)
    assert np.array_equal(d[inside], (gamma * tau)[inside])       # branch 1 untouched


@st.composite
def estimator_run(draw):
    moving = draw(st.booleans())
    g1 = draw(st.floats(1e-3, 1e3))
    g2 = draw(st.floats(1e-3, 1e4))
    lmax = draw(st.floats(50.0, 2000.0))
    steps = draw(st.integers(1, 30))
    big = st.floats(min_value=-1e7, max_value=1e7, allow_nan=False)
    seq = [(np.array([draw(big) for _ in range(6)]), draw(st.floats(-1.0, 1.0)),
            draw(st.floats(-1.0, 1.0)), draw(st.floats(-1e5, 1e5))) for _ in range(steps)]
    return moving, g1, g2, lmax, seq


@SETTINGS
@given(estimator_run())
def test_p1_every_estimate_stays_in_its_set(run):
    """Discrete P1: whatever the error signal and load estimate, the Coulomb estimate stays in
    Omega_max = [a + b_lo L_min, a + b_hi L_max] and the viscous one in its fixed set."""
    moving, g1, g2, lmax, seq = run
    est = FrictionEstimator(LAW, np.full(6, g1), np.full(6, g2), (0.0, lmax), T, moving=moving,
                            pull_rate_per_s=50.0)
    est.reset(np.full(6, 102.7), np.full(6, 142.8))
    for s, sg, v, load in seq:
        est.step(s, np.full(6, sg), np.full(6, v), np.full(6, load))
        assert np.all(est.fc >= 94.0) and np.all(est.fc <= 94.0 + 0.22 * lmax + 1e-9)
        assert np.all(est.fv >= 100.0) and np.all(est.fv <= 200.0)
        assert np.all(np.isfinite(est.fc)) and np.all(np.isfinite(est.fv))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.floats(0.0, 450.0), st.floats(94.0, 193.0), st.floats(10.0, 100.0))
def test_p3_an_estimate_outside_the_moving_set_converges_into_it(load, start, rate):
    """With no adaptation signal, branch 3 brings the estimate into [a + b_lo F_L, a + b_hi F_L]
    exponentially: after 5 time constants within e^-5 of its initial distance."""
    est = FrictionEstimator(LAW, np.full(6, 0.5), np.full(6, 10.0), (0.0, 450.0), T, moving=True,
                            pull_rate_per_s=rate)
    est.reset(np.full(6, start), np.full(6, 142.8))
    lo, hi = 94.0 + 0.19 * load, 94.0 + 0.22 * load
    d0 = max(lo - start, start - hi, 0.0)
    n = int(math.ceil(5.0 / (rate * T)))
    for _ in range(n):
        est.step(np.zeros(6), np.ones(6), np.zeros(6), np.full(6, load))
    d = np.maximum(np.maximum(lo - est.fc, est.fc - hi), 0.0)
    assert np.all(d <= math.exp(-5.0) * d0 * 1.01 + 1e-9)
    if d0 == 0.0:
        assert np.allclose(est.fc, start)          # inside: branch 1, nothing moves
