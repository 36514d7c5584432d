"""From the recorded strokes to friction points, the fit of model (2) and the estimator's bounds.

Pure numpy/scipy: no CAN, no files. The recording holds one row per SYNC (see
:class:`Recording`); :func:`extract_points` cuts each stroke's constant-velocity window and turns
it into one friction point, :func:`fit_friction` fits

    F_f = sgn(v) (a + b F_L) + Fv v

by weighted least squares and derives the moving bounds [a + b_lo F_L, a + b_hi F_L] and the
viscous bounds from the fit's spread. docs/friction-identification.md gives the reasoning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from numpy.typing import NDArray

from stewart_hil.errors import StewartError
from stewart_hil.identify.protocol import Plan, Protocol, Stroke

# Phase codes of the recording (column ``phase``).
PHASE_IDLE = 0      # approach, weight change, hold between strokes
PHASE_ACCEL = 1
PHASE_CRUISE = 2
PHASE_DECEL = 3
PHASE_HOLD = 4

COLUMNS = ("t", "stroke", "phase", "v_cmd", "x", "v", "force", "torque_pm", "statusword",
           "weight")


class IdentificationError(StewartError):
    """The data do not support an identification (too few valid points, singular fit)."""


@dataclass
class Recording:
    """One row per SYNC: time (s), stroke index (-1 outside strokes), phase code, commanded leg
    velocity (m/s), measured leg length (m) and velocity (m/s), motor force from torque actual
    (N), the raw torque actual (per-mille), the statusword, and the weight on the cylinder (kg)."""

    data: NDArray[np.float64]

    def col(self, name: str) -> NDArray[np.float64]:
        return self.data[:, COLUMNS.index(name)]

    def __len__(self) -> int:
        return int(self.data.shape[0])

    def stroke_rows(self, index: int) -> NDArray[np.float64]:
        return self.data[self.col("stroke") == index]


class RecordingBuilder:
    """Appends rows into a preallocated array (grows by doubling)."""

    def __init__(self, capacity: int = 1024) -> None:
        self.buf = np.full((max(int(capacity), 16), len(COLUMNS)), np.nan)
        self.n = 0

    def append(self, t: float, stroke: int, phase: int, v_cmd: float, x: float, v: float,
               force: float, torque_pm: int, statusword: int, weight: float) -> None:
        if self.n >= self.buf.shape[0]:
            self.buf = np.concatenate([self.buf, np.full_like(self.buf, np.nan)])
        self.buf[self.n] = (t, stroke, phase, v_cmd, x, v, force, torque_pm, statusword, weight)
        self.n += 1

    def build(self) -> Recording:
        return Recording(self.buf[: self.n].copy())


# ---------------------------------------------------------------------------------------------
# Windows and points.


@dataclass(frozen=True)
class Point:
    """One stroke's friction measurement."""

    stroke: int
    series: int
    weight_kg: float
    load_n: float           # F_L = (weight + moving mass) g
    v_cmd_mps: float
    velocity_mps: float     # mean velocity over the window from the encoder: (x1 - x0) / (t1 - t0)
    friction_n: float       # mean motor force - gravity - inertia force over the window
    force_n: float          # mean motor force over the window
    force_std_n: float      # sample standard deviation of the motor force in the window
    accel_mps2: float       # mean acceleration over the window (slope of v(t))
    t0: float
    t1: float
    samples: int
    valid: bool
    note: str = ""
    used: bool = False      # entered the fit (valid and fast enough)

    @property
    def duration_s(self) -> float:
        return self.t1 - self.t0

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in (
            "stroke", "series", "weight_kg", "load_n", "v_cmd_mps", "velocity_mps", "friction_n",
            "force_n", "force_std_n", "accel_mps2", "t0", "t1", "samples", "valid", "used",
            "note")}


def moving_mean(x: NDArray[np.float64], n: int) -> NDArray[np.float64]:
    """Centred moving mean over ``n`` samples (shrinking at the ends)."""
    if n <= 1 or x.size == 0:
        return x.astype(float)
    c = np.concatenate([[0.0], np.cumsum(x, dtype=float)])
    half = n // 2
    i = np.arange(x.size)
    lo = np.clip(i - half, 0, x.size)
    hi = np.clip(i - half + n, 0, x.size)
    return (c[hi] - c[lo]) / (hi - lo)


def longest_run(mask: NDArray[np.bool_]) -> tuple[int, int]:
    """[start, stop) of the longest run of True in ``mask`` ((0, 0) if none)."""
    if not mask.any():
        return 0, 0
    m = np.concatenate([[False], mask, [False]]).astype(np.int8)
    d = np.diff(m)
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    k = int(np.argmax(stops - starts))
    return int(starts[k]), int(stops[k])


