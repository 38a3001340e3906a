/* specimen.c — what the simulated camera looks at: a one-cell embryo, a flat field, or dark.
 *
 * Specimen frame as in the paper and the shared patterns: origin at the posterior centrosome
 * (its rest position), x anterior -> posterior, z the optical axis. The embryo is an ellipsoid
 * (50 x 30 x 30 um) centred at x = -10; the spindle runs from the anterior centrosome at
 * x = -12 to the posterior one at the origin (draw.c has the look).
 *
 * Two embryos. The living one (SPECIMEN_TWIN, twin_embryo.c) is the paper's model: both
 * centrosomes move as their twins say, its microtubules grow, pull and are severed by cuts,
 * in simulated time. The static one (SPECIMEN_EMBRYO) never moves: each centrosome has 600
 * astral microtubules of fixed random lengths; every delivered pulse marks its voxel in a 3-D
 * grid and a microtubule through a marked voxel is severed there for good (its plus-end part
 * goes dark), so a cut stays visible. In the still one and on a slide (the flat field) a burnt
 * voxel is bleached too: the diffuse fluorescence there keeps a third of its light, so a test
 * burn leaves a dark spot where the laser's focus was.
 *
 * Rendering is only what is seen: a texture of photon rates for the current focal plane is
 * built for the region the ROI shows (plus a margin for stage motion) and cached by focus and
 * ablation version; frames resample it with one bilinear shift. The static embryo's texture
 * holds everything; the living one's holds the cytoplasm, and its moving parts are drawn onto
 * each frame. Camera thread only.
 */
#include "specimen.h"

#include "draw.h"
#include "world.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define EMBRYO_GRID 0.2 /* ablation grid cell of the embryos, um */
#define SLIDE_GRID 0.1 /* and of a slide, where a burn's centre is measured to a tenth of a pixel */

struct mt {
    double c[3], d[3]; /* start (centrosome) and unit direction */
    double len, cut;   /* length, and where it was severed (len if intact) */
    double bright;
};

struct specimen {
    int kind;
    double flat_rate;
    struct mt *mts;
    int nmt;
    double centro[2][3];
    struct twin_embryo *twin;
    /* ablation grid over the embryo's bounding box (static embryo) */
    double lo[3], cell;
    double burnt_lo[2], burnt_hi[2]; /* lateral bounds of what was marked */
    int nx, ny, nz;
    uint8_t *abl;
    uint64_t version;
    /* texture cache */
    struct grid tex;
    uint64_t tversion;
    bool tvalid;
};

static inline double sqr_(double x) { return x * x; }
static double urand(uint64_t *r) { return (sim_rand(r) >> 11) / 9007199254740992.0; }

static int static_embryo(struct specimen *s, uint64_t seed)
{
    int per = 600, spindle = 60;
    s->mts = calloc(2 * per + spindle, sizeof *s->mts);
    if (!s->mts)
        return -1;
    uint64_t r = seed ^ 0xe3b7;
    for (int c = 0; c < 2; c++)
        for (int i = 0; i < per; i++) {
            struct mt *m = &s->mts[s->nmt++];
            double z = 2 * (((sim_rand(&r) >> 11) + 0.5) / 9007199254740992.0) - 1;
            double ph = 2 * M_PI * urand(&r);
            double rr = sqrt(1 - z * z);
            double d[3] = {rr * cos(ph), rr * sin(ph), z};
            memcpy(m->c, s->centro[c], sizeof m->c);
            memcpy(m->d, d, sizeof m->d);
            m->len = draw_to_cortex(m->c, d) * (0.7 + 0.3 * urand(&r));
            m->cut = m->len;
            m->bright = 0.6 + 0.8 * urand(&r);
        }
    for (int i = 0; i < spindle; i++) { /* spindle microtubules, pole to pole */
        struct mt *m = &s->mts[s->nmt++];
        double off[3] = {0, 1.2 * sim_gauss(&r), 1.2 * sim_gauss(&r)};
        double a[3] = {s->centro[0][0], off[1] * 0.3, off[2] * 0.3},
               b[3] = {s->centro[1][0], off[1], off[2]};
        double L = 0;
        for (int k = 0; k < 3; k++)
            L += sqr_(b[k] - a[k]);
        L = sqrt(L);
        for (int k = 0; k < 3; k++)
            m->c[k] = a[k], m->d[k] = (b[k] - a[k]) / L;
        m->len = m->cut = L * (i % 2 ? 0.55 : 1.0);
        m->bright = 1.2;
    }
    return 0;
}

