/* Compiled scalar kernels: the model's hot arithmetic, bit for bit as the Python does it.
 *
 *   avsdc_terms(consts, phi_a, phi_b, phi_d, y, y_dot, y_d, yd_dot, yd_ddot, theta, xb, yb, v,
 *               omega) -> tuple of AvsdcTerms' fields, or None
 *       wmr_fmu.model.avsdc.avsdc_terms (39)-(51) with solve_2x2 and project_rates inlined;
 *       consts = (gamma, beta_tau, beta_y, adaptation_gain_a, adaptation_gain_b,
 *       adaptation_gain_d, singular_tolerance, lower_a[8], upper_a[8], lower_b[5], upper_b[5]).
 *   rk4_dynamic(state, t0, h, substeps, u1, u2, f1, f2, constants, disturbance) -> list or None
 *       wmr_fmu.model.robot.rk4_dynamic (19), (58); disturbance = None or (A, r, phase).
 *
 * Every floating-point operation of the Python functions, in their order: each Python a*b+c is
 * two roundings (compiled with -ffp-contract=off, no -ffast-math), math.sin/math.cos are the
 * sin/cos of the process's libm (looked up at run time: the binary does not link libm), Python's
 * abs is fabs, an int operand is converted to double as Python converts it. Where the Python
 * raises (a singular N̂, sin/cos of an infinity, a division by zero) or an argument is not what
 * the fast path expects, the kernel returns None and the caller runs the Python function, which
 * then raises or computes as before. tests/test_model_kernels.py checks the bits.
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "wmr_kernels.h"

#ifdef __FAST_MATH__
#error "wmr_kernels.c must not be compiled with -ffast-math (it changes the results)"
#endif

typedef double (*UnaryMath)(double);
static UnaryMath k_sin, k_cos;

/* ------------------------------------------------------------------------ argument helpers */
/* seq[0..n-1] as doubles; 0 (error cleared) unless seq has exactly n items convertible */
static int doubles(PyObject *seq, double *out, Py_ssize_t_ n) {
    Py_ssize_t_ size = py.SequenceSize(seq);
    if (size != n) {
        py.ErrClear();
        return 0;
    }
    for (Py_ssize_t_ i = 0; i < n; i++) {
        PyObject *item = py.SequenceGetItem(seq, i);
        if (item == NULL) {
            py.ErrClear();
            return 0;
        }
        out[i] = py.FloatAsDouble(item);
        py.DecRef(item);
        if (out[i] == -1.0 && py.ErrOccurred()) {
            py.ErrClear();
            return 0;
        }
    }
    return 1;
}

static int scalar(PyObject *o, double *out) {
    *out = py.FloatAsDouble(o);
    if (*out == -1.0 && py.ErrOccurred()) {
        py.ErrClear();
        return 0;
    }
    return 1;
}

static PyObject *decline(void) {
    py.IncRef(py.None);
    return py.None;
}

/* a new list/tuple of floats; NULL (exception set) on failure */
static PyObject *float_list(const double *x, Py_ssize_t_ n) {
    PyObject *list = py.ListNew(n);
    if (list == NULL) return NULL;
    for (Py_ssize_t_ i = 0; i < n; i++) {
        PyObject *f = py.FloatFromDouble(x[i]);
        if (f == NULL || py.ListSetItem(list, i, f) != 0) {
            py.DecRef(list);
            return NULL;
        }
    }
    return list;
}

static PyObject *float_pair(double a, double b) {
    PyObject *t = py.TupleNew(2);
    if (t == NULL) return NULL;
    PyObject *fa = py.FloatFromDouble(a);
    if (fa == NULL || py.TupleSetItem(t, 0, fa) != 0) goto fail;
    PyObject *fb = py.FloatFromDouble(b);
    if (fb == NULL || py.TupleSetItem(t, 1, fb) != 0) goto fail;
    return t;
fail:
    py.DecRef(t);
    return NULL;
}

