/* coverage.c — what share of the intended surface ended up inside a delivered voxel.
 *
 * The surface (minus keep-outs) is sampled on a regular grid in its own parameters, with
 * equal-area rings on spheres, optionally jittered. The points are stored in the order of a
 * 3-D grid of cells shaped like the voxel, so a pulse reaches only the cells next to its own.
 * Up to COVERAGE_SETS sets of pulses (the same pulses as several stages of the box put them,
 * verify.c) are marked, one bit each, and measured per part; a point every set covers leaves
 * its cell's list of open points and is never read again. Two ways to mark, with the same
 * result: pulse by pulse (coverage_mark_sets: the placement judge), or many pulses at once
 * from the surface's side (coverage_mark_many: verification), where each open point looks for
 * a pulse that covers it and stops at the first, instead of being tested again by every pulse
 * that passes near it. The sampling step grows for very large surfaces to keep memory bounded.
 * Pure: one object is used by one thread at a time.
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

struct point {
    float x[3];
    uint16_t hit;  /* one bit per set of pulses (up to COVERAGE_SETS) */
    uint16_t part;
};

struct coverage {
    int64_t npts;
    struct point *pt; /* in cell order; in each cell the points some set still misses first */
    int nparts;
    int64_t *part_n;  /* points of each part */
    int32_t *hits;    /* [part][COVERAGE_SETS]: points of the part each set covered */
    float (*inv)[2];  /* per part: 1 / its voxel's semi-axes^2 (lateral, axial) */
    double a2, c2;    /* the largest voxel's semi-axes squared (lateral, axial): the reach */
    double lo[3], cs[3]; /* cells are the voxel's shape: taller along the optical axis */
    int nx, ny, nz;
    int32_t *start; /* cell -> first point, size ncell + 1 */
    int32_t *open;  /* cell -> how many of its points some set still misses */
    int reach_xy, reach_z;
    int nsets;      /* sets marked so far; a point is done when all of them cover it */
    uint16_t full;
};

struct sink {
    struct coverage *c;
    const fesla_pattern *pat;
    int part;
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
        struct point *p = realloc(s->c->pt, (size_t)cap * sizeof *p);
        if (!p) {
            s->oom = true;
            return;
        }
        s->c->pt = p;
        s->cap = cap;
    }
    struct point *p = &s->c->pt[s->n++];
    for (int k = 0; k < 3; k++)
        p->x[k] = (float)x[k];
    p->hit = 0;
    p->part = (uint16_t)s->part;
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

/* Points into cells of the grid (counting sort), so that marking reads them in memory order. */
static int sort_into_cells(struct coverage *c)
{
    int64_t ncell = (int64_t)c->nx * c->ny * c->nz;
    c->start = calloc(ncell + 1, sizeof *c->start);
    c->open = malloc((ncell ? ncell : 1) * sizeof *c->open);
    int32_t *cell = malloc(c->npts * sizeof *cell);
    if (!c->start || !c->open || !cell) {
        free(cell);
        return -1;
    }
    for (int64_t i = 0; i < c->npts; i++) {
        const float *x = c->pt[i].x;
        int ix = (int)((x[0] - c->lo[0]) / c->cs[0]);
        int iy = (int)((x[1] - c->lo[1]) / c->cs[1]);
        int iz = (int)((x[2] - c->lo[2]) / c->cs[2]);
        cell[i] = (int32_t)(((int64_t)iz * c->ny + iy) * c->nx + ix);
        c->start[cell[i] + 1]++;
    }
    for (int64_t k = 0; k < ncell; k++) {
        c->open[k] = c->start[k + 1];
        c->start[k + 1] += c->start[k];
    }
    /* each point's place (open[] counts down), then the points moved there in place, cycle
     * by cycle (no second copy of them: memory that is not faulted in afresh per plan) */
    for (int64_t i = c->npts - 1; i >= 0; i--)
        cell[i] = c->start[cell[i]] + --c->open[cell[i]];
    for (int64_t i = 0; i < c->npts; i++)
        while (cell[i] != i) {
            int32_t j = cell[i];
            struct point t = c->pt[j];
            c->pt[j] = c->pt[i], c->pt[i] = t;
            cell[i] = cell[j], cell[j] = j;
        }
    for (int64_t k = 0; k < ncell; k++)
        c->open[k] = c->start[k + 1] - c->start[k];
    free(cell);
    return 0;
}

