"""Per-cylinder identification: the single-cylinder protocol once per cylinder, one friction.yaml
with a law per leg (``cylinder.friction.legs``).

The paper identifies one cylinder and gives every leg its law; the rig's six cylinders (like real
ones) differ by several per cent (``rig.friction.spread``), more than one cylinder's bounds are
wide. ``stewart-hil identify-friction --cylinders all`` (or ``0,3,5``) runs the protocol for each
cylinder i with ``identify.node_index = i`` (the drive ``can.node_ids[i]`` on the test stand) and,
with the in-process rig, ``rig.single.cylinder_index = i`` (the emulated cylinder carries leg i's
true friction). The result:

- ``DIR/cylinder-<i>/``: every output of a single identification (friction.yaml of that
  cylinder alone, summary.md, friction.png in the manner of Fig. 5, windows.png, samples.csv...);
- ``DIR/friction.yaml``: ``legs`` (one law per ``can.node_ids`` entry: the identified ones, and
  for cylinders not run the law the configuration gives that leg, marked in ``fit.legs``), a
  summary law across the identified legs at the top level (mean parameters, bounds that hold
  every identified leg's band: what one law for all legs would need), and the per-leg
  statistics under ``fit.legs``; includable as it is (``cylinder: {friction: {include: ...}}``);
- ``DIR/summary.md`` and ``DIR/identify.json``: the table per cylinder.

Runs one cylinder after the other, or up to ``jobs`` at a time in worker processes (in-process
rig only: a real test stand has one cylinder mounted at a time).
"""

from __future__ import annotations

import json
import math
import queue as queue_mod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import yaml

from stewart_hil.config.loader import Config
from stewart_hil.errors import ConfigError
from stewart_hil.transport import in_process as in_process_interface

LAW_KEYS = ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m")
BOUND_KEYS = ("coulomb_slope_lo", "coulomb_slope_hi", "viscous_lo_ns_per_m", "viscous_hi_ns_per_m")


def parse_cylinders(spec: str, cfg: Config) -> list[int]:
    """``all`` or a comma-separated list of indices into ``can.node_ids``."""
    n = len(cfg["can"]["node_ids"])
    s = spec.strip().lower()
    if s == "all":
        return list(range(n))
    out: list[int] = []
    for part in s.split(","):
        part = part.strip()
        if not part.isdigit() or int(part) >= n:
            raise ConfigError("--cylinders", "", f"expected 'all' or indices 0..{n - 1} "
                                                 f"(can.node_ids) separated by commas, got "
                                                 f"{spec!r}")
        if int(part) not in out:
            out.append(int(part))
    return out


def cylinder_config(cfg: Config, index: int, in_process: bool) -> Config:
    """The configuration of cylinder ``index``'s run: the drive can.node_ids[index]; with the
    in-process rig, the emulated cylinder carries that leg's true friction."""
    sets = [f"identify.node_index={index}"]
    if in_process:
        sets.append(f"rig.single.cylinder_index={index}")
    return cfg.with_overrides(sets)


def configured_leg(cfg: Config, index: int) -> dict[str, Any]:
    """Leg ``index``'s law as the configuration gives it (``legs[index]`` or the one law)."""
    fr = cfg["cylinder"]["friction"]
    src = fr["legs"][index] if fr.get("legs") else fr
    return {**{k: float(src[k]) for k in LAW_KEYS},
            "bounds": {k: float(src["bounds"][k]) for k in BOUND_KEYS}}


def summary_law(legs: Sequence[dict[str, Any]], load_ranges: Sequence[tuple[float, float]]
                ) -> dict[str, Any]:
    """One law across legs, for reference: the mean of a, b and Fv, and bounds wide enough that
    [a + b_lo F, a + b_hi F] holds every leg's own band over that leg's identified loads (the
    band is linear in F, so its extremes sit at the ends of the load range), the viscous bounds
    the envelope of the legs'. This is what a single law for all legs would need to hold every
    leg's friction. (b_lo >= 0: a leg whose band at light loads lies below the mean offset is not
    held below; b_lo is then 0.)"""
    a = float(np.mean([g["coulomb_offset_n"] for g in legs]))
    b = float(np.mean([g["coulomb_load_slope"] for g in legs]))
    fv = float(np.mean([g["viscous_ns_per_m"] for g in legs]))
    lo, hi = math.inf, -math.inf
    for g, (f0, f1) in zip(legs, load_ranges):
        gb = g["bounds"]
        for F in (f0, f1):
            if F <= 0:
                continue
            lo = min(lo, (g["coulomb_offset_n"] - a) / F + gb["coulomb_slope_lo"])
            hi = max(hi, (g["coulomb_offset_n"] - a) / F + gb["coulomb_slope_hi"])
    if not math.isfinite(lo):
        lo = min(g["bounds"]["coulomb_slope_lo"] for g in legs)
        hi = max(g["bounds"]["coulomb_slope_hi"] for g in legs)
    return {"coulomb_offset_n": _r(a), "coulomb_load_slope": _r(b), "viscous_ns_per_m": _r(fv),
            "bounds": {"coulomb_slope_lo": _r(max(0.0, min(lo, b))),
                       "coulomb_slope_hi": _r(max(hi, b)),
                       "viscous_lo_ns_per_m": _r(min(min(g["bounds"]["viscous_lo_ns_per_m"]
                                                         for g in legs), fv)),
                       "viscous_hi_ns_per_m": _r(max(max(g["bounds"]["viscous_hi_ns_per_m"]
                                                         for g in legs), fv))}}


