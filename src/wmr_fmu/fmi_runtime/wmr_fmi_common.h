/*
 * wmr-fmu FMI runtimes: the core shared by the FMI 2.0 runtime (wmr_fmi_runtime.c) and the
 * FMI 3.0 runtime (wmr_fmi3_runtime.c). Each binary is compiled from its runtime file and
 * wmr_fmi_common.c; nothing declared here is exported from the shared library (hidden
 * visibility) except wmr_fmi_parse_resource_uri.
 *
 *  - the Python C API, every function looked up with dlsym (one binary for any Python >= 3.11);
 *  - Python discovery and start (the host's Python, else WMR_FMU_PYTHON, the build record,
 *    python3.X on PATH, libpython in the usual folders);
 *  - the resource location parser (every RFC 8089 file URI form and plain paths);
 *  - the runtime manifest (resources/wmr_fmu_runtime.txt) and the archive checks made before
 *    Python is touched (token, modelIdentifier, slavemodule.txt, slave script, bundled files);
 *  - logging plumbing (category filter, pythonfmu's log queue, worst status of a call) and the
 *    capture of an escaped Python exception (Fatal, KeyboardInterrupt: Error).
 *
 * Statuses are ints with the values FMI 2 and FMI 3 share: OK 0, Warning 1, Discard 2, Error 3,
 * Fatal 4.
 */
#ifndef WMR_FMI_COMMON_H
#define WMR_FMI_COMMON_H

#include <stddef.h>

/* glibc 2.34 moved the dl* functions into libc under new symbol versions; bind to the old ones
   so that the binary loads on older systems (Debian 11, Ubuntu 20.04, RHEL 8). In every file
   that includes this header (a .symver binds the references of its own object file). */
#if defined(__GLIBC__) && defined(__x86_64__)
#define WMR_GLIBC_BASE "GLIBC_2.2.5"
#elif defined(__GLIBC__) && defined(__aarch64__)
#define WMR_GLIBC_BASE "GLIBC_2.17"
#endif
#ifdef WMR_GLIBC_BASE
__asm__(".symver dlopen,dlopen@" WMR_GLIBC_BASE);
__asm__(".symver dlsym,dlsym@" WMR_GLIBC_BASE);
__asm__(".symver dlerror,dlerror@" WMR_GLIBC_BASE);
__asm__(".symver dladdr,dladdr@" WMR_GLIBC_BASE);
__asm__(".symver dlclose,dlclose@" WMR_GLIBC_BASE);
#endif

#ifdef __APPLE__
#define WMR_LIBRARY_SUFFIX ".dylib"
#else
#define WMR_LIBRARY_SUFFIX ".so"
#endif

#define PATH_SIZE 4096
#define MESSAGE_SIZE 8192
#define JOIN_SIZE (2 * PATH_SIZE + 512) /* a folder joined with a relative name */

enum { WMR_OK = 0, WMR_WARNING = 1, WMR_DISCARD = 2, WMR_ERROR = 3, WMR_FATAL = 4 };

/* The one exported helper (not an FMI function): the tests check every URI form with it. */
__attribute__((visibility("default"))) int wmr_fmi_parse_resource_uri(
    const char *uri, int windows, char *out, size_t out_size, char *error, size_t error_size);

#pragma GCC visibility push(hidden)

/* The same with the argument's name for messages ("fmuResourceLocation", "resourcePath"). */
int wmr_parse_resource_location(const char *uri, int windows, const char *name, char *out,
                                size_t out_size, char *error, size_t error_size);

/* ------------------------------------------------------------------------ Python C API */
typedef struct _object PyObject;
typedef long Py_ssize_t_;
typedef int GILState;

