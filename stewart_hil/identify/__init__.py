"""Friction identification on a single cylinder (paper section 4.1), end to end over CAN.

- :mod:`.protocol`: the ``identify:`` section as a :class:`Protocol`, planned into strokes
  (:func:`plan`), checked before anything moves (:func:`check_plan`, :class:`ProtocolRefused`);
- :mod:`.runner`: the strokes in CSV (mode 9), one velocity command and one recorded row per SYNC,
  over any :class:`CylinderIO`; :mod:`.drive`: that IO over CAN (:class:`VelocityDrive`);
- :mod:`.weights`: the weight change between series (:class:`RigWeightChanger` for the emulated
  rig, :class:`InteractiveWeightChanger` for an operator);
- :mod:`.analysis`: the constant-velocity windows, the friction points and the fit of model (2)
  with F_c = a + b F_L, confidence intervals and the estimator's moving bounds (pure numpy);
- :mod:`.report`: friction.yaml, the summary, CSVs and plots; :mod:`.session`: all of it
  (:func:`identify`); :mod:`.cylinders`: once per cylinder, one friction.yaml with a law per leg
  (``--cylinders``); :mod:`.cli`: ``stewart-hil identify-friction``.
"""

from stewart_hil.identify.analysis import (
    FitResult,
    IdentificationError,
    Point,
    Recording,
    extract_points,
    fit_friction,
    select_window,
    true_curve_inside,
)
from stewart_hil.identify.protocol import (
    Plan,
    Protocol,
    ProtocolRefused,
    Stroke,
    check_plan,
    load_plan,
    plan,
)
from stewart_hil.identify.runner import CylinderIO, ProtocolAborted, Runner, Sample
from stewart_hil.identify.weights import (
    InteractiveWeightChanger,
    RigWeightChanger,
    WeightChangeAborted,
    WeightChanger,
)

__all__ = [
    "CylinderIO", "FitResult", "IdentificationError", "InteractiveWeightChanger", "Plan", "Point",
    "Protocol", "ProtocolAborted", "ProtocolRefused", "Recording", "RigWeightChanger", "Runner",
    "Sample", "Stroke", "WeightChangeAborted", "WeightChanger", "check_plan", "extract_points",
    "fit_friction", "load_plan", "plan", "select_window", "true_curve_inside",
]
