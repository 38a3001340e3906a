/* excite.c — excitation waves for identifying a stage axis (fesla-identify.h).
 *
 * Three kinds, each starting and ending at rest so the wave can run from wherever the stage
 * holds: a multisine (lines on the record's own frequency grid, so it is periodic over its
 * duration, with Schroeder's phases for a low crest factor), a logarithmic chirp, and a
 * staircase of random levels joined by cosine steps half a millisecond long. The commanded
 * amplitude falls as 1/f above 150 Hz, where the stage's response falls as 1/f^2 anyway, so
 * the high lines that carry the delay do not spend the jerk budget. Whatever the shape, the
 * wave is scaled so that the prior model's predicted motion uses at most `share` of the
 * stage's speed, acceleration and jerk: the true stage may be livelier than its prior.
 */
#include "fesla-identify.h"
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const kind_names[] = {"multisine", "chirp", "steps", NULL};

const char *fesla_excitation_name(fesla_excitation k)
{
    return k >= 0 && k <= FESLA_EXCITE_STEPS ? kind_names[k] : "?";
}

int fesla_excitation_parse(const char *name)
{
    for (int i = 0; name && kind_names[i]; i++)
        if (!strcmp(name, kind_names[i]))
            return i;
    return -1;
}

void fesla_excite_options_default(fesla_excite_options *o)
{
    memset(o, 0, sizeof *o);
    o->kind = FESLA_EXCITE_CHIRP; /* measured best: docs/identify.md */
    o->rate_hz = 20000;
    o->duration_s = 0.8;
    o->rest_s = 0.05;
    o->f_lo_hz = 5;
    o->f_hi_hz = 1500;
    o->amplitude_um = 1.5;
    o->v_max_um_s = 5000;
    o->a_max_um_s2 = 2e6;
    o->j_max_um_s3 = 2e9;
    o->share = 0.4;
    o->seed = 1;
}

size_t fesla_excite_length(const fesla_excite_options *o)
{
    return (size_t)llround((o->duration_s + o->rest_s) * o->rate_hz);
}

