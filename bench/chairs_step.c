/* chairs_step.c — times the chairs generator's training step through the C
 * library for bench/bench_chairs.py: forward, loss, backward and Adam, each
 * phase finished before the next (clFinish), on random inputs.
 *
 * chairs_step CLASSES SIZE BATCH WARMUP REPEATS
 * Prints one JSON line per timed step: {"forward": s, "loss": s,
 * "backward": s, "adam": s, "total": s}. */
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static graf_context *ctx;

static void check(graf_status st, const char *what)
{
    if (st) {
        fprintf(stderr, "chairs_step: %s: %s\n", what, graf_context_last_error(ctx));
        exit(1);
    }
}

static graf_tensor random_tensor(size_t n, int ndim, const size_t *shape, uint32_t stream)
{
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, n * sizeof(float), NULL, &e);
    if (e) exit(1);
    graf_tensor t = graf_tensor_1d(b, 0, GRAF_DTYPE_FLOAT32, n);
    t.ndim = ndim;
    for (int d = 0; d < ndim; ++d) t.shape[d] = shape[d];
    check(graf_rng_uniform(ctx, 7, stream, 0, &t, NULL), "uniform");
    return t;
}

int main(int argc, char **argv)
{
    if (argc != 6) {
        fprintf(stderr, "usage: chairs_step CLASSES SIZE BATCH WARMUP REPEATS\n");
        return 2;
    }
    const size_t C = (size_t)atol(argv[1]), S = (size_t)atol(argv[2]), B = (size_t)atol(argv[3]);
    const int warmup = atoi(argv[4]), repeats = atoi(argv[5]);
    if (graf_context_create_default(NULL, &ctx)) return 1;
    graf_chairs_config cfg = graf_chairs_config_default();
    cfg.classes = (unsigned)C;
    cfg.size = (unsigned)S;
    graf_chairs *net;
    check(graf_chairs_create(ctx, &cfg, &net), "create");
    check(graf_chairs_init(net, 1), "init");
    const size_t cs[2] = {B, C}, vs[2] = {B, 4}, ts[2] = {B, 8}, is[4] = {B, 3, S, S};
    graf_tensor cls = random_tensor(B * C, 2, cs, 1), view = random_tensor(B * 4, 2, vs, 2);
    graf_tensor theta = random_tensor(B * 8, 2, ts, 3);
    graf_tensor t_rgb = random_tensor(B * 3 * S * S, 4, is, 4), t_mask = random_tensor(B * 3 * S * S, 4, is, 5);
    graf_tensor rgb = random_tensor(B * 3 * S * S, 4, is, 6), mask = random_tensor(B * 3 * S * S, 4, is, 7);
    graf_tensor d_rgb = random_tensor(B * 3 * S * S, 4, is, 8), d_mask = random_tensor(B * 3 * S * S, 4, is, 9);
    const size_t P = graf_chairs_param_elements(net);
    graf_tensor m1 = random_tensor(P, 1, &P, 10), m2 = random_tensor(P, 1, &P, 11);
    graf_chairs_loss_config lc = graf_chairs_loss_config_default();
    graf_adam_params hp = {5e-4, 0.9, 0.999, 1e-6, 0.0};
    for (int k = 0; k < warmup + repeats; ++k) {
        double t0 = now();
        check(graf_chairs_forward(net, &cls, &view, &theta, &rgb, &mask), "forward");
        check(graf_context_finish(ctx), "finish");
        double t1 = now();
        graf_chairs_loss_value lv;
        check(graf_chairs_loss(net, &rgb, &mask, &t_rgb, &t_mask, &lc, &lv, &d_rgb, &d_mask), "loss");
        double t2 = now();
        check(graf_chairs_backward(net, &d_rgb, &d_mask), "backward");
        check(graf_context_finish(ctx), "finish");
        double t3 = now();
        graf_tensor p, g;
        check(graf_chairs_params(net, &p, &g), "params");
        check(graf_adam_step(ctx, &hp, (uint64_t)k + 1, &p, &g, &m1, &m2, NULL), "adam");
        check(graf_context_finish(ctx), "finish");
        double t4 = now();
        if (k >= warmup)
            printf("{\"forward\": %.6f, \"loss\": %.6f, \"backward\": %.6f, \"adam\": %.6f, \"total\": %.6f}\n",
                   t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0);
        fflush(stdout);
    }
    graf_chairs_release(net);
    graf_context_release(ctx);
    return 0;
}
