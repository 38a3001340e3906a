/* test-geometry — the bounded-surface distances every accuracy claim rests on.
 *
 * Each distance function is checked against brute force: the minimum over a dense sampling of
 * the very patch DESIGN §3 describes, for points scattered around it, for planes, arcs,
 * cylinders and cups in several orientations (axis-aligned, oblique, nearly parallel to up).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint64_t rng = 88172645463325252ull;
static double urand(void)
{
    rng ^= rng << 13, rng ^= rng >> 7, rng ^= rng << 17;
    return (rng >> 11) * (1.0 / 9007199254740992.0);
}

/* Sample the patch from its DESIGN §3 description (not from the parsed frames). */
static int sample(const struct part *p, double g, double (*out)[3], int max)
{
    int n = 0;
    if (p->type == PART_PLANE) {
        for (double a = -p->width / 2; a <= p->width / 2 + 1e-12; a += g)
            for (double b = -p->height / 2; b <= p->height / 2 + 1e-12; b += g) {
                if (n == max)
                    break;
                for (int k = 0; k < 3; k++)
                    out[n][k] = p->c[k] + a * p->u[k] + b * p->v[k];
                n++;
            }
    } else if (p->type == PART_CUP) {
        for (double th = p->half_angle; th <= M_PI + 1e-12; th += g / p->radius) {
            int m = (int)fmax(1, ceil(2 * M_PI * p->radius * sin(th) / g));
            for (int j = 0; j < m && n < max; j++) {
                double ph = 2 * M_PI * j / m;
                for (int k = 0; k < 3; k++)
                    out[n][k] = p->c[k] + p->radius * (cos(th) * p->a[k] +
                                                       sin(th) * (cos(ph) * p->e1[k] +
                                                                  sin(ph) * p->e2[k]));
                n++;
            }
        }
    } else {
        for (double s = 0; s <= p->span * p->radius + 1e-12; s += g)
            for (double h = -p->length / 2; h <= p->length / 2 + 1e-12; h += g)
                if (n < max) {
                    double th = p->start + s / p->radius;
                    for (int k = 0; k < 3; k++)
                        out[n][k] = p->c[k] + p->radius * (cos(th) * p->e1[k] + sin(th) * p->e2[k]) +
                                    h * p->a[k];
                    n++;
                }
    }
    return n;
}

static void check_pattern(const char *json, double g)
{
    fesla_error e;
    fesla_pattern *pat = fesla_pattern_parse(json, strlen(json), &e);
    if (!pat)
        fail_msg("%s: %s: %s", json, e.field, e.problem);
    const struct part *p = &pat->parts[0];
    int max = 400000;
    double(*pts)[3] = malloc(max * sizeof *pts);
    int n = sample(p, g, pts, max);
    assert_true(n > 100 && n < max);
    double ext = fmax(fmax(p->width, p->height), fmax(p->radius, p->length)) + 1;
    for (int q = 0; q < 60; q++) {
        double x[3];
        /* half the points near the surface, half anywhere around it */
        int src = (int)(urand() * n);
        double spread = q % 2 ? 0.5 : ext;
        for (int k = 0; k < 3; k++)
            x[k] = pts[src][k] + (urand() - 0.5) * 2 * spread;
        double best = INFINITY;
        for (int i = 0; i < n; i++)
            best = fmin(best, v3_dist(x, pts[i]));
        double d = surface_distance(p, x);
        /* the sampled minimum overestimates by at most about half the grid diagonal */
        if (!(d <= best + 1e-9 && d >= best - g))
            fail_msg("%s\n  point (%g,%g,%g): distance %g, brute force %g", json, x[0], x[1],
                     x[2], d, best);
    }
    free(pts);
    fesla_pattern_free(pat);
}

static void test_planes(void **st)
{
    (void)st;
    check_pattern("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":3,\"height\":2}", 0.01);
    check_pattern("{\"type\":\"plane\",\"normal\":[0.70711,0.70711,0],\"width\":4,\"height\":2,"
                  "\"center\":[2,2,0]}", 0.01);
    check_pattern("{\"type\":\"plane\",\"normal\":[0.3,-0.2,0.9],\"width\":2.5,\"height\":2}", 0.01);
    check_pattern("{\"type\":\"plane\",\"normal\":[0.001,0,1],\"up\":[0,0,1],\"width\":2,"
                  "\"height\":2}", 0.01);
}

