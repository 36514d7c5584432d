"""Friction-estimator benchmark: how fast the Coulomb estimates reach the rig's TRUE Coulomb
friction, fast estimator (RJTSC, moving bounds) against the conservative one (RJSC, fixed bounds;
PIDJSC optional). Prints ONE JSON object (docs/control.md, "Estimator benchmark").

Two cases, each a real lockstep ``simulate()`` run over CAN against the in-process virtual rig:

1. ``load_change``: a payload (default +100 kg at the platform's centre of mass) is put on the
   rig's plant in the middle of the motion's evaluation window (``fault_hook`` at a chosen cycle,
   under ``rig.lock``). The change of every leg's true Fc is reported (law at the loads before
   and after, averaged over 1 s each side).
2. ``initial_offset``: every friction estimate (Fc and Fv, all legs) starts 30 % above the rig's
   true value at the start (Fc: the rig's law at the measured axial load when the controller is
   reset; Fv: the rig's per-leg viscous coefficient). The run loop offers no setting for the
   initial estimates, so this script wraps ``make_controller`` (as the loop imports it) and sets
   ``controller.est`` right after ``reset``. +30 %, not -30 %: 30 % below the truth lies below the
   outer bound Omega_max (94 N) and would be clipped by the estimator's reset.

Truth: per cycle, in ``fault_hook`` (control thread, under ``rig.lock``), the plant's law
``CylinderLaw.coulomb(|F_L|)`` at each leg's actual axial load (spread included), without the
slow 2 % Coulomb noise (``truth: law``; ``--truth noisy`` multiplies the noise factor in), centred
moving average over ``--truth-smooth-s`` to remove the cycle-to-cycle load ripple. Estimate: the
controller's ``est.fc`` at the same hook (the estimate after the previous cycle's update).

Convergence time: from the event (payload change, or the controller's reset for the offset case)
to the first cycle after which |Fc_hat_i - Fc_i| <= 5 % Fc_i holds for every leg up to the end
of the motion's evaluation window, and that cycle at least ``--min-hold-s`` (1 s) before that
end; null otherwise (with the final errors). ``by_tolerance`` repeats the measure at 5, 10, 15
and 20 % (supplementary). Four runs of ~16 s each per law, two at a time (``--jobs``): about
45 s per law.

Friction laws (``--laws``, each a full set of runs): ``identified`` (first, the top-level keys):
the controllers start from and bound their estimates with the per-leg laws that
``stewart-hil identify-friction --cylinders all`` identified on the default rig
(``config/identified/virtual-rig.yaml`` includes them), which is the paper's workflow (identify,
then control) with one law per cylinder; ``nominal`` (``nominal_law``): the paper's one nominal
law on every leg, whose moving band cannot follow the rig's per-cylinder spread (0.92-1.08).

Verdict (tools/bench/README.md), judged on the first law (``identified``; the nominal law is
reported, not judged: docs/control.md shows why its band cannot reach 5 %): every run ended
normally; the payload moved every leg's true Fc by at least 25 % (issue 4: the case is valid);
the fast estimator converged in each case; in each case it was at least 3x faster than the
conservative one (issue 4): ``speedup``, or, where the conservative estimate never came within
the tolerance, ``speedup_lower_bound`` (then the speedup is at least that); the offset start's
Fc was not clipped by the estimator's bounds. Lockstep runs are deterministic, so every goal is a
correctness goal.

RJTSC's gains (``--gains``): the paper's by default (``config/paper/rjtsc.yaml``), whose Gamma
is the one the conservative estimator uses too, so the two estimators differ only in their
bounds; ``shipped`` runs RJTSC's tuned defaults, whose own Gamma (Gamma1 128 N/mm, Gamma2 0.12)
was tuned for tracking, not for the estimate (docs/control.md, "Estimator benchmark").

``--smoke``: the same two cases through the same code, shortened: the identified law only, a copy
of the heave trajectory with one evaluated period and 0.5 s ramps, a 1 s move to the start
(``run.move_to_start_s=1``), the payload 1 s into the evaluation window (t = 2.7 s), so 4 s are
evaluated after it; four runs of about 8 s of rig time, two at a time (about 15 s).

    .venv/bin/python tools/bench/estimator.py                 # RJTSC vs RJSC, both cases
    .venv/bin/python tools/bench/estimator.py --conservative PIDJSC
    .venv/bin/python tools/bench/estimator.py --smoke
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _verdict import Verdict

BASE_SETS = ["run.lockstep=true"]
#: RJTSC with the paper's gains and Gamma (``--gains paper``, the default): its estimator and the
#: conservative one then share Gamma and differ only in their bounds, which is what this compares
PAPER = ROOT / "config" / "paper" / "rjtsc.yaml"


def _run(controller: str, case: str, args_d: dict[str, Any]) -> dict[str, Any]:
    """One lockstep run; returns the per-cycle series (lists) and the run's record columns."""
    import stewart_hil.control.laws as laws
    from stewart_hil.config import load_config
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.record import read_rows
    from stewart_hil.runtime.sim import simulate

    cfg = load_config(args_d.get("config"), sets=BASE_SETS + list(args_d["set"]))
    period = float(cfg["run"]["period_s"])
    change_cycle = int(round(args_d["change_s"] / period))
    box: dict[str, Any] = {"rig": None, "ctrl": None, "reset_cycle": None, "cycle": 0}
    rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    offset = float(args_d["offset"])

    def rig_hook(rig: Any) -> None:
        box["rig"] = rig

    def truth() -> tuple[np.ndarray, np.ndarray]:
        rig = box["rig"]
        with rig.lock:
            fl = rig.plant.axial_loads()
            nf = rig.plant.noise_factors()
        return fl, nf

    orig_make = laws.make_controller

    def make(name: str, c: Any, model: Any = None) -> Any:
        ctrl = orig_make(name, c, model)
        box["ctrl"] = ctrl
        if case == "initial_offset":
            orig_reset = ctrl.reset

            def reset(table: Any = None, y0: Any = None) -> None:
                orig_reset(table, y0)
                fl, _ = truth()
                law = box["rig"].plant.law
                fc_true = law.coulomb(fl)
                ctrl.est.fc[:] = (1.0 + offset) * fc_true
                ctrl.est.fv[:] = (1.0 + offset) * law.viscous
                e = ctrl.est
                box["clipped"] = {
                    "fc": bool(np.any(e.fc > e.fc_hi_max) or np.any(e.fc < e.fc_lo_max)),
                    "fv": bool(np.any(e.fv > e.fv_hi) or np.any(e.fv < e.fv_lo))}
                np.clip(e.fc, e.fc_lo_max, e.fc_hi_max, out=e.fc)   # as reset() would
                np.clip(e.fv, e.fv_lo, e.fv_hi, out=e.fv)
                box["fc_start"] = e.fc.copy()
                box["fc_true_start"] = fc_true
                box["reset_cycle"] = box["cycle"]
            ctrl.reset = reset
        return ctrl

    def hook(cycle: int) -> None:
        box["cycle"] = cycle
        rig = box["rig"]
        if case == "load_change" and cycle == change_cycle:
            with rig.lock:
                rig.plant.set_payload(float(args_d["payload_kg"]))
        fl, nf = truth()
        ctrl = box["ctrl"]
        rows.append((cycle, ctrl.est.fc.copy(), ctrl.F_L_hat.copy(), fl, nf))

    laws.make_controller = make
    out = Path(args_d["out"]) / f"{case}-{controller}"
    t0 = time.perf_counter()
    try:
        res = simulate(cfg, RunOptions(trajectory=args_d["trajectory"], controller=controller,
                                       lockstep=True, out_dir=out, plots=False,
                                       handle_signals=False, fault_hook=hook, text=False),
                       echo=lambda s: None, rig_hook=rig_hook)
    finally:
        laws.make_controller = orig_make
    wall = time.perf_counter() - t0
    head, data = read_rows(out)              # the run's record (run.bin)
    col = {c: i for i, c in enumerate(head)}
    law = box["rig"].plant.law
    return {
        "exit_code": res.exit_code, "reason": res.summary.get("reason"), "wall_s": wall,
        "period": period, "change_cycle": change_cycle,
        "reset_cycle": box["reset_cycle"],
        "fc_start": box.get("fc_start"), "fc_true_start": box.get("fc_true_start"),
        "clipped": box.get("clipped"),
        "hook_cycle": np.array([r[0] for r in rows]),
        "fc_hat": np.array([r[1] for r in rows]), "fl_hat": np.array([r[2] for r in rows]),
        "fl": np.array([r[3] for r in rows]), "noise": np.array([r[4] for r in rows]),
        "law_offset": law.coulomb_offset, "law_slope": law.coulomb_slope,
        "rec_cycle": data[:, col["cycle"]], "window": data[:, col["window"]],
        "phase": data[:, col["phase"]],
        "q_d": data[:, [col[f"q_d{i}"] for i in range(6)]],
        "q": data[:, [col[f"q{i}"] for i in range(6)]],
    }


