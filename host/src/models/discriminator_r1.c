/* discriminator_r1.c — R1 (graf.md §5) and its parameter gradient, exact
 * (forward over reverse) or by central differences, on the saved forward.
 *
 * S = Σ_b D(x_b), g = ∂S/∂x, R = c·Σ g², c = γ/N, so ∂R/∂θ = 2c·∇θ Ṡ with
 * Ṡ = <∇x S, g> the tangent of S along ẋ = g. Everything runs in the
 * network's input space (after the flip): R and ∂R/∂θ do not change when
 * g is mirrored with x. */
#include "discriminator_internal.h"

#include <math.h>
#include <stdlib.h>

#define TRY(expr)                                                                                                      \
    do {                                                                                                               \
        graf_status st_ = (expr);                                                                                      \
        if (st_) return st_;                                                                                           \
    } while (0)

/* Exact: a tangent forward along g (conv and LeakyReLU are linear in the
 * tangent: the same kernels; instance norm's Jacobian is symmetric, so its
 * JVP is its backward kernel), then one reverse pass of Ṡ carrying the
 * tangent's adjoint `at` and the primal's adjoint `ap` (zero above the last
 * instance norm, the only layer with a second-order term: W/σ does not
 * depend on x and LeakyReLU'' = 0). aux holds the tangents. */
static graf_status r1_exact(graf_discriminator *d, double c)
{
    const size_t B = d->batch, L = d->n_convs - 1;
    const dsc_pass *p = &d->base, *t = &d->aux;
    graf_tensor ws = dsc_ws(d);
    graf_tensor g0 = dsc_in(d, 0, d->h[0], B), t0 = dsc_in(d, 0, t->in[0], B);
    TRY(graf_axpby(d->ctx, 1.0, &g0, 0.0, &t0, NULL));
    for (size_t s = 0; s < L; ++s) {
        const dsc_conv *q = &d->conv[s];
        graf_conv2d_params prm = dsc_params(q);
        graf_tensor x = dsc_in(d, s, t->in[s], B), w = dsc_weight(d, q, q->w_sn), y = dsc_out(d, s, t->pre[s], B);
        TRY(graf_conv2d_forward(d->ctx, &x, &w, NULL, &y, &prm, &ws, NULL));
        if (q->has_norm) {
            graf_tensor px = dsc_out(d, s, p->pre[s], B), mu = dsc_t1(d, p->mean[s], B * q->cout),
                        rs = dsc_t1(d, p->rstd[s], B * q->cout), yn = dsc_out(d, s, t->normed[s], B);
            TRY(graf_instance_norm_backward(d->ctx, &px, &mu, &rs, &y, &yn, NULL));
        }
        graf_tensor m = dsc_out(d, s, dsc_act(d, p, s), B), ta = dsc_out(d, s, dsc_act(d, t, s), B),
                    h = dsc_in(d, s + 1, t->in[s + 1], B);
        TRY(graf_leaky_relu_backward(d->ctx, d->cfg.slope, &m, &ta, &h, NULL));
    }
    /* reverse: at in g[ka], ap in h[kp] (ping-pong within each pair) */
    graf_tensor at = dsc_t4(d, d->ones, B, 1, 1, 1), ap;
    int have_ap = 0, ka = 0, kp = 0;
    for (size_t s = L + 1; s-- > 0;) {
        const dsc_conv *q = &d->conv[s];
        graf_conv2d_params prm = dsc_params(q);
        if (s < L) { /* at, ap are at the output of conv s's LeakyReLU */
            graf_tensor m = dsc_out(d, s, dsc_act(d, p, s), B), at1 = dsc_out(d, s, d->g[ka], B);
            TRY(graf_leaky_relu_backward(d->ctx, d->cfg.slope, &m, &at, &at1, NULL));
            ka ^= 1, at = at1;
            if (have_ap) {
                graf_tensor ap1 = dsc_out(d, s, d->h[kp], B);
                TRY(graf_leaky_relu_backward(d->ctx, d->cfg.slope, &m, &ap, &ap1, NULL));
                kp ^= 1, ap = ap1;
            }
            if (q->has_norm) {
                graf_tensor px = dsc_out(d, s, p->pre[s], B), mu = dsc_t1(d, p->mean[s], B * q->cout),
                            rs = dsc_t1(d, p->rstd[s], B * q->cout), xh = dsc_out(d, s, p->normed[s], B),
                            hd = dsc_out(d, s, t->pre[s], B), yd = dsc_out(d, s, t->normed[s], B);
                graf_tensor at2 = dsc_out(d, s, d->g[ka], B), ap2 = dsc_out(d, s, d->h[kp], B);
                TRY(graf_instance_norm_backward(d->ctx, &px, &mu, &rs, &at, &at2, NULL));
                if (have_ap) TRY(graf_instance_norm_backward(d->ctx, &px, &mu, &rs, &ap, &ap2, NULL));
                TRY(graf_instance_norm_second_order(d->ctx, &xh, &rs, &hd, &yd, &at, &at2, have_ap, &ap2, NULL));
                ka ^= 1, kp ^= 1, at = at2, ap = ap2, have_ap = 1;
            }
        }
        graf_tensor t0w = dsc_weight(d, q, d->wtmp[0]), t1w = dsc_weight(d, q, d->wtmp[1]);
        graf_tensor xt = dsc_in(d, s, t->in[s], B);
        TRY(graf_conv2d_backward_weight(d->ctx, &xt, &at, &t0w, NULL, &prm, &ws, NULL));
        if (have_ap) {
            graf_tensor xp = dsc_in(d, s, p->in[s], B);
            TRY(graf_conv2d_backward_weight(d->ctx, &xp, &ap, &t1w, NULL, &prm, &ws, NULL));
            TRY(graf_axpby(d->ctx, 1.0, &t1w, 1.0, &t0w, NULL));
        }
        TRY(dsc_add_weight_grad(d, s, 2.0 * c));
        if (s == 0) break;
        graf_tensor w = dsc_weight(d, q, q->w_sn), at1 = dsc_in(d, s, d->g[ka], B);
        TRY(graf_conv2d_backward_input(d->ctx, &at, &w, &at1, &prm, &ws, NULL));
        ka ^= 1, at = at1;
        if (have_ap) {
            graf_tensor ap1 = dsc_in(d, s, d->h[kp], B);
            TRY(graf_conv2d_backward_input(d->ctx, &ap, &w, &ap1, &prm, &ws, NULL));
            kp ^= 1, ap = ap1;
        }
    }
    return GRAF_SUCCESS;
}

