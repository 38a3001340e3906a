/* gate.c — a pulse picker whose TTL gate input is wired to one of the controller's trigger
 * outputs (OUT1..3): the picker passes pulses while the line is high, and the line is high on
 * exactly the wave points the stage's trajectory marks for the gate (TWS). enable(1) lets the
 * next wave program those points; enable(0) and safe() clear them (TWC) and drive the line low
 * (DIO), at once if the link is free, else right after the transaction under way. The picker
 * itself (its divider on the seed laser) is configured by its own means; its rate and delay
 * are options here, so that plans use them. It cannot count the pulses it passed.
 */
#include "pi.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct gate_opts {
    struct pi_link_opts l;
    int64_t line;
    double seed_hz;
    int64_t division;
    double delay_s;
};

static const struct fesla_option_spec gate_spec[] = {
    PI_LINK_OPTIONS(struct gate_opts),
    {"line", FESLA_OPT_INT, offsetof(struct gate_opts, line), "1", 1, 3, NULL,
     "the controller's trigger output wired to the picker's gate (OUT1..3)"},
    FESLA_PICKER_OPTIONS(struct gate_opts),
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct pi_gate {
    struct fesla_gate base;
    char name[64];
    struct pi_ctl *c;
    struct gate_opts o;
};

#define GT(g) ((struct pi_gate *)(g))

static void gate_safe(struct fesla_gate *g) { pi_ctl_gate_off(GT(g)->c); }

static void gate_destroy(struct fesla_gate *g)
{
    struct pi_gate *gt = GT(g);
    gate_safe(g);
    atomic_store(&gt->c->gate_line, 0);
    pi_ctl_put(gt->c);
    free(gt);
}

static int gate_enable(struct fesla_gate *g, int on, struct fesla_derr *e)
{
    (void)e;
    struct pi_gate *gt = GT(g);
    if (on)
        atomic_store(&gt->c->gate_enabled, 1);
    else
        pi_ctl_gate_off(gt->c);
    return FESLA_OK;
}

static int gate_status(struct fesla_gate *g, struct fesla_gate_status *o, struct fesla_derr *e)
{
    (void)e;
    struct pi_gate *gt = GT(g);
    memset(o, 0, sizeof *o);
    o->rep_rate_hz = gt->o.seed_hz / (double)gt->o.division;
    o->delay_s = gt->o.delay_s;
    o->enabled = atomic_load(&gt->c->gate_enabled);
    o->external = 1;
    return FESLA_OK;
}

static int gate_read_pulses(struct fesla_gate *g, struct fesla_pulse *buf, size_t max, size_t *n,
                            struct fesla_derr *e)
{
    (void)buf, (void)max;
    *n = 0;
    return fesla_fail(e, FESLA_E_UNSUPPORTED, "%s: the picker does not report its pulses", GT(g)->name);
}

static const struct fesla_gate_ops gate_ops = {
    .version = FESLA_GATE_OPS_VERSION,
    .destroy = gate_destroy,
    .safe = gate_safe,
    .enable = gate_enable,
    .status = gate_status,
    .read_pulses = gate_read_pulses,
};

static int gate_create(const struct fesla_host *host, const char *name, const struct fesla_options *opts,
                       void **out, struct fesla_derr *e)
{
    (void)host;
    struct pi_gate *gt = calloc(1, sizeof *gt);
    if (!gt)
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory", name);
    snprintf(gt->name, sizeof gt->name, "%s", name);
    int rc = fesla_options_parse(gate_spec, opts, &gt->o, name, e);
    if (!rc && !(gt->c = pi_ctl_get(&gt->o.l, name, e)))
        rc = e->code;
    if (rc) {
        free(gt);
        return rc;
    }
    atomic_store(&gt->c->gate_line, (int)gt->o.line);
    pi_ctl_gate_off(gt->c); /* low until a cut hands the line to a wave */
    gt->base.ops = &gate_ops;
    *out = gt;
    return FESLA_OK;
}

const struct fesla_factory pi_gate_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_GATE,
    .description = "a pulse picker gated by a PI controller's trigger output, on the wave's gate points",
    .options = gate_spec,
    .create = gate_create,
};
