/*
 * wmr-fmu FMI 3.0 runtime: the binary of the FMI 3 FMUs built from pythonfmu3 slaves (Linux /
 * macOS), for Co-Simulation and Model Exchange.
 *
 * It replaces pythonfmu3's C++ export library and drives the same Python slave object (a
 * pythonfmu3 Fmi3SlaveBase subclass, resources/<module>.py) through Python's C API, with the
 * properties of our FMI 2 runtime (wmr_fmi_runtime.c), whose core it shares (wmr_fmi_common.c):
 *
 *  - Drop-in: links nothing but libc/libdl; uses the host's Python if the process runs one, else
 *    finds and starts one itself (WMR_FMU_PYTHON, the build record, python3.X on PATH, libpython
 *    folders). A native host sets nothing up.
 *  - Checked before Python is touched: resourcePath (a plain path as FMI 3 passes it, or any file
 *    URI form), the runtime manifest resources/wmr_fmu_runtime.txt, the instantiationToken and
 *    modelIdentifier, slavemodule.txt, the slave script and every bundled file. Any failure:
 *    fmi3InstantiateCoSimulation / fmi3InstantiateModelExchange return NULL after one message.
 *  - Statuses: a call returns the worst of its own status and the statuses the slave logged
 *    during it; an escaped Python exception is fmi3Fatal (the instance then refuses further
 *    calls; fmi3FreeInstance still frees it), a KeyboardInterrupt is fmi3Error.
 *  - Log filtering: status >= fmi3Error always reaches the host's logMessage; others when the
 *    host enabled logging (with its category filter).
 *
 * The Python side (what pythonfmu3's own runtime calls): the class named in the manifest, created
 * with instance_name, resources and visible; get_<type>(vrs) / set_<type>(vrs, values) for
 * float64, int32, int64, uint64, boolean, string (and float32, int8, uint8, int16, uint16, uint32
 * when the slave defines them), the values flattened over array variables (nValues);
 * setup_experiment(start) and enter_initialization_mode() at fmi3EnterInitializationMode,
 * exit_initialization_mode, terminate, do_step(t, h) returning a bool or an Fmi3StepResult
 * (status, eventHandlingNeeded, terminateSimulation, earlyReturn); _get_fmu_state,
 * _set_fmu_state, _fmu_state_to_bytes / _fmu_state_from_bytes (class methods); the log queue
 * (_get_log_queue). Model Exchange: set_time, get_number_of_continuous_states,
 * get_continuous_states, set_continuous_states, get_continuous_state_derivatives,
 * get_nominals_of_continuous_states, get_number_of_event_indicators, get_event_indicators,
 * update_discrete_states. fmi3Reset creates the slave object anew.
 *
 * Not supported (fmi3Error with a message): Scheduled Execution, Binary and Clock variables,
 * clock intervals and shifts, directional and adjoint derivatives, output derivatives, variable
 * dependencies, fmi3EvaluateDiscreteStates. fmi3DoStep never returns early by itself and never
 * calls intermediateUpdate.
 */
#define _GNU_SOURCE
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"
#include "wmr_fmi_common.h"

/* ------------------------------------------------------------------------ value kinds */
enum {
    KIND_FLOAT32, KIND_FLOAT64, KIND_INT8, KIND_UINT8, KIND_INT16, KIND_UINT16, KIND_INT32,
    KIND_UINT32, KIND_INT64, KIND_UINT64, KIND_BOOLEAN, KIND_STRING, KINDS
};

static const struct {
    const char *get, *set, *type;
} KIND_NAMES[KINDS] = {
    {"get_float32", "set_float32", "Float32"}, {"get_float64", "set_float64", "Float64"},
    {"get_int8", "set_int8", "Int8"},          {"get_uint8", "set_uint8", "UInt8"},
    {"get_int16", "set_int16", "Int16"},       {"get_uint16", "set_uint16", "UInt16"},
    {"get_int32", "set_int32", "Int32"},       {"get_uint32", "set_uint32", "UInt32"},
    {"get_int64", "set_int64", "Int64"},       {"get_uint64", "set_uint64", "UInt64"},
    {"get_boolean", "set_boolean", "Boolean"}, {"get_string", "set_string", "String"},
};

typedef struct {
    fmi3ValueReference *refs;
    size_t n;
    PyObject *tuple; /* the Python tuple of these references, reused while they repeat */
} ReferenceCache;

typedef struct {
    WmrCore core; /* first: logging state, worst status of the call, dead (wmr_fmi_common.h) */
    char *name;
    char *resources;
    fmi3Boolean visible;
    int model_exchange;
    fmi3Boolean early_return_allowed;
    fmi3InstanceEnvironment environment;
    fmi3LogMessageCallback log_message;
    PyObject *cls, *instance, *log_queue;
    PyObject *setup_experiment, *enter_initialization_mode, *exit_initialization_mode, *do_step,
        *terminate, *get_state, *set_state, *to_bytes, *from_bytes;
    PyObject *set_time, *get_n_states, *get_states, *set_states, *get_derivatives, *get_nominals,
        *get_n_indicators, *get_indicators, *update_discrete_states;
    PyObject *get[KINDS], *set[KINDS];
    ReferenceCache get_refs[KINDS], set_refs[KINDS];
    PyObject *strings; /* keeps the last fmi3GetString results alive */
} Instance;

/* ------------------------------------------------------------------------ logging */
static void sink(WmrCore *core, int status, const char *category, const char *text) {
    const Instance *s = (const Instance *)core;
    if (s->log_message) s->log_message(s->environment, (fmi3Status)status, category, text);
}

static void report(Instance *s, fmi3Status status, const char *text) {
    wmr_report(&s->core, status, text);
}

static void report_before_instance(fmi3InstanceEnvironment environment,
                                   fmi3LogMessageCallback log_message, const char *text) {
    if (log_message) log_message(environment, fmi3Error, "logStatusError", text);
}

static void drain_log(Instance *s) { wmr_drain_log(&s->core, s->log_queue); }

static fmi3Status python_failure(Instance *s, const char *what) {
    return (fmi3Status)wmr_python_failure(&s->core, what);
}

/* ------------------------------------------------------------------------ instances */
static void release_slave(Instance *s) {
    PyObject **objects[] = {
        &s->instance, &s->log_queue, &s->setup_experiment, &s->enter_initialization_mode,
        &s->exit_initialization_mode, &s->do_step, &s->terminate, &s->get_state, &s->set_state,
        &s->to_bytes, &s->from_bytes, &s->set_time, &s->get_n_states, &s->get_states,
        &s->set_states, &s->get_derivatives, &s->get_nominals, &s->get_n_indicators,
        &s->get_indicators, &s->update_discrete_states, &s->strings};
    for (size_t i = 0; i < sizeof objects / sizeof objects[0]; i++) wmr_decref(objects[i]);
    for (int k = 0; k < KINDS; k++) {
        wmr_decref(&s->get[k]);
        wmr_decref(&s->set[k]);
    }
}

