"""`stewart-hil compare` over CAN against the virtual rig: the paper's bounds for RJTSC on its six
motions (rotation <= 0.1 deg, translation <= 0.7 mm, max over the evaluation window), and the
report's shape. Lockstep: the numbers are the same on a loaded machine.

What the comparison does *not* assert: that RJTSC's max error is at most half the better
baseline's on every motion. Measured with the default rig it holds on surge, sway and heave but
not on roll and pitch (see docs/control.md); the report records the ratios.

The identified friction laws (config/identified/virtual-rig.yaml, the per-leg laws that
`identify-friction --cylinders all` found on this rig) against the nominal law: what friction
compensation acts on, each leg's own tracking, must be no worse on every motion, and one
cylinder's law on every leg (the paper's protocol on a rig whose cylinders differ) must be worse
there: the check can tell a right law from a wrong one. The task-space (pose) errors are not
asserted to be no worse: on roll, pitch and surge they are not on this rig as assembled,
because the nominal law's per-leg errors happen to offset the rigid-body model error of two legs
(docs/friction-identification.md, "Compare"; tools/friction_study.py)."""

import json
from pathlib import Path

import pytest
import yaml

from stewart_hil.compare import MOTIONS, compare
from stewart_hil.config import load_config

pytest.importorskip("mujoco")
pytestmark = pytest.mark.slow

BOUND = {"deg": 0.1, "mm": 0.7}   # paper section 4.3
IDENTIFIED = Path(__file__).resolve().parents[1] / "config" / "identified" / "virtual-rig.yaml"


@pytest.fixture(scope="module")
def rjtsc(cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare-rjtsc")
    return out, compare(cfg, None, [], out, controllers=("RJTSC",), motions=MOTIONS,
                        jobs=2, progress=False)


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    out = tmp_path_factory.mktemp("compare-identified")
    cfg = load_config(str(IDENTIFIED))
    assert len(cfg["cylinder"]["friction"]["legs"]) == 6
    return compare(cfg, str(IDENTIFIED), [], out, controllers=("RJTSC",), motions=MOTIONS,
                   jobs=2, progress=False)


@pytest.fixture(scope="module")
def one_law(tmp_path_factory):
    """Cylinder 0's identified law, bounds included, on every leg (the paper's protocol)."""
    out = tmp_path_factory.mktemp("compare-one-law")
    leg0 = yaml.safe_load((IDENTIFIED.parent / "virtual-rig-friction.yaml").read_text())["legs"][0]
    f = out / "one-law.yaml"
    f.write_text(yaml.safe_dump({"cylinder": {"friction": {**leg0, "legs": []}}}))
    return compare(load_config(str(f)), str(f), [], out, controllers=("RJTSC",),
                   motions=("roll", "heave"), jobs=2, progress=False)


@pytest.mark.parametrize("motion", ["roll", "pitch", "yaw", "surge", "sway", "heave"])
def test_rjtsc_within_the_paper_bounds(rjtsc, motion):
    _, report = rjtsc
    r = report["results"]["RJTSC"][motion]
    assert not r["fault"], r["stop_reason"]
    assert r["evaluated_cycles"] > 2 * 0.8 / 0.4 / 0.00157   # at least two periods evaluated
    assert r["max_abs_error"] <= BOUND[r["unit"]], (motion, r["max_abs_error"], r["unit"])
    assert r["rms_error"] <= r["max_abs_error"]


@pytest.mark.parametrize("motion", MOTIONS)
def test_identified_laws_track_every_leg_no_worse_than_the_nominal_law(rjtsc, identified, motion):
    nom = rjtsc[1]["results"]["RJTSC"][motion]
    idf = identified["results"]["RJTSC"][motion]
    assert not idf["fault"], idf["stop_reason"]
    assert idf["legs"]["unit"] == "mm"
    assert idf["legs"]["rms_error"] <= nom["legs"]["rms_error"], (motion, idf["legs"], nom["legs"])
    # and still within the paper's bounds in task space
    assert idf["max_abs_error"] <= BOUND[idf["unit"]], (motion, idf["max_abs_error"])


@pytest.mark.parametrize("motion", ["roll", "heave"])
def test_one_cylinders_law_on_every_leg_tracks_the_legs_worse(rjtsc, one_law, motion):
    nom = rjtsc[1]["results"]["RJTSC"][motion]["legs"]["rms_error"]
    one = one_law["results"]["RJTSC"][motion]["legs"]["rms_error"]
    assert one > nom, (motion, one, nom)


def test_report_files_and_keys(cfg, tmp_path):
    report = compare(cfg, None, [], tmp_path, controllers=("RJSC", "PIDJSC"), motions=("heave",),
                     jobs=2, progress=False)
    data = json.loads((tmp_path / "compare.json").read_text())
    assert data["period_s"] == pytest.approx(0.00157)
    for c in ("RJSC", "PIDJSC"):
        r = data["results"][c]["heave"]
        assert r["unit"] == "mm" and r["max_abs_error"] > 0 and not r["fault"]
        assert data["controller_settings"][c]["name"] == c
    assert data["rig"]["mass_kg"] == cfg["rig"]["mass_kg"]
    md = (tmp_path / "compare.md").read_text()
    assert "| RJSC |" in md and "Leg (joint-space) tracking error" in md
    legs = data["results"]["RJSC"]["heave"]["legs"]
    assert len(legs["rms_error_legs"]) == 6 and legs["max_abs_error"] == max(
        legs["max_abs_error_legs"])
    assert (tmp_path / "fig8_translation.png").stat().st_size > 10_000
    assert report["results"]["RJSC"]["heave"]["evaluated_cycles"] > 0
    fq = data["results"]["RJSC"]["heave"]["force_quality"]
    assert fq["cutoff_hz"] == cfg["quality"]["highpass_hz"] and fq["force_hf_rms_n"] > 0
    assert fq["samples"] == round(report["results"]["RJSC"]["heave"]["evaluated_cycles"] / 2)
    assert "Force quality" in md and " N @ " in md
