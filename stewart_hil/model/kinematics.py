"""Inverse and forward kinematics and the Jacobian (eq. 5: y_dot = J q_dot)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from stewart_hil.model.geometry import Model

F64 = NDArray[np.float64]


def _batch(q: F64) -> tuple[F64, bool]:
    q = np.asarray(q, dtype=float)
    return (q[None, :], True) if q.ndim == 1 else (q, False)


def _trig(ang: F64) -> tuple[F64, ...]:
    c = np.cos(ang)
    s = np.sin(ang)
    return c[:, 0], s[:, 0], c[:, 1], s[:, 1], c[:, 2], s[:, 2]


def rotation(angles: F64) -> F64:
    """R = Rx(roll) Ry(pitch) Rz(yaw) for angles (..., 3) -> (..., 3, 3)."""
    a, single = _batch(angles)
    cx, sx, cy, sy, cz, sz = _trig(a)
    R = np.empty((a.shape[0], 3, 3))
    R[:, 0, 0] = cy * cz
    R[:, 0, 1] = -cy * sz
    R[:, 0, 2] = sy
    R[:, 1, 0] = sx * sy * cz + cx * sz
    R[:, 1, 1] = -sx * sy * sz + cx * cz
    R[:, 1, 2] = -sx * cy
    R[:, 2, 0] = -cx * sy * cz + sx * sz
    R[:, 2, 1] = cx * sy * sz + sx * cz
    R[:, 2, 2] = cx * cy
    return R[0] if single else R


def angular_velocity_matrix(angles: F64) -> F64:
    """T(q) with omega = T(q) [roll_dot, pitch_dot, yaw_dot] in {B}: columns e_x, Rx e_y,
    Rx Ry e_z. Shape (..., 3, 3)."""
    a, single = _batch(angles)
    cx, sx, cy, sy, _, _ = _trig(a)
    T = np.zeros((a.shape[0], 3, 3))
    T[:, 0, 0] = 1.0
    T[:, 1, 1] = cx
    T[:, 2, 1] = sx
    T[:, 0, 2] = sy
    T[:, 1, 2] = -sx * cy
    T[:, 2, 2] = cx * cy
    return T[0] if single else T


def _angular_velocity_matrix_dot(angles: F64, rates: F64) -> F64:
    cx, sx, cy, sy, _, _ = _trig(angles)
    dx, dy = rates[:, 0], rates[:, 1]
    Td = np.zeros((angles.shape[0], 3, 3))
    Td[:, 1, 1] = -sx * dx
    Td[:, 2, 1] = cx * dx
    Td[:, 0, 2] = cy * dy
    Td[:, 1, 2] = -cx * cy * dx + sx * sy * dy
    Td[:, 2, 2] = -sx * cy * dx - cx * sy * dy
    return Td


class IK(NamedTuple):
    """Inverse kinematics of a pose: leg vectors (..., 6, 3) from base to top joint in {B},
    lengths (..., 6) in m, unit directions (..., 6, 3), and the rotated top joints R t_i."""

    legs: F64
    lengths: F64
    units: F64
    top_world: F64


def inverse_kinematics(model: Model, q: F64) -> IK:
    """Leg vectors L_i = p + R t_i - b_i, lengths |L_i| and unit directions L_i / |L_i|."""
    qb, single = _batch(q)
    R = rotation(qb[:, 3:])
    rt = np.einsum("nij,kj->nki", R, model.top)
    legs = qb[:, None, :3] + rt - model.base[None]
    lengths = np.sqrt(np.einsum("nki,nki->nk", legs, legs))
    units = legs / lengths[..., None]
    if single:
        return IK(legs[0], lengths[0], units[0], rt[0])
    return IK(legs, lengths, units, rt)


def leg_lengths(model: Model, q: F64) -> F64:
    return inverse_kinematics(model, q).lengths


def _jacobian_from_ik(ik: IK, T: F64) -> F64:
    units, rt = ik.units, ik.top_world
    cross = np.cross(rt, units)
    return np.concatenate([units, np.einsum("nki,nij->nkj", cross, T)], axis=-1)


def jacobian(model: Model, q: F64) -> F64:
    """J(q), (..., 6, 6): row i = [n_i^T, ((R t_i) x n_i)^T T(q)], so that y_dot = J q_dot."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:
        return ik_jacobian_single(model, q)[1]
    ik = inverse_kinematics(model, q)
    return _jacobian_from_ik(ik, angular_velocity_matrix(q[:, 3:]))


