/*
 * FMI 3.0 co-simulation shim in front of pythonfmu3's binary: what fmu_shim.c is for
 * pythonfmu's. pythonfmu3 0.3's binary, like pythonfmu's, does not link libpython, reports
 * an exception of the slave as fmi3Fatal (releasing the slave's objects without forgetting
 * them), answers fmi3OK after the slave logged an error, and passes on only what its
 * logger lets through. This library is the FMU's binary: it forwards the calls the FMU
 * supports to the pythonfmu3 binary bundled beside it and
 *
 *  - starts a Python in a host without one, and imports the slave module before the
 *    inner binary does (python_host.h, shared with the FMI 2.0 shim);
 *  - returns fmi3Error from any call during which the slave logged an error, refuses
 *    further calls after an fmi3Fatal, and never hands a freed instance to the inner
 *    binary;
 *  - keeps FMI 3.0's co-simulation state machine (without event mode): calls out of order
 *    are fmi3Error with a message, and so is every function of an interface the FMU does
 *    not offer (model exchange, scheduled execution, clocks, event mode, derivatives,
 *    the numeric types it has no variable of);
 *  - serializes an FMU state with a header naming the format, the instantiation token and
 *    the shim's clock, and has the slave check the document before it is read.
 *
 * Configuration is compiled in, as for fmu_shim.c.
 */
#define SHIM_FMI_NAME "FMI 3.0"
#include "python_host.h"

#include "fmi3Functions.h"
#include "shim_common.h"

typedef struct Wrap3 {
    LiveLink link; /* first: the live list (shim_common.h) */
    fmi3Instance inner;
    fmi3InstanceEnvironment host_env;
    fmi3LogMessageCallback host_log;
    int error_logged;
    int dead;
    int inner_spent;  /* the inner binary answered fmi3Fatal: it released its Python objects */
    int host_logging; /* the host's loggingOn: gates messages below fmi3Warning */
    int phase;        /* PHASE_* */
    int have_time;    /* next_time is known (after fmi3EnterInitializationMode or a step) */
    double next_time; /* the communication point the next fmi3DoStep must start at (s) */
    char module[256]; /* the slave module (slavemodule.txt) */
    char token[64];   /* the instantiation token (an FMU state carries it) */
    ShimState *states; /* the FMU states it gave out that the host has not freed */
} Wrap3;

/* FMI 3.0's co-simulation states without event mode, as the calls that move between them
 * see them. */
enum { PHASE_INSTANTIATED, PHASE_INITIALIZING, PHASE_STEPPING, PHASE_TERMINATED, PHASES };
static const char *const PHASE_NAMES[PHASES] = {
    "instantiated (fmi3EnterInitializationMode comes first)",
    "in initialization mode (fmi3ExitInitializationMode ends it)",
    "in step mode", "terminated (fmi3Reset or fmi3FreeInstance, or read its values)"};

/* The inner binary's functions the shim forwards to. */
#define FMI3_FORWARDED(X)                                                                  \
    X(fmi3InstantiateCoSimulation) X(fmi3FreeInstance) X(fmi3SetDebugLogging)              \
    X(fmi3EnterInitializationMode) X(fmi3ExitInitializationMode) X(fmi3Terminate)          \
    X(fmi3Reset) X(fmi3GetFloat64) X(fmi3SetFloat64) X(fmi3GetInt32) X(fmi3SetInt32)      \
    X(fmi3GetInt64) X(fmi3SetInt64) X(fmi3GetUInt64) X(fmi3SetUInt64) X(fmi3GetBoolean)   \
    X(fmi3SetBoolean) X(fmi3GetString) X(fmi3SetString) X(fmi3GetFMUState)                 \
    X(fmi3SetFMUState) X(fmi3FreeFMUState) X(fmi3SerializedFMUStateSize)                   \
    X(fmi3SerializeFMUState) X(fmi3DeserializeFMUState) X(fmi3DoStep)

