"""The monitor's channels: topics, JSON schemas and the messages of one record row.

The live view (:mod:`stewart_hil.monitor.live`) and ``run.mcap`` (:mod:`stewart_hil.monitor.mcap`)
publish the same channels with the same bytes: every message is JSON (``json`` message encoding,
``jsonschema`` schemas), the project's own schemas below and Foxglove's well-known
``foxglove.FrameTransforms``, ``foxglove.SceneUpdate`` and ``foxglove.Log`` (vendored in
``schemas/``), which Foxglove's 3-D and Log panels show and PlotJuggler's JSON parser reads.

Everything is built from what is already recorded, in the monitor's own process: a record row
(``run.columns.json``), a CAN frame of the log's spool, and :class:`MonitorSettings` (geometry and
the friction law, from the configuration, built once by the run). The friction estimator's bounds
are computed here from the recorded load estimates (``fl_hat0..5``) with the estimator's own
arithmetic (:func:`stewart_hil.control.friction.coulomb_bounds`); events are the edges of the
``phase``, ``flags``, ``status`` and ``sw0..5`` columns, and EMCY and boot-up frames of the CAN
log. Units: SI in every channel (m, rad, N, s) except the tracking errors (mm, deg, as
``run.json``: :func:`stewart_hil.units.pose_to_report`) and the timing (us:
:func:`stewart_hil.units.seconds_to_report`), each named with its unit.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

import numpy as np

from stewart_hil import cia402
from stewart_hil.units import legs_to_report, pose_to_report, seconds_to_report

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

SCHEMA_DIR = Path(__file__).with_name("schemas")
DOF = ("x", "y", "z", "roll", "pitch", "yaw")
ERR_NAMES = ("x_mm", "y_mm", "z_mm", "roll_deg", "pitch_deg", "yaw_deg")
PHASE_NAMES = {0: "start", 1: "motion", 2: "stop", 3: "hold", 4: "safe_stop", 5: "enable"}
N = 6

# foxglove.Log levels
LOG_INFO, LOG_WARNING, LOG_ERROR = 2, 3, 4
# runtime.safety.FLAG_* (not imported: this module runs in the monitor's process without the
# runtime); tests/test_monitor.py checks they agree
FLAG_STALE, FLAG_BAD_FRAME, FLAG_TX_ERROR, FLAG_EVENT, FLAG_SAFE_STOP = 1, 2, 4, 8, 16
STATUS_FAULT = 4   # control.laws.STATUS_FAULT


#: one record of the monitor's event ring (the run's stop reasons): cycle, foxglove.Log level,
#: the text (UTF-8, NUL-padded)
EVENT = struct.Struct("<qB7x240s")


def pack_event(cycle: int, level: int, text: str) -> bytes:
    raw = text.encode("utf-8", "replace")[:240]
    return EVENT.pack(int(cycle), int(level), raw)


def unpack_event(rec: bytes) -> tuple[int, int, str]:
    cycle, level, raw = EVENT.unpack(rec)
    return cycle, level, raw.rstrip(b"\0").decode("utf-8", "replace")


# ------------------------------------------------------------------------------------------------
# Settings: what the messages need from the configuration, built once by the run


@dataclass(frozen=True)
class MonitorSettings:
    """Geometry (m), the friction law per leg (N, N s/m) and the run's constants. Plain lists,
    so that it travels to the monitor's process as JSON (the child loads no configuration)."""

    period_s: float
    node_ids: tuple[int, ...]
    controller: str
    moving_bounds: bool            # RJTSC: the fast estimator's set follows the load estimate
    coulomb_offset_n: tuple[float, ...]
    slope_lo: tuple[float, ...]
    slope_hi: tuple[float, ...]
    viscous_lo: tuple[float, ...]
    viscous_hi: tuple[float, ...]
    load_range_n: tuple[float, float]
    base: tuple[tuple[float, float, float], ...]     # base joints in {B} (m)
    top: tuple[tuple[float, float, float], ...]      # top joints in {T} (m)
    home_height: float
    leg_min: float
    leg_max: float

    @staticmethod
    def from_config(cfg: "Config", controller: str = "RJTSC") -> "MonitorSettings":
        from stewart_hil.control.settings import friction_law_from_config
        from stewart_hil.model import Model

        model = Model.from_config(cfg)
        law = friction_law_from_config(cfg)
        lo, hi = (float(x) for x in cfg["control"]["friction"]["load_range_n"])

        def legs(x: Any) -> tuple[float, ...]:
            return tuple(float(v) for v in np.broadcast_to(np.asarray(x, float), (N,)))

        return MonitorSettings(
            period_s=float(cfg["run"]["period_s"]),
            node_ids=tuple(int(n) for n in cfg["can"]["node_ids"]),
            controller=controller, moving_bounds=controller == "RJTSC",
            coulomb_offset_n=legs(law.coulomb_offset_n), slope_lo=legs(law.slope_lo),
            slope_hi=legs(law.slope_hi), viscous_lo=legs(law.viscous_lo),
            viscous_hi=legs(law.viscous_hi), load_range_n=(lo, hi),
            base=tuple(tuple(float(v) for v in p) for p in model.base),
            top=tuple(tuple(float(v) for v in p) for p in model.top),
            home_height=float(model.home_height), leg_min=float(model.leg_min),
            leg_max=float(model.leg_max))

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @staticmethod
    def from_json(text: str | dict[str, Any]) -> "MonitorSettings":
        d = json.loads(text) if isinstance(text, str) else dict(text)
        return MonitorSettings(**{k: (tuple(tuple(x) if isinstance(x, list) else x for x in v)
                                      if isinstance(v, list) else v) for k, v in d.items()})


