/* discriminator_forward.c — the discriminator's passes: forward (with
 * spectral norm and the optional flip), the reverse pass shared by backward
 * and R1, and GRAF's BCE objective. */
#include "discriminator_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define TRY(expr)                                                                                                      \
    do {                                                                                                               \
        graf_status st_ = (expr);                                                                                      \
        if (st_) return st_;                                                                                           \
    } while (0)

graf_status dsc_add_weight_grad(graf_discriminator *d, size_t s, double alpha)
{
    const dsc_conv *c = &d->conv[s];
    graf_tensor w = dsc_weight(d, c, c->w), u = dsc_t1(d, c->u, c->cout), v = dsc_t1(d, c->v, c->cin * 16);
    graf_tensor sig = dsc_t1(d, c->sigma, 1), g = dsc_weight(d, c, c->grad);
    graf_tensor t0 = dsc_weight(d, c, d->wtmp[0]), t1 = dsc_weight(d, c, d->wtmp[1]), ws = dsc_sn_ws(d);
    TRY(graf_spectral_norm_backward(d->ctx, &w, &u, &v, &sig, &t0, &t1, &ws, NULL));
    return graf_axpby(d->ctx, alpha, &t1, 1.0, &g, NULL);
}

graf_status dsc_pass_forward(graf_discriminator *d, const dsc_pass *p, const dsc_pass *masks, const graf_tensor *logits)
{
    const size_t B = d->batch;
    graf_tensor ws = dsc_ws(d);
    for (size_t s = 0; s < d->n_convs; ++s) {
        const dsc_conv *c = &d->conv[s];
        graf_tensor x = dsc_in(d, s, p->in[s], B), w = dsc_weight(d, c, c->w_sn);
        graf_tensor y = c->has_act ? dsc_out(d, s, p->pre[s], B) : *logits;
        graf_conv2d_params prm = dsc_params(c);
        TRY(graf_conv2d_forward(d->ctx, &x, &w, NULL, &y, &prm, &ws, NULL));
        if (!c->has_act) break;
        if (c->has_norm) {
            graf_tensor yn = dsc_out(d, s, p->normed[s], B), mu = dsc_t1(d, p->mean[s], B * c->cout),
                        rs = dsc_t1(d, p->rstd[s], B * c->cout);
            TRY(graf_instance_norm_forward(d->ctx, d->cfg.in_eps, &y, &yn, &mu, &rs, NULL));
        }
        graf_tensor a = dsc_out(d, s, dsc_act(d, p, s), B), h = dsc_in(d, s + 1, p->in[s + 1], B);
        if (!masks) TRY(graf_leaky_relu_forward(d->ctx, d->cfg.slope, &a, &h, NULL));
        else { /* frozen: a · slope(sign of the masks' input), the backward kernel */
            graf_tensor m = dsc_out(d, s, dsc_act(d, masks, s), B);
            TRY(graf_leaky_relu_backward(d->ctx, d->cfg.slope, &m, &a, &h, NULL));
        }
    }
    return GRAF_SUCCESS;
}

graf_status dsc_reverse(graf_discriminator *d, const dsc_pass *p, const dsc_pass *masks, const graf_tensor *dy,
                        double alpha, const graf_tensor *d_in)
{
    const size_t B = d->batch;
    graf_tensor ws = dsc_ws(d), cur = *dy;
    int k = 0; /* the g buffer cur is not in */
    for (size_t s = d->n_convs; s-- > 0;) {
        const dsc_conv *c = &d->conv[s];
        graf_conv2d_params prm = dsc_params(c);
        if (alpha != 0.0) {
            graf_tensor x = dsc_in(d, s, p->in[s], B), t0 = dsc_weight(d, c, d->wtmp[0]);
            TRY(graf_conv2d_backward_weight(d->ctx, &x, &cur, &t0, NULL, &prm, &ws, NULL));
            TRY(dsc_add_weight_grad(d, s, alpha));
        }
        if (s == 0) {
            if (!d_in) break;
            graf_tensor w = dsc_weight(d, c, c->w_sn);
            TRY(graf_conv2d_backward_input(d->ctx, &cur, &w, d_in, &prm, &ws, NULL));
            break;
        }
        graf_tensor w = dsc_weight(d, c, c->w_sn), dx = dsc_in(d, s, d->g[k], B);
        TRY(graf_conv2d_backward_input(d->ctx, &cur, &w, &dx, &prm, &ws, NULL));
        k ^= 1;
        /* through conv s-1's LeakyReLU and instance norm */
        const dsc_conv *q = &d->conv[s - 1];
        graf_tensor m = dsc_out(d, s - 1, dsc_act(d, masks, s - 1), B), da = dsc_out(d, s - 1, d->g[k], B);
        TRY(graf_leaky_relu_backward(d->ctx, d->cfg.slope, &m, &dx, &da, NULL));
        k ^= 1;
        cur = da;
        if (q->has_norm) {
            graf_tensor x = dsc_out(d, s - 1, p->pre[s - 1], B), mu = dsc_t1(d, p->mean[s - 1], B * q->cout),
                        rs = dsc_t1(d, p->rstd[s - 1], B * q->cout), dn = dsc_out(d, s - 1, d->g[k], B);
            TRY(graf_instance_norm_backward(d->ctx, &x, &mu, &rs, &da, &dn, NULL));
            k ^= 1;
            cur = dn;
        }
    }
    return GRAF_SUCCESS;
}

