"""The rig's physical plant: the electric cylinders (eqs. 1-3 with stick-slip, load-dependent
Coulomb friction, a Stribeck-like bump, reflected rotor inertia, torque saturation, end stops)
and the top platform as a free rigid body on six of them, integrated by MuJoCo.

Independent of the controller's model (``stewart_hil.model`` is never imported here).
Physics and numbers: docs/rig.md.
"""

from drives.plant.cylinder import CoulombNoise, CylinderLaw
from drives.plant.platform import PlatformPlant, platform_joints
from drives.plant.single import SingleCylinderPlant

__all__ = ["CoulombNoise", "CylinderLaw", "PlatformPlant", "SingleCylinderPlant",
           "platform_joints"]
