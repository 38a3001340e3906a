/* sever.c — how a laser cut enters the model.
 *
 * A pulse ablates a voxel (an ellipsoid: semi-axis a across the optical axis, c along it). At
 * that moment every MT whose straight path from the centrosome crosses the voxel is severed;
 * its plus-end part is lost (severed MTs depolymerise). In the model's terms:
 *   - the front of each MT direction that crosses a voxel before its tip moves back to the first
 *     voxel it meets: the MTs shorter than that survive and keep growing at Vg, so the front
 *     regrows from the cut and reaches the cortex (and pulls) again only after (d - s) / Vg;
 *   - the FGs whose bound MT crosses a voxel lose it: P = 0 there (stochastic: they unbind).
 * A cell of the grid is represented by rays through its centre (several across its azimuthal
 * span when sectors are wider than 22.5 degrees); with k of m rays cut, P keeps (1 - k/m) and
 * the front moves back when most rays are cut.
 *
 * Cost: a cut is thousands of pulses and a grid thousands of cells, so each pulse only meets
 * the rays inside the cone its voxel subtends from the centrosome (a few cells).
 */
#include "internal.h"

#include <math.h>
#include <stdlib.h>

/* Distance along the unit ray C + l e, 0 <= l <= len, at which it enters the voxel at q, or -1. */
static double ray_voxel(const double C[3], const double e[3], double len, const double q[3],
                        double a, double c)
{
    double w[3] = {q[0] - C[0], q[1] - C[1], q[2] - C[2]}, R = fmax(a, c);
    double tc = w[0] * e[0] + w[1] * e[1] + w[2] * e[2];
    if (tc < -R || tc > len + R)
        return -1;
    double ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
    if (ww - tc * tc > R * R)
        return -1;
    /* exact: scale z by a/c, which turns the voxel into a sphere of radius a */
    double sz = a / c;
    double E[3] = {e[0], e[1], e[2] * sz}, Q[3] = {w[0], w[1], w[2] * sz};
    double A = E[0] * E[0] + E[1] * E[1] + E[2] * E[2];
    double Bh = E[0] * Q[0] + E[1] * Q[1] + E[2] * Q[2];
    double C0 = Q[0] * Q[0] + Q[1] * Q[1] + Q[2] * Q[2] - a * a;
    double disc = Bh * Bh - A * C0;
    if (disc < 0)
        return -1;
    double r = sqrt(disc), l1 = (Bh - r) / A, l2 = (Bh + r) / A;
    if (l2 < 0 || l1 > len)
        return -1;
    return l1 > 0 ? l1 : 0;
}

static void direction(double u, double az, double e[3])
{
    double s = sqrt(fmax(1 - u * u, 0));
    e[0] = s * cos(az), e[1] = u, e[2] = s * sin(az);
}

static int rays_per_sector(int na) { return na >= 16 ? 1 : (16 + na - 1) / na; }

/* The cone a voxel subtends from the centrosome: a range of u' and of sectors. */
struct cone {
    double ulo, uhi;
    int k0, nk; /* sectors k0 .. k0 + nk - 1 (mod na) */
};

static struct cone voxel_cone(const struct fesla_twin *t, const double C[3], const double q[3],
                              double R)
{
    struct cone o = {-1, 1, 0, t->na};
    double w[3] = {q[0] - C[0], q[1] - C[1], q[2] - C[2]};
    double dist = sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    if (dist <= R * 1.0001)
        return o; /* the voxel holds the centrosome: every direction */
    double al = asin(R / dist) * 1.05 + 1e-9, th = acos(fmax(-1, fmin(1, w[1] / dist)));
    double margin = M_PI / t->n; /* half a band in angle, at most, near the poles */
    o.uhi = th - al - margin <= 0 ? 1 : cos(th - al - margin);
    o.ulo = th + al + margin >= M_PI ? -1 : cos(th + al + margin);
    if (th - al <= 0 || th + al >= M_PI || t->na == 1)
        return o;
    double daz = asin(fmin(1, sin(al) / sin(th))), az = atan2(w[2], w[0]);
    double width = 2 * M_PI / t->na;
    o.k0 = (int)floor((az - daz) / width) - 1;
    o.nk = (int)ceil(2 * daz / width) + 3;
    if (o.nk >= t->na)
        o.k0 = 0, o.nk = t->na;
    return o;
}

/* Bands j whose direction u[j] lies in [ulo, uhi] (u decreasing with j). */
static void band_range(const double *u, int n, double ulo, double uhi, int *j0, int *j1)
{
    int a = 0, b = n;
    while (a < b) { /* first j with u[j] <= uhi */
        int m = (a + b) / 2;
        if (u[m] > uhi)
            a = m + 1;
        else
            b = m;
    }
    *j0 = a;
    for (b = a; b < n && u[b] >= ulo; b++)
        ;
    *j1 = b;
}