/* A dense tensor of the model's dtype with n elements. */
static graf_status check_vec(graf_discriminator *d, const graf_tensor *t, const char *op, const char *name, size_t n)
{
    TRY(graf_check_dense(d->ctx, t, op, name));
    if (t->dtype != d->cfg.dtype)
        return graf_fail(d->ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' is %s, the model is %s", op, name,
                         t->dtype == GRAF_DTYPE_FLOAT64 ? "float64" : "float32",
                         d->cfg.dtype == GRAF_DTYPE_FLOAT64 ? "float64" : "float32");
    if (graf_tensor_numel(t) != n)
        return graf_fail(d->ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' has %zu elements, expected %zu", op, name,
                         graf_tensor_numel(t), n);
    return GRAF_SUCCESS;
}

/* t's buffer and offset with the shape [B][c][h][w]. */
static graf_tensor reshaped(const graf_tensor *t, size_t B, size_t c, size_t h, size_t w)
{
    graf_tensor r = *t;
    memset(r.strides, 0, sizeof r.strides);
    r.ndim = 4;
    r.shape[0] = B, r.shape[1] = c, r.shape[2] = h, r.shape[3] = w;
    return r;
}

graf_status graf_discriminator_forward(graf_discriminator *d, const graf_tensor *x, const graf_tensor *flip_u,
                                       double flip_p, int train, const graf_tensor *logits)
{
    const char *op = "discriminator_forward";
    if (!d || !x || !logits) return graf_fail(d ? d->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "%s: NULL argument", op);
    const size_t K = d->cfg.imsize, nc = d->cfg.nc;
    TRY(graf_check_dense(d->ctx, x, op, "x"));
    if (x->ndim != 4 || x->shape[0] < 1 || x->shape[1] != nc || x->shape[2] != K || x->shape[3] != K) {
        char got[96] = "[";
        for (int i = 0; i < x->ndim; ++i) snprintf(got + strlen(got), sizeof got - strlen(got), "%s%zu", i ? ", " : "", x->shape[i]);
        return graf_fail(d->ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'x' has shape %s], expected [B, %zu, %zu, %zu]", op,
                         got, nc, K, K);
    }
    const size_t B = x->shape[0];
    TRY(check_vec(d, x, op, "x", B * nc * K * K));
    TRY(check_vec(d, logits, op, "logits", B));
    if (flip_u) {
        TRY(check_vec(d, flip_u, op, "flip_u", B));
        if (isnan(flip_p)) return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: flip_p is NaN", op);
    }
    d->saved = 0;
    TRY(dsc_reserve(d, B));
    d->batch = B;
    graf_tensor in0 = dsc_in(d, 0, d->base.in[0], B);
    if (flip_u) {
        graf_tensor fu = dsc_t1(d, d->flip_u, B);
        TRY(graf_axpby(d->ctx, 1.0, flip_u, 0.0, &fu, NULL));
        TRY(graf_image_hflip(d->ctx, x, &fu, flip_p, &in0, NULL));
    } else
        TRY(graf_axpby(d->ctx, 1.0, x, 0.0, &in0, NULL));
    graf_tensor sws = dsc_sn_ws(d);
    for (size_t s = 0; s < d->n_convs; ++s) {
        dsc_conv *c = &d->conv[s];
        graf_tensor w = dsc_weight(d, c, c->w), u = dsc_t1(d, c->u, c->cout), v = dsc_t1(d, c->v, c->cin * 16),
                    wsn = dsc_weight(d, c, c->w_sn), sig = dsc_t1(d, c->sigma, 1);
        if (train) TRY(graf_spectral_norm_forward_train(d->ctx, d->cfg.sn_eps, &w, &u, &v, &wsn, &sig, &sws, NULL));
        else TRY(graf_spectral_norm_forward_eval(d->ctx, &w, &u, &v, &wsn, &sig, &sws, NULL));
    }
    graf_tensor out = reshaped(logits, B, 1, 1, 1);
    TRY(dsc_pass_forward(d, &d->base, NULL, &out));
    d->flipped = flip_u != NULL;
    d->flip_p = flip_p;
    d->saved = 1;
    return GRAF_SUCCESS;
}

