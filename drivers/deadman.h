/* deadman.h — a software dead-man for shutters without one of their own: it closes the shutter
 * (calls fire) when the lease runs out, unless renewed. A hardware watchdog would be better;
 * this one at least does not depend on the daemon's threads being alive, only its own. */
#ifndef FESLA_DEADMAN_H
#define FESLA_DEADMAN_H

#include <pthread.h>
#include <stdint.h>

struct deadman {
    pthread_t thread;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    int64_t end_ns; /* 0: no lease */
    int stop;
    void (*fire)(void *arg);
    void *arg;
};

int deadman_start(struct deadman *d, void (*fire)(void *arg), void *arg);
void deadman_arm(struct deadman *d, int64_t lease_ns);  /* from now */
void deadman_disarm(struct deadman *d);
int64_t deadman_end(struct deadman *d);                  /* CLOCK_MONOTONIC, 0 if none */
void deadman_stop(struct deadman *d);

#endif
