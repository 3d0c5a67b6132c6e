/* generator_probe.c — runs the C generator's patch forward and backward on
 * arrays from .npy files so that tests/test_generator.py can compare them
 * with torch autograd.
 *
 * generator_probe CKPT Z.npy C2W.npy PATCH.npy K IMAGE_SIZE FOCAL SAMPLES NEAR FAR
 *                 WHITE STABLE CHUNK OUT_RGB.npy [D_RGB.npy OUT_GRADS.safetensors]
 * PATCH.npy: float32 [B, 3] (scale, dx, dy), or "-" for full images.
 * Test-only environment (all optional): GRAF_PROBE_MULTIRES (position
 * frequencies), the training path's GRAF_PROBE_PERTURB (1: stratified
 * jitter), GRAF_PROBE_NOISE_STD (density noise), GRAF_PROBE_SEED and
 * GRAF_PROBE_COUNTER (the batch's RNG key and position), and
 * GRAF_PROBE_RADIUS_MAX (GRAF's per-ray near/far shift). */
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int die(const char *what, const char *detail)
{
    fprintf(stderr, "generator_probe: %s: %s\n", what, detail);
    return 1;
}

static cl_mem upload(graf_context *ctx, const graf_npy *a)
{
    cl_int err;
    return clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR,
                          a->tensor.nbytes ? a->tensor.nbytes : 4, (void *)a->tensor.data, &err);
}

int main(int argc, char **argv)
{
    if (argc != 15 && argc != 17) return die("usage", "see the comment at the top of generator_probe.c");
    char err[600];
    graf_safetensors *st = NULL;
    if (graf_safetensors_load(argv[1], &st, err, sizeof err)) return die("checkpoint", err);
    graf_npy z, c2w, patch = {0}, drgb = {0};
    if (graf_npy_load(argv[2], &z, err, sizeof err) || graf_npy_load(argv[3], &c2w, err, sizeof err)) return die("npy", err);
    int have_patch = strcmp(argv[4], "-") != 0;
    if (have_patch && graf_npy_load(argv[4], &patch, err, sizeof err)) return die("patch", err);
    size_t K = (size_t)atol(argv[5]), image = (size_t)atol(argv[6]);
    graf_generator_config cfg = graf_generator_config_default();
    /* Test-only: the position encoding's frequencies (the gradient tests use
     * fewer, see tests/test_generator.py). */
    const char *multires = getenv("GRAF_PROBE_MULTIRES");
    if (multires) cfg.multires = (unsigned)atoi(multires);
    const char *radius_max = getenv("GRAF_PROBE_RADIUS_MAX");
    if (radius_max) cfg.radius_max = atof(radius_max);
    if (graf_generator_config_from_checkpoint(st, "generator", &cfg, err, sizeof err)) return die("config", err);
    cfg.n_samples = (unsigned)atoi(argv[8]);
    cfg.near = atof(argv[9]);
    cfg.far = atof(argv[10]);
    cfg.white_background = atoi(argv[11]);
    cfg.stable_compositing = atoi(argv[12]);
    cfg.chunk_rays = (size_t)atol(argv[13]);
    graf_context *ctx = NULL;
    graf_generator *g = NULL;
    if (graf_context_create_default(NULL, &ctx)) return die("context", "no device");
    if (graf_generator_create(ctx, &cfg, &g)) return die("create", graf_context_last_error(ctx));
    if (graf_generator_load(g, st, "generator", err, sizeof err)) return die("load", err);

    size_t B = z.tensor.shape[0], rays = K * K;
    cl_mem bz = upload(ctx, &z), bc = upload(ctx, &c2w), bp = have_patch ? upload(ctx, &patch) : NULL;
    graf_tensor tz = graf_tensor_2d(bz, 0, GRAF_DTYPE_FLOAT32, B, cfg.z_dim);
    graf_tensor tc = graf_tensor_2d(bc, 0, GRAF_DTYPE_FLOAT32, B, 12);
    tc.ndim = 3;
    tc.shape[1] = 3;
    tc.shape[2] = 4;
    graf_tensor tp = graf_tensor_2d(bp, 0, GRAF_DTYPE_FLOAT32, B, 3);
    const char *perturb = getenv("GRAF_PROBE_PERTURB"), *noise = getenv("GRAF_PROBE_NOISE_STD");
    const char *seed = getenv("GRAF_PROBE_SEED"), *counter = getenv("GRAF_PROBE_COUNTER");
    graf_generator_batch bt = {&tz, &tc, have_patch ? &tp : NULL, K, image, atof(argv[7]),
                               perturb ? atoi(perturb) : 0, noise ? atof(noise) : 0.0,
                               seed ? strtoull(seed, NULL, 10) : 0, counter ? strtoull(counter, NULL, 10) : 0};
    cl_int e;
    cl_mem brgb = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, B * rays * 3 * 4, NULL, &e);
    graf_tensor trgb = graf_tensor_1d(brgb, 0, GRAF_DTYPE_FLOAT32, B * rays * 3);
    if (graf_generator_forward(g, &bt, &trgb)) return die("forward", graf_context_last_error(ctx));
    float *rgb = malloc(B * rays * 3 * 4);
    clEnqueueReadBuffer(graf_context_queue(ctx), brgb, CL_TRUE, 0, B * rays * 3 * 4, rgb, 0, NULL, NULL);
    size_t shape[3] = {B, rays, 3};
    if (graf_npy_save(argv[14], GRAF_FILE_F32, 3, shape, rgb, err, sizeof err)) return die("save", err);

    if (argc == 17) {
        if (graf_npy_load(argv[15], &drgb, err, sizeof err)) return die("d_rgb", err);
        cl_mem bd = upload(ctx, &drgb);
        graf_tensor td = graf_tensor_1d(bd, 0, GRAF_DTYPE_FLOAT32, B * rays * 3);
        if (graf_generator_zero_grad(g) || graf_generator_backward(g, &bt, &td))
            return die("backward", graf_context_last_error(ctx));
        graf_safetensors_writer *w = NULL;
        graf_safetensors_writer_new(&w);
        for (size_t i = 0; i < graf_generator_param_count(g); ++i) {
            const char *name;
            graf_tensor grad;
            graf_generator_param(g, i, &name, NULL, &grad);
            size_t n = graf_tensor_numel(&grad);
            float *host = malloc(n * 4);
            clEnqueueReadBuffer(graf_context_queue(ctx), grad.buffer, CL_TRUE, 0, n * 4, host, 0, NULL, NULL);
            char full[128];
            snprintf(full, sizeof full, "grad.%s", name);
            graf_safetensors_writer_add(w, full, GRAF_FILE_F32, grad.ndim, grad.shape, host);
            free(host);
        }
        if (graf_safetensors_writer_save(w, argv[16], err, sizeof err)) return die("grads", err);
        graf_safetensors_writer_free(w);
        clReleaseMemObject(bd);
        graf_npy_free(&drgb);
    }
    free(rgb);
    clReleaseMemObject(brgb);
    clReleaseMemObject(bz);
    clReleaseMemObject(bc);
    if (bp) clReleaseMemObject(bp);
    graf_generator_release(g);
    graf_context_release(ctx);
    graf_npy_free(&z);
    graf_npy_free(&c2w);
    graf_npy_free(&patch);
    graf_safetensors_free(st);
    return 0;
}
