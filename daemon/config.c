/* config.c — reading feslad.conf and checking the daemon's own sections. */
#include "config.h"

#include "fesla-driver-util.h"
#include "readfile.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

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
    {"device_timeout_ms", FESLA_OPT_INT, S(device_timeout_ms), "15", 2, 20, NULL,
     "during a cut, a device (or the executor) silent this long is a fault: the beam is "
     "closed by every other path at once"},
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

/* A value as shown in a message: at most 80 bytes, never cut inside a UTF-8 character, control
 * bytes and bytes that are not UTF-8 as \xNN; "nothing" for none. */
static const char *shown(const char *v, char *out, size_t n)
{
    if (!v)
        return "nothing";
    size_t k = 0, i = 0, len = strlen(v);
    while (i < len && i < 80 && k + 8 < n) {
        unsigned char ch = (unsigned char)v[i];
        size_t cl = ch < 0x80 ? 1 : (ch >> 5) == 6 ? 2 : (ch >> 4) == 14 ? 3 : (ch >> 3) == 30 ? 4 : 0;
        int whole = cl > 1 && i + cl <= len;
        for (size_t j = 1; whole && j < cl; j++)
            whole = ((unsigned char)v[i + j] & 0xC0) == 0x80;
        if (cl == 1 && ch >= 32 && ch != 127) {
            out[k++] = (char)ch, i++;
        } else if (whole && cl > 1) {
            if (i + cl > 80)
                break;
            memcpy(out + k, v + i, cl), k += cl, i += cl;
        } else {
            k += (size_t)snprintf(out + k, n - k, "\\x%02x", ch), i++;
        }
    }
    snprintf(out + k, n - k, "%s", i < len ? "..." : "");
    return out;
}

/* Every refusal has one form (DESIGN §6, docs/daemon.md): "FILE:LINE: [section] key: problem
 * (got value)", without :LINE when the value has no line (a command-line override) and
 * without key for a problem of the whole section. */
static int bad(const struct config *c, char *err, size_t n, int line, const char *section,
               const char *key, const char *value, const char *fmt, ...)
    __attribute__((format(printf, 8, 9)));
static int bad(const struct config *c, char *err, size_t n, int line, const char *section,
               const char *key, const char *value, const char *fmt, ...)
{
    char problem[400], at[16] = "", v[400], sec[400], k[400];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(problem, sizeof problem, fmt, ap);
    va_end(ap);
    if (line > 0)
        snprintf(at, sizeof at, ":%d", line);
    return fail(err, n, "%s%s: [%s]%s%s: %s (got %s)", c->source, at, shown(section, sec, sizeof sec),
                key ? " " : "", key ? shown(key, k, sizeof k) : "", problem,
                shown(value, v, sizeof v));
}

