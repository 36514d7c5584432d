"""`stewart-hil run` and `stewart-hil rig` as two processes over SocketCAN vcan0 (run inside
tools/vcan-vm): a lockstep run with a clean start and stop, a short real-time run at a period the
emulated guest holds, and a SIGTERM in the middle of a run.

Run: ``tools/vcan-vm .venv/bin/python -m pytest -q --color=no -m vcan tests/vcan/test_run_vcan.py``

Python runs 16x (on a loaded host far more) slower in the guest, so every test starts its rig and
its master at the same time (their imports overlap; the master waits up to can.boot_timeout_s for
the drives' boot-up), uses a short motion (--cycles) and generous timeouts. Each test has its
own alarm (``TIMEOUT``, overriding the suite's per-test alarm) and every subprocess its own
timeout.

The real-time period in the guest is ``REALTIME_PERIOD_S`` = 100 ms, a dry run (measured in the
guest, docs/runtime.md): there the rig answers a SYNC in 20-70 ms and the master needs another
15-50 ms per cycle, with stalls of up to 1-2 s, so no period at which the control laws are stable
(RJTSC/RJSC up to about 35 ms) holds; 100 ms is the longest run.period_s allows.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
ROOT = Path(__file__).resolve().parents[2]
EXE = str(Path(sys.executable).with_name("stewart-hil"))
TIMEOUT = int(os.environ.get("STEWART_HIL_VCAN_RUN_TIMEOUT", "900"))
# The real-time run in the guest (docs/runtime.md, "The vcan tests" has the measurements): the
# longest period run.period_s allows, a dry run with PIDJSC (RJTSC/RJSC refuse periods this long),
# and the rig's plant at 5 ms substeps (its cost per SYNC grows with the period; at the default
# 0.25 ms the plant alone runs at about real time in the guest).
REALTIME_PERIOD_S = float(os.environ.get("STEWART_HIL_VCAN_PERIOD_S", "0.1"))
REALTIME_CONTROLLER = "PIDJSC"
REALTIME_RIG = ["rig.max_substep_s=0.005"]
# Both processes: the drives' heartbeat consumer (the master writes it; the guest stalls for
# seconds under a loaded host), the master's timeouts sized for an emulated CPU, the CAN log
# written at close (no writer thread). The lockstep rig's wall-clock SYNC watchdog.
MASTER = ["drive.heartbeat_consumer_ms=10000", "can.sdo_timeout_s=10", "can.boot_timeout_s=240",
          "can.state_timeout_s=20", "can.log_flush_s=0"]
LOCKSTEP_RIG = ["run.lockstep=true", "drive.lockstep_timeout_s=120"]
TORQUE_OFF = {"SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON", "SWITCHED_ON", "FAULT",
              "NOT_READY_TO_SWITCH_ON"}
NMT_STOPPED = 0x04


def _sets(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


class Proc:
    """A subprocess writing stdout + stderr to a file (no pipe to fill up)."""

    def __init__(self, name: str, argv: list[str], log: Path) -> None:
        self.name = name
        self.log = log
        env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
        with open(log, "w") as fh:
            self.p = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                      cwd=ROOT)

    def text(self) -> str:
        return self.log.read_text(errors="replace")

    def wait_text(self, needle: str, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while needle not in self.text():
            if self.p.poll() is not None:
                pytest.fail(f"{self.name} exited ({self.p.returncode}) before printing "
                            f"{needle!r}:\n{self.text()[-3000:]}")
            if time.monotonic() > deadline:
                pytest.fail(f"{self.name} did not print {needle!r} within {timeout} s:\n"
                            f"{self.text()[-3000:]}")
            time.sleep(0.2)

    def wait(self, timeout: float) -> int:
        try:
            return self.p.wait(timeout)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} still running after {timeout} s:\n{self.text()[-3000:]}")

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(30)


@pytest.fixture
def procs():
    started: list[Proc] = []
    yield started
    for p in started:
        p.kill()


@pytest.fixture(autouse=True)
def long_alarm():
    """This module's tests take minutes in the guest: a longer alarm than the suite's."""
    def on_alarm(signum, frame):
        raise TimeoutError(f"vcan run test exceeded {TIMEOUT} s (STEWART_HIL_VCAN_RUN_TIMEOUT)")

    previous = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(TIMEOUT)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def start_pair(procs: list[Proc], tmp: Path, run_args: list[str], rig_sets: list[str],
               master_sets: list[str]) -> tuple[Proc, Proc, Path]:
    out = tmp / "run"
    rig = Proc("rig", [EXE, "rig", "--interface", "socketcan", "--channel", CHANNEL,
                       *_sets(rig_sets)], tmp / "rig.log")
    procs.append(rig)
    master = Proc("master", [EXE, "run", "--interface", "socketcan", "--channel", CHANNEL,
                             "--out", str(out), "--no-live", *run_args, *_sets(master_sets)],
                  tmp / "master.log")
    procs.append(master)
    return rig, master, out


def heartbeat_states(seconds: float) -> dict[int, int]:
    """The NMT state each drive's heartbeat (0x701..0x706) shows, listened to on vcan0."""
    import can

    states: dict[int, int] = {}
    filters = [{"can_id": 0x700, "can_mask": 0x7F0, "extended": False}]
    with can.Bus(interface="socketcan", channel=CHANNEL, can_filters=filters) as bus:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and len(states) < 6:
            m = bus.recv(0.5)
            if m is not None and 0x701 <= m.arbitration_id <= 0x706 and len(m.data) == 1:
                states[m.arbitration_id - 0x700] = m.data[0]
    return states


