/* fuzz-uniblitz — libFuzzer target: the Uniblitz VMM-D1/D3 driver (drivers/uniblitz/), whose
 * protocol has no replies: what there is to parse is its configuration (model, address,
 * channel, lease) and the port's own news (bytes the controller should never send, a
 * hang-up).
 *
 * The input is lines "key=value" up to an empty line, then one operation per byte: open,
 * renew, close, status, safe, junk on the port, a hang-up. The port is one end of a
 * socketpair (uniblitz.c is compiled into this file; writes are recorded). Checked besides the
 * sanitizers: every byte the driver sends is its open or its close byte, and after a close or
 * safe() that the driver did not report failed, the last byte on the wire is the close byte.
 */
#include "../../drivers/uniblitz/uniblitz.c"

#include <stdint.h>
#include <sys/socket.h>

static int peer = -1;
static uint8_t last_sent;
static int sent_any;

int fesla_serial_open(const char *id, int baud, const char *desc, struct fesla_derr *e)
{
    (void)id, (void)baud, (void)desc;
    int sv[2];
    if (socketpair(AF_UNIX, SOCK_STREAM | SOCK_CLOEXEC, 0, sv))
        return fesla_fail(e, FESLA_E_LOST, "socketpair"), -1;
    if (peer >= 0)
        close(peer);
    peer = sv[1];
    return sv[0];
}

int fesla_fd_write(int fd, const void *buf, size_t n, int timeout_ms, const char *desc,
                   struct fesla_derr *e)
{
    (void)fd, (void)timeout_ms;
    if (peer < 0)
        return fesla_fail(e, FESLA_E_LOST, "%s: hung up", desc);
    if (n)
        last_sent = ((const uint8_t *)buf)[n - 1], sent_any = 1;
    return FESLA_OK;
}

int fesla_errno_status(int err) { return err == EIO ? FESLA_E_LOST : FESLA_E_IO; }

/* "key=value" lines into options (pointing into keys/vals). */
static size_t options(const uint8_t **p, const uint8_t *end, struct fesla_option *o, size_t max,
                      char store[][2][128])
{
    size_t n = 0;
    while (*p < end && n < max) {
        const uint8_t *nl = memchr(*p, '\n', (size_t)(end - *p));
        const uint8_t *le = nl ? nl : end;
        if (le == *p) { /* the empty line */
            *p = le + 1;
            break;
        }
        const uint8_t *eq = memchr(*p, '=', (size_t)(le - *p));
        if (eq) {
            snprintf(store[n][0], 128, "%.*s", (int)(eq - *p), (const char *)*p);
            snprintf(store[n][1], 128, "%.*s", (int)(le - eq - 1), (const char *)eq + 1);
            o[n].key = store[n][0], o[n].value = store[n][1];
            n++;
        }
        *p = nl ? nl + 1 : end;
    }
    return n;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    const uint8_t *p = data, *end = data + size;
    static char store[8][2][128];
    struct fesla_option o[9] = {{"device", "/dev/fuzz"}};
    size_t n = 1 + options(&p, end, o + 1, 8, store);
    struct fesla_options opts = {n, o};
    void *dev = NULL;
    struct fesla_derr e;
    sent_any = 0;
    if (ub_create(NULL, "shutter", &opts, &dev, &e) != FESLA_OK)
        return 0;
    struct ub *u = dev;
    struct fesla_shutter *s = dev;
    struct fesla_shutter_status st;
    for (; p < end; p++) {
        int rc = -1;
        switch (*p % 8) {
        case 0: s->ops->open(s, *p >> 3, &e); break;
        case 1: s->ops->renew(s, &e); break;
        case 2: rc = s->ops->close(s, &e); break;
        case 3: s->ops->status(s, &st, &e); break;
        case 4: s->ops->safe(s); rc = u->lost; break;
        case 5: if (peer >= 0) (void)!write(peer, p, 1); break; /* a byte it should not send */
        case 6: if (peer >= 0) close(peer), peer = -1; break;   /* the adapter is unplugged */
        default: break;
        }
        if (sent_any && last_sent != u->open_byte && last_sent != u->close_byte)
            __builtin_trap(); /* a byte that is neither */
        if (rc == FESLA_OK && last_sent != u->close_byte)
            __builtin_trap(); /* closed, but the last byte out was not a close */
    }
    s->ops->destroy(s);
    if (peer >= 0)
        close(peer), peer = -1;
    return 0;
}
