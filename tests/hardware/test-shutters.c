/* test-shutters — the uniblitz and sc10 drivers, through the loader, against shutter-emu on a
 * pseudo-terminal: what reaches the wire (the emulator's log of its blades and commands), the
 * state the drivers report, the dead-man lease on the clock, and each fault the emulator can
 * inject (an interlock, a stuck blade, silence, garbage, a vanished port) as a typed error.
 * Blade times are 20 ms so that a descheduled test thread still sees each transition.
 */
#include "emu-proc.h"

/* shutter-emu with args (NULL-terminated) */
static void emu_start(struct emu *m, ...)
{
    va_list ap;
    va_start(ap, m);
    emu_vstart(m, "SHUTTER_EMU", ap);
    va_end(ap);
}

/* module's shutter from "key=value" options (NULL-terminated); rc and e filled */
#define shutter(module, rc, e, ...) \
    ((struct fesla_shutter *)devtest_create(module, FESLA_KIND_SHUTTER, rc, e, __VA_ARGS__))

static int state(struct fesla_shutter *s)
{
    struct fesla_shutter_status st;
    struct fesla_derr e;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    return st.state;
}

static char dev_opt[160];
static const char *device(struct emu *m)
{
    snprintf(dev_opt, sizeof dev_opt, "device=%s", m->where);
    return dev_opt;
}

/* ---- uniblitz ------------------------------------------------------------------------------ */

static void test_uniblitz_bytes_reach_the_right_channel(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--uniblitz", "--model", "d3", "--address", "3", "--blade-ms", "20", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("uniblitz", &rc, &e, device(&m), "address=3", "channel=2",
                                      "open_delay_s=0.02", "close_delay_s=0.02", "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    /* it was told to close at start-up, and nobody knows whether it was open */
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSING);
    sleep_ms(30);
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSED);
    int64_t t0 = now_ns();
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    int a = state(s);
    if (now_ns() - t0 < 15000000)
        assert_int_equal(a, FESLA_SHUTTER_OPENING);
    sleep_ms(60);
    assert_int_equal(state(s), FESLA_SHUTTER_OPEN);
    int64_t opened = logged(&m, "open 2", 0);
    assert_true(opened >= t0 + 19000000); /* the emulator's blade took its 20 ms */
    assert_int_equal(count(&m, "open 1") + count(&m, "open 3"), 0);
    assert_int_equal(s->ops->close(s, &e), FESLA_OK);
    sleep_ms(60);
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSED);
    assert_true(logged(&m, "close 2", 0) > opened);
    assert_int_equal(count(&m, "ignored 0xc1"), 0);
    s->ops->destroy(s);
    /* a driver addressing another unit is ignored by this one */
    s = shutter("uniblitz", &rc, &e, device(&m), "address=2", "channel=1", "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(60);
    assert_int_equal(count(&m, "open 1"), 0);
    assert_true(count(&m, "ignored 0xa0") == 1); /* 128 + 16*2 + 0 */
    s->ops->destroy(s);
    /* "all units" (base 64) and "all channels" (+6) reach every blade */
    s = shutter("uniblitz", &rc, &e, device(&m), "channel=0", "lease_ms=0", NULL);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(60);
    assert_int_equal(count(&m, "open 1"), 1);
    assert_int_equal(count(&m, "open 3"), 1);
    s->ops->destroy(s); /* destroy closes */
    sleep_ms(60);
    assert_int_equal(count(&m, "close 1"), 1);
    emu_stop(&m);
}

