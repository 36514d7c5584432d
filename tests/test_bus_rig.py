"""Master + rig over python-can's ``virtual`` interface, in one process, in lockstep.

The master (stewart_hil.bus) commissions the six emulated drives of the rig (drives.rig) and runs
a simple leg-space PD for 2 s of rig time: it moves the platform from the rig's initial pose to
home and holds it there. The platform must hold the pose, and the CAN log of the run must replay
to exactly the leg positions the master read.
"""

from __future__ import annotations

import time

import itertools

import can
import numpy as np
import pytest

from conftest import assert_no_leaks

from stewart_hil import cia402
from stewart_hil.bus import DriveInterface, Lifecycle, replay
from stewart_hil.config import load_config
from stewart_hil.errors import CommsError
from stewart_hil.model import Model, inverse_kinematics, joint_space_terms

rig_mod = pytest.importorskip("drives.rig", reason="the rig (drives/rig) is not installed")
pytest.importorskip("mujoco", reason="the rig's plant needs the [rig] extra (mujoco)")

_ch = itertools.count()
TPDO_TIMEOUT_S = 2.0   # per cycle; generous on a loaded 2-core machine (lockstep: no deadline)




@pytest.fixture(autouse=True)
def no_leaked_threads_or_buses():
    """Fail a test that leaves a master/rig thread or a virtual bus of its own behind."""
    yield
    assert_no_leaks("test-bus-")


def make_cfg(*sets: str):
    return load_config(sets=[f"can.channel=test-bus-rig-{next(_ch)}", "run.lockstep=true",
                             "can.log_flush_s=0", *sets])


class Setup:
    def __init__(self, cfg, tmp_path, **rig_kw):
        self.cfg = cfg
        self.rig_bus = can.Bus(interface="virtual", channel=cfg["can"]["channel"])
        self.rig = rig_mod.Rig(cfg, self.rig_bus, lockstep=True, **rig_kw)
        self.rig.start()
        self.lines: list[str] = []
        self.hw = DriveInterface(cfg, log_path=tmp_path / "can", echo=self.lines.append)

    def close(self):
        try:
            self.hw.close()
        finally:
            self.rig.stop()
            self.rig_bus.shutdown()


@pytest.fixture
def setup(tmp_path):
    made: list[Setup] = []

    def make(*sets, **rig_kw):
        s = Setup(make_cfg(*sets), tmp_path, **rig_kw)
        made.append(s)
        return s

    yield make
    for s in made:
        s.close()


