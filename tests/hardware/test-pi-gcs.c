/* test-pi-gcs — the pi-gcs stage and gate, through the loader, against gcs-emu on a
 * pseudo-terminal and on loopback TCP.
 *
 * What the controller must have been told is read from the controller's side: the emulator's
 * record of each wave (samples played, samples with the trigger line high, stopped or not).
 * A slow ramp must come back from the data recorder on the commanded path, whatever the WAV
 * chunk size and whether the recorder had to decimate (RTR > 1). GCS errors come back typed
 * with their code and text; silence is a timeout that later calls report at once and that
 * fault.clear ends once the controller answers again; garbage is a protocol error; a vanished
 * link is FESLA_E_LOST; a start refused at startup names the command that went unanswered.
 */
#include "emu-proc.h"

#include <math.h>

static void emu_start(struct emu *m, ...)
{
    va_list ap;
    va_start(ap, m);
    emu_vstart(m, "GCS_EMU", ap);
    va_end(ap);
}

/* A pi-gcs device of `kind` on emulator m (its pty, or its TCP port), timeout 200 ms, with
 * more "key=value" options (NULL-terminated). */
static void *device(uint32_t kind, struct emu *m, int tcp, int *rc, struct fesla_derr *e, ...)
{
    char link[2][160];
    snprintf(link[0], sizeof link[0], tcp ? "transport=tcp" : "transport=serial");
    snprintf(link[1], sizeof link[1], tcp ? "port=%s" : "device=%s", m->where);
    const char *first[] = {link[0], link[1], "host=127.0.0.1", "timeout_ms=200"};
    va_list ap;
    va_start(ap, e);
    void *dev = devtest_vcreate("pi-gcs", kind, rc, e, first, 4, ap);
    va_end(ap);
    return dev;
}

/* The emulator's last wave record: samples, of, gated, pulses, stopped, the samples OUT2 and
 * OUT3 were high; 0 if none. */
static int last_wave(struct emu *m, long v[7])
{
    FILE *f = fopen(m->log, "r");
    if (!f)
        return 0;
    char line[256];
    int found = 0;
    while (fgets(line, sizeof line, f))
        found |= sscanf(line, "wave samples=%ld of=%ld gated=%ld pulses=%ld stopped=%ld out2=%ld out3=%ld",
                        &v[0], &v[1], &v[2], &v[3], &v[4], &v[5], &v[6]) == 7;
    fclose(f);
    return found;
}

static void test_startup_status_and_move(void **x)
{
    (void)x;
    struct emu m;
    struct fesla_derr e;
    int rc;
    for (int tcp = 0; tcp < 2; tcp++) {
        if (tcp)
            emu_start(&m, "--tcp", "0", NULL);
        else
            emu_start(&m, "--pty", NULL);
        struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, tcp, &rc, &e, NULL);
        assert_int_equal(rc, FESLA_OK);
        struct fesla_stage_limits l;
        assert_int_equal(s->ops->limits(s, &l, &e), FESLA_OK);
        assert_true(l.min_um[0] == 0 && l.max_um[2] == 200 && l.servo_rate_hz == 20000);
        assert_int_equal((int)l.max_wave, 262144);
        double t[3] = {50, 60, 70};
        assert_int_equal(s->ops->move(s, t, &e), FESLA_OK);
        struct fesla_stage_status st;
        int64_t t0 = now_ns();
        do
            assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
        while (st.on_target != 7 && now_ns() - t0 < 2000000000LL);
        assert_int_equal(st.on_target, 7);
        for (int k = 0; k < 3; k++)
            assert_true(fabs(st.position_um[k] - t[k]) <= 0.02 && st.target_um[k] == t[k]);
        /* outside the range: refused before anything is sent */
        double far[3] = {50, 250, 70};
        assert_int_equal(s->ops->move(s, far, &e), FESLA_E_RANGE);
        assert_non_null(strstr(e.message, "250"));
        s->ops->destroy(s);
        emu_stop(&m);
    }
}

static void test_startup_refusals(void **x)
{
    (void)x;
    struct emu m;
    struct fesla_derr e;
    int rc;
    emu_start(&m, "--pty", NULL);
    assert_null(device(FESLA_KIND_STAGE, &m, 0, &rc, &e, "axes=1 2 9", NULL));
    assert_int_equal(rc, FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "no axis 9"));
    emu_stop(&m);
    emu_start(&m, "--pty", "--hang-after", "0", NULL);
    assert_null(device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL));
    assert_int_equal(rc, FESLA_E_TIMEOUT);
    assert_non_null(strstr(e.message, "*IDN?"));
    emu_stop(&m);
}

