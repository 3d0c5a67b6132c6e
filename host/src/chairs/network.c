/* network.c — the chairs generator's layers, parameters and files
 * (graf_cl/chairs.h). forward.c runs it, loss.c scores it. */
#include "chairs_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

graf_chairs_config graf_chairs_config_default(void)
{
    graf_chairs_config c = {809, 64, GRAF_DTYPE_FLOAT32};
    return c;
}

static graf_status cfg_error(char *err, size_t len, const char *fmt, unsigned v)
{
    if (err && len) snprintf(err, len, fmt, v);
    return GRAF_ERROR_CONFIG;
}

graf_status graf_chairs_config_validate(const graf_chairs_config *cfg, char *err, size_t len)
{
    if (!cfg) return cfg_error(err, len, "chairs: config is NULL%.0u", 0);
    if (cfg->classes < 1 || cfg->classes > 1000000)
        return cfg_error(err, len, "chairs: classes %u is outside [1, 1000000]", cfg->classes);
    if (cfg->size != 64 && cfg->size != 128)
        return cfg_error(err, len, "chairs: size %u is neither 64 nor 128", cfg->size);
    if (cfg->dtype != GRAF_DTYPE_FLOAT32 && cfg->dtype != GRAF_DTYPE_FLOAT64)
        return cfg_error(err, len, "chairs: unknown dtype %u", (unsigned)cfg->dtype);
    return GRAF_SUCCESS;
}

graf_status graf_chairs_config_from_checkpoint(const graf_safetensors *st, graf_chairs_config *cfg,
                                               char *err, size_t len)
{
    if (!st || !cfg) return cfg_error(err, len, "chairs: NULL argument%.0u", 0);
    const graf_file_tensor *t = graf_safetensors_find(st, "chairs.fc1_class.weight");
    if (!t || t->ndim != 2 || t->shape[0] != CH_HIDDEN)
        return cfg_error(err, len, "chairs: checkpoint has no chairs.fc1_class.weight [512, classes]%.0u",
                         0);
    cfg->classes = (unsigned)t->shape[1];
    cfg->size = graf_safetensors_find(st, "chairs.upconv4_rgb.weight") ? 128 : 64;
    return graf_chairs_config_validate(cfg, err, len);
}

/* ------------------------------------------------------------- geometry */

static void add_param(graf_chairs *n, const char *name, int ndim, const size_t *shape, size_t fan_out)
{
    ch_param *p = &n->param[n->n_params++];
    snprintf(p->name, sizeof p->name, "chairs.%s", name);
    p->ndim = ndim;
    p->numel = 1;
    for (int d = 0; d < ndim; ++d) p->numel *= (p->shape[d] = shape[d]);
    p->offset = n->total;
    p->fan_out = fan_out;
    n->total += p->numel;
}

static void define(graf_chairs *n)
{
    static const char *fc_names[CH_FC] = {"fc1_class", "fc2_class", "fc1_view", "fc2_view",
                                          "fc1_theta", "fc2_theta", "fc3", "fc4",
                                          "fc5_rgb", "fc5_mask"};
    const size_t seed = CH_SEED_SIDE * CH_SEED_SIDE;
    const size_t ins[CH_FC] = {n->cfg.classes, CH_HIDDEN, GRAF_CHAIRS_VIEW_DIM, CH_HIDDEN,
                               GRAF_CHAIRS_THETA_DIM, CH_HIDDEN, CH_CAT, CH_TRUNK, CH_TRUNK, CH_TRUNK};
    const size_t outs[CH_FC] = {CH_HIDDEN, CH_HIDDEN, CH_HIDDEN, CH_HIDDEN, CH_HIDDEN, CH_HIDDEN,
                                CH_TRUNK, CH_TRUNK, 256 * seed, 128 * seed};
    char name[40];
    for (size_t i = 0; i < CH_FC; ++i) {
        ch_fc *f = &n->fc[i];
        f->name = fc_names[i];
        f->in = ins[i];
        f->out = outs[i];
        size_t ws[2] = {f->out, f->in};
        snprintf(name, sizeof name, "%s.weight", f->name);
        f->w = n->n_params;
        add_param(n, name, 2, ws, f->out);
        snprintf(name, sizeof name, "%s.bias", f->name);
        f->b = n->n_params;
        add_param(n, name, 1, &f->out, 0);
    }
    /* Channels per stream: the authors' 64-px net, and the 128-px net with
     * one more up-conv (chairs.md §A.2). */
    static const size_t rgb64[] = {256, 256, 92, 3}, rgb128[] = {256, 256, 92, 92, 3};
    static const size_t mask64[] = {128, 92, 32, 3}, mask128[] = {128, 92, 32, 32, 3};
    const int big = n->cfg.size == 128;
    const size_t *chans[2] = {big ? rgb128 : rgb64, big ? mask128 : mask64};
    for (int s = 0; s < 2; ++s) {
        ch_stream *st = &n->stream[s];
        st->fc = s ? FC5_MASK : FC5_RGB;
        st->n_up = big ? 4 : 3;
        for (size_t l = 0; l < st->n_up; ++l) {
            ch_up *u = &st->up[l];
            snprintf(u->name, sizeof u->name, "upconv%zu_%s", l + 1, s ? "mask" : "rgb");
            u->cin = chans[s][l];
            u->cout = chans[s][l + 1];
            u->in_side = (size_t)CH_SEED_SIDE << l;
            u->relu = l + 1 < st->n_up;
        }
    }
    for (int s = 0; s < 2; ++s)
        for (size_t l = 0; l < n->stream[s].n_up; ++l) {
            ch_up *u = &n->stream[s].up[l];
            size_t ws[4] = {u->cin, u->cout, 5, 5};
            snprintf(name, sizeof name, "%s.weight", u->name);
            u->w = n->n_params;
            add_param(n, name, 4, ws, u->cin * 25); /* torch: fan_out = size(0)·k·k */
            snprintf(name, sizeof name, "%s.bias", u->name);
            u->b = n->n_params;
            add_param(n, name, 1, &u->cout, 0);
        }
}

