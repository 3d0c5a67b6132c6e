/* generator.c — GRAF's generator as a sequence of ops: rays → stratified
 * points → encodings → MLP (latents and view encoding as biases) →
 * compositing, forward and backward, chunk by chunk. */
#include "generator_internal.h"
#include "../io/files.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

graf_generator_config graf_generator_config_default(void)
{
    graf_generator_config c;
    memset(&c, 0, sizeof c);
    c.depth = 8;
    c.width = 256;
    c.width_views = 128;
    c.skip = 4;
    c.multires = 10;
    c.multires_views = 4;
    c.use_viewdirs = 1;
    c.z_dim = 256;
    c.dim_appearance = 128;
    c.n_samples = 64;
    c.near = 7.5;
    c.far = 12.5;
    c.white_background = 1;
    c.chunk_rays = 1024;
    return c;
}

graf_status graf_generator_config_validate(const graf_generator_config *c, char *err, size_t err_len)
{
#define BAD(...) return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, __VA_ARGS__)
    if (!c) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "generator config is NULL");
    if (c->depth < 1 || c->depth > GEN_MAX_DEPTH) BAD("generator: depth %u not in 1..%d", c->depth, GEN_MAX_DEPTH);
    if (c->width < 1 || c->width > 4096) BAD("generator: width %u not in 1..4096", c->width);
    if (c->width_views < 1 || c->width_views > 4096) BAD("generator: width_views %u not in 1..4096", c->width_views);
    if (c->skip < -1 || c->skip >= (int)c->depth - 1)
        BAD("generator: skip %d must be -1 or a trunk layer before the last (0..%u)", c->skip, c->depth - 2);
    if (c->multires > 32 || c->multires_views > 32) BAD("generator: encodings use at most 32 frequencies");
    if (c->dim_appearance > c->z_dim) BAD("generator: dim_appearance %u exceeds z_dim %u", c->dim_appearance, c->z_dim);
    if (c->n_samples < 1 || c->n_samples > 4096) BAD("generator: n_samples %u not in 1..4096", c->n_samples);
    if (c->n_importance > 4096) BAD("generator: n_importance %u exceeds 4096", c->n_importance);
    if (c->n_importance && c->n_samples < 3)
        BAD("generator: hierarchical sampling needs n_samples ≥ 3 (NeRF's pdf uses the inner weights), got %u", c->n_samples);
    if (!(c->near > 0) || !(c->far > c->near) || !isfinite(c->far))
        BAD("generator: need 0 < near < far, got near %g, far %g", c->near, c->far);
    if (!(c->radius_max >= 0) || !isfinite(c->radius_max)) BAD("generator: radius_max must be ≥ 0");
    if (c->chunk_rays < 1) BAD("generator: chunk_rays must be ≥ 1");
    if (!(c->early_stop_transmittance >= 0 && c->early_stop_transmittance < 1))
        BAD("generator: early_stop_transmittance %g not in [0, 1) (0: off)", c->early_stop_transmittance);
#undef BAD
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------------ tensors */

graf_tensor gen_mat(cl_mem buf, size_t off_elems, size_t rows, size_t cols, size_t ld)
{
    graf_tensor t = graf_tensor_2d(buf, off_elems * sizeof(float), GRAF_DTYPE_FLOAT32, rows, cols);
    if (ld != cols) {
        t.strides[0] = (ptrdiff_t)ld;
        t.strides[1] = 1;
    }
    return t;
}

graf_tensor gen_vec(cl_mem buf, size_t off_elems, size_t n)
{
    return graf_tensor_1d(buf, off_elems * sizeof(float), GRAF_DTYPE_FLOAT32, n);
}

static graf_status alloc(graf_generator *g, cl_mem *out, size_t elems)
{
    cl_int err;
    *out = clCreateBuffer(graf_context_cl_context(g->ctx), CL_MEM_READ_WRITE, (elems ? elems : 1) * sizeof(float),
                          NULL, &err);
    if (err != CL_SUCCESS)
        return graf_fail(g->ctx, (graf_status)err, "generator: allocating %zu floats", elems);
    return GRAF_SUCCESS;
}

graf_status gen_zero(graf_generator *g, cl_mem buf, size_t elems)
{
    float zero = 0.0f;
    cl_int err = clEnqueueFillBuffer(graf_context_queue(g->ctx), buf, &zero, sizeof zero, 0, elems * sizeof zero,
                                     0, NULL, NULL);
    return err == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(g->ctx, (graf_status)err, "generator: zero fill");
}

static void release_mem(cl_mem *m)
{
    if (*m) clReleaseMemObject(*m);
    *m = NULL;
}

/* --------------------------------------------------------- parameters */

