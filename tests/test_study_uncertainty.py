"""The uncertainty model (config/uncertainty.yaml, stewart_hil/study/uncertainty.py) and the
rigid-body check of the configuration: draws reproducible, inside their ranges, valid rigs."""

import math
import zlib

import numpy as np
import pytest
import yaml

from stewart_hil.cli import main
from stewart_hil.config import load_config
from stewart_hil.config.schema import triangle_violation
from stewart_hil.errors import ConfigError
from stewart_hil.study.uncertainty import (distributions, draw, parameter_columns, rig_config,
                                           rig_config_text)


def _err(**kw):
    with pytest.raises(ConfigError) as ei:
        load_config(**kw)
    msg = str(ei.value)
    assert "\n" not in msg
    return msg


# --- the rigid-body check ----------------------------------------------------------------------

@pytest.mark.parametrize("key", ["rig.inertia_kgm2", "platform.inertia_kgm2"])
@pytest.mark.parametrize("moments", [[0.39, 0.47, 0.88], [0.9, 0.3, 0.3], [0.1, 0.5, 0.3]])
def test_inertia_must_be_a_rigid_body(key, moments):
    msg = _err(sets=[f"{key}={moments}"])
    assert msg.startswith(f"--set {key}: {key}: no rigid body") and "A + B >= C" in msg


def test_inertia_on_the_triangle_edge_is_a_body():
    cfg = load_config(sets=["rig.inertia_kgm2=[0.25,0.5,0.75]"])     # a thin plate: A + B = C
    assert cfg.get("rig.inertia_kgm2") == [0.25, 0.5, 0.75]
    assert triangle_violation([0.25, 0.5, 0.75]) is None
    assert triangle_violation([0.0, 0.5, 0.5]) is not None


def test_invalid_inertia_in_a_file_names_the_file(tmp_path):
    p = tmp_path / "rig.yaml"
    p.write_text("rig:\n  inertia_kgm2: [0.39, 0.47, 0.88]\n")
    assert _err(user_file=p).startswith(f"{p}: rig.inertia_kgm2: no rigid body")


