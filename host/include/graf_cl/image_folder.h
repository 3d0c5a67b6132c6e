/* graf_cl/image_folder.h — image folders for GRAF training. Include <graf_cl.h>.
 *
 *     graf_image_folder_options o = graf_image_folder_options_default();
 *     o.path = "data/chairs"; o.imsize = 64;
 *     graf_image_folder *ds;
 *     if (graf_image_folder_open(ctx, &o, &ds, err, sizeof err)) { puts(err); ... }
 *     uint32_t idx[8] = {...};
 *     graf_image_folder_view v;
 *     graf_image_folder_gather(ds, idx, 8, &v, err, sizeof err);
 *     graf_patch_extract_u8(ctx, v.images, v.images_offset, v.nhwc, &params,
 *                           v.indices, v.indices_offset, &patches, NULL);
 *
 * A dataset is every PNG / JPEG / EXR / TIFF / BMP file below `path`
 * (recursive; hidden files and folders skipped), in byte-wise sorted order
 * of the path relative to `path` — that order is the dataset index the
 * trainer's draws and the checkpoint's `dataset.files` metadata use.
 * Each image goes through GRAF's torchvision pipeline (graf.md §5):
 * optional CenterCrop(center_crop), then Resize(imsize) (the shorter side
 * to imsize, bilinear, then a centre crop to imsize × imsize), stored as
 * 8-bit RGB (alpha composited on white: GRAF's preprocessing of CUB; grey
 * replicated). Random horizontal flips are not applied here: the trainer
 * draws them (keyed by its RNG) and mirrors the patch instead.
 *
 * Memory: when N·imsize²·3 bytes fit in max_device_bytes the whole dataset
 * is uploaded once and gather() only writes the index buffer; otherwise the
 * images stay in a host cache bounded by max_host_bytes (least recently
 * used; re-read from disk on a miss) and gather() uploads the B requested
 * images into a staging buffer. Either way the view is valid until the next
 * gather() or release.
 *
 * Errors: an empty folder, an unreadable or corrupt file (named), an image
 * smaller than center_crop — one line in err, GRAF_ERROR_IO/PARSE/CONFIG.
 */
#ifndef GRAF_CL_IMAGE_FOLDER_H
#define GRAF_CL_IMAGE_FOLDER_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct graf_image_folder_options {
    const char *path;        /* folder (recursive) or a single image file */
    unsigned imsize;         /* output side (GRAF data.imsize) */
    unsigned center_crop;    /* 0: none; else CenterCrop(center_crop) before the resize (celebA: 108) */
    size_t max_device_bytes; /* resident on the device up to this size (default 1 GiB) */
    size_t max_host_bytes;   /* host cache bound when streaming (default 2 GiB) */
} graf_image_folder_options;

GRAF_API graf_image_folder_options graf_image_folder_options_default(void);

typedef struct graf_image_folder graf_image_folder;

GRAF_API graf_status graf_image_folder_open(graf_context *ctx, const graf_image_folder_options *options,
                                       graf_image_folder **out, char *err, size_t err_len);
GRAF_API void graf_image_folder_release(graf_image_folder *ds);

GRAF_API size_t graf_image_folder_count(const graf_image_folder *ds);
/* The i-th file's path relative to options.path (the dataset order). */
GRAF_API const char *graf_image_folder_file(const graf_image_folder *ds, size_t index);
/* 1 when every image lives on the device. */
GRAF_API int graf_image_folder_resident(const graf_image_folder *ds);

/* What graf_patch_extract_u8 reads: uint8 NHWC images and B cl_uint indices. */
typedef struct graf_image_folder_view {
    cl_mem images;
    size_t images_offset; /* bytes */
    size_t nhwc[4];       /* [N or B, imsize, imsize, 3] */
    cl_mem indices;
    size_t indices_offset; /* bytes */
} graf_image_folder_view;

/* Makes images indices[0..B) readable through *view (index b of the view's
 * index buffer selects the image for patch b). An index ≥ count is an error. */
GRAF_API graf_status graf_image_folder_gather(graf_image_folder *ds, const uint32_t *indices, size_t B,
                                         graf_image_folder_view *view, char *err, size_t err_len);
/* Host copy of image i after the pipeline: imsize·imsize·3 bytes, HWC. */
GRAF_API graf_status graf_image_folder_read(graf_image_folder *ds, size_t index, unsigned char *rgb, char *err,
                                       size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
