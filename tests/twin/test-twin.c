/* test-twin — the digital twin against the paper's analytic results, and its numerics.
 *
 * The linear stability analysis of STAR Methods II.iv is exact for the continuum model, so the
 * simulated model must converge to it: the impingement rate and bound probability at the centre,
 * the Hopf onset M_c and the period there, the centring spring k_s and the centring time. The
 * checks recompute each analytic quantity here from first principles (not through the
 * library's linear.c), measure the simulated one, and show convergence in the time step and the
 * number of bands. Random parameter sets around Table S1 check that this holds beyond the one
 * example. Then the stochastic version against the mean-field one, cuts, and bad input.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fesla-twin.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint64_t rng = 0x2545F4914F6CDD1Dull;
static double urand(void)
{
    rng ^= rng << 13, rng ^= rng >> 7, rng ^= rng << 17;
    return (rng >> 11) * (1.0 / 9007199254740992.0);
}

/* The paper's closed forms, written out again from the text (not from linear.c). */
struct theory {
    double om, P, B, Mc, wc, Os;
};
static struct theory theory(const fesla_twin_params *p)
{
    struct theory t;
    /* cone of half-angle atan(r/W): solid-angle fraction (1 - cos)/2 */
    double chi = (1 - cos(atan(p->r / p->W))) / 2;
    t.om = p->Vg * chi * p->gamma / p->Vg * exp(-p->W * p->lambda / p->Vg);
    t.Os = t.om + p->kappa;
    t.P = t.om / t.Os;
    /* B = W lambda / Vg - W chi'(W)/chi(W), chi' by a central difference */
    double h = 1e-4 * p->W;
    double cp = (1 - cos(atan(p->r / (p->W + h)))) / 2, cm = (1 - cos(atan(p->r / (p->W - h)))) / 2;
    t.B = p->W * p->lambda / p->Vg - p->W * (cp - cm) / (2 * h) / chi;
    t.Mc = 3 * p->eta * t.Os * t.Os / (p->f0 * t.om) * p->Vg * p->W / (p->kappa * p->W - 2 * p->Vg);
    t.wc = sqrt(2 * t.Mc * p->f0 / (3 * p->W * p->eta) * (t.om - p->kappa * t.P * t.B / 2));
    return t;
}

static fesla_twin_params table_s1(double M)
{
    fesla_twin_params p;
    fesla_twin_params_default(&p);
    p.M = M;
    return p;
}

static fesla_twin_config grid(int n, double dt)
{
    fesla_twin_config c;
    fesla_twin_config_default(&c);
    c.n_polar = n;
    c.dt = dt;
    return c;
}

static void test_table_s1_steady_state(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(500);
    fesla_twin_linear L;
    assert_int_equal(fesla_twin_linearise(&p, &L, NULL), 0);
    struct theory t = theory(&p);
    assert_float_equal(L.omega_bar, t.om, 1e-12 * t.om);
    assert_float_equal(L.P_bar, t.P, 1e-12);
    assert_float_equal(L.B, t.B, 1e-6);
    /* the paper's approximate Omega and "M_c ~ 550" */
    assert_float_equal(L.omega_bar_paper, 475 / 4.0 * pow(0.65 / 15, 2) * exp(-0.75), 1e-12);
    assert_true(fabs(L.M_c_paper - 550) < 0.01 * 550);
    assert_true(fabs(L.M_c - t.Mc) < 1e-9 * t.Mc);

    /* the impingement rate by Monte Carlo of the MTs themselves: random directions, exponential
     * lengths of mean Vg/lambda; those aimed at the disc that live to reach it */
    long hits = 0, N = 4000000;
    double cosmax = cos(atan(p.r / p.W));
    for (long i = 0; i < N; i++) {
        double u = 2 * urand() - 1, len = -p.Vg / p.lambda * log(1 - urand());
        hits += u > cosmax && len > p.W;
    }
    double rate = p.gamma * (double)hits / N, sd = p.gamma * sqrt((double)hits) / N;
    assert_true(fabs(rate - L.omega_bar) < 4 * sd);

    /* the simulated bound fraction at the centre stays at P_bar */
    fesla_twin_config c = grid(64, 0);
    fesla_twin *tw = fesla_twin_new(&p, &c, 0, NULL);
    assert_non_null(tw);
    fesla_twin_advance(tw, 500);
    fesla_twin_state s;
    fesla_twin_state_get(tw, &s);
    assert_float_equal(s.bound, t.P, 1e-12);
    assert_float_equal(s.y_um, 0, 1e-12);
    fesla_twin_free(tw);
}

