/* spectral_norm.c — host wrappers of kernels/spectral_norm.cl (pygraf_cl/spectral_norm.py
 * mirrors this). */
#include "../internal.h"

#define SN_WG 8u /* local size of the parallel kernels */
#define SN_DEFAULT_EPS 1e-12 /* torch.nn.utils.spectral_norm's */

typedef struct sn_call {
    graf_context *ctx;
    graf_build_options o;
    cl_kernel k;
    const char *name;
    cl_uint i;
    graf_status st;
} sn_call;

static void sn_begin(sn_call *c, const char *name)
{
    c->name = name, c->i = 0;
    if (!c->st) c->st = graf_get_kernel(c->ctx, "spectral_norm", &c->o, name, &c->k);
}

static void sn_u(sn_call *c, size_t v)
{
    cl_uint x = (cl_uint)v;
    if (!c->st) c->st = graf_set_arg(c->ctx, c->k, c->name, c->i++, sizeof x, &x);
}

static void sn_real(sn_call *c, double v)
{
    if (c->st) return;
    if (c->o.dtype == GRAF_DTYPE_FLOAT64) c->st = graf_set_arg(c->ctx, c->k, c->name, c->i++, sizeof v, &v);
    else {
        cl_float f = (cl_float)v;
        c->st = graf_set_arg(c->ctx, c->k, c->name, c->i++, sizeof f, &f);
    }
}

static void sn_t(sn_call *c, const graf_tensor *t)
{
    cl_ulong off = graf_tensor_elem_offset(t);
    if (!c->st) c->st = graf_set_arg(c->ctx, c->k, c->name, c->i++, sizeof(cl_mem), &t->buffer);
    if (!c->st) c->st = graf_set_arg(c->ctx, c->k, c->name, c->i++, sizeof off, &off);
}

static void sn_launch(sn_call *c, size_t items, size_t local, cl_event *ev)
{
    if (c->st) return;
    size_t global = graf_round_up(items, local);
    c->st = graf_enqueue(c->ctx, c->k, c->name, 1, &global, &local, ev);
}

/* items0 x items1 work-items, work-groups of local x 1. */
static void sn_launch2(sn_call *c, size_t items0, size_t items1, size_t local, cl_event *ev)
{
    if (c->st) return;
    size_t global[2] = {graf_round_up(items0, local), items1}, loc[2] = {local, 1};
    c->st = graf_enqueue(c->ctx, c->k, c->name, 2, global, loc, ev);
}

static size_t sn_vw(graf_dtype dt) { return dt == GRAF_DTYPE_FLOAT64 ? 8 : 16; }

static graf_status check(graf_context *ctx, const char *op, const graf_tensor *t, const char *name,
                         graf_dtype dtype, size_t numel, int at_least)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from w's",
                         op, name);
    size_t n = graf_tensor_numel(t);
    if (at_least ? n < numel : n != numel)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor '%s' has %zu elements, %s %zu",
                         op, name, n, at_least ? "needs at least" : "expected", numel);
    return GRAF_SUCCESS;
}

/* rows = shape[0], cols = numel / rows, from a validated dense w. */
static graf_status matrix_of(graf_context *ctx, const char *op, const graf_tensor *w, size_t *rows,
                             size_t *cols)
{
    graf_status st = graf_tensor_validate(ctx, w, "w");
    if (st) return st;
    if (!graf_tensor_is_contiguous(w))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor 'w' must be dense", op);
    size_t n = graf_tensor_numel(w);
    if (w->ndim < 1 || !n)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: w must be non-empty [Cout][...]", op);
    if (n > 0xffffffffu)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: w exceeds 2^32 elements", op);
    *rows = w->shape[0];
    *cols = n / *rows;
    return GRAF_SUCCESS;
}

