/* twin_embryo.c — the living embryo: both centrosomes move as the paper's model says.
 *
 * Each centrosome has its own twin (twin/): the posterior's parameters come from the camera's
 * twin_* options, the anterior has the same ones but its own M (fewer active force generators
 * in the anterior). Each twin's cell is a sphere of radius W about the centrosome's rest
 * place (0, 0, 0) and (-12, 0, 0); its y is the specimen's y (transverse), so the spindle
 * poles oscillate across the embryo. The twins run on a 3-D grid (sectors about y) so that a
 * one-sided cut is one-sided, and start from an axisymmetric warm-up so the embryo is already
 * oscillating at t = 0.
 *
 * Time is the specimen's clock (s since the camera was made). Pulses arrive with their times;
 * advancing to a frame's time applies them in order, in 10 ms batches: each twin is brought to
 * the batch's time and severs what crosses the voxels then (docs/twin.md, "How a cut enters
 * the model").
 *
 * What is drawn is a sample of the model's MTs, 600 per centrosome, each with a direction, a
 * birth time and a catastrophe length drawn from the model's exponential (mean Vg/lambda). A
 * drawn MT grows at Vg from its centrosome and is never longer than the twin's front in its
 * direction; where it reaches the cortex it binds with the twin's bound probability there and
 * stays for an exponential time of mean 1/kappa, else it undergoes catastrophe; when it dies
 * another is born in a random direction. A cut kills the drawn MTs longer than the front it
 * leaves, and the survivors and newborn regrow the aster as the model's front does. Camera
 * thread only.
 */
#include "specimen.h"

#include "draw.h"
#include "world.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define DRAWN 600
#define SPINDLE 60
#define BATCH_S 0.01
/* The look: a compact, bright centrosome (as with a gamma-tubulin marker), its MTs emerging
 * from its surface and brightening over the first micrometres, where in a real aster they are
 * too dense to tell apart. Drawn from the centre, 600 MTs would outshine the centrosome and
 * shift its apparent centre by tens of nanometres at random. */
#define MT_START 0.8
#define MT_RISE 2.5
#define SPOT_RATE (2 * RATE_CENTRO)

enum { GROWING, BOUND };

struct drawn {
    double d[3];
    double born, lcat, until; /* birth time, catastrophe length, end of its binding */
    double len;               /* at the embryo's current time */
    float bright;
    int state;
};

struct side {
    fesla_twin *tw;
    double centre[3]; /* the twin's cell centre: the centrosome's rest place */
    struct drawn mt[DRAWN];
};

struct pulse {
    double q[3], t;
};

struct twin_embryo {
    struct side s[2]; /* 0 anterior, 1 posterior */
    double t, warm;   /* specimen time; the twins' clock runs warm ahead of it */
    double Vg, lambda, kappa;
    struct pulse *pend;
    size_t npend, cap;
    double a, c;      /* voxel semi-axes */
    double spindle[SPINDLE][2];
    uint64_t rng;
};

void specimen_twin_opts_default(struct specimen_twin_opts *o)
{
    fesla_twin_params_default(&o->posterior);
    o->M_anterior = 520; /* below the onset (550) but on the subcritical limit cycle */
    fesla_twin_config_default(&o->grid);
    o->grid.n_polar = 48, o->grid.n_azimuth = 32, o->grid.dt = 0.1;
    o->y0_posterior = 3, o->y0_anterior = -3;
    o->warmup_s = 300;
}

static double urand(uint64_t *r) { return ((sim_rand(r) >> 11) + 0.5) / 9007199254740992.0; }

static void born(struct twin_embryo *e, struct drawn *m, double t)
{
    double z = 2 * urand(&e->rng) - 1, ph = 2 * M_PI * urand(&e->rng), rr = sqrt(1 - z * z);
    m->d[0] = rr * cos(ph), m->d[1] = rr * sin(ph), m->d[2] = z;
    m->born = t;
    m->lcat = e->lambda > 0 ? -e->Vg / e->lambda * log(urand(&e->rng)) : INFINITY;
    m->bright = (float)(0.6 + 0.8 * urand(&e->rng));
    m->state = GROWING;
}

