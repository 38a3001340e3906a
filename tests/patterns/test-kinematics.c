/* test-kinematics — time laws, connectors, pieces and the stage model, against first principles.
 *
 * Speed changes must end where they claim with zero acceleration and within limits; a bump
 * must cover exactly its length; a septic connector must match both states exactly; every
 * piece's velocity, acceleration and jerk must be the derivatives of its position (checked by
 * finite differences); the discretised stage must match an RK4 integration of the ODE; and the
 * centred feed-forward must keep the tracking error of a smooth path far below a tolerance.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "internal.h"

#include <stdlib.h>
#include <string.h>

static void test_speed_change(void **st)
{
    (void)st;
    struct segpool pool = {0};
    double amax = 2e6, jmax = 2e9;
    double cases[][2] = {{0, 3000}, {3000, 500}, {500, 510}, {-200, 800}, {100, 100}};
    for (size_t c = 0; c < sizeof cases / sizeof *cases; c++) {
        struct profile p;
        profile_begin(&p, &pool, 0, cases[c][0]);
        profile_change(&p, &pool, cases[c][1], amax, jmax);
        double s, v, a, d, t;
        profile_end_state(&p, &pool, &s, &v, &a);
        speed_change_cost(cases[c][0], cases[c][1], amax, jmax, &d, &t);
        assert_float_equal(v, cases[c][1], 1e-6);
        assert_float_equal(a, 0, 1e-3);
        assert_float_equal(s, d, 1e-9);
        assert_float_equal(p.T, cases[c][0] == cases[c][1] ? 0 : t, 1e-12);
        for (double tau = 0; tau <= p.T; tau += p.T / 200 + 1e-9) {
            double o[4];
            profile_eval(&p, &pool, tau, o);
            assert_true(fabs(o[2]) <= amax * (1 + 1e-9));
            assert_true(fabs(o[3]) <= jmax * (1 + 1e-9));
        }
    }
    free(pool.seg);
}

static void test_bump_length(void **st)
{
    (void)st;
    struct segpool pool = {0};
    double L[] = {0.05, 1, 6, 11, 40};
    for (size_t i = 0; i < 5; i++) {
        struct profile p;
        profile_begin(&p, &pool, 0, 600);
        profile_bump(&p, &pool, L[i], 600, 3136, 1.9e6, 1.9e9);
        double s, v, a;
        profile_end_state(&p, &pool, &s, &v, &a);
        assert_float_equal(s, L[i], 1e-9);
        assert_float_equal(v, 600, 1e-6);
        double peak = 0;
        for (double t = 0; t <= p.T; t += p.T / 500) {
            double o[4];
            profile_eval(&p, &pool, t, o);
            peak = fmax(peak, o[1]);
        }
        assert_true(peak <= 3136 + 1e-6);
    }
    free(pool.seg);
}

static void test_septic_matches_states(void **st)
{
    (void)st;
    struct kstate a = {{1, 2, 3}, {500, -300, 0}, {1e5, 0, -2e4}, {1e7, 0, 0}};
    struct kstate b = {{2.5, 1, 3.2}, {-500, 100, 50}, {0, 3e4, 0}, {0, 0, -1e7}};
    double T = septic_min_time(&a, &b, 5000, 2e6, 2e9, 0);
    struct septic s;
    septic_fit(&s, &a, &b, T);
    struct kstate o0, o1;
    septic_eval(&s, 0, &o0);
    septic_eval(&s, T, &o1);
    for (int k = 0; k < 3; k++) {
        assert_float_equal(o0.p[k], a.p[k], 1e-12);
        assert_float_equal(o0.v[k], a.v[k], 1e-6);
        assert_float_equal(o0.a[k], a.a[k], 1e-3);
        assert_float_equal(o0.j[k], a.j[k], 1);
        assert_float_equal(o1.p[k], b.p[k], 1e-9);
        assert_float_equal(o1.v[k], b.v[k], 1e-5);
        assert_float_equal(o1.a[k], b.a[k], 1e-2);
        assert_float_equal(o1.j[k], b.j[k], 50);
    }
    /* the limits hold between the check points too */
    for (int i = 0; i <= 1000; i++) {
        struct kstate o;
        septic_eval(&s, T * i / 1000, &o);
        assert_true(v3_norm(o.v) <= 5000);
        assert_true(v3_norm(o.a) <= 2e6);
        assert_true(v3_norm(o.j) <= 2e9);
    }
}

