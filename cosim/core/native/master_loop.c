/* The master's fixed-step loop in C: many communication steps in one call from Python.
 *
 * What it runs is exactly cosim/core/master.py's Execution.do_step (see its docstring): per
 * macro step of length h, at each of its `ticks` ticks, the instances that step there, in the
 * coupling order, get their connected inputs (one fmi2SetReal), step (fmi2DoStep) and have
 * their outputs read (one fmi2GetReal), Gauss-Seidel; or, with `jacobi`, all of them get their
 * inputs first, then step, then are read. The times are computed as the Python loop computes
 * them (t0 + n h; t0 + (n ticks + j) h / ticks), so both loops give the same numbers.
 *
 * It knows FMUs only through the three FMI 2.0 functions of each instance (pointers taken from
 * the library fmpy loaded) and the master's transfer buffers: an input's value is copied from
 * the cell it points to (an output buffer of its source instance, or a manipulator's
 * override). Sampling copies cells into caller-owned rows: a step row (`start` cells before
 * the step's ticks, `end` cells after them) and a tick row after every tick. Before each
 * instance's calls, the index of the instance is written to `current` and, when given, to the
 * crash probe's cell (a worker's parent reads it after a crash); with a probe, the number of
 * steps completed in this call is kept in its `pending` cell after each step, so that the
 * parent can recover the rows made before a crash from the rows buffer (a file mapping).
 *
 * A status above fmi2Warning stops the loop before the next call: it returns how many steps
 * were completed and names the instance (`failed`), the function (`function`: 0 set, 1 step,
 * 2 get) and the status. Each instance's worst status and the wall time spent in its calls
 * are accumulated.
 */
#include <stddef.h>
#include <time.h>
#ifdef _WIN32
#include <windows.h>
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

typedef int (*set_real_t)(void *, const unsigned int *, size_t, const double *);
typedef int (*get_real_t)(void *, const unsigned int *, size_t, double *);
typedef int (*do_step_t)(void *, double, double, int);

typedef struct {
    void *component;
    set_real_t set_real;
    get_real_t get_real;
    do_step_t do_step;
    const unsigned int *in_vrs;
    size_t n_in;
    double *in_values;
    const double *const *in_sources; /* n_in cells the inputs are copied from */
    const unsigned int *out_vrs;
    size_t n_out;
    double *out_values;
    double step;                     /* the instance's own step (s) */
    int every;                       /* steps at the ticks j with j % every == 0 */
    int index;                       /* position in the coupling order (for the probe) */
    int worst;                       /* worst status seen */
    double call_time;                /* wall time in its calls (s) */
} instance_t;

typedef struct {
    instance_t *inst;
    int n_inst;
    int ticks;
    int jacobi;
    int timing;
    double t0;
    double h;
    double *probe;                   /* NULL, or the probe's cell of the instance index */
    double *probe_pending;           /* NULL, or the probe's cell of the rows made this call */
    int current;                     /* the instance being called (its position in inst) */
    const double *const *start;      /* step row: cells read before the ticks */
    int n_start;
    const double *const *end;        /* step row: cells read after them */
    int n_end;
    double *rows;                    /* n_steps x (n_start + n_end) */
    const double *const *tick;       /* tick row: cells read after every tick */
    int n_tick;
    double *tick_rows;               /* n_steps x ticks x n_tick */
    double time_cell;                /* the step's start time (a cell rows may sample) */
    double tick_time_cell;           /* the tick's start time */
} plan_t;

static double now(void)
{
#ifdef _WIN32
    LARGE_INTEGER f, c;
    QueryPerformanceFrequency(&f);
    QueryPerformanceCounter(&c);
    return (double)c.QuadPart / (double)f.QuadPart;
#else
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
#endif
}

enum { FN_SET = 0, FN_STEP = 1, FN_GET = 2 };

typedef struct {
    int failed, function, status;
} outcome_t;

static int enter(plan_t *p, int k)
{
    p->current = k;
    if (p->probe)
        *p->probe = (double)p->inst[k].index;
    return 0;
}