#define INNER(name) static name##TYPE *p_##name;
FMI3_FORWARDED(INNER)

static int bind_inner(void *lib)
{
#define LOAD(name) p_##name = (name##TYPE *)dlsym(lib, #name);
    FMI3_FORWARDED(LOAD)
#define PRESENT(name) &&p_##name != NULL
    return 1 FMI3_FORWARDED(PRESENT);
}

/* The category of a message of the given status that came without one. */
static const char *category_of(fmi3Status status)
{
    static const char *const names[] = {"logStatusOK", "logStatusWarning", "logStatusDiscard",
                                        "logStatusError", "logStatusFatal"};
    return status >= fmi3OK && status <= fmi3Fatal ? names[status] : "logAll";
}

static void wrap_logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                        fmi3String message)
{
    Wrap3 *w = (Wrap3 *)env;
    if (status >= fmi3Error)
        w->error_logged = 1;
    if (w->host_log == NULL || !(w->host_logging || status >= fmi3Warning))
        return;
    if (category == NULL || category[0] == '\0')
        category = category_of(status);
    w->host_log(w->host_env, status, category, message != NULL ? message : "");
}

/* A message of the shim's own to the host's logger, printf-formatted here. */
static void vtell(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, fmi3Status status,
                  const char *format, va_list args)
{
    char text[16384];
    vsnprintf(text, sizeof text, format, args);
    if (log != NULL)
        log(env, status, category_of(status), text);
}

static void tell(fmi3LogMessageCallback log, fmi3InstanceEnvironment env, fmi3Status status,
                 const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vtell(log, env, status, format, args);
    va_end(args);
}

static void say(Wrap3 *w, fmi3Status status, const char *format, ...)
{
    va_list args;
    va_start(args, format);
    vtell(w->host_log, w->host_env, status, format, args);
    va_end(args);
}

/* The status a call returns: fmi3Error if the slave logged an error during it; after an
 * fmi3Fatal from the inner binary its instance is spent (its objects released). */
static fmi3Status from_inner(Wrap3 *w, fmi3Status s)
{
    if (s == fmi3Fatal)
        w->dead = w->inner_spent = 1;
    if (w->error_logged && s < fmi3Error)
        s = fmi3Error;
    return s;
}

#define GUARD(c)                                                                           \
    Wrap3 *w = (Wrap3 *)(c);                                                               \
    if (w == NULL || !is_live(w))                                                          \
        return fmi3Error;                                                                  \
    if (w->dead) {                                                                         \
        say(w, fmi3Error, "call refused: the instance failed fatally before");            \
        return fmi3Error;                                                                  \
    }                                                                                      \
    w->error_logged = 0;

#define IN_PHASE(name, wanted)                                                             \
    if (w->phase != (wanted)) {                                                            \
        say(w, fmi3Error, "%s refused: the instance is %s", name, PHASE_NAMES[w->phase]);  \
        return fmi3Error;                                                                  \
    }

#define NOT_TERMINATED(name)                                                               \
    if (w->phase == PHASE_TERMINATED) {                                                    \
        say(w, fmi3Error, "%s refused: the instance is %s", name,                          \
            PHASE_NAMES[PHASE_TERMINATED]);                                                \
        return fmi3Error;                                                                  \
    }

const char *fmi3GetVersion(void) { return fmi3Version; }

/* The resource folder without its trailing separators. */
static void folder_of(fmi3String resourcePath, char *folder, size_t n)
{
    snprintf(folder, n, "%s", resourcePath != NULL ? resourcePath : "");
    size_t j = strlen(folder);
    while (j > 1 && folder[j - 1] == '/')
        folder[--j] = '\0';
}

