/* truth.h — what a simulated stage really does: the physics behind its wave and its trace.
 *
 * A real stage is never its model. This one has, per axis, its own closed-loop frequency,
 * damping, static gain (about where a wave starts) and a pure delay that is any fraction of a
 * servo cycle, plus what the planner's model leaves out: a weak second resonance and a
 * cross-coupling of the lateral axes. The daemon never reads these numbers; it has to find
 * them from waves and traces (stage.identify), exactly as on real hardware. The sim module
 * (world.c) and the GCS emulator (tests/emulators/gcs-emu.c) both run it, from the same option
 * table, so a test can give either one any true stage.
 *
 * No threads of its own: the owner steps it (the sim's physics thread, the emulator's loop).
 */
#ifndef FESLA_SIM_TRUTH_H
#define FESLA_SIM_TRUTH_H

#include "fesla-driver.h"

#include <stddef.h>
#include <stdint.h>

#define SIM_TRUTH_RING 64 /* commands kept for the delay: up to 60 servo cycles */

/* Options as a driver's option table fills them; 0 (or -1 where 0 is a value) means "from
 * the preset". Per-axis keys win over the all-axes shorthands, which win over the preset. */
struct sim_truth_opts {
    int preset;                        /* 0 offset (the default stage), 1 p545 (the model) */
    double f_hz[3], zeta[3], gain[3], delay_us[3];
    double f_xy_hz, zeta_all, gain_all, delay_all_us;
    double mode2_ratio, mode2_zeta, mode2_weight, coupling_xy;
};

/* The option table entries, for a driver whose options struct `type` has a struct
 * sim_truth_opts member `m`. */
#define SIM_TRUTH_OPTIONS(type, m)                                                                 \
    {"preset", FESLA_OPT_ENUM, offsetof(type, m.preset), "offset", 0, 0, sim_truth_presets,       \
     "the true stage the other keys start from: offset (docs/drivers.md) or p545 (the model)"},   \
    {"f_x_hz", FESLA_OPT_DOUBLE, offsetof(type, m.f_hz[0]), "0", 0, 10000, NULL,                  \
     "closed-loop frequency of x (0: f_xy_hz, else the preset)"},                                 \
    {"f_y_hz", FESLA_OPT_DOUBLE, offsetof(type, m.f_hz[1]), "0", 0, 10000, NULL,                  \
     "closed-loop frequency of y (0: f_xy_hz, else the preset)"},                                 \
    {"f_z_hz", FESLA_OPT_DOUBLE, offsetof(type, m.f_hz[2]), "0", 0, 10000, NULL,                  \
     "closed-loop frequency of z (0: the preset)"},                                               \
    {"f_xy_hz", FESLA_OPT_DOUBLE, offsetof(type, m.f_xy_hz), "0", 0, 10000, NULL,                 \
     "closed-loop frequency of x and y"},                                                         \
    {"zeta_x", FESLA_OPT_DOUBLE, offsetof(type, m.zeta[0]), "0", 0, 5, NULL, "damping of x"},     \
    {"zeta_y", FESLA_OPT_DOUBLE, offsetof(type, m.zeta[1]), "0", 0, 5, NULL, "damping of y"},     \
    {"zeta_z", FESLA_OPT_DOUBLE, offsetof(type, m.zeta[2]), "0", 0, 5, NULL, "damping of z"},     \
    {"zeta", FESLA_OPT_DOUBLE, offsetof(type, m.zeta_all), "0", 0, 5, NULL,                       \
     "damping ratio of every axis (0: per axis, else the preset)"},                               \
    {"gain_x", FESLA_OPT_DOUBLE, offsetof(type, m.gain[0]), "0", 0, 2, NULL,                      \
     "static gain of x about where a wave starts"},                                               \
    {"gain_y", FESLA_OPT_DOUBLE, offsetof(type, m.gain[1]), "0", 0, 2, NULL, "gain of y"},        \
    {"gain_z", FESLA_OPT_DOUBLE, offsetof(type, m.gain[2]), "0", 0, 2, NULL, "gain of z"},        \
    {"gain", FESLA_OPT_DOUBLE, offsetof(type, m.gain_all), "0", 0, 2, NULL, "gain of every axis"}, \
    {"delay_x_us", FESLA_OPT_DOUBLE, offsetof(type, m.delay_us[0]), "-1", -1, 2900, NULL,         \
     "pure delay from command to motion of x, any fraction of a cycle (-1: the preset)"},         \
    {"delay_y_us", FESLA_OPT_DOUBLE, offsetof(type, m.delay_us[1]), "-1", -1, 2900, NULL,         \
     "delay of y"},                                                                               \
    {"delay_z_us", FESLA_OPT_DOUBLE, offsetof(type, m.delay_us[2]), "-1", -1, 2900, NULL,         \
     "delay of z"},                                                                               \
    {"delay_us", FESLA_OPT_DOUBLE, offsetof(type, m.delay_all_us), "-1", -1, 2900, NULL,          \
     "delay of every axis"},                                                                      \
    {"mode2_ratio", FESLA_OPT_DOUBLE, offsetof(type, m.mode2_ratio), "0", 0, 50, NULL,            \
     "second resonance: its frequency over the axis' first (0: the preset)"},                     \
    {"mode2_zeta", FESLA_OPT_DOUBLE, offsetof(type, m.mode2_zeta), "0", 0, 5, NULL,               \
     "second resonance: damping (0: the preset)"},                                                \
    {"mode2_weight", FESLA_OPT_DOUBLE, offsetof(type, m.mode2_weight), "-1", -1, 0.5, NULL,       \
     "second resonance: share of the motion it carries (-1: the preset, 0: none)"},               \
    {"coupling_xy", FESLA_OPT_DOUBLE, offsetof(type, m.coupling_xy), "-1", -1, 0.5, NULL,         \
     "share of x's lag that pushes y and of y's that pushes x (-1: the preset, 0: none)"}

