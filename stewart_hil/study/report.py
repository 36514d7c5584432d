"""The campaign report (``stewart-hil campaign report DIR``): statistics over the rigs.

Per controller and motion: the median, p90 and max of the max |error| of the commanded DOF and of
the force quality over the runs that finished without a fault, the counts of faults and errors,
and the fraction of all runs within each of the paper's bounds (``study.bounds``; a faulted or
failed run is not within). On the same rigs, per motion and ordered pair of laws (A, B): the
median of the per-rig ratios A / B with a percentile bootstrap interval (``study.bootstrap``:
resampling the rigs, seeded) and A's win rate (the fraction of rigs where A's figure is the
smaller; a tie counts half). Box plots per motion (PNG, matplotlib Agg), Markdown and JSON.
"""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from stewart_hil.study.campaign import CONTROLLERS, MOTIONS

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

#: figures summarised per cell: (row column, label, unit)
ERROR_FIGURES = (("max_abs_error", "max |error|", None), ("rms_error", "rms error", None),
                 ("leg_rms_mm", "leg rms error", "mm"))
FORCE_FIGURES = (("fq_force_hf_rms_n", "force rms above the cutoff", "N"),
                 ("fq_force_hf_peak_hz", "its peak frequency", "Hz"),
                 ("fq_motion_hf_rms_um", "leg motion above the cutoff", "um"),
                 ("fq_force_ac_rms_n", "force rms (static load removed)", "N"),
                 ("fq_force_peak_ratio", "peak |force| / limit", "-"),
                 ("fq_saturated_cycles", "saturated cycles", "cycles"))
#: the figures of the paired comparison
PAIRED_FIGURES = (("max_abs_error", "max |error|"),
                  ("fq_force_hf_rms_n", "force rms above the cutoff"))


def _order(values: set[str], preferred: Sequence[str]) -> list[str]:
    return [v for v in preferred if v in values] + sorted(values - set(preferred))


def _stats(x: list[float]) -> dict[str, float | None]:
    a = np.asarray([v for v in x if v is not None and math.isfinite(v)], dtype=float)
    if a.size == 0:
        return {"n": 0, "median": None, "p90": None, "max": None}
    return {"n": int(a.size), "median": float(np.median(a)), "p90": float(np.percentile(a, 90)),
            "max": float(np.max(a))}


def bound_for(unit: str | None, bound: dict[str, float]) -> float | None:
    """The bound of a DOF in ``unit`` (deg: rotation_deg, mm: translation_mm)."""
    if unit == "deg":
        return float(bound["rotation_deg"])
    if unit == "mm":
        return float(bound["translation_mm"])
    return None


def bootstrap_quantile(x: np.ndarray, q: float, resamples: int, confidence: float,
                       rng: np.random.Generator) -> tuple[float, float]:
    """The percentile bootstrap interval of the ``q``-quantile (0..1) of ``x`` (resampling its
    entries: here the rigs' runs of one cell)."""
    x = np.asarray(x, dtype=float)
    if x.size < 2:
        v = float(np.quantile(x, q)) if x.size else float("nan")
        return v, v
    idx = rng.integers(0, x.size, size=(int(resamples), x.size))
    qs = np.quantile(x[idx], q, axis=1)
    a = (1.0 - confidence) / 2.0
    return float(np.quantile(qs, a)), float(np.quantile(qs, 1.0 - a))


#: the cell figures whose median and p90 get a bootstrap interval
INTERVAL_FIGURES = ("max_abs_error", "rms_error", "fq_force_hf_rms_n")


def bootstrap_median(r: np.ndarray, resamples: int, confidence: float,
                     rng: np.random.Generator) -> tuple[float, float, float]:
    """(median, low, high): the median of ``r`` and its percentile bootstrap interval."""
    r = np.asarray(r, dtype=float)
    med = float(np.median(r))
    if r.size < 2:
        return med, med, med
    idx = rng.integers(0, r.size, size=(int(resamples), r.size))
    meds = np.median(r[idx], axis=1)
    a = (1.0 - confidence) / 2.0
    return med, float(np.quantile(meds, a)), float(np.quantile(meds, 1.0 - a))


def _rng(seed: int, *where: str) -> np.random.Generator:
    """The bootstrap's generator of one figure (a cell's quantile, a pair's ratio): seeded from
    the study's seed and the figure's name, so that an interval does not move when another law
    or variant joins the store."""
    return np.random.default_rng([seed, zlib.crc32("|".join(where).encode())])


