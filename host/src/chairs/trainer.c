/* trainer.c — training the chairs generator (graf_cl/chairs.h): the
 * iteration, the plateau schedule and the checkpoint. train_config.c reads
 * the YAML; evaluate.c scores held-out views. */
#include "chairs_internal.h"

#include <Random123/philox.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const FORMAT = "graf_cl.chairs/1";
enum { PURPOSE_VIEWS = 1, STREAM_THETA = 2 };

struct graf_chairs_trainer {
    graf_context *ctx;
    graf_chairs_train_config cfg;
    const graf_chairs_data *data;
    graf_chairs *net;
    size_t *train;          /* indices of the training views */
    size_t n_train;
    uint64_t iteration, adam_step;
    graf_plateau_lr plateau;
    cl_mem exp_avg, exp_avg_sq;
    cl_mem idx;             /* [B] cl_uint */
    cl_mem class_in, view_in, theta, t_rgb, t_mask, rgb, mask, d_rgb, d_mask;
    float *host_class, *host_view; /* staging (float32 or float64 by dtype) */
};

static graf_status fail(char *err, size_t len, graf_status st, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static graf_status fail(char *err, size_t len, graf_status st, const char *fmt, ...)
{
    if (err && len) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, len, fmt, ap);
        va_end(ap);
    }
    return st;
}

static cl_mem buffer(graf_context *ctx, size_t bytes, graf_status *st)
{
    if (*st) return NULL;
    cl_int e;
    cl_mem b = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, bytes ? bytes : 1, NULL, &e);
    if (e != CL_SUCCESS) *st = (graf_status)e;
    return b;
}

static graf_status zero(graf_context *ctx, cl_mem b, size_t bytes)
{
    const cl_uchar z = 0;
    cl_int e = clEnqueueFillBuffer(graf_context_queue(ctx), b, &z, 1, 0, bytes, 0, NULL, NULL);
    return e ? (graf_status)e : GRAF_SUCCESS;
}

void graf_chairs_trainer_release(graf_chairs_trainer *t)
{
    if (!t) return;
    cl_mem all[] = {t->exp_avg, t->exp_avg_sq, t->idx, t->class_in, t->view_in, t->theta, t->t_rgb,
                    t->t_mask, t->rgb, t->mask, t->d_rgb, t->d_mask};
    for (size_t i = 0; i < sizeof all / sizeof *all; ++i)
        if (all[i]) clReleaseMemObject(all[i]);
    graf_chairs_release(t->net);
    free(t->train);
    free(t->host_class);
    free(t->host_view);
    free(t);
}

static graf_status plateau_init(graf_chairs_trainer *t)
{
    graf_plateau_params pp = graf_plateau_params_default();
    pp.factor = t->cfg.plateau_factor;
    pp.patience = t->cfg.plateau_patience;
    return graf_plateau_lr_init(t->ctx, &t->plateau, t->cfg.lr, &pp);
}

