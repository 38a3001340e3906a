/* feslad.h — the daemon's core: the control thread's state and what its files share.
 *
 * Threads and who owns what:
 *   control (main)  this struct, the command and event sockets, the ZAP handler, the
 *                   supervisor's state (armed, fault), replies owed to clients, and every
 *                   subsystem's state (subsystem.h);
 *   planner         patterns -> prepared waves (planner.c);
 *   motion          the stage, shutter and gate (motion.c, cut.c), one job at a time;
 *   camera, writer  an acquisition (acquire.c);
 *   drivers         their own threads (e.g. the sim's physics), behind the ABI.
 * They talk over inproc PAIR sockets (jobs and requests as pointers, snapshots by value) and
 * a few atomics (abort request, arming deadline, fault latch, heartbeat). Any thread may make
 * the beam safe through the drivers' safe().
 *
 * Layers, each using only those below it (docs/daemon.md has the recipe for adding to them):
 *   request.c, bus.c, pending.c          replies and arguments, events, replies owed
 *   daemon.c, server.c, supervisor.c,    the loop, the sockets and the API request path,
 *   jobs.c, subsystem.c                  arming and faults, motion jobs, the command table
 *   cmd_info.c, cmd_motion.c, cuts.c,    the commands, each file a subsystem that registers
 *   session.c, protocol.c                its commands and listeners
 */
#ifndef FESLAD_H
#define FESLAD_H

#include "acquire.h"
#include "auth.h"
#include "bus.h"
#include "calibration.h"
#include "clock.h"
#include "config.h"
#include "instrument.h"
#include "jobs.h"
#include "motion.h"
#include "pending.h"
#include "planner.h"
#include "request.h"
#include "subsystem.h"

#include <jansson.h>
#include <stdint.h>

#define FESLA_API_VERSION 1

/* The safety supervisor's state (supervisor.c). */
struct supervisor {
    int fault;
    int fault_code;           /* enum fesla_status of the cause */
    char fault_msg[320];
    int64_t fault_t_unix_ns;
    int64_t armed_until_ns;   /* fesla_now_ns(); 0: not armed */
    char last_state[16];      /* as last published */
    int last_armed;
};

struct daemon {
    struct config cfg;
    const char *plugin_dir;
    struct instrument in;
    struct calibration cal;
    struct auth auth;
    int have_auth;

    void *zctx, *cmd, *pub, *zap, *motion_sock, *planner_sock;
    struct motion motion;
    struct planner *planner;
    int64_t started_ns;
    int stopping;

    struct supervisor sup;
    struct bus bus;
    struct pending_list pending;
    struct motion_snapshot snap;   /* the latest from the motion thread */
    int have_snap;
    struct job *job;               /* the job the motion thread is running, NULL if none */
    const struct job_listener *job_listeners[JOB_LISTENERS];
    int njob_listeners;
    unsigned long requests, bad_requests;
    /* Advances at everything that may change what status says: every command, every message
     * from the motion and planner threads or a watched socket, every event published. A
     * status whose own command is all that came since the last one, a few milliseconds ago,
     * would say the same: that one's text is sent again (cmd_info.c). */
    uint64_t gen;
    struct status_cache {
        uint64_t gen;              /* gen when it was sent */
        int64_t built_ns;          /* when its text was made */
        char *text;                /* the last status result, compact JSON; NULL if none */
        size_t len;
    } status_cache;

    char model_drift[320];         /* a cut left its model's box (cmd_identify.c); "" if not */

    void *sub_state[SUBSYSTEMS_MAX];
    size_t sub_started;
    struct {                       /* sockets the loop also waits on (daemon_watch) */
        void *sock;
        int fd;
        void (*fn)(struct daemon *d, void *ctx);
        void *ctx;
    } watch[8];
    int nwatch;
};

/* daemon.c: the daemon's life. open: devices, threads, sockets, subsystems (err names the
 * cause); turn: one pass of the control loop, waiting at most timeout_ms for something to
 * do; close: the beam safe first, then everything down. */
int daemon_open(struct daemon *d, char *err, size_t n);
void daemon_turn(struct daemon *d, int timeout_ms);
void daemon_close(struct daemon *d);
static inline void publish(struct daemon *d, const char *topic, json_t *ev)
{
    d->gen++;
    bus_publish(&d->bus, topic, ev);
}
int daemon_send_ptr(void *sock, const void *ptr);
/* The loop calls fn(d, ctx) whenever the ZeroMQ socket sock (or, with sock NULL, the file
 * descriptor fd) has something to read; -1 when the table is full. */
int daemon_watch(struct daemon *d, void *sock, int fd, void (*fn)(struct daemon *d, void *ctx),
                 void *ctx);
void daemon_unwatch(struct daemon *d, void *sock, int fd);

/* server.c: the sockets, and the API request path from bytes (for clients and fuzzers:
 * r has its route, role and capture set; the rest is filled from data). */
int server_open(struct daemon *d, char *err, size_t n);
void server_close(struct daemon *d);
void server_handle_command(struct daemon *d);
void api_request(struct daemon *d, struct request *r, const void *data, size_t len);
/* Run a request whose cmd and args are set: the role check, then its command. */
void api_dispatch(struct daemon *d, struct request *r);

/* supervisor.c */
const char *supervisor_state(struct daemon *d);
void supervisor_fault(struct daemon *d, int code, const char *message);
void supervisor_arm(struct daemon *d, double seconds);
void supervisor_disarm(struct daemon *d, int reason);
/* Stop whatever the beam is doing now: the picker and the shutter first, then the stage. */
void supervisor_abort(struct daemon *d, int reason);
void supervisor_tick(struct daemon *d);
void supervisor_publish_state(struct daemon *d, const char *reason);
double supervisor_arm_remaining(const struct daemon *d);
/* Replies fault or busy (and returns -1) unless a job may start now. */
int supervisor_refuse_busy_or_fault(struct daemon *d, const struct request *r);

#endif
