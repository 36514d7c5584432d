"""The run loop in real time (paced, not lockstep) against the in-process virtual rig, at a
relaxed 10 ms period any host holds: in real time each cycle's FK, safety checks and record row
are finished inside the next cycle's TPDO wait (loop.py). The record must still hold every cycle
in order, and a fault in a measurement must still stop the run, one cycle later at most: zero
force in the cycle that found it, the quick stop in the next.

Timing itself is measured by tools/bench/loop.py, never asserted here."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.runtime.loop import PHASES, RunOptions
from stewart_hil.runtime.sim import simulate

from conftest import PAPER_RJTSC, SHORT_ROLL, assert_no_leaks, offset_position

SETS = ["run.lockstep=false", "run.period_s=0.01", "run.move_to_start_s=0.5",
        "run.stop_ramp_s=0.1"]
#: the paper-gain RJTSC: RJTSC's shipped gains were tuned at 1.57 ms and checked at 2 ms, and
#: a 10 ms loop is not theirs (with this 0.5 s move to the start they safe-stop there:
#: docs/control.md, section 8); what is tested here is the loop, not the law
PAPER = PAPER_RJTSC
TRAJ = SHORT_ROLL


@pytest.fixture(autouse=True)
def no_leaks():
    yield
    assert_no_leaks("stewart-hil-sim-")


@pytest.fixture()
def traj(tmp_path):
    p = tmp_path / "short.yaml"
    p.write_text(TRAJ)
    return str(p)


def _run(tmp_path, traj, hooks=(), cycles=120):
    cfg = load_config(PAPER, SETS)
    out = tmp_path / f"run-{time.monotonic_ns()}"
    opts = RunOptions(trajectory=traj, lockstep=False, out_dir=out, max_cycles=cycles,
                      plots=False, handle_signals=False)

    def rig_hook(rig):
        for h in hooks:
            h(rig)

    lines: list[str] = []
    res = simulate(cfg, opts, echo=lines.append, rig_hook=rig_hook)
    rj = json.loads((out / "run.json").read_text())
    data = np.atleast_1d(np.genfromtxt(out / "run.csv", delimiter=",", names=True))
    return res, rj, data, lines


def test_a_paced_run_records_every_cycle_in_order(tmp_path, traj):
    res, rj, data, _ = _run(tmp_path, traj)
    assert res.exit_code == 0, rj["stop_reason"]
    assert rj["timing"]["lockstep"] is False
    assert rj["rows"] == len(data) == rj["safety"]["syncs_in_loop"]
    assert rj["safety"]["rows_lost"] == 0
    assert np.array_equal(data["cycle"], np.arange(len(data)))
    assert np.all(np.diff(data["sync"]) == 1)           # one row per SYNC, none twice
    assert np.all(np.isfinite(data["y0"])) and np.all(data["fk_ok"] == 1.0)
    assert np.all(np.isfinite(data["lateness_s"]))       # every row was paced
    # the deferred part ran for every row: FK poses and the timing of each cycle's own path
    assert np.all(np.isfinite(data["q3"]))
    assert np.all(data["cycle_s"] >= data["tpdo_latency_s"])
    assert isinstance(rj["timing"]["skipped_deadlines"], int)
    assert data["phase"][-1] == PHASES["hold"]
    assert rj["safety"]["drives_disabled"] is True


def test_a_fault_found_by_the_deferred_checks_stops_the_run_one_cycle_later(tmp_path, traj):
    at = 90
    res, rj, data, lines = _run(tmp_path, traj, hooks=[offset_position(4, at, 2 ** 20)])
    assert res.exit_code == 1
    ss = rj["safe_stop"]
    assert ss["kind"] == "leg_rate" and ss["legs"] == [4] and ss["sync"] == at   # that sample
    row = int(np.flatnonzero(data["sync"] == at)[0])
    u_cols = [f"u{i}" for i in range(6)]
    assert np.any(np.array([data[c][row - 1] for c in u_cols]) != 0.0)   # forces before it
    # found while the next cycle waited for its TPDOs: that cycle sends zero force ...
    assert all(data[c][row + 1] == 0.0 for c in u_cols)
    # ... and the one after it is the safe stop (quick stop)
    assert data["phase"][row + 2] == PHASES["safe_stop"]
    assert data["phase"][row + 1] != PHASES["safe_stop"]
    assert rj["rows"] == len(data) == rj["safety"]["syncs_in_loop"]
    assert rj["safety"]["rows_lost"] == 0
    assert rj["safety"]["drives_disabled"] is True
