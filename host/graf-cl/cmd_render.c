/* graf-cl render — renders images from a generator checkpoint.
 *
 * graf-cl render --checkpoint C.safetensors --z Z.npy --poses P.npy --size S
 *   --fov DEG --near N --far F --samples K [--importance M]
 *   [--white-bkgd | --no-white-bkgd] [--config CFG.yaml] --out OUT.npy
 *   [--depth D.npy] [--acc A.npy] [--png DIR] [--chunk RAYS] [--fast-math]
 *   [--early-stop EPS] [--repeats N]
 *
 * Z: float32 [B, z_dim]; P: float32 [B, 3, 4] or [B, 4, 4] camera-to-world.
 * Z must be finite and each pose's rotation orthonormal (within 1e-3).
 * OUT: float32 [B, S, S, 3] in [0, 1]; depth and acc float32 [B, S, S].
 * With --importance, the fine pass runs generator_fine_test.* (else
 * generator_fine.*) when the checkpoint has one, as GRAF does; otherwise the
 * coarse network serves both passes and the summary says so.
 * Uses generator_test.* (the averaged generator) when present, else
 * generator.*; the network's shape comes from the tensors. Deterministic.
 * --early-stop EPS: early ray termination (graf_generator_config's
 * early_stop_transmittance; each pixel within EPS of the full render).
 * --repeats N: renders once untimed (warm-up), then N times, and reports
 * the median and range of the N times (benchmarks: bench/bench_quality.py). */
#include "commands.h"
#include "graf_cl.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <time.h>

typedef struct render_args {
    const char *checkpoint, *z, *poses, *config, *out, *depth, *acc, *png;
    long size, samples, importance, chunk, repeats;
    double fov, near, far, early_stop;
    int white; /* -1: from config / default */
    int fast_math; /* graf_context_set_fast_math: native exp/log, relaxed maths */
    int have_size, have_fov, have_near, have_far, have_samples, have_importance;
    /* shapes a --config states (0: not stated); the checkpoint must agree */
    unsigned want_depth, want_width, want_z, want_app;
} render_args;

static int fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "graf-cl render: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    return 2;
}

static int parse_long(const char *flag, const char *v, long lo, long hi, long *out)
{
    char *end;
    errno = 0;
    long x = strtol(v, &end, 10);
    if (!*v || *end || errno || x < lo || x > hi) return fail("%s expects an integer in [%ld, %ld], got '%s'", flag, lo, hi, v);
    *out = x;
    return 0;
}

static int parse_double(const char *flag, const char *v, double *out)
{
    char *end;
    errno = 0;
    double x = strtod(v, &end);
    if (!*v || *end || errno || !isfinite(x)) return fail("%s expects a finite number, got '%s'", flag, v);
    *out = x;
    return 0;
}

static int parse_args(int argc, char **argv, render_args *a)
{
    memset(a, 0, sizeof *a);
    a->white = -1;
    for (int i = 1; i < argc; ++i) {
        const char *f = argv[i];
        if (!strcmp(f, "--white-bkgd")) { a->white = 1; continue; }
        if (!strcmp(f, "--no-white-bkgd")) { a->white = 0; continue; }
        if (!strcmp(f, "--fast-math")) { a->fast_math = 1; continue; }
        if (i + 1 >= argc) return fail("%s needs a value", f);
        const char *v = argv[++i];
        int rc = 0;
        if (!strcmp(f, "--checkpoint")) a->checkpoint = v;
        else if (!strcmp(f, "--z")) a->z = v;
        else if (!strcmp(f, "--poses")) a->poses = v;
        else if (!strcmp(f, "--config")) a->config = v;
        else if (!strcmp(f, "--out")) a->out = v;
        else if (!strcmp(f, "--depth")) a->depth = v;
        else if (!strcmp(f, "--acc")) a->acc = v;
        else if (!strcmp(f, "--png")) a->png = v;
        else if (!strcmp(f, "--size")) { rc = parse_long(f, v, 1, 16384, &a->size); a->have_size = 1; }
        else if (!strcmp(f, "--samples")) { rc = parse_long(f, v, 1, 4096, &a->samples); a->have_samples = 1; }
        else if (!strcmp(f, "--importance")) { rc = parse_long(f, v, 0, 4096, &a->importance); a->have_importance = 1; }
        else if (!strcmp(f, "--chunk")) rc = parse_long(f, v, 1, 1 << 20, &a->chunk);
        else if (!strcmp(f, "--repeats")) rc = parse_long(f, v, 1, 1000, &a->repeats);
        else if (!strcmp(f, "--early-stop")) {
            rc = parse_double(f, v, &a->early_stop);
            if (!rc && !(a->early_stop >= 0 && a->early_stop < 1))
                rc = fail("--early-stop expects a transmittance in [0, 1) (0: off), got '%s'", v);
        }
        else if (!strcmp(f, "--fov")) { rc = parse_double(f, v, &a->fov); a->have_fov = 1; }
        else if (!strcmp(f, "--near")) { rc = parse_double(f, v, &a->near); a->have_near = 1; }
        else if (!strcmp(f, "--far")) { rc = parse_double(f, v, &a->far); a->have_far = 1; }
        else return fail("unknown option '%s' (see graf-cl render --help)", f);
        if (rc) return rc;
    }
    if (!a->checkpoint || !a->z || !a->poses || !a->out) return fail("--checkpoint, --z, --poses and --out are required");
    return 0;
}