def stop_rig(rig: Proc) -> int:
    """SIGTERM the rig; its exit status and the number of SYNCs it handled."""
    assert rig.p.poll() is None, f"the rig died during the run:\n{rig.text()[-3000:]}"
    rig.p.send_signal(signal.SIGTERM)
    assert rig.wait(120) == 0, rig.text()[-3000:]
    text = rig.text()
    line = [ln for ln in text.splitlines() if "stopped after" in ln]
    assert line and "0 + 0 malformed frames" in line[-1], text[-3000:]
    return int(line[-1].split("stopped after ")[1].split()[0])


def load_run(out: Path) -> tuple[dict, dict[str, np.ndarray]]:
    summary = json.loads((out / "run.json").read_text())
    lines = (out / "run.csv").read_text().splitlines()
    cols = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]]).reshape(-1, len(cols))
    assert summary["rows"] == len(data), "the record was not closed"
    return summary, {c: data[:, i] for i, c in enumerate(cols)}


def check_record(s: dict, rows: dict[str, np.ndarray]) -> None:
    """Every cycle of the loop has its row, in order, nothing lost; the drives ended torque-off."""
    n = s["rows"]
    assert n == s["timing"]["cycles"] == len(rows["cycle"]) > 0
    assert np.array_equal(rows["cycle"], np.arange(n))
    sync = rows["sync"]
    assert np.array_equal(np.diff(sync), np.ones(n - 1)), "a SYNC without its row"
    sf = s["safety"]
    assert sf["rows_lost"] == 0 and sf["syncs_in_loop"] == n
    assert sf["drives_disabled"] is True, sf["final_drive_states"]
    assert set(sf["final_drive_states"]) == {"1", "2", "3", "4", "5", "6"}
    assert set(sf["final_drive_states"].values()) <= TORQUE_OFF, sf["final_drive_states"]
    assert s["shutdown_problems"] == []


def test_lockstep_run_and_rig_processes_start_and_stop_cleanly(procs, tmp_path):
    t0 = time.monotonic()
    cycles = 60
    rig, master, out = start_pair(procs, tmp_path, ["--lockstep", "--cycles", str(cycles)],
                                  MASTER + LOCKSTEP_RIG, MASTER)
    assert master.wait(TIMEOUT - 120) == 0, master.text()[-3000:]
    s, rows = load_run(out)
    assert s["exit_code"] == 0 and s["fault"] is False and s["safe_stop"] is None
    assert s["stop_reason"] == f"cycle limit ({cycles} cycles)"
    assert s["timing"]["lockstep"] is True
    check_record(s, rows)
    # the whole start and stop: enabling in the loop, the move to the start, the stop ramp, hold
    phases = set(rows["phase"].astype(int).tolist())
    assert {5, 0, 2, 3} <= phases, phases
    # after the run: the rig is still up, its drives in NMT stopped (the master's last word)
    states = heartbeat_states(15.0)
    assert states == {n: NMT_STOPPED for n in range(1, 7)}, states
    # every SYNC the master sent reached the rig (commissioning's pre-cycles + the loop)
    assert stop_rig(rig) == s["safety"]["startup_syncs"] + s["safety"]["syncs_in_loop"]
    # the same run with the rig in one process (the inprocess bus) records the same rows, to
    # the bit: the real kernel path between two processes changes nothing
    same = tmp_path / "sim"
    sim = Proc("sim", [EXE, "sim", "--cycles", str(cycles), "--out", str(same), "--no-live",
                       *_sets(MASTER + LOCKSTEP_RIG)], tmp_path / "sim.log")
    procs.append(sim)
    assert sim.wait(TIMEOUT - 120) == 0, sim.text()[-3000:]
    s2, rows2 = load_run(same)
    timing = {"lateness_s", "compute_s", "tpdo_latency_s", "rpdo_send_s", "cycle_s"}
    assert set(rows) == set(rows2)
    for c in rows:
        if c not in timing:
            a, b = rows[c], rows2[c]
            assert a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b)))), c
    assert s2["tracking_errors"] == s["tracking_errors"]
    print(f"\nlockstep two-process run over vcan0: {s['rows']} cycles, "
          f"{time.monotonic() - t0:.0f} s in the guest")


