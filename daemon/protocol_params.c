/* protocol_params.c — a protocol's parameters and templates expanded (protocol_params.h).
 * Control thread. */
#include "protocol_params.h"

#include <ctype.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define MAX_DEPTH 4    /* parameters whose values refer to parameters */
#define MAX_N 1000     /* {n}: numbers tried for a free file name (each a dry acquire.start on
                        * the control thread: bounded, also when {n} is not in the path) */

struct ctx {
    const struct request *r;
    json_t *decl;      /* the declared parameters (borrowed), or NULL */
    json_t *vals;      /* name -> value */
    char date[16], time[16];
    long n;
    int uses_n;
};

static const char *const BUILTIN[] = {"date", "time", "n", NULL};

static int builtin(const char *name)
{
    for (int i = 0; BUILTIN[i]; i++)
        if (!strcmp(name, BUILTIN[i]))
            return 1;
    return 0;
}

/* "anchor, embryo, path" (the declared names), or "none". */
static const char *names(const struct ctx *c, char *out, size_t n)
{
    const char *k;
    json_t *v;
    size_t at = 0;
    out[0] = 0;
    json_object_foreach(c->decl, k, v)
        at += (size_t)snprintf(out + at, at < n ? n - at : 0, "%s%s", at ? ", " : "", k);
    if (!out[0])
        snprintf(out, n, "none");
    return out;
}

static int bad(const struct ctx *c, const char *field, const json_t *v, const char *fmt, const char *arg)
{
    char problem[400];
    snprintf(problem, sizeof problem, fmt, arg);
    return arg_bad(c->r, field, v, problem);
}

/* "pixel:U,V" or "stage:X,Y,Z", either with "@A" (the embryo's angle): the anchor object. */
static json_t *anchor_text(const char *s)
{
    int n = !strncmp(s, "pixel:", 6) ? 2 : !strncmp(s, "stage:", 6) ? 3 : 0;
    if (!n)
        return NULL;
    double v[3], angle = NAN;
    const char *p = s + 6;
    for (int i = 0; i < n; i++) {
        char *end;
        v[i] = strtod(p, &end);
        if (end == p || !isfinite(v[i]) || (i < n - 1 && *end != ','))
            return NULL;
        p = end + (i < n - 1);
    }
    if (*p == '@') {
        char *end;
        angle = strtod(p + 1, &end);
        if (end == p + 1 || !isfinite(angle) || fabs(angle) > 360)
            return NULL;
        p = end;
    }
    if (*p)
        return NULL;
    json_t *a = json_array();
    for (int i = 0; i < n; i++)
        json_array_append_new(a, json_real(v[i]));
    json_t *o = json_pack("{so}", n == 2 ? "pixel" : "stage", a);
    if (!isnan(angle))
        json_object_set_new(o, "angle_deg", json_real(angle));
    return o;
}

/* A value for parameter name, typed like its default; NULL after replying. */
static json_t *typed(const struct ctx *c, const char *name, const json_t *def, json_t *v, const char *field)
{
    if (!strcmp(name, "anchor") || json_is_object(def)) {
        if (json_is_object(v))
            return json_incref(v);
        json_t *a = json_is_string(v) ? anchor_text(json_string_value(v)) : NULL;
        if (!a)
            bad(c, field, v, "must be pixel:U,V or stage:X,Y,Z (either with @ANGLE), or an anchor object%s", "");
        return a;
    }
    if (json_is_number(def)) {
        double x;
        char *end = NULL;
        if (json_is_number(v))
            x = json_number_value(v);
        else if (!json_is_string(v) || !*json_string_value(v) ||
                 (x = strtod(json_string_value(v), &end), *end) || !isfinite(x))
            return bad(c, field, v, "must be a number, as its default is%s", ""), NULL;
        return json_is_integer(def) && x == floor(x) && fabs(x) < 9e15 ? json_integer((json_int_t)x) : json_real(x);
    }
    if (json_is_boolean(def) && !json_is_boolean(v))
        return bad(c, field, v, "must be true or false, as its default is%s", ""), NULL;
    if (json_is_string(def) && !json_is_string(v))
        return bad(c, field, v, "must be a string, as its default is%s", ""), NULL;
    return json_incref(v);
}

