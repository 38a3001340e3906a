/* fesla-driver.h — the driver ABI: what a loadable device module exports and implements.
 *
 * A module (one folder under drivers/, built as fesla-NAME.so) exports exactly one symbol,
 * fesla_driver_entry, returning a struct fesla_module: the ABI version it was built against,
 * its name, and its factories, one per device kind it provides. A factory parses its options
 * (key = value pairs from the config section; unknown keys are errors) and creates a device.
 *
 * A device is a struct whose first member points at its kind's ops table; every ops table
 * starts with a version field, so the host can refuse a table it does not understand and a
 * driver can grow a table by appending members. Every device has safe(): idempotent, callable
 * from any thread and in any state, it closes the beam path or stops motion and returns
 * without blocking on the device. All other calls come from one thread at a time.
 *
 * Errors are typed (enum fesla_status) and carry a message naming what failed.
 * Times are CLOCK_MONOTONIC nanoseconds unless a field says otherwise; lengths are µm.
 */
#ifndef FESLA_DRIVER_H
#define FESLA_DRIVER_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FESLA_DRIVER_ABI_VERSION 1u
#define FESLA_DRIVER_ENTRY "fesla_driver_entry"

/* ---- errors ----------------------------------------------------------------------------- */

enum fesla_status {
    FESLA_OK = 0,
    FESLA_E_INVALID,     /* bad argument or option */
    FESLA_E_RANGE,       /* a target or a sample outside the device's range */
    FESLA_E_STATE,       /* not possible in the current state (e.g. start without load) */
    FESLA_E_BUSY,        /* the device is doing something that must finish first */
    FESLA_E_TIMEOUT,     /* the device did not answer or finish in time */
    FESLA_E_LOST,        /* the device is gone (unplugged, powered off, link down) */
    FESLA_E_FOLLOWING,   /* the stage could not follow its command */
    FESLA_E_OVERRUN,     /* data was lost (dropped frames, recorder overflow) */
    FESLA_E_PROTOCOL,    /* a garbled or unexpected reply */
    FESLA_E_IO,          /* an operating-system error talking to the device */
    FESLA_E_NOMEM,
    FESLA_E_UNSUPPORTED, /* the device cannot do this */
    FESLA_E_INTERNAL,
};

struct fesla_derr {
    int code;           /* enum fesla_status */
    char message[256];  /* names the device, the field or the value */
};

/* ---- options ---------------------------------------------------------------------------- */

struct fesla_option {
    const char *key, *value;
};

struct fesla_options {
    size_t n;
    const struct fesla_option *items;
};

enum fesla_option_type {
    FESLA_OPT_DOUBLE = 1,
    FESLA_OPT_INT,    /* int64_t */
    FESLA_OPT_BOOL,   /* int: true/false, yes/no, on/off, 1/0 */
    FESLA_OPT_STRING, /* char[FESLA_OPT_STRLEN] */
    FESLA_OPT_ENUM,   /* int: index into choices */
};

#define FESLA_OPT_STRLEN 128

/* A module describes its options with a table (terminated by key == NULL); the host's parser
 * (drivers/options.c) fills a struct, applies defaults, checks ranges and rejects unknown
 * keys, naming the key and the value. The table is also the option's documentation. */
struct fesla_option_spec {
    const char *key;
    enum fesla_option_type type;
    size_t offset;      /* where in the driver's options struct */
    const char *def;    /* default, as text */
    double min, max;    /* DOUBLE and INT */
    const char *const *choices; /* ENUM, NULL-terminated */
    const char *help;
};

/* ---- what the host offers a device ------------------------------------------------------ */

enum fesla_log_level { FESLA_LOG_ERROR = 0, FESLA_LOG_WARN, FESLA_LOG_INFO, FESLA_LOG_DEBUG };

struct fesla_host {
    uint32_t version; /* FESLA_HOST_VERSION */
    void *data;
    void (*log)(void *data, int level, const char *device, const char *message);
};
#define FESLA_HOST_VERSION 1u

/* ---- device kinds ----------------------------------------------------------------------- */

enum fesla_kind {
    FESLA_KIND_STAGE = 1,
    FESLA_KIND_SHUTTER = 2,
    FESLA_KIND_GATE = 3,   /* pulse picker */
    FESLA_KIND_CAMERA = 4,
};

/* Trigger lines a stage drives from its wave table, hardware-timed with the motion. */
#define FESLA_LINE_GATE 0x01u    /* pulse-picker enable */
#define FESLA_LINE_SHUTTER 0x02u /* shutter open */
#define FESLA_LINE_CAMERA 0x04u  /* camera trigger */

/* ---- stage ------------------------------------------------------------------------------ */

struct fesla_stage;

struct fesla_stage_limits {
    double min_um[3], max_um[3];
    double servo_rate_hz;   /* rate at which wave samples are executed */
    size_t max_wave;        /* longest wave the device accepts, samples */
    size_t max_trace;       /* longest trace it records, samples */
};

