/* sim.h — what the sim devices share: their world, their name, and injected faults. */
#ifndef FESLA_SIM_H
#define FESLA_SIM_H

#include "fesla-driver-util.h"
#include "world.h"

#include <stdio.h>

/* Options every sim device takes (first in each device's option struct). */
struct sim_common_opts {
    char world[FESLA_OPT_STRLEN];
    double fault_lost_after_s;    /* the device disappears: every call fails FESLA_E_LOST */
    double fault_timeout_after_s; /* the device stops answering: calls wait, then TIMEOUT */
    int64_t timeout_ms;
};

#define SIM_COMMON_OPTIONS(type)                                                                 \
    {"world", FESLA_OPT_STRING, offsetof(type, c.world), "default", 0, 0, NULL,                 \
     "devices with the same world share one simulated instrument"},                            \
    {"fault_lost_after_s", FESLA_OPT_DOUBLE, offsetof(type, c.fault_lost_after_s), "0", 0, 1e6,  \
     NULL, "fault: the device is lost this long after creation (0: never)"},                   \
    {"fault_timeout_after_s", FESLA_OPT_DOUBLE, offsetof(type, c.fault_timeout_after_s), "0", 0, \
     1e6, NULL, "fault: the device stops answering this long after creation (0: never)"},     \
    {"timeout_ms", FESLA_OPT_INT, offsetof(type, c.timeout_ms), "200", 1, 60000, NULL,         \
     "how long a call waits for an answer"}

struct sim_dev {
    char name[64];
    struct sim_world *w;
    int64_t created_ns;
    struct sim_common_opts c;
};

/* FESLA_OK, or the injected fault that applies now. */
int sim_check(struct sim_dev *d, struct fesla_derr *err);
int sim_dev_init(struct sim_dev *d, const char *name, const struct sim_common_opts *c,
                 struct fesla_derr *err);
void sim_dev_fini(struct sim_dev *d);

extern const struct fesla_factory sim_stage_factory, sim_shutter_factory, sim_gate_factory,
    sim_camera_factory;

#endif