def _r(x: float, sig: int = 6) -> float:
    x = float(x)
    return x if x == 0.0 or not math.isfinite(x) else float(f"{x:.{sig}g}")


@dataclass
class CylinderResult:
    """What one cylinder's run leaves (plain data: it crosses process boundaries)."""

    index: int
    node_id: int
    friction: dict[str, Any]            # that cylinder's friction.yaml mapping (fit included)
    truth: dict[str, float] | None
    timing: dict[str, float]
    files: dict[str, str]
    warnings: list[str] = field(default_factory=list)


@dataclass
class MultiOutcome:
    out_dir: Path
    cylinders: list[CylinderResult]
    friction: dict[str, Any]
    files: dict[str, Path]
    wall_s: float


def _run_one(cfg: Config, index: int, out: str, in_process: bool, lockstep: bool | None,
             plots: bool, events: Any = None, echo: Callable[[str], None] | None = None,
             wrap_changer: Any = None) -> CylinderResult:
    from stewart_hil.identify.session import identify

    sub = cylinder_config(cfg, index, in_process)

    def on_stroke(stroke: Any, what: str) -> None:
        if events is not None:
            events.put((index, "stroke" if stroke is not None else "note",
                        what if stroke is None else (what, stroke.index)))

    o = identify(sub, out, in_process=in_process, lockstep=lockstep, on_stroke=on_stroke,
                 echo=echo, plots=plots, wrap_changer=wrap_changer)
    node = int(cfg["can"]["node_ids"][index])
    return CylinderResult(index, node, o.fit.friction_yaml(), o.truth, dict(o.timing),
                          {k: str(v) for k, v in o.files.items()}, list(o.fit.warnings))


def _run_one_worker(args: tuple[Any, ...]) -> CylinderResult:
    return _run_one(*args)


def identify_cylinders(cfg: Config, indices: Sequence[int], out_dir: str | Path, *,
                       in_process: bool | None = None, lockstep: bool | None = None,
                       jobs: int = 1, plots: bool = True,
                       on_event: Callable[[int, str, Any], None] | None = None,
                       echo: Callable[[str], None] | None = None,
                       wrap_changer: Any = None) -> MultiOutcome:
    """Identify each cylinder of ``indices`` (into ``can.node_ids``) and write the per-leg
    friction.yaml. Every cylinder's plan is checked before anything moves.
    ``on_event(index, kind, what)``: kind "start"/"done" per cylinder, "stroke" with
    (start|done, stroke index), "note" with a text (weight changes)."""
    import time

    from stewart_hil.identify.protocol import load_plan

    if not indices:
        raise ConfigError("--cylinders", "", "no cylinder to identify")
    if in_process is None:
        in_process = in_process_interface(cfg["can"]["interface"])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for i in indices:                               # ProtocolRefused before anything moves
        load_plan(cylinder_config(cfg, i, in_process))
    on_event = on_event or (lambda i, kind, what: None)
    jobs = max(1, min(int(jobs), len(indices))) if in_process else 1
    t0 = time.perf_counter()
    results: dict[int, CylinderResult] = {}
    if jobs == 1:
        class _Direct:
            def put(self, ev: tuple[int, str, Any]) -> None:
                on_event(*ev)

        for i in indices:
            on_event(i, "start", None)
            results[i] = _run_one(cfg, i, str(out / f"cylinder-{i}"), in_process, lockstep,
                                  plots, _Direct(), echo, wrap_changer)
            on_event(i, "done", results[i])
    else:
        import concurrent.futures as cf
        import multiprocessing as mp

        ctx = mp.get_context("spawn")
        with ctx.Manager() as manager:
            events = manager.Queue()
            with cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
                futs = {pool.submit(_run_one_worker, (cfg, i, str(out / f"cylinder-{i}"),
                                                      True, lockstep, plots, events)): i
                        for i in indices}
                started: set[int] = set()
                pending = set(futs)
                while pending:
                    done, pending = cf.wait(pending, timeout=0.2)
                    while True:
                        try:
                            ev = events.get_nowait()
                        except queue_mod.Empty:
                            break
                        if ev[0] not in started:
                            started.add(ev[0])
                            on_event(ev[0], "start", None)
                        on_event(*ev)
                    for f in done:
                        i = futs[f]
                        results[i] = f.result()
                        on_event(i, "done", results[i])
    wall = time.perf_counter() - t0
    ordered = [results[i] for i in indices]
    friction = combined_friction(cfg, ordered)
    files = write_outputs(out, cfg, ordered, friction, wall, in_process)
    return MultiOutcome(out, ordered, friction, files, wall)


