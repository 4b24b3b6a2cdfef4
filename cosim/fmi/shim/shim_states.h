/*
 * The FMU states a shim instance gave out (fmu_shim.c, fmu_shim3.c): the inner binary's
 * state with the shim's own clock and phase, on a list per instance, so that any other
 * pointer a host passes as a state is refused, never dereferenced as one (fmusim 0.0.39
 * hands fmi2FreeFMUstate and fmi3FreeFMUState the state itself instead of its address).
 */
#ifndef ROV_SHIM_STATES_H
#define ROV_SHIM_STATES_H

#include <stdlib.h>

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
