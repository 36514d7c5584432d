"""The model object: joint layout and nominal inertial parameters (frozen, SI)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class Model:
    """Geometry and nominal dynamics of a 6-UPS Stewart platform.

    base: (6, 3) base joint positions in {B}, m (the origin of {B} is the platform's home pose).
    top: (6, 3) top joint positions in {T}, m.
    mass: platform mass, kg. inertia: (3,) principal inertia about the centre of mass in {T},
    kg m^2. com: (3,) centre of mass in {T}, m. gravity: m/s^2 (acts along -z of {B}).
    actuator_mass: (6,) joint-space mass of each cylinder's moving parts (reflected rotor
    inertia J_r (2 pi / P)^2), kg; zero for the bare platform of the paper's eq. (6).
    """

    base: F64
    top: F64
    home_height: float
    leg_min: float
    leg_max: float
    mass: float
    inertia: F64
    com: F64 = field(default_factory=lambda: np.zeros(3))
    gravity: float = 9.81
    actuator_mass: F64 = field(default_factory=lambda: np.zeros(6))

    @staticmethod
    def from_layout(base_radius: float, top_radius: float, base_angles_deg: Any,
                    top_angles_deg: Any, home_leg: float, **kw: Any) -> "Model":
        """Joints on two circles; {B} is placed at the home height given by ``home_leg``."""
        ab = np.radians(np.asarray(base_angles_deg, dtype=float))
        at = np.radians(np.asarray(top_angles_deg, dtype=float))
        b = np.stack([base_radius * np.cos(ab), base_radius * np.sin(ab), np.zeros(6)], axis=1)
        t = np.stack([top_radius * np.cos(at), top_radius * np.sin(at), np.zeros(6)], axis=1)
        horiz = np.linalg.norm(t[:, :2] - b[:, :2], axis=1)
        # Legs may differ in horizontal span; home is where the mean leg equals home_leg
        # (for the symmetric layouts used here all spans are equal).
        h = float(np.mean(np.sqrt(np.maximum(home_leg**2 - horiz**2, 1e-12))))
        b = b - np.array([0.0, 0.0, h])
        return Model(base=b, top=t, home_height=h, **kw)

    @staticmethod
    def from_config(cfg: "Config", *, rotor_inertia: bool = True) -> "Model":
        """The controller's nominal model from ``platform.*`` and ``cylinder.*``."""
        p = cfg["platform"]
        g = p["geometry"]
        c = cfg["cylinder"]
        lead = c["screw_lead_m"]
        m_act = c["motor"]["rotor_inertia_kgm2"] * (2.0 * math.pi / lead) ** 2
        return Model.from_layout(
            g["base_radius_m"], g["top_radius_m"], g["base_angles_deg"], g["top_angles_deg"],
            g["home_leg_m"], leg_min=g["leg_min_m"], leg_max=g["leg_max_m"],
            mass=p["mass_kg"], inertia=np.asarray(p["inertia_kgm2"], dtype=float),
            com=np.asarray(p["com_offset_m"], dtype=float), gravity=p["gravity_mps2"],
            actuator_mass=np.full(6, m_act if rotor_inertia else 0.0),
        )

    def with_(self, **kw: Any) -> "Model":
        """A copy with some fields replaced (e.g. the rig's true mass for a reference model)."""
        return replace(self, **kw)
