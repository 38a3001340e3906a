/* request.c — replies and argument checks (see request.h). */
#include "request.h"

#include "log.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zmq.h>

/* The reply that goes out instead of one over REPLY_MAX_BYTES (takes msg). */
static json_t *too_large(json_t *msg, size_t len)
{
    char m[300];
    snprintf(m, sizeof m,
             "the reply would be %zu bytes, over the limit of %d; ask for less (a plan's samples "
             "come a page at a time: first, count)",
             len, REPLY_MAX_BYTES);
    json_t *id = json_incref(json_object_get(msg, "id"));
    json_decref(msg);
    return json_pack("{sosbs{ssss}}", "id", id ? id : json_null(), "ok", 0, "error", "code",
                     "reply_too_large", "message", m);
}

/* The reply's text to the client that asked (none for a vanished one). */
static void send_text(const struct request *r, const char *text, size_t len)
{
    if (!text || !r->sock)
        return;
    /* ROUTER without ROUTER_MANDATORY drops what it cannot route: a vanished client */
    zmq_send(r->sock, r->ident, r->ident_len, ZMQ_SNDMORE | ZMQ_DONTWAIT);
    if (r->delim)
        zmq_send(r->sock, "", 0, ZMQ_SNDMORE | ZMQ_DONTWAIT);
    zmq_send(r->sock, text, len, ZMQ_DONTWAIT);
}

static void send_reply(const struct request *r, json_t *msg)
{
    char *text = json_dumps(msg, JSON_COMPACT | JSON_ENSURE_ASCII);
    size_t len = text ? strlen(text) : 0;
    if (len > REPLY_MAX_BYTES) {
        free(text);
        msg = too_large(msg, len);
        text = json_dumps(msg, JSON_COMPACT | JSON_ENSURE_ASCII);
        len = text ? strlen(text) : 0;
        log_warn("%s: a reply of %zu bytes was refused (reply_too_large)", r->cmd ? r->cmd : "?", len);
    }
    if (r->capture) { /* an internal request: the caller reads it from there (if still there) */
        free(text);
        json_decref(r->capture->reply);
        r->capture->reply = msg;
        r->capture->done = 1;
        return;
    }
    json_decref(msg);
    send_text(r, text, len);
    free(text);
}

/* Make s valid UTF-8 in place: a message quotes clients' bytes and files, and may have been
 * cut inside a character; every byte that is not part of a whole character becomes '?'. */
void utf8_clean(char *s)
{
    for (unsigned char *p = (unsigned char *)s; *p;) {
        size_t cl = *p < 0x80 ? 1 : (*p >> 5) == 6 ? 2 : (*p >> 4) == 14 ? 3 : (*p >> 3) == 30 ? 4 : 0;
        int whole = cl >= 1;
        for (size_t j = 1; whole && j < cl; j++)
            whole = (p[j] & 0xC0) == 0x80;
        if (whole && cl == 2 && *p < 0xC2) /* overlong */
            whole = 0;
        if (whole && cl > 1) {
            /* jansson's own check is the judge (surrogates, overlongs of 3 and 4 bytes) */
            json_t *t = json_stringn((const char *)p, cl);
            whole = t != NULL;
            json_decref(t);
        }
        if (!whole)
            *p++ = '?';
        else
            p += cl;
    }
}

void reply_ok(const struct request *r, json_t *result)
{
    send_reply(r, json_pack("{sOsbso}", "id", r->id ? r->id : json_null(), "ok", 1, "result",
                            result ? result : json_object()));
}

void reply_ok_text(const struct request *r, const char *result, size_t len)
{
    if (r->capture || len > REPLY_MAX_BYTES - 1024) { /* wanted as JSON, or too large */
        reply_ok(r, json_loadb(result, len, 0, NULL));
        return;
    }
    char *id = json_dumps(r->id ? r->id : json_null(), JSON_COMPACT | JSON_ENSURE_ASCII | JSON_ENCODE_ANY);
    size_t n = len + (id ? strlen(id) : 0) + 40;
    char *text = id ? malloc(n) : NULL;
    if (text) {
        int k = snprintf(text, n, "{\"id\":%s,\"ok\":true,\"result\":", id);
        memcpy(text + k, result, len);
        memcpy(text + k + len, "}", 2);
        send_text(r, text, (size_t)k + len + 1);
    }
    free(text);
    free(id);
}

