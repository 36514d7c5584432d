"""The rig over python-can's virtual bus, driven by a tiny master made of raw frames: PDO remapping
over SDO, the cyclic exchange with its one-period delay, watchdog faults, malformed frames, the
rig process entry points. The plant is the deterministic SpringPlant (drives/rig/fake_plant.py)
except where the default plant itself is the subject."""

from __future__ import annotations

import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

from drives.rig import Rig, SpringPlant, run_rig
from stewart_hil import cia402
from stewart_hil.cia402 import State
from stewart_hil.config import load_config
from stewart_hil.units import Scaling

PERIOD_157 = (157, -5)
# (comm, map, cob base, transmission, entries)
LAYOUT = [
    (0x1400, 0x1600, 0x200, 1, [0x60710010]),
    (0x1401, 0x1601, 0x300, 255, [0x60400010]),
    (0x1800, 0x1A00, 0x180, 1, [0x60640020, 0x60770010]),
    (0x1801, 0x1A01, 0x280, 255, [0x60410010]),
]


class SdoError(Exception):
    def __init__(self, code: int) -> None:
        self.code = code
        super().__init__(f"abort 0x{code:08X}")


class RawMaster:
    """A CANopen master in a few raw frames (the real one lives in stewart_hil.bus)."""

    def __init__(self, bus: can.BusABC, node_ids: list[int]) -> None:
        self.bus = bus
        self.nodes = node_ids
        self.other: list[can.Message] = []
        self.statusword: dict[int, int] = {}

    def send(self, cob: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=cob, data=data, is_extended_id=False))

    def recv(self, timeout: float = 2.0) -> can.Message:
        msg = self.bus.recv(timeout)
        if msg is None:
            raise TimeoutError("no frame")
        if 0x280 < msg.arbitration_id < 0x300:          # TPDO2: statusword events
            self.statusword[msg.arbitration_id - 0x280] = struct.unpack("<H", msg.data)[0]
        return msg

    def wait_for(self, pred, timeout: float = 2.0) -> can.Message:
        deadline = time.monotonic() + timeout
        while True:
            msg = self.recv(max(0.0, deadline - time.monotonic()))
            if pred(msg):
                return msg
            self.other.append(msg)

    def sdo(self, node: int, frame: bytes, timeout: float = 2.0) -> bytes:
        self.send(0x600 + node, frame)
        return bytes(self.wait_for(lambda m: m.arbitration_id == 0x580 + node, timeout).data)

    def write(self, node: int, index: int, sub: int, value: int, size: int) -> None:
        data = int(value).to_bytes(size, "little", signed=value < 0).ljust(4, b"\0")
        resp = self.sdo(node, struct.pack("<BHB", 0x23 | (4 - size) << 2, index, sub) + data)
        if resp[0] == 0x80:
            raise SdoError(struct.unpack_from("<I", resp, 4)[0])
        assert resp[0] == 0x60

    def read(self, node: int, index: int, sub: int = 0, timeout: float = 2.0) -> int:
        resp = self.sdo(node, struct.pack("<BHB", 0x40, index, sub) + bytes(4), timeout)
        if resp[0] == 0x80:
            raise SdoError(struct.unpack_from("<I", resp, 4)[0])
        return struct.unpack_from("<I", resp, 4)[0]

    def configure(self, node: int, period=PERIOD_157) -> None:
        for comm, mp, base, trans, entries in LAYOUT:
            cob = base + node
            self.write(node, comm, 1, cob | cia402.PDO_COB_INVALID, 4)
            self.write(node, mp, 0, 0, 1)
            for k, e in enumerate(entries, start=1):
                self.write(node, mp, k, e, 4)
            self.write(node, mp, 0, len(entries), 1)
            self.write(node, comm, 2, trans, 1)
            self.write(node, comm, 1, cob, 4)
        self.write(node, 0x60C2, 2, period[1], 1)
        self.write(node, 0x60C2, 1, period[0], 1)
        self.write(node, 0x6060, 0, 10, 1)

    def nmt(self, cs: int, node: int = 0) -> None:
        self.send(0x000, bytes((cs, node)))

    def controlword(self, node: int, cw: int, state: State) -> None:
        self.send(0x300 + node, struct.pack("<H", cw))
        self.wait_for(lambda m: m.arbitration_id == 0x280 + node
                      and cia402.decode_state(struct.unpack("<H", m.data)[0]) is state)

    def enable(self) -> None:
        for n in self.nodes:
            for cw, st in ((0x06, State.READY_TO_SWITCH_ON), (0x07, State.SWITCHED_ON),
                           (0x0F, State.OPERATION_ENABLED)):
                self.controlword(n, cw, st)

    def cycle(self, torques: dict[int, int]) -> dict[int, tuple[int, int]]:
        """SYNC, the synchronous TPDOs of every node, then the torques for the next SYNC."""
        self.last_sync_sent = time.monotonic()     # no later than the drives see the SYNC
        self.send(0x080, b"")
        got: dict[int, tuple[int, int]] = {}
        while len(got) < len(self.nodes):
            m = self.wait_for(lambda m: 0x180 < m.arbitration_id < 0x200)
            got[m.arbitration_id - 0x180] = struct.unpack("<ih", m.data)
        for n in self.nodes:
            self.send(0x200 + n, struct.pack("<h", torques.get(n, 0)))
        return got


