/* The three control laws' cycle (stewart_hil.control.laws), compiled: the numpy form's
 * operations, one for one, in the same order, so that both forms give the same numbers to the
 * last bit (tests/test_control_native.py runs both in closed loop and compares every cycle).
 *
 *   front(W, P, flags, y, y_d, y_d_dot, y_d_ddot) -> 0, or 4 (STATUS_FAULT: y not finite)
 *   back(W, P, flags, y_d_dot, y_d_ddot, G0, F_L) -> status bits (1 saturated, 4 fault)
 *
 * W: the controller's per-leg arrays, rows of one (NROWS, 6) float64 array (laws.py: the
 * attributes e, u, est.fc, ... are views of its rows, so the numpy form works on the same
 * storage); P: its scalars (float64). Row and slot numbers are laws.py's _ROW / _SLOT; flags:
 * laws.py's _F_*. Between front() and back() the caller computes RJTSC's two matrix-vector
 * products with numpy (u1 = M0 a, b = C0 a2): they stay numpy's own (BLAS) sums. The sums of
 * squares (finiteness, norms) are sequential, as numpy's dot of two 6-vectors on this
 * project's machines; tests/test_control_native.py checks that too.
 *
 * Build: setup.py, optional (without a C compiler the numpy form runs). No FMA contraction
 * (-ffp-contract=off): a fused multiply-add would round differently from numpy.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define N 6

/* rows of W (laws.py _ROW) */
enum {
    R_P, R_V, R_R, R_E, R_ED, R_SGN, R_UF, R_S, R_U1, R_U2, R_U, R_A, R_B, R_C, R_FC, R_FV,
    R_FCLO, R_FCHI, R_W, R_W2, R_FL, R_UPREV, R_UFPREV, R_YDDPREV, R_D, R_INT, R_SAT, R_ABS,
    R_KP, R_KV, R_KI, R_S1, R_MA, R_G1, R_G2, R_FCLOMAX, R_FCHIMAX, R_FVLO, R_FVHI, R_SLO,
    R_SHI, R_OFF, R_IMAX, R_A2, NROWS
};

/* slots of P (laws.py _SLOT) */
enum {
    S_T, S_ALPHA, S_BETA_T, S_FA, S_INV_T, S_INV_BAND, S_UMAX, S_INV_ADAPT, S_PULL, S_RHO0,
    S_RHOE, S_INV_ROBUST, S_EPS, S_INV_DCAP, S_LP, S_MIN_SPEED, S_RHO, S_EPS_EFF, S_HAVE_PREV,
    S_EST_T, NSLOTS
};

/* flags (laws.py _F_*) */
#define F_LAW_MASK 3
#define F_RJTSC 0
#define F_RJSC 1
#define F_PID 2
#define F_DIFFERENCE 4
#define F_DESIRED 8
#define F_NOMINAL 16
#define F_ROBUST 32
#define F_LOAD_MODEL 64
#define F_LOAD_APPLIED 128
#define F_MOVING 256
#define F_BAND 512

#define ST_SATURATED 1
#define ST_FAULT 4

/* numpy's maximum / minimum of two float64 as it computes them here (a NaN operand wins; of two
 * that compare equal, +0.0 and -0.0, the second): np.minimum(np.maximum(x, lo), hi), the numpy
 * form's np.clip */
static inline double mx(double a, double b) { return (a > b || a != a) ? a : b; }
static inline double mn(double a, double b) { return (a < b || a != a) ? a : b; }

static inline double sumsq(const double *x) {
    double s = 0.0;
    for (int i = 0; i < N; i++) s += x[i] * x[i];
    return s;
}

static int take(Py_buffer *b, Py_ssize_t n, const char *what) {
    if (b->len != (Py_ssize_t)(n * sizeof(double))) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values, got %zd bytes", what, n,
                     b->len);
        return 0;
    }
    return 1;
}

/* u2 and rho of _Robust._robust (s in R_S) */
static void robust(double *W, double *P) {
    const double *e = W + N * R_E, *s = W + N * R_S;
    double *sr = W + N * R_C, *u2 = W + N * R_U2;
    double rho = P[S_RHO0] + P[S_RHOE] * sqrt(sumsq(e));
    P[S_RHO] = rho;
    double inv = P[S_INV_ROBUST];
    for (int i = 0; i < N; i++) sr[i] = s[i] * inv;
    double ns = sqrt(sumsq(sr));
    double cap = rho * rho * P[S_INV_DCAP];
    double eps = (cap > P[S_EPS]) ? cap : P[S_EPS];      /* Python's max(eps, cap) */
    P[S_EPS_EFF] = eps;
    double g = (rho * ns >= eps) ? (-rho / ns) : (-rho * rho / eps);
    for (int i = 0; i < N; i++) u2[i] = sr[i] * g;
}

