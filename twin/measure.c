/* measure.c — numbers measured on simulations: the Hopf onset and the centring time.
 *
 * Both rest on one fact: near the centre the model is linear, and a displacement only excites
 * the two modes of y'' + c y' + k y = 0 (the cos(phi) harmonic of P; the other harmonics never
 * pull). So a sampled record of y obeys y[k+1] = a y[k] + b y[k-1] to rounding, and a least-
 * squares fit of (a, b) gives both roots, decaying, growing or oscillating, from a few periods
 * of data; no peak picking, no envelope fits. That holds for the discretised scheme too (its
 * linearisation keeps P - P_bar proportional to cos(phi)), so what is measured is the scheme's
 * own onset, which is what the convergence study compares with the continuum.
 */
#include "internal.h"

#include <complex.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

int fesla_twin_fit_modes(const double *y, size_t n, double dt, fesla_twin_modes *o)
{
    if (n < 5 || !(dt > 0))
        return -1;
    /* normal equations of min sum (y[k+1] - a y[k] - b y[k-1])^2, scaled against overflow */
    double scale = 0;
    for (size_t k = 0; k < n; k++)
        scale = fmax(scale, fabs(y[k]));
    if (!(scale > 0) || !isfinite(scale))
        return -1;
    double s11 = 0, s12 = 0, s22 = 0, r1 = 0, r2 = 0, yy = 0;
    for (size_t k = 1; k + 1 < n; k++) {
        double y0 = y[k] / scale, ym = y[k - 1] / scale, yp = y[k + 1] / scale;
        s11 += y0 * y0, s12 += y0 * ym, s22 += ym * ym;
        r1 += yp * y0, r2 += yp * ym, yy += yp * yp;
    }
    double det = s11 * s22 - s12 * s12;
    if (!(fabs(det) > 1e-300))
        return -1;
    double a = (r1 * s22 - r2 * s12) / det, b = (s11 * r2 - s12 * r1) / det;
    double res = 0;
    for (size_t k = 1; k + 1 < n; k++) {
        double e = (y[k + 1] - a * y[k] - b * y[k - 1]) / scale;
        res += e * e;
    }
    o->residual = yy > 0 ? sqrt(res / yy) : 0;
    /* z^2 - a z - b = 0, sigma = log(z) / dt */
    double complex disc = csqrt((double complex)(a * a + 4 * b));
    double complex z[2] = {(a + disc) / 2, (a - disc) / 2};
    for (int i = 0; i < 2; i++) {
        double complex s = clog(z[i]) / dt;
        o->sigma_re[i] = creal(s), o->sigma_im[i] = cimag(s);
    }
    if (o->sigma_re[1] > o->sigma_re[0]) {
        double t = o->sigma_re[0];
        o->sigma_re[0] = o->sigma_re[1], o->sigma_re[1] = t;
        t = o->sigma_im[0], o->sigma_im[0] = o->sigma_im[1], o->sigma_im[1] = t;
    }
    return 0;
}

/* Record y every dt over [0, T] from a start held at y0. Caller frees. */
static double *record(const fesla_twin_params *p, const fesla_twin_config *c, double y0, double T,
                      size_t *n, double *dt_out, fesla_twin_error *err)
{
    fesla_twin *t = fesla_twin_new(p, c, y0, err);
    if (!t)
        return NULL;
    double dt = t->c.dt;
    size_t m = (size_t)ceil(T / dt) + 1;
    if (m > 20000000) {
        fesla_twin_free(t);
        return twin_fail(err, "dt", "needs more than 2e7 steps for this measurement", "%g", dt), NULL;
    }
    double *y = malloc(m * sizeof *y);
    if (!y) {
        fesla_twin_free(t);
        return twin_fail(err, "twin", "out of memory", "%zu samples", m), NULL;
    }
    for (size_t k = 0; k < m; k++) {
        fesla_twin_advance(t, k * dt);
        y[k] = t->y;
    }
    fesla_twin_free(t);
    *n = m;
    *dt_out = dt;
    return y;
}

