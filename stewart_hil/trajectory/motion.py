"""Desired platform motions as smooth functions of time (pure numpy, SI inside).

Every motion has a ``duration`` (s) and ``evaluate(t) -> (q, q_dot, q_ddot)`` for an array of
times ``t`` (shape (N,)), returning three (N, 6) arrays, pose q = [x, y, z, roll, pitch, yaw] in
m and rad relative to home, and ``window(t) -> (N,) bool``, the part of the motion over which
tracking errors are evaluated. Times outside [0, duration] are clamped (a motion holds its end
points).

Smoothness: every motion here is C2 (no step in position, velocity or acceleration), also at the
joints of a :class:`Sequence` provided the pieces meet at rest (``move``, ``hold`` and a
:class:`SineMotion` all start and end at rest, zero velocity and acceleration).

The envelope that ramps a sinusoid in and out is a polynomial ``E(s)``, s in [0, 1], with
E(0) = 0, E(1) = 1 and vanishing first and second derivatives at both ends:
- ``quintic``:  E = 10 s^3 - 15 s^4 + 6 s^5                (C2, the default)
- ``septic``:   E = 35 s^4 - 84 s^5 + 70 s^6 - 20 s^7      (C3: also no step in jerk)
For q = E(t) A sin(w t + phi): q' = E' A sin + E A w cos and q'' = E'' A sin + 2 E' A w cos -
E A w^2 sin, so E = E' = E'' = 0 at the start of the ramp gives q = q' = q'' = 0 whatever the
phase, and E = 1, E' = E'' = 0 at its end joins the plain sinusoid without a step. (A raised
cosine (1 - cos(pi s)) / 2 has E''(0) = pi^2 / 2 and would step the acceleration by
E''(0) A sin(phi) / T_ramp^2 for any phase other than 0 or pi, so it is not offered.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence as Seq

import numpy as np
from numpy.typing import ArrayLike, NDArray

F64 = NDArray[np.float64]

DOFS = ("surge", "sway", "heave", "roll", "pitch", "yaw")
ANGULAR = frozenset({"roll", "pitch", "yaw"})
ENVELOPES = ("quintic", "septic")


def envelope(kind: str, s: F64) -> tuple[F64, F64, F64]:
    """E(s), dE/ds, d2E/ds2 for s clipped to [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    if kind == "quintic":
        s2 = s * s
        e = s2 * s * (10.0 - 15.0 * s + 6.0 * s2)
        de = 30.0 * s2 * (1.0 - s) ** 2
        dde = 60.0 * s * (1.0 - s) * (1.0 - 2.0 * s)
        return e, de, dde
    if kind == "septic":
        s2 = s * s
        s3 = s2 * s
        e = s3 * s * (35.0 - 84.0 * s + 70.0 * s2 - 20.0 * s3)
        de = 140.0 * s3 * (1.0 - s) ** 3
        dde = 420.0 * s2 * (1.0 - s) ** 2 * (1.0 - 2.0 * s)
        return e, de, dde
    raise ValueError(f"unknown envelope {kind!r} (choose one of {', '.join(ENVELOPES)})")


def _times(t: ArrayLike, duration: float) -> F64:
    return np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, duration)


class Motion:
    """Base class: a desired pose trajectory of finite duration."""

    duration: float = 0.0
    name: str = ""

    def evaluate(self, t: ArrayLike) -> tuple[F64, F64, F64]:
        raise NotImplementedError

    def window(self, t: ArrayLike) -> NDArray[np.bool_]:
        """Where tracking errors count (default: nowhere)."""
        return np.zeros(np.atleast_1d(np.asarray(t)).shape, dtype=bool)

    @property
    def start_pose(self) -> F64:
        return self.evaluate(np.array([0.0]))[0][0]

    @property
    def end_pose(self) -> F64:
        return self.evaluate(np.array([self.duration]))[0][0]


@dataclass(frozen=True)
class Sine:
    """One sinusoid on one DOF: offset + A sin(2 pi f tau + phase), SI (m or rad, Hz, rad)."""

    dof: int
    amplitude: float
    frequency_hz: float
    phase_rad: float = 0.0
    offset: float = 0.0


