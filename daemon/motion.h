/* motion.h — the motion thread: the only caller of the stage, shutter and gate (except safe()).
 *
 * It runs one job at a time (a move, a cut, clearing a fault) and between jobs watches the
 * devices, sending the control thread a snapshot every few tens of milliseconds. A cut is
 * executed hardware-timed: the prepared wave (setpoints + trigger lines) is loaded into the
 * stage, the shutter opened on a lease that only this thread renews, the picker handed to the
 * stage's gate line, and the wave started; while it runs the thread reads the stage's data
 * recorder, reconstructs every delivered pulse and stops the beam on the first one that lands
 * off the surface, on a stage that strays from the plan, on a dwell, on expired arming, on an
 * abort, or on any device error. Real-time scheduling (SCHED_FIFO) when permitted.
 *
 * The control thread sends jobs as pointers over an inproc PAIR and gets them back there with
 * their results, along with snapshots and fault reports (struct motion_msg, by value).
 */
#ifndef FESLAD_MOTION_H
#define FESLAD_MOTION_H

#include "clock.h"
#include "config.h"
#include "instrument.h"
#include "model_check.h"
#include "planner.h"
#include "watchdog.h"

#include <stdatomic.h>
#include <stdint.h>

enum job_kind { JOB_MOVE = 1, JOB_CUT, JOB_CLEAR_FAULT, JOB_OTHER /* has run() */ };
/* A cut that ran to its end but whose trace shows it short of its promise (coverage) is
 * incomplete, never done. */
enum cut_status { CUT_RUNNING = 0, CUT_DONE, CUT_ABORTED, CUT_FAILED, CUT_INCOMPLETE, CUT_STATUSES };
/* "running", "done", "aborted", "failed", "incomplete" */
const char *cut_status_name(int status);
enum abort_reason { ABORT_NONE = 0, ABORT_CLIENT, ABORT_DISARMED, ABORT_EXPIRED, ABORT_FAULT,
                    ABORT_EXIT };

struct daemon;
struct motion_ctx;

struct job {
    int kind;
    uint64_t token;                  /* the control thread's */
    /* control thread: the submitter's own ending (reply, keep the result), jobs.c */
    void (*complete)(struct daemon *d, struct job *j);
    /* motion thread: what the job does, for kinds beyond move, cut and fault.clear (e.g. a
     * stage identification); it gets the motion thread's helpers (motion_internal.h) */
    void (*run)(struct motion_ctx *c, struct job *j);
    atomic_int abort;                /* enum abort_reason, set by the control thread */
    /* move */
    double target[3];
    int wait;
    /* cut */
    struct prepared *prep;
    uint32_t cut_id;
    int64_t received_ns;             /* CLOCK_MONOTONIC, when the request arrived */
    double follow_tol_um;
    int64_t start_at_ns;             /* CLOCK_MONOTONIC: a phase-triggered wave starts then (0: asap) */
    int64_t start_by_ns;             /* ... and fails rather than start later than this */
    double min_coverage;             /* measured below this, a cut that ran through is incomplete */
    /* results */
    int ok;
    char code[24], message[320];     /* API error when !ok */
    int fault;                       /* it ended in a device fault: the state becomes fault */
    int status;                      /* enum cut_status */
    char reason[320];
    int64_t t_start_ns, t_end_ns;    /* CLOCK_MONOTONIC: wave start, end of the beam */
    int64_t t_start_unix_ns, t_end_unix_ns;
    size_t executed;                 /* wave samples that ran */
    fesla_placement_stats measured;
    int64_t pulses_counted;          /* by the picker, -1 if it cannot count */
    char pulses_note[200];           /* where trace and picker differ: by how much, and why */
    int64_t last_pulse_ns;           /* CLOCK_MONOTONIC of the last pulse the picker logged, 0 */
    atomic_llong abort_ns;           /* when the beam was stopped by then (after safe()), 0 */
    atomic_llong abort_from_ns;      /* and just before: the record's pulses stop here, so it
                                        never claims one the picker did not pass */
    atomic_llong pulses_so_far;      /* reconstructed while it runs, for the record */
    double first_pulse_s, last_pulse_s; /* reconstructed, s from the start */
    double (*trace)[6];              /* t_s, x, y, z (sample frame), gate, shutter as acted */
    size_t ntrace;
    struct model_check check;        /* the trace against the plan's model (model_check.h) */
};
void job_free(struct job *j);

struct motion_snapshot {
    int64_t t_ns;
    int stage_ok, shutter_ok, gate_ok;
    struct fesla_stage_status stage;
    struct fesla_shutter_status shutter;
    struct fesla_gate_status gate;   /* the picker: enabled, its counters */
    int busy;                        /* enum job_kind running, 0 if idle */
    uint32_t cut_id;                 /* the cut running, 0 if none */
};

enum motion_msg_type { MSG_SNAPSHOT = 1, MSG_JOB_DONE, MSG_FAULT, MSG_CUT_STARTED, MSG_CUT_PROGRESS };

struct motion_msg {
    int type;
    struct job *job;                 /* JOB_DONE, CUT_STARTED */
    struct motion_snapshot snap;     /* SNAPSHOT */
    int code;                        /* FAULT: enum fesla_status */
    char message[320];
    double (*rows)[6];               /* CUT_PROGRESS: the trace's next rows (as job->trace), */
    size_t nrows;                    /* the receiver's to free */
};

struct motion {
    pthread_t thread;
    void *zctx, *sock;               /* the motion thread's end of the PAIR */
    char endpoint[64];
    struct instrument *in;
    struct safety_cfg safety;
    int rt_priority;
    atomic_llong armed_until_ns;     /* 0: not armed; the executor stops the beam at expiry */
    atomic_llong heartbeat_ns;
    atomic_int fault;                /* latched by either thread; no cut starts while set */
    atomic_int quit;
    int started;                     /* control thread: the thread runs */
    struct watchdog wd;              /* a device silent during a cut (watchdog.h) */
};

int motion_start(struct motion *m, void *zctx, const char *endpoint, struct instrument *in,
                 const struct safety_cfg *safety, int rt_priority);
/* Stop after the current job; the control thread then closes its end. */
void motion_stop(struct motion *m);


#endif
