/* loader.c — dlopen driver modules and refuse the ones that do not speak our ABI.
 *
 * Nothing in a module is trusted before its first field says which ABI it was built for; then
 * its size, every factory's version and, after creation, the device's ops-table version are
 * checked, so a stale module fails with a message that says what to rebuild instead of
 * crashing the daemon later.
 */
#include "loader.h"

#include "fesla-driver-util.h"

#include <dirent.h>
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#ifndef FESLA_PLUGIN_DIR
#define FESLA_PLUGIN_DIR "/usr/local/lib/fesla/drivers"
#endif
#ifndef FESLA_BUILD_PLUGIN_DIR
#define FESLA_BUILD_PLUGIN_DIR ""
#endif
#ifndef FESLA_BUILD_ROOT
#define FESLA_BUILD_ROOT ""
#endif

struct entry {
    void *handle;
    const struct fesla_module *mod;
    char path[512];
};

struct fesla_loader {
    struct entry *e;
    size_t n, cap;
    char (*fail)[256];
    size_t nfail;
};

struct fesla_loader *fesla_loader_new(void) { return calloc(1, sizeof(struct fesla_loader)); }

void fesla_loader_free(struct fesla_loader *l)
{
    if (!l)
        return;
    /* modules stay mapped: devices created from them may outlive the loader's table */
    free(l->e);
    free(l->fail);
    free(l);
}

static const char *base_name(const char *p)
{
    const char *s = strrchr(p, '/');
    return s ? s + 1 : p;
}

int fesla_loader_load(struct fesla_loader *l, const char *path, struct fesla_derr *err)
{
    void *h = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!h)
        return fesla_fail(err, FESLA_E_INVALID, "%s: cannot load: %s", base_name(path), dlerror());
    fesla_driver_entry_fn entry = (fesla_driver_entry_fn)dlsym(h, FESLA_DRIVER_ENTRY);
    if (!entry) {
        dlclose(h);
        return fesla_fail(err, FESLA_E_INVALID, "%s: not a fesla driver (no %s symbol)",
                          base_name(path), FESLA_DRIVER_ENTRY);
    }
    const struct fesla_module *m = entry();
    if (!m) {
        dlclose(h);
        return fesla_fail(err, FESLA_E_INVALID, "%s: %s returned nothing", base_name(path),
                          FESLA_DRIVER_ENTRY);
    }
    if (m->abi_version != FESLA_DRIVER_ABI_VERSION) {
        int v = (int)m->abi_version;
        dlclose(h);
        return fesla_fail(err, FESLA_E_INVALID,
                          "%s: built for driver ABI %d, this host speaks %u: rebuild the module "
                          "against this fesla-driver.h",
                          base_name(path), v, FESLA_DRIVER_ABI_VERSION);
    }
    if (m->size < sizeof(struct fesla_module) || !m->name || !m->factories) {
        dlclose(h);
        return fesla_fail(err, FESLA_E_INVALID, "%s: malformed module description",
                          base_name(path));
    }
    for (size_t i = 0; i < m->nfactories; i++) {
        const struct fesla_factory *f = m->factories[i];
        if (!f || f->version != FESLA_FACTORY_VERSION || !f->create) {
            dlclose(h);
            return fesla_fail(err, FESLA_E_INVALID,
                              "%s: factory %zu has version %u, this host speaks %u",
                              base_name(path), i, f ? f->version : 0, FESLA_FACTORY_VERSION);
        }
    }
    if (fesla_loader_find(l, m->name)) {
        dlclose(h);
        return fesla_fail(err, FESLA_E_INVALID, "%s: a module named %s is already loaded",
                          base_name(path), m->name);
    }
    if (l->n == l->cap) {
        size_t cap = l->cap ? 2 * l->cap : 8;
        struct entry *e = realloc(l->e, cap * sizeof *e);
        if (!e) {
            dlclose(h);
            return fesla_fail(err, FESLA_E_NOMEM, "out of memory");
        }
        l->e = e;
        l->cap = cap;
    }
    l->e[l->n].handle = h;
    l->e[l->n].mod = m;
    snprintf(l->e[l->n].path, sizeof l->e[l->n].path, "%s", path);
    l->n++;
    return FESLA_OK;
}

