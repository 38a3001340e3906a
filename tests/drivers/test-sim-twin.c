/* test-sim-twin — the sim camera films the living embryo, and a cut changes how it moves.
 *
 * The centrosomes are located in the camera's frames (a background-subtracted centroid) and
 * compared with an independent run of the twin library with the same parameters, started at
 * the camera's creation: the picture must move exactly as the model does, in real time. Then a
 * cut through the pulses of a real wave on the sim stage must sever the MTs below the
 * posterior centrosome, which must then move up, away from the cut, relative to the uncut
 * model. And the twin's own refusals come through the camera's options.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>
#include <stdbool.h>

#include <cmocka.h>

#include "fesla-twin.h"
#include "simtest.h"

#define DEV(kind, world, ...) sim_device(kind, world, ##__VA_ARGS__, NULL)
#define PIX 0.267

static uint16_t buf[512 * 512];

static void configure(struct fesla_camera *c, double exp_s, double int_s)
{
    struct fesla_camera_settings s = {exp_s, int_s, {0, 0, 512, 512}, 1, 300,
                                      FESLA_TRIGGER_INTERNAL};
    struct fesla_derr e;
    if (c->ops->configure(c, &s, &e))
        fail_msg("configure: %s", e.message);
}

/* The spot near pixel (cx, cy): brightest 3x3 within +-r, then a centroid over 9x9 above the
 * window's median. Returns y in um (specimen frame, stage at home). */
static double locate_y(const struct fesla_frame *f, int cx, int cy, int r, double *x_um)
{
    double best = -1;
    int bx = cx, by = cy;
    for (int y = cy - r; y <= cy + r; y++)
        for (int x = cx - 12; x <= cx + 12; x++) {
            double s = 0;
            for (int j = -1; j <= 1; j++)
                for (int i = -1; i <= 1; i++)
                    s += buf[(size_t)(y + j) * f->width + x + i];
            if (s > best)
                best = s, bx = x, by = y;
        }
    double vals[81];
    int n = 0;
    for (int j = -4; j <= 4; j++)
        for (int i = -4; i <= 4; i++)
            vals[n++] = buf[(size_t)(by + j) * f->width + bx + i];
    for (int a = 1; a < n; a++) /* median by insertion */
        for (int b = a; b > 0 && vals[b] < vals[b - 1]; b--) {
            double t = vals[b];
            vals[b] = vals[b - 1], vals[b - 1] = t;
        }
    double bg = vals[n / 2], sw = 0, sx = 0, sy = 0;
    for (int j = -4; j <= 4; j++)
        for (int i = -4; i <= 4; i++) {
            double v = buf[(size_t)(by + j) * f->width + bx + i] - bg;
            if (v > 0)
                sw += v, sx += v * (bx + i), sy += v * (by + j);
        }
    if (x_um)
        *x_um = (sx / sw + 0.5 - 256) * PIX;
    return (sy / sw + 0.5 - 256) * PIX;
}

/* The model the camera runs, run here on its own: axisymmetric, warmed up as the camera does. */
static fesla_twin *reference(double M, double y0)
{
    fesla_twin_params p;
    fesla_twin_params_default(&p);
    p.M = M;
    fesla_twin_config c;
    fesla_twin_config_default(&c);
    c.n_polar = 48, c.dt = 0.1;
    fesla_twin *t = fesla_twin_new(&p, &c, y0, NULL);
    assert_non_null(t);
    fesla_twin_advance(t, 300);
    return t;
}

static double ref_y(fesla_twin *t, double s)
{
    fesla_twin_advance(t, 300 + s);
    fesla_twin_state st;
    fesla_twin_state_get(t, &st);
    return st.y_um;
}

static int grab(struct fesla_camera *c, struct fesla_frame *f)
{
    struct fesla_derr e;
    memset(f, 0, sizeof *f);
    f->pixels = buf;
    f->capacity = sizeof buf / sizeof *buf;
    return c->ops->read_frame(c, f, 3000, &e);
}

