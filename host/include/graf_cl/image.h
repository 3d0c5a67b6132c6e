/* graf_cl/image.h — reading and writing images (PNG, JPEG, … through
 * OpenImageIO) and writing animated GIFs. Include <graf_cl.h>.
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

/* An animated GIF (looping forever) of n_frames frames, each width·height·
 * channels bytes (channels 1 or 3), stored one after another in frames;
 * fps in [0.5, 100] (GIF keeps whole hundredths of a second per frame).
 * Each frame gets its own 256-colour palette (OpenImageIO's GIF writer).
 * path must end in .gif; written atomically. Implemented in io/image_anim.cpp. */
GRAF_API graf_status graf_image_write_gif(const char *path, int width, int height, int channels,
                                          const unsigned char *frames, size_t n_frames, double fps,
                                          char *err, size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
