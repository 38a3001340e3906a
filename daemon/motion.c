/* motion.c — the motion thread (see motion.h). */
#include "motion_internal.h"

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

const char *cut_status_name(int s)
{
    static const char *n[CUT_STATUSES] = {"running", "done", "aborted", "failed", "incomplete"};
    return s >= 0 && s < CUT_STATUSES ? n[s] : "failed";
}

void job_free(struct job *j)
{
    if (!j)
        return;
    prepared_unref(j->prep);
    free(j->trace);
    free(j);
}

int motion_send(struct motion_ctx *c, const struct motion_msg *msg, int wait)
{
    return zmq_send(c->sock, msg, sizeof *msg, wait ? 0 : ZMQ_DONTWAIT) == (int)sizeof *msg ? 0 : -1;
}

int motion_report(struct motion_ctx *c, int force, struct motion_msg *out)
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
    unsigned k = c->nlink++ % LINK_CALLS;
    s->stage_ok = in->stage->ops->status(in->stage, &s->stage, &e) == FESLA_OK;
    int64_t t1 = fesla_now_ns();
    c->link_ns[0][k] = t1 - now;
    /* the trail for cameras that do not know the stage; a running wave leaves its trace there
     * instead (until it starts, a cut's settling is snapshots like any other motion) */
    if (s->stage_ok && !c->tracing)
        trail_add(&in->trail, now, s->stage.position_um, !(s->stage.moving & 7) && s->stage.on_target == 7);
    if (!s->stage_ok) {
        msg.code = e.code;
        snprintf(msg.message, sizeof msg.message, "%s", e.message);
    }
    s->shutter_ok = in->shutter->ops->status(in->shutter, &s->shutter, &e) == FESLA_OK;
    int64_t t2 = fesla_now_ns();
    c->link_ns[1][k] = t2 - t1;
    if (!s->shutter_ok && s->stage_ok) {
        msg.code = e.code;
        snprintf(msg.message, sizeof msg.message, "%s", e.message);
    }
    s->gate_ok = in->gate->ops->status(in->gate, &s->gate, &e) == FESLA_OK;
    c->link_ns[2][k] = fesla_now_ns() - t2;
    if (!s->gate_ok && s->stage_ok && s->shutter_ok) {
        msg.code = e.code;
        snprintf(msg.message, sizeof msg.message, "%s", e.message);
    }
    s->busy = c->running ? c->running->kind : 0;
    s->cut_id = c->running && c->running->kind == JOB_CUT ? c->running->cut_id : 0;
    motion_send(c, &msg, 0);
    if (out)
        *out = msg;
    return 1;
}

int motion_slowest_link(const struct motion_ctx *c, int64_t *ns)
{
    unsigned n = c->nlink < LINK_CALLS ? c->nlink : LINK_CALLS;
    int worst = -1;
    *ns = 0;
    for (int d = 0; d < 3 && n; d++) {
        int64_t best = INT64_MAX;
        for (unsigned i = 0; i < n; i++)
            if (c->link_ns[d][i] < best)
                best = c->link_ns[d][i];
        if (worst < 0 || best > *ns)
            worst = d, *ns = best;
    }
    return worst;
}

void motion_fault(struct motion_ctx *c, int code, const char *fmt, ...)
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
    motion_send(c, &msg, 1);
}

int motion_is_device_fault(int code)
{
    return code != FESLA_E_INVALID && code != FESLA_E_RANGE && code != FESLA_E_BUSY &&
           code != FESLA_E_UNSUPPORTED;
}

void job_error(struct job *j, const char *code, const char *fmt, ...)
{
    j->ok = 0;
    snprintf(j->code, sizeof j->code, "%s", code);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(j->message, sizeof j->message, fmt, ap);
    va_end(ap);
}

void motion_sleep_ns(int64_t ns)
{
    struct timespec ts = {ns / 1000000000, ns % 1000000000};
    while (nanosleep(&ts, &ts) == -1 && errno == EINTR)
        ;
}

int motion_settle(struct motion_ctx *c, const double target[3], double tol, double timeout_ms,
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
        motion_report(c, 0, NULL);
        motion_sleep_ns(1000000);
    }
}

static void run_move(struct motion_ctx *c, struct job *j)
{
    struct fesla_stage *st = c->m->in->stage;
    struct fesla_derr e = {0, ""};
    trail_depart(&c->m->in->trail, fesla_now_ns()); /* from now on the stage may move */
    int rc = st->ops->move(st, j->target, &e);
    if (rc) {
        if (motion_is_device_fault(rc))
            motion_fault(c, rc, "stage.move: %s", e.message);
        job_error(j, motion_is_device_fault(rc) ? "device_error" : "invalid_argument", "%s", e.message);
        j->fault = motion_is_device_fault(rc);
        return;
    }
    j->ok = 1;
    if (!j->wait)
        return;
    double off;
    rc = motion_settle(c, j->target, c->m->safety.settle_um, 1000, &off, &e);
    if (rc < 0)
        snprintf(j->message, sizeof j->message, "not settled after 1 s: %.3g um from the target",
                 off); /* the move stands; the reply says how far it got */
    else if (rc) {
        motion_fault(c, rc, "stage: %s", e.message);
        job_error(j, "device_error", "%s", e.message);
        j->fault = 1;
    }
}

/* The shutter really moves: opened (with the picker disconnected, so nothing passes) and
 * closed again, each read back after its delay. A blade stuck open or closed fails here,
 * whatever fault it caused. A shutter on the stage's line cannot be moved by calls. */
