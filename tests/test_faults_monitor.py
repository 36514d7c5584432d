"""The per-cycle safety checks (runtime.safety.SafetyMonitor), one table row per reaction, and the
start-up checks that need no bus (the CAN interface)."""

from __future__ import annotations

import numpy as np
import pytest

from stewart_hil import cia402
from stewart_hil.bus.hardware import BusEvent, Lifecycle, Measurement
from stewart_hil.errors import CommsError
from stewart_hil.runtime.safety import (
    FLAG_BAD_FRAME,
    FLAG_EVENT,
    FLAG_SAFE_STOP,
    FLAG_STALE,
    FLAG_TX_ERROR,
    STOP_KINDS,
    SafetyMonitor,
    check_interface,
    check_start_legs,
    exit_code_for_signal,
)

NODES = (1, 2, 3, 4, 5, 6)
ENABLED = cia402.statusword_for(cia402.State.OPERATION_ENABLED, cia402.SW_REMOTE)
Y = np.full(6, 0.80)


def meas(y=Y, ages=(0,) * 6, sw=(ENABLED,) * 6, events=()):
    ages = np.array(ages, dtype=np.int64)
    return Measurement(cycle=10, lengths_m=np.array(y, dtype=float),
                       velocities_mps=np.full(6, np.nan), torques_nm=np.full(6, np.nan),
                       forces_n=np.full(6, np.nan), statuswords=np.array(sw, dtype=np.int64),
                       age_cycles=ages, stale=ages > 3, events=tuple(events),
                       lifecycle=Lifecycle.ACTIVE)


@pytest.fixture()
def mon(cfg):
    m = SafetyMonitor(cfg, NODES, rate_margin=1.5, enabled=True,
                      not_sent_reason=lambda: "drive interface fault: x")
    m.arm(Y, tx_errors=0, bad_frames=0)
    return m


def check(mon, m=None, *, fk_ok=True, ctrl_fault=False, sent=True, tx=0, bad=0, y=None):
    m = m if m is not None else meas()
    y = m.lengths_m if y is None else y
    return mon.check(5, 9, 0.1, m, y, int(m.age_cycles.max()), fk_ok, "singular", ctrl_fault,
                     sent, tx, bad)


def test_a_healthy_cycle_is_no_stop_and_no_flag(mon):
    assert check(mon) is None
    assert mon.flags == 0


EMCY = BusEvent("emcy", 3, 2, 0x2310, 10, "node 3: EMCY 0x2310 (over-current), error register 0x03")


@pytest.mark.parametrize("case, kwargs, kind, legs", [
    ("EMCY", dict(m=meas(events=[EMCY])), "drive_emcy", [3]),
    ("statusword fault event", dict(m=meas(events=[BusEvent(
        "fault", 2, 1, 0x0208, 10, "node 2: statusword 0x0208 FAULT")])), "drive_fault", [2]),
    ("boot-up", dict(m=meas(events=[BusEvent("bootup", 5, 4, 0, 10, "node 5: boot-up")])),
     "drive_bootup", [5]),
    ("non-finite command", dict(m=meas(events=[BusEvent("command", 0, None, 0, 10, "nan")])),
     "command", []),
    ("TPDO older than stale_cycles", dict(m=meas(ages=(0, 0, 4, 0, 0, 0))), "stale", [3]),
    ("fault bit without event", dict(m=meas(sw=(ENABLED,) * 5 + (0x0208,))), "drive_fault", [6]),
    ("drive left operation enabled", dict(m=meas(sw=(ENABLED, 0x0250) + (ENABLED,) * 4)),
     "drive_not_enabled", [2]),
    ("quick stop active (statusword)", dict(m=meas(sw=(ENABLED,) * 3 + (0x0217,) + (ENABLED,) * 2)),
     "drive_not_enabled", [4]),
    ("implausible leg jump", dict(m=meas(y=[0.80, 0.80, 0.8012, 0.80, 0.80, 0.80])), "leg_rate",
     [3]),
    ("a jump below the soft limit: implausible first", dict(y=np.array([0.80] * 5 + [0.6499])),
     "leg_rate", [6]),
    ("leg never seen (NaN)", dict(m=meas(y=[0.8] * 5 + [np.nan])), "soft_limit", [6]),
    ("forward kinematics failed", dict(fk_ok=False), "fk", []),
    ("controller fault", dict(ctrl_fault=True), "controller", []),
    ("command not sent", dict(sent=False), "command", []),
])
def test_every_reaction(mon, case, kwargs, kind, legs):
    stop = check(mon, **kwargs)
    assert stop is not None, case
    assert stop.kind == kind, f"{case}: {stop.message}"
    assert stop.legs == legs, case
    assert kind in STOP_KINDS, case
    assert "\n" not in stop.message and stop.message, case
    assert mon.flags & FLAG_SAFE_STOP, case
    assert stop.line().startswith("SAFE STOP ("), case


