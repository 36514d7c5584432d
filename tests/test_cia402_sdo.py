"""SDO server: segmented transfers frame by frame (0x1008 is 24 bytes), their error paths, and a
third-party client (canopen's SdoClient) against the rig over the virtual bus."""

from __future__ import annotations

import struct

import can
import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError

from drives.cia402 import Drive
from drives.rig import Rig, SpringPlant
from stewart_hil import cia402

NODE = 3
NAME = b"stewart-hil AKD emulator"


class Wire:
    def __init__(self, cfg) -> None:
        self.sent: list[tuple[int, bytes]] = []
        self.t = 0.0
        self.drive = Drive(NODE, cfg, lambda c, d: self.sent.append((c, bytes(d))),
                           clock=lambda: self.t)
        self.drive.boot()
        self.sent.clear()

    def req(self, *data: int) -> bytes | None:
        frame = bytes(data).ljust(8, b"\0")
        self.drive.on_frame(0x600 + NODE, frame)
        answers = [d for c, d in self.sent if c == 0x580 + NODE]
        self.sent.clear()
        assert len(answers) <= 1
        return answers[0] if answers else None


@pytest.fixture
def wire(cfg) -> Wire:
    return Wire(cfg)


def _abort_code(resp: bytes | None) -> int:
    assert resp is not None and resp[0] == 0x80, f"expected an abort, got {resp!r}"
    return struct.unpack_from("<I", resp, 4)[0]


def test_segmented_upload_of_device_name(wire: Wire) -> None:
    resp = wire.req(0x40, 0x08, 0x10, 0x00)
    assert resp is not None
    assert resp[0] == 0x41, "initiate upload answer: segmented, size indicated"
    assert struct.unpack_from("<HBI", resp, 1) == (0x1008, 0, len(NAME))
    data = b""
    toggle = 0
    for k in range(10):
        seg = wire.req(0x60 | toggle << 4)
        assert seg is not None and seg[0] >> 5 == 0, f"segment {k}: {seg!r}"
        assert (seg[0] >> 4) & 1 == toggle, f"segment {k}: toggle bit"
        n = 7 - ((seg[0] >> 1) & 7)
        data += seg[1:1 + n]
        if seg[0] & 1:
            break
        toggle ^= 1
    assert data == NAME
    assert k == 3, "24 bytes are 4 segments (7 + 7 + 7 + 3)"
    # the server is idle again: another segment request is a protocol error
    assert _abort_code(wire.req(0x60)) == cia402.SDO_INVALID_COMMAND


def test_upload_toggle_error_aborts(wire: Wire) -> None:
    assert wire.req(0x40, 0x08, 0x10, 0x00)[0] == 0x41
    assert wire.req(0x60)[0] == 0x00
    assert _abort_code(wire.req(0x60)) == cia402.SDO_TOGGLE_BIT   # toggle should be 1


def test_client_abort_cancels_and_server_stays_usable(wire: Wire) -> None:
    assert wire.req(0x40, 0x08, 0x10, 0x00)[0] == 0x41
    assert wire.req(0x80, 0x08, 0x10, 0x00, 0, 0, 0x04, 0x05) is None
    assert _abort_code(wire.req(0x60)) == cia402.SDO_INVALID_COMMAND
    resp = wire.req(0x40, 0x00, 0x10, 0x00)
    assert resp[0] == 0x43 and struct.unpack_from("<I", resp, 4)[0] == 0x00020192


def test_segmented_download_of_u32(wire: Wire) -> None:
    # initiate, size indicated (4 bytes) but not expedited
    resp = wire.req(0x21, 0x65, 0x60, 0x00, 4, 0, 0, 0)
    assert resp[0] == 0x60 and resp[1:4] == bytes((0x65, 0x60, 0))
    # one segment, 4 data bytes (n = 3 unused), last
    resp = wire.req(0x00 | 3 << 1 | 1, 0x78, 0x56, 0x34, 0x12)
    assert resp[0] == 0x20
    assert wire.drive.read(0x6065) == 0x12345678
    assert wire.drive.following_window == 0x12345678


def test_segmented_download_in_two_segments_unsized(wire: Wire) -> None:
    # 0x6065 via segments without size: 3 bytes + 1 byte, toggled
    assert wire.req(0x20, 0x65, 0x60, 0x00)[0] == 0x60
    assert wire.req(0x00 | 4 << 1, 0x01, 0x02, 0x03)[0] == 0x20
    assert wire.req(0x10 | 6 << 1 | 1, 0x04)[0] == 0x30
    assert wire.drive.read(0x6065) == 0x04030201