static void test_arcs_and_cylinders(void **st)
{
    (void)st;
    check_pattern("{\"type\":\"arc\",\"radius\":4.5,\"start_deg\":-135,\"span_deg\":90,"
                  "\"height\":3}", 0.02);
    check_pattern("{\"type\":\"arc\",\"radius\":2,\"start_deg\":100,\"span_deg\":300,"
                  "\"height\":2,\"axis\":[1,1,1]}", 0.02);
    check_pattern("{\"type\":\"arc\",\"radius\":3,\"start_deg\":350,\"span_deg\":20,"
                  "\"height\":1,\"axis\":[1,0,0]}", 0.01);
    check_pattern("{\"type\":\"cylinder\",\"radius\":1.5,\"length\":3}", 0.02);
    check_pattern("{\"type\":\"cylinder\",\"radius\":1,\"length\":2,\"axis\":[0,0.2,1],"
                  "\"center\":[5,-3,1]}", 0.02);
}

static void test_cups(void **st)
{
    (void)st;
    check_pattern("{\"type\":\"cup\",\"radius\":2,\"opening\":[1,0,0],"
                  "\"opening_half_angle_deg\":30}", 0.02);
    check_pattern("{\"type\":\"cup\",\"radius\":1.5,\"opening\":[0.2,0.5,-1],"
                  "\"opening_half_angle_deg\":70,\"center\":[1,2,3]}", 0.02);
    check_pattern("{\"type\":\"cup\",\"radius\":1,\"opening_half_angle_deg\":0}", 0.02);
}

static void test_voxel_radius(void **st)
{
    (void)st;
    fesla_error e;
    const char *j = "{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":3,\"height\":2,"
                    "\"spot\":{\"lateral_um\":0.5,\"axial_um\":1.5}}";
    fesla_pattern *pat = fesla_pattern_parse(j, strlen(j), &e);
    const struct part *p = &pat->parts[0];
    double x[3] = {1, 0, 0}, z[3] = {0, 0, 1}, d[3] = {1, 0, 1};
    assert_float_equal(voxel_radius(p, x), 0.25, 1e-12);
    assert_float_equal(voxel_radius(p, z), 0.75, 1e-12);
    /* along (1,0,1)/sqrt2: 1/sqrt((0.5/0.0625) + (0.5/0.5625)) */
    assert_float_equal(voxel_radius(p, d), 1 / sqrt(8 + 0.5 / 0.5625), 1e-12);
    fesla_pattern_free(pat);
}

/* The placement judge on pulses whose answer is known: a 0.1 um grid over a 4 x 2 um plane at
 * a known height covers all of it, its left half what the voxels reach; errors are that height. */
static void test_placement_judge(void **st)
{
    (void)st;
    const char *js = "{\"type\":\"plane\",\"normal\":[0,0,1],\"up\":[0,1,0],\"width\":4,"
                     "\"height\":2,\"keep_out\":[{\"center\":[1.5,0,0],\"radius\":0.3}]}";
    fesla_error e;
    fesla_pattern *pat = fesla_pattern_parse(js, strlen(js), &e);
    assert_non_null(pat);
    for (int half = 0; half < 2; half++) {
        fesla_placement *pl = fesla_placement_new(pat, 1);
        assert_non_null(pl);
        int64_t n = 0, in_keep = 0;
        for (int i = -20; i <= (half ? 0 : 20); i++)
            for (int j = -10; j <= 10; j++) {
                double x = 0.1 * i, y = 0.1 * j, p[3] = {x, y, 0.05};
                assert_float_equal(fesla_placement_add(pl, p), 0.05, 1e-12);
                in_keep += (x - 1.5) * (x - 1.5) + y * y + 0.05 * 0.05 < 0.3 * 0.3;
                n++;
            }
        fesla_placement_stats s;
        fesla_placement_result(pl, &s);
        assert_int_equal(s.pulses, n);
        assert_int_equal(s.keep_out_hits, in_keep);
        assert_float_equal(s.err_p99_um, 0.05, 0.0006);
        assert_float_equal(s.err_rms_um, 0.05, 1e-9);
        /* x <= 0 plus the voxel's reach (0.249 um at 0.05 um off its centre), over the
         * plane minus the keep-out's disc */
        if (half)
            assert_float_equal(s.coverage, (2.249 * 2) / (8 - M_PI * 0.09), 0.01);
        else
            assert_true(s.coverage > 0.999);
        fesla_placement_free(pl);
    }
    fesla_pattern_free(pat);
}