def label(row: dict[str, Any]) -> str:
    """What a row is reported under: its variant's name (a store made before variants existed
    has none: its law's)."""
    return row.get("variant") or row["controller"]


def summarize(rows: list[dict[str, Any]], cfg: "Config",
              order: Sequence[str] = ()) -> dict[str, Any]:
    """The report's figures (JSON-ready) from the store's rows, per variant (``controllers``:
    the plain laws first, then ``order``, then the rest by name)."""
    st = cfg["study"]
    bounds = st["bounds"]
    boot = st["bootstrap"]
    controllers = _order({label(r) for r in rows}, list(CONTROLLERS) + list(order))
    motions = _order({r["motion"] for r in rows}, MOTIONS)
    cells: dict[str, dict[str, Any]] = {}
    for m in motions:
        cells[m] = {}
        for c in controllers:
            rs = [r for r in rows if r["motion"] == m and label(r) == c]
            if not rs:
                continue
            ok = [r for r in rs if r["status"] == "ok"]
            unit = next((r["unit"] for r in rs if r.get("unit")), None)
            cell: dict[str, Any] = {
                "runs": len(rs), "ok": len(ok),
                "faults": sum(r["status"] == "fault" for r in rs),
                "errors": sum(r["status"] == "error" for r in rs),
                "dof": next((r["dof"] for r in rs if r.get("dof")), None), "unit": unit,
                "within": {}}
            for col, _, _ in ERROR_FIGURES + FORCE_FIGURES:
                cell[col] = _stats([r.get(col) for r in ok])
                if col in INTERVAL_FIGURES and cell[col]["n"]:
                    a = np.asarray([r[col] for r in ok if r.get(col) is not None
                                    and math.isfinite(r[col])], dtype=float)
                    for name, q in (("median", 0.5), ("p90", 0.9)):
                        cell[col][f"{name}_interval"] = list(bootstrap_quantile(
                            a, q, int(boot["resamples"]), float(boot["confidence"]),
                            _rng(int(boot["seed"]) + 1, m, c, col, name)))
            for name, b in bounds.items():
                lim = bound_for(unit, b)
                cell["within"][name] = None if lim is None else float(np.mean(
                    [r["status"] == "ok" and r.get("max_abs_error") is not None
                     and r["max_abs_error"] <= lim for r in rs]))
            cell["reasons"] = sorted({r["reason"] for r in rs if r["status"] != "ok"
                                      and r.get("reason")})[:10]
            cells[m][c] = cell
    paired: dict[str, Any] = {}
    for m in motions:
        paired[m] = {}
        for col, _ in PAIRED_FIGURES:
            paired[m][col] = {}
            by = {}
            for r in rows:
                if r["motion"] == m and r["status"] == "ok" and r.get(col) is not None:
                    by[(label(r), r["rig_index"])] = float(r[col])
            for a in controllers:
                for b in controllers:
                    if a == b:
                        continue
                    pairs = [(v, by[(b, rig)]) for (c, rig), v in by.items()
                             if c == a and (b, rig) in by]
                    key = f"{a}/{b}"
                    if not pairs:
                        paired[m][col][key] = {"rigs": 0, "median": None, "low": None,
                                               "high": None, "win_rate": None}
                        continue
                    va = np.asarray([p[0] for p in pairs])
                    vb = np.asarray([p[1] for p in pairs])
                    with np.errstate(divide="ignore", invalid="ignore"):
                        ratio = va / vb
                    fin = np.isfinite(ratio)
                    med, lo, hi = (bootstrap_median(ratio[fin], int(boot["resamples"]),
                                                    float(boot["confidence"]),
                                                    _rng(int(boot["seed"]), m, col, key))
                                   if fin.any() else (None, None, None))
                    win = float(np.mean(np.where(va < vb, 1.0, np.where(va == vb, 0.5, 0.0))))
                    paired[m][col][key] = {"rigs": len(pairs), "median": med, "low": lo,
                                           "high": hi, "win_rate": win}
    versions = sorted({r["code_version"] for r in rows if r.get("code_version")})
    return {
        "runs": len(rows), "rigs": len({r["rig_index"] for r in rows}),
        "ok": sum(r["status"] == "ok" for r in rows),
        "faults": sum(r["status"] == "fault" for r in rows),
        "errors": sum(r["status"] == "error" for r in rows),
        "run_wall_s": float(sum(r.get("wall_s") or 0.0 for r in rows)),
        "code_versions": versions,
        "controllers": controllers, "motions": motions,
        "bounds": bounds, "bootstrap": boot,
        "force_quality": dict(cfg["quality"]),
        "cells": cells, "paired": paired,
    }


