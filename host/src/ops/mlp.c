/* mlp.c — host wrappers of kernels/mlp.cl (batched linear layers). */
#include "../internal.h"

/* Rows per segment of the bias-gradient partial sums (pass 1 of 2). */
#define BIAS_SEG_ROWS 1024u
/* Local size of the small element-wise helper kernels. */
#define HELPER_WG 64u

/* Kernel flag bits, as in kernels/mlp.cl. */
#define K_ACCUMULATE 1u
#define K_RELU 2u
#define K_BIAS 4u
#define K_IMG_BIAS 8u
#define K_MASK_OUT 16u

typedef struct mat {
    size_t rows, cols, ld;
    cl_ulong off; /* elements */
    cl_mem buf;
} mat;

static size_t ceil_div(size_t a, size_t b) { return a / b + (a % b != 0); }

static graf_status resolve_tuning(graf_context *ctx, const char *op, graf_linear_op which,
                                  graf_dtype dtype, size_t cols, const graf_linear_tuning *user,
                                  graf_build_options *o, graf_linear_tuning *t)
{
    graf_status st = graf_linear_device_tuning(ctx, which, dtype, cols, t);
    if (st) return st;
    if (user) {
        if (user->tile_m) t->tile_m = user->tile_m;
        if (user->tile_n) t->tile_n = user->tile_n;
        if (user->wg_x) t->wg_x = user->wg_x;
        if (user->wg_y) t->wg_y = user->wg_y;
    }
    if (t->tile_m > 64 || t->tile_n > 64)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: tuning tile %ux%u exceeds 64", op,
                         t->tile_m, t->tile_n);
    *o = graf_build_options_default();
    o->dtype = dtype;
    o->tile_m = t->tile_m;
    o->tile_n = t->tile_n;
    o->wg_x = t->wg_x;
    o->wg_y = t->wg_y;
    return GRAF_SUCCESS;
}

/* A validated matrix operand with contiguous rows. */
static graf_status get_mat(graf_context *ctx, const char *op, const graf_tensor *t,
                           const char *name, mat *m)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (t->ndim != 2)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be 2-D, is %d-D", op, name,
                         t->ndim);
    m->rows = t->shape[0];
    m->cols = t->shape[1];
    m->buf = t->buffer;
    m->off = graf_tensor_elem_offset(t);
    if (t->strides[0] == 0 && t->strides[1] == 0) {
        m->ld = m->cols;
    } else {
        if (t->strides[1] != 1 && m->cols > 1)
            return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS,
                             "%s: '%s' rows must be contiguous (strides[1] = 1, is %td)", op, name,
                             t->strides[1]);
        m->ld = (size_t)t->strides[0];
        if (m->rows > 1 && m->ld < m->cols)
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                             "%s: '%s' row stride %zu is less than its %zu columns", op, name,
                             m->ld, m->cols);
        if (m->rows <= 1 && m->ld < m->cols) m->ld = m->cols;
    }
    return GRAF_SUCCESS;
}

static graf_status get_vec(graf_context *ctx, const char *op, const graf_tensor *t,
                           const char *name, size_t n, graf_dtype dtype, cl_ulong *off)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: '%s' must be dense", op, name);
    if (graf_tensor_numel(t) != n)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' has %zu elements, needs %zu", op,
                         name, graf_tensor_numel(t), n);
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from the input's",
                         op, name);
    *off = graf_tensor_elem_offset(t);
    return GRAF_SUCCESS;
}

static graf_status want_shape(graf_context *ctx, const char *op, const char *name, const mat *m,
                              size_t rows, size_t cols)
{
    if (m->rows != rows || m->cols != cols)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' is [%zu, %zu], needs [%zu, %zu]",
                         op, name, m->rows, m->cols, rows, cols);
    return GRAF_SUCCESS;
}

static graf_status want_dtype(graf_context *ctx, const char *op, const char *name,
                              const graf_tensor *t, graf_dtype dtype)
{
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: '%s' dtype differs from the input's",
                         op, name);
    return GRAF_SUCCESS;
}

/* Argument lists: launch.c's graf_args builder (stops at the first failure),
 * plus a matrix operand as (buffer, element offset[, leading dimension]). */