static void test_uniblitz_d1_channels(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--uniblitz", "--model", "d1", "--blade-ms", "1", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("uniblitz", &rc, &e, device(&m), "model=vmm-d1", "channel=3", NULL);
    assert_int_equal(rc, FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "channel"));
    assert_non_null(strstr(e.message, "3"));
    s = shutter("uniblitz", &rc, &e, device(&m), "model=vmm-d1", "channel=2", "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(40);
    assert_int_equal(count(&m, "open 2"), 1); /* B: 64 + 4 */
    assert_int_equal(count(&m, "open 1"), 0);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_uniblitz_lease_closes_without_renew(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--uniblitz", "--blade-ms", "1", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("uniblitz", &rc, &e, device(&m), "open_delay_s=0.001",
                                      "close_delay_s=0.001", NULL);
    assert_int_equal(rc, FESLA_OK);
    int64_t t0 = now_ns();
    assert_int_equal(s->ops->open(s, 150, &e), FESLA_OK);
    struct fesla_shutter_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_true(st.lease_end_ns >= t0 + 149000000 && st.lease_end_ns <= now_ns() + 150000000);
    /* renewed, it stays open past the first lease */
    for (int i = 0; i < 4; i++) {
        sleep_ms(60);
        assert_int_equal(s->ops->renew(s, &e), FESLA_OK);
    }
    assert_int_equal(count(&m, "close 1"), 0);
    int64_t last = now_ns();
    sleep_ms(400);
    int64_t closed = logged(&m, "close 1", 0);
    assert_true(closed >= last + 149000000);
    assert_true(closed <= last + 150000000 + 100000000); /* the lease, plus a loaded machine */
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSED);
    assert_int_equal(s->ops->renew(s, &e), FESLA_E_STATE);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_uniblitz_lost_port(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--uniblitz", "--close-after", "0.3", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("uniblitz", &rc, &e, device(&m), "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_shutter_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    waitpid(m.pid, NULL, 0); /* the emulator hangs up and exits */
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_LOST);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_E_LOST);
    assert_non_null(strstr(e.message, m.where));
    s->ops->destroy(s); /* safe() on a dead port must not hang or crash */
    unlink(m.log);
    /* and a port that is not there at all */
    s = shutter("uniblitz", &rc, &e, "device=/dev/fesla-no-such-port", NULL);
    assert_int_equal(rc, FESLA_E_LOST);
    assert_non_null(strstr(e.message, "/dev/fesla-no-such-port"));
}

/* ---- sc10 ---------------------------------------------------------------------------------- */

static void test_sc10_open_close_confirmed(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--sc10", "--blade-ms", "20", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("sc10", &rc, &e, device(&m), "open_delay_s=0.02",
                                      "close_delay_s=0.02", "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(count(&m, "mode 1"), 1);
    assert_int_equal(count(&m, "enable 1"), 0);
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSED);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(60);
    assert_int_equal(state(s), FESLA_SHUTTER_OPEN);
    assert_int_equal(count(&m, "open 1"), 1);
    /* ens toggles: a second open must not close it */
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(60);
    assert_int_equal(count(&m, "enable 1"), 1);
    assert_int_equal(count(&m, "close 1"), 0);
    assert_int_equal(s->ops->close(s, &e), FESLA_OK);
    assert_int_equal(s->ops->close(s, &e), FESLA_OK);
    sleep_ms(60);
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSED);
    assert_int_equal(count(&m, "enable 0"), 1);
    assert_int_equal(count(&m, "close 1"), 1);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_sc10_interlock_and_stuck_blade(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--sc10", "--interlock", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("sc10", &rc, &e, device(&m), "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_E_STATE);
    assert_non_null(strstr(e.message, "interlock"));
    assert_int_equal(count(&m, "enable 1"), 0);
    s->ops->destroy(s);
    emu_stop(&m);

    emu_start(&m, "--sc10", "--stuck", NULL);
    s = shutter("sc10", &rc, &e, device(&m), "open_delay_s=0.005", "lease_ms=0", NULL);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(150);
    struct fesla_shutter_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_int_equal(st.commanded_open, 1);
    assert_int_equal(st.state, FESLA_SHUTTER_CLOSED); /* enabled, yet the sensor says shut */
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_sc10_lease(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--sc10", "--blade-ms", "1", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("sc10", &rc, &e, device(&m), NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(s->ops->open(s, 200, &e), FESLA_OK);
    int64_t opened = now_ns();
    sleep_ms(500);
    int64_t off = logged(&m, "enable 0", 0);
    assert_true(off >= opened + 190000000 && off <= opened + 200000000 + 150000000);
    assert_int_equal(s->ops->renew(s, &e), FESLA_E_STATE);
    assert_int_equal(state(s), FESLA_SHUTTER_CLOSED);
    s->ops->destroy(s);
    emu_stop(&m);
}

/* External gate mode: the blade follows the trigger input only while enabled, so the driver
 * keeps it disabled except between open() and close() (or the lease's end). */
