/* cuts.c — planning and cutting: the commands plan (observer) and cut (operator).
 *
 * Both check the pattern and the anchor here, then hand a plan request to the planner thread
 * (or take a recent plan from the cache: a repeated cut, or a cut after its dry run, starts
 * without the round trip). A cut then becomes a job for the motion thread, which runs it
 * (cut.c) and sends it back with its record; cut_done() replies, publishes the `cut` event and
 * keeps the last result for `status`. The state is struct cuts. Control thread.
 */
#include "cuts.h"
#include "feslad.h"

#include "fesla-driver-util.h"
#include "log.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct cuts {
    struct plan_cache plans; /* recent plans, so repeated cuts skip the planner */
    json_t *last_cut;
    uint32_t next_cut_id;
    const struct cut_trigger_ops *trigger; /* phase triggers (trigger.c), or NULL */
};

static const struct subsystem cuts_subsystem;

static struct cuts *state(struct daemon *d) { return subsystem_state(d, &cuts_subsystem); }

/* The planner's promise on the nominal model (docs/planner.md): a cut that ran to its end with
 * less, measured from its own trace, is incomplete. */
#define CUT_MIN_COVERAGE 0.999

static json_t *vec3(const double v[3]) { return json_pack("[fff]", v[0], v[1], v[2]); }

/* ---- arguments ---------------------------------------------------------------------------- */

static int get_pattern(const struct request *r, fesla_pattern **out)
{
    json_t *v = json_object_get(r->args, "pattern");
    if (!v)
        return arg_bad(r, "pattern", v, "required (a cut pattern, docs/patterns.md)");
    if (!json_is_object(v))
        return arg_bad(r, "pattern", v, "must be a JSON object");
    char *text = json_dumps(v, JSON_COMPACT);
    fesla_error e;
    *out = text ? fesla_pattern_parse(text, strlen(text), &e) : NULL;
    free(text);
    if (!*out) {
        char field[128];
        snprintf(field, sizeof field, "pattern.%s", e.field);
        reply_error(r, "invalid_argument", field, "%s: %s (got %s)", field, e.problem, e.value);
        return -1;
    }
    return 0;
}

static int pixel_anchor(struct daemon *d, const struct request *r, json_t *px, double anchor[3])
{
    double uv[2];
    if (arg_vector(r, px, "anchor.pixel", uv, 2))
        return -1;
    if (d->cal.um_per_pixel <= 0)
        return arg_bad(r, "anchor.pixel", px,
                       "needs a camera or [calibration] um_per_pixel to map pixels to the stage");
    if (d->in.camera && (uv[0] < 0 || uv[1] < 0 || uv[0] > d->in.camera_info.sensor_width ||
                         uv[1] > d->in.camera_info.sensor_height)) {
        char p[96];
        snprintf(p, sizeof p, "must lie on the %dx%d sensor", d->in.camera_info.sensor_width,
                 d->in.camera_info.sensor_height);
        return arg_bad(r, "anchor.pixel", px, p);
    }
    calibration_pixel_anchor(&d->cal, d->snap.stage.target_um, uv[0], uv[1], anchor);
    return 0;
}

/* {stage: [x, y, z]} or {pixel: [u, v]}, either with angle_deg (the embryo's angle for this
 * cut, instead of [calibration] embryo_angle_deg: *angle, else NAN); absent (when allowed): the
 * stage's setpoint now, i.e. the sample point under the focus. */