typedef struct {
    int ready;
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetPythonHome)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    const char *(*GetVersion)(void);
    void *(*EvalSaveThread)(void);
    GILState (*GILStateEnsure)(void);
    void (*GILStateRelease)(GILState);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*UnicodeFromString)(const char *);
    PyObject *(*UnicodeDecodeFSDefault)(const char *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    PyObject *(*ListNew)(Py_ssize_t_);
    Py_ssize_t_ (*ListSize)(PyObject *);
    PyObject *(*ListGetItem)(PyObject *, Py_ssize_t_);
    int (*ListSetItem)(PyObject *, Py_ssize_t_, PyObject *);
    int (*ListInsert)(PyObject *, Py_ssize_t_, PyObject *);
    int (*ListSetSlice)(PyObject *, Py_ssize_t_, Py_ssize_t_, PyObject *);
    PyObject *(*TupleNew)(Py_ssize_t_);
    int (*TupleSetItem)(PyObject *, Py_ssize_t_, PyObject *);
    Py_ssize_t_ (*SequenceSize)(PyObject *);
    PyObject *(*SequenceGetItem)(PyObject *, Py_ssize_t_);
    int (*SequenceContains)(PyObject *, PyObject *);
    PyObject *(*LongFromLong)(long);
    long (*LongAsLong)(PyObject *);
    PyObject *(*LongFromLongLong)(long long);
    PyObject *(*LongFromUnsignedLongLong)(unsigned long long);
    long long (*LongAsLongLong)(PyObject *);
    unsigned long long (*LongAsUnsignedLongLong)(PyObject *);
    PyObject *(*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObject *);
    PyObject *(*BoolFromLong)(long);
    int (*ObjectIsTrue)(PyObject *);
    PyObject *(*BytesFromStringAndSize)(const char *, Py_ssize_t_);
    int (*BytesAsStringAndSize)(PyObject *, char **, Py_ssize_t_ *);
    PyObject *(*ObjectStr)(PyObject *);
    PyObject *(*ObjectCall)(PyObject *, PyObject *, PyObject *);
    PyObject *(*CallNoArgs)(PyObject *);
    PyObject *(*CallOneArg)(PyObject *, PyObject *);
    PyObject *(*Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    PyObject *(*DictNew)(void);
    int (*DictSetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalize)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    int (*ErrGivenExceptionMatches)(PyObject *, PyObject *);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *None;
    PyObject **KeyboardInterrupt;
    int *IgnoreEnvironmentFlag;
    int *NoSiteFlag;
    int *NoUserSiteDirectory;
    int *DontWriteBytecodeFlag;
    /* optional (wmrFmi2PyBatch): NULL if this Python lacks them */
    PyObject *(*CFunctionNewEx)(void *, PyObject *, PyObject *);
    /* optional (the kernels module, wmr_kernels.c) */
    PyObject *(*ModuleNew)(const char *);
    int (*SetAttrString)(PyObject *, const char *, PyObject *);
} WmrPython;

/* The C API, valid once wmr_ensure_python succeeded (py.ready). */
extern WmrPython py;

/* ------------------------------------------------------------------------ small helpers */
char *wmr_copy_string(const char *s);
void wmr_append(char *buffer, size_t size, const char *format, ...)
    __attribute__((format(printf, 3, 4)));
void wmr_decref(PyObject **o);
/* owner.name (new reference), or NULL (error cleared) when it has none */
PyObject *wmr_method(const char *name, PyObject *owner);

/* ------------------------------------------------------------------------ manifest, archive */
typedef struct {
    char guid[128]; /* FMI 2 guid / FMI 3 instantiationToken */
    char model_identifier[256];
    char slave_class[256];
    char python_version[32];
    char python_libpython[PATH_SIZE];
    char python_home[PATH_SIZE];
    char python_executable[PATH_SIZE];
    char **required;
    size_t n_required;
} WmrManifest;

/* How the FMI version names the build token: "GUID"/"guid" (FMI 2) or
   "instantiationToken"/"instantiationToken" (FMI 3). */
typedef struct {
    const char *label;     /* in messages */
    const char *attribute; /* in modelDescription.xml */
} WmrTokenName;

int wmr_read_manifest(const char *resources, WmrManifest *m, char *error, size_t error_size);
void wmr_free_manifest(WmrManifest *m);
/* The checks made before Python is touched; fills ``module`` from slavemodule.txt. */
int wmr_check_archive(const char *resources, const WmrManifest *m, const char *token,
                      const WmrTokenName *token_name, char *module, size_t module_size,
                      char *error, size_t error_size);
/* The C API of the Python this process already runs (a Python host loading the binary by
   ctypes, e.g. the tests); 1 on success. Does not start Python or mark py ready. */
int wmr_python_from_process(void);
/* Make the C API usable (the host's Python, or one found and started here); thread-safe. */
int wmr_ensure_python(const WmrManifest *m, char *error, size_t error_size);
/* Put ``resources`` on sys.path and import module.class_name into *cls; GIL held. */
int wmr_load_slave_class(const char *resources, const char *module, const char *class_name,
                         PyObject **cls, char *error, size_t error_size);

/* ------------------------------------------------------------------------ logging, failures */
typedef struct WmrCore WmrCore;
/* Hands a message that passed the filter to the host's logger. */
typedef void (*WmrSink)(WmrCore *core, int status, const char *category, const char *text);

/* The logging and failure state of one instance (the first member of each runtime's instance). */
struct WmrCore {
    WmrSink sink;
    int host_logging;
    size_t n_categories;
    char **categories;
    int dead;  /* an exception escaped the slave: the instance refuses further calls */
    int worst; /* worst status logged during the current call */
};

/* Messages with status >= Error always reach the host; others when it enabled logging (with its
   category filter). */
void wmr_emit(WmrCore *core, int status, const char *category, const char *text);
const char *wmr_status_category(int status);
/* emit, and remember the status as the call's worst */
void wmr_report(WmrCore *core, int status, const char *text);
/* fmiXSetDebugLogging; 0 when out of memory */
int wmr_set_logging(WmrCore *core, int on, size_t n, const char *const categories[]);
void wmr_free_categories(WmrCore *core);
/* Forward the messages the slave queued (pythonfmu's log queue) and empty the queue. */
void wmr_drain_log(WmrCore *core, PyObject *queue);
/* The pending Python exception as "Type: message" (cleared); 1 if it is a KeyboardInterrupt. */
int wmr_take_exception(char *out, size_t size);
/* A Python call of ``what`` failed: Fatal (an exception escaped the slave; the instance is dead)
   or Error (KeyboardInterrupt). */
int wmr_python_failure(WmrCore *core, const char *what);

#pragma GCC visibility pop

#endif