def select_window(rows: NDArray[np.float64], p: Protocol) -> tuple[int, int, str]:
    """The constant-velocity window of one stroke's rows, as [start, stop) indices.

    Criterion (documented in docs/friction-identification.md):
    1. only the cruise phase (the command is constant at the stroke's velocity: ramps, the stop
       and the reversal are cut out);
    2. not before ``settle_s`` after the cruise began;
    3. the measured velocity, smoothed by a centred moving mean over ``window.smooth_s``, within
       ``tol_abs + tol_rel |v_cmd|`` of the command;
    4. the longest contiguous run of samples meeting 1-3.
    """
    t = rows[:, COLUMNS.index("t")]
    phase = rows[:, COLUMNS.index("phase")]
    v_cmd = rows[:, COLUMNS.index("v_cmd")]
    v = rows[:, COLUMNS.index("v")]
    cruise = phase == PHASE_CRUISE
    if not cruise.any():
        return 0, 0, "no cruise phase"
    t_c0 = t[np.argmax(cruise)]
    n_smooth = max(1, int(round(p.window.smooth_s / p.period_s)))
    vs = moving_mean(v, n_smooth)
    tol = p.window.tol_abs_mps + p.window.tol_rel * np.abs(v_cmd)
    ok = cruise & (t >= t_c0 + p.settle_s - 1e-9) & (np.abs(vs - v_cmd) < tol)
    i0, i1 = longest_run(ok)
    if i1 - i0 < max(2, n_smooth):
        return 0, 0, "the velocity never settled within the tolerance"
    return i0, i1, ""


def stroke_point(rows: NDArray[np.float64], stroke: Stroke, p: Protocol,
                 weight_kg: float | None = None) -> Point:
    """The friction point of one stroke: the window's mean motor force minus the weight's
    gravity (along the leg, +1 when extending lifts) minus the (small) inertia force of the mean
    acceleration, with the velocity from the encoder over the window."""
    w = stroke.weight_kg if weight_kg is None else weight_kg
    load = p.load_n(w)
    i0, i1, why = select_window(rows, p)
    if i1 - i0 < 2:
        return Point(stroke.index, stroke.series, w, load, stroke.velocity_mps, math.nan,
                     math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, 0, False, why)
    win = rows[i0:i1]
    t = win[:, COLUMNS.index("t")]
    x = win[:, COLUMNS.index("x")]
    v = win[:, COLUMNS.index("v")]
    u = win[:, COLUMNS.index("force")]
    dur = float(t[-1] - t[0])
    vel = float((x[-1] - x[0]) / dur)
    acc = float(np.polyfit(t - t.mean(), v, 1)[0]) if t.size >= 3 else 0.0
    mass = w + p.moving_mass_kg + p.reflected_mass_kg
    f = float(u.mean()) - p.gravity_sign * load - mass * acc
    valid = True
    note = ""
    min_window = 0.5 * min(p.min_measure_s, stroke.measure_s)
    if dur < min_window:
        valid, note = False, f"window {dur:.2f} s shorter than {min_window:.2f} s"
    elif np.sign(vel) != np.sign(stroke.velocity_mps):
        valid, note = False, "moved against the command"
    return Point(stroke.index, stroke.series, w, load, stroke.velocity_mps, vel, f,
                 float(u.mean()), float(u.std(ddof=1)) if u.size > 1 else 0.0, acc,
                 float(t[0]), float(t[-1]), int(u.size), valid, note)


def extract_points(rec: Recording, plan: Plan) -> list[Point]:
    """One point per stroke of the plan (strokes missing from the recording are skipped)."""
    out = []
    stroke_col = rec.col("stroke")
    weight_col = rec.col("weight")
    for s in plan.strokes:
        sel = stroke_col == s.index
        if not sel.any():
            continue
        rows = rec.data[sel]
        w = float(weight_col[sel][0])
        out.append(stroke_point(rows, s, plan.protocol, w if math.isfinite(w) else None))
    return out


# ---------------------------------------------------------------------------------------------
# The fit.


