/* fesla-identify.h — knowing the stage: excitation waves, fitting its dynamics from its own
 * trace, and checking a model against any recorded motion.
 *
 * The planner plans for a model and its uncertainty box; the narrower the box, the faster the
 * plan. This library measures the box from the stage itself: it designs per-axis excitation
 * waves that stay within the stage's limits (a multisine, a chirp or a staircase of smooth
 * steps), fits each axis' closed loop (frequency, damping, gain and a delay of any fraction of
 * a servo cycle, optionally a second resonance) to the data recorder's trace by output-error
 * least squares, and gives each parameter a confidence interval that holds for coloured
 * residuals. The same fit, started at the model in use and run on a cut's own trace, tells how
 * far the stage has drifted from that model (docs/identify.md).
 *
 * Pure like the rest of patterns/: no I/O, no globals, no threads. Units: Hz, seconds, um.
 */
#ifndef FESLA_IDENTIFY_H
#define FESLA_IDENTIFY_H

#include "fesla-patterns.h"

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* One axis as the fit sees it: G(s) = gain w^2/(s^2 + 2 zeta w s + w^2) e^{-s delay} on a
 * command held per servo cycle, optionally in parallel with a second resonance carrying
 * mode2_weight of the motion (0: one mode). The gain acts about `ref`, where the axis rested
 * before the record: the input it sees is ref + gain (u(t - delay) - ref). */
typedef struct fesla_axis_dyn {
    double f_hz, zeta, gain, delay_s;
    double mode2_ratio, mode2_zeta, mode2_weight;
} fesla_axis_dyn;

/* y[i]: position at t = i / rate_hz of an axis at rest at ref before the record, commanded
 * cmd[i] over [i, i + 1) / rate_hz (a data recorder's actual position against its command). */
void fesla_axis_simulate(const fesla_axis_dyn *d, double rate_hz, double ref, const double *cmd,
                         size_t n, double *y);

/* ---- excitation ------------------------------------------------------------------------- */

typedef enum fesla_excitation {
    FESLA_EXCITE_MULTISINE = 0, /* Schroeder-phased lines, f_lo..f_hi */
    FESLA_EXCITE_CHIRP,         /* logarithmic sweep f_lo..f_hi */
    FESLA_EXCITE_STEPS,         /* a random staircase of smooth steps */
} fesla_excitation;

const char *fesla_excitation_name(fesla_excitation k);
/* -1 if the name is not one of multisine, chirp, steps. */
int fesla_excitation_parse(const char *name);

typedef struct fesla_excite_options {
    fesla_excitation kind;
    double rate_hz;        /* servo rate, default 20000 */
    double duration_s;     /* the signal itself, default 0.8 */
    double rest_s;         /* at rest afterwards, so the fit sees the settling; default 0.05 */
    double f_lo_hz, f_hi_hz; /* band, default 5..1500 Hz: a second resonance lies within it */
    double amplitude_um;   /* largest commanded deviation, default 1.5 */
    /* The predicted motion (on `prior`) keeps within `share` of these; defaults p545's and 0.4. */
    double v_max_um_s, a_max_um_s2, j_max_um_s3, share;
    uint64_t seed;         /* different seeds give independent signals (fit vs validation) */
} fesla_excite_options;

void fesla_excite_options_default(fesla_excite_options *o);
size_t fesla_excite_length(const fesla_excite_options *o);
/* One axis' signal about 0 (add the axis' centre), fesla_excite_length(o) samples, starting
 * and ending at rest; scaled down where the prior's predicted motion would need it. Returns
 * 0, or -1 with err naming the bad option. */
int fesla_excite_make(const fesla_excite_options *o, const fesla_axis_dyn *prior, double *u,
                      fesla_error *err);

/* ---- the fit ---------------------------------------------------------------------------- */

typedef struct fesla_fit_options {
    double rate_hz;        /* default 20000 */
    fesla_axis_dyn guess;  /* where the search starts (the prior model, or the model in use) */
    int second_mode;       /* fit a second resonance too */
    int search;            /* first try a grid of frequencies and dampings about the guess */
    int max_iter;          /* default 60 */
} fesla_fit_options;

void fesla_fit_options_default(fesla_fit_options *o);

typedef struct fesla_axis_fit {
    fesla_axis_dyn d;      /* the estimate */
    /* standard deviations: a sandwich estimate over blocks of the record, so that residuals
     * that are not white (unmodelled dynamics) widen them as they should */
    double sd_f_hz, sd_zeta, sd_gain, sd_delay_s;
    double sd_mode2_ratio, sd_mode2_zeta, sd_mode2_weight;
    double rms_um, max_um; /* residual of the fit */
    double motion_um;      /* rms of the commanded deviation: how much the record excites */
    int iterations;
} fesla_axis_fit;

/* Fit one axis: cmd and act as the data recorder gives them (n samples at o->rate_hz, the
 * axis at rest at cmd[0] before). Returns 0, or -1 with err filled in (too short, not
 * moving, not finite). */
int fesla_fit_axis(const double *cmd, const double *act, size_t n, const fesla_fit_options *o,
                   fesla_axis_fit *out, fesla_error *err);

