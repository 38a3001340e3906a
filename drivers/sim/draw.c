/* draw.c — what the simulated embryos look like (GFP::tubulin through a spinning disk).
 *
 * A dim cytoplasm in the embryo's section, microtubules as lines and centrosomes as bright 3-D
 * spots, seen through a focal depth of about a micrometre (a Gaussian of sigma SIGMA_Z in z).
 * Only what is in focus costs: a microtubule is walked only over its stretch within three
 * focal sigmas of the plane, with the focus weight (and any fading) as geometric recurrences,
 * so there is no exp() per sample. Everything is photon rates per pixel; the camera adds
 * the noise. No state: the callers own the grids. Camera thread only.
 */
#include "draw.h"

#include <math.h>

const double EMB_C[3] = {-10, 0, 0}, EMB_R[3] = {25, 15, 15};

static inline double sqr_(double x) { return x * x; }

double draw_to_cortex(const double c[3], const double d[3])
{
    double A = 0, B = 0, C = -1;
    for (int k = 0; k < 3; k++) {
        double q = c[k] - EMB_C[k];
        A += sqr_(d[k] / EMB_R[k]);
        B += 2 * q * d[k] / sqr_(EMB_R[k]);
        C += sqr_(q / EMB_R[k]);
    }
    return (-B + sqrt(fmax(B * B - 4 * A * C, 0))) / (2 * A);
}

void draw_cytoplasm(const struct grid *g)
{
    /* per row, the section's half-width in x: constant inside and out, a soft edge between */
    double pix = g->pix;
    float in = (float)(RATE_CYTO * pix * pix), outside = (float)(RATE_OUT * pix * pix);
    double qz = sqr_((g->zf - EMB_C[2]) / EMB_R[2]);
    for (int j = 0; j < g->h; j++) {
        float *row = g->px + (size_t)j * g->w;
        double y = g->y0 + (j + 0.5) * pix, rem = 1 - qz - sqr_((y - EMB_C[1]) / EMB_R[1]);
        double half = rem > 0 ? EMB_R[0] * sqrt(rem) : -1;
        for (int i = 0; i < g->w; i++) {
            double x = g->x0 + (i + 0.5) * pix, dx = fabs(x - EMB_C[0]) - half;
            if (dx < -0.6)
                row[i] = in;
            else if (dx > 0.6)
                row[i] = outside;
            else { /* the exact soft edge near the outline */
                double s = sqr_((x - EMB_C[0]) / EMB_R[0]) + sqr_((y - EMB_C[1]) / EMB_R[1]) + qz;
                double r = sqrt(s) - 1;
                row[i] = outside + (in - outside) / (float)(1 + exp(r * 50));
            }
        }
    }
}

static void splat(const struct grid *g, double fx, double fy, double v)
{
    int x = (int)floor(fx), y = (int)floor(fy);
    if (x < 0 || y < 0 || x + 1 >= g->w || y + 1 >= g->h)
        return;
    double ax = fx - x, ay = fy - y;
    float *t = g->px + (size_t)y * g->w + x;
    t[0] += (float)(v * (1 - ax) * (1 - ay));
    t[1] += (float)(v * ax * (1 - ay));
    t[g->w] += (float)(v * (1 - ax) * ay);
    t[g->w + 1] += (float)(v * ax * ay);
}

void draw_mt(const struct grid *g, const double c[3], const double d[3], double a, double b,
             double bright, double fade, double rise)
{
    double a0 = a; /* where it starts, for the rise */
    double zcut = 3 * SIGMA_Z, step = g->pix, zf = g->zf;
    /* only the stretch within the focal depth */
    if (fabs(d[2]) > 1e-9) {
        double s1 = (zf - zcut - c[2]) / d[2], s2 = (zf + zcut - c[2]) / d[2];
        if (s1 > s2) {
            double q = s1;
            s1 = s2, s2 = q;
        }
        a = fmax(a, s1), b = fmin(b, s2);
    } else if (fabs(c[2] - zf) > zcut) {
        return;
    }
    if (b <= a)
        return;
    /* weight = focus Gaussian in z times the fading; z is linear along the microtubule, so
     * both are geometric recurrences */
    double u = (c[2] + a * d[2] - zf) / SIGMA_Z, du = step * d[2] / SIGMA_Z;
    double w = exp(-0.5 * u * u), r = exp(-u * du - 0.5 * du * du), q = exp(-du * du);
    double dec = isfinite(fade) ? exp(-a / fade) : 1, ddec = isfinite(fade) ? exp(-step / fade) : 1;
    double amp = RATE_MT * bright * step;
    double px = (c[0] + a * d[0] - g->x0) / g->pix - 0.5, py = (c[1] + a * d[1] - g->y0) / g->pix - 0.5;
    double dpx = d[0] * step / g->pix, dpy = d[1] * step / g->pix;
    for (double l = a; l < b; l += step) {
        double up = rise > 0 && l - a0 < rise ? (l - a0) / rise : 1;
        splat(g, px, py, amp * w * dec * up);
        px += dpx, py += dpy;
        w *= r, r *= q, dec *= ddec;
    }
}

void draw_spot(const struct grid *g, const double c[3], double rate)
{
    double pix = g->pix, wz = exp(-0.5 * sqr_((c[2] - g->zf) / (2 * SIGMA_Z)));
    int r = (int)ceil(3 * CENTRO_SIGMA / pix);
    double cx = (c[0] - g->x0) / pix - 0.5, cy = (c[1] - g->y0) / pix - 0.5;
    for (int j = (int)floor(cy) - r; j <= (int)ceil(cy) + r; j++)
        for (int i = (int)floor(cx) - r; i <= (int)ceil(cx) + r; i++)
            if (i >= 0 && j >= 0 && i < g->w && j < g->h) {
                double d2 = (sqr_(i - cx) + sqr_(j - cy)) * pix * pix;
                g->px[(size_t)j * g->w + i] +=
                    (float)(rate * pix * pix * wz * exp(-d2 / (2 * sqr_(CENTRO_SIGMA))));
            }
}

void draw_shift(const struct grid *tex, double x0, double y0, int w, int h, float *out)
{
    double pix = tex->pix;
    double fx = (x0 - tex->x0) / pix, fy = (y0 - tex->y0) / pix;
    int ix = (int)floor(fx), iy = (int)floor(fy);
    float ax = (float)(fx - ix), ay = (float)(fy - iy);
    float w00 = (1 - ax) * (1 - ay), w01 = ax * (1 - ay), w10 = (1 - ax) * ay, w11 = ax * ay;
    float bg = (float)(RATE_OUT * pix * pix);
    for (int j = 0; j < h; j++) {
        int ty = iy + j;
        float *o = out + (size_t)j * w;
        if (ty < 0 || ty + 1 >= tex->h) {
            for (int i = 0; i < w; i++)
                o[i] = bg;
            continue;
        }
        const float *r0 = tex->px + (size_t)ty * tex->w, *r1 = r0 + tex->w;
        int i = 0;
        for (; i < w && ix + i < 0; i++)
            o[i] = bg;
        int iend = w;
        if (ix + iend + 1 > tex->w)
            iend = tex->w - 1 - ix;
        for (; i < iend; i++) {
            int t = ix + i;
            o[i] = w00 * r0[t] + w01 * r0[t + 1] + w10 * r1[t] + w11 * r1[t + 1];
        }
        for (; i < w; i++)
            o[i] = bg;
    }
}