/* Create the Python slave object (instantiation, fmi3Reset); GIL held. 1 on success. */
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
    wmr_decref(&args);
    wmr_decref(&kwargs);
    wmr_decref(&name);
    wmr_decref(&resources);
    wmr_decref(&visible);
    if (s->instance == NULL) {
        char exception[2048];
        wmr_take_exception(exception, sizeof exception);
        snprintf(error, error_size, "creating the slave %s failed: %s", s->name, exception);
        return 0;
    }
    PyObject *get_log_queue = wmr_method("_get_log_queue", s->instance);
    s->log_queue = get_log_queue ? py.CallNoArgs(get_log_queue) : NULL;
    wmr_decref(&get_log_queue);
    if (s->log_queue == NULL || py.ListSize(s->log_queue) < 0) {
        py.ErrClear();
        snprintf(error, error_size, "the slave class is not a pythonfmu3 Fmi3Slave (no log queue)");
        return 0;
    }
    PyObject *o = s->instance;
    s->setup_experiment = wmr_method("setup_experiment", o);
    s->enter_initialization_mode = wmr_method("enter_initialization_mode", o);
    s->exit_initialization_mode = wmr_method("exit_initialization_mode", o);
    s->do_step = wmr_method("do_step", o);
    s->terminate = wmr_method("terminate", o);
    s->get_state = wmr_method("_get_fmu_state", o);
    s->set_state = wmr_method("_set_fmu_state", o);
    s->to_bytes = wmr_method("_fmu_state_to_bytes", s->cls);
    s->from_bytes = wmr_method("_fmu_state_from_bytes", s->cls);
    s->set_time = wmr_method("set_time", o);
    s->get_n_states = wmr_method("get_number_of_continuous_states", o);
    s->get_states = wmr_method("get_continuous_states", o);
    s->set_states = wmr_method("set_continuous_states", o);
    s->get_derivatives = wmr_method("get_continuous_state_derivatives", o);
    s->get_nominals = wmr_method("get_nominals_of_continuous_states", o);
    s->get_n_indicators = wmr_method("get_number_of_event_indicators", o);
    s->get_indicators = wmr_method("get_event_indicators", o);
    s->update_discrete_states = wmr_method("update_discrete_states", o);
    for (int k = 0; k < KINDS; k++) {
        s->get[k] = wmr_method(KIND_NAMES[k].get, o);
        s->set[k] = wmr_method(KIND_NAMES[k].set, o);
    }
    if (!(s->enter_initialization_mode && s->exit_initialization_mode && s->terminate &&
          s->get[KIND_FLOAT64] && s->set[KIND_FLOAT64])) {
        snprintf(error, error_size, "the slave class lacks the pythonfmu3 Fmi3SlaveBase methods");
        return 0;
    }
    if (s->model_exchange &&
        !(s->get_derivatives && s->get_states && s->set_states && s->get_n_states && s->set_time)) {
        snprintf(error, error_size, "the slave class does not implement Model Exchange (no "
                 "get_continuous_state_derivatives; derive it from pythonfmu3's ModelExchange)");
        return 0;
    }
    if (!s->model_exchange && s->do_step == NULL) {
        snprintf(error, error_size, "the slave class does not implement Co-Simulation (no do_step)");
        return 0;
    }
    wmr_drain_log(&s->core, s->log_queue);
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

static fmi3Instance instantiate(fmi3String instanceName, fmi3String instantiationToken,
                                fmi3String resourcePath, fmi3Boolean visible,
                                fmi3Boolean loggingOn, int model_exchange,
                                fmi3Boolean earlyReturnAllowed,
                                fmi3InstanceEnvironment environment,
                                fmi3LogMessageCallback logMessage) {
    const char *name = instanceName ? instanceName : "";
    char error[MESSAGE_SIZE] = "";
    char resources[PATH_SIZE];
    if (!wmr_parse_resource_location(resourcePath, 0, "resourcePath", resources, sizeof resources,
                                     error, sizeof error)) {
        report_before_instance(environment, logMessage, error);
        return NULL;
    }
    WmrManifest manifest;
    char module[512];
    if (!wmr_read_manifest(resources, &manifest, error, sizeof error)) {
        report_before_instance(environment, logMessage, error);
        return NULL;
    }
    static const WmrTokenName token_name = {"instantiationToken", "instantiationToken"};
    int checked = wmr_check_archive(resources, &manifest, instantiationToken, &token_name, module,
                                    sizeof module, error, sizeof error);
    if (checked) checked = wmr_ensure_python(&manifest, error, sizeof error);
    if (!checked) {
        wmr_free_manifest(&manifest);
        report_before_instance(environment, logMessage, error);
        return NULL;
    }
    Instance *s = (Instance *)calloc(1, sizeof(Instance));
    if (s == NULL) {
        wmr_free_manifest(&manifest);
        return NULL;
    }
    s->core.sink = sink;
    s->core.host_logging = loggingOn;
    s->name = wmr_copy_string(name);
    s->resources = wmr_copy_string(resources);
    s->visible = visible;
    s->model_exchange = model_exchange;
    s->early_return_allowed = earlyReturnAllowed;
    s->environment = environment;
    s->log_message = logMessage;

    GILState gil = py.GILStateEnsure();
    int ok = wmr_load_slave_class(resources, module, manifest.slave_class, &s->cls, error,
                                  sizeof error) &&
             create_slave(s, error, sizeof error);
    if (!ok) {
        release_slave(s);
        wmr_decref(&s->cls);
    }
    py.GILStateRelease(gil);
    wmr_free_manifest(&manifest);
    if (!ok) {
        report_before_instance(environment, logMessage, error);
        free_instance(s);
        return NULL;
    }
    return (fmi3Instance)s;
}

const char *fmi3GetVersion(void) { return fmi3Version; }

