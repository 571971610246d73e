/* The FMI 2.0 wrapper of a kanegen kernel (model exchange and co-simulation).
 *
 * Part of kanegen (engine/src/export/fmi2/fmu.c), copied verbatim into every
 * FMU that `kanegen export fmu` builds. It wraps the kernel `kg.h` / `kg.c`
 * (the C kernel API of `kanegen export c`, prefix `kg`) and the build's
 * settings in `kg_fmu_config.h` (GUID, default tolerance, absolute tolerance
 * scale), written by the exporter.
 *
 * Value references (all Real), in this order:
 *   [0, N)                 the states x = [q; qdot]    (KG_N_STATES = N)
 *   [N, 2N)                their derivatives dx/dt
 *   [2N, 2N+m)             the outputs                 (KG_N_OUTPUTS = m)
 *   [2N+m, 2N+m+k)         the model's constants       (KG_N_CONSTANTS = k)
 *   [2N+m+k, 2N+m+k+p)     the inputs                  (KG_N_INPUTS = p)
 * The exporter's modelDescription.xml uses the same numbering.
 *
 * The co-simulation integrator is written here by hand because an FMU may not
 * depend on anything but the C library: it is Radau IIA of order 5 (3 stages,
 * L-stable, stiffly accurate; Hairer & Wanner, "Solving Ordinary
 * Differential Equations II", 2nd ed., Springer 1996, Section IV.5 and IV.8).
 * The kernel is linear in the state, x' = A(t, u) x + b(t, u), with the exact
 * A from kg_jacobian, so the stage equations
 *     Z_i = h sum_j a_ij (A(t_j) (x + Z_j) + b(t_j)),   i = 1..3,
 * are one linear system of size 3N, solved directly by LU with partial
 * pivoting (no Newton iteration: the Radau solution is exact up to rounding,
 * for time-varying A too). The local error is Hairer's embedded estimate
 * from radau5.f (IV.8, eq. (8.19)-(8.20)):
 *     err = (I - h g0 A(t_n))^-1 (g0 h f(t_n, x_n) + sum_i e_i Z_i),
 * filtered a second time after a rejection or on the first step; the step
 * size follows Gustafsson's predictive controller (IV.8, eq. (8.25)). Steps
 * are clipped to land exactly on each communication point, and the
 * controller's step size is kept across communication points, so
 * communication steps of any size work (tiny ones take one step each).
 * Inputs are held constant over a communication step.
 *
 * Events: the model has none (no event indicators, no time events). The FMU
 * state cannot be got, set or serialized (the capability flags say so).
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

#include "fmi2Functions.h"
#include "kg.h"
#include "kg_fmu_config.h"

#if KG_N_STATES < 1
#error "the kernel has no states"
#endif

#define NX KG_N_STATES
#define NY KG_N_OUTPUTS
#define NC KG_N_CONSTANTS
#define NU KG_N_INPUTS
/* C has no empty arrays: a count of 0 gets one unused entry. */
#define DIM(n) ((n) > 0 ? (n) : 1)

#define VR_X 0u
#define VR_DX ((unsigned)NX)
#define VR_Y ((unsigned)(2 * NX))
#define VR_C ((unsigned)(2 * NX + NY))
#define VR_U ((unsigned)(2 * NX + NY + NC))
#define VR_END ((unsigned)(2 * NX + NY + NC + NU))

#if !defined(KG_CONSTANTS_TUNABLE) || KG_CONSTANTS_TUNABLE
#define CONSTANTS_TUNABLE 1
#else
#define CONSTANTS_TUNABLE 0
#endif

#define MAX_STEPS_PER_COMMUNICATION 50000000L

typedef enum {
    MODE_INSTANTIATED,
    MODE_INITIALIZATION,
    MODE_EVENT,
    MODE_CONTINUOUS,
    MODE_STEP_COMPLETE,
    MODE_TERMINATED,
    MODE_ERROR
} Mode;

/* Radau IIA (order 5): the Butcher matrix, the nodes, Hairer's error weights
   e_i = ((-13 - 7 sqrt 6) / 3, (-13 + 7 sqrt 6) / 3, -1 / 3) / h (of Z_i) and
   g0 = 1 / MU_REAL, the real eigenvalue of the inverse Butcher matrix
   (MU_REAL = 3 + 3^(2/3) - 3^(1/3)). */
static const double RA[3][3] = {
    {0.19681547722366044, -0.065535425850198378, 0.023770974348220151},
    {0.39442431473908729, 0.29207341166522843, -0.041548752125997922},
    {0.37640306270046725, 0.51248582618842164, 0.1111111111111111}};
static const double RC[3] = {0.15505102572168222, 0.6449489742783178, 1.0};
static const double RE[3] = {-10.048809399827414, 1.382142733160748, -0.33333333333333333};
static const double MU_REAL = 3.637834252744496;