static void arg_mem(graf_args *a, cl_mem m) /* NULL is allowed: the kernel never reads it */
{
    graf_arg_raw(a, sizeof m, &m);
}
static void arg_mat(graf_args *a, const mat *m, int with_ld)
{
    arg_mem(a, m ? m->buf : NULL);
    graf_arg_u64(a, m ? m->off : 0);
    if (with_ld) graf_arg_u64(a, m ? m->ld : 0);
}

static graf_status begin(graf_context *ctx, const graf_build_options *o, const char *name,
                         graf_args *a)
{
    *a = (graf_args){ctx, NULL, name, o->dtype, 0, GRAF_SUCCESS};
    a->st = graf_get_kernel(ctx, "mlp", o, name, &a->k);
    return a->st;
}

/* The blocked kernels: dim 0 over column tiles, dim 1 over row tiles. */
static graf_status launch_tiled(graf_args *a, const graf_linear_tuning *t, size_t rows, size_t cols,
                                size_t depth, cl_event *ev)
{
    if (a->st) return a->st;
    size_t local[3] = {t->wg_x, t->wg_y, 1};
    size_t global[3] = {graf_round_up(ceil_div(cols, t->tile_n), t->wg_x),
                        graf_round_up(ceil_div(rows, t->tile_m), t->wg_y), depth};
    if ((cols && !global[0]) || (rows && !global[1]))
        return graf_fail(a->ctx, GRAF_ERROR_SIZE_OVERFLOW, "kernel '%s': global size", a->name);
    return graf_enqueue(a->ctx, a->k, a->name, 3, global, local, ev);
}

static graf_status launch_2d(graf_args *a, size_t d0, size_t d1, cl_event *ev)
{
    if (a->st) return a->st;
    size_t local[2] = {HELPER_WG, 1};
    size_t global[2] = {graf_round_up(d0, HELPER_WG), d1};
    if (d0 && !global[0])
        return graf_fail(a->ctx, GRAF_ERROR_SIZE_OVERFLOW, "kernel '%s': global size", a->name);
    return graf_enqueue(a->ctx, a->k, a->name, 2, global, local, ev);
}

graf_status graf_linear_transpose(graf_context *ctx, const graf_tensor *w, const graf_tensor *wt,
                                  cl_event *ev)
{
    const char *op = "linear_transpose";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    mat mw, mt;
    graf_status st = get_mat(ctx, op, w, "w", &mw);
    if (!st) st = get_mat(ctx, op, wt, "wt", &mt);
    if (!st) st = want_shape(ctx, op, "wt", &mt, mw.cols, mw.rows);
    if (!st) st = want_dtype(ctx, op, "wt", wt, w->dtype);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = w->dtype;
    graf_args a;
    if (begin(ctx, &o, op, &a)) return a.st;
    graf_arg_u64(&a, mw.rows);
    graf_arg_u64(&a, mw.cols);
    arg_mat(&a, &mw, 1);
    arg_mat(&a, &mt, 1);
    return launch_2d(&a, mw.rows, mw.cols, ev);
}

