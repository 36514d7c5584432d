"""The hardware path against the emulator's AKD profile (config/hardware/akd-emulator.yaml), in one
process over python-can's ``virtual`` interface with the in-process rig (drives.rig.Rig): the
`drives scan | check | configure` tools, the run's ``verify`` commissioning that refuses a drive
that does not hold the configuration, and a dry run (drives left disabled, torques recorded).

The same sequence as two processes over SocketCAN vcan0 is tests/vcan/test_drives_vcan.py.
"""

from __future__ import annotations

import csv
import itertools
from pathlib import Path

import can
import numpy as np
import pytest

from conftest import assert_no_leaks

from stewart_hil import cia402, cli
from stewart_hil.bus import tools
from stewart_hil.bus.budget import check_budget, compute_budget
from stewart_hil.bus.commission import Commissioner, HeartbeatMonitor
from stewart_hil.bus.pdo import PdoLayout
from stewart_hil.config import load_config
from stewart_hil.errors import CommsError, ConfigError

rig_mod = pytest.importorskip("drives.rig", reason="the rig (drives/rig) is not installed")
pytest.importorskip("mujoco", reason="the rig's plant needs the [rig] extra (mujoco)")

ROOT = Path(__file__).resolve().parents[1]
AKD = str(ROOT / "config" / "hardware" / "akd.yaml")
EMU = str(ROOT / "config" / "hardware" / "akd-emulator.yaml")
_ch = itertools.count()
NODES = (1, 2, 3, 4, 5, 6)


@pytest.fixture(autouse=True)
def no_leaked_threads_or_buses():
    """Fail a test that leaves a master/rig thread or a virtual bus of its own behind."""
    yield
    assert_no_leaks("test-bus-drives")


class Bench:
    """The emulator's six AKD-profile drives on a private virtual channel, and the CLI on it."""

    def __init__(self) -> None:
        self.channel = f"test-bus-drives-{next(_ch)}"
        # SDO timeouts generous for a loaded 2-core machine (nothing here is about timing)
        self.sets = [f"can.channel={self.channel}", "run.lockstep=true", "can.log_flush_s=0",
                     "can.sdo_timeout_s=2.0"]
        self.cfg = load_config(EMU, self.sets)
        self.bus = can.Bus(interface="virtual", channel=self.channel)
        self.rig = rig_mod.Rig(self.cfg, self.bus, lockstep=True).start()

    def args(self, *extra: str) -> list[str]:
        out = ["--config", EMU]
        for s in self.sets:
            out += ["--set", s]
        return out + list(extra)

    def cli(self, capsys, *argv: str) -> tuple[int, str, str]:
        capsys.readouterr()
        rc = cli.main([*argv, *self.args()])
        out, err = capsys.readouterr()
        return rc, out, err

    def sdo_write(self, node: int, writes: list[tuple[int, int, str, int]]) -> None:
        """Change objects of one drive by SDO, as another tool (or a person) would."""
        with tools.session(self.cfg) as link:
            layout = PdoLayout.from_config(self.cfg)
            com = Commissioner(link, self.cfg, layout, HeartbeatMonitor(layout.node_ids))
            link.start_reader()
            for index, sub, fmt, value in writes:
                com.write(node, index, sub, fmt, value, f"0x{index:04X}:{sub:02X}")

    def close(self) -> None:
        try:
            self.rig.stop()
        finally:
            self.bus.shutdown()


@pytest.fixture
def bench():
    b = Bench()
    try:
        yield b
    finally:
        b.close()


#: node 3's TPDO1 remapped to velocity actual instead of position actual (both 32 bits), by the
#: sequence CiA 301 demands: disable, clear the count, the entry, the count, enable
REMAP_TPDO1 = [(0x1800, 1, "u32", 0x80000183), (0x1A00, 0, "u8", 0),
               (0x1A00, 1, "u32", 0x606C0020), (0x1A00, 0, "u8", 1), (0x1800, 1, "u32", 0x183)]
REMAP_LINE = ("node 3: TPDO1 mapping entry 1 (0x1A00:01) is 0x606C0020, config expects "
              "0x60640020")