static void test_camera_films_the_twin(void **st)
{
    (void)st;
    devtest_loader(); /* the modules scanned first */
    /* the camera's clock starts somewhere inside its creation: [t0, t1] */
    int64_t t0 = now_ns();
    struct fesla_camera *c = (struct fesla_camera *)DEV(FESLA_KIND_CAMERA, "twin-film");
    int64_t t1 = now_ns();
    fesla_twin *post = reference(700, 3), *ant = reference(520, -3);
    struct fesla_derr e;
    configure(c, 0.02, 0.1);
    sleep_ms(1200); /* idle: the embryo lives on */
    assert_int_equal(c->ops->start(c, 30, &e), FESLA_OK);
    struct fesla_frame f;
    double t[30], gy[2][30], xpost = 0;
    for (int k = 0; k < 30; k++) {
        int rc = grab(c, &f);
        assert_true(rc == FESLA_OK || rc == FESLA_E_OVERRUN);
        t[k] = (f.t_start_ns + f.exposure_s * 0.5e9 - t0) * 1e-9;
        double yp = ref_y(post, t[k]), ya = ref_y(ant, t[k]), xp, xa;
        gy[1][k] = locate_y(&f, 256, 256 + (int)lround(yp / PIX), 6, &xp);
        gy[0][k] = locate_y(&f, 256 - 45, 256 + (int)lround(ya / PIX), 6, &xa);
        xpost += xp / 30;
    }
    /* the best start within [t0, t1], then the errors */
    double best = INFINITY, err2[2] = {0, 0}, lo = 1e9, hi = -1e9, span = (t1 - t0) * 1e-9;
    fesla_twin *ref[2] = {ant, post};
    for (double d = 0; d <= span + 1e-9; d += fmax(span / 40, 1e-4)) {
        double s2[2] = {0, 0};
        for (int a = 0; a < 2; a++) {
            fesla_twin_free(ref[a]);
            ref[a] = reference(a ? 700 : 520, a ? 3 : -3);
            for (int k = 0; k < 30; k++) {
                double m = ref_y(ref[a], t[k] - d);
                s2[a] += (gy[a][k] - m) * (gy[a][k] - m) / 30;
                if (a)
                    lo = fmin(lo, m), hi = fmax(hi, m);
            }
        }
        if (s2[0] + s2[1] < best)
            best = s2[0] + s2[1], err2[0] = s2[0], err2[1] = s2[1];
    }
    ant = ref[0], post = ref[1];
    printf("# rms: posterior %.3f um, anterior %.3f um (clock start within %.0f ms); moved %.2f um\n",
           sqrt(err2[1]), sqrt(err2[0]), span * 1e3, hi - lo);
    assert_true(hi - lo > 0.5);      /* it moves */
    assert_true(sqrt(err2[0]) < 0.05); /* as the model does */
    assert_true(sqrt(err2[1]) < 0.05);
    assert_true(fabs(xpost) < 0.1); /* along y only */
    c->ops->destroy(c);
    fesla_twin_free(post), fesla_twin_free(ant);
}

