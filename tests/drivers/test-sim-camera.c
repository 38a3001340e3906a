/* test-sim-camera — frames on time, the noise model in numbers, the specimen, a visible cut.
 *
 * Noise is checked on flat fields against the model documented in drivers/sim/emccd.c:
 * mean = bias + g lambda / c and variance = (ENF^2 g^2 lambda + read^2) / c^2 + 1/12, with
 * ENF^2 = 2 under EM gain and 1 without. Timestamps are simulated, so they are checked
 * exactly; delivery is checked against the clock with loaded-machine tolerances.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>

#include <cmocka.h>

#include "simtest.h"

#define DEV(kind, world, ...) sim_device(kind, world, ##__VA_ARGS__, NULL)
#define CAMERA(world, ...) ((struct fesla_camera *)DEV(FESLA_KIND_CAMERA, world, ##__VA_ARGS__))

static uint16_t buf[512 * 512];

static int grab(struct fesla_camera *c, struct fesla_frame *f, int timeout)
{
    struct fesla_derr e;
    memset(f, 0, sizeof *f);
    f->pixels = buf;
    f->capacity = sizeof buf / sizeof *buf;
    return c->ops->read_frame(c, f, timeout, &e);
}

static void configure(struct fesla_camera *c, double exp_s, double int_s, int x, int y, int w, int h,
                      int bin, double gain, int trig)
{
    struct fesla_camera_settings s = {exp_s, int_s, {x, y, w, h}, bin, gain, trig};
    struct fesla_derr e;
    if (c->ops->configure(c, &s, &e))
        fail_msg("configure: %s", e.message);
}

static void test_frames_on_time(void **st)
{
    (void)st;
    struct fesla_camera *c = CAMERA("cam-time", "specimen=dark");
    struct fesla_derr e;
    /* 50 frames/s needs a ROI: a full frame takes 32 ms to read out */
    configure(c, 0.005, 0.020, 0, 192, 512, 128, 1, 100, FESLA_TRIGGER_INTERNAL);
    int64_t t0 = now_ns();
    assert_int_equal(c->ops->start(c, 10, &e), FESLA_OK);
    struct fesla_frame f;
    int64_t first = 0;
    for (int k = 0; k < 10; k++) {
        assert_int_equal(grab(c, &f, 2000), FESLA_OK);
        assert_int_equal(f.index, (uint64_t)k);
        assert_int_equal(f.width, 512);
        if (k == 0)
            first = f.t_start_ns;
        /* exposure k starts exactly k intervals after the first */
        assert_true(llabs(f.t_start_ns - first - (int64_t)k * 20000000) <= 1);
        assert_float_equal(f.t_camera_s, k * 0.020, 2e-3);
        /* and is delivered after it ended (exposure plus a ROI-proportional readout) */
        assert_true(now_ns() >= f.t_start_ns + 5000000);
    }
    double took = (now_ns() - t0) * 1e-9;
    printf("10 frames at 20 ms: %.3f s\n", took);
    assert_true(took >= 0.18 && took < 1.0);
    assert_int_equal(grab(c, &f, 50), FESLA_E_STATE); /* the acquisition is over */
    c->ops->destroy(c);
}

