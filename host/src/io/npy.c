/* npy.c — NumPy's .npy format: magic "\x93NUMPY", version, header length
 * (2 bytes in v1, 4 in v2/v3), a Python-literal dict
 * {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }, padding, data. */
#include "files.h"

#include <ctype.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const struct {
    const char *descr;
    graf_file_dtype dtype;
} descrs[] = {
    {"<f4", GRAF_FILE_F32}, {"<f8", GRAF_FILE_F64}, {"|u1", GRAF_FILE_U8}, {"<u1", GRAF_FILE_U8},
    {"<i8", GRAF_FILE_I64}, {"<i4", GRAF_FILE_I32}, {"|b1", GRAF_FILE_BOOL},
};
#define N_DESCRS (sizeof descrs / sizeof *descrs)

/* The value text after 'key': in the header dict, or NULL. */
static const char *find_key(const char *header, const char *key)
{
    char quoted[32];
    snprintf(quoted, sizeof quoted, "'%s'", key);
    const char *p = strstr(header, quoted);
    if (!p) return NULL;
    p += strlen(quoted);
    while (*p == ' ') ++p;
    if (*p != ':') return NULL;
    ++p;
    while (*p == ' ') ++p;
    return p;
}

void graf_npy_free(graf_npy *npy)
{
    if (!npy) return;
    free(npy->storage);
    npy->storage = NULL;
    memset(&npy->tensor, 0, sizeof npy->tensor);
}

graf_status graf_npy_load(const char *path, graf_npy *out, char *err, size_t err_len)
{
    if (!out) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "npy_load: out is NULL");
    memset(out, 0, sizeof *out);
    unsigned char *file = NULL;
    size_t size = 0;
    graf_status s = graf_io_read_file(path, &file, &size, err, err_len);
    if (s != GRAF_SUCCESS) return s;

    char *header = NULL;
    if (size < 10 || memcmp(file, "\x93NUMPY", 6) != 0) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: not a .npy file (bad magic)", path);
        goto fail;
    }
    int major = file[6];
    size_t hlen, hstart;
    if (major == 1) {
        hlen = (size_t)file[8] | (size_t)file[9] << 8;
        hstart = 10;
    } else if (major == 2 || major == 3) {
        if (size < 12) {
            s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: truncated header", path);
            goto fail;
        }
        hlen = (size_t)file[8] | (size_t)file[9] << 8 | (size_t)file[10] << 16 | (size_t)file[11] << 24;
        hstart = 12;
    } else {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: unsupported .npy version %d", path, major);
        goto fail;
    }
    if (hlen > size - hstart) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: header runs past the end (truncated)", path);
        goto fail;
    }
    header = malloc(hlen + 1);
    if (!header) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path);
        goto fail;
    }
    memcpy(header, file + hstart, hlen);
    header[hlen] = '\0';

    const char *descr = find_key(header, "descr");
    const char *fortran = find_key(header, "fortran_order");
    const char *shape = find_key(header, "shape");
    if (!descr || !fortran || !shape || *descr != '\'' || *shape != '(') {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: header lacks descr, fortran_order or shape", path);
        goto fail;
    }
    size_t d = 0;
    while (d < N_DESCRS && strncmp(descr + 1, descrs[d].descr, 3) != 0) ++d;
    if (d == N_DESCRS || descr[4] != '\'') {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                         "%s: unsupported dtype %.12s (expected '<f4', '<f8', '|u1', '<i4' or '<i8')", path, descr);
        goto fail;
    }
    if (strncmp(fortran, "False", 5) != 0) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: Fortran-order arrays are not supported", path);
        goto fail;
    }
    graf_file_tensor *t = &out->tensor;
    t->name = path;
    t->dtype = descrs[d].dtype;
    int ok = 1;
    size_t numel = 1;
    const char *p = shape + 1;
    for (;;) {
        while (*p == ' ' || *p == ',') ++p;
        if (*p == ')') break;
        if (!isdigit((unsigned char)*p) || t->ndim == GRAF_FILE_MAX_DIMS) {
            s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: bad shape in header", path);
            goto fail;
        }
        char *end;
        unsigned long long v = strtoull(p, &end, 10);
        t->shape[t->ndim++] = (size_t)v;
        numel = graf_io_mul(numel, (size_t)v, &ok);
        p = end;
    }
    size_t nbytes = graf_io_mul(numel, graf_file_dtype_size(t->dtype), &ok);
    size_t data_start = hstart + hlen;
    if (!ok || nbytes > size - data_start) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: shape needs %zu data bytes, file has %zu (truncated)",
                         path, nbytes, size - data_start);
        goto fail;
    }
    t->numel = numel;
    t->nbytes = nbytes;
    /* Move the data to the start of the buffer: aligned for any dtype. */
    memmove(file, file + data_start, nbytes);
    t->data = file;
    out->storage = file;
    free(header);
    return GRAF_SUCCESS;

fail:
    free(header);
    free(file);
    memset(out, 0, sizeof *out);
    return s;
}

graf_status graf_npy_save(const char *path, graf_file_dtype dtype, int ndim, const size_t *shape,
                          const void *data, char *err, size_t err_len)
{
    const char *descr = dtype == GRAF_FILE_F32 ? "<f4" : dtype == GRAF_FILE_F64 ? "<f8"
                      : dtype == GRAF_FILE_U8  ? "|u1" : NULL;
    if (!descr) return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, "%s: npy_save supports F32, F64, U8", path ? path : "?");
    if (ndim < 0 || ndim > GRAF_FILE_MAX_DIMS || (ndim && !shape))
        return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, "%s: bad ndim %d", path ? path : "?", ndim);
    char dims[256] = "";
    size_t used = 0, numel = 1;
    int ok = 1;
    for (int i = 0; i < ndim; ++i) {
        used += (size_t)snprintf(dims + used, sizeof dims - used, "%zu,%s", shape[i], (i + 1 < ndim) ? " " : "");
        numel = graf_io_mul(numel, shape[i], &ok);
    }
    if (ndim > 1) dims[used - 1] = '\0'; /* (2, 3) — a trailing comma only for 1-D: (5,) */
    size_t nbytes = graf_io_mul(numel, graf_file_dtype_size(dtype), &ok);
    if (!ok) return graf_io_fail(err, err_len, GRAF_ERROR_SIZE_OVERFLOW, "%s: array too large", path);
    if (nbytes && !data) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "%s: data is NULL", path);
    char header[512];
    int n = snprintf(header, sizeof header, "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }",
                     descr, dims);
    /* Pad with spaces so magic + length + header is a multiple of 64, ending in '\n'. */
    size_t total = (size_t)n + 10 + 1;
    size_t padded = (total + 63) / 64 * 64;
    size_t hlen = padded - 10;
    memset(header + n, ' ', hlen - (size_t)n - 1);
    header[hlen - 1] = '\n';
    unsigned char pre[10] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, (unsigned char)(hlen & 0xff),
                             (unsigned char)(hlen >> 8)};
    graf_io_piece pieces[3] = {{pre, 10}, {header, hlen}, {data, nbytes}};
    return graf_io_write_atomic(path, pieces, 3, err, err_len);
}
