/* trigger.c — phase-triggered cuts: `cut` with "trigger": {"phase", "target", "timeout_s"}.
 *
 * The tracker's latest fit of the posterior centrosome's oscillation (tracker.h) says when the
 * phase comes next (track_osc.h: T_p 0 deg, T_m 90 deg, any degrees between their events) and
 * where the centrosome will be then. The cut is planned anchored on that place, held here
 * until just before its moment, re-predicted every turn of the loop as new frames refine the
 * fit, and handed to the motion thread LEAD_NS early with the instant its wave must start: so
 * that the middle of its delivery (the mean time of its gated samples, counted from the wave's
 * start, which includes the plan's approach) falls on the phase. Frame times are mid-exposure,
 * so exposure, readout and tracking delays only make the record older, never the prediction
 * late. No track, a record shorter than a period, or an oscillation too weak to phase is a
 * refusal (not_tracked, weak_oscillation); a phase beyond timeout_s is trigger_timeout; a
 * motion thread that cannot start the wave on time fails the cut without firing (cut.c).
 * Afterwards the phase the delivery's middle really had is read from the fit made of the
 * frames before the first pulse. A held cut is shown in status.triggers and announced by
 * `trigger` events (waiting, with the phase's predicted moment and place; launched), so that a
 * viewer can draw it. Control thread; it plugs into cuts.c through cuts.h.
 */
#include "cuts.h"
#include "feslad.h"
#include "log.h"
#include "tracker.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LEAD_NS 300000000LL /* the motion thread gets the cut this long before its wave starts */
#define PLAN_ALLOW_S 1.0    /* the first prediction leaves this long for planning */
#define HELD 16
#define LOST_S 1.0          /* a fit is looked for this far back from the newest position */
#define LOST_FRAMES 10      /* a posterior not found in this many frames is not tracked */
#define STALL_S 2.0         /* no frame from the tracker for this long: not tracked */

struct trig {
    int used, dry, launched;
    uint64_t token;
    char phase_name[32];
    double phase_deg, timeout_s;
    double t_req, deadline;     /* s, daemon clock */
    struct prepared *P;
    json_t *facts;
    double delta_s;             /* wave start -> middle of the delivery */
    double first_gate_s;
    double t_target;            /* when the delivery's middle must be */
    double pos[3], anchor[3];   /* predicted sample position and the anchor planned with */
    double period_s, amplitude_um, moved_um;
    int64_t start_at, start_by;
    int updates;
};

struct triggers {
    struct trig t[HELD];
};

static const struct subsystem trigger_subsystem;

static struct triggers *state(struct daemon *d) { return subsystem_state(d, &trigger_subsystem); }

static double now_s(void) { return fesla_now_ns() * 1e-9; }

/* ---- prediction --------------------------------------------------------------------------- */

/* The fit to predict from, or NULL with the refusal's code and message. */
static const struct track_msg *trackable(struct daemon *d, const char **code, char *why, size_t n)
{
    const struct track_msg *m = tracker_latest(d);
    *code = "not_tracked";
    if (!m) {
        snprintf(why, n, "trigger: no centrosome is tracked (the tracker needs a running "
                 "acquisition)");
        return NULL;
    }
    double quiet = tracker_quiet_s(d);
    if (quiet > STALL_S) {
        snprintf(why, n, "trigger: the tracker has had no frame for %.1f s", quiet);
        return NULL;
    }
    /* lost: not in any of the last LOST_FRAMES frames the tracker took (however late the
     * camera delivers them, a stale position is still a position on the fitted cycle) */
    const struct track_msg *seen = m;
    int k = 0;
    for (; seen && !seen->pt[TRACK_POSTERIOR].found && k < LOST_FRAMES; k++)
        seen = tracker_before(d, seen->t - 1e-6);
    if (!seen || !seen->pt[TRACK_POSTERIOR].found) {
        snprintf(why, n, "trigger: the posterior centrosome is lost (not found in the last %d "
                 "frames)", k);
        return NULL;
    }
    const struct track_msg *fit = seen; /* frames exposed while the stage moved have no fit */
    for (double t = seen->t; fit && !fit->have_fit && seen->t - fit->t < LOST_S; t = fit->t - 1e-6)
        fit = tracker_before(d, t);
    if (fit && fit->have_fit)
        seen = fit;
    if (!seen->have_fit || !seen->osc.valid) {
        int short_record = !seen->have_fit || strstr(seen->osc.why, "tracked");
        *code = short_record ? "not_tracked" : "weak_oscillation";
        snprintf(why, n, "trigger: no phase: %s", seen->have_fit ? seen->osc.why :
                 "too few positions tracked yet (a phase needs a whole period)");
        return NULL;
    }
    return seen;
}

