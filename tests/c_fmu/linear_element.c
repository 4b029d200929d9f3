/* LinearElement: a hand-written FMI 2.0 co-simulation FMU of known behaviour, for the tests of
 * the master. One first-order element with direct feedthrough:
 *
 *     x' = a x + b u,      y = c x + d u + offset
 *
 * advanced over a step with u held by the exact zero-order hold (x+ = e^{a h} x + (e^{a h} - 1)
 * b u / a, or x + b u h when a = 0), so the sampled-data solution of any chain or loop of them is
 * known in closed form. Outputs follow FMI 2.0 in Initialization Mode (computed from the values
 * set so far). Test hooks, all off by default (negative time): doStep returns fmi2Error from
 * fail_time on, crashes the process with SIGSEGV from crash_time on, never returns from
 * hang_time on.
 *
 * Value references: 0 u, 1 y, 2 x (outputs), 3 a, 4 b, 5 c, 6 d, 7 x0, 8 offset, 9 fail_time,
 * 10 crash_time, 11 hang_time. The modelDescription and the start values of each build
 * (resources/starts.txt) are written by build_c_fmu.py. */
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fmi2Functions.h"

enum { U, Y, X, A, B, C, D, X0, OFFSET, FAIL_T, CRASH_T, HANG_T, NVR };

typedef struct {
    double r[NVR];
    int initialised;
    const fmi2CallbackFunctions *cb;
    char name[64];
} Element;

static void say(Element *e, fmi2Status s, const char *msg)
{
    if (e->cb && e->cb->logger)
        e->cb->logger(e->cb->componentEnvironment, e->name, s,
                      s >= fmi2Error ? "logStatusError" : "logAll", msg);
}

static void outputs(Element *e) { e->r[Y] = e->r[C] * e->r[X] + e->r[D] * e->r[U] + e->r[OFFSET]; }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String x[])
{
    (void)c, (void)on, (void)n, (void)x;
    return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String res,
                              const fmi2CallbackFunctions *cb, fmi2Boolean visible,
                              fmi2Boolean logging)
{
    (void)guid, (void)visible, (void)logging;
    if (type != fmi2CoSimulation)
        return NULL;
    Element *e = calloc(1, sizeof *e);
    if (e == NULL)
        return NULL;
    e->cb = cb;
    snprintf(e->name, sizeof e->name, "%s", name ? name : "element");
    e->r[C] = 1.0;
    e->r[FAIL_T] = e->r[CRASH_T] = e->r[HANG_T] = -1.0;
    /* the start values of this build (resources/starts.txt: "vr value" lines), so that the
     * values an importer does not set are the modelDescription's */
    if (res != NULL) {
        const char *path = strncmp(res, "file://", 7) == 0 ? res + 7
                           : strncmp(res, "file:", 5) == 0 ? res + 5 : res;
        char file[4096];
        snprintf(file, sizeof file, "%s/starts.txt", path);
        FILE *f = fopen(file, "r");
        unsigned vr;
        double v;
        while (f != NULL && fscanf(f, "%u %lf", &vr, &v) == 2)
            if (vr < NVR)
                e->r[vr] = v;
        if (f != NULL)
            fclose(f);
    }
    return e;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0,
                               fmi2Boolean d, fmi2Real e)
{
    (void)c, (void)a, (void)b, (void)t0, (void)d, (void)e;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Element *e = c;
    e->r[X] = e->r[X0];
    outputs(e);
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Element *e = c;
    e->r[X] = e->r[X0];
    outputs(e);
    e->initialised = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2Error; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    Element *e = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR)
            return fmi2Error;
        v[i] = e->r[vr[i]];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    Element *e = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= NVR || vr[i] == Y || vr[i] == X)
            return fmi2Error;
        e->r[vr[i]] = v[i];
    }
    if (!e->initialised)
        e->r[X] = e->r[X0];
    outputs(e); /* direct feedthrough: y follows u at once */
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean nosave)
{
    (void)nosave;
    Element *e = c;
    if (e->r[CRASH_T] >= 0.0 && t >= e->r[CRASH_T] - 1e-12)
        raise(SIGSEGV);
    if (e->r[HANG_T] >= 0.0 && t >= e->r[HANG_T] - 1e-12)
        for (;;)
            pause();
    if (e->r[FAIL_T] >= 0.0 && t >= e->r[FAIL_T] - 1e-12) {
        char msg[96];
        snprintf(msg, sizeof msg, "failing on purpose at t = %g s", t);
        say(e, fmi2Error, msg);
        return fmi2Error;
    }
    double a = e->r[A], bu = e->r[B] * e->r[U];
    if (a == 0.0) {
        e->r[X] += bu * h;
    } else {
        double ad = exp(a * h);
        e->r[X] = ad * e->r[X] + (ad - 1.0) / a * bu;
    }
    outputs(e);
    return fmi2OK;
}

/* everything else of FMI 2.0 co-simulation: not supported */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { (void)c, (void)vr, (void)n, (void)v; return fmi2Error; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { (void)c, (void)vr, (void)n, (void)v; return fmi2Error; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]) { (void)c, (void)vr, (void)n, (void)v; return fmi2Error; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { (void)c, (void)vr, (void)n, (void)v; return fmi2Error; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { (void)c, (void)vr, (void)n, (void)v; return fmi2Error; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]) { (void)c, (void)vr, (void)n, (void)v; return fmi2Error; }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c, (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c, (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c, (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c, (void)s, (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)c, (void)s, (void)b, (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)c, (void)b, (void)n, (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real d[], fmi2Real e[]) { (void)c, (void)a, (void)na, (void)b, (void)nb, (void)d, (void)e; return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { (void)c, (void)vr, (void)n, (void)o, (void)v; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { (void)c, (void)vr, (void)n, (void)o, (void)v; return fmi2Error; }
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *v) { (void)c, (void)s, (void)v; return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *v) { (void)c, (void)s, (void)v; return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *v) { (void)c, (void)s, (void)v; return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *v) { (void)c, (void)s, (void)v; return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *v) { (void)c, (void)s, (void)v; return fmi2Error; }
