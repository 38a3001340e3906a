/* link_serial.c — a GCS controller on RS-232: raw 8N1 through drivers/serial.c (termios, not
 * libserialport: see there why). */
#include "link.h"

#include "fesla-driver-util.h"
#include "serial.h"

#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

struct serial_link {
    struct gcs_link base;
    int fd;
};

static int serial_write(struct gcs_link *l, const void *buf, size_t n, int timeout_ms,
                        struct fesla_derr *e)
{
    return fesla_fd_write(((struct serial_link *)l)->fd, buf, n, timeout_ms, l->desc, e);
}

static int serial_read(struct gcs_link *l, void *buf, size_t max, int timeout_ms, struct fesla_derr *e)
{
    return fesla_fd_read(((struct serial_link *)l)->fd, buf, max, timeout_ms, l->desc, e);
}

static void serial_close(struct gcs_link *l)
{
    close(((struct serial_link *)l)->fd);
    free(l);
}

static const struct gcs_link_ops serial_ops = {serial_write, serial_read, serial_close};

struct gcs_link *gcs_serial_open(const char *path, int baud, struct fesla_derr *e)
{
    struct serial_link *s = calloc(1, sizeof *s);
    if (!s)
        return fesla_fail(e, FESLA_E_NOMEM, "serial %s: out of memory", path), NULL;
    s->base.ops = &serial_ops;
    snprintf(s->base.desc, sizeof s->base.desc, "serial %s %d", path, baud);
    s->fd = fesla_serial_open(path, baud, s->base.desc, e);
    if (s->fd < 0) {
        free(s);
        return NULL;
    }
    return &s->base;
}
