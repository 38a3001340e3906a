/* params.c — the model's parameters: Table S1, names, and the checks every entry point makes.
 *
 * Ranges are what the model means, not what is typical: rates and lengths must be positive and
 * finite, the capture radius must be smaller than the cell, M may be 0 (no pulling at all). Upper
 * bounds keep every derived rate finite in double precision, so no input can make a simulation
 * overflow; they are far outside anything biological.
 */
#include "internal.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>

int twin_fail(fesla_twin_error *e, const char *field, const char *problem, const char *fmt, ...)
{
    if (e) {
        snprintf(e->field, sizeof e->field, "%s", field);
        snprintf(e->problem, sizeof e->problem, "%s", problem);
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(e->value, sizeof e->value, fmt, ap);
        va_end(ap);
    }
    return -1;
}

static const char *const names[] = {"W", "Vg", "lambda", "gamma", "kappa", "r", "f0", "eta", "M",
                                    NULL};

const char *const *fesla_twin_param_names(void) { return names; }

static double *slot(fesla_twin_params *p, const char *name)
{
    double *v[] = {&p->W, &p->Vg, &p->lambda, &p->gamma, &p->kappa, &p->r, &p->f0, &p->eta, &p->M};
    for (int i = 0; names[i]; i++)
        if (!strcmp(names[i], name))
            return v[i];
    return NULL;
}

void fesla_twin_params_default(fesla_twin_params *p)
{
    *p = (fesla_twin_params){.W = 15, .Vg = 0.5, .lambda = 0.025, .gamma = 475, .kappa = 0.08,
                             .r = 0.65, .f0 = 10, .eta = 150, .M = FESLA_TWIN_M_ANAPHASE};
}

double fesla_twin_param_get(const fesla_twin_params *p, const char *name)
{
    double *v = slot((fesla_twin_params *)p, name);
    return v ? *v : NAN;
}

struct range {
    double lo;
    bool closed; /* lo itself allowed */
    double hi;
};
/* in names[] order */
static const struct range ranges[] = {{0.1, true, 1e4}, {0, false, 1e3}, {0, true, 1e3},
                                      {0, false, 1e9}, {0, false, 1e3}, {0, false, 1e4},
                                      {0, false, 1e6}, {0, false, 1e9}, {0, true, 1e7}};

static int check_one(int i, double v, fesla_twin_error *err)
{
    const struct range *g = &ranges[i];
    char problem[96];
    if (!isfinite(v))
        return twin_fail(err, names[i], "must be a finite number", "%g", v);
    if (g->closed ? v < g->lo : v <= g->lo) {
        snprintf(problem, sizeof problem, "must be %s %g", g->closed ? ">=" : ">", g->lo);
        return twin_fail(err, names[i], problem, "%g", v);
    }
    if (v > g->hi) {
        snprintf(problem, sizeof problem, "must be <= %g", g->hi);
        return twin_fail(err, names[i], problem, "%g", v);
    }
    return 0;
}

int fesla_twin_params_check(const fesla_twin_params *p, fesla_twin_error *err)
{
    for (int i = 0; names[i]; i++)
        if (check_one(i, fesla_twin_param_get(p, names[i]), err))
            return -1;
    if (p->r >= p->W)
        return twin_fail(err, "r", "must be smaller than the cell radius W", "%g", p->r);
    /* MTs that can never reach the cortex leave nothing to simulate, and underflow */
    if (p->W * p->lambda / p->Vg > 700)
        return twin_fail(err, "lambda",
                         "makes MTs too short to ever reach the cortex (W lambda / Vg > 700)", "%g",
                         p->lambda);
    return 0;
}

/* Checks the value's own range; relations between parameters (r < W) are checked by
 * fesla_twin_params_check once all are set. */
int fesla_twin_param_set(fesla_twin_params *p, const char *name, double value, fesla_twin_error *err)
{
    double *v = slot(p, name);
    if (!v)
        return twin_fail(err, name, "is not a parameter (W, Vg, lambda, gamma, kappa, r, f0, eta, M)",
                         "%s", name);
    for (int i = 0; names[i]; i++)
        if (!strcmp(names[i], name) && check_one(i, value, err))
            return -1;
    *v = value;
    return 0;
}
