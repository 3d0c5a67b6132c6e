/* safetensors.c — the safetensors format: an 8-byte little-endian header
 * length, a JSON header {name: {dtype, shape, data_offsets}, "__metadata__":
 * {str: str}}, then the tensor bytes. Parsed with cJSON; every field checked. */
#include "files.h"

#include <cjson/cJSON.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Limits, refused with a clear error: a header larger than 100 MiB (the
 * reference implementation's limit) or more than 2^20 tensors. */
#define MAX_HEADER_BYTES ((uint64_t)100 << 20)
#define MAX_TENSORS ((size_t)1 << 20)

static const char *const dtype_names[] = {"F32", "F64", "F16", "BF16", "I64",
                                          "I32", "U8",  "I8",  "BOOL"};
static const size_t dtype_sizes[] = {4, 8, 2, 2, 8, 4, 1, 1, 1};
#define N_DTYPES (sizeof dtype_sizes / sizeof *dtype_sizes)

size_t graf_file_dtype_size(graf_file_dtype d) { return (unsigned)d < N_DTYPES ? dtype_sizes[d] : 0; }
const char *graf_file_dtype_name(graf_file_dtype d) { return (unsigned)d < N_DTYPES ? dtype_names[d] : "?"; }

struct graf_safetensors {
    unsigned char *file;
    size_t file_size;
    graf_file_tensor *tensors; /* ordered by data offset */
    size_t count;
    const graf_file_tensor **by_name; /* the same tensors ordered by name (for find) */
    char **meta_keys, **meta_values;
    size_t meta_count;
};

void graf_safetensors_free(graf_safetensors *st)
{
    if (!st) return;
    for (size_t i = 0; i < st->count; ++i) free((char *)st->tensors[i].name);
    for (size_t i = 0; i < st->meta_count; ++i) {
        free(st->meta_keys[i]);
        free(st->meta_values[i]);
    }
    free(st->meta_keys);
    free(st->meta_values);
    free(st->tensors);
    free(st->by_name);
    free(st->file);
    free(st);
}

/* By start offset, then end (so an empty tensor sorts before a full one at
 * the same offset), then name (a deterministic order for empty tensors). */
static int compare_offsets(const void *a, const void *b)
{
    const graf_file_tensor *x = a, *y = b;
    const unsigned char *px = x->data, *py = y->data;
    if (px != py) return px < py ? -1 : 1;
    if (x->nbytes != y->nbytes) return x->nbytes < y->nbytes ? -1 : 1;
    return strcmp(x->name, y->name);
}

