"""The per-cycle table of a motion at the control period (Assumption 4, Remark 2).

Everything a control cycle needs from the desired motion is computed once, before anything
moves, so that a cycle costs a row look-up and a few 6x6 products:
t, q_d, q_d_dot, q_d_ddot (task space), y_d, y_d_dot, y_d_ddot (joint space, legs), the nominal
joint-space terms M0 = M1(q_d), C0 = C1(q_d, q_d_dot), G0 = G1(q_d) of eqs. (7)-(9) and (16)-(18),
the Jacobian J(q_d), the nominal load on each nut F_L (eq. 19 on the desired motion, see
:func:`tabulate`) and the evaluation window mask.
"""

from __future__ import annotations

import collections
import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from stewart_hil.model import Model, joint_space_terms, leg_lengths
from stewart_hil.trajectory.motion import Motion

F64 = NDArray[np.float64]

CHUNK = 2048


@dataclass(frozen=True)
class Table:
    """Row k holds the desired state at t[k] = t0 + k * period. Shapes: (N,) or (N, 6) or
    (N, 6, 6); SI (m, rad, N, s)."""

    period: float
    t: F64
    q_d: F64
    q_d_dot: F64
    q_d_ddot: F64
    y_d: F64
    y_d_dot: F64
    y_d_ddot: F64
    M0: F64
    C0: F64
    G0: F64
    J: F64
    F_L: F64
    window: NDArray[np.bool_]
    name: str = ""

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) else 0.0

    def index(self, t: float) -> int:
        """The row of time t (nearest sample, clamped to the table)."""
        k = int(round((t - float(self.t[0])) / self.period))
        return min(max(k, 0), len(self) - 1)


def concat(first: Table, second: Table, name: str = "") -> Table:
    """``first`` up to (not including) its last row, then ``second``: the end point of the first
    is the start of the second (a move to the start of a motion), so the second's rows, already
    computed and checked, are reused as they are and shifted to follow on the same time grid."""
    if abs(first.period - second.period) > 1e-15:
        raise ValueError(f"tables of different periods ({first.period} s, {second.period} s)")
    n1 = len(first) - 1
    fields = ("q_d", "q_d_dot", "q_d_ddot", "y_d", "y_d_dot", "y_d_ddot", "M0", "C0", "G0",
              "J", "F_L", "window")
    parts = {f: np.concatenate([getattr(first, f)[:n1], getattr(second, f)]) for f in fields}
    n = n1 + len(second)
    return Table(period=first.period, t=float(first.t[0]) + np.arange(n) * first.period,
                 name=name, **parts)


#: tables of the paper's motions kept per process (a study runs the same motions on every rig:
#: the table depends on the motion, the nominal model and the period, not on the rig)
_CACHE: "collections.OrderedDict[tuple[Any, ...], Table]" = collections.OrderedDict()
CACHE_TABLES = 8
CACHE_MAX_ROWS = 65536                      # 84 MB; a paper motion has about 8,000


def _model_key(model: Model) -> tuple[Any, ...]:
    out: list[Any] = []
    for f in dataclasses.fields(model):
        v = getattr(model, f.name)
        out.append(np.asarray(v, dtype=float).tobytes() if isinstance(v, np.ndarray) else v)
    return tuple(out)


def tabulate(motion: Motion, model: Model, period: float, *, name: str | None = None) -> Table:
    """:func:`compute_table`, kept per process for sinusoidal motions (the same motion on the
    same nominal model at the same period is the same table: its arrays are read-only)."""
    from stewart_hil.trajectory.motion import SineMotion

    if not isinstance(motion, SineMotion):
        return compute_table(motion, model, period, name=name)
    # the key leaves out where the motion was read from (a campaign's worker reads each run's
    # motion from a file of its own: the same motion, another path)
    key = (repr(dataclasses.replace(motion, source="")), _model_key(model), float(period), name)
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    table = compute_table(motion, model, period, name=name)
    if len(table) > CACHE_MAX_ROWS:
        return table                        # a long motion: one run's, not kept
    for f in dataclasses.fields(table):
        v = getattr(table, f.name)
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    _CACHE[key] = table
    while len(_CACHE) > CACHE_TABLES:
        _CACHE.popitem(last=False)
    return table


def compute_table(motion: Motion, model: Model, period: float, *,
                  name: str | None = None) -> Table:
    """Sample ``motion`` at ``t_k = k * period`` for k = 0 .. ceil(duration / period) (the last
    row is at or after the end, holding the end point) and compute the nominal terms.

    The joint-space kinematics follow from y = l(q): y_dot = J q_dot, y_ddot = J q_ddot +
    dJ/dt q_dot. The nominal nut load F_L = (M0 - diag(m_a)) y_ddot_d + C0 y_dot_d + G0 is eq.
    (19) evaluated on the desired motion without the actuator's own reflected rotor inertia m_a
    (that force is spent inside the motor, it does not load the screw-nut contact).
    """
    if not period > 0:
        raise ValueError("period must be > 0")
    n = int(np.ceil(motion.duration / period - 1e-9)) + 1
    t = np.arange(n) * period
    q, qd, qdd = motion.evaluate(t)
    y = np.empty((n, 6))
    yd = np.empty((n, 6))
    ydd = np.empty((n, 6))
    M0 = np.empty((n, 6, 6))
    C0 = np.empty((n, 6, 6))
    G0 = np.empty((n, 6))
    J = np.empty((n, 6, 6))
    FL = np.empty((n, 6))
    ma = np.asarray(model.actuator_mass, dtype=float)
    for a in range(0, n, CHUNK):
        b = min(a + CHUNK, n)
        terms = joint_space_terms(model, q[a:b], qd[a:b])
        y[a:b] = leg_lengths(model, q[a:b])
        yd[a:b] = np.einsum("nij,nj->ni", terms.J, qd[a:b])
        ydd[a:b] = (np.einsum("nij,nj->ni", terms.J, qdd[a:b])
                    + np.einsum("nij,nj->ni", terms.Jd, qd[a:b]))
        M0[a:b] = terms.M1
        C0[a:b] = terms.C1
        G0[a:b] = terms.G1
        J[a:b] = terms.J
        FL[a:b] = (np.einsum("nij,nj->ni", terms.M1, ydd[a:b]) - ma * ydd[a:b]
                   + np.einsum("nij,nj->ni", terms.C1, yd[a:b]) + terms.G1)
    return Table(period=float(period), t=t, q_d=q, q_d_dot=qd, q_d_ddot=qdd, y_d=y,
                 y_d_dot=yd, y_d_ddot=ydd, M0=M0, C0=C0, G0=G0, J=J, F_L=FL,
                 window=motion.window(t), name=name if name is not None else motion.name)
