"""The rig's physical plant (drives.plant) against the controller's model and against physics.

stewart_hil.model is used here only as the independent reference; drives never imports it.
"""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from stewart_hil.config import load_config
from stewart_hil.model import (
    Model,
    coriolis_matrix,
    gravity_vector,
    jacobian,
    jacobian_dot,
    leg_lengths,
    mass_matrix,
)

from drives.plant import CoulombNoise, CylinderLaw, PlatformPlant, SingleCylinderPlant
from drives.plant.platform import euler_to_quat, quat_to_matrix

ROOT = Path(__file__).resolve().parents[1]


def _cfg(*sets):
    return load_config(user_file=None, sets=list(sets))


G = _cfg()["platform"]["gravity_mps2"]


@pytest.fixture(scope="module")
def base_cfg():
    return _cfg()


@pytest.fixture(scope="module")
def quiet_cfg():
    """No Coulomb noise: exact thresholds."""
    return _cfg("rig.friction.noise_fraction=0.0")


# ------------------------------------------------------------------------------------------
# Closed-loop comparison with the controller's model (eq. 4 integrated by numpy RK4).

Q0 = np.array([0.012, -0.008, -0.02, 0.03, -0.02, 0.045])
PHASE = np.arange(6) * 1.0
# Paper-like desired motion (section 4.2: sinusoids of the six DOF, legs well inside the stroke).
QD_AMP = np.array([0.01, 0.01, 0.01, np.radians(1.5), np.radians(1.5), np.radians(1.5)])
QD_FREQ = np.array([0.5, 0.6, 0.7, 0.5, 0.6, 0.8])
# "step": from Q0 at rest to home under a stiff PD plus a 60 N force sinusoid (fast, harsh);
# "track": from home, the PD tracks the legs of the paper-like motion, plus a 20 N sinusoid.
SCENARIOS = {"step": dict(q0=Q0, track=False, kp=8000.0, kd=300.0, amp=60.0),
             "track": dict(q0=np.zeros(6), track=True, kp=20000.0, kd=600.0, amp=20.0)}


class Reference:
    """Eq. (4) with the leg forces u, optionally with the reflected rotor mass m_r of each leg:
    (M + m_r J^T J) q_ddot = J^T u - C q_dot - G - m_r J^T J_dot q_dot."""

    def __init__(self, model, rotor_mass=0.0):
        self.model = model
        self.mr = rotor_mass

    def accel(self, q, qd, u):
        m = self.model
        J = jacobian(m, q)
        M = mass_matrix(m, q)
        rhs = J.T @ u - coriolis_matrix(m, q, qd) @ qd - gravity_vector(m, q)
        if self.mr:
            M = M + self.mr * J.T @ J
            rhs = rhs - self.mr * J.T @ (jacobian_dot(m, q, qd) @ qd)
        return np.linalg.solve(M, rhs)

    def rk4(self, x, u, h):
        def f(s):
            return np.concatenate([s[6:], self.accel(s[:6], s[6:], u)])
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        return x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def _control(model, sc, q, y, yd, t):
    """Leg-space PD around gravity compensation plus a sinusoid (the platform is open-loop
    unstable); the same function of each side's own state."""
    J = jacobian(model, q)
    g1 = np.linalg.solve(J.T, gravity_vector(model, q))
    qd = QD_AMP * np.sin(2 * np.pi * QD_FREQ * t) if sc["track"] else np.zeros(6)
    yref = leg_lengths(model, qd)
    return g1 + sc["kp"] * (yref - y) - sc["kd"] * yd + sc["amp"] * np.sin(2 * np.pi * 1.5 * t
                                                                             + PHASE)