fmi3Instance fmi3InstantiateCoSimulation(fmi3String instanceName, fmi3String instantiationToken,
                                         fmi3String resourcePath, fmi3Boolean visible,
                                         fmi3Boolean loggingOn, fmi3Boolean eventModeUsed,
                                         fmi3Boolean earlyReturnAllowed,
                                         const fmi3ValueReference requiredIntermediateVariables[],
                                         size_t nRequiredIntermediateVariables,
                                         fmi3InstanceEnvironment instanceEnvironment,
                                         fmi3LogMessageCallback logMessage,
                                         fmi3IntermediateUpdateCallback intermediateUpdate) {
    /* eventModeUsed: accepted (event mode is a no-op for these slaves); intermediate variables
       are never offered (intermediateUpdate is not called, which FMI 3.0 allows). */
    (void)eventModeUsed; (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables; (void)intermediateUpdate;
    return instantiate(instanceName, instantiationToken, resourcePath, visible, loggingOn, 0,
                       earlyReturnAllowed, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String instanceName, fmi3String instantiationToken,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn,
                                          fmi3InstanceEnvironment instanceEnvironment,
                                          fmi3LogMessageCallback logMessage) {
    return instantiate(instanceName, instantiationToken, resourcePath, visible, loggingOn, 1,
                       fmi3False, instanceEnvironment, logMessage);
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String instanceName, fmi3String instantiationToken, fmi3String resourcePath,
    fmi3Boolean visible, fmi3Boolean loggingOn, fmi3InstanceEnvironment instanceEnvironment,
    fmi3LogMessageCallback logMessage, fmi3ClockUpdateCallback clockUpdate,
    fmi3LockPreemptionCallback lockPreemption, fmi3UnlockPreemptionCallback unlockPreemption) {
    (void)instanceName; (void)instantiationToken; (void)resourcePath; (void)visible;
    (void)loggingOn; (void)clockUpdate; (void)lockPreemption; (void)unlockPreemption;
    report_before_instance(instanceEnvironment, logMessage,
                           "fmi3InstantiateScheduledExecution: this FMU supports Co-Simulation "
                           "and Model Exchange only");
    return NULL;
}

void fmi3FreeInstance(fmi3Instance c) {
    Instance *s = (Instance *)c;
    if (s == NULL) return;
    GILState gil = py.GILStateEnsure();
    for (int k = 0; k < KINDS; k++) {
        wmr_decref(&s->get_refs[k].tuple);
        wmr_decref(&s->set_refs[k].tuple);
    }
    release_slave(s);
    wmr_decref(&s->cls);
    py.GILStateRelease(gil);
    free_instance(s);
}

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean loggingOn, size_t nCategories,
                               const fmi3String categories[]) {
    Instance *s = (Instance *)c;
    if (s == NULL) return fmi3Error;
    return wmr_set_logging(&s->core, loggingOn, nCategories, (const char *const *)categories)
               ? fmi3OK : fmi3Error;
}

/* Every FMI call: refuse a dead instance, take the GIL, return max(status, worst logged). */
#define BEGIN(c)                                                                          \
    Instance *s = (Instance *)(c);                                                        \
    if (s == NULL) return fmi3Error;                                                      \
    if (s->core.dead) {                                                                   \
        wmr_emit(&s->core, fmi3Fatal, "logStatusFatal",                                   \
                 "instance is unusable after a fatal error");                             \
        return fmi3Fatal;                                                                 \
    }                                                                                     \
    GILState gil_ = py.GILStateEnsure();                                                  \
    s->core.worst = fmi3OK;                                                               \
    fmi3Status status = fmi3OK

#define END()                                                                             \
    drain_log(s);                                                                         \
    py.GILStateRelease(gil_);                                                             \
    return status > (fmi3Status)s->core.worst ? status : (fmi3Status)s->core.worst

static fmi3Status call_result(Instance *s, PyObject *result, const char *what) {
    if (result == NULL) return python_failure(s, what);
    py.DecRef(result);
    return fmi3OK;
}

/* A function that needs the other interface type: fmi3Error with a message. */
static fmi3Status wrong_interface(Instance *s, const char *what) {
    char message[300];
    snprintf(message, sizeof message, "%s: not available, the instance was created for %s", what,
             s->model_exchange ? "Model Exchange" : "Co-Simulation");
    report(s, fmi3Error, message);
    return fmi3Error;
}

/* ------------------------------------------------------------------------ modes */
fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined,
                                       fmi3Float64 tolerance, fmi3Float64 startTime,
                                       fmi3Boolean stopTimeDefined, fmi3Float64 stopTime) {
    (void)toleranceDefined; (void)tolerance; (void)stopTimeDefined; (void)stopTime;
    BEGIN(c);
    PyObject *start = py.FloatFromDouble(startTime);
    if (start == NULL) status = python_failure(s, "fmi3EnterInitializationMode");
    if (status == fmi3OK && s->setup_experiment) /* FMI 2's fmi2SetupExperiment(startTime) */
        status = call_result(s, py.CallOneArg(s->setup_experiment, start),
                             "fmi3EnterInitializationMode");
    if (status == fmi3OK && s->model_exchange) /* the model's time starts at startTime */
        status = call_result(s, py.CallOneArg(s->set_time, start), "fmi3EnterInitializationMode");
    if (start) py.DecRef(start);
    if (status == fmi3OK)
        status = call_result(s, py.CallNoArgs(s->enter_initialization_mode),
                             "fmi3EnterInitializationMode");
    END();
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c) {
    BEGIN(c);
    status = call_result(s, py.CallNoArgs(s->exit_initialization_mode),
                         "fmi3ExitInitializationMode");
    END();
}

/* Mode changes with nothing to do on the Python side (as pythonfmu3's own runtime). */
fmi3Status fmi3EnterEventMode(fmi3Instance c) {
    BEGIN(c);
    END();
}

fmi3Status fmi3EnterStepMode(fmi3Instance c) {
    BEGIN(c);
    if (s->model_exchange) status = wrong_interface(s, "fmi3EnterStepMode");
    END();
}

fmi3Status fmi3EnterContinuousTimeMode(fmi3Instance c) {
    BEGIN(c);
    if (!s->model_exchange) status = wrong_interface(s, "fmi3EnterContinuousTimeMode");
    END();
}

/* Structural parameters are set with the ordinary setters while in configuration mode. */
fmi3Status fmi3EnterConfigurationMode(fmi3Instance c) {
    BEGIN(c);
    END();
}

fmi3Status fmi3ExitConfigurationMode(fmi3Instance c) {
    BEGIN(c);
    END();
}

fmi3Status fmi3Terminate(fmi3Instance c) {
    BEGIN(c);
    status = call_result(s, py.CallNoArgs(s->terminate), "fmi3Terminate");
    END();
}

fmi3Status fmi3Reset(fmi3Instance c) {
    BEGIN(c);
    char error[MESSAGE_SIZE];
    for (int k = 0; k < KINDS; k++) { /* the new object may answer other methods */
        wmr_decref(&s->get_refs[k].tuple);
        wmr_decref(&s->set_refs[k].tuple);
    }
    if (!create_slave(s, error, sizeof error)) {
        report(s, fmi3Fatal, error);
        s->core.dead = 1;
        status = fmi3Fatal;
    }
    END();
}

/* ------------------------------------------------------------------------ getters, setters */
/* The Python tuple of ``vr`` (cached while the host repeats the same references); borrowed. */
static PyObject *reference_tuple(ReferenceCache *cache, const fmi3ValueReference vr[], size_t nvr) {
    if (cache->tuple && cache->n == nvr &&
        (nvr == 0 || memcmp(cache->refs, vr, nvr * sizeof *vr) == 0))
        return cache->tuple;
    wmr_decref(&cache->tuple);
    free(cache->refs);
    cache->refs = NULL;
    cache->n = 0;
    PyObject *tuple = py.TupleNew((Py_ssize_t_)nvr);
    if (tuple == NULL) return NULL;
    for (size_t i = 0; i < nvr; i++) {
        PyObject *item = py.LongFromUnsignedLongLong(vr[i]);
        if (item == NULL || py.TupleSetItem(tuple, (Py_ssize_t_)i, item) != 0) {
            py.DecRef(tuple);
            return NULL;
        }
    }
    cache->refs = (fmi3ValueReference *)malloc((nvr ? nvr : 1) * sizeof *vr);
    if (cache->refs == NULL) {
        py.DecRef(tuple);
        return NULL;
    }
    if (nvr) memcpy(cache->refs, vr, nvr * sizeof *vr);
    cache->n = nvr;
    cache->tuple = tuple;
    return tuple;
}

