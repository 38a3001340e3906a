/* profile.c — 1-D time laws made of constant-jerk segments.
 *
 * A line or a ring is traversed by a scalar s(t) (arc length or angle). Every speed change is
 * the classic jerk-limited S-curve with zero acceleration at both ends, so segments can be
 * joined freely: cruise, change, cruise. Segments are stored with their start state, so
 * evaluating at any time is one lookup and a cubic, with no accumulation of round-off over
 * long plans. Segment storage is a pool shared by the whole trajectory.
 */
#include "internal.h"

#include <stdlib.h>

static struct jseg *pool_push(struct segpool *pool)
{
    if (pool->n == pool->cap) {
        int cap = pool->cap ? pool->cap * 2 : 256;
        struct jseg *s = realloc(pool->seg, cap * sizeof *s);
        if (!s) {
            pool->oom = true;
            return NULL;
        }
        pool->seg = s;
        pool->cap = cap;
    }
    return &pool->seg[pool->n++];
}

void profile_begin(struct profile *p, struct segpool *pool, double s0, double v0)
{
    p->first = pool->n;
    p->n = 0;
    p->s0 = s0;
    p->v0 = v0;
    p->T = 0;
}

void profile_end_state(const struct profile *p, const struct segpool *pool, double *s, double *v,
                       double *a)
{
    if (p->n == 0) {
        *s = p->s0;
        *v = p->v0;
        *a = 0;
        return;
    }
    const struct jseg *g = &pool->seg[p->first + p->n - 1];
    double d = g->dur;
    *s = g->s + g->v * d + g->a * d * d / 2 + g->j * d * d * d / 6;
    *v = g->v + g->a * d + g->j * d * d / 2;
    *a = g->a + g->j * d;
}

void profile_push(struct profile *p, struct segpool *pool, double dur, double jerk)
{
    if (!(dur > 0))
        return;
    double s, v, a;
    profile_end_state(p, pool, &s, &v, &a);
    /* segments of one profile must be contiguous in the pool */
    if (p->n > 0 && p->first + p->n != pool->n) {
        pool->oom = true;
        return;
    }
    struct jseg *g = pool_push(pool);
    if (!g)
        return;
    *g = (struct jseg){p->T, dur, jerk, s, v, a};
    p->n++;
    p->T += dur;
}

void profile_cruise_time(struct profile *p, struct segpool *pool, double t)
{
    profile_push(p, pool, t, 0);
}

void profile_cruise_dist(struct profile *p, struct segpool *pool, double dist)
{
    double s, v, a;
    profile_end_state(p, pool, &s, &v, &a);
    if (dist > 0 && fabs(v) > 0)
        profile_push(p, pool, dist / fabs(v), 0);
}

void speed_change_cost(double v0, double v1, double amax, double jmax, double *dist, double *time)
{
    double dv = fabs(v1 - v0), T;
    if (dv * jmax >= amax * amax)
        T = amax / jmax + dv / amax;
    else
        T = 2 * sqrt(dv / jmax);
    *time = T;
    *dist = (v0 + v1) / 2 * T; /* the S-curve is symmetric: mean speed is the midpoint */
}

void profile_change(struct profile *p, struct segpool *pool, double v1, double amax, double jmax)
{
    double s, v0, a;
    profile_end_state(p, pool, &s, &v0, &a);
    double dv = v1 - v0, sg = dv > 0 ? 1 : -1;
    dv = fabs(dv);
    if (dv < 1e-12)
        return;
    if (dv * jmax >= amax * amax) {
        double tj = amax / jmax, ta = dv / amax - tj;
        profile_push(p, pool, tj, sg * jmax);
        profile_push(p, pool, ta, 0);
        profile_push(p, pool, tj, -sg * jmax);
    } else {
        double tj = sqrt(dv / jmax);
        profile_push(p, pool, tj, sg * jmax);
        profile_push(p, pool, tj, -sg * jmax);
    }
}

void profile_bump(struct profile *p, struct segpool *pool, double L, double ve, double vcap,
                  double amax, double jmax)
{
    if (!(L > 0))
        return;
    double d, t;
    double peak = vcap;
    speed_change_cost(ve, vcap, amax, jmax, &d, &t);
    if (vcap <= ve || 2 * d > L) {
        /* cannot reach the cap: largest peak whose up-and-down fits in L */
        double lo = ve, hi = fmax(vcap, ve);
        for (int i = 0; i < 60; i++) {
            double mid = (lo + hi) / 2;
            speed_change_cost(ve, mid, amax, jmax, &d, &t);
            if (2 * d <= L)
                lo = mid;
            else
                hi = mid;
        }
        peak = lo;
    }
    speed_change_cost(ve, peak, amax, jmax, &d, &t);
    profile_change(p, pool, peak, amax, jmax);
    profile_cruise_dist(p, pool, L - 2 * d);
    profile_change(p, pool, ve, amax, jmax);
}

void profile_eval(const struct profile *p, const struct segpool *pool, double tau, double out[4])
{
    if (p->n == 0 || tau <= 0) {
        /* before the start (or an empty profile): the initial speed, extrapolated */
        out[0] = p->s0 + p->v0 * tau;
        out[1] = p->v0;
        out[2] = 0;
        out[3] = 0;
        return;
    }
    /* binary search for the segment */
    int lo = 0, hi = p->n - 1;
    const struct jseg *g = &pool->seg[p->first];
    while (lo < hi) {
        int mid = (lo + hi + 1) / 2;
        if (g[mid].t0 <= tau)
            lo = mid;
        else
            hi = mid - 1;
    }
    const struct jseg *s = &g[lo];
    double d = tau - s->t0;
    if (d > s->dur) { /* past the end: keep the final velocity, no acceleration */
        double se, ve, ae;
        profile_end_state(p, pool, &se, &ve, &ae);
        out[0] = se + ve * (tau - p->T);
        out[1] = ve;
        out[2] = 0;
        out[3] = 0;
        return;
    }
    out[0] = s->s + s->v * d + s->a * d * d / 2 + s->j * d * d * d / 6;
    out[1] = s->v + s->a * d + s->j * d * d / 2;
    out[2] = s->a + s->j * d;
    out[3] = s->j;
}

void profile_copy(struct profile *dst, struct segpool *dpool, const struct profile *src,
                  const struct segpool *spool, double scale, double offset)
{
    profile_begin(dst, dpool, offset + scale * src->s0, scale * src->v0);
    for (int i = 0; i < src->n; i++) {
        const struct jseg *g = &spool->seg[src->first + i];
        profile_push(dst, dpool, g->dur, scale * g->j);
    }
}
