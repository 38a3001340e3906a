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

/* The legacy fields mirror axis 0 so that older readers see what they used to. */
static void mirror_legacy(fesla_model *m)
{
    const fesla_axis_model *a = &m->axis[0];
    const fesla_axis_box *b = &m->box[0];
    m->delay_samples = (int)lround(a->delay_s * 20000);
    m->f_rel_lo = b->f_hz[0] / a->f_hz - 1;
    m->f_rel_hi = b->f_hz[1] / a->f_hz - 1;
    m->zeta_rel_lo = b->zeta[0] / a->zeta - 1;
    m->zeta_rel_hi = b->zeta[1] / a->zeta - 1;
}

void fesla_model_set_box(fesla_model *m, const double f_rel[2], const double zeta_rel[2],
                         const double gain_rel[2], const double delay_s[2])
{
    for (int k = 0; k < 3; k++) {
        const fesla_axis_model *a = &m->axis[k];
        fesla_axis_box *b = &m->box[k];
        for (int i = 0; i < 2; i++) {
            b->f_hz[i] = a->f_hz * (1 + f_rel[i]);
            b->zeta[i] = a->zeta * (1 + zeta_rel[i]);
            b->gain[i] = a->gain * (1 + gain_rel[i]);
            b->delay_s[i] = fmax(a->delay_s + delay_s[i], 0);
        }
    }
    mirror_legacy(m);
}

void fesla_model_p545(fesla_model *m)
{
    memset(m, 0, sizeof *m);
    snprintf(m->name, sizeof m->name, "p545");
    for (int i = 0; i < 3; i++)
        m->axis[i] = (fesla_axis_model){i < 2 ? 100.0 : 150.0, 0.3, 0.0, 200.0, 1.0, 50e-6};
    m->v_max_um_s = 5000;
    m->a_max_um_s2 = 2e6;
    m->j_max_um_s3 = 2e9;
    m->noise_um = 0.001;
    /* the prior box: any P-545 within 10 % in frequency and up to 30 % less damped */
    fesla_model_set_box(m, (double[2]){-0.10, 0.10}, (double[2]){-0.30, 0}, (double[2]){0, 0},
                        (double[2]){0, 0});
}

fesla_model fesla_model_perturbed(const fesla_model *m, double f_scale, double zeta_scale)
{
    fesla_model r = *m;
    for (int i = 0; i < 3; i++) {
        r.axis[i].f_hz *= f_scale;
        r.axis[i].zeta *= zeta_scale;
        for (int j = 0; j < 2; j++) {
            r.box[i].f_hz[j] *= f_scale;
            r.box[i].zeta[j] *= zeta_scale;
        }
    }
    mirror_legacy(&r);
    return r;
}

fesla_model fesla_model_box_point(const fesla_model *m, const double where[3][4])
{
    fesla_model r = *m;
    for (int k = 0; k < 3; k++) {
        const fesla_axis_box *b = &m->box[k];
        fesla_axis_model *a = &r.axis[k];
        double w[4];
        for (int p = 0; p < 4; p++)
            w[p] = clampd(where[k][p], 0, 1);
        a->f_hz = b->f_hz[0] + w[0] * (b->f_hz[1] - b->f_hz[0]);
        a->zeta = b->zeta[0] + w[1] * (b->zeta[1] - b->zeta[0]);
        a->gain = b->gain[0] + w[2] * (b->gain[1] - b->gain[0]);
        a->delay_s = b->delay_s[0] + w[3] * (b->delay_s[1] - b->delay_s[0]);
    }
    mirror_legacy(&r);
    return r;
}

/* ---- parsing ---------------------------------------------------------------------------- */

struct mctx {
    fesla_error *err;
};

static int mfail(struct mctx *c, const char *path, const char *key, json_t *v, const char *fmt,
                 ...) __attribute__((format(printf, 5, 6)));
static int mfail(struct mctx *c, const char *path, const char *key, json_t *v, const char *fmt, ...)
{
    char field[96], msg[192];
    snprintf(field, sizeof field, "%s%s%s", path, path[0] && key[0] ? "." : "", key);
    char *s = v ? json_dumps(v, JSON_ENCODE_ANY | JSON_COMPACT | JSON_REAL_PRECISION(10)) : NULL;
    char val[96];
    snprintf(val, sizeof val, "%s", s ? s : "null");
    free(s);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    fesla__error(c->err, field, val, "%s", msg);
    return -1;
}

