/* stage.c — the simulated stage: a PI E-727 + P-545 that, like a real one, is not its model.
 *
 * The world's physics thread integrates the stage's true dynamics (truth.c: per-axis
 * frequency, damping, gain and fractional delay, a weak second resonance, x/y coupling; by
 * default the `offset` stage of docs/drivers.md, `preset = p545` for the reference model
 * itself) at the servo rate. The daemon is never told them: it learns the stage from waves
 * and traces, as on hardware. This file is the controller's interface: set a setpoint (MOV, no trajectory shaping: the
 * closed loop's own step response is what you get), load a whole wave with its trigger lines
 * and start it hardware-timed (WAV/WGO), read the data recorder (DRR), stop (#24). Range and
 * following-error checks are the controller's; sensor noise is added to what it reports.
 */
#include "sim.h"

#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

struct stage_opts {
    struct sim_common_opts c;
    struct sim_truth_opts t;
    double noise_um;
    double min_um, max_um;
    double following_limit_um, on_target_um;
    int64_t max_wave;
    double fault_following_at_s, fault_following_um;
};

static const struct fesla_option_spec stage_spec[] = {
    SIM_COMMON_OPTIONS(struct stage_opts),
    SIM_TRUTH_OPTIONS(struct stage_opts, t),
    {"noise_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, noise_um), "0.001", 0, 1, NULL,
     "sensor noise (rms) on reported positions"},
    {"min_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, min_um), "0", -1e4, 1e4, NULL,
     "lower end of every axis' range"},
    {"max_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, max_um), "200", -1e4, 1e4, NULL,
     "upper end of every axis' range"},
    {"following_limit_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, following_limit_um), "10",
     0.001, 1e4, NULL, "a running wave fails when setpoint and position differ by more"},
    {"on_target_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, on_target_um), "0.02", 0, 100,
     NULL, "an axis is on target within this distance of its setpoint"},
    {"max_wave", FESLA_OPT_INT, offsetof(struct stage_opts, max_wave), "4000000", 1, 1e8, NULL,
     "longest wave (and trace) in samples"},
    {"fault_following_at_s", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, fault_following_at_s),
     "0", 0, 1e6, NULL, "fault: push the stage this long into every wave (0: never)"},
    {"fault_following_um", FESLA_OPT_DOUBLE, offsetof(struct stage_opts, fault_following_um), "20",
     -1e3, 1e3, NULL, "fault: how far the push moves x"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct sim_stage {
    struct fesla_stage base;
    struct sim_dev d;
    size_t max_wave;
};

#define ST(s) ((struct sim_stage *)(s))

static void stage_destroy(struct fesla_stage *s)
{
    struct sim_world *w = ST(s)->d.w;
    pthread_mutex_lock(&w->mu);
    w->has_stage = false;
    pthread_mutex_unlock(&w->mu);
    sim_dev_fini(&ST(s)->d);
    free(s);
}

/* Stop at the servo tick of the call: the physics may not have computed the ticks up to now
 * yet, and the wave did run (and record, and fire) until this moment. */
static void stop_here(struct sim_world *w, int state, int64_t called)
{
    if (w->wstate == WAVE_RUNNING) {
        /* the tick in progress at the call still runs (and records) to its end */
        int64_t k = (world_stamp(w, called) - w->t0_ns + w->dt_ns - 1) / w->dt_ns;
        if (!w->wstop || k < w->wstop_tick)
            w->wstop_tick = k, w->wstop_state = state;
        w->wstop = true;
        return;
    }
    if (w->wstate == WAVE_ARMED)
        w->wstate = state;
    sim_phys_position(&w->phys, w->setpoint);
    sim_phys_gain(&w->phys, w->setpoint, 0);
    w->lines = 0;
}

static void stage_safe(struct fesla_stage *s)
{
    struct sim_world *w = ST(s)->d.w;
    int64_t called = fesla_now_ns();
    int reaches = !sim_unreachable(&ST(s)->d);
    pthread_mutex_lock(&w->mu);
    sim_log_safe(&ST(s)->d, world_stamp(w, called), reaches);
    if (reaches) /* else a lost controller runs its wave (and drives its lines) to the end */
        stop_here(w, WAVE_ABORTED, called);
    pthread_mutex_unlock(&w->mu);
}

static int stage_limits(struct fesla_stage *s, struct fesla_stage_limits *o, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    pthread_mutex_lock(&w->mu);
    for (int k = 0; k < 3; k++)
        o->min_um[k] = w->min_um[k], o->max_um[k] = w->max_um[k];
    o->servo_rate_hz = w->rate_hz;
    o->max_wave = o->max_trace = st->max_wave;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static int stage_status(struct fesla_stage *s, struct fesla_stage_status *o, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    memset(o, 0, sizeof *o);
    pthread_mutex_lock(&w->mu);
    double v[3];
    sim_phys_velocity(&w->phys, v);
    for (int k = 0; k < 3; k++) {
        o->position_um[k] = w->measured[k];
        o->target_um[k] = w->setpoint[k];
        o->following_um[k] = w->setpoint[k] - w->measured[k];
        if (fabs(o->following_um[k]) <= w->on_target_um && fabs(v[k]) < 10)
            o->on_target |= 1u << k;
        if (fabs(v[k]) >= 10)
            o->moving |= 1u << k;
    }
    o->wave_running = w->wstate == WAVE_RUNNING || w->wstate == WAVE_ARMED;
    o->wave_sample = w->wstate == WAVE_RUNNING ? w->tick - w->wstart_tick : -1;
    o->fault = w->fault;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static int out_of_range(struct sim_stage *st, const double p[3], const char *what,
                        struct fesla_derr *err)
{
    struct sim_world *w = st->d.w;
    for (int k = 0; k < 3; k++)
        if (!isfinite(p[k]) || p[k] < w->min_um[k] || p[k] > w->max_um[k])
            return fesla_fail(err, FESLA_E_RANGE, "%s: %s: axis %c = %.6g um is outside %g..%g um",
                              st->d.name, what, "xyz"[k], p[k], w->min_um[k], w->max_um[k]);
    return FESLA_OK;
}

static int stage_move(struct fesla_stage *s, const double target[3], struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    pthread_mutex_lock(&w->mu);
    if (w->wstate == WAVE_RUNNING || w->wstate == WAVE_ARMED)
        rc = fesla_fail(err, FESLA_E_BUSY, "%s: a wave is running", st->d.name);
    else if (w->fault)
        rc = fesla_fail(err, FESLA_E_STATE, "%s: fault latched (%s): clear it first", st->d.name,
                        fesla_status_name(w->fault));
    else if (!(rc = out_of_range(st, target, "move", err)))
        memcpy(w->setpoint, target, sizeof w->setpoint);
    pthread_mutex_unlock(&w->mu);
    return rc;
}

static int stage_load(struct fesla_stage *s, const struct fesla_wave *wv, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    if (!wv || wv->n == 0 || !wv->pos_um)
        return fesla_fail(err, FESLA_E_INVALID, "%s: load: empty wave", st->d.name);
    if (wv->n > st->max_wave)
        return fesla_fail(err, FESLA_E_RANGE, "%s: load: %zu samples exceed max_wave = %zu",
                          st->d.name, wv->n, st->max_wave);
    struct sim_world *w = st->d.w;
    for (size_t i = 0; i < wv->n; i++) {
        char what[48];
        snprintf(what, sizeof what, "wave sample %zu", i);
        if ((rc = out_of_range(st, wv->pos_um[i], what, err)))
            return rc;
    }
    double(*pos)[3] = malloc(wv->n * sizeof *pos);
    uint8_t *lines = calloc(wv->n, 1);
    struct fesla_trace_sample *trace = malloc(wv->n * sizeof *trace);
    if (!pos || !lines || !trace) {
        free(pos), free(lines), free(trace);
        return fesla_fail(err, FESLA_E_NOMEM, "%s: load: out of memory for %zu samples",
                          st->d.name, wv->n);
    }
    memcpy(pos, wv->pos_um, wv->n * sizeof *pos);
    if (wv->lines)
        memcpy(lines, wv->lines, wv->n);
    pthread_mutex_lock(&w->mu);
    if (w->wstate == WAVE_RUNNING || w->wstate == WAVE_ARMED) {
        pthread_mutex_unlock(&w->mu);
        free(pos), free(lines), free(trace);
        return fesla_fail(err, FESLA_E_BUSY, "%s: load: a wave is running", st->d.name);
    }
    free(w->wpos), free(w->wlines), free(w->trace);
    w->wpos = pos, w->wlines = lines, w->wn = wv->n;
    w->trace = trace, w->trace_cap = wv->n, w->ntrace = 0;
    w->wstate = WAVE_LOADED;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static int stage_start(struct fesla_stage *s, int64_t start_ns, int64_t *started,
                       struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    pthread_mutex_lock(&w->mu);
    if (w->fault) {
        rc = fesla_fail(err, FESLA_E_STATE, "%s: start: fault latched (%s): clear it first",
                        st->d.name, fesla_status_name(w->fault));
    } else if (w->wstate == WAVE_NONE) {
        rc = fesla_fail(err, FESLA_E_STATE, "%s: start: no wave loaded", st->d.name);
    } else if (w->wstate == WAVE_RUNNING || w->wstate == WAVE_ARMED) {
        rc = fesla_fail(err, FESLA_E_BUSY, "%s: start: a wave is running", st->d.name);
    } else {
        /* at the first tick not yet computed, not before now (a late physics batch must not
         * start the wave in the past, before the shutter opened) and not before start_ns */
        int64_t n = w->tick + 1;
        int64_t k_now = (fesla_now_ns() - w->t0_ns + w->dt_ns - 1) / w->dt_ns;
        if (k_now > n)
            n = k_now;
        if (start_ns > 0) {
            int64_t k = (start_ns - w->t0_ns + w->dt_ns - 1) / w->dt_ns;
            if (k > n)
                n = k;
        }
        w->wstart_tick = n;
        w->wstate = WAVE_ARMED;
        w->wstop = false;
        w->werror = 0;
        w->wmsg[0] = 0;
        w->disturbance[0] = w->disturbance[1] = w->disturbance[2] = 0;
        if (started)
            *started = w->t0_ns + n * w->dt_ns;
    }
    pthread_mutex_unlock(&w->mu);
    return rc;
}

static int stage_wait(struct fesla_stage *s, int timeout_ms, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    int64_t until = fesla_now_ns() + (int64_t)timeout_ms * 1000000;
    struct timespec ts = {until / 1000000000, until % 1000000000};
    pthread_mutex_lock(&w->mu);
    while ((w->wstate == WAVE_RUNNING || w->wstate == WAVE_ARMED) && fesla_now_ns() < until)
        pthread_cond_timedwait(&w->cv, &w->mu, &ts);
    if (w->wstate == WAVE_RUNNING || w->wstate == WAVE_ARMED)
        rc = fesla_fail(err, FESLA_E_TIMEOUT, "%s: wave still running after %d ms", st->d.name,
                        timeout_ms);
    else if (w->wstate == WAVE_FAILED)
        rc = fesla_fail(err, w->werror, "%s: %s", st->d.name, w->wmsg);
    else if (w->wstate == WAVE_ABORTED)
        rc = fesla_fail(err, FESLA_E_STATE, "%s: the wave was aborted", st->d.name);
    pthread_mutex_unlock(&w->mu);
    return rc;
}

static int stage_abort(struct fesla_stage *s, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    stage_safe(s); /* stopping must not depend on the link being healthy */
    return rc;
}

static int stage_read_trace(struct fesla_stage *s, size_t first, struct fesla_trace_sample *buf,
                            size_t max, size_t *n, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    *n = 0;
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    pthread_mutex_lock(&w->mu);
    world_catch_up(w); /* the recorder as of now */
    if (first < w->ntrace) {
        size_t k = w->ntrace - first < max ? w->ntrace - first : max;
        memcpy(buf, w->trace + first, k * sizeof *buf);
        *n = k;
    }
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static int stage_clear_fault(struct fesla_stage *s, struct fesla_derr *err)
{
    struct sim_stage *st = ST(s);
    int rc = sim_check(&st->d, err);
    if (rc)
        return rc;
    struct sim_world *w = st->d.w;
    pthread_mutex_lock(&w->mu);
    w->fault = 0;
    for (int k = 0; k < 3; k++) { /* the push is gone; hold where the stage now is */
        sim_phys_shift(&w->phys, k, w->disturbance[k]);
        w->disturbance[k] = 0;
    }
    sim_phys_position(&w->phys, w->setpoint);
    sim_phys_gain(&w->phys, w->setpoint, 0);
    if (w->wstate == WAVE_FAILED)
        w->wstate = WAVE_LOADED;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static const struct fesla_stage_ops stage_ops = {
    .version = FESLA_STAGE_OPS_VERSION,
    .destroy = stage_destroy,
    .safe = stage_safe,
    .limits = stage_limits,
    .status = stage_status,
    .move = stage_move,
    .load = stage_load,
    .start = stage_start,
    .wait = stage_wait,
    .abort = stage_abort,
    .read_trace = stage_read_trace,
    .clear_fault = stage_clear_fault,
};

static int stage_create(const struct fesla_host *host, const char *name,
                        const struct fesla_options *opts, void **out, struct fesla_derr *err)
{
    (void)host;
    struct stage_opts o;
    memset(&o, 0, sizeof o);
    int rc = fesla_options_parse(stage_spec, opts, &o, name, err);
    if (rc)
        return rc;
    if (o.min_um >= o.max_um)
        return fesla_fail(err, FESLA_E_INVALID, "%s: min_um: must be below max_um (got %g >= %g)",
                          name, o.min_um, o.max_um);
    struct sim_truth truth;
    if ((rc = sim_truth_resolve(&o.t, &truth, err, name)))
        return rc;
    struct sim_stage *st = calloc(1, sizeof *st);
    if (!st)
        return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory", name);
    if ((rc = sim_dev_init(&st->d, name, &o.c, err))) {
        free(st);
        return rc;
    }
    st->base.ops = &stage_ops;
    st->max_wave = (size_t)o.max_wave;
    struct sim_world *w = st->d.w;
    pthread_mutex_lock(&w->mu);
    if (w->has_stage) {
        pthread_mutex_unlock(&w->mu);
        sim_dev_fini(&st->d);
        free(st);
        return fesla_fail(err, FESLA_E_STATE, "%s: world %s already has a stage", name, o.c.world);
    }
    w->has_stage = true;
    for (int k = 0; k < 3; k++) {
        w->min_um[k] = o.min_um;
        w->max_um[k] = o.max_um;
        if (w->setpoint[k] < o.min_um || w->setpoint[k] > o.max_um)
            w->setpoint[k] = (o.min_um + o.max_um) / 2;
    }
    if (sim_phys_init(&w->phys, &truth, 1.0 / w->rate_hz, w->setpoint)) {
        w->has_stage = false;
        pthread_mutex_unlock(&w->mu);
        sim_dev_fini(&st->d);
        free(st);
        return fesla_fail(err, FESLA_E_INVALID, "%s: delay_us: longer than %d servo cycles", name,
                          SIM_TRUTH_RING - 2);
    }
    w->noise_um = o.noise_um;
    w->following_limit_um = o.following_limit_um;
    w->on_target_um = o.on_target_um;
    w->fault_following_at_s = o.fault_following_at_s;
    w->fault_following_um = o.fault_following_um;
    pthread_mutex_unlock(&w->mu);
    *out = st;
    return FESLA_OK;
}

const struct fesla_factory sim_stage_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_STAGE,
    .description = "3-axis piezo stage at 20 kHz with its own true dynamics (preset offset or p545)",
    .options = stage_spec,
    .create = stage_create,
};
