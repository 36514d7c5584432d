"""Benchmark of the platform model (stewart_hil.model) and the rig plant (drives.plant).

Prints ONE JSON object (tools/bench/README.md). Times are medians of a few repeats
(time.perf_counter); the plant's real-time factor is also given on process CPU time, which is
what the plant costs when the machine is shared (wall-clock figures on a busy 2-core machine are
lower).

- ``plant_realtime_factor``: simulated / wall time of the platform plant with friction at the
  control period under a leg-space PD (goal >= 10, stretch 20: issue 2).
- ``ik_jacobian_us``, ``mcg_us``: one IK + Jacobian, one M/C/G evaluation.
- ``fk_solves_per_s``: ``forward_kinematics`` warm-started from the previous solution along a
  paper-like trajectory (goal >= 5000: issue 2); ``fk_tracker_solves_per_s``: the same lengths
  through ``ForwardKinematicsTracker`` (what the run loop uses). ``fk_failures`` /
  ``fk_tracker_failures``: solves that did not converge; ``fk_max_pose_error`` /
  ``fk_tracker_max_pose_error``: the largest |q - q_true| (m and rad alike) against the poses
  the lengths were made from (goal for ``forward_kinematics`` <= 1e-9: issue 2, FK(IK(q)) =
  q); ``fk_tracker_max_residual_m``: the largest |legs(q) - lengths| of the tracker's poses
  (goal <= its tolerance, 1e-10 m as the loop sets it).
- ``precompute_60s_s``: ``joint_space_terms`` of a 60 s trajectory at 1.57 ms in one call (goal
  <= 2 s: issue 2).
- ``plant_vs_model_max_error_m`` / ``_rad``: the rig's default integrator against a numpy RK4
  of the controller's model in a closed loop over 0.5 s, friction and rotor inertia off (goal
  <= 20 um / 0.02 mrad: issue 2).

``--smoke``: the same measurements, shorter (0.25 s of plant, 300 calls / FK solves, 2 repeats;
the 60 s precompute and the 0.5 s plant-vs-model run are kept whole); about 4 s.

    .venv/bin/python tools/bench/model.py [--smoke]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _verdict import Verdict

from drives.plant import PlatformPlant
from stewart_hil.config import load_config
from stewart_hil.model import (
    ForwardKinematicsTracker,
    Model,
    coriolis_matrix,
    forward_kinematics,
    gravity_vector,
    inverse_kinematics,
    jacobian,
    joint_space_terms,
    leg_lengths,
    mass_matrix,
)

#: the run loop's tracker settings (stewart_hil/runtime/loop.py)
FK_TRACKER_TOL = 1e-10

# A paper-like desired motion (section 4.2: sinusoids of the six DOF).
QD_AMP = np.array([0.01, 0.01, 0.01, math.radians(1.5), math.radians(1.5), math.radians(1.5)])
QD_FREQ = np.array([0.5, 0.6, 0.7, 0.5, 0.6, 0.8])
PHASE = np.arange(6) * 1.0


def trajectory(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    w = 2 * np.pi * QD_FREQ
    return QD_AMP * np.sin(w * t[:, None]), QD_AMP * w * np.cos(w * t[:, None])


def per_call_us(fn, n: int, repeats: int) -> float:
    fn()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        runs.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(runs)


# --- the plant ---------------------------------------------------------------------------------

def plant_speed(cfg, model, seconds: float, repeats: int, **kw) -> dict:
    """Platform + six cylinders at the control period, driven through their motor torques by a
    leg-space PD that tracks the paper-like motion around the static loads, with the nominal
    friction compensated on the desired leg velocity (the legs slide, and stick at reversals).
    Only the plant's calls are timed: advance + leg_lengths + leg_velocities per period."""
    period = cfg["run"]["period_s"]
    n = int(round(seconds / period))
    t = np.arange(n) * period
    qs, qds = trajectory(t)
    yref = leg_lengths(model, qs)
    ydref = np.einsum("nij,nj->ni", jacobian(model, qs), qds)
    g1 = joint_space_terms(model, np.zeros(6), np.zeros(6)).G1
    f = cfg["cylinder"]["friction"]
    ff = (g1 + np.sign(ydref) * (f["coulomb_offset_n"] + f["coulomb_load_slope"] * np.abs(g1))
          + f["viscous_ns_per_m"] * ydref)
    fpt = 2 * np.pi / cfg["cylinder"]["screw_lead_m"]
    kp, kd = 2.0e4, 2.0e3
    plant = PlatformPlant(cfg, **kw)
    walls, cpus = [], []
    stuck = 0
    for _ in range(repeats):
        plant.reset(np.zeros(6))
        y, yd = plant.leg_lengths(), plant.leg_velocities()
        wall = cpu = 0.0
        for k in range(n):
            torque = (ff[k] + kp * (yref[k] - y) + kd * (ydref[k] - yd)) / fpt
            w0, c0 = time.perf_counter(), time.process_time()
            plant.advance(torque, period)
            y = plant.leg_lengths()
            yd = plant.leg_velocities()
            wall += time.perf_counter() - w0
            cpu += time.process_time() - c0
            stuck += int(np.sum(np.abs(yd) < 1e-5))
        walls.append(wall)
        cpus.append(cpu)
    sim = n * period
    return {"realtime_factor": sim / statistics.median(walls),
            "realtime_factor_cpu": sim / max(statistics.median(cpus), 1e-9),
            "us_per_period": statistics.median(walls) / n * 1e6,
            "stuck_leg_fraction": stuck / (6 * n * repeats),
            "all_stuck_interval_fraction": plant.stuck_intervals / (n * repeats),
            "substeps_per_period": math.ceil(period / plant.max_substep * (1 - 1e-12)),
            "integrator": plant.integrator}


