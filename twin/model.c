/* model.c — the time stepping of the twin, mean-field and stochastic, with the MT front.
 *
 * Equations (STAR Methods II.iii, [1]-[3]):
 *   eta y' = f0 M <xi_y P> + F_ext                          force balance, no inertia
 *   P'     = Omega (1 - P) - kappa P                        each FG
 *   Omega  = [y' cos(phi) + Vg (W - y cos(phi)) / d]_+ chi(d) (gamma / Vg) exp(-d lambda / Vg)
 * for an FG at polar angle phi and distance d, and Omega = 0 where the MT front has not reached
 * the cortex (II.v). The paper steps this with forward Euler; we use a second-order
 * exponential midpoint rule instead: P is advanced exactly for a rate frozen at the midpoint,
 * which stays stable where Omega is large (a centrosome near the cortex) and makes the step
 * needed for a given accuracy several times longer (docs/twin.md has the convergence study).
 * The front moves out at Vg and is clamped by the cortex; a cortex cell is in contact by linear
 * interpolation of its neighbours' contact flags in the centrosome's frame.
 *
 * The stochastic version keeps M discrete FGs on a seeded spherical Fibonacci lattice (even
 * coverage, so no spurious net pull at the centre); each binds with probability
 * 1 - exp(-Omega dt) and unbinds with 1 - exp(-kappa dt) per step.
 */
#include "internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void fesla_twin_config_default(fesla_twin_config *c)
{
    *c = (fesla_twin_config){.n_polar = 64, .n_azimuth = 1, .dt = 0, .stochastic = 0, .seed = 1};
}

/* The fastest rate the explicit part of the scheme sees: the pull's own restoring rate and its
 * feedback through Omega (both grow with M), and the modes themselves. The FG exchange rate
 * Omega + kappa is not one of them: P is advanced exactly for a frozen rate. */
static double fastest_rate(const fesla_twin_params *p)
{
    fesla_twin_linear L;
    if (fesla_twin_linearise(p, &L, NULL))
        return 1;
    double a = p->M * p->f0 / (3 * p->eta);
    double r1 = 2 * a * L.P_bar / p->W, r2 = p->kappa * L.P_bar * a / p->Vg;
    /* and the slow mode and the oscillation; the fast root is the FG exchange when that is fast */
    return fmax(fmax(r1, r2), fmax(fabs(L.sigma_re[0]), fabs(L.sigma_im[0])));
}

double fesla_twin_max_dt(const fesla_twin_params *p, int stochastic)
{
    (void)stochastic;
    return 1.0 / fastest_rate(p);
}

double fesla_twin_default_dt(const fesla_twin_params *p, int stochastic)
{
    double dt = fmin(0.5, 0.3 / fastest_rate(p));
    return stochastic ? fmin(dt, 0.05) : dt;
}

/* Distance from a centrosome at y to the cortex along direction u1 = cos(phi'). */
double twin_cortex_along(double W, double y, double u1)
{
    double s2 = 1 - u1 * u1;
    return -y * u1 + sqrt(fmax(W * W - y * y * s2, 0));
}

static void point_geom(const struct fesla_twin *t, double y, double u, struct band_geom *b)
{
    const fesla_twin_params *p = &t->p;
    double W = p->W;
    double d = sqrt(fmax(W * W - 2 * W * y * u + y * y, 1e-300));
    b->d = d;
    b->xi_y = (W * u - y) / d;
    b->vn0 = p->Vg * (W - y * u) / d;
    b->g = twin_chi(d, p->r) * p->gamma / p->Vg * exp(-d * p->lambda / p->Vg);
    /* where its direction u' falls on the front grid (bands of width 2/n in u') */
    int n = t->n;
    double u1 = (W * u - y) / d, jf = (1 - u1) * n / 2 - 0.5;
    int j0 = (int)floor(jf);
    double w = jf - j0;
    if (n == 1)
        j0 = 0, w = 0;
    else if (j0 < 0)
        j0 = 0, w = 0;
    else if (j0 >= n - 1)
        j0 = n - 2, w = 1;
    b->j0 = j0;
    b->w = w;
}

void twin_geometry(const struct fesla_twin *t, double y, struct band_geom *bg)
{
    for (int i = 0; i < t->n; i++)
        point_geom(t, y, t->u[i], &bg[i]);
}

