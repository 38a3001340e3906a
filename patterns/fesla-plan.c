/* fesla-plan — plan a cut pattern and print the plan (DESIGN §4).
 *
 *   fesla-plan [options] PATTERN.json|-
 *     --format json|csv   summary object (default) or one row per sample
 *     --simulate          csv: add the modelled actual focus position
 *     --rate HZ --rep-rate HZ --model NAME|FILE --tolerance UM
 *     --shaper auto|none|zv|mzv|zvd|ei   --speed X   --from X,Y,Z
 *     --allow-partial     keep a plan that misses the guarantee somewhere in the model's box
 *                         (its summary then says "outcome": "partial" and gives the coverage)
 * Invalid input, and a pattern no plan can cut completely over the box, exit 2 with
 * "fesla-plan: <field>: <problem> (got <value>)".
 * This is the only file of patterns/ that does I/O.
 */
#include "fesla-patterns.h"

#include <errno.h>
#include <getopt.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#ifndef FESLA_MODEL_DIR
#define FESLA_MODEL_DIR "/usr/local/share/fesla/models"
#endif

static int die(const char *field, const char *problem, const char *value)
{
    fprintf(stderr, "fesla-plan: %s: %s (got %s)\n", field, problem, value);
    return 2;
}

static int die_err(const fesla_error *e) { return die(e->field, e->problem, e->value); }

static char *slurp(const char *path, size_t *len)
{
    FILE *f = strcmp(path, "-") ? fopen(path, "rb") : stdin;
    if (!f)
        return NULL;
    size_t cap = 4096, n = 0;
    char *buf = malloc(cap + 1);
    while (buf) {
        n += fread(buf + n, 1, cap - n, f);
        if (n < cap)
            break;
        if (cap >= (16u << 20)) { /* a pattern is a few hundred bytes */
            free(buf);
            buf = NULL;
            errno = EFBIG;
            break;
        }
        char *nb = realloc(buf, (cap *= 2) + 1);
        if (!nb)
            free(buf);
        buf = nb;
    }
    if (buf && ferror(f)) {
        free(buf);
        buf = NULL;
    }
    if (f != stdin)
        fclose(f);
    if (buf)
        buf[n] = 0;
    *len = n;
    return buf;
}

static int parse_num(const char *field, const char *s, double *out)
{
    char *end;
    errno = 0;
    double v = strtod(s, &end);
    if (errno || end == s || *end || !isfinite(v))
        return die(field, "must be a finite number", s);
    *out = v;
    return 0;
}

static int parse_vec(const char *field, const char *s, double out[3])
{
    char *end;
    const char *p = s;
    for (int i = 0; i < 3; i++) {
        errno = 0;
        out[i] = strtod(p, &end);
        if (errno || end == p || !isfinite(out[i]) || (i < 2 && *end != ',') || (i == 2 && *end))
            return die(field, "must be three numbers X,Y,Z", s);
        p = end + 1;
    }
    return 0;
}

static int load_model(const char *arg, fesla_model *m)
{
    if (!strcmp(arg, "p545")) {
        fesla_model_p545(m);
        return 0;
    }
    char path[4096];
    const char *dir = getenv("FESLA_MODEL_DIR") ? getenv("FESLA_MODEL_DIR") : FESLA_MODEL_DIR;
    if (strchr(arg, '/') || strstr(arg, ".json"))
        snprintf(path, sizeof path, "%s", arg);
    else
        snprintf(path, sizeof path, "%s/%s.json", dir, arg);
    size_t len;
    char *text = slurp(path, &len);
    if (!text)
        return die("--model", strerror(errno), arg);
    fesla_error e;
    int rc = fesla_model_parse(m, text, len, &e);
    free(text);
    if (rc) {
        char field[128], problem[4400];
        snprintf(field, sizeof field, "model.%s", e.field);
        snprintf(problem, sizeof problem, "%s (in %s)", e.problem, path);
        return die(field, problem, e.value);
    }
    return 0;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: fesla-plan [--format json|csv] [--simulate] [--rate HZ] [--rep-rate HZ]\n"
               "                  [--model NAME|FILE] [--tolerance UM] [--shaper KIND]\n"
               "                  [--speed X] [--from X,Y,Z] [--allow-partial] PATTERN.json|-\n");
}

