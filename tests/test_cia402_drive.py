"""The drive emulator's CiA 301 side, frame by frame with a fake clock: EDS, NMT, heartbeat,
PDO transmission types, latching, EMCY layout, and that no frame can crash it."""

from __future__ import annotations

import struct

import canopen
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drives.cia402 import LIVE, Drive, load_dictionary, period_problem
from stewart_hil import cia402
from stewart_hil.cia402 import State

NODE = 7


class Bench:
    def __init__(self, cfg, **kw) -> None:
        self.sent: list[tuple[int, bytes]] = []
        self.t = 10.0
        self.d = Drive(NODE, cfg, lambda c, b: self.sent.append((c, bytes(b))),
                       clock=lambda: self.t, **kw)

    def take(self, cob: int | None = None) -> list[tuple[int, bytes]]:
        out = [f for f in self.sent if cob is None or f[0] == cob]
        self.sent = [f for f in self.sent if f not in out]
        return out

    def sdo_write(self, index: int, sub: int, value: int, size: int) -> None:
        data = int(value).to_bytes(size, "little", signed=value < 0).ljust(4, b"\0")
        self.d.on_frame(0x600 + NODE, struct.pack("<BHB", 0x23 | (4 - size) << 2, index, sub)
                        + data)
        (cob, resp), = self.take(0x580 + NODE)
        assert resp[0] == 0x60, f"write 0x{index:04X}:{sub} refused: {resp.hex()}"

    def nmt(self, cs: int, node: int = NODE) -> None:
        self.d.on_frame(0x000, bytes((cs, node)))


@pytest.fixture
def bench(cfg) -> Bench:
    b = Bench(cfg)
    b.d.boot()
    b.take()
    return b


def test_eds_parses_with_canopen_and_matches_the_live_table(cfg) -> None:
    od = canopen.objectdictionary.import_od(str(cfg.path("drive.eds")), NODE)
    assert od[0x1008].default == "stewart-hil AKD emulator"
    assert od[0x1014].default == 0x80 + NODE
    assert od[0x1400][1].default == 0x200 + NODE
    assert od.device_information.product_name == "stewart-hil AKD emulator"
    d = load_dictionary(cfg.path("drive.eds"), NODE)
    mappable = {k for k, e in d.entries.items() if e.mappable}
    assert mappable <= set(LIVE), "every PDO-mappable object must be a live drive attribute"
    for key in LIVE:
        assert key in d.entries
    # every object in the EDS object lists exists, and vice versa
    listed = {obj.index for obj in od.values()}
    assert listed == {i for i, _ in d.entries}


def test_boot_up_message_and_states(cfg) -> None:
    b = Bench(cfg)
    assert b.d.state is State.NOT_READY_TO_SWITCH_ON
    b.d.on_frame(0x600 + NODE, bytes(8))
    assert b.take() == [], "no SDO before boot-up"
    b.d.boot()
    assert b.take() == [(0x700 + NODE, b"\x00")]
    assert b.d.nmt == cia402.HB_PRE_OPERATIONAL
    assert b.d.state is State.SWITCH_ON_DISABLED


