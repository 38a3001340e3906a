/* linear.c — the linear stability of the centred centrosome, in closed form.
 *
 * Linearising the model about y = 0 (STAR Methods II.iv) gives, exactly for the continuum of
 * FGs, y'' + c y' + k y = 0 with
 *     c = (Omega + kappa) + M f0 P (2 Vg - kappa W) / (3 eta Vg W)
 *     k = (2 M f0 / 3 eta W) (Omega - kappa P B / 2),
 * because a displacement only excites the cos(phi) harmonic of P, and only that harmonic pulls.
 * Everything here is that quadratic; the paper's "~" forms are kept beside the exact ones
 * (k_s_paper, omega_c_paper, omega_bar_paper) because they differ with Table S1: they take
 * B = 2, but W lambda / Vg = 0.75 is not small next to 2.
 */
#include "internal.h"

#include <math.h>

double twin_chi(double d, double r)
{
    /* 1/2 (1 - 1/sqrt(1 + x)) without cancellation for small x = (r/d)^2 */
    double x = (r / d) * (r / d), s = sqrt(1 + x);
    return 0.5 * x / (s * (1 + s));
}

int fesla_twin_linearise(const fesla_twin_params *p, fesla_twin_linear *o, fesla_twin_error *err)
{
    if (fesla_twin_params_check(p, err))
        return -1;
    double W = p->W, Vg = p->Vg, kap = p->kappa;
    double s = sqrt(1 + (p->r / W) * (p->r / W));
    *o = (fesla_twin_linear){0};
    o->omega_bar = twin_chi(W, p->r) * p->gamma * exp(-W * p->lambda / Vg);
    o->omega_bar_paper = p->gamma / 4 * (p->r / W) * (p->r / W) * exp(-W * p->lambda / Vg);
    double Om = o->omega_bar, Os = Om + kap;
    o->P_bar = Om / Os;
    o->B = W * p->lambda / Vg + (1 + s) / (s * s); /* -W chi'(W)/chi(W) = (1 + s)/s^2 */
    double a = p->f0 * o->P_bar * (2 * Vg - kap * W) / (3 * p->eta * Vg * W); /* dc/dM */
    double kstiff = 2 * p->f0 / (3 * p->eta * W) * (Om - kap * o->P_bar * o->B / 2); /* dk/dM */
    o->c = Os + p->M * a;
    o->k = p->M * kstiff;
    double disc = o->c * o->c - 4 * o->k;
    if (disc >= 0) {
        double q = sqrt(disc);
        o->sigma_re[0] = (-o->c + q) / 2, o->sigma_re[1] = (-o->c - q) / 2;
    } else {
        o->sigma_re[0] = o->sigma_re[1] = -o->c / 2;
        o->sigma_im[0] = sqrt(-disc) / 2, o->sigma_im[1] = -o->sigma_im[0];
    }
    if (o->k < 0 || (o->c < 0 && disc >= 0))
        o->regime = FESLA_TWIN_DECENTERING;
    else if (o->c < 0)
        o->regime = FESLA_TWIN_OSCILLATING;
    else
        o->regime = disc >= 0 ? FESLA_TWIN_OVERDAMPED : FESLA_TWIN_UNDERDAMPED;
    /* the Hopf onset: c = 0, which needs dc/dM < 0, i.e. kappa W > 2 Vg */
    if (a < 0) {
        o->M_c = -Os / a;
        double kc = o->M_c * kstiff;
        o->omega_c = kc > 0 ? sqrt(kc) : 0;
        o->period_c_s = kc > 0 ? 2 * M_PI / o->omega_c : INFINITY;
        o->omega_c_paper = sqrt(Om * Os / (kap * W / (2 * Vg) - 1));
        double Op = o->omega_bar_paper;
        o->M_c_paper = 3 * p->eta * (Op + kap) * (Op + kap) / (p->f0 * Op) * Vg * W / (kap * W - 2 * Vg);
    } else {
        o->M_c = o->M_c_paper = INFINITY;
        o->period_c_s = INFINITY;
    }
    o->k_s = o->k * p->eta / Os;
    o->k_s_paper = 2.0 / 3 * p->M * p->f0 * o->P_bar * o->P_bar / W;
    o->tau_c_paper = o->c > 0 ? 2 / o->c : INFINITY;
    o->tau_slow_s = o->sigma_re[0] < 0 ? -1 / o->sigma_re[0] : INFINITY;
    o->period_s = disc < 0 ? 2 * M_PI / o->sigma_im[0] : 0;
    return 0;
}