def test_soft_limits_are_the_platform_leg_limits(cfg):
    g = cfg["platform"]["geometry"]
    mon = SafetyMonitor(cfg, NODES, rate_margin=1.5, enabled=True)
    y = np.full(6, 0.80)
    y[1] = g["leg_max_m"] + 1e-4
    mon.arm(y, 0, 0)                     # no jump: the leg was already there
    stop = check(mon, meas(y=y))
    assert stop is not None and stop.kind == "soft_limit" and stop.legs == [2]
    assert "leg_min_m/leg_max_m" in stop.message


def test_stale_within_the_tolerance_is_flagged_not_stopped(cfg, mon):
    limit = cfg["can"]["stale_cycles"]
    assert check(mon, meas(ages=(0, limit, 0, 0, 0, 0))) is None
    assert mon.flags == FLAG_STALE
    stop = check(mon, meas(ages=(0, limit + 1, 0, 0, 0, 0)))
    assert stop is not None and stop.kind == "stale" and stop.nodes == [2]


def test_emcy_no_error_is_information_not_a_stop(mon):
    ev = BusEvent("emcy", 1, 0, cia402.EMCY_NO_ERROR, 10, "node 1: EMCY 0x0000 (no error)")
    assert check(mon, meas(events=[ev])) is None
    assert mon.flags == FLAG_EVENT


def test_failing_sends_are_tolerated_up_to_stale_cycles(cfg, mon):
    limit = cfg["can"]["stale_cycles"]
    for k in range(1, limit + 1):
        assert check(mon, tx=k) is None, k
        assert mon.flags == FLAG_TX_ERROR
    stop = check(mon, tx=limit + 1)
    assert stop is not None and stop.kind == "can_send"
    assert check(mon, tx=limit + 1) is None     # a cycle without new errors resets the count


def test_bad_frames_are_flagged_only(mon):
    assert check(mon, bad=3) is None
    assert mon.flags == FLAG_BAD_FRAME
    assert check(mon, bad=3) is None and mon.flags == 0


def test_leg_rate_threshold_is_the_cylinder_speed_limit(cfg):
    period = cfg["run"]["period_s"]
    v_max = cfg["cylinder"]["motor"]["max_speed_rpm"] / 60 * cfg["cylinder"]["screw_lead_m"]
    mon = SafetyMonitor(cfg, NODES, rate_margin=1.5, enabled=True)
    step = 1.5 * v_max * period
    mon.arm(Y, 0, 0)
    y = Y.copy()
    y[0] += 0.99 * step
    assert check(mon, meas(y=y)) is None
    y2 = y.copy()
    y2[0] += 1.01 * step
    stop = check(mon, meas(y=y2))
    assert stop is not None and stop.kind == "leg_rate" and stop.legs == [1]