def _f(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.{digits}g}"


def _iv(stats: dict[str, Any], name: str) -> str:
    iv = stats.get(f"{name}_interval")
    if not iv or iv[0] is None:
        return ""
    return f"[{_f(iv[0], 3)}, {_f(iv[1], 3)}]"


def markdown(rep: dict[str, Any], meta: dict[str, Any] | None = None) -> str:
    """The report as Markdown."""
    meta = meta or {}
    b = rep["bounds"]
    lines = ["# Campaign report", ""]
    if meta:
        lines.append(f"Study seed {meta.get('seed')}, configuration "
                     f"{str(meta.get('config_hash'))[:12]}, started {meta.get('created')}.")
    lines += [f"{rep['runs']} runs on {rep['rigs']} rigs: {rep['ok']} ok, {rep['faults']} faults, "
              f"{rep['errors']} errors; {rep['run_wall_s'] / 3600.0:.2f} h of run time; code "
              f"{', '.join(rep['code_versions']) or '-'}.", ""]
    variants = {k: v for k, v in (meta.get("variants") or {}).items() if k in rep["controllers"]}
    if variants:
        lines += ["## Variants", "", "Each is a law with these settings over every rig's "
                  "configuration (`--set` expressions).", ""]
        for name, d in variants.items():
            what = ", ".join(f"`{x}`" for x in d.get("from") or []) or "-"
            lines.append(f"- **{name}**: {d.get('controller')} with {what} "
                         f"(overrides: {len(d.get('overrides') or [])})")
        lines.append("")
    bound_names = list(b)
    lines += ["## Tracking error", "",
              "max |error| of the commanded DOF over the evaluated window (runs without a fault), "
              f"median and p90 with their {100 * rep['bootstrap']['confidence']:.0f} % bootstrap "
              "intervals (resampling the rigs); "
              "within: the fraction of all runs inside the paper's bound "
              + ", ".join(f"{n} ({b[n]['rotation_deg']:g} deg / {b[n]['translation_mm']:g} mm)"
                          for n in bound_names) + ".", "",
              "| motion | controller | runs | faults | errors | median | p90 | max | "
              + " | ".join(f"within {n}" for n in bound_names) + " |",
              "|---|---|---|---|---|---|---|---|" + "---|" * len(bound_names)]
    for m in rep["motions"]:
        for c in rep["controllers"]:
            cell = rep["cells"][m].get(c)
            if cell is None:
                continue
            s = cell["max_abs_error"]
            u = cell["unit"] or ""
            lines.append(f"| {m} | {c} | {cell['runs']} | {cell['faults']} | {cell['errors']} | "
                         f"{_f(s['median'])} {_iv(s, 'median')} {u} | "
                         f"{_f(s['p90'])} {_iv(s, 'p90')} {u} | {_f(s['max'])} {u} | "
                         + " | ".join("-" if cell["within"][n] is None
                                      else f"{100 * cell['within'][n]:.0f} %"
                                      for n in bound_names) + " |")
    fq = rep["force_quality"]
    lines += ["", "## Force quality", "",
              f"Leg forces and positions above {fq['highpass_hz']:g} Hz (Butterworth order "
              f"{fq['highpass_order']}, zero phase) over the middle {fq['window_fraction']:g} of "
              f"the evaluated window; median / p90 / max over the runs without a fault.", "",
              "| motion | controller | force > cutoff rms [N] | peak [Hz] (median) | "
              "leg motion > cutoff [um] | peak force / limit | saturated cycles (max) |",
              "|---|---|---|---|---|---|---|"]
    for m in rep["motions"]:
        for c in rep["controllers"]:
            cell = rep["cells"][m].get(c)
            if cell is None:
                continue
            f, hz, mo = cell["fq_force_hf_rms_n"], cell["fq_force_hf_peak_hz"], \
                cell["fq_motion_hf_rms_um"]
            pk, sat = cell["fq_force_peak_ratio"], cell["fq_saturated_cycles"]
            lines.append(f"| {m} | {c} | {_f(f['median'], 3)} {_iv(f, 'median')} / "
                         f"{_f(f['p90'], 3)} {_iv(f, 'p90')} / {_f(f['max'], 3)} | "
                         f"{_f(hz['median'], 3)} | {_f(mo['median'], 3)} / "
                         f"{_f(mo['p90'], 3)} / {_f(mo['max'], 3)} | {_f(pk['median'], 3)} / "
                         f"{_f(pk['max'], 3)} | {_f(sat['max'])} |")
    conf = rep["bootstrap"]["confidence"]
    for col, title in PAIRED_FIGURES:
        lines += ["", f"## Paired ratios: {title}", "",
                  f"On the same rigs: the median of A / B over the rigs where both ran without a "
                  f"fault, its {100 * conf:.0f} % bootstrap interval, and how often A's figure is "
                  f"the smaller (each pair once, A the earlier in the tables above; report.json "
                  f"has both orders).", "",
                  "| motion | A / B | rigs | median ratio | interval | A wins |",
                  "|---|---|---|---|---|---|"]
        rank = {c: i for i, c in enumerate(rep["controllers"])}
        for m in rep["motions"]:
            for pair, p in rep["paired"][m][col].items():
                a, _, b2 = pair.partition("/")
                if p["rigs"] == 0 or rank.get(a, 0) > rank.get(b2, 0):
                    continue
                lines.append(f"| {m} | {pair} | {p['rigs']} | {_f(p['median'], 3)} | "
                             f"[{_f(p['low'], 3)}, {_f(p['high'], 3)}] | "
                             f"{100 * p['win_rate']:.0f} % |")
    reasons = [(m, c, r) for m in rep["motions"] for c in rep["controllers"]
               for r in (rep["cells"][m].get(c) or {}).get("reasons", [])]
    if reasons:
        lines += ["", "## Faults and errors", ""]
        lines += [f"- {m} {c}: {r}" for m, c, r in reasons]
    return "\n".join(lines) + "\n"


