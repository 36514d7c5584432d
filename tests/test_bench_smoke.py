"""Benchmarks that cannot rot (issue 13): every script of tools/bench/ runs in its ``--smoke`` mode
as a subprocess and prints ONE JSON object whose ``verdict`` (tools/bench/_verdict.py,
tools/bench/README.md) is computed from what it measured.

Asserted: the exit status, exactly one JSON object on stdout, the verdict's structure, the
figures that must be finite numbers, and every *correctness* goal the bench judged (lockstep
facts that do not depend on the machine: an estimator converges, a fault is detected, the log
is complete). Never asserted: *performance* goals (this machine is shared and noisy; the full
benchmark judges speed). To add a bench, append a :class:`Bench` to :data:`BENCHES` (and take it
out of :data:`NOT_YET_LISTED`).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH_DIR = ROOT / "tools" / "bench"

pytest.importorskip("mujoco", reason="the benches run the rig's plant: the [rig] extra")


@dataclass(frozen=True)
class Bench:
    """One benchmark script and what its smoke run must show."""

    name: str                               # tools/bench/<name>.py
    timeout_s: float                        # the smoke run's limit (it takes far less)
    #: dotted paths into the JSON that must be finite numbers ("*": every value of a dict or
    #: every element of a list)
    finite: tuple[str, ...] = ()
    #: correctness goals known to fail, with the reason: asserted judged, not asserted passed
    known_failing: dict[str, str] = field(default_factory=dict)
    args: tuple[str, ...] = ("--smoke",)


BENCHES: list[Bench] = [
    Bench("can_loop", 60, finite=(
        "lockstep_cycles_per_s", "realtime_factor", "master_cpu_us_per_cycle",
        "master_control_thread_us_per_cycle", "rig_cpu_us_per_cycle", "rig_plant_us_per_cycle",
        "bus_load_default", "max_leg_error_mm", "start_leg_error_mm", "close_s",
        "log_frames_per_run.*")),
    Bench("control", 60, finite=("update_us.*", "update_wall_us.*.p50", "update_wall_us.*.p99")),
    Bench("model", 60, finite=(
        "plant_realtime_factor", "plant_realtime_factor_cpu", "ik_jacobian_us", "mcg_us",
        "fk_solves_per_s", "fk_tracker_solves_per_s", "precompute_60s_s",
        "plant_vs_model_max_error_m", "plant_vs_model_max_error_rad")),
    Bench("faults", 150, finite=(
        "runs", "wall_s", "kinds.*.runs", "kinds.*.injected", "kinds.*.detected",
        "kinds.*.max_overtravel_m", "kinds.*.rows_lost", "baseline.repeat_max_diff_mm"),
        known_failing={"safe_within_10_cycles_of_detection":
                       "bus-off is made safe by the drives' own watchdog, 12 periods after the "
                       "detection with the default drive.sync_timeout_periods (docs/safety.md); "
                       "busoff_safe_by_drive_watchdog judges that"}),
    Bench("sim", 150, finite=(
        "realtime_factor", "cycles_per_s", "parts_us.*", "overhead_ratio", "cpu_us_per_cycle",
        "compare_wall_s", "rss_growth_mb_per_hour", "close_s_per_hour", "reference_us.*",
        "numpy.realtime_factor", "numpy.speedup_median", "numpy.parts_us.*")),
    Bench("loop", 150, finite=(
        "platform.lateness_p99_us", "inprocess.lateness_p99_us", "two_process.lateness_p99_us",
        "two_process.tpdo_latency_p99_us", "two_process.interface_ping_pong_us.p50",
        "platform_round_trip.round_trip_p99_us",
        "two_process.tpdo_latency_p99_over_round_trip_us",
        "two_process.pacing.spun_us_per_cycle", "two_process.reference_us",
        "adaptive_spin.spun_us_per_cycle.delta_median",
        "burst.spun_us_per_cycle.delta_median", "burst.tpdo_latency_p99_us.delta_median",
        "compiled.controller_cpu_us.delta_median", "two_process_numpy.controller_cpu_us")),
    Bench("estimator", 150, finite=(
        "fast_convergence_s", "initial_offset.fast_convergence_s",
        "load_change.details.*.true_fc_change_pct.*",
        "load_change.details.*.final_rel_error_pct.*")),
    # issue 14: a local Ray (about 7 s to start) and a few short runs
    Bench("campaign", 150, finite=(
        "runs_per_hour.*", "scaling", "overhead_fraction", "engine_overhead_fraction",
        "bare_s_per_run", "ray_s_per_run.*", "run_s_inside_worker.*")),
    # a campaign worker's memory over runs (docs/study.md): four tiny runs in-process
    Bench("worker_memory", 60, finite=("rss_growth_mb_per_run", "run_wall_s_median",
                                       "rss_after_mb.*")),
    # issue 15: a local Ray and a tiny tuning (one rig, two trials, no margins)
    Bench("tune", 150, finite=(
        "trials_per_hour", "measure.s_per_trial", "measure.s_per_run",
        "measure.run_s_effective", "budget.hours_trials", "budget.hours_with_margins")),
]

#: scripts of tools/bench/ not (yet) in BENCHES
NOT_YET_LISTED: set[str] = set()

VERDICT_KEYS = {"smoke", "goals", "passed", "not_judged", "failed", "ok"}
GOAL_KEYS = {"measured", "op", "target", "kind", "source", "stretch"}


def _finite(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _values(obj: Any, path: str) -> list[tuple[str, Any]]:
    """Every (path, value) the dotted ``path`` names in ``obj``; a missing key fails."""
    out = [("", obj)]
    for part in path.split("."):
        nxt = []
        for where, o in out:
            if part == "*":
                items = o.items() if isinstance(o, dict) else enumerate(o)
                nxt += [(f"{where}.{k}", v) for k, v in items]
            else:
                assert isinstance(o, dict) and part in o, f"{path}: no {part!r} at {where or '.'}"
                nxt.append((f"{where}.{part}", o[part]))
        out = nxt
    return out


def run_smoke(bench: Bench, cwd: Path) -> tuple[dict[str, Any], float]:
    """Run the bench; returns its one JSON object and the wall time."""
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, str(BENCH_DIR / f"{bench.name}.py"), *bench.args],
                       cwd=cwd, capture_output=True, text=True, timeout=bench.timeout_s,
                       check=False)
    wall = time.perf_counter() - t0
    tail = p.stderr.strip().splitlines()[-15:]
    assert p.returncode == 0, f"{bench.name} exited {p.returncode}:\n" + "\n".join(tail)
    text = p.stdout.strip()
    try:
        obj, end = json.JSONDecoder().raw_decode(text)
    except json.JSONDecodeError as exc:
        raise AssertionError(f"{bench.name}: stdout is not one JSON object: {exc}: "
                             f"{text[:300]!r}") from exc
    assert text[end:].strip() == "", \
        f"{bench.name}: more than one JSON object on stdout: {text[end:end + 200]!r}"
    assert isinstance(obj, dict), f"{bench.name}: the JSON is not an object"
    return obj, wall


def check_verdict(name: str, v: Any, known_failing: dict[str, str]) -> None:
    """The verdict's shape, and that it is consistent with its own goals."""
    assert isinstance(v, dict) and set(v) == VERDICT_KEYS, f"{name}: verdict keys {v!r}"
    assert v["smoke"] is True, f"{name}: a smoke run's verdict says smoke: {v['smoke']!r}"
    goals, passed = v["goals"], v["passed"]
    assert goals and set(goals) == set(passed), f"{name}: goals and passed differ"
    assert set(known_failing) <= set(goals), f"{name}: known failing goals not judged"
    assert set(v["not_judged"]) == {k for k, p in passed.items() if p is None}, name
    for k, g in goals.items():
        desc = f"{name}: goal {k} {g}"
        assert set(g) == GOAL_KEYS, desc
        assert g["op"] in (">=", "<=", "=="), desc
        assert g["kind"] in ("performance", "correctness"), desc
        assert isinstance(g["stretch"], bool) and isinstance(g["source"], str) and g["source"]
        p = passed[k]
        assert p is None or isinstance(p, bool), desc
        if p is None:
            assert isinstance(v["not_judged"][k], str) and v["not_judged"][k], desc
            assert k not in known_failing, desc
        elif g["op"] != "==" and g["measured"] is not None:
            assert _finite(g["measured"]) and _finite(g["target"]), desc
        if p is True and g["op"] != "==":      # the judgment matches the figures
            m, t = g["measured"], g["target"]
            assert (m >= t) if g["op"] == ">=" else (m <= t), desc
    failed = [k for k, p in passed.items() if p is False and not goals[k]["stretch"]]
    assert v["failed"] == failed, f"{name}: failed {v['failed']} != {failed}"
    assert v["ok"] is (not failed), name