def quintic(s: float) -> tuple[float, float]:
    s = min(max(s, 0.0), 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


def test_commission_and_hold_home_for_2s_lockstep_then_replay(setup):
    s = setup()
    cfg, hw, rig = s.cfg, s.hw, s.rig
    model = Model.from_config(cfg)
    home = inverse_kinematics(model, np.zeros(6)).lengths
    gravity = joint_space_terms(model, np.zeros(6), np.zeros(6)).G1  # static leg loads, N
    T = cfg["run"]["period_s"]
    n_cycles = int(round(2.0 / T))
    move_s = 0.6
    kp, kd, f_max = 1.0e5, 3.0e3, 1500.0   # N/m, N s/m, N (below the peak force: no over-torque)

    hw.configure()
    assert hw.state is Lifecycle.INACTIVE
    hw.activate()
    assert hw.state is Lifecycle.ACTIVE
    assert any("68.5 %" in line for line in s.lines)
    lengths = np.empty((n_cycles, 6))
    sws = np.empty((n_cycles, 6), dtype=np.int64)
    with hw.cyclic():
        start = prev = None
        for k in range(n_cycles):
            hw.sync()
            assert hw.wait_tpdos(TPDO_TIMEOUT_S), f"cycle {k + 1}: TPDOs missing"
            m = hw.read()
            assert not m.any_stale and (m.age_cycles == 0).all(), f"cycle {k + 1}"
            assert not m.events, f"cycle {k + 1}: {[str(e) for e in m.events]}"
            lengths[k] = m.lengths_m
            sws[k] = m.statuswords
            if start is None:
                start = prev = m.lengths_m.copy()
            a, da = quintic(k * T / move_s)
            ref = start + (home - start) * a
            dref = (home - start) * da / move_s
            vel = (m.lengths_m - prev) / T
            prev = m.lengths_m
            f = gravity + kp * (ref - m.lengths_m) + kd * (dref - vel)
            assert hw.write(np.clip(f, -f_max, f_max))
    assert hw.state is Lifecycle.ACTIVE
    # the rig advances its plant after it sent the TPDOs: give the last advance its moment
    deadline = time.monotonic() + 2.0
    while rig.cycles < n_cycles and time.monotonic() < deadline:
        time.sleep(0.001)
    assert rig.cycles == n_cycles
    # all drives stayed in operation enabled
    assert all(cia402.decode_state(int(w)) is cia402.State.OPERATION_ENABLED for w in sws.flat)
    # it moved: the rig starts off home (rig.initial_pose)
    assert np.abs(lengths[0] - home).max() > 0.01
    # ... and holds home during the last second: within 2 mm per leg (Coulomb friction / kp)
    hold = lengths[int(round(1.0 / T)):]
    assert np.abs(hold - home).max() < 2e-3, np.abs(hold - home).max(axis=0)
    pose = rig.plant.pose()
    assert np.abs(pose[:3]).max() < 2e-3 and np.degrees(np.abs(pose[3:])).max() < 0.3, pose
    counters = hw.counters
    assert counters["unknown_id"] == 0 and counters["bad_length"] == 0
    problems = hw.close()
    assert problems == []
    # the drives were switched off and stopped
    for d in rig.drives:
        assert d.nmt == cia402.HB_STOPPED
    # the CAN log replays to exactly what the master read, cycle by cycle
    r = replay(hw.log_path, cfg)
    assert r.cycles == n_cycles
    np.testing.assert_array_equal(r.lengths_m, lengths)
    assert not np.isnan(r.torque_permille).any()


def test_akd_profile_refuses_1_57_ms_in_one_clear_line(setup):
    s = setup("drive.profile=akd")
    with pytest.raises(CommsError) as ei:
        s.hw.configure()
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith("node 1: interpolation period 1.57 ms (0x60C2:01 = 157) refused: "
                          "SDO abort 0x06090030"), msg
    assert "akd accepts whole milliseconds only" in msg
    assert s.hw.state is Lifecycle.UNCONFIGURED


def test_akd_profile_accepts_whole_milliseconds(setup):
    s = setup("drive.profile=akd", "run.period_s=0.002")
    s.hw.configure()
    assert s.hw.state is Lifecycle.INACTIVE
    assert all(d.period_s == pytest.approx(0.002) for d in s.rig.drives)


def test_drive_fault_reaches_the_measurement_and_activate_recovers(setup):
    s = setup()
    hw, rig = s.hw, s.rig
    hw.configure()
    hw.activate()
    events = []
    with hw.cyclic():
        for k in range(16):
            hw.sync()
            assert hw.wait_tpdos(TPDO_TIMEOUT_S)
            events += hw.read().events
            if k == 10:
                with rig.lock:
                    rig.inject_fault(3, cia402.EMCY_EXCESS_TORQUE)
                assert not events and hw.state is Lifecycle.ACTIVE
            hw.write(np.zeros(6))
        kinds = {(e.kind, e.node) for e in events}
        assert ("emcy", 3) in kinds, events
        assert hw.state is Lifecycle.FAULT
        assert "node 3" in hw.fault_reason
        m = hw.read()
        assert m.faulted[2] and not m.faulted[[0, 1, 3, 4, 5]].any()
        hw.activate()   # fault reset + enable (switches to service mode for the SDO work)
        assert hw.state is Lifecycle.ACTIVE
        hw.sync()
        assert hw.wait_tpdos(TPDO_TIMEOUT_S)
        m = hw.read()
        assert not m.faulted.any()


def test_garbage_frames_during_the_run_are_counted_and_ignored(setup):
    s = setup()
    hw = s.hw
    hw.configure()
    hw.activate()
    with can.Bus(interface="virtual", channel=s.cfg["can"]["channel"]) as intruder:
        with hw.cyclic():
            for k in range(20):
                hw.sync()
                if k == 5:
                    intruder.send(can.Message(arbitration_id=0x123, data=b"\x01",
                                              is_extended_id=False))
                    intruder.send(can.Message(arbitration_id=0x182, data=b"\x01\x02",
                                              is_extended_id=False))   # TPDO1 of node 2, short
                    intruder.send(can.Message(arbitration_id=0x1ABCDEF, data=b"",
                                              is_extended_id=True))
                assert hw.wait_tpdos(TPDO_TIMEOUT_S)
                m = hw.read()
                hw.write(np.zeros(6))
    c = hw.counters
    assert c["bad_length"] == 1 and c["unknown_id"] >= 2
    assert hw.state is Lifecycle.ACTIVE and not m.any_stale


def test_non_finite_force_is_never_sent_and_quick_stops(setup):
    s = setup()
    hw, rig = s.hw, s.rig
    hw.configure()
    hw.activate()
    with hw.cyclic():
        for k in range(5):
            hw.sync()
            assert hw.wait_tpdos(TPDO_TIMEOUT_S)
            hw.read()
            assert hw.write(np.full(6, 50.0))
        assert all(d.target_torque != 0 for d in rig.drives)
        hw.sync()
        assert hw.wait_tpdos(TPDO_TIMEOUT_S)
        hw.read()
        f = np.full(6, 50.0)
        f[4] = np.nan
        assert hw.write(f) is False
        assert hw.state is Lifecycle.FAULT and "leg(s) [5]" in hw.fault_reason
        hw.sync()
        assert hw.wait_tpdos(TPDO_TIMEOUT_S)
        m = hw.read()
    assert [e.kind for e in m.events] == ["command"]
    with rig.lock:
        assert all(d.target_torque == 0 for d in rig.drives)   # zero torque went out instead
        # and the quick stop (controlword 0x0002 by the event RPDO) reached every drive
        assert all(d.controlword == cia402.CW_QUICK_STOP for d in rig.drives)
        assert all(d.state in (cia402.State.QUICK_STOP_ACTIVE, cia402.State.SWITCH_ON_DISABLED)
                   for d in rig.drives)


def test_in_loop_enable_and_recovery_never_pause_sync(setup):
    """request_enable() walks the 402 machine by the event RPDO/TPDO while SYNC keeps running:
    the way to (re-)enable drives whose SYNC watchdog is a few periods (real-time mode)."""
    s = setup()
    hw, rig = s.hw, s.rig
    hw.configure()
    events = []
    with hw.cyclic():
        hw.request_enable()
        for k in range(40):
            hw.sync()
            assert hw.wait_tpdos(TPDO_TIMEOUT_S)
            events += hw.read().events
            hw.write(np.zeros(6))
            if hw.state is Lifecycle.ACTIVE:
                break
        assert hw.state is Lifecycle.ACTIVE, [cia402.state_name(d.statusword)
                                              for d in rig.drives]
        enabled_at = k
        # a fault injected through the emulator's 0x2001 object (an SDO during the loop)
        hw.sdo_write(2, 0x2001, 0, "u16", cia402.EMCY_FOLLOWING_ERROR, "inject fault")
        for k in range(10):
            hw.sync()
            assert hw.wait_tpdos(TPDO_TIMEOUT_S)
            events += hw.read().events
            hw.write(np.zeros(6))
        assert hw.state is Lifecycle.FAULT
        assert ("emcy", 2) in {(e.kind, e.node) for e in events}
        hw.request_enable()
        for k in range(40):
            hw.sync()
            assert hw.wait_tpdos(TPDO_TIMEOUT_S)
            m = hw.read()
            hw.write(np.zeros(6))
            if hw.state is Lifecycle.ACTIVE:
                break
        assert hw.state is Lifecycle.ACTIVE and not m.faulted.any()
    assert enabled_at < 10
    with rig.lock:
        assert all(d.state is cia402.State.OPERATION_ENABLED for d in rig.drives)
        # the drives saw every SYNC: no pause, no watchdog fault
        assert all(d.sync_count >= rig.cycles for d in rig.drives)
