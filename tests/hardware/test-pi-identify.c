/* test-pi-identify — identifying an E-727's stage through pi-gcs, against gcs-emu.
 *
 * The same identification as stage.identify (patterns/fesla-identify.h): per axis a wave
 * uploaded with WAV, run with WGO, and the data recorder's commanded and actual position read
 * back with DRR?. The emulator's true stage is set on its command line (--stage, the sim
 * stage's keys); the driver and the fit never see it. Issue 12's targets must hold: f within
 * 1 %, zeta within 5 %, delay within 10 us, and the validation signal predicted within a few
 * nanometres of the sensor noise.
 */
#include "emu-proc.h"
#include "identtest.h"

#include <math.h>

static void emu_start(struct emu *m, ...)
{
    va_list ap;
    va_start(ap, m);
    emu_vstart(m, "GCS_EMU", ap);
    va_end(ap);
}

static void identify(const char *truth_opts, const double truth[3][4])
{
    struct emu m;
    emu_start(&m, "--pty", "--stage", truth_opts, NULL);
    char link[160];
    snprintf(link, sizeof link, "device=%s", m.where);
    int rc;
    struct fesla_derr e;
    struct fesla_stage *s = devtest_create("pi-gcs", FESLA_KIND_STAGE, &rc, &e, "transport=serial", link,
                                           "timeout_ms=500", NULL);
    if (!s)
        fail_msg("pi-gcs: %s", e.message);
    fesla_axis_fit fit[3];
    double val[3];
    assert_int_equal(identtest_stage(s, FESLA_EXCITE_CHIRP, fit, val), 0);
    for (int k = 0; k < 3; k++) {
        assert_true(identtest_meets("e-727", k, &fit[k], val[k], truth[k]));
        assert_true(val[k] < 0.005);
    }
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_default_emulated_stage(void **x)
{
    (void)x;
    const double truth[3][4] = {{96, 0.26, 1, 50e-6}, {98, 0.25, 1, 50e-6}, {144, 0.27, 1, 50e-6}};
    identify("preset=offset", truth);
}

static void test_another_emulated_stage(void **x)
{
    (void)x;
    const double truth[3][4] = {{88, 0.21, 1.004, 61e-6}, {109, 0.36, 0.996, 44e-6}, {160, 0.22, 1, 58e-6}};
    identify("f_x_hz=88,zeta_x=0.21,gain_x=1.004,delay_x_us=61,f_y_hz=109,zeta_y=0.36,gain_y=0.996,"
             "delay_y_us=44,f_z_hz=160,zeta_z=0.22,delay_z_us=58,coupling_xy=0.01",
             truth);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_default_emulated_stage),
        cmocka_unit_test(test_another_emulated_stage),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
