/* link.h — the byte pipes a GCS controller is reached through, one backend per file:
 * link_tcp.c (TCP port 50000), link_serial.c (RS-232 through termios), link_usb.c (PI's
 * raw USB bulk endpoints through libusb, with hotplug). Above this line nobody knows which. */
#ifndef PI_GCS_LINK_H
#define PI_GCS_LINK_H

#include "fesla-driver.h"

#include <stddef.h>

struct gcs_link;

struct gcs_link_ops {
    /* Write all of buf within timeout_ms. */
    int (*write)(struct gcs_link *l, const void *buf, size_t n, int timeout_ms, struct fesla_derr *e);
    /* Read what there is (at most max), waiting up to timeout_ms for the first byte: the number
     * of bytes, 0 on timeout, or -1 with e set (FESLA_E_LOST when the device went away). */
    int (*read)(struct gcs_link *l, void *buf, size_t max, int timeout_ms, struct fesla_derr *e);
    void (*close)(struct gcs_link *l);
};

struct gcs_link {
    const struct gcs_link_ops *ops;
    char desc[160]; /* "tcp 127.0.0.1:50000", "serial /dev/ttyUSB0 115200", "usb 1a72:... SN" */
};

struct gcs_link *gcs_tcp_open(const char *host, int port, int timeout_ms, struct fesla_derr *e);
struct gcs_link *gcs_serial_open(const char *path, int baud, struct fesla_derr *e);
struct gcs_link *gcs_usb_open(const char *serial, struct fesla_derr *e);

#endif
