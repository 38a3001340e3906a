/* test-aravis — the aravis camera driver, through the loader, against Debian's
 * arv-fake-gv-camera-0.8 on 127.0.0.1: a real GigE Vision peer (GVCP control, GVSP stream over
 * UDP), so the driver's whole path runs — discovery by address, features, stream, buffers.
 *
 * Checked: the sensor it reports; that ROI and binning give frames of the binned size; the
 * exposure as taken; frame ids contiguous from 0 and unwrapped across the 16-bit GVSP wrap (the
 * fake camera starts its ids near 65000, so 700 frames cross it) and device times a frame interval apart (on the clock);
 * software trigger gives one frame per trigger and none without; bad settings named; and a
 * camera that vanishes becomes FESLA_E_LOST rather than a hang. The fake sensor's ramp does not
 * depend on the offset, so the ROI's position is not checked from the pixels.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "devtest.h"

#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

static pid_t fake = -1;

static void start_fake(void)
{
    fflush(stdout);
    fake = fork();
    if (fake == 0) {
        freopen("/dev/null", "w", stdout);
        execl(getenv("ARV_FAKE"), getenv("ARV_FAKE"), "-i", "127.0.0.1", (char *)NULL);
        _exit(127);
    }
    sleep_ms(500);
}

static void stop_fake(void)
{
    if (fake > 0) {
        kill(fake, SIGKILL);
        waitpid(fake, NULL, 0);
    }
    fake = -1;
}

static struct fesla_camera *camera(int *rc, struct fesla_derr *e)
{
    void *dev = NULL;
    /* the fake camera may take a moment to answer discovery */
    for (int i = 0; i < 20; i++) {
        dev = devtest_create("aravis", FESLA_KIND_CAMERA, rc, e, "device=127.0.0.1", "pixel_um=0.2", NULL);
        if (*rc != FESLA_E_LOST)
            break;
        sleep_ms(250);
    }
    return dev;
}

static int setup(void **x)
{
    (void)x;
    start_fake();
    return 0;
}

static int teardown(void **x)
{
    (void)x;
    stop_fake();
    return 0;
}

static uint16_t frame_px[2048 * 2048];

static void test_info_and_roi_binning(void **x)
{
    (void)x;
    int rc;
    struct fesla_derr e;
    struct fesla_camera *c = camera(&rc, &e);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_camera_info info;
    assert_int_equal(c->ops->info(c, &info, &e), FESLA_OK);
    assert_int_equal(info.sensor_width, 2048);
    assert_int_equal(info.sensor_height, 2048);
    assert_true(fabs(info.pixel_um - 0.2) < 1e-12);
    assert_true(info.max_em_gain > 3); /* Gain 0..10 dB: a factor of 3.16 */

    /* the full sensor first: the reference the ROI must be a window of */
    struct fesla_camera_settings s = {0.005, 0.02, {0, 0, 2048, 2048}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_OK);
    assert_int_equal(c->ops->start(c, 1, &e), FESLA_OK);
    struct fesla_frame f = {.pixels = frame_px, .capacity = 2048 * 2048};
    assert_int_equal(c->ops->read_frame(c, &f, 3000, &e), FESLA_OK);
    assert_int_equal(f.width, 2048);
    assert_int_equal(f.height, 2048);
    assert_int_equal(c->ops->stop(c, &e), FESLA_OK);
    int varying = 0;
    for (int i = 1; i < 2048; i++)
        varying += frame_px[i] != frame_px[i - 1];
    assert_true(varying > 0); /* a pattern, not a blank */

    s = (struct fesla_camera_settings){0.004, 0.02, {256, 128, 512, 256}, 2, 2.0, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_OK);
    assert_int_equal(c->ops->start(c, 10, &e), FESLA_OK);
    int64_t t_begin = now_ns();
    double t_prev = -1;
    for (int k = 0; k < 10; k++) {
        f = (struct fesla_frame){.pixels = frame_px, .capacity = 2048 * 2048};
        rc = c->ops->read_frame(c, &f, 3000, &e);
        assert_int_equal(rc, FESLA_OK);
        assert_int_equal(f.width, 256);
        assert_int_equal(f.height, 128);
        assert_int_equal((int)f.index, k);
        assert_true(fabs(f.exposure_s - 0.004) < 1e-4);
        assert_true(f.t_camera_s > t_prev);
        t_prev = f.t_camera_s;
        assert_true(f.t_start_ns <= now_ns() && f.t_start_ns > t_begin - 1000000000LL);
    }
    /* ten frames 20 ms apart on the device clock: 180 ms from the first to the last, give or take
     * what a loaded machine does to the fake camera's timer */
    assert_true(t_prev > 0.12 && t_prev < 0.5);
    assert_int_equal(c->ops->read_frame(c, &f, 100, &e), FESLA_E_STATE); /* all 10 delivered */
    assert_int_equal(c->ops->stop(c, &e), FESLA_OK);
    c->ops->destroy(c);
}

