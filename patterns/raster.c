/* raster.c — how each surface is covered, and how fast each part of the path may go.
 *
 * The shape of the raster matters as much as the time law. On a stage that is off its model by
 * 10 % in frequency or 30 % in damping, fed-forward motion still lags or leads by a fraction of a
 * millisecond times its speed, and overshoots by a fraction of a microsecond per unit of
 * acceleration. Those errors are harmless while they point along the surface, and fatal where
 * they point off it. So:
 *   - planes: straight serpentine lines; motion stays in the plane, so the only sensitive
 *     places are the patch edges, which are crossed slowly in settled constant-speed zones;
 *   - arcs: rings about the axis at constant speed (curvature makes the normal error, so the
 *     ring speed is capped by the normal budget), serpentine between the span edges;
 *   - cylinders: one continuous helix, which never crosses an edge;
 *   - cups: one continuous spiral about the opening, which never crosses an edge either.
 * Spacings come from the ablation voxel (an ellipsoid, long along the optical axis) so that
 * the surface is covered between passes; each spacing is shrunk for the normal error the
 * worst model may make. Pieces extend beyond the patch: the robust gate in plan.c decides
 * pulse by pulse whether every model of the family is on the surface.
 */
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define EDGE_K 0.80    /* share of the edge budget the lag spread may use; the rest is ringing */
#define BAND_K 0.92    /* share of a pass's covering half-width used as spacing */

/* Spread of the along-track lag for motion along unit d. */
static double lag_spread(const struct design *D, const double d[3])
{
    double s = 0;
    for (int k = 0; k < 3; k++)
        s += D->tau_spread[k] * d[k] * d[k];
    return fmax(s, 1e-7);
}

/* Voxel radius shrunk for a pulse that lands delta off the surface along n. */
static double shrunk(double r, double delta, double rn)
{
    double f = 1 - sqr(delta / rn);
    return r * sqrt(fmax(f, 0.05));
}

/* Half-width covered by a pass of pulses spaced d along it. */
static double band(double rq, double rt, double d)
{
    return rq * sqrt(fmax(1 - sqr(d / (2 * rt)), 0.05)) * BAND_K;
}

/* Largest speed at which an edge can be crossed while moving along d: the family's lag spread
 * must fit into the tolerance beyond the edge plus what the voxel still covers inside. */
static double edge_speed(const struct design *D, const double d[3], double eps_cov)
{
    return EDGE_K * (D->tol_gate + eps_cov) / lag_spread(D, d) * D->speed;
}

/* Worst relative radius error of steady rotation at rate W over the family, on the axes a ring
 * in the plane of e1, e2 uses: after the centred feed-forward the stage gain is
 * |G_m(iW) (1 + tau iW - kappa W^2)|, which is 1 only for the model the feed-forward inverts.
 * Exact at any rate, where the quasi-static estimate fails near resonance. */
static double rotation_error(const struct design *D, const double e1[3], const double e2[3],
                             double W)
{
    double worst = 0;
    for (int k = 0; k < 3; k++) {
        if (fabs(e1[k]) + fabs(e2[k]) < 1e-9)
            continue;
        double complex C = (1 + I * W * D->ff->tau[k] - W * W * D->ff->kappa[k]) / D->ff->gain[k];
        for (int m = 0; m < D->fam->n; m++) {
            const struct axis_params *ap = &D->fam->m[m].ax[k];
            double w = 2 * M_PI * ap->f_hz, z = ap->zeta;
            /* the delay turns the ring, it does not change its radius */
            double complex G = ap->gain * w * w / (w * w - W * W + 2 * I * z * w * W);
            worst = fmax(worst, fabs(cabs(G * C) - 1));
        }
    }
    return worst;
}

/* Normal error per unit speed of motion along t on a surface with normal n when z lags
 * differently from x and y: the box varies z independently of the lateral axes, and since
 * n.t = 0 the error is n_z t_z (lag_z - lag_xy) v, at most |n_z t_z| (s_z + s_xy) / 2 v for
 * the centred feed-forward with lag spreads s. `nt` is (a bound of) |n_z t_z|. */
static double cross_lag(const struct design *D, double nt)
{
    return fabs(nt) * (D->tau_spread[2] + fmax(D->tau_spread[0], D->tau_spread[1])) / 2;
}

/* Fastest steady speed on a ring of radius rho whose radius error, scaled by `normal` (the
 * share of it that points off the surface), stays within the normal budget. */
static double ring_speed_limit(const struct design *D, const double e1[3], const double e2[3],
                               double rho, double normal)
{
    double budget = D->normal_budget_um * D->speed;
    /* On a ring in the plane of e1, e2, |n_z t_z| peaks at (e1_z^2 + e2_z^2) / 2, but at the
     * ring rates that matter the quasi-static lag overstates the error several times (the
     * cylinder about y keeps 0.08 um at every corner at twice the speed it would allow):
     * the gate holds accuracy, verification the coverage, so only a tenth of it counts. */
    double xl = 0.1 * cross_lag(D, normal * (sqr(e1[2]) + sqr(e2[2])) / 2);
    double lo = 0, hi = 2 * M_PI * 1e4;
    for (int k = 0; k < 3; k++)
        hi = fmin(hi, 2 * M_PI * fmin(D->model->box[k].f_hz[0], D->model->axis[k].f_hz));
    hi *= 0.9; /* never rotate at the resonance */
#define RING_OK(W) (normal * rho * rotation_error(D, e1, e2, (W)) + xl * (W) * rho <= budget)
    if (RING_OK(hi))
        lo = hi;
    else
        for (int i = 0; i < 40; i++) {
            double mid = (lo + hi) / 2;
            if (RING_OK(mid))
                lo = mid;
            else
                hi = mid;
        }
#undef RING_OK
    double v = lo * rho;
    v = fmin(v, sqrt(D->amax * 0.9 * rho));
    v = fmin(v, cbrt(D->jmax * 0.9 * rho * rho));
    return v;
}

static double cut_speed(const struct design *D, const struct part *p)
{
    return fmin(p->spacing_um * D->rep_hz * 0.98, D->vmax * 0.95);
}

void traj_move(struct traj *tr, const struct kstate *b, const struct design *d, double tmin)
{
    struct kstate a;
    traj_end_state(tr, &a);
    /* gate-off moves are the fastest changes of the plan: a stage 10 % stiffer and 30 % less
     * damped than its model overshoots them most, so they keep more margin */
    double T = septic_min_time(&a, b, d->vmax, 0.85 * d->amax, 0.85 * d->jmax, tmin);
    struct piece *pc = traj_push(tr, PIECE_SEPTIC);
    if (!pc)
        return;
    pc->T = T;
    septic_fit(&pc->sep, &a, b, T);
    tr->t = pc->t0 + T;
}

