/* motion.c — the motion thread (see motion.h). */
#include "motion.h"

#include "delivery.h"
#include "fesla-driver-util.h"
#include "log.h"

#include <errno.h>
#include <stdarg.h>
#include <math.h>
#include <pthread.h>
#include <sched.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#define SNAPSHOT_NS 20000000LL /* 20 ms between snapshots */
#define POLL_MS 2              /* how often a running cut is checked */

int64_t mono_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

int64_t unix_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_REALTIME, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

void job_free(struct job *j)
{
    if (!j)
        return;
    prepared_unref(j->prep);
    free(j->trace);
    free(j);
}

struct ctx {
    struct motion *m;
    void *sock;
    int64_t last_snap;
    struct job *running;
};

static void send_msg(struct ctx *c, const struct motion_msg *msg, int wait)
{
    zmq_send(c->sock, msg, sizeof *msg, wait ? 0 : ZMQ_DONTWAIT);
}

/* Read the devices and tell the control thread, at most every SNAPSHOT_NS unless forced;
 * returns 1 (and the snapshot in *out if given) when it read them. */
static int snapshot(struct ctx *c, int force, struct motion_msg *out)
{
    int64_t now = fesla_now_ns();
    atomic_store(&c->m->heartbeat_ns, now);
    if (!force && now - c->last_snap < SNAPSHOT_NS)
        return 0;
    c->last_snap = now;
    struct instrument *in = c->m->in;
    struct motion_msg msg = {.type = MSG_SNAPSHOT};
    struct motion_snapshot *s = &msg.snap;
    s->t_ns = now;
    struct fesla_derr e = {0, ""};
    s->stage_ok = in->stage->ops->status(in->stage, &s->stage, &e) == FESLA_OK;
    /* the trail for cameras that do not know the stage; a cut leaves its trace there instead */
    if (s->stage_ok && !(c->running && c->running->kind == JOB_CUT))
        trail_add(&in->trail, now, s->stage.position_um);
    if (!s->stage_ok) {
        msg.code = e.code;
        snprintf(msg.message, sizeof msg.message, "%s", e.message);
    }
    s->shutter_ok = in->shutter->ops->status(in->shutter, &s->shutter, &e) == FESLA_OK;
    if (!s->shutter_ok && s->stage_ok) {
        msg.code = e.code;
        snprintf(msg.message, sizeof msg.message, "%s", e.message);
    }
    s->busy = c->running ? c->running->kind : 0;
    s->cut_id = c->running && c->running->kind == JOB_CUT ? c->running->cut_id : 0;
    send_msg(c, &msg, 0);
    if (out)
        *out = msg;
    return 1;
}

/* Beam first, then report: the control thread learns of it only after the light is off. */
static void fault(struct ctx *c, int code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void fault(struct ctx *c, int code, const char *fmt, ...)
{
    instrument_beam_safe(c->m->in);
    c->m->in->stage->ops->safe(c->m->in->stage);
    atomic_store(&c->m->fault, 1);
    struct motion_msg msg = {.type = MSG_FAULT, .code = code};
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg.message, sizeof msg.message, fmt, ap);
    va_end(ap);
    log_error("fault: %s", msg.message);
    send_msg(c, &msg, 1);
}

/* Errors that mean the instrument can no longer be trusted, as opposed to a refused request. */
static int is_device_fault(int code)
{
    return code != FESLA_E_INVALID && code != FESLA_E_RANGE && code != FESLA_E_BUSY &&
           code != FESLA_E_UNSUPPORTED;
}

