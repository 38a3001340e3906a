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

#define FESLA_PATTERNS_VERSION 3

/* Every failure names the field, the problem and the value, so that a user can fix the input
 * without reading code: "parts[1].normal: is parallel to up (got [0,0,1])". */
typedef enum fesla_error_code {
    FESLA_ERROR_INVALID = 0,     /* the input is wrong: fix the named field */
    FESLA_ERROR_UNPLANNABLE = 1, /* valid, but no plan keeps the guarantee over the box */
    FESLA_ERROR_NOMEM = 2,
} fesla_error_code;

typedef struct fesla_error {
    char field[96];
    char problem[192];
    char value[96];
    int code; /* fesla_error_code */
} fesla_error;

/* ---- stage model ------------------------------------------------------------------------ */

typedef struct fesla_axis_model {
    double f_hz;   /* closed-loop natural frequency */
    double zeta;   /* damping ratio */
    double min_um; /* commanded range of the stage axis */
    double max_um;
    /* since version 2 */
    double gain;    /* static gain of motion about where the plan starts (1: exact) */
    double delay_s; /* pure delay from command to motion, any fraction of a sample */
} fesla_axis_model;

/* The uncertainty box of one axis: closed ranges [lo, hi] that a real stage of this model
 * lies in. Plans keep their guarantee for every stage in the box (docs/planner.md). */
typedef struct fesla_axis_box {
    double f_hz[2];
    double zeta[2];
    double gain[2];
    double delay_s[2];
} fesla_axis_box;

/* Where a model came from when it was measured on a stage (stage.identify fills it in). */
typedef struct fesla_identified {
    int present;
    char date[40];              /* ISO 8601, UTC: "2025-05-01T12:00:00Z" */
    char stage[96];             /* which stage: controller, serial number, mount */
    char method[64];            /* excitation, e.g. "chirp 5-400 Hz, 2 s" */
    fesla_axis_box ci[3];       /* the fit's confidence intervals (the box adds a margin) */
    double validation_rms_um[3]; /* fit error on a separate validation wave, per axis */
    double duration_s;          /* how long the excitation took */
    char notes[256];
} fesla_identified;

/* Per-axis closed loop G(s) = gain w^2/(s^2 + 2 zeta w s + w^2) e^{-s delay}, input held per
 * plan sample (ZOH). Limits apply to the modelled actual motion. The uncertainty box is what
 * the planner makes its plans robust to: a real stage never matches its model. */
typedef struct fesla_model {
    char name[32];
    fesla_axis_model axis[3];
    int delay_samples; /* legacy mirror of axis[0].delay_s in 20 kHz samples (rounded) */
    double v_max_um_s, a_max_um_s2, j_max_um_s3;
    /* legacy mirror of box[0] relative to axis[0] (read-only: box[] is what plans use) */
    double f_rel_lo, f_rel_hi;
    double zeta_rel_lo, zeta_rel_hi;
    double noise_um; /* sensor noise (rms), used by simulators only */
    /* since version 2 */
    fesla_axis_box box[3];
    fesla_identified identified;
} fesla_model;

/* The reference model p545 (PI P-545 on an E-727, DESIGN §4). */
void fesla_model_p545(fesla_model *m);
/* Parse a model from JSON text (see docs/planner.md "Model files" and
 * patterns/models/p545.json); fields not given keep the p545 values. Returns 0, or -1 with
 * err filled in. */
int fesla_model_parse(fesla_model *m, const char *json, size_t len, fesla_error *err);
/* The model as JSON text that fesla_model_parse reads back to the same model (caller frees
 * with free()); NULL only when out of memory. */
char *fesla_model_to_json(const fesla_model *m);
/* 0 if m can be planned for, or -1 naming the first bad field ("box.x.f_hz", ...). */
int fesla_model_check(const fesla_model *m, fesla_error *err);
/* Copy of m with every axis' frequency and damping scaled: the "stage that is off". The box
 * is scaled with them, so the copy is the same model around another centre. */
fesla_model fesla_model_perturbed(const fesla_model *m, double f_scale, double zeta_scale);
/* Copy of m whose nominal parameters sit at a point of its box: where[k][p] in [0, 1] for
 * axis k and parameter p (0 f, 1 zeta, 2 gain, 3 delay), 0 the low end and 1 the high end. */