@dataclass
class SineMotion(Motion):
    """A sum of per-DOF sinusoids under a smooth envelope, with holds at both ends.

    Timeline: hold_start_s at the offset pose, ramp_in_s (envelope 0 -> 1), ``periods`` whole
    periods of the base period (1 / the lowest frequency) at full amplitude (the evaluation
    window), ramp_out_s (envelope 1 -> 0), hold_end_s. The sinusoids' time tau starts at the
    beginning of the ramp-in, so a phase is meant relative to that instant.
    """

    sines: tuple[Sine, ...]
    periods: int
    ramp_in_s: float
    ramp_out_s: float
    hold_start_s: float = 0.0
    hold_end_s: float = 0.0
    envelope_kind: str = "quintic"
    name: str = ""
    source: str = ""
    description: str = ""
    _amp: F64 = field(init=False, repr=False)
    _w: F64 = field(init=False, repr=False)
    _phi: F64 = field(init=False, repr=False)
    _dof: NDArray[np.int64] = field(init=False, repr=False)
    _offset: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self._amp = np.array([s.amplitude for s in self.sines], dtype=float)
        self._w = np.array([2.0 * np.pi * s.frequency_hz for s in self.sines], dtype=float)
        self._phi = np.array([s.phase_rad for s in self.sines], dtype=float)
        self._dof = np.array([s.dof for s in self.sines], dtype=np.int64)
        self._offset = np.zeros(6)
        for s in self.sines:
            self._offset[s.dof] += s.offset
        moving = self.ramp_in_s + self.evaluated_s + self.ramp_out_s if self.sines else 0.0
        self.duration = self.hold_start_s + moving + self.hold_end_s

    @property
    def base_period_s(self) -> float:
        """1 / the lowest frequency (0 for a motion without sinusoids)."""
        if not self.sines:
            return 0.0
        return 1.0 / min(s.frequency_hz for s in self.sines)

    @property
    def evaluated_s(self) -> float:
        return self.periods * self.base_period_s

    @property
    def window_start_s(self) -> float:
        return self.hold_start_s + self.ramp_in_s

    @property
    def window_end_s(self) -> float:
        return self.window_start_s + self.evaluated_s

    @property
    def commanded_dofs(self) -> tuple[int, ...]:
        """The DOFs that move, ordered by decreasing amplitude (the first is the 'commanded'
        DOF of a single-axis test)."""
        best: dict[int, float] = {}
        for s in self.sines:
            best[s.dof] = max(best.get(s.dof, 0.0), abs(s.amplitude))
        return tuple(sorted(best, key=lambda d: -best[d]))

    def _env(self, t: F64) -> tuple[F64, F64, F64]:
        """Envelope value and its time derivatives at times t."""
        e = np.zeros_like(t)
        de = np.zeros_like(t)
        dde = np.zeros_like(t)
        t0 = self.hold_start_s
        t1 = self.window_end_s
        if self.ramp_in_s > 0:
            rin = (t >= t0) & (t < t0 + self.ramp_in_s)
            a, b, c = envelope(self.envelope_kind, (t[rin] - t0) / self.ramp_in_s)
            e[rin], de[rin], dde[rin] = a, b / self.ramp_in_s, c / self.ramp_in_s**2
        full = (t >= t0 + self.ramp_in_s) & (t <= t1)
        e[full] = 1.0
        if self.ramp_out_s > 0:
            rout = (t > t1) & (t < t1 + self.ramp_out_s)
            a, b, c = envelope(self.envelope_kind, (t[rout] - t1) / self.ramp_out_s)
            e[rout], de[rout], dde[rout] = 1.0 - a, -b / self.ramp_out_s, -c / self.ramp_out_s**2
        return e, de, dde

    def evaluate(self, t: ArrayLike) -> tuple[F64, F64, F64]:
        t = _times(t, self.duration)
        n = t.shape[0]
        q = np.tile(self._offset, (n, 1))
        qd = np.zeros((n, 6))
        qdd = np.zeros((n, 6))
        if not self.sines:
            return q, qd, qdd
        e, de, dde = self._env(t)
        tau = (t - self.hold_start_s)[:, None]
        arg = tau * self._w[None, :] + self._phi[None, :]
        sn = np.sin(arg)
        cs = np.cos(arg)
        A = self._amp[None, :]
        w = self._w[None, :]
        p = e[:, None] * A * sn
        v = de[:, None] * A * sn + e[:, None] * A * w * cs
        a = (dde[:, None] * A * sn + 2.0 * de[:, None] * A * w * cs
             - e[:, None] * A * w * w * sn)
        for j, d in enumerate(self._dof):
            q[:, d] += p[:, j]
            qd[:, d] += v[:, j]
            qdd[:, d] += a[:, j]
        return q, qd, qdd

    def window(self, t: ArrayLike) -> NDArray[np.bool_]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if not self.sines:
            return np.zeros(t.shape, dtype=bool)
        # Half-open [start, end): exactly `periods` whole periods of samples.
        return (t >= self.window_start_s - 1e-12) & (t < self.window_end_s - 1e-12)


