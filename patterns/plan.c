/* plan.c — from raw trajectory to the sample stream the stage and the beam actually get.
 *
 * Building a plan is cheap: the surfaces become a list of pieces (raster.c) and the shutter
 * windows follow from which pieces cut. Samples are then produced on demand, so a plan of a
 * million samples costs no more memory than one of a thousand. For each sample n:
 *   1. the reference is shaped (each axis convolved with its impulses) and fed forward through
 *      the centred model inverse, evaluated one delay plus half a hold ahead: u[n];
 *   2. every model of the family (nominal and each edge of the uncertainty box) is advanced
 *      with the held, delayed command, exactly (matrix exponential, no integration error);
 *   3. each laser pulse falling in this sample interval is placed on the fixed grid k/rep and
 *      the gate is opened for it only if all copies of the shaped reference lie in one cutting
 *      piece *and* every model puts the focus within tolerance of the bounded surface and
 *      outside every keep-out. The gate sample is the one the pulse sees after the picker's
 *      delay; the stream is emitted a few samples late so that decision is always made.
 * Time is the integer sample index; t = n / rate is recomputed, never accumulated.
 */
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define HIST 256 /* commands remembered: the longest delay, in samples, plus two */
#define MAX_WINDOWS 1024
#define TCACHE 32
#ifndef GATE_Z
#define GATE_Z 2
#endif
#define PEND_PULSES 4         /* pulses per sample the verification follows (16 kHz in 20: 1) */
#define CACHE_SAMPLES 200000  /* plans up to 10 s at 20 kHz are streamed once, then replayed */

/* A pulse the gate let through, as each family member places it, for verify.c. */
struct held_pulse {
    int64_t k;
    int part;
    double pos[MAX_FAMILY][3];
};

struct pending {
    int64_t n;
    double cmd[3], act[3];
    int npulse, nwant;
    int nheld;
    struct held_pulse held[PEND_PULSES];
};

struct fesla_plan {
    fesla_pattern *pat;
    fesla_model model;
    fesla_plan_options opt;
    struct family fam;
    struct feedforward ff;
    struct design D;
    struct traj tr;
    double dt;
    int64_t nsamples;
    char raster[64];
    int nwin;
    int64_t win_a[MAX_WINDOWS], win_b[MAX_WINDOWS]; /* shutter open over [a, b] */
    int nwarn;
    char warn[8][192];

    /* stream state */
    int64_t n;       /* next sample to compute */
    int64_t emitted; /* next sample to emit */
    int64_t k;       /* next pulse index */
    /* distinct impulse times over all axes (x and y share theirs), each evaluated once */
    int nimp;
    double imp_t[3 * MAX_IMPULSES], imp_w[3 * MAX_IMPULSES][3];
    int cursor[3 * MAX_IMPULSES];
    int ecursor[3 * MAX_IMPULSES];
    struct axis_sim sim[MAX_FAMILY][3];
    double y[MAX_FAMILY][3][2];     /* each member's state, deviation from `from` */
    double uhist[HIST][3];          /* ring of past commands */
    struct pending *buf;            /* samples computed but not yet emitted */
    int nbuf, lookahead;
    uint8_t last_gate;
    /* Pulses fall at a few phases inside a sample (4 for 16 kHz in 20 kHz); the exact
     * inter-sample propagators for those phases are computed once. */
    int ntc;
    struct {
        int64_t key;
        struct axis_phase sub[MAX_FAMILY][3];
    } tc[TCACHE];
    double where[MAX_FAMILY][3]; /* the last pulse decided, as each member places it */
    int where_part;

    /* verification over the box at creation (verify.c), and the samples it streamed */
    struct verify *ver;
    fesla_box_result box;
    double *part_cov;
    fesla_sample *cache;
    int64_t ncache; /* == nsamples when every sample is cached */
};

void fesla_plan_options_default(fesla_plan_options *o)
{
    memset(o, 0, sizeof *o);
    o->rate_hz = 20000;
    o->rep_rate_hz = 16000;
    o->gate_delay_s = 5e-6;
    o->shutter_open_delay_s = 1.5e-3;
    o->shutter_close_delay_s = 1.5e-3;
    o->tolerance_um = 0;
    for (int i = 0; i < 3; i++)
        o->anchor_stage_um[i] = 100;
    o->rotation[0] = o->rotation[4] = o->rotation[8] = 1;
    o->max_samples = 20000000; /* 1000 s at 20 kHz */
    o->max_duration_s = 60;
    o->shaper = FESLA_SHAPER_AUTO;
    o->speed = 1;
    o->density = 1;
}

