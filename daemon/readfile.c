/* readfile.c — read a small regular file whole, with a bound on its size (readfile.h).
 *
 * The configuration, its model file and the protocol files clients name are all read this
 * way: only a regular file (a FIFO, a device or a directory is refused after a non-blocking
 * open, so nothing blocks the reader), never more than the caller's buffer, and a message
 * that says which of these it was. Callers decide how the file is opened (datapath.c inside
 * data_dir, config.c by path). Any thread; no state.
 */
#include "readfile.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

ssize_t readfile_fd(int fd, char *buf, size_t size, char *why, size_t n)
{
    struct stat st;
    if (fstat(fd, &st) || !S_ISREG(st.st_mode)) {
        close(fd);
        return snprintf(why, n, "not a regular file"), -1;
    }
    if ((size_t)st.st_size >= size) {
        close(fd);
        return snprintf(why, n, "larger than %zu bytes", size - 1), -1;
    }
    size_t len = 0;
    ssize_t got;
    while (len < size - 1 && (got = read(fd, buf + len, size - 1 - len)) > 0)
        len += (size_t)got;
    close(fd);
    buf[len] = 0;
    return (ssize_t)len;
}

ssize_t readfile_path(const char *path, char *buf, size_t size, char *why, size_t n)
{
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
    if (fd < 0)
        return snprintf(why, n, "cannot open: %s", strerror(errno)), -1;
    return readfile_fd(fd, buf, size, why, n);
}
