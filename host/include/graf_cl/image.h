/* graf_cl/image.h — reading and writing images (PNG, JPEG, … through
 * OpenImageIO). Include <graf_cl.h>.
 *
 * Pixels are 8-bit, row-major, interleaved channels (HWC), top row first.
 * Writes are atomic (temporary file + rename). Errors name the file.
 */
#ifndef GRAF_CL_IMAGE_H
#define GRAF_CL_IMAGE_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct graf_image {
    int width, height, channels;
    unsigned char *pixels; /* width·height·channels bytes; free with graf_image_free */
} graf_image;

/* Writes channels = 1 (grey), 3 (RGB) or 4 (RGBA); the format follows the
 * file extension (.png recommended). */
GRAF_API graf_status graf_image_write(const char *path, int width, int height, int channels,
                                      const unsigned char *pixels, char *err, size_t err_len);
/* Reads any format OpenImageIO knows, converted to 8 bits. want_channels:
 * 0 keeps the file's count; 1 or 3 converts (grey ↔ RGB, alpha dropped). */
GRAF_API graf_status graf_image_read(const char *path, int want_channels, graf_image *out, char *err,
                                     size_t err_len);
GRAF_API void graf_image_free(graf_image *image);

#ifdef __cplusplus
}
#endif
#endif
