"""The campaign store (stewart_hil/study/store.py) and the report (stewart_hil/study/report.py) on
rows made here: no Ray, no runs."""

import json
import sqlite3

import numpy as np
import pytest

from stewart_hil.errors import ConfigError
from stewart_hil.study.report import (bootstrap_median, bootstrap_quantile, markdown, summarize,
                                      write_report)
from stewart_hil.study.store import RUN_COLUMNS, STORE_NAME, Store


def _row(key, rig, controller, motion="roll", status="ok", err=0.05, fq=50.0, **kw):
    r = {"run_key": key, "rig_index": rig, "controller": controller, "motion": motion,
         "status": status, "reason": "end of motion" if status == "ok" else "SAFE STOP",
         "dof": motion, "unit": "deg" if motion in ("roll", "pitch", "yaw") else "mm",
         "max_abs_error": err if status == "ok" else None, "fq_force_hf_rms_n": fq,
         "p_mass_kg": 25.0 + rig, "code_version": "v-test", "wall_s": 2.0}
    r.update(kw)
    return r


def test_store_rows_columns_and_wal(tmp_path):
    with Store(tmp_path) as st:
        assert st.put(_row("a", 0, "RJTSC", p_friction_spread_0=1.02, extra_text="x"))
        assert not st.put(_row("a", 0, "RJTSC", err=9.0))      # a key once: kept as it was
        assert st.put(_row("b", 1, "RJTSC"))
        assert st.keys() == {"a", "b"} and st.count() == 2
        rows = st.rows()
        assert rows[0]["max_abs_error"] == 0.05 and rows[0]["p_friction_spread_0"] == 1.02
        assert rows[1]["p_friction_spread_0"] is None           # a column added later
        assert set(RUN_COLUMNS) <= set(rows[0])
        st.set_meta({"seed": 3, "config_hash": "abc"})
        assert st.meta() == {"seed": 3, "config_hash": "abc"}
        st.put_rig(0, {"p_mass_kg": 25.0}, "rig: {}\n")
    # another tool reads it with plain sqlite3, in WAL mode
    db = sqlite3.connect(tmp_path / STORE_NAME)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == 2
    assert json.loads(db.execute("SELECT params FROM rigs").fetchone()[0]) == {"p_mass_kg": 25.0}


def test_store_refuses_bad_column_names_and_files(tmp_path):
    with Store(tmp_path) as st:
        with pytest.raises(ValueError):
            st.put({"run_key": "x", "bad name; DROP TABLE runs": 1})
        assert st.count() == 0
    (tmp_path / "junk").mkdir()
    (tmp_path / "junk" / STORE_NAME).write_text("not a database, " * 100)
    with pytest.raises(ConfigError, match="not a campaign store"):
        Store(tmp_path / "junk")


def test_error_rows_can_be_deleted_for_a_retry(tmp_path):
    with Store(tmp_path) as st:
        st.put(_row("a", 0, "RJTSC"))
        st.put(_row("b", 0, "RJSC", status="error"))
        assert st.error_keys() == {"b"}
        st.delete(st.error_keys())
        assert st.keys() == {"a"}


def test_bootstrap_interval_holds_the_median():
    rng = np.random.default_rng(0)
    r = rng.lognormal(0.0, 0.3, size=101)
    med, lo, hi = bootstrap_median(r, 2000, 0.95, np.random.default_rng(1))
    assert med == pytest.approx(float(np.median(r)))
    assert lo < med < hi and hi - lo < 0.3
    assert bootstrap_median(np.array([2.0]), 100, 0.95, rng) == (2.0, 2.0, 2.0)
    lo9, hi9 = bootstrap_quantile(r, 0.9, 2000, 0.95, np.random.default_rng(1))
    assert lo9 < float(np.quantile(r, 0.9)) < hi9 and lo9 > med
    assert bootstrap_quantile(np.array([3.0]), 0.9, 100, 0.95, rng) == (3.0, 3.0)


def _cfg():
    from stewart_hil.config import load_config
    return load_config()


