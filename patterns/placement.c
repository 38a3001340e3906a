/* placement.c — judging pulses that were delivered: how far each landed from the surface,
 * whether any hit a keep-out, and how much of the surface their voxels covered.
 *
 * The planner's evaluator feeds it pulses from a replayed model; the daemon feeds it pulses
 * reconstructed from a stage's recorded trace. Errors go into a fine histogram so the p99 costs
 * no sort and the memory does not grow with the number of pulses.
 */
#include "internal.h"

#include <stdlib.h>
#include <string.h>

#define HBIN 0.0005 /* um */
#define NHIST 40000 /* up to 20 um; beyond counts as the maximum */

struct fesla_placement {
    const fesla_pattern *pat;
    struct coverage *cov;
    uint32_t hist[NHIST];
    int64_t pulses, keep_out_hits;
    double sum2, emax;
};

fesla_placement *fesla_placement_new(const fesla_pattern *pat, int want_coverage)
{
    fesla_placement *p = calloc(1, sizeof *p);
    if (!p)
        return NULL;
    p->pat = pat;
    if (want_coverage && !(p->cov = coverage_new(pat, 0.05, 4000000))) {
        free(p);
        return NULL;
    }
    return p;
}

void fesla_placement_free(fesla_placement *p)
{
    if (!p)
        return;
    coverage_free(p->cov);
    free(p);
}

double fesla_placement_add(fesla_placement *p, const double pos[3])
{
    double e = fesla_pattern_distance(p->pat, pos);
    p->sum2 += e * e;
    p->emax = fmax(p->emax, e);
    int64_t bin = (int64_t)(e / HBIN);
    if (bin < NHIST)
        p->hist[bin]++;
    if (fesla_pattern_in_keep_out(p->pat, pos))
        p->keep_out_hits++;
    if (p->cov)
        coverage_mark(p->cov, pos);
    p->pulses++;
    return e;
}

void fesla_placement_result(const fesla_placement *p, fesla_placement_stats *out)
{
    memset(out, 0, sizeof *out);
    out->pulses = p->pulses;
    out->keep_out_hits = p->keep_out_hits;
    out->coverage = p->cov ? coverage_value(p->cov) : -1;
    if (p->pulses == 0)
        return;
    out->err_rms_um = sqrt(p->sum2 / (double)p->pulses);
    out->err_max_um = p->emax;
    int64_t rank = (int64_t)ceil(0.99 * (double)p->pulses), acc = 0;
    out->err_p99_um = p->emax; /* when the p99 lies beyond the histogram */
    for (int b = 0; b < NHIST; b++) {
        acc += p->hist[b];
        if (acc >= rank) {
            out->err_p99_um = fmin((b + 1) * HBIN, p->emax);
            break;
        }
    }
}
