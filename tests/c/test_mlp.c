/* test_mlp.c — the C wrappers of kernels/mlp.cl: argument validation (named
 * errors, never an abort), NULL-able operands, row-strided views, and the
 * multi-kernel backward_weight sequence, against plain C in double.
 * (The thorough float64-torch comparisons are in tests/test_mlp.py.) */
#include "check.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

/* A row-major [rows, ld] buffer of floats; the operand is the column slice
 * [c0, c0 + cols) — a view with strides {ld, 1} and a byte offset. */
typedef struct host_mat {
    size_t rows, cols, ld, c0;
    float *h;
    cl_mem buf;
} host_mat;

static unsigned rng_state = 12345u;
static float rnd(void)
{
    rng_state = rng_state * 1103515245u + 12345u;
    return (float)((rng_state >> 8) % 2001) / 1000.0f - 1.0f;
}

static host_mat make(cl_context cl, size_t rows, size_t cols, size_t pad)
{
    host_mat m = {rows, cols, cols + 2 * pad, pad, NULL, NULL};
    size_t n = rows * m.ld;
    if (n == 0) n = 1;
    m.h = malloc(n * sizeof *m.h);
    for (size_t i = 0; i < n; ++i) m.h[i] = rnd();
    cl_int err;
    m.buf = clCreateBuffer(cl, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, n * sizeof *m.h, m.h, &err);
    CHECK(err == CL_SUCCESS);
    return m;
}

static graf_tensor view(const host_mat *m)
{
    graf_tensor t = graf_tensor_2d(m->buf, m->c0 * sizeof(float), GRAF_DTYPE_FLOAT32, m->rows,
                                   m->cols);
    t.strides[0] = (ptrdiff_t)m->ld;
    t.strides[1] = 1;
    return t;
}

static void read_back(cl_command_queue q, host_mat *m)
{
    CHECK(clEnqueueReadBuffer(q, m->buf, CL_TRUE, 0, m->rows * m->ld * sizeof(float), m->h, 0,
                              NULL, NULL) == CL_SUCCESS);
}

static float *at(const host_mat *m, size_t r, size_t c) { return &m->h[r * m->ld + m->c0 + c]; }

static void release(host_mat *m)
{
    clReleaseMemObject(m->buf);
    free(m->h);
}

/* |got - want| ≤ 1e-5·(1 + Σ|terms|): float32 sums of ≤ 300 terms. */
static int close_to(double got, double want, double abs_terms)
{
    return fabs(got - want) <= 1e-5 * (1.0 + abs_terms);
}