# -- the profiles ---------------------------------------------------------------------------------


def test_akd_profile_period_budget_and_identity():
    cfg = load_config(AKD)
    c = cfg["can"]
    assert (c["interface"], c["channel"], c["bitrate"]) == ("socketcan", "can0", 1_000_000)
    assert c["commissioning"] == "verify" and cfg["drive"]["profile"] == "akd"
    assert c["identity"]["vendor_id"] == 0x6A and c["identity"]["product_code"] == 0
    assert cfg["drive"]["profiles"]["akd"]["period_rule"] == "whole_ms"
    # SYNC + 6 x 2 B + 6 x 4 B = 1075 us: 54 % of 2 ms accepted, 107 % of 1 ms refused
    budget = compute_budget(cfg)
    assert budget.bits_per_cycle == 1075
    assert budget.fraction == pytest.approx(0.5375)
    assert check_budget(cfg, budget) is None
    fast = cfg.with_overrides(["run.period_s=0.001"])
    with pytest.raises(ConfigError, match="107.5 %"):
        check_budget(fast, compute_budget(fast))


def test_emulator_profile_is_the_akd_profile_with_the_emulators_identity():
    from drives.cia402.od import load_dictionary

    akd, emu = load_config(AKD), load_config(EMU)
    for key in ("drive.profile", "run.period_s", "can.pdo", "can.bitrate", "can.node_ids",
                "can.commissioning", "drive.heartbeat_producer_ms", "drive.heartbeat_consumer_ms",
                "cylinder.screw_lead_m", "cylinder.motor", "cylinder.encoder_counts_per_rev",
                "cylinder.length_at_zero_counts_m", "can.identity.device_type"):
        assert emu.get(key) == akd.get(key), key
    assert emu["can"]["interface"] == "virtual"
    # the expected identity is the emulator's own, as its EDS declares it: it says what it is
    od = load_dictionary(emu.path("drive.eds"), 1)
    assert emu["can"]["identity"]["vendor_id"] == od.entries[(0x1018, 1)].default != 0x6A
    assert emu["can"]["identity"]["product_code"] == od.entries[(0x1018, 2)].default
    assert "emulator" in od.entries[(0x1008, 0)].default


# -- scan -----------------------------------------------------------------------------------------


def test_scan_lists_the_six_nodes_with_identity(bench, capsys):
    result = tools.scan(bench.cfg, listen_s=0.05)
    assert [ns.node for ns in result.nodes] == list(NODES) and result.missing == []
    for ns in result.nodes:
        assert ns.seen == ["SDO answer"]            # heartbeats are off until configured
        assert ns.device_type == 0x00020192 and ns.error_register == 0
        assert ns.identity == [0x5348494C, 0x00414B44, 0x00010000, 0x53480000 + ns.node]
        assert ns.name == "stewart-hil AKD emulator" and ns.problems == []
    rc, out, _ = bench.cli(capsys, "drives", "scan", "--listen", "0.05")
    assert rc == 0
    assert out.count("stewart-hil AKD emulator") == 6 and "(!)" not in out
    assert "6 node(s) found (6 pinged)" in out
    # --probe-all pings 1..127: exactly the six answer
    rc, out, _ = bench.cli(capsys, "drives", "scan", "--listen", "0.05", "--probe-all")
    assert rc == 0 and "6 node(s) found (127 pinged)" in out
    # once configured, their heartbeats show the NMT state
    assert bench.cli(capsys, "drives", "configure")[0] == 0
    result = tools.scan(bench.cfg, listen_s=0.35)
    assert all(ns.seen == ["heartbeat", "SDO answer"] and ns.nmt == "pre-operational"
               for ns in result.nodes), [(ns.seen, ns.nmt) for ns in result.nodes]


def test_scan_reports_a_configured_node_that_is_absent(bench, capsys):
    capsys.readouterr()
    rc = cli.main(["drives", "scan", "--listen", "0.05", *bench.args(
        "--set", "can.node_ids=[1, 2, 3, 4, 5, 6, 9]")])
    out = capsys.readouterr().out
    assert rc == 1
    assert "node 9 (leg 7, can.node_ids) not found" in out


