"""Start-up refusals and bad input, through the command line: one line on stderr, exit status 2,
nothing enabled, no traceback. (Tests over the in-process virtual rig: `stewart-hil sim`; the
missing SocketCAN interface through `stewart-hil run`.)"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from can.interfaces import virtual

from stewart_hil.cli import main
from stewart_hil.config import load_config
from stewart_hil.errors import CommsError

FAST = ["--set", "run.move_to_start_s=0.5", "--set", "run.stop_ramp_s=0.2", "--no-live"]


@pytest.fixture(autouse=True)
def no_leaked_buses():
    before = set(virtual.channels)
    yield
    assert not set(virtual.channels) - before, "virtual buses left open"


def refused(capsys, argv, *needles):
    code = main(argv)
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert code == 2, err
    mine = [x for x in lines if x.startswith("stewart-hil ")]
    assert len(mine) == 1, err
    assert "Traceback" not in err
    for n in needles:
        assert n in mine[0], mine[0]
    return mine[0]


def test_missing_vcan_interface(capsys, tmp_path):
    if Path("/sys/class/net/vcan7").exists():
        pytest.skip("vcan7 exists here")
    line = refused(capsys, ["run", "--interface", "socketcan", "--channel", "vcan7", "--out",
                            str(tmp_path / "r"), "--no-live"],
                   "vcan7 does not exist",
                   "sudo ip link add dev vcan7 type vcan && sudo ip link set vcan7 up")
    assert not (tmp_path / "r").exists()          # refused before the run directory


def test_node_that_does_not_answer(capsys, tmp_path):
    refused(capsys, ["sim", "--out", str(tmp_path / "r"), "--faults", "silent:node=4,dir=rx",
                     "--set", "can.boot_timeout_s=0.3", *FAST], "node 4", "boot_timeout_s")


def test_wrong_identity(capsys, tmp_path):
    refused(capsys, ["sim", "--out", str(tmp_path / "r"), "--set",
                     "can.identity.product_code=0x12345678", *FAST],
            "node 1", "product code", "0x12345678")


def test_bus_load_over_budget(capsys, tmp_path):
    refused(capsys, ["sim", "--out", str(tmp_path / "r"), "--set", "can.bitrate=500000",
                     *FAST], "budget")


def test_unsafe_trajectory(capsys, tmp_path):
    t = tmp_path / "big.yaml"
    t.write_text("trajectory:\n  sines:\n    - {dof: heave, amplitude: 160.0, "
                 "frequency_hz: 0.05}\n")             # legs beyond leg_max_m: workspace
    refused(capsys, ["sim", "--trajectory", str(t), "--out", str(tmp_path / "r"), *FAST],
            "big.yaml", "leg", "beyond")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("text, needle", [
    ("trajectory:\n  sines:\n    - {dof: roll, amplitude: .nan, frequency_hz: 0.3}\n",
     "amplitude"),
    ("trajectory:\n  sines:\n    - {dof: roll, amplitude: 3, frequency_hz: .inf}\n",
     "frequency_hz"),
    ("trajectory:\n  sines: [[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[[]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]]\n",
     ""),
    ("trajectory: {sines: [{dof: roll, amplitude: 1e999, frequency_hz: 0.3}]}\n", "amplitude"),
    ("trajectory:\n  sines:\n    - {dof: spin, amplitude: 3, frequency_hz: 0.3}\n", "dof"),
    ("\x00\xff not yaml: [", ""),
])
def test_bad_trajectory_files(capsys, tmp_path, text, needle):
    t = tmp_path / "bad.yaml"
    t.write_bytes(text.encode("utf-8", "surrogateescape") if isinstance(text, str) else text)
    refused(capsys, ["sim", "--trajectory", str(t), "--out", str(tmp_path / "r"), *FAST],
            "bad.yaml", needle)


@pytest.mark.parametrize("text, needle", [
    ("rig: {mass_kg: .nan}\n", "mass_kg"),
    ("rig: {mass_kg: 1e400}\n", "mass_kg"),
    ("rig: {mass_kg: [1, 2]}\n", "mass_kg"),
    ("can: {stale_cycles: -1}\n", "stale_cycles"),
    ("can: {stale_cycles: 3.5}\n", "stale_cycles"),
    ("can: {no_such_key: 1}\n", "no_such_key"),
    ("a: &x [1]\nb: *x\n", ""),
    ("run:\n" + "  " * 1 + "x: " + "[" * 200 + "]" * 200 + "\n", ""),
    ("run: {period_s: 0.00157\n", ""),
])
def test_hostile_configuration_files(capsys, tmp_path, text, needle):
    f = tmp_path / "user.yaml"
    f.write_text(text)
    refused(capsys, ["sim", "--config", str(f), "--out", str(tmp_path / "r"), *FAST],
            "user.yaml", needle)


def test_malformed_eds_is_one_line(capsys, tmp_path):
    bad = tmp_path / "bad.eds"
    bad.write_bytes(b"[FileInfo]\nFileName=x\n[1000]\nParameterName=Device\nDataType=0x0007\n"
                    b"AccessType=ro\nDefaultValue=zz\n")
    refused(capsys, ["sim", "--out", str(tmp_path / "r"), "--set", f"drive.eds={bad}", *FAST],
            "drive.eds", "not a usable EDS")
    bad.write_bytes(b"garbage\x00\xff[[[")
    refused(capsys, ["sim", "--out", str(tmp_path / "r"), "--set", f"drive.eds={bad}", *FAST],
            "drive.eds", "not a usable EDS")


def test_bad_fault_spec_is_one_line(capsys, tmp_path):
    refused(capsys, ["sim", "--out", str(tmp_path / "r"), "--faults", "drpo:rate=1", *FAST],
            "--faults", "drpo")


def test_a_pdo_map_that_differs_from_the_config_is_refused_before_enabling(tmp_path):
    """The drive acknowledges the mapping write but maps something else (velocity actual
    instead of position actual in TPDO1): the read-back refuses before anything is enabled."""
    from stewart_hil import cia402
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.sim import simulate

    def wrong_map(rig):
        d = rig.drive(3)
        orig = d.write

        def write(index, sub, value):
            if index == 0x1A00 and sub == 1:
                value = cia402.pdo_mapping_entry(cia402.OD_VELOCITY_ACTUAL, 0, 32)
            orig(index, sub, value)
        d.write = write
        held["rig"] = rig

    held = {}
    cfg = load_config(None, ["run.lockstep=true"])
    opts = RunOptions(trajectory="roll", lockstep=True, out_dir=tmp_path / "r", plots=False,
                      handle_signals=False)
    with pytest.raises(CommsError, match=r"node 3: TPDO1 mapping entry 1 reads 0x606C0020, "
                                         r"can.pdo expects 0x60640020"):
        simulate(cfg, opts, echo=lambda line: None, rig_hook=wrong_map)
    assert all(d.state is not cia402.State.OPERATION_ENABLED for d in held["rig"].drives)
    assert not (tmp_path / "r" / "run.json").exists()


def test_a_refusal_after_the_run_started_still_writes_the_record(tmp_path):
    """A drive faults while the master walks the 402 machine (in-loop enabling, zero torque):
    refused (CommsError, the CLI's exit status 2), the record written, nothing moved."""
    from stewart_hil.inject import wrap
    from stewart_hil.runtime.loop import RunOptions
    from stewart_hil.runtime.safety import rig_fault_hook
    from stewart_hil.runtime.sim import simulate

    ws = []

    def bus_wrap(bus, side):
        if side != "rig":
            return bus
        ws.append(wrap(bus, "emcy:node=2,at=5,code=0x5000,frame=0", close_inner=False))
        return ws[-1]

    cfg = load_config(None, ["run.lockstep=true"])
    opts = RunOptions(trajectory="roll", lockstep=True, out_dir=tmp_path / "r", plots=False,
                      handle_signals=False)
    try:
        with pytest.raises(CommsError, match="enabling the drives.*node 2"):
            simulate(cfg, opts, echo=lambda line: None, bus_wrap=bus_wrap,
                     rig_hook=lambda rig: ws[0].add_hook(rig_fault_hook(rig)))
    finally:
        for w in ws:
            w.shutdown()
    rj = json.loads((tmp_path / "r" / "run.json").read_text())
    assert rj["exit_code"] == 2
    assert rj["stop_reason"].startswith("refused: ")
    assert rj["safety"]["rows_lost"] == 0
    data = np.atleast_1d(np.genfromtxt(tmp_path / "r" / "run.csv", delimiter=",", names=True))
    assert np.all(data["u0"] == 0.0)                   # only zero torque was ever commanded
    assert np.all(data["phase"] == 5)                  # all of it while enabling
