/*
 * FMI 2.0 co-simulation binary that runs a pythonfmu slave (an ``Fmi2Slave`` subclass).
 *
 * It does what pythonfmu's own export library does - forward every FMI call to the slave's
 * Python methods - and is built from this file by the project's FMU packager
 * (``fmus/packaging.py``): with the system C compiler for linux64, cross-compiled with zig for
 * win64, darwin64 and aarch64-darwin, and by an importing tool from the FMU's ``sources/``
 * (C11, any of gcc, clang, MSVC; no flags needed). Why not pythonfmu's library: an FMU must
 * work in any FMI host, and that library does not record its libpython dependency (a host
 * that is not a Python process cannot load it), parses ``file:/`` URIs wrongly, finalises the
 * interpreter from a static C++ object at process exit, and puts every FMU's resources folder
 * on ``sys.path``. The design, documented in docs/fmus-in-other-tools.md:
 *
 * - No link-time dependency on Python. Every Python C-API function is looked up at run time
 *   (``dlsym``, ``GetProcAddress``), so the library loads in any process, and a missing or unusable Python gives
 *   an FMI log message and a NULL instance, never a loader error or a crash. Only functions of
 *   the C API are used (no macros, no struct layouts), so the binary does not depend on the
 *   Python version it was compiled next to.
 * - Which Python: the one already running in the process (a Python host such as fmpy), else
 *   the libpython named by $BACKHOE_FMU_LIBPYTHON, else the one of the interpreter
 *   $BACKHOE_FMU_PYTHON, else the one recorded at build time in ``resources/fmi2-python.cfg``,
 *   else ``libpython3.X.so.1.0`` (macOS ``libpython3.X.dylib``) from the system search path.
 *   On Windows ``python3XY.dll`` is looked for beside $BACKHOE_FMU_PYTHON (and in the home of
 *   its virtual environment, ``pyvenv.cfg``), then as recorded, then on the DLL search path;
 *   paths are UTF-8 inside this file and wide at the Windows API.
 *   It is loaded with RTLD_GLOBAL so that extension modules (numpy) find its symbols. The
 *   interpreter is started as the executable $BACKHOE_FMU_PYTHON or the recorded one (so a
 *   virtual environment's site-packages are used), without signal handlers, and is never
 *   finalised: nothing runs at process exit, and this library pins itself in the process
 *   (RTLD_NODELETE, GET_MODULE_HANDLE_EX_FLAG_PIN) so that unloading it is harmless.
 * - Code: ``bootstrap.py`` (compiled into this binary) imports the FMU's private package by
 *   file location; nothing is added to ``sys.path``.
 * - Resource URIs ``file:///abs``, ``file:/abs`` and ``file://localhost/abs`` with
 *   percent-encoding (on Windows ``file:///C:/abs`` and ``file://server/share``); when the host passes none or an unusable one, the resources folder is
 *   found from this library's own location (``binaries/<platform>/../../resources``).
 * - Each call holds the GIL (``PyGILState_Ensure``) only while Python runs, so hosts may call
 *   instances from any thread (one call per instance at a time, as FMI requires).
 * - Messages the slave queued with ``Fmi2Slave.log`` are passed to the host's logger after
 *   each call, '%' escaped (the logger's message is a format string). A Python exception makes
 *   the call return fmi2Error with the exception and traceback logged; ``do_step`` returning
 *   False makes ``fmi2DoStep`` return fmi2Discard (the slave did not advance; its state is
 *   unchanged, ``fmi2LastSuccessfulTime`` says where it stands).
 */

#if !defined(_WIN32) && !defined(_GNU_SOURCE)
#define _GNU_SOURCE /* dladdr, RTLD_DEFAULT, RTLD_NODELETE */
#endif
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include "fmi2Functions.h"
#include "bootstrap_py.h" /* static const char BOOTSTRAP_PY[]: bootstrap.py, generated at build */

/* ------------------------------------------------------------------ the platform
 *
 * Everything that differs between Linux, macOS and Windows is in this section: loading a
 * library and looking up its symbols, one lock, paths (UTF-8 everywhere in this file; wide
 * characters only at the Windows API), the environment and this library's own location. */

#define PATH_BUF 4096

/* Any address inside this library, to find the library from (a data object: ISO C has no
 * conversion of a function pointer to ``void *``). */
static const char SELF_ANCHOR = 0;

#ifdef _WIN32
#define WIN32_LEAN_AND_MEAN
#include <windows.h>

typedef HMODULE Library;
#define LIB_SUFFIX ".dll"
#define strncasecmp _strnicmp
#define strdup _strdup

/* UTF-8 -> a malloc'ed wide string (NULL on failure). */
static wchar_t *widen(const char *s)
{
    int n = MultiByteToWideChar(CP_UTF8, 0, s, -1, NULL, 0);
    wchar_t *w = n > 0 ? malloc((size_t)n * sizeof *w) : NULL;
    if (w != NULL && MultiByteToWideChar(CP_UTF8, 0, s, -1, w, n) != n) {
        free(w);
        w = NULL;
    }
    return w;
}

/* A wide string -> UTF-8 in ``out``; 0 on success. */
static int narrow(const wchar_t *w, char *out, size_t n)
{
    return WideCharToMultiByte(CP_UTF8, 0, w, -1, out, (int)n, NULL, NULL) > 0 ? 0 : -1;
}

static void last_error(char *err, size_t n, const char *what)
{
    char text[512] = "";
    FormatMessageA(FORMAT_MESSAGE_FROM_SYSTEM | FORMAT_MESSAGE_IGNORE_INSERTS, NULL,
                   GetLastError(), 0, text, sizeof text, NULL);
    size_t k = strlen(text);
    while (k > 0 && (text[k - 1] == '\n' || text[k - 1] == '\r' || text[k - 1] == ' '))
        text[--k] = '\0';
    snprintf(err, n, "%s: %s", what, text);
}

static Library lib_open(const char *path, char *err, size_t n)
{
    wchar_t *w = widen(path);
    Library h = NULL;
    if (w != NULL) {
        /* an absolute path: its own folder is searched for the DLLs it needs */
        int absolute = (path[0] && path[1] == ':') || path[0] == '\\' || path[0] == '/';
        h = absolute ? LoadLibraryExW(w, NULL, LOAD_WITH_ALTERED_SEARCH_PATH) : LoadLibraryW(w);
    }
    if (h == NULL)
        last_error(err, n, path);
    free(w);
    return h;
}

static void *lib_symbol(Library h, const char *name)
{
    return (void *)GetProcAddress(h, name);
}

/* The python3XY.dll already in the process (a Python host), trying ``version`` first. */
/* ``python3XY.dll`` for the version "3.XY" (empty when no version is known). */
static void dll_name(const char *version, char *out, size_t n)
{
    int major = 0, minor = 0;
    out[0] = '\0';
    if (version && sscanf(version, "%d.%d", &major, &minor) == 2)
        snprintf(out, n, "python%d%d.dll", major, minor);
}

static Library lib_python_of_process(const char *version)
{
    char name[32];
    dll_name(version, name, sizeof name);
    if (name[0] != '\0') {
        Library h = GetModuleHandleA(name);
        if (h != NULL)
            return h;
    }
    for (int m = 10; m < 40; m++) {
        snprintf(name, sizeof name, "python3%d.dll", m);
        Library h = GetModuleHandleA(name);
        if (h != NULL)
            return h;
    }
    return NULL;
}

static SRWLOCK python_lock_ = SRWLOCK_INIT;
static void lock(void) { AcquireSRWLockExclusive(&python_lock_); }
static void unlock(void) { ReleaseSRWLockExclusive(&python_lock_); }

/* The environment variable ``name`` as UTF-8, or NULL when unset or empty. */
static const char *env_utf8(const char *name, char *buf, size_t n)
{
    wchar_t wname[64];
    if (MultiByteToWideChar(CP_UTF8, 0, name, -1, wname, 64) <= 0)
        return NULL;
    const wchar_t *v = _wgetenv(wname);
    if (v == NULL || v[0] == L'\0' || narrow(v, buf, n) != 0)
        return NULL;
    return buf;
}

static FILE *open_utf8(const char *path)
{
    wchar_t *w = widen(path);
    FILE *f = w ? _wfopen(w, L"r") : NULL;
    free(w);
    return f;
}

/* The full path of this library, UTF-8; 0 on success. Also pins it in the process: it is
 * never unloaded, since the interpreter it started outlives it. */
static int own_path(char *out, size_t n, int pin)
{
    HMODULE self = NULL;
    DWORD flags = GET_MODULE_HANDLE_EX_FLAG_FROM_ADDRESS
                  | (pin ? GET_MODULE_HANDLE_EX_FLAG_PIN : GET_MODULE_HANDLE_EX_FLAG_UNCHANGED_REFCOUNT);
    if (!GetModuleHandleExW(flags, (LPCWSTR)(const void *)&SELF_ANCHOR, &self))
        return -1;
    wchar_t w[PATH_BUF];
    DWORD k = GetModuleFileNameW(self, w, PATH_BUF);
    if (k == 0 || k >= PATH_BUF)
        return -1;
    return narrow(w, out, n);
}

static int readable(const char *path)
{
    wchar_t *w = widen(path);
    int ok = w != NULL && GetFileAttributesW(w) != INVALID_FILE_ATTRIBUTES;
    free(w);
    return ok;
}

static int is_separator(char c) { return c == '/' || c == '\\'; }

#else /* POSIX: Linux, macOS */
#include <dlfcn.h>
#include <limits.h>
#include <pthread.h>
#include <strings.h>
#include <unistd.h>

typedef void *Library;
#ifdef __APPLE__
#define LIB_SUFFIX ".dylib"
#else
#define LIB_SUFFIX ".so.1.0"
#endif