def closed_loop_discrepancy(model, plant, scenario, period, n_sub, duration, rotor_mass=0.0):
    """Max |pose_plant - pose_model| (translation m, rotation rad) over ``duration``; the force
    is computed every ``period`` from each side's own state and held over it; the reference
    takes n_sub RK4 steps per period. Also returns the largest excursion from the start."""
    sc = SCENARIOS[scenario]
    ref = Reference(model, rotor_mass)
    plant.reset(sc["q0"])
    x = np.concatenate([sc["q0"], np.zeros(6)])
    ep = er = travel = 0.0
    for k in range(int(round(duration / period))):
        t = k * period
        up = _control(model, sc, plant.pose(), plant.leg_lengths(), plant.leg_velocities(), t)
        plant.advance_forces(up, period)
        q, qd = x[:6], x[6:]
        um = _control(model, sc, q, leg_lengths(model, q), jacobian(model, q) @ qd, t)
        for _ in range(n_sub):
            x = ref.rk4(x, um, period / n_sub)
        e = plant.pose() - x[:6]
        ep = max(ep, float(np.max(np.abs(e[:3]))))
        er = max(er, float(np.max(np.abs(e[3:]))))
        travel = max(travel, float(np.max(np.abs(x[:6] - sc["q0"]))))
    return ep, er, travel


def test_plant_matches_model_rk4_nominal(base_cfg):
    """(a) friction and rotor inertia off, nominal parameters, both RK4 at 0.25 ms."""
    h = 2.5e-4
    model = Model.from_config(base_cfg, rotor_inertia=False)
    plant = PlatformPlant(base_cfg, friction=False, rotor_inertia=False, integrator="RK4",
                          max_substep=h, nominal=True)
    ep, er, travel = closed_loop_discrepancy(model, plant, "step", h, 1, 0.5)
    print(f"\nRK4 nominal: max error {ep:.3e} m, {er:.3e} rad (motion {travel:.3e})")
    assert travel > 0.01            # the comparison covers real motion
    assert ep <= 1e-9 and er <= 1e-9


def test_plant_matches_model_rk4_rig_mass_offset_and_rotor_inertia(base_cfg):
    """The rig's own mass, inertia and centre-of-mass offset, with the rotors' reflected inertia
    (MuJoCo tendon armature against m_r J^T J in eq. 4)."""
    h = 2.5e-4
    r = base_cfg["rig"]
    law = CylinderLaw.from_config(base_cfg)
    model = Model.from_config(base_cfg, rotor_inertia=False).with_(
        mass=r["mass_kg"], inertia=np.asarray(r["inertia_kgm2"]),
        com=np.asarray(r["com_offset_m"]))
    plant = PlatformPlant(base_cfg, friction=False, rotor_inertia=True, integrator="RK4",
                          max_substep=h)
    assert law.rotor_mass == pytest.approx(25.27, abs=0.01)
    ep, er, travel = closed_loop_discrepancy(model, plant, "step", h, 1, 0.25,
                                             rotor_mass=law.rotor_mass)
    print(f"\nRK4 rig + rotors: max error {ep:.3e} m, {er:.3e} rad")
    assert travel > 0.005
    assert ep <= 1e-9 and er <= 1e-9


def test_plant_default_integrator_discrepancy(base_cfg):
    """(b) the rig's default integrator and substeps at the 1.57 ms period, against RK4.

    Asserted on the paper-like tracking run; the harsh step run is reported (its first-order
    integration error is larger: about 36 um / 0.07 mrad with implicitfast, docs/rig.md)."""
    period = base_cfg["run"]["period_s"]
    model = Model.from_config(base_cfg, rotor_inertia=False)
    plant = PlatformPlant(base_cfg, friction=False, rotor_inertia=False, nominal=True)
    n_sub = math.ceil(period / plant.max_substep)
    # (the step run's largest error is in its first 0.2 s transient)
    res = {sc: closed_loop_discrepancy(model, plant, sc, period, n_sub, dur)
           for sc, dur in (("track", 0.5), ("step", 0.25))}
    for sc, (ep, er, travel) in res.items():
        print(f"\n{plant.integrator} ({n_sub} substeps of {period / n_sub * 1e3:.3f} ms), {sc}: "
              f"max error {ep * 1e6:.3f} um, {er * 1e3:.5f} mrad (excursion {travel:.3f})")
    ep, er, travel = res["track"]
    assert travel > 0.009
    assert ep < 20e-6 and er < 0.02e-3
    assert res["step"][0] < 100e-6 and res["step"][1] < 0.2e-3