@pytest.fixture(autouse=True)
def no_leaked_rig_threads():
    yield
    alive = [t.name for t in threading.enumerate() if t.name == "stewart-hil-rig"]
    assert not alive, f"rig threads left running: {alive}"


@pytest.fixture
def buses(request):
    ch = f"rig-{request.node.name}"
    m = can.Bus(interface="virtual", channel=ch)
    r = can.Bus(interface="virtual", channel=ch)
    yield m, r
    m.shutdown()
    r.shutdown()


def _bring_up(master: RawMaster, rig: Rig) -> None:
    ups = set()
    while len(ups) < len(rig.node_ids):
        m = master.wait_for(lambda m: 0x700 < m.arbitration_id < 0x780 and m.data == b"\x00")
        ups.add(m.arbitration_id - 0x700)
    assert ups == set(rig.node_ids)
    for n in rig.node_ids:
        master.configure(n)
    master.nmt(cia402.NMT_START)
    master.enable()


def test_remap_then_cyclic_exchange_with_one_period_delay(cfg, buses) -> None:
    mbus, rbus = buses
    plant = SpringPlant(6, rest_m=[0.78, 0.79, 0.80, 0.81, 0.82, 0.83])
    sc = Scaling.from_config(cfg)
    with Rig(cfg, rbus, plant=plant, lockstep=True) as rig:
        master = RawMaster(mbus, rig.node_ids)
        _bring_up(master, rig)
        assert all(d.period_s == pytest.approx(0.00157) for d in rig.drives)
        assert all(cia402.decode_state(master.statusword[n]) is State.OPERATION_ENABLED
                   for n in rig.node_ids)
        nm_per_pm = float(sc.permille_to_torque(1))
        sent: list[dict[int, int]] = []
        for k in range(40):
            cmd = {n: int(50 * np.sin(0.3 * k + n)) * (n % 3 + 1) for n in rig.node_ids}
            # the encoder: the plant as the SYNC finds it (between two SYNCs the rig is idle:
            # it advanced the plant right after the previous SYNC's TPDOs)
            want = sc.length_to_counts(plant.leg_lengths()).tolist()
            advances = plant.advances
            got = master.cycle(cmd)
            assert [got[n][0] for n in rig.node_ids] == want, f"cycle {k}: positions"
            deadline = time.monotonic() + 2.0      # the plant advances after the TPDOs went out
            while (plant.advances < advances + 1 or rig.cycles < k + 1) \
                    and time.monotonic() < deadline:
                time.sleep(0.0005)
            assert plant.advances == advances + 1        # one period per SYNC, after the TPDOs
            if k >= 1:
                # the plant's torque over the period this SYNC began: what the master sent in
                # the previous cycle (latched, activated at this SYNC)
                np.testing.assert_allclose(plant.last_torque,
                                           [sent[k - 1][n] * nm_per_pm for n in rig.node_ids])
            if k >= 2:
                # torque actual: what the master sent two SYNCs earlier (activated at the next
                # SYNC, applied over the following period, reported at the SYNC ending it)
                assert {n: got[n][1] for n in rig.node_ids} == sent[k - 2], f"cycle {k}"
            sent.append(cmd)
        assert rig.cycles == 40
        assert plant.advances == 40
        assert plant.t == pytest.approx(40 * 0.00157)
        c = rig.counters()
        assert c["unknown_frames"] == 0 and c["errors"] == 0 and c["bad_frames"] == 0
        assert c["drive_bad_length_frames"] == 0


