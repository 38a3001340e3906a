/* identify.c — fitting one stage axis to its recorded trace (fesla-identify.h).
 *
 * Output-error least squares: the model is simulated from the recorded command exactly as
 * the planner's model would move (ZOH, a delay of whole cycles plus a fraction, gain about
 * the rest position, an optional second resonance in parallel) and its parameters adjusted
 * until the simulated position matches the recorded one. Levenberg-Marquardt on scaled
 * parameters (log f, log zeta, gain, delay in cycles, log ratio, log zeta2, weight) with
 * central-difference Jacobians; the records are short (about 20 000 samples per axis), so a
 * simulation costs well under a millisecond and there is no need for anything cleverer.
 *
 * Confidence: the classical sigma^2 (J'J)^-1 assumes white residuals, but what is left after a
 * fit is mostly dynamics the model does not have (a second resonance, coupling), which is
 * correlated over a servo period or more. The covariance is therefore the sandwich
 * (J'J)^-1 M (J'J)^-1 with M summed over blocks of the record long enough to hold that
 * correlation (batch means): honest for coloured residuals, equal to the classical one for
 * white. It cannot see a bias the data does not show; docs/identify.md measures that bias and
 * the box adds a margin for it.
 */
#include "fesla-identify.h"
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define NP 7 /* log f, log zeta, gain, delay/dt, log ratio, log zeta2, weight */

void fesla_axis_simulate(const fesla_axis_dyn *d, double rate_hz, double ref, const double *cmd,
                         size_t n, double *y)
{
    double dt = 1 / rate_hz, cycles = fmax(0, d->delay_s) / dt;
    long whole = (long)floor(cycles + 1e-9);
    double frac = fmax(0, cycles - whole), w2 = d->mode2_weight;
    int modes = w2 != 0 ? 2 : 1;
    struct axis_dt a[2], b[2];
    double x[2][2] = {{ref, 0}, {ref, 0}};
    for (int m = 0; m < modes; m++) {
        double f = m ? d->f_hz * d->mode2_ratio : d->f_hz, z = m ? d->mode2_zeta : d->zeta;
        axis_discretise(&a[m], f, z, frac * dt);
        axis_discretise(&b[m], f, z, (1 - frac) * dt);
    }
    for (size_t i = 0; i < n; i++) {
        y[i] = modes == 2 ? (1 - w2) * x[0][0] + w2 * x[1][0] : x[0][0];
        long io = (long)i - whole - 1, in = (long)i - whole;
        double uo = io >= 0 ? cmd[io] : ref, un = in >= 0 ? cmd[in] : ref;
        double vo = ref + d->gain * (uo - ref), vn = ref + d->gain * (un - ref);
        for (int m = 0; m < modes; m++) {
            double *s = x[m], p0, p1;
            p0 = a[m].Ad[0][0] * s[0] + a[m].Ad[0][1] * s[1] + a[m].Bd[0] * vo;
            p1 = a[m].Ad[1][0] * s[0] + a[m].Ad[1][1] * s[1] + a[m].Bd[1] * vo;
            s[0] = b[m].Ad[0][0] * p0 + b[m].Ad[0][1] * p1 + b[m].Bd[0] * vn;
            s[1] = b[m].Ad[1][0] * p0 + b[m].Ad[1][1] * p1 + b[m].Bd[1] * vn;
        }
    }
}

void fesla_fit_residual(const fesla_axis_dyn *d, double rate_hz, const double *cmd,
                        const double *act, size_t n, size_t from, double *rms_um, double *max_um)
{
    double *y = malloc((n ? n : 1) * sizeof *y), ss = 0, mx = 0;
    if (!y) {
        *rms_um = *max_um = NAN;
        return;
    }
    fesla_axis_simulate(d, rate_hz, n ? cmd[0] : 0, cmd, n, y);
    for (size_t i = from; i < n; i++) {
        double r = act[i] - y[i];
        ss += r * r;
        mx = fmax(mx, fabs(r));
    }
    *rms_um = n > from ? sqrt(ss / (n - from)) : 0;
    *max_um = mx;
    free(y);
}

