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
 *    every message, errors included, unless debug logging is on (and every message of a
 *    category a host's list leaves out), so the inner instance runs with logging on for
 *    every category and this shim applies the host's loggingOn to OK-level messages
 *    only; a message without a category gets its status's (logStatusError...).
 *
 * Configuration is compiled in: SHIM_LIBPYTHON and SHIM_PYTHONHOME (the build interpreter),
 * SHIM_SONAMES (the libpythons to look for, ':'-separated), SHIM_INNER.
 */
#define SHIM_FMI_NAME "FMI 2.0"
#include "python_host.h"

#include "fmi2Functions.h"
#include "shim_common.h"

typedef struct Wrap {
    LiveLink link; /* first: the live list (shim_common.h) */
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
    ShimState *states; /* the FMU states it gave out that the host has not freed */
} Wrap;

/* FMI 2.0's co-simulation states as the calls that move between them see them: after
 * fmi2Instantiate (and fmi2Reset), in initialization mode, stepping (stepComplete and the
 * step's failures), terminated. */
enum { PHASE_INSTANTIATED, PHASE_INITIALIZING, PHASE_STEPPING, PHASE_TERMINATED, PHASES };
static const char *const PHASE_NAMES[PHASES] = {
    "instantiated (fmi2EnterInitializationMode comes first)",
    "in initialization mode (fmi2ExitInitializationMode ends it)",
    "initialized (stepping)", "terminated (fmi2Reset or fmi2FreeInstance, or read its values)"};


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

static int bind_inner(void *lib)
{
#define LOAD(name) p_##name = (name##TYPE *)dlsym(lib, #name);
    FMI2_FUNCTIONS(LOAD)
    return p_fmi2Instantiate != NULL && p_fmi2DoStep != NULL;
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
static int resource_path(const char *resources, const char *file, char *path, size_t n)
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

/* The first line of `file` in the resource folder named by the URI `resources` (FMI 2.0),
 * or "" if it cannot be read (a resource location that is not a local file URI, or an
 * FMU built without it). */
static void read_resource(const char *resources, const char *file, char *out, size_t n)
{
    char folder[4096];
    out[0] = '\0';
    if (resource_path(resources, "", folder, sizeof folder))
        read_line(folder, file, out, n);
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


/* slave_imports, its refusal told to the host. */
static int slave_runs(fmi2String resources, const fmi2CallbackFunctions *host, fmi2String name)
{
    char why[16384], folder[4096];
    if (!resource_path(resources, "", folder, sizeof folder) || slave_imports(folder, why, sizeof why))
        return 1;
    tell(host, name, fmi2Error, "fmi2Instantiate: %s", why);
    return 0;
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
    if (!slave_runs(resources, functions, name)) {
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
    add_live(w);
    if (loggingOn)
        say(w, fmi2OK, "running on %s; %s", python_used, fast_text(w));
    return w;
}

static void drop_state(Wrap *w, ShimState *st);

void fmi2FreeInstance(fmi2Component c)
{
    Wrap *w = (Wrap *)c;
    if (w == NULL || !unlink_live(w)) /* freed already, or not ours: nothing to touch */
        return;
    fast_drop(w);
    while (w->states != NULL) /* the states the host left: the instance's to free */
        drop_state(w, w->states);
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
    (void)n, (void)cats;
    w->host_logging = on;
    /* pythonfmu's binary logs every category: it drops what a category list leaves out,
     * errors too, and the shim needs every error to answer fmi2Error. */
    return from_inner(w, p_fmi2SetDebugLogging(w->inner, fmi2True, 0, NULL));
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
 * state travels as a file, so reading one checks all of it and never runs code. Each
 * instance keeps the states it gave out (shim_common.h). */

typedef struct {
    char magic[8];
    char guid[64]; /* NUL-padded */
    double next_time;
    int32_t have_time, phase;
} StateHeader;
static const char STATE_MAGIC[8] = "rovfmus3";

/* Free the state `st` of `w`, the inner binary's with it. */
static void drop_state(Wrap *w, ShimState *st)
{
    unlink_state(&w->states, st);
    if (st->inner != NULL && !w->inner_spent)
        p_fmi2FreeFMUstate(w->inner, &st->inner);
    free(st);
}

#define OWN_STATE(st, s, name)                                                             \
    ShimState *st = own_state(w->states, (s));                                            \
    if (st == NULL) {                                                                      \
        say(w, fmi2Error, "%s refused: %p is not an FMU state this instance gave out "      \
                          "(or it was freed)", name, (const void *)(s));                   \
        return fmi2Error;                                                                  \
    }

fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    GUARD(c)
    SYNC
    if (s == NULL)
        return fmi2Error;
    ShimState *old = NULL; /* non-NULL: a state of ours to overwrite */
    if (*s != NULL && (old = own_state(w->states, *s)) == NULL) {
        say(w, fmi2Error, "fmi2GetFMUstate refused: %p is not an FMU state this instance "
                          "gave out (NULL asks for a new one)", *s);
        return fmi2Error;
    }
    fmi2FMUstate inner = NULL;
    fmi2Status r = from_inner(w, p_fmi2GetFMUstate(w->inner, &inner));
    if (r > fmi2Warning) { /* the slave refused (logged why): no state for the host */
        if (inner != NULL && !w->inner_spent)
            p_fmi2FreeFMUstate(w->inner, &inner);
        return r;
    }
    if (old != NULL) {
        if (old->inner != NULL)
            p_fmi2FreeFMUstate(w->inner, &old->inner);
        old->inner = inner;
        old->have_time = w->have_time;
        old->phase = w->phase;
        old->next_time = w->next_time;
        return r;
    }
    ShimState *st = new_state(&w->states, inner, w->have_time, w->phase, w->next_time);
    if (st == NULL) {
        p_fmi2FreeFMUstate(w->inner, &inner);
        return fmi2Error;
    }
    *s = st;
    return r;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    GUARD(c)
    SYNC
    OWN_STATE(st, s, "fmi2SetFMUstate")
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
    OWN_STATE(st, *s, "fmi2FreeFMUstate")
    drop_state(w, st);
    *s = NULL;
    return from_inner(w, fmi2OK);
}

fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *size)
{
    GUARD(c)
    SYNC
    OWN_STATE(st, s, "fmi2SerializedFMUstateSize")
    if (size == NULL)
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
    OWN_STATE(st, s, "fmi2SerializeFMUstate")
    if (b == NULL || size < sizeof(StateHeader)) {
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
    if (state_refused(w->module, b + sizeof h, size - sizeof h, why, sizeof why)) {
        say(w, fmi2Error, "fmi2DeSerializeFMUstate refused: %s", why);
        return fmi2Error;
    }
    fmi2FMUstate inner = NULL;
    fmi2Status r = from_inner(w, p_fmi2DeSerializeFMUstate(w->inner, b + sizeof h, size - sizeof h,
                                                        &inner));
    if (r > fmi2Warning)
        return r;
    ShimState *st = new_state(&w->states, inner, h.have_time, h.phase, h.next_time);
    if (st == NULL) {
        p_fmi2FreeFMUstate(w->inner, &inner);
        return fmi2Error;
    }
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
    char why[160];
    if (step_refused(w->have_time, w->next_time, t, h, why, sizeof why)) {
        say(w, fmi2Error, "fmi2DoStep refused: %s", why);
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
