/* generator_forward.c — the generator's forward and backward passes.
 *
 * Per batch: rays for every image (full image or K×K patch), then the latent
 * biases lat0 = z_s·W0_zᵀ, lat_skip = z_s·W_skip,zᵀ, lat_view = z_a·W_v,zᵀ
 * (one row per image). Per chunk of R rays of one image (M = R·N points):
 *
 *   z, pts, dirs = sample_stratified(rays)         PE_x = posenc(pts), PE_d = posenc(dirs)
 *   h0 = relu(PE_x·W0_xᵀ + b0 + lat0[b])
 *   h_i = relu(h_{i−1}·W_iᵀ + b_i)                   (after the skip: + PE_x·W_i,xᵀ + lat_skip[b])
 *   σ = h·W_αᵀ + b_α    f = h·W_fᵀ + b_f
 *   ray_bias = PE_d·W_v,dᵀ + lat_view[b]            (once per ray, not per point)
 *   v = relu(f·W_v,fᵀ + b_v + ray_bias[ray])        logits = v·W_rgbᵀ + b_rgb
 *   rgb, depth, acc = composite([logits, σ], z)
 *
 * The backward replays each chunk's forward (same RNG counters, so the same
 * jitter and noise), keeping its activations, and walks the same graph back,
 * accumulating parameter gradients; latent-bias gradients are summed over
 * chunks and turned into the z columns' weight gradients once at the end. */
#include "generator_internal.h"

#include <string.h>

#define CHECK_ST(expr)                                                                             \
    do {                                                                                           \
        graf_status st_ = (expr);                                                                  \
        if (st_ != GRAF_SUCCESS) return st_;                                                       \
    } while (0)

static graf_status grow(graf_generator *g, cl_mem *m, size_t elems)
{
    if (*m) clReleaseMemObject(*m);
    cl_int err;
    *m = clCreateBuffer(graf_context_cl_context(g->ctx), CL_MEM_READ_WRITE, (elems ? elems : 1) * sizeof(float), NULL,
                        &err);
    return err == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(g->ctx, (graf_status)err, "generator: allocating %zu floats", elems);
}

/* Batch buffers for B images of `rays` rays each. */
static graf_status ensure_batch(graf_generator *g, size_t B, size_t rays)
{
    if (B <= g->batch_cap && rays <= g->rays_cap) return GRAF_SUCCESS;
    size_t nb = B > g->batch_cap ? B : g->batch_cap, nr = rays > g->rays_cap ? rays : g->rays_cap;
    size_t W = g->cfg.width, WV = g->cfg.width_views;
    CHECK_ST(grow(g, &g->rays_o, nb * nr * 3));
    CHECK_ST(grow(g, &g->rays_d, nb * nr * 3));
    CHECK_ST(grow(g, &g->out_rgb, nb * nr * 3));
    CHECK_ST(grow(g, &g->out_depth, nb * nr));
    CHECK_ST(grow(g, &g->out_acc, nb * nr));
    CHECK_ST(grow(g, &g->lat0, nb * W));
    CHECK_ST(grow(g, &g->lat_skip, nb * W));
    CHECK_ST(grow(g, &g->lat_view, nb * WV));
    CHECK_ST(grow(g, &g->d_lat0, nb * W));
    CHECK_ST(grow(g, &g->d_lat_skip, nb * W));
    CHECK_ST(grow(g, &g->d_lat_view, nb * WV));
    /* The z-column weight gradients: rows = B images. */
    size_t need = graf_linear_backward_weight_scratch_elements(nb, W, g->z_shape + g->z_app, nb);
    if (need > g->scratch_elems) {
        CHECK_ST(grow(g, &g->scratch, need));
        g->scratch_elems = need;
    }
    g->batch_cap = nb;
    g->rays_cap = nr;
    return GRAF_SUCCESS;
}

static graf_status check_batch(graf_generator *g, const graf_generator_batch *bt, size_t *B)
{
    graf_context *ctx = g->ctx;
    if (!bt || !bt->z || !bt->c2w) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "generator: batch, z and c2w are required");
    CHECK_ST(graf_tensor_validate(ctx, bt->z, "z"));
    CHECK_ST(graf_tensor_validate(ctx, bt->c2w, "c2w"));
    /* The generator reads z and c2w as float32 (a float64 z would be misread). */
    if (bt->z->dtype != GRAF_DTYPE_FLOAT32 || bt->c2w->dtype != GRAF_DTYPE_FLOAT32 ||
        (bt->patch && bt->patch->dtype != GRAF_DTYPE_FLOAT32))
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "generator: z, c2w and patch must be float32 (z is %s)",
                         bt->z->dtype == GRAF_DTYPE_FLOAT32 ? "float32" : "float64");
    if (bt->z->ndim != 2 || bt->z->shape[1] != g->cfg.z_dim || !graf_tensor_is_contiguous(bt->z))
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "generator: z must be dense [B, %u]", g->cfg.z_dim);
    *B = bt->z->shape[0];
    if (bt->c2w->ndim != 3 || bt->c2w->shape[0] != *B || bt->c2w->shape[1] != 3 || bt->c2w->shape[2] != 4)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "generator: c2w must be [%zu, 3, 4]", *B);
    if (bt->K < 1 || bt->image_size < 1 || !(bt->focal > 0) || !(bt->noise_std >= 0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "generator: K, image_size ≥ 1, focal > 0, noise_std ≥ 0 required");
    if (!bt->patch && bt->K != bt->image_size)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "generator: without patches K must equal image_size");
    if (*B == 0) return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "generator: empty batch");
    return GRAF_SUCCESS;
}

