/* test_io.c — safetensors and .npy round trips, and every kind of malformed
 * file (including each truncation of a valid one) gives a named status and
 * a message with the path, never a crash (run under ASan in CI). */
#include "check.h"

#include <stdint.h>
#include <string.h>
#include <unistd.h>

static char dir[] = "/tmp/graf_cl_io_XXXXXX";

static void path_in(char *buf, size_t len, const char *name) { snprintf(buf, len, "%s/%s", dir, name); }

static void write_bytes(const char *path, const void *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    CHECK(f != NULL);
    if (!f) return;
    CHECK(fwrite(data, 1, n, f) == n);
    fclose(f);
}

static unsigned char *read_bytes(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    *n = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *b = malloc(*n + 1);
    if (fread(b, 1, *n, f) != *n) *n = 0;
    fclose(f);
    return b;
}

static void test_safetensors_roundtrip(void)
{
    char path[512];
    path_in(path, sizeof path, "a.safetensors");
    float w[6] = {1, 2, 3, 4, 5, 6.5f};
    double b[3] = {-1, 0.25, 1e300};
    unsigned char u[5] = {0, 1, 2, 254, 255};
    size_t sw[2] = {2, 3}, sb[1] = {3}, su[1] = {5};
    graf_safetensors_writer *wr = NULL;
    CHECK_STATUS(graf_safetensors_writer_new(&wr), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "generator.pts_linears.0.weight", GRAF_FILE_F32, 2, sw, w), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "generator.pts_linears.0.bias", GRAF_FILE_F64, 1, sb, b), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "u8", GRAF_FILE_U8, 1, su, u), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "scalar", GRAF_FILE_F32, 0, NULL, w), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "u8", GRAF_FILE_U8, 1, su, u), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_safetensors_writer_metadata(wr, "it", "1234"), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_save(wr, path, NULL, 0), GRAF_SUCCESS);
    graf_safetensors_writer_free(wr);

    graf_safetensors *st = NULL;
    char err[512];
    CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_SUCCESS);
    CHECK(graf_safetensors_count(st) == 4);
    const graf_file_tensor *t = graf_safetensors_find(st, "generator.pts_linears.0.weight");
    CHECK(t && t->dtype == GRAF_FILE_F32 && t->ndim == 2 && t->shape[0] == 2 && t->shape[1] == 3);
    float back[6];
    CHECK_STATUS(graf_file_tensor_to_f32(t, back, 6, err, sizeof err), GRAF_SUCCESS);
    CHECK(memcmp(back, w, sizeof w) == 0);
    CHECK_STATUS(graf_file_tensor_to_f32(t, back, 5, err, sizeof err), GRAF_ERROR_SHAPE_MISMATCH);
    t = graf_safetensors_find(st, "generator.pts_linears.0.bias");
    CHECK(t && t->dtype == GRAF_FILE_F64 && memcmp(t->data, b, sizeof b) == 0);
    t = graf_safetensors_find(st, "scalar");
    CHECK(t && t->ndim == 0 && t->numel == 1);
    t = graf_safetensors_find(st, "u8");
    CHECK_STATUS(graf_file_tensor_to_f32(t, back, 5, err, sizeof err), GRAF_ERROR_DTYPE_MISMATCH);
    CHECK(strstr(err, "'u8'") != NULL);
    CHECK(graf_safetensors_find(st, "missing") == NULL);
    CHECK(graf_safetensors_metadata(st, "it") && strcmp(graf_safetensors_metadata(st, "it"), "1234") == 0);
    graf_safetensors_free(st);

    /* Every truncation of the valid file is rejected with a message naming it. */
    size_t n = 0;
    unsigned char *bytes = read_bytes(path, &n);
    CHECK(bytes && n > 100);
    char cut[512];
    path_in(cut, sizeof cut, "cut.safetensors");
    int accepted = 0;
    for (size_t len = 0; bytes && len < n; ++len) {
        write_bytes(cut, bytes, len);
        err[0] = '\0';
        graf_status s = graf_safetensors_load(cut, &st, err, sizeof err);
        if (s == GRAF_SUCCESS) {
            accepted++;
            graf_safetensors_free(st);
        } else {
            CHECK(s == GRAF_ERROR_PARSE);
            CHECK(strstr(err, "cut.safetensors") != NULL);
        }
    }
    CHECK(accepted == 0);
    /* Flipping bytes of the header never crashes (result may be valid JSON). */
    for (size_t i = 8; bytes && i < 80; ++i) {
        unsigned char saved = bytes[i];
        bytes[i] = (unsigned char)(saved ^ 0x5a);
        write_bytes(cut, bytes, n);
        if (graf_safetensors_load(cut, &st, err, sizeof err) == GRAF_SUCCESS) graf_safetensors_free(st);
        bytes[i] = saved;
    }
    free(bytes);
    unlink(cut);
    unlink(path);
}