static int get_anchor(struct daemon *d, const struct request *r, int required, double anchor[3],
                      double *angle)
{
    json_t *a = json_object_get(r->args, "anchor");
    *angle = NAN;
    if (!a) {
        if (required)
            return arg_bad(r, "anchor", a, "required: {\"stage\": [x, y, z]} or {\"pixel\": [u, v]}");
        memcpy(anchor, d->snap.stage.target_um, 3 * sizeof *anchor);
        return 0;
    }
    json_t *st = json_object_get(a, "stage"), *px = json_object_get(a, "pixel");
    json_t *ang = json_object_get(a, "angle_deg");
    if (!json_is_object(a) || json_object_size(a) != 1u + (ang != NULL) || (!st && !px))
        return arg_bad(r, "anchor", a, "must be {\"stage\": [x, y, z]} or {\"pixel\": [u, v]}, "
                       "with angle_deg if the embryo lies otherwise than configured");
    if (ang && arg_number(r, a, "angle_deg", "anchor.angle_deg", angle, 1, -360, 360) < 0)
        return -1;
    if (st)
        return arg_vector(r, st, "anchor.stage", anchor, 3);
    return pixel_anchor(d, r, px, anchor);
}

/* ---- planning ------------------------------------------------------------------------------ */

static void plan_done(struct daemon *d, struct plan_request *q);

static void plan_options(struct daemon *d, const struct calibration *cal, const double anchor[3],
                         fesla_plan_options *o)
{
    fesla_plan_options_default(o);
    o->rate_hz = d->in.limits.servo_rate_hz;
    o->rep_rate_hz = d->in.gate_info.rep_rate_hz;
    o->gate_delay_s = d->in.gate_info.delay_s;
    o->shutter_open_delay_s = d->in.shutter_info.open_delay_s;
    o->shutter_close_delay_s = d->in.shutter_info.close_delay_s;
    memcpy(o->anchor_stage_um, anchor, sizeof o->anchor_stage_um);
    memcpy(o->rotation, cal->R, sizeof o->rotation);
    calibration_to_sample(cal, anchor, d->snap.stage.target_um, o->from_um);
    for (int k = 0; k < 3; k++) /* to the picometre: float noise must not defeat the plan cache */
        o->from_um[k] = round(o->from_um[k] * 1e6) / 1e6 + 0.0;
    o->max_samples = (int64_t)d->in.limits.max_wave;
    o->max_duration_s = d->cfg.planner.max_duration_s;
    o->shaper = (fesla_shaper)d->cfg.planner.shaper;
    o->speed = d->cfg.planner.speed;
}

static struct plan_request *plan_request_for(struct daemon *d, fesla_pattern *pat,
                                             const double anchor[3], double angle, int kind, int partial)
{
    struct plan_request *q = calloc(1, sizeof *q);
    if (!q) {
        fesla_pattern_free(pat);
        return NULL;
    }
    q->kind = kind;
    q->done = plan_done;
    q->pattern = pat;
    q->model = d->cfg.model;
    for (int k = 0; k < 3; k++) { /* the stage's own range is the one that counts */
        q->model.axis[k].min_um = d->in.limits.min_um[k];
        q->model.axis[k].max_um = d->in.limits.max_um[k];
    }
    q->cal = d->cal;
    if (!isnan(angle)) /* this embryo's own angle */
        calibration_set_embryo_angle(&q->cal, angle);
    q->safety = d->cfg.safety;
    q->shutter_line = d->in.shutter_info.external;
    plan_options(d, &q->cal, anchor, &q->opt);
    q->opt.allow_partial = partial;
    char *pj = fesla_pattern_to_json(pat);
    q->key = pj ? plan_key(q, pj) : NULL;
    free(pj);
    return q;
}

/* Send a request to the planner, or answer it from the cache at once. */
static void plan_or_reuse(struct daemon *d, struct plan_request *q)
{
    struct prepared *hit = plan_cache_find(&state(d)->plans, q->key);
    if (hit && (q->kind == PLAN_FOR_CUT || hit->summary)) {
        prepared_ref(hit);
        q->prep = hit;
        if (!q->detail) {
            q->ok = 1;
            q->cached = 1;
            plan_done(d, q);
            return;
        }
    }
    daemon_send_ptr(d->planner_sock, q);
}

