"""Lockstep is exact under any load: two processes spinning on both CPUs beside a run change
nothing it records (the rig advances on SYNC, the in-process bus hands nothing to a clock)."""

from __future__ import annotations

import subprocess
import sys

from conftest import assert_same_rows

from stewart_hil.config import load_config
from stewart_hil.runtime.loop import RunOptions
from stewart_hil.runtime.sim import simulate

HOG = "import time\nt = time.time() + 120\nwhile time.time() < t:\n    pass\n"


def _run(out):
    cfg = load_config()
    opts = RunOptions(trajectory="roll", controller="RJTSC", lockstep=True, max_cycles=400,
                      out_dir=out, plots=False, handle_signals=False, text=False)
    res = simulate(cfg, opts, echo=lambda line: None)
    assert res.exit_code == 0, res.summary.get("stop_reason")
    return res


def test_two_cpu_hogs_beside_a_lockstep_run_change_nothing(tmp_path):
    quiet = _run(tmp_path / "quiet")
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(2)]
    try:
        loaded = _run(tmp_path / "loaded")
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    assert_same_rows(tmp_path / "quiet", tmp_path / "loaded")
    assert quiet.summary["tracking_errors"] == loaded.summary["tracking_errors"]
    assert loaded.summary["safety"]["cycles_with_stale_tpdo"] == 0