static void test_forward_backward(graf_context *ctx)
{
    cl_context cl = graf_context_cl_context(ctx);
    cl_command_queue q = graf_context_queue(ctx);
    const size_t M = 37, K = 19, N = 35, R = 10, B = 4; /* 37 rows: the last image has 7 */
    host_mat x = make(cl, M, K, 3), w = make(cl, N, K, 2), wt = make(cl, K, N, 0);
    host_mat y = make(cl, M, N, 1), ib = make(cl, B, N, 1), dy = make(cl, M, N, 2);
    host_mat dx = make(cl, M, K, 1), dw = make(cl, N, K, 1), dib = make(cl, B, N, 0);
    host_mat bvec = make(cl, 1, N, 0), db = make(cl, 1, N, 0);
    graf_tensor tx = view(&x), tw = view(&w), twt = view(&wt), ty = view(&y), tib = view(&ib);
    graf_tensor tdy = view(&dy), tdx = view(&dx), tdw = view(&dw), tdib = view(&dib);
    graf_tensor tb = graf_tensor_1d(bvec.buf, 0, GRAF_DTYPE_FLOAT32, N);
    graf_tensor tdb = graf_tensor_1d(db.buf, 0, GRAF_DTYPE_FLOAT32, N);
    float *y_before = malloc(M * y.ld * sizeof(float));
    memcpy(y_before, y.h, M * y.ld * sizeof(float));

    CHECK_STATUS(graf_linear_transpose(ctx, &tw, &twt, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_linear_forward(ctx, &tx, &twt, &tb, &tib, R, GRAF_LINEAR_RELU, &ty, NULL, NULL),
                 GRAF_SUCCESS);
    read_back(q, &y);
    int bad = 0;
    for (size_t m = 0; m < M; ++m)
        for (size_t c = 0; c < y.ld; ++c) {
            if (c < y.c0 || c >= y.c0 + N) { /* outside the view: untouched */
                bad += y.h[m * y.ld + c] != y_before[m * y.ld + c];
                continue;
            }
            size_t n = c - y.c0;
            double s = *at(&bvec, 0, n) + *at(&ib, m / R, n), a = fabs(s);
            for (size_t k = 0; k < K; ++k) {
                s += (double)*at(&x, m, k) * *at(&w, n, k);
                a += fabs((double)*at(&x, m, k) * *at(&w, n, k));
            }
            bad += !close_to(*at(&y, m, n), s > 0 ? s : 0, a);
        }
    if (bad) fprintf(stderr, "forward: %d wrong elements\n", bad);
    CHECK(bad == 0);

    /* Backward with the ReLU mask from y; dx masked by x > 0. */
    CHECK_STATUS(graf_linear_backward_input(ctx, &tdy, &ty, &tw, &tx, GRAF_LINEAR_RELU, &tdx, NULL,
                                            NULL),
                 GRAF_SUCCESS);
    size_t ns = graf_linear_backward_weight_scratch_elements(M, N, K, R);
    cl_int err;
    cl_mem sbuf = clCreateBuffer(cl, CL_MEM_READ_WRITE, ns * sizeof(float), NULL, &err);
    graf_tensor ts = graf_tensor_1d(sbuf, 0, GRAF_DTYPE_FLOAT32, ns);
    CHECK_STATUS(graf_linear_backward_weight(ctx, &tx, &tdy, &ty, GRAF_LINEAR_RELU, &tdw, &tdb, &tdib,
                                             R, &ts, NULL, NULL),
                 GRAF_SUCCESS);
    read_back(q, &dx);
    read_back(q, &dw);
    read_back(q, &dib);
    read_back(q, &db);
    bad = 0;
    for (size_t m = 0; m < M; ++m)
        for (size_t k = 0; k < K; ++k) {
            double s = 0, a = 0;
            for (size_t n = 0; n < N; ++n) {
                double g = *at(&y, m, n) > 0 ? *at(&dy, m, n) : 0;
                s += g * *at(&w, n, k);
                a += fabs(g * *at(&w, n, k));
            }
            bad += !close_to(*at(&dx, m, k), *at(&x, m, k) > 0 ? s : 0, a);
        }
    for (size_t n = 0; n < N; ++n) {
        double sb = 0, ab = 0;
        for (size_t k = 0; k < K; ++k) {
            double s = 0, a = 0;
            for (size_t m = 0; m < M; ++m) {
                double g = *at(&y, m, n) > 0 ? *at(&dy, m, n) : 0;
                s += g * *at(&x, m, k);
                a += fabs(g * *at(&x, m, k));
            }
            bad += !close_to(*at(&dw, n, k), s, a);
        }
        for (size_t b = 0; b < B; ++b) {
            double s = 0, a = 0;
            for (size_t m = b * R; m < M && m < (b + 1) * R; ++m) {
                double g = *at(&y, m, n) > 0 ? *at(&dy, m, n) : 0;
                s += g;
                a += fabs(g);
            }
            bad += !close_to(*at(&dib, b, n), s, a);
            sb += s;
            ab += a;
        }
        bad += !close_to(*at(&db, 0, n), sb, ab);
    }
    if (bad) fprintf(stderr, "backward: %d wrong elements\n", bad);
    CHECK(bad == 0);

    clReleaseMemObject(sbuf);
    free(y_before);
    host_mat *all[] = {&x, &w, &wt, &y, &ib, &dy, &dx, &dw, &dib, &bvec, &db};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) release(all[i]);
}

