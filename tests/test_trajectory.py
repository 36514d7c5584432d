"""Trajectories: files, smoothness, segments, the per-cycle table and the workspace check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.errors import ConfigError
from stewart_hil.model import Model, inverse_kinematics, joint_space_terms
from stewart_hil.trajectory import (
    DOFS,
    Hold,
    Sequence,
    Sine,
    SineMotion,
    WorkspaceError,
    WorkspaceLimits,
    check_workspace,
    envelope,
    hold,
    load_trajectory,
    move,
    prepare,
    stop_from,
    tabulate,
)

PAPER = {  # paper section 4.3: amplitude (deg or m), frequency (Hz)
    "roll": (7.0, 0.3), "pitch": (5.0, 0.4), "yaw": (6.0, 0.2),
    "surge": (0.05, 0.2), "sway": (0.05, 0.3), "heave": (0.04, 0.2),
}


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def model(cfg):
    return Model.from_config(cfg)


def write(tmp_path, text: str, name: str = "t.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


# ---------------------------------------------------------------------------------------------
# The paper's six files


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_trajectories_load_with_the_papers_values(cfg, name):
    m = load_trajectory(name, cfg)
    amp, f = PAPER[name]
    assert len(m.sines) == 1
    s = m.sines[0]
    assert DOFS[s.dof] == name
    expect = math.radians(amp) if name in ("roll", "pitch", "yaw") else amp
    assert s.amplitude == pytest.approx(expect, rel=1e-12)
    assert s.frequency_hz == f
    assert m.periods >= 2
    assert m.commanded_dofs == (DOFS.index(name),)
    assert m.source == f"config/trajectories/{name}.yaml"
    # the evaluated window is exactly `periods` whole periods after the ramp-in
    assert m.window_end_s - m.window_start_s == pytest.approx(m.periods / f)
    assert m.window_start_s == pytest.approx(m.hold_start_s + m.ramp_in_s)


@pytest.mark.parametrize("name", sorted(PAPER))
def test_paper_trajectories_fit_the_workspace_and_window_covers_two_periods(cfg, model, name):
    tab = prepare(name, cfg, model)
    T = cfg["run"]["period_s"]
    f = PAPER[name][1]
    n_win = int(tab.window.sum())
    assert abs(n_win * T - 2.0 / f) <= T + 1e-12
    # the window lies after the ramp-in: full amplitude inside it
    d = DOFS.index(name)
    amp = math.radians(PAPER[name][0]) if d >= 3 else PAPER[name][0]
    assert np.max(np.abs(tab.q_d[tab.window, d])) == pytest.approx(amp, rel=1e-3)
    assert tab.t[tab.window][0] >= load_trajectory(name, cfg).window_start_s - 1e-12
    # starts and ends at rest at home
    for arr in (tab.q_d, tab.q_d_dot, tab.q_d_ddot):
        assert np.allclose(arr[0], 0.0, atol=1e-12) and np.allclose(arr[-1], 0.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------
# Smoothness


@pytest.mark.parametrize("kind", ["quintic", "septic"])
def test_envelope_boundary_values(kind):
    e, de, dde = envelope(kind, np.array([0.0, 1.0]))
    assert np.allclose(e, [0.0, 1.0]) and np.allclose(de, 0.0) and np.allclose(dde, 0.0)
    s = np.linspace(0, 1, 2001)
    e, de, dde = envelope(kind, s)
    h = s[1] - s[0]
    assert np.allclose(np.gradient(e, h)[1:-1], de[1:-1], atol=1e-5)
    assert np.allclose(np.gradient(de, h)[1:-1], dde[1:-1], atol=1e-4)
    assert np.all(np.diff(e) >= 0)


def _two_sided_jump(motion, t_b: float, h: float = 1e-7) -> np.ndarray:
    a = motion.evaluate(np.array([t_b - h]))
    b = motion.evaluate(np.array([t_b + h]))
    return np.array([np.max(np.abs(b[i] - a[i])) for i in range(3)])


@pytest.mark.parametrize("kind", ["quintic", "septic"])
def test_no_step_in_position_velocity_acceleration_at_ramp_boundaries(kind):
    """With a phase that is not 0 or pi (the case where a raised cosine would step the
    acceleration) and two sinusoids on two DOFs."""
    m = SineMotion(sines=(Sine(3, math.radians(7.0), 0.3, phase_rad=1.0, offset=0.01),
                          Sine(2, 0.02, 0.7, phase_rad=-2.0)),
                   periods=2, ramp_in_s=1.5, ramp_out_s=0.8, hold_start_s=0.3, hold_end_s=0.4,
                   envelope_kind=kind)
    bounds = [m.hold_start_s, m.window_start_s, m.window_end_s, m.window_end_s + m.ramp_out_s]
    for t_b in bounds:
        jump = _two_sided_jump(m, t_b)
        # a continuous quantity moves by O(h) across the boundary (scales: q'' ~ 1, q''' ~ 10)
        assert jump[0] < 1e-6 and jump[1] < 1e-5 and jump[2] < 1e-4, (t_b, jump)
    # and the derivatives are the derivatives (finite differences over the whole timeline)
    t = np.linspace(0.0, m.duration, 40001)
    q, qd, qdd = m.evaluate(t)
    h = t[1] - t[0]
    assert np.max(np.abs(np.gradient(q, h, axis=0) - qd)[2:-2]) < 1e-5
    assert np.max(np.abs(np.gradient(qd, h, axis=0) - qdd)[2:-2]) < 1e-3
    # at rest at both ends, at the offset pose
    assert np.allclose(q[0], [0, 0, 0, 0.01, 0, 0]) and np.allclose(qd[[0, -1]], 0.0)
    assert np.allclose(qdd[[0, -1]], 0.0, atol=1e-12)


def test_the_boundary_check_detects_a_step():
    """The jump measure above is not blind: a motion with an acceleration step fails it."""

    class Stepped(Hold):
        def evaluate(self, t):
            q, qd, qdd = super().evaluate(t)
            qdd[np.asarray(t) > 1.0, 0] = 1.0
            return q, qd, qdd

    assert _two_sided_jump(Stepped(np.zeros(6), 2.0), 1.0)[2] >= 1.0


def test_move_and_stop_segments_meet_their_boundary_conditions():
    q0 = np.array([0.01, -0.02, -0.05, 0.1, -0.05, 0.02])
    q1 = np.zeros(6)
    mv = move(q0, q1, 2.0)
    q, qd, qdd = mv.evaluate(np.array([0.0, 2.0]))
    assert np.allclose(q[0], q0) and np.allclose(q[1], q1)
    assert np.allclose(qd, 0.0) and np.allclose(qdd, 0.0, atol=1e-12)
    t = np.linspace(0, 2.0, 20001)
    q, qd, qdd = mv.evaluate(t)
    assert np.allclose(np.gradient(q, t, axis=0)[1:-1], qd[1:-1], atol=1e-6)
    # monotone, no overshoot
    assert np.all(np.diff(q[:, 2]) >= -1e-15)
    v0 = np.array([0.0, 0.0, 0.05, 0.2, 0.0, 0.0])
    a0 = np.array([0.0, 0.0, -0.1, 0.0, 0.3, 0.0])
    st = stop_from(q1, v0, a0, 0.5)
    q, qd, qdd = st.evaluate(np.array([0.0, 0.5]))
    assert np.allclose(qd[0], v0) and np.allclose(qdd[0], a0)
    assert np.allclose(qd[1], 0.0) and np.allclose(qdd[1], 0.0, atol=1e-12)
    assert np.allclose(q[1], v0 * 0.25)


def test_sequence_joins_windows_and_refuses_gaps(cfg):
    motion = load_trajectory("roll", cfg)
    start = np.array([0.0, 0.0, -0.05, 0.0, 0.0, 0.0])
    seq = Sequence([move(start, motion.start_pose, 2.0), motion, hold(motion.end_pose, 0.5)])
    assert seq.duration == pytest.approx(2.0 + motion.duration + 0.5)
    t = np.array([1.0, 2.0 + motion.window_start_s + 0.1, 2.0 + motion.duration + 0.2])
    assert seq.window(t).tolist() == [False, True, False]
    q, _, _ = seq.evaluate(np.array([0.0, seq.duration]))
    assert np.allclose(q[0], start) and np.allclose(q[1], 0.0)
    with pytest.raises(ValueError, match="starts at"):
        Sequence([move(start, np.ones(6) * 0.01, 1.0), motion])


# ---------------------------------------------------------------------------------------------
# The table


def test_table_rows_are_the_nominal_model_on_the_desired_motion(cfg, model):
    motion = load_trajectory("pitch", cfg)
    T = cfg["run"]["period_s"]
    tab = tabulate(motion, model, T)
    assert len(tab) == math.ceil(motion.duration / T - 1e-9) + 1
    assert np.allclose(tab.t[1] - tab.t[0], T)
    rng = np.random.default_rng(4)
    for k in rng.integers(0, len(tab), 5):
        terms = joint_space_terms(model, tab.q_d[k], tab.q_d_dot[k])
        assert np.allclose(tab.M0[k], terms.M1) and np.allclose(tab.C0[k], terms.C1)
        assert np.allclose(tab.G0[k], terms.G1)
        assert np.allclose(tab.y_d[k], inverse_kinematics(model, tab.q_d[k]).lengths)
        ma = model.actuator_mass
        fl = (terms.M1 - np.diag(ma)) @ tab.y_d_ddot[k] + terms.C1 @ tab.y_d_dot[k] + terms.G1
        assert np.allclose(tab.F_L[k], fl)
    # y_d_dot and y_d_ddot are the derivatives of y_d
    fd = np.gradient(tab.y_d, T, axis=0)
    assert np.max(np.abs(fd - tab.y_d_dot)[1:-1]) < 1e-6
    fdd = np.gradient(tab.y_d_dot, T, axis=0)
    # (1e-3: the quintic envelope has a jerk step at the ramp ends, a kink for the difference)
    assert np.max(np.abs(fdd - tab.y_d_ddot)[1:-1]) < 1e-3
    assert tab.index(tab.t[10] + 0.2 * T) == 10 and tab.index(-1.0) == 0
    assert tab.index(1e9) == len(tab) - 1


# ---------------------------------------------------------------------------------------------
# Workspace check


def test_workspace_violation_is_one_line_with_time_leg_and_limit(cfg, tmp_path):
    p = write(tmp_path, "trajectory:\n  sines:\n    - {dof: heave, amplitude: 0.2, "
                        "frequency_hz: 0.2}\n")
    with pytest.raises(WorkspaceError) as ei:
        prepare(str(p), cfg)
    msg = str(ei.value)
    assert "\n" not in msg
    assert str(p) in msg and "t=" in msg and "leg " in msg and "limit" in msg
    assert "above the limit 0.9450 m (leg_max_m 0.95 - margin 0.005)" in msg
    err = ei.value
    # the reported time is the first sample where a leg leaves [leg_min + m, leg_max - m]
    tab = tabulate(load_trajectory(str(p), cfg), Model.from_config(cfg), cfg["run"]["period_s"])
    bad = (tab.y_d < 0.655) | (tab.y_d > 0.945)
    first = np.flatnonzero(bad.any(axis=1))[0]
    assert err.t == pytest.approx(tab.t[first]) and err.what == "length"
    assert err.leg == int(np.flatnonzero(bad[first])[0]) + 1
    assert f"t={tab.t[first]:.3f} s: leg {err.leg}: " in msg


def test_workspace_margin_is_a_setting(cfg, tmp_path):
    """heave 0.04 m keeps the legs within 0.7617-0.8384 m: a margin of 0.11 m passes, 0.115 m
    (floor 0.765 m) does not."""
    prepare("heave", load_config(sets=["control.workspace.leg_margin_m=0.11"]))
    strict = load_config(sets=["control.workspace.leg_margin_m=0.115"])
    with pytest.raises(WorkspaceError, match=r"below the limit 0\.7650 m"):
        prepare("heave", strict)
    low = write(tmp_path, "trajectory:\n  sines:\n    - {dof: heave, amplitude: 0.1, "
                          "frequency_hz: 0.2, offset: -0.1}\n")
    with pytest.raises(WorkspaceError, match=r"below the limit 0\.6550 m"):
        prepare(str(low), cfg)


def test_workspace_velocity_and_force_limits(cfg, tmp_path):
    fast = write(tmp_path, "trajectory:\n  sines:\n    - {dof: heave, amplitude: 0.02, "
                           "frequency_hz: 3.0}\n")
    with pytest.raises(WorkspaceError, match=r"velocity .* beyond the limit 0\.2500 m/s") as ei:
        prepare(str(fast), cfg)
    assert ei.value.what == "velocity"
    weak = load_config(sets=["control.workspace.force_fraction=0.04"])   # 139 N
    with pytest.raises(WorkspaceError, match=r"nominal force .* beyond the limit 138\.7 N"):
        prepare("roll", weak)


def test_workspace_limits_from_config(cfg):
    lim = WorkspaceLimits.from_config(cfg)
    assert lim.max_velocity_mps == pytest.approx(3000 / 60 * 0.005)
    assert lim.max_force_n == pytest.approx(2.76 * 2 * math.pi / 0.005)
    tab = tabulate(hold(np.zeros(6), 0.1), Model.from_config(cfg), 0.00157)
    check_workspace(tab, lim)


# ---------------------------------------------------------------------------------------------
# Validation of trajectory files


BAD = [
    ("amplitude: .nan", "trajectory.sines.0.amplitude", "finite"),
    ("amplitude: .inf", "trajectory.sines.0.amplitude", "finite"),
    ("amplitude: seven", "trajectory.sines.0.amplitude", "expected a number"),
    ("amplitude: -1.0", "trajectory.sines.0.amplitude", "out of range"),
    ("amplitude: 7.0, frequency: 0.3", "trajectory.sines.0.frequency", "unknown key"),
    ("amplitude: 7.0, phase_deg: .nan", "trajectory.sines.0.phase_deg", "finite"),
]


@pytest.mark.parametrize("fragment,key,why", BAD)
def test_bad_sine_refused_with_one_line_naming_file_and_key(cfg, tmp_path, fragment, key, why):
    freq = "" if "frequency" in fragment else ", frequency_hz: 0.3"
    p = write(tmp_path, f"trajectory:\n  sines:\n    - {{dof: roll, {fragment}{freq}}}\n")
    with pytest.raises(ConfigError) as ei:
        load_trajectory(str(p), cfg)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and key in msg and why in msg, msg


@pytest.mark.parametrize("text,key,why", [
    ("trajectory:\n  sines:\n    - {dof: rol, amplitude: 1.0, frequency_hz: 0.3}\n",
     "trajectory.sines.0.dof", "must be one of"),
    ("trajectory:\n  sines:\n    - {dof: roll, frequency_hz: 0.3}\n",
     "trajectory.sines.0.amplitude", "missing key"),
    ("trajectory:\n  periods: 1.5\n  sines: []\n", "trajectory.periods", "expected an integer"),
    ("trajectory:\n  periods: 0\n  sines: []\n", "trajectory.periods", "out of range"),
    ("trajectory:\n  ramp_in_s: .nan\n  sines: []\n", "trajectory.ramp_in_s", "finite"),
    ("trajectory:\n  envelope: cosine\n  sines: []\n", "trajectory.envelope", "must be one of"),
    ("trajectory:\n  sine: []\n", "trajectory.sine", "unknown key"),
    ("trajectory:\n  sines: {dof: roll}\n", "trajectory.sines", "expected a list"),
    ("motion:\n  sines: []\n", "trajectory", "missing key"),
    ("- 1\n- 2\n", "", "must hold a mapping"),
    ("trajectory: [1, 2\n", "", "invalid YAML"),
])
def test_bad_files_refused(cfg, tmp_path, text, key, why):
    p = write(tmp_path, text)
    with pytest.raises(ConfigError) as ei:
        load_trajectory(str(p), cfg)
    msg = str(ei.value)
    assert "\n" not in msg and str(p) in msg and why in msg and key in msg, msg


def test_defaults_come_from_control_trajectory_and_files_override_them(cfg, tmp_path):
    p = write(tmp_path, "trajectory:\n  ramp_in_s: 3.5\n  sines:\n"
                        "    - {dof: yaw, amplitude: 2.0, frequency_hz: 0.5, offset: -1.0}\n"
                        "    - {dof: yaw, amplitude: 1.0, frequency_hz: 1.0, phase_deg: 90}\n")
    m = load_trajectory(str(p), cfg)
    d = cfg["control"]["trajectory"]
    assert m.ramp_in_s == 3.5 and m.ramp_out_s == d["ramp_out_s"] and m.periods == d["periods"]
    assert m.base_period_s == pytest.approx(2.0)          # 1 / the lowest frequency
    assert m.sines[1].phase_rad == pytest.approx(math.pi / 2)
    assert m.start_pose[5] == pytest.approx(math.radians(-1.0))
    other = load_config(sets=["control.trajectory.periods=3"])
    assert load_trajectory(str(p), other).periods == 3


def test_unknown_name_lists_the_known_ones(cfg):
    with pytest.raises(ConfigError, match=r"no trajectory named 'rool'.*roll"):
        load_trajectory("rool", cfg)


def test_hold_only_trajectory(cfg, tmp_path):
    p = write(tmp_path, "trajectory:\n  hold_start_s: 1.0\n  hold_end_s: 0.0\n  sines: []\n")
    m = load_trajectory(str(p), cfg)
    assert m.duration == pytest.approx(1.0)
    assert not m.window(np.linspace(0, 1, 11)).any()


def test_the_same_motion_read_from_another_file_reuses_its_table(tmp_path):
    # a campaign worker reads each run's motion from a file of its own: the table (which depends
    # on the motion, the nominal model and the period only) is computed once per process
    from stewart_hil.config import load_config
    from stewart_hil.model import Model
    from stewart_hil.trajectory import load_trajectory, tabulate

    cfg = load_config()
    text = ("trajectory:\n  sines:\n    - {dof: roll, amplitude: 0.5, frequency_hz: 2.0}\n"
            "  periods: 1\n  ramp_in_s: 0.1\n  ramp_out_s: 0.1\n")
    paths = [tmp_path / "a" / "m.yaml", tmp_path / "b" / "m.yaml"]
    for p in paths:
        p.parent.mkdir()
        p.write_text(text)
    m1, m2 = (load_trajectory(str(p), cfg) for p in paths)
    assert m1.source != m2.source
    model = Model.from_config(cfg)
    t1 = tabulate(m1, model, cfg["run"]["period_s"])
    assert tabulate(m2, model, cfg["run"]["period_s"]) is t1
