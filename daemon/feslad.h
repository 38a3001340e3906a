/* feslad.h — the control thread's state and what its files share.
 *
 * Threads and who owns what:
 *   control (main)  this struct, the command and event sockets, the ZAP handler, the
 *                   supervisor's state (armed, fault), replies owed to clients;
 *   planner         patterns -> prepared waves (planner.c), a cache of recent plans;
 *   motion          the stage, shutter and gate (motion.c), one job at a time;
 *   drivers         their own threads (e.g. the sim's physics), behind the ABI.
 * They talk over inproc PAIR sockets (jobs and requests as pointers, snapshots by value) and
 * a few atomics (abort request, arming deadline, fault latch, heartbeat). Any thread may make
 * the beam safe through the drivers' safe().
 *
 * Files: feslad.c (start, main loop, shutdown), server.c (sockets, framing, replies, events),
 * api.c (the commands), supervisor.c (arming, faults, the state the clients see).
 */
#ifndef FESLAD_H
#define FESLAD_H

#include "acquire.h"
#include "auth.h"
#include "calibration.h"
#include "config.h"
#include "instrument.h"
#include "motion.h"
#include "planner.h"

#include <jansson.h>
#include <stdint.h>

#define FESLA_API_VERSION 1

/* Where the reply to an internal request (a protocol's step) goes instead of a socket. */
struct capture {
    json_t *reply; /* the whole reply object: {"id", "ok", "result"|"error"} */
    int done;
};

struct request {
    unsigned char ident[256];
    size_t ident_len;
    int delim;            /* the client is a REQ socket: an empty frame before the payload */
    json_t *id;           /* echoed in the reply (null when the request had none) */
    const char *cmd;
    json_t *args;         /* always an object */
    json_t *root;
    int role;
    int64_t received_ns;
    struct capture *capture; /* not NULL: an internal request, answered into it */
    int dry;                 /* validate (and plan) only: nothing moves, fires or is written */
};

enum pending_kind { PENDING_PLAN = 1, PENDING_CUT_PLAN, PENDING_JOB };

/* A reply owed once another thread has finished. */
struct pending {
    struct pending *next;
    int kind;
    uint64_t token;
    struct request req;   /* ident, delim and a reference to id */
    int wait;             /* cut: reply when it has run (else when it starts) */
    int replied;
    int aborted;          /* cut: aborted while still being planned */
    uint32_t cut_id;
    json_t *extra;        /* what the reply adds (e.g. a plan's anchor and from) */
};

struct daemon {
    struct config cfg;
    const char *plugin_dir;
    struct instrument in;
    struct calibration cal;
    struct auth auth;
    int have_auth;

    void *zctx, *cmd, *pub, *zap, *motion_sock, *planner_sock;
    int sigfd;
    struct motion motion;
    struct planner *planner;

    uint64_t seq, next_token;
    uint32_t next_cut_id;
    int64_t started_ns;
    int stopping;

    /* supervisor */
    int fault;
    int fault_code;
    char fault_msg[320];
    int64_t fault_t_unix_ns;
    int64_t armed_until_ns;   /* CLOCK_MONOTONIC; 0: not armed */
    char last_state[16];
    int last_armed;

    struct motion_snapshot snap;
    int have_snap;
    struct job *job;          /* the job the motion thread is running, NULL if none */
    struct pending *pending;
    struct plan_cache plans;   /* recent plans, so repeated cuts skip the planner */
    json_t *last_cut;
    unsigned long requests, bad_requests;

    /* the acquisition, if one runs (session.c) */
    struct acquisition *acq;
    void *acq_sock;
    struct pending *acq_stop;   /* an acquire.stop waiting for the file to close */
    char acq_path[4096];
    int64_t acq_next_progress, acq_last_bytes, acq_last_t;
    double acq_mb_s;
};

/* server.c */
int server_open(struct daemon *d, char *err, size_t n);
void server_close(struct daemon *d);
void server_handle_command(struct daemon *d);
void reply_ok(struct daemon *d, const struct request *r, json_t *result);
void reply_error(struct daemon *d, const struct request *r, const char *code, const char *field,
                 const char *fmt, ...) __attribute__((format(printf, 5, 6)));
void publish(struct daemon *d, const char *topic, json_t *event);
void request_release(struct request *r);
void request_keep(struct request *dst, const struct request *src);


/* api.c: the commands, and the argument checks the other command files share (each replies
 * with invalid_argument naming the field and returns -1 when an argument is bad) */
void api_dispatch(struct daemon *d, struct request *r);
char *api_quote(const json_t *v, char *buf, size_t n);
int api_bad_arg(struct daemon *d, const struct request *r, const char *field, const json_t *v,
                const char *problem);
int api_known_args(struct daemon *d, const struct request *r, const char *const *known);
/* 1 if given and good, 0 if absent (and not required), -1 after replying */
int api_get_number(struct daemon *d, const struct request *r, const json_t *obj, const char *name,
                   const char *field, double *out, int required, double lo, double hi);
int api_get_bool(struct daemon *d, const struct request *r, const char *name, int *out);
int api_get_vector(struct daemon *d, const struct request *r, const json_t *v, const char *field,
                   double *out, size_t n);
int api_need_operator(struct daemon *d, const struct request *r);
int api_busy(const struct daemon *d);
struct pending *api_pending_new(struct daemon *d, const struct request *r, int kind);
void api_plan_done(struct daemon *d, struct plan_request *pr);
void api_job_done(struct daemon *d, struct job *j);
void api_cut_started(struct daemon *d, struct job *j);
struct pending *pending_find(struct daemon *d, uint64_t token);
void api_orphan_capture(struct daemon *d, struct capture *c);
void pending_drop(struct daemon *d, struct pending *p);

/* session.c: acquisitions as the control thread sees them */
void cmd_acquire_start(struct daemon *d, struct request *r);
void cmd_acquire_stop(struct daemon *d, struct request *r);
void session_tick(struct daemon *d);
void session_on_writer(struct daemon *d);
void session_event(struct daemon *d, const char *topic, const char *json);
void session_cut_started(struct daemon *d, struct job *j);
void session_cut_done(struct daemon *d, struct job *j);
void session_move(struct daemon *d, struct job *j, int done);
json_t *session_status(struct daemon *d);
void session_shutdown(struct daemon *d);

/* protocol.c: protocols run by the daemon (DESIGN §9) */
void cmd_protocol_run(struct daemon *d, struct request *r);
void cmd_protocol_abort(struct daemon *d, struct request *r);
void protocol_tick(struct daemon *d);
void protocol_on_event(struct daemon *d, const char *topic, json_t *ev);
json_t *protocol_status(void);
void protocol_shutdown(struct daemon *d);

/* supervisor.c */
const char *supervisor_state(const struct daemon *d);
void supervisor_fault(struct daemon *d, int code, const char *message);
void supervisor_arm(struct daemon *d, double seconds);
void supervisor_disarm(struct daemon *d, int reason);
/* Stop whatever the beam is doing now: the picker and the shutter first, then the stage. */
void supervisor_abort(struct daemon *d, int reason);
void supervisor_tick(struct daemon *d);
void supervisor_publish_state(struct daemon *d, const char *reason);
double supervisor_arm_remaining(const struct daemon *d);

#endif