/* An integer item: a Python int, or an object with an int ``value`` (pythonfmu3's get_uint64
   returns ctypes.c_uint64). New reference or NULL with an exception. */
static PyObject *integer_of(PyObject *item) {
    long long probe = py.LongAsLongLong(item);
    if (!(probe == -1 && py.ErrOccurred())) {
        py.IncRef(item);
        return item;
    }
    py.ErrClear(); /* overflow (a large UInt64) or not an int */
    unsigned long long big = py.LongAsUnsignedLongLong(item);
    if (!(big == (unsigned long long)-1 && py.ErrOccurred())) {
        py.IncRef(item);
        return item;
    }
    py.ErrClear();
    PyObject *value = py.GetAttrString(item, "value");
    if (value == NULL) {
        py.LongAsLongLong(item); /* the original TypeError for the message */
        return NULL;
    }
    return value;
}

/* Convert one item into values[i] of ``kind``; 0 with a message in ``why`` (and no pending
   Python exception) if it is not convertible. */
static int store(int kind, PyObject *item, size_t i, void *values, char *why, size_t why_size) {
    if (kind == KIND_FLOAT64 || kind == KIND_FLOAT32) {
        double v = py.FloatAsDouble(item);
        if (v == -1.0 && py.ErrOccurred()) goto python_error;
        if (kind == KIND_FLOAT64) ((fmi3Float64 *)values)[i] = v;
        else ((fmi3Float32 *)values)[i] = (fmi3Float32)v;
        return 1;
    }
    if (kind == KIND_BOOLEAN) {
        int v = py.ObjectIsTrue(item);
        if (v < 0) goto python_error;
        ((fmi3Boolean *)values)[i] = v ? fmi3True : fmi3False;
        return 1;
    }
    if (kind == KIND_STRING) {
        const char *v = py.UnicodeAsUTF8(item); /* valid while s->strings holds the result */
        if (v == NULL) goto python_error;
        ((fmi3String *)values)[i] = v;
        return 1;
    }
    PyObject *number = integer_of(item);
    if (number == NULL) goto python_error;
    if (kind == KIND_UINT64) {
        unsigned long long v = py.LongAsUnsignedLongLong(number);
        py.DecRef(number);
        if (v == (unsigned long long)-1 && py.ErrOccurred()) goto python_error;
        ((fmi3UInt64 *)values)[i] = v;
        return 1;
    }
    long long v = py.LongAsLongLong(number);
    py.DecRef(number);
    if (v == -1 && py.ErrOccurred()) goto python_error;
    static const long long low[KINDS] = {[KIND_INT8] = INT8_MIN, [KIND_UINT8] = 0,
                                         [KIND_INT16] = INT16_MIN, [KIND_UINT16] = 0,
                                         [KIND_INT32] = INT32_MIN, [KIND_UINT32] = 0,
                                         [KIND_INT64] = LLONG_MIN};
    static const long long high[KINDS] = {[KIND_INT8] = INT8_MAX, [KIND_UINT8] = UINT8_MAX,
                                          [KIND_INT16] = INT16_MAX, [KIND_UINT16] = UINT16_MAX,
                                          [KIND_INT32] = INT32_MAX, [KIND_UINT32] = UINT32_MAX,
                                          [KIND_INT64] = LLONG_MAX};
    if (v < low[kind] || v > high[kind]) {
        snprintf(why, why_size, "%lld is out of the %s range", v, KIND_NAMES[kind].type);
        return 0;
    }
    switch (kind) {
    case KIND_INT8: ((fmi3Int8 *)values)[i] = (fmi3Int8)v; break;
    case KIND_UINT8: ((fmi3UInt8 *)values)[i] = (fmi3UInt8)v; break;
    case KIND_INT16: ((fmi3Int16 *)values)[i] = (fmi3Int16)v; break;
    case KIND_UINT16: ((fmi3UInt16 *)values)[i] = (fmi3UInt16)v; break;
    case KIND_INT32: ((fmi3Int32 *)values)[i] = (fmi3Int32)v; break;
    case KIND_UINT32: ((fmi3UInt32 *)values)[i] = (fmi3UInt32)v; break;
    default: ((fmi3Int64 *)values)[i] = (fmi3Int64)v; break;
    }
    return 1;
python_error:
    wmr_take_exception(why, why_size);
    return 0;
}

static PyObject *make(int kind, const void *values, size_t i) {
    switch (kind) {
    case KIND_FLOAT32: return py.FloatFromDouble(((const fmi3Float32 *)values)[i]);
    case KIND_FLOAT64: return py.FloatFromDouble(((const fmi3Float64 *)values)[i]);
    case KIND_INT8: return py.LongFromLongLong(((const fmi3Int8 *)values)[i]);
    case KIND_UINT8: return py.LongFromLongLong(((const fmi3UInt8 *)values)[i]);
    case KIND_INT16: return py.LongFromLongLong(((const fmi3Int16 *)values)[i]);
    case KIND_UINT16: return py.LongFromLongLong(((const fmi3UInt16 *)values)[i]);
    case KIND_INT32: return py.LongFromLongLong(((const fmi3Int32 *)values)[i]);
    case KIND_UINT32: return py.LongFromLongLong(((const fmi3UInt32 *)values)[i]);
    case KIND_INT64: return py.LongFromLongLong(((const fmi3Int64 *)values)[i]);
    case KIND_UINT64: return py.LongFromUnsignedLongLong(((const fmi3UInt64 *)values)[i]);
    case KIND_BOOLEAN: return py.BoolFromLong(((const fmi3Boolean *)values)[i]);
    default: {
        const char *v = ((const fmi3String *)values)[i];
        return py.UnicodeFromString(v ? v : "");
    }
    }
}

/* Read ``n`` floats from the sequence ``result`` into ``out`` (what: the function, for
   messages); consumes ``result``. */
static fmi3Status store_floats(Instance *s, PyObject *result, fmi3Float64 out[], size_t n,
                               const char *what, const char *method_name) {
    if (result == NULL) return python_failure(s, what);
    fmi3Status status = fmi3OK;
    Py_ssize_t_ got = py.SequenceSize(result);
    char message[1400];
    if (got != (Py_ssize_t_)n) {
        if (got < 0) py.ErrClear();
        snprintf(message, sizeof message, "%s: the slave's %s returned %ld values, the host asked "
                 "for %zu", what, method_name, (long)got, n);
        report(s, fmi3Error, message);
        status = fmi3Error;
    } else {
        for (size_t i = 0; i < n; i++) {
            PyObject *item = py.SequenceGetItem(result, (Py_ssize_t_)i);
            char why[1024] = "";
            int ok = item != NULL ? store(KIND_FLOAT64, item, i, out, why, sizeof why)
                                  : (wmr_take_exception(why, sizeof why), 0);
            if (item) py.DecRef(item);
            if (!ok) {
                snprintf(message, sizeof message, "%s: value %zu is not a number: %s", what, i, why);
                report(s, fmi3Error, message);
                status = fmi3Error;
                break;
            }
        }
    }
    py.DecRef(result);
    return status;
}