/* ------------------------------------------------------------------------ projection (36)-(37) */
/* project_rates of projection.py, in place; returns whether a bound was active. With a NaN sum
   (a NaN rate, or +inf and -inf) Python takes _project_rates_elementwise, where a NaN rate
   passes through and counts as active; otherwise no rate is NaN and both rules agree. The sum
   is 3.11's sum(): 0 + r0 + r1 + ... left to right (only its NaN-ness matters). */
static int project(const double *estimate, double *rates, const double *lower, const double *upper,
                   int n) {
    double total = 0.0;
    for (int i = 0; i < n; i++) total = total + rates[i];
    int nan_total = total != total;
    int active = 0;
    for (int i = 0; i < n; i++) {
        double x = estimate[i], u = rates[i];
        if ((x >= upper[i] && u > 0.0) || (x <= lower[i] && u < 0.0)) {
            rates[i] = 0.0;
            if (lower[i] != upper[i]) active = 1;
        } else if (nan_total && u != u && lower[i] != upper[i]) {
            active = 1;
        }
    }
    return active;
}

/* solve_2x2 of avskc.py (Cramer's rule); 0 where the Python raises SingularInteractionError */
static int solve_2x2(double m11, double m12, double m21, double m22, double b1, double b2,
                     double tolerance, double *x1, double *x2) {
    double det = m11 * m22 - m12 * m21;
    double scale = m11 * m11 + m12 * m12 + m21 * m21 + m22 * m22;
    if (!(fabs(det) > tolerance * scale) || !isfinite(det)) return 0;
    double inv = 1.0 / det;
    *x1 = (m22 * b1 - m12 * b2) * inv;
    *x2 = (m11 * b2 - m21 * b1) * inv;
    return 1;
}

/* ------------------------------------------------------------------------ AVSDC (39)-(51) */
#define N_CONSTS (7 + 8 + 8 + 5 + 5)

typedef struct {
    double force, torque, rates_a[8], rates_b[5], rates_d[5], z_hat, ry1, ry2, rt1, rt2, tr1, tr2,
        trd1, trd2;
    int active;
} AvsdcOut;