/* Numerical onset at a resolution, with its period. */
static fesla_twin_onset onset(const fesla_twin_params *p, int n, double dt)
{
    fesla_twin_config c = grid(n, dt);
    fesla_twin_onset o;
    fesla_twin_error e;
    int rc = fesla_twin_find_onset(p, &c, &o, &e);
    if (rc)
        fprintf(stderr, "%s: %s (got %s)\n", e.field, e.problem, e.value);
    assert_int_equal(rc, 0);
    return o;
}

static void test_hopf_onset_and_convergence(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(700);
    struct theory t = theory(&p);
    fesla_twin_onset conv = onset(&p, 512, 0.02);
    printf("# converged (n 512, dt 0.02): M_c %.3f (analytic %.3f), period %.4f s (%.4f)\n",
           conv.M_c, t.Mc, conv.period_s, 2 * M_PI / t.wc);
    assert_true(fabs(conv.M_c - t.Mc) < 2e-4 * t.Mc);
    assert_true(fabs(conv.period_s - 2 * M_PI / t.wc) < 5e-4 * conv.period_s);
    /* the default resolution meets the targets: M_c within 1 %, the period within 2 % */
    fesla_twin_onset def = onset(&p, 64, 0);
    printf("# default (n 64, dt auto): M_c %.3f, period %.4f s\n", def.M_c, def.period_s);
    assert_true(fabs(def.M_c - conv.M_c) < 0.01 * conv.M_c);
    assert_true(fabs(def.period_s - conv.period_s) < 0.02 * conv.period_s);
    /* the paper's approximate frequency sqrt(Omega(Omega+kappa)/(kappa W / 2Vg - 1)) is not the
     * onset with Table S1 (it takes B = 2): the period differs by more than 10 % */
    fesla_twin_linear L;
    fesla_twin_linearise(&p, &L, NULL);
    assert_true(fabs(2 * M_PI / L.omega_c_paper - conv.period_s) > 0.1 * conv.period_s);

    /* second order in the bands: each doubling divides the error by about four */
    double prev = 0;
    for (int n = 16; n <= 128; n *= 2) {
        double err = fabs(onset(&p, n, 0.02).M_c - conv.M_c) / conv.M_c;
        printf("# n %3d: M_c error %.5f\n", n, err);
        if (prev > 0)
            assert_true(err < prev / 3);
        prev = err;
    }
    /* and it converges in the time step */
    double errs[4], dts[4] = {0.6, 0.3, 0.15, 0.075};
    for (int i = 0; i < 4; i++) {
        errs[i] = fabs(onset(&p, 512, dts[i]).M_c - conv.M_c) / conv.M_c;
        printf("# dt %.3f: M_c error %.6f\n", dts[i], errs[i]);
        if (i)
            assert_true(errs[i] < errs[i - 1] / 2);
    }
}

static void test_random_parameters_onset(void **st)
{
    (void)st;
    int tried = 0;
    while (tried < 8) {
        fesla_twin_params p = table_s1(600);
        double *v[] = {&p.W, &p.Vg, &p.lambda, &p.gamma, &p.kappa, &p.r, &p.f0, &p.eta};
        for (int i = 0; i < 8; i++)
            *v[i] *= 0.6 + urand();
        struct theory t = theory(&p);
        if (!(p.kappa * p.W > 2.3 * p.Vg) || !(t.om - p.kappa * t.P * t.B / 2 > 0.05 * t.om))
            continue; /* no onset, or hardly an oscillation at it */
        tried++;
        p.M = t.Mc * (0.5 + urand());
        fesla_twin_onset o = onset(&p, 128, 0);
        assert_true(fabs(o.M_c - t.Mc) < 0.01 * t.Mc);
        assert_true(fabs(o.period_s - 2 * M_PI / t.wc) < 0.02 * o.period_s);
        /* growth at M has the sign of M - M_c */
        assert_true((o.growth_at_M > 0) == (p.M > o.M_c));
    }
}

