"""The identified per-leg friction laws against the nominal law, over arrangements of the cylinders
(docs/friction-identification.md, "Compare").

    .venv/bin/python tools/friction_study.py [--arrangements N] [--seed S] [--jobs 2]
        [--motions roll,pitch,...] [--identified FILE] [--out DIR] [--set K=V ...]

The default rig's six cylinders differ (``rig.friction.spread``), and its rigid body differs from
the nominal model (mass, inertia, centre of mass: config/rig.yaml). Which cylinder sits on which
leg is a choice of the assembly, not of the friction: arrangement 0 is the configured one (the
default comparison), arrangements 1..N are random permutations of it (seeded). For each
arrangement ``p`` (leg i carries cylinder p[i]):

- ``nominal``: the rig with ``rig.friction.spread[i] = spread[p[i]]``, the controllers with the
  configured law (the paper's one law on every leg);
- ``identified``: the same rig, the controllers with the identified law of cylinder p[i] on leg
  i (``legs[p[i]]`` of the identified file: the identification is of the cylinder, so its law
  moves with it).

Each runs RJTSC on the motions exactly as ``stewart-hil compare`` does (lockstep, over CAN against
the emulated drives on the MuJoCo rig). One JSON object goes to stdout: per arrangement and law
the task-space max/rms error of the commanded DOF and the joint-space (leg) rms/max; and per
motion the mean and the worst over the arrangements of both laws. Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_IDENTIFIED = ROOT / "config" / "identified" / "virtual-rig-friction.yaml"


def arrangements(n: int, seed: int) -> list[list[int]]:
    """The identity, then n distinct random permutations of the six legs."""
    rng = random.Random(seed)
    out = [list(range(6))]
    while len(out) < n + 1:
        p = list(range(6))
        rng.shuffle(p)
        if p not in out:
            out.append(p)
    return out


def _scores(report: dict[str, Any], motions: tuple[str, ...]) -> dict[str, Any]:
    res = report["results"]["RJTSC"]
    out = {}
    for m in motions:
        r = res[m]
        legs = r.get("legs") or {}
        out[m] = {"max_abs_error": r["max_abs_error"], "rms_error": r["rms_error"],
                  "unit": r["unit"], "fault": r["fault"],
                  "legs_rms_mm": legs.get("rms_error"), "legs_max_mm": legs.get("max_abs_error")}
    return out


def _summary(rows: list[dict[str, Any]], m: str) -> dict[str, Any]:
    """Mean / worst / best over the arrangements of each law, and identified / nominal. A run
    without a score (a fault) makes its law's figures None: they are not over every arrangement."""
    s: dict[str, Any] = {"unit": rows[0]["nominal"][m]["unit"]}
    for name in ("nominal", "identified"):
        v = [r[name][m]["max_abs_error"] for r in rows]
        w = [r[name][m]["rms_error"] for r in rows]
        g = [r[name][m]["legs_rms_mm"] for r in rows]
        if any(x is None for x in v + w + g):
            s[name] = {"max_mean": None, "max_worst": None, "max_best": None, "rms_mean": None,
                       "legs_rms_mean_mm": None,
                       "faulted_arrangements": [r["arrangement"] for r in rows
                                                if r[name][m]["max_abs_error"] is None
                                                or r[name][m]["fault"]]}
            continue
        s[name] = {"max_mean": sum(v) / len(v), "max_worst": max(v), "max_best": min(v),
                   "rms_mean": sum(w) / len(w), "legs_rms_mean_mm": sum(g) / len(g)}
    nom, idf = s["nominal"], s["identified"]
    if nom["max_mean"] is None or idf["max_mean"] is None:
        s["identified_over_nominal"] = None
        return s
    s["identified_over_nominal"] = {
        "max_mean": idf["max_mean"] / nom["max_mean"],
        "max_worst": idf["max_worst"] / nom["max_worst"],
        "max_configured": (rows[0]["identified"][m]["max_abs_error"]
                           / rows[0]["nominal"][m]["max_abs_error"]),
        "legs_rms_each": [r["identified"][m]["legs_rms_mm"] / r["nominal"][m]["legs_rms_mm"]
                          for r in rows]}
    return s


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arrangements", type=int, default=4, help="random arrangements besides "
                    "the configured one (default 4)")
    ap.add_argument("--seed", type=int, default=3, help="seed of the permutations")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--motions", default=None, help="comma-separated (default: the six)")
    ap.add_argument("--identified", default=str(DEFAULT_IDENTIFIED),
                    help="per-leg friction.yaml of identify-friction --cylinders all")
    ap.add_argument("--out", default="friction-study")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args(argv)

    from stewart_hil.compare import MOTIONS, compare
    from stewart_hil.config import load_config
    from stewart_hil.errors import ConfigError

    motions = (tuple(m.strip() for m in a.motions.split(",") if m.strip()) if a.motions
               else MOTIONS)
    ident_path = Path(a.identified)
    try:
        ident = yaml.safe_load(ident_path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        print(f"{ident_path}: cannot read: {exc}", file=sys.stderr)
        return 2
    legs = ident.get("legs") if isinstance(ident, dict) else None
    if not isinstance(legs, list) or len(legs) != 6:
        print(f"{ident_path}: legs: expected six per-leg laws (identify-friction --cylinders all)",
              file=sys.stderr)
        return 2
    try:
        base = load_config(None, a.set)
    except ConfigError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    spread = [float(x) for x in base["rig"]["friction"]["spread"]]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    # every arrangement's configuration written and validated before anything runs
    plan = []
    for k, p in enumerate(arrangements(a.arrangements, a.seed)):
        rig = {"rig": {"friction": {"spread": [spread[j] for j in p]}}}
        laws = {"nominal": rig,
                "identified": {**rig, "cylinder": {"friction": {"legs": [legs[j] for j in p]}}}}
        for name, doc in laws.items():
            d = out / f"a{k}-{name}"
            d.mkdir(exist_ok=True)
            f = d / "config.yaml"
            f.write_text(yaml.safe_dump(doc))
            try:
                cfg = load_config(str(f), a.set)
            except ConfigError as exc:
                print(f"{ident_path}: {exc}", file=sys.stderr)
                return 2
            plan.append((k, p, name, d, f, cfg))
    t0 = time.perf_counter()
    rows: list[dict[str, Any]] = []
    for k, p, name, d, f, cfg in plan:
        if not rows or rows[-1]["arrangement"] != k:
            rows.append({"arrangement": k, "cylinder_on_leg": p,
                         "spread": [spread[j] for j in p]})
        print(f"arrangement {k} {p}: {name} ...", file=sys.stderr, flush=True)
        rep = compare(cfg, str(f), a.set, d, controllers=("RJTSC",), motions=motions,
                      jobs=a.jobs, progress=False)
        rows[-1][name] = _scores(rep, motions)
    summary = {m: _summary(rows, m) for m in motions}
    result = {"identified_file": str(ident_path), "sets": a.set, "motions": list(motions),
              "arrangements": rows, "summary": summary, "wall_s": time.perf_counter() - t0}
    (out / "study.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
