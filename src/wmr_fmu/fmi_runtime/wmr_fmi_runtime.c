/*
 * wmr-fmu FMI 2.0 co-simulation runtime: the binary of every wmr-fmu FMU (Linux / macOS).
 *
 * It replaces pythonfmu's C++ export library and drives the pythonfmu slave class of the FMU
 * (``resources/<module>.py``) through Python's C API. Why our own, in C:
 *
 *  - Drop-in: the library links nothing but libc/libdl. It does not link libpython: every Python
 *    function is looked up at fmi2Instantiate. If the host process already runs a Python (FMPy,
 *    libcosimpy, our master) that interpreter is used; otherwise the runtime finds a libpython
 *    itself, loads it RTLD_GLOBAL and initialises it with the right home (order in
 *    wmr_fmi_common.c). A host sets no LD_PRELOAD, PATH or PYTHONHOME.
 *  - Portable: C only (no libstdc++), glibc symbols bound to the oldest versions (the dl*
 *    functions are pinned to the base version in wmr_fmi_common.h; glibc 2.34 gave them new
 *    ones).
 *  - Checked before Python is touched: the resource URI (every RFC 8089 form), the runtime
 *    manifest, the GUID and modelIdentifier, slavemodule.txt, the slave script and every bundled
 *    file. Any failure: fmi2Instantiate returns NULL after one logger message naming the item.
 *  - Honest statuses: the slave logs through pythonfmu's log queue; a call returns the worst of
 *    its own status and the statuses logged during it (so a logged fmi2Error is fmi2Error). A
 *    Python exception that escapes the slave is fmi2Fatal with its message; the instance then
 *    refuses further calls, and fmi2FreeInstance still frees it safely. A KeyboardInterrupt
 *    (the host's Ctrl-C landing inside the slave) is fmi2Error.
 *  - Log filtering: messages with status >= fmi2Error always reach the host logger; others only
 *    when the host enabled logging (with its category filter).
 *  - One more entry point beside FMI's: wmrFmi2Batch, several fmi2SetX, fmi2GetX and fmi2DoStep
 *    calls of one instance in one foreign call (one GIL acquisition), each exactly as its fmi2
 *    function; our master uses it when it finds it (see its definition below), called as a
 *    Python builtin (wmrFmi2PyBatch) when the host is the Python the runtime runs in.
 *
 * The parts shared with the FMI 3.0 runtime (wmr_fmi3_runtime.c) live in wmr_fmi_common.c:
 * Python discovery and start (order there), the resource URI parser, the runtime manifest
 * resources/wmr_fmu_runtime.txt and the archive checks, logging plumbing and exception capture.
 */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "wmr_fmi_common.h"

/* ------------------------------------------------------------------------ instances */
enum { KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KIND_STRING, KINDS };
static const char *const GET_NAMES[KINDS] = {"get_real", "get_integer", "get_boolean", "get_string"};
static const char *const SET_NAMES[KINDS] = {"set_real", "set_integer", "set_boolean", "set_string"};

typedef struct {
    fmi2ValueReference *refs;
    size_t n;
    PyObject *list; /* the Python list of these references, reused while they repeat */
} ReferenceCache;

typedef struct {
    WmrCore core; /* first: logging state, worst status of the call, dead (wmr_fmi_common.h) */
    char *name;
    char *resources;
    fmi2Boolean visible;
    fmi2CallbackFunctions host;
    PyObject *cls, *instance, *log_queue;
    PyObject *setup_experiment, *enter_initialization_mode, *exit_initialization_mode, *do_step,
        *terminate, *get_state, *set_state, *to_bytes, *from_bytes;
    PyObject *get[KINDS], *set[KINDS];
    ReferenceCache get_refs[KINDS], set_refs[KINDS];
    PyObject *strings; /* keeps the last fmi2GetString results alive */
} Instance;

/* The host's logger: text without '%' goes as it is (naive hosts print it verbatim), text with
   '%' through "%s" (the FMI 2 message is a printf format; safe for formatting hosts). */
static void sink(WmrCore *core, int status, const char *category, const char *text) {
    const Instance *s = (const Instance *)core;
    if (s->host.logger == NULL) return;
    if (strchr(text, '%'))
        s->host.logger(s->host.componentEnvironment, s->name, (fmi2Status)status, category, "%s",
                       text);
    else
        s->host.logger(s->host.componentEnvironment, s->name, (fmi2Status)status, category, text);
}

