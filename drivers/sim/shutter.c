/* shutter.c — the simulated shutter: delays, state read-back and a dead-man lease.
 *
 * Opening takes open_delay_s, closing close_delay_s (blade shutters take milliseconds); a pulse
 * passes only while the blade is fully open. The lease is the hardware watchdog: an open
 * shutter closes by itself lease_ms after the last open or renew, so a host that hangs cannot
 * leave the beam path open. With external = true the blade follows the stage's shutter line
 * instead (like an SC10 in external gate mode), but only while armed: open() connects it to the
 * line under the same lease, close(), safe() and an expired lease disconnect and close it, so a
 * line that glitches outside a cut, or a host that hangs, cannot open the beam path.
 * fault_stuck makes a blade that no longer moves, to test that the host notices.
 */
#include "sim.h"

#include <stddef.h>
#include <stdlib.h>
#include <string.h>

struct shutter_opts {
    struct sim_common_opts c;
    double open_delay_s, close_delay_s;
    int64_t lease_ms;
    int external;
    int stuck;
};

static const char *const stuck_choices[] = {"none", "open", "closed", NULL};

static const struct fesla_option_spec shutter_spec[] = {
    SIM_COMMON_OPTIONS(struct shutter_opts),
    {"open_delay_s", FESLA_OPT_DOUBLE, offsetof(struct shutter_opts, open_delay_s), "0.0015", 0, 1,
     NULL, "from the open command to a fully open blade"},
    {"close_delay_s", FESLA_OPT_DOUBLE, offsetof(struct shutter_opts, close_delay_s), "0.0015", 0,
     1, NULL, "from the close command to a fully closed blade"},
    {"lease_ms", FESLA_OPT_INT, offsetof(struct shutter_opts, lease_ms), "500", 0, 600000, NULL,
     "dead-man lease: closes by itself this long after the last open/renew (0: no lease)"},
    {"external", FESLA_OPT_BOOL, offsetof(struct shutter_opts, external), "false", 0, 0, NULL,
     "follow the stage's shutter trigger line instead of calls"},
    {"fault_stuck", FESLA_OPT_ENUM, offsetof(struct shutter_opts, stuck), "none", 0, 0,
     stuck_choices, "fault: the blade is stuck open or closed"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct sim_shutter {
    struct fesla_shutter base;
    struct sim_dev d;
    int64_t lease_ns;
    int commanded; /* open, or armed to follow the line */
    int external;  /* the line drives the blade while armed */
};

#define SH(s) ((struct sim_shutter *)(s))

static void shutter_safe(struct fesla_shutter *s)
{
    struct sim_shutter *sh = SH(s);
    struct sim_world *w = sh->d.w;
    int64_t called = fesla_now_ns();
    int reaches = !sim_unreachable(&sh->d);
    pthread_mutex_lock(&w->mu);
    sim_log_safe(&sh->d, world_stamp(w, called), reaches);
    if (!reaches) { /* a lost shutter stays as it is (until its own lease runs out) */
        pthread_mutex_unlock(&w->mu);
        return;
    }
    w->shutter_external = false;
    if (switch_on_at(&w->shutter, INT64_MAX) || sh->commanded)
        switch_push(&w->shutter, world_stamp(w, called), 0);
    w->shutter.lease_end_ns = 0;
    sh->commanded = 0;
    pthread_mutex_unlock(&w->mu);
}

static void shutter_destroy(struct fesla_shutter *s)
{
    shutter_safe(s);
    struct sim_world *w = SH(s)->d.w;
    pthread_mutex_lock(&w->mu);
    w->has_shutter = false;
    pthread_mutex_unlock(&w->mu);
    sim_dev_fini(&SH(s)->d);
    free(s);
}

static int shutter_open(struct fesla_shutter *s, int lease_ms, struct fesla_derr *err)
{
    struct sim_shutter *sh = SH(s);
    int rc = sim_check(&sh->d, err);
    if (rc)
        return rc;
    if (lease_ms < 0)
        return fesla_fail(err, FESLA_E_INVALID, "%s: open: lease_ms must be >= 0 (got %d)",
                          sh->d.name, lease_ms);
    struct sim_world *w = sh->d.w;
    int64_t called = fesla_now_ns();
    pthread_mutex_lock(&w->mu);
    int64_t t = world_stamp(w, called);
    if (sh->external) { /* armed: from now the line decides */
        w->shutter_external = true;
        if (w->lines & FESLA_LINE_SHUTTER)
            switch_push(&w->shutter, t, 1);
    } else {
        switch_push(&w->shutter, t, 1);
    }
    int64_t lease = lease_ms ? (int64_t)lease_ms * 1000000 : sh->lease_ns;
    w->shutter.lease_end_ns = lease ? t + lease : 0;
    sh->lease_ns = lease ? lease : sh->lease_ns;
    sh->commanded = 1;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static int shutter_renew(struct fesla_shutter *s, struct fesla_derr *err)
{
    struct sim_shutter *sh = SH(s);
    int rc = sim_check(&sh->d, err);
    if (rc)
        return rc;
    struct sim_world *w = sh->d.w;
    int64_t called = fesla_now_ns();
    pthread_mutex_lock(&w->mu);
    int64_t t = world_stamp(w, called);
    if (!sh->commanded || (w->shutter.lease_end_ns && t >= w->shutter.lease_end_ns))
        rc = fesla_fail(err, FESLA_E_STATE, "%s: renew: the shutter is not open (lease expired?)",
                        sh->d.name);
    else if (w->shutter.lease_end_ns)
        w->shutter.lease_end_ns = t + sh->lease_ns;
    pthread_mutex_unlock(&w->mu);
    return rc;
}

static int shutter_close(struct fesla_shutter *s, struct fesla_derr *err)
{
    struct sim_shutter *sh = SH(s);
    int rc = sim_check(&sh->d, err);
    shutter_safe(s); /* closing is always attempted */
    return rc;
}

static int shutter_status(struct fesla_shutter *s, struct fesla_shutter_status *o,
                          struct fesla_derr *err)
{
    struct sim_shutter *sh = SH(s);
    int rc = sim_check(&sh->d, err);
    if (rc)
        return rc;
    struct sim_world *w = sh->d.w;
    memset(o, 0, sizeof *o);
    pthread_mutex_lock(&w->mu);
    int64_t now = fesla_now_ns();
    int armed = sh->commanded && !(w->shutter.lease_end_ns && now >= w->shutter.lease_end_ns);
    int cmd = sh->external ? armed && (w->lines & FESLA_LINE_SHUTTER) : armed;
    int phys = switch_on_at(&w->shutter, now);
    if (w->shutter_stuck == 1)
        phys = 1;
    if (w->shutter_stuck == 2)
        phys = 0;
    o->commanded_open = cmd;
    o->state = phys ? (cmd ? FESLA_SHUTTER_OPEN : FESLA_SHUTTER_CLOSING)
                    : (cmd ? FESLA_SHUTTER_OPENING : FESLA_SHUTTER_CLOSED);
    if (w->shutter_stuck && phys != cmd)
        o->state = phys ? FESLA_SHUTTER_OPEN : FESLA_SHUTTER_CLOSED; /* it will not move */
    o->lease_end_ns = cmd ? w->shutter.lease_end_ns : 0;
    o->external = sh->external;
    o->open_delay_s = w->shutter.on_delay_s;
    o->close_delay_s = w->shutter.off_delay_s;
    pthread_mutex_unlock(&w->mu);
    return FESLA_OK;
}

static const struct fesla_shutter_ops shutter_ops = {
    .version = FESLA_SHUTTER_OPS_VERSION,
    .destroy = shutter_destroy,
    .safe = shutter_safe,
    .open = shutter_open,
    .renew = shutter_renew,
    .close = shutter_close,
    .status = shutter_status,
};

static int shutter_create(const struct fesla_host *host, const char *name,
                          const struct fesla_options *opts, void **out, struct fesla_derr *err)
{
    (void)host;
    struct shutter_opts o;
    memset(&o, 0, sizeof o);
    int rc = fesla_options_parse(shutter_spec, opts, &o, name, err);
    if (rc)
        return rc;
    struct sim_shutter *sh = calloc(1, sizeof *sh);
    if (!sh)
        return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory", name);
    if ((rc = sim_dev_init(&sh->d, name, &o.c, err))) {
        free(sh);
        return rc;
    }
    sh->base.ops = &shutter_ops;
    sh->lease_ns = o.lease_ms * 1000000;
    struct sim_world *w = sh->d.w;
    pthread_mutex_lock(&w->mu);
    if (w->has_shutter) {
        pthread_mutex_unlock(&w->mu);
        sim_dev_fini(&sh->d);
        free(sh);
        return fesla_fail(err, FESLA_E_STATE, "%s: world %s already has a shutter", name, o.c.world);
    }
    w->has_shutter = true;
    sh->external = o.external;
    w->shutter_external = false; /* until open() arms it */
    w->shutter_stuck = o.stuck;
    w->shutter.on_delay_s = o.open_delay_s;
    w->shutter.off_delay_s = o.close_delay_s;
    w->shutter.n = 0;
    w->shutter.lease_end_ns = 0;
    pthread_mutex_unlock(&w->mu);
    *out = sh;
    return FESLA_OK;
}

const struct fesla_factory sim_shutter_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_SHUTTER,
    .description = "blade shutter with open/close delays and a dead-man lease",
    .options = shutter_spec,
    .create = shutter_create,
};
