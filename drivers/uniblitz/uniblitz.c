/* uniblitz.c — the uniblitz module: a Vincent Associates Uniblitz VMM-D1 or VMM-D3 shutter
 * driver on RS-232.
 *
 * The protocol is one binary byte per command, 9600 8N1, no terminator and no reply: byte =
 * base + offset, base 64 ('@') for every unit on the line or 128 + 16·address for one. VMM-D3:
 * channel 1 open +0 close +1, channel 2 +2/+3, channel 3 +4/+5, all channels +6/+7. VMM-D1:
 * A open +0 close +1, B +4/+5. Because the controller never answers, nothing it does can be
 * read back: the blade's state is the last command plus the configured open and close times,
 * and the only failure this driver can see is the port itself going away (an adapter
 * unplugged: hang-up, EIO), which it reports as FESLA_E_LOST. It cannot tell a controller that
 * is switched off; an interlock or a photodiode on the beam path is the way to know.
 *
 * The VMM has no watchdog, so the lease is a software dead-man (drivers/deadman.c): a thread
 * of this module that sends the close byte when a lease runs out without a renew, whatever
 * the daemon's own threads are doing.
 */
#include "deadman.h"
#include "portlock.h"
#include "fesla-driver-util.h"
#include "serial.h"

#include <errno.h>
#include <poll.h>
#include <pthread.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

struct ub_opts {
    char device[FESLA_OPT_STRLEN];
    int64_t baud;
    int model; /* 0 d1, 1 d3 */
    int64_t address;
    int64_t channel;
    double open_delay_s, close_delay_s;
    int64_t lease_ms;
    int64_t timeout_ms;
};

static const char *const models[] = {"vmm-d1", "vmm-d3", NULL};

static const struct fesla_option_spec ub_spec[] = {
    {"device", FESLA_OPT_STRING, offsetof(struct ub_opts, device), "", 0, 0, NULL,
     "the serial port (e.g. /dev/fesla/shutter)"},
    {"baud", FESLA_OPT_INT, offsetof(struct ub_opts, baud), "9600", 1200, 115200, NULL,
     "the rate (the VMM speaks 9600)"},
    {"model", FESLA_OPT_ENUM, offsetof(struct ub_opts, model), "vmm-d3", 0, 0, models,
     "the controller"},
    {"address", FESLA_OPT_INT, offsetof(struct ub_opts, address), "-1", -1, 7, NULL,
     "the unit's address 0..7 (-1: every unit on the line)"},
    {"channel", FESLA_OPT_INT, offsetof(struct ub_opts, channel), "1", 0, 3, NULL,
     "vmm-d3: channel 1..3 or 0 for all; vmm-d1: 1 (A) or 2 (B)"},
    {"open_delay_s", FESLA_OPT_DOUBLE, offsetof(struct ub_opts, open_delay_s), "0.003", 0, 1,
     NULL, "from the command to a fully open blade (the shutter's data sheet)"},
    {"close_delay_s", FESLA_OPT_DOUBLE, offsetof(struct ub_opts, close_delay_s), "0.003", 0, 1,
     NULL, "from the command to a fully closed blade"},
    {"lease_ms", FESLA_OPT_INT, offsetof(struct ub_opts, lease_ms), "500", 0, 600000, NULL,
     "software dead-man: closes this long after the last open/renew (0: no lease)"},
    {"timeout_ms", FESLA_OPT_INT, offsetof(struct ub_opts, timeout_ms), "200", 10, 10000, NULL,
     "how long a byte may take to leave"},
    {NULL, 0, 0, NULL, 0, 0, NULL, NULL},
};

struct ub {
    struct fesla_shutter base;
    const struct fesla_host *host;
    char name[64], desc[FESLA_OPT_STRLEN + 32];
    struct ub_opts o;
    int fd;
    uint8_t open_byte, close_byte;
    int64_t lease_ns;     /* the lease of the last open (renew extends by it) */
    int64_t default_lease_ns;
    struct deadman dm;
    struct portlock pl;   /* the port and the state below */
    int commanded;        /* last command sent: open */
    int64_t changed_ns;   /* when that byte had left (CLOCK_MONOTONIC) */
    int lost;             /* FESLA_OK or the port's failure */
    char lost_msg[256];
    int64_t retry_ns;     /* the last try to open a lost port again */
};

#define UB(s) ((struct ub *)(s))

static void say(struct ub *u, int level, const char *msg)
{
    if (u->host && u->host->log)
        u->host->log(u->host->data, level, u->name, msg);
}

/* Send one command byte; mu held. The blade starts moving once the byte's ten bits are out. */
static int send_byte(struct ub *u, uint8_t b, int open, struct fesla_derr *e)
{
    struct fesla_derr le;
    int rc = fesla_fd_write(u->fd, &b, 1, (int)u->o.timeout_ms, u->desc, &le);
    if (rc) {
        u->lost = rc;
        snprintf(u->lost_msg, sizeof u->lost_msg, "%s", le.message);
        return fesla_fail(e, rc, "%s", le.message);
    }
    u->commanded = open;
    u->changed_ns = fesla_now_ns() + (int64_t)(10e9 / (double)u->o.baud);
    return FESLA_OK;
}

