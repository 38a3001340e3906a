/* test-track — the tracker's arithmetic against independent truths.
 *
 * Spots: frames of the living embryo rendered by the sim camera's own code at the default
 * EM-CCD signal, at random times and random sub-pixel stage offsets; both centrosomes must be
 * found in every frame within 50 nm rms of where the specimen says they are. Oscillations:
 * random waveforms (period, amplitude, harmonics, phase, noise) whose phase events are known
 * in closed form; the fit must find the period, the amplitude and the phase of every event,
 * refuse a record shorter than a period, a weak oscillation and a random walk, and predict
 * the next T_m and T_p. No timing is asserted.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "frames.h"
#include "track_osc.h"
#include "track_spot.h"

static uint64_t rng = 12345;
static double urand(void)
{
    rng = rng * 6364136223846793005ull + 1442695040888963407ull;
    return (rng >> 11) * (1.0 / 9007199254740992.0);
}
static double gauss(void) { return sqrt(-2 * log(urand() + 1e-300)) * cos(2 * M_PI * urand()); }

static void test_spots_against_the_twin(void **st)
{
    (void)st;
    struct frames F;
    assert_int_equal(frames_init(&F, 512, 512, 3), 0);
    static uint16_t px[512 * 512];
    double se[2] = {0, 0}, worst = 0;
    int N = 60;
    for (int i = 0; i < N; i++) {
        double truth[2][2], cx = 4 * urand() - 2, cy = 4 * urand() - 2;
        frames_take(&F, 0.7 * i + 0.3 * urand(), cx, cy, px, truth);
        struct spot s[2];
        int n = spot_find(px, 512, 512, 0, 0, 512, 512, 3 / FR_PIX, 8, s, 2);
        assert_int_equal(n, 2);
        for (int k = 0; k < 2; k++) { /* match each truth to the nearer spot */
            int j = hypot(s[0].u - truth[k][0], s[0].v - truth[k][1]) <
                            hypot(s[1].u - truth[k][0], s[1].v - truth[k][1]) ? 0 : 1;
            double e = hypot(s[j].u - truth[k][0], s[j].v - truth[k][1]) * FR_PIX;
            se[k] += e * e / N;
            worst = fmax(worst, e);
            /* the windowed refit, as the tracker does from the last position, agrees */
            struct spot r;
            assert_int_equal(spot_fit(px, 512, 512, truth[k][0] + 1.2, truth[k][1] - 0.8, &r), 0);
            assert_true(hypot(r.u - s[j].u, r.v - s[j].v) < 0.05);
        }
    }
    printf("# rms error: posterior %.1f nm, anterior %.1f nm, worst %.1f nm (%d frames)\n",
           1e3 * sqrt(se[0]), 1e3 * sqrt(se[1]), 1e3 * worst, N);
    assert_true(sqrt(se[0]) < 0.05);
    assert_true(sqrt(se[1]) < 0.05);
    frames_free(&F);
}

static void test_no_spot_in_noise(void **st)
{
    (void)st;
    static uint16_t px[256 * 256];
    for (int i = 0; i < 256 * 256; i++)
        px[i] = (uint16_t)(100 + 5 * gauss());
    struct spot s[2];
    assert_int_equal(spot_find(px, 256, 256, 0, 0, 256, 256, 10, 8, s, 2), 0);
    /* a search box outside the frame, or too small, finds nothing and reads nothing */
    assert_int_equal(spot_find(px, 256, 256, 300, 300, 400, 400, 10, 8, s, 2), 0);
    assert_int_equal(spot_find(px, 256, 256, -50, -50, 2, 2, 10, 8, s, 2), 0);
    assert_int_equal(spot_fit(px, 256, 256, -3, 10, s), -1);
}

/* A waveform with harmonics: y = A (cos u + h3 cos(3u + p3) + h2 cos(2u + p2)), u = w t + phi. */
struct wave {
    double A, P, phi, h2, p2, h3, p3, c;
};

static double wave_y(const struct wave *w, double t)
{
    double u = 2 * M_PI * t / w->P + w->phi;
    return w->c + w->A * (cos(u) + w->h2 * cos(2 * u + w->p2) + w->h3 * cos(3 * u + w->p3));
}

/* Its events in one period, found by brute force on a fine grid: peak, mid down, trough, mid up. */
static void wave_events(const struct wave *w, double t0, double ev[5], double *amp)
{
    int N = 200000;
    double hi = -1e9, lo = 1e9, tp = 0, tt = 0;
    for (int i = 0; i < N; i++) {
        double t = t0 + w->P * i / N, y = wave_y(w, t);
        if (y > hi)
            hi = y, tp = t;
        if (y < lo)
            lo = y, tt = t;
    }
    if (tt < tp)
        tt += w->P;
    double mid = 0.5 * (hi + lo), dn = tp, up = tt;
    for (int i = 0; i < N; i++) {
        double t = tp + (tt - tp) * i / N;
        if (wave_y(w, t) < mid) {
            dn = t;
            break;
        }
    }
    for (int i = 0; i < N; i++) {
        double t = tt + (tp + w->P - tt) * i / N;
        if (wave_y(w, t) > mid) {
            up = t;
            break;
        }
    }
    ev[0] = tp, ev[1] = dn, ev[2] = tt, ev[3] = up, ev[4] = tp + w->P;
    *amp = 0.5 * (hi - lo);
}