static void emit(Instance *s, fmi2Status status, const char *category, const char *text) {
    wmr_emit(&s->core, status, category, text);
}

static void report(Instance *s, fmi2Status status, const char *text) {
    wmr_report(&s->core, status, text);
}

static void report_before_instance(const fmi2CallbackFunctions *functions, const char *name,
                                   const char *text) {
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError", "%s",
                          text);
}

#define decref wmr_decref
#define method wmr_method
#define take_exception wmr_take_exception

static void drain_log(Instance *s) { wmr_drain_log(&s->core, s->log_queue); }

/* A Python call of ``what`` failed: fmi2Fatal (an exception escaped the slave) or fmi2Error
   (KeyboardInterrupt). */
static fmi2Status python_failure(Instance *s, const char *what) {
    return (fmi2Status)wmr_python_failure(&s->core, what);
}

static void release_slave(Instance *s) {
    PyObject **objects[] = {&s->instance, &s->log_queue, &s->setup_experiment,
                            &s->enter_initialization_mode, &s->exit_initialization_mode,
                            &s->do_step, &s->terminate, &s->get_state, &s->set_state,
                            &s->to_bytes, &s->from_bytes, &s->strings};
    for (size_t i = 0; i < sizeof objects / sizeof objects[0]; i++) decref(objects[i]);
    for (int k = 0; k < KINDS; k++) {
        decref(&s->get[k]);
        decref(&s->set[k]);
    }
}

/* Create the Python slave object (fmi2Instantiate, fmi2Reset); GIL held. 1 on success. */
static int create_slave(Instance *s, char *error, size_t error_size) {
    release_slave(s);
    PyObject *args = py.TupleNew(0);
    PyObject *kwargs = py.DictNew();
    PyObject *name = py.UnicodeFromString(s->name);
    PyObject *resources = py.UnicodeDecodeFSDefault(s->resources);
    PyObject *visible = py.BoolFromLong(s->visible);
    int ok = args && kwargs && name && resources && visible &&
             py.DictSetItemString(kwargs, "instance_name", name) == 0 &&
             py.DictSetItemString(kwargs, "resources", resources) == 0 &&
             py.DictSetItemString(kwargs, "visible", visible) == 0;
    if (ok) s->instance = py.ObjectCall(s->cls, args, kwargs);
    decref(&args);
    decref(&kwargs);
    decref(&name);
    decref(&resources);
    decref(&visible);
    if (s->instance == NULL) {
        char exception[2048];
        take_exception(exception, sizeof exception);
        snprintf(error, error_size, "creating the slave %s failed: %s", s->name, exception);
        return 0;
    }
    PyObject *get_log_queue = method("_get_log_queue", s->instance);
    s->log_queue = get_log_queue ? py.CallNoArgs(get_log_queue) : NULL;
    decref(&get_log_queue);
    if (s->log_queue == NULL || py.ListSize(s->log_queue) < 0) {
        py.ErrClear();
        snprintf(error, error_size, "the slave class is not a pythonfmu Fmi2Slave (no log queue)");
        return 0;
    }
    s->setup_experiment = method("setup_experiment", s->instance);
    s->enter_initialization_mode = method("enter_initialization_mode", s->instance);
    s->exit_initialization_mode = method("exit_initialization_mode", s->instance);
    s->do_step = method("do_step", s->instance);
    s->terminate = method("terminate", s->instance);
    s->get_state = method("_get_fmu_state", s->instance);
    s->set_state = method("_set_fmu_state", s->instance);
    s->to_bytes = method("_fmu_state_to_bytes", s->cls);
    s->from_bytes = method("_fmu_state_from_bytes", s->cls);
    for (int k = 0; k < KINDS; k++) {
        s->get[k] = method(GET_NAMES[k], s->instance);
        s->set[k] = method(SET_NAMES[k], s->instance);
    }
    if (!(s->setup_experiment && s->enter_initialization_mode && s->exit_initialization_mode &&
          s->do_step && s->terminate && s->get[0] && s->set[0])) {
        snprintf(error, error_size, "the slave class lacks the pythonfmu Fmi2Slave methods");
        return 0;
    }
    drain_log(s);
    return 1;
}