/* avsdc_terms of avsdc.py, line for line; 0 where the Python raises */
static int avsdc(const double *k, const double *a, const double *b, const double *p,
                 const double *y, const double *ydot, const double *ydes, const double *yd_dot,
                 const double *yd_ddot, double theta, double xb, double yb, double v, double omega,
                 AvsdcOut *o) {
    double gamma = k[0], beta_tau = k[1], beta_y = k[2], gain_a = k[3], gain_b = k[4],
           gain_d = k[5], tolerance = k[6];
    const double *lower_a = k + 7, *upper_a = k + 15, *lower_b = k + 23, *upper_b = k + 28;
    if (isinf(theta)) return 0; /* math.cos/math.sin raise */
    if (gain_a == 0.0 || gain_b == 0.0 || gain_d == 0.0) return 0;
    double c = k_cos(theta), s = k_sin(theta);
    double a0 = a[0], a1 = a[1], a2 = a[2], a3 = a[3], a4 = a[4], a5 = a[5], a6 = a[6], a7 = a[7];
    double b0 = b[0], b1 = b[1], b2 = b[2], b3 = b[3], b4 = b[4];
    double y1 = y[0], y2 = y[1];
    double yd1 = ydot[0], yd2 = ydot[1];
    double ydd1 = yd_dot[0], ydd2 = yd_dot[1];
    double na11 = a0 * c + a1 * s;
    double na12 = -a2 * s + a3 * c;
    double na21 = a4 * c + a5 * s;
    double na22 = -a6 * s + a7 * c;
    double nb1 = b0 * c + b1 * s;
    double nb2 = -b2 * s + b3 * c;
    double z_hat = b0 * xb + b1 * yb + b2 * c + b3 * s + b4;
    double n11 = na11 - y1 * nb1;
    double n12 = na12 - y1 * nb2;
    double n21 = na21 - y2 * nb1;
    double n22 = na22 - y2 * nb2;
    double e1 = y1 - ydes[0], e2 = y2 - ydes[1];
    double yr1 = ydd1 - gamma * e1;
    double yr2 = ydd2 - gamma * e2;
    double ry1 = yd1 - yr1;
    double ry2 = yd2 - yr2;
    double tr1, tr2;
    if (!solve_2x2(n11, n12, n21, n22, z_hat * yr1, z_hat * yr2, tolerance, &tr1, &tr2)) return 0;
    double rt1 = v - tr1, rt2 = omega - tr2;
    double kk = beta_y * z_hat;
    double ky1 = kk * ry1, ky2 = kk * ry2;
    double r0 = v * c, r1 = v * s, r2 = -omega * s, r3 = omega * c;
    double ka = 1.0 / gain_a;
    double *ua = o->rates_a;
    ua[0] = ka * r0 * ky1;
    ua[1] = ka * r1 * ky1;
    ua[2] = ka * r2 * ky1;
    ua[3] = ka * r3 * ky1;
    ua[4] = ka * r0 * ky2;
    ua[5] = ka * r1 * ky2;
    ua[6] = ka * r2 * ky2;
    ua[7] = ka * r3 * ky2;
    double ydot_k = yd1 * ky1 + yd2 * ky2;
    double y_k = y1 * ky1 + y2 * ky2;
    double kb = -1.0 / gain_b;
    double *ub = o->rates_b;
    ub[0] = kb * (ydot_k * xb + y_k * r0);
    ub[1] = kb * (ydot_k * yb + y_k * r1);
    ub[2] = kb * (ydot_k * c + y_k * r2);
    ub[3] = kb * (ydot_k * s + y_k * r3);
    ub[4] = kb * ydot_k;
    int act_a = project(a, ua, lower_a, upper_a, 8);
    int act_b = project(b, ub, lower_b, upper_b, 5);
    double da0 = ua[0], da1 = ua[1], da2 = ua[2], da3 = ua[3], da4 = ua[4], da5 = ua[5],
           da6 = ua[6], da7 = ua[7];
    double db0 = ub[0], db1 = ub[1], db2 = ub[2], db3 = ub[3], db4 = ub[4];
    double z_hat_dot = nb1 * v + nb2 * omega + (0.0 + xb * db0 + yb * db1 + c * db2 + s * db3
                                                + 1.0 * db4);
    double dna11 = da0 * c + da1 * s + (-a0 * s + a1 * c) * omega;
    double dna12 = -da2 * s + da3 * c + (-a2 * c - a3 * s) * omega;
    double dna21 = da4 * c + da5 * s + (-a4 * s + a5 * c) * omega;
    double dna22 = -da6 * s + da7 * c + (-a6 * c - a7 * s) * omega;
    double dnb1 = db0 * c + db1 * s + (-b0 * s + b1 * c) * omega;
    double dnb2 = -db2 * s + db3 * c + (-b2 * c - b3 * s) * omega;
    double dn11 = dna11 - yd1 * nb1 - y1 * dnb1;
    double dn12 = dna12 - yd1 * nb2 - y1 * dnb2;
    double dn21 = dna21 - yd2 * nb1 - y2 * dnb1;
    double dn22 = dna22 - yd2 * nb2 - y2 * dnb2;
    double yrr1 = yd_ddot[0] - gamma * (yd1 - ydd1);
    double yrr2 = yd_ddot[1] - gamma * (yd2 - ydd2);
    double q1 = z_hat_dot * yr1 + z_hat * yrr1 - (dn11 * tr1 + dn12 * tr2);
    double q2 = z_hat_dot * yr2 + z_hat * yrr2 - (dn21 * tr1 + dn22 * tr2);
    double trd1, trd2;
    if (!solve_2x2(n11, n12, n21, n22, q1, q2, tolerance, &trd1, &trd2)) return 0;
    double ed12 = -omega * tr2;
    double ed22 = omega * tr1;
    o->force = (trd1 * p[0] + ed12 * p[1] + tr1 * p[3]
                - beta_tau * rt1 - (n11 * ky1 + n21 * ky2));
    o->torque = (ed22 * p[1] + trd2 * p[2] + tr2 * p[4]
                 - beta_tau * rt2 - (n12 * ky1 + n22 * ky2));
    double kd = -1.0 / gain_d;
    o->rates_d[0] = kd * (trd1 * rt1 + 0.0 * rt2);
    o->rates_d[1] = kd * (ed12 * rt1 + ed22 * rt2);
    o->rates_d[2] = kd * (0.0 * rt1 + trd2 * rt2);
    o->rates_d[3] = kd * (tr1 * rt1 + 0.0 * rt2);
    o->rates_d[4] = kd * (0.0 * rt1 + tr2 * rt2);
    o->z_hat = z_hat;
    o->ry1 = ry1;
    o->ry2 = ry2;
    o->rt1 = rt1;
    o->rt2 = rt2;
    o->tr1 = tr1;
    o->tr2 = tr2;
    o->trd1 = trd1;
    o->trd2 = trd2;
    o->active = act_a || act_b;
    return 1;
}