static Library lib_open(const char *path, char *err, size_t n)
{
    /* RTLD_GLOBAL: extension modules (numpy) find the interpreter's symbols */
    Library h = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (h == NULL)
        snprintf(err, n, "%s", dlerror());
    return h;
}

static void *lib_symbol(Library h, const char *name) { return dlsym(h, name); }

static Library lib_python_of_process(const char *version)
{
    (void)version;
    return dlsym(RTLD_DEFAULT, "Py_IsInitialized") != NULL ? RTLD_DEFAULT : NULL;
}

static pthread_mutex_t python_lock_ = PTHREAD_MUTEX_INITIALIZER;
static void lock(void) { pthread_mutex_lock(&python_lock_); }
static void unlock(void) { pthread_mutex_unlock(&python_lock_); }

static const char *env_utf8(const char *name, char *buf, size_t n)
{
    const char *v = getenv(name);
    if (v == NULL || v[0] == '\0')
        return NULL;
    snprintf(buf, n, "%s", v);
    return buf;
}

static FILE *open_utf8(const char *path) { return fopen(path, "r"); }

static int own_path(char *out, size_t n, int pin)
{
    Dl_info info;
    char buf[PATH_MAX];
    if (dladdr(&SELF_ANCHOR, &info) == 0 || info.dli_fname == NULL)
        return -1;
    if (pin) /* never unloaded: the interpreter it started outlives it */
        dlopen(info.dli_fname, RTLD_LAZY | RTLD_NOLOAD | RTLD_NODELETE);
    if (realpath(info.dli_fname, buf) == NULL)
        return -1;
    snprintf(out, n, "%s", buf);
    return 0;
}

static int readable(const char *path) { return access(path, R_OK) == 0; }

static int is_separator(char c) { return c == '/'; }
#endif

/* ------------------------------------------------------------------ Python C API by symbol */

typedef struct _object PyObject;
typedef intptr_t Py_ssize_t; /* ssize_t, Py_intptr_t: the pointer's width on every platform */
#define PY_FILE_INPUT 257 /* Py_file_input */

typedef struct {
    int (*IsInitialized)(void);
    void (*InitializeEx)(int);
    void (*SetProgramName)(const wchar_t *);
    wchar_t *(*DecodeLocale)(const char *, size_t *);
    void *(*EvalSaveThread)(void);
    int (*GILStateEnsure)(void);
    void (*GILStateRelease)(int);
    const char *(*GetVersion)(void);
    void (*IncRef)(PyObject *);
    void (*DecRef)(PyObject *);
    PyObject *(*ImportModule)(const char *);
    PyObject *(*ModuleNew)(const char *);
    PyObject *(*ModuleGetDict)(PyObject *);
    PyObject *(*DictNew)(void);
    PyObject *(*DictGetItemString)(PyObject *, const char *);
    int (*DictSetItemString)(PyObject *, const char *, PyObject *);
    PyObject *(*RunStringFlags)(const char *, int, PyObject *, PyObject *, void *);
    PyObject *(*GetAttrString)(PyObject *, const char *);
    PyObject *(*Str)(PyObject *);
    PyObject *(*Call)(PyObject *, PyObject *, PyObject *);
    PyObject *(*CallNoArgs)(PyObject *);
    PyObject *(*CallOneArg)(PyObject *, PyObject *);
    PyObject *(*Vectorcall)(PyObject *, PyObject *const *, size_t, PyObject *);
    int (*IsTrue)(PyObject *);
    PyObject *(*FloatFromDouble)(double);
    double (*FloatAsDouble)(PyObject *);
    PyObject *(*LongFromLong)(long);
    long (*LongAsLong)(PyObject *);
    void *(*LongAsVoidPtr)(PyObject *);
    PyObject *(*BoolFromLong)(long);
    PyObject *(*UnicodeFromString)(const char *);
    const char *(*UnicodeAsUTF8)(PyObject *);
    PyObject *(*TupleNew)(Py_ssize_t);
    int (*TupleSetItem)(PyObject *, Py_ssize_t, PyObject *);
    Py_ssize_t (*SequenceSize)(PyObject *);
    PyObject *(*SequenceGetItem)(PyObject *, Py_ssize_t);
    int (*SequenceDelSlice)(PyObject *, Py_ssize_t, Py_ssize_t);
    PyObject *(*ErrOccurred)(void);
    void (*ErrFetch)(PyObject **, PyObject **, PyObject **);
    void (*ErrNormalizeException)(PyObject **, PyObject **, PyObject **);
    void (*ErrClear)(void);
    PyObject *None;
} PythonApi;

static PythonApi py;

static const struct { const char *name; size_t offset; } PY_SYMBOLS[] = {
#define SYM(field, name) {name, offsetof(PythonApi, field)}
    SYM(IsInitialized, "Py_IsInitialized"),
    SYM(InitializeEx, "Py_InitializeEx"),
    SYM(SetProgramName, "Py_SetProgramName"),
    SYM(DecodeLocale, "Py_DecodeLocale"),
    SYM(EvalSaveThread, "PyEval_SaveThread"),
    SYM(GILStateEnsure, "PyGILState_Ensure"),
    SYM(GILStateRelease, "PyGILState_Release"),
    SYM(GetVersion, "Py_GetVersion"),
    SYM(IncRef, "Py_IncRef"),
    SYM(DecRef, "Py_DecRef"),
    SYM(ImportModule, "PyImport_ImportModule"),
    SYM(ModuleNew, "PyModule_New"),
    SYM(ModuleGetDict, "PyModule_GetDict"),
    SYM(DictNew, "PyDict_New"),
    SYM(DictGetItemString, "PyDict_GetItemString"),
    SYM(DictSetItemString, "PyDict_SetItemString"),
    SYM(RunStringFlags, "PyRun_StringFlags"),
    SYM(GetAttrString, "PyObject_GetAttrString"),
    SYM(Str, "PyObject_Str"),
    SYM(Call, "PyObject_Call"),
    SYM(CallNoArgs, "PyObject_CallNoArgs"),
    SYM(CallOneArg, "PyObject_CallOneArg"),
    SYM(Vectorcall, "PyObject_Vectorcall"),
    SYM(IsTrue, "PyObject_IsTrue"),
    SYM(FloatFromDouble, "PyFloat_FromDouble"),
    SYM(FloatAsDouble, "PyFloat_AsDouble"),
    SYM(LongFromLong, "PyLong_FromLong"),
    SYM(LongAsLong, "PyLong_AsLong"),
    SYM(LongAsVoidPtr, "PyLong_AsVoidPtr"),
    SYM(BoolFromLong, "PyBool_FromLong"),
    SYM(UnicodeFromString, "PyUnicode_FromString"),
    SYM(UnicodeAsUTF8, "PyUnicode_AsUTF8"),
    SYM(TupleNew, "PyTuple_New"),
    SYM(TupleSetItem, "PyTuple_SetItem"),
    SYM(SequenceSize, "PySequence_Size"),
    SYM(SequenceGetItem, "PySequence_GetItem"),
    SYM(SequenceDelSlice, "PySequence_DelSlice"),
    SYM(ErrOccurred, "PyErr_Occurred"),
    SYM(ErrFetch, "PyErr_Fetch"),
    SYM(ErrNormalizeException, "PyErr_NormalizeException"),
    SYM(ErrClear, "PyErr_Clear"),
    SYM(None, "_Py_NoneStruct"),
#undef SYM
};

#define NSYMBOLS (sizeof PY_SYMBOLS / sizeof PY_SYMBOLS[0])

static int python_ready;     /* symbols resolved and interpreter running */
static PyObject *boot_load;  /* bootstrap.load */
static PyObject *boot_describe; /* bootstrap.describe */

/* Resolve every symbol from ``handle``; on failure name the first missing one. */
static int resolve_symbols(Library handle, char *err, size_t n)
{
    for (size_t i = 0; i < NSYMBOLS; i++) {
        void *p = lib_symbol(handle, PY_SYMBOLS[i].name);
        if (p == NULL) {
            snprintf(err, n, "symbol %s not found", PY_SYMBOLS[i].name);
            return -1;
        }
        *(void **)((char *)&py + PY_SYMBOLS[i].offset) = p;
    }
    return 0;
}

/* ------------------------------------------------------------------ configuration */

typedef struct {
    char package[256], module[512], cls[256], guid[128];
    char libpython[PATH_BUF], executable[PATH_BUF], python_version[32];
} Config;

static void strip(char *s)
{
    size_t n = strlen(s);
    while (n > 0 && (s[n - 1] == '\n' || s[n - 1] == '\r' || s[n - 1] == ' ' || s[n - 1] == '\t'))
        s[--n] = '\0';
}

/* Read ``resources/fmi2-python.cfg`` (key=value lines, '#' comments). */
static int read_config(const char *resources, Config *cfg, char *err, size_t n)
{
    char path[PATH_BUF + 32], line[PATH_BUF + 64];
    memset(cfg, 0, sizeof *cfg);
    snprintf(path, sizeof path, "%s/fmi2-python.cfg", resources);
    FILE *f = open_utf8(path);
    if (f == NULL) {
        snprintf(err, n, "cannot read %s", path);
        return -1;
    }
    static const struct { const char *key; size_t offset, size; } KEYS[] = {
#define KEY(k) {#k, offsetof(Config, k), sizeof(((Config *)0)->k)}
        KEY(package), KEY(module), {"class", offsetof(Config, cls), sizeof(((Config *)0)->cls)},
        KEY(guid), KEY(libpython), KEY(executable), KEY(python_version),
#undef KEY
    };
    while (fgets(line, sizeof line, f) != NULL) {
        strip(line);
        char *eq = strchr(line, '=');
        if (line[0] == '#' || eq == NULL)
            continue;
        *eq = '\0';
        for (size_t i = 0; i < sizeof KEYS / sizeof KEYS[0]; i++) {
            if (strcmp(line, KEYS[i].key) == 0) {
                char *dst = (char *)cfg + KEYS[i].offset;
                snprintf(dst, KEYS[i].size, "%s", eq + 1);
            }
        }
    }
    fclose(f);
    if (!cfg->package[0] || !cfg->module[0] || !cfg->cls[0]) {
        snprintf(err, n, "%s names no package, module and class", path);
        return -1;
    }
    return 0;
}

