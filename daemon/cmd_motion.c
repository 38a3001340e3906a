/* cmd_motion.c — the operator's commands for the instrument itself: stage.move, arm, disarm,
 * abort, fault.clear. A move and a fault.clear are jobs for the motion thread (jobs.h); their
 * complete() callbacks below answer the client once the job is back. Control thread.
 */
#include "feslad.h"

#include "log.h"

#include <stdlib.h>
#include <string.h>

static json_t *vec3(const double v[3]) { return json_pack("[fff]", v[0], v[1], v[2]); }

/* A job for the motion thread, with the pending reply it owes; NULL after replying. */
static struct job *new_job(struct daemon *d, const struct request *r, int kind,
                           void (*complete)(struct daemon *, struct job *))
{
    struct job *j = calloc(1, sizeof *j);
    struct pending *p = j ? pending_new(&d->pending, r, PENDING_JOB) : NULL;
    if (!p) {
        free(j);
        reply_error(r, "internal", NULL, "%s: out of memory", r->cmd);
        return NULL;
    }
    j->kind = kind;
    j->token = p->token;
    j->complete = complete;
    return j;
}

static void move_done(struct daemon *d, struct job *j)
{
    struct pending *p = pending_find(&d->pending, j->token);
    if (!p)
        return;
    struct request *r = &p->req;
    r->cmd = "stage.move";
    if (j->ok)
        reply_ok(r, json_pack("{sosbss}", "target", vec3(j->target), "settled", j->message[0] == 0,
                              "message", j->message));
    else
        reply_error(r, j->code, NULL, "stage.move: %s", j->message);
    pending_drop(&d->pending, p);
}

static void cmd_move(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"x", "y", "z", "wait", NULL};
    if (arg_known(r, known) || (!r->dry && supervisor_refuse_busy_or_fault(d, r)))
        return;
    double t[3];
    memcpy(t, d->snap.stage.target_um, sizeof t);
    static const char *axes[] = {"x", "y", "z"};
    int given = 0, wait = 1;
    for (int k = 0; k < 3; k++) {
        int rc = arg_number(r, r->args, axes[k], axes[k], &t[k], 0, d->in.limits.min_um[k],
                            d->in.limits.max_um[k]);
        if (rc < 0)
            return;
        given += rc;
    }
    if (arg_bool(r, "wait", &wait) < 0)
        return;
    if (!given) {
        reply_error(r, "invalid_argument", "x", "stage.move: give at least one of x, y, z (um, stage frame)");
        return;
    }
    if (r->dry) {
        reply_ok(r, json_pack("{so}", "target", vec3(t)));
        return;
    }
    struct job *j = new_job(d, r, JOB_MOVE, move_done);
    if (!j)
        return;
    memcpy(j->target, t, sizeof t);
    j->wait = wait;
    jobs_submit(d, j);
    supervisor_publish_state(d, NULL);
}

static void cmd_arm(struct daemon *d, struct request *r)
{
    static const char *const known[] = {"seconds", NULL};
    double s;
    if (arg_known(r, known) ||
        arg_number(r, r->args, "seconds", "seconds", &s, 1, 1e-3, d->cfg.safety.max_arm_s) < 0)
        return;
    if (d->sup.fault) {
        reply_error(r, "fault", NULL, "arm: refused in fault (%s); fault.clear first", d->sup.fault_msg);
        return;
    }
    supervisor_arm(d, s);
    reply_ok(r, json_pack("{sbsf}", "armed", 1, "expires_in_s", s));
}

static void cmd_disarm(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    int was = d->sup.armed_until_ns != 0;
    supervisor_disarm(d, ABORT_DISARMED);
    reply_ok(r, json_pack("{sbsb}", "armed", 0, "was_armed", was));
}

static void cmd_abort(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    json_t *res = json_pack("{sb}", "aborted", 0);
    if (d->job && d->job->kind != JOB_CLEAR_FAULT) {
        json_object_set_new(res, "aborted", json_true());
        if (d->job->kind == JOB_CUT)
            json_object_set_new(res, "cut_id", json_integer(d->job->cut_id));
    }
    struct pending *p = pending_of_kind(&d->pending, PENDING_CUT_PLAN);
    if (p) {
        json_object_set_new(res, "aborted", json_true());
        json_object_set_new(res, "cut_id", json_integer(p->cut_id));
    }
    supervisor_abort(d, ABORT_CLIENT);
    log_info("abort requested");
    reply_ok(r, res);
}

static void clear_done(struct daemon *d, struct job *j)
{
    if (j->ok) {
        d->sup.fault = 0;
        d->sup.fault_code = 0;
        d->sup.fault_msg[0] = 0;
        log_info("fault cleared");
        publish(d, "fault", json_pack("{sbss}", "active", 0, "message", "cleared"));
        supervisor_publish_state(d, "fault cleared");
    }
    struct pending *p = pending_find(&d->pending, j->token);
    if (!p)
        return;
    struct request *r = &p->req;
    r->cmd = "fault.clear";
    if (j->ok)
        reply_ok(r, json_pack("{sb}", "cleared", 1));
    else
        reply_error(r, j->code, NULL, "fault.clear: %s", j->message);
    pending_drop(&d->pending, p);
}

static void cmd_fault_clear(struct daemon *d, struct request *r)
{
    static const char *const known[] = {NULL};
    if (arg_known(r, known))
        return;
    if (!d->sup.fault) {
        reply_ok(r, json_pack("{sbss}", "cleared", 0, "message", "no fault"));
        return;
    }
    if (d->job) {
        reply_error(r, "busy", NULL, "fault.clear: the motion thread is still finishing");
        return;
    }
    struct job *j = new_job(d, r, JOB_CLEAR_FAULT, clear_done);
    if (j)
        jobs_submit(d, j);
}

static const struct command commands[] = {
    {"stage.move", ROLE_OPERATOR, cmd_move},         /* move the stage (stage frame) */
    {"arm", ROLE_OPERATOR, cmd_arm},                 /* allow cuts for a while */
    {"disarm", ROLE_OPERATOR, cmd_disarm},           /* stop allowing them */
    {"abort", ROLE_OPERATOR, cmd_abort},             /* stop the beam and the motion now */
    {"fault.clear", ROLE_OPERATOR, cmd_fault_clear}, /* leave fault once its cause is gone */
    {NULL, 0, NULL},
};

static const struct subsystem motion_subsystem = {.name = "motion", .order = 10, .commands = commands};
FESLAD_SUBSYSTEM(motion_subsystem)
