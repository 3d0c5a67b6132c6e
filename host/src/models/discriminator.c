/* discriminator.c — GRAF's patch discriminator: buffers, parameters and
 * checkpoints. The configuration and layer list are in
 * discriminator_config.c, passes in discriminator_forward.c, R1 in
 * discriminator_r1.c. */
#include "discriminator_internal.h"
#include "../io/files.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------ tensors */

graf_tensor dsc_t1(const graf_discriminator *d, cl_mem b, size_t n) { return graf_tensor_1d(b, 0, d->cfg.dtype, n); }

graf_tensor dsc_t4(const graf_discriminator *d, cl_mem b, size_t n, size_t c, size_t h, size_t w)
{
    graf_tensor t = graf_tensor_1d(b, 0, d->cfg.dtype, n);
    t.ndim = 4;
    t.shape[0] = n, t.shape[1] = c, t.shape[2] = h, t.shape[3] = w;
    return t;
}

graf_tensor dsc_weight(const graf_discriminator *d, const dsc_conv *c, cl_mem b) { return dsc_t4(d, b, c->cout, c->cin, 4, 4); }

graf_tensor dsc_in(const graf_discriminator *d, size_t s, cl_mem b, size_t B)
{
    const dsc_conv *c = &d->conv[s];
    return dsc_t4(d, b, B, c->cin, c->in_side, c->in_side);
}

graf_tensor dsc_out(const graf_discriminator *d, size_t s, cl_mem b, size_t B)
{
    const dsc_conv *c = &d->conv[s];
    return dsc_t4(d, b, B, c->cout, c->out_side, c->out_side);
}

graf_tensor dsc_ws(const graf_discriminator *d) { return dsc_t1(d, d->ws, d->ws_elems); }
graf_tensor dsc_sn_ws(const graf_discriminator *d) { return dsc_t1(d, d->sn_ws, 8 * (size_t)d->cfg.ndf + 1); }
graf_conv2d_params dsc_params(const dsc_conv *c) { return graf_conv2d_params_make((unsigned)c->stride, (unsigned)c->pad); }

cl_mem dsc_act(const graf_discriminator *d, const dsc_pass *p, size_t s)
{
    return d->conv[s].has_norm ? p->normed[s] : p->pre[s];
}

size_t dsc_max_act(const graf_discriminator *d)
{
    size_t m = 0;
    for (size_t s = 0; s < d->n_convs; ++s) {
        const dsc_conv *c = &d->conv[s];
        size_t a = c->cin * c->in_side * c->in_side, b = c->cout * c->out_side * c->out_side;
        if (a > m) m = a;
        if (b > m) m = b;
    }
    return m;
}

static graf_status alloc(graf_discriminator *d, cl_mem *out, size_t elems)
{
    cl_int err;
    *out = clCreateBuffer(graf_context_cl_context(d->ctx), CL_MEM_READ_WRITE, (elems ? elems : 1) * d->esize, NULL, &err);
    if (err != CL_SUCCESS)
        return graf_fail(d->ctx, (graf_status)err, "discriminator: allocating %zu elements", elems);
    return GRAF_SUCCESS;
}

static graf_status fill(graf_discriminator *d, cl_mem b, size_t elems, double value)
{
    cl_int err;
    if (d->cfg.dtype == GRAF_DTYPE_FLOAT64)
        err = clEnqueueFillBuffer(graf_context_queue(d->ctx), b, &value, sizeof value, 0, elems * 8, 0, NULL, NULL);
    else {
        float f = (float)value;
        err = clEnqueueFillBuffer(graf_context_queue(d->ctx), b, &f, sizeof f, 0, elems * 4, 0, NULL, NULL);
    }
    return err == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(d->ctx, (graf_status)err, "discriminator: fill");
}

static void release_mem(cl_mem *m)
{
    if (*m) clReleaseMemObject(*m);
    *m = NULL;
}

static void release_pass(dsc_pass *p)
{
    for (size_t s = 0; s < DSC_MAX_CONVS; ++s) {
        release_mem(&p->in[s]);
        release_mem(&p->pre[s]);
        release_mem(&p->normed[s]);
        release_mem(&p->mean[s]);
        release_mem(&p->rstd[s]);
    }
}

static void release_batch(graf_discriminator *d)
{
    release_pass(&d->base);
    release_pass(&d->aux);
    cl_mem *m[] = {&d->flip_u, &d->g[0], &d->g[1], &d->h[0], &d->h[1], &d->ones, &d->ws};
    for (size_t i = 0; i < sizeof m / sizeof *m; ++i) release_mem(m[i]);
    d->cap = d->ws_elems = 0;
    d->saved = 0;
}