graf_status graf_chairs_trainer_create(graf_context *ctx, const graf_chairs_train_config *cfg,
                                       const graf_chairs_data *data, graf_chairs_trainer **out, char *err,
                                       size_t len)
{
    if (!ctx || !cfg || !data || !out) return fail(err, len, GRAF_ERROR_NULL_HANDLE, "chairs train: NULL argument");
    *out = NULL;
    graf_status st = graf_chairs_train_config_validate(cfg, err, len);
    if (st) return st;
    graf_chairs_trainer *t = calloc(1, sizeof *t);
    if (!t) return fail(err, len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "chairs train: out of memory");
    t->ctx = ctx;
    t->cfg = *cfg;
    t->data = data;
    t->train = malloc((data->count ? data->count : 1) * sizeof *t->train);
    for (size_t i = 0; t->train && i < data->count; ++i)
        if (!data->views[i].heldout) t->train[t->n_train++] = i;
    if (!t->train || !t->n_train) {
        graf_chairs_trainer_release(t);
        return fail(err, len, GRAF_ERROR_CONFIG, "chairs train: the data has no training views");
    }
    graf_chairs_config nc = graf_chairs_config_default();
    nc.classes = (unsigned)data->classes;
    nc.size = cfg->size;
    if ((st = graf_chairs_create(ctx, &nc, &t->net)) || (st = graf_chairs_init(t->net, cfg->seed))) {
        fail(err, len, st, "chairs train: %s", graf_context_last_error(ctx));
        graf_chairs_trainer_release(t);
        return st;
    }
    const size_t P = graf_chairs_param_elements(t->net), B = cfg->batch, S = cfg->size, es = sizeof(float);
    t->exp_avg = buffer(ctx, P * es, &st);
    t->exp_avg_sq = buffer(ctx, P * es, &st);
    t->idx = buffer(ctx, B * sizeof(cl_uint), &st);
    t->class_in = buffer(ctx, B * data->classes * es, &st);
    t->view_in = buffer(ctx, B * GRAF_CHAIRS_VIEW_DIM * es, &st);
    t->theta = buffer(ctx, B * GRAF_CHAIRS_THETA_DIM * es, &st);
    cl_mem *imgs[] = {&t->t_rgb, &t->t_mask, &t->rgb, &t->mask, &t->d_rgb, &t->d_mask};
    for (size_t i = 0; i < 6; ++i) *imgs[i] = buffer(ctx, B * 3 * S * S * es, &st);
    t->host_class = malloc(B * data->classes * es);
    t->host_view = malloc(B * GRAF_CHAIRS_VIEW_DIM * es);
    if (!st && (!t->host_class || !t->host_view)) st = GRAF_ERROR_OUT_OF_HOST_MEMORY;
    if (!st) st = zero(ctx, t->exp_avg, P * es);
    if (!st) st = zero(ctx, t->exp_avg_sq, P * es);
    if (!st) st = plateau_init(t);
    if (st) {
        fail(err, len, st, "chairs train: cannot set up the run (%s)", graf_status_string(st));
        graf_chairs_trainer_release(t);
        return st;
    }
    *out = t;
    return GRAF_SUCCESS;
}

graf_chairs *graf_chairs_trainer_network(graf_chairs_trainer *t) { return t ? t->net : NULL; }
const graf_chairs_train_config *graf_chairs_trainer_config(const graf_chairs_trainer *t) { return t ? &t->cfg : NULL; }
uint64_t graf_chairs_trainer_iteration(const graf_chairs_trainer *t) { return t ? t->iteration : 0; }
double graf_chairs_trainer_lr(const graf_chairs_trainer *t) { return t ? t->plateau.lr : 0.0; }

static graf_tensor img4(cl_mem b, size_t B, size_t S)
{
    graf_tensor x = graf_tensor_1d(b, 0, GRAF_DTYPE_FLOAT32, B * 3 * S * S);
    x.ndim = 4;
    x.shape[0] = B;
    x.shape[1] = 3;
    x.shape[2] = x.shape[3] = S;
    return x;
}

/* Training view of slot b at an iteration: Philox(seed; b, iteration, purpose). */
static size_t draw_view(const graf_chairs_trainer *t, size_t b)
{
    const uint64_t it = t->iteration, seed = t->cfg.seed;
    philox4x32_ctr_t c = {{(uint32_t)b, (uint32_t)it, (uint32_t)(it >> 32), PURPOSE_VIEWS}};
    philox4x32_key_t k = {{(uint32_t)seed, (uint32_t)(seed >> 32)}};
    philox4x32_ctr_t r = philox4x32(c, k);
    return t->train[(size_t)(((uint64_t)r.v[0] * t->n_train) >> 32)];
}

