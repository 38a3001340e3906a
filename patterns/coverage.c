/* coverage.c — what share of the intended surface ended up inside a delivered voxel.
 *
 * The surface (minus keep-outs) is sampled on a regular grid in its own parameters, with
 * equal-area rings on spheres. Points are bucketed in a dense 3-D grid of cells the size of the
 * voxel's lateral radius, so marking one pulse touches only the handful of cells its ellipsoid
 * can reach. Up to COVERAGE_SETS sets of pulses (the same pulses as several stages of the box
 * put them, verify.c) are marked at once, one bit each, and measured per part. The sampling step grows for very large surfaces to keep memory bounded.
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

struct coverage {
    int64_t npts;
    float *xyz;
    uint16_t *hit; /* one bit per set of pulses (up to COVERAGE_SETS) */
    int nparts;
    int64_t *part_start; /* points of part i are [part_start[i], part_start[i + 1]) */
    double a2, c2;  /* the largest voxel's semi-axes squared (lateral, axial): the reach */
    float (*inv)[2]; /* per point: 1 / semi-axes^2 of its own part's voxel */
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
    bool jitter; /* one point at a random place in each grid cell instead of its centre */
};

/* Where in its grid cell point (i, j) of axis `ax` lies: the centre, or a fixed pseudo-random
 * offset so that a coarse grid still measures thin holes at their true share (stratified). */
static double offset(const struct sink *s, int i, int j, int ax)
{
    if (!s->jitter)
        return 0.5;
    uint32_t h = (uint32_t)i * 2654435761u ^ (uint32_t)j * 2246822519u ^ (uint32_t)ax * 3266489917u;
    h ^= h >> 15, h *= 2246822519u, h ^= h >> 13, h *= 3266489917u, h ^= h >> 16;
    return (h & 0xffffff) / 16777216.0;
}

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
                double u = -p->width / 2 + (i + offset(s, i, j, 0)) * p->width / nu;
                double v = -p->height / 2 + (j + offset(s, i, j, 1)) * p->height / nv;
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
                double th = p->start + (i + offset(s, i, j, 0)) * p->span / nt;
                double h = -p->length / 2 + (j + offset(s, i, j, 1)) * p->length / nh;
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
            double th = p->half_angle + (i + offset(s, i, -1, 0)) * (M_PI - p->half_angle) / nth;
            int nph = (int)fmax(1, ceil(2 * M_PI * p->radius * sin(th) / g));
            for (int j = 0; j < nph; j++) {
                double ph = (j + offset(s, i, j, 1)) * 2 * M_PI / nph;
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
    return coverage_new_sampled(pat, grid_um, max_points, false);
}

struct coverage *coverage_new_sampled(const fesla_pattern *pat, double grid_um,
                                      int64_t max_points, bool jitter)
{
    double area = 0;
    for (int i = 0; i < pat->nparts; i++)
        area += part_area(&pat->parts[i]);
    double g = fmax(grid_um, sqrt(area / (double)max_points));
    struct coverage *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    struct sink s = {c, pat, 0, 0, false, jitter};
    c->nparts = pat->nparts;
    c->part_start = calloc(pat->nparts + 1, sizeof *c->part_start);
    if (!c->part_start) {
        free(c);
        return NULL;
    }
    for (int i = 0; i < pat->nparts; i++) {
        c->part_start[i] = s.n;
        sample_part(&s, &pat->parts[i], g);
    }
    c->part_start[pat->nparts] = s.n;
    c->npts = s.n;
    /* each point is covered by a pulse inside its own part's voxel (parts of a multi may
     * have their own spots); cells are searched as far as the largest voxel reaches */
    double a = 0, cz = 0;
    for (int i = 0; i < pat->nparts; i++) {
        a = fmax(a, pat->parts[i].lateral_um / 2);
        cz = fmax(cz, pat->parts[i].axial_um / 2);
    }
    c->a2 = a * a;
    c->c2 = cz * cz;
    c->inv = s.oom ? NULL : malloc((size_t)(s.n ? s.n : 1) * sizeof *c->inv);
    if (!c->inv)
        s.oom = true;
    for (int i = 0; i < pat->nparts && !s.oom; i++)
        for (int64_t q = c->part_start[i]; q < c->part_start[i + 1]; q++) {
            c->inv[q][0] = (float)(4 / sqr(pat->parts[i].lateral_um));
            c->inv[q][1] = (float)(4 / sqr(pat->parts[i].axial_um));
        }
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
    /* at most 4e6 cells, and not many more than points: the cell table is cleared and summed */
    c->cs = fmax(a, cbrt(vol / fmin(4e6, fmax(4.0 * (double)c->npts, 4096))));
    c->nx = (int)((hi[0] - c->lo[0]) / c->cs) + 1;
    c->ny = (int)((hi[1] - c->lo[1]) / c->cs) + 1;
    c->nz = (int)((hi[2] - c->lo[2]) / c->cs) + 1;
    c->reach_xy = (int)ceil(a / c->cs);
    c->reach_z = (int)ceil(cz / c->cs);
    int64_t ncell = (int64_t)c->nx * c->ny * c->nz;
    c->start = calloc(ncell + 1, sizeof *c->start);
    c->idx = malloc(c->npts * sizeof *c->idx);
    c->hit = calloc(c->npts, sizeof *c->hit);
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
    const double xs[1][3] = {{x[0], x[1], x[2]}};
    coverage_mark_sets(c, xs, 1);
}

