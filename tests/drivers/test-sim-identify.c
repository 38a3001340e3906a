/* test-sim-identify — identifying the simulated stage through the driver ABI only.
 *
 * The test knows each stage's truth because it sets it in the options; the fit does not: it
 * sees waves going in and the data recorder's trace coming out, as stage.identify does on a
 * real E-727. Per axis, one wave with an excitation and then a different validation signal;
 * the identified frequency, damping and delay must meet issue 12's targets (1 %, 5 %, 10 us),
 * the fit must predict the validation signal to within a few nanometres, and a stage 25 %
 * off its prior must be named.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>

#include <cmocka.h>

#include "fesla-identify.h"
#include "simtest.h"

struct stage_truth {
    const char *world;
    double f[3], zeta[3], gain[3], delay_us[3];
};

/* Run one wave from rest at its first sample; the recorder's trace comes back in cmd/act. */
static void run_wave(struct fesla_stage *s, const double (*pos)[3], size_t n, double (*cmd)[3],
                     double (*act)[3])
{
    struct fesla_derr e;
    assert_int_equal(s->ops->move(s, pos[0], &e), FESLA_OK);
    sleep_ms(150); /* the closed loop settles in about 30 ms */
    struct fesla_wave w = {n, pos, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 20000, &e), FESLA_OK);
    struct fesla_trace_sample *t = malloc(n * sizeof *t);
    size_t got = 0, k;
    while (got < n && s->ops->read_trace(s, got, t + got, n - got, &k, &e) == FESLA_OK && k)
        got += k;
    assert_int_equal(got, n);
    for (size_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++)
            cmd[i][a] = t[i].cmd_um[a], act[i][a] = t[i].act_um[a];
    free(t);
}

static void identify(const struct stage_truth *T, int kind, fesla_axis_fit fit[3], double val_rms[3])
{
    char opt[12][64];
    const char *o[13];
    int no = 0;
    for (int k = 0; k < 3; k++) {
        snprintf(opt[no], 64, "f_%c_hz=%g", "xyz"[k], T->f[k]), no++;
        snprintf(opt[no], 64, "zeta_%c=%g", "xyz"[k], T->zeta[k]), no++;
        snprintf(opt[no], 64, "gain_%c=%g", "xyz"[k], T->gain[k]), no++;
        snprintf(opt[no], 64, "delay_%c_us=%g", "xyz"[k], T->delay_us[k]), no++;
    }
    for (int i = 0; i < no; i++)
        o[i] = opt[i];
    o[no] = NULL;
    struct fesla_stage *s = T->f[0] > 0
                                ? sim_device(FESLA_KIND_STAGE, T->world, o[0], o[1], o[2], o[3], o[4], o[5],
                                             o[6], o[7], o[8], o[9], o[10], o[11], NULL)
                                : sim_device(FESLA_KIND_STAGE, T->world, NULL);
    fesla_excite_options eo, ev;
    fesla_excite_options_default(&eo);
    eo.kind = kind;
    ev = eo;
    ev.duration_s = 0.4;
    ev.seed = 2;
    size_t nf = fesla_excite_length(&eo), nv = fesla_excite_length(&ev), n = nf + nv;
    double *uf = malloc(nf * sizeof *uf), *uv = malloc(nv * sizeof *uv);
    double(*pos)[3] = malloc(n * sizeof *pos), (*cmd)[3] = malloc(n * sizeof *cmd),
          (*act)[3] = malloc(n * sizeof *act);
    double *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a);
    fesla_axis_dyn prior = {100, 0.3, 1, 50e-6, 0, 0, 0};
    for (int k = 0; k < 3; k++) {
        prior.f_hz = k < 2 ? 100 : 150;
        fesla_error err;
        assert_int_equal(fesla_excite_make(&eo, &prior, uf, &err), 0);
        assert_int_equal(fesla_excite_make(&ev, &prior, uv, &err), 0);
        for (size_t i = 0; i < n; i++) {
            pos[i][0] = pos[i][1] = pos[i][2] = 100;
            pos[i][k] += i < nf ? uf[i] : uv[i - nf];
        }
        run_wave(s, (const double(*)[3])pos, n, cmd, act);
        for (size_t i = 0; i < n; i++)
            c[i] = cmd[i][k], a[i] = act[i][k];
        fesla_fit_options fo;
        fesla_fit_options_default(&fo);
        fo.guess = prior;
        fo.second_mode = 1;
        assert_int_equal(fesla_fit_axis(c, a, nf, &fo, &fit[k], &err), 0);
        /* the validation signal, predicted by the fitted model through the whole wave */
        double mx;
        fesla_fit_residual(&fit[k].d, 20000, c, a, n, nf, &val_rms[k], &mx);
    }
    free(uf), free(uv), free(pos), free(cmd), free(act), free(c), free(a);
    s->ops->destroy(s);
}

