/* discriminator_probe.c — runs the C discriminator on a checkpoint and .npy
 * inputs so that tests/test_discriminator_host.py can compare it with torch.
 *
 * discriminator_probe CKPT f32|f64 OUT_DIR CMD...
 * Prints "config imsize I ndf N nc C" (graf_discriminator_config_from_checkpoint
 * on CKPT's discriminator.* tensors), loads them, then runs each CMD in order;
 * outputs are OUT_DIR/<k>_<what>.npy for the k-th command (0-based):
 *   fwd,X.npy,TRAIN[,U.npy,P]  forward (flip where U[b] < P): <k>_logits.npy,
 *                              <k>_act<n>.npy (LeakyReLU inputs), <k>_state.safetensors (u, v after)
 *   gan,T                      graf_gan_loss on the last logits: <k>_loss.npy, <k>_dlogits.npy
 *   bwd,DL.npy|@[,dx]          backward with DL.npy or (@) the last gan's d_logits; dx: <k>_dx.npy
 *   r1,GAMMA,pixel|image,exact|fd,STEP   <k>_r1.npy (the value)
 *   zero | grads               zero_grad | <k>_grads.safetensors ("grad.main.<i>.weight_orig")
 *   save,PATH | load,PATH | init,SEED
 * Arrays are of the model's dtype. Any failure: exit 1 with one line on stderr. */
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int die(const char *what, const char *detail)
{
    fprintf(stderr, "discriminator_probe: %s: %s\n", what, detail);
    exit(1);
}

static graf_context *ctx;
static graf_dtype dtype;
static size_t es;

static cl_mem make(size_t n, const void *host)
{
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE | (host ? CL_MEM_COPY_HOST_PTR : 0),
                              (n ? n : 1) * es, (void *)host, &e);
    if (e != CL_SUCCESS) die("buffer", graf_status_string((graf_status)e));
    return b;
}

/* An .npy of the model's dtype on the device, as a tensor of its shape. */
static graf_tensor load_npy(const char *path, cl_mem *buf)
{
    char err[600];
    graf_npy a;
    if (graf_npy_load(path, &a, err, sizeof err)) die("npy", err);
    if (a.tensor.dtype != (dtype == GRAF_DTYPE_FLOAT64 ? GRAF_FILE_F64 : GRAF_FILE_F32) || a.tensor.ndim > 4)
        die(path, "must be <= 4-D and of the model's dtype");
    *buf = make(a.tensor.numel, a.tensor.data);
    graf_tensor t = graf_tensor_1d(*buf, 0, dtype, a.tensor.numel);
    t.ndim = a.tensor.ndim;
    for (int i = 0; i < t.ndim; ++i) t.shape[i] = a.tensor.shape[i];
    graf_npy_free(&a);
    return t;
}

static void save_npy(const char *dir, int k, const char *what, const graf_tensor *t)
{
    size_t n = graf_tensor_numel(t);
    void *host = malloc(n * es + 1);
    if (clEnqueueReadBuffer(graf_context_queue(ctx), t->buffer, CL_TRUE, t->offset, n * es, host, 0, NULL, NULL))
        die("read", what);
    char path[512], err[600];
    snprintf(path, sizeof path, "%s/%d_%s.npy", dir, k, what);
    if (graf_npy_save(path, dtype == GRAF_DTYPE_FLOAT64 ? GRAF_FILE_F64 : GRAF_FILE_F32, t->ndim, t->shape, host, err, sizeof err))
        die("save", err);
    free(host);
}

static void save_value(const char *dir, int k, const char *what, double v)
{
    char path[512], err[600];
    size_t one = 1;
    snprintf(path, sizeof path, "%s/%d_%s.npy", dir, k, what);
    if (graf_npy_save(path, GRAF_FILE_F64, 1, &one, &v, err, sizeof err)) die("save", err);
}

static void check(graf_status st, const char *what)
{
    if (st) die(what, graf_context_last_error(ctx));
}