static void test_frame_ids_cross_the_wrap(void **x)
{
    (void)x;
    int rc;
    struct fesla_derr e;
    struct fesla_camera *c = camera(&rc, &e);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_camera_settings s = {0.001, 0.004, {0, 0, 64, 64}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_OK);
    assert_int_equal(c->ops->start(c, 700, &e), FESLA_OK);
    int64_t last = -1;
    int reads = 0;
    for (;;) {
        struct fesla_frame f = {.pixels = frame_px, .capacity = 2048 * 2048};
        rc = c->ops->read_frame(c, &f, 3000, &e);
        if (rc == FESLA_E_STATE)
            break; /* all delivered */
        assert_true(rc == FESLA_OK || rc == FESLA_E_OVERRUN); /* a busy machine may drop */
        /* a wrap taken for a restart or a jump of 65535 would show here */
        assert_true((int64_t)f.index > last && (int64_t)f.index - last < 100);
        last = (int64_t)f.index;
        reads++;
    }
    assert_int_equal(reads, 700);
    assert_true(last >= 699);
    c->ops->destroy(c);
}

static void test_software_trigger(void **x)
{
    (void)x;
    int rc;
    struct fesla_derr e;
    struct fesla_camera *c = camera(&rc, &e);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_camera_settings s = {0.002, 0, {0, 0, 128, 128}, 1, 1, FESLA_TRIGGER_SOFTWARE};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_OK);
    assert_int_equal(c->ops->trigger(c, &e), FESLA_E_STATE); /* not acquiring */
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    struct fesla_frame f = {.pixels = frame_px, .capacity = 2048 * 2048};
    assert_int_equal(c->ops->read_frame(c, &f, 300, &e), FESLA_E_TIMEOUT); /* no trigger, no frame */
    for (int k = 0; k < 3; k++) {
        assert_int_equal(c->ops->trigger(c, &e), FESLA_OK);
        rc = c->ops->read_frame(c, &f, 3000, &e);
        assert_int_equal(rc, FESLA_OK);
        assert_int_equal((int)f.index, k);
        assert_int_equal(f.width, 128);
    }
    assert_int_equal(c->ops->read_frame(c, &f, 300, &e), FESLA_E_TIMEOUT);
    c->ops->safe(c);
    c->ops->safe(c); /* idempotent */
    c->ops->destroy(c);
}

static void test_bad_settings_are_named(void **x)
{
    (void)x;
    int rc;
    struct fesla_derr e;
    struct fesla_camera *c = camera(&rc, &e);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_camera_settings s = {0.01, 0.02, {2000, 0, 512, 512}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "roi"));
    s = (struct fesla_camera_settings){0.01, 0.02, {0, 0, 512, 512}, 64, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "binning"));
    s = (struct fesla_camera_settings){0.01, 0.02, {0, 0, 512, 512}, 1, 1000, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "em_gain"));
    s = (struct fesla_camera_settings){0.01, 0.005, {0, 0, 512, 512}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "interval_s"));
    s = (struct fesla_camera_settings){1e-9, 0.02, {0, 0, 512, 512}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "exposure_s"));
    /* a buffer too small for the frame: refused, not overrun */
    s = (struct fesla_camera_settings){0.002, 0.02, {0, 0, 256, 256}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_OK);
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    struct fesla_frame f = {.pixels = frame_px, .capacity = 100};
    assert_int_equal(c->ops->read_frame(c, &f, 3000, &e), FESLA_E_INVALID);
    c->ops->destroy(c);
}

static void test_vanished_camera_is_lost(void **x)
{
    (void)x;
    int rc;
    struct fesla_derr e;
    struct fesla_camera *c = camera(&rc, &e);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_camera_settings s = {0.002, 0.02, {0, 0, 256, 256}, 1, 1, FESLA_TRIGGER_INTERNAL};
    assert_int_equal(c->ops->configure(c, &s, &e), FESLA_OK);
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    struct fesla_frame f = {.pixels = frame_px, .capacity = 2048 * 2048};
    assert_int_equal(c->ops->read_frame(c, &f, 3000, &e), FESLA_OK);
    stop_fake();
    int64_t t0 = now_ns();
    do
        rc = c->ops->read_frame(c, &f, 200, &e);
    while ((rc == FESLA_OK || rc == FESLA_E_TIMEOUT || rc == FESLA_E_OVERRUN) && now_ns() - t0 < 30000000000LL);
    assert_int_equal(rc, FESLA_E_LOST);
    assert_non_null(strstr(e.message, "camera"));
    printf("# lost after %.2f s\n", (now_ns() - t0) * 1e-9);
    c->ops->safe(c);
    c->ops->destroy(c);
    start_fake(); /* for whatever runs next */
}

int main(void)
{
    signal(SIGPIPE, SIG_IGN);
    if (!fesla_loader_find(devtest_loader(), "aravis")) {
        fprintf(stderr, "no aravis module in FESLA_PLUGIN_DIR\n");
        return 1;
    }
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_info_and_roi_binning),
        cmocka_unit_test(test_frame_ids_cross_the_wrap),
        cmocka_unit_test(test_software_trigger),
        cmocka_unit_test(test_bad_settings_are_named),
        cmocka_unit_test(test_vanished_camera_is_lost),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