/* The declared defaults, overridden by params; -1 after replying. */
static int values(struct ctx *c, json_t *doc, json_t *params)
{
    const char *k;
    json_t *d, *v;
    char field[160], list[400];
    c->decl = json_object_get(doc, "parameters");
    if (c->decl && !json_is_object(c->decl))
        return arg_bad(c->r, "protocol.parameters", c->decl, "must be {NAME: {\"default\": VALUE}, ...}");
    if (params && !json_is_object(params))
        return arg_bad(c->r, "params", params, "must be {NAME: VALUE, ...}");
    json_object_foreach(c->decl, k, d) {
        snprintf(field, sizeof field, "protocol.parameters.%s", k);
        json_t *def = json_object_get(d, "default");
        if (!json_is_object(d) || !def)
            return arg_bad(c->r, field, d, "needs a \"default\"");
        if (builtin(k) || !*k || strpbrk(k, "{}"))
            return bad(c, field, d, "is not a name a parameter may have (date, time and n are built in)%s", "");
        strncat(field, ".default", sizeof field - strlen(field) - 1);
        json_t *val = !strcmp(k, "anchor") && json_is_string(def) ? typed(c, k, def, def, field) : json_incref(def);
        if (!val)
            return -1;
        json_object_set_new(c->vals, k, val);
    }
    json_object_foreach(params, k, v) {
        snprintf(field, sizeof field, "params.%s", k);
        if (!json_object_get(c->decl, k))
            return bad(c, field, v, "not a parameter of this protocol (parameters: %s)", names(c, list, sizeof list));
        json_t *val = typed(c, k, json_object_get(json_object_get(c->decl, k), "default"), v, field);
        if (!val)
            return -1;
        json_object_set_new(c->vals, k, val);
    }
    return 0;
}

static json_t *expand(struct ctx *c, json_t *v, const char *where, int depth);

/* The value of {name} met at where; NULL after replying. */
static json_t *value(struct ctx *c, const char *name, const char *where, int depth)
{
    char list[400];
    if (!strcmp(name, "date") || !strcmp(name, "time"))
        return json_string(!strcmp(name, "date") ? c->date : c->time);
    if (!strcmp(name, "n")) {
        c->uses_n = 1;
        return json_integer(c->n);
    }
    json_t *v = json_object_get(c->vals, name);
    if (!v) {
        char p[480];
        snprintf(p, sizeof p, "{%s} is not a parameter of this protocol (parameters: %s)", name,
                 names(c, list, sizeof list));
        json_t *got = json_string(name);
        arg_bad(c->r, where, got, p);
        json_decref(got);
        return NULL;
    }
    if (depth >= MAX_DEPTH)
        return bad(c, where, v, "parameters refer to each other too deeply (%s)", name), NULL;
    return json_is_string(v) ? expand(c, v, where, depth + 1) : json_deep_copy(v);
}

static void append(const char *s, size_t n, char **out, size_t *len)
{
    char *grown = *out ? realloc(*out, *len + n + 1) : NULL;
    if (!grown) {
        free(*out);
        *out = NULL;
        return;
    }
    memcpy(grown + *len, s, n);
    grown[*len + n] = 0;
    *out = grown, *len += n;
}

/* A value as text inside a longer string: numbers as %g, an anchor as its coordinates. */
static void append_text(json_t *v, char **out, size_t *len)
{
    char buf[128] = "";
    const char *s = buf;
    if (json_is_string(v))
        s = json_string_value(v);
    else if (json_is_integer(v))
        snprintf(buf, sizeof buf, "%lld", (long long)json_integer_value(v));
    else if (json_is_number(v))
        snprintf(buf, sizeof buf, "%g", json_number_value(v));
    else if (json_is_object(v)) {
        json_t *a = json_object_get(v, "pixel") ? json_object_get(v, "pixel") : json_object_get(v, "stage");
        size_t i, at = 0;
        json_t *x;
        json_array_foreach(a, i, x)
            at += (size_t)snprintf(buf + at, at < sizeof buf ? sizeof buf - at : 0, "%s%g", i ? "," : "", json_number_value(x));
    } else
        snprintf(buf, sizeof buf, "%s", json_is_true(v) ? "true" : json_is_false(v) ? "false" : "null");
    append(s, strlen(s), out, len);
}