static graf_build_options compositing_options(const graf_generator *g, int noise)
{
    graf_build_options o = graf_build_options_default();
    if (g->cfg.white_background) o.features |= GRAF_FEATURE_WHITE_BACKGROUND;
    if (g->cfg.stable_compositing) o.features |= GRAF_FEATURE_STABLE_COMPOSITING;
    if (noise) o.features |= GRAF_FEATURE_DENSITY_NOISE;
    return o;
}

/* Rays of every image and the per-image latent biases. */
static graf_status prepare_batch(graf_generator *g, const graf_generator_batch *bt, size_t B)
{
    size_t rays = bt->K * bt->K, W = g->cfg.width, WV = g->cfg.width_views, zd = g->cfg.z_dim;
    CHECK_ST(ensure_batch(g, B, rays));
    graf_tensor ro = gen_mat(g->rays_o, 0, B * rays, 3, 3), rd = gen_mat(g->rays_d, 0, B * rays, 3, 3);
    ro.ndim = rd.ndim = 3;
    ro.shape[0] = rd.shape[0] = B;
    ro.shape[1] = rd.shape[1] = rays;
    ro.shape[2] = rd.shape[2] = 3;
    if (bt->patch)
        CHECK_ST(graf_rays_patch(g->ctx, bt->c2w, bt->patch, bt->image_size, bt->image_size, bt->focal, bt->K, &ro, &rd,
                                 NULL));
    else
        CHECK_ST(graf_rays_full(g->ctx, bt->c2w, bt->image_size, bt->image_size, bt->focal, &ro, &rd, NULL));

    graf_tensor z_s = gen_mat(bt->z->buffer, bt->z->offset / sizeof(float), B, g->z_shape, zd);
    graf_tensor z_a = gen_mat(bt->z->buffer, bt->z->offset / sizeof(float) + g->z_shape, B, g->z_app, zd);
    graf_tensor lat0 = gen_mat(g->lat0, 0, B, W, W), lat_view = gen_mat(g->lat_view, 0, B, WV, WV);
    if (g->z_shape) {
        graf_tensor wt = gen_wt_block(g->trunk[0].w, g->pe_x, g->z_shape);
        CHECK_ST(graf_linear_forward(g->ctx, &z_s, &wt, NULL, NULL, 0, 0, &lat0, NULL, NULL));
        if (g->cfg.skip >= 0) {
            graf_tensor lat_skip = gen_mat(g->lat_skip, 0, B, W, W);
            graf_tensor wts = gen_wt_block(g->trunk[g->cfg.skip + 1].w, g->pe_x, g->z_shape);
            CHECK_ST(graf_linear_forward(g->ctx, &z_s, &wts, NULL, NULL, 0, 0, &lat_skip, NULL, NULL));
        }
    } else {
        CHECK_ST(gen_zero(g, g->lat0, B * W));
        CHECK_ST(gen_zero(g, g->lat_skip, B * W));
    }
    if (g->z_app) {
        graf_tensor wt = gen_wt_block(g->views.w, W + g->pe_d, g->z_app);
        CHECK_ST(graf_linear_forward(g->ctx, &z_a, &wt, NULL, NULL, 0, 0, &lat_view, NULL, NULL));
    } else {
        CHECK_ST(gen_zero(g, g->lat_view, B * WV));
    }
    return GRAF_SUCCESS;
}

typedef gen_chunk chunk; /* image b, rays [r0, r0 + R) of that image */

static graf_tensor rays_by_samples(cl_mem buf, size_t R, size_t Ns, size_t width)
{
    graf_tensor t = gen_mat(buf, 0, R * Ns, width, width);
    t.ndim = 3;
    t.shape[0] = R;
    t.shape[1] = Ns;
    t.shape[2] = width;
    return t;
}

/* The chunk's MLP on pts [R·Ns, 3] and viewdirs [R, 3], up to raw [R·Ns, 4].
 * keep: write each trunk layer to its own buffer (for the backward) instead
 * of ping-ponging two. */
static graf_status chunk_mlp(graf_generator *g, const graf_generator_batch *bt, const chunk *c, size_t Ns, int keep);

