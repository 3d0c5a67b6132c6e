/* graf-cl sample — GRAF's test grid and rotation/elevation GIFs of a trained
 * generator (the EMA copy, generator_test.*, when the checkpoint has one).
 *
 * graf-cl sample CKPT.safetensors [--config CFG.yaml] [--size S] [--grid]
 *   [--rotate] [--elevate] [--frames F] [--seed N] [--out DIR]
 *
 * The camera and renderer settings come from --config, else from the
 * checkpoint's metadata "config" (the resolved config a libgraf_cl training
 * run stores), else from GRAF's defaults; the network's shape always comes
 * from the tensors. Writes into DIR (default: the current folder):
 *   --grid    grid_rgb.png, grid_depth.png (+ grid_z.npy, grid_poses.npy:
 *             the cells' latent codes and camera-to-world poses)
 *   --rotate  rotate_rgb.gif, rotate_depth.gif (azimuth sweep)
 *   --elevate elevate_rgb.gif, elevate_depth.gif (polar-angle sweep)
 * none of the three: all of them. What the pictures show: sample_images.h. */
#include "commands.h"
#include "sample_images.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

typedef struct sample_args {
    const char *checkpoint, *config, *out;
    long size, frames;
    unsigned long long seed;
    int have_size, have_seed;
    int grid, rotate, elevate;
} sample_args;

static int fail(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int fail(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "graf-cl sample: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    return 2;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: graf-cl sample CKPT.safetensors [--config CFG.yaml] [--size S] [--grid] [--rotate]\n"
               "       [--elevate] [--frames F] [--seed N] [--out DIR]\n"
               "  renders the averaged generator (generator_test.*, else generator.*): GRAF's test grid\n"
               "  (grid_rgb.png, grid_depth.png), azimuth and elevation sweeps (rotate_*.gif, elevate_*.gif);\n"
               "  no --grid/--rotate/--elevate: all of them. --size: pixels per view (default data.imsize);\n"
               "  --frames: frames per sweep (default GRAF's min(range in degrees, 20)); --seed: the codes'\n"
               "  RNG seed (default training.seed); --out: folder (default .). Settings: --config, else the\n"
               "  checkpoint's metadata 'config', else GRAF's defaults.\n");
}

static int parse_long(const char *flag, const char *v, long lo, long hi, long *out)
{
    char *end;
    errno = 0;
    long x = strtol(v, &end, 10);
    if (!*v || *end || errno || x < lo || x > hi)
        return fail("%s expects an integer in [%ld, %ld], got '%s'", flag, lo, hi, v);
    *out = x;
    return 0;
}

static int parse_args(int argc, char **argv, sample_args *a)
{
    memset(a, 0, sizeof *a);
    a->out = ".";
    for (int i = 1; i < argc; ++i) {
        const char *f = argv[i];
        if (!strcmp(f, "--grid")) { a->grid = 1; continue; }
        if (!strcmp(f, "--rotate")) { a->rotate = 1; continue; }
        if (!strcmp(f, "--elevate")) { a->elevate = 1; continue; }
        if (f[0] != '-' || !f[1]) {
            if (a->checkpoint) return fail("one checkpoint only, got '%s' and '%s'", a->checkpoint, f);
            a->checkpoint = f;
            continue;
        }
        int takes_value = !strcmp(f, "--config") || !strcmp(f, "--out") || !strcmp(f, "--size") ||
                          !strcmp(f, "--frames") || !strcmp(f, "--seed");
        if (!takes_value) return fail("unknown option '%s' (see graf-cl sample --help)", f);
        if (i + 1 >= argc) return fail("%s needs a value", f);
        const char *v = argv[++i];
        int rc = 0;
        if (!strcmp(f, "--config")) a->config = v;
        else if (!strcmp(f, "--out")) a->out = v;
        else if (!strcmp(f, "--size")) { rc = parse_long(f, v, 1, 4096, &a->size); a->have_size = 1; }
        else if (!strcmp(f, "--frames")) rc = parse_long(f, v, 1, 10000, &a->frames);
        else {
            char *end;
            errno = 0;
            a->seed = strtoull(v, &end, 10);
            if (!*v || *end || errno || v[0] == '-') return fail("--seed expects a non-negative integer, got '%s'", v);
            a->have_seed = 1;
        }
        if (rc) return rc;
    }
    if (!a->checkpoint) return fail("no checkpoint given (graf-cl sample CKPT.safetensors ...)");
    if (!a->grid && !a->rotate && !a->elevate) a->grid = a->rotate = a->elevate = 1;
    return 0;
}

