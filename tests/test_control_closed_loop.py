"""Closed-loop checks of the laws on the test harness (tests/test_control_harness.py).

Practical stability (eq. 36), the adaptation units, the load estimate and a regression run of
each law on a shortened paper motion. Deterministic: the harness has no randomness.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PAPER_RJTSC
from test_control_harness import (
    NumpyPlant,
    PlantFriction,
    rig_friction,
    rig_model,
    run_closed_loop,
)

from stewart_hil.config import load_config
from stewart_hil.control.tuning import pid_overrides
from stewart_hil.control import STATUS_FAULT, make_controller
from stewart_hil.model import Model, joint_space_terms
from stewart_hil.trajectory import hold, load_trajectory, tabulate
from stewart_hil.units import Scaling


#: RJTSC with the paper's gains (its defaults until 25 Dec 2026): the theorem's checks below use
#: its numbers (eta_1 = min(S1 Kp, Kv) = 100, R_z = sqrt(eps_1 / (4 eta_1)))
PAPER = PAPER_RJTSC


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def short(cfg, name: str, periods: int = 1, ramp_in_s: float = 1.0):
    """A paper motion shortened for tests: ``periods`` periods after a ``ramp_in_s`` ramp."""
    m = load_trajectory(name, cfg)
    m.periods = periods
    m.ramp_in_s = ramp_in_s
    m.__post_init__()
    return tabulate(m, Model.from_config(cfg), cfg["run"]["period_s"])


def until_window_end(table) -> int:
    return int(np.flatnonzero(table.window)[-1]) + 1


def nominal_plant(cfg, period: float) -> NumpyPlant:
    return NumpyPlant(rig_model(cfg, nominal=True), rig_friction(cfg, nominal=True), period,
                      scaling=Scaling.from_config(cfg))


def test_practical_stability_v1_decreases_outside_the_ball_and_z_ends_inside(cfg):
    """Theorem 1 / eq. (36) on the nominal rig (true parameters = nominal, friction = the
    nominal law, so phi is small) with the paper's own friction sign (measured velocity) and
    rho_1 = rho0 (no rho_e, so the robust term never reaches the force limit: saturation lies
    outside the theorem). The platform starts 35 mm below home, the desired motion holds home:
    ||z|| = ||[e, e_dot]|| starts outside the ball R_z = sqrt(eps_1 / (4 eta_1)). Along the
    sampled run the Lyapunov function V1 of eq. (28) (the true friction held constant, as the
    theorem assumes) decreases at every sample where ||z|| > 2 R_z, and z ends inside the ball
    and stays there. With the paper's gains (their eta_1 and R_z are checked first)."""
    c = load_config(PAPER, ["control.friction.velocity=measured",
                            "control.rjtsc.rho_e_n_per_m=0.0"])
    ctrl = make_controller("RJTSC", c)
    rz, eta = ctrl.practical_stability_radius()
    assert eta == pytest.approx(100.0) and rz == pytest.approx(math.sqrt(2.0 / 400.0))
    table = tabulate(hold(np.zeros(6), 1.0), Model.from_config(c), c["run"]["period_s"])
    # constant true friction (the theorem's theta is constant): the nominal law at the static
    # load, which is also the fair start, so the estimation errors start at zero
    fc0 = float(ctrl.ctx.initial_fc_n[0])
    plant = NumpyPlant(rig_model(c, nominal=True), PlantFriction(fc0, 0.0, 142.8),
                       table.period, scaling=Scaling.from_config(c))
    plant.reset(np.array([0.0, 0.0, -0.035, 0.0, 0.0, 0.0]))
    ctrl.reset(table, y0=plant.measure())
    S1, K = ctrl.s1, ctrl.kp + ctrl.s1 * ctrl.kv
    g1 = ctrl.ctx.gamma1 / c["control"]["units"]["adaptation_length_m"]    # SI
    g2 = ctrl.ctx.gamma2 / c["control"]["units"]["adaptation_length_m"]
    V, Z, U = [], [], []
    for k in range(len(table)):
        u = ctrl.update(k, plant.measure())
        e = plant.y - table.y_d[k]
        ed = plant.yd - table.y_d_dot[k]
        sv = ed + S1 * e
        M1 = joint_space_terms(plant.m, plant.q, np.zeros(6)).M1
        fct, fvt = ctrl.est.fc - plant.fc, ctrl.est.fv - plant.fv
        V.append(0.5 * sv @ M1 @ sv + 0.5 * e @ (K * e) + 0.5 * fct @ (fct / g1)
                 + 0.5 * fvt @ (fvt / g2))
        Z.append(math.sqrt(e @ e + ed @ ed))
        U.append(float(np.max(np.abs(u))))
        plant.advance(u)
    V, Z = np.array(V), np.array(Z)
    assert Z[0] > rz                                        # starts outside
    assert max(U) < ctrl.u_max                              # never saturated
    # eq. (36): dV1/dt <= eps_1/4 - eta_1 ||z||^2 < -(3/4) eps_1 for ||z|| > 2 R_z: strictly
    # decreasing there, also in the sampled loop (nearer the ball, the one-period delay and
    # the discrete adaptation steps are of the order of the continuous-time margin)
    outside = np.flatnonzero(Z[:-1] > 2.0 * rz)
    assert outside.size > 10
    dV = np.diff(V)[outside]
    assert np.all(dV < 0.0), f"V1 grew outside the ball: {dV.max():.3g}"
    last_out = int(np.flatnonzero(Z > rz)[-1])
    assert last_out * table.period < 0.6                    # inside, for the last 0.4 s at least
    assert Z[-1] < 0.01 * rz


