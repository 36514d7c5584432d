"""Closed-loop checks of the laws on the test harness (tests/test_control_harness.py).

Practical stability (eq. 36), the adaptation units, the load estimate and a regression run of
each law on a shortened paper motion. Deterministic: the harness has no randomness.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_control_harness import (
    NumpyPlant,
    PlantFriction,
    rig_friction,
    rig_model,
    run_closed_loop,
)

from stewart_hil.config import load_config
from stewart_hil.control import STATUS_FAULT, make_controller
from stewart_hil.model import Model, inverse_kinematics
from stewart_hil.trajectory import Sequence, hold, load_trajectory, move, tabulate
from stewart_hil.units import Scaling


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def short(cfg, name: str, periods: int = 1, seconds: float | None = None):
    m = load_trajectory(name, cfg)
    m.periods = periods
    m.__post_init__()
    tab = tabulate(m, Model.from_config(cfg), cfg["run"]["period_s"])
    return tab


def nominal_plant(cfg, period: float) -> NumpyPlant:
    return NumpyPlant(rig_model(cfg, nominal=True), rig_friction(cfg, nominal=True), period,
                      scaling=Scaling.from_config(cfg))


def z_norm(r, table, ctrl_filter_v: np.ndarray | None = None) -> np.ndarray:
    """||z|| = ||[e, e_dot]|| per cycle from the plant's true legs (m, m/s)."""
    e = r.y - r.y_d
    ed = np.gradient(r.y, table.period, axis=0) - table.y_d_dot[: len(r.y)]
    return np.sqrt(np.sum(e * e, axis=1) + np.sum(ed * ed, axis=1))


def test_practical_stability_ball_is_entered_from_outside_and_kept(cfg):
    """Nominal rig (true parameters = nominal, no friction spread, no low-speed bump). The
    platform starts 35 mm below home while the desired motion holds home: ||z|| starts outside
    the ball R_z = sqrt(eps_1 / (4 eta_1)) of eq. (36); it must enter it, stay inside, and the
    error must settle far inside (the boundary-layer stiffness is much larger than Kp)."""
    ctrl = make_controller("RJTSC", cfg)
    rz, eta = ctrl.practical_stability_radius()
    assert eta == pytest.approx(100.0) and rz == pytest.approx(math.sqrt(2.0 / 400.0))
    table = tabulate(hold(np.zeros(6), 2.0), Model.from_config(cfg), cfg["run"]["period_s"])
    plant = nominal_plant(cfg, table.period)
    q0 = np.array([0.0, 0.0, -0.035, 0.0, 0.0, 0.0])
    r = run_closed_loop(ctrl, table, plant, q0=q0)
    z = z_norm(r, table)
    assert z[0] > rz                                   # starts outside the ball
    inside = np.flatnonzero(z < rz)
    assert inside.size, "never entered the ball"
    first = inside[0]
    assert first * table.period < 0.5
    assert np.all(z[first:] < rz), f"left the ball again: max {z[first:].max():.4f} > {rz:.4f}"
    assert np.max(np.abs(r.y - r.y_d)[-300:]) < 1e-4  # settles within 0.1 mm
    assert not np.any(r.status.astype(int) & STATUS_FAULT)


@pytest.mark.parametrize("name", ["RJTSC", "RJSC"])
def test_practical_stability_while_tracking_on_the_nominal_rig(cfg, name):
    """Tracking the paper's roll motion (one period) on the nominal rig: ||z|| stays in the
    ball throughout and the leg error in the evaluated window is below 0.5 mm."""
    table = short(cfg, "roll")
    ctrl = make_controller(name, cfg)
    rz, _ = ctrl.practical_stability_radius()
    r = run_closed_loop(ctrl, table, nominal_plant(cfg, table.period))
    z = z_norm(r, table)
    assert np.all(z < rz)
    assert np.max(np.abs(r.y - r.y_d)[r.window]) < 5e-4


def _payload_run(cfg, extra_kg: float, load_estimate: str, seconds: float = 3.5):
    c = load_config(sets=[f"control.rjtsc.load_estimate={load_estimate}"])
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
    at the nominal load."""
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
    """The conservative estimator (RJSC) on a rig whose Coulomb friction is 20 % above nominal:
    with s in mm/s (the default) the estimates rise by several newtons within 3 s; with s in
    m/s (SI, adaptation_length_m = 1) the same Gamma_1 = 0.5 moves them by a few hundredths."""
    rises = {}
    for unit in (0.001, 1.0):
        c = load_config(sets=[f"control.units.adaptation_length_m={unit}"])
        table = short(c, "roll")
        fr = rig_friction(c, nominal=True)
        fr.spread = np.full(6, 1.2)
        plant = NumpyPlant(rig_model(c, nominal=True), fr, table.period,
                           scaling=Scaling.from_config(c))
        ctrl = make_controller("RJSC", c)
        r = run_closed_loop(ctrl, table, plant, n=int(3.0 / table.period))
        rises[unit] = float(np.mean(r.fc[-1] - r.fc[0]))
    assert rises[0.001] > 3.0, rises
    assert abs(rises[1.0]) < 0.05, rises


@pytest.mark.parametrize("name,bound_deg", [("RJTSC", 0.1), ("RJSC", 0.3), ("PIDJSC", 0.3)])
def test_each_law_tracks_roll_on_the_perturbed_harness(cfg, name, bound_deg):
    """The config's rig uncertainty (mass and inertia +15 %, CoM offset, friction spread and
    low-speed bump, counts, torque steps, one period of delay): the paper's bounds for RJTSC
    (0.1 deg) and its baselines (0.3 deg) on one period of the roll motion."""
    table = short(cfg, "roll")
    plant = NumpyPlant(rig_model(cfg), rig_friction(cfg), table.period,
                       scaling=Scaling.from_config(cfg))
    r = run_closed_loop(make_controller(name, cfg), table, plant)
    err = math.degrees(r.max_abs(3))
    assert err < bound_deg, err
    assert not np.any(r.status.astype(int) & STATUS_FAULT)
    assert np.all(np.isfinite(r.u))
