/* simtest.h — creating sim devices through the real loader, for the drivers tests. */
#ifndef FESLA_SIMTEST_H
#define FESLA_SIMTEST_H

#include "devtest.h"

/* Create a sim device of `kind` in `world` with "key=value" options (NULL-terminated). */
static inline void *sim_device(uint32_t kind, const char *world, ...)
{
    char w[160];
    snprintf(w, sizeof w, "world=%s", world);
    const char *first[] = {w};
    int rc;
    struct fesla_derr e = {0, ""};
    va_list ap;
    va_start(ap, world);
    void *dev = devtest_vcreate("sim", kind, &rc, &e, first, 1, ap);
    va_end(ap);
    if (!dev) {
        fprintf(stderr, "create %s: %s\n", fesla_kind_name(kind), e.message);
        abort();
    }
    return dev;
}

#endif
