"""The workspace check of a tabulated motion, before anything moves.

Three limits per leg and sample, each violation reported as one line naming the time, the leg
(1-based, as on the rig) and the limit:
- length: leg_min_m + margin <= y_d <= leg_max_m - margin (``platform.geometry``,
  ``control.workspace.leg_margin_m``);
- velocity: |y_d_dot| <= velocity_fraction * max_speed_rpm / 60 * lead (the motor's speed limit
  seen at the leg);
- force: |u_nom| <= force_fraction * peak_torque * 2 pi / lead, where u_nom is the nominal leg
  force the motion needs: M0 y_ddot_d + C0 y_dot_d + G0 + sgn(y_dot_d) Fc(|F_L|) + Fv y_dot_d
  with the nominal friction law of ``cylinder.friction`` (eqs. 2, 6).
The earliest violation is reported (the lowest leg number first at equal times).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from stewart_hil.errors import ConfigError
from stewart_hil.trajectory.table import Table

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config


class WorkspaceError(ConfigError):
    """A desired motion leaves the workspace. One line: source, time, leg and limit."""

    def __init__(self, source: str, t: float, leg: int, what: str, message: str) -> None:
        self.t = t
        self.leg = leg
        self.what = what
        super().__init__(source, f"t={t:.3f} s", f"leg {leg}: {message}")


@dataclass(frozen=True)
class WorkspaceLimits:
    leg_min_m: float
    leg_max_m: float
    margin_m: float
    max_velocity_mps: float
    max_force_n: float
    coulomb_offset_n: float
    coulomb_load_slope: float
    viscous_ns_per_m: float

    @staticmethod
    def from_config(cfg: "Config") -> "WorkspaceLimits":
        g = cfg["platform"]["geometry"]
        c = cfg["cylinder"]
        w = cfg["control"]["workspace"]
        lead = c["screw_lead_m"]
        v_max = c["motor"]["max_speed_rpm"] / 60.0 * lead * w["velocity_fraction"]
        f_max = c["motor"]["peak_torque_nm"] * 2.0 * math.pi / lead * w["force_fraction"]
        f = c["friction"]
        return WorkspaceLimits(g["leg_min_m"], g["leg_max_m"], w["leg_margin_m"], v_max, f_max,
                               f["coulomb_offset_n"], f["coulomb_load_slope"],
                               f["viscous_ns_per_m"])


def nominal_force(table: Table, lim: WorkspaceLimits) -> np.ndarray:
    """u_nom (N, 6): the nominal leg force of the desired motion, friction included."""
    u = (np.einsum("nij,nj->ni", table.M0, table.y_d_ddot)
         + np.einsum("nij,nj->ni", table.C0, table.y_d_dot) + table.G0)
    fc = lim.coulomb_offset_n + lim.coulomb_load_slope * np.abs(table.F_L)
    return u + np.sign(table.y_d_dot) * fc + lim.viscous_ns_per_m * table.y_d_dot


def check_workspace(table: Table, lim: WorkspaceLimits, source: str = "") -> None:
    """Raise :class:`WorkspaceError` at the first violation; return None if the motion fits."""
    src = source or table.name or "trajectory"
    lo = lim.leg_min_m + lim.margin_m
    hi = lim.leg_max_m - lim.margin_m
    u = nominal_force(table, lim)
    finite = (np.isfinite(table.y_d) & np.isfinite(table.y_d_dot) & np.isfinite(u))
    checks = [
        (~finite, "finite", lambda k, i: "non-finite desired value"),
        (table.y_d < lo, "length",
         lambda k, i: f"length {table.y_d[k, i]:.4f} m below the limit {lo:.4f} m "
                      f"(leg_min_m {lim.leg_min_m:g} + margin {lim.margin_m:g})"),
        (table.y_d > hi, "length",
         lambda k, i: f"length {table.y_d[k, i]:.4f} m above the limit {hi:.4f} m "
                      f"(leg_max_m {lim.leg_max_m:g} - margin {lim.margin_m:g})"),
        (np.abs(table.y_d_dot) > lim.max_velocity_mps, "velocity",
         lambda k, i: f"velocity {table.y_d_dot[k, i]:+.4f} m/s beyond the limit "
                      f"{lim.max_velocity_mps:.4f} m/s (motor speed)"),
        (np.abs(u) > lim.max_force_n, "force",
         lambda k, i: f"nominal force {u[k, i]:+.1f} N beyond the limit "
                      f"{lim.max_force_n:.1f} N (motor peak torque)"),
    ]
    first: tuple[int, int, str, str] | None = None
    for mask, what, msg in checks:
        if not mask.any():
            continue
        flat = int(np.argmax(mask.reshape(-1)))
        k, i = divmod(flat, 6)
        if first is None or (k, i) < (first[0], first[1]):
            first = (k, i, what, msg(k, i))
    if first is not None:
        k, i, what, text = first
        raise WorkspaceError(src, float(table.t[k]), i + 1, what, text)