def test_single_cylinder_rig_runs_one_node(cfg, buses) -> None:
    mbus, rbus = buses
    plant = SpringPlant(1)
    with Rig(cfg, rbus, single_cylinder=True, plant=plant, lockstep=True) as rig:
        assert rig.node_ids == [cfg["can"]["node_ids"][0]]
        master = RawMaster(mbus, rig.node_ids)
        _bring_up(master, rig)
        for _ in range(5):
            got = master.cycle({rig.node_ids[0]: 300})
        assert set(got) == set(rig.node_ids)
        assert got[rig.node_ids[0]][1] == 300
        deadline = time.monotonic() + 2.0          # the plant advances after the TPDOs
        while rig.cycles < 5 and time.monotonic() < deadline:
            time.sleep(0.0005)
        assert plant.last_torque[0] > 0
        with pytest.raises(TimeoutError):                       # node 2 does not exist
            master.read(2, 0x1000, timeout=0.3)


def test_malformed_and_unknown_frames_are_counted(cfg, buses) -> None:
    mbus, rbus = buses
    with Rig(cfg, rbus, plant=SpringPlant(6), lockstep=True) as rig:
        master = RawMaster(mbus, rig.node_ids)
        master.wait_for(lambda m: m.arbitration_id == 0x706)
        master.send(0x123, b"\x01\x02")                          # nobody's
        mbus.send(can.Message(arbitration_id=0x601, data=bytes(8), is_extended_id=True))
        mbus.send(can.Message(arbitration_id=0x181, is_remote_frame=True, is_extended_id=False))
        master.send(0x080, b"\x01\x02")                          # SYNC of 2 bytes
        master.send(0x000, b"\x01")                              # NMT of 1 byte
        master.send(0x601, b"\x40\x00\x10")                      # SDO of 3 bytes
        assert master.read(1, 0x1000) == 0x00020192              # still serving
        c = rig.counters()
        assert c["unknown_frames"] == 3
        assert c["bad_frames"] == 1
        assert c["drive_bad_length_frames"] == 6 + 1             # NMT reaches all six
        assert c["errors"] == 0 and rig.cycles == 0


def test_lost_sync_faults_every_drive_with_emcy_real_time(cfg, buses) -> None:
    mbus, rbus = buses
    with Rig(cfg, rbus, plant=SpringPlant(6), lockstep=False) as rig:
        master = RawMaster(mbus, rig.node_ids)
        _bring_up(master, rig)
        for _ in range(20):
            master.cycle({})
        last_sync = master.last_sync_sent
        emcy: dict[int, tuple[int, float]] = {}
        # a loaded machine can leave more than the timeout between two of the cycles above:
        # a drive that faulted then has sent its EMCY already (SYNC timeout too, then)
        for m in master.other:
            if 0x080 < m.arbitration_id < 0x100:
                emcy[m.arbitration_id - 0x80] = (struct.unpack_from("<H", m.data)[0], math.inf)
        while len(emcy) < 6:
            m = master.wait_for(lambda m: 0x080 < m.arbitration_id < 0x100, timeout=5.0)
            emcy[m.arbitration_id - 0x80] = (struct.unpack_from("<H", m.data)[0],
                                             time.monotonic() - last_sync)
        timeout = rig.drives[0].sync_timeout_s()
        assert timeout == pytest.approx(cfg["drive"]["sync_timeout_periods"] * 0.00157)
        for n, (code, after) in emcy.items():
            assert code == cia402.EMCY_SYNC_TIMEOUT, f"node {n}"
            # never early; the upper bound only says "it came" (no timing assertion)
            assert after >= timeout * 0.999, f"node {n} faulted after {after * 1e3:.1f} ms"
        for d in rig.drives:
            assert d.state is State.FAULT and d.torque_nm == 0.0


