/* image_folder.c — a folder of images for GRAF training (graf_cl/image_folder.h):
 * the sorted file list, GRAF's preprocessing of each file (io/image_resize.cpp),
 * and where the 8-bit images live: all on the device, or a bounded LRU host
 * cache feeding a per-gather staging buffer. */
#include "../internal.h"
#include "../io/files.h"
#include "../io/image_resize.h"

#include <dirent.h>
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#define MAX_IMSIZE 8192u
#define MAX_DEPTH 64     /* folder nesting; deeper is a symlink loop in practice */
#define UPLOAD_CHUNK_BYTES ((size_t)16 << 20)
#define NO_SLOT SIZE_MAX /* end of the LRU list */

struct graf_image_folder {
    graf_context *ctx;
    char *root;      /* options.path */
    int single_file; /* root is the one image */
    unsigned imsize, center_crop;
    size_t image_bytes; /* imsize² · 3 */
    char **files;       /* relative paths, byte-wise sorted */
    size_t count;
    int resident;
    /* Device: every image (resident) or the last gather's B images (staging). */
    cl_mem images;
    size_t images_capacity; /* images the buffer holds */
    cl_mem indices;
    size_t indices_capacity;
    /* Streaming only: the LRU cache (most recent at head) and the host batch. */
    unsigned char **cached; /* [count], NULL when not cached */
    size_t *prev, *next;    /* [count], the LRU links */
    size_t head, tail, cache_used, cache_capacity;
    unsigned char *batch;
    size_t batch_capacity;
    cl_uint *index_scratch;
    size_t index_scratch_capacity;
    size_t *miss_index; /* a gather's distinct misses and their batch slots */
    unsigned char **miss_out;
    size_t miss_index_capacity, miss_out_capacity;
};

graf_image_folder_options graf_image_folder_options_default(void)
{
    graf_image_folder_options o;
    memset(&o, 0, sizeof o);
    o.imsize = 64;
    o.max_device_bytes = (size_t)1 << 30;
    o.max_host_bytes = (size_t)2 << 30;
    return o;
}

/* ------------------------------------------------------------ the file list */

typedef struct file_list {
    char **names;
    size_t count, capacity;
} file_list;

static int has_image_extension(const char *name)
{
    static const char *const known[] = {".png", ".jpg", ".jpeg", ".exr", ".tif", ".tiff", ".bmp"};
    const char *dot = strrchr(name, '.');
    if (!dot) return 0;
    for (size_t i = 0; i < sizeof known / sizeof *known; ++i) {
        const char *a = dot, *b = known[i];
        while (*a && *b && (*a | 0x20) == *b) ++a, ++b; /* ASCII case-insensitive ('.' | 0x20 == '.') */
        if (!*a && !*b) return 1;
    }
    return 0;
}

static char *join(const char *a, const char *b)
{
    size_t la = strlen(a), lb = strlen(b);
    char *s = malloc(la + lb + 2);
    if (!s) return NULL;
    memcpy(s, a, la);
    s[la] = '/';
    memcpy(s + la + 1, b, lb + 1);
    return s;
}

static graf_status list_push(file_list *l, char *name, char *err, size_t err_len)
{
    if (l->count == l->capacity) {
        size_t cap = l->capacity ? 2 * l->capacity : 256;
        char **n = realloc(l->names, cap * sizeof *n);
        if (!n) {
            free(name);
            return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory for the file list");
        }
        l->names = n;
        l->capacity = cap;
    }
    l->names[l->count++] = name;
    return GRAF_SUCCESS;
}

/* Folders already open above this one (device, inode): a symlink back up is skipped. */
typedef struct ancestor {
    dev_t dev;
    ino_t ino;
    const struct ancestor *up;
} ancestor;