static char *dup_str(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

static int compare_strings(const void *a, const void *b)
{
    return strcmp(*(const char *const *)a, *(const char *const *)b);
}

/* The first key that appears twice in one object anywhere in the tree, or
 * NULL (sets *no_memory when it could not look). Sorting makes it
 * O(n log n) per object; cJSON bounds the nesting depth. */
static const char *find_duplicate_key(const cJSON *node, int *no_memory)
{
    if (!cJSON_IsObject(node) && !cJSON_IsArray(node)) return NULL;
    size_t n = 0;
    for (const cJSON *c = node->child; c; c = c->next) {
        const char *dup = find_duplicate_key(c, no_memory);
        if (dup || *no_memory) return dup;
        ++n;
    }
    if (!cJSON_IsObject(node) || n < 2) return NULL;
    const char **keys = malloc(n * sizeof *keys);
    if (!keys) {
        *no_memory = 1;
        return NULL;
    }
    size_t k = 0;
    for (const cJSON *c = node->child; c; c = c->next) keys[k++] = c->string;
    qsort(keys, n, sizeof *keys, compare_strings);
    const char *dup = NULL;
    for (size_t i = 1; i < n && !dup; ++i)
        if (strcmp(keys[i - 1], keys[i]) == 0) dup = keys[i];
    free(keys);
    return dup;
}

/* The header must be UTF-8 text without NUL bytes (raw or as the escape
 * \u0000, which cJSON would silently cut a string at). Returns the offset of
 * the first bad byte, or len when the text is fine. */
static size_t check_header_text(const unsigned char *text, size_t len)
{
    int in_string = 0;
    for (size_t i = 0; i < len;) {
        unsigned char c = text[i];
        if (c == 0) return i;
        if (c < 0x80) {
            if (in_string && c == '\\') {
                if (i + 1 < len && text[i + 1] == 'u' && i + 5 < len && !memcmp(text + i + 2, "0000", 4))
                    return i;
                i += 2; /* the escaped character cannot end the string */
                continue;
            }
            if (c == '"') in_string = !in_string;
            ++i;
            continue;
        }
        /* A multi-byte sequence: lead byte, continuation bytes, no overlong
         * forms, no surrogates, nothing above U+10FFFF. */
        size_t n = c >= 0xc2 && c <= 0xdf ? 2 : c >= 0xe0 && c <= 0xef ? 3 : c >= 0xf0 && c <= 0xf4 ? 4 : 0;
        if (!n || i + n > len) return i;
        uint32_t cp = c & (0x7f >> n);
        for (size_t k = 1; k < n; ++k) {
            if ((text[i + k] & 0xc0) != 0x80) return i;
            cp = cp << 6 | (text[i + k] & 0x3f);
        }
        if ((n == 3 && (cp < 0x800 || (cp >= 0xd800 && cp <= 0xdfff))) || (n == 4 && (cp < 0x10000 || cp > 0x10ffff)))
            return i;
        i += n;
    }
    return len;
}

/* Reads one tensor entry of the header. */
static graf_status parse_entry(const char *path, const cJSON *item, const unsigned char *data,
                               size_t data_size, graf_file_tensor *t, char *err, size_t err_len)
{
    char name[GRAF_IO_SHOWN];
    graf_io_shown(item->string, name);
    const cJSON *dtype = cJSON_GetObjectItemCaseSensitive(item, "dtype");
    const cJSON *shape = cJSON_GetObjectItemCaseSensitive(item, "shape");
    const cJSON *offs = cJSON_GetObjectItemCaseSensitive(item, "data_offsets");
    if (!cJSON_IsObject(item) || !cJSON_IsString(dtype) || !cJSON_IsArray(shape) ||
        !cJSON_IsArray(offs) || cJSON_GetArraySize(offs) != 2)
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                            "%s: tensor '%s' needs dtype, shape and two data_offsets", path, name);
    size_t d = 0;
    while (d < N_DTYPES && strcmp(dtype_names[d], dtype->valuestring) != 0) ++d;
    if (d == N_DTYPES) {
        char dtype_shown[GRAF_IO_SHOWN];
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: tensor '%s' has unsupported dtype '%s'",
                            path, name, graf_io_shown(dtype->valuestring, dtype_shown));
    }
    int ndim = cJSON_GetArraySize(shape);
    if (ndim > GRAF_FILE_MAX_DIMS)
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: tensor '%s' has %d dims (at most %d)",
                            path, name, ndim, GRAF_FILE_MAX_DIMS);
    t->dtype = (graf_file_dtype)d;
    t->ndim = ndim;
    int ok = 1;
    size_t numel = 1;
    for (int i = 0; i < ndim; ++i) {
        const cJSON *e = cJSON_GetArrayItem(shape, i);
        if (!cJSON_IsNumber(e) || e->valuedouble < 0 || e->valuedouble > 9.0e15 ||
            e->valuedouble != (double)(uint64_t)e->valuedouble)
            return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: tensor '%s' has a bad shape entry",
                                path, name);
        t->shape[i] = (size_t)e->valuedouble;
        numel = graf_io_mul(numel, t->shape[i], &ok);
    }
    size_t nbytes = graf_io_mul(numel, dtype_sizes[d], &ok);
    const cJSON *ob = cJSON_GetArrayItem(offs, 0), *oe = cJSON_GetArrayItem(offs, 1);
    if (!cJSON_IsNumber(ob) || !cJSON_IsNumber(oe))
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: tensor '%s' has non-numeric data_offsets",
                            path, name);
    double b = ob->valuedouble, e = oe->valuedouble;
    if (!(b >= 0) || e < b || e > (double)data_size || b != (double)(uint64_t)b || e != (double)(uint64_t)e)
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                            "%s: tensor '%s' has data_offsets outside the %zu data bytes (file truncated?)",
                            path, name, data_size);
    if (!ok || (size_t)(e - b) != nbytes)
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                            "%s: tensor '%s' spans %.0f bytes but its shape and dtype need %zu", path,
                            name, e - b, nbytes);
    t->numel = numel;
    t->nbytes = nbytes;
    t->data = data + (size_t)b;
    return GRAF_SUCCESS;
}

