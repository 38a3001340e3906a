/* pattern.c — cut pattern JSON (DESIGN §3) to validated surfaces.
 *
 * Parsing is strict on purpose: an unknown field is an error (a misspelt "raduis" must not
 * silently become the default), every number must be finite and in a physical range, and
 * every direction must define its frame without a silent fix. "multi" is flattened into a
 * list of parts; its own common fields are defaults for its parts and its centre translates
 * them. Each part keeps the JSON path it came from so later errors can still name it.
 */
#include "internal.h"

#include <jansson.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_LEN_UM 1e4 /* no stage moves 1 cm; anything larger is a typo */
/* The smallest extent of a surface the planner cuts as that surface: half a nanometre, half
 * the stage sensor's noise, where a size stops being a position anyone can command. A
 * "surface" below it in any direction (a radius of 1e-9 um, a span of 1e-12 degrees) is a
 * typo or a test of the planner, not a cut: refused by name (docs/patterns.md). Above it a
 * thin surface is cut as the line of pulses it is (a 0.1 degree arc of 0.5 um radius). */
#define MIN_FEATURE_UM 5e-4
/* Parts of one multi: beyond, the plan could not even visit each of them within any budget
 * the options allow (a settled approach costs milliseconds). */
#define MAX_PARTS 10000

void fesla__error(fesla_error *e, const char *field, const char *value, const char *fmt, ...)
{
    if (!e)
        return;
    /* never an empty field ("fesla-plan: : ..."): what has no name of its own is the pattern */
    snprintf(e->field, sizeof e->field, "%s", field && field[0] ? field : "pattern");
    e->code = FESLA_ERROR_INVALID;
    snprintf(e->value, sizeof e->value, "%s", value ? value : "");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(e->problem, sizeof e->problem, fmt, ap);
    va_end(ap);
}

/* The value as the user wrote it, shortened to fit a message. */
static void json_text(const json_t *v, char *buf, size_t n)
{
    char *s = v ? json_dumps(v, JSON_COMPACT | JSON_ENCODE_ANY | JSON_REAL_PRECISION(10)) : NULL;
    snprintf(buf, n, "%s", s ? s : "null");
    if (s && strlen(s) >= n && n > 4)
        memcpy(buf + n - 4, "...", 4);
    free(s);
}

struct ctx {
    fesla_error *err;
    char path[96];
};

/* base.key (or base[i]), truncated to fit: paths are for messages only. */
static void path_join(char *out, size_t n, const char *base, const char *key)
{
    size_t lb = strnlen(base, n - 1);
    memcpy(out, base, lb);
    size_t k = lb;
    if (lb && key[0] && key[0] != '[' && k + 1 < n)
        out[k++] = '.';
    size_t lk = strnlen(key, n - 1 - k);
    memcpy(out + k, key, lk);
    out[k + lk] = 0;
}

