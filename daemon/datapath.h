/* datapath.h — client-given paths of files inside [daemon] data_dir (datapath.c): walked
 * without following links, FIFOs, devices and sockets refused, checked before anything is
 * created. Control thread. */
#ifndef FESLAD_DATAPATH_H
#define FESLAD_DATAPATH_H

#include <stddef.h>
#include <sys/types.h>

enum {
    DATAPATH_CREATE_DIRS = 1, /* make the missing directories (after every check passed) */
    DATAPATH_EXISTING_OK = 2, /* the file may exist (a regular file; else "exists") */
    DATAPATH_MUST_EXIST = 4,  /* the file must exist */
    DATAPATH_ANYWHERE = 8,    /* [daemon] allow_any_path: absolute paths outside data_dir */
};

/* Results: 0, or one of these with why (a message saying what is wrong with the path, without
 * the field's name) filled in. */
#define DATAPATH_BAD (-1)    /* the client's mistake: invalid_argument naming the field */
#define DATAPATH_SERVER (-2) /* data_dir itself, or a directory cannot be made: the server's */

/* The absolute, link-free path of the file root/given into out. */
int datapath_resolve(const char *root, const char *given, int flags, char *out, size_t size,
                     char *why, size_t n);
/* Read the regular file root/given whole (at most size - 1 bytes, NUL-terminated): its
 * length, or DATAPATH_BAD/DATAPATH_SERVER with why. Never follows a link, not even one swapped
 * in after the checks (the file is opened relative to its checked directory), never blocks. */
ssize_t datapath_read(const char *root, const char *given, char *buf, size_t size, char *why,
                      size_t n);

#endif
