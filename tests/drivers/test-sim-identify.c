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

#include "identtest.h"
#include "simtest.h"

struct stage_truth {
    const char *world;
    double f[3], zeta[3], gain[3], delay_us[3];
};

static struct fesla_stage *make(const struct stage_truth *T)
{
    if (T->f[0] == 0) /* the default stage: nothing passed */
        return sim_device(FESLA_KIND_STAGE, T->world, NULL);
    char opt[12][64];
    for (int k = 0; k < 3; k++) {
        snprintf(opt[4 * k], 64, "f_%c_hz=%g", "xyz"[k], T->f[k]);
        snprintf(opt[4 * k + 1], 64, "zeta_%c=%g", "xyz"[k], T->zeta[k]);
        snprintf(opt[4 * k + 2], 64, "gain_%c=%g", "xyz"[k], T->gain[k]);
        snprintf(opt[4 * k + 3], 64, "delay_%c_us=%g", "xyz"[k], T->delay_us[k]);
    }
    return sim_device(FESLA_KIND_STAGE, T->world, opt[0], opt[1], opt[2], opt[3], opt[4], opt[5], opt[6],
                      opt[7], opt[8], opt[9], opt[10], opt[11], NULL);
}

static void identify(const struct stage_truth *T, int kind, const double truth[3][4], fesla_axis_fit fit[3])
{
    struct fesla_stage *s = make(T);
    double val[3];
    assert_int_equal(identtest_stage(s, kind, fit, val), 0);
    for (int k = 0; k < 3; k++) {
        assert_true(identtest_meets(T->world, k, &fit[k], val[k], truth[k]));
        assert_true(val[k] < 0.005); /* 1 nm of sensor noise, and what the model cannot see */
    }
    s->ops->destroy(s);
}

static void test_default_stage(void **st)
{
    (void)st;
    /* the documented default (docs/drivers.md), which the test does not pass to the driver */
    struct stage_truth T = {"identify-default", {0}, {0}, {0}, {0}};
    const double truth[3][4] = {{96, 0.26, 1, 50e-6}, {98, 0.25, 1, 50e-6}, {144, 0.27, 1, 50e-6}};
    fesla_axis_fit fit[3];
    identify(&T, FESLA_EXCITE_CHIRP, truth, fit);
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
    identify(&T, FESLA_EXCITE_MULTISINE, truth, fit);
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
