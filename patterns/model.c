/* model.c — the stage model as data, its discretisation, and the robust feed-forward.
 *
 * Each axis is a closed-loop second-order system driven by a held (ZOH) setpoint with a pure
 * delay. The planner never trusts it exactly: it plans for a *family* (nominal plus each edge
 * of the uncertainty box) and chooses a feed-forward u = x + tau v + kappa a whose tau and
 * kappa sit in the middle of the family. For a family member with (tau_m, kappa_m) the
 * tracking error is, to second order in the motion's frequency,
 *     e_m ~ (tau - tau_m) v + (kappa - kappa_m - tau_m (tau - tau_m)) a,
 * so centring tau and the bracket halves the worst-case error compared with inverting the
 * nominal model. The spreads of those coefficients are what the raster uses to choose how fast
 * it may cross an edge or turn on a curved surface.
 */
#include "internal.h"

#include <jansson.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

void fesla_model_p545(fesla_model *m)
{
    memset(m, 0, sizeof *m);
    snprintf(m->name, sizeof m->name, "p545");
    for (int i = 0; i < 3; i++)
        m->axis[i] = (fesla_axis_model){i < 2 ? 100.0 : 150.0, 0.3, 0.0, 200.0};
    m->delay_samples = 1;
    m->v_max_um_s = 5000;
    m->a_max_um_s2 = 2e6;
    m->j_max_um_s3 = 2e9;
    m->f_rel_lo = -0.10;
    m->f_rel_hi = 0.10;
    m->zeta_rel_lo = -0.30;
    m->zeta_rel_hi = 0.0;
    m->noise_um = 0.001;
}

fesla_model fesla_model_perturbed(const fesla_model *m, double f_scale, double zeta_scale)
{
    fesla_model r = *m;
    for (int i = 0; i < 3; i++) {
        r.axis[i].f_hz *= f_scale;
        r.axis[i].zeta *= zeta_scale;
    }
    return r;
}

static int num(fesla_error *err, json_t *o, const char *key, const char *path, double *out,
               double lo, double hi)
{
    json_t *v = json_object_get(o, key);
    if (!v)
        return 0;
    char field[96], val[64];
    snprintf(field, sizeof field, "%s%s%s", path, path[0] ? "." : "", key);
    if (!json_is_number(v) || !isfinite(json_number_value(v))) {
        char *s = json_dumps(v, JSON_ENCODE_ANY | JSON_COMPACT);
        fesla__error(err, field, s ? s : "?", "must be a finite number");
        free(s);
        return -1;
    }
    double x = json_number_value(v);
    if (x < lo || x > hi) {
        snprintf(val, sizeof val, "%.9g", x);
        fesla__error(err, field, val, "must be in [%g, %g]", lo, hi);
        return -1;
    }
    *out = x;
    return 0;
}

static int pair(fesla_error *err, json_t *o, const char *key, const char *path, double *lo,
                double *hi, double min, double max)
{
    json_t *v = json_object_get(o, key);
    if (!v)
        return 0;
    char field[96];
    snprintf(field, sizeof field, "%s.%s", path, key);
    if (!json_is_array(v) || json_array_size(v) != 2 ||
        !json_is_number(json_array_get(v, 0)) || !json_is_number(json_array_get(v, 1))) {
        char *s = json_dumps(v, JSON_ENCODE_ANY | JSON_COMPACT);
        fesla__error(err, field, s ? s : "?", "must be [low, high]");
        free(s);
        return -1;
    }
    double a = json_number_value(json_array_get(v, 0)), b = json_number_value(json_array_get(v, 1));
    if (!(a <= 0 && b >= 0 && a >= min && b <= max)) {
        char val[64];
        snprintf(val, sizeof val, "[%g, %g]", a, b);
        fesla__error(err, field, val, "must satisfy %g <= low <= 0 <= high <= %g", min, max);
        return -1;
    }
    *lo = a, *hi = b;
    return 0;
}

