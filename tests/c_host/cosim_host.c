/*
 * A plain C co-simulation host, for tests: loads a regulator FMU and a plant FMU (already
 * extracted) with dlopen, nothing preloaded, and runs the closed loop of the step task
 * (paper eq. 22) with Gauss-Seidel coupling, regulator first, writing time,y to a CSV.
 *
 * usage: see main(). Value references come from the caller, who looks them up by name.
 */
#include <dlfcn.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"

typedef struct {
    void *lib;
    fmi2Component c;
    fmi2InstantiateTYPE *instantiate;
    fmi2FreeInstanceTYPE *freeInstance;
    fmi2SetupExperimentTYPE *setup;
    fmi2EnterInitializationModeTYPE *enterInit;
    fmi2ExitInitializationModeTYPE *exitInit;
    fmi2TerminateTYPE *terminate;
    fmi2SetRealTYPE *setReal;
    fmi2GetRealTYPE *getReal;
    fmi2DoStepTYPE *doStep;
} Fmu;

static void logger(fmi2ComponentEnvironment env, fmi2String name, fmi2Status status,
                   fmi2String category, fmi2String message, ...)
{
    va_list args;
    (void)env;
    va_start(args, message);
    fprintf(stderr, "[%s %d %s] ", name, (int)status, category);
    vfprintf(stderr, message, args);
    fprintf(stderr, "\n");
    va_end(args);
}

static const fmi2CallbackFunctions callbacks = {logger, calloc, free, NULL, NULL};

static void *sym(void *lib, const char *name)
{
    void *p = dlsym(lib, name);
    if (p == NULL) {
        fprintf(stderr, "missing %s\n", name);
        exit(3);
    }
    return p;
}

/* The GUID of the extracted FMU in dir, from its model description (a host must pass it). */
static void read_guid(const char *dir, char *guid, size_t n)
{
    char path[4096], xml[8192];
    snprintf(path, sizeof path, "%s/modelDescription.xml", dir);
    FILE *fh = fopen(path, "r");
    size_t len = fh != NULL ? fread(xml, 1, sizeof xml - 1, fh) : 0;
    if (fh != NULL)
        fclose(fh);
    xml[len] = '\0';
    const char *start = strstr(xml, "guid=\"");
    const char *end = start != NULL ? strchr(start + 6, '"') : NULL;
    if (end == NULL || (size_t)(end - start - 6) >= n) {
        fprintf(stderr, "no guid in %s\n", path);
        exit(3);
    }
    snprintf(guid, n, "%.*s", (int)(end - start - 6), start + 6);
}

/* The parameters of $COSIM_HOST_SET_<instance> ("VR=VALUE,VR=VALUE"), set in
 * initialization mode. */
static fmi2Status set_parameters(Fmu *f, const char *instance)
{
    char name[256];
    snprintf(name, sizeof name, "COSIM_HOST_SET_%s", instance);
    const char *p = getenv(name);
    while (p != NULL && *p != '\0') {
        char *end;
        fmi2ValueReference vr = (fmi2ValueReference)strtoul(p, &end, 10);
        if (*end != '=')
            return fmi2Error;
        double value = strtod(end + 1, &end);
        fmi2Status s = f->setReal(f->c, &vr, 1, &value);
        if (s > fmi2Warning)
            return s;
        p = *end == ',' ? end + 1 : end;
    }
    return fmi2OK;
}

static void load(Fmu *f, const char *dir, const char *id, const char *instance)
{
    char path[4096], uri[4096], guid[128];
    snprintf(path, sizeof path, "%s/binaries/linux64/%s.so", dir, id);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (f->lib == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        exit(3);
    }
    f->instantiate = (fmi2InstantiateTYPE *)sym(f->lib, "fmi2Instantiate");
    f->freeInstance = (fmi2FreeInstanceTYPE *)sym(f->lib, "fmi2FreeInstance");
    f->setup = (fmi2SetupExperimentTYPE *)sym(f->lib, "fmi2SetupExperiment");
    f->enterInit = (fmi2EnterInitializationModeTYPE *)sym(f->lib, "fmi2EnterInitializationMode");
    f->exitInit = (fmi2ExitInitializationModeTYPE *)sym(f->lib, "fmi2ExitInitializationMode");
    f->terminate = (fmi2TerminateTYPE *)sym(f->lib, "fmi2Terminate");
    f->setReal = (fmi2SetRealTYPE *)sym(f->lib, "fmi2SetReal");
    f->getReal = (fmi2GetRealTYPE *)sym(f->lib, "fmi2GetReal");
    f->doStep = (fmi2DoStepTYPE *)sym(f->lib, "fmi2DoStep");
    snprintf(uri, sizeof uri, "file://%s/resources", dir);
    read_guid(dir, guid, sizeof guid);
    f->c = f->instantiate(instance, fmi2CoSimulation, guid, uri, &callbacks, fmi2False,
                          getenv("COSIM_HOST_LOG") != NULL); /* loggingOn */
    if (f->c == NULL) {
        fprintf(stderr, "fmi2Instantiate %s failed\n", id);
        exit(4);
    }
    if (f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        f->enterInit(f->c) > fmi2Warning || set_parameters(f, instance) > fmi2Warning ||
        f->exitInit(f->c) > fmi2Warning) {
        fprintf(stderr, "initialization of %s failed\n", id);
        exit(4);
    }
}

