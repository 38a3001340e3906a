/* datapath.c — paths clients give for files inside [daemon] data_dir (run files, protocol
 * files), resolved without ever leaving it.
 *
 * A client names a file relative to data_dir (or absolute, inside it). Its directories are
 * opened from data_dir's descriptor by one openat2() with RESOLVE_BENEATH and
 * RESOLVE_NO_SYMLINKS (Linux >= 5.6), or, where that fails (an older kernel, or something on
 * the way that is wrong, which the walk then names), one component at a time with openat()
 * and O_NOFOLLOW: a symbolic link, a FIFO, a device or a socket anywhere on the way is
 * refused, so nothing outside data_dir is read, created or blocked on, whatever links a user
 * has made inside it. A file that is read is then opened relative to the directory that was
 * checked, never by its path again, so a link swapped in meanwhile is not followed. Every
 * check is made before anything is created; only then are the missing directories made
 * (mkdirat, from the same descriptors). Control thread.
 */
#include "datapath.h"

#include "readfile.h"

#include <errno.h>
#include <fcntl.h>
#include <linux/openat2.h>
#include <limits.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/syscall.h>
#include <unistd.h>

static int why(char *w, size_t n, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int why(char *w, size_t n, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(w, n, fmt, ap);
    va_end(ap);
    return DATAPATH_BAD;
}

static const char *kind(mode_t m)
{
    return S_ISLNK(m) ? "a symbolic link" : S_ISFIFO(m) ? "a FIFO" : S_ISCHR(m) || S_ISBLK(m) ? "a device"
           : S_ISSOCK(m) ? "a socket" : S_ISDIR(m) ? "a directory" : "not a regular file";
}

/* The client's spelling: 1..3000 bytes, no control characters, no . or .. components. */
static int check_spelling(const char *given, char *w, size_t n)
{
    if (!*given || strlen(given) > 3000)
        return why(w, n, "must be a file name of 1 to 3000 characters");
    for (const char *c = given; *c; c++)
        if ((unsigned char)*c < 0x20 || *c == 0x7f)
            return why(w, n, "contains control characters");
    char tmp[3100];
    snprintf(tmp, sizeof tmp, "/%s/", given);
    if (strstr(tmp, "/../") || strstr(tmp, "/./"))
        return why(w, n, "may not contain . or .. components");
    if (given[strlen(given) - 1] == '/')
        return why(w, n, "names a directory, not a file");
    return 0;
}

/* The directories of rel in one openat2() from dirfd, beneath it and with no symbolic link
 * anywhere (Linux >= 5.6): a descriptor, or -1 (errno set; ENOSYS on an older kernel). */
static int open_beneath(int dirfd, const char *dirs, int flags)
{
    struct open_how how = {.flags = (uint64_t)(flags | O_CLOEXEC | O_NOCTTY),
                           .resolve = RESOLVE_BENEATH | RESOLVE_NO_SYMLINKS | RESOLVE_NO_MAGICLINKS};
    return (int)syscall(SYS_openat2, dirfd, dirs, &how, sizeof how);
}

/* Walk the directories of rel (components separated by '/') from dirfd, refusing anything but
 * real directories. With make, missing ones are created; without, the walk stops at the
 * first missing one (*missing set). Returns the last directory's descriptor (closed by the
 * caller), or -1 with w set (-2: the server's failure, not the path's). */
static int walk(int dirfd, const char *rel, int make, int *missing, char *w, size_t n)
{
    char buf[3100];
    snprintf(buf, sizeof buf, "%s", rel);
    char *last = strrchr(buf, '/');
    if (last && !make) { /* one call when it all exists; the walk below says what is wrong */
        *last = 0;
        int fd = open_beneath(dirfd, buf, O_RDONLY | O_DIRECTORY);
        if (fd >= 0)
            return fd;
        *last = '/';
    }
    int fd = dup(dirfd);
    if (fd < 0) {
        snprintf(w, n, "data_dir: cannot open it again: %s", strerror(errno));
        return -2;
    }
    if (!last)
        return fd;
    *last = 0;
    for (char *c = strtok(buf, "/"); c && fd >= 0; c = strtok(NULL, "/")) {
        struct stat st;
        if (fstatat(fd, c, &st, AT_SYMLINK_NOFOLLOW)) {
            if (errno != ENOENT || !make) {
                *missing = errno == ENOENT;
                if (!*missing)
                    why(w, n, "cannot look at %s: %s", c, strerror(errno));
                close(fd);
                return -1;
            }
            if (mkdirat(fd, c, 0775) && errno != EEXIST) {
                why(w, n, "cannot create the directory %s: %s", c, strerror(errno));
                close(fd);
                return -1;
            }
        } else if (!S_ISDIR(st.st_mode)) {
            why(w, n, "%s is %s, not a directory inside data_dir", c, kind(st.st_mode));
            close(fd);
            return -1;
        }
        int next = openat(fd, c, O_RDONLY | O_DIRECTORY | O_NOFOLLOW | O_CLOEXEC);
        if (next < 0)
            why(w, n, "cannot open the directory %s: %s", c, strerror(errno));
        close(fd);
        fd = next;
    }
    return fd;
}

/* data_dir, made if missing (it is the administrator's), as a real path and a descriptor. */
static int open_root(const char *root, char *real, int *fd, char *w, size_t n)
{
    if (mkdir(root, 0775) && errno != EEXIST)
        return snprintf(w, n, "data_dir %s: cannot create it: %s", root, strerror(errno)), DATAPATH_SERVER;
    if (!realpath(root, real) || (*fd = open(real, O_RDONLY | O_DIRECTORY | O_CLOEXEC)) < 0)
        return snprintf(w, n, "data_dir %s: %s", root, strerror(errno)), DATAPATH_SERVER;
    return 0;
}

/* given as a path relative to data_dir (an absolute one must start with data_dir). */
static int relative(const char *given, const char *root, const char *real, const char **rel,
                    char *w, size_t n)
{
    *rel = given;
    if (given[0] != '/')
        return 0;
    const char *bases[2] = {real, root};
    for (int i = 0; i < 2; i++) {
        size_t bl = strlen(bases[i]);
        while (bl > 1 && bases[i][bl - 1] == '/')
            bl--;
        if (!strncmp(given, bases[i], bl) && given[bl] == '/') {
            *rel = given + bl + strspn(given + bl, "/");
            return **rel ? 0 : why(w, n, "names data_dir itself, not a file");
        }
    }
    return why(w, n, "must lie inside data_dir %s ([daemon] allow_any_path to allow more)", real);
}

/* [daemon] allow_any_path: an absolute path anywhere, links followed (the administrator's
 * choice), in an existing directory; still never a FIFO, a device or a directory. */
static int anywhere(const char *given, int flags, char *out, size_t size, char *w, size_t n)
{
    char dir[3100], real[PATH_MAX];
    snprintf(dir, sizeof dir, "%s", given);
    char *slash = strrchr(dir, '/');
    *slash = 0;
    if (!realpath(dir[0] ? dir : "/", real))
        return why(w, n, "its directory %s: %s", dir[0] ? dir : "/", strerror(errno));
    if (snprintf(out, size, "%s/%s", strcmp(real, "/") ? real : "", slash + 1) >= (int)size)
        return why(w, n, "is too long");
    struct stat st;
    if (lstat(out, &st))
        return flags & DATAPATH_MUST_EXIST ? why(w, n, "no such file") : 0;
    if (!S_ISREG(st.st_mode))
        return why(w, n, "%s is %s, not a file", slash + 1, kind(st.st_mode));
    return flags & DATAPATH_EXISTING_OK ? 0 : why(w, n, "exists (pass overwrite: true to replace it)");
}

/* datapath_resolve; with keep, the descriptor of the file's directory is left in *keep (the
 * caller closes it; -1 for an allow_any_path file) so that the file is opened relative to
 * it, never by its path again. */
static int locate(const char *root, const char *given, int flags, char *out, size_t size,
                  int *keep, char *w, size_t n)
{
    int rc = check_spelling(given, w, n);
    char real[PATH_MAX];
    int rootfd = -1;
    if (rc || (rc = open_root(root, real, &rootfd, w, n)))
        return rc;
    const char *rel;
    int missing = 0, fd = -1;
    if ((rc = relative(given, root, real, &rel, w, n))) {
        if (given[0] == '/' && (flags & DATAPATH_ANYWHERE))
            rc = anywhere(given, flags, out, size, w, n);
        goto done;
    }
    /* everything checked first; then, and only for a real run, the directories made */
    fd = walk(rootfd, rel, 0, &missing, w, n);
    if (fd < 0 && !missing) {
        rc = fd == -2 ? DATAPATH_SERVER : DATAPATH_BAD;
        goto done;
    }
    if (fd >= 0) {
        const char *name = strrchr(rel, '/') ? strrchr(rel, '/') + 1 : rel;
        struct stat st;
        if (!fstatat(fd, name, &st, AT_SYMLINK_NOFOLLOW)) {
            if (!S_ISREG(st.st_mode))
                rc = why(w, n, "%s is %s, not a file inside data_dir", name, kind(st.st_mode));
            else if (!(flags & DATAPATH_EXISTING_OK))
                rc = why(w, n, "exists (pass overwrite: true to replace it)");
        } else if (flags & DATAPATH_MUST_EXIST) {
            rc = why(w, n, "no such file in data_dir");
        }
    } else if (flags & DATAPATH_MUST_EXIST) {
        rc = why(w, n, "no such file in data_dir");
    }
    if (!rc && (flags & DATAPATH_CREATE_DIRS)) {
        if (fd >= 0)
            close(fd);
        if ((fd = walk(rootfd, rel, 1, &missing, w, n)) < 0)
            rc = DATAPATH_SERVER;
    }
    if (!rc && snprintf(out, size, "%s/%s", real, rel) >= (int)size)
        rc = why(w, n, "is too long");
    if (!rc && keep)
        *keep = fd, fd = -1;
done:
    if (fd >= 0)
        close(fd);
    close(rootfd);
    return rc;
}

int datapath_resolve(const char *root, const char *given, int flags, char *out, size_t size,
                     char *w, size_t n)
{
    return locate(root, given, flags, out, size, NULL, w, n);
}

/* The file name in dirfd, opened to read: beneath it and never through a link, whatever was
 * swapped in since it was checked (O_NOFOLLOW alone where openat2 is missing); without
 * blocking on a FIFO. */
static int open_in(int dirfd, const char *name)
{
    int flags = O_RDONLY | O_NOFOLLOW | O_NONBLOCK;
    int fd = open_beneath(dirfd, name, flags);
    if (fd < 0 && (errno == ENOSYS || errno == EPERM))
        fd = openat(dirfd, name, flags | O_CLOEXEC | O_NOCTTY);
    return fd;
}

ssize_t datapath_read(const char *root, const char *given, char *buf, size_t size, char *w,
                      size_t n)
{
    char path[PATH_MAX + 3100];
    int dirfd = -1;
    int rc = locate(root, given, DATAPATH_MUST_EXIST | DATAPATH_EXISTING_OK, path, sizeof path,
                    &dirfd, w, n);
    if (rc)
        return rc;
    const char *name = strrchr(path, '/') + 1;
    int fd = dirfd >= 0 ? open_in(dirfd, name)
                        : open(path, O_RDONLY | O_NOFOLLOW | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
    int err = errno;
    if (dirfd >= 0)
        close(dirfd);
    if (fd < 0)
        return why(w, n, "cannot open it: %s", strerror(err));
    ssize_t len = readfile_fd(fd, buf, size, w, n);
    return len < 0 ? DATAPATH_BAD : len;
}