def jacobian_dot(model: Model, q: F64, qd: F64) -> F64:
    """dJ/dt along q_dot, (..., 6, 6)."""
    qb, single = _batch(q)
    qdb, _ = _batch(qd)
    ik = inverse_kinematics(model, qb)
    T = angular_velocity_matrix(qb[:, 3:])
    Td = _angular_velocity_matrix_dot(qb[:, 3:], qdb[:, 3:])
    w = np.einsum("nij,nj->ni", T, qdb[:, 3:])
    rt_dot = np.cross(w[:, None, :], ik.top_world)
    leg_dot = qdb[:, None, :3] + rt_dot
    n = ik.units
    n_dot = (leg_dot - n * np.einsum("nki,nki->nk", n, leg_dot)[..., None]) / ik.lengths[..., None]
    cross = np.cross(ik.top_world, n)
    cross_dot = np.cross(rt_dot, n) + np.cross(ik.top_world, n_dot)
    rot = np.einsum("nki,nij->nkj", cross_dot, T) + np.einsum("nki,nij->nkj", cross, Td)
    Jd = np.concatenate([n_dot, rot], axis=-1)
    return Jd[0] if single else Jd


# ---------------------------------------------------------------------------------------------
# Forward kinematics (Newton-Raphson, after LinuxCNC genhexkins: iteration limit, tolerance,
# explicit failure code; never a silently wrong pose).

FK_OK = 0
FK_NOT_CONVERGED = 1
FK_SINGULAR = 2
FK_DIVERGED = 3
FK_BAD_INPUT = 4
FK_CODES = {FK_OK: "ok", FK_NOT_CONVERGED: "not converged", FK_SINGULAR: "singular Jacobian",
            FK_DIVERGED: "diverged outside the workspace", FK_BAD_INPUT: "non-finite input"}


@dataclass(frozen=True)
class FKResult:
    """q: the pose (meaningful only when ok); code: FK_* (0 = ok); iterations used; residual:
    max |l(q) - l_measured| in m at the returned q."""

    q: F64
    ok: bool
    code: int
    iterations: int
    residual: float

    @property
    def reason(self) -> str:
        return FK_CODES[self.code]


def forward_kinematics(model: Model, lengths: F64, q0: F64 | None = None, *, tol: float = 1e-12,
                       max_iter: int = 20, max_step: float = 0.2,
                       workspace: float = 1.0) -> FKResult:
    """Pose from six leg lengths by Newton-Raphson, warm-started at ``q0`` (home if None).

    Converged when the largest length residual is below ``tol`` (m). Fails with a code (not an
    exception) when the input is not finite, the Jacobian is singular, the iterate leaves the
    ``workspace`` box (|translation| m, |angle| rad), or ``max_iter`` is reached. Each Newton
    step is limited to ``max_step`` (inf-norm) so a poor warm start cannot jump across branches.
    """
    lengths = np.asarray(lengths, dtype=float)
    q = np.zeros(6) if q0 is None else np.array(q0, dtype=float)
    if lengths.shape != (6,) or not np.all(np.isfinite(lengths)) or not np.all(np.isfinite(q)):
        return FKResult(q, False, FK_BAD_INPUT, 0, float("inf"))
    res = float("inf")
    for it in range(1, max_iter + 1):
        # the residual first, the Jacobian only when a step is needed (a warm start usually
        # converges after one step: one Jacobian, two length evaluations)
        cur, legs, rt, R = _ik_single(model, q)
        r = cur - lengths
        res = float(np.max(np.abs(r)))
        if res < tol:
            return FKResult(q, True, FK_OK, it - 1, res)
        J = _jacobian_single(q, cur, legs, rt)
        try:
            dq = np.linalg.solve(J, r)
        except np.linalg.LinAlgError:
            return FKResult(q, False, FK_SINGULAR, it, res)
        step = float(np.max(np.abs(dq)))
        if not np.isfinite(step):
            return FKResult(q, False, FK_SINGULAR, it, res)
        if step > max_step:
            dq *= max_step / step
        q = q - dq
        if np.max(np.abs(q)) > workspace:
            return FKResult(q, False, FK_DIVERGED, it, res)
    res = float(np.max(np.abs(_ik_single(model, q)[0] - lengths)))
    if res < tol:
        return FKResult(q, True, FK_OK, max_iter, res)
    return FKResult(q, False, FK_NOT_CONVERGED, max_iter, res)