def test_scan_flags_an_identity_the_configuration_does_not_expect(bench, capsys):
    capsys.readouterr()
    rc = cli.main(["drives", "scan", "--listen", "0.05", *bench.args(
        "--set", "can.identity.vendor_id=0x6A")])
    out = capsys.readouterr().out
    assert rc == 0 and out.count("0x5348494C (!)") == 6 and "(!) = not the can.identity" in out


# -- check and configure --------------------------------------------------------------------------


def test_check_after_configure_reports_no_difference(bench, capsys):
    rc, out, _ = bench.cli(capsys, "drives", "check")
    assert rc == 1                                   # a fresh emulator holds its EDS defaults
    fresh = tools.check(bench.cfg).differences
    assert {d.node for d in fresh} == set(NODES)
    assert len(out.strip().splitlines()) == len(fresh) + 1
    rc, out, _ = bench.cli(capsys, "drives", "configure")
    assert rc == 0 and "configured 6 nodes, read back equal" in out
    rc, out, _ = bench.cli(capsys, "drives", "check")
    assert rc == 0
    n_obj = len(tools.expected_objects(bench.cfg, PdoLayout.from_config(bench.cfg), 1))
    assert out.strip() == f"no differences: {6 * n_obj} objects read on 6 nodes (1, 2, 3, 4, 5, 6)"
    # the drives were left pre-operational, power stages off
    for d in bench.rig.drives:
        assert d.nmt == cia402.HB_PRE_OPERATIONAL and d.state == cia402.State.SWITCH_ON_DISABLED


@pytest.mark.parametrize("node, writes, line", [
    (3, REMAP_TPDO1, REMAP_LINE),
    (5, [(0x60C2, 1, "u8", 1)],
     "node 5: interpolation period value (x 10^-3 s) (0x60C2:01) is 1, config expects 2"),
    (2, [(0x1017, 0, "u16", 250)],
     "node 2: producer heartbeat time [ms] (0x1017:00) is 250, config expects 100"),
], ids=["tpdo1-mapping", "period", "heartbeat"])
def test_check_finds_exactly_the_changed_object(bench, capsys, node, writes, line):
    assert bench.cli(capsys, "drives", "configure")[0] == 0
    bench.sdo_write(node, writes)
    result = tools.check(bench.cfg)
    assert [d.line() for d in result.differences] == [line]
    rc, out, _ = bench.cli(capsys, "drives", "check")
    assert rc == 1
    assert out.splitlines()[0] == line
    assert out.splitlines()[1].startswith(f"1 difference(s) on node(s) {node} ")


def test_verify_run_refuses_a_mismatch_and_configure_fixes_it(bench, capsys, tmp_path):
    run = ["run", "--dry-run", "--lockstep", "--cycles", "20", "--no-live", "--trajectory", "roll"]
    # a fresh emulator: every drive differs; one line, the first difference and a count
    n_fresh = len(tools.check(bench.cfg).differences)
    rc, _, err = bench.cli(capsys, *run, "--out", str(tmp_path / "a"))
    assert rc == 2
    assert err.strip() == (
        "stewart-hil run: node 1: RPDO1 transmission type (0x1400:02) is 255, config expects 1 "
        f"(and {n_fresh - 1} more differences); run `stewart-hil drives check` for the list, "
        "`drives configure` to write them")
    # configured, then one object changed behind the configuration's back
    assert bench.cli(capsys, "drives", "configure")[0] == 0
    bench.sdo_write(3, REMAP_TPDO1)
    rc, _, err = bench.cli(capsys, *run, "--out", str(tmp_path / "b"))
    assert rc == 2
    assert err.strip() == (f"stewart-hil run: {REMAP_LINE}; run `stewart-hil drives check` for "
                           f"the list, `drives configure` to write them")
    # refused before anything started: no drive operational, none enabled, nothing recorded
    for d in bench.rig.drives:
        assert d.nmt == cia402.HB_PRE_OPERATIONAL and d.state == cia402.State.SWITCH_ON_DISABLED
    assert not (tmp_path / "b" / "run.csv").exists()
    # configure fixes it; check agrees
    assert bench.cli(capsys, "drives", "configure")[0] == 0
    assert tools.check(bench.cfg).differences == []