/* Live m's life up to time t: binding, catastrophes, rebirths. */
static void live(struct twin_embryo *e, struct side *s, struct drawn *m, double t)
{
    for (int guard = 0; guard < 64; guard++) {
        double front = fesla_twin_front(s->tw, m->d), cortex = fesla_twin_cortex_distance(s->tw, m->d);
        if (m->state == BOUND) {
            if (m->until > t) {
                m->len = cortex;
                return;
            }
            born(e, m, m->until);
            continue;
        }
        double t_cat = m->born + m->lcat / e->Vg, t_reach = m->born + front / e->Vg;
        if (front >= cortex - 1e-6 && t_reach <= t && t_reach < t_cat) {
            /* at the cortex: bound as often as the twin's FGs there are, else catastrophe */
            if (urand(&e->rng) < fesla_twin_bound_at(s->tw, m->d)) {
                m->state = BOUND;
                m->until = t_reach - log(urand(&e->rng)) / e->kappa;
            } else {
                born(e, m, t_reach);
            }
            continue;
        }
        if (t_cat <= t) {
            born(e, m, t_cat);
            continue;
        }
        m->len = fmin(e->Vg * (t - m->born), front);
        return;
    }
    m->len = 0;
}

static void live_all(struct twin_embryo *e, double t)
{
    for (int k = 0; k < 2; k++)
        for (int i = 0; i < DRAWN; i++)
            live(e, &e->s[k], &e->s[k].mt[i], t);
}

struct twin_embryo *twin_embryo_new(const struct specimen_twin_opts *o, uint64_t seed,
                                    fesla_twin_error *err)
{
    struct twin_embryo *e = calloc(1, sizeof *e);
    if (!e)
        return NULL;
    e->rng = seed * 0x9e3779b97f4a7c15ull ^ 0x7e1e;
    e->Vg = o->posterior.Vg, e->lambda = o->posterior.lambda, e->kappa = o->posterior.kappa;
    e->warm = o->warmup_s;
    e->a = 0.25, e->c = 0.75;
    double centres[2][3] = {{-12, 0, 0}, {0, 0, 0}}, y0[2] = {o->y0_anterior, o->y0_posterior};
    for (int k = 0; k < 2; k++) {
        struct side *s = &e->s[k];
        memcpy(s->centre, centres[k], sizeof s->centre);
        fesla_twin_params p = o->posterior;
        if (k == 0)
            p.M = o->M_anterior;
        fesla_twin_config c = o->grid, axi = o->grid;
        c.seed = seed * 2 + k;
        axi.n_azimuth = 1, axi.stochastic = 0;
        /* the warm-up on the axisymmetric grid (cheap), then the 3-D twin takes over */
        fesla_twin *w = fesla_twin_new(&p, &axi, y0[k], err);
        s->tw = w ? fesla_twin_new(&p, &c, y0[k], err) : NULL;
        if (!s->tw) {
            fesla_twin_free(w);
            twin_embryo_free(e);
            return NULL;
        }
        fesla_twin_advance(w, e->warm);
        fesla_twin_take_state(s->tw, w, NULL);
        fesla_twin_free(w);
        for (int i = 0; i < DRAWN; i++) /* born at random moments of the last 60 s */
            born(e, &s->mt[i], -60 * urand(&e->rng));
    }
    for (int i = 0; i < SPINDLE; i++)
        e->spindle[i][0] = 1.2 * sim_gauss(&e->rng), e->spindle[i][1] = 1.2 * sim_gauss(&e->rng);
    live_all(e, 0);
    return e;
}

void twin_embryo_free(struct twin_embryo *e)
{
    if (!e)
        return;
    for (int k = 0; k < 2; k++)
        fesla_twin_free(e->s[k].tw);
    free(e->pend);
    free(e);
}

void twin_embryo_ablate(struct twin_embryo *e, const double (*q)[3], const double *t_s, size_t n,
                        double lateral, double axial)
{
    if (e->npend + n > e->cap) {
        size_t cap = e->cap ? e->cap : 4096;
        while (cap < e->npend + n)
            cap *= 2;
        struct pulse *p = realloc(e->pend, cap * sizeof *p);
        if (!p)
            return; /* the pulses happened; only their effect on the picture is lost */
        e->pend = p, e->cap = cap;
    }
    for (size_t i = 0; i < n; i++) {
        memcpy(e->pend[e->npend].q, q[i], sizeof q[i]);
        e->pend[e->npend++].t = t_s ? t_s[i] : e->t;
    }
    e->a = lateral / 2, e->c = axial / 2;
}