/* The line a key was given on (0: not from the file). */
static int line_of(const struct config *c, const char *section, const char *key)
{
    for (size_t i = 0; i < c->n; i++)
        if (!strcmp(c->e[i].section, section) && !strcmp(c->e[i].key, key))
            return c->e[i].line;
    return 0;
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

/* A section header line ("[name]", s trimmed): the name into section, or -1 after err. */
static int header(const struct config *c, char *s, int line, char *section, size_t ns, char *err,
                  size_t n)
{
    char orig[1024];
    snprintf(orig, sizeof orig, "%s", s);
    char *close = strchr(s, ']');
    int alone = close && !close[1];
    if (close)
        *close = 0;
    char *name = trim(s + 1);
    if (!alone)
        return bad(c, err, n, line, name, NULL, orig, "bad section header: a name in [ ] alone on its line");
    if (strlen(name) >= ns || !known_section(name))
        return bad(c, err, n, line, name, NULL, name,
                   "unknown section; known: daemon, stage, shutter, gate, camera, calibration, "
                   "safety, planner");
    snprintf(section, ns, "%s", name);
    return 0;
}

/* One "key = value" line (s trimmed) of section into c. */
static int entry(struct config *c, char *s, int line, const char *section, char *err, size_t n)
{
    char *eq = strchr(s, '=');
    if (!eq)
        return bad(c, err, n, line, section[0] ? section : "none", NULL, s, "expected key = value");
    *eq = 0;
    char *key = trim(s), *value = trim(eq + 1);
    if (!section[0])
        return bad(c, err, n, line, "none", key, value, "outside any [section]");
    if (!*key)
        return bad(c, err, n, line, section, NULL, value, "a value without a key");
    if (strspn(key, "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789_") != strlen(key))
        return bad(c, err, n, line, section, NULL, key, "a key is letters, digits and _");
    if (strlen(key) >= sizeof c->e[0].key || strlen(value) >= sizeof c->e[0].value)
        return bad(c, err, n, line, section, key, value, "key or value longer than %zu characters",
                   strlen(key) >= sizeof c->e[0].key ? sizeof c->e[0].key - 1 : sizeof c->e[0].value - 1);
    int first = line_of(c, section, key);
    if (first)
        return bad(c, err, n, line, section, key, value, "given twice (first on line %d)", first);
    struct ini_entry *ne = realloc(c->e, (c->n + 1) * sizeof *ne);
    if (!ne)
        return fail(err, n, "out of memory");
    c->e = ne;
    struct ini_entry *e = &c->e[c->n++];
    snprintf(e->section, sizeof e->section, "%s", section);
    snprintf(e->key, sizeof e->key, "%s", key);
    snprintf(e->value, sizeof e->value, "%s", value);
    e->line = line;
    return 0;
}

static int parse_text(struct config *c, const char *text, size_t size, char *err, size_t n)
{
    char section[32] = "";
    int line = 0;
    const char *p = text, *end = text + size;
    while (p < end) {
        const char *eol = memchr(p, '\n', (size_t)(end - p));
        size_t len = eol ? (size_t)(eol - p) : (size_t)(end - p);
        line++;
        char buf[1024];
        snprintf(buf, sizeof buf, "%.*s", (int)(len < sizeof buf ? len : sizeof buf - 1), p);
        if (len >= sizeof buf)
            return bad(c, err, n, line, section[0] ? section : "none", NULL, buf,
                       "line longer than %zu characters", sizeof buf - 1);
        if (memchr(p, 0, len))
            return bad(c, err, n, line, section[0] ? section : "none", NULL, buf,
                       "a NUL byte: not a text file");
        p += len + (eol ? 1 : 0);
        char *s = trim(buf);
        if (!*s || *s == '#' || *s == ';')
            continue;
        if (*s == '[' ? header(c, s, line, section, sizeof section, err, n)
                      : entry(c, s, line, section, err, n))
            return -1;
    }
    return 0;
}

/* Parse one of the daemon's own sections into c with its table. The option parser says
 * "[safety]: key: problem (got value)"; the key's line and the form are put back on. */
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
    if (!fesla_options_parse(OWN[which].spec, &o, (char *)c + OWN[which].off, dev, &de))
        return 0;
    return config_option_error(c, OWN[which].name, de.message, err, n);
}

int config_option_error(const struct config *c, const char *section, const char *message,
                        char *err, size_t n)
{
    /* "NAME: key: problem (got value)", NAME the section with or without [ ] */
    const char *m = message;
    size_t sl = strlen(section);
    if (m[0] == '[' && !strncmp(m + 1, section, sl) && m[sl + 1] == ']')
        m += sl + 2;
    else if (!strncmp(m, section, sl))
        m += sl;
    if (!strncmp(m, ": ", 2))
        m += 2;
    char key[64] = "";
    size_t kl = strcspn(m, ": ");
    if (m[kl] == ':' && kl < sizeof key) {
        memcpy(key, m, kl);
        key[kl] = 0;
        m += kl + 1 + (m[kl + 1] == ' ');
    }
    for (size_t i = 0; i < kl; i++) /* options' keys are words (entry() saw to it) */
        if (!isalnum((unsigned char)key[i]) && key[i] != '_')
            key[0] = 0;
    const char *value = key[0] ? config_get(c, section, key) : NULL;
    int line = key[0] ? line_of(c, section, key) : 0;
    if (!strstr(m, "(got "))
        return bad(c, err, n, line, section, key[0] ? key : NULL, value, "%s", m);
    char at[16] = "";
    if (line > 0)
        snprintf(at, sizeof at, ":%d", line);
    return fail(err, n, "%s%s: [%s]%s%s: %s", c->source, at, section, key[0] ? " " : "", key, m);
}