int fesla_model_parse(fesla_model *m, const char *text, size_t len, fesla_error *err)
{
    fesla_model_p545(m);
    json_error_t je;
    json_t *root = json_loadb(text, len, 0, &je);
    if (!root || !json_is_object(root)) {
        char where[64];
        snprintf(where, sizeof where, "line %d column %d", je.line, je.column);
        fesla__error(err, "(model)", where, "not a JSON object (%s)", root ? "an array or value" : je.text);
        json_decref(root);
        return -1;
    }
    int rc = 0;
    const char *key;
    json_t *val;
    json_object_foreach(root, key, val)
    {
        static const char *known[] = {"name",   "axes",       "delay_samples", "limits",
                                      "uncertainty", "noise_um", "description",  NULL};
        bool ok = false;
        for (const char **k = known; *k; k++)
            ok |= !strcmp(*k, key);
        if (!ok) {
            fesla__error(err, key, "", "unknown field in stage model");
            rc = -1;
            goto out;
        }
    }
    json_t *name = json_object_get(root, "name");
    if (name && json_is_string(name))
        snprintf(m->name, sizeof m->name, "%s", json_string_value(name));
    json_t *axes = json_object_get(root, "axes");
    if (axes) {
        static const char *an[3] = {"x", "y", "z"};
        for (int i = 0; i < 3 && !rc; i++) {
            json_t *a = json_object_get(axes, an[i]);
            if (!a)
                continue;
            char path[32];
            snprintf(path, sizeof path, "axes.%s", an[i]);
            rc = num(err, a, "f_hz", path, &m->axis[i].f_hz, 1, 1e5) ||
                 num(err, a, "zeta", path, &m->axis[i].zeta, 0.01, 10) ||
                 pair(err, a, "range_um", path, &m->axis[i].min_um, &m->axis[i].max_um, -1e4,
                      1e4);
        }
        if (rc)
            goto out;
    }
    double d = m->delay_samples;
    if (num(err, root, "delay_samples", "", &d, 0, 1000)) {
        rc = -1;
        goto out;
    }
    m->delay_samples = (int)d;
    if (d != m->delay_samples) {
        char v[32];
        snprintf(v, sizeof v, "%g", d);
        fesla__error(err, "delay_samples", v, "must be a whole number of samples");
        rc = -1;
        goto out;
    }
    json_t *lim = json_object_get(root, "limits");
    if (lim && (num(err, lim, "v_um_s", "limits", &m->v_max_um_s, 1, 1e7) ||
                num(err, lim, "a_um_s2", "limits", &m->a_max_um_s2, 1, 1e10) ||
                num(err, lim, "j_um_s3", "limits", &m->j_max_um_s3, 1, 1e14))) {
        rc = -1;
        goto out;
    }
    json_t *unc = json_object_get(root, "uncertainty");
    if (unc && (pair(err, unc, "f_rel", "uncertainty", &m->f_rel_lo, &m->f_rel_hi, -0.5, 0.5) ||
                pair(err, unc, "zeta_rel", "uncertainty", &m->zeta_rel_lo, &m->zeta_rel_hi, -0.9,
                     2.0))) {
        rc = -1;
        goto out;
    }
    if (num(err, root, "noise_um", "", &m->noise_um, 0, 1))
        rc = -1;
out:
    json_decref(root);
    return rc ? -1 : 0;
}

/* exp(M) for a 2x2 matrix by scaling and squaring: valid for any damping. */
static void expm2(const double M[2][2], double E[2][2])
{
    double n = fabs(M[0][0]) + fabs(M[0][1]) + fabs(M[1][0]) + fabs(M[1][1]);
    int s = 0;
    while (n > 0.25) {
        n /= 2;
        s++;
    }
    double k = ldexp(1.0, -s);
    double A[2][2] = {{M[0][0] * k, M[0][1] * k}, {M[1][0] * k, M[1][1] * k}};
    double R[2][2] = {{1, 0}, {0, 1}}, T[2][2] = {{1, 0}, {0, 1}};
    for (int i = 1; i <= 14; i++) {
        double N[2][2];
        for (int r = 0; r < 2; r++)
            for (int c = 0; c < 2; c++)
                N[r][c] = (T[r][0] * A[0][c] + T[r][1] * A[1][c]) / i;
        memcpy(T, N, sizeof T);
        for (int r = 0; r < 2; r++)
            for (int c = 0; c < 2; c++)
                R[r][c] += T[r][c];
    }
    for (; s > 0; s--) {
        double N[2][2];
        for (int r = 0; r < 2; r++)
            for (int c = 0; c < 2; c++)
                N[r][c] = R[r][0] * R[0][c] + R[r][1] * R[1][c];
        memcpy(R, N, sizeof R);
    }
    memcpy(E, R, sizeof R);
}