/* Stratified samples of the chunk's rays: z_vals, pts and viewdirs. */
static graf_status chunk_sample(graf_generator *g, const graf_generator_batch *bt, const chunk *c)
{
    const graf_generator_config *cfg = &g->cfg;
    size_t N = cfg->n_samples, R = c->R;
    size_t ray0 = c->b * c->rays + c->r0; /* global ray index: the RNG position */
    graf_tensor ro = gen_mat(g->rays_o, ray0 * 3, R, 3, 3), rd = gen_mat(g->rays_d, ray0 * 3, R, 3, 3);
    graf_tensor zv = gen_mat(g->z_vals, 0, R, N, N), pts = rays_by_samples(g->pts, R, N, 3);
    graf_tensor dirs = gen_mat(g->viewdirs, 0, R, 3, 3), u = gen_mat(g->u, 0, R, N, N);
    if (bt->perturb) CHECK_ST(graf_rng_uniform(g->ctx, bt->seed, GEN_STREAM_JITTER, bt->counter + ray0 * N, &u, NULL));
    CHECK_ST(graf_sample_stratified(g->ctx, NULL, cfg->near, cfg->far, cfg->lindisp, cfg->radius_max, &ro, &rd,
                                    bt->perturb ? &u : NULL, &zv, &pts, &dirs, NULL));
    return GRAF_SUCCESS;
}

/* Stratified samples of the chunk's rays, then the MLP on them. */
static graf_status chunk_forward(graf_generator *g, const graf_generator_batch *bt, const chunk *c, int keep)
{
    CHECK_ST(chunk_sample(g, bt, c));
    return chunk_mlp(g, bt, c, g->cfg.n_samples, keep);
}

static graf_status chunk_mlp(graf_generator *g, const graf_generator_batch *bt, const chunk *c, size_t Ns, int keep)
{
    const graf_generator_config *cfg = &g->cfg;
    size_t N = Ns, R = c->R, M = R * N, W = cfg->width, WV = cfg->width_views;
    size_t ray0 = c->b * c->rays + c->r0;
    graf_tensor dirs = gen_mat(g->viewdirs, 0, R, 3, 3);
    graf_tensor pts2 = gen_mat(g->pts, 0, M, 3, 3), ex = gen_mat(g->enc_x, 0, M, g->pe_x, g->pe_x);
    CHECK_ST(graf_posenc_forward(g->ctx, NULL, cfg->multires, &pts2, &ex, NULL));

    /* Trunk. */
    for (unsigned i = 0; i < cfg->depth; ++i) {
        cl_mem out = keep ? g->h[i] : g->h[i % 2];
        graf_tensor y = gen_mat(out, 0, M, W, W);
        const gen_layer *l = &g->trunk[i];
        graf_tensor b = gen_vec(l->b->value, 0, W);
        if (i == 0) {
            graf_tensor wt = gen_wt_block(l->w, 0, g->pe_x), lat = gen_mat(g->lat0, c->b * W, 1, W, W);
            CHECK_ST(graf_linear_forward(g->ctx, &ex, &wt, &b, &lat, M, GRAF_LINEAR_RELU, &y, NULL, NULL));
            continue;
        }
        graf_tensor x = gen_mat(keep ? g->h[i - 1] : g->h[(i - 1) % 2], 0, M, W, W);
        if ((int)i - 1 == cfg->skip) {
            /* input [PE_x, z_s, h]: PE_x block, then h block + bias + latent + ReLU */
            graf_tensor wtx = gen_wt_block(l->w, 0, g->pe_x), wth = gen_wt_block(l->w, g->in_pts, W);
            graf_tensor lat = gen_mat(g->lat_skip, c->b * W, 1, W, W);
            CHECK_ST(graf_linear_forward(g->ctx, &ex, &wtx, NULL, NULL, 0, 0, &y, NULL, NULL));
            CHECK_ST(graf_linear_forward(g->ctx, &x, &wth, &b, &lat, M, GRAF_LINEAR_ACCUMULATE | GRAF_LINEAR_RELU, &y,
                                         NULL, NULL));
        } else {
            graf_tensor wt = gen_wt_block(l->w, 0, W);
            CHECK_ST(graf_linear_forward(g->ctx, &x, &wt, &b, NULL, 0, GRAF_LINEAR_RELU, &y, NULL, NULL));
        }
    }
    graf_tensor h = gen_mat(keep ? g->h[cfg->depth - 1] : g->h[(cfg->depth - 1) % 2], 0, M, W, W);

    /* Heads: σ into column 3 of raw, the feature layer. */
    graf_tensor sigma = gen_mat(g->raw, 3, M, 1, 4), wa = gen_wt_block(g->alpha.w, 0, W), ba = gen_vec(g->alpha.b->value, 0, 1);
    CHECK_ST(graf_linear_forward(g->ctx, &h, &wa, &ba, NULL, 0, 0, &sigma, NULL, NULL));
    graf_tensor f = gen_mat(g->feat, 0, M, W, W), wf = gen_wt_block(g->feature.w, 0, W), bf = gen_vec(g->feature.b->value, 0, W);
    CHECK_ST(graf_linear_forward(g->ctx, &h, &wf, &bf, NULL, 0, 0, &f, NULL, NULL));

    /* Colour branch: the view encoding and z_a enter once per ray. */
    graf_tensor lat_v = gen_mat(g->lat_view, c->b * WV, 1, WV, WV);
    graf_tensor rb = gen_mat(g->ray_bias, 0, R, WV, WV);
    const graf_tensor *bias_rows = &lat_v;
    size_t rows_per_bias = M;
    if (g->pe_d) {
        graf_tensor ed = gen_mat(g->enc_d, 0, R, g->pe_d, g->pe_d), wtd = gen_wt_block(g->views.w, W, g->pe_d);
        CHECK_ST(graf_posenc_forward(g->ctx, NULL, cfg->multires_views, &dirs, &ed, NULL));
        CHECK_ST(graf_linear_forward(g->ctx, &ed, &wtd, NULL, &lat_v, R, 0, &rb, NULL, NULL));
        bias_rows = &rb;
        rows_per_bias = N;
    }
    graf_tensor v = gen_mat(g->vh, 0, M, WV, WV), wvf = gen_wt_block(g->views.w, 0, W), bv = gen_vec(g->views.b->value, 0, WV);
    CHECK_ST(graf_linear_forward(g->ctx, &f, &wvf, &bv, bias_rows, rows_per_bias, GRAF_LINEAR_RELU, &v, NULL, NULL));
    graf_tensor logits = gen_mat(g->raw, 0, M, 3, 4), wr = gen_wt_block(g->rgb.w, 0, WV), br = gen_vec(g->rgb.b->value, 0, 3);
    CHECK_ST(graf_linear_forward(g->ctx, &v, &wr, &br, NULL, 0, 0, &logits, NULL, NULL));

    if (bt->noise_std > 0) {
        graf_tensor nz = gen_vec(g->noise, 0, M);
        CHECK_ST(graf_rng_normal(g->ctx, bt->seed, GEN_STREAM_NOISE, bt->counter + ray0 * N, &nz, NULL));
        CHECK_ST(graf_affine_forward(g->ctx, bt->noise_std, 0.0, &nz, &nz, NULL));
    }
    return GRAF_SUCCESS;
}

