/* test_rendering.c — the C wrappers of encoding, sampling and compositing:
 * argument validation (named statuses, never an abort), strided views,
 * optional tensors, and the compositing backward against central finite
 * differences of its own forward in float64. (The torch comparisons are in
 * tests/test_{encoding,sampling,compositing}.py.) */
#include "check.h"

#include <math.h>
#include <string.h>

static graf_context *ctx;

static cl_mem upload(const void *host, size_t bytes)
{
    cl_int err;
    cl_mem m = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR,
                              bytes, (void *)host, &err);
    CHECK(err == CL_SUCCESS);
    return m;
}

static void download(cl_mem m, void *host, size_t bytes)
{
    CHECK(clEnqueueReadBuffer(graf_context_queue(ctx), m, CL_TRUE, 0, bytes, host, 0, NULL, NULL) ==
          CL_SUCCESS);
}

static graf_tensor t3(cl_mem b, graf_dtype dt, size_t a, size_t c, size_t d)
{
    graf_tensor t = graf_tensor_2d(b, 0, dt, a, c);
    t.ndim = 3;
    t.shape[2] = d;
    return t;
}

/* ------------------------------------------------------------- encoding */
static void test_posenc(void)
{
    enum { M = 5, L = 4, W = 3 + 6 * L, XS = 4, OS = 40, COL = 7 };
    float x[M * XS], out[M * OS];
    for (int i = 0; i < M * XS; ++i) x[i] = (float)(i * 0.37 - 3.0);
    for (int i = 0; i < M * OS; ++i) out[i] = -5.0f;
    cl_mem bx = upload(x, sizeof x), bo = upload(out, sizeof out);
    /* x: columns 1..3 of [M,4]; out: columns [7, 7+27) of [M,40]. */
    graf_tensor tx = graf_tensor_2d(bx, 1 * sizeof(float), GRAF_DTYPE_FLOAT32, M, 3);
    tx.strides[0] = XS;
    tx.strides[1] = 1;
    graf_tensor to = graf_tensor_2d(bo, COL * sizeof(float), GRAF_DTYPE_FLOAT32, M, W);
    to.strides[0] = OS;
    to.strides[1] = 1;
    CHECK_STATUS(graf_posenc_forward(ctx, NULL, L, &tx, &to, NULL), GRAF_SUCCESS);
    download(bo, out, sizeof out);
    int bad = 0;
    for (int m = 0; m < M; ++m)
        for (int c = 0; c < OS; ++c) {
            double want = -5.0;
            if (c >= COL && c < COL + W) {
                int j = c - COL;
                if (j < 3) want = x[m * XS + 1 + j];
                else {
                    int k = (j - 3) / 6, r = (j - 3) % 6;
                    double a = ldexp((double)x[m * XS + 1 + r % 3], k);
                    want = r < 3 ? sin(a) : cos(a);
                }
            }
            if (!(fabs(out[m * OS + c] - want) <= 1e-6)) bad++;
        }
    CHECK(bad == 0);

    /* Validation: each names its argument and returns a status. */
    CHECK_STATUS(graf_posenc_forward(ctx, NULL, 65, &tx, &to, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_posenc_forward(ctx, NULL, L + 1, &tx, &to, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'out'") != NULL);
    graf_tensor overlap = to;
    overlap.strides[0] = W - 1;
    CHECK_STATUS(graf_posenc_forward(ctx, NULL, L, &tx, &overlap, NULL), GRAF_ERROR_NOT_CONTIGUOUS);
    double out64[M * W] = {0};
    cl_mem b64 = upload(out64, sizeof out64);
    graf_tensor wrong_dtype = graf_tensor_2d(b64, 0, GRAF_DTYPE_FLOAT64, M, W);
    CHECK_STATUS(graf_posenc_forward(ctx, NULL, L, &tx, &wrong_dtype, NULL), GRAF_ERROR_DTYPE_MISMATCH);
    clReleaseMemObject(b64);
    CHECK_STATUS(graf_posenc_forward(ctx, NULL, L, NULL, &to, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_posenc_forward(NULL, NULL, L, &tx, &to, NULL), GRAF_ERROR_NULL_HANDLE);
    clReleaseMemObject(bx);
    clReleaseMemObject(bo);
}

/* ------------------------------------------------------------- sampling */
static void test_sampling(void)
{
    enum { R = 3, N = 5, NW = 7 };
    float o[R * 3] = {0, 0, 9.5f, 0, 10.5f, 0, 10, 0, 0}, d[R * 3];
    for (int r = 0; r < R; ++r)
        for (int c = 0; c < 3; ++c) d[3 * r + c] = -o[3 * r + c] / sqrtf(o[3 * r] * o[3 * r] + o[3 * r + 1] * o[3 * r + 1] + o[3 * r + 2] * o[3 * r + 2]);
    float z[R * N] = {0}, pts[R * N * 3] = {0}, vd[R * 3] = {0};
    cl_mem bo = upload(o, sizeof o), bd = upload(d, sizeof d), bz = upload(z, sizeof z),
           bp = upload(pts, sizeof pts), bv = upload(vd, sizeof vd);
    graf_tensor to = graf_tensor_2d(bo, 0, GRAF_DTYPE_FLOAT32, R, 3);
    graf_tensor td = graf_tensor_2d(bd, 0, GRAF_DTYPE_FLOAT32, R, 3);
    graf_tensor tz = graf_tensor_2d(bz, 0, GRAF_DTYPE_FLOAT32, R, N);
    graf_tensor tp = t3(bp, GRAF_DTYPE_FLOAT32, R, N, 3);
    graf_tensor tv = graf_tensor_2d(bv, 0, GRAF_DTYPE_FLOAT32, R, 3);
    CHECK_STATUS(graf_sample_stratified(ctx, NULL, 7.5, 12.5, 0, 10.5, &to, &td, NULL, &tz, &tp, &tv, NULL),
                 GRAF_SUCCESS);
    download(bz, z, sizeof z);
    download(bv, vd, sizeof vd);
    for (int r = 0; r < R; ++r) {
        double radius = sqrt((double)o[3 * r] * o[3 * r] + (double)o[3 * r + 1] * o[3 * r + 1] +
                             (double)o[3 * r + 2] * o[3 * r + 2]);
        double shift = 10.5 - radius;
        for (int i = 0; i < N; ++i)
            CHECK(fabs(z[r * N + i] - (7.5 - shift + 5.0 * i / (N - 1))) <= 2e-6);
        CHECK(fabs(vd[3 * r] - d[3 * r]) <= 1e-6);
    }
    CHECK_STATUS(graf_sample_stratified(ctx, NULL, NAN, 12.5, 0, 0, &to, &td, NULL, &tz, &tp, &tv, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_sample_stratified(ctx, NULL, 1, 2, 0, 0, &to, &td, &tv, &tz, &tp, &tv, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'u'") != NULL);
    CHECK_STATUS(graf_sample_stratified(ctx, NULL, 1, 2, 0, 0, &to, &td, NULL, &tz, &tz, &tv, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);

    /* sample_pdf over the strided view weights[:, 1:-1] of a [R, NW] buffer:
     * all-zero weights → the pdf is uniform → det samples are linspace over the bins. */
    float w[R * NW], bins[R * (NW - 1)], s[R * 4] = {0};
    memset(w, 0, sizeof w);
    for (int r = 0; r < R; ++r)
        for (int j = 0; j < NW - 1; ++j) bins[r * (NW - 1) + j] = 2.0f + j;
    cl_mem bw = upload(w, sizeof w), bb = upload(bins, sizeof bins), bs = upload(s, sizeof s);
    graf_tensor tw = graf_tensor_2d(bw, sizeof(float), GRAF_DTYPE_FLOAT32, R, NW - 2);
    tw.strides[0] = NW;
    tw.strides[1] = 1;
    graf_tensor tb = graf_tensor_2d(bb, 0, GRAF_DTYPE_FLOAT32, R, NW - 1);
    graf_tensor ts = graf_tensor_2d(bs, 0, GRAF_DTYPE_FLOAT32, R, 4);
    CHECK_STATUS(graf_sample_pdf(ctx, NULL, &tb, &tw, NULL, &ts, NULL), GRAF_SUCCESS);
    download(bs, s, sizeof s);
    for (int r = 0; r < R; ++r)
        for (int i = 0; i < 4; ++i) CHECK(fabs(s[r * 4 + i] - (2.0 + 5.0 * i / 3.0)) <= 2e-6);
    graf_tensor short_bins = graf_tensor_2d(bb, 0, GRAF_DTYPE_FLOAT32, R, NW - 2);
    CHECK_STATUS(graf_sample_pdf(ctx, NULL, &short_bins, &tw, NULL, &ts, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'bins'") != NULL);

    /* sample_merge: [3 1] and [2] → [1 2 3] per row. */
    float a[R * 2] = {3, 1, 5, 4, 0, -1}, b[R] = {2, 6, -2}, m[R * 3] = {0};
    cl_mem ba = upload(a, sizeof a), bbb = upload(b, sizeof b), bm = upload(m, sizeof m);
    graf_tensor ta = graf_tensor_2d(ba, 0, GRAF_DTYPE_FLOAT32, R, 2);
    graf_tensor tbb = graf_tensor_2d(bbb, 0, GRAF_DTYPE_FLOAT32, R, 1);
    graf_tensor tm = graf_tensor_2d(bm, 0, GRAF_DTYPE_FLOAT32, R, 3);
    CHECK_STATUS(graf_sample_merge(ctx, NULL, &ta, &tbb, &tm, NULL), GRAF_SUCCESS);
    download(bm, m, sizeof m);
    const float want[R * 3] = {1, 2, 3, 4, 5, 6, -2, -1, 0};
    CHECK(memcmp(m, want, sizeof want) == 0);
    CHECK_STATUS(graf_sample_merge(ctx, NULL, &ta, &tbb, &ta, NULL), GRAF_ERROR_SHAPE_MISMATCH);

    cl_mem all[] = {bo, bd, bz, bp, bv, bw, bb, bs, ba, bbb, bm};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
}

/* ---------------------------------------------------------- compositing */
enum { CR = 3, CN = 6 };

typedef struct scene {
    double raw[CR * CN * 4], z[CR * CN], d[CR * 3], noise[CR * CN];
    double g_rgb[CR * 3], g_depth[CR], g_acc[CR], g_disp[CR];
} scene;

/* L = Σ g·outputs for the current raw, through graf_composite_forward. */
static double loss(const scene *s, const graf_build_options *o, int with_noise)
{
    double rgb[CR * 3] = {0}, depth[CR] = {0}, acc[CR] = {0}, disp[CR] = {0};
    cl_mem braw = upload(s->raw, sizeof s->raw), bz = upload(s->z, sizeof s->z),
           bd = upload(s->d, sizeof s->d), bn = upload(s->noise, sizeof s->noise),
           brgb = upload(rgb, sizeof rgb), bdep = upload(depth, sizeof depth),
           bacc = upload(acc, sizeof acc), bdisp = upload(disp, sizeof disp);
    graf_tensor traw = t3(braw, GRAF_DTYPE_FLOAT64, CR, CN, 4);
    graf_tensor tz = graf_tensor_2d(bz, 0, GRAF_DTYPE_FLOAT64, CR, CN);
    graf_tensor td = graf_tensor_2d(bd, 0, GRAF_DTYPE_FLOAT64, CR, 3);
    graf_tensor tn = graf_tensor_2d(bn, 0, GRAF_DTYPE_FLOAT64, CR, CN);
    graf_tensor trgb = graf_tensor_2d(brgb, 0, GRAF_DTYPE_FLOAT64, CR, 3);
    graf_tensor tdep = graf_tensor_1d(bdep, 0, GRAF_DTYPE_FLOAT64, CR);
    graf_tensor tacc = graf_tensor_1d(bacc, 0, GRAF_DTYPE_FLOAT64, CR);
    graf_tensor tdisp = graf_tensor_1d(bdisp, 0, GRAF_DTYPE_FLOAT64, CR);
    CHECK_STATUS(graf_composite_forward(ctx, o, &traw, &tz, &td, with_noise ? &tn : NULL, &trgb,
                                        &tdep, &tacc, &tdisp, NULL, NULL),
                 GRAF_SUCCESS);
    download(brgb, rgb, sizeof rgb);
    download(bdep, depth, sizeof depth);
    download(bacc, acc, sizeof acc);
    download(bdisp, disp, sizeof disp);
    double l = 0;
    for (int r = 0; r < CR; ++r) {
        for (int c = 0; c < 3; ++c) l += s->g_rgb[3 * r + c] * rgb[3 * r + c];
        l += s->g_depth[r] * depth[r] + s->g_acc[r] * acc[r] + s->g_disp[r] * disp[r];
    }
    cl_mem all[] = {braw, bz, bd, bn, brgb, bdep, bacc, bdisp};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
    return l;
}

static void make_scene(scene *s)
{
    unsigned state = 12345u;
#define RND() ((state = state * 1103515245u + 12345u), ((state >> 8) & 0xffff) / 65536.0)
    for (int i = 0; i < CR * CN * 4; ++i) s->raw[i] = 4 * RND() - 2;
    for (int r = 0; r < CR; ++r) {
        for (int i = 0; i < CN; ++i) s->z[r * CN + i] = 2.0 + i * 0.7 + 0.3 * RND();
        s->d[3 * r] = 0.3 * RND();
        s->d[3 * r + 1] = -0.2;
        s->d[3 * r + 2] = -1.0;
        for (int c = 0; c < 3; ++c) s->g_rgb[3 * r + c] = 2 * RND() - 1;
        s->g_depth[r] = 2 * RND() - 1;
        s->g_acc[r] = 2 * RND() - 1;
        s->g_disp[r] = 2 * RND() - 1;
    }
    for (int i = 0; i < CR * CN; ++i) {
        s->noise[i] = 0.5 * RND() - 0.25;
        double *sig = &s->raw[4 * i + 3]; /* keep σ_raw + noise off the ReLU kink */
        while (fabs(*sig + s->noise[i]) < 0.05 || fabs(*sig) < 0.05) *sig += 0.2;
    }
#undef RND
}

static void test_composite_gradient(unsigned features)
{
    scene s;
    make_scene(&s);
    graf_build_options o = graf_build_options_default();
    o.dtype = GRAF_DTYPE_FLOAT64;
    o.features = features;
    const int noise = (features & GRAF_FEATURE_DENSITY_NOISE) != 0;

    double d_raw[CR * CN * 4] = {0};
    cl_mem braw = upload(s.raw, sizeof s.raw), bz = upload(s.z, sizeof s.z),
           bd = upload(s.d, sizeof s.d), bn = upload(s.noise, sizeof s.noise),
           bg = upload(s.g_rgb, sizeof s.g_rgb), bgd = upload(s.g_depth, sizeof s.g_depth),
           bga = upload(s.g_acc, sizeof s.g_acc), bgp = upload(s.g_disp, sizeof s.g_disp),
           bout = upload(d_raw, sizeof d_raw);
    graf_tensor traw = t3(braw, GRAF_DTYPE_FLOAT64, CR, CN, 4);
    graf_tensor tz = graf_tensor_2d(bz, 0, GRAF_DTYPE_FLOAT64, CR, CN);
    graf_tensor td = graf_tensor_2d(bd, 0, GRAF_DTYPE_FLOAT64, CR, 3);
    graf_tensor tn = graf_tensor_2d(bn, 0, GRAF_DTYPE_FLOAT64, CR, CN);
    graf_tensor tg = graf_tensor_2d(bg, 0, GRAF_DTYPE_FLOAT64, CR, 3);
    graf_tensor tgd = graf_tensor_1d(bgd, 0, GRAF_DTYPE_FLOAT64, CR);
    graf_tensor tga = graf_tensor_1d(bga, 0, GRAF_DTYPE_FLOAT64, CR);
    graf_tensor tgp = graf_tensor_1d(bgp, 0, GRAF_DTYPE_FLOAT64, CR);
    graf_tensor tout = t3(bout, GRAF_DTYPE_FLOAT64, CR, CN, 4);
    CHECK_STATUS(graf_composite_backward(ctx, &o, &traw, &tz, &td, noise ? &tn : NULL, &tg, &tgd,
                                         &tga, &tgp, &tout, NULL),
                 GRAF_SUCCESS);
    download(bout, d_raw, sizeof d_raw);

    int bad = 0;
    for (int i = 0; i < CR * CN * 4; ++i) {
        const double h = 1e-6, keep = s.raw[i];
        s.raw[i] = keep + h;
        double lp = loss(&s, &o, noise);
        s.raw[i] = keep - h;
        double lm = loss(&s, &o, noise);
        s.raw[i] = keep;
        double fd = (lp - lm) / (2 * h);
        if (!(fabs(fd - d_raw[i]) <= 1e-6 * (1 + fabs(fd)))) {
            if (bad++ < 4)
                fprintf(stderr, "features 0x%x d_raw[%d]: %.10g, finite difference %.10g\n", features,
                        i, d_raw[i], fd);
        }
    }
    CHECK(bad == 0);

    /* Validation of the backward's own rules. */
    if (noise) {
        CHECK_STATUS(graf_composite_backward(ctx, &o, &traw, &tz, &td, NULL, &tg, NULL, NULL, NULL,
                                             &tout, NULL),
                     GRAF_ERROR_NULL_HANDLE);
        CHECK(strstr(graf_context_last_error(ctx), "'noise'") != NULL);
    } else {
        CHECK_STATUS(graf_composite_backward(ctx, &o, &traw, &tz, &td, &tn, &tg, NULL, NULL, NULL,
                                             &tout, NULL),
                     GRAF_ERROR_INVALID_ARGUMENT);
    }
    CHECK_STATUS(graf_composite_backward(ctx, &o, &traw, &tz, &td, noise ? &tn : NULL, &tg, NULL,
                                         NULL, NULL, &traw, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(graf_context_last_error(ctx), "overlaps 'raw'") != NULL);
    CHECK_STATUS(graf_composite_backward(ctx, &o, &traw, &tz, &td, noise ? &tn : NULL, &tgd, NULL,
                                         NULL, NULL, &tout, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'d_rgb'") != NULL);

    cl_mem all[] = {braw, bz, bd, bn, bg, bgd, bga, bgp, bout};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
}

/* Only rgb and acc requested: the NULL outputs are skipped, the inputs kept. */
static void test_composite_optional_outputs(void)
{
    scene s;
    make_scene(&s);
    double rgb[CR * 3] = {0}, acc[CR] = {0}, raw_after[CR * CN * 4];
    cl_mem braw = upload(s.raw, sizeof s.raw), bz = upload(s.z, sizeof s.z),
           bd = upload(s.d, sizeof s.d), brgb = upload(rgb, sizeof rgb), bacc = upload(acc, sizeof acc);
    graf_tensor traw = t3(braw, GRAF_DTYPE_FLOAT64, CR, CN, 4);
    graf_tensor tz = graf_tensor_2d(bz, 0, GRAF_DTYPE_FLOAT64, CR, CN);
    graf_tensor td = graf_tensor_2d(bd, 0, GRAF_DTYPE_FLOAT64, CR, 3);
    graf_tensor trgb = graf_tensor_2d(brgb, 0, GRAF_DTYPE_FLOAT64, CR, 3);
    graf_tensor tacc = graf_tensor_1d(bacc, 0, GRAF_DTYPE_FLOAT64, CR);
    CHECK_STATUS(graf_composite_forward(ctx, NULL, &traw, &tz, &td, NULL, &trgb, NULL, &tacc, NULL,
                                        NULL, NULL),
                 GRAF_SUCCESS);
    download(brgb, rgb, sizeof rgb);
    download(bacc, acc, sizeof acc);
    download(braw, raw_after, sizeof raw_after);
    CHECK(memcmp(raw_after, s.raw, sizeof s.raw) == 0);
    for (int r = 0; r < CR; ++r) { /* plain C, GRAF mode */
        double t = 1, a_sum = 0, c_sum[3] = {0, 0, 0};
        double dn = sqrt(s.d[3 * r] * s.d[3 * r] + s.d[3 * r + 1] * s.d[3 * r + 1] + 1.0);
        for (int i = 0; i < CN; ++i) {
            const double *p = &s.raw[(r * CN + i) * 4];
            double delta = (i + 1 < CN ? s.z[r * CN + i + 1] - s.z[r * CN + i] : 1e10) * dn;
            double alpha = 1 - exp(-(p[3] > 0 ? p[3] : 0) * delta);
            for (int c = 0; c < 3; ++c) c_sum[c] += alpha * t / (1 + exp(-p[c]));
            a_sum += alpha * t;
            t *= 1 - alpha + 1e-10;
        }
        CHECK(fabs(acc[r] - a_sum) <= 1e-12);
        for (int c = 0; c < 3; ++c) CHECK(fabs(rgb[3 * r + c] - c_sum[c]) <= 1e-12);
    }
    graf_tensor bad_acc = graf_tensor_1d(bacc, 0, GRAF_DTYPE_FLOAT64, CR - 1);
    CHECK_STATUS(graf_composite_forward(ctx, NULL, &traw, &tz, &td, NULL, &trgb, NULL, &bad_acc,
                                        NULL, NULL, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_STATUS(graf_composite_forward(ctx, NULL, &traw, &tz, &td, NULL, NULL, NULL, NULL, NULL,
                                        NULL, NULL),
                 GRAF_ERROR_NULL_HANDLE);
    cl_mem all[] = {braw, bz, bd, brgb, bacc};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
}

int main(void)
{
    ctx = test_context_or_skip();
    test_posenc();
    test_sampling();
    cl_device_fp_config fp64 = 0;
    clGetDeviceInfo(graf_context_device(ctx), CL_DEVICE_DOUBLE_FP_CONFIG, sizeof fp64, &fp64, NULL);
    if (fp64) {
        test_composite_optional_outputs();
        test_composite_gradient(0);
        test_composite_gradient(GRAF_FEATURE_STABLE_COMPOSITING);
        test_composite_gradient(GRAF_FEATURE_WHITE_BACKGROUND | GRAF_FEATURE_DENSITY_NOISE);
        test_composite_gradient(GRAF_FEATURE_STABLE_COMPOSITING | GRAF_FEATURE_WHITE_BACKGROUND |
                                GRAF_FEATURE_DENSITY_NOISE);
    }
    graf_context_release(ctx);
    if (!fp64) return check_failures ? 1 : test_skip_code("no cl_khr_fp64: compositing checks not run");
    return check_report("test_rendering");
}
