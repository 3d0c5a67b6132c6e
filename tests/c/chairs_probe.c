/* chairs_probe.c — runs the C chairs generator so that tests/test_chairs.py
 * can compare it with tests/chairs_torch.py.
 *
 * chairs_probe f32|f64 step IN.safetensors OUT.safetensors STEPS
 *   IN holds chairs.* weights and the batch: class, view, theta, target_rgb,
 *   target_mask; metadata mask_loss (squared|bce), lambda, lr. Each of STEPS
 *   iterations runs forward, graf_chairs_loss, backward and one Adam step
 *   (β 0.9/0.999, ε 1e-6) over the flat parameters, on the same batch. OUT:
 *   <k>.rgb, <k>.mask, <k>.loss [rgb, mask, total], <k>.act.<name> (the
 *   post-ReLU activations), <k>.grad.<param>; after the last step
 *   param.<param>, exp_avg.<param>, exp_avg_sq.<param>.
 * chairs_probe f32|f64 init CLASSES SIZE SEED OUT.safetensors
 *   graf_chairs_init(seed), then graf_chairs_save.
 * Any failure: exit 1 with one line on stderr. */
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static graf_context *ctx;
static graf_dtype dtype;
static size_t es;

static void die(const char *what, const char *detail)
{
    fprintf(stderr, "chairs_probe: %s: %s\n", what, detail);
    exit(1);
}

static void check(graf_status st, const char *what)
{
    if (st) die(what, graf_context_last_error(ctx)[0] ? graf_context_last_error(ctx) : graf_status_string(st));
}

static cl_mem make(size_t n)
{
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, (n ? n : 1) * es, NULL, &e);
    if (e != CL_SUCCESS) die("buffer", graf_status_string((graf_status)e));
    const cl_uchar zero = 0;
    clEnqueueFillBuffer(graf_context_queue(ctx), b, &zero, 1, 0, (n ? n : 1) * es, 0, NULL, NULL);
    return b;
}

/* A file tensor (F32/F64) on the device in the model's dtype. */
static graf_tensor upload(const graf_safetensors *st, const char *name)
{
    const graf_file_tensor *t = graf_safetensors_find(st, name);
    if (!t || (t->dtype != GRAF_FILE_F32 && t->dtype != GRAF_FILE_F64) || t->ndim > 4) die(name, "missing or not F32/F64");
    void *host = malloc(t->numel * es + 1);
    for (size_t i = 0; i < t->numel; ++i) {
        double v;
        if (t->dtype == GRAF_FILE_F64) memcpy(&v, (const char *)t->data + 8 * i, 8);
        else {
            float f;
            memcpy(&f, (const char *)t->data + 4 * i, 4);
            v = f;
        }
        if (dtype == GRAF_DTYPE_FLOAT64) ((double *)host)[i] = v;
        else ((float *)host)[i] = (float)v;
    }
    cl_mem b = make(t->numel);
    clEnqueueWriteBuffer(graf_context_queue(ctx), b, CL_TRUE, 0, t->numel * es, host, 0, NULL, NULL);
    free(host);
    graf_tensor d = graf_tensor_1d(b, 0, dtype, t->numel);
    d.ndim = t->ndim;
    for (int i = 0; i < t->ndim; ++i) d.shape[i] = t->shape[i];
    return d;
}

/* Adds a device tensor (dense or with a leading dimension) to the writer. */
static void add(graf_safetensors_writer *w, const char *name, const graf_tensor *t)
{
    size_t n = graf_tensor_numel(t);
    char *host = malloc(n * es + 1);
    if (t->ndim == 2 && t->strides[0] && (size_t)t->strides[0] != t->shape[1]) {
        const size_t origin[3] = {t->offset, 0, 0}, host_origin[3] = {0, 0, 0};
        const size_t region[3] = {t->shape[1] * es, t->shape[0], 1};
        clEnqueueReadBufferRect(graf_context_queue(ctx), t->buffer, CL_TRUE, origin, host_origin, region,
                                (size_t)t->strides[0] * es, 0, t->shape[1] * es, 0, host, 0, NULL, NULL);
    } else {
        clEnqueueReadBuffer(graf_context_queue(ctx), t->buffer, CL_TRUE, t->offset, n * es, host, 0, NULL, NULL);
    }
    check(graf_safetensors_writer_add(w, name, dtype == GRAF_DTYPE_FLOAT64 ? GRAF_FILE_F64 : GRAF_FILE_F32, t->ndim,
                                      t->shape, host), name);
    free(host);
}

static void save(graf_safetensors_writer *w, const char *path)
{
    char err[600];
    if (graf_safetensors_writer_save(w, path, err, sizeof err)) die("save", err);
    graf_safetensors_writer_free(w);
}

static int run_init(int argc, char **argv)
{
    if (argc != 7) die("usage", "chairs_probe f32|f64 init CLASSES SIZE SEED OUT");
    graf_chairs_config cfg = graf_chairs_config_default();
    cfg.classes = (unsigned)atoi(argv[3]);
    cfg.size = (unsigned)atoi(argv[4]);
    cfg.dtype = dtype;
    graf_chairs *net;
    check(graf_chairs_create(ctx, &cfg, &net), "create");
    check(graf_chairs_init(net, strtoull(argv[5], NULL, 10)), "init");
    graf_safetensors_writer *w;
    graf_safetensors_writer_new(&w);
    check(graf_chairs_save(net, w), "save");
    save(w, argv[6]);
    graf_chairs_release(net);
    return 0;
}

