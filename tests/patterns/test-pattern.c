/* test-pattern — pattern JSON: what is accepted, what is refused, and how refusals read.
 *
 * Every degenerate input of DESIGN §3 (zero-length normal, normal parallel to up, radius <= 0,
 * spans outside (0, 360], non-finite numbers, absurd sizes) must be an error that names the
 * field and quotes the value; nothing is silently fixed.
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

static fesla_pattern *parse(const char *s, fesla_error *e)
{
    memset(e, 0, sizeof *e);
    return fesla_pattern_parse(s, strlen(s), e);
}

/* Refused, with the expected field and a value quote containing `val`. */
static void refused(const char *json, const char *field, const char *val)
{
    fesla_error e;
    fesla_pattern *p = parse(json, &e);
    if (p || strcmp(e.field, field) || (val && !strstr(e.value, val)))
        fail_msg("%s\n  expected refusal on field '%s' value~'%s'\n  got %s: field '%s' "
                 "problem '%s' value '%s'",
                 json, field, val ? val : "", p ? "ACCEPTED" : "refusal", e.field, e.problem,
                 e.value);
    assert_true(strlen(e.problem) > 3);
    fesla_pattern_free(p);
}

static void test_defaults_filled_in(void **st)
{
    (void)st;
    fesla_error e;
    fesla_pattern *p = parse("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":10,\"height\":6}", &e);
    assert_non_null(p);
    assert_int_equal(p->nparts, 1);
    const struct part *q = &p->parts[0];
    assert_float_equal(q->lateral_um, 0.5, 1e-12);
    assert_float_equal(q->axial_um, 1.5, 1e-12);
    assert_float_equal(q->spacing_um, 0.2, 1e-12);
    assert_float_equal(q->tol_um, 0.2, 1e-12);
    /* v = up made orthogonal to the normal, u = v x normal */
    assert_float_equal(q->v[2], 1, 1e-12);
    assert_float_equal(q->u[1], 1, 1e-12);
    char *j = fesla_pattern_to_json(p);
    assert_non_null(strstr(j, "\"tolerance_um\":0.2"));
    free(j);
    fesla_pattern_free(p);
}

static void test_arc_angle_origin(void **st)
{
    (void)st;
    fesla_error e;
    /* axis z: angle 0 at +x, increasing toward +y */
    fesla_pattern *p = parse("{\"type\":\"arc\",\"radius\":4,\"start_deg\":90,\"span_deg\":10,"
                             "\"height\":2}", &e);
    assert_non_null(p);
    const struct part *q = &p->parts[0];
    assert_float_equal(q->e1[0], 1, 1e-12);
    assert_float_equal(q->e2[1], 1, 1e-12);
    assert_float_equal(q->start, M_PI / 2, 1e-12);
    fesla_pattern_free(p);
    /* axis x: angle 0 along y (DESIGN §3) */
    p = parse("{\"type\":\"arc\",\"radius\":4,\"start_deg\":0,\"span_deg\":10,\"height\":2,"
              "\"axis\":[1,0,0]}", &e);
    assert_non_null(p);
    assert_float_equal(p->parts[0].e1[1], 1, 1e-12);
    fesla_pattern_free(p);
    /* oblique axis: x made orthogonal to it */
    p = parse("{\"type\":\"arc\",\"radius\":4,\"start_deg\":0,\"span_deg\":10,\"height\":2,"
              "\"axis\":[1,1,0]}", &e);
    assert_non_null(p);
    assert_float_equal(p->parts[0].e1[0], sqrt(0.5), 1e-12);
    assert_float_equal(p->parts[0].e1[1], -sqrt(0.5), 1e-12);
    fesla_pattern_free(p);
}

