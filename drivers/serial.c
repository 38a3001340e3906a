/* serial.c — serial ports (libserialport, termios for ptys), and timed I/O on them and on
 * sockets. Called from whichever driver thread owns the port; no state of its own.
 *
 * A port is named by its device path (/dev/ttyUSB0, /dev/serial/by-id/...) or by its USB
 * identity, usb:VID:PID[:SERIAL] (hex ids as lsusb prints them), which libserialport resolves
 * through sysfs: a renumbered ttyUSB is still found, and two adapters of one model are told
 * apart by their serial numbers. Real ports are opened and set to 8N1 without flow control
 * through libserialport. libserialport cannot go where sysfs has no device, and a
 * pseudo-terminal has none (sp_get_port_by_name refuses it), so ptys, which the wire-level
 * emulators behind the tests use, are opened with termios; either way the driver gets a plain
 * non-blocking descriptor, and everything after the open is the same code.
 *
 * A port that disappears (an adapter unplugged, the far end of a pty closed) reads as
 * end-of-file, POLLHUP or EIO: FESLA_E_LOST, which the daemon turns into a fault with the beam
 * made safe.
 */
#include "serial.h"

#include "fesla-driver-util.h"

#include <errno.h>
#include <fcntl.h>
#include <libserialport.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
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

/* usb:VID:PID[:SERIAL] -> 0, or -1 when the text is not one. */
static int parse_usb_id(const char *id, int *vid, int *pid, char *serial, size_t n)
{
    char *end;
    long v = strtol(id + 4, &end, 16);
    if (end == id + 4 || *end != ':' || v < 0 || v > 0xffff)
        return -1;
    const char *p0 = end + 1;
    long p = strtol(p0, &end, 16);
    if (end == p0 || (*end && *end != ':') || p < 0 || p > 0xffff)
        return -1;
    *vid = (int)v, *pid = (int)p;
    snprintf(serial, n, "%s", *end ? end + 1 : "");
    return 0;
}

int fesla_serial_resolve(const char *id, char *path, size_t n, const char *desc,
                         struct fesla_derr *e)
{
    if (strncmp(id, "usb:", 4)) {
        snprintf(path, n, "%s", id);
        return FESLA_OK;
    }
    int vid, pid;
    char want[128];
    if (parse_usb_id(id, &vid, &pid, want, sizeof want))
        return fesla_fail(e, FESLA_E_INVALID,
                          "%s: device: a USB identity is usb:VID:PID[:SERIAL] in hex (got %s)", desc, id);
    struct sp_port **list;
    if (sp_list_ports(&list) != SP_OK)
        return fesla_fail(e, FESLA_E_IO, "%s: listing serial ports: %s", desc, sp_last_error_message());
    int found = 0;
    char seen[160] = "";
    for (int i = 0; list[i]; i++) {
        int v = -1, p = -1;
        if (sp_get_port_transport(list[i]) != SP_TRANSPORT_USB ||
            sp_get_port_usb_vid_pid(list[i], &v, &p) != SP_OK || v != vid || p != pid)
            continue;
        const char *sn = sp_get_port_usb_serial(list[i]);
        snprintf(seen + strlen(seen), sizeof seen - strlen(seen), "%s%s", *seen ? ", " : "",
                 sn ? sn : "?");
        if (*want && (!sn || strcmp(sn, want)))
            continue;
        if (found++ == 0)
            snprintf(path, n, "%s", sp_get_port_name(list[i]));
    }
    sp_free_port_list(list);
    if (found == 1)
        return FESLA_OK;
    if (found > 1)
        return fesla_fail(e, FESLA_E_INVALID,
                          "%s: device: %d ports match %s (serial numbers %s): add :SERIAL", desc,
                          found, id, seen);
    return fesla_fail(e, FESLA_E_LOST, "%s: device: no serial port has USB identity %s%s%s%s", desc,
                      id, *seen ? " (that VID:PID has serial numbers " : "", seen, *seen ? ")" : "");
}

/* A real port through libserialport: 8N1, no flow control, at baud. The descriptor is a
 * duplicate, so the sp_port can be freed at once and the driver closes what it got. */
