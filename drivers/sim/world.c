/* world.c — the physics thread of the simulated instrument.
 *
 * Every servo tick (50 us at 20 kHz) the world: takes the stage command (the running wave's
 * sample, else the held setpoint), applies it to the true stage (truth.c: its own frequency,
 * damping, gain, fractional delay, second resonance and coupling, exact ZOH), drives the wave's trigger lines into the shutter and gate inputs, places each laser
 * pulse of the fixed rep-rate grid that falls in the tick (passed if the picker was enabled a
 * delay earlier, delivered if the shutter was open, landing at the stage's true position at
 * that instant), records the data-recorder trace, and checks the following error. Ticks are
 * computed in batches: the thread sleeps to absolute times 1 ms apart and catches up to the
 * present, so simulated time is exactly t0 + n dt on CLOCK_MONOTONIC whatever the scheduler
 * does, and a late batch only delays when results become visible.
 */
#include "world.h"

#include "fesla-driver-util.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sched.h>
#include <time.h>

static pthread_mutex_t registry_mu = PTHREAD_MUTEX_INITIALIZER;
static struct sim_world *registry;

uint64_t sim_rand(uint64_t *s)
{
    /* splitmix64: fast, good enough for sensor noise */
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

double sim_gauss(uint64_t *s)
{
    double u1 = ((sim_rand(s) >> 11) + 0.5) * (1.0 / 9007199254740992.0);
    double u2 = (sim_rand(s) >> 11) * (1.0 / 9007199254740992.0);
    return sqrt(-2 * log(u1)) * cos(2 * M_PI * u2);
}

void switch_push(struct sim_switch *s, int64_t t_ns, int on)
{
    int i = (s->head + s->n) % SIM_EVENTS;
    if (s->n == SIM_EVENTS)
        s->head = (s->head + 1) % SIM_EVENTS;
    else
        s->n++;
    s->ev[i] = (struct sim_event){t_ns, on};
}

bool switch_on_at(const struct sim_switch *s, int64_t t)
{
    /* the latest transition that has taken effect by t decides */
    int64_t best = INT64_MIN;
    int state = 0;
    for (int k = 0; k < s->n; k++) {
        const struct sim_event *e = &s->ev[(s->head + k) % SIM_EVENTS];
        int64_t eff = e->t_ns + (int64_t)((e->on ? s->on_delay_s : s->off_delay_s) * 1e9);
        if (eff <= t && eff >= best) {
            best = eff;
            state = e->on;
        }
    }
    if (s->lease_end_ns) {
        int64_t eff = s->lease_end_ns + (int64_t)(s->off_delay_s * 1e9);
        if (eff <= t && eff >= best)
            state = 0;
    }
    return state;
}

int64_t world_stamp(struct sim_world *w, int64_t called_ns)
{
    int64_t done = w->t0_ns + w->tick * w->dt_ns;
    return called_ns > done ? called_ns : done;
}

void world_position_at(const struct sim_world *w, int64_t t_ns, double out[3])
{
    int64_t n = (t_ns - w->t0_ns) / w->dt_ns;
    if (n >= w->tick)
        n = w->tick - 1;
    if (n < 0 || n < w->tick - SIM_HISTORY + 1) {
        for (int k = 0; k < 3; k++)
            out[k] = n < 0 ? w->hist[0][k] : w->hist[(w->tick - 1) % SIM_HISTORY][k];
        return;
    }
    for (int k = 0; k < 3; k++)
        out[k] = w->hist[n % SIM_HISTORY][k];
}

void world_log(struct sim_world *w, const char *fmt, ...)
{
    if (!w->log)
        return;
    va_list ap;
    va_start(ap, fmt);
    vfprintf(w->log, fmt, ap);
    va_end(ap);
    w->log_dirty = true;
}

int world_open_log(struct sim_world *w, const char *path, struct fesla_derr *err)
{
    FILE *f = fopen(path, "a");
    if (!f)
        return fesla_fail(err, FESLA_E_INVALID, "pulse_log: cannot open it: %s (got %s)",
                          strerror(errno), path);
    if (w->log)
        fclose(w->log);
    w->log = f;
    return FESLA_OK;
}

static void log_pulse(struct sim_world *w, int64_t t, const double pos[3], int delivered)
{
    world_log(w, "P %lld %d %.4f %.4f %.4f\n", (long long)t, delivered, pos[0], pos[1], pos[2]);
    if (w->plog_count == w->plog_cap) {
        w->plog_head = (w->plog_head + 1) % w->plog_cap;
        w->plog_count--;
        w->plog_overrun = true;
    }
    struct fesla_pulse *p = &w->plog[(w->plog_head + w->plog_count) % w->plog_cap];
    p->t_ns = t;
    memcpy(p->pos_um, pos, sizeof p->pos_um);
    p->delivered = delivered;
    w->plog_count++;
}

/* A world whose camera never takes its pulses (none, or never filming a static slide) keeps
 * at most this many; past it, every second one is let go: the picture of old cuts thins, the
 * memory stays bounded. */
#define ABL_MAX 262144

static void ablate(struct sim_world *w, const double stage[3], int64_t t_ns)
{
    if (w->nabl == ABL_MAX) {
        for (size_t i = 0; i < ABL_MAX / 2; i++)
            w->abl[i] = w->abl[2 * i + 1];
        w->nabl = ABL_MAX / 2;
    }
    if (w->nabl == w->abl_cap) {
        size_t cap = w->abl_cap ? 2 * w->abl_cap : 4096;
        struct sim_ablation *a = realloc(w->abl, cap * sizeof *a);
        if (!a)
            return; /* the pulse happened; only its picture is lost */
        w->abl = a;
        w->abl_cap = cap;
    }
    /* the stage moves the specimen: the focus sits at origin_stage - stage in its frame */
    for (int k = 0; k < 3; k++)
        w->abl[w->nabl].q[k] = w->specimen_origin_stage[k] - stage[k];
    w->abl[w->nabl].t_ns = t_ns;
    w->nabl++;
}

/* Pulses whose time falls in tick n, with the tick's input already given to the stage. */
static void pulses(struct sim_world *w, int64_t n)
{
    int64_t tn = w->t0_ns + n * w->dt_ns, tend = tn + w->dt_ns;
    double period = 1e9 / w->rep_hz;
    for (;;) {
        int64_t t = w->grid_anchor_ns + (int64_t)llround(w->next_pulse * period);
        if (t >= tend)
            break;
        w->next_pulse++;
        if (t < tn)
            continue;
        /* the switch applies the picker's delay: an enable at t_e counts from t_e + delay */
        if (!switch_on_at(&w->gate, t))
            continue;
        w->passed++;
        bool open = w->has_shutter ? switch_on_at(&w->shutter, t) : true;
        if (w->shutter_stuck == 1)
            open = true;
        if (w->shutter_stuck == 2)
            open = false;
        double pos[3] = {0, 0, 0};
        if (w->has_stage) {
            sim_phys_at(&w->phys, (t - tn) * 1e-9, pos);
            for (int k = 0; k < 3; k++)
                pos[k] += w->disturbance[k];
        }
        if (open) {
            w->delivered++;
            if (w->has_stage)
                ablate(w, pos, t);
        }
        log_pulse(w, t, pos, open);
    }
}

static void fail_wave(struct sim_world *w, int code, const char *msg)
{
    w->wstate = WAVE_FAILED;
    w->werror = code;
    w->fault = code;
    snprintf(w->wmsg, sizeof w->wmsg, "%s", msg);
    /* stop where the stage is; lines low */
    sim_phys_position(&w->phys, w->setpoint);
    sim_phys_gain(&w->phys, w->setpoint, 0);
    w->lines = 0;
}

static void tick(struct sim_world *w)
{
    int64_t n = w->tick, tn = w->t0_ns + n * w->dt_ns;
    double cmd[3];
    uint8_t lines = 0;
    if (w->wstate == WAVE_ARMED && n >= w->wstart_tick) {
        w->wstate = WAVE_RUNNING;
        w->ntrace = 0;
        if (!w->first_wave_ns)
            __atomic_store_n(&w->first_wave_ns, tn, __ATOMIC_RELEASE);
        world_log(w, "W %lld\n", (long long)tn);
        sim_phys_gain(&w->phys, w->setpoint, 1); /* the stage's gain acts about where it starts */
        if (w->sync_to_wave) { /* the picker's divider is synchronised to the wave start */
            w->grid_anchor_ns = tn;
            w->next_pulse = 0;
        }
    }
    if (w->wstate == WAVE_RUNNING && w->wstop && n >= w->wstop_tick) {
        w->wstate = w->wstop_state; /* stopped where it was when safe() was called */
        sim_phys_position(&w->phys, w->setpoint);
        sim_phys_gain(&w->phys, w->setpoint, 0);
        w->wstop = false;
    }
    int64_t i = -1;
    if (w->wstate == WAVE_RUNNING) {
        i = n - w->wstart_tick;
        if ((size_t)i < w->wn) {
            memcpy(cmd, w->wpos[i], sizeof cmd);
            lines = w->wlines ? w->wlines[i] : 0;
            memcpy(w->setpoint, cmd, sizeof cmd);
        } else {
            w->wstate = WAVE_DONE;
            i = -1;
            memcpy(cmd, w->setpoint, sizeof cmd);
            sim_phys_gain(&w->phys, w->setpoint, 0);
        }
    } else {
        memcpy(cmd, w->setpoint, sizeof cmd);
    }
    /* trigger lines into the shutter and the picker */
    uint8_t changed = lines ^ w->lines;
    if (changed & FESLA_LINE_SHUTTER && w->shutter_external &&
        !(w->shutter.lease_end_ns && tn >= w->shutter.lease_end_ns)) /* armed, lease running */
        switch_push(&w->shutter, tn, !!(lines & FESLA_LINE_SHUTTER));
    if (changed & FESLA_LINE_GATE && w->gate_external)
        switch_push(&w->gate, tn, !!(lines & FESLA_LINE_GATE));
    w->lines = lines;

    double meas[3];
    sim_phys_position(&w->phys, meas); /* at the start of the tick, before its input acts */
    sim_phys_input(&w->phys, cmd);
    if (w->has_gate)
        pulses(w, n);

    for (int k = 0; k < 3; k++)
        meas[k] += w->disturbance[k] + (w->noise_um > 0 ? w->noise_um * sim_gauss(&w->rng) : 0);
    memcpy(w->measured, meas, sizeof meas);
    if (i >= 0) {
        if (w->ntrace < w->trace_cap) {
            struct fesla_trace_sample *s = &w->trace[w->ntrace++];
            s->n = i;
            memcpy(s->cmd_um, cmd, sizeof s->cmd_um);
            memcpy(s->act_um, meas, sizeof s->act_um);
            s->lines = lines;
        }
        if (w->fault_following_at_s > 0 && w->disturbance[0] == 0 &&
            i * w->dt_ns * 1e-9 >= w->fault_following_at_s) {
            w->disturbance[0] = w->fault_following_um; /* the injected push */
            world_log(w, "F stage following %lld\n", (long long)tn);
        }
        for (int k = 0; k < 3; k++) {
            double fe = w->setpoint[k] - meas[k];
            if (fabs(fe) > w->following_limit_um) {
                char msg[200];
                snprintf(msg, sizeof msg,
                         "following error %.3g um on axis %c at wave sample %lld (limit %g um)",
                         fe, "xyz"[k], (long long)i, w->following_limit_um);
                fail_wave(w, FESLA_E_FOLLOWING, msg);
                break;
            }
        }
    }
    if (w->has_stage) {
        sim_phys_step(&w->phys);
        double pos[3];
        sim_phys_position(&w->phys, pos);
        for (int k = 0; k < 3; k++)
            w->hist[n % SIM_HISTORY][k] = pos[k] + w->disturbance[k];
    }
    w->tick++;
}

void world_catch_up(struct sim_world *w)
{
    int64_t now = fesla_now_ns();
    while (w->t0_ns + (w->tick + 1) * w->dt_ns <= now)
        tick(w);
}

static void *physics(void *arg)
{
    struct sim_world *w = arg;
    int64_t batch = 1000000; /* 1 ms */
    int64_t next = w->t0_ns;
    pthread_mutex_lock(&w->mu);
    while (!w->stop) {
        int64_t now = fesla_now_ns();
        for (int k = 1; w->t0_ns + (w->tick + 1) * w->dt_ns <= now; k++) {
            tick(w);
            if (k % 20 == 0) { /* catching up: let a caller in every millisecond of ticks, so
                                * that no device call waits for a whole late batch */
                pthread_cond_broadcast(&w->cv);
                pthread_mutex_unlock(&w->mu);
                pthread_mutex_lock(&w->mu);
            }
        }
        pthread_cond_broadcast(&w->cv);
        FILE *flush = w->log_dirty ? w->log : NULL; /* flushed outside the lock (stdio has its own) */
        w->log_dirty = false;
        pthread_mutex_unlock(&w->mu);
        if (flush)
            fflush(flush);
        next += batch;
        if (next < now - 100 * batch) /* fell far behind (suspended): do not spin */
            next = now;
        struct timespec ts = {next / 1000000000, next % 1000000000};
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL) == EINTR)
            ;
        pthread_mutex_lock(&w->mu);
    }
    pthread_mutex_unlock(&w->mu);
    return NULL;
}

