/* test-plan — whole plans through the public interface.
 *
 * The stream contract (integer sample time, start and end at rest where the stage was, gate
 * closed at both ends, rewind reproduces it bit for bit), limits on the modelled motion,
 * budgets that refuse absurd plans by name, clipping by the stage range, keep-outs, and the
 * numerical stress cases of the issue: a million-sample plan in bounded memory, radii from 0.5
 * to 90 um, spans from 0.1 to 360 degrees, plans far from the origin; and what `auto` picks.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "fesla-patterns.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>

static fesla_model model;

static fesla_pattern *pat(const char *json)
{
    fesla_error e;
    fesla_pattern *p = fesla_pattern_parse(json, strlen(json), &e);
    if (!p)
        fail_msg("%s: %s: %s (got %s)", json, e.field, e.problem, e.value);
    return p;
}

static fesla_plan *plan_with(const fesla_pattern *p, const fesla_plan_options *o)
{
    fesla_error e;
    fesla_plan *pl = fesla_plan_create(p, &model, o, &e);
    if (!pl)
        fail_msg("plan: %s: %s (got %s)", e.field, e.problem, e.value);
    return pl;
}

static fesla_summary judge(fesla_plan *pl, const fesla_model *truth, int cov)
{
    fesla_summary s;
    fesla_error e;
    assert_int_equal(fesla_plan_evaluate(pl, truth, cov, &s, &e), 0);
    return s;
}

static const char *ARC = "{\"type\":\"arc\",\"radius\":4.5,\"start_deg\":-135,\"span_deg\":90,"
                         "\"height\":6}";

static void test_stream_contract(void **st)
{
    (void)st;
    fesla_pattern *p = pat(ARC);
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    o.from_um[0] = 0.5, o.from_um[1] = -0.25;
    fesla_plan *pl = plan_with(p, &o);
    int64_t N = fesla_plan_samples(pl);
    fesla_sample *a = malloc(N * sizeof *a), *b = malloc(N * sizeof *b);
    size_t got = 0, r;
    while ((r = fesla_plan_read(pl, a + got, 777)) > 0)
        got += r;
    assert_int_equal(got, N);
    for (int64_t n = 0; n < N; n++)
        assert_int_equal(a[n].n, n);
    assert_float_equal(a[0].cmd[0], 0.5, 1e-12);
    assert_float_equal(a[0].cmd[1], -0.25, 1e-12);
    assert_float_equal(a[N - 1].cmd[0], 0.5, 1e-9);
    assert_float_equal(a[N - 1].cmd[1], -0.25, 1e-9);
    /* settled where it started (the centred feed-forward leaves nanometres of ringing) */
    assert_float_equal(a[N - 1].act[0], 0.5, 0.02);
    assert_int_equal(a[0].gate, 0);
    assert_int_equal(a[N - 1].gate, 0);
    assert_int_equal(a[0].shutter, 0);
    assert_int_equal(a[N - 1].shutter, 0);
    /* the gate opens only while the shutter is (or is about to be) open */
    int64_t gates = 0;
    for (int64_t n = 0; n < N; n++) {
        gates += a[n].gate;
        if (a[n].gate) {
            int64_t back = (int64_t)(1.5e-3 * 20000) + 2;
            assert_true(a[n].shutter || (n >= back && a[n - back].shutter));
        }
    }
    assert_true(gates > 100);
    /* rewind: the same stream, bit for bit */
    fesla_plan_rewind(pl);
    got = 0;
    while ((r = fesla_plan_read(pl, b + got, 4096)) > 0)
        got += r;
    assert_int_equal(got, N);
    assert_memory_equal(a, b, N * sizeof *a);
    free(a), free(b);
    fesla_plan_free(pl);
    fesla_pattern_free(p);
}