static int note(instance_t *s, int status, int function, int k, outcome_t *o)
{
    if (status > s->worst)
        s->worst = status;
    if (status > 1) {                /* above fmi2Warning */
        o->failed = k;
        o->function = function;
        o->status = status;
        return 1;
    }
    return 0;
}

static int put(instance_t *s, int k, outcome_t *o)
{
    size_t i;
    if (s->n_in == 0)
        return 0;
    for (i = 0; i < s->n_in; i++)
        s->in_values[i] = *s->in_sources[i];
    return note(s, s->set_real(s->component, s->in_vrs, s->n_in, s->in_values), FN_SET, k, o);
}

static int step(instance_t *s, double t, double h, int k, outcome_t *o)
{
    return note(s, s->do_step(s->component, t, h, 1), FN_STEP, k, o);
}

static int get(instance_t *s, int k, outcome_t *o)
{
    if (s->n_out == 0)
        return 0;
    return note(s, s->get_real(s->component, s->out_vrs, s->n_out, s->out_values), FN_GET, k, o);
}

/* Phases first..last (FN_SET, FN_STEP, FN_GET) of instance k, timed; 1 when one failed. */
static int call(plan_t *p, int k, int first, int last, double t, double h_all, outcome_t *o)
{
    instance_t *s = &p->inst[k];
    double c0 = 0.0;
    int bad = 0;
    enter(p, k);
    if (p->timing)
        c0 = now();
    for (int phase = first; phase <= last && !bad; phase++)
        bad = phase == FN_SET ? put(s, k, o)
            : phase == FN_STEP ? step(s, t, h_all > 0.0 ? h_all : s->step, k, o)
            : get(s, k, o);
    if (p->timing)
        s->call_time += now() - c0;
    return bad;
}

/* One tick: the instances with j % every == 0, each by its own step (h when single-rate):
 * Gauss-Seidel all three calls of one instance after the other's, Jacobi each call of all
 * instances before the next call. */
static int tick(plan_t *p, int j, double t, double h_all, outcome_t *o)
{
    const int calls = p->jacobi ? 3 : 1;
    for (int c = 0; c < calls; c++)
        for (int k = 0; k < p->n_inst; k++)
            if (j % p->inst[k].every == 0
                && call(p, k, p->jacobi ? c : FN_SET, p->jacobi ? c : FN_GET, t, h_all, o))
                return 1;
    return 0;
}

/* Run up to n_steps macro steps from step number n0; returns the steps completed. */
EXPORT long backhoe_master_run(plan_t *p, long n0, long n_steps, outcome_t *o)
{
    long i;
    int c, j;
    const int width = p->n_start + p->n_end;
    o->failed = -1;
    o->function = -1;
    o->status = 0;
    if (p->probe_pending)
        *p->probe_pending = 0.0;
    for (i = 0; i < n_steps; i++) {
        const long n = n0 + i;
        double *row = p->rows ? p->rows + (size_t)i * (size_t)width : NULL;
        p->time_cell = p->t0 + (double)n * p->h;
        if (row)
            for (c = 0; c < p->n_start; c++)
                row[c] = *p->start[c];
        if (p->ticks == 1) {
            p->tick_time_cell = p->time_cell;
            if (tick(p, 0, p->time_cell, p->h, o))
                return i;
            if (p->tick_rows)
                for (c = 0; c < p->n_tick; c++)
                    p->tick_rows[(size_t)i * (size_t)p->n_tick + c] = *p->tick[c];
        } else {
            const double dt = p->h / (double)p->ticks;
            for (j = 0; j < p->ticks; j++) {
                const double tj = p->t0 + (double)(n * p->ticks + j) * dt;
                p->tick_time_cell = tj;
                if (tick(p, j, tj, 0.0, o))
                    return i;
                if (p->tick_rows) {
                    double *trow = p->tick_rows
                        + ((size_t)i * (size_t)p->ticks + (size_t)j) * (size_t)p->n_tick;
                    for (c = 0; c < p->n_tick; c++)
                        trow[c] = *p->tick[c];
                }
            }
        }
        if (row)
            for (c = 0; c < p->n_end; c++)
                row[p->n_start + c] = *p->end[c];
        if (p->probe_pending)
            *p->probe_pending = (double)(i + 1);
    }
    return n_steps;
}
