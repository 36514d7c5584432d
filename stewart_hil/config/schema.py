"""Range rules and cross-checks on top of the schema the defaults define.

The numbers here are validation limits (what is physically meaningful at all), not parameters;
every parameter lives in ``config/``. Patterns are globs over dotted keys, list elements as ``*``.
First match wins, so put specific patterns before general ones.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from stewart_hil.config.loader import Rule

if TYPE_CHECKING:
    from stewart_hil.config.loader import CheckFn, Config

POS = Rule(gt=0.0)
NONNEG = Rule(ge=0.0)
FRACTION = Rule(gt=0.0, le=1.0)

RULES: dict[str, Rule] = {
    # platform
    "platform.geometry.*_radius_m": Rule(gt=0.0, le=10.0),
    "platform.geometry.*_angles_deg.*": Rule(ge=-360.0, le=360.0),
    "platform.geometry.leg_*_m": Rule(gt=0.0, le=20.0),
    "platform.geometry.home_leg_m": Rule(gt=0.0, le=20.0),
    "platform.mass_kg": Rule(gt=0.0, le=1e5),
    "platform.inertia_kgm2.*": Rule(gt=0.0, le=1e5),
    "platform.com_offset_m.*": Rule(ge=-1.0, le=1.0),
    "platform.gravity_mps2": Rule(ge=0.0, le=100.0),
    # cylinder
    "cylinder.screw_lead_m": Rule(gt=0.0, le=0.1),
    "cylinder.nut_diameter_m": Rule(gt=0.0, le=0.5),
    "cylinder.motor.*": POS,
    "cylinder.encoder_counts_per_rev": Rule(ge=4, le=2**31),
    "cylinder.length_at_zero_counts_m": Rule(ge=0.0, le=20.0),
    "cylinder.friction.coulomb_offset_n": Rule(ge=0.0, le=1e5),
    "cylinder.friction.coulomb_load_slope": Rule(ge=0.0, le=10.0),
    "cylinder.friction.viscous_ns_per_m": Rule(ge=0.0, le=1e6),
    "cylinder.friction.bounds.*": Rule(ge=0.0, le=1e6),
    "cylinder.friction.fit": Rule(any_type=True),
    "cylinder.friction.fit.*": Rule(any_type=True),
    # --- per-leg friction laws (issue 6; checked by _check_friction_legs) ---
    "cylinder.friction.legs": Rule(any_type=True),
    "cylinder.friction.legs.*.coulomb_offset_n": Rule(ge=0.0, le=1e5),
    "cylinder.friction.legs.*.coulomb_load_slope": Rule(ge=0.0, le=10.0),
    "cylinder.friction.legs.*.viscous_ns_per_m": Rule(ge=0.0, le=1e6),
    "cylinder.friction.legs.*.bounds.*": Rule(ge=0.0, le=1e6),
    # --- end per-leg friction laws ---
    # rig
    "rig.mass_kg": Rule(gt=0.0, le=1e5),
    "rig.inertia_kgm2.*": Rule(gt=0.0, le=1e5),
    "rig.com_offset_m.*": Rule(ge=-1.0, le=1.0),
    "rig.joint_error_m": Rule(ge=0.0, le=0.05),
    "rig.friction.spread": Rule(any_length=False),
    "rig.friction.spread.*": Rule(gt=0.0, le=10.0),
    "rig.friction.stribeck_gain": Rule(ge=0.0, le=10.0),
    "rig.friction.stribeck_velocity_mps": POS,
    "rig.friction.noise_fraction": Rule(ge=0.0, le=1.0),
    "rig.friction.noise_time_s": POS,
    "rig.friction.*": NONNEG,
    "rig.engine.friction_impedance": Rule(gt=0.0, le=0.9999),   # MuJoCo's maximum impedance
    "rig.engine.stop_impedance": Rule(gt=0.0, le=0.9999),
    "rig.engine.timeconst_substeps": Rule(ge=2.0, le=1000.0),   # MuJoCo needs >= 2 steps
    "rig.engine.stop_dampratio": Rule(gt=0.0, le=10.0),
    "rig.engine.solver_tolerance": Rule(gt=0.0, le=1e-3),
    "rig.engine.stuck_velocity_mps": Rule(ge=0.0, le=1e-3),
    "rig.velocity_noise_mps": NONNEG,
    "rig.rotor_inertia_factor": Rule(gt=0.0, le=10.0),
    "rig.max_substep_s": Rule(gt=0.0, le=0.01),
    "rig.integrator": Rule(choices=("implicitfast", "RK4", "Euler", "implicit")),
    "rig.hard_stop_*": POS,
    "rig.single.weight_kg": Rule(ge=0.0, le=1e4),
    "rig.single.cylinder_index": Rule(ge=0, le=5),
    "rig.single.initial_length_m": POS,
    "rig.seed": NONNEG,
    # can
    "can.bitrate": Rule(choices=(10000, 20000, 50000, 125000, 250000, 500000, 800000, 1000000)),
    "can.node_ids": Rule(any_length=True),
    "can.node_ids.*": Rule(ge=1, le=127),
    "can.budget_*": FRACTION,
    "can.log_format": Rule(choices=("asc", "log", "blf")),
    "can.*_timeout_s": Rule(gt=0.0, le=600.0),
    "can.pdo.*": Rule(any_length=True),
    "can.pdo.*.*.number": Rule(ge=1, le=512),
    "can.pdo.*.*.cob_base": Rule(ge=0x080, le=0x7FF),
    "can.pdo.*.*.transmission": Rule(ge=0, le=255),
    "can.pdo.*.*.entries": Rule(any_length=True),
    # drive
    "drive.profile": Rule(choices=("virtual", "akd")),
    "drive.profiles.*.period_rule": Rule(choices=("any", "whole_ms")),
    "drive.profiles.*.*_period_s": Rule(gt=0.0, le=1.0),
    "drive.*_ms": Rule(ge=0, le=65535),
    "drive.sync_timeout_periods": Rule(ge=1, le=100000),
    "drive.over_torque_periods": Rule(ge=1, le=10**7),
    "drive.lockstep_timeout_s": Rule(gt=0.0, le=3600.0),
    "drive.following_error_m": POS,
    # drive emulator (issue 3: drives/cia402)
    "drive.velocity_loop.kp_nm_s_per_rad": Rule(ge=0.0, le=100.0),
    "drive.velocity_loop.ki_per_s": Rule(ge=0.0, le=1e5),
    "drive.quick_stop_standstill_mps": POS,
    "drive.quick_stop_max_s": Rule(gt=0.0, le=60.0),
    # run
    "run.period_s": Rule(ge=0.0002, le=0.1),
    "run.spin_s": Rule(ge=0.0, le=0.01),
    "run.spin_tolerance_s": Rule(ge=0.0, le=0.01),
    "run.late_fraction": FRACTION,
    "run.tpdo_wait_fraction": Rule(ge=0.0, le=0.9),
    "run.realtime.sched_fifo_priority": Rule(ge=1, le=99),
    "run.realtime.switch_interval_s": Rule(ge=1e-6, le=0.1),
    "run.realtime.cpu_latency_us": Rule(ge=0, le=2_000_000_000, nullable=True),
    "run.realtime.cpu_affinity": Rule(any_length=True),
    "run.realtime.cpu_affinity.*": Rule(ge=0, le=4096),
    "run.record.text_max_s": Rule(ge=0.0, le=1e7),
    "run.record.mcap": Rule(choices=("auto", "during", "close", "never")),
    "run.monitor.rate_hz": Rule(gt=0.0, le=1000.0),
    "run.monitor.queue": Rule(ge=1, le=10**6),
    "run.monitor.client_backlog": Rule(ge=1, le=10**7),
    "run.*_s": Rule(ge=0.0, le=3600.0),
    # quality (force quality, config/quality.yaml; docs/study.md)
    "quality.highpass_hz": Rule(gt=0.0, le=1e4),
    "quality.highpass_order": Rule(ge=1, le=12),
    "quality.window_fraction": Rule(gt=0.0, le=1.0),
    "quality.max_window_s": Rule(gt=0.0, le=86400.0),
    # uncertainty (the population a study draws, config/uncertainty.yaml; docs/study.md;
    # checked by stewart_hil.study.uncertainty.check_config)
    "uncertainty.*.dist": Rule(choices=("uniform", "normal", "loguniform", "fixed")),
    "uncertainty.*.low": Rule(any_type=True),
    "uncertainty.*.high": Rule(any_type=True),
    # study (stewart-hil campaign, config/study.yaml; docs/study.md)
    "study.bounds.*": Rule(gt=0.0, le=1e4),
    "study.bootstrap.resamples": Rule(ge=100, le=10**6),
    "study.bootstrap.confidence": Rule(gt=0.0, lt=1.0),
    "study.bootstrap.seed": NONNEG,
    "study.max_retries": Rule(ge=0, le=100),
    "study.task_cpus": Rule(gt=0.0, le=1024.0),
    "study.window_per_cpu": Rule(ge=1, le=1000),
    # identify (friction identification protocol, config/identify.yaml)
    "identify.node_index": Rule(ge=0, le=126),
    "identify.period_s": Rule(ge=0.0002, le=0.1),
    "identify.weights_kg": Rule(any_length=True),
    "identify.weights_kg.*": Rule(ge=0.0, le=1e4),
    "identify.moving_mass_kg": Rule(ge=0.0, le=1e4),
    "identify.velocities_mps": Rule(any_length=True),
    "identify.velocities_mps.*": Rule(gt=0.0, le=10.0),
    "identify.repeats": Rule(any_length=True),
    "identify.repeats.*": Rule(ge=0, le=100),
    "identify.repeats_series": Rule(choices=("lightest", "all")),
    "identify.travel.*": Rule(gt=0.0, le=20.0),
    "identify.accel_mps2": Rule(gt=0.0, le=100.0),
    "identify.*_s": Rule(ge=0.0, le=3600.0),
    "identify.approach_speed_mps": Rule(gt=0.0, le=10.0),
    "identify.window.smooth_s": Rule(ge=0.0, le=10.0),
    "identify.window.tol_abs_mps": NONNEG,
    "identify.window.tol_rel": Rule(ge=0.0, le=1.0),
    "identify.fit.min_velocity_mps": NONNEG,
    "identify.fit.confidence": Rule(gt=0.0, lt=1.0),
    "identify.fit.bound_sigma": Rule(gt=0.0, le=100.0),
    "identify.limits.torque_fraction": FRACTION,
    "identify.limits.friction_margin": Rule(ge=1.0, le=100.0),
    "identify.limits.*": POS,
    "identify.weight_change": Rule(choices=("auto", "prompt")),
    "identify.pdo.*.*.number": Rule(ge=1, le=512),
    "identify.pdo.*.*.cob_base": Rule(ge=0x080, le=0x7FF),
    "identify.pdo.*.*.transmission": Rule(ge=0, le=255),
    "identify.pdo.*.*.entries": Rule(any_length=True),
    "identify.pdo.rpdo": Rule(any_length=True),
    "identify.pdo.tpdo": Rule(any_length=True),
    # can, master side (stewart_hil/bus)
    "can.master_node_id": Rule(ge=1, le=127),
    "can.stale_cycles": Rule(ge=1, le=10**6),
    "can.log_flush_s": Rule(ge=0.0, le=60.0),
    "can.identity.*": Rule(ge=0, le=0xFFFFFFFF),
    # can, deployment to real drives (stewart_hil/bus/tools.py, docs/hardware.md)
    "can.commissioning": Rule(choices=("write", "verify")),
    # control (config/control.yaml; docs/control.md)
    "control.units.*": Rule(gt=0.0, le=1.0),
    "control.velocity_filter.kind": Rule(choices=("alpha_beta", "difference")),
    "control.velocity_filter.bandwidth_hz": Rule(gt=0.0, le=1e4),
    "control.*.velocity_bandwidth_hz": Rule(gt=0.0, le=1e4, nullable=True),
    "control.friction.velocity": Rule(choices=("desired", "measured")),
    "control.friction.sign_band_mps": Rule(ge=0.0, le=1.0),
    "control.friction.load_range_n.*": Rule(ge=0.0, le=1e6),
    "control.friction.gamma*.*": Rule(gt=0.0, le=1e9),
    # a law's own adaptation rates (null: control.friction's; settings.law_value)
    "control.rjtsc.gamma*": Rule(gt=0.0, le=1e9, nullable=True, length=6),
    "control.rjsc.gamma*": Rule(gt=0.0, le=1e9, nullable=True, length=6),
    "control.pid.gamma*": Rule(gt=0.0, le=1e9, nullable=True, length=6),
    "control.rjtsc.load_estimate": Rule(choices=("applied", "model")),
    "control.rjtsc.estimator": Rule(choices=("fast", "conservative")),
    "rig.load_step.at_s": Rule(ge=0.0, le=1e7),
    "rig.load_step.mass_kg": Rule(ge=0.0, le=1e4),
    "control.rjtsc.load_filter_s": Rule(gt=0.0, le=100.0),
    "control.rjtsc.load_min_speed_mps": Rule(ge=0.0, le=10.0),
    "control.rjtsc.pull_rate_per_s": Rule(gt=0.0, le=1e5),
    "control.*.layer_gain_fraction": Rule(ge=0.0, le=10.0),
    "control.actuation_delay_cycles": Rule(ge=0, le=10),
    "control.*.eps1": Rule(gt=0.0, le=1e9),
    "control.*.rho0_n": Rule(ge=0.0, le=1e6),
    "control.*.rho_e_n_per_m": Rule(ge=0.0, le=1e12),
    "control.*.kp.*": Rule(gt=0.0, le=1e9),
    "control.*.kv.*": Rule(gt=0.0, le=1e9),
    "control.*.s1.*": Rule(gt=0.0, le=1e6),
    "control.pid.ki.*": Rule(ge=0.0, le=1e9),
    "control.pid.kd.*": Rule(ge=0.0, le=1e9),
    "control.pid.integral_limit_n": Rule(ge=0.0, le=1e6),
    "control.force_fraction": FRACTION,
    "control.workspace.leg_margin_m": Rule(ge=0.0, le=1.0),
    "control.workspace.*_fraction": FRACTION,
    "control.trajectory.periods": Rule(ge=1, le=100000),
    "control.trajectory.*_s": Rule(ge=0.0, le=3600.0),
    "control.trajectory.envelope": Rule(choices=("quintic", "septic")),
}


def _check_geometry(cfg: Config) -> None:
    g = cfg["platform"]["geometry"]
    if not g["leg_min_m"] < g["home_leg_m"] < g["leg_max_m"]:
        raise cfg.error("platform.geometry.home_leg_m",
                        f"inconsistent geometry: home leg {g['home_leg_m']} m is not between "
                        f"leg_min_m {g['leg_min_m']} and leg_max_m {g['leg_max_m']}")
    # The home leg must be long enough to reach from base to top joint with a positive height.
    for i, (a, b) in enumerate(zip(g["base_angles_deg"], g["top_angles_deg"])):
        bx, by = g["base_radius_m"] * math.cos(math.radians(a)), g["base_radius_m"] * math.sin(
            math.radians(a))
        tx, ty = g["top_radius_m"] * math.cos(math.radians(b)), g["top_radius_m"] * math.sin(
            math.radians(b))
        horiz = math.hypot(tx - bx, ty - by)
        if horiz >= 0.98 * g["home_leg_m"]:
            raise cfg.error("platform.geometry.top_angles_deg",
                            f"inconsistent geometry: leg {i + 1} spans {horiz:.3f} m horizontally, "
                            f"too far for a home leg of {g['home_leg_m']} m")
    from stewart_hil.model.geometry import Model
    from stewart_hil.model.kinematics import jacobian

    geo = Model.from_config(cfg)
    import numpy as np

    cond = float(np.linalg.cond(jacobian(geo, np.zeros(6))))
    if not math.isfinite(cond) or cond > 1e6:
        raise cfg.error("platform.geometry", f"inconsistent geometry: the Jacobian at home is "
                                             f"singular (condition number {cond:.3g})")


def _check_friction_bounds(cfg: Config) -> None:
    f = cfg["cylinder"]["friction"]
    b = f["bounds"]
    if not b["coulomb_slope_lo"] <= f["coulomb_load_slope"] <= b["coulomb_slope_hi"]:
        raise cfg.error("cylinder.friction.bounds",
                        f"coulomb_load_slope {f['coulomb_load_slope']} lies outside the bounds "
                        f"[{b['coulomb_slope_lo']}, {b['coulomb_slope_hi']}]")
    if not b["viscous_lo_ns_per_m"] <= f["viscous_ns_per_m"] <= b["viscous_hi_ns_per_m"]:
        raise cfg.error("cylinder.friction.bounds",
                        f"viscous_ns_per_m {f['viscous_ns_per_m']} lies outside the bounds "
                        f"[{b['viscous_lo_ns_per_m']}, {b['viscous_hi_ns_per_m']}]")


# --- per-leg friction laws (issue 6: cylinder.friction.legs, docs/control.md) ---
_LEG_TEMPLATE = {"coulomb_offset_n": 0.0, "coulomb_load_slope": 0.0, "viscous_ns_per_m": 0.0,
                 "bounds": {"coulomb_slope_lo": 0.0, "coulomb_slope_hi": 0.0,
                            "viscous_lo_ns_per_m": 0.0, "viscous_hi_ns_per_m": 0.0}}


def _check_friction_legs(cfg: Config) -> None:
    """``cylinder.friction.legs``: empty (one law for all legs) or exactly one law per entry of
    ``can.node_ids``, each with the keys of the one law (no ``fit``), its values inside its
    bounds. Normalises the numbers to floats in place."""
    from stewart_hil.config.loader import validate_tree

    key = "cylinder.friction.legs"
    legs = cfg["cylinder"]["friction"]["legs"]
    if not isinstance(legs, list):
        raise cfg.error(key, f"expected a list (one law per can.node_ids entry), got "
                             f"{type(legs).__name__}")
    if not legs:
        return
    n = len(cfg["can"]["node_ids"])
    if len(legs) != n:
        raise cfg.error(key, f"expected {n} entries (one per can.node_ids), got {len(legs)}")
    out = []
    for i, leg in enumerate(legs):
        k = f"{key}.{i}"
        g = validate_tree(leg, _LEG_TEMPLATE, k, cfg.sources, cfg.source_of(k), RULES)
        b = g["bounds"]
        for lo, val, hi in (("coulomb_slope_lo", "coulomb_load_slope", "coulomb_slope_hi"),
                            ("viscous_lo_ns_per_m", "viscous_ns_per_m", "viscous_hi_ns_per_m")):
            if not b[lo] <= g[val] <= b[hi]:
                raise cfg.error(f"{k}.bounds.{lo}", f"{val} {g[val]} lies outside the bounds "
                                                    f"[{b[lo]}, {b[hi]}]")
        out.append(g)
    cfg["cylinder"]["friction"]["legs"] = out
# --- end per-leg friction laws ---


def _check_motor(cfg: Config) -> None:
    m = cfg["cylinder"]["motor"]
    if m["peak_torque_nm"] < m["rated_torque_nm"]:
        raise cfg.error("cylinder.motor.peak_torque_nm",
                        f"peak torque {m['peak_torque_nm']} N m is below the rated torque "
                        f"{m['rated_torque_nm']} N m")
    # 0x6071 is INTEGER16 per-mille of rated torque: the peak must be representable.
    if m["peak_torque_nm"] / m["rated_torque_nm"] * 1000.0 > 32767:
        raise cfg.error("cylinder.motor.peak_torque_nm", "peak/rated ratio exceeds INTEGER16 "
                                                         "per-mille range")


def _check_rig(cfg: Config) -> None:
    g = cfg["platform"]["geometry"]
    r = cfg["rig"]
    if not r["hard_stop_min_m"] <= g["leg_min_m"] < g["leg_max_m"] <= r["hard_stop_max_m"]:
        raise cfg.error("rig.hard_stop_min_m", "hard stops must enclose [leg_min_m, leg_max_m]")
    if not r["hard_stop_min_m"] < r["single"]["initial_length_m"] < r["hard_stop_max_m"]:
        raise cfg.error("rig.single.initial_length_m", "must lie between the hard stops")


def triangle_violation(moments: list[float]) -> str | None:
    """Why three principal moments of inertia belong to no rigid body, or None if they do: each
    must be > 0 and no one may exceed the sum of the other two (A + B >= C for every pair)."""
    if len(moments) != 3 or any(not m > 0.0 for m in moments):
        return f"principal moments {list(moments)} must be three positive numbers"
    for i in range(3):
        a, b, c = moments[(i + 1) % 3], moments[(i + 2) % 3], moments[i]
        if a + b < c:
            return (f"no rigid body has these principal moments: {a:g} + {b:g} < {c:g} "
                    f"(A + B >= C must hold for every pair)")
    return None


def _check_inertia(cfg: Config) -> None:
    """The rig's and the nominal platform's inertia are a rigid body's (else MuJoCo refuses the
    rig deep inside a run, and the nominal model is not a body at all)."""
    for key in ("rig.inertia_kgm2", "platform.inertia_kgm2"):
        why = triangle_violation([float(v) for v in cfg.get(key)])
        if why is not None:
            raise cfg.error(key, why)


def _check_can(cfg: Config) -> None:
    c = cfg["can"]
    if len(set(c["node_ids"])) != len(c["node_ids"]):
        raise cfg.error("can.node_ids", "node ids must be distinct")
    if c["budget_warn"] > c["budget_refuse"]:
        raise cfg.error("can.budget_warn", "must not exceed can.budget_refuse")


def _check_drive(cfg: Config) -> None:
    d = cfg["drive"]
    if d["profile"] not in d["profiles"]:
        raise cfg.error("drive.profile", f"no profile {d['profile']!r} in drive.profiles")


def _check_uncertainty(cfg: Config) -> None:
    from stewart_hil.study.uncertainty import check_config

    check_config(cfg)


def _check_faults(cfg: Config) -> None:
    from stewart_hil.inject import check_config

    check_config(cfg)


CHECKS: list[CheckFn] = [_check_geometry, _check_friction_bounds, _check_friction_legs,
                         _check_motor, _check_rig, _check_inertia,
                         _check_can, _check_drive, _check_faults, _check_uncertainty]
