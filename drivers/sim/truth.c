/* truth.c — the simulated stage's true physics (see truth.h).
 *
 * Each axis is two second-order modes in parallel, driven by the same input: the main mode
 * carries 1 - w of the motion, a weak, lightly damped second resonance at r times its
 * frequency carries w. The input is the command, held per servo cycle (ZOH) and delayed by
 * (whole + frac) cycles, so within a cycle it is the older command for the first frac dt and
 * the newer one for the rest: two exact matrix-exponential steps, no approximation. While a
 * wave runs the input is ref + gain (u - ref), ref where the wave started; at rest the loop
 * holds its setpoint exactly, as a closed loop with integral action does. The lateral axes
 * push each other by coupling_xy times the other's lag (its input minus its position), held
 * over the cycle: zero at rest, a few nanometres in a fast cut.
 */
#include "truth.h"

#include "fesla-driver-util.h"
#include "fesla-patterns.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

const char *const sim_truth_presets[] = {"offset", "p545", NULL};

/* The default stage: inside the p545 prior box, away from its nominal point (docs/drivers.md). */
static const struct sim_truth preset_offset = {
    .f_hz = {96.0, 98.0, 144.0},
    .zeta = {0.26, 0.25, 0.27},
    .gain = {1.0, 1.0, 1.0},       /* the prior box has gain and delay exact */
    .delay_s = {50e-6, 50e-6, 50e-6},
    .mode2_ratio = 5.5,
    .mode2_zeta = 0.04,
    .mode2_weight = 0.004,
    .coupling_xy = 0.004,
};

/* The reference model itself (DESIGN §4): one mode, one cycle of delay, no coupling. */
static const struct sim_truth preset_p545 = {
    .f_hz = {100, 100, 150},
    .zeta = {0.3, 0.3, 0.3},
    .gain = {1, 1, 1},
    .delay_s = {50e-6, 50e-6, 50e-6},
    .mode2_ratio = 5,
    .mode2_zeta = 0.05,
    .mode2_weight = 0,
    .coupling_xy = 0,
};

void sim_truth_preset(int preset, struct sim_truth *t)
{
    *t = preset == 1 ? preset_p545 : preset_offset;
}

int sim_truth_resolve(const struct sim_truth_opts *o, struct sim_truth *t, struct fesla_derr *err,
                      const char *device)
{
    sim_truth_preset(o->preset, t);
    for (int k = 0; k < 3; k++) {
        double f = o->f_hz[k] > 0 ? o->f_hz[k] : k < 2 && o->f_xy_hz > 0 ? o->f_xy_hz : 0;
        double z = o->zeta[k] > 0 ? o->zeta[k] : o->zeta_all;
        double g = o->gain[k] > 0 ? o->gain[k] : o->gain_all;
        double d = o->delay_us[k] >= 0 ? o->delay_us[k] : o->delay_all_us;
        if (f > 0)
            t->f_hz[k] = f;
        if (z > 0)
            t->zeta[k] = z;
        if (g > 0)
            t->gain[k] = g;
        if (d >= 0)
            t->delay_s[k] = d * 1e-6;
        if (t->f_hz[k] < 1)
            return fesla_fail(err, FESLA_E_INVALID, "%s: f_%c_hz: must be at least 1 Hz (got %g)",
                              device, "xyz"[k], t->f_hz[k]);
        if (t->zeta[k] < 0.01)
            return fesla_fail(err, FESLA_E_INVALID, "%s: zeta_%c: must be at least 0.01 (got %g)",
                              device, "xyz"[k], t->zeta[k]);
        if (t->gain[k] < 0.5)
            return fesla_fail(err, FESLA_E_INVALID, "%s: gain_%c: must be at least 0.5 (got %g)",
                              device, "xyz"[k], t->gain[k]);
    }
    if (o->mode2_ratio > 0)
        t->mode2_ratio = o->mode2_ratio;
    if (o->mode2_zeta > 0)
        t->mode2_zeta = o->mode2_zeta;
    if (o->mode2_weight >= 0)
        t->mode2_weight = o->mode2_weight;
    if (o->coupling_xy >= 0)
        t->coupling_xy = o->coupling_xy;
    if (t->mode2_weight > 0 && t->mode2_ratio < 1.5)
        return fesla_fail(err, FESLA_E_INVALID,
                          "%s: mode2_ratio: the second resonance must lie above 1.5 times the first (got %g)",
                          device, t->mode2_ratio);
    return FESLA_OK;
}

void sim_truth_describe(const struct sim_truth *t, char *buf, size_t n)
{
    int k = 0;
    for (int a = 0; a < 3 && k >= 0 && (size_t)k < n; a++)
        k += snprintf(buf + k, n - k, "%s%c %.4g Hz zeta %.4g gain %.4g delay %.4g us", a ? "; " : "",
                      "xyz"[a], t->f_hz[a], t->zeta[a], t->gain[a], t->delay_s[a] * 1e6);
    if (k >= 0 && (size_t)k < n)
        snprintf(buf + k, n - k, "; mode 2 at %.3g x f, zeta %.3g, weight %.3g; coupling x/y %.3g",
                 t->mode2_ratio, t->mode2_zeta, t->mode2_weight, t->coupling_xy);
}

/* Exact ZOH step of one mode over t seconds (the patterns library's discretisation). */
static void disc(double f, double zeta, double t, double A[2][2], double B[2])
{
    fesla_model m;
    memset(&m, 0, sizeof m);
    for (int k = 0; k < 3; k++)
        m.axis[k].f_hz = f, m.axis[k].zeta = zeta;
    fesla_dynamics d;
    fesla_dynamics_init(&d, &m, t);
    memcpy(A, d.Ad[0], sizeof d.Ad[0]);
    memcpy(B, d.Bd[0], sizeof d.Bd[0]);
}