static int fail(struct ctx *c, const char *key, const json_t *v, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int fail(struct ctx *c, const char *key, const json_t *v, const char *fmt, ...)
{
    char field[96], val[96], msg[192];
    path_join(field, sizeof field, c->path, key);
    json_text(v, val, sizeof val);
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    fesla__error(c->err, field, val, "%s", msg);
    return -1;
}

static int get_number(struct ctx *c, const json_t *obj, const char *key, double *out, bool required,
                      double lo, double hi, bool lo_open)
{
    json_t *v = json_object_get(obj, key);
    if (!v) {
        if (required)
            return fail(c, key, NULL, "is required");
        return 0;
    }
    if (!json_is_number(v))
        return fail(c, key, v, "must be a number");
    double x = json_number_value(v);
    if (!isfinite(x))
        return fail(c, key, v, "must be finite");
    if ((lo_open ? x <= lo : x < lo) || x > hi) {
        if (lo_open && hi >= MAX_LEN_UM)
            return fail(c, key, v, "must be > %g and <= %g", lo, hi);
        return fail(c, key, v, "must be in %s%g, %g]", lo_open ? "(" : "[", lo, hi);
    }
    *out = x;
    return 0;
}

static int get_vec(struct ctx *c, const json_t *obj, const char *key, double out[3], bool required,
                   bool direction)
{
    json_t *v = json_object_get(obj, key);
    if (!v) {
        if (required)
            return fail(c, key, NULL, "is required");
        return 0;
    }
    if (!json_is_array(v) || json_array_size(v) != 3)
        return fail(c, key, v, "must be an array of 3 numbers");
    double t[3];
    for (int i = 0; i < 3; i++) {
        json_t *e = json_array_get(v, i);
        if (!json_is_number(e))
            return fail(c, key, v, "must be an array of 3 numbers");
        t[i] = json_number_value(e);
        if (!isfinite(t[i]))
            return fail(c, key, v, "must hold finite numbers");
        if (fabs(t[i]) > MAX_LEN_UM)
            return fail(c, key, v, "components must be within +-%g", MAX_LEN_UM);
    }
    if (direction && v3_norm(t) < 1e-12)
        return fail(c, key, v, "has zero length");
    v3_copy(out, t);
    return 0;
}

static int check_keys(struct ctx *c, const json_t *obj, const char *const *allowed)
{
    const char *k;
    json_t *v;
    json_object_foreach((json_t *)obj, k, v)
    {
        bool ok = false;
        for (const char *const *a = allowed; *a && !ok; a++)
            ok = strcmp(*a, k) == 0;
        if (!ok)
            return fail(c, k, v, "unknown field");
    }
    return 0;
}

/* Defaults a part inherits: from DESIGN §3, overridden by an enclosing multi. */
struct common {
    double c[3];
    double lateral, axial, spacing, tol;
    int nkeep;
    struct keep_out *keep;
};

static int parse_common(struct ctx *c, const json_t *obj, struct common *out)
{
    double t[3] = {0, 0, 0};
    if (get_vec(c, obj, "center", t, false, false))
        return -1;
    v3_add(out->c, out->c, t);
    json_t *spot = json_object_get(obj, "spot");
    if (spot) {
        struct ctx cs = *c;
        path_join(cs.path, sizeof cs.path, c->path, "spot");
        if (!json_is_object(spot))
            return fail(c, "spot", spot, "must be an object {lateral_um, axial_um}");
        static const char *const keys[] = {"lateral_um", "axial_um", NULL};
        if (check_keys(&cs, spot, keys) ||
            get_number(&cs, spot, "lateral_um", &out->lateral, false, 0, 100, true) ||
            get_number(&cs, spot, "axial_um", &out->axial, false, 0, 100, true))
            return -1;
    }
    if (get_number(c, obj, "pulse_spacing_um", &out->spacing, false, 0, 100, true) ||
        get_number(c, obj, "tolerance_um", &out->tol, false, 0, 100, true))
        return -1;
    json_t *ko = json_object_get(obj, "keep_out");
    if (ko) {
        if (!json_is_array(ko))
            return fail(c, "keep_out", ko, "must be an array of {center, radius}");
        size_t n = json_array_size(ko);
        struct keep_out *k = realloc(out->keep, (out->nkeep + n + 1) * sizeof *k);
        if (!k)
            return fail(c, "keep_out", NULL, "out of memory");
        out->keep = k;
        for (size_t i = 0; i < n; i++) {
            json_t *e = json_array_get(ko, i);
            struct ctx ce = *c;
            char idx[40];
            snprintf(idx, sizeof idx, "keep_out[%zu]", i);
            path_join(ce.path, sizeof ce.path, c->path, idx);
            if (!json_is_object(e))
                return fail(c, idx, e, "must be an object {center, radius}");
            static const char *const keys[] = {"center", "radius", NULL};
            struct keep_out kk = {{0, 0, 0}, 0};
            if (check_keys(&ce, e, keys) || get_vec(&ce, e, "center", kk.c, true, false) ||
                get_number(&ce, e, "radius", &kk.r, true, 0, MAX_LEN_UM, true))
                return -1;
            out->keep[out->nkeep++] = kk;
        }
    }
    return 0;
}

static const char *const COMMON_KEYS[] = {"type", "center", "spot", "pulse_spacing_um",
                                          "tolerance_um", "keep_out"};
#define NCOMMON (sizeof COMMON_KEYS / sizeof COMMON_KEYS[0])

static int check_keys_with(struct ctx *c, const json_t *obj, const char *const *extra)
{
    const char *all[NCOMMON + 8];
    size_t n = 0;
    for (; n < NCOMMON; n++)
        all[n] = COMMON_KEYS[n];
    for (; *extra && n < NCOMMON + 7; extra++)
        all[n++] = *extra;
    all[n] = NULL;
    return check_keys(c, obj, all);
}

/* The in-plane "x" of an arc about a general axis: x made orthogonal to the axis, y if the
 * axis is x (DESIGN §3). An axis a hair away from x would make angle 0 depend on rounding. */
static int angle_frame(struct ctx *c, const char *key, const json_t *jv, const double a[3],
                       double e1[3], double e2[3])
{
    static const double X[3] = {1, 0, 0}, Y[3] = {0, 1, 0};
    double cx[3];
    v3_cross(cx, a, X);
    double s = v3_norm(cx);
    const double *ref = X;
    if (s < 1e-12)
        ref = Y;
    else if (s < 1e-6)
        return fail(c, key, jv,
                    "is within %.1e rad of x, so angle 0 (x made orthogonal to it) is "
                    "ill-defined; use exactly [1,0,0] or tilt it more",
                    asin(s));
    double t[3];
    v3_axpy(t, ref, -v3_dot(ref, a), a);
    v3_normalize(e1, t);
    v3_cross(e2, a, e1);
    return 0;
}

static int add_part(fesla_pattern *pat, const struct part *p)
{
    if (pat->nparts == pat->cap) { /* doubling: 1e5 parts must not cost 1e5 copies each */
        int cap = pat->cap ? 2 * pat->cap : 8;
        struct part *np = realloc(pat->parts, (size_t)cap * sizeof *np);
        if (!np)
            return -1;
        pat->parts = np;
        pat->cap = cap;
    }
    pat->parts[pat->nparts++] = *p;
    return 0;
}

/* Every extent of the surface at least MIN_FEATURE_UM. */
static int resolvable(struct ctx *c, const json_t *obj, const struct part *p)
{
    const char *key = NULL;
    switch (p->type) {
    case PART_PLANE:
        key = p->width < MIN_FEATURE_UM ? "width" : p->height < MIN_FEATURE_UM ? "height" : NULL;
        break;
    case PART_ARC:
    case PART_CYLINDER:
        key = p->radius < MIN_FEATURE_UM                                    ? "radius"
              : p->length < MIN_FEATURE_UM                                  ? (p->type == PART_ARC ? "height" : "length")
              : p->radius * p->span < MIN_FEATURE_UM && p->type == PART_ARC ? "span_deg"
                                                                            : NULL;
        break;
    case PART_CUP:
        key = p->radius < MIN_FEATURE_UM                                ? "radius"
              : (M_PI - p->half_angle) * p->radius < MIN_FEATURE_UM ? "opening_half_angle_deg"
                                                                        : NULL;
        break;
    }
    if (!key)
        return 0;
    return fail(c, key, json_object_get(obj, key),
                "makes the surface smaller than %g um across, the smallest the planner cuts "
                "as a surface", MIN_FEATURE_UM);
}

static int parse_node(struct ctx *c, const json_t *obj, struct common inherit, fesla_pattern *pat,
                      int depth);

static int parse_surface(struct ctx *c, const json_t *obj, const char *type, struct common *cm,
                         fesla_pattern *pat)
{
    struct part p;
    memset(&p, 0, sizeof p);
    snprintf(p.path, sizeof p.path, "%s", c->path);
    v3_copy(p.c, cm->c);
    p.lateral_um = cm->lateral;
    p.axial_um = cm->axial;
    p.spacing_um = cm->spacing;
    p.tol_um = cm->tol;

    if (!strcmp(type, "plane")) {
        static const char *const keys[] = {"normal", "width", "height", "up", NULL};
        double up[3] = {0, 0, 1};
        if (check_keys_with(c, obj, keys) || get_vec(c, obj, "normal", p.n, true, true) ||
            get_number(c, obj, "width", &p.width, true, 0, MAX_LEN_UM, true) ||
            get_number(c, obj, "height", &p.height, true, 0, MAX_LEN_UM, true) ||
            get_vec(c, obj, "up", up, false, true))
            return -1;
        p.type = PART_PLANE;
        v3_normalize(p.n, p.n);
        v3_normalize(up, up);
        double cr[3];
        v3_cross(cr, p.n, up);
        if (v3_norm(cr) < 1e-6) {
            json_t *jn = json_object_get(obj, "normal");
            return fail(c, "normal", jn,
                        v3_norm(cr) < 1e-12 ? "is parallel to up, so the plane's height "
                                              "direction is undefined"
                                            : "is almost parallel to up (< 1e-6 rad), so the "
                                              "plane's height direction is ill-defined");
        }
        double t[3];
        v3_axpy(t, up, -v3_dot(up, p.n), p.n);
        v3_normalize(p.v, t);
        v3_cross(p.u, p.v, p.n);
    } else if (!strcmp(type, "arc") || !strcmp(type, "cylinder")) {
        bool arc = type[0] == 'a';
        double axis[3] = {0, 0, 1};
        if (!arc)
            v3_set(axis, 0, 1, 0);
        if (arc) {
            static const char *const keys[] = {"radius", "start_deg", "span_deg", "height", "axis",
                                               NULL};
            double start = 0, span = 0;
            if (check_keys_with(c, obj, keys) ||
                get_number(c, obj, "radius", &p.radius, true, 0, MAX_LEN_UM, true) ||
                get_number(c, obj, "start_deg", &start, true, -1e6, 1e6, false) ||
                get_number(c, obj, "span_deg", &span, true, 0, 360, true) ||
                get_number(c, obj, "height", &p.length, true, 0, MAX_LEN_UM, true) ||
                get_vec(c, obj, "axis", axis, false, true))
                return -1;
            p.type = PART_ARC;
            p.start = remainder(start, 360.0) * M_PI / 180.0;
            p.span = span * M_PI / 180.0;
        } else {
            static const char *const keys[] = {"radius", "length", "axis", NULL};
            if (check_keys_with(c, obj, keys) ||
                get_number(c, obj, "radius", &p.radius, true, 0, MAX_LEN_UM, true) ||
                get_number(c, obj, "length", &p.length, true, 0, MAX_LEN_UM, true) ||
                get_vec(c, obj, "axis", axis, false, true))
                return -1;
            p.type = PART_CYLINDER;
            p.start = 0;
            p.span = 2 * M_PI;
        }
        for (int k = 0; k < 2; k++)
            p.edge[k][0] = cos(p.start + k * p.span), p.edge[k][1] = sin(p.start + k * p.span);
        v3_normalize(p.a, axis);
        if (angle_frame(c, "axis", json_object_get(obj, "axis"), p.a, p.e1, p.e2))
            return -1;
    } else if (!strcmp(type, "cup")) {
        static const char *const keys[] = {"radius", "opening", "opening_half_angle_deg", NULL};
        double o[3] = {0, 1, 0}, ha = -1;
        if (check_keys_with(c, obj, keys) ||
            get_number(c, obj, "radius", &p.radius, true, 0, MAX_LEN_UM, true) ||
            get_vec(c, obj, "opening", o, false, true) ||
            get_number(c, obj, "opening_half_angle_deg", &ha, true, 0, 180, false))
            return -1;
        if (ha >= 180)
            return fail(c, "opening_half_angle_deg", json_object_get(obj, "opening_half_angle_deg"),
                        "must be < 180 (180 removes the whole sphere)");
        p.type = PART_CUP;
        p.half_angle = ha * M_PI / 180.0;
        p.cos_half = cos(p.half_angle);
        p.sin_half = sin(p.half_angle);
        v3_normalize(p.a, o);
        /* The spiral needs some frame around the opening; x-orthogonal like an arc's. */
        static const double X[3] = {1, 0, 0}, Y[3] = {0, 1, 0};
        double cx[3], t[3];
        v3_cross(cx, p.a, X);
        const double *ref = v3_norm(cx) < 0.5 ? Y : X;
        v3_axpy(t, ref, -v3_dot(ref, p.a), p.a);
        v3_normalize(p.e1, t);
        v3_cross(p.e2, p.a, p.e1);
    } else {
        return fail(c, "type", json_object_get(obj, "type"),
                    "must be one of plane, arc, cylinder, cup, multi");
    }

    if (resolvable(c, obj, &p))
        return -1;
    if (pat->nparts >= MAX_PARTS)
        return fail(c, "", NULL, "is one surface more than the %d a pattern may have",
                    MAX_PARTS);
    if (cm->nkeep) {
        p.keep = malloc(cm->nkeep * sizeof *p.keep);
        if (!p.keep)
            return fail(c, "", NULL, "out of memory");
        memcpy(p.keep, cm->keep, cm->nkeep * sizeof *p.keep);
        p.nkeep = cm->nkeep;
    }
    if (add_part(pat, &p)) {
        free(p.keep);
        return fail(c, "", NULL, "out of memory");
    }
    return 0;
}

static int parse_node(struct ctx *c, const json_t *obj, struct common inherit, fesla_pattern *pat,
                      int depth)
{
    if (!json_is_object(obj))
        return fail(c, "", obj, "must be a pattern object");
    json_t *jt = json_object_get(obj, "type");
    if (!jt)
        return fail(c, "type", NULL, "is required");
    if (!json_is_string(jt))
        return fail(c, "type", jt, "must be a string");
    const char *type = json_string_value(jt);

    /* The inherited keep-outs are shared with the caller; take a private copy to extend. */
    struct common cm = inherit;
    cm.keep = NULL;
    if (inherit.nkeep) {
        cm.keep = malloc(inherit.nkeep * sizeof *cm.keep);
        if (!cm.keep)
            return fail(c, "", NULL, "out of memory");
        memcpy(cm.keep, inherit.keep, inherit.nkeep * sizeof *cm.keep);
    }
    int rc = parse_common(c, obj, &cm);
    if (!rc && !strcmp(type, "multi")) {
        static const char *const keys[] = {"parts", NULL};
        json_t *parts = json_object_get(obj, "parts");
        if (check_keys_with(c, obj, keys))
            rc = -1;
        else if (depth > 8)
            rc = fail(c, "parts", NULL, "multi nests deeper than 8 levels");
        else if (!parts)
            rc = fail(c, "parts", NULL, "is required");
        else if (!json_is_array(parts) || json_array_size(parts) == 0)
            rc = fail(c, "parts", parts, "must be a non-empty array of patterns");
        else if (json_array_size(parts) > MAX_PARTS) {
            char n[48], field[96];
            snprintf(n, sizeof n, "%zu parts", json_array_size(parts));
            path_join(field, sizeof field, c->path, "parts");
            fesla__error(c->err, field, n, "a pattern may have at most %d surfaces", MAX_PARTS);
            rc = -1;
        }
        for (size_t i = 0; !rc && i < json_array_size(parts); i++) {
            struct ctx cc = *c;
            char idx[40];
            snprintf(idx, sizeof idx, "parts[%zu]", i);
            path_join(cc.path, sizeof cc.path, c->path, idx);
            rc = parse_node(&cc, json_array_get(parts, i), cm, pat, depth + 1);
        }
    } else if (!rc) {
        rc = parse_surface(c, obj, type, &cm, pat);
    }
    free(cm.keep);
    return rc;
}

void fesla_pattern_free(fesla_pattern *p)
{
    if (!p)
        return;
    for (int i = 0; i < p->nparts; i++)
        free(p->parts[i].keep);
    free(p->parts);
    free(p->json);
    free(p);
}

static json_t *vec_json(const double v[3])
{
    return json_pack("[fff]", v[0], v[1], v[2]);
}

static json_t *part_json(const struct part *p)
{
    json_t *o = json_object();
    static const char *names[] = {"plane", "arc", "cylinder", "cup"};
    json_object_set_new(o, "type", json_string(names[p->type]));
    json_object_set_new(o, "center", vec_json(p->c));
    json_object_set_new(o, "spot",
                        json_pack("{sfsf}", "lateral_um", p->lateral_um, "axial_um", p->axial_um));
    json_object_set_new(o, "pulse_spacing_um", json_real(p->spacing_um));
    json_object_set_new(o, "tolerance_um", json_real(p->tol_um));
    json_t *ko = json_array();
    for (int i = 0; i < p->nkeep; i++)
        json_array_append_new(ko, json_pack("{soso}", "center", vec_json(p->keep[i].c), "radius",
                                            json_real(p->keep[i].r)));
    json_object_set_new(o, "keep_out", ko);
    switch (p->type) {
    case PART_PLANE: {
        double up[3];
        v3_copy(up, p->v);
        json_object_set_new(o, "normal", vec_json(p->n));
        json_object_set_new(o, "width", json_real(p->width));
        json_object_set_new(o, "height", json_real(p->height));
        json_object_set_new(o, "up", vec_json(up));
        break;
    }
    case PART_ARC:
        json_object_set_new(o, "radius", json_real(p->radius));
        json_object_set_new(o, "start_deg", json_real(p->start * 180 / M_PI));
        json_object_set_new(o, "span_deg", json_real(p->span * 180 / M_PI));
        json_object_set_new(o, "height", json_real(p->length));
        json_object_set_new(o, "axis", vec_json(p->a));
        break;
    case PART_CYLINDER:
        json_object_set_new(o, "radius", json_real(p->radius));
        json_object_set_new(o, "length", json_real(p->length));
        json_object_set_new(o, "axis", vec_json(p->a));
        break;
    case PART_CUP:
        json_object_set_new(o, "radius", json_real(p->radius));
        json_object_set_new(o, "opening", vec_json(p->a));
        json_object_set_new(o, "opening_half_angle_deg", json_real(p->half_angle * 180 / M_PI));
        break;
    }
    return o;
}

/* The pattern with every default filled in: what is stored beside a cut. */
static void describe(fesla_pattern *pat)
{
    json_t *out;
    if (pat->nparts == 1) {
        out = part_json(&pat->parts[0]);
    } else {
        json_t *arr = json_array();
        for (int i = 0; i < pat->nparts; i++)
            json_array_append_new(arr, part_json(&pat->parts[i]));
        out = json_pack("{ssso}", "type", "multi", "parts", arr);
    }
    free(pat->json);
    pat->json = json_dumps(out, JSON_COMPACT | JSON_REAL_PRECISION(12));
    json_decref(out);
}

fesla_pattern *fesla_pattern_parse(const char *json, size_t len, fesla_error *err)
{
    json_error_t je;
    json_t *root = json_loadb(json, len, JSON_REJECT_DUPLICATES, &je);
    if (!root) {
        char where[64];
        snprintf(where, sizeof where, "line %d column %d", je.line, je.column);
        fesla__error(err, "(json)", where, "not valid JSON (%s)", je.text);
        return NULL;
    }
    fesla_pattern *pat = calloc(1, sizeof *pat);
    struct ctx c = {err, ""};
    struct common cm = {{0, 0, 0}, 0.5, 1.5, 0.2, 0.2, 0, NULL};
    if (!pat || parse_node(&c, root, cm, pat, 0)) {
        if (!pat)
            fesla__error(err, "", "", "out of memory");
        fesla_pattern_free(pat);
        json_decref(root);
        return NULL;
    }
    json_decref(root);
    describe(pat);
    return pat;
}

void pattern_set_tolerance(fesla_pattern *p, double tol)
{
    for (int i = 0; i < p->nparts; i++)
        p->parts[i].tol_um = tol;
    describe(p);
}

char *fesla_pattern_to_json(const fesla_pattern *p)
{
    return p && p->json ? strdup(p->json) : NULL;
}

int fesla_pattern_parts(const fesla_pattern *p) { return p ? p->nparts : 0; }

double fesla_pattern_tolerance(const fesla_pattern *p)
{
    double t = INFINITY;
    for (int i = 0; i < p->nparts; i++)
        t = fmin(t, p->parts[i].tol_um);
    return t;
}

double fesla_pattern_distance(const fesla_pattern *p, const double x[3])
{
    double best = INFINITY;
    for (int i = 0; i < p->nparts; i++) {
        double d = surface_distance(&p->parts[i], x);
        if (d < best)
            best = d;
    }
    return best;
}

int fesla_pattern_in_keep_out(const fesla_pattern *p, const double x[3])
{
    for (int i = 0; i < p->nparts; i++)
        if (part_in_keep_out(&p->parts[i], x, 0))
            return 1;
    return 0;
}
