"""The run loop's reactions end to end, in lockstep against the in-process virtual rig: tolerated
faults are flagged and the run goes on; every other fault is a safe stop (quick stop, disable,
the reason in run.json, exit status 1) with the record complete up to the stop; a non-finite
force is never sent; the drives time out on their own when the master dies."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest
from can.interfaces import virtual

from stewart_hil import cia402
from stewart_hil.config import load_config
from stewart_hil.inject import wrap
from stewart_hil.runtime.loop import PHASES, RunOptions
from stewart_hil.runtime.safety import rig_fault_hook
from stewart_hil.runtime.sim import simulate

from conftest import SHORT_ROLL, offset_position

SETS = ["run.lockstep=true", "run.move_to_start_s=0.5", "run.stop_ramp_s=0.2"]
TRAJ = SHORT_ROLL
OFF = {s.name for s in (cia402.State.SWITCH_ON_DISABLED, cia402.State.READY_TO_SWITCH_ON,
                        cia402.State.SWITCHED_ON, cia402.State.FAULT)}


@pytest.fixture(autouse=True)
def no_leaked_buses():
    before = set(virtual.channels)
    yield
    assert not set(virtual.channels) - before, "virtual buses left open"


@pytest.fixture()
def traj(tmp_path):
    p = tmp_path / "short.yaml"
    p.write_text(TRAJ)
    return str(p)


def sim(tmp_path, traj, spec=None, side="master", cycles=250, sets=(), hooks=(), **kw):
    """One short run; returns (result, run.json, run.csv as a structured array, rig, wrappers)."""
    cfg = load_config(None, SETS + list(sets))
    out = tmp_path / f"run-{time.monotonic_ns()}"
    wrappers = {}
    held = {}

    def bus_wrap(bus, which):
        w = wrap(bus, spec if which == side else None, close_inner=False)
        wrappers[which] = w
        opts.injectors.append((which, w))
        return w

    def rig_hook(rig):
        held["rig"] = rig
        for w in wrappers.values():
            w.add_hook(rig_fault_hook(rig))
        for h in hooks:
            h(rig)

    opts = RunOptions(trajectory=traj, lockstep=True, out_dir=out, max_cycles=cycles,
                      plots=False, handle_signals=False, **kw)
    lines = []
    try:
        res = simulate(cfg, opts, echo=lines.append, rig_hook=rig_hook, bus_wrap=bus_wrap)
    finally:
        for w in wrappers.values():
            w.shutdown()
    rj = json.loads((out / "run.json").read_text())
    data = np.atleast_1d(np.genfromtxt(out / "run.csv", delimiter=",", names=True))
    return res, rj, data, held["rig"], wrappers, lines


def assert_complete(rj, data):
    """Every loop cycle has its row, in order, and the record says so."""
    assert rj["rows"] == len(data) == rj["safety"]["syncs_in_loop"]
    assert rj["safety"]["rows_lost"] == 0
    assert np.array_equal(data["cycle"], np.arange(len(data)))
    assert np.array_equal(data["sync"], np.arange(len(data)) + rj["safety"]["startup_syncs"] + 1)


def test_clean_run_exit_0_record_complete_drives_disabled(tmp_path, traj):
    res, rj, data, rig, _, lines = sim(tmp_path, traj)
    assert res.exit_code == 0 and rj["exit_code"] == 0
    assert rj["safe_stop"] is None and not rj["fault"]
    assert rj["stop_reason"].startswith("cycle limit")
    assert_complete(rj, data)
    assert set(rj["safety"]["final_drive_states"].values()) <= OFF
    assert rj["safety"]["drives_disabled"] is True
    assert all(d.state in (cia402.State.READY_TO_SWITCH_ON, cia402.State.SWITCH_ON_DISABLED)
               for d in rig.drives)
    assert (data["phase"] == PHASES["enable"]).sum() >= 1
    assert any("operation enabled" in line for line in lines)
    assert Path(rj["can_log"]).read_text().rstrip().endswith("End TriggerBlock")


def test_drive_fault_is_a_safe_stop_with_quick_stop(tmp_path, traj):
    at = 150
    res, rj, data, rig, w, lines = sim(tmp_path, traj, f"emcy:node=3,at={at},code=0x2310,frame=0",
                                       side="rig")
    assert res.exit_code == 1 and rj["exit_code"] == 1
    ss = rj["safe_stop"]
    assert ss["kind"] == "drive_emcy" and ss["nodes"] == [3] and ss["sync"] == at
    assert "EMCY 0x2310" in ss["message"]
    assert sum(1 for line in lines if line.startswith("SAFE STOP")) == 1
    assert_complete(rj, data)
    safe = data["phase"] == PHASES["safe_stop"]
    assert safe.any() and data["sync"][safe][0] == at + 1
    assert np.all(data["u0"][safe] == 0.0)                 # no controller force after the stop
    assert rig.drive(3).state is cia402.State.FAULT
    # the others were quick-stopped by the master and ended with their torque off
    assert all(d.state.name in OFF for d in rig.drives)
    assert rj["safety"]["drives_disabled"] is True
    assert rj["faults_injected"]["rig"][0]["kind"] == "emcy"


def test_one_lost_tpdo_is_tolerated_and_flagged(tmp_path, traj):
    at = 120
    res, rj, data, *_ = sim(tmp_path, traj, f"drop:ids=0x182,dir=rx,count=1,at={at}")
    assert res.exit_code == 0, rj["stop_reason"]
    row = np.flatnonzero(data["sync"] == at)[0]
    assert data["age1"][row] == 1 and data["age1"][row + 1] == 0
    assert int(data["flags"][row]) & 1
    assert rj["safety"]["cycles_with_stale_tpdo"] == 1
    assert_complete(rj, data)


def test_a_silent_node_is_a_stale_safe_stop_after_stale_cycles(tmp_path, traj):
    at = 130
    res, rj, data, rig, *_ = sim(tmp_path, traj, f"silent:node=5,dir=rx,at={at}")
    limit = load_config()["can"]["stale_cycles"]
    assert res.exit_code == 1
    ss = rj["safe_stop"]
    assert ss["kind"] == "stale" and ss["nodes"] == [5] and ss["sync"] == at + limit
    rows = data["sync"] >= at
    assert list(data["age4"][rows][: limit + 1]) == list(range(1, limit + 2))
    assert_complete(rj, data)
    # node 5 still hears the master: it got the quick stop and switched its torque off
    assert rig.drive(5).state.name in OFF
    assert rj["safety"]["final_drive_states"]["5"] is None     # but could not confirm it


def test_bus_off_leaves_the_drives_to_their_watchdogs(tmp_path, traj):
    at = 100
    res, rj, data, rig, *_ = sim(tmp_path, traj, f"busoff:at={at},cycles=500")
    assert res.exit_code == 1 and rj["safe_stop"]["kind"] == "stale"
    assert rj["safety"]["drives_disabled"] is False          # honest: nothing confirmed
    assert any("bus-off" in p for p in rj["shutdown_problems"])
    assert_complete(rj, data)


def test_an_implausible_leg_jump_is_a_safe_stop_in_that_cycle(tmp_path, traj):
    at = 140
    res, rj, data, *_ = sim(tmp_path, traj, hooks=[offset_position(4, at, 2 ** 20)])  # 5 mm
    assert res.exit_code == 1
    ss = rj["safe_stop"]
    assert ss["kind"] == "leg_rate" and ss["legs"] == [4] and ss["sync"] == at
    assert re.search(r"leg 4 moved 5\.\d+ mm in 1 cycle ", ss["message"])
    assert_complete(rj, data)


def test_a_jump_within_the_plausible_rate_is_used_as_measured(tmp_path, traj):
    at = 140
    res, rj, data, *_ = sim(tmp_path, traj, hooks=[offset_position(4, at, 2 ** 12)])  # 20 um
    assert res.exit_code == 0, rj["stop_reason"]
    row = int(np.flatnonzero(data["sync"] == at)[0])
    y = data["y3"]
    spike = y[row] - 0.5 * (y[row - 1] + y[row + 1])          # the motion is smooth
    step = 2 ** 12 * 0.005 / 2 ** 20                          # 4096 counts at 5 mm / 2^20
    assert abs(spike - step) < 0.25 * step                    # the sample is in the record


def test_wrong_length_and_unknown_frames_are_counted_and_ignored(tmp_path, traj):
    def noisy(rig):
        orig = rig.sync

        def sync(cob=None):
            orig(cob)
            if rig.cycles % 50 == 0:
                rig._send(0x181, b"\x01\x02")            # TPDO1 of node 1, 2 bytes (4 mapped)
                rig._send(0x6F0, b"\xff" * 8)            # nobody's id
        rig.sync = sync

    res, rj, data, rig, *_ = sim(tmp_path, traj, hooks=[noisy],
                                 spec="corrupt:ids=0x201-0x206,dir=rx,mode=dlc,dlc=1,rate=0.02",
                                 side="rig")
    assert res.exit_code == 0, rj["stop_reason"]
    c = rj["bus_counters"]
    assert c["bad_length"] >= 3 and c["unknown_id"] >= 3
    assert rig.counters()["drive_bad_length_frames"] > 0     # the rig side counted its own
    assert_complete(rj, data)


def test_a_non_finite_force_is_never_sent(tmp_path, traj, monkeypatch):
    import stewart_hil.control.laws as laws

    real = laws.make_controller
    calls = {"n": 0}

    def poisoned(*a, **k):
        c = real(*a, **k)
        update = c.update

        def bad_update(k_, y):
            calls["n"] += 1
            u = update(k_, y)
            return np.full(6, np.nan) if calls["n"] == 60 else u
        c.update = bad_update
        return c

    monkeypatch.setattr(laws, "make_controller", poisoned)
    torques = []

    def watch(rig):
        orig = rig.sync

        def sync(cob=None):
            torques.append([d.target_torque for d in rig.drives])
            orig(cob)
        rig.sync = sync

    res, rj, data, rig, *_ = sim(tmp_path, traj, hooks=[watch])
    assert res.exit_code == 1
    assert rj["safe_stop"]["kind"] == "command"
    assert "non-finite force" in rj["safe_stop"]["message"]
    row = int(np.flatnonzero(np.isnan(data["u0"]))[0])
    assert data["phase"][row + 1] == PHASES["safe_stop"]
    sync = int(data["sync"][row])
    # torques[i]: the targets the drives hold at the start of rig SYNC i + 1, i.e. what the
    # master wrote in the cycle of SYNC i - 1 (applied by the drives on SYNC i)
    t = np.array(torques, dtype=float)
    assert np.all(t[sync + 1] == 0)        # the cycle with the NaN force: zero torque went out
    assert np.all(t[sync] != 0)            # the cycle before: the controller's forces
    assert_complete(rj, data)


def test_commands_saturate_at_the_cylinder_limit(cfg, model):
    from stewart_hil.control.laws import STATUS_SATURATED, make_controller
    from stewart_hil.trajectory import prepare

    peak = cfg["cylinder"]["motor"]["peak_torque_nm"] * 2 * np.pi / cfg["cylinder"][
        "screw_lead_m"] * cfg["control"]["force_fraction"]
    table = prepare("roll", cfg, model)
    for name in ("RJTSC", "RJSC", "PIDJSC"):
        c = make_controller(name, cfg, model)
        c.reset(table)
        far = table.y_d[10] + np.array([0.1, -0.1, 0.1, -0.1, 0.1, -0.1])
        u = c.update(10, far)
        assert np.all(np.abs(u) <= peak * (1 + 1e-12)), name
        assert np.isclose(np.max(np.abs(u)), peak), name
        assert c.status & STATUS_SATURATED, name


def test_master_death_leaves_the_drives_to_time_out(cfg, tmp_path):
    """The master stops abruptly (no disable, no SYNC, no heartbeat), as a killed process would:
    every drive faults by its own watchdog (heartbeat consumer of the master / SYNC timeout)."""
    import can

    from drives.rig import Rig
    from stewart_hil.bus.hardware import DriveInterface

    c = cfg.with_overrides(["can.interface=virtual", "can.channel=master-death",
                            "run.lockstep=true"])
    with can.Bus(interface="virtual", channel="master-death") as rb, \
            can.Bus(interface="virtual", channel="master-death") as mb, Rig(c, rb) as rig:
        hw = DriveInterface(c, bus=mb, log_path=tmp_path / "can", echo=None)
        hw.configure()
        hw.begin_cyclic()
        hw.request_enable()
        for k in range(2000):
            hw.sync()
            hw.wait_tpdos(1.0)
            hw.read()
            hw.write(np.zeros(6))
            if hw.state.value == "active" and k > 20:
                break
        assert hw.state.value == "active", hw.fault_reason
        assert all(d.state is cia402.State.OPERATION_ENABLED for d in rig.drives)
        # death: the heartbeat thread and every send stop at once; nothing is disabled
        hw.link.stop_heartbeat()
        t0 = time.monotonic()
        consumer = c["drive"]["heartbeat_consumer_ms"] * 1e-3
        lockstep = c["drive"]["lockstep_timeout_s"]
        deadline = t0 + max(consumer, lockstep) + 5.0
        while time.monotonic() < deadline and not all(
                d.state is cia402.State.FAULT for d in rig.drives):
            time.sleep(0.02)
        codes = {d.error_code for d in rig.drives}
        desc = [(d.node_id, d.state.name, hex(d.error_code)) for d in rig.drives]
        assert all(d.state is cia402.State.FAULT for d in rig.drives), desc
        assert all(d.torque_nm == 0.0 for d in rig.drives)
        assert codes <= {cia402.EMCY_HEARTBEAT, cia402.EMCY_SYNC_TIMEOUT}, desc
        hw.close()


def test_run_command_injects_faults_on_the_bus_it_opens(tmp_path, traj, capsys):
    """`stewart-hil run --faults ...` against a rig on the same virtual channel: the master's own
    bus is wrapped, the fault is tolerated and flagged, logged in run.json."""
    import can

    from drives.rig import Rig
    from stewart_hil.cli import main

    ch = f"run-cmd-{time.monotonic_ns()}"
    cfg = load_config(None, SETS + ["can.interface=virtual", f"can.channel={ch}"])
    with can.Bus(interface="virtual", channel=ch) as rb, Rig(cfg, rb, lockstep=True):
        code = main(["run", "--interface", "virtual", "--channel", ch, "--trajectory", traj,
                     "--lockstep", "--cycles", "200", "--out", str(tmp_path / "r"), "--no-live",
                     "--faults", "drop:ids=0x186,dir=rx,count=1,at=120",
                     *sum((["--set", s] for s in SETS), [])])
    out = capsys.readouterr().out
    assert code == 0, out
    rj = json.loads((tmp_path / "r" / "run.json").read_text())
    ev = rj["faults_injected"]["master"]
    assert len(ev) == 1 and ev[0]["kind"] == "drop" and ev[0]["cycle"] == 120
    data = np.atleast_1d(np.genfromtxt(tmp_path / "r" / "run.csv", delimiter=",", names=True))
    assert data["age5"][np.flatnonzero(data["sync"] == 120)[0]] == 1
    assert_complete(rj, data)
