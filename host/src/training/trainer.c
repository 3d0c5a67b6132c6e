/* trainer.c — GRAF's training iteration (graf_cl/trainer.h): real patches,
 * the D step with R1, the G step, EMA and the schedules, every draw keyed by
 * (seed, iteration, purpose, image) as docs/trace.md lists. */
#include "trainer_internal.h"

#include <Random123/philox.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

graf_status train_fail(char *err, size_t err_len, graf_status status, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (err && err_len) snprintf(err, err_len, "%s", msg);
    graf_log(0, "%s", msg);
    return status;
}

/* An op failed: its message is the context's last error. */
#define TRY_OP(t, err, err_len, what, call)                                                          \
    do {                                                                                             \
        graf_status op_st_ = (call);                                                                 \
        if (op_st_ != GRAF_SUCCESS)                                                                  \
            return train_fail(err, err_len, op_st_, "train: iteration %lld: %s: %s",               \
                              (long long)(t)->iteration, what, graf_context_last_error((t)->ctx)); \
    } while (0)

static double now_seconds(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* ------------------------------------------------------------ buffers */

static cl_mem dev_alloc(graf_trainer *t, size_t floats)
{
    cl_int e;
    cl_mem m = clCreateBuffer(graf_context_cl_context(t->ctx), CL_MEM_READ_WRITE,
                              (floats ? floats : 1) * sizeof(float), NULL, &e);
    return e == CL_SUCCESS ? m : NULL;
}

graf_status train_read(graf_trainer *t, cl_mem buf, size_t count, float *host)
{
    if (!count) return GRAF_SUCCESS;
    cl_int e = clEnqueueReadBuffer(graf_context_queue(t->ctx), buf, CL_TRUE, 0, count * sizeof(float), host, 0,
                                   NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : (graf_status)e;
}

graf_status train_write(graf_trainer *t, cl_mem buf, size_t count, const float *host)
{
    if (!count) return GRAF_SUCCESS;
    cl_int e = clEnqueueWriteBuffer(graf_context_queue(t->ctx), buf, CL_TRUE, 0, count * sizeof(float), host, 0,
                                    NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : (graf_status)e;
}

static graf_tensor tensor_nd(cl_mem buf, int ndim, const size_t *shape)
{
    graf_tensor x = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, shape[0]);
    x.ndim = ndim;
    for (int i = 0; i < ndim; ++i) x.shape[i] = shape[i];
    return x;
}
static graf_tensor t1(cl_mem b, size_t n) { return tensor_nd(b, 1, (size_t[]){n}); }
static graf_tensor t2(cl_mem b, size_t r, size_t c) { return tensor_nd(b, 2, (size_t[]){r, c}); }
static graf_tensor t3(cl_mem b, size_t a, size_t r, size_t c) { return tensor_nd(b, 3, (size_t[]){a, r, c}); }
static graf_tensor t4(cl_mem b, size_t a, size_t c, size_t h, size_t w)
{
    return tensor_nd(b, 4, (size_t[]){a, c, h, w});
}

/* ------------------------------------------------------------- create */

static void release_mem(cl_mem *m)
{
    if (*m) clReleaseMemObject(*m);
    *m = NULL;
}

void graf_trainer_release(graf_trainer *t)
{
    if (!t) return;
    train_optimisers_release(t);
    cl_mem *mems[] = {&t->real_u, &t->real_patch_u, &t->real_patch, &t->real_extract_patch, &t->real_raw,
                      &t->real_x, &t->real_d_flip_u, &t->rgb, &t->x_fake, &t->logits, &t->d_logits, &t->d_x,
                      &t->d_rgb, &t->reduce_scratch, &t->reduce_out};
    for (size_t i = 0; i < sizeof mems / sizeof *mems; ++i) release_mem(mems[i]);
    for (int p = 0; p < 2; ++p) {
        train_phase_buffers *b = &t->phase[p];
        cl_mem *pm[] = {&b->z, &b->pose_u, &b->c2w, &b->patch_u, &b->patch, &b->flip_u};
        for (size_t i = 0; i < sizeof pm / sizeof *pm; ++i) release_mem(pm[i]);
    }
    graf_generator_release(t->g);
    graf_generator_release(t->g_ema);
    graf_discriminator_release(t->d);
    free(t->perm);
    free(t->pack);
    free(t);
}

graf_status graf_trainer_create(graf_context *ctx, const graf_train_config *cfg, graf_image_folder *data,
                                graf_trainer **out, char *err, size_t err_len)
{
    if (!ctx || !cfg || !data || !out)
        return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_create: a required argument is NULL");
    *out = NULL;
    graf_status st = graf_train_config_validate(cfg, err, err_len);
    if (st) return st;
    size_t n_images = graf_image_folder_count(data);
    if (n_images < cfg->batch_size)
        return train_fail(err, err_len, GRAF_ERROR_CONFIG,
                          "train: the dataset has %zu images, fewer than training.batch_size %u (GRAF drops "
                          "the last partial batch, so no batch is complete)",
                          n_images, cfg->batch_size);
    if (n_images > UINT32_MAX)
        return train_fail(err, err_len, GRAF_ERROR_CONFIG, "train: %zu images is more than 2^32 - 1", n_images);

    graf_trainer *t = calloc(1, sizeof *t);
    if (!t) return train_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: out of host memory");
    t->ctx = ctx;
    t->cfg = *cfg;
    t->data = data;
    t->seed = cfg->seed;
    t->B = t->B_global = cfg->batch_size; /* one process: the whole batch (graf_trainer_set_shard) */
    t->P = cfg->patch;
    t->PP = t->P * t->P;
    t->focal = graf_train_config_focal(cfg, cfg->imsize);
    t->perm_epoch = -1;
    t->perm = malloc(n_images * sizeof *t->perm);

    graf_generator_config gc = cfg->generator;
    graf_discriminator_config dc = cfg->discriminator;
    dc.imsize = cfg->patch;
    if (!t->perm) st = train_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: out of host memory");
    if (!st && (st = graf_generator_create(ctx, &gc, &t->g)))
        train_fail(err, err_len, st, "train: generator: %s", graf_context_last_error(ctx));
    if (!st && (st = graf_generator_create(ctx, &gc, &t->g_ema)))
        train_fail(err, err_len, st, "train: EMA generator: %s", graf_context_last_error(ctx));
    if (!st && (st = graf_discriminator_create(ctx, &dc, &t->d)))
        train_fail(err, err_len, st, "train: discriminator: %s", graf_context_last_error(ctx));
    if (st) {
        graf_trainer_release(t);
        return st;
    }

    const size_t B = t->B, PP = t->PP, Z = gc.z_dim;
    cl_mem *one_per_image[] = {&t->real_u, &t->real_d_flip_u, &t->logits, &t->d_logits};
    for (size_t i = 0; i < 4; ++i) *one_per_image[i] = dev_alloc(t, B);
    t->real_patch_u = dev_alloc(t, B * 3);
    t->real_patch = dev_alloc(t, B * 3);
    t->real_extract_patch = dev_alloc(t, B * 3);
    cl_mem *images[] = {&t->real_raw, &t->real_x, &t->rgb, &t->x_fake, &t->d_x, &t->d_rgb};
    for (size_t i = 0; i < 6; ++i) *images[i] = dev_alloc(t, B * 3 * PP);
    for (int p = 0; p < 2; ++p) {
        train_phase_buffers *b = &t->phase[p];
        b->z = dev_alloc(t, B * Z);
        b->pose_u = dev_alloc(t, B * 3);
        b->c2w = dev_alloc(t, B * 12);
        b->patch_u = dev_alloc(t, B * 3);
        b->patch = dev_alloc(t, B * 3);
        b->flip_u = dev_alloc(t, B);
    }
    /* The gradient check sums the largest parameter at most. */
    size_t largest = 0;
    for (size_t i = 0; i < graf_generator_param_count(t->g); ++i) {
        graf_tensor v, g;
        const char *name;
        if (!graf_generator_param(t->g, i, &name, &v, &g) && graf_tensor_numel(&v) > largest)
            largest = graf_tensor_numel(&v);
    }
    for (size_t i = 0; i < graf_discriminator_param_count(t->d); ++i) {
        graf_tensor v, g;
        const char *name;
        if (!graf_discriminator_param(t->d, i, &name, &v, &g) && graf_tensor_numel(&v) > largest)
            largest = graf_tensor_numel(&v);
    }
    t->reduce_scratch_elems = graf_reduce_sum_scratch_elements(largest);
    t->reduce_scratch = dev_alloc(t, t->reduce_scratch_elems);
    t->reduce_out = dev_alloc(t, 1);

    int ok = t->real_u && t->real_d_flip_u && t->logits && t->d_logits && t->real_patch_u && t->real_patch &&
             t->real_extract_patch && t->reduce_scratch && t->reduce_out;
    for (size_t i = 0; i < 6; ++i) ok = ok && *images[i];
    for (int p = 0; p < 2; ++p) {
        train_phase_buffers *b = &t->phase[p];
        ok = ok && b->z && b->pose_u && b->c2w && b->patch_u && b->patch && b->flip_u;
    }
    if (!ok) st = train_fail(err, err_len, CL_MEM_OBJECT_ALLOCATION_FAILURE, "train: device buffers");
    if (!st) st = train_optimisers_create(t, err, err_len);
    if (!st) st = train_schedules_init(t, err, err_len);
    if (st) {
        graf_trainer_release(t);
        return st;
    }
    *out = t;
    return GRAF_SUCCESS;
}

int64_t graf_trainer_iteration(const graf_trainer *t) { return t ? t->iteration : -1; }
graf_generator *graf_trainer_generator(graf_trainer *t, int ema) { return t ? (ema ? t->g_ema : t->g) : NULL; }
graf_discriminator *graf_trainer_discriminator(graf_trainer *t) { return t ? t->d : NULL; }

/* ----------------------------------------------------------- the draws */

/* Counter of element j of image b of a per-iteration draw (docs/trace.md). */
static uint64_t draw_counter(int64_t it, size_t per_image, size_t b)
{
    return ((uint64_t)it << 32) + (uint64_t)per_image * b;
}

/* Word w of the host Philox stream (the same words graf_rng_philox_raw gives). */
static uint32_t philox_word(uint64_t seed, uint32_t stream, uint64_t w)
{
    uint64_t block = w / 4;
    philox4x32_ctr_t c = {{(uint32_t)block, (uint32_t)(block >> 32), stream, 0}};
    philox4x32_key_t k = {{(uint32_t)seed, (uint32_t)(seed >> 32)}};
    philox4x32_ctr_t r = philox4x32(c, k);
    return r.v[w % 4];
}

/* The dataset order of epoch e: Fisher–Yates with word e·2^32 + k choosing
 * position floor(word·(k+1)/2^32) for k = n−1 … 1. */
static void epoch_permutation(graf_trainer *t, int64_t epoch)
{
    if (t->perm_epoch == epoch) return;
    size_t n = graf_image_folder_count(t->data);
    for (size_t i = 0; i < n; ++i) t->perm[i] = (uint32_t)i;
    for (size_t k = n - 1; k >= 1 && n > 1; --k) {
        uint32_t w = philox_word(t->seed, TRAIN_STREAM_PERMUTATION, ((uint64_t)epoch << 32) + k);
        size_t j = (size_t)(((uint64_t)w * (uint64_t)(k + 1)) >> 32);
        uint32_t tmp = t->perm[k];
        t->perm[k] = t->perm[j];
        t->perm[j] = tmp;
    }
    t->perm_epoch = epoch;
}

/* GRAF's noise std after decrease_nerf_noise(k) (graf.md §2.4), from the
 * iteration number: k < 0 (before the first call) gives the config value. */
static double noise_std_at(const graf_train_config *cfg, int64_t k)
{
    if (!cfg->decrease_noise || k < 0) return cfg->raw_noise_std;
    const int64_t end = 5000;
    int64_t kk = k < end ? k : end - 1; /* GRAF stops updating after 4999 */
    return cfg->raw_noise_std - cfg->raw_noise_std / (double)end * (double)kk;
}

/* -------------------------------------------------------- trace output */

typedef struct trace_ctx {
    graf_trainer *t;
    graf_safetensors_writer *w;
    char *err;
    size_t err_len;
} trace_ctx;

static graf_status trace_floats(trace_ctx *tc, const char *name, const float *data, int ndim, const size_t *shape)
{
    graf_status st = graf_safetensors_writer_add(tc->w, name, GRAF_FILE_F32, ndim, shape, data);
    if (st) return train_fail(tc->err, tc->err_len, st, "train: trace: cannot add '%s'", name);
    return GRAF_SUCCESS;
}

static graf_status trace_device(trace_ctx *tc, const char *name, cl_mem buf, int ndim, const size_t *shape)
{
    size_t n = 1;
    for (int i = 0; i < ndim; ++i) n *= shape[i];
    float *host = malloc((n ? n : 1) * sizeof *host);
    if (!host) return train_fail(tc->err, tc->err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: trace: memory");
    graf_status st = train_read(tc->t, buf, n, host);
    if (!st) st = trace_floats(tc, name, host, ndim, shape);
    free(host);
    return st;
}

static graf_status trace_scalar(trace_ctx *tc, const char *name, double v)
{
    float f = (float)v;
    return trace_floats(tc, name, &f, 0, NULL);
}

static graf_status trace_flags(trace_ctx *tc, const char *name, const int32_t *flags, size_t B)
{
    graf_status st = graf_safetensors_writer_add(tc->w, name, GRAF_FILE_I32, 1, (size_t[]){B}, flags);
    if (st) return train_fail(tc->err, tc->err_len, st, "train: trace: cannot add '%s'", name);
    return GRAF_SUCCESS;
}

/* grid[b][j][i] = (s·lin_i + dx, s·lin_j + dy), lin = linspace(−1, 1, P). */
static graf_status trace_grid(trace_ctx *tc, const char *name, cl_mem patch)
{
    graf_trainer *t = tc->t;
    size_t B = t->B, P = t->P;
    float *par = malloc(B * 3 * sizeof *par), *grid = malloc(B * P * P * 2 * sizeof *grid);
    graf_status st = (par && grid) ? train_read(t, patch, B * 3, par) : GRAF_ERROR_OUT_OF_HOST_MEMORY;
    for (size_t b = 0; !st && b < B; ++b)
        for (size_t j = 0; j < P; ++j)
            for (size_t i = 0; i < P; ++i) {
                double li = P > 1 ? -1.0 + 2.0 * (double)i / (double)(P - 1) : -1.0;
                double lj = P > 1 ? -1.0 + 2.0 * (double)j / (double)(P - 1) : -1.0;
                float *g = grid + ((b * P + j) * P + i) * 2;
                g[0] = (float)(par[b * 3] * li + par[b * 3 + 1]);
                g[1] = (float)(par[b * 3] * lj + par[b * 3 + 2]);
            }
    if (!st) st = trace_floats(tc, name, grid, 4, (size_t[]){B, P, P, 2});
    free(par);
    free(grid);
    return st;
}

/* The generator's jitter uniforms and noise normals of a phase, regenerated
 * at the counters the generator draws them from. */
static graf_status trace_generator_draws(trace_ctx *tc, const char *phase, const graf_generator_batch *bt)
{
    graf_trainer *t = tc->t;
    size_t N = t->cfg.generator.n_samples, n = t->B * t->PP * N;
    cl_mem tmp = dev_alloc(t, n);
    if (!tmp) return train_fail(tc->err, tc->err_len, CL_MEM_OBJECT_ALLOCATION_FAILURE, "train: trace buffer");
    graf_tensor x = t1(tmp, n);
    size_t shape[3] = {t->B, t->PP, N};
    char name[64];
    graf_status st = GRAF_SUCCESS;
    if (bt->perturb) {
        st = graf_rng_uniform(t->ctx, bt->seed, 1, bt->counter, &x, NULL);
        snprintf(name, sizeof name, "%s.t_rand", phase);
        if (!st) st = trace_device(tc, name, tmp, 3, shape);
    }
    if (!st && bt->noise_std > 0) {
        st = graf_rng_normal(t->ctx, bt->seed, 2, bt->counter, &x, NULL);
        snprintf(name, sizeof name, "%s.noise", phase);
        if (!st) st = trace_device(tc, name, tmp, 3, shape);
    }
    clReleaseMemObject(tmp);
    return st;
}

/* ---------------------------------------------------- pieces of a step */

/* flags[b] = u[b] < 0.5 of a device uniform draw (GRAF's coin flips). */
static graf_status read_flags(graf_trainer *t, cl_mem u, int32_t *flags)
{
    float host[4096];
    size_t B = t->B;
    float *h = B <= 4096 ? host : malloc(B * sizeof *h);
    if (!h) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    graf_status st = train_read(t, u, B, h);
    for (size_t b = 0; !st && b < B; ++b) flags[b] = h[b] < 0.5f;
    if (h != host) free(h);
    return st;
}

/* The real batch: indices, flips, patches, pixels in t->real_x [B,3,P,P]. */
static graf_status real_batch(graf_trainer *t, double min_scale, trace_ctx *tc, char *err, size_t err_len)
{
    const size_t B = t->B, P = t->P;
    const int64_t it = t->iteration;
    size_t n_images = graf_image_folder_count(t->data), per_epoch = n_images / t->B_global;
    epoch_permutation(t, it / (int64_t)per_epoch);
    const uint32_t *idx = t->perm + (size_t)(it % (int64_t)per_epoch) * t->B_global + t->b0;

    graf_image_folder_view v;
    graf_status st = graf_image_folder_gather(t->data, idx, B, &v, err, err_len);
    if (st) return st;

    graf_tensor flip_u = t1(t->real_u, B), pu = t2(t->real_patch_u, B, 3), pp = t2(t->real_patch, B, 3);
    TRY_OP(t, err, err_len, "real flips", graf_rng_uniform(t->ctx, t->seed, TRAIN_STREAM_REAL_FLIP,
                                                           draw_counter(it, 1, t->b0), &flip_u, NULL));
    TRY_OP(t, err, err_len, "real patch draws", graf_rng_uniform(t->ctx, t->seed, TRAIN_STREAM_REAL_PATCH,
                                                                 draw_counter(it, 3, t->b0), &pu, NULL));
    TRY_OP(t, err, err_len, "real patches",
           graf_patch_params(t->ctx, min_scale, t->cfg.max_scale, &pu, &pp, NULL));

    /* A mirrored image's patch at (s, dx, dy) is the mirror of the original's
     * patch at (s, −dx, dy): cut that one, then flip the pixels. Without
     * data.flip the patch is cut straight into real_x. */
    int32_t flips[4096];
    if (B > 4096) return train_fail(err, err_len, GRAF_ERROR_CONFIG, "train: batch_size above 4096");
    for (size_t b = 0; b < B; ++b) flips[b] = 0;
    graf_tensor x = t4(t->real_x, B, 3, P, P);
    if (t->cfg.random_flip) {
        float par[3 * 4096], flip_values[4096];
        TRY(read_flags(t, t->real_u, flips));
        TRY(train_read(t, t->real_patch, B * 3, par));
        for (size_t b = 0; b < B; ++b)
            if (flips[b]) par[3 * b + 1] = -par[3 * b + 1];
        TRY(train_write(t, t->real_extract_patch, B * 3, par));
        /* graf_image_hflip mirrors image b where u[b] < p: 0 for a flip, 1 for none */
        for (size_t b = 0; b < B; ++b) flip_values[b] = flips[b] ? 0.0f : 1.0f;
        TRY(train_write(t, t->real_u, B, flip_values));
        graf_tensor ep = t2(t->real_extract_patch, B, 3), raw = t4(t->real_raw, B, 3, P, P), fu = t1(t->real_u, B);
        TRY_OP(t, err, err_len, "real patch extraction",
               graf_patch_extract_u8(t->ctx, v.images, v.images_offset, v.nhwc, &ep, v.indices, v.indices_offset,
                                     &raw, NULL));
        TRY_OP(t, err, err_len, "real flips", graf_image_hflip(t->ctx, &raw, &fu, 0.5, &x, NULL));
    } else {
        TRY_OP(t, err, err_len, "real patch extraction",
               graf_patch_extract_u8(t->ctx, v.images, v.images_offset, v.nhwc, &pp, v.indices, v.indices_offset,
                                     &x, NULL));
    }

    if (tc) {
        int32_t ind[4096];
        for (size_t b = 0; b < B; ++b) ind[b] = (int32_t)idx[b];
        graf_status s2 = trace_flags(tc, "real.indices", ind, B);
        if (!s2) s2 = trace_flags(tc, "real.flip", flips, B);
        if (!s2) s2 = trace_device(tc, "real.patch", t->real_patch, 2, (size_t[]){B, 3});
        if (!s2) s2 = trace_grid(tc, "real.grid", t->real_patch);
        if (!s2) s2 = trace_device(tc, "real.pixels", t->real_x, 4, (size_t[]){B, 3, P, P});
        if (s2) return s2;
    }
    return GRAF_SUCCESS;
}

/* D's own flip draws of one forward: NULL when discriminator.hflip is off. */
static graf_status d_flip(graf_trainer *t, uint32_t stream, cl_mem u, const graf_tensor **out, graf_tensor *storage,
                          trace_ctx *tc, const char *trace_name, char *err, size_t err_len)
{
    int32_t flags[4096];
    *out = NULL;
    if (t->cfg.hflip) {
        *storage = t1(u, t->B);
        TRY_OP(t, err, err_len, "D flip draws",
               graf_rng_uniform(t->ctx, t->seed, stream, draw_counter(t->iteration, 1, t->b0), storage, NULL));
        *out = storage;
    }
    if (!tc) return GRAF_SUCCESS;
    if (t->cfg.hflip) {
        TRY(read_flags(t, u, flags));
    } else {
        for (size_t b = 0; b < t->B; ++b) flags[b] = 0;
    }
    return trace_flags(tc, trace_name, flags, t->B);
}

/* B fakes of a phase (0: D step, 1: G step) into t->x_fake, GRAF's ×2 − 1. */
static graf_status fake_batch(graf_trainer *t, int phase, double min_scale, double noise_std,
                              graf_generator_batch *bt, trace_ctx *tc, char *err, size_t err_len)
{
    const size_t B = t->B, P = t->P, Z = t->cfg.generator.z_dim;
    const int64_t it = t->iteration;
    const uint32_t base = phase ? TRAIN_STREAM_G_BASE : TRAIN_STREAM_D_BASE;
    train_phase_buffers *pb = &t->phase[phase];
    graf_tensor z = t2(pb->z, B, Z), pu = t2(pb->pose_u, B, 3), c2w = t3(pb->c2w, B, 3, 4);
    graf_tensor qu = t2(pb->patch_u, B, 3), patch = t2(pb->patch, B, 3);
    TRY_OP(t, err, err_len, "latent draws",
           graf_rng_normal(t->ctx, t->seed, base + TRAIN_DRAW_Z, draw_counter(it, Z, t->b0), &z, NULL));
    TRY_OP(t, err, err_len, "pose draws",
           graf_poses_sample(t->ctx, t->seed, base + TRAIN_DRAW_POSES, draw_counter(it, 3, t->b0), &t->cfg.poses, &pu,
                             &c2w, NULL));
    TRY_OP(t, err, err_len, "patch draws",
           graf_rng_uniform(t->ctx, t->seed, base + TRAIN_DRAW_PATCH, draw_counter(it, 3, t->b0), &qu, NULL));
    TRY_OP(t, err, err_len, "fake patches", graf_patch_params(t->ctx, min_scale, t->cfg.max_scale, &qu, &patch, NULL));

    memset(bt, 0, sizeof *bt);
    bt->z = NULL; /* set below: the tensors live in this frame's caller */
    bt->K = P;
    bt->image_size = t->cfg.imsize;
    bt->focal = t->focal;
    bt->perturb = t->cfg.perturb > 0;
    bt->noise_std = noise_std;
    bt->seed = t->seed;
    /* the generator draws image b at counter + b·P²·N: start at global image b0 */
    bt->counter = ((uint64_t)(2 * it + phase) << 40) + (uint64_t)t->b0 * t->PP * t->cfg.generator.n_samples;
    graf_generator_batch run = *bt;
    run.z = &z;
    run.c2w = &c2w;
    run.patch = &patch;
    graf_tensor rgb = t3(t->rgb, B, t->PP, 3), x = t4(t->x_fake, B, 3, P, P);
    TRY_OP(t, err, err_len, phase ? "G step render" : "D step render", graf_generator_forward(t->g, &run, &rgb));
    TRY_OP(t, err, err_len, "fake images", graf_rays_to_nchw(t->ctx, B, t->PP, 3, 2.0, -1.0, &rgb, &x, NULL));

    if (tc) {
        const char *ph = phase ? "g" : "d";
        char name[64];
        snprintf(name, sizeof name, "%s.z", ph);
        graf_status s2 = trace_device(tc, name, pb->z, 2, (size_t[]){B, Z});
        snprintf(name, sizeof name, "%s.poses", ph);
        if (!s2) s2 = trace_device(tc, name, pb->c2w, 3, (size_t[]){B, 3, 4});
        snprintf(name, sizeof name, "%s.patch", ph);
        if (!s2) s2 = trace_device(tc, name, pb->patch, 2, (size_t[]){B, 3});
        snprintf(name, sizeof name, "%s.grid", ph);
        if (!s2) s2 = trace_grid(tc, name, pb->patch);
        if (!s2) s2 = trace_generator_draws(tc, ph, &run);
        snprintf(name, sizeof name, "%s.noise_std", ph);
        if (!s2) s2 = trace_scalar(tc, name, noise_std);
        if (s2) return s2;
    }
    return GRAF_SUCCESS;
}

/* Sum of a gradient: non-finite iff some element is (or the sum overflows,
 * which is as fatal to RMSprop). */
static graf_status check_gradients(graf_trainer *t, int generator, char *err, size_t err_len)
{
    size_t n = generator ? graf_generator_param_count(t->g) : graf_discriminator_param_count(t->d);
    for (size_t i = 0; i < n; ++i) {
        const char *name;
        graf_tensor v, g;
        graf_status st = generator ? graf_generator_param(t->g, i, &name, &v, &g)
                                   : graf_discriminator_param(t->d, i, &name, &v, &g);
        if (st) return st;
        if (!g.buffer || !graf_tensor_numel(&g)) continue;
        graf_tensor flat = t1(g.buffer, graf_tensor_numel(&g)), s = t1(t->reduce_scratch, t->reduce_scratch_elems);
        graf_tensor y = t1(t->reduce_out, 1);
        flat.offset = g.offset;
        TRY_OP(t, err, err_len, "gradient check", graf_reduce_sum(t->ctx, &flat, &s, &y, NULL));
        float sum;
        TRY(train_read(t, t->reduce_out, 1, &sum));
        if (!isfinite(sum))
            return train_fail(err, err_len, GRAF_ERROR_NUMERIC,
                              "train: iteration %lld: the gradient of %s.%s is not finite (sum %g); stopped "
                              "before the optimiser step",
                              (long long)t->iteration, generator ? "generator" : "discriminator", name, sum);
    }
    return GRAF_SUCCESS;
}

static graf_status check_loss(graf_trainer *t, const char *what, double v, char *err, size_t err_len)
{
    if (isfinite(v)) return GRAF_SUCCESS;
    return train_fail(err, err_len, GRAF_ERROR_NUMERIC, "train: iteration %lld: %s is %g; stopped",
                      (long long)t->iteration, what, v);
}

/* RMSprop over every parameter with a gradient. */
static graf_status rmsprop(graf_trainer *t, int generator, double lr, char *err, size_t err_len)
{
    train_optimiser *o = generator ? &t->opt_g : &t->opt_d;
    graf_rmsprop_params hp = graf_rmsprop_params_default();
    hp.lr = lr;
    hp.alpha = t->cfg.rmsprop_alpha;
    hp.eps = t->cfg.rmsprop_eps;
    for (size_t i = 0; i < o->n; ++i) {
        if (!o->square_avg[i]) continue;
        const char *name;
        graf_tensor v, g;
        TRY(generator ? graf_generator_param(t->g, i, &name, &v, &g) : graf_discriminator_param(t->d, i, &name, &v, &g));
        graf_tensor sq = v;
        sq.buffer = o->square_avg[i];
        sq.offset = 0;
        TRY_OP(t, err, err_len, "RMSprop", graf_rmsprop_step(t->ctx, &hp, &v, &g, &sq, NULL, NULL));
    }
    o->steps += 1;
    return GRAF_SUCCESS;
}

static graf_status ema_update(graf_trainer *t, char *err, size_t err_len)
{
    if (!t->cfg.take_model_average) return GRAF_SUCCESS;
    size_t n = graf_generator_param_count(t->g);
    for (size_t i = 0; i < n; ++i) {
        const char *name;
        graf_tensor v, g, ve, ge;
        TRY(graf_generator_param(t->g, i, &name, &v, &g));
        TRY(graf_generator_param(t->g_ema, i, &name, &ve, &ge));
        TRY_OP(t, err, err_len, "EMA", graf_ema_update(t->ctx, t->cfg.model_average_beta, &ve, &v, NULL));
    }
    TRY_OP(t, err, err_len, "EMA", graf_generator_sync(t->g_ema));
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------------- a step */

static const char *const phase_names[GRAF_TRAIN_PHASES] = {
    "real", "d_real", "r1", "d_render", "d_fake", "d_update", "g_render", "g_d", "g_backward", "g_update"};

const char *graf_train_phase_name(int phase)
{
    return phase >= 0 && phase < GRAF_TRAIN_PHASES ? phase_names[phase] : "unknown";
}

void graf_trainer_set_profiling(graf_trainer *t, int on)
{
    if (t) t->profiling = on != 0;
}

/* Ends a phase: with profiling on, drains the queue and books its time. */
static void phase_end(graf_trainer *t, graf_train_stats *s, int phase, double *mark)
{
    if (!t->profiling) return;
    graf_context_finish(t->ctx);
    double now = now_seconds();
    s->phase_seconds[phase] += now - *mark;
    *mark = now;
}

graf_status graf_trainer_step(graf_trainer *t, graf_safetensors_writer *draws, graf_train_stats *stats, char *err,
                              size_t err_len)
{
    if (!t) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_step: trainer is NULL");
    const double t0 = now_seconds();
    const graf_train_config *cfg = &t->cfg;
    const size_t B = t->B, P = t->P;
    const int64_t it = t->iteration;
    trace_ctx tcs = {t, draws, err, err_len}, *tc = draws ? &tcs : NULL;
    graf_train_stats s;
    memset(&s, 0, sizeof s);
    s.iteration = it;
    s.lr_g = t->opt_g.schedule.lr;
    s.lr_d = t->opt_d.schedule.lr;
    TRY_OP(t, err, err_len, "patch scale",
           graf_patch_min_scale((uint64_t)it, cfg->min_scale, cfg->max_scale, cfg->scale_anneal, &s.min_scale));
    s.noise_std_d = noise_std_at(cfg, it - 1);
    s.noise_std_g = noise_std_at(cfg, it);

    double mark = t0;
    /* 1. real patches */
    TRY(real_batch(t, s.min_scale, tc, err, err_len));
    phase_end(t, &s, GRAF_TRAIN_PHASE_REAL, &mark);

    /* 2. the D step */
    graf_tensor logits = t1(t->logits, B), d_logits = t1(t->d_logits, B), flip_storage;
    const graf_tensor *flip;
    graf_tensor x_real = t4(t->real_x, B, 3, P, P), x_fake = t4(t->x_fake, B, 3, P, P);
    TRY_OP(t, err, err_len, "D zero_grad", graf_discriminator_zero_grad(t->d));
    TRY(d_flip(t, TRAIN_STREAM_REAL_D_FLIP, t->real_d_flip_u, &flip, &flip_storage, tc, "real.d_flip", err, err_len));
    TRY_OP(t, err, err_len, "D(real)", graf_discriminator_forward(t->d, &x_real, flip, 0.5, 1, &logits));
    TRY_OP(t, err, err_len, "D real loss", graf_gan_loss(t->ctx, &logits, 1.0, &s.loss_d_real, &d_logits));
    TRY(check_loss(t, "the D loss on real patches", s.loss_d_real, err, err_len));
    TRY_OP(t, err, err_len, "D real backward", graf_discriminator_backward(t->d, &d_logits, NULL));
    phase_end(t, &s, GRAF_TRAIN_PHASE_D_REAL, &mark);
    if (cfg->reg_param > 0) {
        TRY_OP(t, err, err_len, "R1",
               graf_discriminator_r1(t->d, cfg->reg_param, cfg->r1_normalisation, cfg->r1_method, 0.0, &s.loss_r1));
        TRY(check_loss(t, "R1", s.loss_r1, err, err_len));
    }
    phase_end(t, &s, GRAF_TRAIN_PHASE_R1, &mark);
    graf_generator_batch bt;
    TRY(fake_batch(t, 0, s.min_scale, s.noise_std_d, &bt, tc, err, err_len));
    phase_end(t, &s, GRAF_TRAIN_PHASE_D_RENDER, &mark);
    TRY(d_flip(t, TRAIN_STREAM_D_BASE + TRAIN_DRAW_FLIP, t->phase[0].flip_u, &flip, &flip_storage, tc, "d.flip", err,
               err_len));
    TRY_OP(t, err, err_len, "D(fake)", graf_discriminator_forward(t->d, &x_fake, flip, 0.5, 1, &logits));
    TRY_OP(t, err, err_len, "D fake loss", graf_gan_loss(t->ctx, &logits, 0.0, &s.loss_d_fake, &d_logits));
    TRY(check_loss(t, "the D loss on fakes", s.loss_d_fake, err, err_len));
    TRY_OP(t, err, err_len, "D fake backward", graf_discriminator_backward(t->d, &d_logits, NULL));
    phase_end(t, &s, GRAF_TRAIN_PHASE_D_FAKE, &mark);
    TRY(train_allreduce_gradients(t, 0, &s.allreduce_seconds, err, err_len));
    TRY(check_gradients(t, 0, err, err_len));
    TRY(rmsprop(t, 0, s.lr_d, err, err_len));
    phase_end(t, &s, GRAF_TRAIN_PHASE_D_UPDATE, &mark);

    /* 3. the G step */
    TRY_OP(t, err, err_len, "G zero_grad", graf_generator_zero_grad(t->g));
    TRY(fake_batch(t, 1, s.min_scale, s.noise_std_g, &bt, tc, err, err_len));
    phase_end(t, &s, GRAF_TRAIN_PHASE_G_RENDER, &mark);
    TRY(d_flip(t, TRAIN_STREAM_G_BASE + TRAIN_DRAW_FLIP, t->phase[1].flip_u, &flip, &flip_storage, tc, "g.flip", err,
               err_len));
    graf_tensor d_x = t4(t->d_x, B, 3, P, P), d_rgb = t3(t->d_rgb, B, t->PP, 3);
    TRY_OP(t, err, err_len, "D(G(z))", graf_discriminator_forward(t->d, &x_fake, flip, 0.5, 1, &logits));
    TRY_OP(t, err, err_len, "G loss", graf_gan_loss(t->ctx, &logits, 1.0, &s.loss_g, &d_logits));
    TRY(check_loss(t, "the G loss", s.loss_g, err, err_len));
    TRY_OP(t, err, err_len, "G loss backward through D", graf_discriminator_backward(t->d, &d_logits, &d_x));
    TRY_OP(t, err, err_len, "G loss backward to rays", graf_nchw_to_rays(t->ctx, B, t->PP, 3, 2.0, &d_x, &d_rgb, NULL));
    phase_end(t, &s, GRAF_TRAIN_PHASE_G_D, &mark);
    {
        train_phase_buffers *pb = &t->phase[1];
        graf_tensor z = t2(pb->z, B, cfg->generator.z_dim), c2w = t3(pb->c2w, B, 3, 4), patch = t2(pb->patch, B, 3);
        graf_generator_batch run = bt;
        run.z = &z;
        run.c2w = &c2w;
        run.patch = &patch;
        TRY_OP(t, err, err_len, "G backward", graf_generator_backward(t->g, &run, &d_rgb));
    }
    phase_end(t, &s, GRAF_TRAIN_PHASE_G_BACKWARD, &mark);
    TRY(train_allreduce_gradients(t, 1, &s.allreduce_seconds, err, err_len));
    TRY(train_allreduce_losses(t, &s, err, err_len));
    TRY(check_gradients(t, 1, err, err_len));
    TRY(rmsprop(t, 1, s.lr_g, err, err_len));
    TRY_OP(t, err, err_len, "G sync", graf_generator_sync(t->g));
    TRY(ema_update(t, err, err_len));

    /* 4. schedules, counter */
    TRY_OP(t, err, err_len, "lr schedule", graf_multistep_lr_step(t->ctx, &t->opt_g.schedule));
    TRY_OP(t, err, err_len, "lr schedule", graf_multistep_lr_step(t->ctx, &t->opt_d.schedule));
    t->iteration += 1;
    TRY_OP(t, err, err_len, "finish", graf_context_finish(t->ctx));
    phase_end(t, &s, GRAF_TRAIN_PHASE_G_UPDATE, &mark);

    if (tc) {
        graf_status s2 = trace_scalar(tc, "loss.d_real", s.loss_d_real);
        if (!s2) s2 = trace_scalar(tc, "loss.d_fake", s.loss_d_fake);
        if (!s2) s2 = trace_scalar(tc, "loss.r1", s.loss_r1);
        if (!s2) s2 = trace_scalar(tc, "loss.g", s.loss_g);
        if (!s2) s2 = trace_scalar(tc, "lr.g", s.lr_g);
        if (!s2) s2 = trace_scalar(tc, "lr.d", s.lr_d);
        if (s2) return s2;
    }
    s.seconds = now_seconds() - t0;
    if (stats) *stats = s;
    return GRAF_SUCCESS;
}