static void expect_bad_header(const char *json, const char *fragment)
{
    char path[512], err[512] = "";
    path_in(path, sizeof path, "bad.safetensors");
    unsigned char buf[1024];
    size_t len = strlen(json);
    for (int i = 0; i < 8; ++i) buf[i] = (unsigned char)((uint64_t)len >> (8 * i));
    memcpy(buf + 8, json, len);
    memset(buf + 8 + len, 0, 16); /* 16 data bytes */
    write_bytes(path, buf, 8 + len + 16);
    graf_safetensors *st = NULL;
    graf_status s = graf_safetensors_load(path, &st, err, sizeof err);
    CHECK(s == GRAF_ERROR_PARSE);
    if (!strstr(err, fragment)) fprintf(stderr, "message '%s' lacks '%s'\n", err, fragment);
    CHECK(strstr(err, fragment) != NULL);
    CHECK(st == NULL);
    unlink(path);
}

static void test_safetensors_malformed(void)
{
    expect_bad_header("[1, 2]", "not a JSON object");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [2]}}", "needs dtype, shape");
    expect_bad_header("{\"a\": {\"dtype\": \"Q7\", \"shape\": [1], \"data_offsets\": [0, 4]}}", "unsupported dtype");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [5], \"data_offsets\": [0, 20]}}", "outside");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [3], \"data_offsets\": [0, 8]}}", "need 12");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [-1], \"data_offsets\": [0, 4]}}", "bad shape");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]},"
                      " \"b\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [4, 12]}}", "overlap");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]},"
                      " \"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [4, 8]}}", "twice");
    expect_bad_header("{\"__metadata__\": {\"k\": 3}}", "not a string");
    char err[256] = "";
    graf_safetensors *st = NULL;
    CHECK_STATUS(graf_safetensors_load("/nonexistent/x.safetensors", &st, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent/x.safetensors") != NULL);
    CHECK_STATUS(graf_safetensors_load(dir, &st, err, sizeof err), GRAF_ERROR_IO); /* a folder */
    CHECK_STATUS(graf_safetensors_load("x", NULL, err, sizeof err), GRAF_ERROR_NULL_HANDLE);
    /* Header length larger than the file. */
    char path[512];
    path_in(path, sizeof path, "len.safetensors");
    unsigned char huge[16] = {0xff, 0xff, 0xff, 0xff, 0, 0, 0, 0, '{', '}'};
    write_bytes(path, huge, 10);
    CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "header length") != NULL);
    unlink(path);
}

/* A version-1.0 .npy header around dict (plus 8 data bytes), lengths exact. */
static void write_npy_header(const char *path, const char *dict)
{
    unsigned char buf[256] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
    size_t n = strlen(dict) + 1; /* the dict and its '\n' */
    buf[8] = (unsigned char)n;
    buf[9] = 0;
    memcpy(buf + 10, dict, n - 1);
    buf[10 + n - 1] = '\n';
    write_bytes(path, buf, 10 + n + 8);
}