/* A plane of pulses 4.5 um below the posterior centrosome, through a real wave. */
static void test_cut_below_moves_it_up(void **st)
{
    (void)st;
    struct fesla_stage *s = DEV(FESLA_KIND_STAGE, "twin-cut", "noise_um=0");
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, "twin-cut");
    struct fesla_shutter *sh = DEV(FESLA_KIND_SHUTTER, "twin-cut", "lease_ms=0");
    int64_t ta = now_ns();
    struct fesla_camera *c = (struct fesla_camera *)DEV(FESLA_KIND_CAMERA, "twin-cut");
    int64_t t0 = (ta + now_ns()) / 2, slack_ns = (now_ns() - ta) / 2; /* its clock's start */
    fesla_twin *post = reference(700, 3);
    struct fesla_derr e;
    configure(c, 0.02, 0.1);
    /* where the centrosome will be when the wave runs, about 0.3 s from now */
    double t_cut = (now_ns() - t0) * 1e-9 + 0.3, yc = ref_y(post, t_cut);
    size_t N = 12000;
    double(*p)[3] = malloc(N * sizeof *p);
    uint8_t *l = calloc(N, 1);
    for (size_t i = 0; i < N; i++) {
        /* 11 lines across x at z = -2.5 .. 2.5, serpentine; stage = 100 - specimen */
        int line = (int)(i * 11 / N);
        double u = (double)(i - line * N / 11) / (N / 11.0), x = -4 + 8 * (line % 2 ? 1 - u : u);
        p[i][0] = 100 - x;
        p[i][1] = 100 - (yc - 4.5);
        p[i][2] = 100 - (-2.5 + 0.5 * line);
        l[i] = u > 0.05 && u < 0.95 ? FESLA_LINE_GATE : 0;
    }
    struct fesla_wave w = {N, (const double(*)[3])p, l};
    assert_int_equal(c->ops->start(c, 0, &e), FESLA_OK);
    assert_int_equal(s->ops->move(s, p[0], &e), FESLA_OK); /* the wave starts where it is */
    assert_int_equal(sh->ops->open(sh, 0, &e), FESLA_OK);
    assert_int_equal(s->ops->load(s, &w, &e), FESLA_OK);
    while ((now_ns() - t0) * 1e-9 < t_cut)
        sleep_ms(1);
    assert_int_equal(s->ops->start(s, 0, NULL, &e), FESLA_OK);
    assert_int_equal(s->ops->wait(s, 5000, &e), FESLA_OK);
    sh->ops->close(sh, &e);
    struct fesla_gate_status gs;
    assert_int_equal(g->ops->status(g, &gs, &e), FESLA_OK);
    assert_true(gs.delivered > 3000);
    double home[3] = {100, 100, 100};
    assert_int_equal(s->ops->move(s, home, &e), FESLA_OK);
    /* frames for 3 s after the cut: the centrosome ends above where the uncut model is */
    struct fesla_frame f;
    double dev = 0, t = 0;
    while (t < t_cut + 0.6 + 3) {
        int rc = grab(c, &f);
        assert_true(rc == FESLA_OK || rc == FESLA_E_OVERRUN);
        t = (f.t_start_ns + f.exposure_s * 0.5e9 - t0) * 1e-9;
        double yp = ref_y(post, t);
        /* the stage carries the specimen: pixel y is specimen y - (100 - stage) */
        double sx = 100 - f.stage_um[0], sy = 100 - f.stage_um[1];
        int px = 256 - (int)lround(sx / PIX), py = 256 + (int)lround((yp - sy) / PIX);
        bool home = fabs(sx) + fabs(sy) + fabs(100 - f.stage_um[2]) < 0.05;
        if (!home) /* out of focus, or moving */
            continue;
        dev = locate_y(&f, px, py, 20, NULL) + sy - yp;
        if (t < t_cut - 0.05) /* before the cut: as the model (within its clock's slack) */
            assert_true(fabs(dev) < 0.1 + 1.5 * slack_ns * 1e-9);
    }
    printf("# 3 s after the cut the centrosome is %.2f um above the uncut model\n", dev);
    assert_true(dev > 0.5);
    free(p), free(l);
    c->ops->destroy(c), sh->ops->destroy(sh), g->ops->destroy(g), s->ops->destroy(s);
    fesla_twin_free(post);
}

static void test_twin_options_refused(void **st)
{
    (void)st;
    int rc;
    struct fesla_derr e = {0, ""};
    void *d = devtest_create("sim", FESLA_KIND_CAMERA, &rc, &e, "world=twin-bad", "twin_r=20", NULL);
    assert_null(d);
    printf("# %s\n", e.message);
    assert_non_null(strstr(e.message, "twin_r: must be smaller than the cell radius W (got 20)"));
    d = devtest_create("sim", FESLA_KIND_CAMERA, &rc, &e, "world=twin-bad", "twin_kappa=-1", NULL);
    assert_null(d);
    assert_non_null(strstr(e.message, "twin_kappa"));
    /* a stochastic twin films too */
    d = devtest_create("sim", FESLA_KIND_CAMERA, &rc, &e, "world=twin-sto", "twin_stochastic=true",
                       NULL);
    assert_non_null(d);
    ((struct fesla_camera *)d)->ops->destroy(d);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_camera_films_the_twin),
        cmocka_unit_test(test_cut_below_moves_it_up),
        cmocka_unit_test(test_twin_options_refused),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