#define CHECK(call)                                                                          \
    if ((call) > fmi2Warning) {                                                              \
        fprintf(stderr, "%s failed at step %ld\n", #call, k);                                \
        return 5;                                                                            \
    }

static void unload(Fmu *f)
{
    f->terminate(f->c);
    f->freeInstance(f->c);
    if (dlclose(f->lib) != 0) {
        fprintf(stderr, "dlclose: %s\n", dlerror());
        exit(3);
    }
}

/* One closed-loop run, FMUs loaded at its start and unloaded at its end. */
static int run(char **argv, const char *reg2_dir, const char *csv)
{
    Fmu reg, plant, reg2;
    load(&reg, argv[1], argv[2], "regulator");
    if (reg2_dir != NULL)
        load(&reg2, reg2_dir, argv[2], "regulator2");
    load(&plant, argv[3], argv[4], "plant");
    fmi2ValueReference reg_in[2] = {(fmi2ValueReference)atol(argv[5]), (fmi2ValueReference)atol(argv[6])};
    fmi2ValueReference reg_u = (fmi2ValueReference)atol(argv[7]);
    fmi2ValueReference pl_u = (fmi2ValueReference)atol(argv[8]);
    fmi2ValueReference pl_y = (fmi2ValueReference)atol(argv[9]);
    double duration = atof(argv[10]), dt = atof(argv[11]);
    FILE *out = fopen(csv, "w");
    if (out == NULL)
        return 2;
    fprintf(out, reg2_dir != NULL ? "time,y,u,u2\n" : "time,y,u\n");
    long n = lround(duration / dt), k = 0;
    double y, u, u2 = 0.0, in[2];
    CHECK(plant.getReal(plant.c, &pl_y, 1, &y));
    for (k = 0; k <= n; k++) {
        double t = k * dt;
        double s = sin(2.0 * M_PI * 0.02 * t);
        in[0] = -10.0 + 2.5 * ((s > 0.0) - (s < 0.0)); /* eq. (22), phi = 0 */
        in[1] = y;
        CHECK(reg.setReal(reg.c, reg_in, 2, in));
        CHECK(reg.getReal(reg.c, &reg_u, 1, &u));
        if (reg2_dir != NULL) { /* the same inputs; its output is only recorded */
            CHECK(reg2.setReal(reg2.c, reg_in, 2, in));
            CHECK(reg2.getReal(reg2.c, &reg_u, 1, &u2));
        }
        CHECK(plant.setReal(plant.c, &pl_u, 1, &u));
        if (reg2_dir != NULL)
            fprintf(out, "%.17g,%.17g,%.17g,%.17g\n", t, y, u, u2);
        else
            fprintf(out, "%.17g,%.17g,%.17g\n", t, y, u);
        if (k == n)
            break;
        CHECK(plant.doStep(plant.c, t, dt, fmi2True));
        CHECK(reg.doStep(reg.c, t, dt, fmi2True));
        if (reg2_dir != NULL)
            CHECK(reg2.doStep(reg2.c, t, dt, fmi2True));
        CHECK(plant.getReal(plant.c, &pl_y, 1, &y));
    }
    fclose(out);
    unload(&reg);
    if (reg2_dir != NULL)
        unload(&reg2);
    unload(&plant);
    return 0;
}

/* usage: cosim_host REG_DIR REG_ID PLANT_DIR PLANT_ID VR_YG VR_Y VR_U VR_PU VR_PY
 *                   DURATION DT OUT.csv [RUNS [REG2_DIR]]
 * RUNS (default 1): the whole run, FMUs loaded and unloaded, repeated in this process;
 * the i-th run from the second on writes OUT.csv.i. REG2_DIR: a second build of the
 * regulator (same model identifier and value references), loaded beside the first and
 * fed the same inputs; its output is the column u2. COSIM_HOST_SET_regulator and
 * COSIM_HOST_SET_plant in the environment: Real parameters to set ("VR=VALUE,..."). */
int main(int argc, char **argv)
{
    if (argc < 13 || argc > 15) {
        fprintf(stderr, "usage: see the source\n");
        return 2;
    }
    int runs = argc > 13 ? atoi(argv[13]) : 1;
    const char *reg2_dir = argc > 14 ? argv[14] : NULL;
    for (int i = 0; i < runs; i++) {
        char csv[4096];
        if (i == 0)
            snprintf(csv, sizeof csv, "%s", argv[12]);
        else
            snprintf(csv, sizeof csv, "%s.%d", argv[12], i);
        int rc = run(argv, reg2_dir, csv);
        if (rc != 0)
            return rc;
    }
    return 0;
}
