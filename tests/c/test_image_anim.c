/* test_image_anim.c — graf_image_write_gif: a GIF that reads back, grey and
 * RGB frames, and every bad argument refused with a message naming the file
 * and nothing left on disk. (Frame counts, timing and every frame's pixels
 * are checked from Python in tests/test_sample.py.) */
#include "check.h"

#include <dirent.h>
#include <stdint.h>
#include <unistd.h>

/* Files in dir whose name contains part. */
static int count_files(const char *dir, const char *part)
{
    DIR *d = opendir(dir);
    int n = 0;
    for (struct dirent *e; d && (e = readdir(d));)
        if (strstr(e->d_name, part)) ++n;
    if (d) closedir(d);
    return n;
}

/* A smooth colour ramp that moves with the frame: few enough colours that a
 * 256-colour palette keeps them within a few levels. */
static void fill(unsigned char *px, int w, int h, int c, int frame)
{
    for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x)
            for (int k = 0; k < c; ++k)
                px[((size_t)y * w + x) * c + k] = (unsigned char)((x * 8 + y * 3 + k * 40 + frame * 16) & 0xff);
}

int main(void)
{
    char dir[] = "/tmp/graf_gif_XXXXXX", path[256], err[600];
    CHECK(mkdtemp(dir) != NULL);
    const int W = 23, H = 9, F = 4;
    unsigned char *rgb = malloc((size_t)W * H * 3 * F), *grey = malloc((size_t)W * H * F);
    for (int f = 0; f < F; ++f) {
        fill(rgb + (size_t)f * W * H * 3, W, H, 3, f);
        fill(grey + (size_t)f * W * H, W, H, 1, f);
    }

    for (int c = 1; c <= 3; c += 2) {
        snprintf(path, sizeof path, "%s/anim%d.gif", dir, c);
        CHECK_STATUS(graf_image_write_gif(path, W, H, c, c == 3 ? rgb : grey, F, 7.5, err, sizeof err), GRAF_SUCCESS);
        graf_image im;
        CHECK_STATUS(graf_image_read(path, 3, &im, err, sizeof err), GRAF_SUCCESS); /* the first frame */
        CHECK(im.width == W && im.height == H && im.channels == 3);
        int worst = 0;
        for (size_t i = 0; im.pixels && i < (size_t)W * H * 3; ++i) {
            int want = c == 3 ? rgb[i] : grey[i / 3];
            int d = abs((int)im.pixels[i] - want);
            worst = d > worst ? d : worst;
        }
        CHECK(worst <= 8); /* the palette's rounding */
        graf_image_free(&im);
        FILE *f = fopen(path, "rb");
        char magic[7] = {0};
        CHECK(f && fread(magic, 1, 6, f) == 6 && !strcmp(magic, "GIF89a"));
        if (f) fclose(f);
    }

    /* Bad arguments: named errors, no file under the name, no temporary. */
    snprintf(path, sizeof path, "%s/bad.gif", dir);
    struct { int w, h, c; size_t n; double fps; const char *name, *says; } bad[] = {
        {W, H, 3, F, 0.0, path, "frames per second"},
        {W, H, 3, F, 101, path, "frames per second"},
        {W, H, 3, 0, 10, path, "1 to 100000 frames"},
        {W, H, 2, F, 10, path, "1 or 3 channels"},
        {0, H, 3, F, 10, path, "cannot write a 0x9x3"},
        {W, H, 3, F, 10, "/tmp/graf_gif_no_such_folder/x.gif", "graf_gif_no_such_folder"},
    };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; ++i) {
        err[0] = '\0';
        CHECK(graf_image_write_gif(bad[i].name, bad[i].w, bad[i].h, bad[i].c, rgb, bad[i].n, bad[i].fps, err,
                                   sizeof err) != GRAF_SUCCESS);
        if (!strstr(err, bad[i].says) || !strstr(err, strrchr(bad[i].name, '/') + 1)) {
            fprintf(stderr, "case %zu: '%s' lacks '%s'\n", i, err, bad[i].says);
            check_failures++;
        }
        CHECK(strchr(err, '\n') == NULL);
    }
    snprintf(path, sizeof path, "%s/anim.png", dir);
    CHECK(graf_image_write_gif(path, W, H, 3, rgb, F, 10, err, sizeof err) == GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "anim.png") && strstr(err, ".gif"));
    CHECK(graf_image_write_gif(NULL, W, H, 3, rgb, F, 10, err, sizeof err) == GRAF_ERROR_NULL_HANDLE);
    CHECK(count_files(dir, "bad") == 0 && count_files(dir, ".tmp-") == 0 && count_files(dir, "anim.png") == 0);

    for (int c = 1; c <= 3; c += 2) {
        snprintf(path, sizeof path, "%s/anim%d.gif", dir, c);
        unlink(path);
    }
    rmdir(dir);
    free(rgb);
    free(grey);
    return check_report("test_image_anim");
}
