/* fuzz-sc10 — libFuzzer target: the Thorlabs SC10 protocol parser (drivers/sc10/sc10.c), on a
 * controller that answers anything.
 *
 * The input's first byte picks the mode (manual or external gate), the size of each read and
 * what silence is (the port lost, or failing); the rest is the controller's answers, one per
 * command, separated by NUL bytes, each heard only after its command was written (a command's
 * answer that runs out is silence at once: no input waits for a timeout). Each input creates the shutter (id?, ens?, ens, mode=, mode?), then
 * opens, renews, reads the status, closes and makes it safe. The serial port is replaced by
 * the input (sc10.c is compiled into this file). Checked besides the sanitizers: the driver
 * never believes the shutter enabled after a close that succeeded.
 */
#include "../../drivers/sc10/sc10.c"

#include <errno.h>
#include <fcntl.h>
#include <stdint.h>

static struct {
    const uint8_t *p, *end;        /* answers not yet unlocked */
    const uint8_t *seg, *seg_end;  /* the current answer's unread bytes */
    size_t chunk;
    int fail_code;
} in;

int fesla_serial_open(const char *id, int baud, const char *desc, struct fesla_derr *e)
{
    (void)id, (void)baud, (void)desc, (void)e;
    return open("/dev/null", O_RDWR | O_CLOEXEC);
}

int fesla_fd_write(int fd, const void *buf, size_t n, int timeout_ms, const char *desc,
                   struct fesla_derr *e)
{
    (void)fd, (void)buf, (void)n, (void)timeout_ms, (void)desc, (void)e;
    const uint8_t *nul = memchr(in.p, 0, (size_t)(in.end - in.p));
    in.seg = in.p;
    in.seg_end = nul ? nul : in.end;
    in.p = nul ? nul + 1 : in.end;
    return FESLA_OK;
}

int fesla_fd_read(int fd, void *buf, size_t max, int timeout_ms, const char *desc,
                  struct fesla_derr *e)
{
    (void)fd, (void)desc;
    size_t left = (size_t)(in.seg_end - in.seg);
    if (timeout_ms == 0 && !left) /* the drain before a command hears only late bytes */
        return 0;
    if (!left)
        return fesla_fail(e, in.fail_code, "fuzz: no more answer"), -1;
    size_t k = left < max ? left : max;
    if (k > in.chunk)
        k = in.chunk;
    memcpy(buf, in.seg, k);
    in.seg += k;
    return (int)k;
}

int fesla_errno_status(int err) { return err == EIO ? FESLA_E_LOST : FESLA_E_IO; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    in.chunk = 1 + data[0] % 31;
    in.fail_code = data[0] & 0x80 ? FESLA_E_LOST : FESLA_E_IO;
    in.p = data + 1, in.end = data + size;
    in.seg = in.seg_end = in.p;
    struct fesla_option o[] = {{"device", "/dev/fuzz"},
                               {"external", data[0] & 0x40 ? "true" : "false"},
                               {"lease_ms", "0"}};
    struct fesla_options opts = {3, o};
    void *dev = NULL;
    struct fesla_derr e;
    if (sc10_create(NULL, "shutter", &opts, &dev, &e) != FESLA_OK) {
        if (getenv("FUZZ_VERBOSE")) /* why a seed stops where it does */
            fprintf(stderr, "sc10_create: %s\n", e.message);
        return 0;
    }
    struct fesla_shutter *s = dev;
    struct fesla_shutter_status st;
    s->ops->open(s, data[0] & 0x20 ? 50 : 0, &e);
    s->ops->renew(s, &e);
    s->ops->status(s, &st, &e);
    int rc = s->ops->close(s, &e);
    if (rc == FESLA_OK && SC(s)->enabled)
        __builtin_trap(); /* closed, yet taken for enabled */
    if (getenv("FUZZ_VERBOSE"))
        fprintf(stderr, "close: %s\n", rc ? e.message : "ok");
    s->ops->status(s, &st, &e);
    s->ops->destroy(s);
    return 0;
}
