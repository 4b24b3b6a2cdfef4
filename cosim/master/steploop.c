/*
 * The master's hot loop in C: steps a regulator FMU and a plant FMU through a block of
 * communication points, exactly as cosim/master/loop.py describes it, and records each
 * step into buffers Python owns. Python (cosim.master.loop) wires the value references,
 * evaluates the task and the measurement noise for the block, and writes what the block
 * recorded; the FMUs are called through the function pointers fmpy loaded.
 *
 * Compiled on first use (cosim/master/native.py); no Python API here: the FMUs' own
 * Python (our shim's fast path) takes the interpreter's lock per call, as any C host's
 * FMU calls do.
 */
#include <math.h>
#include <stddef.h>

typedef int (*SetReal)(void *, const unsigned *, size_t, const double *);
typedef int (*GetReal)(void *, const unsigned *, size_t, double *);
typedef int (*GetBoolean)(void *, const unsigned *, size_t, int *);
typedef int (*DoStep)(void *, double, double, int);

#define WARNING 1 /* fmi2Warning: a status above it ends the run */

/* One run's wiring (fields mirror cosim.master.loop._Spec, in order). */
typedef struct {
    void *rc, *pc;
    SetReal r_set, p_set;
    GetReal r_get, p_get;
    GetBoolean r_getb, p_getb;
    DoStep r_step, p_step;
    const unsigned *reg_in;
    double *reg_in_val;
    long n_in, i_v, i_rate, i_acc; /* -1: the input is absent */
    const unsigned *reg_out, *reg_u_vr;
    double *reg_out_val;
    long n_reg;
    const unsigned *sat_vr; /* NULL: absent */
    int *sat_val;
    const unsigned *pl_in;
    double *pl_in_val;
    const unsigned *pl_state_vr, *pl_y_vr;
    double *pl_state_val;
    long n_pl, n_pl_y;
    const unsigned *fp_vr; /* NULL: absent */
    double *fp_val;
    const unsigned *ovl_vr; /* NULL: absent */
    int *ovl_val;
    const long *reg_cols, *pl_cols; /* a row's column of each output value */
    long n_cols, c_time, c_yg, c_sat, c_fp, c_ym;
    double t0, dt;
    long n, m, jacobi;
    const volatile int *stop; /* non-zero: a stop signal arrived */
} Spec;

/* One block: steps k0 .. k_end - 1 (fields mirror cosim.master.loop._Block). */
typedef struct {
    long k0, k_end;
    const double *y_g, *noise, *rate, *acc; /* per step of the block; NULL: not needed */
    double *rows, *step_yg, *step_y, *step_sat, *step_u; /* out */
    long k;      /* out: the step the block ended at (k_end, or where it stopped) */
    long i, j;   /* out: steps and rows recorded */
    long failed; /* out: 0, or which call failed (LoopFailure in loop.py) */
    long status; /* out: that call's status */
} Block;

enum { OK, R_SET, R_GET, R_GETB, P_SET, P_GET_FP, P_STEP, P_OVERLOAD, R_STEP, P_GET, STOPPED,
       P_GET_0, R_SET_0 };

/* The regulator's inputs at step k (index x in the block). */
static void fill_inputs(const Spec *s, const Block *b, long x)
{
    s->reg_in_val[0] = b->y_g[x];
    s->reg_in_val[1] = b->noise != NULL ? s->pl_state_val[0] + b->noise[x] : s->pl_state_val[0];
    if (s->i_v >= 0)
        s->reg_in_val[s->i_v] = s->pl_state_val[1];
    if (s->i_rate >= 0)
        s->reg_in_val[s->i_rate] = b->rate[x];
    if (s->i_acc >= 0)
        s->reg_in_val[s->i_acc] = b->acc[x];
}