/* The port's own news: a hang-up or an error means the adapter or the cable is gone. Bytes the
 * controller should never send are read and dropped. */
static int port_check(struct ub *u, struct fesla_derr *e)
{
    if (u->lost)
        return fesla_fail(e, u->lost, "%s", u->lost_msg);
    struct pollfd pf = {u->fd, POLLIN, 0};
    if (poll(&pf, 1, 0) > 0) {
        char junk[64];
        ssize_t r = (pf.revents & POLLIN) ? read(u->fd, junk, sizeof junk) : 0;
        if ((pf.revents & (POLLHUP | POLLERR | POLLNVAL)) || r == 0 || (r < 0 && fesla_errno_status(errno) == FESLA_E_LOST)) {
            u->lost = FESLA_E_LOST;
            snprintf(u->lost_msg, sizeof u->lost_msg, "%s: the port is gone", u->desc);
            return fesla_fail(e, u->lost, "%s", u->lost_msg);
        }
    }
    return FESLA_OK;
}

/* A lost port may come back: the adapter plugged in again gets the same name from udev. Try to
 * open it at most twice a second; once it opens, the first thing it hears is a close. mu held. */
static void try_reconnect(struct ub *u)
{
    int64_t now = fesla_now_ns();
    if (!u->lost || now - u->retry_ns < 500000000)
        return;
    u->retry_ns = now;
    struct fesla_derr le;
    int fd = fesla_serial_open(u->o.device, (int)u->o.baud, u->desc, &le);
    if (fd < 0)
        return;
    close(u->fd);
    u->fd = fd;
    u->lost = FESLA_OK;
    if (send_byte(u, u->close_byte, 0, &le) == FESLA_OK)
        say(u, FESLA_LOG_INFO, "the port is back: closed");
}

static void ub_expire(void *arg)
{
    struct ub *u = arg;
    portlock_lock(&u->pl);
    int64_t end = deadman_end(&u->dm);
    if (u->commanded && !(end && end > fesla_now_ns())) { /* not renewed meanwhile */
        struct fesla_derr e;
        if (send_byte(u, u->close_byte, 0, &e))
            say(u, FESLA_LOG_ERROR, e.message);
        else
            say(u, FESLA_LOG_WARN, "lease expired: closed");
    }
    portlock_unlock(&u->pl);
}

/* safe()'s close, on whichever thread holds the port (portlock.h). Always sent, even when
 * the last command was a close: closing twice costs nothing. */
static void close_locked(void *arg)
{
    struct ub *u = arg;
    struct fesla_derr e;
    if (send_byte(u, u->close_byte, 0, &e))
        say(u, FESLA_LOG_ERROR, e.message);
}

/* Never waits for a call in progress: that call's thread closes it on its way out. */
static void ub_safe(struct fesla_shutter *s)
{
    struct ub *u = UB(s);
    deadman_disarm(&u->dm);
    portlock_safe(&u->pl);
}

static void ub_destroy(struct fesla_shutter *s)
{
    struct ub *u = UB(s);
    ub_safe(s);
    deadman_stop(&u->dm);
    close(u->fd);
    portlock_destroy(&u->pl);
    free(u);
}

static int ub_open(struct fesla_shutter *s, int lease_ms, struct fesla_derr *e)
{
    struct ub *u = UB(s);
    if (lease_ms < 0)
        return fesla_fail(e, FESLA_E_INVALID, "%s: open: lease_ms must be >= 0 (got %d)", u->name,
                          lease_ms);
    int64_t lease = lease_ms ? (int64_t)lease_ms * 1000000 : u->default_lease_ns;
    portlock_lock(&u->pl);
    u->lease_ns = lease;
    int rc = port_check(u, e);
    if (!rc) {
        if (lease) /* armed before the byte leaves: no open shutter without a lease */
            deadman_arm(&u->dm, lease);
        rc = send_byte(u, u->open_byte, 1, e);
        if (rc || !lease)
            deadman_disarm(&u->dm);
    }
    portlock_unlock(&u->pl);
    return rc;
}

static int ub_renew(struct fesla_shutter *s, struct fesla_derr *e)
{
    struct ub *u = UB(s);
    portlock_lock(&u->pl);
    int rc = port_check(u, e);
    if (!rc && !u->commanded)
        rc = fesla_fail(e, FESLA_E_STATE, "%s: renew: the shutter is not open (lease expired?)", u->name);
    else if (!rc && deadman_end(&u->dm))
        deadman_arm(&u->dm, u->lease_ns);
    portlock_unlock(&u->pl);
    return rc;
}

