/* api.c — the commands of API v1 (DESIGN §7), one function each, in the order of the table
 * at the bottom. Every argument is checked here, on the control thread, before anything is
 * planned or moved; an error names the argument and quotes the value.
 */
#include "feslad.h"

#include "fesla-driver-util.h"
#include "log.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

#ifndef FESLA_VERSION
#define FESLA_VERSION "0"
#endif

/* ---- arguments ---------------------------------------------------------------------------- */

char *api_quote(const json_t *v, char *buf, size_t n)
{
    char *t = v ? json_dumps(v, JSON_COMPACT | JSON_ENCODE_ANY) : NULL;
    snprintf(buf, n, "%.80s%s", t ? t : "nothing", t && strlen(t) > 80 ? "..." : "");
    free(t);
    return buf;
}

int api_bad_arg(struct daemon *d, const struct request *r, const char *field, const json_t *v,
                   const char *problem)
{
    char q[96];
    reply_error(d, r, "invalid_argument", field, "%s: %s (got %s)", field, problem,
                api_quote(v, q, sizeof q));
    return -1;
}

int api_known_args(struct daemon *d, const struct request *r, const char *const *known)
{
    const char *key;
    json_t *v;
    json_object_foreach(r->args, key, v)
    {
        int ok = 0;
        for (int i = 0; known[i] && !ok; i++)
            ok = !strcmp(key, known[i]);
        if (!ok) {
            char list[200] = "";
            for (int i = 0; known[i]; i++)
                snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", i ? ", " : "",
                         known[i]);
            char q[96];
            reply_error(d, r, "invalid_argument", key, "%s: unknown argument of %s (known: %s; got %s)",
                        key, r->cmd, list[0] ? list : "none", api_quote(v, q, sizeof q));
            return -1;
        }
    }
    return 0;
}

int api_get_number(struct daemon *d, const struct request *r, const json_t *obj,
                      const char *name, const char *field, double *out, int required, double lo,
                      double hi)
{
    json_t *v = json_object_get(obj, name);
    if (!v) {
        if (!required)
            return 0;
        return api_bad_arg(d, r, field, v, "required");
    }
    if (!json_is_number(v) || !isfinite(json_number_value(v)))
        return api_bad_arg(d, r, field, v, "must be a number");
    double x = json_number_value(v);
    if (x < lo || x > hi) {
        char p[80];
        snprintf(p, sizeof p, "must be in [%g, %g]", lo, hi);
        return api_bad_arg(d, r, field, v, p);
    }
    *out = x;
    return 1;
}

int api_get_bool(struct daemon *d, const struct request *r, const char *name, int *out)
{
    json_t *v = json_object_get(r->args, name);
    if (!v)
        return 0;
    if (!json_is_boolean(v))
        return api_bad_arg(d, r, name, v, "must be true or false");
    *out = json_is_true(v);
    return 1;
}

int api_get_vector(struct daemon *d, const struct request *r, const json_t *v, const char *field,
                      double *out, size_t n)
{
    char p[64];
    snprintf(p, sizeof p, "must be an array of %zu numbers", n);
    if (!json_is_array(v) || json_array_size(v) != n)
        return api_bad_arg(d, r, field, v, p);
    for (size_t i = 0; i < n; i++) {
        json_t *x = json_array_get(v, i);
        if (!json_is_number(x) || !isfinite(json_number_value(x)))
            return api_bad_arg(d, r, field, v, p);
        out[i] = json_number_value(x);
    }
    return 0;
}

static int get_pattern(struct daemon *d, const struct request *r, fesla_pattern **out)
{
    json_t *v = json_object_get(r->args, "pattern");
    if (!v)
        return api_bad_arg(d, r, "pattern", v, "required (a cut pattern, DESIGN section 3)");
    if (!json_is_object(v))
        return api_bad_arg(d, r, "pattern", v, "must be a JSON object");
    char *text = json_dumps(v, JSON_COMPACT);
    fesla_error e;
    *out = text ? fesla_pattern_parse(text, strlen(text), &e) : NULL;
    free(text);
    if (!*out) {
        char field[128];
        snprintf(field, sizeof field, "pattern.%s", e.field);
        reply_error(d, r, "invalid_argument", field, "%s: %s (got %s)", field, e.problem, e.value);
        return -1;
    }
    return 0;
}