static void test_bad_arguments(graf_context *ctx)
{
    cl_context cl = graf_context_cl_context(ctx);
    host_mat x = make(cl, 4, 3, 0), wt = make(cl, 3, 5, 0), y = make(cl, 4, 5, 0);
    graf_tensor tx = view(&x), twt = view(&wt), ty = view(&y);
    graf_tensor small = graf_tensor_2d(y.buf, 0, GRAF_DTYPE_FLOAT32, 4, 4);
    host_mat room = make(cl, 3, 10, 0); /* 120 bytes: a float64 [3, 5] */
    graf_tensor t64 = graf_tensor_2d(room.buf, 0, GRAF_DTYPE_FLOAT64, 3, 5);

    CHECK_STATUS(graf_linear_forward(NULL, &tx, &twt, NULL, NULL, 0, 0, &ty, NULL, NULL),
                 GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_linear_forward(ctx, &tx, &twt, NULL, NULL, 0, 0, &small, NULL, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'y' is [4, 4], needs [4, 5]") != NULL);
    CHECK_STATUS(graf_linear_forward(ctx, &tx, &t64, NULL, NULL, 0, 0, &ty, NULL, NULL),
                 GRAF_ERROR_DTYPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'wt' dtype") != NULL);
    CHECK_STATUS(graf_linear_forward(ctx, &tx, &twt, NULL, &ty, 0, 0, &ty, NULL, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT); /* img_bias without rows_per_image */
    CHECK(strstr(graf_context_last_error(ctx), "rows_per_image") != NULL);
    CHECK_STATUS(graf_linear_forward(ctx, &tx, &twt, NULL, NULL, 0, 0x80u, &ty, NULL, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor cols2 = tx; /* columns not contiguous */
    cols2.strides[0] = 3;
    cols2.strides[1] = 2;
    cols2.shape[0] = 1;
    CHECK_STATUS(graf_linear_forward(ctx, &cols2, &twt, NULL, NULL, 0, 0, &ty, NULL, NULL),
                 GRAF_ERROR_NOT_CONTIGUOUS);
    graf_tensor wide = graf_tensor_2d(x.buf, 0, GRAF_DTYPE_FLOAT32, 4, 4); /* past the buffer */
    CHECK_STATUS(graf_linear_forward(ctx, &wide, &twt, NULL, NULL, 0, 0, &ty, NULL, NULL),
                 GRAF_ERROR_BUFFER_TOO_SMALL);
    graf_linear_tuning huge = {8, 65, 8, 4};
    CHECK_STATUS(graf_linear_forward(ctx, &tx, &twt, NULL, NULL, 0, 0, &ty, &huge, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);

    /* backward_input: dy [4, 5], w [5, 3] (wt read as w here), dx [4, 3]. */
    graf_tensor tw = graf_tensor_2d(wt.buf, 0, GRAF_DTYPE_FLOAT32, 5, 3);
    CHECK_STATUS(graf_linear_backward_input(ctx, &ty, NULL, &tw, NULL, GRAF_LINEAR_RELU, &tx, NULL,
                                            NULL),
                 GRAF_ERROR_NULL_HANDLE);
    CHECK(strstr(graf_context_last_error(ctx), "'y' is needed") != NULL);
    CHECK_STATUS(graf_linear_backward_input(ctx, &ty, NULL, &tw, &ty, 0, &tx, NULL, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH); /* x_mask [4, 5] for dx [4, 3] */

    /* backward_weight */
    size_t ns = graf_linear_backward_weight_scratch_elements(4, 5, 3, 0);
    cl_int err;
    cl_mem sbuf = clCreateBuffer(cl, CL_MEM_READ_WRITE, ns * sizeof(float), NULL, &err);
    graf_tensor ts = graf_tensor_1d(sbuf, 0, GRAF_DTYPE_FLOAT32, ns);
    graf_tensor ts_small = graf_tensor_1d(sbuf, 0, GRAF_DTYPE_FLOAT32, ns - 1);
    CHECK_STATUS(graf_linear_backward_weight(ctx, &tx, &ty, NULL, 0, NULL, NULL, NULL, 0, &ts, NULL,
                                             NULL),
                 GRAF_ERROR_INVALID_ARGUMENT); /* nothing to compute */
    CHECK_STATUS(graf_linear_backward_weight(ctx, NULL, &ty, NULL, 0, &tw, NULL, NULL, 0, &ts, NULL,
                                             NULL),
                 GRAF_ERROR_NULL_HANDLE); /* dw without x */
    CHECK_STATUS(graf_linear_backward_weight(ctx, &tx, &ty, NULL, 0, &tw, NULL, NULL, 0, &ts_small,
                                             NULL, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'scratch' needs") != NULL);
    CHECK_STATUS(graf_linear_backward_weight(ctx, &tx, &ty, NULL, 0, &tw, NULL, NULL, 0, &ts, NULL,
                                             NULL),
                 GRAF_SUCCESS);
    CHECK_STATUS(graf_context_finish(ctx), GRAF_SUCCESS);

    graf_linear_tuning d = graf_linear_default_tuning(GRAF_LINEAR_OP_FORWARD, GRAF_DTYPE_FLOAT32, 1);
    CHECK(d.tile_n == 4);
    d = graf_linear_default_tuning(GRAF_LINEAR_OP_BACKWARD_WEIGHT, GRAF_DTYPE_FLOAT32, 256);
    CHECK(d.tile_n * d.wg_x >= 256 && d.tile_m * d.wg_y >= 256);

    clReleaseMemObject(sbuf);
    release(&x);
    release(&wt);
    release(&y);
    release(&room);
}

/* The tuning table: rows by device properties, the context's row, and the
 * GRAF_CL_LINEAR_TUNING override (a bad value fails the op, naming it). */
static void test_tuning_table(graf_context *ctx)
{
    CHECK(!strcmp(graf_linear_tuning_match(CL_DEVICE_TYPE_CPU, "AuthenticAMD", 8)->name, "cpu-avx2"));
    CHECK(!strcmp(graf_linear_tuning_match(CL_DEVICE_TYPE_CPU, "GenuineIntel", 16)->name,
                  "cpu-avx512"));
    CHECK(!strcmp(graf_linear_tuning_match(CL_DEVICE_TYPE_GPU, "NVIDIA", 1)->name, "gpu"));
    CHECK(!strcmp(graf_linear_tuning_match(CL_DEVICE_TYPE_CPU, "x", 4)->name, "default"));
    size_t rows = 0;
    const graf_linear_tuning_row *table = graf_linear_tuning_table(&rows);
    CHECK(rows >= 2 && !strcmp(table[rows - 1].name, "default"));

    unsetenv("GRAF_CL_LINEAR_TUNING");
    const graf_linear_tuning_row *row = NULL;
    CHECK_STATUS(graf_linear_tuning_row_for(ctx, &row), GRAF_SUCCESS);
    CHECK(row != NULL);
    graf_linear_tuning t;
    CHECK_STATUS(graf_linear_device_tuning(ctx, GRAF_LINEAR_OP_BACKWARD_WEIGHT, GRAF_DTYPE_FLOAT32,
                                           256, &t),
                 GRAF_SUCCESS);
    CHECK(t.tile_m == row->op[2][0].tile_m && t.tile_n == row->op[2][0].tile_n &&
          t.wg_y == row->op[2][0].wg_y);
    CHECK_STATUS(graf_linear_device_tuning(ctx, GRAF_LINEAR_OP_FORWARD, GRAF_DTYPE_FLOAT32, 3, &t),
                 GRAF_SUCCESS);
    CHECK(t.tile_n == 4);

    setenv("GRAF_CL_LINEAR_TUNING", "gpu", 1);
    CHECK_STATUS(graf_linear_tuning_row_for(ctx, &row), GRAF_SUCCESS);
    CHECK(!strcmp(row->name, "gpu"));
    setenv("GRAF_CL_LINEAR_TUNING", "5x8,4x2", 1);
    CHECK_STATUS(graf_linear_device_tuning(ctx, GRAF_LINEAR_OP_BACKWARD_INPUT, GRAF_DTYPE_FLOAT32,
                                           256, &t),
                 GRAF_SUCCESS);
    CHECK(t.tile_m == 5 && t.tile_n == 8 && t.wg_x == 4 && t.wg_y == 2);
    setenv("GRAF_CL_LINEAR_TUNING", "avx9", 1);
    CHECK_STATUS(graf_linear_device_tuning(ctx, GRAF_LINEAR_OP_FORWARD, GRAF_DTYPE_FLOAT32, 256, &t),
                 GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(graf_context_last_error(ctx), "GRAF_CL_LINEAR_TUNING='avx9'") != NULL);
    unsetenv("GRAF_CL_LINEAR_TUNING");
}

int main(void)
{
    graf_context *ctx = test_context_or_skip();
    test_forward_backward(ctx);
    test_bad_arguments(ctx);
    test_tuning_table(ctx);
    graf_context_release(ctx);
    return check_report("test_mlp");
}
