/*
 * wmr-fmu status shim: the FMI 2.0 binary of every wmr-fmu FMU (Linux / macOS).
 *
 * pythonfmu's export library can only report fmi2OK, fmi2Discard (do_step returned False) or
 * fmi2Fatal (a Python exception, after which the Python instance is destroyed and any further
 * call can crash the host). This shim sits between the host and pythonfmu's library (shipped
 * next to it as binaries/<platform>/pythonfmu-export.<ext>) and forwards every FMI call, with
 * four additions:
 *
 *  1. Status from the log: pythonfmu is always instantiated with logging on; the shim records
 *     the worst status of the messages the slave logs during a call and returns
 *     max(status of the call, worst logged status). A slave that logs an fmi2Error message and
 *     returns normally therefore makes the call return fmi2Error, with its message.
 *  2. Log filtering for the host: messages with status >= fmi2Error always reach the host
 *     logger; others only when the host enabled logging (fmi2Instantiate / fmi2SetDebugLogging,
 *     with its category filter).
 *  3. Fatal guard: after a fatal status the instance is marked dead; further calls return
 *     fmi2Fatal without entering Python, and fmi2FreeInstance leaks the dead Python instance
 *     instead of freeing it twice.
 *  4. Resource location: the file URI is percent-decoded into a plain path (pythonfmu decodes
 *     only %20, so unzip paths with '%', '#', '+' or non-ASCII characters failed).
 */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

#ifdef __APPLE__
#define INNER_LIBRARY "pythonfmu-export.dylib"
#else
#define INNER_LIBRARY "pythonfmu-export.so"
#endif

typedef struct {
    void *library;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setupExperiment;
    fmi2EnterInitializationModeTYPE *enterInitializationMode;
    fmi2ExitInitializationModeTYPE *exitInitializationMode;
    fmi2TerminateTYPE *terminate;
    fmi2ResetTYPE *reset;
    fmi2GetRealTYPE *getReal;
    fmi2GetIntegerTYPE *getInteger;
    fmi2GetBooleanTYPE *getBoolean;
    fmi2GetStringTYPE *getString;
    fmi2SetRealTYPE *setReal;
    fmi2SetIntegerTYPE *setInteger;
    fmi2SetBooleanTYPE *setBoolean;
    fmi2SetStringTYPE *setString;
    fmi2GetFMUstateTYPE *getFMUstate;
    fmi2SetFMUstateTYPE *setFMUstate;
    fmi2FreeFMUstateTYPE *freeFMUstate;
    fmi2SerializedFMUstateSizeTYPE *serializedFMUstateSize;
    fmi2SerializeFMUstateTYPE *serializeFMUstate;
    fmi2DeSerializeFMUstateTYPE *deSerializeFMUstate;
    fmi2DoStepTYPE *doStep;
    fmi2CancelStepTYPE *cancelStep;
    fmi2GetStatusTYPE *getStatus;
    fmi2GetRealStatusTYPE *getRealStatus;
    fmi2GetIntegerStatusTYPE *getIntegerStatus;
    fmi2GetBooleanStatusTYPE *getBooleanStatus;
    fmi2GetStringStatusTYPE *getStringStatus;
} InnerApi;

typedef struct {
    fmi2Component inner;
    fmi2CallbackFunctions host;     /* the host's callbacks */
    fmi2CallbackFunctions forward;  /* ours, given to pythonfmu; must outlive the instance */
    fmi2Status worst;               /* worst status logged during the current call */
    int host_logging;
    size_t n_categories;
    char **categories;
    int dead;
    char *instance_name;
} Shim;

static InnerApi api;
static int api_loaded = 0;
static int live_instances = 0; /* pythonfmu's library is unloaded when the last one is freed */
static int any_dead = 0;       /* ... unless an instance died (its remains are never freed) */

static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *c = (char *)malloc(n);
    if (c) memcpy(c, s, n);
    return c;
}

static int category_enabled(const Shim *s, const char *category) {
    if (!s->host_logging) return 0;
    if (s->n_categories == 0) return 1;
    for (size_t i = 0; i < s->n_categories; i++) {
        if (category && strcmp(s->categories[i], category) == 0) return 1;
    }
    return 0;
}

static void shim_logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                        fmi2String category, fmi2String message, ...) {
    Shim *s = (Shim *)env;
    if (status > s->worst) s->worst = status;
    if (s->host.logger == NULL) return;
    if (status >= fmi2Error || category_enabled(s, category)) {
        const char *text = message ? message : "";
        /* The FMI message is a printf format: pass text without '%' as is (naive hosts print
           it verbatim), and text with '%' through "%s" (safe for formatting hosts). */
        if (strchr(text, '%'))
            s->host.logger(s->host.componentEnvironment, name, status, category ? category : "",
                           "%s", text);
        else
            s->host.logger(s->host.componentEnvironment, name, status, category ? category : "",
                           text);
    }
}

