/* test_ops.c — the C wrappers of activations and reduce, on the caller's own
 * cl_context and queue, at odd sizes and non-zero offsets, against plain C.
 * (The thorough float64-torch comparisons are in tests/test_*.py.) */
#include "check.h"

#include <math.h>
#include <string.h>

#define GUARD 16

static float ref_op(const char *op, float x, float dy)
{
    double v = x;
    if (!strcmp(op, "relu")) return (float)(v > 0 ? v : 0);
    if (!strcmp(op, "relu_bwd")) return v > 0 ? dy : 0.0f;
    if (!strcmp(op, "leaky")) return (float)(v > 0 ? v : 0.2 * v);
    if (!strcmp(op, "sigmoid")) return (float)(1 / (1 + exp(-v)));
    if (!strcmp(op, "softplus")) return (float)(v > 20 ? v : log1p(exp(v)));
    return NAN;
}

static void run_case(graf_context *ctx, const char *op, size_t n)
{
    cl_context cl = graf_context_cl_context(ctx);
    cl_command_queue q = graf_context_queue(ctx);
    size_t total = n + 2 * GUARD;
    float *host = malloc(total * sizeof *host), *dyh = malloc(total * sizeof *dyh),
          *out = malloc(total * sizeof *out);
    for (size_t i = 0; i < total; ++i) {
        host[i] = (float)((double)((i * 2654435761u) % 2001) / 100.0 - 10.0);
        dyh[i] = (float)((double)((i * 40503u) % 101) / 50.0 - 1.0);
        out[i] = -12345.0f; /* poison, also in the guard bands */
    }
    cl_int err;
    cl_mem bx = clCreateBuffer(cl, CL_MEM_COPY_HOST_PTR, total * 4, host, &err);
    cl_mem bd = clCreateBuffer(cl, CL_MEM_COPY_HOST_PTR, total * 4, dyh, &err);
    cl_mem by = clCreateBuffer(cl, CL_MEM_COPY_HOST_PTR, total * 4, out, &err);
    graf_tensor x = graf_tensor_1d(bx, GUARD * 4, GRAF_DTYPE_FLOAT32, n);
    graf_tensor dy = graf_tensor_1d(bd, GUARD * 4, GRAF_DTYPE_FLOAT32, n);
    graf_tensor y = graf_tensor_1d(by, GUARD * 4, GRAF_DTYPE_FLOAT32, n);
    graf_status st;
    if (!strcmp(op, "relu")) st = graf_relu_forward(ctx, &x, &y, NULL);
    else if (!strcmp(op, "relu_bwd")) st = graf_relu_backward(ctx, &x, &dy, &y, NULL);
    else if (!strcmp(op, "leaky")) st = graf_leaky_relu_forward(ctx, 0.2, &x, &y, NULL);
    else if (!strcmp(op, "sigmoid")) st = graf_sigmoid_forward(ctx, &x, &y, NULL);
    else st = graf_softplus_forward(ctx, 1.0, 20.0, &x, &y, NULL);
    CHECK_STATUS(st, GRAF_SUCCESS);
    CHECK(clEnqueueReadBuffer(q, by, CL_TRUE, 0, total * 4, out, 0, NULL, NULL) == CL_SUCCESS);
    int bad = 0;
    for (size_t i = 0; i < total; ++i) {
        int inside = i >= GUARD && i < GUARD + n;
        float want = inside ? ref_op(op, host[i], dyh[i]) : -12345.0f;
        if (!(fabsf(out[i] - want) <= 1e-6f * (1.0f + fabsf(want)))) bad++;
    }
    if (bad) fprintf(stderr, "%s n=%zu: %d wrong elements\n", op, n, bad);
    CHECK(bad == 0);
    clReleaseMemObject(bx);
    clReleaseMemObject(bd);
    clReleaseMemObject(by);
    free(host);
    free(dyh);
    free(out);
}