/* {stage: [x, y, z]} or {pixel: [u, v]}; absent (when allowed): the stage's setpoint now, i.e.
 * the sample point under the focus. */
static int get_anchor(struct daemon *d, const struct request *r, int required, double anchor[3])
{
    json_t *a = json_object_get(r->args, "anchor");
    if (!a) {
        if (required)
            return api_bad_arg(d, r, "anchor", a, "required: {\"stage\": [x, y, z]} or {\"pixel\": [u, v]}");
        memcpy(anchor, d->snap.stage.target_um, 3 * sizeof *anchor);
        return 0;
    }
    json_t *st = json_object_get(a, "stage"), *px = json_object_get(a, "pixel");
    if (!json_is_object(a) || json_object_size(a) != 1 || (!st && !px))
        return api_bad_arg(d, r, "anchor", a, "must be {\"stage\": [x, y, z]} or {\"pixel\": [u, v]}");
    if (st)
        return api_get_vector(d, r, st, "anchor.stage", anchor, 3);
    double uv[2];
    if (api_get_vector(d, r, px, "anchor.pixel", uv, 2))
        return -1;
    if (d->cal.um_per_pixel <= 0)
        return api_bad_arg(d, r, "anchor.pixel", px,
                       "needs a camera or [calibration] um_per_pixel to map pixels to the stage");
    if (d->in.camera && (uv[0] < 0 || uv[1] < 0 || uv[0] > d->in.camera_info.sensor_width ||
                         uv[1] > d->in.camera_info.sensor_height)) {
        char p[96];
        snprintf(p, sizeof p, "must lie on the %dx%d sensor", d->in.camera_info.sensor_width,
                 d->in.camera_info.sensor_height);
        return api_bad_arg(d, r, "anchor.pixel", px, p);
    }
    calibration_pixel_anchor(&d->cal, d->snap.stage.target_um, uv[0], uv[1], anchor);
    return 0;
}

int api_need_operator(struct daemon *d, const struct request *r)
{
    if (r->role == ROLE_OPERATOR)
        return 0;
    reply_error(d, r, "not_permitted", NULL, "%s: not permitted for the %s role", r->cmd,
                role_name(r->role));
    return -1;
}

int api_busy(const struct daemon *d)
{
    if (d->job)
        return 1;
    for (const struct pending *p = d->pending; p; p = p->next)
        if (p->kind == PENDING_CUT_PLAN)
            return 1;
    return 0;
}

static int refuse_when_busy_or_fault(struct daemon *d, const struct request *r)
{
    if (d->fault) {
        reply_error(d, r, "fault", NULL, "%s: refused in fault (%s); fault.clear first", r->cmd,
                    d->fault_msg);
        return -1;
    }
    if (api_busy(d)) {
        reply_error(d, r, "busy", NULL, "%s: the instrument is %s", r->cmd, supervisor_state(d));
        return -1;
    }
    if (!d->have_snap) {
        reply_error(d, r, "busy", NULL, "%s: the instrument is still starting", r->cmd);
        return -1;
    }
    return 0;
}

/* ---- pending replies ------------------------------------------------------------------------- */

struct pending *api_pending_new(struct daemon *d, const struct request *r, int kind)
{
    struct pending *p = calloc(1, sizeof *p);
    if (!p)
        return NULL;
    p->kind = kind;
    p->token = ++d->next_token;
    request_keep(&p->req, r);
    p->next = d->pending;
    d->pending = p;
    return p;
}

/* The owner of a capture is going away: replies still owed to it are dropped instead. */
static struct capture orphaned;

void api_orphan_capture(struct daemon *d, struct capture *c)
{
    for (struct pending *p = d->pending; p; p = p->next)
        if (p->req.capture == c)
            p->req.capture = &orphaned;
    if (d->acq_stop && d->acq_stop->req.capture == c)
        d->acq_stop->req.capture = &orphaned;
    json_decref(orphaned.reply);
    orphaned.reply = NULL;
}

struct pending *pending_find(struct daemon *d, uint64_t token)
{
    for (struct pending *p = d->pending; p; p = p->next)
        if (p->token == token)
            return p;
    return NULL;
}