static int known_keys(struct mctx *c, json_t *o, const char *path, const char *const *keys)
{
    if (!json_is_object(o))
        return mfail(c, path, "", o, "must be an object");
    const char *key;
    json_t *val;
    json_object_foreach(o, key, val)
    {
        bool ok = false;
        for (const char *const *k = keys; *k; k++)
            ok |= !strcmp(*k, key);
        if (!ok)
            return mfail(c, path, key, val, "unknown field in stage model");
    }
    return 0;
}

static int num(struct mctx *c, json_t *o, const char *key, const char *path, double *out,
               double lo, double hi)
{
    json_t *v = json_object_get(o, key);
    if (!v)
        return 0;
    if (!json_is_number(v) || !isfinite(json_number_value(v)))
        return mfail(c, path, key, v, "must be a finite number");
    double x = json_number_value(v);
    if (x < lo || x > hi)
        return mfail(c, path, key, v, "must be in [%g, %g]", lo, hi);
    *out = x;
    return 0;
}

/* [lo, hi] with lo <= hi, both within [min, max]; `about0` also wants lo <= 0 <= hi. */
static int pair(struct mctx *c, json_t *o, const char *key, const char *path, double out[2],
                double min, double max, bool about0)
{
    json_t *v = json_object_get(o, key);
    if (!v)
        return 0;
    if (!json_is_array(v) || json_array_size(v) != 2 || !json_is_number(json_array_get(v, 0)) ||
        !json_is_number(json_array_get(v, 1)))
        return mfail(c, path, key, v, "must be [low, high]");
    double a = json_number_value(json_array_get(v, 0)), b = json_number_value(json_array_get(v, 1));
    if (!(isfinite(a) && isfinite(b) && a <= b && a >= min && b <= max))
        return mfail(c, path, key, v, "must satisfy %g <= low <= high <= %g", min, max);
    if (about0 && !(a <= 0 && b >= 0))
        return mfail(c, path, key, v, "must satisfy low <= 0 <= high");
    out[0] = a, out[1] = b;
    return 0;
}

static int string(struct mctx *c, json_t *o, const char *key, const char *path, char *out,
                  size_t n)
{
    json_t *v = json_object_get(o, key);
    if (!v)
        return 0;
    if (!json_is_string(v))
        return mfail(c, path, key, v, "must be a string");
    if (strlen(json_string_value(v)) >= n)
        return mfail(c, path, key, v, "is longer than %zu characters", n - 1);
    snprintf(out, n, "%s", json_string_value(v));
    return 0;
}

static const char *AXIS[3] = {"x", "y", "z"};

/* A box object {f_hz, zeta, gain, delay_us}, each [lo, hi] in absolute units. */
static int parse_box(struct mctx *c, json_t *o, const char *path, fesla_axis_box *b)
{
    static const char *const keys[] = {"f_hz", "zeta", "gain", "delay_us", NULL};
    double d[2] = {b->delay_s[0] * 1e6, b->delay_s[1] * 1e6};
    if (known_keys(c, o, path, keys) || pair(c, o, "f_hz", path, b->f_hz, 1, 1e5, false) ||
        pair(c, o, "zeta", path, b->zeta, 0.005, 10, false) ||
        pair(c, o, "gain", path, b->gain, 0.25, 4, false) ||
        pair(c, o, "delay_us", path, d, 0, 10000, false))
        return -1;
    b->delay_s[0] = d[0] * 1e-6, b->delay_s[1] = d[1] * 1e-6;
    return 0;
}

