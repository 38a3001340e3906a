/* test-model — stage model files and the exact stage simulator.
 *
 * Model files: the format of every version reads back (the first one, with only a relative
 * box, means the same box on every axis), per-axis boxes, gains and fractional delays parse,
 * bad values are refused naming their field, and what fesla_model_to_json writes parses back
 * to the same model. The simulator: against an independent fine-step RK4 of the ODE with the
 * delayed, gained, held input, and against the older fesla_dynamics with its one sample.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fesla-patterns.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static fesla_model parse_ok(const char *json)
{
    fesla_model m;
    fesla_error e;
    if (fesla_model_parse(&m, json, strlen(json), &e))
        fail_msg("%s: %s: %s (got %s)", json, e.field, e.problem, e.value);
    return m;
}

static void same_model(const fesla_model *a, const fesla_model *b)
{
    assert_string_equal(a->name, b->name);
    for (int k = 0; k < 3; k++) {
        const fesla_axis_model *x = &a->axis[k], *y = &b->axis[k];
        assert_float_equal(x->f_hz, y->f_hz, 1e-12 * x->f_hz);
        assert_float_equal(x->zeta, y->zeta, 1e-14);
        assert_float_equal(x->gain, y->gain, 1e-14);
        assert_float_equal(x->delay_s, y->delay_s, 1e-15);
        assert_float_equal(x->min_um, y->min_um, 0);
        assert_float_equal(x->max_um, y->max_um, 0);
        for (int i = 0; i < 2; i++) {
            assert_float_equal(a->box[k].f_hz[i], b->box[k].f_hz[i], 1e-12 * x->f_hz);
            assert_float_equal(a->box[k].zeta[i], b->box[k].zeta[i], 1e-14);
            assert_float_equal(a->box[k].gain[i], b->box[k].gain[i], 1e-14);
            assert_float_equal(a->box[k].delay_s[i], b->box[k].delay_s[i], 1e-15);
        }
    }
    assert_float_equal(a->v_max_um_s, b->v_max_um_s, 0);
    assert_float_equal(a->a_max_um_s2, b->a_max_um_s2, 0);
    assert_float_equal(a->j_max_um_s3, b->j_max_um_s3, 0);
    assert_float_equal(a->noise_um, b->noise_um, 0);
    assert_int_equal(a->identified.present, b->identified.present);
}

/* The first model file format (before boxes per axis) still means what it meant. */
static void test_old_format(void **st)
{
    (void)st;
    const char *v1 =
        "{\"name\": \"p545\", \"description\": \"PI P-545\",\n"
        " \"axes\": {\"x\": {\"f_hz\": 100, \"zeta\": 0.3, \"range_um\": [0, 200]},\n"
        "          \"y\": {\"f_hz\": 100, \"zeta\": 0.3, \"range_um\": [0, 200]},\n"
        "          \"z\": {\"f_hz\": 150, \"zeta\": 0.3, \"range_um\": [0, 200]}},\n"
        " \"delay_samples\": 1,\n"
        " \"limits\": {\"v_um_s\": 5000, \"a_um_s2\": 2e6, \"j_um_s3\": 2e9},\n"
        " \"uncertainty\": {\"f_rel\": [-0.1, 0.1], \"zeta_rel\": [-0.3, 0]},\n"
        " \"noise_um\": 0.001}";
    fesla_model m = parse_ok(v1), ref;
    fesla_model_p545(&ref);
    same_model(&m, &ref);
    for (int k = 0; k < 3; k++) {
        assert_float_equal(m.axis[k].delay_s, 50e-6, 1e-18);
        assert_float_equal(m.box[k].f_hz[0], 0.9 * m.axis[k].f_hz, 1e-9);
        assert_float_equal(m.box[k].f_hz[1], 1.1 * m.axis[k].f_hz, 1e-9);
        assert_float_equal(m.box[k].zeta[0], 0.21, 1e-12);
        assert_float_equal(m.box[k].zeta[1], 0.3, 1e-12);
        assert_float_equal(m.box[k].gain[0], 1, 0);
        assert_float_equal(m.box[k].delay_s[1], 50e-6, 1e-18);
    }
    /* the legacy mirrors older readers use */
    assert_int_equal(m.delay_samples, 1);
    assert_float_equal(m.f_rel_lo, -0.1, 1e-12);
    assert_float_equal(m.zeta_rel_lo, -0.3, 1e-12);
    /* a relative box given for every axis follows each axis' own nominal values */
    fesla_model s = parse_ok("{\"axes\":{\"z\":{\"f_hz\":80,\"zeta\":0.5}},"
                             "\"uncertainty\":{\"f_rel\":[-0.05,0.05],\"zeta_rel\":[0,0]}}");
    assert_float_equal(s.box[2].f_hz[0], 76, 1e-9);
    assert_float_equal(s.box[2].zeta[0], 0.5, 1e-12);
    assert_float_equal(s.box[0].f_hz[1], 105, 1e-9);
}

