/* test-delivery — the daemon's account of what a cut delivered, and the frames it maps.
 *
 * The pulse rule (gate a delay back, shutter open, picker not yet stopped) counted exactly
 * on synthetic traces; the reconstruction fed a plan's own predicted motion agrees with the
 * planner's independent evaluator pulse for pulse; calibration maps invert each other and
 * pixel anchors move the stage the right way for rotated and mirrored cameras.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "calibration.h"
#include "delivery.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double ANCHOR[3] = {100, 100, 100};

static struct calibration identity(void)
{
    struct calibration_cfg cfg = {0};
    snprintf(cfg.axis_signs, sizeof cfg.axis_signs, "1, 1, 1");
    struct calibration cal;
    calibration_init(&cal, &cfg, 0.25, 512, 512);
    return cal;
}

static fesla_pattern *plane(void)
{
    const char *js = "{\"type\":\"plane\",\"normal\":[0,0,1],\"up\":[0,1,0],\"width\":40,\"height\":40}";
    fesla_error e;
    fesla_pattern *p = fesla_pattern_parse(js, strlen(js), &e);
    assert_non_null(p);
    return p;
}

/* n samples sitting on the plane (stage = anchor - p), gate line on in [on_a, on_b). */
static int64_t run(const struct delivery_rules *r, size_t n, size_t on_a, size_t on_b)
{
    struct calibration cal = identity();
    fesla_pattern *pat = plane();
    struct delivery d;
    assert_int_equal(delivery_init(&d, r, pat, &cal, ANCHOR, 0), 0);
    struct fesla_trace_sample *s = calloc(n, sizeof *s);
    for (size_t i = 0; i < n; i++) {
        s[i].n = (int64_t)i;
        s[i].act_um[0] = 100 - 0.001 * i; /* 20 um/s along x, on the plane */
        s[i].act_um[1] = s[i].act_um[2] = 100;
        s[i].lines = i >= on_a && i < on_b ? FESLA_LINE_GATE : 0;
    }
    for (size_t i = 0; i < n; i += 37) /* in uneven chunks, as a recorder delivers them */
        assert_int_equal(delivery_feed(&d, s + i, i + 37 < n ? 37 : n - i), 0);
    delivery_finish(&d);
    fesla_placement_stats st;
    delivery_result(&d, &st);
    assert_true(st.pulses == 0 || st.err_max_um < 1e-9);
    delivery_free(&d);
    free(s);
    fesla_pattern_free(pat);
    return st.pulses;
}

static int64_t expected(double rate, double rep, double delay, size_t a, size_t b, double t_lo,
                        double t_hi)
{
    int64_t k = 0;
    for (int i = 0; i < 100000; i++) {
        double t = i / rep;
        long g = (long)floor((t - delay) * rate + 1e-9);
        k += g >= (long)a && g < (long)b && t >= t_lo && t < t_hi;
    }
    return k;
}

static void test_pulse_rule(void **st)
{
    (void)st;
    struct delivery_rules r = {20000, 16000, 5e-6, 1.5e-3, 1.5e-3, 0, -1, 1e30, 1e30};
    assert_int_equal(run(&r, 2000, 500, 1300), expected(20000, 16000, 5e-6, 500, 1300, 0, 1e30));
    /* the shutter opens at 30 ms (fully open 1.5 ms later): earlier pulses are blocked */
    /* (times off the pulse grid: a tie would test float rounding, not the rule) */
    r.shutter_open_at_s = 0.03003;
    assert_int_equal(run(&r, 2000, 500, 1300),
                     expected(20000, 16000, 5e-6, 500, 1300, 0.03153, 1e30));
    /* closed at 50 ms: pulses until the blade is shut */
    r.shutter_open_at_s = -1;
    r.shutter_close_at_s = 0.05003;
    assert_int_equal(run(&r, 2000, 500, 1300),
                     expected(20000, 16000, 5e-6, 500, 1300, 0, 0.05153));
    /* the picker made safe at 40 ms: nothing from 40 ms + its delay on */
    r.shutter_close_at_s = 1e30;
    r.stop_at_s = 0.04003;
    assert_int_equal(run(&r, 2000, 500, 1300),
                     expected(20000, 16000, 5e-6, 500, 1300, 0, 0.04003 + 5e-6));
    /* a shutter on the wave's line instead: nothing without the line */
    r.stop_at_s = 1e30;
    r.shutter_line = 1;
    assert_int_equal(run(&r, 2000, 500, 1300), 0);
}

