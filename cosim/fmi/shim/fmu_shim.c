/*
 * FMI 2.0 co-simulation shim in front of pythonfmu's binary.
 *
 * pythonfmu 0.7's binary (1) does not link libpython, so a host that is not a Python
 * program cannot load it, and (2) reports every failure of the Python slave either as
 * fmi2Discard (doStep returned False) or as fmi2Fatal (an exception, which also destroys
 * the instance). This library is the FMU's binary: it forwards every FMI call to the
 * pythonfmu binary bundled beside it and
 *
 *  - in a host without an embedded Python, finds one and starts it before pythonfmu's
 *    binary looks (prepare_python gives the order), with its home pinned to the
 *    library actually loaded, and never finalizes it: an FMU freed, unloaded and loaded
 *    again in one process finds its interpreter running (numpy and other extension
 *    modules cannot be imported into a second interpreter of one process);
 *  - imports the slave module itself before pythonfmu's binary does, so that a Python
 *    that cannot run it (a missing package, a version it does not support) gives one
 *    message naming the Python and what failed, and NULL, instead of pythonfmu's
 *    fmi2Fatal;
 *  - returns fmi2Error from any call during which the slave logged an fmi2Error message
 *    (that is how the Python adapters report bad parameters, bad inputs and calls out
 *    of order), and refuses further calls after an fmi2Fatal instead of crashing;
 *  - always passes warnings and errors to the host's logger: pythonfmu's binary drops
 *    every message, errors included, unless debug logging is on, so the inner instance
 *    runs with logging on and this shim applies the host's loggingOn to OK-level
 *    messages only; a message without a category gets its status's (logStatusError...).
 *
 * Configuration is compiled in: SHIM_LIBPYTHON and SHIM_PYTHONHOME (the build interpreter),
 * SHIM_SONAMES (the libpythons to look for, ':'-separated), SHIM_INNER.
 */
#define _GNU_SOURCE
#include <ctype.h>
#include <errno.h>
#include <dlfcn.h>
#include <stdint.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>
#include <wchar.h>

#include "fmi2Functions.h"

/* The oldest versions of the symbols glibc 2.34 moved into libc from libdl and libpthread
 * (linking on a newer glibc binds GLIBC_2.34): the shim then needs no newer glibc than
 * pythonfmu's binary beside it (GLIBC_2.32). */
#if defined(__x86_64__) && defined(__GLIBC__)
__asm__(".symver dlopen,dlopen@GLIBC_2.2.5");
__asm__(".symver dlsym,dlsym@GLIBC_2.2.5");
__asm__(".symver dlclose,dlclose@GLIBC_2.2.5");
__asm__(".symver dlerror,dlerror@GLIBC_2.2.5");
__asm__(".symver dladdr,dladdr@GLIBC_2.2.5");
__asm__(".symver pthread_once,pthread_once@GLIBC_2.2.5");
#endif

typedef struct Wrap {
    fmi2Component inner;
    fmi2CallbackFunctions host;
    fmi2CallbackFunctions mine;
    int error_logged;
    int dead;
    int inner_spent;  /* pythonfmu's binary answered fmi2Fatal: it released its Python objects */
    int host_logging; /* the host's loggingOn: gates messages below fmi2Warning */
    char name[256];   /* the instance name, for the shim's own messages */
    int phase;        /* where in FMI 2.0's state machine: PHASE_* */
    int have_time;    /* next_time is known (after fmi2SetupExperiment or a step) */
    double next_time; /* the communication point the next fmi2DoStep must start at (s) */
    double last_ok;   /* fmi2LastSuccessfulTime (s): NaN before the first step */
    int wants_term;   /* fmi2Terminated: a step failed */
    char module[256]; /* the slave module (resources/slavemodule.txt) */
    char guid[64];    /* the GUID it was instantiated with (an FMU state carries it) */
    struct Fast *fast; /* the fast path, NULL when the slave offers none */
    struct Wrap *next_live;
} Wrap;

/* FMI 2.0's co-simulation states as the calls that move between them see them: after
 * fmi2Instantiate (and fmi2Reset), in initialization mode, stepping (stepComplete and the
 * step's failures), terminated. */
enum { PHASE_INSTANTIATED, PHASE_INITIALIZING, PHASE_STEPPING, PHASE_TERMINATED, PHASES };
static const char *const PHASE_NAMES[PHASES] = {
    "instantiated (fmi2EnterInitializationMode comes first)",
    "in initialization mode (fmi2ExitInitializationMode ends it)",
    "initialized (stepping)", "terminated (fmi2Reset or fmi2FreeInstance, or read its values)"};

/* Every live instance: a freed or foreign pointer is refused, never dereferenced. */
static Wrap *live;
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;

static int is_live(const void *c)
{
    pthread_mutex_lock(&live_lock);
    Wrap *w = live;
    while (w != NULL && (const void *)w != c)
        w = w->next_live;
    pthread_mutex_unlock(&live_lock);
    return w != NULL;
}

/* Unlink c from the live list; 0 if it was not there. */
static int unlink_live(const void *c)
{
    pthread_mutex_lock(&live_lock);
    Wrap **p = &live;
    while (*p != NULL && (const void *)*p != c)
        p = &(*p)->next_live;
    Wrap *w = *p;
    if (w != NULL)
        *p = w->next_live;
    pthread_mutex_unlock(&live_lock);
    return w != NULL;
}

/* pythonfmu's binary releases its interpreter state from a library destructor, which at
 * process exit runs after that state's static destructor has freed it: a use after free
 * that corrupts the heap. So the shim releases the state itself, while it is intact: when
 * the last instance is freed (the library is then closed), or at exit through an atexit
 * handler. The interpreter itself is never finalized by pythonfmu's binary: the host or
 * the shim started it, and it lives as long as the process. */
static void *inner_lib;
static int instances;
static int exit_hook;
static char load_error[8192];
static pthread_mutex_t load_lock = PTHREAD_MUTEX_INITIALIZER;
static pthread_once_t python_once = PTHREAD_ONCE_INIT;

/* The environment variable that names the Python an FMU runs on in a host that is not
 * Python: an executable (python3, a venv's python) or a libpython. */
#define PYTHON_ENV "ROV_FMU_PYTHON"
static int python_ready;      /* a Python interpreter is running in this process */
static char python_used[8448]; /* which one, for messages */
static char python_tried[6144]; /* where the shim looked, when it found none */

/* Every FMI 2.0 co-simulation function, for the X-macro below. */
#define FMI2_FUNCTIONS(X)                                                                  \
    X(fmi2GetTypesPlatform) X(fmi2GetVersion) X(fmi2SetDebugLogging) X(fmi2Instantiate)     \
    X(fmi2FreeInstance) X(fmi2SetupExperiment) X(fmi2EnterInitializationMode)               \
    X(fmi2ExitInitializationMode) X(fmi2Terminate) X(fmi2Reset) X(fmi2GetReal)              \
    X(fmi2GetInteger) X(fmi2GetBoolean) X(fmi2GetString) X(fmi2SetReal) X(fmi2SetInteger)   \
    X(fmi2SetBoolean) X(fmi2SetString) X(fmi2GetFMUstate) X(fmi2SetFMUstate)                \
    X(fmi2FreeFMUstate) X(fmi2SerializedFMUstateSize) X(fmi2SerializeFMUstate)              \
    X(fmi2DeSerializeFMUstate) X(fmi2GetDirectionalDerivative)                              \
    X(fmi2SetRealInputDerivatives) X(fmi2GetRealOutputDerivatives) X(fmi2DoStep)            \
    X(fmi2CancelStep) X(fmi2GetStatus) X(fmi2GetRealStatus) X(fmi2GetIntegerStatus)         \
    X(fmi2GetBooleanStatus) X(fmi2GetStringStatus)

#define INNER(name) static name##TYPE *p_##name;
FMI2_FUNCTIONS(INNER)

static void tried(const char *format, ...)
{
    size_t n = strlen(python_tried);
    if (n + 3 >= sizeof python_tried)
        return;
    if (n > 0) {
        strcpy(python_tried + n, "; ");
        n += 2;
    }
    va_list args;
    va_start(args, format);
    vsnprintf(python_tried + n, sizeof python_tried - n, format, args);
    va_end(args);
}