static double mode_f(const struct sim_truth *t, int m, int k)
{
    return m ? t->f_hz[k] * t->mode2_ratio : t->f_hz[k];
}

static double mode_zeta(const struct sim_truth *t, int m, int k)
{
    return m ? t->mode2_zeta : t->zeta[k];
}

int sim_phys_init(struct sim_phys *p, const struct sim_truth *t, double dt, const double x0[3])
{
    memset(p, 0, sizeof *p);
    p->t = *t;
    p->dt = dt;
    for (int k = 0; k < 3; k++) {
        double cycles = t->delay_s[k] / dt;
        p->whole[k] = (int)floor(cycles + 1e-9);
        p->frac[k] = fmax(0, cycles - p->whole[k]);
        if (p->whole[k] + 2 > SIM_TRUTH_RING)
            return -1;
        for (int m = 0; m < 2; m++) {
            double f = mode_f(t, m, k), z = mode_zeta(t, m, k);
            disc(f, z, dt, p->A[m][k], p->B[m][k]);
            disc(f, z, p->frac[k] * dt, p->Aa[m][k], p->Ba[m][k]);
            disc(f, z, (1 - p->frac[k]) * dt, p->Ab[m][k], p->Bb[m][k]);
            p->x[m][k][0] = x0[k];
        }
        p->ref[k] = x0[k];
        p->vin_old[k] = p->vin_new[k] = x0[k];
    }
    for (int i = 0; i < SIM_TRUTH_RING; i++)
        memcpy(p->u[i], x0, sizeof p->u[i]);
    return 0;
}

static const double *cmd_at(const struct sim_phys *p, int64_t n)
{
    int64_t i = n % SIM_TRUTH_RING;
    return p->u[i < 0 ? i + SIM_TRUTH_RING : i];
}

void sim_phys_position(const struct sim_phys *p, double out[3])
{
    double w = p->t.mode2_weight;
    for (int k = 0; k < 3; k++)
        out[k] = (1 - w) * p->x[0][k][0] + w * p->x[1][k][0];
}

void sim_phys_velocity(const struct sim_phys *p, double out[3])
{
    double w = p->t.mode2_weight;
    for (int k = 0; k < 3; k++)
        out[k] = (1 - w) * p->x[0][k][1] + w * p->x[1][k][1];
}

void sim_phys_input(struct sim_phys *p, const double cmd[3])
{
    memcpy(p->u[p->n % SIM_TRUTH_RING], cmd, sizeof p->u[0]);
    double pos[3];
    sim_phys_position(p, pos);
    double lag[3];
    for (int k = 0; k < 3; k++) {
        lag[k] = p->vin_new[k] - pos[k]; /* the last input seen, minus where the axis is */
        double uo = cmd_at(p, p->n - p->whole[k] - 1)[k], un = cmd_at(p, p->n - p->whole[k])[k];
        if (p->gain_on) {
            uo = p->ref[k] + p->t.gain[k] * (uo - p->ref[k]);
            un = p->ref[k] + p->t.gain[k] * (un - p->ref[k]);
        }
        p->vin_old[k] = uo, p->vin_new[k] = un;
    }
    p->push[0] = p->t.coupling_xy * lag[1];
    p->push[1] = p->t.coupling_xy * lag[0];
    p->push[2] = 0;
}

static void apply(const double A[2][2], const double B[2], double x[2], double u)
{
    double x0 = x[0], x1 = x[1];
    x[0] = A[0][0] * x0 + A[0][1] * x1 + B[0] * u;
    x[1] = A[1][0] * x0 + A[1][1] * x1 + B[1] * u;
}

void sim_phys_step(struct sim_phys *p)
{
    for (int m = 0; m < 2; m++) {
        if (m == 1 && p->t.mode2_weight == 0)
            continue;
        for (int k = 0; k < 3; k++) {
            apply(p->Aa[m][k], p->Ba[m][k], p->x[m][k], p->vin_old[k] + p->push[k]);
            apply(p->Ab[m][k], p->Bb[m][k], p->x[m][k], p->vin_new[k] + p->push[k]);
        }
    }
    p->n++;
}

void sim_phys_at(const struct sim_phys *p, double tau, double out[3])
{
    double w = p->t.mode2_weight;
    for (int k = 0; k < 3; k++) {
        double fdt = p->frac[k] * p->dt, pos = 0;
        for (int m = 0; m < 2; m++) {
            if (m == 1 && w == 0)
                continue;
            double x[2] = {p->x[m][k][0], p->x[m][k][1]}, A[2][2], B[2];
            double f = mode_f(&p->t, m, k), z = mode_zeta(&p->t, m, k);
            if (tau <= fdt) {
                disc(f, z, tau, A, B);
                apply(A, B, x, p->vin_old[k] + p->push[k]);
            } else {
                apply(p->Aa[m][k], p->Ba[m][k], x, p->vin_old[k] + p->push[k]);
                disc(f, z, tau - fdt, A, B);
                apply(A, B, x, p->vin_new[k] + p->push[k]);
            }
            pos += (m ? w : 1 - w) * x[0];
        }
        out[k] = pos;
    }
}

void sim_phys_gain(struct sim_phys *p, const double ref[3], int on)
{
    memcpy(p->ref, ref, sizeof p->ref);
    p->gain_on = on;
}

void sim_phys_shift(struct sim_phys *p, int k, double d)
{
    for (int m = 0; m < 2; m++)
        p->x[m][k][0] += d;
}
