/* tests/bench/plan — the planner's speed and accuracy on the paper's patterns.
 *
 *   plan [--repeats N] [--sweep] [--shaper KIND] [--json] [--model FILE] [--f-width W]
 *        [--zeta-width W] PATTERN.json...
 *
 * For every pattern: planning CPU time (p50/p99 over repeats: building the plan, verifying it
 * over the model's box and producing every sample with its robust gate), the plan's duration
 * and pulses, and placement p99 and coverage of the delivered pulses on the nominal stage and
 * at every corner of the box (x and y at one corner of f x zeta, z at any: 16, and the
 * centre): the largest p99, and the corner with the lowest coverage. --sweep adds the run-time-against-error table: the
 * speed knob from 0.5 to 2 (1 = the planner's robust choice) against duration and worst-case
 * p99/coverage. Prints a table, and with --json one JSON object per line.
 * --model plans for a model file (e.g. tests/bench/models/sim-default-identified.json, the
 * default sim stage as stage.identify found it) instead of p545; --f-width W replaces every
 * axis' f range by nominal * (1 -+ W), the rest of the box as it is (the duration against
 * box width table of docs/planner.md); --zeta-width W the same for zeta. When the box has a width in gain or delay, the two
 * stages whose lag is most extreme in every parameter at once are judged too.
 * Never a timed test: run it, read the numbers (tests/bench/README.md).
 */
