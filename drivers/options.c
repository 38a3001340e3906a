/* options.c — key = value options for drivers, checked against the driver's own table.
 *
 * Drivers declare their options once (key, type, where, default, range, help); this parser is
 * the only place that turns text into values, so every driver rejects unknown keys and bad
 * values the same way, naming the key and quoting the value.
 */
#include "fesla-driver-util.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdbool.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <time.h>

int fesla_fail(struct fesla_derr *err, int code, const char *fmt, ...)
{
    if (err) {
        err->code = code;
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->message, sizeof err->message, fmt, ap);
        va_end(ap);
    }
    return code;
}

int64_t fesla_now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

const char *fesla_status_name(int code)
{
    static const char *names[] = {"ok",      "invalid",   "range",    "state",   "busy",
                                  "timeout", "lost",      "following", "overrun", "protocol",
                                  "io",      "no memory", "unsupported", "internal"};
    return code >= 0 && code <= FESLA_E_INTERNAL ? names[code] : "unknown";
}

const char *fesla_kind_name(uint32_t kind)
{
    switch (kind) {
    case FESLA_KIND_STAGE: return "stage";
    case FESLA_KIND_SHUTTER: return "shutter";
    case FESLA_KIND_GATE: return "gate";
    case FESLA_KIND_CAMERA: return "camera";
    }
    return "unknown";
}

static int set_one(const struct fesla_option_spec *s, const char *value, void *out,
                   const char *device, struct fesla_derr *err)
{
    char *base = (char *)out + s->offset, *end;
    switch (s->type) {
    case FESLA_OPT_DOUBLE: {
        errno = 0;
        double v = strtod(value, &end);
        while (*end == ' ')
            end++;
        if (errno || end == value || *end || !isfinite(v))
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: must be a number (got %s)", device,
                              s->key, value);
        if (v < s->min || v > s->max)
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: must be in [%g, %g] (got %s)",
                              device, s->key, s->min, s->max, value);
        *(double *)base = v;
        return 0;
    }
    case FESLA_OPT_INT: {
        errno = 0;
        long long v = strtoll(value, &end, 0);
        while (*end == ' ')
            end++;
        if (errno || end == value || *end)
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: must be a whole number (got %s)",
                              device, s->key, value);
        if ((double)v < s->min || (double)v > s->max)
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: must be in [%g, %g] (got %s)",
                              device, s->key, s->min, s->max, value);
        *(int64_t *)base = v;
        return 0;
    }
    case FESLA_OPT_BOOL: {
        static const char *t[] = {"true", "yes", "on", "1"}, *f[] = {"false", "no", "off", "0"};
        for (int i = 0; i < 4; i++) {
            if (!strcasecmp(value, t[i])) {
                *(int *)base = 1;
                return 0;
            }
            if (!strcasecmp(value, f[i])) {
                *(int *)base = 0;
                return 0;
            }
        }
        return fesla_fail(err, FESLA_E_INVALID, "%s: %s: must be true or false (got %s)", device,
                          s->key, value);
    }
    case FESLA_OPT_STRING:
        if (strlen(value) >= FESLA_OPT_STRLEN)
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: longer than %d characters (got %.40s...)",
                              device, s->key, FESLA_OPT_STRLEN - 1, value);
        snprintf(base, FESLA_OPT_STRLEN, "%s", value);
        return 0;
    case FESLA_OPT_ENUM: {
        char list[256] = "";
        for (int i = 0; s->choices && s->choices[i]; i++) {
            if (!strcasecmp(value, s->choices[i])) {
                *(int *)base = i;
                return 0;
            }
            if (strlen(list) + strlen(s->choices[i]) + 3 < sizeof list) {
                if (i)
                    strcat(list, ", ");
                strcat(list, s->choices[i]);
            }
        }
        return fesla_fail(err, FESLA_E_INVALID, "%s: %s: must be one of %s (got %s)", device,
                          s->key, list, value);
    }
    }
    return fesla_fail(err, FESLA_E_INTERNAL, "%s: %s: bad option table", device, s->key);
}

int fesla_options_parse(const struct fesla_option_spec *spec, const struct fesla_options *opts,
                        void *out, const char *device, struct fesla_derr *err)
{
    for (const struct fesla_option_spec *s = spec; s->key; s++)
        if (s->def && set_one(s, s->def, out, device, err))
            return FESLA_E_INTERNAL; /* a default that does not parse is the driver's bug */
    for (size_t i = 0; opts && i < opts->n; i++) {
        const struct fesla_option *o = &opts->items[i];
        const struct fesla_option_spec *s = spec;
        while (s->key && strcmp(s->key, o->key))
            s++;
        if (!s->key) {
            char known[160] = "";
            for (const struct fesla_option_spec *k = spec; k->key; k++)
                if (strlen(known) + strlen(k->key) + 3 < sizeof known) {
                    if (k != spec)
                        strcat(known, ", ");
                    strcat(known, k->key);
                }
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: unknown option (got %s; known: %s)",
                              device, o->key, o->value ? o->value : "", known);
        }
        if (!o->value)
            return fesla_fail(err, FESLA_E_INVALID, "%s: %s: needs a value (got nothing)", device, o->key);
        int rc = set_one(s, o->value, out, device, err);
        if (rc)
            return rc;
    }
    return FESLA_OK;
}
