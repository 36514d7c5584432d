"""stewart-hil: a hardware-in-the-loop controller for 6-DOF electric Stewart platforms."""

__version__ = "0.1.0"