/* The newest valid fit from frames no later than t (frames of a moving stage have none). */
static const struct track_msg *fit_before(struct daemon *d, double t)
{
    const struct track_msg *m = tracker_before(d, t);
    while (m && !(m->have_fit && m->osc.valid) && t - m->t < 3.0)
        m = tracker_before(d, m->t - 1e-6);
    return m && m->have_fit && m->osc.valid ? m : NULL;
}

/* Predict the first moment after `after` with the phase, and the centrosome's place then. */
static int predict(struct daemon *d, struct trig *t, double after, const char **code, char *why,
                   size_t n)
{
    const struct track_msg *m = trackable(d, code, why, n);
    if (!m)
        return -1;
    const struct osc_fit *f = &m->osc;
    double at = osc_next(f, t->phase_deg, after);
    if (at > t->deadline) {
        *code = "trigger_timeout";
        snprintf(why, n, "trigger: the next %s comes in %.1f s, after timeout_s %g", t->phase_name,
                 at - now_s(), t->timeout_s);
        return -1;
    }
    const struct track_point *p = &m->pt[TRACK_POSTERIOR];
    t->t_target = at;
    t->pos[0] = p->p[0], t->pos[1] = osc_y(f, at), t->pos[2] = p->p[2];
    t->period_s = f->period_s, t->amplitude_um = f->amplitude_um;
    double dp[3] = {t->pos[0] - p->p[0], t->pos[1] - p->p[1], t->pos[2] - p->p[2]}, a[3];
    for (int k = 0; k < 3; k++) /* the anchor moves against the sample: s = anchor - R p */
        a[k] = p->anchor[k] - (d->cal.R[3 * k] * dp[0] + d->cal.R[3 * k + 1] * dp[1] +
                               d->cal.R[3 * k + 2] * dp[2]);
    memcpy(t->anchor, a, sizeof a);
    return 0;
}

/* ---- the cut's three moments (cuts.h) ----------------------------------------------------- */

static int parse(struct request *r, const json_t *arg, struct trig *t)
{
    static const char *const known[] = {"phase", "target", "timeout_s", NULL};
    if (!json_is_object(arg))
        return arg_bad(r, "trigger", arg, "must be {\"phase\": \"T_m\"|\"T_p\"|DEGREES, ...}");
    const char *key;
    json_t *v;
    json_object_foreach((json_t *)arg, key, v) {
        int ok = 0;
        for (int i = 0; known[i]; i++)
            ok |= !strcmp(key, known[i]);
        if (!ok) {
            char f[80];
            snprintf(f, sizeof f, "trigger.%.60s", key);
            return arg_bad(r, f, v, "unknown (phase, target, timeout_s)");
        }
    }
    v = json_object_get(arg, "phase");
    if (json_is_string(v) && (!strcmp(json_string_value(v), "T_m") || !strcmp(json_string_value(v), "T_p"))) {
        t->phase_deg = json_string_value(v)[2] == 'm' ? 90 : 0;
        snprintf(t->phase_name, sizeof t->phase_name, "%s", json_string_value(v));
    } else if (json_is_number(v) && isfinite(json_number_value(v)) && fabs(json_number_value(v)) <= 1e6) {
        t->phase_deg = fmod(fmod(json_number_value(v), 360) + 360, 360);
        snprintf(t->phase_name, sizeof t->phase_name, "%.6g deg", t->phase_deg);
    } else {
        return arg_bad(r, "trigger.phase", v, "must be \"T_m\", \"T_p\" or degrees (0: T_p, 90: T_m)");
    }
    v = json_object_get(arg, "target");
    if (v && !(json_is_string(v) && !strcmp(json_string_value(v), "posterior")))
        return arg_bad(r, "trigger.target", v, "must be \"posterior\" (the tracked oscillation)");
    v = json_object_get(arg, "timeout_s");
    t->timeout_s = 60;
    if (v && !(json_is_number(v) && json_number_value(v) > 0 && json_number_value(v) <= 600))
        return arg_bad(r, "trigger.timeout_s", v, "must be a number of seconds in (0, 600]");
    if (v)
        t->timeout_s = json_number_value(v);
    return 0;
}

static void release(struct trig *t)
{
    if (t->P)
        prepared_unref(t->P);
    json_decref(t->facts);
    memset(t, 0, sizeof *t);
}