static void test_spring_constant(void **st)
{
    (void)st;
    double Ms[] = {40, 150, 322};
    for (int i = 0; i < 3; i++) {
        fesla_twin_params p = table_s1(Ms[i]);
        struct theory t = theory(&p);
        double exact = 2 * p.M * p.f0 * t.P / (3 * p.W * t.om) * (t.om - p.kappa * t.P * t.B / 2);
        double approx = 2.0 / 3 * p.M * p.f0 * t.P * t.P / p.W;
        fesla_twin_config c = grid(64, 0);
        double ks;
        assert_int_equal(fesla_twin_measure_spring(&p, &c, 0.5, &ks, NULL), 0);
        printf("# M %.0f: k_s %.4f pN/um (exact %.4f, paper's approximation %.4f)\n", p.M, ks, exact,
               approx);
        assert_true(fabs(ks - exact) < 0.01 * exact);
        /* the approximation takes B = 2; with Table S1 it overestimates by 40 % */
        assert_true(approx > 1.3 * ks);
    }
    /* k_s = 4.8 pN/um needs M of 47 (exact) or 33 (the approximation): far from M = 322 */
    fesla_twin_params p = table_s1(1);
    fesla_twin_linear L;
    fesla_twin_linearise(&p, &L, NULL);
    assert_true(fabs(4.8 / L.k_s - 46.8) < 0.5);
    assert_true(fabs(4.8 / L.k_s_paper - 33.5) < 0.5);
}

static double relax_tau(const fesla_twin_params *p, int n, double dt, double y0, double *period)
{
    fesla_twin_config c = grid(n, dt);
    fesla_twin_relax r;
    fesla_twin_error e;
    int rc = fesla_twin_measure_relax(p, &c, y0, &r, &e);
    if (rc)
        fprintf(stderr, "%s: %s (got %s)\n", e.field, e.problem, e.value);
    assert_int_equal(rc, 0);
    if (period)
        *period = r.period_s;
    return r.tau_s;
}

static void test_centring_time(void **st)
{
    (void)st;
    /* underdamped (M = 322): the paper's 1/tau_c = (Omega + kappa)(1 - M/M_c)/2 is exact, and
     * gives the quoted 26 s */
    fesla_twin_params p = table_s1(322);
    struct theory t = theory(&p);
    double paper = 2 / (t.Os * (1 - p.M / t.Mc));
    double conv = relax_tau(&p, 512, 0.02, 0.02, NULL), per;
    double def = relax_tau(&p, 64, 0, 0.02, &per);
    printf("# M 322: tau %.4f s (converged %.4f, formula %.4f), period %.3f s\n", def, conv, paper,
           per);
    assert_true(fabs(conv - paper) < 2e-3 * paper);
    assert_true(fabs(def - conv) < 0.02 * conv);
    assert_true(fabs(paper - 26) < 0.5);
    assert_true(per > 0);
    /* overdamped (M = 40, where k_s is about 4.8 pN/um): the return is a sum of two exponentials
     * and the formula gives their mean rate, not the slow one that is seen */
    p = table_s1(40);
    t = theory(&p);
    paper = 2 / (t.Os * (1 - p.M / t.Mc));
    double c = t.Os * (1 - p.M / t.Mc);
    double k = 2 * p.M * p.f0 / (3 * p.eta * p.W) * (t.om - p.kappa * t.P * t.B / 2);
    double slow = 2 / (c - sqrt(c * c - 4 * k));
    conv = relax_tau(&p, 512, 0.02, 0.02, NULL);
    def = relax_tau(&p, 64, 0, 0.02, &per);
    printf("# M 40: tau %.4f s (converged %.4f, slow root %.4f, formula %.4f)\n", def, conv, slow,
           paper);
    assert_true(fabs(conv - slow) < 2e-3 * slow);
    assert_true(fabs(def - conv) < 0.02 * conv);
    assert_true(per == 0);
    assert_true(conv > 2 * paper);
    /* a large release (5 um, nonlinear at first) ends with the same time */
    assert_true(fabs(relax_tau(&p, 64, 0, 5, NULL) - conv) < 0.02 * conv);
}