static void test_roi_binning_and_errors(void **st)
{
    (void)st;
    struct fesla_camera *c = CAMERA("cam-roi");
    struct fesla_derr e;
    configure(c, 0.002, 0.010, 100, 50, 128, 64, 2, 50, FESLA_TRIGGER_INTERNAL);
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK); /* until stopped: still acquiring below */
    struct fesla_frame f;
    assert_int_equal(grab(c, &f, 2000), FESLA_OK);
    assert_int_equal(f.width, 64);
    assert_int_equal(f.height, 32);
    assert_int_equal(c->ops->configure(c, &(struct fesla_camera_settings){0.01, 0.05, {0, 0, 512, 512}, 1, 1, 0}, &e),
                     FESLA_E_BUSY);
    c->ops->stop(c, &e);
    struct fesla_camera_settings bad[] = {
        {0.01, 0.02, {400, 0, 200, 100}, 1, 10, 0},  /* roi off the sensor */
        {0.01, 0.02, {0, 0, 128, 128}, 3, 10, 0},    /* binning */
        {0.01, 0.02, {0, 0, 128, 128}, 1, 5000, 0},  /* em gain */
        {0.05, 0.02, {0, 0, 128, 128}, 1, 10, 0},    /* interval shorter than the exposure */
        {0, 0.02, {0, 0, 128, 128}, 1, 10, 0},       /* exposure */
    };
    const char *field[] = {"roi", "binning", "em_gain", "interval_s", "exposure_s"};
    for (int i = 0; i < 5; i++) {
        assert_int_equal(c->ops->configure(c, &bad[i], &e), FESLA_E_INVALID);
        char want[64];
        snprintf(want, sizeof want, "camera: %s: ", field[i]);
        assert_non_null(strstr(e.message, want));
    }
    c->ops->destroy(c);
}

/* mean and variance of a flat field against the documented model */
static void flat_stats(double rate, double gain, double *mean, double *var, double *want_m,
                       double *want_v)
{
    char r[64], g[64], w[64];
    snprintf(r, sizeof r, "flat_rate=%g", rate);
    snprintf(g, sizeof g, "em_gain=%g", gain);
    snprintf(w, sizeof w, "cam-flat-%g-%g", rate, gain);
    struct fesla_camera *c = CAMERA(w, "specimen=flat", r, g, "read_noise_e=40", "e_per_adu=12",
                                    "bias_adu=100", "cic=0.005", "qe=0.9");
    struct fesla_derr e;
    configure(c, 0.05, 0.05, 0, 0, 512, 512, 1, gain, FESLA_TRIGGER_INTERNAL);
    assert_int_equal(c->ops->start(c, 2, &e), FESLA_OK);
    struct fesla_frame f;
    double s1 = 0, s2 = 0;
    size_t n = 0;
    for (int k = 0; k < 2; k++) {
        assert_true(grab(c, &f, 3000) == FESLA_OK);
        for (size_t i = 0; i < 512 * 512; i++) {
            s1 += buf[i];
            s2 += (double)buf[i] * buf[i];
        }
        n += 512 * 512;
    }
    *mean = s1 / n;
    *var = s2 / n - *mean * *mean;
    double lam = 0.9 * rate * 0.05 + 0.005, enf2 = gain > 1 ? 2 : 1;
    *want_m = 100 + gain * lam / 12;
    *want_v = (enf2 * gain * gain * lam + 40 * 40) / (12.0 * 12) + 1.0 / 12;
    c->ops->destroy(c);
}

static void test_noise_statistics(void **st)
{
    (void)st;
    double cases[][2] = {{0, 1}, {0, 300}, {20, 300}, {200, 300}, {2000, 100}, {4000, 1}, {100, 30}};
    for (size_t i = 0; i < sizeof cases / sizeof *cases; i++) {
        double m, v, wm, wv;
        flat_stats(cases[i][0], cases[i][1], &m, &v, &wm, &wv);
        printf("flat %5g ph/s, gain %3g: mean %9.2f (model %9.2f)  var %11.1f (model %11.1f)\n",
               cases[i][0], cases[i][1], m, wm, v, wv);
        if (fabs(m - wm) > 0.01 * wm + 0.3 || fabs(v - wv) > 0.06 * wv)
            fail_msg("noise off its model: mean %g vs %g, variance %g vs %g", m, wm, v, wv);
    }
}

static double mean_box(const struct fesla_frame *f, int cx, int cy, int r)
{
    double s = 0;
    int n = 0;
    for (int y = cy - r; y <= cy + r; y++)
        for (int x = cx - r; x <= cx + r; x++)
            if (x >= 0 && y >= 0 && x < f->width && y < f->height) {
                s += buf[(size_t)y * f->width + x];
                n++;
            }
    return s / n;
}