def test_configure_store_reports_each_node_that_cannot_store(bench, capsys):
    # the emulator has no 0x1010: every node answers "no such object" (0x06020000)
    rc, out, _ = bench.cli(capsys, "drives", "configure", "--store")
    assert rc == 0
    lines = [ln for ln in out.splitlines() if "does not support storing parameters" in ln]
    assert [ln.split()[1] for ln in lines] == [str(n) for n in NODES]
    assert "0x1010:01: SDO abort 0x06020000" in lines[0]
    assert out.splitlines()[-1] == "configured 6 nodes, read back equal; not stored on every node"


def test_configure_refuses_a_drive_of_another_identity(bench, capsys):
    """The real profile's identity (Kollmorgen, 0x6A) against the emulator: refused, and nothing
    is written to the drive."""
    cfg = load_config(AKD, ["can.interface=virtual", f"can.channel={bench.channel}",
                            "can.sdo_timeout_s=2.0"])
    with pytest.raises(CommsError, match=r"node 1: identity 0x1018:01 \(vendor id\) is "
                                         r"0x5348494C, can\.identity\.vendor_id expects "
                                         r"0x0000006A"):
        tools.configure(cfg)
    d1 = bench.rig.drive(1)
    assert d1.read(0x1A00, 1) == 0x60410010 and d1.read(0x1017, 0) == 0   # EDS defaults


# -- the dry run ----------------------------------------------------------------------------------


def test_dry_run_against_the_emulator(tmp_path):
    """`stewart-hil run --dry-run --lockstep --cycles 300` with the rig in this process: the
    drives are configured first (the hardware path), the run verifies, the drives stay disabled,
    the law's forces are recorded (u0..u5), zero torque reaches the drives, the plant stays."""
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.sim import simulate

    cfg = load_config(EMU, ["run.lockstep=true", "can.log_flush_s=0", "can.sdo_timeout_s=2.0"])
    seen: dict[str, object] = {"states": set(), "torque": set(), "target": set()}

    def rig_hook(rig):
        seen["rig"] = rig
        c = rig.cfg["can"]
        with can.Bus(interface=c["interface"], channel=c["channel"]) as b:
            res = tools.configure(rig.cfg, bus=b)
        assert res.readback.differences == []
        seen["y0"] = rig.plant.leg_lengths().copy()

    def each_cycle(cycle):
        rig = seen["rig"]
        with rig.lock:
            seen["states"] |= {d.state for d in rig.drives}
            seen["torque"] |= {d.torque_nm for d in rig.drives}
            seen["target"] |= {d.target_torque for d in rig.drives}

    opts = RunOptions(trajectory="roll", controller="RJTSC", lockstep=True, dry_run=True,
                      max_cycles=300, out_dir=tmp_path / "run", plots=False,
                      handle_signals=False, fault_hook=each_cycle)
    lines: list[str] = []
    result = simulate(cfg, opts, echo=lines.append, rig_hook=rig_hook)
    assert result.exit_code == 0, lines
    assert sum("objects verified, NMT operational" in ln for ln in lines) == 6, lines
    s = result.summary
    assert s["dry_run"] is True and s["fault"] is False
    assert s["safety"]["drives_disabled"] is True
    assert set(s["safety"]["final_drive_states"].values()) == {"SWITCH_ON_DISABLED"}
    # the drives never left switch-on-disabled and never applied or received a torque
    assert seen["states"] == {cia402.State.SWITCH_ON_DISABLED}
    assert seen["torque"] == {0.0} and seen["target"] == {0}
    # the forces the law computed are in run.csv
    with open(result.out_dir / "run.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 300
    u = np.array([[float(r[f"u{i}"]) for i in range(6)] for r in rows])
    assert np.isfinite(u).all()
    assert np.abs(u).mean() > 10.0          # holding the platform against gravity: tens of N
    # the plant did not move (friction holds the unpowered legs)
    moved = np.abs(seen["rig"].plant.leg_lengths() - seen["y0"]).max()
    assert moved < 1e-6, moved
