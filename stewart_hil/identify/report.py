"""The outputs of an identification: friction.yaml, a summary (Markdown and rich), the points and
samples as CSV, and the plots (friction against velocity in the manner of the paper's Fig. 5, the
Coulomb level against the load with the moving bounds, and the measuring windows)."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml

from stewart_hil.identify.analysis import (
    COLUMNS,
    PHASE_CRUISE,
    FitResult,
    Point,
    Recording,
)
from stewart_hil.identify.protocol import Plan

PARAMS = (("coulomb_offset_n", "Coulomb offset a", "N"),
          ("coulomb_load_slope", "Coulomb load slope b", "-"),
          ("viscous_ns_per_m", "viscous Fv", "N s/m"))


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


# ---------------------------------------------------------------------------------------------
# friction.yaml


def write_friction_yaml(path: Path, fit: FitResult, header: str = "") -> Path:
    """friction.yaml: the keys of ``cylinder.friction`` (so ``cylinder: {friction: {include:
    friction.yaml}}`` works as it is) plus the statistics under ``fit``."""
    lines = ["# Identified friction law of the cylinder (stewart-hil identify-friction).",
             "# Use it as: cylinder: {friction: {include: friction.yaml}}"]
    if header:
        lines += [f"# {h}" for h in header.splitlines()]
    text = "\n".join(lines) + "\n" + yaml.safe_dump(fit.friction_yaml(), sort_keys=False,
                                                     default_flow_style=None, width=100)
    path.write_text(text)
    return path


# ---------------------------------------------------------------------------------------------
# tables


def parameter_rows(fit: FitResult, truth: dict[str, float] | None = None
                   ) -> list[list[str]]:
    b = fit.bounds
    bounds = {"coulomb_offset_n": "",
              "coulomb_load_slope": f"[{b['coulomb_slope_lo']:.4f}, {b['coulomb_slope_hi']:.4f}]",
              "viscous_ns_per_m": f"[{b['viscous_lo_ns_per_m']:.1f}, "
                                  f"{b['viscous_hi_ns_per_m']:.1f}]"}
    rows = []
    for key, name, unit in PARAMS:
        val = getattr(fit, key)
        lo, hi = fit.ci[key]
        fmt = "{:.4f}" if key == "coulomb_load_slope" else "{:.2f}"
        row = [name, unit, fmt.format(val), fmt.format(fit.stderr[key]),
               f"[{fmt.format(lo)}, {fmt.format(hi)}]", bounds[key]]
        if truth is not None:
            t = truth[key]
            row += [fmt.format(t), f"{(val / t - 1.0) * 100:+.2f} %" if t else "-"]
        rows.append(row)
    return rows


def parameter_header(fit: FitResult, truth: bool) -> list[str]:
    h = ["parameter", "unit", "value", "std err", f"{fit.confidence * 100:g} % CI", "bounds"]
    if truth:
        h += ["rig truth", "error"]
    return h


def point_rows(points: Sequence[Point], fit: FitResult | None) -> list[list[str]]:
    rows = []
    for q in points:
        model = fit.model(q.velocity_mps, q.load_n) if (fit is not None and q.valid) else math.nan
        rows.append([str(q.stroke + 1), f"{q.weight_kg:g}", f"{q.v_cmd_mps:+.4f}",
                     f"{q.velocity_mps:+.4f}", f"{q.duration_s:.2f}", f"{q.friction_n:+.2f}",
                     f"{float(model):+.2f}", f"{q.friction_n - float(model):+.2f}",
                     "fit" if q.used else (q.note or "slow" if q.valid else q.note or "invalid")])
    return rows


POINT_HEADER = ["stroke", "weight kg", "v cmd m/s", "v m/s", "window s", "F_f N", "model N",
                "residual N", "used"]


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def summary_markdown(plan: Plan, fit: FitResult, info: dict[str, Any],
                     truth: dict[str, float] | None = None) -> str:
    p = plan.protocol
    used = sum(q.used for q in fit.points)
    lines = [
        "# Friction identification",
        "",
        f"Model (2) with a load-dependent Coulomb term: F_f = sgn(v) (a + b F_L) + Fv v, "
        f"F_L = (weight + {p.moving_mass_kg:g} kg) x {p.gravity_mps2:g} m/s^2.",
        "",
        _md_table(parameter_header(fit, truth is not None), parameter_rows(fit, truth)),
        "",
        f"- points: {used} fitted of {len(fit.points)} strokes "
        f"(|v| >= {p.fit.min_velocity_mps:g} m/s, valid window); "
        f"residual RMS {fit.residual_rms_n:.2f} N",
        f"- loads {fit.load_range_n[0]:.0f}-{fit.load_range_n[1]:.0f} N, speeds "
        f"{fit.velocity_range_mps[0]:.3f}-{fit.velocity_range_mps[1]:.3f} m/s",
        f"- moving bounds: [a + {fit.bounds['coulomb_slope_lo']:.4f} F_L, "
        f"a + {fit.bounds['coulomb_slope_hi']:.4f} F_L] "
        f"(slope margin {fit.slope_margin:.4f} = max over the loads "
        f"{fit.bound_loads_n[0]:.0f}-{fit.bound_loads_n[1]:.0f} N of "
        f"(h + |lack of fit|)/F_L, h the {fit.bound_sigma:g}-sigma band of a + b F_L); viscous "
        f"[{fit.bounds['viscous_lo_ns_per_m']:.1f}, {fit.bounds['viscous_hi_ns_per_m']:.1f}] "
        f"N s/m",
    ]
    for k, v in info.items():
        lines.append(f"- {k}: {v}")
    for w in fit.warnings:
        lines.append(f"- **warning**: {w}")
    lines += ["", "## Low-speed deviation (measured over model, fraction of Fc)", "",
              _md_table(["speed m/s", "direction", "points", "fitted", "excess"],
                        [[f"{d['speed_mps']:g}", f"{d['direction']:+d}", str(d["points"]),
                          "yes" if d["fitted"] else "no",
                          f"{d['excess_over_model'] * 100:+.2f} %"] for d in fit.low_speed]),
              "", "## Points", "", _md_table(POINT_HEADER, point_rows(fit.points, fit)), ""]
    return "\n".join(lines)


def print_summary(fit: FitResult, truth: dict[str, float] | None = None,
                  console: Any = None) -> None:
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    table = Table(title="friction: F_f = sgn(v) (a + b F_L) + Fv v")
    cols = ["parameter", f"value +- {fit.confidence * 100:g} % CI", "moving bounds"]
    if truth is not None:
        cols += ["rig truth", "error"]
    for h in cols:
        table.add_column(h, justify="left" if h == "parameter" else "right", no_wrap=True)
    b = fit.bounds
    for key, name, fmt, bnd in (
            ("coulomb_offset_n", "a [N]", "{:.2f}", ""),
            ("coulomb_load_slope", "b [-]", "{:.4f}",
             f"[{b['coulomb_slope_lo']:.4f}, {b['coulomb_slope_hi']:.4f}]"),
            ("viscous_ns_per_m", "Fv [N s/m]", "{:.2f}",
             f"[{b['viscous_lo_ns_per_m']:.1f}, {b['viscous_hi_ns_per_m']:.1f}]")):
        val = getattr(fit, key)
        half = (fit.ci[key][1] - fit.ci[key][0]) / 2.0
        row = [name, f"{fmt.format(val)} +- {fmt.format(half)}", bnd]
        if truth is not None:
            row += [fmt.format(truth[key]), f"{(val / truth[key] - 1.0) * 100:+.2f} %"
                    if truth[key] else "-"]
        table.add_row(*row)
    console.print(table)
    used = sum(q.used for q in fit.points)
    console.print(f"{used} of {len(fit.points)} points fitted, residual RMS "
                  f"{fit.residual_rms_n:.2f} N; loads {fit.load_range_n[0]:.0f}-"
                  f"{fit.load_range_n[1]:.0f} N, speeds {fit.velocity_range_mps[0]:.3f}-"
                  f"{fit.velocity_range_mps[1]:.3f} m/s")
    for w in fit.warnings:
        console.print(f"[yellow]warning:[/yellow] {w}")


# ---------------------------------------------------------------------------------------------
# CSV


def write_points_csv(path: Path, points: Sequence[Point]) -> Path:
    with open(path, "w", newline="") as fh:
        keys = list(points[0].as_dict()) if points else ["stroke"]
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for q in points:
            w.writerow(q.as_dict())
    return path


def write_samples_csv(path: Path, rec: Recording) -> Path:
    with open(path, "w") as fh:
        fh.write(",".join(COLUMNS) + "\n")
        if len(rec):
            np.savetxt(fh, rec.data, delimiter=",", fmt="%.9g")
    return path


def read_samples_csv(path: Path) -> Recording:
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return Recording(data.reshape(-1, len(COLUMNS)))


# ---------------------------------------------------------------------------------------------
# plots


def plot_friction(path: Path, plan: Plan, fit: FitResult) -> Path:
    """Friction against velocity, one colour per weight: measured points (filled: fitted, open:
    not fitted) and the fitted model; right: the Coulomb level per point against the load with
    the fit and the moving bounds."""
    plt = _plt()
    p = plan.protocol
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw={"width_ratios": [3, 2]})
    cmap = plt.get_cmap("viridis")
    weights = sorted({q.weight_kg for q in fit.points})
    vmax = max(abs(q.velocity_mps) for q in fit.points if q.valid)
    for i, w in enumerate(weights):
        c = cmap(i / max(1, len(weights) - 1))
        qs = [q for q in fit.points if q.weight_kg == w and q.valid]
        if not qs:
            continue
        fl = qs[0].load_n
        for used, marker in ((True, "o"), (False, "o")):
            sel = [q for q in qs if q.used == used]
            if sel:
                ax.scatter([q.velocity_mps for q in sel], [q.friction_n for q in sel], s=22,
                           marker=marker, facecolors=c if used else "none", edgecolors=c,
                           zorder=3)
        for sgn in (-1.0, 1.0):
            v = sgn * np.linspace(p.fit.min_velocity_mps, vmax, 50)
            ax.plot(v, fit.model(v, fl), color=c, lw=1.2,
                    label=f"{w:g} kg (F_L {fl:.0f} N)" if sgn > 0 else None)
    ax.axvspan(-p.fit.min_velocity_mps, p.fit.min_velocity_mps, color="0.9", zorder=0,
               label=f"|v| < {p.fit.min_velocity_mps:g} m/s: not fitted")
    ax.axhline(0, color="0.6", lw=0.5)
    ax.set_xlabel("velocity v [m/s]")
    ax.set_ylabel("friction F_f = u - m g [N]")
    ax.set_title(f"friction against velocity (model: sgn(v)({fit.coulomb_offset_n:.1f} + "
                 f"{fit.coulomb_load_slope:.4f} F_L) + {fit.viscous_ns_per_m:.1f} v)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left")
    # Coulomb level per point
    pts = [q for q in fit.points if q.valid]
    fc_pt = [abs(q.friction_n - fit.viscous_ns_per_m * q.velocity_mps) for q in pts]
    ax2.scatter([q.load_n for q in pts], fc_pt, s=12,
                c=["C0" if q.used else "C3" for q in pts], zorder=3)
    F = np.linspace(0.0, fit.load_range_n[1] * 1.05, 100)
    ax2.plot(F, fit.coulomb(F), "k-", lw=1.2, label="fit a + b F_L")
    lo = fit.coulomb_offset_n + fit.bounds["coulomb_slope_lo"] * F
    hi = fit.coulomb_offset_n + fit.bounds["coulomb_slope_hi"] * F
    ax2.fill_between(F, lo, hi, color="C1", alpha=0.25, label="moving bounds")
    ax2.axvspan(*fit.load_range_n, color="0.93", zorder=0, label="identified loads")
    ax2.set_xlabel("load F_L [N]")
    ax2.set_ylabel("Coulomb level |F_f - Fv v| [N]")
    ax2.set_title("Coulomb level against load (blue: fitted, red: slow)", fontsize=10)
    ax2.grid(alpha=0.3)
    ax2.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_windows(path: Path, plan: Plan, rec: Recording, points: Sequence[Point]) -> Path:
    """Measured and commanded velocity and the motor force over time, per weight series, with
    each stroke's measuring window shaded (green: fitted, grey: not fitted)."""
    plt = _plt()
    series = sorted({s.series for s in plan.strokes})
    n = len(series)
    fig, axes = plt.subplots(n, 1, figsize=(13, 2.3 * n + 0.6), squeeze=False)
    t = rec.col("t")
    stroke = rec.col("stroke")
    by_stroke = {q.stroke: q for q in points}
    for row, si in enumerate(series):
        ax = axes[row, 0]
        idx = [s.index for s in plan.series(si)]
        if not idx:
            continue
        sel = np.isin(stroke, idx)
        if not sel.any():
            continue
        ax.plot(t[sel], rec.col("v")[sel], lw=0.5, color="C0", label="v measured")
        ax.plot(t[sel], rec.col("v_cmd")[sel], lw=0.8, color="k", ls="--", label="v command")
        for i in idx:
            q = by_stroke.get(i)
            if q is not None and q.valid:
                ax.axvspan(q.t0, q.t1, color="C2" if q.used else "0.75", alpha=0.35, lw=0)
        ax.set_ylabel("v [m/s]")
        ax.set_title(f"series {si + 1}: {plan.series(si)[0].weight_kg:g} kg", fontsize=9,
                     loc="left")
        axf = ax.twinx()
        axf.plot(t[sel], rec.col("force")[sel], lw=0.4, color="C3", alpha=0.6)
        axf.set_ylabel("u [N]", color="C3")
        ax.grid(alpha=0.3)
        if row == 0:
            ax.legend(fontsize=7, loc="upper right")
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle("strokes and measuring windows (shaded; cruise after settle, |v - v_cmd| within "
                 "tolerance)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_stroke_details(path: Path, plan: Plan, rec: Recording, points: Sequence[Point]
                        ) -> Path:
    """A few strokes in detail (velocity and motor force over time) with the measuring window
    shaded and the start of the cruise marked: the slowest and the fastest fitted speed, lifting
    and lowering, at the heaviest weight."""
    plt = _plt()
    valid = [q for q in points if q.valid]
    if not valid:
        return path
    heavy = max(q.weight_kg for q in valid)
    cand = [q for q in valid if q.weight_kg == heavy]
    fitted = [q for q in cand if q.used] or cand
    speeds = sorted({abs(q.v_cmd_mps) for q in fitted})
    chosen = []
    for sp in (speeds[0], speeds[-1]):
        for sign in (1.0, -1.0):
            q = next((q for q in fitted if abs(q.v_cmd_mps) == sp
                      and math.copysign(1.0, q.v_cmd_mps) == sign), None)
            if q is not None:
                chosen.append(q)
    fig, axes = plt.subplots(2, len(chosen), figsize=(3.6 * len(chosen), 5.2), squeeze=False)
    for col, q in enumerate(chosen):
        rows = rec.stroke_rows(q.stroke)
        t = rows[:, COLUMNS.index("t")]
        a1, a2 = axes[0, col], axes[1, col]
        a1.plot(t, rows[:, COLUMNS.index("v")], lw=0.6, label="v measured")
        a1.plot(t, rows[:, COLUMNS.index("v_cmd")], "k--", lw=0.8, label="v command")
        a2.plot(t, rows[:, COLUMNS.index("force")], lw=0.6, color="C3")
        cruise = rows[:, COLUMNS.index("phase")] == PHASE_CRUISE
        for ax in (a1, a2):
            ax.axvspan(q.t0, q.t1, color="C2", alpha=0.3, lw=0)
            if cruise.any():
                ax.axvline(t[np.argmax(cruise)], color="0.5", lw=0.6, ls=":")
            ax.grid(alpha=0.3)
        s = plan.strokes[q.stroke]
        a1.set_title(f"{s.weight_kg:g} kg, {s.action} at {s.speed_mps:g} m/s", fontsize=9)
        a2.set_xlabel("t [s]")
        if col == 0:
            a1.set_ylabel("v [m/s]")
            a2.set_ylabel("motor force u [N]")
            a1.legend(fontsize=7)
    fig.suptitle("measuring windows (shaded): cruise after settle (dotted: cruise start), "
                 "smoothed |v - v_cmd| within tolerance", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
