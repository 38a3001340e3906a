/* fesla-twin — run the digital-twin embryo (docs/twin.md).
 *
 *   fesla-twin [--param NAME=VALUE]... [resolution] MODE
 *     (no mode)             the linear theory at these parameters, JSON
 *     --onset               numerical Hopf onset M_c and period there, with the analytic values
 *     --relax --y0 UM       fitted centring time tau_s after a release from y0
 *     --spring [--force PN] centring spring constant from the displacement under a force
 *     --simulate SECONDS --y0 UM [--format csv|json] [--every S]
 *   resolution: --dt S --n N --azimuth K --stochastic --seed N
 * NAME is a Table S1 name: W Vg lambda gamma kappa r f0 eta M. Invalid input exits 2 with
 * "fesla-twin: <param>: <problem> (got <value>)". This is the only file of twin/ that does I/O.
 */
#include "fesla-twin.h"

#include <errno.h>
#include <getopt.h>
#include <jansson.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int die(const char *field, const char *problem, const char *value)
{
    fprintf(stderr, "fesla-twin: %s: %s (got %s)\n", field, problem, value);
    return 2;
}

static int die_err(const fesla_twin_error *e) { return die(e->field, e->problem, e->value); }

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

static int parse_int(const char *field, const char *s, long lo, long hi, long *out)
{
    char *end, range[64];
    errno = 0;
    long v = strtol(s, &end, 10);
    snprintf(range, sizeof range, "must be an integer in [%ld, %ld]", lo, hi);
    if (errno || end == s || *end || v < lo || v > hi)
        return die(field, range, s);
    *out = v;
    return 0;
}

static int parse_param(fesla_twin_params *p, const char *arg)
{
    const char *eq = strchr(arg, '=');
    if (!eq || eq == arg)
        return die("--param", "must be NAME=VALUE with a Table S1 name", arg);
    char name[64];
    snprintf(name, sizeof name, "%.*s", (int)(eq - arg), arg);
    if (isnan(fesla_twin_param_get(p, name)))
        return die(name, "is not a parameter (W, Vg, lambda, gamma, kappa, r, f0, eta, M)", arg);
    double v;
    if (parse_num(name, eq + 1, &v))
        return 2;
    fesla_twin_error e;
    if (fesla_twin_param_set(p, name, v, &e))
        return die_err(&e);
    return 0;
}

static void usage(FILE *f)
{
    fputs("usage: fesla-twin [--param NAME=VALUE]... [--dt S] [--n N] [--azimuth K]\n"
          "                  [--stochastic] [--seed N] [MODE]\n"
          "modes: (none: linear theory) | --onset | --relax --y0 UM | --spring [--force PN]\n"
          "       | --simulate SECONDS --y0 UM [--format csv|json] [--every S]\n"
          "NAME: W Vg lambda gamma kappa r f0 eta M (Table S1 names and units: um, s, pN)\n",
          f);
}

/* JSON numbers: infinities (no onset) become null */
static json_t *num(double v) { return isfinite(v) ? json_real(v) : json_null(); }

static const char *regime_name(int r)
{
    static const char *const n[] = {"overdamped", "underdamped", "oscillating", "decentering"};
    return r >= 0 && r < 4 ? n[r] : "?";
}

static json_t *params_json(const fesla_twin_params *p)
{
    json_t *o = json_object();
    for (const char *const *n = fesla_twin_param_names(); *n; n++)
        json_object_set_new(o, *n, json_real(fesla_twin_param_get(p, *n)));
    return o;
}

static json_t *linear_json(const fesla_twin_linear *L)
{
    return json_pack("{s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:o,s:s}",
                     "omega_bar", num(L->omega_bar), "omega_bar_paper", num(L->omega_bar_paper),
                     "P_bar", num(L->P_bar), "B", num(L->B), "M_c", num(L->M_c), "M_c_paper",
                     num(L->M_c_paper), "omega_c", num(L->omega_c), "period_s", num(L->period_c_s),
                     "period_s_paper",
                     num(L->omega_c_paper > 0 ? 2 * M_PI / L->omega_c_paper : INFINITY), "k_s",
                     num(L->k_s), "k_s_paper", num(L->k_s_paper), "tau_c_paper",
                     num(L->tau_c_paper), "tau_slow_s", num(L->tau_slow_s), "period_at_M_s",
                     num(L->period_s), "growth_at_M", num(L->sigma_re[0]), "c", num(L->c),
                     "regime", regime_name(L->regime));
}

