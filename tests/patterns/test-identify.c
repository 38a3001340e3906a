/* test-identify — identifying a stage axis, on stages the fit has never seen.
 *
 * The records are made by fesla_stagesim (the planner's model simulator, another
 * implementation than the fit's own) with sensor noise, for random stages inside and far
 * outside the prior box, with and without a second resonance the planner's model lacks. The
 * fit must find each stage, its confidence intervals must cover the truth as often as they
 * claim, the excitations must stay within the limits they promise, the identified model must
 * be a valid model file whose box holds the stage, a stage far from its prior must be named,
 * and the check of a model against a cut-like motion must tell a good model from a drifted one.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fesla-identify.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define RATE 20000.0

static uint64_t rng = 42;
static double uni(void)
{
    uint64_t z = (rng += 0x9e3779b97f4a7c15ull);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return ((z ^ (z >> 31)) >> 11) * (1.0 / 9007199254740992.0);
}
static double gauss(void) { return sqrt(-2 * log(uni() + 1e-300)) * cos(2 * M_PI * uni()); }

/* A true axis: the planner's model simulator, plus (w > 0) a second mode in parallel. */
struct truth {
    double f, zeta, gain, delay, ratio, zeta2, w;
};

static void record(const struct truth *t, const double *u, size_t n, double noise, double *cmd,
                   double *act)
{
    fesla_model m1, m2;
    fesla_model_p545(&m1);
    m1.axis[0].f_hz = t->f, m1.axis[0].zeta = t->zeta, m1.axis[0].gain = t->gain;
    m1.axis[0].delay_s = t->delay;
    m2 = m1;
    m2.axis[0].f_hz = t->f * t->ratio, m2.axis[0].zeta = t->zeta2;
    fesla_stagesim s1, s2;
    double x0[3] = {100, 100, 100};
    assert_int_equal(fesla_stagesim_init(&s1, &m1, 1 / RATE, x0), 0);
    assert_int_equal(fesla_stagesim_init(&s2, &m2, 1 / RATE, x0), 0);
    for (size_t i = 0; i < n; i++) {
        double c[3] = {100 + u[i], 100, 100};
        cmd[i] = c[0];
        act[i] = (1 - t->w) * s1.x[0][0] + t->w * s2.x[0][0] + noise * gauss();
        fesla_stagesim_step(&s1, c);
        fesla_stagesim_step(&s2, c);
    }
}

static const fesla_axis_dyn PRIOR = {100, 0.3, 1, 50e-6, 0, 0, 0};

static void test_simulate_is_the_model(void **st)
{
    (void)st;
    /* the fit's own simulator against the planner's, gain and fractional delay included */
    struct truth t = {91, 0.22, 1.013, 73.4e-6, 5, 0.05, 0};
    size_t n = 4000;
    double *u = malloc(n * sizeof *u), *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a),
           *y = malloc(n * sizeof *y);
    for (size_t i = 0; i < n; i++)
        u[i] = i > 100 && i < 3000 ? 2 * sin(i * 0.02) + (i > 500 ? 1 : 0) : 0;
    record(&t, u, n, 0, c, a);
    fesla_axis_dyn d = {t.f, t.zeta, t.gain, t.delay, 0, 0, 0};
    fesla_axis_simulate(&d, RATE, 100, c, n, y);
    double worst = 0;
    for (size_t i = 0; i < n; i++)
        worst = fmax(worst, fabs(y[i] - a[i]));
    printf("fesla_axis_simulate vs fesla_stagesim: worst %.3g um\n", worst);
    assert_true(worst < 1e-9);
    free(u), free(c), free(a), free(y);
}

