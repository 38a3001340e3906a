/* emccd.h — EM-CCD noise by tabulated inverse CDFs (see emccd.c for the model). */
#ifndef FESLA_SIM_EMCCD_H
#define FESLA_SIM_EMCCD_H

#include <stddef.h>
#include <stdint.h>

#define EMCCD_Q 256 /* quantiles per intensity level */

struct emccd_params {
    double em_gain;      /* 1: EM register off */
    double read_noise_e; /* rms, electrons at the output amplifier */
    double e_per_adu;
    double bias_adu;
    uint64_t seed;
};

struct emccd {
    struct emccd_params p;
    int levels;    /* intensity levels: lambda_l = (l * step)^2 electrons */
    float *table;  /* levels x EMCCD_Q ADU values */
    float *lo, *inv; /* per level: lambda_l and 1 / (lambda_{l+1} - lambda_l) */
};

/* (Re)build the tables for intensities up to lambda_max electrons per pixel. */
int emccd_build(struct emccd *e, const struct emccd_params *p, double lambda_max);
/* ADU for n pixels of expected electrons lambda (photo-electrons plus CIC). */
void emccd_apply(const struct emccd *e, const float *lambda, uint16_t *out, size_t n,
                 uint64_t *rng);
void emccd_free(struct emccd *e);

#endif