/* ---- stage range ------------------------------------------------------------------------ */

/* Interval of s for which anchor - R (p0 + s d) stays inside the stage range (with a margin
 * for the feed-forward's lead). Returns false if empty. */
static bool stage_interval(const fesla_plan_options *o, const fesla_model *m, const double p0[3],
                           const double d[3], double margin, double *lo, double *hi)
{
    *lo = -INFINITY;
    *hi = INFINITY;
    for (int k = 0; k < 3; k++) {
        const double *R = &o->rotation[3 * k];
        double s0 = o->anchor_stage_um[k] - v3_dot(R, p0), ds = -v3_dot(R, d);
        double mn = m->axis[k].min_um + margin, mx = m->axis[k].max_um - margin;
        if (fabs(ds) < 1e-12) {
            if (s0 < mn || s0 > mx)
                return false;
            continue;
        }
        double a = (mn - s0) / ds, b = (mx - s0) / ds;
        if (a > b) {
            double t = a;
            a = b, b = t;
        }
        *lo = fmax(*lo, a);
        *hi = fmin(*hi, b);
    }
    return *lo < *hi;
}

/* ---- lines (planes) --------------------------------------------------------------------- */

#define MAXIV 32
struct intervals {
    int n;
    double a[MAXIV], b[MAXIV];
};

static void iv_subtract(struct intervals *iv, double a, double b)
{
    struct intervals out = {0};
    for (int i = 0; i < iv->n; i++) {
        if (b <= iv->a[i] || a >= iv->b[i]) {
            out.a[out.n] = iv->a[i], out.b[out.n++] = iv->b[i];
            continue;
        }
        if (a > iv->a[i] && out.n < MAXIV)
            out.a[out.n] = iv->a[i], out.b[out.n++] = a;
        if (b < iv->b[i] && out.n < MAXIV)
            out.a[out.n] = b, out.b[out.n++] = iv->b[i];
    }
    *iv = out;
}

/* Cut intervals of the line c0 + s t, s in [-L/2, L/2]: minus keep-outs, inside the stage. */
static void line_intervals(const struct part *p, const double c0[3], const double t[3], double L,
                           const fesla_plan_options *o, const fesla_model *m, double ko_margin,
                           struct intervals *iv, bool *clipped)
{
    iv->n = 1;
    iv->a[0] = -L / 2;
    iv->b[0] = L / 2;
    for (int i = 0; i < p->nkeep; i++) {
        double w[3];
        v3_sub(w, c0, p->keep[i].c);
        double bq = v3_dot(w, t), cq = v3_dot(w, w) - sqr(p->keep[i].r + ko_margin);
        double disc = bq * bq - cq;
        if (disc > 0)
            iv_subtract(iv, -bq - sqrt(disc), -bq + sqrt(disc));
    }
    double lo, hi;
    if (!stage_interval(o, m, c0, t, 0.5, &lo, &hi)) {
        *clipped |= iv->n > 0;
        iv->n = 0;
        return;
    }
    *clipped |= (iv->n > 0 && (lo > iv->a[0] || hi < iv->b[iv->n - 1]));
    iv_subtract(iv, -INFINITY, lo);
    iv_subtract(iv, hi, INFINITY);
    /* drop slivers shorter than a pulse spacing */
    struct intervals out = {0};
    for (int i = 0; i < iv->n; i++)
        if (iv->b[i] - iv->a[i] > 1e-3)
            out.a[out.n] = iv->a[i], out.b[out.n++] = iv->b[i];
    *iv = out;
}

struct line_spec {
    double t[3], q[3];  /* along, across */
    double Lt, Lq;      /* extents */
    int nlines;
    double h, pad;      /* spacing across, inset of the outer lines */
    double ve, vcut;
};

/* Choose spacing and edge speed for lines along t across a plane part. */
static void plan_lines(const struct design *D, const struct part *p, const double t[3],
                       const double q[3], double Lt, double Lq, int extra, struct line_spec *ls)
{
    v3_copy(ls->t, t);
    v3_copy(ls->q, q);
    ls->Lt = Lt, ls->Lq = Lq;
    ls->vcut = cut_speed(D, p);
    /* z lagging otherwise than x and y moves a line off its plane: a share of the gate's
     * tolerance for that (lines with no z, or on vertical planes, have none) */
    double xl = cross_lag(D, p->n[2] * t[2]);
    if (xl > 0)
        ls->vcut = fmin(ls->vcut, 0.3 * D->tol_gate * D->speed / xl);
    double rn = voxel_radius(p, p->n);
    double dn = 0.25 * D->tol_gate; /* in-plane motion leaves little normal error */
    double rt = shrunk(voxel_radius(p, t), dn, rn), rq = shrunk(voxel_radius(p, q), dn, rn);
    double d = ls->vcut / D->rep_hz;
    double b = band(rq, rt, d) / D->density;
    ls->pad = fmin(b, Lq / 2);
    int n = Lq <= 2 * ls->pad ? 1 : (int)ceil((Lq - 2 * ls->pad) / (2 * b) - 1e-9) + 1;
    n += extra;
    ls->nlines = n;
    ls->h = n > 1 ? (Lq - 2 * ls->pad) / (n - 1) : 0;
    /* edge points half-way between lines are reached if the last pulse is this close; a
     * line shorter than that has both edges within reach of every pulse */
    double eps = rt * sqrt(fmax(1 - sqr((n > 1 ? ls->h / 2 : b) / rq), 0));
    ls->ve = fmin(edge_speed(D, t, fmin(eps, Lt / 2)), ls->vcut);
}

/* Rough duration of a line raster, used to choose direction and line count. */
static double lines_estimate(const struct design *D, const struct line_spec *ls, double t_rev)
{
    double T = D->shape.tmax + D->t_pre + D->t_post;
    double zone = ls->ve * T;
    double inner = fmax(ls->Lt - zone, 0), d, tt;
    speed_change_cost(ls->ve, ls->vcut, D->amax, D->jmax, &d, &tt);
    double line_t;
    if (inner >= 2 * d)
        line_t = 2 * tt + (inner - 2 * d) / ls->vcut;
    else
        line_t = 2 * tt * sqrt(inner / (2 * d)) + inner / fmax(ls->ve, 1); /* rough */
    return ls->nlines * (T + line_t) + (ls->nlines - 1) * t_rev;
}

