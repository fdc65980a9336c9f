/*
 * libcosim_host: a native co-simulation program whose FMI host is libcosim (Open Simulation
 * Platform's C++ engine), driven through its C API, libcosimc. Nothing in this process is Python
 * and nothing of the FMI side is ours: libcosim reads the system file, unzips the FMUs, builds the
 * resource URI, calls fmi2Instantiate, sets the parameters, connects the instances and steps them.
 * This program only asks for the system, observes its outputs and prints them.
 *
 * usage: libcosim_host ssp|osp CONFIG START_NS STOP_NS INTERVAL_NS OUT.csv
 *   ssp CONFIG   an .ssp archive (or an SSP folder), loaded with cosim_ssp_execution_create
 *   osp CONFIG   an OspSystemStructure.xml (or its folder), cosim_osp_config_execution_create
 *   START_NS     the start time (integer nanoseconds, libcosim's time unit)
 *   STOP_NS      the stop time; STOP_NS - START_NS must be a multiple of INTERVAL_NS
 *   INTERVAL_NS  output interval: the program simulates until START + k * INTERVAL and writes a row
 *   OUT.csv      the output file (not stdout: libcosim prints its log messages on stdout)
 *
 * Output (CSV): a header "time_ns,INSTANCE.OUTPUT,..." naming every Real, Integer and
 * Boolean output of every instance (instances in libcosim's index order, within an instance Real,
 * then Integer, then Boolean outputs in libcosim's variable order), then one row per output time:
 * the time in nanoseconds, Reals as %.17g (they read back exactly), Integers and Booleans as %d.
 * Exit status: 0 on success, 1 if libcosim reports an error (its message on stderr; the rows before
 * the failure are written), 2 on usage errors. The execution (hence every FMU instance) is
 * destroyed before exit.
 *
 * The libcosimc declarations below are written for this program from the libcosimc documentation
 * (cosim.h of libcosimc 0.11, the version libcosimpy 0.0.6 ships): only what is called here.
 */
#include <errno.h>
#include <inttypes.h>
#include <stdbool.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- libcosimc: types ---------------------------------------------------------------------- */

/* Times and durations are signed 64-bit nanosecond counts; a slave is addressed by an int index,
 * a variable by a 32-bit FMI value reference. Enumerations are plain C enums (int-sized). */
typedef int64_t lc_time_ns;
typedef uint32_t lc_value_reference;
typedef int lc_slave_index;

/* Opaque handles. */
typedef struct cosim_execution_s lc_execution;
typedef struct cosim_observer_s lc_observer;

/* Variable type, causality and log severity codes (their order in the C API's enums). */
enum { LC_TYPE_REAL = 0, LC_TYPE_INTEGER = 1, LC_TYPE_STRING = 2, LC_TYPE_BOOLEAN = 3 };
enum { LC_CAUSALITY_OUTPUT = 2 };
enum { LC_SEVERITY_WARNING = 3 };

/* Names in the two descriptive structs are fixed 1024-byte character arrays. */
#define LC_NAME_SIZE 1024

typedef struct {
    char name[LC_NAME_SIZE];
    lc_slave_index index;
} lc_slave_info;

typedef struct {
    char name[LC_NAME_SIZE];
    lc_value_reference reference;
    int type;        /* LC_TYPE_* */
    int causality;   /* LC_CAUSALITY_* */
    int variability;
} lc_variable_description;

typedef struct {
    int major;
    int minor;
    int patch;
} lc_version;

/* ---- libcosimc: the functions this program calls ------------------------------------------- */

/* Errors: functions return -1 or NULL; these describe the last error of the calling thread. */
extern int cosim_last_error_code(void);
extern const char *cosim_last_error_message(void);

extern void cosim_log_set_output_level(int severity);
extern lc_version cosim_libcosim_version(void);

/* Executions from a system description; when the flag is false the file's start time is used. */
extern lc_execution *cosim_ssp_execution_create(const char *ssp, bool use_start, lc_time_ns start);
extern lc_execution *cosim_osp_config_execution_create(const char *osp, bool use_start,
                                                       lc_time_ns start);
extern int cosim_execution_destroy(lc_execution *execution);

/* Returns 1 when the target time was reached, 0 when stopped before it, -1 on error. */
extern int cosim_execution_simulate_until(lc_execution *execution, lc_time_ns target);

extern size_t cosim_execution_get_num_slaves(lc_execution *execution);
extern int cosim_execution_get_slave_infos(lc_execution *execution, lc_slave_info infos[],
                                           size_t count);
/* Returns the number of variables (written), or -1. */
extern int cosim_slave_get_num_variables(lc_execution *execution, lc_slave_index slave);
extern int cosim_slave_get_variables(lc_execution *execution, lc_slave_index slave,
                                     lc_variable_description variables[], size_t count);

