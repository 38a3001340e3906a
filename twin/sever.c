/* sever.c — how a laser cut enters the model.
 *
 * A pulse ablates a voxel (an ellipsoid: semi-axis a across the optical axis, c along it). At
 * that moment every MT whose straight path from the centrosome crosses the voxel is severed;
 * its plus-end part is lost (severed MTs depolymerise). In the model's terms:
 *   - the front of each MT direction that crosses a voxel before its tip moves back to the first
 *     voxel it meets: the MTs shorter than that survive and keep growing at Vg, so the front
 *     regrows from the cut and reaches the cortex (and pulls again) only after (d - s) / Vg;
 *   - the FGs whose bound MT crosses a voxel lose it: P = 0 there (stochastic: they unbind).
 * A cell of the grid is represented by rays through its centre (several across its azimuthal
 * span when sectors are wider than 22.5 degrees); with k of m rays cut, P keeps (1 - k/m) and
 * the front moves back when most rays are cut.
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

/* First voxel along the ray within len, or -1. */
static double first_hit(const double C[3], const double e[3], double len, const double (*q)[3],
                        size_t n, double a, double c)
{
    double best = -1;
    for (size_t v = 0; v < n; v++) {
        if (!isfinite(q[v][0]) || !isfinite(q[v][1]) || !isfinite(q[v][2]))
            continue; /* not a place: cuts nothing */
        double s = ray_voxel(C, e, best >= 0 ? best : len, q[v], a, c);
        if (s >= 0 && (best < 0 || s < best))
            best = s;
    }
    return best;
}

static void direction(double u, double az, double e[3])
{
    double s = sqrt(fmax(1 - u * u, 0));
    e[0] = s * cos(az), e[1] = u, e[2] = s * sin(az);
}

static int rays_per_sector(int na) { return na >= 16 ? 1 : (16 + na - 1) / na; }

static double sever_fronts(struct fesla_twin *t, const double C[3], const double (*q)[3], size_t n,
                           double a, double c)
{
    int m = rays_per_sector(t->na), severed = 0;
    double s[16];
    for (int k = 0; k < t->na; k++)
        for (int j = 0; j < t->n; j++) {
            double *D = &t->D[(size_t)k * t->n + j];
            int hits = 0;
            for (int r = 0; r < m; r++) {
                double e[3];
                direction(t->u[j], 2 * M_PI * (k + (r + 0.5) / m) / t->na, e);
                double h = first_hit(C, e, *D, q, n, a, c);
                if (h >= 0)
                    s[hits++] = h;
            }
            if (2 * hits > m) { /* most of the cell: its front goes back to the median cut */
                for (int x = 1; x < hits; x++) /* insertion sort, hits <= 16 */
                    for (int y = x; y > 0 && s[y] < s[y - 1]; y--) {
                        double tmp = s[y];
                        s[y] = s[y - 1], s[y - 1] = tmp;
                    }
                *D = s[hits / 2];
                severed++;
            }
        }
    return (double)severed / ((double)t->n * t->na);
}

static void sever_bound_mf(struct fesla_twin *t, const double C[3], const double (*q)[3], size_t n,
                           double a, double c)
{
    int m = rays_per_sector(t->na);
    double W = t->p.W;
    for (int k = 0; k < t->na; k++)
        for (int i = 0; i < t->n; i++) {
            int hits = 0;
            for (int r = 0; r < m; r++) {
                double X[3];
                direction(t->u[i], 2 * M_PI * (k + (r + 0.5) / m) / t->na, X);
                double e[3] = {W * X[0] - C[0], W * X[1] - C[1], W * X[2] - C[2]};
                double d = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
                for (int x = 0; x < 3; x++)
                    e[x] /= d;
                hits += first_hit(C, e, d, q, n, a, c) >= 0;
            }
            t->P[(size_t)k * t->n + i] *= 1 - (double)hits / m;
        }
}

static void sever_bound_fgs(struct fesla_twin *t, const double C[3], const double (*q)[3],
                            size_t n, double a, double c)
{
    for (int f = 0; f < t->nfg; f++) {
        struct fg *g = &t->fgs[f];
        if (!g->bound)
            continue;
        double e[3] = {g->x - C[0], t->p.W * g->u - C[1], g->z - C[2]};
        double d = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        for (int x = 0; x < 3; x++)
            e[x] /= d;
        if (first_hit(C, e, d, q, n, a, c) >= 0)
            g->bound = false;
    }
}

double fesla_twin_sever(fesla_twin *t, const double (*q)[3], size_t n, double a, double c)
{
    if (!n || !(a > 0) || !(c > 0) || !isfinite(a) || !isfinite(c))
        return 0;
    double C[3] = {0, t->y, 0};
    if (t->c.stochastic)
        sever_bound_fgs(t, C, q, n, a, c);
    else
        sever_bound_mf(t, C, q, n, a, c);
    return sever_fronts(t, C, q, n, a, c);
}