/* ------------------------------------------------------------------ finding and starting Python */

static void append(char *buf, size_t n, const char *fmt, ...)
{
    size_t len = strlen(buf);
    if (len + 1 >= n)
        return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(buf + len, n - len, fmt, ap);
    va_end(ap);
}

/* Where to look for a libpython, in order; at most MAX_CANDIDATES paths or bare names. */
#define MAX_CANDIDATES 8
typedef struct {
    char path[MAX_CANDIDATES][PATH_BUF];
    int n;
} Candidates;

static void add_candidate(Candidates *c, const char *path)
{
    if (path == NULL || path[0] == '\0' || c->n >= MAX_CANDIDATES)
        return;
    size_t len = strlen(path);
    if (len >= PATH_BUF)
        return;
    for (int i = 0; i < c->n; i++)
        if (strcmp(c->path[i], path) == 0)
            return;
    memcpy(c->path[c->n++], path, len + 1);
}

/* ``path`` without its last ``levels`` components (in place); 0 on success. */
static int strip_components(char *path, int levels)
{
    for (int up = 0; up < levels; up++) {
        char *cut = NULL;
        for (char *q = path; *q; q++)
            if (is_separator(*q))
                cut = q;
        if (cut == NULL)
            return -1;
        *cut = '\0';
    }
    return 0;
}

#ifdef _WIN32
/* The ``home`` key of the virtual environment's ``pyvenv.cfg`` in ``dir``, into ``out``. */
static int venv_home(const char *dir, char *out, size_t n)
{
    char path[PATH_BUF + 16], line[PATH_BUF + 16];
    snprintf(path, sizeof path, "%s\\pyvenv.cfg", dir);
    FILE *f = open_utf8(path);
    if (f == NULL)
        return -1;
    int found = -1;
    while (found != 0 && fgets(line, sizeof line, f) != NULL) {
        strip(line);
        char *eq = strchr(line, '=');
        if (eq == NULL || strncasecmp(line, "home", 4) != 0)
            continue;
        char *v = eq + 1;
        while (*v == ' ' || *v == '\t')
            v++;
        snprintf(out, n, "%s", v);
        found = 0;
    }
    fclose(f);
    return found;
}

/* python3XY.dll beside the interpreter ``exe`` (a python.exe of an installation), or in the
 * ``home`` of the virtual environment whose Scripts\python.exe it is. */
static void candidates_of_exe(Candidates *c, const char *exe, const char *version)
{
    char dir[PATH_BUF], name[32], path[PATH_BUF + 40], home[PATH_BUF];
    dll_name(version, name, sizeof name);
    if (exe == NULL || exe[0] == '\0' || name[0] == '\0')
        return;
    snprintf(dir, sizeof dir, "%s", exe);
    if (strip_components(dir, 1) != 0)
        return;
    snprintf(path, sizeof path, "%s\\%s", dir, name);
    add_candidate(c, path);
    if (venv_home(dir, home, sizeof home) == 0 || (strip_components(dir, 1) == 0
                                                    && venv_home(dir, home, sizeof home) == 0)) {
        snprintf(path, sizeof path, "%s\\%s", home, name);
        add_candidate(c, path);
    }
}

static void candidate_by_name(Candidates *c, const char *version)
{
    char name[32];
    dll_name(version, name, sizeof name);
    add_candidate(c, name);
}
#else
/* The libpython of the interpreter ``exe``: ``<prefix>/lib/libpython3.X.so.1.0`` (macOS:
 * ``libpython3.X.dylib``, also in a framework) beside its real executable
 * ``<prefix>/bin/python3.X``, then the same name for a search of the system library path. */
static void candidates_of_exe(Candidates *c, const char *exe, const char *version)
{
    char real[PATH_MAX], name[64], path[PATH_MAX + 80];
    (void)version;
    if (exe == NULL || exe[0] == '\0' || realpath(exe, real) == NULL)
        return;
    const char *base = strrchr(real, '/');
    base = base ? base + 1 : real;
    if (strncmp(base, "python3.", 8) != 0 || strlen(base) > 40)
        return;
    snprintf(name, sizeof name, "lib%s" LIB_SUFFIX, base);
    if (strip_components(real, 2) == 0) { /* <prefix>/bin/python3.X -> <prefix> */
        snprintf(path, sizeof path, "%s/lib/%s", real, name);
        add_candidate(c, path);
    }
    add_candidate(c, name);
}

static void candidate_by_name(Candidates *c, const char *version)
{
    char name[64];
    if (version && version[0]) {
        snprintf(name, sizeof name, "libpython%.20s" LIB_SUFFIX, version);
        add_candidate(c, name);
    }
}
#endif

/* The executable Python is started as: $BACKHOE_FMU_PYTHON, else the recorded one (so a
 * virtual environment's site-packages are used). On Windows a recorded path that does not
 * exist there (an FMU built on another system) gives way to python.exe beside the DLL. */
static void program_name(const Config *cfg, Library handle, char *out, size_t n)
{
    char buf[PATH_BUF];
    const char *exe = env_utf8("BACKHOE_FMU_PYTHON", buf, sizeof buf);
    snprintf(out, n, "%s", exe ? exe : cfg->executable);
#ifdef _WIN32
    wchar_t w[PATH_BUF];
    if (out[0] != '\0' && readable(out))
        return;
    out[0] = '\0';
    DWORD k = GetModuleFileNameW(handle, w, PATH_BUF);
    if (k > 0 && k < PATH_BUF && narrow(w, buf, sizeof buf) == 0 && strip_components(buf, 1) == 0)
        snprintf(out, n, "%.4000s\\python.exe", buf);
#else
    (void)handle;
#endif
}

static int start_interpreter(const char *exe)
{
    if (exe[0] != '\0') {
        /* kept for the life of the process, as Py_SetProgramName requires */
#ifdef _WIN32
        wchar_t *wexe = widen(exe);
#else
        wchar_t *wexe = py.DecodeLocale(exe, NULL);
#endif
        if (wexe != NULL)
            py.SetProgramName(wexe);
    }
    py.InitializeEx(0); /* 0: the host keeps its own signal handlers */
    if (!py.IsInitialized())
        return -1;
    py.EvalSaveThread(); /* release the GIL; every call takes it with PyGILState_Ensure */
    return 0;
}

/* The Python of the process, or a libpython loaded globally and started; 0 on success. */
static int ensure_python(const Config *cfg, char *err, size_t n)
{
    static Candidates cands; /* under the lock */
    char tried[4096] = "", why[PATH_BUF + 256], own[PATH_BUF], env[PATH_BUF];
    int rc = -1;
    lock();
    if (python_ready) {
        rc = 0;
        goto done;
    }
    own_path(own, sizeof own, 1); /* pin this library: the interpreter outlives any unload */
    const char *loaded = "the Python of this process";
    Library handle = lib_python_of_process(cfg->python_version);
    if (handle == NULL) { /* not a Python host, and no other FMU loaded a libpython */
        cands.n = 0;
        add_candidate(&cands, env_utf8("BACKHOE_FMU_LIBPYTHON", env, sizeof env));
        candidates_of_exe(&cands, env_utf8("BACKHOE_FMU_PYTHON", env, sizeof env),
                          cfg->python_version);
        add_candidate(&cands, cfg->libpython);
#ifdef _WIN32
        candidates_of_exe(&cands, cfg->executable, cfg->python_version);
#endif
        candidate_by_name(&cands, cfg->python_version);
        for (int i = 0; i < cands.n && handle == NULL; i++) {
            handle = lib_open(cands.path[i], why, sizeof why);
            if (handle == NULL)
                append(tried, sizeof tried, "%s%s", tried[0] ? "; " : "", why);
            else
                loaded = cands.path[i];
        }
        if (handle == NULL) {
            snprintf(err, n,
                     "no libpython could be loaded (%s). The FMU needs CPython >= 3.10 built "
                     "as a shared library, with numpy; set BACKHOE_FMU_LIBPYTHON to its "
                     "libpython (libpython3.X.so, libpython3.X.dylib or python3XY.dll) and "
                     "BACKHOE_FMU_PYTHON to its python executable (see the FMU's "
                     "documentation/index.html)",
                     tried[0] ? tried : "no candidate");
            goto done;
        }
    }
    if (resolve_symbols(handle, why, sizeof why) != 0) {
        snprintf(err, n, "%s is not a usable CPython >= 3.10: %s", loaded, why);
        goto done;
    }
    if (!py.IsInitialized()) {
        char exe[PATH_BUF];
        program_name(cfg, handle, exe, sizeof exe);
        if (start_interpreter(exe) != 0) {
            snprintf(err, n, "Python (%s) failed to start", exe);
            goto done;
        }
    }
    python_ready = 1;
    rc = 0;
done:
    unlock();
    return rc;
}

/* Compile bootstrap.py once per process (GIL held); 0 on success. */
static int ensure_bootstrap(void)
{
    if (boot_load != NULL)
        return 0;
    PyObject *mod = py.ModuleNew("_backhoe_fmu_bootstrap");
    if (mod == NULL)
        return -1;
    PyObject *globals = py.ModuleGetDict(mod); /* borrowed */
    PyObject *builtins = py.ImportModule("builtins");
    if (builtins == NULL || py.DictSetItemString(globals, "__builtins__", builtins) != 0) {
        if (builtins)
            py.DecRef(builtins);
        return -1;
    }
    py.DecRef(builtins);
    PyObject *r = py.RunStringFlags(BOOTSTRAP_PY, PY_FILE_INPUT, globals, globals, NULL);
    if (r == NULL)
        return -1;
    py.DecRef(r);
    PyObject *load = py.DictGetItemString(globals, "load");
    PyObject *describe = py.DictGetItemString(globals, "describe");
    if (load == NULL || describe == NULL)
        return -1;
    py.IncRef(load);
    py.IncRef(describe);
    boot_describe = describe;
    boot_load = load;
    /* the module stays alive through the functions' globals */
    py.DecRef(mod);
    return 0;
}

