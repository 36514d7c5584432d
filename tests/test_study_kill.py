"""`stewart-hil campaign` as a user runs it (its own local Ray), interrupted: Ctrl-C stops it
cleanly, SIGKILL loses no finished run, and the same command again redoes none."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from study_support import SHORT_SETS, stop_group, write_motion

pytestmark = pytest.mark.ray

RIGS = 4
CONTROLLERS = "RJTSC,PIDJSC"
TOTAL = RIGS * 2


def _command(out: Path, motion: Path) -> list[str]:
    cmd = [sys.executable, "-m", "stewart_hil.cli", "campaign", "--rigs", str(RIGS), "--seed", "2",
           "--controllers", CONTROLLERS, "--motions", str(motion), "--out", str(out),
           "--cpus", "2"]
    for s in SHORT_SETS:
        cmd += ["--set", s]
    return cmd


def _rows(out: Path) -> dict[str, tuple]:
    """Every row of the store, read as another tool would while the campaign writes it."""
    p = out / "campaign.sqlite"
    if not p.exists():
        return {}
    db = sqlite3.connect(f"file:{p}?mode=ro", uri=True, timeout=10)
    try:
        return {r[0]: r for r in db.execute("SELECT * FROM runs")}
    except sqlite3.OperationalError:          # the table is not created yet
        return {}
    finally:
        db.close()


def _start(out: Path, motion: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen(_command(out, motion), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True)


def _wait_rows(out: Path, proc: subprocess.Popen, n: int, timeout_s: float = 180.0) -> None:
    deadline = time.monotonic() + timeout_s
    while len(_rows(out)) < n:
        assert proc.poll() is None, f"the campaign ended early: {proc.communicate()}"
        assert time.monotonic() < deadline, f"fewer than {n} rows after {timeout_s} s"
        time.sleep(0.2)


def test_ctrl_c_then_sigkill_then_resume(tmp_path):
    motion = write_motion(tmp_path)
    out = tmp_path / "campaign"
    procs: list[subprocess.Popen] = []
    try:
        # 1. Ctrl-C after the first row: a clean stop, exit 130, the store consistent
        p = _start(out, motion)
        procs.append(p)
        _wait_rows(out, p, 1)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
        assert p.returncode == 130, err
        assert "stopped by a signal" in err and "Traceback" not in err
        first = _rows(out)
        assert 1 <= len(first) < TOTAL
        db = sqlite3.connect(out / "campaign.sqlite")
        assert db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        db.close()
        stop_group(p.pid)
        # 2. SIGKILL once two more runs are in: nothing finished is lost
        p = _start(out, motion)
        procs.append(p)
        _wait_rows(out, p, len(first) + 2)
        os.kill(p.pid, signal.SIGKILL)
        p.communicate(timeout=30)
        stop_group(p.pid)                    # Ray's agents of the killed campaign
        second = _rows(out)
        assert all(second[k] == v for k, v in first.items())
        assert len(first) + 2 <= len(second) < TOTAL
        # 3. The same command again: only what is missing, every finished row as it was
        p = subprocess.run(_command(out, motion), capture_output=True, text=True, timeout=600,
                           start_new_session=True)
        assert p.returncode == 0, p.stderr
        m = re.search(r"\((\d+) runs now, (\d+) from the store", p.stdout)
        assert m, p.stdout[-2000:]
        assert (int(m.group(1)), int(m.group(2))) == (TOTAL - len(second), len(second))
        final = _rows(out)
        assert len(final) == TOTAL
        assert all(final[k] == v for k, v in second.items())
        assert {r[2] for r in final.values()} == {"RJTSC", "PIDJSC"}
        # the run directories of the workers the signals killed mid-run are swept
        stale = [d for d in Path(tempfile.gettempdir()).glob("stewart-hil-run-*-*")
                 if not Path(f"/proc/{d.name.split('-')[3]}").exists()]
        assert not stale, stale
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            stop_group(p.pid)