static void test_excitations_keep_their_promises(void **st)
{
    (void)st;
    for (int kind = 0; kind < 3; kind++) {
        fesla_excite_options o;
        fesla_excite_options_default(&o);
        o.kind = kind;
        size_t n = fesla_excite_length(&o);
        double *u = malloc(n * sizeof *u), *v = malloc(n * sizeof *v), *y = malloc(n * sizeof *y);
        fesla_error e;
        assert_int_equal(fesla_excite_make(&o, &PRIOR, u, &e), 0);
        o.seed = 2;
        assert_int_equal(fesla_excite_make(&o, &PRIOR, v, &e), 0);
        /* rest at both ends, within its amplitude, and a different signal for another seed */
        double peak = 0, uv = 0, uu = 0, vv = 0;
        for (size_t i = 0; i < n; i++) {
            peak = fmax(peak, fabs(u[i]));
            uv += u[i] * v[i], uu += u[i] * u[i], vv += v[i] * v[i];
        }
        assert_true(fabs(u[0]) < 1e-9 && fabs(u[n - 1]) < 1e-9);
        assert_true(peak <= o.amplitude_um + 1e-9 && peak > 0.1);
        double corr = uv / sqrt(uu * vv);
        /* the prior's motion, by the planner's simulator, within the share of every limit */
        fesla_model m;
        fesla_model_p545(&m);
        fesla_stagesim s;
        double x0[3] = {0, 0, 0};
        fesla_stagesim_init(&s, &m, 1 / RATE, x0);
        double use = 0;
        for (size_t i = 0; i < n; i++) {
            y[i] = s.x[0][0];
            double c[3] = {u[i], 0, 0};
            fesla_stagesim_step(&s, c);
            if (i >= 3) {
                double vel = (y[i] - y[i - 1]) * RATE, acc = (y[i] - 2 * y[i - 1] + y[i - 2]) * RATE * RATE;
                double jerk = (y[i] - 3 * y[i - 1] + 3 * y[i - 2] - y[i - 3]) * RATE * RATE * RATE;
                use = fmax(use, fmax(fabs(vel) / 5000, fmax(fabs(acc) / 2e6, fabs(jerk) / 2e9)));
            }
        }
        printf("%-9s peak %.3f um, limit use %.3f, correlation with another seed %.3f\n",
               fesla_excitation_name(kind), peak, use, corr);
        assert_true(use <= o.share + 1e-6);
        assert_true(fabs(corr) < 0.5);
        free(u), free(v), free(y);
    }
    fesla_excite_options o;
    fesla_excite_options_default(&o);
    o.f_hi_hz = 9000;
    fesla_error e;
    double u[1];
    assert_int_equal(fesla_excite_make(&o, &PRIOR, u, &e), -1);
    assert_string_equal(e.field, "band_hz");
    assert_int_equal(fesla_excitation_parse("chirp"), FESLA_EXCITE_CHIRP);
    assert_int_equal(fesla_excitation_parse("noise"), -1);
}

/* One identification of a random stage; returns the errors in units of the claimed sd. */
static void identify_one(const struct truth *t, int kind, double noise, double z[4],
                         fesla_axis_fit *out)
{
    fesla_excite_options o;
    fesla_excite_options_default(&o);
    o.kind = kind;
    o.seed = 1 + (uint64_t)(uni() * 1000);
    size_t n = fesla_excite_length(&o);
    double *u = malloc(n * sizeof *u), *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a);
    fesla_error e;
    assert_int_equal(fesla_excite_make(&o, &PRIOR, u, &e), 0);
    record(t, u, n, noise, c, a);
    fesla_fit_options fo;
    fesla_fit_options_default(&fo);
    fo.guess = PRIOR;
    fo.second_mode = t->w > 0;
    assert_int_equal(fesla_fit_axis(c, a, n, &fo, out, &e), 0);
    z[0] = (out->d.f_hz - t->f) / out->sd_f_hz;
    z[1] = (out->d.zeta - t->zeta) / out->sd_zeta;
    z[2] = (out->d.gain - t->gain) / out->sd_gain;
    z[3] = (out->d.delay_s - t->delay) / out->sd_delay_s;
    free(u), free(c), free(a);
}