/* ------------------------------------------------------------------ instances */

enum { MODE_INSTANTIATED, MODE_INIT, MODE_STEP, MODE_TERMINATED, MODE_FAILED };

typedef struct {
    PyObject *tuple;
    fmi2ValueReference *vr;
    size_t n;
} VrCache;

enum { M_SETUP, M_ENTER, M_EXIT, M_STEP, M_TERMINATE, M_GET_REAL, M_SET_REAL, M_GET_INTEGER,
       M_SET_INTEGER, M_GET_BOOLEAN, M_SET_BOOLEAN, M_GET_STRING, M_SET_STRING, M_GET_STATE,
       M_SET_STATE, M_COUNT };

static const char *METHODS[M_COUNT] = {
    "setup_experiment", "enter_initialization_mode", "exit_initialization_mode", "do_step",
    "terminate", "get_real", "set_real", "get_integer", "set_integer", "get_boolean",
    "set_boolean", "get_string", "set_string", "_get_fmu_state", "_set_fmu_state",
};

/* Values in the binary. A slave that offers ``_fmi_buffer_layout()`` (the project's
 * ``BackhoeSlave``) keeps every Real variable also in an array of doubles it owns (a ctypes
 * array, indexed by value reference) whose address it gives to the binary. In Step Mode
 * ``fmi2SetReal`` of inputs inside their declared range and ``fmi2GetReal`` then copy from and
 * to that array without entering Python; the slave reads its inputs from the array at the
 * start of ``do_step`` and writes its variables back after it. Everything else - Instantiated
 * and Initialization Mode, a value out of range, NaN or infinite (the slave's checks give
 * their messages and clamps), an unknown reference, a parameter set, a read of an output that
 * depends directly on inputs (computed when read: KIND_FEEDTHROUGH) - takes the Python path
 * as before, the slave first updated from the array (``_fmi_pull``) when inputs were set
 * there. ``BACKHOE_FMU_PYTHON_VALUES=1`` at fmi2Instantiate keeps every call in Python. */
enum { KIND_NONE, KIND_INPUT, KIND_OTHER, KIND_PARAMETER, KIND_FEEDTHROUGH };

typedef struct {
    PyObject *array, *pull;  /* the slave's array (kept alive) and its _fmi_pull */
    double *v;               /* the array's doubles, n of them */
    unsigned char *kind;     /* per value reference: KIND_* */
    double *lo, *hi;         /* an input's range (finite) */
    size_t n;
    size_t *inputs, n_inputs; /* the references of kind KIND_INPUT, ascending */
    int valid;               /* the array holds the slave's values: Step Mode after init */
    int stale;               /* the slave's attributes lag the array (inputs set there, or a
                              * step of ``fast``): pull before Python runs */
    PyObject *fast;          /* the slave's compiled step, see "A step without Python" */
    PyObject *read;          /* its compiled read of the KIND_FEEDTHROUGH outputs, or NULL */
} Values;

typedef struct {
    PyObject *cls, *slave, *log_queue;
    PyObject *method[M_COUNT];
    VrCache get_cache, set_cache;
    PyObject *strings; /* keeps the values of the last fmi2GetString alive */
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    char *name, *resources;
    int logging_on, visible, mode;
    char **categories;
    size_t ncategories;
    double last_successful_time;
    Values values; /* the Real values kept in the binary, see "Values in the binary" */
} Instance;

static void no_logger(fmi2ComponentEnvironment e, fmi2String n, fmi2Status s, fmi2String c,
                      fmi2String m, ...)
{
    (void)e, (void)n, (void)s, (void)c, (void)m;
}

static int category_enabled(const Instance *in, const char *category)
{
    if (in->ncategories == 0)
        return 1;
    for (size_t i = 0; i < in->ncategories; i++)
        if (strcmp(in->categories[i], category) == 0 || strcmp(in->categories[i], "logAll") == 0)
            return 1;
    return 0;
}

/* Pass ``text`` to the host's logger with every '%' doubled (the message is a format). */
static void emit(const Instance *in, fmi2Status status, const char *category, const char *text)
{
    if (status < fmi2Warning && !(in->logging_on && category_enabled(in, category)))
        return;
    size_t extra = 0;
    for (const char *p = text; *p; p++)
        extra += (*p == '%');
    char *msg = malloc(strlen(text) + extra + 1);
    if (msg == NULL)
        return;
    char *q = msg;
    for (const char *p = text; *p; p++) {
        *q++ = *p;
        if (*p == '%')
            *q++ = '%';
    }
    *q = '\0';
    in->logger(in->env, in->name, status, category, msg);
    free(msg);
}

static void logf_(const Instance *in, fmi2Status status, const char *fmt, ...)
{
    char text[8192];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(text, sizeof text, fmt, ap);
    va_end(ap);
    emit(in, status, status >= fmi2Error ? "logStatusError" : "logAll", text);
}

/* Forward the slave's queued messages; returns the highest status among them. GIL held. */
static fmi2Status drain_log(Instance *in)
{
    fmi2Status worst = fmi2OK;
    if (in->log_queue == NULL)
        return worst;
    Py_ssize_t n = py.SequenceSize(in->log_queue);
    if (n <= 0) {
        if (n < 0)
            py.ErrClear();
        return worst;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        PyObject *m = py.SequenceGetItem(in->log_queue, i);
        if (m == NULL) {
            py.ErrClear();
            continue;
        }
        PyObject *st = py.GetAttrString(m, "status");
        PyObject *cat = py.GetAttrString(m, "category");
        PyObject *txt = py.GetAttrString(m, "msg");
        PyObject *txt_s = txt ? py.Str(txt) : NULL;
        PyObject *cat_s = (cat && cat != py.None) ? py.Str(cat) : NULL;
        long status = st ? py.LongAsLong(st) : (long)fmi2OK;
        if (status < fmi2OK || status > fmi2Pending)
            status = fmi2OK;
        const char *text = txt_s ? py.UnicodeAsUTF8(txt_s) : NULL;
        const char *category = cat_s ? py.UnicodeAsUTF8(cat_s) : NULL;
        if (py.ErrOccurred())
            py.ErrClear();
        emit(in, (fmi2Status)status, category ? category : "logAll", text ? text : "(message)");
        if ((fmi2Status)status > worst)
            worst = (fmi2Status)status;
        PyObject *objs[] = {st, cat, txt, txt_s, cat_s, m};
        for (size_t k = 0; k < sizeof objs / sizeof objs[0]; k++)
            if (objs[k])
                py.DecRef(objs[k]);
    }
    if (py.SequenceDelSlice(in->log_queue, 0, n) != 0)
        py.ErrClear();
    return worst;
}

/* Log the pending Python exception as the failure of ``where``; returns ``status``. */
static fmi2Status py_failed(Instance *in, const char *where, fmi2Status status)
{
    PyObject *type = NULL, *value = NULL, *tb = NULL;
    py.ErrFetch(&type, &value, &tb);
    py.ErrNormalizeException(&type, &value, &tb);
    const char *text = "unknown Python error";
    PyObject *desc = NULL;
    if (type != NULL && boot_describe != NULL) {
        PyObject *args[3] = {type, value ? value : py.None, tb ? tb : py.None};
        desc = py.Vectorcall(boot_describe, args, 3, NULL);
        if (desc != NULL)
            text = py.UnicodeAsUTF8(desc);
        if (py.ErrOccurred())
            py.ErrClear();
        if (text == NULL)
            text = "unknown Python error";
    }
    logf_(in, status, "%s: %s", where, text);
    PyObject *objs[] = {type, value, tb, desc};
    for (size_t k = 0; k < 4; k++)
        if (objs[k])
            py.DecRef(objs[k]);
    return status;
}

/* The final status of a call: ``status``, raised to fmi2Warning if the slave warned. */
static fmi2Status finish(Instance *in, fmi2Status status)
{
    fmi2Status logged = drain_log(in);
    if (logged >= fmi2Warning && status < fmi2Warning)
        status = fmi2Warning;
    return status;
}

static void clear_cache(VrCache *c)
{
    if (c->tuple)
        py.DecRef(c->tuple);
    free(c->vr);
    c->tuple = NULL;
    c->vr = NULL;
    c->n = 0;
}

/* A tuple of the value references, reused while the host asks for the same ones. */
static PyObject *vr_tuple(VrCache *c, const fmi2ValueReference vr[], size_t n)
{
    if (c->tuple != NULL && c->n == n && memcmp(c->vr, vr, n * sizeof vr[0]) == 0)
        return c->tuple;
    clear_cache(c);
    PyObject *t = py.TupleNew((Py_ssize_t)n);
    if (t == NULL)
        return NULL;
    for (size_t i = 0; i < n; i++) {
        PyObject *v = py.LongFromLong((long)vr[i]);
        if (v == NULL || py.TupleSetItem(t, (Py_ssize_t)i, v) != 0) {
            py.DecRef(t);
            return NULL;
        }
    }
    c->vr = malloc(n * sizeof vr[0]);
    if (c->vr == NULL) {
        py.DecRef(t);
        return NULL;
    }
    memcpy(c->vr, vr, n * sizeof vr[0]);
    c->n = n;
    c->tuple = t;
    return t;
}

