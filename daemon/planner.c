/* planner.c — the planner thread (see planner.h). */
#include "planner.h"

#include <stdbool.h>

#include "clock.h"
#include "delivery.h"
#include "log.h"

#include <math.h>
#include <stdarg.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define CACHE 8
/* What the cache may hold in all, the newest plan included (49 bytes a sample: setpoints,
 * prediction, lines): about 50 MB. A plan larger than this on its own is kept alone. */
#define CACHE_SAMPLES 1000000
#define PATH_POINTS 4000
#define DETAIL_PULSES 20000

struct planner {
    pthread_t thread;
    void *zctx, *sock; /* the planner's end of the PAIR, connected before the thread runs */
    char endpoint[64];
};

void prepared_ref(struct prepared *p) { atomic_fetch_add(&p->refs, 1); }

void prepared_unref(struct prepared *p)
{
    if (!p || atomic_fetch_sub(&p->refs, 1) != 1)
        return;
    free(p->key);
    fesla_pattern_free(p->pattern);
    free(p->pattern_json);
    free(p->pos);
    free(p->pred);
    free(p->lines);
    json_decref(p->summary);
    free(p);
}

void plan_request_free(struct plan_request *r)
{
    if (!r)
        return;
    free(r->key);
    fesla_pattern_free(r->pattern);
    prepared_unref(r->prep);
    json_decref(r->detail_json);
    free(r);
}

static double ms_since(int64_t t0) { return (fesla_now_ns() - t0) * 1e-6; }

static void fail(struct plan_request *r, const char *code, const char *field, const char *fmt,
                 ...) __attribute__((format(printf, 4, 5)));
static void fail(struct plan_request *r, const char *code, const char *field, const char *fmt, ...)
{
    r->ok = 0;
    snprintf(r->code, sizeof r->code, "%s", code);
    snprintf(r->field, sizeof r->field, "%s", field);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(r->message, sizeof r->message, fmt, ap);
    va_end(ap);
}

/* Everything a plan depends on, as text: equal keys, equal plans. */
char *plan_key(const struct plan_request *r, const char *pattern_json)
{
    const fesla_plan_options *o = &r->opt;
    const fesla_model *m = &r->model;
    char opts[1400];
    int k = snprintf(opts, sizeof opts,
                     "|a%.9g,%.9g,%.9g|f%.9g,%.9g,%.9g|r%.9g,%.9g|d%.9g,%.9g,%.9g|t%.9g|b%lld,%.9g"
                     "|s%d,%.9g,%d|l%d|m%s,%d,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g,%.9g",
                     o->anchor_stage_um[0], o->anchor_stage_um[1], o->anchor_stage_um[2],
                     o->from_um[0], o->from_um[1], o->from_um[2], o->rate_hz, o->rep_rate_hz,
                     o->gate_delay_s, o->shutter_open_delay_s, o->shutter_close_delay_s,
                     o->tolerance_um, (long long)o->max_samples, o->max_duration_s, o->shaper,
                     o->speed, o->allow_partial, r->shutter_line, m->name, m->delay_samples, m->v_max_um_s,
                     m->a_max_um_s2, m->j_max_um_s3, m->f_rel_lo, m->f_rel_hi, m->zeta_rel_lo,
                     m->zeta_rel_hi);
    for (int i = 0; i < 9 && k < (int)sizeof opts; i++)
        k += snprintf(opts + k, sizeof opts - k, ",%.9g", o->rotation[i]);
    for (int a = 0; a < 3 && k < (int)sizeof opts; a++)
        k += snprintf(opts + k, sizeof opts - k, ",%.9g,%.9g,%.9g,%.9g", m->axis[a].f_hz,
                      m->axis[a].zeta, m->axis[a].min_um, m->axis[a].max_um);
    /* the whole model (its box, gains and delays included) is part of what a plan depends on */
    char *mj = fesla_model_to_json(m);
    if (!mj)
        return NULL;
    size_t len = strlen(pattern_json) + strlen(opts) + strlen(mj) + 1;
    char *key = malloc(len);
    if (key)
        snprintf(key, len, "%s%s%s", pattern_json, opts, mj);
    free(mj);
    return key;
}