static json_t *plan_facts(const struct plan_request *q)
{
    const struct prepared *p = q->prep;
    return json_pack("{sosososbsfsIsfsfsssssssfsssf}", "anchor", vec3(p->anchor), "from",
                     vec3(p->from), "start_stage", vec3(p->pos[0]), "cached", q->cached,
                     "plan_ms", q->plan_ms, "samples", (json_int_t)p->n, "duration_s",
                     p->n / p->opt.rate_hz, "first_gate_s", p->first_gate_s, "raster",
                     p->raster, "shaper", p->shaper, "outcome", p->outcome, "box_coverage",
                     p->box_coverage, "box_worst_stage", p->box_stage, "embryo_angle_deg",
                     q->cal.embryo_angle_deg);
}

static int get_detail(const struct request *r, int *detail)
{
    json_t *jd = json_object_get(r->args, "detail");
    if (json_is_string(jd) && !strcmp(json_string_value(jd), "samples"))
        *detail = 2; /* every sample too */
    else if (jd && !json_is_boolean(jd))
        return arg_bad(r, "detail", jd, "must be true, false or \"samples\"");
    else
        *detail = json_is_true(jd);
    return 0;
}

/* detail "samples" comes a page at a time: first (0) and count (SAMPLES_PAGE, at most
 * SAMPLES_PAGE_MAX), so that the reply stays under REPLY_MAX_BYTES. */
#define SAMPLES_PAGE 5000
#define SAMPLES_PAGE_MAX 20000
static int get_page(const struct request *r, int detail, int64_t *first, int64_t *count)
{
    double v[2] = {0, SAMPLES_PAGE};
    const char *names[2] = {"first", "count"};
    for (int i = 0; i < 2; i++) {
        json_t *a = json_object_get(r->args, names[i]);
        int rc = arg_number(r, r->args, names[i], names[i], &v[i], 0, i, i ? SAMPLES_PAGE_MAX : 1e12);
        if (rc < 0)
            return -1;
        if (rc && v[i] != floor(v[i]))
            return arg_bad(r, names[i], a, "must be a whole number");
        if (rc && detail != 2)
            return arg_bad(r, names[i], a, "pages the samples: only with detail \"samples\"");
    }
    *first = (int64_t)v[0], *count = (int64_t)v[1];
    return 0;
}

static void cmd_plan(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"pattern", "anchor", "detail", "first", "count",
                                        "allow_partial", NULL};
    int detail = 0, partial = 0;
    int64_t first, count;
    double anchor[3], angle;
    fesla_pattern *pat;
    if (get_detail(r, &detail) || arg_known(r, known) || get_page(r, detail, &first, &count) ||
        arg_bool(r, "allow_partial", &partial) < 0 || get_pattern(r, &pat))
        return;
    if (!d->have_snap || get_anchor(d, r, 0, anchor, &angle)) {
        if (!d->have_snap)
            reply_error(r, "busy", NULL, "plan: the instrument is still starting");
        fesla_pattern_free(pat);
        return;
    }
    struct plan_request *q = plan_request_for(d, pat, anchor, angle, PLAN_DRY_RUN, partial);
    struct pending *p = q ? pending_new(&d->pending, r, PENDING_PLAN) : NULL;
    if (!p) {
        plan_request_free(q);
        reply_error(r, "internal", NULL, "plan: out of memory");
        return;
    }
    q->detail = detail;
    q->first = first, q->count = count;
    q->token = p->token;
    plan_or_reuse(d, q);
}

static void reply_plan(struct pending *p, struct plan_request *q)
{
    struct request *r = &p->req;
    r->cmd = "plan";
    if (!q->ok) {
        reply_error(r, q->code, q->field, "%s", q->message);
        return;
    }
    json_t *res = json_deep_copy(q->prep->summary);
    if (!res)
        res = json_object();
    json_t *facts = plan_facts(q);
    json_object_update(res, facts);
    json_decref(facts);
    json_object_set_new(res, "pattern", json_loads(q->prep->pattern_json, 0, NULL));
    if (q->detail_json)
        json_object_update(res, q->detail_json);
    reply_ok(r, res);
}

static void start_cut(struct daemon *d, struct pending *p, struct plan_request *q);

