/* forward.c — the chairs generator's forward and backward passes: FC layers
 * through graf_linear_* (bias and ReLU in the GEMM's epilogue, the
 * concatenation as column slices of one [B, 1536] buffer, fc5's output read
 * as [B, C, 8, 8] in place), up-convolutions through
 * graf_conv_transpose2d_* (bias in the epilogue) and an in-place ReLU. */
#include "chairs_internal.h"

#include <stdio.h>
#include <string.h>

static graf_status check_input(graf_chairs *n, const graf_tensor *t, const char *name, int ndim,
                               const size_t *shape)
{
    graf_status st = graf_check_dense(n->ctx, t, "chairs", name);
    if (st) return st;
    if (t->dtype != n->cfg.dtype)
        return graf_fail(n->ctx, GRAF_ERROR_DTYPE_MISMATCH, "chairs: '%s' is not of the network's dtype", name);
    int ok = t->ndim == ndim;
    for (int d = 0; ok && d < ndim; ++d) ok = t->shape[d] == shape[d];
    if (!ok) {
        char want[96] = "";
        for (int d = 0; d < ndim; ++d)
            snprintf(want + strlen(want), sizeof want - strlen(want), "%s%zu", d ? ", " : "", shape[d]);
        return graf_fail(n->ctx, GRAF_ERROR_SHAPE_MISMATCH, "chairs: '%s' must be [%s]", name, want);
    }
    return GRAF_SUCCESS;
}

/* Checks an output-shaped tensor [B, 3, S, S]. */
static graf_status check_image(graf_chairs *n, const graf_tensor *t, const char *name, size_t B)
{
    const size_t S = n->cfg.size, shape[4] = {B, 3, S, S};
    return check_input(n, t, name, 4, shape);
}

static graf_status copy_in(graf_chairs *n, const graf_tensor *t, cl_mem dst)
{
    const size_t bytes = graf_tensor_numel(t) * n->esize;
    if (!bytes) return GRAF_SUCCESS;
    cl_int e = clEnqueueCopyBuffer(graf_context_queue(n->ctx), t->buffer, dst, t->offset, 0, bytes, 0, NULL, NULL);
    return e ? graf_fail(n->ctx, (graf_status)e, "chairs: copying an input") : GRAF_SUCCESS;
}

/* y = ReLU(x·Wᵀ + b) for FC layer i. */
static graf_status fc_forward(graf_chairs *n, size_t i, const graf_tensor *x, const graf_tensor *y)
{
    const ch_fc *f = &n->fc[i];
    graf_tensor wt = ch_mat(n, f->wt, 0, f->in, f->out, f->out);
    graf_tensor b = ch_param_tensor(n, f->b, n->values);
    return graf_linear_forward(n->ctx, x, &wt, &b, NULL, 0, GRAF_LINEAR_RELU, y, NULL, NULL);
}

/* Up-conv l of stream s: input act[l], output y (pre-activation unless relu). */
static graf_tensor up_in(graf_chairs *n, const ch_stream *s, size_t l, cl_mem b, size_t B)
{
    const ch_up *u = &s->up[l];
    return ch_img(n, b, B, u->cin, u->in_side);
}