def test_nmt_addressing_and_pdo_gating(bench: Bench) -> None:
    bench.nmt(cia402.NMT_START, node=NODE + 1)
    assert bench.d.nmt == cia402.HB_PRE_OPERATIONAL, "another node's NMT is ignored"
    # default RPDO1 = controlword, event-driven, 0x200 + id; ignored in pre-operational
    bench.d.on_frame(0x200 + NODE, struct.pack("<H", 0x0006))
    assert bench.d.state is State.SWITCH_ON_DISABLED
    bench.nmt(cia402.NMT_START, node=0)                       # broadcast
    assert bench.d.nmt == cia402.HB_OPERATIONAL
    # entering operational sends the event TPDO (default TPDO1 = statusword) at once
    assert bench.take() == [(0x180 + NODE, struct.pack("<H", bench.d.statusword))]
    bench.d.on_frame(0x200 + NODE, struct.pack("<H", 0x0006))
    assert bench.d.state is State.READY_TO_SWITCH_ON
    assert bench.take() == [(0x180 + NODE, struct.pack("<H", 0x0231))], "statusword on change"
    bench.d.on_frame(0x200 + NODE, struct.pack("<H", 0x0006))
    assert bench.take() == [], "no change, no event TPDO"
    bench.nmt(cia402.NMT_STOP)
    assert bench.d.nmt == cia402.HB_STOPPED
    bench.d.on_frame(0x200 + NODE, struct.pack("<H", 0x0007))
    assert bench.d.state is State.READY_TO_SWITCH_ON, "no PDO in stopped"
    bench.nmt(cia402.NMT_PRE_OPERATIONAL)
    assert bench.d.nmt == cia402.HB_PRE_OPERATIONAL


def test_reset_node_and_reset_communication(bench: Bench) -> None:
    bench.sdo_write(0x1800, 1, 0xC0000180 + NODE, 4)          # TPDO1 invalid
    bench.sdo_write(0x6072, 0, 700, 2)
    bench.sdo_write(0x6040, 0, 0x0006, 2)
    assert bench.d.state is State.READY_TO_SWITCH_ON
    bench.nmt(cia402.NMT_RESET_COMMUNICATION)
    assert bench.take() == [(0x700 + NODE, b"\x00")]
    assert bench.d.tpdos[0].valid, "communication objects back to the EDS defaults"
    assert bench.d.max_torque == 700, "application objects kept"
    assert bench.d.state is State.READY_TO_SWITCH_ON, "reset communication keeps the 402 state"
    bench.sdo_write(0x1800, 1, 0xC0000180 + NODE, 4)
    bench.nmt(cia402.NMT_RESET_NODE)
    assert bench.take() == [(0x700 + NODE, b"\x00")]
    assert bench.d.tpdos[0].valid
    assert bench.d.max_torque == bench.d.peak_permille
    assert bench.d.state is State.SWITCH_ON_DISABLED
    assert bench.d.nmt == cia402.HB_PRE_OPERATIONAL


def test_heartbeat_producer(bench: Bench) -> None:
    bench.take()
    bench.sdo_write(0x1017, 0, 100, 2)
    assert bench.d.next_deadline == pytest.approx(bench.t + 0.1)
    bench.d.poll(bench.t + 0.0999)
    assert bench.take() == []
    bench.d.poll(bench.t + 0.1)
    assert bench.take() == [(0x700 + NODE, bytes((cia402.HB_PRE_OPERATIONAL,)))]
    bench.nmt(cia402.NMT_START)
    bench.take()
    bench.d.poll(bench.t + 0.2)
    assert bench.take() == [(0x700 + NODE, bytes((cia402.HB_OPERATIONAL,)))]
    bench.nmt(cia402.NMT_STOP)
    bench.d.poll(bench.t + 0.3)
    assert bench.take() == [(0x700 + NODE, bytes((cia402.HB_STOPPED,)))]
    # a long gap does not make the producer burst
    bench.d.poll(bench.t + 5.0)
    assert len(bench.take()) == 1


def _map_tpdo(b: Bench, n: int, trans: int, entries: list[int]) -> None:
    comm, mp, cob = 0x1800 + n - 1, 0x1A00 + n - 1, 0x180 + 0x100 * (n - 1) + NODE
    b.sdo_write(comm, 1, cob | cia402.PDO_COB_INVALID, 4)
    b.sdo_write(mp, 0, 0, 1)
    for k, e in enumerate(entries, start=1):
        b.sdo_write(mp, k, e, 4)
    b.sdo_write(mp, 0, len(entries), 1)
    b.sdo_write(comm, 2, trans, 1)
    b.sdo_write(comm, 1, cob, 4)


