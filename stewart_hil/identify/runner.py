"""Running the plan: one velocity command per SYNC, one recorded row per SYNC.

The runner is clock-free and transport-free: it talks to a :class:`CylinderIO` (``cycle(v_cmd)``
sends the target velocity, SYNC, waits for the drive's TPDOs and returns a :class:`Sample`), so
the same code runs over CAN against the virtual rig, a real drive, or a test double. Time is the
SYNC count times the protocol period.

Each move is a trapezoid of the velocity command: a ramp at ``accel_mps2``, the cruise, and a
braking ramp that starts from the *measured* position (when the remaining distance falls to the
braking distance plus two periods of travel, for the one-period CSV delay) and follows
v = sqrt(2 a d) to the end point, so the strokes end where planned however the drive's loop
lags. A standstill of ``hold_s`` follows every stroke.

Safety, checked every cycle (abort = velocity 0 for a few cycles, then the drive is disabled by
the caller): the drive's statusword fault bit / an EMCY, missing TPDOs, the measured length outside
the travel by more than ``limits.travel_guard_m``, and a cruise whose smoothed velocity stays off
the command by more than ``limits.following_error_mps``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable
from typing import Protocol as TypingProtocol

from stewart_hil.errors import StewartError
from stewart_hil.identify.analysis import (
    PHASE_ACCEL,
    PHASE_CRUISE,
    PHASE_DECEL,
    PHASE_HOLD,
    PHASE_IDLE,
    Recording,
    RecordingBuilder,
)
from stewart_hil.identify.protocol import Plan, Stroke
from stewart_hil.identify.weights import WeightChangeAborted, WeightChanger


class ProtocolAborted(StewartError):
    """The protocol stopped for safety in the middle; the message names the stroke."""


@dataclass(frozen=True)
class Sample:
    """What the drive reported at one SYNC, in SI (the CAN edge converted it via Scaling)."""

    length_m: float
    velocity_mps: float
    force_n: float            # motor force from torque actual (0x6077): per-mille -> N m -> N
    torque_permille: int
    statusword: int
    fault: str | None = None  # a drive fault / EMCY / timeout seen in this cycle


class CylinderIO(TypingProtocol):
    """The one drive of the protocol, in CSV (mode 9)."""

    def start(self) -> Sample:
        """Commission (PDO map, period, mode 9), enable; the first sample."""

    def cycle(self, velocity_mps: float) -> Sample:
        """Send the target velocity, SYNC, wait for the TPDOs; the sample of this SYNC."""

    def stop(self) -> list[str]:
        """Disable and stop the drive (best effort; idempotent); the problems seen."""


StrokeHook = Callable[[Stroke | None, str], None]


class Runner:
    """Runs a checked :class:`Plan` over a :class:`CylinderIO`."""

    #: periods of travel added to the braking distance (the command acts one period late and
    #: the position is one period old)
    LAG_PERIODS = 2.0
    #: cycles of zero command sent on an abort before the caller disables the drive
    ABORT_CYCLES = 50
    #: consecutive cruise cycles off the command before the following check trips
    FOLLOWING_CYCLES = 25

    def __init__(self, plan: Plan, io: CylinderIO, changer: WeightChanger,
                 on_stroke: StrokeHook | None = None,
                 idle: Callable[[], None] | None = None) -> None:
        self.plan = plan
        self.p = plan.protocol
        self.io = io
        self.changer = changer
        self.on_stroke = on_stroke or (lambda stroke, what: None)
        #: called once per cycle while waiting for a weight change (a lockstep run against an
        #: operator sleeps here instead of spinning SYNCs as fast as the drive answers)
        self.idle = idle or (lambda: None)
        self.rec = RecordingBuilder(plan.cycles + 4096)
        self.k = 0
        self.x = math.nan
        self.weight = math.nan
        self.stroke_index = -1
        self.completed = 0
        self._last: Sample | None = None
        self._vfilt = 0.0

    @property
    def t(self) -> float:
        return self.k * self.p.period_s

    def recording(self) -> Recording:
        return self.rec.build()

    # -- the protocol ------------------------------------------------------------------------
    def run(self) -> Recording:
        p = self.p
        total = len(p.weights_kg)
        self._first(self.io.start())
        try:
            for si, w in enumerate(p.weights_kg):
                self.stroke_index = -1
                self._move(p.travel_min_m, p.approach_speed_mps, None)
                self._change_weight(w, si, total)
                self._hold(p.hold_s, None)
                for s in self.plan.series(si):
                    self.on_stroke(s, "start")
                    self._stroke(s)
                    self.completed += 1
                    self.on_stroke(s, "done")
            self.stroke_index = -1
            self._hold(p.hold_s, None)
        except BaseException as exc:
            self._abort()
            if isinstance(exc, StewartError) and not isinstance(
                    exc, (ProtocolAborted, WeightChangeAborted)):
                # a comms error deep in a cycle: say where the protocol was
                raise ProtocolAborted(f"{self._where()}: {exc}") from exc
            raise
        finally:
            self.changer.close()
        return self.recording()

    def _where(self) -> str:
        if 0 <= self.stroke_index < len(self.plan.strokes):
            return self.plan.strokes[self.stroke_index].label(len(self.plan.strokes))
        return f"at t = {self.t:.3f} s (between strokes)"

    def _first(self, s: Sample) -> None:
        self._record(s, -1, PHASE_IDLE, 0.0)

    # -- one cycle ---------------------------------------------------------------------------
    def _cycle(self, v_cmd: float, stroke: int, phase: int) -> Sample:
        s = self.io.cycle(v_cmd)
        self.k += 1
        self._record(s, stroke, phase, v_cmd)
        if s.fault:
            raise ProtocolAborted(f"{self._where()}: the drive faulted: {s.fault}")
        if not math.isfinite(s.length_m):
            raise ProtocolAborted(f"{self._where()}: no position from the drive")
        return s

    def _record(self, s: Sample, stroke: int, phase: int, v_cmd: float) -> None:
        self.x = s.length_m
        self._last = s
        self.rec.append(self.t, stroke, phase, v_cmd, s.length_m, s.velocity_mps, s.force_n,
                        s.torque_permille, s.statusword, self.weight)

    # -- moves -------------------------------------------------------------------------------
    def _move(self, target: float, speed: float, stroke: Stroke | None) -> None:
        """A trapezoidal move to ``target`` (m) at ``speed`` (m/s)."""
        p = self.p
        dt = p.period_s
        a = p.accel_mps2
        idx = stroke.index if stroke is not None else -1
        self.stroke_index = idx
        dist = target - self.x
        if abs(dist) < 1e-6:
            return
        sign = 1.0 if dist > 0 else -1.0
        lag = self.LAG_PERIODS * dt
        v = 0.0
        phase = PHASE_ACCEL
        cruise_cycles = 0
        settle_cycles = int(round(p.settle_s / dt))
        smooth = max(p.window.smooth_s, dt)
        alpha = dt / smooth
        self._vfilt = 0.0
        off = 0
        guard = stroke is not None
        while True:
            rem = (target - self.x) * sign
            if phase != PHASE_DECEL and rem <= v * v / (2.0 * a) + v * lag:
                phase = PHASE_DECEL
            if phase == PHASE_ACCEL:
                v = min(speed, v + a * dt)
                if v >= speed:
                    phase = PHASE_CRUISE
            elif phase == PHASE_CRUISE:
                v = speed
            else:
                ideal = math.sqrt(2.0 * a * max(rem - v * lag, 0.0))
                v = min(v, max(ideal, v - 1.5 * a * dt))
                if v < 0.5 * a * dt or rem <= 0.0:
                    v = 0.0
            s = self._cycle(sign * v, idx, phase)
            self._vfilt += alpha * (s.velocity_mps - self._vfilt)
            if guard:
                self._check_travel(s)
                if phase == PHASE_CRUISE:
                    cruise_cycles += 1
                    if cruise_cycles > settle_cycles and \
                            abs(self._vfilt - sign * speed) > p.following_error_mps:
                        off += 1
                        if off >= self.FOLLOWING_CYCLES:
                            raise ProtocolAborted(
                                f"{self._where()}: velocity {self._vfilt:.4f} m/s does not "
                                f"follow the command {sign * speed:.4f} m/s (limit "
                                f"{p.following_error_mps:g} m/s, identify.limits."
                                f"following_error_mps): stopped")
                    else:
                        off = 0
            if v == 0.0 and phase == PHASE_DECEL:
                return

    def _stroke(self, s: Stroke) -> None:
        self._move(s.end_m, s.speed_mps, s)
        self._hold(self.p.hold_s, s)

    def _hold(self, seconds: float, stroke: Stroke | None) -> None:
        idx = stroke.index if stroke is not None else -1
        for _ in range(int(round(seconds / self.p.period_s))):
            s = self._cycle(0.0, idx, PHASE_HOLD if stroke is not None else PHASE_IDLE)
            if stroke is not None:
                self._check_travel(s)

    def _check_travel(self, s: Sample) -> None:
        p = self.p
        g = p.travel_guard_m
        if not p.travel_min_m - g <= s.length_m <= p.travel_max_m + g:
            raise ProtocolAborted(
                f"{self._where()}: leg at {s.length_m:.4f} m left the travel "
                f"[{p.travel_min_m:.3f}, {p.travel_max_m:.3f}] m by more than "
                f"{g * 1e3:g} mm (identify.limits.travel_guard_m): stopped")

    def _change_weight(self, weight: float, series: int, total: int) -> None:
        self.on_stroke(None, f"weight {weight:g} kg")
        self.changer.begin(weight, series, total)
        while True:
            got = self.changer.poll()
            if got is not None:
                self.weight = float(got)
                return
            self._cycle(0.0, -1, PHASE_IDLE)
            self.idle()

    def _abort(self) -> None:
        """Zero velocity for a few cycles (the drive's loop brakes), ignoring further faults."""
        for _ in range(self.ABORT_CYCLES):
            try:
                s = self.io.cycle(0.0)
            except (StewartError, OSError):
                return
            self.k += 1
            self._record(s, -1, PHASE_IDLE, 0.0)
            if s.fault:
                return
            if abs(s.velocity_mps) < 1e-3:
                break