static void test_fit_finds_random_stages(void **st)
{
    (void)st;
    int N = 24, covered[4] = {0};
    double worst[4] = {0};
    for (int i = 0; i < N; i++) {
        struct truth t = {100 * (0.7 + 0.6 * uni()), 0.3 * (0.5 + uni()), 0.97 + 0.06 * uni(),
                          (20 + 80 * uni()) * 1e-6, 3 + 5 * uni(), 0.02 + 0.06 * uni(),
                          i % 2 ? 0.002 + 0.01 * uni() : 0};
        double z[4];
        fesla_axis_fit f;
        identify_one(&t, i % 3, i % 4 == 3 ? 0.01 : 0.001, z, &f);
        double err[4] = {fabs(f.d.f_hz / t.f - 1), fabs(f.d.zeta / t.zeta - 1),
                         fabs(f.d.gain - t.gain), fabs(f.d.delay_s - t.delay)};
        for (int p = 0; p < 4; p++) {
            covered[p] += fabs(z[p]) <= 3;
            worst[p] = fmax(worst[p], err[p]);
        }
        if (err[3] > 2e-6 || err[0] > 0.002)
            printf("stage %d (%s, noise %g): f %.2f/%.2f zeta %.3f/%.3f delay %.1f/%.1f w %.4f/%.4f r %.2f/%.2f\n",
                   i, fesla_excitation_name(i % 3), i % 4 == 3 ? 0.01 : 0.001, f.d.f_hz, t.f, f.d.zeta,
                   t.zeta, f.d.delay_s * 1e6, t.delay * 1e6, f.d.mode2_weight, t.w, f.d.mode2_ratio, t.ratio);
        assert_true(f.rms_um < 0.02);
    }
    printf("worst over %d stages: f %.3f %%, zeta %.3f %%, gain %.5f, delay %.2f us; within 3 sd: "
           "%d %d %d %d\n",
           N, 100 * worst[0], 100 * worst[1], worst[2], worst[3] * 1e6, covered[0], covered[1],
           covered[2], covered[3]);
    /* issue 12's targets: f within 1 %, zeta within 5 %, delay within 10 us */
    assert_true(worst[0] < 0.01 && worst[1] < 0.05 && worst[2] < 0.005 && worst[3] < 10e-6);
    for (int p = 0; p < 4; p++)
        assert_true(covered[p] >= N * 0.8);
}

static void test_bad_records(void **st)
{
    (void)st;
    size_t n = 1000;
    double *c = calloc(n, sizeof *c), *a = calloc(n, sizeof *a);
    fesla_fit_options fo;
    fesla_fit_options_default(&fo);
    fesla_axis_fit f;
    fesla_error e;
    assert_int_equal(fesla_fit_axis(c, a, 100, &fo, &f, &e), -1);
    assert_string_equal(e.field, "trace");
    assert_non_null(strstr(e.problem, "too short"));
    assert_int_equal(fesla_fit_axis(c, a, n, &fo, &f, &e), -1);
    assert_non_null(strstr(e.problem, "hardly moves"));
    for (size_t i = 0; i < n; i++)
        c[i] = sin(i * 0.1);
    a[500] = NAN;
    assert_int_equal(fesla_fit_axis(c, a, n, &fo, &f, &e), -1);
    assert_string_equal(e.value, "sample 500");
    free(c), free(a);
}