def box_plots(out_dir: Path, rows: list[dict[str, Any]], rep: dict[str, Any]) -> list[Path]:
    """One PNG per motion: max |error| and force rms above the cutoff, a box per controller."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    paths = []
    for m in rep["motions"]:
        ctrls = [c for c in rep["controllers"] if c in rep["cells"][m]]
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
        unit = next((rep["cells"][m][c]["unit"] for c in ctrls if rep["cells"][m][c]["unit"]),
                    "")
        cut = f"{rep['force_quality']['highpass_hz']:g} Hz"
        panels = (("max_abs_error", "max |error|", unit),
                  ("fq_force_hf_rms_n", f"force rms above {cut}", "N"))
        for ax, (col, title, u) in zip(axes, panels):
            data = [[r[col] for r in rows if r["motion"] == m and label(r) == c
                     and r["status"] == "ok" and r.get(col) is not None] for c in ctrls]
            if any(data):
                ax.boxplot([d if d else [float("nan")] for d in data], showfliers=True)
                ax.set_xticks(range(1, len(ctrls) + 1), ctrls)
            ax.set_title(f"{m}: {title}")
            ax.set_ylabel(f"{title} [{u}]")
            ax.grid(alpha=0.3)
        fig.suptitle(f"{m}: {rep['rigs']} rigs")
        fig.tight_layout()
        p = out_dir / f"box-{m}.png"
        fig.savefig(p, dpi=100)
        plt.close(fig)
        paths.append(p)
    return paths


def write_report(out_dir: Path, cfg: "Config") -> dict[str, Any]:
    """Read DIR's store, write report.json, report.md and box-MOTION.png; return the report."""
    from stewart_hil.errors import ConfigError
    from stewart_hil.runtime.record import _clean
    from stewart_hil.study.store import STORE_NAME, Store

    if not (Path(out_dir) / STORE_NAME).exists():
        raise ConfigError(str(out_dir), "", f"no campaign store ({STORE_NAME}) in this directory")
    with Store(out_dir) as store:
        rows = store.rows()
        meta = store.meta()
    rep = summarize(rows, cfg, list(meta.get("variants") or {}))
    rep["meta"] = meta
    rep["plots"] = [p.name for p in box_plots(Path(out_dir), rows, rep)] if rows else []
    (Path(out_dir) / "report.json").write_text(json.dumps(_clean(rep), indent=2) + "\n")
    (Path(out_dir) / "report.md").write_text(markdown(rep, meta))
    return rep
