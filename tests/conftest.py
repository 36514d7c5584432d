import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def cfg():
    from stewart_hil.config import load_config

    return load_config()


@pytest.fixture(scope="session")
def model(cfg):
    from stewart_hil.model import Model

    return Model.from_config(cfg)


def workspace_poses(n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    """Random poses inside the workspace of the default platform (legs within limits)."""
    rng = np.random.default_rng(seed)
    amp = np.array([0.06, 0.06, 0.05, np.radians(8), np.radians(8), np.radians(10)]) * scale
    return rng.uniform(-1.0, 1.0, (n, 6)) * amp


OUR_THREADS = ("can-reader", "can-master-heartbeat", "can-log-writer", "stewart-hil-rig")


def assert_no_leaks(bus_prefix: str, grace_s: float = 2.0) -> None:
    """Fail when a master/rig thread or a virtual or inprocess bus whose channel starts with
    ``bus_prefix`` is still alive ``grace_s`` after a test (python-can's own test style)."""
    import threading
    import time

    from can.interfaces import virtual

    from stewart_hil.transport import inproc

    deadline = time.monotonic() + grace_s
    while True:
        threads = [t.name for t in threading.enumerate() if t.name in OUR_THREADS]
        buses = [ch for ch, qs in virtual.channels.items()
                 if str(ch).startswith(bus_prefix) and qs]
        buses += [ch for ch, hub in list(inproc._hubs.items())
                  if str(ch).startswith(bus_prefix) and hub.members]
        if not (threads or buses) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    assert not threads, f"leaked threads: {threads}"
    assert not buses, f"leaked virtual buses: {buses}"


def offset_position(node: int, at: int, counts: int):
    """A rig hook (``rig_hook(rig)``): node's encoder reads ``counts`` more at the rig's SYNC
    number ``at`` (one sample; ``rig.cycles`` counts the SYNCs handled before the current one)."""
    def hook(rig):
        d = rig.drive(node)
        orig = d.sync_latch

        def sync_latch(now, pos, vel):
            return orig(now, pos + counts if rig.cycles + 1 == at else pos, vel)
        d.sync_latch = sync_latch
    return hook


#: one short roll period with short ramps (the run-loop tests' motion)
#: RJTSC with the paper's gains (its defaults until 25 Dec 2026, config/paper/rjtsc.yaml): the
#: tests written for the paper's numbers load it by name
PAPER_RJTSC = Path(__file__).resolve().parents[1] / "config" / "paper" / "rjtsc.yaml"

SHORT_ROLL = """\
trajectory:
  periods: 1
  ramp_in_s: 0.2
  ramp_out_s: 0.2
  hold_start_s: 0.05
  hold_end_s: 0.05
  sines:
    - {dof: roll, amplitude: 3.0, frequency_hz: 1.0}
"""


#: the wall-clock columns of run.csv (everything else is a function of the rig and the law)
TIMING = ("lateness_s", "compute_s", "tpdo_latency_s", "rpdo_send_s", "cycle_s")


def assert_same_rows(a: Path, b: Path) -> None:
    """Two run directories recorded the same rows (NaN where NaN), timing columns aside."""
    from stewart_hil.runtime.record import read_rows

    ca, ra = read_rows(a)
    cb, rb = read_rows(b)
    assert ca == cb and ra.shape == rb.shape, (ra.shape, rb.shape)
    keep = [i for i, c in enumerate(ca) if c not in TIMING]
    x, y = ra[:, keep], rb[:, keep]
    same = (x == y) | (np.isnan(x) & np.isnan(y))
    if not same.all():
        r, c = np.argwhere(~same)[0]
        raise AssertionError(f"row {r} column {ca[keep[c]]}: {x[r, c]!r} != {y[r, c]!r}")
