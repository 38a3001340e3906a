/* serial.c — raw serial ports through termios, and timed I/O on them and on sockets.
 *
 * Not libserialport: it finds ports through sysfs, so it cannot open a pseudo-terminal, and the
 * wire-level emulators the tests put behind the real code paths are pseudo-terminals. termios
 * is all these devices need, USB-serial adapters included. A port that disappears (an adapter
 * unplugged, the far end of a pty closed) reads as end-of-file, POLLHUP or EIO: FESLA_E_LOST,
 * which the daemon turns into a fault with the beam made safe.
 */
#include "serial.h"

#include "fesla-driver-util.h"

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <string.h>
#include <sys/socket.h>
#include <termios.h>
#include <unistd.h>

int fesla_errno_status(int err)
{
    return err == EPIPE || err == ECONNRESET || err == EIO || err == ENXIO || err == ENODEV ||
                   err == EBADF || err == ENOTCONN
               ? FESLA_E_LOST
               : FESLA_E_IO;
}

static speed_t speed_of(int baud)
{
    static const struct {
        int baud;
        speed_t s;
    } T[] = {{1200, B1200},     {2400, B2400},     {4800, B4800},     {9600, B9600},
             {19200, B19200},   {38400, B38400},   {57600, B57600},   {115200, B115200},
             {230400, B230400}, {460800, B460800}, {921600, B921600}};
    for (size_t i = 0; i < sizeof T / sizeof T[0]; i++)
        if (T[i].baud == baud)
            return T[i].s;
    return 0;
}

int fesla_serial_open(const char *path, int baud, const char *desc, struct fesla_derr *e)
{
    speed_t sp = speed_of(baud);
    if (!sp)
        return fesla_fail(e, FESLA_E_INVALID, "%s: baud: not a standard rate (got %d)", desc, baud), -1;
    int fd = open(path, O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0)
        return fesla_fail(e, errno == ENOENT ? FESLA_E_LOST : FESLA_E_IO, "%s: open %s: %s", desc,
                          path, strerror(errno)), -1;
    struct termios t;
    if (tcgetattr(fd, &t)) {
        fesla_fail(e, FESLA_E_INVALID, "%s: %s is not a serial port: %s", desc, path, strerror(errno));
        close(fd);
        return -1;
    }
    cfmakeraw(&t);
    t.c_cflag |= CLOCAL | CREAD;
    t.c_cflag &= ~(CSTOPB | PARENB | CRTSCTS);
    t.c_iflag &= ~(IXON | IXOFF | IXANY);
    t.c_cc[VMIN] = 0;
    t.c_cc[VTIME] = 0;
    cfsetispeed(&t, sp);
    cfsetospeed(&t, sp);
    if (tcsetattr(fd, TCSANOW, &t)) {
        fesla_fail(e, FESLA_E_IO, "%s: configure 8N1: %s", desc, strerror(errno));
        close(fd);
        return -1;
    }
    tcflush(fd, TCIOFLUSH); /* whatever a previous owner left in the buffers is not ours */
    return fd;
}

int fesla_fd_write(int fd, const void *buf, size_t n, int timeout_ms, const char *desc,
                   struct fesla_derr *e)
{
    const char *p = buf;
    while (n > 0) {
        struct pollfd pf = {fd, POLLOUT, 0};
        int r = poll(&pf, 1, timeout_ms);
        if (r == 0)
            return fesla_fail(e, FESLA_E_TIMEOUT, "%s: cannot write for %d ms", desc, timeout_ms);
        if (r > 0 && (pf.revents & (POLLHUP | POLLERR | POLLNVAL)))
            return fesla_fail(e, FESLA_E_LOST, "%s: the port is gone", desc);
        ssize_t w = r > 0 ? send(fd, p, n, MSG_NOSIGNAL) : -1;
        if (w < 0 && errno == ENOTSOCK)
            w = write(fd, p, n);
        if (w < 0) {
            if (errno == EINTR || errno == EAGAIN)
                continue;
            return fesla_fail(e, fesla_errno_status(errno), "%s: write: %s", desc, strerror(errno));
        }
        p += w, n -= (size_t)w;
    }
    return FESLA_OK;
}

int fesla_fd_read(int fd, void *buf, size_t max, int timeout_ms, const char *desc,
                  struct fesla_derr *e)
{
    struct pollfd pf = {fd, POLLIN, 0};
    int r = poll(&pf, 1, timeout_ms);
    if (r == 0)
        return 0;
    ssize_t got = r > 0 ? read(fd, buf, max) : -1;
    if (got > 0)
        return (int)got;
    if (got == 0 || (pf.revents & (POLLHUP | POLLNVAL)))
        return fesla_fail(e, FESLA_E_LOST, "%s: the port is gone", desc), -1;
    if (errno == EINTR || errno == EAGAIN)
        return 0;
    return fesla_fail(e, fesla_errno_status(errno), "%s: read: %s", desc, strerror(errno)), -1;
}