/* hits[(cell * m) + r]: first distance along ray r of the cell that meets a voxel, -1 if none.
 * Rays of cell (k, j): direction (ud[j], sector k's r-th azimuth), length len[cell]. */
static void trace(const struct fesla_twin *t, const double C[3], const double *ud,
                  const double *len, const double (*q)[3], size_t n, double a, double c,
                  double *hits)
{
    int m = rays_per_sector(t->na);
    double R = fmax(a, c);
    for (size_t v = 0; v < n; v++) {
        if (!isfinite(q[v][0]) || !isfinite(q[v][1]) || !isfinite(q[v][2]))
            continue; /* not a place: cuts nothing */
        struct cone o = voxel_cone(t, C, q[v], R);
        int j0, j1;
        band_range(ud, t->n, o.ulo, o.uhi, &j0, &j1);
        for (int kk = 0; kk < o.nk; kk++) {
            int k = ((o.k0 + kk) % t->na + t->na) % t->na;
            for (int j = j0; j < j1; j++) {
                size_t cell = (size_t)k * t->n + j;
                for (int r = 0; r < m; r++) {
                    double e[3], *h = &hits[cell * m + r];
                    direction(ud[j], 2 * M_PI * (k + (r + 0.5) / m) / t->na, e);
                    double s = ray_voxel(C, e, *h >= 0 ? *h : len[cell], q[v], a, c);
                    if (s >= 0 && (*h < 0 || s < *h))
                        *h = s;
                }
            }
        }
    }
}

static int by_value(const void *x, const void *y)
{
    double a = *(const double *)x, b = *(const double *)y;
    return a < b ? -1 : a > b;
}

double fesla_twin_sever(fesla_twin *t, const double (*q)[3], size_t n, double a, double c)
{
    if (!n || !(a > 0) || !(c > 0) || !isfinite(a) || !isfinite(c))
        return 0;
    int m = rays_per_sector(t->na);
    size_t cells = (size_t)t->n * t->na;
    double C[3] = {0, t->y, 0}, W = t->p.W;
    double *hits = malloc(cells * m * sizeof *hits), *len = malloc(cells * sizeof *len);
    double *ud = malloc(t->n * sizeof *ud);
    if (!hits || !len || !ud) {
        free(hits), free(len), free(ud);
        return -1;
    }
    /* the bound MTs: from the centrosome to each cortex cell (stochastic: to each FG) */
    if (t->c.stochastic) {
        for (int f = 0; f < t->nfg; f++) {
            struct fg *g = &t->fgs[f];
            if (!g->bound)
                continue;
            double e[3] = {g->x - C[0], W * g->u - C[1], g->z - C[2]};
            double d = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
            for (size_t v = 0; v < n && g->bound; v++) {
                double e1[3] = {e[0] / d, e[1] / d, e[2] / d};
                if (isfinite(q[v][0] + q[v][1] + q[v][2]) && ray_voxel(C, e1, d, q[v], a, c) >= 0)
                    g->bound = false;
            }
        }
    } else {
        for (int i = 0; i < t->n; i++) {
            double d = sqrt(fmax(W * W - 2 * W * t->y * t->u[i] + t->y * t->y, 1e-300));
            ud[i] = (W * t->u[i] - t->y) / d;
            for (int k = 0; k < t->na; k++)
                len[(size_t)k * t->n + i] = d;
        }
        for (size_t x = 0; x < cells * m; x++)
            hits[x] = -1;
        /* a cortex cell's rays point at its sub-azimuths from the centrosome: same azimuths */
        trace(t, C, ud, len, q, n, a, c, hits);
        for (size_t cell = 0; cell < cells; cell++) {
            int k = 0;
            for (int r = 0; r < m; r++)
                k += hits[cell * m + r] >= 0;
            t->P[cell] *= 1 - (double)k / m;
        }
    }
    /* the fronts, along the grid's own directions */
    for (size_t x = 0; x < cells * m; x++)
        hits[x] = -1;
    trace(t, C, t->u, t->D, q, n, a, c, hits);
    int severed = 0;
    for (size_t cell = 0; cell < cells; cell++) {
        double s[16];
        int k = 0;
        for (int r = 0; r < m; r++)
            if (hits[cell * m + r] >= 0)
                s[k++] = hits[cell * m + r];
        if (2 * k > m) { /* most of the cell: its front goes back to the median cut */
            qsort(s, k, sizeof *s, by_value);
            t->D[cell] = s[k / 2];
            severed++;
        }
    }
    free(hits), free(len), free(ud);
    return (double)severed / cells;
}
