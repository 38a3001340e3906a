/* link_tcp.c — a GCS controller on TCP (the E-727 listens on port 50000, one client at once). */
#include "link.h"

#include "fesla-driver-util.h"
#include "serial.h"

#include <errno.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

struct tcp_link {
    struct gcs_link base;
    int fd;
};

static int tcp_write(struct gcs_link *l, const void *buf, size_t n, int timeout_ms, struct fesla_derr *e)
{
    return fesla_fd_write(((struct tcp_link *)l)->fd, buf, n, timeout_ms, l->desc, e);
}

static int tcp_read(struct gcs_link *l, void *buf, size_t max, int timeout_ms, struct fesla_derr *e)
{
    return fesla_fd_read(((struct tcp_link *)l)->fd, buf, max, timeout_ms, l->desc, e);
}

static void tcp_close(struct gcs_link *l)
{
    close(((struct tcp_link *)l)->fd);
    free(l);
}

static const struct gcs_link_ops tcp_ops = {tcp_write, tcp_read, tcp_close};

struct gcs_link *gcs_tcp_open(const char *host, int port, int timeout_ms, struct fesla_derr *e)
{
    char ps[16];
    snprintf(ps, sizeof ps, "%d", port);
    struct addrinfo hints = {.ai_socktype = SOCK_STREAM}, *ai = NULL;
    int rc = getaddrinfo(host, ps, &hints, &ai);
    if (rc) {
        fesla_fail(e, FESLA_E_INVALID, "tcp %s:%d: %s", host, port, gai_strerror(rc));
        return NULL;
    }
    int fd = socket(ai->ai_family, SOCK_STREAM | SOCK_CLOEXEC | SOCK_NONBLOCK, 0);
    int err = fd < 0 ? errno : 0;
    if (fd >= 0 && connect(fd, ai->ai_addr, ai->ai_addrlen) && errno != EINPROGRESS)
        err = errno;
    if (fd >= 0 && !err) {
        struct pollfd pf = {fd, POLLOUT, 0};
        socklen_t sl = sizeof err;
        if (poll(&pf, 1, timeout_ms) <= 0)
            err = ETIMEDOUT;
        else
            getsockopt(fd, SOL_SOCKET, SO_ERROR, &err, &sl);
    }
    freeaddrinfo(ai);
    if (err) {
        fesla_fail(e, err == ETIMEDOUT ? FESLA_E_TIMEOUT : FESLA_E_IO, "tcp %s:%d: %s", host, port,
                   strerror(err));
        if (fd >= 0)
            close(fd);
        return NULL;
    }
    int one = 1;
    setsockopt(fd, IPPROTO_TCP, TCP_NODELAY, &one, sizeof one);
    struct tcp_link *t = calloc(1, sizeof *t);
    if (!t) {
        close(fd);
        return fesla_fail(e, FESLA_E_NOMEM, "tcp %s:%d: out of memory", host, port), NULL;
    }
    t->base.ops = &tcp_ops;
    t->fd = fd;
    snprintf(t->base.desc, sizeof t->base.desc, "tcp %s:%d", host, port);
    return &t->base;
}
