/* identtest.h — identifying a stage through the driver ABI only, for the C tests (sim driver
 * in tests/drivers, pi-gcs against the emulator in tests/hardware): per axis the
 * identification wave of patterns/fesla-identify.h, run from rest, its recorder trace fitted.
 * This is what stage.identify does in the daemon's motion thread, without the daemon.
 * Header-only: each test program is one file. */
#ifndef FESLA_IDENTTEST_H
#define FESLA_IDENTTEST_H

#include "devtest.h"
#include "fesla-identify.h"

/* Run one wave from rest at its first sample; cmd/act get the recorder's trace. 0 or -1. */
static inline int identtest_run(struct fesla_stage *s, const double (*pos)[3], size_t n, double (*cmd)[3],
                                double (*act)[3])
{
    struct fesla_derr e = {0, ""};
    struct fesla_trace_sample *t = malloc(n * sizeof *t);
    struct fesla_wave w = {n, pos, NULL};
    size_t got = 0, k;
    int rc = s->ops->move(s, pos[0], &e);
    sleep_ms(150); /* the closed loop settles in about 30 ms */
    if (!rc)
        rc = s->ops->load(s, &w, &e);
    if (!rc)
        rc = s->ops->start(s, 0, NULL, &e);
    if (!rc)
        rc = s->ops->wait(s, 30000, &e);
    while (!rc && got < n && (rc = s->ops->read_trace(s, got, t + got, n - got, &k, &e)) == FESLA_OK && k)
        got += k;
    for (size_t i = 0; i < got; i++)
        for (int a = 0; a < 3; a++)
            cmd[i][a] = t[i].cmd_um[a], act[i][a] = t[i].act_um[a];
    free(t);
    if (rc || got != n)
        fprintf(stderr, "identtest: %s\n", rc ? e.message : "the trace is short");
    return rc || got != n ? -1 : 0;
}

/* Identify every axis of s against the p545 prior, about centre (100, 100, 100). */
static inline int identtest_stage(struct fesla_stage *s, int kind, fesla_axis_fit fit[3], double val_rms[3])
{
    fesla_identify_options o;
    fesla_identify_options_default(&o);
    o.excite.kind = o.validation.kind = kind;
    fesla_model prior;
    fesla_model_p545(&prior);
    size_t n = fesla_identify_wave_length(&o);
    double(*pos)[3] = malloc(n * sizeof *pos), (*cmd)[3] = malloc(n * sizeof *cmd),
          (*act)[3] = malloc(n * sizeof *act);
    const double centre[3] = {100, 100, 100};
    int rc = 0;
    for (int k = 0; k < 3 && !rc; k++) {
        fesla_error err;
        rc = fesla_identify_wave(&o, &prior, k, centre, pos, &err) ||
             identtest_run(s, (const double(*)[3])pos, n, cmd, act) ||
             fesla_identify_fit(&o, &prior, k, (const double(*)[3])cmd, (const double(*)[3])act, n, &fit[k],
                                &val_rms[k], &err);
        if (rc)
            fprintf(stderr, "identtest: axis %c: %s: %s\n", "xyz"[k], err.field, err.problem);
    }
    free(pos), free(cmd), free(act);
    return rc ? -1 : 0;
}

/* Report axis k against its truth (f, zeta, gain, delay_s) and check issue 12's targets. */
static inline int identtest_meets(const char *what, int k, const fesla_axis_fit *f, double val,
                                  const double truth[4])
{
    printf("%s %c: f %.3f Hz (true %.3f, %+.3f %%) zeta %.4f (%.4f, %+.2f %%) gain %.4f (%.4f) "
           "delay %.2f us (%.1f) | fit %.4f um, validation %.4f um\n",
           what, "xyz"[k], f->d.f_hz, truth[0], 100 * (f->d.f_hz / truth[0] - 1), f->d.zeta, truth[1],
           100 * (f->d.zeta / truth[1] - 1), f->d.gain, truth[2], f->d.delay_s * 1e6, truth[3] * 1e6,
           f->rms_um, val);
    return fabs(f->d.f_hz / truth[0] - 1) < 0.01 && fabs(f->d.zeta / truth[1] - 1) < 0.05 &&
           fabs(f->d.gain - truth[2]) < 0.005 && fabs(f->d.delay_s - truth[3]) < 10e-6;
}

#endif