typedef struct {
    /* identity and callbacks */
    char name[128];
    fmi2Type type;
    fmi2CallbackFunctions cb;
    int logging;
    int log_events;
    int log_errors;
    Mode mode;
    /* model */
    kg_model model;
    int model_dirty; /* constants changed since kg_init */
    double constants[DIM(NC)];
    double u[DIM(NU)];
    double x[NX];
    double t;
    double rtol;
    double atol;
    /* integrator */
    double h;      /* proposed step size, kept across communication points */
    double h_old;  /* last accepted step and its error norm (controller) */
    double err_old;
    int have_old;
    int rejected;
    int first;
    long steps, rejections;
    double jac[3][NX * NX];
    double f[3][NX];
    double f0[NX];
    double j0[NX * NX];
    double big[3 * NX * 3 * NX]; /* the stage matrix, then its LU */
    int big_piv[3 * NX];
    double est[NX * NX]; /* MU_REAL / h - A(t_n), then its LU */
    int est_piv[NX];
    double z[3 * NX];
    double xn[NX];
    double err[NX];
    double tmp[NX];
    double x_save[NX];
} Component;

/* Loggers treat the message as a printf format (some, like FMPy's, print it
   as it is): pass the text as the format with every '%' doubled, so both
   kinds show it. */
static void send_log(const fmi2CallbackFunctions *cb, const char *name, fmi2Status status,
                     const char *category, const char *msg) {
    char esc[1024];
    size_t i, j = 0;
    for (i = 0; msg[i] != '\0' && j + 2 < sizeof esc; i++) {
        esc[j++] = msg[i];
        if (msg[i] == '%') {
            esc[j++] = '%';
        }
    }
    esc[j] = '\0';
    cb->logger(cb->componentEnvironment, name, status, category, esc);
}

static void logf_(Component *c, fmi2Status status, const char *category, const char *fmt, ...) {
    char msg[512];
    va_list ap;
    if (c == NULL || c->cb.logger == NULL) {
        return;
    }
    if (status == fmi2Error || status == fmi2Fatal) {
        if (!c->log_errors) {
            return;
        }
    } else if (!c->logging || !c->log_events) {
        return;
    }
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    send_log(&c->cb, c->name, status, category, msg);
}

static fmi2Status fail(Component *c, const char *fn, const char *fmt, ...) {
    char msg[448];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    logf_(c, fmi2Error, "logStatusError", "%s: %s", fn, msg);
    return fmi2Error;
}

static const char *mode_name(Mode m) {
    switch (m) {
    case MODE_INSTANTIATED: return "instantiated";
    case MODE_INITIALIZATION: return "initialization mode";
    case MODE_EVENT: return "event mode";
    case MODE_CONTINUOUS: return "continuous-time mode";
    case MODE_STEP_COMPLETE: return "step complete";
    case MODE_TERMINATED: return "terminated";
    default: return "error";
    }
}

/* Check the instance pointer and that the call is allowed in the current
   mode (a bit set of Mode values). */
#define M(mode) (1u << (mode))
static int check(Component *c, const char *fn, unsigned allowed) {
    if (c == NULL) {
        return 0;
    }
    if (!(allowed & M(c->mode))) {
        fail(c, fn, "not allowed in %s", mode_name(c->mode));
        return 0;
    }
    return 1;
}

static int ensure_model(Component *c, const char *fn) {
    if (c->model_dirty) {
        if (kg_init(&c->model, c->constants) != 0) {
            fail(c, fn, "the constants give a singular mass matrix or a value that is not finite");
            return 0;
        }
        c->model_dirty = 0;
    }
    return 1;
}

static const double *inputs(const Component *c) {
    return NU > 0 ? c->u : NULL;
}

static void reset_integrator(Component *c) {
    c->h = 0.0;
    c->have_old = 0;
    c->rejected = 0;
    c->first = 1;
}

static void set_defaults(Component *c) {
    int i;
    for (i = 0; i < NC; i++) {
        c->constants[i] = kg_constant_values[i];
    }
    for (i = 0; i < DIM(NU); i++) {
        c->u[i] = 0.0;
    }
    for (i = 0; i < NX; i++) {
        c->x[i] = kg_x0[i];
    }
    c->t = 0.0;
    c->rtol = KG_FMU_DEFAULT_RTOL;
    c->atol = KG_FMU_DEFAULT_RTOL * KG_FMU_ATOL_SCALE;
    c->model_dirty = 1;
    c->steps = 0;
    c->rejections = 0;
    reset_integrator(c);
}

/* ---------------------------------------------------------------- linear algebra */

/* LU with partial pivoting of the n x n row-major a, in place. 0 if singular. */
static int lu_factor(double *a, int *piv, int n) {
    int i, j, k;
    for (k = 0; k < n; k++) {
        int p = k;
        double best = fabs(a[k * n + k]);
        for (i = k + 1; i < n; i++) {
            double v = fabs(a[i * n + k]);
            if (v > best) {
                best = v;
                p = i;
            }
        }
        piv[k] = p;
        if (!(best > 0.0) || !isfinite(best)) {
            return 0;
        }
        if (p != k) {
            for (j = 0; j < n; j++) {
                double s = a[k * n + j];
                a[k * n + j] = a[p * n + j];
                a[p * n + j] = s;
            }
        }
        for (i = k + 1; i < n; i++) {
            double l = a[i * n + k] / a[k * n + k];
            a[i * n + k] = l;
            if (l != 0.0) {
                for (j = k + 1; j < n; j++) {
                    a[i * n + j] -= l * a[k * n + j];
                }
            }
        }
    }
    return 1;
}