static void release_slave(Instance *in)
{
    clear_cache(&in->get_cache);
    clear_cache(&in->set_cache);
    for (int i = 0; i < M_COUNT; i++) {
        if (in->method[i])
            py.DecRef(in->method[i]);
        in->method[i] = NULL;
    }
    PyObject *objs[] = {in->log_queue, in->slave, in->strings, in->values.array,
                        in->values.pull, in->values.fast, in->values.read};
    for (size_t k = 0; k < 7; k++)
        if (objs[k])
            py.DecRef(objs[k]);
    in->log_queue = in->slave = in->strings = NULL;
    free(in->values.kind);
    free(in->values.inputs);
    free(in->values.lo);
    free(in->values.hi);
    memset(&in->values, 0, sizeof in->values);
}

/* Item ``i`` of the sequence ``seq`` as a double / a long (GIL held); -1 on error. */
static int item_double(PyObject *seq, Py_ssize_t i, double *out)
{
    PyObject *o = py.SequenceGetItem(seq, i);
    if (o == NULL)
        return -1;
    *out = py.FloatAsDouble(o);
    py.DecRef(o);
    return (*out == -1.0 && py.ErrOccurred()) ? -1 : 0;
}

static int item_long(PyObject *seq, Py_ssize_t i, long *out)
{
    PyObject *o = py.SequenceGetItem(seq, i);
    if (o == NULL)
        return -1;
    *out = py.LongAsLong(o);
    py.DecRef(o);
    return (*out == -1 && py.ErrOccurred()) ? -1 : 0;
}

/* Take the slave's value array, if it offers one (GIL held); 0 on success or when it offers
 * none, -1 with the failure logged. */
static int attach_values(Instance *in)
{
    Values *vals = &in->values;
    char off[8];
    if (env_utf8("BACKHOE_FMU_PYTHON_VALUES", off, sizeof off) != NULL && strcmp(off, "1") == 0)
        return 0; /* asked to keep every call in Python (tests, comparisons) */
    PyObject *fn = py.GetAttrString(in->slave, "_fmi_buffer_layout");
    if (fn == NULL) {
        py.ErrClear();
        return 0; /* another pythonfmu slave: every call goes to Python */
    }
    /* (array, address, n, kinds, lows, highs) */
    PyObject *layout = py.CallNoArgs(fn), *f[6] = {NULL};
    py.DecRef(fn);
    if (layout == py.None) { /* no Real variables */
        py.DecRef(layout);
        return 0;
    }
    int ok = layout != NULL && py.SequenceSize(layout) == 6;
    for (Py_ssize_t k = 0; ok && k < 6; k++)
        ok = (f[k] = py.SequenceGetItem(layout, k)) != NULL;
    long n = 0;
    if (ok) {
        n = py.LongAsLong(f[2]);
        vals->v = (double *)py.LongAsVoidPtr(f[1]);
        ok = !py.ErrOccurred() && n > 0 && vals->v != NULL && py.SequenceSize(f[3]) == n
             && py.SequenceSize(f[4]) == n && py.SequenceSize(f[5]) == n;
    }
    if (ok) {
        vals->n = (size_t)n;
        vals->kind = calloc(vals->n, 1);
        vals->lo = calloc(vals->n, sizeof(double));
        vals->hi = calloc(vals->n, sizeof(double));
        ok = vals->kind && vals->lo && vals->hi;
    }
    for (long i = 0; ok && i < n; i++) {
        long k;
        ok = item_long(f[3], i, &k) == 0 && item_double(f[4], i, &vals->lo[i]) == 0
             && item_double(f[5], i, &vals->hi[i]) == 0 && k >= KIND_NONE
             && k <= KIND_FEEDTHROUGH;
        if (ok)
            vals->kind[i] = (unsigned char)k;
        if (ok && k == KIND_INPUT)
            vals->n_inputs++;
    }
    if (ok && vals->n_inputs > 0) {
        ok = (vals->inputs = calloc(vals->n_inputs, sizeof(size_t))) != NULL;
        for (size_t i = 0, j = 0; ok && i < vals->n; i++)
            if (vals->kind[i] == KIND_INPUT)
                vals->inputs[j++] = i;
    }
    if (ok)
        ok = (vals->pull = py.GetAttrString(in->slave, "_fmi_pull")) != NULL;
    if (ok) {
        vals->array = f[0];
        f[0] = NULL; /* kept: the doubles live in it */
    }
    for (int k = 0; k < 6; k++)
        if (f[k])
            py.DecRef(f[k]);
    if (layout)
        py.DecRef(layout);
    if (!ok) {
        if (py.ErrOccurred())
            py_failed(in, "fmi2Instantiate: the slave's value array", fmi2Error);
        else
            logf_(in, fmi2Error, "fmi2Instantiate: the slave's value array is malformed");
        return -1;
    }
    return 0;
}

/* Update the slave from the value array before Python runs (GIL held); 0 on success. */
static int pull_values(Instance *in, const char *where)
{
    if (!in->values.stale)
        return 0;
    PyObject *r = py.CallNoArgs(in->values.pull);
    if (r == NULL) {
        py_failed(in, where, fmi2Error);
        return -1;
    }
    py.DecRef(r);
    in->values.stale = 0;
    return 0;
}

/* A step without Python. After initialisation the binary asks a slave with a value array
 * for ``_fmi_stepper()``: ``None``, or a callable ``step(t, h)`` of the slave's compiled kernel
 * (``BackhoeSlave.compiled_step``) that takes the usual step on the array - the inputs read
 * from it, the step taken, the outputs written to it - and returns 0, or changes nothing and
 * returns 1 for anything else (another step size, a step that fails), when ``do_step`` runs as
 * before with its clamps and messages. The binary calls it only when every input lies inside
 * its declared range (``inputs_in_range``: NaN and infinities are out), the one check of the
 * steppers' inputs; otherwise ``do_step`` runs. The slave's attributes then lag the array
 * until the next pull. A failure to ask is logged as a warning (returns -1) and leaves every
 * step to ``do_step``. GIL held.
 *
 * The same slave may offer ``_fmi_reader()``: ``None``, or a callable ``read()`` of its kernel
 * that writes every output computed when read (KIND_FEEDTHROUGH: it depends directly on
 * inputs) into the array from the inputs there and the state, returning 0. fmi2GetReal of such
 * an output then calls it - with every input in its range; otherwise, or when it returns 1,
 * the read goes to Python (``on_read``) as before. After a compiled read the slave's
 * attributes of those outputs lag the array until the next pull. */
static int inputs_in_range(const Values *v)
{
    for (size_t k = 0; k < v->n_inputs; k++) {
        size_t r = v->inputs[k];
        if (!(v->lo[r] <= v->v[r] && v->v[r] <= v->hi[r]))
            return 0;
    }
    return 1;
}

/* ``slave.<method>()`` into ``*slot`` (NULL for None or no such method); -1 logged. */
static int ask_slave(Instance *in, const char *method, PyObject **slot, const char *what)
{
    if (*slot != NULL)
        py.DecRef(*slot);
    *slot = NULL;
    PyObject *fn = py.GetAttrString(in->slave, method);
    if (fn == NULL) {
        py.ErrClear();
        return 0;
    }
    PyObject *r = py.CallNoArgs(fn);
    py.DecRef(fn);
    if (r == NULL) {
        py_failed(in, what, fmi2Warning);
        return -1;
    }
    if (r == py.None)
        py.DecRef(r);
    else
        *slot = r;
    return 0;
}

static int attach_fast(Instance *in)
{
    Values *v = &in->values;
    if (!v->valid)
        return 0;
    int a = ask_slave(in, "_fmi_stepper", &v->fast, "fmi2ExitInitializationMode: the "
                      "slave's compiled step (every step runs do_step)");
    int b = ask_slave(in, "_fmi_reader", &v->read, "fmi2ExitInitializationMode: the "
                      "slave's compiled read (every read of an output computed when read "
                      "runs in Python)");
    return a != 0 || b != 0 ? -1 : 0;
}

/* The compiled read of the KIND_FEEDTHROUGH outputs into the array: 1 done, 0 not (no
 * reader, an input out of range, or it declined), -1 failed (logged). */
static int read_computed(Instance *in)
{
    Values *v = &in->values;
    if (v->read == NULL || !inputs_in_range(v))
        return 0;
    int gil = py.GILStateEnsure();
    PyObject *r = py.CallNoArgs(v->read);
    long declined = r ? py.LongAsLong(r) : -1;
    if (r)
        py.DecRef(r);
    int out = declined == 0 ? 1 : 0;
    if (out)
        v->stale = 1; /* the attributes of these outputs follow the array at the next pull */
    if (declined == -1 && py.ErrOccurred()) {
        finish(in, py_failed(in, "fmi2GetReal", fmi2Error));
        out = -1;
    }
    py.GILStateRelease(gil);
    return out;
}

/* Create the slave object from the class (GIL held); 0 on success, logged otherwise. */
static int create_slave(Instance *in)
{
    PyObject *kwargs = py.DictNew(), *args = py.TupleNew(0);
    PyObject *name = py.UnicodeFromString(in->name);
    PyObject *res = py.UnicodeFromString(in->resources);
    PyObject *vis = py.BoolFromLong(in->visible);
    int ok = kwargs && args && name && res && vis
             && py.DictSetItemString(kwargs, "instance_name", name) == 0
             && py.DictSetItemString(kwargs, "resources", res) == 0
             && py.DictSetItemString(kwargs, "visible", vis) == 0;
    if (ok)
        in->slave = py.Call(in->cls, args, kwargs);
    PyObject *objs[] = {kwargs, args, name, res, vis};
    for (size_t k = 0; k < 5; k++)
        if (objs[k])
            py.DecRef(objs[k]);
    if (in->slave == NULL) {
        py_failed(in, "fmi2Instantiate: creating the slave", fmi2Error);
        return -1;
    }
    in->log_queue = py.GetAttrString(in->slave, "log_queue");
    if (in->log_queue == NULL)
        py.ErrClear();
    for (int i = 0; i < M_COUNT; i++) {
        in->method[i] = py.GetAttrString(in->slave, METHODS[i]);
        if (in->method[i] == NULL)
            py.ErrClear(); /* optional method: the call reports it when used */
    }
    if (in->method[M_STEP] == NULL) {
        logf_(in, fmi2Error, "fmi2Instantiate: the slave has no do_step method");
        return -1;
    }
    if (attach_values(in) != 0)
        return -1;
    drain_log(in);
    return 0;
}

