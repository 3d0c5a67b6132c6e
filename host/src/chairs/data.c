/* data.c — Aubry-layout chair renders (graf-cl dataset chairs) for the chairs
 * generator: every <model>/renders/image_VVV_pEEE_tAAA_rDDD.png with its
 * mask_… beside it, packed as uint8 RGBA (mask in alpha) and kept on the
 * device, with each view's labels and the held-out split. */
#include "chairs_internal.h"

#include <dirent.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct ch_file {
    unsigned view, elevation, azimuth_label;
    char name[96];
} ch_file;

static int by_view(const void *a, const void *b)
{
    const ch_file *x = a, *y = b;
    return (x->view > y->view) - (x->view < y->view);
}

static graf_status fail(char *err, size_t len, graf_status st, const char *fmt, const char *a, const char *b)
{
    if (err && len) snprintf(err, len, fmt, a, b);
    return st;
}

static int by_name(const void *a, const void *b) { return strcmp(*(char *const *)a, *(char *const *)b); }

/* Sorted model folders (those with a renders/ folder). */
static graf_status list_models(const char *dir, char ***names, size_t *count, char *err, size_t len)
{
    DIR *d = opendir(dir);
    if (!d) return fail(err, len, GRAF_ERROR_IO, "chairs data: cannot open folder '%s'%s", dir, "");
    size_t n = 0, cap = 0;
    char **out = NULL;
    struct dirent *e;
    char path[4096];
    while ((e = readdir(d))) {
        if (e->d_name[0] == '.') continue;
        snprintf(path, sizeof path, "%s/%s/renders", dir, e->d_name);
        DIR *r = opendir(path);
        if (!r) continue;
        closedir(r);
        if (n == cap) {
            cap = cap ? 2 * cap : 64;
            char **grown = realloc(out, cap * sizeof *out);
            if (!grown) break;
            out = grown;
        }
        out[n++] = strdup(e->d_name);
    }
    closedir(d);
    if (!n) {
        free(out);
        return fail(err, len, GRAF_ERROR_IO, "chairs data: '%s' has no <model>/renders folders (graf-cl dataset chairs "
                                             "--layout aubry writes them)%s", dir, "");
    }
    qsort(out, n, sizeof *out, by_name);
    *names = out;
    *count = n;
    return GRAF_SUCCESS;
}

/* The model's image_*.png files, sorted by view index. */
static graf_status list_views(const char *renders, ch_file **files, size_t *count, char *err, size_t len)
{
    DIR *d = opendir(renders);
    if (!d) return fail(err, len, GRAF_ERROR_IO, "chairs data: cannot open '%s'%s", renders, "");
    size_t n = 0, cap = 0;
    ch_file *out = NULL;
    struct dirent *e;
    while ((e = readdir(d))) {
        unsigned v, p, t, r;
        char tail[8];
        if (sscanf(e->d_name, "image_%u_p%u_t%u_r%u%7s", &v, &p, &t, &r, tail) != 5 || strcmp(tail, ".png")) continue;
        if (n == cap) {
            cap = cap ? 2 * cap : 64;
            ch_file *grown = realloc(out, cap * sizeof *out);
            if (!grown) break;
            out = grown;
        }
        out[n] = (ch_file){v, p, t, ""};
        snprintf(out[n].name, sizeof out[n].name, "%s", e->d_name + strlen("image_"));
        ++n;
    }
    closedir(d);
    if (!n) {
        free(out);
        return fail(err, len, GRAF_ERROR_IO, "chairs data: no image_VVV_pEEE_tAAA_rDDD.png in '%s'%s", renders, "");
    }
    qsort(out, n, sizeof *out, by_view);
    *files = out;
    *count = n;
    return GRAF_SUCCESS;
}

void graf_chairs_data_release(graf_chairs_data *d)
{
    if (!d) return;
    if (d->images) clReleaseMemObject(d->images);
    for (size_t i = 0; i < d->classes; ++i) free(d->model_names ? d->model_names[i] : NULL);
    free(d->model_names);
    free(d->views);
    free(d->host);
    free(d);
}