/* ------------------------------------------------------------- helpers */

graf_tensor ch_vec(const graf_chairs *n, cl_mem b, size_t off, size_t count)
{
    return graf_tensor_1d(b, off * n->esize, n->cfg.dtype, count);
}

graf_tensor ch_mat(const graf_chairs *n, cl_mem b, size_t off, size_t rows, size_t cols, size_t ld)
{
    graf_tensor t = graf_tensor_2d(b, off * n->esize, n->cfg.dtype, rows, cols);
    if (ld != cols) {
        t.strides[0] = (ptrdiff_t)ld;
        t.strides[1] = 1;
    }
    return t;
}

graf_tensor ch_img(const graf_chairs *n, cl_mem b, size_t B, size_t c, size_t side)
{
    graf_tensor t = graf_tensor_1d(b, 0, n->cfg.dtype, B * c * side * side);
    t.ndim = 4;
    t.shape[0] = B;
    t.shape[1] = c;
    t.shape[2] = t.shape[3] = side;
    return t;
}

graf_tensor ch_param_tensor(const graf_chairs *n, size_t i, cl_mem flat)
{
    const ch_param *p = &n->param[i];
    graf_tensor t = graf_tensor_1d(flat, p->offset * n->esize, n->cfg.dtype, p->numel);
    t.ndim = p->ndim;
    for (int d = 0; d < p->ndim; ++d) t.shape[d] = p->shape[d];
    return t;
}

graf_conv_transpose2d_params ch_up_params(void)
{
    return graf_conv_transpose2d_params_make(2, 2, 1);
}

cl_mem ch_buffer(graf_chairs *n, size_t elems, graf_status *st, const char *what)
{
    if (*st) return NULL;
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(n->ctx), CL_MEM_READ_WRITE,
                              (elems ? elems : 1) * n->esize, NULL, &e);
    if (e != CL_SUCCESS) *st = graf_fail(n->ctx, (graf_status)e, "chairs: cannot allocate %s (%zu elements)",
                                         what, elems);
    return b;
}

static void release_mem(cl_mem *m)
{
    if (*m) clReleaseMemObject(*m);
    *m = NULL;
}

static graf_status fill_zero(graf_chairs *n, cl_mem b, size_t elems)
{
    const cl_uchar zero = 0;
    cl_int e = clEnqueueFillBuffer(graf_context_queue(n->ctx), b, &zero, 1, 0, elems * n->esize, 0,
                                   NULL, NULL);
    return e ? graf_fail(n->ctx, (graf_status)e, "chairs: clEnqueueFillBuffer") : GRAF_SUCCESS;
}