static void free_instance(Instance *s) {
    for (int k = 0; k < KINDS; k++) {
        free(s->get_refs[k].refs);
        free(s->set_refs[k].refs);
    }
    wmr_free_categories(&s->core);
    free(s->resources);
    free(s->name);
    free(s);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn) {
    const char *name = instanceName ? instanceName : "";
    if (functions == NULL) return NULL; /* FMI 2.0 requires the callback functions */
    char error[MESSAGE_SIZE] = "";
    if (fmuType != fmi2CoSimulation) {
        report_before_instance(functions, name, "this FMU supports Co-Simulation only");
        return NULL;
    }
    char resources[PATH_SIZE];
    if (!wmr_fmi_parse_resource_uri(fmuResourceLocation, 0, resources, sizeof resources, error,
                                    sizeof error)) {
        report_before_instance(functions, name, error);
        return NULL;
    }
    WmrManifest manifest;
    char module[512];
    if (!wmr_read_manifest(resources, &manifest, error, sizeof error)) {
        report_before_instance(functions, name, error);
        return NULL;
    }
    static const WmrTokenName token_name = {"GUID", "guid"};
    int checked = wmr_check_archive(resources, &manifest, fmuGUID, &token_name, module,
                                    sizeof module, error, sizeof error);
    if (checked) checked = wmr_ensure_python(&manifest, error, sizeof error);
    if (!checked) {
        wmr_free_manifest(&manifest);
        report_before_instance(functions, name, error);
        return NULL;
    }
    Instance *s = (Instance *)calloc(1, sizeof(Instance));
    if (s == NULL) {
        wmr_free_manifest(&manifest);
        return NULL;
    }
    s->core.sink = sink;
    s->name = wmr_copy_string(name);
    s->resources = wmr_copy_string(resources);
    s->visible = visible;
    s->host = *functions;
    s->core.host_logging = loggingOn == fmi2True;

    GILState gil = py.GILStateEnsure();
    int ok = wmr_load_slave_class(resources, module, manifest.slave_class, &s->cls, error,
                                  sizeof error) &&
             create_slave(s, error, sizeof error);
    if (!ok) {
        release_slave(s);
        decref(&s->cls);
    }
    py.GILStateRelease(gil);
    wmr_free_manifest(&manifest);
    if (!ok) {
        report_before_instance(functions, name, error);
        free_instance(s);
        return NULL;
    }
    return (fmi2Component)s;
}

void fmi2FreeInstance(fmi2Component c) {
    Instance *s = (Instance *)c;
    if (s == NULL) return;
    GILState gil = py.GILStateEnsure();
    for (int k = 0; k < KINDS; k++) {
        decref(&s->get_refs[k].list);
        decref(&s->set_refs[k].list);
    }
    release_slave(s);
    decref(&s->cls);
    py.GILStateRelease(gil);
    free_instance(s);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[]) {
    Instance *s = (Instance *)c;
    if (s == NULL) return fmi2Error;
    if (!wmr_set_logging(&s->core, loggingOn == fmi2True, nCategories,
                         (const char *const *)categories))
        return fmi2Error;
    return fmi2OK;
}

/* Every FMI call: refuse a dead instance, take the GIL, return max(status, worst logged). */
#define BEGIN(c)                                                                   \
    Instance *s = (Instance *)(c);                                                 \
    if (s == NULL) return fmi2Error;                                               \
    if (s->core.dead) {                                                                 \
        emit(s, fmi2Fatal, "logStatusFatal", "instance is unusable after a fatal error"); \
        return fmi2Fatal;                                                          \
    }                                                                              \
    GILState gil_ = py.GILStateEnsure();                                           \
    s->core.worst = fmi2OK;                                                             \
    fmi2Status status = fmi2OK

#define END()                                      \
    drain_log(s);                                  \
    py.GILStateRelease(gil_);                      \
    return status > s->core.worst ? status : s->core.worst

static fmi2Status call_result(Instance *s, PyObject *result, const char *what) {
    if (result == NULL) return python_failure(s, what);
    py.DecRef(result);
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined, fmi2Real tolerance,
                               fmi2Real startTime, fmi2Boolean stopTimeDefined, fmi2Real stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    BEGIN(c);
    PyObject *start = py.FloatFromDouble(startTime);
    status = call_result(s, py.CallOneArg(s->setup_experiment, start), "fmi2SetupExperiment");
    py.DecRef(start);
    END();
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c) {
    BEGIN(c);
    status = call_result(s, py.CallNoArgs(s->enter_initialization_mode),
                         "fmi2EnterInitializationMode");
    END();
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    BEGIN(c);
    status = call_result(s, py.CallNoArgs(s->exit_initialization_mode),
                         "fmi2ExitInitializationMode");
    END();
}

