/* cut.c — executing a cut on the motion thread (see motion.h), in named phases:
 *
 *   settle      the stage at the plan's start, no longer moving;
 *   load        the wave (setpoints and trigger lines) into the stage;
 *   arm_record  the picker's old pulse log drained, the pulse reconstruction ready;
 *   open_beam   the shutter opened on its lease, the picker handed to the gate line;
 *   start       the wave started, late enough for the blade to be fully open;
 *   watch       every POLL_MS until the wave ends: the recorder read and every pulse judged,
 *               the lease renewed, the devices checked;
 *   close_beam  the picker disconnected, the shutter closed;
 *   collect     the recorder's last samples, the trace, placement and coverage, the picker's
 *               own count.
 * Whatever goes wrong in any phase goes through trip(), the one way to stop the beam: the
 * picker and the shutter made safe, the wave stopped, the moment recorded (nothing passes the
 * picker after it), the status and reason set and, for a device fault, the fault raised.
 * Motion thread.
 */
#include "motion_internal.h"

#include "delivery.h"
#include "fesla-driver-util.h"
#include "log.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define POLL_MS 2 /* how often a running cut is checked */
#define PROGRESS_NS 100000000LL /* the trace so far goes to the record this often */

struct run {
    struct motion_ctx *c;
    struct job *j;
    struct instrument *in;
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
    int line;                    /* the shutter follows the wave's shutter line */
    int counts;                  /* the picker counts its pulses */
    struct fesla_gate_status g0; /* its counters before the cut */
    int64_t lease_ns, t_open, t_renew;
    int tripped;
    int gate_failed;             /* the picker itself failed: its safe() may not have reached it */
    size_t sent;                 /* trace rows already sent to the record while running */
    int64_t t_sent;
};

/* A driver's message without its device's name in front, when we put it there ourselves. */
static const char *bare(const char *dev, const char *m)
{
    size_t n = strlen(dev);
    return !strncmp(m, dev, n) && m[n] == ':' && m[n + 1] == ' ' ? m + n + 2 : m;
}