static void lu_solve(const double *a, const int *piv, int n, double *b) {
    int i, j;
    for (i = 0; i < n; i++) {
        if (piv[i] != i) {
            double s = b[i];
            b[i] = b[piv[i]];
            b[piv[i]] = s;
        }
    }
    for (i = 1; i < n; i++) {
        double s = b[i];
        for (j = 0; j < i; j++) {
            s -= a[i * n + j] * b[j];
        }
        b[i] = s;
    }
    for (i = n - 1; i >= 0; i--) {
        double s = b[i];
        for (j = i + 1; j < n; j++) {
            s -= a[i * n + j] * b[j];
        }
        b[i] = s / a[i * n + i];
    }
}

/* ---------------------------------------------------------------- integrator */

static double err_norm(const Component *c, const double *e, const double *y0, const double *y1) {
    double sum = 0.0;
    int i;
    for (i = 0; i < NX; i++) {
        double a = fabs(y0[i]), b = fabs(y1[i]);
        double sc = c->atol + c->rtol * (a > b ? a : b);
        double r = e[i] / sc;
        sum += r * r;
    }
    return sqrt(sum / NX);
}

static double norm_scaled(const Component *c, const double *v, const double *y) {
    return err_norm(c, v, y, y);
}

/* Hairer's starting step (Hairer, Norsett & Wanner I, Section II.4). */
static double first_step(Component *c, double span) {
    double d0 = norm_scaled(c, c->x, c->x);
    double d1, d2, h0, h1, dd;
    int i;
    kg_rhs(&c->model, c->t, c->x, inputs(c), c->f0);
    d1 = norm_scaled(c, c->f0, c->x);
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > span) {
        h0 = span;
    }
    for (i = 0; i < NX; i++) {
        c->tmp[i] = c->x[i] + h0 * c->f0[i];
    }
    kg_rhs(&c->model, c->t + h0, c->tmp, inputs(c), c->err);
    for (i = 0; i < NX; i++) {
        c->err[i] = (c->err[i] - c->f0[i]) / h0;
    }
    d2 = norm_scaled(c, c->err, c->x);
    dd = d1 > d2 ? d1 : d2;
    h1 = dd <= 1e-15 ? (h0 * 1e-3 > 1e-6 ? h0 * 1e-3 : 1e-6) : pow(0.01 / dd, 0.25);
    return 100.0 * h0 < h1 ? 100.0 * h0 : h1;
}

/* err <- (MU_REAL / h - A(t_n))^-1 (f + sum_i RE_i Z_i / h). */
static void estimate(Component *c, double h, const double *f) {
    int i, r;
    for (r = 0; r < NX; r++) {
        double ze = 0.0;
        for (i = 0; i < 3; i++) {
            ze += RE[i] * c->z[i * NX + r];
        }
        c->err[r] = f[r] + ze / h;
    }
    lu_solve(c->est, c->est_piv, NX, c->err);
}

/* One Radau IIA step of size h from (t, x): 1 accepted, 0 rejected (c->h
   holds the new proposal), -1 failed (message logged). */