fmi3Instance fmi3InstantiateCoSimulation(
    fmi3String name, fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3Boolean eventModeUsed, fmi3Boolean earlyReturnAllowed,
    const fmi3ValueReference requiredIntermediateVariables[],
    size_t nRequiredIntermediateVariables, fmi3InstanceEnvironment env,
    fmi3LogMessageCallback logMessage, fmi3IntermediateUpdateCallback intermediateUpdate)
{
    (void)earlyReturnAllowed; /* the FMU never returns early */
    (void)requiredIntermediateVariables;
    (void)nRequiredIntermediateVariables;
    (void)intermediateUpdate; /* it has no intermediate variables */
    char folder[4096], expected[128];
    folder_of(resourcePath, folder, sizeof folder);
    read_line(folder, "guid.txt", expected, sizeof expected);
    if (expected[0] != '\0' && (token == NULL || strcmp(token, expected) != 0)) {
        tell(logMessage, env, fmi3Error,
             "fmi3InstantiateCoSimulation: instantiation token %s is not this FMU's, %s",
             token != NULL ? token : "(null)", expected);
        return NULL;
    }
    if (eventModeUsed) {
        tell(logMessage, env, fmi3Error, "fmi3InstantiateCoSimulation: this FMU has no event "
                                         "mode (providesEventMode is false): eventModeUsed "
                                         "must be false");
        return NULL;
    }
    pthread_mutex_lock(&load_lock);
    if (inner_lib == NULL)
        load_inner();
    if (inner_lib == NULL) {
        pthread_mutex_unlock(&load_lock);
        tell(logMessage, env, fmi3Error, "fmi3InstantiateCoSimulation: %s", load_error);
        return NULL;
    }
    instances++;
    pthread_mutex_unlock(&load_lock);
    char why[16384];
    if (!slave_imports(folder, why, sizeof why)) {
        tell(logMessage, env, fmi3Error, "fmi3InstantiateCoSimulation: %s", why);
        release_inner();
        return NULL;
    }
    Wrap3 *w = (Wrap3 *)calloc(1, sizeof(Wrap3));
    if (w == NULL) {
        release_inner();
        return NULL;
    }
    w->host_env = env;
    w->host_log = logMessage;
    w->host_logging = loggingOn;
    read_line(folder, "slavemodule.txt", w->module, sizeof w->module);
    snprintf(w->token, sizeof w->token, "%s", token != NULL ? token : "");
    /* The inner binary runs with logging on: the shim filters (wrap_logger). */
    w->inner = p_fmi3InstantiateCoSimulation(name, token, resourcePath, visible, fmi3True,
                                             fmi3False, fmi3False, NULL, 0, w, wrap_logger,
                                             NULL);
    if (w->inner == NULL) {
        free(w);
        release_inner();
        return NULL;
    }
    add_live(w);
    if (loggingOn)
        say(w, fmi3OK, "running on %s", python_used);
    return w;
}

fmi3Instance fmi3InstantiateModelExchange(fmi3String name, fmi3String token,
                                          fmi3String resourcePath, fmi3Boolean visible,
                                          fmi3Boolean loggingOn, fmi3InstanceEnvironment env,
                                          fmi3LogMessageCallback logMessage)
{
    (void)name, (void)token, (void)resourcePath, (void)visible, (void)loggingOn;
    tell(logMessage, env, fmi3Error, "fmi3InstantiateModelExchange: this FMU supports "
                                     "co-simulation only (fmi3InstantiateCoSimulation)");
    return NULL;
}

fmi3Instance fmi3InstantiateScheduledExecution(
    fmi3String name, fmi3String token, fmi3String resourcePath, fmi3Boolean visible,
    fmi3Boolean loggingOn, fmi3InstanceEnvironment env, fmi3LogMessageCallback logMessage,
    fmi3ClockUpdateCallback clockUpdate, fmi3LockPreemptionCallback lockPreemption,
    fmi3UnlockPreemptionCallback unlockPreemption)
{
    (void)name, (void)token, (void)resourcePath, (void)visible, (void)loggingOn;
    (void)clockUpdate, (void)lockPreemption, (void)unlockPreemption;
    tell(logMessage, env, fmi3Error, "fmi3InstantiateScheduledExecution: this FMU supports "
                                     "co-simulation only (fmi3InstantiateCoSimulation)");
    return NULL;
}

