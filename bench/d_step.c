/* d_step.c — GRAF's discriminator step (graf.md §5) through the C host
 * library, timed the way a C training loop runs it. Issue 5's benchmark;
 * bench/bench_d_step.py runs it against torch in the same run.
 *
 * One step, on B real and B fake random patches (uniform in [-1, 1], fixed
 * seed) and a model initialised from a fixed seed:
 *   zero_grad; forward(real, train) → graf_gan_loss(1) → backward;
 *   r1(γ 10, GRAF's per-pixel normalisation, exact or finite difference);
 *   forward(fake, train) → graf_gan_loss(0) → backward;
 *   [--update] graf_rmsprop_step on every weight (lr 1e-4, α 0.99, ε 1e-8).
 * No flip (GRAF flips only for CUB) and no d_x (GRAF's D step needs none).
 *
 *   d_step [--batch 8] [--ndf 64] [--method exact|fd|none] [--repeats 7]
 *          [--warmup 2] [--sleep-ms 20] [--phases] [--update] [--fd-step 0]
 *          [--seed 1] [--device SELECTOR] [--fd-error]
 *
 * Prints, one record a line (bench_d_step.py parses the first word):
 *   device <name> / compute_units <n> / config ... / step <i> wall_ms <t>
 *   cpu_ms <t> / median wall_ms <t> cpu_ms <t>
 *   --phases: clFinish after every phase, and "phases" lines with the
 *     per-phase ms of each step and their medians (update = zero_grad +
 *     RMSprop; loss = the two graf_gan_loss calls).
 *   --fd-error: instead of timing, R1 exact and finite difference on the same
 *     batch and W/σ (train 0 forwards), and per parameter
 *     max|Δ| / max|exact| of the two R1 gradients ("fd_error" lines).
 * cpu_ms is the process's CPU time (all of PoCL's threads). Exit 1 with one
 * line on stderr on any failure. */
#include <graf_cl.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

enum { PH_FORWARD, PH_LOSS, PH_BACKWARD, PH_R1, PH_UPDATE, PH_COUNT };
static const char *const phase_names[PH_COUNT] = {"forward", "loss", "backward", "r1", "update"};

typedef struct options {
    unsigned batch, ndf;
    int method; /* -1: no R1, else a graf_r1_method */
    int repeats, warmup, phases, update, fd_error;
    double sleep_ms, fd_step;
    unsigned long long seed;
    const char *device;
} options;

typedef struct bench {
    graf_context *ctx;
    graf_discriminator *d;
    cl_mem buf[4]; /* x_real, x_fake, logits, d_logits */
    graf_tensor x_real, x_fake, logits, d_logits;
    size_t nparam;
    cl_mem *sq; /* RMSprop square_avg per parameter; NULL for u and v (no gradient) */
    graf_rmsprop_params hp;
} bench;

static graf_context *g_ctx; /* for error messages */

static void die(const char *what, const char *detail)
{
    fprintf(stderr, "d_step: %s: %s\n", what, detail);
    exit(1);
}

static void check(graf_status st, const char *what)
{
    if (st) die(what, g_ctx && *graf_context_last_error(g_ctx) ? graf_context_last_error(g_ctx) : graf_status_string(st));
}

static double ms(clockid_t clock)
{
    struct timespec t;
    clock_gettime(clock, &t);
    return (double)t.tv_sec * 1e3 + (double)t.tv_nsec * 1e-6;
}