/* An identified stage: its own box per axis, a gain, a delay that is not a whole sample. */
static void test_box_per_axis(void **st)
{
    (void)st;
    fesla_model m = parse_ok(
        "{\"name\":\"stage-17\",\"delay_us\":47,"
        "\"uncertainty\":{\"f_rel\":[-0.02,0.02],\"zeta_rel\":[-0.1,0.1],\"gain_rel\":[-0.005,0.005],"
        "\"delay_us\":[-10,10]},"
        "\"axes\":{\"x\":{\"f_hz\":96.5,\"zeta\":0.27,\"gain\":0.998},"
        "\"y\":{\"f_hz\":103,\"box\":{\"f_hz\":[101,104.5]}},"
        "\"z\":{\"f_hz\":141,\"delay_us\":52.5,\"box\":{\"zeta\":[0.2,0.35],\"delay_us\":[45,60]}}},"
        "\"identified\":{\"date\":\"2025-05-01T12:00:00Z\",\"stage\":\"E-727 SN 118012345\","
        "\"method\":\"chirp 5-400 Hz\",\"validation_rms_um\":[0.004,0.005,0.007],"
        "\"ci\":{\"x\":{\"f_hz\":[96.2,96.8]}},\"duration_s\":4.5}}");
    assert_float_equal(m.axis[0].delay_s, 47e-6, 1e-18);
    assert_float_equal(m.box[0].delay_s[0], 37e-6, 1e-15);
    assert_float_equal(m.box[0].delay_s[1], 57e-6, 1e-15);
    assert_float_equal(m.box[0].f_hz[0], 96.5 * 0.98, 1e-9);
    assert_float_equal(m.box[0].gain[1], 0.998 * 1.005, 1e-12);
    assert_float_equal(m.box[1].f_hz[0], 101, 0);          /* its own box */
    assert_float_equal(m.box[1].zeta[0], 0.3 * 0.9, 1e-12); /* the rest from uncertainty */
    assert_float_equal(m.axis[2].delay_s, 52.5e-6, 1e-18);
    assert_float_equal(m.box[2].delay_s[1], 60e-6, 1e-15);
    assert_true(m.identified.present);
    assert_string_equal(m.identified.stage, "E-727 SN 118012345");
    assert_float_equal(m.identified.ci[0].f_hz[1], 96.8, 0);
    assert_float_equal(m.identified.validation_rms_um[2], 0.007, 0);
    fesla_error e;
    assert_int_equal(fesla_model_check(&m, &e), 0);
}

