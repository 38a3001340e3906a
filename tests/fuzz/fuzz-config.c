/* fuzz-config — libFuzzer target: feslad.conf (daemon/config.c), then every device section's
 * options against its driver's own table (instrument_check, what --check-config does).
 *
 * Each input is a configuration file's text, written to a file in a temporary directory and
 * loaded from there. Checked besides the sanitizers: a refused file gets one of the two
 * documented forms, "FILE:LINE: problem (got ...)" or "FILE: [section] key: problem (got
 * ...)"; an accepted one converts to JSON (config.get) naming every section it had.
 */
#include "config.h"
#include "instrument.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static char dir[256], path[300];

static void die(const char *what, const char *detail)
{
    fprintf(stderr, "fuzz-config: %s: %s\n", what, detail ? detail : "");
    __builtin_trap();
}

static void cleanup(void)
{
    unlink(path);
    rmdir(dir);
}

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc, (void)argv;
    snprintf(dir, sizeof dir, "/tmp/fesla-fuzz-config-XXXXXX");
    if (!mkdtemp(dir))
        die("mkdtemp", dir);
    snprintf(path, sizeof path, "%s/feslad.conf", dir);
    atexit(cleanup);
    return 0;
}

/* "PATH:LINE: ... (got ...)" or "PATH: [section] key: ... (got ...)" */
static int documented(const char *err)
{
    size_t pl = strlen(path);
    if (strncmp(err, path, pl))
        return 0;
    const char *p = err + pl;
    if (*p == ':' && p[1] >= '0' && p[1] <= '9') {
        p++;
        while (*p >= '0' && *p <= '9')
            p++;
        return !strncmp(p, ": ", 2) && strstr(p, "(got ") != NULL;
    }
    if (strncmp(p, ": [", 3))
        return 0;
    const char *close = strchr(p, ']');
    return close && close[1] == ' ' && strchr(close + 2, ':') && strstr(close, "(got ") &&
           !strstr(close, "] [");
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        die("cannot write", path);
    fwrite(data, 1, size, f);
    fclose(f);
    struct config c;
    char err[1024] = "";
    if (config_load(&c, path, err, sizeof err)) {
        if (!documented(err))
            die("an error not in the documented form", err);
        return 0;
    }
    json_t *j = config_to_json(&c);
    for (size_t i = 0; i < c.n; i++)
        if (!json_object_get(j, c.e[i].section))
            die("a section missing from config.get", c.e[i].section);
    json_decref(j);
    if (instrument_check(&c, getenv("FESLA_PLUGIN_DIR"), err, sizeof err) && !documented(err))
        die("a driver's error not in the documented form", err);
    config_free(&c);
    return 0;
}