graf_status graf_linear_forward(graf_context *ctx, const graf_tensor *x, const graf_tensor *wt,
                                const graf_tensor *b, const graf_tensor *img_bias,
                                size_t rows_per_image, unsigned flags, const graf_tensor *y,
                                const graf_linear_tuning *tuning, cl_event *ev)
{
    const char *op = "linear_forward";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (flags & ~(unsigned)(GRAF_LINEAR_ACCUMULATE | GRAF_LINEAR_RELU))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: unknown flags 0x%x", op, flags);
    mat mx, mw, my, mib;
    graf_status st = get_mat(ctx, op, x, "x", &mx);
    if (!st) st = get_mat(ctx, op, wt, "wt", &mw);
    if (!st) st = get_mat(ctx, op, y, "y", &my);
    if (st) return st;
    const size_t M = mx.rows, K = mx.cols, N = mw.cols;
    graf_dtype dt = x->dtype;
    if (!st) st = want_shape(ctx, op, "wt", &mw, K, N);
    if (!st) st = want_shape(ctx, op, "y", &my, M, N);
    if (!st) st = want_dtype(ctx, op, "wt", wt, dt);
    if (!st) st = want_dtype(ctx, op, "y", y, dt);
    cl_ulong b_off = 0;
    unsigned kflags = flags;
    if (!st && b) {
        st = get_vec(ctx, op, b, "b", N, dt, &b_off);
        kflags |= K_BIAS;
    }
    if (!st && img_bias) {
        st = get_mat(ctx, op, img_bias, "img_bias", &mib);
        if (!st && rows_per_image == 0)
            st = graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                           "%s: rows_per_image must be >= 1 with img_bias", op);
        if (!st && mib.cols != N)
            st = graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                           "%s: 'img_bias' has %zu columns, needs N = %zu", op, mib.cols, N);
        if (!st && mib.rows < ceil_div(M, rows_per_image))
            st = graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                           "%s: 'img_bias' has %zu rows, %zu rows at %zu per image need %zu", op,
                           mib.rows, M, rows_per_image, ceil_div(M, rows_per_image));
        if (!st) st = want_dtype(ctx, op, "img_bias", img_bias, dt);
        kflags |= K_IMG_BIAS;
    }
    if (st) return st;

    graf_build_options o;
    graf_linear_tuning t;
    if ((st = resolve_tuning(ctx, op, GRAF_LINEAR_OP_FORWARD, dt, N, tuning, &o, &t))) return st;
    graf_args a;
    if (begin(ctx, &o, op, &a)) return a.st;
    graf_arg_u64(&a, M);
    graf_arg_u64(&a, N);
    graf_arg_u64(&a, K);
    graf_arg_u32(&a, kflags);
    arg_mat(&a, &mx, 1);
    arg_mat(&a, &mw, 1);
    arg_mem(&a, b ? b->buffer : NULL);
    graf_arg_u64(&a, b_off);
    arg_mat(&a, img_bias ? &mib : NULL, 1);
    graf_arg_u64(&a, img_bias ? rows_per_image : 1);
    arg_mat(&a, &my, 1);
    return launch_tiled(&a, &t, M, N, 1, ev);
}

graf_status graf_linear_backward_input(graf_context *ctx, const graf_tensor *dy,
                                       const graf_tensor *y, const graf_tensor *w,
                                       const graf_tensor *x_mask, unsigned flags,
                                       const graf_tensor *dx, const graf_linear_tuning *tuning,
                                       cl_event *ev)
{
    const char *op = "linear_backward_input";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (flags & ~(unsigned)(GRAF_LINEAR_ACCUMULATE | GRAF_LINEAR_RELU))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: unknown flags 0x%x", op, flags);
    mat mdy, mw, mdx, my, mxm;
    graf_status st = get_mat(ctx, op, dy, "dy", &mdy);
    if (!st) st = get_mat(ctx, op, w, "w", &mw);
    if (!st) st = get_mat(ctx, op, dx, "dx", &mdx);
    if (st) return st;
    const size_t M = mdy.rows, N = mdy.cols, K = mw.cols;
    graf_dtype dt = dy->dtype;
    st = want_shape(ctx, op, "w", &mw, N, K);
    if (!st) st = want_shape(ctx, op, "dx", &mdx, M, K);
    if (!st) st = want_dtype(ctx, op, "w", w, dt);
    if (!st) st = want_dtype(ctx, op, "dx", dx, dt);
    unsigned kflags = flags;
    if (!st && (flags & GRAF_LINEAR_RELU)) {
        if (!y) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'y' is needed with RELU", op);
        st = get_mat(ctx, op, y, "y", &my);
        if (!st) st = want_shape(ctx, op, "y", &my, M, N);
        if (!st) st = want_dtype(ctx, op, "y", y, dt);
    }
    if (!st && x_mask) {
        st = get_mat(ctx, op, x_mask, "x_mask", &mxm);
        if (!st) st = want_shape(ctx, op, "x_mask", &mxm, M, K);
        if (!st) st = want_dtype(ctx, op, "x_mask", x_mask, dt);
        kflags |= K_MASK_OUT;
    }
    if (st) return st;

    graf_build_options o;
    graf_linear_tuning t;
    if ((st = resolve_tuning(ctx, op, GRAF_LINEAR_OP_BACKWARD_INPUT, dt, K, tuning, &o, &t))) return st;
    graf_args a;
    if (begin(ctx, &o, op, &a)) return a.st;
    graf_arg_u64(&a, M);
    graf_arg_u64(&a, N);
    graf_arg_u64(&a, K);
    graf_arg_u32(&a, kflags);
    arg_mat(&a, &mdy, 1);
    arg_mat(&a, (flags & GRAF_LINEAR_RELU) ? &my : NULL, 1);
    arg_mat(&a, &mw, 1);
    arg_mat(&a, x_mask ? &mxm : NULL, 1);
    arg_mat(&a, &mdx, 1);
    return launch_tiled(&a, &t, M, K, 1, ev);
}