void reply_error(const struct request *r, const char *code, const char *field, const char *fmt,
                 ...)
{
    char msg[640];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    utf8_clean(msg);
    json_t *e = json_pack("{ssss}", "code", code, "message", msg);
    if (field && *field)
        json_object_set_new(e, "field", json_string(field));
    send_reply(r, json_pack("{sOsbso}", "id", r->id ? r->id : json_null(), "ok", 0, "error", e));
    if (strcmp(code, "bad_request"))
        log_debug("%s: %s: %s", r->cmd ? r->cmd : "?", code, msg);
}

void request_release(struct request *r)
{
    json_decref(r->id);
    json_decref(r->root);
    r->id = r->root = NULL;
    r->args = NULL;
    r->cmd = NULL;
}

void request_keep(struct request *dst, const struct request *src)
{
    memcpy(dst->ident, src->ident, src->ident_len);
    dst->ident_len = src->ident_len;
    dst->delim = src->delim;
    dst->sock = src->sock;
    dst->id = json_incref(src->id);
    dst->role = src->role;
    dst->received_ns = src->received_ns;
    dst->capture = src->capture;
    dst->dry = src->dry;
    dst->root = NULL, dst->args = NULL, dst->cmd = NULL;
}

/* ---- arguments ------------------------------------------------------------------------------ */

char *json_quote(const json_t *v, char *buf, size_t n)
{
    char *t = v ? json_dumps(v, JSON_COMPACT | JSON_ENCODE_ANY) : NULL;
    const char *s = t ? t : "nothing";
    size_t len = strlen(s), cut = len > 80 ? 80 : len;
    while (cut < len && cut > 0 && ((unsigned char)s[cut] & 0xC0) == 0x80)
        cut--; /* never in the middle of a UTF-8 character */
    snprintf(buf, n, "%.*s%s", (int)cut, s, cut < len ? "..." : "");
    free(t);
    return buf;
}

int arg_bad(const struct request *r, const char *field, const json_t *v, const char *problem)
{
    char q[96];
    reply_error(r, "invalid_argument", field, "%s: %s (got %s)", field, problem,
                json_quote(v, q, sizeof q));
    return -1;
}

static int unknown_arg(const struct request *r, const char *key, const json_t *v,
                       const char *list)
{
    char q[96];
    reply_error(r, "invalid_argument", key, "%s: unknown argument of %s (known: %s; got %s)", key,
                r->cmd, list[0] ? list : "none", json_quote(v, q, sizeof q));
    return -1;
}

int arg_known(const struct request *r, const char *const *known)
{
    const char *key;
    json_t *v;
    json_object_foreach(r->args, key, v)
    {
        int ok = 0;
        for (int i = 0; known[i] && !ok; i++)
            ok = !strcmp(key, known[i]);
        if (!ok) {
            char list[400] = "";
            for (int i = 0; known[i]; i++)
                snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", i ? ", " : "",
                         known[i]);
            return unknown_arg(r, key, v, list);
        }
    }
    return 0;
}

int arg_number(const struct request *r, const json_t *obj, const char *name, const char *field,
               double *out, int required, double lo, double hi)
{
    json_t *v = json_object_get(obj, name);
    if (!v) {
        if (!required)
            return 0;
        return arg_bad(r, field, v, "required");
    }
    if (!json_is_number(v) || !isfinite(json_number_value(v)))
        return arg_bad(r, field, v, "must be a number");
    double x = json_number_value(v);
    if (x < lo || x > hi) {
        char p[80];
        snprintf(p, sizeof p, "must be in [%g, %g]", lo, hi);
        return arg_bad(r, field, v, p);
    }
    *out = x;
    return 1;
}