def test_sim_refuses_an_impossible_body_in_one_line(capsys):
    assert main(["sim", "--set", "rig.inertia_kgm2=[0.39,0.47,0.88]"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "rig.inertia_kgm2" in err and "Traceback" not in err


# --- the uncertainty section -------------------------------------------------------------------

def test_every_entry_draws_a_rig_key(cfg):
    keys = [d.key for d in distributions(cfg)]
    for k in ("rig.mass_kg", "rig.inertia_kgm2", "rig.com_offset_m", "rig.joint_error_m",
              "rig.rotor_inertia_factor", "rig.velocity_noise_mps", "rig.friction.spread",
              "rig.friction.coulomb_offset_n", "rig.friction.coulomb_load_slope",
              "rig.friction.viscous_ns_per_m", "rig.friction.stribeck_gain",
              "rig.friction.stribeck_velocity_mps", "rig.friction.noise_fraction",
              "rig.friction.noise_time_s"):
        assert k in keys


@pytest.mark.parametrize("sets, where", [
    (["uncertainty.mass_kg.dist=gaussian"], "uncertainty.mass_kg.dist: must be one of"),
    (["uncertainty.mass_kg.low=40"], "uncertainty.mass_kg.low: low 40.0 exceeds high 37.5"),
    (["uncertainty.mass_kg.low=-1"], "uncertainty.mass_kg.low: -1 lies outside what rig.mass_kg"),
    (["uncertainty.friction.spread.high=[1,2]"], "uncertainty.friction.spread.high: expected 6"),
    (["uncertainty.mass_kg.high=[30, 40]"], "uncertainty.mass_kg.high: expected a number"),
    (["uncertainty.mass_kg.high=heavy"], "uncertainty.mass_kg.high: expected a number"),
    (["uncertainty.friction.stribeck_velocity_mps.low=0"],
     "uncertainty.friction.stribeck_velocity_mps.low: a loguniform range needs low > 0"),
    (["uncertainty.inertia_kgm2.low=[0.1,0.1,2.0]", "uncertainty.inertia_kgm2.high=[0.2,0.2,3.0]"],
     "uncertainty.inertia_kgm2.low: no rigid body"),
    (["uncertainty.mass_kg.spread=3"], "uncertainty.mass_kg.spread: unknown key"),
    (["uncertainty.payload_kg.dist=uniform"], "uncertainty.payload_kg.dist: unknown key"),
])
def test_bad_uncertainty_is_one_line_naming_the_key(sets, where):
    assert where in _err(sets=sets)


def test_bad_uncertainty_in_a_file(tmp_path):
    p = tmp_path / "u.yaml"
    p.write_text("uncertainty:\n  friction:\n    spread: {dist: normal, low: 1.2, high: 0.8}\n")
    assert _err(user_file=p).startswith(f"{p}: uncertainty.friction.spread.low: low")


def test_draws_are_reproducible_and_independent_of_the_study_size(cfg):
    a = draw(cfg, 3, 7)
    b = draw(load_config(), 3, 7)
    assert a == b
    assert draw(cfg, 3, 8) != a and draw(cfg, 4, 7) != a
    # changing one entry leaves every other key's draws alone
    other = cfg.with_overrides(["uncertainty.mass_kg.high=40"])
    c = draw(other, 3, 7)
    assert c["rig.mass_kg"] != a["rig.mass_kg"]
    assert {k: v for k, v in c.items() if k != "rig.mass_kg"} == \
           {k: v for k, v in a.items() if k != "rig.mass_kg"}


def test_draws_lie_in_their_ranges_and_are_rigid_bodies(cfg):
    dists = distributions(cfg)
    inertia = next(d for d in dists if d.key == "rig.inertia_kgm2")
    seen_redraw = False
    for i in range(200):
        d = draw(cfg, 11, i)
        for dist in dists:
            v = np.atleast_1d(np.asarray(d[dist.key], dtype=float))
            lo = np.broadcast_to(dist.low, v.shape)
            hi = np.broadcast_to(dist.high, v.shape)
            assert np.all(v >= lo) and np.all(v <= hi), (i, dist.key, v)
        assert triangle_violation(d["rig.inertia_kgm2"]) is None
        assert 0 <= d["rig.seed"] < 2**31 - 1
        # the box holds invalid bodies too: some draw must have been redrawn
        first = np.random.default_rng([11, i, zlib.crc32(b"rig.inertia_kgm2")]).uniform(
            inertia.low, inertia.high)
        seen_redraw |= triangle_violation(first.tolist()) is not None
    assert seen_redraw


def test_normal_entries_are_centred_with_a_quarter_width_sigma(cfg):
    x = np.array([draw(cfg, 5, i)["rig.friction.coulomb_offset_n"] for i in range(400)])
    assert abs(x.mean() - 94.0) < 1.0                          # sigma 7 N / sqrt(400) = 0.35 N
    assert 5.5 < x.std() < 7.5                                 # truncated at 2 sigma: 0.88 x 7 N
    assert x.min() >= 80.0 and x.max() <= 108.0


def test_fixed_keeps_the_configured_value(cfg):
    c = cfg.with_overrides(["uncertainty.mass_kg.dist=fixed", "rig.mass_kg=31.5"])
    assert "rig.mass_kg" not in draw(c, 0, 0)
    assert rig_config(c, 0, 0)["rig"]["mass_kg"] == 31.5


def test_parameter_columns(cfg):
    cols = parameter_columns(draw(cfg, 1, 2))
    assert {"p_mass_kg", "p_inertia_kgm2_2", "p_friction_spread_5", "p_seed"} <= set(cols)
    assert all(isinstance(v, float) and math.isfinite(v) for v in cols.values())


def test_a_drawn_rig_is_a_complete_configuration_file(tmp_path, cfg):
    base = cfg.with_overrides(["run.move_to_start_s=0.6"])
    text = rig_config_text(base, 2, 5, "rig 5 of seed 2")
    assert text.startswith("# rig 5 of seed 2\n")
    p = tmp_path / "rig-0005.yaml"
    p.write_text(text)
    loaded = load_config(p)
    values = draw(base, 2, 5)
    for k, v in values.items():
        assert loaded.get(k) == v                                # exact: YAML keeps every bit
    assert loaded.get("run.move_to_start_s") == 0.6             # the campaign's settings travel
    assert set(yaml.safe_load(text)) == {"rig", "run"}          # and nothing else differs