static void test_limits_respected(void **st)
{
    (void)st;
    const char *pats[] = {
        ARC,
        "{\"type\":\"plane\",\"center\":[3.5,0,0],\"normal\":[1,0,0],\"width\":11,\"height\":6}",
        "{\"type\":\"cup\",\"radius\":3.5,\"opening\":[0,1,0],\"opening_half_angle_deg\":35}",
        "{\"type\":\"cylinder\",\"radius\":3.5,\"length\":8}",
        "{\"type\":\"arc\",\"radius\":0.5,\"start_deg\":0,\"span_deg\":360,\"height\":2}",
    };
    for (size_t i = 0; i < sizeof pats / sizeof *pats; i++) {
        fesla_pattern *p = pat(pats[i]);
        fesla_plan *pl = plan_with(p, NULL);
        fesla_summary s = judge(pl, NULL, 0);
        if (s.max_speed_um_s > model.v_max_um_s || s.max_accel_um_s2 > model.a_max_um_s2 ||
            s.max_jerk_um_s3 > model.j_max_um_s3)
            fail_msg("%s: v %g a %g j %g", pats[i], s.max_speed_um_s, s.max_accel_um_s2,
                     s.max_jerk_um_s3);
        fesla_plan_free(pl);
        fesla_pattern_free(p);
    }
}

static void refuse_plan(const char *json, const fesla_plan_options *o, const char *field)
{
    fesla_pattern *p = pat(json);
    fesla_error e;
    memset(&e, 0, sizeof e);
    fesla_plan *pl = fesla_plan_create(p, &model, o, &e);
    if (pl || strcmp(e.field, field) || !e.value[0])
        fail_msg("%s: expected refusal on %s, got %s: %s (got %s)", json, field,
                 pl ? "a plan" : e.field, e.problem, e.value);
    fesla_pattern_free(p);
}

static void test_budgets_refuse_absurd_plans(void **st)
{
    (void)st;
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    refuse_plan("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":2000,\"height\":2000}", &o,
                "duration");
    refuse_plan("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":5,\"height\":5,"
                "\"pulse_spacing_um\":1e-6}", &o, "duration");
    refuse_plan("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":5,\"height\":5,"
                "\"spot\":{\"lateral_um\":1e-4,\"axial_um\":1e-4}}", &o, "duration");
    o.max_duration_s = 0.05;
    refuse_plan(ARC, &o, "duration");
    fesla_plan_options_default(&o);
    o.max_samples = 500;
    refuse_plan(ARC, &o, "duration");
    fesla_plan_options_default(&o);
    o.rate_hz = 0;
    refuse_plan(ARC, &o, "rate_hz");
    fesla_plan_options_default(&o);
    o.rep_rate_hz = NAN;
    refuse_plan(ARC, &o, "rep_rate_hz");
    fesla_plan_options_default(&o);
    o.speed = 0;
    refuse_plan(ARC, &o, "speed");
    fesla_plan_options_default(&o);
    o.from_um[2] = INFINITY;
    refuse_plan(ARC, &o, "from");
    /* entirely outside the stage (the anchor is at the stage centre, 100 um from each end) */
    fesla_plan_options_default(&o);
    refuse_plan("{\"type\":\"plane\",\"center\":[0,0,150],\"normal\":[1,0,0],\"width\":5,"
                "\"height\":5}", &o, "pattern");
}

