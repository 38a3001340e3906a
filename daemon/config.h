/* config.h — feslad.conf (INI, DESIGN §6) and the built-in all-simulated configuration.
 *
 * Sections: [daemon] (endpoints, plugin_dir, data_dir, auth), [stage], [shutter], [gate],
 * [camera] (each `driver = NAME` plus that driver's own options, which the driver checks),
 * [calibration], [safety], and [planner] (an addition: how cuts are planned). The daemon's
 * own sections are parsed with the same option tables drivers use, so every bad key or value
 * is reported the same way: "[safety] max_arm_s: must be in [0.1, 3600] (got 5000)".
 */
#ifndef FESLAD_CONFIG_H
#define FESLAD_CONFIG_H

#include "fesla-driver.h"
#include "fesla-patterns.h"

#include <jansson.h>
#include <stddef.h>
#include <sys/types.h>

struct ini_entry {
    char section[32];
    char key[64];
    char value[512];
    int line;
};

struct daemon_cfg {
    char command[FESLA_OPT_STRLEN], events[FESLA_OPT_STRLEN];
    char plugin_dir[FESLA_OPT_STRLEN], data_dir[FESLA_OPT_STRLEN];
    int auth;                                  /* 0 none, 1 curve */
    char server_key[FESLA_OPT_STRLEN], clients[FESLA_OPT_STRLEN];
    int allow_remote;                          /* bind non-local endpoints without auth */
    int allow_any_path;                        /* absolute data paths outside data_dir */
    int64_t max_request_bytes;
    int64_t rt_priority;                       /* SCHED_FIFO priority of the motion thread */
    int lock_memory;
};

struct calibration_cfg {
    double um_per_pixel;                       /* 0: the camera's own pixel size */
    char focus_pixel[FESLA_OPT_STRLEN];        /* "u, v"; empty: the sensor's centre */
    double embryo_angle_deg;
    char axis_signs[FESLA_OPT_STRLEN];         /* "sx, sy, sz" */
    double image_angle_deg;
    int image_flip;                            /* 0 none, 1 x, 2 y, 3 xy */
};

struct safety_cfg {
    double max_arm_s;
    double dwell_speed_um_s, dwell_ms;
    double following_tolerance_um;             /* 0: each pattern's tolerance_um */
    double max_deviation_um;                   /* actual vs predicted, gate on or off */
    int64_t shutter_lease_ms;
    double settle_um, settle_timeout_ms;
    int64_t device_timeout_ms;                 /* during a cut (watchdog.c) */
};

struct planner_cfg {
    char model[FESLA_OPT_STRLEN];              /* identified, p545 or a model file */
    int on_drift;                              /* 0 warn, 1 refuse (cmd_identify.c) */
    int shaper;                                /* enum fesla_shaper */
    double speed;
    double max_duration_s;
};

struct config {
    char source[256];                          /* file name or "built-in --sim" */
    struct ini_entry *e;
    size_t n;
    struct daemon_cfg daemon;
    struct calibration_cfg calibration;
    struct safety_cfg safety;
    struct planner_cfg planner;
    fesla_model model;                         /* the model in use: planner.model, then
                                                  the latest stage.identify (cmd_identify.c) */
    char model_source[1400];                   /* where it came from: a file, "p545 (the prior)" */
};

/* Parse a file (or the built-in sim configuration when path is NULL); on failure err gets
 * "SOURCE:LINE: [section] key: problem (got value)" (no :LINE for a value that is not from the
 * file, no key for a problem of a whole section). Endpoints, paths, lists and the model file
 * are checked here too; each device section's own options are the driver's (instrument.c). */
int config_load(struct config *c, const char *path, char *err, size_t n);
void config_free(struct config *c);

/* Override one [daemon] value (command-line flags). */
int config_set(struct config *c, const char *section, const char *key, const char *value,
               char *err, size_t n);

/* A driver's or an option table's "NAME: key: problem (got value)" about section, in the form
 * above with the key's line; always -1. */
int config_option_error(const struct config *c, const char *section, const char *message,
                        char *err, size_t n);

const char *config_get(const struct config *c, const char *section, const char *key);
/* The options of a device section (everything but `driver`), pointing into c. */
size_t config_device_options(const struct config *c, const char *section,
                             struct fesla_option *out, size_t max);

/* The whole configuration as {section: {key: value}}, for config.get and the run files. */
json_t *config_to_json(const struct config *c);

#define DEFAULT_COMMAND_EP "ipc:///run/fesla/command"
#define DEFAULT_EVENTS_EP "ipc:///run/fesla/events"

#endif