static graf_status walk(const char *root, const char *rel, const ancestor *up, int depth, file_list *l,
                        char *err, size_t err_len)
{
    char *dir_path = rel ? join(root, rel) : strdup(root);
    if (!dir_path) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
    struct stat sb;
    DIR *d = stat(dir_path, &sb) == 0 ? opendir(dir_path) : NULL;
    if (!d) {
        graf_status st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: cannot open the folder (%s)", dir_path,
                                      strerror(errno));
        free(dir_path);
        return st;
    }
    ancestor here = {sb.st_dev, sb.st_ino, up};
    graf_status st = GRAF_SUCCESS;
    struct dirent *e;
    while (!st && (e = readdir(d))) {
        if (e->d_name[0] == '.') continue; /* hidden, ".", ".." */
        char *child_rel = rel ? join(rel, e->d_name) : strdup(e->d_name);
        char *child_path = child_rel ? join(root, child_rel) : NULL;
        struct stat cs;
        if (!child_rel || !child_path) {
            st = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
        } else if (stat(child_path, &cs) != 0) {
            /* A dangling symlink: not an image we could read. */
            if (has_image_extension(e->d_name))
                st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: cannot open (%s)", child_path, strerror(errno));
        } else if (S_ISDIR(cs.st_mode)) {
            int loop = 0;
            for (const ancestor *a = &here; a; a = a->up) loop |= a->dev == cs.st_dev && a->ino == cs.st_ino;
            if (!loop && depth >= MAX_DEPTH)
                st = graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: folders nested deeper than %d", child_path,
                                  MAX_DEPTH);
            else if (!loop)
                st = walk(root, child_rel, &here, depth + 1, l, err, err_len);
        } else if (S_ISREG(cs.st_mode) && has_image_extension(e->d_name)) {
            st = list_push(l, child_rel, err, err_len);
            child_rel = NULL; /* the list owns it */
        }
        free(child_rel);
        free(child_path);
    }
    closedir(d);
    free(dir_path);
    return st;
}

static int compare_names(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b); /* byte-wise: the dataset order */
}

static graf_status list_files(graf_image_folder *ds, char *err, size_t err_len)
{
    struct stat sb;
    if (stat(ds->root, &sb) != 0)
        return graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: no such image folder or file (%s)", ds->root,
                            strerror(errno));
    file_list l = {0};
    graf_status st;
    if (S_ISDIR(sb.st_mode)) {
        st = walk(ds->root, NULL, NULL, 0, &l, err, err_len);
    } else {
        /* One image: its name, without the folders, is its dataset name. */
        const char *slash = strrchr(ds->root, '/');
        char *name = strdup(slash ? slash + 1 : ds->root);
        st = name ? list_push(&l, name, err, err_len)
                  : graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
        ds->single_file = 1;
    }
    ds->files = l.names;
    ds->count = l.count;
    if (st) return st;
    if (!l.count)
        return graf_io_fail(err, err_len, GRAF_ERROR_IO,
                            "%s: no images in this folder or below (looked for .png .jpg .jpeg .exr .tif .tiff .bmp; "
                            "hidden files skipped)",
                            ds->root);
    qsort(ds->files, ds->count, sizeof *ds->files, compare_names);
    return GRAF_SUCCESS;
}

/* -------------------------------------------------------------- decoding */

static graf_status decode(graf_image_folder *ds, size_t i, unsigned char *rgb, char *err, size_t err_len)
{
    if (ds->single_file) return graf_image_read_graf(ds->root, ds->center_crop, ds->imsize, rgb, err, err_len);
    char *path = join(ds->root, ds->files[i]);
    if (!path) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
    graf_status st = graf_image_read_graf(path, ds->center_crop, ds->imsize, rgb, err, err_len);
    free(path);
    return st;
}

/* ------------------------------------------------------ device buffers */

static graf_status cl_fail(char *err, size_t err_len, cl_int e, const char *what)
{
    return graf_io_fail(err, err_len, (graf_status)e, "image_folder: %s failed (%s)", what,
                        graf_status_string((graf_status)e));
}

