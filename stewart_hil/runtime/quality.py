"""Force quality of a run: what a tracking result costs the motors (docs/study.md, "Force quality").

The robust laws run in a limit cycle by design (their boundary layer beyond the linear
sampled-loop limit, ``control.*.layer_gain_fraction``): the leg forces carry a 55-65 Hz
oscillation that a max-error score does not see, and real hardware pays for in heat, noise and
wear. The figures here put it next to the tracking error:

- the rms of each leg force above ``cutoff_hz`` (a Butterworth high-pass of ``order``, applied
  forward and backward: zero phase), averaged over the legs, N; and the frequency of the largest
  peak of its spectrum (Welch, the legs' spectra averaged), Hz;
- the same high-pass on the leg positions: the legs' motion above the cutoff, um rms;
- the total rms of the leg forces (averaged over the legs; also about each leg's mean, the static
  load removed) and the peak |force| against the force limit, and the cycles in which any leg's
  command sits at that limit.

A pure function over arrays (no config, no files): the caller chooses the samples (the middle
half of a run's evaluated window, :func:`middle`) and passes the period and the limit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

F64 = NDArray[np.float64]

#: A command within this fraction of the limit counts as saturated (the laws clip exactly at the
#: limit; the record holds the clipped value printed to 9 significant digits).
SATURATION_TOLERANCE = 1e-6


def middle(mask: ArrayLike, fraction: float = 0.5) -> NDArray[np.bool_]:
    """The middle ``fraction`` of the True samples of ``mask`` (the evaluated window), as a mask
    of the same length: the rows a force-quality figure is taken over. Empty if ``mask`` is."""
    m = np.asarray(mask, dtype=bool)
    idx = np.flatnonzero(m)
    out = np.zeros(m.shape, dtype=bool)
    if idx.size == 0:
        return out
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    n = idx.size
    keep = max(1, int(round(n * fraction)))
    start = (n - keep) // 2
    out[idx[start:start + keep]] = True
    return out


def highpass(x: ArrayLike, period_s: float, cutoff_hz: float, order: int = 4) -> F64:
    """``x`` (samples along axis 0, period ``period_s``) through a zero-phase Butterworth
    high-pass at ``cutoff_hz`` of ``order`` (``scipy.signal.sosfiltfilt``)."""
    from scipy import signal

    fs = 1.0 / float(period_s)
    if not 0.0 < cutoff_hz < 0.5 * fs:
        raise ValueError(f"cutoff {cutoff_hz} Hz must lie between 0 and the Nyquist frequency "
                         f"{0.5 * fs:g} Hz")
    sos = signal.butter(int(order), float(cutoff_hz), btype="highpass", fs=fs, output="sos")
    return np.asarray(signal.sosfiltfilt(sos, np.asarray(x, dtype=float), axis=0))


def _min_samples(order: int) -> int:
    """sosfiltfilt's default padding needs more samples than 3 * (2 * sections + 1)."""
    sections = (int(order) + 1) // 2
    return 3 * (2 * sections + 1) + 1


def force_quality(u: ArrayLike, y: ArrayLike, period_s: float, force_limit_n: float,
                  cutoff_hz: float = 30.0, order: int = 4) -> dict[str, Any]:
    """Force-quality figures of leg forces ``u`` (N) and leg positions ``y`` (m), both of shape
    (samples, legs), sampled every ``period_s`` (s), with the command limit ``force_limit_n`` (N).

    Returns (None for a figure that cannot be computed: too few finite samples):

    - ``force_hf_rms_n``: rms of each leg's high-passed force, averaged over the legs, N;
    - ``force_hf_peak_hz``: the frequency of the largest peak of the high-passed force's
      spectrum (Welch, the legs' power spectra averaged), Hz;
    - ``motion_hf_rms_um``: as ``force_hf_rms_n`` for the leg positions, um;
    - ``force_rms_n``: rms of each leg's force (not filtered), averaged over the legs, N;
    - ``force_ac_rms_n``: as ``force_rms_n`` about each leg's mean (the static load removed), N;
    - ``force_peak_n`` and ``force_peak_ratio``: max |u| and max |u| / ``force_limit_n``;
    - ``saturated_cycles``: samples in which any leg's |u| is at the limit;
    - ``samples``, ``cutoff_hz``, ``order``: what the figures were taken over.
    """
    from scipy import signal

    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if y.ndim == 1:
        y = y[:, None]
    if u.shape[0] != y.shape[0]:
        raise ValueError(f"u and y must have as many samples: {u.shape[0]} != {y.shape[0]}")
    if not force_limit_n > 0.0:
        raise ValueError(f"force_limit_n must be > 0, got {force_limit_n!r}")
    ok = np.all(np.isfinite(u), axis=1) & np.all(np.isfinite(y), axis=1)
    u, y = u[ok], y[ok]
    n = int(u.shape[0])
    out: dict[str, Any] = {"samples": n, "cutoff_hz": float(cutoff_hz), "order": int(order),
                           "force_hf_rms_n": None, "force_hf_peak_hz": None,
                           "motion_hf_rms_um": None, "force_rms_n": None,
                           "force_ac_rms_n": None, "force_peak_n": None,
                           "force_peak_ratio": None, "saturated_cycles": None}
    if n == 0:
        return out
    peak = float(np.max(np.abs(u)))
    out["force_rms_n"] = float(np.mean(np.sqrt(np.mean(u ** 2, axis=0))))
    out["force_ac_rms_n"] = float(np.mean(np.std(u, axis=0)))
    out["force_peak_n"] = peak
    out["force_peak_ratio"] = peak / float(force_limit_n)
    at_limit = np.abs(u) >= float(force_limit_n) * (1.0 - SATURATION_TOLERANCE)
    out["saturated_cycles"] = int(np.sum(np.any(at_limit, axis=1)))
    if n < _min_samples(order):
        return out
    uh = highpass(u, period_s, cutoff_hz, order)
    yh = highpass(y, period_s, cutoff_hz, order)
    out["force_hf_rms_n"] = float(np.mean(np.sqrt(np.mean(uh ** 2, axis=0))))
    out["motion_hf_rms_um"] = float(np.mean(np.sqrt(np.mean(yh ** 2, axis=0)))) * 1e6
    f, pxx = signal.welch(uh, fs=1.0 / float(period_s), nperseg=min(n, 1024), axis=0)
    p = np.mean(pxx, axis=1)
    if p.size and math.isfinite(float(np.max(p))) and float(np.max(p)) > 0.0:
        out["force_hf_peak_hz"] = float(f[int(np.argmax(p))])
    return out


