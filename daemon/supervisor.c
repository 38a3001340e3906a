/* supervisor.c — the safety rules of DESIGN §6 as they touch the control thread.
 *
 *  1. The beam reaches the sample only during a plan's gated samples, while armed, with no
 *     fault: a cut starts only armed and fault-free (cuts.c), the picker follows the stage's
 *     gate line only while a cut runs (motion.c), and everything below stops it.
 *  2. Any fault, abort, lost device or exit closes the picker and the shutter first, then
 *     reports; a fault stays until fault.clear finds its cause gone.
 *  3. Arming expires: checked here every loop and by the executor itself.
 *  4. Dwell and following errors are caught by the executor from the stage's own record.
 * Its state is struct supervisor (d->sup). Control thread.
 */
#include "feslad.h"

#include "fesla-driver-util.h"
#include "log.h"

#include <stdio.h>
#include <string.h>

const char *supervisor_state(struct daemon *d)
{
    if (d->sup.fault)
        return "fault";
    if ((d->job && d->job->kind == JOB_CUT) || pending_of_kind(&d->pending, PENDING_CUT_PLAN))
        return "cutting";
    if (d->job && d->job->kind == JOB_MOVE)
        return "moving";
    const char *s = subsystems_state(d);
    return s ? s : "idle";
}

int supervisor_refuse_busy_or_fault(struct daemon *d, const struct request *r)
{
    if (d->sup.fault) {
        reply_error(r, "fault", NULL, "%s: refused in fault (%s); fault.clear first", r->cmd,
                    d->sup.fault_msg);
        return -1;
    }
    if (jobs_busy(d)) {
        reply_error(r, "busy", NULL, "%s: the instrument is %s", r->cmd, supervisor_state(d));
        return -1;
    }
    if (!d->have_snap) {
        reply_error(r, "busy", NULL, "%s: the instrument is still starting", r->cmd);
        return -1;
    }
    return 0;
}

double supervisor_arm_remaining(const struct daemon *d)
{
    if (!d->sup.armed_until_ns)
        return 0;
    double r = (d->sup.armed_until_ns - fesla_now_ns()) * 1e-9;
    return r > 0 ? r : 0;
}

void supervisor_publish_state(struct daemon *d, const char *reason)
{
    const char *st = supervisor_state(d);
    int armed = d->sup.armed_until_ns != 0;
    if (!reason && !strcmp(st, d->sup.last_state) && armed == d->sup.last_armed)
        return;
    snprintf(d->sup.last_state, sizeof d->sup.last_state, "%s", st);
    d->sup.last_armed = armed;
    json_t *ev = json_pack("{sssbsf}", "state", st, "armed", armed, "arm_remaining_s",
                           supervisor_arm_remaining(d));
    if (reason)
        json_object_set_new(ev, "reason", json_string(reason));
    publish(d, "state", ev);
}

void supervisor_abort(struct daemon *d, int reason)
{
    /* Two barriers: the motion thread (real-time, polling every few ms) trips on the flag, and
     * this thread stops the light itself without waiting for it. The flag goes first, so a
     * control thread held up here (a loaded machine, a page fault) still has the motion thread
     * close the beam, and an executor that finds the shutter closed knows why instead of
     * blaming the shutter. */
    long long zero = 0;
    int64_t t0 = fesla_now_ns();
    if (d->job) {
        atomic_store(&d->job->abort, reason);
        /* for the record: the picker passes nothing after its safe() is called, so the moment
         * just before the call ends the beam (the motion thread, if it tripped first, keeps its) */
        atomic_compare_exchange_strong(&d->job->abort_from_ns, &zero, t0);
    }
    instrument_beam_safe(&d->in);
    int64_t t1 = fesla_now_ns();
    zero = 0;
    if (d->job)
        atomic_compare_exchange_strong(&d->job->abort_ns, &zero, t1);
    if (d->job && d->job->kind != JOB_CLEAR_FAULT) /* a cut, a move, an identification's wave */
        d->in.stage->ops->safe(d->in.stage);
    if (t1 - t0 > 5000000)
        log_warn("abort: closing the beam took %.1f ms (the control thread was held up)", (t1 - t0) * 1e-6);
    for (struct pending *p = d->pending.head; p; p = p->next)
        if (p->kind == PENDING_CUT_PLAN)
            p->aborted = reason;
}

void supervisor_fault(struct daemon *d, int code, const char *message)
{
    supervisor_abort(d, ABORT_FAULT);
    atomic_store(&d->motion.fault, 1);
    if (d->sup.fault)
        return; /* the first cause is the one to report */
    d->sup.fault = 1;
    d->sup.fault_code = code;
    snprintf(d->sup.fault_msg, sizeof d->sup.fault_msg, "%s", message);
    d->sup.fault_t_unix_ns = wall_ns();
    d->sup.armed_until_ns = 0;
    atomic_store(&d->motion.armed_until_ns, 0);
    log_error("fault: %s (beam safe; fault.clear once the cause is gone)", message);
    publish(d, "fault", json_pack("{sssssb}", "code", fesla_status_name(code), "message", message,
                                  "active", 1));
    supervisor_publish_state(d, message);
}

void supervisor_arm(struct daemon *d, double seconds)
{
    d->sup.armed_until_ns = fesla_now_ns() + (int64_t)(seconds * 1e9);
    atomic_store(&d->motion.armed_until_ns, d->sup.armed_until_ns);
    log_info("armed for %.3g s", seconds);
    supervisor_publish_state(d, "armed");
}

void supervisor_disarm(struct daemon *d, int reason)
{
    if (!d->sup.armed_until_ns)
        return;
    /* the cut first, with its reason: the executor must not read the cleared arming as an
     * expiry before it sees why */
    if (d->job && d->job->kind == JOB_CUT)
        supervisor_abort(d, reason);
    d->sup.armed_until_ns = 0;
    atomic_store(&d->motion.armed_until_ns, 0);
    for (struct pending *p = d->pending.head; p; p = p->next)
        if (p->kind == PENDING_CUT_PLAN)
            p->aborted = reason;
    log_info("%s", reason == ABORT_EXPIRED ? "arming expired" : "disarmed");
    supervisor_publish_state(d, reason == ABORT_EXPIRED ? "arming expired" : "disarmed");
}

void supervisor_tick(struct daemon *d)
{
    char msg[200];
    if (watchdog_take(&d->motion.wd, msg, sizeof msg)) /* the beam is already off */
        supervisor_fault(d, FESLA_E_TIMEOUT, msg);
    if (d->sup.armed_until_ns && fesla_now_ns() >= d->sup.armed_until_ns)
        supervisor_disarm(d, ABORT_EXPIRED);
    supervisor_publish_state(d, NULL);
}
