"""Per-leg friction laws (cylinder.friction.legs): validation, FrictionLaw and FrictionEstimator
with one law per leg (bounds and P1 per leg), the controllers' fair start and settings."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.control import FrictionEstimator, FrictionLaw, make_controller
from stewart_hil.control.settings import context_from_config, friction_law_from_config
from stewart_hil.errors import ConfigError
from stewart_hil.model import Model

T = 0.00157
SPREAD = [1.06, 0.95, 1.03, 0.92, 1.08, 0.97]


def _leg(s: float) -> dict:
    return {"coulomb_offset_n": 94.0 * s, "coulomb_load_slope": 0.204 * s,
            "viscous_ns_per_m": 142.8 * s,
            "bounds": {"coulomb_slope_lo": 0.19 * s, "coulomb_slope_hi": 0.22 * s,
                       "viscous_lo_ns_per_m": 130.0 * s, "viscous_hi_ns_per_m": 155.0 * s}}


LEGS = [_leg(s) for s in SPREAD]


def _set(legs) -> str:
    return "cylinder.friction.legs=" + json.dumps(legs)


def _err(legs) -> str:
    with pytest.raises(ConfigError) as ei:
        load_config(sets=[_set(legs)])
    return str(ei.value)


def test_default_has_no_per_leg_laws_and_one_law_for_every_leg():
    cfg = load_config()
    assert cfg["cylinder"]["friction"]["legs"] == []
    law = friction_law_from_config(cfg)
    assert not law.per_leg and law.coulomb_offset_n == 94.0


def test_per_leg_laws_load_and_ints_become_floats():
    legs = copy.deepcopy(LEGS)
    legs[1]["bounds"]["viscous_hi_ns_per_m"] = 200          # an int
    cfg = load_config(sets=[_set(legs)])
    got = cfg["cylinder"]["friction"]["legs"]
    assert len(got) == 6 and isinstance(got[1]["bounds"]["viscous_hi_ns_per_m"], float)
    law = friction_law_from_config(cfg)
    assert law.per_leg
    assert np.allclose(law.coulomb_offset_n, 94.0 * np.array(SPREAD))
    assert np.allclose(law.slope_hi, 0.22 * np.array(SPREAD))
    assert law.viscous_hi[1] == 200.0


@pytest.mark.parametrize("mutate, key, what", [
    (lambda g: g.pop(), "cylinder.friction.legs", "expected 6 entries"),
    (lambda g: g[2]["bounds"].__setitem__("coulomb_slope_lo", 0.3),
     "cylinder.friction.legs.2.bounds.coulomb_slope_lo", "outside the bounds"),
    (lambda g: g[4]["bounds"].__setitem__("viscous_hi_ns_per_m", 100.0),
     "cylinder.friction.legs.4.bounds.viscous_lo_ns_per_m", "outside the bounds"),
    (lambda g: g[1].__setitem__("fit", {}), "cylinder.friction.legs.1.fit", "unknown key"),
    (lambda g: g[3]["bounds"].pop("viscous_hi_ns_per_m"),
     "cylinder.friction.legs.3.bounds.viscous_hi_ns_per_m", "missing key"),
    (lambda g: g[5].__setitem__("coulomb_offset_n", "lots"),
     "cylinder.friction.legs.5.coulomb_offset_n", "expected a number"),
    (lambda g: g[0].__setitem__("coulomb_load_slope", -0.1),
     "cylinder.friction.legs.0.coulomb_load_slope", "out of range"),
    (lambda g: g.__setitem__(0, 7), "cylinder.friction.legs.0", "expected a mapping"),
])
def test_bad_per_leg_laws_are_one_line_errors_naming_the_key(mutate, key, what):
    legs = copy.deepcopy(LEGS)
    mutate(legs)
    msg = _err(legs)
    assert "\n" not in msg
    assert msg.startswith("--set cylinder.friction.legs: " + key + ":"), msg
    assert what in msg


def test_per_leg_errors_name_the_file_that_set_them(tmp_path):
    legs = copy.deepcopy(LEGS)
    legs[2]["bounds"]["coulomb_slope_lo"] = 0.3
    inc = tmp_path / "friction.yaml"
    inc.write_text(json.dumps({"legs": legs}))
    user = tmp_path / "user.yaml"
    user.write_text("cylinder: {friction: {include: friction.yaml}}\n")
    with pytest.raises(ConfigError) as ei:
        load_config(user)
    assert str(ei.value).startswith(f"{inc}: cylinder.friction.legs.2.bounds.coulomb_slope_lo")
    # a mapping instead of a list
    inc.write_text(json.dumps({"legs": {"a": 1}}))
    with pytest.raises(ConfigError, match=r"cylinder\.friction\.legs: expected a list"):
        load_config(user)


def test_the_count_follows_can_node_ids():
    with pytest.raises(ConfigError, match="expected 5 entries"):
        load_config(sets=["can.node_ids=[1, 2, 3, 4, 5]", _set(LEGS)])


# ---------------------------------------------------------------------------------------------
# FrictionLaw / FrictionEstimator per leg


def _law() -> FrictionLaw:
    return FrictionLaw.from_legs([FrictionLaw(g["coulomb_offset_n"], g["coulomb_load_slope"],
                                              g["bounds"]["coulomb_slope_lo"],
                                              g["bounds"]["coulomb_slope_hi"],
                                              g["viscous_ns_per_m"],
                                              g["bounds"]["viscous_lo_ns_per_m"],
                                              g["bounds"]["viscous_hi_ns_per_m"]) for g in LEGS])


def test_friction_law_per_leg_arrays():
    law = _law()
    s = np.array(SPREAD)
    assert law.per_leg and law.coulomb_offset_n.shape == (6,)
    assert np.allclose(law.coulomb(np.full(6, 100.0)), (94.0 + 20.4) * s)
    assert np.allclose(law.coulomb(-100.0), (94.0 + 20.4) * s)
    assert law.leg(3).coulomb_offset_n == pytest.approx(94.0 * 0.92) and not law.leg(3).per_leg
    one = FrictionLaw(94.0, 0.204, 0.19, 0.22, 142.8, 100.0, 200.0)
    assert not one.per_leg and one.leg(2) is one
    # a scalar broadcasts next to per-leg values; a wrong length is refused
    mixed = FrictionLaw(np.full(6, 94.0), 0.204, 0.19, 0.22, 142.8, 100.0, 200.0)
    assert mixed.per_leg and np.allclose(mixed.slope_hi, 0.22)
    with pytest.raises(ValueError, match="coulomb_load_slope"):
        FrictionLaw(np.full(6, 94.0), np.ones(5), 0.19, 0.22, 142.8, 100.0, 200.0)
    d = law.describe()
    assert d["per_leg"] and len(d["slope_bounds"][1]) == 6
    json.dumps(d)


def test_estimator_bounds_are_per_leg():
    law = _law()
    s = np.array(SPREAD)
    est = FrictionEstimator(law, np.full(6, 0.5), np.full(6, 10.0), (20.0, 450.0), T,
                            moving=True, pull_rate_per_s=20.0)
    assert np.allclose(est.fc_lo_max, 94.0 * s + 0.19 * s * 20.0)
    assert np.allclose(est.fc_hi_max, 94.0 * s + 0.22 * s * 450.0)
    assert np.allclose(est.fv_lo, 130.0 * s) and np.allclose(est.fv_hi, 155.0 * s)
    est.reset(np.zeros(6), np.full(6, 1e4))             # clipped into each leg's own set
    assert np.allclose(est.fc, est.fc_lo_max) and np.allclose(est.fv, 155.0 * s)
    # the moving set per leg: leg i's [a_i + b_lo_i F, a_i + b_hi_i F]
    load = np.array([50.0, 100.0, 150.0, 200.0, 250.0, 300.0])
    for _ in range(int(1.0 / T)):                       # 20 time constants of the pull
        est.step(np.zeros(6), np.ones(6), np.zeros(6), load)
    lo_t = 94.0 * s + 0.19 * s * load
    hi_t = 94.0 * s + 0.22 * s * load
    assert np.allclose(est.fc_lo_t, lo_t) and np.allclose(est.fc_hi_t, hi_t)
    assert np.all((est.fc >= lo_t - 1e-6) & (est.fc <= hi_t + 1e-6))
    # a different law per leg gives different sets than the shared law at the same load
    one = FrictionEstimator(law.leg(0), np.full(6, 0.5), np.full(6, 10.0), (20.0, 450.0), T,
                            moving=True, pull_rate_per_s=20.0)
    one.step(np.zeros(6), np.ones(6), np.zeros(6), load)
    assert not np.allclose(one.fc_hi_t, est.fc_hi_t)
    assert np.allclose(one.fc_hi_t[0], est.fc_hi_t[0])


@pytest.mark.parametrize("moving", [True, False])
def test_p1_per_leg_estimates_stay_in_their_own_outer_set(moving):
    """P1 per leg: under any (seeded random, large) adaptation signal and load estimate, every
    leg's estimates stay inside that leg's Omega_max and viscous set, and reach its edges."""
    law = _law()
    rng = np.random.default_rng(6)
    est = FrictionEstimator(law, np.full(6, 50.0), np.full(6, 5e3), (0.0, 450.0), T,
                            moving=moving, pull_rate_per_s=20.0)
    est.reset(law.coulomb(42.6), law.viscous_ns_per_m)
    hit_lo = np.zeros(6, bool)
    hit_hi = np.zeros(6, bool)
    for _ in range(4000):
        s_ad = rng.normal(0.0, 1000.0, 6)
        sgn = np.sign(rng.normal(size=6))
        vel = rng.normal(0.0, 0.1, 6)
        load = np.abs(rng.normal(200.0, 400.0, 6))
        est.step(s_ad, sgn, vel, load)
        assert np.all(est.fc >= est.fc_lo_max) and np.all(est.fc <= est.fc_hi_max)
        assert np.all(est.fv >= est.fv_lo) and np.all(est.fv <= est.fv_hi)
        hit_lo |= np.isclose(est.fc, est.fc_lo_max)
        hit_hi |= np.isclose(est.fc, est.fc_hi_max)
    assert hit_lo.all() and hit_hi.all()
    assert np.allclose(est.fc_hi_max, law.coulomb_offset_n + law.slope_hi * 450.0)


# ---------------------------------------------------------------------------------------------
# controllers


@pytest.fixture(scope="module")
def per_leg_cfg():
    return load_config(sets=[_set(LEGS)])


def test_fair_start_and_both_estimators_use_the_per_leg_laws(per_leg_cfg):
    cfg = per_leg_cfg
    model = Model.from_config(cfg)
    ctx = context_from_config(cfg, model)
    s = np.array(SPREAD)
    fc0 = 94.0 * s + 0.204 * s * ctx.initial_load_n
    assert np.allclose(ctx.initial_fc_n, fc0)
    assert np.allclose(ctx.initial_fv_nspm, 142.8 * s)
    lmin, lmax = ctx.load_range_n
    from stewart_hil.trajectory import hold, tabulate

    tab = tabulate(hold(np.zeros(6), 0.05), model, T)
    for name in ("RJTSC", "RJSC", "PIDJSC"):
        ctrl = make_controller(name, cfg, model)
        ctrl.reset(tab)
        assert np.allclose(ctrl.est.fc, fc0) and np.allclose(ctrl.est.fv, 142.8 * s), name
        # the conservative estimator's fixed set (and the fast one's outer set) per leg
        assert np.allclose(ctrl.est.fc_lo_max, 94.0 * s + 0.19 * s * lmin), name
        assert np.allclose(ctrl.est.fc_hi_max, 94.0 * s + 0.22 * s * lmax), name
        assert np.allclose(ctrl.est.fv_hi, 155.0 * s), name
        d = ctrl.describe()["friction_law"]
        assert d["per_leg"] and d["coulomb_offset_n"] == pytest.approx(list(94.0 * s))


def test_equal_per_leg_laws_reproduce_the_one_law_exactly():
    """Six copies of the nominal law give the same controller output as the nominal law."""
    from stewart_hil.trajectory import hold, tabulate

    base = load_config()
    f = base["cylinder"]["friction"]
    leg = {k: f[k] for k in ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m",
                             "bounds")}
    legs = load_config(sets=[_set([leg] * 6)])
    model = Model.from_config(base)
    tab = tabulate(hold(np.zeros(6), 0.05), model, T)
    outs = []
    for cfg in (base, legs):
        ctrl = make_controller("RJTSC", cfg, model)
        ctrl.reset(tab)
        rng = np.random.default_rng(1)
        us = [ctrl.update(k, tab.y_d[min(k, len(tab.y_d) - 1)] + rng.normal(0, 1e-4, 6))
              for k in range(30)]
        outs.append((np.array(us), ctrl.est.fc.copy()))
    assert np.array_equal(outs[0][0], outs[1][0]) and np.array_equal(outs[0][1], outs[1][1])
