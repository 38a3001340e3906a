/* tracker.h — the live centrosome tracker: what it finds in each frame, and its services.
 *
 * The tracker thread (track_thread.c) takes the newest frame the camera thread offers (a
 * triple buffer: the camera never waits, frames the tracker has no time for are dropped and
 * counted), finds both centrosomes (track_spot.h), maps them through [calibration] into the
 * sample frame, fits the posterior's transverse oscillation (track_osc.h), files one row per
 * centrosome for /tracks (pulled by the writer thread) and sends the control thread a
 * struct track_msg (an inproc PAIR, pointers). The control thread (tracker.c) publishes them as
 * `track` events, shows the latest in status.track and keeps the recent ones for phase
 * triggers (trigger.c). Times are seconds on the daemon's clock (fesla_now_ns() * 1e-9) at
 * mid-exposure.
 */
#ifndef FESLAD_TRACKER_H
#define FESLAD_TRACKER_H

#include "track_osc.h"

#include <stdint.h>

enum { TRACK_POSTERIOR = 0, TRACK_ANTERIOR = 1, TRACK_TARGETS = 2 };

struct track_point {
    int found;
    int moving;               /* the stage moved during the exposure: not in the record */
    double p[3];              /* sample frame, um */
    double anchor[3];         /* the stage setpoint that puts it under the focus */
    double u, v;              /* full-sensor pixel */
    double vel[2];            /* vx, vy um/s (NaN when too few recent positions) */
    double signal, sigma_um;  /* fitted peak above background (ADU), width */
};

struct track_msg {
    uint64_t frame;
    int gen;                  /* the acquisition it belongs to */
    double t;                 /* mid-exposure, s on the daemon's clock */
    int64_t t_unix_ns;
    struct track_point pt[TRACK_TARGETS];
    int have_fit;             /* osc holds a fit of the posterior's y (valid or not) */
    struct osc_fit osc;
    double spot_ms, fit_ms;   /* the tracker thread's time on this frame */
    int64_t dropped;          /* frames the tracker had no time for, this acquisition */
};

struct daemon;

/* Control thread. The newest result of the running acquisition (NULL if none), and the newest
 * whose frame is no later than t (NULL if none is kept that old). */
const struct track_msg *tracker_latest(struct daemon *d);
const struct track_msg *tracker_before(struct daemon *d, double t);
/* Seconds since the last result came from the tracker thread (INFINITY if none). */
double tracker_quiet_s(struct daemon *d);
/* The frame interval of the running acquisition (s), 0 if none. */
double tracker_interval_s(struct daemon *d);

/* track_thread.c, for tracker.c */
struct tracker;
struct acq_tap;
struct calibration;
struct tracker *tracker_new(void *zctx, const char *endpoint, const struct calibration *cal,
                            const struct osc_limits *lim);
const struct acq_tap *tracker_tap(struct tracker *t);
int tracker_gen(struct tracker *t);
double tracker_run_interval(struct tracker *t);
/* The stage moves from at_ns on (a move, a cut's wave), or (moving 0) stopped at at_ns. */
void tracker_motion(struct tracker *t, int moving, int64_t at_ns);
/* Stop the thread; the memory lives on while an acquisition may still ask for rows (then
 * the tap's end() frees it). */
void tracker_free(struct tracker *t, int acquisition_running);

#endif