static gen_param *add_param(graf_generator *g, const char *name, size_t rows, size_t cols)
{
    gen_param *p = &g->params[g->n_params++];
    snprintf(p->name, sizeof p->name, "%s", name);
    p->rows = rows;
    p->cols = cols;
    return p;
}

static void define_layer(graf_generator *g, gen_layer *l, const char *base, size_t in, size_t out)
{
    char name[64];
    snprintf(name, sizeof name, "%s.weight", base);
    l->w = add_param(g, name, out, in);
    snprintf(name, sizeof name, "%s.bias", base);
    l->b = add_param(g, name, out, 0);
    l->in = in;
    l->out = out;
}

/* Parameters in GRAF's state-dict order (nn.Module registration order). */
static void define_network(graf_generator *g)
{
    const graf_generator_config *c = &g->cfg;
    char base[32];
    for (unsigned i = 0; i < c->depth; ++i) {
        size_t in = i == 0 ? g->in_pts : c->width + ((int)i - 1 == c->skip ? g->in_pts : 0);
        snprintf(base, sizeof base, "pts_linears.%u", i);
        define_layer(g, &g->trunk[i], base, in, c->width);
    }
    define_layer(g, &g->views, "views_linears.0", c->width + g->in_views, c->width_views);
    define_layer(g, &g->feature, "feature_linear", c->width, c->width);
    define_layer(g, &g->alpha, "alpha_linear", c->width, 1);
    define_layer(g, &g->rgb, "rgb_linear", c->width_views, 3);
}

static size_t param_elems(const gen_param *p) { return p->cols ? p->rows * p->cols : p->rows; }

graf_tensor gen_param_tensor(const gen_param *p, cl_mem buf)
{
    return p->cols ? gen_mat(buf, 0, p->rows, p->cols, p->cols) : gen_vec(buf, 0, p->rows);
}

/* Column block [col0, col0+cols) of a weight W [out, in], as the forward's
 * transposed operand: rows col0.. of Wᵀ [in, out]. */
graf_tensor gen_wt_block(const gen_param *w, size_t col0, size_t cols)
{
    return gen_mat(w->value_t, col0 * w->rows, cols, w->rows, w->rows);
}

/* The same block of W (for backward_input) or of its gradient. */
graf_tensor gen_w_block(const gen_param *w, cl_mem buf, size_t col0, size_t cols)
{
    return gen_mat(buf, col0, w->rows, cols, w->cols);
}

graf_status graf_generator_create(graf_context *ctx, const graf_generator_config *cfg, graf_generator **out)
{
    if (out) *out = NULL;
    if (!ctx || !cfg || !out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "generator_create: NULL argument");
    char err[512];
    graf_status st = graf_generator_config_validate(cfg, err, sizeof err);
    if (st) return graf_fail(ctx, st, "%s", err);
    graf_generator *g = calloc(1, sizeof *g);
    if (!g) return graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "generator_create");
    g->ctx = ctx;
    g->cfg = *cfg;
    g->pe_x = 3 + 6 * (size_t)cfg->multires;
    g->pe_d = cfg->use_viewdirs ? 3 + 6 * (size_t)cfg->multires_views : 0;
    g->z_app = cfg->dim_appearance;
    g->z_shape = cfg->z_dim - cfg->dim_appearance;
    g->in_pts = g->pe_x + g->z_shape;
    g->in_views = g->pe_d + g->z_app;
    define_network(g);

    for (size_t i = 0; i < g->n_params && !st; ++i) {
        gen_param *p = &g->params[i];
        st = alloc(g, &p->value, param_elems(p));
        if (!st) st = alloc(g, &p->grad, param_elems(p));
        if (!st && p->cols) st = alloc(g, &p->value_t, param_elems(p));
        if (!st) st = gen_zero(g, p->value, param_elems(p));
        if (!st) st = gen_zero(g, p->grad, param_elems(p));
    }
    /* Chunk scratch: M points = chunk_rays × (n_samples + n_importance). */
    size_t R = cfg->chunk_rays, N = cfg->n_samples + cfg->n_importance, M = R * N, W = cfg->width, WV = cfg->width_views;
    g->chunk_points = M;
    if (!st) st = alloc(g, &g->u, M);
    if (!st) st = alloc(g, &g->noise, M);
    if (!st) st = alloc(g, &g->z_vals, M);
    if (!st) st = alloc(g, &g->pts, M * 3);
    if (!st) st = alloc(g, &g->viewdirs, R * 3);
    if (!st) st = alloc(g, &g->enc_x, M * g->pe_x);
    if (!st) st = alloc(g, &g->enc_d, R * (g->pe_d ? g->pe_d : 1));
    if (!st) st = alloc(g, &g->raw, M * 4);
    if (!st) st = alloc(g, &g->ray_bias, R * WV);
    if (!st) st = alloc(g, &g->feat, M * W);
    if (!st) st = alloc(g, &g->vh, M * WV);
    if (!st) st = alloc(g, &g->weights, R * N);
    if (!st) st = alloc(g, &g->mids, R * N);
    if (!st) st = alloc(g, &g->fine, R * (cfg->n_importance ? cfg->n_importance : 1));
    if (!st) st = alloc(g, &g->z_all, R * N);
    for (unsigned i = 0; i < cfg->depth && !st; ++i) st = alloc(g, &g->h[i], M * W);
    if (!st) st = alloc(g, &g->d_raw, M * 4);
    if (!st) st = alloc(g, &g->d_h[0], M * W);
    if (!st) st = alloc(g, &g->d_h[1], M * W);
    if (!st) st = alloc(g, &g->d_feat, M * W);
    if (!st) st = alloc(g, &g->d_vh, M * WV);
    if (!st) st = alloc(g, &g->d_ray_bias, R * WV);
    /* backward_weight's scratch: the most any per-chunk call of ours needs. */
    const size_t calls[][4] = {{M, W, g->pe_x, M}, {M, W, W, M}, {M, WV, W, N}, {M, 3, WV, M},
                               {M, 1, W, M},       {R, WV, g->pe_d ? g->pe_d : 1, R}};
    size_t scratch = 0;
    for (size_t i = 0; i < sizeof calls / sizeof *calls; ++i) {
        size_t s = graf_linear_backward_weight_scratch_elements(calls[i][0], calls[i][1], calls[i][2], calls[i][3]);
        if (s > scratch) scratch = s;
    }
    g->scratch_elems = scratch;
    if (!st) st = alloc(g, &g->scratch, scratch);
    if (st) {
        graf_generator_release(g);
        return st;
    }
    *out = g;
    return GRAF_SUCCESS;
}