def test_short_realtime_run_at_a_period_the_guest_holds(procs, tmp_path):
    """Real-time pacing over vcan0 in the guest: a dry run (drives commissioned and kept
    disabled, the law's forces computed and recorded, zero torque sent) at REALTIME_PERIOD_S.
    Every TPDO must keep coming within can.stale_cycles, or the loop safe-stops (exit 1)."""
    t0 = time.monotonic()
    period = REALTIME_PERIOD_S
    cycles = int(round(3.0 / period))             # 3 s of loop time
    per = [f"run.period_s={period}", f"drive.profiles.virtual.max_period_s={max(period, 0.02)}"]
    rig, master, out = start_pair(
        procs, tmp_path, ["--realtime", "--dry-run", "--controller", REALTIME_CONTROLLER,
                          "--cycles", str(cycles)],
        MASTER + per + REALTIME_RIG, MASTER + per)
    rc = master.wait(TIMEOUT - 120)
    s, rows = load_run(out)
    tm = s["timing"]
    summary = (f"real-time dry run over vcan0 at {period * 1e3:g} ms: {tm['cycles']} cycles, "
               f"late {tm['late_cycles']}, overruns {tm['overruns']}, lateness p50/p99/max "
               f"{tm['lateness_us']['p50']:.0f}/{tm['lateness_us']['p99']:.0f}/"
               f"{tm['lateness_us']['max']:.0f} us, SYNC->TPDO p50/p99 "
               f"{tm['tpdo_latency_us']['p50']:.0f}/{tm['tpdo_latency_us']['p99']:.0f} us, "
               f"cycle p50/p99 {tm['cycle_us']['p50']:.0f}/{tm['cycle_us']['p99']:.0f} us, "
               f"stale-TPDO cycles {s['safety']['cycles_with_stale_tpdo']}, "
               f"realtime {json.dumps({k: v['applied'] for k, v in s['realtime'].items()})}")
    assert rc == 0 and s["exit_code"] == 0 and s["safe_stop"] is None, \
        summary + "\n" + master.text()[-3000:]
    assert s["stop_reason"] == f"cycle limit ({cycles} cycles)" and s["dry_run"] is True
    assert tm["lockstep"] is False and tm["period_s"] == period
    check_record(s, rows)
    assert np.isfinite(rows["lateness_s"]).all(), "a cycle without a paced SYNC"
    assert {0, 2, 3} <= set(rows["phase"].astype(int).tolist())
    assert np.isfinite(rows["u0"]).all()          # the law ran every cycle (forces recorded)
    assert stop_rig(rig) == s["safety"]["startup_syncs"] + s["safety"]["syncs_in_loop"]
    print(f"\n{summary}; {time.monotonic() - t0:.0f} s in the guest")


def test_sigterm_in_the_middle_of_a_lockstep_run_keeps_every_cycle(procs, tmp_path):
    t0 = time.monotonic()
    rig, master, out = start_pair(procs, tmp_path, ["--lockstep"], MASTER + LOCKSTEP_RIG,
                                  MASTER)
    master.wait_text("operation enabled", TIMEOUT - 240)
    time.sleep(3.0)                           # some cycles of the motion
    assert master.p.poll() is None, master.text()[-3000:]
    master.p.send_signal(signal.SIGTERM)
    rc = master.wait(300)
    assert rc == 128 + signal.SIGTERM, master.text()[-3000:]
    s, rows = load_run(out)
    assert s["exit_code"] == 128 + signal.SIGTERM and s["stop_reason"] == "signal SIGTERM"
    assert s["fault"] is False and s["safe_stop"] is None
    check_record(s, rows)
    phase = rows["phase"].astype(int)
    # stopped by the signal (not the motion's end), through the normal stop path: ramp, hold
    assert phase[-1] == 3 and 2 in phase, phase[-20:]
    states = heartbeat_states(15.0)
    assert states == {n: NMT_STOPPED for n in range(1, 7)}, states
    assert stop_rig(rig) == s["safety"]["startup_syncs"] + s["safety"]["syncs_in_loop"]
    print(f"\nSIGTERM after {s['rows']} recorded cycles; {time.monotonic() - t0:.0f} s in the "
          f"guest")
