"""Trajectory files: ``config/trajectories/NAME.yaml`` (or any path), validated like the config.

A file holds one mapping ``trajectory:`` with
  description: free text
  sines: a list of sinusoids, each {dof, amplitude, frequency_hz, phase_deg, offset}; dof is one of
         surge, sway, heave (amplitude and offset in m) or roll, pitch, yaw (amplitude and offset in
         degrees); phase_deg and offset are optional (0). Sinusoids add up, also on one DOF.
         An empty list is a hold (the motion stays at home for hold_start_s + hold_end_s).
  periods, ramp_in_s, ramp_out_s, hold_start_s, hold_end_s, envelope: optional; the defaults are
         ``control.trajectory`` of the configuration (see motion.SineMotion for the timeline).
Angles are converted to radians once, here. Every problem (unknown key, wrong type, NaN or
infinity, out of range) is a one-line :class:`ConfigError` naming the file and the dotted key.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stewart_hil.config.loader import Rule, load_yaml_file, validate_tree
from stewart_hil.errors import ConfigError
from stewart_hil.trajectory.motion import ANGULAR, DOFS, ENVELOPES, Sine, SineMotion

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

# Validation limits (what is meaningful at all); the workspace check does the physical job.
TRAJECTORY_RULES: dict[str, Rule] = {
    "trajectory.sines": Rule(any_length=True),
    "trajectory.sines.*.dof": Rule(choices=DOFS),
    "trajectory.sines.*.amplitude": Rule(ge=0.0, le=360.0),
    "trajectory.sines.*.frequency_hz": Rule(gt=0.0, le=100.0),
    "trajectory.sines.*.phase_deg": Rule(ge=-360.0, le=360.0),
    "trajectory.sines.*.offset": Rule(ge=-360.0, le=360.0),
    "trajectory.periods": Rule(ge=1, le=100000),
    "trajectory.*_s": Rule(ge=0.0, le=3600.0),
    "trajectory.envelope": Rule(choices=ENVELOPES),
}

_OPTIONAL_SINE = {"phase_deg": 0.0, "offset": 0.0}
_SINE_TEMPLATE = {"dof": "", "amplitude": 0.0, "frequency_hz": 0.0, **_OPTIONAL_SINE}
_TIMING_KEYS = ("periods", "ramp_in_s", "ramp_out_s", "hold_start_s", "hold_end_s", "envelope")


def trajectory_dir(cfg: "Config") -> Path:
    return Path(cfg.root) / "trajectories"


def list_trajectories(cfg: "Config") -> list[str]:
    return sorted(p.stem for p in trajectory_dir(cfg).glob("*.yaml"))


def resolve(name_or_path: str | Path, cfg: "Config") -> tuple[Path, str]:
    """(path, label): a bare name is config/trajectories/NAME.yaml, anything else a path."""
    s = str(name_or_path)
    p = Path(s)
    if p.suffix in (".yaml", ".yml") or "/" in s or p.exists():
        return p, s
    cand = trajectory_dir(cfg) / f"{s}.yaml"
    if not cand.exists():
        known = ", ".join(list_trajectories(cfg)) or "none"
        raise ConfigError(s, "", f"no trajectory named {s!r} in {trajectory_dir(cfg)} "
                                 f"(known: {known})")
    return cand, f"config/trajectories/{s}.yaml"


def load_trajectory(name_or_path: str | Path, cfg: "Config") -> SineMotion:
    """The motion of a trajectory file; SI inside. Raises a one-line ConfigError."""
    path, label = resolve(name_or_path, cfg)
    data = load_yaml_file(path, label)
    return parse_trajectory(data, label, cfg, name=path.stem)


def parse_trajectory(data: Any, label: str, cfg: "Config", name: str = "") -> SineMotion:
    defaults = cfg["control"]["trajectory"]
    template: dict[str, Any] = {"trajectory": {"description": "", "sines": [_SINE_TEMPLATE],
                                               **{k: defaults[k] for k in _TIMING_KEYS}}}
    if not isinstance(data, dict):
        raise ConfigError(label, "", "a trajectory file must hold a mapping `trajectory:`")
    tr = data.get("trajectory")
    merged: dict[str, Any] = dict(data)
    if isinstance(tr, dict):
        body: dict[str, Any] = {"description": ""}
        body.update({k: defaults[k] for k in _TIMING_KEYS})
        body.update(tr)
        sines = tr.get("sines")
        if isinstance(sines, list):
            body["sines"] = [({**_OPTIONAL_SINE, **s} if isinstance(s, dict) else s)
                             for s in sines]
        merged["trajectory"] = body
    elif tr is None and "trajectory" not in data:
        raise ConfigError(label, "trajectory", "missing key")
    v = validate_tree(merged, template, "", {}, label, TRAJECTORY_RULES)["trajectory"]
    sines = []
    for s in v["sines"]:
        dof = DOFS.index(s["dof"])
        k = math.pi / 180.0 if s["dof"] in ANGULAR else 1.0
        sines.append(Sine(dof=dof, amplitude=s["amplitude"] * k,
                          frequency_hz=s["frequency_hz"],
                          phase_rad=math.radians(s["phase_deg"]), offset=s["offset"] * k))
    return SineMotion(sines=tuple(sines), periods=v["periods"], ramp_in_s=v["ramp_in_s"],
                      ramp_out_s=v["ramp_out_s"], hold_start_s=v["hold_start_s"],
                      hold_end_s=v["hold_end_s"], envelope_kind=v["envelope"], name=name,
                      source=label, description=v["description"])