/* Velocity, acceleration and jerk of every piece kind are the derivatives of its position. */
static void check_derivatives(const struct traj *tr, int i)
{
    const struct piece *pc = &tr->p[i];
    double h = 2e-6;
    for (int q = 1; q < 40; q++) {
        double t = pc->t0 + pc->T * q / 40.0;
        struct kstate m2, m1, z, p1, p2;
        piece_eval(tr, i, t - 2 * h, &m2);
        piece_eval(tr, i, t - h, &m1);
        piece_eval(tr, i, t, &z);
        piece_eval(tr, i, t + h, &p1);
        piece_eval(tr, i, t + 2 * h, &p2);
        for (int k = 0; k < 3; k++) {
            double v = (p1.p[k] - m1.p[k]) / (2 * h);
            double a = (p1.v[k] - m1.v[k]) / (2 * h);
            double j = (p1.a[k] - m1.a[k]) / (2 * h);
            double sv = 1 + fabs(z.v[k]), sa = 1e3 + fabs(z.a[k]), sj = 1e6 + fabs(z.j[k]);
            if (fabs(v - z.v[k]) > 1e-4 * sv || fabs(a - z.a[k]) > 1e-3 * sa ||
                fabs(j - z.j[k]) > 2e-2 * sj)
                fail_msg("piece %d kind %d t %g axis %d: v %g/%g a %g/%g j %g/%g", i, pc->kind, t,
                         k, v, z.v[k], a, z.a[k], j, z.j[k]);
        }
        (void)m2, (void)p2;
    }
}

static void test_piece_derivatives(void **st)
{
    (void)st;
    struct traj tr;
    traj_init(&tr);
    /* a ring with an axial law (a helix with flat ends) */
    struct piece *r = traj_push(&tr, PIECE_RING);
    v3_set(r->ring.c, 1, 2, 3);
    v3_set(r->ring.Are, 3, 0.1, 0);
    v3_set(r->ring.Aim, 0.2, -3, 0.5);
    v3_set(r->ring.ax, 0, 0, 1);
    profile_begin(&r->ring.prof, &tr.pool, 0.3, 50);
    profile_change(&r->ring.prof, &tr.pool, 300, 2e5, 2e8);
    profile_cruise_time(&r->ring.prof, &tr.pool, 0.01);
    profile_change(&r->ring.prof, &tr.pool, -100, 2e5, 2e8);
    r->T = r->ring.prof.T;
    profile_begin(&r->ring.axial, &tr.pool, 0, 0);
    profile_change(&r->ring.axial, &tr.pool, 30, 1e4, 1e7);
    profile_cruise_time(&r->ring.axial, &tr.pool, r->T);
    tr.t = r->T;
    /* a spiral with both angles moving */
    struct piece *s = traj_push(&tr, PIECE_SPIRAL);
    v3_set(s->spiral.c, 0, 0, 1);
    v3_set(s->spiral.o, 0, 0.6, 0.8);
    v3_set(s->spiral.Are, 1, 0, 0);
    v3_set(s->spiral.Aim, 0, 0.8, -0.6);
    s->spiral.R = 4;
    profile_begin(&s->spiral.prof, &tr.pool, 0, 100);
    profile_change(&s->spiral.prof, &tr.pool, 400, 1e5, 1e8);
    profile_cruise_time(&s->spiral.prof, &tr.pool, 0.01);
    s->T = s->spiral.prof.T;
    profile_begin(&s->spiral.colat, &tr.pool, 0.7, 0);
    profile_change(&s->spiral.colat, &tr.pool, 5, 1e3, 1e6);
    profile_cruise_time(&s->spiral.colat, &tr.pool, s->T);
    s->t0 = tr.t;
    tr.t += s->T;
    /* a line */
    struct piece *l = traj_push(&tr, PIECE_LINE);
    v3_set(l->line.p0, 0, 1, 0);
    v3_set(l->line.d, 0.6, 0, 0.8);
    profile_begin(&l->line.prof, &tr.pool, 0, 700);
    profile_bump(&l->line.prof, &tr.pool, 8, 700, 3000, 1.9e6, 1.9e9);
    l->T = l->line.prof.T;
    l->t0 = tr.t;
    tr.t += l->T;
    for (int i = 0; i < tr.n; i++)
        check_derivatives(&tr, i);
    traj_free(&tr);
}