static void sleep_ms(double v)
{
    if (v <= 0) return;
    struct timespec t = {(time_t)(v / 1e3), (long)(fmod(v, 1e3) * 1e6)};
    nanosleep(&t, NULL);
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(const double *v, int n)
{
    double *s = malloc((size_t)n * sizeof *s);
    if (!s) die("median", "out of memory");
    memcpy(s, v, (size_t)n * sizeof *s);
    qsort(s, (size_t)n, sizeof *s, cmp_double);
    double m = n % 2 ? s[n / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
    free(s);
    return m;
}

/* splitmix64: a fixed, portable stream for the inputs. */
static double uniform_pm1(unsigned long long *state)
{
    unsigned long long z = (*state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    z ^= z >> 31;
    return (double)(z >> 11) * 0x1.0p-53 * 2.0 - 1.0;
}

static cl_mem make(graf_context *ctx, size_t bytes, const void *host)
{
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | (host ? CL_MEM_COPY_HOST_PTR : 0), bytes,
                              (void *)host, &e);
    if (e != CL_SUCCESS) die("clCreateBuffer", graf_status_string((graf_status)e));
    return b;
}

static void zero_fill(graf_context *ctx, cl_mem b, size_t bytes)
{
    float zero = 0;
    cl_int e = clEnqueueFillBuffer(graf_context_queue(ctx), b, &zero, sizeof zero, 0, bytes, 0, NULL, NULL);
    if (e != CL_SUCCESS) die("clEnqueueFillBuffer", graf_status_string((graf_status)e));
}

static void setup(bench *b, const options *o)
{
    check(graf_context_create_default(o->device, &b->ctx), "context");
    g_ctx = b->ctx;
    graf_discriminator_config cfg = graf_discriminator_config_default();
    cfg.ndf = o->ndf;
    check(graf_discriminator_create(b->ctx, &cfg, &b->d), "create");
    check(graf_discriminator_init(b->d, o->seed, 0), "init");

    const size_t B = o->batch, n = B * 3 * 32 * 32;
    float *host = malloc(2 * n * sizeof *host);
    if (!host) die("inputs", "out of memory");
    unsigned long long state = o->seed;
    for (size_t i = 0; i < 2 * n; ++i) host[i] = (float)uniform_pm1(&state);
    b->buf[0] = make(b->ctx, n * 4, host);
    b->buf[1] = make(b->ctx, n * 4, host + n);
    b->buf[2] = make(b->ctx, B * 4, NULL);
    b->buf[3] = make(b->ctx, B * 4, NULL);
    free(host);
    b->x_real = graf_tensor_1d(b->buf[0], 0, GRAF_DTYPE_FLOAT32, n);
    b->x_real.ndim = 4, b->x_real.shape[0] = B, b->x_real.shape[1] = 3, b->x_real.shape[2] = b->x_real.shape[3] = 32;
    b->x_fake = b->x_real, b->x_fake.buffer = b->buf[1];
    b->logits = graf_tensor_1d(b->buf[2], 0, GRAF_DTYPE_FLOAT32, B);
    b->d_logits = graf_tensor_1d(b->buf[3], 0, GRAF_DTYPE_FLOAT32, B);

    b->nparam = graf_discriminator_param_count(b->d);
    b->sq = calloc(b->nparam, sizeof *b->sq);
    if (!b->sq) die("setup", "out of memory");
    for (size_t i = 0; i < b->nparam; ++i) {
        graf_tensor v, g;
        check(graf_discriminator_param(b->d, i, NULL, &v, &g), "param");
        if (!g.buffer) continue;
        size_t bytes = graf_tensor_numel(&v) * 4;
        b->sq[i] = make(b->ctx, bytes, NULL);
        zero_fill(b->ctx, b->sq[i], bytes);
    }
    b->hp = graf_rmsprop_params_default();
    b->hp.lr = 1e-4; /* GRAF's lr_d; alpha 0.99, eps 1e-8 are torch's defaults and GRAF's */
    check(graf_context_finish(b->ctx), "finish");
}

static void teardown(bench *b)
{
    for (size_t i = 0; i < b->nparam; ++i)
        if (b->sq[i]) clReleaseMemObject(b->sq[i]);
    free(b->sq);
    for (int i = 0; i < 4; ++i) clReleaseMemObject(b->buf[i]);
    graf_discriminator_release(b->d);
    graf_context_release(b->ctx);
}

static void rmsprop(bench *b)
{
    for (size_t i = 0; i < b->nparam; ++i) {
        if (!b->sq[i]) continue;
        graf_tensor v, g;
        check(graf_discriminator_param(b->d, i, NULL, &v, &g), "param");
        graf_tensor s = v;
        s.buffer = b->sq[i], s.offset = 0;
        check(graf_rmsprop_step(b->ctx, &b->hp, &v, &g, &s, NULL, NULL), "rmsprop");
    }
}

/* One D step, finished on the device. phase (NULL: no extra syncs) gets the
 * ms of each phase, with a clFinish closing every phase. */
static void step(bench *b, const options *o, double *phase)
{
    double t = ms(CLOCK_MONOTONIC), loss, r1;
#define PHASE(p)                                                                                                       \
    do {                                                                                                               \
        if (phase) {                                                                                                   \
            check(graf_context_finish(b->ctx), "finish");                                                              \
            double t2_ = ms(CLOCK_MONOTONIC);                                                                          \
            phase[p] += t2_ - t, t = t2_;                                                                              \
        }                                                                                                              \
    } while (0)
    if (phase)
        for (int p = 0; p < PH_COUNT; ++p) phase[p] = 0;
    check(graf_discriminator_zero_grad(b->d), "zero_grad");
    PHASE(PH_UPDATE);
    check(graf_discriminator_forward(b->d, &b->x_real, NULL, 0.5, 1, &b->logits), "forward real");
    PHASE(PH_FORWARD);
    check(graf_gan_loss(b->ctx, &b->logits, 1.0, &loss, &b->d_logits), "gan_loss real");
    PHASE(PH_LOSS);
    check(graf_discriminator_backward(b->d, &b->d_logits, NULL), "backward real");
    PHASE(PH_BACKWARD);
    if (o->method >= 0) {
        check(graf_discriminator_r1(b->d, 10.0, GRAF_R1_PER_PIXEL, (graf_r1_method)o->method, o->fd_step, &r1), "r1");
        PHASE(PH_R1);
    }
    check(graf_discriminator_forward(b->d, &b->x_fake, NULL, 0.5, 1, &b->logits), "forward fake");
    PHASE(PH_FORWARD);
    check(graf_gan_loss(b->ctx, &b->logits, 0.0, &loss, &b->d_logits), "gan_loss fake");
    PHASE(PH_LOSS);
    check(graf_discriminator_backward(b->d, &b->d_logits, NULL), "backward fake");
    PHASE(PH_BACKWARD);
    if (o->update) rmsprop(b);
    PHASE(PH_UPDATE);
    check(graf_context_finish(b->ctx), "finish");
#undef PHASE
}

static void time_steps(bench *b, const options *o)
{
    double *wall = malloc((size_t)o->repeats * sizeof *wall), *cpu = malloc((size_t)o->repeats * sizeof *cpu);
    double *ph = malloc((size_t)o->repeats * PH_COUNT * sizeof *ph), scratch[PH_COUNT];
    if (!wall || !cpu || !ph) die("timing", "out of memory");
    for (int i = 0; i < o->warmup; ++i) step(b, o, o->phases ? scratch : NULL);
    for (int i = 0; i < o->repeats; ++i) {
        sleep_ms(o->sleep_ms); /* let PoCL's spinning worker threads settle */
        double c = ms(CLOCK_PROCESS_CPUTIME_ID), t = ms(CLOCK_MONOTONIC);
        step(b, o, o->phases ? ph + (size_t)i * PH_COUNT : NULL);
        wall[i] = ms(CLOCK_MONOTONIC) - t, cpu[i] = ms(CLOCK_PROCESS_CPUTIME_ID) - c;
        printf("step %d wall_ms %.3f cpu_ms %.3f\n", i, wall[i], cpu[i]);
        if (o->phases) {
            printf("phases %d", i);
            for (int p = 0; p < PH_COUNT; ++p) printf(" %s %.3f", phase_names[p], ph[(size_t)i * PH_COUNT + p]);
            printf("\n");
        }
    }
    printf("median wall_ms %.3f cpu_ms %.3f\n", median(wall, o->repeats), median(cpu, o->repeats));
    if (o->phases) {
        double col[4096];
        printf("phases median");
        for (int p = 0; p < PH_COUNT; ++p) {
            for (int i = 0; i < o->repeats; ++i) col[i] = ph[(size_t)i * PH_COUNT + p];
            printf(" %s %.3f", phase_names[p], median(col, o->repeats));
        }
        printf("\n");
    }
    free(wall);
    free(cpu);
    free(ph);
}

/* The weight gradients (u, v have none) of one R1 alone, on the host. */
static float **r1_grads(bench *b, graf_r1_method method, double fd_step, double *value)
{
    check(graf_discriminator_forward(b->d, &b->x_real, NULL, 0.5, 0, &b->logits), "forward");
    check(graf_discriminator_zero_grad(b->d), "zero_grad");
    check(graf_discriminator_r1(b->d, 10.0, GRAF_R1_PER_PIXEL, method, fd_step, value), "r1");
    float **out = calloc(b->nparam, sizeof *out);
    if (!out) die("r1_grads", "out of memory");
    for (size_t i = 0; i < b->nparam; ++i) {
        graf_tensor v, g;
        check(graf_discriminator_param(b->d, i, NULL, &v, &g), "param");
        if (!g.buffer) continue;
        size_t n = graf_tensor_numel(&g);
        out[i] = malloc(n * sizeof **out);
        if (!out[i]) die("r1_grads", "out of memory");
        cl_int e = clEnqueueReadBuffer(graf_context_queue(b->ctx), g.buffer, CL_TRUE, g.offset, n * 4, out[i], 0, NULL, NULL);
        if (e != CL_SUCCESS) die("clEnqueueReadBuffer", graf_status_string((graf_status)e));
    }
    return out;
}

/* R1 exact versus finite difference on the same batch and W/σ (train-0
 * forwards leave u and v alone, so both see the same graph). */
static void fd_error(bench *b, const options *o)
{
    double ve, vf;
    float **ge = r1_grads(b, GRAF_R1_EXACT, 0, &ve), **gf = r1_grads(b, GRAF_R1_FINITE_DIFFERENCE, o->fd_step, &vf);
    printf("r1_value exact %.9g fd %.9g\n", ve, vf);
    double worst = 0;
    for (size_t i = 0; i < b->nparam; ++i) {
        if (!ge[i]) continue;
        const char *name;
        graf_tensor v, g;
        check(graf_discriminator_param(b->d, i, &name, &v, &g), "param");
        size_t n = graf_tensor_numel(&g);
        double dmax = 0, emax = 0;
        for (size_t k = 0; k < n; ++k) {
            dmax = fmax(dmax, fabs((double)gf[i][k] - ge[i][k]));
            emax = fmax(emax, fabs((double)ge[i][k]));
        }
        double rel = emax > 0 ? dmax / emax : (dmax > 0 ? INFINITY : 0);
        worst = fmax(worst, rel);
        printf("fd_error %s numel %zu max_abs_exact %.6g max_abs_diff %.6g rel %.3e\n", name, n, emax, dmax, rel);
        free(ge[i]);
        free(gf[i]);
    }
    printf("fd_error_max rel %.3e\n", worst);
    free(ge);
    free(gf);
}

static void usage(void)
{
    die("usage", "d_step [--batch B] [--ndf N] [--method exact|fd|none] [--repeats R] [--warmup W] "
                 "[--sleep-ms S] [--phases] [--update] [--fd-step E] [--seed S] [--device SEL] [--fd-error]");
}

static double number(const char *flag, const char *text, double lo, double hi)
{
    char *end;
    double v = text ? strtod(text, &end) : 0;
    if (!text || *end || !(v >= lo && v <= hi)) {
        fprintf(stderr, "d_step: %s '%s' must be a number in [%g, %g]\n", flag, text ? text : "", lo, hi);
        exit(1);
    }
    return v;
}

int main(int argc, char **argv)
{
    options o = {8, 64, GRAF_R1_EXACT, 7, 2, 0, 0, 0, 20.0, 0.0, 1, NULL};
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--phases")) o.phases = 1;
        else if (!strcmp(a, "--update")) o.update = 1;
        else if (!strcmp(a, "--fd-error")) o.fd_error = 1;
        else if (!strcmp(a, "--batch")) o.batch = (unsigned)number(a, v, 1, 4096), ++i;
        else if (!strcmp(a, "--ndf")) o.ndf = (unsigned)number(a, v, 1, 4096), ++i;
        else if (!strcmp(a, "--repeats")) o.repeats = (int)number(a, v, 1, 4096), ++i;
        else if (!strcmp(a, "--warmup")) o.warmup = (int)number(a, v, 0, 1000), ++i;
        else if (!strcmp(a, "--sleep-ms")) o.sleep_ms = number(a, v, 0, 10000), ++i;
        else if (!strcmp(a, "--fd-step")) o.fd_step = number(a, v, 0, 1), ++i;
        else if (!strcmp(a, "--seed")) o.seed = (unsigned long long)number(a, v, 0, 4294967295.0), ++i;
        else if (!strcmp(a, "--device") && v) o.device = v, ++i;
        else if (!strcmp(a, "--method") && v) {
            if (!strcmp(v, "exact")) o.method = GRAF_R1_EXACT;
            else if (!strcmp(v, "fd")) o.method = GRAF_R1_FINITE_DIFFERENCE;
            else if (!strcmp(v, "none")) o.method = -1;
            else die("--method", "must be exact, fd or none");
            ++i;
        } else usage();
    }
    if ((unsigned)o.repeats > 4096) usage();
    bench b = {0};
    setup(&b, &o);
    char name[256] = "?";
    clGetDeviceInfo(graf_context_device(b.ctx), CL_DEVICE_NAME, sizeof name, name, NULL);
    name[sizeof name - 1] = 0;
    cl_uint units = 0;
    clGetDeviceInfo(graf_context_device(b.ctx), CL_DEVICE_MAX_COMPUTE_UNITS, sizeof units, &units, NULL);
    printf("device %s\ncompute_units %u\n", name, units);
    printf("config batch %u ndf %u imsize 32 float32 method %s fd_step %g update %d phases %d repeats %d warmup %d "
           "sleep_ms %g\n",
           o.batch, o.ndf, o.method < 0 ? "none" : o.method == GRAF_R1_EXACT ? "exact" : "fd", o.fd_step, o.update,
           o.phases, o.repeats, o.warmup, o.sleep_ms);
    fflush(stdout);
    if (o.fd_error) fd_error(&b, &o);
    else time_steps(&b, &o);
    teardown(&b);
    return 0;
}