static void mark_group(struct coverage *c, const double (*x)[3], int first, int nsets);

/* One pulse as each set saw it. Sets whose positions lie within a cell of the first are
 * searched together (once around all of them), the others on their own. */
void coverage_mark_sets(struct coverage *c, const double (*x)[3], int nsets)
{
    if (!c || c->npts == 0)
        return;
    uint32_t done = 0;
    for (int s = 0; s < nsets; s++) {
        if (done >> s & 1)
            continue;
        uint32_t group = 1u << s;
        for (int t = s + 1; t < nsets; t++)
            if (!(done >> t & 1) && v3_dist(x[s], x[t]) < 0.5 * c->cs)
                group |= 1u << t;
        done |= group;
        mark_group(c, x, (int)group, nsets);
    }
}

static void mark_group(struct coverage *c, const double (*x)[3], int group, int nsets)
{
    const uint16_t all = (uint16_t)group;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int s = 0; s < nsets; s++)
        for (int k = 0; k < 3 && (group >> s & 1); k++)
            lo[k] = fmin(lo[k], x[s][k]), hi[k] = fmax(hi[k], x[s][k]);
    int i0[3], i1[3], n[3] = {c->nx, c->ny, c->nz};
    for (int k = 0; k < 3; k++) {
        int reach = k < 2 ? c->reach_xy : c->reach_z;
        i0[k] = (int)fmax(floor((lo[k] - c->lo[k]) / c->cs) - reach, 0);
        i1[k] = (int)fmin(floor((hi[k] - c->lo[k]) / c->cs) + reach, n[k] - 1);
    }
    for (int z = i0[2]; z <= i1[2]; z++)
        for (int y = i0[1]; y <= i1[1]; y++)
            for (int xx = i0[0]; xx <= i1[0]; xx++) {
                int64_t cell = ((int64_t)z * c->ny + y) * c->nx + xx;
                for (int64_t q = c->start[cell]; q < c->start[cell + 1]; q++) {
                    int64_t i = c->idx[q];
                    if ((c->hit[i] & all) == all)
                        continue;
                    const float *p = &c->xyz[3 * i];
                    for (int s = 0; s < nsets; s++) {
                        if (!(all >> s & 1) || (c->hit[i] >> s & 1))
                            continue;
                        double dx = p[0] - x[s][0], dy = p[1] - x[s][1], dz = p[2] - x[s][2];
                        if ((dx * dx + dy * dy) * c->inv[i][0] + dz * dz * c->inv[i][1] <= 1)
                            c->hit[i] |= (uint16_t)(1u << s);
                    }
                }
            }
}

double coverage_value(const struct coverage *c) { return coverage_part_value(c, 0, -1); }

/* Share of part `part`'s points (every part's if part < 0) that set `set` covered. */
double coverage_part_value(const struct coverage *c, int set, int part)
{
    if (!c || c->npts == 0)
        return 0;
    int64_t a = part < 0 ? 0 : c->part_start[part], b = part < 0 ? c->npts : c->part_start[part + 1];
    if (b <= a)
        return 1; /* nothing of this part is left to cover (keep-outs took it all) */
    int64_t h = 0;
    for (int64_t i = a; i < b; i++)
        h += (c->hit[i] >> set) & 1;
    return (double)h / (double)(b - a);
}

int64_t coverage_part_points(const struct coverage *c, int part)
{
    return c && c->npts ? c->part_start[part + 1] - c->part_start[part] : 0;
}

void coverage_free(struct coverage *c)
{
    if (!c)
        return;
    free(c->xyz);
    free(c->hit);
    free(c->start);
    free(c->idx);
    free(c->part_start);
    free(c->inv);
    free(c);
}