/* "a, b, c": exactly max finite numbers, each item one number (no empty ones), into out; 0,
 * or -1. */
static int parse_list(const char *s, double *out, int max)
{
    for (int k = 0; k < max; k++) {
        char *end;
        errno = 0;
        out[k] = strtod(s, &end);
        if (end == s || errno || !isfinite(out[k]))
            return -1;
        s = end + strspn(end, " \t");
        if (k + 1 < max && *s++ != ',')
            return -1;
    }
    return *s ? -1 : 0;
}

/* A ZeroMQ endpoint the daemon may bind: ipc:// an absolute path, tcp://host:port, inproc://. */
static const char *endpoint_problem(const char *ep)
{
    if (!strncmp(ep, "ipc://", 6)) {
        const char *path = ep + 6;
        if (path[0] == '@' && path[1])
            return NULL; /* the abstract namespace */
        if (path[0] != '/' || strstr(path, "/../") || strstr(path, "/./") || path[strlen(path) - 1] == '/')
            return "ipc:// needs an absolute path to a socket file, without . or .. parts";
        return NULL;
    }
    if (!strncmp(ep, "tcp://", 6)) {
        const char *colon = strrchr(ep + 6, ':');
        char *end;
        long port = colon ? strtol(colon + 1, &end, 10) : 0;
        if (!colon || colon == ep + 6 || *end || port < 1 || port > 65535 || colon[1] == 0)
            return "tcp:// needs host:port with a port in 1..65535";
        return NULL;
    }
    if (!strncmp(ep, "inproc://", 9) && ep[9])
        return NULL;
    return "must be an endpoint: ipc:///absolute/path, tcp://host:port or inproc://name";
}

/* The [daemon] values the option table cannot judge: endpoints and absolute paths. */
static int check_daemon(struct config *c, char *err, size_t n)
{
    const struct daemon_cfg *d = &c->daemon;
    const char *eps[2][2] = {{"command", d->command}, {"events", d->events}};
    for (int i = 0; i < 2; i++) {
        const char *why = endpoint_problem(eps[i][1]);
        if (why)
            return bad(c, err, n, line_of(c, "daemon", eps[i][0]), "daemon", eps[i][0], eps[i][1],
                       "%s", why);
    }
    if (!strcmp(d->command, d->events))
        return bad(c, err, n, line_of(c, "daemon", "events"), "daemon", "events", d->events,
                   "must differ from command");
    const char *paths[4][2] = {{"data_dir", d->data_dir}, {"plugin_dir", d->plugin_dir},
                               {"server_key", d->server_key}, {"clients", d->clients}};
    for (int i = 0; i < 4; i++)
        if ((i == 0 || paths[i][1][0]) && paths[i][1][0] != '/')
            return bad(c, err, n, line_of(c, "daemon", paths[i][0]), "daemon", paths[i][0],
                       paths[i][1], "must be an absolute path");
    if (d->auth == 1 && (!d->server_key[0] || !d->clients[0]))
        return bad(c, err, n, line_of(c, "daemon", "auth"), "daemon", "auth", "curve",
                   "curve needs server_key and clients");
    return 0;
}

