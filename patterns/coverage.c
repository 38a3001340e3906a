/* coverage.c — what share of the intended surface ended up inside a delivered voxel.
 *
 * The surface (minus keep-outs) is sampled on a regular grid in its own parameters, with
 * equal-area rings on spheres. Points are bucketed in a dense 3-D grid of cells the size of the
 * voxel's lateral radius, so marking one pulse touches only the handful of cells its ellipsoid
 * can reach. The sampling step grows for very large surfaces to keep memory bounded.
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

struct coverage {
    int64_t npts;
    float *xyz;
    uint8_t *hit;
    double a2, c2; /* voxel semi-axes squared (lateral, axial) */
    double lo[3], cs;
    int nx, ny, nz;
    int64_t *start; /* cell -> first point index (counting sort), size ncell+1 */
    int64_t *idx;
    int reach_xy, reach_z;
};

struct sink {
    struct coverage *c;
    const fesla_pattern *pat;
    int64_t n, cap;
    bool oom;
};

static void add_point(struct sink *s, const double x[3])
{
    for (int i = 0; i < s->pat->nparts; i++)
        if (part_in_keep_out(&s->pat->parts[i], x, 0))
            return;
    if (s->n == s->cap) {
        int64_t cap = s->cap ? s->cap * 2 : 4096;
        float *p = realloc(s->c->xyz, cap * 3 * sizeof *p);
        if (!p) {
            s->oom = true;
            return;
        }
        s->c->xyz = p;
        s->cap = cap;
    }
    for (int k = 0; k < 3; k++)
        s->c->xyz[3 * s->n + k] = (float)x[k];
    s->n++;
}

static void sample_part(struct sink *s, const struct part *p, double g)
{
    double x[3];
    switch (p->type) {
    case PART_PLANE: {
        int nu = (int)ceil(p->width / g), nv = (int)ceil(p->height / g);
        for (int i = 0; i < nu; i++)
            for (int j = 0; j < nv; j++) {
                double u = -p->width / 2 + (i + 0.5) * p->width / nu;
                double v = -p->height / 2 + (j + 0.5) * p->height / nv;
                for (int k = 0; k < 3; k++)
                    x[k] = p->c[k] + u * p->u[k] + v * p->v[k];
                add_point(s, x);
            }
        break;
    }
    case PART_ARC:
    case PART_CYLINDER: {
        int nt = (int)ceil(p->span * p->radius / g), nh = (int)ceil(p->length / g);
        for (int i = 0; i < nt; i++)
            for (int j = 0; j < nh; j++) {
                double th = p->start + (i + 0.5) * p->span / nt;
                double h = -p->length / 2 + (j + 0.5) * p->length / nh;
                for (int k = 0; k < 3; k++)
                    x[k] = p->c[k] + p->radius * (cos(th) * p->e1[k] + sin(th) * p->e2[k]) +
                           h * p->a[k];
                add_point(s, x);
            }
        break;
    }
    case PART_CUP: {
        int nth = (int)ceil((M_PI - p->half_angle) * p->radius / g);
        for (int i = 0; i < nth; i++) {
            double th = p->half_angle + (i + 0.5) * (M_PI - p->half_angle) / nth;
            int nph = (int)fmax(1, ceil(2 * M_PI * p->radius * sin(th) / g));
            for (int j = 0; j < nph; j++) {
                double ph = (j + 0.5) * 2 * M_PI / nph;
                for (int k = 0; k < 3; k++)
                    x[k] = p->c[k] + p->radius * (cos(th) * p->a[k] +
                                                  sin(th) * (cos(ph) * p->e1[k] +
                                                             sin(ph) * p->e2[k]));
                add_point(s, x);
            }
        }
        break;
    }
    }
}

