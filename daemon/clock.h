/* clock.h — the daemon's one clock.
 *
 * Every interval, deadline and device time is fesla_now_ns(): CLOCK_MONOTONIC in nanoseconds,
 * the clock the driver ABI is defined on (drivers/options.c), so times from the drivers, the
 * sim's physics and the daemon compare directly. wall_ns() is not a second clock for
 * measuring: it only stamps records for people (Unix time in files and events), and a
 * monotonic time becomes a wall time with wall_from_mono(). Any thread.
 */
#ifndef FESLAD_CLOCK_H
#define FESLAD_CLOCK_H

#include "fesla-driver-util.h"

#include <stdint.h>
#include <time.h>

static inline int64_t wall_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_REALTIME, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

/* The Unix time of a moment on the monotonic clock (as of now: the offset drifts only when
 * someone sets the wall clock). */
static inline int64_t wall_from_mono(int64_t mono)
{
    return wall_ns() - (fesla_now_ns() - mono);
}

#endif