graf_status graf_discriminator_backward(graf_discriminator *d, const graf_tensor *d_logits, const graf_tensor *d_x)
{
    const char *op = "discriminator_backward";
    if (!d || !d_logits) return graf_fail(d ? d->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "%s: NULL argument", op);
    if (!d->saved)
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: no saved forward (call forward first; r1 consumes the saved state)", op);
    const size_t B = d->batch, K = d->cfg.imsize, nc = d->cfg.nc;
    TRY(check_vec(d, d_logits, op, "d_logits", B));
    if (d_x) TRY(check_vec(d, d_x, op, "d_x", B * nc * K * K));
    graf_tensor dy = reshaped(d_logits, B, 1, 1, 1);
    if (!d_x) return dsc_reverse(d, &d->base, &d->base, &dy, 1.0, NULL);
    graf_tensor dxv = reshaped(d_x, B, nc, K, K);
    if (!d->flipped) return dsc_reverse(d, &d->base, &d->base, &dy, 1.0, &dxv);
    graf_tensor tmp = dsc_in(d, 0, d->h[0], B), fu = dsc_t1(d, d->flip_u, B);
    TRY(dsc_reverse(d, &d->base, &d->base, &dy, 1.0, &tmp));
    return graf_image_hflip(d->ctx, &tmp, &fu, d->flip_p, &dxv, NULL); /* the flip is its own transpose */
}

size_t graf_discriminator_leaky_relu_count(const graf_discriminator *d) { return d ? d->n_convs - 1 : 0; }

graf_status graf_discriminator_leaky_relu_input(graf_discriminator *d, size_t n, graf_tensor *out, unsigned *seq_index)
{
    if (!d || !out) return graf_fail(d ? d->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "discriminator_leaky_relu_input: NULL");
    if (n + 1 >= d->n_convs)
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "discriminator_leaky_relu_input: n %zu not below %zu", n,
                         d->n_convs - 1);
    if (!d->batch) return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "discriminator_leaky_relu_input: no forward yet");
    *out = dsc_out(d, n, dsc_act(d, &d->base, n), d->batch);
    if (seq_index) *seq_index = d->conv[n].act_index;
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------------- the GAN loss */

graf_status graf_gan_loss(graf_context *ctx, const graf_tensor *logits, double target_value, double *loss,
                          const graf_tensor *d_logits)
{
    const char *op = "gan_loss";
    if (!ctx || !logits || !loss || !d_logits) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: NULL argument", op);
    TRY(graf_check_dense(ctx, logits, op, "logits"));
    TRY(graf_check_dense(ctx, d_logits, op, "d_logits"));
    const size_t B = graf_tensor_numel(logits), es = graf_dtype_size(logits->dtype);
    if (d_logits->dtype != logits->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: 'd_logits' dtype differs from 'logits'", op);
    if (B < 1 || graf_tensor_numel(d_logits) != B)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'logits' has %zu elements, 'd_logits' %zu (need equal, >= 1)",
                         op, B, graf_tensor_numel(d_logits));
    if (!isfinite(target_value))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: target_value %g must be finite", op, target_value);
    size_t scratch = graf_reduce_sum_scratch_elements(B);
    cl_int e;
    cl_mem buf = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, (B + scratch + 1) * es, NULL, &e);
    if (e != CL_SUCCESS) return graf_fail(ctx, (graf_status)e, "%s: allocating %zu elements", op, B + scratch + 1);
    graf_tensor y = graf_tensor_1d(buf, 0, logits->dtype, B), sc = graf_tensor_1d(buf, B * es, logits->dtype, scratch),
                sum = graf_tensor_1d(buf, (B + scratch) * es, logits->dtype, 1);
    graf_status st = graf_bce_with_logits_forward(ctx, logits, NULL, target_value, 1.0 / (double)B, &y, NULL);
    if (!st) st = graf_reduce_sum(ctx, &y, &sc, &sum, NULL);
    if (!st) st = graf_bce_with_logits_backward(ctx, logits, NULL, target_value, NULL, 1.0 / (double)B, d_logits, NULL);
    double v = 0;
    if (!st) {
        float f;
        e = clEnqueueReadBuffer(graf_context_queue(ctx), buf, CL_TRUE, sum.offset, es, es == 8 ? (void *)&v : (void *)&f,
                                0, NULL, NULL);
        if (e != CL_SUCCESS) st = graf_fail(ctx, (graf_status)e, "%s: reading the loss", op);
        else if (es == 4) v = f;
    }
    clReleaseMemObject(buf);
    if (!st) *loss = v;
    return st;
}