static int radau_step(Component *c, double h, const char *fn) {
    const int n3 = 3 * NX;
    const double *u = inputs(c);
    double norm, fac, mult;
    int i, j, r, s;
    for (j = 0; j < 3; j++) {
        double tj = c->t + RC[j] * h;
        kg_jacobian(&c->model, tj, u, c->jac[j]);
        kg_rhs(&c->model, tj, c->x, u, c->f[j]);
    }
    for (i = 0; i < 3; i++) {
        for (r = 0; r < NX; r++) {
            double *row = &c->big[(i * NX + r) * n3];
            double rhs = 0.0;
            for (j = 0; j < 3; j++) {
                double ha = h * RA[i][j];
                const double *jr = &c->jac[j][r * NX];
                for (s = 0; s < NX; s++) {
                    row[j * NX + s] = -ha * jr[s];
                }
                rhs += ha * c->f[j][r];
            }
            row[i * NX + r] += 1.0;
            c->z[i * NX + r] = rhs;
        }
    }
    if (!lu_factor(c->big, c->big_piv, n3)) {
        fail(c, fn, "singular or non-finite stage matrix at t = %.17g, h = %.3g", c->t, h);
        return -1;
    }
    lu_solve(c->big, c->big_piv, n3, c->z);
    for (r = 0; r < NX; r++) {
        c->xn[r] = c->x[r] + c->z[2 * NX + r];
    }
    /* The error estimate's matrix at t_n. */
    kg_jacobian(&c->model, c->t, u, c->j0);
    for (r = 0; r < NX * NX; r++) {
        c->est[r] = -c->j0[r];
    }
    for (r = 0; r < NX; r++) {
        c->est[r * NX + r] += MU_REAL / h;
    }
    if (!lu_factor(c->est, c->est_piv, NX)) {
        fail(c, fn, "singular error-estimate matrix at t = %.17g, h = %.3g", c->t, h);
        return -1;
    }
    kg_rhs(&c->model, c->t, c->x, u, c->f0);
    estimate(c, h, c->f0);
    norm = err_norm(c, c->err, c->x, c->xn);
    if (norm >= 1.0 && (c->rejected || c->first)) {
        /* Filter again with f at x + err: its stiff components the first
           filter left O(1) (Hairer & Wanner IV.8). */
        for (r = 0; r < NX; r++) {
            c->tmp[r] = c->x[r] + c->err[r];
        }
        kg_rhs(&c->model, c->t, c->tmp, u, c->f0);
        estimate(c, h, c->f0);
        norm = err_norm(c, c->err, c->x, c->xn);
    }
    if (!isfinite(norm)) {
        fail(c, fn, "the solution is not finite at t = %.17g", c->t + h);
        return -1;
    }
    /* Gustafsson's predictive controller, exponent 1/4 (the estimate is of
       order 3). */
    {
        double nm = norm > 1e-10 ? norm : 1e-10;
        mult = 1.0;
        if (c->have_old) {
            mult = h / c->h_old * pow(c->err_old / nm, 0.25);
        }
        fac = 0.9 * (mult < 1.0 ? mult : 1.0) * pow(nm, -0.25);
    }
    if (norm > 1.0) {
        c->h = h * (fac > 0.2 ? fac : 0.2);
        c->rejected = 1;
        c->rejections++;
        return 0;
    }
    if (fac > 10.0) {
        fac = 10.0;
    }
    if (c->rejected && fac > 1.0) {
        fac = 1.0;
    }
    c->h_old = h;
    c->err_old = norm > 1e-10 ? norm : 1e-10;
    c->have_old = 1;
    c->h = h * fac;
    c->rejected = 0;
    c->first = 0;
    c->steps++;
    memcpy(c->x, c->xn, sizeof c->x);
    return 1;
}

/* Integrate from c->t to t_end exactly. */
static fmi2Status integrate(Component *c, double t_end, const char *fn) {
    long count = 0;
    double span = t_end - c->t;
    if (c->h <= 0.0 || !isfinite(c->h)) {
        c->h = first_step(c, span);
    }
    while (c->t < t_end) {
        double remaining = t_end - c->t;
        double h = c->h;
        double proposal = c->h;
        int last = 0, r;
        if (h >= remaining * (1.0 - 1e-12)) {
            h = remaining;
            last = 1;
        }
        if (!(h > 16.0 * 2.220446049250313e-16 * (fabs(c->t) > 1.0 ? fabs(c->t) : 1.0)) ||
            !isfinite(h)) {
            if (last && h > 0.0) {
                /* A remainder below rounding: the point is reached. */
                c->t = t_end;
                break;
            }
            return fail(c, fn, "step size underflow at t = %.17g (h = %.3g)", c->t, h);
        }
        if (++count > MAX_STEPS_PER_COMMUNICATION) {
            return fail(c, fn, "more than %ld steps in one communication step at t = %.17g",
                        MAX_STEPS_PER_COMMUNICATION, c->t);
        }
        r = radau_step(c, h, fn);
        if (r < 0) {
            return fmi2Error;
        }
        if (r == 1) {
            c->t = last ? t_end : c->t + h;
            if (last && proposal > c->h) {
                /* A step clipped to the communication point says nothing
                   against the controller's proposal. */
                c->h = proposal;
            }
        }
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- common functions */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component comp, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Component *c = (Component *)comp;
    size_t i;
    if (c == NULL) {
        return fmi2Error;
    }
    if (nCategories > 0 && categories == NULL) {
        return fail(c, "fmi2SetDebugLogging", "categories is NULL");
    }
    for (i = 0; i < nCategories; i++) {
        if (categories[i] == NULL ||
            (strcmp(categories[i], "logStatusError") != 0 && strcmp(categories[i], "logEvents") != 0)) {
            return fail(c, "fmi2SetDebugLogging", "unknown log category \"%s\" (known: logStatusError, logEvents)",
                        categories[i] == NULL ? "(null)" : categories[i]);
        }
    }
    c->logging = loggingOn ? 1 : 0;
    if (nCategories == 0) {
        c->log_events = 1;
        c->log_errors = 1;
    } else {
        c->log_events = 0;
        c->log_errors = 0;
        for (i = 0; i < nCategories; i++) {
            if (strcmp(categories[i], "logEvents") == 0) {
                c->log_events = 1;
            } else {
                c->log_errors = 1;
            }
        }
    }
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn) {
    Component *c;
    const char *name = instanceName != NULL ? instanceName : "(null)";
    (void)fmuResourceLocation;
    (void)visible;
    if (functions == NULL) {
        return NULL;
    }
#define EARLY_FAIL(...)                                                                            \
    do {                                                                                           \
        if (functions->logger != NULL) {                                                           \
            char m_[400], l_[440];                                                                 \
            snprintf(m_, sizeof m_, __VA_ARGS__);                                                  \
            snprintf(l_, sizeof l_, "fmi2Instantiate: %s", m_);                                    \
            send_log(functions, name, fmi2Error, "logStatusError", l_);                            \
        }                                                                                          \
        return NULL;                                                                               \
    } while (0)
    if (functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        EARLY_FAIL("the callbacks allocateMemory and freeMemory are required");
    }
    if (instanceName == NULL || instanceName[0] == '\0') {
        EARLY_FAIL("instanceName is missing or empty");
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, KG_FMU_GUID) != 0) {
        EARLY_FAIL("GUID \"%s\" does not match this FMU's \"%s\" (modelDescription.xml and binary differ)",
                   fmuGUID == NULL ? "(null)" : fmuGUID, KG_FMU_GUID);
    }
    if (fmuType != fmi2ModelExchange && fmuType != fmi2CoSimulation) {
        EARLY_FAIL("unknown fmuType %d", (int)fmuType);
    }
    c = (Component *)functions->allocateMemory(1, sizeof(Component));
    if (c == NULL) {
        EARLY_FAIL("out of memory (%lu bytes)", (unsigned long)sizeof(Component));
    }
#undef EARLY_FAIL
    memset(c, 0, sizeof *c);
    strncpy(c->name, instanceName, sizeof c->name - 1);
    c->type = fmuType;
    c->cb = *functions;
    c->logging = loggingOn ? 1 : 0;
    c->log_events = 1;
    c->log_errors = 1;
    c->mode = MODE_INSTANTIATED;
    set_defaults(c);
    if (!ensure_model(c, "fmi2Instantiate")) {
        functions->freeMemory(c);
        return NULL;
    }
    logf_(c, fmi2OK, "logEvents", "instantiated (%s)",
          fmuType == fmi2CoSimulation ? "co-simulation" : "model exchange");
    return c;
}

