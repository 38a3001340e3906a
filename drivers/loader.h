/* loader.h — finding, loading and checking driver modules (the host side of the ABI). */
#ifndef FESLA_LOADER_H
#define FESLA_LOADER_H

#include "fesla-driver.h"

struct fesla_loader;

struct fesla_loader *fesla_loader_new(void);
void fesla_loader_free(struct fesla_loader *l);

/* Load every fesla-*.so in dir and in its immediate subfolders (the build tree keeps one
 * folder per driver family). Returns the number loaded, or -1 (and err) if dir cannot be
 * read; modules that fail to load are kept as messages (fesla_loader_failure). */
int fesla_loader_scan(struct fesla_loader *l, const char *dir, struct fesla_derr *err);
/* Load one module file; FESLA_E_INVALID with a message if it is not a compatible module. */
int fesla_loader_load(struct fesla_loader *l, const char *path, struct fesla_derr *err);

size_t fesla_loader_failures(const struct fesla_loader *l);
const char *fesla_loader_failure(const struct fesla_loader *l, size_t i);

size_t fesla_loader_count(const struct fesla_loader *l);
const struct fesla_module *fesla_loader_module(const struct fesla_loader *l, size_t i);
const struct fesla_module *fesla_loader_find(const struct fesla_loader *l, const char *name);

/* Create a device of `kind` from module `driver`, checking the factory's and the device's
 * table versions. `name` names the device in messages (e.g. the config section). */
int fesla_loader_create(const struct fesla_loader *l, const char *driver, uint32_t kind,
                        const struct fesla_host *host, const char *name,
                        const struct fesla_options *opts, void **device, struct fesla_derr *err);

/* Check options against a factory's table without creating a device (--check-config). */
int fesla_loader_check_options(const struct fesla_loader *l, const char *driver, uint32_t kind,
                               const char *name, const struct fesla_options *opts,
                               struct fesla_derr *err);

/* One line per module: "NAME KIND... — description". */
void fesla_loader_describe(const struct fesla_module *m, char *buf, size_t n);

/* The plugin directory: $FESLA_PLUGIN_DIR, else the installed one, else the build tree's. */
const char *fesla_default_plugin_dir(void);

#endif