void pending_drop(struct daemon *d, struct pending *p)
{
    for (struct pending **q = &d->pending; *q; q = &(*q)->next)
        if (*q == p) {
            *q = p->next;
            break;
        }
    request_release(&p->req);
    json_decref(p->extra);
    free(p);
}

static int send_ptr(void *sock, const void *ptr)
{
    return zmq_send(sock, &ptr, sizeof ptr, 0) == (int)sizeof ptr ? 0 : -1;
}

/* ---- planning --------------------------------------------------------------------------------- */

static struct plan_request *plan_request_for(struct daemon *d, fesla_pattern *pat,
                                             const double anchor[3], int kind)
{
    struct plan_request *q = calloc(1, sizeof *q);
    if (!q) {
        fesla_pattern_free(pat);
        return NULL;
    }
    q->kind = kind;
    q->pattern = pat;
    q->model = d->cfg.model;
    for (int k = 0; k < 3; k++) { /* the stage's own range is the one that counts */
        q->model.axis[k].min_um = d->in.limits.min_um[k];
        q->model.axis[k].max_um = d->in.limits.max_um[k];
    }
    q->cal = d->cal;
    q->safety = d->cfg.safety;
    q->shutter_line = d->in.shutter_info.external;
    fesla_plan_options *o = &q->opt;
    fesla_plan_options_default(o);
    o->rate_hz = d->in.limits.servo_rate_hz;
    o->rep_rate_hz = d->in.gate_info.rep_rate_hz;
    o->gate_delay_s = d->in.gate_info.delay_s;
    o->shutter_open_delay_s = d->in.shutter_info.open_delay_s;
    o->shutter_close_delay_s = d->in.shutter_info.close_delay_s;
    memcpy(o->anchor_stage_um, anchor, sizeof o->anchor_stage_um);
    memcpy(o->rotation, d->cal.R, sizeof o->rotation);
    calibration_to_sample(&d->cal, anchor, d->snap.stage.target_um, o->from_um);
    for (int k = 0; k < 3; k++) /* to the picometre: float noise must not defeat the plan cache */
        o->from_um[k] = round(o->from_um[k] * 1e6) / 1e6 + 0.0;
    o->max_samples = (int64_t)d->in.limits.max_wave;
    o->max_duration_s = d->cfg.planner.max_duration_s;
    o->shaper = (fesla_shaper)d->cfg.planner.shaper;
    o->speed = d->cfg.planner.speed;
    char *pj = fesla_pattern_to_json(pat);
    q->key = pj ? plan_key(q, pj) : NULL;
    free(pj);
    return q;
}

/* Send a request to the planner, or answer it from the cache at once. */
static void plan_or_reuse(struct daemon *d, struct plan_request *q)
{
    struct prepared *hit = plan_cache_find(&d->plans, q->key);
    if (hit && (q->kind == PLAN_FOR_CUT || hit->summary)) {
        prepared_ref(hit);
        q->prep = hit;
        if (!q->detail) {
            q->ok = 1;
            q->cached = 1;
            api_plan_done(d, q);
            return;
        }
    }
    send_ptr(d->planner_sock, q);
}

static json_t *vec3(const double v[3]) { return json_pack("[fff]", v[0], v[1], v[2]); }

static json_t *plan_facts(const struct plan_request *q)
{
    const struct prepared *p = q->prep;
    return json_pack("{sosososbsfsIsfsfssss}", "anchor", vec3(p->anchor), "from", vec3(p->from),
                     "start_stage", vec3(p->pos[0]), "cached", q->cached, "plan_ms", q->plan_ms,
                     "samples", (json_int_t)p->n, "duration_s", p->n / p->opt.rate_hz,
                     "first_gate_s", p->first_gate_s, "raster", p->raster, "shaper", p->shaper);
}

