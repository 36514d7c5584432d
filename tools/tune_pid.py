"""Tune PIDJSC's gains on the virtual rig over CAN (docs/control.md section 9).

    .venv/bin/python tools/tune_pid.py [--periods N] [--deadline HH:MM] [--out DIR] [--set K=V ...]

``simulate(gains)`` runs PIDJSC on the paper's six motions exactly as ``stewart-hil compare``
does (``stewart_hil.compare._one``: a full lockstep sim run over CAN against the emulated drives
on the MuJoCo rig, errors from forward kinematics of the measured leg lengths), with the gains as
``--set control.pid.{kp,ki,kd}=[...]`` overrides (``pid_overrides``), and returns the cost of
``stewart_hil.control.tuning``: max over the motions of max|error| of the commanded DOF in the
evaluation window / the paper's bound (0.1 deg rotation, 0.7 mm translation). A run that faults,
stops early or has no score counts as unstable (+inf). The search is ``tune_gains`` itself.

Savings that do not change any decision of the search:
- a cache per (gains, motion): a point the search comes back to is not run again;
- pruning: the cost is a maximum, so once the motions run so far reach the lowest fully
  evaluated cost T, the point cannot be accepted (tune_gains accepts only a cost below
  (1 - rel_tol) x its current cost, and its current cost is >= T) nor can it shadow a better
  factor; its remaining motions are skipped and the partial maximum (a lower bound) is returned.
  Motions are run worst-first (by the best point's per-motion costs) so that this happens early.
Savings that do (documented in the output): ``--periods N`` evaluates N periods per motion (a
copy of each trajectory file with ``periods: N`` in the output directory; the files' own value
is the default), ``--deadline``/``--max-evals`` stop the search (remaining trials count +inf, so
tune_gains returns the best accepted so far).

Progress goes to stderr; one JSON object goes to stdout at the end.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from stewart_hil.control.tuning import pid_overrides, tune_gains

MOTIONS = ("roll", "pitch", "yaw", "surge", "sway", "heave")
BOUND = {"deg": 0.1, "mm": 0.7}          # the paper's RJTSC bounds (section 4.3)
NAMES = ("kp", "ki", "kd")


def motion_cost(result: Mapping[str, Any]) -> float:
    """max|error| / bound of one ``compare._one`` result; +inf if the run was not a clean,
    complete motion (fault, early stop, non-zero exit code, no score)."""
    sc = result.get("score") or {}
    err, unit = sc.get("max_abs_error"), sc.get("unit")
    if (result.get("fault") or result.get("exit_code") not in (0, None)
            or result.get("stop_reason") != "end of motion" or err is None or unit not in BOUND):
        return math.inf
    err = float(err)
    return err / BOUND[unit] if math.isfinite(err) else math.inf


def report_cost(report: Mapping[str, Any], controller: str = "PIDJSC",
                motions: Sequence[str] = MOTIONS) -> float:
    """The same cost from a ``compare.json`` report (faulted runs count +inf)."""
    worst = 0.0
    for m in motions:
        r = report["results"][controller][m]
        if r.get("fault") or r.get("max_abs_error") is None or r.get("unit") not in BOUND:
            return math.inf
        worst = max(worst, float(r["max_abs_error"]) / BOUND[r["unit"]])
    return worst


def _finite(o: Any) -> Any:
    """JSON-safe: +inf (unstable / not run) as the string "inf"."""
    if isinstance(o, float) and not math.isfinite(o):
        return "inf" if o > 0 else str(o)
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    return o


def _key(g: Mapping[str, float]) -> tuple[float, ...]:
    return tuple(float(f"{g[k]:.6g}") for k in NAMES)


class Evaluator:
    """The ``simulate`` callback with cache, pruning and a stop rule (see the module doc)."""

    def __init__(self, run_motion: Callable[[dict[str, float], str], float],
                 motions: Sequence[str], deadline: float | None = None,
                 max_evals: int | None = None, log: Callable[[str], None] = lambda s: None,
                 clock: Callable[[], float] = time.time) -> None:
        self.run_motion, self.motions, self.deadline = run_motion, list(motions), deadline
        self.max_evals, self.log, self.clock = max_evals, log, clock
        self.cache: dict[tuple[tuple[float, ...], str], float] = {}
        self.full: dict[tuple[float, ...], float] = {}      # fully evaluated points
        self.trace: list[dict[str, Any]] = []
        self.runs = 0
        self.stopped: str | None = None

    def threshold(self) -> float:
        return min(self.full.values(), default=math.inf)

    def _order(self) -> list[str]:
        if not self.full:
            return list(self.motions)
        best = min(self.full, key=lambda k: self.full[k])
        return sorted(self.motions, key=lambda m: -self.cache[(best, m)])

    def _stop_now(self) -> str | None:
        if self.stopped:
            return self.stopped
        if self.deadline is not None and self.clock() >= self.deadline:
            self.stopped = "deadline"
        elif self.max_evals is not None and len(self.trace) >= self.max_evals:
            self.stopped = "max_evals"
        return self.stopped

    def __call__(self, gains: Mapping[str, float]) -> float:
        g = {k: float(gains[k]) for k in NAMES}
        key = _key(g)
        thr = self.threshold()
        per: dict[str, float] = {}
        worst, status, t0, new_runs = 0.0, "full", self.clock(), 0
        for m in self._order():
            c = self.cache.get((key, m))
            if c is None:
                if self._stop_now():
                    worst, status = math.inf, f"not run ({self.stopped})"
                    break
                c = self.run_motion(g, m)
                self.cache[(key, m)] = c
                self.runs += 1
                new_runs += 1
            per[m] = c
            worst = max(worst, c)
            if worst >= thr and len(per) < len(self.motions):
                status = "pruned"
                break
        if status == "full":
            self.full[key] = worst
        rec = {"n": len(self.trace) + 1, "gains": g, "cost": worst, "status": status,
               "per_motion": per, "new_runs": new_runs, "wall_s": self.clock() - t0}
        self.trace.append(rec)
        self.log(f"[eval {rec['n']:3d}] kp={g['kp']:.4g} ki={g['ki']:.4g} kd={g['kd']:.4g} "
                 f"cost={worst:.4f} {status} ({new_runs} runs, {rec['wall_s']:.0f} s; "
                 + ", ".join(f"{m} {v:.3f}" for m, v in per.items()) + ")")
        return worst


def accepted_steps(history: Sequence[tuple[Mapping[str, float], float]], names: Sequence[str],
                   grids: Sequence[Sequence[float]], rounds: int,
                   rel_tol: float) -> list[dict[str, Any]]:
    """Replay of tune_gains' acceptance rule on its history: the start and each accepted step."""
    it = iter(history)
    g0, c0 = next(it)
    best, cost = dict(g0), c0
    steps: list[dict[str, Any]] = [{"step": "start", "gains": dict(best), "cost": cost}]
    try:
        for gi, grid in enumerate(grids):
            for r in range(rounds):
                changed = False
                for name in names:
                    tb, tc = None, cost
                    for _f in grid:
                        g, c = next(it)
                        if c < tc:
                            tb, tc = g, c
                    if tb is not None and tc < cost * (1.0 - rel_tol):
                        steps.append({"step": f"grid {gi + 1} round {r + 1}: {name} x "
                                              f"{tb[name] / best[name]:.4g}",
                                      "gains": dict(tb), "cost": tc})
                        best, cost, changed = dict(tb), tc, True
                if not changed:
                    break
    except StopIteration:
        pass
    return steps