struct fesla_stage_status {
    double position_um[3];   /* measured */
    double target_um[3];     /* current setpoint */
    double following_um[3];  /* setpoint minus measured */
    uint32_t on_target;      /* bit per axis */
    uint32_t moving;         /* bit per axis */
    int wave_running;
    int64_t wave_sample;     /* index being executed, -1 if none */
    int fault;               /* enum fesla_status of the latched fault, FESLA_OK if none */
};

/* A whole sampled trajectory, executed at the servo rate: positions per sample plus the
 * trigger lines (FESLA_LINE_*) per sample. The device copies it during load. */
struct fesla_wave {
    size_t n;
    const double (*pos_um)[3];
    const uint8_t *lines; /* may be NULL: all low */
};

/* What the device's data recorder saw, one entry per wave sample. */
struct fesla_trace_sample {
    int64_t n;
    double cmd_um[3];
    double act_um[3];
    uint8_t lines;
};

struct fesla_stage_ops {
    uint32_t version; /* FESLA_STAGE_OPS_VERSION */
    void (*destroy)(struct fesla_stage *s);
    /* Stop motion where it is and drive every trigger line low. */
    void (*safe)(struct fesla_stage *s);
    int (*limits)(struct fesla_stage *s, struct fesla_stage_limits *out, struct fesla_derr *err);
    int (*status)(struct fesla_stage *s, struct fesla_stage_status *out, struct fesla_derr *err);
    /* Set the setpoint; the closed loop does the rest (no trajectory shaping). */
    int (*move)(struct fesla_stage *s, const double target_um[3], struct fesla_derr *err);
    int (*load)(struct fesla_stage *s, const struct fesla_wave *w, struct fesla_derr *err);
    /* Start the loaded wave at start_ns (0: as soon as possible); returns the actual start. */
    int (*start)(struct fesla_stage *s, int64_t start_ns, int64_t *started_ns,
                 struct fesla_derr *err);
    /* Wait until the wave has finished (FESLA_OK), failed (its error) or timeout_ms passed. */
    int (*wait)(struct fesla_stage *s, int timeout_ms, struct fesla_derr *err);
    int (*abort)(struct fesla_stage *s, struct fesla_derr *err);
    /* Copy up to max recorded samples from `first`; *n gets how many were copied. */
    int (*read_trace)(struct fesla_stage *s, size_t first, struct fesla_trace_sample *buf,
                      size_t max, size_t *n, struct fesla_derr *err);
    /* Clear a latched fault (following error, ...) once the cause is understood. */
    int (*clear_fault)(struct fesla_stage *s, struct fesla_derr *err);
};
#define FESLA_STAGE_OPS_VERSION 1u

struct fesla_stage {
    const struct fesla_stage_ops *ops;
};

/* ---- shutter ---------------------------------------------------------------------------- */

struct fesla_shutter;

enum fesla_shutter_state { FESLA_SHUTTER_CLOSED = 0, FESLA_SHUTTER_OPENING, FESLA_SHUTTER_OPEN,
                           FESLA_SHUTTER_CLOSING };

struct fesla_shutter_status {
    int commanded_open;
    int state;            /* enum fesla_shutter_state */
    int64_t lease_end_ns; /* when it closes by itself unless renewed, 0 if no lease */
    int external;         /* driven by a trigger line rather than by calls */
    double open_delay_s, close_delay_s;
};

struct fesla_shutter_ops {
    uint32_t version; /* FESLA_SHUTTER_OPS_VERSION */
    void (*destroy)(struct fesla_shutter *s);
    void (*safe)(struct fesla_shutter *s); /* close */
    /* Open; the shutter closes by itself lease_ms after the last open/renew (0: its default). */
    int (*open)(struct fesla_shutter *s, int lease_ms, struct fesla_derr *err);
    int (*renew)(struct fesla_shutter *s, struct fesla_derr *err);
    int (*close)(struct fesla_shutter *s, struct fesla_derr *err);
    int (*status)(struct fesla_shutter *s, struct fesla_shutter_status *out,
                  struct fesla_derr *err);
};
#define FESLA_SHUTTER_OPS_VERSION 1u

struct fesla_shutter {
    const struct fesla_shutter_ops *ops;
};

/* ---- gate (pulse picker) ---------------------------------------------------------------- */

struct fesla_gate;

struct fesla_gate_status {
    double rep_rate_hz;    /* seed rate / division */
    double delay_s;        /* enable to first passed pulse */
    int enabled;           /* software (master) enable */
    int external;          /* gated by a trigger line while enabled */
    uint64_t passed;       /* pulses the picker let through */
    uint64_t delivered;    /* of those, pulses that reached the sample (shutter open) */
};

