/* The control cycle of the robust-adaptive law, compiled: omni_hil.control._step.
 *
 * Kernel(params, types, faults).step(state, sample) -> (state, command, diagnostics) does
 * what ControlStep.step (cycle.py) does with the law robust_adaptive (laws/robust_adaptive.py),
 * the estimator, the reference and the kinematics, operation for operation in the same order;
 * safety is not here: it calls safety.apply, the one home of safety, last, as cycle.py does, so that every result is bit-identical to the Python reference: IEEE double, no fused
 * multiply-add (built with -ffp-contract=off), the same libm for exp, sin, cos and sqrt, and
 * Python's min and max spelled out (max(a, b) is b > a ? b : a). compiled.py builds the
 * Kernel from a config and documents the order of params; tests/omni_hil/test_compiled_step.py
 * compares the two over a million random states and a whole run. The Python code stays the
 * reference: change it, then this, then run that test.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>

enum { P_RAD_PER_COUNT, P_PERIOD, P_TIME_TOL, P_MAX_LAW_DT, P_L1, P_L2, P_LY, P_LZ,
       P_CUTOFF, P_STAGES,
       P_REF_A, P_REF_K, P_REF_CY, P_REF_CZ, P_REF_RHO, P_REF_W, P_REF_BLEND,
       P_MAX_COND,
       P_ALPHA, P_K = P_ALPHA + 3, P_GAMMA = P_K + 3, P_BETA = P_GAMMA + 3, P_UNIT = P_BETA + 3,
       P_ADAPT, P_PHI_MIN = P_ADAPT + 2, P_PHI_MAX = P_PHI_MIN + 2, P_PHI0 = P_PHI_MAX + 2,
       P_ANTI_WINDUP = P_PHI0 + 2, P_COUNT };

/* the types the results are made of, in this order */
enum { T_CYCLE, T_EST, T_LAW, T_SAFETY, T_COMMAND, T_DIAG, T_COUNT };
/* the faults found upstream of safety, in this order */
enum { F_NONE = -1, F_NON_MONOTONIC, F_TIME_JUMP, F_SINGULAR, F_COUNT };

typedef struct {
    PyObject_HEAD
    double p[P_COUNT];
    PyObject *types[T_COUNT];
    PyObject *faults[F_COUNT];
    PyObject *apply;            /* safety.apply */
    PyObject *reference;        /* ControlStep.step, for a cycle whose ints do not fit in int64 */
    PyObject *safety_cfg;       /* cfg.safety */
    PyObject *fresh_safety;     /* safety.SafetyState() */
} Kernel;

static double pmax(double a, double b) { return b > a ? b : a; }   /* Python's max(a, b) */
static double pmin(double a, double b) { return b < a ? b : a; }   /* Python's min(a, b) */
static double sgn(double v) { return v > 0.0 ? 1.0 : (v < 0.0 ? -1.0 : 0.0); }