void fesla_fit_options_default(fesla_fit_options *o)
{
    memset(o, 0, sizeof *o);
    o->rate_hz = 20000;
    o->guess = (fesla_axis_dyn){100, 0.3, 1, 50e-6, 5, 0.05, 0};
    o->search = 1;
    o->max_iter = 60;
}

/* ---- parameters ------------------------------------------------------------------------- */

struct problem {
    const double *cmd, *act;
    size_t n;
    double rate, ref;
    int np;       /* 4, or 7 with the second mode */
    double *y;    /* scratch */
};

static void to_dyn(const double q[NP], double rate, fesla_axis_dyn *d)
{
    d->f_hz = exp(q[0]);
    d->zeta = exp(q[1]);
    d->gain = q[2];
    d->delay_s = fmax(0, q[3]) / rate;
    d->mode2_ratio = exp(q[4]);
    d->mode2_zeta = exp(q[5]);
    d->mode2_weight = q[6];
}

static void from_dyn(const fesla_axis_dyn *d, double rate, double q[NP])
{
    q[0] = log(d->f_hz);
    q[1] = log(d->zeta);
    q[2] = d->gain;
    q[3] = d->delay_s * rate;
    q[4] = log(d->mode2_ratio > 1 ? d->mode2_ratio : 5);
    q[5] = log(d->mode2_zeta > 0 ? d->mode2_zeta : 0.05);
    q[6] = d->mode2_weight;
}

/* Keep the search where the model means something. */
static void clamp_q(double q[NP], int np)
{
    q[1] = clampd(q[1], log(0.005), log(5));
    q[3] = clampd(q[3], 0, 100);
    if (np > 4) {
        q[4] = clampd(q[4], log(1.5), log(30));
        q[5] = clampd(q[5], log(0.003), log(1));
        q[6] = clampd(q[6], -0.3, 0.3);
    }
}

static void simulate_q(const struct problem *P, const double q[NP], double *y)
{
    fesla_axis_dyn d;
    to_dyn(q, P->rate, &d);
    if (P->np == 4)
        d.mode2_weight = 0;
    fesla_axis_simulate(&d, P->rate, P->ref, P->cmd, P->n, y);
}

static double cost_q(const struct problem *P, const double q[NP])
{
    simulate_q(P, q, P->y);
    double ss = 0;
    for (size_t i = 0; i < P->n; i++)
        ss += sqr(P->act[i] - P->y[i]);
    return ss;
}

/* Central-difference Jacobian columns into J[j] (n each), residual into r. */
static void jacobian(const struct problem *P, const double q[NP], double **J, double *r)
{
    static const double h[NP] = {1e-5, 1e-5, 1e-6, 1e-3, 1e-4, 1e-4, 1e-6};
    simulate_q(P, q, P->y);
    for (size_t i = 0; i < P->n; i++)
        r[i] = P->act[i] - P->y[i];
    for (int j = 0; j < P->np; j++) {
        double qp[NP], qm[NP];
        memcpy(qp, q, sizeof qp);
        memcpy(qm, q, sizeof qm);
        qp[j] += h[j], qm[j] -= h[j];
        simulate_q(P, qp, J[j]);
        simulate_q(P, qm, P->y);
        for (size_t i = 0; i < P->n; i++)
            J[j][i] = (J[j][i] - P->y[i]) / (2 * h[j]);
    }
}

/* Solve A x = b (np x np, symmetric positive definite) by Cholesky; -1 if it is not. */
static int solve(int np, double A[NP][NP], const double b[NP], double x[NP])
{
    double L[NP][NP] = {{0}};
    for (int i = 0; i < np; i++)
        for (int j = 0; j <= i; j++) {
            double s = A[i][j];
            for (int k = 0; k < j; k++)
                s -= L[i][k] * L[j][k];
            if (i == j) {
                if (!(s > 0))
                    return -1;
                L[i][i] = sqrt(s);
            } else {
                L[i][j] = s / L[j][j];
            }
        }
    double z[NP];
    for (int i = 0; i < np; i++) {
        double s = b[i];
        for (int k = 0; k < i; k++)
            s -= L[i][k] * z[k];
        z[i] = s / L[i][i];
    }
    for (int i = np - 1; i >= 0; i--) {
        double s = z[i];
        for (int k = i + 1; k < np; k++)
            s -= L[k][i] * x[k];
        x[i] = s / L[i][i];
    }
    return 0;
}