fmi2Status fmi2Terminate(fmi2Component c) {
    BEGIN(c);
    status = call_result(s, py.CallNoArgs(s->terminate), "fmi2Terminate");
    END();
}

fmi2Status fmi2Reset(fmi2Component c) {
    BEGIN(c);
    char error[MESSAGE_SIZE];
    if (!create_slave(s, error, sizeof error)) {
        report(s, fmi2Fatal, error);
        s->core.dead = 1;
        status = fmi2Fatal;
    }
    END();
}

/* The Python tuple of ``vr`` (cached while the host repeats the same references); borrowed. */
static PyObject *reference_tuple(ReferenceCache *cache, const fmi2ValueReference vr[], size_t nvr) {
    if (cache->list && cache->n == nvr && (nvr == 0 || memcmp(cache->refs, vr, nvr * sizeof *vr) == 0))
        return cache->list;
    decref(&cache->list);
    free(cache->refs);
    cache->refs = NULL;
    cache->n = 0;
    PyObject *tuple = py.TupleNew((Py_ssize_t_)nvr);
    if (tuple == NULL) return NULL;
    for (size_t i = 0; i < nvr; i++) {
        PyObject *item = py.LongFromLong((long)vr[i]);
        if (item == NULL || py.TupleSetItem(tuple, (Py_ssize_t_)i, item) != 0) {
            py.DecRef(tuple);
            return NULL;
        }
    }
    cache->refs = (fmi2ValueReference *)malloc((nvr ? nvr : 1) * sizeof *vr);
    if (cache->refs == NULL) {
        py.DecRef(tuple);
        return NULL;
    }
    if (nvr) memcpy(cache->refs, vr, nvr * sizeof *vr);
    cache->n = nvr;
    cache->list = tuple;
    return tuple;
}

/* Call get_<kind>(vrs) and convert each item with ``store``; GIL held. */
typedef int (*StoreItem)(Instance *s, PyObject *item, size_t i, void *values);

static fmi2Status get_values(Instance *s, int kind, const fmi2ValueReference vr[], size_t nvr,
                             void *values, StoreItem store, const char *what) {
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        report(s, fmi2Error, "NULL value reference or value array");
        return fmi2Error;
    }
    if (s->get[kind] == NULL) {
        report(s, fmi2Error, "the slave does not implement this getter");
        return fmi2Error;
    }
    PyObject *refs = reference_tuple(&s->get_refs[kind], vr, nvr);
    if (refs == NULL) return python_failure(s, what);
    PyObject *result = py.CallOneArg(s->get[kind], refs);
    if (result == NULL) return python_failure(s, what);
    fmi2Status status = fmi2OK;
    Py_ssize_t_ n = py.SequenceSize(result);
    if (n != (Py_ssize_t_)nvr) {
        if (n < 0) py.ErrClear();
        char message[256];
        snprintf(message, sizeof message, "%s: the slave returned %ld values for %zu references", what,
                 (long)n, nvr);
        report(s, fmi2Error, message);
        status = fmi2Error;
    } else {
        for (size_t i = 0; i < nvr; i++) {
            PyObject *item = py.SequenceGetItem(result, (Py_ssize_t_)i);
            int ok = item != NULL && store(s, item, i, values);
            if (item) py.DecRef(item);
            if (!ok) {
                char exception[1024], message[1400];
                take_exception(exception, sizeof exception);
                snprintf(message, sizeof message, "%s: value %zu (reference %u) is not convertible: %s",
                         what, i, vr[i], exception);
                report(s, fmi2Error, message);
                status = fmi2Error;
                break;
            }
        }
    }
    if (kind == KIND_STRING && status == fmi2OK) {
        decref(&s->strings); /* the strings handed out last time may go now */
        s->strings = result;
    } else {
        py.DecRef(result);
    }
    return status;
}

static int store_real(Instance *s, PyObject *item, size_t i, void *values) {
    (void)s;
    double v = py.FloatAsDouble(item);
    if (v == -1.0 && py.ErrOccurred()) return 0;
    ((fmi2Real *)values)[i] = v;
    return 1;
}

