/* The chord Newton steps of stewart_hil.model.kinematics.ForwardKinematicsTracker, compiled.
 *
 * chord(top, base, q, lengths, jinv, have_jinv, tol, max_iter, max_step, workspace,
 *       refresh_ratio, out) -> (code, steps, residual, jacobians, have_jinv)
 *
 * top, base: (6, 3) float64, C order; q (start), lengths: (6,) float64; jinv: (6, 6) float64,
 * kept between calls (have_jinv: it holds the inverse of a Jacobian); out: (6,) float64, the
 * pose. code 0: converged (max |l(q) - lengths| < tol), 1: not (the caller falls back to full
 * Newton). The algorithm is the numpy form's in kinematics.py, line for line; the pose
 * R = Rx(roll) Ry(pitch) Rz(yaw), J row i = [n_i, ((R t_i) x n_i) T(q)] (model.kinematics).
 * Optional at install (setup.py: optional=True): without a compiler the numpy form runs.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

static int invert6(const double a[36], double out[36]) {
    double m[6][12];
    for (int i = 0; i < 6; i++) {
        for (int j = 0; j < 6; j++) {
            m[i][j] = a[6 * i + j];
            m[i][6 + j] = (i == j) ? 1.0 : 0.0;
        }
    }
    for (int col = 0; col < 6; col++) {
        int p = col;
        double best = fabs(m[col][col]);
        for (int i = col + 1; i < 6; i++) {
            if (fabs(m[i][col]) > best) { best = fabs(m[i][col]); p = i; }
        }
        if (!(best >= 1e-12)) return 0;
        if (p != col) {
            for (int j = 0; j < 12; j++) { double t = m[col][j]; m[col][j] = m[p][j]; m[p][j] = t; }
        }
        double piv = m[col][col];
        for (int j = 0; j < 12; j++) m[col][j] /= piv;
        for (int i = 0; i < 6; i++) {
            if (i == col) continue;
            double f = m[i][col];
            if (f != 0.0) for (int j = 0; j < 12; j++) m[i][j] -= f * m[col][j];
        }
    }
    for (int i = 0; i < 6; i++) for (int j = 0; j < 6; j++) out[6 * i + j] = m[i][6 + j];
    return 1;
}

static int want(Py_buffer *b, Py_ssize_t n, const char *what) {
    if (b->len != (Py_ssize_t)(n * sizeof(double))) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values", what, n);
        return 0;
    }
    return 1;
}

static PyObject *chord(PyObject *self, PyObject *args) {
    Py_buffer btop, bbase, bq, blen, bjinv, bout;
    int have, max_iter;
    double tol, max_step, workspace, ratio;
    if (!PyArg_ParseTuple(args, "y*y*y*y*w*pdidddw*", &btop, &bbase, &bq, &blen, &bjinv, &have,
                          &tol, &max_iter, &max_step, &workspace, &ratio, &bout))
        return NULL;
    PyObject *result = NULL;
    if (!want(&btop, 18, "top") || !want(&bbase, 18, "base") || !want(&bq, 6, "q") ||
        !want(&blen, 6, "lengths") || !want(&bjinv, 36, "jinv") || !want(&bout, 6, "out"))
        goto done;
    {
        const double *top = btop.buf, *base = bbase.buf, *len = blen.buf;
        double *jinv = bjinv.buf, *out = bout.buf;
        double x[6], cur[6], legs[18], rt[18], r[6], dq[6], J[36];
        memcpy(x, bq.buf, sizeof x);
        double prev = INFINITY, res = INFINITY;
        int nj = 0, code = 1, steps = max_iter;
        for (int it = 1; it <= max_iter; it++) {
            double cx = cos(x[3]), sx = sin(x[3]), cy = cos(x[4]), sy = sin(x[4]);
            double cz = cos(x[5]), sz = sin(x[5]);
            double R[9] = {cy * cz, -cy * sz, sy,
                           sx * sy * cz + cx * sz, -sx * sy * sz + cx * cz, -sx * cy,
                           -cx * sy * cz + sx * sz, cx * sy * sz + sx * cz, cx * cy};
            res = 0.0;
            for (int i = 0; i < 6; i++) {
                const double *t = top + 3 * i;
                for (int k = 0; k < 3; k++) {
                    rt[3 * i + k] = R[3 * k] * t[0] + R[3 * k + 1] * t[1] + R[3 * k + 2] * t[2];
                    legs[3 * i + k] = rt[3 * i + k] + x[k] - base[3 * i + k];
                }
                const double *l = legs + 3 * i;
                cur[i] = sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
                r[i] = cur[i] - len[i];
                if (fabs(r[i]) > res) res = fabs(r[i]);
            }
            if (res < tol) { code = 0; steps = it - 1; break; }
            if (!have || res > ratio * prev) {
                for (int i = 0; i < 6; i++) {
                    double n0 = legs[3 * i] / cur[i], n1 = legs[3 * i + 1] / cur[i];
                    double n2 = legs[3 * i + 2] / cur[i];
                    double a = rt[3 * i], b = rt[3 * i + 1], c = rt[3 * i + 2];
                    double w0 = b * n2 - c * n1, w1 = c * n0 - a * n2, w2 = a * n1 - b * n0;
                    double *row = J + 6 * i;
                    row[0] = n0; row[1] = n1; row[2] = n2;
                    row[3] = w0;
                    row[4] = w1 * cx + w2 * sx;
                    row[5] = w0 * sy - w1 * sx * cy + w2 * cx * cy;
                }
                nj++;
                if (!invert6(J, jinv)) { have = 0; steps = it; break; }
                have = 1;
            }
            double step = 0.0;
            int finite = 1;
            for (int i = 0; i < 6; i++) {
                double s = 0.0;
                for (int j = 0; j < 6; j++) s += jinv[6 * i + j] * r[j];
                dq[i] = s;
                if (!isfinite(s)) finite = 0;
                if (fabs(s) > step) step = fabs(s);
            }
            if (!finite) { have = 0; steps = it; break; }
            double scale = step > max_step ? max_step / step : 1.0;
            double big = 0.0;
            for (int i = 0; i < 6; i++) {
                x[i] -= dq[i] * scale;
                if (fabs(x[i]) > big) big = fabs(x[i]);
            }
            if (big > workspace) { steps = it; break; }
            prev = res;
        }
        memcpy(out, x, sizeof x);
        result = Py_BuildValue("iidiO", code, steps, res, nj, have ? Py_True : Py_False);
    }
done:
    PyBuffer_Release(&btop); PyBuffer_Release(&bbase); PyBuffer_Release(&bq);
    PyBuffer_Release(&blen); PyBuffer_Release(&bjinv); PyBuffer_Release(&bout);
    return result;
}

static PyMethodDef methods[] = {
    {"chord", chord, METH_VARARGS, "Chord Newton steps of the forward kinematics tracker."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_fkc",
                                    "Compiled forward kinematics steps (optional).", -1, methods};

PyMODINIT_FUNC PyInit__fkc(void) { return PyModule_Create(&module); }
