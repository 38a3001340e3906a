/* shaper.c — input shapers: the reference is convolved with a few impulses whose responses
 * cancel at the stage's resonance, so a family of stages that are off by +-10 % in frequency
 * still does not ring after a turn or a speed change.
 *
 * Formulas as in Singhose's papers and Klipper's shaper_defs.py (ZV, MZV, ZVD, EI with a 5 %
 * vibration tolerance). Each axis gets its own shaper (z resonates at another frequency), then
 * every axis is padded with a pure delay to the same mean delay: a straight line shaped on
 * all axes then stays exactly on its line, only later.
 */
#include "internal.h"

#include <string.h>

static void design_one(struct shaper *s, fesla_shaper kind, double f, double z)
{
    double df = sqrt(1 - z * z), K = exp(-z * M_PI / df), td = 1 / (f * df);
    memset(s, 0, sizeof *s);
    switch (kind) {
    case FESLA_SHAPER_ZV:
        *s = (struct shaper){2, {0, 0.5 * td}, {1, K}};
        break;
    case FESLA_SHAPER_MZV: {
        double Km = exp(-0.75 * z * M_PI / df), a1 = 1 - 1 / sqrt(2.0);
        *s = (struct shaper){3, {0, 0.375 * td, 0.75 * td}, {a1, (sqrt(2.0) - 1) * Km, a1 * Km * Km}};
        break;
    }
    case FESLA_SHAPER_ZVD:
        *s = (struct shaper){3, {0, 0.5 * td, td}, {1, 2 * K, K * K}};
        break;
    case FESLA_SHAPER_EI: {
        double v = 0.05;
        *s = (struct shaper){3, {0, 0.5 * td, td}, {0.25 * (1 + v), 0.5 * (1 - v) * K, 0.25 * (1 + v) * K * K}};
        break;
    }
    default:
        *s = (struct shaper){1, {0}, {1}};
        break;
    }
    double sum = 0;
    for (int i = 0; i < s->n; i++)
        sum += s->A[i];
    for (int i = 0; i < s->n; i++)
        s->A[i] /= sum;
}

void shaping_design(struct shaping *sh, fesla_shaper kind, const fesla_model *m)
{
    memset(sh, 0, sizeof *sh);
    sh->kind = kind;
    /* each axis' shaper is designed for the middle of its box */
    double mean[3], D = 0;
    for (int k = 0; k < 3; k++) {
        const fesla_axis_box *b = &m->box[k];
        design_one(&sh->ax[k], kind, (b->f_hz[0] + b->f_hz[1]) / 2,
                   fmin((b->zeta[0] + b->zeta[1]) / 2, 0.9));
        mean[k] = 0;
        for (int i = 0; i < sh->ax[k].n; i++)
            mean[k] += sh->ax[k].A[i] * sh->ax[k].t[i];
        D = fmax(D, mean[k]);
    }
    sh->dbar = D;
    sh->tmin = INFINITY;
    sh->tmax = -INFINITY;
    for (int k = 0; k < 3; k++)
        for (int i = 0; i < sh->ax[k].n; i++) {
            sh->ax[k].t[i] += D - mean[k];
            sh->tmin = fmin(sh->tmin, sh->ax[k].t[i]);
            sh->tmax = fmax(sh->tmax, sh->ax[k].t[i]);
        }
}

double complex shaping_response(const struct shaping *s, int axis, double w)
{
    double complex r = 0;
    for (int i = 0; i < s->ax[axis].n; i++)
        r += s->ax[axis].A[i] * cexp(-I * w * s->ax[axis].t[i]);
    return r;
}

const char *shaper_name(fesla_shaper k)
{
    switch (k) {
    case FESLA_SHAPER_NONE: return "none";
    case FESLA_SHAPER_ZV: return "zv";
    case FESLA_SHAPER_MZV: return "mzv";
    case FESLA_SHAPER_ZVD: return "zvd";
    case FESLA_SHAPER_EI: return "ei";
    default: return "auto";
    }
}
