/* deadman.c — the software dead-man lease (see deadman.h). */
#include "deadman.h"

#include "fesla-driver-util.h"

#include <time.h>

static void *run(void *arg)
{
    struct deadman *d = arg;
    pthread_mutex_lock(&d->mu);
    while (!d->stop) {
        if (!d->end_ns) {
            pthread_cond_wait(&d->cv, &d->mu);
            continue;
        }
        int64_t end = d->end_ns;
        if (fesla_now_ns() >= end) {
            d->end_ns = 0;
            pthread_mutex_unlock(&d->mu);
            d->fire(d->arg); /* the lease ran out: close */
            pthread_mutex_lock(&d->mu);
            continue;
        }
        struct timespec ts = {end / 1000000000, end % 1000000000};
        pthread_cond_timedwait(&d->cv, &d->mu, &ts);
    }
    pthread_mutex_unlock(&d->mu);
    return NULL;
}

int deadman_start(struct deadman *d, void (*fire)(void *arg), void *arg)
{
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&d->cv, &ca);
    pthread_condattr_destroy(&ca);
    pthread_mutex_init(&d->mu, NULL);
    d->end_ns = 0;
    d->stop = 0;
    d->fire = fire;
    d->arg = arg;
    return pthread_create(&d->thread, NULL, run, d);
}

void deadman_arm(struct deadman *d, int64_t lease_ns)
{
    pthread_mutex_lock(&d->mu);
    d->end_ns = fesla_now_ns() + lease_ns;
    pthread_cond_signal(&d->cv);
    pthread_mutex_unlock(&d->mu);
}

void deadman_disarm(struct deadman *d)
{
    pthread_mutex_lock(&d->mu);
    d->end_ns = 0;
    pthread_cond_signal(&d->cv);
    pthread_mutex_unlock(&d->mu);
}

int64_t deadman_end(struct deadman *d)
{
    pthread_mutex_lock(&d->mu);
    int64_t e = d->end_ns;
    pthread_mutex_unlock(&d->mu);
    return e;
}

void deadman_stop(struct deadman *d)
{
    pthread_mutex_lock(&d->mu);
    d->stop = 1;
    pthread_cond_signal(&d->cv);
    pthread_mutex_unlock(&d->mu);
    pthread_join(d->thread, NULL);
    pthread_cond_destroy(&d->cv);
    pthread_mutex_destroy(&d->mu);
}