static graf_tensor raw_tensor(graf_generator *g, cl_mem buf, size_t R)
{
    return rays_by_samples(buf, R, g->cfg.n_samples, 4);
}

/* Composites raw [R, Ns, 4] at depths zbuf [R, Ns] into the chunk's rows of
 * rgb_all (and of the depth/acc maps); weights [R, Ns] too when asked. */
static graf_status chunk_composite(graf_generator *g, const graf_generator_batch *bt, const chunk *c,
                                   const graf_tensor *rgb_all, int with_maps, size_t Ns, cl_mem zbuf, int with_weights,
                                   cl_mem raw_buf)
{
    size_t R = c->R, N = Ns, ray0 = c->b * c->rays + c->r0;
    graf_build_options o = compositing_options(g, bt->noise_std > 0);
    graf_tensor raw = rays_by_samples(raw_buf, R, N, 4), zv = gen_mat(zbuf, 0, R, N, N);
    graf_tensor rd = gen_mat(g->rays_d, ray0 * 3, R, 3, 3), nz = gen_mat(g->noise, 0, R, N, N);
    graf_tensor rgb = gen_mat(rgb_all->buffer, rgb_all->offset / sizeof(float) + ray0 * 3, R, 3, 3);
    graf_tensor depth = gen_vec(g->out_depth, ray0, R), acc = gen_vec(g->out_acc, ray0, R);
    graf_tensor w = gen_mat(g->weights, 0, R, N, N);
    return graf_composite_forward(g->ctx, &o, &raw, &zv, &rd, bt->noise_std > 0 ? &nz : NULL, &rgb,
                                  with_maps ? &depth : NULL, with_maps ? &acc : NULL, NULL, with_weights ? &w : NULL, NULL);
}

/* NeRF's hierarchical pass (graf.md §3): n_importance depths from the coarse
 * weights (det: evenly spaced u), merged with the coarse ones, and the fine
 * network (g->fine_net, or g itself) on all of them, its raw in net->raw. */
static graf_status chunk_importance(graf_generator *g, const graf_generator_batch *bt, const chunk *c,
                                    graf_generator *net)
{
    size_t R = c->R, N = g->cfg.n_samples, Ni = g->cfg.n_importance, Nt = N + Ni, ray0 = c->b * c->rays + c->r0;
    graf_tensor zv = gen_mat(g->z_vals, 0, R, N, N), mids = gen_mat(g->mids, 0, R, N - 1, N - 1);
    graf_tensor inner = gen_mat(g->weights, 1, R, N - 2, N); /* weights[:, 1:-1], a strided view */
    graf_tensor fine = gen_mat(g->fine, 0, R, Ni, Ni), all = gen_mat(g->z_all, 0, R, Nt, Nt);
    graf_tensor ro = gen_mat(g->rays_o, ray0 * 3, R, 3, 3), rd = gen_mat(g->rays_d, ray0 * 3, R, 3, 3);
    graf_tensor pts = rays_by_samples(net->pts, R, Nt, 3);
    CHECK_ST(graf_sample_midpoints(g->ctx, NULL, &zv, &mids, NULL));
    CHECK_ST(graf_sample_pdf(g->ctx, NULL, &mids, &inner, NULL, &fine, NULL));
    CHECK_ST(graf_sample_merge(g->ctx, NULL, &zv, &fine, &all, NULL));
    CHECK_ST(graf_sample_points(g->ctx, NULL, &ro, &rd, &all, &pts, NULL));
    if (net != g) { /* the fine network reads the chunk's view directions from its own buffer */
        cl_int err = clEnqueueCopyBuffer(graf_context_queue(g->ctx), g->viewdirs, net->viewdirs, 0, 0,
                                         R * 3 * sizeof(float), 0, NULL, NULL);
        if (err != CL_SUCCESS) return graf_fail(g->ctx, (graf_status)err, "generator: copying view directions");
    }
    if (g->cfg.early_stop_transmittance > 0) return GRAF_SUCCESS; /* the MLP runs in blocks: gen_early_stop_chunk */
    return chunk_mlp(net, bt, c, Nt, 0);
}