void fmi2FreeInstance(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (c == NULL) {
        return;
    }
    c->cb.freeMemory(c);
}

fmi2Status fmi2SetupExperiment(fmi2Component comp, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2SetupExperiment";
    if (!check(c, fn, M(MODE_INSTANTIATED))) {
        return fmi2Error;
    }
    if (!isfinite(startTime)) {
        return fail(c, fn, "startTime %g is not finite", startTime);
    }
    if (stopTimeDefined && !(stopTime >= startTime)) {
        return fail(c, fn, "stopTime %g is before startTime %g", stopTime, startTime);
    }
    if (toleranceDefined) {
        if (!(tolerance > 0.0) || !isfinite(tolerance) || tolerance >= 1.0) {
            return fail(c, fn, "tolerance %g is not in (0, 1)", tolerance);
        }
        if (tolerance < 1e-14) {
            logf_(c, fmi2Warning, "logEvents", "tolerance %g raised to 1e-14 (rounding)", tolerance);
            tolerance = 1e-14;
        }
        c->rtol = tolerance;
        c->atol = tolerance * KG_FMU_ATOL_SCALE;
    }
    c->t = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2EnterInitializationMode", M(MODE_INSTANTIATED))) {
        return fmi2Error;
    }
    c->mode = MODE_INITIALIZATION;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component comp) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2ExitInitializationMode";
    if (!check(c, fn, M(MODE_INITIALIZATION))) {
        return fmi2Error;
    }
    /* Constants may have been set before: assemble again. */
    c->model_dirty = 1;
    if (!ensure_model(c, fn)) {
        c->mode = MODE_ERROR;
        return fmi2Error;
    }
    reset_integrator(c);
    c->mode = c->type == fmi2CoSimulation ? MODE_STEP_COMPLETE : MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2Terminate",
               M(MODE_EVENT) | M(MODE_CONTINUOUS) | M(MODE_STEP_COMPLETE) | M(MODE_ERROR))) {
        return fmi2Error;
    }
    logf_(c, fmi2OK, "logEvents", "terminated at t = %.17g after %ld steps (%ld rejected)", c->t,
          c->steps, c->rejections);
    c->mode = MODE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (c == NULL) {
        return fmi2Error;
    }
    set_defaults(c);
    c->mode = MODE_INSTANTIATED;
    if (!ensure_model(c, "fmi2Reset")) {
        c->mode = MODE_ERROR;
        return fmi2Error;
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- values */

#define ANY_MODE                                                                                   \
    (M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_EVENT) | M(MODE_CONTINUOUS) |          \
     M(MODE_STEP_COMPLETE) | M(MODE_TERMINATED) | M(MODE_ERROR))

