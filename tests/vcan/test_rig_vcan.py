"""The rig as its own process (``python -m drives.rig``) on SocketCAN vcan0, driven by the
raw-frame master of tests/test_rig.py in this process: boot-up, a segmented SDO upload, PDO
remapping, lockstep cycles with the one-period delay, and a SYNC-loss fault with its EMCY.

Marked ``vcan`` (deselected by default): run it with
``tools/vcan-vm .venv/bin/python -m pytest -m vcan --color=no tests/vcan``. Without vcan0 it
skips with that reason, unless ``STEWART_HIL_REQUIRE_VCAN=1`` (set by tools/vcan-vm), where it
fails.
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import time

import pytest

from stewart_hil import cia402
from stewart_hil.cia402 import State

# It had no limit of its own before it moved under tests/vcan/ (30 s in the guest): the
# suite's default 120 s would be too close on a slow host.
pytestmark = [pytest.mark.vcan, pytest.mark.vcan_timeout(600)]
# The guest runs Python ~16x slower: lockstep, generous wall-clock timeouts.
SETS = ["drive.lockstep_timeout_s=5"]


@pytest.fixture
def rig_process():
    import can

    bus = can.Bus(interface="socketcan", channel="vcan0")
    args = [sys.executable, "-m", "drives.rig", "--interface", "socketcan", "--channel", "vcan0",
            "--lockstep"]
    for s in SETS:
        args += ["--set", s]
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        yield p, bus
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
                p.communicate()
        bus.shutdown()


def test_rig_process_over_vcan(rig_process) -> None:
    from test_rig import RawMaster

    p, bus = rig_process
    master = RawMaster(bus, [1, 2, 3, 4, 5, 6])
    ups = set()
    while len(ups) < 6:
        m = master.wait_for(lambda m: 0x700 < m.arbitration_id < 0x780 and m.data == b"\x00",
                            timeout=120.0)
        ups.add(m.arbitration_id - 0x700)
    # a segmented upload (24 bytes) of the device name
    resp = master.sdo(4, struct.pack("<BHB", 0x40, 0x1008, 0) + bytes(4), timeout=30.0)
    assert resp[0] == 0x41 and struct.unpack_from("<I", resp, 4)[0] == 24
    name = b""
    for k in range(4):
        seg = master.sdo(4, bytes((0x60 | (k & 1) << 4,)) + bytes(7), timeout=30.0)
        name += seg[1:1 + 7 - ((seg[0] >> 1) & 7)]
    assert name == b"stewart-hil AKD emulator" and seg[0] & 1
    for n in master.nodes:
        master.configure(n)
    master.nmt(cia402.NMT_START)
    master.enable()
    sent = []
    for k in range(30):
        cmd = {n: 10 * n + k for n in master.nodes}
        got = master.cycle(cmd)
        if k >= 2:
            assert {n: got[n][1] for n in master.nodes} == sent[k - 2], f"cycle {k}"
        sent.append(cmd)
    # stop SYNC: every drive faults with EMCY 0x8700 after the lockstep timeout (5 s)
    last = master.last_sync_sent
    codes = {}
    while len(codes) < 6:
        m = master.wait_for(lambda m: 0x080 < m.arbitration_id < 0x100, timeout=60.0)
        codes[m.arbitration_id - 0x80] = struct.unpack_from("<H", m.data)[0]
    assert time.monotonic() - last >= 5.0
    assert set(codes.values()) == {cia402.EMCY_SYNC_TIMEOUT}
    def faulted(_m=None) -> bool:
        return all(cia402.decode_state(master.statusword.get(n, 0)) is State.FAULT
                   for n in master.nodes)

    if not faulted():                       # the statusword TPDOs may still be on the way
        master.wait_for(faulted, timeout=30.0)
    p.send_signal(signal.SIGTERM)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    assert "stopped after 30 SYNC cycles" in out
