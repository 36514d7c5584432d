"""Safety of a run: the start-up refusals, the per-cycle checks that end in a safe stop, and the
hooks that let a fault injector act on an in-process rig.

Reactions (docs/safety.md has the table and every message):

- **Refusals** (before anything moves; one line, exit status 2): the CAN interface is missing or
  down (:func:`check_interface`), a node does not answer, identity or PDO map differ from the
  configuration (commissioning, then :func:`verify_pdo_maps` reads every map back), the bus load
  is over budget, the trajectory leaves the workspace, the legs are outside their soft limits or a
  drive's TPDOs do not come (the pre-cycles of the run loop).
- **Tolerated, flagged** (the run goes on): a TPDO late or missing for up to ``can.stale_cycles``
  cycles (the last value is used; the per-leg age is in the record), a CAN send that failed for
  up to as many cycles, a frame of wrong length or unknown id (counted and ignored).
- **Safe stop** (exit status 1; the reason in run.json and one line on the console): anything
  :class:`SafetyMonitor` reports, see :data:`STOP_KINDS`.

The monitor runs after ``hw.write()`` and allocates nothing per cycle (preallocated buffers,
scalar reductions); only the cycle that finds a fault builds its message.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

from stewart_hil import cia402
from stewart_hil.errors import CommsError

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

#: Safe-stop kinds: (short title, what it means). docs/safety.md lists the same table.
STOP_KINDS: dict[str, tuple[str, str]] = {
    "drive_emcy": ("drive EMCY", "a drive sent an emergency message (its own fault reaction has "
                   "already switched its torque off)"),
    "drive_fault": ("drive fault", "a statusword shows FAULT or FAULT REACTION ACTIVE"),
    "drive_bootup": ("drive reset", "a drive sent a boot-up message mid-run: it reset and lost "
                     "its configuration"),
    "drive_not_enabled": ("drive left operation enabled", "a statusword left OPERATION ENABLED "
                          "without a fault (quick-stop input, safe torque off, a third party)"),
    "stale": ("TPDO stale", "a leg's synchronous TPDO is older than can.stale_cycles cycles "
              "(node silent, frames lost, bus-off, rig gone)"),
    "can_send": ("CAN send failing", "sending on the bus failed in more than can.stale_cycles "
                 "consecutive cycles (bus-off, interface down)"),
    "leg_rate": ("implausible leg measurement", "a leg moved farther in one cycle than the "
                 "cylinder's speed limit allows (corrupted frame, encoder fault)"),
    "soft_limit": ("leg outside soft limits", "a measured leg is outside platform.geometry "
                   "leg_min_m .. leg_max_m"),
    "fk": ("forward kinematics failed", "the measured legs give no pose (inconsistent lengths, "
           "singular configuration)"),
    "controller": ("controller fault", "the control law saw or produced a non-finite value; it "
                   "outputs zero force from then on"),
    "command": ("non-finite command", "a non-finite force reached the drive interface; zero "
                "torque was sent instead"),
    "error": ("error in the loop", "an exception inside the cycle loop"),
    "stop_ramp": ("stop ramp refused", "the smooth stop from the current state would leave the "
                  "workspace"),
}

#: Bits of the record's ``flags`` column.
FLAG_STALE = 1          # some leg's TPDO was not fresh (age >= 1), within the tolerance
FLAG_BAD_FRAME = 2      # frames of wrong length or unknown id were counted this cycle
FLAG_TX_ERROR = 4       # a CAN send failed this cycle
FLAG_EVENT = 8          # a drive event (EMCY, statusword, boot-up, command) arrived
FLAG_SAFE_STOP = 16     # the safe stop was requested in this cycle

#: CiA 402 states in which a drive no longer applies the master's torque.
SAFE_STATES = frozenset({cia402.State.SWITCH_ON_DISABLED, cia402.State.READY_TO_SWITCH_ON,
                         cia402.State.SWITCHED_ON, cia402.State.FAULT,
                         cia402.State.NOT_READY_TO_SWITCH_ON, cia402.State.QUICK_STOP_ACTIVE})
#: ... and in which its torque is off altogether.
TORQUE_OFF_STATES = SAFE_STATES - {cia402.State.QUICK_STOP_ACTIVE}

_EVENT_KINDS = {"emcy": "drive_emcy", "fault": "drive_fault", "bootup": "drive_bootup",
                "command": "command"}
_IFF_UP = 0x1


@dataclass
class SafeStop:
    """Why and when a run was stopped for safety."""

    kind: str
    message: str
    cycle: int                  # row of the record (loop cycle, from 0)
    sync: int                   # the SYNC count of that cycle (hw.cycle; the injectors' cycle)
    t_s: float
    legs: list[int] = field(default_factory=list)   # 1-based
    nodes: list[int] = field(default_factory=list)
    code: int | None = None

    def line(self) -> str:
        return (f"SAFE STOP ({STOP_KINDS.get(self.kind, (self.kind,))[0]}) at cycle {self.cycle}, "
                f"t = {self.t_s:.3f} s: {self.message}")

    def as_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "title": STOP_KINDS.get(self.kind, (self.kind,))[0],
                "message": self.message, "cycle": self.cycle, "sync": self.sync,
                "t_s": self.t_s, "legs": self.legs, "nodes": self.nodes, "code": self.code}


# -- start-up ------------------------------------------------------------------------------------


def check_interface(cfg: "Config", sys_net: str | Path = "/sys/class/net") -> None:
    """Refuse (CommsError, one line) a SocketCAN channel that does not exist or is down; for a
    ``vcan`` channel the message says how to create it. Other interfaces are left to python-can."""
    c = cfg["can"]
    if str(c["interface"]) != "socketcan":
        return
    ch = str(c["channel"])
    d = Path(sys_net) / ch
    if not d.exists():
        if ch.startswith("vcan"):
            hint = (f"create it: sudo ip link add dev {ch} type vcan && "
                    f"sudo ip link set {ch} up")
        else:
            hint = "check the adapter and its driver (ip -details link show)"
        raise CommsError(f"CAN interface {ch} does not exist (can.channel, socketcan); {hint}")
    try:
        flags = int((d / "flags").read_text().strip(), 0)
    except (OSError, ValueError):
        return
    if not flags & _IFF_UP:
        extra = "" if ch.startswith("vcan") else " type can bitrate " + str(c["bitrate"])
        raise CommsError(f"CAN interface {ch} is down; bring it up: sudo ip link set {ch} up"
                         f"{extra}")


def verify_pdo_maps(hw: Any) -> None:
    """Read every configured PDO's COB-ID, transmission type and mapping back from every drive
    and refuse (CommsError, one line) any difference from ``can.pdo``."""
    layout = hw.layout
    for node in hw.node_ids:
        for spec in layout.rpdos + layout.tpdos:
            name = f"{spec.direction.upper()}{spec.number}"
            cob = hw.sdo_read(node, spec.comm_index, 1, "u32", f"{name} COB-ID")
            if cob & 0x7FF != spec.cob_id(node) or cob & cia402.PDO_COB_INVALID:
                raise CommsError(f"node {node}: {name} COB-ID reads 0x{cob:08X}, can.pdo expects "
                                 f"0x{spec.cob_id(node):03X} (valid)")
            tt = hw.sdo_read(node, spec.comm_index, 2, "u8", f"{name} transmission type")
            if tt != spec.transmission:
                raise CommsError(f"node {node}: {name} transmission type reads {tt}, can.pdo "
                                 f"expects {spec.transmission}")
            count = hw.sdo_read(node, spec.map_index, 0, "u8", f"{name} mapping count")
            if count != len(spec.entries):
                raise CommsError(f"node {node}: {name} maps {count} objects, can.pdo expects "
                                 f"{len(spec.entries)}")
            for k, e in enumerate(spec.entries, start=1):
                word = hw.sdo_read(node, spec.map_index, k, "u32", f"{name} mapping entry {k}")
                if word != e.word:
                    raise CommsError(f"node {node}: {name} mapping entry {k} reads 0x{word:08X}, "
                                     f"can.pdo expects 0x{e.word:08X} (0x{e.index:04X}:"
                                     f"{e.subindex:02X}, {e.bits} bits)")


def check_start_legs(cfg: "Config", y: np.ndarray) -> None:
    """Refuse to start with a leg outside its soft limits or without a position."""
    g = cfg["platform"]["geometry"]
    lo, hi = float(g["leg_min_m"]), float(g["leg_max_m"])
    for i, v in enumerate(y):
        if not math.isfinite(v) or v < lo or v > hi:
            raise CommsError(f"leg {i + 1} measures {v:.4f} m before start, outside the soft "
                             f"limits [{lo}, {hi}] m (platform.geometry leg_min_m/leg_max_m); "
                             f"nothing was enabled")


# -- the per-cycle monitor ------------------------------------------------------------------------


class SafetyMonitor:
    """The checks of one cycle, after the command is out. ``check()`` returns None or the
    :class:`SafeStop` of the first problem found (order: drive events, stale TPDOs, failing
    sends, drive not enabled, implausible leg rate, soft limits, FK, controller)."""

    def __init__(self, cfg: "Config", node_ids: tuple[int, ...], *, rate_margin: float,
                 enabled: bool, not_sent_reason: Callable[[], str] | None = None) -> None:
        self.node_ids = tuple(node_ids)
        n = len(node_ids)
        period = float(cfg["run"]["period_s"])
        self.period = period
        g = cfg["platform"]["geometry"]
        self.soft_lo = float(g["leg_min_m"])
        self.soft_hi = float(g["leg_max_m"])
        self.stale_limit = int(cfg["can"]["stale_cycles"])
        cyl = cfg["cylinder"]
        self.v_max = float(cyl["motor"]["max_speed_rpm"]) / 60.0 * float(cyl["screw_lead_m"])
        self.rate_margin = float(rate_margin)
        self.max_step = self.rate_margin * self.v_max * period
        self.enabled = enabled          # the drives are expected in OPERATION ENABLED
        self._not_sent_reason = not_sent_reason or (lambda: "")
        # per leg, as Python floats (six values: cheaper than numpy calls, the same arithmetic)
        self._y_prev = [math.nan] * n         # each leg's last fresh sample ...
        self._gap = [0.0] * n                 # ... and the cycles since it
        # cycles since a leg was last stale: a late frame counts in the cycle it arrives, so
        # the samples after a stale one may be shifted by a cycle (one cycle more allowed)
        self._since_stale = [1e9] * n
        self._have_prev = False
        self._tx_fail_run = 0
        self._tx_errors = 0
        self._bad_frames = 0
        self.flags = 0

    def arm(self, y: np.ndarray, tx_errors: int, bad_frames: int) -> None:
        """Start from the pre-cycle state (no leg-rate check against older values)."""
        n = len(self._y_prev)
        self._y_prev = [float(v) for v in y]
        self._gap = [0.0] * n
        self._since_stale = [1e9] * n
        self._have_prev = bool(np.isfinite(y).all())
        self._tx_errors = tx_errors
        self._bad_frames = bad_frames

    def check(self, cycle: int, sync: int, t: float, m: Any, y: np.ndarray, max_age: int,
              fk_ok: bool, fk_reason: str, controller_fault: bool, sent: bool,
              tx_errors: int, bad_frames: int) -> SafeStop | None:
        flags = 0
        if max_age > 0:
            flags |= FLAG_STALE
        if bad_frames != self._bad_frames:
            self._bad_frames = bad_frames
            flags |= FLAG_BAD_FRAME
        if tx_errors != self._tx_errors:
            self._tx_errors = tx_errors
            self._tx_fail_run += 1
            flags |= FLAG_TX_ERROR
        else:
            self._tx_fail_run = 0
        stop: SafeStop | None = None
        events = m.events
        if events:
            flags |= FLAG_EVENT
            for ev in events:
                if ev.kind == "emcy" and ev.code == cia402.EMCY_NO_ERROR:
                    continue          # "error reset / no error": information only
                stop = SafeStop(_EVENT_KINDS.get(ev.kind, "drive_fault"), str(ev), cycle, sync, t,
                                [ev.leg + 1] if ev.leg is not None else [],
                                [ev.node] if ev.node else [], ev.code)
                break
        if stop is None and max_age > self.stale_limit:
            stale = [i for i, a in enumerate(m.age_cycles) if a > self.stale_limit]
            ages = [int(m.age_cycles[i]) for i in stale]
            stop = SafeStop("stale", f"TPDO of leg(s) {[i + 1 for i in stale]} "
                            f"(node(s) {[self.node_ids[i] for i in stale]}) not received for "
                            f"{max(ages)} cycles, more than can.stale_cycles = {self.stale_limit}",
                            cycle, sync, t, [i + 1 for i in stale],
                            [self.node_ids[i] for i in stale])
        if stop is None and self._tx_fail_run > self.stale_limit:
            stop = SafeStop("can_send", f"CAN send failed in {self._tx_fail_run} consecutive "
                            f"cycles (bus-off or interface down; {tx_errors} failed sends in all)",
                            cycle, sync, t)
        if stop is None and self.enabled:
            words = m.statuswords.tolist()
            bad = [i for i, w in enumerate(words) if (w & 0x006F) != 0x0027]
            if bad:
                faulted = [words[i] & cia402.SW_FAULT for i in bad]
                kind = "drive_fault" if any(faulted) else "drive_not_enabled"
                stop = SafeStop(kind, "; ".join(
                    f"node {self.node_ids[i]}: statusword {cia402.state_name(words[i])}"
                    for i in bad), cycle, sync, t, [i + 1 for i in bad],
                    [self.node_ids[i] for i in bad])
        # a leg may move at most margin x v_max x T per cycle since its last fresh sample (a
        # stale leg repeats its old value; the next fresh one may have moved several cycles)
        ages = m.age_cycles.tolist()
        ys = y.tolist()
        gap, since, y_prev = self._gap, self._since_stale, self._y_prev
        n = len(ys)
        for i in range(n):
            gap[i] += 1.0
            since[i] = since[i] + 1.0 if ages[i] == 0 else 0.0
        if stop is None and self._have_prev:
            limit, step = float(self.stale_limit), self.max_step
            for i in range(n):
                if ages[i] != 0:
                    continue
                dy = abs(ys[i] - y_prev[i])
                if dy > (gap[i] + (1.0 if since[i] <= limit else 0.0)) * step:  # NaN: False
                    g = int(gap[i])
                    stop = SafeStop("leg_rate", f"leg {i + 1} moved {dy * 1e3:.3f} mm in {g} "
                                    f"cycle{'s' if g > 1 else ''} ({dy / (g * self.period):.2f} "
                                    f"m/s; limit {self.rate_margin:g} x {self.v_max:.3f} m/s, "
                                    f"the cylinder's speed limit)", cycle, sync, t, [i + 1],
                                    [self.node_ids[i]])
                    break
        if stop is None:
            lo_, hi_ = self.soft_lo, self.soft_hi
            bad = [i for i, v in enumerate(ys) if not (lo_ <= v <= hi_)]   # NaN: outside
            if bad:
                stop = SafeStop("soft_limit", "leg(s) " + ", ".join(
                    f"{i + 1} at {ys[i]:.4f} m" for i in bad) + f" outside the soft limits "
                    f"[{self.soft_lo}, {self.soft_hi}] m (platform.geometry leg_min_m/leg_max_m)",
                    cycle, sync, t, [i + 1 for i in bad], [self.node_ids[i] for i in bad])
        if stop is None and not fk_ok:
            stop = SafeStop("fk", f"forward kinematics of the measured legs failed: {fk_reason}",
                            cycle, sync, t)
        if stop is None and (controller_fault or not sent) and self.enabled:
            stop = SafeStop("controller" if controller_fault else "command",
                            "controller fault: non-finite input or output, zero force from now on"
                            if controller_fault else
                            f"the force command was not sent ({self._not_sent_reason()})",
                            cycle, sync, t)
        for i in range(n):
            if ages[i] == 0:
                y_prev[i] = ys[i]
                gap[i] = 0.0
        self._have_prev = True
        if stop is not None:
            flags |= FLAG_SAFE_STOP
        self.flags = flags
        return stop


def all_safe(statuswords: Any, fresh: Any, states: frozenset[cia402.State] = SAFE_STATES
             ) -> bool:
    """True when every leg whose TPDO is fresh shows one of ``states`` (cold path)."""
    for sw, ok in zip(statuswords, fresh):
        if ok and cia402.decode_state(int(sw)) not in states:
            return False
    return True


# -- hooks for fault injection on an in-process rig ---------------------------------------------


def _dead_send(cob_id: int, data: bytes) -> None:
    return None


def _dead_dispatch(msg: Any) -> None:
    return None


def rig_fault_hook(rig: Any) -> Callable[[str, int | None, int, int | None], None]:
    """A FaultyBus hook acting on an in-process rig: ``emcy`` puts that drive really into its
    fault state (``rig.inject_fault``: torque off, its own EMCY and statusword); ``kill_rig``
    kills the rig at once, from any thread: no frame it receives is handled any more (the one
    that fired the hook included), no drive sends anything, the plant stops (it only moves on a
    handled SYNC). The rig's thread idles until the rig is stopped."""

    def hook(kind: str, node: int | None, cycle: int, code: int | None) -> None:
        if kind == "emcy" and node is not None and node in rig.by_node:
            rig.inject_fault(node, int(code if code is not None else 0x1000))
        elif kind == "kill_rig":
            rig.dispatch = _dead_dispatch
            for d in rig.drives:
                d._send = _dead_send

    return hook


def exit_code_for_signal(reason: str | None) -> int | None:
    """128 + signal number for a stop requested by a signal ("signal SIGTERM"), else None."""
    if reason and reason.startswith("signal "):
        import signal

        try:
            return 128 + int(signal.Signals[reason.split()[1]])
        except (KeyError, IndexError):
            return None
    if reason == "interrupted":
        return 130
    return None


def jsonable_events(events: Any) -> list[dict[str, Any]]:
    """FaultyBus events as plain dicts (run.json)."""
    out = []
    for ev in events:
        d = ev._asdict() if hasattr(ev, "_asdict") else dict(ev)
        out.append(d)
    return out


__all__ = ["FLAG_BAD_FRAME", "FLAG_EVENT", "FLAG_SAFE_STOP", "FLAG_STALE", "FLAG_TX_ERROR",
           "SAFE_STATES", "STOP_KINDS", "SafeStop", "SafetyMonitor",
           "TORQUE_OFF_STATES", "all_safe", "check_interface", "check_start_legs",
           "exit_code_for_signal", "jsonable_events", "rig_fault_hook", "verify_pdo_maps"]