static void test_identified_model_and_the_prior(void **st)
{
    (void)st;
    fesla_model prior;
    fesla_model_p545(&prior);
    struct truth near = {97, 0.27, 1, 50e-6, 5, 0.05, 0}, far = {75, 0.3, 1, 50e-6, 5, 0.05, 0};
    fesla_axis_fit fit[3];
    double z[4];
    identify_one(&near, 1, 0.001, z, &fit[0]);
    identify_one(&near, 1, 0.001, z, &fit[1]);
    fesla_identify_margin mg;
    fesla_identify_margin_default(&mg);
    fesla_model m;
    fesla_error e;
    char msg[256];
    assert_int_equal(fesla_identify_model(&prior, fit, 3, &mg, RATE, &m, &e), 0);
    assert_int_equal(fesla_identify_outside_prior(&prior, fit, 3, &mg, msg, sizeof msg), 0);
    /* the box holds the stage and is the margin wide; z kept the prior's */
    assert_true(m.box[0].f_hz[0] < near.f && m.box[0].f_hz[1] > near.f);
    assert_true(m.box[0].f_hz[1] - m.box[0].f_hz[0] < 0.05 * near.f);
    assert_true(m.box[1].delay_s[0] < near.delay && m.box[1].delay_s[1] > near.delay);
    assert_float_equal(m.box[2].f_hz[0], prior.box[2].f_hz[0], 1e-12);
    /* a model file that reads back the same */
    char *js = fesla_model_to_json(&m);
    fesla_model back;
    assert_int_equal(fesla_model_parse(&back, js, strlen(js), &e), 0);
    assert_true(back.identified.present);
    assert_float_equal(back.axis[0].f_hz, m.axis[0].f_hz, 1e-9);
    assert_float_equal(back.box[0].zeta[1], m.box[0].zeta[1], 1e-12);
    free(js);
    /* a stage 25 % slow is named, whichever axis */
    identify_one(&far, 0, 0.001, z, &fit[1]);
    assert_int_equal(fesla_identify_outside_prior(&prior, fit, 3, &mg, msg, sizeof msg), 1);
    printf("far stage: %s\n", msg);
    assert_non_null(strstr(msg, "y: f 75"));
    assert_non_null(strstr(msg, "outside the prior box"));
    assert_int_equal(fesla_identify_outside_prior(&prior, fit, 1, &mg, msg, sizeof msg), 0);
}

/* A stage with a second resonance: the planner's single mode for it has a shorter delay than
 * the physical one, the box holds both, and a cut-like motion checked against the identified
 * model is inside its box. */
static void test_effective_single_mode(void **st)
{
    (void)st;
    struct truth t = {96, 0.26, 1, 50e-6, 5.5, 0.04, 0.004};
    fesla_axis_fit fit[3];
    double z[4];
    identify_one(&t, FESLA_EXCITE_CHIRP, 0.001, z, &fit[0]);
    fit[1] = fit[2] = fit[0];
    fesla_axis_dyn eff;
    fesla_identify_effective(&fit[0], RATE, &eff);
    fesla_model prior, m;
    fesla_model_p545(&prior);
    fesla_identify_margin mg;
    fesla_identify_margin_default(&mg);
    fesla_error e;
    assert_int_equal(fesla_identify_model(&prior, fit, 1, &mg, RATE, &m, &e), 0);
    printf("physical delay %.1f us, effective %.1f us; box %.1f..%.1f us\n", fit[0].d.delay_s * 1e6,
           eff.delay_s * 1e6, m.box[0].delay_s[0] * 1e6, m.box[0].delay_s[1] * 1e6);
    assert_true(eff.delay_s < fit[0].d.delay_s - 2e-6 && eff.delay_s > fit[0].d.delay_s - 15e-6);
    assert_true(m.box[0].delay_s[0] < eff.delay_s && m.box[0].delay_s[1] > fit[0].d.delay_s);
    assert_float_equal(m.axis[0].delay_s, eff.delay_s, 1e-12);
    /* an arc-like motion on the true stage: 3 um ring at 40 Hz on x, checked against m */
    size_t n = 4000;
    double(*cmd)[3] = malloc(n * sizeof *cmd), (*act)[3] = malloc(n * sizeof *act);
    double *u = malloc(n * sizeof *u), *c = malloc(n * sizeof *c), *a = malloc(n * sizeof *a);
    for (size_t i = 0; i < n; i++) {
        double tt = i / RATE, w = fmin(1, fmax(0, (tt - 0.01) / 0.02)) * fmin(1, fmax(0, (0.18 - tt) / 0.02));
        u[i] = 3 * w * sin(2 * M_PI * 40 * tt);
    }
    record(&t, u, n, 0.001, c, a);
    for (size_t i = 0; i < n; i++) {
        cmd[i][0] = c[i], act[i][0] = a[i];
        cmd[i][1] = cmd[i][2] = act[i][1] = act[i][2] = 100;
    }
    fesla_trace_check ck;
    assert_int_equal(fesla_trace_check_model(&m, (const double(*)[3])cmd, (const double(*)[3])act, n, RATE, NULL, &ck, &e), 0);
    printf("arc-like on the identified model: rms %.4f um, f %+.2f %%, delay %+.1f us, %s\n", ck.rms_um[0],
           100 * ck.dev[0][0], ck.dev[0][3] * 1e6, ck.outside ? ck.message : "inside its box");
    assert_int_equal(ck.outside, 0);
    free(cmd), free(act), free(u), free(c), free(a);
}