static void job_error(struct job *j, const char *code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void job_error(struct job *j, const char *code, const char *fmt, ...)
{
    j->ok = 0;
    snprintf(j->code, sizeof j->code, "%s", code);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(j->message, sizeof j->message, fmt, ap);
    va_end(ap);
}

static void sleep_ns(int64_t ns)
{
    struct timespec ts = {ns / 1000000000, ns % 1000000000};
    while (nanosleep(&ts, &ts) == -1 && errno == EINTR)
        ;
}

/* Wait until the stage is within tol of target on every axis: FESLA_OK, -1 when timeout_ms
 * passed first (*off says how far it was), or the device's error. */
static int settle(struct ctx *c, const double target[3], double tol, double timeout_ms,
                  double *off, struct fesla_derr *e)
{
    struct fesla_stage *st = c->m->in->stage;
    int64_t until = fesla_now_ns() + (int64_t)(timeout_ms * 1e6);
    for (;;) {
        struct fesla_stage_status s;
        int rc = st->ops->status(st, &s, e);
        if (rc)
            return rc;
        *off = 0;
        for (int k = 0; k < 3; k++)
            *off = fmax(*off, fabs(s.position_um[k] - target[k]));
        /* near the target and no longer moving: a ringing stage passes through the target on
         * its way to an overshoot, and position alone would call that settled */
        if (*off <= tol && !(s.moving & 7))
            return FESLA_OK;
        if (fesla_now_ns() >= until)
            return -1;
        snapshot(c, 0, NULL);
        sleep_ns(1000000);
    }
}

static void run_move(struct ctx *c, struct job *j)
{
    struct fesla_stage *st = c->m->in->stage;
    struct fesla_derr e = {0, ""};
    int rc = st->ops->move(st, j->target, &e);
    if (rc) {
        if (is_device_fault(rc))
            fault(c, rc, "stage.move: %s", e.message);
        job_error(j, is_device_fault(rc) ? "device_error" : "invalid_argument", "%s", e.message);
        j->fault = is_device_fault(rc);
        return;
    }
    j->ok = 1;
    if (!j->wait)
        return;
    double off;
    rc = settle(c, j->target, c->m->safety.settle_um, 1000, &off, &e);
    if (rc < 0)
        snprintf(j->message, sizeof j->message, "not settled after 1 s: %.3g um from the target",
                 off); /* the move stands; the reply says how far it got */
    else if (rc) {
        fault(c, rc, "stage: %s", e.message);
        job_error(j, "device_error", "%s", e.message);
        j->fault = 1;
    }
}

static void run_clear(struct ctx *c, struct job *j)
{
    struct instrument *in = c->m->in;
    struct fesla_derr e = {0, ""};
    struct fesla_stage_status ss;
    struct fesla_shutter_status sh;
    struct fesla_gate_status gs;
    int rc = in->stage->ops->clear_fault(in->stage, &e);
    if (!rc)
        rc = in->stage->ops->status(in->stage, &ss, &e);
    if (!rc)
        rc = in->shutter->ops->status(in->shutter, &sh, &e);
    if (!rc)
        rc = in->gate->ops->status(in->gate, &gs, &e);
    if (!rc && ss.fault)
        rc = fesla_fail(&e, ss.fault, "stage: still reports a %s fault", fesla_status_name(ss.fault));
    if (!rc && sh.state != FESLA_SHUTTER_CLOSED && !sh.external)
        rc = fesla_fail(&e, FESLA_E_STATE, "shutter: still not closed");
    if (rc) {
        job_error(j, "fault", "the cause is still there: %s", e.message);
        return;
    }
    instrument_beam_safe(in); /* stays safe; the picker is connected again only by a cut */
    atomic_store(&c->m->fault, 0);
    j->ok = 1;
}

/* ---- cuts --------------------------------------------------------------------------------- */

struct run {
    struct ctx *c;
    struct job *j;
    const struct prepared *P;
    struct delivery dl;
    double (*pulse)[3];          /* delivered pulses, sample frame: coverage after the cut */
    size_t npulse, pulse_cap;
    struct fesla_trace_sample *tr;
    size_t ntr;
    double tol;
    int64_t t_start;
    double dwell_um;
    size_t dwell_w;
};

/* Stop the beam and the wave now; the record of what happened is kept. */
static void stop_beam(struct run *r, int status, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static void stop_beam(struct run *r, int status, const char *fmt, ...)
{
    struct instrument *in = r->c->m->in;
    instrument_beam_safe(in);
    struct fesla_derr e;
    in->stage->ops->abort(in->stage, &e);
    long long when = atomic_load(&r->j->abort_ns); /* the control thread may have been first */
    double t = ((when ? when : fesla_now_ns()) - r->t_start) * 1e-9;
    if (r->dl.r.stop_at_s > t) /* nothing passes the picker after this */
        r->dl.r.stop_at_s = t;
    r->j->status = status;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(r->j->reason, sizeof r->j->reason, fmt, ap);
    va_end(ap);
}

/* New recorder samples: judge the pulses they complete and, while the beam may still be on
 * (check), compare the stage with the plan and look for a dwell. Returns 1 when the beam had
 * to be stopped or the recorder could not be read. */
static int monitor(struct run *r, int check)
{
    struct fesla_stage *st = r->c->m->in->stage;
    size_t got = 0;
    struct fesla_derr e = {0, ""};
    int rc = st->ops->read_trace(st, r->ntr, r->tr + r->ntr, r->P->n - r->ntr, &got, &e);
    if (rc && !check)
        return 1;
    if (rc) {
        stop_beam(r, CUT_FAILED, "stage: reading the data recorder: %s", e.message);
        fault(r->c, rc, "stage: %s", e.message);
        r->j->fault = 1;
        return 1;
    }
    if (!got)
        return 0;
    size_t first = r->ntr;
    r->ntr += got;
    for (size_t i = first; i < r->ntr; i++) /* 1 kHz is plenty for a frame's mid-exposure */
        if (r->tr[i].n % (int64_t)(r->P->opt.rate_hz / 1000 > 1 ? r->P->opt.rate_hz / 1000 : 1) == 0)
            trail_add(&r->c->m->in->trail, r->t_start + (int64_t)((double)r->tr[i].n * 1e9 / r->P->opt.rate_hz),
                      r->tr[i].act_um);
    if (delivery_feed(&r->dl, r->tr + first, got)) {
        stop_beam(r, CUT_FAILED, "out of memory while judging pulses");
        return 1;
    }
    if (!check)
        return 0;
    if (r->dl.worst_new_um > r->tol) {
        stop_beam(r, CUT_ABORTED,
                  "a pulse landed %.3f um from the surface, beyond the tolerance of %.3f um",
                  r->dl.worst_new_um, r->tol);
        fault(r->c, FESLA_E_FOLLOWING, "cut %u: %s", r->j->cut_id, r->j->reason);
        r->j->fault = 1;
        return 1;
    }
    const struct prepared *P = r->P;
    for (size_t i = first; i < r->ntr; i++) {
        size_t n = (size_t)r->tr[i].n < P->n ? (size_t)r->tr[i].n : P->n - 1;
        double dev = 0;
        for (int k = 0; k < 3; k++)
            dev = fmax(dev, fabs(r->tr[i].act_um[k] - P->pred[n][k]));
        if (dev > r->c->m->safety.max_deviation_um) {
            stop_beam(r, CUT_ABORTED,
                      "the stage is %.3g um from the planned motion at t = %.4f s "
                      "([safety] max_deviation_um = %g)",
                      dev, n / P->opt.rate_hz, r->c->m->safety.max_deviation_um);
            fault(r->c, FESLA_E_FOLLOWING, "cut %u: %s", r->j->cut_id, r->j->reason);
            r->j->fault = 1;
            return 1;
        }
        /* dwell: gate on over the whole window and the focus has hardly moved */
        if (i >= r->dwell_w) {
            int on = 1;
            for (size_t q = i - r->dwell_w; q <= i && on; q++)
                on = (r->tr[q].lines & FESLA_LINE_GATE) != 0;
            if (on) {
                double d2 = 0;
                for (int k = 0; k < 3; k++)
                    d2 += pow(r->tr[i].act_um[k] - r->tr[i - r->dwell_w].act_um[k], 2);
                if (sqrt(d2) < r->dwell_um) {
                    stop_beam(r, CUT_ABORTED, "the focus dwelt: %.3g um in %.3g ms with the gate on",
                              sqrt(d2), r->c->m->safety.dwell_ms);
                    fault(r->c, FESLA_E_STATE, "cut %u: %s", r->j->cut_id, r->j->reason);
                    r->j->fault = 1;
                    return 1;
                }
            }
        }
    }
    return 0;
}

static void keep_pulse(void *ctx, double t, const double p[3], double e)
{
    (void)t, (void)e;
    struct run *r = ctx;
    if (r->npulse == r->pulse_cap) {
        size_t cap = r->pulse_cap ? 2 * r->pulse_cap : 4096;
        double(*np)[3] = realloc(r->pulse, cap * sizeof *np);
        if (!np)
            return; /* coverage then counts fewer pulses: never more than were delivered */
        r->pulse = np, r->pulse_cap = cap;
    }
    memcpy(r->pulse[r->npulse++], p, sizeof r->pulse[0]);
}

/* Coverage costs a sampling of the whole surface: done once the beam is safe, not before the
 * wave starts (it would delay the cut) nor while it runs. */
static void judge(struct run *r)
{
    delivery_result(&r->dl, &r->j->measured);
    r->j->measured.coverage = -1;
    fesla_placement *pl = fesla_placement_new(r->P->pattern, 1);
    if (!pl)
        return;
    for (size_t i = 0; i < r->npulse; i++)
        fesla_placement_add(pl, r->pulse[i]);
    fesla_placement_stats s;
    fesla_placement_result(pl, &s);
    r->j->measured.coverage = s.coverage;
    fesla_placement_free(pl);
}

static void record(struct run *r)
{
    const struct prepared *P = r->P;
    struct job *j = r->j;
    j->executed = r->ntr;
    j->trace = malloc((r->ntr ? r->ntr : 1) * sizeof *j->trace);
    if (!j->trace)
        return;
    for (size_t i = 0; i < r->ntr; i++) {
        double t = r->tr[i].n / P->opt.rate_hz, p[3];
        calibration_to_sample(&P->cal, P->anchor, r->tr[i].act_um, p);
        double *row = j->trace[i];
        row[0] = t, row[1] = p[0], row[2] = p[1], row[3] = p[2];
        row[4] = delivery_gate_at(&r->dl, t);
        row[5] = delivery_shutter_at(&r->dl, t);
    }
    j->ntrace = r->ntr;
}

static void run_cut(struct ctx *c, struct job *j)
{
    struct motion *m = c->m;
    struct instrument *in = m->in;
    const struct prepared *P = j->prep;
    struct fesla_derr e = {0, ""};
    int rc;
    j->ok = 1;
    j->status = CUT_FAILED;
    j->pulses_counted = -1;
    j->first_pulse_s = -1;
    if (atomic_load(&m->fault)) {
        snprintf(j->reason, sizeof j->reason, "refused: the instrument is in fault");
        return;
    }
    int ab = atomic_load(&j->abort);
    if (ab) {
        j->status = CUT_ABORTED;
        snprintf(j->reason, sizeof j->reason, "aborted before it started");
        return;
    }
    double off;
    log_debug("cut %u: job received %.3f ms after the request", j->cut_id, (fesla_now_ns() - j->received_ns) * 1e-6);
    rc = settle(c, P->pos[0], m->safety.settle_um, m->safety.settle_timeout_ms, &off, &e);
    log_debug("cut %u: settled %.3f ms after the request", j->cut_id, (fesla_now_ns() - j->received_ns) * 1e-6);
    if (rc < 0) {
        snprintf(j->reason, sizeof j->reason,
                 "the stage did not settle at the start: %.3g um away after %g ms", off,
                 m->safety.settle_timeout_ms);
        return;
    } else if (rc) {
        snprintf(j->reason, sizeof j->reason, "stage: %s", e.message);
        fault(c, rc, "stage: %s", e.message);
        j->fault = 1;
        return;
    }
    struct fesla_wave w = {P->n, (const double(*)[3])P->pos, P->lines};
    if ((rc = in->stage->ops->load(in->stage, &w, &e))) {
        snprintf(j->reason, sizeof j->reason, "stage: loading the wave: %s", e.message);
        if (is_device_fault(rc)) {
            fault(c, rc, "stage: %s", e.message);
            j->fault = 1;
        }
        return;
    }
    /* a picker that keeps a log of its pulses counts them for the record; drain the old ones */
    struct fesla_gate_status g0;
    int counts = in->gate->ops->status(in->gate, &g0, &e) == FESLA_OK;
    {
        struct fesla_pulse old[512];
        size_t got = 0;
        int prc;
        while ((prc = in->gate->ops->read_pulses(in->gate, old, 512, &got, &e)) == FESLA_OK && got)
            ;
        if (prc == FESLA_E_UNSUPPORTED)
            counts = 0;
    }

    struct run r = {.c = c, .j = j, .P = P};
    r.tol = j->follow_tol_um > 0 ? j->follow_tol_um : P->tolerance_um;
    r.dwell_um = m->safety.dwell_speed_um_s * m->safety.dwell_ms * 1e-3;
    r.dwell_w = (size_t)ceil(m->safety.dwell_ms * 1e-3 * P->opt.rate_hz);
    r.tr = malloc(P->n * sizeof *r.tr);
    int line = in->shutter_info.external;
    struct delivery_rules rules = {P->opt.rate_hz, P->opt.rep_rate_hz, P->opt.gate_delay_s,
                                   P->opt.shutter_open_delay_s, P->opt.shutter_close_delay_s,
                                   line, 0, 1e30, 1e30};
    if (!r.tr || delivery_init(&r.dl, &rules, P->pattern, &P->cal, P->anchor, 0)) {
        free(r.tr);
        delivery_free(&r.dl);
        snprintf(j->reason, sizeof j->reason, "out of memory for the trace");
        return;
    }
    r.dl.on_pulse = keep_pulse;
    r.dl.ctx = &r;
    /* a line-driven shutter is armed the same way: open() connects it to the line under the
     * lease, so it follows the plan's shutter line only while this cut runs */
    int64_t lease_ns = m->safety.shutter_lease_ms * 1000000LL, t_open = 0, t_renew = 0;
    if ((rc = in->shutter->ops->open(in->shutter, (int)m->safety.shutter_lease_ms, &e))) {
        instrument_beam_safe(in);
        snprintf(j->reason, sizeof j->reason, "shutter: %s", e.message);
        fault(c, rc, "shutter: %s", e.message);
        j->fault = 1;
        goto out;
    }
    t_open = t_renew = fesla_now_ns();
    if ((rc = in->gate->ops->enable(in->gate, 1, &e))) {
        instrument_beam_safe(in);
        snprintf(j->reason, sizeof j->reason, "gate: %s", e.message);
        fault(c, rc, "gate: %s", e.message);
        j->fault = 1;
        goto out;
    }
    /* start as soon as possible, but late enough that the blade is fully open (with a margin)
     * before the first gated sample */
    int64_t start_at = 0;
    if (!line && P->first_gate_s >= 0) {
        int64_t need = t_open + (int64_t)((P->opt.shutter_open_delay_s + 0.5e-3 - P->first_gate_s) * 1e9);
        if (need > fesla_now_ns())
            start_at = need;
    }
    if (atomic_load(&j->abort) || (rc = in->stage->ops->start(in->stage, start_at, &r.t_start, &e))) {
        instrument_beam_safe(in);
        if (atomic_load(&j->abort)) {
            j->status = CUT_ABORTED;
            snprintf(j->reason, sizeof j->reason, "aborted before it started");
        } else {
            snprintf(j->reason, sizeof j->reason, "stage: starting the wave: %s", e.message);
            fault(c, rc, "stage: %s", e.message);
            j->fault = 1;
        }
        goto out;
    }
    j->t_start_ns = r.t_start;
    j->t_start_unix_ns = wall_from_mono(r.t_start);
    r.dl.r.shutter_open_at_s = line ? 0 : (t_open - r.t_start) * 1e-9;
    c->running = j;
    struct motion_msg started = {.type = MSG_CUT_STARTED, .job = j};
    send_msg(c, &started, 1);

    int shutter_checked = line;
    for (;;) {
        rc = in->stage->ops->wait(in->stage, POLL_MS, &e);
        int64_t now = fesla_now_ns();
        if ((ab = atomic_load(&j->abort))) {
            static const char *why[] = {"", "aborted by a client", "disarmed", "arming expired",
                                        "a fault", "the daemon is stopping"};
            stop_beam(&r, CUT_ABORTED, "%s", why[ab]);
            break;
        }
        long long until = atomic_load(&m->armed_until_ns);
        if (rc != FESLA_OK && until < now) {
            stop_beam(&r, CUT_ABORTED, "arming expired during the cut");
            break;
        }
        if (monitor(&r, 1))
            break;
        if (rc == FESLA_OK) {
            j->status = CUT_DONE;
            break;
        }
        if (rc == FESLA_E_TIMEOUT) { /* still running, or a device that stopped answering? */
            struct fesla_stage_status ss;
            struct fesla_derr e2 = {0, ""};
            if ((rc = in->stage->ops->status(in->stage, &ss, &e2))) {
                stop_beam(&r, CUT_FAILED, "stage: %s", e2.message);
                fault(c, rc, "stage: %s", e2.message);
                j->fault = 1;
                break;
            }
        } else {
            stop_beam(&r, CUT_FAILED, "stage: %s", e.message);
            if (is_device_fault(rc)) {
                fault(c, rc, "cut %u: stage: %s", j->cut_id, e.message);
                j->fault = 1;
            }
            break;
        }
        if (now - t_renew > lease_ns / 4) {
            if ((rc = in->shutter->ops->renew(in->shutter, &e))) {
                stop_beam(&r, CUT_FAILED, "shutter: %s", e.message);
                fault(c, rc, "shutter: %s", e.message);
                j->fault = 1;
                break;
            }
            t_renew = now;
        }
        if (!line && !shutter_checked &&
            now - t_open > (int64_t)((P->opt.shutter_open_delay_s + 2e-3) * 1e9)) {
            struct fesla_shutter_status sh;
            struct fesla_derr e2 = {0, ""};
            shutter_checked = 1;
            if ((rc = in->shutter->ops->status(in->shutter, &sh, &e2)) ||
                sh.state != FESLA_SHUTTER_OPEN) {
                stop_beam(&r, CUT_FAILED, "shutter: %s", rc ? e2.message : "did not open");
                fault(c, rc ? rc : FESLA_E_STATE, "shutter: %s", rc ? e2.message : "did not open");
                j->fault = 1;
                break;
            }
        }
        snapshot(c, 0, NULL);
    }
    /* the beam path closes in order, then the rest of the record is collected */
    in->gate->ops->enable(in->gate, 0, &e);
    in->shutter->ops->close(in->shutter, &e);
    j->t_end_ns = fesla_now_ns();
    j->t_end_unix_ns = wall_ns();
    if (!line)
        r.dl.r.shutter_close_at_s = (j->t_end_ns - r.t_start) * 1e-9;
    /* the recorder's last samples: a completed cut is still judged on them (a last pulse off
     * the surface is reported as such), a stopped one only counted. A recorder may deliver
     * its last samples a little late (the sim's physics runs in 1 ms batches): read until it
     * has been quiet for 5 ms. */
    for (int quiet = 0, i = 0; quiet < 5 && i < 500 && r.ntr < P->n; i++) {
        size_t before = r.ntr;
        if (monitor(&r, j->status == CUT_DONE))
            break;
        quiet = r.ntr == before ? quiet + 1 : 0;
        if (r.ntr == before)
            sleep_ns(1000000);
    }
    delivery_finish(&r.dl);
    record(&r);
    judge(&r);
    j->first_pulse_s = r.dl.first_pulse_s;
    j->last_pulse_s = r.dl.last_pulse_s;
    struct fesla_gate_status g1;
    if (counts && in->gate->ops->status(in->gate, &g1, &e) == FESLA_OK)
        j->pulses_counted = (int64_t)(g1.delivered - g0.delivered);
    /* the picker's own log, where it keeps one: when did the last pulse reach the sample */
    struct fesla_pulse pl[512];
    size_t got;
    while (in->gate->ops->read_pulses(in->gate, pl, 512, &got, &e) == FESLA_OK && got)
        for (size_t i = 0; i < got; i++)
            if (pl[i].delivered && pl[i].t_ns > j->last_pulse_ns)
                j->last_pulse_ns = pl[i].t_ns;
out:
    c->running = NULL;
    free(r.tr);
    free(r.pulse);
    delivery_free(&r.dl);
}

/* ---- the thread ------------------------------------------------------------------------------ */

static void set_realtime(struct motion *m)
{
    if (m->rt_priority <= 0) {
        log_info("motion thread: normal scheduling ([daemon] rt_priority = 0)");
        return;
    }
    struct sched_param sp = {.sched_priority = m->rt_priority};
    int rc = pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp);
    if (rc)
        log_warn("motion thread: SCHED_FIFO %d not permitted (%s); running with normal "
                 "scheduling, hardware timing is unaffected",
                 m->rt_priority, strerror(rc));
    else
        log_info("motion thread: SCHED_FIFO priority %d", m->rt_priority);
}

static void *motion_main(void *arg)
{
    struct motion *m = arg;
    struct ctx c = {.m = m};
    set_realtime(m);
    c.sock = m->sock;
    snapshot(&c, 1, NULL);
    while (!atomic_load(&m->quit)) {
        zmq_pollitem_t it = {c.sock, 0, ZMQ_POLLIN, 0};
        zmq_poll(&it, 1, 10);
        struct job *j = NULL;
        if ((it.revents & ZMQ_POLLIN) && zmq_recv(c.sock, &j, sizeof j, ZMQ_DONTWAIT) == sizeof j && j) {
            c.running = j;
            if (j->kind == JOB_MOVE)
                run_move(&c, j);
            else if (j->kind == JOB_CUT)
                run_cut(&c, j);
            else if (j->kind == JOB_CLEAR_FAULT)
                run_clear(&c, j);
            c.running = NULL;
            /* the state after the job first, so that a status asked for on its reply is fresh */
            snapshot(&c, 1, NULL);
            struct motion_msg done = {.type = MSG_JOB_DONE, .job = j};
            send_msg(&c, &done, 1);
            continue;
        }
        /* idle: watch the devices; one that stops answering is a fault with the beam off */
        struct motion_msg sn;
        if (snapshot(&c, 0, &sn) && !atomic_load(&m->fault)) {
            const struct motion_snapshot *s = &sn.snap;
            struct fesla_gate_status gs;
            struct fesla_derr ge = {0, ""};
            int grc = m->in->gate->ops->status(m->in->gate, &gs, &ge);
            if (!s->stage_ok || !s->shutter_ok)
                fault(&c, sn.code, "%s", sn.message);
            else if (grc)
                fault(&c, grc, "%s", ge.message);
            else if (s->stage.fault)
                fault(&c, s->stage.fault, "stage: reports a %s fault",
                      fesla_status_name(s->stage.fault));
            else if (!s->shutter.external && s->shutter.state == FESLA_SHUTTER_OPEN &&
                     !s->shutter.commanded_open)
                fault(&c, FESLA_E_STATE, "shutter: open although it was told to close");
        }
    }
    zmq_close(c.sock);
    return NULL;
}

int motion_start(struct motion *m, void *zctx, const char *endpoint, struct instrument *in,
                 const struct safety_cfg *safety, int rt_priority)
{
    m->zctx = zctx;
    snprintf(m->endpoint, sizeof m->endpoint, "%s", endpoint);
    m->in = in;
    m->safety = *safety;
    m->rt_priority = rt_priority;
    atomic_init(&m->armed_until_ns, 0);
    atomic_init(&m->heartbeat_ns, fesla_now_ns());
    atomic_init(&m->fault, 0);
    atomic_init(&m->quit, 0);
    /* connected here, before the thread runs: nothing either side sends is lost */
    m->sock = zmq_socket(zctx, ZMQ_PAIR);
    zmq_connect(m->sock, endpoint);
    return pthread_create(&m->thread, NULL, motion_main, m) ? -1 : 0;
}

void motion_stop(struct motion *m)
{
    atomic_store(&m->quit, 1);
    pthread_join(m->thread, NULL);
}