static void test_specimen_and_a_visible_cut(void **st)
{
    (void)st;
    /* one instrument: stage, picker on the stage's gate line, shutter, camera */
    struct fesla_stage *s = DEV(FESLA_KIND_STAGE, "cam-cut", "noise_um=0");
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, "cam-cut");
    struct fesla_shutter *sh = DEV(FESLA_KIND_SHUTTER, "cam-cut", "lease_ms=0");
    struct fesla_camera *c = CAMERA("cam-cut", "em_gain=30", "specimen=embryo");
    struct fesla_derr e;
    configure(c, 0.02, 0.05, 0, 0, 512, 512, 1, 30, FESLA_TRIGGER_SOFTWARE);
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    struct fesla_frame f;
    assert_int_equal(c->ops->trigger(c, &e), FESLA_OK);
    assert_int_equal(grab(c, &f, 2000), FESLA_OK);
    /* the posterior centrosome sits at the focus (sensor centre); far outside the embryo it
     * is dark slide; astral microtubules make the surroundings brighter than the cytoplasm */
    double centro = mean_box(&f, 256, 256, 1), slide = mean_box(&f, 500, 30, 5);
    double before = mean_box(&f, 256 + 26, 256, 4); /* 7 um posterior of the centrosome */
    printf("centrosome %.0f, slide %.0f, posterior region %.0f ADU\n", centro, slide, before);
    assert_true(centro > 3 * before && before > slide);
    /* a cut: a vertical line 2.5 um posterior of the centrosome, 8 um long, pulsed */
    size_t N = 6000;
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *l = calloc(N, 1);
    for (size_t i = 0; i < N; i++) {
        /* the stage moves the sample: the focus at specimen q means stage = 100 - q */
        double t = i / (double)N, qy = -4 + 8 * t;
        p[i][0] = 100 - 2.5;
        p[i][1] = 100 - qy;
        p[i][2] = 100;
        l[i] = i > 200 && i < N - 200 ? FESLA_LINE_GATE : 0;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, l};
    assert_int_equal(sh->ops->open(sh, 0, &e), FESLA_OK);
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 3000, &e), FESLA_OK);
    sh->ops->close(sh, &e);
    struct fesla_gate_status gs;
    assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
    assert_true(gs.delivered > 3000);
    double home[3] = {100, 100, 100};
    assert_int_equal(s->ops->move(s, home, &e), FESLA_OK);
    sleep_ms(100);
    assert_int_equal(c->ops->trigger(c, &e), FESLA_OK);
    assert_int_equal(grab(c, &f, 2000), FESLA_OK);
    double after = mean_box(&f, 256 + 26, 256, 4), centro2 = mean_box(&f, 256, 256, 1);
    printf("after the cut: posterior region %.0f ADU (was %.0f), centrosome %.0f\n", after, before, centro2);
    /* severed plus ends beyond the cut are gone; the centrosome itself is untouched */
    assert_true(after < before - 0.3 * (before - slide));
    assert_true(centro2 > 0.8 * centro);
    free(p), free(l);
    c->ops->destroy(c), sh->ops->destroy(sh), g->ops->destroy(g), s->ops->destroy(s);
}

static void test_software_trigger(void **st)
{
    (void)st;
    struct fesla_camera *c = CAMERA("cam-sw", "specimen=dark");
    struct fesla_derr e;
    configure(c, 0.005, 0.005, 0, 0, 64, 64, 1, 1, FESLA_TRIGGER_SOFTWARE);
    assert_int_equal(c->ops->trigger(c, &e), FESLA_E_STATE); /* not acquiring */
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    struct fesla_frame f;
    assert_int_equal(grab(c, &f, 100), FESLA_E_TIMEOUT); /* nothing without a trigger */
    int64_t t = now_ns();
    assert_int_equal(c->ops->trigger(c, &e), FESLA_OK);
    assert_int_equal(grab(c, &f, 2000), FESLA_OK);
    assert_true(f.t_start_ns >= t);
    c->ops->safe(c);
    c->ops->safe(c);
    c->ops->destroy(c);
}

