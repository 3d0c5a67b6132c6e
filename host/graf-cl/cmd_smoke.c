/* graf-cl smoke — the demonstration the README's main command runs until
 * training lands: pick a device, build every kernel family, run the
 * activations and the reduction, and compare them with plain C. */
#include "commands.h"
#include "graf_cl.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define N 100003 /* odd on purpose: not a multiple of any work-group size */

static int check(const char *what, const float *got, const float *want, size_t n, double tol)
{
    double worst = 0.0;
    for (size_t i = 0; i < n; ++i) {
        double err = fabs((double)got[i] - (double)want[i]) / (1.0 + fabs((double)want[i]));
        if (!(err <= worst)) worst = err; /* NaN-safe: a NaN becomes the worst */
    }
    int ok = worst <= tol;
    printf("  %-22s max rel error %.2e  %s\n", what, worst, ok ? "ok" : "FAILED");
    return ok;
}

int cmd_smoke(int argc, char **argv)
{
    (void)argc;
    (void)argv;
    graf_context *ctx = NULL;
    cl_mem bx = NULL, by = NULL, bs = NULL;
    float *x = NULL, *y = NULL, *want = NULL;
    int failures = 0, rc = 1;

    graf_status st = graf_context_create_default(NULL, &ctx);
    if (st != GRAF_SUCCESS) {
        fprintf(stderr, "graf-cl smoke: no device (%s)\n", graf_status_string(st));
        return 1;
    }
    char dname[256] = "";
    clGetDeviceInfo(graf_context_device(ctx), CL_DEVICE_NAME, sizeof dname, dname, NULL);
    printf("device: %s\n", dname);

    graf_build_options o = graf_build_options_default();
    for (const char *const *fam = graf_kernel_families(); *fam; ++fam) {
        char family[128];
        snprintf(family, sizeof family, "%.*s", (int)(strlen(*fam) - 3), *fam);
        graf_program *p = NULL;
        st = graf_program_get(ctx, family, &o, &p);
        printf("  built %-16s %6.2f s  %s\n", family, graf_program_build_seconds(p),
               st == GRAF_SUCCESS ? "ok" : "FAILED");
        if (st != GRAF_SUCCESS) failures++;
    }

    x = malloc(N * sizeof *x);
    y = malloc(N * sizeof *y);
    want = malloc(N * sizeof *want);
    if (!x || !y || !want) goto done;
    srand(12345);
    for (size_t i = 0; i < N; ++i) x[i] = (float)(rand() / (double)RAND_MAX * 16.0 - 8.0);

    cl_context cl = graf_context_cl_context(ctx);
    cl_command_queue q = graf_context_queue(ctx);
    cl_int err;
    bx = clCreateBuffer(cl, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, N * sizeof *x, x, &err);
    if (err == CL_SUCCESS) by = clCreateBuffer(cl, CL_MEM_READ_WRITE, N * sizeof *y, NULL, &err);
    size_t scratch_n = graf_reduce_sum_scratch_elements(N);
    if (err == CL_SUCCESS) bs = clCreateBuffer(cl, CL_MEM_READ_WRITE, scratch_n * 4, NULL, &err);
    if (err != CL_SUCCESS) {
        fprintf(stderr, "graf-cl smoke: clCreateBuffer failed (%d)\n", err);
        goto done;
    }
    graf_tensor tx = graf_tensor_1d(bx, 0, GRAF_DTYPE_FLOAT32, N);
    graf_tensor ty = graf_tensor_1d(by, 0, GRAF_DTYPE_FLOAT32, N);

    st = graf_sigmoid_forward(ctx, &tx, &ty, NULL);
    if (!st) st = (graf_status)clEnqueueReadBuffer(q, by, CL_TRUE, 0, N * sizeof *y, y, 0, NULL, NULL);
    if (st) goto op_failed;
    for (size_t i = 0; i < N; ++i) want[i] = (float)(1.0 / (1.0 + exp(-(double)x[i])));
    failures += !check("sigmoid_forward", y, want, N, 1e-6);

    st = graf_softplus_forward(ctx, 1.0, 20.0, &tx, &ty, NULL);
    if (!st) st = (graf_status)clEnqueueReadBuffer(q, by, CL_TRUE, 0, N * sizeof *y, y, 0, NULL, NULL);
    if (st) goto op_failed;
    for (size_t i = 0; i < N; ++i) want[i] = (float)log1p(exp((double)x[i]));
    failures += !check("softplus_forward", y, want, N, 1e-6);

    graf_tensor tsum = graf_tensor_1d(by, 0, GRAF_DTYPE_FLOAT32, 1);
    graf_tensor tscr = graf_tensor_1d(bs, 0, GRAF_DTYPE_FLOAT32, scratch_n);
    st = graf_reduce_sum(ctx, &tx, &tscr, &tsum, NULL);
    float total = 0;
    if (!st) st = (graf_status)clEnqueueReadBuffer(q, by, CL_TRUE, 0, sizeof total, &total, 0, NULL, NULL);
    if (st) goto op_failed;
    double exact = 0, abs_sum = 0;
    for (size_t i = 0; i < N; ++i) {
        exact += x[i];
        abs_sum += fabs(x[i]);
    }
    float want_sum = (float)(exact / abs_sum), got_sum = (float)(total / abs_sum);
    failures += !check("reduce_sum (÷Σ|x|)", &got_sum, &want_sum, 1, 1e-6);

    printf("%s\n", failures ? "smoke: FAILED" : "smoke: all kernels agree with the CPU");
    rc = failures ? 1 : 0;
    goto done;

op_failed:
    fprintf(stderr, "graf-cl smoke: %s: %s\n", graf_status_string(st), graf_context_last_error(ctx));
done:
    if (bx) clReleaseMemObject(bx);
    if (by) clReleaseMemObject(by);
    if (bs) clReleaseMemObject(bs);
    free(x);
    free(y);
    free(want);
    graf_context_release(ctx);
    return rc;
}
