"""Control laws (paper section 3): RJTSC with the fast friction estimator, RJSC and PIDJSC with
the conservative one. Pure numpy: no CAN, no clock, no files (see docs/control.md).

    ctrl = make_controller("RJTSC", cfg, model)   # or RJTSC.from_config(cfg, model)
    ctrl.reset(table, y0=measured_legs)
    u = ctrl.update(k, y)                          # N, (6,), finite, saturated
    ctrl.status, ctrl.record()                     # flags and per-cycle internals
"""

from stewart_hil.control.filters import VelocityFilter
from stewart_hil.control.friction import FrictionEstimator, FrictionLaw, proj, sign_band
from stewart_hil.control.laws import (
    CONTROLLERS,
    PIDJSC,
    RECORD_FIELDS,
    RJSC,
    RJTSC,
    STATUS_FAULT,
    STATUS_NO_TABLE,
    STATUS_OK,
    STATUS_SATURATED,
    STATUS_TABLE_CLAMPED,
    Controller,
    make_controller,
)
from stewart_hil.control.settings import (
    ControlContext,
    PIDSettings,
    RobustSettings,
    context_from_config,
)
from stewart_hil.control.tuning import TuneResult, tune_gains

__all__ = [
    "CONTROLLERS", "ControlContext", "Controller", "FrictionEstimator", "FrictionLaw", "PIDJSC",
    "PIDSettings", "RECORD_FIELDS", "RJSC", "RJTSC", "RobustSettings", "STATUS_FAULT",
    "STATUS_NO_TABLE", "STATUS_OK", "STATUS_SATURATED", "STATUS_TABLE_CLAMPED", "TuneResult",
    "VelocityFilter", "context_from_config", "make_controller", "proj", "sign_band",
    "tune_gains",
]
