/* params.c — per-embryo protocols: parameters with defaults, and file-name templates.
 *
 * A protocol may declare "parameters": {NAME: {"default": V, "help": S}, ...}. In its steps, a
 * string that is exactly "{NAME}" becomes the parameter's value with its type (a number, or for
 * an anchor "pixel:U,V" / "stage:X,Y,Z" the object {"pixel": [U, V]} / {"stage": [X, Y, Z]});
 * inside a longer string "{NAME}" is replaced by its text. Three names are built in, for file
 * names: {date} (YYYY-MM-DD), {time} (HHMMSS) and {n}, a counter: the caller tries n = 1, 2,
 * ... until the daemon's dry run finds no existing file, so a second embryo never collides
 * with the first. "{{" stands for a literal "{". The expansion is done here, in the client; the
 * daemon sees an ordinary protocol and validates it as always. Pure functions; no I/O.
 */
#include "params.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int fail(char *err, size_t n, const char *fmt, const char *a, const char *b)
{
    snprintf(err, n, fmt, a, b);
    return -1;
}

/* "pixel:U,V" or "stage:X,Y,Z" -> the anchor object, or NULL. */
static json_t *anchor_value(const char *s)
{
    int want = !strncmp(s, "pixel:", 6) ? 2 : !strncmp(s, "stage:", 6) ? 3 : 0;
    if (!want)
        return NULL;
    json_t *a = json_array();
    const char *p = s + 6;
    for (int i = 0; i < want; i++) {
        char *end;
        errno = 0;
        double v = strtod(p, &end);
        if (end == p || errno || !isfinite(v) || (i < want - 1 ? *end != ',' : *end != 0)) {
            json_decref(a);
            return NULL;
        }
        json_array_append_new(a, json_real(v));
        p = end + 1;
    }
    return json_pack("{so}", want == 2 ? "pixel" : "stage", a);
}

/* A --set value, typed like the parameter's default. */
static json_t *typed(const char *name, json_t *def, const char *text, char *err, size_t n)
{
    if (json_is_number(def)) {
        char *end;
        errno = 0;
        double v = strtod(text, &end);
        if (end == text || *end || errno || !isfinite(v)) {
            fail(err, n, "--set %s: must be a number (got %s)", name, text);
            return NULL;
        }
        return json_is_integer(def) && v == floor(v) && fabs(v) < 1e15 ? json_integer((json_int_t)v)
                                                                        : json_real(v);
    }
    if (!strcmp(name, "anchor") || json_is_object(def)) {
        json_t *a = anchor_value(text);
        if (!a)
            fail(err, n, "--set %s: must be pixel:U,V or stage:X,Y,Z (got %s)", name, text);
        return a;
    }
    return json_string(text);
}

json_t *params_values(json_t *doc, int nset, char **set, char *err, size_t n)
{
    json_t *decl = json_object_get(doc, "parameters"), *vals = json_object();
    if (decl && !json_is_object(decl)) {
        json_decref(vals);
        fail(err, n, "parameters: must be an object of {\"default\": ...} (got %s%s)", "something else", "");
        return NULL;
    }
    const char *k;
    json_t *v;
    json_object_foreach(decl, k, v)
    {
        json_t *def = json_object_get(v, "default");
        if (!json_is_object(v) || !def) {
            json_decref(vals);
            fail(err, n, "parameters.%s: needs a \"default\"%s", k, "");
            return NULL;
        }
        json_t *tv = json_is_string(def) && !strcmp(k, "anchor") ? anchor_value(json_string_value(def)) : NULL;
        json_object_set_new(vals, k, tv ? tv : json_deep_copy(def));
    }
    for (int i = 0; i < nset; i++) {
        char name[128];
        const char *eq = strchr(set[i], '=');
        if (!eq || eq == set[i] || (size_t)(eq - set[i]) >= sizeof name) {
            json_decref(vals);
            fail(err, n, "--set: needs NAME=VALUE (got %s)%s", set[i], "");
            return NULL;
        }
        snprintf(name, sizeof name, "%.*s", (int)(eq - set[i]), set[i]);
        json_t *d = json_object_get(json_object_get(decl, name), "default");
        if (!d) {
            char known[256] = "";
            json_object_foreach(decl, k, v)
                snprintf(known + strlen(known), sizeof known - strlen(known), "%s%s", *known ? ", " : "", k);
            json_decref(vals);
            fail(err, n, "--set %s: not a parameter of this protocol (parameters: %s)", name,
                 *known ? known : "none");
            return NULL;
        }
        json_t *tv = typed(name, d, eq + 1, err, n);
        if (!tv) {
            json_decref(vals);
            return NULL;
        }
        json_object_set_new(vals, name, tv);
    }
    return vals;
}

/* The text a value stands for inside a longer string. */
static void text_of(json_t *v, char *out, size_t n)
{
    if (json_is_string(v))
        snprintf(out, n, "%s", json_string_value(v));
    else if (json_is_integer(v))
        snprintf(out, n, "%lld", (long long)json_integer_value(v));
    else if (json_is_real(v))
        snprintf(out, n, "%g", json_real_value(v));
    else {
        json_t *a = json_object_get(v, "pixel") ? json_object_get(v, "pixel") : json_object_get(v, "stage");
        out[0] = 0;
        for (size_t i = 0; i < json_array_size(a); i++)
            snprintf(out + strlen(out), n - strlen(out), "%s%g", i ? "," : "", json_number_value(json_array_get(a, i)));
    }
}