class ForwardKinematicsTracker:
    """Forward kinematics of a pose that moves little between calls (the measured pose of a
    control loop, one call per cycle), cheaper than :func:`forward_kinematics` from the last
    pose and converged to the same tolerance.

    Each call starts from the linear extrapolation of the last two solutions (a smooth motion's
    next pose to within its acceleration times T^2) and takes chord Newton steps with the
    inverse Jacobian of a recent solution: one length evaluation and one 6 x 6 matrix-vector
    product a step, the Jacobian evaluated and inverted again only when a step does not shrink
    the residual by ``refresh_ratio`` (or none is known). When that does not converge within
    ``max_iter`` steps, the call is :func:`forward_kinematics` from the last solution (full
    Newton, its failure codes); a failed call leaves the history as it was.

    The steps run compiled where the package's C extension was built
    (``stewart_hil.model._fkc``, about 8x cheaper; ``native=False`` or ``STEWART_HIL_NATIVE=0``
    keeps them in numpy); both forms are the same algorithm and agree to rounding
    (tests/test_model.py)."""

    def __init__(self, model: Model, q0: F64, *, tol: float = 1e-10, max_iter: int = 8,
                 max_step: float = 0.2, workspace: float = 1.0,
                 refresh_ratio: float = 1e-3, native: bool | None = None) -> None:
        self.model = model
        self._chord = _native_chord() if native is not False else None
        if native and self._chord is None:
            raise ImportError("stewart_hil.model._fkc (the compiled forward kinematics) is not "
                              "built in this install")
        self._top = np.ascontiguousarray(model.top, dtype=float)
        self._base = np.ascontiguousarray(model.base, dtype=float)
        self._jbuf = np.zeros((6, 6))
        self._have_j = False
        self._out = np.zeros(6)
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self.max_step = float(max_step)
        self.workspace = float(workspace)
        self.refresh_ratio = float(refresh_ratio)
        self.q1 = np.array(q0, dtype=float)          # the last solution ...
        self.q0: F64 | None = None                   # ... and the one before it
        self._jinv: F64 | None = None
        #: Jacobian evaluations so far (a measure of the tracker's cost)
        self.jacobians = 0

    @property
    def native(self) -> bool:
        """Whether the compiled steps run."""
        return self._chord is not None

    def reset(self, q0: F64) -> None:
        """Start again from the pose ``q0`` (no history, no kept Jacobian)."""
        self.q1 = np.array(q0, dtype=float)
        self.q0 = None
        self._jinv = None
        self._have_j = False

    def solve(self, lengths: F64) -> FKResult:
        """The pose of the measured ``lengths`` (m), as :func:`forward_kinematics`."""
        lengths = np.ascontiguousarray(lengths, dtype=float)
        if lengths.shape != (6,) or not math.isfinite(float(lengths.sum())):
            return FKResult(self.q1.copy(), False, FK_BAD_INPUT, 0, float("inf"))
        model, tol = self.model, self.tol
        q = self.q1 if self.q0 is None else 2.0 * self.q1 - self.q0
        if self._chord is not None:
            code, steps, res, nj, self._have_j = self._chord(
                self._top, self._base, q, lengths, self._jbuf, self._have_j, tol,
                self.max_iter, self.max_step, self.workspace, self.refresh_ratio, self._out)
            self.jacobians += nj
            if code == 0:
                q = self._out.copy()
                self.q0, self.q1 = self.q1, q
                return FKResult(q, True, FK_OK, steps, res)
            return self._fallback(lengths)
        prev = float("inf")
        for it in range(1, self.max_iter + 1):
            cur, legs, rt, _ = _ik_single(model, q)
            r = cur - lengths
            res = float(np.abs(r).max())
            if res < tol:
                self.q0, self.q1 = self.q1, q
                return FKResult(q, True, FK_OK, it - 1, res)
            if self._jinv is None or res > self.refresh_ratio * prev:
                self.jacobians += 1
                try:
                    self._jinv = np.linalg.inv(_jacobian_single(q, cur, legs, rt))
                except np.linalg.LinAlgError:
                    self._jinv = None
                    break
            dq = self._jinv @ r
            step = float(np.abs(dq).max())
            if not math.isfinite(step):
                self._jinv = None
                break
            if step > self.max_step:
                dq *= self.max_step / step
            q = q - dq
            if float(np.abs(q).max()) > self.workspace:
                break
            prev = res
        return self._fallback(lengths)

    def _fallback(self, lengths: F64) -> FKResult:
        """Full Newton from the last solution (:func:`forward_kinematics`, its failure codes)."""
        fk = forward_kinematics(self.model, lengths, self.q1, tol=self.tol,
                                max_iter=self.max_iter, max_step=self.max_step,
                                workspace=self.workspace)
        if fk.ok:
            self.q0, self.q1 = self.q1, fk.q
            self._jinv = None
            self._have_j = False
        return fk


