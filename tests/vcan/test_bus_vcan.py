"""The real path: the master (this process) and the rig (``python -m drives.rig``, another process)
over SocketCAN ``vcan0``: commissioning, a lockstep run, a drive fault and its recovery, the log.

Marked ``vcan``: deselected by default (pyproject addopts); run it with
``tools/vcan-vm .venv/bin/python -m pytest -m vcan --color=no tests/vcan`` (a guest with vcan0,
Python there is ~16x slower or worse, hence the generous timeouts). Where there is no vcan0 it skips
with a reason saying how to run it, unless ``STEWART_HIL_REQUIRE_VCAN=1`` (set by tools/vcan-vm):
then it fails, so a CI run cannot pass by skipping.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest

from stewart_hil import cia402
from stewart_hil.bus import DriveInterface, Lifecycle, replay
from stewart_hil.config import load_config
from stewart_hil.model import Model, inverse_kinematics, joint_space_terms

# The guest runs Python ~16x slower: a longer limit than the suite's per-test one.
pytestmark = [pytest.mark.vcan, pytest.mark.vcan_timeout(600)]
# Both processes: lockstep, and timeouts sized for an emulated guest CPU.
SETS = ["can.interface=socketcan", "can.channel=vcan0", "run.lockstep=true",
        "drive.lockstep_timeout_s=120", "can.sdo_timeout_s=10.0", "can.boot_timeout_s=180",
        "can.state_timeout_s=20", "drive.heartbeat_consumer_ms=10000", "can.log_flush_s=0",
        "can.log_format=log"]


def run_cycles(hw, n, law, until=None):
    events = []
    m = None
    for _ in range(n):
        hw.sync()
        assert hw.wait_tpdos(30.0), f"cycle {hw.cycle}: TPDOs missing"
        m = hw.read()
        events += m.events
        hw.write(law(m))
        if until is not None and until():
            break
    return m, events


def test_master_and_rig_processes_over_vcan0(tmp_path):
    cfg = load_config(sets=SETS)
    model = Model.from_config(cfg)
    gravity = joint_space_terms(model, np.zeros(6), np.zeros(6)).G1
    home = inverse_kinematics(model, np.zeros(6)).lengths
    T = cfg["run"]["period_s"]
    rig_cmd = [sys.executable, "-m", "drives.rig", "--interface", "socketcan", "--channel",
               "vcan0", "--lockstep"] + [a for s in SETS for a in ("--set", s)]
    rig = subprocess.Popen(rig_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        hw = DriveInterface(cfg, log_path=tmp_path / "can", echo=None)
        with hw:
            hw.configure()          # waits for the rig's boot-up (or finds it up by SDO)
            assert hw.state is Lifecycle.INACTIVE
            prev = [None]

            def hold(m):            # leg-space PD towards home, gravity feed-forward
                vel = np.zeros(6) if prev[0] is None else (m.lengths_m - prev[0]) / T
                prev[0] = m.lengths_m
                return np.clip(gravity + 1.0e5 * (home - m.lengths_m) - 3.0e3 * vel,
                               -1500.0, 1500.0)

            with hw.cyclic():
                hw.request_enable()
                run_cycles(hw, 100, hold, until=lambda: hw.state is Lifecycle.ACTIVE)
                assert hw.state is Lifecycle.ACTIVE
                m, events = run_cycles(hw, 150, hold)
                assert not events and not m.any_stale and (m.age_cycles == 0).all()
                assert np.isfinite(m.lengths_m).all()
                # a drive fault, raised in the rig process through the emulator's 0x2001
                hw.sdo_write(3, 0x2001, 0, "u16", cia402.EMCY_EXCESS_TORQUE, "inject fault")
                m, events = run_cycles(hw, 50, hold, until=lambda: hw.state is Lifecycle.FAULT)
                m, more = run_cycles(hw, 3, hold)
                events += more
                assert hw.state is Lifecycle.FAULT
                assert ("emcy", 3) in {(e.kind, e.node) for e in events}, events
                assert m.faulted[2]
                hw.request_enable()
                run_cycles(hw, 100, hold, until=lambda: hw.state is Lifecycle.ACTIVE)
                assert hw.state is Lifecycle.ACTIVE
            n_cycles = hw.cycle
        assert hw.close() == []
        r = replay(hw.log_path, cfg)
        assert r.cycles == n_cycles and not np.isnan(r.lengths_m[-10:]).any()
    finally:
        rig.send_signal(signal.SIGTERM)
        try:
            out, err = rig.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            rig.kill()
            out, err = rig.communicate()
    assert rig.returncode == 0, err
    assert "stopped after" in out
