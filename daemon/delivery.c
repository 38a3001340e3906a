/* delivery.c — reconstructing delivered pulses from a trace (see delivery.h). */
#include "delivery.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

int delivery_init(struct delivery *d, const struct delivery_rules *r, const fesla_pattern *pat,
                  const struct calibration *cal, const double anchor[3], int coverage)
{
    memset(d, 0, sizeof *d);
    d->r = *r;
    d->cal = cal;
    memcpy(d->anchor, anchor, sizeof d->anchor);
    d->judge = fesla_placement_new(pat, coverage);
    d->first_pulse_s = d->last_pulse_s = -1;
    return d->judge ? 0 : -1;
}

void delivery_free(struct delivery *d)
{
    fesla_placement_free(d->judge);
    free(d->lines);
    d->judge = NULL, d->lines = NULL;
}

int delivery_gate_at(const struct delivery *d, double t)
{
    if (t - d->r.gate_delay_s >= d->r.stop_at_s)
        return 0;
    int64_t i = (int64_t)floor((t - d->r.gate_delay_s) * d->r.rate_hz + 1e-9);
    return i >= 0 && i < d->n && (d->lines[i] & FESLA_LINE_GATE);
}

int delivery_shutter_at(const struct delivery *d, double t)
{
    /* open from its open command plus the blade's travel until its close command plus the
     * same; a pulse passes only the fully open blade */
    if (d->r.shutter_line) {
        int64_t i = (int64_t)floor((t - d->r.shutter_open_delay_s) * d->r.rate_hz + 1e-9);
        return i >= 0 && i < d->n && (d->lines[i] & FESLA_LINE_SHUTTER);
    }
    return t - d->r.shutter_open_delay_s >= d->r.shutter_open_at_s &&
           t - d->r.shutter_close_delay_s < d->r.shutter_close_at_s;
}

static void decide(struct delivery *d, const struct fesla_trace_sample *a,
                   const struct fesla_trace_sample *b)
{
    double dt = 1 / d->r.rate_hz, t_end = (double)(a->n + 1) * dt;
    for (;;) {
        double tk = (double)d->k / d->r.rep_hz;
        if (tk >= t_end)
            break;
        d->k++;
        if (!delivery_gate_at(d, tk) || !delivery_shutter_at(d, tk))
            continue;
        double f = tk * d->r.rate_hz - (double)a->n, s[3], p[3];
        for (int i = 0; i < 3; i++)
            s[i] = a->act_um[i] + f * (b->act_um[i] - a->act_um[i]);
        calibration_to_sample(d->cal, d->anchor, s, p);
        double e = fesla_placement_add(d->judge, p);
        d->worst_new_um = fmax(d->worst_new_um, e);
        if (d->on_pulse)
            d->on_pulse(d->ctx, tk, p, e);
        if (d->first_pulse_s < 0)
            d->first_pulse_s = tk;
        d->last_pulse_s = tk;
    }
}

int delivery_feed(struct delivery *d, const struct fesla_trace_sample *s, size_t count)
{
    d->worst_new_um = 0;
    if ((size_t)d->n + count > d->lines_cap) {
        size_t cap = d->lines_cap ? d->lines_cap : 4096;
        while (cap < (size_t)d->n + count)
            cap *= 2;
        uint8_t *l = realloc(d->lines, cap);
        if (!l)
            return -1;
        d->lines = l, d->lines_cap = cap;
    }
    for (size_t i = 0; i < count; i++) {
        d->lines[d->n] = s[i].lines;
        if (d->n > 0)
            decide(d, &d->last, &s[i]);
        d->prev = d->last;
        d->last = s[i];
        d->n++;
    }
    return 0;
}

void delivery_finish(struct delivery *d)
{
    if (d->n == 0)
        return;
    struct fesla_trace_sample next = d->last;
    next.n++;
    if (d->n > 1)
        for (int i = 0; i < 3; i++)
            next.act_um[i] = 2 * d->last.act_um[i] - d->prev.act_um[i];
    decide(d, &d->last, &next);
}

void delivery_result(const struct delivery *d, fesla_placement_stats *out)
{
    fesla_placement_result(d->judge, out);
}