static PyObject *py_avsdc_terms(PyObject *self, PyObject *const *args, Py_ssize_t_ nargs) {
    (void)self;
    double k[N_CONSTS], a[8], b[5], p[5], y[2], ydot[2], ydes[2], yd_dot[2], yd_ddot[2], theta,
        xb, yb, v, omega;
    if (nargs != 14 || !doubles(args[0], k, N_CONSTS) || !doubles(args[1], a, 8) ||
        !doubles(args[2], b, 5) || !doubles(args[3], p, 5) || !doubles(args[4], y, 2) ||
        !doubles(args[5], ydot, 2) || !doubles(args[6], ydes, 2) || !doubles(args[7], yd_dot, 2) ||
        !doubles(args[8], yd_ddot, 2) || !scalar(args[9], &theta) || !scalar(args[10], &xb) ||
        !scalar(args[11], &yb) || !scalar(args[12], &v) || !scalar(args[13], &omega))
        return decline();
    AvsdcOut o;
    if (!avsdc(k, a, b, p, y, ydot, ydes, yd_dot, yd_ddot, theta, xb, yb, v, omega, &o))
        return decline();
    PyObject *items[11] = {
        py.FloatFromDouble(o.force), py.FloatFromDouble(o.torque), float_list(o.rates_a, 8),
        float_list(o.rates_b, 5), float_list(o.rates_d, 5), py.FloatFromDouble(o.z_hat),
        float_pair(o.ry1, o.ry2), float_pair(o.rt1, o.rt2), float_pair(o.tr1, o.tr2),
        float_pair(o.trd1, o.trd2), py.BoolFromLong(o.active)};
    PyObject *result = py.TupleNew(11);
    for (int i = 0; i < 11; i++) {
        if (items[i] == NULL || result == NULL) {
            for (int j = i; j < 11; j++)
                if (items[j]) py.DecRef(items[j]);
            if (result) py.DecRef(result);
            return NULL; /* (an exception is set: out of memory) */
        }
        py.TupleSetItem(result, i, items[i]); /* steals the reference */
    }
    return result;
}

