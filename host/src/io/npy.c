/* npy.c — NumPy's .npy format: magic "\x93NUMPY", version, header length
 * (2 bytes in v1, 4 in v2/v3), a Python-literal dict
 * {'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }, padding, data. */
#include "files.h"

#include <ctype.h>
#include <stdint.h>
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

/* The header is a Python dict literal with exactly the keys 'descr' (a
 * string), 'fortran_order' (True or False) and 'shape' (a tuple of
 * non-negative ints: "()", "(5,)", "(2, 3)", optional trailing comma), then
 * whitespace padding. Read with a small strict parser, so what numpy refuses,
 * like "(2 3)" or "(1,,,2)", is refused here too. */
typedef struct header_reader {
    const char *p, *end;
} header_reader;

static void skip_blanks(header_reader *r)
{
    while (r->p < r->end && (*r->p == ' ' || *r->p == '\t' || *r->p == '\n' || *r->p == '\r')) ++r->p;
}

static int eat(header_reader *r, char c)
{
    skip_blanks(r);
    if (r->p < r->end && *r->p == c) {
        ++r->p;
        return 1;
    }
    return 0;
}

/* A quoted string without escapes into out (at most out_len - 1 bytes). */
static int read_string(header_reader *r, char *out, size_t out_len)
{
    skip_blanks(r);
    if (r->p >= r->end || (*r->p != '\'' && *r->p != '"')) return 0;
    char quote = *r->p++;
    size_t n = 0;
    while (r->p < r->end && *r->p != quote) {
        if (*r->p == '\\' || n + 1 >= out_len) return 0;
        out[n++] = *r->p++;
    }
    if (r->p >= r->end) return 0;
    ++r->p;
    out[n] = '\0';
    return 1;
}

static int read_word(header_reader *r, const char *word)
{
    skip_blanks(r);
    size_t n = strlen(word);
    if ((size_t)(r->end - r->p) < n || memcmp(r->p, word, n) != 0) return 0;
    if ((size_t)(r->end - r->p) > n && (isalnum((unsigned char)r->p[n]) || r->p[n] == '_')) return 0;
    r->p += n;
    return 1;
}

/* "(" [int ("," int)* [","]] ")"; a single int needs its comma, as in Python. */
static int read_shape(header_reader *r, graf_file_tensor *t)
{
    if (!eat(r, '(')) return 0;
    int need_comma_if_one = 1;
    while (!eat(r, ')')) {
        skip_blanks(r);
        if (r->p >= r->end || !isdigit((unsigned char)*r->p) || t->ndim == GRAF_FILE_MAX_DIMS) return 0;
        if (*r->p == '0' && r->p + 1 < r->end && isdigit((unsigned char)r->p[1])) return 0; /* 07 */
        size_t v = 0;
        while (r->p < r->end && isdigit((unsigned char)*r->p)) {
            size_t digit = (size_t)(*r->p++ - '0');
            if (v > (SIZE_MAX - digit) / 10) return 0;
            v = v * 10 + digit;
        }
        t->shape[t->ndim++] = v;
        if (eat(r, ',')) {
            need_comma_if_one = 0;
            continue;
        }
        if (!eat(r, ')')) return 0;
        need_comma_if_one = t->ndim == 1;
        break;
    }
    return !(t->ndim == 1 && need_comma_if_one);
}

/* Fills descr, *fortran and t's shape; returns NULL or what is wrong. */
static const char *read_header(const char *text, size_t len, char descr[16], int *fortran, graf_file_tensor *t)
{
    header_reader r = {text, text + len};
    int have_descr = 0, have_fortran = 0, have_shape = 0;
    if (!eat(&r, '{')) return "the header is not a dict";
    while (!eat(&r, '}')) {
        char key[32];
        if (!read_string(&r, key, sizeof key) || !eat(&r, ':')) return "the header dict is malformed";
        if (!strcmp(key, "descr") && !have_descr++) {
            if (!read_string(&r, descr, 16)) return "'descr' is not a short string";
        } else if (!strcmp(key, "fortran_order") && !have_fortran++) {
            if (read_word(&r, "True")) *fortran = 1;
            else if (read_word(&r, "False")) *fortran = 0;
            else return "'fortran_order' is not True or False";
        } else if (!strcmp(key, "shape") && !have_shape++) {
            if (!read_shape(&r, t)) return "'shape' is not a tuple of non-negative integers";
        } else {
            return "the header has an unknown or repeated key (only descr, fortran_order, shape)";
        }
        if (!eat(&r, ',')) {
            if (!eat(&r, '}')) return "the header dict is malformed";
            break;
        }
    }
    if (!have_descr || !have_fortran || !have_shape) return "header lacks descr, fortran_order or shape";
    skip_blanks(&r);
    if (r.p != r.end) return "unexpected bytes after the header dict";
    return NULL;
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

    graf_file_tensor *t = &out->tensor;
    char descr[16] = "";
    int fortran = 0;
    const char *problem = read_header(header, hlen, descr, &fortran, t);
    if (problem) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: %s", path, problem);
        goto fail;
    }
    size_t d = 0;
    while (d < N_DESCRS && strcmp(descr, descrs[d].descr) != 0) ++d;
    if (d == N_DESCRS) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                         "%s: unsupported dtype '%s' (expected '<f4', '<f8', '|u1', '<i4' or '<i8')", path, descr);
        goto fail;
    }
    if (fortran) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: Fortran-order arrays are not supported", path);
        goto fail;
    }
    t->name = path;
    t->dtype = descrs[d].dtype;
    int ok = 1;
    size_t numel = 1;
    for (int i = 0; i < t->ndim; ++i) numel = graf_io_mul(numel, t->shape[i], &ok);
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