@dataclass
class FitResult:
    coulomb_offset_n: float
    coulomb_load_slope: float
    viscous_ns_per_m: float
    stderr: dict[str, float]
    ci: dict[str, tuple[float, float]]
    confidence: float
    covariance: NDArray[np.float64]
    residual_rms_n: float
    residual_std_n: float            # s: sqrt(weighted RSS / (n - 3))
    n_points: int
    dof: int
    load_range_n: tuple[float, float]
    velocity_range_mps: tuple[float, float]
    bound_sigma: float
    bounds: dict[str, float]
    slope_margin: float
    viscous_margin: float
    #: the load range (N) over which the moving bounds hold the fit's band
    bound_loads_n: tuple[float, float] = (math.nan, math.nan)
    #: per identified load (N): the mean Coulomb residual sgn(v) (F_f - model) of its points (N)
    lack_of_fit: dict[float, float] = field(default_factory=dict)
    points: list[Point] = field(default_factory=list)
    low_speed: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def model(self, v: NDArray[np.float64] | float, load_n: NDArray[np.float64] | float
              ) -> NDArray[np.float64]:
        v = np.asarray(v, dtype=float)
        return np.sign(v) * (self.coulomb_offset_n + self.coulomb_load_slope
                             * np.asarray(load_n, dtype=float)) + self.viscous_ns_per_m * v

    def coulomb(self, load_n: NDArray[np.float64] | float) -> NDArray[np.float64]:
        return self.coulomb_offset_n + self.coulomb_load_slope * np.asarray(load_n, dtype=float)

    def coulomb_band(self, load_n: NDArray[np.float64] | float, k: float | None = None
                     ) -> NDArray[np.float64]:
        """Half-width of the k-sigma confidence band of the Coulomb level a + b F_L at
        ``load_n`` (the parameter uncertainty, covariance of a and b included)."""
        k = self.bound_sigma if k is None else k
        F = np.asarray(load_n, dtype=float)
        c = self.covariance
        var = c[0, 0] + 2.0 * F * c[0, 1] + F * F * c[1, 1]
        return k * np.sqrt(np.maximum(var, 0.0))

    def friction_yaml(self) -> dict[str, Any]:
        """The mapping of friction.yaml: the keys of cylinder.friction, fit statistics under
        ``fit``."""
        return {
            "coulomb_offset_n": _r(self.coulomb_offset_n),
            "coulomb_load_slope": _r(self.coulomb_load_slope),
            "viscous_ns_per_m": _r(self.viscous_ns_per_m),
            "bounds": {k: _r(v) for k, v in self.bounds.items()},
            "fit": self.statistics(),
        }

    def statistics(self) -> dict[str, Any]:
        names = ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m")
        return {
            "model": "F_f = sgn(v) (coulomb_offset_n + coulomb_load_slope F_L) "
                     "+ viscous_ns_per_m v",
            "method": "weighted least squares, weight of a point = window length / Fc_hat(F_L)^2 "
                      "(two passes)",
            "points": self.n_points,
            "dof": self.dof,
            "confidence": self.confidence,
            "stderr": {k: _r(self.stderr[k]) for k in names},
            "ci": {k: [_r(self.ci[k][0]), _r(self.ci[k][1])] for k in names},
            "correlation_offset_slope": _r(float(self.covariance[0, 1] / math.sqrt(
                self.covariance[0, 0] * self.covariance[1, 1]))),
            "residual_rms_n": _r(self.residual_rms_n),
            "residual_std_n": _r(self.residual_std_n),
            "load_range_n": [_r(self.load_range_n[0]), _r(self.load_range_n[1])],
            "velocity_range_mps": [_r(self.velocity_range_mps[0]),
                                   _r(self.velocity_range_mps[1])],
            "bounds_rule": (f"coulomb slope b +- max over the loads F_L in bound_loads_n of "
                            f"(h(F_L) + |lack of fit at F_L|) / F_L, h = {self.bound_sigma:g} "
                            f"sigma of a + b F_L; viscous Fv +- ({self.bound_sigma:g} se_Fv + "
                            f"|lack of fit at the fastest speed| / v_max)"),
            "bound_loads_n": [_r(self.bound_loads_n[0]), _r(self.bound_loads_n[1])],
            "lack_of_fit_n": {f"{k:g}": _r(v) for k, v in self.lack_of_fit.items()},
            "bound_sigma": self.bound_sigma,
            "slope_margin": _r(self.slope_margin),
            "viscous_margin_ns_per_m": _r(self.viscous_margin),
            "low_speed": [{k: (_r(v) if isinstance(v, float) else v) for k, v in d.items()}
                          for d in self.low_speed],
            "warnings": list(self.warnings),
        }


def _r(x: float, sig: int = 6) -> float:
    x = float(x)
    if x == 0.0 or not math.isfinite(x):
        return x
    return float(f"{x:.{sig}g}")


