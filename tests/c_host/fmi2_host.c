/*
 * A plain C FMI 2.0 co-simulation host for the tests: a process that knows nothing about
 * Python loads an unpacked FMU's binary with dlopen (RTLD_LOCAL, as FMI importers do), runs it
 * and exits. It is compiled by the tests with the system C compiler against fmpy's FMI 2
 * headers.
 *
 *   fmi2_host DIR MODEL GUID URI_FORM STEPS STEP_SIZE [options]
 *
 * URI_FORM: "triple" (file:///DIR/resources), "single" (file:/DIR/resources), "localhost"
 * (file://localhost/DIR/resources) or "none" (a NULL resource location). Spaces in DIR are
 * percent-encoded. Options (in order of use):
 *   --lazy              dlopen with RTLD_LAZY instead of RTLD_NOW
 *   --string VR=VALUE   set a string (parameter) in Initialization Mode
 *   --real VR=VALUE     set a real in Initialization Mode
 *   --get VR            print the real VR after the last step ("VR VALUE", %.17g); repeatable
 *   --keep              do not dlclose the library at the end
 * Log messages go to stderr. Exit status: 0 when every call returned fmi2OK or fmi2Warning,
 * 2 when the library or a symbol could not be loaded, 3 when fmi2Instantiate returned NULL,
 * 4 when a call failed.
 */
#include <dlfcn.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    (void)env;
    char text[16384];
    va_list ap;
    va_start(ap, message);
    vsnprintf(text, sizeof text, message, ap); /* the message is a format string */
    va_end(ap);
    fprintf(stderr, "[%s] %s (%d, %s): %s\n", name, status >= fmi2Error ? "ERROR" : "log",
            (int)status, category ? category : "-", text);
}

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (p == NULL) {
        fprintf(stderr, "missing symbol %s: %s\n", name, dlerror());
        exit(2);
    }
    return p;
}

#define CHECK(call)                                                              \
    do {                                                                         \
        fmi2Status s_ = (call);                                                  \
        if (s_ > fmi2Warning) {                                                  \
            fprintf(stderr, "%s failed with status %d\n", #call, (int)s_);       \
            return 4;                                                            \
        }                                                                        \
    } while (0)

static char *uri(const char *dir, const char *form)
{
    static char out[8192];
    const char *prefix = strcmp(form, "single") == 0      ? "file:"
                         : strcmp(form, "localhost") == 0 ? "file://localhost"
                                                          : "file://";
    size_t n = (size_t)snprintf(out, sizeof out, "%s", prefix);
    for (const char *p = dir; *p && n + 4 < sizeof out; p++) {
        if (*p == ' ')
            n += (size_t)snprintf(out + n, sizeof out - n, "%%20");
        else
            out[n++] = *p;
    }
    snprintf(out + n, sizeof out - n, "/resources");
    return out;
}

int main(int argc, char **argv)
{
    if (argc < 7) {
        fprintf(stderr, "usage: %s DIR MODEL GUID URI_FORM STEPS STEP_SIZE [options]\n",
                argv[0]);
        return 1;
    }
    const char *dir = argv[1], *model = argv[2], *guid = argv[3], *form = argv[4];
    long steps = atol(argv[5]);
    double h = atof(argv[6]);
    int flags = RTLD_NOW, keep = 0;
    for (int i = 7; i < argc; i++) {
        if (strcmp(argv[i], "--lazy") == 0)
            flags = RTLD_LAZY;
        if (strcmp(argv[i], "--keep") == 0)
            keep = 1;
    }
    char path[8192];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, model);
    void *lib = dlopen(path, flags | RTLD_LOCAL);
    if (lib == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        return 2;
    }
    fmi2InstantiateTYPE *instantiate = sym(lib, "fmi2Instantiate");
    fmi2FreeInstanceTYPE *free_instance = sym(lib, "fmi2FreeInstance");
    fmi2SetupExperimentTYPE *setup = sym(lib, "fmi2SetupExperiment");
    fmi2EnterInitializationModeTYPE *enter = sym(lib, "fmi2EnterInitializationMode");
    fmi2ExitInitializationModeTYPE *exit_init = sym(lib, "fmi2ExitInitializationMode");
    fmi2DoStepTYPE *do_step = sym(lib, "fmi2DoStep");
    fmi2TerminateTYPE *terminate = sym(lib, "fmi2Terminate");
    fmi2SetRealTYPE *set_real = sym(lib, "fmi2SetReal");
    fmi2SetStringTYPE *set_string = sym(lib, "fmi2SetString");
    fmi2GetRealTYPE *get_real = sym(lib, "fmi2GetReal");

    fmi2CallbackFunctions cb = {logger, calloc, free, NULL, NULL};
    const char *location = strcmp(form, "none") == 0 ? NULL : uri(dir, form);
    fmi2Component c = instantiate(model, fmi2CoSimulation, guid, location, &cb, fmi2False,
                                  fmi2False);
    if (c == NULL) {
        fprintf(stderr, "fmi2Instantiate returned NULL\n");
        return 3;
    }
    CHECK(setup(c, fmi2False, 0.0, 0.0, fmi2False, 0.0));
    CHECK(enter(c));
    for (int i = 7; i + 1 < argc; i++) {
        int is_real = strcmp(argv[i], "--real") == 0;
        if (!is_real && strcmp(argv[i], "--string") != 0)
            continue;
        char *eq = strchr(argv[i + 1], '=');
        if (eq == NULL)
            return 1;
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
        if (is_real) {
            fmi2Real v = atof(eq + 1);
            CHECK(set_real(c, &vr, 1, &v));
        } else {
            fmi2String v = eq + 1;
            CHECK(set_string(c, &vr, 1, &v));
        }
    }
    CHECK(exit_init(c));
    for (long k = 0; k < steps; k++)
        CHECK(do_step(c, (double)k * h, h, fmi2True));
    for (int i = 7; i + 1 < argc; i++) {
        if (strcmp(argv[i], "--get") != 0)
            continue;
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(argv[i + 1], NULL, 10);
        fmi2Real v;
        CHECK(get_real(c, &vr, 1, &v));
        printf("%u %.17g\n", vr, v);
    }
    CHECK(terminate(c));
    free_instance(c);
    if (!keep)
        dlclose(lib);
    return 0;
}