def combined_friction(cfg: Config, results: Sequence[CylinderResult]) -> dict[str, Any]:
    """The mapping of the per-leg friction.yaml (see the module docstring)."""
    node_ids = [int(n) for n in cfg["can"]["node_ids"]]
    by = {r.index: r for r in results}
    legs, stats = [], []
    for i, node in enumerate(node_ids):
        r = by.get(i)
        if r is not None:
            f = r.friction
            legs.append({**{k: f[k] for k in LAW_KEYS},
                         "bounds": {k: f["bounds"][k] for k in BOUND_KEYS}})
            stats.append({"leg": i, "node_id": node, "identified": True, **f["fit"]})
        else:
            legs.append(configured_leg(cfg, i))
            stats.append({"leg": i, "node_id": node, "identified": False,
                          "source": "configured law of this leg (not identified in this run)"})
    ident = [r for r in results]
    summary = summary_law([{**{k: r.friction[k] for k in LAW_KEYS},
                            "bounds": r.friction["bounds"]} for r in ident],
                          [tuple(r.friction["fit"].get("bound_loads_n")
                                 or r.friction["fit"]["load_range_n"]) for r in ident])
    return {
        **summary,
        "legs": legs,
        "fit": {
            "per_leg": True,
            "identified_legs": [r.index for r in results],
            "summary_rule": "top-level law: mean a, b, Fv of the identified legs; slope bounds "
                            "holding every identified leg's own band [a_i + b_lo_i F, a_i + "
                            "b_hi_i F] over its bound_loads_n; viscous bounds the envelope. "
                            "The controllers use legs (one law per can.node_ids entry).",
            "legs": stats,
        },
    }


def write_friction_yaml(path: Path, friction: dict[str, Any]) -> Path:
    lines = ["# Identified friction laws, one per leg (stewart-hil identify-friction --cylinders).",
             "# legs[i] is the cylinder on can.node_ids[i]; the top-level law is the summary "
             "across legs.",
             "# Use it as: cylinder: {friction: {include: friction.yaml}}"]
    text = "\n".join(lines) + "\n" + yaml.safe_dump(friction, sort_keys=False,
                                                     default_flow_style=None, width=100)
    path.write_text(text)
    return path


def table_rows(results: Sequence[CylinderResult]) -> tuple[list[str], list[list[str]]]:
    truth = any(r.truth for r in results)
    head = ["cyl", "node", "a [N]", "b [-]", "Fv [N s/m]", "slope bounds", "viscous bounds",
            "RMS [N]"]
    if truth:
        head += ["true a / b / Fv", "error a / b / Fv", "true inside"]
    rows = []
    for r in results:
        f, b = r.friction, r.friction["bounds"]
        row = [str(r.index), str(r.node_id), f"{f['coulomb_offset_n']:.2f}",
               f"{f['coulomb_load_slope']:.4f}", f"{f['viscous_ns_per_m']:.2f}",
               f"[{b['coulomb_slope_lo']:.4f}, {b['coulomb_slope_hi']:.4f}]",
               f"[{b['viscous_lo_ns_per_m']:.1f}, {b['viscous_hi_ns_per_m']:.1f}]",
               f"{f['fit']['residual_rms_n']:.2f}"]
        if r.truth:
            t = r.truth
            err = [f[k] / t[k] - 1.0 if t[k] else math.nan for k in LAW_KEYS]
            row += [f"{t['coulomb_offset_n']:.2f} / {t['coulomb_load_slope']:.4f} / "
                    f"{t['viscous_ns_per_m']:.2f}",
                    " / ".join(f"{e * 100:+.2f} %" for e in err),
                    "yes" if true_inside(f, t) else "NO"]
        elif truth:
            row += ["-", "-", "-"]
        rows.append(row)
    return head, rows