/* Values from a GRAF-style YAML config; the flags given override them. */
static int apply_config(render_args *a, graf_generator_config *cfg)
{
    char err[600];
    graf_config *yc = NULL;
    if (graf_config_load(a->config, &yc, err, sizeof err)) return fail("%s", err);
    int rc = 0;
    double d;
    long l;
    int b;
#define GET(fn, key, var, set)                                                                                        \
    if (!rc && graf_config_has(yc, key)) {                                                                            \
        if (fn(yc, key, &var, err, sizeof err)) rc = fail("%s", err);                                                 \
        else { set; }                                                                                                 \
    }
/* Integers are range-checked as read (they land in 32-bit fields); the limits are the flags' and the generator's. */
#define GET_INT(key, lo, hi, set)                                                                                     \
    if (!rc && graf_config_has(yc, key)) {                                                                            \
        if (graf_config_get_long_in(yc, key, lo, hi, &l, err, sizeof err)) rc = fail("%s", err);                      \
        else { set; }                                                                                                 \
    }
    GET_INT("data.imsize", 1, 16384, if (!a->have_size) { a->size = l; a->have_size = 1; })
    GET(graf_config_get_double, "data.fov", d, if (!a->have_fov) { a->fov = d; a->have_fov = 1; })
    GET(graf_config_get_double, "data.near", d, if (!a->have_near) { a->near = d; a->have_near = 1; })
    GET(graf_config_get_double, "data.far", d, if (!a->have_far) { a->far = d; a->have_far = 1; })
    GET(graf_config_get_bool, "data.white_bkgd", b, if (a->white < 0) a->white = b)
    GET_INT("nerf.N_samples", 1, 4096, if (!a->have_samples) { a->samples = l; a->have_samples = 1; })
    GET_INT("nerf.N_importance", 0, 4096, if (!a->have_importance) a->importance = l)
    GET_INT("nerf.multires", 0, 32, cfg->multires = (unsigned)l)
    GET_INT("nerf.multires_views", 0, 32, cfg->multires_views = (unsigned)l)
    GET(graf_config_get_bool, "nerf.use_viewdirs", b, cfg->use_viewdirs = b)
    GET_INT("z_dist.dim", 1, 1 << 16, a->want_z = (unsigned)l)
    GET_INT("z_dist.dim_appearance", 0, 1 << 16, a->want_app = (unsigned)l)
    double lo, hi;
    if (!rc && graf_config_has(yc, "data.radius")) {
        if (graf_config_get_range(yc, "data.radius", &lo, &hi, err, sizeof err)) rc = fail("%s", err);
        else if (hi > lo) cfg->radius_max = hi; /* GRAF shifts near/far per ray only for a radius range */
    }
    /* GRAF's cub config renders without view directions but builds the branch anyway (graf.md §1.3). */
    GET_INT("nerf.netdepth", 1, 16, a->want_depth = (unsigned)l)
    GET_INT("nerf.netwidth", 1, 4096, a->want_width = (unsigned)l)
#undef GET
#undef GET_INT
    graf_config_free(yc);
    return rc;
}

static int load_npy_f32(const char *flag, const char *path, graf_npy *out)
{
    char err[600];
    if (graf_npy_load(path, out, err, sizeof err)) return fail("%s: %s", flag, err);
    if (out->tensor.dtype != GRAF_FILE_F32) {
        int rc = fail("%s: %s is %s, expected float32", flag, path, graf_file_dtype_name(out->tensor.dtype));
        graf_npy_free(out);
        return rc;
    }
    return 0;
}