static void test_gcs_errors_are_typed(void **x)
{
    (void)x;
    struct emu m;
    struct fesla_derr e;
    int rc;
    emu_start(&m, "--pty", "--error-on", "MOV=7", NULL);
    struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    double t[3] = {50, 60, 70};
    assert_int_equal(s->ops->move(s, t, &e), FESLA_E_RANGE);
    assert_non_null(strstr(e.message, "MOV 1 50"));
    assert_non_null(strstr(e.message, "GCS error 7: position out of limits"));
    struct fesla_stage_status st; /* the error was read and cleared: the link carries on */
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    s->ops->destroy(s);
    emu_stop(&m);
}

/* A 0.1 s ramp of 1 um on x with the trigger line high on samples [500, 1000). */
#define RAMP 2000
static double ramp[RAMP][3];
static uint8_t ramp_lines[RAMP];

static void make_ramp(void)
{
    for (int i = 0; i < RAMP; i++) {
        double u = (double)i / (RAMP - 1);
        ramp[i][0] = 100 + u * u * (3 - 2 * u); /* smooth ends: no step for the servo */
        ramp[i][1] = 100;
        ramp[i][2] = 100;
        ramp_lines[i] = i >= 500 && i < 1000 ? FESLA_LINE_GATE : 0;
    }
}

static void test_wave_on_the_controller_clock(void **x)
{
    (void)x;
    make_ramp();
    static const char *const variants[][2] = {{"chunk=64", "recorder_points=262144"},
                                              {"chunk=7", "recorder_points=262144"},
                                              {"chunk=64", "recorder_points=3000"}}; /* RTR 2 */
    for (int v = 0; v < 3; v++) {
        struct emu m;
        struct fesla_derr e;
        int rc;
        emu_start(&m, "--pty", NULL);
        struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, variants[v][0], variants[v][1], NULL);
        assert_int_equal(rc, FESLA_OK);
        struct fesla_gate *g = device(FESLA_KIND_GATE, &m, 0, &rc, &e, NULL);
        assert_int_equal(rc, FESLA_OK);
        assert_int_equal(g->ops->enable(g, 1, &e), FESLA_OK);
        struct fesla_wave w = {RAMP, (const double(*)[3])ramp, ramp_lines};
        assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
        int64_t started = 0, t0 = now_ns();
        assert_int_equal(s->ops->start(s, 0, &started, &e), FESLA_OK);
        assert_true(started >= t0 && started <= now_ns());
        assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
        long rec[7];
        assert_true(last_wave(&m, rec));
        assert_int_equal(rec[0], RAMP);   /* every sample played */
        assert_int_equal(rec[2], 500);    /* the line was high on exactly the gated samples */
        assert_int_equal(rec[4], 0);      /* not stopped */
        assert_true(labs(rec[3] - 400) <= 1); /* 25 ms at 16 kHz */
        static struct fesla_trace_sample tr[RAMP];
        size_t n = 0;
        rc = s->ops->read_trace(s, 0, tr, RAMP, &n, &e);
        if (rc)
            fprintf(stderr, "read_trace: %s\n", e.message);
        assert_int_equal(rc, FESLA_OK);
        assert_true(n >= RAMP - 2 && n <= RAMP); /* the recorder's last decimated point */
        double worst = 0;
        for (size_t i = 100; i < n; i++) {
            assert_int_equal((int)tr[i].n, (int)i);
            worst = fmax(worst, fabs(tr[i].act_um[0] - ramp[i][0]));
            assert_true(fabs(tr[i].act_um[1] - 100) < 0.01);
        }
        printf("# %s %s: worst |actual - commanded| %.4f um\n", variants[v][0], variants[v][1], worst);
        assert_true(worst < 0.05);
        g->ops->destroy(g);
        s->ops->destroy(s);
        emu_stop(&m);
    }
}

/* A line-driven shutter's gate input on OUT2: the wave's shutter samples go there, whether or
 * not the picker follows the wave; OUT2 must differ from the picker's line. */