static PyObject *front(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer bw, bp, by, byd, bydd, byddd;
    int flags;
    if (!PyArg_ParseTuple(args, "w*w*iy*y*y*y*", &bw, &bp, &flags, &by, &byd, &bydd, &byddd))
        return NULL;
    PyObject *res = NULL;
    if (!take(&bw, N * NROWS, "W") || !take(&bp, NSLOTS, "P")
            || !take(&by, N, "y") || !take(&byd, N, "y_d")
            || !take(&bydd, N, "y_d_dot") || !take(&byddd, N, "y_d_ddot"))
        goto done;
    {
        double *W = (double *)bw.buf, *P = (double *)bp.buf;
        const double *y = (const double *)by.buf, *yd = (const double *)byd.buf;
        const double *ydot = (const double *)bydd.buf, *yddot = (const double *)byddd.buf;
        if (!isfinite(sumsq(y))) { res = PyLong_FromLong(ST_FAULT); goto done; }
        double *p = W + N * R_P, *v = W + N * R_V, *r = W + N * R_R;
        double *e = W + N * R_E, *ed = W + N * R_ED, *sgn = W + N * R_SGN, *uf = W + N * R_UF;
        double *s = W + N * R_S, *u1 = W + N * R_U1, *u2 = W + N * R_U2, *a = W + N * R_A;
        const double *fc = W + N * R_FC, *fv = W + N * R_FV;
        const double *kp = W + N * R_KP, *kv = W + N * R_KV, *ki = W + N * R_KI;
        const double *s1 = W + N * R_S1, *ma = W + N * R_MA;
        /* VelocityFilter.update */
        if (flags & F_DIFFERENCE) {
            double fa = P[S_FA], invt = P[S_INV_T];
            for (int i = 0; i < N; i++) {
                double ri = (y[i] - p[i]) * invt;
                ri = ri - v[i];
                r[i] = ri;
                v[i] = v[i] + fa * ri;
                p[i] = y[i];
            }
        } else {
            double T = P[S_T], alpha = P[S_ALPHA], bt = P[S_BETA_T];
            for (int i = 0; i < N; i++) {
                double pi = p[i] + v[i] * T;
                double ri = y[i] - pi;
                r[i] = ri;
                p[i] = pi + alpha * ri;
                v[i] = v[i] + bt * ri;
            }
        }
        const double *vf = (flags & F_DESIRED) ? ydot : v;
        double inv_band = P[S_INV_BAND];
        for (int i = 0; i < N; i++) {
            e[i] = y[i] - yd[i];
            ed[i] = v[i] - ydot[i];
            if (flags & F_BAND) {
                sgn[i] = mn(mx(vf[i] * inv_band, -1.0), 1.0);
            } else {
                double x = vf[i];
                sgn[i] = (x > 0.0) ? 1.0 : (x < 0.0) ? -1.0 : (x == 0.0) ? 0.0 : x;
            }
            uf[i] = sgn[i] * fc[i] + vf[i] * fv[i];
        }
        switch (flags & F_LAW_MASK) {
        case F_RJTSC: {
            double *a2 = W + N * R_A2;
            for (int i = 0; i < N; i++) {
                s[i] = s1[i] * e[i] + ed[i];
                if (flags & F_NOMINAL) {
                    a[i] = yddot[i] - s1[i] * ed[i];      /* M0 (y_ddot_d - S1 e_dot) */
                    a2[i] = ydot[i] - s1[i] * e[i];       /* C0 (y_dot_d - S1 e) */
                }
            }
            break;
        }
        case F_RJSC:
            for (int i = 0; i < N; i++) {
                s[i] = s1[i] * e[i] + ed[i];
                double ai = yddot[i] - s1[i] * ed[i];
                u1[i] = ((ma[i] * ai + uf[i]) - kp[i] * e[i]) - kv[i] * ed[i];
            }
            robust(W, P);
            break;
        case F_PID: {
            double *integ = W + N * R_INT;
            const double *sat = W + N * R_SAT, *imax = W + N * R_IMAX;
            double T = P[S_T];
            for (int i = 0; i < N; i++) {
                s[i] = s1[i] * e[i] + ed[i];
                double ai = e[i] * T;
                if (sat[i] * e[i] < 0.0) ai = 0.0;
                integ[i] = mn(mx(integ[i] + ai, -imax[i]), imax[i]);
                /* u1 = -(Kp e + Ki integral + Kd e_dot) + u_f (kd in the kv row) */
                double ui = (kp[i] * e[i] + ki[i] * integ[i]) + kv[i] * ed[i];
                u1[i] = -ui + uf[i];
                u2[i] = 0.0;
            }
            P[S_RHO] = 0.0;
            break;
        }
        default:
            PyErr_SetString(PyExc_ValueError, "unknown law in flags");
            goto done;
        }
        res = PyLong_FromLong(0);
    }
done:
    PyBuffer_Release(&bw);
    PyBuffer_Release(&bp);
    PyBuffer_Release(&by);
    PyBuffer_Release(&byd);
    PyBuffer_Release(&bydd);
    PyBuffer_Release(&byddd);
    return res;
}

