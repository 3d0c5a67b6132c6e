/* image_folder_probe.c — opens an image folder (graf_cl/image_folder.h) so
 * that tests/test_image_folder.py can compare it with a PIL reference.
 *
 * image_folder_probe PATH IMSIZE CENTER_CROP MAX_DEVICE_BYTES MAX_HOST_BYTES OUT_DIR CMD...
 * Prints "count N resident R", then "file I NAME" for each image, then runs
 * each CMD in order; outputs are OUT_DIR/<k>_<what>.npy for the k-th command:
 *   images                       every image via graf_image_folder_read: <k>_images.npy uint8 [N, S, S, 3]
 *   read,I                       image I: <k>_image.npy uint8 [S, S, 3]
 *   patch,I0:I1:…,K,PARAMS.npy   gather those indices, graf_patch_extract_u8 with PARAMS
 *                                (float32 [B, 3]) into K×K patches: <k>_patch.npy float32 [B, 3, K, K],
 *                                and "view N" (the view's image count)
 * Any failure: exit 1 with one line "image_folder_probe: WHAT: MESSAGE" on stderr. */
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static void die(const char *what, const char *detail)
{
    fprintf(stderr, "image_folder_probe: %s: %s\n", what, detail);
    exit(1);
}

static void save_npy(const char *dir, int k, const char *what, graf_file_dtype dt, int ndim, const size_t *shape,
                     const void *data)
{
    char path[4200], err[600];
    snprintf(path, sizeof path, "%s/%d_%s.npy", dir, k, what);
    if (graf_npy_save(path, dt, ndim, shape, data, err, sizeof err)) die("save", err);
}

int main(int argc, char **argv)
{
    if (argc < 7) die("usage", "see the comment at the top of image_folder_probe.c");
    char err[1200];
    graf_image_folder_options o = graf_image_folder_options_default();
    o.path = argv[1];
    o.imsize = (unsigned)strtoul(argv[2], NULL, 10);
    o.center_crop = (unsigned)strtoul(argv[3], NULL, 10);
    o.max_device_bytes = (size_t)strtoull(argv[4], NULL, 10);
    o.max_host_bytes = (size_t)strtoull(argv[5], NULL, 10);
    const char *dir = argv[6];
    graf_context *ctx = NULL;
    if (graf_context_create_default(NULL, &ctx)) die("context", "no device");
    graf_image_folder *ds = NULL;
    if (graf_image_folder_open(ctx, &o, &ds, err, sizeof err)) die("open", err);
    const size_t n = graf_image_folder_count(ds), S = o.imsize, bytes = S * S * 3;
    printf("count %zu resident %d\n", n, graf_image_folder_resident(ds));
    for (size_t i = 0; i < n; ++i) printf("file %zu %s\n", i, graf_image_folder_file(ds, i));

    for (int k = 0; k + 7 < argc; ++k) {
        char *cmd = strdup(argv[k + 7]), *f[4] = {0};
        int nf = 0;
        for (char *tok = strtok(cmd, ","); tok && nf < 4; tok = strtok(NULL, ",")) f[nf++] = tok;
        if (!nf) die("command", "empty");
        if (!strcmp(f[0], "images") && nf == 1) {
            unsigned char *all = malloc(n * bytes);
            for (size_t i = 0; i < n; ++i)
                if (graf_image_folder_read(ds, i, all + i * bytes, err, sizeof err)) die("read", err);
            size_t shape[4] = {n, S, S, 3};
            save_npy(dir, k, "images", GRAF_FILE_U8, 4, shape, all);
            free(all);
        } else if (!strcmp(f[0], "read") && nf == 2) {
            unsigned char *one = malloc(bytes);
            if (graf_image_folder_read(ds, strtoul(f[1], NULL, 10), one, err, sizeof err)) die("read", err);
            size_t shape[3] = {S, S, 3};
            save_npy(dir, k, "image", GRAF_FILE_U8, 3, shape, one);
            free(one);
        } else if (!strcmp(f[0], "patch") && nf == 4) {
            uint32_t idx[256];
            size_t B = 0;
            for (char *s = f[1]; *s && B < 256; ++B) {
                idx[B] = (uint32_t)strtoul(s, &s, 10);
                if (*s == ':') ++s;
            }
            const size_t K = strtoul(f[2], NULL, 10);
            graf_npy params;
            if (graf_npy_load(f[3], &params, err, sizeof err)) die("params", err);
            if (params.tensor.dtype != GRAF_FILE_F32 || params.tensor.numel != 3 * B) die(f[3], "must be float32 [B, 3]");
            graf_image_folder_view v;
            if (graf_image_folder_gather(ds, idx, B, &v, err, sizeof err)) die("gather", err);
            printf("view %zu\n", v.nhwc[0]);
            cl_int e;
            cl_context cl = graf_context_cl_context(ctx);
            cl_mem pb = clCreateBuffer(cl, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, 3 * B * 4, (void *)params.tensor.data,
                                       &e);
            if (e) die("buffer", graf_status_string((graf_status)e));
            cl_mem ob = clCreateBuffer(cl, CL_MEM_READ_WRITE, B * 3 * K * K * 4, NULL, &e);
            if (e) die("buffer", graf_status_string((graf_status)e));
            graf_tensor tp = graf_tensor_2d(pb, 0, GRAF_DTYPE_FLOAT32, B, 3);
            graf_tensor to = graf_tensor_1d(ob, 0, GRAF_DTYPE_FLOAT32, B * 3 * K * K);
            to.ndim = 4;
            to.shape[0] = B, to.shape[1] = 3, to.shape[2] = to.shape[3] = K;
            to.strides[3] = 1, to.strides[2] = K, to.strides[1] = K * K, to.strides[0] = 3 * K * K;
            if (graf_patch_extract_u8(ctx, v.images, v.images_offset, v.nhwc, &tp, v.indices, v.indices_offset, &to,
                                      NULL))
                die("patch_extract_u8", graf_context_last_error(ctx));
            float *host = malloc(B * 3 * K * K * 4);
            if (clEnqueueReadBuffer(graf_context_queue(ctx), ob, CL_TRUE, 0, B * 3 * K * K * 4, host, 0, NULL, NULL))
                die("read", "patches");
            size_t shape[4] = {B, 3, K, K};
            save_npy(dir, k, "patch", GRAF_FILE_F32, 4, shape, host);
            free(host);
            clReleaseMemObject(pb);
            clReleaseMemObject(ob);
            graf_npy_free(&params);
        } else {
            die("command", argv[k + 7]);
        }
        free(cmd);
    }
    fflush(stdout);
    graf_image_folder_release(ds);
    graf_context_release(ctx);
    return 0;
}
