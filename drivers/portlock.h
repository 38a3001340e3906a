/* portlock.h — a serial driver's port mutex that safe() never waits for.
 *
 * Why: a shutter on a serial link holds its port mutex for a whole command (tens of ms at 9600
 * baud, the link's timeout when the device stops answering). safe() is called by the daemon's
 * watchdog precisely when such a call hangs, and must not wait behind it: the watchdog still
 * has the other barriers to close. So safe() only raises `pending` and tries the lock. If the
 * port is busy, whoever holds it runs the close before letting go, on the link that is already
 * theirs (two threads never write one port at once). The loop in portlock_unlock covers a
 * safe() that raised `pending` after the holder looked but before it let go.
 *
 * Threads: any. The close runs with the mutex held, on whichever thread holds it.
 */
#ifndef FESLA_PORTLOCK_H
#define FESLA_PORTLOCK_H

#include <pthread.h>
#include <stdatomic.h>

struct portlock {
    pthread_mutex_t mu;
    atomic_int pending;           /* a safe() that could not take mu */
    void (*close_locked)(void *); /* the driver's close, mu held */
    void *ctx;
};

static inline void portlock_init(struct portlock *p, void (*close_locked)(void *), void *ctx)
{
    pthread_mutex_init(&p->mu, NULL);
    atomic_init(&p->pending, 0);
    p->close_locked = close_locked;
    p->ctx = ctx;
}

static inline void portlock_lock(struct portlock *p) { pthread_mutex_lock(&p->mu); }

static inline void portlock_unlock(struct portlock *p)
{
    for (;;) {
        if (atomic_exchange(&p->pending, 0))
            p->close_locked(p->ctx);
        pthread_mutex_unlock(&p->mu);
        if (!atomic_load(&p->pending) || pthread_mutex_trylock(&p->mu))
            return; /* nothing left, or the new holder closes it on its way out */
    }
}

/* safe(): the close now if the port is free, else by its holder; never waits. */
static inline void portlock_safe(struct portlock *p)
{
    atomic_store(&p->pending, 1);
    if (pthread_mutex_trylock(&p->mu) == 0)
        portlock_unlock(p);
}

static inline void portlock_destroy(struct portlock *p) { pthread_mutex_destroy(&p->mu); }

#endif