/* Workspace of the largest up-conv op for batch B. */
static graf_status up_workspace(const graf_chairs *n, size_t B, size_t *elems)
{
    graf_conv_transpose2d_params p = ch_up_params();
    *elems = 0;
    for (int s = 0; s < 2; ++s)
        for (size_t l = 0; l < n->stream[s].n_up; ++l) {
            const ch_up *u = &n->stream[s].up[l];
            const size_t xs[4] = {B, u->cin, u->in_side, u->in_side}, ws[4] = {u->cin, u->cout, 5, 5};
            for (int op = 0; op < 3; ++op) {
                size_t e = 0;
                graf_status st = graf_conv_transpose2d_workspace_elements((graf_conv2d_op)op, n->cfg.dtype,
                                                                          xs, ws, &p, &e);
                if (st) return st;
                if (e > *elems) *elems = e;
            }
        }
    return GRAF_SUCCESS;
}

static void release_batch(graf_chairs *n)
{
    cl_mem *all[] = {&n->in_class, &n->in_view, &n->in_theta, &n->h1[0], &n->h1[1], &n->h1[2],
                     &n->cat, &n->h3, &n->h4, &n->d_a, &n->d_b, &n->d_h1, &n->d_cat, &n->d_h3,
                     &n->d_h4, &n->ws, &n->scratch, &n->loss_tmp, &n->loss_sum,
                     &n->stream[0].act[0], &n->stream[0].act[1], &n->stream[0].act[2],
                     &n->stream[0].act[3], &n->stream[1].act[0], &n->stream[1].act[1],
                     &n->stream[1].act[2], &n->stream[1].act[3]};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) release_mem(all[i]);
    n->cap = 0;
    n->saved = 0;
}

graf_status ch_reserve(graf_chairs *n, size_t B)
{
    if (B <= n->cap) return GRAF_SUCCESS;
    release_batch(n);
    if (B > ((size_t)1 << 20))
        return graf_fail(n->ctx, GRAF_ERROR_SIZE_OVERFLOW, "chairs: batch %zu is too large", B);
    graf_status st = GRAF_SUCCESS;
    const size_t S = n->cfg.size, out_elems = B * 3 * S * S;
    n->in_class = ch_buffer(n, B * n->cfg.classes, &st, "class input");
    n->in_view = ch_buffer(n, B * GRAF_CHAIRS_VIEW_DIM, &st, "view input");
    n->in_theta = ch_buffer(n, B * GRAF_CHAIRS_THETA_DIM, &st, "theta input");
    for (int i = 0; i < 3; ++i) n->h1[i] = ch_buffer(n, B * CH_HIDDEN, &st, "fc1 output");
    n->cat = ch_buffer(n, B * CH_CAT, &st, "concatenation");
    n->h3 = ch_buffer(n, B * CH_TRUNK, &st, "fc3 output");
    n->h4 = ch_buffer(n, B * CH_TRUNK, &st, "fc4 output");
    n->d_h1 = ch_buffer(n, B * CH_HIDDEN, &st, "fc1 gradient");
    n->d_cat = ch_buffer(n, B * CH_CAT, &st, "concatenation gradient");
    n->d_h3 = ch_buffer(n, B * CH_TRUNK, &st, "fc3 gradient");
    n->d_h4 = ch_buffer(n, B * CH_TRUNK, &st, "fc4 gradient");
    size_t largest = out_elems;
    for (int s = 0; s < 2; ++s) {
        ch_stream *str = &n->stream[s];
        for (size_t l = 0; l < str->n_up; ++l) {
            const ch_up *u = &str->up[l];
            const size_t e = B * u->cin * u->in_side * u->in_side;
            if (e > largest) largest = e;
            str->act[l] = ch_buffer(n, e, &st, "up-conv activation");
        }
    }
    n->d_a = ch_buffer(n, largest, &st, "gradient");
    n->d_b = ch_buffer(n, largest, &st, "gradient");
    size_t ws = 0;
    if (!st) st = up_workspace(n, B, &ws);
    n->ws_elems = ws;
    n->ws = ch_buffer(n, ws, &st, "up-conv workspace");
    size_t scratch = graf_reduce_sum_scratch_elements(out_elems);
    for (size_t i = 0; i < CH_FC; ++i) {
        size_t e = graf_linear_backward_weight_scratch_elements(B, n->fc[i].out, n->fc[i].in, 0);
        if (e > scratch) scratch = e;
    }
    n->scratch_elems = scratch;
    n->scratch = ch_buffer(n, scratch, &st, "scratch");
    n->loss_tmp = ch_buffer(n, out_elems, &st, "loss terms");
    n->loss_sum = ch_buffer(n, 2, &st, "loss sums");
    if (!st) n->cap = B;
    return st;
}