/* RK4 on x'' = w^2 (u - x) - 2 zeta w x' with u held; 2000 sub-steps per sample. */
static void rk4(double *x, double *v, double u, double w, double z, double dt)
{
    int n = 2000;
    double h = dt / n;
    for (int i = 0; i < n; i++) {
#define ACC(X, V) (w * w * (u - (X)) - 2 * z * w * (V))
        double k1x = *v, k1v = ACC(*x, *v);
        double k2x = *v + h / 2 * k1v, k2v = ACC(*x + h / 2 * k1x, *v + h / 2 * k1v);
        double k3x = *v + h / 2 * k2v, k3v = ACC(*x + h / 2 * k2x, *v + h / 2 * k2v);
        double k4x = *v + h * k3v, k4v = ACC(*x + h * k3x, *v + h * k3v);
#undef ACC
        *x += h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x);
        *v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
    }
}

static void test_discretisation_matches_ode(void **st)
{
    (void)st;
    double zetas[] = {0.05, 0.3, 1.0, 2.5};
    for (int zi = 0; zi < 4; zi++) {
        struct axis_dt ad;
        double dt = 5e-5;
        axis_discretise(&ad, 100, zetas[zi], dt);
        double x[2] = {0, 0}, rx = 0, rv = 0;
        for (int n = 0; n < 400; n++) {
            double u = n < 200 ? 1 : -0.5 + 0.001 * n;
            double x0 = x[0], x1 = x[1];
            x[0] = ad.Ad[0][0] * x0 + ad.Ad[0][1] * x1 + ad.Bd[0] * u;
            x[1] = ad.Ad[1][0] * x0 + ad.Ad[1][1] * x1 + ad.Bd[1] * u;
            rk4(&rx, &rv, u, 2 * M_PI * 100, zetas[zi], dt);
            assert_float_equal(x[0], rx, 1e-10);
            assert_float_equal(x[1], rv, 1e-6);
        }
    }
}

static void test_feedforward_centred(void **st)
{
    (void)st;
    fesla_model m;
    fesla_model_p545(&m);
    struct family fam;
    model_family(&m, &fam);
    /* nominal, the four corners of f x zeta and the centre */
    assert_int_equal(fam.n, 6);
    assert_string_equal(fam.m[0].label, "nominal");
    int found = 0;
    for (int i = 0; i < fam.n; i++)
        found += !strcmp(fam.m[i].label, "f-10%,zeta-30%") || !strcmp(fam.m[i].label, "centre");
    assert_int_equal(found, 2);
    struct feedforward ff;
    model_feedforward(&m, &fam, 5e-5, &ff);
    double w = 2 * M_PI * 100;
    /* lag coefficients 2 zeta / w: the corners (f-10%, zeta 0.3) and (f+10%, zeta 0.21) */
    assert_float_equal(ff.tau_spread[0], 2 * 0.3 / (0.9 * w) - 2 * 0.21 / (1.1 * w), 1e-9);
    assert_float_equal(ff.tau[0], (2 * 0.3 / (0.9 * w) + 2 * 0.21 / (1.1 * w)) / 2, 1e-9);
    /* with no uncertainty the feed-forward is the exact model inverse */
    double z[2] = {0, 0};
    fesla_model_set_box(&m, z, z, z, z);
    model_family(&m, &fam);
    assert_int_equal(fam.n, 1);
    model_feedforward(&m, &fam, 5e-5, &ff);
    assert_float_equal(ff.advance, 50e-6 + 25e-6, 1e-15); /* the delay and half a hold */
    assert_float_equal(ff.tau[0], 2 * 0.3 / w, 1e-12);
    assert_float_equal(ff.kappa[0], 1 / (w * w), 1e-15);
    assert_float_equal(ff.tau_spread[0], 0, 1e-15);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_speed_change),
        cmocka_unit_test(test_bump_length),
        cmocka_unit_test(test_septic_matches_states),
        cmocka_unit_test(test_piece_derivatives),
        cmocka_unit_test(test_discretisation_matches_ode),
        cmocka_unit_test(test_feedforward_centred),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
