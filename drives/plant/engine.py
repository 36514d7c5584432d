"""The MuJoCo core shared by the platform and the single-cylinder rig.

Each cylinder is a site-to-site spatial tendon from base joint i (site ``b{i}``) to top joint i
(site ``t{i}``), driven by a tendon motor (the axial force u), with
- tendon armature = the reflected rotor inertia m_r = J_rotor (2 pi / P)^2,
- tendon damping = the viscous coefficient Fv_i,
- tendon ``frictionloss`` = the Coulomb/Stribeck level, rewritten before every substep from the
  friction law (``drives.plant.cylinder``). MuJoCo solves friction loss as a bounded constraint
  force |f| <= level jointly for all legs, which is stick-slip without switching logic: a leg at
  rest whose net driving force stays below breakaway gets exactly the force that holds it, with
  no chattering and no velocity-sign noise; above, the force saturates and the leg slides.
  The constraint is soft; its impedance is set so hard (rig.engine.*) that the creep under a
  sustained sub-breakaway force is sub-micrometre per second (docs/rig.md),
- tendon range = the hard end stops (a stiff, critically damped limit constraint).

The axial load F_L that sets the Coulomb level is the force the leg transmitted to the load
during the previous substep, F_L = u - u_f - m_r dy_dot/dt (compression positive), with u, u_f
(friction constraint force plus viscous force) and the velocity change of that substep: the
friction law sees the load one substep (<= rig.max_substep_s) late, which breaks the algebraic
loop F_L <-> u_f.

While all legs are stuck, an interval's substeps run in one MuJoCo call (``_substeps_stuck``);
the result equals the substep loop's to the creep level and is redone by the loop as soon as a
leg moves.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drives.plant.cylinder import CoulombNoise, CylinderLaw

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

F64 = NDArray[np.float64]

INTEGRATORS = {
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
}


def fmt(x: Any) -> str:
    """Numbers for MJCF attributes, full precision."""
    return " ".join(f"{float(v):.17g}" for v in np.atleast_1d(np.asarray(x, dtype=float)))


class TendonPlant:
    """n cylinders as tendons on a MuJoCo body tree whose MJCF a subclass passes in
    (``world_xml``: sites ``b{i}`` and ``t{i}`` for cylinder i).

    Subclasses set the body/sites and map poses; this class owns the cylinder physics and the
    substep loop. Time ``t`` is the sum of the ``dt`` passed to :meth:`advance`.
    """

    def __init__(self, cfg: "Config", law: CylinderLaw, world_xml: str, *, friction: bool,
                 integrator: str | None, max_substep: float | None, gravity: float) -> None:
        rig = cfg["rig"]
        eng = rig["engine"]
        self.cfg = cfg
        self.law = law
        self.n = law.n
        self.friction = bool(friction)
        self.integrator = integrator or rig["integrator"]
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"unknown integrator {self.integrator!r}; one of {list(INTEGRATORS)}")
        self.max_substep = float(max_substep if max_substep is not None else rig["max_substep_s"])
        if not self.max_substep > 0.0:
            raise ValueError("max_substep must be > 0")
        self.stop_min = float(rig["hard_stop_min_m"])
        self.stop_max = float(rig["hard_stop_max_m"])
        tc = eng["timeconst_substeps"] * self.max_substep
        d_fr = eng["friction_impedance"]
        d_st = eng["stop_impedance"]
        damping = law.viscous if self.friction else np.zeros(self.n)
        floss = law.coulomb_offset if self.friction else np.zeros(self.n)
        tendons = "".join(
            f'<spatial name="leg{i}" armature="{fmt(law.rotor_mass)}" damping="{fmt(damping[i])}"'
            f' frictionloss="{fmt(floss[i])}" limited="true"'
            f' range="{fmt([self.stop_min, self.stop_max])}"'
            f' solreffriction="{fmt([tc, 1.0])}"'
            f' solimpfriction="{fmt([d_fr, d_fr, 0.001, 0.5, 2])}"'
            f' solreflimit="{fmt([tc, eng["stop_dampratio"]])}"'
            f' solimplimit="{fmt([d_st, d_st, 0.001, 0.5, 2])}">'
            f'<site site="b{i}"/><site site="t{i}"/></spatial>' for i in range(self.n))
        actuators = "".join(
            f'<motor name="motor{i}" tendon="leg{i}" gear="1" ctrllimited="true"'
            f' ctrlrange="{fmt([-law.peak_force, law.peak_force])}"/>' for i in range(self.n))
        self.xml = (
            f'<mujoco model="stewart-hil-rig"><compiler angle="radian"/>'
            f'<option timestep="{fmt(self.max_substep)}" gravity="0 0 {fmt(-gravity)}"'
            f' integrator="{self.integrator}" jacobian="dense"'
            f' tolerance="{fmt(eng["solver_tolerance"])}"/>'
            f'<worldbody>{world_xml}</worldbody><tendon>{tendons}</tendon>'
            f'<actuator>{actuators}</actuator></mujoco>')
        self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        m = self.model
        m.opt.disableflags |= (mujoco.mjtDisableBit.mjDSBL_CONTACT
                               | mujoco.mjtDisableBit.mjDSBL_ISLAND)
        self._h = self.max_substep
        # Views into MuJoCo's own arrays (stable for the model's lifetime).
        self._J = self.data.ten_J.reshape(self.n, m.nv)
        self._floss = m.tendon_frictionloss
        # Per-leg work arrays of the substep loop.
        k = self.n
        z = np.zeros
        self._u = self.data.ctrl  # motor forces held over the interval (MuJoCo's own ctrl)
        self._uf = z(k)          # u_f of the last substep
        self._fl = z(k)          # F_L used in the last substep
        self._v = z(k)           # leg velocities (friction off)
        self._t1 = z(k)
        self._one = np.ones(k)
        # vv = [v(half 0), v(half 1), 1]: the leg velocities of the last two substeps, written
        # alternately, and a constant 1 so that one product K[p] @ vv gives
        # u(j-1) + (m_r/h - Fv) v(j-1) - (m_r/h) v(j), with v(j) in half p (see the loop).
        self._vv = z(2 * k + 1)
        self._vv[2 * k] = 1.0
        self._halves = (self._vv[:k], self._vv[k:2 * k])
        self._K = z((2, k, 2 * k + 1))
        self._Ks = (self._K[0], self._K[1])
        self._Kh = -1.0
        self._par = 0
        self._vnow = z(k)        # leg velocities at the end of the last interval
        # All-stuck shortcut (see _substeps_stuck): exact to the creep level, on by default.
        self.stuck_shortcut = True
        self._stuck_v2 = float(eng["stuck_velocity_mps"]) ** 2   # |v|^2 over the six legs
        self._stuck = False
        #: intervals run by the all-stuck shortcut / tried and redone substep by substep
        self.stuck_intervals = 0
        self.stuck_redone = 0
        self._b = damping.copy()
        # Rows of the law's two multiply-add passes: [|F_L|, v^2] * C + D
        # = [Fc(F_L), ln g - (v / vs)^2]; exp of the second row is the Stribeck bump g e.
        self._A = z((2, self.n))
        self._C = np.vstack([law.coulomb_slope, np.full(self.n, -1.0 / law.stribeck_velocity ** 2)])
        lng = math.log(law.stribeck_gain) if law.stribeck_gain > 0.0 else -math.inf
        self._D = np.vstack([law.coulomb_offset, np.full(self.n, lng)])
        self._noise = CoulombNoise(law)
        self._noise_factor = np.ones(self.n)
        self._noise_next = 0.0
        self._fbuf = z(self.n)
        self._tbuf = z(self.n)
        self._t = 0.0

    # --- state -------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        return self._t

    def _start(self, qpos: ArrayLike, qvel: ArrayLike) -> None:
        """Set the state at t = 0 with zero motor force and settle the friction state on it."""
        d = self.data
        mujoco.mj_resetData(self.model, d)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        d.ctrl[:] = 0.0
        self._t = 0.0
        self._noise = CoulombNoise(self.law)
        self._u[:] = 0.0
        self._uf[:] = 0.0
        self._fl[:] = 0.0
        mujoco.mj_forward(self.model, d)
        np.dot(self._J, d.qvel, out=self._v)
        if self.friction:
            self._check_rows()
            self._set_noise()
            # A few fixed-point passes (the law's load slope is << 1): the friction force of the
            # initial state gives F_L, which gives the Coulomb level of the first substep.
            for _ in range(6):
                self._floss[:] = self.law.slip_level(self._v, self._fl, self._noise_factor)
                mujoco.mj_forward(self.model, d)
                self._uf[:] = self._b * self._v - d.efc_force[:self.n]
                acc = self._J @ d.qacc
                self._fl[:] = self._u - self._uf - self.law.rotor_mass * acc
            self._halves[0][:] = self._v
            self._halves[1][:] = self._v
            self._par = 0
            self._K[:, :, 2 * self.n] = 0.0
        self._kinematics()
        self._after_interval()

    def _check_rows(self) -> None:
        d = self.data
        fr = mujoco.mjtConstraint.mjCNSTR_FRICTION_TENDON
        if d.nefc < self.n or not (np.all(d.efc_type[:self.n] == fr)
                                   and np.array_equal(d.efc_id[:self.n], np.arange(self.n))):
            raise RuntimeError("unexpected MuJoCo constraint layout: the first rows must be the "
                               "legs' friction")

    def _set_noise(self) -> None:
        hold = self._noise.hold
        k = math.floor(self._t / hold)
        f = self._noise.factor(k * hold)
        self._noise_next = (k + 1) * hold
        self._noise_factor = f
        np.multiply(self.law.coulomb_offset, f, out=self._D[0])
        np.multiply(self.law.coulomb_slope, f, out=self._C[0])

    def _kinematics(self) -> None:
        """Positions, tendon lengths and Jacobian at the current state (after a step MuJoCo's
        derived quantities belong to the state before it)."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_tendon(m, d)

    # --- stepping ----------------------------------------------------------------------------
    def _advance(self, force: F64, dt: float) -> None:
        dt = float(dt)
        if not dt > 0.0 or not math.isfinite(dt):
            raise ValueError(f"dt must be a positive finite interval, got {dt!r}")
        n = max(1, math.ceil(dt / self.max_substep * (1.0 - 1e-12)))
        h = dt / n
        m, d = self.model, self.data
        if h != self._h:
            m.opt.timestep = h
            self._h = h
        fb = self._fbuf
        np.minimum(np.maximum(force, -self.law.peak_force, out=fb), self.law.peak_force, out=fb)
        if not math.isfinite(fb.dot(fb)):   # (np.clip and reductions cost microseconds)
            raise ValueError("non-finite force")
        self._u[:] = fb                     # = d.ctrl
        if self.friction:
            if h != self._Kh:
                self._set_K(h)
            if self._noise.fraction != 0.0 and self._t >= self._noise_next:
                self._set_noise()
            if not (self._stuck and self.stuck_shortcut and self._substeps_stuck(n)):
                self._substeps_friction(n)
        else:
            self._substeps_plain(n, h)
        self._t += dt
        self._kinematics()
        self._after_interval()

    def _after_interval(self) -> None:
        v = self._vnow
        np.dot(self._J, self.data.qvel, out=v)
        self._stuck = self.friction and v.dot(v) < self._stuck_v2

    def _set_K(self, h: float) -> None:
        """The F_L rows of K for substep length h (the u column is left as it is)."""
        k = self.n
        mrh = self.law.rotor_mass / h
        idx = np.arange(k)
        for p in (0, 1):
            cur, prev = p * k, (1 - p) * k
            self._K[p, :, :2 * k] = 0.0
            self._K[p, idx, cur + idx] = -mrh
            self._K[p, idx, prev + idx] = mrh - self._b
        self._Kh = h

    def _substeps_plain(self, n: int, h: float) -> None:
        m, d = self.model, self.data
        if n > 1:
            mujoco.mj_step(m, d, n - 1)
        np.dot(self._J, d.qvel, out=self._t1)
        mujoco.mj_step(m, d)
        np.dot(self._J, d.qvel, out=self._v)
        # F_L = u - m_r dv/dt over the last substep (no friction).
        np.subtract(self._v, self._t1, out=self._t1)
        np.multiply(self._t1, self.law.rotor_mass / h, out=self._t1)
        np.subtract(self._u, self._t1, out=self._fl)

    def _law_first_substep(self) -> int:
        """The friction level of the next substep (the loop's body up to mj_step); returns the
        half of vv that now holds the current leg velocities."""
        d, k = self.data, self.n
        p = self._par ^ 1
        v = self._halves[p]
        np.dot(self._J, d.qvel, out=v)
        np.dot(self._Ks[p], self._vv, out=self._t1)
        np.add(d.efc_force[:k], self._t1, out=self._fl)
        A = self._A
        np.abs(self._fl, out=A[0])
        np.multiply(v, v, out=A[1])
        np.multiply(A, self._C, out=A)
        np.add(A, self._D, out=A)
        np.exp(A[1], out=A[1])
        np.add(A[1], self._one, out=A[1])
        np.multiply(A[0], A[1], out=self._floss)
        return p

    def _substeps_stuck(self, n: int) -> bool:
        """All legs were stuck at the end of the last interval: run the n substeps in MuJoCo
        (one C call) with the level of the first substep held. While the legs stay stuck the
        per-substep law would give the same level (F_L is the static load, v ~ creep, the
        Stribeck factor 1 + g to 1e-6), so this is exact to the creep level. If the legs'
        velocity vector is longer than rig.engine.stuck_velocity_mps at the end, the interval is
        undone and run substep by substep (bit-identical to not trying). Returns whether it was
        accepted."""
        m, d, k = self.model, self.data, self.n
        keep = (d.qpos.copy(), d.qvel.copy(), d.qacc_warmstart.copy(), d.time,
                d.efc_force[:k].copy())
        p = self._law_first_substep()
        mujoco.mj_step(m, d, n)
        np.dot(self._J, d.qvel, out=self._t1)
        if self._t1.dot(self._t1) < self._stuck_v2:
            self._par = p
            self._halves[p][:] = self._t1
            self._K[0, :, 2 * k] = self._u
            self._K[1, :, 2 * k] = self._u
            np.multiply(self._halves[p], self._b, out=self._uf)
            np.subtract(self._uf, d.efc_force[:k], out=self._uf)
            self.stuck_intervals += 1
            return True
        self.stuck_redone += 1
        d.qpos[:], d.qvel[:], d.qacc_warmstart[:], d.time, efc = keep
        self._kinematics()
        d.efc_force[:k] = efc
        return False

    def _substeps_friction(self, n: int) -> None:
        # The hot loop: ten in-place numpy operations on (n,) arrays per substep.
        m, d = self.model, self.data
        step = mujoco.mj_step
        mult, add = np.multiply, np.add
        J, qvel, vv, halves, K = self._J, d.qvel, self._vv, self._halves, self._Ks
        u, fl, t1, one = self._u, self._fl, self._t1, self._one
        A, C, D = self._A, self._C, self._D
        A0, A1 = A[0], A[1]
        floss = self._floss
        k = self.n
        p = self._par
        for j in range(n):
            p ^= 1
            v = halves[p]
            np.dot(J, qvel, out=v)            # leg velocities now (J of the last evaluation)
            # F_L of the last substep: u(j-1) + f_c(j-1) - Fv v(j-1) - m_r (v(j) - v(j-1)) / h,
            # f_c the friction constraint force (MuJoCo's first k constraint rows).
            np.dot(K[p], vv, out=t1)
            add(d.efc_force[:k], t1, out=fl)
            np.abs(fl, out=A0)
            mult(v, v, out=A1)
            mult(A, C, out=A)
            add(A, D, out=A)                  # [Fc(F_L), ln g - (v/vs)^2]
            np.exp(A1, out=A1)
            add(A1, one, out=A1)
            mult(A0, A1, out=floss)           # level = Fc (1 + g exp(-(v/vs)^2))
            step(m, d)
            if j == 0:                        # from now on the last substep ran on this u
                K[0][:, 2 * k] = u
                K[1][:, 2 * k] = u
        self._par = p
        # u_f of the last substep = Fv v - f_c.
        np.multiply(halves[p], self._b, out=self._uf)
        np.subtract(self._uf, d.efc_force[:k], out=self._uf)

    def _advance_torque(self, torque: ArrayLike, dt: float) -> None:
        t = np.asarray(torque, dtype=float).reshape(self.n)
        self._advance(np.multiply(t, self.law.force_per_torque, out=self._tbuf), dt)

    # --- read-outs ---------------------------------------------------------------------------
    def leg_lengths(self) -> F64:
        """(n,) leg lengths, m."""
        return self.data.ten_length.copy()

    def leg_velocities(self) -> F64:
        """(n,) leg velocities, m/s (positive: extending)."""
        return self._vnow.copy()

    def axial_loads(self) -> F64:
        """(n,) F_L as the friction law used it in the last substep: the axial force each leg
        transmitted to its load in the substep before (compression positive), N."""
        return self._fl.copy()

    def friction_forces(self) -> F64:
        """(n,) equivalent friction u_f of the last substep (eq. 1: u = F_L + u_f + m_r y_ddot),
        N; positive when it resists extension."""
        return self._uf.copy()

    def motor_forces(self) -> F64:
        """(n,) the saturated axial motor forces u held over the last interval, N."""
        return self._u.copy()

    def noise_factors(self) -> F64:
        """(n,) the current Coulomb noise factors 1 + noise_fraction x(t)."""
        return np.array(self._noise_factor, dtype=float)

    def energy(self) -> float:
        """Kinetic (platform and reflected rotors) plus gravitational potential energy, J."""
        m, d = self.model, self.data
        keep = self._save()
        mujoco.mj_forward(m, d)
        mujoco.mj_energyPos(m, d)
        mujoco.mj_energyVel(m, d)
        e = float(d.energy[0] + d.energy[1])
        self._restore(keep)
        return e

    def _save(self) -> tuple[Any, ...]:
        """What a side computation (mj_forward, mj_setConst) may overwrite that the next substep
        reads: the state, the solver's warm start and the last friction constraint forces."""
        d = self.data
        efc = d.efc_force[:self.n].copy() if self.friction else None
        return (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), d.time, d.qacc_warmstart.copy(),
                efc)

    def _restore(self, keep: tuple[Any, ...]) -> None:
        m, d = self.model, self.data
        qpos, qvel, ctrl, time, warm, efc = keep
        d.qpos[:], d.qvel[:], d.ctrl[:], d.time = qpos, qvel, ctrl, time
        mujoco.mj_forward(m, d)          # derived quantities (and constraint rows) of the state
        d.qacc_warmstart[:] = warm
        if efc is not None:
            d.efc_force[:self.n] = efc
        return float(d.energy[0] + d.energy[1])
