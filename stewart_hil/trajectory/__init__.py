"""Desired motions: trajectory files, smooth segments, the per-cycle table and the workspace check.

Typical use (the run and the comparison):

    motion = load_trajectory("roll", cfg)                  # config/trajectories/roll.yaml
    table = prepare(motion, cfg, model)                    # tabulated at run.period_s, checked
    ctrl.reset(table)                                      # the controller reads rows of it
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from stewart_hil.trajectory.loader import list_trajectories, load_trajectory, parse_trajectory
from stewart_hil.trajectory.motion import (
    ANGULAR,
    DOFS,
    ENVELOPES,
    Hold,
    Motion,
    Quintic,
    Sequence,
    Sine,
    SineMotion,
    envelope,
    hold,
    move,
    stop_from,
)
from stewart_hil.trajectory.table import Table, tabulate
from stewart_hil.trajectory.workspace import (
    WorkspaceError,
    WorkspaceLimits,
    check_workspace,
    nominal_force,
)

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config
    from stewart_hil.model import Model


def prepare(motion: "Motion | str", cfg: "Config", model: "Model | None" = None,
            period: float | None = None) -> Table:
    """Load (if a name or path), tabulate at ``run.period_s`` (or ``period``) on the nominal
    model and check the workspace; raises ConfigError / WorkspaceError (one line)."""
    from stewart_hil.model import Model

    if not isinstance(motion, Motion):
        motion = load_trajectory(motion, cfg)
    model = model if model is not None else Model.from_config(cfg)
    table = tabulate(motion, model, period if period is not None else cfg["run"]["period_s"])
    check_workspace(table, WorkspaceLimits.from_config(cfg),
                    getattr(motion, "source", "") or motion.name)
    return table


__all__ = [
    "ANGULAR", "DOFS", "ENVELOPES", "Hold", "Motion", "Quintic", "Sequence", "Sine",
    "SineMotion", "Table", "WorkspaceError", "WorkspaceLimits", "check_workspace", "envelope",
    "hold", "list_trajectories", "load_trajectory", "move", "nominal_force", "parse_trajectory",
    "prepare", "stop_from", "tabulate",
]