static int store_integer(Instance *s, PyObject *item, size_t i, void *values) {
    (void)s;
    long v = py.LongAsLong(item);
    if (v == -1 && py.ErrOccurred()) return 0;
    ((fmi2Integer *)values)[i] = (fmi2Integer)v;
    return 1;
}

static int store_boolean(Instance *s, PyObject *item, size_t i, void *values) {
    (void)s;
    int v = py.ObjectIsTrue(item);
    if (v < 0) return 0;
    ((fmi2Boolean *)values)[i] = v ? fmi2True : fmi2False;
    return 1;
}

static int store_string(Instance *s, PyObject *item, size_t i, void *values) {
    (void)s;
    const char *v = py.UnicodeAsUTF8(item); /* valid while the result list lives (s->strings) */
    if (v == NULL) return 0;
    ((fmi2String *)values)[i] = v;
    return 1;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr, fmi2Real value[]) {
    BEGIN(c);
    status = get_values(s, KIND_REAL, vr, nvr, value, store_real, "fmi2GetReal");
    END();
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[]) {
    BEGIN(c);
    status = get_values(s, KIND_INTEGER, vr, nvr, value, store_integer, "fmi2GetInteger");
    END();
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[]) {
    BEGIN(c);
    status = get_values(s, KIND_BOOLEAN, vr, nvr, value, store_boolean, "fmi2GetBoolean");
    END();
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[]) {
    BEGIN(c);
    status = get_values(s, KIND_STRING, vr, nvr, (void *)value, store_string, "fmi2GetString");
    END();
}

/* Call set_<kind>(vrs, values) with the values made by ``make``; GIL held. */
typedef PyObject *(*MakeItem)(const void *values, size_t i);

static fmi2Status set_values(Instance *s, int kind, const fmi2ValueReference vr[], size_t nvr,
                             const void *values, MakeItem make, const char *what) {
    if (nvr > 0 && (vr == NULL || values == NULL)) {
        report(s, fmi2Error, "NULL value reference or value array");
        return fmi2Error;
    }
    if (s->set[kind] == NULL) {
        report(s, fmi2Error, "the slave does not implement this setter");
        return fmi2Error;
    }
    PyObject *refs = reference_tuple(&s->set_refs[kind], vr, nvr);
    PyObject *items = refs ? py.ListNew((Py_ssize_t_)nvr) : NULL;
    if (items == NULL) return python_failure(s, what);
    for (size_t i = 0; i < nvr; i++) {
        PyObject *item = make(values, i);
        if (item == NULL || py.ListSetItem(items, (Py_ssize_t_)i, item) != 0) { /* steals item */
            py.DecRef(items);
            return python_failure(s, what);
        }
    }
    PyObject *args[2] = {refs, items};
    PyObject *result = py.Vectorcall(s->set[kind], args, 2, NULL);
    py.DecRef(items);
    if (result == NULL) return python_failure(s, what);
    py.DecRef(result);
    return fmi2OK;
}

static PyObject *make_real(const void *values, size_t i) {
    return py.FloatFromDouble(((const fmi2Real *)values)[i]);
}
static PyObject *make_integer(const void *values, size_t i) {
    return py.LongFromLong((long)((const fmi2Integer *)values)[i]);
}
static PyObject *make_boolean(const void *values, size_t i) {
    return py.BoolFromLong((long)((const fmi2Boolean *)values)[i]);
}
static PyObject *make_string(const void *values, size_t i) {
    const char *v = ((const fmi2String *)values)[i];
    return py.UnicodeFromString(v ? v : "");
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    BEGIN(c);
    status = set_values(s, KIND_REAL, vr, nvr, value, make_real, "fmi2SetReal");
    END();
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[]) {
    BEGIN(c);
    status = set_values(s, KIND_INTEGER, vr, nvr, value, make_integer, "fmi2SetInteger");
    END();
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[]) {
    BEGIN(c);
    status = set_values(s, KIND_BOOLEAN, vr, nvr, value, make_boolean, "fmi2SetBoolean");
    END();
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[]) {
    BEGIN(c);
    status = set_values(s, KIND_STRING, vr, nvr, (const void *)value, make_string, "fmi2SetString");
    END();
}

