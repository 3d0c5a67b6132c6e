/* test_image_folder.c — graf_cl/image_folder.h in the C suite (so that CI
 * runs it under AddressSanitizer too): order and hidden entries, exact
 * pixels when no resize is needed, resident and streaming datasets (LRU
 * evictions, no cache) giving identical patches, and the named errors.
 * tests/test_image_folder.py compares the resize with float64 and PIL. */
#include "check.h"

#include <stdint.h>
#include <sys/stat.h>
#include <unistd.h>

#define S 6 /* images are written at the dataset size: the pipeline is the identity */
#define N 5
#define K 6 /* patches of the whole image at pixel centres: exact values */

static char root[256];
static unsigned char pixels[N][S * S * 3];
static const char *names[N] = {"a-b/x.png", "a.png", "a/b/c.png", "a/x.bmp", "b.PNG"}; /* byte-wise order */

static void path_of(char *out, size_t n, const char *rel) { snprintf(out, n, "%s/%s", root, rel); }

static void write_folder(void)
{
    char path[512], err[512];
    const char *dirs[] = {"a", "a/b", "a-b", ".hidden", "empty", "empty/sub"};
    for (size_t i = 0; i < sizeof dirs / sizeof *dirs; ++i) {
        path_of(path, sizeof path, dirs[i]);
        mkdir(path, 0755);
    }
    uint32_t state = 12345u;
    for (int i = 0; i < N; ++i) {
        for (int k = 0; k < S * S * 3; ++k) pixels[i][k] = (unsigned char)((state = state * 1664525u + 1013904223u) >> 24);
        path_of(path, sizeof path, names[i]);
        CHECK_STATUS(graf_image_write(path, S, S, 3, pixels[i], err, sizeof err), GRAF_SUCCESS);
    }
    path_of(path, sizeof path, ".hidden/h.png");
    CHECK_STATUS(graf_image_write(path, S, S, 3, pixels[0], err, sizeof err), GRAF_SUCCESS);
    path_of(path, sizeof path, ".top.png");
    CHECK_STATUS(graf_image_write(path, S, S, 3, pixels[0], err, sizeof err), GRAF_SUCCESS);
    path_of(path, sizeof path, "empty/notes.txt");
    FILE *f = fopen(path, "w");
    if (f) fputs("not an image\n", f), fclose(f);
}

static graf_image_folder *open_folder(graf_context *ctx, const char *path, size_t max_device, size_t max_host,
                                      graf_status want, const char *want_in_err)
{
    graf_image_folder_options o = graf_image_folder_options_default();
    o.path = path;
    o.imsize = S;
    o.max_device_bytes = max_device;
    o.max_host_bytes = max_host;
    graf_image_folder *ds = NULL;
    char err[1024] = "";
    CHECK_STATUS(graf_image_folder_open(ctx, &o, &ds, err, sizeof err), want);
    if (want_in_err && !strstr(err, want_in_err)) {
        fprintf(stderr, "error '%s' does not name '%s'\n", err, want_in_err);
        ++check_failures;
    }
    if (want_in_err) CHECK(!strchr(err, '\n'));
    return ds;
}

/* Patches of images idx through gather + graf_patch_extract_u8. */
static void patches(graf_context *ctx, graf_image_folder *ds, const uint32_t *idx, size_t B, float *out)
{
    float params[3 * 16];
    for (size_t b = 0; b < B; ++b) params[3 * b] = 1.0f, params[3 * b + 1] = params[3 * b + 2] = 0.0f;
    cl_int e;
    cl_mem pb = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, sizeof params,
                               params, &e);
    cl_mem ob = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, B * 3 * K * K * sizeof(float), NULL, &e);
    graf_image_folder_view v;
    char err[512];
    CHECK_STATUS(graf_image_folder_gather(ds, idx, B, &v, err, sizeof err), GRAF_SUCCESS);
    CHECK(v.nhwc[0] == (graf_image_folder_resident(ds) ? N : B) && v.nhwc[1] == S && v.nhwc[2] == S && v.nhwc[3] == 3);
    graf_tensor tp = graf_tensor_2d(pb, 0, GRAF_DTYPE_FLOAT32, B, 3);
    graf_tensor to = graf_tensor_1d(ob, 0, GRAF_DTYPE_FLOAT32, B * 3 * K * K);
    to.ndim = 4;
    to.shape[0] = B, to.shape[1] = 3, to.shape[2] = to.shape[3] = K;
    to.strides[0] = 3 * K * K, to.strides[1] = K * K, to.strides[2] = K, to.strides[3] = 1;
    CHECK_STATUS(graf_patch_extract_u8(ctx, v.images, v.images_offset, v.nhwc, &tp, v.indices, v.indices_offset, &to,
                                       NULL),
                 GRAF_SUCCESS);
    CHECK(clEnqueueReadBuffer(graf_context_queue(ctx), ob, CL_TRUE, 0, B * 3 * K * K * sizeof(float), out, 0, NULL,
                              NULL) == CL_SUCCESS);
    clReleaseMemObject(pb);
    clReleaseMemObject(ob);
}