/* ------------------------------------------------------------------------ plant RK4 (19), (58) */
/* rk4_dynamic of robot.py, line for line; 0 where the Python raises */
static int rk4(double *x, double t0, double h, long substeps, double u1, double u2, double f1,
               double f2, const double *kc, int has_dist, const double *dist) {
    double m = kc[0], ma = kc[1], inertia = kc[2], fv = kc[3], fw = kc[4];
    if (substeps <= 0 || m == 0.0 || inertia == 0.0) return 0;
    double xb = x[0], yb = x[1], th = x[2], v = x[3], w = x[4];
    double dt = h / (double)substeps;
    double half = 0.5 * dt;
    double sixth = dt / 6.0;
    double fa1 = f1, fb1 = f1, fc1 = f1;
    double fa2 = f2, fb2 = f2, fc2 = f2;
    for (long k = 0; k < substeps; k++) {
        if (has_dist) {
            double amp = dist[0], rate = dist[1], phase = dist[2];
            double ts = t0 + (double)k * dt;
            double a = rate * ts + phase, b = rate * (ts + half) + phase,
                   e = rate * (ts + dt) + phase;
            if (isinf(a) || isinf(b) || isinf(e)) return 0;
            fa1 = f1 + amp * k_sin(a);
            fa2 = f2 + amp * k_cos(a);
            fb1 = f1 + amp * k_sin(b);
            fb2 = f2 + amp * k_cos(b);
            fc1 = f1 + amp * k_sin(e);
            fc2 = f2 + amp * k_cos(e);
        }
        if (isinf(th)) return 0;
        double c = k_cos(th), s = k_sin(th);
        double k1x = v * c, k1y = v * s;
        double k1v = (u1 + fa1 + ma * w * w - fv * v) / m;
        double k1w = (u2 + fa2 - ma * w * v - fw * w) / inertia;
        double th2 = th + half * w, v2 = v + half * k1v, w2 = w + half * k1w;
        if (isinf(th2)) return 0;
        c = k_cos(th2);
        s = k_sin(th2);
        double k2x = v2 * c, k2y = v2 * s;
        double k2v = (u1 + fb1 + ma * w2 * w2 - fv * v2) / m;
        double k2w = (u2 + fb2 - ma * w2 * v2 - fw * w2) / inertia;
        double th3 = th + half * w2, v3 = v + half * k2v, w3 = w + half * k2w;
        if (isinf(th3)) return 0;
        c = k_cos(th3);
        s = k_sin(th3);
        double k3x = v3 * c, k3y = v3 * s;
        double k3v = (u1 + fb1 + ma * w3 * w3 - fv * v3) / m;
        double k3w = (u2 + fb2 - ma * w3 * v3 - fw * w3) / inertia;
        double th4 = th + dt * w3, v4 = v + dt * k3v, w4 = w + dt * k3w;
        if (isinf(th4)) return 0;
        c = k_cos(th4);
        s = k_sin(th4);
        double k4x = v4 * c, k4y = v4 * s;
        double k4v = (u1 + fc1 + ma * w4 * w4 - fv * v4) / m;
        double k4w = (u2 + fc2 - ma * w4 * v4 - fw * w4) / inertia;
        xb = xb + sixth * (k1x + 2.0 * k2x + 2.0 * k3x + k4x);
        yb = yb + sixth * (k1y + 2.0 * k2y + 2.0 * k3y + k4y);
        double th_n = th + sixth * (w + 2.0 * w2 + 2.0 * w3 + w4);
        double v_n = v + sixth * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        double w_n = w + sixth * (k1w + 2.0 * k2w + 2.0 * k3w + k4w);
        th = th_n;
        v = v_n;
        w = w_n;
    }
    x[0] = xb;
    x[1] = yb;
    x[2] = th;
    x[3] = v;
    x[4] = w;
    return 1;
}

static PyObject *py_rk4_dynamic(PyObject *self, PyObject *const *args, Py_ssize_t_ nargs) {
    (void)self;
    double x[5], t0, h, u1, u2, f1, f2, kc[5], dist[3] = {0.0, 0.0, 0.0};
    if (nargs != 10 || !doubles(args[0], x, 5) || !scalar(args[1], &t0) || !scalar(args[2], &h) ||
        !scalar(args[4], &u1) || !scalar(args[5], &u2) || !scalar(args[6], &f1) ||
        !scalar(args[7], &f2) || !doubles(args[8], kc, 5))
        return decline();
    long substeps = py.LongAsLong(args[3]); /* a float is refused (TypeError), as range() does */
    if (substeps == -1 && py.ErrOccurred()) {
        py.ErrClear();
        return decline();
    }
    int has_dist = args[9] != py.None;
    if (has_dist && !doubles(args[9], dist, 3)) return decline();
    if (!rk4(x, t0, h, substeps, u1, u2, f1, f2, kc, has_dist, dist)) return decline();
    return float_list(x, 5);
}

/* ------------------------------------------------------------------------ the module */
typedef struct {
    const char *name;
    void *function;
    int flags;
    const char *doc;
} KernelDef; /* PyMethodDef's layout; METH_FASTCALL = 0x0080 */

static PyObject *kernels_module;