def test_lost_sync_in_lockstep_uses_the_wall_clock_timeout(buses) -> None:
    mbus, rbus = buses
    cfg = load_config(sets=["drive.lockstep_timeout_s=0.3"])
    with Rig(cfg, rbus, plant=SpringPlant(6), lockstep=True) as rig:
        master = RawMaster(mbus, rig.node_ids)
        _bring_up(master, rig)
        for _ in range(5):
            master.cycle({})
        last_sync = master.last_sync_sent
        m = master.wait_for(lambda m: 0x080 < m.arbitration_id < 0x100, timeout=5.0)
        after = time.monotonic() - last_sync
        assert struct.unpack_from("<H", m.data)[0] == cia402.EMCY_SYNC_TIMEOUT
        assert after >= 0.3 * 0.999
        assert rig.drives[0].sync_timeout_s() == 0.3


def test_inject_fault_and_heartbeat_over_the_bus(cfg, buses) -> None:
    mbus, rbus = buses
    with Rig(cfg, rbus, plant=SpringPlant(6), lockstep=True) as rig:
        master = RawMaster(mbus, rig.node_ids)
        _bring_up(master, rig)
        master.write(2, 0x1017, 0, 20, 2)
        hb = [master.wait_for(lambda m: m.arbitration_id == 0x702) for _ in range(3)]
        assert all(bytes(m.data) == bytes((cia402.HB_OPERATIONAL,)) for m in hb)
        rig.inject_fault(4, 0x7500)
        m = master.wait_for(lambda m: m.arbitration_id == 0x84)
        assert struct.unpack("<HBBi", m.data)[:2] == (0x7500, 0x01)
        master.wait_for(lambda m: m.arbitration_id == 0x284)
        assert cia402.decode_state(master.statusword[4]) is State.FAULT
        assert master.read(4, 0x603F) & 0xFFFF == 0x7500


def test_run_rig_serves_until_stopped(cfg) -> None:
    ch = "run-rig-test"
    stop = threading.Event()
    ready = threading.Event()
    result: list[int] = []
    with can.Bus(interface="virtual", channel=ch) as mbus:
        t = threading.Thread(target=lambda: result.append(run_rig(
            cfg, "virtual", ch, stop=stop, ready=lambda rig: ready.set(),
            plant=SpringPlant(6))))
        t.start()
        try:
            assert ready.wait(10.0)
            master = RawMaster(mbus, [1, 2, 3, 4, 5, 6])
            assert master.read(6, 0x1000) == 0x00020192
        finally:
            stop.set()
            t.join(10.0)
    assert result == [0]


@pytest.mark.parametrize("single", [False, True], ids=["platform", "single_cylinder"])
def test_default_plant_is_the_real_one(cfg, buses, single) -> None:
    pytest.importorskip("mujoco")
    mbus, rbus = buses
    rig = Rig(cfg, rbus, single_cylinder=single)
    name = "SingleCylinderPlant" if single else "PlatformPlant"
    assert type(rig.plant).__name__ == name
    n = len(rig.drives)
    assert rig.plant.leg_lengths().shape == (n,)
    t0 = rig.plant.t
    sc = Scaling.from_config(cfg)
    rig.boot()
    at_boot = int(sc.length_to_counts(rig.plant.leg_lengths()[0]))
    assert rig.drives[0].position_actual == at_boot      # 0x6064 reads the encoder at once
    rig.sync()
    assert rig.plant.t == pytest.approx(t0 + rig.drives[0].period_s)
    # the SYNC latched the encoder before the plant advanced the period
    assert rig.drives[0].position_actual == at_boot