double twin_contact(const struct fesla_twin *t, int k, const struct band_geom *b, const double *flag)
{
    const double *f = flag + (size_t)k * t->n;
    if (t->n == 1)
        return f[0];
    return (1 - b->w) * f[b->j0] + b->w * f[b->j0 + 1];
}

static double y_limit(const fesla_twin_params *p) { return p->W - fmax(p->r, 1e-3 * p->W); }

/* Front contact flags (1 in contact) for fronts D advanced by `ahead` seconds, centrosome at y. */
static void contact_flags(struct fesla_twin *t, double y, double ahead, double *flag)
{
    double tol = 1e-9 * t->p.W;
    for (int j = 0; j < t->n; j++)
        t->dcx[j] = twin_cortex_along(t->p.W, y, t->u[j]);
    for (int k = 0; k < t->na; k++)
        for (int j = 0; j < t->n; j++) {
            size_t c = (size_t)k * t->n + j;
            flag[c] = t->D[c] + t->p.Vg * ahead >= t->dcx[j] - tol;
        }
}

/* The end of a step, the centrosome already moved: the front out at Vg, never past the cortex. */
static void advance_fronts(struct fesla_twin *t, double h)
{
    for (int j = 0; j < t->n; j++)
        t->dcx[j] = twin_cortex_along(t->p.W, t->y, t->u[j]);
    for (int k = 0; k < t->na; k++)
        for (int j = 0; j < t->n; j++) {
            size_t c = (size_t)k * t->n + j;
            t->D[c] = fmin(t->D[c] + t->p.Vg * h, t->dcx[j]);
        }
    t->t += h;
}

/* ---- mean-field ---------------------------------------------------------------------------- */

static double mf_force(const struct fesla_twin *t, const struct band_geom *bg, const double *P)
{
    double sum = 0;
    for (int i = 0; i < t->n; i++) {
        double s = 0;
        for (int k = 0; k < t->na; k++)
            s += P[(size_t)k * t->n + i];
        sum += bg[i].xi_y * s;
    }
    return t->p.M * t->p.f0 / ((double)t->n * t->na) * sum + t->f_ext;
}

/* out = P advanced by h with the rates of a centrosome at velocity v (geometry bg, contact flag),
 * each cell exactly for its rate frozen over h. */
static void mf_exp_step(const struct fesla_twin *t, const struct band_geom *bg, const double *flag,
                        double v, const double *P, double h, double *out)
{
    double kap = t->p.kappa, e_free = exp(-kap * h);
    for (int i = 0; i < t->n; i++) {
        const struct band_geom *b = &bg[i];
        double vn = v * t->u[i] + b->vn0, om = vn > 0 ? vn * b->g : 0;
        double e_full = exp(-(om + kap) * h), pinf = om / (om + kap);
        for (int k = 0; k < t->na; k++) {
            size_t c = (size_t)k * t->n + i;
            double cf = twin_contact(t, k, b, flag);
            if (cf >= 1)
                out[c] = pinf + (P[c] - pinf) * e_full;
            else if (cf <= 0)
                out[c] = P[c] * e_free;
            else {
                double o = om * cf, pi = o / (o + kap);
                out[c] = pi + (P[c] - pi) * exp(-(o + kap) * h);
            }
        }
    }
}

static double clamp_y(const struct fesla_twin *t, double y)
{
    double lim = y_limit(&t->p);
    return y > lim ? lim : y < -lim ? -lim : y;
}

static void mf_step(struct fesla_twin *t, double h)
{
    size_t cells = (size_t)t->n * t->na;
    double *flag = t->k1, *Ph = t->P1;
    /* stage 1: the rates now, half a step */
    twin_geometry(t, t->y, t->bg);
    contact_flags(t, t->y, 0, flag);
    double v0 = mf_force(t, t->bg, t->P) / t->p.eta;
    mf_exp_step(t, t->bg, flag, v0, t->P, h / 2, Ph);
    double yh = clamp_y(t, t->y + v0 * h / 2);
    /* stage 2: the rates at the midpoint carry the whole step */
    twin_geometry(t, yh, t->bg);
    contact_flags(t, yh, h / 2, flag);
    double vh = mf_force(t, t->bg, Ph) / t->p.eta;
    mf_exp_step(t, t->bg, flag, vh, t->P, h, Ph);
    memcpy(t->P, Ph, cells * sizeof *Ph);
    t->y = clamp_y(t, t->y + vh * h);
    advance_fronts(t, h);
}