/* (Not stat(): glibc exports it only since 2.33, newer than pythonfmu's binary needs.) */
static int is_file(const char *path)
{
    FILE *f = fopen(path, "r");
    if (f != NULL)
        fclose(f);
    return f != NULL;
}

/* Whether `home` holds the standard library of Python `xy` ("3.11"). */
static int has_stdlib(const char *home, const char *xy)
{
    char probe[4300];
    snprintf(probe, sizeof probe, "%s/lib/python%s/encodings/__init__.py", home, xy);
    return is_file(probe);
}

/* The path of the loaded library (or program) that holds `symbol`, links resolved. */
static void library_of(void *symbol, char *where, size_t n)
{
    Dl_info info;
    char real[4096];
    if (!dladdr(symbol, &info) || info.dli_fname == NULL)
        snprintf(where, n, "?");
    else
        snprintf(where, n, "%s", realpath(info.dli_fname, real) != NULL ? real : info.dli_fname);
}

/* The version a Py_GetVersion gives, without its build details ("3.11.2"). */
static void version_text(const char *(*version)(void), char *out, size_t n)
{
    snprintf(out, n, "%s", version != NULL ? version() : "?");
    out[strcspn(out, " ")] = '\0';
}

/* The folder above the library whose lib/pythonX.Y holds a standard library. */
static int find_home(const char *lib, const char *xy, char *home, size_t n)
{
    char dir[4096];
    snprintf(dir, sizeof dir, "%s", lib);
    char *slash;
    while ((slash = strrchr(dir, '/')) != NULL) {
        *slash = '\0';
        if (has_stdlib(dir, xy)) {
            snprintf(home, n, "%s", dir[0] != '\0' ? dir : "/");
            return 1;
        }
    }
    return 0;
}

/* Add each folder of the '\n'-separated list to the running Python as a site directory
 * (its .pth files processed), in order. */
static void add_site_dirs(void *py, const char *folders)
{
    int (*run)(const char *) = (int (*)(const char *))dlsym(py, "PyRun_SimpleString");
    static char copy[8192], code[16384];
    snprintf(copy, sizeof copy, "%s", folders);
    size_t j = (size_t)snprintf(code, sizeof code, "import site\nfor d in [");
    for (char *save = NULL, *d = strtok_r(copy, "\n", &save); d != NULL;
         d = strtok_r(NULL, "\n", &save)) {
        if (j + 2 * strlen(d) + 8 >= sizeof code)
            break;
        code[j++] = '\'';
        for (; *d != '\0'; d++) {
            if (*d == '\\' || *d == '\'')
                code[j++] = '\\';
            code[j++] = *d;
        }
        code[j++] = '\'';
        code[j++] = ',';
    }
    snprintf(code + j, sizeof code - j, "]:\n    site.addsitedir(d)\n");
    if (run != NULL)
        run(code);
}

/* Load the libpython `lib` (a path, or a soname for the dynamic loader; NULL: the one
 * the process is linked with), pin its home (`home`, or found above the library) and
 * start it. `why` says where the name came from; `sites` lists folders to add to its
 * path ('\n'-separated, may be NULL). */
static int start_python(const char *lib, const char *home, const char *why, const char *sites)
{
    void *py = lib != NULL ? dlopen(lib, RTLD_NOW | RTLD_GLOBAL) : dlopen(NULL, RTLD_NOW);
    if (py == NULL) {
        tried("%s: %s", why, dlerror()); /* the message names the library */
        return 0;
    }
    int (*is_init)(void) = (int (*)(void))dlsym(py, "Py_IsInitialized");
    void (*init)(int) = (void (*)(int))dlsym(py, "Py_InitializeEx");
    void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(py, "Py_SetPythonHome");
    void *(*save)(void) = (void *(*)(void))dlsym(py, "PyEval_SaveThread");
    const char *(*version)(void) = (const char *(*)(void))dlsym(py, "Py_GetVersion");
    int major = 0, minor = 0;
    if (is_init == NULL || init == NULL || set_home == NULL || save == NULL || version == NULL
        || sscanf(version(), "%d.%d", &major, &minor) != 2 || major != 3) {
        tried("%s (%s): not a CPython 3 library", lib != NULL ? lib : "the host", why);
        dlclose(py);
        return 0;
    }
    char xy[16], found[4096], where[4096];
    snprintf(xy, sizeof xy, "%d.%d", major, minor);
    library_of((void *)is_init, where, sizeof where);
    if (home == NULL || !has_stdlib(home, xy)) {
        if (!find_home(where, xy, found, sizeof found)) {
            tried("%s (%s): Python %s with no standard library (lib/python%s) above it",
                  where, why, xy, xy);
            dlclose(py);
            return 0;
        }
        home = found;
    }
    if (!is_init()) {
        static wchar_t whome[4096];
        mbstowcs(whome, home, sizeof whome / sizeof whome[0] - 1);
        set_home(whome);
        init(0); /* 0: the host keeps its signal handlers */
        if (sites != NULL)
            add_site_dirs(py, sites);
        save(); /* release the GIL: every later call takes it with PyGILState_Ensure */
    }
    char full[32];
    version_text(version, full, sizeof full);
    snprintf(python_used, sizeof python_used, "Python %s from %s (%s, home %s)", full, where,
             why, home);
    python_ready = 1;
    return 1;
}

/* Ask the Python executable `exe` for its libpython, home and site folders. */
static int probe_executable(const char *exe, char *out, size_t n)
{
    static const char code[] =
        "import site, sys, sysconfig as c\n"
        "d, so = c.get_config_var('LIBDIR') or '', c.get_config_var('INSTSONAME') or ''\n"
        "import os\n"
        "print(os.path.join(d, so) if os.path.isfile(os.path.join(d, so)) else so)\n"
        "print(sys.base_prefix)\n"
        "print('\\n'.join(p for p in site.getsitepackages() if os.path.isdir(p)))\n";
    int fd[2];
    if (access(exe, X_OK) != 0 || pipe(fd) != 0)
        return 0;
    pid_t pid = fork();
    if (pid < 0) {
        close(fd[0]);
        close(fd[1]);
        return 0;
    }
    if (pid == 0) {
        dup2(fd[1], STDOUT_FILENO);
        close(fd[0]);
        close(fd[1]);
        execl(exe, exe, "-c", code, (char *)NULL);
        _exit(127);
    }
    close(fd[1]);
    size_t j = 0;
    ssize_t r;
    while (j + 1 < n && (r = read(fd[0], out + j, n - 1 - j)) > 0)
        j += (size_t)r;
    out[j] = '\0';
    close(fd[0]);
    int status = 0;
    while (waitpid(pid, &status, 0) < 0 && errno == EINTR)
        ;
    return WIFEXITED(status) && WEXITSTATUS(status) == 0 && strchr(out, '\n') != NULL;
}

static void start_from_override(const char *value)
{
    char why[4200];
    snprintf(why, sizeof why, "%s=%s", PYTHON_ENV, value);
    const char *base = strrchr(value, '/') != NULL ? strrchr(value, '/') + 1 : value;
    if (strncmp(base, "libpython", 9) == 0) {
        start_python(value, NULL, why, NULL);
        return;
    }
    static char answer[8192];
    if (!probe_executable(value, answer, sizeof answer)) {
        tried("%s: not a Python executable that runs (nor a libpython*.so)", why);
        return;
    }
    char *lib = answer, *home = strchr(lib, '\n');
    *home++ = '\0';
    char *sites = strchr(home, '\n');
    if (sites != NULL)
        *sites++ = '\0';
    start_python(lib, home, why, sites);
}

/* The Python an FMU runs on in a host that is not Python: the one named by ROV_FMU_PYTHON
 * if set (and no other), else the build interpreter, else the libpythons of
 * SHIM_SONAMES through the dynamic loader, the build's version first. */