static graf_status parse_metadata(const char *path, const cJSON *item, graf_safetensors *st, char *err,
                                  size_t err_len)
{
    if (!cJSON_IsObject(item))
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: __metadata__ is not an object", path);
    size_t n = 0;
    for (const cJSON *m = item->child; m; m = m->next) ++n;
    st->meta_keys = calloc(n + 1, sizeof *st->meta_keys);
    st->meta_values = calloc(n + 1, sizeof *st->meta_values);
    if (!st->meta_keys || !st->meta_values)
        return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path);
    for (const cJSON *m = item->child; m; m = m->next) {
        char key[GRAF_IO_SHOWN];
        if (!cJSON_IsString(m))
            return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: metadata '%s' is not a string", path,
                                graf_io_shown(m->string, key));
        /* Count each pair as soon as it is allocated so free() releases it. */
        st->meta_keys[st->meta_count] = dup_str(m->string);
        st->meta_values[st->meta_count] = dup_str(m->valuestring);
        if (!st->meta_keys[st->meta_count++] || !st->meta_values[st->meta_count - 1])
            return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path);
    }
    return GRAF_SUCCESS;
}

/* A contiguous data section: tensors (sorted by offset) start at 0, each
 * begins where the one before ends, and the last ends at the end of the
 * file, as the format requires. */
static graf_status check_coverage(const char *path, const graf_safetensors *st, const unsigned char *data,
                                  size_t data_size, char *err, size_t err_len)
{
    size_t expected = 0;
    for (size_t i = 0; i < st->count; ++i) {
        const graf_file_tensor *t = &st->tensors[i];
        size_t begin = (size_t)((const unsigned char *)t->data - data);
        char a[GRAF_IO_SHOWN], b[GRAF_IO_SHOWN];
        if (begin < expected)
            return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: tensors '%s' and '%s' overlap", path,
                                graf_io_shown(st->tensors[i - 1].name, a), graf_io_shown(t->name, b));
        if (begin > expected)
            return graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                                "%s: %zu unused data bytes before tensor '%s' (at offset %zu)", path,
                                begin - expected, graf_io_shown(t->name, a), begin);
        expected = begin + t->nbytes;
    }
    if (expected != data_size)
        return graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                            "%s: %zu unused data bytes after the last tensor (the data section has %zu)", path,
                            data_size - expected, data_size);
    return GRAF_SUCCESS;
}

static int compare_tensor_names(const void *a, const void *b)
{
    return strcmp((*(const graf_file_tensor *const *)a)->name, (*(const graf_file_tensor *const *)b)->name);
}