static void release_batch_buffers(graf_generator *g)
{
    release_mem(&g->rays_o);
    release_mem(&g->rays_d);
    release_mem(&g->lat0);
    release_mem(&g->lat_skip);
    release_mem(&g->lat_view);
    release_mem(&g->d_lat0);
    release_mem(&g->d_lat_skip);
    release_mem(&g->d_lat_view);
    release_mem(&g->out_rgb);
    release_mem(&g->out_depth);
    release_mem(&g->out_acc);
    g->batch_cap = g->rays_cap = 0;
}

void graf_generator_release(graf_generator *g)
{
    if (!g) return;
    for (size_t i = 0; i < g->n_params; ++i) {
        release_mem(&g->params[i].value);
        release_mem(&g->params[i].grad);
        release_mem(&g->params[i].value_t);
    }
    cl_mem *scratch[] = {&g->weights, &g->mids, &g->fine, &g->z_all, &g->u, &g->noise, &g->z_vals, &g->pts, &g->viewdirs, &g->enc_x, &g->enc_d,
                         &g->raw, &g->ray_bias, &g->feat, &g->vh, &g->d_raw, &g->d_h[0], &g->d_h[1],
                         &g->d_feat, &g->d_vh, &g->d_ray_bias, &g->scratch};
    for (size_t i = 0; i < sizeof scratch / sizeof *scratch; ++i) release_mem(scratch[i]);
    for (unsigned i = 0; i < GEN_MAX_DEPTH; ++i) release_mem(&g->h[i]);
    release_batch_buffers(g);
    free(g);
}

const graf_generator_config *graf_generator_get_config(const graf_generator *g) { return g ? &g->cfg : NULL; }

size_t graf_generator_param_count(const graf_generator *g) { return g ? g->n_params : 0; }

graf_status graf_generator_param(graf_generator *g, size_t index, const char **name, graf_tensor *value,
                                 graf_tensor *grad)
{
    if (!g || index >= g->n_params)
        return graf_fail(g ? g->ctx : NULL, GRAF_ERROR_INVALID_ARGUMENT, "generator_param: index %zu out of range", index);
    const gen_param *p = &g->params[index];
    if (name) *name = p->name;
    if (value) *value = gen_param_tensor(p, p->value);
    if (grad) *grad = gen_param_tensor(p, p->grad);
    return GRAF_SUCCESS;
}

graf_status graf_generator_sync(graf_generator *g)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_sync: NULL");
    for (size_t i = 0; i < g->n_params; ++i) {
        const gen_param *p = &g->params[i];
        if (!p->cols) continue;
        graf_tensor w = gen_param_tensor(p, p->value), wt = gen_mat(p->value_t, 0, p->cols, p->rows, p->rows);
        graf_status st = graf_linear_transpose(g->ctx, &w, &wt, NULL);
        if (st) return st;
    }
    return GRAF_SUCCESS;
}