/* Sever with pulses [i, j) at the embryo's current time; kill the drawn MTs they cut. */
static void sever(struct twin_embryo *e, size_t i, size_t j)
{
    size_t n = j - i;
    double(*q)[3] = malloc(n * sizeof *q);
    if (!q)
        return;
    for (int k = 0; k < 2; k++) {
        struct side *s = &e->s[k];
        for (size_t v = 0; v < n; v++)
            for (int x = 0; x < 3; x++)
                q[v][x] = e->pend[i + v].q[x] - s->centre[x];
        fesla_twin_sever(s->tw, (const double(*)[3])q, n, e->a, e->c);
        for (int m = 0; m < DRAWN; m++) {
            struct drawn *d = &s->mt[m];
            double front = fesla_twin_front(s->tw, d->d);
            double len = d->state == BOUND ? fesla_twin_cortex_distance(s->tw, d->d)
                                           : fmin(e->Vg * (e->t - d->born), d->lcat);
            if (len > front + 0.05)
                born(e, d, e->t); /* severed: gone, and another nucleates */
        }
    }
    free(q);
}

static void step_to(struct twin_embryo *e, double t)
{
    if (t <= e->t)
        return;
    for (int k = 0; k < 2; k++)
        fesla_twin_advance(e->s[k].tw, t + e->warm);
    e->t = t;
}

void twin_embryo_advance(struct twin_embryo *e, double t)
{
    if (!isfinite(t))
        return;
    size_t i = 0;
    while (i < e->npend && e->pend[i].t <= t) {
        double tb = fmax(e->pend[i].t, e->t);
        size_t j = i;
        while (j < e->npend && e->pend[j].t <= fmax(tb, e->pend[i].t) + BATCH_S &&
               e->pend[j].t <= t)
            j++;
        step_to(e, fmin(tb + BATCH_S / 2, t));
        live_all(e, e->t);
        sever(e, i, j);
        i = j;
    }
    if (i) {
        memmove(e->pend, e->pend + i, (e->npend - i) * sizeof *e->pend);
        e->npend -= i;
    }
    step_to(e, t);
    live_all(e, e->t);
}

static void centrosome(const struct side *s, double out[3])
{
    fesla_twin_state st;
    fesla_twin_state_get(s->tw, &st);
    out[0] = s->centre[0], out[1] = s->centre[1] + st.y_um, out[2] = s->centre[2];
}

void twin_embryo_centrosomes(const struct twin_embryo *e, double out[2][3])
{
    for (int k = 0; k < 2; k++)
        centrosome(&e->s[k], out[k]);
}

void twin_embryo_draw(const struct twin_embryo *e, const struct grid *g)
{
    double C[2][3];
    twin_embryo_centrosomes(e, C);
    for (int k = 0; k < 2; k++) {
        for (int i = 0; i < DRAWN; i++) {
            const struct drawn *m = &e->s[k].mt[i];
            /* the twin's cortex is a sphere; the picture ends at the embryo's outline */
            double len = fmin(m->len, draw_to_cortex(C[k], m->d));
            draw_mt(g, C[k], m->d, MT_START, len, m->bright, INFINITY, MT_RISE);
        }
        draw_spot(g, C[k], SPOT_RATE);
    }
    for (int i = 0; i < SPINDLE; i++) { /* pole to pole, from outside each pole's core */
        double a[3] = {C[0][0], C[0][1] + 0.3 * e->spindle[i][0], C[0][2] + 0.3 * e->spindle[i][1]};
        double b[3] = {C[1][0], C[1][1] + e->spindle[i][0], C[1][2] + e->spindle[i][1]}, d[3];
        double L = 0;
        for (int x = 0; x < 3; x++)
            d[x] = b[x] - a[x], L += d[x] * d[x];
        L = sqrt(L);
        for (int x = 0; x < 3; x++)
            d[x] /= L;
        double from = i % 2 ? 0 : 0.45 * L, to = i % 2 ? 0.55 * L : L;
        draw_mt(g, a, d, fmax(from, MT_START), fmin(to, L - MT_START), 1.2, INFINITY, MT_RISE);
    }
}
