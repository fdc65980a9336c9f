/*
 * wmr-fmu FMI 2.0 co-simulation runtime: the binary of every wmr-fmu FMU (Linux / macOS).
 *
 * It replaces pythonfmu's C++ export library and drives the pythonfmu slave class of the FMU
 * (``resources/<module>.py``) through Python's C API. Why our own, in C:
 *
 *  - Drop-in: the library links nothing but libc/libdl. It does not link libpython: every Python
 *    function is looked up at fmi2Instantiate. If the host process already runs a Python (FMPy,
 *    libcosimpy, our master) that interpreter is used; otherwise the runtime finds a libpython
 *    itself, loads it RTLD_GLOBAL and initialises it with the right home (order below). A host
 *    sets no LD_PRELOAD, PATH or PYTHONHOME.
 *  - Portable: C only (no libstdc++), glibc symbols bound to the oldest versions (the dl*
 *    functions are pinned below to the base version; glibc 2.34 gave them new ones).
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
 *    function; our master uses it when it finds it (see its definition below).
 *
 * Python discovery, when the process runs no Python yet (first that works wins; each failure is
 * listed in the one error message):
 *   1. WMR_FMU_PYTHON: a python executable or a libpython shared library (if set, only this);
 *   2. the interpreter recorded at build time in resources/wmr_fmu_runtime.txt (libpython and
 *      home), if it still exists and has the recorded minor version;
 *   3. python3.X (the recorded X) on PATH (or /usr/local/bin:/usr/bin:/bin), asked for its
 *      libpython and home by running it (10 s limit);
 *   4. libpython3.X in the usual library folders, with the home that holds its standard library.
 *
 * The manifest resources/wmr_fmu_runtime.txt (written by wmr_fmu.fmubuild) holds key=value lines:
 * guid, model_identifier, slave_class, python_version (X.Y), python_libpython, python_home,
 * python_executable, and one ``require=`` line per bundled file (relative to resources/).
 */
#define _GNU_SOURCE
#include <ctype.h>
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <locale.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <spawn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/time.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

/* glibc 2.34 moved the dl* functions into libc under new symbol versions; bind to the old ones
   so that the binary loads on older systems (Debian 11, Ubuntu 20.04, RHEL 8). */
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
#define LIBRARY_SUFFIX ".dylib"
#else
#define LIBRARY_SUFFIX ".so"
#endif

#define MANIFEST_NAME "wmr_fmu_runtime.txt"
#define OVERRIDE_VARIABLE "WMR_FMU_PYTHON"
#define QUERY_TIMEOUT_MS 10000
#define PATH_SIZE 4096
#define MESSAGE_SIZE 8192
#define JOIN_SIZE (2 * PATH_SIZE + 512) /* a folder joined with a relative name */

/* ------------------------------------------------------------------------ Python C API */
typedef struct _object PyObject;
typedef long Py_ssize_t_;
typedef int GILState;

static struct {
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
} py;

static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER;

#define RESOLVE(field, symbol)                                              \
    do {                                                                    \
        *(void **)(&py.field) = dlsym(handle, symbol);                      \
        if (py.field == NULL) {                                             \
            snprintf(missing, missing_size, "%s", symbol);                  \
            return 0;                                                       \
        }                                                                   \
    } while (0)

/* Look up the C API in ``handle``; 0 and the missing symbol's name on failure. */
static int resolve_python(void *handle, char *missing, size_t missing_size) {
    RESOLVE(IsInitialized, "Py_IsInitialized");
    RESOLVE(InitializeEx, "Py_InitializeEx");
    RESOLVE(SetPythonHome, "Py_SetPythonHome");
    RESOLVE(DecodeLocale, "Py_DecodeLocale");
    RESOLVE(GetVersion, "Py_GetVersion");
    RESOLVE(EvalSaveThread, "PyEval_SaveThread");
    RESOLVE(GILStateEnsure, "PyGILState_Ensure");
    RESOLVE(GILStateRelease, "PyGILState_Release");
    RESOLVE(ImportModule, "PyImport_ImportModule");
    RESOLVE(GetAttrString, "PyObject_GetAttrString");
    RESOLVE(UnicodeFromString, "PyUnicode_FromString");
    RESOLVE(UnicodeDecodeFSDefault, "PyUnicode_DecodeFSDefault");
    RESOLVE(UnicodeAsUTF8, "PyUnicode_AsUTF8");
    RESOLVE(ListNew, "PyList_New");
    RESOLVE(ListSize, "PyList_Size");
    RESOLVE(ListGetItem, "PyList_GetItem");
    RESOLVE(ListSetItem, "PyList_SetItem");
    RESOLVE(ListInsert, "PyList_Insert");
    RESOLVE(ListSetSlice, "PyList_SetSlice");
    RESOLVE(TupleNew, "PyTuple_New");
    RESOLVE(TupleSetItem, "PyTuple_SetItem");
    RESOLVE(SequenceSize, "PySequence_Size");
    RESOLVE(SequenceGetItem, "PySequence_GetItem");
    RESOLVE(SequenceContains, "PySequence_Contains");
    RESOLVE(LongFromLong, "PyLong_FromLong");
    RESOLVE(LongAsLong, "PyLong_AsLong");
    RESOLVE(FloatFromDouble, "PyFloat_FromDouble");
    RESOLVE(FloatAsDouble, "PyFloat_AsDouble");
    RESOLVE(BoolFromLong, "PyBool_FromLong");
    RESOLVE(ObjectIsTrue, "PyObject_IsTrue");
    RESOLVE(BytesFromStringAndSize, "PyBytes_FromStringAndSize");
    RESOLVE(BytesAsStringAndSize, "PyBytes_AsStringAndSize");
    RESOLVE(ObjectStr, "PyObject_Str");
    RESOLVE(ObjectCall, "PyObject_Call");
    RESOLVE(CallNoArgs, "PyObject_CallNoArgs");
    RESOLVE(CallOneArg, "PyObject_CallOneArg");
    RESOLVE(Vectorcall, "PyObject_Vectorcall");
    RESOLVE(DictNew, "PyDict_New");
    RESOLVE(DictSetItemString, "PyDict_SetItemString");
    RESOLVE(ErrOccurred, "PyErr_Occurred");
    RESOLVE(ErrFetch, "PyErr_Fetch");
    RESOLVE(ErrNormalize, "PyErr_NormalizeException");
    RESOLVE(ErrClear, "PyErr_Clear");
    RESOLVE(ErrGivenExceptionMatches, "PyErr_GivenExceptionMatches");
    RESOLVE(IncRef, "Py_IncRef");
    RESOLVE(DecRef, "Py_DecRef");
    RESOLVE(None, "_Py_NoneStruct");
    RESOLVE(KeyboardInterrupt, "PyExc_KeyboardInterrupt");
    /* legacy configuration flags: optional (deprecated, may disappear in later versions) */
    *(void **)(&py.IgnoreEnvironmentFlag) = dlsym(handle, "Py_IgnoreEnvironmentFlag");
    *(void **)(&py.NoSiteFlag) = dlsym(handle, "Py_NoSiteFlag");
    *(void **)(&py.NoUserSiteDirectory) = dlsym(handle, "Py_NoUserSiteDirectory");
    *(void **)(&py.DontWriteBytecodeFlag) = dlsym(handle, "Py_DontWriteBytecodeFlag");
    return 1;
}

