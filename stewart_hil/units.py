"""Unit conversions at the CAN edge, in one place for both sides of the link.

Inside the code everything is SI (m, N, s). On the wire, as on a Kollmorgen AKD:
- 0x6071 target torque / 0x6077 torque actual: INTEGER16, per-mille of the motor's rated torque;
- 0x6064 position actual: INTEGER32 counts (``counts_per_rev`` per motor revolution);
- 0x606C velocity actual / 0x60FF target velocity: INTEGER32 counts per second.
A leg's length is ``length_at_zero_counts_m`` + counts * lead / counts_per_rev; a leg force is
u = 2 pi T / P (eq. 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

INT16_MAX = 32767
INT32_MAX = 2**31 - 1


@dataclass(frozen=True)
class Scaling:
    lead_m: float
    rated_torque_nm: float
    counts_per_rev: int
    length_at_zero_m: float

    @staticmethod
    def from_config(cfg: "Config") -> "Scaling":
        c = cfg["cylinder"]
        return Scaling(c["screw_lead_m"], c["motor"]["rated_torque_nm"],
                       c["encoder_counts_per_rev"], c["length_at_zero_counts_m"])

    # force <-> torque (eq. 1: u = 2 pi T / P)
    @property
    def force_per_torque(self) -> float:
        return 2.0 * math.pi / self.lead_m

    def torque_to_force(self, torque_nm: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(torque_nm, dtype=float) * self.force_per_torque

    def force_to_torque(self, force_n: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(force_n, dtype=float) / self.force_per_torque

    # torque <-> per-mille of rated torque (INTEGER16)
    @property
    def force_per_permille(self) -> float:
        """Leg force of one per-mille step (the torque quantisation seen as a force), N."""
        return self.rated_torque_nm * 1e-3 * self.force_per_torque

    def force_to_permille(self, force_n: ArrayLike) -> NDArray[np.int64]:
        """Rounded and clipped to INTEGER16. Non-finite input is a caller error (never sent)."""
        p = np.rint(np.asarray(force_n, dtype=float) / self.force_per_permille)
        return np.clip(p, -INT16_MAX, INT16_MAX).astype(np.int64)

    def permille_to_force(self, permille: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(permille, dtype=float) * self.force_per_permille

    def permille_to_torque(self, permille: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(permille, dtype=float) * (self.rated_torque_nm * 1e-3)

    def torque_to_permille(self, torque_nm: ArrayLike) -> NDArray[np.int64]:
        p = np.rint(np.asarray(torque_nm, dtype=float) / (self.rated_torque_nm * 1e-3))
        return np.clip(p, -INT16_MAX, INT16_MAX).astype(np.int64)

    # position <-> counts (INTEGER32)
    @property
    def metres_per_count(self) -> float:
        return self.lead_m / self.counts_per_rev

    def counts_to_length(self, counts: ArrayLike) -> NDArray[np.float64]:
        return self.length_at_zero_m + np.asarray(counts, dtype=float) * self.metres_per_count

    def length_to_counts(self, length_m: ArrayLike) -> NDArray[np.int64]:
        """Encoder sampling: floor, as an incremental count would read."""
        c = np.floor((np.asarray(length_m, dtype=float) - self.length_at_zero_m)
                     / self.metres_per_count)
        return np.clip(c, -INT32_MAX, INT32_MAX).astype(np.int64)

    # velocity <-> counts per second (INTEGER32)
    def counts_per_s_to_velocity(self, cps: ArrayLike) -> NDArray[np.float64]:
        return np.asarray(cps, dtype=float) * self.metres_per_count

    def velocity_to_counts_per_s(self, v_mps: ArrayLike) -> NDArray[np.int64]:
        c = np.rint(np.asarray(v_mps, dtype=float) / self.metres_per_count)
        return np.clip(c, -INT32_MAX, INT32_MAX).astype(np.int64)


# Reports: pose errors with translation in mm and rotation in degrees (as the paper).
POSE_REPORT_UNITS = ("mm", "mm", "mm", "deg", "deg", "deg")
_MM_PER_M = 1e3
_DEG_PER_RAD = 180.0 / math.pi
_POSE_REPORT_SCALE = np.array([_MM_PER_M] * 3 + [_DEG_PER_RAD] * 3)


def pose_to_report(q: ArrayLike) -> NDArray[np.float64]:
    """A pose or pose error (..., 6) in SI -> mm for translations, degrees for rotations."""
    return np.asarray(q, dtype=float) * _POSE_REPORT_SCALE


# Reports: leg (joint-space) lengths and errors in mm.
LEG_REPORT_UNIT = "mm"


def legs_to_report(y: ArrayLike) -> NDArray[np.float64]:
    """Leg lengths or leg errors (..., 6) in m -> mm."""
    return np.asarray(y, dtype=float) * _MM_PER_M


def pose_from_report(q: ArrayLike) -> NDArray[np.float64]:
    """The inverse of :func:`pose_to_report` (config and trajectory files give mm/deg)."""
    return np.asarray(q, dtype=float) / _POSE_REPORT_SCALE


# Reports: timing in microseconds.
_US_PER_S = 1e6


def seconds_to_report(t: ArrayLike) -> NDArray[np.float64]:
    """Durations (s) -> us (timing reports and the monitor's timing channel)."""
    return np.asarray(t, dtype=float) * _US_PER_S