graf_status graf_safetensors_load(const char *path, graf_safetensors **out, char *err, size_t err_len)
{
    if (!out) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "safetensors_load: out is NULL");
    *out = NULL;
    graf_safetensors *st = calloc(1, sizeof *st);
    if (!st) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path ? path : "?");
    cJSON *root = NULL;
    graf_status s = graf_io_read_file(path, &st->file, &st->file_size, err, err_len);
    if (s != GRAF_SUCCESS) goto fail;

    if (st->file_size < 8) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: %zu bytes is too short for a safetensors file",
                         path, st->file_size);
        goto fail;
    }
    uint64_t header_len = 0;
    for (int i = 7; i >= 0; --i) header_len = header_len << 8 | st->file[i];
    if (header_len > MAX_HEADER_BYTES || header_len > st->file_size - 8) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                         "%s: header length %llu does not fit in the %zu-byte file (truncated or not safetensors)",
                         path, (unsigned long long)header_len, st->file_size);
        goto fail;
    }
    const unsigned char *header = st->file + 8;
    size_t bad = check_header_text(header, (size_t)header_len);
    if (bad != header_len) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                         "%s: the header holds a NUL or a byte that is not UTF-8 at offset %zu", path, 8 + bad);
        goto fail;
    }
    const char *parse_end = NULL;
    root = cJSON_ParseWithLengthOpts((const char *)header, (size_t)header_len, &parse_end, 0);
    if (!cJSON_IsObject(root) || header[0] != '{') {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: the header is not a JSON object", path);
        goto fail;
    }
    /* After the object only whitespace (writers pad with spaces) may follow. */
    for (const char *p = parse_end; p < (const char *)header + header_len; ++p)
        if (*p != ' ' && *p != '\t' && *p != '\n' && *p != '\r') {
            s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE,
                             "%s: unexpected bytes after the JSON header (at offset %zu)", path,
                             (size_t)(8 + (p - (const char *)header)));
            goto fail;
        }
    int no_memory = 0;
    const char *dup = find_duplicate_key(root, &no_memory);
    if (dup || no_memory) {
        char name[GRAF_IO_SHOWN];
        s = no_memory ? graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path)
                      : graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: key '%s' appears twice in the header",
                                     path, graf_io_shown(dup, name));
        goto fail;
    }
    const unsigned char *data = header + header_len;
    size_t data_size = st->file_size - 8 - (size_t)header_len;

    size_t n_items = 0;
    for (const cJSON *item = root->child; item; item = item->next) ++n_items;
    if (n_items > MAX_TENSORS + 1) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: %zu header entries (at most %zu tensors)", path,
                         n_items, (size_t)MAX_TENSORS);
        goto fail;
    }
    st->tensors = calloc(n_items + 1, sizeof *st->tensors);
    st->by_name = calloc(n_items + 1, sizeof *st->by_name);
    if (!st->tensors || !st->by_name) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path);
        goto fail;
    }
    for (const cJSON *item = root->child; item; item = item->next) {
        if (strcmp(item->string, "__metadata__") == 0) {
            /* Only once: find_duplicate_key refused a second one. */
            s = parse_metadata(path, item, st, err, err_len);
            if (s != GRAF_SUCCESS) goto fail;
            continue;
        }
        graf_file_tensor *t = &st->tensors[st->count];
        s = parse_entry(path, item, data, data_size, t, err, err_len);
        if (s != GRAF_SUCCESS) goto fail;
        if (!(t->name = dup_str(item->string))) {
            s = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", path);
            goto fail;
        }
        st->count++;
    }
    if (st->count > MAX_TENSORS) {
        s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: %zu tensors (at most %zu)", path, st->count,
                         (size_t)MAX_TENSORS);
        goto fail;
    }
    qsort(st->tensors, st->count, sizeof *st->tensors, compare_offsets);
    s = check_coverage(path, st, data, data_size, err, err_len);
    if (s != GRAF_SUCCESS) goto fail;
    for (size_t i = 0; i < st->count; ++i) st->by_name[i] = &st->tensors[i];
    qsort(st->by_name, st->count, sizeof *st->by_name, compare_tensor_names);
    cJSON_Delete(root);
    *out = st;
    return GRAF_SUCCESS;

fail:
    cJSON_Delete(root);
    graf_safetensors_free(st);
    return s;
}

size_t graf_safetensors_count(const graf_safetensors *st) { return st ? st->count : 0; }

const graf_file_tensor *graf_safetensors_at(const graf_safetensors *st, size_t i)
{
    return st && i < st->count ? &st->tensors[i] : NULL;
}