static void drop_state(Wrap3 *w, ShimState *st);

void fmi3FreeInstance(fmi3Instance c)
{
    Wrap3 *w = (Wrap3 *)c;
    if (w == NULL || !unlink_live(w)) /* freed already, or not ours: nothing to touch */
        return;
    while (w->states != NULL) /* the states the host left: the instance's to free */
        drop_state(w, w->states);
    if (!w->inner_spent) /* else its C++ object is left: a few bytes, no Python reference */
        p_fmi3FreeInstance(w->inner);
    free(w);
    release_inner();
}

fmi3Status fmi3SetDebugLogging(fmi3Instance c, fmi3Boolean on, size_t n,
                               const fmi3String categories[])
{
    GUARD(c)
    (void)n, (void)categories;
    w->host_logging = on;
    /* The inner binary logs every category: it drops what a category list leaves out,
     * errors too, and the shim needs every error to answer fmi3Error. */
    return from_inner(w, p_fmi3SetDebugLogging(w->inner, fmi3True, 0, NULL));
}

fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean tolDef, fmi3Float64 tol,
                                       fmi3Float64 start, fmi3Boolean stopDef,
                                       fmi3Float64 stop)
{
    GUARD(c)
    IN_PHASE("fmi3EnterInitializationMode", PHASE_INSTANTIATED)
    if (!isfinite(start)) {
        say(w, fmi3Error, "fmi3EnterInitializationMode refused: startTime %g s is not "
                          "finite", start);
        return fmi3Error;
    }
    fmi3Status s = from_inner(
        w, p_fmi3EnterInitializationMode(w->inner, tolDef, tol, start, stopDef, stop));
    if (s <= fmi3Warning) {
        w->phase = PHASE_INITIALIZING;
        w->have_time = 1;
        w->next_time = start;
    }
    return s;
}

fmi3Status fmi3ExitInitializationMode(fmi3Instance c)
{
    GUARD(c)
    IN_PHASE("fmi3ExitInitializationMode", PHASE_INITIALIZING)
    fmi3Status s = from_inner(w, p_fmi3ExitInitializationMode(w->inner));
    if (s <= fmi3Warning)
        w->phase = PHASE_STEPPING;
    return s;
}

fmi3Status fmi3Terminate(fmi3Instance c)
{
    GUARD(c)
    IN_PHASE("fmi3Terminate", PHASE_STEPPING)
    fmi3Status s = from_inner(w, p_fmi3Terminate(w->inner));
    if (s <= fmi3Warning)
        w->phase = PHASE_TERMINATED;
    return s;
}

fmi3Status fmi3Reset(fmi3Instance c)
{
    GUARD(c)
    fmi3Status s = from_inner(w, p_fmi3Reset(w->inner));
    if (s <= fmi3Warning)
        w->phase = w->have_time = 0; /* PHASE_INSTANTIATED */
    return s;
}

/* The typed getters and setters of the types pythonfmu3 has; a set after termination is
 * out of order. */
