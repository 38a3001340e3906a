/* serial.h — raw 8N1 serial ports, and reads and writes with timeouts on them and on sockets
 * (drivers/serial.c): the PI controller's links and the shutter controllers share it. Not part
 * of the ABI; each module links its own copy. */
#ifndef FESLA_SERIAL_H
#define FESLA_SERIAL_H

#include "fesla-driver.h"

#include <stddef.h>
#include <stdio.h>

/* Open a port raw, 8N1, no flow control, non-blocking, at baud: the descriptor (close() it), or
 * -1 with e set (FESLA_E_LOST if no such port exists, FESLA_E_INVALID if it is no tty, baud is
 * not a standard rate or a USB identity matches several ports). id is a device path or
 * usb:VID:PID[:SERIAL]; desc names the port in messages. */
int fesla_serial_open(const char *id, int baud, const char *desc, struct fesla_derr *e);

/* The device path id names (a path is itself; usb:VID:PID[:SERIAL] is looked up). */
int fesla_serial_resolve(const char *id, char *path, size_t n, const char *desc,
                         struct fesla_derr *e);

/* One line per serial port to out: path, transport, usb:VID:PID:SERIAL (or -), manufacturer
 * and product (or the port's description), tab-separated. The number of ports, or -1. */
int fesla_serial_list(FILE *out);

/* Write all of buf to a port or socket within timeout_ms (FESLA_OK, FESLA_E_TIMEOUT,
 * FESLA_E_LOST, FESLA_E_IO); never raises SIGPIPE on a socket. */
int fesla_fd_write(int fd, const void *buf, size_t n, int timeout_ms, const char *desc,
                   struct fesla_derr *e);

/* Read what there is (at most max), waiting up to timeout_ms for the first byte: the number of
 * bytes, 0 on timeout, -1 with e set (FESLA_E_LOST when the port went away). */
int fesla_fd_read(int fd, void *buf, size_t max, int timeout_ms, const char *desc,
                  struct fesla_derr *e);

/* The status of a failed read or write: the device is gone (unplugged, closed) or failing. */
int fesla_errno_status(int err);

#endif