# ------------------------------------------------------------------------------------------------
# Schemas


def _num() -> dict[str, Any]:
    return {"type": ["number", "null"]}


def _legs(desc: str) -> dict[str, Any]:
    return {"type": "array", "items": {"type": ["number", "null"]}, "minItems": N,
            "maxItems": N, "description": desc}


def _obj(title: str, desc: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "description": desc, "type": "object", "properties": props,
            "required": list(props)}


_POSE6 = {"type": "object", "properties": {k: _num() for k in DOF}, "required": list(DOF)}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
                                          "nsec": {"type": "integer", "minimum": 0}},
         "required": ["sec", "nsec"]}
_ROW = {"cycle": {"type": "integer"}, "t": {"type": "number", "description": "s (cycle x period)"},
        "phase": {"type": "string"}}

SCHEMAS: dict[str, dict[str, Any]] = {
    "stewart_hil.Pose": _obj(
        "stewart_hil.Pose", "Desired and measured (forward kinematics) pose relative to home: "
        "x, y, z in m, roll, pitch, yaw in rad (R = Rx Ry Rz); measured null where FK failed",
        {**_ROW, "desired": _POSE6, "measured": _POSE6, "fk_ok": {"type": "boolean"},
         "fk_iter": {"type": "integer"}}),
    "stewart_hil.TrackingError": _obj(
        "stewart_hil.TrackingError", "Measured minus desired: the pose in mm and deg, the legs "
        "(y - y_d) in mm; in_window: inside the motion's evaluated window (run.json)",
        {**_ROW, "pose": {"type": "object", "properties": {k: _num() for k in ERR_NAMES},
                          "required": list(ERR_NAMES)},
         "legs_mm": _legs("y - y_d per leg, mm"), "in_window": {"type": "boolean"}}),
    "stewart_hil.Legs": _obj(
        "stewart_hil.Legs", "Leg lengths (m) and commanded leg forces (N)",
        {**_ROW, "length_desired_m": _legs("y_d, m"), "length_m": _legs("measured y, m"),
         "force_n": _legs("commanded u, N")}),
    "stewart_hil.Friction": _obj(
        "stewart_hil.Friction", "The friction estimates with the sets they are projected on, "
        "and the load estimates: Coulomb Fc_hat in [coulomb_lo_n, coulomb_hi_n] (N; RJTSC: the "
        "fast estimator's moving set a + b_lo |F_L| .. a + b_hi |F_L|, else the fixed set), "
        "viscous Fv_hat in [viscous_lo, viscous_hi] (N s/m), load F_L_hat (N)",
        {**_ROW, "coulomb_n": _legs("Fc_hat, N"), "coulomb_lo_n": _legs("N"),
         "coulomb_hi_n": _legs("N"), "viscous_nspm": _legs("Fv_hat, N s/m"),
         "viscous_lo_nspm": _legs("N s/m"), "viscous_hi_nspm": _legs("N s/m"),
         "load_n": _legs("F_L_hat, N"), "moving": {"type": "boolean"}}),
    "stewart_hil.Drives": _obj(
        "stewart_hil.Drives", "Each drive as the master saw it: statusword, CiA 402 state, "
        "TPDO age (cycles); the cycle's safety flags and the law's status bits",
        {**_ROW, "node_id": {"type": "array", "items": {"type": "integer"}},
         "statusword": {"type": "array", "items": {"type": ["integer", "null"]}},
         "state": {"type": "array", "items": {"type": "string"}},
         "tpdo_age": _legs("cycles"), "max_age": _num(), "flags": {"type": "integer"},
         "flag_names": {"type": "array", "items": {"type": "string"}},
         "status": {"type": "integer"}}),
    "stewart_hil.Timing": _obj(
        "stewart_hil.Timing", "The cycle's timing in us (lateness null in lockstep)",
        {**_ROW, "lateness_us": _num(), "compute_us": _num(), "tpdo_latency_us": _num(),
         "rpdo_send_us": _num(), "cycle_us": _num()}),
    "stewart_hil.CanFrame": _obj(
        "stewart_hil.CanFrame", "One CAN frame of the run's log: wall-clock timestamp, 11-bit "
        "id, data bytes, received (rx) or sent; kind and node from the CiA 301 id ranges",
        {"timestamp": _TIME, "id": {"type": "integer"}, "dlc": {"type": "integer"},
         "rx": {"type": "boolean"}, "data": {"type": "array", "items": {"type": "integer"}},
         "kind": {"type": "string"}, "node": {"type": "integer"}}),
    "stewart_hil.MonitorStats": _obj(
        "stewart_hil.MonitorStats", "The live monitor's own counts (docs/monitor.md): rows read "
        "from the ring, rows the ring overwrote before the monitor read them, samples "
        "published, samples dropped from its bounded queue (oldest first), CAN frames read and "
        "missed",
        {"rows_read": {"type": "integer"}, "rows_missed": {"type": "integer"},
         "samples_published": {"type": "integer"}, "samples_dropped": {"type": "integer"},
         "frames_read": {"type": "integer"}, "frames_missed": {"type": "integer"},
         "rate_hz": {"type": "number"}, "queue": {"type": "integer"}}),
}


