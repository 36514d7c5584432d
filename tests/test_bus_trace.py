"""CAN log recording in the standard python-can formats, and the replay of leg positions."""

from __future__ import annotations

import struct
import time

import can
import numpy as np
import pytest

from stewart_hil.bus.trace import Recorder, replay
from stewart_hil.config import load_config
from stewart_hil.units import Scaling

NODES = [1, 2, 3, 4, 5, 6]


def synthetic_run(rec: Recorder, counts: np.ndarray, torques: np.ndarray,
                  t0: float = 1000.0) -> None:
    """Commissioning noise, then per cycle: SYNC (tx), 6 TPDO1 (rx), 6 RPDO1 (tx)."""
    t = t0
    rec.record(t, 0x601, bytes(8), False)   # before the first SYNC: ignored by replay
    rec.record(t, 0x581, bytes(8), True)
    for k in range(counts.shape[0]):
        t += 0.00157
        rec.record(t, 0x080, b"", False)
        for leg, n in enumerate(NODES):
            if counts[k, leg] is not None and counts[k, leg] >= 0:
                rec.record(t + 1e-4, 0x180 + n, struct.pack("<i", int(counts[k, leg])), True)
        rec.record(t + 2e-4, 0x281, b"\x37\x02", True)     # event TPDO: not a position
        for leg, n in enumerate(NODES):
            rec.record(t + 3e-4, 0x200 + n, struct.pack("<h", int(torques[k, leg])), False)


@pytest.mark.parametrize("fmt", ["asc", "log", "blf"])
def test_every_format_reads_back_frame_for_frame(tmp_path, fmt):
    rec = Recorder(tmp_path / "run", fmt, "vcan0", flush_s=0)
    frames = [(1000.0 + i * 1e-3, cid, data, rx) for i, (cid, data, rx) in enumerate([
        (0x080, b"", False), (0x181, b"\x01\x02\x03\x04", True), (0x201, b"\xff\x7f", False),
        (0x701, b"\x05", True), (0x7FF, bytes(range(8)), True)])]
    for f in frames:
        rec.record(*f)
    rec.close()
    rec.close()  # idempotent
    assert rec.path.suffix == "." + fmt and rec.frames == len(frames)
    back = list(can.LogReader(str(rec.path)))
    assert [(m.arbitration_id, bytes(m.data)) for m in back] == [(f[1], f[2]) for f in frames]
    if fmt != "log":  # candump .log has no direction on read-back in python-can 4.6
        assert [m.is_rx for m in back] == [f[3] for f in frames]
    dt = [m.timestamp - back[0].timestamp for m in back]
    np.testing.assert_allclose(dt, [f[0] - frames[0][0] for f in frames], atol=2e-6)


def test_replay_recovers_positions_and_commands_per_cycle(tmp_path):
    cfg = load_config()
    rng = np.random.default_rng(7)
    counts = rng.integers(0, 2**22, size=(40, 6))
    torques = rng.integers(-3000, 3000, size=(40, 6))
    counts[5, 2] = -1   # a missing TPDO
    rec = Recorder(tmp_path / "run", "asc", flush_s=0)
    synthetic_run(rec, counts, torques)
    rec.record(2000.0, 0x183, b"\x01\x02", True)  # wrong length: ignored
    rec.close()
    r = replay(rec.path, cfg)
    assert r.cycles == 40 and r.ignored == 1
    sc = Scaling.from_config(cfg)
    exp = sc.counts_to_length(counts)
    exp[5, 2] = np.nan
    np.testing.assert_array_equal(r.lengths_m, exp)
    np.testing.assert_array_equal(r.torque_permille, torques.astype(float))


def test_background_writer_flushes_during_the_run(tmp_path):
    """Committed frames reach the spool file through the writer process while the recorder is
    open (the control loop commits once per cycle)."""
    rec = Recorder(tmp_path / "run", "log", "vcan0", flush_s=0.02)
    try:
        for i in range(1000):
            rec.record(1000.0 + i * 1e-4, 0x181, struct.pack("<i", i), True)
        assert rec.frames == 0          # recorded, not committed: nothing written yet
        rec.commit()
        deadline = time.monotonic() + 5.0
        while rec.frames < 1000 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert rec.frames == 1000  # written while the recorder is still open
    finally:
        rec.close()
    assert len(rec.path.read_text().splitlines()) == 1000


def test_a_spool_left_by_a_killed_run_converts_to_the_same_log(tmp_path):
    """The writer process spools; the log itself is written at close. A run that never
    closes (killed) leaves the spool, complete up to the last commit, and it converts."""
    from stewart_hil.bus.trace import convert_spool, main, read_spool

    rec = Recorder(tmp_path / "run", "asc", flush_s=0.02)
    frames = [(1000.0 + i * 1e-4, 0x181 + i % 6, struct.pack("<i", i), bool(i % 2))
              for i in range(500)]
    for f in frames:
        rec.record(*f)
    rec.record_msg(can.Message(timestamp=1000.1, arbitration_id=0x1ABCDE, is_extended_id=True,
                               data=b"\x01"))
    rec.record_msg(can.Message(timestamp=1000.2, arbitration_id=0x601, is_remote_frame=True,
                               dlc=8, is_extended_id=False))
    rec.commit()
    deadline = time.monotonic() + 5.0
    while rec.frames < 502 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert rec.spool_path is not None and rec.spool_path.exists()
    # what a killed process leaves: the spool (plus a truncated record, as a crash mid-write)
    left = tmp_path / "left.asc.spool"
    left.write_bytes(rec.spool_path.read_bytes() + b"\x00" * 7)
    rec.close()
    assert not rec.spool_path.exists()          # converted and removed at close
    got = list(read_spool(left))
    assert len(got) == 502
    assert [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in got[:500]] == \
        [(t, c, d, r) for t, c, d, r in frames]
    assert got[500].is_extended_id and got[500].arbitration_id == 0x1ABCDE
    assert got[501].is_remote_frame and got[501].dlc == 8
    out = convert_spool(left, "asc")
    assert out == tmp_path / "left.asc"
    ours = [(round(m.timestamp, 6), m.arbitration_id, bytes(m.data))
            for m in can.LogReader(str(out))]
    theirs = [(round(m.timestamp, 6), m.arbitration_id, bytes(m.data))
              for m in can.LogReader(str(rec.path))]
    assert ours == theirs and len(ours) == 502
    assert main([str(left), "log"]) == 0 and (tmp_path / "left.asc.log").exists()
    assert main([str(tmp_path / "missing.spool")]) == 1
    assert main([]) == 2