static void *trig_begin(struct daemon *d, struct request *r, const json_t *arg, double anchor[3])
{
    struct triggers *s = state(d);
    struct trig *t = NULL;
    for (int i = 0; s && i < HELD && !t; i++)
        t = s->t[i].used ? NULL : &s->t[i];
    if (!t) {
        reply_error(r, "busy", "trigger", "cut: %d phase-triggered cuts are waiting already", HELD);
        return NULL;
    }
    struct trig tmp = {0};
    if (parse(r, arg, &tmp))
        return NULL;
    tmp.dry = r->dry;
    tmp.t_req = now_s(), tmp.deadline = tmp.t_req + tmp.timeout_s;
    const char *code;
    char why[320];
    if (tmp.dry) { /* a protocol being checked: the track is not there yet */
        memcpy(anchor, d->snap.stage.target_um, sizeof tmp.anchor);
    } else if (predict(d, &tmp, tmp.t_req + PLAN_ALLOW_S, &code, why, sizeof why)) {
        reply_error(r, code, "trigger", "%s", why);
        return NULL;
    } else {
        memcpy(anchor, tmp.anchor, sizeof tmp.anchor);
    }
    *t = tmp;
    t->used = 1;
    return t;
}

static void trig_bind(void *h, uint64_t token) { ((struct trig *)h)->token = token; }

/* Wave start to the middle of the delivery: the mean time of the gated samples. */
static double delivery_middle(const struct prepared *P)
{
    double sum = 0;
    int64_t n = 0;
    for (size_t k = 0; k < P->n; k++)
        if (P->lines[k] & FESLA_LINE_GATE)
            sum += (double)k, n++;
    return (n ? sum / n : P->n / 2.0) / P->opt.rate_hz;
}

static int reply_held(struct daemon *d, struct trig *t, const char *code, const char *why)
{
    struct pending *p = pending_find(&d->pending, t->token);
    if (p) {
        p->req.cmd = "cut";
        reply_error(&p->req, code, "trigger", "%s", why);
        pending_drop(&d->pending, p);
    }
    return -1;
}

/* The moment to start the wave for the phase after `after`; -1 after replying. */
static int aim(struct daemon *d, struct trig *t, double after)
{
    const char *code;
    char why[320];
    double planned[3];
    memcpy(planned, t->anchor, sizeof planned);
    if (predict(d, t, after, &code, why, sizeof why))
        return reply_held(d, t, code, why);
    double m = 0; /* the plan is anchored where the centrosome was predicted first */
    for (int k = 0; k < 3; k++)
        m += (t->anchor[k] - planned[k]) * (t->anchor[k] - planned[k]);
    t->moved_um = sqrt(m);
    memcpy(t->anchor, planned, sizeof planned);
    t->start_at = (int64_t)((t->t_target - t->delta_s) * 1e9);
    t->start_by = t->start_at + (int64_t)(fmax(2e-3, 0.005 * t->period_s) * 1e9);
    t->updates++;
    return 0;
}

/* A held cut for status.triggers and the `trigger` events: where and when it will fire. */
static json_t *trig_json(struct daemon *d, const struct trig *t)
{
    const struct pending *p = pending_find(&d->pending, t->token);
    json_t *o = json_pack("{sIsssssfsosos[fff]}", "cut_id", (json_int_t)(p ? p->cut_id : 0), "state",
                          t->launched ? "launched" : t->P ? "waiting" : "planning", "phase",
                          t->phase_name, "phase_deg", t->phase_deg, "anchor",
                          json_pack("[fff]", t->anchor[0], t->anchor[1], t->anchor[2]), "position_um",
                          json_pack("[fff]", t->pos[0], t->pos[1], t->pos[2]), "deadline_in_s",
                          t->deadline - now_s(), "period_s", t->period_s);
    if (t->P) {
        json_object_set_new(o, "t_phase", json_real(wall_from_mono((int64_t)(t->t_target * 1e9)) * 1e-9));
        json_object_set_new(o, "phase_in_s", json_real(t->t_target - now_s()));
    }
    return o;
}

static int trig_schedule(struct daemon *d, void *h, struct prepared *P, json_t *facts)
{
    struct trig *t = h;
    prepared_ref(P);
    t->P = P, t->facts = facts;
    t->delta_s = delivery_middle(P), t->first_gate_s = P->first_gate_s;
    double earliest = now_s() + LEAD_NS * 1e-9 + 0.05 + t->delta_s;
    if (aim(d, t, fmax(earliest, t->t_target - 0.25 * t->period_s)))
        return 0; /* replied */
    double need = (t->start_at - fesla_now_ns()) * 1e-9 + P->n / P->opt.rate_hz + 0.05;
    if (!cuts_check_held(d, t->token, need)) /* replies and drops the cut if it is not */
        publish(d, "trigger", trig_json(d, t));
    return 0;
}

