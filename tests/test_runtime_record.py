"""Run records (streamed through a shared-memory ring to run.bin by a writer process), their
incremental statistics, and pacing helpers."""

import json
import os
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from stewart_hil.runtime.pacing import Pacer
from stewart_hil.runtime.record import (
    Distribution,
    RunRecord,
    export_csv,
    leg_tracking_errors,
    percentiles,
    read_rows,
    recover_csv,
    tracking_errors,
)
from stewart_hil.spool import Spool


def test_record_streams_every_row_and_writes_the_summary(tmp_path):
    blocks = []
    rec = RunRecord(tmp_path, ["t", "x"], on_block=lambda b: blocks.append(b.copy()), block=3,
                    ring_rows=6)
    for k in range(20):  # wraps the ring three times
        r = rec.row()
        r[0] = k * 0.1
        r[1] = k
    rec.close({"note": "ok", "bad": float("nan")})
    rec.close({"again": True})  # idempotent
    lines = (tmp_path / "run.csv").read_text().splitlines()
    assert lines[0] == "t,x" and len(lines) == 21 and lines[-1].endswith(",19")
    summary = json.loads((tmp_path / "run.json").read_text())
    assert summary["rows"] == 20 and summary["bad"] is None and "again" not in summary
    cols, rows = read_rows(tmp_path)
    assert cols == ["t", "x"] and np.array_equal(rows[:, 1], np.arange(20))
    # every row went to on_block exactly once, in order, in blocks of 3 (the rest at close)
    got = np.concatenate(blocks)
    assert np.array_equal(got[:, 1], np.arange(20)) and [len(b) for b in blocks[:6]] == [3] * 6


def test_without_text_only_the_binary_record_and_export_on_request(tmp_path):
    rec = RunRecord(tmp_path, ["a", "b"])
    for k in range(5):
        rec.row()[:] = (k, -k)
    rec.close({}, text=False)
    assert not (tmp_path / "run.csv").exists()
    assert json.loads((tmp_path / "run.json").read_text())["record"]["csv"] is False
    out = export_csv(tmp_path)
    assert np.loadtxt(out, delimiter=",", skiprows=1).tolist() == [[k, -k] for k in range(5)]


def test_a_killed_process_leaves_every_row_it_began_before(tmp_path):
    """The producer is SIGKILLed without closing: the writer process drains what was published
    (every row before the last one begun) and ends."""
    code = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {os.getcwd()!r})
        from stewart_hil.runtime.record import RunRecord
        rec = RunRecord({str(tmp_path)!r}, ["t", "x"], ring_rows=4, block=2)
        for k in range(12):
            rec.row()[:] = (k, 2 * k)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    p = subprocess.run([sys.executable, "-c", code], timeout=60)
    assert p.returncode == -signal.SIGKILL
    for _ in range(200):                     # the orphaned writer finishes on its own
        if (tmp_path / "run.bin").stat().st_size >= 11 * 16:
            break
        import time
        time.sleep(0.02)
    out = recover_csv(tmp_path)
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data.shape == (11, 2) and data[-1, 1] == 20


def test_a_dead_writer_loses_nothing(tmp_path):
    sp = Spool(tmp_path / "x.bin", 4, capacity=8, poll_s=0.01)
    os.kill(sp._proc.pid, signal.SIGKILL)
    sp._proc.wait()
    for k in range(50):                      # the ring fills: the producer writes itself
        sp.put(k.to_bytes(4, "little"))
    sp.close()
    data = (tmp_path / "x.bin").read_bytes()
    assert [int.from_bytes(data[i:i + 4], "little") for i in range(0, len(data), 4)] == \
        list(range(50)) and sp.stalls > 0


def test_distribution_percentiles_within_one_bin():
    rng = np.random.default_rng(3)
    x = rng.exponential(200e-6, size=20000)
    d = Distribution(resolution=1e-6, limit=0.01)
    for chunk in np.array_split(x, 7):
        d.update(chunk)
    p = d.percentiles(1e6)
    exact = percentiles(x, 1e6)
    assert p["max"] == exact["max"] and abs(p["mean"] - exact["mean"]) < 1e-9
    assert abs(p["p50"] - exact["p50"]) <= 1.0 and abs(p["p99"] - exact["p99"]) <= 1.0
    assert Distribution().percentiles()["p50"] is None


def test_tracking_errors_units():
    q_d = np.zeros((3, 6))
    q = np.zeros((3, 6))
    q[1, 0] = 0.001       # 1 mm surge
    q[2, 3] = np.radians(0.1)
    e = tracking_errors(q_d, q)
    assert e["surge"]["unit"] == "mm" and abs(e["surge"]["max_abs_error"] - 1.0) < 1e-12
    assert e["roll"]["unit"] == "deg" and abs(e["roll"]["max_abs_error"] - 0.1) < 1e-12
    assert abs(e["surge"]["rms_error"] - np.sqrt(1 / 3)) < 1e-12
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


@pytest.mark.parametrize("n", [1, 255, 256, 1000])
def test_block_statistics_equal_the_whole_array_ones(tmp_path, n):
    """The incremental pose/leg statistics (blocks of 256 rows) give the whole-array maxima
    exactly and the rms to rounding."""
    from stewart_hil.runtime.record import LegErrors, PoseErrors

    rng = np.random.default_rng(n)
    e = rng.normal(0, 1e-4, size=(n, 6))
    e[rng.random(n) < 0.05, 1] = np.nan
    acc, legs = PoseErrors(), LegErrors()
    for a in range(0, n, 256):
        acc.update(e[a:a + 256])
        legs.update(e[a:a + 256])
    whole = tracking_errors(np.zeros_like(e), e)
    from stewart_hil.units import pose_to_report
    r = pose_to_report(e)
    for i, (dof, v) in enumerate(acc.result().items()):
        ei = r[:, i][np.isfinite(r[:, i])]
        assert v["max_abs_error"] == float(np.max(np.abs(ei))) == whole[dof]["max_abs_error"]
        assert v["rms_error"] == pytest.approx(float(np.sqrt(np.mean(ei ** 2))), rel=1e-14)
    assert legs.result()["max_abs_error"] == leg_tracking_errors(np.zeros_like(e), e)[
        "max_abs_error"]


