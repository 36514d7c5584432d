"""The platform model: derivatives against finite differences, Lemma 1, FK round trips."""

import numpy as np
import pytest

from stewart_hil.model import (
    coriolis_matrix,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    jacobian_dot,
    joint_space_terms,
    leg_lengths,
    mass_matrix,
)
from stewart_hil.model.kinematics import FK_BAD_INPUT, FK_DIVERGED, FK_NOT_CONVERGED

from conftest import workspace_poses

H = 1e-6


def _rel(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def test_home_pose(model):
    ik = inverse_kinematics(model, np.zeros(6))
    np.testing.assert_allclose(ik.lengths, 0.80, atol=1e-12)
    assert model.home_height == pytest.approx(0.7672, abs=1e-4)


def test_workspace_poses_are_inside_leg_limits(model):
    lengths = leg_lengths(model, workspace_poses(200))
    assert lengths.min() > model.leg_min and lengths.max() < model.leg_max


def test_jacobian_matches_finite_differences(model):
    worst = 0.0
    for q in workspace_poses(200, seed=1):
        J = jacobian(model, q)
        Jfd = np.stack([(leg_lengths(model, q + H * e) - leg_lengths(model, q - H * e)) / (2 * H)
                        for e in np.eye(6)], axis=1)
        worst = max(worst, _rel(J, Jfd))
    assert worst <= 1e-8, worst


def test_jacobian_dot_matches_finite_differences(model):
    rng = np.random.default_rng(2)
    worst = 0.0
    for q in workspace_poses(200, seed=3):
        qd = rng.normal(size=6) * np.array([0.1, 0.1, 0.1, 0.5, 0.5, 0.5])
        Jd = jacobian_dot(model, q, qd)
        Jfd = (jacobian(model, q + H * qd) - jacobian(model, q - H * qd)) / (2 * H)
        worst = max(worst, _rel(Jd, Jfd))
    assert worst <= 1e-8, worst


def test_batch_equals_single(model):
    q = workspace_poses(20, seed=4)
    qd = np.random.default_rng(5).normal(size=(20, 6)) * 0.2
    batch = joint_space_terms(model, q, qd)
    for i in range(20):
        one = joint_space_terms(model, q[i], qd[i])
        for a, b in zip(one, batch):
            np.testing.assert_allclose(a, b[i], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("com", [(0.0, 0.0, 0.0), (0.01, -0.006, 0.012)])
def test_lemma1_skew_symmetry(model, com):
    m = model.with_(com=np.array(com))
    rng = np.random.default_rng(6)
    worst, worst1 = 0.0, 0.0
    for q in workspace_poses(50, seed=7):
        qd = rng.normal(size=6) * 0.3
        Md = (mass_matrix(m, q + H * qd) - mass_matrix(m, q - H * qd)) / (2 * H)
        S = Md - 2 * coriolis_matrix(m, q, qd)
        worst = max(worst, np.max(np.abs(S + S.T)) / np.max(np.abs(Md)))
        M1d = (joint_space_terms(m, q + H * qd, qd).M1 - joint_space_terms(m, q - H * qd, qd).M1)
        M1d /= 2 * H
        S1 = M1d - 2 * joint_space_terms(m, q, qd).C1
        worst1 = max(worst1, np.max(np.abs(S1 + S1.T)) / np.max(np.abs(M1d)))
        x = rng.normal(size=6)
        assert abs(x @ S1 @ x) <= 1e-7 * np.max(np.abs(M1d)) * (x @ x)
    assert worst <= 1e-7 and worst1 <= 1e-7, (worst, worst1)


def test_mass_matrices_positive_definite(model):
    for q in workspace_poses(50, seed=8):
        t = joint_space_terms(model, q, np.zeros(6))
        assert np.all(np.linalg.eigvalsh(mass_matrix(model, q)) > 0)
        assert np.all(np.linalg.eigvalsh(t.M1) > 0)
        np.testing.assert_allclose(t.M1, t.M1.T, atol=1e-9)


def test_joint_gravity_is_static_leg_load(model):
    # At home the legs carry the weight: sum of vertical components equals m g.
    t = joint_space_terms(model, np.zeros(6), np.zeros(6))
    ik = inverse_kinematics(model, np.zeros(6))
    assert np.sum(t.G1 * ik.units[:, 2]) == pytest.approx(model.mass * model.gravity, rel=1e-12)
    np.testing.assert_allclose(t.G1, 42.6, atol=0.1)  # design notes section 6


def test_fk_round_trip(model):
    worst = 0.0
    for q in workspace_poses(1000, seed=9):
        r = forward_kinematics(model, leg_lengths(model, q))
        assert r.ok, r
        worst = max(worst, np.max(np.abs(r.q - q)))
    assert worst <= 1e-9, worst


def test_fk_paper_check_on_noisy_lengths(model):
    # Paper 4.2: IK of the FK pose against measured lengths under 0.001 mm^2 (sum of squares).
    rng = np.random.default_rng(10)
    for q in workspace_poses(200, seed=11):
        measured = leg_lengths(model, q) + rng.normal(scale=5e-6, size=6)
        r = forward_kinematics(model, measured, q + 1e-3)
        assert r.ok
        sq_mm2 = np.sum(((leg_lengths(model, r.q) - measured) * 1e3) ** 2)
        assert sq_mm2 < 0.001


def test_fk_warm_start_converges_fast(model):
    q = workspace_poses(1, seed=12)[0]
    r = forward_kinematics(model, leg_lengths(model, q), q + 1e-5)
    assert r.ok and r.iterations <= 3


def test_fk_failure_is_explicit(model):
    r = forward_kinematics(model, np.array([0.8, 0.8, np.nan, 0.8, 0.8, 0.8]))
    assert not r.ok and r.code == FK_BAD_INPUT
    # Unreachable lengths: no pose exists; the solver must say so, not return a wrong pose.
    r = forward_kinematics(model, np.array([0.3, 2.0, 0.3, 2.0, 0.3, 2.0]), max_iter=30)
    assert not r.ok and r.code in (FK_NOT_CONVERGED, FK_DIVERGED)
    r = forward_kinematics(model, leg_lengths(model, workspace_poses(1)[0]), max_iter=1)
    assert not r.ok and r.code == FK_NOT_CONVERGED and r.residual > 0


def test_single_pose_fast_path_equals_batch(model):
    from stewart_hil.model import gravity_vector

    m = model.with_(com=np.array([0.01, -0.02, 0.03]))
    rng = np.random.default_rng(13)
    for q in workspace_poses(20, seed=14):
        qd = rng.normal(size=6) * 0.3
        np.testing.assert_allclose(jacobian(m, q), jacobian(m, q[None])[0], atol=1e-14)
        np.testing.assert_allclose(mass_matrix(m, q), mass_matrix(m, q[None])[0], atol=1e-13)
        np.testing.assert_allclose(coriolis_matrix(m, q, qd), coriolis_matrix(m, q[None], qd[None])[0],
                                   atol=1e-13)
        np.testing.assert_allclose(gravity_vector(m, q), gravity_vector(m, q[None])[0], atol=1e-12)


def _smooth_path(model, n=600, seed=3):
    """Leg lengths along a smooth motion with a 65 Hz ripple (the robust laws' limit cycle) and
    encoder-like quantisation: what the run loop's tracker sees cycle after cycle."""
    t = np.arange(n) * 0.00157
    q = np.zeros((n, 6))
    q[:, 3] = np.radians(7.0) * np.sin(2 * np.pi * 0.3 * t)
    q[:, 0] = 0.01 * np.sin(2 * np.pi * 0.5 * t + 1.0) + 2e-5 * np.sin(2 * np.pi * 65.0 * t)
    y = inverse_kinematics(model, q).lengths
    return q, np.round(y / 4.8e-9) * 4.8e-9


@pytest.mark.parametrize("native", [False, True])
def test_fk_tracker_solves_every_cycle_to_its_tolerance(model, native):
    from stewart_hil.model import ForwardKinematicsTracker

    if native:
        pytest.importorskip("stewart_hil.model._fkc", reason="the C extension is not built")
    q, y = _smooth_path(model)
    tr = ForwardKinematicsTracker(model, q[0], tol=1e-10, native=native)
    assert tr.native is native
    for k in range(1, len(y)):
        fk = tr.solve(y[k])
        assert fk.ok and fk.residual < 1e-10
        assert np.max(np.abs(inverse_kinematics(model, fk.q).lengths - y[k])) < 1e-10
        assert np.max(np.abs(fk.q - q[k])) < 1e-7           # the quantisation, not the solver
    assert tr.jacobians < len(y) / 4                         # the chord steps reuse J
    bad = tr.solve(np.full(6, np.nan))
    assert not bad.ok and bad.code == FK_BAD_INPUT


def test_the_compiled_tracker_is_the_numpy_one(model):
    """The C steps (stewart_hil/model/_fkc.c) and the numpy form: the same iterations, the same
    poses to rounding, the same Jacobian refreshes."""
    pytest.importorskip("stewart_hil.model._fkc", reason="the C extension is not built")
    from stewart_hil.model import ForwardKinematicsTracker

    q, y = _smooth_path(model, seed=5)
    a = ForwardKinematicsTracker(model, q[0], native=True)
    b = ForwardKinematicsTracker(model, q[0], native=False)
    for k in range(1, len(y)):
        fa, fb = a.solve(y[k]), b.solve(y[k])
        assert fa.iterations == fb.iterations
        np.testing.assert_allclose(fa.q, fb.q, rtol=0, atol=1e-12)
    assert a.jacobians == b.jacobians
