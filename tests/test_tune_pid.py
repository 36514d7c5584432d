"""tools/tune_pid.py without the rig: its cost reads compare results as the paper's bounds say,
and its cache and pruning leave every decision of tune_gains unchanged (fake motions)."""

import importlib.util
import math
from pathlib import Path

import pytest

from stewart_hil.control.tuning import tune_gains

_path = Path(__file__).resolve().parents[1] / "tools" / "tune_pid.py"
_spec = importlib.util.spec_from_file_location("tune_pid", _path)
tp = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(tp)


def _res(err, unit, **kw):
    r = {"score": {"max_abs_error": err, "rms_error": err / 2, "unit": unit}, "fault": None,
         "exit_code": 0, "stop_reason": "end of motion"}
    r.update(kw)
    return r


def test_motion_cost_divides_by_the_paper_bound_and_flags_bad_runs():
    assert tp.motion_cost(_res(0.05, "deg")) == pytest.approx(0.5)
    assert tp.motion_cost(_res(1.4, "mm")) == pytest.approx(2.0)
    assert tp.motion_cost(_res(0.05, "deg", fault="following error")) == math.inf
    assert tp.motion_cost(_res(0.05, "deg", stop_reason="cycle limit (10 cycles)")) == math.inf
    assert tp.motion_cost(_res(0.05, "deg", exit_code=3)) == math.inf
    assert tp.motion_cost({"score": None, "stop_reason": "end of motion"}) == math.inf


def test_report_cost_is_the_worst_motion_of_a_compare_report():
    res = {m: {"max_abs_error": 0.02, "unit": "deg", "fault": None}
           for m in ("roll", "pitch", "yaw")}
    res.update({m: {"max_abs_error": 0.35, "unit": "mm", "fault": None}
                for m in ("surge", "sway", "heave")})
    res["sway"]["max_abs_error"] = 1.05
    report = {"results": {"PIDJSC": res}}
    assert tp.report_cost(report) == pytest.approx(1.5)
    res["roll"]["fault"] = "x"
    assert tp.report_cost(report) == math.inf


def _fake(g, m):
    # a smooth bowl per motion with different minima: the max over motions is the cost
    c = {"roll": (80, 12, 4), "pitch": (150, 8, 6), "yaw": (120, 20, 5), "surge": (200, 10, 3),
         "sway": (90, 15, 7), "heave": (110, 9, 4)}[m]
    return 0.2 + sum(math.log(g[k] / v) ** 2 for k, v in zip(tp.NAMES, c)) * (1 + 0.1 * len(m))


def test_pruning_and_cache_do_not_change_the_search():
    start = {"kp": 100.0, "ki": 10.0, "kd": 5.0}
    plain = tune_gains(lambda g: max(_fake(g, m) for m in tp.MOTIONS), start)
    calls = []

    def run(g, m):
        calls.append(m)
        return _fake(g, m)

    ev = tp.Evaluator(run, tp.MOTIONS)
    pruned = tune_gains(ev, start)
    assert pruned.gains == plain.gains and pruned.cost == pytest.approx(plain.cost)
    assert pruned.evaluations == plain.evaluations
    assert len(calls) < 6 * plain.evaluations * 0.7          # it really saves runs
    assert any(r["status"] == "pruned" for r in ev.trace)
    # a pruned point's value is a lower bound of its true cost
    for r in ev.trace:
        true = max(_fake(r["gains"], m) for m in tp.MOTIONS)
        assert r["cost"] <= true + 1e-12
        if r["status"] == "full":
            assert r["cost"] == pytest.approx(true)
    steps = tp.accepted_steps(pruned.history, list(start),
                              [(0.5, 0.7071, 1.4142, 2.0),
                               tuple(math.sqrt(f) for f in (0.5, 0.7071, 1.4142, 2.0))], 4, 0.02)
    assert steps[0]["gains"] == start and steps[-1]["gains"] == pruned.gains
    assert [s["cost"] for s in steps] == sorted((s["cost"] for s in steps), reverse=True)


def test_a_stop_returns_the_best_accepted_so_far():
    start = {"kp": 100.0, "ki": 10.0, "kd": 5.0}
    ev = tp.Evaluator(_fake, tp.MOTIONS, max_evals=6)
    res = tune_gains(ev, start)
    assert ev.stopped == "max_evals"
    assert all(r["new_runs"] == 0 for r in ev.trace[6:])     # nothing runs after the stop
    assert any(r["status"].startswith("not run") for r in ev.trace[6:])
    full = [r for r in ev.trace if r["status"] == "full"]
    assert any(r["gains"] == res.gains and r["cost"] == res.cost for r in full)
    assert res.cost <= full[0]["cost"]
