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

int sim_check(struct sim_dev *d, struct fesla_derr *err)
{
    double age = (fesla_now_ns() - d->created_ns) * 1e-9;
    if (d->c.fault_lost_after_s > 0 && age >= d->c.fault_lost_after_s)
        return fesla_fail(err, FESLA_E_LOST, "%s: device lost (fault_lost_after_s = %g)", d->name,
                          d->c.fault_lost_after_s);
    if (d->c.fault_timeout_after_s > 0 && age >= d->c.fault_timeout_after_s) {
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