/* A string with templates: its value (a whole "{NAME}") or its text; NULL after replying. */
static json_t *expand_string(struct ctx *c, const char *s, const char *where, int depth)
{
    size_t L = strlen(s);
    if (L > 2 && s[0] == '{' && s[L - 1] == '}' && !strpbrk(s + 1, "{") && strchr(s + 1, '}') == s + L - 1) {
        char name[128];
        snprintf(name, sizeof name, "%.*s", (int)(L - 2), s + 1);
        return value(c, name, where, depth);
    }
    char *out = calloc(1, 1);
    size_t len = 0;
    for (const char *p = s; out && *p;) {
        const char *close = p[0] == '{' && p[1] != '{' ? strchr(p + 1, '}') : NULL;
        if (close && memchr(p + 1, '{', (size_t)(close - p - 1)))
            close = NULL;
        if (close) {
            char name[128];
            snprintf(name, sizeof name, "%.*s", (int)(close - p - 1), p + 1);
            json_t *v = value(c, name, where, depth);
            if (!v)
                return free(out), NULL;
            append_text(v, &out, &len);
            json_decref(v);
            p = close + 1;
            continue;
        }
        append(p, 1, &out, &len); /* a byte as it is ("{{" is one "{") */
        p += p[0] == '{' && p[1] == '{' ? 2 : 1;
    }
    json_t *r = out ? json_string(out) : NULL;
    free(out);
    if (!r)
        reply_error(c->r, "internal", where, "%s: out of memory", where);
    return r;
}

static json_t *expand(struct ctx *c, json_t *v, const char *where, int depth)
{
    char sub[512];
    if (json_is_string(v))
        return strchr(json_string_value(v), '{') ? expand_string(c, json_string_value(v), where, depth) : json_incref(v);
    if (json_is_array(v)) {
        json_t *a = json_array(), *x;
        size_t i;
        json_array_foreach(v, i, x) {
            snprintf(sub, sizeof sub, "%s[%zu]", where, i);
            json_t *e = expand(c, x, sub, depth);
            if (!e)
                return json_decref(a), NULL;
            json_array_append_new(a, e);
        }
        return a;
    }
    if (json_is_object(v)) {
        json_t *o = json_object(), *x;
        const char *k;
        json_object_foreach(v, k, x) {
            snprintf(sub, sizeof sub, "%s.%s", where, k);
            json_t *e = expand(c, x, sub, depth);
            if (!e)
                return json_decref(o), NULL;
            json_object_set_new(o, k, e);
        }
        return o;
    }
    return json_incref(v);
}

/* Does any acquire step (repeats included) find its file taken? */
static int any_taken(json_t *v, protocol_taken_fn taken, void *ctx)
{
    json_t *x;
    if (json_is_array(v)) {
        size_t i;
        json_array_foreach(v, i, x)
            if (any_taken(x, taken, ctx))
                return 1;
    } else if (json_is_object(v)) {
        json_t *acq = json_object_get(v, "acquire");
        if (json_is_object(acq) && taken(ctx, acq))
            return 1;
        const char *k;
        json_object_foreach(v, k, x)
            if (k != NULL && strcmp(k, "acquire") && any_taken(x, taken, ctx))
                return 1;
    }
    return 0;
}

json_t *protocol_expand(const struct request *r, json_t *doc, json_t *params,
                        protocol_taken_fn taken, void *ctx)
{
    struct ctx c = {.r = r, .vals = json_object()};
    time_t now = time(NULL);
    struct tm tm;
    localtime_r(&now, &tm);
    strftime(c.date, sizeof c.date, "%Y-%m-%d", &tm);
    strftime(c.time, sizeof c.time, "%H%M%S", &tm);
    json_t *steps = NULL, *out = NULL;
    if (!json_object_get(doc, "steps")) { /* not a protocol: parsing it says why */
        json_decref(c.vals);
        return json_incref(doc);
    }
    if (values(&c, doc, params)) {
        json_decref(c.vals);
        return NULL;
    }
    for (c.n = 1; c.n <= MAX_N; c.n++) {
        c.uses_n = 0;
        json_decref(steps);
        if (!(steps = expand(&c, json_object_get(doc, "steps"), "steps", 0)))
            break;
        if (!c.uses_n || !any_taken(steps, taken, ctx))
            break;
    }
    if (steps && c.n > MAX_N)
        arg_bad(r, "protocol.steps", json_string("{n}"), "no free file name for {n} up to 1000");
    else if (steps) {
        out = json_copy(doc);
        json_object_del(out, "parameters");
        json_object_set(out, "steps", steps);
    }
    json_decref(steps);
    json_decref(c.vals);
    return out;
}