int main(int argc, char **argv)
{
    if (argc < 4) die("usage", "see the comment at the top of discriminator_probe.c");
    char err[600];
    graf_safetensors *st = NULL;
    if (graf_safetensors_load(argv[1], &st, err, sizeof err)) die("checkpoint", err);
    graf_discriminator_config cfg = graf_discriminator_config_default();
    if (strcmp(argv[2], "f32") && strcmp(argv[2], "f64")) die("dtype", "must be f32 or f64");
    cfg.dtype = dtype = strcmp(argv[2], "f64") ? GRAF_DTYPE_FLOAT32 : GRAF_DTYPE_FLOAT64;
    es = graf_dtype_size(dtype);
    const char *dir = argv[3];
    if (graf_discriminator_config_from_checkpoint(st, "discriminator", &cfg, err, sizeof err)) die("config", err);
    printf("config imsize %u ndf %u nc %u\n", cfg.imsize, cfg.ndf, cfg.nc);
    fflush(stdout);
    if (graf_context_create_default(NULL, &ctx)) die("context", "no device");
    graf_discriminator *d = NULL;
    check(graf_discriminator_create(ctx, &cfg, &d), "create");
    if (graf_discriminator_load(d, st, "discriminator", err, sizeof err)) die("load", err);
    graf_safetensors_free(st);

    cl_mem logits = NULL, dlog = NULL;
    size_t B = 0;
    for (int k = 0; k + 4 < argc; ++k) {
        char *cmd = strdup(argv[k + 4]), *f[6] = {0};
        int nf = 0;
        for (char *tok = strtok(cmd, ","); tok && nf < 6; tok = strtok(NULL, ",")) f[nf++] = tok;
        if (!nf) die("command", "empty");
        if (!strcmp(f[0], "fwd") && (nf == 3 || nf == 5)) {
            cl_mem bx, bu = NULL;
            graf_tensor x = load_npy(f[1], &bx), u;
            if (nf == 5) u = load_npy(f[3], &bu);
            B = x.ndim == 4 ? x.shape[0] : 1;
            if (logits) clReleaseMemObject(logits);
            if (dlog) clReleaseMemObject(dlog);
            logits = make(B, NULL), dlog = make(B, NULL);
            graf_tensor tl = graf_tensor_1d(logits, 0, dtype, B);
            check(graf_discriminator_forward(d, &x, nf == 5 ? &u : NULL, nf == 5 ? atof(f[4]) : 0.0, atoi(f[2]), &tl),
                  "forward");
            save_npy(dir, k, "logits", &tl);
            for (size_t n = 0; n < graf_discriminator_leaky_relu_count(d); ++n) {
                graf_tensor a;
                char what[32];
                check(graf_discriminator_leaky_relu_input(d, n, &a, NULL), "leaky_relu_input");
                snprintf(what, sizeof what, "act%zu", n);
                save_npy(dir, k, what, &a);
            }
            graf_safetensors_writer *w = NULL;
            char path[512];
            snprintf(path, sizeof path, "%s/%d_state.safetensors", dir, k);
            graf_safetensors_writer_new(&w);
            check(graf_discriminator_save(d, w, "discriminator"), "save");
            if (graf_safetensors_writer_save(w, path, err, sizeof err)) die("save", err);
            graf_safetensors_writer_free(w);
            clReleaseMemObject(bx);
            if (bu) clReleaseMemObject(bu);
        } else if (!strcmp(f[0], "gan") && nf == 2) {
            if (!logits) die("gan", "needs a forward first");
            graf_tensor tl = graf_tensor_1d(logits, 0, dtype, B), td = graf_tensor_1d(dlog, 0, dtype, B);
            double loss;
            check(graf_gan_loss(ctx, &tl, atof(f[1]), &loss, &td), "gan_loss");
            save_value(dir, k, "loss", loss);
            save_npy(dir, k, "dlogits", &td);
        } else if (!strcmp(f[0], "bwd") && (nf == 2 || nf == 3)) {
            cl_mem bd = NULL, bdx = NULL;
            graf_tensor td = strcmp(f[1], "@") ? load_npy(f[1], &bd) : graf_tensor_1d(dlog, 0, dtype, B);
            const graf_discriminator_config *c = graf_discriminator_get_config(d);
            graf_tensor dx = graf_tensor_1d(NULL, 0, dtype, 0);
            if (nf == 3) {
                bdx = make(B * c->nc * c->imsize * c->imsize, NULL);
                dx = graf_tensor_1d(bdx, 0, dtype, B * c->nc * c->imsize * c->imsize);
                dx.ndim = 4, dx.shape[0] = B, dx.shape[1] = c->nc, dx.shape[2] = dx.shape[3] = c->imsize;
            }
            check(graf_discriminator_backward(d, &td, nf == 3 ? &dx : NULL), "backward");
            if (nf == 3) save_npy(dir, k, "dx", &dx);
            if (bd) clReleaseMemObject(bd);
            if (bdx) clReleaseMemObject(bdx);
        } else if (!strcmp(f[0], "r1") && nf == 5) {
            double value;
            graf_r1_normalisation norm = !strcmp(f[2], "pixel") ? GRAF_R1_PER_PIXEL : !strcmp(f[2], "image") ? GRAF_R1_PER_IMAGE : (graf_r1_normalisation)7;
            graf_r1_method m = !strcmp(f[3], "exact") ? GRAF_R1_EXACT : !strcmp(f[3], "fd") ? GRAF_R1_FINITE_DIFFERENCE : (graf_r1_method)7;
            check(graf_discriminator_r1(d, atof(f[1]), norm, m, atof(f[4]), &value), "r1");
            save_value(dir, k, "r1", value);
        } else if (!strcmp(f[0], "zero") && nf == 1) {
            check(graf_discriminator_zero_grad(d), "zero_grad");
        } else if (!strcmp(f[0], "grads") && nf == 1) {
            graf_safetensors_writer *w = NULL;
            graf_safetensors_writer_new(&w);
            for (size_t i = 0; i < graf_discriminator_param_count(d); ++i) {
                const char *name;
                graf_tensor g;
                check(graf_discriminator_param(d, i, &name, NULL, &g), "param");
                size_t n = graf_tensor_numel(&g);
                if (!n) continue; /* u, v */
                void *host = malloc(n * es);
                if (clEnqueueReadBuffer(graf_context_queue(ctx), g.buffer, CL_TRUE, 0, n * es, host, 0, NULL, NULL))
                    die("read", name);
                char full[128];
                snprintf(full, sizeof full, "grad.%s", name);
                graf_safetensors_writer_add(w, full, dtype == GRAF_DTYPE_FLOAT64 ? GRAF_FILE_F64 : GRAF_FILE_F32, g.ndim, g.shape, host);
                free(host);
            }
            char path[512];
            snprintf(path, sizeof path, "%s/%d_grads.safetensors", dir, k);
            if (graf_safetensors_writer_save(w, path, err, sizeof err)) die("grads", err);
            graf_safetensors_writer_free(w);
        } else if (!strcmp(f[0], "save") && nf == 2) {
            graf_safetensors_writer *w = NULL;
            graf_safetensors_writer_new(&w);
            check(graf_discriminator_save(d, w, "discriminator"), "save");
            if (graf_safetensors_writer_save(w, f[1], err, sizeof err)) die("save", err);
            graf_safetensors_writer_free(w);
        } else if (!strcmp(f[0], "load") && nf == 2) {
            graf_safetensors *s2 = NULL;
            if (graf_safetensors_load(f[1], &s2, err, sizeof err)) die("load", err);
            if (graf_discriminator_load(d, s2, "discriminator", err, sizeof err)) die("load", err);
            graf_safetensors_free(s2);
        } else if (!strcmp(f[0], "init") && nf == 2) {
            check(graf_discriminator_init(d, strtoull(f[1], NULL, 10), 0), "init");
        } else
            die("command", argv[k + 4]);
        free(cmd);
    }
    if (logits) clReleaseMemObject(logits);
    if (dlog) clReleaseMemObject(dlog);
    graf_discriminator_release(d);
    graf_context_release(ctx);
    return 0;
}
