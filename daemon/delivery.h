/* delivery.h — which laser pulses reached the sample during a recorded motion, and where.
 *
 * DESIGN §4's rule applied to what the stage's data recorder saw: pulses fall on the grid
 * t_k = k / rep from the wave's start; pulse k is delivered iff the gate line was on at
 * t_k - gate delay and the shutter was open at t_k - shutter delay; it lands where the
 * recorded actual position (interpolated between servo samples) put the focus. The same code
 * judges a cut's trace and, fed the plan's predicted motion, what a dry run expects, so the
 * two are comparable number for number.
 */
#ifndef FESLAD_DELIVERY_H
#define FESLAD_DELIVERY_H

#include "calibration.h"
#include "fesla-driver.h"
#include "fesla-patterns.h"

#include <stdint.h>

struct delivery_rules {
    double rate_hz, rep_hz;
    double gate_delay_s, shutter_open_delay_s, shutter_close_delay_s;
    /* the shutter follows the wave's shutter line, or else its commands, timed from the
     * wave's start (s) */
    int shutter_line;
    double shutter_open_at_s, shutter_close_at_s;
    /* the picker was made safe at this time (s from the start): nothing passes after it */
    double stop_at_s;
};

struct delivery {
    struct delivery_rules r;
    const struct calibration *cal;
    double anchor[3];
    fesla_placement *judge;
    int64_t k;                /* next pulse to decide */
    int64_t n;                /* samples seen */
    struct fesla_trace_sample prev, last;
    uint8_t *lines;           /* every sample's lines (the gate is looked up a delay back) */
    size_t lines_cap;
    double worst_new_um;      /* worst distance among the pulses of the last feed */
    double first_pulse_s, last_pulse_s;
    /* optional: told about every delivered pulse (sample frame) */
    void (*on_pulse)(void *ctx, double t_s, const double p[3], double err_um);
    void *ctx;
};

int delivery_init(struct delivery *d, const struct delivery_rules *r, const fesla_pattern *pat,
                  const struct calibration *cal, const double anchor[3], int coverage);
/* Feed samples in order (n consecutive from the first); decides every pulse before the last
 * sample fed. Returns -1 when out of memory. */
int delivery_feed(struct delivery *d, const struct fesla_trace_sample *s, size_t count);
/* No more samples will come: decide the pulses within the last sample's period too, with
 * the motion extrapolated from the last two samples. */
void delivery_finish(struct delivery *d);
void delivery_result(const struct delivery *d, fesla_placement_stats *out);
void delivery_free(struct delivery *d);

/* Whether the beam path was open at time t (s from the wave's start), for the trace record. */
int delivery_gate_at(const struct delivery *d, double t);
int delivery_shutter_at(const struct delivery *d, double t);

#endif
