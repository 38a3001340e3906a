/* simtest.h — creating sim devices through the real loader, for the drivers tests. */
#ifndef FESLA_SIMTEST_H
#define FESLA_SIMTEST_H

#include "fesla-driver-util.h"
#include "loader.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static struct fesla_loader *simtest_loader;

static inline int64_t now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (int64_t)ts.tv_sec * 1000000000 + ts.tv_nsec;
}

static inline void sleep_ms(double ms)
{
    struct timespec ts = {(time_t)(ms / 1000), (long)(fmod(ms, 1000) * 1e6)};
    nanosleep(&ts, NULL);
}

/* Create a sim device of `kind` with "key=value" options (NULL-terminated). */
static inline void *sim_device(uint32_t kind, const char *world, ...)
{
    if (!simtest_loader) {
        simtest_loader = fesla_loader_new();
        struct fesla_derr e = {0, ""};
        if (fesla_loader_scan(simtest_loader, getenv("FESLA_PLUGIN_DIR"), &e) < 1) {
            fprintf(stderr, "no modules: %s\n", e.message);
            abort();
        }
    }
    struct fesla_option items[32];
    static char buf[32][128];
    size_t n = 0;
    snprintf(buf[n], sizeof buf[n], "%s", world);
    items[n].key = "world";
    items[n].value = buf[n];
    n++;
    va_list ap;
    va_start(ap, world);
    const char *kv;
    while ((kv = va_arg(ap, const char *)) && n < 32) {
        snprintf(buf[n], sizeof buf[n], "%s", kv);
        char *eq = strchr(buf[n], '=');
        *eq = 0;
        items[n].key = buf[n];
        items[n].value = eq + 1;
        n++;
    }
    va_end(ap);
    struct fesla_options opts = {n, items};
    struct fesla_host host = {FESLA_HOST_VERSION, NULL, NULL};
    struct fesla_derr e = {0, ""};
    void *dev = NULL;
    if (fesla_loader_create(simtest_loader, "sim", kind, &host, fesla_kind_name(kind), &opts, &dev,
                            &e)) {
        fprintf(stderr, "create %s: %s\n", fesla_kind_name(kind), e.message);
        abort();
    }
    return dev;
}

#endif