static int ub_close(struct fesla_shutter *s, struct fesla_derr *e)
{
    struct ub *u = UB(s);
    deadman_disarm(&u->dm);
    portlock_lock(&u->pl);
    int rc = send_byte(u, u->close_byte, 0, e);
    portlock_unlock(&u->pl);
    return rc;
}

static int ub_status(struct fesla_shutter *s, struct fesla_shutter_status *o, struct fesla_derr *e)
{
    struct ub *u = UB(s);
    memset(o, 0, sizeof *o);
    portlock_lock(&u->pl);
    try_reconnect(u);
    int rc = port_check(u, e);
    int64_t since = fesla_now_ns() - u->changed_ns;
    o->commanded_open = u->commanded;
    if (u->commanded)
        o->state = since < (int64_t)(u->o.open_delay_s * 1e9) ? FESLA_SHUTTER_OPENING : FESLA_SHUTTER_OPEN;
    else
        o->state = since < (int64_t)(u->o.close_delay_s * 1e9) ? FESLA_SHUTTER_CLOSING : FESLA_SHUTTER_CLOSED;
    o->lease_end_ns = u->commanded ? deadman_end(&u->dm) : 0;
    o->open_delay_s = u->o.open_delay_s;
    o->close_delay_s = u->o.close_delay_s;
    portlock_unlock(&u->pl);
    return rc;
}

static const struct fesla_shutter_ops ub_ops = {
    .version = FESLA_SHUTTER_OPS_VERSION,
    .destroy = ub_destroy,
    .safe = ub_safe,
    .open = ub_open,
    .renew = ub_renew,
    .close = ub_close,
    .status = ub_status,
};

static int ub_create(const struct fesla_host *host, const char *name, const struct fesla_options *opts,
                     void **out, struct fesla_derr *e)
{
    struct ub_opts o;
    memset(&o, 0, sizeof o);
    int rc = fesla_options_parse(ub_spec, opts, &o, name, e);
    if (rc)
        return rc;
    if (!o.device[0])
        return fesla_fail(e, FESLA_E_INVALID, "%s: device: needed (got nothing)", name);
    if (o.model == 0 && o.channel != 1 && o.channel != 2)
        return fesla_fail(e, FESLA_E_INVALID, "%s: channel: a vmm-d1 has 1 (A) and 2 (B) (got %lld)",
                          name, (long long)o.channel);
    struct ub *u = calloc(1, sizeof *u);
    if (!u)
        return fesla_fail(e, FESLA_E_NOMEM, "%s: out of memory", name);
    u->host = host;
    u->o = o;
    snprintf(u->name, sizeof u->name, "%s", name);
    snprintf(u->desc, sizeof u->desc, "%s: %s", name, o.device);
    u->fd = fesla_serial_open(o.device, (int)o.baud, u->desc, e);
    if (u->fd < 0) {
        free(u);
        return e->code;
    }
    int base = o.address < 0 ? 64 : 128 + 16 * (int)o.address;
    int off = o.model == 1 ? (o.channel ? 2 * ((int)o.channel - 1) : 6) : 4 * ((int)o.channel - 1);
    u->open_byte = (uint8_t)(base + off);
    u->close_byte = (uint8_t)(base + off + 1);
    u->default_lease_ns = o.lease_ms * 1000000;
    portlock_init(&u->pl, close_locked, u);
    if (deadman_start(&u->dm, ub_expire, u)) {
        portlock_destroy(&u->pl);
        close(u->fd);
        free(u);
        return fesla_fail(e, FESLA_E_NOMEM, "%s: cannot start the dead-man thread", name);
    }
    u->base.ops = &ub_ops;
    portlock_lock(&u->pl);
    rc = send_byte(u, u->close_byte, 0, e); /* whatever it was doing before, it starts closed */
    portlock_unlock(&u->pl);
    if (rc) {
        deadman_stop(&u->dm);
        portlock_destroy(&u->pl);
        close(u->fd);
        free(u);
        return rc;
    }
    *out = u;
    return FESLA_OK;
}

static const struct fesla_factory ub_factory = {
    .version = FESLA_FACTORY_VERSION,
    .kind = FESLA_KIND_SHUTTER,
    .description = "Uniblitz VMM-D1/D3 shutter controller on RS-232 (one byte per command, no reply)",
    .options = ub_spec,
    .create = ub_create,
};

static const struct fesla_factory *const factories[] = {&ub_factory};

static const struct fesla_module module = {
    .abi_version = FESLA_DRIVER_ABI_VERSION,
    .size = sizeof(struct fesla_module),
    .name = "uniblitz",
    .description = "Uniblitz VMM-D1/D3 shutter controllers",
    .nfactories = 1,
    .factories = factories,
};

__attribute__((visibility("default"))) const struct fesla_module *fesla_driver_entry(void)
{
    return &module;
}
