"""A tiny stand-in plant with the real plants' interface, for tests and benchmarks of the CAN side.

Each leg is an independent mass on a spring and damper around a rest length, driven by its motor
torque through the screw (u = 2 pi T / P). It is deterministic and costs a few microseconds per
period, so tests of the drive protocol do not depend on MuJoCo or on the real plant's physics. The
numbers are test fixtures, not rig parameters: the rig's physics lives in drives/plant and config.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]


class SpringPlant:
    """``n`` legs: m x'' = 2 pi T / lead - k (x - rest) - c x', semi-implicit Euler substeps."""

    def __init__(self, n: int = 6, *, rest_m: float | ArrayLike = 0.8, lead_m: float = 0.005,
                 mass_kg: float = 30.0, stiffness_n_per_m: float = 2000.0,
                 damping_ns_per_m: float = 400.0, max_substep_s: float = 0.0005) -> None:
        self.n = n
        self.rest = np.broadcast_to(np.asarray(rest_m, dtype=float), (n,)).copy()
        self.force_per_torque = 2.0 * math.pi / lead_m
        self.m, self.k, self.c = mass_kg, stiffness_n_per_m, damping_ns_per_m
        self.h = max_substep_s
        self.t = 0.0
        self.advances = 0
        self.last_torque = np.zeros(n)
        self.reset()

    def reset(self, pose: ArrayLike | None = None) -> None:
        """At rest; ``pose`` here means the leg lengths (n,), default the rest lengths."""
        self.x = self.rest.copy() if pose is None else np.asarray(pose, dtype=float).reshape(
            self.n).copy()
        self.v = np.zeros(self.n)
        self.t = 0.0

    def advance(self, motor_torque_nm: ArrayLike, dt: float) -> None:
        tq = np.asarray(motor_torque_nm, dtype=float).reshape(self.n)
        self.last_torque = tq.copy()
        u = tq * self.force_per_torque
        steps = max(1, math.ceil(dt / self.h - 1e-9))
        h = dt / steps
        x, v = self.x, self.v
        for _ in range(steps):
            a = (u - self.k * (x - self.rest) - self.c * v) / self.m
            v = v + h * a
            x = x + h * v
        self.x, self.v = x, v
        self.t += dt
        self.advances += 1

    def leg_lengths(self) -> F64:
        return self.x.copy()

    def leg_velocities(self) -> F64:
        return self.v.copy()

    def axial_loads(self) -> F64:
        return self.k * (self.x - self.rest) + self.c * self.v

    def pose(self) -> F64:
        return self.x.copy()