graf_status graf_chairs_trainer_step(graf_chairs_trainer *t, graf_chairs_loss_value *loss)
{
    if (!t || !loss) return GRAF_ERROR_NULL_HANDLE;
    const graf_chairs_train_config *c = &t->cfg;
    const size_t B = c->batch, S = c->size, C = t->data->classes;
    cl_command_queue q = graf_context_queue(t->ctx);
    cl_uint idx[4096];
    if (B > sizeof idx / sizeof *idx) return graf_fail(t->ctx, GRAF_ERROR_CONFIG, "chairs train: batch too large");
    memset(t->host_class, 0, B * C * sizeof(float));
    for (size_t b = 0; b < B; ++b) {
        const size_t v = draw_view(t, b);
        const ch_view *w = &t->data->views[v];
        idx[b] = (cl_uint)v;
        t->host_class[b * C + w->model] = 1.0f;
        double vv[4];
        graf_chairs_view_vector(w->elevation, w->azimuth, vv);
        for (int k = 0; k < 4; ++k) t->host_view[4 * b + k] = (float)vv[k];
    }
    cl_int e = clEnqueueWriteBuffer(q, t->idx, CL_FALSE, 0, B * sizeof(cl_uint), idx, 0, NULL, NULL);
    if (!e) e = clEnqueueWriteBuffer(q, t->class_in, CL_FALSE, 0, B * C * sizeof(float), t->host_class, 0, NULL, NULL);
    if (!e) e = clEnqueueWriteBuffer(q, t->view_in, CL_TRUE, 0, B * 4 * sizeof(float), t->host_view, 0, NULL, NULL);
    if (e) return graf_fail(t->ctx, (graf_status)e, "chairs train: uploading the batch");

    graf_tensor theta = graf_tensor_2d(t->theta, 0, GRAF_DTYPE_FLOAT32, B, GRAF_CHAIRS_THETA_DIM);
    graf_tensor cls = graf_tensor_2d(t->class_in, 0, GRAF_DTYPE_FLOAT32, B, C);
    graf_tensor view = graf_tensor_2d(t->view_in, 0, GRAF_DTYPE_FLOAT32, B, GRAF_CHAIRS_VIEW_DIM);
    graf_tensor t_rgb = img4(t->t_rgb, B, S), t_mask = img4(t->t_mask, B, S), rgb = img4(t->rgb, B, S),
                mask = img4(t->mask, B, S), d_rgb = img4(t->d_rgb, B, S), d_mask = img4(t->d_mask, B, S);
    const double coeff = graf_augment_schedule(c->aug_c0, c->aug_c1, c->aug_gamma, t->iteration);
    const size_t side = t->data->side, nhwc[4] = {t->data->count, side, side, 4};
    graf_status st = graf_rng_uniform(t->ctx, c->seed, STREAM_THETA, 8 * B * t->iteration, &theta, NULL);
    if (!st) st = graf_augment_theta(t->ctx, &theta, c->spread, coeff, &theta, NULL);
    if (!st) st = graf_augment_target_u8(t->ctx, t->data->images, 0, nhwc, t->idx, 0, &theta, c->background, &t_rgb,
                                         &t_mask, NULL);
    if (!st) st = graf_chairs_forward(t->net, &cls, &view, &theta, &rgb, &mask);
    if (!st) st = graf_chairs_loss(t->net, &rgb, &mask, &t_rgb, &t_mask, &c->loss, loss, &d_rgb, &d_mask);
    if (st == GRAF_ERROR_NUMERIC)
        return graf_fail(t->ctx, st, "chairs train: iteration %llu: the loss is not finite (rgb %g, mask %g)",
                         (unsigned long long)t->iteration, loss->rgb, loss->mask);
    if (!st) st = graf_chairs_backward(t->net, &d_rgb, &d_mask);
    graf_tensor p, g;
    if (!st) st = graf_chairs_params(t->net, &p, &g);
    const size_t P = graf_tensor_numel(&p);
    graf_tensor m1 = graf_tensor_1d(t->exp_avg, 0, GRAF_DTYPE_FLOAT32, P),
                m2 = graf_tensor_1d(t->exp_avg_sq, 0, GRAF_DTYPE_FLOAT32, P);
    graf_adam_params hp = {t->plateau.lr, c->beta1, c->beta2, c->eps, 0.0};
    if (!st) st = graf_adam_step(t->ctx, &hp, t->adam_step + 1, &p, &g, &m1, &m2, NULL);
    if (st) return st;
    t->adam_step++;
    t->iteration++;
    return GRAF_SUCCESS;
}

graf_status graf_chairs_trainer_end_epoch(graf_chairs_trainer *t, double metric, int *reduced)
{
    if (!t) return GRAF_ERROR_NULL_HANDLE;
    return graf_plateau_lr_step(t->ctx, &t->plateau, metric, reduced);
}

/* ------------------------------------------------------------ checkpoint */