/* Path from a file URI or a plain path, UTF-8: ``file:///p``, ``file:/p``,
 * ``file://localhost/p`` with %XX escapes; on Windows also ``file:///C:/p`` (-> ``C:/p``),
 * ``file://server/share/p`` (-> ``//server/share/p``) and ``C:\p``. */
static char *uri_to_path(const char *uri)
{
    if (uri == NULL || uri[0] == '\0')
        return NULL;
    const char *p = uri;
    int unc = 0;
    if (strncasecmp(p, "file:", 5) == 0) {
        p += 5;
        if (p[0] == '/' && p[1] == '/') {
            p += 2;
            const char *slash = strchr(p, '/');
            if (slash == NULL)
                return NULL;
            size_t host = (size_t)(slash - p);
            if (host != 0 && !(host == 9 && strncasecmp(p, "localhost", 9) == 0)) {
#ifdef _WIN32
                unc = 1; /* a share: //server/share/... */
                p -= 2;
#else
                return NULL; /* a remote host */
#endif
            } else {
                p = slash;
            }
        }
#ifdef _WIN32
        /* /C:/... -> C:/... */
        if (!unc && p[0] == '/' && ((p[1] >= 'A' && p[1] <= 'Z') || (p[1] >= 'a' && p[1] <= 'z'))
            && (p[2] == ':' || (p[2] == '%' && p[3] == '3' && (p[4] == 'A' || p[4] == 'a'))))
            p++;
#endif
    } else if (strstr(p, "://") != NULL) {
        return NULL; /* another scheme */
    }
#ifdef _WIN32
    int drive = ((p[0] >= 'A' && p[0] <= 'Z') || (p[0] >= 'a' && p[0] <= 'z'))
                && (p[1] == ':' || p[1] == '%');
    if (!unc && !drive && !(is_separator(p[0]) && is_separator(p[1])))
        return NULL;
#else
    (void)unc;
    if (p[0] != '/')
        return NULL;
#endif
    char *out = malloc(strlen(p) + 1), *q = out;
    if (out == NULL)
        return NULL;
    for (; *p; p++) {
        if (*p == '%') {
            char hex[3] = {p[1], p[1] ? p[2] : '\0', '\0'};
            char *end;
            long v = strtol(hex, &end, 16);
            if (end != hex + 2 || v == 0) {
                free(out);
                return NULL;
            }
            *q++ = (char)v;
            p += 2;
        } else {
            *q++ = *p;
        }
    }
    *q = '\0';
    while (q - out > 1 && is_separator(q[-1]) && q[-2] != ':')
        *--q = '\0';
    return out;
}

/* ``<this library>/../../resources``, for hosts that pass no usable resource URI. */
static char *resources_from_library(void)
{
    char buf[PATH_BUF];
    if (own_path(buf, sizeof buf, 0) != 0 || strip_components(buf, 3) != 0)
        return NULL;
    size_t n = strlen(buf) + sizeof "/resources";
    char *out = malloc(n);
    if (out)
        snprintf(out, n, "%s/resources", buf);
    return out;
}

static int readable_config(const char *resources)
{
    char path[PATH_BUF + 32];
    snprintf(path, sizeof path, "%s/fmi2-python.cfg", resources);
    return readable(path);
}

static void free_instance(Instance *in)
{
    if (in == NULL)
        return;
    for (size_t i = 0; i < in->ncategories; i++)
        free(in->categories[i]);
    free(in->categories);
    free(in->name);
    free(in->resources);
    free(in);
}

/* ------------------------------------------------------------------ FMI 2.0: common */

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }

const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String instanceName, fmi2Type fmuType, fmi2String fmuGUID,
                              fmi2String fmuResourceLocation,
                              const fmi2CallbackFunctions *functions, fmi2Boolean visible,
                              fmi2Boolean loggingOn)
{
    Instance *in = calloc(1, sizeof *in);
    if (in == NULL)
        return NULL;
    in->name = strdup(instanceName ? instanceName : "");
    in->logger = (functions && functions->logger) ? functions->logger : no_logger;
    in->env = functions ? functions->componentEnvironment : NULL;
    in->logging_on = loggingOn == fmi2True;
    in->visible = visible == fmi2True;
    in->last_successful_time = 0.0;
    if (in->name == NULL)
        goto fail;
    if (fmuType != fmi2CoSimulation) {
        logf_(in, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation only");
        goto fail;
    }
    char err[8192] = "";
    in->resources = uri_to_path(fmuResourceLocation);
    if (in->resources == NULL || !readable_config(in->resources)) {
        char *own = resources_from_library();
        if (own != NULL && readable_config(own)) {
            if (fmuResourceLocation && fmuResourceLocation[0])
                logf_(in, fmi2Warning,
                      "fmi2Instantiate: resource location '%s' is not usable; using %s",
                      fmuResourceLocation, own);
            free(in->resources);
            in->resources = own;
        } else {
            free(own);
        }
    }
    if (in->resources == NULL) {
        logf_(in, fmi2Error, "fmi2Instantiate: cannot find the FMU's resources from '%s'",
              fmuResourceLocation ? fmuResourceLocation : "(none)");
        goto fail;
    }
    Config cfg;
    if (read_config(in->resources, &cfg, err, sizeof err) != 0) {
        logf_(in, fmi2Error, "fmi2Instantiate: %s", err);
        goto fail;
    }
    if (fmuGUID != NULL && cfg.guid[0] != '\0' && strcmp(fmuGUID, cfg.guid) != 0) {
        logf_(in, fmi2Error, "fmi2Instantiate: GUID %s does not match this FMU's %s", fmuGUID,
              cfg.guid);
        goto fail;
    }
    if (ensure_python(&cfg, err, sizeof err) != 0) {
        logf_(in, fmi2Error, "fmi2Instantiate: %s", err);
        goto fail;
    }
    int gil = py.GILStateEnsure();
    int ok = 0;
    if (ensure_bootstrap() != 0) {
        py_failed(in, "fmi2Instantiate: starting the bootstrap", fmi2Error);
    } else {
        PyObject *a[4] = {py.UnicodeFromString(in->resources), py.UnicodeFromString(cfg.package),
                          py.UnicodeFromString(cfg.module), py.UnicodeFromString(cfg.cls)};
        if (a[0] && a[1] && a[2] && a[3])
            in->cls = py.Vectorcall(boot_load, a, 4, NULL);
        for (int k = 0; k < 4; k++)
            if (a[k])
                py.DecRef(a[k]);
        if (in->cls == NULL)
            py_failed(in, "fmi2Instantiate: loading the FMU's Python code", fmi2Error);
        else
            ok = create_slave(in) == 0;
        if (!ok)
            release_slave(in);
    }
    py.GILStateRelease(gil);
    if (!ok)
        goto fail;
    in->mode = MODE_INSTANTIATED;
    return in;
fail:
    if (in->cls && python_ready) {
        int g = py.GILStateEnsure();
        py.DecRef(in->cls);
        py.GILStateRelease(g);
    }
    free_instance(in);
    return NULL;
}

void fmi2FreeInstance(fmi2Component c)
{
    Instance *in = c;
    if (in == NULL)
        return;
    int gil = py.GILStateEnsure();
    release_slave(in);
    if (in->cls)
        py.DecRef(in->cls);
    py.GILStateRelease(gil);
    free_instance(in);
}

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean loggingOn, size_t nCategories,
                               const fmi2String categories[])
{
    Instance *in = c;
    if (in == NULL)
        return fmi2Error;
    for (size_t i = 0; i < in->ncategories; i++)
        free(in->categories[i]);
    free(in->categories);
    in->categories = NULL;
    in->ncategories = 0;
    in->logging_on = loggingOn == fmi2True;
    if (nCategories > 0 && categories != NULL) {
        in->categories = calloc(nCategories, sizeof(char *));
        if (in->categories == NULL)
            return fmi2Error;
        for (size_t i = 0; i < nCategories; i++)
            if (categories[i])
                in->categories[in->ncategories++] = strdup(categories[i]);
    }
    return fmi2OK;
}

/* Call ``method`` of the slave with ``nargs`` arguments (the callee takes their references);
 * returns the result or NULL with the failure logged. GIL held. */
static PyObject *call_method(Instance *in, int method, const char *where, PyObject **args,
                             size_t nargs)
{
    PyObject *m = in->method[method], *r = NULL;
    int made = 1;
    for (size_t i = 0; i < nargs; i++)
        made &= args[i] != NULL;
    /* the slave updated from the value array first (do_step reads its inputs from it itself);
     * a failed update is logged by pull_values */
    int pulled = !made || method == M_STEP || pull_values(in, where) == 0;
    if (m == NULL)
        logf_(in, fmi2Error, "%s: the slave has no method %s", where, METHODS[method]);
    else if (made && pulled)
        r = py.Vectorcall(m, args, nargs, NULL);
    for (size_t i = 0; i < nargs; i++)
        if (args[i])
            py.DecRef(args[i]);
    if (r == NULL && m != NULL && pulled)
        py_failed(in, where, fmi2Error);
    return r;
}

