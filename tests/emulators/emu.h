/* emu.h — what the wire-level emulators share: the clock, a raw pseudo-terminal to serve on,
 * writes that finish, and line noise to inject. Header-only: each emulator is one program. */
#ifndef FESLA_EMU_H
#define FESLA_EMU_H

#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

static inline int64_t emu_now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

/* SIGUSR1 hangs the emulator up (an unplugged adapter) at a moment the test chooses, instead
 * of a time after its start that a busy machine may not keep. The serve loops check it. */
static volatile sig_atomic_t emu_hang_up;

static void emu_on_usr1(int sig)
{
    (void)sig;
    emu_hang_up = 1;
}

static inline void emu_hang_up_on_signal(void)
{
    struct sigaction sa;
    memset(&sa, 0, sizeof sa);
    sa.sa_handler = emu_on_usr1;
    sigaction(SIGUSR1, &sa, NULL);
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

/* --noise SEED P: a device on a bad cable. Each reply is, with probability P, replaced by one
 * of the ways replies go wrong: random bytes of any length (terminators and NULs included),
 * the reply cut short, or the reply sent twice. xorshift from SEED, so a failure reproduces. */
struct emu_noise {
    double p;
    uint64_t state;
};

static inline void emu_noise_init(struct emu_noise *z, const char *seed, const char *p)
{
    z->state = strtoull(seed, NULL, 10) * 0x9e3779b97f4a7c15ull + 1;
    z->p = atof(p);
}

static inline uint64_t emu_noise_next(struct emu_noise *z)
{
    z->state ^= z->state << 13, z->state ^= z->state >> 7, z->state ^= z->state << 17;
    return z->state;
}

static inline void emu_noise_apply(struct emu_noise *z, char *out, size_t *n, size_t cap)
{
    if (!(z->p > 0) || (double)(emu_noise_next(z) % 1000000) >= z->p * 1e6)
        return;
    switch (emu_noise_next(z) % 3) {
    case 0: {
        size_t k = emu_noise_next(z) % 600;
        for (size_t i = 0; i < k && i < cap; i++) {
            uint64_t r = emu_noise_next(z);
            out[i] = r % 5 == 0 ? '\n' : r % 6 == 0 ? '\r' : r % 7 == 0 ? ' ' : (char)(r >> 8);
        }
        *n = k < cap ? k : cap;
        break;
    }
    case 1:
        *n = *n ? emu_noise_next(z) % *n : 0;
        break;
    default:
        if (*n <= cap / 2) {
            memcpy(out + *n, out, *n);
            *n *= 2;
        }
    }
}

#endif
