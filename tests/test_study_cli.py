"""`stewart-hil campaign` refuses bad input in one line (exit 2) before any Ray starts, and
`campaign report DIR` reads a store."""

import pytest

from stewart_hil.cli import main
from stewart_hil.study.store import Store


@pytest.mark.parametrize("argv, where", [
    (["campaign", "--out", "X"], "--rigs: required"),
    (["campaign", "--rigs", "0", "--out", "X"], "--rigs: required"),
    (["campaign", "--rigs", "2"], "--out: required"),
    (["campaign", "--rigs", "2", "--out", "X", "--seed", "-1"], "--seed: -1: must be >= 0"),
    (["campaign", "--rigs", "2", "--out", "X", "--controllers", "LQR"],
     "--controllers: LQR: unknown controller"),
    (["campaign", "--rigs", "2", "--out", "X", "--motions", "twist"], "twist"),
    (["campaign", "--rigs", "2", "--out", "X", "--cpus", "2", "--address", "auto"],
     "--cpus: 2: applies to the local Ray only"),
    (["campaign", "--rigs", "2", "--out", "X", "--cpus", "0"], "--cpus: 0: must be >= 1"),
    (["campaign", "--rigs", "2", "--out", "X", "--set", "uncertainty.mass_kg.low=99"],
     "uncertainty.mass_kg.low"),
    (["campaign", "report"], "campaign report: DIR: missing"),
])
def test_bad_input_is_one_line(argv, where, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and where in err, err
    assert not (tmp_path / "X").exists()


def test_report_of_a_directory_without_a_store(tmp_path, capsys):
    assert main(["campaign", "report", str(tmp_path)]) == 2
    assert "no campaign store" in capsys.readouterr().err


def test_a_store_of_another_campaign_is_refused(tmp_path, capsys):
    with Store(tmp_path) as st:
        st.set_meta({"seed": 3, "config_hash": "0" * 64})
    assert main(["campaign", "--rigs", "1", "--seed", "4", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "campaign.sqlite" in err and "holds a campaign of seed 3" in err


def test_report_command_prints_and_writes(tmp_path, capsys):
    with Store(tmp_path) as st:
        st.set_meta({"seed": 1, "config_hash": "f" * 64, "created": "now"})
        for rig in range(3):
            st.put({"run_key": f"k{rig}", "rig_index": rig, "controller": "RJTSC",
                    "motion": "roll", "status": "ok", "dof": "roll", "unit": "deg",
                    "max_abs_error": 0.02 + 0.01 * rig, "fq_force_hf_rms_n": 70.0})
    assert main(["campaign", "report", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "Campaign report" in out and "RJTSC" in out
    assert (tmp_path / "report.md").exists() and (tmp_path / "box-roll.png").exists()
