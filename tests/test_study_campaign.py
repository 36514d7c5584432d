"""The campaign engine end to end on one local Ray (started once for this module): a small study
on a short motion, resume, rows for faults, errors and dead workers, kept and deleted run
directories, re-running a rig by hand, and nothing listening beyond loopback."""

from __future__ import annotations

import json
import os
import re
import sqlite3
import tempfile
from pathlib import Path

import pytest

from stewart_hil.cli import main
from stewart_hil.config import load_config
from stewart_hil.study.campaign import RunSpec, evaluate, execute, ray_session, run_campaign
from stewart_hil.study.store import RUN_COLUMNS, Store
from stewart_hil.study.uncertainty import draw, parameter_columns
from study_support import SHORT_SETS, descendants, is_loopback, listening_sockets, write_motion

pytestmark = pytest.mark.ray

SEED = 5
CONTROLLERS = ("RJTSC", "PIDJSC")


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for the module (two workers): every evaluate() below uses it."""
    with ray_session(cpus=2) as ray:
        yield ray


@pytest.fixture(scope="module")
def base_cfg():
    return load_config(sets=list(SHORT_SETS))


@pytest.fixture(scope="module")
def motion(tmp_path_factory):
    return write_motion(tmp_path_factory.mktemp("motion"))


def _run_dirs() -> set[str]:
    """The temporary run directories of this test session's processes (its Ray workers): a
    campaign running beside the tests on this machine has its own."""
    ours = {str(p) for p in descendants(os.getpid())}
    return {p for p in os.listdir(tempfile.gettempdir()) if p.startswith("stewart-hil-run-")
            and p[len("stewart-hil-run-"):].split("-", 1)[0] in ours}


@pytest.fixture(scope="module")
def study(local_ray, base_cfg, motion, tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    before = _run_dirs()
    ev, rep = run_campaign(base_cfg, out, rigs=2, seed=SEED, controllers=CONTROLLERS,
                           motions=(str(motion),))
    return out, ev, rep, before


def test_a_small_study_end_to_end(study, base_cfg):
    out, ev, rep, before = study
    assert (ev.ran, ev.skipped, ev.interrupted) == (4, 0, False)
    with Store(out) as st:
        rows = st.rows()
        meta = st.meta()
    assert len(rows) == 4 and {r["status"] for r in rows} == {"ok"}
    assert meta["seed"] == SEED and len(meta["config_hash"]) == 64
    for r in rows:
        assert set(RUN_COLUMNS) <= set(r)
        assert r["motion"] == "shortroll" and r["dof"] == "roll" and r["unit"] == "deg"
        assert 0.0 < r["max_abs_error"] < 1.0 and r["max_abs_error"] == r["e_roll_max"]
        for d in ("surge", "sway", "heave", "roll", "pitch", "yaw"):
            assert r[f"e_{d}_max"] >= r[f"e_{d}_rms"] > 0.0
        assert r["leg_max_mm"] >= max(r[f"leg{i}_rms_mm"] for i in range(6)) > 0.0
        assert r["fq_force_hf_rms_n"] > 0.0 and r["fq_samples"] > 100
        assert 0.0 < r["fq_force_peak_ratio"] < 1.0 and r["fq_saturated_cycles"] == 0
        assert r["fault"] == 0 and r["exit_code"] == 0 and r["wall_s"] > 0.0
        assert re.fullmatch(r"[0-9a-f]{64}", r["config_hash"]) and r["code_version"]
        assert r["cycles"] > r["evaluated_cycles"] > 0
        # every drawn parameter of the rig is in its row
        expected = parameter_columns(draw(base_cfg, SEED, r["rig_index"]))
        assert {k: r[k] for k in expected} == expected
    # the same rig gives the same configuration hash for every law; another rig another
    by_rig = {}
    for r in rows:
        by_rig.setdefault(r["rig_index"], set()).add(r["config_hash"])
    assert all(len(v) == 1 for v in by_rig.values()) and by_rig[0] != by_rig[1]
    # the report: files, and one cell per law
    data = json.loads((out / "report.json").read_text())
    assert data["runs"] == 4 and set(data["cells"]["shortroll"]) == set(CONTROLLERS)
    assert data["paired"]["shortroll"]["max_abs_error"]["RJTSC/PIDJSC"]["rigs"] == 2
    assert (out / "report.md").exists() and (out / "box-shortroll.png").stat().st_size > 5000
    # no run directory is kept: none in DIR, none left in the temporary directory
    assert not (out / "runs").exists()
    assert _run_dirs() <= before
    # other tools read the store
    n = sqlite3.connect(out / "campaign.sqlite").execute("SELECT COUNT(*) FROM runs").fetchone()
    assert n[0] == 4


def test_the_same_command_again_runs_only_what_is_missing(study, base_cfg, motion):
    out, _, _, _ = study
    with Store(out) as st:
        first = {r["run_key"]: r for r in st.rows()}
    ev, _ = run_campaign(base_cfg, out, rigs=2, seed=SEED, controllers=CONTROLLERS,
                         motions=(str(motion),))
    assert (ev.ran, ev.skipped) == (0, 4)
    ev, _ = run_campaign(base_cfg, out, rigs=3, seed=SEED, controllers=CONTROLLERS,
                         motions=(str(motion),))
    assert (ev.ran, ev.skipped) == (2, 4)            # only the new rig's two runs
    with Store(out) as st:
        rows = {r["run_key"]: r for r in st.rows()}
    assert len(rows) == 6 and all(rows[k] == v for k, v in first.items())
    assert {r["rig_index"] for r in rows.values()} == {0, 1, 2}


def test_a_resume_with_another_configuration_is_refused(study, base_cfg, motion):
    out, _, _, _ = study
    from stewart_hil.errors import ConfigError

    with pytest.raises(ConfigError, match="holds a campaign of seed 5"):
        run_campaign(base_cfg, out, rigs=2, seed=SEED + 1, controllers=CONTROLLERS,
                     motions=(str(motion),))
    with pytest.raises(ConfigError, match="another configuration"):
        run_campaign(base_cfg.with_overrides(["uncertainty.mass_kg.high=40"]), out, rigs=2,
                     seed=SEED, controllers=CONTROLLERS, motions=(str(motion),))


def test_a_change_of_one_laws_own_settings_refuses_only_that_laws_runs(study, motion, tmp_path):
    """The store was made with the default PIDJSC gains: with other PIDJSC defaults (a copy of
    config/ whose control.yaml has another PID kp) it still gives RJTSC's runs (nothing runs
    again), and refuses PIDJSC's, naming the key."""
    import shutil

    import yaml

    from stewart_hil.config.loader import config_dir
    from stewart_hil.errors import ConfigError

    out, _, _, _ = study
    root = tmp_path / "config"
    shutil.copytree(config_dir(), root)
    tree = yaml.safe_load((root / "control.yaml").read_text())
    tree["control"]["pid"]["kp"] = [500.0] * 6
    (root / "control.yaml").write_text(yaml.safe_dump(tree))
    other = load_config(sets=list(SHORT_SETS), root=root)
    assert other["control"]["pid"]["kp"] == [500.0] * 6
    ev, _ = run_campaign(other, out, rigs=2, seed=SEED, controllers=("RJTSC",),
                         motions=(str(motion),))
    assert (ev.ran, ev.skipped) == (0, 2)
    with pytest.raises(ConfigError, match=r"another configuration \(it differs at "
                                          r"control\.pid\.kp\)"):
        run_campaign(other, out, rigs=2, seed=SEED, controllers=CONTROLLERS,
                     motions=(str(motion),))