static void scan_one(struct fesla_loader *l, const char *path, int *loaded)
{
    struct fesla_derr e = {0, ""};
    if (fesla_loader_load(l, path, &e) == FESLA_OK) {
        (*loaded)++;
        return;
    }
    char(*f)[256] = realloc(l->fail, (l->nfail + 1) * sizeof *f);
    if (!f)
        return;
    l->fail = f;
    snprintf(l->fail[l->nfail++], sizeof *f, "%s", e.message);
}

size_t fesla_loader_failures(const struct fesla_loader *l) { return l->nfail; }
const char *fesla_loader_failure(const struct fesla_loader *l, size_t i)
{
    return i < l->nfail ? l->fail[i] : NULL;
}

static int is_module(const char *name)
{
    size_t n = strlen(name);
    return n > 9 && !strncmp(name, "fesla-", 6) && !strcmp(name + n - 3, ".so");
}

int fesla_loader_scan(struct fesla_loader *l, const char *dir, struct fesla_derr *err)
{
    DIR *d = opendir(dir);
    if (!d) {
        fesla_fail(err, FESLA_E_IO, "plugin directory %s: cannot read it", dir);
        return -1;
    }
    int loaded = 0;
    struct dirent *de;
    while ((de = readdir(d))) {
        if (de->d_name[0] == '.')
            continue;
        char path[1024];
        snprintf(path, sizeof path, "%s/%s", dir, de->d_name);
        struct stat st;
        if (stat(path, &st))
            continue;
        if (S_ISDIR(st.st_mode)) {
            DIR *sd = opendir(path);
            struct dirent *se;
            while (sd && (se = readdir(sd))) {
                if (!is_module(se->d_name))
                    continue;
                char sp[1536];
                snprintf(sp, sizeof sp, "%s/%s", path, se->d_name);
                scan_one(l, sp, &loaded);
            }
            if (sd)
                closedir(sd);
        } else if (is_module(de->d_name)) {
            scan_one(l, path, &loaded);
        }
    }
    closedir(d);
    return loaded;
}

size_t fesla_loader_count(const struct fesla_loader *l) { return l->n; }
const struct fesla_module *fesla_loader_module(const struct fesla_loader *l, size_t i)
{
    return i < l->n ? l->e[i].mod : NULL;
}

const struct fesla_module *fesla_loader_find(const struct fesla_loader *l, const char *name)
{
    for (size_t i = 0; i < l->n; i++)
        if (!strcmp(l->e[i].mod->name, name))
            return l->e[i].mod;
    return NULL;
}

static uint32_t ops_version(uint32_t kind)
{
    switch (kind) {
    case FESLA_KIND_STAGE: return FESLA_STAGE_OPS_VERSION;
    case FESLA_KIND_SHUTTER: return FESLA_SHUTTER_OPS_VERSION;
    case FESLA_KIND_GATE: return FESLA_GATE_OPS_VERSION;
    case FESLA_KIND_CAMERA: return FESLA_CAMERA_OPS_VERSION;
    }
    return 0;
}

