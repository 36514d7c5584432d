"""One emulated CiA 301/402 servo drive (Kollmorgen AKD-like): the slave protocol engine.

Transport-free and clock-free: frames come in through :meth:`Drive.on_frame` (or the per-COB-ID
``handlers`` a rig dispatches to), frames go out through ``send(cob_id, data)``, time is passed in
(``on_sync(now, ...)``, ``poll(now)``) or read from the ``clock`` given at construction. That makes
every behaviour scriptable frame by frame (tests/cases/*.cases.yaml).

Per SYNC (cyclic synchronous semantics, one period of delay), the rig calls :meth:`Drive.on_sync`
with the encoder sampled at that SYNC and afterwards advances the plant by one period with the
:attr:`Drive.torque_nm` now active; the drive

1. records the torque it applied during the period (0x6077) and the encoder (0x6064, 0x606C),
2. checks its monitors (position limits, following error, over-torque, RPDO watchdog),
3. sends its synchronous TPDOs,
4. activates the targets latched from synchronous RPDOs since the last SYNC,
5. computes the torque for the next period (CST target, profile-torque ramp, CSV PI loop or the
   quick-stop brake), zero outside operation enabled / quick stop active.

Event-driven TPDOs (type 254/255) go out whenever their bytes change; event-driven RPDOs and SDO
writes act at once. Units at the edge, as on the AKD: torque per-mille of rated torque (INTEGER16),
position in counts, velocity in counts/s; all conversions via :class:`stewart_hil.units.Scaling`.

The drive is not thread-safe: a rig calls it from one thread (and :meth:`inject_fault` takes
``lock`` when one is set).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from typing import TYPE_CHECKING, Any, Callable

from drives.cia402.od import Dictionary, Entry, SdoAbort, load_dictionary
from drives.cia402.pdo import Pdo
from drives.cia402.profile import interpolation_period_s, period_problem
from drives.cia402.sdo import SdoServer, _Unsized
from stewart_hil import cia402
from stewart_hil.cia402 import Command, Mode, State
from stewart_hil.units import Scaling

# The states and modes the per-SYNC path compares with, as module constants (an Enum member
# looked up on its class costs ~130 ns in CPython 3.11; these are the same members).
_OE, _QSA, _FAULT = State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT
_CSV, _CST, _TQ = Mode.CYCLIC_SYNC_VELOCITY, Mode.CYCLIC_SYNC_TORQUE, Mode.PROFILE_TORQUE

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config

Send = Callable[[int, bytes], None]

#: Objects whose value lives in a drive attribute (read by SDO/TPDO from there). Every PDO-mappable
#: object of the EDS must be listed here.
LIVE: dict[tuple[int, int], str] = {
    (0x1001, 0): "error_register",
    (0x603F, 0): "error_code",
    (0x6040, 0): "controlword",
    (0x6041, 0): "statusword",
    (0x6060, 0): "mode",
    (0x6061, 0): "mode_display",
    (0x6064, 0): "position_actual",
    (0x606C, 0): "velocity_actual",
    (0x6071, 0): "target_torque",
    (0x6072, 0): "max_torque",
    (0x6074, 0): "torque_demand",
    (0x6077, 0): "torque_actual",
    (0x6087, 0): "torque_slope",
    (0x60F4, 0): "following_error_actual",
    (0x60FF, 0): "target_velocity",
    (0x2000, 1): "unknown_frames",
    (0x2000, 2): "bad_length_frames",
    (0x2000, 3): "sync_count",
    (0x2000, 4): "rpdo_count",
}

_EMCY = struct.Struct("<HBBi")          # error code, error register, source, detail
_HB = [bytes((s,)) for s in range(256)]
_INF = math.inf

# Manufacturer byte 3 of an EMCY: which monitor raised it.
SRC_INJECTED = 0
SRC_SYNC = 1
SRC_RPDO = 2
SRC_HEARTBEAT = 3
SRC_FOLLOWING = 4
SRC_LIMIT_LOW = 5
SRC_LIMIT_HIGH = 6
SRC_TORQUE = 7
SRC_NMT_STOP = 8


class Drive:
    """One emulated drive on node ``node_id``.

    ``cfg`` is the validated configuration, ``send(cob_id, data)`` transmits one frame. Options:
    ``dictionary`` (a parsed EDS; default: ``drive.eds`` from the configuration), ``clock``
    (seconds, default ``time.monotonic``), ``lockstep`` (the SYNC watchdog uses the wall-clock
    ``drive.lockstep_timeout_s`` instead of ``drive.sync_timeout_periods`` periods; default
    ``run.lockstep``), ``profile`` (default ``drive.profile``).
    """

    def __init__(self, node_id: int, cfg: "Config", send: Send, *,
                 dictionary: Dictionary | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 lockstep: bool | None = None, profile: str | None = None) -> None:
        if not 1 <= node_id <= 127:
            raise ValueError(f"node id {node_id} outside 1..127")
        self.node_id = node_id
        self._send = send
        self._clock = clock
        self.lock: threading.RLock | None = None
        #: called with no argument when the set of COB-IDs this drive listens to changed
        self.on_handlers_changed: Callable[[], None] | None = None
        #: called with the new earliest timer deadline when it moved earlier
        self.on_deadline: Callable[[float], None] | None = None

        d = cfg["drive"]
        self.lockstep = bool(cfg["run"]["lockstep"] if lockstep is None else lockstep)
        self.profile_name = profile or d["profile"]
        if self.profile_name not in d["profiles"]:
            raise cfg.error("drive.profile", f"no profile {self.profile_name!r}")
        self.profile = d["profiles"][self.profile_name]
        self.sync_timeout_periods = int(d["sync_timeout_periods"])
        self.lockstep_timeout_s = float(d["lockstep_timeout_s"])
        self.over_torque_periods = int(d["over_torque_periods"])
        self.kp = float(d["velocity_loop"]["kp_nm_s_per_rad"])
        self.ki = float(d["velocity_loop"]["ki_per_s"])
        self.quick_stop_max_s = float(d["quick_stop_max_s"])

        sc = Scaling.from_config(cfg)
        self.scaling = sc
        motor = cfg["cylinder"]["motor"]
        #: N m of one per-mille step, and the peak torque in per-mille (0x6072's limit)
        self.nm_per_permille = float(sc.permille_to_torque(1.0))
        self.peak_permille = int(sc.torque_to_permille(motor["peak_torque_nm"]))
        #: motor rad/s of one count/s
        self.rad_per_count = 2.0 * math.pi / sc.counts_per_rev
        self.standstill_cps = float(d["quick_stop_standstill_mps"]) / sc.metres_per_count
        g = cfg["platform"]["geometry"]
        lim_lo = int(sc.length_to_counts(g["leg_min_m"]))
        lim_hi = int(sc.length_to_counts(g["leg_max_m"]))
        window = int(round(float(d["following_error_m"]) / sc.metres_per_count))

        od = dictionary if dictionary is not None else load_dictionary(cfg.path("drive.eds"),
                                                                       node_id)
        # Configuration-derived defaults and limits (docs/drives.md, "from config").
        od.with_entry(0x6072, 0, default=self.peak_permille, high=self.peak_permille, low=0)
        od.with_entry(0x6076, 0, default=int(round(motor["rated_torque_nm"] * 1000.0)))
        od.with_entry(0x607D, 1, default=lim_lo)
        od.with_entry(0x607D, 2, default=lim_hi)
        od.with_entry(0x6065, 0, default=window)
        for key in LIVE:
            if key not in od.entries:
                raise ValueError(f"the EDS lacks object 0x{key[0]:04X}:{key[1]:02X}")
        self.od = od

        self._rx_setters: dict[tuple[int, int], Callable[[int], None]] = {
            (0x6040, 0): self._set_controlword,
            (0x6060, 0): self._set_mode_pdo,
            (0x6071, 0): self._set_target_torque,
            (0x60FF, 0): self._set_target_velocity,
            (0x6072, 0): self._set_max_torque,
            (0x6087, 0): self._set_torque_slope,
        }
        self._sdo = SdoServer(self._sdo_upload, self._sdo_download, self._sdo_probe)
        self.rpdos = [Pdo(n, False) for n in range(1, 5)]
        self.tpdos = [Pdo(n, True) for n in range(1, 5)]
        self.handlers: dict[int, Callable[[bytes], None]] = {}
        self._power_on()

    # =============================================================================================
    # Life cycle

    def _power_on(self) -> None:
        """Everything to the EDS defaults; NMT initialising, 402 not ready to switch on."""
        self.values: dict[tuple[int, int], Any] = self.od.defaults()
        for key, name in LIVE.items():
            setattr(self, name, self.values[key])
        self._limit = float(min(self.max_torque, self.peak_permille))   # torque limit, per-mille
        self._in_sync = False            # activating latched RPDOs: the SYNC computes the torque
        self.nmt = cia402.HB_BOOTUP
        self.state = State.NOT_READY_TO_SWITCH_ON
        self.statusword = cia402.statusword_for(self.state)
        self.fault_source = 0
        self.fault_detail = 0
        self.emcy_count = 0
        self._reset_motion()
        self._last_sync: float | None = None
        self._torque_since = 0.0
        self._rpdo_seen = False
        self._rpdo_missed = 0
        self._hb_next = _INF
        self._hb_master_last: float | None = None
        self.next_deadline = _INF
        self._sdo.reset()
        self._apply_comm()

    def _reset_motion(self) -> None:
        self._torque_pm = 0.0          # per-mille demand for the next period
        self.torque_nm = 0.0           # the same in N m: what the plant applies
        self._vi = 0.0                 # velocity-loop integral (rad)
        self._pos_ref = 0.0            # CSV reference position (counts)
        self._over = 0                 # consecutive periods at peak torque
        self._qs_periods = 0
        self._limit_active = False

    def _apply_comm(self) -> None:
        """Derive the communication set-up from the values (after power-on or a reset)."""
        v = self.values
        self.sync_cob = v[(0x1005, 0)] & 0x7FF
        self._emcy_raw = v[(0x1014, 0)]
        self._set_consumer(v[(0x1016, 1)])
        self._hb_ms = v[(0x1017, 0)]
        self._set_period(interpolation_period_s(v[(0x60C2, 1)], v[(0x60C2, 2)]))
        self.limit_low = v[(0x607D, 1)]
        self.limit_high = v[(0x607D, 2)]
        self.following_window = v[(0x6065, 0)]
        for p in self.rpdos + self.tpdos:
            p.compile(v, self.od, LIVE, self._rx_setters)
        self._rebuild()

    def boot(self, now: float | None = None) -> None:
        """Finish initialisation: 402 switch on disabled, NMT pre-operational, boot-up message."""
        now = self._clock() if now is None else now
        if self.state == State.NOT_READY_TO_SWITCH_ON:
            self._set_state(State.SWITCH_ON_DISABLED)
        self.nmt = cia402.HB_PRE_OPERATIONAL
        self._send(cia402.COB_HEARTBEAT + self.node_id, _HB[cia402.HB_BOOTUP])
        self._hb_next = now + self._hb_ms * 1e-3 if self._hb_ms else _INF
        self._update_deadline()

    def reset_node(self, now: float | None = None) -> None:
        self._power_on()
        self.boot(now)

    def reset_communication(self, now: float | None = None) -> None:
        for key, e in self.od.entries.items():
            if 0x1000 <= key[0] <= 0x1FFF:
                self.values[key] = e.default
        self._hb_master_last = None
        self._sdo.reset()
        self._apply_comm()
        self.nmt = cia402.HB_BOOTUP
        self.boot(now)

    # =============================================================================================
    # Frame entry points

    def _rebuild(self) -> None:
        h: dict[int, Callable[[bytes], None]] = {
            cia402.COB_NMT: self.on_nmt,
            self.sync_cob: self._on_sync_frame,
            cia402.COB_SDO_RX + self.node_id: self._on_sdo,
        }
        for p in self.rpdos:
            if p.valid:
                h[p.cob_id] = self._rpdo_handler(p)
        if self._consumer_id:
            h[cia402.COB_HEARTBEAT + self._consumer_id] = self._on_master_heartbeat
        self.handlers = h
        self._sync_tpdos = [p for p in self.tpdos if p.valid and p.sync]
        self._event_tpdos = [p for p in self.tpdos if p.valid and p.event]
        self._sync_rpdos = [p for p in self.rpdos if p.valid and p.sync]
        self._rpdo_watch = any(p.size for p in self._sync_rpdos)
        if self.on_handlers_changed is not None:
            self.on_handlers_changed()

    def on_frame(self, cob_id: int, data: bytes) -> None:
        """Process one received frame (unknown COB-IDs are counted and ignored)."""
        h = self.handlers.get(cob_id)
        if h is None:
            self.unknown_frames += 1
            return
        h(data)

    def on_nmt(self, data: bytes) -> None:
        if len(data) != 2:
            self.bad_length_frames += 1
            return
        cs, node = data[0], data[1]
        if node not in (0, self.node_id):
            return
        if cs == cia402.NMT_START:
            entering = self.nmt != cia402.HB_OPERATIONAL
            self.nmt = cia402.HB_OPERATIONAL
            if entering:
                for p in self._event_tpdos:
                    p.last = None
                self._flush_events()
        elif cs == cia402.NMT_STOP:
            # NMT stopped ends PDO communication: a drive with its power stage on would keep its
            # last torque target with nobody commanding it. Our choice (documented in
            # docs/drives.md): react as to a communication loss -- EMCY (while still allowed to
            # send it), torque off, FAULT -- then enter stopped.
            if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
                self._fault(cia402.EMCY_COMMUNICATION, SRC_NMT_STOP, 0)
            self.nmt = cia402.HB_STOPPED
            self._sdo.reset()
        elif cs == cia402.NMT_PRE_OPERATIONAL:
            self.nmt = cia402.HB_PRE_OPERATIONAL
        elif cs == cia402.NMT_RESET_NODE:
            self.reset_node()
        elif cs == cia402.NMT_RESET_COMMUNICATION:
            self.reset_communication()
        else:
            self.bad_length_frames += 1

    def _on_sdo(self, data: bytes) -> None:
        if len(data) != 8:
            self.bad_length_frames += 1
            return
        if self.nmt not in (cia402.HB_PRE_OPERATIONAL, cia402.HB_OPERATIONAL):
            return
        resp = self._sdo.handle(data)
        if resp is not None:
            self._send(cia402.COB_SDO_TX + self.node_id, resp)
        self._flush_events()

    def _rpdo_handler(self, pdo: Pdo) -> Callable[[bytes], None]:
        def on_rpdo(data: bytes) -> None:
            if len(data) != pdo.size:
                self.bad_length_frames += 1
                return
            if self.nmt != cia402.HB_OPERATIONAL:
                return
            self.rpdo_count += 1
            if pdo.sync:
                pdo.pending = data
                self._rpdo_seen = True
                return
            for setter, value in zip(pdo.setters, pdo.st.unpack(data)):
                setter(value)
            self._flush_events()
        return on_rpdo

    def _on_master_heartbeat(self, data: bytes) -> None:
        if len(data) != 1:
            self.bad_length_frames += 1
            return
        first = self._hb_master_last is None
        self._hb_master_last = self._clock()
        if first:
            self._update_deadline()

    def _on_sync_frame(self, data: bytes) -> None:
        """A SYNC seen without a rig: no new encoder sample (position/velocity held)."""
        if len(data) > 1:
            self.bad_length_frames += 1
            return
        self.on_sync(self._clock(), self.position_actual, self.velocity_actual)

    # =============================================================================================
    # SYNC: sample, monitor, transmit, activate, control

    def on_sync(self, now: float, position_counts: int, velocity_cps: int) -> None:
        """One SYNC, with the encoder sampled at it: :meth:`sync_latch` then :meth:`sync_apply`."""
        if self.sync_latch(now, position_counts, velocity_cps):
            self.sync_apply()

    def sync_latch(self, now: float, position_counts: int, velocity_cps: int) -> bool:
        """The first half of a SYNC: latch the torque applied over the period that ends here
        (0x6077) and the encoder (0x6064, 0x606C), run the monitors, send the synchronous TPDOs.
        A rig with several drives latches all of them before any applies (each real drive sends
        its TPDOs at once, in parallel with the others). False when NMT does not take part in
        SYNC (stopped): then there is nothing to apply."""
        self.sync_count += 1
        self.torque_actual = int(round(self._torque_pm))
        self.position_actual = position_counts
        self.velocity_actual = velocity_cps
        nmt = self.nmt
        if nmt != cia402.HB_OPERATIONAL and nmt != cia402.HB_PRE_OPERATIONAL:
            return False
        self._last_sync = now
        state = self.state
        torque_on = state == _OE or state == _QSA
        if torque_on:
            if now + self._sync_timeout < self.next_deadline:   # watchdog (re-)armed
                self._update_deadline()
            self._monitor()
        if nmt == cia402.HB_OPERATIONAL:
            send = self._send
            for p in self._sync_tpdos:
                p.counter += 1
                if p.trans == 0:
                    data = p.pack(self)
                    if data != p.last:
                        p.last = data
                        send(p.cob_id, data)
                elif p.counter >= p.trans:
                    p.counter = 0
                    send(p.cob_id, p.pack(self))
        return True

    def sync_apply(self) -> None:
        """The second half of a SYNC: activate the latched RPDO targets, compute the torque for
        the next period, send the event TPDOs of what changed."""
        nmt = self.nmt
        if nmt == cia402.HB_OPERATIONAL:
            self._in_sync = True
            for p in self._sync_rpdos:
                data = p.pending
                if data is not None:
                    p.pending = None
                    for setter, value in zip(p.setters, p.st.unpack(data)):
                        setter(value)
            self._in_sync = False
        self._control_sync()
        if self._event_tpdos and nmt == cia402.HB_OPERATIONAL:
            self._flush_events()

    def _monitor(self) -> None:
        """Monitors of a drive producing torque, run once per SYNC before its TPDOs."""
        if self._rpdo_watch:
            if self._rpdo_seen:
                self._rpdo_seen = False
                self._rpdo_missed = 0
            else:
                self._rpdo_missed += 1
                if self._rpdo_missed >= self.sync_timeout_periods:
                    self._fault(cia402.EMCY_RPDO_TIMEOUT, SRC_RPDO, self._rpdo_missed)
                    return
        pos = self.position_actual
        if pos < self.limit_low:
            self._fault(cia402.EMCY_POSITION_LIMIT, SRC_LIMIT_LOW, pos)
            return
        if pos > self.limit_high:
            self._fault(cia402.EMCY_POSITION_LIMIT, SRC_LIMIT_HIGH, pos)
            return
        if abs(self._torque_pm) >= self.peak_permille:
            self._over += 1
            if self._over >= self.over_torque_periods:
                self._fault(cia402.EMCY_EXCESS_TORQUE, SRC_TORQUE, self._over)
                return
        else:
            self._over = 0
        if self.state == _OE and self.mode_display == _CSV:
            # the reference integrates the target that was active during the past period
            self._pos_ref += self.target_velocity * self.period_s
            fe = self._pos_ref - pos
            self.following_error_actual = int(max(-2**31, min(2**31 - 1, round(fe))))
            if abs(fe) > self.following_window:
                self._fault(cia402.EMCY_FOLLOWING_ERROR, SRC_FOLLOWING,
                            self.following_error_actual)

    def _control_sync(self) -> None:
        """The torque for the next period (called once per SYNC)."""
        state = self.state
        if state == _OE:
            mode = self.mode_display
            if mode == _CSV:
                target = 0 if self.controlword & cia402.CW_HALT else self.target_velocity
                self._velocity_loop(target)
            elif mode == _TQ:
                lim = self._limit
                target = 0.0 if self.controlword & cia402.CW_HALT else float(self.target_torque)
                step = self.torque_slope * self.period_s
                cur = self._torque_pm
                nxt = cur + max(-step, min(step, target - cur))
                self._set_torque(max(-lim, min(lim, nxt)))
                self._refresh_statusword()                 # target reached (bit 10)
            else:
                self._control_now()
        elif state == _QSA:
            self._qs_periods += 1
            if (abs(self.velocity_actual) <= self.standstill_cps
                    or self._qs_periods * self.period_s >= self.quick_stop_max_s):
                self._set_state(State.SWITCH_ON_DISABLED)    # transition 12
            else:
                self._velocity_loop(0)
        elif self._torque_pm:
            self._set_torque(0.0)

    def _control_now(self) -> None:
        """Torque of the modes that follow their target at once (CST, no mode)."""
        if self.state == _OE and self.mode_display == _CST:
            if self.controlword & cia402.CW_HALT:
                self._set_torque(0.0)
            else:
                lim = self._limit
                self._set_torque(max(-lim, min(lim, float(self.target_torque))))
        elif self.state == _OE and self.mode_display not in (_CSV, _TQ):
            self._set_torque(0.0)

    def _velocity_loop(self, target_cps: int) -> None:
        """PI on motor speed, conditional integration (anti-windup), limited to 0x6072/peak."""
        err = (target_cps - self.velocity_actual) * self.rad_per_count
        vi = self._vi + err * self.period_s
        u = self.kp * (err + self.ki * vi) / self.nm_per_permille
        lim = self._limit
        if u > lim:
            u = lim
        elif u < -lim:
            u = -lim
        else:
            self._vi = vi
        self._set_torque(u)

    def _set_torque(self, pm: float) -> None:
        self._torque_pm = pm
        self.torque_nm = pm * self.nm_per_permille
        self.torque_demand = int(round(pm))
        limit = abs(pm) >= self._limit and pm != 0.0
        if limit != self._limit_active:
            self._limit_active = limit
            self._refresh_statusword()

    # =============================================================================================
    # The CiA 402 state machine

    def _set_state(self, new: State) -> None:
        old = self.state
        if new == old:
            return
        self.state = new
        torque_now = new == State.OPERATION_ENABLED or new == State.QUICK_STOP_ACTIVE
        torque_before = old == State.OPERATION_ENABLED or old == State.QUICK_STOP_ACTIVE
        if torque_now and not torque_before:
            self._start_motion()
        if new == State.QUICK_STOP_ACTIVE:
            self._qs_periods = 0
            self._vi = 0.0
        if not torque_now:
            self._set_torque(0.0)
            self._limit_active = False
        self._refresh_statusword()
        self._update_deadline()
        if new == State.OPERATION_ENABLED:
            self._control_now()

    def _start_motion(self) -> None:
        self._torque_since = self._clock()
        self._vi = 0.0
        self._pos_ref = float(self.position_actual)
        self.following_error_actual = 0
        self._over = 0
        self._rpdo_missed = 0
        self._rpdo_seen = False
        self._torque_pm = self.torque_nm = 0.0
        self.torque_demand = 0

    def _refresh_statusword(self) -> None:
        extra = cia402.SW_REMOTE
        st = self.state
        if st == State.OPERATION_ENABLED:
            if self.mode_display in (Mode.CYCLIC_SYNC_TORQUE, Mode.CYCLIC_SYNC_VELOCITY):
                extra |= cia402.SW_FOLLOWS_COMMAND
            elif (self.mode_display == Mode.PROFILE_TORQUE
                  and self.torque_demand == self.target_torque):
                extra |= cia402.SW_TARGET_REACHED
            if self._limit_active:
                extra |= cia402.SW_INTERNAL_LIMIT
        self.statusword = cia402.statusword_for(st, extra)

    def _set_controlword(self, cw: int) -> None:
        previous = self.controlword
        self.controlword = cw
        cmd = cia402.decode_command(cw, previous)
        state = self.state
        if state == _FAULT:
            if cmd == Command.FAULT_RESET:
                self._fault_reset()
            return
        if state in (State.NOT_READY_TO_SWITCH_ON, State.FAULT_REACTION_ACTIVE):
            return
        if cmd == Command.FAULT_RESET:              # the edge means nothing outside FAULT
            cmd = cia402.decode_command(cw & ~cia402.CW_FAULT_RESET_BIT)
        self._set_state(cia402.next_state(state, cmd))
        if self.state == _OE:
            self._control_now()                     # halt bit may have changed

    def _set_mode_pdo(self, mode: int) -> None:
        if mode in cia402.EMULATOR_MODES or mode == 0:
            self._set_mode(mode)

    def _set_mode(self, mode: int) -> None:
        self.mode = mode
        if mode == self.mode_display:
            return
        self.mode_display = mode
        self._vi = 0.0
        self._pos_ref = float(self.position_actual)
        self.following_error_actual = 0
        self._control_now()                         # CST follows its target at once
        self._refresh_statusword()

    def _set_target_torque(self, value: int) -> None:
        self.target_torque = value
        if self.state == _OE and not self._in_sync:
            self._control_now()
            if self.mode_display == _TQ:
                self._refresh_statusword()

    def _set_target_velocity(self, value: int) -> None:
        self.target_velocity = value

    def _set_max_torque(self, value: int) -> None:
        self.max_torque = max(0, min(value, self.peak_permille))
        self._limit = float(self.max_torque)
        if self.state == State.OPERATION_ENABLED:
            self._control_now()

    def _set_torque_slope(self, value: int) -> None:
        self.torque_slope = value

    # =============================================================================================
    # Faults

    def inject_fault(self, code: int, detail: int = 0) -> None:
        """Raise a fault with EMCY error ``code`` as if the drive had detected it (tests)."""
        if self.lock is not None:
            with self.lock:
                self._fault(code, SRC_INJECTED, detail)
        else:
            self._fault(code, SRC_INJECTED, detail)

    def _fault(self, code: int, source: int, detail: int) -> None:
        """Fault reaction: torque off at once, EMCY, FAULT until a fault reset."""
        if self.state in (State.FAULT, State.FAULT_REACTION_ACTIVE, State.NOT_READY_TO_SWITCH_ON):
            return
        self._set_state(State.FAULT_REACTION_ACTIVE)   # torque is off from here
        self.error_code = code
        self.error_register = cia402.error_register_for(code)
        self.fault_source = source
        self.fault_detail = detail
        self._push_history(code)
        self._emcy(code, self.error_register, source, detail)
        self._set_state(State.FAULT)                   # transition 14: reaction complete
        self._flush_events()

    def _fault_reset(self) -> None:
        self.error_code = 0
        self.error_register = 0
        self.fault_source = 0
        self.fault_detail = 0
        self._set_state(State.SWITCH_ON_DISABLED)      # transition 15
        self._emcy(cia402.EMCY_NO_ERROR, 0, 0, 0)

    def _emcy(self, code: int, register: int, source: int, detail: int) -> None:
        if self._emcy_raw & cia402.PDO_COB_INVALID:
            return
        if self.nmt not in (cia402.HB_PRE_OPERATIONAL, cia402.HB_OPERATIONAL):
            return
        detail = max(-2**31, min(2**31 - 1, int(detail)))
        self.emcy_count += 1
        self._send(self._emcy_raw & 0x7FF, _EMCY.pack(code, register, source, detail))

    def _push_history(self, code: int) -> None:
        v = self.values
        n = v[(0x1003, 0)]
        for k in range(min(n, 7), 0, -1):
            v[(0x1003, k + 1)] = v[(0x1003, k)]
        v[(0x1003, 1)] = code
        v[(0x1003, 0)] = min(n + 1, 8)

    # =============================================================================================
    # Timers: heartbeat producer/consumer, SYNC watchdog

    def _set_consumer(self, raw: int) -> None:
        node = (raw >> 16) & 0x7F
        ms = raw & 0xFFFF
        self._consumer_id = node if node and ms else 0
        # In lockstep the rig's time moves only on SYNC and every watchdog is a wall-clock one:
        # the consumer then waits at least drive.lockstep_timeout_s, so that a loaded machine
        # (a starved heartbeat thread) cannot fault a deterministic run.
        self._consumer_s = max(ms * 1e-3, self.lockstep_timeout_s if self.lockstep else 0.0)
        self._hb_master_last = None

    @property
    def master_heartbeat_seen(self) -> bool:
        """True while the heartbeat consumer (0x1016) is armed by a heartbeat of the master."""
        return bool(self._consumer_id) and self._hb_master_last is not None

    def sync_timeout_s(self) -> float:
        """The SYNC watchdog's timeout: wall-clock in lockstep, else a number of periods."""
        return self._sync_timeout

    def _set_period(self, period_s: float) -> None:
        self.period_s = period_s
        self._sync_timeout = (self.lockstep_timeout_s if self.lockstep
                              else self.sync_timeout_periods * period_s)

    def _deadline(self) -> float:
        t = self._hb_next
        if self._consumer_id and self._hb_master_last is not None:
            t = min(t, self._hb_master_last + self._consumer_s)
        if self._last_sync is not None and (self.state == State.OPERATION_ENABLED
                                            or self.state == State.QUICK_STOP_ACTIVE):
            t = min(t, max(self._last_sync, self._torque_since) + self._sync_timeout)
        return t

    def _update_deadline(self) -> None:
        t = self._deadline()
        earlier = t < self.next_deadline
        self.next_deadline = t
        if earlier and self.on_deadline is not None:
            self.on_deadline(t)

    def poll(self, now: float | None = None) -> float:
        """Run the timers due at ``now``; returns the next deadline (inf: none)."""
        now = self._clock() if now is None else now
        if now >= self._hb_next:
            if self._hb_ms:
                period = self._hb_ms * 1e-3
                self._send(cia402.COB_HEARTBEAT + self.node_id, _HB[self.nmt])
                self._hb_next += period
                if self._hb_next <= now:
                    self._hb_next = now + period
            else:
                self._hb_next = _INF
        if (self._consumer_id and self._hb_master_last is not None
                and now > self._hb_master_last + self._consumer_s):
            self._hb_master_last = None                # re-armed by the next heartbeat
            if self.nmt != cia402.HB_STOPPED:
                self._fault(cia402.EMCY_HEARTBEAT, SRC_HEARTBEAT, self._consumer_id)
        if self._last_sync is not None and (self.state == State.OPERATION_ENABLED
                                            or self.state == State.QUICK_STOP_ACTIVE):
            last = max(self._last_sync, self._torque_since)
            if now > last + self._sync_timeout:
                self._fault(cia402.EMCY_SYNC_TIMEOUT, SRC_SYNC,
                            int((now - last) * 1e3))
        self.next_deadline = self._deadline()
        return self.next_deadline

    # =============================================================================================
    # Event TPDOs

    def _flush_events(self) -> None:
        if self.nmt != cia402.HB_OPERATIONAL:
            return
        for p in self._event_tpdos:
            data = p.pack(self)
            if data != p.last:
                p.last = data
                self._send(p.cob_id, data)

    # =============================================================================================
    # SDO object access

    def read(self, index: int, subindex: int = 0) -> Any:
        """The present value of an object (live or stored), without access checks."""
        name = LIVE.get((index, subindex))
        if name is not None:
            return getattr(self, name)
        self.od.entry(index, subindex)
        return self.values[(index, subindex)]

    def _sdo_upload(self, index: int, sub: int) -> bytes:
        e = self.od.entry(index, sub)
        if not e.readable:
            raise SdoAbort(cia402.SDO_WRITE_ONLY, f"0x{index:04X}:{sub:02X}")
        return e.encode(self.read(index, sub))

    def _sdo_probe(self, index: int, sub: int, size: int | None) -> None:
        e = self.od.entry(index, sub)
        if not e.writable:
            raise SdoAbort(cia402.SDO_READ_ONLY, f"0x{index:04X}:{sub:02X}")
        if size is not None and e.size is not None and size != e.size:
            raise SdoAbort(cia402.SDO_WRONG_LENGTH, f"0x{index:04X}:{sub:02X}")

    def _sdo_download(self, index: int, sub: int, data: bytes) -> None:
        e = self.od.entry(index, sub)
        if not e.writable:
            raise SdoAbort(cia402.SDO_READ_ONLY, f"0x{index:04X}:{sub:02X}")
        if isinstance(data, _Unsized):
            data = bytes(data[:e.size]) if e.size is not None else bytes(data)
        self.write(index, sub, e.decode(data))

    def write(self, index: int, subindex: int, value: Any) -> None:
        """Write an object as an SDO download would (checks and side effects; raises SdoAbort)."""
        e = self.od.entry(index, subindex)
        if not e.writable:
            raise SdoAbort(cia402.SDO_READ_ONLY, f"0x{index:04X}:{subindex:02X}")
        if e.fmt is not None:
            e.check_range(value)
        key = (index, subindex)
        if 0x1400 <= index <= 0x1BFF:
            self._write_pdo_param(e, value)
            return
        hook = _HOOKS.get(key) or _HOOKS.get((index, None))
        if hook is not None:
            hook(self, e, value)
            return
        self._store(key, value)

    def _store(self, key: tuple[int, int], value: Any) -> None:
        name = LIVE.get(key)
        if name is not None:
            setattr(self, name, value)
        else:
            self.values[key] = value

    def _write_pdo_param(self, e: Entry, value: int) -> None:
        index, sub = e.index, e.subindex
        group, n = index & 0xFE00, index & 0x01FF
        if n > 3 or group not in (0x1400, 0x1600, 0x1800, 0x1A00):
            raise SdoAbort(cia402.SDO_NO_OBJECT, f"0x{index:04X}")
        pdo = (self.tpdos if group >= 0x1800 else self.rpdos)[n]
        v = self.values
        if group in (0x1400, 0x1800):
            if sub == 1:
                pdo.check_cob(value)
                cob = value & 0x7FF
                if not value & cia402.PDO_COB_INVALID and cob in (
                        self.sync_cob, self._emcy_raw & 0x7FF, cia402.COB_SDO_TX + self.node_id):
                    raise SdoAbort(cia402.SDO_VALUE_RANGE, f"COB-ID 0x{cob:03X} is in use")
            elif sub == 2:
                pdo.check_trans(value)
        else:
            if sub == 0:
                pdo.check_count(value, v, self.od, LIVE, self._rx_setters)
            else:
                pdo.check_entry_write(v)
                pdo.check_entry(value, self.od, LIVE, self._rx_setters)
        v[(index, sub)] = value
        pdo.compile(v, self.od, LIVE, self._rx_setters)
        self._rebuild()

    # -- hooks of objects with side effects ------------------------------------------------------

    def _hook_controlword(self, e: Entry, value: int) -> None:
        self._set_controlword(value)

    def _hook_mode(self, e: Entry, value: int) -> None:
        if value not in cia402.EMULATOR_MODES and value != 0:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, f"mode {value} not supported")
        self._set_mode(value)

    def _hook_target_torque(self, e: Entry, value: int) -> None:
        self._set_target_torque(value)

    def _hook_target_velocity(self, e: Entry, value: int) -> None:
        self._set_target_velocity(value)

    def _hook_max_torque(self, e: Entry, value: int) -> None:
        self._set_max_torque(value)

    def _hook_torque_slope(self, e: Entry, value: int) -> None:
        self._set_torque_slope(value)

    def _hook_error_history(self, e: Entry, value: int) -> None:
        if value != 0:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, "only 0 (clear) may be written")
        for k in range(0, 9):
            self.values[(0x1003, k)] = 0

    def _hook_sync_cob(self, e: Entry, value: int) -> None:
        if value & 0x60000000:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, "SYNC consumer only, 11-bit identifiers")
        self.values[(0x1005, 0)] = value
        self.sync_cob = value & 0x7FF
        self._rebuild()

    def _hook_emcy_cob(self, e: Entry, value: int) -> None:
        if value & 0x20000000:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, "11-bit identifiers only")
        self.values[(0x1014, 0)] = value
        self._emcy_raw = value

    def _hook_consumer(self, e: Entry, value: int) -> None:
        node = (value >> 16) & 0xFF
        if node > 127 or value >> 24:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, f"node id {node}")
        self.values[(0x1016, 1)] = value
        self._set_consumer(value)
        self._rebuild()
        self._update_deadline()

    def _hook_producer(self, e: Entry, value: int) -> None:
        self.values[(0x1017, 0)] = value
        self._hb_ms = value
        self._hb_next = self._clock() + value * 1e-3 if value else _INF
        self._update_deadline()

    def _hook_period(self, e: Entry, value: int) -> None:
        if self.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE):
            raise SdoAbort(cia402.SDO_DEVICE_STATE, "interpolation period fixed while enabled")
        key_v, key_i = (0x60C2, 1), (0x60C2, 2)
        val = value if e.subindex == 1 else self.values[key_v]
        idx = value if e.subindex == 2 else self.values[key_i]
        problem = period_problem(self.profile, val, idx)
        if e.subindex == 1 and problem is not None:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, f"{self.profile_name} profile: {problem}")
        self.values[(0x60C2, e.subindex)] = value
        if problem is None:          # an index written ahead of its value takes effect with it
            self._set_period(interpolation_period_s(val, idx))

    def _hook_limits(self, e: Entry, value: int) -> None:
        lo = value if e.subindex == 1 else self.values[(0x607D, 1)]
        hi = value if e.subindex == 2 else self.values[(0x607D, 2)]
        if lo > hi:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, "min position limit above max")
        self.values[(0x607D, e.subindex)] = value
        self.limit_low, self.limit_high = lo, hi

    def _hook_window(self, e: Entry, value: int) -> None:
        self.values[(0x6065, 0)] = value
        self.following_window = value

    def _hook_inject(self, e: Entry, value: int) -> None:
        if value == 0:
            raise SdoAbort(cia402.SDO_VALUE_RANGE, "error code 0 is not a fault")
        self._fault(value, SRC_INJECTED, 0)


_HOOKS: dict[tuple[int, int | None], Callable[[Drive, Entry, Any], None]] = {
    (0x6040, 0): Drive._hook_controlword,
    (0x6060, 0): Drive._hook_mode,
    (0x6071, 0): Drive._hook_target_torque,
    (0x60FF, 0): Drive._hook_target_velocity,
    (0x6072, 0): Drive._hook_max_torque,
    (0x6087, 0): Drive._hook_torque_slope,
    (0x1003, 0): Drive._hook_error_history,
    (0x1005, 0): Drive._hook_sync_cob,
    (0x1014, 0): Drive._hook_emcy_cob,
    (0x1016, 1): Drive._hook_consumer,
    (0x1017, 0): Drive._hook_producer,
    (0x60C2, None): Drive._hook_period,
    (0x607D, None): Drive._hook_limits,
    (0x6065, 0): Drive._hook_window,
    (0x2001, 0): Drive._hook_inject,
}
