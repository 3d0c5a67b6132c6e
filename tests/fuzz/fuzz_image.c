/* fuzz_image.c — graf_image_read (the OpenImageIO shim). The first byte picks
 * the file's extension (OpenImageIO tries that format first), the rest is
 * the file. */
#include "fuzz.h"
#include "graf_cl/image.h"

#include <stdio.h>

static const char *const extensions[] = {".png", ".jpg", ".tif", ".bmp"};

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    fuzz_accepted = 0;
    if (size < 1) return 0;
    const char *path = fuzz_write_temp(data + 1, size - 1, extensions[data[0] % 4]);
    graf_image img;
    char err[512];
    fuzz_accepted = path && graf_image_read(path, data[0] / 4 % 2 ? 3 : 0, &img, err, sizeof err) == GRAF_SUCCESS;
    graf_image_free(&img);
    return 0;
}

void fuzz_seeds(fuzz_emit_fn emit, void *user)
{
    /* Images written by graf_image_write itself, then read back as seeds. */
    unsigned char px[8 * 6 * 3];
    for (size_t i = 0; i < sizeof px; ++i) px[i] = (unsigned char)(i * 29);
    for (int k = 0; k < 4; ++k) {
        if (k == 2) continue; /* TIFF: this OpenImageIO records an error on every write (tests/c/test_io.c) */
        char path[64], err[512];
        snprintf(path, sizeof path, "/tmp/graf_cl_fuzz_seed%s", extensions[k]);
        if (graf_image_write(path, 8, 6, 3, px, err, sizeof err) != GRAF_SUCCESS) continue;
        FILE *f = fopen(path, "rb");
        static unsigned char buf[1 << 16];
        buf[0] = (unsigned char)k;
        size_t n = f ? fread(buf + 1, 1, sizeof buf - 1, f) : 0;
        if (f) fclose(f);
        remove(path);
        emit(extensions[k] + 1, buf, n + 1, user);
    }
}
