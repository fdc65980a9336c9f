/*
 * NativeIbvsController: a native FMI 2.0 co-simulation controller FMU written in plain C against
 * the standard FMI 2.0 headers, independent of wmr-fmu's Python slaves and of its runtime.
 *
 * It implements the published kinematic controller contract of wmr-fmu (README, "Published
 * controller contract"; the ports are listed in modelDescription.xml next to this file) with the
 * calibrated IBVS law (24) with frozen estimates φ̂_a = phi_a_initial_*, φ̂_b = phi_b_initial_*
 * (what wmr-fmu's BaselineController computes):
 *
 *   N̂_a = [[a1 c + a2 s, −a3 s + a4 c], [a5 c + a6 s, −a7 s + a8 c]],  N̂_b = [b1 c + b2 s, −b3 s + b4 c],
 *   ẑ = b1 x_b + b2 y_b + b3 c + b4 s + b5,    (c, s) = (cos θ, sin θ),
 *   [N̂_a − ½(y + y_d) N̂_b] τ_K = ẑ ẏ_d − α (y − y_d),    τ_K = (v_cmd, omega_cmd).
 *
 * Timing (direct feed-through): the outputs at a communication point are computed from the
 * inputs set at that point; fmi2DoStep holds that command for the step. When `visible` is false
 * the last command, image error and depth estimate of the last sample with `visible` true are
 * held; `visible` false when initialisation ends is fmi2Error (no measurement to start from).
 * The estimates never move (no adaptation): phi_a_* / phi_b_* report phi_*_initial_*,
 * projection_active is always false; the adaptation gains and bounds are only checked as the
 * baseline checks them (gains > 0, lower <= initial <= upper), so that the same parameter set is
 * accepted or rejected by both.
 *
 * FMI behaviour: every entry point checks its instance pointer and arguments and the FMI 2.0
 * state machine; a bad call returns fmi2Error with one logger message naming the function and
 * the fault (a NULL or foreign instance pointer cannot log and just returns fmi2Error). After an
 * error the instance refuses fmi2DoStep until fmi2Reset or fmi2SetFMUstate. Memory comes from
 * the host's allocateMemory/freeMemory and is all returned by fmi2FreeInstance /
 * fmi2FreeFMUstate. FMU states are copies of the instance's dynamic data; serialised states are
 * a versioned header plus that data (valid for this binary only, checked on de-serialisation).
 *
 * Build (tests/native_fmu_support.py, with -Wall -Wextra -Wpedantic -Werror):
 *   cc -std=c99 -O2 -fPIC -shared -ffp-contract=off -I<FMI 2.0 headers> ibvs_controller.c
 *      -o native_ibvs_controller.so -lm
 * (-ffp-contract=off: no fused multiply-add, so the arithmetic is the IEEE double arithmetic of
 * the Python reference, operation by operation.)
 */
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#define MODEL_GUID "{5a0d3c51-2f6e-4b8a-9c1d-7e3f0b6a4d21}"
#define INSTANCE_MAGIC 0x49425653u /* "IBVS" */
#define STATE_MAGIC 0x53544154u    /* "STAT" */
#define SERIAL_HEADER "NATIVE-IBVS-STATE-1"
#define MESSAGE_SIZE 1024

/* ------------------------------------------------------------------ variables (value refs) */
/* Real value references: parameters 0-41, inputs 42-52, outputs 53-71 (modelDescription.xml). */
enum {
    P_ALPHA = 0,
    P_GAIN_A = 1,
    P_GAIN_B = 2,
    P_PHI_A_INITIAL = 3, /* 8 */
    P_PHI_A_LOWER = 11,  /* 8 */
    P_PHI_A_UPPER = 19,  /* 8 */
    P_PHI_B_INITIAL = 27, /* 5 */
    P_PHI_B_LOWER = 32,  /* 5 */
    P_PHI_B_UPPER = 37,  /* 5 */
    I_U = 42,
    I_V,
    I_U_D,
    I_V_D,
    I_U_D_DOT,
    I_V_D_DOT,
    I_U_D_DDOT,
    I_V_D_DDOT,
    I_THETA,
    I_X_B,
    I_Y_B,
    O_V_CMD = 53,
    O_OMEGA_CMD,
    O_ERROR_U,
    O_ERROR_V,
    O_ERROR_NORM,
    O_DEPTH,
    O_PHI_A = 59, /* 8 */
    O_PHI_B = 67, /* 5 */
    N_REAL = 72
};
/* Boolean value references. */
enum { B_VISIBLE = 0, B_PROJECTION_ACTIVE = 1, N_BOOL = 2 };
#define N_OUTPUTS (N_REAL - O_V_CMD)

