"""`stewart-hil compare` over CAN against the virtual rig: the paper's bounds for RJTSC on its six
motions (rotation <= 0.1 deg, translation <= 0.7 mm, max over the evaluation window), and the
report's shape. Lockstep: the numbers are the same on a loaded machine.

What the comparison does *not* assert: that RJTSC's max error is at most half the better
baseline's on every motion. Measured with the default rig it holds on surge, sway and heave but
not on roll and pitch (see docs/control.md); the report records the ratios."""

import json

import pytest

from stewart_hil.compare import compare

pytest.importorskip("mujoco")
pytestmark = pytest.mark.slow

BOUND = {"deg": 0.1, "mm": 0.7}   # paper section 4.3


@pytest.fixture(scope="module")
def rjtsc(cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("compare-rjtsc")
    return out, compare(cfg, None, [], out, controllers=("RJTSC",),
                        motions=("roll", "pitch", "yaw", "surge", "sway", "heave"),
                        jobs=2, progress=False)


@pytest.mark.parametrize("motion", ["roll", "pitch", "yaw", "surge", "sway", "heave"])
def test_rjtsc_within_the_paper_bounds(rjtsc, motion):
    _, report = rjtsc
    r = report["results"]["RJTSC"][motion]
    assert not r["fault"], r["stop_reason"]
    assert r["evaluated_cycles"] > 2 * 0.8 / 0.4 / 0.00157   # at least two periods evaluated
    assert r["max_abs_error"] <= BOUND[r["unit"]], (motion, r["max_abs_error"], r["unit"])
    assert r["rms_error"] <= r["max_abs_error"]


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
    assert "| RJSC |" in (tmp_path / "compare.md").read_text()
    assert (tmp_path / "fig8_translation.png").stat().st_size > 10_000
    assert report["results"]["RJSC"]["heave"]["evaluated_cycles"] > 0
