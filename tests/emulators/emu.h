/* emu.h — what the wire-level emulators share: the clock, a raw pseudo-terminal to serve on,
 * and writes that finish. Header-only: each emulator is one program. */
#ifndef FESLA_EMU_H
#define FESLA_EMU_H

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static inline int64_t emu_now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

/* A raw pty master; prints "PTY /dev/pts/N" for whoever started us. -1 on failure. */
static inline int emu_open_pty(void)
{
    int fd = posix_openpt(O_RDWR | O_NOCTTY);
    if (fd < 0 || grantpt(fd) || unlockpt(fd))
        return -1;
    struct termios tio;
    tcgetattr(fd, &tio);
    cfmakeraw(&tio);
    tcsetattr(fd, TCSANOW, &tio);
    setvbuf(stdout, NULL, _IOLBF, 0);
    printf("PTY %s\n", ptsname(fd));
    return fd;
}

static inline void emu_write_all(int fd, const void *buf, size_t n)
{
    const char *p = buf;
    while (n > 0) {
        ssize_t w = write(fd, p, n);
        if (w <= 0) {
            if (errno == EAGAIN || errno == EINTR) {
                struct pollfd pf = {fd, POLLOUT, 0};
                poll(&pf, 1, 100);
                continue;
            }
            return;
        }
        p += w, n -= (size_t)w;
    }
}

/* Read what has come, waiting up to timeout_ms: bytes, 0 (nothing yet: also a pty whose other
 * end is not open yet), -1 when the peer has gone. */
static inline ssize_t emu_read(int fd, void *buf, size_t max, int timeout_ms)
{
    struct pollfd pf = {fd, POLLIN, 0};
    if (poll(&pf, 1, timeout_ms) <= 0)
        return 0;
    ssize_t got = read(fd, buf, max);
    if (got < 0 && (errno == EAGAIN || errno == EINTR))
        return 0;
    if (got < 0 && errno == EIO) { /* a pty with nobody on the other end (yet, or any more) */
        usleep(10000);
        return 0;
    }
    return got <= 0 ? -1 : got;
}

#endif