static int parse_axis(struct mctx *c, json_t *a, int k, fesla_model *m)
{
    char path[32];
    snprintf(path, sizeof path, "axes.%s", AXIS[k]);
    static const char *const keys[] = {"f_hz", "zeta", "gain", "delay_us", "range_um", "box",
                                       NULL};
    fesla_axis_model *ax = &m->axis[k];
    double range[2] = {ax->min_um, ax->max_um}, d = ax->delay_s * 1e6;
    if (known_keys(c, a, path, keys) || num(c, a, "f_hz", path, &ax->f_hz, 1, 1e5) ||
        num(c, a, "zeta", path, &ax->zeta, 0.01, 10) ||
        num(c, a, "gain", path, &ax->gain, 0.5, 2) ||
        num(c, a, "delay_us", path, &d, 0, 10000) ||
        pair(c, a, "range_um", path, range, -1e4, 1e4, false))
        return -1;
    if (!(range[1] > range[0]))
        return mfail(c, path, "range_um", json_object_get(a, "range_um"), "must have low < high");
    ax->min_um = range[0], ax->max_um = range[1];
    ax->delay_s = d * 1e-6;
    return 0;
}

static int parse_identified(struct mctx *c, json_t *o, fesla_identified *id)
{
    static const char *const keys[] = {"date", "stage", "method", "ci", "validation_rms_um",
                                       "duration_s", "notes", NULL};
    if (known_keys(c, o, "identified", keys) ||
        string(c, o, "date", "identified", id->date, sizeof id->date) ||
        string(c, o, "stage", "identified", id->stage, sizeof id->stage) ||
        string(c, o, "method", "identified", id->method, sizeof id->method) ||
        string(c, o, "notes", "identified", id->notes, sizeof id->notes) ||
        num(c, o, "duration_s", "identified", &id->duration_s, 0, 1e6))
        return -1;
    json_t *ci = json_object_get(o, "ci");
    if (ci) {
        static const char *const axes[] = {"x", "y", "z", NULL};
        if (known_keys(c, ci, "identified.ci", axes))
            return -1;
        for (int k = 0; k < 3; k++) {
            json_t *b = json_object_get(ci, AXIS[k]);
            char path[32];
            snprintf(path, sizeof path, "identified.ci.%s", AXIS[k]);
            if (b && parse_box(c, b, path, &id->ci[k]))
                return -1;
        }
    }
    json_t *rms = json_object_get(o, "validation_rms_um");
    if (rms) {
        if (!json_is_array(rms) || json_array_size(rms) != 3)
            return mfail(c, "identified", "validation_rms_um", rms, "must be [x, y, z] in um");
        for (int k = 0; k < 3; k++) {
            json_t *e = json_array_get(rms, k);
            if (!json_is_number(e) || !(json_number_value(e) >= 0) ||
                !isfinite(json_number_value(e)))
                return mfail(c, "identified", "validation_rms_um", rms,
                             "must be [x, y, z] of finite numbers >= 0");
            id->validation_rms_um[k] = json_number_value(e);
        }
    }
    id->present = 1;
    return 0;
}

/* The relative box of "uncertainty", for every axis about its nominal values. */
static int parse_uncertainty(struct mctx *c, json_t *unc, fesla_model *m)
{
    static const char *const keys[] = {"f_rel", "zeta_rel", "gain_rel", "delay_us", NULL};
    /* what is not given is the prior box of p545 */
    double f[2] = {-0.10, 0.10}, z[2] = {-0.30, 0}, g[2] = {0, 0}, d[2] = {0, 0};
    if (unc && (known_keys(c, unc, "uncertainty", keys) ||
                pair(c, unc, "f_rel", "uncertainty", f, -0.5, 0.5, true) ||
                pair(c, unc, "zeta_rel", "uncertainty", z, -0.9, 2.0, true) ||
                pair(c, unc, "gain_rel", "uncertainty", g, -0.5, 0.5, true) ||
                pair(c, unc, "delay_us", "uncertainty", d, -10000, 10000, true)))
        return -1;
    for (int i = 0; i < 2; i++)
        d[i] *= 1e-6;
    fesla_model_set_box(m, f, z, g, d);
    return 0;
}