def _smooth(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1:
        return x
    k = np.ones(n) / n
    pad = np.pad(x, ((n // 2, n - 1 - n // 2), (0, 0)), mode="edge")
    return np.stack([np.convolve(pad[:, j], k, mode="valid") for j in range(x.shape[1])], 1)


DOF = {"surge": 0, "sway": 1, "heave": 2, "roll": 3, "pitch": 4, "yaw": 5}


def _analyse(r: dict[str, Any], case: str, args: argparse.Namespace, dof: int) -> dict[str, Any]:
    T = r["period"]
    cyc = r["hook_cycle"]
    fc_true = r["law_offset"] + r["law_slope"] * np.abs(r["fl"])
    if args.truth == "noisy":
        fc_true = fc_true * r["noise"]
    fc_true = _smooth(fc_true, max(1, int(round(args.truth_smooth_s / T))))
    rel = (r["fc_hat"] - fc_true) / fc_true
    # end of the evaluation window (cycle numbers of the record)
    win_cycles = r["rec_cycle"][r["window"] == 1.0]
    end_c = int(win_cycles.max()) if win_cycles.size else int(cyc.max())
    t0c = r["change_cycle"] if case == "load_change" else int(r["reset_cycle"] or 0)
    sel = (cyc >= t0c) & (cyc <= end_c)
    c_sel, rel_sel = cyc[sel], rel[sel]
    # a time is only counted if it is followed by at least min_hold_s within the tolerance
    last_ok = c_sel[-1] - int(round(args.min_hold_s / T))
    inside = np.all(np.abs(rel_sel) <= args.tol, axis=1)
    bad = np.nonzero(~inside)[0]
    if bad.size == 0:
        conv_c: int | None = int(c_sel[0])
    elif bad[-1] + 1 < c_sel.size:
        conv_c = int(c_sel[bad[-1] + 1])
    else:
        conv_c = None
    if conv_c is not None and conv_c > last_ok:
        conv_c = None
    per_leg = []
    for j in range(6):
        bj = np.nonzero(np.abs(rel_sel[:, j]) > args.tol)[0]
        per_leg.append(0.0 if bj.size == 0 else
                       (None if bj[-1] + 1 >= c_sel.size or c_sel[bj[-1] + 1] > last_ok else
                        round(float((c_sel[bj[-1] + 1] - t0c) * T), 4)))
    last = rel_sel[-1]

    def conv(tol: float) -> float | None:
        ok = np.all(np.abs(rel_sel) <= tol, axis=1)
        b = np.nonzero(~ok)[0]
        if b.size == 0:
            return 0.0
        if b[-1] + 1 >= c_sel.size or c_sel[b[-1] + 1] > last_ok:
            return None
        return round(float((c_sel[b[-1] + 1] - t0c) * T), 4)

    def at(ts: float) -> list[float] | None:
        i = np.searchsorted(c_sel, t0c + int(round(ts / T)))
        return None if i >= c_sel.size else [round(100 * float(x), 2) for x in rel_sel[i]]
    first_in = np.nonzero(inside)[0]
    d: dict[str, Any] = {
        "convergence_s": None if conv_c is None else round((conv_c - t0c) * T, 4),
        "convergence_s_per_leg": per_leg,
        "evaluated_until_s_after_event": round((end_c - t0c) * T, 3),
        "first_all_within_s": None if first_in.size == 0 else
        round(float((c_sel[first_in[0]] - t0c) * T), 4),
        "convergence_s_at_tolerance": {f"{int(round(100 * tl))}%": conv(tl)
                                       for tl in (0.05, 0.10, 0.15, 0.20)},
        "rel_error_pct_at_1s": at(1.0), "rel_error_pct_at_3s": at(3.0),
        "final_rel_error_pct": [round(100 * float(x), 2) for x in last],
        "max_rel_error_pct_at_event": [round(100 * float(x), 2) for x in rel_sel[0]],
        "final_fc_hat_n": [round(float(x), 2) for x in r["fc_hat"][sel][-1]],
        "final_fc_true_n": [round(float(x), 2) for x in fc_true[sel][-1]],
        "final_fl_hat_n": [round(float(x), 1) for x in r["fl_hat"][sel][-1]],
        "exit_code": r["exit_code"], "reason": r["reason"], "wall_s": round(r["wall_s"], 1),
    }
    # tracking error of the commanded DOF (record rows), window before vs after the event
    rc = r["rec_cycle"]
    err = r["q"][:, dof] - r["q_d"][:, dof]
    scale = 1e3 if dof < 3 else 180.0 / math.pi
    w = int(round(args.err_window_s / T))

    def mx(a: int, b: int) -> float | None:
        m = (rc >= a) & (rc < b) & (r["phase"] == 1.0)
        v = err[m]
        v = v[np.isfinite(v)]
        return round(float(np.max(np.abs(v)) * scale), 4) if v.size else None
    d["tracking_unit"] = "mm" if dof < 3 else "deg"
    if case == "load_change":
        fl = np.abs(r["fl"])
        n1 = int(round(1.0 / T))
        b = (cyc >= t0c - n1) & (cyc < t0c)
        a = (cyc >= t0c + n1) & (cyc < t0c + 2 * n1)
        fb = r["law_offset"] + r["law_slope"] * fl[b].mean(0)
        fa = r["law_offset"] + r["law_slope"] * fl[a].mean(0)
        d["true_fc_before_n"] = [round(float(x), 2) for x in fb]
        d["true_fc_after_n"] = [round(float(x), 2) for x in fa]
        d["true_fc_change_pct"] = [round(100 * float(x), 1) for x in (fa - fb) / fb]
        d["axial_load_before_n"] = [round(float(x), 1) for x in fl[b].mean(0)]
        d["axial_load_after_n"] = [round(float(x), 1) for x in fl[a].mean(0)]
        d["tracking_max_abs_before"] = mx(t0c - w, t0c)
        d["tracking_max_abs_after"] = mx(t0c, t0c + w)
        d["tracking_max_abs_after_2nd_window"] = mx(t0c + w, t0c + 2 * w)
        d["tracking_window_s"] = args.err_window_s
    else:
        d["start_fc_hat_n"] = [round(float(x), 2) for x in r["fc_start"]]
        d["start_fc_true_n"] = [round(float(x), 2) for x in r["fc_true_start"]]
        d["start_clipped_by_bounds"] = r["clipped"]
        mot = rc[r["window"] == 1.0]
        if mot.size:
            m0 = int(mot.min())
            d["tracking_max_abs_first_window_s"] = mx(m0, m0 + w)
            d["tracking_max_abs_eval_window"] = mx(m0, int(mot.max()) + 1)
    return d


def _job(item: tuple[str, str, dict[str, Any]]) -> tuple[str, str, dict[str, Any]]:
    ctrl, case, ad = item
    return ctrl, case, _run(ctrl, case, ad)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trajectory", default="heave")
    p.add_argument("--fast", default="RJTSC")
    p.add_argument("--conservative", default="RJSC")
    p.add_argument("--payload-kg", type=float, default=100.0)
    p.add_argument("--change-s", type=float, default=CHANGE_S,
                   help="time of the payload change since the loop's start (default: 3 s into "
                        "the heave evaluation window: move 2 s, hold 0.2 s, ramp-in 2 s)")
    p.add_argument("--offset", type=float, default=0.30)
    p.add_argument("--tol", type=float, default=0.05)
    p.add_argument("--min-hold-s", type=float, default=1.0,
                   help="a convergence time must be followed by at least this long within the "
                        "tolerance before the end of the window (else null)")
    p.add_argument("--truth", choices=("law", "noisy"), default="law")
    p.add_argument("--truth-smooth-s", type=float, default=0.1)
    p.add_argument("--err-window-s", type=float, default=2.0)
    p.add_argument("--periods", type=int, default=None,
                   help="evaluated periods of the motion (default: the trajectory file's)")
    p.add_argument("--cases", default="load_change,initial_offset")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--config",
                   default=str(ROOT / "config" / "identified" / "virtual-rig.yaml"),
                   help="the configuration of the 'identified' law: YAML merged over the "
                        "defaults (default: config/identified/virtual-rig.yaml, the per-leg laws "
                        "identify-friction --cylinders all found on the default rig)")
    p.add_argument("--laws", default="identified,nominal",
                   help="which friction laws the controllers start from and bound their "
                        "estimates with, in order; the first gives the top-level keys "
                        "(default identified,nominal)")
    p.add_argument("--gains", choices=("paper", "shipped"), default="paper",
                   help="RJTSC's gains: paper (config/paper/rjtsc.yaml: the paper's Gamma, the "
                        "one every estimator shares, so the two estimators differ only in their "
                        "bounds; default) or shipped (its tuned defaults, with its own Gamma)")
    p.add_argument("--out", default=None, help="keep the runs' records here")
    p.add_argument("--smoke", action="store_true",
                   help="the identified law only, a shortened heave run (see the docstring)")
    args = p.parse_args(argv)
    if args.smoke:
        args.laws = args.laws.split(",")[0]
        args.set = ["run.move_to_start_s=1.0"] + list(args.set)
        if args.change_s == CHANGE_S:
            args.change_s = SMOKE_CHANGE_S
    if args.gains == "paper":          # before the user's --set: those win
        from stewart_hil.study.variants import file_overrides

        args.set = file_overrides(PAPER) + list(args.set)
    out = args.out or tempfile.mkdtemp(prefix="stewart-est-")
    try:
        res = _main(p, args, out)
    finally:
        if args.out is None:
            shutil.rmtree(out, ignore_errors=True)
    print(json.dumps(res, indent=1, allow_nan=False, default=_jsonable))
    return 0


#: the payload's moment (s since the loop's start): 3 s into the heave evaluation window (move
#: 2 s, hold 0.2 s, ramp-in 2 s); smoke: 1 s into it (move 1 s, hold 0.2 s, ramp-in 0.5 s)
CHANGE_S = 7.2
SMOKE_CHANGE_S = 2.7
#: the smoke run's trajectory: heave with these timing keys changed
SMOKE_TIMING = {"periods": 1, "ramp_in_s": 0.5, "ramp_out_s": 0.5, "hold_end_s": 0.1}


def _trajectory_copy(name: str, out: str, changes: dict[str, Any]) -> str:
    """A copy of trajectory ``name`` (a file or a name under config/trajectories) with some
    timing keys changed, in ``out``; returns its path."""
    import yaml

    src = Path(name) if Path(name).suffix else \
        ROOT / "config" / "trajectories" / f"{name}.yaml"
    doc = yaml.safe_load(src.read_text())
    doc["trajectory"].update(changes)
    tag = "-".join(f"{k}{v}" for k, v in changes.items())
    path = Path(out) / f"{src.stem}-{tag}.yaml"
    Path(out).mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(doc))
    return str(path)


def _main(p: argparse.ArgumentParser, args: argparse.Namespace, out: str) -> dict[str, Any]:
    trajectory = args.trajectory
    changes: dict[str, Any] = dict(SMOKE_TIMING) if args.smoke else {}
    if args.periods is not None:     # a copy of the trajectory file with more periods
        changes["periods"] = int(args.periods)
    if changes:
        trajectory = _trajectory_copy(trajectory, out, changes)
    laws = [x for x in args.laws.split(",") if x]
    if not laws or any(x not in ("identified", "nominal") for x in laws):
        p.error("--laws: a list of identified, nominal")
    results: dict[str, dict[str, Any]] = {}
    for law in laws:
        config = args.config if law == "identified" else None
        sub = str(Path(out) / law)
        Path(sub).mkdir(parents=True, exist_ok=True)
        results[law] = _measure(args, config, trajectory, sub)
        results[law]["friction_law"] = (
            f"per-leg laws identified on this rig ({config})" if law == "identified" else
            "the nominal law of config/cylinder.yaml (paper 4.1) on every leg")
    first = results[laws[0]]
    res = {k: v for k, v in first.items()}
    res["smoke"] = args.smoke
    res["rjtsc_gains"] = args.gains
    res["laws"] = laws
    res["trajectory_timing_changes"] = changes
    res["set"] = list(args.set)
    res["records"] = out if args.out else None
    for law in laws[1:]:
        r = results[law]
        res[f"{law}_law"] = {k: r.get(k) for k in (
            "friction_law", "fast_convergence_s", "conservative_convergence_s", "speedup",
            "speedup_lower_bound")}
        res[f"{law}_law"]["initial_offset"] = {k: r.get("initial_offset", {}).get(k) for k in (
            "fast_convergence_s", "conservative_convergence_s", "speedup",
            "speedup_lower_bound")}
        res[f"{law}_law"]["details"] = {c: r.get(c) for c in ("load_change", "initial_offset")}
    res["verdict"] = _verdict(first, args, laws[0])
    return res


def _verdict(r: dict[str, Any], args: argparse.Namespace, law: str) -> dict[str, Any]:
    """Issue 4's goals on the first law's results."""
    v = Verdict(args.smoke)
    goal = float(r["speedup_goal"])
    cases = [c for c in ("load_change", "initial_offset") if c in r]
    runs = [d for c in cases for d in r[c]["details"].values()]
    v.check("runs_ended_normally", sum(d["exit_code"] != 0 for d in runs), "==", 0,
            kind="correctness", source="every lockstep run ended without a safe stop")
    if "load_change" in r:
        fc = r["load_change"]["details"][args.fast]["true_fc_change_pct"]
        v.check("payload_moves_true_fc_pct", min(fc), ">=", 25.0, kind="correctness",
                source="issue 4: the load change moves every leg's true Fc by >= 25 %")
    for c in cases:
        s = r[c]
        v.check(f"{c}_fast_converged_s", s["fast_convergence_s"], "<=",
                s["details"][args.fast]["evaluated_until_s_after_event"] - args.min_hold_s,
                kind="correctness",
                source=f"{args.fast} within {100 * args.tol:g} % of every leg's true Fc "
                       f"and staying there ({law} law)")
        sp = s["speedup"] if s["speedup"] is not None else s["speedup_lower_bound"]
        v.check(f"{c}_speedup", sp, ">=", goal, kind="correctness",
                source=f"issue 4: {args.fast} >= {goal:g}x faster than {args.conservative} "
                       f"to {100 * args.tol:g} % (a lower bound where {args.conservative} never "
                       f"got there)")
    if "initial_offset" in r:
        clipped = r["initial_offset"]["details"][args.fast]["start_clipped_by_bounds"]["fc"]
        v.check("initial_offset_fc_not_clipped", not clipped, "==", True, kind="correctness",
                source="the offset start is what it says: Fc +30 % within its bounds")
    return v.as_dict()


def _measure(args: argparse.Namespace, config: str | None, trajectory: str, out: str
             ) -> dict[str, Any]:
    """Both cases, fast against conservative, with the configuration ``config``."""
    ad = {"set": args.set, "config": config, "change_s": args.change_s,
          "payload_kg": args.payload_kg,
          "offset": args.offset, "trajectory": trajectory, "out": out}
    case_list = [c for c in args.cases.split(",") if c]
    items = [(c, case, ad) for case in case_list for c in (args.fast, args.conservative)]
    if args.jobs > 1:
        with ProcessPoolExecutor(args.jobs) as ex:
            results = list(ex.map(_job, items))
    else:
        results = [_job(i) for i in items]
    motion_dof = _motion_dof(trajectory)
    cases: dict[str, dict[str, Any]] = {c: {} for c in case_list}
    for ctrl, case, r in results:
        cases[case][ctrl] = _analyse(r, case, args, motion_dof)

    def summary(case: str) -> dict[str, Any]:
        f = cases[case][args.fast]["convergence_s"]
        c = cases[case][args.conservative]["convergence_s"]
        if f is not None and c is not None:
            sp: float | None = round(c / f, 2) if f > 0 else None
        else:
            sp = None
        # the same measure at looser tolerances (supplementary, to show the scale); where the
        # fast estimator converged and the conservative one did not, only a lower bound
        # ((the evaluated time - min_hold_s) / the fast time) is known
        by_tol: dict[str, Any] = {}
        df, dc = cases[case][args.fast], cases[case][args.conservative]
        for key, ft in df["convergence_s_at_tolerance"].items():
            ct = dc["convergence_s_at_tolerance"][key]
            e: dict[str, Any] = {"fast_s": ft, "conservative_s": ct,
                                 "speedup": round(ct / ft, 1) if ft and ct is not None else None}
            if ft and ct is None:
                e["speedup_lower_bound"] = round(
                    (dc["evaluated_until_s_after_event"] - args.min_hold_s) / ft, 1)
            by_tol[key] = e
        # the conservative estimate never came and stayed within the tolerance in the
        # evaluated time: only a lower bound of the speedup is known
        lb = by_tol.get(f"{int(round(100 * args.tol))}%", {}).get("speedup_lower_bound")
        return {"fast_convergence_s": f, "conservative_convergence_s": c, "speedup": sp,
                "speedup_lower_bound": lb,
                "fast": args.fast, "conservative": args.conservative,
                "by_tolerance": by_tol, "details": cases[case]}

    res: dict[str, Any] = {
        "bench": "estimator",
        "trajectory": args.trajectory, "periods": args.periods,
        "period_s": results[0][2]["period"],
        "payload_kg": args.payload_kg, "change_s": args.change_s,
        "initial_offset_fraction": args.offset, "tolerance": args.tol,
        "min_hold_s": args.min_hold_s,
        "truth": f"rig law Fc(|F_L|) per leg at the plant's axial load"
                 f"{' x noise factor' if args.truth == 'noisy' else ' (no 2 % noise)'}, "
                 f"moving average {args.truth_smooth_s} s",
        "speedup_goal": 3.0,
    }
    if "load_change" in cases:
        lc = summary("load_change")
        res.update({k: lc[k] for k in ("fast_convergence_s", "conservative_convergence_s",
                                       "speedup", "speedup_lower_bound")})
        res["load_change"] = lc
    if "initial_offset" in cases:
        res["initial_offset"] = summary("initial_offset")
    return res




def _jsonable(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def _motion_dof(name: str) -> int:
    from stewart_hil.config import load_config
    from stewart_hil.trajectory import load_trajectory

    m = load_trajectory(name, load_config(sets=BASE_SETS))
    sines = getattr(m, "sines", ())
    if not sines:
        return DOF.get(name, 2)
    return int(max(sines, key=lambda s: abs(s.amplitude)).dof)

if __name__ == "__main__":
    raise SystemExit(main())
