"""The accuracy claims, on the full default protocol (config/identify.yaml) over CAN in lockstep
against the emulated rig, through the command itself:

- against the rig's default friction law (94 + 0.204 F_L, 142.8, times the spread of the cylinder
  it carries, with its Coulomb noise and its low-speed bump), a, b and Fv come back within 3 % and
  the true curve lies inside the derived moving bounds over the identified loads;
- the same against a rig with other true values (offset, slope, viscous, spread, low-speed bump
  and noise seed all changed): nothing of the paper is baked into the identification.

Each run is ~300 s of protocol (~45-60 s here); the two run as parallel processes (one core each).
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("mujoco")
pytestmark = pytest.mark.slow

DEFAULT: list[str] = []
OTHER = ["rig.friction.coulomb_offset_n=60", "rig.friction.coulomb_load_slope=0.30",
         "rig.friction.viscous_ns_per_m=200", "rig.single.cylinder_index=3",
         "rig.friction.stribeck_gain=0.25", "rig.friction.stribeck_velocity_mps=0.003",
         "rig.seed=7"]
TIMEOUT_S = 900


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    procs = {}
    for name, sets in (("default", DEFAULT), ("other", OTHER)):
        out = tmp_path_factory.mktemp(f"identify-{name}")
        cmd = [sys.executable, "-m", "stewart_hil.identify.cli", "--out", str(out), "--no-plots"]
        for s in sets:
            cmd += ["--set", s]
        procs[name] = (out, subprocess.Popen(cmd, stdout=subprocess.PIPE,
                                             stderr=subprocess.STDOUT, text=True))
    results = {}
    for name, (out, proc) in procs.items():
        try:
            text, _ = proc.communicate(timeout=TIMEOUT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        assert proc.returncode == 0, f"{name}: exit {proc.returncode}\n{text[-3000:]}"
        summary = json.loads((out / "identify.json").read_text())
        friction = yaml.safe_load((out / "friction.yaml").read_text())
        results[name] = (summary, friction, text)
    return results


@pytest.mark.parametrize("name", ["default", "other"])
def test_parameters_within_3_percent(runs, name):
    summary, friction, _ = runs[name]
    truth = summary["truth"]
    for key in ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m"):
        err = friction[key] / truth[key] - 1.0
        assert abs(err) < 0.03, f"{name}: {key} {friction[key]:.5g} vs truth {truth[key]:.5g} " \
                                f"({err * 100:+.2f} %)"


@pytest.mark.parametrize("name", ["default", "other"])
def test_true_curve_inside_the_moving_bounds(runs, name):
    summary, f, _ = runs[name]
    truth = summary["truth"]
    b = f["bounds"]
    lo_n, hi_n = f["fit"]["load_range_n"]
    loads = np.linspace(lo_n, hi_n, 200)
    true = truth["coulomb_offset_n"] + truth["coulomb_load_slope"] * loads
    lo = f["coulomb_offset_n"] + b["coulomb_slope_lo"] * loads
    hi = f["coulomb_offset_n"] + b["coulomb_slope_hi"] * loads
    assert np.all(lo <= true) and np.all(true <= hi), f"{name}: true Fc outside the bounds"
    assert b["viscous_lo_ns_per_m"] <= truth["viscous_ns_per_m"] <= b["viscous_hi_ns_per_m"]
    # and the bounds are informative: the slope band is at most +-15 % of the slope
    assert b["coulomb_slope_hi"] - b["coulomb_slope_lo"] < 0.3 * f["coulomb_load_slope"]


def test_truths_differ_and_both_runs_were_the_full_protocol(runs):
    d, o = runs["default"][0], runs["other"][0]
    for key in ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m"):
        assert abs(o["truth"][key] / d["truth"][key] - 1.0) > 0.2
    for s, _, text in runs.values():
        assert s["plan"]["strokes"] >= 150
        assert s["timing"]["simulated_s"] > 250
        assert "x real time" in text
