/* specimen.c — a synthetic one-cell embryo for the simulated camera.
 *
 * Specimen frame as in the paper and the shared patterns: origin at the posterior centrosome,
 * x anterior -> posterior, z the optical axis. The embryo is an ellipsoid (50 x 30 x 30 um)
 * centred at x = -10; the spindle runs from the anterior centrosome at x = -12 to the posterior
 * one at the origin; each centrosome nucleates 600 astral microtubules in random 3-D
 * directions that reach out toward the cortex. Fluorescence (GFP::tubulin): a dim cytoplasm, bright
 * centrosomes, microtubules as lines, seen through a focal depth of about a micrometre.
 *
 * Ablation: every delivered pulse marks its voxel (0.5 x 1.5 um ellipsoid) in a 3-D grid; a
 * microtubule that passes through a marked voxel is severed there and its plus-end part goes
 * dark (severed plus ends depolymerise), so a cut is visible around the centrosome.
 *
 * Rendering is only what is seen: a texture of photon rates for the current focal plane is
 * built for the region the ROI shows (plus a margin for stage motion) by walking only the
 * stretch of each microtubule within three focal-depth sigmas of that plane, then cached by
 * focus and ablation version; frames resample it with one bilinear shift.
 */
#include "specimen.h"

#include "world.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define GRID 0.2 /* ablation grid cell, um */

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
    /* ablation grid over the embryo's bounding box */
    double lo[3];
    int nx, ny, nz;
    uint8_t *abl;
    uint64_t version;
    /* texture cache */
    float *tex;
    int tw, th;
    double tx0, ty0, tpix, tz;
    uint64_t tversion;
    bool tvalid;
};

static const double EMB_C[3] = {-10, 0, 0}, EMB_R[3] = {25, 15, 15};
/* photons per second: per um^2 for areas, per um for microtubules */
static const double RATE_OUT = 1100, RATE_CYTO = 3000, RATE_MT = 9000, RATE_CENTRO = 280000;
static const double SIGMA_Z = 0.45, CENTRO_SIGMA = 0.5;

static inline double sqr_(double x) { return x * x; }

static double inside_embryo(const double p[3])
{
    double s = 0;
    for (int k = 0; k < 3; k++)
        s += sqr_((p[k] - EMB_C[k]) / EMB_R[k]);
    return s;
}

/* Distance along d from c to the ellipsoid surface (c inside). */
static double to_cortex(const double c[3], const double d[3])
{
    double A = 0, B = 0, C = -1;
    for (int k = 0; k < 3; k++) {
        double q = c[k] - EMB_C[k];
        A += sqr_(d[k] / EMB_R[k]);
        B += 2 * q * d[k] / sqr_(EMB_R[k]);
        C += sqr_(q / EMB_R[k]);
    }
    return (-B + sqrt(B * B - 4 * A * C)) / (2 * A);
}