static void test_shared_patterns_parse(void **st)
{
    (void)st;
    static const char *names[] = {"arc_above_Tp",       "arc_front_Tm",     "cup_open_posterior",
                                  "cup_open_transverse", "cylinder_open_y", "double_plane_yz",
                                  "plane_keep_out",     "plane_xz_below",   "plane_yz_posterior",
                                  "pnc_plane_oblique",  "semicircle_anterior"};
    for (size_t i = 0; i < sizeof names / sizeof *names; i++) {
        char path[512];
        snprintf(path, sizeof path, "%s/%s.json", getenv("FESLA_EXAMPLES"), names[i]);
        FILE *f = fopen(path, "rb");
        assert_non_null(f);
        char buf[4096];
        size_t n = fread(buf, 1, sizeof buf - 1, f);
        fclose(f);
        buf[n] = 0;
        fesla_error e;
        fesla_pattern *p = parse(buf, &e);
        if (!p)
            fail_msg("%s: %s: %s (got %s)", names[i], e.field, e.problem, e.value);
        fesla_pattern_free(p);
    }
}

static void test_multi_flattens_and_inherits(void **st)
{
    (void)st;
    fesla_error e;
    fesla_pattern *p = parse(
        "{\"type\":\"multi\",\"center\":[1,0,0],\"tolerance_um\":0.1,"
        "\"keep_out\":[{\"center\":[0,0,0],\"radius\":1}],\"parts\":["
        "{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":2,\"height\":2},"
        "{\"type\":\"multi\",\"parts\":[{\"type\":\"cup\",\"center\":[0,5,0],\"radius\":2,"
        "\"opening_half_angle_deg\":20,\"tolerance_um\":0.3}]}]}",
        &e);
    assert_non_null(p);
    assert_int_equal(p->nparts, 2);
    assert_float_equal(p->parts[0].c[0], 1, 1e-12);       /* translated by the multi */
    assert_float_equal(p->parts[1].c[1], 5, 1e-12);
    assert_float_equal(p->parts[0].tol_um, 0.1, 1e-12);   /* inherited */
    assert_float_equal(p->parts[1].tol_um, 0.3, 1e-12);   /* own value wins */
    assert_int_equal(p->parts[1].nkeep, 1);               /* keep-outs apply to every part */
    assert_string_equal(p->parts[1].path, "parts[1].parts[0]");
    fesla_pattern_free(p);
}

/* A multi of more surfaces than any plan could visit is refused by name before its parts are
 * read; one of 10^4 parses (parts grow by doubling, not one realloc each). */
static void test_huge_multis(void **st)
{
    (void)st;
    const char *part = "{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1},";
    for (int n = 10000; n <= 100000; n += 90000) {
        size_t lp = strlen(part), len = lp * (size_t)n + 64;
        char *json = malloc(len);
        if (!json)
            fail();
        const char *head = "{\"type\":\"multi\",\"parts\":[";
        size_t k = strlen(head);
        memcpy(json, head, k);
        for (int i = 0; i < n; i++, k += lp)
            memcpy(json + k, part, lp);
        memcpy(json + k - 1, "]}", 3);
        fesla_error e;
        fesla_pattern *p = parse(json, &e);
        if (n == 10000) {
            assert_non_null(p);
            assert_int_equal(fesla_pattern_parts(p), 10000);
        } else {
            assert_null(p);
            assert_string_equal(e.field, "parts");
            assert_non_null(strstr(e.value, "100000"));
        }
        fesla_pattern_free(p);
        free(json);
    }
}