static void trig_report(struct daemon *d, void *h, const struct job *j, json_t *res)
{
    struct trig *t = h;
    json_t *o = json_pack("{sssssfsfsosfsfsf}", "phase", t->phase_name, "target", "posterior",
                          "phase_deg", t->phase_deg, "timeout_s", t->timeout_s, "position_um",
                          json_pack("[fff]", t->pos[0], t->pos[1], t->pos[2]), "period_s",
                          t->period_s, "amplitude_um", t->amplitude_um, "moved_um", t->moved_um);
    json_object_set_new(o, "t_phase", json_real(wall_from_mono((int64_t)(t->t_target * 1e9)) * 1e-9));
    json_object_set_new(o, "delivery_middle_s", json_real(t->delta_s));
    json_object_set_new(o, "lead_s", json_real(t->t_target - t->t_req));
    if (j->t_start_ns) {
        double mid = j->t_start_ns * 1e-9 + t->delta_s;
        json_object_set_new(o, "start_late_ms", json_real((j->t_start_ns - t->start_at) * 1e-6));
        const struct track_msg *m = fit_before(d, j->t_start_ns * 1e-9 + fmax(t->first_gate_s, 0));
        if (m) {
            double ph = osc_phase(&m->osc, mid), e = osc_wrap_deg(ph - t->phase_deg);
            json_object_set_new(o, "measured_phase_deg", json_real(ph));
            json_object_set_new(o, "phase_error_deg", json_real(e));
            json_object_set_new(o, "phase_error_period", json_real(e / 360));
            json_object_set_new(o, "measured_from_frame", json_integer((json_int_t)m->frame));
        }
    }
    json_object_set_new(res, "trigger", o);
}

static const struct cut_trigger_ops ops = {trig_begin, trig_bind, trig_schedule, trig_report};

/* ---- the subsystem ------------------------------------------------------------------------ */

/* A held cut, every turn: still allowed, still tracked, the phase re-predicted; launched
 * LEAD_NS before its wave. */
static void follow(struct daemon *d, struct trig *t)
{
    int64_t now = fesla_now_ns();
    double need = (t->start_at - now) * 1e-9 + t->P->n / t->P->opt.rate_hz + 0.05;
    if (cuts_check_held(d, t->token, need))
        return;
    if (now < t->start_at - LEAD_NS - 20000000LL &&
        aim(d, t, t->t_target - 0.25 * t->period_s))
        return;
    if (now < t->start_at - LEAD_NS)
        return;
    log_debug("trigger: %s predicted in %.3f s; the wave starts at +%.3f s", t->phase_name,
              t->t_target - now * 1e-9, (t->start_at - now) * 1e-9);
    t->launched = 1;
    publish(d, "trigger", trig_json(d, t));
    cuts_launch(d, t->token, t->P, t->facts, t->start_at, t->start_by);
    t->facts = NULL;
}

static void trigger_tick(struct daemon *d, void *st)
{
    struct triggers *s = st;
    for (int i = 0; i < HELD; i++) {
        struct trig *t = &s->t[i];
        if (!t->used)
            continue;
        if (!pending_find(&d->pending, t->token)) { /* the cut ended, or never got its reply */
            if (t->token || now_s() - t->t_req > 5)
                release(t);
            continue;
        }
        if (t->P && !t->launched && !t->dry)
            follow(d, t);
    }
}

static void trigger_status(struct daemon *d, void *st, json_t *o)
{
    struct triggers *s = st;
    json_t *a = json_array();
    for (int i = 0; i < HELD; i++)
        if (s->t[i].used && !s->t[i].dry && pending_find(&d->pending, s->t[i].token))
            json_array_append_new(a, trig_json(d, &s->t[i]));
    json_object_set_new(o, "triggers", a);
}

static int trigger_start(struct daemon *d, void **st, char *err, size_t n)
{
    struct triggers *s = calloc(1, sizeof *s);
    if (!s) {
        snprintf(err, n, "trigger: out of memory");
        return -1;
    }
    *st = s;
    cuts_set_trigger(d, &ops);
    return 0;
}

static void trigger_stop(struct daemon *d, void *st)
{
    struct triggers *s = st;
    cuts_set_trigger(d, NULL);
    for (int i = 0; i < HELD; i++)
        if (s->t[i].used)
            release(&s->t[i]);
    free(s);
}

static const struct subsystem trigger_subsystem = {
    .name = "trigger",
    .order = 45, /* after the cuts and the tracker, whose services it uses */
    .start = trigger_start,
    .tick = trigger_tick,
    .status = trigger_status,
    .stop = trigger_stop,
};
FESLAD_SUBSYSTEM(trigger_subsystem)