def test_any_rig_can_be_re_run_by_hand(study, motion, tmp_path):
    out, _, _, _ = study
    with Store(out) as st:
        row = next(r for r in st.rows() if r["rig_index"] == 1 and r["controller"] == "RJTSC")
    rig = out / "rigs" / "rig-0001.yaml"
    assert main(["sim", "--config", str(rig), "--trajectory", str(motion), "--controller",
                 "RJTSC", "--out", str(tmp_path / "sim"), "--no-live"]) == 0
    summary = json.loads((tmp_path / "sim" / "run.json").read_text())
    assert summary["tracking_errors"]["roll"]["max_abs_error"] == row["max_abs_error"]
    assert summary["force_quality"]["force_hf_rms_n"] == row["fq_force_hf_rms_n"]
    assert main(["compare", "--config", str(rig), "--controllers", "PIDJSC", "--motions",
                 str(motion), "--out", str(tmp_path / "cmp"), "--jobs", "1"]) == 0
    cmp = json.loads((tmp_path / "cmp" / "compare.json").read_text())
    with Store(out) as st:
        pid = next(r for r in st.rows() if r["rig_index"] == 1 and r["controller"] == "PIDJSC")
    assert cmp["results"]["PIDJSC"][str(motion)]["max_abs_error"] == pid["max_abs_error"]