static int invert(int np, double A[NP][NP], double Ai[NP][NP])
{
    for (int c = 0; c < np; c++) {
        double e[NP] = {0}, x[NP];
        e[c] = 1;
        if (solve(np, A, e, x))
            return -1;
        for (int r = 0; r < np; r++)
            Ai[r][c] = x[r];
    }
    return 0;
}

/* ---- Levenberg-Marquardt ---------------------------------------------------------------- */

struct lm {
    double *J[NP], *r;
    double N[NP][NP], g[NP];
};

static void normal_eq(const struct problem *P, struct lm *L)
{
    for (int a = 0; a < P->np; a++) {
        double s = 0;
        for (size_t i = 0; i < P->n; i++)
            s += L->J[a][i] * L->r[i];
        L->g[a] = s;
        for (int b = 0; b <= a; b++) {
            double t = 0;
            for (size_t i = 0; i < P->n; i++)
                t += L->J[a][i] * L->J[b][i];
            L->N[a][b] = L->N[b][a] = t;
        }
    }
}

static int levenberg(const struct problem *P, struct lm *L, double q[NP], int max_iter)
{
    double cost = cost_q(P, q), lambda = 1e-3;
    int it = 0;
    for (; it < max_iter; it++) {
        jacobian(P, q, L->J, L->r);
        normal_eq(P, L);
        int accepted = 0;
        double newcost = cost;
        for (int tries = 0; tries < 12 && !accepted; tries++) {
            double A[NP][NP], step[NP], qn[NP];
            for (int a = 0; a < P->np; a++)
                for (int b = 0; b < P->np; b++)
                    A[a][b] = L->N[a][b] + (a == b ? lambda * (L->N[a][a] + 1e-12) : 0);
            if (solve(P->np, A, L->g, step)) {
                lambda *= 10;
                continue;
            }
            memcpy(qn, q, sizeof qn);
            for (int a = 0; a < P->np; a++)
                qn[a] += step[a];
            clamp_q(qn, P->np);
            newcost = cost_q(P, qn);
            if (newcost < cost) {
                memcpy(q, qn, sizeof qn);
                lambda = fmax(lambda / 5, 1e-9);
                accepted = 1;
            } else {
                lambda *= 6;
            }
        }
        if (!accepted)
            break;
        int done = cost - newcost < 1e-10 * cost + 1e-30;
        cost = newcost;
        if (done)
            break;
    }
    jacobian(P, q, L->J, L->r); /* at the final estimate, for the covariance */
    normal_eq(P, L);
    return it;
}

/* A coarse grid about the guess: the prior may be far off (a wrong stage, a loose mount). */
static void search(const struct problem *P, double q[NP])
{
    static const double fs[] = {0.55, 0.65, 0.75, 0.85, 0.93, 1, 1.08, 1.18, 1.3, 1.45, 1.65};
    static const double zs[] = {0.3, 0.6, 1, 1.6, 2.5};
    double best = INFINITY, q0[NP], bq[NP];
    memcpy(q0, q, sizeof q0);
    memcpy(bq, q, sizeof bq);
    for (size_t i = 0; i < sizeof fs / sizeof fs[0]; i++)
        for (size_t j = 0; j < sizeof zs / sizeof zs[0]; j++) {
            double t[NP];
            memcpy(t, q0, sizeof t);
            t[0] += log(fs[i]);
            t[1] += log(zs[j]);
            double c = cost_q(P, t);
            if (c < best)
                best = c, memcpy(bq, t, sizeof bq);
        }
    memcpy(q, bq, sizeof bq);
}