graf_status ch_refresh_wt(graf_chairs *n)
{
    if (!n->wt_stale) return GRAF_SUCCESS;
    for (size_t i = 0; i < CH_FC; ++i) {
        const ch_fc *f = &n->fc[i];
        graf_tensor w = ch_param_tensor(n, f->w, n->values);
        graf_tensor wt = ch_mat(n, f->wt, 0, f->in, f->out, f->out);
        graf_status st = graf_linear_transpose(n->ctx, &w, &wt, NULL);
        if (st) return st;
    }
    n->wt_stale = 0;
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------------ lifecycle */

graf_status graf_chairs_create(graf_context *ctx, const graf_chairs_config *cfg, graf_chairs **out)
{
    if (!ctx || !cfg || !out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "chairs_create: NULL argument");
    *out = NULL;
    char err[256];
    if (graf_chairs_config_validate(cfg, err, sizeof err)) return graf_fail(ctx, GRAF_ERROR_CONFIG, "%s", err);
    if (cfg->dtype == GRAF_DTYPE_FLOAT64 && !ctx->device_has_fp64)
        return graf_fail(ctx, GRAF_ERROR_UNSUPPORTED, "chairs_create: float64 needs cl_khr_fp64");
    graf_chairs *n = calloc(1, sizeof *n);
    if (!n) return graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs_create");
    n->ctx = ctx;
    n->cfg = *cfg;
    n->esize = graf_dtype_size(cfg->dtype);
    define(n);
    graf_status st = GRAF_SUCCESS;
    n->values = ch_buffer(n, n->total, &st, "parameters");
    n->grads = ch_buffer(n, n->total, &st, "gradients");
    for (size_t i = 0; i < CH_FC; ++i) n->fc[i].wt = ch_buffer(n, n->fc[i].in * n->fc[i].out, &st, "weight");
    if (!st) st = fill_zero(n, n->values, n->total);
    if (!st) st = fill_zero(n, n->grads, n->total);
    n->wt_stale = 1;
    if (st) {
        graf_chairs_release(n);
        return st;
    }
    *out = n;
    return GRAF_SUCCESS;
}

void graf_chairs_release(graf_chairs *n)
{
    if (!n) return;
    release_batch(n);
    release_mem(&n->values);
    release_mem(&n->grads);
    for (size_t i = 0; i < CH_FC; ++i) release_mem(&n->fc[i].wt);
    free(n);
}

const graf_chairs_config *graf_chairs_get_config(const graf_chairs *n) { return n ? &n->cfg : NULL; }

size_t graf_chairs_param_count(const graf_chairs *n) { return n ? n->n_params : 0; }

size_t graf_chairs_param_elements(const graf_chairs *n) { return n ? n->total : 0; }

graf_status graf_chairs_param(graf_chairs *n, size_t i, const char **name, graf_tensor *value,
                              graf_tensor *grad)
{
    if (!n) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "chairs_param: NULL network");
    if (i >= n->n_params)
        return graf_fail(n->ctx, GRAF_ERROR_INVALID_ARGUMENT, "chairs_param: index %zu >= %zu", i, n->n_params);
    if (name) *name = n->param[i].name;
    if (value) *value = ch_param_tensor(n, i, n->values);
    if (grad) *grad = ch_param_tensor(n, i, n->grads);
    n->wt_stale = 1; /* the caller may write through the view */
    return GRAF_SUCCESS;
}

graf_status graf_chairs_params(graf_chairs *n, graf_tensor *value, graf_tensor *grad)
{
    if (!n) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "chairs_params: NULL network");
    if (value) *value = ch_vec(n, n->values, 0, n->total);
    if (grad) *grad = ch_vec(n, n->grads, 0, n->total);
    n->wt_stale = 1;
    return GRAF_SUCCESS;
}

graf_status graf_chairs_init(graf_chairs *n, uint64_t seed)
{
    if (!n) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "chairs_init: NULL network");
    graf_status st = fill_zero(n, n->values, n->total);
    for (size_t i = 0; i < n->n_params && !st; ++i) {
        const ch_param *p = &n->param[i];
        if (!p->fan_out) continue; /* biases stay 0 */
        graf_tensor t = ch_param_tensor(n, i, n->values);
        st = graf_rng_normal(n->ctx, seed, (uint32_t)i, 0, &t, NULL);
        if (!st) st = graf_affine_forward(n->ctx, sqrt(2.0 / (double)p->fan_out), 0.0, &t, &t, NULL);
    }
    n->wt_stale = 1;
    if (!st) st = graf_context_finish(n->ctx);
    return st;
}