/* A call that returns nothing of interest. */
static fmi2Status simple_call(Instance *in, int method, const char *where, PyObject **args,
                              size_t nargs)
{
    int gil = py.GILStateEnsure();
    PyObject *r = call_method(in, method, where, args, nargs);
    fmi2Status st = r ? fmi2OK : fmi2Error;
    if (r)
        py.DecRef(r);
    st = finish(in, st);
    py.GILStateRelease(gil);
    return st;
}

static int in_mode(Instance *in, const char *where, int allowed_mask)
{
    if (in == NULL)
        return 0;
    if ((1 << in->mode) & allowed_mask)
        return 1;
    static const char *NAMES[] = {"Instantiated", "Initialization Mode", "Step Mode",
                                  "Terminated", "an error state"};
    logf_(in, fmi2Error, "%s is not allowed in %s", where, NAMES[in->mode]);
    return 0;
}

#define ALLOW(m) (1 << (m))

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean toleranceDefined,
                               fmi2Real tolerance, fmi2Real startTime,
                               fmi2Boolean stopTimeDefined, fmi2Real stopTime)
{
    Instance *in = c;
    if (!in_mode(in, "fmi2SetupExperiment", ALLOW(MODE_INSTANTIATED)))
        return fmi2Error;
    int gil = py.GILStateEnsure();
    PyObject *a[3] = {py.FloatFromDouble(startTime), NULL, NULL};
    a[1] = stopTimeDefined ? py.FloatFromDouble(stopTime) : (py.IncRef(py.None), py.None);
    a[2] = toleranceDefined ? py.FloatFromDouble(tolerance) : (py.IncRef(py.None), py.None);
    py.GILStateRelease(gil);
    in->last_successful_time = startTime;
    return simple_call(in, M_SETUP, "fmi2SetupExperiment", a, 3);
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    Instance *in = c;
    if (!in_mode(in, "fmi2EnterInitializationMode", ALLOW(MODE_INSTANTIATED)))
        return fmi2Error;
    in->values.valid = 0;
    fmi2Status st = simple_call(in, M_ENTER, "fmi2EnterInitializationMode", NULL, 0);
    in->mode = st <= fmi2Warning ? MODE_INIT : MODE_FAILED;
    return st;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Instance *in = c;
    if (!in_mode(in, "fmi2ExitInitializationMode", ALLOW(MODE_INIT)))
        return fmi2Error;
    fmi2Status st = simple_call(in, M_EXIT, "fmi2ExitInitializationMode", NULL, 0);
    in->mode = st <= fmi2Warning ? MODE_STEP : MODE_FAILED;
    /* the slave wrote every value into the array at the end of its initialisation */
    in->values.valid = in->values.array != NULL && in->mode == MODE_STEP;
    in->values.stale = 0;
    if (in->values.valid) {
        int gil = py.GILStateEnsure();
        if (attach_fast(in) != 0 && st < fmi2Warning)
            st = fmi2Warning;
        st = finish(in, st);
        py.GILStateRelease(gil);
    }
    return st;
}

/* fmi2Terminate returns fmi2OK unless terminating itself fails: the slave's summary of the
 * run's earlier warnings (clamped inputs) is logged with its own status, but each of those
 * warnings was returned by the call it happened in, and hosts such as the FMU container
 * count any status but fmi2OK at termination as a failure to terminate. */
fmi2Status fmi2Terminate(fmi2Component c)
{
    Instance *in = c;
    if (!in_mode(in, "fmi2Terminate", ALLOW(MODE_STEP) | ALLOW(MODE_INIT) | ALLOW(MODE_FAILED)))
        return fmi2Error;
    fmi2Status st = simple_call(in, M_TERMINATE, "fmi2Terminate", NULL, 0);
    in->mode = MODE_TERMINATED;
    in->values.valid = 0;
    return st == fmi2Warning ? fmi2OK : st;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Instance *in = c;
    if (in == NULL)
        return fmi2Error;
    int gil = py.GILStateEnsure();
    release_slave(in);
    int ok = create_slave(in) == 0;
    fmi2Status st = finish(in, ok ? fmi2OK : fmi2Error);
    py.GILStateRelease(gil);
    in->mode = ok ? MODE_INSTANTIATED : MODE_FAILED;
    in->last_successful_time = 0.0;
    return st;
}

/* ------------------------------------------------------------------ FMI 2.0: values */

#define ANY_MODE (ALLOW(MODE_INSTANTIATED) | ALLOW(MODE_INIT) | ALLOW(MODE_STEP) \
                  | ALLOW(MODE_TERMINATED) | ALLOW(MODE_FAILED))

/* Read the slave's result sequence into ``out`` through ``convert``; GIL held. */
static fmi2Status get_values(Instance *in, int method, const char *where,
                             const fmi2ValueReference vr[], size_t nvr,
                             int (*convert)(Instance *, PyObject *, size_t, void *), void *out)
{
    if (!in_mode(in, where, ANY_MODE))
        return fmi2Error;
    if (nvr == 0)
        return fmi2OK;
    if (vr == NULL || out == NULL) {
        logf_(in, fmi2Error, "%s: NULL value reference or value array", where);
        return fmi2Error;
    }
    int gil = py.GILStateEnsure();
    fmi2Status st = fmi2Error;
    PyObject *vrs = vr_tuple(&in->get_cache, vr, nvr), *r = NULL;
    if (vrs != NULL) {
        py.IncRef(vrs); /* call_method takes a reference */
        PyObject *a[1] = {vrs};
        r = call_method(in, method, where, a, 1);
    } else {
        py_failed(in, where, fmi2Error);
    }
    if (r != NULL) {
        Py_ssize_t n = py.SequenceSize(r);
        if (n != (Py_ssize_t)nvr) {
            if (n < 0)
                py.ErrClear();
            logf_(in, fmi2Error, "%s: the slave returned %zd values for %zu references", where,
                  n, nvr);
        } else {
            st = fmi2OK;
            for (size_t i = 0; i < nvr && st == fmi2OK; i++) {
                PyObject *item = py.SequenceGetItem(r, (Py_ssize_t)i);
                if (item == NULL || convert(in, item, i, out) != 0)
                    st = py_failed(in, where, fmi2Error);
                if (item)
                    py.DecRef(item);
            }
        }
        py.DecRef(r);
    }
    st = finish(in, st);
    py.GILStateRelease(gil);
    return st;
}

static int conv_real(Instance *in, PyObject *o, size_t i, void *out)
{
    (void)in;
    double v = py.FloatAsDouble(o);
    if (v == -1.0 && py.ErrOccurred())
        return -1;
    ((fmi2Real *)out)[i] = v;
    return 0;
}

static int conv_integer(Instance *in, PyObject *o, size_t i, void *out)
{
    (void)in;
    long v = py.LongAsLong(o);
    if (v == -1 && py.ErrOccurred())
        return -1;
    ((fmi2Integer *)out)[i] = (fmi2Integer)v;
    return 0;
}

static int conv_boolean(Instance *in, PyObject *o, size_t i, void *out)
{
    (void)in;
    int v = py.IsTrue(o);
    if (v < 0)
        return -1;
    ((fmi2Boolean *)out)[i] = v ? fmi2True : fmi2False;
    return 0;
}

static int conv_string(Instance *in, PyObject *o, size_t i, void *out)
{
    PyObject *s = py.Str(o);
    if (s == NULL)
        return -1;
    const char *u = py.UnicodeAsUTF8(s);
    if (u == NULL) {
        py.DecRef(s);
        return -1;
    }
    /* the strings stay valid until the next fmi2GetString (a tuple owns them) */
    py.TupleSetItem(in->strings, (Py_ssize_t)i, s);
    ((fmi2String *)out)[i] = u;
    return 0;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[])
{
    Instance *in = c;
    const Values *v = in ? &in->values : NULL;
    if (v && v->valid && in->mode == MODE_STEP && vr && value) {
        size_t i = 0;
        int computed = 0; /* an output computed when read is among them */
        for (; i < nvr && vr[i] < v->n && v->kind[vr[i]] != KIND_NONE; i++)
            computed |= v->kind[vr[i]] == KIND_FEEDTHROUGH;
        int fresh = i == nvr && computed ? read_computed(in) : 1;
        if (fresh < 0)
            return fmi2Error;
        if (i == nvr && fresh) {
            for (i = 0; i < nvr; i++)
                value[i] = v->v[vr[i]];
            return fmi2OK; /* no Python */
        }
    }
    return get_values(c, M_GET_REAL, "fmi2GetReal", vr, nvr, conv_real, value);
}

fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Integer value[])
{
    return get_values(c, M_GET_INTEGER, "fmi2GetInteger", vr, nvr, conv_integer, value);
}

fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          fmi2Boolean value[])
{
    return get_values(c, M_GET_BOOLEAN, "fmi2GetBoolean", vr, nvr, conv_boolean, value);
}

fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         fmi2String value[])
{
    Instance *in = c;
    if (in == NULL)
        return fmi2Error;
    if (nvr > 0 && in->slave != NULL) {
        int gil = py.GILStateEnsure();
        if (in->strings)
            py.DecRef(in->strings);
        in->strings = py.TupleNew((Py_ssize_t)nvr);
        py.GILStateRelease(gil);
        if (in->strings == NULL)
            return fmi2Error;
    }
    return get_values(c, M_GET_STRING, "fmi2GetString", vr, nvr, conv_string, value);
}

typedef PyObject *(*MakeValue)(const void *values, size_t i);

static PyObject *mk_real(const void *v, size_t i) { return py.FloatFromDouble(((const fmi2Real *)v)[i]); }
static PyObject *mk_integer(const void *v, size_t i) { return py.LongFromLong(((const fmi2Integer *)v)[i]); }
static PyObject *mk_boolean(const void *v, size_t i) { return py.BoolFromLong(((const fmi2Boolean *)v)[i] != fmi2False); }
static PyObject *mk_string(const void *v, size_t i)
{
    const char *s = ((const fmi2String *)v)[i];
    return py.UnicodeFromString(s ? s : "");
}

