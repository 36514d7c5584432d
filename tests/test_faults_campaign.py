"""The CI subset of the fault campaign (tools/bench/faults.py): one run of each fault kind (and of
both outcomes where a kind has two), in lockstep against the in-process virtual rig, asserting the
campaign's goals: every fault detected (or, for the kinds that cannot be seen, harmless), the
expected reaction, the safe state within 10 cycles of the detection, no leg beyond its hard
limits, no record row lost."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest
from can.interfaces import virtual

ROOT = Path(__file__).resolve().parents[1]


def _tool():
    spec = importlib.util.spec_from_file_location("faults_campaign",
                                                  ROOT / "tools" / "bench" / "faults.py")
    mod = importlib.util.module_from_spec(spec)
    assert spec.loader is not None
    sys.modules["faults_campaign"] = mod         # dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


F = _tool()
AT = F.MOMENTS[2]          # during the motion
CASES = [
    F.Job("drop", "tpdo rate 0.05", f"drop:ids={F.TPDO1},dir=rx,rate=0.05,at={AT - 80},cycles=80",
          "master", 2, AT - 80, "tolerated"),
    F.Job("drop", "burst of 6", f"drop:ids=0x183,dir=rx,count=1,burst=6,at={AT}", "master", 1,
          AT, "safe_stop"),
    F.Job("delay", "node delayed 5 syncs", f"delay:ids=0x185,dir=rx,syncs=5,at={AT}", "master",
          1, AT, "safe_stop"),
    F.Job("dup", "tpdo rate 0.1", f"dup:ids={F.TPDO1},dir=rx,rate=0.1,at={AT - 80},cycles=80",
          "master", 1, AT - 80, "tolerated"),
    F.Job("corrupt", "dlc", f"corrupt:ids={F.TPDO1},dir=rx,mode=dlc,rate=0.02,at={AT - 80},"
          f"cycles=80", "master", 1, AT - 80, "tolerated"),
    F.Job("corrupt", "one bit flip", f"corrupt:ids=0x182,dir=rx,mode=bit,n=1,count=1,at={AT}",
          "master", 4, AT, "either"),
    F.Job("busoff", "master 2 cycles", f"busoff:at={AT},cycles=2", "master", 1, AT, "tolerated"),
    F.Job("busoff", "master 50 cycles", f"busoff:at={AT},cycles=50", "master", 1, AT,
          "safe_stop"),
    F.Job("silent", "node silent (rig tx)", f"silent:node=2,dir=tx,at={AT}", "rig", 1, AT,
          "safe_stop"),
    F.Job("emcy", "drive fault", f"emcy:node=4,at={AT},code=0x2310,frame=0", "rig", 1, AT,
          "safe_stop"),
    F.Job("kill_rig", "rig thread ends", f"kill_rig:at={AT}", "rig", 1, AT, "safe_stop"),
]


@pytest.fixture(autouse=True)
def no_leaked_buses():
    before = set(virtual.channels)
    yield
    assert not set(virtual.channels) - before, "virtual buses left open"


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("campaign")
    traj = d / "campaign.yaml"
    traj.write_text(F.TRAJECTORY)
    return str(traj), str(d)


@pytest.fixture(scope="module")
def baseline(work):
    traj, d = work
    base = F.run_job(None, traj, d)
    assert base["exit_code"] == 0, base["stop_reason"]
    return base


@pytest.mark.parametrize("job", CASES, ids=[f"{j.kind}-{j.variant}" for j in CASES])
def test_campaign_goals(job, work, baseline, cfg):
    traj, d = work
    r = F.evaluate(F.run_job(job, traj, d), baseline)
    desc = f"{job.kind} / {job.variant}: {r.get('safe_stop_message')}"
    assert r["injected"] >= 1, desc
    assert r["detected"] + r["undetectable"] == r["injected"], (desc, r["missed_detail"])
    if job.kind == "dup":
        assert r["undetectable"] == r["injected"] and r["max_deviation_mm"] < 0.5, desc
    assert not r["unexpected_stop"], desc
    if job.expect == "tolerated":
        assert r["safe_stop"] is None and r["exit_code"] == 0, desc
    elif job.expect == "safe_stop":
        assert r["safe_stop"] is not None and r["exit_code"] == 1, desc
    if r["safe_stop"] is not None:
        assert r["safe_stop"] in F.EXPECTED_STOP[job.kind], desc
        assert r["cycles_to_safe"] is not None, desc
        limit = 10
        if job.kind == "busoff":
            # nothing reaches the drives: their own watchdog (drive.sync_timeout_periods of
            # last torque after the last RPDO) is the only way to safe; docs/safety.md
            limit = cfg["drive"]["sync_timeout_periods"] + 2
        assert r["safe_after_detect"] <= limit, desc
    assert r["max_overtravel_m"] == 0.0, desc
    assert r["max_beyond_soft_m"] == 0.0, desc
    assert r["rows_lost"] == 0, desc
    if job.kind != "kill_rig":
        assert r["drives_off_at_end"], desc
