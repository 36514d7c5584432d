"""The hardware path over SocketCAN vcan0 (run inside tools/vcan-vm): the rig as its own process
(``python -m drives.rig --config config/hardware/akd-emulator.yaml --interface socketcan
--channel vcan0``), this process as the operator's PC running `stewart-hil drives scan | check |
configure` and `stewart-hil run --dry-run --lockstep` through the CLI entry point.

Run: ``tools/vcan-vm .venv/bin/python -m pytest -m vcan --color=no tests/vcan/test_drives_vcan.py``
(minutes: Python runs ~16x slower in the guest). The in-process twin is tests/test_drives_tools.py.
"""

from __future__ import annotations

import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from stewart_hil import cli
from stewart_hil.bus import tools
from stewart_hil.bus.commission import Commissioner, HeartbeatMonitor
from stewart_hil.bus.pdo import PdoLayout
from stewart_hil.config import load_config

pytestmark = pytest.mark.vcan

CHANNEL = "vcan0"
ROOT = Path(__file__).resolve().parents[2]
EMU = str(ROOT / "config" / "hardware" / "akd-emulator.yaml")
# Seconds for the whole test (overrides the suite's per-test alarm, tests/vcan/conftest.py).
TIMEOUT = int(os.environ.get("STEWART_HIL_VCAN_DRIVES_TIMEOUT", "1800"))
# Both sides: the same heartbeat consumer time (check compares 0x1016 with it), timeouts sized for
# an emulated guest CPU. The rig alone: its lockstep SYNC watchdog.
SHARED = ["drive.heartbeat_consumer_ms=10000"]
MASTER = SHARED + ["can.sdo_timeout_s=10.0", "can.boot_timeout_s=180", "can.state_timeout_s=20",
                   "can.log_flush_s=0", "can.log_format=log"]
RIG = SHARED + ["drive.lockstep_timeout_s=120"]
REMAP_LINE = ("node 3: TPDO1 mapping entry 1 (0x1A00:01) is 0x606C0020, config expects "
              "0x60640020")


def _sets(sets: list[str]) -> list[str]:
    return [a for s in sets for a in ("--set", s)]


def _wait_line(proc: subprocess.Popen, pattern: str, timeout: float) -> str:
    rx = re.compile(pattern)
    buf = ""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        ready, _, _ = select.select([proc.stdout], [], [], max(0.0, deadline - time.monotonic()))
        if not ready:
            break
        chunk = os.read(proc.stdout.fileno(), 65536).decode(errors="replace")
        if not chunk:
            pytest.fail(f"the rig exited ({proc.wait(10)}) before {pattern!r}: {buf[-2000:]}")
        buf += chunk
        if rx.search(buf):
            return buf
    pytest.fail(f"the rig did not print {pattern!r} within {timeout} s: {buf[-2000:]}")


def test_scan_check_configure_and_dry_run_over_vcan0(tmp_path, capsys):
    signal.alarm(TIMEOUT)
    t0 = time.monotonic()
    cli_args = ["--config", EMU, "--interface", "socketcan", "--channel", CHANNEL, *_sets(MASTER)]
    cfg = load_config(EMU, ["can.interface=socketcan", f"can.channel={CHANNEL}", *MASTER])

    def step(what: str, *argv: str) -> tuple[int, str, str]:
        capsys.readouterr()
        rc = cli.main([*argv, *cli_args])
        out, err = capsys.readouterr()
        with capsys.disabled():
            print(f"{time.monotonic() - t0:7.1f} s  {what}: exit {rc}", flush=True)
        return rc, out, err

    env = dict(os.environ, PYTHONUNBUFFERED="1", NO_COLOR="1")
    rig = subprocess.Popen([sys.executable, "-m", "drives.rig", "--config", EMU, "--interface",
                            "socketcan", "--channel", CHANNEL, "--lockstep", *_sets(RIG)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    try:
        _wait_line(rig, r"stewart-hil rig: 6 drive\(s\).*profile akd", 600)

        rc, out, _ = step("drives scan", "drives", "scan", "--listen", "1")
        assert rc == 0, out
        assert out.count("stewart-hil AKD emulator") == 6 and "(!)" not in out
        assert "0x5348494C" in out and "0x00020192" in out

        rc, out, _ = step("drives check (fresh)", "drives", "check")
        assert rc == 1 and "difference(s) on node(s) 1, 2, 3, 4, 5, 6" in out

        rc, out, _ = step("drives configure --store", "drives", "configure", "--store")
        assert rc == 0, out
        assert out.count("does not support storing parameters") == 6
        assert "configured 6 nodes, read back equal" in out

        rc, out, _ = step("drives check", "drives", "check")
        assert rc == 0 and out.startswith("no differences: "), out

        # one object changed behind the configuration's back (as another tool would)
        with tools.session(cfg) as link:
            layout = PdoLayout.from_config(cfg)
            com = Commissioner(link, cfg, layout, HeartbeatMonitor(layout.node_ids))
            link.start_reader()
            for index, sub, fmt, value in [(0x1800, 1, "u32", 0x80000183), (0x1A00, 0, "u8", 0),
                                           (0x1A00, 1, "u32", 0x606C0020), (0x1A00, 0, "u8", 1),
                                           (0x1800, 1, "u32", 0x183)]:
                com.write(3, index, sub, fmt, value, f"0x{index:04X}:{sub:02X}")

        rc, out, _ = step("drives check (changed)", "drives", "check")
        assert rc == 1 and out.splitlines()[0] == REMAP_LINE, out

        run = ["run", "--dry-run", "--lockstep", "--no-live", "--trajectory", "roll"]
        rc, _, err = step("run --dry-run (verify refuses)", *run, "--cycles", "20",
                          "--out", str(tmp_path / "refused"))
        assert rc == 2
        assert err.strip().startswith(f"stewart-hil run: {REMAP_LINE}; run `stewart-hil drives "
                                      f"check`"), err

        rc, out, _ = step("drives configure", "drives", "configure")
        assert rc == 0, out

        rc, out, err = step("run --dry-run --cycles 300", *run, "--cycles", "300",
                            "--out", str(tmp_path / "dry"))
        assert rc == 0, out + err
        assert out.count("objects verified, NMT operational") == 6
        summary = json.loads((tmp_path / "dry" / "run.json").read_text())
        assert summary["dry_run"] is True and summary["fault"] is False
        assert summary["safety"]["drives_disabled"] is True
        header, *rows = (tmp_path / "dry" / "run.csv").read_text().splitlines()
        cols = header.split(",")
        u = np.array([[float(r.split(",")[cols.index(f"u{i}")]) for i in range(6)]
                      for r in rows])
        assert len(rows) >= 300 and np.isfinite(u).all() and np.abs(u).mean() > 10.0

        # the run ended with NMT stop: the heartbeats say so, and no SDO is answered
        rc, out, _ = step("drives scan (after the run)", "drives", "scan", "--listen", "2")
        assert rc == 0 and out.count("NMT stopped: answers no SDO") == 6, out
    finally:
        rig.send_signal(signal.SIGTERM)
        try:
            rig_out, rig_err = rig.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            rig.kill()
            rig_out, rig_err = rig.communicate()
    assert rig.returncode == 0, rig_err[-2000:]
    assert b"stopped after" in rig_out