static void test_million_samples_bounded_memory(void **st)
{
    (void)st;
    /* about a minute at 20 kHz: a large plane cut with dense pulses */
    fesla_pattern *p = pat("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":150,\"height\":150,"
                           "\"pulse_spacing_um\":0.02}");
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    o.max_duration_s = 120;
    fesla_plan *pl = plan_with(p, &o);
    int64_t N = fesla_plan_samples(pl);
    assert_true(N >= 1000000);
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    long before = ru.ru_maxrss;
    static fesla_sample buf[2048];
    int64_t seen = 0, last = -1;
    size_t r;
    double dt = 1 / fesla_plan_rate(pl);
    while ((r = fesla_plan_read(pl, buf, 2048)) > 0) {
        for (size_t i = 0; i < r; i++) {
            assert_int_equal(buf[i].n, last + 1);
            last = buf[i].n;
        }
        seen += r;
    }
    assert_int_equal(seen, N);
    /* t = n / rate, never accumulated: the last sample's time is exact */
    assert_true(fabs((double)last * dt - (double)last / 20000.0) < 1e-12);
    getrusage(RUSAGE_SELF, &ru);
    assert_true(ru.ru_maxrss - before < 8 * 1024); /* kB: the stream allocates nothing */
    /* accuracy does not drift over a long plan */
    fesla_summary s = judge(pl, NULL, 0);
    assert_true(s.err_p99_um <= 0.2);
    assert_true(s.pulses > 100000);
    fesla_plan_free(pl);
    fesla_pattern_free(p);
}

/* Arcs over radii and spans: nominal p99 within tolerance and the surface covered. */
static void test_radii_and_spans(void **st)
{
    (void)st;
    double radii[] = {0.5, 2, 12, 90};
    double spans[] = {0.1, 10, 180, 359.9, 360};
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 5; j++) {
            if (radii[i] * spans[j] > 4000 && spans[j] < 360)
                continue; /* the 90 um semicircle is covered by the 360 case */
            char json[256];
            snprintf(json, sizeof json,
                     "{\"type\":\"arc\",\"radius\":%g,\"start_deg\":30,\"span_deg\":%g,"
                     "\"height\":2}",
                     radii[i], spans[j]);
            fesla_pattern *p = pat(json);
            fesla_plan *pl = plan_with(p, NULL);
            fesla_summary s = judge(pl, NULL, 1);
            if (!(s.err_p99_um <= 0.2 && s.coverage >= 0.995 && s.pulses > 0))
                fail_msg("%s: p99 %g coverage %g pulses %lld", json, s.err_p99_um, s.coverage,
                         (long long)s.pulses);
            fesla_plan_free(pl);
            fesla_pattern_free(p);
        }
}

/* The same cut far from the origin: same duration and the same accuracy. */
static void test_far_from_origin(void **st)
{
    (void)st;
    fesla_pattern *near = pat(ARC);
    fesla_pattern *far = pat("{\"type\":\"arc\",\"center\":[80,-60,90],\"radius\":4.5,"
                             "\"start_deg\":-135,\"span_deg\":90,\"height\":6}");
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    fesla_plan *a = plan_with(near, &o);
    o.from_um[0] = 80, o.from_um[1] = -60, o.from_um[2] = 90;
    fesla_plan *b = plan_with(far, &o);
    fesla_summary sa = judge(a, NULL, 1), sb = judge(b, NULL, 1);
    assert_int_equal(sa.samples, sb.samples);
    assert_true(fabs(sa.err_p99_um - sb.err_p99_um) < 1e-3);
    assert_true(fabs(sa.coverage - sb.coverage) < 1e-3);
    fesla_plan_free(a), fesla_plan_free(b);
    fesla_pattern_free(near), fesla_pattern_free(far);
}

static void test_keep_out_never_hit(void **st)
{
    (void)st;
    fesla_pattern *p = pat("{\"type\":\"plane\",\"center\":[-4,-3,0],\"normal\":[0,1,0],"
                           "\"width\":12,\"height\":6,"
                           "\"keep_out\":[{\"center\":[-7,-3,0],\"radius\":2}]}");
    fesla_plan *pl = plan_with(p, NULL);
    fesla_model truth[4] = {model, fesla_model_perturbed(&model, 0.9, 1),
                            fesla_model_perturbed(&model, 1.1, 1),
                            fesla_model_perturbed(&model, 1, 0.7)};
    for (int i = 0; i < 4; i++) {
        fesla_summary s = judge(pl, &truth[i], 0);
        assert_int_equal(s.keep_out_hits, 0);
        assert_true(s.pulses > 500);
    }
    fesla_plan_free(pl);
    fesla_pattern_free(p);
}

