"""PDO layout checks and the precompiled byte codecs of the hot path; the one-reader dispatch."""

from __future__ import annotations

import itertools
import struct

import can
import numpy as np
import pytest

from stewart_hil import cia402
from stewart_hil.bus.link import CanLink
from stewart_hil.bus.pdo import PdoLayout, RpdoPacker, RxTable, TpdoDecoder, command_table
from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError

_ch = itertools.count()

RICH = [
    "can.pdo.rpdo=[{number: 1, cob_base: 0x200, transmission: 1, "
    "entries: [[0x6071, 0, 16], [0x6040, 0, 16]]}]",
    "can.pdo.tpdo=[{number: 1, cob_base: 0x180, transmission: 1, "
    "entries: [[0x6064, 0, 32], [0x6041, 0, 16], [0x6077, 0, 16]]}, "
    "{number: 3, cob_base: 0x380, transmission: 1, entries: [[0x606C, 0, 32]]}]",
]


def test_default_layout_words_and_lengths():
    cfg = load_config()
    lay = PdoLayout.from_config(cfg)
    assert [s.length for s in lay.rpdos] == [2, 2] and [s.length for s in lay.tpdos] == [4, 2]
    assert [s.synchronous for s in lay.rpdos + lay.tpdos] == [True, False, True, False]
    assert lay.rpdos[0].entries[0].word == 0x60710010
    assert lay.tpdos[0].entries[0].word == 0x60640020
    assert (lay.rpdos[0].comm_index, lay.rpdos[0].map_index) == (0x1400, 0x1600)
    assert (lay.tpdos[1].comm_index, lay.tpdos[1].map_index) == (0x1801, 0x1A01)
    assert lay.tpdos[0].cob_id(3) == 0x183


def test_pack_and_unpack_roundtrip_all_signed_extremes():
    cfg = load_config(sets=RICH)
    lay = PdoLayout.from_config(cfg)
    rx = RxTable(lay)
    # TPDO1 of node 2: position -1 (INTEGER32), statusword 0x1237, torque -32768 (INTEGER16)
    dec = TpdoDecoder(lay.tpdos[0], node_id=2, leg=1, table=rx)
    assert dec.cob_id == 0x182 and dec.length == 8
    dec.decode(bytearray(struct.pack("<iHh", -1, 0x1237, -32768)))
    assert rx.values[0x6064][1] == -1 and rx.values[0x6041][1] == 0x1237
    assert rx.values[0x6077][1] == -32768
    assert rx.values[0x6064][0] == 0  # other legs untouched
    dec3 = TpdoDecoder(lay.tpdos[1], node_id=6, leg=5, table=rx)
    dec3.decode(bytes.fromhex("00000080"))  # INT32 min, little endian
    assert rx.values[0x606C][5] == -(2**31)
    cmd = command_table(lay)
    cmd[0x6071][:] = [-1, 2, 3, 4, 5, 32767]
    cmd[0x6040][:] = [0x0F] * 6
    p = RpdoPacker(lay.rpdos[0], node_id=6, leg=5, commands=cmd)
    assert p.cob_id == 0x206
    assert p.data() == bytes.fromhex("ff7f0f00")
    assert RpdoPacker(lay.rpdos[0], 1, 0, cmd).data() == bytes.fromhex("ffff0f00")
    # the packer reads the table at send time (the hot path mutates it in place)
    cmd[0x6071][0] = 256
    assert RpdoPacker(lay.rpdos[0], 1, 0, cmd).data() == bytes.fromhex("00010f00")


def test_force_to_wire_and_back_goes_through_scaling_once():
    cfg = load_config()
    from stewart_hil.units import Scaling

    sc = Scaling.from_config(cfg)
    f = np.array([0.0, 1.0, -1.0, 1e6, -1e6, 2.5 * sc.force_per_permille])
    pm = sc.force_to_permille(f)
    assert pm.tolist()[3:5] == [32767, -32767]
    data = struct.pack("<h", int(pm[5]))
    assert struct.unpack("<h", data)[0] == 2  # round half to even: 2.5 -> 2


@pytest.mark.parametrize("sets, words", [
    (["can.pdo.rpdo=[{number: 1, cob_base: 0x200, transmission: 1, "
      "entries: [[0x6071, 0, 32]]}]"], "has 16 bits"),
    (["can.pdo.rpdo=[{number: 1, cob_base: 0x200, transmission: 1, "
      "entries: [[0x2000, 0, 16]]}]"], "cannot be mapped"),
    (["can.pdo.tpdo=[{number: 1, cob_base: 0x180, transmission: 255, "
      "entries: [[0x6064, 0, 32]]}]"], "no synchronous TPDO maps 0x6064"),
    (["can.pdo.tpdo=[{number: 1, cob_base: 0x200, transmission: 1, "
      "entries: [[0x6064, 0, 32]]}]"], "collides with RPDO1"),
    (["can.pdo.tpdo=[{number: 1, cob_base: 0x580, transmission: 1, "
      "entries: [[0x6064, 0, 32]]}]"], "the SDO id of node"),
    (["can.pdo.tpdo=[{number: 1, cob_base: 0x180, transmission: 1, entries: "
      "[[0x6064, 0, 32], [0x606C, 0, 32], [0x6041, 0, 16]]}]"], "more than 8 bytes"),
    (["can.pdo.rpdo=[{number: 1, cob_base: 0x200, transmission: 245, "
      "entries: [[0x6071, 0, 16]]}]"], "reserved"),
    (["can.master_node_id=3"], "also a drive's"),
])
def test_bad_layouts_are_one_line_config_errors(sets, words):
    cfg = load_config(sets=sets)
    with pytest.raises(ConfigError) as ei:
        PdoLayout.from_config(cfg)
    assert words in str(ei.value) and "\n" not in str(ei.value)