typedef enum { CAUSALITY_PARAMETER, CAUSALITY_INPUT, CAUSALITY_OUTPUT } Causality;

static const char *const REAL_NAMES[N_REAL] = {
    "alpha", "adaptation_gain_a", "adaptation_gain_b",
    "phi_a_initial_1", "phi_a_initial_2", "phi_a_initial_3", "phi_a_initial_4",
    "phi_a_initial_5", "phi_a_initial_6", "phi_a_initial_7", "phi_a_initial_8",
    "phi_a_lower_1", "phi_a_lower_2", "phi_a_lower_3", "phi_a_lower_4",
    "phi_a_lower_5", "phi_a_lower_6", "phi_a_lower_7", "phi_a_lower_8",
    "phi_a_upper_1", "phi_a_upper_2", "phi_a_upper_3", "phi_a_upper_4",
    "phi_a_upper_5", "phi_a_upper_6", "phi_a_upper_7", "phi_a_upper_8",
    "phi_b_initial_1", "phi_b_initial_2", "phi_b_initial_3", "phi_b_initial_4", "phi_b_initial_5",
    "phi_b_lower_1", "phi_b_lower_2", "phi_b_lower_3", "phi_b_lower_4", "phi_b_lower_5",
    "phi_b_upper_1", "phi_b_upper_2", "phi_b_upper_3", "phi_b_upper_4", "phi_b_upper_5",
    "u", "v", "u_d", "v_d", "u_d_dot", "v_d_dot", "u_d_ddot", "v_d_ddot", "theta", "x_b", "y_b",
    "v_cmd", "omega_cmd", "image_error_u", "image_error_v", "image_error_norm", "depth_estimate",
    "phi_a_1", "phi_a_2", "phi_a_3", "phi_a_4", "phi_a_5", "phi_a_6", "phi_a_7", "phi_a_8",
    "phi_b_1", "phi_b_2", "phi_b_3", "phi_b_4", "phi_b_5",
};
static const char *const BOOL_NAMES[N_BOOL] = {"visible", "projection_active"};

/* Parameter defaults: the contract's defaults (the paper's PCC settings: initial 0.8 φ, bounds
   [0.6 φ, 1.3 φ]), as exact as modelDescription.xml's start values. */
static const double PARAMETER_DEFAULTS[I_U] = {
    10.0, 10000.0, 10000.0,
    64.0, 0.0, 19.200000000000003, 0.0, 0.0, -64.00000000000004, 0.0, -19.20000000000001,
    48.0, 0.0, 14.399999999999999, 0.0, 0.0, -104.00000000000006, 0.0, -31.200000000000014,
    104.0, 0.0, 31.200000000000003, 0.0, 0.0, -48.00000000000002, 0.0, -14.400000000000006,
    0.0, 0.0, 0.0, 0.0, 2.4000000000000004,
    0.0, 0.0, 0.0, 0.0, 1.7999999999999998,
    0.0, 0.0, 0.0, 0.0, 3.9000000000000004,
};

static Causality real_causality(fmi2ValueReference vr) {
    if (vr < I_U) return CAUSALITY_PARAMETER;
    if (vr < O_V_CMD) return CAUSALITY_INPUT;
    return CAUSALITY_OUTPUT;
}

/* ------------------------------------------------------------------ instance */
typedef enum {
    PHASE_INSTANTIATED, /* after fmi2Instantiate / fmi2Reset */
    PHASE_INITIALIZATION,
    PHASE_STEPPING,
    PHASE_TERMINATED
} Phase;

/* Everything that an FMU state captures. */
typedef struct {
    double real[N_REAL];
    fmi2Boolean boolean[N_BOOL];
    double time;
    double start_time;
    int phase;
    int failed;           /* an fmi2Error happened: no fmi2DoStep until reset / state restored */
    int initialized;      /* fmi2ExitInitializationMode succeeded */
    int outputs_stale;    /* inputs changed or a step was taken: outputs recomputed when read */
    int initial_stale;    /* Initialization Mode: initial unknowns recomputed when read */
    double held[5];       /* v, ω, Δu, Δv, ẑ of the last sample with visible true */
} Dynamic;

typedef struct {
    unsigned magic;
    fmi2CallbackFunctions callbacks;
    char *name;
    int logging_on;
    unsigned categories; /* bit mask of CATEGORY_NAMES */
    Dynamic d;
} Instance;

typedef struct {
    unsigned magic;
    Dynamic d;
} SavedState;

static const char *const CATEGORY_NAMES[] = {"logStatusWarning", "logStatusDiscard",
                                             "logStatusError", "logStatusFatal", "logAll"};
#define N_CATEGORIES (sizeof CATEGORY_NAMES / sizeof CATEGORY_NAMES[0])
#define ALL_CATEGORIES ((1u << N_CATEGORIES) - 1u)