# ------------------------------------------------------------------------------------------
# Geometry and conventions.

def test_geometry_matches_model_at_random_poses(base_cfg):
    model = Model.from_config(base_cfg)
    plant = PlatformPlant(base_cfg, friction=False)
    assert plant.home_height == pytest.approx(model.home_height, abs=1e-14)
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-1, 1, 6) * [0.05, 0.05, 0.04, 0.12, 0.12, 0.15]
        plant.reset(q)
        np.testing.assert_allclose(plant.pose(), q, atol=1e-14)
        np.testing.assert_allclose(plant.leg_lengths(), leg_lengths(model, q), atol=1e-14)
        qd = rng.uniform(-1, 1, 6) * [0.1, 0.1, 0.1, 0.5, 0.5, 0.5]
        plant.reset(q, velocity=qd)
        np.testing.assert_allclose(plant.pose_velocity(), qd, atol=1e-13)
        np.testing.assert_allclose(plant.leg_velocities(), jacobian(model, q) @ qd, atol=1e-13)


def test_joint_error_displaces_the_joints_within_the_tolerance(base_cfg):
    cfg = _cfg("rig.joint_error_m=0.001")
    a, b = PlatformPlant(cfg, friction=False), PlatformPlant(cfg, friction=False)
    nominal = PlatformPlant(base_cfg, friction=False)
    for arr in ("base", "top"):
        d = getattr(a, arr) - getattr(nominal, arr)
        assert 1e-4 < np.max(np.abs(d)) <= 0.001
        np.testing.assert_array_equal(getattr(a, arr), getattr(b, arr))     # seeded
    assert np.max(np.abs(a.leg_lengths() - nominal.leg_lengths())) > 1e-4
    np.testing.assert_array_equal(PlatformPlant(cfg, nominal=True).base, nominal.base)


def test_quaternion_convention():
    a = np.array([0.3, -0.2, 0.5])
    cx, sx, cy, sy, cz, sz = (np.cos(a[0]), np.sin(a[0]), np.cos(a[1]), np.sin(a[1]),
                              np.cos(a[2]), np.sin(a[2]))
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    np.testing.assert_allclose(quat_to_matrix(euler_to_quat(a)), Rx @ Ry @ Rz, atol=1e-15)


def test_initial_pose_from_config_in_degrees(base_cfg):
    cfg = _cfg("rig.initial_pose=[0.0, 0.0, -0.05, 1.0, 0.0, 2.0]")
    plant = PlatformPlant(cfg)
    np.testing.assert_allclose(plant.pose(), [0, 0, -0.05, np.radians(1.0), 0, np.radians(2.0)],
                               atol=1e-12)


def test_drives_never_imports_the_controller_model():
    for path in (ROOT / "drives").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            for name in names:
                assert not name.startswith("stewart_hil.model"), f"{path} imports {name}"


# ------------------------------------------------------------------------------------------
# (c) Energy.

@pytest.mark.parametrize("rotor_inertia", [False, True])
def test_energy_conserved_without_gravity_friction_input(rotor_inertia):
    cfg = _cfg("platform.gravity_mps2=0.0")
    plant = PlatformPlant(cfg, friction=False, rotor_inertia=rotor_inertia, integrator="RK4")
    # slow enough that no leg reaches an end stop (a stop would dissipate) within 2 s
    plant.reset([0.01, 0.0, -0.01, 0.02, -0.01, 0.03],
                velocity=[0.01, -0.006, 0.008, 0.04, -0.03, 0.05])
    e0 = plant.energy()
    assert e0 > 1e-3
    drift = 0.0
    for _ in range(20):
        for _ in range(64):
            plant.advance_forces(np.zeros(6), 1.5625e-3)
        drift = max(drift, abs(plant.energy() - e0) / e0)
    assert plant.t == pytest.approx(2.0)
    assert np.max(np.abs(plant.pose_velocity())) > 0.005   # still moving
    assert plant.data.nefc == 0                             # never touched a stop
    print(f"\nenergy drift over 2 s (RK4, rotor inertia {rotor_inertia}): {drift:.2e}")
    assert drift <= 1e-6