@pytest.mark.parametrize("bench", BENCHES, ids=[b.name for b in BENCHES])
def test_bench_smoke(bench: Bench, tmp_path: Path) -> None:
    obj, wall = run_smoke(bench, tmp_path)
    print(f"{bench.name} --smoke: {wall:.1f} s")
    assert obj.get("smoke") is True, f"{bench.name}: the JSON does not say smoke: true"
    check_verdict(bench.name, obj.get("verdict"), bench.known_failing)
    for path in bench.finite:
        for where, x in _values(obj, path):
            assert _finite(x), f"{bench.name}: {where} = {x!r} is not a finite number"
    v = obj["verdict"]
    wrong = {k: (v["goals"][k]["measured"], v["goals"][k]["op"], v["goals"][k]["target"],
                 v["goals"][k]["source"])
             for k, p in v["passed"].items()
             if p is False and v["goals"][k]["kind"] == "correctness"
             and k not in bench.known_failing}
    assert not wrong, f"{bench.name}: correctness goals not met: {wrong}"


def test_every_bench_is_listed() -> None:
    """A new script under tools/bench/ gets a smoke run here (or an entry in NOT_YET_LISTED)."""
    scripts = {p.stem for p in BENCH_DIR.glob("*.py") if not p.name.startswith("_")}
    listed = {b.name for b in BENCHES}
    assert not listed & NOT_YET_LISTED
    assert scripts - listed <= NOT_YET_LISTED, f"not smoke-tested: {scripts - listed}"