/* The second resonance: from the three starting ratios that explain most, fit everything
 * together and keep the best (one start can end in a wrong basin, e.g. a "resonance" just
 * above the first with a negative weight). */
static int fit_second_mode(struct problem *P, struct lm *L, double q[NP], int max_iter)
{
    static const double rs[] = {2, 2.8, 3.8, 5, 6.5, 8.5, 11, 15};
    enum { NR = sizeof rs / sizeof rs[0] };
    double cost[NR], tq[NR][NP], best = INFINITY, bq[NP];
    int it = 0;
    P->np = NP;
    for (int i = 0; i < NR; i++) {
        memcpy(tq[i], q, sizeof tq[i]);
        tq[i][4] = log(rs[i]), tq[i][5] = log(0.05), tq[i][6] = 0.01;
        cost[i] = cost_q(P, tq[i]);
    }
    memcpy(bq, q, sizeof bq);
    for (int round = 0; round < 3; round++) {
        int pick = -1;
        for (int i = 0; i < NR; i++)
            if (cost[i] < INFINITY && (pick < 0 || cost[i] < cost[pick]))
                pick = i;
        if (pick < 0)
            break;
        cost[pick] = INFINITY;
        it += levenberg(P, L, tq[pick], max_iter);
        double c = cost_q(P, tq[pick]);
        if (c < best)
            best = c, memcpy(bq, tq[pick], sizeof bq);
    }
    memcpy(q, bq, sizeof bq);
    jacobian(P, q, L->J, L->r); /* at the kept estimate, for the covariance */
    normal_eq(P, L);
    return it;
}

/* Sandwich covariance by batch means over blocks of b samples. */
static int covariance(const struct problem *P, const struct lm *L, double C[NP][NP])
{
    int np = P->np;
    double Ni[NP][NP], M[NP][NP] = {{0}};
    double N[NP][NP];
    memcpy(N, L->N, sizeof N);
    if (invert(np, N, Ni))
        return -1;
    size_t b = (size_t)clampd((double)P->n / 30, 100, 1000);
    for (size_t s = 0; s < P->n; s += b) {
        double g[NP] = {0};
        for (size_t i = s; i < s + b && i < P->n; i++)
            for (int a = 0; a < np; a++)
                g[a] += L->J[a][i] * L->r[i];
        for (int a = 0; a < np; a++)
            for (int c = 0; c < np; c++)
                M[a][c] += g[a] * g[c];
    }
    for (int a = 0; a < np; a++)
        for (int c = 0; c < np; c++) {
            double s = 0;
            for (int k = 0; k < np; k++)
                for (int l = 0; l < np; l++)
                    s += Ni[a][k] * M[k][l] * Ni[l][c];
            C[a][c] = s;
        }
    return 0;
}

static int check_record(const double *cmd, const double *act, size_t n, double rate,
                        fesla_error *err)
{
    char v[48];
    if (n < 200) {
        snprintf(v, sizeof v, "%zu", n);
        fesla__error(err, "trace", v, "too short to identify (needs at least 200 samples)");
        return -1;
    }
    if (!(rate >= 100 && rate <= 1e6)) {
        snprintf(v, sizeof v, "%g", rate);
        fesla__error(err, "rate_hz", v, "must be in [100, 1e6]");
        return -1;
    }
    for (size_t i = 0; i < n; i++)
        if (!isfinite(cmd[i]) || !isfinite(act[i])) {
            snprintf(v, sizeof v, "sample %zu", i);
            fesla__error(err, "trace", v, "is not finite");
            return -1;
        }
    return 0;
}