struct prepared *plan_cache_find(struct plan_cache *c, const char *key)
{
    for (int i = 0; key && i < CACHE; i++)
        if (c->slot[i] && !strcmp(c->slot[i]->key, key)) {
            struct prepared *hit = c->slot[i];
            memmove(&c->slot[1], &c->slot[0], i * sizeof c->slot[0]); /* to the front */
            c->slot[0] = hit;
            return hit;
        }
    return NULL;
}

void plan_cache_put(struct plan_cache *c, struct prepared *prep)
{
    for (int i = 0; i < CACHE; i++)
        if (c->slot[i] == prep)
            return;
    prepared_ref(prep);
    prepared_unref(c->slot[CACHE - 1]);
    memmove(&c->slot[1], &c->slot[0], (CACHE - 1) * sizeof c->slot[0]);
    c->slot[0] = prep;
    size_t total = 0;
    for (int i = 0; i < CACHE; i++) {
        if (!c->slot[i])
            continue;
        total += c->slot[i]->n;
        if (i > 0 && total > CACHE_SAMPLES) { /* the oldest go first */
            prepared_unref(c->slot[i]);
            c->slot[i] = NULL;
        }
    }
}

json_t *plan_cache_json(const struct plan_cache *c)
{
    size_t plans = 0, samples = 0;
    for (int i = 0; i < CACHE; i++)
        if (c->slot[i])
            plans++, samples += c->slot[i]->n;
    return json_pack("{sIsIsIsI}", "plans", (json_int_t)plans, "samples", (json_int_t)samples,
                     "max_plans", (json_int_t)CACHE, "max_samples", (json_int_t)CACHE_SAMPLES);
}

void plan_cache_free(struct plan_cache *c)
{
    for (int i = 0; i < CACHE; i++)
        prepared_unref(c->slot[i]);
    memset(c, 0, sizeof *c);
}

/* The laser must never dwell: a stretch of gate-on samples over which the predicted focus
 * moves less than dwell_speed x dwell_ms is refused before anything moves. */
static int dwell_check(const struct prepared *pp, const struct safety_cfg *s, double *at_s,
                       double *moved_um)
{
    size_t w = (size_t)ceil(s->dwell_ms * 1e-3 * pp->opt.rate_hz);
    if (w < 1)
        w = 1;
    double need = s->dwell_speed_um_s * s->dwell_ms * 1e-3;
    size_t run = 0;
    for (size_t i = 0; i < pp->n; i++) {
        run = pp->lines[i] & FESLA_LINE_GATE ? run + 1 : 0;
        if (run > w) {
            double d = 0;
            for (int k = 0; k < 3; k++)
                d += (pp->pred[i][k] - pp->pred[i - w][k]) * (pp->pred[i][k] - pp->pred[i - w][k]);
            if (sqrt(d) < need) {
                *at_s = i / pp->opt.rate_hz;
                *moved_um = sqrt(d);
                return -1;
            }
        }
    }
    return 0;
}

static json_t *summary_json(fesla_plan *plan, const struct prepared *pp)
{
    fesla_summary s;
    fesla_error e;
    if (fesla_plan_evaluate(plan, NULL, 1, &s, &e))
        return NULL;
    json_t *w = json_array();
    for (int i = 0; i < s.nwarnings; i++)
        json_array_append_new(w, json_string(s.warnings[i]));
    return json_pack("{sfsfsfsIsIsfsfsfsfsfsfs{sfsfsfsf}sIsssssosfsf}", "duration_s",
                     s.duration_s, "rate_hz", pp->opt.rate_hz, "rep_rate_hz", pp->opt.rep_rate_hz,
                     "samples", (json_int_t)s.samples, "pulses", (json_int_t)s.pulses,
                     "cut_length_um", s.cut_length_um, "max_speed_um_s", s.max_speed_um_s,
                     "max_accel_um_s2", s.max_accel_um_s2, "max_jerk_um_s3", s.max_jerk_um_s3,
                     "first_pulse_s", s.first_pulse_s, "last_pulse_s", s.last_pulse_s,
                     "predicted", "err_rms_um", s.err_rms_um, "err_p99_um", s.err_p99_um,
                     "err_max_um", s.err_max_um, "coverage", s.coverage, "keep_out_hits",
                     (json_int_t)s.keep_out_hits, "raster", pp->raster, "shaper", pp->shaper,
                     "warnings", w, "tolerance_um", pp->tolerance_um, "first_gate_s",
                     pp->first_gate_s);
}