def test_after_a_stale_sample_the_rate_limit_covers_every_cycle_missed(cfg):
    period = cfg["run"]["period_s"]
    v_max = cfg["cylinder"]["motor"]["max_speed_rpm"] / 60 * cfg["cylinder"]["screw_lead_m"]
    step = 1.5 * v_max * period
    mon = SafetyMonitor(cfg, NODES, rate_margin=1.5, enabled=True)
    mon.arm(Y, 0, 0)
    y = Y.copy()
    assert check(mon, meas(y=y, ages=(0, 0, 1, 0, 0, 0))) is None     # leg 3 repeats its value
    assert check(mon, meas(y=y, ages=(0, 0, 2, 0, 0, 0))) is None
    y[2] += 2.9 * step                                                # 3 cycles of motion
    assert check(mon, meas(y=y)) is None
    # for can.stale_cycles cycles after a stale sample, one cycle more (a late frame counts in
    # the cycle it arrives: the samples after it may be shifted by one)
    y[2] += 1.9 * step
    assert check(mon, meas(y=y)) is None
    for _ in range(cfg["can"]["stale_cycles"] - 1):
        y[2] += 0.5 * step
        assert check(mon, meas(y=y)) is None
    y[2] += 1.1 * step                                                # then one cycle again
    stop = check(mon, meas(y=y))
    assert stop is not None and stop.kind == "leg_rate" and stop.legs == [3]
    assert "in 1 cycle " in stop.message


def test_dry_run_does_not_expect_enabled_drives(cfg):
    mon = SafetyMonitor(cfg, NODES, rate_margin=1.5, enabled=False)
    mon.arm(Y, 0, 0)
    disabled = cia402.statusword_for(cia402.State.SWITCH_ON_DISABLED)
    assert check(mon, meas(sw=(disabled,) * 6), sent=False) is None


def test_start_refuses_legs_outside_the_soft_limits(cfg):
    check_start_legs(cfg, np.full(6, 0.75))
    with pytest.raises(CommsError, match="leg 4 measures 0.6400 m before start"):
        check_start_legs(cfg, np.array([0.75, 0.75, 0.75, 0.64, 0.75, 0.75]))
    with pytest.raises(CommsError, match="leg 1 measures nan"):
        check_start_legs(cfg, np.array([np.nan] + [0.75] * 5))


def test_missing_vcan_says_how_to_create_it(cfg, tmp_path):
    c = cfg.with_overrides(["can.interface=socketcan", "can.channel=vcan0"])
    with pytest.raises(CommsError) as e:
        check_interface(c, sys_net=tmp_path)
    msg = str(e.value)
    assert "vcan0 does not exist" in msg
    assert "sudo ip link add dev vcan0 type vcan && sudo ip link set vcan0 up" in msg
    assert "\n" not in msg


def test_missing_can_and_down_interfaces(cfg, tmp_path):
    c = cfg.with_overrides(["can.interface=socketcan", "can.channel=can0"])
    with pytest.raises(CommsError, match="can0 does not exist.*adapter"):
        check_interface(c, sys_net=tmp_path)
    (tmp_path / "can0").mkdir()
    (tmp_path / "can0" / "flags").write_text("0x1002\n")       # IFF_UP clear
    with pytest.raises(CommsError, match="can0 is down; bring it up: sudo ip link set can0 up "
                                         "type can bitrate 1000000"):
        check_interface(c, sys_net=tmp_path)
    (tmp_path / "can0" / "flags").write_text("0x1003\n")
    check_interface(c, sys_net=tmp_path)
    check_interface(cfg, sys_net=tmp_path)      # virtual: nothing to check


@pytest.mark.parametrize("reason, code", [("signal SIGTERM", 143), ("signal SIGINT", 130),
                                          ("interrupted", 130), ("end of motion", None),
                                          (None, None), ("signal NOPE", None)])
def test_exit_codes_for_signals(reason, code):
    assert exit_code_for_signal(reason) == code
