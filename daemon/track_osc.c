/* track_osc.c — fitting an oscillation and reading its phase (see track_osc.h). Pure. */
#include "track_osc.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#define NP (1 + 2 * OSC_HARMONICS)

void osc_limits_default(struct osc_limits *l)
{
    *l = (struct osc_limits){.min_amplitude_um = 0.5, .min_periods = 1.0, .max_resid = 0.25,
                             .min_period_s = 2, .max_period_s = 300, .min_record_s = 5};
}

/* Least squares of y on [1, cos k w s, sin k w s] (k <= h), s = t - t_ref. Returns the mean
 * squared residual, coefficients in p (c, a1, b1, a2, b2, ...); INFINITY if singular. */
static double harmonic_ls(const double *t, const double *y, int n, double t_ref, double w, int h,
                          double *p)
{
    int m = 1 + 2 * h;
    double A[NP][NP] = {{0}}, b[NP] = {0}, row[NP];
    for (int i = 0; i < n; i++) {
        double s = t[i] - t_ref, c1 = cos(w * s), s1 = sin(w * s), ck = c1, sk = s1;
        row[0] = 1;
        for (int k = 1; k <= h; k++) {
            row[2 * k - 1] = ck, row[2 * k] = sk;
            double c2 = ck * c1 - sk * s1;
            sk = sk * c1 + ck * s1, ck = c2;
        }
        for (int a = 0; a < m; a++) {
            b[a] += row[a] * y[i];
            for (int c = 0; c <= a; c++)
                A[a][c] += row[a] * row[c];
        }
    }
    /* Cholesky: A = L L^T in the lower triangle */
    for (int j = 0; j < m; j++) {
        double d = A[j][j];
        for (int k = 0; k < j; k++)
            d -= A[j][k] * A[j][k];
        if (d <= 1e-9 * (A[0][0] + 1))
            return INFINITY;
        A[j][j] = sqrt(d);
        for (int i = j + 1; i < m; i++) {
            double s = A[i][j];
            for (int k = 0; k < j; k++)
                s -= A[i][k] * A[j][k];
            A[i][j] = s / A[j][j];
        }
    }
    double z[NP];
    for (int i = 0; i < m; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++)
            s -= A[i][k] * z[k];
        z[i] = s / A[i][i];
    }
    for (int i = m - 1; i >= 0; i--) {
        double s = z[i];
        for (int k = i + 1; k < m; k++)
            s -= A[k][i] * p[k];
        p[i] = s / A[i][i];
    }
    double ss = 0;
    for (int i = 0; i < n; i++) {
        double s = t[i] - t_ref, v = p[0];
        for (int k = 1; k <= h; k++)
            v += p[2 * k - 1] * cos(k * w * s) + p[2 * k] * sin(k * w * s);
        ss += (y[i] - v) * (y[i] - v);
    }
    return ss / n;
}

/* The period in [lo, hi] with the least residual (golden section). */
static double refine(const double *t, const double *y, int n, double t_ref, double lo, double hi)
{
    const double g = 0.6180339887498949;
    double p[NP], a = lo, b = hi, x1 = b - g * (b - a), x2 = a + g * (b - a);
    double f1 = harmonic_ls(t, y, n, t_ref, 2 * M_PI / x1, OSC_HARMONICS, p);
    double f2 = harmonic_ls(t, y, n, t_ref, 2 * M_PI / x2, OSC_HARMONICS, p);
    for (int it = 0; it < 28 && b - a > 1e-5 * hi; it++) {
        if (f1 < f2) {
            b = x2, x2 = x1, f2 = f1, x1 = b - g * (b - a);
            f1 = harmonic_ls(t, y, n, t_ref, 2 * M_PI / x1, OSC_HARMONICS, p);
        } else {
            a = x1, x1 = x2, f1 = f2, x2 = a + g * (b - a);
            f2 = harmonic_ls(t, y, n, t_ref, 2 * M_PI / x2, OSC_HARMONICS, p);
        }
    }
    return 0.5 * (a + b);
}

/* A coarse period: one harmonic over a geometric grid (a waveform with harmonics would fit
 * twice its period as well as its period). */