fmi2Status fmi2GetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2GetReal";
    double dx[NX], y[DIM(NY)];
    size_t i;
    if (!check(c, fn, ANY_MODE)) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return fail(c, fn, "vr or value is NULL");
    }
    for (i = 0; i < nvr; i++) {
        if (vr[i] >= VR_END) {
            return fail(c, fn, "no Real variable has value reference %u", (unsigned)vr[i]);
        }
    }
    if (!ensure_model(c, fn)) {
        return fmi2Error;
    }
    kg_rhs(&c->model, c->t, c->x, inputs(c), dx);
    kg_outputs(&c->model, c->t, c->x, inputs(c), y);
    for (i = 0; i < nvr; i++) {
        unsigned r = vr[i];
        if (r < VR_DX) {
            value[i] = c->x[r - VR_X];
        } else if (r < VR_Y) {
            value[i] = dx[r - VR_DX];
        } else if (r < VR_C) {
            value[i] = y[r - VR_Y];
        } else if (r < VR_U) {
            value[i] = c->constants[r - VR_C];
        } else {
            value[i] = c->u[r - VR_U];
        }
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component comp, const fmi2ValueReference vr[], size_t nvr, const fmi2Real value[]) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2SetReal";
    int before_init;
    size_t i;
    if (!check(c, fn, M(MODE_INSTANTIATED) | M(MODE_INITIALIZATION) | M(MODE_EVENT) |
                          M(MODE_CONTINUOUS) | M(MODE_STEP_COMPLETE))) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    if (vr == NULL || value == NULL) {
        return fail(c, fn, "vr or value is NULL");
    }
    before_init = c->mode == MODE_INSTANTIATED || c->mode == MODE_INITIALIZATION;
    /* Check everything first: a refused call changes nothing. */
    for (i = 0; i < nvr; i++) {
        unsigned r = vr[i];
        if (r >= VR_END) {
            return fail(c, fn, "no Real variable has value reference %u", r);
        }
        if (!isfinite(value[i])) {
            return fail(c, fn, "value %g for value reference %u is not finite", value[i], r);
        }
        if (r < VR_DX) {
            if (!before_init) {
                return fail(c, fn, "state %s (value reference %u) can be set only before the end of "
                                   "initialization (model exchange: fmi2SetContinuousStates)",
                            kg_state_names[r - VR_X], r);
            }
        } else if (r < VR_C) {
            return fail(c, fn, "value reference %u is %s, which cannot be set", r,
                        r < VR_Y ? "a derivative" : "an output");
        } else if (r < VR_U) {
            if (!CONSTANTS_TUNABLE) {
                return fail(c, fn, "constant %s (value reference %u) is fixed in this FMU",
                            kg_constant_names[r - VR_C], r);
            }
            if (!before_init) {
                return fail(c, fn, "parameter %s (value reference %u) can be set only before the end of "
                                   "initialization",
                            kg_constant_names[r - VR_C], r);
            }
        }
    }
    for (i = 0; i < nvr; i++) {
        unsigned r = vr[i];
        if (r < VR_DX) {
            c->x[r - VR_X] = value[i];
        } else if (r < VR_U) {
            c->constants[r - VR_C] = value[i];
            c->model_dirty = 1;
        } else {
            c->u[r - VR_U] = value[i];
        }
    }
    return fmi2OK;
}

static fmi2Status no_such(Component *c, const char *fn, const char *type, const fmi2ValueReference vr[],
                          size_t nvr) {
    if (c == NULL) {
        return fmi2Error;
    }
    if (nvr == 0) {
        return fmi2OK;
    }
    return fail(c, fn, "the model has no %s variables (value reference %u)", type,
                vr == NULL ? 0u : (unsigned)vr[0]);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Integer value[]) {
    (void)value;
    return no_such((Component *)c, "fmi2GetInteger", "Integer", vr, nvr);
}
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Boolean value[]) {
    (void)value;
    return no_such((Component *)c, "fmi2GetBoolean", "Boolean", vr, nvr);
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2String value[]) {
    (void)value;
    return no_such((Component *)c, "fmi2GetString", "String", vr, nvr);
}
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Integer value[]) {
    (void)value;
    return no_such((Component *)c, "fmi2SetInteger", "Integer", vr, nvr);
}
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2Boolean value[]) {
    (void)value;
    return no_such((Component *)c, "fmi2SetBoolean", "Boolean", vr, nvr);
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, const fmi2String value[]) {
    (void)value;
    return no_such((Component *)c, "fmi2SetString", "String", vr, nvr);
}

/* ---------------------------------------------------------------- unsupported */

static fmi2Status unsupported(fmi2Component comp, const char *fn, const char *flag) {
    Component *c = (Component *)comp;
    if (c == NULL) {
        return fmi2Error;
    }
    return fail(c, fn, "not supported (modelDescription.xml: %s=\"false\")", flag);
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2GetFMUstate", "canGetAndSetFMUstate");
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) {
    (void)s;
    return unsupported(c, "fmi2SetFMUstate", "canGetAndSetFMUstate");
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) {
    (void)s;
    return unsupported(c, "fmi2FreeFMUstate", "canGetAndSetFMUstate");
}
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size) {
    (void)s;
    (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize", "canSerializeFMUstate");
}
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size) {
    (void)s;
    (void)b;
    (void)size;
    return unsupported(c, "fmi2SerializeFMUstate", "canSerializeFMUstate");
}
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size, fmi2FMUstate *s) {
    (void)b;
    (void)size;
    (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate", "canSerializeFMUstate");
}
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference k[], size_t nk, const fmi2Real dk[],
                                        fmi2Real du[]) {
    (void)u;
    (void)nu;
    (void)k;
    (void)nk;
    (void)dk;
    (void)du;
    return unsupported(c, "fmi2GetDirectionalDerivative", "providesDirectionalDerivative");
}