/* Growth rate and angular frequency of small oscillations at M. */
static int small_modes(const fesla_twin_params *p, const fesla_twin_config *c, double T,
                       fesla_twin_modes *m, fesla_twin_error *err)
{
    size_t n;
    double dt;
    double *y = record(p, c, 1e-4 * p->W, T, &n, &dt, err);
    if (!y)
        return -1;
    int rc = fesla_twin_fit_modes(y, n, dt, m);
    free(y);
    if (rc)
        return twin_fail(err, "M", "gives no measurable motion", "%g", p->M);
    return 0;
}

int fesla_twin_find_onset(const fesla_twin_params *p, const fesla_twin_config *c,
                          fesla_twin_onset *o, fesla_twin_error *err)
{
    fesla_twin_linear L;
    if (fesla_twin_linearise(p, &L, err))
        return -1;
    if (c->stochastic)
        return twin_fail(err, "stochastic", "the onset is measured on the mean-field model", "%d",
                         c->stochastic);
    if (!isfinite(L.M_c))
        return twin_fail(err, "kappa", "gives no Hopf onset: it needs kappa W > 2 Vg", "%g",
                         p->kappa);
    if (!(L.omega_c > 0))
        return twin_fail(err, "kappa",
                         "gives no Hopf onset: the centre is unstable (Omega < kappa P B / 2) first",
                         "%g", p->kappa);
    /* several periods at onset; the fit is exact for a linear record, so more adds nothing */
    double T = 4 * L.period_c_s;
    fesla_twin_params q = *p;
    double M[2] = {L.M_c, 1.02 * L.M_c}, g[2];
    fesla_twin_modes m;
    for (int i = 0; i < 2; i++) {
        q.M = M[i];
        if (small_modes(&q, c, T, &m, err))
            return -1;
        g[i] = m.sigma_re[0];
    }
    o->iterations = 2;
    /* secant on the growth rate, which is nearly linear in M */
    for (int it = 0; it < 30; it++) {
        if (g[1] == g[0])
            break;
        double Mn = M[1] - g[1] * (M[1] - M[0]) / (g[1] - g[0]);
        if (!isfinite(Mn) || Mn <= 0)
            return twin_fail(err, "M", "onset search diverged", "%g", Mn);
        M[0] = M[1], g[0] = g[1];
        M[1] = Mn;
        q.M = Mn;
        if (small_modes(&q, c, T, &m, err))
            return -1;
        g[1] = m.sigma_re[0];
        o->iterations++;
        if (fabs(M[1] - M[0]) < 1e-7 * M[1])
            break;
    }
    o->M_c = M[1];
    o->period_s = fabs(m.sigma_im[0]) > 0 ? 2 * M_PI / fabs(m.sigma_im[0]) : INFINITY;
    /* and at the requested M, over a time that keeps the motion small and linear */
    q.M = p->M;
    fesla_twin_linear Lm;
    fesla_twin_linearise(&q, &Lm, NULL);
    double Tm = T;
    if (Lm.sigma_re[0] > 0)
        Tm = fmin(T, 6 / Lm.sigma_re[0]);
    if (small_modes(&q, c, fmax(Tm, 20 * (c->dt > 0 ? c->dt : fesla_twin_default_dt(&q, 0))), &m,
                    err))
        return -1;
    o->growth_at_M = m.sigma_re[0];
    return 0;
}

/* The slowest decay of a record of the return to the centre. An oscillating return gives the
 * two-mode fit complex roots, well determined. A monotonic one ends as one exponential, where
 * the two-mode fit is degenerate (any second root fits), so the slow rate is then a straight
 * line through log|y| once the fast mode, as the two-mode fit estimates it, has died out. */
