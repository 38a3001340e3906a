/* identify-excite — which excitation identifies a stage best, measured through the sim
 * driver's ABI on stages the fit does not know.
 *
 *   identify-excite [--noise UM] [--duration S] [--single-mode] [--repeats N]
 *
 * For each true stage (the default sim stage's x axis and others within +-15 % f and +-40 %
 * zeta of the prior, each with its own delay, gain and a weak second resonance) and each
 * excitation (multisine, chirp, steps), one wave per repeat on x: the excitation, then a
 * separate validation signal; the fit (with the second mode unless --single-mode) against the
 * truth the bench set. Prints one line per run (errors and claimed sd) and one summary line
 * per excitation: the worst errors and the median sd. Needs FESLA_PLUGIN_DIR (the build's
 * drivers/). Runs in real time: about 1.3 s of waves per line.
 */
#include "devtest.h"
#include "fesla-identify.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

struct stage {
    const char *name;
    double f, zeta, gain, delay_us;
};

static const struct stage STAGES[] = {
    {"default", 96, 0.26, 1, 50},         /* preset offset's x axis */
    {"slow-light", 86, 0.18, 1.01, 44},   /* f -14 %, zeta -40 % */
    {"fast-damped", 114, 0.40, 0.99, 66}, /* f +14 %, zeta +33 % */
    {"fast-light", 112, 0.19, 1.005, 58}, /* f +12 %, zeta -37 % */
    {"slow-damped", 87, 0.41, 0.995, 53}, /* f -13 %, zeta +37 % */
};

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static double median(double *v, int n)
{
    qsort(v, n, sizeof *v, cmp);
    return n % 2 ? v[n / 2] : (v[n / 2 - 1] + v[n / 2]) / 2;
}

static struct fesla_stage *make(const struct stage *s, double noise, int i)
{
    char o[6][64], world[32];
    snprintf(world, sizeof world, "world=bench-%d", i);
    snprintf(o[0], 64, "f_x_hz=%g", s->f);
    snprintf(o[1], 64, "zeta_x=%g", s->zeta);
    snprintf(o[2], 64, "gain_x=%g", s->gain);
    snprintf(o[3], 64, "delay_x_us=%g", s->delay_us);
    snprintf(o[4], 64, "noise_um=%g", noise);
    int rc;
    struct fesla_derr e;
    struct fesla_stage *st = devtest_create("sim", FESLA_KIND_STAGE, &rc, &e, world, o[0], o[1], o[2],
                                            o[3], o[4], NULL);
    if (!st) {
        fprintf(stderr, "identify-excite: %s\n", e.message);
        exit(1);
    }
    return st;
}

/* One wave from rest at 100 um; the recorder's x trace into c, a. */
static int run(struct fesla_stage *st, const double *u, size_t n, double *c, double *a)
{
    struct fesla_derr e;
    double(*p)[3] = malloc(n * sizeof *p);
    struct fesla_trace_sample *t = malloc(n * sizeof *t);
    for (size_t i = 0; i < n; i++)
        p[i][0] = 100 + u[i], p[i][1] = p[i][2] = 100;
    double start[3] = {100, 100, 100};
    struct fesla_wave w = {n, (const double(*)[3])p, NULL};
    size_t got = 0, k;
    int rc = st->ops->move(st, start, &e);
    sleep_ms(150);
    if (!rc)
        rc = st->ops->load(st, &w, &e);
    if (!rc)
        rc = st->ops->start(st, 0, NULL, &e);
    if (!rc)
        rc = st->ops->wait(st, 30000, &e);
    while (!rc && got < n && st->ops->read_trace(st, got, t + got, n - got, &k, &e) == FESLA_OK && k)
        got += k;
    for (size_t i = 0; i < got; i++)
        c[i] = t[i].cmd_um[0], a[i] = t[i].act_um[0];
    if (rc || got != n)
        fprintf(stderr, "identify-excite: wave: %s\n", rc ? e.message : "short trace");
    free(p), free(t);
    return rc || got != n ? -1 : 0;
}