static double coarse(const double *t, const double *y, int n, double t_ref, double lo, double hi)
{
    double best = INFINITY, bp = lo, p[NP];
    for (double P = lo; P <= hi; P *= 1.03) {
        double r = harmonic_ls(t, y, n, t_ref, 2 * M_PI / P, 1, p);
        if (r < best)
            best = r, bp = P;
    }
    return bp;
}

double osc_y(const struct osc_fit *f, double t)
{
    double s = t - f->t_ref, v = f->c;
    for (int k = 1; k <= OSC_HARMONICS; k++)
        v += f->a[k - 1] * cos(k * f->omega * s) + f->b[k - 1] * sin(k * f->omega * s);
    return v;
}

double osc_dy(const struct osc_fit *f, double t)
{
    double s = t - f->t_ref, v = 0, w = f->omega;
    for (int k = 1; k <= OSC_HARMONICS; k++)
        v += k * w * (-f->a[k - 1] * sin(k * w * s) + f->b[k - 1] * cos(k * w * s));
    return v;
}

/* Where the fitted waveform crosses level between s0 and s1 (it does, once or more: the first). */
static double crossing(const struct osc_fit *f, double s0, double s1, double level)
{
    int N = 360;
    double prev = osc_y(f, s0) - level;
    for (int i = 1; i <= N; i++) {
        double s = s0 + (s1 - s0) * i / N, v = osc_y(f, s) - level;
        if ((prev > 0) != (v > 0)) {
            double a = s - (s1 - s0) / N, b = s; /* bisect */
            for (int k = 0; k < 40; k++) {
                double m = 0.5 * (a + b);
                if (((osc_y(f, m) - level) > 0) == (prev > 0))
                    a = m;
                else
                    b = m;
            }
            return 0.5 * (a + b);
        }
        prev = v;
    }
    return 0.5 * (s0 + s1);
}

/* An extremum of the waveform near s (dy = 0 by bisection on its sign). */
static double extremum(const struct osc_fit *f, double s, double step)
{
    double a = s - step, b = s + step, da = osc_dy(f, a);
    if ((da > 0) == (osc_dy(f, b) > 0))
        return s;
    for (int k = 0; k < 50; k++) {
        double m = 0.5 * (a + b);
        if ((osc_dy(f, m) > 0) == (da > 0))
            a = m;
        else
            b = m;
    }
    return 0.5 * (a + b);
}

/* The waveform's events over one period: peak, midpoint down, trough, midpoint up. */
static void events(struct osc_fit *f)
{
    double P = f->period_s, hi = -INFINITY, lo = INFINITY, sp = 0, st = 0;
    int N = 720;
    for (int i = 0; i < N; i++) {
        double s = f->t_ref - P + P * i / N, v = osc_y(f, s);
        if (v > hi)
            hi = v, sp = s;
        if (v < lo)
            lo = v, st = s;
    }
    sp = extremum(f, sp, P / N), st = extremum(f, st, P / N);
    hi = osc_y(f, sp), lo = osc_y(f, st);
    f->amplitude_um = 0.5 * (hi - lo);
    while (sp > f->t_ref)
        sp -= P;
    while (sp + P <= f->t_ref)
        sp += P;
    f->t_peak = sp;
    while (st < sp)
        st += P;
    while (st >= sp + P)
        st -= P;
    double mid = 0.5 * (hi + lo);
    f->ev[0] = 0;
    f->ev[1] = crossing(f, sp, st, mid) - sp;
    f->ev[2] = st - sp;
    f->ev[3] = crossing(f, st, sp + P, mid) - sp;
    f->ev[4] = P;
}

static int thin(const double *t, const double *y, int n, double *tt, double *yy)
{
    int m = n < OSC_MAX_SAMPLES ? n : OSC_MAX_SAMPLES;
    for (int i = 0; i < m; i++) {
        int k = m == 1 ? n - 1 : (int)((double)i * (n - 1) / (m - 1) + 0.5);
        tt[i] = t[k], yy[i] = y[k];
    }
    return m;
}

/* A record of a few seconds says nothing; a longer one that hardly moves is too weak however
 * long its period might be; then it must cover a period, and be a steady oscillation. */