def test_rig_process_main_stops_on_sigterm(tmp_path: Path) -> None:
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p = subprocess.Popen([sys.executable, "-m", "drives.rig", "--interface", "virtual",
                          "--channel", "main-test", "--lockstep"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = p.stdout.readline()
        assert line.startswith("stewart-hil rig: 6 drive(s), nodes 1,2,3,4,5,6, on virtual"), line
        assert "lockstep watchdog" in line
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 0, err
    assert "stopped after 0 SYNC cycles" in out


def test_rig_process_reports_config_errors_in_one_line() -> None:
    p = subprocess.run([sys.executable, "-m", "drives.rig", "--interface", "virtual",
                        "--set", "drive.profile=nope"], capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "drive.profile" in lines[0], p.stderr


class _JumpingClock:
    """monotonic() plus an offset the plant can bump: the rig 'sees' itself frozen for a while."""

    def __init__(self) -> None:
        self.offset = 0.0

    def __call__(self) -> float:
        return time.monotonic() + self.offset


class _FreezingPlant(SpringPlant):
    def __init__(self, clock: _JumpingClock) -> None:
        super().__init__(6)
        self.clock = clock
        self.freeze_at: int | None = None

    def advance(self, motor_torque_nm, dt):
        super().advance(motor_torque_nm, dt)
        if self.advances == self.freeze_at:
            self.clock.offset += 1.0          # one second passes while the rig "stands still"


def _heartbeats(bus: can.BusABC, stop: threading.Event, period: float = 0.02) -> None:
    msg = can.Message(arbitration_id=0x700 + 127, data=b"\x05", is_extended_id=False)
    while not stop.wait(period):
        bus.send(msg)


@pytest.mark.parametrize("stall", [False, True], ids=["master_silent", "rig_stalled"])
def test_heartbeat_consumer_blames_the_master_not_a_rig_stall(cfg, buses, stall) -> None:
    """A master that stops its heartbeat is caught (EMCY 0x8130); a stall of the rig's own
    thread (its clock jumps 1 s inside one frame, the master's heartbeats keep coming) is not
    blamed on the master."""
    mbus, rbus = buses
    clock = _JumpingClock()
    plant = _FreezingPlant(clock)
    with Rig(cfg, rbus, plant=plant, lockstep=True, clock=clock) as rig:
        master = RawMaster(mbus, rig.node_ids)
        master.wait_for(lambda m: m.arbitration_id == 0x706)
        stop = threading.Event()
        hb = threading.Thread(target=_heartbeats, args=(mbus, stop))
        hb.start()
        try:
            for n in rig.node_ids:
                master.write(n, 0x1016, 1, 127 << 16 | 600, 4)   # < the 1 s jump
            deadline = time.monotonic() + 10.0
            while not all(d.master_heartbeat_seen for d in rig.drives):
                assert time.monotonic() < deadline, "no master heartbeat reached the drives"
                time.sleep(0.01)
            if stall:
                plant.freeze_at = 1
                master.send(0x080, b"")               # one SYNC: the plant "freezes" the rig
                time.sleep(0.6)
                assert all(d.state is State.SWITCH_ON_DISABLED for d in rig.drives)
                assert all(d.emcy_count == 0 for d in rig.drives)
            else:
                stop.set()
                m = master.wait_for(lambda m: 0x080 < m.arbitration_id < 0x100, timeout=5.0)
                assert struct.unpack_from("<H", m.data)[0] == cia402.EMCY_HEARTBEAT
        finally:
            stop.set()
            hb.join()


def test_a_configured_load_step_lands_at_its_rig_time() -> None:
    """rig.load_step: the extra mass goes onto the plant at the first SYNC at or after at_s of
    rig time (the rig's time moves on SYNC only: the same cycle in every run)."""
    c = load_config(sets=["rig.load_step.at_s=0.01", "rig.load_step.mass_kg=50"])
    with can.Bus(interface="inprocess", channel="rig-load-step") as bus:
        rig = Rig(c, bus)
        while rig.sim_time_s < 0.01:         # SYNCs that start before at_s: no load yet
            rig.sync()
            assert rig.plant.payload[0] == 0.0
        rig.sync()                            # the first SYNC at or after at_s
        assert rig.plant.payload[0] == 50.0 and rig.load_step_at is None