/* Stop the beam by every path and say why; with code (an enum fesla_status) it is a fault. */
static void trip(struct run *r, int status, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static void trip(struct run *r, int status, int code, const char *fmt, ...)
{
    struct instrument *in = r->in;
    long long zero = 0; /* from here until abort_ns every path is closed */
    atomic_compare_exchange_strong(&r->j->abort_from_ns, &zero, fesla_now_ns());
    instrument_beam_safe(in);
    int64_t shut = fesla_now_ns(); /* the shutter has been told to close by now */
    struct fesla_derr e;
    in->stage->ops->abort(in->stage, &e);
    zero = 0;
    atomic_compare_exchange_strong(&r->j->abort_ns, &zero, fesla_now_ns());
    if (r->t_start) {
        /* the control thread or the watchdog may have been first */
        long long when = atomic_load(&r->j->abort_from_ns);
        double t = ((when ? when : fesla_now_ns()) - r->t_start) * 1e-9;
        if (!r->gate_failed && r->dl.r.stop_at_s > t) /* nothing passes the picker after this */
            r->dl.r.stop_at_s = t;
        /* a failed picker is not trusted to have closed: the record follows the gate line, which
         * the stage drops when it stops, and the shutter told to close now */
        double ts = (shut - r->t_start) * 1e-9;
        if (r->gate_failed && !r->line && r->dl.r.shutter_close_at_s > ts)
            r->dl.r.shutter_close_at_s = ts;
    }
    r->tripped = 1;
    r->j->status = status;
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(r->j->reason, sizeof r->j->reason, fmt, ap);
    va_end(ap);
    if (code) {
        motion_fault(r->c, code, "cut %u: %s", r->j->cut_id, r->j->reason);
        r->j->fault = 1;
    }
}

/* The watchdog (watchdog.h) already closed the beam because a device, or this thread, was
 * silent too long: end the cut as failed, with the fault. 1 when it had. */
static int silent(struct run *r, int rc, const struct fesla_derr *e)
{
    int dev;
    struct watchdog *wd = &r->c->m->wd;
    if (r->tripped || !watchdog_tripped(wd, &dev))
        return r->tripped;
    r->gate_failed = dev == WATCH_GATE;
    const char *name = watchdog_device_name(dev);
    /* what the call said when it came back at last, if it failed: the cause behind the silence */
    trip(r, CUT_FAILED, rc ? rc : FESLA_E_TIMEOUT,
         "%s: timeout: no answer within %d ms during the cut ([safety] device_timeout_ms)%s%s",
         name, wd->timeout_ms, rc ? "; then: " : "", rc ? bare(name, e->message) : "");
    return 1;
}

/* A device call the watchdog times; _UNTIL: one that may wait inside until a given moment. */
#define WATCHED(r, dev, call) (watchdog_call(&(r)->c->m->wd, (dev)), watched_end((r), (call)))
#define WATCHED_UNTIL(r, dev, at, call)                                                            \
    (watchdog_call_until(&(r)->c->m->wd, (dev), (at)), watched_end((r), (call)))
static int watched_end(struct run *r, int rc)
{
    watchdog_alive(&r->c->m->wd);
    return rc;
}

static const char *const why_aborted[] = {"", "aborted by a client", "disarmed", "arming expired",
                                          "a fault", "the daemon is stopping"};

/* An abort came (the control thread sets the reason before it closes the beam): a device that
 * looks wrong now may only have been made safe, so the abort is the cause. 1 when there was. */
static int aborted(struct run *r)
{
    int ab = atomic_load(&r->j->abort);
    if (!ab || r->tripped)
        return r->tripped;
    trip(r, CUT_ABORTED, 0, "%s", why_aborted[ab >= 0 && ab <= ABORT_EXIT ? ab : 0]);
    return 1;
}

/* ---- watching the wave ------------------------------------------------------------------------ */

/* The stage against the plan, and the dwell rule, for recorder sample i; 1 when tripped. */
static int check_sample(struct run *r, size_t i)
{
    const struct prepared *P = r->P;
    const struct safety_cfg *sf = &r->c->m->safety;
    size_t n = (size_t)r->tr[i].n < P->n ? (size_t)r->tr[i].n : P->n - 1;
    double dev = 0;
    for (int k = 0; k < 3; k++)
        dev = fmax(dev, fabs(r->tr[i].act_um[k] - P->pred[n][k]));
    if (dev > sf->max_deviation_um) {
        trip(r, CUT_ABORTED, FESLA_E_FOLLOWING,
             "the stage is %.3g um from the planned motion at t = %.4f s ([safety] max_deviation_um = %g)",
             dev, n / P->opt.rate_hz, sf->max_deviation_um);
        return 1;
    }
    /* dwell: gate on over the whole window and the focus has hardly moved */
    if (i < r->dwell_w)
        return 0;
    for (size_t q = i - r->dwell_w; q <= i; q++)
        if (!(r->tr[q].lines & FESLA_LINE_GATE))
            return 0;
    /* How far it went: the mean of the window's last quarter against its first. Two single
     * samples would let the sensor's noise (a few nm each) fake a dwell on the slowest legal
     * motion; the means have half the noise or less, and a steady motion moves them 3/4 of
     * the window apart. */
    size_t q4 = r->dwell_w / 4 ? r->dwell_w / 4 : 1, a = i - r->dwell_w, b = i + 1 - q4;
    double d2 = 0;
    for (int k = 0; k < 3; k++) {
        double m0 = 0, m1 = 0;
        for (size_t q = 0; q < q4; q++)
            m0 += r->tr[a + q].act_um[k], m1 += r->tr[b + q].act_um[k];
        d2 += pow((m1 - m0) / (double)q4, 2);
    }
    double moved = sqrt(d2) * (double)r->dwell_w / (double)(b - a);
    if (moved >= r->dwell_um)
        return 0;
    trip(r, CUT_ABORTED, FESLA_E_STATE, "the focus dwelt: %.3g um in %.3g ms with the gate on",
         moved, sf->dwell_ms);
    return 1;
}

/* New recorder samples: judge the pulses they complete and, while the beam may still be on
 * (check), compare the stage with the plan and look for a dwell. Returns 1 when the beam had
 * to be stopped or the recorder could not be read. */
static int monitor(struct run *r, int check)
{
    struct fesla_stage *st = r->in->stage;
    size_t got = 0;
    struct fesla_derr e = {0, ""};
    int rc = WATCHED(r, WATCH_STAGE, st->ops->read_trace(st, r->ntr, r->tr + r->ntr, r->P->n - r->ntr, &got, &e));
    if (check && silent(r, rc, &e))
        return 1;
    if (rc && !check)
        return 1;
    if (rc) {
        trip(r, CUT_FAILED, rc, "stage: reading the data recorder: %s", bare("stage", e.message));
        return 1;
    }
    if (!got)
        return 0;
    size_t first = r->ntr;
    r->ntr += got;
    int64_t every = r->P->opt.rate_hz / 1000 > 1 ? (int64_t)(r->P->opt.rate_hz / 1000) : 1;
    for (size_t i = first; i < r->ntr; i++) /* 1 kHz is plenty for a frame's mid-exposure */
        if (r->tr[i].n % every == 0)
            trail_add(&r->in->trail, r->t_start + (int64_t)((double)r->tr[i].n * 1e9 / r->P->opt.rate_hz),
                      r->tr[i].act_um, 0);
    if (delivery_feed(&r->dl, r->tr + first, got)) {
        trip(r, CUT_FAILED, 0, "out of memory while judging pulses");
        return 1;
    }
    if (!check)
        return 0;
    if (r->dl.worst_new_um > r->tol) {
        trip(r, CUT_ABORTED, FESLA_E_FOLLOWING,
             "a pulse landed %.3f um from the surface, beyond the tolerance of %.3f um",
             r->dl.worst_new_um, r->tol);
        return 1;
    }
    for (size_t i = first; i < r->ntr; i++)
        if (check_sample(r, i))
            return 1;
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

/* ---- the phases ------------------------------------------------------------------------------ */

static int phase_settle(struct run *r)
{
    const struct safety_cfg *sf = &r->c->m->safety;
    struct job *j = r->j;
    struct fesla_derr e = {0, ""};
    double off;
    log_debug("cut %u: job received %.3f ms after the request", j->cut_id, (fesla_now_ns() - j->received_ns) * 1e-6);
    int rc = motion_settle(r->c, r->P->pos[0], sf->settle_um, sf->settle_timeout_ms, &off, &e);
    log_debug("cut %u: settled %.3f ms after the request", j->cut_id, (fesla_now_ns() - j->received_ns) * 1e-6);
    if (rc < 0)
        snprintf(j->reason, sizeof j->reason,
                 "the stage did not settle at the start: %.3g um away after %g ms", off,
                 sf->settle_timeout_ms);
    else if (rc)
        trip(r, CUT_FAILED, rc, "stage: %s", bare("stage", e.message));
    return rc ? -1 : 0;
}

static int phase_load(struct run *r)
{
    struct fesla_derr e = {0, ""};
    struct fesla_wave w = {r->P->n, (const double(*)[3])r->P->pos, r->P->lines};
    int rc = r->in->stage->ops->load(r->in->stage, &w, &e);
    if (rc)
        trip(r, CUT_FAILED, motion_is_device_fault(rc) ? rc : 0, "stage: loading the wave: %s",
             bare("stage", e.message));
    return rc ? -1 : 0;
}

/* A picker that keeps a log of its pulses counts them for the record: its counters now, its old
 * log drained; and the reconstruction of the pulses from the recorder, ready. */
static int phase_arm_record(struct run *r)
{
    struct instrument *in = r->in;
    const struct prepared *P = r->P;
    struct fesla_derr e = {0, ""};
    r->counts = in->gate->ops->status(in->gate, &r->g0, &e) == FESLA_OK;
    struct fesla_pulse old[512];
    size_t got = 0;
    int prc;
    while ((prc = in->gate->ops->read_pulses(in->gate, old, 512, &got, &e)) == FESLA_OK && got)
        ;
    if (prc == FESLA_E_UNSUPPORTED)
        r->counts = 0;
    r->tol = r->j->follow_tol_um > 0 ? r->j->follow_tol_um : P->tolerance_um;
    r->dwell_um = r->c->m->safety.dwell_speed_um_s * r->c->m->safety.dwell_ms * 1e-3;
    r->dwell_w = (size_t)ceil(r->c->m->safety.dwell_ms * 1e-3 * P->opt.rate_hz);
    r->tr = malloc(P->n * sizeof *r->tr);
    r->line = in->shutter_info.external;
    struct delivery_rules rules = {P->opt.rate_hz, P->opt.rep_rate_hz, P->opt.gate_delay_s,
                                   P->opt.shutter_open_delay_s, P->opt.shutter_close_delay_s,
                                   r->line, 0, 1e30, 1e30};
    if (!r->tr || delivery_init(&r->dl, &rules, P->pattern, &P->cal, P->anchor, 0)) {
        trip(r, CUT_FAILED, 0, "out of memory for the trace");
        return -1;
    }
    r->dl.on_pulse = keep_pulse;
    r->dl.ctx = r;
    return 0;
}

/* The shutter on its lease (a line-driven shutter is armed the same way: open() connects it
 * to the line under the lease, so it follows the plan's line only while this cut runs), then
 * the picker handed to the stage's gate line. */
static int phase_open_beam(struct run *r)
{
    struct instrument *in = r->in;
    struct fesla_derr e = {0, ""};
    const struct safety_cfg *sf = &r->c->m->safety;
    r->lease_ns = sf->shutter_lease_ms * 1000000LL;
    int rc = in->shutter->ops->open(in->shutter, (int)sf->shutter_lease_ms, &e);
    if (rc) {
        trip(r, CUT_FAILED, rc, "shutter: %s", bare("shutter", e.message));
        return -1;
    }
    r->t_open = r->t_renew = fesla_now_ns();
    /* from here the beam may come on: every device and this thread are watched */
    watchdog_arm(&r->c->m->wd, r->j->cut_id, &r->j->abort_ns, &r->j->abort_from_ns);
    if ((rc = WATCHED(r, WATCH_GATE, in->gate->ops->enable(in->gate, 1, &e))) || silent(r, rc, &e)) {
        if (r->tripped)
            return -1;
        r->gate_failed = 1;
        trip(r, CUT_FAILED, rc, "gate: %s", bare("gate", e.message));
        return -1;
    }
    return 0;
}

/* A phase-triggered cut (trigger.c) starts its wave at j->start_at_ns: wait for that moment
 * here, beam still off, until only the shutter's opening is left. A start that can no longer
 * be made by j->start_by_ns fails the cut: it never fires at the wrong phase. */
static int phase_wait(struct run *r)
{
    struct job *j = r->j;
    if (!j->start_at_ns)
        return 0;
    int64_t open_ns = r->line ? 0 : (int64_t)((r->P->opt.shutter_open_delay_s + 2e-3) * 1e9);
    for (;;) {
        int64_t now = fesla_now_ns(), go = j->start_at_ns - open_ns;
        if (atomic_load(&j->abort)) {
            trip(r, CUT_ABORTED, 0, "aborted before it started");
            return -1;
        }
        if (now > j->start_by_ns - open_ns) {
            trip(r, CUT_FAILED, 0, "trigger missed: ready %.1f ms after the wave had to start "
                 "(%.1f ms allowed); nothing was fired", (now + open_ns - j->start_at_ns) * 1e-6,
                 (j->start_by_ns - j->start_at_ns) * 1e-6);
            return -1;
        }
        if (now >= go)
            return 0;
        int64_t step = go - now < 1000000 ? go - now : 1000000;
        struct timespec ts = {0, (long)step};
        nanosleep(&ts, NULL);
    }
}

/* As soon as possible, but late enough that the blade is fully open (with a margin) before
 * the first gated sample; a triggered wave at its moment. */
static int phase_start(struct run *r)
{
    const struct prepared *P = r->P;
    struct fesla_derr e = {0, ""};
    int64_t start_at = 0, t0 = 0;
    if (!r->line && P->first_gate_s >= 0) {
        int64_t need = r->t_open + (int64_t)((P->opt.shutter_open_delay_s + 0.5e-3 - P->first_gate_s) * 1e9);
        if (need > fesla_now_ns())
            start_at = need;
    }
    if (r->j->start_at_ns && start_at < r->j->start_at_ns)
        start_at = r->j->start_at_ns;
    if (r->j->start_by_ns && start_at > r->j->start_by_ns) {
        trip(r, CUT_FAILED, 0, "trigger missed: the wave could start %.1f ms late at best; "
             "nothing was fired", (start_at - r->j->start_at_ns) * 1e-6);
        return -1;
    }
    if (atomic_load(&r->j->abort)) {
        trip(r, CUT_ABORTED, 0, "aborted before it started");
        return -1;
    }
    int64_t asked = fesla_now_ns();
    trail_depart(&r->in->trail, asked); /* from now on the stage may move */
    /* a driver may sleep inside start() until start_at (pi-gcs does) */
    int rc = WATCHED_UNTIL(r, WATCH_STAGE, start_at,
                           r->in->stage->ops->start(r->in->stage, start_at, &t0, &e));
    /* A start that failed or hung may still have set the wave going (the controller took
     * WGO, its answer was lost) with the picker enabled: the cut is filed from the moment it
     * was asked, with whatever its recorder and picker say, and its stop stamped on that
     * time line (trip() below). */
    if (rc)
        t0 = asked > start_at ? asked : start_at;
    r->t_start = t0;
    r->j->t_start_ns = t0;
    r->j->t_start_unix_ns = wall_from_mono(t0);
    r->dl.r.shutter_open_at_s = r->line ? 0 : (r->t_open - t0) * 1e-9;
    if (rc && !silent(r, rc, &e))
        trip(r, CUT_FAILED, rc, "stage: starting the wave: %s", bare("stage", e.message));
    r->c->running = r->j;
    r->c->tracing = 1;
    struct motion_msg started = {.type = MSG_CUT_STARTED, .job = r->j};
    motion_send(r->c, &started, 1);
    return rc ? -1 : 0;
}

/* The stage between two recorder reads: answering, no fault latched. 1 when tripped. */
static int check_stage(struct run *r)
{
    struct fesla_stage *st = r->in->stage;
    struct fesla_derr e = {0, ""};
    struct fesla_stage_status ss;
    int rc = WATCHED(r, WATCH_STAGE, st->ops->status(st, &ss, &e));
    if (silent(r, rc, &e))
        return 1;
    if (rc || ss.fault) {
        trip(r, CUT_FAILED, rc ? rc : ss.fault, "stage: %s",
             rc ? bare("stage", e.message) : fesla_status_name(ss.fault));
        return 1;
    }
    return 0;
}

/* The picker answering: one that is lost or silent can no longer be trusted to close, so the
 * shutter and the stage close the beam. 1 when tripped. */
static int check_gate(struct run *r)
{
    struct fesla_gate *g = r->in->gate;
    struct fesla_derr e = {0, ""};
    struct fesla_gate_status gs;
    int rc = WATCHED(r, WATCH_GATE, g->ops->status(g, &gs, &e));
    if (silent(r, rc, &e))
        return 1;
    if (rc) {
        r->gate_failed = 1;
        trip(r, CUT_FAILED, rc, "gate: %s", bare("gate", e.message));
        return 1;
    }
    return 0;
}

/* The shutter answering, its lease renewed, and (once it has had time to open) the blade
 * really open: a shutter that is lost, silent or not where it was told leaves the picker and
 * the stage to close the beam. 1 when tripped. */
static int check_shutter(struct run *r, int64_t now)
{
    struct fesla_shutter *sh = r->in->shutter;
    struct fesla_derr e = {0, ""};
    int rc = 0;
    if (now - r->t_renew > r->lease_ns / 4) {
        rc = WATCHED(r, WATCH_SHUTTER, sh->ops->renew(sh, &e));
        r->t_renew = now;
    }
    struct fesla_shutter_status ss;
    if (!rc)
        rc = WATCHED(r, WATCH_SHUTTER, sh->ops->status(sh, &ss, &e));
    if (silent(r, rc, &e))
        return 1;
    int opened = now - r->t_open > (int64_t)((r->P->opt.shutter_open_delay_s + 2e-3) * 1e9);
    if (!rc && !r->line && opened && ss.state != FESLA_SHUTTER_OPEN)
        rc = fesla_fail(&e, FESLA_E_STATE, "did not open");
    if (rc == FESLA_E_STATE && aborted(r)) /* shut by the abort; a lost link is still a fault */
        return 1;
    if (rc) {
        trip(r, CUT_FAILED, rc, "shutter: %s", bare("shutter", e.message));
        return 1;
    }
    return 0;
}

/* Every device, every turn of the watch: 1 when tripped. */
static int check_devices(struct run *r, int64_t now)
{
    return check_stage(r) || check_gate(r) || check_shutter(r, now);
}

/* Recorder sample i as the record keeps it: t, the sample frame, gate and shutter as they
 * acted on the beam (as far as known: a shutter still open counts as open). */
static void trace_row(const struct run *r, size_t i, double row[6])
{
    const struct prepared *P = r->P;
    double t = r->tr[i].n / P->opt.rate_hz, p[3];
    calibration_to_sample(&P->cal, P->anchor, r->tr[i].act_um, p);
    row[0] = t, row[1] = p[0], row[2] = p[1], row[3] = p[2];
    row[4] = delivery_gate_at(&r->dl, t);
    row[5] = delivery_shutter_at(&r->dl, t);
}

/* The trace so far to the control thread, so that the run file has it if the daemon dies
 * mid-cut. Never waits: a row that cannot go now goes with the next. */
static void progress(struct run *r, int64_t now)
{
    if (now - r->t_sent < PROGRESS_NS || r->ntr <= r->sent)
        return;
    r->t_sent = now;
    atomic_store(&r->j->pulses_so_far, (long long)r->npulse);
    size_t n = r->ntr - r->sent;
    struct motion_msg m = {.type = MSG_CUT_PROGRESS, .job = r->j, .nrows = n};
    if (!(m.rows = malloc(n * sizeof *m.rows)))
        return;
    for (size_t i = 0; i < n; i++)
        trace_row(r, r->sent + i, m.rows[i]);
    if (motion_send(r->c, &m, 0)) {
        free(m.rows);
        return;
    }
    r->sent += n;
}

static void phase_watch(struct run *r)
{
    struct job *j = r->j;
    for (;;) {
        struct fesla_derr e = {0, ""};
        int rc = WATCHED(r, WATCH_STAGE, r->in->stage->ops->wait(r->in->stage, POLL_MS, &e));
        int64_t now = fesla_now_ns();
        if (silent(r, rc != FESLA_E_TIMEOUT ? rc : 0, &e))
            return;
        if (aborted(r))
            return;
        long long until = atomic_load(&r->c->m->armed_until_ns);
        if (rc != FESLA_OK && until < now) {
            trip(r, CUT_ABORTED, 0, "%s", until ? "arming expired during the cut" : "disarmed");
            return;
        }
        if (monitor(r, 1))
            return;
        if (rc == FESLA_OK) {
            j->status = CUT_DONE;
            return;
        }
        if (rc != FESLA_E_TIMEOUT) { /* the wave failed */
            trip(r, CUT_FAILED, motion_is_device_fault(rc) ? rc : 0, "stage: %s", bare("stage", e.message));
            return;
        }
        if (check_devices(r, now)) /* still running, or a device that stopped answering? */
            return;
        motion_report(r->c, 0, NULL);
        progress(r, now);
    }
}

/* A barrier that did not confirm it closed at the end of the cut is a fault, and the beam is
 * made safe by every path again. Silence would leave it open: a shutter driver drops its
 * dead-man lease before it sends the close, so nothing else would ever shut it. */
static void close_failed(struct run *r, const char *dev, int rc, const struct fesla_derr *e)
{
    if (r->j->fault) /* already a fault, whose trip made every path safe */
        return;
    if (!r->tripped) {
        r->gate_failed = !strcmp(dev, "gate");
        trip(r, CUT_FAILED, rc, "%s: did not close at the end of the cut: %s", dev,
             bare(dev, e->message));
        return;
    }
    /* aborted or refused: keep why it ended, and raise the fault beside it */
    instrument_beam_safe(r->in);
    motion_fault(r->c, rc, "cut %u: %s: did not close: %s", r->j->cut_id, dev,
                 bare(dev, e->message));
    r->j->fault = 1;
}

static void phase_close_beam(struct run *r)
{
    struct fesla_derr eg = {0}, es = {0};
    int rg = WATCHED(r, WATCH_GATE, r->in->gate->ops->enable(r->in->gate, 0, &eg));
    int rs = WATCHED(r, WATCH_SHUTTER, r->in->shutter->ops->close(r->in->shutter, &es));
    watchdog_disarm(&r->c->m->wd);
    int rc = rg ? rg : rs;
    const struct fesla_derr *e = rg ? &eg : &es;
    silent(r, rc, e); /* the watchdog saw a call hang: it tripped, with the fault */
    if (rc)
        close_failed(r, rg ? "gate" : "shutter", rc, e);
    r->j->t_end_ns = fesla_now_ns();
    r->j->t_end_unix_ns = wall_ns();
    double closed = (r->j->t_end_ns - r->t_start) * 1e-9;
    if (!r->line && r->dl.r.shutter_close_at_s > closed)
        r->dl.r.shutter_close_at_s = closed;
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
    if (r->j->status == CUT_DONE && s.coverage < r->j->min_coverage) {
        r->j->status = CUT_INCOMPLETE;
        snprintf(r->j->reason, sizeof r->j->reason,
                 "coverage %.4f measured from the trace is below %.4f: the surface is not fully cut",
                 s.coverage, r->j->min_coverage);
    }
}

/* The trace in the sample frame, with gate and shutter as they acted on the beam. */
static void record(struct run *r)
{
    struct job *j = r->j;
    j->executed = r->ntr;
    j->trace = malloc((r->ntr ? r->ntr : 1) * sizeof *j->trace);
    if (!j->trace)
        return;
    for (size_t i = 0; i < r->ntr; i++)
        trace_row(r, i, j->trace[i]);
    j->ntrace = r->ntr;
}

/* The picker's own record: how many it delivered, and when the last one reached the sample. */
static void picker_record(struct run *r)
{
    struct instrument *in = r->in;
    struct fesla_derr e;
    struct fesla_gate_status g1;
    if (r->counts && in->gate->ops->status(in->gate, &g1, &e) == FESLA_OK)
        r->j->pulses_counted = (int64_t)(g1.delivered - r->g0.delivered);
    long long diff = (long long)r->j->pulses_counted - (long long)r->j->measured.pulses;
    if (r->j->pulses_counted < 0 && r->t_start)
        snprintf(r->j->pulses_note, sizeof r->j->pulses_note,
                 "the picker could not be read: pulses are the trace's reconstruction alone");
    else if (r->j->pulses_counted >= 0 && diff)
        snprintf(r->j->pulses_note, sizeof r->j->pulses_note,
                 "the picker counted %lld %s pulses than the stage's trace shows%s", llabs(diff),
                 diff > 0 ? "more" : "fewer", diff > 0 ? " (delivered after the trace ends)" : "");
    struct fesla_pulse pl[512];
    size_t got;
    while (in->gate->ops->read_pulses(in->gate, pl, 512, &got, &e) == FESLA_OK && got)
        for (size_t i = 0; i < got; i++)
            if (pl[i].delivered && pl[i].t_ns > r->j->last_pulse_ns)
                r->j->last_pulse_ns = pl[i].t_ns;
}

/* The recorder's last samples: a completed cut is still judged on them (a last pulse off the
 * surface is reported as such), a stopped one only counted. A recorder may deliver its last
 * samples a little late (the sim's physics runs in 1 ms batches): read until it has been quiet
 * for 5 ms. */
static void phase_collect(struct run *r)
{
    for (int quiet = 0, i = 0; quiet < 5 && i < 500 && r->ntr < r->P->n; i++) {
        size_t before = r->ntr;
        if (monitor(r, r->j->status == CUT_DONE))
            break;
        quiet = r->ntr == before ? quiet + 1 : 0;
        if (r->ntr == before)
            motion_sleep_ns(1000000);
    }
    delivery_finish(&r->dl);
    record(r);
    judge(r);
    model_check_cut(&r->P->model, r->P->opt.rate_hz, r->tr, r->ntr, &r->j->check);
    r->j->first_pulse_s = r->dl.first_pulse_s;
    r->j->last_pulse_s = r->dl.last_pulse_s;
    picker_record(r);
}

/* A device whose every call takes more than half the watchdog's budget would trip it in the
 * middle of a cut, beam on: refused before anything moves. The latency is the fastest of its
 * recent status calls, so load (which only slows calls) does not refuse a fast link. */
static int link_too_slow(struct run *r)
{
    static const char *const name[] = {"stage", "shutter", "gate"};
    int64_t ns;
    if (!r->c->nlink)
        motion_report(r->c, 1, NULL); /* no snapshot yet: time one now */
    int dev = motion_slowest_link(r->c, &ns);
    int budget_ms = r->c->m->wd.timeout_ms;
    if (dev < 0 || ns * 2 <= (int64_t)budget_ms * 1000000)
        return 0;
    snprintf(r->j->reason, sizeof r->j->reason,
             "refused: every %s call takes %.1f ms or more, over half of [safety] "
             "device_timeout_ms = %d: the watchdog would trip on it during the cut (a faster "
             "link: e.g. sc10 baud = 115200)", name[dev], ns * 1e-6, budget_ms);
    return 1;
}

void run_cut(struct motion_ctx *c, struct job *j)
{
    struct run r = {.c = c, .j = j, .in = c->m->in, .P = j->prep};
    j->ok = 1;
    j->status = CUT_FAILED;
    j->pulses_counted = -1;
    j->first_pulse_s = -1;
    if (atomic_load(&c->m->fault)) {
        snprintf(j->reason, sizeof j->reason, "refused: the instrument is in fault");
        return;
    }
    if (atomic_load(&j->abort)) {
        j->status = CUT_ABORTED;
        snprintf(j->reason, sizeof j->reason, "aborted before it started");
        return;
    }
    if (link_too_slow(&r))
        return;
    if (phase_settle(&r) == 0 && phase_load(&r) == 0 && phase_arm_record(&r) == 0 &&
        phase_wait(&r) == 0 && phase_open_beam(&r) == 0) {
        if (phase_start(&r) == 0)
            phase_watch(&r);
        if (r.t_start) { /* a start that failed too: it is filed, its beam confirmed shut */
            phase_close_beam(&r);
            phase_collect(&r);
        }
    }
    watchdog_disarm(&c->m->wd);
    c->running = NULL;
    c->tracing = 0;
    free(r.tr);
    free(r.pulse);
    delivery_free(&r.dl);
}