static void warn(fesla_plan *p, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void warn(fesla_plan *p, const char *fmt, ...)
{
    if (p->nwarn >= 8)
        return;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(p->warn[p->nwarn++], sizeof p->warn[0], fmt, ap);
    va_end(ap);
}

static int check_options(const fesla_plan_options *o, fesla_error *err)
{
    char v[64];
#define BAD(field, val, ...)                                                                       \
    do {                                                                                           \
        snprintf(v, sizeof v, "%.9g", (double)(val));                                              \
        fesla__error(err, field, v, __VA_ARGS__);                                                  \
        return -1;                                                                                 \
    } while (0)
    if (!(o->rate_hz >= 100 && o->rate_hz <= 1e6))
        BAD("rate_hz", o->rate_hz, "must be in [100, 1e6] Hz");
    if (!(o->rep_rate_hz >= 1 && o->rep_rate_hz <= 1e8))
        BAD("rep_rate_hz", o->rep_rate_hz, "must be in [1, 1e8] Hz");
    if (!(o->gate_delay_s >= 0 && o->gate_delay_s < 0.1))
        BAD("gate_delay_s", o->gate_delay_s, "must be in [0, 0.1) s");
    if (!(o->shutter_open_delay_s >= 0 && o->shutter_open_delay_s < 1))
        BAD("shutter_open_delay_s", o->shutter_open_delay_s, "must be in [0, 1) s");
    if (!(o->shutter_close_delay_s >= 0 && o->shutter_close_delay_s < 1))
        BAD("shutter_close_delay_s", o->shutter_close_delay_s, "must be in [0, 1) s");
    if (!(o->tolerance_um >= 0 && o->tolerance_um <= 100))
        BAD("tolerance_um", o->tolerance_um, "must be in (0, 100] um (0 keeps the pattern's)");
    if (!(o->speed > 0 && o->speed <= 4))
        BAD("speed", o->speed, "must be in (0, 4]");
    if (!(o->density >= 1 && o->density <= 4))
        BAD("density", o->density, "must be in [1, 4]");
    if (!(o->max_duration_s > 0) || !(o->max_samples > 0))
        BAD("max_duration_s", o->max_duration_s, "budget must be positive");
    for (int i = 0; i < 3; i++)
        if (!isfinite(o->from_um[i]) || fabs(o->from_um[i]) > 1e4)
            BAD("from", o->from_um[i], "must be finite and within 1e4 um");
    for (int i = 0; i < 9; i++)
        if (!isfinite(o->rotation[i]))
            BAD("rotation", o->rotation[i], "must be finite");
#undef BAD
    return 0;
}

/* Lower bound of the time a part needs: area over the widest possible swath at cut speed. */
static double part_time_bound(const struct part *p, double rep)
{
    double swath = fmax(p->axial_um, p->lateral_um) * 1.5;
    return part_area(p) / (swath * p->spacing_um * rep);
}

static void design_numbers(fesla_plan *P, fesla_shaper kind)
{
    struct design *D = &P->D;
    const fesla_model *m = &P->model;
    memset(D, 0, sizeof *D);
    shaping_design(&D->shape, kind, m);
    D->model = &P->model;
    D->opt = &P->opt;
    D->fam = &P->fam;
    D->ff = &P->ff;
    /* Design limits below the stage's: the centred feed-forward inverts no model exactly, so
     * the modelled motion rings a little on top of the reference, and more without a shaper;
     * a stage 10 % stiffer than its model then still stays within its limits. */
    bool shaped = kind != FESLA_SHAPER_NONE;
    double margin = shaped ? 0.96 : 0.90;
    D->vmax = m->v_max_um_s * margin;
    D->amax = m->a_max_um_s2 * margin;
    /* jerk rings most on top of the reference: the stage's measured jerk (finite differences
     * at the plan rate) overshoots the reference's by up to 5 % on the nominal stage, and a
     * stage 10 % stiffer by 25 % more (tests/patterns/generate.py) */
    D->jmax = m->j_max_um_s3 * margin * 0.88;
    D->rep_hz = P->opt.rep_rate_hz;
    D->speed = P->opt.speed;
    D->density = P->opt.density;
    for (int k = 0; k < 3; k++) {
        D->tau_spread[k] = P->ff.tau_spread[k];
        D->kappa_spread[k] = P->ff.kappa_spread[k];
    }
    double fmin_hz = INFINITY;
    for (int k = 0; k < 3; k++)
        fmin_hz = fmin(fmin_hz, fmin(m->box[k].f_hz[0], m->axis[k].f_hz));
    double period = 1 / fmin_hz;
    /* Settling before an edge: a shaper cancels ringing within its own span, so a shaped
     * profile may reach an edge the moment its reference does; without one the family needs
     * most of a period for the ringing of a turnaround to die down. Approaches are as short
     * as the gate allows: the robust gate, not these numbers, keeps pulses accurate, so a
     * too-short approach costs coverage (which the tests measure), never accuracy. */
    D->t_pre = shaped ? 0.0 : 0.6 * period;
    D->t_post = 0.02 * period;
    D->t_approach = shaped ? 0.3 * period : 1.3 * period;
}

static void add_window(fesla_plan *P, double t_first, double t_last)
{
    /* commanded open so that the shutter is open at t - delay for every pulse in range */
    int64_t a = (int64_t)floor((t_first - P->opt.shutter_open_delay_s) / P->dt) - 2;
    int64_t b = (int64_t)floor((t_last - P->opt.shutter_close_delay_s) / P->dt) + 2;
    if (a < 0)
        a = 0;
    if (b < a)
        return;
    /* merge with the previous window unless the gap is long enough to close and reopen */
    double gap = 2 * (P->opt.shutter_open_delay_s + P->opt.shutter_close_delay_s) + 5e-3;
    if (P->nwin > 0 && (a - P->win_b[P->nwin - 1]) * P->dt < gap) {
        P->win_b[P->nwin - 1] = b;
        return;
    }
    if (P->nwin < MAX_WINDOWS) {
        P->win_a[P->nwin] = a;
        P->win_b[P->nwin] = b;
        P->nwin++;
    } else {
        P->win_b[P->nwin - 1] = b;
    }
}

static int build(fesla_plan *P, fesla_error *err)
{
    fesla_pattern *pat = P->pat;
    struct traj *tr = &P->tr;
    traj_init(tr);

    /* budget before any work: a plan that cannot fit is refused with its size */
    double tmin = 0;
    for (int i = 0; i < pat->nparts; i++) /* the surface at full speed, and a settled approach */
        tmin += part_time_bound(&pat->parts[i], P->opt.rep_rate_hz) + fmax(P->D.t_approach, 1e-3);
    if (tmin > P->opt.max_duration_s) {
        char v[48];
        snprintf(v, sizeof v, "at least %.3g s", tmin);
        fesla__error(err, "duration", v, "exceeds the plan budget of %g s", P->opt.max_duration_s);
        return -1;
    }

    struct piece *h = traj_push(tr, PIECE_HOLD);
    if (!h)
        goto oom;
    v3_copy(h->hold.p, P->opt.from_um);
    h->T = 3 * P->dt;
    tr->t = h->T;

    /* parts in travel-minimising order: always the nearest next */
    bool *done = calloc(pat->nparts, sizeof *done);
    if (!done)
        goto oom;
    char names[64] = "";
    for (int it = 0; it < pat->nparts; it++) {
        struct kstate cur;
        traj_end_state(tr, &cur);
        int best = -1;
        double bd = INFINITY;
        for (int i = 0; i < pat->nparts; i++) {
            double d = v3_dist(cur.p, pat->parts[i].c);
            if (!done[i] && d < bd)
                bd = d, best = i;
        }
        done[best] = true;
        struct raster_out ro = {"", 0, false};
        if (raster_part(tr, pat, best, &P->D, &ro, err)) {
            free(done);
            return -1;
        }
        if (ro.stage_clipped && !P->opt.allow_partial) {
            char v[96], field[128];
            snprintf(field, sizeof field, "pattern%s%s", pat->parts[best].path[0] ? "." : "",
                     pat->parts[best].path);
            snprintf(v, sizeof v, "stage range [%g, %g] um", P->model.axis[0].min_um,
                     P->model.axis[0].max_um);
            fesla__error(err, field, v, "%s", "lies partly outside the stage range: it cannot "
                         "be cut completely from this anchor");
            if (err)
                err->code = FESLA_ERROR_UNPLANNABLE;
            free(done);
            return -1;
        }
        if (ro.stage_clipped)
            warn(P, "%s: part of the surface lies outside the stage range and is not cut",
                 pat->parts[best].path[0] ? pat->parts[best].path : "pattern");
        if (!strstr(names, ro.name) && strlen(names) + strlen(ro.name) + 2 < sizeof names) {
            if (names[0])
                strcat(names, "+");
            strcat(names, ro.name);
        }
        if (tr->t > P->opt.max_duration_s)
            break;
    }
    free(done);
    snprintf(P->raster, sizeof P->raster, "%s", names);

    struct kstate home = {0};
    v3_copy(home.p, P->opt.from_um);
    traj_move(tr, &home, &P->D, 0);
    if (tr->oom || tr->pool.oom)
        goto oom;

    double total = tr->t + P->D.shape.tmax;
    double dmax = 0;
    for (int k = 0; k < 3; k++)
        dmax = fmax(dmax, fmax(P->model.box[k].delay_s[1], P->model.axis[k].delay_s));
    P->nsamples = (int64_t)ceil((total + dmax) / P->dt) + 4;
    if (total > P->opt.max_duration_s || P->nsamples > P->opt.max_samples) {
        char v[48];
        snprintf(v, sizeof v, "%.6g s (%lld samples)", total, (long long)P->nsamples);
        fesla__error(err, "duration", v, "exceeds the plan budget of %g s / %lld samples",
                     P->opt.max_duration_s, (long long)P->opt.max_samples);
        return -1;
    }

    /* shutter windows: where a cutting piece can have the shaped motion fully inside it */
    for (int i = 0; i < tr->n; i++) {
        const struct piece *pc = &tr->p[i];
        if (pc->cut < 0)
            continue;
        double len = pc->cut_T > 0 ? pc->cut_T : pc->T;
        double a = pc->t0 + P->D.shape.tmax, b = pc->t0 + len + P->D.shape.tmin;
        if (b > a)
            add_window(P, a, b);
    }
    if (P->nwin == 0) {
        fesla__error(err, "pattern", "", "nothing to cut: every part was clipped away");
        return -1;
    }
    return 0;
oom:
    fesla__error(err, "plan", "", "out of memory");
    return -1;
}

/* "auto" plans the pattern both shaped (ZV) and unshaped and keeps the shorter plan, since
 * which wins depends on the raster (tests/bench/plan): turnarounds on lines and rings excite the
 * stage and ZV cancels that, while a fast ring has no such events and shaping only delays it.
 * Cups stay unshaped: their spiral changes its angular rate all the time, the shaper bends it
 * off the sphere and the gate then thins it out (coverage 0.88 on an oblique cup).
 * Building a plan is cheap next to streaming it; a shaped plan costs about twice as much to
 * stream (one reference evaluation per distinct impulse), so ZV must save at least
 * AUTO_ZV_GAIN of the duration to be kept. */
#define AUTO_ZV_GAIN 0.02

static fesla_plan *create(const fesla_pattern *pat, const fesla_model *model,
                          const fesla_plan_options *o, fesla_error *err);
static int verify_plan(fesla_plan *P, fesla_error *err);

/* The first of two candidate plans that keeps the guarantee over the box; with allow_partial
 * the better covered of the two if neither does. Frees what it does not return. */
static fesla_plan *verified(fesla_plan *a, fesla_plan *b, const fesla_plan_options *o,
                            fesla_error *err)
{
    fesla_error eb;
    if (a && verify_plan(a, err) == 0) {
        fesla_plan_free(b);
        return a;
    }
    if (b && verify_plan(b, a ? &eb : err) == 0) {
        fesla_plan_free(a);
        return b;
    }
    if (a && b && o->allow_partial && b->box.coverage > a->box.coverage) {
        fesla_plan_free(a);
        return b;
    }
    fesla_plan_free(b);
    if (a && o->allow_partial && a->box.stages > 0)
        return a;
    fesla_plan_free(a);
    return NULL;
}

static fesla_plan *plan_auto(const fesla_pattern *pat, const fesla_model *model,
                             const fesla_plan_options *o, fesla_error *err)
{
    fesla_plan_options oz = *o, on = *o;
    oz.shaper = FESLA_SHAPER_ZV;
    on.shaper = FESLA_SHAPER_NONE;
    bool all_cups = true;
    for (int i = 0; i < pat->nparts; i++)
        all_cups &= pat->parts[i].type == PART_CUP;
    if (all_cups)
        return verified(create(pat, model, &on, err), NULL, o, err);
    fesla_error ez, en;
    fesla_plan *z = create(pat, model, &oz, &ez);
    fesla_plan *n = create(pat, model, &on, &en);
    if (!z && !n) {
        if (err)
            *err = ez;
        return NULL;
    }
    if (z && n && (double)z->nsamples < (1 - AUTO_ZV_GAIN) * (double)n->nsamples)
        return verified(z, n, o, err);
    return n ? verified(n, z, o, err) : verified(z, NULL, o, err);
}

fesla_plan *fesla_plan_create(const fesla_pattern *pat, const fesla_model *model,
                              const fesla_plan_options *opt, fesla_error *err)
{
    fesla_plan_options o;
    if (opt)
        o = *opt;
    else
        fesla_plan_options_default(&o);
    if (!pat || !model || check_options(&o, err))
        return create(pat, model, &o, err);
    /* A plan that misses the guarantee somewhere in the box is tried again slower (every
     * margin of the raster grows as the speed drops) before it is refused or, on request,
     * kept as partial at the speed asked for. */
    /* slower for what lags, denser for the slivers passes leave at keep-outs and edges */
    static const double slower[] = {1, 0.7, 1, 0.5, 0.35}, denser[] = {1, 1, 1.5, 1.5, 2};
    for (int i = 0; i < 5; i++) {
        fesla_plan_options oi = o;
        oi.speed = o.speed * slower[i];
        oi.density = fmin(o.density * denser[i], 4);
        oi.allow_partial = 0;
        fesla_error e;
        memset(&e, 0, sizeof e);
        fesla_plan *P = oi.shaper == FESLA_SHAPER_AUTO
                            ? plan_auto(pat, model, &oi, &e)
                            : verified(create(pat, model, &oi, &e), NULL, &oi, &e);
        if (P)
            return P;
        if (i == 0 && err) /* the first refusal is the one told */
            *err = e;
        if (e.code != FESLA_ERROR_UNPLANNABLE)
            return NULL;
    }
    if (!o.allow_partial)
        return NULL;
    return o.shaper == FESLA_SHAPER_AUTO ? plan_auto(pat, model, &o, err)
                                         : verified(create(pat, model, &o, err), NULL, &o, err);
}

/* A plan built but not yet verified over the box. */
static fesla_plan *create(const fesla_pattern *pat, const fesla_model *model,
                          const fesla_plan_options *opt, fesla_error *err)
{
    if (!pat || !model) {
        fesla__error(err, "plan", "", "needs a pattern and a model");
        return NULL;
    }
    fesla_plan_options o;
    if (opt)
        o = *opt;
    else
        fesla_plan_options_default(&o);
    if (check_options(&o, err))
        return NULL;
    fesla_plan *P = calloc(1, sizeof *P);
    if (!P) {
        fesla__error(err, "plan", "", "out of memory");
        return NULL;
    }
    P->pat = fesla_pattern_parse(pat->json, strlen(pat->json), err);
    if (!P->pat) {
        free(P);
        return NULL;
    }
    if (o.tolerance_um > 0)
        pattern_set_tolerance(P->pat, o.tolerance_um);
    P->model = *model;
    fesla_error me;
    if (fesla_model_check(model, &me)) {
        char field[sizeof me.field];
        snprintf(field, sizeof field, "model.%.80s", me.field);
        fesla__error(err, field, me.value, "%s", me.problem);
        fesla_plan_free(P);
        return NULL;
    }
    P->opt = o;
    P->dt = 1 / o.rate_hz;
    P->lookahead = (int)ceil(o.gate_delay_s * o.rate_hz) + 4;
    P->nbuf = P->lookahead + 8;
    P->buf = calloc(P->nbuf, sizeof *P->buf);
    if (!P->buf) {
        fesla__error(err, "plan", "", "out of memory");
        fesla_plan_free(P);
        return NULL;
    }
    model_family(&P->model, &P->fam);
    model_feedforward(&P->model, &P->fam, 1 / o.rate_hz, &P->ff);
    for (int m = 0; m < P->fam.n; m++)
        for (int a = 0; a < 3; a++) {
            axis_sim_init(&P->sim[m][a], &P->fam.m[m].ax[a], 1 / o.rate_hz);
            if (P->sim[m][a].whole + 2 >= HIST) {
                char v[48];
                snprintf(v, sizeof v, "%.6g us", P->fam.m[m].ax[a].delay_s * 1e6);
                fesla__error(err, "model.delay_us", v, "must be below %d plan samples (%.6g us)",
                             HIST - 2, (HIST - 2) * 1e6 / o.rate_hz);
                fesla_plan_free(P);
                return NULL;
            }
        }

    design_numbers(P, o.shaper);
    P->nimp = 0;
    for (int a = 0; a < 3; a++)
        for (int i = 0; i < P->D.shape.ax[a].n; i++) {
            double t = P->D.shape.ax[a].t[i];
            int j = 0;
            while (j < P->nimp && fabs(P->imp_t[j] - t) > 1e-12)
                j++;
            if (j == P->nimp) {
                P->imp_t[j] = t;
                memset(P->imp_w[j], 0, sizeof P->imp_w[j]);
                P->nimp++;
            }
            P->imp_w[j][a] += P->D.shape.ax[a].A[i];
        }
    double tol = INFINITY;
    for (int i = 0; i < P->pat->nparts; i++)
        tol = fmin(tol, P->pat->parts[i].tol_um);
    /* the gate keeps 10 % of the tolerance for what the family does not model */
    P->D.tol_gate = 0.9 * tol;
    P->D.normal_budget_um = 0.45 * tol;

    if (build(P, err)) {
        fesla_plan_free(P);
        return NULL;
    }
    fesla_plan_rewind(P);
    return P;
}

void fesla_plan_free(fesla_plan *P)
{
    if (!P)
        return;
    traj_free(&P->tr);
    fesla_pattern_free(P->pat);
    free(P->buf);
    free(P->cache);
    free(P->part_cov);
    verify_free(P->ver);
    free(P);
}

int64_t fesla_plan_samples(const fesla_plan *P) { return P->nsamples; }
double fesla_plan_rate(const fesla_plan *P) { return P->opt.rate_hz; }
const char *fesla_plan_raster(const fesla_plan *P) { return P->raster; }
const char *fesla_plan_shaper_name(const fesla_plan *P) { return shaper_name(P->D.shape.kind); }
const fesla_pattern *plan_pattern(const fesla_plan *P) { return P->pat; }
const fesla_pattern *fesla_plan_pattern(const fesla_plan *P) { return P->pat; }
const fesla_model *plan_model(const fesla_plan *P) { return &P->model; }
const fesla_plan_options *plan_options(const fesla_plan *P) { return &P->opt; }

int plan_warnings(const fesla_plan *P, char (*w)[192], int max)
{
    int n = P->nwarn < max ? P->nwarn : max;
    for (int i = 0; i < n; i++)
        memcpy(w[i], P->warn[i], sizeof w[i]);
    return n;
}

void fesla_plan_rewind(fesla_plan *P)
{
    P->n = 0;
    P->emitted = 0;
    P->k = 0;
    P->last_gate = 0;
    P->ntc = 0;
    for (int i = 0; i < P->nbuf; i++)
        P->buf[i].n = -1;
    memset(P->cursor, 0, sizeof P->cursor);
    memset(P->ecursor, 0, sizeof P->ecursor);
    memset(P->y, 0, sizeof P->y);
    for (int i = 0; i < HIST; i++)
        v3_copy(P->uhist[i], P->opt.from_um);
}

/* The shaped reference and its command at sample n. */
static void command(fesla_plan *P, int64_t n, double u[3])
{
    double t = (double)n * P->dt + P->ff.advance;
    double x[3] = {0, 0, 0}, v[3] = {0, 0, 0}, acc[3] = {0, 0, 0};
    for (int i = 0; i < P->nimp; i++) {
        struct kstate ks;
        traj_eval(&P->tr, t - P->imp_t[i], &P->cursor[i], &ks);
        for (int a = 0; a < 3; a++) {
            double w = P->imp_w[i][a];
            x[a] += w * ks.p[a];
            v[a] += w * ks.v[a];
            acc[a] += w * ks.a[a];
        }
    }
    for (int a = 0; a < 3; a++) {
        double r = P->opt.from_um[a];
        u[a] = r + (x[a] + P->ff.tau[a] * v[a] + P->ff.kappa[a] * acc[a] - r) / P->ff.gain[a];
    }
}

/* Which cutting piece the shaped reference is entirely inside at time t, or -1. */
static int eligible(fesla_plan *P, double t)
{
    int piece = -2;
    for (int i = 0; i < P->nimp; i++) {
        double ti = t - P->imp_t[i];
        int j = traj_find(&P->tr, ti, &P->ecursor[i]);
        const struct piece *pc = &P->tr.p[j];
        if (pc->cut < 0 || ti < pc->t0 || ti > pc->t0 + (pc->cut_T > 0 ? pc->cut_T : pc->T))
            return -1;
        if (piece == -2)
            piece = j;
        else if (piece != j)
            return -1;
    }
    return piece;
}

/* Inter-sample propagators for phase tau, from the cache when the phase repeats. */
static const struct axis_phase (*propagators(fesla_plan *P, double tau))[3]
{
    int64_t key = llround(tau * 1e12);
    for (int i = 0; i < P->ntc; i++)
        if (P->tc[i].key == key)
            return P->tc[i].sub;
    int slot = P->ntc < TCACHE ? P->ntc++ : (int)(key % TCACHE);
    P->tc[slot].key = key;
    for (int m = 0; m < P->fam.n; m++)
        for (int a = 0; a < 3; a++)
            axis_sim_phase(&P->sim[m][a], tau, P->dt, &P->tc[slot].sub[m][a]);
    return P->tc[slot].sub;
}

/* The command of sample i (the start position before the plan). */
static const double *cmd_at(const fesla_plan *P, int64_t i)
{
    return i < 0 ? P->opt.from_um : P->uhist[i % HIST];
}

/* The gained inputs member m's axis a sees during sample n: before and after its delay's
 * fraction of the sample. */
static void inputs(const fesla_plan *P, int m, int a, int64_t n, double *vo, double *vn)
{
    const struct axis_sim *s = &P->sim[m][a];
    double r = P->opt.from_um[a];
    *vo = s->gain * (cmd_at(P, n - s->whole - 1)[a] - r);
    *vn = s->gain * (cmd_at(P, n - s->whole)[a] - r);
}

static bool in_stage(const fesla_plan *P, const double x[3])
{
    for (int k = 0; k < 3; k++) {
        double s = P->opt.anchor_stage_um[k] - v3_dot(&P->opt.rotation[3 * k], x);
        if (s < P->model.axis[k].min_um || s > P->model.axis[k].max_um)
            return false;
    }
    return true;
}

/* Decide pulse k. Each axis' position depends on its own stage only, so over the whole box
 * (every member's value per axis, crossed between axes: 64 corners for f and zeta) the focus
 * lies in the box spanned by each axis' extremes; the pulse is kept only if every corner of
 * that box is within tolerance of the piece's part and the whole box misses every keep-out. */
static bool want_pulse(fesla_plan *P, double tk, int64_t n)
{
    int pi = eligible(P, tk);
    if (pi < 0)
        return false;
    const struct part *part = &P->pat->parts[P->tr.p[pi].part];
    P->where_part = P->tr.p[pi].part;
    double tau = tk - n * P->dt;
    const struct axis_phase(*sub)[3] = propagators(P, tau);
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int m = 0; m < P->fam.n; m++)
        for (int a = 0; a < 3; a++) {
            double vo, vn;
            inputs(P, m, a, n, &vo, &vn);
            const struct axis_phase *ph = &sub[m][a];
            double x = P->opt.from_um[a] + ph->a[0] * P->y[m][a][0] + ph->a[1] * P->y[m][a][1] +
                       ph->b_old * vo + ph->b_new * vn;
            P->where[m][a] = x;
            lo[a] = fmin(lo[a], x);
            hi[a] = fmax(hi[a], x);
        }
    for (int m = 0; m < P->fam.n; m++)
        for (int c = 0; c < GATE_Z; c++) {
            double pos[3] = {P->where[m][0], P->where[m][1], c ? hi[2] : lo[2]};
            if (GATE_Z == 1)
                pos[2] = P->where[m][2];
            if (c && hi[2] == lo[2])
                continue;
            if (surface_distance(part, pos) > P->D.tol_gate || !in_stage(P, pos))
                return false;
        }
    /* keep-outs: the point of the box nearest to each sphere's centre */
    for (int i = 0; i < P->pat->nparts; i++) {
        const struct part *q = &P->pat->parts[i];
        for (int j = 0; j < q->nkeep; j++) {
            double d2 = 0;
            for (int a = 0; a < 3; a++)
                d2 += sqr(q->keep[j].c[a] - clampd(q->keep[j].c[a], lo[a], hi[a]));
            if (d2 < sqr(q->keep[j].r + 0.02))
                return false;
        }
    }
    return true;
}