#define CALL(what, expr)                                                                   \
    do {                                                                                   \
        int st_ = (expr);                                                                  \
        if (st_ > WARNING) {                                                               \
            b->failed = what;                                                              \
            b->status = st_;                                                               \
            b->k = k;                                                                      \
            return;                                                                        \
        }                                                                                  \
    } while (0)

void run_block(const Spec *s, Block *b)
{
    b->i = b->j = b->failed = b->status = 0;
    long k = b->k0;
    if (k == 0) { /* the plant's initial outputs; with jacobi, the first step's inputs */
        CALL(P_GET_0, s->p_get(s->pc, s->pl_state_vr, s->n_pl, s->pl_state_val));
        if (s->jacobi) {
            fill_inputs(s, b, 0);
            CALL(R_SET_0, s->r_set(s->rc, s->reg_in, s->n_in, s->reg_in_val));
        }
    }
    for (; k < b->k_end; k++) {
        if (*s->stop) {
            b->failed = STOPPED;
            b->k = k;
            return;
        }
        long x = k - b->k0;
        double t = s->t0 + (double)k * s->dt;
        int keep = k % s->m == 0 || k == s->n;
        double y_g = b->y_g[x];
        if (!s->jacobi) {
            fill_inputs(s, b, x);
            CALL(R_SET, s->r_set(s->rc, s->reg_in, s->n_in, s->reg_in_val));
        }
        CALL(R_GET, keep ? s->r_get(s->rc, s->reg_out, s->n_reg, s->reg_out_val)
                         : s->r_get(s->rc, s->reg_u_vr, 1, s->reg_out_val));
        if (s->sat_vr != NULL)
            CALL(R_GETB, s->r_getb(s->rc, s->sat_vr, 1, s->sat_val));
        s->pl_in_val[0] = s->reg_out_val[0];
        CALL(P_SET, s->p_set(s->pc, s->pl_in, 1, s->pl_in_val));
        b->step_yg[b->i] = y_g;
        b->step_y[b->i] = s->pl_state_val[0];
        b->step_sat[b->i] = s->sat_val[0];
        b->step_u[b->i] = s->reg_out_val[0];
        b->i++;
        double *row = NULL;
        if (keep) {
            row = b->rows + b->j * s->n_cols;
            b->j++;
            row[s->c_time] = t;
            row[s->c_yg] = y_g;
            row[s->c_sat] = s->sat_vr != NULL ? s->sat_val[0] : NAN;
            if (s->fp_vr != NULL) {
                CALL(P_GET_FP, s->p_get(s->pc, s->fp_vr, 1, s->fp_val));
                row[s->c_fp] = s->fp_val[0];
            }
            for (long c = 0; c < s->n_reg; c++)
                row[s->reg_cols[c]] = s->reg_out_val[c];
            for (long c = 0; c < s->n_pl; c++)
                row[s->pl_cols[c]] = s->pl_state_val[c];
            if (!s->jacobi)
                row[s->c_ym] = s->reg_in_val[1];
        }
        if (s->jacobi) {
            fill_inputs(s, b, x);
            if (keep)
                row[s->c_ym] = s->reg_in_val[1];
            CALL(R_SET, s->r_set(s->rc, s->reg_in, s->n_in, s->reg_in_val));
        }
        if (k == s->n)
            break;
        int st = s->p_step(s->pc, t, s->dt, 1);
        if (st > WARNING) {
            int over = s->ovl_vr != NULL && s->p_getb(s->pc, s->ovl_vr, 1, s->ovl_val) <= WARNING
                       && s->ovl_val[0];
            CALL(over ? P_OVERLOAD : P_STEP, st);
        }
        CALL(R_STEP, s->r_step(s->rc, t, s->dt, 1));
        int all = (k + 1) % s->m == 0 || k + 1 == s->n;
        CALL(P_GET, all ? s->p_get(s->pc, s->pl_state_vr, s->n_pl, s->pl_state_val)
                        : s->p_get(s->pc, s->pl_y_vr, s->n_pl_y, s->pl_state_val));
    }
    b->k = b->k_end;
}