static int run_step(int argc, char **argv)
{
    if (argc != 6) die("usage", "chairs_probe f32|f64 step IN OUT STEPS");
    char err[600];
    graf_safetensors *in;
    if (graf_safetensors_load(argv[3], &in, err, sizeof err)) die("load", err);
    graf_chairs_config cfg = graf_chairs_config_default();
    cfg.dtype = dtype;
    if (graf_chairs_config_from_checkpoint(in, &cfg, err, sizeof err)) die("config", err);
    graf_chairs *net;
    check(graf_chairs_create(ctx, &cfg, &net), "create");
    if (graf_chairs_load(net, in, err, sizeof err)) die("load", err);
    graf_tensor c = upload(in, "class"), v = upload(in, "view"), th = upload(in, "theta");
    graf_tensor t_rgb = upload(in, "target_rgb"), t_mask = upload(in, "target_mask");
    graf_chairs_loss_config lc = graf_chairs_loss_config_default();
    const char *ml = graf_safetensors_metadata(in, "mask_loss");
    if (ml && !strcmp(ml, "bce")) lc.mask_loss = GRAF_CHAIRS_MASK_BCE;
    const char *lam = graf_safetensors_metadata(in, "lambda");
    if (lam) lc.lambda = atof(lam);
    graf_adam_params hp = {5e-4, 0.9, 0.999, 1e-6, 0.0};
    const char *lr = graf_safetensors_metadata(in, "lr");
    if (lr) hp.lr = atof(lr);

    const size_t B = c.shape[0], S = cfg.size, P = graf_chairs_param_elements(net);
    graf_tensor img = graf_tensor_1d(NULL, 0, dtype, B * 3 * S * S);
    img.ndim = 4;
    img.shape[0] = B;
    img.shape[1] = 3;
    img.shape[2] = img.shape[3] = S;
    graf_tensor rgb = img, mask = img, d_rgb = img, d_mask = img;
    rgb.buffer = make(B * 3 * S * S);
    mask.buffer = make(B * 3 * S * S);
    d_rgb.buffer = make(B * 3 * S * S);
    d_mask.buffer = make(B * 3 * S * S);
    graf_tensor m1 = graf_tensor_1d(make(P), 0, dtype, P), m2 = graf_tensor_1d(make(P), 0, dtype, P);

    graf_safetensors_writer *w;
    graf_safetensors_writer_new(&w);
    char name[160];
    const int steps = atoi(argv[5]);
    for (int k = 0; k < steps; ++k) {
        graf_chairs_loss_value lv;
        check(graf_chairs_forward(net, &c, &v, &th, &rgb, &mask), "forward");
        check(graf_chairs_loss(net, &rgb, &mask, &t_rgb, &t_mask, &lc, &lv, &d_rgb, &d_mask), "loss");
        check(graf_chairs_backward(net, &d_rgb, &d_mask), "backward");
        snprintf(name, sizeof name, "%d.rgb", k);
        add(w, name, &rgb);
        snprintf(name, sizeof name, "%d.mask", k);
        add(w, name, &mask);
        double l3[3] = {lv.rgb, lv.mask, lv.total};
        const size_t three = 3;
        snprintf(name, sizeof name, "%d.loss", k);
        graf_safetensors_writer_add(w, name, GRAF_FILE_F64, 1, &three, l3);
        for (size_t a = 0; a < graf_chairs_activation_count(net); ++a) {
            const char *an;
            graf_tensor t;
            check(graf_chairs_activation(net, a, &an, &t), "activation");
            snprintf(name, sizeof name, "%d.act.%s", k, an);
            add(w, name, &t);
        }
        for (size_t i = 0; i < graf_chairs_param_count(net); ++i) {
            const char *pn;
            graf_tensor val, g;
            check(graf_chairs_param(net, i, &pn, &val, &g), "param");
            snprintf(name, sizeof name, "%d.grad.%s", k, pn);
            add(w, name, &g);
        }
        graf_tensor p, g;
        check(graf_chairs_params(net, &p, &g), "params");
        check(graf_adam_step(ctx, &hp, (uint64_t)k + 1, &p, &g, &m1, &m2, NULL), "adam");
    }
    for (size_t i = 0; i < graf_chairs_param_count(net); ++i) {
        const char *pn;
        graf_tensor val, g;
        check(graf_chairs_param(net, i, &pn, &val, &g), "param");
        graf_tensor s1 = val, s2 = val;
        s1.buffer = m1.buffer;
        s2.buffer = m2.buffer;
        snprintf(name, sizeof name, "param.%s", pn);
        add(w, name, &val);
        snprintf(name, sizeof name, "exp_avg.%s", pn);
        add(w, name, &s1);
        snprintf(name, sizeof name, "exp_avg_sq.%s", pn);
        add(w, name, &s2);
    }
    save(w, argv[4]);
    graf_chairs_release(net);
    graf_safetensors_free(in);
    return 0;
}

int main(int argc, char **argv)
{
    if (argc < 3) die("usage", "chairs_probe f32|f64 step|init ...");
    dtype = !strcmp(argv[1], "f64") ? GRAF_DTYPE_FLOAT64 : GRAF_DTYPE_FLOAT32;
    es = graf_dtype_size(dtype);
    if (graf_context_create_default(NULL, &ctx)) die("context", "no OpenCL device");
    int rc = !strcmp(argv[2], "init") ? run_init(argc, argv) : run_step(argc, argv);
    graf_context_release(ctx);
    return rc;
}
