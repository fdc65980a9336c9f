/*
 * wmr-fmu FMI runtimes: the shared core (see wmr_fmi_common.h), compiled into both the FMI 2.0
 * binary (with wmr_fmi_runtime.c) and the FMI 3.0 binary (with wmr_fmi3_runtime.c).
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
 * guid (the FMI 2 guid or FMI 3 instantiationToken), model_identifier, slave_class,
 * python_version (X.Y), python_libpython, python_home, python_executable, and one ``require=``
 * line per bundled file (relative to resources/).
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

#include "wmr_fmi_common.h"
#include "wmr_kernels.h"

#define MANIFEST_NAME "wmr_fmu_runtime.txt"
#define OVERRIDE_VARIABLE "WMR_FMU_PYTHON"
#define QUERY_TIMEOUT_MS 10000
#define LIBRARY_SUFFIX WMR_LIBRARY_SUFFIX

/* ------------------------------------------------------------------------ Python C API */
WmrPython py;

static pthread_mutex_t python_lock = PTHREAD_MUTEX_INITIALIZER; /* Python discovery and start */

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
    RESOLVE(LongFromLongLong, "PyLong_FromLongLong");
    RESOLVE(LongFromUnsignedLongLong, "PyLong_FromUnsignedLongLong");
    RESOLVE(LongAsLongLong, "PyLong_AsLongLong");
    RESOLVE(LongAsUnsignedLongLong, "PyLong_AsUnsignedLongLong");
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
    /* for wmrFmi2PyBatch only (a host without them uses wmrFmi2Batch) */
    *(void **)(&py.CFunctionNewEx) = dlsym(handle, "PyCFunction_NewEx");
    /* for the kernels module only (without them the slaves run their Python arithmetic) */
    *(void **)(&py.ModuleNew) = dlsym(handle, "PyModule_New");
    *(void **)(&py.SetAttrString) = dlsym(handle, "PyObject_SetAttrString");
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
char *wmr_copy_string(const char *s) {
    size_t n = strlen(s) + 1;
    char *c = (char *)malloc(n);
    if (c) memcpy(c, s, n);
    return c;
}