static graf_status check_rgb(graf_generator *g, const graf_generator_batch *bt, const graf_tensor *t,
                             const char *name, size_t B, size_t rays)
{
    if (!t) return graf_fail(g->ctx, GRAF_ERROR_NULL_HANDLE, "generator: '%s' is NULL", name);
    CHECK_ST(graf_tensor_validate(g->ctx, t, name));
    if (t->dtype != GRAF_DTYPE_FLOAT32)
        return graf_fail(g->ctx, GRAF_ERROR_DTYPE_MISMATCH, "generator: '%s' must be float32", name);
    if (!graf_tensor_is_contiguous(t) || graf_tensor_numel(t) != B * rays * 3)
        return graf_fail(g->ctx, GRAF_ERROR_SHAPE_MISMATCH, "generator: '%s' must be dense float32 [%zu, %zu, 3]", name, B,
                         rays);
    if (graf_tensors_overlap(t, bt->z) || graf_tensors_overlap(t, bt->c2w) || graf_tensors_overlap(t, bt->patch))
        return graf_fail(g->ctx, GRAF_ERROR_INVALID_ARGUMENT, "generator: '%s' overlaps z, c2w or patch", name);
    return GRAF_SUCCESS;
}

static graf_status forward_all(graf_generator *g, const graf_generator_batch *bt, const graf_tensor *rgb, int with_maps)
{
    size_t B;
    CHECK_ST(check_batch(g, bt, &B));
    if (g->cfg.n_importance && (bt->perturb || bt->noise_std > 0))
        return graf_fail(g->ctx, GRAF_ERROR_UNSUPPORTED,
                         "generator: hierarchical sampling (n_importance %u) is implemented for deterministic rendering "
                         "only (no jitter, no noise); GRAF trains with n_importance 0",
                         g->cfg.n_importance);
    int early_stop = g->cfg.early_stop_transmittance > 0;
    if (early_stop && (bt->perturb || bt->noise_std > 0))
        return graf_fail(g->ctx, GRAF_ERROR_UNSUPPORTED,
                         "generator: early_stop_transmittance %g is for deterministic rendering only (no jitter, no "
                         "noise); set it to 0 for training",
                         g->cfg.early_stop_transmittance);
    size_t rays = bt->K * bt->K;
    CHECK_ST(check_rgb(g, bt, rgb, "rgb", B, rays));
    CHECK_ST(prepare_batch(g, bt, B));
    graf_generator *net = g->cfg.n_importance && g->fine_net ? g->fine_net : g; /* the fine pass's network */
    if (net != g) CHECK_ST(prepare_batch(net, bt, B));                  /* its own latent biases */
    size_t N = g->cfg.n_samples, Nt = N + g->cfg.n_importance;
    g->points_evaluated = 0;
    g->points_total = B * rays * (g->cfg.n_importance ? N + Nt : N);
    for (size_t b = 0; b < B; ++b)
        for (size_t r0 = 0; r0 < rays; r0 += g->cfg.chunk_rays) {
            chunk c = {b, r0, rays - r0 < g->cfg.chunk_rays ? rays - r0 : g->cfg.chunk_rays, rays};
            if (early_stop && !g->cfg.n_importance) { /* gen_early_stop_chunk counts what it evaluates */
                CHECK_ST(chunk_sample(g, bt, &c));
                CHECK_ST(gen_early_stop_chunk(g, g, bt, &c, rgb, with_maps, N, g->z_vals));
                continue;
            }
            CHECK_ST(chunk_forward(g, bt, &c, 0));
            g->points_evaluated += c.R * N;
            if (g->cfg.n_importance) {
                CHECK_ST(chunk_composite(g, bt, &c, rgb, 0, N, g->z_vals, 1, g->raw));
                CHECK_ST(chunk_importance(g, bt, &c, net));
                if (early_stop) {
                    CHECK_ST(gen_early_stop_chunk(g, net, bt, &c, rgb, with_maps, Nt, g->z_all));
                    continue;
                }
                g->points_evaluated += c.R * Nt;
                CHECK_ST(chunk_composite(g, bt, &c, rgb, with_maps, Nt, g->z_all, 0, net->raw));
            } else {
                CHECK_ST(chunk_composite(g, bt, &c, rgb, with_maps, N, g->z_vals, 0, g->raw));
            }
        }
    return GRAF_SUCCESS;
}

graf_status graf_generator_forward(graf_generator *g, const graf_generator_batch *bt, const graf_tensor *rgb)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_forward: generator is NULL");
    return forward_all(g, bt, rgb, 0);
}

/* Accumulates a layer's weight gradient for the column block [col0, col0 +
 * cols) (and its bias gradient, and a latent-bias gradient d_img): the op's
 * ACCUMULATE flag covers all three, so d_img buffers are zeroed per batch. */
