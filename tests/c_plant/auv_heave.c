/* AuvHeave: the heave of a small AUV as an FMI 2.0 Co-Simulation FMU in plain C, no
 * Python inside: a plant that is not ours, for the tests of `tune --plant-fmu` and of the
 * Regulator in other people's vehicles.
 *
 *   m y'' = K_t u |u| - d_1 v - d_2 |v| v + B,   v = y'   (y up, m; u in [-1, 1])
 *
 * quadratic thrust, linear plus quadratic drag, a net buoyancy B. Its alpha_2 is in
 * closed form: 1 / (d y''/d u) = m / (2 K_t |u|), whatever y and v.
 * Integrated with RK4 in sub-steps of at most h_max (u held over a communication step).
 * Compiled with -DAUV_NO_STATE it does not offer fmi2Get/SetFMUstate. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

enum { VR_U, VR_Y, VR_V, VR_M, VR_KT, VR_D1, VR_D2, VR_B, VR_Y0, VR_V0, VR_HMAX, N_VARS };

typedef struct {
    double x[N_VARS];
    double time;
    int initialized;
    fmi2CallbackFunctions cb;
    char name[128];
} Auv;

static void say(Auv *a, fmi2Status s, const char *msg)
{
    if (a->cb.logger != NULL)
        a->cb.logger(a->cb.componentEnvironment, a->name, s, s == fmi2OK ? "logAll" : "logError",
                     msg);
}

static double accel(const Auv *a, double v)
{
    double u = a->x[VR_U];
    return (a->x[VR_KT] * u * fabs(u) - a->x[VR_D1] * v - a->x[VR_D2] * fabs(v) * v
            + a->x[VR_B]) / a->x[VR_M];
}

static void rk4(Auv *a, double h)
{
    double y = a->x[VR_Y], v = a->x[VR_V];
    double k1y = v, k1v = accel(a, v);
    double k2y = v + 0.5 * h * k1v, k2v = accel(a, v + 0.5 * h * k1v);
    double k3y = v + 0.5 * h * k2v, k3v = accel(a, v + 0.5 * h * k2v);
    double k4y = v + h * k3v, k4v = accel(a, v + h * k3v);
    a->x[VR_Y] = y + h / 6.0 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y);
    a->x[VR_V] = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
}

const char *fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
const char *fmi2GetVersion(void) { return fmi2Version; }

fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid,
                              fmi2String resources, const fmi2CallbackFunctions *cb,
                              fmi2Boolean visible, fmi2Boolean logging)
{
    (void)resources, (void)visible, (void)logging;
    if (type != fmi2CoSimulation || guid == NULL || strcmp(guid, AUV_GUID) != 0)
        return NULL;
    Auv *a = calloc(1, sizeof *a);
    if (a == NULL)
        return NULL;
    if (cb != NULL)
        a->cb = *cb;
    strncpy(a->name, name != NULL ? name : "", sizeof a->name - 1);
    double start[N_VARS] = {0.0, -5.0, 0.0, 60.0, 80.0, 10.0, 40.0, 0.0, -5.0, 0.0, 1e-3};
    memcpy(a->x, start, sizeof start);
    return a;
}

void fmi2FreeInstance(fmi2Component c) { free(c); }

fmi2Status fmi2SetDebugLogging(fmi2Component c, fmi2Boolean on, size_t n, const fmi2String k[])
{
    (void)c, (void)on, (void)n, (void)k;
    return fmi2OK;
}

fmi2Status fmi2SetupExperiment(fmi2Component c, fmi2Boolean tolDef, fmi2Real tol,
                               fmi2Real start, fmi2Boolean stopDef, fmi2Real stop)
{
    (void)tolDef, (void)tol, (void)stopDef, (void)stop;
    ((Auv *)c)->time = start;
    return fmi2OK;
}

fmi2Status fmi2EnterInitializationMode(fmi2Component c)
{
    (void)c;
    return fmi2OK;
}

fmi2Status fmi2ExitInitializationMode(fmi2Component c)
{
    Auv *a = c;
    if (!(a->x[VR_M] > 0.0 && a->x[VR_KT] > 0.0 && a->x[VR_HMAX] > 0.0)) {
        say(a, fmi2Error, "m, K_t and h_max must be > 0");
        return fmi2Error;
    }
    a->x[VR_Y] = a->x[VR_Y0];
    a->x[VR_V] = a->x[VR_V0];
    a->initialized = 1;
    return fmi2OK;
}

fmi2Status fmi2Terminate(fmi2Component c)
{
    (void)c;
    return fmi2OK;
}

fmi2Status fmi2Reset(fmi2Component c)
{
    Auv *a = c;
    fmi2CallbackFunctions cb = a->cb;
    char name[128];
    memcpy(name, a->name, sizeof name);
    double start[N_VARS] = {0.0, -5.0, 0.0, 60.0, 80.0, 10.0, 40.0, 0.0, -5.0, 0.0, 1e-3};
    memset(a, 0, sizeof *a);
    memcpy(a->x, start, sizeof start);
    a->cb = cb;
    memcpy(a->name, name, sizeof name);
    return fmi2OK;
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Real v[])
{
    Auv *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS)
            return fmi2Error;
        /* Before initialization ends the state is the one y0 and v0 set (masters read
         * it in initialization mode to initialize the regulator). */
        unsigned r = vr[i];
        if (!a->initialized && (r == VR_Y || r == VR_V))
            r = r == VR_Y ? VR_Y0 : VR_V0;
        v[i] = a->x[r];
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                       const fmi2Real v[])
{
    Auv *a = c;
    for (size_t i = 0; i < n; i++) {
        if (vr[i] >= N_VARS || vr[i] == VR_Y || vr[i] == VR_V || !isfinite(v[i]))
            return fmi2Error;
        if (vr[i] != VR_U && a->initialized)
            return fmi2Error; /* parameters are fixed once initialized */
        a->x[vr[i]] = vr[i] == VR_U ? fmax(-1.0, fmin(1.0, v[i])) : v[i];
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean noSet)
{
    Auv *a = c;
    (void)noSet;
    if (!a->initialized || !(h >= 0.0))
        return fmi2Error;
    int n = (int)ceil(h / a->x[VR_HMAX] - 1e-9);
    for (int k = 0; k < n; k++)
        rk4(a, h / n);
    a->time = t + h;
    return isfinite(a->x[VR_Y]) && isfinite(a->x[VR_V]) ? fmi2OK : fmi2Error;
}

#ifndef AUV_NO_STATE
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    Auv *copy = *s != NULL ? *s : malloc(sizeof(Auv));
    if (copy == NULL)
        return fmi2Error;
    memcpy(copy, c, sizeof(Auv));
    *s = copy;
    return fmi2OK;
}

fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    if (s == NULL)
        return fmi2Error;
    memcpy(c, s, sizeof(Auv));
    return fmi2OK;
}

fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)c;
    free(*s);
    *s = NULL;
    return fmi2OK;
}
#else
fmi2Status fmi2GetFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)c, (void)s;
    return fmi2Error;
}
fmi2Status fmi2SetFMUstate(fmi2Component c, fmi2FMUstate s)
{
    (void)c, (void)s;
    return fmi2Error;
}
fmi2Status fmi2FreeFMUstate(fmi2Component c, fmi2FMUstate *s)
{
    (void)c, (void)s;
    return fmi2Error;
}
#endif

/* Everything else this FMU does not do: an error, never a silent fmi2OK. */
fmi2Status fmi2GetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Integer v[])
{ (void)c, (void)vr, (void)n, (void)v; return n == 0 ? fmi2OK : fmi2Error; }
fmi2Status fmi2GetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2Boolean v[])
{ (void)c, (void)vr, (void)n, (void)v; return n == 0 ? fmi2OK : fmi2Error; }
fmi2Status fmi2GetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, fmi2String v[])
{ (void)c, (void)vr, (void)n, (void)v; return n == 0 ? fmi2OK : fmi2Error; }
fmi2Status fmi2SetInteger(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Integer v[])
{ (void)c, (void)vr, (void)n, (void)v; return n == 0 ? fmi2OK : fmi2Error; }
fmi2Status fmi2SetBoolean(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2Boolean v[])
{ (void)c, (void)vr, (void)n, (void)v; return n == 0 ? fmi2OK : fmi2Error; }
fmi2Status fmi2SetString(fmi2Component c, const fmi2ValueReference vr[], size_t n, const fmi2String v[])
{ (void)c, (void)vr, (void)n, (void)v; return n == 0 ? fmi2OK : fmi2Error; }
fmi2Status fmi2SerializedFMUstateSize(fmi2Component c, fmi2FMUstate s, size_t *n)
{ (void)c, (void)s, (void)n; return fmi2Error; }
fmi2Status fmi2SerializeFMUstate(fmi2Component c, fmi2FMUstate s, fmi2Byte b[], size_t n)
{ (void)c, (void)s, (void)b, (void)n; return fmi2Error; }
fmi2Status fmi2DeSerializeFMUstate(fmi2Component c, const fmi2Byte b[], size_t n, fmi2FMUstate *s)
{ (void)c, (void)b, (void)n, (void)s; return fmi2Error; }
fmi2Status fmi2GetDirectionalDerivative(fmi2Component c, const fmi2ValueReference u[], size_t nu,
                                        const fmi2ValueReference z[], size_t nz,
                                        const fmi2Real dv[], fmi2Real dz[])
{ (void)c, (void)u, (void)nu, (void)z, (void)nz, (void)dv, (void)dz; return fmi2Error; }
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                       const fmi2Integer o[], const fmi2Real v[])
{ (void)c, (void)vr, (void)n, (void)o, (void)v; return fmi2Error; }
fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                        const fmi2Integer o[], fmi2Real v[])
{ (void)c, (void)vr, (void)n, (void)o, (void)v; return fmi2Error; }
fmi2Status fmi2CancelStep(fmi2Component c) { (void)c; return fmi2Error; }
fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind k, fmi2Status *v)
{ (void)c, (void)k, (void)v; return fmi2Error; }
fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind k, fmi2Real *v)
{ Auv *a = c; if (k != fmi2LastSuccessfulTime) return fmi2Error; *v = a->time; return fmi2OK; }
fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind k, fmi2Integer *v)
{ (void)c, (void)k, (void)v; return fmi2Error; }
fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind k, fmi2Boolean *v)
{ (void)c, (void)k, (void)v; return fmi2Error; }
fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind k, fmi2String *v)
{ (void)c, (void)k, (void)v; return fmi2Error; }