/* An observer that keeps the last value of every variable; owned by the caller. */
extern lc_observer *cosim_last_value_observer_create(void);
extern int cosim_execution_add_observer(lc_execution *execution, lc_observer *observer);
extern int cosim_observer_destroy(lc_observer *observer);
extern int cosim_observer_slave_get_real(lc_observer *observer, lc_slave_index slave,
                                         const lc_value_reference vrs[], size_t count,
                                         double values[]);
extern int cosim_observer_slave_get_integer(lc_observer *observer, lc_slave_index slave,
                                            const lc_value_reference vrs[], size_t count,
                                            int values[]);
extern int cosim_observer_slave_get_boolean(lc_observer *observer, lc_slave_index slave,
                                            const lc_value_reference vrs[], size_t count,
                                            bool values[]);

/* ---- this program ---------------------------------------------------------------------------- */

/* The outputs of one type of one instance, read with one observer call per output row. */
typedef struct {
    lc_slave_index slave;
    int type;
    size_t count;
    lc_value_reference *vrs;
    double *reals;
    int *integers;
    bool *booleans;
} output_group;

/* Print "libcosim_host: WHAT: <libcosim's message> (libcosim error code N)" on one line. */
static int fail(const char *what) {
    int code = cosim_last_error_code();
    const char *message = cosim_last_error_message();
    if (message == NULL || message[0] == '\0') message = "no message";
    size_t length = strlen(message);
    while (length > 0 && (message[length - 1] == '\n' || message[length - 1] == ' ')) --length;
    fprintf(stderr, "libcosim_host: %s: %.*s (libcosim error code %d)\n", what, (int)length,
            message, code);
    return 1;
}

static int parse_ns(const char *text, const char *what, lc_time_ns *out) {
    char *end = NULL;
    errno = 0;
    long long value = strtoll(text, &end, 10);
    if (errno != 0 || end == text || *end != '\0') {
        fprintf(stderr, "libcosim_host: %s '%s' is not an integer number of nanoseconds\n", what,
                text);
        return 0;
    }
    *out = (lc_time_ns)value;
    return 1;
}

static void *checked_calloc(size_t count, size_t size) {
    void *p = calloc(count == 0 ? 1 : count, size);
    if (p == NULL) {
        fprintf(stderr, "libcosim_host: out of memory\n");
        exit(1);
    }
    return p;
}

/* Collect the outputs of every instance and print the CSV header; 0 on success, else 1. */
static int collect_outputs(lc_execution *execution, FILE *out, output_group **groups_out,
                           size_t *n_groups_out) {
    size_t n_slaves = cosim_execution_get_num_slaves(execution);
    lc_slave_info *infos = checked_calloc(n_slaves, sizeof *infos);
    if (cosim_execution_get_slave_infos(execution, infos, n_slaves) != 0) {
        free(infos);
        return fail("cosim_execution_get_slave_infos");
    }
    static const int types[] = {LC_TYPE_REAL, LC_TYPE_INTEGER, LC_TYPE_BOOLEAN};
    output_group *groups = checked_calloc(3 * n_slaves, sizeof *groups);
    size_t n_groups = 0;
    fprintf(out, "time_ns");
    /* instances in index order (the info array need not be sorted) */
    for (lc_slave_index index = 0; index < (lc_slave_index)n_slaves; ++index) {
        const lc_slave_info *info = NULL;
        for (size_t i = 0; i < n_slaves; ++i) {
            if (infos[i].index == index) info = &infos[i];
        }
        if (info == NULL) {
            fprintf(stderr, "libcosim_host: libcosim lists no slave with index %d\n", index);
            free(infos);
            return 1;
        }
        int n_vars = cosim_slave_get_num_variables(execution, index);
        if (n_vars < 0) {
            free(infos);
            return fail("cosim_slave_get_num_variables");
        }
        lc_variable_description *vars = checked_calloc((size_t)n_vars, sizeof *vars);
        if (cosim_slave_get_variables(execution, index, vars, (size_t)n_vars) < 0) {
            free(vars);
            free(infos);
            return fail("cosim_slave_get_variables");
        }
        for (size_t t = 0; t < sizeof types / sizeof types[0]; ++t) {
            output_group *g = &groups[n_groups];
            g->slave = index;
            g->type = types[t];
            g->vrs = checked_calloc((size_t)n_vars, sizeof *g->vrs);
            for (int v = 0; v < n_vars; ++v) {
                if (vars[v].causality != LC_CAUSALITY_OUTPUT || vars[v].type != types[t]) continue;
                g->vrs[g->count++] = vars[v].reference;
                fprintf(out, ",%s.%s", info->name, vars[v].name);
            }
            if (g->count == 0) {
                free(g->vrs);
                continue;
            }
            g->reals = checked_calloc(g->count, sizeof *g->reals);
            g->integers = checked_calloc(g->count, sizeof *g->integers);
            g->booleans = checked_calloc(g->count, sizeof *g->booleans);
            ++n_groups;
        }
        free(vars);
    }
    fprintf(out, "\n");
    free(infos);
    *groups_out = groups;
    *n_groups_out = n_groups;
    return 0;
}

