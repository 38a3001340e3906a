/* fesla-patterns.h — the cut planner's public interface.
 *
 * A cut pattern (JSON, DESIGN §3) becomes a plan: raster curves covering the surface, a time law
 * that respects the stage limits, and gate/shutter signals, sampled at the plan rate (DESIGN §4).
 * The library is pure: it parses strings, never touches files, keeps no globals and starts no
 * threads, so the daemon, the CLI and the tests can all call it from wherever they like.
 *
 * Units are micrometres, seconds and degrees at this interface (radians only inside).
 * Positions are in the sample frame: origin at the anchor, z along the optical axis.
 */
#ifndef FESLA_PATTERNS_H
#define FESLA_PATTERNS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define FESLA_PATTERNS_VERSION 1

/* Every failure names the field, the problem and the value, so that a user can fix the input
 * without reading code: "parts[1].normal: is parallel to up (got [0,0,1])". */
typedef struct fesla_error {
    char field[96];
    char problem[192];
    char value[96];
} fesla_error;

/* ---- stage model ------------------------------------------------------------------------ */

typedef struct fesla_axis_model {
    double f_hz;   /* closed-loop natural frequency */
    double zeta;   /* damping ratio */
    double min_um; /* commanded range of the stage axis */
    double max_um;
} fesla_axis_model;

/* Per-axis closed loop G(s) = w^2/(s^2 + 2 zeta w s + w^2), input held per plan sample plus
 * delay_samples of pure delay. Limits apply to the modelled actual motion. The uncertainty box
 * is what the planner makes its plans robust to: a real stage never matches its model. */
typedef struct fesla_model {
    char name[32];
    fesla_axis_model axis[3];
    int delay_samples;
    double v_max_um_s, a_max_um_s2, j_max_um_s3;
    double f_rel_lo, f_rel_hi;       /* e.g. -0.10, +0.10 */
    double zeta_rel_lo, zeta_rel_hi; /* e.g. -0.30, 0 */
    double noise_um;                 /* sensor noise (rms), used by simulators only */
} fesla_model;

/* The reference model p545 (PI P-545 on an E-727, DESIGN §4). */
void fesla_model_p545(fesla_model *m);
/* Parse a model from JSON text (see patterns/models/p545.json); fields not given keep the
 * p545 values. Returns 0, or -1 with err filled in. */
int fesla_model_parse(fesla_model *m, const char *json, size_t len, fesla_error *err);
/* Copy of m with every axis' frequency and damping scaled: the "stage that is off". */
fesla_model fesla_model_perturbed(const fesla_model *m, double f_scale, double zeta_scale);

/* The model's exact discrete-time dynamics, for simulators and test benches: per axis the
 * state (position, velocity) advanced by dt with the input held (the delay is the caller's). */
typedef struct fesla_dynamics {
    double dt;
    double Ad[3][2][2], Bd[3][2];
} fesla_dynamics;
void fesla_dynamics_init(fesla_dynamics *d, const fesla_model *m, double dt);
void fesla_dynamics_step(const fesla_dynamics *d, double x[3][2], const double u[3]);

/* ---- patterns --------------------------------------------------------------------------- */

typedef struct fesla_pattern fesla_pattern;

fesla_pattern *fesla_pattern_parse(const char *json, size_t len, fesla_error *err);
void fesla_pattern_free(fesla_pattern *p);
/* The pattern with every default filled in, as compact JSON (caller frees with free()). */
char *fesla_pattern_to_json(const fesla_pattern *p);
/* Number of surfaces after flattening "multi". */
int fesla_pattern_parts(const fesla_pattern *p);
/* The smallest tolerance_um of its parts: what every pulse must meet. */
double fesla_pattern_tolerance(const fesla_pattern *p);
/* Distance from a point (sample frame) to the pattern's bounded surface (the union of parts). */
double fesla_pattern_distance(const fesla_pattern *p, const double pt[3]);
/* 1 if pt lies in any keep-out of the pattern. */
int fesla_pattern_in_keep_out(const fesla_pattern *p, const double pt[3]);

/* ---- plans ------------------------------------------------------------------------------ */

typedef enum fesla_shaper {
    FESLA_SHAPER_AUTO = 0, /* chosen per raster from measurements (see docs/planner.md) */
    FESLA_SHAPER_NONE,
    FESLA_SHAPER_ZV,
    FESLA_SHAPER_MZV,
    FESLA_SHAPER_ZVD,
    FESLA_SHAPER_EI,
} fesla_shaper;