int fesla_fit_axis(const double *cmd, const double *act, size_t n, const fesla_fit_options *o,
                   fesla_axis_fit *out, fesla_error *err)
{
    memset(out, 0, sizeof *out);
    if (check_record(cmd, act, n, o->rate_hz, err))
        return -1;
    double ss = 0;
    for (size_t i = 0; i < n; i++)
        ss += sqr(cmd[i] - cmd[0]);
    out->motion_um = sqrt(ss / n);
    if (out->motion_um < 1e-4) {
        char v[48];
        snprintf(v, sizeof v, "%.3g um rms", out->motion_um);
        fesla__error(err, "trace", v, "the command hardly moves: nothing to identify");
        return -1;
    }
    struct problem P = {cmd, act, n, o->rate_hz, cmd[0], 4, malloc(n * sizeof(double))};
    struct lm L = {{0}, malloc(n * sizeof(double)), {{0}}, {0}};
    int oom = !P.y || !L.r;
    for (int j = 0; j < NP; j++)
        oom |= !(L.J[j] = malloc(n * sizeof(double)));
    int rc = -1;
    if (oom) {
        fesla__error(err, "fit", "", "out of memory");
        goto out;
    }
    double q[NP];
    fesla_axis_dyn g = o->guess;
    if (!(g.f_hz > 0) || !(g.zeta > 0)) {
        fesla__error(err, "guess", "", "needs a positive frequency and damping");
        goto out;
    }
    from_dyn(&g, P.rate, q);
    if (o->search)
        search(&P, q);
    int it = levenberg(&P, &L, q, o->max_iter > 0 ? o->max_iter : 60);
    if (o->second_mode)
        it += fit_second_mode(&P, &L, q, o->max_iter > 0 ? o->max_iter : 60);
    double C[NP][NP];
    if (covariance(&P, &L, C)) {
        fesla__error(err, "fit", "", "the trace does not determine the parameters (singular)");
        goto out;
    }
    to_dyn(q, P.rate, &out->d);
    if (P.np == 4)
        out->d.mode2_weight = 0, out->d.mode2_ratio = 0, out->d.mode2_zeta = 0;
    out->sd_f_hz = out->d.f_hz * sqrt(C[0][0]);
    out->sd_zeta = out->d.zeta * sqrt(C[1][1]);
    out->sd_gain = sqrt(C[2][2]);
    out->sd_delay_s = sqrt(C[3][3]) / P.rate;
    if (P.np > 4) {
        out->sd_mode2_ratio = out->d.mode2_ratio * sqrt(C[4][4]);
        out->sd_mode2_zeta = out->d.mode2_zeta * sqrt(C[5][5]);
        out->sd_mode2_weight = sqrt(C[6][6]);
    }
    out->iterations = it;
    double rs = 0, mx = 0;
    for (size_t i = 0; i < n; i++)
        rs += sqr(L.r[i]), mx = fmax(mx, fabs(L.r[i]));
    out->rms_um = sqrt(rs / n);
    out->max_um = mx;
    rc = 0;
out:
    free(P.y), free(L.r);
    for (int j = 0; j < NP; j++)
        free(L.J[j]);
    return rc;
}

int fesla_identify_fit(const fesla_identify_options *o, const fesla_model *prior, int k,
                       const double (*cmd)[3], const double (*act)[3], size_t n,
                       fesla_axis_fit *fit, double *validation_rms_um, fesla_error *err)
{
    size_t nf = fesla_excite_length(&o->excite);
    char v[48];
    if (n != fesla_identify_wave_length(o)) {
        snprintf(v, sizeof v, "%zu samples", n);
        fesla__error(err, "trace", v, "is not the identification wave's length");
        return -1;
    }
    double *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a);
    if (!c || !a) {
        free(c), free(a);
        fesla__error(err, "identify", "", "out of memory");
        return -1;
    }
    for (size_t i = 0; i < n; i++)
        c[i] = cmd[i][k], a[i] = act[i][k];
    fesla_fit_options fo;
    fesla_fit_options_default(&fo);
    fo.rate_hz = o->excite.rate_hz;
    const fesla_axis_model *am = &prior->axis[k];
    fo.guess = (fesla_axis_dyn){am->f_hz, am->zeta, am->gain, am->delay_s, 0, 0, 0};
    fo.second_mode = o->second_mode;
    int rc = fesla_fit_axis(c, a, nf, &fo, fit, err);
    if (!rc) {
        double mx;
        fesla_fit_residual(&fit->d, fo.rate_hz, c, a, n, nf, validation_rms_um, &mx);
    }
    free(c), free(a);
    return rc;
}
