/* fuzz-sc10 — libFuzzer target: the Thorlabs SC10 protocol parser (drivers/sc10/sc10.c), on a
 * controller that answers anything.
 *
 * The input's first byte picks the mode (manual or external gate), the size of each read and
 * what happens when the input runs out (the port is lost, or fails); the rest is everything
 * the controller sends. Each input creates the shutter (id?, ens?, ens, mode=, mode?), then
 * opens, renews, reads the status, closes and makes it safe. The serial port is replaced by
 * the input (sc10.c is compiled into this file). Checked besides the sanitizers: the driver
 * never believes the shutter enabled after a close that succeeded.
 */
#include "../../drivers/sc10/sc10.c"

#include <errno.h>
#include <fcntl.h>
#include <stdint.h>

static struct {
    const uint8_t *p;
    size_t n, chunk;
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
    return FESLA_OK;
}

int fesla_fd_read(int fd, void *buf, size_t max, int timeout_ms, const char *desc,
                  struct fesla_derr *e)
{
    (void)fd, (void)desc;
    if (timeout_ms == 0) /* the drain before a command: the controller never speaks unasked */
        return 0;
    if (!in.n)
        return fesla_fail(e, in.fail_code, "fuzz: the input ran out"), -1;
    size_t k = in.n < max ? in.n : max;
    if (k > in.chunk)
        k = in.chunk;
    memcpy(buf, in.p, k);
    in.p += k, in.n -= k;
    return (int)k;
}

int fesla_errno_status(int err) { return err == EIO ? FESLA_E_LOST : FESLA_E_IO; }

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    if (size < 1)
        return 0;
    in.chunk = 1 + data[0] % 31;
    in.fail_code = data[0] & 0x80 ? FESLA_E_LOST : FESLA_E_IO;
    in.p = data + 1, in.n = size - 1;
    struct fesla_option o[] = {{"device", "/dev/fuzz"},
                               {"external", data[0] & 0x40 ? "true" : "false"},
                               {"lease_ms", "0"}};
    struct fesla_options opts = {3, o};
    void *dev = NULL;
    struct fesla_derr e;
    if (sc10_create(NULL, "shutter", &opts, &dev, &e) != FESLA_OK)
        return 0;
    struct fesla_shutter *s = dev;
    struct fesla_shutter_status st;
    s->ops->open(s, data[0] & 0x20 ? 50 : 0, &e);
    s->ops->renew(s, &e);
    s->ops->status(s, &st, &e);
    if (s->ops->close(s, &e) == FESLA_OK && SC(s)->enabled)
        __builtin_trap(); /* closed, yet taken for enabled */
    s->ops->status(s, &st, &e);
    s->ops->destroy(s);
    return 0;
}