def _native_chord():  # -> the compiled chord function, or None
    import os

    if os.environ.get("STEWART_HIL_NATIVE", "1") == "0":
        return None
    try:
        from stewart_hil.model._fkc import chord
    except ImportError:
        return None
    return chord


# ---------------------------------------------------------------------------------------------
# Single-pose fast path (the control cycle evaluates one pose: avoid batched einsum overhead).


def _rotation_single(a: F64) -> F64:
    """R = Rx Ry Rz of one pose's angles (3,)."""
    cx, sx = math.cos(a[0]), math.sin(a[0])
    cy, sy = math.cos(a[1]), math.sin(a[1])
    cz, sz = math.cos(a[2]), math.sin(a[2])
    return np.array([[cy * cz, -cy * sz, sy],
                     [sx * sy * cz + cx * sz, -sx * sy * sz + cx * cz, -sx * cy],
                     [-cx * sy * cz + sx * sz, cx * sy * sz + sx * cz, cx * cy]])


def _rate_matrix_single(a: F64) -> F64:
    """T(q) of one pose's angles (3,): omega = T [roll_dot, pitch_dot, yaw_dot]."""
    cx, sx = math.cos(a[0]), math.sin(a[0])
    cy, sy = math.cos(a[1]), math.sin(a[1])
    return np.array([[1.0, 0.0, sy], [0.0, cx, -sx * cy], [0.0, sx, cx * cy]])


def _rot_T_single(a: F64) -> tuple[F64, F64]:
    return _rotation_single(a), _rate_matrix_single(a)


def _cross_rows(a: F64, b: F64) -> F64:
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _ik_single(model: Model, q: F64) -> tuple[F64, F64, F64, F64]:
    """(lengths (6,), leg vectors (6, 3), top joints R t_i (6, 3), R) of one pose."""
    R = _rotation_single(q[3:])
    rt = model.top @ R.T
    legs = rt + (q[:3] - model.base)
    lengths = np.sqrt(np.sum(legs * legs, axis=1))
    return lengths, legs, rt, R


def _jacobian_single(q: F64, lengths: F64, legs: F64, rt: F64) -> F64:
    """J (6, 6) of one pose from its inverse kinematics (:func:`_ik_single`)."""
    n = legs / lengths[:, None]
    J = np.empty((6, 6))
    J[:, :3] = n
    J[:, 3:] = _cross_rows(rt, n) @ _rate_matrix_single(q[3:])
    return J


def ik_jacobian_single(model: Model, q: F64) -> tuple[F64, F64, F64]:
    """(lengths (6,), J (6, 6), top joints R t_i (6, 3)) for one pose, the cycle's fast path."""
    lengths, legs, rt, _ = _ik_single(model, q)
    return lengths, _jacobian_single(q, lengths, legs, rt), rt