static void cmd_plan(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"pattern", "anchor", "detail", NULL};
    int detail = 0;
    double anchor[3];
    fesla_pattern *pat;
    json_t *jd = json_object_get(r->args, "detail");
    if (json_is_string(jd) && !strcmp(json_string_value(jd), "samples"))
        detail = 2; /* every sample too */
    else if (jd && !json_is_boolean(jd)) {
        api_bad_arg(d, r, "detail", jd, "must be true, false or \"samples\"");
        return;
    } else
        detail = json_is_true(jd);
    if (api_known_args(d, r, known) || get_pattern(d, r, &pat))
        return;
    if (!d->have_snap || get_anchor(d, r, 0, anchor)) {
        if (!d->have_snap)
            reply_error(d, r, "busy", NULL, "plan: the instrument is still starting");
        fesla_pattern_free(pat);
        return;
    }
    struct plan_request *q = plan_request_for(d, pat, anchor, PLAN_DRY_RUN);
    struct pending *p = q ? api_pending_new(d, r, PENDING_PLAN) : NULL;
    if (!p) {
        plan_request_free(q);
        reply_error(d, r, "internal", NULL, "plan: out of memory");
        return;
    }
    q->detail = detail;
    q->token = p->token;
    plan_or_reuse(d, q);
}

/* ---- cuts ------------------------------------------------------------------------------------- */

static const char *cut_status_name(int s)
{
    static const char *n[] = {"running", "done", "aborted", "failed"};
    return s >= 0 && s <= 3 ? n[s] : "failed";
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
    json_object_set_new(o, "t_start_ns", json_integer(j->t_start_unix_ns));
    json_object_set_new(o, "t_end_ns", json_integer(j->t_end_unix_ns));
    json_object_set_new(o, "t_start_monotonic_ns", json_integer(j->t_start_ns));
    json_object_set_new(o, "first_pulse_s", json_real(j->first_pulse_s));
    json_object_set_new(o, "last_pulse_s", json_real(j->last_pulse_s));
    if (j->last_pulse_ns)
        json_object_set_new(o, "last_pulse_monotonic_ns", json_integer(j->last_pulse_ns));
    if (atomic_load(&j->abort_ns))
        json_object_set_new(o, "abort_monotonic_ns",
                            json_integer(atomic_load(&j->abort_ns)));
    json_object_set_new(o, "received_monotonic_ns", json_integer(j->received_ns));
    json_object_set_new(o, "anchor", vec3(P->anchor));
    json_object_set_new(o, "pattern", json_loads(P->pattern_json, 0, NULL));
    json_object_set_new(o, "planned",
                        json_pack("{sfsIsfssss}", "duration_s", P->n / P->opt.rate_hz, "samples",
                                  (json_int_t)P->n, "first_gate_s", P->first_gate_s, "raster",
                                  P->raster, "shaper", P->shaper));
    return o;
}

static void cmd_cut(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"pattern", "anchor", "wait", NULL};
    int wait = 1;
    double anchor[3];
    fesla_pattern *pat = NULL;
    if (api_need_operator(d, r) || api_known_args(d, r, known) || api_get_bool(d, r, "wait", &wait) < 0)
        return;
    if (!r->dry && refuse_when_busy_or_fault(d, r))
        return;
    if (!r->dry && !d->armed_until_ns) {
        reply_error(d, r, "not_armed", NULL, "cut: the laser is not armed (arm {seconds} first)");
        return;
    }
    if (get_pattern(d, r, &pat))
        return;
    if (get_anchor(d, r, 1, anchor)) {
        fesla_pattern_free(pat);
        return;
    }
    struct plan_request *q = plan_request_for(d, pat, anchor, PLAN_FOR_CUT);
    /* a dry cut is planned exactly as the real one (and so cached for it), then only reported */
    struct pending *p = q ? api_pending_new(d, r, r->dry ? PENDING_PLAN : PENDING_CUT_PLAN) : NULL;
    if (!p) {
        plan_request_free(q);
        reply_error(d, r, "internal", NULL, "cut: out of memory");
        return;
    }
    p->wait = wait;
    p->cut_id = ++d->next_cut_id;
    q->token = p->token;
    supervisor_publish_state(d, NULL);
    plan_or_reuse(d, q);
}

