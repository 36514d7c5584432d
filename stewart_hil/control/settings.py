"""Controller settings from ``control.*`` (and the cylinder and platform sections), in SI.

The configuration gives gains in documented units (``control.units``); they are converted here,
once: a gain g given per length unit u (m) is g / u in SI. Everything the laws need that is not a
gain (the period, the force limit, the friction law and the fair start) is a
:class:`ControlContext`, shared by all three controllers so that they start alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from stewart_hil.control.friction import FrictionLaw

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config
    from stewart_hil.model import Model

F64 = NDArray[np.float64]


def _vec(x: Any) -> F64:
    return np.asarray(x, dtype=float).reshape(6).copy()


@dataclass(frozen=True)
class ControlContext:
    """What every law shares. SI: s, N, kg, m, m/s."""

    period_s: float
    force_limit_n: float
    actuator_mass_kg: F64
    friction: FrictionLaw
    gamma1: F64                 # N per adaptation length unit
    gamma2: F64                 # (N s/m) per (m/s x adaptation length unit)
    load_range_n: tuple[float, float]
    initial_load_n: F64         # nominal static load per leg at home (the fair start)
    initial_fc_n: F64           # Fc of the nominal law at that load
    initial_fv_nspm: F64
    home_legs_m: F64
    filter_kind: str
    filter_bandwidth_hz: float
    friction_velocity: str      # desired | measured
    sign_band_mps: float
    gain_length_m: float
    robust_length_m: float
    adaptation_length_m: float
    mode_mass_kg: float         # smallest eigenvalue of M0 at home (the critical sampled mode)
    delay_cycles: int           # actuation delay in periods (CST: 1)

    def describe(self) -> dict[str, Any]:
        f = self.friction
        return {
            "period_s": self.period_s,
            "force_limit_n": self.force_limit_n,
            "units": {"gain_length_m": self.gain_length_m,
                      "robust_length_m": self.robust_length_m,
                      "adaptation_length_m": self.adaptation_length_m},
            "velocity_filter": {"kind": self.filter_kind,
                                "bandwidth_hz": self.filter_bandwidth_hz},
            "coulomb_sign": {"velocity": self.friction_velocity,
                             "sign_band_mps": self.sign_band_mps},
            "friction_law": f.describe(),
            "gamma1_per_unit": self.gamma1.tolist(),
            "gamma2_per_unit": self.gamma2.tolist(),
            "load_range_n": list(self.load_range_n),
            "mode_mass_kg": self.mode_mass_kg,
            "actuation_delay_cycles": self.delay_cycles,
            "initial_estimates": {"load_n": self.initial_load_n.tolist(),
                                  "Fc_n": self.initial_fc_n.tolist(),
                                  "Fv_ns_per_m": self.initial_fv_nspm.tolist()},
        }


def _law(d: dict[str, Any]) -> FrictionLaw:
    b = d["bounds"]
    return FrictionLaw(d["coulomb_offset_n"], d["coulomb_load_slope"], b["coulomb_slope_lo"],
                       b["coulomb_slope_hi"], d["viscous_ns_per_m"], b["viscous_lo_ns_per_m"],
                       b["viscous_hi_ns_per_m"])


def friction_law_from_config(cfg: "Config") -> FrictionLaw:
    """The controllers' friction law: ``cylinder.friction.legs`` (one law per leg, in the order
    of ``can.node_ids``) when given, else the one law of ``cylinder.friction`` for every leg.
    The configuration check (stewart_hil/config/schema.py) has validated the per-leg list."""
    fr = cfg["cylinder"]["friction"]
    legs = fr.get("legs") or []
    if legs:
        return FrictionLaw.from_legs([_law(g) for g in legs])
    return _law(fr)


#: a law's own settings that replace a shared one for that law: own name in
#: ``control.<section>`` -> the shared key
LAW_OWN_KEYS: dict[str, str] = {
    "velocity_bandwidth_hz": "control.velocity_filter.bandwidth_hz",
    "gamma1": "control.friction.gamma1",
    "gamma2": "control.friction.gamma2",
}


def law_value(cfg: "Config", section: str | None, name: str) -> Any:
    """A setting a law may hold itself (:data:`LAW_OWN_KEYS`): ``control.<section>.<name>`` or
    the shared key. Which wins: the shared key when the own one is null (or no section); else a
    value set beyond the default files (a user file, its includes, ``--set``:
    :meth:`Config.set_beyond_defaults`) wins over a default, whichever key holds it, and between
    two of the same level the law's own key wins. So a tuned file or a variant that sets the
    shared key keeps its meaning when a law's own default is set, and a user's own key beats a
    user's shared one."""
    shared = LAW_OWN_KEYS[name]
    own = cfg["control"][section].get(name) if section is not None else None
    if own is None:
        return cfg.get(shared)
    if cfg.set_beyond_defaults(shared) and not cfg.set_beyond_defaults(
            f"control.{section}.{name}"):
        return cfg.get(shared)
    return own


