"""Commissioning and the hot path of the master against minimal fake drives.

The fakes are canopen ``LocalNode`` s on the emulator's EDS (SDO server, NMT, heartbeat from
canopen), plus a CiA 402 machine on 0x6040 from the shared table and SYNC -> TPDO1 (position)
with the last RPDO1 torque latched, so the master side is tested without the rig. The full
master + rig run is in test_bus_rig.py.
"""

from __future__ import annotations

import itertools
import struct
import threading

import canopen
import numpy as np
import pytest

from conftest import assert_no_leaks
from canopen.sdo.exceptions import SdoAbortedError

from stewart_hil import cia402
from stewart_hil.bus import DriveInterface, Lifecycle
from stewart_hil.config import load_config
from stewart_hil.errors import CommsError, CommsTimeout, ConfigError

_channels = itertools.count()




@pytest.fixture(autouse=True)
def no_leaked_threads_or_buses():
    """Fail a test that leaves a master/rig thread or a virtual bus of its own behind."""
    yield
    assert_no_leaks("test-bus-")


def cfg_for(*sets: str):
    ch = f"test-bus-commission-{next(_channels)}"
    return load_config(sets=[f"can.channel={ch}", "can.sdo_timeout_s=0.2",
                             "can.boot_timeout_s=0.6", "can.log_flush_s=0", *sets])


class FakeDrives:
    """LocalNodes answering SDO from the emulator EDS; a bare CiA 402 machine; SYNC -> TPDO1."""

    def __init__(self, cfg, skip=(), vendor=None, refuse_period=False, base_counts=100_000):
        self.cfg = cfg
        self.net = canopen.Network()
        self.net.NOTIFIER_CYCLE = 0.02  # prompt disconnect
        self.net.connect(interface="virtual", channel=cfg["can"]["channel"])
        self.nodes: dict[int, canopen.LocalNode] = {}
        self.torque: dict[int, int] = {}
        self.received_torques: list[dict[int, int]] = []
        self.sync_count = 0
        self.lock = threading.Lock()
        eds = str(cfg.path("drive.eds"))
        for n in cfg["can"]["node_ids"]:
            if n in skip:
                continue
            node = canopen.LocalNode(n, eds)
            self.net.add_node(node)
            node.data_store.setdefault(0x6041, {})[0] = cia402.statusword_for(
                cia402.State.SWITCH_ON_DISABLED).to_bytes(2, "little")
            if vendor is not None:
                node.data_store.setdefault(0x1018, {})[1] = vendor.to_bytes(4, "little")
            node.add_write_callback(self._make_write_cb(node, refuse_period))
            self.nodes[n] = node
            self.torque[n] = 0
            self.net.subscribe(0x200 + n, self._on_rpdo)
        self.base_counts = base_counts
        self.net.subscribe(0x080, self._on_sync)
        for node in self.nodes.values():
            node.nmt.state = "PRE-OPERATIONAL"  # boot-up message (master not listening yet)

    def _make_write_cb(self, node, refuse_period):
        def cb(index, subindex, od, data):
            if index == 0x60C2 and subindex == 1 and refuse_period:
                exp = struct.unpack("<b", node.data_store.get(0x60C2, {}).get(2, b"\xfd"))[0]
                if abs(data[0] * 10.0 ** exp * 1e3 - round(data[0] * 10.0 ** exp * 1e3)) > 1e-9:
                    raise SdoAbortedError(cia402.SDO_VALUE_RANGE)
            if index == 0x6060:
                node.data_store.setdefault(0x6061, {})[0] = bytes(data)
            if index == 0x6040:
                cw = int.from_bytes(data, "little")
                prev = int.from_bytes(node.data_store.get(0x6040, {}).get(0, b"\0\0"), "little")
                sw = int.from_bytes(node.data_store[0x6041][0], "little")
                state = cia402.decode_state(sw)
                new = cia402.next_state(state, cia402.decode_command(cw, prev))
                node.data_store[0x6041][0] = cia402.statusword_for(new).to_bytes(2, "little")
        return cb

    def _on_rpdo(self, can_id, data, ts):
        with self.lock:
            self.torque[can_id - 0x200] = struct.unpack("<h", bytes(data))[0]

    def _on_sync(self, can_id, data, ts):
        with self.lock:
            self.sync_count += 1
            self.received_torques.append(dict(self.torque))
            for n, node in self.nodes.items():
                if node.nmt.state != "OPERATIONAL":
                    continue
                counts = self.base_counts + 1000 * n + self.torque[n]
                self.net.send_message(0x180 + n, struct.pack("<i", counts))

    def value(self, n, index, sub=0, fmt="<I"):
        return struct.unpack(fmt, self.nodes[n].get_data(index, sub))[0]

    def close(self):
        for node in self.nodes.values():
            node.nmt.stop_heartbeat()
        self.net.disconnect()