static uint64_t rnd(uint64_t *s)
{
    uint64_t z = (*s += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
}

static double uniform(uint64_t *s) { return (rnd(s) >> 11) * (1.0 / 9007199254740992.0); }

/* Commanded amplitude against frequency: flat to 150 Hz, then 1/f. */
static double shape(double f) { return f <= 150 ? 1 : 150 / f; }

/* Raised-cosine fade over the first and last `ramp` seconds of [0, T]. */
static double fade(double t, double T, double ramp)
{
    if (t < ramp)
        return 0.5 - 0.5 * cos(M_PI * t / ramp);
    if (t > T - ramp)
        return 0.5 - 0.5 * cos(M_PI * (T - t) / ramp);
    return 1;
}

static void multisine(const fesla_excite_options *o, double *u, size_t m, double shift_s)
{
    double T = m / o->rate_hz, df = 1 / T;
    /* lines on the grid k df, about 25 per decade (every grid line at the low end) */
    int K = 0, cap = 400;
    double fk[400], ak[400];
    for (double k = ceil(o->f_lo_hz / df); k * df <= o->f_hi_hz && K < cap;) {
        fk[K] = k * df;
        ak[K] = shape(fk[K]);
        K++;
        double next = ceil(k * pow(10, 1.0 / 25));
        k = next > k ? next : k + 1;
    }
    /* Schroeder's phases for a given power spectrum: phi_k = -2 pi sum_{l<k} (k - l) p_l */
    double P = 0, phi[400];
    for (int k = 0; k < K; k++)
        P += ak[k] * ak[k];
    for (int k = 0; k < K; k++) {
        double s = 0;
        for (int l = 0; l < k; l++)
            s += (k - l) * ak[l] * ak[l] / P;
        phi[k] = -2 * M_PI * s + 2 * M_PI * fk[k] * shift_s;
    }
    for (size_t i = 0; i < m; i++) {
        double t = i / o->rate_hz, v = 0;
        for (int k = 0; k < K; k++)
            v += ak[k] * cos(2 * M_PI * fk[k] * t + phi[k]);
        u[i] = v * fade(t, T, fmin(0.02, T / 4));
    }
}

/* Up the band for odd seeds, down for even ones, from a phase the seed chooses. */
static void chirp(const fesla_excite_options *o, double *u, size_t m, uint64_t *seed)
{
    double T = m / o->rate_hz, k = o->f_hi_hz / o->f_lo_hz, L = log(k);
    double ph0 = 2 * M_PI * uniform(seed);
    int down = o->seed % 2 == 0;
    for (size_t i = 0; i < m; i++) {
        double t = i / o->rate_hz, tt = down ? T - t : t, f = o->f_lo_hz * pow(k, tt / T);
        double ph = 2 * M_PI * o->f_lo_hz * T / L * (pow(k, tt / T) - 1);
        u[i] = shape(f) * sin(ph + ph0) * fade(t, T, fmin(0.02, T / 4));
    }
}

static void steps(const fesla_excite_options *o, double *u, size_t m, uint64_t *seed)
{
    double rise = 0.5e-3, level = 0, from = 0, t_step = 0;
    double t_next = 0.01 + 0.04 * uniform(seed);
    for (size_t i = 0; i < m; i++) {
        double t = i / o->rate_hz;
        if (t >= t_next && t < m / o->rate_hz - 0.02) {
            from = level;
            level = 2 * uniform(seed) - 1;
            t_step = t;
            t_next = t + 0.015 + 0.045 * uniform(seed);
        }
        double s = t - t_step;
        u[i] = s < rise ? from + (level - from) * (0.5 - 0.5 * cos(M_PI * s / rise)) : level;
        if (t >= m / o->rate_hz - 0.02) /* back to the start for the end */
            u[i] = level * fmax(0, 1 - (t - (m / o->rate_hz - 0.02)) / rise);
    }
}

/* The largest |v|, |a| and |j| of the prior's predicted motion, as shares of the limits. */
static double limit_use(const fesla_excite_options *o, const fesla_axis_dyn *prior,
                        const double *u, size_t n, double *y)
{
    fesla_axis_simulate(prior, o->rate_hz, 0, u, n, y);
    double r = o->rate_hz, worst = 0;
    for (size_t i = 3; i < n; i++) {
        double v = (y[i] - y[i - 1]) * r;
        double a = (y[i] - 2 * y[i - 1] + y[i - 2]) * r * r;
        double j = (y[i] - 3 * y[i - 1] + 3 * y[i - 2] - y[i - 3]) * r * r * r;
        worst = fmax(worst, fmax(fabs(v) / o->v_max_um_s,
                                 fmax(fabs(a) / o->a_max_um_s2, fabs(j) / o->j_max_um_s3)));
    }
    return worst;
}

int fesla_excite_make(const fesla_excite_options *o, const fesla_axis_dyn *prior, double *u,
                      fesla_error *err)
{
    char v[48];
    if (!(o->rate_hz >= 100 && o->rate_hz <= 1e6)) {
        snprintf(v, sizeof v, "%g", o->rate_hz);
        fesla__error(err, "rate_hz", v, "must be in [100, 1e6]");
        return -1;
    }
    if (!(o->duration_s >= 0.05 && o->duration_s <= 10) || !(o->rest_s >= 0 && o->rest_s <= 2)) {
        snprintf(v, sizeof v, "%g", o->duration_s);
        fesla__error(err, "duration_s", v, "must be in [0.05, 10] s (rest_s in [0, 2])");
        return -1;
    }
    if (!(o->f_lo_hz > 0 && o->f_hi_hz > o->f_lo_hz && o->f_hi_hz < o->rate_hz / 4)) {
        snprintf(v, sizeof v, "[%g, %g]", o->f_lo_hz, o->f_hi_hz);
        fesla__error(err, "band_hz", v, "must be 0 < low < high < a quarter of the rate");
        return -1;
    }
    if (!(o->amplitude_um > 0 && o->amplitude_um <= 50) || !(o->share > 0 && o->share <= 1)) {
        snprintf(v, sizeof v, "%g", o->amplitude_um);
        fesla__error(err, "amplitude_um", v, "must be in (0, 50] um (share in (0, 1])");
        return -1;
    }
    size_t m = (size_t)llround(o->duration_s * o->rate_hz), n = fesla_excite_length(o);
    double *y = malloc(n * sizeof *y);
    if (!y) {
        fesla__error(err, "excitation", "", "out of memory");
        return -1;
    }
    uint64_t seed = o->seed * 0x2545f4914f6cdd1dull + 7;
    memset(u, 0, n * sizeof *u);
    if (o->kind == FESLA_EXCITE_CHIRP)
        chirp(o, u, m, &seed);
    else if (o->kind == FESLA_EXCITE_STEPS)
        steps(o, u, m, &seed);
    else {
        /* another seed: the same lines, the periodic signal shifted in time (a phase per
         * line), so fit and validation waves differ sample by sample */
        multisine(o, u, m, o->seed > 1 ? uniform(&seed) * m / o->rate_hz : 0);
    }
    double peak = 0;
    for (size_t i = 0; i < m; i++)
        peak = fmax(peak, fabs(u[i]));
    double scale = peak > 0 ? o->amplitude_um / peak : 0;
    for (size_t i = 0; i < n; i++)
        u[i] *= scale;
    double use = limit_use(o, prior, u, n, y);
    if (use > o->share)
        for (size_t i = 0; i < n; i++)
            u[i] *= o->share / use;
    free(y);
    return 0;
}

void fesla_identify_options_default(fesla_identify_options *o)
{
    fesla_excite_options_default(&o->excite);
    o->validation = o->excite;
    o->validation.duration_s = 0.4;
    o->validation.seed = 2;
    o->second_mode = 1;
}

size_t fesla_identify_wave_length(const fesla_identify_options *o)
{
    return fesla_excite_length(&o->excite) + fesla_excite_length(&o->validation);
}

/* The prior's axis k as the excitation scales for it. */
static fesla_axis_dyn prior_axis(const fesla_model *m, int k)
{
    const fesla_axis_model *a = &m->axis[k];
    return (fesla_axis_dyn){a->f_hz, a->zeta, a->gain, a->delay_s, 0, 0, 0};
}

int fesla_identify_wave(const fesla_identify_options *o, const fesla_model *prior, int k,
                        const double centre[3], double (*pos)[3], fesla_error *err)
{
    size_t nf = fesla_excite_length(&o->excite), n = fesla_identify_wave_length(o);
    double *u = malloc(n * sizeof *u);
    if (!u) {
        fesla__error(err, "identify", "", "out of memory");
        return -1;
    }
    fesla_axis_dyn d = prior_axis(prior, k);
    if (fesla_excite_make(&o->excite, &d, u, err) || fesla_excite_make(&o->validation, &d, u + nf, err)) {
        free(u);
        return -1;
    }
    for (size_t i = 0; i < n; i++) {
        v3_copy(pos[i], centre);
        pos[i][k] += u[i];
    }
    free(u);
    return 0;
}
