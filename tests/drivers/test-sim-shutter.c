/* test-sim-shutter — delays, state read-back and the dead-man lease, on the clock.
 *
 * Delays are set to 50 ms here so that a test thread descheduled for a few milliseconds on a
 * loaded machine still sees each transition; the physics is the same at 1.5 ms.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>

#include <cmocka.h>

#include "simtest.h"

#include <pthread.h>

#define SHUTTER(world, ...) ((struct fesla_shutter *)sim_device(FESLA_KIND_SHUTTER, world, ##__VA_ARGS__, NULL))

static int state(struct fesla_shutter *s, struct fesla_shutter_status *st)
{
    struct fesla_derr e;
    assert_int_equal(s->ops->status(s, st, &e), FESLA_OK);
    return st->state;
}

static void test_delays(void **x)
{
    (void)x;
    struct fesla_shutter *s = SHUTTER("shutter-delays", "open_delay_s=0.05", "close_delay_s=0.05",
                                      "lease_ms=0");
    struct fesla_shutter_status st;
    struct fesla_derr e;
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    int64_t t0 = now_ns();
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    int a = state(s, &st);
    if (now_ns() - t0 < 40000000)
        assert_int_equal(a, FESLA_SHUTTER_OPENING);
    assert_int_equal(st.commanded_open, 1);
    sleep_ms(90);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_OPEN);
    t0 = now_ns();
    assert_int_equal(s->ops->close(s, &e), FESLA_OK);
    a = state(s, &st);
    if (now_ns() - t0 < 40000000)
        assert_int_equal(a, FESLA_SHUTTER_CLOSING);
    sleep_ms(90);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    s->ops->destroy(s);
}

static void test_dead_man_lease(void **x)
{
    (void)x;
    struct fesla_shutter *s = SHUTTER("shutter-lease", "open_delay_s=0.001", "close_delay_s=0.001",
                                      "lease_ms=150");
    struct fesla_shutter_status st;
    struct fesla_derr e;
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(20);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_OPEN);
    assert_true(st.lease_end_ns > now_ns());
    /* renewed, it stays open well past one lease */
    for (int i = 0; i < 8; i++) {
        sleep_ms(50);
        assert_int_equal(s->ops->renew(s, &e), FESLA_OK);
    }
    assert_int_equal(state(s, &st), FESLA_SHUTTER_OPEN);
    /* left alone, it closes by itself */
    sleep_ms(400);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    assert_int_equal(st.commanded_open, 0);
    assert_int_equal(s->ops->renew(s, &e), FESLA_E_STATE);
    /* a lease given with open() replaces the default */
    assert_int_equal(s->ops->open(s, 40, &e), FESLA_OK);
    sleep_ms(250);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    s->ops->destroy(s);
}

static void test_stuck_and_safe(void **x)
{
    (void)x;
    struct fesla_shutter *s = SHUTTER("shutter-stuck", "fault_stuck=open", "lease_ms=50");
    struct fesla_shutter_status st;
    struct fesla_derr e;
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    s->ops->safe(s);
    s->ops->safe(s);
    sleep_ms(100);
    /* commanded closed, lease long gone, and the blade still reports open: the host must see it */
    assert_int_equal(state(s, &st), FESLA_SHUTTER_OPEN);
    assert_int_equal(st.commanded_open, 0);
    s->ops->destroy(s);
    s = SHUTTER("shutter-lost", "fault_lost_after_s=0.03");
    sleep_ms(60);
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_E_LOST);
    s->ops->destroy(s);
}

static void test_external_line(void **x)
{
    (void)x;
    struct fesla_shutter *s = SHUTTER("shutter-ext", "external=true", "open_delay_s=0.002",
                                      "close_delay_s=0.002");
    struct fesla_stage *g = sim_device(FESLA_KIND_STAGE, "shutter-ext", NULL);
    struct fesla_derr e;
    size_t N = 8000; /* 0.4 s, the line high from 0.1 s to 0.3 s */
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *l = calloc(N, 1);
    for (size_t i = 0; i < N; i++) {
        p[i][0] = p[i][1] = p[i][2] = 100;
        l[i] = i >= 2000 && i < 6000 ? FESLA_LINE_SHUTTER : 0;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, l};
    /* not armed: the line alone does not open it */
    assert_int_equal(g->ops->load(g, &w, &e), FESLA_OK);
    int64_t t0;
    assert_int_equal(g->ops->start(g, 0, &t0, &e), FESLA_OK);
    struct fesla_shutter_status st;
    while (now_ns() < t0 + 200000000)
        sleep_ms(5);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    assert_int_equal(g->ops->wait(g, 2000, &e), FESLA_OK);
    /* armed: it follows the line */
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED); /* the line is low */
    assert_int_equal(g->ops->start(g, 0, &t0, &e), FESLA_OK);
    while (now_ns() < t0 + 200000000)
        sleep_ms(5);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_OPEN);
    assert_int_equal(st.external, 1);
    assert_int_equal(g->ops->wait(g, 2000, &e), FESLA_OK);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    /* an expired lease disconnects it: a 50 ms lease, the line high from 100 ms on */
    assert_int_equal(s->ops->open(s, 50, &e), FESLA_OK);
    assert_int_equal(g->ops->start(g, 0, &t0, &e), FESLA_OK);
    while (now_ns() < t0 + 200000000)
        sleep_ms(5);
    assert_int_equal(state(s, &st), FESLA_SHUTTER_CLOSED);
    assert_int_equal(g->ops->wait(g, 2000, &e), FESLA_OK);
    free(p), free(l);
    g->ops->destroy(g);
    s->ops->destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_delays),
        cmocka_unit_test(test_dead_man_lease),
        cmocka_unit_test(test_stuck_and_safe),
        cmocka_unit_test(test_external_line),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