static void test_random_relaxations(void **st)
{
    (void)st;
    for (int i = 0; i < 10; i++) {
        fesla_twin_params p = table_s1(0);
        double *v[] = {&p.W, &p.Vg, &p.lambda, &p.gamma, &p.kappa, &p.r, &p.f0, &p.eta};
        for (int j = 0; j < 8; j++)
            *v[j] *= 0.6 + urand();
        fesla_twin_linear L;
        assert_int_equal(fesla_twin_linearise(&p, &L, NULL), 0);
        double Mmax = isfinite(L.M_c) ? 0.9 * L.M_c : 2000;
        p.M = 5 + urand() * Mmax;
        fesla_twin_linearise(&p, &L, NULL);
        if (L.regime != FESLA_TWIN_OVERDAMPED && L.regime != FESLA_TWIN_UNDERDAMPED) {
            i--;
            continue;
        }
        double tau = relax_tau(&p, 128, 0, 0.005 * p.W, NULL);
        assert_true(fabs(tau - L.tau_slow_s) < 0.02 * L.tau_slow_s);
    }
}

/* The twin's stochastic FGs average to the mean-field model. */
static void test_stochastic_matches_mean_field(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(4000);
    fesla_twin_linear L;
    fesla_twin_linearise(&p, &L, NULL);
    fesla_twin_config c = grid(64, 0);
    c.stochastic = 1;
    /* held at the centre (a huge drag), the bound fraction averages to P_bar; a free centrosome
     * fluctuates, and its FGs see those fluctuations */
    p.M = 2000;
    p.eta = 1e7;
    c.seed = 7;
    fesla_twin *t = fesla_twin_new(&p, &c, 0, NULL);
    assert_non_null(t);
    double sum = 0;
    int n = 0;
    for (double s = 5; s <= 1000; s += 5, n++) {
        fesla_twin_advance(t, s);
        fesla_twin_state x;
        fesla_twin_state_get(t, &x);
        sum += x.bound;
    }
    fesla_twin_free(t);
    printf("# stochastic bound fraction %.4f, P_bar %.4f\n", sum / n, L.P_bar);
    assert_true(fabs(sum / n - L.P_bar) < 0.005);
    p.eta = 150;
    /* a release from 3 um: the mean-field model is the limit of many weak FGs (it depends on
     * M f0 only), so 30x the FGs at 1/30 the pull must follow its path */
    p.M = 9000, p.f0 = 10.0 / 30;
    double T[] = {2, 5, 10, 20}, mf[4], sto[4] = {0};
    fesla_twin_config cm = grid(64, 0.05);
    t = fesla_twin_new(&p, &cm, 3, NULL);
    for (int i = 0; i < 4; i++) {
        fesla_twin_advance(t, T[i]);
        fesla_twin_state x;
        fesla_twin_state_get(t, &x);
        mf[i] = x.y_um;
    }
    fesla_twin_free(t);
    c.dt = 0.05;
    int seeds = 4;
    for (int s = 0; s < seeds; s++) {
        c.seed = 100 + s;
        t = fesla_twin_new(&p, &c, 3, NULL);
        for (int i = 0; i < 4; i++) {
            fesla_twin_advance(t, T[i]);
            fesla_twin_state x;
            fesla_twin_state_get(t, &x);
            sto[i] += x.y_um / seeds;
        }
        fesla_twin_free(t);
    }
    for (int i = 0; i < 4; i++) {
        printf("# t %.0f s: mean-field y %.3f, stochastic mean %.3f\n", T[i], mf[i], sto[i]);
        assert_true(fabs(sto[i] - mf[i]) < 0.3);
    }
    p.M = 300, p.f0 = 10;
    /* same seed, same embryo; another seed, another */
    double y[3];
    for (int r = 0; r < 3; r++) {
        c.seed = r < 2 ? 5 : 6;
        t = fesla_twin_new(&p, &c, 1, NULL);
        fesla_twin_advance(t, 30);
        fesla_twin_state x;
        fesla_twin_state_get(t, &x);
        y[r] = x.y_um;
        fesla_twin_free(t);
    }
    assert_true(y[0] == y[1]);
    assert_true(y[0] != y[2]);
}

/* A shell of voxels around the centrosome severs every MT: every front goes back to the shell,
 * no FG stays bound, and they only pull again once the fronts regrow to the cortex. */