static graf_status alloc_pass(graf_discriminator *d, dsc_pass *p, size_t B)
{
    graf_status st = GRAF_SUCCESS;
    for (size_t s = 0; s < d->n_convs && !st; ++s) {
        const dsc_conv *c = &d->conv[s];
        size_t out = B * c->cout * c->out_side * c->out_side;
        st = alloc(d, &p->in[s], B * c->cin * c->in_side * c->in_side);
        if (!st) st = alloc(d, &p->pre[s], out);
        if (!st && c->has_norm) st = alloc(d, &p->normed[s], out);
        if (!st && c->has_norm) st = alloc(d, &p->mean[s], B * c->cout);
        if (!st && c->has_norm) st = alloc(d, &p->rstd[s], B * c->cout);
    }
    return st;
}

graf_status dsc_reserve(graf_discriminator *d, size_t B)
{
    if (B <= d->cap) return GRAF_SUCCESS;
    release_batch(d);
    size_t ws = 0, act = dsc_max_act(d) * B;
    for (size_t s = 0; s < d->n_convs; ++s) {
        const dsc_conv *c = &d->conv[s];
        size_t xs[4] = {B, c->cin, c->in_side, c->in_side}, wsh[4] = {c->cout, c->cin, 4, 4};
        graf_conv2d_params prm = dsc_params(c);
        for (int op = 0; op < 3; ++op) {
            size_t e = 0;
            graf_status st = graf_conv2d_workspace_elements((graf_conv2d_op)op, d->cfg.dtype, xs, wsh, &prm, &e);
            if (st) return graf_fail(d->ctx, st, "discriminator: conv workspace for main.%u", c->index);
            if (e > ws) ws = e;
        }
    }
    graf_status st = alloc_pass(d, &d->base, B);
    if (!st) st = alloc_pass(d, &d->aux, B);
    for (int i = 0; i < 2 && !st; ++i) {
        st = alloc(d, &d->g[i], act);
        if (!st) st = alloc(d, &d->h[i], act);
    }
    if (!st) st = alloc(d, &d->flip_u, B);
    if (!st) st = alloc(d, &d->ones, B);
    if (!st) st = fill(d, d->ones, B, 1.0);
    if (!st) st = alloc(d, &d->ws, ws);
    if (st) {
        release_batch(d);
        return st;
    }
    d->ws_elems = ws;
    d->cap = B;
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------------ lifetime */

static size_t wnumel(const dsc_conv *c) { return c->cout * c->cin * 16; }

graf_status graf_discriminator_create(graf_context *ctx, const graf_discriminator_config *cfg, graf_discriminator **out)
{
    if (out) *out = NULL;
    if (!ctx || !cfg || !out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "discriminator_create: NULL argument");
    char err[256];
    graf_status st = graf_discriminator_config_validate(cfg, err, sizeof err);
    if (st) return graf_fail(ctx, st, "%s", err);
    if (cfg->dtype == GRAF_DTYPE_FLOAT64 && !ctx->device_has_fp64)
        return graf_fail(ctx, GRAF_ERROR_UNSUPPORTED, "discriminator_create: float64 needs cl_khr_fp64 on the device");
    graf_discriminator *d = calloc(1, sizeof *d);
    if (!d) return graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "discriminator_create");
    d->ctx = ctx;
    d->cfg = *cfg;
    d->esize = graf_dtype_size(cfg->dtype);
    d->n_convs = dsc_define(cfg, d->conv);
    size_t wmax = 0;
    for (size_t s = 0; s < d->n_convs && !st; ++s) {
        dsc_conv *c = &d->conv[s];
        size_t n = wnumel(c);
        if (n > wmax) wmax = n;
        st = alloc(d, &c->w, n);
        if (!st) st = alloc(d, &c->grad, n);
        if (!st) st = alloc(d, &c->w_sn, n);
        if (!st) st = alloc(d, &c->u, c->cout);
        if (!st) st = alloc(d, &c->v, c->cin * 16);
        if (!st) st = alloc(d, &c->sigma, 1);
        if (!st) st = fill(d, c->w, n, 0.0);
        if (!st) st = fill(d, c->grad, n, 0.0);
        if (!st) st = fill(d, c->u, c->cout, 0.0);
        if (!st) st = fill(d, c->v, c->cin * 16, 0.0);
    }
    if (!st) st = alloc(d, &d->wtmp[0], wmax);
    if (!st) st = alloc(d, &d->wtmp[1], wmax);
    if (!st) st = alloc(d, &d->sn_ws, 8 * (size_t)cfg->ndf + 1);
    if (st) {
        graf_discriminator_release(d);
        return st;
    }
    *out = d;
    return GRAF_SUCCESS;
}

