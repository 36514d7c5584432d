"""``simulate()`` without a ``bus_wrap`` injects the configuration's ``faults:`` section on the
master's side (what ``stewart-hil sim`` does by default), so that a run given as configuration
alone (a campaign's or a tuner's RunSpec) can carry faults: the tuner's one-period actuation
delay margin is ``faults.inject`` on the master's torque RPDOs."""

from __future__ import annotations

import json

from can.interfaces import virtual

from stewart_hil.config import load_config
from stewart_hil.runtime.loop import RunOptions
from stewart_hil.runtime.sim import simulate

from conftest import SHORT_ROLL

#: the paper's PID gains (100 / 10 / 5): stable with the extra period of delay too (the
#: 800 / 10 / 10 shipped until 24 Dec 2026 is not: the tuner's margin check sees that)
SETS = ["run.move_to_start_s=0.5", "run.stop_ramp_s=0.2", "can.commissioning=write",
        "control.pid.kp=[100, 100, 100, 100, 100, 100]", "control.pid.kd=[5, 5, 5, 5, 5, 5]"]
DELAY = "faults.inject=delay:syncs=1,ids=0x201-0x206,dir=tx"
CYCLES = 700                     # past the 0.5 s move to the start (318 cycles)


def _run(tmp_path, name: str, sets: list[str]) -> dict:
    traj = tmp_path / "short.yaml"
    traj.write_text(SHORT_ROLL)
    cfg = load_config(None, SETS + sets)
    opts = RunOptions(trajectory=str(traj), controller="PIDJSC", lockstep=True,
                      out_dir=tmp_path / name, plots=False, live=False, handle_signals=False,
                      max_cycles=CYCLES, text=False, mcap=False)
    before = set(virtual.channels)
    res = simulate(cfg, opts, echo=lambda line: None)
    assert not set(virtual.channels) - before
    assert res.exit_code == 0, res.summary.get("stop_reason")
    return json.loads((tmp_path / name / "run.json").read_text())


def test_the_faults_section_delays_the_torque_rpdos_by_one_sync(tmp_path):
    plain = _run(tmp_path, "plain", [])
    late = _run(tmp_path, "late", [DELAY])
    assert plain["faults_injected"] == {}
    ev = late["faults_injected"]["master"]
    assert {e["kind"] for e in ev} == {"delay"}
    assert {e["cob_id"] for e in ev} == set(range(0x201, 0x207))
    assert {e["detail"] for e in ev} == {"tx +1 syncs"}
    # every torque RPDO of the cyclic phase was held (six a cycle), nothing else
    assert len(ev) >= 6 * CYCLES * 0.9
    # and the loop saw it: the same run, the same rig, another result
    assert late["leg_tracking_errors"]["rms_error"] != plain["leg_tracking_errors"]["rms_error"]


def test_opts_faults_wins_over_the_section(tmp_path):
    rj = _run(tmp_path, "opt", [DELAY + ",count=6"])
    assert len(rj["faults_injected"]["master"]) == 6