static void check(const struct stage_truth *T, const double truth[3][4], int kind)
{
    fesla_axis_fit fit[3];
    double val[3];
    identify(T, kind, fit, val);
    for (int k = 0; k < 3; k++) {
        const fesla_axis_fit *f = &fit[k];
        printf("%s %c (%s): f %.3f Hz (true %.3f, %+.3f %%) zeta %.4f (%.4f, %+.2f %%) gain %.4f (%.4f) "
               "delay %.2f us (%.1f) | fit %.4f um, validation %.4f um\n",
               T->world, "xyz"[k], fesla_excitation_name(kind), f->d.f_hz, truth[k][0],
               100 * (f->d.f_hz / truth[k][0] - 1), f->d.zeta, truth[k][1], 100 * (f->d.zeta / truth[k][1] - 1),
               f->d.gain, truth[k][2], f->d.delay_s * 1e6, truth[k][3] * 1e6, f->rms_um, val[k]);
        assert_true(fabs(f->d.f_hz / truth[k][0] - 1) < 0.01);
        assert_true(fabs(f->d.zeta / truth[k][1] - 1) < 0.05);
        assert_true(fabs(f->d.gain - truth[k][2]) < 0.005);
        assert_true(fabs(f->d.delay_s - truth[k][3]) < 10e-6);
        assert_true(val[k] < 0.005); /* 1 nm of sensor noise, and what the model cannot see */
    }
}

static void test_default_stage(void **st)
{
    (void)st;
    /* the documented default (docs/drivers.md), which the test does not pass to the driver */
    struct stage_truth T = {"identify-default", {0}, {0}, {0}, {0}};
    const double truth[3][4] = {{96, 0.26, 1, 50e-6}, {98, 0.25, 1, 50e-6}, {144, 0.27, 1, 50e-6}};
    check(&T, truth, FESLA_EXCITE_CHIRP);
}

static void test_stage_far_from_its_prior(void **st)
{
    (void)st;
    struct stage_truth T = {"identify-far", {75, 113, 131}, {0.2, 0.41, 0.33}, {1.01, 0.99, 1},
                            {63, 41, 72}};
    double truth[3][4];
    for (int k = 0; k < 3; k++)
        truth[k][0] = T.f[k], truth[k][1] = T.zeta[k], truth[k][2] = T.gain[k], truth[k][3] = T.delay_us[k] * 1e-6;
    fesla_axis_fit fit[3];
    double val[3];
    identify(&T, FESLA_EXCITE_MULTISINE, fit, val);
    for (int k = 0; k < 3; k++) {
        printf("far %c: f %.3f Hz (true %.3f) zeta %.4f (%.4f) delay %.2f us (%.1f) validation %.4f um\n",
               "xyz"[k], fit[k].d.f_hz, truth[k][0], fit[k].d.zeta, truth[k][1], fit[k].d.delay_s * 1e6,
               truth[k][3] * 1e6, val[k]);
        assert_true(fabs(fit[k].d.f_hz / truth[k][0] - 1) < 0.01);
        assert_true(fabs(fit[k].d.zeta / truth[k][1] - 1) < 0.05);
        assert_true(fabs(fit[k].d.delay_s - truth[k][3]) < 10e-6);
    }
    fesla_model prior;
    fesla_model_p545(&prior);
    fesla_identify_margin mg;
    fesla_identify_margin_default(&mg);
    char msg[256];
    assert_int_equal(fesla_identify_outside_prior(&prior, fit, 7, &mg, msg, sizeof msg), 1);
    printf("%s\n", msg);
    assert_non_null(strstr(msg, "x: f 75"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_default_stage),
        cmocka_unit_test(test_stage_far_from_its_prior),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
