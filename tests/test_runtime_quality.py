"""Force quality (stewart_hil/runtime/quality.py): the high-pass figures of known signals."""

import math

import numpy as np
import pytest

from stewart_hil.runtime.quality import force_limit, force_quality, middle, run_force_quality

T = 0.00157          # the paper's period: fs = 637 Hz
N = 4000
LIMIT = 3468.0


def _t(n=N):
    return np.arange(n) * T


def test_sine_above_cutoff_has_its_rms_and_frequency():
    t = _t()
    amp = np.array([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    slow = 500.0 * np.sin(2 * math.pi * 0.3 * t)[:, None] + 42.6     # tracking force + static load
    u = slow + amp[None, :] * np.sin(2 * math.pi * 60.0 * t)[:, None]
    y = 0.8 + 0.01 * np.sin(2 * math.pi * 0.3 * t)[:, None] \
        + 5e-6 * np.sin(2 * math.pi * 60.0 * t)[:, None] * np.ones(6)
    q = force_quality(u, y, T, LIMIT)
    expected = float(np.mean(amp)) / math.sqrt(2.0)                  # 24.7 N
    assert q["force_hf_rms_n"] == pytest.approx(expected, rel=0.01)
    assert q["force_hf_peak_hz"] == pytest.approx(60.0, abs=0.7)      # Welch bin 0.62 Hz
    assert q["motion_hf_rms_um"] == pytest.approx(5.0 / math.sqrt(2.0), rel=0.01)
    assert q["samples"] == N and q["cutoff_hz"] == 30.0 and q["order"] == 4
    # the unfiltered figures see the slow part
    assert q["force_ac_rms_n"] > 500.0 / math.sqrt(2.0)
    assert q["force_rms_n"] > q["force_ac_rms_n"]


def test_low_frequency_gives_nearly_nothing():
    t = _t()
    f = 2.0 / (N * T)                          # 0.32 Hz: two whole periods in the samples
    u = 1000.0 * np.sin(2 * math.pi * f * t)[:, None] * np.ones(6) + 42.6
    y = 0.8 + 0.05 * np.sin(2 * math.pi * f * t)[:, None] * np.ones(6)
    q = force_quality(u, y, T, LIMIT)
    assert q["force_hf_rms_n"] < 1e-3 * 1000.0
    assert q["motion_hf_rms_um"] < 1e-3 * 0.05 * 1e6
    assert q["force_ac_rms_n"] == pytest.approx(1000.0 / math.sqrt(2.0), rel=0.01)


def test_cutoff_and_order_are_parameters():
    t = _t()
    u = 10.0 * np.sin(2 * math.pi * 20.0 * t)[:, None] * np.ones(6)
    y = np.zeros_like(u)
    above = force_quality(u, y, T, LIMIT, cutoff_hz=10.0)
    below = force_quality(u, y, T, LIMIT, cutoff_hz=60.0, order=6)
    assert above["force_hf_rms_n"] == pytest.approx(10.0 / math.sqrt(2.0), rel=0.02)
    assert below["force_hf_rms_n"] < 0.01 * 10.0
    assert below["order"] == 6


def test_peak_ratio_and_saturated_cycles():
    u = np.zeros((100, 6))
    u[10, 2] = LIMIT
    u[20, 0] = -LIMIT
    u[20, 1] = LIMIT
    u[30, 4] = 0.5 * LIMIT
    q = force_quality(u, np.zeros_like(u), T, LIMIT)
    assert q["force_peak_n"] == LIMIT and q["force_peak_ratio"] == pytest.approx(1.0)
    assert q["saturated_cycles"] == 2          # rows 10 and 20, not 30


def test_too_few_samples_and_non_finite_rows():
    u = np.full((8, 6), 5.0)
    q = force_quality(u, np.zeros_like(u), T, LIMIT)
    assert q["force_hf_rms_n"] is None and q["force_peak_n"] == 5.0
    u = np.full((50, 6), 5.0)
    u[3, 1] = np.nan
    assert force_quality(u, np.zeros_like(u), T, LIMIT)["samples"] == 49
    e = force_quality(np.zeros((0, 6)), np.zeros((0, 6)), T, LIMIT)
    assert e["samples"] == 0 and e["force_peak_n"] is None


def test_bad_arguments():
    with pytest.raises(ValueError, match="samples"):
        force_quality(np.zeros((10, 6)), np.zeros((11, 6)), T, LIMIT)
    with pytest.raises(ValueError, match="force_limit_n"):
        force_quality(np.zeros((10, 6)), np.zeros((10, 6)), T, 0.0)
    with pytest.raises(ValueError, match="Nyquist"):
        force_quality(np.zeros((100, 6)), np.zeros((100, 6)), T, LIMIT, cutoff_hz=400.0)


def test_middle_takes_the_middle_of_the_window():
    mask = np.zeros(20, dtype=bool)
    mask[4:16] = True                           # 12 samples in the window
    m = middle(mask, 0.5)
    assert np.flatnonzero(m).tolist() == [7, 8, 9, 10, 11, 12]
    assert middle(mask, 1.0).tolist() == mask.tolist()
    assert not middle(np.zeros(5, dtype=bool)).any()
    with pytest.raises(ValueError):
        middle(mask, 0.0)


def test_run_force_quality_reads_the_configuration(cfg):
    n = 3000
    t = _t(n)
    window = np.zeros(n, dtype=bool)
    window[500:2500] = True
    u = 20.0 * np.sin(2 * math.pi * 65.0 * t)[:, None] * np.ones(6)
    u[:500] = 3000.0                            # outside the window: not seen
    y = np.zeros_like(u)
    q = run_force_quality(cfg, u, y, window)
    assert q["samples"] == 1000 and q["window_fraction"] == 0.5
    assert q["force_limit_n"] == pytest.approx(2.76 * 2 * math.pi / 0.005)
    assert q["force_limit_n"] == pytest.approx(force_limit(cfg))
    assert q["force_hf_rms_n"] == pytest.approx(20.0 / math.sqrt(2.0), rel=0.02)
    assert q["force_peak_ratio"] < 0.01
    assert run_force_quality(cfg, u, y, np.zeros(n, dtype=bool)) is None
    other = cfg.with_overrides(["quality.highpass_hz=80", "quality.window_fraction=1.0"])
    q2 = run_force_quality(other, u, y, window)
    assert q2["samples"] == 2000 and q2["force_hf_rms_n"] < 0.2 * q["force_hf_rms_n"]


def test_a_period_too_long_for_the_cutoff_gives_no_high_pass_figures(cfg):
    slow = cfg.with_overrides(["run.period_s=0.04"])            # Nyquist 12.5 Hz < 30 Hz
    n = 400
    u = 10.0 * np.sin(2 * math.pi * 5.0 * np.arange(n) * 0.04)[:, None] * np.ones(6)
    q = run_force_quality(slow, u, np.zeros_like(u), np.ones(n, dtype=bool))
    assert q["force_hf_rms_n"] is None and q["force_hf_peak_hz"] is None
    assert q["motion_hf_rms_um"] is None and "Nyquist" in q["note"]
    rows = middle(np.ones(n, dtype=bool), 0.5)
    assert q["force_peak_n"] == pytest.approx(float(np.max(np.abs(u[rows]))))
    assert q["samples"] == 200 and q["cutoff_hz"] == 30.0


def test_window_samples_gather_blocks_and_stay_bounded(cfg):
    from stewart_hil.runtime.quality import WindowSamples

    n = 2000
    t = _t(n)
    u = 20.0 * np.sin(2 * math.pi * 65.0 * t)[:, None] * np.ones(6)
    y = np.zeros_like(u)
    ws = WindowSamples(cfg)
    for a in range(0, n, 256):                       # the runtime's blocks
        ws.update(u[a:a + 256], y[a:a + 256])
    whole = run_force_quality(cfg, u, y, np.ones(n, dtype=bool))
    got = ws.result(cfg)
    assert got["force_hf_rms_n"] == whole["force_hf_rms_n"] and got["window_rows_dropped"] == 0
    small = WindowSamples(cfg.with_overrides(["quality.max_window_s=1.0"]))   # 636 rows
    small.update(u, y)
    r = small.result(cfg)
    assert small.rows == 636 and r["window_rows_dropped"] == n - 636 and r["samples"] == 318
    assert WindowSamples(cfg).result(cfg) is None
