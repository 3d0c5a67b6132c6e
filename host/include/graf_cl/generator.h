/* graf_cl/generator.h — GRAF's generator: a conditional radiance field
 * rendered by volume compositing. Include <graf_cl.h>.
 *
 *     graf_generator_config cfg = graf_generator_config_default();   // GRAF's defaults
 *     graf_generator_config_from_checkpoint(st, "generator_test", &cfg, err, n); // shapes decide the net
 *     graf_generator *g;
 *     graf_generator_create(ctx, &cfg, &g);
 *     graf_generator_load(g, st, "generator_test", err, n);
 *     graf_generator_render(g, z, c2w, B, 128, focal, rgb, depth, acc);   // host arrays, blocks
 *
 * (tests/test_header_examples.py compiles this example.)
 *
 * The network (graf.md §1.4): a ReLU trunk of `depth` layers of `width`
 * units on [PE(x), z_shape], [PE(x), z_shape] re-concatenated after layer
 * `skip`, a density head (width → 1), a linear feature layer (width →
 * width) and a colour branch [feature, PE(d), z_app] → width_views (ReLU) → 3.
 * Weights keep PyTorch's names (pts_linears.<i>.weight, views_linears.0.*,
 * alpha_linear.*, feature_linear.*, rgb_linear.*) and layout [out, in].
 *
 * Latent codes are constant per image, so their share of a layer (the
 * z columns of its weight) is computed once per image as a bias; the view
 * encoding's share once per ray. The result equals torch's concatenated
 * input; the arithmetic per point drops by the latent and view columns.
 *
 * Memory is bounded: rays are processed in chunks of cfg.chunk_rays (within
 * one image), and the patch backward recomputes each chunk's activations
 * rather than keeping a whole batch's.
 */
#ifndef GRAF_CL_GENERATOR_H
#define GRAF_CL_GENERATOR_H

#include "core.h"
#include "io.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct graf_generator_config {
    /* network */
    unsigned depth;          /* trunk layers (GRAF 8) */
    unsigned width;          /* trunk width (256) */
    unsigned width_views;    /* colour branch width (width / 2) */
    int skip;                /* trunk layer after which the input is re-concatenated (4); -1: none */
    unsigned multires;       /* position encoding frequencies (10) */
    unsigned multires_views; /* direction encoding frequencies (4) */
    int use_viewdirs;        /* 1: PE(d) feeds the colour branch (0: CUB) */
    unsigned z_dim;          /* latent size (256) */
    unsigned dim_appearance; /* its last dim_appearance entries are z_app (128) */
    /* rendering */
    unsigned n_samples;      /* stratified samples per ray (64) */
    unsigned n_importance;   /* hierarchical samples per ray, rendering only (0, as GRAF) */
    double near, far;        /* depths along the optical axis (7.5, 12.5) */
    int lindisp;             /* sample linearly in inverse depth */
    double radius_max;       /* > 0: GRAF's per-ray near/far shift for a variable radius */
    int white_background;    /* rgb += 1 − acc */
    int stable_compositing;  /* log-space transmittance instead of GRAF's cumprod */
    size_t chunk_rays;       /* rays per MLP pass (1024): bounds memory */
    /* Early ray termination, rendering only (graf_generator_render and the
     * deterministic forward): rays are marched in blocks of
     * GRAF_EARLY_STOP_BLOCK samples, and once a ray's transmittance is below
     * ε its remaining samples are not evaluated by the MLP (they count as
     * empty space). Each pixel then differs from the full render by at most
     * the weight it neglects, < ε in rgb and acc, < ε·far in depth. With
     * n_importance > 0 the coarse pass runs in full (the fine depths come from
     * its weights) and the fine pass stops early. 0 (the default): off,
     * today's passes unchanged. */
    double early_stop_transmittance;
} graf_generator_config;

#define GRAF_EARLY_STOP_BLOCK 16 /* samples per ray between termination checks */

GRAF_API graf_generator_config graf_generator_config_default(void);

/* Reads depth, width, width_views, skip, z_dim and dim_appearance from the
 * shapes of `prefix`.* tensors; multires, multires_views and use_viewdirs
 * stay as cfg says (the shapes cannot tell them from latent widths). A
 * checkpoint that does not fit a GRAF generator is an error naming the
 * tensor. Callers that were told a shape (a config file) compare afterwards. */
GRAF_API graf_status graf_generator_config_from_checkpoint(const graf_safetensors *st,
                                                           const char *prefix,
                                                           graf_generator_config *cfg, char *err,
                                                           size_t err_len);
/* Checks ranges (near < far, sizes ≥ 1, dim_appearance ≤ z_dim, …). */
GRAF_API graf_status graf_generator_config_validate(const graf_generator_config *cfg, char *err,
                                                    size_t err_len);