/* The ablation grid over the embryo's bounding box (a slide's: 80 x 80 x 8 um about the
 * origin, finer): what the laser has burnt. */
static int ablation_grid(struct specimen *s)
{
    static const double SLIDE_LO[3] = {-40, -40, -4}, SLIDE_R[3] = {40, 40, 4};
    int slide = s->kind == SPECIMEN_FLAT;
    double cell = s->cell = slide ? SLIDE_GRID : EMBRYO_GRID;
    for (int k = 0; k < 3; k++)
        s->lo[k] = slide ? SLIDE_LO[k] : EMB_C[k] - EMB_R[k] - 1;
    s->nx = (int)ceil((2 * (slide ? SLIDE_R[0] : EMB_R[0] + 1)) / cell);
    s->ny = (int)ceil((2 * (slide ? SLIDE_R[1] : EMB_R[1] + 1)) / cell);
    s->nz = (int)ceil((2 * (slide ? SLIDE_R[2] : EMB_R[2] + 1)) / cell);
    s->abl = calloc((size_t)s->nx * s->ny * s->nz / 8 + 1, 1);
    return s->abl ? 0 : -1;
}

struct specimen *specimen_new(int kind, double flat_rate, uint64_t seed,
                              const struct specimen_twin_opts *twin, fesla_twin_error *err)
{
    struct specimen *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    s->kind = kind;
    s->flat_rate = flat_rate;
    double cs[2][3] = {{-12, 0, 0}, {0, 0, 0}};
    memcpy(s->centro, cs, sizeof cs);
    int rc = 0;
    /* the still embryo and a slide (the flat field) bleach; the living one is not redrawn for
     * it (its texture would be rebuilt on every frame of a cut) */
    if (kind == SPECIMEN_EMBRYO || kind == SPECIMEN_FLAT)
        rc = ablation_grid(s);
    if (!rc && kind == SPECIMEN_EMBRYO)
        rc = static_embryo(s, seed);
    else if (!rc && kind == SPECIMEN_TWIN) {
        struct specimen_twin_opts d;
        if (!twin)
            specimen_twin_opts_default(&d), twin = &d;
        s->twin = twin_embryo_new(twin, seed, err);
        rc = s->twin ? 0 : -1;
    }
    if (rc) {
        specimen_free(s);
        return NULL;
    }
    return s;
}

void specimen_free(struct specimen *s)
{
    if (!s)
        return;
    twin_embryo_free(s->twin);
    free(s->mts), free(s->abl), free(s->tex.px);
    free(s);
}

static bool marked(const struct specimen *s, const double p[3])
{
    double cell = s->cell;
    int i = (int)((p[0] - s->lo[0]) / cell), j = (int)((p[1] - s->lo[1]) / cell),
        k = (int)((p[2] - s->lo[2]) / cell);
    if (i < 0 || j < 0 || k < 0 || i >= s->nx || j >= s->ny || k >= s->nz)
        return false;
    size_t b = ((size_t)k * s->ny + j) * s->nx + i;
    return s->abl[b >> 3] & (1u << (b & 7));
}