graf_status graf_chairs_data_open(graf_context *ctx, const char *dir, graf_chairs_split split,
                                  graf_chairs_data **out, char *err, size_t len)
{
    if (!ctx || !dir || !out) return fail(err, len, GRAF_ERROR_NULL_HANDLE, "chairs data: NULL argument%s%s", "", "");
    if (split != GRAF_CHAIRS_SPLIT_DEFAULT && split != GRAF_CHAIRS_SPLIT_INTERPOLATION)
        return fail(err, len, GRAF_ERROR_CONFIG, "chairs data: unknown split%s%s", "", "");
    *out = NULL;
    graf_chairs_data *d = calloc(1, sizeof *d);
    if (!d) return fail(err, len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs data: out of memory%s%s", "", "");
    d->split = split;
    graf_status st = list_models(dir, &d->model_names, &d->classes, err, len);
    char path[4096], mpath[4096 + 128];
    for (size_t m = 0; m < d->classes && !st; ++m) {
        snprintf(path, sizeof path, "%s/%s/renders", dir, d->model_names[m]);
        ch_file *files = NULL;
        size_t n = 0;
        if ((st = list_views(path, &files, &n, err, len))) break;
        /* Azimuth index k: rank among the model's views of the same elevation. */
        for (size_t i = 0; i < n && !st; ++i) {
            unsigned k = 0, n_az = 0;
            for (size_t j = 0; j < n; ++j)
                if (files[j].elevation == files[i].elevation) {
                    if (j < i) ++k;
                    ++n_az;
                }
            unsigned elevs[64], n_elev = 0, e_rank = 0; /* elevation index: distinct smaller ones */
            for (size_t j = 0; j < n; ++j) {
                unsigned seen = 0;
                for (unsigned q = 0; q < n_elev; ++q) seen |= elevs[q] == files[j].elevation;
                if (!seen && n_elev < 64) elevs[n_elev++] = files[j].elevation;
            }
            for (unsigned q = 0; q < n_elev; ++q) e_rank += elevs[q] < files[i].elevation;
            snprintf(mpath, sizeof mpath, "%s/image_%s", path, files[i].name);
            graf_image img = {0}, mask = {0};
            char ierr[512];
            if ((st = graf_image_read(mpath, 3, &img, ierr, sizeof ierr))) {
                fail(err, len, st, "chairs data: %s%s", ierr, "");
                break;
            }
            snprintf(mpath, sizeof mpath, "%s/mask_%s", path, files[i].name);
            if ((st = graf_image_read(mpath, 1, &mask, ierr, sizeof ierr))) {
                graf_image_free(&img);
                fail(err, len, st, "chairs data: %s (each image needs its mask_ file)%s", ierr, "");
                break;
            }
            if (!d->side) d->side = (size_t)img.width;
            if (img.width != img.height || (size_t)img.width != d->side || mask.width != img.width ||
                mask.height != img.height) {
                graf_image_free(&img);
                graf_image_free(&mask);
                st = fail(err, len, GRAF_ERROR_PARSE, "chairs data: '%s' is not a square image of the data's size "
                          "(or its mask differs)%s", mpath, "");
                break;
            }
            if (d->count == d->cap) {
                size_t cap = d->cap ? 2 * d->cap : 256;
                ch_view *gv = realloc(d->views, cap * sizeof *gv);
                unsigned char *gh = gv ? realloc(d->host, cap * d->side * d->side * 4) : NULL;
                if (gv) d->views = gv;
                if (gh) d->host = gh;
                if (!gv || !gh) {
                    graf_image_free(&img);
                    graf_image_free(&mask);
                    st = fail(err, len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs data: out of memory%s%s", "", "");
                    break;
                }
                d->cap = cap;
            }
            ch_view *v = &d->views[d->count];
            v->model = (unsigned)m;
            v->elevation = files[i].elevation;
            v->azimuth = 360.0 * k / n_az;
            v->azimuth_index = k;
            v->elevation_index = e_rank;
            v->heldout = split == GRAF_CHAIRS_SPLIT_INTERPOLATION ? (k % 2 == 1) : ((k + 3 * e_rank) % 8 == 0);
            unsigned char *px = d->host + d->count * d->side * d->side * 4;
            for (size_t p = 0; p < d->side * d->side; ++p) {
                memcpy(px + 4 * p, img.pixels + 3 * p, 3);
                px[4 * p + 3] = mask.pixels[p];
            }
            graf_image_free(&img);
            graf_image_free(&mask);
            d->count++;
        }
        free(files);
    }
    if (!st) {
        cl_int e;
        d->images = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR,
                                   d->count * d->side * d->side * 4, d->host, &e);
        if (e != CL_SUCCESS) st = fail(err, len, (graf_status)e, "chairs data: cannot upload the images%s%s", "", "");
    }
    if (st) {
        graf_chairs_data_release(d);
        return st;
    }
    for (size_t i = 0; i < d->count; ++i) d->n_heldout += d->views[i].heldout;
    *out = d;
    return GRAF_SUCCESS;
}

size_t graf_chairs_data_classes(const graf_chairs_data *d) { return d ? d->classes : 0; }
size_t graf_chairs_data_count(const graf_chairs_data *d) { return d ? d->count : 0; }
size_t graf_chairs_data_side(const graf_chairs_data *d) { return d ? d->side : 0; }
const char *graf_chairs_data_model(const graf_chairs_data *d, size_t m)
{
    return d && m < d->classes ? d->model_names[m] : NULL;
}

graf_status graf_chairs_data_view(const graf_chairs_data *d, size_t i, graf_chairs_view *out)
{
    if (!d || !out || i >= d->count) return GRAF_ERROR_INVALID_ARGUMENT;
    const ch_view *v = &d->views[i];
    out->model = v->model;
    out->elevation = v->elevation;
    out->azimuth = v->azimuth;
    out->heldout = v->heldout;
    return GRAF_SUCCESS;
}

const unsigned char *graf_chairs_data_pixels(const graf_chairs_data *d, size_t i)
{
    return d && i < d->count ? d->host + i * d->side * d->side * 4 : NULL;
}
