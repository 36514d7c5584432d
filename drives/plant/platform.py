"""The rig's platform plant: the top platform as a free rigid body on six cylinders (MuJoCo).

Geometry (written here independently of the controller's model): base joint i on a circle of
``platform.geometry.base_radius_m`` at ``base_angles_deg[i]``, top joint i on a circle of
``top_radius_m`` at ``top_angles_deg[i]`` in the platform frame {T}. The world frame is {B}: it
coincides with {T} at the home pose, so the base joints lie at z = -h with the home height
h = mean_i sqrt(home_leg^2 - horizontal span_i^2). With ``rig.joint_error_m`` = e > 0 every joint
is displaced by a seeded random vector with components uniform in [-e, e] (mounting tolerance),
while {B} stays where the nominal geometry puts it.

Pose q = [x, y, z, roll, pitch, yaw] relative to home, R = Rx(roll) Ry(pitch) Rz(yaw); the body
frame of the MuJoCo free joint is {T} (its position is {T}'s origin, not the centre of mass).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drives.plant.cylinder import CylinderLaw
from drives.plant.engine import TendonPlant, fmt

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

F64 = NDArray[np.float64]


def platform_joints(cfg: "Config", *, joint_error: bool = True) -> tuple[F64, F64, float]:
    """(base (6, 3) in {B}, top (6, 3) in {T}, home height h), m."""
    g = cfg["platform"]["geometry"]
    ab = np.radians(np.asarray(g["base_angles_deg"], dtype=float))
    at = np.radians(np.asarray(g["top_angles_deg"], dtype=float))
    rb, rt = float(g["base_radius_m"]), float(g["top_radius_m"])
    base = np.stack([rb * np.cos(ab), rb * np.sin(ab), np.zeros(6)], axis=1)
    top = np.stack([rt * np.cos(at), rt * np.sin(at), np.zeros(6)], axis=1)
    span2 = np.sum((top[:, :2] - base[:, :2]) ** 2, axis=1)
    h = float(np.mean(np.sqrt(g["home_leg_m"] ** 2 - span2)))
    base[:, 2] = -h
    e = float(cfg["rig"]["joint_error_m"])
    if joint_error and e > 0.0:
        rng = np.random.default_rng([int(cfg["rig"]["seed"]), 7])
        base = base + rng.uniform(-e, e, size=(6, 3))
        top = top + rng.uniform(-e, e, size=(6, 3))
    return base, top, h


# --- rotations (X-Y-Z Euler angles, R = Rx Ry Rz) -----------------------------------------------

def euler_to_quat(angles: ArrayLike) -> F64:
    """Unit quaternion [w, x, y, z] of R = Rx(a) Ry(b) Rz(c)."""
    a, b, c = (0.5 * float(x) for x in np.asarray(angles, dtype=float))
    qx = np.array([math.cos(a), math.sin(a), 0.0, 0.0])
    qy = np.array([math.cos(b), 0.0, math.sin(b), 0.0])
    qz = np.array([math.cos(c), 0.0, 0.0, math.sin(c)])
    return _qmul(_qmul(qx, qy), qz)


def _qmul(p: F64, q: F64) -> F64:
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
                     w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
                     w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def quat_to_matrix(quat: ArrayLike) -> F64:
    w, x, y, z = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_to_euler(R: F64) -> F64:
    """[roll, pitch, yaw] of R = Rx Ry Rz (pitch in [-pi/2, pi/2])."""
    pitch = math.asin(max(-1.0, min(1.0, R[0, 2])))
    roll = math.atan2(-R[1, 2], R[2, 2])
    yaw = math.atan2(-R[0, 1], R[0, 0])
    return np.array([roll, pitch, yaw])


def euler_rate_matrix(angles: ArrayLike) -> F64:
    """T with omega (in {B}) = T [roll_dot, pitch_dot, yaw_dot]: columns e_x, Rx e_y, Rx Ry e_z."""
    r, p, _ = (float(x) for x in np.asarray(angles, dtype=float))
    cr, sr, cp, sp = math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    return np.array([[1.0, 0.0, sp], [0.0, cr, -sr * cp], [0.0, sr, cr * cp]])


class PlatformPlant(TendonPlant):
    """The rig: the top platform (rig.* mass, inertia, centre of mass) on six cylinders.

    friction=False removes Coulomb, Stribeck and viscous friction; rotor_inertia=False removes the
    reflected rotor inertia; nominal=True uses platform.* mass/inertia/com instead of rig.*
    and the nominal joints (no rig.joint_error_m): the controller's model, for tests.
    integrator / max_substep override rig.integrator / rig.max_substep_s. Gravity is
    platform.gravity_mps2 along -z of {B}.
    """

    def __init__(self, cfg: "Config", *, friction: bool = True, rotor_inertia: bool = True,
                 integrator: str | None = None, max_substep: float | None = None,
                 nominal: bool = False) -> None:
        src = cfg["platform"] if nominal else cfg["rig"]
        self.mass = float(src["mass_kg"])
        self.inertia = np.asarray(src["inertia_kgm2"], dtype=float)
        self.com = np.asarray(src["com_offset_m"], dtype=float)
        self.base, self.top, self.home_height = platform_joints(cfg, joint_error=not nominal)
        law = CylinderLaw.from_config(cfg, range(6), rotor_inertia=rotor_inertia)
        sites_b = "".join(f'<site name="b{i}" pos="{fmt(self.base[i])}"/>' for i in range(6))
        sites_t = "".join(f'<site name="t{i}" pos="{fmt(self.top[i])}"/>' for i in range(6))
        world = (f'{sites_b}<body name="top" pos="0 0 0"><freejoint name="top"/>'
                 f'<inertial pos="{fmt(self.com)}" mass="{fmt(self.mass)}"'
                 f' diaginertia="{fmt(self.inertia)}"/>{sites_t}</body>')
        super().__init__(cfg, law, world, friction=friction, integrator=integrator,
                         max_substep=max_substep, gravity=float(cfg["platform"]["gravity_mps2"]))
        self._body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "top")
        self._payload = (0.0, np.zeros(3))
        p0 = np.asarray(cfg["rig"]["initial_pose"], dtype=float)
        self.initial_pose = np.concatenate([p0[:3], np.radians(p0[3:])])
        self.reset()

    # --- state -------------------------------------------------------------------------------
    def reset(self, pose: ArrayLike | None = None, velocity: ArrayLike | None = None) -> None:
        """Start at ``pose`` (SI, relative to home; default rig.initial_pose) at rest, or with
        pose rates ``velocity`` (q_dot, Euler rates). Plant time restarts at 0; a payload set
        with :meth:`set_payload` stays."""
        q = self.initial_pose if pose is None else np.asarray(pose, dtype=float).reshape(6)
        qpos = np.concatenate([q[:3], euler_to_quat(q[3:])])
        qvel = np.zeros(6)
        if velocity is not None:
            qd = np.asarray(velocity, dtype=float).reshape(6)
            R = quat_to_matrix(qpos[3:])
            w_world = euler_rate_matrix(q[3:]) @ qd[3:]
            qvel = np.concatenate([qd[:3], R.T @ w_world])   # free joint: omega in body frame
        self._start(qpos, qvel)

    def advance(self, motor_torque_nm: ArrayLike, dt: float) -> None:
        """Hold the six motor torques (N m, saturated at the peak torque) over ``dt`` seconds in
        ceil(dt / max_substep) equal substeps."""
        self._advance_torque(motor_torque_nm, dt)

    def advance_forces(self, force_n: ArrayLike, dt: float) -> None:
        """As :meth:`advance` with axial motor forces u (N, saturated at the peak force)."""
        self._advance(np.asarray(force_n, dtype=float).reshape(6), dt)

    # --- read-outs ---------------------------------------------------------------------------
    def pose(self) -> F64:
        """True pose q (6,) relative to home, X-Y-Z Euler angles (evaluation only)."""
        qpos = self.data.qpos
        return np.concatenate([qpos[:3], matrix_to_euler(quat_to_matrix(qpos[3:7]))])

    def pose_velocity(self) -> F64:
        """q_dot (6,): translation rates and Euler angle rates."""
        qpos, qvel = self.data.qpos, self.data.qvel
        R = quat_to_matrix(qpos[3:7])
        ang = matrix_to_euler(R)
        w_world = R @ qvel[3:6]
        return np.concatenate([qvel[:3], np.linalg.solve(euler_rate_matrix(ang), w_world)])

    def set_payload(self, extra_mass_kg: float, com_m: ArrayLike | None = None) -> None:
        """Carry an extra point mass (kg) at ``com_m`` in {T} (default: the platform's own centre
        of mass), replacing any earlier payload; takes effect from the next substep. The
        combined inertia about the new centre of mass follows from the parallel-axis theorem."""
        extra = float(extra_mass_kg)
        if extra < 0.0 or not math.isfinite(extra):
            raise ValueError("extra_mass_kg must be >= 0")
        pc = self.com.copy() if com_m is None else np.asarray(com_m, dtype=float).reshape(3)
        mt = self.mass + extra
        c = (self.mass * self.com + extra * pc) / mt
        I = np.diag(self.inertia).astype(float)
        for mass, pos in ((self.mass, self.com), (extra, pc)):
            r = pos - c
            I = I + mass * (np.dot(r, r) * np.eye(3) - np.outer(r, r))
        ev, vec = np.linalg.eigh(I)
        if np.linalg.det(vec) < 0:
            vec[:, 0] = -vec[:, 0]
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, vec.flatten())
        m, d, b = self.model, self.data, self._body
        keep = self._save()
        m.body_mass[b] = mt
        m.body_ipos[b] = c
        m.body_inertia[b] = ev
        m.body_iquat[b] = quat
        mujoco.mj_setConst(m, d)
        self._restore(keep)
        self._stuck = False          # the loads change: the next interval runs substep by substep
        self._payload = (extra, pc)

    @property
    def payload(self) -> tuple[float, F64]:
        """(extra mass kg, its position in {T})."""
        return self._payload[0], self._payload[1].copy()