/* ---------------------------------------------------------------- model exchange */

#define ME_AFTER_INIT (M(MODE_EVENT) | M(MODE_CONTINUOUS) | M(MODE_TERMINATED) | M(MODE_ERROR))

fmi2Status fmi2EnterEventMode(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2EnterEventMode", M(MODE_EVENT) | M(MODE_CONTINUOUS))) {
        return fmi2Error;
    }
    c->mode = MODE_EVENT;
    return fmi2OK;
}

fmi2Status fmi2NewDiscreteStates(fmi2Component comp, fmi2EventInfo *info) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2NewDiscreteStates";
    if (!check(c, fn, M(MODE_EVENT))) {
        return fmi2Error;
    }
    if (info == NULL) {
        return fail(c, fn, "eventInfo is NULL");
    }
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    info->nextEventTimeDefined = fmi2False;
    info->nextEventTime = 0.0;
    return fmi2OK;
}

fmi2Status fmi2EnterContinuousTimeMode(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2EnterContinuousTimeMode", M(MODE_EVENT))) {
        return fmi2Error;
    }
    c->mode = MODE_CONTINUOUS;
    return fmi2OK;
}

fmi2Status fmi2CompletedIntegratorStep(fmi2Component comp, fmi2Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi2Boolean *enterEventMode, fmi2Boolean *terminateSimulation) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2CompletedIntegratorStep";
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!check(c, fn, M(MODE_CONTINUOUS))) {
        return fmi2Error;
    }
    if (enterEventMode == NULL || terminateSimulation == NULL) {
        return fail(c, fn, "enterEventMode or terminateSimulation is NULL");
    }
    *enterEventMode = fmi2False;
    *terminateSimulation = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2SetTime(fmi2Component comp, fmi2Real time) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2SetTime";
    if (!check(c, fn, M(MODE_EVENT) | M(MODE_CONTINUOUS))) {
        return fmi2Error;
    }
    if (c->type != fmi2ModelExchange) {
        return fail(c, fn, "only for model exchange");
    }
    if (!isfinite(time)) {
        return fail(c, fn, "time %g is not finite", time);
    }
    c->t = time;
    return fmi2OK;
}

fmi2Status fmi2SetContinuousStates(fmi2Component comp, const fmi2Real x[], size_t nx) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2SetContinuousStates";
    size_t i;
    if (!check(c, fn, M(MODE_CONTINUOUS) | M(MODE_EVENT))) {
        return fmi2Error;
    }
    if (c->type != fmi2ModelExchange) {
        return fail(c, fn, "only for model exchange");
    }
    if (nx != (size_t)NX) {
        return fail(c, fn, "nx = %lu, but the model has %d states", (unsigned long)nx, NX);
    }
    if (x == NULL) {
        return fail(c, fn, "x is NULL");
    }
    for (i = 0; i < nx; i++) {
        if (!isfinite(x[i])) {
            return fail(c, fn, "state %s = %g is not finite", kg_state_names[i], x[i]);
        }
    }
    memcpy(c->x, x, sizeof c->x);
    return fmi2OK;
}

static fmi2Status state_vector(Component *c, const char *fn, const fmi2Real *p, size_t n, const char *what) {
    if (!check(c, fn, ME_AFTER_INIT | M(MODE_INITIALIZATION))) {
        return fmi2Error;
    }
    if (n != (size_t)NX) {
        return fail(c, fn, "%s = %lu, but the model has %d states", what, (unsigned long)n, NX);
    }
    if (p == NULL) {
        return fail(c, fn, "the array is NULL");
    }
    return fmi2OK;
}

fmi2Status fmi2GetDerivatives(fmi2Component comp, fmi2Real derivatives[], size_t nx) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2GetDerivatives";
    size_t i;
    if (state_vector(c, fn, derivatives, nx, "nx") != fmi2OK || !ensure_model(c, fn)) {
        return fmi2Error;
    }
    kg_rhs(&c->model, c->t, c->x, inputs(c), derivatives);
    for (i = 0; i < nx; i++) {
        if (!isfinite(derivatives[i])) {
            return fail(c, fn, "derivative of %s is not finite at t = %.17g", kg_state_names[i], c->t);
        }
    }
    return fmi2OK;
}

fmi2Status fmi2GetEventIndicators(fmi2Component comp, fmi2Real eventIndicators[], size_t ni) {
    Component *c = (Component *)comp;
    (void)eventIndicators;
    if (!check(c, "fmi2GetEventIndicators", ME_AFTER_INIT | M(MODE_INITIALIZATION))) {
        return fmi2Error;
    }
    if (ni != 0) {
        return fail(c, "fmi2GetEventIndicators", "ni = %lu, but the model has no event indicators",
                    (unsigned long)ni);
    }
    return fmi2OK;
}

