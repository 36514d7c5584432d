"""`stewart-hil compare`: every controller on every motion, in lockstep over CAN against the
virtual rig (the paper's section 4.3 as a reproducible experiment).

Each run is a full `stewart-hil sim` run (commissioning, move to start, motion, stop) against
emulated CiA 402 drives on the MuJoCo plant; tracking errors are measured as the paper did: the
pose from forward kinematics of the measured leg lengths against the desired pose, over the
motion's evaluation window (after the ramp-in), rotation in degrees and translation in mm.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing as mp
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from stewart_hil.runtime.record import _clean
from stewart_hil.units import POSE_REPORT_UNITS, pose_to_report

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

CONTROLLERS = ("RJTSC", "RJSC", "PIDJSC")
MOTIONS = ("roll", "pitch", "yaw", "surge", "sway", "heave")
DOF = ("surge", "sway", "heave", "roll", "pitch", "yaw")


def _one(user_file: str | None, sets: list[str], motion: str, controller: str,
         out: str) -> dict[str, Any]:
    """One run in a worker process; returns the scores and the error trace of the commanded
    DOF (rebuilt from run.bin, i.e. from what was recorded)."""
    from stewart_hil.config import load_config
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.record import read_rows
    from stewart_hil.runtime.sim import simulate
    from stewart_hil.trajectory import load_trajectory

    # a fresh in-process rig: commissioning writes the PDO maps whatever the profile says
    cfg = load_config(user_file, list(sets) + ["can.commissioning=write"])
    mot = load_trajectory(motion, cfg)
    dof = mot.commanded_dofs[0]
    # the binary record only: compare reads run.bin (stewart-hil export writes run.csv and
    # run.mcap)
    opts = RunOptions(trajectory=motion, controller=controller, lockstep=True,
                      out_dir=Path(out), plots=False, live=False, handle_signals=False,
                      text=False, mcap=False)
    t0 = time.perf_counter()
    res = simulate(cfg, opts, echo=lambda line: None)
    wall = time.perf_counter() - t0
    s = res.summary
    cols, rows = read_rows(out)
    data = {c: rows[:, i] for i, c in enumerate(cols)}
    te = s.get("tracking_errors") or {}
    e = pose_to_report(np.stack([data[f"q{i}"] - data[f"q_d{i}"] for i in range(6)], axis=1))
    window = data["window"] == 1.0
    return {
        "motion": motion, "controller": controller, "dof": DOF[dof],
        "score": te.get(DOF[dof]), "all_dofs": te, "legs": s.get("leg_tracking_errors"),
        "force_quality": s.get("force_quality"),
        "stop_reason": s.get("stop_reason"),
        "fault": s.get("fault"), "evaluated_cycles": s.get("evaluated_cycles"),
        "cycles": s.get("timing", {}).get("cycles"), "wall_s": wall,
        "t": data["t"][window].tolist(), "e": e[window, dof].tolist(),
        "settings": s.get("controller_settings"), "exit_code": res.exit_code,
    }


def compare(cfg: "Config", user_file: str | None, sets: Sequence[str], out_dir: Path,
            controllers: Sequence[str] = CONTROLLERS, motions: Sequence[str] = MOTIONS,
            jobs: int = 2, progress: bool = True) -> dict[str, Any]:
    """Run the grid (``jobs`` worker processes) and write compare.json, compare.md, plots."""
    out_dir.mkdir(parents=True, exist_ok=True)
    grid = _longest_first([(m, c) for m in motions for c in controllers], cfg)
    results: list[dict[str, Any]] = []
    t0 = time.perf_counter()
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=max(1, jobs), mp_context=ctx) as pool:
        futs = {pool.submit(_one, user_file, list(sets), m, c, str(out_dir / "runs" / f"{m}-{c}")):
                (m, c) for m, c in grid}
        if progress:
            from rich.progress import Progress

            with Progress() as prog:
                task = prog.add_task("compare", total=len(futs))
                for f in cf.as_completed(futs):
                    results.append(f.result())
                    prog.advance(task)
        else:
            for f in cf.as_completed(futs):
                results.append(f.result())
    wall = time.perf_counter() - t0
    report = _report(cfg, results, controllers, motions, wall)
    (out_dir / "compare.json").write_text(json.dumps(_clean(report), indent=2) + "\n")
    (out_dir / "compare.md").write_text(markdown_table(report))
    _plots(out_dir, results, controllers)
    return report


def _longest_first(grid: list[tuple[str, str]], cfg: "Config") -> list[tuple[str, str]]:
    """The grid ordered by each motion's duration, longest first (stable): the
    longest-processing-time rule, so that the pool's workers end close together instead of one
    of them starting a long run when the other is nearly done (by construction; on this host
    the gain, at most about one run's length, is inside the noise of the compare's wall time).
    A motion that does not load goes to the end, and its run reports the error."""
    from stewart_hil.trajectory import load_trajectory

    def duration(motion: str) -> float:
        try:
            return float(load_trajectory(motion, cfg).duration)
        except Exception:       # reported by the run itself, in its worker
            return -1.0

    d = {m: duration(m) for m in {m for m, _ in grid}}
    return sorted(grid, key=lambda mc: -d[mc[0]])


def _report(cfg: "Config", results: list[dict[str, Any]], controllers: Sequence[str],
            motions: Sequence[str], wall: float) -> dict[str, Any]:
    by = {(r["controller"], r["motion"]): r for r in results}
    table: dict[str, dict[str, Any]] = {}
    settings: dict[str, Any] = {}
    for c in controllers:
        table[c] = {}
        for m in motions:
            r = by[(c, m)]
            sc = r["score"] or {}
            table[c][m] = {"max_abs_error": sc.get("max_abs_error"),
                           "rms_error": sc.get("rms_error"), "unit": sc.get("unit"),
                           "dof": r["dof"], "evaluated_cycles": r["evaluated_cycles"],
                           "stop_reason": r["stop_reason"], "fault": r["fault"],
                           "all_dofs": r["all_dofs"], "legs": r["legs"],
                           "force_quality": r.get("force_quality")}
            settings[c] = r["settings"]
    ratios = {}
    for m in motions:
        rj = table.get("RJTSC", {}).get(m, {}).get("max_abs_error")
        base = [table[c][m]["max_abs_error"] for c in controllers if c != "RJTSC"
                and table[c][m]["max_abs_error"] is not None]
        if rj is not None and base:
            ratios[m] = rj / min(base)
    return {
        "period_s": cfg["run"]["period_s"],
        "controllers": list(controllers), "motions": list(motions),
        "results": table,
        "rjtsc_over_best_baseline": ratios,
        "rig": cfg["rig"], "nominal": {"platform": cfg["platform"], "cylinder": cfg["cylinder"]},
        "controller_settings": settings,
        "control_config": cfg["control"],
        "wall_s": wall,
    }


def markdown_table(report: dict[str, Any]) -> str:
    motions = report["motions"]
    lines = ["| controller | " + " | ".join(
        f"{m} max / rms [{report['results'][report['controllers'][0]][m]['unit']}]"
        for m in motions) + " |", "|---|" + "---|" * len(motions)]
    for c in report["controllers"]:
        cells = []
        for m in motions:
            r = report["results"][c][m]
            if r["max_abs_error"] is None:
                cells.append("-")
            else:
                cells.append(f"{r['max_abs_error']:.4f} / {r['rms_error']:.4f}"
                             + (" (fault)" if r["fault"] else ""))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "Leg (joint-space) tracking error, max over the legs / rms of the six legs [mm]:",
              "", "| controller | " + " | ".join(motions) + " |", "|---|" + "---|" * len(motions)]
    for c in report["controllers"]:
        cells = []
        for m in motions:
            g = report["results"][c][m].get("legs") or {}
            cells.append("-" if g.get("max_abs_error") is None else
                         f"{g['max_abs_error']:.4f} / {g['rms_error']:.4f}")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    lines += ["", "Force quality: leg force rms above the cutoff [N] at its peak frequency [Hz] "
              "(the middle of the evaluated window; docs/study.md):", "",
              "| controller | " + " | ".join(motions) + " |", "|---|" + "---|" * len(motions)]
    for c in report["controllers"]:
        cells = []
        for m in motions:
            fq = report["results"][c][m].get("force_quality") or {}
            hz = fq.get("force_hf_peak_hz")
            cells.append("-" if fq.get("force_hf_rms_n") is None else
                         f"{fq['force_hf_rms_n']:.1f} N"
                         + ("" if hz is None else f" @ {hz:.0f} Hz"))
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    ratios = report.get("rjtsc_over_best_baseline", {})
    if ratios:
        lines.append("")
        lines.append("RJTSC max error / best baseline max error: " + ", ".join(
            f"{m} {v:.2f}" for m, v in ratios.items()))
    return "\n".join(lines) + "\n"


def _plots(out_dir: Path, results: list[dict[str, Any]], controllers: Sequence[str]) -> None:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    for fig_name, dofs, title in (("fig7_rotation.png", ("roll", "pitch", "yaw"),
                                   "rotational tracking errors (cf. paper Fig. 7)"),
                                  ("fig8_translation.png", ("surge", "sway", "heave"),
                                   "translational tracking errors (cf. paper Fig. 8)")):
        rows = [d for d in dofs if any(r["motion"] == d for r in results)]
        if not rows:
            continue
        fig, axes = plt.subplots(len(rows), 1, figsize=(9, 2.6 * len(rows)), squeeze=False)
        for ax, d in zip(axes[:, 0], rows):
            for c in controllers:
                r = next((r for r in results if r["motion"] == d and r["controller"] == c), None)
                if r is None or not r["t"]:
                    continue
                t = np.asarray(r["t"])
                ax.plot(t - t[0], r["e"], lw=0.8, label=c)
            unit = POSE_REPORT_UNITS[DOF.index(d)]
            ax.set_ylabel(f"{d} error [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("t [s] (evaluation window)")
        fig.suptitle(title)
        fig.tight_layout()
        fig.savefig(out_dir / fig_name, dpi=110)
        plt.close(fig)