/* Makes *buf hold at least bytes (contents are not kept when it grows). */
static graf_status ensure_buffer(graf_image_folder *ds, cl_mem *buf, size_t *capacity, size_t want, size_t unit,
                                 const char *what, char *err, size_t err_len)
{
    if (*buf && *capacity >= want) return GRAF_SUCCESS;
    if (want > SIZE_MAX / unit)
        return graf_io_fail(err, err_len, GRAF_ERROR_SIZE_OVERFLOW, "image_folder: %s: %zu × %zu bytes overflows", what,
                            want, unit);
    if (*buf) clReleaseMemObject(*buf);
    *buf = NULL;
    *capacity = 0;
    cl_int e;
    *buf = clCreateBuffer(ds->ctx->context, CL_MEM_READ_ONLY, want * unit, NULL, &e);
    if (e != CL_SUCCESS) {
        *buf = NULL;
        return cl_fail(err, err_len, e, what);
    }
    *capacity = want;
    return GRAF_SUCCESS;
}

static graf_status upload(graf_image_folder *ds, cl_mem buf, size_t offset, size_t bytes, const void *host,
                          const char *what, char *err, size_t err_len)
{
    cl_int e = clEnqueueWriteBuffer(ds->ctx->queue, buf, CL_TRUE, offset, bytes, host, 0, NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : cl_fail(err, err_len, e, what);
}

/* Images idx[0..n) into out[0..n), decoded in parallel. */
static graf_status decode_list(graf_image_folder *ds, const size_t *idx, size_t n, unsigned char *const *out,
                               char *err, size_t err_len)
{
    if (!n) return GRAF_SUCCESS; /* a gather with no misses */
    if (ds->single_file) {
        graf_status st = GRAF_SUCCESS;
        for (size_t k = 0; k < n && !st; ++k) st = decode(ds, idx[k], out[k], err, err_len);
        return st;
    }
    char **paths = calloc(n, sizeof *paths);
    graf_status st = paths ? GRAF_SUCCESS
                           : graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
    for (size_t k = 0; k < n && !st; ++k)
        if (!(paths[k] = join(ds->root, ds->files[idx[k]])))
            st = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
    if (!st)
        st = graf_image_read_graf_many((const char *const *)paths, n, ds->center_crop, ds->imsize, out, err, err_len);
    for (size_t k = 0; paths && k < n; ++k) free(paths[k]);
    free(paths);
    return st;
}

/* Images first … first+n−1 into rgb (n consecutive images). */
static graf_status decode_range(graf_image_folder *ds, size_t first, size_t n, unsigned char *rgb, char *err,
                                size_t err_len)
{
    size_t *idx = malloc(n * sizeof *idx);
    unsigned char **out = malloc(n * sizeof *out);
    graf_status st = idx && out ? GRAF_SUCCESS
                                : graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory");
    for (size_t k = 0; k < n && !st; ++k) idx[k] = first + k, out[k] = rgb + k * ds->image_bytes;
    if (!st) st = decode_list(ds, idx, n, out, err, err_len);
    free(idx);
    free(out);
    return st;
}

/* Images per decoding chunk at open: a bounded host buffer. */
static size_t chunk_images(const graf_image_folder *ds)
{
    size_t chunk = UPLOAD_CHUNK_BYTES / ds->image_bytes;
    if (chunk < 1) chunk = 1;
    return chunk > ds->count ? ds->count : chunk;
}

/* Decodes every image once, chunk by chunk, into the resident buffer. */
static graf_status load_resident(graf_image_folder *ds, char *err, size_t err_len)
{
    graf_status st = ensure_buffer(ds, &ds->images, &ds->images_capacity, ds->count, ds->image_bytes,
                                   "allocating the dataset on the device", err, err_len);
    if (st) return st;
    const size_t chunk = chunk_images(ds);
    unsigned char *host = malloc(chunk * ds->image_bytes);
    if (!host) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory for uploads");
    for (size_t first = 0; first < ds->count && !st; first += chunk) {
        size_t n = ds->count - first < chunk ? ds->count - first : chunk;
        st = decode_range(ds, first, n, host, err, err_len);
        if (!st)
            st = upload(ds, ds->images, first * ds->image_bytes, n * ds->image_bytes, host, "uploading the dataset",
                        err, err_len);
    }
    free(host);
    return st;
}

/* ------------------------------------------------------ the LRU host cache */

static void lru_unlink(graf_image_folder *ds, size_t i)
{
    if (ds->prev[i] != NO_SLOT) ds->next[ds->prev[i]] = ds->next[i];
    else ds->head = ds->next[i];
    if (ds->next[i] != NO_SLOT) ds->prev[ds->next[i]] = ds->prev[i];
    else ds->tail = ds->prev[i];
    ds->prev[i] = ds->next[i] = NO_SLOT;
}

static void lru_push_front(graf_image_folder *ds, size_t i)
{
    ds->prev[i] = NO_SLOT;
    ds->next[i] = ds->head;
    if (ds->head != NO_SLOT) ds->prev[ds->head] = i;
    ds->head = i;
    if (ds->tail == NO_SLOT) ds->tail = i;
}

/* Image i's cached pixels (it becomes the most recent), or NULL. */
static const unsigned char *cache_touch(graf_image_folder *ds, size_t i)
{
    if (!ds->cached[i]) return NULL;
    lru_unlink(ds, i);
    lru_push_front(ds, i);
    return ds->cached[i];
}

/* Caches a copy of image i (not cached yet), evicting the least recently
 * used when full; nothing when there is no cache. */
static graf_status cache_put(graf_image_folder *ds, size_t i, const unsigned char *pixels, char *err, size_t err_len)
{
    if (!ds->cache_capacity) return GRAF_SUCCESS;
    unsigned char *slot;
    if (ds->cache_used == ds->cache_capacity) {
        size_t victim = ds->tail;
        lru_unlink(ds, victim);
        slot = ds->cached[victim];
        ds->cached[victim] = NULL;
        --ds->cache_used;
    } else if (!(slot = malloc(ds->image_bytes))) {
        return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory for the image cache");
    }
    memcpy(slot, pixels, ds->image_bytes);
    ds->cached[i] = slot;
    ++ds->cache_used;
    lru_push_front(ds, i);
    return GRAF_SUCCESS;
}

/* Streaming: batch slot b ← image indices[b]. Hits are copied from the
 * cache; the misses (each distinct image once) are decoded together, in
 * parallel, straight into their first slot, then cached. */
static graf_status fill_batch(graf_image_folder *ds, const uint32_t *indices, size_t B, char *err, size_t err_len)
{
    size_t m = 0; /* distinct misses so far: miss_index[k] → miss_out[k] (a batch slot) */
    for (size_t b = 0; b < B; ++b) {
        unsigned char *dst = ds->batch + b * ds->image_bytes;
        const unsigned char *hit = cache_touch(ds, indices[b]);
        if (hit) {
            memcpy(dst, hit, ds->image_bytes);
            continue;
        }
        size_t k = 0;
        while (k < m && ds->miss_index[k] != indices[b]) ++k;
        if (k == m) ds->miss_index[m] = indices[b], ds->miss_out[m++] = dst;
    }
    graf_status st = decode_list(ds, ds->miss_index, m, ds->miss_out, err, err_len);
    for (size_t k = 0; k < m && !st; ++k) st = cache_put(ds, ds->miss_index[k], ds->miss_out[k], err, err_len);
    /* Repeats of a missed image in this batch copy its first slot. */
    for (size_t b = 0; b < B && !st; ++b) {
        unsigned char *dst = ds->batch + b * ds->image_bytes;
        for (size_t k = 0; k < m; ++k)
            if (ds->miss_index[k] == indices[b] && ds->miss_out[k] != dst) memcpy(dst, ds->miss_out[k], ds->image_bytes);
    }
    return st;
}

/* Streaming: every file decoded once at open (so a bad file fails now, not
 * hours into training), the first cache_capacity kept. */
static graf_status open_streaming(graf_image_folder *ds, size_t max_host_bytes, char *err, size_t err_len)
{
    ds->cache_capacity = max_host_bytes / ds->image_bytes;
    if (ds->cache_capacity > ds->count) ds->cache_capacity = ds->count;
    ds->cached = calloc(ds->count, sizeof *ds->cached);
    ds->prev = malloc(ds->count * sizeof *ds->prev);
    ds->next = malloc(ds->count * sizeof *ds->next);
    const size_t chunk = chunk_images(ds);
    unsigned char *host = malloc(chunk * ds->image_bytes);
    if (!ds->cached || !ds->prev || !ds->next || !host) {
        free(host);
        return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory for the cache");
    }
    for (size_t i = 0; i < ds->count; ++i) ds->prev[i] = ds->next[i] = NO_SLOT;
    ds->head = ds->tail = NO_SLOT;
    graf_status st = GRAF_SUCCESS;
    for (size_t first = 0; first < ds->count && !st; first += chunk) {
        size_t n = ds->count - first < chunk ? ds->count - first : chunk;
        st = decode_range(ds, first, n, host, err, err_len);
        for (size_t k = 0; k < n && !st && ds->cache_used < ds->cache_capacity; ++k)
            st = cache_put(ds, first + k, host + k * ds->image_bytes, err, err_len);
    }
    free(host);
    return st;
}

/* ------------------------------------------------------------ public API */

graf_status graf_image_folder_open(graf_context *ctx, const graf_image_folder_options *o, graf_image_folder **out,
                                   char *err, size_t err_len)
{
    if (err && err_len) err[0] = '\0';
    if (!out) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_folder_open: out is NULL");
    *out = NULL;
    if (!ctx || !o || !o->path)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_folder_open: NULL context, options or path");
    if (o->imsize < 1 || o->imsize > MAX_IMSIZE)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s: imsize %u is impossible (must be 1 … %u)", o->path,
                            o->imsize, MAX_IMSIZE);
    if (o->center_crop > (1u << 16))
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s: center_crop %u is impossible (must be 0 … %u)",
                            o->path, o->center_crop, 1u << 16);
    graf_image_folder *ds = calloc(1, sizeof *ds);
    if (!ds || !(ds->root = strdup(o->path))) {
        free(ds);
        return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder_open: no memory");
    }
    ds->ctx = ctx;
    ds->imsize = o->imsize;
    ds->center_crop = o->center_crop;
    ds->image_bytes = (size_t)o->imsize * o->imsize * 3;
    graf_status st = list_files(ds, err, err_len);
    if (!st) {
        int ok = 1;
        size_t total = graf_io_mul(ds->count, ds->image_bytes, &ok);
        cl_ulong max_alloc = 0;
        clGetDeviceInfo(ctx->device, CL_DEVICE_MAX_MEM_ALLOC_SIZE, sizeof max_alloc, &max_alloc, NULL);
        ds->resident = ok && total <= o->max_device_bytes && (cl_ulong)total <= max_alloc;
        st = ds->resident ? load_resident(ds, err, err_len) : open_streaming(ds, o->max_host_bytes, err, err_len);
    }
    if (st) {
        graf_image_folder_release(ds);
        return st;
    }
    *out = ds;
    return GRAF_SUCCESS;
}