static bool shutter_at(const fesla_plan *P, int64_t n)
{
    for (int i = 0; i < P->nwin; i++)
        if (n >= P->win_a[i] && n <= P->win_b[i])
            return true;
    return false;
}

/* Compute sample n into the ring, advance the family, decide pulses in [n dt, (n+1) dt). */
static void step(fesla_plan *P)
{
    int64_t n = P->n;
    struct pending *pe = &P->buf[n % P->nbuf];
    pe->npulse = pe->nwant = pe->nheld = 0;
    pe->n = n;
    double u[3];
    command(P, n, u);
    v3_copy(pe->cmd, u);
    for (int a = 0; a < 3; a++)
        pe->act[a] = P->opt.from_um[a] + P->y[0][a][0];
    v3_copy(P->uhist[n % HIST], u);

    /* pulses in this interval */
    double t_end = (n + 1) * P->dt;
    for (;;) {
        double tk = (double)P->k / P->opt.rep_rate_hz;
        if (tk >= t_end)
            break;
        double g = (tk - P->opt.gate_delay_s) * P->opt.rate_hz;
        int64_t gn = (int64_t)floor(g + 1e-9);
        bool w = want_pulse(P, tk, n);
        if (gn >= 0 && gn > n - P->nbuf) {
            struct pending *gp = &P->buf[gn % P->nbuf];
            if (gp->n == gn) {
                gp->npulse++;
                gp->nwant += w;
                if (w && P->ver && gp->nheld < PEND_PULSES) {
                    struct held_pulse *hp = &gp->held[gp->nheld++];
                    hp->k = P->k;
                    hp->part = P->where_part;
                    memcpy(hp->pos, P->where, (size_t)P->fam.n * sizeof P->where[0]);
                }
                /* a pulse right on a sample boundary: keep both neighbours consistent */
                double fr = g - floor(g + 1e-9);
                if ((fr < 2e-9 || fr > 1 - 2e-9) && gn - 1 > n - P->nbuf && gn >= 1) {
                    struct pending *gq = &P->buf[(gn - 1) % P->nbuf];
                    if (gq->n == gn - 1) {
                        gq->npulse++;
                        gq->nwant += w;
                    }
                }
            }
        }
        P->k++;
    }
    for (int m = 0; m < P->fam.n; m++)
        for (int a = 0; a < 3; a++) {
            const struct axis_sim *sm = &P->sim[m][a];
            double vo, vn, y0 = P->y[m][a][0], y1 = P->y[m][a][1];
            inputs(P, m, a, n, &vo, &vn);
            P->y[m][a][0] = sm->Ad[0][0] * y0 + sm->Ad[0][1] * y1 + sm->c_old[0] * vo +
                            sm->c_new[0] * vn;
            P->y[m][a][1] = sm->Ad[1][0] * y0 + sm->Ad[1][1] * y1 + sm->c_old[1] * vo +
                            sm->c_new[1] * vn;
        }
    P->n++;
}