static void test_npy(void)
{
    char path[512], err[512];
    path_in(path, sizeof path, "a.npy");
    float data[2 * 3 * 4];
    for (int i = 0; i < 24; ++i) data[i] = (float)i * 0.5f - 3.0f;
    size_t shape[3] = {2, 3, 4};
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_F32, 3, shape, data, err, sizeof err), GRAF_SUCCESS);
    graf_npy npy;
    CHECK_STATUS(graf_npy_load(path, &npy, err, sizeof err), GRAF_SUCCESS);
    CHECK(npy.tensor.ndim == 3 && npy.tensor.shape[2] == 4 && npy.tensor.dtype == GRAF_FILE_F32);
    CHECK(memcmp(npy.tensor.data, data, sizeof data) == 0);
    graf_npy_free(&npy);
    size_t one[1] = {5};
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_F64, 1, one, (double[]){1, 2, 3, 4, 5}, err, sizeof err), GRAF_SUCCESS);
    CHECK_STATUS(graf_npy_load(path, &npy, err, sizeof err), GRAF_SUCCESS);
    CHECK(npy.tensor.ndim == 1 && npy.tensor.shape[0] == 5 && npy.tensor.dtype == GRAF_FILE_F64);
    graf_npy_free(&npy);

    size_t n = 0;
    unsigned char *bytes = read_bytes(path, &n);
    char cut[512];
    path_in(cut, sizeof cut, "cut.npy");
    int accepted = 0;
    for (size_t len = 0; bytes && len < n; ++len) {
        write_bytes(cut, bytes, len);
        if (graf_npy_load(cut, &npy, err, sizeof err) == GRAF_SUCCESS) {
            accepted++;
            graf_npy_free(&npy);
        } else {
            CHECK(strstr(err, "cut.npy") != NULL);
        }
    }
    CHECK(accepted == 0);
    free(bytes);
    write_npy_header(cut, "{'descr': '<f4', 'fortran_order': True, 'shape': (1,), }");
    CHECK_STATUS(graf_npy_load(cut, &npy, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "Fortran") != NULL);
    write_npy_header(cut, "{'descr': '<c8', 'fortran_order': False, 'shape': (), }");
    CHECK_STATUS(graf_npy_load(cut, &npy, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "unsupported dtype") != NULL);
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_I64, 1, one, data, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_npy_load("/nonexistent.npy", &npy, err, sizeof err), GRAF_ERROR_IO);
    unlink(cut);
    unlink(path);
}

static void test_atomic_write_leaves_no_temp(void)
{
    char path[512], err[512];
    snprintf(path, sizeof path, "%s/no-such-dir/x.npy", dir);
    size_t one[1] = {1};
    float v = 1;
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_F32, 1, one, &v, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "no-such-dir") != NULL);
}

static void test_images(void)
{
    char path[512], err[512];
    path_in(path, sizeof path, "a.png");
    for (int channels = 1; channels <= 4; ++channels) {
        if (channels == 2) continue;
        int w = 7, h = 5;
        unsigned char px[7 * 5 * 4];
        for (int i = 0; i < w * h * channels; ++i) px[i] = (unsigned char)(i * 37 + channels);
        CHECK_STATUS(graf_image_write(path, w, h, channels, px, err, sizeof err), GRAF_SUCCESS);
        graf_image img;
        CHECK_STATUS(graf_image_read(path, 0, &img, err, sizeof err), GRAF_SUCCESS);
        CHECK(img.width == w && img.height == h && img.channels == channels);
        CHECK(img.pixels && memcmp(img.pixels, px, (size_t)(w * h * channels)) == 0); /* PNG is lossless */
        graf_image_free(&img);
        CHECK_STATUS(graf_image_read(path, 3, &img, err, sizeof err), GRAF_SUCCESS);
        CHECK(img.channels == 3);
        if (channels == 1) CHECK(img.pixels[0] == px[0] && img.pixels[1] == px[0] && img.pixels[2] == px[0]);
        if (channels >= 3) CHECK(img.pixels[3] == px[channels] && img.pixels[5] == px[channels + 2]);
        graf_image_free(&img);
    }
    unsigned char one[3] = {1, 2, 3};
    CHECK_STATUS(graf_image_write(path, 0, 1, 3, one, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_image_write(path, 1, 1, 2, one, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    char noext[512];
    path_in(noext, sizeof noext, "noext");
    CHECK_STATUS(graf_image_write(noext, 1, 1, 3, one, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    graf_image img;
    CHECK_STATUS(graf_image_read("/nonexistent.png", 0, &img, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent.png") != NULL);
    char junk[512];
    path_in(junk, sizeof junk, "junk.png");
    write_bytes(junk, "this is not a png", 17);
    graf_status st = graf_image_read(junk, 0, &img, err, sizeof err);
    CHECK(st == GRAF_ERROR_IO || st == GRAF_ERROR_PARSE);
    CHECK(strstr(err, "junk.png") != NULL);
    unlink(junk);
    unlink(path);
}

int main(void)
{
    if (!mkdtemp(dir)) return 1;
    test_images();
    test_safetensors_roundtrip();
    test_safetensors_malformed();
    test_npy();
    test_atomic_write_leaves_no_temp();
    rmdir(dir);
    return check_report("test_io");
}