#include "fesla-patterns.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static double cpu_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
    return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static char *slurp(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (!f)
        return NULL;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *b = malloc(n + 1);
    if (b && fread(b, 1, n, f) != (size_t)n) {
        free(b);
        b = NULL;
    }
    if (b)
        b[n] = 0;
    fclose(f);
    return b;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

static const char *base(const char *p)
{
    const char *s = strrchr(p, '/');
    return s ? s + 1 : p;
}

/* Nominal, then every corner of the model's box in f and zeta (gain and delay at their
 * centre): the lateral axes x and y at one corner of theirs, z at any corner of its own
 * (4 x 4), the box's centre, and the two lag extremes over every parameter (slowest: f low,
 * zeta high, gain low, delay long; fastest: the reverse). */
#define NSTAGES 20
struct judged {
    fesla_summary s[NSTAGES];
    char name[NSTAGES][48];
    int worst; /* the stage with the lowest coverage (the largest p99 on a tie) */
};

static int judge(fesla_plan *plan, const fesla_model *m, struct judged *j)
{
    fesla_model models[NSTAGES];
    models[0] = *m;
    snprintf(j->name[0], sizeof j->name[0], "nominal");
    static const char *corner[4] = {"f-z-", "f-z+", "f+z-", "f+z+"};
    for (int c = 0; c < 16; c++) {
        double where[3][4] = {{0}};
        for (int k = 0; k < 3; k++) {
            int cc = k < 2 ? c / 4 : c % 4; /* x and y together, z on its own */
            where[k][0] = cc >> 1, where[k][1] = cc & 1, where[k][2] = where[k][3] = 0.5;
        }
        models[1 + c] = fesla_model_box_point(m, where);
        snprintf(j->name[1 + c], sizeof j->name[0], "xy %s z %s", corner[c / 4], corner[c % 4]);
    }
    double mid[3][4] = {{0.5, 0.5, 0.5, 0.5}, {0.5, 0.5, 0.5, 0.5}, {0.5, 0.5, 0.5, 0.5}};
    models[17] = fesla_model_box_point(m, mid);
    snprintf(j->name[17], sizeof j->name[0], "centre");
    for (int e = 0; e < 2; e++) {
        double w[3][4];
        for (int k = 0; k < 3; k++)
            w[k][0] = e, w[k][1] = 1 - e, w[k][2] = e, w[k][3] = 1 - e;
        models[18 + e] = fesla_model_box_point(m, w);
        snprintf(j->name[18 + e], sizeof j->name[0], e ? "fastest" : "slowest");
    }
    fesla_error e;
    j->worst = 0;
    for (int i = 0; i < NSTAGES; i++) {
        if (fesla_plan_evaluate(plan, &models[i], 1, &j->s[i], &e)) {
            fprintf(stderr, "evaluate: %s: %s\n", e.field, e.problem);
            return -1;
        }
        const fesla_summary *a = &j->s[i], *w = &j->s[j->worst];
        if (a->coverage < w->coverage || (a->coverage == w->coverage && a->err_p99_um > w->err_p99_um))
            j->worst = i;
    }
    return 0;
}

int main(int argc, char **argv)
{
    int repeats = 30, sweep = 0, json = 0;
    const char *model_path = NULL;
    double f_width = 0, zeta_width = 0;
    fesla_plan_options opt;
    fesla_plan_options_default(&opt);
    int first = 1;
    for (; first < argc && argv[first][0] == '-'; first++) {
        if (!strcmp(argv[first], "--repeats") && first + 1 < argc)
            repeats = atoi(argv[++first]);
        else if (!strcmp(argv[first], "--sweep"))
            sweep = 1;
        else if (!strcmp(argv[first], "--json"))
            json = 1;
        else if (!strcmp(argv[first], "--shaper") && first + 1 < argc) {
            const char *k = argv[++first];
            opt.shaper = !strcmp(k, "none")  ? FESLA_SHAPER_NONE
                         : !strcmp(k, "zv")  ? FESLA_SHAPER_ZV
                         : !strcmp(k, "mzv") ? FESLA_SHAPER_MZV
                         : !strcmp(k, "zvd") ? FESLA_SHAPER_ZVD
                         : !strcmp(k, "ei")  ? FESLA_SHAPER_EI
                                             : FESLA_SHAPER_AUTO;
        } else if (!strcmp(argv[first], "--model") && first + 1 < argc) {
            model_path = argv[++first];
        } else if (!strcmp(argv[first], "--f-width") && first + 1 < argc) {
            f_width = atof(argv[++first]);
        } else if (!strcmp(argv[first], "--zeta-width") && first + 1 < argc) {
            zeta_width = atof(argv[++first]);
        } else {
            fprintf(stderr, "usage: plan [--repeats N] [--sweep] [--shaper K] [--json] "
                            "[--model FILE] [--f-width W] [--zeta-width W] P.json...\n");
            return 2;
        }
    }
    if (repeats < 1)
        repeats = 1;
    fesla_model model;
    fesla_model_p545(&model);
    if (model_path) {
        char *mt = slurp(model_path);
        fesla_error me;
        if (!mt || fesla_model_parse(&model, mt, strlen(mt), &me)) {
            fprintf(stderr, "%s: cannot load model%s%s\n", model_path, mt ? ": " : "",
                    mt ? me.problem : "");
            return 2;
        }
        free(mt);
    }
    for (int k = 0; k < 3; k++) {
        if (f_width > 0) {
            model.box[k].f_hz[0] = model.axis[k].f_hz * (1 - f_width);
            model.box[k].f_hz[1] = model.axis[k].f_hz * (1 + f_width);
        }
        if (zeta_width > 0) {
            model.box[k].zeta[0] = model.axis[k].zeta * (1 - zeta_width);
            model.box[k].zeta[1] = model.axis[k].zeta * (1 + zeta_width);
        }
    }
    static fesla_sample buf[4096];
    printf("%-24s %7s %7s %6s %6s | %-13s | %-13s | %-15s %-13s | %5s %5s %5s\n", "pattern",
           "cpu50ms", "cpu99ms", "dur_ms", "pulses", "nominal p99/cov", "max p99 corner",
           "worst corner", "p99/cov", "v/vmx", "a/amx", "j/jmx");
    int bad = 0;
    for (int a = first; a < argc; a++) {
        char *text = slurp(argv[a]);
        fesla_error e;
        fesla_pattern *pat = text ? fesla_pattern_parse(text, strlen(text), &e) : NULL;
        free(text);
        if (!pat) {
            fprintf(stderr, "%s: cannot load\n", argv[a]);
            bad = 1;
            continue;
        }
        double *t = malloc(repeats * sizeof *t);
        fesla_plan *plan = NULL;
        for (int r = 0; r < repeats; r++) {
            double t0 = cpu_now();
            fesla_plan *p = fesla_plan_create(pat, &model, &opt, &e);
            if (p)
                while (fesla_plan_read(p, buf, 4096) > 0)
                    ;
            t[r] = (cpu_now() - t0) * 1e3;
            if (!p) {
                fprintf(stderr, "%s: %s: %s (got %s)\n", argv[a], e.field, e.problem, e.value);
                bad = 1;
                break;
            }
            if (r == repeats - 1)
                plan = p;
            else
                fesla_plan_free(p);
        }
        if (!plan) {
            free(t);
            fesla_pattern_free(pat);
            continue;
        }
        qsort(t, repeats, sizeof *t, cmp);
        double p50 = t[repeats / 2], p99 = t[(int)((repeats - 1) * 0.99)];
        struct judged j;
        if (judge(plan, &model, &j)) {
            bad = 1;
        } else {
            const fesla_summary *n = &j.s[0];
            printf("%-24.24s %7.3f %7.3f %6.1f %6lld |", base(argv[a]), p50, p99,
                   n->duration_s * 1e3, (long long)n->pulses);
            double w99 = 0;
            for (int i = 1; i < NSTAGES; i++)
                w99 = j.s[i].err_p99_um > w99 ? j.s[i].err_p99_um : w99;
            const fesla_summary *w = &j.s[j.worst];
            printf(" %5.3f %7.4f | %13.3f | %-15s %5.3f %7.4f |", n->err_p99_um, n->coverage, w99,
                   j.name[j.worst], w->err_p99_um, w->coverage);
            printf(" %5.2f %5.2f %5.2f  %s/%s\n", n->max_speed_um_s / model.v_max_um_s,
                   n->max_accel_um_s2 / model.a_max_um_s2, n->max_jerk_um_s3 / model.j_max_um_s3,
                   fesla_plan_raster(plan), fesla_plan_shaper_name(plan));
            if (json) {
                printf("{\"pattern\":\"%s\",\"cpu_p50_ms\":%.4f,\"cpu_p99_ms\":%.4f,"
                       "\"duration_ms\":%.3f,\"pulses\":%lld,\"raster\":\"%s\",\"shaper\":\"%s\"",
                       base(argv[a]), p50, p99, n->duration_s * 1e3, (long long)n->pulses,
                       fesla_plan_raster(plan), fesla_plan_shaper_name(plan));
                for (int i = 0; i < NSTAGES; i++)
                    printf(",\"%s\":{\"p99_um\":%.4f,\"max_um\":%.4f,\"coverage\":%.5f,"
                           "\"keep_out_hits\":%lld}",
                           j.name[i], j.s[i].err_p99_um, j.s[i].err_max_um, j.s[i].coverage,
                           (long long)j.s[i].keep_out_hits);
                printf(",\"max_speed\":%.1f,\"max_accel\":%.4g,\"max_jerk\":%.4g}\n",
                       n->max_speed_um_s, n->max_accel_um_s2, n->max_jerk_um_s3);
            }
        }
        if (sweep) {
            printf("  speed  dur_ms  worst_p99  worst_cov\n");
            for (double s = 0.5; s <= 2.001; s += 0.25) {
                fesla_plan_options o2 = opt;
                o2.speed = s;
                fesla_plan *p = fesla_plan_create(pat, &model, &o2, &e);
                if (!p || judge(p, &model, &j)) {
                    printf("  %5.2f  (%s: %s)\n", s, e.field, e.problem);
                    fesla_plan_free(p);
                    continue;
                }
                double w99 = 0, wcov = 1;
                for (int i = 0; i < NSTAGES; i++) {
                    w99 = j.s[i].err_p99_um > w99 ? j.s[i].err_p99_um : w99;
                    wcov = j.s[i].coverage < wcov ? j.s[i].coverage : wcov;
                }
                printf("  %5.2f  %6.1f  %9.3f  %9.4f\n", s, j.s[0].duration_s * 1e3, w99, wcov);
                fesla_plan_free(p);
            }
        }
        fesla_plan_free(plan);
        fesla_pattern_free(pat);
        free(t);
    }
    return bad;
}