static void host_log(Shim *s, fmi2Status status, const char *message) {
    if (s->host.logger) {
        s->host.logger(s->host.componentEnvironment, s->instance_name, status, "logStatusFatal",
                       message);
    }
}

static int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* file:///a/b%23c -> /a/b#c ; anything else is returned unchanged (as a copy). */
static char *uri_to_path(const char *uri) {
    const char *p = uri;
    if (strncmp(p, "file://", 7) == 0) {
        p += 7;
        if (strncmp(p, "localhost/", 10) == 0) p += 9;
    }
    char *out = (char *)malloc(strlen(p) + 1);
    if (!out) return NULL;
    char *o = out;
    while (*p) {
        if (p[0] == '%' && hex_value(p[1]) >= 0 && hex_value(p[2]) >= 0) {
            *o++ = (char)(hex_value(p[1]) * 16 + hex_value(p[2]));
            p += 3;
        } else {
            *o++ = *p++;
        }
    }
    *o = '\0';
    return out;
}

#define LOAD(field, symbol)                                        \
    api.field = (symbol##TYPE *)dlsym(api.library, #symbol);       \
    if (api.field == NULL) return 0;

static int load_inner(char *error, size_t error_size) {
    if (api_loaded) return 1;
    Dl_info info;
    if (!dladdr((void *)&load_inner, &info) || info.dli_fname == NULL) {
        snprintf(error, error_size, "wmr-fmu shim: cannot locate its own binary");
        return 0;
    }
    char path[4096];
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    if (slash) *(slash + 1) = '\0'; else path[0] = '\0';
    strncat(path, INNER_LIBRARY, sizeof path - strlen(path) - 1);
    api.library = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (api.library == NULL) {
        snprintf(error, error_size, "wmr-fmu shim: cannot load %s: %s", path, dlerror());
        return 0;
    }
    LOAD(instantiate, fmi2Instantiate)
    LOAD(freeInstance, fmi2FreeInstance)
    LOAD(setupExperiment, fmi2SetupExperiment)
    LOAD(enterInitializationMode, fmi2EnterInitializationMode)
    LOAD(exitInitializationMode, fmi2ExitInitializationMode)
    LOAD(terminate, fmi2Terminate)
    LOAD(reset, fmi2Reset)
    LOAD(getReal, fmi2GetReal)
    LOAD(getInteger, fmi2GetInteger)
    LOAD(getBoolean, fmi2GetBoolean)
    LOAD(getString, fmi2GetString)
    LOAD(setReal, fmi2SetReal)
    LOAD(setInteger, fmi2SetInteger)
    LOAD(setBoolean, fmi2SetBoolean)
    LOAD(setString, fmi2SetString)
    LOAD(getFMUstate, fmi2GetFMUstate)
    LOAD(setFMUstate, fmi2SetFMUstate)
    LOAD(freeFMUstate, fmi2FreeFMUstate)
    LOAD(serializedFMUstateSize, fmi2SerializedFMUstateSize)
    LOAD(serializeFMUstate, fmi2SerializeFMUstate)
    LOAD(deSerializeFMUstate, fmi2DeSerializeFMUstate)
    LOAD(doStep, fmi2DoStep)
    LOAD(cancelStep, fmi2CancelStep)
    LOAD(getStatus, fmi2GetStatus)
    LOAD(getRealStatus, fmi2GetRealStatus)
    LOAD(getIntegerStatus, fmi2GetIntegerStatus)
    LOAD(getBooleanStatus, fmi2GetBooleanStatus)
    LOAD(getStringStatus, fmi2GetStringStatus)
    api_loaded = 1;
    return 1;
}

static fmi2Status finish(Shim *s, fmi2Status status) {
    if (s->worst > status) status = s->worst;
    if (status == fmi2Fatal) {
        s->dead = 1;
        any_dead = 1;
    }
    return status;
}

#define SHIM(c) ((Shim *)(c))

#define FORWARD(c, call)                                                        \
    do {                                                                        \
        Shim *s_ = SHIM(c);                                                     \
        if (s_ == NULL) return fmi2Fatal;                                       \
        if (s_->dead) {                                                         \
            host_log(s_, fmi2Fatal, "instance is unusable after a fatal error"); \
            return fmi2Fatal;                                                   \
        }                                                                       \
        s_->worst = fmi2OK;                                                     \
        fmi2Status st_ = (call);                                                \
        return finish(s_, st_);                                                 \
    } while (0)

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    char error[4200];
    const char *name = instanceName ? instanceName : "";
    if (functions == NULL) return NULL; /* FMI 2.0 requires the callback functions */
    if (!load_inner(error, sizeof error)) {
        if (functions && functions->logger)
            functions->logger(functions->componentEnvironment, name, fmi2Fatal, "logStatusFatal",
                              "%s", error);
        return NULL;
    }
    Shim *s = (Shim *)calloc(1, sizeof(Shim));
    if (s == NULL) return NULL;
    s->host = *functions;
    s->forward = *functions;
    s->forward.logger = shim_logger;
    s->forward.componentEnvironment = (fmi2ComponentEnvironment)s;
    s->host_logging = loggingOn == fmi2True;
    s->instance_name = copy_string(name);
    char *resources = uri_to_path(fmuResourceLocation ? fmuResourceLocation : "");
    s->worst = fmi2OK;
    s->inner = api.instantiate(instanceName, fmuType, fmuGUID, resources, &s->forward, visible,
                               fmi2True);
    free(resources);
    if (s->inner == NULL) {
        free(s->instance_name);
        free(s);
        return NULL;
    }
    live_instances++;
    return (fmi2Component)s;
}