# -- the dispatch: unknown ids and wrong lengths are counted and ignored -----------------------


def test_dispatch_routes_counts_and_survives_garbage():
    ch = f"test-bus-pdo-{next(_ch)}"
    with can.Bus(interface="virtual", channel=ch) as bus:
        link = CanLink(bus)
        got: list[bytes] = []
        watched: list[int] = []
        notified: list[int] = []
        link.set_fast(0x181, 4, lambda d: got.append(bytes(d)))
        link.watch(0x701, lambda cid, d, t: watched.append(d[0]))
        link.network.subscribe(0x581, lambda cid, d, t: notified.append(cid))

        def frame(cid, data, **kw):
            return can.Message(arbitration_id=cid, data=data, is_extended_id=False, **kw)

        link.dispatch(frame(0x181, b"\x01\x00\x00\x00"))
        link.dispatch(frame(0x181, b"\x01\x00"))                 # wrong length
        link.dispatch(frame(0x181, b"\x01\x00\x00\x00\x00"))     # wrong length
        link.dispatch(frame(0x123, b"\xff"))                     # nobody listens
        link.dispatch(can.Message(arbitration_id=0x181, is_extended_id=True, data=b"1234"))
        link.dispatch(frame(0x181, b"", is_remote_frame=True))
        link.dispatch(can.Message(is_error_frame=True))
        link.dispatch(frame(0x701, b"\x05"))
        link.dispatch(frame(0x701, b""))  # malformed heartbeat: the watcher raises, counted
        link.dispatch(frame(0x581, b"\x60" + bytes(7)))
        c = link.counters
        assert got == [b"\x01\x00\x00\x00"]
        assert c.bad_length == 2 and c.unknown_id == 3 and c.error_frames == 1
        assert watched == [5] and c.handler_errors == 1
        assert notified == [0x581]
        assert c.rx == 10
        link.close()


def test_only_one_reader_at_a_time_and_inline_pump():
    ch = f"test-bus-pdo-{next(_ch)}"
    with can.Bus(interface="virtual", channel=ch) as bus, \
            can.Bus(interface="virtual", channel=ch) as peer:
        link = CanLink(bus)
        got: list[int] = []
        link.set_fast(0x181, 1, lambda d: got.append(d[0]))
        link.start_reader()
        peer.send(can.Message(arbitration_id=0x181, data=b"\x01", is_extended_id=False))
        for _ in range(200):
            if got:
                break
            import time
            time.sleep(0.005)
        assert got == [1]
        link.enter_cyclic()   # the reader thread is joined before the control thread reads
        assert link._reader is None
        for v in (2, 3, 4):
            peer.send(can.Message(arbitration_id=0x181, data=bytes([v]), is_extended_id=False))
        assert link.pump(1.0) == 3
        assert got == [1, 2, 3, 4]
        link.leave_cyclic()
        assert link._reader is not None and link._reader.is_alive()
        link.close()
        assert link._reader is None


def test_a_failed_burst_is_counted_and_taken_back_from_the_log(tmp_path):
    """A bus that groups a block's frames (udp_loopback) fails to send the block at its end:
    the link counts each frame as a tx error (not sent), takes them back from the CAN log, and
    raises nothing into the loop; a later frame goes out and is logged as usual."""
    from stewart_hil.bus.trace import Recorder
    from stewart_hil.transport import UdpLoopbackBus, free_ports

    a, b = free_ports()
    with UdpLoopbackBus(f"127.0.0.1:{a}>127.0.0.1:{b}") as bus:
        rec = Recorder(tmp_path / "x", "log", "udp", flush_s=0)
        link = CanLink(bus, rec)

        def refuse(sock: object, packet: bytes, timeout: object) -> None:
            raise can.CanOperationError("udp_loopback: send failed: no buffer (simulated)")

        bus._sendto = refuse                    # type: ignore[method-assign]
        with link.burst():
            for k in range(3):
                assert link.send(0x201 + k, b"\x01\x00")   # queued: the block's end sends
        c = link.counters                      # the block's end raised inside the link
        assert (c.tx, c.tx_errors) == (0, 3)
        assert bus.stats["sent"] == 0
        del bus._sendto
        assert link.send(cia402.COB_SYNC, b"") and link.counters.tx == 1
        rec.close()
        lines = (tmp_path / "x.log").read_text().splitlines()
        assert [ln.split()[2] for ln in lines] == ["080#"]


def test_send_path_records_and_counts(tmp_path):
    from stewart_hil.bus.trace import Recorder

    ch = f"test-bus-pdo-{next(_ch)}"
    with can.Bus(interface="virtual", channel=ch) as bus, \
            can.Bus(interface="virtual", channel=ch) as peer:
        rec = Recorder(tmp_path / "x", "log", ch, flush_s=0)
        link = CanLink(bus, rec)
        assert link.send(cia402.COB_SYNC, b"")
        link.network.send_message(0x601, b"\x40\x00\x10\x00\x00\x00\x00\x00")
        assert peer.recv(1.0).arbitration_id == 0x080
        assert peer.recv(1.0).arbitration_id == 0x601
        rec.close()
        lines = (tmp_path / "x.log").read_text().splitlines()
        assert [ln.split()[2] for ln in lines] == ["080#", "601#4000100000000000"]
        assert link.counters.tx == 2