static int make_grid(struct coverage *c)
{
    double hi[3], a = sqrt(c->a2), cz = sqrt(c->c2);
    for (int k = 0; k < 3; k++)
        c->lo[k] = INFINITY, hi[k] = -INFINITY;
    for (int64_t i = 0; i < c->npts; i++)
        for (int k = 0; k < 3; k++) {
            c->lo[k] = fmin(c->lo[k], c->pt[i].x[k]);
            hi[k] = fmax(hi[k], c->pt[i].x[k]);
        }
    double vol = 1;
    for (int k = 0; k < 3; k++)
        vol *= hi[k] - c->lo[k] + 2 * a;
    /* at most 4e6 cells, and not many more than points: the cell table is cleared and summed */
    double cs = fmax(a, cbrt(vol / fmin(4e6, fmax(4.0 * (double)c->npts, 4096))));
    c->cs[0] = c->cs[1] = cs;
    c->cs[2] = fmax(cs, cz);
    c->nx = (int)((hi[0] - c->lo[0]) / c->cs[0]) + 1;
    c->ny = (int)((hi[1] - c->lo[1]) / c->cs[1]) + 1;
    c->nz = (int)((hi[2] - c->lo[2]) / c->cs[2]) + 1;
    c->reach_xy = (int)ceil(a / c->cs[0]);
    c->reach_z = (int)ceil(cz / c->cs[2]);
    return sort_into_cells(c);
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
    struct sink s = {c, pat, 0, 0, 0, false, jitter};
    c->nparts = pat->nparts;
    c->part_n = calloc(pat->nparts + 1, sizeof *c->part_n);
    c->hits = calloc((size_t)pat->nparts * COVERAGE_SETS, sizeof *c->hits);
    c->inv = malloc((size_t)pat->nparts * sizeof *c->inv);
    if (!c->part_n || !c->hits || !c->inv) {
        coverage_free(c);
        return NULL;
    }
    for (int i = 0; i < pat->nparts; i++) {
        c->inv[i][0] = (float)(4 / sqr(pat->parts[i].lateral_um));
        c->inv[i][1] = (float)(4 / sqr(pat->parts[i].axial_um));
    }
    /* the first allocation large enough for the grid without keep-outs */
    s.cap = (int64_t)(1.1 * area / (g * g)) + 64 * pat->nparts;
    if (!(c->pt = malloc((size_t)s.cap * sizeof *c->pt)))
        s.oom = true;
    for (int i = 0; i < pat->nparts && !s.oom; i++) {
        int64_t n0 = s.n;
        s.part = i;
        sample_part(&s, &pat->parts[i], g);
        c->part_n[i] = s.n - n0;
    }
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
    if (s.oom || (c->npts > 0 && make_grid(c))) {
        coverage_free(c);
        return NULL;
    }
    return c; /* no points (keep-outs took it all): coverage is undefined, reported as 0 */
}

void coverage_mark(struct coverage *c, const double x[3])
{
    const double xs[1][3] = {{x[0], x[1], x[2]}};
    coverage_mark_sets(c, xs, 1);
}

/* More sets than before: points every earlier set covered are open again. */
static void reopen(struct coverage *c, int nsets)
{
    c->nsets = nsets;
    c->full = (uint16_t)((1u << nsets) - 1);
    int64_t ncell = (int64_t)c->nx * c->ny * c->nz;
    for (int64_t k = 0; k < ncell; k++)
        c->open[k] = c->start[k + 1] - c->start[k];
}

static bool covers(const struct coverage *c, const struct point *p, const double x[3])
{
    const float *inv = c->inv[p->part];
    double dx = p->x[0] - x[0], dy = p->x[1] - x[1], dz = p->x[2] - x[2];
    return (dx * dx + dy * dy) * inv[0] + dz * dz * inv[1] <= 1;
}

/* Point i of a cell is now covered by set s; points every set covers move behind the cell's
 * open points, so that nothing reads them again. Returns the cell's new open count. */
static int32_t hit(struct coverage *c, int32_t first, int32_t open, int32_t i, int s)
{
    struct point *p = &c->pt[i];
    p->hit |= (uint16_t)(1u << s);
    c->hits[(size_t)p->part * COVERAGE_SETS + s]++;
    if (p->hit != c->full)
        return open;
    struct point t = *p;
    *p = c->pt[first + open - 1];
    c->pt[first + open - 1] = t;
    return open - 1;
}