/* The planner is back with a plan for a cut: run it if nothing changed meanwhile. */
static void start_cut(struct daemon *d, struct pending *p, struct plan_request *q)
{
    struct request *r = &p->req;
    r->cmd = "cut";
    if (!q->ok) {
        reply_error(d, r, q->code, q->field, "%s", q->message);
        pending_drop(d, p);
        return;
    }
    if (p->aborted || d->fault || !d->armed_until_ns) {
        if (d->fault)
            reply_error(d, r, "fault", NULL, "cut: refused in fault (%s)", d->fault_msg);
        else if (!d->armed_until_ns && p->aborted != ABORT_CLIENT)
            reply_error(d, r, "not_armed", NULL, "cut: %s while the cut was being planned",
                        p->aborted == ABORT_EXPIRED ? "arming expired" : "disarmed");
        else
            reply_ok(d, r, json_pack("{sIsssss}", "cut_id", (json_int_t)p->cut_id, "status",
                                     "aborted", "reason", "aborted before it started"));
        pending_drop(d, p);
        return;
    }
    double need = q->prep->n / q->prep->opt.rate_hz + 0.05, left = supervisor_arm_remaining(d);
    if (left < need) {
        reply_error(d, r, "not_armed", NULL,
                    "cut: arming ends in %.3f s but the cut needs %.3f s; arm for longer", left,
                    need);
        pending_drop(d, p);
        return;
    }
    struct job *j = calloc(1, sizeof *j);
    if (!j) {
        reply_error(d, r, "internal", NULL, "cut: out of memory");
        pending_drop(d, p);
        return;
    }
    j->kind = JOB_CUT;
    j->token = p->token;
    atomic_init(&j->abort, ABORT_NONE);
    atomic_init(&j->abort_ns, 0);
    j->prep = q->prep;
    prepared_ref(j->prep);
    j->cut_id = p->cut_id;
    j->received_ns = r->received_ns;
    j->follow_tol_um = d->cfg.safety.following_tolerance_um;
    d->job = j;
    log_debug("cut %u: planned, to the motion thread %.3f ms after the request (plan %.3f ms%s)",
              j->cut_id, (fesla_now_ns() - r->received_ns) * 1e-6, q->plan_ms, q->cached ? ", cached" : "");
    p->kind = PENDING_JOB;
    p->extra = plan_facts(q);
    send_ptr(d->motion_sock, j);
    if (!p->wait) {
        json_t *res = json_pack("{sIss}", "cut_id", (json_int_t)p->cut_id, "status", "running");
        json_object_set(res, "planned", p->extra);
        reply_ok(d, r, res);
        p->replied = 1;
    }
    supervisor_publish_state(d, NULL);
}

void api_plan_done(struct daemon *d, struct plan_request *q)
{
    if (q->ok && q->prep)
        plan_cache_put(&d->plans, q->prep);
    struct pending *p = pending_find(d, q->token);
    if (!p) {
        plan_request_free(q);
        return;
    }
    if (p->kind == PENDING_CUT_PLAN) {
        start_cut(d, p, q);
    } else {
        struct request *r = &p->req;
        r->cmd = "plan";
        if (!q->ok) {
            reply_error(d, r, q->code, q->field, "%s", q->message);
        } else {
            json_t *res = json_deep_copy(q->prep->summary);
            if (!res)
                res = json_object();
            json_t *facts = plan_facts(q);
            json_object_update(res, facts);
            json_decref(facts);
            json_object_set_new(res, "pattern", json_loads(q->prep->pattern_json, 0, NULL));
            if (q->detail_json)
                json_object_update(res, q->detail_json);
            reply_ok(d, r, res);
        }
        pending_drop(d, p);
    }
    plan_request_free(q);
}

void api_cut_started(struct daemon *d, struct job *j)
{
    session_cut_started(d, j);
    publish(d, "cut", json_pack("{sIsssfsf}", "cut_id", (json_int_t)j->cut_id, "status",
                                "running", "t_start", j->t_start_unix_ns * 1e-9, "latency_ms",
                                (j->t_start_ns - j->received_ns) * 1e-6));
}

