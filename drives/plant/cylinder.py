"""The electric cylinder of the paper's section 2.1 (eqs. 1-3), as the rig's truth.

Sign convention, per leg: positive is extension. The motor force u = 2 pi T / P (eq. 1, torque
saturated at the motor's peak) pushes the leg out; the leg pushes the load with the axial load
F_L (compression positive: a leg carrying the platform's weight has F_L > 0); the equivalent
friction u_f (eq. 1, the friction of the nut reduced to the leg's axis) opposes the motion.
With the rotor's inertia reflected through the screw, m_r = J_rotor (2 pi / P)^2 (times
``rig.rotor_inertia_factor``):

    m_r y_ddot = u - u_f - F_L                                  (eq. 1 plus the rotor)

The rig's friction law (the truth the controllers estimate; eqs. 2-3 plus the error d_f):

    Fc(F_L)   = (coulomb_offset + coulomb_load_slope |F_L|) * spread_i * (1 + noise_i(t))
    level(v)  = Fc(F_L) * (1 + stribeck_gain * exp(-(v / stribeck_velocity)^2))
    u_f       = level(v) sgn(v) + Fv_i v          while sliding
    |u_f - Fv_i v| <= level(0)                     while stuck (static friction up to breakaway)

``level(0) = Fc (1 + stribeck_gain)`` is the breakaway force; the bump over the paper's
``sgn(v) Fc + Fv v`` is the approximation error d_f of eq. (3). The stick/slip switching itself
is done by the engine (``drives.plant.engine``) as a bounded friction constraint, not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stewart_hil.units import Scaling

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

F64 = NDArray[np.float64]

# Smallest Coulomb offset the engine uses (N). MuJoCo drops a friction constraint whose bound is
# exactly zero; a user may configure coulomb_offset_n = 0. Numerical, not physical.
_MIN_COULOMB_N = 1e-9
# The noise factor 1 + noise_fraction * x(t) is kept above this (a friction level never flips
# sign however large a configured noise fraction is). Numerical, not physical.
_MIN_NOISE_FACTOR = 0.05


@dataclass(frozen=True)
class CylinderLaw:
    """Per-leg cylinder parameters of the rig (arrays of shape (n,)), SI.

    force_per_torque: 2 pi / P, N per N m. peak_force: the motor's peak torque as a leg force, N.
    rotor_mass: J_rotor (2 pi / P)^2 times rig.rotor_inertia_factor, kg (0 when built with
    rotor_inertia=False).
    coulomb_offset, coulomb_slope, viscous: the friction law's coefficients with the spread applied.
    stribeck_gain, stribeck_velocity: the low-speed bump (d_f). noise_*: the Coulomb level's slow
    random variation (fraction 1 sigma, correlation time s). legs: which rig cylinders these are.
    """

    lead: float
    nut_diameter: float
    force_per_torque: float
    peak_torque: float
    peak_force: float
    rotor_mass: float
    coulomb_offset: F64
    coulomb_slope: F64
    viscous: F64
    stribeck_gain: float
    stribeck_velocity: float
    noise_fraction: float
    noise_time: float
    seed: int
    legs: tuple[int, ...]

    @staticmethod
    def from_config(cfg: "Config", legs: Sequence[int] = range(6), *,
                    rotor_inertia: bool = True) -> "CylinderLaw":
        """The rig's cylinders ``legs`` (indices into ``rig.friction.spread``)."""
        c = cfg["cylinder"]
        f = cfg["rig"]["friction"]
        sc = Scaling.from_config(cfg)
        legs = tuple(int(i) for i in legs)
        spread = np.asarray([f["spread"][i] for i in legs], dtype=float)
        peak = float(c["motor"]["peak_torque_nm"])
        m_r = (float(c["motor"]["rotor_inertia_kgm2"]) * float(cfg["rig"]["rotor_inertia_factor"])
               * sc.force_per_torque ** 2)
        return CylinderLaw(
            lead=float(c["screw_lead_m"]), nut_diameter=float(c["nut_diameter_m"]),
            force_per_torque=sc.force_per_torque, peak_torque=peak,
            peak_force=float(sc.torque_to_force(peak)),
            rotor_mass=m_r if rotor_inertia else 0.0,
            coulomb_offset=np.maximum(f["coulomb_offset_n"] * spread, _MIN_COULOMB_N),
            coulomb_slope=f["coulomb_load_slope"] * spread,
            viscous=f["viscous_ns_per_m"] * spread,
            stribeck_gain=float(f["stribeck_gain"]),
            stribeck_velocity=float(f["stribeck_velocity_mps"]),
            noise_fraction=float(f["noise_fraction"]), noise_time=float(f["noise_time_s"]),
            seed=int(cfg["rig"]["seed"]), legs=legs)

    @property
    def n(self) -> int:
        return len(self.legs)

    # --- eq. (1) --------------------------------------------------------------------------
    def motor_force(self, torque_nm: ArrayLike) -> F64:
        """u = 2 pi T / P with T saturated at +-peak torque, N."""
        t = np.clip(np.asarray(torque_nm, dtype=float), -self.peak_torque, self.peak_torque)
        return t * self.force_per_torque

    def saturate_force(self, force_n: ArrayLike) -> F64:
        """An axial force limited to what the motor can produce (+-peak torque), N."""
        return np.clip(np.asarray(force_n, dtype=float), -self.peak_force, self.peak_force)

    @property
    def friction_factor(self) -> float:
        """sqrt(pi^2 D^2 + P^2) / P of eq. (1): u_f = factor * f (f the nut's friction)."""
        return math.sqrt(math.pi ** 2 * self.nut_diameter ** 2 + self.lead ** 2) / self.lead

    def nut_friction(self, u_f: ArrayLike) -> F64:
        """The friction f on the nut's thread that the equivalent friction u_f stands for (N)."""
        return np.asarray(u_f, dtype=float) / self.friction_factor

    # --- eqs. (2)-(3) with the rig's deviations -------------------------------------------
    def coulomb(self, axial_load_n: ArrayLike, noise_factor: ArrayLike = 1.0) -> F64:
        """Fc(F_L) = (offset + slope |F_L|) * spread * noise factor, N."""
        fl = np.abs(np.asarray(axial_load_n, dtype=float))
        return (self.coulomb_offset + self.coulomb_slope * fl) * np.asarray(noise_factor)

    def slip_level(self, velocity: ArrayLike, axial_load_n: ArrayLike,
                   noise_factor: ArrayLike = 1.0) -> F64:
        """The Coulomb-plus-Stribeck magnitude Fc (1 + g exp(-(v/vs)^2)), N."""
        v = np.asarray(velocity, dtype=float)
        bump = 1.0 + self.stribeck_gain * np.exp(-(v / self.stribeck_velocity) ** 2)
        return self.coulomb(axial_load_n, noise_factor) * bump

    def breakaway(self, axial_load_n: ArrayLike, noise_factor: ArrayLike = 1.0) -> F64:
        """Static friction: the net driving force a leg at rest holds without moving, N."""
        return self.coulomb(axial_load_n, noise_factor) * (1.0 + self.stribeck_gain)

    def sliding_friction(self, velocity: ArrayLike, axial_load_n: ArrayLike,
                         noise_factor: ArrayLike = 1.0) -> F64:
        """u_f while sliding at ``velocity`` (v != 0): level(v) sgn(v) + Fv v, N."""
        v = np.asarray(velocity, dtype=float)
        return np.sign(v) * self.slip_level(v, axial_load_n, noise_factor) + self.viscous * v

    def paper_friction(self, velocity: ArrayLike, axial_load_n: ArrayLike) -> F64:
        """The paper's static model (eq. 2): sgn(v) Fc(F_L) + Fv v, no bump, no noise, N."""
        v = np.asarray(velocity, dtype=float)
        return np.sign(v) * self.coulomb(axial_load_n) + self.viscous * v


