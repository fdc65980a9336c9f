/*
 * fmi2_host: a minimal, plain C FMI 2.0 co-simulation host (no FMI headers, no FMPy).
 *
 * It does what any non-Python tool (Simulink, OMSimulator, a test bench) does with an FMU: dlopen
 * the binary, look up the standard FMI 2.0 functions, instantiate with callbacks, set parameters
 * and inputs, initialise, step at a fixed communication step and read outputs. The few FMI types
 * it needs are declared here from the FMI 2.0 standard (fmi2TypesPlatform.h / fmi2FunctionTypes.h).
 *
 * usage: fmi2_host BINARY RESOURCE_URI GUID START STEP NSTEPS [ASSIGNMENT ...] out=VR,VR,...
 *   BINARY        binaries/linux64/<modelIdentifier>.so of the unzipped FMU
 *   RESOURCE_URI  file:///.../resources of the unzipped FMU
 *   ASSIGNMENT    r:VR=VALUE (Real), i:VR=VALUE (Integer), b:VR=0|1 (Boolean), s:VR=TEXT (String),
 *                 set after fmi2SetupExperiment, before fmi2EnterInitializationMode (parameters
 *                 and inputs; inputs keep their values for the whole run)
 *   out=VR,...    Real outputs written as CSV: time,value,... (%.17g) after initialisation and
 *                 after every step, on stdout
 * Exit status: 0 on success, 1 on usage errors, 2 if an FMI call returns fmi2Error or worse.
 * Every instance is terminated and freed before exit.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* FMI 2.0 types (fmi2TypesPlatform.h, fmi2FunctionTypes.h) */
typedef void *fmi2Component;
typedef void *fmi2ComponentEnvironment;
typedef unsigned int fmi2ValueReference;
typedef double fmi2Real;
typedef int fmi2Integer;
typedef int fmi2Boolean;
typedef const char *fmi2String;
typedef enum { fmi2OK, fmi2Warning, fmi2Discard, fmi2Error, fmi2Fatal, fmi2Pending } fmi2Status;
typedef enum { fmi2ModelExchange, fmi2CoSimulation } fmi2Type;

typedef void (*fmi2CallbackLogger)(fmi2ComponentEnvironment, fmi2String, fmi2Status, fmi2String,
                                   fmi2String, ...);
typedef void *(*fmi2CallbackAllocateMemory)(size_t, size_t);
typedef void (*fmi2CallbackFreeMemory)(void *);
typedef void (*fmi2StepFinished)(fmi2ComponentEnvironment, fmi2Status);

typedef struct {
    fmi2CallbackLogger logger;
    fmi2CallbackAllocateMemory allocateMemory;
    fmi2CallbackFreeMemory freeMemory;
    fmi2StepFinished stepFinished;
    fmi2ComponentEnvironment componentEnvironment;
} fmi2CallbackFunctions;

typedef fmi2Component (*fmi2InstantiateTYPE)(fmi2String, fmi2Type, fmi2String, fmi2String,
                                             const fmi2CallbackFunctions *, fmi2Boolean,
                                             fmi2Boolean);
typedef void (*fmi2FreeInstanceTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetupExperimentTYPE)(fmi2Component, fmi2Boolean, fmi2Real, fmi2Real,
                                              fmi2Boolean, fmi2Real);
typedef fmi2Status (*fmi2ComponentOnlyTYPE)(fmi2Component);
typedef fmi2Status (*fmi2SetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t,
                                      const fmi2Real[]);
typedef fmi2Status (*fmi2SetIntegerTYPE)(fmi2Component, const fmi2ValueReference[], size_t,
                                         const fmi2Integer[]);
typedef fmi2Status (*fmi2SetStringTYPE)(fmi2Component, const fmi2ValueReference[], size_t,
                                        const fmi2String[]);
typedef fmi2Status (*fmi2GetRealTYPE)(fmi2Component, const fmi2ValueReference[], size_t,
                                      fmi2Real[]);
typedef fmi2Status (*fmi2DoStepTYPE)(fmi2Component, fmi2Real, fmi2Real, fmi2Boolean);

static void logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    if (status < fmi2Warning) return;
    va_list args;
    va_start(args, message);
    fprintf(stderr, "[%s %d %s] ", instance ? instance : "?", (int)status,
            category ? category : "");
    vfprintf(stderr, message, args);
    fputc('\n', stderr);
    va_end(args);
}

static void *symbol(void *library, const char *name)
{
    void *s = dlsym(library, name);
    if (s == NULL) {
        fprintf(stderr, "fmi2_host: %s not found: %s\n", name, dlerror());
        exit(1);
    }
    return s;
}