static void test_sc10_external_mode_is_armed_per_cut(void **x)
{
    (void)x;
    struct emu m;
    emu_start(&m, "--sc10", NULL);
    int rc;
    struct fesla_derr e;
    struct fesla_shutter *s = shutter("sc10", &rc, &e, device(&m), "external=true", NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(count(&m, "mode 5"), 1);
    assert_int_equal(count(&m, "enable 1"), 0); /* idle: not connected to the line */
    struct fesla_shutter_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_true(st.external && st.lease_end_ns == 0);
    assert_int_equal(s->ops->open(s, 150, &e), FESLA_OK);
    assert_int_equal(count(&m, "enable 1"), 1);
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_true(st.lease_end_ns > now_ns());
    assert_int_equal(s->ops->close(s, &e), FESLA_OK);
    assert_int_equal(count(&m, "enable 0"), 1);
    assert_int_equal(s->ops->open(s, 150, &e), FESLA_OK); /* the next cut arms it again */
    assert_int_equal(count(&m, "enable 1"), 2);
    sleep_ms(400); /* no renew: the lease disconnects it */
    assert_int_equal(count(&m, "enable 0"), 2);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_sc10_faults_are_typed(void **x)
{
    (void)x;
    struct emu m;
    int rc;
    struct fesla_derr e;
    /* silence after start-up: id?, ens?, mode=1, mode? */
    emu_start(&m, "--sc10", "--hang-after", "4", NULL);
    struct fesla_shutter *s = shutter("sc10", &rc, &e, device(&m), "timeout_ms=100", "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    int64_t t0 = now_ns();
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_E_TIMEOUT);
    assert_true(now_ns() - t0 < 2000000000LL);
    assert_non_null(strstr(e.message, "interlock?"));
    struct fesla_shutter_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_TIMEOUT);
    s->ops->destroy(s);
    emu_stop(&m);
    /* garbage */
    emu_start(&m, "--sc10", "--garble-after", "4", NULL);
    s = shutter("sc10", &rc, &e, device(&m), "timeout_ms=100", "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    rc = s->ops->open(s, 0, &e);
    assert_true(rc == FESLA_E_PROTOCOL || rc == FESLA_E_TIMEOUT);
    assert_int_equal(count(&m, "enable 1"), 0);
    s->ops->destroy(s);
    emu_stop(&m);
    /* the wrong device: a Uniblitz never answers id? */
    emu_start(&m, "--uniblitz", NULL);
    s = shutter("sc10", &rc, &e, device(&m), "timeout_ms=50", NULL);
    assert_int_equal(rc, FESLA_E_TIMEOUT);
    assert_non_null(strstr(e.message, "id?"));
    emu_stop(&m);
    /* a port that goes away */
    emu_start(&m, "--sc10", "--close-after", "0.3", NULL);
    s = shutter("sc10", &rc, &e, device(&m), "lease_ms=0", NULL);
    assert_int_equal(rc, FESLA_OK);
    waitpid(m.pid, NULL, 0);
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_LOST);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_E_LOST);
    s->ops->destroy(s);
    unlink(m.log);
}

/* An adapter unplugged and plugged in again keeps its udev name (here a symlink, as
 * /dev/fesla/shutter is): the driver is lost while it is gone and finds it again by itself,
 * closing the shutter first thing; until then every call says lost. */
