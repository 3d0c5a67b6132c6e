/* test_conv.c — the C wrappers of the discriminator's layer kernels (conv,
 * instance norm, spectral norm) and of conv_transpose2d (the generator's
 * up-conv) against plain double-precision C, with every
 * tensor and the workspace at a non-zero offset, both input-gradient
 * variants (lanes over row pixels for Cin < 16, over Cin otherwise), the
 * weight gradient's patch matrix with and without padding columns, the
 * workspace query, and the argument checks. (The thorough float64-torch comparisons are
 * tests/test_conv.py, test_norm.py, test_spectral_norm.py.) */
#include "check.h"

#include <math.h>
#include <string.h>

#define OFF 7 /* elements of offset before every tensor */

static cl_context g_cl;
static cl_command_queue g_q;

/* A float buffer of n elements at offset OFF, filled from host (or poison). */
static cl_mem upload(const float *host, size_t n)
{
    float *tmp = malloc((n + OFF) * sizeof *tmp);
    for (size_t i = 0; i < n + OFF; ++i) tmp[i] = i < OFF || !host ? -777.0f : host[i - OFF];
    cl_int err;
    cl_mem b = clCreateBuffer(g_cl, CL_MEM_COPY_HOST_PTR, (n + OFF) * sizeof *tmp, tmp, &err);
    free(tmp);
    return err == CL_SUCCESS ? b : NULL;
}

static void download(cl_mem b, float *host, size_t n)
{
    CHECK(clEnqueueReadBuffer(g_q, b, CL_TRUE, OFF * sizeof(float), n * sizeof(float), host, 0,
                              NULL, NULL) == CL_SUCCESS);
}

static graf_tensor t4(cl_mem b, size_t a, size_t c, size_t h, size_t w)
{
    graf_tensor t;
    memset(&t, 0, sizeof t);
    t.buffer = b, t.offset = OFF * sizeof(float), t.dtype = GRAF_DTYPE_FLOAT32, t.ndim = 4;
    t.shape[0] = a, t.shape[1] = c, t.shape[2] = h, t.shape[3] = w;
    return t;
}

static float frand(unsigned *s)
{
    *s = *s * 1664525u + 1013904223u;
    return (float)((*s >> 8) & 0xffff) / 32768.0f - 1.0f;
}

/* Compares got with want within gamma_n * terms (the recursive-sum bound,
 * u = 2^-24) plus a little; returns the number of elements off. */
static int compare(const char *what, const float *got, const double *want, const double *terms,
                   size_t count, size_t n_terms)
{
    const double u = ldexp(1.0, -24), gamma = n_terms * u / (1 - n_terms * u);
    int bad = 0;
    for (size_t i = 0; i < count; ++i)
        if (!(fabs(got[i] - want[i]) <= gamma * terms[i] + 1e-30)) {
            if (!bad)
                fprintf(stderr, "%s[%zu]: got %.9g want %.9g (bound %.3g)\n", what, i, got[i],
                        want[i], gamma * terms[i]);
            bad++;
        }
    return bad;
}

typedef struct shape {
    size_t N, Cin, H, W, Cout, KH, KW, s, p;
} shape;

