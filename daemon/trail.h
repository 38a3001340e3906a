/* trail.h — where the stage has been, for cameras that cannot say (daemon/trail.c).
 *
 * The sim camera knows the stage's position at mid-exposure; a GenICam or DCAM camera does
 * not. The motion thread, which owns the stage, leaves a trail of measured positions: its
 * status snapshots at rest (every 20 ms) and, during a cut, the data recorder's trace (1 kHz).
 * The camera thread looks a time up in it. One writer, any readers, no locks: entries are
 * written before the count that publishes them, and a reader only trusts entries the writer
 * cannot have reached again while it read.
 */
#ifndef FESLAD_TRAIL_H
#define FESLAD_TRAIL_H

#include <stdatomic.h>
#include <stdint.h>

#define TRAIL_N 8192 /* looked up: the newer half, 80 s at rest or 4 s of cutting */

struct trail {
    struct {
        int64_t t_ns; /* CLOCK_MONOTONIC */
        double um[3];
    } e[TRAIL_N];
    atomic_ullong n; /* entries ever written */
};

/* The motion thread: a measured position at t_ns (ignored unless later than the last). */
void trail_add(struct trail *tr, int64_t t_ns, const double um[3]);
/* Any thread: the position at t_ns, interpolated between the entries around it; 0, or -1 (and
 * out untouched) when the trail does not reach that far back or has nothing after it within
 * max_gap_ns. */
int trail_at(const struct trail *tr, int64_t t_ns, int64_t max_gap_ns, double out[3]);

#endif