void graf_image_folder_release(graf_image_folder *ds)
{
    if (!ds) return;
    if (ds->images) clReleaseMemObject(ds->images);
    if (ds->indices) clReleaseMemObject(ds->indices);
    for (size_t i = 0; i < ds->count; ++i) {
        free(ds->files[i]);
        if (ds->cached) free(ds->cached[i]);
    }
    free(ds->files);
    free(ds->cached);
    free(ds->prev);
    free(ds->next);
    free(ds->batch);
    free(ds->index_scratch);
    free(ds->miss_index);
    free(ds->miss_out);
    free(ds->root);
    free(ds);
}

size_t graf_image_folder_count(const graf_image_folder *ds) { return ds ? ds->count : 0; }

const char *graf_image_folder_file(const graf_image_folder *ds, size_t index)
{
    return ds && index < ds->count ? ds->files[index] : NULL;
}

int graf_image_folder_resident(const graf_image_folder *ds) { return ds ? ds->resident : 0; }

/* where: " (batch entry 3)" or "". */
static graf_status check_index(const graf_image_folder *ds, size_t index, const char *where, char *err,
                               size_t err_len)
{
    if (index < ds->count) return GRAF_SUCCESS;
    return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                        "%s: image index %zu%s is out of range: the dataset has %zu images", ds->root, index, where,
                        ds->count);
}

