/* fuzz-pattern — libFuzzer target: the pattern parser (patterns/pattern.c) and what is done
 * with a pattern it accepts.
 *
 * Each input is pattern JSON. An accepted pattern must survive the round trip: its JSON with
 * the defaults filled in parses again to the same JSON; its parts, tolerance, distances and
 * keep-out tests are asked at a few points and must be numbers (a NaN distance would let the
 * planner aim anywhere). A refused one must name the field and the problem.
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
    char *k = fesla_pattern_to_json(q);
    if (strcmp(j, k))
        die("the round trip changed it", k);
    if (fesla_pattern_parts(p) < 1 || !(fesla_pattern_tolerance(p) > 0))
        die("no parts or no tolerance", j);
    static const double pts[][3] = {{0, 0, 0}, {3, -2, 1}, {-10, 5, 20}, {1e3, 1e3, -1e3}};
    for (size_t i = 0; i < sizeof pts / sizeof pts[0]; i++) {
        double d = fesla_pattern_distance(p, pts[i]);
        if (isnan(d) || d < 0)
            die("a distance that is not a distance", j);
        (void)fesla_pattern_in_keep_out(p, pts[i]);
    }
    free(k);
    free(j);
    fesla_pattern_free(q);
    fesla_pattern_free(p);
    return 0;
}