#define GETTER(name, ctype)                                                                \
    fmi3Status name(fmi3Instance c, const fmi3ValueReference vr[], size_t n, ctype v[],    \
                    size_t nv)                                                             \
    {                                                                                      \
        GUARD(c)                                                                           \
        return from_inner(w, p_##name(w->inner, vr, n, v, nv));                            \
    }
#define SETTER(name, ctype)                                                                \
    fmi3Status name(fmi3Instance c, const fmi3ValueReference vr[], size_t n,               \
                    const ctype v[], size_t nv)                                            \
    {                                                                                      \
        GUARD(c)                                                                           \
        NOT_TERMINATED(#name)                                                              \
        return from_inner(w, p_##name(w->inner, vr, n, v, nv));                            \
    }
GETTER(fmi3GetFloat64, fmi3Float64)
GETTER(fmi3GetInt32, fmi3Int32)
GETTER(fmi3GetInt64, fmi3Int64)
GETTER(fmi3GetUInt64, fmi3UInt64)
GETTER(fmi3GetBoolean, fmi3Boolean)
GETTER(fmi3GetString, fmi3String)
SETTER(fmi3SetFloat64, fmi3Float64)
SETTER(fmi3SetInt32, fmi3Int32)
SETTER(fmi3SetInt64, fmi3Int64)
SETTER(fmi3SetUInt64, fmi3UInt64)
SETTER(fmi3SetBoolean, fmi3Boolean)
SETTER(fmi3SetString, fmi3String)

fmi3Status fmi3DoStep(fmi3Instance c, fmi3Float64 t, fmi3Float64 h, fmi3Boolean noSet,
                      fmi3Boolean *eventHandlingNeeded, fmi3Boolean *terminateSimulation,
                      fmi3Boolean *earlyReturn, fmi3Float64 *lastSuccessfulTime)
{
    GUARD(c)
    IN_PHASE("fmi3DoStep", PHASE_STEPPING)
    char why[160];
    if (step_refused(w->have_time, w->next_time, t, h, why, sizeof why)) {
        say(w, fmi3Error, "fmi3DoStep refused: %s", why);
        return fmi3Error;
    }
    fmi3Boolean event = fmi3False, stop = fmi3False, early = fmi3False;
    fmi3Float64 last = t;
    fmi3Status s = from_inner(w, p_fmi3DoStep(w->inner, t, h, noSet, &event, &stop, &early,
                                              &last));
    if (eventHandlingNeeded != NULL)
        *eventHandlingNeeded = fmi3False; /* no event mode */
    if (terminateSimulation != NULL)
        *terminateSimulation = stop;
    if (earlyReturn != NULL)
        *earlyReturn = fmi3False; /* never early */
    if (lastSuccessfulTime != NULL)
        *lastSuccessfulTime = s <= fmi3Warning ? t + h : t;
    if (s <= fmi3Warning) {
        w->have_time = 1;
        w->next_time = t + h;
    }
    return s;
}

/* An FMU state: the slave's and the shim's own clock and phase, which a restored state
 * brings back with it; serialized as a header (a magic naming the format, the FMU's
 * instantiation token, the clock) before the slave's document, data only
 * (paramspec/fmu_state.py): a state travels as a file, so reading one checks all of it
 * and never runs code. Each instance keeps the states it gave out (shim_common.h). */
typedef struct {
    char magic[8];
    char token[64]; /* NUL-padded */
    double next_time;
    int32_t have_time, phase;
} StateHeader;
static const char STATE_MAGIC[8] = "rovfmu3s";

/* Free the state `st` of `w`, the inner binary's with it. */
static void drop_state(Wrap3 *w, ShimState *st)
{
    unlink_state(&w->states, st);
    if (st->inner != NULL && !w->inner_spent)
        p_fmi3FreeFMUState(w->inner, &st->inner);
    free(st);
}

#define OWN_STATE(st, s, name)                                                             \
    ShimState *st = own_state(w->states, (s));                                            \
    if (st == NULL) {                                                                      \
        say(w, fmi3Error, "%s refused: %p is not an FMU state this instance gave out "      \
                          "(or it was freed)", name, (const void *)(s));                   \
        return fmi3Error;                                                                  \
    }

fmi3Status fmi3GetFMUState(fmi3Instance c, fmi3FMUState *s)
{
    GUARD(c)
    if (s == NULL) {
        say(w, fmi3Error, "fmi3GetFMUState refused: no place for the state");
        return fmi3Error;
    }
    ShimState *old = NULL; /* non-NULL: a state of ours to overwrite */
    if (*s != NULL && (old = own_state(w->states, *s)) == NULL) {
        say(w, fmi3Error, "fmi3GetFMUState refused: %p is not an FMU state this instance "
                          "gave out (NULL asks for a new one)", *s);
        return fmi3Error;
    }
    fmi3FMUState inner = NULL;
    fmi3Status r = from_inner(w, p_fmi3GetFMUState(w->inner, &inner));
    if (r > fmi3Warning) { /* the slave refused (logged why): no state for the host */
        if (inner != NULL && !w->inner_spent)
            p_fmi3FreeFMUState(w->inner, &inner);
        return r;
    }
    if (old != NULL) {
        if (old->inner != NULL)
            p_fmi3FreeFMUState(w->inner, &old->inner);
        old->inner = inner;
        old->have_time = w->have_time;
        old->phase = w->phase;
        old->next_time = w->next_time;
        return r;
    }
    ShimState *st = new_state(&w->states, inner, w->have_time, w->phase, w->next_time);
    if (st == NULL) {
        p_fmi3FreeFMUState(w->inner, &inner);
        return fmi3Error;
    }
    *s = st;
    return r;
}

fmi3Status fmi3SetFMUState(fmi3Instance c, fmi3FMUState s)
{
    GUARD(c)
    OWN_STATE(st, s, "fmi3SetFMUState")
    fmi3Status r = from_inner(w, p_fmi3SetFMUState(w->inner, st->inner));
    if (r <= fmi3Warning) {
        w->have_time = st->have_time;
        w->phase = st->phase;
        w->next_time = st->next_time;
    }
    return r;
}

fmi3Status fmi3FreeFMUState(fmi3Instance c, fmi3FMUState *s)
{
    GUARD(c)
    if (s == NULL || *s == NULL)
        return fmi3OK;
    OWN_STATE(st, *s, "fmi3FreeFMUState")
    drop_state(w, st);
    *s = NULL;
    return from_inner(w, fmi3OK);
}

fmi3Status fmi3SerializedFMUStateSize(fmi3Instance c, fmi3FMUState s, size_t *size)
{
    GUARD(c)
    OWN_STATE(st, s, "fmi3SerializedFMUStateSize")
    if (size == NULL) {
        say(w, fmi3Error, "fmi3SerializedFMUStateSize refused: no place for the size");
        return fmi3Error;
    }
    size_t n = 0;
    fmi3Status r = from_inner(w, p_fmi3SerializedFMUStateSize(w->inner, st->inner, &n));
    *size = n + sizeof(StateHeader);
    return r;
}

fmi3Status fmi3SerializeFMUState(fmi3Instance c, fmi3FMUState s, fmi3Byte b[], size_t size)
{
    GUARD(c)
    OWN_STATE(st, s, "fmi3SerializeFMUState")
    size_t n = 0;
    fmi3Status r = from_inner(w, p_fmi3SerializedFMUStateSize(w->inner, st->inner, &n));
    if (r > fmi3Warning)
        return r;
    /* pythonfmu3's binary copies as many bytes as it is told: never more than it has. */
    if (b == NULL || size < n + sizeof(StateHeader)) {
        say(w, fmi3Error, "fmi3SerializeFMUState refused: a buffer of %zu bytes for a state "
                          "of %zu (fmi3SerializedFMUStateSize gives the size)", size,
            n + sizeof(StateHeader));
        return fmi3Error;
    }
    StateHeader h;
    memset(&h, 0, sizeof h);
    memcpy(h.magic, STATE_MAGIC, sizeof h.magic);
    memcpy(h.token, w->token, strnlen(w->token, sizeof h.token));
    h.next_time = st->next_time;
    h.have_time = st->have_time;
    h.phase = st->phase;
    memcpy(b, &h, sizeof h);
    return from_inner(w, p_fmi3SerializeFMUState(w->inner, st->inner, b + sizeof h, n));
}

fmi3Status fmi3DeserializeFMUState(fmi3Instance c, const fmi3Byte b[], size_t size,
                                   fmi3FMUState *s)
{
    GUARD(c)
    StateHeader h;
    if (b == NULL || s == NULL) {
        say(w, fmi3Error, "fmi3DeserializeFMUState refused: no bytes or no place for the "
                          "state");
        return fmi3Error;
    }
    if (size < sizeof h || memcmp(b, STATE_MAGIC, sizeof h.magic) != 0) {
        say(w, fmi3Error, "fmi3DeserializeFMUState refused: %zu bytes that are not a state "
                          "this FMU serialized (a state starts with %zu bytes of header, "
                          "\"rovfmu3s\" first)", size, sizeof h);
        return fmi3Error;
    }
    memcpy(&h, b, sizeof h);
    char token[sizeof h.token + 1];
    memcpy(token, h.token, sizeof h.token);
    token[sizeof h.token] = '\0';
    if (strcmp(token, w->token) != 0) {
        say(w, fmi3Error, "fmi3DeserializeFMUState refused: the state is of the FMU with "
                          "instantiation token %s, not of this one (%s)", token, w->token);
        return fmi3Error;
    }
    if (h.phase < 0 || h.phase >= PHASES || (h.have_time != 0 && h.have_time != 1)
        || !isfinite(h.next_time)) {
        say(w, fmi3Error, "fmi3DeserializeFMUState refused: its header is damaged (phase "
                          "%d, clock %g s)", (int)h.phase, h.next_time);
        return fmi3Error;
    }
    char why[4096];
    if (state_refused(w->module, (const char *)b + sizeof h, size - sizeof h, why,
                      sizeof why)) {
        say(w, fmi3Error, "fmi3DeserializeFMUState refused: %s", why);
        return fmi3Error;
    }
    fmi3FMUState inner = NULL;
    fmi3Status r = from_inner(w, p_fmi3DeserializeFMUState(w->inner, b + sizeof h,
                                                           size - sizeof h, &inner));
    if (r > fmi3Warning) {
        if (inner != NULL && !w->inner_spent)
            p_fmi3FreeFMUState(w->inner, &inner);
        return r;
    }
    ShimState *st = new_state(&w->states, inner, h.have_time, h.phase, h.next_time);
    if (st == NULL) {
        p_fmi3FreeFMUState(w->inner, &inner);
        return fmi3Error;
    }
    *s = st;
    return r;
}

/* What the FMU does not offer: an error with a message, never fmi3OK. */
#define UNSUPPORTED(name, params)                                                          \
    fmi3Status name params                                                                 \
    {                                                                                      \
        GUARD(instance)                                                                    \
        say(w, fmi3Error, "%s is not supported by this FMU (FMI 3.0 co-simulation without " \
                          "event mode; Float64, Int32, Int64, UInt64, Boolean and String "   \
                          "variables)", #name);                                            \
        return fmi3Error;                                                                  \
    }
UNSUPPORTED(fmi3GetFloat32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3Float32 values[], size_t nValues))
UNSUPPORTED(fmi3SetFloat32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Float32 values[], size_t nValues))
UNSUPPORTED(fmi3GetInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3Int8 values[], size_t nValues))
UNSUPPORTED(fmi3SetInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Int8 values[], size_t nValues))
UNSUPPORTED(fmi3GetUInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3UInt8 values[], size_t nValues))
UNSUPPORTED(fmi3SetUInt8, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3UInt8 values[], size_t nValues))
UNSUPPORTED(fmi3GetInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3Int16 values[], size_t nValues))
UNSUPPORTED(fmi3SetInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Int16 values[], size_t nValues))
UNSUPPORTED(fmi3GetUInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3UInt16 values[], size_t nValues))
UNSUPPORTED(fmi3SetUInt16, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3UInt16 values[], size_t nValues))
UNSUPPORTED(fmi3GetUInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3UInt32 values[], size_t nValues))
UNSUPPORTED(fmi3SetUInt32, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3UInt32 values[], size_t nValues))
UNSUPPORTED(fmi3GetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues))
UNSUPPORTED(fmi3SetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const size_t valueSizes[], const fmi3Binary values[], size_t
            nValues))