static fmi3Status get_values(Instance *s, int kind, const fmi3ValueReference vr[], size_t nvr,
                             void *values, size_t nValues, const char *what) {
    char message[1400];
    if ((nvr > 0 && vr == NULL) || (nValues > 0 && values == NULL)) {
        snprintf(message, sizeof message, "%s: NULL value reference or value array", what);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    if (s->get[kind] == NULL) {
        snprintf(message, sizeof message, "%s: the slave has no %s (no %s variables)", what,
                 KIND_NAMES[kind].get, KIND_NAMES[kind].type);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    PyObject *refs = reference_tuple(&s->get_refs[kind], vr, nvr);
    if (refs == NULL) return python_failure(s, what);
    PyObject *result = py.CallOneArg(s->get[kind], refs);
    if (result == NULL) return python_failure(s, what);
    fmi3Status status = fmi3OK;
    Py_ssize_t_ n = py.SequenceSize(result);
    if (n != (Py_ssize_t_)nValues) {
        if (n < 0) py.ErrClear();
        snprintf(message, sizeof message, "%s: the slave returned %ld values for %zu references, "
                 "the host asked for nValues = %zu", what, (long)n, nvr, nValues);
        report(s, fmi3Error, message);
        status = fmi3Error;
    } else {
        for (size_t i = 0; i < nValues; i++) {
            PyObject *item = py.SequenceGetItem(result, (Py_ssize_t_)i);
            char why[1024] = "";
            int ok = item != NULL ? store(kind, item, i, values, why, sizeof why)
                                  : (wmr_take_exception(why, sizeof why), 0);
            if (item) py.DecRef(item);
            if (!ok) {
                snprintf(message, sizeof message, "%s: value %zu is not convertible to %s: %s",
                         what, i, KIND_NAMES[kind].type, why);
                report(s, fmi3Error, message);
                status = fmi3Error;
                break;
            }
        }
    }
    if (kind == KIND_STRING && status == fmi3OK) {
        wmr_decref(&s->strings); /* the strings handed out last time may go now */
        s->strings = result;
    } else {
        py.DecRef(result);
    }
    return status;
}

static fmi3Status set_values(Instance *s, int kind, const fmi3ValueReference vr[], size_t nvr,
                             const void *values, size_t nValues, const char *what) {
    char message[400];
    if ((nvr > 0 && vr == NULL) || (nValues > 0 && values == NULL)) {
        snprintf(message, sizeof message, "%s: NULL value reference or value array", what);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    if (s->set[kind] == NULL) {
        snprintf(message, sizeof message, "%s: the slave has no %s (no %s variables)", what,
                 KIND_NAMES[kind].set, KIND_NAMES[kind].type);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    PyObject *refs = reference_tuple(&s->set_refs[kind], vr, nvr);
    PyObject *items = refs ? py.ListNew((Py_ssize_t_)nValues) : NULL;
    if (items == NULL) return python_failure(s, what);
    for (size_t i = 0; i < nValues; i++) {
        PyObject *item = make(kind, values, i);
        if (item == NULL || py.ListSetItem(items, (Py_ssize_t_)i, item) != 0) { /* steals item */
            py.DecRef(items);
            return python_failure(s, what);
        }
    }
    PyObject *args[2] = {refs, items};
    PyObject *result = py.Vectorcall(s->set[kind], args, 2, NULL);
    py.DecRef(items);
    return call_result(s, result, what);
}

#define GETTER(Type, KIND, CType)                                                             \
    fmi3Status fmi3Get##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,       \
                             CType values[], size_t nValues) {                                \
        BEGIN(c);                                                                             \
        status = get_values(s, KIND, vr, nvr, (void *)values, nValues, "fmi3Get" #Type);      \
        END();                                                                                \
    }
#define SETTER(Type, KIND, CType)                                                             \
    fmi3Status fmi3Set##Type(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,       \
                             const CType values[], size_t nValues) {                          \
        BEGIN(c);                                                                             \
        status = set_values(s, KIND, vr, nvr, (const void *)values, nValues, "fmi3Set" #Type); \
        END();                                                                                \
    }

GETTER(Float32, KIND_FLOAT32, fmi3Float32)
GETTER(Float64, KIND_FLOAT64, fmi3Float64)
GETTER(Int8, KIND_INT8, fmi3Int8)
GETTER(UInt8, KIND_UINT8, fmi3UInt8)
GETTER(Int16, KIND_INT16, fmi3Int16)
GETTER(UInt16, KIND_UINT16, fmi3UInt16)
GETTER(Int32, KIND_INT32, fmi3Int32)
GETTER(UInt32, KIND_UINT32, fmi3UInt32)
GETTER(Int64, KIND_INT64, fmi3Int64)
GETTER(UInt64, KIND_UINT64, fmi3UInt64)
GETTER(Boolean, KIND_BOOLEAN, fmi3Boolean)
GETTER(String, KIND_STRING, fmi3String)
SETTER(Float32, KIND_FLOAT32, fmi3Float32)
SETTER(Float64, KIND_FLOAT64, fmi3Float64)
SETTER(Int8, KIND_INT8, fmi3Int8)
SETTER(UInt8, KIND_UINT8, fmi3UInt8)
SETTER(Int16, KIND_INT16, fmi3Int16)
SETTER(UInt16, KIND_UINT16, fmi3UInt16)
SETTER(Int32, KIND_INT32, fmi3Int32)
SETTER(UInt32, KIND_UINT32, fmi3UInt32)
SETTER(Int64, KIND_INT64, fmi3Int64)
SETTER(UInt64, KIND_UINT64, fmi3UInt64)
SETTER(Boolean, KIND_BOOLEAN, fmi3Boolean)
SETTER(String, KIND_STRING, fmi3String)

/* ------------------------------------------------------------------------ co-simulation */
/* owner.name as a truth value (1/0), or ``otherwise`` when it has no such attribute. */
static int flag(PyObject *owner, const char *name, int otherwise) {
    PyObject *value = py.GetAttrString(owner, name);
    if (value == NULL) {
        py.ErrClear();
        return otherwise;
    }
    int truth = py.ObjectIsTrue(value);
    py.DecRef(value);
    if (truth < 0) {
        py.ErrClear();
        return otherwise;
    }
    return truth;
}

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 currentCommunicationPoint,
                      fmi3Float64 communicationStepSize,
                      fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN(c);
    int event = 0, terminate = 0, early = 0;
    double reached = currentCommunicationPoint;
    if (s->model_exchange) {
        status = wrong_interface(s, "fmi3DoStep");
    } else {
        PyObject *args[2] = {py.FloatFromDouble(currentCommunicationPoint),
                             py.FloatFromDouble(communicationStepSize)};
        PyObject *result = args[0] && args[1] ? py.Vectorcall(s->do_step, args, 2, NULL) : NULL;
        if (args[0]) py.DecRef(args[0]);
        if (args[1]) py.DecRef(args[1]);
        if (result == NULL) {
            status = python_failure(s, "fmi3DoStep");
        } else {
            PyObject *code = py.GetAttrString(result, "status");
            if (code != NULL) { /* an Fmi3StepResult */
                long level = py.LongAsLong(code);
                py.DecRef(code);
                if (level == -1 && py.ErrOccurred()) {
                    py.ErrClear();
                    level = fmi3Error;
                    report(s, fmi3Error, "fmi3DoStep: do_step returned a status that is not an "
                           "Fmi3Status");
                }
                if (level < fmi3OK || level > fmi3Fatal) level = fmi3Error;
                status = (fmi3Status)level;
                if (status == fmi3Fatal) s->core.dead = 1;
                event = flag(result, "eventHandlingNeeded", 0);
                terminate = flag(result, "terminateSimulation", 0);
                early = flag(result, "earlyReturn", 0) && s->early_return_allowed;
            } else { /* a truth value, as pythonfmu3: false (or None) is fmi3Discard */
                py.ErrClear();
                int done = py.ObjectIsTrue(result);
                if (done < 0) status = python_failure(s, "fmi3DoStep");
                else if (!done) status = fmi3Discard;
            }
            py.DecRef(result);
            if (status <= fmi3Warning && !early)
                reached = currentCommunicationPoint + communicationStepSize;
        }
    }
    if (eventHandlingNeeded) *eventHandlingNeeded = event ? fmi3True : fmi3False;
    if (terminateSimulation) *terminateSimulation = terminate ? fmi3True : fmi3False;
    if (earlyReturn) *earlyReturn = early ? fmi3True : fmi3False;
    if (lastSuccessfulTime) *lastSuccessfulTime = reached;
    END();
}

/* ------------------------------------------------------------------------ model exchange */
fmi3Status fmi3SetTime(fmi3Instance c, fmi3Float64 time) {
    BEGIN(c);
    if (!s->model_exchange) {
        status = wrong_interface(s, "fmi3SetTime");
    } else {
        PyObject *t = py.FloatFromDouble(time);
        status = t ? call_result(s, py.CallOneArg(s->set_time, t), "fmi3SetTime")
                   : python_failure(s, "fmi3SetTime");
        if (t) py.DecRef(t);
    }
    END();
}

static fmi3Status count(Instance *s, PyObject *method, size_t *n, const char *what) {
    if (n == NULL) {
        char message[200];
        snprintf(message, sizeof message, "%s: NULL argument", what);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    if (method == NULL) { /* a slave without such a method has none of them */
        *n = 0;
        return fmi3OK;
    }
    PyObject *result = py.CallNoArgs(method);
    if (result == NULL) return python_failure(s, what);
    long long value = py.LongAsLongLong(result);
    py.DecRef(result);
    if (value == -1 && py.ErrOccurred()) return python_failure(s, what);
    if (value < 0) {
        char message[200];
        snprintf(message, sizeof message, "%s: the slave reports %lld", what, value);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    *n = (size_t)value;
    return fmi3OK;
}

fmi3Status fmi3GetNumberOfContinuousStates(fmi3Instance c, size_t *nContinuousStates) {
    BEGIN(c);
    if (!s->model_exchange) status = wrong_interface(s, "fmi3GetNumberOfContinuousStates");
    else status = count(s, s->get_n_states, nContinuousStates, "fmi3GetNumberOfContinuousStates");
    END();
}

fmi3Status fmi3GetNumberOfEventIndicators(fmi3Instance c, size_t *nEventIndicators) {
    BEGIN(c);
    if (!s->model_exchange) status = wrong_interface(s, "fmi3GetNumberOfEventIndicators");
    else status = count(s, s->get_n_indicators, nEventIndicators, "fmi3GetNumberOfEventIndicators");
    END();
}

static fmi3Status check_array(Instance *s, const void *array, size_t n, const char *what) {
    if (n > 0 && array == NULL) {
        char message[200];
        snprintf(message, sizeof message, "%s: NULL array for %zu values", what, n);
        report(s, fmi3Error, message);
        return fmi3Error;
    }
    return fmi3OK;
}

fmi3Status fmi3GetContinuousStates(fmi3Instance c, fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN(c);
    if (!s->model_exchange) status = wrong_interface(s, "fmi3GetContinuousStates");
    else status = check_array(s, continuousStates, nContinuousStates, "fmi3GetContinuousStates");
    if (status == fmi3OK)
        status = store_floats(s, py.CallNoArgs(s->get_states), continuousStates, nContinuousStates,
                              "fmi3GetContinuousStates", "get_continuous_states");
    END();
}

fmi3Status fmi3GetContinuousStateDerivatives(fmi3Instance c, fmi3Float64 derivatives[],
                                             size_t nContinuousStates) {
    BEGIN(c);
    const char *what = "fmi3GetContinuousStateDerivatives";
    if (!s->model_exchange) status = wrong_interface(s, what);
    else status = check_array(s, derivatives, nContinuousStates, what);
    if (status == fmi3OK)
        status = store_floats(s, py.CallNoArgs(s->get_derivatives), derivatives, nContinuousStates,
                              what, "get_continuous_state_derivatives");
    END();
}

fmi3Status fmi3GetNominalsOfContinuousStates(fmi3Instance c, fmi3Float64 nominals[],
                                             size_t nContinuousStates) {
    BEGIN(c);
    const char *what = "fmi3GetNominalsOfContinuousStates";
    if (!s->model_exchange) status = wrong_interface(s, what);
    else status = check_array(s, nominals, nContinuousStates, what);
    if (status == fmi3OK && s->get_nominals == NULL) {
        for (size_t i = 0; i < nContinuousStates; i++) nominals[i] = 1.0;
    } else if (status == fmi3OK) {
        PyObject *n = py.LongFromLongLong((long long)nContinuousStates);
        PyObject *result = n ? py.CallOneArg(s->get_nominals, n) : NULL;
        if (n) py.DecRef(n);
        status = store_floats(s, result, nominals, nContinuousStates, what,
                              "get_nominals_of_continuous_states");
    }
    END();
}

fmi3Status fmi3GetEventIndicators(fmi3Instance c, fmi3Float64 eventIndicators[],
                                  size_t nEventIndicators) {
    BEGIN(c);
    const char *what = "fmi3GetEventIndicators";
    if (!s->model_exchange) status = wrong_interface(s, what);
    else status = check_array(s, eventIndicators, nEventIndicators, what);
    if (status == fmi3OK && s->get_indicators == NULL && nEventIndicators > 0) {
        report(s, fmi3Error, "fmi3GetEventIndicators: the slave has no get_event_indicators");
        status = fmi3Error;
    } else if (status == fmi3OK && s->get_indicators != NULL) {
        status = store_floats(s, py.CallNoArgs(s->get_indicators), eventIndicators,
                              nEventIndicators, what, "get_event_indicators");
    }
    END();
}

fmi3Status fmi3SetContinuousStates(fmi3Instance c, const fmi3Float64 continuousStates[],
                                   size_t nContinuousStates) {
    BEGIN(c);
    const char *what = "fmi3SetContinuousStates";
    if (!s->model_exchange) status = wrong_interface(s, what);
    else status = check_array(s, continuousStates, nContinuousStates, what);
    if (status == fmi3OK) {
        PyObject *items = py.ListNew((Py_ssize_t_)nContinuousStates);
        for (size_t i = 0; items && i < nContinuousStates; i++) {
            PyObject *item = py.FloatFromDouble(continuousStates[i]);
            if (item == NULL || py.ListSetItem(items, (Py_ssize_t_)i, item) != 0) wmr_decref(&items);
        }
        status = items ? call_result(s, py.CallOneArg(s->set_states, items), what)
                       : python_failure(s, what);
        if (items) py.DecRef(items);
    }
    END();
}

fmi3Status fmi3CompletedIntegratorStep(fmi3Instance c, fmi3Boolean noSetFMUStatePriorToCurrentPoint,
                                       fmi3Boolean *enterEventMode,
                                       fmi3Boolean *terminateSimulation) {
    (void)noSetFMUStatePriorToCurrentPoint;
    BEGIN(c);
    if (!s->model_exchange) status = wrong_interface(s, "fmi3CompletedIntegratorStep");
    /* no step events: the slave signals events through its event indicators and
       update_discrete_states */
    if (enterEventMode) *enterEventMode = fmi3False;
    if (terminateSimulation) *terminateSimulation = fmi3False;
    END();
}

fmi3Status fmi3UpdateDiscreteStates(fmi3Instance c, fmi3Boolean *discreteStatesNeedUpdate,
                                    fmi3Boolean *terminateSimulation,
                                    fmi3Boolean *nominalsOfContinuousStatesChanged,
                                    fmi3Boolean *valuesOfContinuousStatesChanged,
                                    fmi3Boolean *nextEventTimeDefined,
                                    fmi3Float64 *nextEventTime) {
    BEGIN(c);
    int need = 0, terminate = 0, nominals = 0, values = 0, defined = 0;
    double next = 0.0;
    if (s->update_discrete_states) { /* else (a Co-Simulation slave): nothing to update */
        PyObject *r = py.CallNoArgs(s->update_discrete_states);
        if (r == NULL) {
            status = python_failure(s, "fmi3UpdateDiscreteStates");
        } else {
            /* pythonfmu3's Fmi3UpdateDiscreteStatesResult spells two fields differently from
               FMI (discreteStateNeedsUpdate, nominalsOfContinuousStatesChanged): both read */
            need = flag(r, "discreteStatesNeedUpdate", flag(r, "discreteStateNeedsUpdate", 0));
            terminate = flag(r, "terminateSimulation", 0);
            nominals = flag(r, "nominalsOfContinuousStatesChanged",
                            flag(r, "nominalContinuousStatesChanged", 0));
            values = flag(r, "valuesOfContinuousStatesChanged", 0);
            defined = flag(r, "nextEventTimeDefined", 0);
            if (defined) {
                PyObject *t = py.GetAttrString(r, "nextEventTime");
                next = t ? py.FloatAsDouble(t) : -1.0;
                if (t) py.DecRef(t);
                if (py.ErrOccurred()) {
                    py.ErrClear();
                    report(s, fmi3Error, "fmi3UpdateDiscreteStates: nextEventTimeDefined but "
                           "nextEventTime is not a number");
                    status = fmi3Error;
                    defined = 0;
                }
            }
            py.DecRef(r);
        }
    }
    if (discreteStatesNeedUpdate) *discreteStatesNeedUpdate = need ? fmi3True : fmi3False;
    if (terminateSimulation) *terminateSimulation = terminate ? fmi3True : fmi3False;
    if (nominalsOfContinuousStatesChanged)
        *nominalsOfContinuousStatesChanged = nominals ? fmi3True : fmi3False;
    if (valuesOfContinuousStatesChanged)
        *valuesOfContinuousStatesChanged = values ? fmi3True : fmi3False;
    if (nextEventTimeDefined) *nextEventTimeDefined = defined ? fmi3True : fmi3False;
    if (nextEventTime && defined) *nextEventTime = next;
    END();
}

/* ------------------------------------------------------------------------ FMU state */
fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *state) {
    BEGIN(c);
    if (state == NULL || s->get_state == NULL) {
        report(s, fmi3Error, "fmi3GetFMUState: NULL state pointer or no state support");
        status = fmi3Error;
    } else {
        PyObject *captured = py.CallNoArgs(s->get_state);
        if (captured == NULL) {
            status = python_failure(s, "fmi3GetFMUState");
        } else {
            if (*state) py.DecRef((PyObject *)*state); /* FMI: an existing state is overwritten */
            *state = (fmi3FMUState)captured;
        }
    }
    END();
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState state) {
    BEGIN(c);
    if (state == NULL || s->set_state == NULL) {
        report(s, fmi3Error, "fmi3SetFMUState: NULL state or no state support");
        status = fmi3Error;
    } else {
        status = call_result(s, py.CallOneArg(s->set_state, (PyObject *)state), "fmi3SetFMUState");
    }
    END();
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *state) {
    Instance *s = (Instance *)c;
    if (s == NULL) return fmi3Error;
    if (state == NULL || *state == NULL) return fmi3OK;
    GILState gil = py.GILStateEnsure();
    py.DecRef((PyObject *)*state);
    py.GILStateRelease(gil);
    *state = NULL;
    return fmi3OK;
}

/* the bytes of ``state`` (new reference), or NULL with an exception or a reported error */
static PyObject *state_bytes(Instance *s, fmi3FMUState state, char **data, Py_ssize_t_ *length,
                             fmi3Status *status, const char *what) {
    if (state == NULL || s->to_bytes == NULL) {
        char message[200];
        snprintf(message, sizeof message, "%s: NULL state or no state serialization", what);
        report(s, fmi3Error, message);
        *status = fmi3Error;
        return NULL;
    }
    PyObject *bytes = py.CallOneArg(s->to_bytes, (PyObject *)state);
    if (bytes == NULL || py.BytesAsStringAndSize(bytes, data, length) != 0) {
        if (bytes) py.DecRef(bytes);
        *status = python_failure(s, what);
        return NULL;
    }
    return bytes;
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState state, size_t *size) {
    BEGIN(c);
    char *data;
    Py_ssize_t_ length;
    if (size == NULL) {
        report(s, fmi3Error, "fmi3SerializedFMUStateSize: NULL size pointer");
        status = fmi3Error;
    } else {
        PyObject *bytes = state_bytes(s, state, &data, &length, &status,
                                      "fmi3SerializedFMUStateSize");
        if (bytes) {
            *size = (size_t)length;
            py.DecRef(bytes);
        }
    }
    END();
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState state, fmi3Byte serialized[],
                                 size_t size) {
    BEGIN(c);
    char *data;
    Py_ssize_t_ length;
    if (serialized == NULL) {
        report(s, fmi3Error, "fmi3SerializeFMUState: NULL buffer");
        status = fmi3Error;
    } else {
        PyObject *bytes = state_bytes(s, state, &data, &length, &status, "fmi3SerializeFMUState");
        if (bytes && (size_t)length > size) {
            char message[200];
            snprintf(message, sizeof message, "fmi3SerializeFMUState: the state needs %ld bytes, "
                     "the buffer has %zu", (long)length, size);
            report(s, fmi3Error, message);
            status = fmi3Error;
        } else if (bytes) {
            memcpy(serialized, data, (size_t)length);
        }
        if (bytes) py.DecRef(bytes);
    }
    END();
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte serialized[], size_t size,
                                   fmi3FMUState *state) {
    BEGIN(c);
    if (serialized == NULL || state == NULL || s->from_bytes == NULL) {
        report(s, fmi3Error, "fmi3DeserializeFMUState: NULL argument or no state serialization");
        status = fmi3Error;
    } else {
        PyObject *bytes = py.BytesFromStringAndSize((const char *)serialized, (Py_ssize_t_)size);
        PyObject *restored = bytes ? py.CallOneArg(s->from_bytes, bytes) : NULL;
        if (bytes) py.DecRef(bytes);
        if (restored == NULL) {
            status = python_failure(s, "fmi3DeserializeFMUState");
        } else {
            if (*state) py.DecRef((PyObject *)*state);
            *state = (fmi3FMUState)restored;
        }
    }
    END();
}

/* ------------------------------------------------------------------------ not supported */
static fmi3Status unsupported(fmi3Instance c, const char *what) {
    Instance *s = (Instance *)c;
    if (s == NULL) return fmi3Error;
    char message[300];
    snprintf(message, sizeof message, "%s is not supported by this FMU", what);
    wmr_emit(&s->core, fmi3Error, "logStatusError", message);
    return fmi3Error;
}

fmi3Status fmi3GetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         size_t valueSizes[], fmi3Binary values[], size_t nValues) {
    (void)vr; (void)nvr; (void)valueSizes; (void)values; (void)nValues;
    return unsupported(c, "fmi3GetBinary (Binary variables)");
}

fmi3Status fmi3SetBinary(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                         const size_t valueSizes[], const fmi3Binary values[], size_t nValues) {
    (void)vr; (void)nvr; (void)valueSizes; (void)values; (void)nValues;
    return unsupported(c, "fmi3SetBinary (Binary variables)");
}

fmi3Status fmi3GetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        fmi3Clock values[]) {
    (void)vr; (void)nvr; (void)values;
    return unsupported(c, "fmi3GetClock (clocks)");
}

fmi3Status fmi3SetClock(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                        const fmi3Clock values[]) {
    (void)vr; (void)nvr; (void)values;
    return unsupported(c, "fmi3SetClock (clocks)");
}

fmi3Status fmi3GetNumberOfVariableDependencies(fmi3Instance c, fmi3ValueReference valueReference,
                                               size_t *nDependencies) {
    (void)valueReference; (void)nDependencies;
    return unsupported(c, "fmi3GetNumberOfVariableDependencies");
}

fmi3Status fmi3GetVariableDependencies(fmi3Instance c, fmi3ValueReference dependent,
                                       size_t elementIndicesOfDependent[],
                                       fmi3ValueReference independents[],
                                       size_t elementIndicesOfIndependents[],
                                       fmi3DependencyKind dependencyKinds[],
                                       size_t nDependencies) {
    (void)dependent; (void)elementIndicesOfDependent; (void)independents;
    (void)elementIndicesOfIndependents; (void)dependencyKinds; (void)nDependencies;
    return unsupported(c, "fmi3GetVariableDependencies");
}

fmi3Status fmi3GetDirectionalDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[],
                                        size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                        fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(c, "fmi3GetDirectionalDerivative");
}

fmi3Status fmi3GetAdjointDerivative(fmi3Instance c, const fmi3ValueReference unknowns[],
                                    size_t nUnknowns, const fmi3ValueReference knowns[],
                                    size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
                                    fmi3Float64 sensitivity[], size_t nSensitivity) {
    (void)unknowns; (void)nUnknowns; (void)knowns; (void)nKnowns; (void)seed; (void)nSeed;
    (void)sensitivity; (void)nSensitivity;
    return unsupported(c, "fmi3GetAdjointDerivative");
}

fmi3Status fmi3GetOutputDerivatives(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                    const fmi3Int32 orders[], fmi3Float64 values[],
                                    size_t nValues) {
    (void)vr; (void)nvr; (void)orders; (void)values; (void)nValues;
    return unsupported(c, "fmi3GetOutputDerivatives");
}

fmi3Status fmi3EvaluateDiscreteStates(fmi3Instance c) {
    return unsupported(c, "fmi3EvaluateDiscreteStates (clocks)");
}

fmi3Status fmi3ActivateModelPartition(fmi3Instance c, fmi3ValueReference clockReference,
                                      fmi3Float64 activationTime) {
    (void)clockReference; (void)activationTime;
    return unsupported(c, "fmi3ActivateModelPartition (Scheduled Execution)");
}

fmi3Status fmi3GetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)intervals; (void)qualifiers;
    return unsupported(c, "fmi3GetIntervalDecimal (clocks)");
}

