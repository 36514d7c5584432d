"""The single-cylinder friction rig (paper Fig. 4): one vertical cylinder lifting a weight.

The same cylinder model as the platform's legs (``drives.plant.cylinder`` and the engine's
friction constraint): the cylinder is a tendon from a base site at the origin to a site on the
weight, which slides along z. It carries the friction spread (and the Coulomb noise stream) of
rig cylinder ``rig.single.cylinder_index``. The weight's gravity compresses the cylinder, so at
rest F_L = weight * g.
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

# A weight of 0 kg is allowed; MuJoCo needs a positive body mass (numerical, not physical).
_MIN_MASS_KG = 1e-6


class SingleCylinderPlant(TendonPlant):
    """One vertical cylinder carrying ``rig.single.weight_kg``; arrays have shape (1,)."""

    def __init__(self, cfg: "Config", *, friction: bool = True, rotor_inertia: bool = True,
                 integrator: str | None = None, max_substep: float | None = None) -> None:
        s = cfg["rig"]["single"]
        self.cylinder_index = int(s["cylinder_index"])
        self._l0 = float(s["initial_length_m"])
        law = CylinderLaw.from_config(cfg, [self.cylinder_index], rotor_inertia=rotor_inertia)
        w = max(float(s["weight_kg"]), _MIN_MASS_KG)
        world = (f'<site name="b0" pos="0 0 0"/><body name="weight" pos="0 0 {fmt(self._l0)}">'
                 f'<joint name="slide" type="slide" axis="0 0 1"/>'
                 f'<inertial pos="0 0 0" mass="{fmt(w)}" diaginertia="1 1 1"/>'
                 f'<site name="t0" pos="0 0 0"/></body>')
        super().__init__(cfg, law, world, friction=friction, integrator=integrator,
                         max_substep=max_substep, gravity=float(cfg["platform"]["gravity_mps2"]))
        self._body = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "weight")
        self.weight_kg = float(s["weight_kg"])
        self.reset()

    def reset(self, length: float | None = None, velocity: float = 0.0) -> None:
        """Start at ``length`` (m, default rig.single.initial_length_m), at rest unless a leg
        ``velocity`` (m/s) is given; plant time restarts at 0."""
        L = self._l0 if length is None else float(length)
        self._start([L - self._l0], [float(velocity)])

    def advance(self, motor_torque_nm: ArrayLike, dt: float) -> None:
        """Hold the motor torque (shape (1,), N m, saturated at the peak) over ``dt`` seconds."""
        self._advance_torque(motor_torque_nm, dt)

    def advance_forces(self, force_n: ArrayLike, dt: float) -> None:
        """As :meth:`advance` with the axial motor force u (N)."""
        self._advance(np.asarray(force_n, dtype=float).reshape(1), dt)

    def set_weight(self, kg: float) -> None:
        """Change the carried weight (kg) from the next substep on."""
        kg = float(kg)
        if kg < 0.0 or not math.isfinite(kg):
            raise ValueError("weight must be >= 0 kg")
        m, d = self.model, self.data
        keep = self._save()
        m.body_mass[self._body] = max(kg, _MIN_MASS_KG)
        mujoco.mj_setConst(m, d)
        self._restore(keep)
        self._stuck = False          # the loads change: the next interval runs substep by substep
        self.weight_kg = kg

    def set_payload(self, extra_mass_kg: float, com_m: ArrayLike | None = None) -> None:
        """Same as set_weight(rig.single.weight_kg + extra) (``com_m`` is ignored)."""
        self.set_weight(float(self.cfg["rig"]["single"]["weight_kg"]) + float(extra_mass_kg))

    def length(self) -> float:
        return float(self.data.ten_length[0])

    def pose(self) -> F64:
        """(1,) the weight's height above the cylinder's base joint (= the leg length), m."""
        return self.leg_lengths()

    def pose_velocity(self) -> F64:
        return self.leg_velocities()
