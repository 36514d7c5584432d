"""The identification protocol: read from ``identify:``, planned into strokes, checked before
anything moves.

A *series* is one weight on the cylinder. Within a series, for every speed (and repeat) the
cylinder makes a pair of strokes from the low end of the travel: out and back, one lifting and one
lowering the weight. A stroke is a trapezoid of the velocity command: a ramp at ``accel_mps2``, the
cruise (``settle_s`` to settle, then the measuring window), a ramp down, a standstill of
``hold_s``. The stroke length is what the window needs, at most the travel span, so slow strokes
stay short and fast strokes use the whole travel with a shortened window.

:func:`check_plan` refuses a plan that would leave the travel limits, exceed the motor's speed or
the torque budget (weight + prior friction + acceleration against the peak torque): one line
naming the stroke, raised before anything moves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from stewart_hil.errors import StewartError

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config


class ProtocolRefused(StewartError):
    """The protocol cannot run as configured; the message is one line naming the stroke."""


@dataclass(frozen=True)
class WindowCriterion:
    smooth_s: float
    tol_abs_mps: float
    tol_rel: float

    def tolerance(self, v_cmd: float) -> float:
        return self.tol_abs_mps + self.tol_rel * abs(v_cmd)


@dataclass(frozen=True)
class FitSettings:
    min_velocity_mps: float
    confidence: float
    bound_sigma: float
    #: the moving bounds must also hold down to this load (N; nan: the identified loads only)
    bound_min_load_n: float = math.nan


def _static_leg_load(cfg: "Config") -> float:
    """The lightest static leg load of the platform at home (|G1(0)| of the nominal model, N):
    where the controllers' estimator uses the bounds most (the fair start's load)."""
    import numpy as np

    from stewart_hil.model import Model, joint_space_terms

    home = np.zeros(6)
    return float(np.min(np.abs(joint_space_terms(Model.from_config(cfg), home, home).G1)))


@dataclass(frozen=True)
class Protocol:
    """The ``identify:`` section, typed (SI), plus the constants it needs from other sections."""

    node_id: int
    period_s: float
    weights_kg: tuple[float, ...]
    moving_mass_kg: float
    extend_lifts: bool
    speeds_mps: tuple[float, ...]
    repeats: tuple[int, ...]      # per speed (same order as speeds_mps)
    repeats_series: str           # "lightest": the repeats run at the lightest weight only
    travel_min_m: float
    travel_max_m: float
    accel_mps2: float
    settle_s: float
    measure_s: float
    min_measure_s: float
    hold_s: float
    approach_speed_mps: float
    window: WindowCriterion
    fit: FitSettings
    torque_fraction: float
    friction_margin: float
    travel_guard_m: float
    following_error_mps: float
    weight_change: str
    tpdo_timeout_s: float
    gravity_mps2: float
    # from cylinder.* / platform.*: the limits the plan is checked against
    leg_min_m: float
    leg_max_m: float
    lead_m: float
    peak_torque_nm: float
    max_speed_mps: float
    reflected_mass_kg: float
    prior: dict[str, float] = field(default_factory=dict)

    @staticmethod
    def from_config(cfg: "Config") -> "Protocol":
        p = cfg["identify"]
        cyl = cfg["cylinder"]
        geo = cfg["platform"]["geometry"]
        node_ids = cfg["can"]["node_ids"]
        if p["node_index"] >= len(node_ids):
            raise cfg.error("identify.node_index", f"there is no can.node_ids[{p['node_index']}] "
                                                   f"({len(node_ids)} node ids configured)")
        if not p["weights_kg"]:
            raise cfg.error("identify.weights_kg", "at least one weight is needed")
        if len(p["velocities_mps"]) < 2:
            raise cfg.error("identify.velocities_mps", "at least two speeds are needed to "
                                                        "separate Coulomb and viscous friction")
        if len(set(p["velocities_mps"])) != len(p["velocities_mps"]):
            raise cfg.error("identify.velocities_mps", "speeds must be distinct")
        reps = p["repeats"]
        if len(reps) == 1:
            reps = reps * len(p["velocities_mps"])
        if len(reps) != len(p["velocities_mps"]):
            raise cfg.error("identify.repeats", f"give one repeat count per speed "
                                                f"({len(p['velocities_mps'])}) or a single one")
        order = sorted(range(len(reps)), key=lambda i: p["velocities_mps"][i])
        if not p["travel"]["min_m"] < p["travel"]["max_m"]:
            raise cfg.error("identify.travel.min_m", "must be below identify.travel.max_m")
        lead = float(cyl["screw_lead_m"])
        m = cyl["motor"]
        fr = cyl["friction"]
        # the largest of the one law and, when given, the law of the leg under test
        laws = [fr] + ([fr["legs"][p["node_index"]]] if fr.get("legs") else [])
        prior = {
            "coulomb_offset_n": float(max(g["coulomb_offset_n"] for g in laws)),
            "coulomb_slope": float(max(max(g["coulomb_load_slope"],
                                           g["bounds"]["coulomb_slope_hi"]) for g in laws)),
            "viscous_ns_per_m": float(max(max(g["viscous_ns_per_m"],
                                              g["bounds"]["viscous_hi_ns_per_m"]) for g in laws)),
        }
        w = p["window"]
        f = p["fit"]
        lim = p["limits"]
        return Protocol(
            node_id=int(node_ids[p["node_index"]]),
            period_s=float(p["period_s"]),
            weights_kg=tuple(float(x) for x in p["weights_kg"]),
            moving_mass_kg=float(p["moving_mass_kg"]),
            extend_lifts=bool(p["extend_lifts"]),
            speeds_mps=tuple(float(p["velocities_mps"][i]) for i in order),
            repeats=tuple(int(reps[i]) for i in order),
            repeats_series=str(p["repeats_series"]),
            travel_min_m=float(p["travel"]["min_m"]),
            travel_max_m=float(p["travel"]["max_m"]),
            accel_mps2=float(p["accel_mps2"]),
            settle_s=float(p["settle_s"]),
            measure_s=float(p["measure_s"]),
            min_measure_s=float(p["min_measure_s"]),
            hold_s=float(p["hold_s"]),
            approach_speed_mps=float(p["approach_speed_mps"]),
            window=WindowCriterion(float(w["smooth_s"]), float(w["tol_abs_mps"]),
                                   float(w["tol_rel"])),
            fit=FitSettings(float(f["min_velocity_mps"]), float(f["confidence"]),
                            float(f["bound_sigma"]),
                            _static_leg_load(cfg) if f["bounds_at_static_load"] else math.nan),
            torque_fraction=float(lim["torque_fraction"]),
            friction_margin=float(lim["friction_margin"]),
            travel_guard_m=float(lim["travel_guard_m"]),
            following_error_mps=float(lim["following_error_mps"]),
            weight_change=str(p["weight_change"]),
            tpdo_timeout_s=float(p["tpdo_timeout_s"]),
            gravity_mps2=float(cfg["platform"]["gravity_mps2"]),
            leg_min_m=float(geo["leg_min_m"]),
            leg_max_m=float(geo["leg_max_m"]),
            lead_m=lead,
            peak_torque_nm=float(m["peak_torque_nm"]),
            max_speed_mps=float(m["max_speed_rpm"]) / 60.0 * lead,
            reflected_mass_kg=float(m["rotor_inertia_kgm2"]) * (2.0 * math.pi / lead) ** 2,
            prior=prior,
        )

    # ---------------------------------------------------------------------------------------
    @property
    def gravity_sign(self) -> float:
        """Sign of the leg's axis along which the motor holds the weight: the motor force that
        balances gravity is ``gravity_sign * m g`` (+1 when extending lifts)."""
        return 1.0 if self.extend_lifts else -1.0

    @property
    def peak_force_n(self) -> float:
        return self.peak_torque_nm * 2.0 * math.pi / self.lead_m

    def load_n(self, weight_kg: float) -> float:
        """The axial load F_L = (weight + moving mass) g."""
        return (weight_kg + self.moving_mass_kg) * self.gravity_mps2


@dataclass(frozen=True)
class Stroke:
    """One constant-velocity stroke of the plan (leg coordinates: + extends)."""

    index: int            # 0-based over the plan
    series: int           # index of the weight
    weight_kg: float
    speed_mps: float      # magnitude
    sign: int             # +1 extends, -1 retracts
    repeat: int
    start_m: float
    end_m: float
    measure_s: float      # planned measuring window (after settle)
    lifting: bool

    @property
    def velocity_mps(self) -> float:
        return self.sign * self.speed_mps

    @property
    def length_m(self) -> float:
        return abs(self.end_m - self.start_m)

    @property
    def action(self) -> str:
        return "lift" if self.lifting else "lower"

    def label(self, total: int | None = None) -> str:
        n = f"{self.index + 1}/{total}" if total else f"{self.index + 1}"
        return f"stroke {n} ({self.weight_kg:g} kg, {self.action} at {self.speed_mps:.3f} m/s)"


@dataclass(frozen=True)
class Plan:
    protocol: Protocol
    strokes: tuple[Stroke, ...]

    def series(self, i: int) -> tuple[Stroke, ...]:
        return tuple(s for s in self.strokes if s.series == i)

    def stroke_duration_s(self, s: Stroke) -> float:
        p = self.protocol
        ramp = s.speed_mps / p.accel_mps2
        ramp_dist = s.speed_mps * ramp  # both ramps together: 2 * v^2 / (2 a)
        cruise = (s.length_m - ramp_dist) / s.speed_mps
        return 2.0 * ramp + cruise + p.hold_s

    @property
    def duration_s(self) -> float:
        """Planned time of all strokes (without the approach and weight changes)."""
        return sum(self.stroke_duration_s(s) for s in self.strokes)

    @property
    def cycles(self) -> int:
        return int(math.ceil(self.duration_s / self.protocol.period_s))


def stroke_geometry(p: Protocol, speed: float, measure_s: float) -> tuple[float, float]:
    """(length of a stroke with a window of ``measure_s``, the window that fits the travel)."""
    span = p.travel_max_m - p.travel_min_m
    ramps = speed * speed / p.accel_mps2          # accel + decel distance
    want = ramps + speed * (p.settle_s + measure_s)
    if want <= span:
        return want, measure_s
    window = (span - ramps) / speed - p.settle_s
    return span, window


def plan(p: Protocol) -> Plan:
    """All strokes of the protocol, in running order; geometry only, no checks (see
    :func:`check_plan`)."""
    strokes: list[Stroke] = []
    lift_sign = 1 if p.extend_lifts else -1
    lightest = min(p.weights_kg)
    for si, w in enumerate(p.weights_kg):
        repeats = p.repeats if (p.repeats_series == "all" or w == lightest) else \
            tuple(min(1, r) for r in p.repeats)
        for speed, reps in zip(p.speeds_mps, repeats):
            length, window = stroke_geometry(p, speed, p.measure_s)
            for r in range(reps):
                a, b = p.travel_min_m, p.travel_min_m + length
                for sign, (x0, x1) in ((1, (a, b)), (-1, (b, a))):
                    strokes.append(Stroke(len(strokes), si, w, speed, sign, r, x0, x1, window,
                                          lifting=(sign == lift_sign)))
    return Plan(p, tuple(strokes))


def required_force_n(p: Protocol, s: Stroke) -> float:
    """Largest |motor force| the stroke needs: gravity, prior friction at its most (cylinder
    friction's upper bounds x friction_margin) and the ramp's inertia force (weight, moving mass
    and the rotor's reflected mass)."""
    fl = p.load_n(s.weight_kg)
    fc = p.prior["coulomb_offset_n"] + p.prior["coulomb_slope"] * fl
    fv = p.prior["viscous_ns_per_m"] * s.speed_mps
    friction = p.friction_margin * (fc + fv)
    inertia = (s.weight_kg + p.moving_mass_kg + p.reflected_mass_kg) * p.accel_mps2
    # Lifting while accelerating upwards needs most: m g + friction + m a. Lowering: m g - friction
    # and, while braking the descent, + m a.
    if s.lifting:
        return fl + friction + inertia
    return max(abs(fl - friction - inertia), abs(fl + inertia))


def check_plan(plan_: Plan) -> None:
    """Raise :class:`ProtocolRefused` (one line naming the first bad stroke) for a plan that
    would leave the travel limits or the cylinder's stroke, exceed the motor's speed, or need more
    than ``torque_fraction`` of the peak torque."""
    p = plan_.protocol
    n = len(plan_.strokes)
    if p.travel_min_m < p.leg_min_m or p.travel_max_m > p.leg_max_m:
        raise ProtocolRefused(
            f"identify.travel [{p.travel_min_m:.3f}, {p.travel_max_m:.3f}] m leaves the "
            f"cylinder's stroke [{p.leg_min_m:.3f}, {p.leg_max_m:.3f}] m "
            f"(platform.geometry.leg_min_m/leg_max_m)")
    if p.travel_max_m - p.travel_min_m <= 2 * p.travel_guard_m:
        raise ProtocolRefused("identify.travel: the span is not larger than the travel guard")
    f_max = p.torque_fraction * p.peak_force_n
    span = p.travel_max_m - p.travel_min_m
    for s in plan_.strokes:
        if s.speed_mps > p.max_speed_mps:
            raise ProtocolRefused(
                f"{s.label(n)}: exceeds the motor's speed limit {p.max_speed_mps:.3f} m/s "
                f"(cylinder.motor.max_speed_rpm)")
        lo, hi = sorted((s.start_m, s.end_m))
        if lo < p.travel_min_m - 1e-12 or hi > p.travel_max_m + 1e-12:
            raise ProtocolRefused(f"{s.label(n)}: would leave the travel "
                                  f"[{p.travel_min_m:.3f}, {p.travel_max_m:.3f}] m")
        if s.measure_s < p.min_measure_s - 1e-9:
            ramps = s.speed_mps ** 2 / p.accel_mps2
            need = ramps + s.speed_mps * (p.settle_s + p.min_measure_s)
            raise ProtocolRefused(
                f"{s.label(n)}: needs {need:.3f} m of travel (ramps {ramps:.3f} m, settle "
                f"{p.settle_s:g} s and a window of at least {p.min_measure_s:g} s), the travel "
                f"gives {span:.3f} m")
        f = required_force_n(p, s)
        if f > f_max:
            raise ProtocolRefused(
                f"{s.label(n)}: needs up to {f:.0f} N ({f / p.peak_force_n * 100:.0f} % of the "
                f"peak {p.peak_force_n:.0f} N; limit {p.torque_fraction * 100:.0f} %, "
                f"identify.limits.torque_fraction)")


def load_plan(cfg: "Config") -> Plan:
    """The checked plan of a configuration (raises before anything moves)."""
    pl = plan(Protocol.from_config(cfg))
    check_plan(pl)
    return pl


def describe(plan_: Plan) -> dict[str, Any]:
    p = plan_.protocol
    return {
        "weights_kg": list(p.weights_kg),
        "speeds_mps": list(p.speeds_mps),
        "repeats": list(p.repeats),
        "repeats_series": p.repeats_series,
        "strokes": len(plan_.strokes),
        "travel_m": [p.travel_min_m, p.travel_max_m],
        "period_s": p.period_s,
        "planned_duration_s": round(plan_.duration_s, 3),
        "node_id": p.node_id,
    }