static void conv_case(graf_context *ctx, shape c, int with_bias)
{
    size_t OH = (c.H + 2 * c.p - c.KH) / c.s + 1, OW = (c.W + 2 * c.p - c.KW) / c.s + 1;
    size_t nx = c.N * c.Cin * c.H * c.W, nw = c.Cout * c.Cin * c.KH * c.KW, ny = c.N * c.Cout * OH * OW;
    float *x = malloc(nx * 4), *w = malloc(nw * 4), *b = malloc(c.Cout * 4), *dy = malloc(ny * 4);
    unsigned seed = 12345u + (unsigned)(c.Cin * 31 + c.Cout);
    for (size_t i = 0; i < nx; ++i) x[i] = frand(&seed);
    for (size_t i = 0; i < nw; ++i) w[i] = frand(&seed);
    for (size_t i = 0; i < c.Cout; ++i) b[i] = frand(&seed);
    for (size_t i = 0; i < ny; ++i) dy[i] = frand(&seed);

    /* double references and sums of |terms| */
    double *y = calloc(ny, 8), *ya = calloc(ny, 8), *dx = calloc(nx, 8), *dxa = calloc(nx, 8);
    double *dw = calloc(nw, 8), *dwa = calloc(nw, 8), *db = calloc(c.Cout, 8), *dba = calloc(c.Cout, 8);
    for (size_t n = 0; n < c.N; ++n)
        for (size_t co = 0; co < c.Cout; ++co)
            for (size_t oh = 0; oh < OH; ++oh)
                for (size_t ow = 0; ow < OW; ++ow) {
                    size_t yi = ((n * c.Cout + co) * OH + oh) * OW + ow;
                    y[yi] = with_bias ? b[co] : 0, ya[yi] = with_bias ? fabs(b[co]) : 0;
                    db[co] += dy[yi], dba[co] += fabs(dy[yi]);
                    for (size_t ci = 0; ci < c.Cin; ++ci)
                        for (size_t kh = 0; kh < c.KH; ++kh)
                            for (size_t kw = 0; kw < c.KW; ++kw) {
                                long ih = (long)(oh * c.s + kh) - (long)c.p;
                                long iw = (long)(ow * c.s + kw) - (long)c.p;
                                if (ih < 0 || iw < 0 || ih >= (long)c.H || iw >= (long)c.W) continue;
                                size_t xi = ((n * c.Cin + ci) * c.H + (size_t)ih) * c.W + (size_t)iw;
                                size_t wi = ((co * c.Cin + ci) * c.KH + kh) * c.KW + kw;
                                y[yi] += (double)x[xi] * w[wi], ya[yi] += fabs((double)x[xi] * w[wi]);
                                dx[xi] += (double)dy[yi] * w[wi], dxa[xi] += fabs((double)dy[yi] * w[wi]);
                                dw[wi] += (double)dy[yi] * x[xi], dwa[wi] += fabs((double)dy[yi] * x[xi]);
                            }
                }

    cl_mem bx = upload(x, nx), bw = upload(w, nw), bb = upload(b, c.Cout), bdy = upload(dy, ny);
    cl_mem by = upload(NULL, ny), bdx = upload(NULL, nx), bdw = upload(NULL, nw), bdb = upload(NULL, c.Cout);
    graf_tensor tx = t4(bx, c.N, c.Cin, c.H, c.W), tw = t4(bw, c.Cout, c.Cin, c.KH, c.KW);
    graf_tensor ty = t4(by, c.N, c.Cout, OH, OW), tdy = t4(bdy, c.N, c.Cout, OH, OW);
    graf_tensor tdx = t4(bdx, c.N, c.Cin, c.H, c.W), tdw = t4(bdw, c.Cout, c.Cin, c.KH, c.KW);
    graf_tensor tb = graf_tensor_1d(bb, OFF * 4, GRAF_DTYPE_FLOAT32, c.Cout);
    graf_tensor tdb = graf_tensor_1d(bdb, OFF * 4, GRAF_DTYPE_FLOAT32, c.Cout);

    graf_conv2d_params prm = graf_conv2d_params_make((unsigned)c.s, (unsigned)c.p);
    size_t xs[4] = {c.N, c.Cin, c.H, c.W}, wsh[4] = {c.Cout, c.Cin, c.KH, c.KW}, need = 0, e;
    for (int op = 0; op < 3; ++op) {
        CHECK_STATUS(graf_conv2d_workspace_elements((graf_conv2d_op)op, GRAF_DTYPE_FLOAT32, xs, wsh,
                                                    &prm, &e),
                     GRAF_SUCCESS);
        if (e > need) need = e;
    }
    cl_mem bws = upload(NULL, need);
    graf_tensor tws = graf_tensor_1d(bws, OFF * 4, GRAF_DTYPE_FLOAT32, need);

    CHECK_STATUS(graf_conv2d_forward(ctx, &tx, &tw, with_bias ? &tb : NULL, &ty, &prm, &tws, NULL),
                 GRAF_SUCCESS);
    CHECK_STATUS(graf_conv2d_backward_input(ctx, &tdy, &tw, &tdx, &prm, &tws, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_conv2d_backward_weight(ctx, &tx, &tdy, &tdw, &tdb, &prm, &tws, NULL),
                 GRAF_SUCCESS);
    float *got = malloc((nx > nw ? (nx > ny ? nx : ny) : (nw > ny ? nw : ny)) * 4);
    int bad = 0;
    download(by, got, ny);
    bad += compare("y", got, y, ya, ny, c.Cin * c.KH * c.KW + 1);
    download(bdx, got, nx);
    bad += compare("dx", got, dx, dxa, nx, c.Cout * c.KH * c.KW);
    download(bdw, got, nw);
    bad += compare("dw", got, dw, dwa, nw, c.N * OH * OW);
    download(bdb, got, c.Cout);
    bad += compare("db", got, db, dba, c.Cout, c.N * OH * OW);
    if (bad)
        fprintf(stderr, "conv %zux%zux%zux%zu -> %zu k%zux%zu s%zu p%zu: %d wrong\n", c.N, c.Cin,
                c.H, c.W, c.Cout, c.KH, c.KW, c.s, c.p, bad);
    CHECK(bad == 0);

    /* Argument checks: each fails with a named status before enqueueing. */
    graf_tensor short_ws = graf_tensor_1d(bws, OFF * 4, GRAF_DTYPE_FLOAT32, 3);
    CHECK_STATUS(graf_conv2d_forward(ctx, &tx, &tw, NULL, &ty, &prm, &short_ws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "workspace") != NULL);
    graf_conv2d_params bad_stride = prm;
    bad_stride.stride_w = 0;
    CHECK_STATUS(graf_conv2d_forward(ctx, &tx, &tw, NULL, &ty, &bad_stride, &tws, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_conv2d_forward(ctx, &tx, &tw, NULL, &ty, NULL, &tws, NULL),
                 GRAF_ERROR_NULL_HANDLE);
    graf_tensor wrong_y = t4(by, c.N, c.Cout, OH, OW); /* smaller, so that it still fits */
    if (OW > 1) wrong_y.shape[3] = OW - 1;
    else wrong_y.shape[0] = c.N - 1; /* the 1x1-output case has N = 2 */
    CHECK_STATUS(graf_conv2d_forward(ctx, &tx, &tw, NULL, &wrong_y, &prm, &tws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'y'") != NULL);
    graf_tensor wrong_w = t4(bw, c.Cout, c.Cin - 1, c.KH, c.KW); /* Cin >= 3 in every case */
    CHECK_STATUS(graf_conv2d_backward_input(ctx, &tdy, &wrong_w, &tdx, &prm, &tws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    graf_tensor f64 = t4(bdw, 1, 1, 1, 1); /* a valid float64 view of dw's buffer */
    f64.dtype = GRAF_DTYPE_FLOAT64, f64.offset = 8;
    CHECK_STATUS(graf_conv2d_backward_weight(ctx, &tx, &tdy, &f64, NULL, &prm, &tws, NULL),
                 GRAF_ERROR_DTYPE_MISMATCH);
    graf_conv2d_params bad_tile = prm;
    bad_tile.tile_m = 24;
    CHECK_STATUS(graf_conv2d_forward(ctx, &tx, &tw, NULL, &ty, &bad_tile, &tws, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);

    cl_mem all[] = {bx, bw, bb, bdy, by, bdx, bdw, bdb, bws};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
    free(x), free(w), free(b), free(dy), free(got);
    free(y), free(ya), free(dx), free(dxa), free(dw), free(dwa), free(db), free(dba);
}

/* conv_transpose2d (torch semantics) against plain double C: forward with
 * bias, the input, weight and bias gradients, every tensor at an offset, and
 * its argument checks. */
static void transpose_case(graf_context *ctx, shape c, size_t op)
{
    /* c.Cin = C1 (x channels), c.Cout = C2 (y channels); weight [C1][C2][KH][KW] */
    size_t OH = (c.H - 1) * c.s + c.KH + op - 2 * c.p, OW = (c.W - 1) * c.s + c.KW + op - 2 * c.p;
    size_t nx = c.N * c.Cin * c.H * c.W, nw = c.Cin * c.Cout * c.KH * c.KW, ny = c.N * c.Cout * OH * OW;
    float *x = malloc(nx * 4), *w = malloc(nw * 4), *b = malloc(c.Cout * 4), *dy = malloc(ny * 4);
    unsigned seed = 4242u + (unsigned)(c.Cin * 7 + c.Cout);
    for (size_t i = 0; i < nx; ++i) x[i] = frand(&seed);
    for (size_t i = 0; i < nw; ++i) w[i] = frand(&seed);
    for (size_t i = 0; i < c.Cout; ++i) b[i] = frand(&seed);
    for (size_t i = 0; i < ny; ++i) dy[i] = frand(&seed);
    double *y = calloc(ny, 8), *ya = calloc(ny, 8), *dx = calloc(nx, 8), *dxa = calloc(nx, 8);
    double *dw = calloc(nw, 8), *dwa = calloc(nw, 8), *db = calloc(c.Cout, 8), *dba = calloc(c.Cout, 8);
    for (size_t i = 0; i < ny; ++i) {
        size_t co = i / (OH * OW) % c.Cout;
        y[i] = b[co], ya[i] = fabs(b[co]), db[co] += dy[i], dba[co] += fabs(dy[i]);
    }
    for (size_t n = 0; n < c.N; ++n)
        for (size_t ci = 0; ci < c.Cin; ++ci)
            for (size_t ih = 0; ih < c.H; ++ih)
                for (size_t iw = 0; iw < c.W; ++iw)
                    for (size_t co = 0; co < c.Cout; ++co)
                        for (size_t kh = 0; kh < c.KH; ++kh)
                            for (size_t kw = 0; kw < c.KW; ++kw) {
                                long oh = (long)(ih * c.s + kh) - (long)c.p;
                                long ow = (long)(iw * c.s + kw) - (long)c.p;
                                if (oh < 0 || ow < 0 || oh >= (long)OH || ow >= (long)OW) continue;
                                size_t xi = ((n * c.Cin + ci) * c.H + ih) * c.W + iw;
                                size_t wi = ((ci * c.Cout + co) * c.KH + kh) * c.KW + kw;
                                size_t yi = ((n * c.Cout + co) * OH + (size_t)oh) * OW + (size_t)ow;
                                y[yi] += (double)x[xi] * w[wi], ya[yi] += fabs((double)x[xi] * w[wi]);
                                dx[xi] += (double)dy[yi] * w[wi], dxa[xi] += fabs((double)dy[yi] * w[wi]);
                                dw[wi] += (double)dy[yi] * x[xi], dwa[wi] += fabs((double)dy[yi] * x[xi]);
                            }
    cl_mem bx = upload(x, nx), bw = upload(w, nw), bb = upload(b, c.Cout), bdy = upload(dy, ny);
    cl_mem by = upload(NULL, ny), bdx = upload(NULL, nx), bdw = upload(NULL, nw), bdb = upload(NULL, c.Cout);
    graf_tensor tx = t4(bx, c.N, c.Cin, c.H, c.W), tw = t4(bw, c.Cin, c.Cout, c.KH, c.KW);
    graf_tensor ty = t4(by, c.N, c.Cout, OH, OW), tdy = t4(bdy, c.N, c.Cout, OH, OW);
    graf_tensor tdx = t4(bdx, c.N, c.Cin, c.H, c.W), tdw = t4(bdw, c.Cin, c.Cout, c.KH, c.KW);
    graf_tensor tb = graf_tensor_1d(bb, OFF * 4, GRAF_DTYPE_FLOAT32, c.Cout);
    graf_tensor tdb = graf_tensor_1d(bdb, OFF * 4, GRAF_DTYPE_FLOAT32, c.Cout);
    graf_conv_transpose2d_params prm =
        graf_conv_transpose2d_params_make((unsigned)c.s, (unsigned)c.p, (unsigned)op);
    size_t xs[4] = {c.N, c.Cin, c.H, c.W}, wsh[4] = {c.Cin, c.Cout, c.KH, c.KW}, need = 0, e;
    for (int o = 0; o < 3; ++o) {
        CHECK_STATUS(graf_conv_transpose2d_workspace_elements((graf_conv2d_op)o, GRAF_DTYPE_FLOAT32,
                                                              xs, wsh, &prm, &e),
                     GRAF_SUCCESS);
        if (e > need) need = e;
    }
    cl_mem bws = upload(NULL, need);
    graf_tensor tws = graf_tensor_1d(bws, OFF * 4, GRAF_DTYPE_FLOAT32, need);
    CHECK_STATUS(graf_conv_transpose2d_forward(ctx, &tx, &tw, &tb, &ty, &prm, &tws, NULL),
                 GRAF_SUCCESS);
    CHECK_STATUS(graf_conv_transpose2d_backward_input(ctx, &tdy, &tw, &tdx, &prm, &tws, NULL),
                 GRAF_SUCCESS);
    CHECK_STATUS(graf_conv_transpose2d_backward_weight(ctx, &tx, &tdy, &tdw, &tdb, &prm, &tws, NULL),
                 GRAF_SUCCESS);
    size_t most = nx > nw ? (nx > ny ? nx : ny) : (nw > ny ? nw : ny);
    float *got = malloc(most * 4);
    size_t taps = ((c.KH + c.s - 1) / c.s) * ((c.KW + c.s - 1) / c.s); /* per y pixel */
    int bad = 0;
    download(by, got, ny);
    bad += compare("convT y", got, y, ya, ny, c.Cin * taps + 1);
    download(bdx, got, nx);
    bad += compare("convT dx", got, dx, dxa, nx, c.Cout * c.KH * c.KW);
    download(bdw, got, nw);
    bad += compare("convT dw", got, dw, dwa, nw, c.N * c.H * c.W);
    download(bdb, got, c.Cout);
    bad += compare("convT db", got, db, dba, c.Cout, c.N * OH * OW);
    if (bad)
        fprintf(stderr, "conv_transpose %zux%zux%zux%zu -> %zu k%zu s%zu p%zu op%zu: %d wrong\n",
                c.N, c.Cin, c.H, c.W, c.Cout, c.KH, c.s, c.p, op, bad);
    CHECK(bad == 0);

    graf_conv_transpose2d_params bad_op = prm;
    bad_op.output_padding_w = (unsigned)c.s;
    CHECK_STATUS(graf_conv_transpose2d_forward(ctx, &tx, &tw, &tb, &ty, &bad_op, &tws, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(graf_context_last_error(ctx), "output_padding") != NULL);
    graf_tensor wrong_w = t4(bw, c.Cin - 1, c.Cout, c.KH, c.KW); /* C1 >= 2 in every case */
    CHECK_STATUS(graf_conv_transpose2d_forward(ctx, &tx, &wrong_w, NULL, &ty, &prm, &tws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "input channels") != NULL);
    graf_tensor wrong_y = ty;
    wrong_y.shape[3] = OW - 1;
    CHECK_STATUS(graf_conv_transpose2d_forward(ctx, &tx, &tw, NULL, &wrong_y, &prm, &tws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'y'") != NULL);
    graf_tensor short_db = graf_tensor_1d(bdb, OFF * 4, GRAF_DTYPE_FLOAT32, c.Cout - 1);
    CHECK_STATUS(graf_conv_transpose2d_backward_weight(ctx, &tx, &tdy, &tdw, &short_db, &prm, &tws,
                                                       NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'db'") != NULL);

    cl_mem all[] = {bx, bw, bb, bdy, by, bdx, bdw, bdb, bws};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i) clReleaseMemObject(all[i]);
    free(x), free(w), free(b), free(dy), free(got);
    free(y), free(ya), free(dx), free(dxa), free(dw), free(dwa), free(db), free(dba);
}

static void norm_case(graf_context *ctx, size_t N, size_t C, size_t HW)
{
    size_t n = N * C * HW, planes = N * C;
    float *x = malloc(n * 4), *dy = malloc(n * 4), *got = malloc(n * 4);
    unsigned seed = 777u;
    for (size_t i = 0; i < n; ++i) x[i] = 3 * frand(&seed) + 1, dy[i] = frand(&seed);
    for (size_t i = 0; i < HW; ++i) x[i] = 0.3f; /* plane 0 is constant */
    cl_mem bx = upload(x, n), bdy = upload(dy, n), by = upload(NULL, n), bdx = upload(NULL, n);
    cl_mem bm = upload(NULL, planes), br = upload(NULL, planes);
    graf_tensor tx = t4(bx, N, C, HW, 1), ty = t4(by, N, C, HW, 1), tdy = t4(bdy, N, C, HW, 1);
    graf_tensor tdx = t4(bdx, N, C, HW, 1);
    graf_tensor tm = graf_tensor_2d(bm, OFF * 4, GRAF_DTYPE_FLOAT32, N, C);
    graf_tensor tr = graf_tensor_2d(br, OFF * 4, GRAF_DTYPE_FLOAT32, N, C);
    CHECK_STATUS(graf_instance_norm_forward(ctx, 1e-5, &tx, &ty, &tm, &tr, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_instance_norm_backward(ctx, &tx, &tm, &tr, &tdy, &tdx, NULL), GRAF_SUCCESS);
    float *gy = malloc(n * 4);
    download(by, gy, n);
    download(bdx, got, n);
    int bad = 0;
    for (size_t p = 0; p < planes; ++p) {
        const float *xp = x + p * HW, *gp = dy + p * HW;
        double m = 0, v = 0, mg = 0, mgx = 0;
        for (size_t i = 0; i < HW; ++i) m += xp[i];
        m /= HW;
        for (size_t i = 0; i < HW; ++i) v += (xp[i] - m) * (xp[i] - m);
        double r = 1 / sqrt(v / HW + 1e-5);
        for (size_t i = 0; i < HW; ++i) mg += gp[i], mgx += gp[i] * (xp[i] - m) * r;
        mg /= HW, mgx /= HW;
        for (size_t i = 0; i < HW; ++i) {
            double xh = (xp[i] - m) * r, want_dx = r * (gp[i] - mg - xh * mgx);
            /* float32: errors of a few ulps of |x - mean| * rstd and of the sums */
            if (!(fabs(gy[p * HW + i] - xh) <= 1e-5 * (1 + fabs(xh)))) bad++;
            if (!(fabs(got[p * HW + i] - want_dx) <= 1e-4 * (r + fabs(want_dx)))) bad++;
        }
        if (p == 0 && gy[0] != 0.0f) bad++; /* a constant plane normalises to exactly 0 */
    }
    if (bad) fprintf(stderr, "instance_norm %zux%zux%zu: %d wrong\n", N, C, HW, bad);
    CHECK(bad == 0);
    CHECK_STATUS(graf_instance_norm_forward(ctx, 0.0, &tx, &ty, &tm, &tr, NULL),
                 GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor short_m = graf_tensor_1d(bm, OFF * 4, GRAF_DTYPE_FLOAT32, planes - 1);
    CHECK_STATUS(graf_instance_norm_forward(ctx, 1e-5, &tx, &ty, &short_m, &tr, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'mean'") != NULL);
    cl_mem all[] = {bx, bdy, by, bdx, bm, br};
    for (size_t i = 0; i < 6; ++i) clReleaseMemObject(all[i]);
    free(x), free(dy), free(got), free(gy);
}

static void spectral_case(graf_context *ctx, size_t rows, size_t cols)
{
    size_t n = rows * cols;
    float *w = malloc(n * 4), *u = malloc(rows * 4), *v = malloc(cols * 4), *g = malloc(n * 4);
    unsigned seed = 99u;
    double nu = 0, nv = 0;
    for (size_t i = 0; i < n; ++i) w[i] = frand(&seed), g[i] = frand(&seed);
    for (size_t i = 0; i < rows; ++i) u[i] = frand(&seed), nu += (double)u[i] * u[i];
    for (size_t i = 0; i < cols; ++i) v[i] = frand(&seed), nv += (double)v[i] * v[i];
    for (size_t i = 0; i < rows; ++i) u[i] = (float)(u[i] / sqrt(nu));
    for (size_t i = 0; i < cols; ++i) v[i] = (float)(v[i] / sqrt(nv));
    /* double reference: one power iteration, sigma, w_sn, dw */
    double *rv = calloc(cols, 8), *ru = calloc(rows, 8), *s = calloc(rows, 8);
    double t2 = 0, s2 = 0, sigma = 0, gw = 0;
    for (size_t j = 0; j < cols; ++j) {
        for (size_t i = 0; i < rows; ++i) rv[j] += (double)w[i * cols + j] * u[i];
        t2 += rv[j] * rv[j];
    }
    for (size_t j = 0; j < cols; ++j) rv[j] /= fmax(sqrt(t2), 1e-12);
    for (size_t i = 0; i < rows; ++i) {
        for (size_t j = 0; j < cols; ++j) s[i] += (double)w[i * cols + j] * rv[j];
        s2 += s[i] * s[i];
    }
    for (size_t i = 0; i < rows; ++i) ru[i] = s[i] / fmax(sqrt(s2), 1e-12), sigma += ru[i] * s[i];
    for (size_t k = 0; k < n; ++k) gw += (double)g[k] * w[k];

    cl_mem bw = upload(w, n), bu = upload(u, rows), bv = upload(v, cols), bg = upload(g, n);
    cl_mem bsn = upload(NULL, n), bsg = upload(NULL, 1), bdw = upload(NULL, n), bws = upload(NULL, rows + 1);
    graf_tensor tw = graf_tensor_2d(bw, OFF * 4, GRAF_DTYPE_FLOAT32, rows, cols);
    graf_tensor tg = graf_tensor_2d(bg, OFF * 4, GRAF_DTYPE_FLOAT32, rows, cols);
    graf_tensor tsn = graf_tensor_2d(bsn, OFF * 4, GRAF_DTYPE_FLOAT32, rows, cols);
    graf_tensor tdw = graf_tensor_2d(bdw, OFF * 4, GRAF_DTYPE_FLOAT32, rows, cols);
    graf_tensor tu = graf_tensor_1d(bu, OFF * 4, GRAF_DTYPE_FLOAT32, rows);
    graf_tensor tv = graf_tensor_1d(bv, OFF * 4, GRAF_DTYPE_FLOAT32, cols);
    graf_tensor tsg = graf_tensor_1d(bsg, OFF * 4, GRAF_DTYPE_FLOAT32, 1);
    graf_tensor tws = graf_tensor_1d(bws, OFF * 4, GRAF_DTYPE_FLOAT32, rows + 1);
    CHECK_STATUS(graf_spectral_norm_forward_train(ctx, 1e-12, &tw, &tu, &tv, &tsn, &tsg, &tws, NULL),
                 GRAF_SUCCESS);
    CHECK_STATUS(graf_spectral_norm_backward(ctx, &tw, &tu, &tv, &tsg, &tg, &tdw, &tws, NULL),
                 GRAF_SUCCESS);
    float *gu = malloc(rows * 4), *gv = malloc(cols * 4), *gsn = malloc(n * 4), *gdw = malloc(n * 4), gs;
    download(bu, gu, rows), download(bv, gv, cols), download(bsn, gsn, n), download(bdw, gdw, n);
    download(bsg, &gs, 1);
    /* float32 against double: the power iteration is well conditioned here
     * (random 0-mean data); 1e-4 relative to the vectors' scale. */
    int bad = fabs(gs - sigma) > 1e-4 * sigma;
    for (size_t i = 0; i < rows; ++i) bad += fabs(gu[i] - ru[i]) > 1e-4;
    for (size_t j = 0; j < cols; ++j) bad += fabs(gv[j] - rv[j]) > 1e-4;
    for (size_t k = 0; k < n; ++k) {
        size_t i = k / cols, j = k % cols;
        double sn = w[k] / sigma, d = g[k] / sigma - gw / (sigma * sigma) * ru[i] * rv[j];
        bad += fabs(gsn[k] - sn) > 1e-4 * (1 + fabs(sn));
        bad += fabs(gdw[k] - d) > 1e-3 * (1 + fabs(d));
    }
    if (bad) fprintf(stderr, "spectral_norm %zux%zu: %d wrong (sigma %g vs %g)\n", rows, cols, bad, gs, sigma);
    CHECK(bad == 0);
    /* Evaluation mode leaves u, v as they are. */
    CHECK_STATUS(graf_spectral_norm_forward_eval(ctx, &tw, &tu, &tv, &tsn, &tsg, &tws, NULL),
                 GRAF_SUCCESS);
    float *gu2 = malloc(rows * 4);
    download(bu, gu2, rows);
    CHECK(memcmp(gu, gu2, rows * 4) == 0);
    graf_tensor short_ws = graf_tensor_1d(bws, OFF * 4, GRAF_DTYPE_FLOAT32, rows);
    CHECK_STATUS(graf_spectral_norm_backward(ctx, &tw, &tu, &tv, &tsg, &tg, &tdw, &short_ws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_STATUS(graf_spectral_norm_forward_train(ctx, 1e-12, &tw, &tv, &tu, &tsn, &tsg, &tws, NULL),
                 GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "u_inout") != NULL);
    cl_mem all[] = {bw, bu, bv, bg, bsn, bsg, bdw, bws};
    for (size_t i = 0; i < 8; ++i) clReleaseMemObject(all[i]);
    free(w), free(u), free(v), free(g), free(gu), free(gv), free(gsn), free(gdw), free(gu2);
    free(rv), free(ru), free(s);
}

int main(void)
{
    graf_context *ctx = test_context_or_skip();
    g_cl = graf_context_cl_context(ctx);
    g_q = graf_context_queue(ctx);
    /* dx rows mode (Cin < 16) with bias; lanes over Cin with 32 and 64
     * lanes; dw with 27, 320, 1120 and 1024 patch columns (padded to 32,
     * 384, 1152 and 1024);
     * GRAF's k4 s2 p1 and k4 s1 p0. */
    conv_case(ctx, (shape){2, 3, 9, 7, 5, 3, 3, 2, 1}, 1);
    conv_case(ctx, (shape){2, 20, 6, 5, 17, 4, 4, 1, 2}, 0);
    conv_case(ctx, (shape){1, 70, 8, 8, 64, 4, 4, 2, 1}, 1);
    conv_case(ctx, (shape){2, 64, 4, 4, 1, 4, 4, 1, 0}, 0);
    transpose_case(ctx, (shape){2, 20, 4, 4, 17, 5, 5, 2, 2}, 1); /* chairs-like, C2 >= 16 */
    transpose_case(ctx, (shape){2, 9, 4, 3, 3, 5, 5, 2, 2}, 1);  /* C2 < 16: the rows kernel */
    transpose_case(ctx, (shape){1, 4, 3, 5, 6, 2, 2, 3, 1}, 2);  /* k2 s3 p1 op2 */
    norm_case(ctx, 2, 3, 25);
    norm_case(ctx, 1, 4, 1);
    spectral_case(ctx, 7, 45);
    spectral_case(ctx, 64, 512);
    CHECK_STATUS(graf_context_finish(ctx), GRAF_SUCCESS);
    graf_context_release(ctx);
    return check_report("test_conv");
}