def fit_friction(points: Sequence[Point], p: Protocol) -> FitResult:
    """Weighted least squares of model (2) with F_c = a + b F_L over the valid points with
    |v| >= ``fit.min_velocity_mps``; confidence intervals from Student's t; the moving bounds
    from the k-sigma prediction band (``fit.bound_sigma``)."""
    from scipy import stats

    pts = [q for q in points if q.valid and abs(q.velocity_mps) >= p.fit.min_velocity_mps]
    if len(pts) < 4:
        raise IdentificationError(
            f"only {len(pts)} valid points at |v| >= {p.fit.min_velocity_mps:g} m/s "
            f"(identify.fit.min_velocity_mps); at least 4 are needed for 3 parameters")
    v = np.array([q.velocity_mps for q in pts])
    F = np.array([q.load_n for q in pts])
    y = np.array([q.friction_n for q in pts])
    w = np.array([q.duration_s for q in pts])
    w = w / w.mean()
    s = np.sign(v)
    X = np.column_stack([s, s * F, v])
    if np.unique(np.round(F, 9)).size < 2:
        raise IdentificationError("all fitted points carry the same load: the load slope cannot "
                                  "be identified (identify.weights_kg needs two weights or more)")
    if np.unique(np.round(np.abs(v), 9)).size < 2:
        raise IdentificationError("all fitted points run at one speed: Coulomb and viscous "
                                  "friction cannot be separated")
    # Two passes (feasible generalised least squares): a window's mean carries the Coulomb
    # level's slow variation with a variance ~ Fc(F_L)^2 / T (multiplicative, averaged over the
    # window length T), so the second pass weights each point by T / Fc_hat(F_L)^2.
    for _pass in range(2):
        sw = np.sqrt(w)
        Xw, yw = X * sw[:, None], y * sw
        theta, _, rank, _ = np.linalg.lstsq(Xw, yw, rcond=None)
        if rank < 3:
            raise IdentificationError("the fit is singular (rank < 3): vary loads and speeds")
        fc_hat = np.maximum(theta[0] + theta[1] * F, 1e-6 * max(1.0, float(np.abs(y).max())))
        w = np.array([q.duration_s for q in pts]) / fc_hat ** 2
        w = w / w.mean()
    w_fit = sw ** 2
    r = y - X @ theta
    n, k = len(y), 3
    dof = n - k
    w = w_fit
    s2 = float(np.sum(w * r * r) / dof) if dof > 0 else math.nan
    xtx_inv = np.linalg.inv(Xw.T @ Xw)
    cov = s2 * xtx_inv
    se = np.sqrt(np.diag(cov))
    tq = float(stats.t.ppf(0.5 + p.fit.confidence / 2.0, dof)) if dof > 0 else math.inf
    names = ("coulomb_offset_n", "coulomb_load_slope", "viscous_ns_per_m")
    a, b, fv = (float(x) for x in theta)
    res = FitResult(
        coulomb_offset_n=a, coulomb_load_slope=b, viscous_ns_per_m=fv,
        stderr={nm: float(e) for nm, e in zip(names, se)},
        ci={nm: (float(th - tq * e), float(th + tq * e)) for nm, th, e in zip(names, theta, se)},
        confidence=p.fit.confidence, covariance=cov,
        residual_rms_n=float(np.sqrt(np.mean(r * r))), residual_std_n=math.sqrt(s2),
        n_points=n, dof=dof, load_range_n=(float(F.min()), float(F.max())),
        velocity_range_mps=(float(np.abs(v).min()), float(np.abs(v).max())),
        bound_sigma=p.fit.bound_sigma, bounds={}, slope_margin=math.nan,
        viscous_margin=math.nan)
    # Moving bounds. The estimator bounds the Coulomb level by [a + b_lo F_L, a + b_hi F_L]
    # (the paper's structure: a fixed offset, a band that opens with the load). The band must
    # hold the true level a + b F_L at every identified load: the fitted level there is off by
    # at most h(F) (k sigma of the parameters, their covariance included) plus the lack of fit
    # (the mean Coulomb residual of that load's points: what the linear law misses), so
    # |b_lim - b| F >= h(F) + |lof(F)|, i.e. margin = max over the loads of that over F.
    loads = np.unique(np.round(F, 9))
    if not (loads > 0).any():
        raise IdentificationError("every fitted load is zero: no moving bounds can be derived")
    sres = s * r
    lof = {float(f): float(np.mean(sres[np.isclose(F, f)])) for f in loads}
    res.lack_of_fit = lof
    pos = loads[loads > 0]
    # The loads the band must hold: the identified ones and, when configured, down to the load
    # the controllers' estimator uses it at (the platform's static leg load, below the lightest
    # weight): there the fixed offset's uncertainty is spread over a smaller F, so the margin
    # grows. Below the lightest identified load the lack of fit is that load's (held flat).
    f_lo = float(pos.min())
    if math.isfinite(p.fit.bound_min_load_n) and 0.0 < p.fit.bound_min_load_n < f_lo:
        f_lo = float(p.fit.bound_min_load_n)
    grid = np.unique(np.concatenate([pos, np.linspace(f_lo, pos.max(), 64)]))
    lof_grid = np.interp(grid, pos, [abs(lof[float(f)]) for f in pos])
    margin = float(np.max((res.coulomb_band(grid) + lof_grid) / grid))
    speeds = np.abs(v)
    v_max = float(speeds.max())
    fast = np.isclose(speeds, v_max, rtol=0.02)
    lof_v = abs(float(np.mean(r[fast] * s[fast]))) if fast.any() else 0.0
    vmargin = p.fit.bound_sigma * res.stderr["viscous_ns_per_m"] + lof_v / v_max
    res.slope_margin = margin
    res.viscous_margin = vmargin
    res.bound_loads_n = (f_lo, float(pos.max()))
    res.bounds = {
        "coulomb_slope_lo": max(0.0, b - margin),
        "coulomb_slope_hi": max(0.0, b + margin),
        "viscous_lo_ns_per_m": max(0.0, fv - vmargin),
        "viscous_hi_ns_per_m": max(0.0, fv + vmargin),
    }
    if b < 0:
        res.warnings.append(f"negative load slope {b:.4g}: the Coulomb friction falls with the "
                            f"load (check the weights and identify.moving_mass_kg)")
    used = {q.stroke for q in pts}
    res.points = [_with_used(q, q.stroke in used) for q in points]
    res.low_speed = low_speed_deviation(res.points, res, p)
    _bias_check(res, p)
    return res