def velocity_bandwidth_hz(cfg: "Config", section: str | None) -> float:
    """A law's leg velocity filter bandwidth (:func:`law_value`): its own
    ``control.<section>.velocity_bandwidth_hz`` or the shared
    ``control.velocity_filter.bandwidth_hz``."""
    return float(law_value(cfg, section, "velocity_bandwidth_hz"))


def context_from_config(cfg: "Config", model: "Model | None" = None,
                        section: str | None = None) -> ControlContext:
    """The shared context: nominal model (with reflected rotor inertia), limits, fair start.
    ``section``: the law's own section (``rjtsc``, ``rjsc``, ``pid``), whose
    ``velocity_bandwidth_hz``, ``gamma1`` and ``gamma2``, when set (not null), replace the shared
    ``control.velocity_filter.bandwidth_hz`` and ``control.friction.gamma1/2`` for that law
    (the precedence of :func:`law_value`)."""
    from stewart_hil.model import Model, inverse_kinematics, joint_space_terms
    from stewart_hil.units import Scaling

    model = model if model is not None else Model.from_config(cfg)
    c = cfg["control"]
    cyl = cfg["cylinder"]
    law = friction_law_from_config(cfg)
    scaling = Scaling.from_config(cfg)
    f_peak = float(scaling.torque_to_force(cyl["motor"]["peak_torque_nm"]))
    home = np.zeros(6)
    terms0 = joint_space_terms(model, home, home)
    load0 = np.abs(terms0.G1)
    mode_mass = float(np.min(np.linalg.eigvalsh(0.5 * (terms0.M1 + terms0.M1.T))))
    lo, hi = (float(x) for x in c["friction"]["load_range_n"])
    if not lo < hi:
        raise cfg.error("control.friction.load_range_n", f"expected [min, max] with min < max, "
                                                         f"got [{lo:g}, {hi:g}]")
    if float(load0.max()) > hi or float(load0.min()) < lo:
        raise cfg.error("control.friction.load_range_n",
                        f"the nominal static leg load {float(load0.max()):.1f} N lies outside "
                        f"[{lo:g}, {hi:g}]")
    u = c["units"]
    vf = c["velocity_filter"]
    return ControlContext(
        period_s=float(cfg["run"]["period_s"]),
        force_limit_n=f_peak * c["force_fraction"],
        actuator_mass_kg=np.asarray(model.actuator_mass, dtype=float).copy(),
        friction=law,
        gamma1=_vec(law_value(cfg, section, "gamma1")),
        gamma2=_vec(law_value(cfg, section, "gamma2")),
        load_range_n=(lo, hi),
        initial_load_n=load0,
        initial_fc_n=law.coulomb(load0),
        initial_fv_nspm=np.broadcast_to(np.asarray(law.viscous_ns_per_m, float), (6,)).copy(),
        home_legs_m=inverse_kinematics(model, home).lengths.copy(),
        filter_kind=vf["kind"],
        filter_bandwidth_hz=velocity_bandwidth_hz(cfg, section),
        friction_velocity=c["friction"]["velocity"],
        sign_band_mps=c["friction"]["sign_band_mps"],
        gain_length_m=u["gain_length_m"],
        robust_length_m=u["robust_length_m"],
        adaptation_length_m=u["adaptation_length_m"],
        mode_mass_kg=mode_mass,
        delay_cycles=int(c["actuation_delay_cycles"]),
    )