graf_status graf_chairs_forward(graf_chairs *n, const graf_tensor *class_in, const graf_tensor *view,
                                const graf_tensor *theta, const graf_tensor *rgb, const graf_tensor *mask)
{
    if (!n || !class_in || !view || !theta || !rgb || !mask)
        return graf_fail(n ? n->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_forward: NULL argument");
    graf_status st = graf_check_dense(n->ctx, class_in, "chairs", "class");
    if (st) return st;
    if (class_in->ndim != 2)
        return graf_fail(n->ctx, GRAF_ERROR_SHAPE_MISMATCH, "chairs: 'class' must be [B, %u]", n->cfg.classes);
    const size_t B = class_in->shape[0];
    const size_t cs[2] = {B, n->cfg.classes}, vs[2] = {B, GRAF_CHAIRS_VIEW_DIM},
                 ts[2] = {B, GRAF_CHAIRS_THETA_DIM};
    if ((st = check_input(n, class_in, "class", 2, cs)) || (st = check_input(n, view, "view", 2, vs)) ||
        (st = check_input(n, theta, "theta", 2, ts)) || (st = check_image(n, rgb, "rgb", B)) ||
        (st = check_image(n, mask, "mask", B)))
        return st;
    if (B == 0) return graf_fail(n->ctx, GRAF_ERROR_SHAPE_MISMATCH, "chairs: the batch is empty");
    if ((st = ch_reserve(n, B)) || (st = ch_refresh_wt(n))) return st;
    n->saved = 0;
    if ((st = copy_in(n, class_in, n->in_class)) || (st = copy_in(n, view, n->in_view)) ||
        (st = copy_in(n, theta, n->in_theta)))
        return st;

    /* Trunk: three input branches into column slices of the concatenation. */
    const cl_mem ins[3] = {n->in_class, n->in_view, n->in_theta};
    for (size_t i = 0; i < 3 && !st; ++i) {
        graf_tensor x = ch_mat(n, ins[i], 0, B, n->fc[2 * i].in, n->fc[2 * i].in);
        graf_tensor h1 = ch_mat(n, n->h1[i], 0, B, CH_HIDDEN, CH_HIDDEN);
        graf_tensor slice = ch_mat(n, n->cat, i * CH_HIDDEN, B, CH_HIDDEN, CH_CAT);
        st = fc_forward(n, 2 * i, &x, &h1);
        if (!st) st = fc_forward(n, 2 * i + 1, &h1, &slice);
    }
    graf_tensor cat = ch_mat(n, n->cat, 0, B, CH_CAT, CH_CAT);
    graf_tensor h3 = ch_mat(n, n->h3, 0, B, CH_TRUNK, CH_TRUNK);
    graf_tensor h4 = ch_mat(n, n->h4, 0, B, CH_TRUNK, CH_TRUNK);
    if (!st) st = fc_forward(n, FC3, &cat, &h3);
    if (!st) st = fc_forward(n, FC4, &h3, &h4);

    /* Streams: fc5 → [B, C, 8, 8] → up-convs. */
    const graf_conv_transpose2d_params p = ch_up_params();
    graf_tensor ws = ch_vec(n, n->ws, 0, n->ws_elems);
    for (int s = 0; s < 2 && !st; ++s) {
        ch_stream *str = &n->stream[s];
        graf_tensor f5 = ch_mat(n, str->act[0], 0, B, n->fc[str->fc].out, n->fc[str->fc].out);
        st = fc_forward(n, str->fc, &h4, &f5);
        for (size_t l = 0; l < str->n_up && !st; ++l) {
            const ch_up *u = &str->up[l];
            graf_tensor x = up_in(n, str, l, str->act[l], B);
            graf_tensor y = l + 1 < str->n_up ? up_in(n, str, l + 1, str->act[l + 1], B) : *(s ? mask : rgb);
            graf_tensor w = ch_param_tensor(n, u->w, n->values), b = ch_param_tensor(n, u->b, n->values);
            st = graf_conv_transpose2d_forward(n->ctx, &x, &w, &b, &y, &p, &ws, NULL);
            if (!st && u->relu) st = graf_relu_forward(n->ctx, &y, &y, NULL);
        }
    }
    if (st) return st;
    n->batch = B;
    n->saved = 1;
    return GRAF_SUCCESS;
}

/* Gradients of FC layer i from G = dy (already masked by its ReLU):
 * dW = Gᵀ·x, db = ΣG; and, when dx is given, dx = 1[x > 0] ⊙ (G·W)
 * (x is itself a ReLU output), accumulated into dx when accumulate. */
static graf_status fc_backward(graf_chairs *n, size_t i, const graf_tensor *x, const graf_tensor *dy,
                               const graf_tensor *dx, int accumulate)
{
    const ch_fc *f = &n->fc[i];
    graf_tensor dw = ch_mat(n, n->grads, n->param[f->w].offset, f->out, f->in, f->in);
    graf_tensor db = ch_param_tensor(n, f->b, n->grads);
    graf_tensor scratch = ch_vec(n, n->scratch, 0, n->scratch_elems);
    graf_status st = graf_linear_backward_weight(n->ctx, x, dy, NULL, 0, &dw, &db, NULL, 0, &scratch, NULL, NULL);
    if (st || !dx) return st;
    graf_tensor w = ch_mat(n, n->values, n->param[f->w].offset, f->out, f->in, f->in);
    return graf_linear_backward_input(n->ctx, dy, NULL, &w, x, accumulate ? GRAF_LINEAR_ACCUMULATE : 0, dx,
                                      NULL, NULL);
}

graf_status graf_chairs_backward(graf_chairs *n, const graf_tensor *d_rgb, const graf_tensor *d_mask)
{
    if (!n || !d_rgb || !d_mask) return graf_fail(n ? n->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_backward: NULL argument");
    if (!n->saved) return graf_fail(n->ctx, GRAF_ERROR_INVALID_ARGUMENT, "chairs_backward: no forward to differentiate");
    const size_t B = n->batch;
    graf_status st;
    if ((st = check_image(n, d_rgb, "d_rgb", B)) || (st = check_image(n, d_mask, "d_mask", B))) return st;
    const graf_conv_transpose2d_params p = ch_up_params();
    graf_tensor ws = ch_vec(n, n->ws, 0, n->ws_elems);
    graf_tensor h3 = ch_mat(n, n->h3, 0, B, CH_TRUNK, CH_TRUNK);
    graf_tensor h4 = ch_mat(n, n->h4, 0, B, CH_TRUNK, CH_TRUNK);
    graf_tensor d_h4 = ch_mat(n, n->d_h4, 0, B, CH_TRUNK, CH_TRUNK);

    for (int s = 0; s < 2 && !st; ++s) {
        ch_stream *str = &n->stream[s];
        graf_tensor d = *(s ? d_mask : d_rgb);
        for (size_t k = str->n_up; k-- > 0 && !st;) {
            const ch_up *u = &str->up[k];
            graf_tensor x = up_in(n, str, k, str->act[k], B);
            graf_tensor dx = up_in(n, str, k, ((str->n_up - 1 - k) % 2) ? n->d_b : n->d_a, B);
            graf_tensor w = ch_param_tensor(n, u->w, n->values);
            graf_tensor dw = ch_param_tensor(n, u->w, n->grads), db = ch_param_tensor(n, u->b, n->grads);
            st = graf_conv_transpose2d_backward_weight(n->ctx, &x, &d, &dw, &db, &p, &ws, NULL);
            if (!st) st = graf_conv_transpose2d_backward_input(n->ctx, &d, &w, &dx, &p, &ws, NULL);
            /* x is a ReLU output (fc5's for k = 0): 1[x > 0] is its ReLU's mask. */
            if (!st) st = graf_relu_backward(n->ctx, &x, &dx, &dx, NULL);
            d = dx;
        }
        const size_t F5 = n->fc[str->fc].out;
        graf_tensor g5 = ch_mat(n, d.buffer, 0, B, F5, F5);
        if (!st) st = fc_backward(n, str->fc, &h4, &g5, &d_h4, s == 1);
    }
    graf_tensor cat = ch_mat(n, n->cat, 0, B, CH_CAT, CH_CAT);
    graf_tensor d_h3 = ch_mat(n, n->d_h3, 0, B, CH_TRUNK, CH_TRUNK);
    graf_tensor d_cat = ch_mat(n, n->d_cat, 0, B, CH_CAT, CH_CAT);
    if (!st) st = fc_backward(n, FC4, &h3, &d_h4, &d_h3, 0);
    if (!st) st = fc_backward(n, FC3, &cat, &d_h3, &d_cat, 0);
    const cl_mem ins[3] = {n->in_class, n->in_view, n->in_theta};
    for (size_t i = 0; i < 3 && !st; ++i) {
        graf_tensor h1 = ch_mat(n, n->h1[i], 0, B, CH_HIDDEN, CH_HIDDEN);
        graf_tensor slice = ch_mat(n, n->d_cat, i * CH_HIDDEN, B, CH_HIDDEN, CH_CAT);
        graf_tensor d_h1 = ch_mat(n, n->d_h1, 0, B, CH_HIDDEN, CH_HIDDEN);
        graf_tensor x = ch_mat(n, ins[i], 0, B, n->fc[2 * i].in, n->fc[2 * i].in);
        st = fc_backward(n, 2 * i + 1, &h1, &slice, &d_h1, 0);
        if (!st) st = fc_backward(n, 2 * i, &x, &d_h1, NULL, 0);
    }
    return st;
}

size_t graf_chairs_activation_count(const graf_chairs *n)
{
    return n ? 6 + 1 + n->stream[0].n_up - 1 + 1 + n->stream[1].n_up - 1 : 0;
}

graf_status graf_chairs_activation(graf_chairs *n, size_t index, const char **name, graf_tensor *out)
{
    static const char *trunk[6] = {"fc1_class", "fc1_view", "fc1_theta", "fc2", "fc3", "fc4"};
    if (!n || !out) return graf_fail(n ? n->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_activation: NULL argument");
    if (!n->saved) return graf_fail(n->ctx, GRAF_ERROR_INVALID_ARGUMENT, "chairs_activation: no forward yet");
    if (index >= graf_chairs_activation_count(n))
        return graf_fail(n->ctx, GRAF_ERROR_INVALID_ARGUMENT, "chairs_activation: index %zu out of range", index);
    const size_t B = n->batch;
    if (index < 6) {
        const cl_mem bufs[6] = {n->h1[0], n->h1[1], n->h1[2], n->cat, n->h3, n->h4};
        const size_t cols[6] = {CH_HIDDEN, CH_HIDDEN, CH_HIDDEN, CH_CAT, CH_TRUNK, CH_TRUNK};
        *out = ch_mat(n, bufs[index], 0, B, cols[index], cols[index]);
        if (name) *name = trunk[index];
        return GRAF_SUCCESS;
    }
    index -= 6;
    for (int s = 0; s < 2; ++s) {
        ch_stream *str = &n->stream[s];
        if (index < str->n_up) {
            if (index == 0) {
                *out = ch_mat(n, str->act[0], 0, B, n->fc[str->fc].out, n->fc[str->fc].out);
                if (name) *name = n->fc[str->fc].name;
            } else {
                *out = up_in(n, str, index, str->act[index], B);
                if (name) *name = str->up[index - 1].name;
            }
            return GRAF_SUCCESS;
        }
        index -= str->n_up;
    }
    return GRAF_ERROR_INVALID_ARGUMENT;
}
