/* sc10.c — the sc10 module: a Thorlabs SC10 shutter controller (SH05 and kin) on RS-232.
 *
 * ASCII commands end in CR; the SC10 echoes the command, then its reply (if any) and CR, then
 * the prompt "> ". An unknown command answers CMD_NOT_DEFINED. The catch: `ens` *toggles* the
 * enable (the shutter), so a driver that loses track of the state opens it when it meant to
 * close. Every open and close therefore reads `ens?` first and again afterwards, and does
 * nothing it cannot confirm. `closed?` reads the blade's own sensor, `interlock?` the
 * interlock loop; an open interlock refuses an open.
 *
 * Modes (mode=): 1 manual, which this driver uses, or, with external = true, 5 (external
 * gate): the blade follows the TTL on the SC10's trigger input while enabled, wired to the
 * stage controller's shutter line, so the shutter opens with hardware timing. In that mode
 * open() enables (arms) it and close() and safe() disable it, exactly as in manual mode, so the
 * line can open the blade only during a cut. Either way the controller has no watchdog of its
 * own: the lease is a software dead-man thread (drivers/deadman.c) that disables it when a
 * lease runs out.
 */
#include "deadman.h"
#include "portlock.h"
#include "fesla-driver-util.h"
#include "serial.h"

#include <pthread.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

struct sc10_opts {
    char device[FESLA_OPT_STRLEN];
    int64_t baud;
    int external;
    double open_delay_s, close_delay_s;
    int64_t lease_ms;
    int64_t timeout_ms;
};