static void test_cut_everything_and_regrowth(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(300);
    for (int stochastic = 0; stochastic < 2; stochastic++) {
        fesla_twin_config c = grid(48, 0.05);
        c.n_azimuth = 24;
        c.stochastic = stochastic;
        fesla_twin *t = fesla_twin_new(&p, &c, 0, NULL);
        fesla_twin_advance(t, 1);
        size_t nv = 0, cap = 20000;
        double(*q)[3] = malloc(cap * sizeof *q), R = 5;
        for (double th = 0.1; th < M_PI; th += 0.1)
            for (double ph = 0; ph < 2 * M_PI; ph += 0.1 / sin(th))
                if (nv < cap) {
                    q[nv][0] = R * sin(th) * cos(ph), q[nv][1] = R * cos(th),
                    q[nv][2] = R * sin(th) * sin(ph);
                    nv++;
                }
        /* close the poles */
        q[nv][0] = 0, q[nv][1] = R, q[nv][2] = 0, nv++;
        q[nv][0] = 0, q[nv][1] = -R, q[nv][2] = 0, nv++;
        double cut = fesla_twin_sever(t, (const double(*)[3])q, nv, 0.4, 0.75);
        free(q);
        assert_true(cut > 0.99);
        fesla_twin_state s;
        fesla_twin_state_get(t, &s);
        assert_true(s.bound == 0);
        assert_true(s.front_lost == 1);
        double dir[3] = {0.6, 0, 0.8};
        assert_true(fabs(fesla_twin_front(t, dir) - 5) < 0.8); /* entry into a 0.4 x 0.75 voxel */
        /* the fronts take (W - 5)/Vg = 20 s to reach the cortex; nothing binds until then */
        fesla_twin_advance(t, 1 + 19.5);
        fesla_twin_state_get(t, &s);
        assert_true(s.bound == 0 && s.front_lost > 0.9);
        fesla_twin_advance(t, 1 + 22); /* the deepest voxel entry is 0.75 um nearer */
        fesla_twin_state_get(t, &s);
        assert_true(s.front_lost < 0.01);
        /* and then the FGs rebind toward P_bar at rate Omega + kappa */
        fesla_twin_advance(t, 1 + 20 + 60);
        fesla_twin_state_get(t, &s);
        fesla_twin_linear L;
        fesla_twin_linearise(&p, &L, NULL);
        double expect = L.P_bar * (1 - exp(-(L.omega_bar + p.kappa) * 60));
        assert_true(fabs(s.bound - expect) < (stochastic ? 0.06 : 0.01));
        fesla_twin_free(t);
    }
}

/* A cap cut below the centrosome removes the pull of the lower cortex: the centrosome moves up
 * at once, at the speed of the lost pull over the drag. */
static void test_one_sided_cut(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(300);
    fesla_twin_config c = grid(64, 0.02);
    c.n_azimuth = 32;
    fesla_twin *t = fesla_twin_new(&p, &c, 0, NULL);
    /* a plane z-x disc at y = -4, radius 6: cuts the cone below within ~56 degrees */
    size_t nv = 0;
    double(*q)[3] = malloc(4000 * sizeof *q);
    for (double x = -6; x <= 6; x += 0.25)
        for (double z = -6; z <= 6; z += 0.25)
            if (x * x + z * z <= 36)
                q[nv][0] = x, q[nv][1] = -4, q[nv][2] = z, nv++;
    fesla_twin_sever(t, (const double(*)[3])q, nv, 0.3, 0.75);
    free(q);
    /* the lost pull, independently: FGs at polar angle > 180 - atan(6/4) from +y, seen from the
     * centre (y = 0): (M f0 / 2) int P_bar cos(phi) sin(phi) dphi */
    fesla_twin_linear L;
    fesla_twin_linearise(&p, &L, NULL);
    double a = M_PI - atan(6.0 / 4);
    double lost = p.M * p.f0 / 2 * L.P_bar * (-(1 - cos(2 * (M_PI - a))) / 4);
    fesla_twin_state s;
    fesla_twin_state_get(t, &s);
    printf("# after the cut: v %.4f um/s, expected %.4f\n", s.v_um_s, -lost / p.eta);
    assert_true(s.v_um_s > 0);
    assert_true(fabs(s.v_um_s - (-lost / p.eta)) < 0.08 * fabs(lost / p.eta));
    fesla_twin_advance(t, 5);
    fesla_twin_state_get(t, &s);
    assert_true(s.y_um > 0.5);
    fesla_twin_free(t);
}

