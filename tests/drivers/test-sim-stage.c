/* test-sim-stage — the simulated stage against the clock and against the model.
 *
 * Its recorded trace must be the reference model driven by the wave (plus 1 nm of sensor
 * noise), waves must start when asked and take as long as they are, ranges and following
 * errors must be refused or latched with messages, abort and safe() must stop it from any
 * thread, and every injected fault must surface as its typed error. Timing tolerances are
 * wide enough for a loaded 2-core machine: a late batch delays results, not simulated time.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>

#include <cmocka.h>

#include "fesla-patterns.h"
#include "simtest.h"

#include <pthread.h>

#define STAGE(world, ...) ((struct fesla_stage *)sim_device(FESLA_KIND_STAGE, world, ##__VA_ARGS__, NULL))

static void test_trace_is_the_model(void **st)
{
    (void)st;
    struct fesla_stage *s = STAGE("stage-model", "noise_um=0.001");
    struct fesla_derr e;
    size_t N = 4000; /* 0.2 s: rest, a 3 um step in x, a ramp in y */
    double(*p)[3] = malloc(N * sizeof *p);
    for (size_t i = 0; i < N; i++) {
        p[i][0] = 100 + (i >= 400 ? 3 : 0);
        p[i][1] = 100 + (i >= 1000 ? fmin((i - 1000) * 0.002, 4) : 0);
        p[i][2] = 100;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    int64_t started;
    assert_int_equal(s->ops->start(s, 0, &started, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
    struct fesla_trace_sample *t = malloc(N * sizeof *t);
    size_t got;
    assert_int_equal(s->ops->read_trace(s, 0, t, N, &got, &e), FESLA_OK);
    assert_int_equal(got, N);
    /* the reference model, driven the same way: one sample of delay, input held */
    fesla_model m;
    fesla_model_p545(&m);
    fesla_dynamics d;
    fesla_dynamics_init(&d, &m, 1 / 20000.0);
    double x[3][2] = {{100, 0}, {100, 0}, {100, 0}}, prev[3] = {100, 100, 100};
    double ss = 0, peak = 0;
    for (size_t i = 0; i < N; i++) {
        assert_int_equal(t[i].n, (int64_t)i);
        for (int k = 0; k < 3; k++) {
            double r = t[i].act_um[k] - x[k][0];
            ss += r * r;
            peak = fmax(peak, fabs(r));
            assert_float_equal(t[i].cmd_um[k], p[i][k], 0);
        }
        fesla_dynamics_step(&d, x, prev);
        memcpy(prev, p[i], sizeof prev);
    }
    double rms = sqrt(ss / (3 * N));
    printf("trace - model: rms %.4f um, peak %.4f um (sensor noise 0.001 rms)\n", rms, peak);
    assert_true(rms > 0.0005 && rms < 0.0015);
    assert_true(peak < 0.006);
    /* the step overshoots as the closed loop does (zeta 0.3: about 37 %) */
    double over = 0;
    for (size_t i = 400; i < 1000; i++)
        over = fmax(over, t[i].act_um[0] - 103);
    assert_true(over > 0.9 && over < 1.3);
    free(p), free(t);
    s->ops->destroy(s);
}

static void test_wave_timing(void **st)
{
    (void)st;
    struct fesla_stage *s = STAGE("stage-timing");
    struct fesla_derr e;
    size_t N = 6000; /* 0.3 s */
    double(*p)[3] = malloc(N * sizeof *p);
    for (size_t i = 0; i < N; i++)
        p[i][0] = p[i][1] = p[i][2] = 100;
    struct fesla_wave w = {N, (const double(*)[3])p, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    int64_t ask = now_ns() + 50000000, started;
    assert_int_equal(s->ops->start(s, ask, &started, &e), FESLA_OK);
    assert_true(started >= ask && started < ask + 50000); /* the next servo tick */
    assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
    int64_t done = now_ns();
    double took = (done - started) * 1e-9;
    printf("wave of 0.300 s: done %.3f s after its start\n", took);
    assert_true(took >= 0.300 && took < 0.8);
    struct fesla_stage_status ss;
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_OK);
    assert_int_equal(ss.wave_running, 0);
    assert_int_equal(ss.on_target, 7);
    free(p);
    s->ops->destroy(s);
}

static void test_range_refused(void **st)
{
    (void)st;
    struct fesla_stage *s = STAGE("stage-range");
    struct fesla_derr e;
    double t[3] = {100, 250, 100};
    assert_int_equal(s->ops->move(s, t, &e), FESLA_E_RANGE);
    assert_string_equal(e.message, "stage: move: axis y = 250 um is outside 0..200 um");
    double(*p)[3] = calloc(40, sizeof *p);
    for (int i = 0; i < 40; i++)
        p[i][0] = p[i][1] = p[i][2] = 100;
    p[17][2] = -0.5;
    struct fesla_wave w = {40, (const double(*)[3])p, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_E_RANGE);
    assert_string_equal(e.message, "stage: wave sample 17: axis z = -0.5 um is outside 0..200 um");
    struct fesla_stage_limits lim;
    assert_int_equal(s->ops->limits(s, &lim, &e), FESLA_OK);
    assert_float_equal(lim.servo_rate_hz, 20000, 0);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_E_STATE); /* nothing loaded */
    free(p);
    s->ops->destroy(s);
}

static void *safe_from_elsewhere(void *arg)
{
    struct fesla_stage *s = arg;
    s->ops->safe(s);
    s->ops->safe(s);
    return NULL;
}

static void test_abort_and_safe(void **st)
{
    (void)st;
    struct fesla_stage *s = STAGE("stage-abort");
    struct fesla_derr e;
    size_t N = 40000; /* 2 s, moving */
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *lines = malloc(N);
    for (size_t i = 0; i < N; i++) {
        p[i][0] = 100 + 10 * sin(i * 1e-4);
        p[i][1] = p[i][2] = 100;
        lines[i] = FESLA_LINE_GATE;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, lines};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    sleep_ms(100);
    assert_int_equal(s->ops->abort(s, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 1000, &e), FESLA_E_STATE);
    assert_non_null(strstr(e.message, "aborted"));
    /* stopped where it was: the setpoint is the position, not the wave's end */
    struct fesla_stage_status ss;
    sleep_ms(60);
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_OK);
    assert_true(fabs(ss.target_um[0] - ss.position_um[0]) < 0.5);
    assert_true(fabs(ss.target_um[0] - p[N - 1][0]) > 0.1);
    /* safe() from another thread, twice, while a wave runs */
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    sleep_ms(20);
    pthread_t th;
    pthread_create(&th, NULL, safe_from_elsewhere, s);
    pthread_join(th, NULL);
    assert_int_equal(s->ops->wait(s, 1000, &e), FESLA_E_STATE);
    free(p), free(lines);
    s->ops->destroy(s);
}