/* Profile over the travel coordinate x of one line, given cut boundaries in travel order.
 * Returns the x where the piece starts (the first zone's start). */
static double build_line_profile(struct segpool *pool, struct profile *pr,
                                 const struct intervals *iv, const struct design *D, double ve,
                                 double vcut, double vgap, double lag, double *x_end)
{
    double pre = ve * (D->shape.tmax - lag + D->t_pre), post = ve * (lag - D->shape.tmin + D->t_post);
    /* zones around every boundary, merged where they overlap */
    double za[2 * MAXIV] = {0}, zb[2 * MAXIV] = {0};
    int inside_after[2 * MAXIV]; /* 1 if the stretch after this zone is a cut interval */
    int nz = 0;
    for (int i = 0; i < iv->n; i++) {
        double bnd[2] = {iv->a[i], iv->b[i]};
        for (int e = 0; e < 2; e++) {
            double a = bnd[e] - pre, b = bnd[e] + post;
            if (nz > 0 && a <= zb[nz - 1]) {
                zb[nz - 1] = fmax(zb[nz - 1], b);
                inside_after[nz - 1] = e == 0;
            } else {
                za[nz] = a, zb[nz] = b, inside_after[nz] = e == 0;
                nz++;
            }
        }
    }
    double x0 = za[0];
    profile_begin(pr, pool, 0, ve);
    for (int z = 0; z < nz; z++) {
        profile_cruise_dist(pr, pool, zb[z] - za[z]);
        if (z + 1 < nz)
            profile_bump(pr, pool, za[z + 1] - zb[z], ve,
                         inside_after[z] ? vcut : vgap, D->amax, D->jmax);
    }
    *x_end = zb[nz - 1];
    return x0;
}

/* ---- rings, helices (arcs, cylinders) --------------------------------------------------- */

/* Complex amplitude of the ring c + R (cos th e1 + sin th e2), predistorted so that after the
 * axis shapers it comes out at radius R again for steady rotation at signed rate w. */
static void ring_amplitude(const struct design *D, const double e1[3], const double e2[3],
                           double R, double w, double Are[3], double Aim[3])
{
    for (int k = 0; k < 3; k++) {
        double complex A = R * (e1[k] - I * e2[k]);
        A /= shaping_response(&D->shape, k, w);
        Are[k] = creal(A);
        Aim[k] = cimag(A);
    }
}

static void arc_dirs(const struct part *p, double th, double n[3], double t[3])
{
    for (int k = 0; k < 3; k++) {
        n[k] = cos(th) * p->e1[k] + sin(th) * p->e2[k];
        t[k] = -sin(th) * p->e1[k] + cos(th) * p->e2[k];
    }
}

/* Worst voxel radii over the span (along the tangent, along the axis, along the normal) and
 * the fastest speed the curvature allows everywhere on it. */
static void arc_limits(const struct design *D, const struct part *p, double *rt, double *ra,
                       double *rn, double *vcurve)
{
    *rt = *rn = INFINITY;
    *ra = voxel_radius(p, p->a);
    for (int i = 0; i <= 24; i++) {
        double n[3], t[3];
        arc_dirs(p, p->start + p->span * i / 24, n, t);
        *rt = fmin(*rt, voxel_radius(p, t));
        *rn = fmin(*rn, voxel_radius(p, n));
    }
    *vcurve = ring_speed_limit(D, p->e1, p->e2, p->radius, 1);
}

/* Arc-length intervals of a ring (travel order, from its first edge) outside the keep-outs. */
static void ring_intervals(const struct part *p, const double c[3], int sgn, double S,
                           struct intervals *iv)
{
    iv->n = 1;
    iv->a[0] = 0;
    iv->b[0] = S;
    double R = p->radius;
    double th0 = sgn > 0 ? p->start : p->start + p->span;
    for (int k = 0; k < p->nkeep; k++) {
        /* |c + R n(th) - K|^2 < r^2  <=>  A cos th + B sin th < C, with w = c - K:
         * |w|^2 + R^2 + 2 R w.n(th) < r^2 */
        double w[3];
        v3_sub(w, c, p->keep[k].c);
        double A = 2 * R * v3_dot(w, p->e1), B = 2 * R * v3_dot(w, p->e2);
        double C = sqr(p->keep[k].r) - v3_dot(w, w) - R * R;
        double M = hypot(A, B);
        if (M <= 1e-12 * (R * R + v3_dot(w, w))) { /* centred on the axis: all or nothing */
            if (C > 0)
                iv->n = 0;
            continue;
        }
        double q = C / M;
        if (q <= -1)
            continue; /* the sphere misses this ring */
        /* M cos(th - ph) < C: th within half of ph + pi (all of the ring if q >= 1) */
        double ph = atan2(B, A) + M_PI, half = q >= 1 ? M_PI : M_PI - acos(q);
        /* inside for th in (ph - half, ph + half); map to travel arc length, in two laps */
        for (int lap = -1; lap <= 1; lap++) {
            double a = ph - half + 2 * M_PI * lap, b = ph + half + 2 * M_PI * lap;
            double sa = sgn > 0 ? (a - th0) * R : (th0 - b) * R;
            double sb = sgn > 0 ? (b - th0) * R : (th0 - a) * R;
            if (sb > 0 && sa < S)
                iv_subtract(iv, sa, sb);
        }
    }
}

/* One pass around the arc at axial offset hk: a ring piece built in `out`. Zoned (slow at the
 * span edges, fast between) when unshaped; at constant speed when shaped, because the
 * predistortion that undoes the shaper on a circle is exact only at one angular rate. */