void api_job_done(struct daemon *d, struct job *j)
{
    struct pending *p = pending_find(d, j->token);
    if (d->job == j)
        d->job = NULL;
    struct request *r = p ? &p->req : NULL;
    switch (j->kind) {
    case JOB_MOVE:
        session_move(d, j, 1);
        if (!r)
            break;
        r->cmd = "stage.move";
        if (j->ok)
            reply_ok(d, r, json_pack("{sosbss}", "target", vec3(j->target), "settled",
                                     j->message[0] == 0, "message", j->message));
        else
            reply_error(d, r, j->code, NULL, "stage.move: %s", j->message);
        break;
    case JOB_CLEAR_FAULT:
        if (j->ok) {
            d->fault = 0;
            d->fault_code = 0;
            d->fault_msg[0] = 0;
            log_info("fault cleared");
            publish(d, "fault", json_pack("{sbss}", "active", 0, "message", "cleared"));
            supervisor_publish_state(d, "fault cleared");
        }
        if (r) {
            r->cmd = "fault.clear";
            if (j->ok)
                reply_ok(d, r, json_pack("{sb}", "cleared", 1));
            else
                reply_error(d, r, j->code, NULL, "fault.clear: %s", j->message);
        }
        break;
    case JOB_CUT: {
        json_t *res = cut_json(j);
        if (p && p->extra)
            json_object_update(json_object_get(res, "planned"), p->extra);
        log_info("cut %u %s: %lld pulses, p99 %.3f um, coverage %.4f%s%s", j->cut_id,
                 cut_status_name(j->status), (long long)j->measured.pulses, j->measured.err_p99_um,
                 j->measured.coverage, j->reason[0] ? ": " : "", j->reason);
        publish(d, "cut", json_deep_copy(res));
        json_decref(d->last_cut);
        d->last_cut = json_incref(res);
        if (r && !p->replied) {
            r->cmd = "cut";
            reply_ok(d, r, json_incref(res));
        }
        json_decref(res);
        if (j->fault && !d->fault)
            supervisor_fault(d, FESLA_E_STATE, j->reason);
        session_cut_done(d, j);
        break;
    }
    }
    if (p)
        pending_drop(d, p);
    job_free(j);
    supervisor_publish_state(d, NULL);
}

/* ---- the rest of the commands ----------------------------------------------------------------- */

static json_t *devices_json(const struct daemon *d)
{
    return json_pack("{ssssssss}", "stage", d->in.driver[0], "shutter", d->in.driver[1], "gate",
                     d->in.driver[2], "camera", d->in.camera ? d->in.driver[3] : "");
}

static void cmd_hello(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_known_args(d, r, known))
        return;
    reply_ok(d, r, json_pack("{sssssissssso}", "server", "feslad", "version", FESLA_VERSION, "api",
                             FESLA_API_VERSION, "role", role_name(r->role), "auth",
                             d->have_auth ? "curve" : "none", "devices", devices_json(d)));
}

static void cmd_status(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_known_args(d, r, known))
        return;
    const struct motion_snapshot *s = &d->snap;
    const char *shutter = !d->have_snap || !s->shutter_ok ? "unknown"
                          : s->shutter.state == FESLA_SHUTTER_CLOSED ? "closed"
                                                                     : "open";
    static const char *sh_state[] = {"closed", "opening", "open", "closing"};
    json_t *o = json_pack(
        "{sssbsfsss{sfsfsf}s{sfsfsf}sbsnsnsosfsI}", "state", supervisor_state(d), "armed",
        d->armed_until_ns != 0, "arm_remaining_s", supervisor_arm_remaining(d), "shutter",
        shutter, "stage", "x", s->stage.position_um[0], "y", s->stage.position_um[1], "z",
        s->stage.position_um[2], "stage_target", "x", s->stage.target_um[0], "y",
        s->stage.target_um[1], "z", s->stage.target_um[2], "on_target",
        s->stage.on_target == 7, "acquisition", "fault", "devices", devices_json(d), "uptime_s",
        (fesla_now_ns() - d->started_ns) * 1e-9, "api", (json_int_t)FESLA_API_VERSION);
    if (d->have_snap && s->shutter_ok && s->shutter.state >= 0 && s->shutter.state <= 3)
        json_object_set_new(o, "shutter_state", json_string(sh_state[s->shutter.state]));
    if (d->fault)
        json_object_set_new(o, "fault",
                            json_pack("{sssssf}", "code", fesla_status_name(d->fault_code),
                                      "message", d->fault_msg, "t", d->fault_t_unix_ns * 1e-9));
    json_t *cut = json_null();
    if (d->job && d->job->kind == JOB_CUT)
        cut = json_pack("{sIss}", "cut_id", (json_int_t)d->job->cut_id, "status", "running");
    for (const struct pending *p = d->pending; p; p = p->next)
        if (p->kind == PENDING_CUT_PLAN) {
            json_decref(cut);
            cut = json_pack("{sIss}", "cut_id", (json_int_t)p->cut_id, "status", "planning");
        }
    json_object_set_new(o, "cut", cut);
    json_object_set_new(o, "acquisition", session_status(d));
    json_object_set_new(o, "protocol", protocol_status());
    /* the last cut in brief (the whole record came with its reply and its event) */
    json_t *lc = json_null();
    if (d->last_cut) {
        lc = json_object();
        static const char *keep[] = {"cut_id", "status", "reason", "pulses", "err_p99_um",
                                     "coverage", "duration_s", "t_end"};
        for (size_t i = 0; i < sizeof keep / sizeof keep[0]; i++) {
            json_t *v = json_object_get(d->last_cut, keep[i]);
            if (v)
                json_object_set(lc, keep[i], v);
        }
    }
    json_object_set_new(o, "last_cut", lc);
    reply_ok(d, r, o);
}

