/*
 * The Python side of the FMU shims (fmu_shim.c for FMI 2.0, fmu_shim3.c for FMI 3.0), which
 * stand in front of pythonfmu's and pythonfmu3's binaries: finding and starting a Python
 * in a host that is not one, loading the inner binary, reading the FMU's resources, and
 * importing its slave module before the inner binary does.
 *
 * Included once by each shim, which defines first SHIM_FMI_NAME ("FMI 2.0") and
 * declares bind_inner (take the inner binary's functions; 0 if it has not the ones the
 * shim needs). Configuration is compiled in: SHIM_LIBPYTHON and SHIM_PYTHONHOME (the
 * build interpreter), SHIM_SONAMES (the libpythons to look for, ':'-separated),
 * SHIM_INNER.
 */
#ifndef ROV_PYTHON_HOST_H
#define ROV_PYTHON_HOST_H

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

static int bind_inner(void *lib);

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
    if (!bind_inner(inner_lib)) {
        snprintf(load_error, sizeof load_error, "%s is not an %s library", path, SHIM_FMI_NAME);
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

/* The first line of `file` in `folder`, or "" if it cannot be read. */
static void read_line(const char *folder, const char *file, char *out, size_t n)
{
    char path[4200];
    out[0] = '\0';
    if (folder == NULL || folder[0] == '\0')
        return;
    snprintf(path, sizeof path, "%s/%s", folder, file);
    FILE *f = fopen(path, "r");
    if (f == NULL)
        return;
    if (fgets(out, (int)n, f) == NULL)
        out[0] = '\0';
    fclose(f);
    out[strcspn(out, "\r\n")] = '\0';
}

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


/* Import the FMU's slave module (slavemodule.txt in its resource folder `folder`) the way
 * the inner binary is about to, so that a Python that cannot run it is refused with one
 * message that says why, and where the module was looked for. Returns 1 if the module
 * imports (or there is nothing to check with: the inner binary reports what it finds);
 * else 0, `why_not` the message. */
static int slave_imports(const char *folder, char *why_not, size_t n)
{
    pthread_once(&api_once, resolve_api);
    char module[256];
    read_line(folder, "slavemodule.txt", module, sizeof module);
    if (module[0] == '\0'
        || py.PyGILState_Ensure == NULL || py.PyUnicode_AsUTF8 == NULL)
        return 1;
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
        snprintf(why_not, n,
                 "this FMU cannot run on %s: importing its slave %s failed with %s: %s. "
                 "sys.path was %s. It needs what resources/REQUIREMENTS.txt lists; in a host "
                 "that is not Python, set %s to a Python executable or libpython that has it",
                 python_used, module, kind, why, where, PYTHON_ENV);
    }
    if (inserted)
        py.PySequence_DelItem(path, 0); /* the inner binary puts it there itself */
    py.PyGILState_Release(gil);
    return mod != NULL;
}

/* Why the slave of `module` cannot read the serialized document `body` (the reason into
 * `why`), or 0 if it can: the module's _rovfmu_check_state is asked (GIL held for the
 * call). */
static int state_refused(const char *module, const char *body, size_t n, char *why,
                         size_t cap)
{
    pthread_once(&api_once, resolve_api);
    if (module[0] == '\0' || py.PyGILState_Ensure == NULL
        || py.PyBytes_FromStringAndSize == NULL || n > (size_t)LONG_MAX)
        return 0; /* nothing to ask: the slave's own deserialization decides */
    int gil = py.PyGILState_Ensure();
    PyObj mod = py.PyImport_ImportModule(module);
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

#endif