static int ring_pass(struct traj *out, const struct design *D, const struct part *p, double hk,
                     int sgn, double ve, double vcap, int pi, struct raster_out *ro)
{
    double R = p->radius, S = p->span * R;
    double c[3];
    v3_axpy(c, p->c, hk, p->a);
    struct intervals iv;
    ring_intervals(p, c, sgn, S, &iv);
    if (iv.n == 0)
        return 0;
    bool shaped = D->shape.kind != FESLA_SHAPER_NONE;
    if (shaped)
        vcap = ve;
    struct traj tmp;
    traj_init(&tmp);
    struct profile arc;
    double x_end;
    /* across a keep-out the gate is shut: as fast as the ring's acceleration and jerk allow */
    double vgap = fmin(D->vmax * 0.95, fmin(sqrt(D->amax * 0.9 * R), cbrt(D->jmax * 0.9 * R * R)));
    double x0 = build_line_profile(&tmp.pool, &arc, &iv, D, ve, vcap, fmax(vgap, vcap), 0, &x_end);
    struct piece *pc = traj_push(out, PIECE_RING);
    if (!pc) {
        traj_free(&tmp);
        return -1;
    }
    double th0 = (sgn > 0 ? p->start : p->start + p->span) + sgn * x0 / R;
    v3_copy(pc->ring.c, c);
    ring_amplitude(D, p->e1, p->e2, R, sgn * ve / R, pc->ring.Are, pc->ring.Aim);
    profile_copy(&pc->ring.prof, &out->pool, &arc, &tmp.pool, sgn / R, th0);
    profile_begin(&pc->ring.axial, &out->pool, 0, 0);
    pc->T = pc->ring.prof.T;
    pc->cut = 1;
    pc->part = pi;
    pc->lag = 0;
    out->t = pc->t0 + pc->T;
    traj_free(&tmp);
    for (int i = 0; i < iv.n; i++)
        ro->cut_length_um += iv.b[i] - iv.a[i];
    return 1;
}

/* Append piece 0 of `one` after a robust connector to its first state. */
static int adopt_after_move(struct traj *tr, struct traj *one, const struct design *D, double tmin)
{
    struct kstate entry;
    piece_eval(one, 0, one->p[0].t0, &entry);
    traj_move(tr, &entry, D, tmin);
    return traj_adopt(tr, one, 0);
}

/* A cylinder as one helix: a flat turn at each end (a helix's first turn alone would leave a
 * sawtooth of the end uncovered), a constant pitch in between, constant speed throughout so
 * the shaper's predistortion is exact; the helix never crosses an edge. */
static int helix(struct traj *tr, const struct design *D, const struct part *p, int pi, double v,
                 int n, double h, double pad, bool a_rev, struct raster_out *ro)
{
    snprintf(ro->name, sizeof ro->name, "helix");
    double R = p->radius, W = v / R, Tturn = 2 * M_PI / W;
    double sg = a_rev ? -1 : 1;
    double span = n > 1 ? (n - 1) * h : 0;
    double pre_t = D->shape.tmax + D->t_pre, post_t = fmax(D->t_post - D->shape.tmin, 0);
    struct traj one;
    traj_init(&one);
    struct piece *pc = traj_push(&one, PIECE_RING);
    if (!pc)
        return -1;
    v3_axpy(pc->ring.c, p->c, sg * (-p->length / 2 + pad), p->a);
    v3_scale(pc->ring.ax, p->a, sg);
    ring_amplitude(D, p->e1, p->e2, R, W, pc->ring.Are, pc->ring.Aim);
    /* axial law: flat turn, gentle ramp to one pitch per turn, cruise, ramp down, flat turn */
    struct profile *ax = &pc->ring.axial;
    profile_begin(ax, &one.pool, 0, 0);
    profile_cruise_time(ax, &one.pool, pre_t + Tturn);
    if (span > 0) {
        double vh = h / Tturn, ah = 4 * vh / Tturn, jh = 10 * ah / Tturn, dch, tch;
        speed_change_cost(0, vh, ah, jh, &dch, &tch);
        while (2 * dch > span) {
            vh *= 0.8;
            speed_change_cost(0, vh, ah, jh, &dch, &tch);
        }
        profile_change(ax, &one.pool, vh, ah, jh);
        profile_cruise_dist(ax, &one.pool, span - 2 * dch);
        profile_change(ax, &one.pool, 0, ah, jh);
    }
    profile_cruise_time(ax, &one.pool, Tturn + post_t);
    pc->T = ax->T;
    profile_begin(&pc->ring.prof, &one.pool, -W * pre_t, W);
    profile_cruise_time(&pc->ring.prof, &one.pool, pc->T);
    pc->cut = 1;
    pc->part = pi;
    pc->lag = 0;
    one.t = pc->T;
    ro->cut_length_um += (pc->T - pre_t - post_t) * v;
    int r = adopt_after_move(tr, &one, D, D->t_approach);
    traj_free(&one);
    return r;
}

/* One closed circle c + rho (cos th u + sin th v), cut at constant speed: the pass along a
 * keep-out's rim. Its radius error lies (nearly) in the surface, so it may only cost coverage,
 * and the robust gate keeps every model out of the keep-out. */
static int rim_pass(struct traj *tr, const struct design *D, const struct part *p, int pi,
                    const double c[3], const double u[3], const double v[3], double rho,
                    struct raster_out *ro)
{
    double slack = 0.45 * D->tol_gate; /* radius error allowed, all of it in the surface */
    struct design Dc = *D;
    Dc.normal_budget_um = slack;
    double vel = fmin(ring_speed_limit(&Dc, u, v, rho, 1), cut_speed(D, p));
    double W = vel / rho;
    double pre_t = D->shape.tmax + D->t_pre, post_t = fmax(D->t_post - D->shape.tmin, 0);
    struct traj one;
    traj_init(&one);
    struct piece *pc = traj_push(&one, PIECE_RING);
    if (!pc)
        return -1;
    v3_copy(pc->ring.c, c);
    ring_amplitude(D, u, v, rho, W, pc->ring.Are, pc->ring.Aim);
    profile_begin(&pc->ring.prof, &one.pool, -W * pre_t, W);
    profile_cruise_time(&pc->ring.prof, &one.pool, pre_t + 2 * M_PI / W + post_t);
    profile_begin(&pc->ring.axial, &one.pool, 0, 0);
    pc->T = pc->ring.prof.T;
    pc->cut = 1;
    pc->part = pi;
    one.t = pc->T;
    ro->cut_length_um += 2 * M_PI * rho;
    int r = adopt_after_move(tr, &one, D, 0);
    traj_free(&one);
    return r;
}

/* How far outside a keep-out's rim its contour runs: the voxel then still reaches the rim. */
static double rim_offset(const struct design *D) { return 0.07 + 0.45 * D->tol_gate; }

/* A closed circle in the plane just outside each keep-out that cuts it. Straight lines stop at
 * the keep-out's chords and leave slivers of surface uncovered where its rim bulges between
 * two lines; a pass along the rim covers them. */
