"""`stewart-hil run` and `stewart-hil rig` as two processes over udp_loopback, selected by
--interface/--channel only (the entry point): a short lockstep run starts and stops cleanly, and
records exactly what the same run with the rig in the master's process records."""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import assert_same_rows

from stewart_hil.transport import free_ports

ROOT = Path(__file__).resolve().parents[1]
EXE = str(Path(sys.executable).with_name("stewart-hil"))
# The machine is shared: a stall of the master must not fault the drives' heartbeat consumer
# (the master writes 0x1016) or the rig's lockstep SYNC watchdog; neither is what this tests.
NOISY = ["--set", "drive.heartbeat_consumer_ms=5000", "--set", "drive.lockstep_timeout_s=30"]


def _read_line(proc: subprocess.Popen, timeout: float) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    return proc.stdout.readline() if ready else ""


@pytest.mark.skipif(not Path(EXE).exists(), reason="stewart-hil not installed in this venv")
def test_lockstep_run_against_a_rig_process(tmp_path):
    a, b = free_ports()
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    rig = subprocess.Popen([EXE, "rig", "--interface", "udp_loopback",
                            "--channel", f"127.0.0.1:{b}>127.0.0.1:{a}",
                            "--set", "run.lockstep=true", *NOISY],
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                           cwd=ROOT)
    try:
        first = _read_line(rig, 60)
        assert "stewart-hil rig: 6 drive(s)" in first and "udp_loopback" in first, first
        out = tmp_path / "run"
        p = subprocess.run([EXE, "run", "--lockstep", "--interface", "udp_loopback",
                            "--channel", f"127.0.0.1:{a}>127.0.0.1:{b}", "--cycles", "40",
                            "--out", str(out), "--no-live", *NOISY],
                           capture_output=True, text=True, timeout=180, env=env, cwd=ROOT)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
        s = json.loads((out / "run.json").read_text())
        assert s["exit_code"] == 0 and s["stop_reason"] == "cycle limit (40 cycles)"
        assert s["fault"] is False and s["safe_stop"] is None
        assert s["safety"]["drives_disabled"] is True, s["safety"]["final_drive_states"]
        assert s["safety"]["rows_lost"] == 0
        assert s["config"]["can"]["interface"] == "udp_loopback"
        rows = (out / "run.csv").read_text().splitlines()
        assert len(rows) == 1 + s["rows"] and s["rows"] == s["timing"]["cycles"] > 40
        # the same run in one process (the inprocess bus, no thread hand-over): every value
        # of every row but the wall-clock timing columns is the same, to the bit
        same = tmp_path / "sim"
        p2 = subprocess.run([EXE, "sim", "--cycles", "40", "--out", str(same), "--no-live",
                             *NOISY], capture_output=True, text=True, timeout=180, env=env,
                            cwd=ROOT)
        assert p2.returncode == 0, p2.stdout[-2000:] + p2.stderr[-2000:]
        assert_same_rows(out, same)
        assert rig.poll() is None, "the rig must outlive the master's run"
        rig.send_signal(signal.SIGTERM)
        assert rig.wait(30) == 0
        tail = rig.stdout.read()
        assert "stopped after" in tail and "0 + 0 malformed frames" in tail, tail
    finally:
        if rig.poll() is None:
            rig.kill()
            rig.wait(10)
        rig.stdout.close()
    # both ports are free again: both processes closed their buses
    for port in (a, b):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s_:
            s_.bind(("127.0.0.1", port))