/* ------------------------------------------------------------------ Python objects */
static PyObject *vec(int n, const double *v) {
    PyObject *t = PyTuple_New(n);
    if (!t) return NULL;
    for (int i = 0; i < n; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (!f) { Py_DECREF(t); return NULL; }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

/* An instance of a NamedTuple type from a plain tuple (steals it): tuple.__new__(cls, items). */
static PyObject *named(PyObject *cls, PyObject *items) {
    if (!items) return NULL;
    PyObject *args = PyTuple_Pack(1, items);
    Py_DECREF(items);
    if (!args) return NULL;
    PyObject *obj = PyTuple_Type.tp_new((PyTypeObject *)cls, args, NULL);
    Py_DECREF(args);
    return obj;
}

static int read_vec(PyObject *t, int n, double *out) {
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != n) {
        PyErr_Format(PyExc_TypeError, "expected a tuple of %d floats", n);
        return -1;
    }
    for (int i = 0; i < n; i++) {
        out[i] = PyFloat_AsDouble(PyTuple_GET_ITEM(t, i));
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* An int that fits in int64 (-1 and an exception: not an int; -2: it does not fit, no
 * exception set: the caller hands the cycle to the Python reference, whose ints have no
 * bounds; a seq is a uint64 on the wire). */
static int read_i64(PyObject *o, int64_t *out) {
    int overflow = 0;
    long long v = PyLong_AsLongLongAndOverflow(o, &overflow);
    if (overflow) return -2;
    if (v == -1 && PyErr_Occurred()) return -1;
    *out = (int64_t)v;
    return 0;
}

static PyObject *item(PyObject *t, Py_ssize_t i) {    /* a field of a NamedTuple (borrowed) */
    if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) <= i) {
        PyErr_SetString(PyExc_TypeError, "malformed state: expected the NamedTuples of cycle.py");
        return NULL;
    }
    return PyTuple_GET_ITEM(t, i);
}

/* ------------------------------------------------------------------ the arithmetic */
static void forward(const double *q, double l1, double l2, double ly, double lz, double *x) {
    double s1 = sin(q[0]), c1 = cos(q[0]), s2 = sin(q[1]), c2 = cos(q[1]), s3 = sin(q[2]), c3 = cos(q[2]);
    double reach = l1 * c2 + l2 * s3;
    x[0] = -s1 * reach;
    x[1] = l1 * s2 - l2 * c3 + ly;
    x[2] = c1 * reach - lz;
}

static void reference(const double *p, double t, const double *x0, double *x, double *v) {
    double a = p[P_REF_A], k = p[P_REF_K], cy = p[P_REF_CY], cz = p[P_REF_CZ], rho = p[P_REF_RHO], w = p[P_REF_W];
    double ex = exp(-k * t);
    double cw = cos(w * t), sw = sin(w * t);
    double xd[3] = {a * (1.0 - ex), cy + rho * cw, cz + rho * sw};
    double vd[3] = {a * k * ex, -rho * w * sw, rho * w * cw};
    double blend = p[P_REF_BLEND];
    if (blend <= 0.0 || t >= blend) {
        for (int i = 0; i < 3; i++) { x[i] = xd[i]; v[i] = vd[i]; }
        return;
    }
    double u = t / blend, s, ds_du;
    if (u >= 1.0) { s = 1.0; ds_du = 0.0; }
    else if (u <= 0.0) { s = 0.0; ds_du = 0.0; }
    else {
        double u2 = u * u;
        s = u2 * u * (10.0 - 15.0 * u + 6.0 * u2);
        ds_du = 30.0 * u2 * (1.0 - u) * (1.0 - u);
    }
    double ds = ds_du / blend;
    for (int i = 0; i < 3; i++) {
        x[i] = x0[i] + s * (xd[i] - x0[i]);
        v[i] = ds * (xd[i] - x0[i]) + s * vd[i];
    }
}

static double frobenius(const double a[3][3]) {
    return sqrt(a[0][0] * a[0][0] + a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][0] * a[1][0] + a[1][1] * a[1][1]
                + a[1][2] * a[1][2] + a[2][0] * a[2][0] + a[2][1] * a[2][1] + a[2][2] * a[2][2]);
}

static double proj(double mu, double phi, double lo, double hi) {
    if ((phi <= lo && mu < 0.0) || (phi >= hi && mu > 0.0)) return 0.0;
    return mu;
}

typedef struct { int started; double r0[3], ir[3], isg[3], phi[2]; } LawState;

/* robust_adaptive.step: returns the fault (F_SINGULAR or F_NONE); on F_SINGULAR the state is
 * left as it was and tau, r are zero. */