/* do_step(t, h); GIL held */
static fmi2Status step_values(Instance *s, fmi2Real t, fmi2Real h) {
    fmi2Status status = fmi2OK;
    PyObject *args[2] = {py.FloatFromDouble(t), py.FloatFromDouble(h)};
    PyObject *result = args[0] && args[1] ? py.Vectorcall(s->do_step, args, 2, NULL) : NULL;
    if (args[0]) py.DecRef(args[0]);
    if (args[1]) py.DecRef(args[1]);
    if (result == NULL) {
        status = python_failure(s, "fmi2DoStep");
    } else {
        int done = py.ObjectIsTrue(result);
        py.DecRef(result);
        if (done < 0) status = python_failure(s, "fmi2DoStep");
        else if (!done) status = fmi2Discard; /* pythonfmu: do_step returned False */
    }
    return status;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN(c);
    status = step_values(s, currentCommunicationPoint, communicationStepSize);
    END();
}

/* ------------------------------------------------------------------------ batched calls
 * wmrFmi2Batch (not part of FMI; a host that knows this runtime may look it up with dlsym):
 * the calls ops[0..n) in order in one entry, each exactly as its fmi2 function would do it
 * (fmi2Set/GetReal, Integer, Boolean with op->vr, op->nvr, op->values; fmi2DoStep(t, h)), with
 * the messages each logs forwarded after it. It stops after the first call whose status (its own
 * or the worst it logged) is above fmi2Warning, stores that call's index in *failed (else n)
 * and returns that status; otherwise the worst status of all. One GIL acquisition and one
 * foreign call instead of n: the master sets an instance's inputs, steps it and reads its
 * outputs with one call when nothing else happens in between. */
enum { WMR_SET_REAL, WMR_SET_INTEGER, WMR_SET_BOOLEAN, WMR_GET_REAL, WMR_GET_INTEGER,
       WMR_GET_BOOLEAN, WMR_DO_STEP };

typedef struct {
    int op;
    const fmi2ValueReference *vr;
    size_t nvr;
    void *values;
} WmrFmi2Call;

fmi2Status wmrFmi2Batch(fmi2Component c, const WmrFmi2Call ops[], size_t n, fmi2Real t,
                        fmi2Real h, size_t *failed) {
    BEGIN(c);
    size_t k = 0;
    fmi2Status worst = fmi2OK;
    for (; k < n; k++) {
        const WmrFmi2Call *o = &ops[k];
        fmi2Status st;
        switch (o->op) {
        case WMR_SET_REAL:
            st = set_values(s, KIND_REAL, o->vr, o->nvr, o->values, make_real, "fmi2SetReal");
            break;
        case WMR_SET_INTEGER:
            st = set_values(s, KIND_INTEGER, o->vr, o->nvr, o->values, make_integer,
                            "fmi2SetInteger");
            break;
        case WMR_SET_BOOLEAN:
            st = set_values(s, KIND_BOOLEAN, o->vr, o->nvr, o->values, make_boolean,
                            "fmi2SetBoolean");
            break;
        case WMR_GET_REAL:
            st = get_values(s, KIND_REAL, o->vr, o->nvr, o->values, store_real, "fmi2GetReal");
            break;
        case WMR_GET_INTEGER:
            st = get_values(s, KIND_INTEGER, o->vr, o->nvr, o->values, store_integer,
                            "fmi2GetInteger");
            break;
        case WMR_GET_BOOLEAN:
            st = get_values(s, KIND_BOOLEAN, o->vr, o->nvr, o->values, store_boolean,
                            "fmi2GetBoolean");
            break;
        case WMR_DO_STEP:
            st = step_values(s, t, h);
            break;
        default:
            report(s, fmi2Error, "wmrFmi2Batch: unknown call");
            st = fmi2Error;
        }
        drain_log(s); /* as after the separate call: its messages, and the worst of them */
        if (s->core.worst > st) st = s->core.worst;
        s->core.worst = fmi2OK;
        if (st > worst) worst = st;
        if (st > fmi2Warning || s->core.dead) break;
    }
    if (failed != NULL) *failed = k;
    status = worst;
    END();
}

/* wmrFmi2PyBatch (not part of FMI either): for a host that is itself the Python this runtime
 * runs in (our master), a Python callable ``batch(t, h) -> status`` bound to one list of calls:
 * wmrFmi2Batch(c, ops, n, t, h, failed) with those arguments, called as a builtin function
 * (METH_FASTCALL) instead of a foreign call through ctypes (argument conversion, the GIL
 * released and taken again: ≈ 1 µs a call). ``ops`` and ``failed`` must stay valid while the
 * callable lives; ``c`` while it is called. Returns a new reference, or NULL when this Python
 * lacks the C API it needs (the host then calls wmrFmi2Batch). Takes the GIL itself. */