/* How well d predicts a record: rms and largest |act - predicted| over samples [from, n),
 * the prediction made from the record's start (so a validation signal that follows the fit's
 * in the same wave is predicted from rest, not from where the fit's signal left it), um. */
void fesla_fit_residual(const fesla_axis_dyn *d, double rate_hz, const double *cmd,
                        const double *act, size_t n, size_t from, double *rms_um, double *max_um);

/* ---- one identification: a wave per axis ------------------------------------------------ */

/* Per axis, one wave: the excitation, then (after its rest) a different validation signal;
 * the other axes hold still. The fit sees the first part, the validation the second. */
typedef struct fesla_identify_options {
    fesla_excite_options excite;      /* default: chirp, 0.8 s + 50 ms rest */
    fesla_excite_options validation;  /* default: the same kind, another seed, 0.4 s + 50 ms */
    int second_mode;                  /* default 1: docs/identify.md says why */
} fesla_identify_options;

void fesla_identify_options_default(fesla_identify_options *o);
size_t fesla_identify_wave_length(const fesla_identify_options *o);
/* The wave for axis k of a stage resting at centre (stage frame, um), scaled for the prior's
 * axis k: fesla_identify_wave_length(o) samples into pos. 0, or -1 with err. */
int fesla_identify_wave(const fesla_identify_options *o, const fesla_model *prior, int k,
                        const double centre[3], double (*pos)[3], fesla_error *err);
/* Fit axis k from that wave's record (the recorder's command and position, n samples) and
 * the validation rms of the fitted model on the wave's second part. 0, or -1 with err. */
int fesla_identify_fit(const fesla_identify_options *o, const fesla_model *prior, int k,
                       const double (*cmd)[3], const double (*act)[3], size_t n,
                       fesla_axis_fit *fit, double *validation_rms_um, fesla_error *err);

/* ---- from fits to a model ---------------------------------------------------------------- */

/* How the identified box is made from a fit: estimate +- (k_sd standard deviations + margin),
 * the margin covering what the fit cannot see (docs/identify.md says what was measured). */
typedef struct fesla_identify_margin {
    double k_sd;         /* default 3 */
    double f_rel;        /* default 0.02: +-2 % of f */
    double zeta_rel;     /* default 0.10 */
    double gain_rel;     /* default 0.005 */
    double delay_s;      /* default 10e-6 */
} fesla_identify_margin;

void fesla_identify_margin_default(fesla_identify_margin *m);

/* What the planner's single-mode model should be for a fitted axis: the planner plans with
 * one mode, so its nominal values are the single mode that best reproduces the fitted
 * stage (second resonance included) on motions like a plan's, 5-250 Hz. Without a second
 * mode it is the fit itself. (With one, the delay comes out a few microseconds shorter:
 * docs/identify.md.) */
void fesla_identify_effective(const fesla_axis_fit *fit, double rate_hz, fesla_axis_dyn *eff);

/* The identified model: the prior's limits and ranges; for each axis in `axes` (bit k: axis
 * k) the effective single mode as its nominal values and a box that holds both it and the
 * fit's main mode, widened by k_sd sd and the margin; the confidence interval (+- k_sd sd of
 * the fit) in identified.ci; other axes keep the prior's values and box. The caller fills
 * identified's date, stage, method, validation and duration. */
int fesla_identify_model(const fesla_model *prior, const fesla_axis_fit fit[3], unsigned axes,
                         const fesla_identify_margin *mg, double rate_hz, fesla_model *out,
                         fesla_error *err);

/* 0 if every identified parameter lies in the prior's box widened by the margin; else 1 and
 * msg says which axis and parameter lies where, in words an operator can act on. */
int fesla_identify_outside_prior(const fesla_model *prior, const fesla_axis_fit fit[3],
                                 unsigned axes, const fesla_identify_margin *mg, char *msg,
                                 size_t n);

/* ---- checking a model against a recorded motion ----------------------------------------- */

/* What a recorded motion (a cut's trace) says about the model it was planned for. */
typedef struct fesla_trace_check {
    double rms_um[3], max_um[3]; /* recorded minus the model's prediction, per axis */
    double motion_um[3];         /* rms commanded deviation: 0 means the axis did not move */
    /* the deviation from the model's nominal values that the trace implies, per axis:
     * f and zeta and gain relative (0.01 = +1 %), delay in seconds; and its sd */
    double dev[3][4], sd[3][4];
    int measured[3][4];          /* the motion determined it well enough to judge */
    int outside;                 /* some measured parameter lies outside the box (beyond 3 sd) */
    char message[256];           /* the first such, in words: "x: f -4.1 % (box -2..+2 %)" */
} fesla_trace_check;

/* cmd and act: the stage-frame command and recorded position per sample (the stage at rest
 * at cmd[0] before), n samples at rate_hz. A box range narrower than the margin `floor`
 * (NULL: the default margin) is judged as that wide: a prior that calls a parameter exact
 * (p545's gain and delay) does not make every real stage a drifted one. Returns 0, or -1
 * with err (bad trace). */
int fesla_trace_check_model(const fesla_model *m, const double (*cmd)[3], const double (*act)[3],
                            size_t n, double rate_hz, const fesla_identify_margin *floor,
                            fesla_trace_check *out, fesla_error *err);

#ifdef __cplusplus
}
#endif
#endif