/* The planner (or the cache) is back: the request is ours to free. */
static void plan_done(struct daemon *d, struct plan_request *q)
{
    struct cuts *c = state(d);
    if (c && q->ok && q->prep)
        plan_cache_put(&c->plans, q->prep);
    struct pending *p = pending_find(&d->pending, q->token);
    if (p && p->kind == PENDING_CUT_PLAN) {
        start_cut(d, p, q);
    } else if (p) {
        reply_plan(p, q);
        pending_drop(&d->pending, p);
    }
    plan_request_free(q);
}

/* ---- cuts ------------------------------------------------------------------------------------- */

/* The times of a cut, on both clocks: Unix for people, monotonic to compare with the devices. */
static void cut_times(json_t *o, const struct job *j)
{
    json_object_set_new(o, "t_start_ns", json_integer(j->t_start_unix_ns));
    json_object_set_new(o, "t_end_ns", json_integer(j->t_end_unix_ns));
    json_object_set_new(o, "t_start_monotonic_ns", json_integer(j->t_start_ns));
    json_object_set_new(o, "first_pulse_s", json_real(j->first_pulse_s));
    json_object_set_new(o, "last_pulse_s", json_real(j->last_pulse_s));
    if (j->last_pulse_ns)
        json_object_set_new(o, "last_pulse_monotonic_ns", json_integer(j->last_pulse_ns));
    if (atomic_load(&j->abort_ns))
        json_object_set_new(o, "abort_monotonic_ns", json_integer(atomic_load(&j->abort_ns)));
    json_object_set_new(o, "received_monotonic_ns", json_integer(j->received_ns));
}

/* The trace and the picker each count the delivered pulses; where they differ, by how much
 * and why (the trace ends where the recorder stopped answering). */
static void pulses_note(json_t *o, const struct job *j)
{
    if (j->pulses_counted >= 0 && j->pulses_counted != (int64_t)j->measured.pulses)
        json_object_set_new(o, "pulses_difference",
                            json_integer(j->pulses_counted - (int64_t)j->measured.pulses));
    if (j->pulses_note[0])
        json_object_set_new(o, "pulses_note", json_string(j->pulses_note));
}

static json_t *cut_json(struct job *j)
{
    const struct prepared *P = j->prep;
    json_t *o = json_pack(
        "{sIsssfsIsfsfsfsfsIsfsfsf}", "cut_id", (json_int_t)j->cut_id, "status",
        cut_status_name(j->status), "duration_s", j->executed / P->opt.rate_hz, "pulses",
        (json_int_t)j->measured.pulses, "err_p99_um", j->measured.err_p99_um, "err_max_um",
        j->measured.err_max_um, "err_rms_um", j->measured.err_rms_um, "coverage",
        j->measured.coverage, "keep_out_hits", (json_int_t)j->measured.keep_out_hits, "t_start",
        j->t_start_unix_ns * 1e-9, "t_end", j->t_end_unix_ns * 1e-9, "latency_ms",
        j->t_start_ns ? (j->t_start_ns - j->received_ns) * 1e-6 : -1.0);
    if (!o)
        return json_object();
    if (j->reason[0])
        json_object_set_new(o, "reason", json_string(j->reason));
    if (j->pulses_counted >= 0)
        json_object_set_new(o, "pulses_counted", json_integer(j->pulses_counted));
    pulses_note(o, j);
    cut_times(o, j);
    json_object_set_new(o, "anchor", vec3(P->anchor));
    json_object_set_new(o, "model_check", model_check_json(&j->check));
    json_object_set_new(o, "pattern", json_loads(P->pattern_json, 0, NULL));
    json_object_set_new(o, "planned",
                        json_pack("{sfsIsfssss}", "duration_s", P->n / P->opt.rate_hz, "samples",
                                  (json_int_t)P->n, "first_gate_s", P->first_gate_s, "raster",
                                  P->raster, "shaper", P->shaper));
    return o;
}