/* Coverage marked many pulses at once, from the surface's side (coverage_mark_many, what the
 * plan's verification uses), is the coverage marked pulse by pulse: the same share for every
 * set and part, on surfaces of every type, with own spots per part, pulses in sets that lag
 * one another along a path, scattered pulses and pulses far outside the surface's cells. */
static void test_coverage_many_is_pulse_by_pulse(void **st)
{
    (void)st;
    static const char *const js[] = {
        "{\"type\":\"plane\",\"normal\":[0.3,0.2,1],\"width\":3,\"height\":2,"
        "\"keep_out\":[{\"center\":[0.5,0,0],\"radius\":0.4}]}",
        "{\"type\":\"arc\",\"axis\":[0,0,1],\"radius\":2,\"start_deg\":30,\"span_deg\":120,\"height\":1.5}",
        "{\"type\":\"cup\",\"radius\":1.5,\"opening\":[1,0.2,0.1],\"opening_half_angle_deg\":40}",
        "{\"type\":\"multi\",\"parts\":[{\"type\":\"plane\",\"normal\":[0,1,0],\"width\":2,"
        "\"height\":1,\"spot\":{\"lateral_um\":0.3,\"axial_um\":0.8}},{\"type\":\"cylinder\","
        "\"center\":[1,2,0],\"axis\":[0,1,1],\"radius\":1,\"length\":1}]}"};
    enum { SETS = 7, PULSES = 3000 };
    static double x[PULSES * SETS][3];
    for (size_t k = 0; k < sizeof js / sizeof js[0]; k++) {
        fesla_error e;
        fesla_pattern *pat = fesla_pattern_parse(js[k], strlen(js[k]), &e);
        assert_non_null(pat);
        for (int i = 0; i < PULSES; i++) {
            /* a path over the surface's box, each set a little behind or ahead of it */
            double t = 0.004 * i, path[3] = {2.5 * sin(3.1 * t), 2.5 * cos(7.3 * t), 1.2 * sin(t)};
            for (int s = 0; s < SETS; s++)
                for (int a = 0; a < 3; a++)
                    x[i * SETS + s][a] = i % 97 == 0   ? 40 * (urand() - 0.5)
                                         : i % 13 == 0 ? 6 * (urand() - 0.5)
                                                       : path[a] + 0.08 * (s - 3) * (a + 1) +
                                                             0.02 * (urand() - 0.5);
        }
        struct coverage *one = coverage_new_sampled(pat, 0.05, 250000, true);
        struct coverage *many = coverage_new_sampled(pat, 0.05, 250000, true);
        assert_non_null(one);
        assert_non_null(many);
        for (int i = 0; i < PULSES; i++)
            coverage_mark_sets(one, (const double(*)[3])x[i * SETS], SETS);
        for (int i = 0, n; i < PULSES; i += n) { /* batches of every size */
            n = 1 + (int)(urand() * 900);
            n = n < PULSES - i ? n : PULSES - i;
            coverage_mark_many(many, (const double(*)[3])x[i * SETS], n, SETS);
        }
        double lowest = 1;
        for (int s = 0; s < SETS; s++)
            for (int part = -1; part < pat->nparts; part++) {
                double a = coverage_part_value(one, s, part), b = coverage_part_value(many, s, part);
                assert_true(a == b);
                lowest = fmin(lowest, a);
            }
        assert_true(lowest > 0.01 && lowest < 0.99); /* neither nothing nor everything */
        coverage_free(one);
        coverage_free(many);
        fesla_pattern_free(pat);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_planes),
        cmocka_unit_test(test_arcs_and_cylinders),
        cmocka_unit_test(test_cups),
        cmocka_unit_test(test_voxel_radius),
        cmocka_unit_test(test_placement_judge),
        cmocka_unit_test(test_coverage_many_is_pulse_by_pulse),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