def test_tpdo_transmission_types(bench: Bench) -> None:
    _map_tpdo(bench, 1, 3, [0x60640020])          # every 3rd SYNC
    _map_tpdo(bench, 2, 0, [0x606C0020])          # on SYNC, only when changed
    bench.nmt(cia402.NMT_START)
    bench.take()
    seen = []
    for k in range(1, 10):
        bench.d.on_sync(bench.t, 1000 + k, 500 if k < 5 else 600)
        seen.append([(c, struct.unpack("<i", d)[0]) for c, d in bench.take()])
    t1, t2 = 0x180 + NODE, 0x280 + NODE
    assert [s for s in seen if (t1, 1003) in s or (t1, 1006) in s or (t1, 1009) in s] == \
        [s for s in seen if any(c == t1 for c, _ in s)], "TPDO1 only on SYNC 3, 6, 9"
    assert sum(c == t1 for s in seen for c, _ in s) == 3
    assert [v for s in seen for c, v in s if c == t2] == [500, 600], "TPDO2 only on change"


def test_tpdo_not_sent_before_operational(bench: Bench) -> None:
    _map_tpdo(bench, 1, 1, [0x60640020])
    bench.d.on_sync(bench.t, 5, 0)
    assert bench.take(0x180 + NODE) == []
    bench.nmt(cia402.NMT_START)
    bench.take()
    bench.d.on_sync(bench.t, 6, 0)
    assert bench.take(0x180 + NODE) == [(0x180 + NODE, struct.pack("<i", 6))]


def test_sync_rpdo_is_latched_until_the_sync(bench: Bench) -> None:
    cob = 0x300 + NODE
    bench.sdo_write(0x1401, 1, cob | cia402.PDO_COB_INVALID, 4)
    bench.sdo_write(0x1601, 0, 0, 1)
    bench.sdo_write(0x1601, 1, 0x60710010, 4)
    bench.sdo_write(0x1601, 0, 1, 1)
    bench.sdo_write(0x1401, 2, 1, 1)
    bench.sdo_write(0x1401, 1, cob, 4)
    bench.nmt(cia402.NMT_START)
    bench.d.on_frame(cob, struct.pack("<h", 123))
    assert bench.d.target_torque == 0, "latched, not yet active"
    bench.d.on_frame(cob, struct.pack("<h", 124))              # the last one counts
    bench.d.on_sync(bench.t, 0, 0)
    assert bench.d.target_torque == 124
    bench.d.on_frame(cob, struct.pack("<hb", 1, 2))             # 3 bytes for a 2-byte PDO
    assert bench.d.bad_length_frames == 1
    bench.d.on_sync(bench.t, 0, 0)
    assert bench.d.target_torque == 124
    assert bench.d.rpdo_count == 2


def test_emcy_frame_layout_and_cob_id(bench: Bench) -> None:
    bench.take()
    bench.d.inject_fault(0x7305, detail=-42)
    (cob, data), = bench.take(0x80 + NODE)
    assert len(data) == 8
    code, reg, src, detail = struct.unpack("<HBBi", data)
    assert (code, reg, src, detail) == (0x7305, 0x01, 0, -42)
    assert bench.d.read(0x603F) == 0x7305 and bench.d.read(0x1001) == 0x01
    # EMCY switched off (COB-ID bit 31): the fault still happens, silently
    bench.sdo_write(0x1014, 0, 0x80000080 + NODE, 4)
    bench.d.on_frame(0x000, bytes((cia402.NMT_START, NODE)))
    bench.d.on_frame(0x200 + NODE, struct.pack("<H", 0x0080))   # reset via default RPDO1
    assert bench.d.state is State.SWITCH_ON_DISABLED
    bench.d.inject_fault(0x7305)
    assert bench.d.state is State.FAULT
    assert bench.take(0x80 + NODE) == []