def _control(model, q, y, yd, t, kp=2.0e4, kd=600.0, amp=20.0):
    J = jacobian(model, q)
    g1 = np.linalg.solve(J.T, gravity_vector(model, q))
    yref = leg_lengths(model, QD_AMP * np.sin(2 * np.pi * QD_FREQ * t))
    return g1 + kp * (yref - y) - kd * yd + amp * np.sin(2 * np.pi * 1.5 * t + PHASE)


def _accel(model, q, qd, u):
    J = jacobian(model, q)
    rhs = J.T @ u - coriolis_matrix(model, q, qd) @ qd - gravity_vector(model, q)
    return np.linalg.solve(mass_matrix(model, q), rhs)


def plant_vs_model(cfg, seconds: float) -> tuple[float, float]:
    """The rig's default integrator (friction and rotor inertia off, nominal parameters) against
    a numpy RK4 of eq. (4) with the same substeps, in the paper-like closed loop of
    tests/test_plant.py ("track"). Returns the max pose errors (m, rad)."""
    period = cfg["run"]["period_s"]
    model = Model.from_config(cfg, rotor_inertia=False)
    plant = PlatformPlant(cfg, friction=False, rotor_inertia=False, nominal=True)
    n_sub = math.ceil(period / plant.max_substep * (1 - 1e-12))
    h = period / n_sub
    plant.reset(np.zeros(6))
    x = np.zeros(12)

    def f(s, u):
        return np.concatenate([s[6:], _accel(model, s[:6], s[6:], u)])

    ep = er = 0.0
    for k in range(int(round(seconds / period))):
        t = k * period
        plant.advance_forces(_control(model, plant.pose(), plant.leg_lengths(),
                                      plant.leg_velocities(), t), period)
        q, qd = x[:6], x[6:]
        u = _control(model, q, leg_lengths(model, q), jacobian(model, q) @ qd, t)
        for _ in range(n_sub):
            k1 = f(x, u)
            k2 = f(x + 0.5 * h * k1, u)
            k3 = f(x + 0.5 * h * k2, u)
            k4 = f(x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        e = plant.pose() - x[:6]
        ep = max(ep, float(np.max(np.abs(e[:3]))))
        er = max(er, float(np.max(np.abs(e[3:]))))
    return ep, er


# --- the model ---------------------------------------------------------------------------------

def model_times(cfg: Any, repeats: int, n: int, nfk: int) -> dict[str, Any]:
    model = Model.from_config(cfg)
    q = np.array([0.01, -0.02, 0.015, 0.05, -0.03, 0.02])
    qd = np.array([0.05, -0.03, 0.04, 0.4, -0.3, 0.5])
    out: dict[str, Any] = {
        "ik_jacobian_us": per_call_us(lambda: (inverse_kinematics(model, q),
                                               jacobian(model, q)), n, repeats),
        "mcg_us": per_call_us(lambda: (mass_matrix(model, q), coriolis_matrix(model, q, qd),
                                       gravity_vector(model, q)), n, repeats),
    }
    # Forward kinematics along a trajectory: warm-started from the previous solution, and the
    # run loop's tracker; both checked against the poses the lengths were made from.
    period = cfg["run"]["period_s"]
    q_true = trajectory(np.arange(nfk) * period)[0]
    lengths = leg_lengths(model, q_true)
    rates, fails, err = [], 0, 0.0
    t_rates, t_fails, t_err, t_res = [], 0, 0.0, 0.0
    for _ in range(repeats):
        q0 = np.zeros(6)
        qs = np.empty((nfk, 6))
        t0 = time.perf_counter()
        for i, L in enumerate(lengths):
            r = forward_kinematics(model, L, q0)
            fails += not r.ok
            q0 = qs[i] = r.q
        rates.append(nfk / (time.perf_counter() - t0))
        err = max(err, float(np.abs(qs - q_true).max()))
        tracker = ForwardKinematicsTracker(model, np.zeros(6), tol=FK_TRACKER_TOL,
                                           max_iter=8)
        t0 = time.perf_counter()
        for i, L in enumerate(lengths):
            r = tracker.solve(L)
            t_fails += not r.ok
            qs[i] = r.q
        t_rates.append(nfk / (time.perf_counter() - t0))
        t_err = max(t_err, float(np.abs(qs - q_true).max()))
        t_res = max(t_res, float(np.abs(leg_lengths(model, qs) - lengths).max()))
    out["fk_solves_per_s"] = statistics.median(rates)
    out["fk_failures"] = fails
    out["fk_max_pose_error"] = err
    out["fk_tracker_solves_per_s"] = statistics.median(t_rates)
    out["fk_tracker_failures"] = t_fails
    out["fk_tracker_max_pose_error"] = t_err
    out["fk_tracker_max_residual_m"] = t_res
    out["fk_tracker_tol_m"] = FK_TRACKER_TOL
    out["fk_solves_timed"] = nfk
    # Nominal terms of a 60 s trajectory at the control period, one batched call.
    npose = int(round(60.0 / period))
    qs, qds = trajectory(np.arange(npose) * period)
    runs = []
    for _ in range(max(1, repeats // 2)):
        t0 = time.perf_counter()
        joint_space_terms(model, qs, qds)
        runs.append(time.perf_counter() - t0)
    out["precompute_60s_s"] = statistics.median(runs)
    out["precompute_poses"] = npose
    return out


def verdict(res: dict[str, Any], smoke: bool) -> dict[str, Any]:
    v = Verdict(smoke)
    rf = res["plant_realtime_factor"]
    v.check("plant_realtime_factor", rf, ">=", 10.0, source="issue 2: at least 10x")
    v.check("plant_realtime_factor_stretch", rf, ">=", 20.0, source="issue 2: goal 20x",
            stretch=True)
    v.check("fk_solves_per_s", res["fk_solves_per_s"], ">=", 5000.0, source="issue 2")
    v.check("precompute_60s_s", res["precompute_60s_s"], "<=", 2.0, source="issue 2")
    v.check("fk_failures", res["fk_failures"] + res["fk_tracker_failures"], "==", 0,
            kind="correctness", source="every FK solve along a smooth trajectory converges")
    v.check("fk_max_pose_error", res["fk_max_pose_error"], "<=", 1e-9,
            kind="correctness", source="issue 2: FK(IK(q)) = q to <= 1e-9")
    v.check("fk_tracker_max_residual_m", res["fk_tracker_max_residual_m"], "<=",
            FK_TRACKER_TOL, kind="correctness",
            source="ForwardKinematicsTracker: legs of its pose within its tol of the lengths")
    v.check("plant_vs_model_max_error_m", res["plant_vs_model_max_error_m"], "<=", 20e-6,
            kind="correctness", source="issue 2: default integrator within 20 um")
    v.check("plant_vs_model_max_error_rad", res["plant_vs_model_max_error_rad"], "<=", 20e-6,
            kind="correctness", source="issue 2: default integrator within 0.02 mrad")
    return v.as_dict()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", "--quick", action="store_true",
                    help="the same measurements, shorter (--quick: the old name)")
    args = ap.parse_args(argv)
    cfg = load_config()
    model = Model.from_config(cfg)
    repeats = 2 if args.smoke else 5
    sim = 0.25 if args.smoke else 2.0
    res: dict[str, Any] = {"bench": "model", "smoke": args.smoke}
    p = plant_speed(cfg, model, sim, repeats)
    res["plant_realtime_factor"] = p["realtime_factor"]
    res["plant_realtime_factor_cpu"] = p["realtime_factor_cpu"]
    res["plant_us_per_period"] = p["us_per_period"]
    res["plant_stuck_leg_fraction"] = p["stuck_leg_fraction"]
    res["plant_all_stuck_interval_fraction"] = p["all_stuck_interval_fraction"]
    res["plant_substeps_per_period"] = p["substeps_per_period"]
    res["plant_integrator"] = p["integrator"]
    res["plant_simulated_s"] = sim
    res["period_s"] = cfg["run"]["period_s"]
    nf = plant_speed(cfg, model, sim, repeats, friction=False)
    res["plant_realtime_factor_no_friction"] = nf["realtime_factor"]
    res.update(model_times(cfg, repeats, 300 if args.smoke else 3000,
                           300 if args.smoke else 2000))
    ep, er = plant_vs_model(cfg, 0.5)
    res["plant_vs_model_max_error_m"] = ep
    res["plant_vs_model_max_error_rad"] = er
    res["repeats"] = repeats
    out = {k: (round(v, 6) if isinstance(v, float) and abs(v) >= 1e-3 else v)
           for k, v in res.items()}
    out["verdict"] = verdict(res, args.smoke)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