/* One pulse as each set saw it: every open point in the cells each position can reach. */
void coverage_mark_sets(struct coverage *c, const double (*x)[3], int nsets)
{
    if (!c || c->npts == 0 || nsets < 1)
        return;
    if (nsets > c->nsets)
        reopen(c, nsets);
    int n[3] = {c->nx, c->ny, c->nz}, reach[3] = {c->reach_xy, c->reach_xy, c->reach_z};
    for (int s = 0; s < nsets; s++) {
        int i0[3], i1[3];
        for (int k = 0; k < 3; k++) {
            double f = floor((x[s][k] - c->lo[k]) / c->cs[k]);
            i0[k] = (int)fmax(f - reach[k], 0);
            i1[k] = (int)fmin(f + reach[k], n[k] - 1);
        }
        for (int z = i0[2]; z <= i1[2]; z++)
            for (int y = i0[1]; y <= i1[1]; y++)
                for (int xx = i0[0]; xx <= i1[0]; xx++) {
                    int64_t cell = ((int64_t)z * c->ny + y) * c->nx + xx;
                    int32_t first = c->start[cell], open = c->open[cell];
                    for (int32_t i = first; i < first + open;) {
                        int32_t was = open;
                        if (!(c->pt[i].hit >> s & 1) && covers(c, &c->pt[i], x[s]))
                            open = hit(c, first, open, i, s);
                        i += open == was; /* a retired point's place holds the next one */
                    }
                    c->open[cell] = open;
                }
    }
}

/* ---- many pulses at once, point by point ------------------------------------------------ */

/* One set's pulses bucketed into the points' cells, widened by the reach so that every pulse
 * that can touch a point has a cell: entries sorted by cell, then by pulse. */
struct buckets {
    int e[3];       /* widened grid: n + 2 reach per axis */
    int64_t ncell;
    int32_t *start; /* cell -> first entry, size ncell + 2 */
    int32_t *key;   /* per pulse: its cell, or -1 */
    int32_t *ent;   /* entries: pulse indices */
    int nrow;
    int64_t row[64]; /* offsets of the rows of cells around a cell, its own row first */
    int lo[3], hi[3]; /* the cells of the points the set's pulses can reach */
};

static int64_t bucket_of(const struct coverage *c, struct buckets *b, const double x[3])
{
    int i[3], r[3] = {c->reach_xy, c->reach_xy, c->reach_z};
    for (int k = 0; k < 3; k++) {
        double f = floor((x[k] - c->lo[k]) / c->cs[k]) + r[k];
        if (!(f >= 0 && f < b->e[k]))
            return -1; /* beyond every point's reach */
        i[k] = (int)f;
    }
    /* widened cell i reaches the points' cells i - 2r .. i */
    for (int k = 0; k < 3; k++) {
        b->lo[k] = i[k] - 2 * r[k] < b->lo[k] ? i[k] - 2 * r[k] : b->lo[k];
        b->hi[k] = i[k] > b->hi[k] ? i[k] : b->hi[k];
    }
    return ((int64_t)i[2] * b->e[1] + i[1]) * b->e[0] + i[0];
}

static int new_buckets(const struct coverage *c, struct buckets *b, int64_t n)
{
    int rx = c->reach_xy, rz = c->reach_z;
    b->e[0] = c->nx + 2 * rx, b->e[1] = c->ny + 2 * rx, b->e[2] = c->nz + 2 * rz;
    b->ncell = (int64_t)b->e[0] * b->e[1] * b->e[2];
    b->row[b->nrow++] = 0;
    for (int dz = -rz; dz <= rz; dz++)
        for (int dy = -rx; dy <= rx; dy++)
            if ((dz || dy) && b->nrow < 64)
                b->row[b->nrow++] = ((int64_t)dz * b->e[1] + dy) * b->e[0];
    if (b->nrow != (2 * rz + 1) * (2 * rx + 1))
        return -1; /* reach of more than a few cells: mark pulse by pulse */
    b->start = malloc((b->ncell + 2) * sizeof *b->start);
    b->key = malloc(n * sizeof *b->key);
    b->ent = malloc(n * sizeof *b->ent);
    return b->start && b->key && b->ent ? 0 : -1;
}

static void free_buckets(struct buckets *b)
{
    free(b->start);
    free(b->key);
    free(b->ent);
}

/* Set s's pulses into the buckets (counting sort). */
static void fill_buckets(const struct coverage *c, struct buckets *b, const double (*x)[3],
                         int64_t n, int nsets, int s)
{
    memset(b->start, 0, (b->ncell + 2) * sizeof *b->start);
    int n3[3] = {c->nx, c->ny, c->nz};
    for (int k = 0; k < 3; k++)
        b->lo[k] = n3[k], b->hi[k] = -1;
    for (int64_t k = 0; k < n; k++) {
        int64_t cell = bucket_of(c, b, x[k * nsets + s]);
        b->key[k] = (int32_t)cell;
        if (cell >= 0)
            b->start[cell + 2]++;
    }
    for (int64_t k = 0; k < b->ncell; k++)
        b->start[k + 2] += b->start[k + 1];
    /* start[k + 1] counts up as entries of cell k are placed; then it is cell k + 1's start */
    for (int64_t k = 0; k < n; k++)
        if (b->key[k] >= 0)
            b->ent[b->start[b->key[k] + 1]++] = (int32_t)k;
    for (int k = 0; k < 3; k++)
        b->lo[k] = b->lo[k] < 0 ? 0 : b->lo[k], b->hi[k] = b->hi[k] < n3[k] ? b->hi[k] : n3[k] - 1;
}