struct sim_world *world_acquire(const char *name, struct fesla_derr *err)
{
    pthread_mutex_lock(&registry_mu);
    struct sim_world *w = registry;
    while (w && strcmp(w->name, name))
        w = w->next;
    if (w) {
        w->refs++;
        pthread_mutex_unlock(&registry_mu);
        return w;
    }
    w = calloc(1, sizeof *w);
    if (w) {
        w->hist = calloc(SIM_HISTORY, sizeof *w->hist);
        w->plog_cap = 65536;
        w->plog = calloc(w->plog_cap, sizeof *w->plog);
    }
    if (!w || !w->hist || !w->plog) {
        if (w)
            free(w->hist), free(w->plog);
        free(w);
        pthread_mutex_unlock(&registry_mu);
        fesla_fail(err, FESLA_E_NOMEM, "sim: out of memory for world %s", name);
        return NULL;
    }
    snprintf(w->name, sizeof w->name, "%s", name);
    w->refs = 1;
    /* priority inheritance: the physics holds mu for a whole batch, and a real-time caller (the
     * daemon's motion thread) waiting on it must lift it above the load that keeps it off a
     * CPU, or the caller waits as long as the physics is descheduled */
    pthread_mutexattr_t ma;
    pthread_mutexattr_init(&ma);
    pthread_mutexattr_setprotocol(&ma, PTHREAD_PRIO_INHERIT);
    pthread_mutex_init(&w->mu, &ma);
    pthread_mutexattr_destroy(&ma);
    pthread_condattr_t ca;
    pthread_condattr_init(&ca);
    pthread_condattr_setclock(&ca, CLOCK_MONOTONIC);
    pthread_cond_init(&w->cv, &ca);
    pthread_condattr_destroy(&ca);
    w->rate_hz = 20000;
    w->dt_ns = 50000;
    w->rep_hz = 16000;
    w->sync_to_wave = true;
    w->gate.on_delay_s = w->gate.off_delay_s = 5e-6;
    w->shutter.on_delay_s = w->shutter.off_delay_s = 1.5e-3;
    w->following_limit_um = 10;
    w->on_target_um = 0.02;
    w->rng = 0x5eed5eed ^ (uint64_t)fesla_now_ns();
    for (int k = 0; k < 3; k++) {
        w->min_um[k] = 0, w->max_um[k] = 200;
        w->setpoint[k] = 100;
        w->specimen_origin_stage[k] = 100;
    }
    for (int i = 0; i < SIM_HISTORY; i++)
        memcpy(w->hist[i], w->setpoint, sizeof w->setpoint);
    struct sim_truth truth;
    sim_truth_preset(1, &truth); /* until a stage is created with its own */
    sim_phys_init(&w->phys, &truth, 1.0 / w->rate_hz, w->setpoint);
    /* tick 0 on a whole millisecond, so batches and ticks line up */
    w->t0_ns = fesla_now_ns() / 1000000 * 1000000;
    w->grid_anchor_ns = w->t0_ns;
    if (pthread_create(&w->thread, NULL, physics, w)) {
        free(w->hist), free(w->plog), free(w);
        pthread_mutex_unlock(&registry_mu);
        fesla_fail(err, FESLA_E_INTERNAL, "sim: cannot start the physics thread");
        return NULL;
    }
    /* the physics is the hardware: above the daemon's real-time threads when permitted, so
     * that a loaded machine delays no pulse, trace sample or counter (else normal scheduling) */
    struct sched_param sp = {.sched_priority = 45};
    pthread_setschedparam(w->thread, SCHED_FIFO, &sp);
    w->next = registry;
    registry = w;
    pthread_mutex_unlock(&registry_mu);
    return w;
}

void world_release(struct sim_world *w)
{
    if (!w)
        return;
    pthread_mutex_lock(&registry_mu);
    if (--w->refs > 0) {
        pthread_mutex_unlock(&registry_mu);
        return;
    }
    struct sim_world **pp = &registry;
    while (*pp && *pp != w)
        pp = &(*pp)->next;
    if (*pp)
        *pp = w->next;
    pthread_mutex_unlock(&registry_mu);
    pthread_mutex_lock(&w->mu);
    w->stop = true;
    pthread_mutex_unlock(&w->mu);
    pthread_join(w->thread, NULL);
    if (w->log)
        fclose(w->log);
    pthread_mutex_destroy(&w->mu);
    pthread_cond_destroy(&w->cv);
    free(w->wpos), free(w->wlines), free(w->trace), free(w->plog), free(w->abl), free(w->hist);
    free(w);
}