static void run_sum(graf_context *ctx, size_t n)
{
    cl_context cl = graf_context_cl_context(ctx);
    cl_command_queue q = graf_context_queue(ctx);
    float *host = malloc((n + 1) * sizeof *host);
    double exact = 0, abs_sum = 0;
    for (size_t i = 0; i < n + 1; ++i) {
        host[i] = (float)((double)((i * 2654435761u) % 2001) / 1000.0 - 1.0);
        if (i >= 1) {
            exact += host[i];
            abs_sum += fabs(host[i]);
        }
    }
    cl_int err;
    size_t ns = graf_reduce_sum_scratch_elements(n);
    cl_mem bx = clCreateBuffer(cl, CL_MEM_COPY_HOST_PTR, (n + 1) * 4, host, &err);
    cl_mem bs = clCreateBuffer(cl, CL_MEM_READ_WRITE, ns * 4, NULL, &err);
    cl_mem by = clCreateBuffer(cl, CL_MEM_READ_WRITE, 8, NULL, &err);
    graf_tensor x = graf_tensor_1d(bx, 4, GRAF_DTYPE_FLOAT32, n);
    graf_tensor s = graf_tensor_1d(bs, 0, GRAF_DTYPE_FLOAT32, ns);
    graf_tensor y = graf_tensor_1d(by, 4, GRAF_DTYPE_FLOAT32, 1);
    CHECK_STATUS(graf_reduce_sum(ctx, &x, &s, &y, NULL), GRAF_SUCCESS);
    float got[2] = {0, 0};
    CHECK(clEnqueueReadBuffer(q, by, CL_TRUE, 0, 8, got, 0, NULL, NULL) == CL_SUCCESS);
    double err_rel = fabs(got[1] - exact) / (abs_sum > 0 ? abs_sum : 1);
    if (!(err_rel < 1e-6)) fprintf(stderr, "sum n=%zu: got %g want %g\n", n, got[1], exact);
    CHECK(err_rel < 1e-6);
    graf_tensor small = graf_tensor_1d(bs, 0, GRAF_DTYPE_FLOAT32, ns > 1 ? ns - 1 : 0);
    if (ns > 1) CHECK_STATUS(graf_reduce_sum(ctx, &x, &small, &y, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    clReleaseMemObject(bx);
    clReleaseMemObject(bs);
    clReleaseMemObject(by);
    free(host);
}

int main(void)
{
    /* Build a context the way an application would, then wrap it. */
    cl_platform_id platform;
    cl_uint np = 0;
    if (clGetPlatformIDs(1, &platform, &np) != CL_SUCCESS || np == 0) {
        return test_skip_code("no OpenCL platform");
    }
    cl_device_id device;
    if (clGetDeviceIDs(platform, CL_DEVICE_TYPE_ALL, 1, &device, NULL) != CL_SUCCESS)
        return test_skip_code("no OpenCL device");
    cl_int err;
    cl_context cl = clCreateContext(NULL, 1, &device, NULL, NULL, &err);
    cl_command_queue q = clCreateCommandQueue(cl, device, 0, &err);
    graf_context *ctx = NULL;
    CHECK_STATUS(graf_context_create(cl, device, q, &ctx), GRAF_SUCCESS);
    CHECK(graf_context_queue(ctx) == q);
    /* The context holds its own references: ours can go now. */
    clReleaseCommandQueue(q);
    clReleaseContext(cl);

    const size_t sizes[] = {1, 7, 33, 64, 1000};
    const char *ops[] = {"relu", "relu_bwd", "leaky", "sigmoid", "softplus"};
    for (size_t o = 0; o < 5; ++o)
        for (size_t s = 0; s < 5; ++s) run_case(ctx, ops[o], sizes[s]);
    const size_t sum_sizes[] = {1, 7, 4095, 4096, 4097, 100003};
    for (size_t s = 0; s < 6; ++s) run_sum(ctx, sum_sizes[s]);
    CHECK_STATUS(graf_context_finish(ctx), GRAF_SUCCESS);
    graf_context_release(ctx);
    return check_report("test_ops");
}