void fmi2FreeInstance(fmi2Component c) {
    Shim *s = SHIM(c);
    if (s == NULL) return;
    if (!s->dead) api.freeInstance(s->inner);  /* a dead instance is leaked, not freed twice */
    for (size_t i = 0; i < s->n_categories; i++) free(s->categories[i]);
    free(s->categories);
    free(s->instance_name);
    free(s);
    if (--live_instances == 0 && api_loaded && !any_dead) {
        dlclose(api.library);
        api_loaded = 0;
    }
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Shim *s = SHIM(c);
    if (s == NULL) return fmi2Fatal;
    for (size_t i = 0; i < s->n_categories; i++) free(s->categories[i]);
    free(s->categories);
    s->categories = NULL;
    s->n_categories = 0;
    s->host_logging = loggingOn == fmi2True;
    if (nCategories > 0) {
        s->categories = (char **)calloc(nCategories, sizeof(char *));
        if (s->categories == NULL) return fmi2Error;
        for (size_t i = 0; i < nCategories; i++) s->categories[i] = copy_string(categories[i]);
        s->n_categories = nCategories;
    }
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    FORWARD(c, api.setupExperiment(SHIM(c)->inner, toleranceDefined, tolerance, startTime,
                                   stopTimeDefined, stopTime));
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    FORWARD(c, api.enterInitializationMode(SHIM(c)->inner));
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    FORWARD(c, api.exitInitializationMode(SHIM(c)->inner));
}

fmi2Status fmi2Terminate(fmi2Component c) { FORWARD(c, api.terminate(SHIM(c)->inner)); }

fmi2Status fmi2Reset(fmi2Component c) { FORWARD(c, api.reset(SHIM(c)->inner)); }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    FORWARD(c, api.getReal(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    FORWARD(c, api.getInteger(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    FORWARD(c, api.getBoolean(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    FORWARD(c, api.getString(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    FORWARD(c, api.setReal(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    FORWARD(c, api.setInteger(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    FORWARD(c, api.setBoolean(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    FORWARD(c, api.setString(SHIM(c)->inner, vr, nvr, value));
}

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    FORWARD(c, api.getFMUstate(SHIM(c)->inner, state));
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    FORWARD(c, api.setFMUstate(SHIM(c)->inner, state));
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    FORWARD(c, api.freeFMUstate(SHIM(c)->inner, state));
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    FORWARD(c, api.serializedFMUstateSize(SHIM(c)->inner, state, size));
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte bytes[],
                                 size_t size) {
    FORWARD(c, api.serializeFMUstate(SHIM(c)->inner, state, bytes, size));
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte bytes[], size_t size,
                                   fmi2FMUstate *state) {
    FORWARD(c, api.deSerializeFMUstate(SHIM(c)->inner, bytes, size, state));
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    Shim *s = SHIM(c);
    if (s) host_log(s, fmi2Error, "fmi2GetDirectionalDerivative is not supported");
    return fmi2Error;
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    Shim *s = SHIM(c);
    if (s) host_log(s, fmi2Error, "fmi2SetRealInputDerivatives is not supported");
    return fmi2Error;
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    Shim *s = SHIM(c);
    if (s) host_log(s, fmi2Error, "fmi2GetRealOutputDerivatives is not supported");
    return fmi2Error;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    FORWARD(c, api.doStep(SHIM(c)->inner, currentCommunicationPoint, communicationStepSize,
                          noSetFMUStatePriorToCurrentPoint));
}

fmi2Status fmi2CancelStep(fmi2Component c) { FORWARD(c, api.cancelStep(SHIM(c)->inner)); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    FORWARD(c, api.getStatus(SHIM(c)->inner, kind, value));
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    FORWARD(c, api.getRealStatus(SHIM(c)->inner, kind, value));
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind,
                                fmi2Integer *value) {
    FORWARD(c, api.getIntegerStatus(SHIM(c)->inner, kind, value));
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind,
                                fmi2Boolean *value) {
    FORWARD(c, api.getBooleanStatus(SHIM(c)->inner, kind, value));
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    FORWARD(c, api.getStringStatus(SHIM(c)->inner, kind, value));
}
