/* fuzz-pattern — libFuzzer target: the pattern parser (patterns/pattern.c) and what is done
 * with a pattern it accepts.
 *
 * Each input is pattern JSON. An accepted pattern must survive the round trip: its JSON with
 * the defaults filled in parses again, to the same surface (the same parts and tolerance, the
 * same distances at a few points to 1e-9 um; the text itself may differ in the last digits,
 * since to_json prints 12 significant digits of a normalised vector), and the same keep-outs.
 * Distances must be numbers >= 0 (a NaN would let the planner aim anywhere). A refused one must
 * name the problem.
 */
#include "fesla-patterns.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void die(const char *what, const char *detail)
{
    fprintf(stderr, "fuzz-pattern: %s: %s\n", what, detail ? detail : "");
    __builtin_trap();
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fesla_error err;
    memset(&err, 0, sizeof err);
    fesla_pattern *p = fesla_pattern_parse((const char *)data, size, &err);
    if (!p) {
        if (!err.problem[0])
            die("refused without a problem", err.field);
        return 0;
    }
    char *j = fesla_pattern_to_json(p);
    if (!j)
        die("no JSON for an accepted pattern", NULL);
    fesla_pattern *q = fesla_pattern_parse(j, strlen(j), &err);
    if (!q)
        die("its own JSON does not parse again", j);
    if (fesla_pattern_parts(p) < 1 || !(fesla_pattern_tolerance(p) > 0))
        die("no parts or no tolerance", j);
    if (fesla_pattern_parts(p) != fesla_pattern_parts(q) ||
        fesla_pattern_tolerance(p) != fesla_pattern_tolerance(q))
        die("the round trip changed its parts or tolerance", j);
    static const double pts[][3] = {{0, 0, 0}, {3, -2, 1}, {-10, 5, 20}, {1e3, 1e3, -1e3}};
    for (size_t i = 0; i < sizeof pts / sizeof pts[0]; i++) {
        double d = fesla_pattern_distance(p, pts[i]), e = fesla_pattern_distance(q, pts[i]);
        if (isnan(d) || d < 0)
            die("a distance that is not a distance", j);
        if (!(fabs(d - e) <= 1e-9 * (1 + fabs(d))))
            die("the round trip moved the surface", j);
        if (fesla_pattern_in_keep_out(p, pts[i]) != fesla_pattern_in_keep_out(q, pts[i]))
            die("the round trip changed a keep-out", j);
    }
    free(j);
    fesla_pattern_free(q);
    fesla_pattern_free(p);
    return 0;
}
