/* test-sim-stage — the simulated stage against the clock, the model and its own truth.
 *
 * With `preset = p545` its recorded trace must be the reference model driven by the wave (plus
 * 1 nm of sensor noise); with any other true dynamics (frequency, damping, gain, a fractional
 * delay, a second resonance, coupling) it must be those ODEs, integrated here independently
 * by RK4 on a fine grid. Waves must start when asked and take as long as they are, ranges and following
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
    struct fesla_stage *s = STAGE("stage-model", "preset=p545", "noise_um=0.001");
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

/* The truth by RK4: per axis two modes x'' = w^2 (v + push - x) - 2 zeta w x', v the command
 * held per cycle, delayed, and scaled about the start by the gain; push the other lateral
 * axis' lag (its input minus its position) times the coupling, held over each cycle. */
struct rk_stage {
    double f[3], zeta[3], gain[3], delay[3], r2, z2, w2, c;
};

static double rk_input(const struct rk_stage *S, const double (*u)[3], size_t n, int k, double t,
                       double dt)
{
    double s = t - S->delay[k];
    long i = (long)floor(s / dt + 1e-9);
    double v = i < 0 ? u[0][k] : u[(size_t)i < n ? (size_t)i : n - 1][k];
    return u[0][k] + S->gain[k] * (v - u[0][k]);
}

static void rk_deriv(const struct rk_stage *S, const double x[2][3][2], const double v[3],
                     const double push[3], double d[2][3][2])
{
    for (int m = 0; m < 2; m++)
        for (int k = 0; k < 3; k++) {
            double w = 2 * M_PI * S->f[k] * (m ? S->r2 : 1), z = m ? S->z2 : S->zeta[k];
            d[m][k][0] = x[m][k][1];
            d[m][k][1] = w * w * (v[k] + push[k] - x[m][k][0]) - 2 * z * w * x[m][k][1];
        }
}

#define RK_SUB 200
/* out[i]: position at sample i; fine (if not NULL): at every sub-step, RK_SUB per sample. */
static void rk_run(const struct rk_stage *S, const double (*u)[3], size_t n, double dt, double (*out)[3],
                   double (*fine)[3])
{
    double x[2][3][2] = {{{0}}}, vlast[3];
    for (int k = 0; k < 3; k++)
        x[0][k][0] = x[1][k][0] = vlast[k] = u[0][k];
    const int sub = RK_SUB;
    double h = dt / sub;
    for (size_t i = 0; i < n; i++) {
        double pos[3], push[3];
        for (int k = 0; k < 3; k++)
            out[i][k] = pos[k] = (1 - S->w2) * x[0][k][0] + S->w2 * x[1][k][0];
        push[0] = S->c * (vlast[1] - pos[1]);
        push[1] = S->c * (vlast[0] - pos[0]);
        push[2] = 0;
        for (int j = 0; j < sub; j++) {
            if (fine)
                for (int k = 0; k < 3; k++)
                    fine[i * sub + j][k] = (1 - S->w2) * x[0][k][0] + S->w2 * x[1][k][0];
            double t = i * dt + (j + 0.5) * h, v[3]; /* the input is constant inside a sub-step */
            for (int k = 0; k < 3; k++)
                v[k] = rk_input(S, u, n, k, t, dt);
            double k1[2][3][2], k2[2][3][2], k3[2][3][2], k4[2][3][2], y[2][3][2];
            rk_deriv(S, x, v, push, k1);
            for (int q = 0; q < 12; q++)
                (&y[0][0][0])[q] = (&x[0][0][0])[q] + h / 2 * (&k1[0][0][0])[q];
            rk_deriv(S, y, v, push, k2);
            for (int q = 0; q < 12; q++)
                (&y[0][0][0])[q] = (&x[0][0][0])[q] + h / 2 * (&k2[0][0][0])[q];
            rk_deriv(S, y, v, push, k3);
            for (int q = 0; q < 12; q++)
                (&y[0][0][0])[q] = (&x[0][0][0])[q] + h * (&k3[0][0][0])[q];
            rk_deriv(S, y, v, push, k4);
            for (int q = 0; q < 12; q++)
                (&x[0][0][0])[q] += h / 6 * ((&k1[0][0][0])[q] + 2 * (&k2[0][0][0])[q] +
                                              2 * (&k3[0][0][0])[q] + (&k4[0][0][0])[q]);
        }
        for (int k = 0; k < 3; k++)
            vlast[k] = rk_input(S, u, n, k, (i + 1) * dt - 1e-12, dt);
    }
}