/* "3.11.7 (main, ...)" -> 3, 11 */
static int parse_version(const char *text, int *major, int *minor) {
    char *end;
    long a = strtol(text, &end, 10);
    if (end == text || *end != '.') return 0;
    const char *rest = end + 1;
    long b = strtol(rest, &end, 10);
    if (end == rest) return 0;
    *major = (int)a;
    *minor = (int)b;
    return 1;
}

/* ------------------------------------------------------------------------ small helpers */
static char *copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *c = (char *)malloc(n);
    if (c) memcpy(c, s, n);
    return c;
}

static void append(char *buffer, size_t size, const char *format, ...) {
    size_t used = strlen(buffer);
    if (used + 1 >= size) return;
    va_list args;
    va_start(args, format);
    vsnprintf(buffer + used, size - used, format, args);
    va_end(args);
}

static int readable_file(const char *path) { return access(path, R_OK) == 0; }

static void dirname_in_place(char *path) {
    char *slash = strrchr(path, '/');
    if (slash == NULL) { path[0] = '\0'; return; }
    if (slash == path) slash[1] = '\0'; else *slash = '\0';
}

/* ------------------------------------------------------------------------ resource URI */
static int hex_value(char c) {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int is_drive(const char *p) {
    return isalpha((unsigned char)p[0]) && (p[1] == ':' || p[1] == '|') &&
           (p[2] == '/' || p[2] == '\\' || p[2] == '\0');
}

/*
 * fmuResourceLocation -> a plain path, for every form a host passes: file:/p, file:///p,
 * file://localhost/p (percent-decoded), a plain path (used as it is); with or without a trailing
 * slash. ``windows`` selects the Windows forms (file:///C:/p -> C:/p, a plain C:\p). Returns 1,
 * or 0 with a message. Exported (not an FMI function) so that the tests can check every form.
 */
int wmr_fmi_parse_resource_uri(const char *uri, int windows, char *out, size_t out_size,
                               char *error, size_t error_size) {
    if (uri == NULL || uri[0] == '\0') {
        snprintf(error, error_size, "fmuResourceLocation is %s: the FMU needs its resources folder",
                 uri == NULL ? "NULL" : "empty");
        return 0;
    }
    size_t scheme_length = 0;
    if (isalpha((unsigned char)uri[0])) {
        const char *p = uri;
        while (isalnum((unsigned char)*p) || *p == '+' || *p == '-' || *p == '.') p++;
        if (*p == ':') scheme_length = (size_t)(p - uri);
    }
    if (windows && is_drive(uri)) scheme_length = 0; /* C:\... is a path, not a scheme */
    int decode = 0;
    const char *path = uri;
    if (scheme_length > 0) {
        if (!(scheme_length == 4 && strncasecmp(uri, "file", 4) == 0)) {
            snprintf(error, error_size,
                     "fmuResourceLocation '%s': unsupported URI scheme (expected file:)", uri);
            return 0;
        }
        const char *rest = uri + 5;
        if (rest[0] == '/' && rest[1] == '/') {
            const char *authority = rest + 2;
            const char *slash = strchr(authority, '/');
            size_t length = slash ? (size_t)(slash - authority) : strlen(authority);
            if (length != 0 && !(length == 9 && strncasecmp(authority, "localhost", 9) == 0)) {
                snprintf(error, error_size,
                         "fmuResourceLocation '%s' names the host '%.*s': only local files "
                         "(file:///path or file://localhost/path) can be loaded",
                         uri, (int)length, authority);
                return 0;
            }
            if (slash == NULL) {
                snprintf(error, error_size, "fmuResourceLocation '%s' has no path", uri);
                return 0;
            }
            path = slash;
        } else if (rest[0] == '/') {
            path = rest;
        } else {
            snprintf(error, error_size,
                     "fmuResourceLocation '%s' is not an absolute file URI (file:///path)", uri);
            return 0;
        }
        decode = 1;
    }
    size_t n = strlen(path);
    if (n + 1 > out_size) {
        snprintf(error, error_size, "fmuResourceLocation is too long (%zu characters)", n);
        return 0;
    }
    char *o = out;
    for (const char *p = path; *p;) {
        if (decode && p[0] == '%' && hex_value(p[1]) >= 0 && hex_value(p[2]) >= 0) {
            char c = (char)(hex_value(p[1]) * 16 + hex_value(p[2]));
            if (c == '\0') {
                snprintf(error, error_size, "fmuResourceLocation '%s' contains %%00", uri);
                return 0;
            }
            *o++ = c;
            p += 3;
        } else {
            *o++ = *p++;
        }
    }
    *o = '\0';
    if (windows && decode && out[0] == '/' && is_drive(out + 1)) memmove(out, out + 1, strlen(out));
    if (windows && is_drive(out) && out[1] == '|') out[1] = ':';
    size_t length = strlen(out);
    while (length > 1 && (out[length - 1] == '/' || (windows && out[length - 1] == '\\')) &&
           !(windows && length == 3 && is_drive(out)))
        out[--length] = '\0';
    if (length == 0) {
        snprintf(error, error_size, "fmuResourceLocation '%s' has an empty path", uri);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------ manifest */
typedef struct {
    char guid[128];
    char model_identifier[256];
    char slave_class[256];
    char python_version[32];
    char python_libpython[PATH_SIZE];
    char python_home[PATH_SIZE];
    char python_executable[PATH_SIZE];
    char **required;
    size_t n_required;
} Manifest;

static void free_manifest(Manifest *m) {
    for (size_t i = 0; i < m->n_required; i++) free(m->required[i]);
    free(m->required);
    m->required = NULL;
    m->n_required = 0;
}

static void set_field(char *field, size_t size, const char *value) { snprintf(field, size, "%s", value); }

static int read_manifest(const char *resources, Manifest *m, char *error, size_t error_size) {
    char path[JOIN_SIZE];
    snprintf(path, sizeof path, "%s/%s", resources, MANIFEST_NAME);
    FILE *f = fopen(path, "r");
    if (f == NULL) {
        snprintf(error, error_size,
                 "resources/%s is missing or unreadable (%s): the FMU archive is incomplete or "
                 "was not built by wmr-fmu", MANIFEST_NAME, strerror(errno));
        return 0;
    }
    memset(m, 0, sizeof *m);
    char line[PATH_SIZE + 64];
    size_t capacity = 0;
    while (fgets(line, sizeof line, f)) {
        size_t n = strlen(line);
        while (n > 0 && (line[n - 1] == '\n' || line[n - 1] == '\r')) line[--n] = '\0';
        if (n == 0 || line[0] == '#') continue;
        char *eq = strchr(line, '=');
        if (eq == NULL) continue;
        *eq = '\0';
        const char *key = line, *value = eq + 1;
        if (strcmp(key, "guid") == 0) set_field(m->guid, sizeof m->guid, value);
        else if (strcmp(key, "model_identifier") == 0)
            set_field(m->model_identifier, sizeof m->model_identifier, value);
        else if (strcmp(key, "slave_class") == 0) set_field(m->slave_class, sizeof m->slave_class, value);
        else if (strcmp(key, "python_version") == 0)
            set_field(m->python_version, sizeof m->python_version, value);
        else if (strcmp(key, "python_libpython") == 0)
            set_field(m->python_libpython, sizeof m->python_libpython, value);
        else if (strcmp(key, "python_home") == 0) set_field(m->python_home, sizeof m->python_home, value);
        else if (strcmp(key, "python_executable") == 0)
            set_field(m->python_executable, sizeof m->python_executable, value);
        else if (strcmp(key, "require") == 0) {
            if (m->n_required == capacity) {
                capacity = capacity ? 2 * capacity : 64;
                char **grown = (char **)realloc(m->required, capacity * sizeof(char *));
                if (grown == NULL) break;
                m->required = grown;
            }
            m->required[m->n_required++] = copy_string(value);
        }
    }
    fclose(f);
    int major, minor;
    if (m->guid[0] == '\0' || m->model_identifier[0] == '\0' || m->slave_class[0] == '\0' ||
        !parse_version(m->python_version, &major, &minor)) {
        snprintf(error, error_size, "resources/%s is damaged (guid, model_identifier, slave_class "
                 "or python_version missing)", MANIFEST_NAME);
        free_manifest(m);
        return 0;
    }
    return 1;
}

/* The value of attribute ``name`` of the first element that has it (a plain scan: enough for the
   checks below, which compare it with what the build recorded). */
static int xml_attribute(const char *xml, const char *name, char *out, size_t out_size) {
    size_t n = strlen(name);
    for (const char *p = strstr(xml, name); p; p = strstr(p + 1, name)) {
        if (p > xml && !isspace((unsigned char)p[-1])) continue;
        const char *q = p + n;
        while (isspace((unsigned char)*q)) q++;
        if (*q != '=') continue;
        q++;
        while (isspace((unsigned char)*q)) q++;
        if (*q != '"' && *q != '\'') continue;
        char quote = *q++;
        const char *end = strchr(q, quote);
        if (end == NULL) return 0;
        snprintf(out, out_size, "%.*s", (int)(end - q), q);
        return 1;
    }
    return 0;
}

static int is_identifier(const char *s) {
    if (!(isalpha((unsigned char)s[0]) || s[0] == '_')) return 0;
    for (const char *p = s; *p; p++)
        if (!(isalnum((unsigned char)*p) || *p == '_')) return 0;
    return 1;
}

/* The checks made before Python is touched; fills ``module`` from slavemodule.txt. */
static int check_archive(const char *resources, const Manifest *m, const char *guid,
                         char *module, size_t module_size, char *error, size_t error_size) {
    if (guid == NULL || strcmp(guid, m->guid) != 0) {
        snprintf(error, error_size,
                 "wrong GUID: the host passed %s, this binary belongs to the FMU with GUID %s "
                 "(modelDescription.xml and binary are from different builds)",
                 guid ? guid : "NULL", m->guid);
        return 0;
    }
    Dl_info info;
    if (dladdr((void *)&check_archive, &info) && info.dli_fname) {
        const char *base = strrchr(info.dli_fname, '/');
        base = base ? base + 1 : info.dli_fname;
        size_t n = strlen(base), suffix = strlen(LIBRARY_SUFFIX);
        if (n > suffix && strcmp(base + n - suffix, LIBRARY_SUFFIX) == 0) n -= suffix;
        if (strlen(m->model_identifier) != n || strncmp(base, m->model_identifier, n) != 0) {
            snprintf(error, error_size,
                     "wrong modelIdentifier: this binary was built as '%s' but is loaded as '%.*s'",
                     m->model_identifier, (int)n, base);
            return 0;
        }
    }
    char path[JOIN_SIZE];
    snprintf(path, sizeof path, "%s/../modelDescription.xml", resources);
    FILE *f = fopen(path, "rb");
    if (f) { /* hosts that unzip the whole archive: the description must be this build's */
        static const size_t limit = 4 << 20;
        char *xml = (char *)malloc(limit + 1);
        size_t got = xml ? fread(xml, 1, limit, f) : 0;
        fclose(f);
        if (xml) {
            xml[got] = '\0';
            char value[256];
            int ok = 1;
            if (xml_attribute(xml, "guid", value, sizeof value) && strcmp(value, m->guid) != 0) {
                snprintf(error, error_size, "modelDescription.xml has guid %s, the binary expects %s",
                         value, m->guid);
                ok = 0;
            } else if (xml_attribute(xml, "modelIdentifier", value, sizeof value) &&
                       strcmp(value, m->model_identifier) != 0) {
                snprintf(error, error_size,
                         "modelDescription.xml has modelIdentifier '%s', the binary is '%s'",
                         value, m->model_identifier);
                ok = 0;
            }
            free(xml);
            if (!ok) return 0;
        }
    }
    snprintf(path, sizeof path, "%s/slavemodule.txt", resources);
    f = fopen(path, "r");
    if (f == NULL) {
        snprintf(error, error_size, "resources/slavemodule.txt is missing or unreadable (%s)",
                 strerror(errno));
        return 0;
    }
    char line[512] = "";
    if (fgets(line, sizeof line, f) == NULL) line[0] = '\0';
    fclose(f);
    size_t n = strlen(line);
    while (n > 0 && isspace((unsigned char)line[n - 1])) line[--n] = '\0';
    if (!is_identifier(line)) {
        snprintf(error, error_size, "resources/slavemodule.txt does not name a Python module ('%s')",
                 line);
        return 0;
    }
    snprintf(module, module_size, "%s", line);
    snprintf(path, sizeof path, "%s/%s.py", resources, module);
    if (!readable_file(path)) {
        snprintf(error, error_size, "the slave script resources/%s.py is missing or unreadable",
                 module);
        return 0;
    }
    for (size_t i = 0; i < m->n_required; i++) {
        snprintf(path, sizeof path, "%s/%s", resources, m->required[i]);
        if (!readable_file(path)) {
            snprintf(error, error_size,
                     "bundled file resources/%s is missing or unreadable (incomplete FMU archive)",
                     m->required[i]);
            return 0;
        }
    }
    return 1;
}

/* ------------------------------------------------------------------------ finding Python */
typedef struct {
    char libpython[PATH_SIZE];
    char home[PATH_SIZE];
} Candidate;

/* <home>/lib/pythonX.Y/os.py and encodings/ exist: Python can start with this home. */
static int home_has_stdlib(const char *home, int major, int minor) {
    char path[JOIN_SIZE];
    snprintf(path, sizeof path, "%s/lib/python%d.%d/os.py", home, major, minor);
    if (!readable_file(path)) return 0;
    snprintf(path, sizeof path, "%s/lib/python%d.%d/encodings/__init__.py", home, major, minor);
    return readable_file(path);
}

/* The home of a libpython: the nearest ancestor folder holding the standard library. */
static int home_of_library(const char *libpython, int major, int minor, char *home, size_t size) {
    char path[JOIN_SIZE];
    snprintf(path, sizeof path, "%s", libpython);
    for (int up = 0; up < 4; up++) {
        dirname_in_place(path);
        if (path[0] == '\0') break;
        if (home_has_stdlib(path, major, minor)) {
            if (strlen(path) >= size) return 0;
            memcpy(home, path, strlen(path) + 1);
            return 1;
        }
        if (strcmp(path, "/") == 0) break;
    }
    return 0;
}

static long long now_ms(void) {
    struct timeval tv;
    gettimeofday(&tv, NULL);
    return (long long)tv.tv_sec * 1000 + tv.tv_usec / 1000;
}

extern char **environ;

/* Run ``python`` to ask for its version, home and libpython. */
static int query_interpreter(const char *python, int *major, int *minor, Candidate *c,
                             char *reason, size_t reason_size) {
    static const char *code =
        "import sys, sysconfig, os\n"
        "v = sysconfig.get_config_var\n"
        "name = v('INSTSONAME') or v('LDLIBRARY') or ''\n"
        "print(sys.version_info[0], sys.version_info[1])\n"
        "print(sys.base_prefix)\n"
        "print(os.path.join(v('LIBDIR') or '', name) if name else '')\n";
    int fds[2];
    if (pipe(fds) != 0) {
        snprintf(reason, reason_size, "pipe: %s", strerror(errno));
        return 0;
    }
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    posix_spawn_file_actions_addopen(&actions, 0, "/dev/null", O_RDONLY, 0);
    posix_spawn_file_actions_adddup2(&actions, fds[1], 1);
    posix_spawn_file_actions_addopen(&actions, 2, "/dev/null", O_WRONLY, 0);
    posix_spawn_file_actions_addclose(&actions, fds[0]);
    posix_spawn_file_actions_addclose(&actions, fds[1]);
    char *argv[] = {(char *)python, (char *)"-I", (char *)"-S", (char *)"-c", (char *)code, NULL};
    pid_t pid;
    int rc = posix_spawn(&pid, python, &actions, NULL, argv, environ);
    posix_spawn_file_actions_destroy(&actions);
    close(fds[1]);
    if (rc != 0) {
        close(fds[0]);
        snprintf(reason, reason_size, "cannot run it: %s", strerror(rc));
        return 0;
    }
    char output[3 * PATH_SIZE] = "";
    size_t used = 0;
    long long deadline = now_ms() + QUERY_TIMEOUT_MS;
    int timed_out = 0;
    for (;;) {
        long long left = deadline - now_ms();
        if (left <= 0) { timed_out = 1; break; }
        struct pollfd p = {fds[0], POLLIN, 0};
        int ready = poll(&p, 1, (int)left);
        if (ready < 0 && errno == EINTR) continue;
        if (ready <= 0) { timed_out = ready == 0; break; }
        ssize_t got = read(fds[0], output + used, sizeof output - 1 - used);
        if (got < 0 && errno == EINTR) continue;
        if (got <= 0) break;
        used += (size_t)got;
        if (used >= sizeof output - 1) break;
    }
    output[used] = '\0';
    close(fds[0]);
    if (timed_out) kill(pid, SIGKILL);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR) {
    }
    if (timed_out) {
        snprintf(reason, reason_size, "it did not answer within %d s", QUERY_TIMEOUT_MS / 1000);
        return 0;
    }
    char *line2 = strchr(output, '\n');
    char *line3 = line2 ? strchr(line2 + 1, '\n') : NULL;
    if (line2 == NULL || line3 == NULL || sscanf(output, "%d %d", major, minor) != 2) {
        snprintf(reason, reason_size, "it did not report its configuration");
        return 0;
    }
    *line2++ = '\0';
    *line3++ = '\0';
    char *end = strchr(line3, '\n');
    if (end) *end = '\0';
    snprintf(c->home, sizeof c->home, "%s", line2);
    snprintf(c->libpython, sizeof c->libpython, "%s", line3);
    return 1;
}

static void *python_library = NULL; /* the libpython this runtime loaded (never unloaded) */

/* Load ``c`` and start Python with its home; 1 on success, else 0 and the reason. */
static int start_python(const Candidate *c, int major, int minor, int exact_minor, char *reason,
                        size_t reason_size) {
    if (c->libpython[0] == '\0' || !readable_file(c->libpython)) {
        snprintf(reason, reason_size, "no shared libpython (%s)",
                 c->libpython[0] ? c->libpython : "the interpreter has none");
        return 0;
    }
    if (!home_has_stdlib(c->home, major, minor)) {
        snprintf(reason, reason_size, "no standard library python%d.%d under home %s", major, minor,
                 c->home);
        return 0;
    }
    void *handle = dlopen(c->libpython, RTLD_NOW | RTLD_GLOBAL);
    if (handle == NULL) {
        snprintf(reason, reason_size, "dlopen failed: %s", dlerror());
        return 0;
    }
    char missing[128];
    int got_major, got_minor;
    if (!resolve_python(handle, missing, sizeof missing)) {
        snprintf(reason, reason_size, "%s lacks %s", c->libpython, missing);
        return 0; /* not unloaded: RTLD_GLOBAL symbols may already be bound elsewhere */
    }
    if (!parse_version(py.GetVersion(), &got_major, &got_minor) || got_major != major ||
        (exact_minor ? got_minor != minor : got_minor < minor)) {
        snprintf(reason, reason_size, "%s is Python %.10s, need %d.%d%s", c->libpython,
                 py.GetVersion(), major, minor, exact_minor ? "" : " or newer");
        return 0;
    }
    if (!py.IsInitialized()) {
        if (py.IgnoreEnvironmentFlag) *py.IgnoreEnvironmentFlag = 1; /* the host's PYTHON* vars */
        if (py.NoUserSiteDirectory) *py.NoUserSiteDirectory = 1;
        if (py.NoSiteFlag) *py.NoSiteFlag = 1; /* the FMU bundles all it needs */
        if (py.DontWriteBytecodeFlag) *py.DontWriteBytecodeFlag = 1;
        static wchar_t *home = NULL; /* must outlive the interpreter */
        home = py.DecodeLocale(c->home, NULL);
        if (home == NULL) {
            snprintf(reason, reason_size, "cannot decode the home path %s", c->home);
            return 0;
        }
        py.SetPythonHome(home);
        const char *locale = setlocale(LC_CTYPE, NULL);
        char *saved_locale = locale ? copy_string(locale) : NULL;
        py.InitializeEx(0); /* 0: no signal handlers in the host process */
        if (saved_locale) {
            setlocale(LC_CTYPE, saved_locale);
            free(saved_locale);
        }
        if (!py.IsInitialized()) {
            snprintf(reason, reason_size, "Python did not initialise with home %s", c->home);
            return 0;
        }
        py.EvalSaveThread(); /* every call takes the GIL with PyGILState_Ensure */
    }
    python_library = handle;
    py.ready = 1;
    return 1;
}

static const char *const LIBRARY_DIRS[] = {
    "/usr/lib/x86_64-linux-gnu", "/usr/lib/aarch64-linux-gnu", "/usr/lib64", "/usr/lib",
    "/usr/local/lib", "/opt/homebrew/lib", NULL,
};

/* Make the C API usable: the host's Python, or one found and started here. */
static int ensure_python(const Manifest *m, char *error, size_t error_size) {
    if (py.ready) return 1;
    int (*host_is_initialized)(void) = NULL;
    *(void **)(&host_is_initialized) = dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    int major, minor;
    parse_version(m->python_version, &major, &minor);
    char reason[PATH_SIZE + 256];
    if (host_is_initialized != NULL && host_is_initialized()) {
        char missing[128];
        int got_major, got_minor;
        if (!resolve_python(RTLD_DEFAULT, missing, sizeof missing)) {
            snprintf(error, error_size, "the host's Python lacks %s", missing);
            return 0;
        }
        if (!parse_version(py.GetVersion(), &got_major, &got_minor) || got_major != major ||
            got_minor < minor) {
            snprintf(error, error_size, "the host process runs Python %.10s; this FMU needs %d.%d "
                     "or newer", py.GetVersion(), major, minor);
            return 0;
        }
        py.ready = 1;
        return 1;
    }
    snprintf(error, error_size, "no usable Python %d.%d found; tried:", major, minor);
    Candidate c;
    const char *override = getenv(OVERRIDE_VARIABLE);
    if (override && override[0]) {
        memset(&c, 0, sizeof c);
        const char *base = strrchr(override, '/');
        base = base ? base + 1 : override;
        int ok = 0;
        if (strncmp(base, "libpython", 9) == 0) {
            snprintf(c.libpython, sizeof c.libpython, "%s", override);
            if (!home_of_library(override, major, minor, c.home, sizeof c.home))
                snprintf(reason, sizeof reason, "no standard library python%d.%d next to it",
                         major, minor);
            else
                ok = start_python(&c, major, minor, 0, reason, sizeof reason);
        } else {
            int got_major, got_minor;
            ok = query_interpreter(override, &got_major, &got_minor, &c, reason, sizeof reason);
            if (ok) ok = start_python(&c, got_major, got_minor, 0, reason, sizeof reason);
            if (ok && (got_major != major || got_minor < minor)) ok = 0;
        }
        if (ok) return 1;
        append(error, error_size, " %s=%s (%s). Set %s to a Python %d.%d (or newer) executable "
               "or its libpython", OVERRIDE_VARIABLE, override, reason, OVERRIDE_VARIABLE, major,
               minor);
        return 0;
    }
    /* 2. the interpreter recorded at build time */
    memset(&c, 0, sizeof c);
    snprintf(c.libpython, sizeof c.libpython, "%s", m->python_libpython);
    snprintf(c.home, sizeof c.home, "%s", m->python_home);
    if (start_python(&c, major, minor, 1, reason, sizeof reason)) return 1;
    append(error, error_size, " the build's Python %s (%s);", m->python_executable, reason);
    /* 3. python3.X on PATH */
    const char *search = getenv("PATH");
    if (search == NULL || search[0] == '\0') search = "/usr/local/bin:/usr/bin:/bin";
    char *dirs = copy_string(search);
    int found = 0;
    for (char *dir = strtok(dirs, ":"); dir; dir = strtok(NULL, ":")) {
        char exe[JOIN_SIZE];
        snprintf(exe, sizeof exe, "%s/python%d.%d", dir[0] ? dir : ".", major, minor);
        if (access(exe, X_OK) != 0) continue;
        found = 1;
        int got_major, got_minor;
        memset(&c, 0, sizeof c);
        if (query_interpreter(exe, &got_major, &got_minor, &c, reason, sizeof reason) &&
            start_python(&c, major, minor, 1, reason, sizeof reason)) {
            free(dirs);
            return 1;
        }
        append(error, error_size, " %s (%s);", exe, reason);
    }
    free(dirs);
    if (!found) append(error, error_size, " no python%d.%d in %s;", major, minor, search);
    /* 4. libpython3.X in the usual library folders */
    found = 0;
    for (const char *const *dir = LIBRARY_DIRS; *dir; dir++) {
        memset(&c, 0, sizeof c);
        snprintf(c.libpython, sizeof c.libpython, "%s/libpython%d.%d%s.1.0", *dir, major, minor,
                 LIBRARY_SUFFIX);
        if (!readable_file(c.libpython)) continue;
        found = 1;
        if (home_of_library(c.libpython, major, minor, c.home, sizeof c.home) &&
            start_python(&c, major, minor, 1, reason, sizeof reason))
            return 1;
        append(error, error_size, " %s (%s);", c.libpython,
               c.home[0] ? reason : "no standard library next to it");
    }
    if (!found) {
        append(error, error_size, " no libpython%d.%d%s.1.0 in", major, minor, LIBRARY_SUFFIX);
        for (const char *const *dir = LIBRARY_DIRS; *dir; dir++)
            append(error, error_size, "%s%s", dir == LIBRARY_DIRS ? " " : ", ", *dir);
        append(error, error_size, ";");
    }
    append(error, error_size, " set %s to a Python %d.%d executable or its libpython",
           OVERRIDE_VARIABLE, major, minor);
    return 0;
}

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
    char *name;
    char *resources;
    fmi2Boolean visible;
    fmi2CallbackFunctions host;
    int host_logging;
    size_t n_categories;
    char **categories;
    int dead;
    fmi2Status worst; /* worst status logged during the current call */
    PyObject *cls, *instance, *log_queue;
    PyObject *setup_experiment, *enter_initialization_mode, *exit_initialization_mode, *do_step,
        *terminate, *get_state, *set_state, *to_bytes, *from_bytes;
    PyObject *get[KINDS], *set[KINDS];
    ReferenceCache get_refs[KINDS], set_refs[KINDS];
    PyObject *strings; /* keeps the last fmi2GetString results alive */
} Instance;

static int category_enabled(const Instance *s, const char *category) {
    if (!s->host_logging) return 0;
    if (s->n_categories == 0) return 1;
    for (size_t i = 0; i < s->n_categories; i++)
        if (category && strcmp(s->categories[i], category) == 0) return 1;
    return 0;
}

static void emit(const Instance *s, fmi2Status status, const char *category, const char *text) {
    if (s->host.logger == NULL) return;
    if (!(status >= fmi2Error || category_enabled(s, category))) return;
    /* The FMI message is a printf format: text without '%' goes as it is (naive hosts print it
       verbatim), text with '%' through "%s" (safe for formatting hosts). */
    if (strchr(text, '%'))
        s->host.logger(s->host.componentEnvironment, s->name, status, category, "%s", text);
    else
        s->host.logger(s->host.componentEnvironment, s->name, status, category, text);
}

static const char *status_category(fmi2Status status) {
    switch (status) {
    case fmi2Warning: return "logStatusWarning";
    case fmi2Discard: return "logStatusDiscard";
    case fmi2Error: return "logStatusError";
    case fmi2Fatal: return "logStatusFatal";
    default: return "logAll";
    }
}

static void report(Instance *s, fmi2Status status, const char *text) {
    if (status > s->worst) s->worst = status;
    emit(s, status, status_category(status), text);
}

static void report_before_instance(const fmi2CallbackFunctions *functions, const char *name,
                                   const char *text) {
    if (functions && functions->logger)
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError", "%s",
                          text);
}

