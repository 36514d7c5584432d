"""``identify-friction --cylinders``: the protocol once per cylinder (in-process rig carrying that
cylinder's true friction), one friction.yaml with a law per leg, includable as it is, and the
controllers picking the per-leg laws up. A tiny protocol (two weights, three speeds): it checks
the path and that different cylinders give different laws, not the accuracy (the full protocol's
accuracy is test_identify_accuracy.py's, per cylinder the same run)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError
from stewart_hil.identify.cylinders import parse_cylinders, summary_law

pytest.importorskip("mujoco")

TINY = ["identify.weights_kg=[10, 60]", "identify.velocities_mps=[0.02, 0.1, 0.24]",
        "identify.repeats=[1]", "identify.measure_s=0.6", "can.log_format=log"]
LAW = ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m")


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from stewart_hil.identify.cli import main

    out = tmp_path_factory.mktemp("identify-cylinders")
    argv = ["--out", str(out), "--cylinders", "0,3"]
    for s in TINY:
        argv += ["--set", s]
    assert main(argv) == 0
    return out, yaml.safe_load((out / "friction.yaml").read_text()), \
        json.loads((out / "identify.json").read_text())


def test_two_cylinders_give_two_different_per_leg_laws_near_their_truths(run):
    out, f, summary = run
    cfg = load_config()
    spread = cfg["rig"]["friction"]["spread"]
    legs = f["legs"]
    assert len(legs) == len(cfg["can"]["node_ids"]) == 6
    truths = {c["index"]: c["truth"] for c in summary["cylinders"]}
    assert sorted(truths) == [0, 3]
    for i in (0, 3):
        rf = cfg["rig"]["friction"]
        assert truths[i]["coulomb_offset_n"] == pytest.approx(rf["coulomb_offset_n"] * spread[i])
        # a tiny protocol: a and b to a few %, Fv (the hard one) to ~15 %
        for k, rel in zip(LAW, (0.08, 0.08, 0.20)):
            assert legs[i][k] == pytest.approx(truths[i][k], rel=rel), (i, k)
        assert set(legs[i]) == {*LAW, "bounds"}
    # the rig's cylinders 0 and 3 differ by 15 % (spread 1.06 vs 0.92): so do the laws
    for k in LAW:
        if k != "viscous_ns_per_m":
            assert legs[0][k] / legs[3][k] == pytest.approx(spread[0] / spread[3], rel=0.08), k
        assert abs(legs[0][k] / legs[3][k] - 1.0) > 0.07, k
    # the legs not run carry the configured law, and say so
    nominal = cfg["cylinder"]["friction"]
    for i in (1, 2, 4, 5):
        assert legs[i]["coulomb_offset_n"] == nominal["coulomb_offset_n"]
        assert legs[i]["bounds"] == nominal["bounds"]
    st = f["fit"]["legs"]
    assert [s["identified"] for s in st] == [True, False, False, True, False, False]
    assert [s["node_id"] for s in st] == cfg["can"]["node_ids"]
    assert st[0]["points"] > 0 and "stderr" in st[3]


def test_outputs_per_cylinder(run):
    out, f, summary = run
    for i in (0, 3):
        d = out / f"cylinder-{i}"
        for name in ("friction.yaml", "summary.md", "samples.csv", "friction.png",
                     "windows.png"):
            assert (d / name).stat().st_size > 0, (i, name)
        single = yaml.safe_load((d / "friction.yaml").read_text())
        assert single["coulomb_offset_n"] == f["legs"][i]["coulomb_offset_n"]
    md = (out / "summary.md").read_text()
    assert "| 0 | 1 |" in md and "| 3 | 4 |" in md          # cylinder, node id
    assert "legs [1, 2, 4, 5]: not identified" in md


def test_summary_law_holds_every_identified_legs_band(run):
    _, f, _ = run
    s, b = f, f["bounds"]
    for i in f["fit"]["identified_legs"]:
        g = f["legs"][i]
        F = np.linspace(*f["fit"]["legs"][i]["bound_loads_n"], 20)
        lo_leg = g["coulomb_offset_n"] + g["bounds"]["coulomb_slope_lo"] * F
        # below every leg's band, unless that needs a negative slope (the configuration allows
        # b_lo >= 0 only): then b_lo is 0, the nearest it can get
        below = s["coulomb_offset_n"] + b["coulomb_slope_lo"] * F <= lo_leg + 1e-6
        assert np.all(below) or b["coulomb_slope_lo"] == 0.0
        assert np.all(s["coulomb_offset_n"] + b["coulomb_slope_hi"] * F
                      >= g["coulomb_offset_n"] + g["bounds"]["coulomb_slope_hi"] * F - 1e-6)
        assert b["viscous_lo_ns_per_m"] <= g["bounds"]["viscous_lo_ns_per_m"]
        assert b["viscous_hi_ns_per_m"] >= g["bounds"]["viscous_hi_ns_per_m"]


def test_friction_yaml_is_includable_and_the_controllers_use_the_per_leg_laws(run, tmp_path):
    from stewart_hil.control import make_controller
    from stewart_hil.model import Model

    out, f, _ = run
    user = tmp_path / "user.yaml"
    user.write_text(f"cylinder: {{friction: {{include: {out / 'friction.yaml'}}}}}\n")
    cfg = load_config(user)
    legs = cfg["cylinder"]["friction"]["legs"]
    assert [g["coulomb_offset_n"] for g in legs] == [g["coulomb_offset_n"] for g in f["legs"]]
    model = Model.from_config(cfg)
    a = np.array([g["coulomb_offset_n"] for g in f["legs"]])
    slope = np.array([g["coulomb_load_slope"] for g in f["legs"]])
    hi = np.array([g["bounds"]["coulomb_slope_hi"] for g in f["legs"]])
    fv = np.array([g["viscous_ns_per_m"] for g in f["legs"]])
    for name in ("RJTSC", "RJSC", "PIDJSC"):
        ctrl = make_controller(name, cfg, model)
        ctrl.reset()
        load0 = ctrl.ctx.initial_load_n
        assert np.allclose(ctrl.est.fc, a + slope * load0), name
        assert np.allclose(ctrl.est.fv, fv), name
        assert np.allclose(ctrl.est.fc_hi_max, a + hi * ctrl.ctx.load_range_n[1]), name
        assert ctrl.describe()["friction_law"]["per_leg"]
    assert ctrl.est.fc[0] != ctrl.est.fc[3]


def test_parse_cylinders():
    cfg = load_config()
    assert parse_cylinders("all", cfg) == [0, 1, 2, 3, 4, 5]
    assert parse_cylinders("0, 3,5,3", cfg) == [0, 3, 5]
    for bad in ("6", "x", "1,-2", ""):
        with pytest.raises(ConfigError, match="--cylinders"):
            parse_cylinders(bad, cfg)


def test_summary_law_by_hand():
    leg = {"bounds": {"coulomb_slope_lo": 0.19, "coulomb_slope_hi": 0.21,
                      "viscous_lo_ns_per_m": 140.0, "viscous_hi_ns_per_m": 150.0}}
    a = {**leg, "coulomb_offset_n": 100.0, "coulomb_load_slope": 0.2, "viscous_ns_per_m": 145.0}
    b = {"coulomb_offset_n": 80.0, "coulomb_load_slope": 0.2, "viscous_ns_per_m": 125.0,
         "bounds": {"coulomb_slope_lo": 0.19, "coulomb_slope_hi": 0.21,
                    "viscous_lo_ns_per_m": 120.0, "viscous_hi_ns_per_m": 130.0}}
    s = summary_law([a, b], [(100.0, 500.0), (100.0, 500.0)])
    assert s["coulomb_offset_n"] == 90.0 and s["viscous_ns_per_m"] == 135.0
    # leg b at 100 N: 80 + 19 = 99 = 90 + 0.09 * 100; leg a at 100 N: 100 + 21 = 121 = 90 + 0.31 F
    assert s["bounds"]["coulomb_slope_lo"] == pytest.approx(0.09)
    assert s["bounds"]["coulomb_slope_hi"] == pytest.approx(0.31)
    assert s["bounds"]["viscous_lo_ns_per_m"] == 120.0
    assert s["bounds"]["viscous_hi_ns_per_m"] == 150.0