/* Complete or partial, and the coverage verified over the model's box (fesla_plan_box). */
static json_t *box_json(fesla_plan *plan)
{
    const fesla_box_result *b = fesla_plan_box(plan);
    json_t *parts = json_array();
    for (int i = 0; i < fesla_pattern_parts(fesla_plan_pattern(plan)); i++)
        json_array_append_new(parts, json_real(fesla_plan_part_coverage(plan, i)));
    return json_pack("{sfsfsssisisfsIso}", "worst", b->coverage, "nominal", b->coverage_nominal,
                     "worst_stage", b->worst_stage, "worst_part", b->worst_part, "stages",
                     b->stages, "p99_um", b->p99_um, "keep_out_hits",
                     (json_int_t)b->keep_out_hits, "parts", parts);
}

static void add_pulse(void *ctx, double t, const double p[3], double e)
{
    (void)t, (void)e;
    json_t *a = ctx;
    if (json_array_size(a) < DETAIL_PULSES)
        json_array_append_new(a, json_pack("[fff]", p[0], p[1], p[2]));
}

/* Samples [first, first + count) of the plan (commanded focus, sample frame, and the lines),
 * with where the next page starts (null after the last): a reply stays bounded however long
 * the plan. */
static json_t *samples_page(const struct plan_request *r, const struct prepared *pp)
{
    size_t first = (size_t)r->first < pp->n ? (size_t)r->first : pp->n;
    size_t end = pp->n - first > (size_t)r->count ? first + (size_t)r->count : pp->n;
    json_t *cmd = json_array();
    char *gate = malloc(end - first + 1), *shut = malloc(end - first + 1);
    for (size_t i = first; gate && shut && i < end; i++) {
        double p[3];
        calibration_to_sample(&pp->cal, pp->anchor, pp->pos[i], p);
        json_array_append_new(cmd, json_pack("[fff]", p[0], p[1], p[2]));
        gate[i - first] = pp->lines[i] & FESLA_LINE_GATE ? '1' : '0';
        shut[i - first] = pp->lines[i] & FESLA_LINE_SHUTTER ? '1' : '0';
    }
    json_t *page = NULL;
    if (gate && shut) {
        gate[end - first] = shut[end - first] = 0;
        page = json_pack("{sfsIsIsIsosososs}", "rate_hz", pp->opt.rate_hz, "first", (json_int_t)first,
                         "count", (json_int_t)(end - first), "total", (json_int_t)pp->n, "next",
                         end < pp->n ? json_integer((json_int_t)end) : json_null(), "cmd", cmd,
                         "gate", json_string(gate), "shutter", shut);
    } else {
        json_decref(cmd);
    }
    free(gate), free(shut);
    return page ? page : json_null();
}