static int write_pngs(const char *dir, const float *rgb, size_t B, size_t S)
{
    if (mkdir(dir, 0755) != 0 && errno != EEXIST) return fail("--png: cannot create folder '%s' (%s)", dir, strerror(errno));
    unsigned char *px = malloc(S * S * 3);
    if (!px) return fail("out of memory");
    for (size_t b = 0; b < B; ++b) {
        for (size_t i = 0; i < S * S * 3; ++i) {
            float v = rgb[b * S * S * 3 + i];
            v = v < 0 ? 0 : v > 1 ? 1 : v;
            px[i] = (unsigned char)lrintf(v * 255.0f);
        }
        char path[4096], err[600];
        snprintf(path, sizeof path, "%s/rgb_%04zu.png", dir, b);
        if (graf_image_write(path, (int)S, (int)S, 3, px, err, sizeof err)) {
            free(px);
            return fail("%s", err);
        }
    }
    free(px);
    return 0;
}

/* Inputs that would render NaN or nonsense are refused, naming the first
 * bad index: z must be finite; each pose's rotation finite and orthonormal
 * (every entry of RᵀR − I within POSE_TOLERANCE), its translation finite. */
#define POSE_TOLERANCE 1e-3
static int check_inputs(const render_args *a, const float *z, size_t B, size_t z_dim, const float *c2w)
{
    for (size_t i = 0; i < B * z_dim; ++i)
        if (!isfinite(z[i]))
            return fail("--z: %s: z[%zu][%zu] is non-finite (%g)", a->z, i / z_dim, i % z_dim, (double)z[i]);
    for (size_t b = 0; b < B; ++b) {
        const float *m = c2w + b * 12; /* rows of [R | t] */
        for (int k = 0; k < 12; ++k)
            if (!isfinite(m[k]))
                return fail("--poses: %s: pose %zu entry [%d][%d] is non-finite (%g)", a->poses, b, k / 4, k % 4,
                            (double)m[k]);
        double worst = 0;
        for (int i = 0; i < 3; ++i)
            for (int j = 0; j < 3; ++j) {
                double dot = 0; /* column i · column j */
                for (int r = 0; r < 3; ++r) dot += (double)m[r * 4 + i] * (double)m[r * 4 + j];
                worst = fmax(worst, fabs(dot - (i == j)));
            }
        if (!(worst <= POSE_TOLERANCE))
            return fail("--poses: %s: pose %zu's rotation is not orthonormal (max |R^T R - I| = %.3g > %g)", a->poses,
                        b, worst, POSE_TOLERANCE);
    }
    return 0;
}

/* Peak resident memory of this process in MiB. VmHWM belongs to the address
 * space exec created; getrusage's ru_maxrss survives exec and so can report
 * the parent's peak instead (e.g. a test runner's). */
static double peak_mib(void)
{
    FILE *f = fopen("/proc/self/status", "r");
    char line[256];
    long kib = -1;
    while (f && fgets(line, sizeof line, f))
        if (sscanf(line, "VmHWM: %ld kB", &kib) == 1) break;
    if (f) fclose(f);
    if (kib >= 0) return (double)kib / 1024.0;
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    return (double)ru.ru_maxrss / 1024.0;
}