def test_energy_counts_the_rotors_and_gravity(base_cfg):
    """E = 1/2 qd' M qd + 1/2 m_r |y_dot|^2 + m g z_com, by hand."""
    plant = PlatformPlant(base_cfg, friction=False, rotor_inertia=True)
    q = np.array([0.01, -0.02, 0.015, 0.05, -0.03, 0.02])
    qd = np.array([0.05, -0.03, 0.04, 0.4, -0.3, 0.5])
    plant.reset(q, velocity=qd)
    model = Model.from_config(base_cfg).with_(
        mass=base_cfg["rig"]["mass_kg"], inertia=np.asarray(base_cfg["rig"]["inertia_kgm2"]),
        com=np.asarray(base_cfg["rig"]["com_offset_m"]))
    yd = jacobian(model, q) @ qd
    R = quat_to_matrix(euler_to_quat(q[3:]))
    z_com = q[2] + (R @ model.com)[2]
    e = (0.5 * qd @ mass_matrix(model, q) @ qd + 0.5 * plant.law.rotor_mass * yd @ yd
         + model.mass * base_cfg["platform"]["gravity_mps2"] * z_com)
    assert plant.energy() == pytest.approx(e, rel=1e-12, abs=1e-12)


# ------------------------------------------------------------------------------------------
# (d) Stick-slip.

def _run(plant, force, seconds, period=1.57e-3):
    xs, vs = [], []
    for _ in range(int(round(seconds / period))):
        plant.advance_forces(force, period)
        xs.append(plant.leg_lengths())
        vs.append(plant.leg_velocities())
    return np.array(xs), np.array(vs)


def test_single_cylinder_weight_backdrives_the_screw(quiet_cfg):
    """25 kg (245 N) exceeds the breakaway at that load (175 N): unpowered, the weight sinks."""
    plant = SingleCylinderPlant(quiet_cfg)
    W = plant.weight_kg * G
    assert W > plant.law.breakaway(W)[0]
    xs, _ = _run(plant, [0.0], 0.1)
    assert xs[-1, 0] < xs[0, 0] - 1e-3


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_single_cylinder_holds_below_breakaway_and_slips_above(quiet_cfg, sign):
    plant = SingleCylinderPlant(quiet_cfg)
    W = plant.weight_kg * G
    brk = float(plant.law.breakaway(W)[0])
    # Below: the net driving force u - W is 97 % of breakaway, held for 2 s.
    plant.reset()
    plant.advance_forces([W], 1.57e-3)
    x0 = plant.leg_lengths()[0]
    xs, vs = _run(plant, [W + sign * 0.97 * brk], 2.0)
    creep = np.max(np.abs(xs[:, 0] - x0))
    print(f"\nsingle cylinder, net force {sign * 0.97 * brk:+.1f} N for 2 s: moved {creep:.2e} m, "
          f"max |v| {np.max(np.abs(vs)):.2e} m/s")
    # the friction constraint is soft: creep (1-d)/d a0 tc/2 = 0.085 um/s here (docs/rig.md)
    assert creep < 4e-7
    assert np.max(np.abs(vs)) < 2e-7         # no chattering, no slip at the force step
    assert plant.axial_loads()[0] == pytest.approx(W, abs=0.1)
    # the friction holds the net force exactly, with no sign noise
    assert plant.friction_forces()[0] == pytest.approx(sign * 0.97 * brk, rel=1e-6)
    # Above: 103 % of breakaway moves it (millimetres within half a second).
    xs, vs = _run(plant, [W + sign * 1.03 * brk], 0.5)
    assert sign * (xs[-1, 0] - x0) > 2e-3
    assert sign * vs[-1, 0] > 0.0