/* The path (predicted focus, sample frame) and the pulses the prediction delivers. */
static json_t *detail_json(const struct plan_request *r, const struct prepared *pp)
{
    json_t *path = json_array(), *pulses = json_array();
    size_t step = pp->n > PATH_POINTS ? (pp->n + PATH_POINTS - 1) / PATH_POINTS : 1;
    for (size_t i = 0; i < pp->n; i += step) {
        double p[3];
        calibration_to_sample(&pp->cal, pp->anchor, pp->pred[i], p);
        json_array_append_new(path, json_pack("[fffb]", p[0], p[1], p[2],
                                              (pp->lines[i] & FESLA_LINE_GATE) != 0));
    }
    struct delivery_rules rules = {pp->opt.rate_hz, pp->opt.rep_rate_hz, pp->opt.gate_delay_s,
                                   pp->opt.shutter_open_delay_s, pp->opt.shutter_close_delay_s,
                                   r->shutter_line, -1, 1e30, 1e30};
    struct delivery d;
    if (delivery_init(&d, &rules, pp->pattern, &pp->cal, pp->anchor, 0) == 0) {
        d.on_pulse = add_pulse;
        d.ctx = pulses;
        struct fesla_trace_sample s[256];
        for (size_t i = 0; i < pp->n;) {
            size_t k = 0;
            for (; k < 256 && i < pp->n; k++, i++) {
                s[k].n = (int64_t)i;
                memcpy(s[k].act_um, pp->pred[i], sizeof s[k].act_um);
                memcpy(s[k].cmd_um, pp->pos[i], sizeof s[k].cmd_um);
                s[k].lines = pp->lines[i];
            }
            delivery_feed(&d, s, k);
        }
        delivery_free(&d);
    }
    json_t *out = json_pack("{soso}", "path", path, "pulse_positions", pulses);
    if (r->detail == 2) /* every sample, a page at a time: fesla-plan's csv */
        json_object_set_new(out, "samples", samples_page(r, pp));
    return out;
}

/* The library's refusal as an API error: unplannable (valid, but no plan keeps the guarantee
 * over the model's box) or invalid_argument, the field relative to the request's pattern. */
static void plan_failed(struct plan_request *r, const fesla_error *e)
{
    bool own = !strncmp(e->field, "pattern", 7) && (e->field[7] == 0 || e->field[7] == '.');
    char field[sizeof r->field];
    snprintf(field, sizeof field, "%s%.100s", own ? "" : "pattern.", e->field);
    if (e->code == FESLA_ERROR_NOMEM || !strcmp(e->field, "plan"))
        fail(r, "internal", "", "planner: %s", e->problem);
    else
        fail(r, e->code == FESLA_ERROR_UNPLANNABLE ? "unplannable" : "invalid_argument", field,
             "%s: %s (got %s)", field, e->problem, e->value);
}