static const char *category_of(fmi2Status status) {
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static unsigned category_bit(const char *category) {
    for (size_t i = 0; i < N_CATEGORIES; i++)
        if (strcmp(category, CATEGORY_NAMES[i]) == 0) return 1u << i;
    return 0;
}

/* Log one message; errors always reach the host, other statuses only with logging on. */
static void logf_(Instance *inst, fmi2Status status, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 3, 4)))
#endif
    ;
static void logf_(Instance *inst, fmi2Status status, const char *fmt, ...) {
    if (inst->callbacks.logger == NULL) return;
    const char *category = category_of(status);
    if (status < fmi2Error) {
        if (!inst->logging_on) return;
        if (!(inst->categories & (category_bit(category) | category_bit("logAll")))) return;
    }
    char message[MESSAGE_SIZE];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    /* "%s": the message is data, never a format (the logger is printf-like) */
    inst->callbacks.logger(inst->callbacks.componentEnvironment, inst->name, status, category,
                           "%s", message);
}

/* An instance pointer from the host, or NULL when it is not one of ours. */
static Instance *instance_of(fmi2Component c) {
    Instance *inst = (Instance *)c;
    if (inst == NULL || inst->magic != INSTANCE_MAGIC) return NULL;
    return inst;
}

/* fmi2Error with a message, marking the instance failed. */
static fmi2Status fail(Instance *inst, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
static fmi2Status fail(Instance *inst, const char *fmt, ...) {
    char message[MESSAGE_SIZE];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    inst->d.failed = 1;
    logf_(inst, fmi2Error, "%s", message);
    return fmi2Error;
}

/* fmi2Error for a call that is not allowed now (the instance stays usable). */
static fmi2Status refuse(Instance *inst, const char *fmt, ...)
#if defined(__GNUC__)
    __attribute__((format(printf, 2, 3)))
#endif
    ;
static fmi2Status refuse(Instance *inst, const char *fmt, ...) {
    char message[MESSAGE_SIZE];
    va_list args;
    va_start(args, fmt);
    vsnprintf(message, sizeof message, fmt, args);
    va_end(args);
    logf_(inst, fmi2Error, "%s", message);
    return fmi2Error;
}

static const char *phase_name(int phase) {
    switch (phase) {
    case PHASE_INSTANTIATED: return "instantiated";
    case PHASE_INITIALIZATION: return "Initialization Mode";
    case PHASE_STEPPING: return "stepping";
    case PHASE_TERMINATED: return "terminated";
    default: return "unknown";
    }
}

static void reset_dynamic(Dynamic *d) {
    memset(d, 0, sizeof *d);
    memcpy(d->real, PARAMETER_DEFAULTS, sizeof PARAMETER_DEFAULTS);
    d->boolean[B_VISIBLE] = fmi2True;
    d->boolean[B_PROJECTION_ACTIVE] = fmi2False;
    d->phase = PHASE_INSTANTIATED;
}

/* ------------------------------------------------------------------ the law */
/* Relative determinant below which N̂_a − ½(y + y_d) N̂_b counts as singular (as the baseline). */
#define SINGULAR_TOLERANCE 1e-9

/* τ_K = (v, ω) and ẑ of (24) with the frozen estimates. 0 on success; otherwise a message. */
static int ibvs_command(const double *r, double *v, double *w, double *z_hat, char *why,
                        size_t why_size) {
    const double *a = r + P_PHI_A_INITIAL, *b = r + P_PHI_B_INITIAL;
    const double alpha = r[P_ALPHA];
    const double y0 = r[I_U], y1 = r[I_V], yd0 = r[I_U_D], yd1 = r[I_V_D];
    const double theta = r[I_THETA], xb = r[I_X_B], yb = r[I_Y_B];
    const double c = cos(theta), s = sin(theta);
    const double na11 = a[0] * c + a[1] * s;
    const double na12 = -a[2] * s + a[3] * c;
    const double na21 = a[4] * c + a[5] * s;
    const double na22 = -a[6] * s + a[7] * c;
    const double nb1 = b[0] * c + b[1] * s;
    const double nb2 = -b[2] * s + b[3] * c;
    const double z = b[0] * xb + b[1] * yb + b[2] * c + b[3] * s + b[4];
    const double mu = 0.5 * (y0 + yd0);
    const double mv = 0.5 * (y1 + yd1);
    const double rhs1 = z * r[I_U_D_DOT] - alpha * (y0 - yd0);
    const double rhs2 = z * r[I_V_D_DOT] - alpha * (y1 - yd1);
    const double m11 = na11 - mu * nb1, m12 = na12 - mu * nb2;
    const double m21 = na21 - mv * nb1, m22 = na22 - mv * nb2;
    const double det = m11 * m22 - m12 * m21;
    const double scale = m11 * m11 + m12 * m12 + m21 * m21 + m22 * m22;
    if (!(fabs(det) > SINGULAR_TOLERANCE * scale) || !isfinite(det)) {
        snprintf(why, why_size,
                 "estimated interaction matrix N_a - (y + y_d)/2 N_b of (24) is singular "
                 "(det = %.6g, entries [[%.6g, %.6g], [%.6g, %.6g]])",
                 det, m11, m12, m21, m22);
        return -1;
    }
    const double inv = 1.0 / det;
    *v = (m22 * rhs1 - m12 * rhs2) * inv;
    *w = (m11 * rhs2 - m21 * rhs1) * inv;
    *z_hat = z;
    return 0;
}

/* The first non-finite Real among [first, last), or -1. */
static int first_non_finite(const Dynamic *d, int first, int last) {
    for (int i = first; i < last; i++)
        if (!isfinite(d->real[i])) return i;
    return -1;
}

/* The parameter checks of the baseline (same parameter sets accepted). 0 or a message. */
static int check_parameters(const Dynamic *d, char *why, size_t n) {
    const double *r = d->real;
    int bad = first_non_finite(d, 0, I_U);
    if (bad >= 0) {
        snprintf(why, n, "parameter '%s' is %g; it must be finite", REAL_NAMES[bad], r[bad]);
        return -1;
    }
    static const int positive[] = {P_ALPHA, P_GAIN_A, P_GAIN_B};
    for (size_t i = 0; i < 3; i++) {
        if (!(r[positive[i]] > 0.0)) {
            snprintf(why, n, "invalid value: %s must be > 0, got %.17g", REAL_NAMES[positive[i]],
                     r[positive[i]]);
            return -1;
        }
    }
    static const struct { const char *vector; int count, initial, lower, upper; } vectors[] = {
        {"phi_a", 8, P_PHI_A_INITIAL, P_PHI_A_LOWER, P_PHI_A_UPPER},
        {"phi_b", 5, P_PHI_B_INITIAL, P_PHI_B_LOWER, P_PHI_B_UPPER},
    };
    for (size_t k = 0; k < 2; k++) {
        for (int i = 0; i < vectors[k].count; i++) {
            double lo = r[vectors[k].lower + i], hi = r[vectors[k].upper + i];
            if (lo > hi) {
                snprintf(why, n, "invalid value: %s_lower_%d = %.17g is above %s_upper_%d = %.17g",
                         vectors[k].vector, i + 1, lo, vectors[k].vector, i + 1, hi);
                return -1;
            }
        }
        for (int i = 0; i < vectors[k].count; i++) {
            double x = r[vectors[k].initial + i];
            double lo = r[vectors[k].lower + i], hi = r[vectors[k].upper + i];
            if (!(lo <= x && x <= hi)) {
                snprintf(why, n,
                         "invalid value: %s_initial_%d = %.17g is outside its bounds [%.17g, %.17g]",
                         vectors[k].vector, i + 1, x, lo, hi);
                return -1;
            }
        }
    }
    return 0;
}

/* Compute every output from the current inputs (or the held sample when visible is false).
   On failure the outputs keep their previous values and `why` says what failed. */
static int compute_outputs(Dynamic *d, char *why, size_t n) {
    double out[N_OUTPUTS];
    if (d->boolean[B_VISIBLE]) {
        double v, w, z;
        if (ibvs_command(d->real, &v, &w, &z, why, n) != 0) return -1;
        out[0] = v;
        out[1] = w;
        out[2] = d->real[I_U] - d->real[I_U_D];
        out[3] = d->real[I_V] - d->real[I_V_D];
        out[5] = z;
    } else {
        out[0] = d->held[0];
        out[1] = d->held[1];
        out[2] = d->held[2];
        out[3] = d->held[3];
        out[5] = d->held[4];
    }
    out[4] = hypot(out[2], out[3]);
    for (int i = 0; i < 8; i++) out[O_PHI_A - O_V_CMD + i] = d->real[P_PHI_A_INITIAL + i];
    for (int i = 0; i < 5; i++) out[O_PHI_B - O_V_CMD + i] = d->real[P_PHI_B_INITIAL + i];
    for (int i = 0; i < N_OUTPUTS; i++) {
        if (!isfinite(out[i])) {
            snprintf(why, n,
                     "the model produced a non-finite output '%s' = %g; outputs keep their "
                     "previous values",
                     REAL_NAMES[O_V_CMD + i], out[i]);
            return -1;
        }
    }
    memcpy(d->real + O_V_CMD, out, sizeof out);
    d->boolean[B_PROJECTION_ACTIVE] = fmi2False; /* no adaptation: no bound is ever active */
    return 0;
}

/* Bring outputs up to date before a get. fmi2OK, or fmi2Error after logging why. */
static fmi2Status refresh_outputs(Instance *inst, const char *function) {
    Dynamic *d = &inst->d;
    char why[MESSAGE_SIZE / 2];
    if (d->phase == PHASE_INITIALIZATION && d->initial_stale) {
        /* initial unknowns from the parameters and inputs set so far; a failure is reported by
           fmi2ExitInitializationMode, here the outputs just keep their values */
        d->initial_stale = 0;
        if (!d->failed && check_parameters(d, why, sizeof why) == 0 &&
            first_non_finite(d, I_U, O_V_CMD) < 0 && d->boolean[B_VISIBLE])
            (void)compute_outputs(d, why, sizeof why);
        return fmi2OK;
    }
    if (!d->outputs_stale) return fmi2OK;
    d->outputs_stale = 0;
    if (d->failed || !d->initialized) return fmi2OK;
    if (first_non_finite(d, I_U, O_V_CMD) >= 0) return fmi2OK; /* reported by the next doStep */
    if (compute_outputs(d, why, sizeof why) != 0)
        return fail(inst, "%s at t=%.17g: computing outputs: invalid value: %s", function, d->time,
                    why);
    return fmi2OK;
}

/* ------------------------------------------------------------------ inquiry, instantiation */
const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    (void)fmuResourceLocation; /* no resources */
    (void)visible;
    if (functions == NULL || functions->logger == NULL) return NULL; /* nobody to tell */
    /* a stack instance only for messages before the real one exists */
    Instance early;
    memset(&early, 0, sizeof early);
    early.callbacks = *functions;
    early.name = (char *)(instanceName != NULL ? instanceName : "?");
    if (instanceName == NULL || instanceName[0] == '\0') {
        logf_(&early, fmi2Error, "fmi2Instantiate: instanceName is missing or empty");
        return NULL;
    }
    if (functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        logf_(&early, fmi2Error,
              "fmi2Instantiate: allocateMemory and freeMemory callbacks are required");
        return NULL;
    }
    if (fmuType != fmi2CoSimulation) {
        logf_(&early, fmi2Error,
              "fmi2Instantiate: NativeIbvsController is a co-simulation FMU only (fmuType %d)",
              (int)fmuType);
        return NULL;
    }
    if (fmuGUID == NULL || strcmp(fmuGUID, MODEL_GUID) != 0) {
        logf_(&early, fmi2Error, "fmi2Instantiate: GUID %s does not match this FMU's %s",
              fmuGUID != NULL ? fmuGUID : "(null)", MODEL_GUID);
        return NULL;
    }
    Instance *inst = (Instance *)functions->allocateMemory(1, sizeof(Instance));
    if (inst == NULL) {
        logf_(&early, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memset(inst, 0, sizeof *inst);
    size_t length = strlen(instanceName) + 1;
    inst->name = (char *)functions->allocateMemory(length, 1);
    if (inst->name == NULL) {
        functions->freeMemory(inst);
        logf_(&early, fmi2Error, "fmi2Instantiate: out of memory");
        return NULL;
    }
    memcpy(inst->name, instanceName, length);
    inst->callbacks = *functions;
    inst->logging_on = loggingOn ? 1 : 0;
    inst->categories = ALL_CATEGORIES;
    inst->magic = INSTANCE_MAGIC;
    reset_dynamic(&inst->d);
    logf_(inst, fmi2OK, "fmi2Instantiate: NativeIbvsController instance '%s'", inst->name);
    return inst;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return;
    fmi2CallbackFreeMemory free_memory = inst->callbacks.freeMemory;
    inst->magic = 0; /* a later call with this pointer is not mistaken for a live instance */
    free_memory(inst->name);
    free_memory(inst);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (nCategories > 0 && categories == NULL)
        return refuse(inst, "fmi2SetDebugLogging: %zu categories but no array", nCategories);
    unsigned mask = 0;
    for (size_t i = 0; i < nCategories; i++) {
        unsigned bit = categories[i] != NULL ? category_bit(categories[i]) : 0;
        if (bit == 0)
            return refuse(inst, "fmi2SetDebugLogging: unknown log category '%s'",
                          categories[i] != NULL ? categories[i] : "(null)");
        mask |= bit;
    }
    inst->logging_on = loggingOn ? 1 : 0;
    inst->categories = nCategories == 0 ? ALL_CATEGORIES : mask;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined,
                               fmi2Real stopTime) {
    (void)toleranceDefined;
    (void)tolerance;
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (inst->d.phase != PHASE_INSTANTIATED)
        return refuse(inst, "fmi2SetupExperiment: not allowed when %s", phase_name(inst->d.phase));
    if (!isfinite(startTime))
        return refuse(inst, "fmi2SetupExperiment: startTime %g is not finite", startTime);
    if (stopTimeDefined && !(stopTime >= startTime))
        return refuse(inst, "fmi2SetupExperiment: stopTime %.17g is before startTime %.17g",
                      stopTime, startTime);
    inst->d.start_time = startTime;
    inst->d.time = startTime;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (inst->d.phase != PHASE_INSTANTIATED)
        return refuse(inst, "fmi2EnterInitializationMode: not allowed when %s",
                      phase_name(inst->d.phase));
    inst->d.phase = PHASE_INITIALIZATION;
    inst->d.failed = 0;
    inst->d.initial_stale = 1;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    Dynamic *d = &inst->d;
    if (d->phase != PHASE_INITIALIZATION)
        return refuse(inst, "fmi2ExitInitializationMode: not in Initialization Mode (%s)",
                      phase_name(d->phase));
    d->phase = PHASE_STEPPING;
    d->initial_stale = 0;
    char why[MESSAGE_SIZE / 2];
    if (check_parameters(d, why, sizeof why) != 0)
        return fail(inst, "initialization failed: %s", why);
    if (!d->boolean[B_VISIBLE])
        return fail(inst,
                    "initialization failed: invalid value: no measurement at the start (t = %g s): "
                    "input 'visible' is false, the camera does not see the feature point, so "
                    "there is no image point to compute a first command from",
                    d->time);
    int bad = first_non_finite(d, I_U, O_V_CMD);
    if (bad >= 0)
        return fail(inst, "initialization failed: input '%s' is %g; it must be finite",
                    REAL_NAMES[bad], d->real[bad]);
    memset(d->held, 0, sizeof d->held);
    if (compute_outputs(d, why, sizeof why) != 0)
        return fail(inst, "initialization failed: invalid value: %s", why);
    d->initialized = 1;
    d->outputs_stale = 0;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (inst->d.phase != PHASE_STEPPING && inst->d.phase != PHASE_INITIALIZATION)
        return refuse(inst, "fmi2Terminate: not allowed when %s", phase_name(inst->d.phase));
    inst->d.phase = PHASE_TERMINATED;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    reset_dynamic(&inst->d);
    return fmi2OK;
}

/* ------------------------------------------------------------------ get / set */
static fmi2Status check_refs(Instance *inst, const char *function, const fmi2ValueReference vr[],
                             size_t nvr, const void *values, size_t count) {
    if (nvr > 0 && (vr == NULL || values == NULL))
        return refuse(inst, "%s: NULL value reference or value array for %zu values", function,
                      nvr);
    for (size_t i = 0; i < nvr; i++)
        if (vr[i] >= count)
            return refuse(inst, "%s: value reference %u is not a variable of this type", function,
                          (unsigned)vr[i]);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (check_refs(inst, "fmi2GetReal", vr, nvr, value, N_REAL) != fmi2OK) return fmi2Error;
    fmi2Status status = refresh_outputs(inst, "fmi2GetReal");
    for (size_t i = 0; i < nvr; i++) value[i] = inst->d.real[vr[i]];
    return status;
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (check_refs(inst, "fmi2GetBoolean", vr, nvr, value, N_BOOL) != fmi2OK) return fmi2Error;
    fmi2Status status = refresh_outputs(inst, "fmi2GetBoolean");
    for (size_t i = 0; i < nvr; i++) value[i] = inst->d.boolean[vr[i]];
    return status;
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return check_refs(inst, "fmi2GetInteger", vr, nvr, value, 0);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return check_refs(inst, "fmi2GetString", vr, nvr, value, 0);
}

/* Whether a variable of this causality may be set now; fmi2OK or fmi2Error (logged). */
static fmi2Status settable(Instance *inst, const char *function, const char *name,
                           Causality causality) {
    int phase = inst->d.phase;
    if (causality == CAUSALITY_OUTPUT)
        return refuse(inst, "%s: '%s' is an output and cannot be set", function, name);
    if (causality == CAUSALITY_PARAMETER && phase != PHASE_INSTANTIATED &&
        phase != PHASE_INITIALIZATION)
        return refuse(inst, "%s: parameter '%s' is fixed after initialization", function, name);
    if (phase == PHASE_TERMINATED)
        return refuse(inst, "%s: '%s' cannot be set after fmi2Terminate", function, name);
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (check_refs(inst, "fmi2SetReal", vr, nvr, value, N_REAL) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++)  /* all or nothing */
        if (settable(inst, "fmi2SetReal", REAL_NAMES[vr[i]], real_causality(vr[i])) != fmi2OK)
            return fmi2Error;
    for (size_t i = 0; i < nvr; i++) inst->d.real[vr[i]] = value[i];
    if (nvr > 0) {
        inst->d.outputs_stale = 1;
        inst->d.initial_stale = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (check_refs(inst, "fmi2SetBoolean", vr, nvr, value, N_BOOL) != fmi2OK) return fmi2Error;
    for (size_t i = 0; i < nvr; i++) {
        Causality causality = vr[i] == B_VISIBLE ? CAUSALITY_INPUT : CAUSALITY_OUTPUT;
        if (settable(inst, "fmi2SetBoolean", BOOL_NAMES[vr[i]], causality) != fmi2OK)
            return fmi2Error;
    }
    for (size_t i = 0; i < nvr; i++) inst->d.boolean[vr[i]] = value[i] ? fmi2True : fmi2False;
    if (nvr > 0) {
        inst->d.outputs_stale = 1;
        inst->d.initial_stale = 1;
    }
    return fmi2OK;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return check_refs(inst, "fmi2SetInteger", vr, nvr, value, 0);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return check_refs(inst, "fmi2SetString", vr, nvr, value, 0);
}

/* ------------------------------------------------------------------ FMU state */
static SavedState *saved_of(fmi2FMUstate s) {
    SavedState *saved = (SavedState *)s;
    return saved != NULL && saved->magic == STATE_MAGIC ? saved : NULL;
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL) return refuse(inst, "fmi2GetFMUstate: FMUstate pointer is NULL");
    SavedState *saved = saved_of(*FMUstate); /* FMI 2.0: a given state is overwritten */
    if (saved == NULL) {
        saved = (SavedState *)inst->callbacks.allocateMemory(1, sizeof(SavedState));
        if (saved == NULL) return refuse(inst, "fmi2GetFMUstate: out of memory");
        saved->magic = STATE_MAGIC;
    }
    saved->d = inst->d;
    *FMUstate = saved;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    SavedState *saved = saved_of(FMUstate);
    if (saved == NULL)
        return refuse(inst, "fmi2SetFMUstate: not a state of NativeIbvsController (NULL or freed)");
    inst->d = saved->d;
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (FMUstate == NULL) return refuse(inst, "fmi2FreeFMUstate: FMUstate pointer is NULL");
    if (*FMUstate == NULL) return fmi2OK;
    SavedState *saved = saved_of(*FMUstate);
    if (saved == NULL)
        return refuse(inst, "fmi2FreeFMUstate: not a state of NativeIbvsController");
    saved->magic = 0;
    inst->callbacks.freeMemory(saved);
    *FMUstate = NULL;
    return fmi2OK;
}

#define SERIAL_SIZE (sizeof SERIAL_HEADER + sizeof(size_t) + sizeof(Dynamic))

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate FMUstate, size_t *size) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (saved_of(FMUstate) == NULL || size == NULL)
        return refuse(inst, "fmi2SerializedFMUstateSize: invalid state or size pointer");
    *size = SERIAL_SIZE;
    return fmi2OK;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate FMUstate, fmi2Byte serialized[],
                                 size_t size) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    SavedState *saved = saved_of(FMUstate);
    if (saved == NULL || serialized == NULL)
        return refuse(inst, "fmi2SerializeFMUstate: invalid state or buffer");
    if (size < SERIAL_SIZE)
        return refuse(inst, "fmi2SerializeFMUstate: buffer of %zu bytes, %zu needed", size,
                      (size_t)SERIAL_SIZE);
    size_t payload = sizeof(Dynamic);
    memcpy(serialized, SERIAL_HEADER, sizeof SERIAL_HEADER);
    memcpy(serialized + sizeof SERIAL_HEADER, &payload, sizeof payload);
    memcpy(serialized + sizeof SERIAL_HEADER + sizeof payload, &saved->d, payload);
    return fmi2OK;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *FMUstate) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (serialized == NULL || FMUstate == NULL)
        return refuse(inst, "fmi2DeSerializeFMUstate: NULL buffer or state pointer");
    size_t payload = 0;
    if (size != SERIAL_SIZE || memcmp(serialized, SERIAL_HEADER, sizeof SERIAL_HEADER) != 0)
        return refuse(inst, "fmi2DeSerializeFMUstate: not a serialised NativeIbvsController state "
                            "(%zu bytes)", size);
    memcpy(&payload, serialized + sizeof SERIAL_HEADER, sizeof payload);
    if (payload != sizeof(Dynamic))
        return refuse(inst, "fmi2DeSerializeFMUstate: state from another build (%zu bytes of "
                            "data, this build has %zu)", payload, sizeof(Dynamic));
    Dynamic d;
    memcpy(&d, serialized + sizeof SERIAL_HEADER + sizeof payload, sizeof d);
    if (d.phase < PHASE_INSTANTIATED || d.phase > PHASE_TERMINATED)
        return refuse(inst, "fmi2DeSerializeFMUstate: corrupt state (phase %d)", d.phase);
    SavedState *saved = saved_of(*FMUstate);
    if (saved == NULL) {
        saved = (SavedState *)inst->callbacks.allocateMemory(1, sizeof(SavedState));
        if (saved == NULL) return refuse(inst, "fmi2DeSerializeFMUstate: out of memory");
        saved->magic = STATE_MAGIC;
    }
    saved->d = d;
    *FMUstate = saved;
    return fmi2OK;
}