static void test_injected_faults(void **st)
{
    (void)st;
    struct fesla_derr e;
    struct fesla_frame f;
    /* every third frame dropped: the frame after the gap says so, and its index shows it */
    struct fesla_camera *c = CAMERA("cam-drop", "specimen=dark", "fault_drop_every=3");
    configure(c, 0.002, 0.010, 0, 0, 64, 64, 1, 1, FESLA_TRIGGER_INTERNAL);
    assert_int_equal(c->ops->start(c, 9, &e), FESLA_OK);
    int rc[6];
    uint64_t idx[6];
    for (int k = 0; k < 6; k++) {
        rc[k] = grab(c, &f, 2000);
        idx[k] = f.index;
    }
    assert_int_equal(rc[0], FESLA_OK);
    assert_int_equal(idx[0], 0);
    assert_int_equal(idx[1], 1);
    assert_int_equal(rc[2], FESLA_E_OVERRUN);
    assert_int_equal(idx[2], 3);
    c->ops->destroy(c);
    /* slow frames: late beyond a short timeout */
    c = CAMERA("cam-slow", "specimen=dark", "fault_slow_ms=300");
    configure(c, 0.002, 0.010, 0, 0, 64, 64, 1, 1, FESLA_TRIGGER_INTERNAL);
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    assert_int_equal(grab(c, &f, 100), FESLA_E_TIMEOUT);
    assert_int_equal(grab(c, &f, 2000), FESLA_OK);
    c->ops->destroy(c);
    /* a host that never reads loses the oldest frames, and hears about it */
    c = CAMERA("cam-overrun", "specimen=dark", "ring=2");
    configure(c, 0.002, 0.005, 0, 0, 64, 64, 1, 1, FESLA_TRIGGER_INTERNAL);
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    sleep_ms(150);
    assert_int_equal(grab(c, &f, 500), FESLA_E_OVERRUN);
    assert_true(f.index > 5);
    c->ops->destroy(c);
    /* lost */
    c = CAMERA("cam-lost", "specimen=dark", "fault_lost_after_s=0.05");
    sleep_ms(80);
    assert_int_equal(c->ops->start(c, 1, &e), FESLA_E_LOST);
    c->ops->destroy(c);
}

/* Issue 14: start/stop/configure/start in a loop. A stop ends the acquisition, not the exposure
 * in flight; configure must not reallocate what that exposure still renders into, and a frame
 * of the stopped acquisition must not arrive in the next one (its size and index would lie). */
static void test_restart_loop(void **st)
{
    (void)st;
    struct fesla_camera *c = CAMERA("cam-loop");
    struct fesla_derr e;
    struct fesla_frame f;
    for (int k = 0; k < 60; k++) {
        int w = k % 2 ? 512 : 256, h = k % 3 ? 512 : 128;
        configure(c, 0.004, 0.035, 0, 0, w, h, 1, 100, FESLA_TRIGGER_INTERNAL);
        assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
        if (k % 4 == 0) { /* read one: it is of this acquisition */
            int rc = grab(c, &f, 3000);
            assert_true(rc == FESLA_OK);
            assert_int_equal(f.width, w);
            assert_int_equal(f.height, h);
            assert_int_equal(f.index, 0);
        } else {
            sleep_ms(k % 3 ? 1 : 7); /* stop while an exposure is being rendered */
        }
        assert_int_equal(c->ops->stop(c, &e), FESLA_OK);
    }
    c->ops->destroy(c);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_frames_on_time),
        cmocka_unit_test(test_roi_binning_and_errors),
        cmocka_unit_test(test_noise_statistics),
        cmocka_unit_test(test_specimen_and_a_visible_cut),
        cmocka_unit_test(test_software_trigger),
        cmocka_unit_test(test_injected_faults),
        cmocka_unit_test(test_restart_loop),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
