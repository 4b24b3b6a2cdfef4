/*
 * A plain C co-simulation host, for tests: loads a regulator FMU and a plant FMU (already
 * extracted) with dlopen, nothing preloaded, and runs the closed loop of the step task
 * (paper eq. 22) with Gauss-Seidel coupling, regulator first, writing time,y to a CSV.
 *
 * usage: cosim_host REG_DIR REG_ID PLANT_DIR PLANT_ID VR_YG VR_Y VR_U VR_PU VR_PY
 *                   DURATION DT OUT.csv
 * Value references come from the caller, who looks them up by name.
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
    f->c = f->instantiate(instance, fmi2CoSimulation, guid, uri, &callbacks, fmi2False, fmi2False);
    if (f->c == NULL) {
        fprintf(stderr, "fmi2Instantiate %s failed\n", id);
        exit(4);
    }
    if (f->setup(f->c, fmi2False, 0.0, 0.0, fmi2False, 0.0) > fmi2Warning ||
        f->enterInit(f->c) > fmi2Warning || f->exitInit(f->c) > fmi2Warning) {
        fprintf(stderr, "initialization of %s failed\n", id);
        exit(4);
    }
}

#define CHECK(call)                                                                          \
    if ((call) > fmi2Warning) {                                                              \
        fprintf(stderr, "%s failed at step %ld\n", #call, k);                                \
        return 5;                                                                            \
    }

int main(int argc, char **argv)
{
    if (argc != 13) {
        fprintf(stderr, "usage: see the source\n");
        return 2;
    }
    Fmu reg, plant;
    load(&reg, argv[1], argv[2], "regulator");
    load(&plant, argv[3], argv[4], "plant");
    fmi2ValueReference reg_in[2] = {(fmi2ValueReference)atol(argv[5]), (fmi2ValueReference)atol(argv[6])};
    fmi2ValueReference reg_u = (fmi2ValueReference)atol(argv[7]);
    fmi2ValueReference pl_u = (fmi2ValueReference)atol(argv[8]);
    fmi2ValueReference pl_y = (fmi2ValueReference)atol(argv[9]);
    double duration = atof(argv[10]), dt = atof(argv[11]);
    FILE *out = fopen(argv[12], "w");
    if (out == NULL)
        return 2;
    fprintf(out, "time,y,u\n");
    long n = lround(duration / dt), k = 0;
    double y, u, in[2];
    CHECK(plant.getReal(plant.c, &pl_y, 1, &y));
    for (k = 0; k <= n; k++) {
        double t = k * dt;
        double s = sin(2.0 * M_PI * 0.02 * t);
        in[0] = -10.0 + 2.5 * ((s > 0.0) - (s < 0.0)); /* eq. (22), phi = 0 */
        in[1] = y;
        CHECK(reg.setReal(reg.c, reg_in, 2, in));
        CHECK(reg.getReal(reg.c, &reg_u, 1, &u));
        CHECK(plant.setReal(plant.c, &pl_u, 1, &u));
        fprintf(out, "%.17g,%.17g,%.17g\n", t, y, u);
        if (k == n)
            break;
        CHECK(plant.doStep(plant.c, t, dt, fmi2True));
        CHECK(reg.doStep(reg.c, t, dt, fmi2True));
        CHECK(plant.getReal(plant.c, &pl_y, 1, &y));
    }
    fclose(out);
    reg.terminate(reg.c);
    plant.terminate(plant.c);
    reg.freeInstance(reg.c);
    plant.freeInstance(plant.c);
    return 0;
}