int main(int argc, char **argv)
{
    if (argc < 8) {
        fprintf(stderr, "usage: %s BINARY RESOURCE_URI GUID START STEP NSTEPS [r:|i:|b:|s:VR=VALUE ...]"
                        " out=VR,...\n", argv[0]);
        return 1;
    }
    const char *binary = argv[1], *resources = argv[2], *guid = argv[3];
    double start = strtod(argv[4], NULL), step = strtod(argv[5], NULL);
    long nsteps = strtol(argv[6], NULL, 10);

    void *library = dlopen(binary, RTLD_NOW | RTLD_LOCAL);
    if (library == NULL) {
        fprintf(stderr, "fmi2_host: dlopen failed: %s\n", dlerror());
        return 1;
    }
    fmi2InstantiateTYPE instantiate = (fmi2InstantiateTYPE)symbol(library, "fmi2Instantiate");
    fmi2FreeInstanceTYPE freeInstance = (fmi2FreeInstanceTYPE)symbol(library, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE setupExperiment =
        (fmi2SetupExperimentTYPE)symbol(library, "fmi2SetupExperiment");
    fmi2ComponentOnlyTYPE enterInit =
        (fmi2ComponentOnlyTYPE)symbol(library, "fmi2EnterInitializationMode");
    fmi2ComponentOnlyTYPE exitInit =
        (fmi2ComponentOnlyTYPE)symbol(library, "fmi2ExitInitializationMode");
    fmi2ComponentOnlyTYPE terminate = (fmi2ComponentOnlyTYPE)symbol(library, "fmi2Terminate");
    fmi2SetRealTYPE setReal = (fmi2SetRealTYPE)symbol(library, "fmi2SetReal");
    fmi2SetIntegerTYPE setInteger = (fmi2SetIntegerTYPE)symbol(library, "fmi2SetInteger");
    fmi2SetIntegerTYPE setBoolean = (fmi2SetIntegerTYPE)symbol(library, "fmi2SetBoolean");
    fmi2SetStringTYPE setString = (fmi2SetStringTYPE)symbol(library, "fmi2SetString");
    fmi2GetRealTYPE getReal = (fmi2GetRealTYPE)symbol(library, "fmi2GetReal");
    fmi2DoStepTYPE doStep = (fmi2DoStepTYPE)symbol(library, "fmi2DoStep");

    fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};
    fmi2Component c = instantiate("c_host", fmi2CoSimulation, guid, resources, &callbacks, 0, 0);
    if (c == NULL) {
        fprintf(stderr, "fmi2_host: fmi2Instantiate returned NULL\n");
        return 2;
    }

    int failed = 0;
    fmi2ValueReference outputs[256];
    size_t n_out = 0;
    if (setupExperiment(c, 0, 0.0, start, 0, 0.0) > fmi2Warning) failed = 1;
    for (int k = 7; k < argc && !failed; k++) {
        const char *a = argv[k];
        if (strncmp(a, "out=", 4) == 0) {
            char *p = (char *)a + 4;
            while (*p && n_out < 256) {
                outputs[n_out++] = (fmi2ValueReference)strtoul(p, &p, 10);
                if (*p == ',') p++;
            }
            continue;
        }
        const char *eq = strchr(a, '=');
        if (strlen(a) < 4 || a[1] != ':' || eq == NULL) {
            fprintf(stderr, "fmi2_host: bad assignment '%s'\n", a);
            failed = 1;
            break;
        }
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(a + 2, NULL, 10);
        const char *value = eq + 1;
        fmi2Status st = fmi2Error;
        if (a[0] == 'r') {
            fmi2Real x = strtod(value, NULL);
            st = setReal(c, &vr, 1, &x);
        } else if (a[0] == 'i' || a[0] == 'b') {
            fmi2Integer x = (fmi2Integer)strtol(value, NULL, 10);
            st = a[0] == 'i' ? setInteger(c, &vr, 1, &x) : setBoolean(c, &vr, 1, &x);
        } else if (a[0] == 's') {
            st = setString(c, &vr, 1, &value);
        }
        if (st > fmi2Warning) {
            fprintf(stderr, "fmi2_host: setting '%s' failed (status %d)\n", a, (int)st);
            failed = 1;
        }
    }
    if (!failed && enterInit(c) > fmi2Warning) failed = 1;
    if (!failed && exitInit(c) > fmi2Warning) failed = 1;

    fmi2Real values[256];
    for (long k = 0; k <= nsteps && !failed; k++) {
        /* the communication point start + k * step (the same double expression on every host) */
        double t = start + (double)k * step;
        if (k > 0 && doStep(c, start + (double)(k - 1) * step, step, 1) > fmi2Warning) {
            failed = 1;
            break;
        }
        if (n_out && getReal(c, outputs, n_out, values) > fmi2Warning) {
            failed = 1;
            break;
        }
        printf("%.17g", t);
        for (size_t i = 0; i < n_out; i++) printf(",%.17g", values[i]);
        printf("\n");
    }
    if (!failed) terminate(c);
    freeInstance(c);
    fflush(stdout);
    /* the library stays loaded: unloading an embedded interpreter is not safe */
    return failed ? 2 : 0;
}