UNSUPPORTED(fmi3GetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3Clock values[]))
UNSUPPORTED(fmi3SetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Clock values[]))
UNSUPPORTED(fmi3GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference, size_t* nDependencies))
UNSUPPORTED(fmi3GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent, size_t
            elementIndicesOfDependent[], fmi3ValueReference independents[], size_t
            elementIndicesOfIndependents[], fmi3DependencyKind dependencyKinds[], size_t
            nDependencies))
UNSUPPORTED(fmi3GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const
            fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
            fmi3Float64 sensitivity[], size_t nSensitivity))
UNSUPPORTED(fmi3GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[], size_t nUnknowns, const
            fmi3ValueReference knowns[], size_t nKnowns, const fmi3Float64 seed[], size_t nSeed,
            fmi3Float64 sensitivity[], size_t nSensitivity))
UNSUPPORTED(fmi3EnterConfigurationMode, (fmi3Instance instance))
UNSUPPORTED(fmi3ExitConfigurationMode, (fmi3Instance instance))
UNSUPPORTED(fmi3GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3Float64 intervals[], fmi3IntervalQualifier qualifiers[]))
UNSUPPORTED(fmi3GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
            fmi3IntervalQualifier qualifiers[]))
UNSUPPORTED(fmi3GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3Float64 shifts[]))
UNSUPPORTED(fmi3GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]))
UNSUPPORTED(fmi3SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Float64 intervals[]))
UNSUPPORTED(fmi3SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]))
UNSUPPORTED(fmi3SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Float64 shifts[]))
UNSUPPORTED(fmi3SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3UInt64 counters[], const fmi3UInt64 resolutions[]))
UNSUPPORTED(fmi3EvaluateDiscreteStates, (fmi3Instance instance))
UNSUPPORTED(fmi3UpdateDiscreteStates, (fmi3Instance instance, fmi3Boolean* discreteStatesNeedUpdate, fmi3Boolean*
            terminateSimulation, fmi3Boolean* nominalsOfContinuousStatesChanged, fmi3Boolean*
            valuesOfContinuousStatesChanged, fmi3Boolean* nextEventTimeDefined, fmi3Float64*
            nextEventTime))