graf_status graf_generator_zero_grad(graf_generator *g)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_zero_grad: NULL");
    for (size_t i = 0; i < g->n_params; ++i) {
        graf_status st = gen_zero(g, g->params[i].grad, param_elems(&g->params[i]));
        if (st) return st;
    }
    return GRAF_SUCCESS;
}

graf_status graf_generator_init(graf_generator *g, uint64_t seed, uint32_t stream)
{
    if (!g) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "generator_init: NULL");
    uint64_t counter = 0;
    for (size_t i = 0; i < g->n_params; ++i) {
        gen_param *p = &g->params[i];
        /* nn.Linear: weight and bias both U(−1/√in, 1/√in), in = the layer's fan-in. */
        size_t fan_in = p->cols ? p->cols : g->params[i - 1].cols;
        double bound = 1.0 / sqrt((double)fan_in);
        graf_tensor t = gen_vec(p->value, 0, param_elems(p));
        graf_status st = graf_rng_uniform(g->ctx, seed, stream, counter, &t, NULL);
        if (!st) st = graf_affine_forward(g->ctx, 2.0 * bound, -bound, &t, &t, NULL);
        if (st) return st;
        counter += param_elems(p);
    }
    return graf_generator_sync(g);
}

graf_status graf_generator_load(graf_generator *g, const graf_safetensors *st, const char *prefix, char *err,
                                size_t err_len)
{
    if (!g || !st || !prefix) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "generator_load: NULL argument");
    cl_command_queue q = graf_context_queue(g->ctx);
    for (size_t i = 0; i < g->n_params; ++i) {
        const gen_param *p = &g->params[i];
        char name[128];
        snprintf(name, sizeof name, "%s.%s", prefix, p->name);
        const graf_file_tensor *t = graf_safetensors_find(st, name);
        if (!t) return graf_io_fail(err, err_len, GRAF_ERROR_MISSING, "checkpoint has no tensor '%s'", name);
        int shape_ok = p->cols ? (t->ndim == 2 && t->shape[0] == p->rows && t->shape[1] == p->cols)
                               : (t->ndim == 1 && t->shape[0] == p->rows);
        if (!shape_ok) {
            char want[64], got[128] = "[";
            if (p->cols) snprintf(want, sizeof want, "[%zu, %zu]", p->rows, p->cols);
            else snprintf(want, sizeof want, "[%zu]", p->rows);
            for (int d = 0; d < t->ndim; ++d)
                snprintf(got + strlen(got), sizeof got - strlen(got), "%s%zu", d ? ", " : "", t->shape[d]);
            strcat(got, "]");
            return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH, "tensor '%s' has shape %s, expected %s", name,
                                got, want);
        }
        size_t n = param_elems(p);
        float *host = malloc(n * sizeof *host);
        if (!host) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", name);
        graf_status s = graf_file_tensor_to_f32(t, host, n, err, err_len);
        for (size_t k = 0; k < n && !s; ++k)
            if (!isfinite(host[k])) s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "tensor '%s' holds a non-finite value", name);
        if (!s) {
            cl_int e = clEnqueueWriteBuffer(q, p->value, CL_TRUE, 0, n * sizeof *host, host, 0, NULL, NULL);
            if (e != CL_SUCCESS) s = graf_io_fail(err, err_len, (graf_status)e, "uploading '%s'", name);
        }
        free(host);
        if (s) return s;
    }
    return graf_generator_sync(g);
}

graf_status graf_generator_save(graf_generator *g, graf_safetensors_writer *w, const char *prefix)
{
    if (!g || !w || !prefix) return graf_fail(g ? g->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "generator_save: NULL argument");
    cl_command_queue q = graf_context_queue(g->ctx);
    for (size_t i = 0; i < g->n_params; ++i) {
        const gen_param *p = &g->params[i];
        size_t n = param_elems(p);
        float *host = malloc(n * sizeof *host);
        if (!host) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
        cl_int e = clEnqueueReadBuffer(q, p->value, CL_TRUE, 0, n * sizeof *host, host, 0, NULL, NULL);
        char name[128];
        snprintf(name, sizeof name, "%s.%s", prefix, p->name);
        size_t shape[2] = {p->rows, p->cols};
        graf_status s = e != CL_SUCCESS ? graf_fail(g->ctx, (graf_status)e, "reading '%s'", name)
                                        : graf_safetensors_writer_add(w, name, GRAF_FILE_F32, p->cols ? 2 : 1, shape, host);
        free(host);
        if (s) return s;
    }
    return GRAF_SUCCESS;
}