static fmi2Status set_values(Instance *in, int method, const char *where,
                             const fmi2ValueReference vr[], size_t nvr, const void *values,
                             MakeValue make)
{
    if (!in_mode(in, where, ALLOW(MODE_INSTANTIATED) | ALLOW(MODE_INIT) | ALLOW(MODE_STEP)))
        return fmi2Error;
    if (nvr == 0)
        return fmi2OK;
    if (vr == NULL || values == NULL) {
        logf_(in, fmi2Error, "%s: NULL value reference or value array", where);
        return fmi2Error;
    }
    int gil = py.GILStateEnsure();
    fmi2Status st = fmi2Error;
    PyObject *vrs = vr_tuple(&in->set_cache, vr, nvr);
    PyObject *vals = py.TupleNew((Py_ssize_t)nvr);
    int made = vrs != NULL && vals != NULL;
    for (size_t i = 0; made && i < nvr; i++) {
        PyObject *v = make(values, i);
        made = v != NULL && py.TupleSetItem(vals, (Py_ssize_t)i, v) == 0;
    }
    if (made) {
        py.IncRef(vrs);
        PyObject *a[2] = {vrs, vals};
        vals = NULL; /* call_method takes it */
        PyObject *r = call_method(in, method, where, a, 2);
        if (r) {
            st = fmi2OK;
            py.DecRef(r);
        }
    } else {
        py_failed(in, where, fmi2Error);
    }
    if (vals)
        py.DecRef(vals);
    st = finish(in, st);
    py.GILStateRelease(gil);
    return st;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[])
{
    Instance *in = c;
    Values *v = in ? &in->values : NULL;
    if (v == NULL || v->array == NULL || vr == NULL || value == NULL)
        return set_values(c, M_SET_REAL, "fmi2SetReal", vr, nvr, value, mk_real);
    size_t i = 0;
    if (v->valid && in->mode == MODE_STEP) {
        /* inputs inside their range (NaN fails the test): into the array, no Python */
        for (; i < nvr; i++) {
            fmi2ValueReference r = vr[i];
            if (r >= v->n || v->kind[r] != KIND_INPUT || !(v->lo[r] <= value[i]
                                                           && value[i] <= v->hi[r]))
                break;
        }
        if (i == nvr) {
            for (i = 0; i < nvr; i++)
                v->v[vr[i]] = value[i];
            v->stale = 1;
            return fmi2OK;
        }
    }
    fmi2Status st = set_values(c, M_SET_REAL, "fmi2SetReal", vr, nvr, value, mk_real);
    if (st <= fmi2Warning && v->valid) { /* the slave took them: the array follows */
        for (i = 0; i < nvr; i++)
            if (vr[i] < v->n && v->kind[vr[i]] != KIND_NONE)
                v->v[vr[i]] = value[i];
    }
    return st;
}

fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Integer value[])
{
    return set_values(c, M_SET_INTEGER, "fmi2SetInteger", vr, nvr, value, mk_integer);
}

fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                          const fmi2Boolean value[])
{
    return set_values(c, M_SET_BOOLEAN, "fmi2SetBoolean", vr, nvr, value, mk_boolean);
}

fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                         const fmi2String value[])
{
    return set_values(c, M_SET_STRING, "fmi2SetString", vr, nvr, value, mk_string);
}

/* ------------------------------------------------------------------ FMI 2.0: FMU state */

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    Instance *in = c;
    if (!in_mode(in, "fmi2GetFMUstate", ANY_MODE))
        return fmi2Error;
    if (FMUstate == NULL)
        return fmi2Error;
    int gil = py.GILStateEnsure();
    PyObject *s = call_method(in, M_GET_STATE, "fmi2GetFMUstate", NULL, 0);
    fmi2Status st = fmi2Error;
    if (s != NULL) {
        if (*FMUstate != NULL)
            py.DecRef((PyObject *)*FMUstate); /* FMI: a given state is overwritten */
        *FMUstate = s;
        st = fmi2OK;
    }
    st = finish(in, st);
    py.GILStateRelease(gil);
    return st;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate FMUstate)
{
    Instance *in = c;
    if (!in_mode(in, "fmi2SetFMUstate", ANY_MODE))
        return fmi2Error;
    if (FMUstate == NULL) {
        logf_(in, fmi2Error, "fmi2SetFMUstate: NULL state");
        return fmi2Error;
    }
    int gil = py.GILStateEnsure();
    py.IncRef((PyObject *)FMUstate);
    PyObject *a[1] = {(PyObject *)FMUstate};
    PyObject *r = call_method(in, M_SET_STATE, "fmi2SetFMUstate", a, 1);
    fmi2Status st = r ? fmi2OK : fmi2Error; /* the slave wrote the restored values into the array */
    if (r)
        py.DecRef(r);
    st = finish(in, st);
    py.GILStateRelease(gil);
    if (st <= fmi2Warning && in->mode == MODE_FAILED)
        in->mode = MODE_STEP; /* FMI: restoring a state recovers from fmi2Error */
    return st;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *FMUstate)
{
    (void)c;
    if (FMUstate == NULL || *FMUstate == NULL)
        return fmi2OK;
    int gil = py.GILStateEnsure();
    py.DecRef((PyObject *)*FMUstate);
    py.GILStateRelease(gil);
    *FMUstate = NULL;
    return fmi2OK;
}

static fmi2Status unsupported(fmi2Component c, const char *what)
{
    Instance *in = c;
    if (in != NULL)
        logf_(in, fmi2Error, "%s is not supported by this FMU (see its capability flags)",
              what);
    return fmi2Error;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    (void)s, (void)size;
    return unsupported(c, "fmi2SerializedFMUstateSize");
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{
    (void)s, (void)b, (void)n;
    return unsupported(c, "fmi2SerializeFMUstate");
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n,
                                   fmi2FMUstate *s)
{
    (void)b, (void)n, (void)s;
    return unsupported(c, "fmi2DeSerializeFMUstate");
}

fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[],
                                        size_t nu, const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[])
{
    (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz;
    return unsupported(c, "fmi2GetDirectionalDerivative");
}

/* ------------------------------------------------------------------ FMI 2.0: co-simulation */

fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2SetRealInputDerivatives");
}

fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                        size_t nvr, const fmi2Integer order[],
                                        fmi2Real value[])
{
    (void)vr, (void)nvr, (void)order, (void)value;
    return unsupported(c, "fmi2GetRealOutputDerivatives");
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize,
                      fmi2Boolean noSetFMUStatePriorToCurrentPoint)
{
    (void)noSetFMUStatePriorToCurrentPoint;
    Instance *in = c;
    if (!in_mode(in, "fmi2DoStep", ALLOW(MODE_STEP)))
        return fmi2Error;
    int gil = py.GILStateEnsure();
    if (in->values.fast != NULL && in->values.valid && inputs_in_range(&in->values)) {
        PyObject *f[2] = {py.FloatFromDouble(currentCommunicationPoint),
                          py.FloatFromDouble(communicationStepSize)};
        PyObject *done = f[0] && f[1] ? py.Vectorcall(in->values.fast, f, 2, NULL) : NULL;
        for (int k = 0; k < 2; k++)
            if (f[k])
                py.DecRef(f[k]);
        long declined = done ? py.LongAsLong(done) : -1;
        if (done)
            py.DecRef(done);
        if (declined == -1 && py.ErrOccurred()) {
            fmi2Status failed = finish(in, py_failed(in, "fmi2DoStep", fmi2Error));
            py.GILStateRelease(gil);
            return failed;
        }
        if (declined == 0) { /* taken: the attributes follow the array at the next pull */
            in->values.stale = 1;
            in->last_successful_time = currentCommunicationPoint + communicationStepSize;
            fmi2Status st = finish(in, fmi2OK);
            py.GILStateRelease(gil);
            return st;
        }
    }
    PyObject *a[2] = {py.FloatFromDouble(currentCommunicationPoint),
                      py.FloatFromDouble(communicationStepSize)};
    PyObject *r = call_method(in, M_STEP, "fmi2DoStep", a, 2);
    fmi2Status st = fmi2Error;
    /* do_step read the inputs from the array and wrote its values back, whatever the outcome */
    in->values.stale = 0;
    if (r != NULL) {
        int ok = py.IsTrue(r);
        py.DecRef(r);
        if (ok < 0)
            st = py_failed(in, "fmi2DoStep", fmi2Error);
        else if (ok) {
            st = fmi2OK;
            in->last_successful_time = currentCommunicationPoint + communicationStepSize;
        } else {
            st = fmi2Discard; /* the slave rejected the step and kept its state */
            in->last_successful_time = currentCommunicationPoint;
        }
    }
    st = finish(in, st);
    py.GILStateRelease(gil);
    return st;
}

fmi2Status fmi2CancelStep(fmi2Component c) { return unsupported(c, "fmi2CancelStep"); }

fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status *value)
{
    if (c == NULL || value == NULL)
        return fmi2Error;
    if (s == fmi2DoStepStatus) {
        *value = fmi2OK; /* steps are never asynchronous */
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetStatus for this status kind");
}

fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real *value)
{
    Instance *in = c;
    if (in == NULL || value == NULL)
        return fmi2Error;
    if (s == fmi2LastSuccessfulTime) {
        *value = in->last_successful_time;
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetRealStatus for this status kind");
}

fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetIntegerStatus");
}

fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean *value)
{
    if (c == NULL || value == NULL)
        return fmi2Error;
    if (s == fmi2Terminated) {
        *value = fmi2False; /* the slave never asks to end the simulation */
        return fmi2OK;
    }
    return unsupported(c, "fmi2GetBooleanStatus for this status kind");
}

fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String *value)
{
    (void)s, (void)value;
    return unsupported(c, "fmi2GetStringStatus");
}