int cmd_render(int argc, char **argv)
{
    if (argc > 1 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
        printf("usage: graf-cl render --checkpoint C.safetensors --z Z.npy --poses P.npy --size S --fov DEG\n"
               "       --near N --far F --samples K [--importance M] [--white-bkgd | --no-white-bkgd]\n"
               "       [--config CFG.yaml] --out OUT.npy [--depth D.npy] [--acc A.npy] [--png DIR] [--chunk RAYS]\n"
               "       [--fast-math]   (every kernel built with fast math: docs/accuracy-vs-time.md)\n"
               "       [--early-stop EPS]   (stop rays once transmittance < EPS: pixels within EPS)\n"
               "       [--repeats N]   (a warm-up, then N timed renders: median and range)\n");
        return 0;
    }
    render_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc) return rc;
    graf_generator_config cfg = graf_generator_config_default();
    if (a.config && (rc = apply_config(&a, &cfg))) return rc;
    if (!a.have_size || !a.have_fov || !a.have_near || !a.have_far || !a.have_samples)
        return fail("--size, --fov, --near, --far and --samples are required (or from --config)");
    if (!(a.fov > 0 && a.fov < 180)) return fail("--fov must be in (0, 180) degrees, got %g", a.fov);
    if (!(a.near > 0 && a.far > a.near)) return fail("need 0 < --near < --far, got %g and %g", a.near, a.far);

    char err[600];
    graf_safetensors *st = NULL;
    graf_npy z = {0}, poses = {0};
    graf_context *ctx = NULL;
    graf_generator *g = NULL, *g_fine = NULL;
    float *rgb = NULL, *depth = NULL, *acc = NULL, *c2w = NULL;
    rc = 1;
    if (graf_safetensors_load(a.checkpoint, &st, err, sizeof err)) { rc = fail("--checkpoint: %s", err); goto done; }
    const char *prefix = graf_safetensors_find(st, "generator_test.pts_linears.0.weight") ? "generator_test" : "generator";
    if (graf_generator_config_from_checkpoint(st, prefix, &cfg, err, sizeof err)) { rc = fail("--checkpoint: %s", err); goto done; }
    if ((a.want_depth && cfg.depth != a.want_depth) || (a.want_width && cfg.width != a.want_width)) {
        rc = fail("--config says netdepth %u, netwidth %u but %s has %u layers of %u", a.want_depth, a.want_width,
                  a.checkpoint, cfg.depth, cfg.width);
        goto done;
    }
    if ((a.want_z && cfg.z_dim != a.want_z) || (a.want_app && cfg.dim_appearance != a.want_app)) {
        rc = fail("--config says z_dist.dim %u, dim_appearance %u but %s was trained with %u and %u", a.want_z,
                  a.want_app, a.checkpoint, cfg.z_dim, cfg.dim_appearance);
        goto done;
    }
    if ((rc = load_npy_f32("--z", a.z, &z))) goto done;
    if ((rc = load_npy_f32("--poses", a.poses, &poses))) goto done;
    rc = 1;
    size_t B = z.tensor.ndim == 2 ? z.tensor.shape[0] : 0;
    if (z.tensor.ndim != 2 || z.tensor.shape[1] != cfg.z_dim) {
        rc = fail("--z: %s must be [B, %u] (the generator's z_dim)", a.z, cfg.z_dim);
        goto done;
    }
    const graf_file_tensor *p = &poses.tensor;
    if (p->ndim != 3 || p->shape[0] != B || (p->shape[1] != 3 && p->shape[1] != 4) || p->shape[2] != 4) {
        rc = fail("--poses: %s must be [%zu, 3, 4] or [%zu, 4, 4] to match --z", a.poses, B, B);
        goto done;
    }
    if (B == 0) { rc = fail("--z: %s holds no latent codes", a.z); goto done; }
    c2w = malloc(B * 12 * sizeof *c2w);
    if (!c2w) goto done;
    for (size_t b = 0; b < B; ++b) memcpy(c2w + b * 12, (const float *)p->data + b * p->shape[1] * 4, 12 * sizeof *c2w);
    if ((rc = check_inputs(&a, (const float *)z.tensor.data, B, cfg.z_dim, c2w))) goto done;
    rc = 1;

    cfg.n_samples = (unsigned)a.samples;
    cfg.n_importance = (unsigned)a.importance;
    cfg.near = a.near;
    cfg.far = a.far;
    if (a.white >= 0) cfg.white_background = a.white;
    if (a.chunk) cfg.chunk_rays = (size_t)a.chunk;
    cfg.early_stop_transmittance = a.early_stop;
    if (graf_generator_config_validate(&cfg, err, sizeof err)) { rc = fail("%s", err); goto done; }

    graf_status s = graf_context_create_default(NULL, &ctx);
    if (s) { rc = fail("no OpenCL device (%s)", graf_status_string(s)); goto done; }
    graf_context_set_fast_math(ctx, a.fast_math);
    if ((s = graf_generator_create(ctx, &cfg, &g))) { rc = fail("%s", graf_context_last_error(ctx)); goto done; }
    if (graf_generator_load(g, st, prefix, err, sizeof err)) { rc = fail("--checkpoint: %s", err); goto done; }
    /* NeRF's fine network (EMA copy preferred) for the hierarchical pass, as GRAF renders with N_importance > 0. */
    const char *fine_prefix = graf_safetensors_find(st, "generator_fine_test.pts_linears.0.weight") ? "generator_fine_test"
                              : graf_safetensors_find(st, "generator_fine.pts_linears.0.weight")    ? "generator_fine"
                                                                                                     : NULL;
    if (cfg.n_importance && fine_prefix) {
        graf_generator_config fcfg = cfg;
        if (graf_generator_config_from_checkpoint(st, fine_prefix, &fcfg, err, sizeof err) ||
            graf_generator_config_validate(&fcfg, err, sizeof err)) {
            rc = fail("--checkpoint: %s", err);
            goto done;
        }
        if (graf_generator_create(ctx, &fcfg, &g_fine) || graf_generator_set_fine(g, g_fine)) {
            rc = fail("%s", graf_context_last_error(ctx));
            goto done;
        }
        if (graf_generator_load(g_fine, st, fine_prefix, err, sizeof err)) { rc = fail("--checkpoint: %s", err); goto done; }
    }

    size_t S = (size_t)a.size, n = B * S * S;
    rgb = malloc(n * 3 * sizeof *rgb);
    if (a.depth) depth = malloc(n * sizeof *depth);
    if (a.acc) acc = malloc(n * sizeof *acc);
    if (!rgb || (a.depth && !depth) || (a.acc && !acc)) { rc = fail("out of host memory for %zu pixels", n); goto done; }
    double focal = (double)S / 2.0 / tan(a.fov * 3.14159265358979323846 / 360.0);
    struct timespec t0, t1;
    long repeats = a.repeats ? a.repeats : 1;
    double times[1000];
    /* With --repeats, an untimed warm-up render first: kernel builds (or PoCL's cache) stay out of the times. */
    for (long r = repeats > 1 ? -1 : 0; r < repeats; ++r) {
        clock_gettime(CLOCK_MONOTONIC, &t0);
        if ((s = graf_generator_render(g, (const float *)z.tensor.data, c2w, B, S, focal, rgb, depth, acc))) {
            rc = fail("rendering failed: %s", graf_context_last_error(ctx));
            goto done;
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        if (r >= 0) times[r] = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
    }
    size_t shape[4] = {B, S, S, 3};
    if (graf_npy_save(a.out, GRAF_FILE_F32, 4, shape, rgb, err, sizeof err)) { rc = fail("--out: %s", err); goto done; }
    if (depth && graf_npy_save(a.depth, GRAF_FILE_F32, 3, shape, depth, err, sizeof err)) { rc = fail("--depth: %s", err); goto done; }
    if (acc && graf_npy_save(a.acc, GRAF_FILE_F32, 3, shape, acc, err, sizeof err)) { rc = fail("--acc: %s", err); goto done; }
    if (a.png && (rc = write_pngs(a.png, rgb, B, S))) goto done;
    printf("rendered %zu image(s) of %zux%zu with %u+%u samples per ray in %.2f s (%s, chunk %zu rays); "
           "peak memory %.1f MiB\n",
           B, S, S, cfg.n_samples, cfg.n_importance,
           (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec), prefix, cfg.chunk_rays,
           peak_mib());
    if (repeats > 1) {
        for (long i = 1; i < repeats; ++i) /* insertion sort: a few dozen times at most */
            for (long j = i; j > 0 && times[j] < times[j - 1]; --j) {
                double t = times[j];
                times[j] = times[j - 1];
                times[j - 1] = t;
            }
        double median = repeats % 2 ? times[repeats / 2] : 0.5 * (times[repeats / 2 - 1] + times[repeats / 2]);
        printf("render times over %ld repeats: median %.6f s, min %.6f s, max %.6f s\n", repeats, median, times[0],
               times[repeats - 1]);
    }
    size_t evaluated, total;
    graf_generator_points_evaluated(g, &evaluated, &total);
    if (cfg.early_stop_transmittance > 0)
        printf("early stop at transmittance %g: the MLP evaluated %zu of %zu points (%.1f%%)\n",
               cfg.early_stop_transmittance, evaluated, total, 100.0 * (double)evaluated / (double)(total ? total : 1));
    if (cfg.n_importance)
        printf(g_fine ? "fine pass: %s\n" : "fine pass: the coarse network %s (the checkpoint has no generator_fine)\n",
               g_fine ? fine_prefix : prefix);
    rc = 0;
done:
    free(rgb);
    free(depth);
    free(acc);
    free(c2w);
    graf_npy_free(&z);
    graf_npy_free(&poses);
    graf_safetensors_free(st);
    graf_generator_release(g);
    graf_generator_release(g_fine);
    graf_context_release(ctx);
    return rc;
}