static graf_status grad_block_acc(graf_generator *g, const graf_tensor *x, const graf_tensor *G, const gen_layer *l,
                                  size_t col0, size_t cols, int with_bias, const graf_tensor *d_img, size_t rows_per_image)
{
    graf_tensor dw = gen_w_block(l->w, l->w->grad, col0, cols), db = gen_vec(l->b->grad, 0, l->out);
    graf_tensor scratch = gen_vec(g->scratch, 0, g->scratch_elems);
    return graf_linear_backward_weight(g->ctx, x, G, NULL, GRAF_LINEAR_ACCUMULATE, &dw, with_bias ? &db : NULL, d_img,
                                       rows_per_image, &scratch, NULL, NULL);
}

static graf_status chunk_backward(graf_generator *g, const graf_generator_batch *bt, const chunk *c, const graf_tensor *d_rgb_all)
{
    const graf_generator_config *cfg = &g->cfg;
    size_t N = cfg->n_samples, R = c->R, M = R * N, W = cfg->width, WV = cfg->width_views;
    size_t ray0 = c->b * c->rays + c->r0;
    CHECK_ST(chunk_forward(g, bt, c, 1));

    graf_build_options o = compositing_options(g, bt->noise_std > 0);
    graf_tensor raw = raw_tensor(g, g->raw, R), d_raw = raw_tensor(g, g->d_raw, R), zv = gen_mat(g->z_vals, 0, R, N, N);
    graf_tensor rd = gen_mat(g->rays_d, ray0 * 3, R, 3, 3), nz = gen_mat(g->noise, 0, R, N, N);
    graf_tensor drgb = gen_mat(d_rgb_all->buffer, d_rgb_all->offset / sizeof(float) + ray0 * 3, R, 3, 3);
    CHECK_ST(graf_composite_backward(g->ctx, &o, &raw, &zv, &rd, bt->noise_std > 0 ? &nz : NULL, &drgb, NULL, NULL, NULL,
                                     &d_raw, NULL));

    /* rgb head: G = d logits. */
    graf_tensor G_rgb = gen_mat(g->d_raw, 0, M, 3, 4), v = gen_mat(g->vh, 0, M, WV, WV), dv = gen_mat(g->d_vh, 0, M, WV, WV);
    CHECK_ST(grad_block_acc(g, &v, &G_rgb, &g->rgb, 0, WV, 1, NULL, 0));
    graf_tensor w_rgb = gen_param_tensor(g->rgb.w, g->rgb.w->value);
    CHECK_ST(graf_linear_backward_input(g->ctx, &G_rgb, NULL, &w_rgb, &v, 0, &dv, NULL, NULL));

    /* colour layer: G = dv (already masked by v > 0). Its ray-bias gradient feeds PE_d and z_a. */
    graf_tensor f = gen_mat(g->feat, 0, M, W, W), df = gen_mat(g->d_feat, 0, M, W, W);
    graf_tensor lat_v = gen_mat(g->d_lat_view, c->b * WV, 1, WV, WV);
    if (g->pe_d) {
        graf_tensor drb = gen_mat(g->d_ray_bias, 0, R, WV, WV);
        graf_tensor dw = gen_w_block(g->views.w, g->views.w->grad, 0, W), db = gen_vec(g->views.b->grad, 0, WV);
        graf_tensor scratch = gen_vec(g->scratch, 0, g->scratch_elems);
        /* d_ray_bias is per chunk: written (not accumulated), so a separate call from dw/db. */
        CHECK_ST(graf_linear_backward_weight(g->ctx, NULL, &dv, NULL, 0, NULL, NULL, &drb, N, &scratch, NULL, NULL));
        CHECK_ST(graf_linear_backward_weight(g->ctx, &f, &dv, NULL, GRAF_LINEAR_ACCUMULATE, &dw, &db, NULL, 0, &scratch, NULL,
                                             NULL));
        graf_tensor ed = gen_mat(g->enc_d, 0, R, g->pe_d, g->pe_d);
        CHECK_ST(grad_block_acc(g, &ed, &drb, &g->views, W, g->pe_d, 0, &lat_v, R));
    } else {
        CHECK_ST(grad_block_acc(g, &f, &dv, &g->views, 0, W, 1, &lat_v, M));
    }
    graf_tensor w_vf = gen_w_block(g->views.w, g->views.w->value, 0, W);
    CHECK_ST(graf_linear_backward_input(g->ctx, &dv, NULL, &w_vf, NULL, 0, &df, NULL, NULL));

    /* feature and density heads into d_h (masked by the last trunk output). */
    unsigned last = cfg->depth - 1;
    graf_tensor h = gen_mat(g->h[last], 0, M, W, W), dh = gen_mat(g->d_h[last % 2], 0, M, W, W);
    CHECK_ST(grad_block_acc(g, &h, &df, &g->feature, 0, W, 1, NULL, 0));
    graf_tensor w_f = gen_param_tensor(g->feature.w, g->feature.w->value);
    CHECK_ST(graf_linear_backward_input(g->ctx, &df, NULL, &w_f, &h, 0, &dh, NULL, NULL));
    graf_tensor G_sigma = gen_mat(g->d_raw, 3, M, 1, 4), w_a = gen_param_tensor(g->alpha.w, g->alpha.w->value);
    CHECK_ST(grad_block_acc(g, &h, &G_sigma, &g->alpha, 0, W, 1, NULL, 0));
    CHECK_ST(graf_linear_backward_input(g->ctx, &G_sigma, NULL, &w_a, &h, GRAF_LINEAR_ACCUMULATE, &dh, NULL, NULL));

    /* trunk, last to first: d_h[i % 2] holds layer i's G. */
    graf_tensor ex = gen_mat(g->enc_x, 0, M, g->pe_x, g->pe_x);
    for (int i = (int)last; i >= 0; --i) {
        const gen_layer *l = &g->trunk[i];
        graf_tensor G = gen_mat(g->d_h[i % 2], 0, M, W, W);
        if (i == 0) {
            graf_tensor lat = gen_mat(g->d_lat0, c->b * W, 1, W, W);
            CHECK_ST(grad_block_acc(g, &ex, &G, l, 0, g->pe_x, 1, &lat, M));
            break;
        }
        graf_tensor x = gen_mat(g->h[i - 1], 0, M, W, W), dx = gen_mat(g->d_h[(i - 1) % 2], 0, M, W, W);
        size_t h_col = 0;
        if (i - 1 == cfg->skip) {
            graf_tensor lat = gen_mat(g->d_lat_skip, c->b * W, 1, W, W);
            CHECK_ST(grad_block_acc(g, &ex, &G, l, 0, g->pe_x, 0, &lat, M));
            h_col = g->in_pts;
        }
        CHECK_ST(grad_block_acc(g, &x, &G, l, h_col, W, 1, NULL, 0));
        graf_tensor w = gen_w_block(l->w, l->w->value, h_col, W);
        CHECK_ST(graf_linear_backward_input(g->ctx, &G, NULL, &w, &x, 0, &dx, NULL, NULL));
    }
    return GRAF_SUCCESS;
}