static int print_json(fesla_plan *plan, const fesla_model *m, const fesla_plan_options *opt)
{
    fesla_summary s;
    fesla_error e;
    if (fesla_plan_evaluate(plan, NULL, 1, &s, &e))
        return die_err(&e);
    json_t *o = json_object();
    json_object_set_new(o, "duration_s", json_real(s.duration_s));
    json_object_set_new(o, "rate_hz", json_real(opt->rate_hz));
    json_object_set_new(o, "rep_rate_hz", json_real(opt->rep_rate_hz));
    json_object_set_new(o, "samples", json_integer(s.samples));
    json_object_set_new(o, "pulses", json_integer(s.pulses));
    json_object_set_new(o, "cut_length_um", json_real(s.cut_length_um));
    json_object_set_new(o, "max_speed_um_s", json_real(s.max_speed_um_s));
    json_object_set_new(o, "max_accel_um_s2", json_real(s.max_accel_um_s2));
    json_object_set_new(o, "max_jerk_um_s3", json_real(s.max_jerk_um_s3));
    json_object_set_new(o, "predicted",
                        json_pack("{sfsfsfsf}", "err_rms_um", s.err_rms_um, "err_p99_um",
                                  s.err_p99_um, "err_max_um", s.err_max_um, "coverage",
                                  s.coverage));
    const fesla_box_result *box = fesla_plan_box(plan);
    json_object_set_new(o, "outcome", json_string(fesla_plan_outcome(plan)));
    json_t *parts = json_array();
    for (int i = 0; i < fesla_pattern_parts(fesla_plan_pattern(plan)); i++)
        json_array_append_new(parts, json_real(fesla_plan_part_coverage(plan, i)));
    json_object_set_new(o, "box_coverage", json_real(box->coverage));
    json_object_set_new(o, "box",
                        json_pack("{sfsfsssisisfsIso}", "worst", box->coverage, "nominal",
                                  box->coverage_nominal, "worst_stage", box->worst_stage,
                                  "worst_part", box->worst_part, "stages", box->stages,
                                  "p99_um", box->p99_um, "keep_out_hits",
                                  (json_int_t)box->keep_out_hits, "parts", parts));
    json_t *w = json_array();
    for (int i = 0; i < s.nwarnings; i++)
        json_array_append_new(w, json_string(s.warnings[i]));
    json_object_set_new(o, "warnings", w);
    /* beyond the contract: what a user wants to know next */
    json_object_set_new(o, "cut_window_s",
                        json_real(s.pulses ? s.last_pulse_s - s.first_pulse_s : 0));
    json_object_set_new(o, "first_pulse_s", json_real(s.first_pulse_s));
    json_object_set_new(o, "keep_out_hits", json_integer(s.keep_out_hits));
    json_object_set_new(o, "raster", json_string(fesla_plan_raster(plan)));
    json_object_set_new(o, "shaper", json_string(fesla_plan_shaper_name(plan)));
    json_object_set_new(o, "model", json_string(m->name));
    json_t *range = json_array();
    for (int k = 0; k < 3; k++)
        json_array_append_new(range, json_pack("[ff]", s.min_cmd_um[k], s.max_cmd_um[k]));
    json_object_set_new(o, "stage_range_um", range);
    char *pj = fesla_pattern_to_json(fesla_plan_pattern(plan));
    json_object_set_new(o, "pattern", pj ? json_loads(pj, 0, NULL) : json_null());
    free(pj);
    int rc = json_dumpf(o, stdout, JSON_INDENT(2) | JSON_REAL_PRECISION(9));
    fputc('\n', stdout);
    json_decref(o);
    return rc ? 1 : 0;
}

static int print_csv(fesla_plan *plan, int simulate)
{
    static fesla_sample buf[4096];
    double dt = 1 / fesla_plan_rate(plan);
    fputs(simulate ? "t_s,x_um,y_um,z_um,gate,shutter,ax_um,ay_um,az_um\n"
                   : "t_s,x_um,y_um,z_um,gate,shutter\n",
          stdout);
    size_t got;
    while ((got = fesla_plan_read(plan, buf, 4096)) > 0)
        for (size_t i = 0; i < got; i++) {
            const fesla_sample *s = &buf[i];
            printf("%.9g,%.6f,%.6f,%.6f,%d,%d", s->n * dt, s->cmd[0], s->cmd[1], s->cmd[2],
                   s->gate, s->shutter);
            if (simulate)
                printf(",%.6f,%.6f,%.6f", s->act[0], s->act[1], s->act[2]);
            putchar('\n');
        }
    return ferror(stdout) ? 1 : 0;
}