static json_t *lookup(json_t *vals, const struct params_builtin *b, const char *name, char *buf, size_t n)
{
    if (!strcmp(name, "date"))
        return snprintf(buf, n, "%s", b->date), json_string(buf);
    if (!strcmp(name, "time"))
        return snprintf(buf, n, "%s", b->time), json_string(buf);
    if (!strcmp(name, "n"))
        return json_integer(b->n);
    json_t *v = json_object_get(vals, name);
    return v ? json_incref(v) : NULL;
}

/* Expand one string: a typed value when it is exactly "{NAME}", else text. A parameter's value
 * may itself be a template (a default file name with {date} and {n}): it is expanded too, a few
 * levels deep at most. */
static json_t *expand_string(const char *s, json_t *vals, const struct params_builtin *b,
                             const char *where, char *err, size_t n, int depth)
{
    if (depth > 4) {
        fail(err, n, "%s: parameters refer to each other too deeply (at %s)", where, s);
        return NULL;
    }
    char name[128], buf[512];
    size_t len = strlen(s);
    if (len > 2 && s[0] == '{' && s[1] != '{' && s[len - 1] == '}' && !strchr(s + 1, '{') &&
        len - 2 < sizeof name) {
        snprintf(name, sizeof name, "%.*s", (int)(len - 2), s + 1);
        json_t *v = lookup(vals, b, name, buf, sizeof buf);
        if (!v)
            fail(err, n, "%s: {%s} is not a parameter of this protocol", where, name);
        if (v && json_is_string(v) && strchr(json_string_value(v), '{')) {
            json_t *e = expand_string(json_string_value(v), vals, b, where, err, n, depth + 1);
            json_decref(v);
            return e;
        }
        return v;
    }
    char out[4096];
    size_t k = 0;
    for (const char *p = s; *p && k < sizeof out - 1;) {
        if (p[0] == '{' && p[1] == '{') {
            out[k++] = '{';
            p += 2;
            continue;
        }
        const char *close = p[0] == '{' ? strchr(p, '}') : NULL;
        if (!close) {
            out[k++] = *p++;
            continue;
        }
        snprintf(name, sizeof name, "%.*s", (int)(close - p - 1), p + 1);
        json_t *v = lookup(vals, b, name, buf, sizeof buf);
        if (!v) {
            fail(err, n, "%s: {%s} is not a parameter of this protocol", where, name);
            return NULL;
        }
        if (json_is_string(v) && strchr(json_string_value(v), '{')) {
            json_t *e = expand_string(json_string_value(v), vals, b, where, err, n, depth + 1);
            json_decref(v);
            if (!e)
                return NULL;
            v = e;
        }
        text_of(v, buf, sizeof buf);
        json_decref(v);
        k += (size_t)snprintf(out + k, sizeof out - k, "%s", buf);
        if (k >= sizeof out)
            k = sizeof out - 1;
        p = close + 1;
    }
    out[k] = 0;
    return json_string(out);
}

static json_t *expand(json_t *v, json_t *vals, const struct params_builtin *b, const char *where,
                      char *err, size_t n)
{
    char w[512];
    if (json_is_string(v))
        return expand_string(json_string_value(v), vals, b, where, err, n, 0);
    if (json_is_array(v)) {
        json_t *out = json_array();
        for (size_t i = 0; i < json_array_size(v); i++) {
            snprintf(w, sizeof w, "%s[%zu]", where, i);
            json_t *e = expand(json_array_get(v, i), vals, b, w, err, n);
            if (!e) {
                json_decref(out);
                return NULL;
            }
            json_array_append_new(out, e);
        }
        return out;
    }
    if (json_is_object(v)) {
        json_t *out = json_object(), *x;
        const char *k;
        json_object_foreach(v, k, x)
        {
            snprintf(w, sizeof w, "%s%s%s", where, *where ? "." : "", k);
            json_t *e = expand(x, vals, b, w, err, n);
            if (!e) {
                json_decref(out);
                return NULL;
            }
            json_object_set_new(out, k, e);
        }
        return out;
    }
    return json_incref(v);
}

json_t *params_expand(json_t *doc, json_t *vals, const struct params_builtin *b, char *err, size_t n)
{
    json_t *out = json_deep_copy(doc);
    json_object_del(out, "parameters");
    json_t *steps = expand(json_object_get(out, "steps"), vals, b, "steps", err, n);
    if (!steps) {
        json_decref(out);
        return NULL;
    }
    json_object_set_new(out, "steps", steps);
    return out;
}

static int uses_counter(json_t *v)
{
    if (json_is_string(v))
        return strstr(json_string_value(v), "{n}") != NULL;
    size_t i;
    const char *k;
    json_t *x;
    if (json_is_array(v))
        json_array_foreach(v, i, x) if (uses_counter(x)) return 1;
    if (json_is_object(v))
        json_object_foreach(v, k, x) if (uses_counter(x)) return 1;
    return 0;
}

int params_use_counter(json_t *doc, json_t *vals)
{
    return uses_counter(json_object_get(doc, "steps")) || uses_counter(vals);
}
