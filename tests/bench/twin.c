/* bench/twin — the digital twin's speed at its accuracy targets (docs/twin.md).
 *
 * Accuracy first: the numerical Hopf onset, the period there and the centring time at the
 * default resolution against a converged run (n 512, dt 0.02). Then speed, as simulated
 * seconds per second of one core: the default (axisymmetric) model oscillating at M = 700, the
 * 3-D grid the sim camera runs (n 48 x 32 sectors), and the stochastic version. Ratios from one
 * run, never a timed test.
 */
#include "fesla-twin.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static double speed(const fesla_twin_params *p, const fesla_twin_config *c, double T)
{
    fesla_twin *t = fesla_twin_new(p, c, 1, NULL);
    if (!t)
        return 0;
    double t0 = now();
    fesla_twin_advance(t, T);
    double el = now() - t0;
    fesla_twin_free(t);
    return T / el;
}

int main(void)
{
    fesla_twin_params p;
    fesla_twin_params_default(&p);
    fesla_twin_config def, conv;
    fesla_twin_config_default(&def);
    conv = def;
    conv.n_polar = 512, conv.dt = 0.02;

    fesla_twin_onset od, oc;
    fesla_twin_find_onset(&p, &def, &od, NULL);
    fesla_twin_find_onset(&p, &conv, &oc, NULL);
    fesla_twin_params q = p;
    q.M = 322;
    fesla_twin_relax rd, rc;
    fesla_twin_measure_relax(&q, &def, 0.02, &rd, NULL);
    fesla_twin_measure_relax(&q, &conv, 0.02, &rc, NULL);
    printf("accuracy at the default resolution (n %d, dt %.3f s at M %.0f):\n", def.n_polar,
           fesla_twin_default_dt(&p, 0), p.M);
    printf("  M_c       %.3f vs converged %.3f: %+.3f %% (target 1 %%)\n", od.M_c, oc.M_c,
           100 * (od.M_c / oc.M_c - 1));
    printf("  period    %.4f s vs %.4f s: %+.3f %% (target 2 %%)\n", od.period_s, oc.period_s,
           100 * (od.period_s / oc.period_s - 1));
    printf("  tau_c     %.4f s vs %.4f s at M 322: %+.3f %% (target 2 %%)\n", rd.tau_s, rc.tau_s,
           100 * (rd.tau_s / rc.tau_s - 1));

    double T = 20000;
    double s1 = speed(&p, &def, T);
    fesla_twin_config cam = def;
    cam.n_polar = 48, cam.n_azimuth = 32, cam.dt = 0.1;
    double s2 = speed(&p, &cam, 2000);
    fesla_twin_config sto = def;
    sto.stochastic = 1;
    double s3 = speed(&p, &sto, 2000);
    printf("speed (simulated s per CPU s, one core):\n");
    printf("  mean-field, n 64, default dt      %10.0fx real time (target 10000x)\n", s1);
    printf("  mean-field 3-D, n 48 x 32, dt 0.1 %10.0fx\n", s2);
    printf("  stochastic, M %.0f FGs, dt 0.05    %10.0fx\n", p.M, s3);
    return fabs(od.M_c / oc.M_c - 1) < 0.01 && s1 >= 10000 ? 0 : 1;
}