/* Brute force: where does the ray from C along e first enter one of the voxels? */
static double first_voxel(const double C[3], const double e[3], const double (*q)[3], size_t n,
                          double a, double c)
{
    double best = INFINITY;
    for (size_t v = 0; v < n; v++) {
        double w[3] = {q[v][0] - C[0], q[v][1] - C[1], q[v][2] - C[2]};
        double tc = w[0] * e[0] + w[1] * e[1] + w[2] * e[2];
        if (w[0] * w[0] + w[1] * w[1] + w[2] * w[2] - tc * tc > c * c) /* c >= a */
            continue;
        for (double l = 0; l < 20; l += 0.002) {
            double x = C[0] + l * e[0] - q[v][0], y = C[1] + l * e[1] - q[v][1],
                   z = C[2] + l * e[2] - q[v][2];
            if ((x * x + y * y) / (a * a) + z * z / (c * c) <= 1) {
                best = fmin(best, l);
                break;
            }
        }
    }
    return best;
}

/* The fronts a cut leaves, ray by ray, against brute force, for random clusters of voxels
 * around a displaced centrosome (the fast path only looks inside each voxel's cone). */
static void test_sever_matches_brute_force(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(300);
    for (int trial = 0; trial < 6; trial++) {
        fesla_twin_config c = grid(24, 0.1);
        c.n_azimuth = trial % 2 ? 16 : 20;
        double y0 = 4 * (urand() - 0.5);
        fesla_twin *t = fesla_twin_new(&p, &c, y0, NULL);
        size_t n = 40;
        double q[40][3], centre[3] = {10 * (urand() - 0.5), y0 + 10 * (urand() - 0.5),
                                      6 * (urand() - 0.5)};
        for (size_t v = 0; v < n; v++)
            for (int k = 0; k < 3; k++)
                q[v][k] = centre[k] + 3 * (urand() - 0.5);
        if (trial == 5)
            q[0][0] = 0, q[0][1] = y0, q[0][2] = 0; /* one voxel on the centrosome itself */
        fesla_twin_sever(t, (const double(*)[3])q, n, 0.25, 0.75);
        double C[3] = {0, y0, 0};
        int checked = 0;
        for (int k = 0; k < c.n_azimuth; k++)
            for (int j = 0; j < c.n_polar; j++) {
                double u = 1 - (2.0 * j + 1) / c.n_polar, az = 2 * M_PI * (k + 0.5) / c.n_azimuth;
                double e[3] = {sqrt(1 - u * u) * cos(az), u, sqrt(1 - u * u) * sin(az)};
                double expect = fmin(first_voxel(C, e, (const double(*)[3])q, n, 0.25, 0.75),
                                     fesla_twin_cortex_distance(t, e));
                double got = fesla_twin_front(t, e);
                if (fabs(got - expect) > 0.01)
                    fail_msg("trial %d cell (%d, %d): front %.4f, brute force %.4f", trial, k, j,
                             got, expect);
                checked += expect < fesla_twin_cortex_distance(t, e);
            }
        assert_true(checked > 0);
        fesla_twin_free(t);
    }
}

/* A 3-D twin that takes over an axisymmetric one's state carries on exactly as it would. */
static void test_take_state(void **st)
{
    (void)st;
    fesla_twin_params p = table_s1(700);
    fesla_twin_config a = grid(32, 0.1), b = a;
    b.n_azimuth = 12;
    fesla_twin *axi = fesla_twin_new(&p, &a, 2, NULL), *ref = fesla_twin_new(&p, &a, 2, NULL);
    fesla_twin *td = fesla_twin_new(&p, &b, -1, NULL);
    fesla_twin_advance(axi, 200);
    fesla_twin_advance(ref, 200);
    assert_int_equal(fesla_twin_take_state(td, axi, NULL), 0);
    fesla_twin_advance(td, 260);
    fesla_twin_advance(ref, 260);
    fesla_twin_state x, y;
    fesla_twin_state_get(td, &x);
    fesla_twin_state_get(ref, &y);
    assert_float_equal(x.t_s, 260, 1e-9);
    assert_float_equal(x.y_um, y.y_um, 1e-9);
    assert_float_equal(x.bound, y.bound, 1e-9);
    /* and refuses what it cannot take */
    fesla_twin_error e;
    assert_int_equal(fesla_twin_take_state(axi, td, &e), -1);
    p.M = 600;
    fesla_twin *other = fesla_twin_new(&p, &b, 0, NULL);
    assert_int_equal(fesla_twin_take_state(other, axi, &e), -1);
    fesla_twin_free(axi), fesla_twin_free(ref), fesla_twin_free(td), fesla_twin_free(other);
}