def test_fault_injection_over_sdo(bench: Bench) -> None:
    bench.take()
    bench.sdo_write(0x2001, 0, 0x5441, 2)
    assert bench.d.state is State.FAULT
    assert [struct.unpack_from("<H", d)[0] for _, d in bench.take(0x80 + NODE)] == [0x5441]


def test_period_rules() -> None:
    akd = {"period_rule": "whole_ms", "min_period_s": 0.001, "max_period_s": 0.02}
    virtual = {"period_rule": "any", "min_period_s": 0.0005, "max_period_s": 0.02}
    assert period_problem(akd, 157, -5) is not None
    assert period_problem(akd, 1, -3) is None
    assert period_problem(akd, 2, -3) is None
    assert period_problem(akd, 200, -5) is None
    assert period_problem(akd, 20, -3) is None
    assert period_problem(akd, 21, -3) is not None
    assert period_problem(akd, 5, -4) is not None           # 0.5 ms
    assert period_problem(virtual, 157, -5) is None
    assert period_problem(virtual, 5, -4) is None
    assert period_problem(virtual, 4, -4) is not None
    assert period_problem(virtual, 0, -3) is not None


def test_sync_watchdog_arms_only_after_a_sync(bench: Bench) -> None:
    """Enabling over SDO before the cyclic loop runs does not fault; once SYNC ran, losing it
    does (within sync_timeout_periods periods)."""
    for cw in (0x0006, 0x0007, 0x000F):
        bench.sdo_write(0x6040, 0, cw, 2)
    assert bench.d.state is State.OPERATION_ENABLED
    bench.d.poll(bench.t + 10.0)
    assert bench.d.state is State.OPERATION_ENABLED
    bench.t += 10.0
    bench.d.on_sync(bench.t, 0, 0)
    timeout = bench.d.sync_timeout_s()
    assert timeout == pytest.approx(10 * bench.d.period_s)
    assert bench.d.next_deadline == pytest.approx(bench.t + timeout)
    bench.d.poll(bench.t + timeout * 0.999)
    assert bench.d.state is State.OPERATION_ENABLED
    bench.d.poll(bench.t + timeout * 1.001)
    assert bench.d.state is State.FAULT
    assert bench.d.error_code == cia402.EMCY_SYNC_TIMEOUT


FRAME_IDS = st.sampled_from([0x000, 0x080, 0x180 + NODE, 0x200 + NODE, 0x300 + NODE, 0x600 + NODE,
                             0x700 + 127, 0x123, 0x7FF])


@settings(max_examples=400, deadline=None, derandomize=True)
@given(frames=st.lists(st.tuples(FRAME_IDS, st.binary(max_size=8)), max_size=30))
def test_no_frame_sequence_crashes_the_drive(cfg, frames) -> None:
    b = Bench(cfg)
    b.d.boot()
    b.nmt(cia402.NMT_START)
    for cob, data in frames:
        b.d.on_frame(cob, data)
        b.d.poll()
        b.t += 0.001
    assert b.d.state in State
    # every SDO answer is a full 8-byte frame
    assert all(len(d) == 8 for c, d in b.sent if c == 0x580 + NODE)


def test_nmt_stop_while_enabled_turns_the_torque_off(bench: Bench) -> None:
    """NMT stopped ends PDO communication: an enabled drive must not keep its last torque."""
    bench.nmt(cia402.NMT_START)
    for cw in (0x0006, 0x0007, 0x000F):
        bench.sdo_write(0x6040, 0, cw, 2)
    assert bench.d.state is State.OPERATION_ENABLED
    bench.take()
    bench.nmt(cia402.NMT_STOP)
    assert bench.d.state is State.FAULT
    assert bench.d.torque_nm == 0.0
    (cob, data), = bench.take(0x80 + NODE)
    assert int.from_bytes(data[:2], "little") == cia402.EMCY_COMMUNICATION
    assert bench.d.nmt == cia402.HB_STOPPED