typedef struct {
    Instance *s;
    const WmrFmi2Call *ops;
    size_t n;
    size_t *failed;
} PyBatch;

static PyObject *py_batch_call(PyObject *self, PyObject *const *args, Py_ssize_t_ nargs) {
    /* self: a bytes object holding the PyBatch (Python owns it: nothing of this library is
       needed to free it, which may happen after the library was unloaded) */
    char *data = NULL;
    Py_ssize_t_ size = 0;
    if (py.BytesAsStringAndSize(self, &data, &size) != 0) return NULL; /* (an exception is set) */
    PyBatch b;
    memcpy(&b, data, sizeof b);
    double t = 0.0, h = 0.0;
    if (nargs == 2) {
        t = py.FloatAsDouble(args[0]);
        h = py.FloatAsDouble(args[1]);
    }
    if (nargs != 2 || py.ErrOccurred()) { /* a misuse by the host: fmi2Error, named */
        py.ErrClear();
        report(b.s, fmi2Error, "wmrFmi2PyBatch: the call takes two floats, t and h");
        drain_log(b.s);
        if (b.failed != NULL) *b.failed = 0;
        return py.LongFromLong((long)fmi2Error);
    }
    return py.LongFromLong((long)wmrFmi2Batch(b.s, b.ops, b.n, t, h, b.failed));
}

/* PyMethodDef's layout (name, function, flags, doc); METH_FASTCALL = 0x0080. On the heap, made
   once per load of this library and never freed: a function object may outlive the library. */
typedef struct {
    const char *name;
    void *function;
    int flags;
    const char *doc;
} MethodDef;
static MethodDef *py_batch_def;

PyObject *wmrFmi2PyBatch(fmi2Component c, const WmrFmi2Call ops[], size_t n, size_t *failed) {
    Instance *s = (Instance *)c;
    if (s == NULL || !py.ready || py.CFunctionNewEx == NULL) return NULL;
    GILState gil = py.GILStateEnsure();
    if (py_batch_def == NULL) { /* (under the GIL) */
        MethodDef *def = (MethodDef *)calloc(1, sizeof *def);
        char *name = wmr_copy_string("wmrFmi2Batch");
        char *doc = wmr_copy_string("batch(t, h) -> status: wmrFmi2Batch of the bound calls");
        if (def && name && doc) {
            def->name = name;
            def->function = (void *)py_batch_call;
            def->flags = 0x0080;
            def->doc = doc;
            py_batch_def = def;
        } else {
            free(def);
            free(name);
            free(doc);
        }
    }
    PyObject *function = NULL;
    PyBatch b = {s, ops, n, failed};
    PyObject *bound = py_batch_def ? py.BytesFromStringAndSize((const char *)&b, sizeof b) : NULL;
    if (bound != NULL) {
        function = py.CFunctionNewEx(py_batch_def, bound, NULL);
        py.DecRef(bound); /* the function holds it */
    }
    if (function == NULL) py.ErrClear();
    py.GILStateRelease(gil);
    return function;
}

fmi2Status fmi2CancelStep(fmi2Component c) {
    BEGIN(c);
    report(s, fmi2Error, "fmi2CancelStep: fmi2DoStep never returns fmi2Pending here");
    status = fmi2Error;
    END();
}

/* ------------------------------------------------------------------------ FMU state */
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *state) {
    BEGIN(c);
    if (state == NULL || s->get_state == NULL) {
        report(s, fmi2Error, "fmi2GetFMUstate: NULL state pointer or no state support");
        status = fmi2Error;
    } else {
        PyObject *captured = py.CallNoArgs(s->get_state);
        if (captured == NULL) {
            status = python_failure(s, "fmi2GetFMUstate");
        } else {
            if (*state) py.DecRef((PyObject *)*state); /* FMI: an existing state is overwritten */
            *state = (fmi2FMUstate)captured;
        }
    }
    END();
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate state) {
    BEGIN(c);
    if (state == NULL || s->set_state == NULL) {
        report(s, fmi2Error, "fmi2SetFMUstate: NULL state or no state support");
        status = fmi2Error;
    } else {
        status = call_result(s, py.CallOneArg(s->set_state, (PyObject *)state), "fmi2SetFMUstate");
    }
    END();
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *state) {
    Instance *s = (Instance *)c;
    if (s == NULL) return fmi2Error;
    if (state == NULL || *state == NULL) return fmi2OK;
    GILState gil = py.GILStateEnsure();
    py.DecRef((PyObject *)*state);
    py.GILStateRelease(gil);
    *state = NULL;
    return fmi2OK;
}