@dataclass(frozen=True)
class RobustSettings:
    """RJTSC / RJSC: gains as configured and in SI."""

    section: str
    kp: F64                     # N per gain unit
    kv: F64                     # N s per gain unit
    kp_si: F64                  # N/m
    kv_si: F64                  # N s/m
    s1: F64                     # 1/s
    eps1: float                 # N x robust unit / s
    rho0_n: float
    rho_e_n_per_m: float
    load_estimate: str = "model"
    load_filter_s: float = 1.0
    load_min_speed_mps: float = 0.0
    pull_rate_per_s: float = 0.0
    actuator_inertia: bool = True
    layer_gain_fraction: float = 0.0
    # RJTSC's terms, each of which can be switched off (the ablations of docs/results.md)
    estimator: str = "fast"         # fast (load-scheduled bounds) | conservative (fixed bounds)
    nominal_dynamics: bool = True   # M0, C0, G0 of the desired motion in u1
    robust_term: bool = True        # u2
    @staticmethod
    def from_config(cfg: "Config", section: str, ctx: ControlContext) -> "RobustSettings":
        s = cfg["control"][section]
        g = ctx.gain_length_m
        extra: dict[str, Any] = {}
        for key in ("load_estimate", "load_filter_s", "load_min_speed_mps", "pull_rate_per_s",
                    "actuator_inertia", "layer_gain_fraction", "estimator", "nominal_dynamics",
                    "robust_term"):
            if key in s:
                extra[key] = s[key]
        if "pull_rate_per_s" in extra and extra["pull_rate_per_s"] * ctx.period_s >= 1.0:
            raise cfg.error(f"control.{section}.pull_rate_per_s",
                            f"pull rate x period must be < 1 (got "
                            f"{extra['pull_rate_per_s'] * ctx.period_s:.3g})")
        return RobustSettings(section=section, kp=_vec(s["kp"]), kv=_vec(s["kv"]),
                              kp_si=_vec(s["kp"]) / g, kv_si=_vec(s["kv"]) / g,
                              s1=_vec(s["s1"]), eps1=float(s["eps1"]),
                              rho0_n=float(s["rho0_n"]),
                              rho_e_n_per_m=float(s["rho_e_n_per_m"]), **extra)

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            "kp_per_unit": self.kp.tolist(), "kv_per_unit": self.kv.tolist(),
            "kp_n_per_m": self.kp_si.tolist(), "kv_ns_per_m": self.kv_si.tolist(),
            "s1_per_s": self.s1.tolist(), "eps1": self.eps1,
            "rho_1": {"form": "rho0 + rho_e * ||e||", "rho0_n": self.rho0_n,
                      "rho_e_n_per_m": self.rho_e_n_per_m},
            "layer_gain_fraction": self.layer_gain_fraction,
        }
        if self.section == "rjtsc":
            d["load_estimate"] = {"kind": self.load_estimate, "filter_s": self.load_filter_s,
                                  "min_speed_mps": self.load_min_speed_mps}
            d["projection"] = {"branch3_pull_rate_per_s": self.pull_rate_per_s}
            d["terms"] = {"estimator": self.estimator, "nominal_dynamics": self.nominal_dynamics,
                          "robust_term": self.robust_term}
        else:
            d["actuator_inertia"] = self.actuator_inertia
        return d


@dataclass(frozen=True)
class PIDSettings:
    kp: F64                     # N per gain unit
    ki: F64                     # N / (gain unit s)
    kd: F64                     # N s per gain unit
    kp_si: F64
    ki_si: F64
    kd_si: F64
    integral_limit_n: float
    s1: F64

    @staticmethod
    def from_config(cfg: "Config", ctx: ControlContext) -> "PIDSettings":
        s = cfg["control"]["pid"]
        g = ctx.gain_length_m
        return PIDSettings(kp=_vec(s["kp"]), ki=_vec(s["ki"]), kd=_vec(s["kd"]),
                           kp_si=_vec(s["kp"]) / g, ki_si=_vec(s["ki"]) / g,
                           kd_si=_vec(s["kd"]) / g, integral_limit_n=float(s["integral_limit_n"]),
                           s1=_vec(s["s1"]))

    def with_gains(self, kp: float, ki: float, kd: float, g: float) -> "PIDSettings":
        """A copy with scalar gains (per gain unit) on every leg (used by the tuning)."""
        v = np.ones(6)
        return PIDSettings(kp=kp * v, ki=ki * v, kd=kd * v, kp_si=kp * v / g, ki_si=ki * v / g,
                           kd_si=kd * v / g, integral_limit_n=self.integral_limit_n, s1=self.s1)

    def describe(self) -> dict[str, Any]:
        return {"kp_per_unit": self.kp.tolist(), "ki_per_unit": self.ki.tolist(),
                "kd_per_unit": self.kd.tolist(), "kp_n_per_m": self.kp_si.tolist(),
                "ki_n_per_ms": self.ki_si.tolist(), "kd_ns_per_m": self.kd_si.tolist(),
                "integral_limit_n": self.integral_limit_n, "s1_per_s": self.s1.tolist()}