/* ---- stochastic ---------------------------------------------------------------------------- */

static double fg_force(const struct fesla_twin *t, double y)
{
    double W = t->p.W, sum = 0;
    for (int i = 0; i < t->nfg; i++) {
        const struct fg *g = &t->fgs[i];
        if (!g->bound)
            continue;
        double d = sqrt(fmax(W * W - 2 * W * y * g->u + y * y, 1e-300));
        sum += (W * g->u - y) / d;
    }
    return t->p.f0 * sum + t->f_ext;
}

static void st_step(struct fesla_twin *t, double h)
{
    double *flag = t->k1;
    contact_flags(t, t->y, 0, flag);
    double v0 = fg_force(t, t->y) / t->p.eta;
    double yh = clamp_y(t, t->y + v0 * h / 2);
    double vh = fg_force(t, yh) / t->p.eta;
    double p_off = 1 - exp(-t->p.kappa * h);
    for (int i = 0; i < t->nfg; i++) {
        struct fg *g = &t->fgs[i];
        if (g->bound) {
            if (twin_uniform(&t->rng) < p_off)
                g->bound = false;
            continue;
        }
        struct band_geom b;
        point_geom(t, t->y, g->u, &b);
        double vn = v0 * g->u + b.vn0, om = vn > 0 ? vn * b.g : 0;
        om *= twin_contact(t, g->k, &b, flag);
        if (om > 0 && twin_uniform(&t->rng) < 1 - exp(-om * h))
            g->bound = true;
    }
    t->y = clamp_y(t, t->y + vh * h);
    advance_fronts(t, h);
}

/* ---- life cycle ---------------------------------------------------------------------------- */

static int check_config(const fesla_twin_params *p, const fesla_twin_config *c, fesla_twin_error *e)
{
    if (c->n_polar < 2 || c->n_polar > 4096)
        return twin_fail(e, "n_polar", "must be in [2, 4096]", "%d", c->n_polar);
    if (c->n_azimuth < 1 || c->n_azimuth > 512)
        return twin_fail(e, "n_azimuth", "must be in [1, 512]", "%d", c->n_azimuth);
    if ((size_t)c->n_polar * c->n_azimuth > (1u << 20))
        return twin_fail(e, "n_azimuth", "makes more than 2^20 cells with n_polar", "%d",
                         c->n_azimuth);
    if (c->stochastic != 0 && c->stochastic != 1)
        return twin_fail(e, "stochastic", "must be 0 or 1", "%d", c->stochastic);
    if (c->dt != 0) {
        double lim = fesla_twin_max_dt(p, c->stochastic);
        if (!(c->dt > 0) || !isfinite(c->dt))
            return twin_fail(e, "dt", "must be > 0 (or 0 for the default)", "%g", c->dt);
        if (c->dt > lim) {
            char prob[128];
            snprintf(prob, sizeof prob, "must be <= %.3g s for these parameters (stability)", lim);
            return twin_fail(e, "dt", prob, "%g", c->dt);
        }
    }
    if (c->stochastic && p->M > 1e6)
        return twin_fail(e, "M", "must be <= 1e6 force generators in the stochastic version", "%g",
                         p->M);
    return 0;
}

static void place_fgs(struct fesla_twin *t)
{
    /* spherical Fibonacci lattice with a seeded twist: even coverage, no preferred direction */
    double twist = 2 * M_PI * twin_uniform(&t->rng), golden = M_PI * (3 - sqrt(5.0));
    for (int i = 0; i < t->nfg; i++) {
        struct fg *g = &t->fgs[i];
        g->u = 1 - (2.0 * i + 1) / t->nfg;
        g->az = fmod(twist + golden * i, 2 * M_PI);
        double s = sqrt(fmax(1 - g->u * g->u, 0));
        g->x = t->p.W * s * cos(g->az), g->z = t->p.W * s * sin(g->az);
        g->k = (int)(g->az / (2 * M_PI) * t->na);
        if (g->k >= t->na)
            g->k = t->na - 1;
    }
}