static void test_degenerate_inputs(void **st)
{
    (void)st;
    refused("not json", "(json)", "line 1");
    /* below the 0.5 nm any size of a surface must have */
    refused("{\"type\":\"arc\",\"radius\":1e-9,\"start_deg\":0,\"span_deg\":90,\"height\":1}",
            "radius", "1e-9");
    refused("{\"type\":\"arc\",\"radius\":2,\"start_deg\":0,\"span_deg\":1e-12,\"height\":1}",
            "span_deg", "1e-12");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":0.0001,\"height\":1}", "width",
            "0.0001");
    refused("{\"type\":\"multi\",\"parts\":[{\"type\":\"cylinder\",\"radius\":1,"
            "\"length\":0.0004}]}", "parts[0].length", "0.0004");
    refused("[1,2]", "pattern", "[1,2]");
    refused("{}", "type", NULL);
    refused("{\"type\":7}", "type", "7");
    refused("{\"type\":\"sphere\",\"radius\":1}", "type", "sphere");
    refused("{\"type\":\"plane\",\"normal\":[0,0,0],\"width\":1,\"height\":1}", "normal", "[0,0,0]");
    refused("{\"type\":\"plane\",\"normal\":[0,0,2],\"width\":1,\"height\":1}", "normal", "[0,0,2]");
    refused("{\"type\":\"plane\",\"normal\":[1e-9,0,1],\"width\":1,\"height\":1}", "normal", "1e-9");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"up\":[2,0,0],\"width\":1,\"height\":1}", "normal", NULL);
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":0,\"height\":1}", "width", "0");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":-3,\"height\":1}", "width", "-3");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1e9,\"height\":1}", "width", "1000000000");
    refused("{\"type\":\"plane\",\"normal\":[1,0],\"width\":1,\"height\":1}", "normal", "[1,0]");
    refused("{\"type\":\"plane\",\"normal\":[1,0,\"a\"],\"width\":1,\"height\":1}", "normal", NULL);
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,\"colour\":2}", "colour", "2");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":\"NaN\",\"height\":1}", "width", "NaN");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1e999,\"height\":1}", "(json)", NULL);
    refused("{\"type\":\"arc\",\"radius\":0,\"start_deg\":0,\"span_deg\":90,\"height\":6}", "radius", "0");
    refused("{\"type\":\"arc\",\"radius\":-1,\"start_deg\":0,\"span_deg\":90,\"height\":6}", "radius", "-1");
    refused("{\"type\":\"arc\",\"radius\":4,\"start_deg\":0,\"span_deg\":0,\"height\":6}", "span_deg", "0");
    refused("{\"type\":\"arc\",\"radius\":4,\"start_deg\":0,\"span_deg\":360.5,\"height\":6}", "span_deg", "360.5");
    refused("{\"type\":\"arc\",\"radius\":4,\"start_deg\":0,\"span_deg\":-10,\"height\":6}", "span_deg", "-10");
    refused("{\"type\":\"arc\",\"radius\":4,\"span_deg\":90,\"height\":6}", "start_deg", NULL);
    refused("{\"type\":\"arc\",\"radius\":4,\"start_deg\":0,\"span_deg\":90,\"height\":6,"
            "\"axis\":[1,1e-8,0]}", "axis", "1e-8");
    refused("{\"type\":\"cylinder\",\"radius\":4,\"length\":0}", "length", "0");
    refused("{\"type\":\"cylinder\",\"radius\":4,\"length\":3,\"axis\":[0,0,0]}", "axis", NULL);
    refused("{\"type\":\"cup\",\"radius\":4,\"opening_half_angle_deg\":180}", "opening_half_angle_deg", "180");
    refused("{\"type\":\"cup\",\"radius\":4,\"opening_half_angle_deg\":-1}", "opening_half_angle_deg", "-1");
    refused("{\"type\":\"cup\",\"radius\":4}", "opening_half_angle_deg", NULL);
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,\"spot\":{\"lateral_um\":0}}",
            "spot.lateral_um", "0");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,\"spot\":{\"lateral\":1}}",
            "spot.lateral", NULL);
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,\"pulse_spacing_um\":0}",
            "pulse_spacing_um", "0");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,\"tolerance_um\":-0.1}",
            "tolerance_um", "-0.1");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,"
            "\"keep_out\":[{\"center\":[0,0,0],\"radius\":0}]}", "keep_out[0].radius", "0");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"height\":1,"
            "\"keep_out\":[{\"radius\":1}]}", "keep_out[0].center", NULL);
    refused("{\"type\":\"multi\",\"parts\":[]}", "parts", "[]");
    refused("{\"type\":\"multi\",\"parts\":[{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,"
            "\"height\":1},{\"type\":\"arc\",\"radius\":-2,\"start_deg\":0,\"span_deg\":9,"
            "\"height\":1}]}", "parts[1].radius", "-2");
    refused("{\"type\":\"plane\",\"normal\":[1,0,0],\"width\":1,\"width\":2,\"height\":1}", "(json)", NULL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_defaults_filled_in),
        cmocka_unit_test(test_arc_angle_origin),
        cmocka_unit_test(test_shared_patterns_parse),
        cmocka_unit_test(test_multi_flattens_and_inherits),
        cmocka_unit_test(test_degenerate_inputs),
        cmocka_unit_test(test_huge_multis),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