static void mark(struct specimen *s, const double (*q)[3], size_t n, double lateral, double axial)
{
    double cell = s->cell;
    double a = lateral / 2, c = axial / 2;
    for (size_t p = 0; p < n; p++) {
        int i0 = (int)floor((q[p][0] - a - s->lo[0]) / cell), i1 = (int)ceil((q[p][0] + a - s->lo[0]) / cell);
        int j0 = (int)floor((q[p][1] - a - s->lo[1]) / cell), j1 = (int)ceil((q[p][1] + a - s->lo[1]) / cell);
        int k0 = (int)floor((q[p][2] - c - s->lo[2]) / cell), k1 = (int)ceil((q[p][2] + c - s->lo[2]) / cell);
        for (int k = k0 < 0 ? 0 : k0; k <= k1 && k < s->nz; k++)
            for (int j = j0 < 0 ? 0 : j0; j <= j1 && j < s->ny; j++)
                for (int i = i0 < 0 ? 0 : i0; i <= i1 && i < s->nx; i++) {
                    double dx = s->lo[0] + (i + 0.5) * cell - q[p][0];
                    double dy = s->lo[1] + (j + 0.5) * cell - q[p][1];
                    double dz = s->lo[2] + (k + 0.5) * cell - q[p][2];
                    if ((dx * dx + dy * dy) / (a * a) + dz * dz / (c * c) > 1.3)
                        continue; /* cells a voxel touches, not only those it contains */
                    size_t b = ((size_t)k * s->ny + j) * s->nx + i;
                    s->abl[b >> 3] |= (uint8_t)(1u << (b & 7));
                    double x = s->lo[0] + i * cell, y = s->lo[1] + j * cell;
                    if (s->version == 0 && !(s->burnt_hi[0] > s->burnt_lo[0]))
                        s->burnt_lo[0] = s->burnt_hi[0] = x, s->burnt_lo[1] = s->burnt_hi[1] = y;
                    s->burnt_lo[0] = fmin(s->burnt_lo[0], x), s->burnt_hi[0] = fmax(s->burnt_hi[0], x + cell);
                    s->burnt_lo[1] = fmin(s->burnt_lo[1], y), s->burnt_hi[1] = fmax(s->burnt_hi[1], y + cell);
                }
    }
    s->version++;
}

/* The static embryo's microtubules: each is severed at the first ablated cell outward. */
static void sever_static(struct specimen *s)
{
    for (int m = 0; m < s->nmt; m++) {
        struct mt *t = &s->mts[m];
        for (double l = 0; l < t->cut; l += s->cell / 2) {
            double p[3] = {t->c[0] + l * t->d[0], t->c[1] + l * t->d[1], t->c[2] + l * t->d[2]};
            if (marked(s, p)) {
                t->cut = l;
                break;
            }
        }
    }
}

void specimen_ablate(struct specimen *s, const double (*q)[3], const double *t_s, size_t n,
                     double lateral, double axial)
{
    if (n == 0)
        return;
    if (s->abl)
        mark(s, q, n, lateral, axial);
    if (s->kind == SPECIMEN_EMBRYO)
        sever_static(s);
    else if (s->twin)
        twin_embryo_ablate(s->twin, q, t_s, n, lateral, axial);
}

void specimen_advance(struct specimen *s, double t_s)
{
    if (s->twin)
        twin_embryo_advance(s->twin, t_s);
}

void specimen_centrosomes(const struct specimen *s, double out[2][3])
{
    if (s->twin)
        twin_embryo_centrosomes(s->twin, out);
    else
        memcpy(out, s->centro, sizeof s->centro);
}

/* A burnt voxel's fluorophores are gone: the texture keeps BLEACH_LEFT of its light there (the
 * rest comes from out of focus), by the share of each pixel's sample points (3 x 3; a slide's
 * 6 x 6, on its finer grid) in burnt cells at the focal plane. The dark spot a test burn leaves is how the laser's focus is
 * found in the image (calibration.run's focus). */
#define BLEACH_LEFT 0.35
static void bleach(const struct specimen *s, struct grid *g)
{
    if (!s->abl || s->version == 0)
        return;
    int m = s->kind == SPECIMEN_FLAT ? 6 : 3; /* sample points per pixel side */
    /* only the pixels over what was burnt */
    int i0 = (int)fmax(0, floor((s->burnt_lo[0] - g->x0) / g->pix)), i1 = (int)fmin(g->w, ceil((s->burnt_hi[0] - g->x0) / g->pix));
    int j0 = (int)fmax(0, floor((s->burnt_lo[1] - g->y0) / g->pix)), j1 = (int)fmin(g->h, ceil((s->burnt_hi[1] - g->y0) / g->pix));
    for (int j = j0; j < j1; j++)
        for (int i = i0; i < i1; i++) {
            int burnt = 0;
            for (int b = 0; b < m * m; b++) {
                double p[3] = {g->x0 + (i + (b % m + 0.5) / m) * g->pix,
                               g->y0 + (j + (b / m + 0.5) / m) * g->pix, g->zf};
                burnt += marked(s, p);
            }
            if (burnt)
                g->px[(size_t)j * g->w + i] *= (float)(1 - (1 - BLEACH_LEFT) * burnt / (double)(m * m));
        }
}