typedef struct graf_generator graf_generator;

/* Allocates parameters (initialised to zero; load or init them) and scratch. */
GRAF_API graf_status graf_generator_create(graf_context *ctx, const graf_generator_config *cfg,
                                           graf_generator **out);
GRAF_API void graf_generator_release(graf_generator *g);
GRAF_API const graf_generator_config *graf_generator_get_config(const graf_generator *g);

/* PyTorch's default nn.Linear initialisation, U(−1/√in, 1/√in) for weights
 * and biases, from the counter-based RNG (seed, stream). */
GRAF_API graf_status graf_generator_init(graf_generator *g, uint64_t seed, uint32_t stream);
/* Loads every `prefix`.<name> tensor (F32 or F64); a missing or misshapen
 * tensor is an error naming it. */
GRAF_API graf_status graf_generator_load(graf_generator *g, const graf_safetensors *st,
                                         const char *prefix, char *err, size_t err_len);
/* Adds `prefix`.<name> tensors (F32, PyTorch layout) to a checkpoint writer. */
GRAF_API graf_status graf_generator_save(graf_generator *g, graf_safetensors_writer *w,
                                         const char *prefix);

/* Deterministic full-image render (no jitter, no noise), host arrays:
 *   z [B, z_dim], c2w [B, 3, 4] (row-major, camera-to-world),
 *   rgb [B, size, size, 3] in [0, 1], depth and acc [B, size, size] (may be NULL).
 * focal in pixels. Blocks until done. */
GRAF_API graf_status graf_generator_render(graf_generator *g, const float *z, const float *c2w,
                                           size_t batch, size_t size, double focal, float *rgb,
                                           float *depth, float *acc);

/* Points the last forward or render evaluated with the MLP (both passes),
 * and how many a render without early termination evaluates. */
GRAF_API graf_status graf_generator_points_evaluated(const graf_generator *g, size_t *evaluated, size_t *total);

/* NeRF's fine network: with n_importance > 0 the hierarchical pass runs
 * `fine` on the merged samples, as GRAF does for checkpoints trained with
 * N_importance > 0 (generator_fine / generator_fine_test). fine must share the
 * context, z_dim, dim_appearance, multires(_views), use_viewdirs, n_samples,
 * n_importance and chunk_rays (GRAF_ERROR_CONFIG otherwise), and outlive g;
 * NULL (the default) lets g serve both passes. */
GRAF_API graf_status graf_generator_set_fine(graf_generator *g, graf_generator *fine);

/* ---------------------------------------------------------------- training */

/* One batch of rays for the patch forward/backward, all on the device. */
typedef struct graf_generator_batch {
    const graf_tensor *z;      /* [B, z_dim] */
    const graf_tensor *c2w;    /* [B, 3, 4] */
    const graf_tensor *patch;  /* [B, 3] (scale, dx, dy) as graf_patch_params; NULL: full images */
    size_t K;                  /* rays per side: patch side, or the image side when patch is NULL */
    size_t image_size;         /* H = W of the image the patch grid lies in */
    double focal;              /* pixels, for image_size */
    int perturb;               /* stratified jitter */
    double noise_std;          /* density noise N(0, std²) before the ReLU; 0: none */
    uint64_t seed, counter;    /* RNG key and position of this batch's draws */
} graf_generator_batch;

/* rgb [B, K·K, 3] (ray p = j·K + i), as GRAF's generator before its ×2−1. */
GRAF_API graf_status graf_generator_forward(graf_generator *g, const graf_generator_batch *batch,
                                            const graf_tensor *rgb);
/* Adds ∂L/∂θ for d_rgb [B, K·K, 3] (the gradient of the loss w.r.t. the
 * forward's rgb, same batch, same RNG position: the draws are replayed) to
 * the parameter gradients. */
GRAF_API graf_status graf_generator_backward(graf_generator *g, const graf_generator_batch *batch,
                                             const graf_tensor *d_rgb);
GRAF_API graf_status graf_generator_zero_grad(graf_generator *g);

/* The parameters in PyTorch's state-dict order: name, value and gradient
 * (dense float32 tensors, PyTorch layout: the generator is float32). */
GRAF_API size_t graf_generator_param_count(const graf_generator *g);
GRAF_API graf_status graf_generator_param(graf_generator *g, size_t index, const char **name,
                                          graf_tensor *value, graf_tensor *grad);
/* Must be called after parameters change on the device (optimiser steps,
 * EMA): refreshes the transposed copies the forward reads. */
GRAF_API graf_status graf_generator_sync(graf_generator *g);

#ifdef __cplusplus
}
#endif
#endif