static void emit(fesla_plan *P, fesla_sample *s)
{
    int64_t n = P->emitted;
    struct pending *pe = &P->buf[n % P->nbuf];
    s->n = n;
    v3_copy(s->cmd, pe->cmd);
    v3_copy(s->act, pe->act);
    uint8_t g;
    if (pe->npulse > 0) {
        g = pe->nwant == pe->npulse;
    } else {
        /* no pulse sees this sample: keep the gate as it was unless the next pulse sample
         * wants it off (no gate edges without a reason) */
        g = P->last_gate;
        for (int64_t j = n + 1; j < P->n && j <= n + 3; j++) {
            struct pending *q = &P->buf[j % P->nbuf];
            if (q->npulse > 0) {
                g = g && q->nwant == q->npulse;
                break;
            }
        }
    }
    if (n >= P->nsamples - 2)
        g = 0;
    s->gate = g;
    P->last_gate = g;
    s->shutter = shutter_at(P, n);
    /* the pulses this gate sample lets through are delivered if the shutter is open for them */
    for (int i = 0; g && P->ver && i < pe->nheld; i++) {
        const struct held_pulse *hp = &pe->held[i];
        double tk = (double)hp->k / P->opt.rep_rate_hz;
        int64_t si = (int64_t)floor((tk - P->opt.shutter_open_delay_s) * P->opt.rate_hz);
        if (si >= 0 && shutter_at(P, si))
            verify_pulse(P->ver, hp->part, (const double(*)[3])hp->pos);
    }
    P->emitted++;
}