def test_platform_leg_holds_below_breakaway_and_slips_above(quiet_cfg):
    plant = PlatformPlant(quiet_cfg)          # rig.initial_pose, held by friction
    _run(plant, np.zeros(6), 0.05)
    FL = plant.axial_loads()
    assert np.all(FL > 30.0)                  # the legs carry the platform
    brk = plant.law.breakaway(FL)
    assert np.all(FL < brk)                   # ... and friction alone holds it
    q0, y0 = plant.pose(), plant.leg_lengths()
    push = FL.copy()
    push[0] += 0.95 * brk[0]
    push[3] -= 0.95 * brk[3]
    xs, vs = _run(plant, push, 1.0)
    print(f"\nplatform, legs 1/4 at +-95 % of breakaway for 1 s: moved "
          f"{np.max(np.abs(xs - y0)):.2e} m, pose {np.max(np.abs(plant.pose() - q0)):.2e}")
    assert np.max(np.abs(xs - y0)) < 4e-7
    assert np.max(np.abs(vs)) < 2e-7
    # Above breakaway on leg 1 only: leg 1 slides, the other five stay stuck (the platform has
    # one degree of freedom left), so only leg 1 changes length.
    push = plant.axial_loads()
    brk = plant.law.breakaway(push)
    push[0] += 1.05 * brk[0]
    xs, vs = _run(plant, push, 0.3)
    assert xs[-1, 0] - y0[0] > 1e-3
    assert np.max(np.abs(xs[-1, 1:] - y0[1:])) < 1e-6


def test_stuck_leg_friction_is_smooth(base_cfg):
    """With the Coulomb noise on, a held leg's friction force follows the load smoothly: no
    sign flips and no velocity noise at rest."""
    plant = PlatformPlant(base_cfg)
    _, vs = _run(plant, np.zeros(6), 1.0)
    uf = []
    for _ in range(100):
        plant.advance_forces(np.zeros(6), 1.57e-3)
        uf.append(plant.friction_forces())
    uf = np.array(uf)
    assert np.all(uf < 0.0)                   # resists the collapse, never flips
    assert np.max(np.abs(np.diff(uf, axis=0))) < 0.05
    assert np.max(np.abs(vs)) < 1e-6


# ------------------------------------------------------------------------------------------
# (e) The friction law at steady velocity.

def _steady_velocity(cfg, idx, W, net):
    """Solve net = Fc(W) (1 + g exp(-(v/vs)^2)) sgn(v) + Fv v for v, from the config numbers."""
    f = cfg["rig"]["friction"]
    s = f["spread"][idx]
    fc = (f["coulomb_offset_n"] + f["coulomb_load_slope"] * W) * s
    fv = f["viscous_ns_per_m"] * s

    def law(v):
        return np.sign(v) * fc * (1 + f["stribeck_gain"] * np.exp(-(v / f["stribeck_velocity_mps"])
                                                                  ** 2)) + fv * v

    lo, hi = (1e-6, 1.0) if net > 0 else (-1.0, -1e-6)
    for _ in range(100):                      # the law increases with v here (|v| >> vs)
        mid = 0.5 * (lo + hi)
        if law(mid) < net:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi), law


@pytest.mark.parametrize("weight,target,start", [(10.0, 0.04, 0.70), (40.0, 0.04, 0.70),
                                                 (40.0, -0.05, 0.92), (25.0, 0.1, 0.66)])