/* Whether a pulse of set s covers point p (in cell q of the widened grid): the pulse that
 * covered the point searched before (a neighbour, most often covered by the same pulse), else
 * every pulse of the set near p, its own row of cells first, until one covers it. */
static bool search_point(const struct coverage *c, const struct buckets *b, const double (*x)[3],
                         int nsets, int s, int64_t q, const struct point *p, double hint[3])
{
    if (covers(c, p, hint))
        return true;
    int w = 2 * c->reach_xy + 1;
    const int32_t *st = b->start + q;
    for (int j = 0; j < b->nrow; j++)
        for (int32_t e = st[b->row[j]], e1 = st[b->row[j] + w]; e < e1; e++) {
            const double *y = x[(int64_t)b->ent[e] * nsets + s];
            if (covers(c, p, y)) {
                v3_copy(hint, y);
                return true;
            }
        }
    return false;
}

/* Set s of n pulses against every point still open. */
static void mark_set(struct coverage *c, const struct buckets *b, const double (*x)[3], int nsets,
                     int s)
{
    int rx = c->reach_xy, rz = c->reach_z;
    double hint[3] = {INFINITY, INFINITY, INFINITY};
    for (int qz = b->lo[2]; qz <= b->hi[2]; qz++)
        for (int qy = b->lo[1]; qy <= b->hi[1]; qy++)
            for (int qx = b->lo[0]; qx <= b->hi[0]; qx++) {
                int64_t cell = ((int64_t)qz * c->ny + qy) * c->nx + qx;
                int32_t first = c->start[cell], open = c->open[cell];
                /* the cell's own row in the widened grid, at its first x */
                int64_t q = ((int64_t)(qz + rz) * b->e[1] + qy + rx) * b->e[0] + qx;
                for (int32_t i = first; i < first + open;) {
                    int32_t was = open;
                    if (!(c->pt[i].hit >> s & 1) && search_point(c, b, x, nsets, s, q, &c->pt[i], hint))
                        open = hit(c, first, open, i, s);
                    i += open == was; /* a retired point's place holds the next one */
                }
                c->open[cell] = open;
            }
}

/* n pulses of nsets sets each (x[k * nsets + s]): the same marks as n calls of
 * coverage_mark_sets, found the other way round, one set at a time. Each point still open
 * looks for the set's pulses near it and stops at the first that covers it: a point is tested
 * against a handful of pulses instead of against every pulse that passes near it. */
void coverage_mark_many(struct coverage *c, const double (*x)[3], int64_t n, int nsets)
{
    if (!c || c->npts == 0 || nsets < 1 || n < 1)
        return;
    if (nsets > c->nsets)
        reopen(c, nsets);
    struct buckets b;
    memset(&b, 0, sizeof b);
    if (new_buckets(c, &b, n)) {
        free_buckets(&b);
        for (int64_t k = 0; k < n; k++) /* the slow way, in little memory */
            coverage_mark_sets(c, &x[k * nsets], nsets);
        return;
    }
    for (int s = 0; s < nsets; s++) {
        fill_buckets(c, &b, x, n, nsets, s);
        mark_set(c, &b, x, nsets, s);
    }
    free_buckets(&b);
}

double coverage_value(const struct coverage *c) { return coverage_part_value(c, 0, -1); }

/* Share of part `part`'s points (every part's if part < 0) that set `set` covered. */
double coverage_part_value(const struct coverage *c, int set, int part)
{
    if (!c || c->npts == 0)
        return 0;
    int64_t h = 0, n = 0;
    for (int i = part < 0 ? 0 : part; i < (part < 0 ? c->nparts : part + 1); i++) {
        h += c->hits[(size_t)i * COVERAGE_SETS + set];
        n += c->part_n[i];
    }
    if (n == 0)
        return 1; /* nothing of this part is left to cover (keep-outs took it all) */
    return (double)h / (double)n;
}

int64_t coverage_part_points(const struct coverage *c, int part)
{
    return c && c->npts ? c->part_n[part] : 0;
}

void coverage_free(struct coverage *c)
{
    if (!c)
        return;
    free(c->pt);
    free(c->start);
    free(c->open);
    free(c->part_n);
    free(c->hits);
    free(c->inv);
    free(c);
}
