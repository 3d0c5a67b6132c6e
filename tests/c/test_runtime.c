/* test_runtime.c — every bad input to the runtime returns a named status:
 * NULL handles, unknown selectors, bad descriptors, buffers too small, size
 * overflow, and kernels that do not build. */
#include "check.h"

#include <math.h>

#include <stdint.h>
#include <string.h>
#include <unistd.h>

static void test_status_strings(void)
{
    CHECK(strcmp(graf_status_string(GRAF_SUCCESS), "GRAF_SUCCESS") == 0);
    CHECK(strcmp(graf_status_string(GRAF_ERROR_BUFFER_TOO_SMALL), "GRAF_ERROR_BUFFER_TOO_SMALL") == 0);
    CHECK(strcmp(graf_status_string((graf_status)CL_INVALID_KERNEL_NAME), "CL_INVALID_KERNEL_NAME") == 0);
    CHECK(strstr(graf_status_string((graf_status)-77), "OpenCL") != NULL);
    CHECK(strcmp(graf_status_string((graf_status)-9999), "GRAF_ERROR_UNKNOWN") == 0);
}

static void test_null_handles(graf_context *ctx)
{
    graf_context *out = (graf_context *)0x1;
    CHECK_STATUS(graf_context_create(NULL, NULL, NULL, &out), GRAF_ERROR_NULL_HANDLE);
    CHECK(out == NULL);
    CHECK_STATUS(graf_context_create(NULL, NULL, NULL, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_context_create_default(NULL, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_context_finish(NULL), GRAF_ERROR_NULL_HANDLE);
    graf_context_release(NULL); /* a no-op, like free(NULL) */

    cl_int err;
    cl_mem buf = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, 64, NULL, &err);
    CHECK(err == CL_SUCCESS);
    graf_tensor t = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, 16);
    CHECK_STATUS(graf_relu_forward(NULL, &t, &t, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_relu_forward(ctx, NULL, &t, NULL), GRAF_ERROR_NULL_HANDLE);
    graf_tensor nobuf = graf_tensor_1d(NULL, 0, GRAF_DTYPE_FLOAT32, 16);
    CHECK_STATUS(graf_relu_forward(ctx, &nobuf, &t, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK(strstr(graf_context_last_error(ctx), "'x'") != NULL);
    graf_program *p = NULL;
    graf_build_options o = graf_build_options_default();
    CHECK_STATUS(graf_program_get(ctx, NULL, &o, &p), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_program_kernel(NULL, "relu_forward", NULL), GRAF_ERROR_NULL_HANDLE);
    clReleaseMemObject(buf);
}

static void test_selector(void)
{
    graf_context *out = NULL;
    CHECK_STATUS(graf_context_create_default("no-such-platform:no-such-device", &out),
                 GRAF_ERROR_DEVICE_NOT_FOUND);
    CHECK(out == NULL);
    CHECK_STATUS(graf_context_create_default("99", &out), GRAF_ERROR_DEVICE_NOT_FOUND);
    /* By index and by a case-insensitive substring of the platform name. */
    CHECK_STATUS(graf_context_create_default("0:0", &out), GRAF_SUCCESS);
    graf_context_release(out);
    char pname[256] = "";
    cl_platform_id pid;
    clGetPlatformIDs(1, &pid, NULL);
    clGetPlatformInfo(pid, CL_PLATFORM_NAME, sizeof pname, pname, NULL);
    char sel[8] = {0};
    for (int i = 0; i < 3 && pname[i]; ++i) sel[i] = (char)(pname[i] ^ 0x20); /* flip case */
    sel[strlen(sel)] = ':';
    out = NULL;
    CHECK_STATUS(graf_context_create_default(sel, &out), GRAF_SUCCESS);
    graf_context_release(out);
    /* The environment variable is honoured when no selector is passed. */
    setenv("GRAF_CL_DEVICE", "no-such-device", 1);
    CHECK_STATUS(graf_context_create_default(NULL, &out), GRAF_ERROR_DEVICE_NOT_FOUND);
    unsetenv("GRAF_CL_DEVICE");
}

static void test_descriptors(graf_context *ctx)
{
    cl_int err;
    cl_mem buf = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, 400, NULL, &err);
    CHECK(err == CL_SUCCESS);
    graf_tensor ok = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, 100);
    CHECK_STATUS(graf_tensor_validate(ctx, &ok, "ok"), GRAF_SUCCESS);

    graf_tensor big = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, 101);
    CHECK_STATUS(graf_tensor_validate(ctx, &big, "big"), GRAF_ERROR_BUFFER_TOO_SMALL);
    CHECK(strstr(graf_context_last_error(ctx), "'big'") != NULL);
    graf_tensor shifted = graf_tensor_1d(buf, 4, GRAF_DTYPE_FLOAT32, 100);
    CHECK_STATUS(graf_tensor_validate(ctx, &shifted, "shifted"), GRAF_ERROR_BUFFER_TOO_SMALL);
    graf_tensor f64 = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT64, 51);
    CHECK_STATUS(graf_tensor_validate(ctx, &f64, "f64"), GRAF_ERROR_BUFFER_TOO_SMALL);
    graf_tensor odd = graf_tensor_1d(buf, 2, GRAF_DTYPE_FLOAT32, 10);
    CHECK_STATUS(graf_tensor_validate(ctx, &odd, "odd"), GRAF_ERROR_MISALIGNED);
    graf_tensor huge = graf_tensor_2d(buf, 0, GRAF_DTYPE_FLOAT32, SIZE_MAX / 2, 4);
    CHECK_STATUS(graf_tensor_validate(ctx, &huge, "huge"), GRAF_ERROR_SIZE_OVERFLOW);
    graf_tensor dims = ok;
    dims.ndim = 5;
    CHECK_STATUS(graf_tensor_validate(ctx, &dims, "dims"), GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor dtype = ok;
    dtype.dtype = (graf_dtype)7;
    CHECK_STATUS(graf_tensor_validate(ctx, &dtype, "dtype"), GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor strided = graf_tensor_2d(buf, 0, GRAF_DTYPE_FLOAT32, 10, 10);
    strided.strides[0] = 10;
    strided.strides[1] = 1;
    CHECK_STATUS(graf_tensor_validate(ctx, &strided, "strided"), GRAF_SUCCESS);
    CHECK(graf_tensor_is_contiguous(&strided));
    strided.strides[0] = 11; /* row 9 ends at element 108 > 99 */
    CHECK(!graf_tensor_is_contiguous(&strided));
    CHECK_STATUS(graf_tensor_validate(ctx, &strided, "strided"), GRAF_ERROR_BUFFER_TOO_SMALL);
    graf_tensor empty = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, 0);
    CHECK_STATUS(graf_tensor_validate(ctx, &empty, "empty"), GRAF_SUCCESS);

    /* Ops validate before enqueueing, and check shapes against each other. */
    graf_tensor small = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT32, 50);
    CHECK_STATUS(graf_relu_forward(ctx, &big, &ok, NULL), GRAF_ERROR_BUFFER_TOO_SMALL);
    CHECK_STATUS(graf_relu_forward(ctx, &ok, &small, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_STATUS(graf_softplus_forward(ctx, 0.0, 20.0, &ok, &ok, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor mixed = graf_tensor_1d(buf, 0, GRAF_DTYPE_FLOAT64, 50);
    CHECK_STATUS(graf_relu_forward(ctx, &small, &mixed, NULL), GRAF_ERROR_DTYPE_MISMATCH);
    clReleaseMemObject(buf);
}

static void test_options(void)
{
    graf_build_options o = graf_build_options_default();
    char buf[512];
    size_t needed = 0;
    CHECK_STATUS(graf_build_options_string(&o, buf, sizeof buf, &needed), GRAF_SUCCESS);
    CHECK(strcmp(buf, "-cl-std=CL1.2 -DGRAF_DTYPE=0 -DGRAF_WG_X=64 -DGRAF_WG_Y=1") == 0);
    CHECK(needed == strlen(buf));
    /* Too short a buffer: truncated, NUL-terminated, and the full length reported. */
    char tiny[8];
    CHECK_STATUS(graf_build_options_string(&o, tiny, sizeof tiny, &needed), GRAF_SUCCESS);
    CHECK(strlen(tiny) == 7 && needed == strlen(buf));
    o.features = GRAF_FEATURE_SHADOWS | GRAF_FEATURE_STABLE_COMPOSITING;
    o.fast_math = 1;
    CHECK_STATUS(graf_build_options_string(&o, buf, sizeof buf, NULL), GRAF_SUCCESS);
    CHECK(strstr(buf, "-DGRAF_FEATURE_STABLE_COMPOSITING=1 -DGRAF_FEATURE_SHADOWS=1") != NULL);
    CHECK(strstr(buf, "-cl-fast-relaxed-math") != NULL);
    o.features = 1u << 30;
    CHECK_STATUS(graf_build_options_string(&o, buf, sizeof buf, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    o.features = 0;
    o.wg_x = 5000;
    CHECK_STATUS(graf_build_options_string(&o, buf, sizeof buf, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    o.wg_x = 64;
    o.dtype = (graf_dtype)3;
    CHECK_STATUS(graf_build_options_string(&o, buf, sizeof buf, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_build_options_string(NULL, buf, sizeof buf, NULL), GRAF_ERROR_NULL_HANDLE);
}

static void write_file(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    CHECK(f != NULL);
    if (!f) return;
    fputs(text, f);
    fclose(f);
}

/* GRAF_CL_KERNEL_DIR replaces the embedded sources; a broken one must fail
 * with GRAF_ERROR_BUILD_FAILED and a readable log, and a missing file with
 * GRAF_ERROR_SOURCE_NOT_FOUND. The cache must not hand out the embedded
 * build for the override (separate context). */
static void test_build_failure(void)
{
    char dir[] = "/tmp/graf_cl_test_XXXXXX";
    CHECK(mkdtemp(dir) != NULL);
    char path[512];
    snprintf(path, sizeof path, "%s/activations.cl", dir);
    write_file(path, "#include \"graf_common.clh\"\n__kernel void relu_forward(ulong n) { this is not C; }\n");
    snprintf(path, sizeof path, "%s/graf_common.clh", dir);
    write_file(path, "typedef float real;\n");
    setenv("GRAF_CL_KERNEL_DIR", dir, 1);

    graf_context *ctx = test_context_or_skip();
    graf_build_options o = graf_build_options_default();
    graf_program *p = NULL;
    CHECK_STATUS(graf_program_get(ctx, "activations", &o, &p), GRAF_ERROR_BUILD_FAILED);
    CHECK(p != NULL && strlen(graf_program_build_log(p)) > 0);
    CHECK(strstr(graf_context_last_error(ctx), "activations") != NULL);
    cl_kernel k;
    CHECK_STATUS(graf_program_kernel(p, "relu_forward", &k), GRAF_ERROR_BUILD_FAILED);
    /* The failure is cached: asking again gives the same answer, fast. */
    CHECK_STATUS(graf_program_get(ctx, "activations", &o, &p), GRAF_ERROR_BUILD_FAILED);
    CHECK_STATUS(graf_program_get(ctx, "reduce", &o, &p), GRAF_ERROR_SOURCE_NOT_FOUND);
    CHECK_STATUS(graf_program_get(ctx, "no_such_family", &o, &p), GRAF_ERROR_SOURCE_NOT_FOUND);
    graf_context_release(ctx);

    unsetenv("GRAF_CL_KERNEL_DIR");
    snprintf(path, sizeof path, "%s/activations.cl", dir);
    unlink(path);
    snprintf(path, sizeof path, "%s/graf_common.clh", dir);
    unlink(path);
    rmdir(dir);
}

static void test_cache_and_kernels(graf_context *ctx)
{
    graf_build_options o = graf_build_options_default();
    graf_program *a = NULL, *b = NULL;
    CHECK_STATUS(graf_program_get(ctx, "activations", &o, &a), GRAF_SUCCESS);
    CHECK_STATUS(graf_program_get(ctx, "activations", &o, &b), GRAF_SUCCESS);
    CHECK(a == b);
    CHECK(graf_program_build_seconds(a) > 0.0);
    CHECK(strcmp(graf_program_options(a), "-cl-std=CL1.2 -DGRAF_DTYPE=0 -DGRAF_WG_X=64 -DGRAF_WG_Y=1") == 0);
    o.dtype = GRAF_DTYPE_FLOAT64;
    graf_status st = graf_program_get(ctx, "activations", &o, &b);
    CHECK(st == GRAF_SUCCESS || st == GRAF_ERROR_UNSUPPORTED);
    if (st == GRAF_SUCCESS) CHECK(a != b);
    cl_kernel k1, k2;
    CHECK_STATUS(graf_program_kernel(a, "relu_forward", &k1), GRAF_SUCCESS);
    CHECK_STATUS(graf_program_kernel(a, "relu_forward", &k2), GRAF_SUCCESS);
    CHECK(k1 == k2);
    CHECK_STATUS(graf_program_kernel(a, "no_such_kernel", &k1), GRAF_ERROR_KERNEL_NOT_FOUND);
    int n = 0;
    for (const char *const *f = graf_kernel_families(); *f; ++f) n++;
    CHECK(n >= 2);
}

/* graf_context_set_fast_math reaches every build, also an op's own. */
static void test_context_fast_math(graf_context *ctx)
{
    CHECK(graf_context_fast_math(ctx) == 0);
    graf_build_options o = graf_build_options_default();
    graf_program *plain = NULL, *fast = NULL;
    CHECK_STATUS(graf_program_get(ctx, "activations", &o, &plain), GRAF_SUCCESS);
    graf_context_set_fast_math(ctx, 1);
    CHECK(graf_context_fast_math(ctx) == 1);
    CHECK_STATUS(graf_program_get(ctx, "activations", &o, &fast), GRAF_SUCCESS);
    CHECK(fast != plain);
    CHECK(strstr(graf_program_options(fast), "-DGRAF_FAST_MATH=1 -cl-fast-relaxed-math") != NULL);
    CHECK(strstr(graf_program_options(plain), "FAST_MATH") == NULL);
    /* an op that builds its own options (instance norm) runs a fast build and
     * still computes y = (x - mean) * rstd */
    cl_int e;
    float x[8] = {1, 2, 3, 4, 5, 6, 7, 8}, y[8], mr[2];
    cl_mem bx = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR,
                               sizeof x, x, &e);
    cl_mem by = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, sizeof y, NULL, &e);
    cl_mem bm = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, sizeof mr, NULL, &e);
    cl_mem br = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, sizeof mr, NULL, &e);
    graf_tensor tx = {bx, 0, GRAF_DTYPE_FLOAT32, 3, {1, 1, 8, 0}, {0}}; /* one plane of 8 */
    graf_tensor ty = tx;
    ty.buffer = by;
    graf_tensor tm = graf_tensor_1d(bm, 0, GRAF_DTYPE_FLOAT32, 1), tr = graf_tensor_1d(br, 0, GRAF_DTYPE_FLOAT32, 1);
    CHECK_STATUS(graf_instance_norm_forward(ctx, 1e-5, &tx, &ty, &tm, &tr, NULL), GRAF_SUCCESS);
    clEnqueueReadBuffer(graf_context_queue(ctx), by, CL_TRUE, 0, sizeof y, y, 0, NULL, NULL);
    for (int i = 0; i < 8; ++i) CHECK(fabs(y[i] - (x[i] - 4.5) / sqrt(5.25 + 1e-5)) < 1e-5);
    clReleaseMemObject(bx), clReleaseMemObject(by), clReleaseMemObject(bm), clReleaseMemObject(br);
    graf_context_set_fast_math(ctx, 0);
}

int main(void)
{
    test_status_strings();
    test_options();
    graf_context *ctx = test_context_or_skip();
    test_null_handles(ctx);
    test_selector();
    test_descriptors(ctx);
    test_cache_and_kernels(ctx);
    test_context_fast_math(ctx);
    graf_context_release(ctx);
    test_build_failure();
    return check_report("test_runtime");
}