static void test_shutter_line(void **x)
{
    (void)x;
    make_ramp();
    static uint8_t lines[RAMP];
    size_t shutter = 0;
    for (int i = 0; i < RAMP; i++) {
        lines[i] = ramp_lines[i] | (i >= 400 && i < 1100 ? FESLA_LINE_SHUTTER : 0);
        shutter += i >= 400 && i < 1100;
    }
    struct emu m;
    struct fesla_derr e;
    int rc;
    emu_start(&m, "--pty", NULL);
    struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, "shutter_line=2", NULL);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_gate *g = device(FESLA_KIND_GATE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_wave w = {RAMP, (const double(*)[3])ramp, lines};
    for (int gate_on = 1; gate_on >= 0; gate_on--) {
        assert_int_equal(g->ops->enable(g, gate_on, &e), FESLA_OK);
        assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
        assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
        assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
        long rec[7];
        assert_true(last_wave(&m, rec));
        assert_int_equal(rec[2], gate_on ? 500 : 0); /* the picker's line */
        assert_int_equal(rec[5], (long)shutter);     /* the shutter's line */
        assert_int_equal(rec[6], 0);
    }
    g->ops->destroy(g);
    s->ops->destroy(s);
    emu_stop(&m);
    /* the same output for both: refused by name */
    emu_start(&m, "--pty", NULL);
    s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, "shutter_line=1", NULL);
    assert_int_equal(rc, FESLA_OK);
    g = device(FESLA_KIND_GATE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_E_INVALID);
    assert_non_null(strstr(e.message, "shutter_line"));
    g->ops->destroy(g);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_abort_stops_the_wave(void **x)
{
    (void)x;
    static double slow[20000][3];
    for (int i = 0; i < 20000; i++)
        slow[i][0] = slow[i][1] = slow[i][2] = 100 + 0.5 * sin(i * 1e-3);
    struct emu m;
    struct fesla_derr e;
    int rc;
    emu_start(&m, "--pty", NULL);
    struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_wave w = {20000, (const double(*)[3])slow, NULL};
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    struct fesla_stage_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_true(st.wave_running);
    sleep_ms(100);
    s->ops->safe(s); /* from "another thread": just the #24 byte */
    assert_int_equal(s->ops->wait(s, 2000, &e), FESLA_E_STATE);
    assert_non_null(strstr(e.message, "aborted"));
    long rec[7];
    assert_true(last_wave(&m, rec));
    assert_int_equal(rec[4], 1);
    assert_true(rec[0] < 20000);
    /* the #24's error 10 was ours: the next command is not blamed for it */
    double t[3] = {100, 100, 100};
    assert_int_equal(s->ops->move(s, t, &e), FESLA_OK);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_silence_fails_fast_until_it_answers_again(void **x)
{
    (void)x;
    struct emu m;
    struct fesla_derr e;
    int rc;
    /* from the first MOV on, three commands go unanswered: MOV, its ERR?, the first probe */
    emu_start(&m, "--pty", "--after", "MOV", "--hang-after", "0", "--hang-count", "3", NULL);
    struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    double t[3] = {90, 90, 90};
    int64_t t0 = now_ns();
    assert_int_equal(s->ops->move(s, t, &e), FESLA_E_TIMEOUT);
    assert_true(now_ns() - t0 < 1000000000LL);
    assert_non_null(strstr(e.message, "ERR?"));
    struct fesla_stage_status st;
    t0 = now_ns();
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_TIMEOUT); /* at once, same story */
    assert_true(now_ns() - t0 < 50000000LL);
    assert_non_null(strstr(e.message, "ERR?"));
    assert_int_equal(s->ops->clear_fault(s, &e), FESLA_E_TIMEOUT); /* still silent */
    assert_int_equal(s->ops->clear_fault(s, &e), FESLA_OK);        /* it answers again */
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_int_equal(s->ops->move(s, t, &e), FESLA_OK);
    s->ops->destroy(s);
    emu_stop(&m);
}

static void test_garbage_and_loss(void **x)
{
    (void)x;
    struct emu m;
    struct fesla_derr e;
    int rc;
    emu_start(&m, "--pty", "--after", "POS?", "--garble-after", "0", NULL);
    struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_stage_status st;
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_PROTOCOL);
    assert_non_null(strstr(e.message, "POS?"));
    s->ops->destroy(s);
    emu_stop(&m);

    emu_start(&m, "--pty", "--close-after", "0.5", NULL);
    s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    waitpid(m.pid, NULL, 0); /* the controller is gone */
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_LOST);
    assert_non_null(strstr(e.message, m.where));
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_LOST); /* and stays gone */
    s->ops->safe(s);
    s->ops->destroy(s);
    unlink(m.log);
}

/* A controller that drops the connection (rebooted, cable out and in) is lost until fault.clear
 * connects again, checks it is the same controller and sets it up as before. */
