/* septic.c — gate-off connectors: degree-7 Hermite moves between two kinematic states.
 *
 * Turnarounds between raster lines, approaches and returns need to join arbitrary states
 * (position, velocity, acceleration and jerk on every axis) without a jump in any of them, so
 * the fed-forward command stays continuous. A septic polynomial per axis is the lowest degree
 * that matches all four at both ends. Its duration is the shortest one that keeps the motion
 * within the limits; a connector is smooth by construction, which is also what keeps the
 * stage from ringing after it.
 */
#include "internal.h"

void septic_fit(struct septic *s, const struct kstate *a, const struct kstate *b, double T)
{
    for (int k = 0; k < 3; k++) {
        double b0 = a->p[k], b1 = a->v[k] * T, b2 = a->a[k] * T * T / 2,
               b3 = a->j[k] * T * T * T / 6;
        double r0 = b->p[k] - (b0 + b1 + b2 + b3);
        double r1 = b->v[k] * T - (b1 + 2 * b2 + 3 * b3);
        double r2 = b->a[k] * T * T - (2 * b2 + 6 * b3);
        double r3 = b->j[k] * T * T * T - 6 * b3;
        double b4 = 35 * r0 - 15 * r1 + 2.5 * r2 - r3 / 6;
        double b5 = -84 * r0 + 39 * r1 - 7 * r2 + r3 / 2;
        double b6 = 70 * r0 - 34 * r1 + 6.5 * r2 - r3 / 2;
        double b7 = -20 * r0 + 10 * r1 - 2 * r2 + r3 / 6;
        double bb[8] = {b0, b1, b2, b3, b4, b5, b6, b7};
        double Tk = 1;
        for (int i = 0; i < 8; i++) {
            s->c[k][i] = bb[i] / Tk; /* back to coefficients in tau = x T */
            Tk *= T;
        }
    }
}

void septic_eval(const struct septic *s, double tau, struct kstate *o)
{
    for (int k = 0; k < 3; k++) {
        const double *c = s->c[k];
        double p = 0, v = 0, a = 0, j = 0;
        for (int i = 7; i >= 0; i--)
            p = p * tau + c[i];
        for (int i = 7; i >= 1; i--)
            v = v * tau + i * c[i];
        for (int i = 7; i >= 2; i--)
            a = a * tau + i * (i - 1) * c[i];
        for (int i = 7; i >= 3; i--)
            j = j * tau + i * (i - 1) * (i - 2) * c[i];
        o->p[k] = p, o->v[k] = v, o->a[k] = a, o->j[k] = j;
    }
}

/* Sampled check with a small margin for what falls between samples. */
static bool within(const struct kstate *a, const struct kstate *b, double T, double vmax,
                   double amax, double jmax)
{
    struct septic s;
    septic_fit(&s, a, b, T);
    const int N = 40;
    for (int i = 1; i < N; i++) {
        struct kstate o;
        septic_eval(&s, T * i / N, &o);
        if (v3_dot(o.v, o.v) > sqr(vmax * 0.99) || v3_dot(o.a, o.a) > sqr(amax * 0.98) ||
            v3_dot(o.j, o.j) > sqr(jmax * 0.97))
            return false;
    }
    return true;
}

double septic_min_time(const struct kstate *a, const struct kstate *b, double vmax, double amax,
                       double jmax, double tmin)
{
    double d = v3_dist(a->p, b->p);
    double lo = fmax(tmin, 1e-5);
    /* a septic rest-to-rest move peaks at 2.19 d/T in speed and 7.5 d/T^2 in acceleration */
    lo = fmax(lo, fmax(1.5 * d / vmax, sqrt(5 * d / amax)));
    if (within(a, b, lo, vmax, amax, jmax))
        return lo;
    double hi = lo * 1.5;
    while (!within(a, b, hi, vmax, amax, jmax)) {
        lo = hi;
        hi *= 1.5;
        if (hi > 10)
            return hi; /* boundary states themselves out of limits: the caller's bug */
    }
    for (int i = 0; i < 14; i++) {
        double mid = (lo + hi) / 2;
        if (within(a, b, mid, vmax, amax, jmax))
            hi = mid;
        else
            lo = mid;
    }
    return hi;
}
