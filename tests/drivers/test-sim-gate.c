/* test-sim-gate — the pulse picker: rate, delay, delivery, and hardware timing with a wave.
 *
 * Pulse times are simulated, not measured, so they are checked exactly: 62.5 us apart at
 * 16 kHz, the first one at least the picker's delay after the enable, and during a wave on
 * the grid k / rep from the wave's start, passed exactly when the gate line was high a delay
 * earlier (the rule fesla-plan plans with).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>

#include <cmocka.h>

#include "simtest.h"

#define DEV(kind, world, ...) sim_device(kind, world, ##__VA_ARGS__, NULL)

static size_t drain(struct fesla_gate *g, struct fesla_pulse *buf, size_t max)
{
    struct fesla_derr e;
    size_t n = 0, got;
    while (n < max && g->ops->read_pulses(g, buf + n, max - n, &got, &e) == FESLA_OK && got)
        n += got;
    return n;
}

static void test_rate_and_delay(void **x)
{
    (void)x;
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, "gate-rate", "external=false");
    struct fesla_derr e;
    struct fesla_gate_status gs;
    assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
    assert_float_equal(gs.rep_rate_hz, 16000, 1e-9);
    static struct fesla_pulse p[65536];
    int64_t t_en = now_ns();
    assert_int_equal(g->ops->enable(g, 1, &e), FESLA_OK);
    sleep_ms(250);
    assert_int_equal(g->ops->enable(g, 0, &e), FESLA_OK);
    sleep_ms(20);
    size_t n = drain(g, p, 65536);
    printf("%zu pulses in ~250 ms\n", n);
    assert_true(n > 3000 && n < 8000);
    assert_true(p[0].t_ns >= t_en + 5000);
    for (size_t i = 1; i < n; i++)
        assert_true(llabs(p[i].t_ns - p[i - 1].t_ns - 62500) <= 1);
    /* no shutter in this world: everything passed is delivered */
    assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
    assert_int_equal(gs.passed, n);
    g->ops->safe(g);
    g->ops->destroy(g);
}

static void test_shutter_decides_delivery(void **x)
{
    (void)x;
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, "gate-shutter", "external=false");
    struct fesla_shutter *s = DEV(FESLA_KIND_SHUTTER, "gate-shutter", "lease_ms=0");
    struct fesla_derr e;
    struct fesla_gate_status gs;
    assert_int_equal(g->ops->enable(g, 1, &e), FESLA_OK);
    sleep_ms(50);
    assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
    assert_true(gs.passed > 100);
    assert_int_equal(gs.delivered, 0); /* closed shutter: nothing reaches the sample */
    assert_int_equal(s->ops->open(s, 0, &e), FESLA_OK);
    sleep_ms(50);
    assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
    assert_true(gs.delivered > 100);
    s->ops->destroy(s);
    g->ops->destroy(g);
}

static void test_hardware_timed_by_wave(void **x)
{
    (void)x;
    struct fesla_stage *st = DEV(FESLA_KIND_STAGE, "gate-wave", "noise_um=0");
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, "gate-wave");
    struct fesla_shutter *sh = DEV(FESLA_KIND_SHUTTER, "gate-wave", "lease_ms=0");
    struct fesla_derr e;
    size_t N = 2000;
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *l = calloc(N, 1);
    for (size_t i = 0; i < N; i++) {
        p[i][0] = 100 + 0.001 * i; /* 20 um/s along x */
        p[i][1] = p[i][2] = 100;
        if (i >= 500 && i < 1300)
            l[i] = FESLA_LINE_GATE;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, l};
    assert_int_equal(sh->ops->open(sh, 0, &e), FESLA_OK);
    sleep_ms(10);
    static struct fesla_pulse pb[65536];
    drain(g, pb, 65536);
    assert_int_equal(st->ops->load(st, &w, &e), FESLA_OK);
    int64_t t0;
    assert_int_equal(st->ops->start(st, 0, &t0, &e), FESLA_OK);
    assert_int_equal(st->ops->wait(st, 2000, &e), FESLA_OK);
    size_t n = drain(g, pb, 65536);
    /* expected: pulses k with floor((k/rep - 5 us) * rate) in [500, 1300) */
    size_t want = 0;
    for (int k = 0; k < 2000; k++) {
        long g_idx = (long)floor((k / 16000.0 - 5e-6) * 20000);
        want += g_idx >= 500 && g_idx < 1300;
    }
    assert_int_equal(n, want);
    struct fesla_trace_sample *tr = malloc(N * sizeof *tr);
    size_t got;
    assert_int_equal(st->ops->read_trace(st, 0, tr, N, &got, &e), FESLA_OK);
    for (size_t i = 0; i < n; i++) {
        double tk = (pb[i].t_ns - t0) * 1e-9;
        double k = tk * 16000;
        assert_true(fabs(k - round(k)) < 1e-4); /* on the grid from the wave's start */
        assert_int_equal(pb[i].delivered, 1);
        /* it landed where the stage was: between the trace samples around it */
        size_t j = (size_t)(tk * 20000);
        assert_true(pb[i].pos_um[0] >= tr[j].act_um[0] - 1e-3 && pb[i].pos_um[0] <= tr[j + 1].act_um[0] + 1e-3);
    }
    free(p), free(l), free(tr);
    sh->ops->destroy(sh);
    g->ops->destroy(g);
    st->ops->destroy(st);
}

/* safe() takes the picker away from the line: a wave then passes nothing until enable(1) */
static void test_safe_disconnects_the_line(void **x)
{
    (void)x;
    struct fesla_stage *st = DEV(FESLA_KIND_STAGE, "gate-safe", "noise_um=0");
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, "gate-safe");
    struct fesla_derr e;
    size_t N = 400;
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *l = malloc(N);
    for (size_t i = 0; i < N; i++) {
        p[i][0] = p[i][1] = p[i][2] = 100;
        l[i] = FESLA_LINE_GATE;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, l};
    static struct fesla_pulse pb[4096];
    struct fesla_gate_status gs;
    for (int round = 0; round < 3; round++) {
        if (round == 1)
            g->ops->safe(g);
        if (round == 2)
            assert_int_equal(g->ops->enable(g, 1, &e), FESLA_OK);
        drain(g, pb, 4096);
        assert_int_equal(st->ops->load(st, &w, &e), FESLA_OK);
        assert_int_equal(st->ops->start(st, 0, NULL, &e), FESLA_OK);
        assert_int_equal(st->ops->wait(st, 2000, &e), FESLA_OK);
        sleep_ms(2);
        size_t n = drain(g, pb, 4096);
        assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
        assert_int_equal(gs.external, 1);
        if (round == 1) {
            assert_int_equal(n, 0);
            assert_int_equal(gs.enabled, 0);
        } else {
            assert_true(n >= 310 && n <= 320); /* 20 ms at 16 kHz */
            assert_int_equal(gs.enabled, 1);
        }
    }
    g->ops->destroy(g);
    st->ops->destroy(st);
    free(p);
    free(l);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_rate_and_delay),
        cmocka_unit_test(test_shutter_decides_delivery),
        cmocka_unit_test(test_hardware_timed_by_wave),
        cmocka_unit_test(test_safe_disconnects_the_line),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