static void plan_one(struct plan_request *r)
{
    int64_t t0 = fesla_now_ns();
    if (r->prep) { /* the control thread had it: only the detail is wanted */
        r->ok = 1;
        r->cached = 1;
        if (r->detail)
            r->detail_json = detail_json(r, r->prep);
        r->plan_ms = ms_since(t0);
        return;
    }
    char *pj = fesla_pattern_to_json(r->pattern);
    char *key = r->key ? strdup(r->key) : pj ? plan_key(r, pj) : NULL;
    if (!pj || !key) {
        free(pj);
        free(key);
        fail(r, "internal", "", "out of memory");
        return;
    }
    fesla_error e;
    fesla_plan *plan = fesla_plan_create(r->pattern, &r->model, &r->opt, &e);
    if (!plan) {
        free(pj);
        free(key);
        plan_failed(r, &e);
        return;
    }
    struct prepared *pp = calloc(1, sizeof *pp);
    size_t n = (size_t)fesla_plan_samples(plan);
    if (pp) {
        atomic_init(&pp->refs, 1);
        pp->pos = malloc(n * sizeof *pp->pos);
        pp->pred = malloc(n * sizeof *pp->pred);
        pp->lines = malloc(n);
        pp->pattern = fesla_pattern_parse(pj, strlen(pj), &e);
    }
    if (!pp || !pp->pos || !pp->pred || !pp->lines || !pp->pattern) {
        free(pj);
        free(key);
        if (pp)
            prepared_unref(pp);
        fesla_plan_free(plan);
        fail(r, "internal", "", "out of memory for a plan of %zu samples", n);
        return;
    }
    pp->key = key;
    pp->pattern_json = pj;
    pp->opt = r->opt;
    pp->cal = r->cal;
    pp->model = r->model;
    memcpy(pp->anchor, r->opt.anchor_stage_um, sizeof pp->anchor);
    memcpy(pp->from, r->opt.from_um, sizeof pp->from);
    pp->tolerance_um = fesla_pattern_tolerance(pp->pattern);
    snprintf(pp->raster, sizeof pp->raster, "%s", fesla_plan_raster(plan));
    snprintf(pp->shaper, sizeof pp->shaper, "%s", fesla_plan_shaper_name(plan));
    const fesla_box_result *box = fesla_plan_box(plan);
    snprintf(pp->outcome, sizeof pp->outcome, "%s", fesla_plan_outcome(plan));
    snprintf(pp->box_stage, sizeof pp->box_stage, "%s", box->worst_stage);
    pp->box_coverage = box->coverage;
    pp->first_gate_s = pp->last_gate_s = -1;
    fesla_sample buf[1024];
    size_t got, i = 0;
    while ((got = fesla_plan_read(plan, buf, 1024)) > 0)
        for (size_t k = 0; k < got && i < n; k++, i++) {
            calibration_to_stage(&pp->cal, pp->anchor, buf[k].cmd, pp->pos[i]);
            calibration_to_stage(&pp->cal, pp->anchor, buf[k].act, pp->pred[i]);
            /* the shutter line follows the plan's shutter windows; a shutter driven by calls
             * is not wired to it and ignores it */
            pp->lines[i] = (buf[k].gate ? FESLA_LINE_GATE : 0) | (buf[k].shutter ? FESLA_LINE_SHUTTER : 0);
            if (buf[k].gate) {
                pp->gated++;
                if (pp->first_gate_s < 0)
                    pp->first_gate_s = i / r->opt.rate_hz;
                pp->last_gate_s = i / r->opt.rate_hz;
            }
        }
    pp->n = i;
    double at, moved;
    if (dwell_check(pp, &r->safety, &at, &moved)) {
        fail(r, "invalid_argument", "pattern",
             "pattern: the laser would dwell: the focus moves %.3g um in %.3g ms with the gate on "
             "at t = %.4f s ([safety] dwell_speed_um_s = %g)",
             moved, r->safety.dwell_ms, at, r->safety.dwell_speed_um_s);
        prepared_unref(pp);
        fesla_plan_free(plan);
        return;
    }
    if (r->kind == PLAN_DRY_RUN && (pp->summary = summary_json(plan, pp)))
        json_object_set_new(pp->summary, "box", box_json(plan));
    fesla_plan_free(plan);
    r->prep = pp;
    r->ok = 1;
    if (r->detail)
        r->detail_json = detail_json(r, pp);
    r->plan_ms = ms_since(t0);
}

static void *planner_main(void *arg)
{
    struct planner *pl = arg;
    void *s = pl->sock;
    for (;;) {
        struct plan_request *r = NULL;
        if (zmq_recv(s, &r, sizeof r, 0) != (int)sizeof r)
            continue;
        if (!r)
            break;
        plan_one(r);
        zmq_send(s, &r, sizeof r, 0);
    }
    zmq_close(s);
    return NULL;
}

struct planner *planner_start(void *zctx, const char *endpoint)
{
    struct planner *pl = calloc(1, sizeof *pl);
    if (!pl)
        return NULL;
    pl->zctx = zctx;
    snprintf(pl->endpoint, sizeof pl->endpoint, "%s", endpoint);
    pl->sock = zmq_socket(zctx, ZMQ_PAIR);
    zmq_connect(pl->sock, endpoint);
    if (pthread_create(&pl->thread, NULL, planner_main, pl)) {
        zmq_close(pl->sock);
        free(pl);
        return NULL;
    }
    return pl;
}

void planner_stop(struct planner *pl)
{
    if (!pl)
        return;
    pthread_join(pl->thread, NULL);
    free(pl);
}
