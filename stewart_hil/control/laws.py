"""The three control laws: RJTSC (paper eqs. 25-27), RJSC (Kim 2000 style) and PIDJSC.

Pure classes: no CAN, no clock, no files. One cycle is ``update(k, y) -> u``: k the row of the
precomputed :class:`~stewart_hil.trajectory.Table` (the cycle index since the table started), y
the six measured leg lengths (m); u the six leg forces (N), saturated at the cylinder's limits and
always finite. Problems never raise inside ``update``: they set bits of ``status`` (see STATUS_*),
and a non-finite input or result latches a fault whose output is zero force until ``reset``.

Per-cycle internals for recording are in preallocated arrays (``record()`` gives views; copy them
if you keep them): e, e_dot, y_dot_hat, u1, u2, u, Fc_hat, Fv_hat, F_L_hat, rho, eps_eff.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from stewart_hil.control.filters import VelocityFilter
from stewart_hil.control.friction import FrictionEstimator, FrictionLaw, sign_band
from stewart_hil.control.stability import gain_limit
from stewart_hil.control.settings import (
    ControlContext,
    PIDSettings,
    RobustSettings,
    context_from_config,
)

if TYPE_CHECKING:
    from stewart_hil.config.loader import Config
    from stewart_hil.model import Model
    from stewart_hil.trajectory.table import Table

F64 = NDArray[np.float64]

STATUS_OK = 0
STATUS_SATURATED = 1        # at least one leg force hit the limit this cycle
STATUS_TABLE_CLAMPED = 2    # k outside the table: the nearest row was used (hold)
STATUS_FAULT = 4            # non-finite measurement or result: zero force, latched until reset
STATUS_NO_TABLE = 8         # update before reset(table): zero force

RECORD_FIELDS = ("e", "e_dot", "y_dot_hat", "u1", "u2", "u", "Fc_hat", "Fv_hat", "F_L_hat",
                 "rho", "eps_eff")

# -- the compiled cycle (stewart_hil/control/_lawc.c) ------------------------------------------
# Every per-leg array of a law (state, scratch and gains) is a row of one (len(_ROWS), 6) array
# and every scalar a slot of one vector, so that the C form and the numpy form work on the same
# storage; the names and their order are the C file's enums.
_ROWS = ("p", "v", "r", "e", "e_dot", "sgn", "uf", "s", "u1", "u2", "u", "a", "b", "c", "fc",
         "fv", "fc_lo_t", "fc_hi_t", "w", "w2", "F_L_hat", "u_prev", "uf_prev", "ydd_prev", "d",
         "integral", "sat", "abs", "kp", "kv", "ki", "s1", "ma", "gamma1", "gamma2", "fc_lo_max",
         "fc_hi_max", "fv_lo", "fv_hi", "slope_lo", "slope_hi", "offset", "i_max", "a2")
_ROW = {name: i for i, name in enumerate(_ROWS)}
_SLOTS = ("T", "alpha", "beta_T", "fa", "inv_T", "inv_band", "u_max", "inv_adapt", "pull", "rho0",
          "rho_e", "inv_robust", "eps", "inv_d_cap", "lp", "min_speed", "rho", "eps_eff",
          "have_prev", "est_T")
_SLOT = {name: i for i, name in enumerate(_SLOTS)}
_F_RJTSC, _F_RJSC, _F_PID = 0, 1, 2
_F_DIFFERENCE, _F_DESIRED, _F_NOMINAL, _F_ROBUST = 4, 8, 16, 32
_F_LOAD_MODEL, _F_LOAD_APPLIED, _F_MOVING, _F_BAND = 64, 128, 256, 512


def _native_kernel() -> Any:
    """The compiled module, or None (not built, or STEWART_HIL_NATIVE=0)."""
    import os

    if os.environ.get("STEWART_HIL_NATIVE", "1") == "0":
        return None
    try:
        from stewart_hil.control import _lawc
    except ImportError:
        return None
    if _lawc.layout() != (len(_ROWS), len(_SLOTS)):   # a stale build of an older layout
        return None
    return _lawc


class Controller:
    """Common state: context, table, velocity filter, friction estimator, output buffers."""

    name = "controller"

    def __init__(self, ctx: ControlContext, estimator: FrictionEstimator) -> None:
        self.ctx = ctx
        self.T = ctx.period_s
        self.est = estimator
        self.filter = VelocityFilter(ctx.filter_kind, ctx.filter_bandwidth_hz, ctx.period_s)
        self.table: Table | None = None
        self.status = STATUS_NO_TABLE
        self.u_max = ctx.force_limit_n
        self.band = ctx.sign_band_mps
        self.use_desired_velocity = ctx.friction_velocity == "desired"
        self.inv_adapt = 1.0 / ctx.adaptation_length_m
        n = 6
        self.e = np.zeros(n)
        self.e_dot = np.zeros(n)
        self.y_dot_hat = self.filter.v
        self.u1 = np.zeros(n)
        self.u2 = np.zeros(n)
        self.u = np.zeros(n)
        self.uf = np.zeros(n)
        self.sgn = np.zeros(n)
        self.s = np.zeros(n)
        self.F_L_hat = ctx.initial_load_n.copy()
        self.rho = np.zeros(())
        self.eps_eff = np.zeros(())
        self._a = np.zeros(n)
        self._b = np.zeros(n)
        self._abs = np.zeros(n)
        self._zero = np.zeros(n)

    # -- lifecycle ----------------------------------------------------------------------------
    def reset(self, table: "Table | None" = None, y0: ArrayLike | None = None) -> None:
        """Bind ``table`` (if given) and restart every state from the fair start: the friction
        estimates at the nominal law at the nominal static load, the velocity filter at y0
        (default: the table's first desired leg lengths) with zero velocity, integrators zero."""
        if table is not None:
            self.table = table
            self._tab_native = _table_native(table)
        self.status = STATUS_OK if self.table is not None else STATUS_NO_TABLE
        if y0 is None:
            y0 = self.table.y_d[0] if self.table is not None else self.ctx.home_legs_m
        self.filter.reset(np.asarray(y0, dtype=float))
        self.est.reset(self.ctx.initial_fc_n, self.ctx.initial_fv_nspm)
        self.F_L_hat[:] = self.ctx.initial_load_n
        for a in (self.e, self.e_dot, self.u1, self.u2, self.u, self.uf, self.s):
            a[:] = 0.0
        self._reset_law()

    def bind(self, table: "Table") -> None:
        """Switch to another table (e.g. from the move-to-start to the motion) keeping every
        estimate, filter and integrator state; row 0 of the new table follows."""
        self.table = table
        self._tab_native = _table_native(table)
        if self.status & STATUS_NO_TABLE:
            self.status = STATUS_OK

    def _reset_law(self) -> None:
        pass

    def record(self) -> dict[str, F64]:
        return {"e": self.e, "e_dot": self.e_dot, "y_dot_hat": self.filter.v, "u1": self.u1,
                "u2": self.u2, "u": self.u, "Fc_hat": self.est.fc, "Fv_hat": self.est.fv,
                "F_L_hat": self.F_L_hat, "rho": self.rho, "eps_eff": self.eps_eff}

    @property
    def fault(self) -> bool:
        return bool(self.status & STATUS_FAULT)

    # -- the cycle ----------------------------------------------------------------------------
    def update(self, k: int, y: ArrayLike) -> F64:
        """Leg forces (N, shape (6,), a new array) for cycle k and measured leg lengths y (m)."""
        tab = self.table
        if tab is None:
            self.status = STATUS_NO_TABLE
            return self._zero.copy()
        if self.status & STATUS_FAULT:
            return self._zero.copy()
        st = 0
        n = tab.t.shape[0]
        if k < 0 or k >= n:
            k = 0 if k < 0 else n - 1
            st |= STATUS_TABLE_CLAMPED
        y = np.asarray(y, dtype=float)
        kern = self._kern
        if kern is not None and self._tab_native and y.shape == (6,):
            return self._update_native(kern, k, tab, y, st)
        if y.shape != (6,) or not math.isfinite(y.dot(y)):
            self.status = st | STATUS_FAULT
            self.u[:] = 0.0
            return self._zero.copy()
        v = self.filter.update(y)
        np.subtract(y, tab.y_d[k], out=self.e)
        np.subtract(v, tab.y_d_dot[k], out=self.e_dot)
        vf = tab.y_d_dot[k] if self.use_desired_velocity else v
        sign_band(vf, self.band, self.sgn)
        np.multiply(self.sgn, self.est.fc, out=self.uf)
        np.multiply(vf, self.est.fv, out=self._a)
        self.uf += self._a
        self._law(k, tab, vf)
        u = self.u
        np.add(self.u1, self.u2, out=u)
        if not math.isfinite(u.dot(u)):
            self.status = st | STATUS_FAULT
            u[:] = 0.0
            return self._zero.copy()
        umax = self.u_max
        if float(np.abs(u, out=self._abs).max()) > umax:
            np.minimum(np.maximum(u, -umax, out=u), umax, out=u)
            st |= STATUS_SATURATED
        self._after(k, tab, vf)
        self.status = st
        return u.copy()

    def _update_native(self, kern: Any, k: int, tab: "Table", y: F64, st: int) -> F64:
        """The cycle of :meth:`update` in C (_lawc.c): the same operations on the same arrays."""
        if not y.flags.c_contiguous:
            y = np.ascontiguousarray(y)
        W, P, flags = self._W, self._P, self._flags
        ydot, yddot = tab.y_d_dot[k], tab.y_d_ddot[k]
        if kern.front(W, P, flags, y, tab.y_d[k], ydot, yddot):
            self.status = st | STATUS_FAULT
            self.u[:] = 0.0
            return self._zero.copy()
        if self._dots:               # RJTSC's nominal dynamics: numpy's (BLAS) products
            np.dot(tab.M0[k], self._a, out=self.u1)
            np.dot(tab.C0[k], self._a2, out=self._b)
        r = kern.back(W, P, flags, ydot, yddot, tab.G0[k], tab.F_L[k])
        self.status = st | r
        if r & STATUS_FAULT:
            return self._zero.copy()
        return self.u.copy()

    def _native_init(self, law: int) -> None:
        """Move every per-leg array and scalar of the law into the rows of ``_W`` and the slots
        of ``_P`` (the attributes become views: the numpy form runs on the same storage) and
        take the compiled cycle where it is built. Called at the end of each law's __init__."""
        W = np.zeros((len(_ROWS), 6))
        P = np.zeros(len(_SLOTS))
        binds: list[tuple[str, str, int]] = []
        owner = {id(self): "", id(self.filter): "filter", id(self.est): "est"}

        def bind(obj: Any, attr: str, row: str) -> None:
            W[_ROW[row]] = getattr(obj, attr)
            setattr(obj, attr, W[_ROW[row]])
            binds.append((owner[id(obj)], attr, _ROW[row]))

        f, est = self.filter, self.est
        for attr, row in (("p", "p"), ("v", "v"), ("_r", "r")):
            bind(f, attr, row)
        self.y_dot_hat = f.v
        for attr in ("e", "e_dot", "sgn", "uf", "s", "u1", "u2", "u", "F_L_hat"):
            bind(self, attr, attr)
        for attr, row in (("_a", "a"), ("_b", "b"), ("_abs", "abs")):
            bind(self, attr, row)
        for attr in ("fc", "fv", "fc_lo_t", "fc_hi_t", "gamma1", "gamma2", "fc_lo_max",
                     "fc_hi_max", "fv_lo", "fv_hi"):
            bind(est, attr, attr)
        bind(est, "_w", "w")
        bind(est, "_w2", "w2")
        law_ = est.law
        W[_ROW["slope_lo"]] = law_.slope_lo
        W[_ROW["slope_hi"]] = law_.slope_hi
        W[_ROW["offset"]] = law_.coulomb_offset_n
        self._a2 = W[_ROW["a2"]]
        if f.period != self.T or est.period != self.T:
            raise ValueError("the filter's, the estimator's and the law's periods differ")
        P[_SLOT["T"]] = self.T
        P[_SLOT["alpha"]] = f.alpha
        P[_SLOT["beta_T"]] = f.beta / f.period
        P[_SLOT["fa"]] = f.a
        P[_SLOT["inv_T"]] = 1.0 / f.period
        P[_SLOT["inv_band"]] = 1.0 / self.band if self.band > 0.0 else 0.0
        P[_SLOT["u_max"]] = self.u_max
        P[_SLOT["inv_adapt"]] = self.inv_adapt
        P[_SLOT["pull"]] = est._pull
        P[_SLOT["est_T"]] = est.period
        P[_SLOT["rho"]] = self.rho
        P[_SLOT["eps_eff"]] = self.eps_eff
        self.rho = P[_SLOT["rho"]:_SLOT["rho"] + 1].reshape(())
        self.eps_eff = P[_SLOT["eps_eff"]:_SLOT["eps_eff"] + 1].reshape(())
        flags = law
        if f.kind == "difference":
            flags |= _F_DIFFERENCE
        if self.use_desired_velocity:
            flags |= _F_DESIRED
        if self.band > 0.0:
            flags |= _F_BAND
        if est.moving:
            flags |= _F_MOVING
        self._W, self._P = W, P
        self._flags = flags | self._native_layout(W, P, bind)
        self._binds = tuple(binds)
        self._dots = bool(self._flags & _F_NOMINAL) and law == _F_RJTSC
        self._kern = _native_kernel()
        self._tab_native = True

    def __getstate__(self) -> dict[str, Any]:
        # copy and pickle: the module is not copied (taken again on the way in), and the views
        # are made again of the copied storage (a copied view would be an array of its own)
        state = dict(self.__dict__)
        state["_kern"] = state["_kern"] is not None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        native = state.pop("_kern")
        self.__dict__.update(state)
        W, P = self._W, self._P
        for path, attr, row in self._binds:
            obj = getattr(self, path) if path else self
            W[row] = getattr(obj, attr)
            setattr(obj, attr, W[row])
        self.y_dot_hat = self.filter.v
        self._a2 = W[_ROW["a2"]]
        for name in ("rho", "eps_eff"):
            i = _SLOT[name]
            P[i] = getattr(self, name)
            setattr(self, name, P[i:i + 1].reshape(()))
        self._kern = _native_kernel() if native else None

    def _native_layout(self, W: F64, P: F64, bind: Any) -> int:
        """The law's own rows and slots (see :meth:`_native_init`); returns its flags."""
        raise NotImplementedError

    @property
    def native(self) -> bool:
        """Whether :meth:`update` runs compiled (stewart_hil/control/_lawc.c)."""
        return self._kern is not None

    def use_native(self, on: bool) -> None:
        """Run :meth:`update` compiled (``on``, where built; ImportError if not) or in numpy."""
        kern = _native_kernel() if on else None
        if on and kern is None:
            raise ImportError("stewart_hil.control._lawc (the compiled control laws) is not "
                              "built in this install (or STEWART_HIL_NATIVE=0)")
        self._kern = kern

    def _law(self, k: int, tab: "Table", vf: F64) -> None:
        raise NotImplementedError

    def _after(self, k: int, tab: "Table", vf: F64) -> None:
        """Adaptation after the command is known (the estimates used in u are this cycle's)."""
        np.multiply(self.s, self.inv_adapt, out=self._b)
        self.est.step(self._b, self.sgn, vf, self._load(k, tab))

    def _load(self, k: int, tab: "Table") -> F64 | None:
        return None

    # -- reporting ----------------------------------------------------------------------------
    def describe(self) -> dict[str, Any]:
        """Every setting as used (for compare.json / run.json)."""
        return {"name": self.name, **self.ctx.describe()}


def _table_native(tab: "Table") -> bool:
    """Whether the compiled cycle can read ``tab``'s rows in place (C-ordered float64)."""
    return all(a.dtype == np.float64 and a.flags.c_contiguous
               for a in (tab.y_d, tab.y_d_dot, tab.y_d_ddot, tab.M0, tab.C0, tab.G0, tab.F_L))


class UnstableLoop(ValueError):
    """The law's gains cannot be stable at the configured period (make_controller turns it into
    a ConfigError naming run.period_s)."""


class _Robust(Controller):
    """The robust term u2 of eq. (27) with rho_1 = rho0 + rho_e ||e|| and the boundary layer
    eps_eff = max(eps_1, rho_1^2 / (fraction x D_limit)) (see control/stability.py)."""

    def __init__(self, ctx: ControlContext, st: RobustSettings, estimator: FrictionEstimator
                 ) -> None:
        super().__init__(ctx, estimator)
        self.st = st
        self.kp = st.kp_si.copy()
        self.kv = st.kv_si.copy()
        self.s1 = st.s1.copy()
        self.eps = st.eps1
        self.inv_robust = 1.0 / ctx.robust_length_m
        self._c = np.zeros(6)
        # the sampled-loop limit of the layer gain rho^2 / eps (in robust units)
        legs = {(float(a), float(b), float(c)) for a, b, c in zip(self.s1, self.kp, self.kv)}
        self.d_limit_si = min(gain_limit(ctx.mode_mass_kg, ctx.period_s, ctx.filter_kind,
                                         ctx.filter_bandwidth_hz, s1, kp, kv, ctx.delay_cycles)
                              for s1, kp, kv in sorted(legs))
        if self.d_limit_si <= 0.0:
            raise UnstableLoop(
                f"{ctx.period_s * 1e3:g} ms: the sampled loop of the {type(self).__name__} gains "
                f"(Kp, Kv, S1) with the one-period actuation delay is unstable even without the "
                f"robust term; use a shorter period or lower gains")
        f = st.layer_gain_fraction
        # rho^2 / eps_eff <= f D_limit (SI); eps in N x robust unit / s: D_si = rho^2/(eps u_r)
        self.inv_d_cap = 1.0 / (f * self.d_limit_si * ctx.robust_length_m) if f > 0 else 0.0
        self.eps_eff = np.full((), self.eps)

    def _native_layout(self, W: F64, P: F64, bind: Any) -> int:
        bind(self, "_c", "c")
        for attr in ("kp", "kv", "s1"):
            bind(self, attr, attr)
        P[_SLOT["rho0"]] = self.st.rho0_n
        P[_SLOT["rho_e"]] = self.st.rho_e_n_per_m
        P[_SLOT["inv_robust"]] = self.inv_robust
        P[_SLOT["eps"]] = self.eps
        P[_SLOT["inv_d_cap"]] = self.inv_d_cap
        return 0

    def _robust(self) -> None:
        """u2 from s (already in self.s, SI) into self.u2; rho into self.rho."""
        e = self.e
        rho = self.st.rho0_n + self.st.rho_e_n_per_m * math.sqrt(float(np.dot(e, e)))
        self.rho[()] = rho
        sr = self._c
        np.multiply(self.s, self.inv_robust, out=sr)
        ns = math.sqrt(float(np.dot(sr, sr)))
        eps = max(self.eps, rho * rho * self.inv_d_cap)
        self.eps_eff[()] = eps
        if rho * ns >= eps:
            np.multiply(sr, -rho / ns, out=self.u2)
        else:
            np.multiply(sr, -rho * rho / eps, out=self.u2)

    def practical_stability_radius(self) -> tuple[float, float]:
        """(R_z, eta_1) of eq. (36) in SI: eta_1 = lambda_min(S1 Kp, Kv) (diagonal gains),
        R_z = sqrt(eps / (4 eta_1)) with eps the boundary layer at rho_1 = rho0 (eps_1, or the
        widened eps_eff when rho0^2 / eps_1 exceeds the sampled-loop cap) in SI (N m/s);
        z = [e (m), e_dot (m/s)]."""
        eta = float(min(np.min(self.s1 * self.kp), np.min(self.kv)))
        eps0 = max(self.eps, self.st.rho0_n ** 2 * self.inv_d_cap)
        eps_si = eps0 * self.ctx.robust_length_m
        return math.sqrt(eps_si / (4.0 * eta)), eta

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.update(self.st.describe())
        rz, eta = self.practical_stability_radius()
        d["R_z_si"] = rz
        d["eta1_si"] = eta
        d["layer_gain_limit_ns_per_m"] = self.d_limit_si
        d["layer_gain_ns_per_m_at_rho0"] = self.st.rho0_n ** 2 / max(
            self.eps, self.st.rho0_n ** 2 * self.inv_d_cap) / self.ctx.robust_length_m
        return d


class RJTSC(_Robust):
    """Robust joint-task space control with the fast friction estimator (eqs. 10-14, 19-27).

    u1 = M0 (y_ddot_d - S1 e_dot) + C0 (y_dot_d - S1 e) + G0 + sgn(v) Fc_hat + V Fv_hat
         - Kp e - Kv e_dot                                               (eq. 26)
    u2 = -w1 / ||w1|| rho_1  if ||w1|| >= eps_1,  -w1 rho_1 / eps_1 otherwise,  w1 = s rho_1
    with s = e_dot + S1 e, M0, C0, G0 from the table row (the nominal model on the desired
    motion), v the desired or measured leg velocity (setting). The Coulomb set of the fast
    estimator follows the load estimate F_L_hat: ``applied`` F_L = u - u_f_hat - m_a y_ddot_d of
    the previous command (eq. 1), low-passed and held while |y_dot_d| is small, or ``model``:
    eq. (19) on the nominal model along the desired motion (the table's F_L).
    """

    name = "RJTSC"

    def __init__(self, ctx: ControlContext, st: RobustSettings) -> None:
        fast = st.estimator == "fast"
        est = FrictionEstimator(ctx.friction, ctx.gamma1, ctx.gamma2, ctx.load_range_n,
                                ctx.period_s, moving=fast,
                                pull_rate_per_s=st.pull_rate_per_s if fast else 0.0)
        super().__init__(ctx, st, est)
        self.ma = ctx.actuator_mass_kg.copy()
        self.nominal = st.nominal_dynamics
        self.robust_on = st.robust_term
        self._lp = 1.0 - math.exp(-ctx.period_s / st.load_filter_s)
        self._u_prev = np.zeros(6)
        self._uf_prev = np.zeros(6)
        self._ydd_prev = np.zeros(6)
        self._d = np.zeros(6)
        self._native_init(_F_RJTSC)

    def _native_layout(self, W: F64, P: F64, bind: Any) -> int:
        super()._native_layout(W, P, bind)
        bind(self, "ma", "ma")
        for attr, row in (("_u_prev", "u_prev"), ("_uf_prev", "uf_prev"),
                          ("_ydd_prev", "ydd_prev"), ("_d", "d")):
            bind(self, attr, row)
        P[_SLOT["lp"]] = self._lp
        P[_SLOT["min_speed"]] = self.st.load_min_speed_mps
        flags = _F_NOMINAL if self.nominal else 0
        if self.robust_on:
            flags |= _F_ROBUST
        flags |= _F_LOAD_APPLIED if self.st.load_estimate == "applied" else _F_LOAD_MODEL
        return flags

    @property
    def _have_prev(self) -> bool:
        """Whether the last command is known (the applied load estimate's first cycle)."""
        return bool(self._P[_SLOT["have_prev"]])

    @_have_prev.setter
    def _have_prev(self, value: bool) -> None:
        self._P[_SLOT["have_prev"]] = 1.0 if value else 0.0

    @staticmethod
    def from_config(cfg: "Config", model: "Model | None" = None) -> "RJTSC":
        ctx = context_from_config(cfg, model, "rjtsc")
        return RJTSC(ctx, RobustSettings.from_config(cfg, "rjtsc", ctx))

    def _reset_law(self) -> None:
        self._have_prev = False
        self._u_prev[:] = 0.0

    def _law(self, k: int, tab: "Table", vf: F64) -> None:
        e, ed, s1, a, b = self.e, self.e_dot, self.s1, self._a, self._b
        # s = e_dot + S1 e
        np.multiply(s1, e, out=self.s)
        self.s += ed
        if self.nominal:
            # M0 (y_ddot_d - S1 e_dot)
            np.multiply(s1, ed, out=a)
            np.subtract(tab.y_d_ddot[k], a, out=a)
            np.dot(tab.M0[k], a, out=self.u1)
            # C0 (y_dot_d - S1 e)
            np.multiply(s1, e, out=a)
            np.subtract(tab.y_d_dot[k], a, out=a)
            np.dot(tab.C0[k], a, out=b)
            self.u1 += b
            self.u1 += tab.G0[k]
        else:                        # ablation: no nominal dynamics in u1
            self.u1[:] = 0.0
        self.u1 += self.uf
        np.multiply(self.kp, e, out=a)
        self.u1 -= a
        np.multiply(self.kv, ed, out=a)
        self.u1 -= a
        if self.robust_on:
            self._robust()
        else:                        # ablation: no robust term
            self.u2[:] = 0.0
            self.rho[()] = 0.0

    def _load(self, k: int, tab: "Table") -> F64:
        if self.st.load_estimate == "model":
            self.F_L_hat[:] = tab.F_L[k]
        return self.F_L_hat

    def _after(self, k: int, tab: "Table", vf: F64) -> None:
        if self.st.load_estimate == "applied":
            if self._have_prev:
                # raw F_L = u_prev - u_f_prev - m_a y_ddot_d_prev (the load on the nut, eq. 1)
                d = self._d
                np.subtract(self._u_prev, self._uf_prev, out=d)
                np.multiply(self.ma, self._ydd_prev, out=self._a)
                d -= self._a
                d -= self.F_L_hat
                d *= self._lp
                # hold while the desired leg speed is small (stiction: u_f indeterminate)
                d[np.abs(tab.y_d_dot[k]) < self.st.load_min_speed_mps] = 0.0
                self.F_L_hat += d
            self._u_prev[:] = self.u
            self._uf_prev[:] = self.uf
            self._ydd_prev[:] = tab.y_d_ddot[k]
            self._have_prev = True
        super()._after(k, tab, vf)


class RJSC(_Robust):
    """Robust joint space control (after Kim 2000): the Lyapunov design of RJTSC without the
    task-space nominal model. Gravity, platform inertia and Coriolis terms are inside the
    uncertainty bound (a larger rho0); the conservative friction estimator.

    u1 = m_a (y_ddot_d - S1 e_dot) [if actuator_inertia] + sgn(v) Fc_hat + V Fv_hat - Kp e
         - Kv e_dot,   u2 as in RJTSC with its own rho_1.
    """

    name = "RJSC"

    def __init__(self, ctx: ControlContext, st: RobustSettings) -> None:
        est = FrictionEstimator(ctx.friction, ctx.gamma1, ctx.gamma2, ctx.load_range_n,
                                ctx.period_s, moving=False)
        super().__init__(ctx, st, est)
        self.ma = ctx.actuator_mass_kg.copy() if st.actuator_inertia else np.zeros(6)
        self._native_init(_F_RJSC)

    def _native_layout(self, W: F64, P: F64, bind: Any) -> int:
        super()._native_layout(W, P, bind)
        bind(self, "ma", "ma")
        return 0

    @staticmethod
    def from_config(cfg: "Config", model: "Model | None" = None) -> "RJSC":
        ctx = context_from_config(cfg, model, "rjsc")
        return RJSC(ctx, RobustSettings.from_config(cfg, "rjsc", ctx))

    def _law(self, k: int, tab: "Table", vf: F64) -> None:
        e, ed, s1, a = self.e, self.e_dot, self.s1, self._a
        np.multiply(s1, e, out=self.s)
        self.s += ed
        np.multiply(s1, ed, out=a)
        np.subtract(tab.y_d_ddot[k], a, out=a)
        np.multiply(self.ma, a, out=self.u1)
        self.u1 += self.uf
        np.multiply(self.kp, e, out=a)
        self.u1 -= a
        np.multiply(self.kv, ed, out=a)
        self.u1 -= a
        self._robust()


class PIDJSC(Controller):
    """Per-leg PID in joint space with the conservative friction estimator.

    u1 = -(Kp e + Ki integral(e) + Kd e_dot) + sgn(v) Fc_hat + V Fv_hat,  u2 = 0.
    Anti-windup: the integral is clamped so that |Ki integral| <= integral_limit_n, and it is
    not integrated on a leg whose previous command saturated in the direction the error drives
    it (conditional integration). The estimator's error signal is s = e_dot + S1 e (S1 of pid).
    """

    name = "PIDJSC"

    def __init__(self, ctx: ControlContext, st: PIDSettings) -> None:
        est = FrictionEstimator(ctx.friction, ctx.gamma1, ctx.gamma2, ctx.load_range_n,
                                ctx.period_s, moving=False)
        super().__init__(ctx, est)
        self.st = st
        self.kp = st.kp_si.copy()
        self.ki = st.ki_si.copy()
        self.kd = st.kd_si.copy()
        self.s1 = st.s1.copy()
        self.integral = np.zeros(6)
        with np.errstate(divide="ignore"):
            self.i_max = np.where(self.ki > 0, st.integral_limit_n / self.ki, 0.0)
        self._sat = np.zeros(6)
        self._native_init(_F_PID)

    def _native_layout(self, W: F64, P: F64, bind: Any) -> int:
        for attr, row in (("kp", "kp"), ("kd", "kv"), ("ki", "ki"), ("s1", "s1"),
                          ("integral", "integral"), ("_sat", "sat"), ("i_max", "i_max")):
            bind(self, attr, row)
        return 0

    @staticmethod
    def from_config(cfg: "Config", model: "Model | None" = None) -> "PIDJSC":
        ctx = context_from_config(cfg, model, "pid")
        return PIDJSC(ctx, PIDSettings.from_config(cfg, ctx))

    def _reset_law(self) -> None:
        self.integral[:] = 0.0
        self._sat[:] = 0.0

    def _law(self, k: int, tab: "Table", vf: F64) -> None:
        e, ed, a = self.e, self.e_dot, self._a
        np.multiply(self.s1, e, out=self.s)
        self.s += ed
        # conditional integration: skip legs saturated in the direction -e pushes them
        np.multiply(e, self.T, out=a)
        a[self._sat * e < 0.0] = 0.0
        self.integral += a
        np.minimum(np.maximum(self.integral, -self.i_max, out=self.integral), self.i_max,
                   out=self.integral)
        np.multiply(self.kp, e, out=self.u1)
        np.multiply(self.ki, self.integral, out=a)
        self.u1 += a
        np.multiply(self.kd, ed, out=a)
        self.u1 += a
        np.negative(self.u1, out=self.u1)
        self.u1 += self.uf
        self.u2[:] = 0.0
        self.rho[()] = 0.0

    def _after(self, k: int, tab: "Table", vf: F64) -> None:
        np.sign(self.u, out=self._sat)
        self._sat[np.abs(self.u) < self.u_max] = 0.0
        super()._after(k, tab, vf)

    def describe(self) -> dict[str, Any]:
        d = super().describe()
        d.update(self.st.describe())
        return d


CONTROLLERS: dict[str, type[Controller]] = {"RJTSC": RJTSC, "RJSC": RJSC, "PIDJSC": PIDJSC}


def make_controller(name: str, cfg: "Config", model: "Model | None" = None) -> Controller:
    """A controller by name (RJTSC, RJSC, PIDJSC), from the configuration and nominal model."""
    try:
        cls = CONTROLLERS[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r} (choose {', '.join(CONTROLLERS)})") from None
    try:
        return cls.from_config(cfg, model)  # type: ignore[attr-defined, no-any-return]
    except UnstableLoop as exc:
        raise cfg.error("run.period_s", f"{name} at {exc}") from None


__all__ = ["CONTROLLERS", "Controller", "FrictionLaw", "PIDJSC", "RECORD_FIELDS", "RJSC",
           "RJTSC", "STATUS_FAULT", "STATUS_NO_TABLE", "STATUS_OK", "STATUS_SATURATED",
           "STATUS_TABLE_CLAMPED", "make_controller"]