/* Every box holds its nominal value; `prefix` is how the message names an axis' box. */
static int box_contains(struct mctx *c, const fesla_model *m, const char *prefix)
{
    for (int k = 0; k < 3; k++) {
        const fesla_axis_model *a = &m->axis[k];
        const fesla_axis_box *b = &m->box[k];
        const double nom[4] = {a->f_hz, a->zeta, a->gain, a->delay_s};
        const double *r[4] = {b->f_hz, b->zeta, b->gain, b->delay_s};
        static const char *const names[4] = {"f_hz", "zeta", "gain", "delay_us"};
        for (int p = 0; p < 4; p++) {
            double s = p == 3 ? 1e6 : 1;
            /* a relative rounding slack: boxes written in other units must still parse */
            double slack = 1e-12 * fmax(fabs(nom[p]), 1e-6);
            if (!(r[p][0] <= r[p][1]) || nom[p] < r[p][0] - slack || nom[p] > r[p][1] + slack ||
                !isfinite(r[p][0]) || !isfinite(r[p][1])) {
                char field[64], val[96];
                char pre[32];
                snprintf(pre, sizeof pre, prefix, AXIS[k]);
                snprintf(field, sizeof field, "%s.%s", pre, names[p]);
                snprintf(val, sizeof val, "[%.9g, %.9g] about %.9g", r[p][0] * s, r[p][1] * s,
                         nom[p] * s);
                fesla__error(c->err, field, val, "must be a range [low, high] that contains the "
                                                 "axis' nominal value");
                return -1;
            }
        }
        if (!(b->f_hz[0] >= 1 && b->zeta[0] >= 0.005 && b->gain[0] > 0 && b->delay_s[0] >= 0)) {
            char field[64];
            snprintf(field, sizeof field, prefix, AXIS[k]);
            fesla__error(c->err, field, "", "must keep f >= 1 Hz, zeta >= 0.005, gain > 0 and "
                                            "delay >= 0 everywhere");
            return -1;
        }
    }
    return 0;
}

int fesla_model_check(const fesla_model *m, fesla_error *err)
{
    struct mctx c = {err};
    char v[96];
    for (int k = 0; k < 3; k++) {
        const fesla_axis_model *a = &m->axis[k];
        if (!(a->f_hz >= 1 && a->f_hz <= 1e5 && a->zeta >= 0.005 && a->zeta <= 10 &&
              a->gain > 0.25 && a->gain < 4 && a->delay_s >= 0 && a->delay_s <= 0.01 &&
              a->max_um > a->min_um)) {
            char field[32];
            snprintf(field, sizeof field, "axes.%s", AXIS[k]);
            snprintf(v, sizeof v, "f %.4g Hz, zeta %.4g, gain %.4g, delay %.4g us", a->f_hz,
                     a->zeta, a->gain, a->delay_s * 1e6);
            fesla__error(err, field, v, "must have f in [1, 1e5] Hz, zeta in [0.005, 10], gain "
                                        "in (0.25, 4), delay in [0, 10] ms and min < max");
            return -1;
        }
    }
    if (!(m->v_max_um_s > 0 && m->a_max_um_s2 > 0 && m->j_max_um_s3 > 0 &&
          isfinite(m->v_max_um_s + m->a_max_um_s2 + m->j_max_um_s3))) {
        snprintf(v, sizeof v, "%g, %g, %g", m->v_max_um_s, m->a_max_um_s2, m->j_max_um_s3);
        fesla__error(err, "limits", v, "must be positive and finite");
        return -1;
    }
    return box_contains(&c, m, "box.%s");
}

