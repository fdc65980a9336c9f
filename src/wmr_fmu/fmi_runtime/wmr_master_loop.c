/*
 * wmrFmi2StepLoop: the wmr-fmu master's step loop in C (not part of FMI; the master looks it up
 * in the binary of one of its instances, like wmrFmi2Batch).
 *
 * The master (src/wmr_fmu/master/runner.py, signals.py) binds the actions of every
 * communication point of one period of its time base to prepared calls. When every instance is
 * one of our FMI 2.0 FMUs loaded natively, it "compiles" that plan once per run into the flat
 * structures below and hands them to this loop, which then runs point after point exactly as
 * the Python loop does: the same wmrFmi2Batch calls (each instance's own, from its own library)
 * in the same order with the same values, the same signal-table stamps and copies. It returns
 * to the master, with where it is in ``WmrLoop``, whenever the master has to act:
 *
 *  - LOOP_STOP_TICK: the point at ``p`` lies at or after the stop time (the master does it);
 *  - LOOP_PYTHON:    action ``a`` of that point is for the master (a staged read whose get
 *                    failed with the step: its Python commit reports it); it resumes after it;
 *  - LOOP_FAILED:    the batch of action ``a`` returned ``status`` > Warning at call ``failed``
 *                    of the variant ``mask`` (the master does the bookkeeping of the Python
 *                    path, and stops or resumes after the action);
 *  - LOOP_STOPPED:   the stop request was set after a point (its row recorded);
 *  - LOOP_ROWS:      the rows buffer is full (the master hands the rows on and resumes);
 *  - LOOP_ERROR:     the stop request could not be read (a Python exception is set);
 *  - LOOP_YIELD:     ``yield_every`` points done since the last return (> 0: the master tells
 *                    a progress display, Observer.coarse_steps);
 *  - LOOP_ABI:       ``abi`` or ``size`` is not this loop's (a master of another version): it
 *                    returns before touching anything else, and the master runs its Python loop;
 *  - LOOP_WATCH:     after a point, a watched table value is beyond its bound or NaN (an
 *                    observer's Observer.watch_limit: the master tells the observers there).
 *
 * Time of a point: (ticks * num) / den, in doubles; the master uses this loop only when
 * |ticks * num| and den are below 2**53, where this is the correctly rounded quotient that
 * Python's int division gives. Called with the GIL held (ctypes PYFUNCTYPE): each wmrFmi2Batch
 * takes it again, recursively. Only libc; nothing else exported.
 */
#include <stdint.h>
#include <string.h>

#include "wmr_fmi_common.h"

/* the layout of WmrFmi2Call (wmr_fmi_runtime.c) */
typedef struct {
    int op;
    const unsigned int *vr;
    size_t nvr;
    void *values;
} LoopCall;

typedef int (*BatchFunction)(void *c, const LoopCall ops[], size_t n, double t, double h,
                             size_t *failed);

enum { OP_BATCH = 0, OP_COMMIT = 1, OP_COMMIT_DIRECT = 2, OP_KEEP = 3, OP_PYTHON = 4 };
enum { LOOP_STOP_TICK = 1, LOOP_PYTHON = 2, LOOP_FAILED = 3, LOOP_STOPPED = 4, LOOP_ROWS = 5,
       LOOP_ERROR = 6, LOOP_YIELD = 7, LOOP_ABI = 8, LOOP_WATCH = 9 };
/* the layout of WmrLoop and what the codes mean: changed with any change of the structures */
#define WMR_LOOP_ABI 2

/* one input type of an instance: set when one of its sources was read since its last set */
typedef struct {
    int64_t n_sources;
    const int64_t *sources; /* instance indices (into stamps) of its sources */
    int64_t written;        /* index into WmrLoop.written */
    int64_t is_real;        /* the table and values are doubles (else ints) */
    const void *table;      /* the table its sources' entries are in */
    const int64_t *positions;
    int64_t count;
    void *values;
} LoopSetter;

typedef struct {
    const LoopCall *calls;
    int64_t n;
} LoopVariant;

typedef struct {
    void *dst;
    const void *src;
    int64_t size;
} LoopCopy;

typedef struct {
    int64_t kind;
    int64_t instance;
    /* OP_BATCH */
    void *component;
    BatchFunction batch;
    double h;
    int64_t reads, steps;
    int64_t n_setters;
    const LoopSetter *setters;
    const LoopVariant *variants; /* [1 << n_setters], by mask */
    size_t *failed;
    /* OP_COMMIT: copies staging -> table; OP_KEEP: reals table -> held, ints -> doubles */
    int64_t n_copies;
    const LoopCopy *copies;
    double *held_real;
    const double *table_real;
    int64_t n_real;
    double *held_int;
    const int *table_int;
    int64_t n_int;
} LoopOp;

typedef struct {
    int64_t offset;
    int64_t record;
    const int64_t *gather; /* op indices */
    int64_t n_gather;
    const int64_t *advance;
    int64_t n_advance;
} LoopPoint;