/* Segmentation of the bias sums: rpi clamped to [1, M]. */
static void bias_layout(size_t M, size_t rows_per_image, size_t *rpi, size_t *images,
                        size_t *segs)
{
    size_t r = rows_per_image == 0 || rows_per_image > M ? M : rows_per_image;
    if (r == 0) r = 1;
    *rpi = r;
    *images = ceil_div(M, r);
    *segs = ceil_div(r, BIAS_SEG_ROWS);
}

static size_t weight_chunks(size_t M)
{
    size_t c = ceil_div(M, GRAF_LINEAR_CHUNK_ROWS);
    return c ? c : 1;
}

size_t graf_linear_backward_weight_scratch_elements(size_t M, size_t N, size_t K,
                                                    size_t rows_per_image)
{
    size_t rpi, images, segs;
    bias_layout(M, rows_per_image, &rpi, &images, &segs);
    size_t wpart = weight_chunks(M) * K * N, bpart = images * segs * N;
    size_t n = wpart > bpart ? wpart : bpart;
    return n ? n : 1;
}

graf_status graf_linear_backward_weight(graf_context *ctx, const graf_tensor *x,
                                        const graf_tensor *dy, const graf_tensor *y,
                                        unsigned flags, const graf_tensor *dw,
                                        const graf_tensor *db, const graf_tensor *d_img_bias,
                                        size_t rows_per_image, const graf_tensor *scratch,
                                        const graf_linear_tuning *tuning, cl_event *ev)
{
    const char *op = "linear_backward_weight";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    if (flags & ~(unsigned)(GRAF_LINEAR_ACCUMULATE | GRAF_LINEAR_RELU))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: unknown flags 0x%x", op, flags);
    if (!dw && !db && !d_img_bias)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: dw, db and d_img_bias are all NULL",
                         op);
    mat mdy, mx, my, mdw, mdib;
    graf_status st = get_mat(ctx, op, dy, "dy", &mdy);
    if (st) return st;
    const size_t M = mdy.rows, N = mdy.cols;
    graf_dtype dt = dy->dtype;
    size_t K = 0;
    if (dw) {
        if (!x) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'x' is needed for dw", op);
        st = get_mat(ctx, op, x, "x", &mx);
        if (!st) st = want_dtype(ctx, op, "x", x, dt);
        if (!st && mx.rows != M)
            st = graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'x' has %zu rows, 'dy' %zu", op,
                           mx.rows, M);
        K = mx.cols;
        if (!st) st = get_mat(ctx, op, dw, "dw", &mdw);
        if (!st) st = want_shape(ctx, op, "dw", &mdw, N, K);
        if (!st) st = want_dtype(ctx, op, "dw", dw, dt);
    }
    if (!st && (flags & GRAF_LINEAR_RELU)) {
        if (!y) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'y' is needed with RELU", op);
        st = get_mat(ctx, op, y, "y", &my);
        if (!st) st = want_shape(ctx, op, "y", &my, M, N);
        if (!st) st = want_dtype(ctx, op, "y", y, dt);
    }
    size_t rpi, images, segs;
    bias_layout(M, rows_per_image, &rpi, &images, &segs);
    cl_ulong db_off = 0;
    if (!st && db) st = get_vec(ctx, op, db, "db", N, dt, &db_off);
    if (!st && d_img_bias) {
        st = get_mat(ctx, op, d_img_bias, "d_img_bias", &mdib);
        if (!st) st = want_shape(ctx, op, "d_img_bias", &mdib, M ? images : mdib.rows, N);
        if (!st) st = want_dtype(ctx, op, "d_img_bias", d_img_bias, dt);
    }
    if (st) return st;
    if (!scratch) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'scratch' is NULL", op);
    if ((st = graf_tensor_validate(ctx, scratch, "scratch"))) return st;
    if (!graf_tensor_is_contiguous(scratch))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: 'scratch' must be dense", op);
    if ((st = want_dtype(ctx, op, "scratch", scratch, dt))) return st;
    size_t need = graf_linear_backward_weight_scratch_elements(M, N, K, rows_per_image);
    if (graf_tensor_numel(scratch) < need)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: 'scratch' needs %zu elements, has %zu",
                         op, need, graf_tensor_numel(scratch));
    mat ms = {need, 1, 1, graf_tensor_elem_offset(scratch), scratch->buffer};
    const unsigned relu = flags & GRAF_LINEAR_RELU, acc = flags & GRAF_LINEAR_ACCUMULATE;
    const int bias_last = db || d_img_bias;
    graf_args a;

    if (dw) { /* pass 1: chunk partials of dWᵀ; pass 2: their ordered sum, transposed */
        graf_build_options o;
        graf_linear_tuning t;
        if ((st = resolve_tuning(ctx, op, GRAF_LINEAR_OP_BACKWARD_WEIGHT, dt, N, tuning, &o, &t))) return st;
        const size_t chunks = weight_chunks(M);
        if (begin(ctx, &o, "linear_backward_weight", &a)) return a.st;
        graf_arg_u64(&a, M);
        graf_arg_u64(&a, N);
        graf_arg_u64(&a, K);
        graf_arg_u32(&a, relu);
        graf_arg_u64(&a, GRAF_LINEAR_CHUNK_ROWS);
        arg_mat(&a, &mx, 1);
        arg_mat(&a, &mdy, 1);
        arg_mat(&a, relu ? &my : NULL, 1);
        arg_mat(&a, &ms, 0);
        /* M = 0 still runs one chunk: it sees no rows and writes zero tiles. */
        if ((st = launch_tiled(&a, &t, K, N, chunks, NULL))) return st;

        if (begin(ctx, &o, "linear_backward_weight_reduce", &a)) return a.st;
        graf_arg_u64(&a, N);
        graf_arg_u64(&a, K);
        graf_arg_u64(&a, chunks);
        graf_arg_u32(&a, acc);
        arg_mat(&a, &ms, 0);
        arg_mat(&a, &mdw, 1);
        if ((st = launch_2d(&a, K, N, bias_last ? NULL : ev))) return st;
    }
    if (bias_last) {
        graf_build_options o = graf_build_options_default();
        o.dtype = dt;
        if (begin(ctx, &o, "linear_bias_grad_partial", &a)) return a.st;
        graf_arg_u64(&a, M);
        graf_arg_u64(&a, N);
        graf_arg_u32(&a, relu);
        graf_arg_u64(&a, rpi);
        graf_arg_u64(&a, BIAS_SEG_ROWS);
        graf_arg_u64(&a, segs);
        arg_mat(&a, &mdy, 1);
        arg_mat(&a, relu ? &my : NULL, 1);
        arg_mat(&a, &ms, 0);
        /* One work-item per BIAS_VW columns (MLP_VMAX in the kernel). */
        const size_t bias_vw = dt == GRAF_DTYPE_FLOAT64 ? 8 : 16;
        if ((st = launch_2d(&a, ceil_div(N, bias_vw), M ? images * segs : 0, NULL))) return st;

        if (begin(ctx, &o, "linear_bias_grad_reduce", &a)) return a.st;
        graf_arg_u64(&a, N);
        graf_arg_u64(&a, M ? images : 0);
        graf_arg_u64(&a, segs);
        graf_arg_u32(&a, acc | (db ? K_BIAS : 0) | (d_img_bias ? K_IMG_BIAS : 0));
        arg_mat(&a, &ms, 0);
        arg_mem(&a, db ? db->buffer : NULL);
        graf_arg_u64(&a, db_off);
        arg_mat(&a, d_img_bias ? &mdib : NULL, 1);
        return launch_2d(&a, N, 1, ev);
    }
    return GRAF_SUCCESS;
}