int fesla_model_parse(fesla_model *m, const char *text, size_t len, fesla_error *err)
{
    fesla_model_p545(m);
    struct mctx c = {err};
    json_error_t je;
    json_t *root = json_loadb(text, len, JSON_REJECT_DUPLICATES, &je);
    if (!root || !json_is_object(root)) {
        char where[64];
        snprintf(where, sizeof where, "line %d column %d", je.line, je.column);
        fesla__error(err, "(model)", where, "not a JSON object (%s)", root ? "an array or value" : je.text);
        json_decref(root);
        return -1;
    }
    static const char *const keys[] = {"name",     "description", "axes",        "delay_samples",
                                       "delay_us", "limits",      "uncertainty", "noise_um",
                                       "identified", NULL};
    int rc = known_keys(&c, root, "", keys) || string(&c, root, "name", "", m->name, sizeof m->name);
    json_t *desc = json_object_get(root, "description");
    if (!rc && desc && !json_is_string(desc))
        rc = mfail(&c, "", "description", desc, "must be a string");
    /* nominal delay for every axis: in microseconds, or in (legacy) 20 kHz samples */
    double ds = -1, dus = -1;
    if (!rc && (num(&c, root, "delay_samples", "", &ds, 0, 200) ||
                num(&c, root, "delay_us", "", &dus, 0, 10000)))
        rc = -1;
    if (!rc && ds >= 0 && ds != floor(ds))
        rc = mfail(&c, "", "delay_samples", json_object_get(root, "delay_samples"),
                   "must be a whole number of samples (use delay_us for fractions)");
    if (!rc && ds >= 0 && dus >= 0)
        rc = mfail(&c, "", "delay_us", json_object_get(root, "delay_us"),
                   "give delay_us or delay_samples, not both");
    for (int k = 0; k < 3 && !rc; k++) {
        if (ds >= 0)
            m->axis[k].delay_s = ds / 20000;
        if (dus >= 0)
            m->axis[k].delay_s = dus * 1e-6;
    }
    json_t *axes = json_object_get(root, "axes");
    if (!rc && axes) {
        static const char *const an[] = {"x", "y", "z", NULL};
        rc = known_keys(&c, axes, "axes", an);
        for (int k = 0; k < 3 && !rc; k++) {
            json_t *a = json_object_get(axes, AXIS[k]);
            if (a)
                rc = parse_axis(&c, a, k, m);
        }
    }
    /* the box: the relative one for every axis, then what an axis says about itself */
    if (!rc)
        rc = parse_uncertainty(&c, json_object_get(root, "uncertainty"), m);
    for (int k = 0; k < 3 && !rc && axes; k++) {
        json_t *a = json_object_get(axes, AXIS[k]), *b = a ? json_object_get(a, "box") : NULL;
        char path[32];
        snprintf(path, sizeof path, "axes.%s.box", AXIS[k]);
        if (b)
            rc = parse_box(&c, b, path, &m->box[k]);
    }
    json_t *lim = json_object_get(root, "limits");
    static const char *const lkeys[] = {"v_um_s", "a_um_s2", "j_um_s3", NULL};
    if (!rc && lim &&
        (known_keys(&c, lim, "limits", lkeys) ||
         num(&c, lim, "v_um_s", "limits", &m->v_max_um_s, 1, 1e7) ||
         num(&c, lim, "a_um_s2", "limits", &m->a_max_um_s2, 1, 1e10) ||
         num(&c, lim, "j_um_s3", "limits", &m->j_max_um_s3, 1, 1e14)))
        rc = -1;
    if (!rc && num(&c, root, "noise_um", "", &m->noise_um, 0, 1))
        rc = -1;
    json_t *id = json_object_get(root, "identified");
    if (!rc && id)
        rc = parse_identified(&c, id, &m->identified);
    if (!rc)
        rc = box_contains(&c, m, "axes.%s.box");
    mirror_legacy(m);
    json_decref(root);
    return rc ? -1 : 0;
}

/* ---- writing ---------------------------------------------------------------------------- */

static json_t *range_json(const double r[2], double scale)
{
    return json_pack("[ff]", r[0] * scale, r[1] * scale);
}

static json_t *box_json(const fesla_axis_box *b)
{
    return json_pack("{sosososo}", "f_hz", range_json(b->f_hz, 1), "zeta", range_json(b->zeta, 1),
                     "gain", range_json(b->gain, 1), "delay_us", range_json(b->delay_s, 1e6));
}