static int law_step(const double *p, const LawState *st, const double *q, const double *qd, const double *e,
                    const double *xd_ref, double dt, LawState *nst, double *tau, double *r, double *cond) {
    double s1 = sin(q[0]), c1 = cos(q[0]), s2 = sin(q[1]), c2 = cos(q[1]), s3 = sin(q[2]), c3 = cos(q[2]);
    double l1 = st->phi[0], l2 = st->phi[1];
    double reach = l1 * c2 + l2 * s3;
    double a[3][3] = {{-c1 * reach, s1 * l1 * s2, -s1 * l2 * c3},
                      {0.0, l1 * c2, l2 * s3},
                      {-s1 * reach, -c1 * l1 * s2, c1 * l2 * c3}};
    double c00 = a[1][1] * a[2][2] - a[1][2] * a[2][1];
    double c01 = a[1][2] * a[2][0] - a[1][0] * a[2][2];
    double c02 = a[1][0] * a[2][1] - a[1][1] * a[2][0];
    double det = a[0][0] * c00 + a[0][1] * c01 + a[0][2] * c02;
    double inv[3][3];
    if (det == 0.0) {
        for (int i = 0; i < 3; i++) for (int j = 0; j < 3; j++) inv[i][j] = INFINITY;
    } else {
        double k = 1.0 / det;
        inv[0][0] = c00 * k; inv[0][1] = (a[0][2] * a[2][1] - a[0][1] * a[2][2]) * k;
        inv[0][2] = (a[0][1] * a[1][2] - a[0][2] * a[1][1]) * k;
        inv[1][0] = c01 * k; inv[1][1] = (a[0][0] * a[2][2] - a[0][2] * a[2][0]) * k;
        inv[1][2] = (a[0][2] * a[1][0] - a[0][0] * a[1][2]) * k;
        inv[2][0] = c02 * k; inv[2][1] = (a[0][1] * a[2][0] - a[0][0] * a[2][1]) * k;
        inv[2][2] = (a[0][0] * a[1][1] - a[0][1] * a[1][0]) * k;
    }
    *cond = frobenius(a) * frobenius(inv);
    if (!(*cond <= p[P_MAX_COND])) {
        *nst = *st;
        for (int i = 0; i < 3; i++) { tau[i] = 0.0; r[i] = 0.0; }
        return F_SINGULAR;
    }
    const double *al = p + P_ALPHA, *kk = p + P_K, *g = p + P_GAMMA, *b = p + P_BETA;
    double unit = p[P_UNIT];
    double v[3], r0[3];
    for (int i = 0; i < 3; i++) v[i] = xd_ref[i] + al[i] * e[i];
    for (int i = 0; i < 3; i++) r[i] = (inv[i][0] * v[0] + inv[i][1] * v[1] + inv[i][2] * v[2]) - qd[i];
    for (int i = 0; i < 3; i++) r0[i] = st->started ? st->r0[i] : r[i];
    for (int i = 0; i < 3; i++)
        tau[i] = unit * ((kk[i] + 1.0) * (r[i] - r0[i] + g[i] * st->ir[i]) + b[i] * st->isg[i]);
    double d1 = qd[0], d2 = qd[1], d3 = qd[2];
    double w00 = -c1 * c2 * d1 + s1 * s2 * d2, w01 = -c1 * s3 * d1 - s1 * c3 * d3;
    double w10 = c2 * d2, w11 = s3 * d3;
    double w20 = -s1 * c2 * d1 - c1 * s2 * d2, w21 = -s1 * s3 * d1 + c1 * c3 * d3;
    const double *gam = p + P_ADAPT, *lo = p + P_PHI_MIN, *hi = p + P_PHI_MAX;
    double mu0 = gam[0] * (w00 * e[0] + w10 * e[1] + w20 * e[2]);
    double mu1 = gam[1] * (w01 * e[0] + w11 * e[1] + w21 * e[2]);
    nst->started = 1;
    for (int i = 0; i < 3; i++) {
        nst->r0[i] = r0[i];
        nst->ir[i] = st->ir[i] + r[i] * dt;
        nst->isg[i] = st->isg[i] + sgn(r[i]) * dt;
    }
    nst->phi[0] = pmin(pmax(st->phi[0] + dt * proj(mu0, st->phi[0], lo[0], hi[0]), lo[0]), hi[0]);
    nst->phi[1] = pmin(pmax(st->phi[1] + dt * proj(mu1, st->phi[1], lo[1], hi[1]), lo[1]), hi[1]);
    return F_NONE;
}

/* ------------------------------------------------------------------ Kernel.step */
static PyObject *law_object(Kernel *k, const LawState *s) {
    PyObject *started = s->started ? Py_True : Py_False;
    Py_INCREF(started);
    return named(k->types[T_LAW], Py_BuildValue("(NNNNN)", started, vec(3, s->r0), vec(3, s->ir), vec(3, s->isg),
                                                vec(2, s->phi)));
}

static PyObject *fault_object(Kernel *k, int f) {
    PyObject *o = f == F_NONE ? Py_None : k->faults[f];
    Py_INCREF(o);
    return o;
}

/* read an int64 field, or return the Python reference's result for the whole cycle */
#define READ_I64(obj, dst)                                                        \
    do {                                                                          \
        int rc_ = read_i64((obj), (dst));                                         \
        if (rc_ == -2) return PyObject_CallFunctionObjArgs(k->reference, state, sample, NULL); \
        if (rc_ < 0) return NULL;                                                 \
    } while (0)

