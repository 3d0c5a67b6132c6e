/* test_discriminator.c — the C discriminator's own logic: configuration
 * checks, the parameter list, init statistics and determinism, argument
 * checks of forward/backward/r1/gan_loss (each error names the value), the
 * state rule (r1 consumes the forward), gradient accumulation, and
 * config_from_checkpoint on a saved checkpoint. The comparisons with torch
 * are tests/test_discriminator_host.py. */
#include "check.h"

#include <math.h>
#include <string.h>

static graf_context *ctx;

static int has(const char *text, const char *part) { return strstr(text, part) != NULL; }

static cl_mem buffer(size_t bytes, const void *host)
{
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | (host ? CL_MEM_COPY_HOST_PTR : 0), bytes,
                              (void *)host, &e);
    CHECK(e == CL_SUCCESS);
    return b;
}

static void read_floats(const graf_tensor *t, float *host)
{
    CHECK(clEnqueueReadBuffer(graf_context_queue(ctx), t->buffer, CL_TRUE, t->offset, graf_tensor_numel(t) * 4, host, 0,
                              NULL, NULL) == CL_SUCCESS);
}

static void test_config(void)
{
    char err[256];
    graf_discriminator_config c = graf_discriminator_config_default();
    CHECK(c.imsize == 32 && c.ndf == 64 && c.nc == 3 && c.slope == 0.2 && c.in_eps == 1e-5 && c.sn_eps == 1e-12);
    CHECK_STATUS(graf_discriminator_config_validate(&c, err, sizeof err), GRAF_SUCCESS);
    struct { graf_discriminator_config c; const char *msg; } bad[7];
    for (int i = 0; i < 7; ++i) bad[i].c = c;
    bad[0].c.imsize = 48, bad[0].msg = "imsize 48";
    bad[1].c.ndf = 0, bad[1].msg = "ndf 0";
    bad[2].c.imsize = 128, bad[2].c.ndf = 7, bad[2].msg = "ndf 7 must be even";
    bad[3].c.slope = 1.5, bad[3].msg = "slope 1.5";
    bad[4].c.in_eps = 0, bad[4].msg = "in_eps 0";
    bad[5].c.dtype = (graf_dtype)5, bad[5].msg = "dtype 5";
    bad[6].c.nc = 0, bad[6].msg = "nc 0";
    for (int i = 0; i < 7; ++i) {
        err[0] = 0;
        CHECK_STATUS(graf_discriminator_config_validate(&bad[i].c, err, sizeof err), GRAF_ERROR_CONFIG);
        if (!has(err, bad[i].msg)) {
            fprintf(stderr, "config message '%s' lacks '%s'\n", err, bad[i].msg);
            CHECK(0);
        }
    }
    graf_discriminator *d = (graf_discriminator *)1;
    CHECK_STATUS(graf_discriminator_create(ctx, &bad[0].c, &d), GRAF_ERROR_CONFIG);
    CHECK(d == NULL && has(graf_context_last_error(ctx), "imsize 48"));
    CHECK_STATUS(graf_discriminator_create(NULL, &c, &d), GRAF_ERROR_NULL_HANDLE);
}