/* The metadata "config" (JSON {"data.imsize": "64", …}) as --set overrides. */
static int config_from_metadata(const char *ckpt, const char *json, graf_train_config *cfg)
{
    cJSON *root = cJSON_Parse(json);
    if (!cJSON_IsObject(root)) {
        cJSON_Delete(root);
        return fail("%s: metadata 'config' is not a JSON object", ckpt);
    }
    int n = cJSON_GetArraySize(root), rc = 0;
    char **sets = calloc((size_t)n + 1, sizeof *sets);
    if (!sets) rc = fail("out of host memory");
    int used = 0;
    for (cJSON *item = root->child; !rc && item; item = item->next) {
        char number[64];
        const char *value = NULL;
        if (cJSON_IsString(item)) value = item->valuestring;
        else if (cJSON_IsBool(item)) value = cJSON_IsTrue(item) ? "true" : "false";
        else if (cJSON_IsNumber(item)) { snprintf(number, sizeof number, "%.17g", item->valuedouble); value = number; }
        else { rc = fail("%s: metadata 'config' key '%s' is neither text, number nor boolean", ckpt, item->string); break; }
        size_t len = strlen(item->string) + strlen(value) + 2;
        if (!(sets[used] = malloc(len))) { rc = fail("out of host memory"); break; }
        snprintf(sets[used++], len, "%s=%s", item->string, value);
    }
    char err[700];
    if (!rc && graf_train_config_load(NULL, (const char *const *)sets, (size_t)used, cfg, err, sizeof err))
        rc = fail("%s: metadata 'config': %s", ckpt, err);
    for (int i = 0; i < used; ++i) free(sets[i]);
    free(sets);
    cJSON_Delete(root);
    return rc;
}

/* mkdir -p */
static int make_folder(const char *path)
{
    char buf[4096];
    if (snprintf(buf, sizeof buf, "%s", path) >= (int)sizeof buf) return fail("--out: path too long");
    for (char *p = buf + 1; *p; ++p) {
        if (*p != '/') continue;
        *p = '\0';
        if (mkdir(buf, 0755) != 0 && errno != EEXIST) return fail("--out: cannot create folder '%s' (%s)", buf, strerror(errno));
        *p = '/';
    }
    if (mkdir(buf, 0755) != 0 && errno != EEXIST) return fail("--out: cannot create folder '%s' (%s)", buf, strerror(errno));
    struct stat sb;
    if (stat(buf, &sb) != 0 || !S_ISDIR(sb.st_mode)) return fail("--out: '%s' is not a folder", buf);
    return 0;
}

static double seconds_since(const struct timespec *t0)
{
    struct timespec t1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return (double)(t1.tv_sec - t0->tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0->tv_nsec);
}

static int write_codes(const char *dir, graf_context *ctx, const graf_generator_config *gcfg,
                       const sample_camera *cam, uint64_t seed, size_t S, size_t A)
{
    char err[700], path[4200];
    size_t n = S * A;
    float *z = malloc(n * gcfg->z_dim * sizeof *z), *c2w = malloc(n * 12 * sizeof *c2w);
    int rc = 0;
    if (!z || !c2w) rc = fail("out of host memory");
    else if (sample_grid_codes(ctx, gcfg, cam, seed, S, A, z, c2w, err, sizeof err)) rc = fail("grid codes: %s", err);
    size_t zshape[2] = {n, gcfg->z_dim}, pshape[3] = {n, 3, 4};
    if (!rc) {
        snprintf(path, sizeof path, "%s/grid_z.npy", dir);
        if (graf_npy_save(path, GRAF_FILE_F32, 2, zshape, z, err, sizeof err)) rc = fail("%s", err);
    }
    if (!rc) {
        snprintf(path, sizeof path, "%s/grid_poses.npy", dir);
        if (graf_npy_save(path, GRAF_FILE_F32, 3, pshape, c2w, err, sizeof err)) rc = fail("%s", err);
    }
    free(z);
    free(c2w);
    return rc;
}

