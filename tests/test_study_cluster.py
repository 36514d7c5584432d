"""A two-node Ray cluster on this machine (a head and a second node, both on 127.0.0.1, started
as ``ray start`` does and stopped by process group) runs the same study as a local Ray, with the
same rows, on both nodes; and none of its servers listens beyond loopback."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile

import pytest

from stewart_hil.config import load_config
from stewart_hil.study.campaign import run_campaign
from stewart_hil.study.store import Store
from study_support import (SHORT_SETS, free_port, group_members, is_loopback, listening_sockets,
                           stop_group, write_motion)

pytestmark = pytest.mark.ray

#: what the cluster must reproduce exactly (what a run computed, not where or when)
SAME = ("run_key", "rig_index", "controller", "motion", "status", "reason", "dof",
        "max_abs_error", "rms_error", "e_roll_max", "e_surge_max", "e_yaw_rms", "leg_max_mm",
        "leg_rms_mm", "fq_force_hf_rms_n", "fq_force_hf_peak_hz", "fq_motion_hf_rms_um",
        "fq_force_peak_ratio", "fq_saturated_cycles", "cycles", "evaluated_cycles",
        "config_hash", "p_mass_kg", "p_friction_spread_3", "p_seed")


def _ray_start(args: list[str]) -> int:
    """``ray start ARGS`` (keeping the loopback node address) in a new session; its daemons
    stay in that process group, whose id is returned."""
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    p = subprocess.Popen([sys.executable, "-m", "stewart_hil.study.ray_node", "start", *args,
                          "--disable-usage-stats"], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    out, _ = p.communicate(timeout=180)
    if p.returncode != 0:
        stop_group(p.pid)
        raise RuntimeError(f"ray start {' '.join(args)} failed:\n{out[-3000:]}")
    return p.pid


@pytest.fixture(scope="module")
def cluster():
    """A head (1 CPU) and a second node (1 CPU) on 127.0.0.1; stopped in the finalizer."""
    port = free_port()
    temp = tempfile.mkdtemp(prefix="shr-", dir="/tmp")        # short: Ray's socket paths
    groups: list[int] = []
    try:
        groups.append(_ray_start(["--head", "--node-ip-address=127.0.0.1", f"--port={port}",
                                  "--num-cpus=1", "--include-dashboard=false",
                                  f"--temp-dir={temp}"]))
        groups.append(_ray_start([f"--address=127.0.0.1:{port}", "--node-ip-address=127.0.0.1",
                                  "--num-cpus=1"]))
        yield f"127.0.0.1:{port}", groups
    finally:
        for g in reversed(groups):
            stop_group(g)
        shutil.rmtree(temp, ignore_errors=True)
    assert not any(group_members(g) for g in groups), "a Ray process outlived the cluster"


def test_two_nodes_run_the_same_study_with_the_same_rows(cluster, tmp_path):
    address, groups = cluster
    motion = write_motion(tmp_path)
    cfg = load_config(sets=list(SHORT_SETS))
    kw = dict(rigs=2, seed=5, controllers=("RJTSC", "PIDJSC"), motions=(str(motion),))
    run_campaign(cfg, tmp_path / "local", **kw)                        # its own local Ray
    ev, _ = run_campaign(cfg, tmp_path / "cluster", address=address, **kw)
    assert ev.ran == 4
    with Store(tmp_path / "local") as st:
        local = {r["run_key"]: r for r in st.rows()}
    with Store(tmp_path / "cluster") as st:
        remote = {r["run_key"]: r for r in st.rows()}
    assert set(local) == set(remote) and len(local) == 4
    for k, r in remote.items():
        assert r["status"] == "ok"
        assert {c: r[c] for c in SAME} == {c: local[k][c] for c in SAME}
    assert len({r["ray_node"] for r in remote.values()}) == 2          # both nodes worked
    # nothing of the cluster listens beyond loopback
    pids = set().union(*(group_members(g) for g in groups))
    socks = listening_sockets(pids)
    assert len(socks) >= 4, socks                        # the GCS and two raylets at least
    beyond = [s for s in socks if not is_loopback(s[0])]
    assert not beyond, f"listening beyond loopback: {beyond}"
