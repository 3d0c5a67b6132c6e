/* test_cameras.c — the C wrappers of rng, poses, rays and patch: argument
 * validation (named statuses and messages, nothing enqueued on failure),
 * the host-only patch-scale schedule, and a few exact results.
 * (The thorough float64-torch comparisons are in tests/test_{rng,poses,rays,patch}.py.) */
#include "check.h"

#include <math.h>
#include <string.h>

static graf_context *ctx;
static cl_context clctx;
static cl_command_queue queue;

static cl_mem buffer(size_t bytes, const void *init)
{
    cl_int err;
    cl_mem m = clCreateBuffer(clctx, init ? CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR : CL_MEM_READ_WRITE,
                              bytes, (void *)init, &err);
    CHECK(err == CL_SUCCESS);
    return m;
}

static void read(cl_mem m, size_t bytes, void *out)
{
    CHECK(clEnqueueReadBuffer(queue, m, CL_TRUE, 0, bytes, out, 0, NULL, NULL) == CL_SUCCESS);
}

/* The last error names the argument. */
#define CHECK_MSG(text) CHECK(strstr(graf_context_last_error(ctx), (text)) != NULL)

/* Equal as numbers (−0 == 0). */
static int same(const float *a, const float *b, int n)
{
    for (int i = 0; i < n; ++i)
        if (a[i] != b[i]) return 0;
    return 1;
}

static graf_tensor t3(cl_mem m, size_t a, size_t b, size_t c)
{
    graf_tensor t = graf_tensor_2d(m, 0, GRAF_DTYPE_FLOAT32, a, b);
    t.ndim = 3;
    t.shape[2] = c;
    return t;
}