static int contour_keep_outs(struct traj *tr, const struct design *D, const struct part *p,
                             int pi, struct raster_out *ro)
{
    for (int k = 0; k < p->nkeep; k++) {
        double w[3];
        v3_sub(w, p->keep[k].c, p->c);
        double d = v3_dot(w, p->n);
        if (fabs(d) >= p->keep[k].r)
            continue;
        double rc = sqrt(sqr(p->keep[k].r) - d * d);
        double c[3];
        v3_axpy(c, p->keep[k].c, -d, p->n);
        /* skip keep-outs that miss the patch */
        double cu = v3_dot(w, p->u), cv = v3_dot(w, p->v);
        if (fabs(cu) > p->width / 2 + rc || fabs(cv) > p->height / 2 + rc)
            continue;
        if (rim_pass(tr, D, p, pi, c, p->u, p->v, rc + rim_offset(D), ro) < 0)
            return -1;
    }
    return 0;
}

/* The same on curved parts. Helices, rings and spirals cross a keep-out gate-shut and leave
 * slivers at its rim as lines do. On a sphere the rim's contour is an exact circle (two
 * spheres meet in one); on a cylinder it is drawn as the circle in the tangent plane at the
 * keep-out's foot, moved inward by rho^2 / 4R so that it strays at most that far from the
 * surface either way; it is drawn only while that stays within half of the gate's
 * tolerance (the gate drops whatever strays further). */
static int contour_curved(struct traj *tr, const struct design *D, const struct part *p, int pi,
                          struct raster_out *ro)
{
    for (int k = 0; k < p->nkeep; k++) {
        const struct keep_out *K = &p->keep[k];
        double w[3], c[3], u[3], v[3], rho;
        v3_sub(w, K->c, p->c);
        if (p->type == PART_CUP) {
            double d = v3_norm(w), R = p->radius, rr = K->r + rim_offset(D);
            if (d < 1e-9 || fabs(d - R) >= K->r || d + R <= rr)
                continue;
            double x = (d * d + R * R - rr * rr) / (2 * d);
            if (fabs(x) >= R)
                continue;
            rho = sqrt(R * R - x * x);
            double n[3], ref[3] = {1, 0, 0};
            v3_scale(n, w, 1 / d);
            if (fabs(n[0]) > 0.9)
                v3_set(ref, 0, 1, 0);
            v3_axpy(c, p->c, x, n);
            v3_cross(u, n, ref);
            v3_normalize(u, u);
            v3_cross(v, n, u);
        } else {
            double h0 = v3_dot(w, p->a), q[3];
            v3_axpy(q, w, -h0, p->a);
            double dq = v3_norm(q), R = p->radius, d = dq - R;
            if (dq < 1e-9 || fabs(d) >= K->r)
                continue;
            rho = sqrt(sqr(K->r) - d * d) + rim_offset(D);
            if (rho * rho / (4 * R) > D->tol_gate / 2 || rho > R)
                continue;
            double n0[3];
            v3_scale(n0, q, 1 / dq);
            v3_axpy(c, p->c, h0, p->a);
            v3_axpy(c, c, R - rho * rho / (4 * R), n0);
            v3_cross(u, p->a, n0);
            v3_copy(v, p->a);
        }
        if (rim_pass(tr, D, p, pi, c, u, v, rho, ro) < 0)
            return -1;
    }
    return 0;
}

static int raster_plane(struct traj *tr, const fesla_pattern *pat, int pi, const struct design *D,
                        struct raster_out *ro, fesla_error *err)
{
    const struct part *p = &pat->parts[pi];
    const fesla_plan_options *o = D->opt;
    const fesla_model *m = D->model;
    /* candidates: lines along u or along v, with 0..2 extra lines (more lines, faster edges) */
    struct line_spec best;
    memset(&best, 0, sizeof best);
    double best_t = INFINITY;
    for (int dir = 0; dir < 2; dir++) {
        const double *t = dir ? p->v : p->u, *q = dir ? p->u : p->v;
        double Lt = dir ? p->height : p->width, Lq = dir ? p->width : p->height;
        for (int extra = 0; extra < 3; extra++) {
            struct line_spec ls;
            plan_lines(D, p, t, q, Lt, Lq, extra, &ls);
            /* one representative turnaround */
            struct kstate a = {0}, b = {0};
            v3_scale(a.v, t, ls.ve);
            v3_scale(b.v, t, -ls.ve);
            v3_axpy(b.p, b.p, ls.h, q);
            double trev = ls.nlines > 1 ? septic_min_time(&a, &b, D->vmax, D->amax, D->jmax, 0) : 0;
            double est = lines_estimate(D, &ls, trev);
            if (best_t == INFINITY || est < best_t)
                best_t = est, best = ls;
        }
    }
    if (best_t > D->opt->max_duration_s) {
        char v[64];
        snprintf(v, sizeof v, "about %.3g s (%d lines)", best_t, best.nlines);
        fesla__error(err, "duration", v, "exceeds the plan budget of %g s",
                     D->opt->max_duration_s);
        return -1;
    }
    snprintf(ro->name, sizeof ro->name, "lines");

    /* start from the corner nearest to where the stage is */
    struct kstate cur;
    traj_end_state(tr, &cur);
    double rel[3];
    v3_sub(rel, cur.p, p->c);
    bool q_rev = v3_dot(rel, best.q) > 0 && best.nlines > 1;
    int sgn = v3_dot(rel, best.t) > 0 ? -1 : 1; /* first travel direction: away from the stage */

    bool first = true;
    for (int li = 0; li < best.nlines; li++) {
        int k = q_rev ? best.nlines - 1 - li : li;
        double qk = best.nlines > 1 ? -best.Lq / 2 + best.pad + k * best.h : 0;
        double c0[3], td[3];
        v3_axpy(c0, p->c, qk, best.q);
        v3_scale(td, best.t, sgn);
        struct intervals iv;
        line_intervals(p, c0, td, best.Lt, o, m, 0.0, &iv, &ro->stage_clipped);
        if (iv.n == 0) {
            sgn = -sgn;
            continue;
        }
        /* profile in travel coordinates; build it in the pool after the connector */
        struct kstate entry = {0};
        double lag = D->shape.dbar;
        double pre = best.ve * (D->shape.tmax - lag + D->t_pre);
        v3_axpy(entry.p, c0, iv.a[0] - pre, td);
        v3_scale(entry.v, td, best.ve);
        traj_move(tr, &entry, D, first ? D->t_approach : 0);
        first = false;
        struct piece *pc = traj_push(tr, PIECE_LINE);
        if (!pc)
            break;
        double x_end;
        double x0 = build_line_profile(&tr->pool, &pc->line.prof, &iv, D, best.ve, best.vcut,
                                       D->vmax * 0.95, lag, &x_end);
        v3_axpy(pc->line.p0, c0, x0, td);
        v3_copy(pc->line.d, td);
        pc->T = pc->line.prof.T;
        pc->cut = 1;
        pc->part = pi;
        pc->lag = lag;
        tr->t = pc->t0 + pc->T;
        for (int i = 0; i < iv.n; i++)
            ro->cut_length_um += iv.b[i] - iv.a[i];
        sgn = -sgn;
    }
    if (!first && contour_keep_outs(tr, D, p, pi, ro) < 0)
        return -1;
    if (first) {
        char v[96];
        double st[3];
        for (int k = 0; k < 3; k++)
            st[k] = o->anchor_stage_um[k] - v3_dot(&o->rotation[3 * k], p->c);
        snprintf(v, sizeof v, "centre at stage (%.4g, %.4g, %.4g) um", st[0], st[1], st[2]);
        fesla__error(err, p->path[0] ? p->path : "pattern", v, "%s",
                     "lies entirely outside the stage range or inside keep-outs");
        return -1;
    }
    return 0;
}