def test_summary_statistics_bounds_and_paired_ratios():
    cfg = _cfg()
    rows = []
    for rig in range(10):
        a = 0.01 * (rig + 1)                     # RJTSC: 0.01 .. 0.10 deg
        rows.append(_row(f"t{rig}", rig, "RJTSC", err=a, fq=80.0))
        rows.append(_row(f"p{rig}", rig, "PIDJSC", err=2 * a, fq=20.0))
    rows.append(_row("f", 10, "RJTSC", status="fault"))
    rep = summarize(rows, cfg)
    cell = rep["cells"]["roll"]["RJTSC"]
    assert cell["runs"] == 11 and cell["ok"] == 10 and cell["faults"] == 1
    errs = [0.01 * (i + 1) for i in range(10)]
    assert cell["max_abs_error"]["median"] == pytest.approx(np.median(errs))
    assert cell["max_abs_error"]["p90"] == pytest.approx(np.percentile(errs, 90))
    assert cell["max_abs_error"]["max"] == pytest.approx(0.10)
    lo, hi = cell["max_abs_error"]["median_interval"]
    assert lo < np.median(errs) < hi and 0.01 <= lo and hi <= 0.10
    assert cell["max_abs_error"]["p90_interval"][1] <= 0.10
    # within 0.1 deg: all ten ok runs of 11 (the fault is not within); 0.3 deg the same
    assert cell["within"]["rjtsc"] == pytest.approx(10 / 11)
    pid = rep["cells"]["roll"]["PIDJSC"]
    assert pid["within"]["rjtsc"] == pytest.approx(0.5)         # 0.02 .. 0.20: five <= 0.1
    p = rep["paired"]["roll"]["max_abs_error"]["RJTSC/PIDJSC"]
    assert p["rigs"] == 10 and p["median"] == pytest.approx(0.5) and p["win_rate"] == 1.0
    assert p["low"] == pytest.approx(0.5) and p["high"] == pytest.approx(0.5)
    q = rep["paired"]["roll"]["fq_force_hf_rms_n"]["RJTSC/PIDJSC"]
    assert q["median"] == pytest.approx(4.0) and q["win_rate"] == 0.0
    md = markdown(rep)
    assert "| roll | RJTSC | 11 | 1 | 0 |" in md and "| roll | RJTSC/PIDJSC | 10 | 0.5 |" in md
    # bounds are configuration
    wide = summarize(rows, cfg.with_overrides(["study.bounds.rjtsc.rotation_deg=0.05"]))
    assert wide["cells"]["roll"]["RJTSC"]["within"]["rjtsc"] == pytest.approx(5 / 11)


def test_an_interval_does_not_move_when_another_law_joins_the_store():
    # every figure's bootstrap draws from a generator of its own (the seed and the figure's
    # name): adding a variant's rows leaves the other figures' intervals as they were
    cfg = _cfg()
    rng = np.random.default_rng(3)
    rows = []
    for rig in range(40):
        rows.append(_row(f"t{rig}", rig, "RJTSC", err=float(rng.uniform(0.01, 0.1)), fq=80.0))
        rows.append(_row(f"p{rig}", rig, "PIDJSC", err=float(rng.uniform(0.01, 0.1)), fq=20.0))
    before = summarize(rows, cfg)
    more = rows + [_row(f"r{rig}", rig, "RJSC", err=float(rng.uniform(0.01, 0.1)), fq=50.0)
                   for rig in range(40)]
    after = summarize(more, cfg)
    pair = "RJTSC/PIDJSC"
    b, a = (r["paired"]["roll"]["max_abs_error"][pair] for r in (before, after))
    assert (b["low"], b["high"]) == (a["low"], a["high"]) and b["low"] < b["high"]
    cb, ca = (r["cells"]["roll"]["RJTSC"]["max_abs_error"] for r in (before, after))
    assert cb["median_interval"] == ca["median_interval"]
    assert cb["p90_interval"] == ca["p90_interval"]


def test_write_report_files(tmp_path):
    cfg = _cfg()
    with Store(tmp_path) as st:
        for rig in range(4):
            for c, e in (("RJTSC", 0.03), ("RJSC", 0.2)):
                st.put(_row(f"{c}{rig}", rig, c, err=e * (1 + 0.1 * rig)))
                st.put(_row(f"{c}s{rig}", rig, c, motion="surge", err=10 * e))
    rep = write_report(tmp_path, cfg)
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["runs"] == 16 and data["motions"] == ["roll", "surge"]
    assert data["cells"]["surge"]["RJSC"]["unit"] == "mm"
    assert (tmp_path / "report.md").read_text().startswith("# Campaign report")
    for m in ("roll", "surge"):
        assert (tmp_path / f"box-{m}.png").stat().st_size > 5000
    assert rep["plots"] == ["box-roll.png", "box-surge.png"]
    with pytest.raises(ConfigError, match="no campaign store"):
        write_report(tmp_path / "nothing", cfg)


def test_run_directories_of_dead_workers_are_swept(tmp_path):
    import os
    import subprocess

    from stewart_hil.study.campaign import sweep_run_dirs

    gone = subprocess.Popen(["true"])
    gone.wait()
    alive = subprocess.Popen(["sleep", "30"])
    try:
        for pid in (gone.pid, os.getpid(), alive.pid):
            (tmp_path / f"stewart-hil-run-{pid}-abc").mkdir()
        (tmp_path / "stewart-hil-run-notapid").mkdir()
        assert sweep_run_dirs(tmp_path) == 1
        left = sorted(p.name for p in tmp_path.iterdir())
        assert left == sorted([f"stewart-hil-run-{os.getpid()}-abc",
                               f"stewart-hil-run-{alive.pid}-abc", "stewart-hil-run-notapid"])
    finally:
        alive.kill()
        alive.wait()