void graf_discriminator_release(graf_discriminator *d)
{
    if (!d) return;
    for (size_t s = 0; s < d->n_convs; ++s) {
        dsc_conv *c = &d->conv[s];
        cl_mem *m[] = {&c->w, &c->u, &c->v, &c->grad, &c->w_sn, &c->sigma};
        for (size_t i = 0; i < sizeof m / sizeof *m; ++i) release_mem(m[i]);
    }
    release_mem(&d->wtmp[0]);
    release_mem(&d->wtmp[1]);
    release_mem(&d->sn_ws);
    release_batch(d);
    free(d);
}

const graf_discriminator_config *graf_discriminator_get_config(const graf_discriminator *d) { return d ? &d->cfg : NULL; }

/* ---------------------------------------------------------- parameters */

size_t graf_discriminator_param_count(const graf_discriminator *d) { return d ? 3 * d->n_convs : 0; }

graf_status graf_discriminator_param(graf_discriminator *d, size_t index, const char **name, graf_tensor *value,
                                     graf_tensor *grad)
{
    if (!d) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "discriminator_param: NULL");
    if (index >= 3 * d->n_convs)
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "discriminator_param: index %zu not below %zu", index,
                         3 * d->n_convs);
    const dsc_conv *c = &d->conv[index / 3];
    int kind = (int)(index % 3);
    if (name) *name = c->name[kind];
    if (value) *value = kind == 0 ? dsc_weight(d, c, c->w) : kind == 1 ? dsc_t1(d, c->u, c->cout) : dsc_t1(d, c->v, c->cin * 16);
    if (grad) *grad = kind == 0 ? dsc_weight(d, c, c->grad) : graf_tensor_1d(NULL, 0, d->cfg.dtype, 0);
    return GRAF_SUCCESS;
}

graf_status graf_discriminator_zero_grad(graf_discriminator *d)
{
    if (!d) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "discriminator_zero_grad: NULL");
    for (size_t s = 0; s < d->n_convs; ++s) {
        graf_status st = fill(d, d->conv[s].grad, wnumel(&d->conv[s]), 0.0);
        if (st) return st;
    }
    return GRAF_SUCCESS;
}

/* Host doubles → a parameter buffer in the model's dtype (blocking). */
static graf_status upload(graf_discriminator *d, cl_mem b, const double *host, size_t n, const char *what)
{
    void *buf = malloc(n * d->esize);
    if (!buf) return graf_fail(d->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "discriminator: %s", what);
    for (size_t i = 0; i < n; ++i) {
        if (d->cfg.dtype == GRAF_DTYPE_FLOAT64) ((double *)buf)[i] = host[i];
        else ((float *)buf)[i] = (float)host[i];
    }
    cl_int e = clEnqueueWriteBuffer(graf_context_queue(d->ctx), b, CL_TRUE, 0, n * d->esize, buf, 0, NULL, NULL);
    free(buf);
    return e == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(d->ctx, (graf_status)e, "discriminator: uploading %s", what);
}

static graf_status download(graf_discriminator *d, cl_mem b, void *host, size_t n, const char *what)
{
    cl_int e = clEnqueueReadBuffer(graf_context_queue(d->ctx), b, CL_TRUE, 0, n * d->esize, host, 0, NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(d->ctx, (graf_status)e, "discriminator: reading %s", what);
}

/* Draws n values into b and reads them back as doubles. */
static graf_status draw(graf_discriminator *d, int normal, uint64_t seed, uint32_t stream, uint64_t counter, cl_mem b,
                        size_t n, double *host)
{
    graf_tensor t = dsc_t1(d, b, n);
    graf_status st = normal ? graf_rng_normal(d->ctx, seed, stream, counter, &t, NULL)
                            : graf_rng_uniform(d->ctx, seed, stream, counter, &t, NULL);
    void *raw = malloc(n * d->esize);
    if (!raw) return graf_fail(d->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "discriminator_init");
    if (!st) st = download(d, b, raw, n, "random draws");
    for (size_t i = 0; i < n && !st; ++i)
        host[i] = d->cfg.dtype == GRAF_DTYPE_FLOAT64 ? ((double *)raw)[i] : ((float *)raw)[i];
    free(raw);
    return st;
}

graf_status graf_discriminator_init(graf_discriminator *d, uint64_t seed, uint32_t stream)
{
    if (!d) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "discriminator_init: NULL");
    uint64_t counter = 0;
    graf_status st = GRAF_SUCCESS;
    for (size_t s = 0; s < d->n_convs && !st; ++s) {
        dsc_conv *c = &d->conv[s];
        size_t n = wnumel(c), nv = c->cin * 16;
        double *host = malloc(n * sizeof *host);
        if (!host) return graf_fail(d->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "discriminator_init");
        /* weight: U(-b, b), b = 1/sqrt(fan_in) */
        double bound = 1.0 / sqrt((double)nv);
        st = draw(d, 0, seed, stream, counter, c->w, n, host);
        counter += n;
        for (size_t i = 0; i < n; ++i) host[i] = (2.0 * host[i] - 1.0) * bound;
        if (!st) st = upload(d, c->w, host, n, c->name[0]);
        /* u, v: normalize(N(0, 1)) */
        for (int k = 1; k <= 2 && !st; ++k) {
            size_t m = k == 1 ? c->cout : nv;
            cl_mem b = k == 1 ? c->u : c->v;
            st = draw(d, 1, seed, stream, counter, b, m, host);
            counter += m + (m & 1); /* Box–Muller pairs: the next draw starts on a fresh pair */
            double norm = 0;
            for (size_t i = 0; i < m; ++i) norm += host[i] * host[i];
            norm = sqrt(norm);
            for (size_t i = 0; i < m; ++i) host[i] /= norm > d->cfg.sn_eps ? norm : d->cfg.sn_eps;
            if (!st) st = upload(d, b, host, m, c->name[k]);
        }
        free(host);
    }
    d->saved = 0;
    return st;
}

