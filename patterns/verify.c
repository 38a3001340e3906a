/* verify.c — a plan checked over its model's uncertainty box before anyone gets it.
 *
 * The robust gate (plan.c) lets a pulse through only if every axis, at each of its sampled
 * stages (nominal, the corners of its box, the centre), puts the focus within tolerance of the
 * surface and outside the keep-outs; so accuracy holds by construction at all 64 (or more)
 * cross-axis corners. What the gate cannot promise is coverage: a pulse it refuses leaves a
 * hole, and a stage that lags moves every pulse along the path. So while the plan is streamed
 * once at creation, every pulse it delivers is placed as several stages of the box would place
 * it (each a choice of sampled stage per axis) and those sets are judged together: coverage
 * per part, pulses beyond tolerance, keep-out hits. The plan is then complete (every stage
 * keeps the guarantee), partial (on request) or refused, naming the part, the number and the
 * stage. Which stages: docs/planner.md "The box". Called from plan.c's stream only; pure.
 */
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Diagonal stages replayed besides nominal: the ones whose lag is farthest from the middle.
 * The gate already holds every sampled stage within tolerance; coverage differs between
 * stages mostly by how far they move pulses along the path, which these bound. */
#define VERIFY_DIAGONAL 4
#define VERIFY_POINTS 10000.0
#define VERIFY_MARGIN(s) ((s) == 0 ? 0.0007 : 0.002)
/* Pulses are marked in batches of this many (coverage_mark_many): dense pulses are then
 * cheaper to mark from the surface's side, and a batch's buckets stay small. The batch's
 * memory is reserved 8 times larger (2.75 MB with 7 stages, never touched beyond the batch):
 * glibc then keeps a plan's heap from one plan to the next instead of handing it back and
 * faulting it in again (measured: 1500 page faults, 8 ms of system time per cup plan when
 * everything is small, 50 like this). */
#define VERIFY_BATCH 2048
#define VERIFY_RESERVE (8 * VERIFY_BATCH)

struct verify {
    const fesla_pattern *pat;
    struct coverage *cov;
    int nstage;
    int combo[COVERAGE_SETS][3]; /* family member of each axis */
    char label[COVERAGE_SETS][64];
    int64_t pulses;
    int64_t over[COVERAGE_SETS]; /* pulses beyond their part's tolerance */
    int64_t ko[COVERAGE_SETS];   /* pulses in a keep-out */
    double emax[COVERAGE_SETS];
    double (*batch)[3]; /* [VERIFY_BATCH * nstage]: the pulses not yet marked, per stage */
    int64_t nbatch;
};

/* Velocity-lag coefficient of member m on axis k, about the middle of the family. */
static double lag(const struct family *fam, int m, int k)
{
    const struct axis_params *a = &fam->m[m].ax[k];
    return 2 * a->zeta / (2 * M_PI * a->f_hz) + a->delay_s;
}

static void add_stage(struct verify *v, int x, int y, int z, const char *label)
{
    if (v->nstage >= COVERAGE_SETS)
        return;
    for (int s = 0; s < v->nstage; s++)
        if (v->combo[s][0] == x && v->combo[s][1] == y && v->combo[s][2] == z)
            return;
    int s = v->nstage++;
    v->combo[s][0] = x, v->combo[s][1] = y, v->combo[s][2] = z;
    snprintf(v->label[s], sizeof v->label[s], "%s", label);
}

/* Nominal, the least damped slowest member, then the members whose lag is farthest from the
 * middle (corners), VERIFY_DIAGONAL in all, then the two cross corners that shear the path most: x and y lagging most while z
 * leads most, and the other way round. */