static int retest_shutter(struct instrument *in, struct fesla_derr *e)
{
    struct fesla_shutter *sh = in->shutter;
    struct fesla_shutter_status s;
    int rc = sh->ops->status(sh, &s, e);
    if (rc || s.external)
        return rc;
    int64_t open_ns = (int64_t)(s.open_delay_s * 1e9) + 2000000;
    int64_t close_ns = (int64_t)(s.close_delay_s * 1e9) + 2000000;
    if ((rc = sh->ops->open(sh, 50, e)))
        return rc;
    motion_sleep_ns(open_ns);
    rc = sh->ops->status(sh, &s, e);
    int opened = !rc && s.state == FESLA_SHUTTER_OPEN;
    sh->ops->close(sh, e);
    if (rc)
        return rc;
    motion_sleep_ns(close_ns);
    if ((rc = sh->ops->status(sh, &s, e)))
        return rc;
    if (!opened)
        return fesla_fail(e, FESLA_E_STATE, "shutter: re-tested: does not open (stuck closed?)");
    if (s.state != FESLA_SHUTTER_CLOSED)
        return fesla_fail(e, FESLA_E_STATE, "shutter: re-tested: does not close (stuck open?)");
    return FESLA_OK;
}

/* fault.clear: every device answers, the stage's latch clears, the picker is disconnected,
 * and the shutter is moved and read back (the picker's count unchanged meanwhile), so that a
 * cause that is still there keeps the fault. */
static void run_clear(struct motion_ctx *c, struct job *j)
{
    struct instrument *in = c->m->in;
    struct fesla_derr e = {0, ""};
    struct fesla_stage_status ss;
    struct fesla_shutter_status sh;
    struct fesla_gate_status gs;
    instrument_beam_safe(in);
    int rc = in->stage->ops->clear_fault(in->stage, &e);
    if (!rc)
        rc = in->stage->ops->status(in->stage, &ss, &e);
    if (!rc)
        rc = in->gate->ops->status(in->gate, &gs, &e);
    if (!rc)
        rc = in->shutter->ops->status(in->shutter, &sh, &e);
    if (!rc && ss.fault)
        rc = fesla_fail(&e, ss.fault, "stage: still reports a %s fault", fesla_status_name(ss.fault));
    if (!rc && gs.enabled)
        rc = fesla_fail(&e, FESLA_E_STATE, "gate: still enabled after safe()");
    if (!rc && sh.state != FESLA_SHUTTER_CLOSED && !sh.external)
        rc = fesla_fail(&e, FESLA_E_STATE, "shutter: still not closed");
    if (!rc)
        rc = retest_shutter(in, &e);
    /* the blade was open for the test with only the picker (disabled) and the stopped stage's
     * line holding the beam: a picker that let anything through then is the cause itself */
    struct fesla_gate_status g1;
    if (!rc && !(rc = in->gate->ops->status(in->gate, &g1, &e)) && g1.passed != gs.passed)
        rc = fesla_fail(&e, FESLA_E_STATE, "gate: passed %llu pulses while disabled, during the "
                        "shutter's re-test", (unsigned long long)(g1.passed - gs.passed));
    if (rc) {
        instrument_beam_safe(in);
        job_error(j, "fault", "the cause is still there: %s", e.message);
        return;
    }
    instrument_beam_safe(in); /* stays safe; the picker is connected again only by a cut */
    atomic_store(&c->m->fault, 0);
    j->ok = 1;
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
    struct motion_ctx c = {.m = m};
    set_realtime(m);
    c.sock = m->sock;
    motion_report(&c, 1, NULL);
    while (!atomic_load(&m->quit)) {
        zmq_pollitem_t it = {c.sock, 0, ZMQ_POLLIN, 0};
        zmq_poll(&it, 1, 10);
        struct job *j = NULL;
        if ((it.revents & ZMQ_POLLIN) && zmq_recv(c.sock, &j, sizeof j, ZMQ_DONTWAIT) == sizeof j && j) {
            c.running = j;
            if (j->run)
                j->run(&c, j);
            else if (j->kind == JOB_MOVE)
                run_move(&c, j);
            else if (j->kind == JOB_CUT)
                run_cut(&c, j);
            else if (j->kind == JOB_CLEAR_FAULT)
                run_clear(&c, j);
            c.running = NULL;
            /* the state after the job first, so that a status asked for on its reply is fresh */
            motion_report(&c, 1, NULL);
            struct motion_msg done = {.type = MSG_JOB_DONE, .job = j};
            motion_send(&c, &done, 1);
            continue;
        }
        /* idle: watch the devices; one that stops answering is a fault with the beam off */
        struct motion_msg sn;
        if (motion_report(&c, 0, &sn) && !atomic_load(&m->fault)) {
            const struct motion_snapshot *s = &sn.snap;
            if (!s->stage_ok || !s->shutter_ok || !s->gate_ok)
                motion_fault(&c, sn.code, "%s", sn.message);
            else if (s->stage.fault)
                motion_fault(&c, s->stage.fault, "stage: reports a %s fault",
                      fesla_status_name(s->stage.fault));
            else if (!s->shutter.external && s->shutter.state == FESLA_SHUTTER_OPEN &&
                     !s->shutter.commanded_open)
                motion_fault(&c, FESLA_E_STATE, "shutter: open although it was told to close");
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
    if (watchdog_start(&m->wd, in, &m->fault, (int)safety->device_timeout_ms, rt_priority))
        return -1;
    return pthread_create(&m->thread, NULL, motion_main, m) ? -1 : 0;
}

void motion_stop(struct motion *m)
{
    atomic_store(&m->quit, 1);
    pthread_join(m->thread, NULL);
    watchdog_stop(&m->wd);
}
