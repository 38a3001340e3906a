/* serial.h — raw 8N1 serial ports, and reads and writes with timeouts on them and on sockets
 * (drivers/serial.c): the PI controller's links and the shutter controllers share it. Not part
 * of the ABI; each module links its own copy. */
#ifndef FESLA_SERIAL_H
#define FESLA_SERIAL_H

#include "fesla-driver.h"

#include <stddef.h>

/* Open path raw, 8N1, no flow control, non-blocking, at baud: the descriptor, or -1 with e set
 * (FESLA_E_LOST if the path does not exist, FESLA_E_INVALID if it is no tty or baud is not a
 * standard rate). desc names the port in messages. */
int fesla_serial_open(const char *path, int baud, const char *desc, struct fesla_derr *e);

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