/* ---- axial lines (open cylinders) -------------------------------------------------------- */

/* A scratch trajectory that ends where tr ends (a copy of its last piece): a candidate raster
 * is built in it, timed, and kept (its pieces after the first appended to tr) or dropped. */
static void scratch_from(struct traj *s, const struct traj *tr)
{
    traj_init(s);
    traj_adopt(s, tr, tr->n - 1);
}

static int keep_scratch(struct traj *tr, const struct traj *s)
{
    for (int i = 1; i < s->n; i++)
        if (traj_adopt(tr, s, i))
            return -1;
    return 0;
}

/* Across-line half-width a line along the axis covers at angle th (its pass spacing is twice
 * this): the voxel across the line in the tangent plane, shrunk for little normal error
 * (straight lines in the surface make none; a quarter of the gate's tolerance is kept). */
static double axial_band(const struct design *D, const struct part *p, double th, double d)
{
    double n[3], t[3];
    arc_dirs(p, th, n, t);
    double rn = voxel_radius(p, n), dn = 0.25 * D->tol_gate;
    double rq = shrunk(voxel_radius(p, t), dn, rn), rt = shrunk(voxel_radius(p, p->a), dn, rn);
    return band(rq, rt, d) / D->density;
}

/* An open cylinder as straight lines along its axis, serpentine around it, and k flat rings at
 * each end. The rings follow the ends, never crossing them; the lines stop short of the ends
 * (their gate is shut beyond, where the rings cut) and turn around gate-off, so no line ever
 * crosses an edge: a line's speed is bounded only by how far the family's lag spreads its last
 * pulses along the axis, which the rings' band must absorb, and by the pulse spacing; vfrac of
 * that bound is used (faster lines are further apart, since pulses are, and turn around
 * longer: the caller tries several). Lines
 * along the axis make no curvature error, so they are not held to the ring rate that bounds a
 * helix; what they pay is a turnaround each. Unshaped only (a shaper's delayed copies would
 * leave each line's first span uncut). */
static int axial_lines(struct traj *tr, const struct design *D, const struct part *p, int pi,
                       int k, double vfrac, double b_ring, struct raster_out *ro)
{
    double R = p->radius, L = p->length;
    if (L < 4 * k * b_ring + 0.5)
        return -1; /* the rings would cover it all: no room for lines */
    double rt = voxel_radius(p, p->a);
    /* the lines' cut stops just short of the ends (a member that leads is clipped there by
     * the gate); a member that lags stops short by its share of the lag spread, and its last
     * pulses, reaching 0.4 rt beyond, must still meet the rings' band of 2 k b_ring */
    double w = 0.25 * b_ring;
    double slack = fmax(2 * k * b_ring - w + 0.4 * rt - 0.03, 0.02);
    double spread = lag_spread(D, p->a);
    double v = vfrac * fmin(cut_speed(D, p), EDGE_K * slack / (spread / 2) * D->speed);
    /* line angles: equal steps of the integral of 1 / spacing around the circumference */
    enum { NTH = 360 };
    double cum[NTH + 1];
    cum[0] = 0;
    for (int i = 0; i < NTH; i++) {
        double th = 2 * M_PI * (i + 0.5) / NTH;
        cum[i + 1] = cum[i] + 2 * M_PI * R / NTH / (2 * axial_band(D, p, th, v / D->rep_hz));
    }
    int N = (int)ceil(cum[NTH] - 1e-9);
    if (N < 2 || N > 4000)
        return -1;
    struct kstate cur;
    traj_end_state(tr, &cur);
    double rel[3];
    v3_sub(rel, cur.p, p->c);
    double th0 = atan2(v3_dot(rel, p->e2), v3_dot(rel, p->e1));
    int sgn = v3_dot(rel, p->a) > 0 ? -1 : 1;
    snprintf(ro->name, sizeof ro->name, "axial");
    /* rings at the near end first, the lines, then the far end's */
    for (int end = 0; end < 2; end++) {
        if (end == 1) {
            int j = 0;
            for (int i = 0; i < N; i++) {
                double target = cum[NTH] * i / N;
                while (j < NTH && cum[j + 1] < target)
                    j++;
                double th = th0 + 2 * M_PI * (j + (target - cum[j]) / (cum[j + 1] - cum[j])) / NTH;
                double n[3], t[3], q[3];
                arc_dirs(p, th, n, t);
                v3_axpy(q, p->c, R, n);
                struct kstate entry = {0};
                v3_axpy(entry.p, q, -sgn * (L / 2 - w), p->a);
                v3_scale(entry.v, p->a, sgn * v);
                traj_move(tr, &entry, D, i == 0 ? D->t_approach : 0);
                struct piece *pc = traj_push(tr, PIECE_LINE);
                if (!pc)
                    return -1;
                v3_copy(pc->line.p0, entry.p);
                v3_scale(pc->line.d, p->a, sgn);
                profile_begin(&pc->line.prof, &tr->pool, 0, v);
                profile_cruise_dist(&pc->line.prof, &tr->pool, L - 2 * w);
                pc->T = pc->line.prof.T;
                pc->cut = 1;
                pc->part = pi;
                pc->lag = 0;
                tr->t = pc->t0 + pc->T;
                ro->cut_length_um += L - 2 * w;
                sgn = -sgn;
            }
        }
        /* end rings: at the end the lines start from, then at the other */
        double side = end == 0 ? -sgn : (N % 2 ? -sgn : sgn);
        for (int r = 0; r < k; r++) {
            double c[3];
            v3_axpy(c, p->c, side * (L / 2 - b_ring - 2 * b_ring * r), p->a);
            if (rim_pass(tr, D, p, pi, c, p->e1, p->e2, R, ro) < 0)
                return -1;
        }
    }
    return 0;
}