UNSUPPORTED(fmi3EnterContinuousTimeMode, (fmi3Instance instance))
UNSUPPORTED(fmi3CompletedIntegratorStep, (fmi3Instance instance, fmi3Boolean noSetFMUStatePriorToCurrentPoint, fmi3Boolean*
            enterEventMode, fmi3Boolean* terminateSimulation))
UNSUPPORTED(fmi3SetTime, (fmi3Instance instance, fmi3Float64 time))
UNSUPPORTED(fmi3SetContinuousStates, (fmi3Instance instance, const fmi3Float64 continuousStates[], size_t
            nContinuousStates))
UNSUPPORTED(fmi3GetContinuousStateDerivatives, (fmi3Instance instance, fmi3Float64 derivatives[], size_t nContinuousStates))
UNSUPPORTED(fmi3GetEventIndicators, (fmi3Instance instance, fmi3Float64 eventIndicators[], size_t nEventIndicators))
UNSUPPORTED(fmi3GetContinuousStates, (fmi3Instance instance, fmi3Float64 continuousStates[], size_t nContinuousStates))
UNSUPPORTED(fmi3GetNominalsOfContinuousStates, (fmi3Instance instance, fmi3Float64 nominals[], size_t nContinuousStates))
UNSUPPORTED(fmi3GetNumberOfEventIndicators, (fmi3Instance instance, size_t* nEventIndicators))
UNSUPPORTED(fmi3GetNumberOfContinuousStates, (fmi3Instance instance, size_t* nContinuousStates))
UNSUPPORTED(fmi3EnterEventMode, (fmi3Instance instance))
UNSUPPORTED(fmi3EnterStepMode, (fmi3Instance instance))
UNSUPPORTED(fmi3GetOutputDerivatives, (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t
            nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[], size_t nValues))
UNSUPPORTED(fmi3ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference, fmi3Float64 activationTime))