def true_inside(f: dict[str, Any], t: dict[str, float]) -> bool:
    """Whether the true Coulomb curve lies inside the identified moving bounds over the loads
    they are derived for (``fit.bound_loads_n``) and the true Fv inside the viscous bounds."""
    b = f["bounds"]
    F = np.linspace(*(f["fit"].get("bound_loads_n") or f["fit"]["load_range_n"]), 50)
    true = t["coulomb_offset_n"] + t["coulomb_load_slope"] * F
    lo = f["coulomb_offset_n"] + b["coulomb_slope_lo"] * F
    hi = f["coulomb_offset_n"] + b["coulomb_slope_hi"] * F
    return bool(np.all((lo <= true) & (true <= hi))
                and b["viscous_lo_ns_per_m"] <= t["viscous_ns_per_m"] <= b["viscous_hi_ns_per_m"])


def write_outputs(out: Path, cfg: Config, results: Sequence[CylinderResult],
                  friction: dict[str, Any], wall: float, in_process: bool) -> dict[str, Path]:
    from stewart_hil.identify.report import _md_table
    from stewart_hil.identify.session import _clean

    files = {"friction.yaml": write_friction_yaml(out / "friction.yaml", friction)}
    head, rows = table_rows(results)
    s = friction
    md = ["# Friction identification per cylinder", "",
          "Model (2) per cylinder: F_f = sgn(v) (a + b F_L) + Fv v; one run of the protocol per "
          "cylinder (" + ("in-process rig carrying that cylinder's true friction" if in_process
                          else "the drive can.node_ids[i] on the test stand") + ").", "",
          _md_table(head, rows), "",
          f"- summary law across legs (reference; the controllers use `legs`): "
          f"{s['coulomb_offset_n']:.2f} + {s['coulomb_load_slope']:.4f} F_L, Fv "
          f"{s['viscous_ns_per_m']:.2f}; slope bounds [{s['bounds']['coulomb_slope_lo']:.4f}, "
          f"{s['bounds']['coulomb_slope_hi']:.4f}], viscous "
          f"[{s['bounds']['viscous_lo_ns_per_m']:.1f}, {s['bounds']['viscous_hi_ns_per_m']:.1f}]",
          f"- wall time {wall:.1f} s for {len(results)} cylinder(s)"]
    not_run = [st["leg"] for st in friction["fit"]["legs"] if not st["identified"]]
    if not_run:
        md.append(f"- legs {not_run}: not identified in this run; friction.yaml carries the "
                  f"configured law of those legs")
    for r in results:
        for w in r.warnings:
            md.append(f"- **warning** (cylinder {r.index}): {w}")
        md.append(f"- cylinder {r.index}: `{Path(r.files['summary.md']).relative_to(out)}`"
                  + (f", `{Path(r.files['friction.png']).relative_to(out)}`"
                     if "friction.png" in r.files else ""))
    (out / "summary.md").write_text("\n".join(md) + "\n")
    files["summary.md"] = out / "summary.md"
    summary = {"cylinders": [{"index": r.index, "node_id": r.node_id, "friction": {
        k: r.friction[k] for k in (*LAW_KEYS, "bounds")}, "truth": r.truth,
        "relative_error": ({k: r.friction[k] / v - 1.0 for k, v in r.truth.items() if v}
                           if r.truth else None),
        "true_inside_bounds": true_inside(r.friction, r.truth) if r.truth else None,
        "timing": r.timing, "files": r.files} for r in results],
        "friction": friction, "wall_s": wall}
    (out / "identify.json").write_text(json.dumps(_clean(summary), indent=2) + "\n")
    files["identify.json"] = out / "identify.json"
    return files


def print_table(results: Sequence[CylinderResult], friction: dict[str, Any],
                console: Any) -> None:
    from rich.table import Table

    head, rows = table_rows(results)
    t = Table(title="friction per cylinder: F_f = sgn(v) (a + b F_L) + Fv v")
    for h in head:
        t.add_column(h, justify="right")
    for r in rows:
        t.add_row(*r)
    console.print(t)
    s = friction
    console.print(f"summary law across legs: {s['coulomb_offset_n']:.2f} + "
                  f"{s['coulomb_load_slope']:.4f} F_L, Fv {s['viscous_ns_per_m']:.2f} (slope "
                  f"bounds [{s['bounds']['coulomb_slope_lo']:.4f}, "
                  f"{s['bounds']['coulomb_slope_hi']:.4f}])")