/* ------------------------------------------------------------------ not provided */
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference vUnknown_ref[],
                                        size_t nUnknown, const fmi2ValueReference vKnown_ref[],
                                        size_t nKnown, const fmi2Real dvKnown[],
                                        fmi2Real dvUnknown[]) {
    (void)vUnknown_ref, (void)nUnknown, (void)vKnown_ref, (void)nKnown, (void)dvKnown,
        (void)dvUnknown;
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return refuse(inst, "fmi2GetDirectionalDerivative: not provided "
                        "(providesDirectionalDerivative=false)");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return refuse(inst, "fmi2SetRealInputDerivatives: not provided (canInterpolateInputs=false)");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[], fmi2Real value[]) {
    (void)vr, (void)nvr, (void)order, (void)value;
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return refuse(inst, "fmi2GetRealOutputDerivatives: not provided (maxOutputDerivativeOrder=0)");
}

/* ------------------------------------------------------------------ stepping */
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    Dynamic *d = &inst->d;
    const double t = currentCommunicationPoint;
    if (d->phase != PHASE_STEPPING)
        return refuse(inst, "fmi2DoStep: not allowed when %s", phase_name(d->phase));
    if (d->failed)
        return refuse(inst, "doStep at t=%.17g: the instance is in an error state; call fmi2Reset "
                            "or restore a saved FMU state", t);
    if (!d->initialized)
        return refuse(inst, "doStep called before initialization completed");
    if (!(communicationStepSize > 0.0 && isfinite(communicationStepSize)))
        return fail(inst, "doStep at t=%.17g: communication step size must be > 0, got %g", t,
                    communicationStepSize);
    if (!isfinite(t))
        return fail(inst, "doStep: communication point %g is not finite", t);
    int bad = first_non_finite(d, I_U, O_V_CMD);
    if (bad >= 0)
        return fail(inst, "doStep at t=%.17g: input '%s' is %g; it must be finite", t,
                    REAL_NAMES[bad], d->real[bad]);
    if (d->boolean[B_VISIBLE]) {
        /* this sample's command, held over the step (and through samples without a measurement) */
        double v, w, z;
        char why[MESSAGE_SIZE / 2];
        if (ibvs_command(d->real, &v, &w, &z, why, sizeof why) != 0)
            return fail(inst, "doStep at t=%.17g: invalid value: %s", t, why);
        d->held[0] = v;
        d->held[1] = w;
        d->held[2] = d->real[I_U] - d->real[I_U_D];
        d->held[3] = d->real[I_V] - d->real[I_V_D];
        d->held[4] = z;
    }
    d->time = t + communicationStepSize;
    d->outputs_stale = 1; /* recomputed from the next inputs when read */
    return fmi2OK;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    return refuse(inst, "fmi2CancelStep: fmi2DoStep never runs asynchronously here");
}

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    (void)value;
    return refuse(inst, "fmi2GetStatus: status kind %d not available (no asynchronous steps)",
                  (int)s);
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (value == NULL) return refuse(inst, "fmi2GetRealStatus: value pointer is NULL");
    if (s != fmi2LastSuccessfulTime)
        return refuse(inst, "fmi2GetRealStatus: status kind %d not available", (int)s);
    *value = inst->d.time;
    return fmi2OK;
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    (void)value;
    return refuse(inst, "fmi2GetIntegerStatus: status kind %d not available", (int)s);
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    if (value == NULL) return refuse(inst, "fmi2GetBooleanStatus: value pointer is NULL");
    if (s != fmi2Terminated)
        return refuse(inst, "fmi2GetBooleanStatus: status kind %d not available", (int)s);
    *value = fmi2False; /* the FMU never asks to end the simulation */
    return fmi2OK;
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value) {
    Instance *inst = instance_of(c);
    if (inst == NULL) return fmi2Error;
    (void)value;
    return refuse(inst, "fmi2GetStringStatus: status kind %d not available", (int)s);
}