/* The cut is back from the motion thread with its record. */
static void cut_done(struct daemon *d, struct job *j)
{
    struct pending *p = pending_find(&d->pending, j->token);
    json_t *res = cut_json(j);
    if (p && p->extra)
        json_object_update(json_object_get(res, "planned"), p->extra);
    if (p && p->trigger && state(d) && state(d)->trigger)
        state(d)->trigger->report(d, p->trigger, j, res);
    log_info("cut %u %s: %lld pulses, p99 %.3f um, coverage %.4f%s%s", j->cut_id,
             cut_status_name(j->status), (long long)j->measured.pulses, j->measured.err_p99_um,
             j->measured.coverage, j->reason[0] ? ": " : "", j->reason);
    publish(d, "cut", json_deep_copy(res));
    struct cuts *c = state(d);
    if (c) {
        json_decref(c->last_cut);
        c->last_cut = json_incref(res);
    }
    if (p && !p->replied) {
        p->req.cmd = "cut";
        reply_ok(&p->req, json_incref(res));
    }
    json_decref(res);
    if (p)
        pending_drop(&d->pending, p);
    if (j->fault && !d->sup.fault)
        supervisor_fault(d, FESLA_E_STATE, j->reason);
}

static void cut_started(void *ctx, struct daemon *d, const struct job *j)
{
    (void)ctx;
    if (j->kind != JOB_CUT)
        return;
    publish(d, "cut", json_pack("{sIsssfsf}", "cut_id", (json_int_t)j->cut_id, "status",
                                "running", "t_start", j->t_start_unix_ns * 1e-9, "latency_ms",
                                (j->t_start_ns - j->received_ns) * 1e-6));
}

static const struct job_listener started_listener = {.started = cut_started};

void cuts_set_trigger(struct daemon *d, const struct cut_trigger_ops *ops)
{
    struct cuts *c = state(d);
    if (c)
        c->trigger = ops;
}

/* The anchor, or with a trigger the one it predicts (and its handle in *trig). A trigger
 * takes the anchor's place, but the embryo still lies at its angle: anchor {angle_deg} alone
 * goes with it. */
static int cut_anchor(struct daemon *d, struct request *r, double anchor[3], double *angle,
                      void **trig)
{
    const json_t *t = json_object_get(r->args, "trigger");
    json_t *a = json_object_get(r->args, "anchor");
    *trig = NULL;
    *angle = NAN;
    if (!t)
        return get_anchor(d, r, 1, anchor, angle);
    const struct cut_trigger_ops *ops = state(d)->trigger;
    if (!ops)
        return arg_bad(r, "trigger", t, "phase triggers are not available");
    if (a && (!json_is_object(a) || json_object_size(a) != 1 || !json_object_get(a, "angle_deg")))
        return arg_bad(r, "anchor", a, "with a trigger only {\"angle_deg\": A}: the cut is "
                       "anchored on the centrosome where it will be");
    if (a && arg_number(r, a, "angle_deg", "anchor.angle_deg", angle, 1, -360, 360) < 0)
        return -1;
    *trig = ops->begin(d, r, t, anchor);
    return *trig ? 0 : -1;
}

static void cmd_cut(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"pattern", "anchor", "wait", "allow_partial", "trigger", NULL};
    int wait = 1, partial = 0;
    double anchor[3];
    fesla_pattern *pat = NULL;
    if (arg_known(r, known) || arg_bool(r, "wait", &wait) < 0 ||
        arg_bool(r, "allow_partial", &partial) < 0)
        return;
    if (!r->dry && supervisor_refuse_busy_or_fault(d, r))
        return;
    if (!r->dry && !d->sup.armed_until_ns) {
        reply_error(r, "not_armed", NULL, "cut: the laser is not armed (arm {seconds} first)");
        return;
    }
    if (!r->dry && d->model_drift[0] && d->cfg.planner.on_drift == 1) {
        reply_error(r, "model_drift", NULL,
                    "cut: refused ([planner] on_drift = refuse): %s; run stage.identify", d->model_drift);
        return;
    }
    if (get_pattern(r, &pat))
        return;
    void *trig;
    double angle;
    if (cut_anchor(d, r, anchor, &angle, &trig)) {
        fesla_pattern_free(pat);
        return;
    }
    struct plan_request *q = plan_request_for(d, pat, anchor, angle, PLAN_FOR_CUT, partial);
    /* a dry cut is planned exactly as the real one (and so cached for it), then only reported */
    struct pending *p = q ? pending_new(&d->pending, r, r->dry ? PENDING_PLAN : PENDING_CUT_PLAN) : NULL;
    if (!p) {
        plan_request_free(q);
        reply_error(r, "internal", NULL, "cut: out of memory");
        return;
    }
    p->wait = wait;
    p->cut_id = ++state(d)->next_cut_id;
    q->token = p->token;
    if (trig) {
        p->trigger = trig;
        state(d)->trigger->bind(trig, p->token);
    }
    supervisor_publish_state(d, NULL);
    plan_or_reuse(d, q);
}