static size_t stream(fesla_plan *P, fesla_sample *buf, size_t max)
{
    size_t got = 0;
    while (got < max && P->emitted < P->nsamples) {
        /* compute far enough ahead that every pulse seeing `emitted` has been decided */
        while (P->n < P->nsamples && P->n <= P->emitted + P->lookahead)
            step(P);
        if (P->n <= P->emitted) /* tail: the last samples need no look-ahead */
            step(P);
        emit(P, &buf[got++]);
    }
    return got;
}

size_t fesla_plan_read(fesla_plan *P, fesla_sample *buf, size_t max)
{
    if (P->ncache != P->nsamples || !P->cache)
        return stream(P, buf, max);
    /* streamed once already, when it was verified */
    int64_t left = P->nsamples - P->emitted;
    size_t got = (size_t)(left < (int64_t)max ? left : (int64_t)max);
    memcpy(buf, P->cache + P->emitted, got * sizeof *buf);
    P->emitted += (int64_t)got;
    return got;
}

/* Stream the plan once, judging every delivered pulse over the box (verify.c), and keep the
 * samples if they fit so that the caller's own read costs nothing. Returns verify_result's. */
static int verify_plan(fesla_plan *P, fesla_error *err)
{
    P->ver = verify_new(P->pat, &P->fam);
    free(P->part_cov);
    P->part_cov = calloc((size_t)P->pat->nparts, sizeof *P->part_cov);
    if (!P->ver || !P->part_cov) {
        verify_free(P->ver);
        P->ver = NULL;
        fesla__error(err, "plan", "", "out of memory");
        if (err)
            err->code = FESLA_ERROR_NOMEM;
        return -1;
    }
    if (!P->cache && P->nsamples <= CACHE_SAMPLES)
        P->cache = malloc((size_t)P->nsamples * sizeof *P->cache); /* NULL: stream again */
    P->ncache = 0;
    fesla_plan_rewind(P);
    fesla_sample local[512];
    for (;;) {
        fesla_sample *dst = P->cache ? P->cache + P->emitted : local;
        size_t want = P->cache ? 4096 : 512;
        if (stream(P, dst, want) == 0)
            break;
    }
    int rc = verify_result(P->ver, &P->box, P->part_cov, err);
    verify_free(P->ver);
    P->ver = NULL;
    P->ncache = P->cache ? P->nsamples : 0;
    fesla_plan_rewind(P);
    return rc;
}

const fesla_box_result *fesla_plan_box(const fesla_plan *P) { return &P->box; }
const char *fesla_plan_outcome(const fesla_plan *P) { return P->box.complete ? "complete" : "partial"; }
double fesla_plan_part_coverage(const fesla_plan *P, int i)
{
    return i >= 0 && i < P->pat->nparts && P->part_cov ? P->part_cov[i] : -1;
}
