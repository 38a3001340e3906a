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
    int fault_from;               /* 0: from the device's creation, 1: from the world's first wave */
    double latency_ms;            /* every call takes this long: a slow link */
};

#define SIM_COMMON_OPTIONS(type)                                                                 \
    {"world", FESLA_OPT_STRING, offsetof(type, c.world), "default", 0, 0, NULL,                 \
     "devices with the same world share one simulated instrument"},                            \
    {"fault_lost_after_s", FESLA_OPT_DOUBLE, offsetof(type, c.fault_lost_after_s), "0", 0, 1e6,  \
     NULL, "fault: the device is lost this long after creation (0: never)"},                   \
    {"fault_timeout_after_s", FESLA_OPT_DOUBLE, offsetof(type, c.fault_timeout_after_s), "0", 0, \
     1e6, NULL, "fault: the device stops answering this long after creation (0: never)"},     \
    {"timeout_ms", FESLA_OPT_INT, offsetof(type, c.timeout_ms), "200", 1, 60000, NULL,         \
     "how long a call waits for an answer"},                                                   \
    {"fault_from", FESLA_OPT_ENUM, offsetof(type, c.fault_from), "create", 0, 0,               \
     sim_fault_from_choices,                                                                   \
     "fault_*_after_s count from the device's creation or from the start of its world's "     \
     "first wave (a fault at a chosen moment of a cut)"},                                     \
    {"latency_ms", FESLA_OPT_DOUBLE, offsetof(type, c.latency_ms), "0", 0, 1000, NULL,         \
     "every call takes this long, as on a slow link (an sc10 at 9600 baud: about 13 ms)"}

extern const char *const sim_fault_from_choices[];

struct sim_dev {
    char name[64];
    struct sim_world *w;
    int64_t created_ns;
    struct sim_common_opts c;
    int fault_logged;             /* the fault's onset is in the pulse log */
};

/* FESLA_OK, or the injected fault that applies now (a silent device makes the caller wait
 * timeout_ms first). */
int sim_check(struct sim_dev *d, struct fesla_derr *err);
/* The device is lost or silent now: its safe() no longer reaches it (the other barriers must
 * close the beam), and what it says is not heard. */
int sim_unreachable(struct sim_dev *d);
/* safe() called on a device: logged at the moment it takes effect (t, the command's stamp),
 * with whether it reached the device. Caller holds d->w->mu; reaches from sim_unreachable(),
 * asked before taking it. */
void sim_log_safe(struct sim_dev *d, int64_t t, int reaches);
int sim_dev_init(struct sim_dev *d, const char *name, const struct sim_common_opts *c,
                 struct fesla_derr *err);
void sim_dev_fini(struct sim_dev *d);

extern const struct fesla_factory sim_stage_factory, sim_shutter_factory, sim_gate_factory,
    sim_camera_factory;

#endif