/* A keep-out far from the surface changes nothing on any raster (it once inverted a ring's
 * kept interval: "nothing to cut"); one on the surface is cut around, never hit, and the plan
 * stays complete. */
static void test_keep_outs_on_every_raster(void **st)
{
    (void)st;
    const char *surfaces[] = {
        "\"type\":\"plane\",\"normal\":[0,1,0],\"width\":6,\"height\":4",
        "\"type\":\"arc\",\"radius\":4.5,\"start_deg\":-135,\"span_deg\":90,\"height\":3",
        "\"type\":\"cylinder\",\"radius\":2.5,\"length\":3",
        "\"type\":\"cup\",\"radius\":2.5,\"opening_half_angle_deg\":50",
    };
    const char *on[] = {"[1,0,0.5]", "[-3.18,-3.18,0.5]", "[2.5,0,0.5]", "[0,-2.5,0]"};
    for (int i = 0; i < 4; i++) {
        char a[256], far[384], near[384];
        snprintf(a, sizeof a, "{%s}", surfaces[i]);
        snprintf(far, sizeof far, "{%s,\"keep_out\":[{\"center\":[40,-50,30],\"radius\":2}]}",
                 surfaces[i]);
        snprintf(near, sizeof near, "{%s,\"keep_out\":[{\"center\":%s,\"radius\":0.8}]}",
                 surfaces[i], on[i]);
        fesla_pattern *pa = pat(a), *pf = pat(far), *pn = pat(near);
        fesla_plan *la = plan_with(pa, NULL), *lf = plan_with(pf, NULL), *ln = plan_with(pn, NULL);
        assert_int_equal(fesla_plan_samples(la), fesla_plan_samples(lf));
        assert_string_equal(fesla_plan_outcome(lf), "complete");
        assert_string_equal(fesla_plan_outcome(ln), "complete");
        fesla_model truth[3] = {model, fesla_model_perturbed(&model, 0.9, 0.7),
                                fesla_model_perturbed(&model, 1.1, 0.7)};
        for (int m = 0; m < 3; m++) {
            fesla_summary s = judge(ln, &truth[m], 1);
            if (s.keep_out_hits || s.coverage < 0.995)
                fail_msg("%s on model %d: %lld hits, coverage %g", near, m,
                         (long long)s.keep_out_hits, s.coverage);
        }
        fesla_plan_free(la), fesla_plan_free(lf), fesla_plan_free(ln);
        fesla_pattern_free(pa), fesla_pattern_free(pf), fesla_pattern_free(pn);
    }
}

/* Refused as unplannable, naming `field` and saying `what`. */
static void unplannable(const fesla_pattern *p, const fesla_plan_options *o, const char *field,
                        const char *what)
{
    fesla_error e;
    memset(&e, 0, sizeof e);
    fesla_plan *pl = fesla_plan_create(p, &model, o, &e);
    if (pl || e.code != FESLA_ERROR_UNPLANNABLE || strcmp(e.field, field) ||
        !strstr(e.problem, what))
        fail_msg("expected unplannable '%s: %s', got %s %d '%s: %s (got %s)'", field, what,
                 pl ? "a plan" : "refusal", e.code, e.field, e.problem, e.value);
}

/* An arc (the generator drew it) whose every point lies inside its keep-outs has nothing to
 * cut: an invalid pattern, said at once and even with allow_partial, not "coverage 0". */
static void test_surface_inside_keep_outs(void **st)
{
    (void)st;
    fesla_pattern *p = pat("{\"type\":\"arc\",\"radius\":3.885,\"start_deg\":-159.12,"
                           "\"span_deg\":0.1485,\"height\":1.378,\"axis\":[-0.0017,0.0007,1],"
                           "\"center\":[1.4663,0.9398,0.3955],\"keep_out\":[{\"center\":"
                           "[-2.1627,-0.4492,0.9415],\"radius\":2.84}]}");
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    for (int partial = 0; partial < 2; partial++) {
        o.allow_partial = partial;
        fesla_error e;
        memset(&e, 0, sizeof e);
        fesla_plan *pl = fesla_plan_create(p, &model, &o, &e);
        assert_null(pl);
        assert_int_equal(e.code, FESLA_ERROR_INVALID);
        assert_string_equal(e.field, "pattern");
        assert_non_null(strstr(e.problem, "nothing to cut"));
    }
    fesla_pattern_free(p);
}