/* Long runs and extreme parameters stay finite and inside the cell. */
static void test_stability(void **st)
{
    (void)st;
    fesla_twin_params cases[4];
    cases[0] = table_s1(1e5);                   /* enormous pull */
    cases[1] = table_s1(700);
    cases[1].gamma = 1e9, cases[1].lambda = 0;  /* every MT reaches the cortex at once */
    cases[2] = table_s1(700);
    cases[2].W = 0.2, cases[2].r = 0.05;        /* a tiny cell */
    cases[3] = table_s1(0);                     /* no pull at all */
    for (int i = 0; i < 4; i++) {
        for (int sto = 0; sto < 2; sto++) {
            if (sto && cases[i].M > 1e4)
                continue;
            fesla_twin_config c = grid(32, 0);
            c.stochastic = sto;
            fesla_twin *t = fesla_twin_new(&cases[i], &c, 0.3 * cases[i].W, NULL);
            assert_non_null(t);
            for (double s = 0; s <= 300; s += 30) {
                fesla_twin_advance(t, s);
                fesla_twin_state x;
                fesla_twin_state_get(t, &x);
                assert_true(isfinite(x.y_um) && isfinite(x.v_um_s) && isfinite(x.bound));
                assert_true(fabs(x.y_um) < cases[i].W);
                assert_true(x.bound >= 0 && x.bound <= 1);
            }
            fesla_twin_free(t);
        }
    }
}

static void expect_error(int rc, const fesla_twin_error *e, const char *field)
{
    assert_int_equal(rc, -1);
    assert_string_equal(e->field, field);
    assert_true(strlen(e->problem) > 0 && strlen(e->value) > 0);
}

static void test_bad_input(void **st)
{
    (void)st;
    fesla_twin_params p;
    fesla_twin_params_default(&p);
    fesla_twin_error e;
    expect_error(fesla_twin_param_set(&p, "kappa", -1, &e), &e, "kappa");
    expect_error(fesla_twin_param_set(&p, "W", NAN, &e), &e, "W");
    expect_error(fesla_twin_param_set(&p, "beta", 1, &e), &e, "beta");
    expect_error(fesla_twin_param_set(&p, "M", -3, &e), &e, "M");
    assert_int_equal(fesla_twin_param_set(&p, "r", 20, &e), 0);
    expect_error(fesla_twin_params_check(&p, &e), &e, "r");
    fesla_twin_params_default(&p);
    fesla_twin_config c = grid(1, 0);
    assert_null(fesla_twin_new(&p, &c, 0, &e));
    assert_string_equal(e.field, "n_polar");
    c = grid(64, 50);
    assert_null(fesla_twin_new(&p, &c, 0, &e));
    assert_string_equal(e.field, "dt");
    c = grid(64, 0);
    assert_null(fesla_twin_new(&p, &c, 15, &e));
    assert_string_equal(e.field, "y0");
    /* no Hopf onset without kappa W > 2 Vg */
    p.kappa = 0.05;
    fesla_twin_onset o;
    expect_error(fesla_twin_find_onset(&p, &c, &o, &e), &e, "kappa");
    /* no relaxation past the onset */
    fesla_twin_params_default(&p);
    fesla_twin_relax r;
    expect_error(fesla_twin_measure_relax(&p, &c, 1, &r, &e), &e, "M");
    /* NaN voxels cut nothing */
    fesla_twin *t = fesla_twin_new(&p, &c, 0, &e);
    double q[1][3] = {{NAN, 0, 0}};
    assert_true(fesla_twin_sever(t, (const double(*)[3])q, 1, 0.25, 0.75) == 0);
    fesla_twin_free(t);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_table_s1_steady_state),
        cmocka_unit_test(test_hopf_onset_and_convergence),
        cmocka_unit_test(test_random_parameters_onset),
        cmocka_unit_test(test_spring_constant),
        cmocka_unit_test(test_centring_time),
        cmocka_unit_test(test_random_relaxations),
        cmocka_unit_test(test_stochastic_matches_mean_field),
        cmocka_unit_test(test_cut_everything_and_regrowth),
        cmocka_unit_test(test_one_sided_cut),
        cmocka_unit_test(test_sever_matches_brute_force),
        cmocka_unit_test(test_take_state),
        cmocka_unit_test(test_stability),
        cmocka_unit_test(test_bad_input),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