/* FrictionEstimator.step(s_adapt = W[R_B], sgn, vel, load) */
static void estimator_step(double *W, double *P, int flags, const double *vel,
                           const double *load) {
    double T = P[S_EST_T], negT = -T, pull = P[S_PULL];
    const double *sa = W + N * R_B, *sgn = W + N * R_SGN;
    const double *g1 = W + N * R_G1, *g2 = W + N * R_G2;
    const double *lomax = W + N * R_FCLOMAX, *himax = W + N * R_FCHIMAX;
    const double *fvlo = W + N * R_FVLO, *fvhi = W + N * R_FVHI;
    const double *slo = W + N * R_SLO, *shi = W + N * R_SHI, *off = W + N * R_OFF;
    double *fc = W + N * R_FC, *fv = W + N * R_FV, *w = W + N * R_W, *w2 = W + N * R_W2;
    double *lo = W + N * R_FCLO, *hi = W + N * R_FCHI;
    int moving = (flags & F_MOVING) && load != NULL;
    for (int i = 0; i < N; i++) {
        double wi = ((sgn[i] * sa[i]) * negT) * g1[i];
        w[i] = wi;
        fc[i] = fc[i] + wi;
        if (moving) {
            double al = fabs(load[i]);
            double l = al * slo[i] + off[i], h = al * shi[i] + off[i];
            l = mn(mx(l, lomax[i]), himax[i]);
            h = mn(mx(h, lomax[i]), himax[i]);
            lo[i] = l;
            hi[i] = h;
            double before = fc[i] - wi;
            double x = (mn(mx(before, l), h) - before) * pull;
            w2[i] = x;
            fc[i] = fc[i] + x;
        }
        fc[i] = mn(mx(fc[i], lomax[i]), himax[i]);
        double wv = ((vel[i] * sa[i]) * negT) * g2[i];
        w[i] = wv;
        fv[i] = mn(mx(fv[i] + wv, fvlo[i]), fvhi[i]);
    }
}