@pytest.fixture
def lines():
    return []


def test_full_commissioning_writes_the_configured_maps_and_runs_cycles(tmp_path, lines):
    cfg = cfg_for()
    drives = FakeDrives(cfg)
    try:
        hw = DriveInterface(cfg, log_path=tmp_path / "run", echo=lines.append)
        with hw:
            hw.configure()
            assert hw.state is Lifecycle.INACTIVE
            hw.activate()
            assert hw.state is Lifecycle.ACTIVE
            for n in cfg["can"]["node_ids"]:
                v = lambda *a: drives.value(n, *a)  # noqa: E731
                assert v(0x1400, 1) == 0x200 + n and v(0x1400, 2, "<B") == 1
                assert v(0x1600, 0, "<B") == 1 and v(0x1600, 1) == 0x60710010
                assert v(0x1401, 1) == 0x300 + n and v(0x1401, 2, "<B") == 255
                assert v(0x1601, 1) == 0x60400010
                assert v(0x1800, 1) == 0x180 + n and v(0x1A00, 1) == 0x60640020
                assert v(0x1A01, 1) == 0x60410010
                for other in (0x1402, 0x1403, 0x1802, 0x1803):  # pre-defined PDOs switched off
                    assert v(other, 1) & 0x80000000, hex(other)
                assert v(0x1017, 0, "<H") == 100
                assert v(0x1016, 1) == (127 << 16) | 500
                assert v(0x60C2, 1, "<B") == 157 and v(0x60C2, 2, "<b") == -5
                assert v(0x6060, 0, "<b") == 10
                assert cia402.decode_state(v(0x6041, 0, "<H")) is \
                    cia402.State.OPERATION_ENABLED
                assert drives.nodes[n].nmt.state == "OPERATIONAL"
            with hw.cyclic():
                forces = np.array([10.0, -20.0, 30.0, 0.0, 5.0, -5.0])
                ms = []
                for _ in range(5):
                    hw.sync()
                    assert hw.wait_tpdos(2.0)
                    m = hw.read()
                    ms.append(m)
                    hw.write(forces)
            per_mille = hw.scaling.force_to_permille(forces)
            # cycle 1 answers with zero torque, later cycles carry the command of the cycle before
            exp0 = hw.scaling.counts_to_length([100_000 + 1000 * n for n in range(1, 7)])
            np.testing.assert_allclose(ms[0].lengths_m, exp0)
            exp = hw.scaling.counts_to_length(
                [100_000 + 1000 * n + p for n, p in zip(range(1, 7), per_mille)])
            for m in ms[1:]:
                np.testing.assert_allclose(m.lengths_m, exp)
                assert (m.age_cycles == 0).all() and not m.any_stale
            assert np.isnan(ms[0].velocities_mps).all()  # not mapped
            assert drives.received_torques[-1] == dict(zip(range(1, 7), per_mille.tolist()))
        # close(): power stage off and NMT stopped
        for n in cfg["can"]["node_ids"]:
            assert cia402.decode_state(drives.value(n, 0x6041, 0, "<H")) is \
                cia402.State.READY_TO_SWITCH_ON
            assert drives.nodes[n].nmt.state == "STOPPED"
        assert hw.state is Lifecycle.UNCONFIGURED
        assert any("68.5 %" in line for line in lines)
        assert sum(line.startswith("node ") for line in lines) == 6
        assert hw.log_path is not None and hw.log_path.exists()
    finally:
        drives.close()


