"""The platform model: geometry, kinematics and rigid-body dynamics. Pure numpy, SI units.

Pose q = [surge, sway, heave, roll, pitch, yaw] (m, m, m, rad, rad, rad) with X-Y-Z Euler
angles, R = Rx(roll) Ry(pitch) Rz(yaw); the base frame {B} coincides with the platform frame {T}
at home (q = 0), as in the paper's section 2.2. Every function accepts one pose (shape (6,)) or a
batch (shape (N, 6)) and returns arrays with the same leading shape.
"""

from stewart_hil.model.dynamics import (
    coriolis_matrix,
    gravity_vector,
    joint_space_terms,
    mass_matrix,
    task_space_terms,
)
from stewart_hil.model.geometry import Model
from stewart_hil.model.kinematics import (
    FKResult,
    ForwardKinematicsTracker,
    angular_velocity_matrix,
    forward_kinematics,
    inverse_kinematics,
    jacobian,
    jacobian_dot,
    leg_lengths,
    rotation,
)

__all__ = [
    "FKResult", "ForwardKinematicsTracker", "Model", "angular_velocity_matrix",
    "coriolis_matrix", "forward_kinematics", "gravity_vector", "inverse_kinematics", "jacobian", "jacobian_dot", "joint_space_terms",
    "leg_lengths", "mass_matrix", "rotation", "task_space_terms",
]
