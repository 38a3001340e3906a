/* test-sim-plan — a plan executed on the simulated instrument does what the planner said.
 *
 * fesla-plan's samples go to the sim stage as a wave (stage = anchor - sample position), its
 * gate and shutter columns as the wave's trigger lines driving the sim picker and an external
 * shutter. The sim runs the same reference model with its own code (world.c) and its own
 * timing rules for the picker's delay and the blade's delays, on a stage that is exactly the
 * planner's model (`preset = p545`); the pulses it delivers must be
 * the ones the planner predicted, one for one, and land on the intended surface.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <math.h>

#include <cmocka.h>

#include "fesla-patterns.h"
#include "simtest.h"

#define DEV(kind, world, ...) sim_device(kind, world, ##__VA_ARGS__, NULL)

static void run_pattern(const char *file)
{
    char path[512];
    snprintf(path, sizeof path, "%s/%s", getenv("FESLA_EXAMPLES"), file);
    FILE *fp = fopen(path, "rb");
    assert_non_null(fp);
    char text[4096];
    size_t len = fread(text, 1, sizeof text - 1, fp);
    fclose(fp);
    text[len] = 0;
    fesla_error pe;
    fesla_pattern *pat = fesla_pattern_parse(text, len, &pe);
    assert_non_null(pat);
    fesla_model m;
    fesla_model_p545(&m);
    fesla_plan *plan = fesla_plan_create(pat, &m, NULL, &pe);
    assert_non_null(plan);
    fesla_summary want;
    assert_int_equal(fesla_plan_evaluate(plan, NULL, 0, &want, &pe), 0);
    size_t N = (size_t)fesla_plan_samples(plan);
    double(*pos)[3] = malloc(N * sizeof *pos);
    uint8_t *lines = calloc(N, 1);
    fesla_sample s[1024];
    size_t got, i = 0;
    while ((got = fesla_plan_read(plan, s, 1024)) > 0)
        for (size_t k = 0; k < got; k++, i++) {
            for (int a = 0; a < 3; a++)
                pos[i][a] = 100 - s[k].cmd[a];
            lines[i] = (s[k].gate ? FESLA_LINE_GATE : 0) | (s[k].shutter ? FESLA_LINE_SHUTTER : 0);
        }
    assert_int_equal(i, N);

    char world[64];
    snprintf(world, sizeof world, "plan-%s", file);
    struct fesla_stage *st = DEV(FESLA_KIND_STAGE, world, "preset=p545", "noise_um=0");
    struct fesla_gate *g = DEV(FESLA_KIND_GATE, world);
    struct fesla_shutter *sh = DEV(FESLA_KIND_SHUTTER, world, "external=true");
    struct fesla_derr e;
    double start[3] = {100, 100, 100}; /* the plan starts with the focus on the sample origin */
    assert_int_equal(st->ops->move(st, start, &e), FESLA_OK);
    sleep_ms(100);
    struct fesla_wave w = {N, (const double(*)[3])pos, lines};
    assert_int_equal(st->ops->load(st, &w, &e), FESLA_OK);
    assert_int_equal(sh->ops->open(sh, 10000, &e), FESLA_OK); /* armed: follows the line */
    assert_int_equal(st->ops->start(st, 0, NULL, &e), FESLA_OK);
    assert_int_equal(st->ops->wait(st, 10000, &e), FESLA_OK);
    static struct fesla_pulse pl[65536];
    size_t n = 0, k;
    while (g->ops->read_pulses(g, pl + n, 65536 - n, &k, &e) == FESLA_OK && k)
        n += k;
    size_t delivered = 0;
    double worst = 0;
    for (size_t j = 0; j < n; j++) {
        if (!pl[j].delivered)
            continue;
        delivered++;
        double p[3] = {100 - pl[j].pos_um[0], 100 - pl[j].pos_um[1], 100 - pl[j].pos_um[2]};
        worst = fmax(worst, fesla_pattern_distance(pat, p));
    }
    printf("%s: planner predicted %lld pulses, the sim delivered %zu; worst distance %.3f um\n",
           file, (long long)want.pulses, delivered, worst);
    assert_int_equal(delivered, (size_t)want.pulses);
    assert_true(worst <= 0.2);
    free(pos), free(lines);
    sh->ops->destroy(sh), g->ops->destroy(g), st->ops->destroy(st);
    fesla_plan_free(plan);
    fesla_pattern_free(pat);
}

static void test_arc(void **st)
{
    (void)st;
    run_pattern("arc_front_Tm.json");
}

static void test_plane_with_keep_out(void **st)
{
    (void)st;
    run_pattern("plane_keep_out.json");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_arc),
        cmocka_unit_test(test_plane_with_keep_out),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
