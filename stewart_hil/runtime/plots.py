"""PNG plots of a run: tracking errors and timing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stewart_hil.units import POSE_REPORT_UNITS, pose_to_report

DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def plot_tracking(path: Path, t: np.ndarray, q_d: np.ndarray, q: np.ndarray,
                  title: str = "") -> Path:
    plt = _plt()
    e = pose_to_report(q - q_d)
    fig, axes = plt.subplots(2, 3, figsize=(12, 6), sharex=True)
    for i, ax in enumerate(axes.T.ravel()):
        ax.plot(t, e[:, i], lw=0.8)
        ax.set_title(DOF[i])
        ax.set_ylabel(f"error [{POSE_REPORT_UNITS[i]}]")
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title or "tracking error (FK pose of the measured legs - desired pose)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_timing(path: Path, t: np.ndarray, series: dict[str, np.ndarray], period: float) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(len(series), 2, figsize=(12, 2.4 * len(series)), squeeze=False)
    for row, (name, v) in enumerate(series.items()):
        v_us = np.asarray(v) * 1e6
        axes[row, 0].plot(t, v_us, lw=0.5)
        axes[row, 0].set_ylabel(f"{name} [us]")
        axes[row, 0].axhline(period * 1e6, color="r", lw=0.6, ls="--")
        finite = v_us[np.isfinite(v_us)]
        if finite.size:
            axes[row, 1].hist(finite, bins=100, log=True)
        axes[row, 1].set_xlabel(f"{name} [us]")
        for ax in axes[row]:
            ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(f"timing per cycle (period {period * 1e3:.2f} ms, dashed)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