const graf_file_tensor *graf_safetensors_find(const graf_safetensors *st, const char *name)
{
    if (!st || !name) return NULL;
    size_t lo = 0, hi = st->count; /* binary search over the name order */
    while (lo < hi) {
        size_t mid = lo + (hi - lo) / 2;
        const graf_file_tensor *t = st->by_name[mid];
        int c = strcmp(t->name, name);
        if (c == 0) return t;
        if (c < 0) lo = mid + 1;
        else hi = mid;
    }
    return NULL;
}

const char *graf_safetensors_metadata(const graf_safetensors *st, const char *key)
{
    if (!st || !key) return NULL;
    for (size_t i = 0; i < st->meta_count; ++i)
        if (strcmp(st->meta_keys[i], key) == 0) return st->meta_values[i];
    return NULL;
}

graf_status graf_file_tensor_to_f32(const graf_file_tensor *t, float *dst, size_t count, char *err,
                                    size_t err_len)
{
    if (!t || !dst) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "tensor_to_f32: NULL argument");
    if (t->numel != count)
        return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH, "tensor '%s' has %zu elements, expected %zu",
                            t->name, t->numel, count);
    const unsigned char *p = t->data;
    if (t->dtype == GRAF_FILE_F32) {
        memcpy(dst, p, count * 4);
    } else if (t->dtype == GRAF_FILE_F64) {
        for (size_t i = 0; i < count; ++i) {
            double v;
            memcpy(&v, p + 8 * i, 8);
            dst[i] = (float)v;
        }
    } else {
        return graf_io_fail(err, err_len, GRAF_ERROR_DTYPE_MISMATCH, "tensor '%s' is %s, expected F32 or F64",
                            t->name, graf_file_dtype_name(t->dtype));
    }
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------------------ writer */

typedef struct pending {
    char *name;
    graf_file_dtype dtype;
    int ndim;
    size_t shape[GRAF_FILE_MAX_DIMS];
    size_t nbytes;
    void *data;
} pending;

struct graf_safetensors_writer {
    pending *items;
    size_t count, cap;
    cJSON *metadata;
};

graf_status graf_safetensors_writer_new(graf_safetensors_writer **out)
{
    if (!out) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "safetensors_writer_new: out is NULL");
    *out = calloc(1, sizeof **out);
    return *out ? GRAF_SUCCESS : GRAF_ERROR_OUT_OF_HOST_MEMORY;
}

void graf_safetensors_writer_free(graf_safetensors_writer *w)
{
    if (!w) return;
    for (size_t i = 0; i < w->count; ++i) {
        free(w->items[i].name);
        free(w->items[i].data);
    }
    free(w->items);
    cJSON_Delete(w->metadata);
    free(w);
}

graf_status graf_safetensors_writer_add(graf_safetensors_writer *w, const char *name,
                                        graf_file_dtype dtype, int ndim, const size_t *shape,
                                        const void *data)
{
    if (!w || !name || (ndim > 0 && !shape))
        return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "safetensors_writer_add: NULL argument");
    if (!graf_file_dtype_size(dtype) || ndim < 0 || ndim > GRAF_FILE_MAX_DIMS || !strcmp(name, "__metadata__"))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "safetensors_writer_add: bad tensor '%s'", name);
    for (size_t i = 0; i < w->count; ++i)
        if (strcmp(w->items[i].name, name) == 0)
            return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "safetensors_writer_add: '%s' added twice", name);
    int ok = 1;
    size_t numel = 1;
    for (int i = 0; i < ndim; ++i) numel = graf_io_mul(numel, shape[i], &ok);
    size_t nbytes = graf_io_mul(numel, graf_file_dtype_size(dtype), &ok);
    if (!ok) return graf_fail(NULL, GRAF_ERROR_SIZE_OVERFLOW, "safetensors_writer_add: '%s' too large", name);
    if (nbytes && !data) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "safetensors_writer_add: '%s' data", name);
    if (w->count == w->cap) {
        size_t cap = w->cap ? 2 * w->cap : 32;
        pending *items = realloc(w->items, cap * sizeof *items);
        if (!items) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
        w->items = items;
        w->cap = cap;
    }
    pending *p = &w->items[w->count];
    memset(p, 0, sizeof *p);
    p->name = dup_str(name);
    p->data = malloc(nbytes ? nbytes : 1);
    if (!p->name || !p->data) {
        free(p->name);
        free(p->data);
        return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    }
    if (nbytes) memcpy(p->data, data, nbytes);
    p->dtype = dtype;
    p->ndim = ndim;
    for (int i = 0; i < ndim; ++i) p->shape[i] = shape[i];
    p->nbytes = nbytes;
    w->count++;
    return GRAF_SUCCESS;
}