graf_status graf_generator_backward(graf_generator *g, const graf_generator_batch *bt, const graf_tensor *d_rgb)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_backward: generator is NULL");
    size_t B;
    CHECK_ST(check_batch(g, bt, &B));
    if (g->cfg.n_importance)
        return graf_fail(g->ctx, GRAF_ERROR_UNSUPPORTED,
                         "generator_backward: hierarchical sampling (n_importance %u) has no backward; GRAF trains with 0",
                         g->cfg.n_importance);
    if (g->cfg.early_stop_transmittance > 0)
        return graf_fail(g->ctx, GRAF_ERROR_UNSUPPORTED,
                         "generator_backward: early_stop_transmittance %g has no backward; set it to 0 for training",
                         g->cfg.early_stop_transmittance);
    size_t rays = bt->K * bt->K, W = g->cfg.width, WV = g->cfg.width_views;
    CHECK_ST(check_rgb(g, bt, d_rgb, "d_rgb", B, rays));
    CHECK_ST(prepare_batch(g, bt, B));
    CHECK_ST(gen_zero(g, g->d_lat0, B * W));
    CHECK_ST(gen_zero(g, g->d_lat_skip, B * W));
    CHECK_ST(gen_zero(g, g->d_lat_view, B * WV));
    for (size_t b = 0; b < B; ++b)
        for (size_t r0 = 0; r0 < rays; r0 += g->cfg.chunk_rays) {
            chunk c = {b, r0, rays - r0 < g->cfg.chunk_rays ? rays - r0 : g->cfg.chunk_rays, rays};
            CHECK_ST(chunk_backward(g, bt, &c, d_rgb));
        }
    /* The z columns: dW_z += d_latᵀ·Z. */
    size_t zd = g->cfg.z_dim, zoff = bt->z->offset / sizeof(float);
    graf_tensor z_s = gen_mat(bt->z->buffer, zoff, B, g->z_shape, zd), z_a = gen_mat(bt->z->buffer, zoff + g->z_shape, B, g->z_app, zd);
    if (g->z_shape) {
        graf_tensor d0 = gen_mat(g->d_lat0, 0, B, W, W);
        CHECK_ST(grad_block_acc(g, &z_s, &d0, &g->trunk[0], g->pe_x, g->z_shape, 0, NULL, 0));
        if (g->cfg.skip >= 0) {
            graf_tensor ds = gen_mat(g->d_lat_skip, 0, B, W, W);
            CHECK_ST(grad_block_acc(g, &z_s, &ds, &g->trunk[g->cfg.skip + 1], g->pe_x, g->z_shape, 0, NULL, 0));
        }
    }
    if (g->z_app) {
        graf_tensor dv = gen_mat(g->d_lat_view, 0, B, WV, WV);
        CHECK_ST(grad_block_acc(g, &z_a, &dv, &g->views, W + g->pe_d, g->z_app, 0, NULL, 0));
    }
    return GRAF_SUCCESS;
}

