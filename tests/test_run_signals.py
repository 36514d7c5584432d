"""SIGTERM in the middle of a run (a `stewart-hil sim` subprocess, lockstep): the same stop path
as the end of the motion (ramp, hold, disable), a complete run.csv/run.json with every cycle up to
the stop, the drives disabled, the CAN log closed, exit status 128 + 15."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OFF = {"SWITCH_ON_DISABLED", "READY_TO_SWITCH_ON", "SWITCHED_ON"}


def test_sigterm_mid_run_leaves_a_complete_record_and_disabled_drives(tmp_path):
    out = tmp_path / "run"
    exe = [sys.executable, "-m", "stewart_hil.cli", "sim", "--out", str(out), "--no-live",
           "--set", "run.stop_ramp_s=0.2"]
    env = dict(os.environ, MPLBACKEND="Agg")
    p = subprocess.Popen(exe, cwd=tmp_path, env=env, stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    try:
        # in the loop once more than 512 rows are on disk (run.bin streams during the run)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            b, c = out / "run.bin", out / "run.columns.json"
            if c.exists() and b.exists() and \
                    b.stat().st_size > 512 * 8 * len(json.loads(c.read_text())):
                break
            time.sleep(0.05)
        assert p.poll() is None, p.communicate()
        p.send_signal(signal.SIGTERM)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 128 + signal.SIGTERM, stderr
    assert "Traceback" not in stderr
    rj = json.loads((out / "run.json").read_text())
    assert rj["stop_reason"] == "signal SIGTERM"
    assert rj["fault"] is False and rj["safe_stop"] is None
    assert rj["exit_code"] == 143
    data = np.atleast_1d(np.genfromtxt(out / "run.csv", delimiter=",", names=True))
    assert rj["rows"] == len(data) == rj["safety"]["syncs_in_loop"] > 512
    assert rj["safety"]["rows_lost"] == 0
    assert np.array_equal(data["cycle"], np.arange(len(data)))
    assert np.all(np.isfinite(data["y0"]))
    # the normal stop path: ramp to hold, hold, then disable
    assert data["phase"][-1] == 3 and (data["phase"] == 2).sum() > 0
    assert set(rj["safety"]["final_drive_states"].values()) <= OFF
    assert rj["safety"]["drives_disabled"] is True
    from stewart_hil.runtime.record import read_rows

    cols, rows = read_rows(out)              # the streamed record: the same rows as run.csv
    assert rows.shape == (len(data), len(cols))
    assert np.array_equal(rows[:, cols.index("cycle")], data["cycle"])
    assert (out / "can.asc").read_text().rstrip().endswith("End TriggerBlock")
    assert "stop: signal SIGTERM" in stdout