static const struct fesla_option_spec sc10_spec[] = {
    {"device", FESLA_OPT_STRING, offsetof(struct sc10_opts, device), "", 0, 0, NULL,
     "the serial port (e.g. /dev/fesla/shutter)"},
    {"baud", FESLA_OPT_INT, offsetof(struct sc10_opts, baud), "9600", 1200, 115200, NULL,
     "the rate: 9600, or 115200 after baud=1"},
    {"external", FESLA_OPT_BOOL, offsetof(struct sc10_opts, external), "false", 0, 0, NULL,
     "external gate mode: while a cut has it armed, the blade follows the stage's shutter line on the trigger input"},
    {"open_delay_s", FESLA_OPT_DOUBLE, offsetof(struct sc10_opts, open_delay_s), "0.010", 0, 1,
     NULL, "from enable to a fully open blade (the shutter's data sheet)"},
    {"close_delay_s", FESLA_OPT_DOUBLE, offsetof(struct sc10_opts, close_delay_s), "0.010", 0, 1,
     NULL, "from disable to a fully closed blade"},
    {"lease_ms", FESLA_OPT_INT, offsetof(struct sc10_opts, lease_ms), "500", 0, 600000, NULL,
     "software dead-man: disables this long after the last open/renew (0: no lease)"},
    {"timeout_ms", FESLA_OPT_INT, offsetof(struct sc10_opts, timeout_ms), "500", 10, 10000, NULL,
     "how long a reply may take"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct sc10 {
    struct fesla_shutter base;
    const struct fesla_host *host;
    char name[64], desc[FESLA_OPT_STRLEN + 32];
    struct sc10_opts o;
    int fd;
    int64_t lease_ns;   /* the lease of the last open (renew extends by it) */
    int64_t default_lease_ns;
    struct deadman dm;
    struct portlock pl; /* the port and the state below */
    int enabled;        /* as last confirmed by ens? */
    int64_t changed_ns; /* when it was last enabled or disabled */
    int lost;           /* a failure that ended the link, FESLA_OK if none */
    char lost_msg[256];
    int64_t retry_ns;   /* the last try to open a lost port again */
};

#define SC(s) ((struct sc10 *)(s))

static void say(struct sc10 *c, int level, const char *msg)
{
    if (c->host && c->host->log)
        c->host->log(c->host->data, level, c->name, msg);
}

/* One command, mu held: send cmd CR, collect up to the prompt, strip the echo; the reply
 * (without CR, possibly empty) into out. A timeout or garbage leaves the link in an unknown
 * state: later commands still try (stray bytes are flushed first), but the caller fails. */
static int cmd(struct sc10 *c, const char *command, char *out, size_t n, struct fesla_derr *e)
{
    if (c->lost)
        return fesla_fail(e, c->lost, "%s", c->lost_msg);
    char buf[512];
    size_t len = 0;
    /* a late reply from a command that timed out is not this one's; a port that never stops
     * talking is not an SC10 */
    int got, drains = 0;
    while ((got = fesla_fd_read(c->fd, buf, sizeof buf, 0, c->desc, e)) > 0 && ++drains < 64)
        ;
    int rc = got < 0 ? e->code : FESLA_OK;
    if (got > 0)
        rc = fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: the port keeps sending unasked", c->desc, command);
    if (!rc) {
        char line[128];
        snprintf(line, sizeof line, "%s\r", command);
        rc = fesla_fd_write(c->fd, line, strlen(line), (int)c->o.timeout_ms, c->desc, e);
    }
    int64_t deadline = fesla_now_ns() + c->o.timeout_ms * 1000000;
    while (!rc) {
        buf[len] = 0;
        char *p = strstr(buf, "> ");
        if (p && p[2] == 0 && (p == buf || p[-1] == '\r' || p[-1] == '\n'))
            break;
        if (len >= sizeof buf - 1) {
            rc = fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: no prompt in %zu bytes", c->desc, command, len);
            break;
        }
        int left = (int)((deadline - fesla_now_ns()) / 1000000);
        if (left <= 0) {
            rc = fesla_fail(e, FESLA_E_TIMEOUT, "%s: %s: no answer within %lld ms", c->desc, command,
                            (long long)c->o.timeout_ms);
            break;
        }
        got = fesla_fd_read(c->fd, buf + len, sizeof buf - 1 - len, left, c->desc, e);
        if (got < 0)
            rc = e->code;
        else
            len += (size_t)got;
    }
    if (rc == FESLA_E_LOST) {
        c->lost = rc;
        snprintf(c->lost_msg, sizeof c->lost_msg, "%s", e->message);
    }
    if (rc)
        return rc;
    /* echo CR reply CR "> ": some adapters add a leading space or LF */
    char *p = buf;
    while (*p == ' ' || *p == '\n' || *p == '\r')
        p++;
    size_t cl = strlen(command);
    if (strncmp(p, command, cl) || (p[cl] != '\r' && p[cl] != '\n'))
        return fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: the echo is wrong (got \"%.40s\")", c->desc,
                          command, p);
    p += cl;
    while (*p == '\r' || *p == '\n')
        p++;
    char *end = buf + len - 2; /* the prompt */
    while (end > p && (end[-1] == '\r' || end[-1] == '\n'))
        end--;
    size_t rl = end > p ? (size_t)(end - p) : 0;
    if (rl == 15 && !strncmp(p, "CMD_NOT_DEFINED", 15))
        return fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: the controller does not know it (CMD_NOT_DEFINED)",
                          c->desc, command);
    if (out) {
        if (rl >= n)
            rl = n - 1;
        memcpy(out, p, rl);
        out[rl] = 0;
    }
    return FESLA_OK;
}

/* A query answering 0 or 1. */
static int flag(struct sc10 *c, const char *query, int *v, struct fesla_derr *e)
{
    char r[64];
    int rc = cmd(c, query, r, sizeof r, e);
    if (rc)
        return rc;
    if (strcmp(r, "0") && strcmp(r, "1"))
        return fesla_fail(e, FESLA_E_PROTOCOL, "%s: %s: expected 0 or 1 (got \"%s\")", c->desc, query, r);
    *v = r[0] == '1';
    return FESLA_OK;
}

/* Enable or disable, confirmed: read ens?, toggle only if it differs, read it back. mu held. */
static int set_enabled(struct sc10 *c, int on, struct fesla_derr *e)
{
    int now_on = 0;
    int rc = flag(c, "ens?", &now_on, e);
    if (!rc && now_on != on) {
        rc = cmd(c, "ens", NULL, 0, e);
        c->changed_ns = fesla_now_ns();
        if (!rc)
            rc = flag(c, "ens?", &now_on, e);
        if (!rc && now_on != on)
            rc = fesla_fail(e, FESLA_E_STATE, "%s: ens did not %s it", c->desc, on ? "enable" : "disable");
    }
    if (!rc)
        c->enabled = now_on;
    return rc;
}

static void sc10_expire(void *arg)
{
    struct sc10 *c = arg;
    portlock_lock(&c->pl);
    int64_t end = deadman_end(&c->dm);
    if (!(end && end > fesla_now_ns())) { /* not renewed meanwhile */
        struct fesla_derr e;
        if (set_enabled(c, 0, &e))
            say(c, FESLA_LOG_ERROR, e.message);
        else
            say(c, FESLA_LOG_WARN, "lease expired: disabled");
    }
    portlock_unlock(&c->pl);
}

/* safe()'s close, on whichever thread holds the port (portlock.h). */
static void close_locked(void *arg)
{
    struct sc10 *c = arg;
    struct fesla_derr e;
    int rc = set_enabled(c, 0, &e);
    if (rc == FESLA_E_TIMEOUT || rc == FESLA_E_PROTOCOL) /* one more try on a clean line */
        rc = set_enabled(c, 0, &e);
    if (rc)
        say(c, FESLA_LOG_ERROR, e.message);
}

/* Never waits for a call in progress: that call's thread closes it on its way out. */
static void sc10_safe(struct fesla_shutter *s)
{
    struct sc10 *c = SC(s);
    deadman_disarm(&c->dm);
    portlock_safe(&c->pl);
}

static void sc10_destroy(struct fesla_shutter *s)
{
    struct sc10 *c = SC(s);
    sc10_safe(s);
    deadman_stop(&c->dm);
    close(c->fd);
    portlock_destroy(&c->pl);
    free(c);
}

static int sc10_open(struct fesla_shutter *s, int lease_ms, struct fesla_derr *e)
{
    struct sc10 *c = SC(s);
    if (lease_ms < 0)
        return fesla_fail(e, FESLA_E_INVALID, "%s: open: lease_ms must be >= 0 (got %d)", c->name, lease_ms);
    int64_t lease = lease_ms ? (int64_t)lease_ms * 1000000 : c->default_lease_ns;
    portlock_lock(&c->pl);
    c->lease_ns = lease;
    int il = 0;
    int rc = flag(c, "interlock?", &il, e);
    if (!rc && il)
        rc = fesla_fail(e, FESLA_E_STATE, "%s: open: the interlock is open", c->name);
    if (!rc) {
        if (lease)
            deadman_arm(&c->dm, lease);
        rc = set_enabled(c, 1, e);
        if (rc || !lease)
            deadman_disarm(&c->dm);
        if (rc) { /* whatever happened, do not leave it open */
            struct fesla_derr e2;
            set_enabled(c, 0, &e2);
        }
    }
    portlock_unlock(&c->pl);
    return rc;
}

static int sc10_renew(struct fesla_shutter *s, struct fesla_derr *e)
{
    struct sc10 *c = SC(s);
    portlock_lock(&c->pl);
    int rc = c->lost ? fesla_fail(e, c->lost, "%s", c->lost_msg) : FESLA_OK;
    if (!rc && !c->enabled)
        rc = fesla_fail(e, FESLA_E_STATE, "%s: renew: the shutter is not open (lease expired?)", c->name);
    else if (!rc && deadman_end(&c->dm))
        deadman_arm(&c->dm, c->lease_ns);
    portlock_unlock(&c->pl);
    return rc;
}

static int sc10_close(struct fesla_shutter *s, struct fesla_derr *e)
{
    struct sc10 *c = SC(s);
    deadman_disarm(&c->dm);
    portlock_lock(&c->pl);
    int rc = set_enabled(c, 0, e);
    portlock_unlock(&c->pl);
    return rc;
}

static int sc10_start(struct sc10 *c, struct fesla_derr *e);

/* A lost port may come back: the adapter plugged in again gets the same name from udev. Try to
 * open it at most twice a second and set the controller up as at the start (id?, disabled, the
 * mode); until that succeeds it stays lost. mu held. */
static void try_reconnect(struct sc10 *c)
{
    int64_t now = fesla_now_ns();
    if (!c->lost || now - c->retry_ns < 500000000)
        return;
    c->retry_ns = now;
    struct fesla_derr le;
    int fd = fesla_serial_open(c->o.device, (int)c->o.baud, c->desc, &le);
    if (fd < 0)
        return;
    close(c->fd);
    c->fd = fd;
    c->lost = FESLA_OK;
    if (sc10_start(c, &le) == FESLA_OK) {
        say(c, FESLA_LOG_INFO, "the port is back: disabled");
    } else if (!c->lost) {
        c->lost = FESLA_E_LOST; /* not usable yet: keep trying */
        snprintf(c->lost_msg, sizeof c->lost_msg, "%s", le.message);
    }
}

static int sc10_status(struct fesla_shutter *s, struct fesla_shutter_status *o, struct fesla_derr *e)
{
    struct sc10 *c = SC(s);
    memset(o, 0, sizeof *o);
    o->external = c->o.external;
    o->open_delay_s = c->o.open_delay_s;
    o->close_delay_s = c->o.close_delay_s;
    portlock_lock(&c->pl);
    try_reconnect(c);
    int closed = 1;
    int rc = flag(c, "closed?", &closed, e); /* the blade's sensor; the enable is ours */
    int64_t since = fesla_now_ns() - c->changed_ns;
    o->commanded_open = c->enabled && !c->o.external ? 1 : 0; /* external: the line commands */
    if (!closed)
        o->state = o->commanded_open || c->o.external ? FESLA_SHUTTER_OPEN : FESLA_SHUTTER_CLOSING;
    else
        o->state = o->commanded_open && since < (int64_t)(c->o.open_delay_s * 1e9 + 50e6)
                       ? FESLA_SHUTTER_OPENING
                       : FESLA_SHUTTER_CLOSED;
    /* an enabled blade that stays shut past its open time reads CLOSED: the daemon's check
     * after the open delay catches it as "did not open" */
    o->lease_end_ns = c->enabled ? deadman_end(&c->dm) : 0;
    portlock_unlock(&c->pl);
    return rc;
}

static const struct fesla_shutter_ops sc10_ops = {
    .version = FESLA_SHUTTER_OPS_VERSION,
    .destroy = sc10_destroy,
    .safe = sc10_safe,
    .open = sc10_open,
    .renew = sc10_renew,
    .close = sc10_close,
    .status = sc10_status,
};

/* Who is there, then a known state: the mode, the enable off. */
static int sc10_start(struct sc10 *c, struct fesla_derr *e)
{
    char id[128];
    int rc = cmd(c, "id?", id, sizeof id, e);
    if (rc == FESLA_E_TIMEOUT) /* a first command after power-up can be lost: once more */
        rc = cmd(c, "id?", id, sizeof id, e);
    if (!rc && !strstr(id, "SC10"))
        rc = fesla_fail(e, FESLA_E_PROTOCOL, "%s: id?: not an SC10 (got \"%s\")", c->desc, id);
    if (!rc)
        rc = set_enabled(c, 0, e);
    if (!rc)
        rc = cmd(c, c->o.external ? "mode=5" : "mode=1", NULL, 0, e);
    char m[16];
    if (!rc)
        rc = cmd(c, "mode?", m, sizeof m, e);
    if (!rc && atoi(m) != (c->o.external ? 5 : 1))
        rc = fesla_fail(e, FESLA_E_PROTOCOL, "%s: mode?: the mode did not take (got \"%s\")", c->desc, m);
    if (!rc) {
        char msg[200];
        snprintf(msg, sizeof msg, "%s, %s mode", id, c->o.external ? "external gate" : "manual");
        say(c, FESLA_LOG_INFO, msg);
    }
    return rc;
}

static int sc10_create(const struct fesla_host *host, const char *name, const struct fesla_options *opts,
                       void **out, struct fesla_derr *e)
{
    struct sc10_opts o;
    memset(&o, 0, sizeof o);
    int rc = fesla_options_parse(sc10_spec, opts, &o, name, e);
    if (rc)
        return rc;
    if (!o.device[0])
        return fesla_fail(e, FESLA_E_INVALID, "%s: device: needed (got nothing)", name);
    struct sc10 *c = calloc(1, sizeof *c);
    if (!c)
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory", name);
    c->host = host;
    c->o = o;
    snprintf(c->name, sizeof c->name, "%s", name);
    snprintf(c->desc, sizeof c->desc, "%s: %s", name, o.device);
    c->default_lease_ns = o.lease_ms * 1000000;
    c->fd = fesla_serial_open(o.device, (int)o.baud, c->desc, e);
    if (c->fd < 0) {
        free(c);
        return e->code;
    }
    portlock_init(&c->pl, close_locked, c);
    portlock_lock(&c->pl);
    rc = sc10_start(c, e);
    portlock_unlock(&c->pl);
    if (!rc && deadman_start(&c->dm, sc10_expire, c))
        rc = fesla_fail(e, FESLA_E_NOMEM, "%s: cannot start the dead-man thread", name);
    if (rc) {
        portlock_destroy(&c->pl);
        close(c->fd);
        free(c);
        return rc;
    }
    c->base.ops = &sc10_ops;
    *out = c;
    return FESLA_OK;
}

static const struct fesla_factory sc10_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_SHUTTER,
    .description = "Thorlabs SC10 shutter controller on RS-232 (manual or external gate mode)",
    .options = sc10_spec,
    .create = sc10_create,
};

static const struct fesla_factory *const factories[] = {&sc10_factory};

static const struct fesla_module module = {
    .abi_version = FESLA_DRIVER_ABI_VERSION,
    .size = sizeof(struct fesla_module),
    .name = "sc10",
    .description = "Thorlabs SC10 shutter controllers",
    .nfactories = 1,
    .factories = factories,
};

__attribute__((visibility("default"))) const struct fesla_module *fesla_driver_entry(void)
{
    return &module;
}