static int print_json(json_t *o)
{
    char *s = json_dumps(o, JSON_INDENT(1) | JSON_REAL_PRECISION(10));
    json_decref(o);
    if (!s)
        return die("output", "out of memory", "json");
    puts(s);
    free(s);
    return fflush(stdout) ? 1 : 0;
}

static json_t *header(const fesla_twin_params *p, const fesla_twin_config *c)
{
    double dt = c->dt > 0 ? c->dt : fesla_twin_default_dt(p, c->stochastic);
    fesla_twin_linear L;
    fesla_twin_linearise(p, &L, NULL);
    return json_pack("{s:o,s:i,s:i,s:f,s:b,s:o}", "params", params_json(p), "n", c->n_polar,
                     "azimuth", c->n_azimuth, "dt", dt, "stochastic", c->stochastic, "analytic",
                     linear_json(&L));
}

static int simulate(const fesla_twin_params *p, const fesla_twin_config *c, double T, double y0,
                    double every, int csv)
{
    fesla_twin_error e;
    fesla_twin *t = fesla_twin_new(p, c, y0, &e);
    if (!t)
        return die_err(&e);
    fesla_twin_state s;
    json_t *rows = csv ? NULL : json_array();
    if (csv)
        puts("t_s,y_um,v_um_s,bound");
    long steps = (long)floor(T / every + 1e-9);
    for (long k = 0; k <= steps; k++) {
        fesla_twin_advance(t, k * every);
        fesla_twin_state_get(t, &s);
        if (csv)
            printf("%.6g,%.9g,%.9g,%.6g\n", s.t_s, s.y_um, s.v_um_s, s.bound);
        else
            json_array_append_new(rows, json_pack("[f,f,f,f]", s.t_s, s.y_um, s.v_um_s, s.bound));
    }
    fesla_twin_free(t);
    if (csv)
        return fflush(stdout) ? 1 : 0;
    json_t *o = header(p, c);
    json_object_set_new(o, "columns", json_pack("[s,s,s,s]", "t_s", "y_um", "v_um_s", "bound"));
    json_object_set_new(o, "rows", rows);
    return print_json(o);
}

enum mode { LINEAR, ONSET, RELAX, SPRING, SIMULATE };