static void judge(struct osc_fit *f, const struct osc_limits *lim, double ptp)
{
    f->valid = 0;
    if (f->span_s < lim->min_record_s)
        snprintf(f->why, sizeof f->why, "%.1f s tracked, a phase needs at least %.3g s and a "
                 "whole period", f->span_s, lim->min_record_s);
    else if (0.5 * ptp < lim->min_amplitude_um)
        snprintf(f->why, sizeof f->why, "amplitude: the centrosome moved %.3g um peak to peak, "
                 "an oscillation to phase needs %.3g um", ptp, 2 * lim->min_amplitude_um);
    else if (f->span_s < lim->min_periods * f->period_s)
        snprintf(f->why, sizeof f->why, "%.1f s tracked, a phase needs %.3g period(s) (%.1f s)",
                 f->span_s, lim->min_periods, lim->min_periods * f->period_s);
    else if (f->amplitude_um < lim->min_amplitude_um)
        snprintf(f->why, sizeof f->why, "amplitude %.3g um is below %.3g um", f->amplitude_um,
                 lim->min_amplitude_um);
    else if (f->resid_um > lim->max_resid * f->amplitude_um)
        snprintf(f->why, sizeof f->why,
                 "the motion is not a steady oscillation (residual %.3g um for amplitude %.3g um)",
                 f->resid_um, f->amplitude_um);
    else
        f->valid = 1, f->why[0] = 0;
}

int osc_fit(const double *t, const double *y, int n, double period_hint,
            const struct osc_limits *lim, struct osc_fit *f)
{
    memset(f, 0, sizeof *f);
    if (n < 2 * NP || !(t[n - 1] > t[0])) {
        snprintf(f->why, sizeof f->why, "%d positions tracked, too few to fit", n);
        return -1;
    }
    double tt[OSC_MAX_SAMPLES], yy[OSC_MAX_SAMPLES], p[NP];
    int m = thin(t, y, n, tt, yy);
    f->t_ref = t[n - 1], f->span_s = t[n - 1] - t[0], f->n = n;
    double top = fmin(lim->max_period_s, f->span_s / fmax(lim->min_periods, 0.5));
    double P0 = period_hint > 0 ? period_hint : coarse(tt, yy, m, f->t_ref, lim->min_period_s, top);
    double P = refine(tt, yy, m, f->t_ref, 0.93 * P0, 1.07 * P0);
    double ms = harmonic_ls(tt, yy, m, f->t_ref, 2 * M_PI / P, OSC_HARMONICS, p);
    if (!isfinite(ms)) {
        snprintf(f->why, sizeof f->why, "the record cannot be fitted");
        return -1;
    }
    f->period_s = P, f->omega = 2 * M_PI / P, f->c = p[0], f->resid_um = sqrt(ms);
    for (int k = 0; k < OSC_HARMONICS; k++)
        f->a[k] = p[2 * k + 1], f->b[k] = p[2 * k + 2];
    events(f);
    double lo = INFINITY, hi = -INFINITY;
    for (int i = 0; i < n; i++)
        lo = fmin(lo, y[i]), hi = fmax(hi, y[i]);
    judge(f, lim, hi - lo);
    if (P < lim->min_period_s * 1.001 || P > lim->max_period_s * 0.999) {
        f->valid = 0;
        snprintf(f->why, sizeof f->why, "no period between %g and %g s", lim->min_period_s,
                 lim->max_period_s);
    }
    return 0;
}

double osc_phase(const struct osc_fit *f, double t)
{
    double s = fmod(t - f->t_peak, f->period_s);
    if (s < 0)
        s += f->period_s;
    int k = 0;
    while (k < 3 && s >= f->ev[k + 1])
        k++;
    double span = f->ev[k + 1] - f->ev[k];
    return 90.0 * (k + (span > 0 ? (s - f->ev[k]) / span : 0));
}

double osc_next(const struct osc_fit *f, double phase_deg, double after)
{
    double ph = fmod(phase_deg, 360.0);
    if (ph < 0)
        ph += 360;
    int k = (int)(ph / 90);
    if (k > 3)
        k = 3;
    double s = f->ev[k] + (ph / 90 - k) * (f->ev[k + 1] - f->ev[k]);
    double t = f->t_peak + s;
    return t + ceil((after - t) / f->period_s) * f->period_s;
}

double osc_wrap_deg(double d)
{
    d = fmod(d + 180, 360);
    return d < 0 ? d + 180 : d - 180;
}
