/*
 * fmi3_host: a minimal, plain C FMI 3.0 host (Co-Simulation and Model Exchange; no FMPy).
 *
 * What a non-Python tool does with an FMI 3 FMU: dlopen the binary, look up the standard FMI 3.0
 * functions (types from the standard's fmi3FunctionTypes.h), instantiate, set parameters and
 * inputs, initialise, then step (fmi3DoStep) or integrate (explicit Euler over the Model
 * Exchange functions) at a fixed step, reading outputs.
 *
 * usage: fmi3_host MODE BINARY RESOURCE_PATH TOKEN START STEP NSTEPS [ASSIGNMENT ...] out=OUT,...
 *   MODE           cs     Co-Simulation: fmi3DoStep per step
 *                  me     Model Exchange: explicit Euler, x += STEP * der(x), with fmi3SetTime,
 *                         fmi3SetContinuousStates, fmi3CompletedIntegratorStep; the event
 *                         indicators after each step on stderr (no event handling)
 *                  state  cs, and after NSTEPS/2 steps: fmi3GetFMUState, serialize, go on to
 *                         NSTEPS, deserialize, fmi3SetFMUState, and the second half again
 *                         (its rows printed twice)
 *                  probe  instantiate Co-Simulation and call functions that must fail
 *                         (Model Exchange ones, unsupported ones); prints "name status" lines
 *   ASSIGNMENT     f:VR=X (Float64), i:VR=X (Int32), I:VR=X (Int64), U:VR=X (UInt64), b:VR=0|1,
 *                  s:VR=TEXT; set before fmi3EnterInitializationMode
 *   OUT            f:VR (Float64), i:VR (Int32), I:VR, U:VR, b:VR, s:VR (String); one CSV row
 *                  time,value,... (%.17g) after initialisation and after every step, on stdout
 * On stderr: every logged message "[status category] message", "terminateSimulation at T",
 * "NAME returned STATUS" for a failing call. Exit status: 0 on success, 1 on usage errors, 2 if
 * a call returns fmi3Error or worse or an instance is NULL. Instances are always freed.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3FunctionTypes.h"

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    (void)env;
    fprintf(stderr, "[%d %s] %s\n", (int)status, category ? category : "", message ? message : "");
}

static void *library;

static void *symbol(const char *name)
{
    void *s = dlsym(library, name);
    if (s == NULL) {
        fprintf(stderr, "fmi3_host: %s not found: %s\n", name, dlerror());
        exit(1);
    }
    return s;
}
#define FMI(name) static name##TYPE *name; name = (name##TYPE *)symbol(#name)

typedef struct {
    char kind;
    fmi3ValueReference vr;
} Out;

static fmi3Instance c;
static Out outs[64];
static size_t n_outs;
static int failed;

static int check(const char *name, fmi3Status status)
{
    if (status > fmi3Warning) {
        fprintf(stderr, "%s returned %d\n", name, (int)status);
        failed = 1;
    }
    return !failed;
}
#define CALL(name, ...) check(#name, name(__VA_ARGS__))

static void print_row(double t)
{
    printf("%.17g", t);
    for (size_t i = 0; i < n_outs && !failed; i++) {
        FMI(fmi3GetFloat64); FMI(fmi3GetInt32); FMI(fmi3GetInt64); FMI(fmi3GetUInt64);
        FMI(fmi3GetBoolean); FMI(fmi3GetString);
        const fmi3ValueReference *vr = &outs[i].vr;
        switch (outs[i].kind) {
        case 'f': { fmi3Float64 v = 0; if (CALL(fmi3GetFloat64, c, vr, 1, &v, 1)) printf(",%.17g", v); break; }
        case 'i': { fmi3Int32 v = 0; if (CALL(fmi3GetInt32, c, vr, 1, &v, 1)) printf(",%d", v); break; }
        case 'I': { fmi3Int64 v = 0; if (CALL(fmi3GetInt64, c, vr, 1, &v, 1)) printf(",%lld", (long long)v); break; }
        case 'U': { fmi3UInt64 v = 0; if (CALL(fmi3GetUInt64, c, vr, 1, &v, 1)) printf(",%llu", (unsigned long long)v); break; }
        case 'b': { fmi3Boolean v = 0; if (CALL(fmi3GetBoolean, c, vr, 1, &v, 1)) printf(",%d", (int)v); break; }
        default: { fmi3String v = NULL; if (CALL(fmi3GetString, c, vr, 1, &v, 1)) printf(",%s", v); break; }
        }
    }
    printf("\n");
}

/* Co-Simulation steps first..last-1 (communication points start + k * step); 0 at the end, 1
   when the FMU asked to terminate */
