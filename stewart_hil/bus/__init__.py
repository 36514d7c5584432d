"""The CAN side of the controller: CANopen commissioning (through the ``canopen`` library), the
PDO hot path, the ros2_control-style hardware interface, the bus-load budget and the CAN log.

Only :class:`DriveInterface` is needed to run drives; docs/can.md describes the design. The
commissioning tools of real drives (`stewart-hil drives scan | check | configure`) are in
:mod:`stewart_hil.bus.tools` (docs/hardware.md).
"""

from stewart_hil.bus.budget import Budget, check_budget, compute_budget, frame_bits
from stewart_hil.bus.expected import Difference, DriveConfigMismatch, expected_objects
from stewart_hil.bus.hardware import BusEvent, DriveInterface, Lifecycle, Measurement
from stewart_hil.bus.pdo import PdoLayout
from stewart_hil.bus.trace import Recorder, Replay, replay

__all__ = [
    "Budget",
    "BusEvent",
    "Difference",
    "DriveConfigMismatch",
    "DriveInterface",
    "Lifecycle",
    "Measurement",
    "PdoLayout",
    "Recorder",
    "Replay",
    "check_budget",
    "compute_budget",
    "expected_objects",
    "frame_bits",
    "replay",
]