/* May the cut still start, with need seconds of arming left? Replies and returns -1 if not. */
static int allowed(struct daemon *d, struct pending *p, double need)
{
    struct request *r = &p->req;
    if (p->aborted || d->sup.fault || !d->sup.armed_until_ns) {
        if (d->sup.fault)
            reply_error(r, "fault", NULL, "cut: refused in fault (%s)", d->sup.fault_msg);
        else if (!d->sup.armed_until_ns && p->aborted != ABORT_CLIENT)
            reply_error(r, "not_armed", NULL, "cut: %s while the cut was being planned",
                        p->aborted == ABORT_EXPIRED ? "arming expired" : "disarmed");
        else
            reply_ok(r, json_pack("{sIssss}", "cut_id", (json_int_t)p->cut_id, "status",
                                  "aborted", "reason", "aborted before it started"));
        return -1;
    }
    double left = supervisor_arm_remaining(d);
    if (left < need) {
        reply_error(r, "not_armed", NULL,
                    "cut: arming ends in %.3f s but the cut needs %.3f s; arm for longer", left,
                    need);
        return -1;
    }
    return 0;
}

/* Still allowed now that the plan is back? Replies and returns -1 if not. */
static int still_allowed(struct daemon *d, struct pending *p, const struct plan_request *q)
{
    if (!q->ok) {
        reply_error(&p->req, q->code, q->field, "%s", q->message);
        return -1;
    }
    return allowed(d, p, q->prep->n / q->prep->opt.rate_hz + 0.05);
}

int cuts_check_held(struct daemon *d, uint64_t token, double need_s)
{
    struct pending *p = pending_find(&d->pending, token);
    if (!p)
        return -1;
    p->req.cmd = "cut";
    if (allowed(d, p, need_s)) {
        pending_drop(&d->pending, p);
        return -1;
    }
    return 0;
}

static void launch(struct daemon *d, struct pending *p, struct prepared *P, json_t *facts,
                   int64_t start_at, int64_t start_by);

/* The planner is back with a plan for a cut: run it if nothing changed meanwhile (a cut with a
 * trigger goes to the trigger, which launches it when the phase comes). */
static void start_cut(struct daemon *d, struct pending *p, struct plan_request *q)
{
    struct request *r = &p->req;
    r->cmd = "cut";
    if (still_allowed(d, p, q)) {
        pending_drop(&d->pending, p);
        return;
    }
    log_debug("cut %u: planned %.3f ms after the request (plan %.3f ms%s)", p->cut_id,
              (fesla_now_ns() - r->received_ns) * 1e-6, q->plan_ms, q->cached ? ", cached" : "");
    if (p->trigger) {
        if (state(d)->trigger->schedule(d, p->trigger, q->prep, plan_facts(q)))
            pending_drop(&d->pending, p);
        return;
    }
    launch(d, p, q->prep, plan_facts(q), 0, 0);
}

void cuts_launch(struct daemon *d, uint64_t token, struct prepared *P, json_t *facts,
                 int64_t start_at_ns, int64_t start_by_ns)
{
    struct pending *p = pending_find(&d->pending, token);
    if (!p) {
        json_decref(facts);
        return;
    }
    launch(d, p, P, facts, start_at_ns, start_by_ns);
}