def test_friction_law_at_steady_velocity(quiet_cfg, weight, target, start):
    plant = SingleCylinderPlant(quiet_cfg)
    plant.set_weight(weight)
    W = weight * G
    idx = plant.cylinder_index
    f = quiet_cfg["rig"]["friction"]
    s = f["spread"][idx]
    fc = (f["coulomb_offset_n"] + f["coulomb_load_slope"] * W) * s
    net = np.sign(target) * fc + f["viscous_ns_per_m"] * s * target
    v_pred, law = _steady_velocity(quiet_cfg, idx, W, net)
    plant.reset(start, velocity=target)      # below breakaway: start it moving
    duration = min(2.5, 0.2 / abs(target))
    _, vs = _run(plant, [W + net], duration)
    v = vs[-1, 0]
    assert v == pytest.approx(v_pred, rel=5e-3)
    assert plant.friction_forces()[0] == pytest.approx(law(v), abs=0.3)
    assert plant.axial_loads()[0] == pytest.approx(W, abs=0.5)


def test_friction_law_with_noise_stays_within_the_noise(base_cfg):
    plant = SingleCylinderPlant(base_cfg)
    W = plant.weight_kg * G
    f = base_cfg["rig"]["friction"]
    s = f["spread"][plant.cylinder_index]
    fc = (f["coulomb_offset_n"] + f["coulomb_load_slope"] * W) * s
    fv = f["viscous_ns_per_m"] * s
    plant.reset(0.66, velocity=0.1)
    dev = []
    for k in range(int(2.5 / 1.57e-3)):
        plant.advance_forces([W + fc + fv * 0.1], 1.57e-3)
        if plant.t > 1.5:
            v = plant.leg_velocities()[0]
            dev.append(plant.friction_forces()[0] - (fc + fv * v))
    dev = np.array(dev)
    assert np.max(np.abs(dev)) < 4 * f["noise_fraction"] * fc
    assert np.std(dev) > 0.0


def test_coulomb_noise_is_deterministic_and_independent_of_chunking(base_cfg):
    law = CylinderLaw.from_config(base_cfg)
    a, b = CoulombNoise(law), CoulombNoise(law)
    ts = np.linspace(0, 20, 801)
    va = np.array([a.value(t) for t in ts])
    vb = np.array([b.value(t) for t in ts[::-1]])[::-1]
    np.testing.assert_array_equal(va, vb)
    assert abs(np.std(va) - 1.0) < 0.5
    # slowly varying: neighbours 25 ms apart are strongly correlated (exp(-0.05) for 0.5 s)
    lag1 = np.mean(va[1:] * va[:-1]) / np.mean(va * va)
    assert lag1 > 0.9
    assert np.max(np.abs(np.corrcoef(va.T) - np.eye(6))) < 0.6     # legs independent
    # the single rig carrying cylinder i sees the platform leg i's noise
    one = CoulombNoise(CylinderLaw.from_config(base_cfg, [2]))
    np.testing.assert_array_equal([one.value(t)[0] for t in ts], va[:, 2])


def test_plant_is_deterministic(base_cfg):
    def run():
        p = PlatformPlant(base_cfg)
        for k in range(300):
            p.advance(0.05 * np.sin(0.01 * k + np.arange(6)), 1.57e-3)
        return p.pose(), p.friction_forces()
    (q1, f1), (q2, f2) = run(), run()
    np.testing.assert_array_equal(q1, q2)
    np.testing.assert_array_equal(f1, f2)


def _stick_slip_run(plant):
    """Held, pushed past breakaway on two legs, released: stuck and sliding intervals."""
    _run(plant, np.zeros(6), 0.1)
    FL = plant.axial_loads()
    brk = plant.law.breakaway(FL)
    push = FL.copy()
    push[[1, 4]] += 1.1 * brk[[1, 4]]
    xs1, _ = _run(plant, push, 0.05)
    xs2, _ = _run(plant, FL, 0.2)
    xs3, _ = _run(plant, np.zeros(6), 0.1)
    return np.concatenate([xs1, xs2, xs3])