static void test_prediction_matches_planner(void **st)
{
    (void)st;
    const char *files[] = {"arc_front_Tm.json", "plane_keep_out.json", "cup_open_transverse.json"};
    for (int f = 0; f < 3; f++) {
        char path[512];
        snprintf(path, sizeof path, "%s/%s", getenv("FESLA_EXAMPLES"), files[f]);
        FILE *fp = fopen(path, "rb");
        assert_non_null(fp);
        char text[4096];
        size_t len = fread(text, 1, sizeof text - 1, fp);
        fclose(fp);
        text[len] = 0;
        fesla_error e;
        fesla_pattern *pat = fesla_pattern_parse(text, len, &e);
        fesla_model m;
        fesla_model_p545(&m);
        fesla_plan *plan = fesla_plan_create(pat, &m, NULL, &e);
        assert_non_null(plan);
        fesla_summary want;
        assert_int_equal(fesla_plan_evaluate(plan, NULL, 0, &want, &e), 0);
        struct calibration cal = identity();
        struct delivery_rules r = {20000, 16000, 5e-6, 1.5e-3, 1.5e-3, 1, -1, 1e30, 1e30};
        struct delivery d;
        assert_int_equal(delivery_init(&d, &r, pat, &cal, ANCHOR, 1), 0);
        fesla_sample s[512];
        size_t got;
        while ((got = fesla_plan_read(plan, s, 512)) > 0) {
            struct fesla_trace_sample t[512];
            for (size_t i = 0; i < got; i++) {
                t[i].n = s[i].n;
                calibration_to_stage(&cal, ANCHOR, s[i].act, t[i].act_um);
                calibration_to_stage(&cal, ANCHOR, s[i].cmd, t[i].cmd_um);
                t[i].lines = (s[i].gate ? FESLA_LINE_GATE : 0) | (s[i].shutter ? FESLA_LINE_SHUTTER : 0);
            }
            assert_int_equal(delivery_feed(&d, t, got), 0);
        }
        delivery_finish(&d);
        fesla_placement_stats got_st;
        delivery_result(&d, &got_st);
        printf("%s: planner %lld pulses p99 %.4f cov %.4f; reconstruction %lld p99 %.4f cov %.4f\n",
               files[f], (long long)want.pulses, want.err_p99_um, want.coverage,
               (long long)got_st.pulses, got_st.err_p99_um, got_st.coverage);
        assert_int_equal(got_st.pulses, want.pulses);
        assert_true(fabs(got_st.err_p99_um - want.err_p99_um) <= 0.002);
        assert_true(got_st.coverage >= 0.999);
        delivery_free(&d);
        fesla_plan_free(plan);
        fesla_pattern_free(pat);
    }
}

static void test_calibration_maps(void **st)
{
    (void)st;
    struct calibration_cfg cfg = {0};
    snprintf(cfg.axis_signs, sizeof cfg.axis_signs, "1, -1, -1");
    cfg.embryo_angle_deg = 30;
    cfg.image_angle_deg = 90;
    cfg.image_flip = 1; /* x mirrored */
    snprintf(cfg.focus_pixel, sizeof cfg.focus_pixel, "300, 200");
    struct calibration cal;
    calibration_init(&cal, &cfg, 0.5, 512, 512);
    assert_float_equal(cal.um_per_pixel, 0.5, 0);
    assert_float_equal(cal.focus_px[0], 300, 0);
    double p[3] = {1.5, -2, 3}, s[3], q[3];
    calibration_to_stage(&cal, ANCHOR, p, s);
    calibration_to_sample(&cal, ANCHOR, s, q);
    for (int k = 0; k < 3; k++)
        assert_float_equal(q[k], p[k], 1e-12);
    /* the sample x axis is 30 degrees from stage x; z is flipped */
    assert_float_equal(s[2], 100 + 3, 1e-12);
    assert_float_equal(100 - s[0], 1.5 * cos(M_PI / 6) - (-2) * sin(M_PI / 6), 1e-12);
    /* image u (mirrored, then turned 90 degrees) runs along stage -y: a feature 10 px to the
     * right of the focus is brought to it by moving the stage +y by 5 um */
    double now[3] = {100, 100, 100}, a[3];
    calibration_pixel_anchor(&cal, now, 310, 200, a);
    assert_float_equal(a[0], 100, 1e-12);
    assert_float_equal(a[1], 105, 1e-12);
    assert_float_equal(a[2], 100, 0);
    /* defaults: the sensor's centre and the camera's pixel */
    struct calibration_cfg def = {0};
    snprintf(def.axis_signs, sizeof def.axis_signs, "1, 1, 1");
    calibration_init(&cal, &def, 0.267, 512, 256);
    assert_float_equal(cal.focus_px[0], 256, 0);
    assert_float_equal(cal.focus_px[1], 128, 0);
    assert_float_equal(cal.um_per_pixel, 0.267, 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pulse_rule),
        cmocka_unit_test(test_prediction_matches_planner),
        cmocka_unit_test(test_calibration_maps),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