static int check_calibration(struct config *c, char *err, size_t n)
{
    const struct calibration_cfg *cal = &c->calibration;
    double v[3];
    if (parse_list(cal->axis_signs, v, 3) || fabs(fabs(v[0]) - 1) > 0 || fabs(fabs(v[1]) - 1) > 0 ||
        fabs(fabs(v[2]) - 1) > 0)
        return bad(c, err, n, line_of(c, "calibration", "axis_signs"), "calibration", "axis_signs",
                   cal->axis_signs, "must be three of 1 or -1, as 1, -1, 1");
    if (cal->focus_pixel[0] && (parse_list(cal->focus_pixel, v, 2) || v[0] < 0 || v[1] < 0))
        return bad(c, err, n, line_of(c, "calibration", "focus_pixel"), "calibration",
                   "focus_pixel", cal->focus_pixel, "must be u, v: two pixel positions >= 0");
    return 0;
}

static int check_devices(struct config *c, char *err, size_t n)
{
    for (int i = 0; DEVICE_SECTIONS[i]; i++) {
        int line = 0;
        for (size_t k = 0; k < c->n && !line; k++)
            if (!strcmp(c->e[k].section, DEVICE_SECTIONS[i]))
                line = c->e[k].line;
        const char *drv = config_get(c, DEVICE_SECTIONS[i], "driver");
        if (line && !drv)
            return bad(c, err, n, line, DEVICE_SECTIONS[i], "driver", NULL,
                       "missing; name a module, e.g. driver = sim");
        if (!drv && i < 3) /* a cutting instrument needs these; the camera is optional */
            return bad(c, err, n, 0, DEVICE_SECTIONS[i], "driver", NULL,
                       "missing: the instrument needs a %s", DEVICE_SECTIONS[i]);
        if (drv && (!*drv || strspn(drv, "abcdefghijklmnopqrstuvwxyz0123456789-_") != strlen(drv)))
            return bad(c, err, n, line_of(c, DEVICE_SECTIONS[i], "driver"), DEVICE_SECTIONS[i],
                       "driver", drv, "must be a module name (letters, digits, - and _)");
    }
    return 0;
}

/* [planner] model: p545, identified, or a model file, read whole (a regular file only: a FIFO
 * or a device would block or never end). */
static int check_model(struct config *c, char *err, size_t n)
{
    fesla_model_p545(&c->model);
    snprintf(c->model_source, sizeof c->model_source, "p545 (the prior)");
    const char *path = c->planner.model;
    if (!strcmp(path, "p545") || !strcmp(path, "identified"))
        return 0;
    int line = line_of(c, "planner", "model");
    snprintf(c->model_source, sizeof c->model_source, "%s", path);
    char text[65536], why[200];
    ssize_t len = readfile_path(path, text, sizeof text, why, sizeof why);
    if (len < 0)
        return bad(c, err, n, line, "planner", "model", path, "%s", why);
    fesla_error pe;
    if (fesla_model_parse(&c->model, text, (size_t)len, &pe)) {
        char v[200];
        return bad(c, err, n, line, "planner", "model", path, "%s: %s (got %s)", pe.field,
                   pe.problem, shown(pe.value, v, sizeof v));
    }
    return 0;
}

static int check(struct config *c, char *err, size_t n)
{
    for (size_t i = 0; i < NOWN; i++)
        if (parse_own(c, i, err, n))
            return -1;
    if (check_daemon(c, err, n) || check_calibration(c, err, n) || check_devices(c, err, n))
        return -1;
    return check_model(c, err, n);
}

int config_load(struct config *c, const char *path, char *err, size_t n)
{
    memset(c, 0, sizeof *c);
    const char *text = SIM_CONFIG;
    size_t len = sizeof SIM_CONFIG - 1;
    char *file = NULL;
    if (path) {
        snprintf(c->source, sizeof c->source, "%s", path);
        size_t cap = 1 << 16;
        char why[200];
        ssize_t got = (file = malloc(cap)) ? readfile_path(path, file, cap, why, sizeof why) : -1;
        if (got < 0) {
            free(file);
            return fail(err, n, "%s: %s", path, file ? why : "out of memory");
        }
        text = file, len = (size_t)got;
    } else {
        snprintf(c->source, sizeof c->source, "built-in --sim configuration");
    }
    int rc = parse_text(c, text, len, err, n);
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
        return bad(c, err, n, 0, section, key, value, "longer than %zu characters", sizeof e->value - 1);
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