PyObject *wmr_kernels_module(void) {
    if (kernels_module != NULL) {
        py.IncRef(kernels_module);
        return kernels_module;
    }
    if (!py.ready) { /* a test process: take the C API of the Python that loaded us */
        if (!wmr_python_from_process()) return NULL;
    }
    if (py.CFunctionNewEx == NULL || py.ModuleNew == NULL || py.SetAttrString == NULL) return NULL;
    *(void **)(&k_sin) = dlsym(RTLD_DEFAULT, "sin");
    *(void **)(&k_cos) = dlsym(RTLD_DEFAULT, "cos");
    if (k_sin == NULL || k_cos == NULL) {
        void *libm = dlopen("libm.so.6", RTLD_NOW | RTLD_NOLOAD);
        if (libm == NULL) return NULL;
        *(void **)(&k_sin) = dlsym(libm, "sin");
        *(void **)(&k_cos) = dlsym(libm, "cos");
        if (k_sin == NULL || k_cos == NULL) return NULL;
    }
    /* On the heap and never freed, and this library pinned (RTLD_NODELETE): the functions may
       be held by slaves of other FMUs after this FMU's binary was unloaded by its host. */
    static const struct {
        const char *name;
        void *function;
        const char *doc;
    } table[] = {
        {"avsdc_terms", (void *)py_avsdc_terms,
         "avsdc_terms(consts, phi_a, phi_b, phi_d, y, y_dot, y_d, yd_dot, yd_ddot, theta, xb, yb, "
         "v, omega) -> AvsdcTerms fields or None (wmr_fmu.model.avsdc.avsdc_terms, compiled)"},
        {"rk4_dynamic", (void *)py_rk4_dynamic,
         "rk4_dynamic(state, t0, h, substeps, u1, u2, f1, f2, constants, (A, r, phase) or None) "
         "-> state or None (wmr_fmu.model.robot.rk4_dynamic, compiled)"},
    };
    Dl_info info;
    if (dladdr((void *)wmr_kernels_module, &info) == 0 || info.dli_fname == NULL) return NULL;
    if (dlopen(info.dli_fname, RTLD_NOW | RTLD_NODELETE) == NULL) return NULL;
    PyObject *module = py.ModuleNew("_wmr_kernels");
    /* the functions' __module__: pickle saves them as _wmr_kernels.<name> (an FMU state holds
       the plant's kernel), found again in sys.modules where our runtime runs the slave */
    PyObject *module_name = module ? py.UnicodeFromString("_wmr_kernels") : NULL;
    if (module_name == NULL) {
        if (module) py.DecRef(module);
        py.ErrClear();
        return NULL;
    }
    for (size_t i = 0; i < sizeof table / sizeof table[0]; i++) {
        KernelDef *def = (KernelDef *)calloc(1, sizeof *def);
        if (def == NULL) {
            py.DecRef(module_name);
            py.DecRef(module);
            return NULL;
        }
        def->name = table[i].name;
        def->function = table[i].function;
        def->flags = 0x0080;
        def->doc = table[i].doc;
        PyObject *function = py.CFunctionNewEx(def, NULL, module_name);
        if (function == NULL || py.SetAttrString(module, table[i].name, function) != 0) {
            if (function) py.DecRef(function);
            py.ErrClear();
            py.DecRef(module_name);
            py.DecRef(module);
            return NULL;
        }
        py.DecRef(function);
    }
    py.DecRef(module_name);
    kernels_module = module;
    py.IncRef(module);
    return module;
}

void wmr_kernels_install(void) {
    PyObject *sys = py.ImportModule("sys");
    PyObject *modules = sys ? py.GetAttrString(sys, "modules") : NULL;
    if (modules != NULL) {
        PyObject *name = py.UnicodeFromString("_wmr_kernels");
        int present = name ? py.SequenceContains(modules, name) : -1;
        if (name) py.DecRef(name);
        if (present == 0) {
            PyObject *module = wmr_kernels_module();
            if (module != NULL) {
                py.DictSetItemString(modules, "_wmr_kernels", module);
                py.DecRef(module);
            }
        }
    }
    if (modules) py.DecRef(modules);
    if (sys) py.DecRef(sys);
    py.ErrClear();
}