static int open_sp(struct sp_port *port, const char *path, int baud, const char *desc,
                   struct fesla_derr *e)
{
    int fd = -1, h = -1;
    if (sp_open(port, SP_MODE_READ_WRITE) != SP_OK) {
        int err = sp_last_error_code();
        fesla_fail(e, err == ENOENT || err == ENODEV || err == ENXIO ? FESLA_E_LOST : FESLA_E_IO,
                   "%s: open %s: %s", desc, path, sp_last_error_message());
        return -1;
    }
    if (sp_set_baudrate(port, baud) != SP_OK || sp_set_bits(port, 8) != SP_OK ||
        sp_set_parity(port, SP_PARITY_NONE) != SP_OK || sp_set_stopbits(port, 1) != SP_OK ||
        sp_set_flowcontrol(port, SP_FLOWCONTROL_NONE) != SP_OK)
        fesla_fail(e, FESLA_E_IO, "%s: %s: configure 8N1 at %d baud: %s", desc, path, baud,
                   sp_last_error_message());
    else if (sp_get_port_handle(port, &h) != SP_OK || (fd = fcntl(h, F_DUPFD_CLOEXEC, 0)) < 0)
        fesla_fail(e, FESLA_E_IO, "%s: %s: no descriptor: %s", desc, path, strerror(errno));
    else if (fcntl(fd, F_SETFL, fcntl(fd, F_GETFL) | O_NONBLOCK)) {
        fesla_fail(e, FESLA_E_IO, "%s: %s: non-blocking: %s", desc, path, strerror(errno));
        close(fd);
        fd = -1;
    }
    sp_close(port);
    return fd;
}

/* A pseudo-terminal (or a tty sysfs does not know) through termios. */
static int open_termios(const char *path, speed_t sp, const char *desc, struct fesla_derr *e)
{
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
    return fd;
}

int fesla_serial_open(const char *id, int baud, const char *desc, struct fesla_derr *e)
{
    speed_t sp = speed_of(baud);
    if (!sp)
        return fesla_fail(e, FESLA_E_INVALID, "%s: baud: not a standard rate (got %d)", desc, baud), -1;
    char path[4096];
    if (fesla_serial_resolve(id, path, sizeof path, desc, e))
        return -1;
    struct sp_port *port = NULL;
    int fd = sp_get_port_by_name(path, &port) == SP_OK ? open_sp(port, path, baud, desc, e)
                                                       : open_termios(path, sp, desc, e);
    sp_free_port(port);
    if (fd >= 0)
        tcflush(fd, TCIOFLUSH); /* whatever a previous owner left in the buffers is not ours */
    return fd;
}

int fesla_serial_list(FILE *out)
{
    struct sp_port **list;
    if (sp_list_ports(&list) != SP_OK) {
        fprintf(stderr, "listing serial ports: %s\n", sp_last_error_message());
        return -1;
    }
    static const char *transport[] = {"native", "usb", "bluetooth"};
    int n = 0;
    for (; list[n]; n++) {
        struct sp_port *p = list[n];
        int t = sp_get_port_transport(p), vid, pid;
        fprintf(out, "%s\t%s", sp_get_port_name(p), t >= 0 && t <= 2 ? transport[t] : "?");
        if (t == SP_TRANSPORT_USB && sp_get_port_usb_vid_pid(p, &vid, &pid) == SP_OK) {
            const char *sn = sp_get_port_usb_serial(p), *pr = sp_get_port_usb_product(p),
                       *mf = sp_get_port_usb_manufacturer(p);
            fprintf(out, "\tusb:%04x:%04x%s%s\t%s%s%s", vid, pid, sn ? ":" : "", sn ? sn : "",
                    mf ? mf : "", mf && pr ? " " : "", pr ? pr : "");
        } else {
            const char *d = sp_get_port_description(p);
            fprintf(out, "\t-\t%s", d ? d : "");
        }
        fprintf(out, "\n");
    }
    sp_free_port_list(list);
    return n;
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