static int fit_decay(const double *y, size_t n, double dt, fesla_twin_relax *o)
{
    if (n < 16)
        return -1;
    size_t stride = n > 400 ? n / 400 : 1, m = (n + stride - 1) / stride;
    double *s = malloc(m * sizeof *s);
    if (!s)
        return -1;
    for (size_t k = 0; k < m; k++)
        s[k] = y[k * stride];
    fesla_twin_modes f;
    int rc = fesla_twin_fit_modes(s, m, dt * stride, &f);
    free(s);
    if (rc)
        return -1;
    o->t_fit_s[0] = 0, o->t_fit_s[1] = (n - 1) * dt;
    if (fabs(f.sigma_im[0]) * dt * stride > 1e-6 && f.sigma_re[0] < 0) {
        o->tau_s = -1 / f.sigma_re[0];
        o->period_s = 2 * M_PI / fabs(f.sigma_im[0]);
        return 0;
    }
    /* monotonic: skip ten e-folds of the faster mode (and never more than half the record) */
    double fast = fmin(f.sigma_re[0], f.sigma_re[1]);
    size_t a = fast < 0 ? (size_t)fmin(10 / -fast / dt, n / 2.0) : n / 2;
    double sx = 0, sy = 0, sxx = 0, sxy = 0;
    size_t cnt = 0;
    for (size_t k = a; k < n; k++) {
        if (!(fabs(y[k]) > 0) || (y[k] > 0) != (y[a] > 0))
            return -1; /* crosses the centre: not a monotonic return */
        double x = k * dt, l = log(fabs(y[k]));
        sx += x, sy += l, sxx += x * x, sxy += x * l, cnt++;
    }
    double slope = (cnt * sxy - sx * sy) / (cnt * sxx - sx * sx);
    if (cnt < 8 || !(slope < 0))
        return -1;
    o->tau_s = -1 / slope;
    o->period_s = 0;
    o->t_fit_s[0] = a * dt;
    return 0;
}

int fesla_twin_measure_relax(const fesla_twin_params *p, const fesla_twin_config *c, double y0,
                             fesla_twin_relax *o, fesla_twin_error *err)
{
    fesla_twin_linear L;
    if (fesla_twin_linearise(p, &L, err))
        return -1;
    if (L.regime != FESLA_TWIN_OVERDAMPED && L.regime != FESLA_TWIN_UNDERDAMPED) {
        char prob[160];
        snprintf(prob, sizeof prob, "leaves the centre unstable (the Hopf onset is M_c = %.4g)",
                 L.M_c);
        return twin_fail(err, "M", prob, "%g", p->M);
    }
    if (c->stochastic)
        return twin_fail(err, "stochastic", "relaxation is fitted on the mean-field model", "%d",
                         c->stochastic);
    if (!(fabs(y0) > 0))
        return twin_fail(err, "y0", "must be off the centre to relax", "%g", y0);
    double T = fmin(14 * L.tau_slow_s, 1e6);
    size_t n;
    double dt;
    double *y = record(p, c, y0, T, &n, &dt, err);
    if (!y)
        return -1;
    /* fit from when the motion has become small (linear) for good, to before it is lost in
     * rounding */
    double hi = fmin(fabs(y0) / M_E, 0.002 * p->W), lo = 1e-9 * fabs(y0);
    size_t a = 0, b = n;
    for (size_t k = n; k-- > 0;)
        if (fabs(y[k]) > hi) {
            a = k + 1;
            break;
        }
    for (size_t k = a; k < n; k++)
        if (fabs(y[k]) < lo) {
            b = k;
            break;
        }
    int rc = fit_decay(y + a, b - a, dt, o);
    free(y);
    if (rc)
        return twin_fail(err, "y0", "gives no fittable relaxation", "%g", y0);
    o->t_fit_s[0] += a * dt, o->t_fit_s[1] += a * dt;
    return 0;
}

int fesla_twin_measure_spring(const fesla_twin_params *p, const fesla_twin_config *c, double f,
                              double *k_s, fesla_twin_error *err)
{
    fesla_twin_linear L;
    if (fesla_twin_linearise(p, &L, err))
        return -1;
    if (L.regime != FESLA_TWIN_OVERDAMPED && L.regime != FESLA_TWIN_UNDERDAMPED)
        return twin_fail(err, "M", "leaves the centre unstable: no spring to measure", "%g", p->M);
    if (c->stochastic)
        return twin_fail(err, "stochastic", "the spring is measured on the mean-field model", "%d",
                         c->stochastic);
    if (!(fabs(f) > 0) || !isfinite(f))
        return twin_fail(err, "force", "must be a finite force other than 0", "%g", f);
    fesla_twin *t = fesla_twin_new(p, c, 0, err);
    if (!t)
        return -1;
    fesla_twin_set_force(t, f);
    /* the displacement settles like the free return: 30 slow e-folds leave 1e-13 of it */
    fesla_twin_advance(t, fmin(30 * L.tau_slow_s, 1e7));
    double y = t->y;
    fesla_twin_free(t);
    if (!(fabs(y) > 0))
        return twin_fail(err, "force", "moved nothing", "%g", f);
    *k_s = f / y;
    return 0;
}