graf_status graf_generator_render(graf_generator *g, const float *z, const float *c2w, size_t batch, size_t size,
                                  double focal, float *rgb, float *depth, float *acc)
{
    if (!g || !z || !c2w || !rgb) return graf_fail(g ? g->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "generator_render: NULL argument");
    if (!batch || !size) return graf_fail(g->ctx, GRAF_ERROR_INVALID_ARGUMENT, "generator_render: empty batch or size 0");
    cl_context cl = graf_context_cl_context(g->ctx);
    cl_command_queue q = graf_context_queue(g->ctx);
    cl_int err;
    cl_mem bz = clCreateBuffer(cl, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, batch * g->cfg.z_dim * sizeof(float), (void *)z, &err);
    if (err != CL_SUCCESS) return graf_fail(g->ctx, (graf_status)err, "generator_render: z buffer");
    cl_mem bc = clCreateBuffer(cl, CL_MEM_READ_ONLY | CL_MEM_COPY_HOST_PTR, batch * 12 * sizeof(float), (void *)c2w, &err);
    if (err != CL_SUCCESS) {
        clReleaseMemObject(bz);
        return graf_fail(g->ctx, (graf_status)err, "generator_render: c2w buffer");
    }
    graf_tensor tz = gen_mat(bz, 0, batch, g->cfg.z_dim, g->cfg.z_dim);
    graf_tensor tc = gen_mat(bc, 0, batch * 3, 4, 4);
    tc.ndim = 3;
    tc.shape[0] = batch;
    tc.shape[1] = 3;
    tc.shape[2] = 4;
    graf_generator_batch bt = {&tz, &tc, NULL, size, size, focal, 0, 0.0, 0, 0};
    size_t rays = size * size;
    graf_status st = ensure_batch(g, batch, rays);
    graf_tensor out = gen_mat(g->out_rgb, 0, batch * rays, 3, 3);
    if (!st) st = forward_all(g, &bt, &out, depth || acc);
    if (!st) {
        err = clEnqueueReadBuffer(q, g->out_rgb, CL_TRUE, 0, batch * rays * 3 * sizeof(float), rgb, 0, NULL, NULL);
        if (err == CL_SUCCESS && depth)
            err = clEnqueueReadBuffer(q, g->out_depth, CL_TRUE, 0, batch * rays * sizeof(float), depth, 0, NULL, NULL);
        if (err == CL_SUCCESS && acc)
            err = clEnqueueReadBuffer(q, g->out_acc, CL_TRUE, 0, batch * rays * sizeof(float), acc, 0, NULL, NULL);
        if (err != CL_SUCCESS) st = graf_fail(g->ctx, (graf_status)err, "generator_render: reading results");
    }
    clFinish(q);
    clReleaseMemObject(bz);
    clReleaseMemObject(bc);
    return st;
}

graf_status graf_generator_set_fine(graf_generator *g, graf_generator *fine)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_set_fine: generator is NULL");
    if (fine == g) fine = NULL;
    if (fine) {
        const graf_generator_config *a = &g->cfg, *b = &fine->cfg;
        if (fine->ctx != g->ctx)
            return graf_fail(g->ctx, GRAF_ERROR_INVALID_ARGUMENT, "generator_set_fine: the networks have different contexts");
        if (a->z_dim != b->z_dim || a->dim_appearance != b->dim_appearance || a->multires != b->multires ||
            a->multires_views != b->multires_views || a->use_viewdirs != b->use_viewdirs)
            return graf_fail(g->ctx, GRAF_ERROR_CONFIG,
                             "generator_set_fine: the fine network's inputs (z_dim %u, dim_appearance %u, multires %u/%u, "
                             "use_viewdirs %d) differ from the coarse one's (%u, %u, %u/%u, %d)",
                             b->z_dim, b->dim_appearance, b->multires, b->multires_views, b->use_viewdirs, a->z_dim,
                             a->dim_appearance, a->multires, a->multires_views, a->use_viewdirs);
        if (a->n_samples != b->n_samples || a->n_importance != b->n_importance || a->chunk_rays != b->chunk_rays)
            return graf_fail(g->ctx, GRAF_ERROR_CONFIG,
                             "generator_set_fine: the fine network must be created with the same n_samples, n_importance "
                             "and chunk_rays (%u, %u, %zu; it has %u, %u, %zu)",
                             a->n_samples, a->n_importance, a->chunk_rays, b->n_samples, b->n_importance, b->chunk_rays);
    }
    g->fine_net = fine;
    return GRAF_SUCCESS;
}

graf_status gen_chunk_mlp(graf_generator *net, const graf_generator_batch *bt, const gen_chunk *c, size_t Ns)
{
    return chunk_mlp(net, bt, c, Ns, 0);
}

graf_status gen_chunk_composite(graf_generator *g, const graf_generator_batch *bt, const gen_chunk *c,
                                const graf_tensor *rgb_all, int with_maps, size_t Ns, cl_mem zbuf, cl_mem raw_buf)
{
    return chunk_composite(g, bt, c, rgb_all, with_maps, Ns, zbuf, 0, raw_buf);
}

graf_status graf_generator_points_evaluated(const graf_generator *g, size_t *evaluated, size_t *total)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_points_evaluated: generator is NULL");
    if (evaluated) *evaluated = g->points_evaluated;
    if (total) *total = g->points_total;
    return GRAF_SUCCESS;
}
