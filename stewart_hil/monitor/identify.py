"""The live view of ``stewart-hil identify-friction --monitor``: the channels that make sense there.

The identification has its own loop (:mod:`stewart_hil.identify.runner`: one velocity command and
one sample per SYNC on one cylinder) and keeps its recording in memory; with ``--monitor`` each
sample also goes into a small shared ring (:class:`stewart_hil.spool.Ring`: ten float64, written
in place on the loop's thread, about a microsecond; no writer process) that the monitor's process
reads exactly as it reads a run's rows (:mod:`stewart_hil.monitor.live`). Channels:

- ``/cylinder`` (``stewart_hil.IdentifySample``): time, stroke, protocol phase, weight (kg), the
  velocity command and the measured position, velocity and motor force (SI), torque (per mille);
- ``/drive`` (``stewart_hil.IdentifyDrive``): the statusword and its CiA 402 state;
- ``/tf`` and ``/scene``: the cylinder on its stand in 3-D (the rod out by the measured length,
  the weight on top);
- ``/events`` (foxglove.Log): stroke starts and ends, protocol phases (weight change, approach),
  drive state changes and faults; ``/monitor``: the monitor's own counts.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from stewart_hil import cia402
from stewart_hil.monitor.channels import (
    LOG,
    LOG_ERROR,
    LOG_INFO,
    SCENE,
    STATS,
    TF,
    ChannelDef,
    SCHEMAS,
    _obj,
    _state,
    stamp,
)

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

#: the identification's phases (stewart_hil.identify.analysis.PHASE_*)
PHASES = {0: "idle", 1: "accel", 2: "cruise", 3: "decel", 4: "hold"}

SCHEMAS["stewart_hil.IdentifySample"] = _obj(
    "stewart_hil.IdentifySample", "One SYNC of the friction identification (one cylinder): "
    "time (s), stroke (-1 between strokes), phase, weight (kg), velocity command and measured "
    "velocity (m/s), position (m), motor force (N, from torque actual), torque (per mille)",
    {"t": {"type": "number"}, "stroke": {"type": "integer"}, "phase": {"type": "string"},
     "weight_kg": {"type": ["number", "null"]}, "v_cmd_mps": {"type": ["number", "null"]},
     "x_m": {"type": ["number", "null"]}, "v_mps": {"type": ["number", "null"]},
     "force_n": {"type": ["number", "null"]}, "torque_permille": {"type": ["number", "null"]}})
SCHEMAS["stewart_hil.IdentifyDrive"] = _obj(
    "stewart_hil.IdentifyDrive", "The drive under test: node id, statusword, CiA 402 state",
    {"t": {"type": "number"}, "node_id": {"type": "integer"},
     "statusword": {"type": ["integer", "null"]}, "state": {"type": "string"}})

CYLINDER = ChannelDef("/cylinder", "stewart_hil.IdentifySample", "the identification's samples")
DRIVE = ChannelDef("/drive", "stewart_hil.IdentifyDrive", "the drive under test")
IDENTIFY_CHANNELS = (CYLINDER, DRIVE, TF, SCENE, LOG, STATS)
COLUMNS = ("t", "stroke", "phase", "v_cmd", "x", "v", "force", "torque_pm", "statusword",
           "weight")


def _n(x: float) -> float | None:
    """A JSON number: None for NaN and infinities (json would write NaN, which is not JSON)."""
    return x if math.isfinite(x) else None


@dataclass(frozen=True)
class IdentifySettings:
    node_id: int
    total_strokes: int
    travel_min_m: float
    travel_max_m: float

    @staticmethod
    def from_plan(cfg: "Config", plan: Any) -> "IdentifySettings":
        p = plan.protocol
        return IdentifySettings(int(p.node_id), len(plan.strokes), float(p.travel_min_m),
                                float(p.travel_max_m))

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @staticmethod
    def from_json(text: str) -> "IdentifySettings":
        return IdentifySettings(**json.loads(text))


class IdentifyMessages:
    """The identification's messages from its samples (rows of ``COLUMNS``)."""

    def __init__(self, settings: IdentifySettings, columns: Sequence[str]) -> None:
        self.s = settings
        ix = {c: i for i, c in enumerate(columns)}
        self.ix = ix
        self.i_t = ix["t"]
        self.dumps = json.JSONEncoder(separators=(",", ":")).encode
        self._last: tuple[int, int, int] | None = None     # stroke, phase, statusword

    def _vals(self, r: np.ndarray) -> dict[str, Any]:
        v = r.tolist()
        ix = self.ix
        return {k: v[ix[k]] for k in COLUMNS}

    def row(self, r: np.ndarray, ns: int) -> list[tuple[str, bytes]]:
        v = self._vals(r)
        sw = v["statusword"]
        phase = PHASES.get(int(v["phase"]) if v["phase"] == v["phase"] else -1, "-")
        sample = {"t": v["t"], "stroke": int(v["stroke"]) if v["stroke"] == v["stroke"] else -1,
                  "phase": phase, "weight_kg": _n(v["weight"]), "v_cmd_mps": _n(v["v_cmd"]),
                  "x_m": _n(v["x"]), "v_mps": _n(v["v"]), "force_n": _n(v["force"]),
                  "torque_permille": _n(v["torque_pm"])}
        drive = {"t": v["t"], "node_id": self.s.node_id,
                 "statusword": int(sw) if sw == sw else None, "state": _state(sw)}
        return [(CYLINDER.topic, self.dumps(sample).encode()),
                (DRIVE.topic, self.dumps(drive).encode()),
                (TF.topic, self.transforms(v, ns))]

    def transforms(self, v: dict[str, Any], ns: int) -> bytes:
        x = v["x"] if math.isfinite(v["x"]) else self.s.travel_min_m
        ts = stamp(ns)
        ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
        return self.dumps({"transforms": [
            {"timestamp": ts, "parent_frame_id": "base", "child_frame_id": "leg0",
             "translation": {"x": 0.0, "y": 0.0, "z": 0.05}, "rotation": ident},
            {"timestamp": ts, "parent_frame_id": "leg0", "child_frame_id": "rod0",
             "translation": {"x": 0.0, "y": 0.0, "z": float(x)}, "rotation": ident}]}).encode()

    def scene(self, ns: int) -> bytes:
        ts = stamp(ns)
        housing = 0.55 * self.s.travel_min_m
        rod = min(self.s.travel_min_m, self.s.travel_max_m - housing + 0.05)
        ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}

        def cyl(frame: str, eid: str, z: float, d: float, h: float, c: tuple[float, ...]
                ) -> dict[str, Any]:
            return {"timestamp": ts, "frame_id": frame, "id": eid,
                    "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True, "metadata": [],
                    "arrows": [], "cubes": [], "spheres": [], "lines": [], "triangles": [],
                    "texts": [], "models": [],
                    "cylinders": [{"pose": {"position": {"x": 0.0, "y": 0.0, "z": z},
                                            "orientation": ident},
                                   "size": {"x": d, "y": d, "z": h}, "bottom_scale": 1.0,
                                   "top_scale": 1.0,
                                   "color": dict(zip("rgba", c))}]}

        ents = [cyl("base", "stand", 0.025, 0.4, 0.05, (0.45, 0.47, 0.5, 1.0)),
                cyl("leg0", "housing0", housing / 2, 0.07, housing, (0.45, 0.47, 0.5, 1.0)),
                cyl("rod0", "rod0", -rod / 2, 0.035, rod, (0.75, 0.77, 0.8, 1.0)),
                cyl("rod0", "weight", 0.06, 0.25, 0.12, (0.8, 0.5, 0.2, 1.0))]
        return self.dumps({"deletions": [], "entities": ents}).encode()

    def log(self, ns: int, level: int, message: str) -> bytes:
        return self.dumps({"timestamp": stamp(ns), "level": level, "message": message,
                           "name": "stewart-hil identify-friction", "file": "",
                           "line": 0}).encode()

    def events_block(self, rows: np.ndarray) -> list[tuple[int, int, str]]:
        return [(i, lvl, text) for i, r in enumerate(rows) for lvl, text in self.events(r)]

    def events(self, r: np.ndarray) -> list[tuple[int, str]]:
        v = self._vals(r)
        stroke = int(v["stroke"]) if v["stroke"] == v["stroke"] else -1
        phase = int(v["phase"]) if v["phase"] == v["phase"] else -1
        sw = int(v["statusword"]) if v["statusword"] == v["statusword"] else -1
        last, self._last = self._last, (stroke, phase, sw)
        out: list[tuple[int, str]] = []
        t = f"t {v['t']:.3f} s"
        if last is None:
            out.append((LOG_INFO, f"{t}: identification started, node {self.s.node_id}, "
                                  f"{self.s.total_strokes} strokes"))
            last = (-1, -2, -1)
        if stroke != last[0]:
            if last[0] >= 0:
                out.append((LOG_INFO, f"{t}: stroke {last[0] + 1}/{self.s.total_strokes} done"))
            if stroke >= 0:
                out.append((LOG_INFO, f"{t}: stroke {stroke + 1}/{self.s.total_strokes}, weight "
                                      f"{v['weight']:g} kg, {v['v_cmd']:+.4f} m/s"
                            if v["v_cmd"] == v["v_cmd"] else
                            f"{t}: stroke {stroke + 1}/{self.s.total_strokes}"))
        elif stroke < 0 and phase != last[1] and phase == 0:
            out.append((LOG_INFO, f"{t}: between strokes (approach or weight change)"))
        if sw >= 0 and sw != last[2]:
            if sw & cia402.SW_FAULT and (last[2] < 0 or not last[2] & cia402.SW_FAULT):
                out.append((LOG_ERROR, f"{t}: node {self.s.node_id}: statusword "
                                       f"{cia402.state_name(sw)}"))
            elif last[2] < 0 or cia402.decode_state(sw) != cia402.decode_state(last[2]):
                out.append((LOG_INFO, f"{t}: node {self.s.node_id}: {_state(sw)}"))
        return out

    def can_event(self, cid: int, dlc: int, data: bytes, started: bool = True
                  ) -> tuple[int, str] | None:
        return None


__all__ = ["IDENTIFY_CHANNELS", "IdentifyMessages", "IdentifySettings", "LOG", "SCENE", "STATS"]