/* A surface partly beyond the stage's range cannot be cut completely: refused, or cut where
 * it can be and called partial when asked for. */
static void test_stage_range_clips(void **st)
{
    (void)st;
    /* half of this plane lies beyond the stage's z range (anchor 100, range 0..200) */
    fesla_pattern *p = pat("{\"type\":\"plane\",\"center\":[0,0,-100],\"normal\":[1,0,0],"
                           "\"width\":6,\"height\":6,\"up\":[0,1,0]}");
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    o.from_um[2] = -97;
    unplannable(p, &o, "pattern", "outside the stage range");
    o.allow_partial = 1;
    fesla_plan *pl = plan_with(p, &o);
    assert_string_equal(fesla_plan_outcome(pl), "partial");
    assert_true(fesla_plan_box(pl)->coverage < 0.9);
    fesla_summary s = judge(pl, NULL, 0);
    assert_true(s.nwarnings >= 1);
    assert_non_null(strstr(s.warnings[0], "stage range"));
    for (int k = 0; k < 3; k++) {
        assert_true(s.min_cmd_um[k] >= model.axis[k].min_um);
        assert_true(s.max_cmd_um[k] <= model.axis[k].max_um);
    }
    assert_true(s.pulses > 100);
    fesla_plan_free(pl);
    fesla_pattern_free(p);
}

/* auto is never longer than its forced candidates, and names the one it kept */
static void test_auto_keeps_the_shorter(void **st)
{
    (void)st;
    const char *cases[] = {ARC, "{\"type\":\"arc\",\"radius\":12,\"start_deg\":90,"
                                "\"span_deg\":180,\"height\":6}"};
    for (int c = 0; c < 2; c++) {
        fesla_pattern *p = pat(cases[c]);
        fesla_plan_options o;
        fesla_plan_options_default(&o);
        int64_t n[2];
        for (int k = 0; k < 2; k++) {
            o.shaper = k ? FESLA_SHAPER_NONE : FESLA_SHAPER_ZV;
            fesla_error e;
            fesla_plan *pl = fesla_plan_create(p, &model, &o, &e);
            n[k] = pl ? fesla_plan_samples(pl) : INT64_MAX;
            if (!pl)
                assert_int_equal(e.code, FESLA_ERROR_UNPLANNABLE);
            fesla_plan_free(pl);
        }
        o.shaper = FESLA_SHAPER_AUTO;
        fesla_plan *pl = plan_with(p, &o);
        int64_t na = fesla_plan_samples(pl);
        /* a forced shaper that misses at full speed is retried slower, which auto does
         * not need when its other candidate keeps the guarantee */
        if (na == n[0] || na == n[1])
            assert_string_equal(fesla_plan_shaper_name(pl), na == n[0] ? "zv" : "none");
        assert_true(na <= (n[0] > n[1] ? n[0] : n[1]) * 1.03);
        assert_string_equal(fesla_plan_outcome(pl), "complete");
        fesla_plan_free(pl);
        fesla_pattern_free(p);
    }
}

/* A forced shaper that bends a spiral off its sphere cannot keep the guarantee: refused
 * naming the coverage and the stage, kept as partial only on request; auto cuts it. */
