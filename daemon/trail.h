/* trail.h — where the stage has been, for cameras that cannot say (daemon/trail.c).
 *
 * The sim camera knows the stage's position at mid-exposure; a GenICam or DCAM camera does
 * not. The motion thread, which owns the stage, leaves a trail of measured positions: its
 * status snapshots at rest (every 20 ms) and, during a cut, the data recorder's trace (1 kHz).
 * The camera thread looks a time up in it. One writer, any readers, no locks: entries are
 * written before the count that publishes them, and a reader only trusts entries the writer
 * cannot have reached again while it read.
 *
 * An entry taken with the stage at rest (on target, not moving) holds until the next entry:
 * the motion thread writes a departure (trail_depart) before it commands any motion, so a rest
 * entry followed by nothing, or by an entry a while later, still says where the stage was.
 * Only motion is interpolated, and only across gaps of at most 2 x max_gap.
 */
#ifndef FESLAD_TRAIL_H
#define FESLAD_TRAIL_H

#include <stdatomic.h>
#include <stdint.h>

#define TRAIL_N 8192 /* looked up: the newer half, 80 s at rest or 4 s of cutting */

struct trail {
    struct {
        int64_t t_ns; /* fesla_now_ns() */
        double um[3];
        int rest;     /* at rest here, and until the next entry */
    } e[TRAIL_N];
    atomic_ullong n; /* entries ever written */
};

/* The motion thread: a measured position at t_ns (ignored unless later than the last), with
 * the stage at rest there or not. */
void trail_add(struct trail *tr, int64_t t_ns, const double um[3], int rest);
/* The motion thread, before it commands motion: the stage leaves its last position now. */
void trail_depart(struct trail *tr, int64_t t_ns);
/* Any thread: the position at t_ns: a rest entry's, or interpolated between two entries of
 * motion; 0, or -1 (and out untouched) when the trail does not reach that far back, has a hole
 * there, or (moving) has nothing after it within max_gap_ns. */
int trail_at(const struct trail *tr, int64_t t_ns, int64_t max_gap_ns, double out[3]);
/* Any thread: the trail has not reached t_ns yet but will: its newest entry is motion, older
 * than t_ns (a recorder read a little behind the camera). Worth waiting for. */
int trail_behind(const struct trail *tr, int64_t t_ns);

#endif