struct specimen *specimen_new(int kind, double flat_rate, uint64_t seed)
{
    struct specimen *s = calloc(1, sizeof *s);
    if (!s)
        return NULL;
    s->kind = kind;
    s->flat_rate = flat_rate;
    double cs[2][3] = {{-12, 0, 0}, {0, 0, 0}};
    memcpy(s->centro, cs, sizeof cs);
    if (kind == SPECIMEN_EMBRYO) {
        int per = 600, spindle = 60;
        s->mts = calloc(2 * per + spindle, sizeof *s->mts);
        if (!s->mts) {
            free(s);
            return NULL;
        }
        uint64_t r = seed ^ 0xe3b7;
        for (int c = 0; c < 2; c++)
            for (int i = 0; i < per; i++) {
                struct mt *m = &s->mts[s->nmt++];
                double z = 2 * (((sim_rand(&r) >> 11) + 0.5) / 9007199254740992.0) - 1;
                double ph = 2 * M_PI * ((sim_rand(&r) >> 11) / 9007199254740992.0);
                double rr = sqrt(1 - z * z);
                double d[3] = {rr * cos(ph), rr * sin(ph), z};
                memcpy(m->c, cs[c], sizeof m->c);
                memcpy(m->d, d, sizeof m->d);
                m->len = to_cortex(m->c, d) * (0.7 + 0.3 * ((sim_rand(&r) >> 11) / 9007199254740992.0));
                m->cut = m->len;
                m->bright = 0.6 + 0.8 * ((sim_rand(&r) >> 11) / 9007199254740992.0);
            }
        for (int i = 0; i < spindle; i++) { /* spindle microtubules, pole to pole */
            struct mt *m = &s->mts[s->nmt++];
            double off[3] = {0, 1.2 * sim_gauss(&r), 1.2 * sim_gauss(&r)};
            double a[3] = {cs[0][0], off[1] * 0.3, off[2] * 0.3}, b[3] = {cs[1][0], off[1], off[2]};
            double L = 0;
            for (int k = 0; k < 3; k++)
                L += sqr_(b[k] - a[k]);
            L = sqrt(L);
            for (int k = 0; k < 3; k++)
                m->c[k] = a[k], m->d[k] = (b[k] - a[k]) / L;
            m->len = m->cut = L * (i % 2 ? 0.55 : 1.0);
            m->bright = 1.2;
        }
    }
    for (int k = 0; k < 3; k++)
        s->lo[k] = EMB_C[k] - EMB_R[k] - 1;
    s->nx = (int)ceil((2 * EMB_R[0] + 2) / GRID);
    s->ny = (int)ceil((2 * EMB_R[1] + 2) / GRID);
    s->nz = (int)ceil((2 * EMB_R[2] + 2) / GRID);
    s->abl = calloc((size_t)s->nx * s->ny * s->nz / 8 + 1, 1);
    if (!s->abl) {
        free(s->mts);
        free(s);
        return NULL;
    }
    return s;
}

void specimen_free(struct specimen *s)
{
    if (!s)
        return;
    free(s->mts), free(s->abl), free(s->tex);
    free(s);
}

static bool marked(const struct specimen *s, const double p[3])
{
    int i = (int)((p[0] - s->lo[0]) / GRID), j = (int)((p[1] - s->lo[1]) / GRID),
        k = (int)((p[2] - s->lo[2]) / GRID);
    if (i < 0 || j < 0 || k < 0 || i >= s->nx || j >= s->ny || k >= s->nz)
        return false;
    size_t b = ((size_t)k * s->ny + j) * s->nx + i;
    return s->abl[b >> 3] & (1u << (b & 7));
}

void specimen_ablate(struct specimen *s, const double (*q)[3], size_t n, double lateral,
                     double axial)
{
    if (n == 0)
        return;
    double a = lateral / 2, c = axial / 2;
    for (size_t p = 0; p < n; p++) {
        int i0 = (int)floor((q[p][0] - a - s->lo[0]) / GRID), i1 = (int)ceil((q[p][0] + a - s->lo[0]) / GRID);
        int j0 = (int)floor((q[p][1] - a - s->lo[1]) / GRID), j1 = (int)ceil((q[p][1] + a - s->lo[1]) / GRID);
        int k0 = (int)floor((q[p][2] - c - s->lo[2]) / GRID), k1 = (int)ceil((q[p][2] + c - s->lo[2]) / GRID);
        for (int k = k0 < 0 ? 0 : k0; k <= k1 && k < s->nz; k++)
            for (int j = j0 < 0 ? 0 : j0; j <= j1 && j < s->ny; j++)
                for (int i = i0 < 0 ? 0 : i0; i <= i1 && i < s->nx; i++) {
                    double dx = s->lo[0] + (i + 0.5) * GRID - q[p][0];
                    double dy = s->lo[1] + (j + 0.5) * GRID - q[p][1];
                    double dz = s->lo[2] + (k + 0.5) * GRID - q[p][2];
                    if ((dx * dx + dy * dy) / (a * a) + dz * dz / (c * c) > 1.3)
                        continue; /* cells a voxel touches, not only those it contains */
                    size_t b = ((size_t)k * s->ny + j) * s->nx + i;
                    s->abl[b >> 3] |= (uint8_t)(1u << (b & 7));
                }
    }
    /* sever: walk each microtubule outward to the first ablated cell */
    for (int m = 0; m < s->nmt; m++) {
        struct mt *t = &s->mts[m];
        for (double l = 0; l < t->cut; l += GRID / 2) {
            double p[3] = {t->c[0] + l * t->d[0], t->c[1] + l * t->d[1], t->c[2] + l * t->d[2]};
            if (marked(s, p)) {
                t->cut = l;
                break;
            }
        }
    }
    s->version++;
}

