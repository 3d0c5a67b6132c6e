/* trainer_state.c — what a checkpoint holds (graf_cl/trainer.h): the two
 * generators, the discriminator, the RMSprop states, the schedules and the
 * iteration, in GRAF's names; fresh initialisation and resume. */
#include "trainer_internal.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const CHECKPOINT_FORMAT = "graf_cl.train/1";

/* Parameter i of a model (0: generator, 1: EMA generator, 2: discriminator). */
static graf_status model_param(graf_trainer *t, int model, size_t i, const char **name, graf_tensor *v,
                               graf_tensor *g)
{
    if (model == 2) return graf_discriminator_param(t->d, i, name, v, g);
    return graf_generator_param(model ? t->g_ema : t->g, i, name, v, g);
}

static graf_status zero_buffer(graf_trainer *t, cl_mem m, size_t floats)
{
    float zero = 0.0f;
    cl_int e = clEnqueueFillBuffer(graf_context_queue(t->ctx), m, &zero, sizeof zero, 0, floats * sizeof(float), 0,
                                   NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : (graf_status)e;
}

static graf_status optimiser_create(graf_trainer *t, train_optimiser *o, int model, char *err, size_t err_len)
{
    o->n = model == 2 ? graf_discriminator_param_count(t->d) : graf_generator_param_count(t->g);
    o->square_avg = calloc(o->n ? o->n : 1, sizeof *o->square_avg);
    if (!o->square_avg) return train_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: out of memory");
    for (size_t i = 0; i < o->n; ++i) {
        const char *name;
        graf_tensor v, g;
        TRY(model_param(t, model, i, &name, &v, &g));
        if (!g.buffer || !graf_tensor_numel(&g)) continue; /* u, v: buffers, no gradient */
        cl_int e;
        size_t n = graf_tensor_numel(&v);
        o->square_avg[i] = clCreateBuffer(graf_context_cl_context(t->ctx), CL_MEM_READ_WRITE, n * sizeof(float),
                                          NULL, &e);
        if (e != CL_SUCCESS) return train_fail(err, err_len, (graf_status)e, "train: optimiser state of %s", name);
        TRY(zero_buffer(t, o->square_avg[i], n));
    }
    o->steps = 0;
    return GRAF_SUCCESS;
}

graf_status train_optimisers_create(graf_trainer *t, char *err, size_t err_len)
{
    TRY(optimiser_create(t, &t->opt_g, 0, err, err_len));
    return optimiser_create(t, &t->opt_d, 2, err, err_len);
}

void train_optimisers_release(graf_trainer *t)
{
    train_optimiser *os[2] = {&t->opt_g, &t->opt_d};
    for (int k = 0; k < 2; ++k) {
        if (!os[k]->square_avg) continue;
        for (size_t i = 0; i < os[k]->n; ++i)
            if (os[k]->square_avg[i]) clReleaseMemObject(os[k]->square_avg[i]);
        free(os[k]->square_avg);
        os[k]->square_avg = NULL;
    }
}

graf_status train_schedules_init(graf_trainer *t, char *err, size_t err_len)
{
    const graf_train_config *c = &t->cfg;
    graf_status st = graf_multistep_lr_init(t->ctx, &t->opt_g.schedule, c->lr_g, c->milestones, c->n_milestones,
                                            c->lr_anneal);
    if (!st) st = graf_multistep_lr_init(t->ctx, &t->opt_d.schedule, c->lr_d, c->milestones, c->n_milestones,
                                         c->lr_anneal);
    if (st) return train_fail(err, err_len, st, "train: lr schedule: %s", graf_context_last_error(t->ctx));
    return GRAF_SUCCESS;
}

/* Copies every parameter of the generator into the EMA copy (GRAF's deepcopy). */
static graf_status ema_copy(graf_trainer *t)
{
    for (size_t i = 0; i < graf_generator_param_count(t->g); ++i) {
        const char *name;
        graf_tensor v, g, ve, ge;
        TRY(graf_generator_param(t->g, i, &name, &v, &g));
        TRY(graf_generator_param(t->g_ema, i, &name, &ve, &ge));
        TRY(graf_axpby(t->ctx, 1.0, &v, 0.0, &ve, NULL));
    }
    return graf_generator_sync(t->g_ema);
}

graf_status graf_trainer_init(graf_trainer *t, char *err, size_t err_len)
{
    if (!t) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_init: trainer is NULL");
    graf_status st = graf_generator_init(t->g, t->seed, TRAIN_STREAM_G_INIT);
    if (!st) st = graf_generator_sync(t->g);
    if (!st) st = ema_copy(t);
    if (!st) st = graf_discriminator_init(t->d, t->seed, TRAIN_STREAM_D_INIT);
    if (st) return train_fail(err, err_len, st, "train: init: %s", graf_context_last_error(t->ctx));
    train_optimisers_release(t);
    TRY(train_optimisers_create(t, err, err_len));
    TRY(train_schedules_init(t, err, err_len));
    t->iteration = 0;
    t->perm_epoch = -1;
    return graf_context_finish(t->ctx);
}

/* ------------------------------------------------------------- saving */

static char *schedule_json(const graf_multistep_lr *s)
{
    cJSON *o = cJSON_CreateObject();
    char buf[64];
    /* doubles as "%.17g" text: exact round trip, bit-identical resume */
    snprintf(buf, sizeof buf, "%.17g", s->lr);
    cJSON_AddStringToObject(o, "lr", buf);
    snprintf(buf, sizeof buf, "%.17g", s->base_lr);
    cJSON_AddStringToObject(o, "base_lr", buf);
    snprintf(buf, sizeof buf, "%.17g", s->gamma);
    cJSON_AddStringToObject(o, "gamma", buf);
    cJSON_AddNumberToObject(o, "last_epoch", (double)s->last_epoch);
    cJSON *m = cJSON_AddArrayToObject(o, "milestones");
    for (uint32_t i = 0; i < s->n_milestones; ++i) cJSON_AddItemToArray(m, cJSON_CreateNumber((double)s->milestones[i]));
    char *text = cJSON_PrintUnformatted(o);
    cJSON_Delete(o);
    return text;
}

/* torch's RMSprop param_groups, for the converter to GRAF's model.pt. */
static char *param_groups_json(const graf_trainer *t, const train_optimiser *o)
{
    cJSON *groups = cJSON_CreateArray(), *g = cJSON_CreateObject();
    cJSON_AddNumberToObject(g, "lr", o->schedule.lr);
    cJSON_AddNumberToObject(g, "alpha", t->cfg.rmsprop_alpha);
    cJSON_AddNumberToObject(g, "eps", t->cfg.rmsprop_eps);
    cJSON_AddNumberToObject(g, "weight_decay", 0);
    cJSON_AddNumberToObject(g, "momentum", 0);
    cJSON_AddBoolToObject(g, "centered", 0);
    cJSON_AddNumberToObject(g, "initial_lr", o->schedule.base_lr);
    cJSON *params = cJSON_AddArrayToObject(g, "params");
    size_t k = 0;
    for (size_t i = 0; i < o->n; ++i)
        if (o->square_avg[i]) cJSON_AddItemToArray(params, cJSON_CreateNumber((double)k++));
    cJSON_AddItemToArray(groups, g);
    char *text = cJSON_PrintUnformatted(groups);
    cJSON_Delete(groups);
    return text;
}

static graf_status add_meta(graf_safetensors_writer *w, const char *key, char *value, char *err, size_t err_len)
{
    graf_status st = value ? graf_safetensors_writer_metadata(w, key, value) : GRAF_ERROR_OUT_OF_HOST_MEMORY;
    free(value);
    if (st) return train_fail(err, err_len, st, "train: checkpoint metadata '%s'", key);
    return GRAF_SUCCESS;
}

static char *dup_text(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

static graf_status add_optimiser(graf_trainer *t, graf_safetensors_writer *w, const char *prefix,
                                 const train_optimiser *o, int model, char *err, size_t err_len)
{
    size_t k = 0;
    float step = (float)o->steps;
    for (size_t i = 0; i < o->n; ++i) {
        if (!o->square_avg[i]) continue;
        const char *name;
        graf_tensor v, g;
        TRY(model_param(t, model, i, &name, &v, &g));
        size_t n = graf_tensor_numel(&v);
        float *host = malloc(n * sizeof *host);
        if (!host) return train_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: out of memory");
        graf_status st = train_read(t, o->square_avg[i], n, host);
        char key[160];
        snprintf(key, sizeof key, "%s.state.%zu.square_avg", prefix, k);
        if (!st) st = graf_safetensors_writer_add(w, key, GRAF_FILE_F32, v.ndim, v.shape, host);
        free(host);
        snprintf(key, sizeof key, "%s.state.%zu.step", prefix, k);
        if (!st) st = graf_safetensors_writer_add(w, key, GRAF_FILE_F32, 0, NULL, &step);
        if (st) return train_fail(err, err_len, st, "train: checkpoint: %s", key);
        ++k;
    }
    char key[96];
    snprintf(key, sizeof key, "%s.param_groups", prefix);
    return add_meta(w, key, param_groups_json(t, o), err, err_len);
}

graf_status graf_trainer_add_state(graf_trainer *t, graf_safetensors_writer *w, char *err, size_t err_len)
{
    if (!t || !w) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_add_state: NULL argument");
    graf_status st = graf_generator_save(t->g, w, "generator");
    if (!st) st = graf_generator_save(t->g_ema, w, "generator_test");
    if (!st) st = graf_discriminator_save(t->d, w, "discriminator");
    if (st) return train_fail(err, err_len, st, "train: checkpoint: %s", graf_context_last_error(t->ctx));
    TRY(add_optimiser(t, w, "g_optimizer", &t->opt_g, 0, err, err_len));
    TRY(add_optimiser(t, w, "d_optimizer", &t->opt_d, 2, err, err_len));

    char buf[64];
    TRY(add_meta(w, "format", dup_text(CHECKPOINT_FORMAT), err, err_len));
    snprintf(buf, sizeof buf, "%lld", (long long)t->iteration);
    TRY(add_meta(w, "iteration", dup_text(buf), err, err_len));
    /* GRAF's `it`: the index of the last completed iteration. */
    snprintf(buf, sizeof buf, "%lld", (long long)t->iteration - 1);
    TRY(add_meta(w, "it", dup_text(buf), err, err_len));
    snprintf(buf, sizeof buf, "%llu", (unsigned long long)t->seed);
    TRY(add_meta(w, "seed", dup_text(buf), err, err_len));
    TRY(add_meta(w, "config", graf_train_config_to_json(&t->cfg), err, err_len));
    TRY(add_meta(w, "schedule.g", schedule_json(&t->opt_g.schedule), err, err_len));
    TRY(add_meta(w, "schedule.d", schedule_json(&t->opt_d.schedule), err, err_len));
    cJSON *files = cJSON_CreateArray();
    for (size_t i = 0; files && i < graf_image_folder_count(t->data); ++i)
        cJSON_AddItemToArray(files, cJSON_CreateString(graf_image_folder_file(t->data, i)));
    char *text = files ? cJSON_PrintUnformatted(files) : NULL;
    cJSON_Delete(files);
    return add_meta(w, "dataset.files", text, err, err_len);
}

graf_status graf_trainer_save(graf_trainer *t, const char *path, char *err, size_t err_len)
{
    if (!t || !path) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_save: NULL argument");
    graf_safetensors_writer *w;
    graf_status st = graf_safetensors_writer_new(&w);
    if (st) return train_fail(err, err_len, st, "train: out of memory");
    st = graf_trainer_add_state(t, w, err, err_len);
    if (!st) st = graf_safetensors_writer_save(w, path, err, err_len);
    graf_safetensors_writer_free(w);
    return st;
}

/* ------------------------------------------------------------- resume */

static int parse_i64(const char *s, long long *out)
{
    if (!s || !*s) return 0;
    char *end;
    long long v = strtoll(s, &end, 10);
    if (*end) return 0;
    *out = v;
    return 1;
}

/* The checkpoint's schedule state when it is the config's schedule (base
 * lr, gamma, milestones): then the resume is bit-identical. When the config
 * changed them (--set training.lr_g=… on resume), the config's schedule is
 * replayed to the iteration instead, and the log says so. */
static graf_status load_schedule(graf_trainer *t, const graf_safetensors *st, const char *key,
                                 graf_multistep_lr *s, char *err, size_t err_len)
{
    const char *text = graf_safetensors_metadata(st, key);
    cJSON *o = text ? cJSON_Parse(text) : NULL;
    if (text && !o) return train_fail(err, err_len, GRAF_ERROR_PARSE, "train: checkpoint metadata '%s' is not JSON", key);
    cJSON *lr = cJSON_GetObjectItem(o, "lr"), *le = cJSON_GetObjectItem(o, "last_epoch");
    cJSON *base = cJSON_GetObjectItem(o, "base_lr"), *gamma = cJSON_GetObjectItem(o, "gamma");
    cJSON *ms = cJSON_GetObjectItem(o, "milestones");
    graf_status rc = GRAF_SUCCESS;
    if (o && (!cJSON_IsString(lr) || !cJSON_IsNumber(le) || !cJSON_IsString(base) || !cJSON_IsString(gamma) ||
              !cJSON_IsArray(ms))) {
        cJSON_Delete(o);
        return train_fail(err, err_len, GRAF_ERROR_PARSE, "train: checkpoint metadata '%s' is malformed", key);
    }
    int same = o && strtod(base->valuestring, NULL) == s->base_lr && strtod(gamma->valuestring, NULL) == s->gamma &&
               (uint32_t)cJSON_GetArraySize(ms) == s->n_milestones;
    for (uint32_t i = 0; same && i < s->n_milestones; ++i)
        same = (int64_t)cJSON_GetArrayItem(ms, (int)i)->valuedouble == s->milestones[i];
    if (same) {
        s->lr = strtod(lr->valuestring, NULL);
        s->last_epoch = (int64_t)le->valuedouble;
        if (graf_multistep_lr_validate(t->ctx, s))
            rc = train_fail(err, err_len, GRAF_ERROR_PARSE, "train: checkpoint metadata '%s': %s", key,
                            graf_context_last_error(t->ctx));
    } else {
        if (o) graf_log(1, "train: the config's %s schedule differs from the checkpoint's: using the config's", key);
        for (int64_t i = 0; i < t->iteration && !rc; ++i) rc = graf_multistep_lr_step(t->ctx, s);
    }
    cJSON_Delete(o);
    return rc;
}

static graf_status load_optimiser(graf_trainer *t, const graf_safetensors *st, const char *prefix, train_optimiser *o,
                                  int model, char *err, size_t err_len)
{
    size_t k = 0;
    o->steps = t->iteration;
    for (size_t i = 0; i < o->n; ++i) {
        if (!o->square_avg[i]) continue;
        const char *name;
        graf_tensor v, g;
        TRY(model_param(t, model, i, &name, &v, &g));
        size_t n = graf_tensor_numel(&v);
        char key[160];
        snprintf(key, sizeof key, "%s.state.%zu.square_avg", prefix, k);
        const graf_file_tensor *ft = graf_safetensors_find(st, key);
        if (!ft) {
            TRY(zero_buffer(t, o->square_avg[i], n)); /* GRAF model.pt without optimiser state */
        } else {
            float *host = malloc(n * sizeof *host);
            if (!host) return train_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: out of memory");
            graf_status rc = graf_file_tensor_to_f32(ft, host, n, err, err_len);
            for (size_t j = 0; !rc && j < n; ++j)
                if (!isfinite(host[j]) || host[j] < 0)
                    rc = train_fail(err, err_len, GRAF_ERROR_PARSE, "train: checkpoint tensor '%s' holds %g at %zu "
                                    "(square averages are finite and >= 0)", key, host[j], j);
            if (!rc) rc = train_write(t, o->square_avg[i], n, host);
            free(host);
            if (rc) return rc;
        }
        snprintf(key, sizeof key, "%s.state.%zu.step", prefix, k);
        const graf_file_tensor *fs = graf_safetensors_find(st, key);
        float step;
        if (fs && !graf_file_tensor_to_f32(fs, &step, 1, NULL, 0)) o->steps = (int64_t)step;
        ++k;
    }
    return GRAF_SUCCESS;
}

graf_status graf_trainer_load(graf_trainer *t, const graf_safetensors *st, char *err, size_t err_len)
{
    if (!t || !st) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_load: NULL argument");
    long long it = -1;
    if (parse_i64(graf_safetensors_metadata(st, "iteration"), &it)) {
        if (it < 0) return train_fail(err, err_len, GRAF_ERROR_PARSE, "train: checkpoint iteration %lld < 0", it);
    } else if (parse_i64(graf_safetensors_metadata(st, "it"), &it)) {
        it += 1; /* GRAF's `it` is the last completed iteration's index */
        if (it < 0) it = 0;
    } else {
        it = 0;
    }
    long long seed;
    if (parse_i64(graf_safetensors_metadata(st, "seed"), &seed) && (uint64_t)seed != t->seed) {
        graf_log(1, "train: resuming with the checkpoint's seed %llu (the config says %llu)", (unsigned long long)seed,
                 (unsigned long long)t->seed);
        t->seed = (uint64_t)seed;
    }
    TRY(graf_generator_load(t->g, st, "generator", err, err_len));
    TRY(graf_generator_sync(t->g));
    if (graf_safetensors_find(st, "generator_test.pts_linears.0.weight")) {
        TRY(graf_generator_load(t->g_ema, st, "generator_test", err, err_len));
        TRY(graf_generator_sync(t->g_ema));
    } else {
        TRY(ema_copy(t));
    }
    TRY(graf_discriminator_load(t->d, st, "discriminator", err, err_len));
    t->iteration = it;
    t->perm_epoch = -1;
    TRY(train_schedules_init(t, err, err_len));
    TRY(load_schedule(t, st, "schedule.g", &t->opt_g.schedule, err, err_len));
    TRY(load_schedule(t, st, "schedule.d", &t->opt_d.schedule, err, err_len));
    TRY(load_optimiser(t, st, "g_optimizer", &t->opt_g, 0, err, err_len));
    TRY(load_optimiser(t, st, "d_optimizer", &t->opt_d, 2, err, err_len));
    return graf_context_finish(t->ctx);
}