/* Build the texture for the region [x0, x0 + w pix) x [y0, y0 + h pix) at focal plane zf:
 * the cytoplasm, and for the static embryo everything else too. */
static int build_texture(struct specimen *s, double x0, double y0, int w, int h, double pix,
                         double zf)
{
    float *px = realloc(s->tex.px, (size_t)w * h * sizeof *px);
    if (!px)
        return -1;
    s->tex = (struct grid){px, w, h, x0, y0, pix, zf};
    draw_cytoplasm(&s->tex);
    if (s->kind == SPECIMEN_EMBRYO) {
        for (int m = 0; m < s->nmt; m++) /* from outside the centrosome's core */
            draw_mt(&s->tex, s->mts[m].c, s->mts[m].d, 0.5, s->mts[m].cut, s->mts[m].bright, 25, 0);
        for (int c = 0; c < 2; c++)
            draw_spot(&s->tex, s->centro[c], RATE_CENTRO);
    }
    bleach(s, &s->tex);
    s->tversion = s->version;
    s->tvalid = true;
    return 0;
}

double specimen_max_rate(const struct specimen *s, double pix)
{
    if (s->kind == SPECIMEN_FLAT)
        return s->flat_rate * pix * pix;
    if (s->kind == SPECIMEN_DARK)
        return 0;
    double spot = s->kind == SPECIMEN_TWIN ? 2 * RATE_CENTRO : RATE_CENTRO; /* twin_embryo.c */
    return (spot + RATE_CYTO) * pix * pix + 6 * RATE_MT * pix;
}

int specimen_render(struct specimen *s, double x0, double y0, double pix, int w, int h, double zf,
                    float *out)
{
    if (s->kind == SPECIMEN_FLAT || s->kind == SPECIMEN_DARK) {
        float v = (float)(s->kind == SPECIMEN_FLAT ? s->flat_rate * pix * pix : 0);
        for (size_t i = 0; i < (size_t)w * h; i++)
            out[i] = v;
        struct grid g = {out, w, h, x0, y0, pix, zf};
        bleach(s, &g);
        return 0;
    }
    /* the part of the view the embryo can occupy, and whether the cached texture has it */
    double ex0 = EMB_C[0] - EMB_R[0] - 1, ex1 = EMB_C[0] + EMB_R[0] + 1;
    double ey0 = EMB_C[1] - EMB_R[1] - 1, ey1 = EMB_C[1] + EMB_R[1] + 1;
    double rx0 = fmax(x0 - pix, ex0), rx1 = fmin(x0 + (w + 1) * pix, ex1);
    double ry0 = fmax(y0 - pix, ey0), ry1 = fmin(y0 + (h + 1) * pix, ey1);
    if (rx1 <= rx0 || ry1 <= ry0) { /* nothing of the embryo in view */
        for (size_t i = 0; i < (size_t)w * h; i++)
            out[i] = (float)(RATE_OUT * pix * pix);
        return 0;
    }
    const struct grid *t = &s->tex;
    bool ok = s->tvalid && t->pix == pix && fabs(t->zf - zf) < 0.05 && s->tversion == s->version &&
              rx0 >= t->x0 && ry0 >= t->y0 && rx1 <= t->x0 + (t->w - 1) * pix &&
              ry1 <= t->y0 + (t->h - 1) * pix;
    if (!ok) {
        double margin = 4.0; /* stage motion within a few micrometres reuses the texture */
        double bx0 = floor(fmax(rx0 - margin, ex0) / pix) * pix, by0 = floor(fmax(ry0 - margin, ey0) / pix) * pix;
        double bx1 = fmin(rx1 + margin, ex1), by1 = fmin(ry1 + margin, ey1);
        int tw = (int)ceil((bx1 - bx0) / pix) + 2, th = (int)ceil((by1 - by0) / pix) + 2;
        if (build_texture(s, bx0, by0, tw, th, pix, zf))
            return -1;
    }
    draw_shift(&s->tex, x0, y0, w, h, out);
    if (s->twin) {
        struct grid g = {out, w, h, x0, y0, pix, zf};
        twin_embryo_draw(s->twin, &g);
    }
    return 0;
}