static void launch(struct daemon *d, struct pending *p, struct prepared *P, json_t *facts,
                   int64_t start_at, int64_t start_by)
{
    struct request *r = &p->req;
    struct job *j = calloc(1, sizeof *j);
    if (!j) {
        reply_error(r, "internal", NULL, "cut: out of memory");
        json_decref(facts);
        pending_drop(&d->pending, p);
        return;
    }
    j->kind = JOB_CUT;
    j->token = p->token;
    j->complete = cut_done;
    atomic_init(&j->abort, ABORT_NONE);
    atomic_init(&j->abort_ns, 0);
    atomic_init(&j->abort_from_ns, 0);
    atomic_init(&j->pulses_so_far, 0);
    j->prep = P;
    prepared_ref(j->prep);
    j->cut_id = p->cut_id;
    j->received_ns = r->received_ns;
    j->follow_tol_um = d->cfg.safety.following_tolerance_um;
    j->start_at_ns = start_at, j->start_by_ns = start_by;
    /* a partial plan (allow_partial) promised less: its outcome says so, not the cut's status */
    j->min_coverage = strcmp(P->outcome, "partial") ? CUT_MIN_COVERAGE : 0;
    p->kind = PENDING_JOB;
    json_decref(p->extra);
    p->extra = facts;
    jobs_submit(d, j);
    if (!p->wait) {
        json_t *res = json_pack("{sIss}", "cut_id", (json_int_t)p->cut_id, "status", "running");
        json_object_set(res, "planned", p->extra);
        reply_ok(r, res);
        p->replied = 1;
    }
    supervisor_publish_state(d, NULL);
}

/* ---- the subsystem ------------------------------------------------------------------------- */

static void cuts_status(struct daemon *d, void *st, json_t *o)
{
    struct cuts *c = st;
    json_t *cut = json_null();
    if (d->job && d->job->kind == JOB_CUT)
        cut = json_pack("{sIss}", "cut_id", (json_int_t)d->job->cut_id, "status", "running");
    struct pending *p = pending_of_kind(&d->pending, PENDING_CUT_PLAN);
    if (p) {
        json_decref(cut);
        cut = json_pack("{sIss}", "cut_id", (json_int_t)p->cut_id, "status", "planning");
    }
    json_object_set_new(o, "cut", cut);
    /* the last cut in brief (the whole record came with its reply and its event) */
    json_t *lc = json_null();
    if (c->last_cut) {
        lc = json_object();
        static const char *keep[] = {"cut_id", "status", "reason", "pulses", "err_p99_um",
                                     "coverage", "duration_s", "t_end"};
        for (size_t i = 0; i < sizeof keep / sizeof keep[0]; i++) {
            json_t *v = json_object_get(c->last_cut, keep[i]);
            if (v)
                json_object_set(lc, keep[i], v);
        }
    }
    json_object_set_new(o, "last_cut", lc);
    json_object_set_new(o, "plan_cache", plan_cache_json(&c->plans));
}

static int cuts_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct cuts *c = calloc(1, sizeof *c);
    if (!c) {
        snprintf(err, n, "cuts: out of memory");
        return -1;
    }
    jobs_listen(d, &started_listener);
    *st = c;
    return 0;
}

static void cuts_stop(struct daemon *d, void *st)
{
    struct cuts *c = st;
    jobs_unlisten(d, &started_listener);
    plan_cache_free(&c->plans);
    json_decref(c->last_cut);
    free(c);
}

static const struct command commands[] = {
    {"plan", ROLE_OBSERVER, cmd_plan}, /* a dry run: the plan and its predicted accuracy */
    {"cut", ROLE_OPERATOR, cmd_cut},   /* plan and execute a cut */
    {NULL, 0, NULL},
};

static const struct subsystem cuts_subsystem = {
    .name = "cuts",
    .order = 20,
    .commands = commands,
    .start = cuts_start,
    .status = cuts_status,
    .stop = cuts_stop,
};
FESLAD_SUBSYSTEM(cuts_subsystem)
