#!/usr/bin/env python3
"""The verdict's tables (docs/results.md) from a campaign report (``report.json`` of
``stewart-hil campaign report DIR``): nothing is typed by hand.

    python tools/results_tables.py runs/study-100/report.json \\
        --laws RJTSC-tuned,RJSC-tuned,PIDJSC-tuned,RJTSC \\
        --pairs RJTSC-tuned/RJSC-tuned,RJTSC-tuned/PIDJSC-tuned,RJTSC-tuned/RJTSC

Per motion and law: the median and p90 of max |error| of the commanded DOF with their 95 %
bootstrap intervals (over the rigs), the median leg force rms above the cutoff with its interval,
the runs that faulted and the fraction within the paper's RJTSC bound; then, per motion, the
paired ratios A / B of max |error| and of the high-frequency force (median over the rigs of the
per-rig ratio, its interval, and how often A is the smaller). Units as the report's (deg for the
rotations, mm for the translations, N).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _g(v: Any, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}g}"


def _iv(lo_hi: Any, digits: int = 3) -> str:
    if not lo_hi or lo_hi[0] is None:
        return ""
    return f" [{_g(lo_hi[0], digits)}, {_g(lo_hi[1], digits)}]"


def _pct(v: Any) -> str:
    return "-" if v is None else f"{100 * v:.0f} %"


def law_table(rep: dict[str, Any], laws: list[str], motions: list[str] | None = None
              ) -> list[str]:
    """One row per motion and law."""
    lines = ["| motion | law | runs (faults) | max \\|error\\| median [95 %] | p90 [95 %] | "
             "force > 30 Hz median [95 %] (N) | within the RJTSC bound |",
             "|---|---|---|---|---|---|---|"]
    for m in motions or rep["motions"]:
        for law in laws:
            c = rep["cells"].get(m, {}).get(law)
            if c is None:
                lines.append(f"| {m} | {law} | not run | | | | |")
                continue
            e, f = c["max_abs_error"], c["fq_force_hf_rms_n"]
            within = c["within"].get("rjtsc")
            lines.append(
                f"| {m} | {law} | {c['runs']} ({c['faults']}) | {_g(e['median'])} "
                f"{c['unit'] or ''}{_iv(e.get('median_interval'))} | {_g(e['p90'])}"
                f"{_iv(e.get('p90_interval'))} | {_g(f['median'])}"
                f"{_iv(f.get('median_interval'))} | "
                f"{_pct(within)} |")
    return lines


def pair_table(rep: dict[str, Any], pairs: list[str], motions: list[str] | None = None
               ) -> list[str]:
    """One row per motion and pair: error ratio and force ratio."""
    lines = ["| motion | A / B | rigs | max \\|error\\| ratio [95 %] | A better | "
             "force > 30 Hz ratio [95 %] | A smaller |", "|---|---|---|---|---|---|---|"]
    for m in motions or rep["motions"]:
        for pair in pairs:
            e = rep["paired"].get(m, {}).get("max_abs_error", {}).get(pair)
            f = rep["paired"].get(m, {}).get("fq_force_hf_rms_n", {}).get(pair)
            if not e or not e["rigs"]:
                lines.append(f"| {m} | {pair} | 0 | | | | |")
                continue
            lines.append(
                f"| {m} | {pair} | {e['rigs']} | {_g(e['median'])}"
                f"{_iv((e['low'], e['high']))} | {100 * e['win_rate']:.0f} % | "
                f"{_g(f['median'] if f else None)}"
                f"{_iv((f['low'], f['high'])) if f else ''} | "
                f"{_pct(f['win_rate'] if f else None)} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("report", help="a campaign's report.json")
    ap.add_argument("--laws", required=True, help="comma-separated laws/variants (columns)")
    ap.add_argument("--pairs", default="", help="comma-separated A/B pairs")
    ap.add_argument("--motions", default="", help="comma-separated motions (default: all)")
    a = ap.parse_args(argv)
    path = Path(a.report)
    try:
        rep = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        print(f"results_tables: {path}: {exc}", file=sys.stderr)
        return 2
    laws = [x.strip() for x in a.laws.split(",") if x.strip()]
    pairs = [x.strip() for x in a.pairs.split(",") if x.strip()]
    unknown = [x for x in laws + [p for q in pairs for p in q.split("/")]
               if x not in rep.get("controllers", [])]
    motions = [x.strip() for x in a.motions.split(",") if x.strip()] or None
    bad = [m for m in motions or [] if m not in rep.get("motions", [])]
    if bad:
        print(f"results_tables: {path}: no motion {', '.join(bad)} (it has "
              f"{', '.join(rep.get('motions', []))})", file=sys.stderr)
        return 2
    if unknown:
        print(f"results_tables: {path}: no rows of {', '.join(sorted(set(unknown)))} (it has "
              f"{', '.join(rep.get('controllers', []))})", file=sys.stderr)
        return 2
    print("\n".join(law_table(rep, laws, motions)))
    if pairs:
        print()
        print("\n".join(pair_table(rep, pairs, motions)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