fmi2Status fmi2GetContinuousStates(fmi2Component comp, fmi2Real x[], size_t nx) {
    Component *c = (Component *)comp;
    if (state_vector(c, "fmi2GetContinuousStates", x, nx, "nx") != fmi2OK) {
        return fmi2Error;
    }
    memcpy(x, c->x, sizeof c->x);
    return fmi2OK;
}

fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component comp, fmi2Real x_nominal[], size_t nx) {
    Component *c = (Component *)comp;
    size_t i;
    if (state_vector(c, "fmi2GetNominalsOfContinuousStates", x_nominal, nx, "nx") != fmi2OK) {
        return fmi2Error;
    }
    for (i = 0; i < nx; i++) {
        x_nominal[i] = 1.0;
    }
    return fmi2OK;
}

/* ---------------------------------------------------------------- co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives", "canInterpolateInputs");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr;
    (void)nvr;
    (void)order;
    (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives", "maxOutputDerivativeOrder");
}

fmi2Status fmi2DoStep(fmi2Component comp, fmi2Real currentCommunicationPoint, fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Component *c = (Component *)comp;
    const char *fn = "fmi2DoStep";
    double t0, t_end, slack;
    fmi2Status st;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (!check(c, fn, M(MODE_STEP_COMPLETE))) {
        return fmi2Error;
    }
    if (c->type != fmi2CoSimulation) {
        return fail(c, fn, "only for co-simulation");
    }
    if (!isfinite(currentCommunicationPoint) || !isfinite(communicationStepSize) ||
        communicationStepSize < 0.0) {
        return fail(c, fn, "bad communication point %g or step size %g (need finite, step >= 0)",
                    currentCommunicationPoint, communicationStepSize);
    }
    t0 = c->t;
    slack = 1e-9 * (fabs(t0) > 1.0 ? fabs(t0) : 1.0) +
            1e-6 * communicationStepSize; /* masters accumulate t0 + k h by addition */
    if (fabs(currentCommunicationPoint - t0) > slack) {
        return fail(c, fn, "currentCommunicationPoint %.17g is not the FMU's time %.17g", currentCommunicationPoint,
                    t0);
    }
    if (communicationStepSize == 0.0) {
        return fmi2OK;
    }
    if (!ensure_model(c, fn)) {
        return fmi2Error;
    }
    t_end = currentCommunicationPoint + communicationStepSize;
    memcpy(c->x_save, c->x, sizeof c->x);
    st = integrate(c, t_end, fn);
    if (st != fmi2OK) {
        /* Leave the last good communication point in place. */
        memcpy(c->x, c->x_save, sizeof c->x);
        c->t = t0;
        c->mode = MODE_ERROR;
        return st;
    }
    c->t = t_end;
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component comp) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2CancelStep", M(MODE_STEP_COMPLETE))) {
        return fmi2Error;
    }
    return fail(c, "fmi2CancelStep", "no step is pending: fmi2DoStep runs synchronously");
}

fmi2Status fmi2GetStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Status *value) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2GetStatus", M(MODE_STEP_COMPLETE) | M(MODE_ERROR) | M(MODE_TERMINATED))) {
        return fmi2Error;
    }
    if (value == NULL || s != fmi2DoStepStatus) {
        return fail(c, "fmi2GetStatus", "only fmi2DoStepStatus is available, into a non-NULL value");
    }
    *value = c->mode == MODE_ERROR ? fmi2Error : fmi2OK;
    return fmi2OK;
}

fmi2Status fmi2GetRealStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Real *value) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2GetRealStatus", M(MODE_STEP_COMPLETE) | M(MODE_ERROR) | M(MODE_TERMINATED))) {
        return fmi2Error;
    }
    if (value == NULL || s != fmi2LastSuccessfulTime) {
        return fail(c, "fmi2GetRealStatus", "only fmi2LastSuccessfulTime is available, into a non-NULL value");
    }
    *value = c->t;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Integer *value) {
    (void)s;
    (void)value;
    return fail((Component *)comp, "fmi2GetIntegerStatus", "no Integer status is defined");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component comp, const fmi2StatusKind s, fmi2Boolean *value) {
    Component *c = (Component *)comp;
    if (!check(c, "fmi2GetBooleanStatus", M(MODE_STEP_COMPLETE) | M(MODE_ERROR) | M(MODE_TERMINATED))) {
        return fmi2Error;
    }
    if (value == NULL || s != fmi2Terminated) {
        return fail(c, "fmi2GetBooleanStatus", "only fmi2Terminated is available, into a non-NULL value");
    }
    *value = fmi2False;
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component comp, const fmi2StatusKind s, fmi2String *value) {
    (void)s;
    (void)value;
    return fail((Component *)comp, "fmi2GetStringStatus", "no String status is defined (nothing is pending)");
}