graf_status graf_safetensors_writer_metadata(graf_safetensors_writer *w, const char *key, const char *value)
{
    if (!w || !key || !value) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "safetensors_writer_metadata");
    if (!w->metadata && !(w->metadata = cJSON_CreateObject())) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    cJSON_DeleteItemFromObjectCaseSensitive(w->metadata, key);
    return cJSON_AddStringToObject(w->metadata, key, value) ? GRAF_SUCCESS : GRAF_ERROR_OUT_OF_HOST_MEMORY;
}

graf_status graf_safetensors_writer_save(const graf_safetensors_writer *w, const char *path, char *err,
                                         size_t err_len)
{
    if (!w) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "safetensors_writer_save: writer is NULL");
    cJSON *root = cJSON_CreateObject();
    graf_status s = GRAF_SUCCESS;
    if (!root) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    if (w->metadata) cJSON_AddItemToObject(root, "__metadata__", cJSON_Duplicate(w->metadata, 1));
    size_t offset = 0;
    for (size_t i = 0; i < w->count && s == GRAF_SUCCESS; ++i) {
        const pending *p = &w->items[i];
        cJSON *e = cJSON_CreateObject(), *shape = cJSON_CreateArray(), *offs = cJSON_CreateArray();
        if (!e || !shape || !offs) s = GRAF_ERROR_OUT_OF_HOST_MEMORY;
        for (int d = 0; d < p->ndim && s == GRAF_SUCCESS; ++d)
            cJSON_AddItemToArray(shape, cJSON_CreateNumber((double)p->shape[d]));
        cJSON_AddItemToArray(offs, cJSON_CreateNumber((double)offset));
        cJSON_AddItemToArray(offs, cJSON_CreateNumber((double)(offset + p->nbytes)));
        cJSON_AddStringToObject(e, "dtype", dtype_names[p->dtype]);
        cJSON_AddItemToObject(e, "shape", shape);
        cJSON_AddItemToObject(e, "data_offsets", offs);
        cJSON_AddItemToObject(root, p->name, e);
        offset += p->nbytes;
    }
    char *json = s == GRAF_SUCCESS ? cJSON_PrintUnformatted(root) : NULL;
    cJSON_Delete(root);
    if (!json) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s: header", path ? path : "?");
    /* Pad the header with spaces to a multiple of 8 so the data is aligned. */
    size_t jlen = strlen(json), padded = (jlen + 7) / 8 * 8;
    char *header = malloc(padded);
    if (!header) {
        free(json);
        return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    }
    memcpy(header, json, jlen);
    memset(header + jlen, ' ', padded - jlen);
    free(json);
    unsigned char len8[8];
    for (int i = 0; i < 8; ++i) len8[i] = (unsigned char)((uint64_t)padded >> (8 * i));

    graf_io_piece *pieces = malloc((w->count + 2) * sizeof *pieces);
    if (!pieces) {
        free(header);
        return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    }
    pieces[0] = (graf_io_piece){len8, 8};
    pieces[1] = (graf_io_piece){header, padded};
    for (size_t i = 0; i < w->count; ++i) pieces[i + 2] = (graf_io_piece){w->items[i].data, w->items[i].nbytes};
    s = graf_io_write_atomic(path, pieces, w->count + 2, err, err_len);
    free(pieces);
    free(header);
    return s;
}