static graf_status add_meta(graf_safetensors_writer *w, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static graf_status add_meta(graf_safetensors_writer *w, const char *key, const char *fmt, ...)
{
    char v[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(v, sizeof v, fmt, ap);
    va_end(ap);
    return graf_safetensors_writer_metadata(w, key, v);
}

graf_status graf_chairs_trainer_save(graf_chairs_trainer *t, const char *path, char *err, size_t len)
{
    if (!t || !path) return fail(err, len, GRAF_ERROR_NULL_HANDLE, "chairs save: NULL argument");
    graf_safetensors_writer *w;
    graf_status st = graf_safetensors_writer_new(&w);
    if (st) return fail(err, len, st, "chairs save: out of memory");
    st = graf_chairs_save(t->net, w);
    const size_t P = graf_chairs_param_elements(t->net);
    float *host = malloc(P * sizeof(float));
    const cl_mem states[2] = {t->exp_avg, t->exp_avg_sq};
    const char *names[2] = {"adam.exp_avg", "adam.exp_avg_sq"};
    for (int k = 0; k < 2 && !st; ++k) {
        if (!host) st = GRAF_ERROR_OUT_OF_HOST_MEMORY;
        else if (clEnqueueReadBuffer(graf_context_queue(t->ctx), states[k], CL_TRUE, 0, P * sizeof(float), host, 0,
                                     NULL, NULL))
            st = GRAF_ERROR_IO;
        else st = graf_safetensors_writer_add(w, names[k], GRAF_FILE_F32, 1, &P, host);
    }
    free(host);
    const graf_chairs_train_config *c = &t->cfg;
    const graf_plateau_lr *pl = &t->plateau;
    if (!st) st = graf_safetensors_writer_metadata(w, "format", FORMAT);
    if (!st) st = add_meta(w, "iteration", "%llu", (unsigned long long)t->iteration);
    if (!st) st = add_meta(w, "adam.step", "%llu", (unsigned long long)t->adam_step);
    if (!st) st = add_meta(w, "plateau.lr", "%.17g", pl->lr);
    if (!st) st = add_meta(w, "plateau.best", "%.17g", pl->best);
    if (!st) st = add_meta(w, "plateau.num_bad_epochs", "%lld", (long long)pl->num_bad_epochs);
    if (!st) st = add_meta(w, "plateau.cooldown_counter", "%lld", (long long)pl->cooldown_counter);
    if (!st) st = add_meta(w, "plateau.last_epoch", "%lld", (long long)pl->last_epoch);
    if (!st) st = add_meta(w, "classes", "%zu", t->data->classes);
    char *cfg_text = NULL;
    if (!st) st = ch_train_config_text(c, &cfg_text);
    if (!st) st = graf_safetensors_writer_metadata(w, "config", cfg_text);
    free(cfg_text);
    if (!st) st = graf_safetensors_writer_save(w, path, err, len);
    else fail(err, len, st, "chairs save: cannot assemble the checkpoint for '%s'", path);
    graf_safetensors_writer_free(w);
    return st;
}

static graf_status meta_u64(const graf_safetensors *st, const char *key, const char *path, uint64_t *out, char *err,
                            size_t len)
{
    const char *v = graf_safetensors_metadata(st, key);
    char *end;
    if (!v || !*v) return fail(err, len, GRAF_ERROR_MISSING, "%s: checkpoint metadata has no '%s'", path, key);
    unsigned long long x = strtoull(v, &end, 10);
    if (*end) return fail(err, len, GRAF_ERROR_PARSE, "%s: metadata '%s' = '%s' is not an integer", path, key, v);
    *out = x;
    return GRAF_SUCCESS;
}

static graf_status meta_double(const graf_safetensors *st, const char *key, const char *path, double *out,
                               char *err, size_t len)
{
    const char *v = graf_safetensors_metadata(st, key);
    char *end;
    if (!v || !*v) return fail(err, len, GRAF_ERROR_MISSING, "%s: checkpoint metadata has no '%s'", path, key);
    *out = strtod(v, &end);
    if (*end) return fail(err, len, GRAF_ERROR_PARSE, "%s: metadata '%s' = '%s' is not a number", path, key, v);
    return GRAF_SUCCESS;
}

graf_status graf_chairs_trainer_resume(graf_chairs_trainer *t, const char *path, char *err, size_t len)
{
    if (!t || !path) return fail(err, len, GRAF_ERROR_NULL_HANDLE, "chairs resume: NULL argument");
    graf_safetensors *sf;
    graf_status st = graf_safetensors_load(path, &sf, err, len);
    if (st) return st;
    const char *fmt = graf_safetensors_metadata(sf, "format");
    uint64_t it = 0, step = 0, classes = 0, bad = 0, cool = 0, last = 0;
    graf_chairs_train_config c = t->cfg;
    double lr = 0, best = 0;
    if (!fmt || strcmp(fmt, FORMAT))
        st = fail(err, len, GRAF_ERROR_PARSE, "%s: not a chairs training checkpoint (format '%s', want '%s')", path,
                  fmt ? fmt : "", FORMAT);
    if (!st) st = meta_u64(sf, "classes", path, &classes, err, len);
    if (!st && classes != t->data->classes)
        st = fail(err, len, GRAF_ERROR_CONFIG, "%s: trained on %llu chairs, the data has %zu", path,
                  (unsigned long long)classes, t->data->classes);
    const char *text = graf_safetensors_metadata(sf, "config");
    if (!st && !text) st = fail(err, len, GRAF_ERROR_MISSING, "%s: checkpoint metadata has no 'config'", path);
    if (!st) st = ch_train_config_parse(text, path, &c, err, len);
    if (!st && c.split != t->data->split)
        st = fail(err, len, GRAF_ERROR_CONFIG, "%s: trained with another held-out split than the data was opened with",
                  path);
    if (!st && c.size != t->cfg.size)
        st = fail(err, len, GRAF_ERROR_CONFIG, "%s: a %u-px checkpoint, the run is %u px", path, c.size, t->cfg.size);
    if (!st) st = meta_u64(sf, "iteration", path, &it, err, len);
    if (!st) st = meta_u64(sf, "adam.step", path, &step, err, len);
    if (!st) st = meta_double(sf, "plateau.lr", path, &lr, err, len);
    if (!st) st = meta_double(sf, "plateau.best", path, &best, err, len);
    if (!st) st = meta_u64(sf, "plateau.num_bad_epochs", path, &bad, err, len);
    if (!st) st = meta_u64(sf, "plateau.cooldown_counter", path, &cool, err, len);
    if (!st) st = meta_u64(sf, "plateau.last_epoch", path, &last, err, len);
    if (!st) st = graf_chairs_load(t->net, sf, err, len);
    const size_t P = graf_chairs_param_elements(t->net);
    const cl_mem states[2] = {t->exp_avg, t->exp_avg_sq};
    const char *names[2] = {"adam.exp_avg", "adam.exp_avg_sq"};
    for (int k = 0; k < 2 && !st; ++k) {
        const graf_file_tensor *ft = graf_safetensors_find(sf, names[k]);
        if (!ft || ft->dtype != GRAF_FILE_F32 || ft->numel != P) {
            st = fail(err, len, GRAF_ERROR_SHAPE_MISMATCH, "%s: '%s' must be F32 [%zu]", path, names[k], P);
            break;
        }
        if (clEnqueueWriteBuffer(graf_context_queue(t->ctx), states[k], CL_TRUE, 0, P * sizeof(float), ft->data, 0,
                                 NULL, NULL))
            st = fail(err, len, GRAF_ERROR_IO, "%s: cannot upload '%s'", path, names[k]);
    }
    if (!st) {
        t->cfg = c;
        t->iteration = it;
        t->adam_step = step;
        st = plateau_init(t);
        t->plateau.lr = lr;
        t->plateau.best = best;
        t->plateau.num_bad_epochs = (int64_t)bad;
        t->plateau.cooldown_counter = (int64_t)cool;
        t->plateau.last_epoch = (int64_t)last;
        if (!st && graf_plateau_lr_validate(t->ctx, &t->plateau))
            st = fail(err, len, GRAF_ERROR_PARSE, "%s: the schedule state is invalid (%s)", path,
                      graf_context_last_error(t->ctx));
    }
    graf_safetensors_free(sf);
    return st;
}