fesla_twin *fesla_twin_new(const fesla_twin_params *p, const fesla_twin_config *c, double y0,
                           fesla_twin_error *err)
{
    if (fesla_twin_params_check(p, err) || check_config(p, c, err))
        return NULL;
    if (!isfinite(y0) || fabs(y0) > y_limit(p))
        return twin_fail(err, "y0", "must be inside the cell, |y0| <= W - max(r, W/1000)", "%g", y0),
               NULL;
    struct fesla_twin *t = calloc(1, sizeof *t);
    if (!t)
        return twin_fail(err, "twin", "out of memory", "%d", c->n_polar), NULL;
    t->p = *p;
    t->c = *c;
    if (t->c.dt == 0)
        t->c.dt = fesla_twin_default_dt(p, c->stochastic);
    t->n = c->n_polar, t->na = c->n_azimuth;
    t->y = y0;
    t->rng = c->seed * 0x9e3779b97f4a7c15ull ^ 0x7717;
    size_t cells = (size_t)t->n * t->na;
    t->u = malloc(t->n * sizeof *t->u);
    t->P = calloc(cells, sizeof *t->P);
    t->D = calloc(cells, sizeof *t->D);
    t->P1 = calloc(cells, sizeof *t->P1);
    t->k1 = calloc(cells, sizeof *t->k1);
    t->dcx = calloc(t->n, sizeof *t->dcx);
    t->bg = calloc(t->n, sizeof *t->bg);
    if (c->stochastic) {
        t->nfg = (int)llround(p->M);
        t->fgs = calloc(t->nfg ? t->nfg : 1, sizeof *t->fgs);
    }
    if (!t->u || !t->P || !t->D || !t->P1 || !t->k1 || !t->dcx || !t->bg ||
        (c->stochastic && !t->fgs)) {
        fesla_twin_free(t);
        return twin_fail(err, "twin", "out of memory", "%zu cells", cells), NULL;
    }
    for (int i = 0; i < t->n; i++)
        t->u[i] = 1 - (2.0 * i + 1) / t->n;
    /* held at y0 until steady: every front at the cortex, every FG at its equilibrium */
    twin_geometry(t, y0, t->bg);
    for (int i = 0; i < t->n; i++) {
        double om = t->bg[i].vn0 * t->bg[i].g, d1 = twin_cortex_along(p->W, y0, t->u[i]);
        for (int k = 0; k < t->na; k++) {
            t->P[(size_t)k * t->n + i] = om / (om + p->kappa);
            t->D[(size_t)k * t->n + i] = d1;
        }
    }
    if (c->stochastic) {
        place_fgs(t);
        for (int i = 0; i < t->nfg; i++) {
            struct band_geom b;
            point_geom(t, y0, t->fgs[i].u, &b);
            double om = b.vn0 * b.g;
            t->fgs[i].bound = twin_uniform(&t->rng) < om / (om + p->kappa);
        }
    }
    return t;
}

void fesla_twin_free(fesla_twin *t)
{
    if (!t)
        return;
    free(t->u), free(t->P), free(t->D), free(t->P1), free(t->k1), free(t->dcx), free(t->bg);
    free(t->fgs);
    free(t);
}

int fesla_twin_take_state(fesla_twin *dst, const fesla_twin *src, fesla_twin_error *err)
{
    if (src->na != 1 || src->c.stochastic)
        return twin_fail(err, "src", "must be an axisymmetric mean-field twin", "%d sectors",
                         src->na);
    if (src->n != dst->n || memcmp(&src->p, &dst->p, sizeof src->p))
        return twin_fail(err, "src", "must have the same parameters and n_polar", "n_polar %d",
                         src->n);
    dst->t = src->t, dst->y = src->y, dst->v = src->v;
    for (int k = 0; k < dst->na; k++) {
        memcpy(dst->P + (size_t)k * dst->n, src->P, dst->n * sizeof *dst->P);
        memcpy(dst->D + (size_t)k * dst->n, src->D, dst->n * sizeof *dst->D);
    }
    for (int f = 0; f < dst->nfg; f++) {
        struct fg *g = &dst->fgs[f];
        int i = (int)((1 - g->u) * dst->n / 2);
        i = i < 0 ? 0 : i >= dst->n ? dst->n - 1 : i;
        g->bound = twin_uniform(&dst->rng) < src->P[i];
    }
    return 0;
}

void fesla_twin_set_force(fesla_twin *t, double f) { t->f_ext = isfinite(f) ? f : 0; }