static void check_dataset(graf_context *ctx, graf_image_folder *ds, int want_resident)
{
    if (!ds) return;
    CHECK(graf_image_folder_count(ds) == N);
    CHECK(graf_image_folder_resident(ds) == want_resident);
    for (size_t i = 0; i < N; ++i) CHECK(!strcmp(graf_image_folder_file(ds, i), names[i]));
    CHECK(graf_image_folder_file(ds, N) == NULL);
    unsigned char rgb[S * S * 3];
    char err[512];
    for (size_t i = 0; i < N; ++i) {
        CHECK_STATUS(graf_image_folder_read(ds, i, rgb, err, sizeof err), GRAF_SUCCESS);
        CHECK(!memcmp(rgb, pixels[i], sizeof rgb));
    }
    /* Batches that revisit and evict: a cache of 2 sees misses and hits. */
    static const uint32_t batches[4][6] = {{4, 0, 4, 1, 2, 3}, {1, 1, 1, 1, 1, 1}, {3, 2, 0, 4, 0, 2}, {0, 4, 3, 2, 1, 0}};
    float got[6 * 3 * K * K];
    for (int t = 0; t < 4; ++t) {
        size_t B = (size_t)(t + 3);
        patches(ctx, ds, batches[t], B, got);
        for (size_t b = 0; b < B; ++b)
            for (int c = 0; c < 3; ++c)
                for (int y = 0; y < K; ++y)
                    for (int x = 0; x < K; ++x) {
                        float want = (float)pixels[batches[t][b]][(y * S + x) * 3 + c] / 255.0f * 2.0f - 1.0f;
                        float v = got[((b * 3 + c) * K + y) * K + x];
                        CHECK(v - want < 1e-6f && want - v < 1e-6f);
                    }
    }
    uint32_t bad[2] = {1, N};
    graf_image_folder_view v;
    CHECK_STATUS(graf_image_folder_gather(ds, bad, 2, &v, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "image index 5 (batch entry 1)") != NULL);
    CHECK_STATUS(graf_image_folder_gather(ds, bad, 0, &v, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_image_folder_read(ds, N, rgb, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
}

static void remove_tree(const char *rel_list[], size_t n)
{
    char path[512];
    for (size_t i = 0; i < n; ++i) {
        path_of(path, sizeof path, rel_list[i]);
        if (unlink(path) != 0) rmdir(path);
    }
    rmdir(root);
}

int main(void)
{
    graf_context *ctx = test_context_or_skip();
    const char *tmp = getenv("TMPDIR");
    snprintf(root, sizeof root, "%s/graf_image_folder_XXXXXX", tmp && *tmp ? tmp : "/tmp");
    if (!mkdtemp(root)) {
        fprintf(stderr, "mkdtemp failed\n");
        return 1;
    }
    write_folder();
    const size_t one = S * S * 3;

    graf_image_folder *ds = open_folder(ctx, root, (size_t)1 << 30, 0, GRAF_SUCCESS, NULL);
    check_dataset(ctx, ds, 1);
    graf_image_folder_release(ds);
    ds = open_folder(ctx, root, N * one - 1, 2 * one, GRAF_SUCCESS, NULL); /* one byte short: streams */
    check_dataset(ctx, ds, 0);
    graf_image_folder_release(ds);
    ds = open_folder(ctx, root, 0, 0, GRAF_SUCCESS, NULL); /* no cache at all */
    check_dataset(ctx, ds, 0);
    graf_image_folder_release(ds);

    char path[512];
    path_of(path, sizeof path, "a.png");
    ds = open_folder(ctx, path, (size_t)1 << 30, 0, GRAF_SUCCESS, NULL); /* a single file */
    if (ds) CHECK(graf_image_folder_count(ds) == 1 && !strcmp(graf_image_folder_file(ds, 0), "a.png"));
    graf_image_folder_release(ds);

    path_of(path, sizeof path, "empty");
    CHECK(!open_folder(ctx, path, 1, 1, GRAF_ERROR_IO, "empty: no images"));
    path_of(path, sizeof path, "missing");
    CHECK(!open_folder(ctx, path, 1, 1, GRAF_ERROR_IO, "missing: no such image folder"));
    path_of(path, sizeof path, "a/b/zz.png"); /* sorts last in a/b: the others decode first */
    FILE *f = fopen(path, "wb");
    if (f) fputs("\x89PNG\r\n\x1a\n but then nothing", f), fclose(f);
    CHECK(!open_folder(ctx, root, (size_t)1 << 30, 0, GRAF_ERROR_PARSE, path));
    CHECK(!open_folder(ctx, root, 0, one, GRAF_ERROR_PARSE, path));
    graf_image_folder_options o = graf_image_folder_options_default();
    o.path = root;
    o.imsize = 0;
    graf_image_folder *none = (graf_image_folder *)&o;
    char err[512];
    CHECK_STATUS(graf_image_folder_open(ctx, &o, &none, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(none == NULL && strstr(err, "imsize 0"));
    o.imsize = S;
    o.center_crop = S + 1;
    CHECK_STATUS(graf_image_folder_open(ctx, &o, &none, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "smaller than center_crop 7") != NULL);
    graf_image_folder_release(NULL);

    const char *all[] = {"a/b/zz.png", "a-b/x.png", "a.png", "a/b/c.png", "a/x.bmp", "b.PNG", ".hidden/h.png",
                         ".top.png", "empty/notes.txt", "empty/sub", "empty", ".hidden", "a/b", "a", "a-b"};
    remove_tree(all, sizeof all / sizeof *all);
    graf_context_release(ctx);
    return check_report("test_image_folder");
}