def _spec(base_cfg, motion, text=None, overrides=(), controller="PIDJSC"):
    from stewart_hil.study.uncertainty import rig_config_text

    return RunSpec(0, text if text is not None else rig_config_text(base_cfg, SEED, 0),
                   controller, "shortroll", str(motion), motion.read_text(), tuple(overrides))


def test_faults_and_errors_are_rows_with_their_reason(local_ray, base_cfg, motion, tmp_path):
    fault = _spec(base_cfg, motion, overrides=("rig.mass_kg=3000",))      # the legs give way
    error = _spec(base_cfg, motion, text="rig:\n  mass_kg: -1.0\n")        # refused at start
    with Store(tmp_path) as st:
        ev = evaluate([fault, error], st, keep_runs=tmp_path / "runs")
        rows = {r["run_key"]: r for r in st.rows()}
    assert ev.ran == 2
    f, e = rows[fault.key], rows[error.key]
    assert f["status"] == "fault" and f["fault"] == 1 and "safe stop" in f["reason"].lower()
    assert f["exit_code"] == 1
    assert e["status"] == "error" and "ConfigError" in e["reason"] and "rig.mass_kg" in e["reason"]
    # keep_runs keeps the run directory of a run that ran
    kept = list((tmp_path / "runs").iterdir())
    assert len(kept) == 1 and (kept[0] / "run.json").exists()
    assert json.loads((kept[0] / "run.json").read_text())["fault"]


def test_a_dead_workers_task_is_retried_and_a_lost_task_is_a_row(local_ray, base_cfg, motion,
                                                                   tmp_path):
    marker = str(tmp_path / "crashed-once")

    def crash_once(spec, keep):
        import os as _os
        from pathlib import Path as _Path

        from stewart_hil.study.campaign import execute as _execute

        if not _Path(marker).exists():
            _Path(marker).write_text(str(_os.getpid()))
            _os._exit(3)                      # the worker process dies mid-task
        return _execute(spec, keep)

    def always_crash(spec, keep):
        import os as _os

        _os._exit(3)

    spec = _spec(base_cfg, motion)
    with Store(tmp_path / "a") as st:
        ev = evaluate([spec], st, runner=crash_once, max_retries=1)
        row = st.rows()[0]
    assert Path(marker).exists() and ev.ran == 1
    assert row["status"] == "ok" and row["node"].split(":")[1] != Path(marker).read_text()
    lost = _spec(base_cfg, motion, controller="RJTSC")
    with Store(tmp_path / "b") as st:
        evaluate([lost], st, runner=always_crash, max_retries=1)
        row = st.rows()[0]
    assert row["status"] == "error" and row["reason"].startswith("task lost after 2 attempts")
    assert row["run_key"] == lost.key and row["controller"] == "RJTSC"

    def raises(spec, keep):
        raise ValueError("a runner that raises")

    with Store(tmp_path / "c") as st:
        evaluate([lost], st, runner=raises, max_retries=1)
        row = st.rows()[0]
    assert row["status"] == "error" and row["reason"].startswith("the task raised")
    assert "a runner that raises" in row["reason"]


def test_execute_alone_matches_the_ray_task(study, base_cfg, motion):
    """The bare run (no Ray: what the bench measures Ray against) gives the same row."""
    out, _, _, _ = study
    with Store(out) as st:
        stored = next(r for r in st.rows() if r["rig_index"] == 0 and r["controller"] == "PIDJSC")
    row = execute(_spec(base_cfg, motion, text=(out / "rigs" / "rig-0000.yaml").read_text()))
    assert row["run_key"] == stored["run_key"]
    for k in ("max_abs_error", "fq_force_hf_rms_n", "leg_rms_mm", "config_hash", "status"):
        assert row[k] == stored[k], k


def test_nothing_listens_beyond_loopback(local_ray):
    socks = listening_sockets(descendants(os.getpid()))
    assert len(socks) >= 3, socks               # the GCS, the raylet, the workers: found
    beyond = [s for s in socks if not is_loopback(s[0])]
    assert not beyond, f"listening beyond loopback: {beyond}"
