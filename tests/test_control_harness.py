"""A small closed-loop test harness for the control laws (test code, not a shipped simulator).

The plant is the project's own numpy rigid-body model with "true" parameters that differ from the
controller's nominal ones (mass, inertia, centre of mass), per-leg load-dependent Coulomb +
viscous friction with a low-speed bump and Karnopp stiction, integrated with RK4 at T/8. The
configuration-dependent joint-space matrices M1, C1, G1 (and J) are evaluated once per control
period at the current state and held over its eight RK4 substeps (they change by ~1e-4 relative
over 1.57 ms here); friction and stiction are evaluated at every stage. Measurements are the leg
lengths quantised to encoder counts; commands are quantised to the drive's per-mille torque steps
and act one period late (cyclic synchronous torque: the target latched after SYNC k acts from
SYNC k+1). The runs are the controller's real cycle: y_k -> update(k, y_k) -> u_k.

The other test files import :class:`NumpyPlant` and :func:`run_closed_loop` from here.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.model import Model, forward_kinematics, inverse_kinematics, joint_space_terms
from stewart_hil.units import Scaling

F64 = np.ndarray


@dataclass
class PlantFriction:
    """Per leg: Fc = (offset + slope |F_L|) * spread * (1 + bump exp(-(v/v_s)^2)), Fv = viscous
    * spread; static friction Fc(v=0) inside the Karnopp band |v| < v_stick."""

    offset: float = 94.0
    slope: float = 0.204
    viscous: float = 142.8
    spread: F64 = field(default_factory=lambda: np.ones(6))
    bump: float = 0.0
    v_s: float = 0.004
    v_stick: float = 1e-4


class NumpyPlant:
    def __init__(self, model: Model, friction: PlantFriction, period: float, *, substeps: int = 8,
                 delay: int = 1, scaling: Scaling | None = None, quantise: bool = True) -> None:
        self.m = model
        self.fr = friction
        self.T = period
        self.n = substeps
        self.delay = delay
        self.scaling = scaling
        self.quantise = quantise
        self.ma = np.asarray(model.actuator_mass, float)
        self.reset(np.zeros(6))

    def reset(self, q0: F64) -> None:
        self.q = np.asarray(q0, float).copy()
        ik = inverse_kinematics(self.m, self.q)
        self.y = ik.lengths.copy()
        self.yd = np.zeros(6)
        self.ydd = np.zeros(6)
        self.queue = [np.zeros(6) for _ in range(self.delay)]
        self.t = 0.0
        self.fc = np.full(6, self.fr.offset)
        self.fv = np.full(6, self.fr.viscous)

    def measure(self) -> F64:
        if self.scaling is None or not self.quantise:
            return self.y.copy()
        return self.scaling.counts_to_length(self.scaling.length_to_counts(self.y))

    def _friction(self, v: F64, fc: F64, fv: F64) -> tuple[F64, F64]:
        fr = self.fr
        level = fc * (1.0 + fr.bump * np.exp(-(v / fr.v_s) ** 2)) if fr.bump else fc
        return level, np.sign(v) * level + fv * v

    def _accel(self, yd: F64, u: F64, A: F64, C1: F64, G1: F64, fc: F64, fv: F64,
               dt: float) -> F64:
        r = u - C1 @ yd - G1
        level, f = self._friction(yd, fc, fv)
        stuck = np.abs(yd) < self.fr.v_stick
        if not stuck.any():
            return A @ (r - f)
        Ar = A @ r
        for _ in range(7):
            S = np.flatnonzero(stuck)
            N = np.flatnonzero(~stuck)
            AS = A[S]
            # A_SS f_S = (A r)_S - A_SN f_N + yd_S / dt  gives  ydd_S = -yd_S / dt
            rhs = Ar[S] + yd[S] / dt
            if N.size:
                rhs -= AS[:, N] @ f[N]
            f_S = np.linalg.solve(AS[:, S], rhs)
            over = np.abs(f_S) > level[S]
            if not over.any():
                f[S] = f_S
                break
            # break free: slipping friction at the static level, against the would-be force
            j = S[over]
            f[j] = np.sign(f_S[over]) * level[j]
            stuck[j] = False
            if not stuck.any():
                break
        return A @ (r - f)

    def advance(self, u_cmd: F64) -> None:
        """Apply the command queued one period ago over [t, t + T]; queue ``u_cmd``."""
        u_cmd = np.asarray(u_cmd, float)
        if self.scaling is not None and self.quantise:
            u_cmd = self.scaling.permille_to_force(self.scaling.force_to_permille(u_cmd))
        self.queue.append(u_cmd)
        u = self.queue.pop(0)
        qd = np.linalg.solve(self._J, self.yd) if hasattr(self, "_J") else np.zeros(6)
        terms = joint_space_terms(self.m, self.q, qd)
        M1, C1, G1 = terms.M1, terms.C1, terms.G1
        self._J = terms.J
        A = np.linalg.inv(M1)
        load = np.abs(G1 + (M1 - np.diag(self.ma)) @ self.ydd + C1 @ self.yd)
        fr = self.fr
        fc = (fr.offset + fr.slope * load) * fr.spread
        fv = fr.viscous * fr.spread
        self.fc, self.fv = fc, fv          # this period's true friction levels (for tests)
        h = self.T / self.n
        y, v = self.y.copy(), self.yd.copy()
        for _ in range(self.n):
            a1 = self._accel(v, u, A, C1, G1, fc, fv, h)
            v2 = v + 0.5 * h * a1
            a2 = self._accel(v2, u, A, C1, G1, fc, fv, h)
            v3 = v + 0.5 * h * a2
            a3 = self._accel(v3, u, A, C1, G1, fc, fv, h)
            v4 = v + h * a3
            a4 = self._accel(v4, u, A, C1, G1, fc, fv, h)
            y = y + h * (v + 2 * v2 + 2 * v3 + v4) / 6.0
            v = v + h * (a1 + 2 * a2 + 2 * a3 + a4) / 6.0
        self.ydd = (v - self.yd) / self.T
        self.y, self.yd = y, v
        fk = forward_kinematics(self.m, self.y, self.q, tol=1e-11)
        assert fk.ok, fk.reason
        self.q = fk.q
        self.t += self.T


def rig_model(cfg, *, nominal: bool = False) -> Model:
    """The harness's true platform: the config's rig section (mass, inertia, CoM) unless
    ``nominal``; the nominal rotor inertia in both."""
    m = Model.from_config(cfg)
    if nominal:
        return m
    r = cfg["rig"]
    return m.with_(mass=r["mass_kg"], inertia=np.asarray(r["inertia_kgm2"], float),
                   com=np.asarray(r["com_offset_m"], float))


def rig_friction(cfg, *, nominal: bool = False) -> PlantFriction:
    if nominal:
        f = cfg["cylinder"]["friction"]
        return PlantFriction(f["coulomb_offset_n"], f["coulomb_load_slope"],
                             f["viscous_ns_per_m"])
    f = cfg["rig"]["friction"]
    return PlantFriction(f["coulomb_offset_n"], f["coulomb_load_slope"], f["viscous_ns_per_m"],
                         np.asarray(f["spread"], float), f["stribeck_gain"],
                         f["stribeck_velocity_mps"])


@dataclass
class RunResult:
    t: F64
    q: F64          # true pose per cycle
    q_d: F64
    y: F64
    y_d: F64
    u: F64
    fc: F64
    fl: F64
    status: F64
    window: F64

    def task_error(self) -> F64:
        """q - q_d (N, 6) in m and rad."""
        return self.q - self.q_d

    def max_abs(self, dof: int) -> float:
        return float(np.max(np.abs(self.task_error()[self.window, dof])))


def run_closed_loop(ctrl, table, plant: NumpyPlant, q0: F64 | None = None,
                    n: int | None = None) -> RunResult:
    plant.reset(table.q_d[0] if q0 is None else q0)
    n = len(table) if n is None else n
    y0 = plant.measure()
    ctrl.reset(table, y0=y0)
    out = {k: np.empty((n, 6)) for k in ("q", "y", "u", "fc", "fl")}
    status = np.empty(n)
    for k in range(n):
        y = plant.measure()
        u = ctrl.update(k, y)
        rec = ctrl.record()
        out["q"][k] = plant.q
        out["y"][k] = y
        out["u"][k] = u
        out["fc"][k] = rec["Fc_hat"]
        out["fl"][k] = rec["F_L_hat"]
        status[k] = ctrl.status
        plant.advance(u)
    return RunResult(table.t[:n], out["q"], table.q_d[:n], out["y"], table.y_d[:n], out["u"],
                     out["fc"], out["fl"], status, table.window[:n])


# --------------------------------------------------------------------------------------------
# Tests of the harness itself (it must be a faithful plant for the law tests to mean anything).


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_plant_holds_still_under_gravity_compensation_and_static_friction(cfg):
    """At home with u = G1 (and friction able to hold 100 N) nothing moves."""
    m = rig_model(cfg, nominal=True)
    plant = NumpyPlant(m, rig_friction(cfg, nominal=True), 0.00157,
                       scaling=Scaling.from_config(cfg), quantise=False)
    G1 = joint_space_terms(m, np.zeros(6), np.zeros(6)).G1
    for _ in range(50):
        plant.advance(G1 + 30.0)      # 30 N more than gravity: below the ~103 N breakaway
    assert np.max(np.abs(plant.yd)) < 1e-4
    assert np.max(np.abs(plant.y - 0.8)) < 1e-6


def test_plant_frictionless_matches_forward_dynamics(cfg):
    """Without friction, one period of the harness equals a fine integration of eq. (6)."""
    from stewart_hil.model.dynamics import forward_dynamics

    m = rig_model(cfg, nominal=True).with_(actuator_mass=np.zeros(6))
    T = 0.00157
    plant = NumpyPlant(m, PlantFriction(0.0, 0.0, 0.0), T, delay=0, quantise=False)
    u = joint_space_terms(m, np.zeros(6), np.zeros(6)).G1 + np.array([5, -3, 2, 0, 1, -4.0])
    for _ in range(10):
        plant.advance(u)
    # reference: task-space forward dynamics, RK4 with 20 steps per period
    x = np.zeros(12)
    h = T / 20

    def f(x):
        return np.concatenate([x[6:], forward_dynamics(m, x[:6], x[6:], u)])

    for _ in range(200):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6.0
    # the harness holds M1, C1, G1 over a period: agreement to 3e-4 of the motion (measured 1e-4)
    assert np.max(np.abs(plant.q - x[:6])) < 3e-4 * np.max(np.abs(x[:6]))
    assert np.max(np.abs(plant.q - x[:6])) > 0.0


def test_plant_breaks_free_above_static_friction(cfg):
    m = rig_model(cfg, nominal=True)
    plant = NumpyPlant(m, rig_friction(cfg, nominal=True), 0.00157, quantise=False)
    G1 = joint_space_terms(m, np.zeros(6), np.zeros(6)).G1
    for _ in range(50):
        plant.advance(G1 + 200.0)     # well above the ~103 N Coulomb level: all legs extend
    assert np.all(plant.yd > 1e-3)