static void test_port_comes_back(void **x)
{
    (void)x;
    static const char *const kinds[][2] = {{"--uniblitz", "uniblitz"}, {"--sc10", "sc10"}};
    for (int k = 0; k < 2; k++) {
        struct emu m, m2;
        char link[128], opt[160];
        snprintf(link, sizeof link, "/tmp/fesla-shutter-%d", (int)getpid());
        snprintf(opt, sizeof opt, "device=%s", link);
        emu_start(&m, kinds[k][0], "--close-after", "0.3", NULL);
        unlink(link);
        assert_int_equal(symlink(m.where, link), 0);
        int rc;
        struct fesla_derr e;
        struct fesla_shutter *s = shutter(kinds[k][1], &rc, &e, opt, "lease_ms=0", NULL);
        assert_int_equal(rc, FESLA_OK);
        waitpid(m.pid, NULL, 0); /* unplugged */
        unlink(m.log);
        struct fesla_shutter_status st;
        assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_LOST);
        assert_int_equal(s->ops->open(s, 0, &e), FESLA_E_LOST);
        emu_start(&m2, kinds[k][0], NULL); /* plugged in again */
        unlink(link);
        assert_int_equal(symlink(m2.where, link), 0);
        int64_t t0 = now_ns();
        while ((rc = s->ops->status(s, &st, &e)) != FESLA_OK && now_ns() - t0 < 3000000000LL)
            sleep_ms(50);
        assert_int_equal(rc, FESLA_OK);
        sleep_ms(20); /* the close it was sent has had its blade time */
        assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
        assert_int_equal(st.state, FESLA_SHUTTER_CLOSED);
        if (k == 1) /* set up again; (a VMM's close to a closed blade leaves no trace to check) */
            assert_true(count(&m2, "mode 1") == 1 && count(&m2, "enable 1") == 0);
        assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
        sleep_ms(30);
        assert_int_equal(count(&m2, "open 1"), 1);
        s->ops->destroy(s);
        emu_stop(&m2);
        unlink(link);
    }
}

/* The blade's last move in the emulator's record was a close (or it never opened). */
static int blade_closed(struct emu *m)
{
    int opens = count(m, "open 1"), closes = count(m, "close 1");
    return opens == 0 || (closes > 0 && logged(m, "close 1", closes - 1) > logged(m, "open 1", opens - 1));
}

/* An SC10 on a bad cable (one reply in ten random, cut short or doubled): every call returns a
 * typed status, and the driver never says "closed" about a blade that is open. */
static void test_sc10_noisy_line_never_lies_about_the_blade(void **x)
{
    (void)x;
    int closed_claims = 0, safe_failures = 0;
    for (int seed = 1; seed <= 24; seed++) {
        char sd[16];
        snprintf(sd, sizeof sd, "%d", seed);
        struct emu m;
        struct fesla_derr e = {0, ""};
        int rc;
        emu_start(&m, "--sc10", "--blade-ms", "1", "--noise", sd, "0.1", NULL);
        struct fesla_shutter *s = shutter("sc10", &rc, &e, device(&m), "timeout_ms=50", "lease_ms=0", NULL);
        assert_true(rc >= FESLA_OK && rc < FESLA_E_INTERNAL);
        for (int round = 0; s && round < 6; round++) {
            rc = s->ops->open(s, 0, &e);
            assert_true(rc >= FESLA_OK && rc < FESLA_E_INTERNAL && (rc == 0 || e.message[0]));
            sleep_ms(5);
            s->ops->safe(s);
            sleep_ms(30); /* the blade has settled; nothing moves it now */
            struct fesla_shutter_status st;
            rc = s->ops->status(s, &st, &e);
            assert_true(rc >= FESLA_OK && rc < FESLA_E_INTERNAL && (rc == 0 || e.message[0]));
            if (rc == FESLA_OK && st.state == FESLA_SHUTTER_CLOSED) {
                assert_true(blade_closed(&m));
                closed_claims++;
            } else if (rc == FESLA_OK) {
                /* not confirmed closed (a reply lost on the way): the daemon faults on it; a
                 * false alarm at worst, never a false all-clear */
                safe_failures++;
            }
        }
        if (s)
            s->ops->destroy(s);
        emu_stop(&m);
    }
    printf("# noisy SC10: %d closed claims checked against the blade, %d not confirmed closed\n",
           closed_claims, safe_failures);
    assert_true(closed_claims > 0);
}

int main(void)
{
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_uniblitz_bytes_reach_the_right_channel),
        cmocka_unit_test(test_uniblitz_d1_channels),
        cmocka_unit_test(test_uniblitz_lease_closes_without_renew),
        cmocka_unit_test(test_uniblitz_lost_port),
        cmocka_unit_test(test_sc10_open_close_confirmed),
        cmocka_unit_test(test_sc10_interlock_and_stuck_blade),
        cmocka_unit_test(test_sc10_lease),
        cmocka_unit_test(test_sc10_external_mode_is_armed_per_cut),
        cmocka_unit_test(test_sc10_faults_are_typed),
        cmocka_unit_test(test_sc10_noisy_line_never_lies_about_the_blade),
        cmocka_unit_test(test_port_comes_back),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
