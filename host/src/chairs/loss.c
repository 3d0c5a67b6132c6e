/* loss.c — the chairs generator's training loss (graf_cl/chairs.h): per-image
 * sum of squared RGB error plus λ × the mask loss, both batch means, from the
 * loss family's per-element kernels and one pairwise sum each. */
#include "chairs_internal.h"

#include <math.h>

graf_chairs_loss_config graf_chairs_loss_config_default(void)
{
    graf_chairs_loss_config c = {GRAF_CHAIRS_MASK_SQUARED, 0.1};
    return c;
}

static graf_status check(graf_chairs *n, const graf_tensor *t, const char *name, const graf_tensor *like)
{
    graf_status st = graf_check_dense(n->ctx, t, "chairs_loss", name);
    if (st) return st;
    const size_t S = n->cfg.size;
    if (t->dtype != n->cfg.dtype || t->ndim != 4 || t->shape[1] != 3 || t->shape[2] != S || t->shape[3] != S ||
        (like && t->shape[0] != like->shape[0]))
        return graf_fail(n->ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "chairs_loss: '%s' must be [B, 3, %zu, %zu] of the network's dtype, B as 'rgb'", name, S, S);
    return GRAF_SUCCESS;
}

graf_status graf_chairs_loss(graf_chairs *n, const graf_tensor *rgb, const graf_tensor *mask,
                             const graf_tensor *t_rgb, const graf_tensor *t_mask,
                             const graf_chairs_loss_config *cfg, graf_chairs_loss_value *value,
                             const graf_tensor *d_rgb, const graf_tensor *d_mask)
{
    if (!n || !rgb || !mask || !t_rgb || !t_mask || !cfg || !value)
        return graf_fail(n ? n->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "chairs_loss: NULL argument");
    graf_status st;
    if ((st = check(n, rgb, "rgb", NULL)) || (st = check(n, mask, "mask", rgb)) ||
        (st = check(n, t_rgb, "target_rgb", rgb)) || (st = check(n, t_mask, "target_mask", rgb)) ||
        (d_rgb && (st = check(n, d_rgb, "d_rgb", rgb))) || (d_mask && (st = check(n, d_mask, "d_mask", rgb))))
        return st;
    if (cfg->mask_loss != GRAF_CHAIRS_MASK_SQUARED && cfg->mask_loss != GRAF_CHAIRS_MASK_BCE)
        return graf_fail(n->ctx, GRAF_ERROR_INVALID_ARGUMENT, "chairs_loss: unknown mask loss %d", (int)cfg->mask_loss);
    if (!(isfinite(cfg->lambda) && cfg->lambda >= 0))
        return graf_fail(n->ctx, GRAF_ERROR_INVALID_ARGUMENT, "chairs_loss: lambda must be finite and >= 0, got %g",
                         cfg->lambda);
    const size_t B = rgb->shape[0];
    if (B == 0) return graf_fail(n->ctx, GRAF_ERROR_SHAPE_MISMATCH, "chairs_loss: the batch is empty");
    if ((st = ch_reserve(n, B))) return st;
    const size_t count = graf_tensor_numel(rgb);
    graf_tensor terms = ch_vec(n, n->loss_tmp, 0, count);
    terms.ndim = 4;
    for (int d = 0; d < 4; ++d) terms.shape[d] = rgb->shape[d];
    graf_tensor scratch = ch_vec(n, n->scratch, 0, n->scratch_elems);
    graf_tensor sum_rgb = ch_vec(n, n->loss_sum, 0, 1), sum_mask = ch_vec(n, n->loss_sum, 1, 1);
    const double inv_b = 1.0 / (double)B;
    const int bce = cfg->mask_loss == GRAF_CHAIRS_MASK_BCE;

    st = graf_mse_forward(n->ctx, rgb, t_rgb, 0.0, inv_b, &terms, NULL);
    if (!st) st = graf_reduce_sum(n->ctx, &terms, &scratch, &sum_rgb, NULL);
    if (!st) st = bce ? graf_bce_with_logits_forward(n->ctx, mask, t_mask, 0.0, inv_b, &terms, NULL)
                      : graf_mse_forward(n->ctx, mask, t_mask, 0.0, inv_b, &terms, NULL);
    if (!st) st = graf_reduce_sum(n->ctx, &terms, &scratch, &sum_mask, NULL);
    if (!st && d_rgb) st = graf_mse_backward(n->ctx, rgb, t_rgb, 0.0, NULL, inv_b, d_rgb, NULL);
    if (!st && d_mask)
        st = bce ? graf_bce_with_logits_backward(n->ctx, mask, t_mask, 0.0, NULL, cfg->lambda * inv_b, d_mask, NULL)
                 : graf_mse_backward(n->ctx, mask, t_mask, 0.0, NULL, cfg->lambda * inv_b, d_mask, NULL);
    if (st) return st;
    double sums[2];
    if (n->cfg.dtype == GRAF_DTYPE_FLOAT64) {
        cl_int e = clEnqueueReadBuffer(graf_context_queue(n->ctx), n->loss_sum, CL_TRUE, 0, 2 * sizeof(double),
                                       sums, 0, NULL, NULL);
        if (e) return graf_fail(n->ctx, (graf_status)e, "chairs_loss: reading the loss");
    } else {
        float f[2];
        cl_int e = clEnqueueReadBuffer(graf_context_queue(n->ctx), n->loss_sum, CL_TRUE, 0, sizeof f, f, 0,
                                       NULL, NULL);
        if (e) return graf_fail(n->ctx, (graf_status)e, "chairs_loss: reading the loss");
        sums[0] = f[0];
        sums[1] = f[1];
    }
    value->rgb = sums[0];
    value->mask = sums[1];
    value->total = sums[0] + cfg->lambda * sums[1];
    if (!isfinite(value->total))
        return graf_fail(n->ctx, GRAF_ERROR_NUMERIC, "chairs_loss: the loss is not finite (rgb %g, mask %g)",
                         value->rgb, value->mask);
    return GRAF_SUCCESS;
}