static void test_trace_is_its_truth(void **st)
{
    (void)st;
    struct rk_stage S = {{92, 108, 131}, {0.21, 0.33, 0.25}, {1.02, 0.985, 1}, {63e-6, 41e-6, 110e-6},
                         4.0, 0.05, 0.02, 0.01};
    struct fesla_stage *s =
        STAGE("stage-truth", "noise_um=0", "f_x_hz=92", "f_y_hz=108", "f_z_hz=131", "zeta_x=0.21",
              "zeta_y=0.33", "zeta_z=0.25", "gain_x=1.02", "gain_y=0.985", "gain_z=1", "delay_x_us=63",
              "delay_y_us=41", "delay_z_us=110", "mode2_ratio=4", "mode2_zeta=0.05", "mode2_weight=0.02",
              "coupling_xy=0.01");
    struct fesla_gate *g = sim_device(FESLA_KIND_GATE, "stage-truth", NULL);
    struct fesla_derr e;
    double start[3] = {100, 100, 100};
    assert_int_equal(s->ops->move(s, start, &e), FESLA_OK);
    sleep_ms(200);
    size_t N = 6000; /* 0.3 s: a step and a chirp in x, a ramp in y, a sine in z, back to start */
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *lines = calloc(N, 1);
    for (size_t i = 0; i < N; i++) {
        double t = i / 20000.0, end = i < 5000 ? 1 : 0;
        p[i][0] = 100 + end * ((i >= 200 ? 2 : 0) + 0.5 * sin(2 * M_PI * (20 + 600 * t) * t));
        p[i][1] = 100 + end * fmin(i * 0.001, 3);
        p[i][2] = 100 + end * 1.5 * sin(2 * M_PI * 70 * t);
        lines[i] = i >= 1000 && i < 1400 ? FESLA_LINE_GATE : 0;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, lines};
    assert_int_equal(g->ops->enable(g, 1, &e), FESLA_OK);
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    int64_t t0;
    assert_int_equal(s->ops->start(s, 0, &t0, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
    struct fesla_trace_sample *t = malloc(N * sizeof *t);
    double(*want)[3] = malloc(N * sizeof *want), (*fine)[3] = malloc(N * RK_SUB * sizeof *fine);
    size_t got;
    assert_int_equal(s->ops->read_trace(s, 0, t, N, &got, &e), FESLA_OK);
    assert_int_equal(got, N);
    rk_run(&S, (const double(*)[3])p, N, 1 / 20000.0, want, fine);
    /* every pulse landed where the true stage was at its instant, between servo samples */
    static struct fesla_pulse pl[4096];
    size_t np = 0, k;
    while (g->ops->read_pulses(g, pl + np, 4096 - np, &k, &e) == FESLA_OK && k)
        np += k;
    double pworst = 0;
    for (size_t i = 0; i < np; i++) {
        double sub = (pl[i].t_ns - t0) * 1e-9 * 20000 * RK_SUB; /* pulses fall on sub-steps */
        assert_true(fabs(sub - round(sub)) < 1e-3);
        for (int a = 0; a < 3; a++)
            pworst = fmax(pworst, fabs(pl[i].pos_um[a] - fine[(size_t)llround(sub)][a]));
    }
    printf("%zu pulses: worst %.3g um from the RK4 truth at their instants\n", np, pworst);
    assert_true(np > 300 && np < 330); /* 20 ms of gate at 16 kHz */
    assert_true(pworst < 2e-6);
    double worst = 0, moved = 0;
    for (size_t i = 0; i < N; i++)
        for (int k = 0; k < 3; k++) {
            worst = fmax(worst, fabs(t[i].act_um[k] - want[i][k]));
            moved = fmax(moved, fabs(want[i][k] - 100));
        }
    printf("trace - RK4 truth: worst %.3g um over a motion of %.3g um\n", worst, moved);
    assert_true(moved > 2);
    assert_true(worst < 2e-6);
    /* at rest the closed loop holds its setpoint exactly, whatever the gain */
    double there[3] = {110, 95, 100};
    assert_int_equal(s->ops->move(s, there, &e), FESLA_OK);
    sleep_ms(400);
    struct fesla_stage_status ss;
    assert_int_equal(s->ops->status(s, &ss, &e), FESLA_OK);
    for (int k = 0; k < 3; k++)
        assert_true(fabs(ss.position_um[k] - there[k]) < 1e-6);
    free(p), free(t), free(want), free(fine), free(lines);
    g->ops->destroy(g);
    s->ops->destroy(s);
}

/* The default stage is the documented `offset` one (docs/drivers.md), not the model. */
static void test_default_is_not_the_model(void **st)
{
    (void)st;
    struct rk_stage S = {{96, 98, 144}, {0.26, 0.25, 0.27}, {1, 1, 1}, {50e-6, 50e-6, 50e-6},
                         5.5, 0.04, 0.004, 0.004};
    struct rk_stage M = {{100, 100, 150}, {0.3, 0.3, 0.3}, {1, 1, 1}, {50e-6, 50e-6, 50e-6}, 5, 0.05, 0, 0};
    struct fesla_stage *s = STAGE("stage-default", "noise_um=0");
    struct fesla_derr e;
    size_t N = 4000;
    double(*p)[3] = malloc(N * sizeof *p);
    for (size_t i = 0; i < N; i++)
        for (int k = 0; k < 3; k++)
            p[i][k] = 100 + (i > 100 && i < 2000 ? 2 * sin(2 * M_PI * (40 + 30 * k) * i / 20000.0) : 0);
    struct fesla_wave w = {N, (const double(*)[3])p, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
    struct fesla_trace_sample *t = malloc(N * sizeof *t);
    double(*truth)[3] = malloc(N * sizeof *truth), (*model)[3] = malloc(N * sizeof *model);
    size_t got;
    assert_int_equal(s->ops->read_trace(s, 0, t, N, &got, &e), FESLA_OK);
    assert_int_equal(got, N);
    rk_run(&S, (const double(*)[3])p, N, 1 / 20000.0, truth, NULL);
    rk_run(&M, (const double(*)[3])p, N, 1 / 20000.0, model, NULL);
    double dt = 0, dm = 0;
    for (size_t i = 0; i < N; i++)
        for (int k = 0; k < 3; k++) {
            dt = fmax(dt, fabs(t[i].act_um[k] - truth[i][k]));
            dm = fmax(dm, fabs(t[i].act_um[k] - model[i][k]));
        }
    printf("default stage: %.3g um from its documented truth, %.3g um from the p545 model\n", dt, dm);
    assert_true(dt < 2e-6);
    assert_true(dm > 0.05);
    free(p), free(t), free(truth), free(model);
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
    /* the device's clock starts inside its creation, between these two stamps */
    int64_t before = now_ns();
    struct fesla_stage *s = STAGE("stage-lost", "fault_lost_after_s=0.3");
    int64_t after = now_ns();
    int rc = s->ops->status(s, &ss, &e);
    if (now_ns() - before < 250000000) /* a loaded machine may have taken longer to get here */
        assert_int_equal(rc, FESLA_OK);
    while (now_ns() < after + 320000000)
        sleep_ms(10);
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
        cmocka_unit_test(test_trace_is_its_truth),
        cmocka_unit_test(test_default_is_not_the_model),
        cmocka_unit_test(test_wave_timing),
        cmocka_unit_test(test_range_refused),
        cmocka_unit_test(test_abort_and_safe),
        cmocka_unit_test(test_following_error_fault),
        cmocka_unit_test(test_lost_and_timeout),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