char *fesla_model_to_json(const fesla_model *m)
{
    json_t *axes = json_object();
    for (int k = 0; k < 3; k++) {
        const fesla_axis_model *a = &m->axis[k];
        json_object_set_new(axes, AXIS[k],
                            json_pack("{sfsfsfsfs[ff]so}", "f_hz", a->f_hz, "zeta", a->zeta,
                                      "gain", a->gain, "delay_us", a->delay_s * 1e6, "range_um",
                                      a->min_um, a->max_um, "box", box_json(&m->box[k])));
    }
    json_t *o = json_pack("{sssos{sfsfsf}sf}", "name", m->name, "axes", axes, "limits", "v_um_s",
                          m->v_max_um_s, "a_um_s2", m->a_max_um_s2, "j_um_s3", m->j_max_um_s3,
                          "noise_um", m->noise_um);
    if (o && m->identified.present) {
        const fesla_identified *id = &m->identified;
        /* confidence intervals the fit did not give stay [0, 0] and are left out */
        json_t *ci = json_object();
        for (int k = 0; k < 3; k++) {
            json_t *bx = box_json(&id->ci[k]);
            const char *key;
            void *tmp;
            json_t *v;
            json_object_foreach_safe(bx, tmp, key, v)
            {
                if (json_number_value(json_array_get(v, 0)) == 0 &&
                    json_number_value(json_array_get(v, 1)) == 0)
                    json_object_del(bx, key);
            }
            if (json_object_size(bx))
                json_object_set_new(ci, AXIS[k], bx);
            else
                json_decref(bx);
        }
        json_object_set_new(o, "identified",
                            json_pack("{sssssssos[fff]sfss}", "date", id->date, "stage", id->stage,
                                      "method", id->method, "ci", ci, "validation_rms_um",
                                      id->validation_rms_um[0], id->validation_rms_um[1],
                                      id->validation_rms_um[2], "duration_s", id->duration_s,
                                      "notes", id->notes));
    }
    char *s = o ? json_dumps(o, JSON_INDENT(2) | JSON_REAL_PRECISION(17)) : NULL;
    json_decref(o);
    return s;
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

/* exp(M dt) for the axis' state matrix, and the held-input response over dt. */
static void held(double w, double zeta, double dt, double A[2][2], double B[2])
{
    if (dt <= 0) {
        A[0][0] = A[1][1] = 1, A[0][1] = A[1][0] = 0;
        B[0] = B[1] = 0;
        return;
    }
    double M[2][2] = {{0, dt}, {-w * w * dt, -2 * zeta * w * dt}};
    expm2(M, A);
    B[0] = 1 - A[0][0];
    B[1] = -A[1][0];
}

static void split_delay(double delay_s, double dt, int *whole, double *frac)
{
    double d = delay_s / dt;
    *whole = (int)floor(d + 1e-9);
    *frac = d - *whole;
    if (*frac < 1e-9)
        *frac = 0;
}

void axis_sim_init(struct axis_sim *s, const struct axis_params *p, double dt)
{
    s->w = 2 * M_PI * p->f_hz;
    s->zeta = p->zeta;
    s->gain = p->gain;
    split_delay(p->delay_s, dt, &s->whole, &s->frac);
    /* the old input for the first frac of a sample, then the new one */
    double A1[2][2], B1[2], A2[2][2], B2[2], Bd[2];
    held(s->w, s->zeta, s->frac * dt, A1, B1);
    held(s->w, s->zeta, (1 - s->frac) * dt, A2, B2);
    held(s->w, s->zeta, dt, s->Ad, Bd);
    for (int r = 0; r < 2; r++) {
        s->c_old[r] = A2[r][0] * B1[0] + A2[r][1] * B1[1];
        s->c_new[r] = B2[r];
    }
}

void axis_sim_phase(const struct axis_sim *s, double tau, double dt, struct axis_phase *ph)
{
    double A[2][2], B[2];
    held(s->w, s->zeta, tau, A, B);
    ph->a[0] = A[0][0], ph->a[1] = A[0][1];
    double t1 = s->frac * dt;
    if (tau <= t1) {
        ph->b_old = B[0];
        ph->b_new = 0;
        return;
    }
    double A1[2][2], B1[2], As[2][2], Bs[2];
    held(s->w, s->zeta, t1, A1, B1);
    held(s->w, s->zeta, tau - t1, As, Bs);
    ph->b_old = As[0][0] * B1[0] + As[0][1] * B1[1];
    ph->b_new = Bs[0];
}

void model_nominal(const fesla_model *m, struct member *out)
{
    memset(out, 0, sizeof *out);
    for (int k = 0; k < 3; k++)
        out->ax[k] = (struct axis_params){m->axis[k].f_hz, m->axis[k].zeta, m->axis[k].gain,
                                          m->axis[k].delay_s};
    snprintf(out->label, sizeof out->label, "nominal");
}

static double *param(struct axis_params *a, int p)
{
    return p == 0 ? &a->f_hz : p == 1 ? &a->zeta : p == 2 ? &a->gain : &a->delay_s;
}

static double box_end(const fesla_axis_box *b, int p, int end)
{
    return p == 0 ? b->f_hz[end] : p == 1 ? b->zeta[end] : p == 2 ? b->gain[end] : b->delay_s[end];
}

static bool same_member(const struct member *a, const struct member *b)
{
    for (int k = 0; k < 3; k++)
        for (int p = 0; p < 4; p++)
            if (*param((struct axis_params *)&a->ax[k], p) !=
                *param((struct axis_params *)&b->ax[k], p))
                return false;
    return true;
}

static void family_add(struct family *fam, const struct member *mb)
{
    for (int i = 0; i < fam->n; i++)
        if (same_member(&fam->m[i], mb))
            return;
    if (fam->n < MAX_FAMILY)
        fam->m[fam->n++] = *mb;
}

/* "f-10%,zeta-30%": how a member differs from nominal, named after axis x's share of the
 * change as the box was written ("nominal" if it does not). */
static void member_label(const struct member *nom, struct member *mb)
{
    static const char *const names[4] = {"f", "zeta", "gain", "delay"};
    char *o = mb->label;
    size_t left = sizeof mb->label;
    o[0] = 0;
    for (int p = 0; p < 4; p++) {
        double n0 = *param((struct axis_params *)&nom->ax[0], p), e = *param(&mb->ax[0], p);
        double dz = *param((struct axis_params *)&nom->ax[2], p) - *param(&mb->ax[2], p);
        if (e == n0 && dz == 0)
            continue;
        int w = p == 3 ? snprintf(o, left, "%sdelay%+.3gus", o == mb->label ? "" : ",",
                                  (e - n0) * 1e6)
                       : snprintf(o, left, "%s%s%+.3g%%", o == mb->label ? "" : ",", names[p],
                                  n0 ? 100 * (e / n0 - 1) : 0);
        if (w < 0 || (size_t)w >= left)
            break;
        o += w, left -= (size_t)w;
    }
    if (!mb->label[0])
        snprintf(mb->label, sizeof mb->label, "nominal");
}

/* Nominal, every corner of the box (each parameter with a width at its low or high end, on
 * every axis at once) and its centre. Positions depend on each axis' own parameters only, so
 * these "diagonal" members hold every corner of each axis' box; plan.c combines the axes (the
 * 64 cross-axis corners of a box in f and zeta) by taking each axis' extremes. */
void model_family(const fesla_model *m, struct family *fam)
{
    model_nominal(m, &fam->m[0]);
    fam->n = 1;
    int dims[4], nd = 0;
    for (int p = 0; p < 4; p++) {
        bool wide = false;
        for (int k = 0; k < 3; k++)
            wide |= box_end(&m->box[k], p, 0) != box_end(&m->box[k], p, 1);
        if (wide)
            dims[nd++] = p;
    }
    for (int c = 0; c < (1 << nd); c++) {
        struct member mb = fam->m[0];
        for (int i = 0; i < nd; i++)
            for (int k = 0; k < 3; k++)
                *param(&mb.ax[k], dims[i]) = box_end(&m->box[k], dims[i], (c >> i) & 1);
        member_label(&fam->m[0], &mb);
        family_add(fam, &mb);
    }
    if (nd > 0) {
        struct member mb = fam->m[0];
        for (int i = 0; i < nd; i++)
            for (int k = 0; k < 3; k++)
                *param(&mb.ax[k], dims[i]) =
                    (box_end(&m->box[k], dims[i], 0) + box_end(&m->box[k], dims[i], 1)) / 2;
        snprintf(mb.label, sizeof mb.label, "centre");
        family_add(fam, &mb);
    }
}

void model_feedforward(const fesla_model *m, const struct family *fam, double dt,
                       struct feedforward *ff)
{
    /* one advance for all axes (the reference is evaluated once per sample): the middle of
     * the delays; what each axis differs from it is a lag like any other */
    double d0 = 0;
    for (int k = 0; k < 3; k++)
        d0 += (m->box[k].delay_s[0] + m->box[k].delay_s[1]) / 6;
    ff->advance = d0 + dt / 2;
    for (int k = 0; k < 3; k++) {
        double tau[MAX_FAMILY], kap[MAX_FAMILY];
        double tlo = INFINITY, thi = -INFINITY;
        for (int i = 0; i < fam->n; i++) {
            const struct axis_params *a = &fam->m[i].ax[k];
            double w = 2 * M_PI * a->f_hz, d = a->delay_s - d0;
            /* 1/G(s) = (1 + 2 zeta/w s + s^2/w^2) e^{s d} to second order */
            tau[i] = 2 * a->zeta / w + d;
            kap[i] = 1 / (w * w) + 2 * a->zeta * d / w + d * d / 2;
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
        ff->gain[k] = (m->box[k].gain[0] + m->box[k].gain[1]) / 2;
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

/* ---- the exact stage simulator ---------------------------------------------------------- */

int fesla_stagesim_init(fesla_stagesim *s, const fesla_model *m, double dt, const double x0[3])
{
    memset(s, 0, sizeof *s);
    s->dt = dt;
    for (int k = 0; k < 3; k++) {
        struct axis_params p = {m->axis[k].f_hz, m->axis[k].zeta, m->axis[k].gain,
                                m->axis[k].delay_s};
        struct axis_sim a;
        axis_sim_init(&a, &p, dt);
        if (a.whole + 2 >= FESLA_STAGESIM_HISTORY || !(dt > 0))
            return -1;
        s->w[k] = a.w, s->zeta[k] = a.zeta, s->gain[k] = a.gain;
        s->whole[k] = a.whole, s->frac[k] = a.frac;
        memcpy(s->Ad[k], a.Ad, sizeof a.Ad);
        memcpy(s->c_old[k], a.c_old, sizeof a.c_old);
        memcpy(s->c_new[k], a.c_new, sizeof a.c_new);
        s->ref[k] = s->x[k][0] = x0[k];
    }
    for (int i = 0; i < FESLA_STAGESIM_HISTORY; i++)
        v3_copy(s->u[i], x0);
    return 0;
}

static double sim_input(const fesla_stagesim *s, int k, int64_t i, const double *cur)
{
    const double *u = i == s->n && cur ? cur : s->u[(i % FESLA_STAGESIM_HISTORY + FESLA_STAGESIM_HISTORY) % FESLA_STAGESIM_HISTORY];
    if (i < 0)
        u = s->ref;
    return s->gain[k] * (u[k] - s->ref[k]);
}

void fesla_stagesim_step(fesla_stagesim *s, const double u[3])
{
    v3_copy(s->u[s->n % FESLA_STAGESIM_HISTORY], u);
    for (int k = 0; k < 3; k++) {
        double vo = sim_input(s, k, s->n - s->whole[k] - 1, NULL);
        double vn = sim_input(s, k, s->n - s->whole[k], NULL);
        double y0 = s->x[k][0] - s->ref[k], y1 = s->x[k][1];
        s->x[k][0] = s->ref[k] + s->Ad[k][0][0] * y0 + s->Ad[k][0][1] * y1 + s->c_old[k][0] * vo +
                     s->c_new[k][0] * vn;
        s->x[k][1] = s->Ad[k][1][0] * y0 + s->Ad[k][1][1] * y1 + s->c_old[k][1] * vo +
                     s->c_new[k][1] * vn;
    }
    s->n++;
}

void fesla_stagesim_peek(const fesla_stagesim *s, const double u[3], double tau, double pos[3])
{
    tau = clampd(tau, 0, s->dt);
    for (int k = 0; k < 3; k++) {
        struct axis_sim a = {s->w[k], s->zeta[k], s->gain[k], s->whole[k], s->frac[k],
                             {{0, 0}, {0, 0}}, {0, 0}, {0, 0}};
        struct axis_phase ph;
        axis_sim_phase(&a, tau, s->dt, &ph);
        double vo = sim_input(s, k, s->n - s->whole[k] - 1, u);
        double vn = sim_input(s, k, s->n - s->whole[k], u);
        pos[k] = s->ref[k] + ph.a[0] * (s->x[k][0] - s->ref[k]) + ph.a[1] * s->x[k][1] +
                 ph.b_old * vo + ph.b_new * vn;
    }
}