static void splat(float *tex, int w, int h, double fx, double fy, double v)
{
    int x = (int)floor(fx), y = (int)floor(fy);
    if (x < 0 || y < 0 || x + 1 >= w || y + 1 >= h)
        return;
    double ax = fx - x, ay = fy - y;
    float *t = tex + (size_t)y * w + x;
    t[0] += (float)(v * (1 - ax) * (1 - ay));
    t[1] += (float)(v * ax * (1 - ay));
    t[w] += (float)(v * (1 - ax) * ay);
    t[w + 1] += (float)(v * ax * ay);
}

/* Build the texture for the region [x0, x0 + w pix) x [y0, y0 + h pix) at focal plane zf. */
static int build_texture(struct specimen *s, double x0, double y0, int w, int h, double pix,
                         double zf)
{
    float *tex = realloc(s->tex, (size_t)w * h * sizeof *tex);
    if (!tex)
        return -1;
    s->tex = tex;
    s->tw = w, s->th = h, s->tx0 = x0, s->ty0 = y0, s->tpix = pix, s->tz = zf;
    /* cytoplasm inside the embryo's section, a soft 0.5 um edge */
    /* per row, the section's half-width in x: constant inside and out, a soft edge between */
    float in = (float)(RATE_CYTO * pix * pix), outside = (float)(RATE_OUT * pix * pix);
    double qz = sqr_((zf - EMB_C[2]) / EMB_R[2]);
    for (int j = 0; j < h; j++) {
        float *row = tex + (size_t)j * w;
        double y = y0 + (j + 0.5) * pix, rem = 1 - qz - sqr_((y - EMB_C[1]) / EMB_R[1]);
        double half = rem > 0 ? EMB_R[0] * sqrt(rem) : -1;
        for (int i = 0; i < w; i++) {
            double x = x0 + (i + 0.5) * pix, dx = fabs(x - EMB_C[0]) - half;
            if (dx < -0.6)
                row[i] = in;
            else if (dx > 0.6)
                row[i] = outside;
            else { /* the exact soft edge near the outline */
                double p[3] = {x, y, zf}, r = sqrt(inside_embryo(p)) - 1;
                row[i] = outside + (in - outside) / (float)(1 + exp(r * 50));
            }
        }
    }
    double zcut = 3 * SIGMA_Z, step = pix;
    for (int m = 0; m < s->nmt; m++) {
        const struct mt *t = &s->mts[m];
        /* only the stretch within the focal depth, starting outside the centrosome's core */
        double a = 0.5, b = t->cut;
        if (fabs(t->d[2]) > 1e-9) {
            double s1 = (zf - zcut - t->c[2]) / t->d[2], s2 = (zf + zcut - t->c[2]) / t->d[2];
            if (s1 > s2) {
                double q = s1;
                s1 = s2, s2 = q;
            }
            a = fmax(a, s1), b = fmin(b, s2);
        } else if (fabs(t->c[2] - zf) > zcut) {
            continue;
        }
        if (b <= a)
            continue;
        /* weight = focus Gaussian in z times a decay with length; z is linear along the
         * microtubule, so both are geometric recurrences: no exp() per sample */
        double u = (t->c[2] + a * t->d[2] - zf) / SIGMA_Z, du = step * t->d[2] / SIGMA_Z;
        double g = exp(-0.5 * u * u), r = exp(-u * du - 0.5 * du * du), q = exp(-du * du);
        double dec = exp(-a / 25), ddec = exp(-step / 25);
        double amp = RATE_MT * t->bright * step;
        double px = (t->c[0] + a * t->d[0] - x0) / pix - 0.5, py = (t->c[1] + a * t->d[1] - y0) / pix - 0.5;
        double dpx = t->d[0] * step / pix, dpy = t->d[1] * step / pix;
        for (double l = a; l < b; l += step) {
            splat(tex, w, h, px, py, amp * g * dec);
            px += dpx, py += dpy;
            g *= r, r *= q, dec *= ddec;
        }
    }
    for (int c = 0; c < 2; c++) { /* centrosomes: bright 3-D spots */
        double wz = exp(-0.5 * sqr_((s->centro[c][2] - zf) / (2 * SIGMA_Z)));
        int r = (int)ceil(3 * CENTRO_SIGMA / pix);
        double cx = (s->centro[c][0] - x0) / pix - 0.5, cy = (s->centro[c][1] - y0) / pix - 0.5;
        for (int j = (int)cy - r; j <= (int)cy + r; j++)
            for (int i = (int)cx - r; i <= (int)cx + r; i++)
                if (i >= 0 && j >= 0 && i < w && j < h) {
                    double d2 = (sqr_(i - cx) + sqr_(j - cy)) * pix * pix;
                    tex[(size_t)j * w + i] +=
                        (float)(RATE_CENTRO * pix * pix * wz * exp(-d2 / (2 * sqr_(CENTRO_SIGMA))));
                }
    }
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
    return (RATE_CENTRO + RATE_CYTO) * pix * pix + 6 * RATE_MT * pix;
}