static void cmd_config_get(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_known_args(d, r, known))
        return;
    json_t *o = json_pack("{sososo}", "config", config_to_json(&d->cfg), "calibration",
                          calibration_to_json(&d->cal), "devices", devices_json(d));
    json_object_set_new(
        o, "instrument",
        json_pack("{sfsfsfsfsfsIsososb}", "servo_rate_hz", d->in.limits.servo_rate_hz,
                  "rep_rate_hz", d->in.gate_info.rep_rate_hz, "gate_delay_s",
                  d->in.gate_info.delay_s, "shutter_open_delay_s", d->in.shutter_info.open_delay_s,
                  "shutter_close_delay_s", d->in.shutter_info.close_delay_s, "max_wave",
                  (json_int_t)d->in.limits.max_wave, "stage_min_um", vec3(d->in.limits.min_um),
                  "stage_max_um", vec3(d->in.limits.max_um), "shutter_line",
                  d->in.shutter_info.external));
    json_object_set_new(o, "model", json_string(d->cfg.model.name));
    reply_ok(d, r, o);
}

static void cmd_move(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"x", "y", "z", "wait", NULL};
    if (api_need_operator(d, r) || api_known_args(d, r, known) ||
        (!r->dry && refuse_when_busy_or_fault(d, r)))
        return;
    double t[3];
    memcpy(t, d->snap.stage.target_um, sizeof t);
    static const char *axes[] = {"x", "y", "z"};
    int given = 0, wait = 1;
    for (int k = 0; k < 3; k++) {
        int rc = api_get_number(d, r, r->args, axes[k], axes[k], &t[k], 0, d->in.limits.min_um[k],
                            d->in.limits.max_um[k]);
        if (rc < 0)
            return;
        given += rc;
    }
    if (api_get_bool(d, r, "wait", &wait) < 0)
        return;
    if (!given) {
        reply_error(d, r, "invalid_argument", "x", "stage.move: give at least one of x, y, z (um, stage frame)");
        return;
    }
    if (r->dry) {
        reply_ok(d, r, json_pack("{so}", "target", vec3(t)));
        return;
    }
    struct job *j = calloc(1, sizeof *j);
    struct pending *p = j ? api_pending_new(d, r, PENDING_JOB) : NULL;
    if (!p) {
        free(j);
        reply_error(d, r, "internal", NULL, "stage.move: out of memory");
        return;
    }
    j->kind = JOB_MOVE;
    j->token = p->token;
    memcpy(j->target, t, sizeof t);
    j->wait = wait;
    d->job = j;
    session_move(d, j, 0);
    send_ptr(d->motion_sock, j);
    supervisor_publish_state(d, NULL);
}

static void cmd_arm(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"seconds", NULL};
    double s;
    if (api_need_operator(d, r) || api_known_args(d, r, known) ||
        api_get_number(d, r, r->args, "seconds", "seconds", &s, 1, 1e-3, d->cfg.safety.max_arm_s) < 0)
        return;
    if (d->fault) {
        reply_error(d, r, "fault", NULL, "arm: refused in fault (%s); fault.clear first", d->fault_msg);
        return;
    }
    supervisor_arm(d, s);
    reply_ok(d, r, json_pack("{sbsf}", "armed", 1, "expires_in_s", s));
}