static void test_following_error_fault(void **st)
{
    (void)st;
    struct fesla_stage *s = STAGE("stage-follow", "fault_following_at_s=0.05", "fault_following_um=20");
    struct fesla_derr e;
    size_t N = 4000;
    double(*p)[3] = malloc(N * sizeof *p);
    for (size_t i = 0; i < N; i++)
        p[i][0] = p[i][1] = p[i][2] = 100;
    struct fesla_wave w = {N, (const double(*)[3])p, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 2000, &e), FESLA_E_FOLLOWING);
    assert_non_null(strstr(e.message, "following error"));
    assert_non_null(strstr(e.message, "axis x"));
    struct fesla_stage_status ss;
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_OK);
    assert_int_equal(ss.fault, FESLA_E_FOLLOWING);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_E_STATE);
    assert_int_equal(s->ops->clear_fault(s, &e), FESLA_OK);
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_OK);
    assert_int_equal(ss.fault, FESLA_OK);
    free(p);
    s->ops->destroy(s);
}

static void test_lost_and_timeout(void **st)
{
    (void)st;
    struct fesla_derr e;
    struct fesla_stage_status ss;
    struct fesla_stage *s = STAGE("stage-lost", "fault_lost_after_s=0.05");
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_OK);
    sleep_ms(80);
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_E_LOST);
    assert_non_null(strstr(e.message, "device lost"));
    s->ops->safe(s); /* still callable, never blocks */
    s->ops->destroy(s);
    s = STAGE("stage-timeout", "fault_timeout_after_s=0.05", "timeout_ms=40");
    sleep_ms(80);
    int64_t t0 = now_ns();
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_E_TIMEOUT);
    assert_true(now_ns() - t0 >= 40000000);
    assert_non_null(strstr(e.message, "no answer within 40 ms"));
    s->ops->destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_trace_is_the_model),
        cmocka_unit_test(test_wave_timing),
        cmocka_unit_test(test_range_refused),
        cmocka_unit_test(test_abort_and_safe),
        cmocka_unit_test(test_following_error_fault),
        cmocka_unit_test(test_lost_and_timeout),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
