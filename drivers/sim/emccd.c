/* emccd.c — EM-CCD noise, exact in distribution and cheap per pixel.
 *
 * The model (documented in docs/drivers.md, checked by tests/drivers/test-sim-camera.c):
 *   electrons  n ~ Poisson(QE * photons + CIC)        shot noise and clock-induced charge
 *   EM output  m ~ Gamma(shape n, scale g) if g > 1   multiplication register, excess noise
 *              m = n                        if g = 1   factor^2 = 2 at high gain
 *   ADU = round(bias + (m + N(0, read_e)) / e_per_adu), clipped to 0..65535
 * so mean = bias + g lambda / e_per_adu and variance = (2 g^2 lambda + read_e^2) / e_per_adu^2
 * (g^2 lambda without EM gain), plus 1/12 from rounding.
 *
 * Sampling that per pixel costs tens of nanoseconds; a 512x512 frame must cost under a
 * millisecond. So the distribution of ADU is tabulated once per configuration: for intensities
 * lambda on a grid uniform in sqrt(lambda) (where the noise scale is uniform), 256 quantiles
 * each, as means of stratified exact Monte-Carlo samples. A pixel then costs a square root and
 * two table reads: its quantile is interpolated between the two neighbouring intensities at
 * the same random rank, which keeps the mean exact and the variance within about 1 % (below
 * one electron, where the distribution is mostly zeros, the two neighbours are mixed instead).
 * Ranks come from xorshift64*, level lookups are done a block at a time so they vectorise.
 */
#include "emccd.h"

#include "world.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define STEP 0.25 /* in sqrt(electrons) */
#define MC 4096    /* samples per level; 16x more below 4 electrons, where the tail is heavy */

static double urand(uint64_t *s) { return ((sim_rand(s) >> 11) + 0.5) * (1.0 / 9007199254740992.0); }

static uint64_t poisson(double lam, uint64_t *s)
{
    if (lam <= 0)
        return 0;
    if (lam < 40) { /* multiplication method */
        double L = exp(-lam), p = 1;
        uint64_t k = 0;
        do {
            k++;
            p *= urand(s);
        } while (p > L);
        return k - 1;
    }
    double x = floor(lam + sqrt(lam) * sim_gauss(s) + 0.5);
    return x < 0 ? 0 : (uint64_t)x;
}

/* Gamma(shape a >= 1, scale 1): Marsaglia and Tsang. */
static double gamma1(double a, uint64_t *s)
{
    double d = a - 1.0 / 3, c = 1 / sqrt(9 * d);
    for (;;) {
        double x, v;
        do {
            x = sim_gauss(s);
            v = 1 + c * x;
        } while (v <= 0);
        v = v * v * v;
        double u = urand(s);
        if (u < 1 - 0.0331 * x * x * x * x || log(u) < 0.5 * x * x + d * (1 - v + log(v)))
            return d * v;
    }
}

static double em_output(uint64_t n, double g, uint64_t *s)
{
    if (g <= 1)
        return (double)n;
    if (n == 0)
        return 0;
    return g * gamma1((double)n, s);
}

static int cmpd(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double level_lambda(int l) { return (l * STEP) * (l * STEP); }

int emccd_build(struct emccd *e, const struct emccd_params *p, double lambda_max)
{
    int levels = (int)ceil(sqrt(fmax(lambda_max, 1)) / STEP) + 2;
    float *t = malloc((size_t)levels * EMCCD_Q * sizeof *t);
    double *mc = malloc(16 * MC * sizeof *mc);
    if (!t || !mc) {
        free(t), free(mc);
        return -1;
    }
    uint64_t s = p->seed ^ 0xc0ffee;
    for (int l = 0; l < levels; l++) {
        double lam = level_lambda(l);
        int nmc = lam < 4 ? 16 * MC : MC, per = nmc / EMCCD_Q;
        for (int i = 0; i < nmc; i++) {
            double m = em_output(poisson(lam, &s), p->em_gain, &s);
            mc[i] = p->bias_adu + (m + p->read_noise_e * sim_gauss(&s)) / p->e_per_adu;
        }
        qsort(mc, nmc, sizeof *mc, cmpd);
        for (int q = 0; q < EMCCD_Q; q++) {
            double sum = 0;
            for (int i = 0; i < per; i++)
                sum += mc[q * per + i];
            t[(size_t)l * EMCCD_Q + q] = (float)(sum / per);
        }
    }
    free(mc);
    float *lo = malloc(levels * sizeof *lo), *inv = malloc(levels * sizeof *inv);
    if (!lo || !inv) {
        free(t), free(lo), free(inv);
        return -1;
    }
    for (int l = 0; l < levels; l++) {
        lo[l] = (float)level_lambda(l);
        inv[l] = (float)(1 / (level_lambda(l + 1) - level_lambda(l)));
    }
    emccd_free(e);
    e->table = t;
    e->lo = lo;
    e->inv = inv;
    e->levels = levels;
    e->p = *p;
    return 0;
}

void emccd_free(struct emccd *e)
{
    free(e->table), free(e->lo), free(e->inv);
    e->table = NULL;
    e->lo = e->inv = NULL;
    e->levels = 0;
}

void emccd_apply(const struct emccd *e, const float *lambda, uint16_t *out, size_t n,
                 uint64_t *rng)
{
    const float inv_step = (float)(1 / STEP);
    const int top = e->levels - 2;
    const float *T = e->table;
    enum { B = 512 };
    int lev[B];
    float fr[B];
    uint64_t x = *rng | 1;
    for (size_t i0 = 0; i0 < n; i0 += B) {
        size_t m = n - i0 < B ? n - i0 : B;
        /* pass 1, vectorisable: the level below each pixel's intensity, and how far above */
        for (size_t j = 0; j < m; j++) {
            float lam = lambda[i0 + j] > 0 ? lambda[i0 + j] : 0;
            int l = (int)(sqrtf(lam) * inv_step);
            l = l < top ? l : top;
            lev[j] = l;
            fr[j] = (lam - e->lo[l]) * e->inv[l];
        }
        /* pass 2: a random rank in both neighbours' quantile tables */
        for (size_t j = 0; j < m; j += 2) {
            x ^= x >> 12, x ^= x << 25, x ^= x >> 27; /* xorshift64*: 24 bits per pixel */
            uint64_t r = x * 0x2545F4914F6CDD1Dull;
            for (size_t k = j; k < j + 2 && k < m; k++, r >>= 32) {
                int l = lev[k];
                float f = fr[k];
                const float *a = T + (size_t)l * EMCCD_Q + (r & 0xff);
                float v = l >= 4 ? a[0] + f * (a[EMCCD_Q] - a[0])
                                 : (((r >> 16) & 0xff) + 0.5f) * (1.0f / 256) < f ? a[EMCCD_Q] : a[0];
                v += (((r >> 8) & 0xff) + 0.5f) * (1.0f / 256); /* dithered rounding */
                out[i0 + k] = v <= 0 ? 0 : v >= 65535 ? 65535 : (uint16_t)v;
            }
        }
    }
    *rng = x;
}