typedef struct fesla_plan_options {
    double rate_hz;               /* plan (servo) rate, default 20000 */
    double rep_rate_hz;           /* laser repetition rate, default 16000 */
    double gate_delay_s;          /* pulse picker enable delay, default 5e-6 */
    double shutter_open_delay_s;  /* default 1.5e-3 */
    double shutter_close_delay_s; /* default 1.5e-3 */
    double tolerance_um;          /* > 0 overrides every part's tolerance_um; 0 keeps them */
    double from_um[3];            /* focus position (sample frame) before and after the plan */
    /* Calibration: stage = anchor - R * sample. Used to keep setpoints in the stage range. */
    double anchor_stage_um[3];
    double rotation[9]; /* row-major R */
    int64_t max_samples;
    double max_duration_s;
    fesla_shaper shaper;
    double speed; /* (0, 1]: scales the robust speed limits; the run-time-vs-error knob */
} fesla_plan_options;

void fesla_plan_options_default(fesla_plan_options *o);

typedef struct fesla_plan fesla_plan;

/* Build a plan. Cheap in memory: the raster is kept as curves, samples are produced on demand. */
fesla_plan *fesla_plan_create(const fesla_pattern *pat, const fesla_model *model,
                              const fesla_plan_options *opt, fesla_error *err);
void fesla_plan_free(fesla_plan *plan);

int64_t fesla_plan_samples(const fesla_plan *plan);
/* The pattern the plan cuts, with the options' overrides (e.g. tolerance) applied. */
const fesla_pattern *fesla_plan_pattern(const fesla_plan *plan);
double fesla_plan_rate(const fesla_plan *plan);
/* How the surface was rastered ("lines", "rings", "helix", "spiral", or a mix). */
const char *fesla_plan_raster(const fesla_plan *plan); /* e.g. "lines", "rings", "spiral" */
const char *fesla_plan_shaper_name(const fesla_plan *plan);

typedef struct fesla_sample {
    int64_t n;      /* sample index; t = n / rate */
    double cmd[3];  /* commanded focus position, sample frame (after shaping and feed-forward) */
    double act[3];  /* modelled actual focus position (nominal model) at t */
    uint8_t gate;   /* commanded pulse-picker enable */
    uint8_t shutter; /* commanded shutter state (1 = open) */
} fesla_sample;

/* Stream the plan: fills up to max samples and returns how many; 0 once the plan is done.
 * Memory stays bounded whatever the plan's length. */
size_t fesla_plan_read(fesla_plan *plan, fesla_sample *buf, size_t max);
void fesla_plan_rewind(fesla_plan *plan);

/* ---- evaluation ------------------------------------------------------------------------- */

typedef struct fesla_summary {
    double duration_s;
    int64_t samples;
    int64_t pulses;
    double cut_length_um;
    double first_pulse_s, last_pulse_s;
    double max_speed_um_s, max_accel_um_s2, max_jerk_um_s3;
    double min_cmd_um[3], max_cmd_um[3]; /* commanded range, stage frame */
    double err_rms_um, err_p99_um, err_max_um;
    double coverage;        /* share of surface points inside a delivered voxel, -1 if skipped */
    int64_t keep_out_hits;  /* pulses that landed in a keep-out */
    int nwarnings;
    char warnings[8][192];
} fesla_summary;

/* Replay the plan's commands through `truth` (the plan's own model if NULL): pulses are
 * delivered per DESIGN §4 and judged against the pattern's bounded surfaces. Coverage costs
 * more than the rest; pass coverage=0 to skip it. Rewinds the plan. */
int fesla_plan_evaluate(fesla_plan *plan, const fesla_model *truth, int coverage,
                        fesla_summary *out, fesla_error *err);

/* Judge pulses that were delivered, wherever their positions come from (a replayed model, a
 * recorded stage trace): distance to the pattern's bounded surface, keep-out hits, and
 * (optionally, it costs more) coverage of the surface by their voxels. The pattern must
 * outlive the accumulator. */
typedef struct fesla_placement fesla_placement;
typedef struct fesla_placement_stats {
    int64_t pulses;
    double err_rms_um, err_p99_um, err_max_um;
    double coverage; /* -1 if not asked for */
    int64_t keep_out_hits;
} fesla_placement_stats;

fesla_placement *fesla_placement_new(const fesla_pattern *pat, int coverage);
/* Add one pulse (sample frame); returns its distance to the surface. */
double fesla_placement_add(fesla_placement *p, const double pos[3]);
void fesla_placement_result(const fesla_placement *p, fesla_placement_stats *out);
void fesla_placement_free(fesla_placement *p);

#ifdef __cplusplus
}
#endif
#endif
