"""Unit tests of the control laws against hand-computed values."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.control import (
    PIDJSC,
    RJSC,
    RJTSC,
    STATUS_FAULT,
    STATUS_NO_TABLE,
    STATUS_OK,
    STATUS_SATURATED,
    STATUS_TABLE_CLAMPED,
    FrictionEstimator,
    FrictionLaw,
    VelocityFilter,
    make_controller,
    proj,
    sign_band,
    tune_gains,
)
from stewart_hil.control.stability import gain_limit, spectral_radius
from stewart_hil.control.tuning import pid_overrides
from stewart_hil.model import Model
from stewart_hil.trajectory import Table, hold, tabulate

from conftest import PAPER_RJTSC

T = 0.00157
BW = 150.0          # control.velocity_filter.bandwidth_hz (default)
FRACTION = 1.4      # control.rjsc.layer_gain_fraction (default), the paper-gain RJTSC's
#: RJTSC with the paper's gains (its defaults until 25 Dec 2026): the by-hand checks below use
#: its round numbers (Kp 1.5 N/mm, the shared 150 Hz filter and Gamma); RJTSC's defaults are the
#: tuned gains (config/control.yaml), checked against their file in test_the_shipped_rjtsc_...
PAPER = PAPER_RJTSC


def paper_config(sets=()):
    return load_config(PAPER, list(sets))


@pytest.fixture(scope="module")
def cfg():
    return paper_config()


@pytest.fixture(scope="module")
def model(cfg):
    return Model.from_config(cfg)


def synthetic_table(n: int = 5) -> Table:
    """A table with simple, hand-checkable rows (not a physical motion)."""
    rng = np.random.default_rng(0)
    M = np.diag([30.0, 31.0, 32.0, 33.0, 34.0, 35.0]) + 0.5
    C = 0.2 * np.eye(6) + 0.01 * rng.standard_normal((6, 6))
    G = np.array([40.0, 41.0, 42.0, 43.0, 44.0, 45.0])
    y = np.full(6, 0.8) + 0.001 * np.arange(6)
    yd = np.array([0.0025, -0.004, 0.003, -0.0001, 0.0, 0.005])
    ydd = np.array([0.1, 0.2, -0.3, 0.0, 0.05, -0.1])
    rep = lambda a: np.repeat(a[None], n, axis=0)  # noqa: E731
    return Table(period=T, t=np.arange(n) * T, q_d=np.zeros((n, 6)), q_d_dot=np.zeros((n, 6)),
                 q_d_ddot=np.zeros((n, 6)), y_d=rep(y), y_d_dot=rep(yd), y_d_ddot=rep(ydd),
                 M0=rep(M), C0=rep(C), G0=rep(G), J=rep(np.eye(6)), F_L=rep(G + 1.0),
                 window=np.ones(n, bool), name="synthetic")


def alpha_beta_first_velocity(bw_hz: float, delta: np.ndarray) -> np.ndarray:
    """By hand: after reset at y0 (v = 0), one sample y0 + delta gives v = beta / T * delta."""
    lam = math.exp(-2 * math.pi * bw_hz * T)
    return (1 - lam) ** 2 / T * delta


# ---------------------------------------------------------------------------------------------
# Velocity filter, sign


def test_defaults_assumed_here(cfg):
    assert cfg["control"]["velocity_filter"] == {"kind": "alpha_beta", "bandwidth_hz": BW}
    assert cfg["control"]["rjtsc"]["layer_gain_fraction"] == FRACTION
    assert cfg["control"]["rjsc"]["layer_gain_fraction"] == FRACTION
    assert cfg["run"]["period_s"] == T


def test_alpha_beta_coefficients_and_first_step():
    f = VelocityFilter("alpha_beta", 60.0, T)
    lam = math.exp(-2 * math.pi * 60.0 * T)
    assert f.alpha == pytest.approx(1 - lam**2) and f.beta == pytest.approx((1 - lam) ** 2)
    f.reset(np.zeros(6))
    d = np.arange(6) * 1e-5
    v = f.update(d)
    assert np.allclose(v, alpha_beta_first_velocity(60.0, d))
    assert np.allclose(f.p, f.alpha * d)


@pytest.mark.parametrize("kind", ["alpha_beta", "difference"])
def test_velocity_filters_follow_a_ramp(kind):
    f = VelocityFilter(kind, 60.0, T)
    vel = np.array([0.01, -0.02, 0.0, 0.05, 0.1, -0.1])
    f.reset(np.zeros(6))
    for k in range(1, 400):
        v = f.update(vel * k * T)
    assert np.allclose(v, vel, rtol=1e-9, atol=1e-12)


def test_difference_filter_first_step():
    f = VelocityFilter("difference", 60.0, T)
    f.reset(np.zeros(6))
    d = np.full(6, 1e-5)
    a = 1 - math.exp(-2 * math.pi * 60.0 * T)
    assert np.allclose(f.update(d), a * d / T)


def test_sign_band():
    v = np.array([-1.0, -0.001, -0.0001, 0.0, 0.00025, 0.002])
    out = np.zeros(6)
    assert sign_band(v, 0.0, out).tolist() == [-1, -1, -1, 0, 1, 1]
    assert np.allclose(sign_band(v, 0.0005, out), [-1, -1, -0.2, 0, 0.5, 1])


# ---------------------------------------------------------------------------------------------
# Projection and estimators (hand-computed); property tests are in test_control_projection.py


def test_projection_branches_by_hand():
    lo_t, hi_t, lo_m, hi_m = 100.0, 110.0, 90.0, 200.0
    # branch 1: inside the moving set, any update passes
    assert proj([105.0], [3.0], lo_t, hi_t, lo_m, hi_m, 20.0)[0] == 3.0
    # on the moving bound: still branch 1 (the pull is zero there)
    assert proj([110.0], [3.0], lo_t, hi_t, lo_m, hi_m, 20.0)[0] == 3.0
    # branch 3: outside the moving set, pulled back: 3 + 20 (110 - 120) = -197
    assert proj([120.0], [3.0], lo_t, hi_t, lo_m, hi_m, 20.0)[0] == pytest.approx(-197.0)
    assert proj([95.0], [-1.0], lo_t, hi_t, lo_m, hi_m, 20.0)[0] == pytest.approx(99.0)
    # branch 2: on the outer bound with an outward update: stopped; inward: passes
    assert proj([200.0], [5.0], 0, 1000, lo_m, hi_m, 20.0)[0] == 0.0
    assert proj([200.0], [-5.0], 0, 1000, lo_m, hi_m, 20.0)[0] == -5.0
    assert proj([90.0], [-5.0], 0, 1000, lo_m, hi_m, 20.0)[0] == 0.0
    # branch 3 and 2 together: above Omega_t at the outer bound, net outward -> 0
    assert proj([200.0], [5000.0], lo_t, hi_t, lo_m, hi_m, 20.0)[0] == 0.0


LAW = FrictionLaw(94.0, 0.204, 0.19, 0.22, 142.8, 100.0, 200.0)


def test_conservative_estimator_step_by_hand():
    est = FrictionEstimator(LAW, np.full(6, 0.5), np.full(6, 10.0), (0.0, 450.0), T,
                            moving=False)
    assert np.allclose(est.fc_lo_max, 94.0) and np.allclose(est.fc_hi_max, 94.0 + 0.22 * 450)
    est.reset(np.full(6, 102.7), np.full(6, 142.8))
    s = np.array([-2.0, 2.0, 0.0, 5.0, -1.0, 1.0])     # mm/s
    sgn = np.array([1.0, 1.0, 1.0, -1.0, -0.5, 0.0])
    vel = np.array([0.02, 0.02, 0.0, -0.03, -0.0002, 0.0])
    est.step(s, sgn, vel, None)
    # dFc = -T Gamma1 sgn s; dFv = -T Gamma2 v s
    assert np.allclose(est.fc, 102.7 - T * 0.5 * sgn * s)
    assert np.allclose(est.fv, 142.8 - T * 10.0 * vel * s)
    # a leg lagging behind a positive motion (s < 0, sgn > 0) raises its Coulomb estimate
    assert est.fc[0] > 102.7 and est.fc[1] < 102.7


def test_fast_estimator_follows_the_moving_set_by_hand():
    rate = 20.0
    est = FrictionEstimator(LAW, np.full(6, 0.5), np.full(6, 10.0), (0.0, 450.0), T,
                            moving=True, pull_rate_per_s=rate)
    est.reset(np.full(6, 102.7), np.full(6, 142.8))
    load = np.full(6, 200.0)   # Omega_t = [132, 138]
    est.step(np.zeros(6), np.ones(6), np.zeros(6), load)
    pull = 1 - math.exp(-rate * T)
    assert np.allclose(est.fc_lo_t, 94 + 0.19 * 200) and np.allclose(est.fc_hi_t, 94 + 0.22 * 200)
    assert np.allclose(est.fc, 102.7 + pull * (132.0 - 102.7))
    for _ in range(int(1.0 / T)):                  # 1 s = 20 time constants
        est.step(np.zeros(6), np.ones(6), np.zeros(6), load)
    assert np.all((est.fc >= 132.0 - 1e-6) & (est.fc <= 138.0))
    # the outer bound holds for any load estimate
    for _ in range(int(1.0 / T)):
        est.step(np.zeros(6), np.ones(6), np.zeros(6), np.full(6, 5000.0))
    assert np.allclose(est.fc, 94 + 0.22 * 450)


# ---------------------------------------------------------------------------------------------
# The laws by hand on a synthetic table


def _rjtsc(cfg, model, *sets: str) -> RJTSC:
    c = paper_config(sets) if sets else cfg
    ctrl = RJTSC.from_config(c, model)
    return ctrl


def test_rjtsc_u1_and_u2_by_hand(cfg, model):
    tab = synthetic_table()
    ctrl = _rjtsc(cfg, model)
    y0 = tab.y_d[0] + np.array([5e-5, -1e-4, 0.0, 2e-5, 1e-4, -5e-5])
    ctrl.reset(tab, y0=y0)
    d = np.array([1e-6, 0.0, -2e-6, 0.0, 1e-6, 3e-6])
    y = y0 + d
    u = ctrl.update(0, y)
    # by hand
    v = alpha_beta_first_velocity(BW, d)
    e = y - tab.y_d[0]
    ed = v - tab.y_d_dot[0]
    S1 = 10.0
    Kp, Kv = 1.5 / 1e-3, 0.1 / 1e-3           # N/mm, N s/mm in SI
    vf = tab.y_d_dot[0]                        # desired velocity for the friction terms
    sg = np.clip(vf / 0.0005, -1, 1)
    fc0 = 94 + 0.204 * 42.62253698727
    u1 = (tab.M0[0] @ (tab.y_d_ddot[0] - S1 * ed) + tab.C0[0] @ (tab.y_d_dot[0] - S1 * e)
          + tab.G0[0] + sg * fc0 + vf * 142.8 - Kp * e - Kv * ed)
    s = ed + S1 * e
    rho = 180.0 + 1e5 * np.linalg.norm(e)
    w1 = s * rho
    # the boundary layer: eps_1 = 2, widened where rho^2 / eps_1 exceeds FRACTION x the limit
    d_lim = gain_limit(ctrl.ctx.mode_mass_kg, T, "alpha_beta", BW, 10.0, 1500.0, 100.0, 1)
    eps = max(2.0, rho * rho / (FRACTION * d_lim))
    assert np.linalg.norm(w1) < eps            # inside the boundary layer here
    u2 = -w1 * rho / eps
    rec = ctrl.record()
    assert np.allclose(rec["u1"], u1, rtol=1e-9, atol=1e-9)
    assert np.allclose(rec["u2"], u2, rtol=1e-9, atol=1e-9)
    assert np.allclose(u, u1 + u2) and ctrl.status == STATUS_OK
    assert float(rec["rho"]) == pytest.approx(rho)


def test_rjtsc_ablations_remove_exactly_their_term(cfg, model):
    """The switches of the ablation study (control.rjtsc.nominal_dynamics, robust_term,
    estimator): each removes its term and nothing else."""
    tab = synthetic_table()
    y0 = tab.y_d[0] + np.array([5e-5, -1e-4, 0.0, 2e-5, 1e-4, -5e-5])
    y = y0 + np.array([1e-6, 0.0, -2e-6, 0.0, 1e-6, 3e-6])

    def step(*sets):
        c = _rjtsc(cfg, model, *sets)
        c.reset(tab, y0=y0)
        c.update(0, y)
        return c, {k: np.array(v, copy=True) for k, v in c.record().items()}

    full, r = step()
    nodyn, rn = step("control.rjtsc.nominal_dynamics=false")
    e, ed, S1 = r["e"], r["e_dot"], 10.0
    nominal = (tab.M0[0] @ (tab.y_d_ddot[0] - S1 * ed) + tab.C0[0] @ (tab.y_d_dot[0] - S1 * e)
               + tab.G0[0])
    np.testing.assert_allclose(rn["u1"], r["u1"] - nominal, atol=1e-9)
    np.testing.assert_allclose(rn["u2"], r["u2"], atol=1e-12)
    norob, rr = step("control.rjtsc.robust_term=false")
    assert np.all(rr["u2"] == 0.0) and np.allclose(rr["u1"], r["u1"]) and float(rr["rho"]) == 0
    np.testing.assert_allclose(rr["u"], r["u1"], atol=1e-9)
    cons, rc = step("control.rjtsc.estimator=conservative")
    assert full.est.moving and not cons.est.moving
    assert full.describe()["terms"] == {"estimator": "fast", "nominal_dynamics": True,
                                        "robust_term": True}
    assert cons.describe()["terms"]["estimator"] == "conservative"


def test_rjtsc_u2_outside_the_boundary_layer(cfg, model):
    tab = synthetic_table()
    ctrl = _rjtsc(cfg, model)
    ctrl.reset(tab, y0=tab.y_d[0])
    y = tab.y_d[0] + np.array([0.004, 0.0, 0.0, 0.0, 0.0, -0.003])
    ctrl.update(0, y)
    rec = ctrl.record()
    e = y - tab.y_d[0]
    ed = alpha_beta_first_velocity(BW, e) - tab.y_d_dot[0]
    s = ed + 10.0 * e
    rho = 180.0 + 1e5 * np.linalg.norm(e)
    d_lim = gain_limit(ctrl.ctx.mode_mass_kg, T, "alpha_beta", BW, 10.0, 1500.0, 100.0, 1)
    assert np.linalg.norm(s * rho) >= max(2.0, rho * rho / (FRACTION * d_lim))
    assert np.allclose(rec["u2"], -s / np.linalg.norm(s) * rho)
    assert np.linalg.norm(rec["u2"]) == pytest.approx(rho)


def test_rjtsc_measured_velocity_and_hard_sign_settings(cfg, model):
    tab = synthetic_table()
    ctrl = _rjtsc(cfg, model, "control.friction.velocity=measured",
                  "control.friction.sign_band_mps=0.0")
    ctrl.reset(tab, y0=tab.y_d[0])
    d = np.array([1e-6, -1e-6, 0.0, 2e-6, 0.0, -3e-6])
    ctrl.update(0, tab.y_d[0] + d)
    v = alpha_beta_first_velocity(BW, d)
    fc0 = 94 + 0.204 * 42.62253698727
    assert np.allclose(ctrl.uf, np.sign(v) * fc0 + v * 142.8)


def test_rjtsc_applied_load_estimate_by_hand(cfg, model):
    tab = synthetic_table()
    ctrl = _rjtsc(cfg, model)
    ctrl.reset(tab, y0=tab.y_d[0])
    u0 = ctrl.update(0, tab.y_d[0])
    uf0 = ctrl.uf.copy()
    fl0 = ctrl.F_L_hat.copy()
    ctrl.update(1, tab.y_d[1])
    raw = u0 - uf0 - model.actuator_mass * tab.y_d_ddot[0]
    a = 1 - math.exp(-T / 0.05)
    expect = fl0 + a * (raw - fl0)
    hold_ = np.abs(tab.y_d_dot[1]) < 0.002        # legs 4 and 5 are (nearly) at rest: held
    expect[hold_] = fl0[hold_]
    assert hold_.tolist() == [False, False, False, True, True, False]
    assert np.allclose(ctrl.F_L_hat, expect)


def test_rjtsc_model_load_estimate_uses_the_table(cfg, model):
    tab = synthetic_table()
    ctrl = _rjtsc(cfg, model, "control.rjtsc.load_estimate=model")
    ctrl.reset(tab, y0=tab.y_d[0])
    ctrl.update(0, tab.y_d[0])
    assert np.allclose(ctrl.F_L_hat, tab.F_L[0])
    assert np.allclose(ctrl.est.fc_lo_t, 94 + 0.19 * tab.F_L[0])
    assert np.allclose(ctrl.est.fc_hi_t, 94 + 0.22 * tab.F_L[0])


def test_rjsc_by_hand(cfg, model):
    tab = synthetic_table()
    ctrl = RJSC.from_config(cfg, model)
    ctrl.reset(tab, y0=tab.y_d[0])
    d = np.array([2e-6, 0.0, 0.0, -1e-6, 0.0, 0.0])
    y = tab.y_d[0] + d
    ctrl.update(0, y)
    v = alpha_beta_first_velocity(BW, d)
    e, ed = d, v - tab.y_d_dot[0]
    vf = tab.y_d_dot[0]
    fc0 = 94 + 0.204 * 42.62253698727
    ma = model.actuator_mass
    u1 = (ma * (tab.y_d_ddot[0] - 10 * ed) + np.clip(vf / 0.0005, -1, 1) * fc0 + vf * 142.8
          - 1500 * e - 100 * ed)
    s = ed + 10 * e
    rho = 265.0 + 1e5 * np.linalg.norm(e)
    rec = ctrl.record()
    assert np.allclose(rec["u1"], u1)
    # rho^2 / eps_1 = 35000 N s/m is beyond 1.4 x the sampled-loop limit: the layer widens
    d_lim = gain_limit(ctrl.ctx.mode_mass_kg, T, "alpha_beta", BW, 10.0, 1500.0, 100.0, 1)
    eps = rho * rho / (FRACTION * d_lim)
    assert eps > 2.0 and float(rec["eps_eff"]) == pytest.approx(eps)
    assert np.allclose(rec["u2"], -s * rho * rho / eps)
    # no nominal gravity, no M0/C0: a table with other M0, C0, G0 gives the same u1
    assert not ctrl.est.moving


def test_pid_by_hand_and_anti_windup(cfg, model):
    tab = synthetic_table(n=4000)
    # the paper's gains, the integral limit of before, and the shared filter (its own: null)
    paper = load_config(sets=pid_overrides({"kp": 100.0, "ki": 10.0, "kd": 5.0})
                        + ["control.pid.integral_limit_n=300",
                           "control.pid.velocity_bandwidth_hz=null"])
    ctrl = PIDJSC.from_config(paper, model)
    ctrl.reset(tab, y0=tab.y_d[0])
    e = np.array([1e-4, -1e-4, 0.0, 0.0, 2e-4, 0.0])
    ctrl.update(0, tab.y_d[0] + e)
    v = alpha_beta_first_velocity(BW, e)
    ed = v - tab.y_d_dot[0]
    vf = tab.y_d_dot[0]
    fc0 = 94 + 0.204 * 42.62253698727
    uf = np.clip(vf / 0.0005, -1, 1) * fc0 + vf * 142.8
    u1 = -(1e5 * e + 1e4 * (e * T) + 5e3 * ed) + uf      # 100 N/mm, 10 N/(mm s), 5 N s/mm
    rec = ctrl.record()
    assert np.allclose(rec["u1"], u1) and np.allclose(rec["u2"], 0.0)
    # a sustained error: the integral term is clamped at integral_limit_n
    big = np.full(6, -0.006)
    for k in range(1, 4000):
        ctrl.update(k, tab.y_d[k] + big)
    assert np.allclose(ctrl.ki * ctrl.integral, -300.0)


def test_a_laws_own_velocity_filter_replaces_the_shared_one(cfg, model):
    """control.<law>.velocity_bandwidth_hz: PIDJSC ships its own (tuned with its gains), the
    robust laws null (the shared control.velocity_filter.bandwidth_hz); bad values are one line."""
    from stewart_hil.errors import ConfigError

    rjtsc_own = load_config()["control"]["rjtsc"]["velocity_bandwidth_hz"]   # shipped, tuned
    assert rjtsc_own is not None and rjtsc_own != BW
    pid = load_config(sets=["control.pid.velocity_bandwidth_hz=120"])
    assert PIDJSC.from_config(pid, model).filter.bandwidth_hz == 120.0
    assert RJTSC.from_config(pid, model).filter.bandwidth_hz == rjtsc_own
    assert RJSC.from_config(pid, model).filter.bandwidth_hz == BW
    shared = load_config(sets=["control.pid.velocity_bandwidth_hz=null",
                               "control.velocity_filter.bandwidth_hz=90"])
    assert PIDJSC.from_config(shared, model).filter.bandwidth_hz == 90.0
    assert RJTSC.from_config(shared, model).filter.bandwidth_hz == 90.0   # set beats default
    mine = load_config(sets=["control.rjtsc.velocity_bandwidth_hz=200"])
    assert RJTSC.from_config(mine, model).filter.bandwidth_hz == 200.0
    assert RJSC.from_config(mine, model).filter.bandwidth_hz == BW
    with pytest.raises(ConfigError, match="control.rjsc.velocity_bandwidth_hz: expected a "
                                          "number or null"):
        load_config(sets=["control.rjsc.velocity_bandwidth_hz=fast"])
    with pytest.raises(ConfigError, match="control.pid.velocity_bandwidth_hz: out of range"):
        load_config(sets=["control.pid.velocity_bandwidth_hz=0"])


def test_a_laws_own_adaptation_rates_and_which_key_wins(cfg, model, tmp_path):
    """control.<law>.gamma1/gamma2 (null: control.friction's) and the precedence of
    settings.law_value: a value set beyond the default files wins over a default, whichever key
    holds it; between two of the same level the law's own key wins."""
    import shutil

    from stewart_hil.config.loader import Config, config_dir
    from stewart_hil.errors import ConfigError

    def rates(c):
        return {law.__name__: law.from_config(c, model).ctx.gamma1[0]
                for law in (RJTSC, RJSC, PIDJSC)}

    shared = cfg["control"]["friction"]["gamma1"][0]
    mine = load_config()["control"]["rjtsc"]["gamma1"][0]       # RJTSC ships its own (tuned)
    assert mine != shared
    assert rates(load_config()) == {"RJTSC": mine, "RJSC": shared, "PIDJSC": shared}
    own = load_config(sets=["control.rjsc.gamma1=[2, 2, 2, 2, 2, 2]"])
    assert rates(own) == {"RJTSC": mine, "RJSC": 2.0, "PIDJSC": shared}
    # a shared rate set beyond the defaults (an ablation variant's "adaptation off") wins over
    # RJTSC's own default
    user = load_config(sets=["control.friction.gamma1=[4, 4, 4, 4, 4, 4]"])
    assert rates(user) == {"RJTSC": 4.0, "RJSC": 4.0, "PIDJSC": 4.0}
    # a default configuration in which RJSC holds its own rate too
    root = tmp_path / "config"
    shutil.copytree(config_dir(), root)
    text = (root / "control.yaml").read_text()
    head, sep, tail = text.partition("\n  rjsc:\n")
    assert sep and tail.count("    gamma1: null") == 2                # rjsc's, then pid's
    (root / "control.yaml").write_text(head + sep + tail.replace(
        "    gamma1: null", "    gamma1: [3, 3, 3, 3, 3, 3]", 1))
    d = load_config(root=root)
    assert rates(d) == {"RJTSC": mine, "RJSC": 3.0, "PIDJSC": shared}   # both defaults: own
    f = tmp_path / "variant.yaml"
    f.write_text("control: {friction: {gamma1: [4, 4, 4, 4, 4, 4]}}\n")
    assert rates(load_config(f, root=root)) == {"RJTSC": 4.0, "RJSC": 4.0, "PIDJSC": 4.0}
    both = load_config(f, ["control.rjsc.gamma1=[5, 5, 5, 5, 5, 5]"], root=root)
    assert rates(both) == {"RJTSC": 4.0, "RJSC": 5.0, "PIDJSC": 4.0}      # same level: own
    one_leg = load_config(sets=["control.friction.gamma1.2=6"], root=root)
    assert RJSC.from_config(one_leg, model).ctx.gamma1[2] == 6.0          # a key under it too
    assert rates(Config(d.to_dict(), {}, root))["RJSC"] == 3.0            # no sources: defaults
    # the filter bandwidth follows the same rule: PIDJSC's own default yields to a set shared one
    bw = load_config(sets=["control.velocity_filter.bandwidth_hz=90"])
    assert PIDJSC.from_config(bw, model).filter.bandwidth_hz == 90.0
    assert PIDJSC.from_config(cfg, model).filter.bandwidth_hz == cfg["control"]["pid"][
        "velocity_bandwidth_hz"]
    for bad, what in (("[1, 2]", "expected a list of 6 numbers or null"),
                      ("[1, 1, 1, 1, 1, 0]", "control.rjsc.gamma2.5: out of range"),
                      ("[1, 1, 1, 1, 1, x]", "control.rjsc.gamma2.5: expected a number"),
                      ("fast", "expected a list of 6 numbers or null")):
        with pytest.raises(ConfigError, match=what.replace("[", r"\[")):
            load_config(sets=[f"control.rjsc.gamma2={bad}"])
    with pytest.raises(ConfigError, match="control.friction.gamma1: missing key"):
        load_config(sets=["control.friction.gamma1=null"])     # the shared one stays required


def test_the_default_pid_is_the_tuned_file(cfg, model):
    """PIDJSC's defaults are config/tuned/pidjsc-load.yaml's gains (issue 15: the load-aware
    re-tune's gains meet every margin and ship), its filter as PIDJSC's own key."""
    tuned = load_config(Path(__file__).resolve().parents[1] / "config" / "tuned"
                        / "pidjsc-load.yaml")
    for key in ("kp", "ki", "kd", "integral_limit_n", "s1", "velocity_bandwidth_hz"):
        assert cfg["control"]["pid"][key] == tuned["control"]["pid"][key], key
    bw = tuned["control"]["pid"]["velocity_bandwidth_hz"]
    assert PIDJSC.from_config(cfg, model).filter.bandwidth_hz == bw
    assert PIDJSC.from_config(tuned, model).describe() == PIDJSC.from_config(cfg, model).describe()
    assert RJSC.from_config(cfg, model).filter.bandwidth_hz == BW      # the others: their own


def test_the_shipped_rjtsc_is_the_retuned_file(model):
    """RJTSC's defaults are config/tuned/rjtsc-load.yaml's gains (issue 15: the re-tuned gains
    meet all six margins), its adaptation rates and filter as RJTSC's own keys: the law built
    from the defaults and the one built from the file are the same law, and the paper's file
    gives the paper's."""
    import json

    root = Path(__file__).resolve().parents[1] / "config"
    shipped = load_config()
    tuned = load_config(root / "tuned" / "rjtsc-load.yaml")

    def law(c):
        r = RJTSC.from_config(c, model)
        return json.dumps({"law": r.describe(), "ctx": r.ctx.describe(),
                           "bw": r.filter.bandwidth_hz}, sort_keys=True, default=str)

    assert law(shipped) == law(tuned)
    assert shipped["control"]["rjtsc"]["gamma1"] == tuned["control"]["friction"]["gamma1"]
    paper = RJTSC.from_config(paper_config(), model)
    assert np.allclose(paper.kp, 1500.0) and paper.filter.bandwidth_hz == BW
    assert np.allclose(paper.ctx.gamma1, shipped["control"]["friction"]["gamma1"])
    assert law(paper_config()) != law(shipped)


def test_pid_conditional_integration_when_saturated(cfg, model):
    tab = synthetic_table(n=50)
    ctrl = PIDJSC.from_config(load_config(sets=["control.force_fraction=0.05"]), model)
    ctrl.reset(tab, y0=tab.y_d[0])
    err = np.array([-0.01, 0, 0, 0, 0, 0])            # 10 mm short: Kp e alone is 1000 N
    for k in range(20):
        ctrl.update(k, tab.y_d[k] + err)
    assert ctrl.status & STATUS_SATURATED
    assert ctrl.integral[0] == pytest.approx(-0.01 * T)   # integrated once, then held
    assert ctrl.u[0] == pytest.approx(ctrl.u_max)


# ---------------------------------------------------------------------------------------------
# Shared behaviour


@pytest.mark.parametrize("name", ["RJTSC", "RJSC", "PIDJSC"])
def test_saturation_nonfinite_and_table_bounds(cfg, model, name):
    tab = synthetic_table()
    ctrl = make_controller(name, cfg, model)
    assert ctrl.status == STATUS_NO_TABLE
    assert np.all(ctrl.update(0, tab.y_d[0]) == 0.0)
    ctrl.reset(tab, y0=tab.y_d[0])
    u = ctrl.update(0, tab.y_d[0] - 0.05)             # 50 mm error: far beyond the peak force
    f_peak = 2.76 * 2 * math.pi / 0.005
    assert np.all(np.abs(u) <= f_peak + 1e-9) and np.max(np.abs(u)) == pytest.approx(f_peak)
    assert ctrl.status & STATUS_SATURATED
    ctrl.update(99, tab.y_d[-1])
    assert ctrl.status & STATUS_TABLE_CLAMPED
    bad = tab.y_d[0].copy()
    bad[3] = np.nan
    u = ctrl.update(2, bad)
    assert np.all(u == 0.0) and ctrl.status & STATUS_FAULT and ctrl.fault
    # latched until reset, whatever comes next
    assert np.all(ctrl.update(3, tab.y_d[3]) == 0.0) and ctrl.fault
    assert np.all(ctrl.update(3, np.full(6, np.inf)) == 0.0)
    ctrl.reset()
    assert not ctrl.fault and np.all(np.isfinite(ctrl.update(0, tab.y_d[0])))
    assert ctrl.update(1, np.zeros(5)).shape == (6,) and ctrl.fault     # wrong shape


def test_sampled_gain_limit_separates_decay_from_growth():
    """The layer-gain limit: the linear sampled loop (mass, ZOH, one period of delay, the
    alpha-beta filter, Kp/Kv/S1 of RJTSC), simulated step by step, decays just below it and
    grows just above it; the limit falls with a longer delay and a slower filter."""
    m = 28.1
    d = gain_limit(m, T, "alpha_beta", BW, 10.0, 1500.0, 100.0, 1)
    assert 9000.0 < d < 20000.0

    def simulate(D: float) -> float:
        lam = math.exp(-2 * math.pi * BW * T)
        a, b = 1 - lam * lam, (1 - lam) ** 2
        y, v, p, vh, u_prev = 1e-3, 0.0, 1e-3, 0.0, 0.0
        for _ in range(3000):
            pm = p + vh * T
            r = y - pm
            p, vh = pm + a * r, vh + b / T * r
            u = -(D * (vh + 10.0 * y)) - 1500.0 * y - 100.0 * vh
            y, v = y + T * v + T * T / (2 * m) * u_prev, v + T / m * u_prev
            u_prev = u
        return abs(y)

    assert simulate(0.97 * d) < 1e-3 and simulate(1.03 * d) > 1e-3
    assert spectral_radius(0.97 * d, m, T, "alpha_beta", BW, 10.0, 1500.0, 100.0) < 1.0
    assert gain_limit(m, T, "alpha_beta", BW, 10.0, 1500.0, 100.0, 2) < 0.8 * d
    assert gain_limit(m, T, "alpha_beta", 60.0, 10.0, 1500.0, 100.0, 1) < d


def test_fair_start_is_the_same_for_every_controller(cfg, model):
    tab = tabulate(hold(np.zeros(6), 0.05), model, T)
    starts = []
    for name in ("RJTSC", "RJSC", "PIDJSC"):
        ctrl = make_controller(name, cfg, model)
        ctrl.reset(tab)
        starts.append((ctrl.est.fc.copy(), ctrl.est.fv.copy()))
    fc0 = 94.0 + 0.204 * 42.62253698727                 # the static load per leg at home
    for fc, fv in starts:
        assert np.allclose(fc, fc0) and np.allclose(fv, 142.8)
    # the estimates move during a run and reset() restores the start
    tab = synthetic_table(n=30)
    ctrl = make_controller("RJSC", cfg, model)
    ctrl.reset(tab)
    for k in range(20):
        ctrl.update(k, tab.y_d[k] - 1e-4)
    assert not np.allclose(ctrl.est.fc, fc0)
    ctrl.reset()
    assert np.allclose(ctrl.est.fc, fc0)


def test_units_settings_scale_the_gains(cfg, model):
    a = RJTSC.from_config(cfg, model)
    b = RJTSC.from_config(paper_config(["control.units.gain_length_m=1.0"]), model)
    assert np.allclose(a.kp, 1500.0) and np.allclose(b.kp, 1.5)
    rz, eta = a.practical_stability_radius()
    assert eta == pytest.approx(100.0)                  # min(S1 Kp, Kv) = min(15000, 100)
    assert rz == pytest.approx(math.sqrt(2.0 / 400.0))
    d = a.describe()
    for key in ("kp_per_unit", "kp_n_per_m", "rho_1", "units", "coulomb_sign",
                "initial_estimates", "load_estimate", "projection", "period_s", "R_z_si"):
        assert key in d


def test_bind_keeps_the_state(cfg, model):
    t1 = tabulate(hold(np.zeros(6), 0.05), model, T)
    ctrl = make_controller("PIDJSC", cfg, model)
    ctrl.reset(t1)
    for k in range(10):
        ctrl.update(k, t1.y_d[k] + 1e-4)
    integ = ctrl.integral.copy()
    ctrl.bind(t1)
    assert np.allclose(ctrl.integral, integ)


def test_bad_control_settings_refused(model):
    from stewart_hil.errors import ConfigError

    for s, key in [("control.rjtsc.kp=[1, 1, 1, 1, 1, 0]", "control.rjtsc.kp.5"),
                   ("control.friction.velocity=sideways", "control.friction.velocity"),
                   ("control.rjtsc.eps1=.nan", "control.rjtsc.eps1"),
                   ("control.units.gain_length_m=0", "control.units.gain_length_m")]:
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
            load_config(sets=[s])
    c = load_config(sets=["control.friction.load_range_n=[100.0, 450.0]"])
    with pytest.raises(ConfigError, match="static leg load"):
        RJTSC.from_config(c, model)
    c = load_config(sets=["control.rjtsc.pull_rate_per_s=1000.0"])
    with pytest.raises(ConfigError, match="pull rate x period"):
        RJTSC.from_config(c, model)


def test_control_package_is_pure():
    """No CAN, YAML, files or config loader behind the control laws."""
    code = ("import sys; import stewart_hil.control; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('yaml', 'can', 'canopen', "
            "'mujoco', 'drives') or m.startswith(('stewart_hil.config', 'stewart_hil.bus', "
            "'stewart_hil.runtime', 'stewart_hil.trajectory'))]; print(bad); "
            "sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    src = Path(__file__).resolve().parents[1] / "stewart_hil" / "control"
    for f in src.glob("*.py"):
        text = f.read_text()
        for word in ("import time", "open(", "perf_counter", "import yaml", "import can"):
            assert word not in text, (f.name, word)


# ---------------------------------------------------------------------------------------------
# Tuning procedure


def test_tune_gains_finds_the_minimum_of_a_known_cost_deterministically():
    target = {"kp": 160.0, "ki": 5.0, "kd": 10.0}

    def cost(g):
        if g["kd"] > 30:
            return float("inf")                          # "unstable"
        return sum(math.log(g[k] / target[k]) ** 2 for k in g)

    r1 = tune_gains(cost, {"kp": 100.0, "ki": 10.0, "kd": 5.0})
    r2 = tune_gains(cost, {"kp": 100.0, "ki": 10.0, "kd": 5.0})
    assert r1.gains == r2.gains and r1.evaluations == r2.evaluations
    assert r1.cost < 0.05 * cost({"kp": 100.0, "ki": 10.0, "kd": 5.0})
    for k in target:
        assert abs(math.log(r1.gains[k] / target[k])) < math.log(1.2)
    assert pid_overrides({"kp": 2.0})[0] == "control.pid.kp=[2.0, 2.0, 2.0, 2.0, 2.0, 2.0]"
    load_config(sets=pid_overrides(r1.gains))


def test_a_period_the_gains_cannot_hold_is_a_config_error_naming_the_period():
    """At 40 ms the PD part of the law with the one-period delay is unstable before any robust
    term: refused in one line naming run.period_s (it used to divide by a zero gain limit)."""
    from stewart_hil.config import load_config
    from stewart_hil.control.laws import make_controller
    from stewart_hil.errors import ConfigError

    for name in ("RJTSC", "RJSC"):
        cfg = load_config(sets=["run.period_s=0.04"])
        with pytest.raises(ConfigError, match=r"run\.period_s.*unstable") as ei:
            make_controller(name, cfg)
        assert "\n" not in str(ei.value)
    make_controller("RJTSC", load_config(sets=["run.period_s=0.004"]))   # held: no error