static graf_status grow_host(void **p, size_t *capacity, size_t want, size_t unit, char *err, size_t err_len)
{
    if (*capacity >= want) return GRAF_SUCCESS;
    if (want > SIZE_MAX / unit)
        return graf_io_fail(err, err_len, GRAF_ERROR_SIZE_OVERFLOW, "image_folder: a batch of %zu overflows", want);
    void *n = realloc(*p, want * unit);
    if (!n) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "image_folder: no memory for a batch");
    *p = n;
    *capacity = want;
    return GRAF_SUCCESS;
}

graf_status graf_image_folder_gather(graf_image_folder *ds, const uint32_t *indices, size_t B,
                                     graf_image_folder_view *view, char *err, size_t err_len)
{
    if (err && err_len) err[0] = '\0';
    if (!ds || !indices || !view)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_folder_gather: NULL dataset, indices or view");
    if (B < 1) return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, "%s: gather of 0 images", ds->root);
    for (size_t b = 0; b < B; ++b) {
        if (indices[b] < ds->count) continue;
        char where[48];
        snprintf(where, sizeof where, " (batch entry %zu)", b);
        return check_index(ds, indices[b], where, err, err_len);
    }
    graf_status st = grow_host((void **)&ds->index_scratch, &ds->index_scratch_capacity, B, sizeof(cl_uint), err,
                               err_len);
    if (!st)
        st = ensure_buffer(ds, &ds->indices, &ds->indices_capacity, B, sizeof(cl_uint), "allocating the index buffer",
                           err, err_len);
    if (!st && !ds->resident) {
        st = grow_host((void **)&ds->batch, &ds->batch_capacity, B, ds->image_bytes, err, err_len);
        if (!st) st = grow_host((void **)&ds->miss_index, &ds->miss_index_capacity, B, sizeof(size_t), err, err_len);
        if (!st) st = grow_host((void **)&ds->miss_out, &ds->miss_out_capacity, B, sizeof(unsigned char *), err, err_len);
        if (!st)
            st = ensure_buffer(ds, &ds->images, &ds->images_capacity, B, ds->image_bytes,
                               "allocating the staging buffer", err, err_len);
        if (!st) st = fill_batch(ds, indices, B, err, err_len);
        if (!st) st = upload(ds, ds->images, 0, B * ds->image_bytes, ds->batch, "uploading a batch", err, err_len);
    }
    if (st) return st;
    /* The patch kernel reads image indices[b] of the view: the dataset index
     * when resident, the staging slot b when streaming. */
    for (size_t b = 0; b < B; ++b) ds->index_scratch[b] = ds->resident ? (cl_uint)indices[b] : (cl_uint)b;
    st = upload(ds, ds->indices, 0, B * sizeof(cl_uint), ds->index_scratch, "uploading indices", err, err_len);
    if (st) return st;
    memset(view, 0, sizeof *view);
    view->images = ds->images;
    view->images_offset = 0;
    view->nhwc[0] = ds->resident ? ds->count : B;
    view->nhwc[1] = view->nhwc[2] = ds->imsize;
    view->nhwc[3] = 3;
    view->indices = ds->indices;
    view->indices_offset = 0;
    return GRAF_SUCCESS;
}

graf_status graf_image_folder_read(graf_image_folder *ds, size_t index, unsigned char *rgb, char *err,
                                   size_t err_len)
{
    if (err && err_len) err[0] = '\0';
    if (!ds || !rgb) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "image_folder_read: NULL dataset or output");
    graf_status st = check_index(ds, index, "", err, err_len);
    if (st) return st;
    if (ds->resident) {
        cl_int e = clEnqueueReadBuffer(ds->ctx->queue, ds->images, CL_TRUE, index * ds->image_bytes, ds->image_bytes,
                                       rgb, 0, NULL, NULL);
        return e == CL_SUCCESS ? GRAF_SUCCESS : cl_fail(err, err_len, e, "reading an image back");
    }
    const unsigned char *hit = cache_touch(ds, index);
    if (hit) {
        memcpy(rgb, hit, ds->image_bytes);
        return GRAF_SUCCESS;
    }
    st = decode(ds, index, rgb, err, err_len);
    return st ? st : cache_put(ds, index, rgb, err, err_len);
}
