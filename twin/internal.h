/* internal.h — what the files of twin/ share: the state of one simulation and its geometry.
 *
 * Grids. The cortex is cut into n_polar bands of equal area (uniform in u = cos phi, phi the
 * polar angle from +y about the cell centre) times n_azimuth sectors; cell (k, i) holds the
 * bound probability P of its FGs (mean-field). The MT front lives in the centrosome's frame on
 * the same (u', azimuth) grid: D[k][j] is how far the leading plus ends reach in direction
 * (u'_j, az_k). Motion along y keeps azimuths, so sector k of the cortex only ever meets the
 * MTs of sector k: each sector is a 1-D problem in the polar angle, coupled to the others
 * through the centrosome alone.
 */
#ifndef FESLA_TWIN_INTERNAL_H
#define FESLA_TWIN_INTERNAL_H

#include "fesla-twin.h"

#include <stdbool.h>

/* Geometry of one polar band of the cortex seen from a centrosome at y (per band, shared by
 * every sector). */
struct band_geom {
    double d;      /* centrosome -> cortex point */
    double xi_y;   /* y component of the unit vector toward it */
    double vn0;    /* plus-end speed toward the cortex for a centrosome at rest */
    double g;      /* chi(d) psi(d): MTs per unit length aimed at one FG */
    int j0;        /* the front cells either side of its direction u' */
    double w;      /* interpolation weight of j0 + 1 */
};

struct fg { /* one discrete force generator (stochastic version) */
    double u, az, x, z; /* cos(polar angle), azimuth; x = W sin cos, z = W sin sin */
    int k;              /* its sector */
    bool bound;
};

struct fesla_twin {
    fesla_twin_params p;
    fesla_twin_config c;
    int n, na;          /* n_polar, n_azimuth */
    double t, y, v;     /* time, position, velocity */
    double f_ext;
    double *u;          /* band centres, u[i] = 1 - (2 i + 1) / n */
    double *P;          /* [na][n] mean-field bound probability */
    double *D;          /* [na][n] front distance */
    double *dcx;        /* [n] cortex distance along u'_j (scratch) */
    double *P1, *k1;    /* scratch for the integrator */
    struct band_geom *bg;
    struct fg *fgs;     /* stochastic: M of them */
    int nfg;
    double *fg_c;       /* stochastic: contact fraction per FG (scratch) */
    uint64_t rng;
};

/* model.c */
void twin_geometry(const struct fesla_twin *t, double y, struct band_geom *bg);
double twin_cortex_along(double W, double y, double u1);
double twin_chi(double d, double r);
/* contact of sector k's cortex band i with the front, interpolated; flags from D at time offset */
double twin_contact(const struct fesla_twin *t, int k, const struct band_geom *b, const double *flag);

/* params.c */
int twin_fail(fesla_twin_error *e, const char *field, const char *problem, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* the random numbers of the stochastic version (splitmix64) */
static inline uint64_t twin_rand(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}
static inline double twin_uniform(uint64_t *s)
{
    return ((twin_rand(s) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
}

#endif