static void cmd_disarm(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_need_operator(d, r) || api_known_args(d, r, known))
        return;
    int was = d->armed_until_ns != 0;
    supervisor_disarm(d, ABORT_DISARMED);
    reply_ok(d, r, json_pack("{sbsb}", "armed", 0, "was_armed", was));
}

static void cmd_abort(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_need_operator(d, r) || api_known_args(d, r, known))
        return;
    json_t *res = json_pack("{sb}", "aborted", 0);
    if (d->job && d->job->kind != JOB_CLEAR_FAULT) {
        json_object_set_new(res, "aborted", json_true());
        if (d->job->kind == JOB_CUT)
            json_object_set_new(res, "cut_id", json_integer(d->job->cut_id));
    }
    for (const struct pending *p = d->pending; p; p = p->next)
        if (p->kind == PENDING_CUT_PLAN) {
            json_object_set_new(res, "aborted", json_true());
            json_object_set_new(res, "cut_id", json_integer(p->cut_id));
        }
    supervisor_abort(d, ABORT_CLIENT);
    log_info("abort requested");
    reply_ok(d, r, res);
}

static void cmd_fault_clear(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (api_need_operator(d, r) || api_known_args(d, r, known))
        return;
    if (!d->fault) {
        reply_ok(d, r, json_pack("{sbss}", "cleared", 0, "message", "no fault"));
        return;
    }
    if (d->job) {
        reply_error(d, r, "busy", NULL, "fault.clear: the motion thread is still finishing");
        return;
    }
    struct job *j = calloc(1, sizeof *j);
    struct pending *p = j ? api_pending_new(d, r, PENDING_JOB) : NULL;
    if (!p) {
        free(j);
        reply_error(d, r, "internal", NULL, "fault.clear: out of memory");
        return;
    }
    j->kind = JOB_CLEAR_FAULT;
    j->token = p->token;
    d->job = j;
    send_ptr(d->motion_sock, j);
}

/* ---- the table of contents ---------------------------------------------------------------------- */

static const struct command {
    const char *name;
    void (*run)(struct daemon *d, struct request *r);
} COMMANDS[] = {
    {"hello", cmd_hello},           /* who am I talking to, and as what */
    {"status", cmd_status},         /* state, arming, shutter, stage, fault, cuts */
    {"config.get", cmd_config_get}, /* the configuration and the instrument's figures */
    {"plan", cmd_plan},             /* a dry run: the plan and its predicted accuracy */
    {"stage.move", cmd_move},       /* operator: move the stage (stage frame) */
    {"arm", cmd_arm},               /* operator: allow cuts for a while */
    {"disarm", cmd_disarm},         /* operator: stop allowing them */
    {"cut", cmd_cut},               /* operator: plan and execute a cut */
    {"abort", cmd_abort},           /* operator: stop the beam and the motion now */
    {"fault.clear", cmd_fault_clear}, /* operator: leave fault once its cause is gone */
    {"acquire.start", cmd_acquire_start}, /* operator: stream frames to a run file */
    {"acquire.stop", cmd_acquire_stop},   /* operator: finish it (replies once it is closed) */
    {"protocol.run", cmd_protocol_run},   /* operator: validate, plan, then run a protocol */
    {"protocol.abort", cmd_protocol_abort}, /* operator: stop it and what it started */
};

void api_dispatch(struct daemon *d, struct request *r)
{
    for (size_t i = 0; i < sizeof COMMANDS / sizeof COMMANDS[0]; i++)
        if (!strcmp(r->cmd, COMMANDS[i].name)) {
            COMMANDS[i].run(d, r);
            return;
        }
    char list[256] = "";
    for (size_t i = 0; i < sizeof COMMANDS / sizeof COMMANDS[0]; i++)
        snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", i ? ", " : "",
                 COMMANDS[i].name);
    char q[96];
    json_t *c = json_string(r->cmd);
    reply_error(d, r, "unknown_command", "cmd", "cmd: no such command (got %s; known: %s)",
                api_quote(c, q, sizeof q), list);
    json_decref(c);
}
