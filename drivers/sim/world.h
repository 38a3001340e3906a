/* world.h — the simulated instrument every sim device belongs to.
 *
 * Real devices are coupled by physics: the stage carries the sample, the controller's trigger
 * lines drive the pulse picker and the shutter, a pulse ablates where the stage holds the
 * sample at that instant, the camera sees the sample where the stage put it. The sim devices
 * are views onto one world that does all of that in a single physics thread, at the stage's
 * servo rate, on CLOCK_MONOTONIC. Devices created with the same `world = NAME` option share a
 * world; tests use separate names to get independent instruments.
 *
 * Threads: the physics thread advances ticks in batches (it sleeps to absolute times one
 * batch apart) and is the only writer of the stage state, the trace, the pulse log and the
 * ablation list; device calls and the camera thread read and command under w->mu.
 */
#ifndef FESLA_SIM_WORLD_H
#define FESLA_SIM_WORLD_H

#include "fesla-driver-util.h" /* fesla_now_ns(): the one clock */
#include "fesla-patterns.h"
#include "truth.h"

#include <pthread.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdint.h>

#define SIM_EVENTS 64
#define SIM_HISTORY 65536 /* ticks of true position kept for the camera (3.3 s at 20 kHz) */

enum wave_state { WAVE_NONE, WAVE_LOADED, WAVE_ARMED, WAVE_RUNNING, WAVE_DONE, WAVE_ABORTED,
                  WAVE_FAILED };

struct sim_event {
    int64_t t_ns;
    int on;
};

/* An on/off input with a history: commands and trigger-line edges, effective after a delay. */
struct sim_switch {
    struct sim_event ev[SIM_EVENTS];
    int n, head;            /* ring */
    double on_delay_s, off_delay_s;
    int64_t lease_end_ns;   /* a synthetic off after the last on, 0 if none */
};

struct sim_ablation {
    double q[3];  /* specimen coordinates, um */
    int64_t t_ns; /* when the pulse landed (CLOCK_MONOTONIC): a living specimen changes */
};

struct sim_world {
    char name[64];
    int refs;
    struct sim_world *next;
    pthread_mutex_t mu;
    pthread_cond_t cv;
    pthread_t thread;
    bool stop;

    int64_t t0_ns;     /* tick 0 */
    int64_t dt_ns;     /* servo period */
    double rate_hz;
    int64_t tick;      /* next tick to compute; tick n covers [t0 + n dt, t0 + (n+1) dt) */

    /* stage */
    bool has_stage;
    struct sim_phys phys;        /* the true stage (truth.h): the daemon never sees it */
    double setpoint[3];
    double min_um[3], max_um[3];
    double noise_um;
    uint64_t rng;
    double measured[3];          /* last measurement (true + sensor noise) */
    double following_limit_um;
    double on_target_um;
    /* wave */
    double (*wpos)[3];
    uint8_t *wlines;
    size_t wn, wcap;
    int wstate;
    int64_t wstart_tick;
    bool wstop;                  /* safe()/abort() stop the wave at wstop_tick (sim time of the call) */
    int64_t wstop_tick;
    int wstop_state;
    int werror;
    char wmsg[200];
    struct fesla_trace_sample *trace;
    size_t ntrace, trace_cap;
    double disturbance[3];       /* injected push on the true position */
    double fault_following_at_s, fault_following_um;
    int fault;                   /* latched enum fesla_status */
    uint8_t lines;               /* trigger-line outputs this tick */

    /* shutter and gate inputs */
    bool has_shutter, shutter_external; /* shutter_external: armed to follow the line now */
    int shutter_stuck;           /* 0 none, 1 stuck open, 2 stuck closed */
    struct sim_switch shutter;
    bool has_gate, gate_external;
    struct sim_switch gate;      /* effective enable = on at t - delay */
    double rep_hz;
    int64_t grid_anchor_ns;      /* pulses at anchor + k / rep */
    int64_t next_pulse;
    bool sync_to_wave;
    uint64_t passed, delivered;
    struct fesla_pulse *plog;    /* ring of recent pulses for read_pulses */
    size_t plog_cap, plog_head, plog_count;
    bool plog_overrun;

    /* what the pulses did, in specimen coordinates, until the camera's specimen takes them */
    struct sim_ablation *abl;
    size_t nabl, abl_cap;
    double specimen_origin_stage[3]; /* stage position that brings the specimen origin to focus */

    /* true position per tick, for the camera's mid-exposure lookup */
    double (*hist)[3];

    /* faults counted from the first wave (fault_from = wave); 0 until one starts */
    int64_t first_wave_ns;
    /* the picker's own log for tests (the gate's pulse_log option), on CLOCK_MONOTONIC:
     * "P t_ns delivered x y z" for every pulse the picker passed, "W t_ns" when a wave
     * starts, "F device cause onset_ns" when an injected fault begins, "S device t_ns reached"
     * when a device's safe() is called */
    FILE *log;
    bool log_dirty;
};

struct sim_world *world_acquire(const char *name, struct fesla_derr *err);
void world_release(struct sim_world *w);
/* Caller holds w->mu. */
bool switch_on_at(const struct sim_switch *s, int64_t t_ns);
void switch_push(struct sim_switch *s, int64_t t_ns, int on);
/* A command's timestamp: when it was called (read before taking w->mu, which the physics may
 * hold for a whole batch), but never before what the physics already computed. */
int64_t world_stamp(struct sim_world *w, int64_t called_ns);
/* Compute the ticks up to now that the physics thread has not yet (it may be descheduled): a
 * device reports its state as of the call, as hardware does. Caller holds w->mu. */
void world_catch_up(struct sim_world *w);
/* True stage position at time t (from the history ring), caller holds w->mu. */
void world_position_at(const struct sim_world *w, int64_t t_ns, double out[3]);
double sim_gauss(uint64_t *s);
/* A line in the world's log, if it has one; caller holds w->mu. */
void world_log(struct sim_world *w, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
/* Start the log at path (appending); caller holds w->mu. */
int world_open_log(struct sim_world *w, const char *path, struct fesla_derr *err);
uint64_t sim_rand(uint64_t *s);

#endif