static void test_rng(void)
{
    /* Known answer: seed 0, stream 0, counter 0 is Philox(ctr 0, key 0). */
    cl_mem raw = buffer(64, NULL);
    CHECK_STATUS(graf_rng_philox_raw(ctx, 0, 0, 0, raw, 16, 4, NULL), GRAF_SUCCESS);
    cl_uint words[16];
    read(raw, sizeof words, words);
    CHECK(words[4] == 0x6627e8d5u && words[5] == 0xe169c58du && words[6] == 0xbc57ac4cu &&
          words[7] == 0x9b00dbd8u);
    /* float32 uniforms are the raw words' top 24 bits, at any counter. */
    cl_mem u = buffer(11 * 4, NULL);
    graf_tensor ut = graf_tensor_1d(u, 4, GRAF_DTYPE_FLOAT32, 10);
    CHECK_STATUS(graf_rng_uniform(ctx, 77, 5, 3, &ut, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_rng_philox_raw(ctx, 77, 5, 3, raw, 0, 10, NULL), GRAF_SUCCESS);
    float uf[11];
    read(u, sizeof uf, uf);
    read(raw, sizeof words, words);
    int bad = 0;
    for (int i = 0; i < 10; ++i) bad += uf[1 + i] != (float)(words[i] >> 8) * 0x1.0p-24f;
    CHECK(bad == 0);

    CHECK_STATUS(graf_rng_philox_raw(ctx, 0, 0, 0, raw, 2, 4, NULL), GRAF_ERROR_MISALIGNED);
    CHECK_STATUS(graf_rng_philox_raw(ctx, 0, 0, 0, raw, 8, 15, NULL), GRAF_ERROR_BUFFER_TOO_SMALL);
    CHECK_MSG("'buffer'");
    CHECK_STATUS(graf_rng_philox_raw(ctx, 0, 0, 0, NULL, 0, 1, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_rng_philox_raw(ctx, 0, 0, 0, raw, 8, SIZE_MAX / 2, NULL), GRAF_ERROR_SIZE_OVERFLOW);
    graf_tensor big = graf_tensor_1d(u, 0, GRAF_DTYPE_FLOAT32, 12);
    CHECK_STATUS(graf_rng_normal(ctx, 1, 0, 0, &big, NULL), GRAF_ERROR_BUFFER_TOO_SMALL);
    CHECK_STATUS(graf_rng_uniform(NULL, 1, 0, 0, &ut, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_rng_uniform(ctx, 1, 0, 0, NULL, NULL), GRAF_ERROR_NULL_HANDLE);
    clReleaseMemObject(raw);
    clReleaseMemObject(u);
}

static void test_poses(void)
{
    const graf_pose_ranges ok = {0.0, 1.0, 0.0, 0.45642, 10.0, 10.0};
    cl_mem mu = buffer(4 * 3 * 4, NULL), mc = buffer(4 * 16 * 8, NULL);
    graf_tensor uni = graf_tensor_2d(mu, 0, GRAF_DTYPE_FLOAT32, 4, 3);
    graf_tensor c2w = t3(mc, 4, 3, 4);
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &ok, &uni, &c2w, NULL), GRAF_SUCCESS);

    graf_pose_ranges r = ok;
    r.vmax = 1.5;
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &r, &uni, &c2w, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_MSG("vmax");
    r = ok;
    r.rmin = 0.0;
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &r, &uni, &c2w, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    r = ok;
    r.umin = 2.0;
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &r, &uni, &c2w, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    r = ok;
    r.rmax = NAN;
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &r, &uni, &c2w, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_poses_from_uniforms(ctx, NULL, &uni, &c2w, NULL), GRAF_ERROR_NULL_HANDLE);
    graf_tensor bad = t3(mc, 4, 3, 3);
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &ok, &uni, &bad, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("'c2w'");
    bad = t3(mc, 3, 3, 4);
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &ok, &uni, &bad, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    bad = graf_tensor_2d(mu, 0, GRAF_DTYPE_FLOAT32, 3, 4);
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &ok, &bad, &c2w, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("'uniforms'");
    graf_tensor c64 = c2w;
    c64.dtype = GRAF_DTYPE_FLOAT64;
    CHECK_STATUS(graf_poses_from_uniforms(ctx, &ok, &uni, &c64, NULL), GRAF_ERROR_DTYPE_MISMATCH);

    /* poses_sample checks everything before drawing: the scratch stays as it was. */
    float poison[12];
    for (int i = 0; i < 12; ++i) poison[i] = -7.0f;
    CHECK(clEnqueueWriteBuffer(queue, mu, CL_TRUE, 0, sizeof poison, poison, 0, NULL, NULL) == 0);
    bad = t3(mc, 4, 2, 4);
    CHECK_STATUS(graf_poses_sample(ctx, 1, 0, 0, &ok, &uni, &bad, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    float after[12];
    read(mu, sizeof after, after);
    CHECK(memcmp(after, poison, sizeof after) == 0);
    graf_tensor c44 = t3(mc, 4, 4, 4);
    CHECK_STATUS(graf_poses_sample(ctx, 1, 0, 0, &ok, &uni, &c44, NULL), GRAF_SUCCESS);
    float m[64];
    read(mc, sizeof m, m);
    int rows_ok = 1, finite = 1;
    for (int b = 0; b < 4; ++b) {
        rows_ok &= m[16 * b + 12] == 0 && m[16 * b + 13] == 0 && m[16 * b + 14] == 0 && m[16 * b + 15] == 1;
        float r2 = m[16 * b + 3] * m[16 * b + 3] + m[16 * b + 7] * m[16 * b + 7] + m[16 * b + 11] * m[16 * b + 11];
        finite &= fabsf(sqrtf(r2) - 10.0f) < 1e-4f && m[16 * b + 11] >= 0.0f; /* upper hemisphere */
    }
    CHECK(rows_ok && finite);

    /* From angles: azimuth 0°, polar 90°, radius 2 → eye (2,0,0), x = (0,1,0), y = (0,0,1), z = (1,0,0). */
    const float az[1] = {0.0f}, po[1] = {90.0f}, rad[1] = {2.0f};
    cl_mem ma = buffer(4, az), mp = buffer(4, po), mr = buffer(4, rad);
    graf_tensor ta = graf_tensor_1d(ma, 0, GRAF_DTYPE_FLOAT32, 1), tp = graf_tensor_1d(mp, 0, GRAF_DTYPE_FLOAT32, 1),
                tr = graf_tensor_1d(mr, 0, GRAF_DTYPE_FLOAT32, 1), one = t3(mc, 1, 3, 4);
    CHECK_STATUS(graf_poses_from_angles(ctx, &ta, &tp, &tr, &one, NULL), GRAF_SUCCESS);
    read(mc, 12 * 4, m);
    const float want[12] = {0, 0, 1, 2, 1, 0, 0, 0, 0, 1, 0, 0};
    CHECK(same(m, want, 12));
    /* Polar 0°: a pole, x = y = 0 exactly (GRAF's eps), z = e_z. */
    const float pole[1] = {0.0f};
    CHECK(clEnqueueWriteBuffer(queue, mp, CL_TRUE, 0, 4, pole, 0, NULL, NULL) == 0);
    CHECK_STATUS(graf_poses_from_angles(ctx, &ta, &tp, &tr, &one, NULL), GRAF_SUCCESS);
    read(mc, 12 * 4, m);
    const float want_pole[12] = {0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 2};
    CHECK(same(m, want_pole, 12));
    graf_tensor two = graf_tensor_1d(mc, 0, GRAF_DTYPE_FLOAT32, 2);
    CHECK_STATUS(graf_poses_from_angles(ctx, &ta, &tp, &two, &one, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("'radius'");
    clReleaseMemObject(ma);
    clReleaseMemObject(mp);
    clReleaseMemObject(mr);
    clReleaseMemObject(mu);
    clReleaseMemObject(mc);
}

static void test_rays(void)
{
    const float eye[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 5}; /* R = I, camera at (0,0,5) */
    cl_mem mc = buffer(sizeof eye, eye), mo = buffer(2 * 6 * 3 * 4, NULL), md = buffer(2 * 6 * 3 * 4, NULL);
    graf_tensor c2w = t3(mc, 1, 3, 4), o = t3(mo, 1, 6, 3), d = t3(md, 1, 6, 3);
    CHECK_STATUS(graf_rays_full(ctx, &c2w, 2, 3, 2.0, &o, &d, NULL), GRAF_SUCCESS);
    float dirs[18];
    read(md, sizeof dirs, dirs);
    /* Pixel (i=0, j=0): ((0 − 1.5)/2, −(0 − 1)/2, −1); pixel (i=2, j=1): (0.25, 0, −1). */
    CHECK(dirs[0] == -0.75f && dirs[1] == 0.5f && dirs[2] == -1.0f);
    CHECK(dirs[15] == 0.25f && dirs[16] == 0.0f && dirs[17] == -1.0f);

    CHECK_STATUS(graf_rays_full(ctx, &c2w, 0, 3, 2.0, &o, &d, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_MSG("'H'");
    CHECK_STATUS(graf_rays_full(ctx, &c2w, 2, 3, 0.0, &o, &d, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_MSG("'focal'");
    CHECK_STATUS(graf_rays_full(ctx, &c2w, 2, 3, NAN, &o, &d, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_rays_full(ctx, &c2w, 3, 3, 2.0, &o, &d, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("'rays_o'");
    graf_tensor d64 = d;
    d64.dtype = GRAF_DTYPE_FLOAT64;
    CHECK_STATUS(graf_rays_full(ctx, &c2w, 2, 3, 2.0, &o, &d64, NULL), GRAF_ERROR_DTYPE_MISMATCH);

    const float p[3] = {1.0f, 0.0f, 0.0f};
    cl_mem mp = buffer(sizeof p, p);
    graf_tensor params = graf_tensor_2d(mp, 0, GRAF_DTYPE_FLOAT32, 1, 3);
    graf_tensor o4 = t3(mo, 1, 4, 3), d4 = t3(md, 1, 4, 3);
    CHECK_STATUS(graf_rays_patch(ctx, &c2w, &params, 2, 3, 2.0, 2, &o4, &d4, NULL), GRAF_SUCCESS);
    read(md, 12 * 4, dirs);
    /* s = 1, K = 2: the patch corners are the image corners (i ∈ {0, 2}, j ∈ {0, 1}). */
    CHECK(dirs[0] == -0.75f && dirs[1] == 0.5f && dirs[9] == 0.25f && dirs[10] == 0.0f);
    CHECK_STATUS(graf_rays_patch(ctx, &c2w, &params, 2, 3, 2.0, 0, &o4, &d4, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_MSG("'K'");
    CHECK_STATUS(graf_rays_patch(ctx, &c2w, &params, 2, 3, 2.0, 3, &o4, &d4, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    graf_tensor p2 = graf_tensor_2d(mp, 0, GRAF_DTYPE_FLOAT32, 1, 2);
    CHECK_STATUS(graf_rays_patch(ctx, &c2w, &p2, 2, 3, 2.0, 2, &o4, &d4, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("'params'");

    graf_tensor pu = graf_tensor_2d(mo, 0, GRAF_DTYPE_FLOAT32, 2, 3), pp = graf_tensor_2d(md, 0, GRAF_DTYPE_FLOAT32, 2, 3);
    CHECK_STATUS(graf_patch_params(ctx, 0.25, 1.0, &pu, &pp, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_patch_params(ctx, 0.8, 0.5, &pu, &pp, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_MSG("min_scale");
    CHECK_STATUS(graf_patch_params(ctx, 0.0, 1.0, &pu, &pp, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_patch_params(ctx, 0.5, 1.5, &pu, &pp, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    clReleaseMemObject(mc);
    clReleaseMemObject(mo);
    clReleaseMemObject(md);
    clReleaseMemObject(mp);
}

static void test_min_scale(void)
{
    double s = 0;
    CHECK_STATUS(graf_patch_min_scale(0, 0.25, 1.0, 0.0025, &s), GRAF_SUCCESS);
    CHECK(s == 0.9);
    CHECK_STATUS(graf_patch_min_scale(50000, 0.25, 1.0, 0.0025, &s), GRAF_SUCCESS);
    CHECK(fabs(s - exp(-0.375)) < 1e-15 && fabs(s - 0.69) < 0.005);
    CHECK_STATUS(graf_patch_min_scale(100999, 0.25, 1.0, 0.0025, &s), GRAF_SUCCESS);
    CHECK(fabs(s - exp(-0.75)) < 1e-15 && fabs(s - 0.47) < 0.005);
    CHECK_STATUS(graf_patch_min_scale(184999, 0.25, 1.0, 0.0025, &s), GRAF_SUCCESS);
    CHECK(s > 0.25);
    CHECK_STATUS(graf_patch_min_scale(185000, 0.25, 1.0, 0.0025, &s), GRAF_SUCCESS);
    CHECK(s == 0.25);
    CHECK_STATUS(graf_patch_min_scale(100000, 0.125, 1.0, 0.0019, &s), GRAF_SUCCESS);
    CHECK(fabs(s - 0.57) < 0.005);
    CHECK_STATUS(graf_patch_min_scale(7, 0.95, 1.0, -1.0, &s), GRAF_SUCCESS);
    CHECK(s == 0.95); /* annealing off: min_scale, no 0.9 cap */
    CHECK_STATUS(graf_patch_min_scale(0, 0.5, 0.25, 0.0025, &s), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_patch_min_scale(0, 0.25, 1.0, INFINITY, &s), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_patch_min_scale(0, 0.25, 1.0, 0.0025, NULL), GRAF_ERROR_NULL_HANDLE);
}

static void test_patch(void)
{
    /* One 2×2 grey image [0 255; 255 0] (u8) → [−1 1; 1 −1] at s = 1, K = 2. */
    const unsigned char img[8] = {9, 9, 9, 0, 255, 255, 0, 9};
    cl_mem mi = buffer(sizeof img, img), mo = buffer(4 * 4 * 2, NULL);
    const float p[3] = {1.0f, 0.0f, 0.0f};
    cl_mem mp = buffer(sizeof p, p);
    graf_tensor params = graf_tensor_2d(mp, 0, GRAF_DTYPE_FLOAT32, 1, 3);
    graf_tensor out = t3(mo, 1, 1, 2);
    out.ndim = 4;
    out.shape[3] = 2;
    const size_t nhwc[4] = {1, 2, 2, 1};
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, nhwc, &params, NULL, 0, &out, NULL), GRAF_SUCCESS);
    float v[4];
    read(mo, sizeof v, v);
    CHECK(v[0] == -1.0f && v[1] == 1.0f && v[2] == 1.0f && v[3] == -1.0f);
    /* Same through an index buffer at a non-zero offset. */
    const cl_uint idx[3] = {7, 0, 7};
    cl_mem mx = buffer(sizeof idx, idx);
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, nhwc, &params, mx, 4, &out, NULL), GRAF_SUCCESS);
    read(mo, sizeof v, v);
    CHECK(v[0] == -1.0f && v[3] == -1.0f);

    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 5, nhwc, &params, NULL, 0, &out, NULL), GRAF_ERROR_BUFFER_TOO_SMALL);
    CHECK_MSG("'images'");
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, nhwc, &params, mx, 2, &out, NULL), GRAF_ERROR_MISALIGNED);
    CHECK_MSG("'indices'");
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, nhwc, &params, mx, 12, &out, NULL), GRAF_ERROR_BUFFER_TOO_SMALL);
    const size_t empty[4] = {1, 0, 2, 1};
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, empty, &params, NULL, 0, &out, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    graf_tensor rect = out;
    rect.shape[3] = 1;
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, nhwc, &params, NULL, 0, &rect, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("'out'");
    graf_tensor p2 = graf_tensor_2d(mo, 0, GRAF_DTYPE_FLOAT32, 2, 3), out2 = out;
    out2.shape[0] = 2;
    out2.shape[2] = out2.shape[3] = 1;
    CHECK_STATUS(graf_patch_extract_u8(ctx, mi, 3, nhwc, &p2, NULL, 0, &out2, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_MSG("B=2 > N=1");

    /* Float images: dtype must match params; shape must be 4-D. */
    const float fimg[4] = {-1, 1, 1, -1};
    cl_mem mf = buffer(sizeof fimg, fimg);
    graf_tensor images = t3(mf, 1, 2, 2);
    images.ndim = 4;
    images.shape[3] = 1;
    CHECK_STATUS(graf_patch_extract(ctx, &images, &params, NULL, 0, &out, NULL), GRAF_SUCCESS);
    read(mo, sizeof v, v);
    CHECK(v[0] == -1.0f && v[1] == 1.0f && v[2] == 1.0f && v[3] == -1.0f);
    graf_tensor i64 = images;
    i64.dtype = GRAF_DTYPE_FLOAT64;
    i64.shape[0] = 0; /* empty, so the buffer size is not what fails */
    CHECK_STATUS(graf_patch_extract(ctx, &i64, &params, NULL, 0, &out, NULL), GRAF_ERROR_DTYPE_MISMATCH);
    graf_tensor i3 = t3(mf, 1, 2, 2);
    CHECK_STATUS(graf_patch_extract(ctx, &i3, &params, NULL, 0, &out, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_STATUS(graf_patch_extract(NULL, &images, &params, NULL, 0, &out, NULL), GRAF_ERROR_NULL_HANDLE);
    clReleaseMemObject(mi);
    clReleaseMemObject(mo);
    clReleaseMemObject(mp);
    clReleaseMemObject(mx);
    clReleaseMemObject(mf);
}

int main(void)
{
    test_min_scale(); /* host only */
    ctx = test_context_or_skip();
    clctx = graf_context_cl_context(ctx);
    queue = graf_context_queue(ctx);
    test_rng();
    test_poses();
    test_rays();
    test_patch();
    CHECK_STATUS(graf_context_finish(ctx), GRAF_SUCCESS);
    graf_context_release(ctx);
    return check_report("test_cameras");
}