def _with_used(q: Point, used: bool) -> Point:
    from dataclasses import replace

    return replace(q, used=used)


def low_speed_deviation(points: Sequence[Point], fit: FitResult, p: Protocol
                        ) -> list[dict[str, Any]]:
    """Per speed (and direction) of the valid points: the mean measured friction against the
    fitted model, as a fraction of the fitted Coulomb level (the approximation error d_f of
    eq. 3). Large at the slow, excluded speeds when the cylinder has a Stribeck-like rise."""
    out = []
    groups: dict[tuple[float, int], list[Point]] = {}
    for q in points:
        if q.valid:
            groups.setdefault((round(abs(q.v_cmd_mps), 9), int(np.sign(q.v_cmd_mps))),
                              []).append(q)
    for (speed, sign), qs in sorted(groups.items()):
        rel = [float((q.friction_n - fit.model(q.velocity_mps, q.load_n)) * sign
                     / fit.coulomb(q.load_n)) for q in qs]
        out.append({"speed_mps": speed, "direction": sign, "points": len(qs),
                    "fitted": bool(qs[0].used),
                    "excess_over_model": float(np.mean(rel)),
                    "excess_std": float(np.std(rel, ddof=1)) if len(rel) > 1 else 0.0})
    return out


def _bias_check(fit: FitResult, p: Protocol) -> None:
    """Warn if the slowest fitted speed sits systematically above the model: a sign that the
    low-speed rise reaches into the fitted range (raise fit.min_velocity_mps)."""
    fitted = [d for d in fit.low_speed if d["fitted"]]
    if not fitted:
        return
    slowest = min(d["speed_mps"] for d in fitted)
    rows = [d for d in fitted if d["speed_mps"] == slowest]
    n = sum(d["points"] for d in rows)
    mean = sum(d["excess_over_model"] * d["points"] for d in rows) / n
    fc_mid = float(fit.coulomb(np.mean(fit.load_range_n)))
    se = fit.residual_rms_n / fc_mid / math.sqrt(n)
    if mean > 3.0 * se and mean > 0.01:
        fit.warnings.append(
            f"the slowest fitted speed {slowest:g} m/s lies {mean * 100:.1f} % above the model "
            f"({mean / se:.1f} standard errors): the low-speed rise may bias the fit; raise "
            f"identify.fit.min_velocity_mps")


def true_curve_inside(fit: FitResult, offset: float, slope: float,
                      loads: NDArray[np.float64] | Sequence[float]) -> bool:
    """Whether the curve ``offset + slope F_L`` lies inside the moving bounds at every load."""
    F = np.asarray(loads, dtype=float)
    lo = fit.coulomb_offset_n + fit.bounds["coulomb_slope_lo"] * F
    hi = fit.coulomb_offset_n + fit.bounds["coulomb_slope_hi"] * F
    true = offset + slope * F
    return bool(np.all((lo <= true) & (true <= hi)))