void axis_discretise(struct axis_dt *a, double f_hz, double zeta, double dt)
{
    double w = 2 * M_PI * f_hz;
    a->w = w;
    a->zeta = zeta;
    double M[2][2] = {{0, dt}, {-w * w * dt, -2 * zeta * w * dt}};
    expm2(M, a->Ad);
    /* A held input u drives the state to (u, 0), so Bd = (I - Ad) [1 0]^T. */
    a->Bd[0] = 1 - a->Ad[0][0];
    a->Bd[1] = -a->Ad[1][0];
}

void model_family(const fesla_model *m, struct family *fam)
{
    fam->n = 0;
    double fs[] = {1, 1 + m->f_rel_lo, 1 + m->f_rel_hi, 1, 1};
    double zs[] = {1, 1, 1, 1 + m->zeta_rel_lo, 1 + m->zeta_rel_hi};
    for (int i = 0; i < 5; i++) {
        if (i > 0 && fs[i] == 1 && zs[i] == 1)
            continue;
        fam->f_scale[fam->n] = fs[i];
        fam->zeta_scale[fam->n] = zs[i];
        fam->n++;
    }
}

void model_feedforward(const fesla_model *m, const struct family *fam, struct feedforward *ff)
{
    for (int k = 0; k < 3; k++) {
        double tau[MAX_FAMILY], kap[MAX_FAMILY];
        double tlo = INFINITY, thi = -INFINITY;
        for (int i = 0; i < fam->n; i++) {
            double w = 2 * M_PI * m->axis[k].f_hz * fam->f_scale[i];
            tau[i] = 2 * m->axis[k].zeta * fam->zeta_scale[i] / w;
            kap[i] = 1 / (w * w);
            tlo = fmin(tlo, tau[i]);
            thi = fmax(thi, tau[i]);
        }
        double tc = (tlo + thi) / 2;
        double klo = INFINITY, khi = -INFINITY;
        for (int i = 0; i < fam->n; i++) {
            double f = kap[i] + tau[i] * tc - tau[i] * tau[i];
            klo = fmin(klo, f);
            khi = fmax(khi, f);
        }
        ff->tau[k] = tc;
        ff->kappa[k] = (klo + khi) / 2;
        ff->tau_spread[k] = thi - tlo;
        ff->kappa_spread[k] = khi - klo;
    }
}

void fesla_dynamics_init(fesla_dynamics *d, const fesla_model *m, double dt)
{
    d->dt = dt;
    for (int k = 0; k < 3; k++) {
        struct axis_dt a;
        axis_discretise(&a, m->axis[k].f_hz, m->axis[k].zeta, dt);
        memcpy(d->Ad[k], a.Ad, sizeof a.Ad);
        memcpy(d->Bd[k], a.Bd, sizeof a.Bd);
    }
}

void fesla_dynamics_step(const fesla_dynamics *d, double x[3][2], const double u[3])
{
    for (int k = 0; k < 3; k++) {
        double x0 = x[k][0], x1 = x[k][1];
        x[k][0] = d->Ad[k][0][0] * x0 + d->Ad[k][0][1] * x1 + d->Bd[k][0] * u[k];
        x[k][1] = d->Ad[k][1][0] * x0 + d->Ad[k][1][1] * x1 + d->Bd[k][1] * u[k];
    }
}
