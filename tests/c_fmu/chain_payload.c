/* ChainPayloadC: a hand-written FMI 2.0 co-simulation FMU (no pythonfmu) of the progressive
 * load of section 5.1.2 - a heavy chain hanging from the tool point, its lifted length
 * l = clip(tool_y - ground_y, 0, length), force (0, -density g l). Same interface as the
 * project's Payload FMU (parameter "kind", inputs tool_*, outputs f_x, f_y), so the master can
 * swap it in. Built by the tests against fmpy's FMI 2 headers.
 *
 * Fault injection for the reliability tests: a build with resources/fault.txt ("KIND ACTION
 * TIME", ACTION crash, hang or error) accepts every kind (no force but for the chain) and, for
 * instances of that kind, from TIME on segfaults, never returns, or fails the step. */
#include <stdlib.h>
#include <string.h>
#include <math.h>
#include <stdio.h>
#include <signal.h>
#include <unistd.h>
#include "fmi2Functions.h"

enum { VR_KIND = 0, VR_TX = 1, VR_TY = 2, VR_TVX = 3, VR_TVY = 4, VR_FX = 5, VR_FY = 6,
       VR_DENSITY = 7, VR_LENGTH = 8, VR_GROUND = 9, VR_FMX = 10, VR_FMY = 11, NVR = 12 };

typedef struct {
    double r[NVR];
    char kind[32];
    int initialised;
    char fault_kind[32], fault_action[16];
    double fault_time;      /* < 0: no fault configured */
    const fmi2CallbackFunctions *cb;
    char name[64];
} Chain;

static void logmsg(Chain *c, fmi2Status s, const char *msg) {
    if (c->cb && c->cb->logger) c->cb->logger(c->cb->componentEnvironment, c->name, s,
                                              s == fmi2OK ? "logAll" : "logStatusError", msg);
}

static double chain_fy(const Chain *c, double tool_y) {
    if (strcmp(c->kind, "chain") != 0) return 0.0;
    double l = tool_y - c->r[VR_GROUND];
    if (l < 0.0) l = 0.0;
    if (l > c->r[VR_LENGTH]) l = c->r[VR_LENGTH];
    return -c->r[VR_DENSITY] * 9.81 * l;
}

static void compute(Chain *c) {
    c->r[VR_FX] = 0.0;
    c->r[VR_FY] = chain_fy(c, c->r[VR_TY]);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }
fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String x[]) {
    (void)c; (void)on; (void)n; (void)x; return fmi2OK;
}

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String res, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging) {
    (void)guid; (void)visible; (void)logging;
    if (type != fmi2CoSimulation) return NULL;
    Chain *c = (Chain *)calloc(1, sizeof(Chain));
    if (!c) return NULL;
    c->cb = cb;
    strncpy(c->name, name ? name : "chain", sizeof(c->name) - 1);
    strcpy(c->kind, "chain");
    c->fault_time = -1.0;
    if (res != NULL) {
        const char *path = strncmp(res, "file://", 7) == 0 ? res + 7
                           : strncmp(res, "file:", 5) == 0 ? res + 5 : res;
        char file[4096];
        snprintf(file, sizeof file, "%s/fault.txt", path);
        FILE *f = fopen(file, "r");
        if (f != NULL) {
            if (fscanf(f, "%31s %15s %lf", c->fault_kind, c->fault_action, &c->fault_time) != 3)
                c->fault_time = -1.0;
            fclose(f);
        }
    }
    c->r[VR_DENSITY] = 30.0;
    c->r[VR_LENGTH] = 3.5;
    c->r[VR_GROUND] = -1.0;
    compute(c);
    c->r[VR_FMY] = c->r[VR_FY];
    return c;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean a, fmi2Real b, fmi2Real t0,
                               fmi2Boolean d, fmi2Real e) {
    (void)c; (void)a; (void)b; (void)t0; (void)d; (void)e; return fmi2OK;
}
fmi2Status fmi2EnterInitializationMode(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Chain *ch = (Chain *)c;
    if (strcmp(ch->kind, "chain") != 0 && ch->fault_time < 0.0) {
        char msg[128];
        snprintf(msg, sizeof msg, "parameter kind = '%s': this FMU models the chain only",
                 ch->kind);
        logmsg(ch, fmi2Error, msg);
        return fmi2Error;
    }
    compute(ch);
    ch->r[VR_FMX] = 0.0;
    ch->r[VR_FMY] = ch->r[VR_FY];
    ch->initialised = 1;
    return fmi2OK;
}
fmi2Status fmi2Terminate(fmi2Component c) { (void)c; return fmi2OK; }
fmi2Status fmi2Reset(fmi2Component c) { (void)c; return fmi2OK; }

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       fmi2Real v[]) {
    Chain *ch = (Chain *)c;
    compute(ch); /* direct feedthrough: outputs follow the present inputs */
    if (!ch->initialised) { /* Initialization Mode: the mean force is the present force */
        ch->r[VR_FMX] = 0.0;
        ch->r[VR_FMY] = ch->r[VR_FY];
    }
    for (size_t i = 0; i < n; i++) {
        if (vr[i] == VR_KIND || vr[i] >= NVR) return fmi2Error;
        v[i] = ch->r[vr[i]];
    }
    return fmi2OK;
}
fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[]) {
    Chain *ch = (Chain *)c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] < VR_TX || vr[i] == VR_FX || vr[i] == VR_FY || vr[i] >= VR_FMX) return fmi2Error;
        if (!isfinite(v[i])) { logmsg(ch, fmi2Error, "non-finite input"); return fmi2Error; }
        ch->r[vr[i]] = v[i];
    }
    return fmi2OK;
}
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         fmi2String v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_KIND) return fmi2Error;
        v[i] = ((Chain *)c)->kind;
    }
    return fmi2OK;
}
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                         const fmi2String v[]) {
    for (size_t i = 0; i < n; i++) {
        if (vr[i] != VR_KIND) return fmi2Error;
        strncpy(((Chain *)c)->kind, v[i], 31);
    }
    return fmi2OK;
}
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[]) { (void)c; (void)vr; (void)v; return n ? fmi2Error : fmi2OK; }
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s) { (void)c; (void)s; return fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n) { (void)c; (void)s; (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n) { (void)c; (void)s; (void)b; (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s) { (void)c; (void)b; (void)n; (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference a[], size_t na, const fmi2ValueReference b[], size_t nb, const fmi2Real x[], fmi2Real y[]) { (void)c; (void)a; (void)na; (void)b; (void)nb; (void)x; (void)y; return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], const fmi2Real v[]) { (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]) { (void)c; (void)vr; (void)n; (void)o; (void)v; return fmi2Error; }
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean d) {
    (void)d;
    Chain *ch = (Chain *)c;
    if (!(h > 0.0)) { logmsg(ch, fmi2Error, "step size must be > 0"); return fmi2Error; }
    if (ch->fault_time >= 0.0 && t >= ch->fault_time - 1e-12
            && strcmp(ch->kind, ch->fault_kind) == 0) {
        if (strcmp(ch->fault_action, "crash") == 0) raise(SIGSEGV);
        if (strcmp(ch->fault_action, "hang") == 0) for (;;) pause();
        logmsg(ch, fmi2Error, "failing on purpose");
        return fmi2Error;
    }
    /* mean force over the step: trapezoid of the start and the end (tool moving on at its
     * input velocity), the impulse the mechanism receives divided by the step */
    ch->r[VR_FMX] = 0.0;
    ch->r[VR_FMY] = 0.5 * (chain_fy(ch, ch->r[VR_TY])
                           + chain_fy(ch, ch->r[VR_TY] + ch->r[VR_TVY] * h));
    compute(ch);
    return fmi2OK;
}
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v) { (void)c; (void)k; (void)v; return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v) { (void)c; (void)k; (void)v; return fmi2Error; }
