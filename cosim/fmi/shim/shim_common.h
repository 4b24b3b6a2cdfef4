/*
 * What the FMI 2.0 and 3.0 shims (fmu_shim.c, fmu_shim3.c) keep alike, whatever the FMI
 * version's types: the live instances, the FMU states each gave out, and where a step
 * must start.
 */
#ifndef ROV_SHIM_COMMON_H
#define ROV_SHIM_COMMON_H

#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>

/* Every live instance, linked through its first member: a freed or foreign pointer is
 * refused, never dereferenced. */
typedef struct LiveLink {
    struct LiveLink *next;
} LiveLink;
static LiveLink *live;
static pthread_mutex_t live_lock = PTHREAD_MUTEX_INITIALIZER;

static void add_live(void *c)
{
    LiveLink *l = (LiveLink *)c;
    pthread_mutex_lock(&live_lock);
    l->next = live;
    live = l;
    pthread_mutex_unlock(&live_lock);
}

static int is_live(const void *c)
{
    pthread_mutex_lock(&live_lock);
    LiveLink *l = live;
    while (l != NULL && (const void *)l != c)
        l = l->next;
    pthread_mutex_unlock(&live_lock);
    return l != NULL;
}

/* Unlink c from the live list; 0 if it was not there. */
static int unlink_live(const void *c)
{
    pthread_mutex_lock(&live_lock);
    LiveLink **p = &live;
    while (*p != NULL && (const void *)*p != c)
        p = &(*p)->next;
    LiveLink *l = *p;
    if (l != NULL)
        *p = l->next;
    pthread_mutex_unlock(&live_lock);
    return l != NULL;
}

/* Why a step from `t` of `h` (s) may not be taken, into `why` (0 if it may): it must
 * start where the last one ended (where the experiment starts, when that is known),
 * within a relative 1e-9, which a master that sums its steps stays far inside. */
static int step_refused(int have_time, double next_time, double t, double h, char *why,
                        size_t n)
{
    if (!isfinite(t)) {
        snprintf(why, n, "currentCommunicationPoint %g s is not finite", t);
        return 1;
    }
    if (have_time && fabs(t - next_time) > 1e-9 * fmax(fabs(next_time), fabs(h))) {
        snprintf(why, n, "currentCommunicationPoint %.17g s is not where the last step "
                         "ended, %.17g s", t, next_time);
        return 1;
    }
    return 0;
}

/* The FMU states an instance gave out: the inner binary's state with the shim's own
 * clock and phase, on a list per instance, so that any other pointer a host passes as a
 * state is refused, never dereferenced as one (fmusim 0.0.39 hands fmi2FreeFMUstate and
 * fmi3FreeFMUState the state itself instead of its address). */

typedef struct ShimState {
    void *inner; /* the inner binary's state */
    int have_time, phase;
    double next_time;
    struct ShimState *next_state;
} ShimState;

/* The state `s` if it is on the list `head` (given out, not freed), else NULL. */
static ShimState *own_state(ShimState *head, const void *s)
{
    while (head != NULL && (const void *)head != s)
        head = head->next_state;
    return head;
}

/* A new state holding `inner` on the list `*head`, or NULL (out of memory). */
static ShimState *new_state(ShimState **head, void *inner, int have_time, int phase,
                            double next_time)
{
    ShimState *st = (ShimState *)calloc(1, sizeof *st);
    if (st == NULL)
        return NULL;
    st->inner = inner;
    st->have_time = have_time;
    st->phase = phase;
    st->next_time = next_time;
    st->next_state = *head;
    *head = st;
    return st;
}

/* Take `st` off the list `*head` (the caller frees its inner state, then it). */
static void unlink_state(ShimState **head, ShimState *st)
{
    while (*head != NULL && *head != st)
        head = &(*head)->next_state;
    if (*head != NULL)
        *head = st->next_state;
}

#endif
