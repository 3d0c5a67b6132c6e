#include "files.h"

#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

/* Files larger than this are refused rather than read into memory. */
#define MAX_FILE_BYTES ((size_t)16 << 30)

graf_status graf_io_fail(char *err, size_t err_len, graf_status status, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    for (char *c = msg; *c; ++c)
        if ((unsigned char)*c < 0x20 || *c == 0x7f) *c = '?';
    if (err && err_len) snprintf(err, err_len, "%s", msg);
    return graf_fail(NULL, status, "%s", msg);
}

const char *graf_io_shown(const char *text, char buf[GRAF_IO_SHOWN])
{
    size_t n = 0;
    for (; text && text[n] && n < 60; ++n)
        buf[n] = (unsigned char)text[n] < 0x20 || text[n] == 0x7f ? '?' : text[n];
    if (text && text[n]) {
        memcpy(buf + n, "...", 3);
        n += 3;
    }
    buf[n] = '\0';
    return buf;
}

size_t graf_io_mul(size_t a, size_t b, int *ok)
{
    if (a && b > SIZE_MAX / a) {
        *ok = 0;
        return 0;
    }
    return a * b;
}

graf_status graf_io_read_file(const char *path, unsigned char **data, size_t *size, char *err,
                              size_t err_len)
{
    *data = NULL;
    *size = 0;
    if (!path) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "file path is NULL");
    /* O_NONBLOCK: opening a FIFO (or a device) must not wait for a writer
     * before fstat can say it is not a regular file. */
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0)
        return graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: cannot open (%s)", path, strerror(errno));
    graf_status st = GRAF_SUCCESS;
    unsigned char *buf = NULL;
    struct stat sb;
    size_t got = 0;
    if (fstat(fd, &sb) != 0 || !S_ISREG(sb.st_mode)) {
        st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: not a regular file", path);
    } else if ((size_t)sb.st_size > MAX_FILE_BYTES) {
        st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: %lld bytes is too large", path,
                          (long long)sb.st_size);
    } else if (!(buf = malloc((size_t)sb.st_size + 1))) {
        st = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s: no memory for %lld bytes",
                          path, (long long)sb.st_size);
    } else {
        while (got < (size_t)sb.st_size) {
            ssize_t n = read(fd, buf + got, (size_t)sb.st_size - got);
            if (n < 0 && errno == EINTR) continue;
            if (n <= 0) break;
            got += (size_t)n;
        }
        if (got != (size_t)sb.st_size)
            st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: short read (%zu of %lld bytes)", path, got,
                              (long long)sb.st_size);
    }
    close(fd);
    if (st != GRAF_SUCCESS) {
        free(buf);
        return st;
    }
    buf[got] = 0;
    *data = buf;
    *size = got;
    return GRAF_SUCCESS;
}

/* fsync of the folder holding path, so a rename survives a power cut. Best
 * effort: some file systems refuse to fsync a folder, and the file's own
 * data is already on disk. path is modified (cut at its last '/'). */
static void sync_parent_folder(char *path)
{
    char *slash = strrchr(path, '/');
    const char *dir = ".";
    if (slash == path) dir = "/";
    else if (slash) {
        *slash = 0;
        dir = path;
    }
    int dfd = open(dir, O_RDONLY | O_DIRECTORY);
    if (dfd < 0) return;
    (void)fsync(dfd);
    close(dfd);
}

graf_status graf_io_check_regular(const char *path, char *err, size_t err_len)
{
    if (!path) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "file path is NULL");
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) return graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: cannot open (%s)", path, strerror(errno));
    struct stat sb;
    int regular = fstat(fd, &sb) == 0 && S_ISREG(sb.st_mode);
    close(fd);
    return regular ? GRAF_SUCCESS : graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: not a regular file", path);
}

graf_status graf_io_write_atomic(const char *path, const graf_io_piece *pieces, size_t count,
                                 char *err, size_t err_len)
{
    if (!path) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "file path is NULL");
    size_t len = strlen(path);
    char *tmp = malloc(len + 16);
    if (!tmp) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path);
    snprintf(tmp, len + 16, "%s.tmp-XXXXXX", path);
    int fd = mkstemp(tmp);
    if (fd < 0) {
        graf_status st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: cannot create a temporary file beside it (%s)",
                                      path, strerror(errno));
        free(tmp);
        return st;
    }
    graf_status st = GRAF_SUCCESS;
    for (size_t i = 0; i < count && st == GRAF_SUCCESS; ++i) {
        const unsigned char *p = pieces[i].data;
        size_t left = pieces[i].size;
        while (left) {
            ssize_t n = write(fd, p, left);
            if (n < 0 && errno == EINTR) continue;
            if (n <= 0) {
                st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: write failed (%s)", path,
                                  strerror(errno));
                break;
            }
            p += n;
            left -= (size_t)n;
        }
    }
    /* 0644 like an ordinary file (mkstemp creates 0600). */
    if (st == GRAF_SUCCESS && fchmod(fd, 0644) != 0) { /* not fatal */ }
    if (st == GRAF_SUCCESS && fsync(fd) != 0)
        st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: fsync failed (%s)", path, strerror(errno));
    if (close(fd) != 0 && st == GRAF_SUCCESS)
        st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: close failed (%s)", path, strerror(errno));
    if (st == GRAF_SUCCESS && rename(tmp, path) != 0)
        st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: rename failed (%s)", path, strerror(errno));
    if (st != GRAF_SUCCESS) unlink(tmp);
    if (st == GRAF_SUCCESS) sync_parent_folder(tmp); /* the rename itself reaches the disk */
    free(tmp);
    return st;
}