static void choose_stages(struct verify *v, const struct family *fam)
{
    add_stage(v, 0, 0, 0, fam->m[0].label);
    double mid[3];
    int lo[3] = {0, 0, 0}, hi[3] = {0, 0, 0};
    for (int k = 0; k < 3; k++) {
        for (int m = 0; m < fam->n; m++) {
            if (lag(fam, m, k) < lag(fam, lo[k], k))
                lo[k] = m;
            if (lag(fam, m, k) > lag(fam, hi[k], k))
                hi[k] = m;
        }
        mid[k] = (lag(fam, lo[k], k) + lag(fam, hi[k], k)) / 2;
    }
    bool used[MAX_FAMILY] = {true};
    /* the least damped, slowest stage rings longest after every turn: always replayed */
    int ring = 0;
    for (int m = 1; m < fam->n; m++)
        if (fam->m[m].ax[0].zeta * fam->m[m].ax[0].f_hz <
            fam->m[ring].ax[0].zeta * fam->m[ring].ax[0].f_hz)
            ring = m;
    if (ring) {
        used[ring] = true;
        add_stage(v, ring, ring, ring, fam->m[ring].label);
    }
    for (int it = 1; it < fam->n && v->nstage < 1 + VERIFY_DIAGONAL; it++) {
        int best = -1;
        double bs = -1;
        for (int m = 1; m < fam->n; m++) {
            double s = 0;
            for (int k = 0; k < 3; k++)
                s += fabs(lag(fam, m, k) - mid[k]);
            if (!used[m] && s > bs)
                bs = s, best = m;
        }
        if (best < 0)
            break;
        used[best] = true;
        add_stage(v, best, best, best, fam->m[best].label);
    }
    /* x and y vary together (plan.c): the cross corners put z at the other end of its lag */
    char l[64];
    snprintf(l, sizeof l, "xy %.24s, z %.24s", fam->m[hi[0]].label, fam->m[lo[2]].label);
    add_stage(v, hi[0], hi[0], lo[2], l);
    snprintf(l, sizeof l, "xy %.24s, z %.24s", fam->m[lo[0]].label, fam->m[hi[2]].label);
    add_stage(v, lo[0], lo[0], hi[2], l);
}

struct verify *verify_new(const fesla_pattern *pat, const struct family *fam)
{
    struct verify *v = calloc(1, sizeof *v);
    if (!v)
        return NULL;
    v->pat = pat;
    choose_stages(v, fam);
    /* Surface points on a jittered grid: at least VERIFY_POINTS of them (small and thin
     * surfaces are sampled finely: a sliver at a keep-out's rim is then resolved), and never
     * coarser than half a voxel radius. Jittered (one point at a fixed random place per cell), a coarse grid
     * still measures a hole thinner than its step at its true share: the standard error of
     * the share is below 0.05 % from 10000 points on. Marking costs grow as 1 / step^2. */
    double a = INFINITY, area = 0;
    for (int i = 0; i < pat->nparts; i++) {
        a = fmin(a, pat->parts[i].lateral_um / 2);
        area += part_area(&pat->parts[i]);
    }
    double g = fmin(sqrt(area / VERIFY_POINTS), 0.5 * a);
    v->cov = coverage_new_sampled(pat, g, 250000, true);
    v->batch = malloc((size_t)VERIFY_RESERVE * v->nstage * sizeof *v->batch);
    if (!v->cov || !v->batch) {
        verify_free(v);
        return NULL;
    }
    return v;
}

void verify_free(struct verify *v)
{
    if (!v)
        return;
    coverage_free(v->cov);
    free(v->batch);
    free(v);
}

static void flush(struct verify *v)
{
    coverage_mark_many(v->cov, (const double(*)[3])v->batch, v->nbatch, v->nstage);
    v->nbatch = 0;
}

/* A delivered pulse of part `part`, where each family member puts it (pos[member][axis]). */
void verify_pulse(struct verify *v, int part, const double (*pos)[3])
{
    const struct part *p = &v->pat->parts[part];
    if (v->nbatch == VERIFY_BATCH)
        flush(v);
    double(*x)[3] = &v->batch[v->nbatch++ * v->nstage];
    for (int s = 0; s < v->nstage; s++) {
        for (int k = 0; k < 3; k++)
            x[s][k] = pos[v->combo[s][k]][k];
        double e = surface_distance(p, x[s]);
        v->emax[s] = fmax(v->emax[s], e);
        v->over[s] += e > p->tol_um;
        for (int i = 0; i < v->pat->nparts; i++)
            if (part_in_keep_out(&v->pat->parts[i], x[s], 0)) {
                v->ko[s]++;
                break;
            }
    }
    v->pulses++;
}