/* Names, shapes and init statistics of an imsize 32, ndf 4 model. */
static void test_params_and_init(void)
{
    graf_discriminator_config c = graf_discriminator_config_default();
    c.ndf = 4;
    graf_discriminator *d = NULL;
    CHECK_STATUS(graf_discriminator_create(ctx, &c, &d), GRAF_SUCCESS);
    if (!d) return;
    CHECK(graf_discriminator_param_count(d) == 12);
    const char *want[] = {"main.0.weight_orig", "main.0.weight_u", "main.0.weight_v", "main.3.weight_orig"};
    const size_t cin[] = {3, 8, 16, 32}, cout[] = {8, 16, 32, 1};
    CHECK_STATUS(graf_discriminator_init(d, 7, 0), GRAF_SUCCESS);
    for (size_t i = 0; i < 12; ++i) {
        const char *name;
        graf_tensor v, g;
        CHECK_STATUS(graf_discriminator_param(d, i, &name, &v, &g), GRAF_SUCCESS);
        if (i < 4) CHECK(!strcmp(name, want[i]));
        size_t s = i / 3, n = graf_tensor_numel(&v);
        float *host = malloc(n * 4);
        read_floats(&v, host);
        if (i % 3 == 0) { /* U(-b, b): range, mean and variance (5 standard errors) */
            CHECK(v.ndim == 4 && v.shape[0] == cout[s] && v.shape[1] == cin[s] && v.shape[2] == 4 && v.shape[3] == 4);
            CHECK(g.ndim == 4 && graf_tensor_numel(&g) == n && g.buffer);
            double b = 1.0 / sqrt(cin[s] * 16.0), mean = 0, var = 0;
            int inside = 1;
            for (size_t k = 0; k < n; ++k) inside &= fabs(host[k]) <= b, mean += host[k];
            mean /= n;
            for (size_t k = 0; k < n; ++k) var += (host[k] - mean) * (host[k] - mean);
            var /= n;
            CHECK(inside);
            CHECK(fabs(mean) <= 5 * b / sqrt(3.0 * n));
            CHECK(fabs(var / (b * b / 3) - 1) <= 5 * sqrt(0.8 / n)); /* var(U²)/E[U²]² = 4/5 */
        } else { /* normalised N(0, 1) */
            CHECK(v.ndim == 1 && n == (i % 3 == 1 ? cout[s] : cin[s] * 16));
            CHECK(g.ndim == 1 && g.shape[0] == 0 && g.buffer == NULL);
            double norm = 0;
            for (size_t k = 0; k < n; ++k) norm += (double)host[k] * host[k];
            CHECK(fabs(sqrt(norm) - 1) < 1e-6);
        }
        free(host);
    }
    CHECK_STATUS(graf_discriminator_param(d, 12, NULL, NULL, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    /* same seed, same values; another seed, others */
    graf_tensor w;
    CHECK_STATUS(graf_discriminator_param(d, 3, NULL, &w, NULL), GRAF_SUCCESS);
    size_t n = graf_tensor_numel(&w);
    float *a = malloc(n * 4), *b = malloc(n * 4);
    read_floats(&w, a);
    CHECK_STATUS(graf_discriminator_init(d, 7, 0), GRAF_SUCCESS);
    read_floats(&w, b);
    CHECK(!memcmp(a, b, n * 4));
    CHECK_STATUS(graf_discriminator_init(d, 8, 0), GRAF_SUCCESS);
    read_floats(&w, b);
    CHECK(memcmp(a, b, n * 4) != 0);
    free(a);
    free(b);
    graf_discriminator_release(d);
}

static void test_passes(void)
{
    graf_discriminator_config c = graf_discriminator_config_default();
    c.ndf = 2;
    graf_discriminator *d = NULL;
    CHECK_STATUS(graf_discriminator_create(ctx, &c, &d), GRAF_SUCCESS);
    if (!d) return;
    CHECK_STATUS(graf_discriminator_init(d, 1, 0), GRAF_SUCCESS);
    const size_t B = 2, n = B * 3 * 32 * 32;
    float *x = calloc(2 * n, 4), ones[3] = {1, 1, 1}, u[2] = {0.2f, 0.9f}; /* room for the float64 view */
    for (size_t i = 0; i < n; ++i) x[i] = (float)sin(0.37 * i);
    cl_mem bx = buffer(n * 8, x), bl = buffer(12, NULL), bo = buffer(12, ones), bu = buffer(8, u), bdx = buffer(n * 4, NULL);
    graf_tensor tx = graf_tensor_1d(bx, 0, GRAF_DTYPE_FLOAT32, n), tl = graf_tensor_1d(bl, 0, GRAF_DTYPE_FLOAT32, B);
    tx.ndim = 4, tx.shape[0] = B, tx.shape[1] = 3, tx.shape[2] = 32, tx.shape[3] = 32;
    graf_tensor dl = graf_tensor_1d(bo, 0, GRAF_DTYPE_FLOAT32, B), fu = graf_tensor_1d(bu, 0, GRAF_DTYPE_FLOAT32, B);
    graf_tensor dx = graf_tensor_1d(bdx, 0, GRAF_DTYPE_FLOAT32, n);
    double r1;

    /* before any forward */
    CHECK_STATUS(graf_discriminator_backward(d, &dl, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(has(graf_context_last_error(ctx), "no saved forward"));
    CHECK_STATUS(graf_discriminator_r1(d, 10, GRAF_R1_PER_PIXEL, GRAF_R1_EXACT, 0, &r1), GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor act;
    CHECK_STATUS(graf_discriminator_leaky_relu_input(d, 0, &act, NULL), GRAF_ERROR_INVALID_ARGUMENT);

    /* bad x, logits, flip_u */
    graf_tensor x16 = tx;
    x16.shape[2] = x16.shape[3] = 16;
    CHECK_STATUS(graf_discriminator_forward(d, &x16, NULL, 0, 1, &tl), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(has(graf_context_last_error(ctx), "'x' has shape [2, 3, 16, 16], expected [B, 3, 32, 32]"));
    graf_tensor x64 = tx;
    x64.dtype = GRAF_DTYPE_FLOAT64;
    CHECK_STATUS(graf_discriminator_forward(d, &x64, NULL, 0, 1, &tl), GRAF_ERROR_DTYPE_MISMATCH);
    CHECK(has(graf_context_last_error(ctx), "'x' is float64, the model is float32"));
    graf_tensor l3 = graf_tensor_1d(bl, 0, GRAF_DTYPE_FLOAT32, 3);
    CHECK_STATUS(graf_discriminator_forward(d, &tx, NULL, 0, 1, &l3), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(has(graf_context_last_error(ctx), "'logits' has 3 elements, expected 2"));
    CHECK_STATUS(graf_discriminator_forward(d, &tx, &l3, 0.5, 1, &tl), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(has(graf_context_last_error(ctx), "'flip_u' has 3 elements"));
    CHECK_STATUS(graf_discriminator_forward(d, &tx, &fu, NAN, 1, &tl), GRAF_ERROR_INVALID_ARGUMENT);

    /* backward adds: twice the same d_logits gives exactly twice the gradient */
    CHECK_STATUS(graf_discriminator_forward(d, &tx, &fu, 0.5, 1, &tl), GRAF_SUCCESS);
    unsigned seq = 0;
    CHECK_STATUS(graf_discriminator_leaky_relu_input(d, 2, &act, &seq), GRAF_SUCCESS);
    CHECK(seq == 8 && act.shape[0] == B && act.shape[1] == 16 && act.shape[2] == 4);
    CHECK_STATUS(graf_discriminator_leaky_relu_input(d, 3, &act, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor g;
    CHECK_STATUS(graf_discriminator_param(d, 3, NULL, NULL, &g), GRAF_SUCCESS);
    size_t ng = graf_tensor_numel(&g);
    float *g1 = malloc(ng * 4), *g2 = malloc(ng * 4);
    CHECK_STATUS(graf_discriminator_zero_grad(d), GRAF_SUCCESS);
    CHECK_STATUS(graf_discriminator_backward(d, &dl, &dx), GRAF_SUCCESS);
    read_floats(&g, g1);
    CHECK_STATUS(graf_discriminator_backward(d, &dl, NULL), GRAF_SUCCESS);
    read_floats(&g, g2);
    int doubled = 1, nonzero = 0;
    for (size_t i = 0; i < ng; ++i) doubled &= g2[i] == 2 * g1[i], nonzero |= g1[i] != 0;
    CHECK(doubled && nonzero);
    graf_tensor d3 = graf_tensor_1d(bo, 0, GRAF_DTYPE_FLOAT32, 3);
    CHECK_STATUS(graf_discriminator_backward(d, &d3, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(has(graf_context_last_error(ctx), "'d_logits' has 3 elements, expected 2"));

    /* r1's arguments, then the state rule */
    CHECK_STATUS(graf_discriminator_r1(d, NAN, GRAF_R1_PER_PIXEL, GRAF_R1_EXACT, 0, &r1), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(has(graf_context_last_error(ctx), "gamma nan"));
    CHECK_STATUS(graf_discriminator_r1(d, 10, (graf_r1_normalisation)5, GRAF_R1_EXACT, 0, &r1), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(has(graf_context_last_error(ctx), "normalisation 5"));
    CHECK_STATUS(graf_discriminator_r1(d, 10, GRAF_R1_PER_IMAGE, (graf_r1_method)9, 0, &r1), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(has(graf_context_last_error(ctx), "method 9"));
    CHECK_STATUS(graf_discriminator_r1(d, 10, GRAF_R1_PER_IMAGE, GRAF_R1_FINITE_DIFFERENCE, -1, &r1), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(has(graf_context_last_error(ctx), "fd_step -1"));
    r1 = -1;
    CHECK_STATUS(graf_discriminator_r1(d, 10, GRAF_R1_PER_PIXEL, GRAF_R1_EXACT, 0, &r1), GRAF_SUCCESS);
    CHECK(r1 > 0 && isfinite(r1));
    CHECK_STATUS(graf_discriminator_backward(d, &dl, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(has(graf_context_last_error(ctx), "r1 consumes"));
    CHECK_STATUS(graf_discriminator_r1(d, 10, GRAF_R1_PER_PIXEL, GRAF_R1_EXACT, 0, &r1), GRAF_ERROR_INVALID_ARGUMENT);

    /* GAN loss: logits 0 → log 2, d = (1/2 − t)/B */
    float zero[2] = {0, 0}, got[2];
    cl_mem bz = buffer(8, zero), bd = buffer(8, NULL);
    graf_tensor tz = graf_tensor_1d(bz, 0, GRAF_DTYPE_FLOAT32, 2), td = graf_tensor_1d(bd, 0, GRAF_DTYPE_FLOAT32, 2);
    double loss = 0;
    CHECK_STATUS(graf_gan_loss(ctx, &tz, 1.0, &loss, &td), GRAF_SUCCESS);
    read_floats(&td, got);
    CHECK(fabs(loss - log(2.0)) < 1e-6 && got[0] == -0.25f && got[1] == -0.25f);
    CHECK_STATUS(graf_gan_loss(ctx, &tz, 1.0, &loss, &d3), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK_STATUS(graf_gan_loss(ctx, &tz, NAN, &loss, &td), GRAF_ERROR_INVALID_ARGUMENT);

    /* config_from_checkpoint on what save wrote */
    graf_safetensors_writer *w = NULL;
    char err[256];
    CHECK_STATUS(graf_safetensors_writer_new(&w), GRAF_SUCCESS);
    CHECK_STATUS(graf_discriminator_save(d, w, "discriminator"), GRAF_SUCCESS);
    const char *path = "test_discriminator.safetensors";
    CHECK_STATUS(graf_safetensors_writer_save(w, path, err, sizeof err), GRAF_SUCCESS);
    graf_safetensors_writer_free(w);
    graf_safetensors *st = NULL;
    CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_SUCCESS);
    graf_discriminator_config rc = graf_discriminator_config_default();
    CHECK_STATUS(graf_discriminator_config_from_checkpoint(st, "discriminator", &rc, err, sizeof err), GRAF_SUCCESS);
    CHECK(rc.imsize == 32 && rc.ndf == 2 && rc.nc == 3);
    CHECK_STATUS(graf_discriminator_config_from_checkpoint(st, "generator", &rc, err, sizeof err), GRAF_ERROR_MISSING);
    CHECK(has(err, "'generator.main.<i>.weight_orig'"));
    CHECK_STATUS(graf_discriminator_load(d, st, "discriminator", err, sizeof err), GRAF_SUCCESS);
    graf_safetensors_free(st);
    remove(path);

    clReleaseMemObject(bz);
    clReleaseMemObject(bd);
    clReleaseMemObject(bx);
    clReleaseMemObject(bl);
    clReleaseMemObject(bo);
    clReleaseMemObject(bu);
    clReleaseMemObject(bdx);
    free(x);
    free(g1);
    free(g2);
    graf_discriminator_release(d);
}

int main(void)
{
    ctx = test_context_or_skip();
    test_config();
    test_params_and_init();
    test_passes();
    graf_context_release(ctx);
    return check_report("test_discriminator");
}
