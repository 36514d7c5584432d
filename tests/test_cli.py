"""The command line: one-line refusals with exit status 2, and the health check."""

import subprocess
import sys


def _cli(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "stewart_hil.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_rig_refuses_a_malformed_eds_in_one_line(tmp_path):
    bad = tmp_path / "bad.eds"
    bad.write_text("[FileInfo]\nFileName=x\n[garbage\n")
    r = _cli("rig", "--set", f"drive.eds={bad}")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "drive.eds" in lines[0] and "not a usable EDS" in lines[0]


def test_bad_config_value_is_one_line_exit_2():
    r = _cli("model-check", "--set", "platform.mass_kg=heavy")
    assert r.returncode == 2
    assert r.stderr.strip() == ("stewart-hil model-check: --set platform.mass_kg: "
                                "platform.mass_kg: expected a number, got a string 'heavy'")


def test_model_check_prints_home_pose_and_loads():
    r = _cli("model-check")
    assert r.returncode == 0, r.stderr
    assert "home height      0.7672 m" in r.stdout
    assert "42.6" in r.stdout


def test_rig_on_a_bus_that_cannot_open_is_one_line_exit_2():
    r = _cli("rig", "--interface", "udp_loopback", "--channel", "10.0.0.1:5>127.0.0.1:6")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("stewart-hil rig: cannot open CAN bus interface=udp_loopback "
                               "channel=10.0.0.1:5>127.0.0.1:6: ")
    assert "not a loopback address" in lines[0]