int main(int argc, char **argv)
{
    fesla_twin_params p;
    fesla_twin_params_default(&p);
    fesla_twin_config c;
    fesla_twin_config_default(&c);
    enum mode mode = LINEAR;
    double y0 = NAN, T = 0, every = 0, force = 1;
    int csv = 1, nmodes = 0;
    long l;
    static const struct option opts[] = {
        {"param", required_argument, NULL, 'p'}, {"onset", no_argument, NULL, 'o'},
        {"relax", no_argument, NULL, 'r'},       {"spring", no_argument, NULL, 'k'},
        {"simulate", required_argument, NULL, 's'}, {"y0", required_argument, NULL, 'y'},
        {"format", required_argument, NULL, 'f'}, {"every", required_argument, NULL, 'e'},
        {"force", required_argument, NULL, 'F'}, {"dt", required_argument, NULL, 'd'},
        {"n", required_argument, NULL, 'n'},     {"azimuth", required_argument, NULL, 'a'},
        {"stochastic", no_argument, NULL, 'S'},  {"seed", required_argument, NULL, 'x'},
        {"help", no_argument, NULL, 'h'},        {NULL, 0, NULL, 0}};
    opterr = 0;
    int ch;
    while ((ch = getopt_long(argc, argv, ":", opts, NULL)) != -1) {
        switch (ch) {
        case 'p':
            if (parse_param(&p, optarg))
                return 2;
            break;
        case 'o': mode = ONSET, nmodes++; break;
        case 'r': mode = RELAX, nmodes++; break;
        case 'k': mode = SPRING, nmodes++; break;
        case 's':
            mode = SIMULATE, nmodes++;
            if (parse_num("--simulate", optarg, &T))
                return 2;
            if (!(T > 0 && T <= 1e6))
                return die("--simulate", "must be a duration in (0, 1e6] s", optarg);
            break;
        case 'y':
            if (parse_num("--y0", optarg, &y0))
                return 2;
            break;
        case 'f':
            if (strcmp(optarg, "csv") && strcmp(optarg, "json"))
                return die("--format", "must be csv or json", optarg);
            csv = !strcmp(optarg, "csv");
            break;
        case 'e':
            if (parse_num("--every", optarg, &every))
                return 2;
            if (!(every > 0))
                return die("--every", "must be > 0 s", optarg);
            break;
        case 'F':
            if (parse_num("--force", optarg, &force))
                return 2;
            break;
        case 'd':
            if (parse_num("--dt", optarg, &c.dt))
                return 2;
            if (!(c.dt > 0))
                return die("--dt", "must be > 0 s", optarg);
            break;
        case 'n':
            if (parse_int("--n", optarg, 2, 4096, &l))
                return 2;
            c.n_polar = (int)l;
            break;
        case 'a':
            if (parse_int("--azimuth", optarg, 1, 512, &l))
                return 2;
            c.n_azimuth = (int)l;
            break;
        case 'S': c.stochastic = 1; break;
        case 'x':
            if (parse_int("--seed", optarg, 0, 0x7fffffffffffffffL, &l))
                return 2;
            c.seed = (uint64_t)l;
            break;
        case 'h': usage(stdout); return 0;
        default: {
            const char *bad = argv[optind - 1];
            return die(bad, ch == ':' ? "needs a value" : "unknown option", bad);
        }
        }
    }
    if (optind < argc)
        return die(argv[optind], "unexpected argument", argv[optind]);
    if (nmodes > 1)
        return die("mode", "give one of --onset, --relax, --spring, --simulate", "several");
    fesla_twin_error e;
    if (fesla_twin_params_check(&p, &e))
        return die_err(&e);
    if (c.dt > 0 && c.dt > fesla_twin_max_dt(&p, c.stochastic)) {
        char prob[128], got[32];
        snprintf(prob, sizeof prob, "must be <= %.3g s for these parameters (stability)",
                 fesla_twin_max_dt(&p, c.stochastic));
        snprintf(got, sizeof got, "%g", c.dt);
        return die("--dt", prob, got);
    }
    if ((mode == RELAX || mode == SIMULATE) && isnan(y0))
        return die("--y0", "is required with --relax and --simulate", "nothing");
    if (!isnan(y0) && !(fabs(y0) < p.W - fmax(p.r, 1e-3 * p.W))) {
        char got[32];
        snprintf(got, sizeof got, "%g", y0);
        return die("--y0", "must be inside the cell, |y0| < W - max(r, W/1000)", got);
    }
    json_t *o;
    switch (mode) {
    case LINEAR: return print_json(header(&p, &c));
    case ONSET: {
        fesla_twin_onset on;
        if (fesla_twin_find_onset(&p, &c, &on, &e))
            return die_err(&e);
        o = header(&p, &c);
        json_object_set_new(o, "M_c", num(on.M_c));
        json_object_set_new(o, "period_s", num(on.period_s));
        json_object_set_new(o, "iterations", json_integer(on.iterations));
        json_object_set_new(o, "growth_at_M", num(on.growth_at_M));
        return print_json(o);
    }
    case RELAX: {
        fesla_twin_relax r;
        if (fesla_twin_measure_relax(&p, &c, y0, &r, &e))
            return die_err(&e);
        o = header(&p, &c);
        json_object_set_new(o, "y0_um", json_real(y0));
        json_object_set_new(o, "tau_s", num(r.tau_s));
        json_object_set_new(o, "period_s", r.period_s > 0 ? json_real(r.period_s) : json_null());
        json_object_set_new(o, "fit_s", json_pack("[f,f]", r.t_fit_s[0], r.t_fit_s[1]));
        return print_json(o);
    }
    case SPRING: {
        double ks;
        if (fesla_twin_measure_spring(&p, &c, force, &ks, &e))
            return die_err(&e);
        o = header(&p, &c);
        json_object_set_new(o, "force_pN", json_real(force));
        json_object_set_new(o, "k_s", num(ks));
        return print_json(o);
    }
    case SIMULATE:
        if (every == 0)
            every = c.dt > 0 ? c.dt : fesla_twin_default_dt(&p, c.stochastic);
        if (T / every > 1e7)
            return die("--every", "would print more than 1e7 rows", "too small");
        return simulate(&p, &c, T, y0, every, csv);
    }
    return 0;
}