static PyObject *Kernel_step(Kernel *k, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "step(state, sample)");
        return NULL;
    }
    const double *p = k->p;
    PyObject *state = args[0], *sample = args[1];
    int64_t seq, t_ns;
    double counts[3], q[3], x[3];
    PyObject *o;
    if (!(o = item(sample, 0))) return NULL;
    READ_I64(o, &seq);
    if (!(o = item(sample, 1))) return NULL;
    READ_I64(o, &t_ns);
    if (!(o = item(sample, 2)) || read_vec(o, 3, counts) < 0) return NULL;
    if (!(o = item(sample, 3))) return NULL;
    int zeroed = PyObject_IsTrue(o);
    if (zeroed < 0) return NULL;
    for (int i = 0; i < 3; i++) q[i] = counts[i] * p[P_RAD_PER_COUNT];
    forward(q, p[P_L1], p[P_L2], p[P_LY], p[P_LZ], x);

    int upstream = F_NONE;
    int64_t cycle, t0_ns;
    double dt, x_start[3], q_prev[3], qd[3], v1[3];
    double last[3] = {0.0, 0.0, 0.0};    /* the slew limit's start when the device zeroed (from_zero) */
    LawState law;
    PyObject *latched = Py_None;    /* the safety's latched fault (borrowed) */
    PyObject *saf_obj = NULL;       /* the state's SafetyState (borrowed) */
    int64_t fault_cycle = -1;
    if (state == Py_None) {
        cycle = 0;
        dt = p[P_PERIOD];
        t0_ns = t_ns;
        for (int i = 0; i < 3; i++) { x_start[i] = x[i]; q_prev[i] = q[i]; qd[i] = 0.0; v1[i] = 0.0; }
        law.started = 0;
        for (int i = 0; i < 3; i++) { law.r0[i] = 0.0; law.ir[i] = 0.0; law.isg[i] = 0.0; }
        law.phi[0] = p[P_PHI0]; law.phi[1] = p[P_PHI0 + 1];
    } else {
        int64_t prev_cycle, t_prev_ns, seq_prev;
        PyObject *est, *lawo;
        if (!(o = item(state, 0))) return NULL;
        READ_I64(o, &prev_cycle);
        if (!(o = item(state, 1))) return NULL;
        READ_I64(o, &t0_ns);
        if (!(o = item(state, 2))) return NULL;
        READ_I64(o, &t_prev_ns);
        if (!(o = item(state, 3))) return NULL;
        READ_I64(o, &seq_prev);
        if (!(o = item(state, 4)) || read_vec(o, 3, x_start) < 0) return NULL;
        if (!(est = item(state, 5)) || !(lawo = item(state, 6)) || !(saf_obj = item(state, 7))) return NULL;
        PyObject *saf = saf_obj;
        double est_qd[3], est_v1[3];
        if (!(o = item(est, 0)) || read_vec(o, 3, q_prev) < 0) return NULL;
        if (!(o = item(est, 1)) || read_vec(o, 3, est_qd) < 0) return NULL;
        if (!(o = item(est, 2)) || read_vec(o, 3, est_v1) < 0) return NULL;
        if (!(o = item(lawo, 0))) return NULL;
        if ((law.started = PyObject_IsTrue(o)) < 0) return NULL;
        if (!(o = item(lawo, 1)) || read_vec(o, 3, law.r0) < 0) return NULL;
        if (!(o = item(lawo, 2)) || read_vec(o, 3, law.ir) < 0) return NULL;
        if (!(o = item(lawo, 3)) || read_vec(o, 3, law.isg) < 0) return NULL;
        if (!(o = item(lawo, 4)) || read_vec(o, 2, law.phi) < 0) return NULL;
        if (!(latched = item(saf, 0))) return NULL;
        if (!(o = item(saf, 1))) return NULL;
        READ_I64(o, &fault_cycle);

        cycle = prev_cycle + 1;
        dt = (double)(t_ns - t_prev_ns) * 1e-9;
        double expected = (double)(seq - seq_prev) * p[P_PERIOD];
        if (dt <= 0.0) upstream = F_NON_MONOTONIC;
        else if (fabs(dt - expected) > p[P_TIME_TOL]) upstream = F_TIME_JUMP;
        if (upstream == F_NONE) {
            double a = 1.0 - exp(-2.0 * M_PI * p[P_CUTOFF] * dt);
            double inv_dt = 1.0 / dt;
            for (int i = 0; i < 3; i++) v1[i] = est_v1[i] + a * ((q[i] - q_prev[i]) * inv_dt - est_v1[i]);
            if (p[P_STAGES] == 1.0) {
                for (int i = 0; i < 3; i++) qd[i] = v1[i];
            } else {
                for (int i = 0; i < 3; i++) qd[i] = est_qd[i] + a * (v1[i] - est_qd[i]);
            }
            for (int i = 0; i < 3; i++) q_prev[i] = q[i];
        } else {
            for (int i = 0; i < 3; i++) { qd[i] = est_qd[i]; v1[i] = est_v1[i]; }
            dt = p[P_PERIOD];
        }
    }
    double t_s = (double)(t_ns - t0_ns) * 1e-9;
    double x_ref[3], xd_ref[3], e[3];
    reference(p, t_s, x_start, x_ref, xd_ref);
    for (int i = 0; i < 3; i++) e[i] = x_ref[i] - x[i];

    double law_dt = dt <= p[P_MAX_LAW_DT] ? dt : p[P_PERIOD];
    LawState nlaw;
    double tau[3], r[3], cond;
    int law_fault = law_step(p, &law, q, qd, e, xd_ref, law_dt, &nlaw, tau, r, &cond);
    if (upstream == F_NONE) upstream = law_fault;

    /* safety.apply, the Python one: safety has one home (safety.py), and it runs last */
    PyObject *safety_in;
    if (state == Py_None) {
        safety_in = k->fresh_safety;
        Py_INCREF(safety_in);
    } else if (zeroed) {            /* ControlStep.from_zero: the slew limit ramps from zero */
        safety_in = named(k->types[T_SAFETY], Py_BuildValue("(OLN)", latched, (long long)fault_cycle, vec(3, last)));
    } else {
        safety_in = saf_obj;
        Py_INCREF(safety_in);
    }
    if (!safety_in) return NULL;
    PyObject *upstream_o = fault_object(k, upstream);
    PyObject *applied = PyObject_CallFunction(k->apply, "OOLdNNNN", k->safety_cfg, safety_in, (long long)cycle, law_dt,
                                              vec(3, tau), vec(3, qd), vec(3, x), upstream_o);
    Py_DECREF(safety_in);
    if (!applied) return NULL;
    PyObject *new_safety, *out, *command, *limited_o, *sat, *new_fault;
    if (!PyArg_ParseTuple(applied, "OO", &new_safety, &out) || !(command = item(out, 0)) || !(limited_o = item(out, 1))
        || !(sat = item(out, 2)) || !(new_fault = item(out, 3)) || !item(new_safety, 0)) {
        Py_DECREF(applied);
        return NULL;
    }
    PyObject *torque_o = item(command, 0);
    double cmd[3];
    if (!torque_o || read_vec(torque_o, 3, cmd) < 0) { Py_DECREF(applied); return NULL; }
    int faulted = PyTuple_GET_ITEM(new_safety, 0) != Py_None;
    if (faulted) {
        nlaw = law;      /* a faulted controller stops integrating */
    } else if (p[P_ANTI_WINDUP] != 0.0 && law_fault == F_NONE) {
        /* robust_adaptive.freeze_integrals: on a limited joint, keep the integrals where they
         * were if this cycle's increment pushes further past the limit */
        for (int i = 0; i < 3; i++) {
            int lim = PyObject_IsTrue(PyTuple_GET_ITEM(limited_o, i));
            if (lim < 0) { Py_DECREF(applied); return NULL; }
            double excess = tau[i] - cmd[i];
            if (lim && r[i] * excess > 0.0) { nlaw.ir[i] = law.ir[i]; nlaw.isg[i] = law.isg[i]; }
        }
    }

    /* the results, as cycle.py builds them */
    PyObject *result = NULL;
    PyObject *est_o = named(k->types[T_EST], Py_BuildValue("(NNN)", vec(3, q_prev), vec(3, qd), vec(3, v1)));
    PyObject *law_o = est_o ? law_object(k, &nlaw) : NULL;
    if (law_o) {
        PyObject *new_state = named(k->types[T_CYCLE], Py_BuildValue(
            "(LLLLNOOO)", (long long)cycle, (long long)t0_ns, (long long)t_ns, (long long)seq, vec(3, x_start),
            est_o, law_o, new_safety));
        PyObject *diag = new_state ? named(k->types[T_DIAG], Py_BuildValue(
            "(LddNONNNNNNOOOdOO)", (long long)cycle, t_s, dt, vec(3, q), PyTuple_GET_ITEM(est_o, 1), vec(3, x),
            vec(3, x_ref), vec(3, xd_ref), vec(3, e), vec(3, r), vec(3, tau), torque_o, PyTuple_GET_ITEM(law_o, 4),
            sat, cond, PyTuple_GET_ITEM(new_safety, 0), new_fault)) : NULL;
        if (diag) result = PyTuple_Pack(3, new_state, command, diag);
        Py_XDECREF(new_state);
        Py_XDECREF(diag);
    }
    Py_XDECREF(est_o);
    Py_XDECREF(law_o);
    Py_DECREF(applied);
    return result;
}