static void decref(PyObject **o) {
    if (*o) py.DecRef(*o);
    *o = NULL;
}

/* Forward the messages the slave queued (pythonfmu's log queue) and empty the queue. */
static void drain_log(Instance *s) {
    if (s->log_queue == NULL) return;
    Py_ssize_t_ n = py.ListSize(s->log_queue);
    if (n <= 0) {
        if (n < 0) py.ErrClear();
        return;
    }
    for (Py_ssize_t_ i = 0; i < n; i++) {
        PyObject *message = py.ListGetItem(s->log_queue, i); /* borrowed */
        if (message == NULL) { py.ErrClear(); continue; }
        PyObject *status = py.GetAttrString(message, "status");
        PyObject *category = py.GetAttrString(message, "category");
        PyObject *msg = py.GetAttrString(message, "msg");
        PyObject *text = msg ? py.ObjectStr(msg) : NULL;
        long level = status ? py.LongAsLong(status) : (long)fmi2Error;
        if (level < fmi2OK || level > fmi2Fatal) level = fmi2Error;
        const char *category_text = category && category != py.None ? py.UnicodeAsUTF8(category) : NULL;
        const char *message_text = text ? py.UnicodeAsUTF8(text) : NULL;
        if (py.ErrOccurred()) py.ErrClear();
        if (level > s->worst) s->worst = (fmi2Status)level;
        emit(s, (fmi2Status)level, category_text ? category_text : status_category((fmi2Status)level),
             message_text ? message_text : "(unreadable log message)");
        decref(&status);
        decref(&category);
        decref(&msg);
        decref(&text);
    }
    if (py.ListSetSlice(s->log_queue, 0, n, NULL) != 0) py.ErrClear();
}