class CoulombNoise:
    """Slow random variation of each cylinder's Coulomb level, seeded and deterministic.

    A unit-variance Ornstein-Uhlenbeck process per cylinder, sampled exactly (AR(1)) on a fixed
    time grid of ``noise_time / 10`` and interpolated linearly, so the value at plant time t
    does not depend on how the caller chunks time. Cylinder i draws from its own stream
    (seed, i): the single-cylinder rig carrying cylinder i sees the same noise as platform leg i.
    ``factor(t) = max(1 + noise_fraction x(t), 0.05)`` multiplies Fc; the plant holds it over
    ``hold = noise_time / 100`` (evaluated at multiples of ``hold``), not per substep.
    """

    _BLOCK = 256

    def __init__(self, law: CylinderLaw) -> None:
        self.fraction = law.noise_fraction
        self.grid = law.noise_time / 10.0
        self.hold = law.noise_time / 100.0
        self._phi = math.exp(-self.grid / law.noise_time)
        self._sig = math.sqrt(1.0 - self._phi ** 2)
        self._rngs = [np.random.default_rng([law.seed, 1000 + i]) for i in law.legs]
        first = np.array([r.standard_normal() for r in self._rngs])  # stationary start
        self._knots = first[None, :]
        self._ones = np.ones(law.n)

    def _extend(self, k: int) -> None:
        while self._knots.shape[0] <= k:
            e = np.stack([r.standard_normal(self._BLOCK) for r in self._rngs], axis=1)
            out = np.empty_like(e)
            x = self._knots[-1].copy()
            for j in range(self._BLOCK):
                x = self._phi * x + self._sig * e[j]
                out[j] = x
            self._knots = np.concatenate([self._knots, out])

    def value(self, t: float) -> F64:
        """x(t), unit variance, shape (n,)."""
        s = max(t, 0.0) / self.grid
        k = int(s)
        self._extend(k + 1)
        w = s - k
        return (1.0 - w) * self._knots[k] + w * self._knots[k + 1]

    def factor(self, t: float) -> F64:
        if self.fraction == 0.0:
            return self._ones
        return np.maximum(1.0 + self.fraction * self.value(t), _MIN_NOISE_FACTOR)