def test_all_stuck_shortcut_matches_the_substep_loop(base_cfg):
    fast, slow = PlatformPlant(base_cfg), PlatformPlant(base_cfg)
    slow.stuck_shortcut = False
    xf, xs = _stick_slip_run(fast), _stick_slip_run(slow)
    assert fast.stuck_intervals > 100 and fast.stuck_redone >= 1 and slow.stuck_intervals == 0
    assert np.ptp(xs[:, 1]) > 2e-4                       # legs 2 and 5 really slid
    np.testing.assert_allclose(xf, xs, atol=1e-9)
    np.testing.assert_allclose(fast.pose(), slow.pose(), atol=1e-9)
    np.testing.assert_allclose(fast.friction_forces(), slow.friction_forces(), atol=1e-3)


def test_readouts_do_not_disturb_the_physics(base_cfg):
    a, b = PlatformPlant(base_cfg), PlatformPlant(base_cfg)
    for k in range(200):
        tq = 0.06 * np.sin(0.02 * k + np.arange(6))
        a.advance(tq, 1.57e-3)
        b.advance(tq, 1.57e-3)
        b.energy()
        b.pose_velocity()
    np.testing.assert_array_equal(a.pose(), b.pose())


# ------------------------------------------------------------------------------------------
# (f) End stops, saturation, payload.

def test_end_stops_hold_single(quiet_cfg):
    plant = SingleCylinderPlant(quiet_cfg)
    lo, hi = plant.stop_min, plant.stop_max
    peak = plant.law.peak_torque
    plant.reset(0.9)
    xs, _ = _run(plant, [plant.law.peak_force], 0.4)
    assert xs.max() < hi + 1e-3               # impact at several m/s: < 1 mm overshoot
    assert xs[-1, 0] == pytest.approx(hi, abs=1e-4)
    for _ in range(100):
        plant.advance([10 * peak], 1.57e-3)   # saturated at the peak torque
    assert plant.motor_forces()[0] == pytest.approx(plant.law.peak_force)
    assert plant.leg_lengths()[0] == pytest.approx(hi, abs=1e-4)
    xs, _ = _run(plant, [-plant.law.peak_force], 0.4)
    assert xs.min() > lo - 1e-3
    assert xs[-1, 0] == pytest.approx(lo, abs=1e-4)


def test_end_stops_hold_platform(quiet_cfg):
    plant = PlatformPlant(quiet_cfg)
    xs, _ = _run(plant, np.full(6, 0.5 * plant.law.peak_force), 0.5)
    assert xs.max() < plant.stop_max + 1e-3
    np.testing.assert_allclose(xs[-1], plant.stop_max, atol=2e-4)


def test_torque_to_force_uses_the_screw_lead(base_cfg):
    law = CylinderLaw.from_config(base_cfg)
    P = base_cfg["cylinder"]["screw_lead_m"]
    np.testing.assert_allclose(law.motor_force([0.5, -0.5]), [2 * np.pi * 0.5 / P,
                                                              -2 * np.pi * 0.5 / P])
    peak = base_cfg["cylinder"]["motor"]["peak_torque_nm"]
    np.testing.assert_allclose(law.motor_force([100.0]), [2 * np.pi * peak / P])
    D = base_cfg["cylinder"]["nut_diameter_m"]
    assert law.friction_factor == pytest.approx(math.sqrt(math.pi ** 2 * D ** 2 + P ** 2) / P)


def test_set_payload_changes_the_static_loads(quiet_cfg):
    plant = PlatformPlant(quiet_cfg)
    m = quiet_cfg["rig"]["mass_kg"]

    def vertical_support():
        _run(plant, np.zeros(6), 0.1)
        q = plant.pose()
        R = quat_to_matrix(euler_to_quat(q[3:]))
        legs = q[:3] + plant.top @ R.T - plant.base
        n = legs / np.linalg.norm(legs, axis=1)[:, None]
        return float(plant.axial_loads() @ n[:, 2])

    assert vertical_support() == pytest.approx(m * G, rel=1e-4)
    plant.set_payload(5.0, [0.05, 0.0, 0.02])
    assert plant.payload[0] == 5.0
    assert vertical_support() == pytest.approx((m + 5.0) * G, rel=1e-4)
    assert float(plant.model.body_mass[1]) == pytest.approx(m + 5.0)