/* The pending Python exception as "Type: message" (cleared); 1 if it is a KeyboardInterrupt. */
static int take_exception(char *out, size_t size) {
    PyObject *type = NULL, *value = NULL, *traceback = NULL;
    py.ErrFetch(&type, &value, &traceback);
    if (type == NULL) {
        snprintf(out, size, "unknown error (no Python exception set)");
        return 0;
    }
    py.ErrNormalize(&type, &value, &traceback);
    int interrupt = py.ErrGivenExceptionMatches(type, *py.KeyboardInterrupt);
    PyObject *type_name = py.GetAttrString(type, "__name__");
    PyObject *text = value ? py.ObjectStr(value) : NULL;
    const char *a = type_name ? py.UnicodeAsUTF8(type_name) : NULL;
    const char *b = text ? py.UnicodeAsUTF8(text) : NULL;
    snprintf(out, size, "%s%s%s", a ? a : "exception", b && b[0] ? ": " : "", b ? b : "");
    decref(&type_name);
    decref(&text);
    decref(&type);
    decref(&value);
    decref(&traceback);
    if (py.ErrOccurred()) py.ErrClear();
    return interrupt;
}

/* A Python call of ``what`` failed: fmi2Fatal (an exception escaped the slave) or fmi2Error
   (KeyboardInterrupt: the host interrupted the slave, whose state may be half-updated; the host
   sees the Error, the instance can still be reset or freed). */