int arg_bool(const struct request *r, const char *name, int *out)
{
    json_t *v = json_object_get(r->args, name);
    if (!v)
        return 0;
    if (!json_is_boolean(v))
        return arg_bad(r, name, v, "must be true or false");
    *out = json_is_true(v);
    return 1;
}

int arg_vector(const struct request *r, const json_t *v, const char *field, double *out,
               size_t n)
{
    char p[64];
    snprintf(p, sizeof p, "must be an array of %zu numbers", n);
    if (!json_is_array(v) || json_array_size(v) != n)
        return arg_bad(r, field, v, p);
    for (size_t i = 0; i < n; i++) {
        json_t *x = json_array_get(v, i);
        if (!json_is_number(x) || !isfinite(json_number_value(x)))
            return arg_bad(r, field, v, p);
        out[i] = json_number_value(x);
    }
    return 0;
}

/* One argument of a table: checked, then stored. */
static int parse_one(const struct request *r, const struct arg_spec *s, json_t *v, char *out)
{
    char p[160];
    switch (s->type) {
    case ARG_NUMBER:
    case ARG_INTEGER: {
        double x;
        if (arg_number(r, r->args, s->name, s->name, &x, 1, s->lo, s->hi) < 0)
            return -1;
        if (s->type == ARG_NUMBER) {
            memcpy(out + s->offset, &x, sizeof x);
            return 0;
        }
        if (x != floor(x))
            return arg_bad(r, s->name, v, s->problem ? s->problem : "must be a whole number");
        int64_t i = (int64_t)x;
        memcpy(out + s->offset, &i, sizeof i);
        return 0;
    }
    case ARG_BOOL: {
        int b = 0;
        if (arg_bool(r, s->name, &b) < 0)
            return -1;
        memcpy(out + s->offset, &b, sizeof b);
        return 0;
    }
    case ARG_CHOICE:
        for (int i = 0; s->choices[i]; i++)
            if (json_is_string(v) && !strcmp(json_string_value(v), s->choices[i])) {
                memcpy(out + s->offset, &i, sizeof i);
                return 0;
            }
        snprintf(p, sizeof p, "must be one of");
        for (int i = 0; s->choices[i]; i++)
            snprintf(p + strlen(p), sizeof p - strlen(p), "%s \"%s\"", i ? "," : "", s->choices[i]);
        return arg_bad(r, s->name, v, s->problem ? s->problem : p);
    case ARG_STRING: {
        if (!json_is_string(v))
            return arg_bad(r, s->name, v, s->problem ? s->problem : "must be a string");
        const char *str = json_string_value(v);
        memcpy(out + s->offset, &str, sizeof str);
        return 0;
    }
    case ARG_VECTOR:
        return arg_vector(r, v, s->name, (double *)(void *)(out + s->offset), (size_t)s->n);
    default: /* ARG_ANY */
        memcpy(out + s->offset, &v, sizeof v);
        return 0;
    }
}

int args_parse(const struct request *r, const struct arg_spec *spec, void *out, uint64_t *given)
{
    const char *key;
    json_t *v;
    json_object_foreach(r->args, key, v)
    {
        int known = 0;
        for (int i = 0; spec[i].name && !known; i++)
            known = !strcmp(key, spec[i].name);
        if (!known) {
            char list[600] = "";
            for (int i = 0; spec[i].name; i++)
                snprintf(list + strlen(list), sizeof list - strlen(list), "%s%s", i ? ", " : "",
                         spec[i].name);
            return unknown_arg(r, key, v, list);
        }
    }
    if (given)
        *given = 0;
    for (int i = 0; spec[i].name; i++) {
        json_t *a = json_object_get(r->args, spec[i].name);
        if (!a) {
            if (spec[i].required)
                return arg_bad(r, spec[i].name, a, spec[i].problem ? spec[i].problem : "required");
            continue;
        }
        if (parse_one(r, &spec[i], a, out))
            return -1;
        if (given && i < 64)
            *given |= 1ull << i;
    }
    return 0;
}