/* A full turn (open cylinder, 360-degree arc): one helix, or axial lines with end rings
 * (unshaped, not on a denser retry, and on surfaces no keep-out touches: lines split by a
 * keep-out are not designed here), whichever is shorter as built. */
static int full_arc(struct traj *tr, const struct design *D, const struct part *p, int pi,
                    double vcap, int n, double h, double pad, bool a_rev, double b,
                    struct raster_out *ro)
{
    struct traj best;
    scratch_from(&best, tr);
    struct raster_out rbest = *ro;
    if (helix(&best, D, p, pi, vcap, n, h, pad, a_rev, &rbest) < 0) {
        traj_free(&best);
        return -1;
    }
    static const double vfrac[] = {1, 0.7, 0.5, 0.35};
    /* A plan retried with denser passes (plan.c) goes back to the helix: density is for the
     * slivers passes leave at keep-outs and edges, and what makes lines miss is the ringing
     * across them after each turnaround, which a helix, turning at one rate, does not have. */
    bool lines = D->shape.kind == FESLA_SHAPER_NONE && D->density <= 1;
    for (int k = 0; k < p->nkeep; k++) /* a keep-out that misses the surface changes nothing */
        lines &= surface_distance(p, p->keep[k].c) >= p->keep[k].r + rim_offset(D);
    for (int c = 0; lines && c < 12; c++) {
        struct traj cand;
        scratch_from(&cand, tr);
        struct raster_out rc = *ro;
        if (axial_lines(&cand, D, p, pi, 1 + c / 4, vfrac[c % 4], b, &rc) == 0 && !cand.oom &&
            !cand.pool.oom && cand.t < best.t) {
            traj_free(&best);
            best = cand, rbest = rc;
        } else {
            traj_free(&cand);
        }
    }
    int r = keep_scratch(tr, &best);
    traj_free(&best);
    *ro = rbest;
    return r;
}

static int raster_arc(struct traj *tr, const fesla_pattern *pat, int pi, const struct design *D,
                      struct raster_out *ro, fesla_error *err)
{
    const struct part *p = &pat->parts[pi];
    double rt, ra, rn, vcurve;
    arc_limits(D, p, &rt, &ra, &rn, &vcurve);
    double vcut = cut_speed(D, p), vcap = fmin(vcut, vcurve);
    double dn = D->normal_budget_um; /* curvature error may use the whole normal budget */
    rt = shrunk(rt, dn, rn);
    ra = shrunk(ra, dn, rn);
    bool full = p->type == PART_CYLINDER || p->span >= 2 * M_PI - 1e-9;
    double b = band(ra, rt, vcap / D->rep_hz) / D->density;
    double pad = fmin(b, p->length / 2);
    int n = p->length <= 2 * pad ? 1 : (int)ceil((p->length - 2 * pad) / (2 * b) - 1e-9) + 1;
    double h = n > 1 ? (p->length - 2 * pad) / (n - 1) : 0;
    double R = p->radius;
    if ((double)n * p->span * R / vcap > 4 * D->opt->max_duration_s) {
        char val[48];
        snprintf(val, sizeof val, "%d passes at %.3g um/s", n, vcap);
        fesla__error(err, p->path[0] ? p->path : "pattern", val,
                     "would take longer than the plan budget");
        return -1;
    }
    struct kstate cur;
    traj_end_state(tr, &cur);
    double rel[3];
    v3_sub(rel, cur.p, p->c);
    bool a_rev = v3_dot(rel, p->a) > 0 && n > 1;

    if (full)
        return full_arc(tr, D, p, pi, vcap, n, h, pad, a_rev, b, ro) < 0
                   ? -1
                   : contour_curved(tr, D, p, pi, ro);
    snprintf(ro->name, sizeof ro->name, "rings");
    /* span edges are crossed along the tangent there */
    double n0[3], t0[3], n1[3], t1[3];
    arc_dirs(p, p->start, n0, t0);
    arc_dirs(p, p->start + p->span, n1, t1);
    double eps = rt * sqrt(fmax(1 - sqr((n > 1 ? h / 2 : b) / ra), 0));
    eps = fmin(eps, p->span * R / 2);
    double ve = fmin(vcap, fmin(edge_speed(D, t0, eps), edge_speed(D, t1, eps)));
    /* serpentine between the span edges, starting at the end nearer to the stage */
    double ang = atan2(v3_dot(rel, p->e2), v3_dot(rel, p->e1)) - p->start;
    ang = ang - 2 * M_PI * floor(ang / (2 * M_PI));
    int sgn = (ang > p->span / 2 && ang < p->span / 2 + M_PI) ? -1 : 1;
    bool first = true;
    for (int ri = 0; ri < n; ri++) {
        int k = a_rev ? n - 1 - ri : ri;
        double hk = n > 1 ? -p->length / 2 + pad + k * h : 0;
        struct traj one;
        traj_init(&one);
        int r = ring_pass(&one, D, p, hk, sgn, ve, vcap, pi, ro);
        if (r > 0)
            r = adopt_after_move(tr, &one, D, first ? D->t_approach : 0);
        traj_free(&one);
        if (r < 0)
            return -1;
        first = false;
        sgn = -sgn;
    }
    return contour_curved(tr, D, p, pi, ro);
}

/* ---- spiral (cups) ---------------------------------------------------------------------- */

/* A cup as one spiral about its opening, from a flat turn at the rim (the edge is then
 * followed, never crossed) to the far pole. Longitude and colatitude are separate time laws;
 * after the rim turn the colatitude advances one meridian spacing per turn. The speed per turn
 * is the largest the normal budget, the pulse spacing and the shrinking rings allow. */