graf_status graf_discriminator_load(graf_discriminator *d, const graf_safetensors *st, const char *prefix, char *err,
                                    size_t err_len)
{
    if (!d || !st || !prefix) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "discriminator_load: NULL argument");
    for (size_t s = 0; s < d->n_convs; ++s) {
        dsc_conv *c = &d->conv[s];
        for (int k = 0; k < 3; ++k) {
            char name[128];
            snprintf(name, sizeof name, "%s.%s", prefix, c->name[k]);
            const graf_file_tensor *t = graf_safetensors_find(st, name);
            if (!t) return graf_io_fail(err, err_len, GRAF_ERROR_MISSING, "checkpoint has no tensor '%s'", name);
            size_t n = k == 0 ? wnumel(c) : k == 1 ? c->cout : c->cin * 16;
            int ok = k == 0 ? (t->ndim == 4 && t->shape[0] == c->cout && t->shape[1] == c->cin && t->shape[2] == 4 &&
                               t->shape[3] == 4)
                            : t->numel == n;
            if (!ok)
                return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH,
                                    "tensor '%s' has %d dims and %zu elements, expected %s%zu elements", name, t->ndim,
                                    t->numel, k == 0 ? "[Cout, Cin, 4, 4] = " : "", n);
            if (t->dtype != GRAF_FILE_F32 && t->dtype != GRAF_FILE_F64)
                return graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "tensor '%s' is %s, expected F32 or F64", name,
                                    graf_file_dtype_name(t->dtype));
            double *host = malloc(n * sizeof *host);
            if (!host) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", name);
            graf_status s2 = GRAF_SUCCESS;
            for (size_t i = 0; i < n && !s2; ++i) {
                if (t->dtype == GRAF_FILE_F64) memcpy(&host[i], (const char *)t->data + 8 * i, 8);
                else {
                    float f;
                    memcpy(&f, (const char *)t->data + 4 * i, 4);
                    host[i] = f;
                }
                if (!isfinite(host[i])) s2 = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "tensor '%s' holds a non-finite value", name);
            }
            if (!s2) s2 = upload(d, k == 0 ? c->w : k == 1 ? c->u : c->v, host, n, c->name[k]);
            if (s2 && err && !err[0]) snprintf(err, err_len, "%s", graf_context_last_error(d->ctx));
            free(host);
            if (s2) return s2;
        }
    }
    d->saved = 0;
    return GRAF_SUCCESS;
}

graf_status graf_discriminator_save(graf_discriminator *d, graf_safetensors_writer *w, const char *prefix)
{
    if (!d || !w || !prefix) return graf_fail(d ? d->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "discriminator_save: NULL argument");
    for (size_t s = 0; s < d->n_convs; ++s) {
        const dsc_conv *c = &d->conv[s];
        for (int k = 0; k < 3; ++k) {
            size_t n = k == 0 ? wnumel(c) : k == 1 ? c->cout : c->cin * 16;
            size_t shape[4] = {c->cout, c->cin, 4, 4};
            if (k) shape[0] = n;
            void *host = malloc(n * d->esize);
            if (!host) return graf_fail(d->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "discriminator_save");
            char name[128];
            snprintf(name, sizeof name, "%s.%s", prefix, c->name[k]);
            graf_status st = download(d, k == 0 ? c->w : k == 1 ? c->u : c->v, host, n, c->name[k]);
            if (!st)
                st = graf_safetensors_writer_add(w, name, d->cfg.dtype == GRAF_DTYPE_FLOAT64 ? GRAF_FILE_F64 : GRAF_FILE_F32,
                                                 k ? 1 : 4, shape, host);
            free(host);
            if (st) return st;
        }
    }
    return GRAF_SUCCESS;
}