static graf_status forward(graf_context *ctx, const char *op, int update, double eps,
                           const graf_tensor *w, const graf_tensor *u, const graf_tensor *v,
                           const graf_tensor *w_sn, const graf_tensor *sigma,
                           const graf_tensor *ws, cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    size_t rows, cols;
    graf_status st = matrix_of(ctx, op, w, &rows, &cols);
    if (st) return st;
    graf_dtype dt = w->dtype;
    const char *un = update ? "u_inout" : "u", *vn = update ? "v_inout" : "v";
    if ((st = check(ctx, op, u, un, dt, rows, 0)) || (st = check(ctx, op, v, vn, dt, cols, 0)) ||
        (st = check(ctx, op, w_sn, "w_sn", dt, rows * cols, 0)) ||
        (st = check(ctx, op, sigma, "sigma", dt, 1, 0)) ||
        (st = check(ctx, op, ws, "workspace", dt, rows, 1)))
        return st;
    if (!(eps > 0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: eps must be > 0, got %g", op, eps);

    sn_call c = {ctx, graf_build_options_default(), NULL, NULL, 0, GRAF_SUCCESS};
    c.o.dtype = dt;
    c.o.wg_x = SN_WG;
    size_t vw = sn_vw(dt);
    if (update) {
        sn_begin(&c, "spectral_norm_wt_u"); /* t = W^T u, written over v */
        sn_u(&c, rows), sn_u(&c, cols), sn_t(&c, w), sn_t(&c, u), sn_t(&c, v);
        sn_launch(&c, (cols + vw - 1) / vw, SN_WG, NULL);
        sn_begin(&c, "spectral_norm_normalize");
        sn_u(&c, cols), sn_real(&c, eps), sn_t(&c, v);
        sn_launch(&c, 1, 1, NULL);
    }
    sn_begin(&c, "spectral_norm_w_v"); /* s = W v into the workspace */
    sn_u(&c, rows), sn_u(&c, cols), sn_t(&c, w), sn_t(&c, v), sn_t(&c, ws);
    sn_launch(&c, rows, SN_WG, NULL);
    sn_begin(&c, "spectral_norm_sigma");
    sn_u(&c, rows), sn_real(&c, eps), sn_u(&c, update != 0), sn_t(&c, ws), sn_t(&c, u),
        sn_t(&c, sigma);
    sn_launch(&c, 1, 1, NULL);
    sn_begin(&c, "spectral_norm_scale"); /* vw elements per work-item */
    sn_u(&c, rows * cols), sn_t(&c, w), sn_t(&c, sigma), sn_t(&c, w_sn);
    sn_launch(&c, (rows * cols + vw - 1) / vw, SN_WG, ev);
    return c.st;
}

graf_status graf_spectral_norm_forward_train(graf_context *ctx, double eps, const graf_tensor *w,
                                             const graf_tensor *u_inout,
                                             const graf_tensor *v_inout, const graf_tensor *w_sn,
                                             const graf_tensor *sigma,
                                             const graf_tensor *workspace, cl_event *ev)
{
    return forward(ctx, "spectral_norm_forward_train", 1, eps, w, u_inout, v_inout, w_sn, sigma,
                   workspace, ev);
}

graf_status graf_spectral_norm_forward_eval(graf_context *ctx, const graf_tensor *w,
                                            const graf_tensor *u, const graf_tensor *v,
                                            const graf_tensor *w_sn, const graf_tensor *sigma,
                                            const graf_tensor *workspace, cl_event *ev)
{
    return forward(ctx, "spectral_norm_forward_eval", 0, SN_DEFAULT_EPS, w, u, v, w_sn, sigma,
                   workspace, ev);
}

graf_status graf_spectral_norm_backward(graf_context *ctx, const graf_tensor *w,
                                        const graf_tensor *u, const graf_tensor *v,
                                        const graf_tensor *sigma, const graf_tensor *dw_sn,
                                        const graf_tensor *dw, const graf_tensor *ws, cl_event *ev)
{
    const char *op = "spectral_norm_backward";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    size_t rows, cols;
    graf_status st = matrix_of(ctx, op, w, &rows, &cols);
    if (st) return st;
    graf_dtype dt = w->dtype;
    if ((st = check(ctx, op, u, "u", dt, rows, 0)) || (st = check(ctx, op, v, "v", dt, cols, 0)) ||
        (st = check(ctx, op, sigma, "sigma", dt, 1, 0)) ||
        (st = check(ctx, op, dw_sn, "dw_sn", dt, rows * cols, 0)) ||
        (st = check(ctx, op, dw, "dw", dt, rows * cols, 0)) ||
        (st = check(ctx, op, ws, "workspace", dt, rows + 1, 1)))
        return st;
    sn_call c = {ctx, graf_build_options_default(), NULL, NULL, 0, GRAF_SUCCESS};
    c.o.dtype = dt;
    c.o.wg_x = SN_WG;
    sn_begin(&c, "spectral_norm_row_dot"); /* r_i = <G_i, W_i> */
    sn_u(&c, rows), sn_u(&c, cols), sn_t(&c, dw_sn), sn_t(&c, w), sn_t(&c, ws);
    sn_launch(&c, rows, SN_WG, NULL);
    sn_begin(&c, "spectral_norm_coefficient"); /* ws[rows] = sum(r) / sigma^2 */
    sn_u(&c, rows), sn_t(&c, ws), sn_t(&c, sigma);
    sn_launch(&c, 1, 1, NULL);
    sn_begin(&c, "spectral_norm_backward_apply"); /* vw columns of one row per work-item */
    sn_u(&c, rows), sn_u(&c, cols), sn_t(&c, dw_sn), sn_t(&c, u), sn_t(&c, v), sn_t(&c, sigma),
        sn_t(&c, ws), sn_t(&c, dw);
    sn_launch2(&c, (cols + sn_vw(dt) - 1) / sn_vw(dt), rows, SN_WG, ev);
    return c.st;
}
