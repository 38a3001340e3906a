/* evaluate.c — replaying a plan through a stage model and judging what the laser did.
 *
 * This is the planner's own account of a plan (the JSON summary of fesla-plan and the
 * benchmark's numbers for stages that are off their model). It uses only what the stage and
 * the beam would get: the commanded samples, gate and shutter. The truth model is driven with
 * the held, delayed commands; a pulse is delivered iff the gate was on at t_k - gate delay and
 * the shutter open at t_k - shutter delay; it lands where the modelled actual stage puts the
 * focus at t_k (DESIGN §4). The tests judge plans with an independent implementation.
 */
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CHUNK 1024

int fesla_plan_evaluate(fesla_plan *plan, const fesla_model *truth, int want_cov,
                        fesla_summary *out, fesla_error *err)
{
    const fesla_pattern *pat = plan_pattern(plan);
    const fesla_plan_options *o = plan_options(plan);
    if (!truth)
        truth = plan_model(plan);
    memset(out, 0, sizeof *out);
    out->coverage = -1;
    double dt = 1 / o->rate_hz;
    int hist_n = (int)ceil(fmax(o->gate_delay_s, o->shutter_open_delay_s) * o->rate_hz) + 8;

    fesla_stagesim *sim = malloc(sizeof *sim);
    if (!sim || fesla_model_check(truth, err) || fesla_stagesim_init(sim, truth, dt, o->from_um)) {
        if (sim && err && !err->field[0])
            fesla__error(err, "model.delay_us", "", "is too long for the plan rate");
        free(sim);
        return -1;
    }

    fesla_sample *buf = malloc(CHUNK * sizeof *buf);
    double(*uh)[3] = malloc(hist_n * sizeof *uh);
    uint8_t *gh = calloc(hist_n, 1), *sh = calloc(hist_n, 1);
    fesla_placement *judge = fesla_placement_new(pat, want_cov);
    if (!buf || !uh || !gh || !sh || !judge) {
        fesla__error(err, "evaluate", "", "out of memory");
        free(buf), free(uh), free(gh), free(sh), fesla_placement_free(judge), free(sim);
        return -1;
    }
    for (int i = 0; i < hist_n; i++)
        v3_copy(uh[i], o->from_um);
    for (int k = 0; k < 3; k++)
        out->min_cmd_um[k] = INFINITY, out->max_cmd_um[k] = -INFINITY;

    double prev[3][3]; /* last three actual positions, for finite-difference limits */
    int nprev = 0;
    double lastp[3] = {0};
    int64_t k = 0, last_k = -2;

    fesla_plan_rewind(plan);
    size_t got;
    while ((got = fesla_plan_read(plan, buf, CHUNK)) > 0) {
        for (size_t i = 0; i < got; i++) {
            const fesla_sample *s = &buf[i];
            int64_t n = s->n;
            int slot = (int)(n % hist_n);
            v3_copy(uh[slot], s->cmd);
            gh[slot] = s->gate;
            sh[slot] = s->shutter;
            for (int a = 0; a < 3; a++) {
                double st = o->anchor_stage_um[a] - v3_dot(&o->rotation[3 * a], s->cmd);
                out->min_cmd_um[a] = fmin(out->min_cmd_um[a], st);
                out->max_cmd_um[a] = fmax(out->max_cmd_um[a], st);
            }
            double act[3] = {sim->x[0][0], sim->x[1][0], sim->x[2][0]};
            /* limits on the modelled actual motion, by finite differences at the plan rate */
            if (nprev >= 1) {
                double v[3], acc[3], j[3];
                for (int a = 0; a < 3; a++) {
                    v[a] = (act[a] - prev[0][a]) / dt;
                    acc[a] = nprev >= 2 ? (act[a] - 2 * prev[0][a] + prev[1][a]) / (dt * dt) : 0;
                    j[a] = nprev >= 3 ? (act[a] - 3 * prev[0][a] + 3 * prev[1][a] - prev[2][a]) /
                                            (dt * dt * dt)
                                      : 0;
                }
                out->max_speed_um_s = fmax(out->max_speed_um_s, v3_norm(v));
                out->max_accel_um_s2 = fmax(out->max_accel_um_s2, v3_norm(acc));
                out->max_jerk_um_s3 = fmax(out->max_jerk_um_s3, v3_norm(j));
            }
            memmove(prev[1], prev[0], 2 * sizeof prev[0]);
            v3_copy(prev[0], act);
            if (nprev < 3)
                nprev++;

            /* pulses inside [n dt, (n+1) dt) */
            for (;;) {
                double tk = (double)k / o->rep_rate_hz;
                if (tk >= (n + 1) * dt)
                    break;
                int64_t gi = (int64_t)floor((tk - o->gate_delay_s) * o->rate_hz);
                int64_t si = (int64_t)floor((tk - o->shutter_open_delay_s) * o->rate_hz);
                bool on = gi >= 0 && si >= 0 && gi > n - hist_n && si > n - hist_n &&
                          gh[gi % hist_n] && sh[si % hist_n];
                if (on) {
                    double tau = tk - n * dt, p[3];
                    fesla_stagesim_peek(sim, s->cmd, tau, p);
                    fesla_placement_add(judge, p);
                    if (last_k == k - 1)
                        out->cut_length_um += v3_dist(p, lastp);
                    v3_copy(lastp, p);
                    last_k = k;
                    if (out->pulses == 0)
                        out->first_pulse_s = tk;
                    out->last_pulse_s = tk;
                    out->pulses++;
                }
                k++;
            }
            fesla_stagesim_step(sim, s->cmd);
            out->samples = n + 1;
        }
    }
    out->duration_s = out->samples * dt;
    fesla_placement_stats ps;
    fesla_placement_result(judge, &ps);
    out->err_rms_um = ps.err_rms_um;
    out->err_p99_um = ps.err_p99_um;
    out->err_max_um = ps.err_max_um;
    out->keep_out_hits = ps.keep_out_hits;
    out->coverage = ps.coverage;
    out->nwarnings = plan_warnings(plan, out->warnings, 8);
    /* a forced shaper or speed can make a plan that the robust gate thins out: say so */
    if (want_cov && out->coverage < 0.999 && out->nwarnings < 8)
        snprintf(out->warnings[out->nwarnings++], sizeof out->warnings[0],
                 "predicted coverage %.4f is below 0.999: the gate refused pulses that would "
                 "miss the surface; try another shaper or a lower speed",
                 out->coverage);
    fesla_plan_rewind(plan);
    free(buf), free(uh), free(gh), free(sh), fesla_placement_free(judge), free(sim);
    return 0;
}