static void test_low_coverage_is_refused(void **st)
{
    (void)st;
    fesla_pattern *p = pat("{\"type\":\"cup\",\"radius\":2.5,\"opening\":[-1,0.5,0.3],"
                           "\"opening_half_angle_deg\":60}");
    fesla_plan_options o;
    fesla_plan_options_default(&o);
    o.shaper = FESLA_SHAPER_ZV;
    o.speed = 4; /* and too fast for the slower retries to save it */
    unplannable(p, &o, "pattern", "cannot be covered within tolerance: coverage");
    o.allow_partial = 1;
    fesla_plan *pl = plan_with(p, &o);
    const fesla_box_result *b = fesla_plan_box(pl);
    assert_string_equal(fesla_plan_outcome(pl), "partial");
    assert_true(b->coverage < 0.995 && b->stages >= 5 && b->worst_stage[0]);
    assert_true(fesla_plan_part_coverage(pl, 0) == b->coverage);
    fesla_summary s = judge(pl, NULL, 1);
    assert_true(s.coverage < 0.999);
    fesla_plan_free(pl);
    fesla_plan_options_default(&o);
    pl = plan_with(p, &o);
    s = judge(pl, NULL, 1);
    assert_true(s.coverage >= 0.999);
    assert_string_equal(fesla_plan_outcome(pl), "complete");
    assert_true(fesla_plan_box(pl)->coverage >= 0.995);
    fesla_plan_free(pl);
    fesla_pattern_free(p);
}

/* A stage with a gain and a delay that is no whole sample: plans for its box hold at the box's
 * ends, and a stage off in gain or delay beyond what the plan was made for shows it. */
static void test_gain_and_fractional_delay(void **st)
{
    (void)st;
    fesla_model m;
    fesla_error e;
    const char *mj = "{\"delay_us\":47,\"uncertainty\":{\"f_rel\":[-0.02,0.02],"
                     "\"zeta_rel\":[-0.1,0.1],\"gain_rel\":[-0.002,0.002],"
                     "\"delay_us\":[-10,10]}}";
    assert_int_equal(fesla_model_parse(&m, mj, strlen(mj), &e), 0);
    fesla_pattern *p = pat(ARC);
    fesla_plan *pl = fesla_plan_create(p, &m, NULL, &e);
    assert_non_null(pl);
    double ends[2][3][4] = {{{0, 0, 0, 0}, {0, 0, 0, 0}, {0, 0, 0, 0}},
                            {{1, 1, 1, 1}, {1, 1, 1, 1}, {1, 1, 1, 1}}};
    for (int c = 0; c < 2; c++) {
        fesla_model t = fesla_model_box_point(&m, ends[c]);
        fesla_summary s = judge(pl, &t, 1);
        if (!(s.err_p99_um <= 0.2 && s.coverage >= 0.995 && s.keep_out_hits == 0))
            fail_msg("box end %d: p99 %g coverage %g", c, s.err_p99_um, s.coverage);
    }
    /* 5 % of gain is far outside the box: the arc about the start point comes out 0.2 um wide */
    fesla_model big = m;
    for (int k = 0; k < 3; k++)
        big.axis[k].gain = 1.05, big.box[k].gain[1] = 1.05;
    fesla_summary sl = judge(pl, &big, 0);
    assert_true(sl.err_p99_um > 0.2);
    fesla_plan_free(pl);
    fesla_pattern_free(p);
}

int main(void)
{
    fesla_model_p545(&model);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_stream_contract),
        cmocka_unit_test(test_limits_respected),
        cmocka_unit_test(test_budgets_refuse_absurd_plans),
        cmocka_unit_test(test_million_samples_bounded_memory),
        cmocka_unit_test(test_radii_and_spans),
        cmocka_unit_test(test_far_from_origin),
        cmocka_unit_test(test_keep_out_never_hit),
        cmocka_unit_test(test_stage_range_clips),
        cmocka_unit_test(test_surface_inside_keep_outs),
        cmocka_unit_test(test_keep_outs_on_every_raster),
        cmocka_unit_test(test_auto_keeps_the_shorter),
        cmocka_unit_test(test_low_coverage_is_refused),
        cmocka_unit_test(test_gain_and_fractional_delay),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