def _trajectory_files(out: Path, periods: int | None, cfg: Any) -> dict[str, str]:
    """Motion name -> what ``_one`` loads: the name itself, or a copy with ``periods``."""
    if periods is None:
        return {m: m for m in MOTIONS}
    import yaml

    from stewart_hil.trajectory.loader import resolve

    d = out / "trajectories"
    d.mkdir(parents=True, exist_ok=True)
    files = {}
    for m in MOTIONS:
        src, _ = resolve(m, cfg)
        data = yaml.safe_load(Path(src).read_text())
        data["trajectory"]["periods"] = int(periods)
        p = d / f"{m}.yaml"
        p.write_text(f"# {src} with periods: {periods} (tools/tune_pid.py)\n"
                     + yaml.safe_dump(data, sort_keys=False))
        files[m] = str(p)
    return files


def _deadline(s: str | None) -> float | None:
    """HH:MM (UTC, today or, if past, tomorrow) or an ISO time, as a POSIX time."""
    if not s:
        return None
    now = dt.datetime.now(dt.timezone.utc)
    if len(s) <= 5 and ":" in s:
        h, m = (int(x) for x in s.split(":"))
        t = now.replace(hour=h, minute=m, second=0, microsecond=0)
        if t <= now:
            t += dt.timedelta(days=1)
        return t.timestamp()
    t = dt.datetime.fromisoformat(s)
    if t.tzinfo is None:
        t = t.replace(tzinfo=dt.timezone.utc)
    return t.timestamp()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", help="user config file (as stewart-hil --config)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="extra config overrides for every run (the rig stays the default rig)")
    ap.add_argument("--periods", type=int, default=None,
                    help="periods per motion in the tuning runs (default: the files' value)")
    ap.add_argument("--initial", type=float, nargs=3, metavar=("KP", "KI", "KD"),
                    help="start gains per gain unit (default: control.pid of the config)")
    ap.add_argument("--factors", type=float, nargs="+", default=[0.5, 0.7071, 1.4142, 2.0])
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--rel-tol", type=float, default=0.02)
    ap.add_argument("--no-refine", action="store_true")
    ap.add_argument("--deadline", help="stop starting runs at HH:MM UTC (or an ISO time)")
    ap.add_argument("--max-evals", type=int, help="stop after this many evaluations")
    ap.add_argument("--out", default="/tmp/tune-pid", help="work directory")
    args = ap.parse_args(argv)

    from stewart_hil.compare import _one
    from stewart_hil.config import load_config

    t_start = time.time()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    sets = list(args.set)
    cfg = load_config(args.config, sets)
    pid = cfg["control"]["pid"]
    if args.initial:
        initial = dict(zip(NAMES, args.initial))
    else:
        initial = {}
        for k in NAMES:
            v = [float(x) for x in pid[k]]
            if len(set(v)) != 1:
                raise SystemExit(f"control.pid.{k} differs between legs: give --initial")
            initial[k] = v[0]
    files = _trajectory_files(out, args.periods, cfg)
    log = lambda s: print(s, file=sys.stderr, flush=True)  # noqa: E731

    def run_motion(g: dict[str, float], motion: str) -> float:
        rd = out / "run"
        if rd.exists():
            shutil.rmtree(rd)
        r = _one(args.config, sets + pid_overrides(g), files[motion], "PIDJSC", str(rd))
        c = motion_cost(r)
        if not math.isfinite(c):
            log(f"    {motion}: unstable ({r.get('stop_reason')}, fault {r.get('fault')})")
        return c

    ev = Evaluator(run_motion, MOTIONS, deadline=_deadline(args.deadline),
                   max_evals=args.max_evals, log=log)
    factors = tuple(args.factors)
    log(f"tune_pid: start {initial}, periods {args.periods or 'file'}, factors {factors}, "
        f"rounds {args.rounds}, rel_tol {args.rel_tol}, refine {not args.no_refine}")
    res = tune_gains(ev, initial, factors=factors, rounds=args.rounds, rel_tol=args.rel_tol,
                     refine=not args.no_refine)
    grids = [factors] + ([tuple(math.sqrt(f) for f in factors)] if not args.no_refine else [])
    steps = accepted_steps(res.history, list(initial), grids, args.rounds, args.rel_tol)
    final_key = _key(res.gains)
    report = {
        "command": " ".join([sys.executable, *sys.argv]),
        "date_utc": dt.datetime.now(dt.timezone.utc).strftime("%Y-%m-%d %H:%M"),
        "controller": "PIDJSC", "motions": list(MOTIONS),
        "periods_per_motion": args.periods if args.periods is not None else "file",
        "bounds": BOUND, "units": {"kp": "N/mm", "ki": "N/(mm s)", "kd": "N s/mm"},
        "search": {"factors": list(factors), "rounds": args.rounds, "rel_tol": args.rel_tol,
                   "refine": not args.no_refine},
        "initial": {"gains": initial, "cost": res.history[0][1],
                    "per_motion": {m: ev.cache.get((_key(initial), m)) for m in MOTIONS}},
        "final": {"gains": res.gains, "cost": res.cost,
                  "per_motion": {m: ev.cache.get((final_key, m)) for m in MOTIONS}},
        "accepted_steps": steps,
        "evaluations": res.evaluations, "sim_runs": ev.runs,
        "pruned": sum(1 for r in ev.trace if r["status"] == "pruned"),
        "cached_evaluations": sum(1 for r in ev.trace if r["new_runs"] == 0
                                  and r["status"] in ("full", "pruned")),
        "stopped_by": ev.stopped, "wall_s": time.time() - t_start,
        "trace": ev.trace, "set": sets,
    }
    print(json.dumps(_finite(report), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