/* bytes of ``state`` (new reference) or NULL with a Python exception */
static PyObject *state_bytes(Instance *s, fmi2FMUstate state) {
    if (s->to_bytes == NULL) return NULL;
    return py.CallOneArg(s->to_bytes, (PyObject *)state);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate state, size_t *size) {
    BEGIN(c);
    PyObject *bytes = state && size ? state_bytes(s, state) : NULL;
    char *data;
    Py_ssize_t_ length;
    if (bytes == NULL || py.BytesAsStringAndSize(bytes, &data, &length) != 0) {
        status = state && size ? python_failure(s, "fmi2SerializedFMUstateSize") : fmi2Error;
        if (!(state && size)) report(s, fmi2Error, "fmi2SerializedFMUstateSize: NULL argument");
    } else {
        *size = (size_t)length;
    }
    if (bytes) py.DecRef(bytes);
    END();
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate state, fmi2Byte serialized[],
                                 size_t size) {
    BEGIN(c);
    PyObject *bytes = state && serialized ? state_bytes(s, state) : NULL;
    char *data;
    Py_ssize_t_ length;
    if (bytes == NULL || py.BytesAsStringAndSize(bytes, &data, &length) != 0) {
        status = state && serialized ? python_failure(s, "fmi2SerializeFMUstate") : fmi2Error;
        if (!(state && serialized)) report(s, fmi2Error, "fmi2SerializeFMUstate: NULL argument");
    } else if ((size_t)length > size) {
        char message[200];
        snprintf(message, sizeof message, "fmi2SerializeFMUstate: the state needs %ld bytes, the "
                 "buffer has %zu", (long)length, size);
        report(s, fmi2Error, message);
        status = fmi2Error;
    } else {
        memcpy(serialized, data, (size_t)length);
    }
    if (bytes) py.DecRef(bytes);
    END();
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte serialized[], size_t size,
                                   fmi2FMUstate *state) {
    BEGIN(c);
    if (serialized == NULL || state == NULL || s->from_bytes == NULL) {
        report(s, fmi2Error, "fmi2DeSerializeFMUstate: NULL argument or no state support");
        status = fmi2Error;
    } else {
        PyObject *bytes = py.BytesFromStringAndSize(serialized, (Py_ssize_t_)size);
        PyObject *restored = bytes ? py.CallOneArg(s->from_bytes, bytes) : NULL;
        if (bytes) py.DecRef(bytes);
        if (restored == NULL) {
            status = python_failure(s, "fmi2DeSerializeFMUstate");
        } else {
            if (*state) py.DecRef((PyObject *)*state);
            *state = (fmi2FMUstate)restored;
        }
    }
    END();
}

/* ------------------------------------------------------------------------ not supported */
static fmi2Status unsupported(fmi2Component c, const char *what) {
    Instance *s = (Instance *)c;
    if (s == NULL) return fmi2Error;
    char message[200];
    snprintf(message, sizeof message, "%s is not supported by this FMU", what);
    emit(s, fmi2Error, "logStatusError", message);
    return fmi2Error;
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[]) {
    (void)u; (void)nu; (void)z; (void)nz; (void)dv; (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                       const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                                        const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)nvr; (void)order; (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

/* fmi2DoStep never returns fmi2Pending, so there is no asynchronous status to ask for. */
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Status *value) {
    (void)kind; (void)value;
    return c ? fmi2Discard : fmi2Error;
}
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Real *value) {
    (void)kind; (void)value;
    return c ? fmi2Discard : fmi2Error;
}
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Integer *value) {
    (void)kind; (void)value;
    return c ? fmi2Discard : fmi2Error;
}
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind kind, fmi2Boolean *value) {
    (void)kind; (void)value;
    return c ? fmi2Discard : fmi2Error;
}
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind kind, fmi2String *value) {
    (void)kind; (void)value;
    return c ? fmi2Discard : fmi2Error;
}