int main(int argc, char **argv)
{
    double noise = 0.001, duration = 0.8;
    int second = 1, repeats = 1;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--noise") && i + 1 < argc)
            noise = atof(argv[++i]);
        else if (!strcmp(argv[i], "--duration") && i + 1 < argc)
            duration = atof(argv[++i]);
        else if (!strcmp(argv[i], "--repeats") && i + 1 < argc)
            repeats = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--single-mode"))
            second = 0;
        else {
            fprintf(stderr, "usage: identify-excite [--noise UM] [--duration S] [--single-mode] [--repeats N]\n");
            return 2;
        }
    }
    const int NS = sizeof STAGES / sizeof STAGES[0];
    const fesla_axis_dyn prior = {100, 0.3, 1, 50e-6, 0, 0, 0};
    printf("# noise %g um, excitation %g s, %s fit; errors vs the sim's truth, sd as the fit claims\n",
           noise, duration, second ? "two-mode" : "single-mode");
    for (int kind = 0; kind < 3; kind++) {
        double worst[4] = {0}, sds[3][64];
        int nr = 0;
        for (int s = 0; s < NS; s++)
            for (int r = 0; r < repeats; r++) {
                struct fesla_stage *st = make(&STAGES[s], noise, s * 100 + kind * 10 + r);
                fesla_excite_options eo, ev;
                fesla_excite_options_default(&eo);
                eo.kind = kind;
                eo.duration_s = duration;
                eo.seed = 1 + 2 * r;
                ev = eo;
                ev.duration_s = 0.4;
                ev.seed = 2 + 2 * r;
                size_t nf = fesla_excite_length(&eo), nv = fesla_excite_length(&ev), n = nf + nv;
                double *u = malloc(n * sizeof *u), *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a);
                fesla_error err;
                if (fesla_excite_make(&eo, &prior, u, &err) || fesla_excite_make(&ev, &prior, u + nf, &err)) {
                    fprintf(stderr, "identify-excite: %s: %s\n", err.field, err.problem);
                    return 1;
                }
                double peak = 0;
                for (size_t i = 0; i < nf; i++)
                    peak = fmax(peak, fabs(u[i]));
                if (run(st, u, n, c, a))
                    return 1;
                fesla_fit_options fo;
                fesla_fit_options_default(&fo);
                fo.guess = prior;
                fo.second_mode = second;
                fesla_axis_fit f;
                if (fesla_fit_axis(c, a, nf, &fo, &f, &err)) {
                    fprintf(stderr, "identify-excite: fit: %s: %s\n", err.field, err.problem);
                    return 1;
                }
                double vr, vm;
                fesla_fit_residual(&f.d, 20000, c, a, n, nf, &vr, &vm);
                const struct stage *T = &STAGES[s];
                double e[4] = {100 * (f.d.f_hz / T->f - 1), 100 * (f.d.zeta / T->zeta - 1),
                               f.d.gain - T->gain, f.d.delay_s * 1e6 - T->delay_us};
                printf("%-9s %-11s peak %.3f um  f %+.4f %% (sd %.4f)  zeta %+.3f %% (sd %.3f)  gain %+.5f  "
                       "delay %+.2f us (sd %.2f)  fit %.4f um  validation %.4f um\n",
                       fesla_excitation_name(kind), T->name, peak, e[0], 100 * f.sd_f_hz / f.d.f_hz, e[1],
                       100 * f.sd_zeta / f.d.zeta, e[2], e[3], f.sd_delay_s * 1e6, f.rms_um, vr);
                fflush(stdout);
                for (int p = 0; p < 4; p++)
                    worst[p] = fmax(worst[p], fabs(e[p]));
                if (nr < 64) {
                    sds[0][nr] = 100 * f.sd_f_hz / f.d.f_hz;
                    sds[1][nr] = 100 * f.sd_zeta / f.d.zeta;
                    sds[2][nr] = f.sd_delay_s * 1e6;
                    nr++;
                }
                free(u), free(c), free(a);
                st->ops->destroy(st);
            }
        printf("SUMMARY %-9s worst f %.4f %%  zeta %.3f %%  gain %.5f  delay %.2f us | median sd f %.4f %%  "
               "zeta %.3f %%  delay %.2f us\n",
               fesla_excitation_name(kind), worst[0], worst[1], worst[2], worst[3], median(sds[0], nr),
               median(sds[1], nr), median(sds[2], nr));
    }
    return 0;
}