fmi3Status fmi3GetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                   fmi3IntervalQualifier qualifiers[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions; (void)qualifiers;
    return unsupported(c, "fmi3GetIntervalFraction (clocks)");
}

fmi3Status fmi3GetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    return unsupported(c, "fmi3GetShiftDecimal (clocks)");
}

fmi3Status fmi3GetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                fmi3UInt64 counters[], fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3GetShiftFraction (clocks)");
}

fmi3Status fmi3SetIntervalDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                  const fmi3Float64 intervals[]) {
    (void)vr; (void)nvr; (void)intervals;
    return unsupported(c, "fmi3SetIntervalDecimal (clocks)");
}

fmi3Status fmi3SetIntervalFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                   const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3SetIntervalFraction (clocks)");
}

fmi3Status fmi3SetShiftDecimal(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                               const fmi3Float64 shifts[]) {
    (void)vr; (void)nvr; (void)shifts;
    return unsupported(c, "fmi3SetShiftDecimal (clocks)");
}

fmi3Status fmi3SetShiftFraction(fmi3Instance c, const fmi3ValueReference vr[], size_t nvr,
                                const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]) {
    (void)vr; (void)nvr; (void)counters; (void)resolutions;
    return unsupported(c, "fmi3SetShiftFraction (clocks)");
}