static void test_bad_models_name_the_field(void **st)
{
    (void)st;
    const char *bad[][2] = {
        {"{\"axes\":{\"x\":{\"f_hz\":-1}}}", "axes.x.f_hz"},
        {"{\"axes\":{\"w\":{\"f_hz\":100}}}", "axes.w"},
        {"{\"axes\":{\"y\":{\"gain\":7}}}", "axes.y.gain"},
        {"{\"axes\":{\"y\":{\"box\":{\"f_hz\":[110,90]}}}}", "axes.y.box.f_hz"},
        {"{\"axes\":{\"y\":{\"box\":{\"f_hz\":[101,120]}}}}", "axes.y.box.f_hz"}, /* misses 100 */
        {"{\"axes\":{\"z\":{\"box\":{\"delay_us\":[-5,60]}}}}", "axes.z.box.delay_us"},
        {"{\"axes\":{\"z\":{\"box\":{\"colour\":[1,2]}}}}", "axes.z.box.colour"},
        {"{\"limits\":{\"v_um_s\":\"fast\"}}", "limits.v_um_s"},
        {"{\"uncertainty\":{\"f_rel\":[0.1,-0.1]}}", "uncertainty.f_rel"},
        {"{\"uncertainty\":{\"gain_rel\":[0.01,0.02]}}", "uncertainty.gain_rel"},
        {"{\"delay_samples\":1.5}", "delay_samples"},
        {"{\"delay_samples\":1,\"delay_us\":50}", "delay_us"},
        {"{\"identified\":{\"date\":5}}", "identified.date"},
        {"{\"identified\":{\"validation_rms_um\":[1,2]}}", "identified.validation_rms_um"},
        {"{\"identified\":{\"ci\":{\"x\":{\"zeta\":[0.3]}}}}", "identified.ci.x.zeta"},
        {"{\"colour\":1}", "colour"},
        {"[1,2]", "(model)"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; i++) {
        fesla_model m;
        fesla_error e;
        memset(&e, 0, sizeof e);
        assert_int_equal(fesla_model_parse(&m, bad[i][0], strlen(bad[i][0]), &e), -1);
        if (strcmp(e.field, bad[i][1]))
            fail_msg("%s: field %s, want %s (%s)", bad[i][0], e.field, bad[i][1], e.problem);
        assert_true(e.problem[0] != 0);
    }
    /* a model built in code is checked before it is planned for */
    fesla_model m;
    fesla_model_p545(&m);
    m.box[1].zeta[0] = 0.4;
    fesla_error e;
    assert_int_equal(fesla_model_check(&m, &e), -1);
    assert_string_equal(e.field, "box.y.zeta");
}

static void test_writer_round_trip(void **st)
{
    (void)st;
    fesla_model p;
    fesla_model_p545(&p);
    char *t = fesla_model_to_json(&p);
    assert_non_null(t);
    fesla_model q = parse_ok(t);
    same_model(&p, &q);
    free(t);
    /* everything, identified included */
    fesla_model m = parse_ok(
        "{\"name\":\"id\",\"axes\":{\"x\":{\"f_hz\":96.123456789,\"gain\":1.0021,"
        "\"delay_us\":46.8,\"range_um\":[-1,201]}},\"uncertainty\":{\"delay_us\":[-9.5,11]},"
        "\"identified\":{\"date\":\"2025-05-01T12:00:00Z\",\"stage\":\"s\",\"notes\":\"n\","
        "\"validation_rms_um\":[0.1,0.2,0.3]}}");
    t = fesla_model_to_json(&m);
    q = parse_ok(t);
    same_model(&m, &q);
    assert_string_equal(q.identified.date, m.identified.date);
    assert_string_equal(q.identified.notes, "n");
    assert_float_equal(q.identified.validation_rms_um[1], 0.2, 0);
    free(t);
}

/* Independent reference: RK4 with 200 sub-steps per sample, the delayed input switching on a
 * sub-step boundary (the delay is chosen so it does), the gain applied about x0. */
static double rk4_axis(double f, double zeta, double gain, int delay_sub, const double *u, int n,
                       double dt, double x0, double tau_end, int k_end)
{
    const int S = 200;
    double w = 2 * M_PI * f, h = dt / S, x = x0, v = 0;
    for (int i = 0; i < k_end * S + (int)lround(tau_end / h); i++) {
        int src = (i - delay_sub) / S; /* sample whose command the axis sees on sub-step i */
        double ui = i - delay_sub < 0 ? x0 : u[src < n ? src : n - 1];
        double in = x0 + gain * (ui - x0);
#define ACC(X, V) (w * w * (in - (X)) - 2 * zeta * w * (V))
        double k1x = v, k1v = ACC(x, v);
        double k2x = v + h / 2 * k1v, k2v = ACC(x + h / 2 * k1x, v + h / 2 * k1v);
        double k3x = v + h / 2 * k2v, k3v = ACC(x + h / 2 * k2x, v + h / 2 * k2v);
        double k4x = v + h * k3v, k4v = ACC(x + h * k3x, v + h * k3v);
#undef ACC
        x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
        v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    }
    return x;
}

static void test_stagesim_matches_ode(void **st)
{
    (void)st;
    const double dt = 5e-5;
    fesla_model m;
    fesla_model_p545(&m);
    m.axis[0] = (fesla_axis_model){97, 0.27, 0, 200, 1.013, 37e-6};  /* 0.74 samples */
    m.axis[1] = (fesla_axis_model){104, 0.33, 0, 200, 0.991, 113e-6}; /* 2.26 samples */
    m.axis[2] = (fesla_axis_model){150, 0.3, 0, 200, 1, 0};
    enum { N = 300 };
    double u[N][3], x0[3] = {100, 50, 20};
    for (int i = 0; i < N; i++)
        for (int k = 0; k < 3; k++)
            u[i][k] = x0[k] + (i > 10) * 2.0 + 0.5 * sin(0.07 * i * (k + 1));
    fesla_stagesim s;
    assert_int_equal(fesla_stagesim_init(&s, &m, dt, x0), 0);
    double col[3][N];
    for (int i = 0; i < N; i++)
        for (int k = 0; k < 3; k++)
            col[k][i] = u[i][k];
    for (int i = 0; i < N; i++) {
        if (i % 37 == 5) /* a position inside the sample, before and after the delay's switch */
            for (int q = 0; q < 2; q++) {
                double tau = q ? 0.9 * dt : 0.3 * dt, p[3];
                fesla_stagesim_peek(&s, u[i], tau, p);
                for (int k = 0; k < 3; k++) {
                    double r = rk4_axis(m.axis[k].f_hz, m.axis[k].zeta, m.axis[k].gain,
                                        (int)lround(m.axis[k].delay_s / (dt / 200)), col[k], N,
                                        dt, x0[k], tau, i);
                    assert_float_equal(p[k], r, 1e-8);
                }
            }
        fesla_stagesim_step(&s, u[i]);
    }
}

/* With gain 1 and one whole sample of delay it is the older dynamics plus a one-sample ring. */
static void test_stagesim_matches_dynamics(void **st)
{
    (void)st;
    fesla_model m;
    fesla_model_p545(&m);
    double x0[3] = {100, 100, 100}, x[3][2] = {{100, 0}, {100, 0}, {100, 0}}, prev[3];
    fesla_stagesim s;
    fesla_dynamics d;
    assert_int_equal(fesla_stagesim_init(&s, &m, 5e-5, x0), 0);
    fesla_dynamics_init(&d, &m, 5e-5);
    memcpy(prev, x0, sizeof prev);
    for (int i = 0; i < 500; i++) {
        double u[3] = {100 + (i > 3) * 5.0, 100 - (i > 50) * 2.0, 100 + 0.01 * i};
        fesla_stagesim_step(&s, u);
        fesla_dynamics_step(&d, x, prev);
        memcpy(prev, u, sizeof prev);
        for (int k = 0; k < 3; k++)
            assert_float_equal(s.x[k][0], x[k][0], 1e-10);
    }
}

static void test_box_points(void **st)
{
    (void)st;
    fesla_model m;
    fesla_model_p545(&m);
    double lo[3][4] = {{0, 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 0}};
    double mix[3][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0.5, 0.5, 0, 0}};
    fesla_model a = fesla_model_box_point(&m, lo), b = fesla_model_box_point(&m, mix);
    assert_float_equal(a.axis[0].f_hz, 90, 1e-9);
    assert_float_equal(a.axis[2].zeta, 0.21, 1e-12);
    assert_float_equal(b.axis[0].f_hz, 110, 1e-9);
    assert_float_equal(b.axis[1].zeta, 0.3, 1e-12);
    assert_float_equal(b.axis[2].f_hz, 150, 1e-9);
    fesla_error e;
    assert_int_equal(fesla_model_check(&a, &e), 0); /* the box stays, the centre moves */
    fesla_model p = fesla_model_perturbed(&m, 0.9, 0.7);
    assert_float_equal(p.axis[0].f_hz, 90, 1e-9);
    assert_float_equal(p.box[0].f_hz[0], 81, 1e-9);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_old_format),
        cmocka_unit_test(test_box_per_axis),
        cmocka_unit_test(test_bad_models_name_the_field),
        cmocka_unit_test(test_writer_round_trip),
        cmocka_unit_test(test_stagesim_matches_ode),
        cmocka_unit_test(test_stagesim_matches_dynamics),
        cmocka_unit_test(test_box_points),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