/* ------------------------------------------------------------------ the type */
static int Kernel_init(Kernel *k, PyObject *args, PyObject *kwds) {
    PyObject *params, *types, *faults, *apply, *safety_cfg, *fresh, *reference;
    if (!PyArg_ParseTuple(args, "O!O!O!OOOO", &PyTuple_Type, &params, &PyTuple_Type, &types, &PyTuple_Type, &faults,
                          &apply, &safety_cfg, &fresh, &reference))
        return -1;
    if (PyTuple_GET_SIZE(params) != P_COUNT || PyTuple_GET_SIZE(types) != T_COUNT || PyTuple_GET_SIZE(faults) != F_COUNT) {
        PyErr_Format(PyExc_ValueError, "Kernel(params[%d], types[%d], faults[%d], apply, safety_cfg, fresh_safety, reference)",
                     P_COUNT, T_COUNT, F_COUNT);
        return -1;
    }
    if (read_vec(params, P_COUNT, k->p) < 0) return -1;
    for (int i = 0; i < T_COUNT; i++) {
        PyObject *t = PyTuple_GET_ITEM(types, i);
        if (!PyType_Check(t) || !PyType_IsSubtype((PyTypeObject *)t, &PyTuple_Type)) {
            PyErr_SetString(PyExc_TypeError, "types must be NamedTuple classes");
            return -1;
        }
        Py_INCREF(t);
        Py_XSETREF(k->types[i], t);
    }
    for (int i = 0; i < F_COUNT; i++) {
        PyObject *f = PyTuple_GET_ITEM(faults, i);
        Py_INCREF(f);
        Py_XSETREF(k->faults[i], f);
    }
    if (!PyCallable_Check(apply) || !PyCallable_Check(reference)) {
        PyErr_SetString(PyExc_TypeError, "apply must be safety.apply and reference ControlStep.step");
        return -1;
    }
    Py_INCREF(reference);
    Py_XSETREF(k->reference, reference);
    Py_INCREF(apply);
    Py_XSETREF(k->apply, apply);
    Py_INCREF(safety_cfg);
    Py_XSETREF(k->safety_cfg, safety_cfg);
    Py_INCREF(fresh);
    Py_XSETREF(k->fresh_safety, fresh);
    return 0;
}

static void Kernel_dealloc(Kernel *k) {
    for (int i = 0; i < T_COUNT; i++) Py_XDECREF(k->types[i]);
    for (int i = 0; i < F_COUNT; i++) Py_XDECREF(k->faults[i]);
    Py_XDECREF(k->apply);
    Py_XDECREF(k->reference);
    Py_XDECREF(k->safety_cfg);
    Py_XDECREF(k->fresh_safety);
    Py_TYPE(k)->tp_free((PyObject *)k);
}

static PyMethodDef Kernel_methods[] = {
    {"step", (PyCFunction)(void (*)(void))Kernel_step, METH_FASTCALL,
     "step(state, sample) -> (state, command, diagnostics), as ControlStep.step"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "omni_hil.control._step.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The robust-adaptive control cycle, compiled (omni_hil/control/compiled.py)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Kernel_init,
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_methods = Kernel_methods,
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_step", "The compiled control cycle.", -1, NULL};

PyMODINIT_FUNC PyInit__step(void) {
    if (PyType_Ready(&KernelType) < 0) return NULL;
    PyObject *m = PyModule_Create(&module);
    if (!m) return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    PyModule_AddIntConstant(m, "N_PARAMS", P_COUNT);
    return m;
}