struct coverage *coverage_new(const fesla_pattern *pat, double grid_um, int64_t max_points)
{
    double area = 0;
    for (int i = 0; i < pat->nparts; i++)
        area += part_area(&pat->parts[i]);
    double g = fmax(grid_um, sqrt(area / (double)max_points));
    struct coverage *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    struct sink s = {c, pat, 0, 0, false};
    for (int i = 0; i < pat->nparts; i++)
        sample_part(&s, &pat->parts[i], g);
    c->npts = s.n;
    /* the voxel: every part shares one in practice; take the smallest to stay conservative */
    double a = INFINITY, cz = INFINITY;
    for (int i = 0; i < pat->nparts; i++) {
        a = fmin(a, pat->parts[i].lateral_um / 2);
        cz = fmin(cz, pat->parts[i].axial_um / 2);
    }
    c->a2 = a * a;
    c->c2 = cz * cz;
    if (s.oom || c->npts == 0) {
        if (!s.oom)
            return c; /* empty surface: coverage is undefined, reported as 0 */
        coverage_free(c);
        return NULL;
    }
    double hi[3];
    for (int k = 0; k < 3; k++)
        c->lo[k] = INFINITY, hi[k] = -INFINITY;
    for (int64_t i = 0; i < c->npts; i++)
        for (int k = 0; k < 3; k++) {
            c->lo[k] = fmin(c->lo[k], c->xyz[3 * i + k]);
            hi[k] = fmax(hi[k], c->xyz[3 * i + k]);
        }
    double vol = 1;
    for (int k = 0; k < 3; k++)
        vol *= hi[k] - c->lo[k] + 2 * a;
    c->cs = fmax(a, cbrt(vol / 4e6));
    c->nx = (int)((hi[0] - c->lo[0]) / c->cs) + 1;
    c->ny = (int)((hi[1] - c->lo[1]) / c->cs) + 1;
    c->nz = (int)((hi[2] - c->lo[2]) / c->cs) + 1;
    c->reach_xy = (int)ceil(a / c->cs);
    c->reach_z = (int)ceil(cz / c->cs);
    int64_t ncell = (int64_t)c->nx * c->ny * c->nz;
    c->start = calloc(ncell + 1, sizeof *c->start);
    c->idx = malloc(c->npts * sizeof *c->idx);
    c->hit = calloc(c->npts, 1);
    if (!c->start || !c->idx || !c->hit) {
        coverage_free(c);
        return NULL;
    }
    /* counting sort of points into cells */
    int64_t *cell = malloc(c->npts * sizeof *cell);
    if (!cell) {
        coverage_free(c);
        return NULL;
    }
    for (int64_t i = 0; i < c->npts; i++) {
        int ix = (int)((c->xyz[3 * i] - c->lo[0]) / c->cs);
        int iy = (int)((c->xyz[3 * i + 1] - c->lo[1]) / c->cs);
        int iz = (int)((c->xyz[3 * i + 2] - c->lo[2]) / c->cs);
        cell[i] = ((int64_t)iz * c->ny + iy) * c->nx + ix;
        c->start[cell[i] + 1]++;
    }
    for (int64_t k = 0; k < ncell; k++)
        c->start[k + 1] += c->start[k];
    int64_t *fill = malloc((ncell + 1) * sizeof *fill);
    if (!fill) {
        free(cell);
        coverage_free(c);
        return NULL;
    }
    memcpy(fill, c->start, (ncell + 1) * sizeof *fill);
    for (int64_t i = 0; i < c->npts; i++)
        c->idx[fill[cell[i]]++] = i;
    free(fill);
    free(cell);
    return c;
}

void coverage_mark(struct coverage *c, const double x[3])
{
    if (!c || c->npts == 0)
        return;
    int ix = (int)floor((x[0] - c->lo[0]) / c->cs), iy = (int)floor((x[1] - c->lo[1]) / c->cs),
        iz = (int)floor((x[2] - c->lo[2]) / c->cs);
    for (int z = iz - c->reach_z; z <= iz + c->reach_z; z++) {
        if (z < 0 || z >= c->nz)
            continue;
        for (int y = iy - c->reach_xy; y <= iy + c->reach_xy; y++) {
            if (y < 0 || y >= c->ny)
                continue;
            for (int xx = ix - c->reach_xy; xx <= ix + c->reach_xy; xx++) {
                if (xx < 0 || xx >= c->nx)
                    continue;
                int64_t cell = ((int64_t)z * c->ny + y) * c->nx + xx;
                for (int64_t q = c->start[cell]; q < c->start[cell + 1]; q++) {
                    int64_t i = c->idx[q];
                    if (c->hit[i])
                        continue;
                    double dx = c->xyz[3 * i] - x[0], dy = c->xyz[3 * i + 1] - x[1],
                           dz = c->xyz[3 * i + 2] - x[2];
                    if ((dx * dx + dy * dy) / c->a2 + dz * dz / c->c2 <= 1)
                        c->hit[i] = 1;
                }
            }
        }
    }
}

double coverage_value(const struct coverage *c)
{
    if (!c || c->npts == 0)
        return 0;
    int64_t h = 0;
    for (int64_t i = 0; i < c->npts; i++)
        h += c->hit[i];
    return (double)h / (double)c->npts;
}

void coverage_free(struct coverage *c)
{
    if (!c)
        return;
    free(c->xyz);
    free(c->hit);
    free(c->start);
    free(c->idx);
    free(c);
}
