"""Rigid-body dynamics of the top platform, eq. (4), and its joint-space form, eqs. (6)-(9).

With v_c = A(q) q_dot the velocity of the centre of mass and omega_b = B(q) q_dot the body
angular velocity (A = [I, -S(R c) T], B = [0, R^T T]):
    M = m A^T A + B^T I B
    C = m A^T A_dot + B^T I B_dot - B^T S(I omega_b) B      (dM/dt - 2C is skew, Lemma 1)
    G = m g A^T e_z
Joint space (y_dot = J q_dot, actuator masses m_a on the diagonal):
    M1 = J^-T M J^-1 + diag(m_a)
    C1 = J^-T (C - M J^-1 J_dot) J^-1
    G1 = J^-T G
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from stewart_hil.model.geometry import Model
from stewart_hil.model.kinematics import (
    _angular_velocity_matrix_dot,
    _batch,
    _jacobian_from_ik,
    _rot_T_single,
    angular_velocity_matrix,
    inverse_kinematics,
    jacobian_dot,
    rotation,
)

F64 = NDArray[np.float64]


def _skew(v: F64) -> F64:
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def _AB(model: Model, q: F64) -> tuple[F64, F64, F64, F64]:
    n = q.shape[0]
    R = rotation(q[:, 3:])
    T = angular_velocity_matrix(q[:, 3:])
    rc = np.einsum("nij,j->ni", R, model.com)
    A = np.zeros((n, 3, 6))
    A[:, :, :3] = np.eye(3)
    A[:, :, 3:] = -_skew(rc) @ T
    B = np.zeros((n, 3, 6))
    B[:, :, 3:] = np.transpose(R, (0, 2, 1)) @ T
    return A, B, R, T


def _skew3(v: F64) -> F64:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _single_blocks(model: Model, q: F64) -> tuple[F64, F64, F64, F64, F64]:
    R, T = _rot_T_single(q[3:])
    rc = R @ model.com
    Ar = -_skew3(rc) @ T
    Br = R.T @ T
    return R, T, rc, Ar, Br


def _mass_single(model: Model, q: F64) -> F64:
    _, _, _, Ar, Br = _single_blocks(model, q)
    m = model.mass
    M = np.zeros((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = m * Ar
    M[3:, :3] = m * Ar.T
    M[3:, 3:] = m * (Ar.T @ Ar) + (Br.T * model.inertia) @ Br
    return M


def _coriolis_single(model: Model, q: F64, qd: F64) -> F64:
    R, T, rc, Ar, Br = _single_blocks(model, q)
    cx, sx, cy, sy = np.cos(q[3]), np.sin(q[3]), np.cos(q[4]), np.sin(q[4])
    dx, dy = qd[3], qd[4]
    Td = np.array([[0.0, 0.0, cy * dy],
                   [0.0, -sx * dx, -cx * cy * dx + sx * sy * dy],
                   [0.0, cx * dx, -sx * cy * dx - cx * sy * dy]])
    w = T @ qd[3:]
    rc_dot = _skew3(w) @ rc
    Ard = -_skew3(rc_dot) @ T - _skew3(rc) @ Td
    Rd = _skew3(w) @ R
    Brd = Rd.T @ T + R.T @ Td
    wb = Br @ qd[3:]
    Iw = model.inertia * wb
    C = np.zeros((6, 6))
    C[:3, 3:] = model.mass * Ard
    C[3:, 3:] = (model.mass * (Ar.T @ Ard) + (Br.T * model.inertia) @ Brd
                 - Br.T @ _skew3(Iw) @ Br)
    return C


def _gravity_single(model: Model, q: F64) -> F64:
    _, _, _, Ar, _ = _single_blocks(model, q)
    G = np.zeros(6)
    G[2] = model.mass * model.gravity
    G[3:] = model.mass * model.gravity * Ar[2]
    return G


def mass_matrix(model: Model, q: F64) -> F64:
    """M(q), (..., 6, 6), kg and kg m^2 blocks."""
    if np.ndim(q) == 1:
        return _mass_single(model, np.asarray(q, dtype=float))
    qb, single = _batch(q)
    A, B, _, _ = _AB(model, qb)
    I = np.diag(model.inertia)
    M = model.mass * np.einsum("nji,njk->nik", A, A) + np.einsum("nji,jl,nlk->nik", B, I, B)
    return M[0] if single else M


def _derivs(model: Model, q: F64, qd: F64) -> tuple[F64, F64, F64, F64]:
    A, B, R, T = _AB(model, q)
    Td = _angular_velocity_matrix_dot(q[:, 3:], qd[:, 3:])
    w = np.einsum("nij,nj->ni", T, qd[:, 3:])
    Rd = _skew(w) @ R
    rc = np.einsum("nij,j->ni", R, model.com)
    rc_dot = np.cross(w, rc)
    Ad = np.zeros_like(A)
    Ad[:, :, 3:] = -_skew(rc_dot) @ T - _skew(rc) @ Td
    Bd = np.zeros_like(B)
    Bd[:, :, 3:] = np.transpose(Rd, (0, 2, 1)) @ T + np.transpose(R, (0, 2, 1)) @ Td
    return A, B, Ad, Bd


def coriolis_matrix(model: Model, q: F64, qd: F64) -> F64:
    """C(q, q_dot), (..., 6, 6), chosen so that dM/dt - 2C is skew-symmetric."""
    if np.ndim(q) == 1:
        return _coriolis_single(model, np.asarray(q, dtype=float), np.asarray(qd, dtype=float))
    qb, single = _batch(q)
    qdb, _ = _batch(qd)
    A, B, Ad, Bd = _derivs(model, qb, qdb)
    I = np.diag(model.inertia)
    wb = np.einsum("nij,nj->ni", B, qdb)
    Iw = wb @ I
    C = (model.mass * np.einsum("nji,njk->nik", A, Ad) + np.einsum("nji,jl,nlk->nik", B, I, Bd)
         - np.einsum("nji,njl,nlk->nik", B, _skew(Iw), B))
    return C[0] if single else C


def gravity_vector(model: Model, q: F64) -> F64:
    """G(q), (..., 6): generalized gravity force (N, N m)."""
    if np.ndim(q) == 1:
        return _gravity_single(model, np.asarray(q, dtype=float))
    qb, single = _batch(q)
    A, _, _, _ = _AB(model, qb)
    G = model.mass * model.gravity * A[:, 2, :]
    return G[0] if single else G


class JointTerms(NamedTuple):
    M1: F64
    C1: F64
    G1: F64
    J: F64
    Jd: F64


def joint_space_terms(model: Model, q: F64, qd: F64) -> JointTerms:
    """M1, C1, G1 of eqs. (7)-(9) (plus J and dJ/dt), batched over poses.

    One pass computes IK, J, dJ/dt, M, C and G; cost is dominated by a few batched 6x6 solves,
    so precomputing a whole trajectory is one call.
    """
    qb, single = _batch(q)
    qdb, _ = _batch(qd)
    ik = inverse_kinematics(model, qb)
    J = _jacobian_from_ik(ik, angular_velocity_matrix(qb[:, 3:]))
    Jd = jacobian_dot(model, qb, qdb)
    M = mass_matrix(model, qb)
    C = coriolis_matrix(model, qb, qdb)
    G = gravity_vector(model, qb)
    Jinv = np.linalg.inv(J)
    JinvT = np.transpose(Jinv, (0, 2, 1))
    M1 = JinvT @ M @ Jinv + np.diag(model.actuator_mass)[None]
    C1 = JinvT @ (C - M @ Jinv @ Jd) @ Jinv
    G1 = np.einsum("nij,nj->ni", JinvT, G)
    if single:
        return JointTerms(M1[0], C1[0], G1[0], J[0], Jd[0])
    return JointTerms(M1, C1, G1, J, Jd)


def task_space_terms(model: Model, q: F64, qd: F64) -> tuple[F64, F64, F64]:
    """(M, C, G) of eq. (4) in one call."""
    return mass_matrix(model, q), coriolis_matrix(model, q, qd), gravity_vector(model, q)


def forward_dynamics(model: Model, q: F64, qd: F64, u: F64) -> F64:
    """q_ddot from leg forces u (N) for the bare platform (eq. 4 with u_f = 0): a reference
    integrator for tests; the rig never uses it."""
    qb, single = _batch(q)
    qdb, _ = _batch(qd)
    ub, _ = _batch(u)
    ik = inverse_kinematics(model, qb)
    J = _jacobian_from_ik(ik, angular_velocity_matrix(qb[:, 3:]))
    M = mass_matrix(model, qb)
    C = coriolis_matrix(model, qb, qdb)
    G = gravity_vector(model, qb)
    rhs = np.einsum("nji,nj->ni", J, ub) - np.einsum("nij,nj->ni", C, qdb) - G
    qdd = np.linalg.solve(M, rhs[..., None])[..., 0]
    return qdd[0] if single else qdd