int cmd_sample(int argc, char **argv)
{
    if (argc > 1 && (!strcmp(argv[1], "--help") || !strcmp(argv[1], "-h"))) {
        usage(stdout);
        return 0;
    }
    sample_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc) return rc;

    char err[700];
    graf_safetensors *st = NULL;
    graf_context *ctx = NULL;
    graf_generator *g = NULL;
    graf_train_config cfg;
    rc = 2;
    if (graf_safetensors_load(a.checkpoint, &st, err, sizeof err)) { rc = fail("%s", err); goto done; }
    const char *prefix = graf_safetensors_find(st, "generator_test.pts_linears.0.weight") ? "generator_test" : "generator";
    const char *meta = graf_safetensors_metadata(st, "config");
    const char *source = a.config ? a.config : meta ? "the checkpoint's metadata 'config'" : NULL;
    if (a.config) {
        if (graf_train_config_load(a.config, NULL, 0, &cfg, err, sizeof err)) { rc = fail("--config: %s", err); goto done; }
    } else if (meta) {
        if ((rc = config_from_metadata(a.checkpoint, meta, &cfg))) goto done;
        rc = 2;
    } else {
        cfg = graf_train_config_default();
    }
    graf_generator_config gcfg = cfg.generator;
    if (graf_generator_config_from_checkpoint(st, prefix, &gcfg, err, sizeof err)) {
        rc = fail("%s: %s (settings from %s)", a.checkpoint, err, source ? source : "GRAF's defaults");
        goto done;
    }
    /* A stated config must describe this network (a default one adopts it). */
    if (source && (gcfg.depth != cfg.generator.depth || gcfg.width != cfg.generator.width ||
                   gcfg.z_dim != cfg.generator.z_dim || gcfg.dim_appearance != cfg.generator.dim_appearance)) {
        rc = fail("%s says nerf.netdepth %u, nerf.netwidth %u, z_dist.dim %u, z_dist.dim_appearance %u but %s holds "
                  "%u layers of %u with z %u (appearance %u)",
                  source, cfg.generator.depth, cfg.generator.width, cfg.generator.z_dim, cfg.generator.dim_appearance,
                  a.checkpoint, gcfg.depth, gcfg.width, gcfg.z_dim, gcfg.dim_appearance);
        goto done;
    }
    if (graf_generator_config_validate(&gcfg, err, sizeof err)) { rc = fail("%s: %s", a.checkpoint, err); goto done; }
    sample_camera cam = sample_camera_from_train_config(&cfg);
    if (sample_camera_check(&cam, err, sizeof err)) { rc = fail("%s: %s", source ? source : "GRAF's defaults", err); goto done; }
    size_t size = a.have_size ? (size_t)a.size : cfg.imsize;
    uint64_t seed = a.have_seed ? (uint64_t)a.seed : cfg.seed;
    /* graf-cl train's grid: 8 shape codes (GRAF: batch_size, 8 in its configs) × GRAF's appearance count */
    size_t shapes = SAMPLE_GRID_SHAPES, apps = cfg.test_appearance_codes ? cfg.test_appearance_codes : SAMPLE_GRID_APPEARANCES;
    if ((rc = make_folder(a.out))) goto done;
    rc = 2;

    graf_status s = graf_context_create_default(NULL, &ctx);
    if (s) { rc = fail("no OpenCL device (%s)", graf_status_string(s)); goto done; }
    if ((s = graf_generator_create(ctx, &gcfg, &g))) { rc = fail("%s", graf_context_last_error(ctx)); goto done; }
    if (graf_generator_load(g, st, prefix, err, sizeof err)) { rc = fail("%s", err); goto done; }

    char rgb_path[4200], depth_path[4200];
    struct timespec t0;
    rc = 1;
    if (a.grid) {
        clock_gettime(CLOCK_MONOTONIC, &t0);
        snprintf(rgb_path, sizeof rgb_path, "%s/grid_rgb.png", a.out);
        snprintf(depth_path, sizeof depth_path, "%s/grid_depth.png", a.out);
        if (sample_write_grid(ctx, g, &cam, size, seed, shapes, apps, rgb_path, depth_path, err, sizeof err)) {
            rc = fail("grid: %s", err);
            goto done;
        }
        if ((rc = write_codes(a.out, ctx, &gcfg, &cam, seed, shapes, apps))) goto done;
        rc = 1;
        printf("graf-cl sample: %s, %s: %zu shape × %zu appearance codes at %zu² (%s, %.1f s)\n", rgb_path, depth_path,
               shapes, apps, size, prefix, seconds_since(&t0));
    }
    const struct { int on; sample_sweep kind; const char *name; } sweeps[2] = {
        {a.rotate, SAMPLE_SWEEP_AZIMUTH, "rotate"}, {a.elevate, SAMPLE_SWEEP_ELEVATION, "elevate"}};
    for (int i = 0; i < 2; ++i) {
        if (!sweeps[i].on) continue;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        size_t frames = a.frames ? (size_t)a.frames : sample_sweep_default_frames(&cam, sweeps[i].kind);
        snprintf(rgb_path, sizeof rgb_path, "%s/%s_rgb.gif", a.out, sweeps[i].name);
        snprintf(depth_path, sizeof depth_path, "%s/%s_depth.gif", a.out, sweeps[i].name);
        if (sample_write_sweep(ctx, g, &cam, size, seed, sweeps[i].kind, frames, rgb_path, depth_path, err, sizeof err)) {
            rc = fail("%s: %s", sweeps[i].name, err);
            goto done;
        }
        printf("graf-cl sample: %s, %s: %zu frames of %d codes at %zu² (%.1f s)\n", rgb_path, depth_path, frames,
               SAMPLE_SWEEP_CODES, size, seconds_since(&t0));
    }
    rc = 0;
done:
    graf_generator_release(g);
    graf_context_release(ctx);
    graf_safetensors_free(st);
    return rc;
}
