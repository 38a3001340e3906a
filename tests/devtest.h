/* devtest.h — devices made through the real loader for the C tests (tests/drivers,
 * tests/hardware): the clock, sleeping, and "create module's device of this kind from these
 * key=value options". Header-only: each test program is one file. */
#ifndef FESLA_DEVTEST_H
#define FESLA_DEVTEST_H

#include "fesla-driver-util.h"
#include "loader.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static inline int64_t now_ns(void) { return fesla_now_ns(); }

static inline void sleep_ms(double ms)
{
    struct timespec ts = {(time_t)(ms / 1000), (long)(fmod(ms, 1000) * 1e6)};
    nanosleep(&ts, NULL);
}

/* The modules in $FESLA_PLUGIN_DIR, scanned once; a test without them cannot run. */
static inline struct fesla_loader *devtest_loader(void)
{
    static struct fesla_loader *l;
    if (!l) {
        l = fesla_loader_new();
        struct fesla_derr e = {0, ""};
        if (fesla_loader_scan(l, getenv("FESLA_PLUGIN_DIR"), &e) < 1) {
            fprintf(stderr, "no modules in FESLA_PLUGIN_DIR: %s\n", e.message);
            abort();
        }
    }
    return l;
}

/* Create module's device of `kind`, named after the kind, from "key=value" strings: first the
 * n in kv, then the NULL-terminated ones in ap. The device, or NULL with *rc and e set. */
static inline void *devtest_vcreate(const char *module, uint32_t kind, int *rc, struct fesla_derr *e,
                                    const char *const *kv, size_t n, va_list ap)
{
    struct fesla_option items[32];
    static char buf[32][200];
    size_t k = 0;
    for (; k < 32; k++) {
        const char *s = k < n ? kv[k] : va_arg(ap, const char *);
        if (!s)
            break;
        snprintf(buf[k], sizeof buf[k], "%s", s);
        char *eq = strchr(buf[k], '=');
        if (!eq) {
            fprintf(stderr, "devtest: option without '=': %s\n", s);
            abort();
        }
        *eq = 0;
        items[k].key = buf[k];
        items[k].value = eq + 1;
    }
    struct fesla_options opts = {k, items};
    static const struct fesla_host host = {FESLA_HOST_VERSION, NULL, NULL};
    void *dev = NULL;
    *rc = fesla_loader_create(devtest_loader(), module, kind, &host, fesla_kind_name(kind), &opts, &dev, e);
    return *rc ? NULL : dev;
}

/* The same with only NULL-terminated "key=value" arguments. */
static inline void *devtest_create(const char *module, uint32_t kind, int *rc, struct fesla_derr *e, ...)
{
    va_list ap;
    va_start(ap, e);
    void *dev = devtest_vcreate(module, kind, rc, e, NULL, 0, ap);
    va_end(ap);
    return dev;
}

#endif
