/* watchdog.c — the cut's watchdog (see watchdog.h): a device or the executor silent for longer
 * than [safety] device_timeout_ms during a cut closes the beam by every path.
 *
 * Why a thread of its own: a device that stops answering keeps the motion thread inside its
 * call for as long as the driver's own timeout (a serial link's, often 100 ms or more), and
 * nothing else on that thread can act meanwhile. safe() is callable from any thread and never
 * waits for the device, so this thread can stop the picker, the shutter and the stage while
 * the call still hangs. It sleeps to absolute millisecond ticks: a trip comes at most about a
 * millisecond after the timeout.
 */
#include "watchdog.h"

#include "fesla-driver-util.h"
#include "log.h"

#include <errno.h>
#include <sched.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

const char *watchdog_device_name(int device)
{
    static const char *n[] = {"executor", "stage", "shutter", "gate"};
    return device >= 0 && device <= WATCH_GATE ? n[device] : "executor";
}

/* The beam by every path: the picker, the shutter, then the stage stop (its lines low). The
 * shutter's safe() never waits for a hung call on its port (drivers/portlock.h); the stage's
 * stop may have to write on the very link that hung (pi-gcs), so it comes last. */
static void trip(struct watchdog *w, int64_t now)
{
    long long zero = 0;
    atomic_llong *ab = atomic_load(&w->abort_ns), *from = atomic_load(&w->abort_from_ns);
    if (from) /* from here until abort_ns every path is closed */
        atomic_compare_exchange_strong(from, &zero, now);
    w->in->gate->ops->safe(w->in->gate);
    w->in->shutter->ops->safe(w->in->shutter);
    w->in->stage->ops->safe(w->in->stage);
    atomic_store(w->fault, 1);
    zero = 0;
    if (ab)
        atomic_compare_exchange_strong(ab, &zero, fesla_now_ns());
    atomic_store(&w->tripped_device, atomic_load(&w->device));
    atomic_store(&w->tripped_ns, now);
    atomic_store(&w->untaken, 1);
}

static void *watch_main(void *arg)
{
    struct watchdog *w = arg;
    int64_t next = fesla_now_ns();
    while (!atomic_load(&w->quit)) {
        next += 1000000;
        int64_t now = fesla_now_ns();
        if (next < now)
            next = now; /* we were not running: look at once, do not catch up */
        struct timespec ts = {next / 1000000000, next % 1000000000};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR)
            ;
        now = fesla_now_ns();
        long long since = atomic_load(&w->since_ns);
        if (since && !atomic_load(&w->tripped_ns) && now - since > (int64_t)w->timeout_ms * 1000000)
            trip(w, now);
    }
    return NULL;
}

int watchdog_start(struct watchdog *w, struct instrument *in, atomic_int *fault, int timeout_ms,
                   int rt_priority)
{
    w->in = in;
    w->fault = fault;
    w->timeout_ms = timeout_ms > 0 && timeout_ms <= 20 ? timeout_ms : 15;
    atomic_init(&w->quit, 0);
    atomic_init(&w->since_ns, 0);
    atomic_init(&w->device, WATCH_EXECUTOR);
    atomic_init(&w->cut_id, 0);
    atomic_init(&w->abort_ns, NULL);
    atomic_init(&w->abort_from_ns, NULL);
    atomic_init(&w->tripped_ns, 0);
    atomic_init(&w->tripped_device, 0);
    atomic_init(&w->untaken, 0);
    if (pthread_create(&w->thread, NULL, watch_main, w))
        return -1;
    w->started = 1;
    if (rt_priority > 0) { /* above the motion thread it watches */
        struct sched_param sp = {.sched_priority = rt_priority + 1};
        int rc = pthread_setschedparam(w->thread, SCHED_FIFO, &sp);
        if (rc)
            log_warn("watchdog thread: SCHED_FIFO %d not permitted (%s)", rt_priority + 1,
                     strerror(rc));
    }
    return 0;
}

void watchdog_stop(struct watchdog *w)
{
    if (!w->started)
        return;
    atomic_store(&w->quit, 1);
    pthread_join(w->thread, NULL);
    w->started = 0;
}

void watchdog_arm(struct watchdog *w, uint32_t cut_id, atomic_llong *abort_ns,
                  atomic_llong *abort_from_ns)
{
    atomic_store(&w->abort_from_ns, abort_from_ns);
    atomic_store(&w->tripped_ns, 0);
    atomic_store(&w->cut_id, cut_id);
    atomic_store(&w->abort_ns, abort_ns);
    atomic_store(&w->device, WATCH_EXECUTOR);
    atomic_store(&w->since_ns, fesla_now_ns());
}

void watchdog_disarm(struct watchdog *w)
{
    atomic_store(&w->since_ns, 0);
    atomic_store(&w->abort_ns, NULL);
    atomic_store(&w->abort_from_ns, NULL);
}

void watchdog_call(struct watchdog *w, int device) { watchdog_call_until(w, device, 0); }

void watchdog_call_until(struct watchdog *w, int device, int64_t returns_at_ns)
{
    if (!atomic_load(&w->since_ns))
        return;
    int64_t now = fesla_now_ns();
    atomic_store(&w->device, device);
    atomic_store(&w->since_ns, returns_at_ns > now ? returns_at_ns : now);
}

void watchdog_alive(struct watchdog *w)
{
    if (!atomic_load(&w->since_ns))
        return;
    atomic_store(&w->device, WATCH_EXECUTOR);
    atomic_store(&w->since_ns, fesla_now_ns());
}

int64_t watchdog_tripped(struct watchdog *w, int *device)
{
    if (device)
        *device = atomic_load(&w->tripped_device);
    return atomic_load(&w->tripped_ns);
}

int watchdog_take(struct watchdog *w, char *msg, size_t n)
{
    if (!atomic_exchange(&w->untaken, 0))
        return 0;
    int dev = atomic_load(&w->tripped_device);
    snprintf(msg, n, "cut %u: %s: timeout: no answer within %d ms during the cut ([safety] "
             "device_timeout_ms); beam closed by every path",
             atomic_load(&w->cut_id), watchdog_device_name(dev), w->timeout_ms);
    return 1;
}