def test_pacer_deadlines_do_not_drift():
    p = Pacer(period=0.001, spin=0.0002)
    p.start(delay=0.0)
    deadlines = [p.wait()[0] for _ in range(50)]
    steps = np.diff(deadlines)
    # absolute schedule: every deadline is t0 + k T exactly (skips are whole periods)
    ks = np.rint((np.array(deadlines) - p.t0) / 0.001)
    np.testing.assert_allclose(np.array(deadlines), p.t0 + ks * 0.001, atol=1e-12)
    assert np.all(steps > 0)


def test_pacer_spin_adapts_to_the_measured_oversleep():
    """The spin covers the QUANTILE of the last WINDOW oversleeps plus GUARD, capped at
    run.spin_s, and starts at the cap until EVERY wake-ups are measured."""
    p = Pacer(period=0.001, spin=0.0002)
    assert p.spin == 0.0002
    rng = np.random.default_rng(3)
    over = rng.uniform(0.0, 40e-6, p.WINDOW)
    for k, o in enumerate(over):
        p._oversleep(float(o))
        assert p._due == ((k + 1) % p.EVERY == 0)     # estimated before the next sleep
        if p._due:
            p._estimate()
        if k + 1 < p.EVERY:
            assert p.spin == 0.0002
    expect = np.sort(over)[int(p.WINDOW * p.QUANTILE / 100.0)] + p.GUARD
    assert p.spin == pytest.approx(expect, rel=1e-12)
    assert p.spin < 0.0002
    for _ in range(p.WINDOW):                  # a machine that oversleeps more than the cap
        p._oversleep(1e-3)
    p.wait()                                   # the due estimate comes first
    assert p.spin == 0.0002 and not p._due
    fixed = Pacer(period=0.001, spin=0.0002, adaptive=False)
    fixed.start(delay=0.0)
    for _ in range(3 * fixed.EVERY):
        fixed.wait()
    assert fixed.spin == 0.0002 and fixed._n == 0
    assert 0.0 <= fixed.spun <= fixed.k * 0.001      # spun time is accounted, within the run


@pytest.mark.parametrize("tolerance, expect_us", [(0.0, 110.0), (50e-6, 60.0), (500e-6, 0.0)])
def test_pacer_spin_tolerance_takes_the_accepted_lateness_off_the_spin(tolerance, expect_us):
    """run.spin_tolerance_s: the spin covers only the part of the quantile's wake-up beyond the
    lateness accepted there (never below zero, never above run.spin_s)."""
    p = Pacer(period=0.001, spin=0.0002, tolerance=tolerance)
    for _ in range(p.WINDOW):
        p._oversleep(100e-6)                 # every wake-up 100 us late: quantile 100 us
    p._estimate()
    assert p.spin == pytest.approx(expect_us * 1e-6, abs=1e-12)


def test_the_cpu_latency_request_is_held_until_released(tmp_path, monkeypatch):
    """run.realtime.cpu_latency_us: the value goes to the PM QoS file as the kernel reads it
    (a native int32) and the file stays open (the request lasts as long as it is open) until
    release_realtime's helper closes it; a second request replaces the first."""
    import struct

    from stewart_hil.runtime import pacing

    qos = tmp_path / "cpu_dma_latency"
    qos.write_bytes(b"")
    monkeypatch.setattr(pacing, "CPU_LATENCY_PATH", str(qos))
    def held() -> int:
        return sum(1 for fd in os.listdir("/proc/self/fd")
                   if os.path.realpath(f"/proc/self/fd/{fd}") == os.path.realpath(qos))

    ok, detail = pacing._request_cpu_latency(25)
    assert ok and str(qos) in detail and "25 us" in detail
    assert held() == 1 and qos.read_bytes() == struct.pack("=i", 25)
    ok, _ = pacing._request_cpu_latency(0)
    assert ok and held() == 1 and qos.read_bytes() == struct.pack("=i", 0)   # replaced
    pacing._release_cpu_latency()
    assert held() == 0 and "fd" not in pacing._CPU_LATENCY
    pacing._release_cpu_latency()                        # idempotent


def test_a_cpu_latency_request_the_process_may_not_make_is_reported(tmp_path, monkeypatch):
    from stewart_hil.runtime import pacing

    missing = tmp_path / "no" / "cpu_dma_latency"
    monkeypatch.setattr(pacing, "CPU_LATENCY_PATH", str(missing))
    ok, detail = pacing._request_cpu_latency(0)
    assert not ok and str(missing) in detail and "fd" not in pacing._CPU_LATENCY


def test_the_cpu_latency_setting_is_validated():
    from stewart_hil.config import load_config
    from stewart_hil.errors import ConfigError

    assert load_config(None, ["run.realtime.cpu_latency_us=null"])[
        "run"]["realtime"]["cpu_latency_us"] is None
    assert load_config()["run"]["realtime"]["cpu_latency_us"] == 0
    with pytest.raises(ConfigError) as ei:
        load_config(None, ["run.realtime.cpu_latency_us=-5"])
    assert "run.realtime.cpu_latency_us" in str(ei.value) and "\n" not in str(ei.value)
