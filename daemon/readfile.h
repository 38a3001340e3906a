/* readfile.h — a small regular file read whole, bounded (readfile.c). Any thread. */
#ifndef FESLAD_READFILE_H
#define FESLAD_READFILE_H

#include <stddef.h>
#include <sys/types.h>

/* Read the open descriptor fd whole into buf (at most size - 1 bytes, NUL-terminated) and
 * close it: its length, or -1 with why ("not a regular file", "larger than N bytes"). */
ssize_t readfile_fd(int fd, char *buf, size_t size, char *why, size_t n);
/* The same for the file at path, opened without blocking (a FIFO is refused, not waited on). */
ssize_t readfile_path(const char *path, char *buf, size_t size, char *why, size_t n);

#endif