/* Central differences along g with the base pass's LeakyReLU masks:
 * ∂R/∂θ ≈ (c/ε)[∇θS(x+εg) − ∇θS(x−εg)], ε = step / max|g|. The shifted
 * passes live in aux; g stays in h[0] (the reverse pass uses only g[]). */
static graf_status r1_fd(graf_discriminator *d, double c, double eps)
{
    const size_t B = d->batch, L = d->n_convs - 1;
    graf_tensor g1 = dsc_in(d, 0, d->h[0], B);
    graf_tensor x0 = dsc_in(d, 0, d->base.in[0], B), xs = dsc_in(d, 0, d->aux.in[0], B);
    graf_tensor logits = dsc_out(d, L, d->aux.pre[L], B), ones = dsc_t4(d, d->ones, B, 1, 1, 1);
    for (int sign = 1; sign >= -1; sign -= 2) {
        TRY(graf_axpby(d->ctx, 1.0, &x0, 0.0, &xs, NULL));
        TRY(graf_axpby(d->ctx, sign * eps, &g1, 1.0, &xs, NULL));
        TRY(dsc_pass_forward(d, &d->aux, &d->base, &logits));
        TRY(dsc_reverse(d, &d->aux, &d->base, &ones, sign * c / eps, NULL));
    }
    return GRAF_SUCCESS;
}

graf_status graf_discriminator_r1(graf_discriminator *d, double gamma, graf_r1_normalisation normalisation,
                                  graf_r1_method method, double fd_step, double *value)
{
    const char *op = "discriminator_r1";
    if (!d || !value) return graf_fail(d ? d->ctx : NULL, GRAF_ERROR_NULL_HANDLE, "%s: NULL argument", op);
    if (!d->saved)
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: no saved forward (forward the real batch first; r1 consumes the saved state)", op);
    if (!(gamma >= 0) || !isfinite(gamma))
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: gamma %g must be >= 0 and finite", op, gamma);
    if (normalisation != GRAF_R1_PER_PIXEL && normalisation != GRAF_R1_PER_IMAGE)
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: normalisation %d is neither per pixel (0) nor per image (1)",
                         op, (int)normalisation);
    if (method != GRAF_R1_EXACT && method != GRAF_R1_FINITE_DIFFERENCE)
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: method %d is neither exact (0) nor finite difference (1)", op,
                         (int)method);
    if (!(fd_step >= 0) || !isfinite(fd_step))
        return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: fd_step %g must be >= 0 and finite (0: default)", op, fd_step);
    if (fd_step == 0) fd_step = d->cfg.dtype == GRAF_DTYPE_FLOAT64 ? 1e-4 : 5e-3;
    const size_t B = d->batch, K = d->cfg.imsize, n = B * d->cfg.nc * K * K;
    const double c = gamma / (double)(normalisation == GRAF_R1_PER_PIXEL ? B * K * K : B);
    d->saved = 0; /* consumed, whatever happens below */

    /* g = ∂S/∂x (network space) into h[0]; R and max|g| on the host */
    graf_tensor g0 = dsc_in(d, 0, d->h[0], B), ones = dsc_t4(d, d->ones, B, 1, 1, 1);
    TRY(dsc_reverse(d, &d->base, &d->base, &ones, 0.0, &g0));
    void *host = malloc(n * d->esize);
    if (!host) return graf_fail(d->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s", op);
    cl_int e = clEnqueueReadBuffer(graf_context_queue(d->ctx), d->h[0], CL_TRUE, 0, n * d->esize, host, 0, NULL, NULL);
    double sum = 0, gmax = 0;
    for (size_t i = 0; i < n && e == CL_SUCCESS; ++i) {
        double v = d->cfg.dtype == GRAF_DTYPE_FLOAT64 ? ((double *)host)[i] : ((float *)host)[i];
        sum += v * v;
        if (fabs(v) > gmax) gmax = fabs(v);
    }
    free(host);
    if (e != CL_SUCCESS) return graf_fail(d->ctx, (graf_status)e, "%s: reading the input gradient", op);
    if (!isfinite(sum)) return graf_fail(d->ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: the input gradient is not finite", op);
    *value = c * sum;
    if (gmax == 0.0 || c == 0.0) return GRAF_SUCCESS; /* R = 0 (or γ = 0): no gradient */
    graf_status st = method == GRAF_R1_EXACT ? r1_exact(d, c) : r1_fd(d, c, fd_step / gmax);
    if (!st) st = graf_context_finish(d->ctx);
    return st;
}