extern const char *const sim_truth_presets[];

/* A resolved true stage. */
struct sim_truth {
    double f_hz[3], zeta[3], gain[3], delay_s[3];
    double mode2_ratio, mode2_zeta, mode2_weight, coupling_xy;
};

/* A preset (0 offset, 1 p545) as it stands. */
void sim_truth_preset(int preset, struct sim_truth *t);
/* Presets and shorthands applied; -1 and a message naming the key if something is off. */
int sim_truth_resolve(const struct sim_truth_opts *o, struct sim_truth *t, struct fesla_derr *err,
                      const char *device);
/* The truth as one line, for logs and docs: "x 96 Hz zeta 0.26 gain 1.004 delay 57 us; ...". */
void sim_truth_describe(const struct sim_truth *t, char *buf, size_t n);

/* The stage's state, advanced one servo cycle at a time. */
struct sim_phys {
    struct sim_truth t;
    double dt;
    int whole[3];                     /* delay = (whole + frac) dt */
    double frac[3];
    double A[2][3][2][2], B[2][3][2]; /* per mode and axis: one whole cycle */
    double Aa[2][3][2][2], Ba[2][3][2]; /* the first frac dt of a cycle (the older input) */
    double Ab[2][3][2][2], Bb[2][3][2]; /* the rest of it (the newer input) */
    double x[2][3][2];                /* per mode and axis: position, velocity */
    double u[SIM_TRUTH_RING][3];      /* commands by cycle */
    int64_t n;                        /* cycles stepped: the state is at t = n dt */
    double ref[3];                    /* gain applies about this, while gain_on */
    int gain_on;
    /* this cycle's inputs, set by sim_phys_input */
    double vin_old[3], vin_new[3], push[3];
};

/* At rest at x0, every past command x0. -1 if the delay needs more history than kept. */
int sim_phys_init(struct sim_phys *p, const struct sim_truth *t, double dt, const double x0[3]);
/* The command held over cycle n (call before sim_phys_at and sim_phys_step). */
void sim_phys_input(struct sim_phys *p, const double cmd[3]);
/* Position at t = n dt + tau (0 <= tau <= dt) with this cycle's input. */
void sim_phys_at(const struct sim_phys *p, double tau, double out[3]);
/* Advance to cycle n + 1. */
void sim_phys_step(struct sim_phys *p);
/* Position and velocity now. */
void sim_phys_position(const struct sim_phys *p, double out[3]);
void sim_phys_velocity(const struct sim_phys *p, double out[3]);
/* Gain about ref from now on (a wave starts), or none (the loop holds its setpoint). */
void sim_phys_gain(struct sim_phys *p, const double ref[3], int on);
/* Move axis k's position by d without exciting it (a push taken away, a fault cleared). */
void sim_phys_shift(struct sim_phys *p, int k, double d);

#endif