@dataclass
class Quintic(Motion):
    """A point-to-point segment with given position, velocity and acceleration at both ends
    (a quintic polynomial per DOF); C2 and exact at the boundary conditions."""

    q0: F64
    v0: F64
    a0: F64
    q1: F64
    v1: F64
    a1: F64
    T: float
    name: str = "segment"
    _c: F64 = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.T > 0:
            raise ValueError("segment duration must be > 0")
        vecs = [np.asarray(x, dtype=float).reshape(6) for x in
                (self.q0, self.v0, self.a0, self.q1, self.v1, self.a1)]
        self.q0, self.v0, self.a0, self.q1, self.v1, self.a1 = vecs
        T = self.T
        # Coefficients of q(t) = sum c_k t^k, k = 0..5.
        h = self.q1 - self.q0
        c0, c1, c2 = self.q0, self.v0, self.a0 / 2.0
        c3 = (20 * h - (8 * self.v1 + 12 * self.v0) * T - (3 * self.a0 - self.a1) * T**2) / (
            2 * T**3)
        c4 = (-30 * h + (14 * self.v1 + 16 * self.v0) * T + (3 * self.a0 - 2 * self.a1) * T**2) / (
            2 * T**4)
        c5 = (12 * h - 6 * (self.v1 + self.v0) * T + (self.a1 - self.a0) * T**2) / (2 * T**5)
        self._c = np.stack([c0, c1, c2, c3, c4, c5])  # (6 coeffs, 6 dofs)
        self.duration = T

    def evaluate(self, t: ArrayLike) -> tuple[F64, F64, F64]:
        t = _times(t, self.duration)[:, None]
        c = self._c
        q = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))
        qd = c[1] + t * (2 * c[2] + t * (3 * c[3] + t * (4 * c[4] + t * 5 * c[5])))
        qdd = 2 * c[2] + t * (6 * c[3] + t * (12 * c[4] + t * 20 * c[5]))
        return q, qd, qdd


def move(q_from: ArrayLike, q_to: ArrayLike, duration: float) -> Quintic:
    """A smooth point-to-point move, at rest at both ends (the run's move-to-start)."""
    z = np.zeros(6)
    return Quintic(np.asarray(q_from, float), z, z, np.asarray(q_to, float), z, z, duration,
                   name="move")


def stop_from(q: ArrayLike, q_dot: ArrayLike, q_ddot: ArrayLike, duration: float) -> Quintic:
    """A smooth stop from a moving state (q, q_dot, q_ddot) to rest within ``duration``; it comes
    to rest at q + q_dot * duration / 2, where a linear velocity ramp-down would stop."""
    q = np.asarray(q, float)
    v = np.asarray(q_dot, float)
    z = np.zeros(6)
    return Quintic(q, v, np.asarray(q_ddot, float), q + v * duration / 2.0, z, z, duration,
                   name="stop")


@dataclass
class Hold(Motion):
    """Stand still at ``q`` for ``duration`` seconds."""

    q: F64
    T: float
    name: str = "hold"

    def __post_init__(self) -> None:
        self.q = np.asarray(self.q, dtype=float).reshape(6)
        self.duration = float(self.T)

    def evaluate(self, t: ArrayLike) -> tuple[F64, F64, F64]:
        n = np.atleast_1d(np.asarray(t)).shape[0]
        return np.tile(self.q, (n, 1)), np.zeros((n, 6)), np.zeros((n, 6))


def hold(q: ArrayLike, duration: float) -> Hold:
    return Hold(np.asarray(q, dtype=float), duration)


class Sequence(Motion):
    """Motions one after the other (each piece's own time starts at 0). The pieces must join:
    the end pose of one is the start pose of the next (checked to 1e-9)."""

    def __init__(self, pieces: Seq[Motion], name: str = "sequence") -> None:
        if not pieces:
            raise ValueError("a sequence needs at least one motion")
        for a, b in zip(pieces[:-1], pieces[1:]):
            if not np.allclose(a.end_pose, b.start_pose, atol=1e-9, rtol=0.0):
                raise ValueError(f"{a.name or type(a).__name__} ends at {a.end_pose} but "
                                 f"{b.name or type(b).__name__} starts at {b.start_pose}")
        self.pieces = list(pieces)
        self.starts = np.cumsum([0.0] + [p.duration for p in self.pieces[:-1]])
        self.duration = float(self.starts[-1] + self.pieces[-1].duration)
        self.name = name

    def _which(self, t: F64) -> NDArray[np.int64]:
        return np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0,
                       len(self.pieces) - 1)

    def evaluate(self, t: ArrayLike) -> tuple[F64, F64, F64]:
        t = _times(t, self.duration)
        idx = self._which(t)
        q = np.empty((t.shape[0], 6))
        qd = np.empty_like(q)
        qdd = np.empty_like(q)
        for i, p in enumerate(self.pieces):
            m = idx == i
            if np.any(m):
                q[m], qd[m], qdd[m] = p.evaluate(t[m] - self.starts[i])
        return q, qd, qdd

    def window(self, t: ArrayLike) -> NDArray[np.bool_]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        idx = self._which(np.clip(t, 0.0, self.duration))
        out = np.zeros(t.shape, dtype=bool)
        for i, p in enumerate(self.pieces):
            m = idx == i
            if np.any(m):
                out[m] = p.window(t[m] - self.starts[i])
        return out

    def offset_of(self, piece: int) -> float:
        """Start time of piece ``piece`` within the sequence, s."""
        return float(self.starts[piece])
