/* motion_internal.h — what the motion thread's files share (motion.c: the thread, moves,
 * faults and watching; cut.c: executing a cut), and what a job's own run() may use (a job
 * kind of another subsystem, e.g. stage identification). Motion thread only: the stage, the
 * shutter and the gate are called from here and nowhere else (but for safe()). */
#ifndef FESLAD_MOTION_INTERNAL_H
#define FESLAD_MOTION_INTERNAL_H

#include "motion.h"

struct motion_ctx {
    struct motion *m;
    void *sock;
    int64_t last_snap;
    struct job *running;
    int tracing;       /* a wave runs: the trail gets the recorder's trace, not snapshots */
    /* How long each device's status call took in the last LINK_CALLS snapshots (stage,
     * shutter, gate): the fastest of them is the link's own latency, which load only adds to. */
    int64_t link_ns[3][8];
    unsigned nlink;
};
#define LINK_CALLS 8

/* 0 when sent (without wait it may not be, at the high-water mark). */
int motion_send(struct motion_ctx *c, const struct motion_msg *msg, int wait);
/* Read the devices and tell the control thread, at most every SNAPSHOT_NS unless forced;
 * returns 1 (and the snapshot in *out if given) when it read them. */
int motion_report(struct motion_ctx *c, int force, struct motion_msg *out);
/* Beam first, then report: the control thread learns of it only after the light is off. */
void motion_fault(struct motion_ctx *c, int code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
/* Errors that mean the instrument can no longer be trusted, as opposed to a refused request. */
int motion_is_device_fault(int code);
/* Wait until the stage is within tol of target on every axis: FESLA_OK, -1 when timeout_ms
 * passed first (*off says how far it was), or the device's error. */
int motion_settle(struct motion_ctx *c, const double target[3], double tol, double timeout_ms,
                  double *off, struct fesla_derr *e);
void motion_sleep_ns(int64_t ns);
/* The job failed: ok = 0, its API error code and message. */
void job_error(struct job *j, const char *code, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
void run_cut(struct motion_ctx *c, struct job *j);
/* The device (0 stage, 1 shutter, 2 gate) whose link is slowest, and its latency (the fastest
 * of its recent status calls); -1 before the first snapshot. */
int motion_slowest_link(const struct motion_ctx *c, int64_t *ns);

#endif
