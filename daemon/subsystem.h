/* subsystem.h — how a part of the daemon plugs in: its commands, its state, its hooks.
 *
 * Every part above the core (cuts, acquisitions, protocols, and later stage identification,
 * calibration, tracking, live view) is one file, or a few, that describes itself with a
 * struct subsystem and registers it with FESLAD_SUBSYSTEM(). Nothing central lists them:
 *   - its commands go into the daemon's command table (name, the least role, handler);
 *   - start() makes its state (one struct, owned by the control thread) and registers its
 *     event and job listeners (bus.h, jobs.h); subsystem_state() finds the state again;
 *   - tick() runs every turn of the control loop, status() adds its part to `status`,
 *     state() may name the instrument's state ("acquiring"), stop() ends it at shutdown,
 *     after the beam is safe (in the reverse order of start).
 * Registration happens before main() (a constructor); after that the table is read-only.
 * Every hook runs on the control thread.
 */
#ifndef FESLAD_SUBSYSTEM_H
#define FESLAD_SUBSYSTEM_H

#include <jansson.h>
#include <stddef.h>

struct daemon;
struct request;

struct command {
    const char *name;
    int role; /* the least role that may use it (ROLE_OBSERVER or ROLE_OPERATOR) */
    void (*run)(struct daemon *d, struct request *r);
};

struct subsystem {
    const char *name;
    int order;                       /* start and tick order, low first */
    const struct command *commands;  /* ends with {NULL}; may be NULL */
    int (*start)(struct daemon *d, void **state, char *err, size_t n);
    void (*tick)(struct daemon *d, void *state);
    void (*status)(struct daemon *d, void *state, json_t *status);
    const char *(*state)(struct daemon *d, void *state);
    void (*stop)(struct daemon *d, void *state);
};

#define SUBSYSTEMS_MAX 32

void subsystem_register(const struct subsystem *s);
#define FESLAD_SUBSYSTEM(s)                                                                      \
    __attribute__((constructor)) static void register_##s(void) { subsystem_register(&s); }

/* The registered subsystems in order (n of them). */
const struct subsystem *const *subsystems(size_t *n);
/* The state its start() made, or NULL. */
void *subsystem_state(struct daemon *d, const struct subsystem *s);

/* Start every subsystem in order; on failure the started ones are stopped. */
int subsystems_start(struct daemon *d, char *err, size_t n);
void subsystems_tick(struct daemon *d);
void subsystems_status(struct daemon *d, json_t *status);
/* The first subsystem that names a state, or NULL. */
const char *subsystems_state(struct daemon *d);
void subsystems_stop(struct daemon *d);

/* The command table: find a command by name (NULL if none), and every name, sorted. */
const struct command *command_find(const char *name);
void command_names(char *buf, size_t n);

#endif