static void prepare_python(void)
{
    /* A Python host (fmpy, libcosimpy, ecospy...) or an FMU before: the interpreter runs. */
    int (*running)(void) = (int (*)(void))dlsym(RTLD_DEFAULT, "Py_IsInitialized");
    const char *(*version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (running != NULL && running()) {
        char where[4096], full[32];
        library_of((void *)running, where, sizeof where);
        version_text(version, full, sizeof full);
        snprintf(python_used, sizeof python_used, "Python %s from %s (already running in the "
                 "process)", full, where);
        python_ready = 1;
        return;
    }
    /* A host linked with a libpython it has not started: that one, no other beside it. */
    if (running != NULL) {
        start_python(NULL, NULL, "linked into the host", NULL);
        return;
    }
    const char *override = getenv(PYTHON_ENV);
    if (override != NULL && override[0] != '\0') {
        start_from_override(override);
        return;
    }
    if (start_python(SHIM_LIBPYTHON, SHIM_PYTHONHOME, "the build interpreter", NULL))
        return;
    char names[512];
    snprintf(names, sizeof names, "%s", SHIM_SONAMES);
    for (char *save = NULL, *so = strtok_r(names, ":", &save); so != NULL;
         so = strtok_r(NULL, ":", &save))
        if (start_python(so, NULL, "by the dynamic loader", NULL))
            return;
}

static void finalize_inner(void)
{
    void (*finalize)(void) = (void (*)(void))dlsym(inner_lib, "finalizePythonInterpreter");
    if (finalize != NULL)
        finalize();
}

static void at_exit(void)
{
    pthread_mutex_lock(&load_lock);
    if (inner_lib != NULL)
        finalize_inner();
    pthread_mutex_unlock(&load_lock);
}

static void load_inner(void)
{
    Dl_info info;
    char path[4096];
    pthread_once(&python_once, prepare_python);
    if (!python_ready) {
        snprintf(load_error, sizeof load_error,
                 "no Python to run this FMU (it needs CPython with a shared libpython, see "
                 "resources/REQUIREMENTS.txt); looked at: %s. Install one (Debian: apt-get "
                 "install libpython3.11) or set %s to a Python executable or libpython",
                 python_tried, PYTHON_ENV);
        return;
    }
    if (!dladdr((void *)&load_inner, &info) || info.dli_fname == NULL) {
        snprintf(load_error, sizeof load_error, "cannot locate the FMU binary");
        return;
    }
    snprintf(path, sizeof path, "%s", info.dli_fname);
    char *slash = strrchr(path, '/');
    if (slash == NULL) {
        snprintf(load_error, sizeof load_error, "cannot locate the FMU binary");
        return;
    }
    snprintf(slash + 1, sizeof path - (size_t)(slash + 1 - path), "%s", SHIM_INNER);
    inner_lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (inner_lib == NULL) {
        snprintf(load_error, sizeof load_error, "cannot load %s: %s", path, dlerror());
        return;
    }
#define LOAD(name) p_##name = (name##TYPE *)dlsym(inner_lib, #name);
    FMI2_FUNCTIONS(LOAD)
    if (p_fmi2Instantiate == NULL || p_fmi2DoStep == NULL) {
        snprintf(load_error, sizeof load_error, "%s is not an FMI 2.0 library", path);
        dlclose(inner_lib);
        inner_lib = NULL;
        return;
    }
    if (!exit_hook) {
        exit_hook = 1;
        atexit(at_exit);
    }
}

static void release_inner(void)
{
    pthread_mutex_lock(&load_lock);
    if (--instances == 0 && inner_lib != NULL) {
        finalize_inner();
        dlclose(inner_lib);
        inner_lib = NULL;
    }
    pthread_mutex_unlock(&load_lock);
}

/* The text as a format string, '%' doubled: correct for hosts that format the message and
 * readable for hosts (ctypes callbacks) that cannot. */
static void escape_percent(const char *text, char *out, size_t n)
{
    size_t j = 0;
    for (size_t i = 0; text[i] != '\0' && j + 2 < n; i++) {
        if (text[i] == '%')
            out[j++] = '%';
        out[j++] = text[i];
    }
    out[j] = '\0';
}

/* The local path of `file` in the resource folder, or 0 if `resources` is not a local
 * file URI. */
static int resource_path(fmi2String resources, const char *file, char *path, size_t n)
{
    if (resources == NULL || strncmp(resources, "file:", 5) != 0)
        return 0;
    const char *p = resources + 5;
    if (strncmp(p, "//", 2) == 0) { /* file:///path or file://localhost/path */
        p += 2;
        if (strncmp(p, "localhost", 9) == 0)
            p += 9;
        if (*p != '/')
            return 0;
    }
    size_t j = 0;
    for (; *p != '\0' && j + 64 < n; p++) {
        if (p[0] == '%' && isxdigit((unsigned char)p[1]) && isxdigit((unsigned char)p[2])) {
            char hex[3] = {p[1], p[2], '\0'};
            path[j++] = (char)strtol(hex, NULL, 16);
            p += 2;
        } else {
            path[j++] = *p;
        }
    }
    while (j > 0 && path[j - 1] == '/')
        j--;
    snprintf(path + j, n - j, "%s%s", file[0] != '\0' ? "/" : "", file);
    return 1;
}

/* The first line of `file` in the resource folder, or "" if it cannot be read (a
 * resource location that is not a local file URI, or an FMU built without it). */
static void read_resource(fmi2String resources, const char *file, char *out, size_t n)
{
    char path[4096];
    out[0] = '\0';
    if (!resource_path(resources, file, path, sizeof path))
        return;
    FILE *f = fopen(path, "r");
    if (f == NULL)
        return;
    if (fgets(out, (int)n, f) == NULL)
        out[0] = '\0';
    fclose(f);
    out[strcspn(out, "\r\n")] = '\0';
}

/* The category of a message of the given status that came without one. */
static const char *category_of(fmi2Status status)
{
    static const char *const names[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard",
                                        "logStatusError", "logStatusFatal", "logStatusPending"};
    return status >= fmi2OK && status <= fmi2Pending ? names[status] : "logAll";
}

static void wrap_logger(fmi2ComponentEnvironment env, fmi2String instance, fmi2Status status,
                        fmi2String category, fmi2String message, ...)
{
    Wrap *w = (Wrap *)env;
    char text[4096], escaped[8192];
    va_list args;
    va_start(args, message);
    vsnprintf(text, sizeof text, message ? message : "", args);
    va_end(args);
    if (status >= fmi2Error)
        w->error_logged = 1;
    if (w->host.logger == NULL || !(w->host_logging || status >= fmi2Warning))
        return;
    /* pythonfmu's binary sends its own messages (a fatal exception, say) with an empty
     * category; hosts filter on categories, and some C++ ones crash on NULL. */
    if (category == NULL || category[0] == '\0')
        category = category_of(status);
    escape_percent(text, escaped, sizeof escaped);
    w->host.logger(w->host.componentEnvironment, instance, status, category, escaped);
}

/* A message of the shim's own to the host's logger, printf-formatted here. */
static void vtell(const fmi2CallbackFunctions *host, fmi2String instance, fmi2Status status,
                  const char *format, va_list args)
{
    char text[12288], escaped[24576];
    vsnprintf(text, sizeof text, format, args);
    escape_percent(text, escaped, sizeof escaped);
    if (host->logger != NULL)
        host->logger(host->componentEnvironment, instance, status, category_of(status), escaped);
}

/* The same before an instance exists (fmi2Instantiate refusing). */
static void tell(const fmi2CallbackFunctions *host, fmi2String instance, fmi2Status status,
                 const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vtell(host, instance, status, format, args);
    va_end(args);
}

static void say(Wrap *w, fmi2Status status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vtell(&w->host, w->name, status, format, args);
    va_end(args);
}

/* The status a call returns: fmi2Error if the slave logged an error during it. */
static fmi2Status settle(Wrap *w, fmi2Status s)
{
    if (s == fmi2Fatal)
        w->dead = 1;
    if (w->error_logged && s < fmi2Error)
        s = fmi2Error;
    return s;
}

/* settle for a status from pythonfmu's binary. Its exception handler releases the slave,
 * its class and its message list without forgetting them; its destructor (our
 * fmi2FreeInstance) would release them a second time, and the freed class, still in its
 * module's namespace, crashes the host's next garbage collection. */
static fmi2Status from_inner(Wrap *w, fmi2Status s)
{
    if (s == fmi2Fatal)
        w->inner_spent = 1;
    return settle(w, s);
}

#define GUARD(c)                                                                           \
    Wrap *w = (Wrap *)(c);                                                                 \
    if (w == NULL || !is_live(w))                                                          \
        return fmi2Error;                                                                  \
    if (w->dead) {                                                                         \
        say(w, fmi2Error, "call refused: the instance failed fatally before");            \
        return fmi2Error;                                                                  \
    }                                                                                      \
    w->error_logged = 0;

/* The running Python's C API, taken from the process (the host's interpreter or the one
 * start_python loaded globally). */
typedef void *PyObj;
#define PY_API(X)                                                                          \
    X(int, PyGILState_Ensure, (void)) X(void, PyGILState_Release, (int))                   \
    X(PyObj, PySys_GetObject, (const char *)) X(int, PyList_Insert, (PyObj, long, PyObj))   \
    X(PyObj, PyUnicode_DecodeFSDefault, (const char *))                                     \
    X(PyObj, PyImport_ImportModule, (const char *))                                         \
    X(void, PyErr_Fetch, (PyObj *, PyObj *, PyObj *)) X(PyObj, PyObject_Str, (PyObj))       \
    X(PyObj, PyObject_GetAttrString, (PyObj, const char *))                                 \
    X(const char *, PyUnicode_AsUTF8, (PyObj)) X(void, Py_DecRef, (PyObj))                  \
    X(int, PySequence_DelItem, (PyObj, long)) X(void, PyErr_Clear, (void))                  \
    X(PyObj, PyObject_CallFunction, (PyObj, const char *, ...))                             \
    X(void *, PyLong_AsVoidPtr, (PyObj)) X(long, PyLong_AsLong, (PyObj))                    \
    X(char *, PyBytes_AsString, (PyObj)) X(long, PyBytes_Size, (PyObj))                     \
    X(PyObj, PyTuple_GetItem, (PyObj, long)) X(long, PyTuple_Size, (PyObj))                 \
    X(int, PyObject_IsTrue, (PyObj)) X(long, PyList_Size, (PyObj))                          \
    X(PyObj, PyObject_Repr, (PyObj)) X(void, Py_IncRef, (PyObj))                            \
    X(PyObj, PyBytes_FromStringAndSize, (const char *, long))
#define PY_DECLARE(ret, name, args) ret(*name) args;
typedef struct {
    PY_API(PY_DECLARE)
} PyApi;

/* Resolved once a Python runs (all NULL in a process without one). */
static PyApi py;
static pthread_once_t api_once = PTHREAD_ONCE_INIT;
#define PY_LOOKUP(ret, fn, args) py.fn = (ret(*) args)dlsym(RTLD_DEFAULT, #fn);
static void resolve_api(void) { PY_API(PY_LOOKUP) }

static const char *text_of(const PyApi *py, PyObj o, char *buf, size_t n)
{
    PyObj s = o != NULL ? py->PyObject_Str(o) : NULL;
    const char *t = s != NULL ? py->PyUnicode_AsUTF8(s) : NULL;
    snprintf(buf, n, "%s", t != NULL ? t : "?");
    if (s != NULL)
        py->Py_DecRef(s);
    return buf;
}

/* Import the FMU's slave module (resources/slavemodule.txt) the way pythonfmu's binary
 * is about to, so that a Python that cannot run it is refused with one message that says
 * why, and where the module was looked for. Returns 1 if the module imports. */
static int slave_imports(fmi2String resources, const fmi2CallbackFunctions *host,
                         fmi2String name)
{
    pthread_once(&api_once, resolve_api);
    char folder[4096], module[256];
    read_resource(resources, "slavemodule.txt", module, sizeof module);
    if (!resource_path(resources, "", folder, sizeof folder) || module[0] == '\0'
        || py.PyGILState_Ensure == NULL || py.PyUnicode_AsUTF8 == NULL)
        return 1; /* nothing to check with: pythonfmu's binary reports what it finds */
    int gil = py.PyGILState_Ensure();
    PyObj path = py.PySys_GetObject("path"); /* borrowed */
    PyObj entry = py.PyUnicode_DecodeFSDefault(folder);
    int inserted = path != NULL && entry != NULL && py.PyList_Insert(path, 0, entry) == 0;
    if (entry != NULL)
        py.Py_DecRef(entry);
    if (!inserted)
        py.PyErr_Clear(); /* sys.path not a list: the import below reports what follows */
    PyObj mod = py.PyImport_ImportModule(module);
    if (mod != NULL) {
        py.Py_DecRef(mod);
    } else {
        PyObj type = NULL, value = NULL, tb = NULL;
        py.PyErr_Fetch(&type, &value, &tb);
        PyObj tname = type != NULL ? py.PyObject_GetAttrString(type, "__name__") : NULL;
        char kind[128], why[2048], where[2048];
        text_of(&py, tname, kind, sizeof kind);
        text_of(&py, value, why, sizeof why);
        text_of(&py, path, where, sizeof where);
        PyObj objs[] = {tname, type, value, tb};
        for (size_t i = 0; i < sizeof objs / sizeof objs[0]; i++)
            if (objs[i] != NULL)
                py.Py_DecRef(objs[i]);
        py.PyErr_Clear(); /* anything the calls above may have raised */
        tell(host, name, fmi2Error,
             "fmi2Instantiate: this FMU cannot run on %s: importing its slave %s failed with "
             "%s: %s. sys.path was %s. It needs what resources/REQUIREMENTS.txt lists; in a "
             "host that is not Python, set %s to a Python executable or libpython that has it",
             python_used, module, kind, why, where, PYTHON_ENV);
    }
    if (inserted)
        py.PySequence_DelItem(path, 0); /* pythonfmu's binary puts it there itself */
    py.PyGILState_Release(gil);
    return mod != NULL;
}

/* ---- The fast path ------------------------------------------------------------------
 * pythonfmu's binary builds and parses Python lists for every get and set and calls the
 * slave's method by name: 3-15 us a call, most of a 1 ms step. A slave made by
 * paramspec.slave_support.fast_access instead shares a buffer of doubles (its outputs,
 * then its inputs), and the shim
 *  - serves fmi2Set* of inputs by writing their slots (the slave reads them, as a set
 *    would have, when it next runs: `dirty`), unless a value is not finite or outside the
 *    input's declared [min, max]: that set takes pythonfmu's path, whose setter reports it;
 *  - serves fmi2Get* of outputs from the buffer, first asking the slave to refresh it when
 *    inputs changed or another call ran since (`fresh`);
 *  - runs fmi2DoStep through the C API (slave._fast_step), which refreshes the buffer;
 *  - before any other call, hands pending inputs to the slave (slave._fast_pull), so that
 *    pythonfmu's binary and the slave see every call in the host's order;
 *  - passes the slave's queued log messages to the host as pythonfmu's binary does.
 * ROV_FMU_FAST=0 in the environment turns it off (everything goes through pythonfmu). */
enum { KIND_REAL, KIND_INTEGER, KIND_BOOLEAN, KINDS };
#define FAST_ENV "ROV_FMU_FAST"
#define LAYOUT_RECORD 32 /* struct "<iiiidd": vr, kind, slot, is_input, lo, hi */

typedef struct Fast {
    PyObj slave, publish, step, pull, refresh, messages, queue; /* owned references */
    double *buf;       /* the slave's array("d"), alive while the slave is */
    long slots;
    long n_vr[KINDS];  /* table sizes: value references 0 .. n_vr - 1 */
    int *out[KINDS];   /* value reference -> output slot, or -1 */
    int *in[KINDS];    /* value reference -> input slot, or -1 */
    double *lo, *hi;   /* an input slot's accepted range */
    int dirty;         /* inputs written that the slave has not read */
    int fresh;         /* the buffer's outputs are the slave's current ones */
    int stale_in;      /* the inputs' slots may not hold the slave's values (a call went
                          through pythonfmu's binary since): refreshed before a fast set */
} Fast;

static void fast_free(Fast *f)
{
    PyObj objs[] = {f->slave, f->publish, f->step, f->pull, f->refresh, f->messages, f->queue};
    for (size_t i = 0; i < sizeof objs / sizeof objs[0]; i++)
        if (objs[i] != NULL)
            py.Py_DecRef(objs[i]);
    for (int k = 0; k < KINDS; k++) {
        free(f->out[k]);
        free(f->in[k]);
    }
    free(f->lo);
    free(f->hi);
    free(f);
}

/* Build the lookup tables from the slave's layout; 0 if it is not one this shim reads. */
static int fast_tables(Fast *f, const char *layout, long size)
{
    if (size % LAYOUT_RECORD != 0)
        return 0;
    long n = size / LAYOUT_RECORD;
    for (long r = 0; r < n; r++) {
        int32_t rec[4];
        memcpy(rec, layout + r * LAYOUT_RECORD, sizeof rec);
        if (rec[0] < 0 || rec[0] > 1000000 || rec[1] < 0 || rec[1] >= KINDS || rec[2] < 0
            || rec[2] >= f->slots)
            return 0;
        if (rec[0] >= f->n_vr[rec[1]])
            f->n_vr[rec[1]] = rec[0] + 1;
    }
    f->lo = (double *)malloc(f->slots * sizeof(double));
    f->hi = (double *)malloc(f->slots * sizeof(double));
    if (f->lo == NULL || f->hi == NULL)
        return 0;
    for (int k = 0; k < KINDS; k++) {
        f->out[k] = (int *)malloc((f->n_vr[k] + 1) * sizeof(int));
        f->in[k] = (int *)malloc((f->n_vr[k] + 1) * sizeof(int));
        if (f->out[k] == NULL || f->in[k] == NULL)
            return 0;
        for (long v = 0; v <= f->n_vr[k]; v++)
            f->out[k][v] = f->in[k][v] = -1;
    }
    for (long r = 0; r < n; r++) {
        int32_t rec[4];
        const char *p = layout + r * LAYOUT_RECORD;
        memcpy(rec, p, sizeof rec);
        (rec[3] ? f->in : f->out)[rec[1]][rec[0]] = rec[2];
        memcpy(&f->lo[rec[2]], p + 16, sizeof(double));
        memcpy(&f->hi[rec[2]], p + 24, sizeof(double));
    }
    return 1;
}

/* Claim the slave pythonfmu's binary has just created on this thread (fmi2Instantiate,
 * fmi2Reset): NULL, and everything takes pythonfmu's path, if it offers no fast path. */
static Fast *fast_claim(Wrap *w)
{
    const char *off = getenv(FAST_ENV);
    pthread_once(&api_once, resolve_api);
    if ((off != NULL && strcmp(off, "0") == 0) || w->module[0] == '\0'
        || py.PyGILState_Ensure == NULL || py.PyObject_CallFunction == NULL)
        return NULL;
    Fast *f = (Fast *)calloc(1, sizeof(Fast));
    if (f == NULL)
        return NULL;
    int gil = py.PyGILState_Ensure();
    PyObj mod = py.PyImport_ImportModule(w->module);
    PyObj claim = mod != NULL ? py.PyObject_GetAttrString(mod, "_rovfmu_claim") : NULL;
    PyObj got = claim != NULL ? py.PyObject_CallFunction(claim, NULL) : NULL;
    int ok = got != NULL && py.PyTuple_Size(got) == 4;
    if (ok) {
        f->slave = py.PyTuple_GetItem(got, 0);
        py.Py_IncRef(f->slave);
        f->buf = (double *)py.PyLong_AsVoidPtr(py.PyTuple_GetItem(got, 1));
        f->slots = py.PyLong_AsLong(py.PyTuple_GetItem(got, 2));
        PyObj layout = py.PyTuple_GetItem(got, 3);
        const char *bytes = py.PyBytes_AsString(layout);
        ok = f->buf != NULL && f->slots > 0 && bytes != NULL
             && fast_tables(f, bytes, py.PyBytes_Size(layout));
    }
    const char *names[] = {"_fast_publish", "_fast_step", "_fast_pull", "_fast_refresh",
                           "_fast_messages", "log_queue"};
    PyObj *slots[] = {&f->publish, &f->step, &f->pull, &f->refresh, &f->messages, &f->queue};
    for (size_t i = 0; ok && i < sizeof names / sizeof names[0]; i++)
        ok = (*slots[i] = py.PyObject_GetAttrString(f->slave, names[i])) != NULL;
    PyObj objs[] = {mod, claim, got};
    for (size_t i = 0; i < sizeof objs / sizeof objs[0]; i++)
        if (objs[i] != NULL)
            py.Py_DecRef(objs[i]);
    py.PyErr_Clear(); /* a slave without a fast path (an attribute missing) is not an error */
    if (ok) {
        f->stale_in = 1;
    } else {
        fast_free(f);
        f = NULL;
    }
    py.PyGILState_Release(gil);
    return f;
}

static void fast_drop(Wrap *w)
{
    if (w->fast == NULL)
        return;
    int gil = py.PyGILState_Ensure();
    fast_free(w->fast);
    py.PyGILState_Release(gil);
    w->fast = NULL;
}

/* Pass the slave's queued messages to the host (GIL held), as pythonfmu's binary does. */
static void fast_messages(Wrap *w)
{
    Fast *f = w->fast;
    if (py.PyList_Size(f->queue) <= 0)
        return;
    PyObj all = py.PyObject_CallFunction(f->messages, NULL);
    long n = all != NULL ? py.PyTuple_Size(all) : 0;
    for (long i = 0; i < n; i++) {
        PyObj m = py.PyTuple_GetItem(all, i);
        PyObj cat = py.PyTuple_GetItem(m, 1);
        const char *category = cat != NULL ? py.PyUnicode_AsUTF8(cat) : NULL;
        const char *text = py.PyUnicode_AsUTF8(py.PyTuple_GetItem(m, 2));
        py.PyErr_Clear(); /* a category of None */
        wrap_logger(w, w->name, (fmi2Status)py.PyLong_AsLong(py.PyTuple_GetItem(m, 0)),
                    category != NULL ? category : "", "%s", text != NULL ? text : "");
    }
    if (all != NULL)
        py.Py_DecRef(all);
    py.PyErr_Clear();
}

/* The status of a fast call that returned `result` (GIL held): an exception is fatal, as
 * in pythonfmu's binary, with its message. Consumes `result`. */
static fmi2Status fast_result(Wrap *w, PyObj result, const char *what, int *truth)
{
    if (result == NULL) {
        PyObj type = NULL, value = NULL, tb = NULL;
        py.PyErr_Fetch(&type, &value, &tb);
        PyObj repr = value != NULL ? py.PyObject_Repr(value) : NULL;
        const char *text = repr != NULL ? py.PyUnicode_AsUTF8(repr) : NULL;
        fast_messages(w);
        wrap_logger(w, w->name, fmi2Fatal, "", "Fatal py exception encountered: [%s] %s", what,
                    text != NULL ? text : "unknown error");
        PyObj objs[] = {repr, type, value, tb};
        for (size_t i = 0; i < sizeof objs / sizeof objs[0]; i++)
            if (objs[i] != NULL)
                py.Py_DecRef(objs[i]);
        py.PyErr_Clear();
        return fmi2Fatal;
    }
    if (truth != NULL)
        *truth = py.PyObject_IsTrue(result) == 1;
    py.Py_DecRef(result);
    fast_messages(w);
    return fmi2OK;
}

/* Before a call that goes to pythonfmu's binary: hand it the pending inputs. */
static fmi2Status fast_sync(Wrap *w)
{
    Fast *f = w->fast;
    if (f == NULL)
        return fmi2OK;
    f->fresh = 0;
    f->stale_in = 1;
    if (!f->dirty)
        return fmi2OK;
    f->dirty = 0;
    int gil = py.PyGILState_Ensure();
    fmi2Status s = fast_result(w, py.PyObject_CallFunction(f->pull, NULL), "setInputs", NULL);
    py.PyGILState_Release(gil);
    return settle(w, s);
}

/* The outputs as the slave has them now. */
static fmi2Status fast_publish(Wrap *w)
{
    Fast *f = w->fast;
    int gil = py.PyGILState_Ensure();
    fmi2Status s = fast_result(w, py.PyObject_CallFunction(f->publish, "i", f->dirty),
                               "getOutputs", NULL);
    py.PyGILState_Release(gil);
    f->dirty = 0;
    f->fresh = s == fmi2OK;
    return settle(w, s);
}

/* Before a fast set after a call through pythonfmu's binary: the inputs' slots from the
 * slave's values. 0 (the set then takes pythonfmu's path) if one of them is not finite
 * or out of its bounds: the slave's setter checks, and reports, what it is given. */
static int fast_inputs_current(Wrap *w)
{
    Fast *f = w->fast;
    if (!f->stale_in)
        return 1;
    int gil = py.PyGILState_Ensure(), ok = 0;
    fmi2Status s = fast_result(w, py.PyObject_CallFunction(f->refresh, NULL), "setInputs", &ok);
    py.PyGILState_Release(gil);
    if (s == fmi2OK && ok)
        f->stale_in = 0;
    return s == fmi2OK && ok;
}

/* 1 if every value reference is an output of this kind the buffer holds. */
static int fast_gets(const Fast *f, int kind, const fmi2ValueReference vr[], size_t n)
{
    if (f == NULL || (vr == NULL && n > 0))
        return 0;
    for (size_t i = 0; i < n; i++)
        if (vr[i] >= (fmi2ValueReference)f->n_vr[kind] || f->out[kind][vr[i]] < 0)
            return 0;
    return 1;
}

/* 1 if every value reference is an input of this kind and every value finite and in its
 * range (`v` converted to double by the caller's macro). */
#define FAST_SETS(f, kind, vr, n, v, ok)                                                   \
    do {                                                                                   \
        ok = f != NULL && (n == 0 || (vr != NULL && v != NULL));                           \
        for (size_t i_ = 0; ok && i_ < n; i_++) {                                          \
            fmi2ValueReference r_ = vr[i_];                                                \
            int slot_ = r_ < (fmi2ValueReference)f->n_vr[kind] ? f->in[kind][r_] : -1;     \
            double x_ = (double)v[i_];                                                     \
            ok = slot_ >= 0 && isfinite(x_) && x_ >= f->lo[slot_] && x_ <= f->hi[slot_];   \
        }                                                                                  \
    } while (0)

static const char *fast_text(const Wrap *w)
{
    return w->fast != NULL ? "fast path on (get, set and doStep served by the shim; "
                             FAST_ENV "=0 turns it off)"
                           : "fast path off: every call goes through pythonfmu's binary";
}

/* Before a call that goes to pythonfmu's binary (the fast path's sync). */
#define SYNC                                                                               \
    {                                                                                      \
        fmi2Status s_ = fast_sync(w);                                                      \
        if (s_ > fmi2Warning)                                                              \
            return s_;                                                                     \
    }

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *functions,
                              fmi2Boolean visible, fmi2Boolean loggingOn)
{
    if (functions == NULL)
        return NULL;
    char expected[128];
    read_resource(resources, "guid.txt", expected, sizeof expected);
    if (expected[0] != '\0' && (guid == NULL || strcmp(guid, expected) != 0)) {
        tell(functions, name, fmi2Error, "fmi2Instantiate: GUID %s is not this FMU's, %s",
             guid != NULL ? guid : "(null)", expected);
        return NULL;
    }
    if (type != fmi2CoSimulation) {
        tell(functions, name, fmi2Error, "fmi2Instantiate: this FMU supports co-simulation "
                                         "only (fmi2CoSimulation), not model exchange");
        return NULL;
    }
    /* pythonfmu's binary allocates its instance through them (cppfmu's Memory). */
    if (functions->allocateMemory == NULL || functions->freeMemory == NULL) {
        tell(functions, name, fmi2Error, "fmi2Instantiate: this FMU needs the host's "
                                         "allocateMemory and freeMemory "
                                         "(canNotUseMemoryManagementFunctions is false)");
        return NULL;
    }
    pthread_mutex_lock(&load_lock);
    if (inner_lib == NULL)
        load_inner();
    if (inner_lib == NULL) {
        pthread_mutex_unlock(&load_lock);
        tell(functions, name, fmi2Error, "fmi2Instantiate: %s", load_error);
        return NULL;
    }
    instances++;
    pthread_mutex_unlock(&load_lock);
    if (!slave_imports(resources, functions, name)) {
        release_inner();
        return NULL;
    }
    Wrap *w = (Wrap *)calloc(1, sizeof(Wrap));
    if (w == NULL) {
        release_inner();
        return NULL;
    }
    w->host = *functions;
    snprintf(w->name, sizeof w->name, "%s", name != NULL ? name : "");
    w->mine = *functions;
    w->mine.logger = wrap_logger;
    w->mine.componentEnvironment = w;
    w->host_logging = loggingOn;
    w->last_ok = NAN;
    read_resource(resources, "slavemodule.txt", w->module, sizeof w->module);
    snprintf(w->guid, sizeof w->guid, "%s", guid != NULL ? guid : "");
    w->inner = p_fmi2Instantiate(name, type, guid, resources, &w->mine, visible, fmi2True);
    if (w->inner == NULL) {
        free(w);
        release_inner();
        return NULL;
    }
    w->fast = fast_claim(w);
    pthread_mutex_lock(&live_lock);
    w->next_live = live;
    live = w;
    pthread_mutex_unlock(&live_lock);
    if (loggingOn)
        say(w, fmi2OK, "running on %s; %s", python_used, fast_text(w));
    return w;
}

