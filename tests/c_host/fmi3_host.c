/*
 * A test host for FMI 3.0 co-simulation FMUs with no Python in it: it loads each FMU's
 * binary with dlopen, runs it on a ramp of inputs and prints its outputs, then frees the
 * instance and unloads the binary, `runs` times in one process.
 *
 *   fmi3_host RUNS STEPS FOLDER ID TOKEN [FOLDER ID TOKEN ...]
 *
 * FOLDER is an extracted FMU, ID its model identifier, TOKEN its instantiation token.
 * Each step sets y_g = -10 m and y = -10 m + 1 mm k and steps 1 ms; a line of output per
 * step: run, k, then u and u_hat of each FMU in turn (%.17g). Exit 1 with a message on
 * any call that is not fmi3OK.
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi3Functions.h"

typedef struct {
    void *lib;
    fmi3Instance c;
    fmi3InstantiateCoSimulationTYPE *instantiate;
    fmi3FreeInstanceTYPE *free_instance;
    fmi3EnterInitializationModeTYPE *enter;
    fmi3ExitInitializationModeTYPE *exit_init;
    fmi3SetFloat64TYPE *set;
    fmi3GetFloat64TYPE *get;
    fmi3DoStepTYPE *step;
    fmi3TerminateTYPE *terminate;
    fmi3ValueReference vr_y_g, vr_y, vr_u, vr_u_hat;
} Fmu;

static void logger(fmi3InstanceEnvironment env, fmi3Status status, fmi3String category,
                   fmi3String message)
{
    fprintf(stderr, "[%s] %d %s: %s\n", (const char *)env, (int)status, category, message);
}

static void check(fmi3Status s, const char *what)
{
    if (s != fmi3OK) {
        fprintf(stderr, "%s returned %d\n", what, (int)s);
        exit(1);
    }
}

static void *need(void *lib, const char *name)
{
    void *f = dlsym(lib, name);
    if (f == NULL) {
        fprintf(stderr, "no %s\n", name);
        exit(1);
    }
    return f;
}

static void open_fmu(Fmu *f, const char *folder, const char *id, const char *token)
{
    char path[4096], resources[4096];
    snprintf(path, sizeof path, "%s/binaries/x86_64-linux/%s.so", folder, id);
    snprintf(resources, sizeof resources, "%s/resources/", folder);
    f->lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (f->lib == NULL) {
        fprintf(stderr, "dlopen %s: %s\n", path, dlerror());
        exit(1);
    }
    f->instantiate = need(f->lib, "fmi3InstantiateCoSimulation");
    f->free_instance = need(f->lib, "fmi3FreeInstance");
    f->enter = need(f->lib, "fmi3EnterInitializationMode");
    f->exit_init = need(f->lib, "fmi3ExitInitializationMode");
    f->set = need(f->lib, "fmi3SetFloat64");
    f->get = need(f->lib, "fmi3GetFloat64");
    f->step = need(f->lib, "fmi3DoStep");
    f->terminate = need(f->lib, "fmi3Terminate");
    f->c = f->instantiate(id, token, resources, fmi3False, fmi3False, fmi3False, fmi3False,
                          NULL, 0, (fmi3InstanceEnvironment)id, logger, NULL);
    if (f->c == NULL) {
        fprintf(stderr, "fmi3InstantiateCoSimulation of %s returned NULL\n", id);
        exit(1);
    }
    /* Regulator3.fmu's value references (its model description, checked by the test). */
    f->vr_y_g = 14, f->vr_y = 15, f->vr_u = 16, f->vr_u_hat = 17;
    check(f->enter(f->c, fmi3False, 0.0, 0.0, fmi3False, 0.0), "fmi3EnterInitializationMode");
    check(f->exit_init(f->c), "fmi3ExitInitializationMode");
}

static void close_fmu(Fmu *f)
{
    check(f->terminate(f->c), "fmi3Terminate");
    f->free_instance(f->c);
    dlclose(f->lib);
}

int main(int argc, char **argv)
{
    if (argc < 6 || (argc - 3) % 3 != 0) {
        fprintf(stderr, "usage: fmi3_host RUNS STEPS FOLDER ID TOKEN [FOLDER ID TOKEN ...]\n");
        return 2;
    }
    int runs = atoi(argv[1]), steps = atoi(argv[2]), n = (argc - 3) / 3;
    Fmu *fmus = calloc((size_t)n, sizeof(Fmu));
    for (int run = 0; run < runs; run++) {
        for (int i = 0; i < n; i++)
            open_fmu(&fmus[i], argv[3 + 3 * i], argv[4 + 3 * i], argv[5 + 3 * i]);
        for (int k = 0; k < steps; k++) {
            double in[2] = {-10.0, -10.0 + 1e-3 * k}, out[2];
            printf("%d,%d", run, k);
            for (int i = 0; i < n; i++) {
                Fmu *f = &fmus[i];
                fmi3ValueReference ins[2] = {f->vr_y_g, f->vr_y}, outs[2] = {f->vr_u, f->vr_u_hat};
                check(f->set(f->c, ins, 2, in, 2), "fmi3SetFloat64");
                check(f->get(f->c, outs, 2, out, 2), "fmi3GetFloat64");
                printf(",%.17g,%.17g", out[0], out[1]);
                fmi3Boolean event, stop, early;
                fmi3Float64 last;
                check(f->step(f->c, 1e-3 * k, 1e-3, fmi3True, &event, &stop, &early, &last),
                      "fmi3DoStep");
            }
            printf("\n");
        }
        for (int i = 0; i < n; i++)
            close_fmu(&fmus[i]);
    }
    free(fmus);
    return 0;
}