int main(int argc, char **argv)
{
    enum { O_RATE = 256, O_REP, O_MODEL, O_TOL, O_SHAPER, O_SPEED, O_FROM, O_PARTIAL };
    static const struct option longopts[] = {
        {"format", required_argument, 0, 'f'}, {"simulate", no_argument, 0, 's'},
        {"rate", required_argument, 0, O_RATE}, {"rep-rate", required_argument, 0, O_REP},
        {"model", required_argument, 0, O_MODEL}, {"tolerance", required_argument, 0, O_TOL},
        {"shaper", required_argument, 0, O_SHAPER}, {"speed", required_argument, 0, O_SPEED},
        {"from", required_argument, 0, O_FROM}, {"allow-partial", no_argument, 0, O_PARTIAL},
        {"help", no_argument, 0, 'h'}, {0, 0, 0, 0}};
    fesla_plan_options opt;
    fesla_plan_options_default(&opt);
    fesla_model model;
    fesla_model_p545(&model);
    int csv = 0, simulate = 0, c, rc;
    opterr = 0;
    while ((c = getopt_long(argc, argv, "f:sh", longopts, NULL)) != -1) {
        switch (c) {
        case 'f':
            if (!strcmp(optarg, "csv"))
                csv = 1;
            else if (strcmp(optarg, "json"))
                return die("--format", "must be json or csv", optarg);
            break;
        case 's':
            simulate = 1;
            break;
        case O_RATE:
            if ((rc = parse_num("--rate", optarg, &opt.rate_hz)))
                return rc;
            break;
        case O_REP:
            if ((rc = parse_num("--rep-rate", optarg, &opt.rep_rate_hz)))
                return rc;
            break;
        case O_MODEL:
            if ((rc = load_model(optarg, &model)))
                return rc;
            break;
        case O_TOL:
            if ((rc = parse_num("--tolerance", optarg, &opt.tolerance_um)))
                return rc;
            if (!(opt.tolerance_um > 0))
                return die("--tolerance", "must be > 0", optarg);
            break;
        case O_SHAPER: {
            static const char *names[] = {"auto", "none", "zv", "mzv", "zvd", "ei"};
            static const fesla_shaper kinds[] = {FESLA_SHAPER_AUTO, FESLA_SHAPER_NONE,
                                                 FESLA_SHAPER_ZV,   FESLA_SHAPER_MZV,
                                                 FESLA_SHAPER_ZVD,  FESLA_SHAPER_EI};
            int found = -1;
            for (int i = 0; i < 6; i++)
                if (!strcmp(optarg, names[i]))
                    found = i;
            if (found < 0)
                return die("--shaper", "must be auto, none, zv, mzv, zvd or ei", optarg);
            opt.shaper = kinds[found];
            break;
        }
        case O_SPEED:
            if ((rc = parse_num("--speed", optarg, &opt.speed)))
                return rc;
            break;
        case O_FROM:
            if ((rc = parse_vec("--from", optarg, opt.from_um)))
                return rc;
            break;
        case O_PARTIAL:
            opt.allow_partial = 1;
            break;
        case 'h':
            usage(stdout);
            return 0;
        default: {
            const char *bad = argv[optind - 1];
            return die("options", optopt ? "is missing its value" : "unknown option", bad);
        }
        }
    }
    if (optind != argc - 1) {
        usage(stderr);
        return die("PATTERN", "exactly one pattern file (or -) is required",
                   optind < argc ? argv[argc - 1] : "nothing");
    }
    if (simulate && !csv)
        return die("--simulate", "only applies to --format csv", "--format json");
    const char *path = argv[optind];
    size_t len;
    char *text = slurp(path, &len);
    if (!text)
        return die("PATTERN", strerror(errno), path);
    fesla_error e;
    fesla_pattern *pat = fesla_pattern_parse(text, len, &e);
    free(text);
    if (!pat)
        return die_err(&e);
    fesla_plan *plan = fesla_plan_create(pat, &model, &opt, &e);
    if (!plan) {
        fesla_pattern_free(pat);
        return die_err(&e);
    }
    rc = csv ? print_csv(plan, simulate) : print_json(plan, &model, &opt);
    fesla_plan_free(plan);
    fesla_pattern_free(pat);
    return rc;
}