static int write_row(lc_observer *observer, FILE *out, lc_time_ns t, output_group *groups,
                     size_t n_groups) {
    for (size_t i = 0; i < n_groups; ++i) {
        output_group *g = &groups[i];
        int rc;
        if (g->type == LC_TYPE_REAL) {
            rc = cosim_observer_slave_get_real(observer, g->slave, g->vrs, g->count, g->reals);
        } else if (g->type == LC_TYPE_INTEGER) {
            rc = cosim_observer_slave_get_integer(observer, g->slave, g->vrs, g->count,
                                                  g->integers);
        } else {
            rc = cosim_observer_slave_get_boolean(observer, g->slave, g->vrs, g->count,
                                                  g->booleans);
        }
        if (rc != 0) return fail("reading the observed outputs");
    }
    fprintf(out, "%" PRId64, t);
    for (size_t i = 0; i < n_groups; ++i) {
        const output_group *g = &groups[i];
        for (size_t k = 0; k < g->count; ++k) {
            if (g->type == LC_TYPE_REAL) {
                fprintf(out, ",%.17g", g->reals[k]);
            } else if (g->type == LC_TYPE_INTEGER) {
                fprintf(out, ",%d", g->integers[k]);
            } else {
                fprintf(out, ",%d", g->booleans[k] ? 1 : 0);
            }
        }
    }
    fprintf(out, "\n");
    return 0;
}

int main(int argc, char **argv) {
    if (argc != 7 || (strcmp(argv[1], "ssp") != 0 && strcmp(argv[1], "osp") != 0)) {
        fprintf(stderr,
                "usage: libcosim_host ssp|osp CONFIG START_NS STOP_NS INTERVAL_NS OUT.csv\n");
        return 2;
    }
    const char *kind = argv[1];
    const char *config = argv[2];
    lc_time_ns start, stop, interval;
    if (!parse_ns(argv[3], "START_NS", &start) || !parse_ns(argv[4], "STOP_NS", &stop) ||
        !parse_ns(argv[5], "INTERVAL_NS", &interval)) {
        return 2;
    }
    if (interval <= 0 || stop <= start || (stop - start) % interval != 0) {
        fprintf(stderr, "libcosim_host: STOP_NS - START_NS must be a positive multiple of "
                        "INTERVAL_NS\n");
        return 2;
    }

    FILE *out = fopen(argv[6], "w");
    if (out == NULL) {
        fprintf(stderr, "libcosim_host: %s: %s\n", argv[6], strerror(errno));
        return 2;
    }

    cosim_log_set_output_level(LC_SEVERITY_WARNING);
    lc_version version = cosim_libcosim_version();
    fprintf(stderr, "libcosim_host: libcosim %d.%d.%d, %s %s\n", version.major, version.minor,
            version.patch, kind, config);

    lc_execution *execution = strcmp(kind, "ssp") == 0
                                  ? cosim_ssp_execution_create(config, true, start)
                                  : cosim_osp_config_execution_create(config, true, start);
    if (execution == NULL) {
        fclose(out);
        return fail(config);
    }

    int status = 0;
    output_group *groups = NULL;
    size_t n_groups = 0;
    lc_observer *observer = cosim_last_value_observer_create();
    if (observer == NULL) {
        status = fail("cosim_last_value_observer_create");
    } else if (cosim_execution_add_observer(execution, observer) != 0) {
        status = fail("cosim_execution_add_observer");
    } else {
        status = collect_outputs(execution, out, &groups, &n_groups);
    }
    int64_t rows = (stop - start) / interval;
    for (int64_t k = 1; status == 0 && k <= rows; ++k) {
        lc_time_ns t = start + k * interval;
        int reached = cosim_execution_simulate_until(execution, t);
        if (reached != 1) {
            char what[96];
            snprintf(what, sizeof what, "simulating until t = %" PRId64 " ns", t);
            status = reached == 0 ? (fprintf(stderr, "libcosim_host: %s: stopped early\n", what), 1)
                                  : fail(what);
            break;
        }
        status = write_row(observer, out, t, groups, n_groups);
    }
    if (fclose(out) != 0 && status == 0) {
        fprintf(stderr, "libcosim_host: %s: %s\n", argv[6], strerror(errno));
        status = 1;
    }

    /* the execution owns the FMU instances: destroying it frees every one before exit */
    if (cosim_execution_destroy(execution) != 0 && status == 0) {
        status = fail("cosim_execution_destroy");
    }
    if (observer != NULL) cosim_observer_destroy(observer);
    for (size_t i = 0; i < n_groups; ++i) {
        free(groups[i].vrs);
        free(groups[i].reals);
        free(groups[i].integers);
        free(groups[i].booleans);
    }
    free(groups);
    return status;
}