struct fesla_pulse {
    int64_t t_ns;      /* CLOCK_MONOTONIC */
    double pos_um[3];  /* where it landed, stage frame (simulators only) */
    int delivered;
};

struct fesla_gate_ops {
    uint32_t version; /* FESLA_GATE_OPS_VERSION */
    void (*destroy)(struct fesla_gate *g);
    void (*safe)(struct fesla_gate *g); /* disable */
    /* A picker gated by a trigger line (status.external) follows the line only while enabled:
     * enable(1) connects the line, enable(0) and safe() disconnect it. Otherwise enable
     * passes pulses directly. */
    int (*enable)(struct fesla_gate *g, int on, struct fesla_derr *err);
    int (*status)(struct fesla_gate *g, struct fesla_gate_status *out, struct fesla_derr *err);
    /* Pulses since the last call (a bounded log; FESLA_E_OVERRUN if some were lost). */
    int (*read_pulses)(struct fesla_gate *g, struct fesla_pulse *buf, size_t max, size_t *n,
                       struct fesla_derr *err);
};
#define FESLA_GATE_OPS_VERSION 1u

struct fesla_gate {
    const struct fesla_gate_ops *ops;
};

/* ---- camera ----------------------------------------------------------------------------- */

struct fesla_camera;

enum fesla_trigger { FESLA_TRIGGER_INTERNAL = 0, FESLA_TRIGGER_SOFTWARE = 1 };

struct fesla_camera_settings {
    double exposure_s;
    double interval_s;     /* frame period in internal trigger (>= exposure + readout) */
    int roi[4];            /* x, y, width, height in sensor pixels */
    int binning;           /* 1, 2, 4, ... */
    double em_gain;        /* 1 = EM off */
    int trigger;           /* enum fesla_trigger */
};

struct fesla_camera_info {
    int sensor_width, sensor_height;
    double pixel_um;       /* in the sample plane */
    double min_exposure_s, readout_s;
    double max_em_gain;
    /* what the camera is set up for by its options (--describe): the daemon's defaults for an
     * acquisition; 0 where the driver does not say */
    double default_exposure_s, default_interval_s, default_em_gain;
};

struct fesla_frame {
    uint16_t *pixels;      /* host-provided, capacity `capacity` pixels */
    size_t capacity;
    int width, height;     /* filled in */
    uint64_t index;        /* device frame counter: gaps mean dropped frames */
    double t_camera_s;     /* exposure start, device clock from acquisition start */
    int64_t t_start_ns;    /* exposure start, CLOCK_MONOTONIC */
    double exposure_s;
    double stage_um[3];    /* stage position at mid-exposure, if the device knows (sim) */
};

struct fesla_camera_ops {
    uint32_t version; /* FESLA_CAMERA_OPS_VERSION */
    void (*destroy)(struct fesla_camera *c);
    void (*safe)(struct fesla_camera *c); /* stop acquiring */
    int (*info)(struct fesla_camera *c, struct fesla_camera_info *out, struct fesla_derr *err);
    int (*configure)(struct fesla_camera *c, const struct fesla_camera_settings *s,
                     struct fesla_derr *err);
    int (*start)(struct fesla_camera *c, int64_t frames, struct fesla_derr *err); /* 0: endless */
    int (*stop)(struct fesla_camera *c, struct fesla_derr *err);
    int (*trigger)(struct fesla_camera *c, struct fesla_derr *err); /* software trigger */
    /* Next frame into f (blocks up to timeout_ms). FESLA_E_OVERRUN: frames were dropped
     * before this one (f is valid; its index shows the gap). */
    int (*read_frame)(struct fesla_camera *c, struct fesla_frame *f, int timeout_ms,
                      struct fesla_derr *err);
};
#define FESLA_CAMERA_OPS_VERSION 1u

struct fesla_camera {
    const struct fesla_camera_ops *ops;
};

/* ---- modules ---------------------------------------------------------------------------- */

struct fesla_factory {
    uint32_t version; /* FESLA_FACTORY_VERSION */
    uint32_t kind;    /* enum fesla_kind */
    const char *description;
    const struct fesla_option_spec *options;
    /* Create a device; *device is a struct fesla_stage/shutter/gate/camera by kind. */
    int (*create)(const struct fesla_host *host, const char *name,
                  const struct fesla_options *opts, void **device, struct fesla_derr *err);
};
#define FESLA_FACTORY_VERSION 1u

struct fesla_module {
    uint32_t abi_version; /* FESLA_DRIVER_ABI_VERSION: checked before anything else */
    uint32_t size;        /* sizeof(struct fesla_module) as the module was built */
    const char *name;     /* matches the file: fesla-NAME.so */
    const char *description;
    size_t nfactories;
    const struct fesla_factory *const *factories;
};

typedef const struct fesla_module *(*fesla_driver_entry_fn)(void);

#ifdef __cplusplus
}
#endif
#endif