int specimen_render(struct specimen *s, double x0, double y0, double pix, int w, int h, double zf,
                    float *out)
{
    if (s->kind != SPECIMEN_EMBRYO) {
        float v = (float)(s->kind == SPECIMEN_FLAT ? s->flat_rate * pix * pix : 0);
        for (size_t i = 0; i < (size_t)w * h; i++)
            out[i] = v;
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
    bool ok = s->tvalid && s->tpix == pix && fabs(s->tz - zf) < 0.05 && s->tversion == s->version &&
              rx0 >= s->tx0 && ry0 >= s->ty0 && rx1 <= s->tx0 + (s->tw - 1) * pix &&
              ry1 <= s->ty0 + (s->th - 1) * pix;
    if (!ok) {
        double margin = 4.0; /* stage motion within a few micrometres reuses the texture */
        double bx0 = floor(fmax(rx0 - margin, ex0) / pix) * pix, by0 = floor(fmax(ry0 - margin, ey0) / pix) * pix;
        double bx1 = fmin(rx1 + margin, ex1), by1 = fmin(ry1 + margin, ey1);
        int tw = (int)ceil((bx1 - bx0) / pix) + 2, th = (int)ceil((by1 - by0) / pix) + 2;
        if (build_texture(s, bx0, by0, tw, th, pix, zf))
            return -1;
    }
    /* one bilinear shift for the whole view */
    double fx = (x0 - s->tx0) / pix, fy = (y0 - s->ty0) / pix;
    int ix = (int)floor(fx), iy = (int)floor(fy);
    float ax = (float)(fx - ix), ay = (float)(fy - iy);
    float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
    float bg = (float)(RATE_OUT * pix * pix);
    for (int j = 0; j < h; j++) {
        int ty = iy + j;
        float *o = out + (size_t)j * w;
        if (ty < 0 || ty + 1 >= s->th) {
            for (int i = 0; i < w; i++)
                o[i] = bg;
            continue;
        }
        const float *r0 = s->tex + (size_t)ty * s->tw, *r1 = r0 + s->tw;
        int i = 0;
        for (; i < w && ix + i < 0; i++)
            o[i] = bg;
        int iend = w;
        if (ix + iend + 1 > s->tw)
            iend = s->tw - 1 - ix;
        for (; i < iend; i++) {
            int t = ix + i;
            o[i] = w00 * r0[t] + w01 * r0[t + 1] + w10 * r1[t] + w11 * r1[t + 1];
        }
        for (; i < w; i++)
            o[i] = bg;
    }
    return 0;
}
