/* gate.c — the simulated pulse picker: a divider on the seed laser and a gated enable.
 *
 * The seed runs at seed_hz; the picker passes every division-th pulse (80 MHz / 5000 =
 * 16 kHz) while enabled, counting from delay_s after the enable. With external = true the
 * enable is the stage's gate trigger line, hardware-timed with the motion (the wave's start
 * resynchronises the divider, so pulses fall at k / rep from the start as DESIGN §4 plans);
 * enable(0) and safe() disconnect the line, enable(1) connects it again.
 * A passed pulse is delivered if the shutter is open and lands where the stage holds the
 * sample; the log of recent pulses is there for tests and for the daemon's record.
 */
#include "sim.h"

#include <stddef.h>
#include <stdlib.h>
#include <string.h>

struct gate_opts {
    struct sim_common_opts c;
    double seed_hz;
    int64_t division;
    double delay_s;
    int external;
    char pulse_log[FESLA_OPT_STRLEN];
};

static const struct fesla_option_spec gate_spec[] = {
    SIM_COMMON_OPTIONS(struct gate_opts),
    FESLA_PICKER_OPTIONS(struct gate_opts),
    {"external", FESLA_OPT_BOOL, offsetof(struct gate_opts, external), "true", 0, 0, NULL,
     "enable from the stage's gate trigger line (and not only by calls)"},
    {"pulse_log", FESLA_OPT_STRING, offsetof(struct gate_opts, pulse_log), "", 0, 0, NULL,
     "append every pulse the picker passes (and the world's faults, waves and safe() calls) to "
     "this file, for tests that judge the beam from the picker itself (empty: none)"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct sim_gate {
    struct fesla_gate base;
    struct sim_dev d;
    int line;    /* configured to follow the stage's gate line */
    int enabled;
};

#define GT(g) ((struct sim_gate *)(g))

static void gate_safe(struct fesla_gate *g)
{
    struct sim_gate *gt = GT(g);
    struct sim_world *w = gt->d.w;
    int64_t called = fesla_now_ns();
    int reaches = !sim_unreachable(&gt->d);
    pthread_mutex_lock(&w->mu);
    sim_log_safe(&gt->d, world_stamp(w, called), reaches);
    if (!reaches) { /* a lost picker keeps following the line: the stage and the shutter must act */
        pthread_mutex_unlock(&w->mu);
        return;
    }
    w->gate_external = false; /* the line no longer reaches the picker */
    switch_push(&w->gate, world_stamp(w, called), 0);
    gt->enabled = 0;
    pthread_mutex_unlock(&w->mu);
}

static void gate_destroy(struct fesla_gate *g)
{
    gate_safe(g);
    struct sim_world *w = GT(g)->d.w;
    pthread_mutex_lock(&w->mu);
    w->has_gate = false;
    pthread_mutex_unlock(&w->mu);
    sim_dev_fini(&GT(g)->d);
    free(g);
}

/* With the line configured, enable is the picker's master switch: 1 hands the picker to the
 * trigger line (it follows the line from now on), 0 takes it away. Without it, enable gates
 * the pulses directly. */
static int gate_enable(struct fesla_gate *g, int on, struct fesla_derr *err)
{
    struct sim_gate *gt = GT(g);
    int rc = on || sim_unreachable(&gt->d) ? sim_check(&gt->d, err) : FESLA_OK;
    if (rc)
        return rc;
    struct sim_world *w = gt->d.w;
    int64_t called = fesla_now_ns();
    pthread_mutex_lock(&w->mu);
    int64_t t = world_stamp(w, called);
    if (gt->line) {
        w->gate_external = !!on;
        switch_push(&w->gate, t, on && (w->lines & FESLA_LINE_GATE));
    } else {
        switch_push(&w->gate, t, !!on);
    }
    gt->enabled = !!on;
    pthread_mutex_unlock(&w->mu);
    return on ? FESLA_OK : sim_check(&gt->d, err);
}

static int gate_status(struct fesla_gate *g, struct fesla_gate_status *o, struct fesla_derr *err)
{
    struct sim_gate *gt = GT(g);
    int rc = sim_check(&gt->d, err);
    if (rc)
        return rc;
    struct sim_world *w = gt->d.w;
    memset(o, 0, sizeof *o);
    pthread_mutex_lock(&w->mu);
    world_catch_up(w); /* the counters as of now */
    o->rep_rate_hz = w->rep_hz;
    o->delay_s = w->gate.on_delay_s;
    o->enabled = gt->enabled;
    o->external = gt->line;
    o->passed = w->passed;
    o->delivered = w->delivered;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static int gate_read_pulses(struct fesla_gate *g, struct fesla_pulse *buf, size_t max, size_t *n,
                            struct fesla_derr *err)
{
    struct sim_gate *gt = GT(g);
    *n = 0;
    int rc = sim_check(&gt->d, err);
    if (rc)
        return rc;
    struct sim_world *w = gt->d.w;
    pthread_mutex_lock(&w->mu);
    world_catch_up(w);
    size_t k = w->plog_count < max ? w->plog_count : max;
    for (size_t i = 0; i < k; i++)
        buf[i] = w->plog[(w->plog_head + i) % w->plog_cap];
    w->plog_head = (w->plog_head + k) % w->plog_cap;
    w->plog_count -= k;
    bool lost = w->plog_overrun;
    w->plog_overrun = false;
    pthread_mutex_unlock(&w->mu);
    *n = k;
    if (lost)
        return fesla_fail(err, FESLA_E_OVERRUN, "%s: the pulse log overflowed: read more often",
                          gt->d.name);
    return FESLA_OK;
}

static const struct fesla_gate_ops gate_ops = {
    .version = FESLA_GATE_OPS_VERSION,
    .destroy = gate_destroy,
    .safe = gate_safe,
    .enable = gate_enable,
    .status = gate_status,
    .read_pulses = gate_read_pulses,
};

static int gate_create(const struct fesla_host *host, const char *name,
                       const struct fesla_options *opts, void **out, struct fesla_derr *err)
{
    (void)host;
    struct gate_opts o;
    memset(&o, 0, sizeof o);
    int rc = fesla_options_parse(gate_spec, opts, &o, name, err);
    if (rc)
        return rc;
    double rep = o.seed_hz / (double)o.division;
    if (rep > 1e6)
        return fesla_fail(err, FESLA_E_INVALID,
                          "%s: division: seed_hz / division = %g Hz is above 1 MHz (got %lld)",
                          name, rep, (long long)o.division);
    struct sim_gate *gt = calloc(1, sizeof *gt);
    if (!gt)
        return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory", name);
    if ((rc = sim_dev_init(&gt->d, name, &o.c, err))) {
        free(gt);
        return rc;
    }
    gt->base.ops = &gate_ops;
    struct sim_world *w = gt->d.w;
    pthread_mutex_lock(&w->mu);
    if (w->has_gate) {
        pthread_mutex_unlock(&w->mu);
        sim_dev_fini(&gt->d);
        free(gt);
        return fesla_fail(err, FESLA_E_STATE, "%s: world %s already has a gate", name, o.c.world);
    }
    w->has_gate = true;
    w->rep_hz = rep;
    w->gate.on_delay_s = w->gate.off_delay_s = o.delay_s;
    w->gate.n = 0;
    if (o.pulse_log[0] && (rc = world_open_log(w, o.pulse_log, err))) {
        w->has_gate = false;
        pthread_mutex_unlock(&w->mu);
        sim_dev_fini(&gt->d);
        free(gt);
        return rc;
    }
    w->gate_external = o.external;
    gt->line = o.external;
    gt->enabled = o.external;
    w->passed = w->delivered = 0;
    /* the free-running grid continues from now */
    w->grid_anchor_ns = w->t0_ns + w->tick * w->dt_ns;
    w->next_pulse = 0;
    pthread_mutex_unlock(&w->mu);
    *out = gt;
    return FESLA_OK;
}

const struct fesla_factory sim_gate_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_GATE,
    .description = "pulse picker: seed divider with a gated enable",
    .options = gate_spec,
    .create = gate_create,
};