static PyObject *back(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer bw, bp, bydd, byddd, bg, bfl;
    int flags;
    if (!PyArg_ParseTuple(args, "w*w*iy*y*y*y*", &bw, &bp, &flags, &bydd, &byddd, &bg, &bfl))
        return NULL;
    PyObject *res = NULL;
    if (!take(&bw, N * NROWS, "W") || !take(&bp, NSLOTS, "P")
            || !take(&bydd, N, "y_d_dot") || !take(&byddd, N, "y_d_ddot")
            || !take(&bg, N, "G0") || !take(&bfl, N, "F_L"))
        goto done;
    {
        double *W = (double *)bw.buf, *P = (double *)bp.buf;
        const double *ydot = (const double *)bydd.buf, *yddot = (const double *)byddd.buf;
        const double *G0 = (const double *)bg.buf, *FLt = (const double *)bfl.buf;
        double *e = W + N * R_E, *ed = W + N * R_ED, *uf = W + N * R_UF, *s = W + N * R_S;
        double *u1 = W + N * R_U1, *u2 = W + N * R_U2, *u = W + N * R_U, *b = W + N * R_B;
        double *ab = W + N * R_ABS;
        const double *kp = W + N * R_KP, *kv = W + N * R_KV, *ma = W + N * R_MA;
        int law = flags & F_LAW_MASK;
        if (law == F_RJTSC) {
            for (int i = 0; i < N; i++) {
                double x = (flags & F_NOMINAL) ? (u1[i] + b[i]) + G0[i] : 0.0;
                u1[i] = ((x + uf[i]) - kp[i] * e[i]) - kv[i] * ed[i];
            }
            if (flags & F_ROBUST) {
                robust(W, P);
            } else {
                for (int i = 0; i < N; i++) u2[i] = 0.0;
                P[S_RHO] = 0.0;
            }
        }
        for (int i = 0; i < N; i++) u[i] = u1[i] + u2[i];
        if (!isfinite(sumsq(u))) {
            for (int i = 0; i < N; i++) u[i] = 0.0;
            res = PyLong_FromLong(ST_FAULT);
            goto done;
        }
        int st = 0;
        double umax = P[S_UMAX], m = 0.0;
        for (int i = 0; i < N; i++) {              /* u is finite here */
            ab[i] = fabs(u[i]);
            if (ab[i] > m) m = ab[i];
        }
        if (m > umax) {
            for (int i = 0; i < N; i++) u[i] = mn(mx(u[i], -umax), umax);
            st |= ST_SATURATED;
        }
        /* _after */
        const double *vf = (flags & F_DESIRED) ? ydot : W + N * R_V;
        double *fl = W + N * R_FL;
        if (law == F_RJTSC && (flags & F_LOAD_APPLIED)) {
            double *up = W + N * R_UPREV, *ufp = W + N * R_UFPREV, *yp = W + N * R_YDDPREV;
            double *d = W + N * R_D;
            if (P[S_HAVE_PREV] != 0.0) {
                double lp = P[S_LP], vmin = P[S_MIN_SPEED];
                for (int i = 0; i < N; i++) {
                    double di = (((up[i] - ufp[i]) - ma[i] * yp[i]) - fl[i]) * lp;
                    if (fabs(ydot[i]) < vmin) di = 0.0;
                    d[i] = di;
                    fl[i] = fl[i] + di;
                }
            }
            for (int i = 0; i < N; i++) {
                up[i] = u[i];
                ufp[i] = uf[i];
                yp[i] = yddot[i];
            }
            P[S_HAVE_PREV] = 1.0;
        } else if (law == F_PID) {
            double *sat = W + N * R_SAT;
            for (int i = 0; i < N; i++) {
                double x = u[i];
                double sg = (x > 0.0) ? 1.0 : (x < 0.0) ? -1.0 : (x == 0.0) ? 0.0 : x;
                if (fabs(x) < umax) sg = 0.0;
                sat[i] = sg;
            }
        }
        double inv = P[S_INV_ADAPT];
        for (int i = 0; i < N; i++) b[i] = s[i] * inv;
        const double *load = NULL;
        if (law == F_RJTSC) {
            if (flags & F_LOAD_MODEL) {
                for (int i = 0; i < N; i++) fl[i] = FLt[i];
            }
            load = fl;
        }
        estimator_step(W, P, flags, vf, load);
        res = PyLong_FromLong(st);
    }
done:
    PyBuffer_Release(&bw);
    PyBuffer_Release(&bp);
    PyBuffer_Release(&bydd);
    PyBuffer_Release(&byddd);
    PyBuffer_Release(&bg);
    PyBuffer_Release(&bfl);
    return res;
}

static PyObject *layout(PyObject *self, PyObject *args) {
    (void)self;
    (void)args;
    return Py_BuildValue("(ii)", NROWS, NSLOTS);
}

static PyMethodDef methods[] = {
    {"front", front, METH_VARARGS, "The law's cycle up to RJTSC's matrix products."},
    {"back", back, METH_VARARGS, "The rest of the cycle: the command, saturation, adaptation."},
    {"layout", layout, METH_NOARGS, "(rows of W, slots of P) this build expects."},
    {NULL, NULL, 0, NULL}
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_lawc", "The control laws' cycle, compiled (laws.py).", -1, methods,
    NULL, NULL, NULL, NULL
};

PyMODINIT_FUNC PyInit__lawc(void) { return PyModule_Create(&module); }