static void test_lost_then_back(void **x)
{
    (void)x;
    struct emu m;
    struct fesla_derr e;
    int rc;
    emu_start(&m, "--tcp", "0", "--close-after", "0.6", NULL); /* every connection, 0.6 s */
    struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 1, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    struct fesla_stage_status st;
    int64_t t0 = now_ns();
    while ((rc = s->ops->status(s, &st, &e)) == FESLA_OK && now_ns() - t0 < 3000000000LL)
        sleep_ms(20);
    assert_int_equal(rc, FESLA_E_LOST);
    assert_int_equal(s->ops->move(s, (double[3]){90, 90, 90}, &e), FESLA_E_LOST);
    assert_int_equal(s->ops->clear_fault(s, &e), FESLA_OK); /* connects again */
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_OK);
    assert_int_equal(s->ops->move(s, (double[3]){90, 90, 90}, &e), FESLA_OK);
    s->ops->destroy(s);
    emu_stop(&m);

    /* gone for good (the pty went with the emulator): clear_fault says so, by name */
    emu_start(&m, "--pty", "--close-after", "0.3", NULL);
    s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, NULL);
    assert_int_equal(rc, FESLA_OK);
    waitpid(m.pid, NULL, 0);
    assert_int_equal(s->ops->status(s, &st, &e), FESLA_E_LOST);
    assert_int_equal(s->ops->clear_fault(s, &e), FESLA_E_LOST);
    assert_non_null(strstr(e.message, m.where));
    s->ops->destroy(s);
    unlink(m.log);
}

/* A typed status with a message, never anything else. */
static void typed(int rc, const struct fesla_derr *e)
{
    assert_true(rc >= FESLA_OK && rc <= FESLA_E_INTERNAL);
    assert_true(rc != FESLA_E_INTERNAL && rc != FESLA_E_NOMEM);
    if (rc)
        assert_true(e->message[0] != 0);
}

/* A controller on a bad cable: one reply in twenty is random bytes, cut short or doubled.
 * Whatever happens, every call ends within its timeouts with a typed error or a result that
 * makes sense, and ASan sees no stray access. Seeds reproduce: gcs-emu --noise SEED 0.05. */
static void test_noisy_link_never_crashes(void **x)
{
    (void)x;
    make_ramp();
    int ok_calls = 0, failed_calls = 0, waves = 0;
    for (int seed = 1; seed <= 48; seed++) {
        char sd[16];
        snprintf(sd, sizeof sd, "%d", seed);
        struct emu m;
        struct fesla_derr e = {0, ""};
        int rc;
        emu_start(&m, "--pty", "--noise", sd, "0.05", NULL);
        int64_t t0 = now_ns();
        struct fesla_stage *s = device(FESLA_KIND_STAGE, &m, 0, &rc, &e, "timeout_ms=40", NULL);
        typed(rc, &e);
        for (int round = 0; s && round < 8; round++) {
            struct fesla_stage_status st;
            rc = s->ops->status(s, &st, &e);
            typed(rc, &e);
            if (rc == FESLA_OK)
                for (int k = 0; k < 3; k++) /* what a good reply says is in range */
                    assert_true(st.position_um[k] >= -1 && st.position_um[k] <= 201);
            ok_calls += rc == FESLA_OK, failed_calls += rc != FESLA_OK;
            if (rc == FESLA_E_TIMEOUT)
                typed(s->ops->clear_fault(s, &e), &e);
            double t[3] = {100, 100.5, 100};
            typed(s->ops->move(s, t, &e), &e);
            struct fesla_wave w = {200, (const double(*)[3])ramp + 400, ramp_lines + 400};
            if ((rc = s->ops->load(s, &w, &e)) == FESLA_OK && (rc = s->ops->start(s, 0, NULL, &e)) == FESLA_OK)
                rc = s->ops->wait(s, 1000, &e);
            typed(rc, &e);
            waves += rc == FESLA_OK;
            static struct fesla_trace_sample tr[RAMP];
            size_t n = 0;
            rc = s->ops->read_trace(s, 0, tr, RAMP, &n, &e);
            typed(rc, &e);
            assert_true(n <= RAMP);
            s->ops->safe(s);
        }
        if (s)
            s->ops->destroy(s);
        assert_true(now_ns() - t0 < 60000000000LL);
        emu_stop(&m);
    }
    printf("# noisy link: %d status calls answered, %d failed typed; %d waves ran\n", ok_calls,
           failed_calls, waves);
    assert_true(ok_calls > 0 && failed_calls > 0 && waves > 0); /* every path was taken */
}

int main(void)
{
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_startup_status_and_move),
        cmocka_unit_test(test_startup_refusals),
        cmocka_unit_test(test_gcs_errors_are_typed),
        cmocka_unit_test(test_wave_on_the_controller_clock),
        cmocka_unit_test(test_shutter_line),
        cmocka_unit_test(test_abort_stops_the_wave),
        cmocka_unit_test(test_silence_fails_fast_until_it_answers_again),
        cmocka_unit_test(test_garbage_and_loss),
        cmocka_unit_test(test_lost_then_back),
        cmocka_unit_test(test_noisy_link_never_crashes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