void fmi2FreeInstance(fmi2Component c)
{
    Wrap *w = (Wrap *)c;
    if (w == NULL || !unlink_live(w)) /* freed already, or not ours: nothing to touch */
        return;
    fast_drop(w);
    if (!w->inner_spent) /* else its C++ object is left: a few bytes, no Python reference */
        p_fmi2FreeInstance(w->inner);
    free(w);
    release_inner();
}

#define FORWARD(name, params, args)                                                        \
    fmi2Status name params                                                                 \
    {                                                                                      \
        GUARD(c)                                                                           \
        SYNC                                                                               \
        if (p_##name == NULL)                                                              \
            return fmi2Error;                                                              \
        return from_inner(w, p_##name args);                                               \
    }

/* After fmi2Terminate the FMI 2.0 state machine allows the getters (the final values),
 * fmi2SetDebugLogging, the status queries, fmi2Reset and fmi2FreeInstance only;
 * pythonfmu's binary answered fmi2OK to the rest and went on. */
#define NOT_TERMINATED(name)                                                               \
    if (w->phase == PHASE_TERMINATED) {                                                    \
        say(w, fmi2Error, "%s refused: the instance is %s", name,                          \
            PHASE_NAMES[PHASE_TERMINATED]);                                                \
        return fmi2Error;                                                                  \
    }

/* A call the state machine allows in one state only (pythonfmu's binary answered fmi2OK
 * out of order: exit without enter, enter twice, terminate before initializing, a
 * setupExperiment after initialization that moved the clock). */
#define IN_PHASE(name, wanted)                                                             \
    if (w->phase != (wanted)) {                                                            \
        say(w, fmi2Error, "%s refused: the instance is %s", name, PHASE_NAMES[w->phase]);  \
        return fmi2Error;                                                                  \
    }

/* FORWARD for a call that is out of order once terminated. */
#define FORWARD_LIVE(name, params, args)                                                   \
    fmi2Status name params                                                                 \
    {                                                                                      \
        GUARD(c)                                                                           \
        NOT_TERMINATED(#name)                                                              \
        SYNC                                                                               \
        if (p_##name == NULL)                                                              \
            return fmi2Error;                                                              \
        return from_inner(w, p_##name args);                                               \
    }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String cats[])
{
    GUARD(c)
    SYNC
    w->host_logging = on;
    return from_inner(w, p_fmi2SetDebugLogging(w->inner, fmi2True, n, cats));
}
fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol, fmi2Real start,
                               fmi2Boolean stopDef, fmi2Real stop)
{
    GUARD(c)
    IN_PHASE("fmi2SetupExperiment", PHASE_INSTANTIATED)
    if (!isfinite(start)) {
        say(w, fmi2Error, "fmi2SetupExperiment refused: startTime %g s is not finite", start);
        return fmi2Error;
    }
    SYNC
    fmi2Status s =
        from_inner(w, p_fmi2SetupExperiment(w->inner, tolDef, tol, start, stopDef, stop));
    if (s <= fmi2Warning) {
        w->have_time = 1;
        w->next_time = start;
    }
    return s;
}
/* One of the two calls around initialization mode: forwarded in its phase, then on. */
static fmi2Status initialization(Wrap *w, fmi2Status (*call)(fmi2Component), int to)
{
    SYNC
    if (call == NULL)
        return fmi2Error;
    fmi2Status s = from_inner(w, call(w->inner));
    if (s <= fmi2Warning)
        w->phase = to;
    return s;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    GUARD(c)
    IN_PHASE("fmi2EnterInitializationMode", PHASE_INSTANTIATED)
    return initialization(w, p_fmi2EnterInitializationMode, PHASE_INITIALIZING);
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    GUARD(c)
    IN_PHASE("fmi2ExitInitializationMode", PHASE_INITIALIZING)
    return initialization(w, p_fmi2ExitInitializationMode, PHASE_STEPPING);
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    GUARD(c)
    IN_PHASE("fmi2Terminate", PHASE_STEPPING)
    SYNC
    fmi2Status s = from_inner(w, p_fmi2Terminate(w->inner));
    if (s <= fmi2Warning)
        w->phase = PHASE_TERMINATED;
    return s;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    GUARD(c)
    SYNC
    fmi2Status s = from_inner(w, p_fmi2Reset(w->inner));
    if (s != fmi2Fatal) { /* pythonfmu's binary has made a new slave: claim it */
        fast_drop(w);
        w->fast = fast_claim(w);
        if (w->host_logging)
            say(w, fmi2OK, "fmi2Reset: a new slave; %s", fast_text(w));
    }
    if (s <= fmi2Warning)
        w->phase = w->have_time = 0; /* PHASE_INSTANTIATED */
    return s;
}
/* Get and set: through the fast path when it holds every value reference asked for. */
#define GETTER(name, ctype, kind, convert)                                                 \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n, ctype v[])  \
    {                                                                                      \
        GUARD(c)                                                                           \
        Fast *f = w->fast;                                                                 \
        if (fast_gets(f, kind, vr, n) && (n == 0 || v != NULL)) {                          \
            if (!f->fresh) {                                                               \
                fmi2Status s_ = fast_publish(w);                                           \
                if (s_ > fmi2Warning)                                                      \
                    return s_;                                                             \
            }                                                                              \
            for (size_t i = 0; i < n; i++) {                                               \
                double x = f->buf[f->out[kind][vr[i]]];                                    \
                v[i] = convert;                                                            \
            }                                                                              \
            return settle(w, fmi2OK);                                                      \
        }                                                                                  \
        SYNC                                                                               \
        if (p_##name == NULL)                                                              \
            return fmi2Error;                                                              \
        return from_inner(w, p_##name(w->inner, vr, n, v));                                \
    }
#define SETTER(name, ctype, kind)                                                          \
    fmi2Status name(fmi2Component c, const fmi2ValueReference vr[], size_t n,              \
                    const ctype v[])                                                       \
    {                                                                                      \
        GUARD(c)                                                                           \
        NOT_TERMINATED(#name)                                                              \
        Fast *f = w->fast;                                                                 \
        int ok;                                                                            \
        FAST_SETS(f, kind, vr, n, v, ok);                                                  \
        ok = ok && fast_inputs_current(w);                                                 \
        if (ok) {                                                                          \
            for (size_t i = 0; i < n; i++)                                                 \
                f->buf[f->in[kind][vr[i]]] = (double)v[i];                                 \
            if (n > 0)                                                                     \
                f->dirty = 1, f->fresh = 0;                                                \
            return fmi2OK;                                                                 \
        }                                                                                  \
        SYNC                                                                               \
        if (p_##name == NULL)                                                              \
            return fmi2Error;                                                              \
        return from_inner(w, p_##name(w->inner, vr, n, v));                                \
    }
GETTER(fmi2GetReal, fmi2Real, KIND_REAL, x)
GETTER(fmi2GetInteger, fmi2Integer, KIND_INTEGER, (fmi2Integer)x)
GETTER(fmi2GetBoolean, fmi2Boolean, KIND_BOOLEAN, x != 0.0 ? fmi2True : fmi2False)
SETTER(fmi2SetReal, fmi2Real, KIND_REAL)
SETTER(fmi2SetInteger, fmi2Integer, KIND_INTEGER)
SETTER(fmi2SetBoolean, fmi2Boolean, KIND_BOOLEAN)
FORWARD(fmi2GetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[]),
        (w->inner, vr, n, v))
FORWARD_LIVE(fmi2SetString, (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[]),
        (w->inner, vr, n, v))
/* An FMU state: the slave's (pythonfmu's binary keeps the Python object the slave's
 * _get_fmu_state returns) and the shim's own clock and phase, which a restored
 * state brings back with it. Serialized as a header (a magic naming the format, the FMU's
 * GUID, the clock) before the slave's document, data only (paramspec/fmu_state.py): a
 * state travels as a file, so reading one checks all of it and never runs code. */
typedef struct {
    fmi2FMUstate inner;
    int have_time, phase;
    double next_time;
} ShimState;

typedef struct {
    char magic[8];
    char guid[64]; /* NUL-padded */
    double next_time;
    int32_t have_time, phase;
} StateHeader;
static const char STATE_MAGIC[8] = "rovfmus3";

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    GUARD(c)
    SYNC
    if (s == NULL)
        return fmi2Error;
    ShimState *st = (ShimState *)*s; /* non-NULL: a state of ours to overwrite */
    if (st != NULL && st->inner != NULL)
        p_fmi2FreeFMUstate(w->inner, &st->inner);
    fmi2FMUstate inner = NULL;
    fmi2Status r = from_inner(w, p_fmi2GetFMUstate(w->inner, &inner));
    if (r > fmi2Warning) { /* the slave refused (logged why): no state for the host */
        if (inner != NULL)
            p_fmi2FreeFMUstate(w->inner, &inner);
        return r;
    }
    if (st == NULL && (st = (ShimState *)calloc(1, sizeof *st)) == NULL) {
        p_fmi2FreeFMUstate(w->inner, &inner);
        return fmi2Error;
    }
    st->inner = inner;
    st->have_time = w->have_time;
    st->phase = w->phase;
    st->next_time = w->next_time;
    *s = st;
    return r;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    GUARD(c)
    SYNC
    ShimState *st = (ShimState *)s;
    if (st == NULL || st->inner == NULL) {
        say(w, fmi2Error, "fmi2SetFMUstate refused: no FMU state given");
        return fmi2Error;
    }
    fmi2Status r = from_inner(w, p_fmi2SetFMUstate(w->inner, st->inner));
    if (r <= fmi2Warning) {
        w->have_time = st->have_time;
        w->phase = st->phase;
        w->next_time = st->next_time;
    }
    return r;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    GUARD(c)
    SYNC
    if (s == NULL || *s == NULL)
        return fmi2OK;
    ShimState *st = (ShimState *)*s;
    fmi2Status r = st->inner != NULL
                       ? from_inner(w, p_fmi2FreeFMUstate(w->inner, &st->inner))
                       : fmi2OK;
    free(st);
    *s = NULL;
    return r;
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    GUARD(c)
    SYNC
    ShimState *st = (ShimState *)s;
    if (st == NULL || size == NULL)
        return fmi2Error;
    size_t n = 0;
    fmi2Status r = from_inner(w, p_fmi2SerializedFMUstateSize(w->inner, st->inner, &n));
    *size = n + sizeof(StateHeader);
    return r;
}

fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t size)
{
    GUARD(c)
    SYNC
    ShimState *st = (ShimState *)s;
    if (st == NULL || b == NULL || size < sizeof(StateHeader)) {
        say(w, fmi2Error, "fmi2SerializeFMUstate refused: no state, or a buffer of %zu bytes "
                          "(fmi2SerializedFMUstateSize gives the size)", size);
        return fmi2Error;
    }
    StateHeader h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, STATE_MAGIC, sizeof h.magic);
    memcpy(h.guid, w->guid, strnlen(w->guid, sizeof h.guid));
    h.next_time = st->next_time;
    h.have_time = st->have_time;
    h.phase = st->phase;
    memcpy(b, &h, sizeof h);
    return from_inner(w, p_fmi2SerializeFMUstate(w->inner, st->inner, b + sizeof h,
                                                 size - sizeof h));
}

/* Why the slave cannot read the serialized document ``body`` (the reason into ``why``),
 * or 0 if it can: its module's _rovfmu_check_state is asked (GIL held for the call). */
static int state_refused(Wrap *w, const char *body, size_t n, char *why, size_t cap)
{
    pthread_once(&api_once, resolve_api);
    if (w->module[0] == '\0' || py.PyGILState_Ensure == NULL
        || py.PyBytes_FromStringAndSize == NULL || n > (size_t)LONG_MAX)
        return 0; /* nothing to ask: the slave's own deserialization decides */
    int gil = py.PyGILState_Ensure();
    PyObj mod = py.PyImport_ImportModule(w->module);
    PyObj check = mod != NULL ? py.PyObject_GetAttrString(mod, "_rovfmu_check_state") : NULL;
    PyObj data = check != NULL ? py.PyBytes_FromStringAndSize(body, (long)n) : NULL;
    PyObj res = data != NULL ? py.PyObject_CallFunction(check, "O", data) : NULL;
    int refused = 0;
    if (data != NULL && res == NULL) {
        snprintf(why, cap, "the state could not be checked");
        refused = 1;
    } else if (res != NULL && py.PyObject_IsTrue(res) == 1) {
        const char *text = py.PyUnicode_AsUTF8(res);
        snprintf(why, cap, "%s", text != NULL ? text : "the state was refused");
        refused = 1;
    }
    PyObj objs[] = {mod, check, data, res};
    for (size_t i = 0; i < sizeof objs / sizeof objs[0]; i++)
        if (objs[i] != NULL)
            py.Py_DecRef(objs[i]);
    py.PyErr_Clear();
    py.PyGILState_Release(gil);
    return refused;
}

fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t size,
                                   fmi2FMUstate *s)
{
    GUARD(c)
    SYNC
    StateHeader h;
    if (b == NULL || s == NULL) {
        say(w, fmi2Error, "fmi2DeSerializeFMUstate refused: no bytes or no place for the state");
        return fmi2Error;
    }
    if (size < sizeof h || memcmp(b, STATE_MAGIC, sizeof h.magic) != 0) {
        say(w, fmi2Error, "fmi2DeSerializeFMUstate refused: %zu bytes that are not a state "
                          "this FMU serialized (a state starts with %zu bytes of header, "
                          "\"rovfmus3\" first)", size, sizeof h);
        return fmi2Error;
    }
    memcpy(&h, b, sizeof h);
    h.guid[sizeof h.guid - 1] = '\0';
    if (strcmp(h.guid, w->guid) != 0) {
        say(w, fmi2Error, "fmi2DeSerializeFMUstate refused: a state of another FMU (GUID %s; "
                          "this one's is %s)", h.guid, w->guid);
        return fmi2Error;
    }
    if (!isfinite(h.next_time) || (h.have_time != 0 && h.have_time != 1)
        || h.phase < 0 || h.phase >= PHASES) {
        say(w, fmi2Error, "fmi2DeSerializeFMUstate refused: its clock is not one this FMU "
                          "writes");
        return fmi2Error;
    }
    char why[1024];
    if (state_refused(w, b + sizeof h, size - sizeof h, why, sizeof why)) {
        say(w, fmi2Error, "fmi2DeSerializeFMUstate refused: %s", why);
        return fmi2Error;
    }
    fmi2FMUstate inner = NULL;
    fmi2Status r = from_inner(w, p_fmi2DeSerializeFMUstate(w->inner, b + sizeof h, size - sizeof h,
                                                        &inner));
    if (r > fmi2Warning)
        return r;
    ShimState *st = (ShimState *)calloc(1, sizeof *st);
    if (st == NULL) {
        p_fmi2FreeFMUstate(w->inner, &inner);
        return fmi2Error;
    }
    st->inner = inner;
    st->have_time = h.have_time;
    st->phase = h.phase;
    st->next_time = h.next_time;
    *s = st;
    return r;
}
FORWARD(fmi2GetDirectionalDerivative,
        (fmi2Component c, const fmi2ValueReference u[], size_t nu, const fmi2ValueReference z[],
         size_t nz, const fmi2Real dv[], fmi2Real dz[]),
        (w->inner, u, nu, z, nz, dv, dz))
FORWARD(fmi2SetRealInputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[],
         const fmi2Real v[]),
        (w->inner, vr, n, o, v))
FORWARD(fmi2GetRealOutputDerivatives,
        (fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer o[], fmi2Real v[]),
        (w->inner, vr, n, o, v))
fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet)
{
    GUARD(c)
    IN_PHASE("fmi2DoStep", PHASE_STEPPING)
    /* The step must start where the last one ended (where the experiment starts), within
     * a relative 1e-9: a master that sums its steps stays far inside that. */
    if (!isfinite(t) || (w->have_time && fabs(t - w->next_time) >
                                             1e-9 * fmax(fabs(w->next_time), fabs(h)))) {
        if (!isfinite(t))
            say(w, fmi2Error, "fmi2DoStep refused: currentCommunicationPoint %g s is not "
                              "finite", t);
        else
            say(w, fmi2Error, "fmi2DoStep refused: currentCommunicationPoint %.17g s is not "
                              "where the last step ended, %.17g s", t, w->next_time);
        return fmi2Error;
    }
    Fast *f = w->fast;
    fmi2Status s;
    if (f != NULL) {
        int gil = py.PyGILState_Ensure(), ok = 0;
        s = fast_result(w, py.PyObject_CallFunction(f->step, "ddi", t, h, f->dirty), "doStep",
                        &ok);
        py.PyGILState_Release(gil);
        f->dirty = 0;
        f->fresh = s == fmi2OK;
        if (s == fmi2OK && !ok)
            s = fmi2Discard; /* the slave's do_step returned False, as in pythonfmu */
    } else {
        s = p_fmi2DoStep(w->inner, t, h, noSet);
        if (s == fmi2Fatal)
            w->inner_spent = 1;
    }
    if (s == fmi2OK) {
        w->last_ok = t + h;
    } else if (s == fmi2Discard) {
        w->last_ok = t;
        w->wants_term = 1;
    }
    s = settle(w, s);
    if (s <= fmi2Warning) {
        w->have_time = 1;
        w->next_time = t + h;
    }
    return s;
}
FORWARD(fmi2CancelStep, (fmi2Component c), (w->inner))
FORWARD(fmi2GetStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Status *v), (w->inner, k, v))
/* The shim answers these two itself (its doStep may not pass through pythonfmu's). */
#define OWN_STATUS(name, ctype, kind, value)                                               \
    fmi2Status name(fmi2Component c, const fmi2StatusKind k, ctype *v)                    \
    {                                                                                      \
        GUARD(c)                                                                           \
        if (k == kind && v != NULL) {                                                      \
            *v = value;                                                                    \
            return fmi2OK;                                                                 \
        }                                                                                  \
        SYNC                                                                               \
        if (p_##name == NULL)                                                              \
            return fmi2Error;                                                              \
        return from_inner(w, p_##name(w->inner, k, v));                                    \
    }
OWN_STATUS(fmi2GetRealStatus, fmi2Real, fmi2LastSuccessfulTime, w->last_ok)
OWN_STATUS(fmi2GetBooleanStatus, fmi2Boolean, fmi2Terminated, w->wants_term ? fmi2True : fmi2False)
FORWARD(fmi2GetIntegerStatus, (fmi2Component c, const fmi2StatusKind k, fmi2Integer *v),
        (w->inner, k, v))
FORWARD(fmi2GetStringStatus, (fmi2Component c, const fmi2StatusKind k, fmi2String *v),
        (w->inner, k, v))