def foxglove_schema(name: str) -> dict[str, Any]:
    """One of Foxglove's vendored JSON schemas (``foxglove.Log`` ...)."""
    return json.loads((SCHEMA_DIR / f"{name}.json").read_text())


@dataclass(frozen=True)
class ChannelDef:
    topic: str
    schema_name: str
    description: str

    def schema(self) -> dict[str, Any]:
        return SCHEMAS[self.schema_name] if self.schema_name in SCHEMAS else \
            foxglove_schema(self.schema_name)

    def schema_bytes(self) -> bytes:
        return json.dumps(self.schema()).encode()


# topic -> schema; the order is the order of a row's messages
POSE = ChannelDef("/pose", "stewart_hil.Pose", "desired and measured pose")
ERRORS = ChannelDef("/tracking_error", "stewart_hil.TrackingError", "tracking errors")
LEGS = ChannelDef("/legs", "stewart_hil.Legs", "leg lengths and forces")
FRICTION = ChannelDef("/friction", "stewart_hil.Friction", "friction and load estimates")
DRIVES = ChannelDef("/drives", "stewart_hil.Drives", "drive states and statuswords")
TIMING = ChannelDef("/timing", "stewart_hil.Timing", "lateness, compute")
TF = ChannelDef("/tf", "foxglove.FrameTransforms", "frames of the platform")
SCENE = ChannelDef("/scene", "foxglove.SceneUpdate", "the platform in 3-D")
LOG = ChannelDef("/events", "foxglove.Log", "EMCY, faults, phase changes")
CAN = ChannelDef("/can", "stewart_hil.CanFrame", "every CAN frame (run.mcap only)")
STATS = ChannelDef("/monitor", "stewart_hil.MonitorStats", "the live monitor's counts (live only)")

ROW_CHANNELS = (POSE, ERRORS, LEGS, FRICTION, DRIVES, TIMING, TF)
#: what the live view serves and what run.mcap holds
LIVE_CHANNELS = ROW_CHANNELS + (SCENE, LOG, STATS)
MCAP_CHANNELS = ROW_CHANNELS + (SCENE, LOG, CAN)


# ------------------------------------------------------------------------------------------------
# Small helpers


def stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def quat_xyz(roll: float, pitch: float, yaw: float) -> dict[str, float]:
    """The unit quaternion of R = Rx(roll) Ry(pitch) Rz(yaw) (docs/model.md), x y z w."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    # qx * qy
    w1, x1, y1, z1 = cr * cp, sr * cp, cr * sp, sr * sp
    # (qx qy) * qz
    return {"x": x1 * cy + y1 * sy, "y": y1 * cy - x1 * sy, "z": z1 * cy + w1 * sy,
            "w": w1 * cy - z1 * sy}


def rotation_xyz(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rx @ ry @ rz


def _flag_names(f: int) -> list[str]:
    return [name for bit, name in ((FLAG_STALE, "stale"), (FLAG_BAD_FRAME, "bad_frame"),
                                   (FLAG_TX_ERROR, "tx_error"), (FLAG_EVENT, "drive_event"),
                                   (FLAG_SAFE_STOP, "safe_stop")) if f & bit]


def _state(sw: float) -> str:
    if sw != sw:
        return "-"
    st = cia402.decode_state(int(sw))
    return st.name if st is not None else f"0x{int(sw):04X}"


# ------------------------------------------------------------------------------------------------
# Message templates: JSON text with %s fields, filled from a row's values in one format call
# (``float.__str__`` is the shortest repr that round-trips, as ``json`` writes it); NaN and
# infinities become null (_fix). tests/test_monitor.py validates every message against its schema.

_PHASE_JSON = {k: f'"{v}"' for k, v in PHASE_NAMES.items()}
_HEAD = '"cycle":%s,"t":%s,"phase":%s'


#: a float field: 17 significant digits round-trip a double exactly (and format 2.3x faster than
#: float.__repr__, which the ``json`` module uses)
F = "%.17g"


def _six(names: Sequence[str]) -> str:
    return "{" + ",".join(f'"{k}":{F}' for k in names) + "}"


def _arr(n: int = N, f: str = F) -> str:
    return "[" + ",".join([f] * n) + "]"


def _bool(b: bool) -> str:
    return "true" if b else "false"


def _fix(text: str) -> str:
    """NaN and infinities (``str(float)``: nan, inf, -inf) as JSON null."""
    if "nan" in text or "inf" in text:
        text = text.replace("-inf", "null").replace("inf", "null").replace("nan", "null")
    return text


_T_POSE = ("{" + _HEAD + ',"desired":' + _six(DOF) + ',"measured":' + _six(DOF)
           + ',"fk_ok":%s,"fk_iter":%s}')
_T_ERR = "{" + _HEAD + ',"pose":' + _six(ERR_NAMES) + ',"legs_mm":' + _arr() + ',"in_window":%s}'
_T_LEGS = ("{" + _HEAD + ',"length_desired_m":' + _arr() + ',"length_m":' + _arr()
           + ',"force_n":' + _arr() + "}")
_T_FRICTION = ("{" + _HEAD + "".join(f',"{k}":' + _arr() for k in (
    "coulomb_n", "coulomb_lo_n", "coulomb_hi_n", "viscous_nspm", "viscous_lo_nspm",
    "viscous_hi_nspm", "load_n")) + ',"moving":%s}')
_T_DRIVES = ("{" + _HEAD + ',"node_id":' + _arr(f="%s") + ',"statusword":' + _arr(f="%s")
             + ',"state":' + _arr(f="%s") + ',"tpdo_age":' + _arr() + ',"max_age":' + F
             + ',"flags":%s,"flag_names":%s,"status":%s}')
_T_TIMING = ("{" + _HEAD + f',"lateness_us":{F},"compute_us":{F},"tpdo_latency_us":{F},'
             f'"rpdo_send_us":{F},"cycle_us":{F}}}')
_T_XF = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"{parent}","child_frame_id":'
         '"{child}","translation":{"x":%.17g,"y":%.17g,"z":%.17g},"rotation":{"x":%.17g,'
         '"y":%.17g,"z":%.17g,"w":%.17g}}')
_T_ROD = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"{parent}","child_frame_id":'
          '"{child}","translation":{"x":0.0,"y":0.0,"z":%.17g},"rotation":{"x":0.0,"y":0.0,'
          '"z":0.0,"w":1.0}}')
_T_CAN = ('{"timestamp":{"sec":%d,"nsec":%d},"id":%d,"dlc":%d,"rx":%s,"data":[%s],"kind":"%s",'
          '"node":%d}')


def _xf(t: str, parent: str, child: str) -> str:
    return t.replace("{parent}", parent).replace("{child}", child)


# ------------------------------------------------------------------------------------------------
# The messages


class Messages:
    """Builds the channels' JSON messages from record rows (one row: a float64 array in the order
    of ``columns``) at log time ``ns`` (nanoseconds since the epoch)."""

    #: the frames of the 3-D scene (foxglove.FrameTransforms); "base" is the root
    BASE, TOP, TOP_DESIRED = "base", "top", "top_desired"

    def __init__(self, settings: MonitorSettings, columns: Sequence[str]) -> None:
        self.s = settings
        ix = {c: i for i, c in enumerate(columns)}
        self.ix = ix

        def span(p: str) -> slice:
            return slice(ix[f"{p}0"], ix[f"{p}0"] + N)

        self.q_d, self.q, self.y_d, self.y, self.u = (span(p) for p in ("q_d", "q", "y_d", "y",
                                                                         "u"))
        self.fc, self.fv, self.fl, self.age, self.sw = (span(p) for p in ("fc_hat", "fv_hat",
                                                                          "fl_hat", "age", "sw"))
        (self.i_cycle, self.i_t, self.i_phase, self.i_fk_ok, self.i_fk_iter, self.i_max_age,
         self.i_status, self.i_window, self.i_flags) = (ix[c] for c in (
             "cycle", "t", "phase", "fk_ok", "fk_iter", "max_age", "status", "window", "flags"))
        self.i_timing = [ix[c] for c in ("lateness_s", "compute_s", "tpdo_latency_s",
                                         "rpdo_send_s", "cycle_s")]
        self.base = np.asarray(settings.base, dtype=float) + np.array([0, 0,
                                                                        settings.home_height])
        self.top = np.asarray(settings.top, dtype=float)
        self.a = np.asarray(settings.coulomb_offset_n)
        self.b_lo = np.asarray(settings.slope_lo)
        self.b_hi = np.asarray(settings.slope_hi)
        lmin, lmax = settings.load_range_n
        self.lo_max = self.a + self.b_lo * lmin
        self.hi_max = self.a + self.b_hi * lmax
        self.fv_lo = list(settings.viscous_lo)
        self.fv_hi = list(settings.viscous_hi)
        self.node_ids = list(settings.node_ids)
        self.dumps = json.JSONEncoder(separators=(",", ":")).encode
        # the viscous set is fixed: its text once
        fv = ",".join(F % x for x in self.fv_lo), ",".join(F % x for x in self.fv_hi)
        self._t_friction = (
            _T_FRICTION.replace('"viscous_lo_nspm":' + _arr(), f'"viscous_lo_nspm":[{fv[0]}]')
            .replace('"viscous_hi_nspm":' + _arr(), f'"viscous_hi_nspm":[{fv[1]}]')
            .replace('"moving":%s', f'"moving":{_bool(settings.moving_bounds)}'))
        self._i_edges = [self.i_phase, self.i_flags, self.i_status] + list(range(
            self.sw.start, self.sw.stop))
        self._base_l = self.base.tolist()
        parts = [_xf(_T_XF, self.BASE, self.TOP), _xf(_T_XF, self.BASE, self.TOP_DESIRED)]
        for i in range(N):
            parts += [_xf(_T_XF, self.BASE, f"leg{i}"), _xf(_T_ROD, f"leg{i}", f"rod{i}")]
        self._t_tf = '{"transforms":[' + ",".join(parts) + "]}"
        # event edges: the last row's phase, flags, status and statuswords
        self._last: dict[str, Any] | None = None
        self._last_edges: np.ndarray | None = None

    # -- per-row channels ------------------------------------------------------------------------

    def bounds(self, load_n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The Coulomb set for the recorded load estimates (control.friction.coulomb_bounds)."""
        if not self.s.moving_bounds:
            return self.lo_max, self.hi_max
        load = np.abs(load_n)
        return (np.clip(self.a + self.b_lo * load, self.lo_max, self.hi_max),
                np.clip(self.a + self.b_hi * load, self.lo_max, self.hi_max))

    def row(self, r: np.ndarray, ns: int) -> list[tuple[str, bytes]]:
        """The messages of every row channel (``ROW_CHANNELS``) for one row."""
        msgs = self.row_numeric(r)
        msgs.append((TF.topic, self.transforms(r, ns)))
        return msgs

    def row_numeric(self, r: np.ndarray) -> list[tuple[str, bytes]]:
        """The row channels but /tf (``ROW_CHANNELS[:-1]``) for one row."""
        v = r.tolist()
        phase = v[self.i_phase]
        head = (int(v[self.i_cycle]), v[self.i_t],
                _PHASE_JSON.get(int(phase) if phase == phase else -1, '"-"'))
        q, q_d = r[self.q], r[self.q_d]
        e = pose_to_report(q - q_d).tolist()
        ey = legs_to_report(r[self.y] - r[self.y_d]).tolist()
        lo, hi = self.bounds(r[self.fl])
        sws = v[self.sw]
        flags = int(v[self.i_flags]) if v[self.i_flags] == v[self.i_flags] else 0
        status = v[self.i_status]
        tv = seconds_to_report(r[self.i_timing]).tolist()
        fk_iter = v[self.i_fk_iter]
        out = [
            _T_POSE % (*head, *v[self.q_d], *v[self.q], _bool(v[self.i_fk_ok] == 1.0),
                       int(fk_iter) if fk_iter == fk_iter else 0),
            _T_ERR % (*head, *e, *ey, _bool(v[self.i_window] == 1.0)),
            _T_LEGS % (*head, *v[self.y_d], *v[self.y], *v[self.u]),
            self._t_friction % (*head, *v[self.fc], *lo.tolist(), *hi.tolist(), *v[self.fv],
                                *v[self.fl]),
            _T_DRIVES % (*head, *self.node_ids, *(int(w) if w == w else "null" for w in sws),
                         *(f'"{_state(w)}"' for w in sws), *v[self.age], v[self.i_max_age],
                         flags, json.dumps(_flag_names(flags)),
                         int(status) if status == status else 0),
            _T_TIMING % (*head, *tv),
        ]
        return [(c.topic, _fix(t).encode()) for c, t in zip(ROW_CHANNELS, out)]

    # -- the 3-D scene ---------------------------------------------------------------------------

    def transforms(self, r: np.ndarray, ns: int) -> bytes:
        """foxglove.FrameTransforms: base -> top (measured pose; the desired one where FK failed),
        base -> top_desired, base -> leg<i> (at the base joint, z along the leg), leg<i> ->
        rod<i> (along z by the measured leg length)."""
        q_d = np.nan_to_num(r[self.q_d])
        q = r[self.q]
        if not np.isfinite(q).all():
            q = q_d
        h = self.s.home_height
        R = rotation_xyz(float(q[3]), float(q[4]), float(q[5]))
        tops = q[:3] + np.array([0.0, 0.0, h]) + self.top @ R.T
        legs = tops - self.base
        lengths = np.sqrt((legs * legs).sum(axis=1))
        n = legs / lengths[:, None]
        # the shortest rotation taking z onto n: (-n_y, n_x, 0, 1 + n_z), normalised
        qa = np.stack([-n[:, 1], n[:, 0], np.zeros(N), 1.0 + n[:, 2]], axis=1)
        qa /= np.sqrt((qa * qa).sum(axis=1))[:, None]
        y = r[self.y]
        y = np.where(np.isfinite(y), y, lengths)
        sec, nsec = divmod(int(ns), 1_000_000_000)
        qm = quat_xyz(float(q[3]), float(q[4]), float(q[5]))
        qd = quat_xyz(float(q_d[3]), float(q_d[4]), float(q_d[5]))
        vals: list[Any] = [sec, nsec, float(q[0]), float(q[1]), float(q[2]) + h,
                           qm["x"], qm["y"], qm["z"], qm["w"],
                           sec, nsec, float(q_d[0]), float(q_d[1]), float(q_d[2]) + h,
                           qd["x"], qd["y"], qd["z"], qd["w"]]
        ql, yl = qa.tolist(), y.tolist()
        for i in range(N):
            vals += (sec, nsec, *self._base_l[i], *ql[i], sec, nsec, yl[i])
        return _fix(self._t_tf % tuple(vals)).encode()

    def scene(self, ns: int) -> bytes:
        """foxglove.SceneUpdate: the base plate, the top (measured, and a ghost of the desired
        pose), each leg's housing and rod, every entity locked to its frame (the transforms move
        them); sent once and then every second, so that a viewer that joins late sees it."""
        ts = stamp(ns)
        s = self.s
        rb = float(np.max(np.linalg.norm(self.base[:, :2], axis=1)))
        rt = float(np.max(np.linalg.norm(self.top[:, :2], axis=1)))
        housing = 0.55 * s.leg_min
        rod = min(s.leg_min, max(s.leg_max - housing + 0.05 * s.leg_min, 0.5 * s.leg_min))
        ident = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}

        def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> dict[str, Any]:
            return {"position": {"x": x, "y": y, "z": z}, "orientation": ident}

        def color(r: float, g: float, b: float, a: float = 1.0) -> dict[str, float]:
            return {"r": r, "g": g, "b": b, "a": a}

        def cyl(p: dict[str, Any], dx: float, dz: float, c: dict[str, float]) -> dict[str, Any]:
            return {"pose": p, "size": {"x": dx, "y": dx, "z": dz}, "bottom_scale": 1.0,
                    "top_scale": 1.0, "color": c}

        def sphere(p: Sequence[float], d: float, c: dict[str, float]) -> dict[str, Any]:
            return {"pose": pose(float(p[0]), float(p[1]), float(p[2])),
                    "size": {"x": d, "y": d, "z": d}, "color": c}

        def entity(eid: str, frame: str, **prims: Any) -> dict[str, Any]:
            e = {"timestamp": ts, "frame_id": frame, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
                 "frame_locked": True, "metadata": [], "arrows": [], "cubes": [], "spheres": [],
                 "cylinders": [], "lines": [], "triangles": [], "texts": [], "models": []}
            e.update(prims)
            return e

        grey, steel, blue = color(0.45, 0.47, 0.5), color(0.75, 0.77, 0.8), color(0.2, 0.45, 0.9)
        ents = [
            entity("base", self.BASE,
                   cylinders=[cyl(pose(z=self.base[0, 2] - 0.015), 2.2 * rb, 0.03, grey)],
                   spheres=[sphere(b, 0.05, steel) for b in self.base]),
            entity("top", self.TOP, cylinders=[cyl(pose(z=0.012), 2.2 * rt, 0.024, blue)],
                   spheres=[sphere(t, 0.045, steel) for t in self.top]),
            entity("top_desired", self.TOP_DESIRED,
                   cylinders=[cyl(pose(z=0.012), 2.2 * rt, 0.024, color(0.2, 0.9, 0.4, 0.25))]),
        ]
        for i in range(N):
            ents.append(entity(f"housing{i}", f"leg{i}",
                               cylinders=[cyl(pose(z=housing / 2), 0.07, housing, grey)]))
            ents.append(entity(f"rod{i}", f"rod{i}",
                               cylinders=[cyl(pose(z=-rod / 2), 0.035, rod, steel)]))
        return self.dumps({"deletions": [], "entities": ents}).encode()

    # -- events ------------------------------------------------------------------------------------

    def log(self, ns: int, level: int, message: str) -> bytes:
        return self.dumps({"timestamp": stamp(ns), "level": level, "message": message,
                           "name": "stewart-hil", "file": "", "line": 0}).encode()

    def events_block(self, rows: np.ndarray) -> list[tuple[int, int, str]]:
        """(row index, level, message) of the events of consecutive rows: :meth:`events` only for
        the rows where a column it watches changed (the others have nothing to say)."""
        if rows.shape[0] == 0:
            return []
        e = np.nan_to_num(rows[:, self._i_edges], nan=-1.0)
        changed = np.empty(rows.shape[0], dtype=bool)
        changed[1:] = (e[1:] != e[:-1]).any(axis=1)
        last = self._last
        changed[0] = last is None or bool((e[0] != self._last_edges).any())
        out: list[tuple[int, int, str]] = []
        for i in np.flatnonzero(changed):
            out.extend((int(i), lvl, text) for lvl, text in self.events(rows[i]))
        self._last_edges = e[-1]
        return out

    def events(self, r: np.ndarray) -> list[tuple[int, str]]:
        """(level, message) of what changed from the last row given to this method: the phase,
        a drive's CiA 402 state (a fault as an error, with the master's wording), the safety
        flags' rising edges, the law's fault bit."""
        phase = int(r[self.i_phase]) if r[self.i_phase] == r[self.i_phase] else -1
        flags = int(np.nan_to_num(r[self.i_flags]))
        status = int(np.nan_to_num(r[self.i_status]))
        sws = [int(v) if v == v else -1 for v in r[self.sw].tolist()]
        last = self._last
        self._last = {"phase": phase, "flags": flags, "status": status, "sw": sws}
        out: list[tuple[int, str]] = []
        cyc = int(r[self.i_cycle])
        if last is None:
            out.append((LOG_INFO, f"cycle {cyc}: phase {PHASE_NAMES.get(phase, '-')}"))
            last = {"phase": phase, "flags": 0, "status": 0, "sw": [-1] * N}
        elif phase != last["phase"]:
            lvl = LOG_ERROR if phase == 4 else LOG_INFO
            out.append((lvl, f"cycle {cyc}: phase {PHASE_NAMES.get(last['phase'], '-')} -> "
                             f"{PHASE_NAMES.get(phase, '-')}"))
        for i, (a, b) in enumerate(zip(last["sw"], sws)):
            if b < 0 or b == a:
                continue
            node = self.node_ids[i] if i < len(self.node_ids) else i
            if b & cia402.SW_FAULT and (a < 0 or not a & cia402.SW_FAULT):
                out.append((LOG_ERROR, f"cycle {cyc}: node {node}: statusword "
                                       f"{cia402.state_name(b)}"))
            elif a < 0:
                out.append((LOG_INFO, f"cycle {cyc}: node {node}: {_state(b)}"))
            elif cia402.decode_state(a) != cia402.decode_state(b):
                out.append((LOG_INFO, f"cycle {cyc}: node {node}: {_state(a)} -> {_state(b)}"))
        rising = flags & ~last["flags"]
        if rising & FLAG_SAFE_STOP:
            out.append((LOG_ERROR, f"cycle {cyc}: safe stop requested (the reason: run.json "
                                   f"safe_stop, the terminal)"))
        if rising & FLAG_STALE:
            legs = [i for i, a in enumerate(r[self.age].tolist()) if a == a and a > 0]
            out.append((LOG_WARNING, f"cycle {cyc}: stale TPDO from leg(s) {legs}"))
        if rising & FLAG_BAD_FRAME:
            out.append((LOG_WARNING, f"cycle {cyc}: frames of wrong length or unknown id"))
        if rising & FLAG_TX_ERROR:
            out.append((LOG_WARNING, f"cycle {cyc}: a CAN send failed"))
        if status & STATUS_FAULT and not last["status"] & STATUS_FAULT:
            out.append((LOG_ERROR, f"cycle {cyc}: the control law latched a fault (non-finite "
                                   f"input or result): zero force"))
        return out

    # -- CAN frames --------------------------------------------------------------------------

    def can_frame(self, ts: float, cid: int, dlc: int, flags: int, data: bytes) -> bytes:
        kind, node = _KIND_OF.get(cid) or can_kind(cid)
        sec, nsec = divmod(max(int(round(ts * 1e9)), 0), 1_000_000_000)
        return (_T_CAN % (sec, nsec, cid, dlc, "true" if flags & 1 else "false",
                          ",".join(map(str, data[:dlc])), kind, node)).encode()

    def can_event(self, cid: int, dlc: int, data: bytes, started: bool = True
                  ) -> tuple[int, str] | None:
        """An EMCY or a boot-up frame as a log line (the master's wording), else None; a boot-up
        before the first SYNC (``started`` False: commissioning) is expected (info)."""
        node = cid - cia402.COB_EMCY
        if 1 <= node <= 127 and node in self.node_ids and dlc >= 3:
            code = data[0] | data[1] << 8
            return (LOG_INFO if code == cia402.EMCY_NO_ERROR else LOG_ERROR,
                    cia402.emcy_text(node, code, data[2]))
        node = cid - cia402.COB_HEARTBEAT
        if 1 <= node <= 127 and node in self.node_ids and dlc >= 1 and data[0] == 0:
            if not started:
                return LOG_INFO, f"node {node}: boot-up"
            return LOG_WARNING, f"node {node}: unexpected boot-up (the drive reset and lost its " \
                                f"configuration)"
        return None


_KINDS = ((0x080, 0x080, "SYNC"), (0x081, 0x0FF, "EMCY"), (0x180, 0x1FF, "TPDO1"),
          (0x200, 0x27F, "RPDO1"), (0x280, 0x2FF, "TPDO2"), (0x300, 0x37F, "RPDO2"),
          (0x380, 0x3FF, "TPDO3"), (0x400, 0x47F, "RPDO3"), (0x480, 0x4FF, "TPDO4"),
          (0x500, 0x57F, "RPDO4"), (0x580, 0x5FF, "SDO_TX"), (0x600, 0x67F, "SDO_RX"),
          (0x700, 0x77F, "HEARTBEAT"))


def can_kind(cid: int) -> tuple[str, int]:
    """The CiA 301 function of an 11-bit id and its node (0 for broadcasts)."""
    if cid == 0:
        return "NMT", 0
    for lo, hi, name in _KINDS:
        if lo <= cid <= hi:
            return name, (0 if name == "SYNC" else cid & 0x7F)
    return "OTHER", 0


#: every 11-bit id's kind and node, computed once
_KIND_OF = {cid: can_kind(cid) for cid in range(0x800)}