static fmi2Status python_failure(Instance *s, const char *what) {
    char exception[2048], message[2400];
    int interrupt = take_exception(exception, sizeof exception);
    if (interrupt) {
        snprintf(message, sizeof message, "%s interrupted (%s)", what, exception);
        report(s, fmi2Error, message);
        return fmi2Error;
    }
    snprintf(message, sizeof message, "%s: unhandled Python exception in the slave: %s", what,
             exception);
    report(s, fmi2Fatal, message);
    s->dead = 1;
    return fmi2Fatal;
}

/* owner.name (new reference), or NULL when it has none */
static PyObject *method(const char *name, PyObject *owner) {
    PyObject *m = py.GetAttrString(owner, name);
    if (m == NULL) py.ErrClear();
    return m;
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
    for (size_t i = 0; i < s->n_categories; i++) free(s->categories[i]);
    free(s->categories);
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
    Manifest manifest;
    char module[512];
    if (!read_manifest(resources, &manifest, error, sizeof error)) {
        report_before_instance(functions, name, error);
        return NULL;
    }
    int checked = check_archive(resources, &manifest, fmuGUID, module, sizeof module, error,
                                sizeof error);
    if (checked) {
        pthread_mutex_lock(&python_lock);
        checked = ensure_python(&manifest, error, sizeof error);
        pthread_mutex_unlock(&python_lock);
    }
    if (!checked) {
        free_manifest(&manifest);
        report_before_instance(functions, name, error);
        return NULL;
    }
    Instance *s = (Instance *)calloc(1, sizeof(Instance));
    if (s == NULL) {
        free_manifest(&manifest);
        return NULL;
    }
    s->name = copy_string(name);
    s->resources = copy_string(resources);
    s->visible = visible;
    s->host = *functions;
    s->host_logging = loggingOn == fmi2True;

    GILState gil = py.GILStateEnsure();
    int ok = 0;
    PyObject *sys = py.ImportModule("sys");
    PyObject *path = sys ? py.GetAttrString(sys, "path") : NULL;
    PyObject *folder = py.UnicodeDecodeFSDefault(resources);
    if (path && folder) {
        int present = py.SequenceContains(path, folder);
        ok = present == 1 || (present == 0 && py.ListInsert(path, 0, folder) == 0);
    }
    decref(&folder);
    decref(&path);
    decref(&sys);
    PyObject *loaded = NULL;
    if (ok) {
        loaded = py.ImportModule(module);
        if (loaded) s->cls = py.GetAttrString(loaded, manifest.slave_class);
        if (s->cls == NULL) {
            char exception[2048];
            take_exception(exception, sizeof exception);
            snprintf(error, sizeof error, "importing the slave %s.%s failed: %s", module,
                     manifest.slave_class, exception);
        } else {
            ok = create_slave(s, error, sizeof error);
        }
        ok = ok && s->cls != NULL;
    } else {
        char exception[2048];
        take_exception(exception, sizeof exception);
        snprintf(error, sizeof error, "cannot add the resources to sys.path: %s", exception);
    }
    decref(&loaded);
    if (!ok) {
        release_slave(s);
        decref(&s->cls);
    }
    py.GILStateRelease(gil);
    free_manifest(&manifest);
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
    for (size_t i = 0; i < s->n_categories; i++) free(s->categories[i]);
    free(s->categories);
    s->categories = NULL;
    s->n_categories = 0;
    s->host_logging = loggingOn == fmi2True;
    if (nCategories > 0 && categories != NULL) {
        s->categories = (char **)calloc(nCategories, sizeof(char *));
        if (s->categories == NULL) return fmi2Error;
        for (size_t i = 0; i < nCategories; i++)
            s->categories[i] = copy_string(categories[i] ? categories[i] : "");
        s->n_categories = nCategories;
    }
    return fmi2OK;
}

/* Every FMI call: refuse a dead instance, take the GIL, return max(status, worst logged). */
#define BEGIN(c)                                                                   \
    Instance *s = (Instance *)(c);                                                 \
    if (s == NULL) return fmi2Error;                                               \
    if (s->dead) {                                                                 \
        emit(s, fmi2Fatal, "logStatusFatal", "instance is unusable after a fatal error"); \
        return fmi2Fatal;                                                          \
    }                                                                              \
    GILState gil_ = py.GILStateEnsure();                                           \
    s->worst = fmi2OK;                                                             \
    fmi2Status status = fmi2OK

#define END()                                      \
    drain_log(s);                                  \
    py.GILStateRelease(gil_);                      \
    return status > s->worst ? status : s->worst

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
        s->dead = 1;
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
        if (s->worst > st) st = s->worst;
        s->worst = fmi2OK;
        if (st > worst) worst = st;
        if (st > fmi2Warning || s->dead) break;
    }
    if (failed != NULL) *failed = k;
    status = worst;
    END();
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