static int co_simulate(double start, double step, long first, long last)
{
    FMI(fmi3DoStep);
    for (long k = first; k < last && !failed; k++) {
        fmi3Boolean event = 1, terminate = 1, early = 1;
        fmi3Float64 reached = -1;
        double t = start + (double)k * step;
        fmi3Status status = fmi3DoStep(c, t, step, fmi3False, &event, &terminate, &early, &reached);
        fprintf(stderr, "step %ld: status %d event %d early %d lastSuccessfulTime %.17g\n", k,
                (int)status, (int)event, (int)early, reached);
        if (!check("fmi3DoStep", status)) break;
        print_row(start + (double)(k + 1) * step);
        if (terminate) {
            fprintf(stderr, "terminateSimulation at %.17g\n", reached);
            return 1;
        }
    }
    return 0;
}

static void probe(void)
{
    FMI(fmi3GetNumberOfContinuousStates); FMI(fmi3GetClock); FMI(fmi3GetBinary);
    FMI(fmi3GetDirectionalDerivative); FMI(fmi3SetTime); FMI(fmi3EvaluateDiscreteStates);
    FMI(fmi3InstantiateScheduledExecution); FMI(fmi3GetFloat64); FMI(fmi3GetFloat32);
    size_t n = 0;
    fmi3ValueReference vr = 0;
    fmi3Clock clock = 0;
    size_t size = 0;
    fmi3Binary binary = NULL;
    fmi3Float64 seed = 1, sensitivity = 0, value[4];
    fmi3Float32 single = 0;
    printf("fmi3GetNumberOfContinuousStates %d\n", (int)fmi3GetNumberOfContinuousStates(c, &n));
    printf("fmi3SetTime %d\n", (int)fmi3SetTime(c, 0.5));
    printf("fmi3GetClock %d\n", (int)fmi3GetClock(c, &vr, 1, &clock));
    printf("fmi3GetBinary %d\n", (int)fmi3GetBinary(c, &vr, 1, &size, &binary, 1));
    printf("fmi3GetDirectionalDerivative %d\n",
           (int)fmi3GetDirectionalDerivative(c, &vr, 1, &vr, 1, &seed, 1, &sensitivity, 1));
    printf("fmi3EvaluateDiscreteStates %d\n", (int)fmi3EvaluateDiscreteStates(c));
    printf("fmi3GetFloat32 %d\n", (int)fmi3GetFloat32(c, &vr, 1, &single, 1));
    printf("fmi3GetFloat64(nValues=2) %d\n", (int)fmi3GetFloat64(c, &vr, 1, value, 2));
    printf("fmi3InstantiateScheduledExecution %s\n",
           fmi3InstantiateScheduledExecution("se", "", "", 0, 0, NULL, logger, NULL, NULL, NULL)
               ? "instance" : "NULL");
}