void fesla_twin_advance(fesla_twin *t, double t_end)
{
    if (!isfinite(t_end))
        return;
    double dt = t->c.dt;
    while (t->t < t_end - 1e-12 * (1 + fabs(t_end))) {
        double h = t_end - t->t;
        if (h > dt * (1 + 1e-9))
            h = dt;
        if (t->c.stochastic)
            st_step(t, h);
        else
            mf_step(t, h);
    }
}

/* ---- what can be observed ------------------------------------------------------------------ */

void fesla_twin_state_get(const fesla_twin *t, fesla_twin_state *s)
{
    *s = (fesla_twin_state){.t_s = t->t, .y_um = t->y};
    double W = t->p.W, up = 0, down = 0, bound = 0;
    if (t->c.stochastic) {
        for (int i = 0; i < t->nfg; i++) {
            const struct fg *g = &t->fgs[i];
            if (!g->bound)
                continue;
            bound++;
            double d = sqrt(fmax(W * W - 2 * W * t->y * g->u + t->y * t->y, 1e-300));
            double f = t->p.f0 * (W * g->u - t->y) / d;
            *(W * g->u > t->y ? &up : &down) += f;
        }
        s->bound = t->nfg ? bound / t->nfg : 0;
    } else {
        double per = t->p.M * t->p.f0 / ((double)t->n * t->na);
        for (int i = 0; i < t->n; i++) {
            struct band_geom b;
            point_geom(t, t->y, t->u[i], &b);
            double sum = 0;
            for (int k = 0; k < t->na; k++)
                sum += t->P[(size_t)k * t->n + i];
            bound += sum;
            *(W * t->u[i] > t->y ? &up : &down) += per * b.xi_y * sum;
        }
        s->bound = bound / ((double)t->n * t->na);
    }
    s->force_up_pN = up, s->force_down_pN = down;
    s->v_um_s = (up + down + t->f_ext) / t->p.eta;
    double lost = 0;
    for (int j = 0; j < t->n; j++) {
        double d1 = twin_cortex_along(W, t->y, t->u[j]);
        for (int k = 0; k < t->na; k++)
            lost += t->D[(size_t)k * t->n + j] < d1 - 1e-9 * W;
    }
    s->front_lost = lost / ((double)t->n * t->na);
}

static void dir_cell(const struct fesla_twin *t, const double dir[3], double *u1, int *k, int *j)
{
    double norm = sqrt(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
    *u1 = norm > 0 ? dir[1] / norm : 1;
    if (*u1 > 1)
        *u1 = 1;
    if (*u1 < -1)
        *u1 = -1;
    double az = atan2(dir[2], dir[0]);
    if (az < 0)
        az += 2 * M_PI;
    *k = (int)(az / (2 * M_PI) * t->na);
    if (*k >= t->na)
        *k = t->na - 1;
    *j = (int)((1 - *u1) * t->n / 2);
    if (*j >= t->n)
        *j = t->n - 1;
}

double fesla_twin_front(const fesla_twin *t, const double dir[3])
{
    double u1;
    int k, j;
    dir_cell(t, dir, &u1, &k, &j);
    double gap = twin_cortex_along(t->p.W, t->y, t->u[j]) - t->D[(size_t)k * t->n + j];
    return fmax(twin_cortex_along(t->p.W, t->y, u1) - fmax(gap, 0), 0);
}

double fesla_twin_cortex_distance(const fesla_twin *t, const double dir[3])
{
    double u1;
    int k, j;
    dir_cell(t, dir, &u1, &k, &j);
    return twin_cortex_along(t->p.W, t->y, u1);
}

double fesla_twin_bound_at(const fesla_twin *t, const double dir[3])
{
    double u1;
    int k, j;
    dir_cell(t, dir, &u1, &k, &j);
    double d1 = twin_cortex_along(t->p.W, t->y, u1), u = (t->y + d1 * u1) / t->p.W;
    int i = (int)((1 - u) * t->n / 2);
    i = i < 0 ? 0 : i >= t->n ? t->n - 1 : i;
    if (!t->c.stochastic)
        return t->P[(size_t)k * t->n + i];
    /* the bound share of the FGs in that cell */
    int in = 0, bound = 0;
    for (int f = 0; f < t->nfg; f++) {
        const struct fg *g = &t->fgs[f];
        int gi = (int)((1 - g->u) * t->n / 2);
        if (g->k == k && (gi == i || (gi >= t->n && i == t->n - 1)))
            in++, bound += g->bound;
    }
    return in ? (double)bound / in : 0;
}