typedef struct {
    int64_t abi, size; /* WMR_LOOP_ABI, sizeof(WmrLoop): checked first */
    /* the plan */
    int64_t start, stop, length, num, den;
    int64_t n_points;
    const LoopPoint *points;
    const int64_t *first_gather; /* the gather of the start point */
    int64_t n_first;
    const LoopOp *ops;
    /* the counters, shared with the master between calls */
    int64_t n_instances;
    int64_t *stamps; /* [n_instances + 1]: the last one the running count */
    int64_t *written;
    int64_t *steps;    /* per instance */
    int64_t *pending;  /* per instance: a staged get failed (its commit is the master's) */
    /* the rows: (t, recorded...) */
    const double *held;
    int64_t n_recorded;
    const int64_t *recorded;
    double *rows;
    int64_t rows_capacity, rows_n;
    PyObject *stop_request; /* its attribute "requested", read after every point */
    int64_t yield_every, since_yield;
    /* where the loop is (in and out) */
    int64_t base, p, phase, a;
    /* out */
    int64_t ticks, last_good, status, mask, failed;
    double t;
    /* watched table values: after every point, !(table[pos[k]] <= bound[k]) returns LOOP_WATCH */
    const double *watch_table;
    const int64_t *watch_pos;
    const double *watch_bound;
    int64_t n_watch;
} WmrLoop;

/* the op, 0 done (go on), else the LOOP_ code to return */
static int run_op(WmrLoop *L, const LoopOp *o) {
    int64_t *stamps = L->stamps;
    int64_t count = L->n_instances;
    switch (o->kind) {
    case OP_BATCH: {
        int64_t mask = 0;
        int64_t now = stamps[count];
        for (int64_t g = 0; g < o->n_setters; g++) {
            const LoopSetter *s = &o->setters[g];
            int64_t last = stamps[s->sources[0]];
            for (int64_t k = 1; k < s->n_sources; k++)
                if (stamps[s->sources[k]] > last) last = stamps[s->sources[k]];
            if (last > L->written[s->written]) {
                L->written[s->written] = now;
                if (s->is_real) {
                    const double *table = (const double *)s->table;
                    double *values = (double *)s->values;
                    for (int64_t k = 0; k < s->count; k++) values[k] = table[s->positions[k]];
                } else {
                    const int *table = (const int *)s->table;
                    int *values = (int *)s->values;
                    for (int64_t k = 0; k < s->count; k++) values[k] = table[s->positions[k]];
                }
                mask |= (int64_t)1 << g;
            }
        }
        const LoopVariant *v = &o->variants[mask];
        if (v->n == 0) return 0; /* nothing to set (a write alone): no call, as in Python */
        int st = o->batch(o->component, v->calls, (size_t)v->n, L->t, o->h, o->failed);
        if (st > WMR_WARNING) {
            L->status = st;
            L->mask = mask;
            L->failed = (int64_t)*o->failed;
            return LOOP_FAILED;
        }
        if (o->reads) {
            stamps[count] += 1;
            stamps[o->instance] = stamps[count];
        }
        if (o->steps) L->steps[o->instance] += 1;
        return 0;
    }
    case OP_COMMIT:
    case OP_COMMIT_DIRECT:
        if (L->pending[o->instance]) return LOOP_PYTHON;
        for (int64_t k = 0; k < o->n_copies; k++)
            memmove(o->copies[k].dst, o->copies[k].src, (size_t)o->copies[k].size);
        stamps[count] += 1;
        stamps[o->instance] = stamps[count];
        return 0;
    case OP_KEEP:
        if (o->n_real) memcpy(o->held_real, o->table_real, (size_t)o->n_real * sizeof(double));
        for (int64_t k = 0; k < o->n_int; k++) o->held_int[k] = (double)o->table_int[k];
        return 0;
    default:
        return LOOP_PYTHON;
    }
}

__attribute__((visibility("default"))) int wmrFmi2StepLoop(WmrLoop *L) {
    if (L->abi != WMR_LOOP_ABI || L->size != (int64_t)sizeof(WmrLoop)) return LOOP_ABI;
    for (;;) {
        const LoopPoint *pt = &L->points[L->p];
        int64_t ticks = L->base + pt->offset;
        L->ticks = ticks;
        if (L->phase == 0 && L->a == 0) {
            if (ticks >= L->stop) return LOOP_STOP_TICK;
            if (L->rows_n >= L->rows_capacity) return LOOP_ROWS;
        }
        L->t = (double)(ticks * L->num) / (double)L->den;
        if (L->phase == 0) {
            const int64_t *acts = ticks != L->start ? pt->gather : L->first_gather;
            int64_t n = ticks != L->start ? pt->n_gather : L->n_first;
            for (; L->a < n; L->a++) {
                int code = run_op(L, &L->ops[acts[L->a]]);
                if (code) return code;
            }
            L->last_good = ticks;
            L->phase = 1;
            L->a = 0;
        }
        if (L->phase == 1) {
            for (; L->a < pt->n_advance; L->a++) {
                int code = run_op(L, &L->ops[pt->advance[L->a]]);
                if (code) return code;
            }
        }
        if (pt->record) {
            double *row = L->rows + L->rows_n * (L->n_recorded + 1);
            row[0] = L->t;
            for (int64_t k = 0; k < L->n_recorded; k++) row[k + 1] = L->held[L->recorded[k]];
            L->rows_n += 1;
        }
        /* the next point */
        L->phase = 0;
        L->a = 0;
        if (++L->p == L->n_points) {
            L->p = 0;
            L->base += L->length;
        }
        for (int64_t k = 0; k < L->n_watch; k++)
            if (!(L->watch_table[L->watch_pos[k]] <= L->watch_bound[k])) return LOOP_WATCH;
        PyObject *requested = py.GetAttrString(L->stop_request, "requested");
        int stop = requested != NULL ? py.ObjectIsTrue(requested) : -1;
        if (requested != NULL) py.DecRef(requested);
        if (stop < 0) return LOOP_ERROR;
        if (stop) return LOOP_STOPPED;
        if (L->yield_every > 0 && ++L->since_yield >= L->yield_every) {
            L->since_yield = 0;
            return LOOP_YIELD;
        }
    }
}