static int find_factory(const struct fesla_loader *l, const char *driver, uint32_t kind,
                        const char *name, const struct fesla_factory **out,
                        struct fesla_derr *err)
{
    const struct fesla_module *m = fesla_loader_find(l, driver);
    if (!m) {
        char have[256] = "";
        for (size_t i = 0; i < l->n; i++)
            if (strlen(have) + strlen(l->e[i].mod->name) + 3 < sizeof have) {
                if (i)
                    strcat(have, ", ");
                strcat(have, l->e[i].mod->name);
            }
        return fesla_fail(err, FESLA_E_INVALID, "%s: driver: no such driver module; have: %s (got %s)",
                          name, have[0] ? have : "none", driver);
    }
    for (size_t i = 0; i < m->nfactories; i++)
        if (m->factories[i]->kind == kind) {
            *out = m->factories[i];
            return FESLA_OK;
        }
    return fesla_fail(err, FESLA_E_INVALID, "%s: driver: the module provides no %s (got %s)", name,
                      fesla_kind_name(kind), driver);
}

int fesla_loader_create(const struct fesla_loader *l, const char *driver, uint32_t kind,
                        const struct fesla_host *host, const char *name,
                        const struct fesla_options *opts, void **device, struct fesla_derr *err)
{
    *device = NULL;
    const struct fesla_factory *f;
    int rc = find_factory(l, driver, kind, name, &f, err);
    if (rc)
        return rc;
    void *dev = NULL;
    rc = f->create(host, name, opts, &dev, err);
    if (rc != FESLA_OK)
        return rc;
    /* every kind's handle starts with a pointer to a table that starts with its version */
    const uint32_t *const *ops = (const uint32_t *const *)dev;
    if (!dev || !*ops || **ops != ops_version(kind)) {
        uint32_t v = dev && *ops ? **ops : 0;
        return fesla_fail(err, FESLA_E_INVALID,
                          "%s: driver %s made a %s with table version %u, this host speaks %u",
                          name, driver, fesla_kind_name(kind), v, ops_version(kind));
    }
    *device = dev;
    return FESLA_OK;
}

int fesla_loader_check_options(const struct fesla_loader *l, const char *driver, uint32_t kind,
                               const char *name, const struct fesla_options *opts,
                               struct fesla_derr *err)
{
    const struct fesla_factory *f;
    int rc = find_factory(l, driver, kind, name, &f, err);
    if (rc || !f->options)
        return rc;
    /* the driver's options struct is private; a scratch block covering every offset in its
     * table is all the parser writes to */
    size_t size = 0;
    for (const struct fesla_option_spec *s = f->options; s->key; s++)
        if (s->offset + FESLA_OPT_STRLEN > size)
            size = s->offset + FESLA_OPT_STRLEN;
    void *scratch = calloc(1, size + 16);
    if (!scratch)
        return fesla_fail(err, FESLA_E_NOMEM, "%s: out of memory", name);
    rc = fesla_options_parse(f->options, opts, scratch, name, err);
    free(scratch);
    return rc;
}

void fesla_loader_describe(const struct fesla_module *m, char *buf, size_t n)
{
    int k = snprintf(buf, n, "%s", m->name);
    static const uint32_t order[] = {FESLA_KIND_STAGE, FESLA_KIND_SHUTTER, FESLA_KIND_GATE,
                                     FESLA_KIND_CAMERA};
    for (int o = 0; o < 4; o++)
        for (size_t i = 0; i < m->nfactories; i++)
            if (m->factories[i]->kind == order[o] && k > 0 && (size_t)k < n)
                k += snprintf(buf + k, n - k, " %s", fesla_kind_name(order[o]));
    if (k > 0 && (size_t)k < n)
        snprintf(buf + k, n - k, " \u2014 %s", m->description ? m->description : "");
}

const char *fesla_default_plugin_dir(void)
{
    const char *env = getenv("FESLA_PLUGIN_DIR");
    if (env && *env)
        return env;
    /* a binary run from the build tree uses the modules built beside it */
    static char exe[1024];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    if (n > 0 && FESLA_BUILD_ROOT[0]) {
        exe[n] = 0;
        if (!strncmp(exe, FESLA_BUILD_ROOT "/", strlen(FESLA_BUILD_ROOT) + 1))
            return FESLA_BUILD_PLUGIN_DIR;
    }
    return FESLA_PLUGIN_DIR;
}
