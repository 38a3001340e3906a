/* feslad — the fesla daemon. For now a thin shell over the driver loader (issue #3); the
 * command server, executor, supervisor and storage come with the daemon issue.
 *
 *   feslad --list-drivers [--plugin-dir DIR]   one line per module: NAME KINDS... — description
 *   feslad --describe NAME [--plugin-dir DIR]   a module's devices and their options
 */
#include "fesla-driver-util.h"
#include "loader.h"

#include <getopt.h>
#include <stdio.h>
#include <string.h>

static int usage(FILE *f, int rc)
{
    fprintf(f, "usage: feslad --list-drivers [--plugin-dir DIR]\n"
               "       feslad --describe NAME [--plugin-dir DIR]\n");
    return rc;
}

static void describe(const struct fesla_module *m)
{
    static const char *types[] = {"", "number", "integer", "true/false", "text", "choice"};
    printf("%s: %s\n", m->name, m->description);
    for (size_t i = 0; i < m->nfactories; i++) {
        const struct fesla_factory *f = m->factories[i];
        printf("\n[%s] driver = %s: %s\n", fesla_kind_name(f->kind), m->name, f->description);
        for (const struct fesla_option_spec *o = f->options; o && o->key; o++) {
            printf("  %-24s %-10s default %-10s %s", o->key, types[o->type], o->def ? o->def : "-",
                   o->help ? o->help : "");
            if (o->type == FESLA_OPT_ENUM && o->choices) {
                printf(" (");
                for (int k = 0; o->choices[k]; k++)
                    printf("%s%s", k ? ", " : "", o->choices[k]);
                printf(")");
            } else if (o->type == FESLA_OPT_DOUBLE || o->type == FESLA_OPT_INT) {
                printf(" [%g, %g]", o->min, o->max);
            }
            printf("\n");
        }
    }
}

int main(int argc, char **argv)
{
    static const struct option longopts[] = {{"list-drivers", no_argument, 0, 'l'},
                                             {"describe", required_argument, 0, 'd'},
                                             {"plugin-dir", required_argument, 0, 'p'},
                                             {"help", no_argument, 0, 'h'},
                                             {0, 0, 0, 0}};
    int list = 0, c;
    const char *dir = NULL, *show = NULL;
    while ((c = getopt_long(argc, argv, "ld:p:h", longopts, NULL)) != -1) {
        if (c == 'l')
            list = 1;
        else if (c == 'd')
            show = optarg;
        else if (c == 'p')
            dir = optarg;
        else if (c == 'h')
            return usage(stdout, 0);
        else
            return usage(stderr, 2);
    }
    if ((!list && !show) || optind != argc)
        return usage(stderr, 2);
    if (!dir)
        dir = fesla_default_plugin_dir();
    struct fesla_loader *l = fesla_loader_new();
    struct fesla_derr err = {0, ""};
    int n = fesla_loader_scan(l, dir, &err);
    if (n < 0) {
        fprintf(stderr, "feslad: %s\n", err.message);
        fesla_loader_free(l);
        return 1;
    }
    for (size_t i = 0; i < fesla_loader_failures(l); i++) /* modules that did not load */
        fprintf(stderr, "feslad: %s\n", fesla_loader_failure(l, i));
    int rc = 0;
    if (show) {
        const struct fesla_module *m = fesla_loader_find(l, show);
        if (m)
            describe(m);
        else {
            fprintf(stderr, "feslad: --describe: no driver module named %s in %s\n", show, dir);
            rc = 2;
        }
    } else {
        for (size_t i = 0; i < fesla_loader_count(l); i++) {
            char line[512];
            fesla_loader_describe(fesla_loader_module(l, i), line, sizeof line);
            printf("%s\n", line);
        }
    }
    fesla_loader_free(l);
    return rc;
}