fesla_model fesla_model_box_point(const fesla_model *m, const double where[3][4]);
/* Replace the box of every axis by relative ranges about its nominal values: f and zeta and
 * gain by factors (1 + lo, 1 + hi), the delay by offsets in seconds. */
void fesla_model_set_box(fesla_model *m, const double f_rel[2], const double zeta_rel[2],
                         const double gain_rel[2], const double delay_s[2]);

/* The model's exact discrete-time dynamics without delay or gain (those are the caller's),
 * kept for older simulators: per axis the state (position, velocity) advanced by dt with the
 * input held. New code should use fesla_stagesim. */
typedef struct fesla_dynamics {
    double dt;
    double Ad[3][2][2], Bd[3][2];
} fesla_dynamics;
void fesla_dynamics_init(fesla_dynamics *d, const fesla_model *m, double dt);
void fesla_dynamics_step(const fesla_dynamics *d, double x[3][2], const double u[3]);

/* A stage that behaves exactly as a model says, gain and fractional delay included: the
 * input the axis sees at time t is ref + gain (u(t - delay) - ref), with u held per sample
 * and ref where the axis rested at init. For simulators, test benches and judges. */
#define FESLA_STAGESIM_HISTORY 256
typedef struct fesla_stagesim {
    double dt;
    int64_t n;      /* samples stepped so far: the state is at t = n dt */
    double x[3][2]; /* position (um) and velocity (um/s) per axis */
    double ref[3];
    double gain[3];
    double w[3], zeta[3];
    int whole[3]; /* delay = (whole + frac) dt */
    double frac[3];
    /* one sample: x' = Ad x + c_old v(n - whole - 1) + c_new v(n - whole), v the gained input */
    double Ad[3][2][2], c_old[3][2], c_new[3][2];
    double u[FESLA_STAGESIM_HISTORY][3]; /* commands, a ring indexed by sample */
} fesla_stagesim;
/* Starts at rest at x0 (um) with every past command equal to x0. Returns 0, or -1 if the
 * model's delay needs more history than FESLA_STAGESIM_HISTORY samples at this dt. */
int fesla_stagesim_init(fesla_stagesim *s, const fesla_model *m, double dt, const double x0[3]);
/* The command held over sample n (t in [n dt, (n+1) dt)); advances the state to n + 1. */
void fesla_stagesim_step(fesla_stagesim *s, const double u[3]);
/* Position at t = n dt + tau, tau in [0, dt], if u is the command for sample n. */
void fesla_stagesim_peek(const fesla_stagesim *s, const double u[3], double tau, double pos[3]);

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
    /* 0: a plan that misses the guarantee anywhere in the box is refused (FESLA_ERROR_
     * UNPLANNABLE); 1: it is returned with outcome "partial" and its coverage */
    int allow_partial;
    /* [1, 4]: passes this much closer together than the voxel needs (1, the default: as far
     * apart as coverage allows). Plans that miss over the box are retried denser. */
    double density;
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

/* What the plan was verified to deliver over the model's uncertainty box when it was made
 * (docs/planner.md "The box"): the worst over every stage checked. */
#define FESLA_COVERAGE_NOMINAL 0.999 /* guaranteed on the nominal stage */
#define FESLA_COVERAGE_BOX 0.995     /* guaranteed everywhere in the box */
typedef struct fesla_box_result {
    int complete;           /* 1: the guarantee holds at every stage checked; 0: partial */
    int stages;             /* stages of the box the plan was replayed on */
    double coverage;        /* worst predicted coverage (share of the surface, all parts) */
    double coverage_nominal;
    double p99_um;          /* worst p99 distance of pulses to the surface */
    int64_t keep_out_hits;  /* worst number of pulses in a keep-out */
    int worst_part;         /* the part with the worst coverage */
    char worst_stage[64];   /* where it is worst: "nominal", "f-10%,zeta-30%", ... */
} fesla_box_result;
const fesla_box_result *fesla_plan_box(const fesla_plan *plan);
/* "complete" or "partial". */
const char *fesla_plan_outcome(const fesla_plan *plan);
/* Worst predicted coverage of part i over the stages checked. */
double fesla_plan_part_coverage(const fesla_plan *plan, int part);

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
