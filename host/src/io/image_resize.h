/* image_resize.h — one image through GRAF's torchvision preprocessing
 * (reference/graf.md §5), decoded and resized by OpenImageIO
 * (image_resize.cpp). Used by training/image_folder.c. */
#ifndef GRAF_IO_IMAGE_RESIZE_H
#define GRAF_IO_IMAGE_RESIZE_H

#include "graf_cl/core.h"

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Decodes path (any format OpenImageIO reads; 8/16-bit or float) and writes
 * imsize·imsize·3 bytes of 8-bit RGB (HWC, top row first) into rgb:
 *   1. grey → RGB; alpha composited over white (straight or premultiplied,
 *      as the file stores it); float values clamped to [0, 1] (no tone map);
 *   2. center_crop > 0: torchvision CenterCrop(center_crop) (an image
 *      smaller than it is GRAF_ERROR_CONFIG);
 *   3. torchvision Resize(imsize): the shorter side to imsize, the longer to
 *      floor(imsize·long/short), with PIL's antialiased bilinear filter
 *      (a triangle of radius max(1, in/out) input pixels; identity when
 *      the size already matches);
 *   4. torchvision CenterCrop(imsize) to a square;
 *   5. rounded to 8 bits (one rounding, at the end).
 * Errors name the file: GRAF_ERROR_IO (cannot open), GRAF_ERROR_PARSE
 * (not an image, corrupt, too large), GRAF_ERROR_CONFIG (too small).
 * Never throws. */
graf_status graf_image_read_graf(const char *path, unsigned center_crop, unsigned imsize,
                                 unsigned char *rgb, char *err, size_t err_len);

/* The same for n files at once, in parallel on OpenImageIO's thread pool
 * (its "threads" attribute; default: one per core): file k goes to rgb[k]
 * (imsize²·3 bytes each). On failure, the error of the first failing file
 * in list order (the others are not logged). */
graf_status graf_image_read_graf_many(const char *const *paths, size_t n, unsigned center_crop, unsigned imsize,
                                      unsigned char *const *rgb, char *err, size_t err_len);

/* torchvision's CenterCrop offset: int(round((size - crop) / 2)), Python's
 * round (half to even). size ≥ crop. */
unsigned graf_center_crop_offset(unsigned size, unsigned crop);

#ifdef __cplusplus
}
#endif
#endif
