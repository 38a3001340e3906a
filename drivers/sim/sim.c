/* sim.c — the sim module: every device kind, simulated honestly (the files of drivers/sim).
 * The one exported symbol is fesla_driver_entry. */
#include "sim.h"

#include <string.h>
#include <time.h>

int sim_dev_init(struct sim_dev *d, const char *name, const struct sim_common_opts *c,
                 struct fesla_derr *err)
{
    snprintf(d->name, sizeof d->name, "%s", name);
    d->c = *c;
    d->created_ns = fesla_now_ns();
    d->w = world_acquire(c->world, err);
    return d->w ? FESLA_OK : (err ? err->code : FESLA_E_INTERNAL);
}

void sim_dev_fini(struct sim_dev *d)
{
    world_release(d->w);
    d->w = NULL;
}

const char *const sim_fault_from_choices[] = {"create", "wave", NULL};

/* Which injected fault applies now: 0 none, FESLA_E_LOST or FESLA_E_TIMEOUT; *onset when it
 * began (CLOCK_MONOTONIC). */
static int fault_now(struct sim_dev *d, int64_t *onset)
{
    int64_t base = d->c.fault_from ? __atomic_load_n(&d->w->first_wave_ns, __ATOMIC_ACQUIRE)
                                   : d->created_ns;
    if (!base)
        return 0; /* counting from a wave that has not started */
    int64_t now = fesla_now_ns();
    int64_t lost = d->c.fault_lost_after_s > 0 ? base + (int64_t)(d->c.fault_lost_after_s * 1e9) : INT64_MAX;
    int64_t silent = d->c.fault_timeout_after_s > 0 ? base + (int64_t)(d->c.fault_timeout_after_s * 1e9) : INT64_MAX;
    int code = 0;
    *onset = INT64_MAX;
    if (lost <= now)
        code = FESLA_E_LOST, *onset = lost;
    if (silent <= now && silent < *onset)
        code = FESLA_E_TIMEOUT, *onset = silent;
    /* any device thread may be first to see it (the watchdog's safe() and the call it waits
     * for): logged once */
    if (code && !__atomic_exchange_n(&d->fault_logged, 1, __ATOMIC_ACQ_REL)) {
        pthread_mutex_lock(&d->w->mu);
        world_log(d->w, "F %s %s %lld\n", d->name, code == FESLA_E_LOST ? "lost" : "timeout",
                  (long long)*onset);
        pthread_mutex_unlock(&d->w->mu);
    }
    return code;
}

int sim_unreachable(struct sim_dev *d)
{
    int64_t onset;
    return fault_now(d, &onset) != 0;
}

void sim_log_safe(struct sim_dev *d, int64_t t, int reaches)
{
    world_log(d->w, "S %s %lld %d\n", d->name, (long long)t, reaches);
}

int sim_check(struct sim_dev *d, struct fesla_derr *err)
{
    if (d->c.latency_ms > 0) {
        int64_t ns = (int64_t)(d->c.latency_ms * 1e6);
        struct timespec ts = {ns / 1000000000, ns % 1000000000};
        nanosleep(&ts, NULL);
    }
    int64_t onset;
    int code = fault_now(d, &onset);
    if (code == FESLA_E_LOST)
        return fesla_fail(err, FESLA_E_LOST, "%s: device lost (fault_lost_after_s = %g)", d->name,
                          d->c.fault_lost_after_s);
    if (code == FESLA_E_TIMEOUT) {
        struct timespec ts = {d->c.timeout_ms / 1000, (d->c.timeout_ms % 1000) * 1000000};
        nanosleep(&ts, NULL); /* nobody answers: the caller waits out its timeout */
        return fesla_fail(err, FESLA_E_TIMEOUT, "%s: no answer within %lld ms (fault_timeout_after_s = %g)",
                          d->name, (long long)d->c.timeout_ms, d->c.fault_timeout_after_s);
    }
    return FESLA_OK;
}

static const struct fesla_factory *const factories[] = {&sim_stage_factory, &sim_shutter_factory,
                                                        &sim_gate_factory, &sim_camera_factory};

static const struct fesla_module module = {
    .abi_version = FESLA_DRIVER_ABI_VERSION,
    .size = sizeof(struct fesla_module),
    .name = "sim",
    .description = "simulated instrument: stage, shutter, pulse picker and EM-CCD sharing one physics",
    .nfactories = sizeof factories / sizeof *factories,
    .factories = factories,
};

__attribute__((visibility("default"))) const struct fesla_module *fesla_driver_entry(void)
{
    return &module;
}