static void test_trace_check_tells_drift(void **st)
{
    (void)st;
    /* a cut-like motion: a 4 um ring at 30 Hz in x and y, z still */
    size_t n = 6000;
    double(*cmd)[3] = malloc(n * sizeof *cmd), (*act)[3] = malloc(n * sizeof *act);
    fesla_model truth;
    fesla_model_p545(&truth);
    truth.axis[0].f_hz = 92; /* x drifted 8 % slow */
    fesla_stagesim s;
    double x0[3] = {100, 100, 100};
    fesla_stagesim_init(&s, &truth, 1 / RATE, x0);
    for (size_t i = 0; i < n; i++) {
        double t = i / RATE, r = i < 500 || i > 5500 ? 0 : 4;
        double w = t < 0.025 ? 0 : 1;
        cmd[i][0] = 100 + r * w * (cos(2 * M_PI * 30 * t) - 1);
        cmd[i][1] = 100 + r * w * sin(2 * M_PI * 30 * t);
        cmd[i][2] = 100;
        for (int k = 0; k < 3; k++)
            act[i][k] = s.x[k][0] + 0.001 * gauss();
        fesla_stagesim_step(&s, cmd[i]);
    }
    fesla_model m;
    fesla_model_p545(&m);
    fesla_model_set_box(&m, (double[2]){-0.02, 0.02}, (double[2]){-0.1, 0.1}, (double[2]){-0.005, 0.005},
                        (double[2]){-10e-6, 10e-6});
    fesla_trace_check c;
    fesla_error e;
    assert_int_equal(fesla_trace_check_model(&m, (const double(*)[3])cmd, (const double(*)[3])act, n, RATE, NULL, &c, &e), 0);
    printf("drifted x: rms %.4f %.4f %.4f um; x f %+.2f %% +- %.2f; %s\n", c.rms_um[0], c.rms_um[1],
           c.rms_um[2], 100 * c.dev[0][0], 100 * c.sd[0][0], c.message);
    assert_true(c.outside);
    assert_non_null(strstr(c.message, "x: f"));
    assert_true(fabs(c.dev[0][0] + 0.08) < 0.01);
    assert_true(c.rms_um[0] > 10 * c.rms_um[1]);
    assert_int_equal(c.measured[2][0], 0); /* z did not move */
    /* the right model: nothing outside */
    fesla_model good = truth;
    fesla_model_set_box(&good, (double[2]){-0.02, 0.02}, (double[2]){-0.1, 0.1}, (double[2]){-0.005, 0.005},
                        (double[2]){-10e-6, 10e-6});
    assert_int_equal(fesla_trace_check_model(&good, (const double(*)[3])cmd, (const double(*)[3])act, n, RATE, NULL, &c, &e), 0);
    assert_int_equal(c.outside, 0);
    assert_true(c.rms_um[0] < 0.002);
    free(cmd), free(act);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_simulate_is_the_model),
        cmocka_unit_test(test_excitations_keep_their_promises),
        cmocka_unit_test(test_fit_finds_random_stages),
        cmocka_unit_test(test_bad_records),
        cmocka_unit_test(test_identified_model_and_the_prior),
        cmocka_unit_test(test_effective_single_mode),
        cmocka_unit_test(test_trace_check_tells_drift),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