def test_silent_node_is_a_one_line_timeout_naming_it(tmp_path):
    cfg = cfg_for()
    drives = FakeDrives(cfg, skip=(4,))
    try:
        hw = DriveInterface(cfg, log_path=tmp_path / "run", echo=None)
        with pytest.raises(CommsTimeout) as ei:
            hw.configure()
        msg = str(ei.value)
        assert "\n" not in msg
        assert msg.startswith("node 4:") and "0x1000" in msg
        assert hw.state is Lifecycle.UNCONFIGURED
        assert hw.log_path.exists()  # the log was closed on the error path too
    finally:
        drives.close()


def test_identity_mismatch_names_the_node_and_object(tmp_path):
    cfg = cfg_for()
    drives = FakeDrives(cfg, vendor=0x0000006A)
    try:
        with DriveInterface(cfg, log_path=tmp_path / "run", echo=None) as hw:
            with pytest.raises(CommsError) as ei:
                hw.configure()
        msg = str(ei.value)
        assert msg.startswith("node 1:") and "0x1018:01" in msg and "0x0000006A" in msg
        assert "\n" not in msg
    finally:
        drives.close()


def test_refused_interpolation_period_is_one_clear_line(tmp_path):
    cfg = cfg_for("drive.profile=akd")
    drives = FakeDrives(cfg, refuse_period=True)
    try:
        with DriveInterface(cfg, log_path=tmp_path / "run", echo=None) as hw:
            with pytest.raises(CommsError) as ei:
                hw.configure()
        msg = str(ei.value)
        assert "\n" not in msg
        assert msg.startswith("node 1:") and "0x60C2:01" in msg and "0x06090030" in msg
        assert "whole milliseconds" in msg and "1.57 ms" in msg
    finally:
        drives.close()


def test_budget_refusal_happens_before_the_bus_is_touched(tmp_path):
    cfg = cfg_for("can.bitrate=500000")
    hw = DriveInterface(cfg, log_path=tmp_path / "run", echo=None)
    with pytest.raises(ConfigError) as ei:
        hw.configure()
    assert "budget_refuse" in str(ei.value) and "\n" not in str(ei.value)
    assert hw.link is None and hw.log_path is None


def test_stale_sdo_answers_are_dropped_not_taken_for_the_request(tmp_path):
    """A late answer to an earlier request (slow node, retried ping) must not be taken as the
    answer to the request in flight; canopen alone would (it does not even compare the index of
    a download acknowledgement)."""
    import can

    from stewart_hil.bus.commission import Commissioner, HeartbeatMonitor
    from stewart_hil.bus.link import CanLink
    from stewart_hil.bus.pdo import PdoLayout

    cfg = cfg_for()
    ch = cfg["can"]["channel"]
    with can.Bus(interface="virtual", channel=ch) as bus, \
            can.Bus(interface="virtual", channel=ch) as drive:
        link = CanLink(bus)
        layout = PdoLayout.from_config(cfg)
        com = Commissioner(link, cfg, layout, HeartbeatMonitor(layout.node_ids))
        stop = threading.Event()

        def answer():   # every request: first a stale answer for 0x1000:00, then the real one
            while not stop.is_set():
                req = drive.recv(0.05)
                if req is None or req.arbitration_id != 0x601:
                    continue
                idx, sub = req.data[1:3], req.data[3]
                stale = bytes([0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00])
                if req.data[0] & 0xE0 == 0x20:   # download request -> acknowledgement
                    real = bytes([0x60, *idx, sub, 0, 0, 0, 0])
                    stale = bytes([0x60, 0x00, 0x10, 0x00, 0, 0, 0, 0])
                else:
                    real = bytes([0x43, *idx, sub, 0x78, 0x56, 0x34, 0x12])
                for d in (stale, real):
                    drive.send(can.Message(arbitration_id=0x581, data=d, is_extended_id=False))

        t = threading.Thread(target=answer, name="fake-sdo-server")
        t.start()
        link.start_reader()
        try:
            assert com.read(1, 0x1018, 1, "u32", "vendor id") == 0x12345678
            com.write(1, 0x1017, 0, "u16", 100, "producer heartbeat time")
            assert com.stale_sdo_answers == 2
        finally:
            stop.set()
            t.join()
            link.close()