int main(int argc, char **argv)
{
    if (argc < 8) {
        fprintf(stderr, "usage: %s cs|me|state|probe BINARY RESOURCE_PATH TOKEN START STEP NSTEPS "
                        "[ASSIGNMENT ...] out=OUT,...\n", argv[0]);
        return 1;
    }
    const char *mode = argv[1], *binary = argv[2], *resources = argv[3], *token = argv[4];
    double start = strtod(argv[5], NULL), step = strtod(argv[6], NULL);
    long nsteps = strtol(argv[7], NULL, 10);
    int me = strcmp(mode, "me") == 0;

    library = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "fmi3_host: dlopen failed: %s\n", dlerror());
        return 1;
    }
    FMI(fmi3InstantiateCoSimulation); FMI(fmi3InstantiateModelExchange); FMI(fmi3FreeInstance);
    FMI(fmi3EnterInitializationMode); FMI(fmi3ExitInitializationMode); FMI(fmi3Terminate);
    FMI(fmi3SetFloat64); FMI(fmi3SetInt32); FMI(fmi3SetInt64); FMI(fmi3SetUInt64);
    FMI(fmi3SetBoolean); FMI(fmi3SetString); FMI(fmi3GetVersion);
    if (strcmp(fmi3GetVersion(), "3.0") != 0) {
        fprintf(stderr, "fmi3_host: fmi3GetVersion is %s\n", fmi3GetVersion());
        return 1;
    }
    if (me)
        c = fmi3InstantiateModelExchange("c_host", token, resources, fmi3False, fmi3False, NULL,
                                         logger);
    else
        c = fmi3InstantiateCoSimulation("c_host", token, resources, fmi3False, fmi3False,
                                        fmi3False, fmi3False, NULL, 0, NULL, logger, NULL);
    if (c == NULL) {
        fprintf(stderr, "fmi3_host: fmi3Instantiate%s returned NULL\n",
                me ? "ModelExchange" : "CoSimulation");
        return 2;
    }
    if (strcmp(mode, "probe") == 0) {
        probe();
        fmi3FreeInstance(c);
        return 0;
    }

    for (int k = 8; k < argc && !failed; k++) {
        const char *a = argv[k];
        if (strncmp(a, "out=", 4) == 0) {
            for (const char *p = a + 4; *p && n_outs < 64;) {
                outs[n_outs].kind = p[0];
                outs[n_outs++].vr = (fmi3ValueReference)strtoul(p + 2, (char **)&p, 10);
                if (*p == ',') p++;
            }
            continue;
        }
        const char *eq = strchr(a, '=');
        if (strlen(a) < 4 || a[1] != ':' || eq == NULL) {
            fprintf(stderr, "fmi3_host: bad assignment '%s'\n", a);
            failed = 1;
            break;
        }
        fmi3ValueReference vr = (fmi3ValueReference)strtoul(a + 2, NULL, 10);
        const char *value = eq + 1;
        switch (a[0]) {
        case 'f': { fmi3Float64 x = strtod(value, NULL); CALL(fmi3SetFloat64, c, &vr, 1, &x, 1); break; }
        case 'i': { fmi3Int32 x = (fmi3Int32)strtol(value, NULL, 10); CALL(fmi3SetInt32, c, &vr, 1, &x, 1); break; }
        case 'I': { fmi3Int64 x = strtoll(value, NULL, 10); CALL(fmi3SetInt64, c, &vr, 1, &x, 1); break; }
        case 'U': { fmi3UInt64 x = strtoull(value, NULL, 10); CALL(fmi3SetUInt64, c, &vr, 1, &x, 1); break; }
        case 'b': { fmi3Boolean x = strtol(value, NULL, 10) != 0; CALL(fmi3SetBoolean, c, &vr, 1, &x, 1); break; }
        case 's': CALL(fmi3SetString, c, &vr, 1, &value, 1); break;
        default: fprintf(stderr, "fmi3_host: bad assignment '%s'\n", a); failed = 1;
        }
    }
    if (!failed) CALL(fmi3EnterInitializationMode, c, fmi3False, 0.0, start, fmi3False, 0.0);
    if (!failed) CALL(fmi3ExitInitializationMode, c);
    if (!failed) print_row(start);

    if (!failed && me) {
        FMI(fmi3UpdateDiscreteStates); FMI(fmi3EnterContinuousTimeMode);
        FMI(fmi3GetNumberOfContinuousStates); FMI(fmi3GetNumberOfEventIndicators);
        FMI(fmi3GetContinuousStates); FMI(fmi3GetContinuousStateDerivatives);
        FMI(fmi3SetContinuousStates); FMI(fmi3SetTime); FMI(fmi3CompletedIntegratorStep);
        FMI(fmi3GetNominalsOfContinuousStates); FMI(fmi3GetEventIndicators);
        fmi3Boolean need = 1, terminate = 1, nominals = 1, values = 1, defined = 1;
        fmi3Float64 next = 0;
        CALL(fmi3UpdateDiscreteStates, c, &need, &terminate, &nominals, &values, &defined, &next);
        if (!failed && (need || terminate || defined))
            fprintf(stderr, "fmi3_host: unexpected event after initialisation\n");
        CALL(fmi3EnterContinuousTimeMode, c);
        size_t nx = 99, nz = 99;
        CALL(fmi3GetNumberOfContinuousStates, c, &nx);
        CALL(fmi3GetNumberOfEventIndicators, c, &nz);
        fprintf(stderr, "states %zu event indicators %zu\n", nx, nz);
        fmi3Float64 x[16], dx[16], nominal[16], z[16];
        if (nx > 16) nx = 16;
        if (nz > 16) nz = 16;
        CALL(fmi3GetNominalsOfContinuousStates, c, nominal, nx);
        CALL(fmi3GetContinuousStates, c, x, nx);
        for (long k = 0; k < nsteps && !failed; k++) {
            if (!CALL(fmi3GetContinuousStateDerivatives, c, dx, nx)) break;
            for (size_t i = 0; i < nx; i++) x[i] += step * dx[i];
            double t = start + (double)(k + 1) * step;
            CALL(fmi3SetTime, c, t);
            CALL(fmi3SetContinuousStates, c, x, nx);
            fmi3Boolean enter = 1, stop = 1;
            CALL(fmi3CompletedIntegratorStep, c, fmi3True, &enter, &stop);
            if (!failed && (enter || stop)) fprintf(stderr, "fmi3_host: unexpected step event\n");
            if (!failed) print_row(t);
            if (!failed && nz && CALL(fmi3GetEventIndicators, c, z, nz)) {
                fprintf(stderr, "event indicators at %.17g:", t);
                for (size_t i = 0; i < nz; i++) fprintf(stderr, " %.17g", z[i]);
                fprintf(stderr, "\n");
            }
        }
    } else if (!failed && strcmp(mode, "state") == 0) {
        FMI(fmi3GetFMUState); FMI(fmi3SetFMUState); FMI(fmi3FreeFMUState);
        FMI(fmi3SerializedFMUStateSize); FMI(fmi3SerializeFMUState); FMI(fmi3DeserializeFMUState);
        long half = nsteps / 2;
        fmi3FMUState state = NULL, restored = NULL;
        size_t size = 0;
        co_simulate(start, step, 0, half);
        CALL(fmi3GetFMUState, c, &state);
        CALL(fmi3SerializedFMUStateSize, c, state, &size);
        fmi3Byte *bytes = (fmi3Byte *)malloc(size ? size : 1);
        CALL(fmi3SerializeFMUState, c, state, bytes, size);
        fprintf(stderr, "state %zu bytes\n", size);
        co_simulate(start, step, half, nsteps);
        CALL(fmi3DeserializeFMUState, c, bytes, size, &restored);
        CALL(fmi3SetFMUState, c, restored);
        co_simulate(start, step, half, nsteps);
        CALL(fmi3SetFMUState, c, state); /* the in-memory state as well */
        co_simulate(start, step, half, nsteps);
        CALL(fmi3FreeFMUState, c, &state);
        CALL(fmi3FreeFMUState, c, &restored);
        free(bytes);
    } else if (!failed) {
        co_simulate(start, step, 0, nsteps);
    }
    fmi3Status end = fmi3Terminate(c);
    if (end > fmi3Warning) fprintf(stderr, "fmi3Terminate returned %d\n", (int)end);
    fmi3FreeInstance(c);
    fflush(stdout);
    /* the library stays loaded: unloading an embedded interpreter is not safe */
    return failed || end > fmi3Warning ? 2 : 0;
}