static const char *part_name(const struct part *p, char *buf, size_t n)
{
    snprintf(buf, n, "pattern%s%s", p->path[0] ? "." : "", p->path);
    return buf;
}

/* The verdict. Fills r and part_cov[nparts] (worst over the stages); returns 0 if the plan
 * keeps the guarantee everywhere it was checked, else -1 with err naming the worst miss. */
int verify_result(struct verify *v, fesla_box_result *r, double *part_cov, fesla_error *err)
{
    flush(v);
    memset(r, 0, sizeof *r);
    r->stages = v->nstage;
    r->coverage = r->coverage_nominal = 1;
    const fesla_pattern *pat = v->pat;
    double worst_short = -INFINITY; /* how far the worst (part, stage) is below its target */
    int ws = 0, wp = 0;
    for (int i = 0; i < pat->nparts; i++)
        part_cov[i] = 1;
    for (int s = 0; s < v->nstage; s++) {
        /* the guarantee plus a margin for the sampled estimate (an independent judge samples
         * the surface otherwise and may see 0.1 % less) */
        double need = (s == 0 ? FESLA_COVERAGE_NOMINAL : FESLA_COVERAGE_BOX) + VERIFY_MARGIN(s);
        for (int i = 0; i < pat->nparts; i++) {
            double c = coverage_part_value(v->cov, s, i);
            part_cov[i] = fmin(part_cov[i], c);
            if (need - c > worst_short)
                worst_short = need - c, ws = s, wp = i;
        }
        double all = coverage_part_value(v->cov, s, -1);
        r->coverage = fmin(r->coverage, all);
        if (s == 0)
            r->coverage_nominal = all;
        r->keep_out_hits = r->keep_out_hits > v->ko[s] ? r->keep_out_hits : v->ko[s];
    }
    r->worst_part = wp;
    snprintf(r->worst_stage, sizeof r->worst_stage, "%s", v->label[ws]);
    /* p99: the pulses beyond tolerance are at most 1 % of them */
    int64_t allowed = (int64_t)floor(0.01 * (double)v->pulses);
    int bad_p99 = -1;
    for (int s = 0; s < v->nstage; s++) {
        r->p99_um = fmax(r->p99_um, v->over[s] > allowed ? v->emax[s] : 0);
        if (v->over[s] > allowed && bad_p99 < 0)
            bad_p99 = s;
    }
    char name[128], val[96];
    const struct part *p = &pat->parts[wp];
    int64_t points = 0;
    for (int i = 0; i < pat->nparts; i++)
        points += coverage_part_points(v->cov, i);
    if (points == 0) {
        /* not a plan that falls short: there is no surface outside the keep-outs */
        fesla__error(err, "pattern", "", "nothing to cut: the whole surface lies inside keep-outs");
        return -1; /* FESLA_ERROR_INVALID: no speed or density helps */
    } else if (v->pulses == 0 || worst_short > 0) {
        double c = coverage_part_value(v->cov, ws, wp);
        snprintf(val, sizeof val, "coverage %.4f < %.4g", c,
                 (ws == 0 ? FESLA_COVERAGE_NOMINAL : FESLA_COVERAGE_BOX) + VERIFY_MARGIN(ws));
        fesla__error(err, part_name(p, name, sizeof name), val,
                     "cannot be covered within tolerance: coverage %.3g on model %s", c,
                     v->label[ws]);
    } else if (bad_p99 >= 0) {
        snprintf(val, sizeof val, "%lld of %lld pulses beyond %.3g um",
                 (long long)v->over[bad_p99], (long long)v->pulses, fesla_pattern_tolerance(pat));
        fesla__error(err, "pattern", val, "cannot be cut within tolerance on model %s",
                     v->label[bad_p99]);
    } else if (r->keep_out_hits > 0) {
        snprintf(val, sizeof val, "%lld pulses", (long long)r->keep_out_hits);
        fesla__error(err, "pattern", val, "%s", "would put pulses in a keep-out");
    } else {
        r->complete = 1;
        return 0;
    }
    if (err)
        err->code = FESLA_ERROR_UNPLANNABLE;
    return -1;
}
