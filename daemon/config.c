/* config.c — reading feslad.conf and checking the daemon's own sections. */
#include "config.h"

#include "fesla-driver-util.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* What `feslad --sim` runs on: every device simulated, all in one world. */
static const char SIM_CONFIG[] = "[stage]\ndriver = sim\nworld = feslad\n"
                                 "[shutter]\ndriver = sim\nworld = feslad\n"
                                 "[gate]\ndriver = sim\nworld = feslad\n"
                                 "[camera]\ndriver = sim\nworld = feslad\n";

static const char *const DEVICE_SECTIONS[] = {"stage", "shutter", "gate", "camera", NULL};

#define D(f) offsetof(struct daemon_cfg, f)
static const char *const AUTH[] = {"none", "curve", NULL};
static const struct fesla_option_spec daemon_spec[] = {
    {"command", FESLA_OPT_STRING, D(command), DEFAULT_COMMAND_EP, 0, 0, NULL,
     "command endpoint (ROUTER)"},
    {"events", FESLA_OPT_STRING, D(events), DEFAULT_EVENTS_EP, 0, 0, NULL, "event endpoint (PUB)"},
    {"plugin_dir", FESLA_OPT_STRING, D(plugin_dir), "", 0, 0, NULL,
     "driver modules (empty: the default)"},
    {"data_dir", FESLA_OPT_STRING, D(data_dir), "/var/lib/fesla", 0, 0, NULL,
     "where run files go"},
    {"auth", FESLA_OPT_ENUM, D(auth), "none", 0, 0, AUTH, "none or curve"},
    {"server_key", FESLA_OPT_STRING, D(server_key), "", 0, 0, NULL,
     "file whose first line is the server's Z85 secret key"},
    {"clients", FESLA_OPT_STRING, D(clients), "", 0, 0, NULL,
     "file with lines Z85-PUBLIC-KEY ROLE (observer|operator)"},
    {"allow_remote", FESLA_OPT_BOOL, D(allow_remote), "false", 0, 0, NULL,
     "bind non-local endpoints even without auth"},
    {"allow_any_path", FESLA_OPT_BOOL, D(allow_any_path), "false", 0, 0, NULL,
     "accept absolute run-file paths outside data_dir"},
    {"max_request_bytes", FESLA_OPT_INT, D(max_request_bytes), "262144", 1024, 67108864, NULL,
     "longer requests get bad_request"},
    {"rt_priority", FESLA_OPT_INT, D(rt_priority), "40", 0, 99, NULL,
     "SCHED_FIFO priority of the motion thread (0: normal scheduling)"},
    {"lock_memory", FESLA_OPT_BOOL, D(lock_memory), "true", 0, 0, NULL,
     "mlockall() so the motion thread never waits on a page fault"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};
#undef D

#define C(f) offsetof(struct calibration_cfg, f)
static const char *const FLIP[] = {"none", "x", "y", "xy", NULL};
static const struct fesla_option_spec calibration_spec[] = {
    {"um_per_pixel", FESLA_OPT_DOUBLE, C(um_per_pixel), "0", 0, 100, NULL,
     "camera pixel in the sample plane (0: the camera's own figure)"},
    {"focus_pixel", FESLA_OPT_STRING, C(focus_pixel), "", 0, 0, NULL,
     "u, v of the laser focus in full-sensor pixels (empty: the sensor's centre)"},
    {"embryo_angle_deg", FESLA_OPT_DOUBLE, C(embryo_angle_deg), "0", -360, 360, NULL,
     "angle of the sample x axis (anterior to posterior) from the stage x axis, about z"},
    {"axis_signs", FESLA_OPT_STRING, C(axis_signs), "1, 1, 1", 0, 0, NULL,
     "signs of the stage axes against the sample axes"},
    {"image_angle_deg", FESLA_OPT_DOUBLE, C(image_angle_deg), "0", -360, 360, NULL,
     "angle of the image u axis from the stage x axis"},
    {"image_flip", FESLA_OPT_ENUM, C(image_flip), "none", 0, 0, FLIP, "mirror of the image"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};
#undef C

#define S(f) offsetof(struct safety_cfg, f)
static const struct fesla_option_spec safety_spec[] = {
    {"max_arm_s", FESLA_OPT_DOUBLE, S(max_arm_s), "600", 0.1, 3600, NULL,
     "longest arming a client may ask for"},
    {"dwell_speed_um_s", FESLA_OPT_DOUBLE, S(dwell_speed_um_s), "20", 0, 1e5, NULL,
     "the focus dwells when the gate is on and it moves slower than this"},
    {"dwell_ms", FESLA_OPT_DOUBLE, S(dwell_ms), "2", 0.05, 1000, NULL,
     "over this long (20 um/s over 2 ms: 32 pulses within 0.04 um)"},
    {"following_tolerance_um", FESLA_OPT_DOUBLE, S(following_tolerance_um), "0", 0, 100, NULL,
     "gate on with the focus farther than this from the surface aborts (0: the pattern's "
     "tolerance_um)"},
    {"max_deviation_um", FESLA_OPT_DOUBLE, S(max_deviation_um), "2", 0.01, 1000, NULL,
     "the stage farther than this from the planned motion aborts"},
    {"shutter_lease_ms", FESLA_OPT_INT, S(shutter_lease_ms), "250", 10, 60000, NULL,
     "the shutter closes by itself unless the executor renews it this often"},
    {"settle_um", FESLA_OPT_DOUBLE, S(settle_um), "0.05", 0.001, 100, NULL,
     "a cut starts only with the stage this close to its setpoint"},
    {"settle_timeout_ms", FESLA_OPT_DOUBLE, S(settle_timeout_ms), "300", 0, 10000, NULL,
     "how long a cut waits for the stage to settle"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};
#undef S

#define P(f) offsetof(struct planner_cfg, f)
static const char *const SHAPERS[] = {"auto", "none", "zv", "mzv", "zvd", "ei", NULL};
static const char *const ON_DRIFT[] = {"warn", "refuse", NULL};
static const struct fesla_option_spec planner_spec[] = {
    {"model", FESLA_OPT_STRING, P(model), "identified", 0, 0, NULL,
     "stage model: identified (the latest stage.identify of this stage, else p545), p545, or a file"},
    {"on_drift", FESLA_OPT_ENUM, P(on_drift), "warn", 0, 0, ON_DRIFT,
     "when a cut's trace leaves its model's box: warn, or refuse further cuts until stage.identify"},
    {"shaper", FESLA_OPT_ENUM, P(shaper), "auto", 0, 0, SHAPERS, "input shaper"},
    {"speed", FESLA_OPT_DOUBLE, P(speed), "1", 0.01, 2, NULL, "scales the robust speed limits"},
    {"max_duration_s", FESLA_OPT_DOUBLE, P(max_duration_s), "60", 0.01, 3600, NULL,
     "longest plan"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};
#undef P

static const struct {
    const char *name;
    const struct fesla_option_spec *spec;
    size_t off;
} OWN[] = {
    {"daemon", daemon_spec, offsetof(struct config, daemon)},
    {"calibration", calibration_spec, offsetof(struct config, calibration)},
    {"safety", safety_spec, offsetof(struct config, safety)},
    {"planner", planner_spec, offsetof(struct config, planner)},
};
#define NOWN (sizeof OWN / sizeof OWN[0])

static int fail(char *err, size_t n, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int fail(char *err, size_t n, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(err, n, fmt, ap);
    va_end(ap);
    return -1;
}

static char *trim(char *s)
{
    while (isspace((unsigned char)*s))
        s++;
    char *e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1]))
        *--e = 0;
    return s;
}

static int known_section(const char *s)
{
    for (size_t i = 0; i < NOWN; i++)
        if (!strcmp(s, OWN[i].name))
            return 1;
    for (int i = 0; DEVICE_SECTIONS[i]; i++)
        if (!strcmp(s, DEVICE_SECTIONS[i]))
            return 1;
    return 0;
}

static int parse_text(struct config *c, const char *text, char *err, size_t n)
{
    char section[32] = "";
    int line = 0;
    const char *p = text;
    while (*p) {
        const char *eol = strchr(p, '\n');
        size_t len = eol ? (size_t)(eol - p) : strlen(p);
        line++;
        char buf[1024];
        if (len >= sizeof buf)
            return fail(err, n, "%s:%d: line longer than %zu characters", c->source, line,
                        sizeof buf - 1);
        memcpy(buf, p, len);
        buf[len] = 0;
        p += len + (eol ? 1 : 0);
        char *s = trim(buf);
        if (!*s || *s == '#' || *s == ';')
            continue;
        if (*s == '[') {
            char *close = strchr(s, ']');
            if (!close || close[1])
                return fail(err, n, "%s:%d: bad section header (got %s)", c->source, line, s);
            *close = 0;
            char *name = trim(s + 1);
            if (!known_section(name))
                return fail(err, n,
                            "%s:%d: [%s]: unknown section (known: daemon, stage, shutter, gate, "
                            "camera, calibration, safety, planner)",
                            c->source, line, name);
            snprintf(section, sizeof section, "%s", name);
            continue;
        }
        char *eq = strchr(s, '=');
        if (!eq)
            return fail(err, n, "%s:%d: expected key = value (got %s)", c->source, line, s);
        *eq = 0;
        char *key = trim(s), *value = trim(eq + 1);
        if (!section[0])
            return fail(err, n, "%s:%d: %s: outside any [section]", c->source, line, key);
        if (!*key || strlen(key) >= sizeof c->e[0].key || strlen(value) >= sizeof c->e[0].value)
            return fail(err, n, "%s:%d: bad key or value too long (got %s)", c->source, line, key);
        for (size_t i = 0; i < c->n; i++)
            if (!strcmp(c->e[i].section, section) && !strcmp(c->e[i].key, key))
                return fail(err, n, "%s:%d: [%s] %s: given twice (first on line %d)", c->source,
                            line, section, key, c->e[i].line);
        struct ini_entry *ne = realloc(c->e, (c->n + 1) * sizeof *ne);
        if (!ne)
            return fail(err, n, "out of memory");
        c->e = ne;
        struct ini_entry *e = &c->e[c->n++];
        snprintf(e->section, sizeof e->section, "%s", section);
        snprintf(e->key, sizeof e->key, "%s", key);
        snprintf(e->value, sizeof e->value, "%s", value);
        e->line = line;
    }
    return 0;
}

/* Parse one of the daemon's own sections into c with its table. */
static int parse_own(struct config *c, size_t which, char *err, size_t n)
{
    struct fesla_option opts[64];
    size_t k = 0;
    for (size_t i = 0; i < c->n && k < 64; i++)
        if (!strcmp(c->e[i].section, OWN[which].name))
            opts[k++] = (struct fesla_option){c->e[i].key, c->e[i].value};
    struct fesla_options o = {k, opts};
    struct fesla_derr de;
    char dev[40];
    snprintf(dev, sizeof dev, "[%s]", OWN[which].name);
    if (fesla_options_parse(OWN[which].spec, &o, (char *)c + OWN[which].off, dev, &de)) {
        /* "[safety]: key: ..." reads better as "[safety] key: ..." */
        const char *m = de.message;
        if (!strncmp(m, dev, strlen(dev)) && !strncmp(m + strlen(dev), ": ", 2))
            return fail(err, n, "%s: %s %s", c->source, dev, m + strlen(dev) + 2);
        return fail(err, n, "%s: %s", c->source, m);
    }
    return 0;
}

/* "a, b, c" into up to max numbers; returns how many, -1 if something is not a number. */
static int parse_list(const char *s, double *out, int max)
{
    int k = 0;
    while (*s) {
        while (*s == ' ' || *s == ',')
            s++;
        if (!*s)
            break;
        if (k == max)
            return -1;
        char *end;
        errno = 0;
        out[k] = strtod(s, &end);
        if (end == s || errno || !isfinite(out[k]))
            return -1;
        k++;
        s = end;
        while (*s == ' ')
            s++;
        if (*s && *s != ',')
            return -1;
    }
    return k;
}

static int check(struct config *c, char *err, size_t n)
{
    for (size_t i = 0; i < NOWN; i++)
        if (parse_own(c, i, err, n))
            return -1;
    const struct calibration_cfg *cal = &c->calibration;
    double v[3];
    if (parse_list(cal->axis_signs, v, 3) != 3 || fabs(fabs(v[0]) - 1) > 0 ||
        fabs(fabs(v[1]) - 1) > 0 || fabs(fabs(v[2]) - 1) > 0)
        return fail(err, n, "%s: [calibration] axis_signs: must be three of 1 or -1 (got %s)",
                    c->source, cal->axis_signs);
    if (cal->focus_pixel[0] && parse_list(cal->focus_pixel, v, 2) != 2)
        return fail(err, n, "%s: [calibration] focus_pixel: must be u, v (got %s)", c->source,
                    cal->focus_pixel);
    for (int i = 0; DEVICE_SECTIONS[i]; i++) {
        int has_section = 0;
        for (size_t k = 0; k < c->n; k++)
            has_section |= !strcmp(c->e[k].section, DEVICE_SECTIONS[i]);
        if (has_section && !config_get(c, DEVICE_SECTIONS[i], "driver"))
            return fail(err, n, "%s: [%s] driver: missing (name a module, e.g. driver = sim)",
                        c->source, DEVICE_SECTIONS[i]);
    }
    for (int i = 0; i < 3; i++) /* a cutting instrument needs these; the camera is optional */
        if (!config_get(c, DEVICE_SECTIONS[i], "driver"))
            return fail(err, n, "%s: [%s]: missing (the instrument needs a %s)", c->source,
                        DEVICE_SECTIONS[i], DEVICE_SECTIONS[i]);
    if (c->daemon.auth == 1 && (!c->daemon.server_key[0] || !c->daemon.clients[0]))
        return fail(err, n, "%s: [daemon] auth: curve needs server_key and clients", c->source);
    /* the planner's stage model */
    fesla_model_p545(&c->model);
    snprintf(c->model_source, sizeof c->model_source, "p545 (the prior)");
    if (strcmp(c->planner.model, "p545") && strcmp(c->planner.model, "identified")) {
        snprintf(c->model_source, sizeof c->model_source, "%s", c->planner.model);
        FILE *f = fopen(c->planner.model, "rb");
        if (!f)
            return fail(err, n, "%s: [planner] model: cannot open (got %s: %s)", c->source,
                        c->planner.model, strerror(errno));
        char text[65536];
        size_t len = fread(text, 1, sizeof text - 1, f);
        fclose(f);
        text[len] = 0;
        fesla_error pe;
        if (fesla_model_parse(&c->model, text, len, &pe))
            return fail(err, n, "%s: [planner] model: %s: %s: %s (got %s)", c->source,
                        c->planner.model, pe.field, pe.problem, pe.value);
    }
    return 0;
}

int config_load(struct config *c, const char *path, char *err, size_t n)
{
    memset(c, 0, sizeof *c);
    const char *text = SIM_CONFIG;
    char *file = NULL;
    if (path) {
        snprintf(c->source, sizeof c->source, "%s", path);
        FILE *f = fopen(path, "rb");
        if (!f)
            return fail(err, n, "%s: cannot open: %s", path, strerror(errno));
        size_t cap = 1 << 16, len = 0;
        file = malloc(cap + 1);
        size_t got;
        while (file && (got = fread(file + len, 1, cap - len, f)) > 0) {
            len += got;
            if (len == cap)
                break;
        }
        fclose(f);
        if (!file)
            return fail(err, n, "out of memory");
        if (len == cap) {
            free(file);
            return fail(err, n, "%s: larger than %zu bytes", path, cap);
        }
        file[len] = 0;
        if (memchr(file, 0, len)) {
            free(file);
            return fail(err, n, "%s: not a text file (NUL byte)", path);
        }
        text = file;
    } else {
        snprintf(c->source, sizeof c->source, "built-in --sim configuration");
    }
    int rc = parse_text(c, text, err, n);
    free(file);
    if (!rc)
        rc = check(c, err, n);
    if (rc)
        config_free(c);
    return rc;
}

void config_free(struct config *c)
{
    free(c->e);
    c->e = NULL;
    c->n = 0;
}

int config_set(struct config *c, const char *section, const char *key, const char *value,
               char *err, size_t n)
{
    struct ini_entry *e = NULL;
    for (size_t i = 0; i < c->n; i++)
        if (!strcmp(c->e[i].section, section) && !strcmp(c->e[i].key, key))
            e = &c->e[i];
    if (!e) {
        struct ini_entry *ne = realloc(c->e, (c->n + 1) * sizeof *ne);
        if (!ne)
            return fail(err, n, "out of memory");
        c->e = ne;
        e = &c->e[c->n++];
        snprintf(e->section, sizeof e->section, "%s", section);
        snprintf(e->key, sizeof e->key, "%s", key);
        e->line = 0;
    }
    if (strlen(value) >= sizeof e->value)
        return fail(err, n, "[%s] %s: too long", section, key);
    snprintf(e->value, sizeof e->value, "%s", value);
    return check(c, err, n);
}

const char *config_get(const struct config *c, const char *section, const char *key)
{
    for (size_t i = 0; i < c->n; i++)
        if (!strcmp(c->e[i].section, section) && !strcmp(c->e[i].key, key))
            return c->e[i].value;
    return NULL;
}

size_t config_device_options(const struct config *c, const char *section,
                             struct fesla_option *out, size_t max)
{
    size_t k = 0;
    for (size_t i = 0; i < c->n && k < max; i++)
        if (!strcmp(c->e[i].section, section) && strcmp(c->e[i].key, "driver"))
            out[k++] = (struct fesla_option){c->e[i].key, c->e[i].value};
    return k;
}

json_t *config_to_json(const struct config *c)
{
    json_t *o = json_object();
    json_object_set_new(o, "source", json_string(c->source));
    for (size_t i = 0; i < c->n; i++) {
        json_t *s = json_object_get(o, c->e[i].section);
        if (!s) {
            s = json_object();
            json_object_set_new(o, c->e[i].section, s);
        }
        json_object_set_new(s, c->e[i].key, json_string(c->e[i].value));
    }
    return o;
}