@pytest.mark.parametrize("name,paper,leg_bound,in_ball", [
    ("RJTSC", True, 3e-4, True), ("RJTSC", False, 3e-4, False), ("RJSC", False, 1.5e-3, True)],
    ids=["RJTSC-paper", "RJTSC", "RJSC"])
def test_practical_stability_while_tracking_on_the_nominal_rig(cfg, name, paper, leg_bound,
                                                               in_ball):
    """Tracking roll (one period) on the nominal rig: the leg errors stay small (RJSC carries
    gravity in its robust term, hence its larger bound), and with the paper's gains ||z|| stays
    in the ball of eq. (36) throughout. RJTSC's shipped (re-tuned) gains are not covered by the
    theorem (rho0 65 N is below the 92 N bound it needs, docs/control.md 6.1) and their 30 Hz
    limit cycle takes ||z|| (velocity error, mostly) out of their smaller ball (R_z 0.029
    against the paper's 0.071) on about a fifth of the samples: measured in docs/control.md,
    section 7, not asserted."""
    c = load_config(PAPER) if paper else cfg
    table = short(c, "roll")
    ctrl = make_controller(name, c)
    rz, _ = ctrl.practical_stability_radius()
    r = run_closed_loop(ctrl, table, nominal_plant(c, table.period), n=until_window_end(table))
    e = r.y - r.y_d
    ed = np.gradient(r.y, table.period, axis=0) - table.y_d_dot[: len(r.y)]
    z = np.sqrt(np.sum(e * e, axis=1) + np.sum(ed * ed, axis=1))
    if in_ball:
        assert np.all(z < rz)
    assert np.max(np.abs(e)[r.window]) < leg_bound


def _payload_run(cfg, extra_kg: float, load_estimate: str, seconds: float = 3.0):
    c = load_config(PAPER, [f"control.rjtsc.load_estimate={load_estimate}"])
    table = short(c, "roll")
    n = int(seconds / table.period)
    true = rig_model(c, nominal=True)
    true = true.with_(mass=true.mass + extra_kg)
    plant = NumpyPlant(true, rig_friction(c, nominal=True), table.period,
                       scaling=Scaling.from_config(c))
    ctrl = make_controller("RJTSC", c)
    r = run_closed_loop(ctrl, table, plant, n=n)
    return r, plant


def test_applied_force_load_estimate_sees_a_payload_and_eq19_does_not(cfg):
    """+100 kg on the top: the static load per leg grows from 42.6 N to about 213 N, the true
    Coulomb level from 103 N to about 137 N. F_L = u - u_f_hat follows it and the fast estimate
    moves into the new band [94 + 0.19 F_L, 94 + 0.22 F_L]; eq. (19) on the nominal model stays
    at the nominal load. With the paper's Gamma: the shipped RJTSC's fast Coulomb rate (Gamma1
    128 N/mm) takes part of the payload into Fc_hat, and its F_L reaches 73-80 % of the static
    load in these 3 s (docs/control.md, section 7)."""
    static = 42.62 * 125.0 / 25.0
    r_app, _ = _payload_run(cfg, 100.0, "applied")
    fl = r_app.fl[-1]
    assert np.all(np.abs(fl - static) < 0.15 * static), fl
    fc = r_app.fc[-1]
    assert np.all(fc > 94 + 0.19 * 0.85 * static), fc
    r_mod, _ = _payload_run(cfg, 100.0, "model")
    assert np.all(np.abs(r_mod.fl[-1] - 42.6) < 3.0)
    assert np.all(r_mod.fc[-1] < 94 + 0.22 * 46.0)


def test_adaptation_adapts_in_the_chosen_units_and_is_inert_in_si(cfg):
    """The conservative estimator (PIDJSC: its integrator takes gravity, so the remaining error
    is the friction's) on a rig whose friction is 20 % above nominal: with s in mm/s (the
    default) the Coulomb estimates rise by newtons within 3 s; with s in m/s (SI,
    adaptation_length_m = 1) the same Gamma_1 = 0.5 moves them by thousandths of a newton."""
    rises = {}
    for unit in (0.001, 1.0):
        c = load_config(sets=[f"control.units.adaptation_length_m={unit}"]
                        + pid_overrides({"kp": 100.0, "ki": 10.0, "kd": 5.0}))
        table = short(c, "roll")
        fr = rig_friction(c, nominal=True)
        fr.spread = np.full(6, 1.2)
        plant = NumpyPlant(rig_model(c, nominal=True), fr, table.period,
                           scaling=Scaling.from_config(c))
        ctrl = make_controller("PIDJSC", c)
        r = run_closed_loop(ctrl, table, plant, n=int(3.0 / table.period))
        rises[unit] = float(np.mean(r.fc[-1] - r.fc[0]))
    assert rises[0.001] > 1.0, rises
    assert abs(rises[1.0]) < 0.01, rises
    assert rises[1.0] > 0.0, rises


@pytest.mark.parametrize("name,bound_deg", [("RJTSC", 0.1), ("RJSC", 0.3), ("PIDJSC", 0.3)])
def test_each_law_tracks_roll_on_the_perturbed_harness(cfg, name, bound_deg):
    """The config's rig uncertainty (mass and inertia +15 %, CoM offset, friction spread and
    low-speed bump, counts, torque steps, one period of delay): the paper's bounds for RJTSC
    (0.1 deg) and its baselines (0.3 deg) on one period of the roll motion."""
    table = short(cfg, "roll")
    plant = NumpyPlant(rig_model(cfg), rig_friction(cfg), table.period,
                       scaling=Scaling.from_config(cfg))
    r = run_closed_loop(make_controller(name, cfg), table, plant, n=until_window_end(table))
    err = math.degrees(r.max_abs(3))
    assert err < bound_deg, err
    assert not np.any(r.status.astype(int) & STATUS_FAULT)
    assert np.all(np.isfinite(r.u))