def test_segmented_download_errors(wire: Wire) -> None:
    # announced size that does not match the object: refused at once
    assert _abort_code(wire.req(0x21, 0x65, 0x60, 0x00, 6, 0, 0, 0)) == cia402.SDO_WRONG_LENGTH
    # read-only object: refused at once
    assert _abort_code(wire.req(0x21, 0x41, 0x60, 0x00, 2, 0, 0, 0)) == cia402.SDO_READ_ONLY
    # unknown object: refused at once
    assert _abort_code(wire.req(0x21, 0x00, 0x21, 0x00, 4, 0, 0, 0)) == cia402.SDO_NO_OBJECT
    # unsized, 7 bytes to a 4-byte object: refused at the end
    assert wire.req(0x20, 0x65, 0x60, 0x00)[0] == 0x60
    assert _abort_code(wire.req(0x01, 1, 2, 3, 4, 5, 6, 7)) == cia402.SDO_WRONG_LENGTH
    # toggle error
    assert wire.req(0x21, 0x65, 0x60, 0x00, 4, 0, 0, 0)[0] == 0x60
    assert _abort_code(wire.req(0x10 | 3 << 1 | 1, 1, 2, 3, 4)) == cia402.SDO_TOGGLE_BIT
    # announced size differs from what arrived
    assert wire.req(0x21, 0x65, 0x60, 0x00, 4, 0, 0, 0)[0] == 0x60
    assert wire.req(0x00 | 4 << 1, 1, 2, 3)[0] == 0x20
    assert _abort_code(wire.req(0x10 | 7 << 1 | 1)) == cia402.SDO_WRONG_LENGTH
    # none of it changed the object
    assert wire.drive.read(0x6065) == wire.drive.od.entry(0x6065, 0).default


def test_expedited_download_without_size_takes_the_objects_size(wire: Wire) -> None:
    assert wire.req(0x22, 0x40, 0x60, 0x00, 0x06, 0x00, 0xAA, 0xBB)[0] == 0x60
    assert wire.drive.controlword == 0x0006
    assert cia402.decode_state(wire.drive.statusword) is cia402.State.READY_TO_SWITCH_ON


def test_block_transfer_refused(wire: Wire) -> None:
    assert _abort_code(wire.req(0xC2, 0x08, 0x10, 0x00, 4, 0, 0, 0)) == cia402.SDO_INVALID_COMMAND
    assert _abort_code(wire.req(0xA4, 0x08, 0x10, 0x00, 127)) == cia402.SDO_INVALID_COMMAND


def test_no_sdo_in_nmt_stopped(wire: Wire) -> None:
    wire.drive.on_frame(0x000, bytes((cia402.NMT_STOP, NODE)))
    assert wire.req(0x40, 0x00, 0x10, 0x00) is None
    wire.drive.on_frame(0x000, bytes((cia402.NMT_PRE_OPERATIONAL, 0)))
    assert wire.req(0x40, 0x00, 0x10, 0x00)[0] == 0x43


# ---------------------------------------------------------------------------------------------
# A third-party SDO client: canopen's, with the EDS, over the virtual bus.


@pytest.fixture
def canopen_node(cfg, request):
    channel = f"sdo-{request.node.name}"
    net = canopen.Network()
    net.connect(interface="virtual", channel=channel)
    rig_bus = can.Bus(interface="virtual", channel=channel)
    rig = Rig(cfg, rig_bus, plant=SpringPlant(6))
    rig.start()
    try:
        node = net.add_node(NODE, str(cfg.path("drive.eds")))
        node.sdo.RESPONSE_TIMEOUT = 2.0
        yield node, rig
    finally:
        rig.stop()
        rig_bus.shutdown()
        net.disconnect()


def test_canopen_client_reads_and_writes(canopen_node) -> None:
    node, rig = canopen_node
    assert node.sdo.upload(0x1008, 0) == NAME                 # segmented upload
    assert node.sdo["Manufacturer device name"].raw == NAME.decode()
    assert node.sdo[0x1018][1].raw == 0x5348494C
    assert node.sdo[0x1018][4].raw == 0x53480000 + NODE
    node.sdo.download(0x6065, 0, struct.pack("<I", 123456), force_segment=True)
    assert node.sdo[0x6065].raw == 123456
    node.sdo[0x6060].raw = 9
    assert node.sdo[0x6061].raw == 9
    with pytest.raises(SdoAbortedError) as exc:
        node.sdo[0x6060].raw = 8
    assert exc.value.code == cia402.SDO_VALUE_RANGE
    with pytest.raises(SdoAbortedError) as exc:
        node.sdo.upload(0x2100, 0)
    assert exc.value.code == cia402.SDO_NO_OBJECT
    with pytest.raises(SdoAbortedError) as exc:
        node.sdo.download(0x6040, 0, b"\x06\x00\x00\x00")
    assert exc.value.code == cia402.SDO_WRONG_LENGTH
    assert rig.errors == 0


def test_canopen_pdo_save_configures_the_drive(canopen_node) -> None:
    """canopen's own PDO configuration sequence (with its RTR bit and save order) is accepted."""
    node, rig = canopen_node
    node.tpdo.read()
    node.rpdo.read()
    t = node.tpdo[1]
    t.clear()
    t.add_variable(0x6064)
    t.add_variable(0x6041)
    t.trans_type = 1
    t.enabled = True
    t.save()
    r = node.rpdo[1]
    r.clear()
    r.add_variable(0x6071)
    r.trans_type = 1
    r.enabled = True
    r.save()
    d = rig.drive(NODE)
    assert d.tpdos[0].valid and d.tpdos[0].entries == [(0x6064, 0, 32), (0x6041, 0, 16)]
    assert d.tpdos[0].trans == 1
    assert d.rpdos[0].valid and d.rpdos[0].entries == [(0x6071, 0, 16)]