def force_limit(cfg: "Config") -> float:
    """The level the laws clip the leg forces at: the motor's peak torque as a leg force times
    ``control.force_fraction`` (N; 3468 N on the default cylinder)."""
    from stewart_hil.units import Scaling

    torque = cfg["cylinder"]["motor"]["peak_torque_nm"]
    peak = float(Scaling.from_config(cfg).torque_to_force(torque))
    return peak * float(cfg["control"]["force_fraction"])


def run_force_quality(cfg: "Config", u: ArrayLike, y: ArrayLike,
                      window: ArrayLike) -> dict[str, Any] | None:
    """:func:`force_quality` of a run's record: ``u`` and ``y`` (cycles, 6) over the middle
    ``quality.window_fraction`` of the evaluated ``window`` (a boolean per cycle), with the
    cutoff and order of ``quality.*``; None for a run without an evaluated window. A period
    whose Nyquist frequency does not exceed the cutoff has no content above it to measure: the
    high-pass figures are None then (``note`` says why), the others are given."""
    q = cfg["quality"]
    rows = middle(window, float(q["window_fraction"]))
    if not rows.any():
        return None
    period = float(cfg["run"]["period_s"])
    cutoff = float(q["highpass_hz"])
    nyquist = 0.5 / period
    measurable = cutoff < nyquist
    out = force_quality(np.asarray(u)[rows], np.asarray(y)[rows], period, force_limit(cfg),
                        cutoff_hz=cutoff if measurable else 0.5 * nyquist,
                        order=int(q["highpass_order"]))
    if not measurable:
        for k in ("force_hf_rms_n", "force_hf_peak_hz", "motion_hf_rms_um"):
            out[k] = None
        out["cutoff_hz"] = cutoff
        out["note"] = (f"quality.highpass_hz {cutoff:g} Hz is not below the Nyquist frequency "
                       f"{nyquist:g} Hz of run.period_s: nothing above it to measure")
    out["window_fraction"] = float(q["window_fraction"])
    out["force_limit_n"] = force_limit(cfg)
    return out


class WindowSamples:
    """The evaluated window's leg forces and positions, gathered block by block as a run goes
    (the runtime keeps no whole record in memory): at most ``quality.max_window_s`` of them
    (bounded memory: 12 floats a cycle), then :meth:`result` gives :func:`run_force_quality`
    over their middle ``quality.window_fraction``. A longer window is measured over its first
    ``max_window_s`` (``window_rows_dropped`` counts the rest)."""

    def __init__(self, cfg: "Config") -> None:
        period = float(cfg["run"]["period_s"])
        self.max_rows = max(1, int(float(cfg["quality"]["max_window_s"]) / period))
        self._u: list[np.ndarray] = []
        self._y: list[np.ndarray] = []
        self.rows = 0
        self.dropped = 0

    def update(self, u: np.ndarray, y: np.ndarray) -> None:
        """Append window rows: ``u``, ``y`` of shape (rows, 6), copied."""
        take = min(int(u.shape[0]), self.max_rows - self.rows)
        if take > 0:
            self._u.append(np.array(u[:take], dtype=float))
            self._y.append(np.array(y[:take], dtype=float))
            self.rows += take
        self.dropped += int(u.shape[0]) - max(take, 0)

    def result(self, cfg: "Config") -> dict[str, Any] | None:
        if self.rows == 0:
            return None
        u = np.concatenate(self._u)
        y = np.concatenate(self._y)
        out = run_force_quality(cfg, u, y, np.ones(u.shape[0], dtype=bool))
        if out is not None:
            out["window_rows_dropped"] = self.dropped
        return out
