/* generator_internal.h — the generator's state, shared by generator.c
 * (parameters, files), generator_forward.c (forward/backward) and
 * generator_config.c (reading a network's shape from a checkpoint). */
#ifndef GRAF_GENERATOR_INTERNAL_H
#define GRAF_GENERATOR_INTERNAL_H

#include "../internal.h"

#define GEN_MAX_DEPTH 16
#define GEN_MAX_PARAMS (2 * GEN_MAX_DEPTH + 8)

enum { GEN_STREAM_JITTER = 1, GEN_STREAM_NOISE = 2 };

/* One PyTorch parameter. Weights: [rows = out, cols = in]; biases: cols = 0. */
typedef struct gen_param {
    char name[64];
    size_t rows, cols;
    cl_mem value, grad;
    cl_mem value_t; /* weights only: Wᵀ [in, out], what the forward reads */
} gen_param;

typedef struct gen_layer {
    gen_param *w, *b;
    size_t in, out;
} gen_layer;

struct graf_generator {
    graf_context *ctx;
    graf_generator_config cfg;
    size_t pe_x, pe_d, z_shape, z_app, in_pts, in_views;
    gen_param params[GEN_MAX_PARAMS];
    size_t n_params;
    gen_layer trunk[GEN_MAX_DEPTH], views, feature, alpha, rgb;

    /* per chunk: R = chunk_rays rays, M = R·n_samples points */
    size_t chunk_points;
    cl_mem u, noise, z_vals, pts, viewdirs, enc_x, enc_d, raw, ray_bias, feat, vh;
    cl_mem weights, mids, fine, z_all; /* hierarchical sampling */
    cl_mem h[GEN_MAX_DEPTH];
    cl_mem d_raw, d_h[2], d_feat, d_vh, d_ray_bias;
    cl_mem scratch;
    size_t scratch_elems;

    /* per batch (grown on demand) */
    size_t batch_cap, rays_cap;
    cl_mem rays_o, rays_d;               /* [B, rays, 3] */
    cl_mem lat0, lat_skip, lat_view;     /* latent biases [B, width] / [B, width_views] */
    cl_mem d_lat0, d_lat_skip, d_lat_view;
    cl_mem out_rgb, out_depth, out_acc;  /* render outputs [B·rays·…] */

    /* NeRF's fine network for the hierarchical pass (graf_generator_set_fine;
     * not owned), or NULL: this network serves both passes. */
    graf_generator *fine_net;

    /* MLP points of the last forward: evaluated, and without early stop */
    size_t points_evaluated, points_total;
};

/* Where a chunk sits: image b, rays [r0, r0 + R) of that image. */
typedef struct gen_chunk {
    size_t b, r0, R, rays;
} gen_chunk;

/* generator_forward.c's chunk passes, for generator_early_stop.c: the MLP on
 * net->pts [R·Ns, 3] and net->viewdirs [R, 3] into net->raw; compositing raw_buf
 * [R, Ns, 4] at depths zbuf into the chunk's rows of rgb_all (and the maps). */
graf_status gen_chunk_mlp(graf_generator *net, const graf_generator_batch *bt, const gen_chunk *c, size_t Ns);
graf_status gen_chunk_composite(graf_generator *g, const graf_generator_batch *bt, const gen_chunk *c,
                                const graf_tensor *rgb_all, int with_maps, size_t Ns, cl_mem zbuf, cl_mem raw_buf);
/* generator_early_stop.c: the MLP over net->pts [R, Ns, 3] (depths zbuf) in
 * blocks, dropping rays whose transmittance fell below ε, then compositing. */
graf_status gen_early_stop_chunk(graf_generator *g, graf_generator *net, const graf_generator_batch *bt,
                                 const gen_chunk *c, const graf_tensor *rgb_all, int with_maps, size_t Ns, cl_mem zbuf);

graf_tensor gen_mat(cl_mem buf, size_t off_elems, size_t rows, size_t cols, size_t ld);
graf_tensor gen_vec(cl_mem buf, size_t off_elems, size_t n);
graf_tensor gen_param_tensor(const gen_param *p, cl_mem buf);
graf_tensor gen_wt_block(const gen_param *w, size_t col0, size_t cols);
graf_tensor gen_w_block(const gen_param *w, cl_mem buf, size_t col0, size_t cols);
graf_status gen_zero(graf_generator *g, cl_mem buf, size_t elems);

#endif