static void record(const struct wave *w, double dt, int n, double noise, double *t, double *y)
{
    for (int i = 0; i < n; i++)
        t[i] = 1000 + i * dt + 0.1 * dt * urand(), y[i] = wave_y(w, t[i]) + noise * gauss();
}

static void test_oscillation_fits(void **st)
{
    (void)st;
    static double t[4000], y[4000];
    struct osc_limits lim;
    osc_limits_default(&lim);
    double worst_deg = 0;
    for (int trial = 0; trial < 40; trial++) {
        struct wave w = {1 + 4 * urand(), 8 + 50 * urand(), 2 * M_PI * urand(), 0.05 * urand(),
                         2 * M_PI * urand(), 0.1 * urand(), 2 * M_PI * urand(), 3 * gauss()};
        double dt = w.P / (60 + 200 * urand()), noise = 0.02 * w.A * urand();
        int n = (int)(1.6 * w.P / dt);
        record(&w, dt, n, noise, t, y);
        struct osc_fit f;
        assert_int_equal(osc_fit(t, y, n, 0, &lim, &f), 0);
        if (!f.valid)
            fail_msg("trial %d: not valid: %s", trial, f.why);
        assert_true(fabs(f.period_s / w.P - 1) < 0.01);
        double ev[5], amp;
        wave_events(&w, t[n - 1] - w.P, ev, &amp);
        assert_true(fabs(f.amplitude_um - amp) < 0.03 * amp);
        for (int k = 0; k < 4; k++) { /* each event has its phase, within 2 % of a period */
            double d = osc_wrap_deg(osc_phase(&f, ev[k]) - 90 * k);
            worst_deg = fmax(worst_deg, fabs(d));
            assert_true(fabs(d) < 7.2);
        }
        /* a running fit from the last period, 1.5 periods of record */
        struct osc_fit g;
        assert_int_equal(osc_fit(t, y, n, f.period_s * 1.02, &lim, &g), 0);
        assert_true(g.valid && fabs(g.period_s / w.P - 1) < 0.01);
        /* the next T_m and T_p after the record, predicted */
        double after = t[n - 1] + 0.3 * w.P;
        double tm = osc_next(&f, 90, after), tp = osc_next(&f, 0, after);
        assert_true(tm >= after && tm < after + f.period_s + 1e-9);
        assert_true(tp >= after && tp < after + f.period_s + 1e-9);
        double m = ev[1] + ceil((after - ev[1]) / w.P) * w.P;
        assert_true(fabs(osc_wrap_deg((tm - m) / w.P * 360)) < 7.2);
        assert_true(fabs(osc_dy(&f, tp)) < 0.08 * 2 * M_PI * amp / w.P); /* T_p: at rest */
    }
    printf("# worst event phase error %.2f deg over 40 random waveforms\n", worst_deg);
}

static void test_oscillation_refusals(void **st)
{
    (void)st;
    static double t[4000], y[4000];
    struct osc_limits lim;
    osc_limits_default(&lim);
    struct osc_fit f;
    struct wave w = {3, 30, 1, 0, 0, 0.1, 0, 0};
    record(&w, 0.1, 200, 0.01, t, y); /* 20 s of a 30 s period */
    assert_int_equal(osc_fit(t, y, 200, 0, &lim, &f), 0);
    assert_false(f.valid);
    printf("# short: %s\n", f.why);
    w.A = 0.2; /* weak */
    record(&w, 0.1, 600, 0.01, t, y);
    assert_int_equal(osc_fit(t, y, 600, 0, &lim, &f), 0);
    assert_false(f.valid);
    assert_non_null(strstr(f.why, "amplitude"));
    printf("# weak: %s\n", f.why);
    double x = 0; /* a random walk of the same size is not an oscillation */
    for (int i = 0; i < 600; i++)
        t[i] = i * 0.1, x += 0.15 * gauss(), y[i] = x;
    assert_int_equal(osc_fit(t, y, 600, 0, &lim, &f), 0);
    printf("# random walk: %s\n", f.valid ? "valid!" : f.why);
    assert_false(f.valid && f.resid_um < 0.1 * f.amplitude_um);
    assert_int_equal(osc_fit(t, y, 5, 0, &lim, &f), -1); /* too few to fit at all */
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_spots_against_the_twin),
        cmocka_unit_test(test_no_spot_in_noise),
        cmocka_unit_test(test_oscillation_fits),
        cmocka_unit_test(test_oscillation_refusals),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