graf_status graf_chairs_load(graf_chairs *n, const graf_safetensors *stf, char *err, size_t len)
{
    if (!n || !stf) return graf_fail(n ? n->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_load: NULL argument");
    size_t largest = 0;
    for (size_t i = 0; i < n->n_params; ++i)
        if (n->param[i].numel > largest) largest = n->param[i].numel;
    void *host = malloc(largest * n->esize);
    if (!host) return graf_fail(n->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs_load");
    graf_status st = GRAF_SUCCESS;
    for (size_t i = 0; i < n->n_params && !st; ++i) {
        const ch_param *p = &n->param[i];
        const graf_file_tensor *t = graf_safetensors_find(stf, p->name);
        int shape_ok = t && t->ndim == p->ndim;
        for (int d = 0; shape_ok && d < p->ndim; ++d) shape_ok = t->shape[d] == p->shape[d];
        if (!t) {
            st = GRAF_ERROR_MISSING;
            if (err && len) snprintf(err, len, "chairs: checkpoint has no tensor '%s'", p->name);
        } else if (!shape_ok || (t->dtype != GRAF_FILE_F32 && t->dtype != GRAF_FILE_F64)) {
            st = GRAF_ERROR_SHAPE_MISMATCH;
            if (err && len) {
                char shape[96] = "";
                for (int d = 0; d < p->ndim; ++d)
                    snprintf(shape + strlen(shape), sizeof shape - strlen(shape), "%s%zu", d ? ", " : "",
                             p->shape[d]);
                snprintf(err, len, "chairs: tensor '%s' must be F32 or F64 of shape [%s] (torch's layout)",
                         p->name, shape);
            }
        }
        if (st) break;
        for (size_t k = 0; k < p->numel; ++k) {
            double v;
            if (t->dtype == GRAF_FILE_F64) memcpy(&v, (const char *)t->data + 8 * k, 8);
            else {
                float f;
                memcpy(&f, (const char *)t->data + 4 * k, 4);
                v = f;
            }
            if (!isfinite(v)) {
                st = GRAF_ERROR_PARSE;
                if (err && len) snprintf(err, len, "chairs: tensor '%s' element %zu is not finite", p->name, k);
                break;
            }
            if (n->cfg.dtype == GRAF_DTYPE_FLOAT64) ((double *)host)[k] = v;
            else ((float *)host)[k] = (float)v;
        }
        if (st) break;
        cl_int e = clEnqueueWriteBuffer(graf_context_queue(n->ctx), n->values, CL_TRUE, p->offset * n->esize,
                                        p->numel * n->esize, host, 0, NULL, NULL);
        if (e) st = graf_fail(n->ctx, (graf_status)e, "chairs_load: writing '%s'", p->name);
    }
    free(host);
    n->wt_stale = 1;
    if (st && err && len && !err[0]) snprintf(err, len, "%s", graf_context_last_error(n->ctx));
    if (st) graf_fail(n->ctx, st, "%s", err ? err : "chairs_load failed");
    return st;
}

graf_status graf_chairs_save(graf_chairs *n, graf_safetensors_writer *w)
{
    if (!n || !w) return graf_fail(n ? n->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_save: NULL argument");
    void *host = malloc(n->total * n->esize);
    if (!host) return graf_fail(n->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs_save");
    cl_int e = clEnqueueReadBuffer(graf_context_queue(n->ctx), n->values, CL_TRUE, 0, n->total * n->esize,
                                   host, 0, NULL, NULL);
    graf_status st = e ? graf_fail(n->ctx, (graf_status)e, "chairs_save: reading parameters") : GRAF_SUCCESS;
    const graf_file_dtype fd = n->cfg.dtype == GRAF_DTYPE_FLOAT64 ? GRAF_FILE_F64 : GRAF_FILE_F32;
    for (size_t i = 0; i < n->n_params && !st; ++i) {
        const ch_param *p = &n->param[i];
        st = graf_safetensors_writer_add(w, p->name, fd, p->ndim, p->shape,
                                         (const char *)host + p->offset * n->esize);
        if (st) graf_fail(n->ctx, st, "chairs_save: adding '%s'", p->name);
    }
    free(host);
    return st;
}

void graf_chairs_view_vector(double elevation_deg, double azimuth_deg, double out[4])
{
    const double d2r = acos(-1.0) / 180.0;
    out[0] = sin(elevation_deg * d2r);
    out[1] = cos(elevation_deg * d2r);
    out[2] = sin(azimuth_deg * d2r);
    out[3] = cos(azimuth_deg * d2r);
}
