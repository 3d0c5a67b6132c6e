/* files.h — what the io/ readers and writers share: whole-file reads,
 * atomic writes, and errors that name the file. */
#ifndef GRAF_IO_FILES_H
#define GRAF_IO_FILES_H

#include "../internal.h"

#include <stddef.h>

/* Formats "path: message" into err (when not NULL), logs it, returns status.
 * Control characters (newlines from echoed input) become '?': one line. */
graf_status graf_io_fail(char *err, size_t err_len, graf_status status, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* Input echoed in a message: at most 60 bytes (then "..."), control
 * characters as '?', so the message stays one readable line. */
#define GRAF_IO_SHOWN 72
const char *graf_io_shown(const char *text, char buf[GRAF_IO_SHOWN]);

/* Reads a whole file into a malloc'd buffer (one spare NUL byte after it). */
graf_status graf_io_read_file(const char *path, unsigned char **data, size_t *size, char *err,
                              size_t err_len);

/* GRAF_SUCCESS when path is a regular file, checked without blocking on a
 * FIFO; for readers that hand the path to another library. */
graf_status graf_io_check_regular(const char *path, char *err, size_t err_len);

/* Writes the pieces to PATH.tmp-XXXXXX, fsyncs, renames over path. */
typedef struct graf_io_piece {
    const void *data;
    size_t size;
} graf_io_piece;
graf_status graf_io_write_atomic(const char *path, const graf_io_piece *pieces, size_t count,
                                 char *err, size_t err_len);

/* Checked multiply: 0 on overflow (and *ok cleared). */
size_t graf_io_mul(size_t a, size_t b, int *ok);

#endif
