"""Run records and pacing helpers."""

import json

import numpy as np

from stewart_hil.runtime.pacing import Pacer
from stewart_hil.runtime.record import (RunRecord, leg_tracking_errors, percentiles, recover_csv,
                                        tracking_errors)


def test_record_writes_every_row_and_summary(tmp_path):
    rec = RunRecord(tmp_path, ["t", "x"], capacity=4, checkpoint_every=3)
    for k in range(10):  # outgrows its capacity
        r = rec.row()
        r[0] = k * 0.1
        r[1] = k
    rec.close({"note": "ok", "bad": float("nan")})
    rec.close({"again": True})  # idempotent
    lines = (tmp_path / "run.csv").read_text().splitlines()
    assert lines[0] == "t,x" and len(lines) == 11 and lines[-1].endswith(",9")
    summary = json.loads((tmp_path / "run.json").read_text())
    assert summary["rows"] == 10 and summary["bad"] is None and "again" not in summary
    assert not (tmp_path / "run.bin").exists()


def test_checkpoint_survives_a_killed_process(tmp_path):
    rec = RunRecord(tmp_path, ["t", "x"], capacity=100, checkpoint_every=5)
    for k in range(12):
        rec.row()[:] = (k, 2 * k)
    # the process dies here: no close(); the checkpointed rows are on disk
    out = recover_csv(tmp_path)
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (10, 2) and data[-1, 1] == 18


def test_tracking_errors_units():
    q_d = np.zeros((3, 6))
    q = np.zeros((3, 6))
    q[1, 0] = 0.001       # 1 mm surge
    q[2, 3] = np.radians(0.1)
    e = tracking_errors(q_d, q)
    assert e["surge"]["unit"] == "mm" and abs(e["surge"]["max_abs_error"] - 1.0) < 1e-12
    assert e["roll"]["unit"] == "deg" and abs(e["roll"]["max_abs_error"] - 0.1) < 1e-12
    assert percentiles(np.array([np.nan]))["p50"] is None


def test_leg_tracking_errors_per_leg_and_over_the_legs_in_mm():
    y_d = np.full((4, 6), 0.7)
    y = y_d.copy()
    y[:, 2] += [0.001, -0.001, 0.001, -0.001]   # leg 2: 1 mm rms, 1 mm max
    y[3, 5] += 0.003                            # leg 5: one 3 mm sample, rms 1.5 mm
    y[0, 0] = np.nan                            # a row without a measurement is left out
    g = leg_tracking_errors(y_d, y)
    assert g["unit"] == "mm"
    np.testing.assert_allclose(g["max_abs_error_legs"], [0, 0, 1, 0, 0, 3], atol=1e-9)
    np.testing.assert_allclose(g["rms_error_legs"], [0, 0, 1, 0, 0, np.sqrt(3)], atol=1e-9)
    assert abs(g["max_abs_error"] - 3.0) < 1e-9
    assert abs(g["rms_error"] - np.sqrt((1 + 3) / 6)) < 1e-9
    mask = np.array([True, True, True, False])
    assert abs(leg_tracking_errors(y_d, y, mask)["max_abs_error"] - 1.0) < 1e-9
    assert leg_tracking_errors(y_d[:0], y[:0])["rms_error"] is None


def test_pacer_deadlines_do_not_drift():
    p = Pacer(period=0.001, spin=0.0002)
    p.start(delay=0.0)
    deadlines = [p.wait()[0] for _ in range(50)]
    steps = np.diff(deadlines)
    # absolute schedule: every deadline is t0 + k T exactly (skips are whole periods)
    ks = np.rint((np.array(deadlines) - p.t0) / 0.001)
    np.testing.assert_allclose(np.array(deadlines), p.t0 + ks * 0.001, atol=1e-12)
    assert np.all(steps > 0)