void wmr_append(char *buffer, size_t size, const char *format, ...) {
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
 * The resource location (FMI 2 fmuResourceLocation, FMI 3 resourcePath) -> a plain path, for
 * every form a host passes: file:/p, file:///p, file://localhost/p (percent-decoded), a plain path
 * (used as it is); with or without a trailing slash. ``name`` is the argument's name in messages;
 * ``windows`` selects the Windows forms (file:///C:/p -> C:/p, a plain C:\p). Returns 1, or 0
 * with a message.
 */
int wmr_parse_resource_location(const char *uri, int windows, const char *name, char *out,
                                size_t out_size, char *error, size_t error_size) {
    if (uri == NULL || uri[0] == '\0') {
        snprintf(error, error_size, "%s is %s: the FMU needs its resources folder", name,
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
                     "%s '%s': unsupported URI scheme (expected file:)", name, uri);
            return 0;
        }
        const char *rest = uri + 5;
        if (rest[0] == '/' && rest[1] == '/') {
            const char *authority = rest + 2;
            const char *slash = strchr(authority, '/');
            size_t length = slash ? (size_t)(slash - authority) : strlen(authority);
            if (length != 0 && !(length == 9 && strncasecmp(authority, "localhost", 9) == 0)) {
                snprintf(error, error_size,
                         "%s '%s' names the host '%.*s': only local files "
                         "(file:///path or file://localhost/path) can be loaded", name,
                         uri, (int)length, authority);
                return 0;
            }
            if (slash == NULL) {
                snprintf(error, error_size, "%s '%s' has no path", name, uri);
                return 0;
            }
            path = slash;
        } else if (rest[0] == '/') {
            path = rest;
        } else {
            snprintf(error, error_size,
                     "%s '%s' is not an absolute file URI (file:///path)", name, uri);
            return 0;
        }
        decode = 1;
    }
    size_t n = strlen(path);
    if (n + 1 > out_size) {
        snprintf(error, error_size, "%s is too long (%zu characters)", name, n);
        return 0;
    }
    char *o = out;
    for (const char *p = path; *p;) {
        if (decode && p[0] == '%' && hex_value(p[1]) >= 0 && hex_value(p[2]) >= 0) {
            char c = (char)(hex_value(p[1]) * 16 + hex_value(p[2]));
            if (c == '\0') {
                snprintf(error, error_size, "%s '%s' contains %%00", name, uri);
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
        snprintf(error, error_size, "%s '%s' has an empty path", name, uri);
        return 0;
    }
    return 1;
}

int wmr_fmi_parse_resource_uri(const char *uri, int windows, char *out, size_t out_size,
                               char *error, size_t error_size) {
    return wmr_parse_resource_location(uri, windows, "fmuResourceLocation", out, out_size, error,
                                       error_size);
}

/* ------------------------------------------------------------------------ manifest */
void wmr_free_manifest(WmrManifest *m) {
    for (size_t i = 0; i < m->n_required; i++) free(m->required[i]);
    free(m->required);
    m->required = NULL;
    m->n_required = 0;
}

static void set_field(char *field, size_t size, const char *value) { snprintf(field, size, "%s", value); }

int wmr_read_manifest(const char *resources, WmrManifest *m, char *error, size_t error_size) {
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
            m->required[m->n_required++] = wmr_copy_string(value);
        }
    }
    fclose(f);
    int major, minor;
    if (m->guid[0] == '\0' || m->model_identifier[0] == '\0' || m->slave_class[0] == '\0' ||
        !parse_version(m->python_version, &major, &minor)) {
        snprintf(error, error_size, "resources/%s is damaged (guid, model_identifier, slave_class "
                 "or python_version missing)", MANIFEST_NAME);
        wmr_free_manifest(m);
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

int wmr_check_archive(const char *resources, const WmrManifest *m, const char *token,
                      const WmrTokenName *token_name, char *module, size_t module_size,
                      char *error, size_t error_size) {
    if (token == NULL || strcmp(token, m->guid) != 0) {
        snprintf(error, error_size,
                 "wrong %s: the host passed %s, this binary belongs to the FMU with %s %s "
                 "(modelDescription.xml and binary are from different builds)",
                 token_name->label, token ? token : "NULL", token_name->label, m->guid);
        return 0;
    }
    Dl_info info;
    if (dladdr((void *)&wmr_check_archive, &info) && info.dli_fname) {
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
            if (xml_attribute(xml, token_name->attribute, value, sizeof value) &&
                strcmp(value, m->guid) != 0) {
                snprintf(error, error_size, "modelDescription.xml has %s %s, the binary expects %s",
                         token_name->attribute, value, m->guid);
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
        char *saved_locale = locale ? wmr_copy_string(locale) : NULL;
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
static int ensure_python(const WmrManifest *m, char *error, size_t error_size) {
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
        wmr_append(error, error_size, " %s=%s (%s). Set %s to a Python %d.%d (or newer) executable "
               "or its libpython", OVERRIDE_VARIABLE, override, reason, OVERRIDE_VARIABLE, major,
               minor);
        return 0;
    }
    /* 2. the interpreter recorded at build time */
    memset(&c, 0, sizeof c);
    snprintf(c.libpython, sizeof c.libpython, "%s", m->python_libpython);
    snprintf(c.home, sizeof c.home, "%s", m->python_home);
    if (start_python(&c, major, minor, 1, reason, sizeof reason)) return 1;
    wmr_append(error, error_size, " the build's Python %s (%s);", m->python_executable, reason);
    /* 3. python3.X on PATH */
    const char *search = getenv("PATH");
    if (search == NULL || search[0] == '\0') search = "/usr/local/bin:/usr/bin:/bin";
    char *dirs = wmr_copy_string(search);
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
        wmr_append(error, error_size, " %s (%s);", exe, reason);
    }
    free(dirs);
    if (!found) wmr_append(error, error_size, " no python%d.%d in %s;", major, minor, search);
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
        wmr_append(error, error_size, " %s (%s);", c.libpython,
               c.home[0] ? reason : "no standard library next to it");
    }
    if (!found) {
        wmr_append(error, error_size, " no libpython%d.%d%s.1.0 in", major, minor, LIBRARY_SUFFIX);
        for (const char *const *dir = LIBRARY_DIRS; *dir; dir++)
            wmr_append(error, error_size, "%s%s", dir == LIBRARY_DIRS ? " " : ", ", *dir);
        wmr_append(error, error_size, ";");
    }
    wmr_append(error, error_size, " set %s to a Python %d.%d executable or its libpython",
           OVERRIDE_VARIABLE, major, minor);
    return 0;
}


int wmr_python_from_process(void) {
    pthread_mutex_lock(&python_lock);
    int ok = py.ready;
    if (!ok) {
        char missing[256];
        void *self = dlopen(NULL, RTLD_NOW);
        ok = self != NULL && resolve_python(self, missing, sizeof missing) && py.IsInitialized();
    }
    pthread_mutex_unlock(&python_lock);
    return ok;
}

int wmr_ensure_python(const WmrManifest *m, char *error, size_t error_size) {
    pthread_mutex_lock(&python_lock);
    int ok = ensure_python(m, error, error_size);
    pthread_mutex_unlock(&python_lock);
    return ok;
}

/* ------------------------------------------------------------------------ small helpers */
void wmr_decref(PyObject **o) {
    if (*o) py.DecRef(*o);
    *o = NULL;
}

PyObject *wmr_method(const char *name, PyObject *owner) {
    PyObject *m = py.GetAttrString(owner, name);
    if (m == NULL) py.ErrClear();
    return m;
}

int wmr_load_slave_class(const char *resources, const char *module, const char *class_name,
                         PyObject **cls, char *error, size_t error_size) {
    int ok = 0;
    PyObject *sys = py.ImportModule("sys");
    PyObject *path = sys ? py.GetAttrString(sys, "path") : NULL;
    PyObject *folder = py.UnicodeDecodeFSDefault(resources);
    if (path && folder) {
        int present = py.SequenceContains(path, folder);
        ok = present == 1 || (present == 0 && py.ListInsert(path, 0, folder) == 0);
    }
    wmr_decref(&folder);
    wmr_decref(&path);
    wmr_decref(&sys);
    if (!ok) {
        char exception[2048];
        wmr_take_exception(exception, sizeof exception);
        snprintf(error, error_size, "cannot add the resources to sys.path: %s", exception);
        return 0;
    }
    wmr_kernels_install(); /* _wmr_kernels in sys.modules before the slave imports it */
    PyObject *loaded = py.ImportModule(module);
    if (loaded) *cls = py.GetAttrString(loaded, class_name);
    wmr_decref(&loaded);
    if (*cls == NULL) {
        char exception[2048];
        wmr_take_exception(exception, sizeof exception);
        snprintf(error, error_size, "importing the slave %s.%s failed: %s", module, class_name,
                 exception);
        return 0;
    }
    return 1;
}

/* ------------------------------------------------------------------------ logging */
static int category_enabled(const WmrCore *core, const char *category) {
    if (!core->host_logging) return 0;
    if (core->n_categories == 0) return 1;
    for (size_t i = 0; i < core->n_categories; i++)
        if (category && strcmp(core->categories[i], category) == 0) return 1;
    return 0;
}

void wmr_emit(WmrCore *core, int status, const char *category, const char *text) {
    if (!(status >= WMR_ERROR || category_enabled(core, category))) return;
    core->sink(core, status, category, text);
}

const char *wmr_status_category(int status) {
    switch (status) {
    case WMR_WARNING: return "logStatusWarning";
    case WMR_DISCARD: return "logStatusDiscard";
    case WMR_ERROR: return "logStatusError";
    case WMR_FATAL: return "logStatusFatal";
    default: return "logAll";
    }
}

void wmr_report(WmrCore *core, int status, const char *text) {
    if (status > core->worst) core->worst = status;
    wmr_emit(core, status, wmr_status_category(status), text);
}

void wmr_free_categories(WmrCore *core) {
    for (size_t i = 0; i < core->n_categories; i++) free(core->categories[i]);
    free(core->categories);
    core->categories = NULL;
    core->n_categories = 0;
}

int wmr_set_logging(WmrCore *core, int on, size_t n, const char *const categories[]) {
    wmr_free_categories(core);
    core->host_logging = on;
    if (n > 0 && categories != NULL) {
        core->categories = (char **)calloc(n, sizeof(char *));
        if (core->categories == NULL) return 0;
        for (size_t i = 0; i < n; i++)
            core->categories[i] = wmr_copy_string(categories[i] ? categories[i] : "");
        core->n_categories = n;
    }
    return 1;
}

void wmr_drain_log(WmrCore *core, PyObject *queue) {
    if (queue == NULL) return;
    Py_ssize_t_ n = py.ListSize(queue);
    if (n <= 0) {
        if (n < 0) py.ErrClear();
        return;
    }
    for (Py_ssize_t_ i = 0; i < n; i++) {
        PyObject *message = py.ListGetItem(queue, i); /* borrowed */
        if (message == NULL) { py.ErrClear(); continue; }
        PyObject *status = py.GetAttrString(message, "status");
        PyObject *category = py.GetAttrString(message, "category");
        PyObject *msg = py.GetAttrString(message, "msg");
        PyObject *text = msg ? py.ObjectStr(msg) : NULL;
        long level = status ? py.LongAsLong(status) : (long)WMR_ERROR;
        if (level < WMR_OK || level > WMR_FATAL) level = WMR_ERROR;
        const char *category_text = category && category != py.None ? py.UnicodeAsUTF8(category) : NULL;
        const char *message_text = text ? py.UnicodeAsUTF8(text) : NULL;
        if (py.ErrOccurred()) py.ErrClear();
        if (level > core->worst) core->worst = (int)level;
        wmr_emit(core, (int)level, category_text ? category_text : wmr_status_category((int)level),
                 message_text ? message_text : "(unreadable log message)");
        wmr_decref(&status);
        wmr_decref(&category);
        wmr_decref(&msg);
        wmr_decref(&text);
    }
    if (py.ListSetSlice(queue, 0, n, NULL) != 0) py.ErrClear();
}

/* ------------------------------------------------------------------------ exceptions */
int wmr_take_exception(char *out, size_t size) {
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
    wmr_decref(&type_name);
    wmr_decref(&text);
    wmr_decref(&type);
    wmr_decref(&value);
    wmr_decref(&traceback);
    if (py.ErrOccurred()) py.ErrClear();
    return interrupt;
}

/* KeyboardInterrupt: the host interrupted the slave, whose state may be half-updated; the host
   sees the Error, the instance can still be reset or freed. */
int wmr_python_failure(WmrCore *core, const char *what) {
    char exception[2048], message[2400];
    int interrupt = wmr_take_exception(exception, sizeof exception);
    if (interrupt) {
        snprintf(message, sizeof message, "%s interrupted (%s)", what, exception);
        wmr_report(core, WMR_ERROR, message);
        return WMR_ERROR;
    }
    snprintf(message, sizeof message, "%s: unhandled Python exception in the slave: %s", what,
             exception);
    wmr_report(core, WMR_FATAL, message);
    core->dead = 1;
    return WMR_FATAL;
}
