/* graf-cl chairs train|generate|evaluate — the "Learning to Generate Chairs"
 * generator (graf_cl/chairs.h, docs/chairs.md). Public API only. */
#include "commands.h"
#include "graf_cl.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define CKPT_NAME "checkpoint.safetensors"

static void usage(FILE *out)
{
    fprintf(out,
            "usage: graf-cl chairs train CONFIG.yaml [--data DIR] [--out DIR] [--minutes M] [--iterations N] [--resume]\n"
            "       graf-cl chairs generate CKPT --chair I [--azimuth A] [--elevation E] [--sweep [--frames F]]\n"
            "                               [--morph J [--steps K]] [--theta k=v ...] [--size 64|128] --out DIR\n"
            "       graf-cl chairs evaluate CKPT --data DIR [--split default|interpolation] [--json FILE]\n"
            "train: defaults --out out/chairs --minutes 15 (0: no limit) --iterations 0 (no limit); the data\n"
            "  folder comes from --data or the config's data.path (graf-cl dataset chairs writes one).\n"
            "  Writes OUT/checkpoint.safetensors (atomic, resumable with --resume) and OUT/log.jsonl.\n"
            "generate: images composited on white with the predicted mask; --sweep: F azimuths (default 36)\n"
            "  as OUT/sweep.gif and OUT/sweep.png; --morph: K frames (default 8) from chair I to J as\n"
            "  OUT/morph.png and OUT/morph.gif; else OUT/chair_I.png. Angles in degrees (default el 20, az 0),\n"
            "  any value (also never trained). --theta names: dx dy angle zoom_x zoom_y saturation brightness\n"
            "  hue (θ's entries: logs for zoom, saturation, brightness; graf_cl/augment.h).\n"
            "evaluate: per-pixel squared error on held-out views, network vs nearest training view.\n");
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int number(const char *flag, const char *s, double *out)
{
    char *end;
    errno = 0;
    if (!s || !*s) goto bad;
    *out = strtod(s, &end);
    if (*end || errno == ERANGE || !isfinite(*out)) goto bad;
    return 1;
bad:
    fprintf(stderr, "graf-cl chairs: %s needs a number, got '%s'\n", flag, s ? s : "");
    return 0;
}

static int whole(const char *flag, const char *s, unsigned long long *out)
{
    char *end;
    errno = 0;
    if (!s || *s == '-' || !*s) goto bad;
    *out = strtoull(s, &end, 10);
    if (*end || errno == ERANGE) goto bad;
    return 1;
bad:
    fprintf(stderr, "graf-cl chairs: %s needs a whole number >= 0, got '%s'\n", flag, s ? s : "");
    return 0;
}

static int make_dir(const char *dir)
{
    if (mkdir(dir, 0777) && errno != EEXIST) {
        fprintf(stderr, "graf-cl chairs: cannot create folder '%s': %s\n", dir, strerror(errno));
        return 0;
    }
    return 1;
}

static int open_context(graf_context **ctx)
{
    graf_status st = graf_context_create_default(NULL, ctx);
    if (st) fprintf(stderr, "graf-cl chairs: no OpenCL device (%s)\n", graf_status_string(st));
    return !st;
}

/* ------------------------------------------------------------------ train */

static int train(int argc, char **argv)
{
    const char *config_path = NULL, *data_dir = NULL, *out_dir = "out/chairs";
    double minutes = 15;
    unsigned long long iterations = 0;
    int resume = 0;
    for (int i = 0; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--data") && v) data_dir = argv[++i];
        else if (!strcmp(a, "--out") && v) out_dir = argv[++i];
        else if (!strcmp(a, "--minutes") && v) {
            if (!number(a, argv[++i], &minutes) || minutes < 0) return 2;
        } else if (!strcmp(a, "--iterations") && v) {
            if (!whole(a, argv[++i], &iterations)) return 2;
        } else if (!strcmp(a, "--resume")) resume = 1;
        else if (a[0] != '-' && !config_path) config_path = a;
        else {
            fprintf(stderr, "graf-cl chairs train: unknown or incomplete argument '%s'\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (!config_path) {
        usage(stderr);
        return 2;
    }
    char err[4096 + 512];
    graf_chairs_train_config cfg = graf_chairs_train_config_default();
    if (graf_chairs_train_config_load(config_path, &cfg, err, sizeof err)) {
        fprintf(stderr, "graf-cl chairs train: %s\n", err);
        return 1;
    }
    graf_config *raw = NULL;
    const char *cfg_data = NULL;
    if (!graf_config_load(config_path, &raw, err, sizeof err) && graf_config_has(raw, "data.path"))
        graf_config_get_string(raw, "data.path", &cfg_data, err, sizeof err);
    if (!data_dir) data_dir = cfg_data;
    if (!data_dir) {
        fprintf(stderr, "graf-cl chairs train: no data folder (--data DIR or data.path in %s)\n", config_path);
        graf_config_free(raw);
        return 2;
    }
    if (!make_dir(out_dir)) return 1;
    char ckpt[4096], log_path[4096];
    snprintf(ckpt, sizeof ckpt, "%s/" CKPT_NAME, out_dir);
    snprintf(log_path, sizeof log_path, "%s/log.jsonl", out_dir);
    const int resuming = resume && access(ckpt, F_OK) == 0;
    if (resuming && graf_chairs_train_config_from_checkpoint(ckpt, &cfg, err, sizeof err)) {
        fprintf(stderr, "graf-cl chairs train: %s\n", err);
        graf_config_free(raw);
        return 1;
    }
    graf_context *ctx;
    if (!open_context(&ctx)) return 1;
    int rc = 1;
    graf_chairs_data *data = NULL;
    graf_chairs_trainer *t = NULL;
    FILE *log = NULL;
    fprintf(stderr, "chairs: reading %s\n", data_dir);
    if (graf_chairs_data_open(ctx, data_dir, cfg.split, &data, err, sizeof err)) goto fail;
    if (graf_chairs_trainer_create(ctx, &cfg, data, &t, err, sizeof err)) goto fail;
    if (resuming && graf_chairs_trainer_resume(t, ckpt, err, sizeof err)) goto fail;
    log = fopen(log_path, resuming ? "a" : "w");
    if (!log) {
        snprintf(err, sizeof err, "cannot write '%s': %s", log_path, strerror(errno));
        goto fail;
    }
    fprintf(stderr, "chairs: %zu chairs, %zu views, %u px, batch %u, %s; %s at iteration %llu\n",
            graf_chairs_data_classes(data), graf_chairs_data_count(data), cfg.size, cfg.batch, data_dir,
            resuming ? "resumed" : "fresh", (unsigned long long)graf_chairs_trainer_iteration(t));
    const double start = now();
    const uint64_t first = graf_chairs_trainer_iteration(t);
    graf_chairs *net = graf_chairs_trainer_network(t);
    const graf_chairs_train_config *c = graf_chairs_trainer_config(t);
    for (;;) {
        const uint64_t it = graf_chairs_trainer_iteration(t);
        const double elapsed = now() - start;
        const int out_of_time = minutes > 0 && elapsed >= 60.0 * minutes;
        const int done = (iterations && it - first >= iterations) || out_of_time;
        if (done || (it > first && it % c->eval_every == 0)) {
            graf_chairs_eval ev;
            int reduced = 0;
            if (graf_chairs_evaluate(net, data, &c->loss, c->background, c->batch, &ev)) {
                snprintf(err, sizeof err, "%s", graf_context_last_error(ctx));
                goto fail;
            }
            if (!done && graf_chairs_trainer_end_epoch(t, ev.heldout_loss, &reduced)) {
                snprintf(err, sizeof err, "%s", graf_context_last_error(ctx));
                goto fail;
            }
            fprintf(log, "{\"iteration\": %llu, \"seconds\": %.1f, \"heldout_views\": %zu, \"heldout_loss\": %.6g, "
                         "\"heldout_per_pixel\": %.6g, \"neighbour_per_pixel\": %.6g, \"lr\": %.6g}\n",
                    (unsigned long long)it, elapsed, ev.views, ev.heldout_loss, ev.network_error, ev.neighbour_error,
                    graf_chairs_trainer_lr(t));
            fflush(log);
            fprintf(stderr, "\nchairs: iteration %llu held-out per-pixel error %.5f (nearest neighbour %.5f)%s\n",
                    (unsigned long long)it, ev.network_error, ev.neighbour_error, reduced ? ", lr halved" : "");
            if (graf_chairs_trainer_save(t, ckpt, err, sizeof err)) goto fail;
        }
        if (done) break;
        graf_chairs_loss_value lv;
        if (graf_chairs_trainer_step(t, &lv)) {
            snprintf(err, sizeof err, "%s", graf_context_last_error(ctx));
            goto fail;
        }
        if ((it + 1) % 10 == 0 || it == first) {
            const double s = now() - start;
            fprintf(log, "{\"iteration\": %llu, \"seconds\": %.2f, \"loss\": %.6g, \"rgb\": %.6g, \"mask\": %.6g, "
                         "\"lr\": %.6g}\n",
                    (unsigned long long)(it + 1), s, lv.total, lv.rgb, lv.mask, graf_chairs_trainer_lr(t));
            fprintf(stderr, "\rchairs: iteration %llu loss %.4f (rgb %.4f mask %.4f) %.2f s/it",
                    (unsigned long long)(it + 1), lv.total, lv.rgb, lv.mask, s / (double)(it + 1 - first));
            fflush(stderr);
        }
    }
    fprintf(stderr, "chairs: wrote %s and %s\n", ckpt, log_path);
    rc = 0;
fail:
    if (rc) fprintf(stderr, "graf-cl chairs train: %s\n", err);
    if (log) fclose(log);
    graf_chairs_trainer_release(t);
    graf_chairs_data_release(data);
    graf_context_release(ctx);
    graf_config_free(raw);
    return rc;
}

/* --------------------------------------------------------------- generate */

typedef struct loaded {
    graf_chairs *net;
    graf_chairs_train_config cfg; /* how it was trained (defaults for a bare chairs.* file) */
} loaded;

static int load_network(graf_context *ctx, const char *path, loaded *out)
{
    char err[1024];
    graf_safetensors *sf;
    if (graf_safetensors_load(path, &sf, err, sizeof err)) {
        fprintf(stderr, "graf-cl chairs: %s\n", err);
        return 0;
    }
    out->cfg = graf_chairs_train_config_default();
    if (graf_safetensors_metadata(sf, "config") && graf_chairs_train_config_from_checkpoint(path, &out->cfg, err, sizeof err)) {
        fprintf(stderr, "graf-cl chairs: %s\n", err);
        graf_safetensors_free(sf);
        return 0;
    }
    graf_chairs_config nc = graf_chairs_config_default();
    int ok = !graf_chairs_config_from_checkpoint(sf, &nc, err, sizeof err);
    if (ok && graf_chairs_create(ctx, &nc, &out->net)) {
        snprintf(err, sizeof err, "%s", graf_context_last_error(ctx));
        ok = 0;
    }
    if (ok && graf_chairs_load(out->net, sf, err, sizeof err)) ok = 0;
    if (!ok) fprintf(stderr, "graf-cl chairs: %s: %s\n", path, err);
    graf_safetensors_free(sf);
    return ok;
}

/* Renders n frames: frame f has class blend (1 − w_f)·e_I + w_f·e_J, view
 * (el_f, az_f) and θ; writes HWC RGB bytes composited on white. */
static int render(graf_context *ctx, const loaded *L, size_t n, const unsigned *chair_a, const unsigned *chair_b,
                  const double *w, const double *el, const double *az, const double theta[8], unsigned char *rgb8)
{
    const graf_chairs_config *nc = graf_chairs_get_config(L->net);
    const size_t C = nc->classes, S = nc->size, img = 3 * S * S;
    float *cls = calloc(n * C, sizeof(float)), *view = malloc(n * 4 * sizeof(float)), *th = malloc(n * 8 * sizeof(float));
    float *out = malloc(2 * n * img * sizeof(float));
    cl_int e = CL_SUCCESS;
    cl_context cc = graf_context_cl_context(ctx);
    int ok = cls && view && th && out;
    for (size_t f = 0; ok && f < n; ++f) {
        cls[f * C + chair_a[f]] += (float)(1.0 - w[f]);
        cls[f * C + chair_b[f]] += (float)w[f];
        double v[4];
        graf_chairs_view_vector(el[f], az[f], v);
        for (int k = 0; k < 4; ++k) view[4 * f + k] = (float)v[k];
        for (int k = 0; k < 8; ++k) th[8 * f + k] = (float)theta[k];
    }
    cl_mem b_cls = ok ? clCreateBuffer(cc, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, n * C * 4, cls, &e) : NULL;
    cl_mem b_view = ok ? clCreateBuffer(cc, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, n * 16, view, &e) : NULL;
    cl_mem b_th = ok ? clCreateBuffer(cc, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, n * 32, th, &e) : NULL;
    cl_mem b_out = ok ? clCreateBuffer(cc, CL_MEM_READ_WRITE, 2 * n * img * 4, NULL, &e) : NULL;
    ok = ok && b_cls && b_view && b_th && b_out;
    if (ok) {
        graf_tensor tc = graf_tensor_2d(b_cls, 0, GRAF_DTYPE_FLOAT32, n, C);
        graf_tensor tv = graf_tensor_2d(b_view, 0, GRAF_DTYPE_FLOAT32, n, 4);
        graf_tensor tt = graf_tensor_2d(b_th, 0, GRAF_DTYPE_FLOAT32, n, 8);
        graf_tensor r = graf_tensor_1d(b_out, 0, GRAF_DTYPE_FLOAT32, n * img), m;
        r.ndim = 4;
        r.shape[0] = n;
        r.shape[1] = 3;
        r.shape[2] = r.shape[3] = S;
        m = r;
        m.offset = n * img * 4;
        if (graf_chairs_forward(L->net, &tc, &tv, &tt, &r, &m) ||
            clEnqueueReadBuffer(graf_context_queue(ctx), b_out, CL_TRUE, 0, 2 * n * img * 4, out, 0, NULL, NULL)) {
            fprintf(stderr, "graf-cl chairs: %s\n", graf_context_last_error(ctx));
            ok = 0;
        }
    }
    const int bce = L->cfg.loss.mask_loss == GRAF_CHAIRS_MASK_BCE, black = L->cfg.background == GRAF_AUGMENT_BLACK;
    for (size_t f = 0; ok && f < n; ++f)
        for (size_t c = 0; c < 3; ++c)
            for (size_t p = 0; p < S * S; ++p) {
                const size_t i = f * img + c * S * S + p;
                double m = out[n * img + i];
                m = bce ? 1.0 / (1.0 + exp(-m)) : (m < 0 ? 0 : m > 1 ? 1 : m);
                double v = black ? out[i] + (1.0 - m) : out[i];
                v = v < 0 ? 0 : v > 1 ? 1 : v;
                rgb8[f * img + p * 3 + c] = (unsigned char)lround(255.0 * v);
            }
    cl_mem all[] = {b_cls, b_view, b_th, b_out};
    for (int k = 0; k < 4; ++k)
        if (all[k]) clReleaseMemObject(all[k]);
    free(cls);
    free(view);
    free(th);
    free(out);
    return ok;
}

/* n frames side by side as one PNG strip. */
static int write_strip(const char *path, const unsigned char *frames, size_t n, size_t S)
{
    unsigned char *strip = malloc(n * 3 * S * S);
    if (!strip) return 0;
    for (size_t f = 0; f < n; ++f)
        for (size_t y = 0; y < S; ++y) memcpy(strip + (y * n * S + f * S) * 3, frames + (f * S * S + y * S) * 3, 3 * S);
    char err[1024];
    int ok = !graf_image_write(path, (int)(n * S), (int)S, 3, strip, err, sizeof err);
    if (!ok) fprintf(stderr, "graf-cl chairs: %s\n", err);
    free(strip);
    return ok;
}

static int write_gif(const char *path, const unsigned char *frames, size_t n, size_t S, double fps)
{
    char err[1024];
    if (graf_image_write_gif(path, (int)S, (int)S, 3, frames, n, fps, err, sizeof err)) {
        fprintf(stderr, "graf-cl chairs: %s\n", err);
        return 0;
    }
    return 1;
}

static int generate(int argc, char **argv)
{
    const char *ckpt = NULL, *out_dir = NULL;
    unsigned long long chair = 0, morph_to = 0, steps = 8, frames = 36, size = 0;
    int have_chair = 0, sweep = 0, morph = 0;
    double el = 20, az = 0, theta[8] = {0};
    static const char *names[8] = {"dx", "dy", "angle", "zoom_x", "zoom_y", "saturation", "brightness", "hue"};
    for (int i = 0; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--chair") && v) {
            if (!whole(a, argv[++i], &chair)) return 2;
            have_chair = 1;
        } else if (!strcmp(a, "--azimuth") && v) {
            if (!number(a, argv[++i], &az)) return 2;
        } else if (!strcmp(a, "--elevation") && v) {
            if (!number(a, argv[++i], &el)) return 2;
        } else if (!strcmp(a, "--sweep")) sweep = 1;
        else if (!strcmp(a, "--frames") && v) {
            if (!whole(a, argv[++i], &frames) || frames < 1 || frames > 720) {
                fprintf(stderr, "graf-cl chairs generate: --frames must be 1 ... 720\n");
                return 2;
            }
        } else if (!strcmp(a, "--morph") && v) {
            if (!whole(a, argv[++i], &morph_to)) return 2;
            morph = 1;
        } else if (!strcmp(a, "--steps") && v) {
            if (!whole(a, argv[++i], &steps) || steps < 2 || steps > 256) {
                fprintf(stderr, "graf-cl chairs generate: --steps must be 2 ... 256\n");
                return 2;
            }
        } else if (!strcmp(a, "--size") && v) {
            if (!whole(a, argv[++i], &size) || (size != 64 && size != 128)) {
                fprintf(stderr, "graf-cl chairs generate: --size must be 64 or 128\n");
                return 2;
            }
        } else if (!strcmp(a, "--theta") && v) {
            const char *kv = argv[++i], *eq = strchr(kv, '=');
            int k = -1;
            for (int q = 0; eq && q < 8; ++q)
                if ((size_t)(eq - kv) == strlen(names[q]) && !strncmp(kv, names[q], (size_t)(eq - kv))) k = q;
            if (k < 0) {
                fprintf(stderr, "graf-cl chairs generate: --theta '%s': want NAME=VALUE with NAME one of dx dy angle "
                                "zoom_x zoom_y saturation brightness hue\n", kv);
                return 2;
            }
            if (!number("--theta", eq + 1, &theta[k])) return 2;
        } else if (!strcmp(a, "--out") && v) out_dir = argv[++i];
        else if (a[0] != '-' && !ckpt) ckpt = a;
        else {
            fprintf(stderr, "graf-cl chairs generate: unknown or incomplete argument '%s'\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (!ckpt || !out_dir || !have_chair) {
        fprintf(stderr, "graf-cl chairs generate: needs CKPT, --chair I and --out DIR\n");
        return 2;
    }
    graf_context *ctx;
    if (!open_context(&ctx)) return 1;
    loaded L = {0};
    int ok = load_network(ctx, ckpt, &L);
    const graf_chairs_config *nc = ok ? graf_chairs_get_config(L.net) : NULL;
    if (ok && size && size != nc->size) {
        fprintf(stderr, "graf-cl chairs generate: %s is a %u-px network, --size %llu asks for another\n", ckpt, nc->size,
                size);
        ok = 0;
    }
    if (ok && (chair >= nc->classes || (morph && morph_to >= nc->classes))) {
        fprintf(stderr, "graf-cl chairs generate: chair %llu is not in 0 ... %u\n", morph && morph_to >= nc->classes ?
                morph_to : chair, nc->classes - 1);
        ok = 0;
    }
    ok = ok && make_dir(out_dir);
    const size_t n = !ok ? 0 : sweep ? frames : morph ? steps : 1, S = ok ? nc->size : 0;
    unsigned *ca = calloc(n + 1, sizeof *ca), *cb = calloc(n + 1, sizeof *cb);
    double *w = calloc(n + 1, sizeof *w), *els = calloc(n + 1, sizeof *els), *azs = calloc(n + 1, sizeof *azs);
    unsigned char *px = malloc((n + 1) * 3 * S * S + 1);
    ok = ok && ca && cb && w && els && azs && px;
    for (size_t f = 0; ok && f < n; ++f) {
        ca[f] = (unsigned)chair;
        cb[f] = morph ? (unsigned)morph_to : (unsigned)chair;
        w[f] = morph ? (double)f / (double)(n - 1) : 0.0;
        els[f] = el;
        azs[f] = sweep ? az + 360.0 * (double)f / (double)n : az;
    }
    ok = ok && render(ctx, &L, n, ca, cb, w, els, azs, theta, px);
    char path[4096];
    if (ok && sweep) {
        snprintf(path, sizeof path, "%s/sweep.gif", out_dir);
        ok = write_gif(path, px, n, S, 12.0);
        snprintf(path, sizeof path, "%s/sweep.png", out_dir);
        ok = ok && write_strip(path, px, n, S);
    } else if (ok && morph) {
        snprintf(path, sizeof path, "%s/morph.png", out_dir);
        ok = write_strip(path, px, n, S);
        snprintf(path, sizeof path, "%s/morph.gif", out_dir);
        ok = ok && write_gif(path, px, n, S, 4.0);
    } else if (ok) {
        snprintf(path, sizeof path, "%s/chair_%llu.png", out_dir, chair);
        ok = write_strip(path, px, 1, S);
    }
    if (ok) fprintf(stderr, "chairs: wrote %s\n", path);
    free(ca);
    free(cb);
    free(w);
    free(els);
    free(azs);
    free(px);
    graf_chairs_release(L.net);
    graf_context_release(ctx);
    return ok ? 0 : 1;
}

/* --------------------------------------------------------------- evaluate */

static int evaluate(int argc, char **argv)
{
    const char *ckpt = NULL, *data_dir = NULL, *json = NULL, *split_name = NULL;
    for (int i = 0; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--data") && v) data_dir = argv[++i];
        else if (!strcmp(a, "--json") && v) json = argv[++i];
        else if (!strcmp(a, "--split") && v) split_name = argv[++i];
        else if (a[0] != '-' && !ckpt) ckpt = a;
        else {
            fprintf(stderr, "graf-cl chairs evaluate: unknown or incomplete argument '%s'\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (!ckpt || !data_dir) {
        fprintf(stderr, "graf-cl chairs evaluate: needs CKPT and --data DIR\n");
        return 2;
    }
    graf_context *ctx;
    if (!open_context(&ctx)) return 1;
    loaded L = {0};
    int ok = load_network(ctx, ckpt, &L);
    graf_chairs_split split = L.cfg.split;
    if (split_name) {
        if (!strcmp(split_name, "default")) split = GRAF_CHAIRS_SPLIT_DEFAULT;
        else if (!strcmp(split_name, "interpolation")) split = GRAF_CHAIRS_SPLIT_INTERPOLATION;
        else {
            fprintf(stderr, "graf-cl chairs evaluate: --split '%s' is neither default nor interpolation\n", split_name);
            ok = 0;
        }
    }
    char err[1024];
    graf_chairs_data *data = NULL;
    if (ok && graf_chairs_data_open(ctx, data_dir, split, &data, err, sizeof err)) {
        fprintf(stderr, "graf-cl chairs evaluate: %s\n", err);
        ok = 0;
    }
    graf_chairs_eval ev;
    if (ok && graf_chairs_evaluate(L.net, data, &L.cfg.loss, L.cfg.background, 32, &ev)) {
        fprintf(stderr, "graf-cl chairs evaluate: %s\n", graf_context_last_error(ctx));
        ok = 0;
    }
    if (ok) {
        const char *sname = split == GRAF_CHAIRS_SPLIT_INTERPOLATION ? "interpolation" : "default";
        if (split != L.cfg.split)
            fprintf(stderr, "graf-cl chairs evaluate: warning: the network was trained on the other split; some of "
                            "these views were seen in training\n");
        printf("split %s: %zu held-out views; per-pixel squared error: network %.6f, nearest training view %.6f "
               "(ratio %.3f)\n", sname, ev.views, ev.network_error, ev.neighbour_error,
               ev.neighbour_error > 0 ? ev.network_error / ev.neighbour_error : 0.0);
        char path[4096];
        if (!json) {
            snprintf(path, sizeof path, "%s.evaluate.json", ckpt);
            json = path;
        }
        char tmp[4200];
        snprintf(tmp, sizeof tmp, "%s.tmp", json);
        FILE *f = fopen(tmp, "w");
        ok = f != NULL;
        if (f) {
            fprintf(f, "{\"checkpoint\": \"%s\", \"data\": \"%s\", \"split\": \"%s\", \"trained_split\": \"%s\", "
                       "\"heldout_views\": %zu, \"network_per_pixel\": %.8g, \"neighbour_per_pixel\": %.8g, "
                       "\"heldout_loss\": %.8g}\n",
                    ckpt, data_dir, sname, L.cfg.split == GRAF_CHAIRS_SPLIT_INTERPOLATION ? "interpolation" : "default",
                    ev.views, ev.network_error, ev.neighbour_error, ev.heldout_loss);
            ok = !fflush(f) && !fsync(fileno(f));
            ok = !fclose(f) && ok && !rename(tmp, json);
        }
        if (!ok) fprintf(stderr, "graf-cl chairs evaluate: cannot write '%s': %s\n", json, strerror(errno));
        else fprintf(stderr, "chairs: wrote %s\n", json);
    }
    graf_chairs_data_release(data);
    graf_chairs_release(L.net);
    graf_context_release(ctx);
    return ok ? 0 : 1;
}

int cmd_chairs(int argc, char **argv)
{
    if (argc < 2 || !strcmp(argv[1], "--help") || !strcmp(argv[1], "-h")) {
        usage(argc < 2 ? stderr : stdout);
        return argc < 2 ? 2 : 0;
    }
    if (!strcmp(argv[1], "train")) return train(argc - 2, argv + 2);
    if (!strcmp(argv[1], "generate")) return generate(argc - 2, argv + 2);
    if (!strcmp(argv[1], "evaluate")) return evaluate(argc - 2, argv + 2);
    fprintf(stderr, "graf-cl chairs: unknown subcommand '%s'\n", argv[1]);
    usage(stderr);
    return 2;
}
