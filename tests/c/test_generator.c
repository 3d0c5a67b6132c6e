/* test_generator.c — the generator's descriptor checks: the batch and output
 * tensors of graf_generator_forward/backward are refused, with a status and a
 * message naming the tensor, when their dtype, shape, density or aliasing is
 * wrong (a float64 z used to be read as float32). The numerical comparisons
 * with torch are tests/test_generator.py (through generator_probe). */
#include "check.h"

#include <string.h>

static graf_context *ctx;

static cl_mem buffer(size_t bytes, const void *host)
{
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | (host ? CL_MEM_COPY_HOST_PTR : 0),
                              bytes, (void *)host, &e);
    CHECK(e == CL_SUCCESS);
    return b;
}

static graf_tensor dense(cl_mem b, size_t offset, graf_dtype dt, int ndim, const size_t *shape)
{
    graf_tensor t = {0};
    t.buffer = b, t.offset = offset, t.dtype = dt, t.ndim = ndim;
    ptrdiff_t s = 1;
    for (int d = ndim; d-- > 0;) {
        t.shape[d] = shape[d];
        t.strides[d] = s;
        s *= (ptrdiff_t)shape[d];
    }
    return t;
}

static void expect(graf_status got, graf_status want, const char *part, const char *what)
{
    CHECK_STATUS(got, want);
    if (got != GRAF_SUCCESS && !strstr(graf_context_last_error(ctx), part)) {
        fprintf(stderr, "%s: message '%s' lacks '%s'\n", what, graf_context_last_error(ctx), part);
        check_failures++;
    }
}

int main(void)
{
    ctx = test_context_or_skip();
    graf_generator_config cfg = graf_generator_config_default();
    cfg.depth = 4, cfg.width = 32, cfg.width_views = 16, cfg.skip = 1, cfg.multires = 4, cfg.multires_views = 4;
    cfg.z_dim = 4, cfg.dim_appearance = 2, cfg.n_samples = 12, cfg.chunk_rays = 7;
    graf_generator *g = NULL;
    CHECK_STATUS(graf_generator_create(ctx, &cfg, &g), GRAF_SUCCESS);
    if (!g) return check_report("test_generator");
    CHECK_STATUS(graf_generator_init(g, 7, 0), GRAF_SUCCESS);

    enum { B = 2, S = 2 }; /* full images of 2 × 2 rays */
    float z[64] = {0}, c2w[B * 12], big[256] = {0};
    double z64[B * 4] = {0}, c2w64[B * 12] = {0};
    for (int i = 0; i < B * 4; ++i) z[i] = (float)(0.1 * (i + 1));
    for (int b = 0; b < B; ++b) { /* camera at (0, 0, 10) looking down −z */
        const float m[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 10};
        memcpy(c2w + 12 * b, m, sizeof m);
    }
    cl_mem bz = buffer(sizeof z, z), bc = buffer(sizeof c2w, c2w), bz64 = buffer(sizeof z64, z64),
           bc64 = buffer(sizeof c2w64, c2w64), brgb = buffer(sizeof big, big), brgb64 = buffer(2 * sizeof big, NULL);
    const size_t zs[2] = {B, 4}, zs_wide[2] = {B, 5}, cs[3] = {B, 3, 4}, rs[3] = {B, S * S, 3};
    graf_tensor tz = dense(bz, 0, GRAF_DTYPE_FLOAT32, 2, zs), tc = dense(bc, 0, GRAF_DTYPE_FLOAT32, 3, cs);
    graf_tensor trgb = dense(brgb, 0, GRAF_DTYPE_FLOAT32, 3, rs);
    graf_generator_batch bt = {0};
    bt.z = &tz, bt.c2w = &tc, bt.K = S, bt.image_size = S, bt.focal = 2.0;

    CHECK_STATUS(graf_generator_forward(g, &bt, &trgb), GRAF_SUCCESS);
    CHECK_STATUS(graf_generator_backward(g, &bt, &trgb), GRAF_SUCCESS);

    /* z: float64, the wrong width, not dense */
    graf_tensor z64t = dense(bz64, 0, GRAF_DTYPE_FLOAT64, 2, zs);
    bt.z = &z64t;
    expect(graf_generator_forward(g, &bt, &trgb), GRAF_ERROR_DTYPE_MISMATCH, "z is float64", "z float64");
    expect(graf_generator_backward(g, &bt, &trgb), GRAF_ERROR_DTYPE_MISMATCH, "float32", "z float64 (backward)");
    graf_tensor zw = dense(bz, 0, GRAF_DTYPE_FLOAT32, 2, zs_wide);
    bt.z = &zw;
    expect(graf_generator_forward(g, &bt, &trgb), GRAF_ERROR_SHAPE_MISMATCH, "z must be dense [B, 4]", "z width");
    graf_tensor zgap = tz;
    zgap.strides[0] = 8; /* rows 8 floats apart: a column slice of a wider array */
    bt.z = &zgap;
    expect(graf_generator_forward(g, &bt, &trgb), GRAF_ERROR_SHAPE_MISMATCH, "dense", "z strided");
    bt.z = &tz;

    /* c2w float64 */
    graf_tensor c64t = dense(bc64, 0, GRAF_DTYPE_FLOAT64, 3, cs);
    bt.c2w = &c64t;
    expect(graf_generator_forward(g, &bt, &trgb), GRAF_ERROR_DTYPE_MISMATCH, "c2w", "c2w float64");
    bt.c2w = &tc;

    /* rgb / d_rgb: NULL, float64, the wrong size, aliasing z */
    expect(graf_generator_forward(g, &bt, NULL), GRAF_ERROR_NULL_HANDLE, "'rgb' is NULL", "rgb NULL");
    graf_tensor r64 = dense(brgb64, 0, GRAF_DTYPE_FLOAT64, 3, rs);
    expect(graf_generator_forward(g, &bt, &r64), GRAF_ERROR_DTYPE_MISMATCH, "'rgb' must be float32", "rgb float64");
    expect(graf_generator_backward(g, &bt, &r64), GRAF_ERROR_DTYPE_MISMATCH, "'d_rgb' must be float32",
           "d_rgb float64");
    const size_t rs_small[3] = {B, S * S, 2};
    graf_tensor rsmall = dense(brgb, 0, GRAF_DTYPE_FLOAT32, 3, rs_small);
    expect(graf_generator_forward(g, &bt, &rsmall), GRAF_ERROR_SHAPE_MISMATCH, "'rgb' must be dense", "rgb shape");
    graf_tensor ralias = dense(bz, 0, GRAF_DTYPE_FLOAT32, 3, rs); /* 24 floats over z's 8 */
    expect(graf_generator_forward(g, &bt, &ralias), GRAF_ERROR_INVALID_ARGUMENT, "'rgb' overlaps", "rgb aliases z");
    graf_tensor ralias_c = dense(bc, 0, GRAF_DTYPE_FLOAT32, 3, rs);
    expect(graf_generator_backward(g, &bt, &ralias_c), GRAF_ERROR_INVALID_ARGUMENT, "'d_rgb' overlaps",
           "d_rgb aliases c2w");
    /* and the good batch still works after all the refusals */
    CHECK_STATUS(graf_generator_forward(g, &bt, &trgb), GRAF_SUCCESS);

    cl_mem all[] = {bz, bc, bz64, bc64, brgb, brgb64};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
    graf_generator_release(g);
    graf_context_release(ctx);
    return check_report("test_generator");
}