static int raster_cup(struct traj *tr, const fesla_pattern *pat, int pi, const struct design *D,
                      struct raster_out *ro, fesla_error *err)
{
    const struct part *p = &pat->parts[pi];
    double R = p->radius;
    double rm = INFINITY, rt = INFINITY, rn = INFINITY, vcurve = INFINITY;
    for (int i = 0; i <= 12; i++) {
        double th = p->half_angle + (M_PI - p->half_angle) * i / 12;
        for (int j = 0; j < 16; j++) {
            double ph = 2 * M_PI * j / 16, w[3], wp[3], n[3], m[3];
            for (int k = 0; k < 3; k++) {
                w[k] = cos(ph) * p->e1[k] + sin(ph) * p->e2[k];
                wp[k] = -sin(ph) * p->e1[k] + cos(ph) * p->e2[k];
                n[k] = cos(th) * p->a[k] + sin(th) * w[k];
                m[k] = -sin(th) * p->a[k] + cos(th) * w[k];
            }
            rm = fmin(rm, voxel_radius(p, m));
            rt = fmin(rt, voxel_radius(p, wp));
            rn = fmin(rn, voxel_radius(p, n));
        }
    }
    /* the largest ring sets the cruise speed; smaller rings get their own limit per turn */
    double smax = p->half_angle < M_PI / 2 ? 1 : sin(p->half_angle);
    vcurve = ring_speed_limit(D, p->e1, p->e2, R * smax, smax);
    double v = fmin(cut_speed(D, p), vcurve);
    double dn = D->normal_budget_um;
    rm = shrunk(rm, dn, rn);
    rt = shrunk(rt, dn, rn);
    double b = band(rm, rt, v / D->rep_hz) / D->density;
    double h = 2 * b;              /* meridian arc per turn */
    double k = h / (2 * M_PI * R); /* colatitude per radian of longitude */
    double th_rim = p->half_angle + b / R, th_end = M_PI - 0.5 * b / R;
    if (th_end < th_rim)
        th_rim = th_end = (p->half_angle + M_PI) / 2;
    double turns = (th_end - th_rim) / (2 * M_PI * k);
    if (turns * 2 * M_PI * R / v > 4 * D->opt->max_duration_s) {
        char val[48];
        snprintf(val, sizeof val, "%.3g turns", turns);
        fesla__error(err, p->path[0] ? p->path : "pattern", val,
                     "would take longer than the plan budget");
        return -1;
    }
    snprintf(ro->name, sizeof ro->name, "spiral");
    /* the rim ring sets the starting rate */
    double rho0 = fmax(R * sin(th_rim), 0.05 * R);
    double v0 = fmin(v, ring_speed_limit(D, p->e1, p->e2, rho0, rho0 / R));
    double W0 = v0 / rho0;
    double pre_t = D->shape.tmax + D->t_pre;
    double Tflat = 2 * M_PI / W0, Tramp = 0.5 * Tflat;

    struct traj one;
    traj_init(&one);
    struct piece *pc = traj_push(&one, PIECE_SPIRAL);
    if (!pc)
        return -1;
    v3_copy(pc->spiral.c, p->c);
    v3_copy(pc->spiral.o, p->a);
    pc->spiral.R = R;
    ring_amplitude(D, p->e1, p->e2, 1.0, W0, pc->spiral.Are, pc->spiral.Aim);
    struct profile *ph = &pc->spiral.prof;
    profile_begin(ph, &one.pool, -W0 * pre_t, W0);
    profile_cruise_time(ph, &one.pool, pre_t + Tflat + Tramp);
    double ph_after = W0 * (Tflat + Tramp);
    double th_after = th_rim + k * W0 * Tramp / 2;
    double Wcur = W0, aw = D->amax * 0.25 / R, jw = D->jmax * 0.25 / R;
    double rest = (th_end - th_after) / (2 * M_PI * k);
    int nt = (int)ceil(fmax(rest, 0));
    for (int t = 0; t < nt; t++) {
        double frac = fmin(1.0, rest - t);
        double th_a = th_after + k * 2 * M_PI * t, th_b = th_a + k * 2 * M_PI * frac;
        /* sin is concave on [0, pi]: smallest ring at an end, largest in the middle */
        double rho = fmax(R * fmin(sin(th_a), sin(th_b)), 0.05 * R);
        double sm = (th_a < M_PI / 2 && th_b > M_PI / 2) ? 1 : fmax(sin(th_a), sin(th_b));
        double vt = fmin(v, ring_speed_limit(D, p->e1, p->e2, rho, rho / R));
        double Wt = vt / (R * sqrt(sm * sm + k * k));
        if (fabs(Wt - Wcur) > 1e-9 * Wcur) {
            profile_change(ph, &one.pool, Wt, aw, jw);
            Wcur = Wt;
        }
        double s_end, v_end, a_end;
        profile_end_state(ph, &one.pool, &s_end, &v_end, &a_end);
        double target = ph_after + 2 * M_PI * (t + frac);
        if (s_end < target)
            profile_cruise_dist(ph, &one.pool, target - s_end);
    }
    profile_cruise_time(ph, &one.pool, D->t_post + 1e-4);
    /* the spiral stops at the pole with the gate shut: slowing down on the last ring would
     * put pulse after pulse on the same spot */
    double cut_T = ph->T; /* the last turn and its margin end here */
    profile_change(ph, &one.pool, 0, aw, jw);
    /* colatitude: flat rim turn, ramp to k times the longitude rate, then follow it */
    struct profile *co = &pc->spiral.colat;
    profile_begin(co, &one.pool, th_rim, 0);
    profile_cruise_time(co, &one.pool, pre_t + Tflat);
    double dv = k * W0, jr = 4 * dv / (Tramp * Tramp);
    profile_change(co, &one.pool, dv, 1e30, jr);
    for (int i = 1; i < ph->n; i++) {
        const struct jseg *g = &one.pool.seg[ph->first + i];
        profile_push(co, &one.pool, g->dur, k * g->j);
    }
    pc->T = ph->T;
    pc->cut_T = cut_T;
    pc->cut = 1;
    pc->part = pi;
    pc->lag = 0;
    one.t = pc->T;
    ro->cut_length_um += part_area(p) / h;
    int r = adopt_after_move(tr, &one, D, D->t_approach);
    traj_free(&one);
    return r < 0 ? -1 : contour_curved(tr, D, p, pi, ro);
}

int raster_part(struct traj *tr, const fesla_pattern *pat, int pi, const struct design *d,
                struct raster_out *ro, fesla_error *err)
{
    switch (pat->parts[pi].type) {
    case PART_PLANE:
        return raster_plane(tr, pat, pi, d, ro, err);
    case PART_ARC:
    case PART_CYLINDER:
        return raster_arc(tr, pat, pi, d, ro, err);
    case PART_CUP:
        return raster_cup(tr, pat, pi, d, ro, err);
    }
    return -1;
}
