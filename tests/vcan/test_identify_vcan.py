"""The identification protocol as two processes over SocketCAN vcan0 (run inside tools/vcan-vm).

Process 1 is the emulated single-cylinder rig (drives.rig.Rig on socketcan vcan0, lockstep
watchdog) with a line protocol on stdin standing in for the operator's hands: ``weight KG``
puts KG on the cylinder (answer ``OK``). Process 2 is ``stewart-hil identify-friction
--interface socketcan --channel vcan0 --lockstep``: an external drive, so it asks the operator
at each weight change on stdout and waits for Enter on stdin. This test is the operator: it
reads the prompt, changes the rig's weight, confirms.

The protocol is tiny (the guest runs Python ~16x slower): this shows the real multi-process
SocketCAN path end to end (commissioning in mode 9, lockstep strokes, weight changes,
friction.yaml); the accuracy claims are in tests/test_identify_accuracy.py.
"""

from __future__ import annotations

import os
import re
import select
import signal
import subprocess
import sys
import textwrap
import time

import pytest
import yaml

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
# Seconds for the whole test. The guest runs Python ~16x slower: two interpreters importing
# numpy/scipy/mujoco/canopen and ~2,500 lockstep cycles through python-can take minutes there.
# Overrides the suite's per-test alarm (tests/vcan/conftest.py) for this one test.
TIMEOUT = int(os.environ.get("STEWART_HIL_VCAN_IDENTIFY_TIMEOUT", "900"))
PROTOCOL = ["identify.weights_kg=[10, 60]", "identify.velocities_mps=[0.02, 0.2]",
            "identify.repeats=[1]", "identify.measure_s=0.5", "identify.min_measure_s=0.3",
            "identify.settle_s=0.1", "identify.fit.min_velocity_mps=0.01",
            "can.sdo_timeout_s=10.0", "can.boot_timeout_s=120", "can.state_timeout_s=20.0",
            "identify.tpdo_timeout_s=10", "drive.lockstep_timeout_s=30",
            "drive.heartbeat_consumer_ms=5000"]

RIG_PEER = textwrap.dedent(
    """
    import sys
    import can
    from stewart_hil.config import load_config
    from stewart_hil.identify.drive import protocol_config
    from drives.rig import Rig
    cfg = load_config(sets=sys.argv[2:])
    pcfg = protocol_config(cfg)
    pcfg.data["rig"]["single"]["weight_kg"] = cfg["identify"]["weights_kg"][0]
    with can.Bus(interface="socketcan", channel=sys.argv[1]) as bus:
        rig = Rig(pcfg, bus, single_cylinder=True, lockstep=True)
        with rig:
            print("READY", flush=True)
            for line in sys.stdin:
                cmd = line.split()
                if cmd and cmd[0] == "weight":
                    with rig.lock:
                        rig.plant.set_weight(float(cmd[1]))
                    print("OK", rig.plant.weight_kg, flush=True)
                elif cmd and cmd[0] == "quit":
                    break
            print("DONE", rig.cycles, flush=True)
    """
)


class Reader:
    """Non-blocking reads of a child's stdout, searched for a pattern within a timeout."""

    def __init__(self, proc: subprocess.Popen, name: str) -> None:
        self.proc, self.name, self.buf = proc, name, ""

    def expect(self, pattern: str, timeout: float) -> re.Match:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            m = rx.search(self.buf)
            if m:
                self.buf = self.buf[m.end():]
                return m
            left = deadline - time.monotonic()
            if left <= 0:
                break
            ready, _, _ = select.select([self.proc.stdout], [], [], left)
            if not ready:
                break
            chunk = os.read(self.proc.stdout.fileno(), 65536).decode(errors="replace")
            if not chunk:
                pytest.fail(f"{self.name} exited ({self.proc.wait(10)}) before {pattern!r}; "
                            f"output: {self.buf[-2000:]}")
            self.buf += chunk
        pytest.fail(f"{self.name}: no {pattern!r} within {timeout} s; output: {self.buf[-2000:]}")


def _sets(args):
    out = []
    for s in args:
        out += ["--set", s]
    return out


def test_identify_two_processes_over_vcan0(tmp_path):
    signal.alarm(TIMEOUT)
    t0 = time.monotonic()

    def mark(what):
        print(f"{time.monotonic() - t0:7.1f} s  {what}", flush=True)

    env = dict(os.environ, PYTHONUNBUFFERED="1", NO_COLOR="1", COLUMNS="200")
    rig = subprocess.Popen([sys.executable, "-c", RIG_PEER, CHANNEL, *PROTOCOL],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env)
    ident = None
    try:
        rig_out = Reader(rig, "rig")
        rig_out.expect(r"READY", timeout=300)
        mark("rig ready")
        out = tmp_path / "identify"
        ident = subprocess.Popen(
            [sys.executable, "-m", "stewart_hil.identify.cli", "--interface", "socketcan",
             "--channel", CHANNEL, "--lockstep", "--out", str(out), "--no-plots",
             *_sets(PROTOCOL)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, env=env)
        id_out = Reader(ident, "identify-friction")
        for series, kg in enumerate((10, 60)):
            m = id_out.expect(rf"series {series + 1}/2: put (\d+) kg on the cylinder", 300)
            assert int(m.group(1)) == kg
            mark(f"asked for {kg} kg")
            rig.stdin.write(f"weight {kg}\n".encode())
            rig.stdin.flush()
            rig_out.expect(rf"OK {kg}", 30)
            ident.stdin.write(b"\n")                 # the operator confirms
            ident.stdin.flush()
        id_out.expect(r"friction\.yaml", 300)
        mark("identified")
        assert ident.wait(60) == 0, id_out.buf[-2000:]
        rig.stdin.write(b"quit\n")
        rig.stdin.flush()
        rig_out.expect(r"DONE \d+", 30)
        assert rig.wait(30) == 0
    finally:
        for p in (ident, rig):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
    f = yaml.safe_load((out / "friction.yaml").read_text())
    assert set(f) == {"coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m", "bounds",
                      "fit"}
    # the rig's default law for cylinder 0 (spread 1.06): a loose check on a 10 s protocol
    assert f["coulomb_offset_n"] == pytest.approx(94.0 * 1.06, rel=0.15)
    assert f["coulomb_load_slope"] == pytest.approx(0.204 * 1.06, rel=0.15)
    assert f["viscous_ns_per_m"] == pytest.approx(142.8 * 1.06, rel=0.3)
    assert f["fit"]["points"] == 8
