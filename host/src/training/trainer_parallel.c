/* trainer_parallel.c — the data-parallel seam of the trainer (graf_cl/trainer.h,
 * docs/mpi.md): which global images this process trains, and the exchange
 * of each network's gradients and of the losses through the caller's
 * all-reduce. The library never sees MPI: graf-cl's train_mpi.c gives the hook. */
#include "trainer_internal.h"

#include <stdlib.h>
#include <string.h>
#include <time.h>

static double now_seconds(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

graf_status graf_trainer_set_shard(graf_trainer *t, size_t first, size_t local, char *err, size_t err_len)
{
    if (!t) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_set_shard: trainer is NULL");
    if (local < 1 || first >= t->B_global || local > t->B_global - first)
        return train_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                          "train: shard of images %zu .. %zu is not inside the batch of training.batch_size %zu",
                          first, first + local, t->B_global);
    /* The trainer's buffers hold the global batch, so any share fits. */
    t->b0 = first;
    t->B = local;
    return GRAF_SUCCESS;
}

graf_status graf_trainer_shard_of(size_t batch, int rank, int size, size_t *first, size_t *local, char *err,
                                  size_t err_len)
{
    if (!first || !local) return train_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "graf_trainer_shard_of: NULL argument");
    if (size < 1 || rank < 0 || rank >= size)
        return train_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, "train: rank %d of %d processes", rank, size);
    if (batch < (size_t)size)
        return train_fail(err, err_len, GRAF_ERROR_CONFIG,
                          "train: training.batch_size %zu is smaller than the %d processes (each needs an image)",
                          batch, size);
    size_t base = batch / (size_t)size, extra = batch % (size_t)size, r = (size_t)rank;
    *local = base + (r < extra);
    *first = r * base + (r < extra ? r : extra);
    return GRAF_SUCCESS;
}

void graf_trainer_set_allreduce(graf_trainer *t, graf_trainer_allreduce_fn fn, void *user)
{
    if (!t) return;
    t->allreduce = fn;
    t->allreduce_user = user;
}

/* Gradient i of a network (NULL buffer: no gradient, e.g. D's u and v). */
static graf_status network_grad(graf_trainer *t, int generator, size_t i, const char **name, graf_tensor *g)
{
    graf_tensor v;
    return generator ? graf_generator_param(t->g, i, name, &v, g) : graf_discriminator_param(t->d, i, name, &v, g);
}

/* Floats of a network's gradients, in parameter order. */
static graf_status fused_size(graf_trainer *t, int generator, size_t *n, char *err, size_t err_len)
{
    size_t count = generator ? graf_generator_param_count(t->g) : graf_discriminator_param_count(t->d);
    *n = 0;
    for (size_t i = 0; i < count; ++i) {
        const char *name;
        graf_tensor g;
        graf_status st = network_grad(t, generator, i, &name, &g);
        if (st) return train_fail(err, err_len, st, "train: all-reduce: parameter %zu", i);
        if (!g.buffer || !graf_tensor_numel(&g)) continue;
        if (g.dtype != GRAF_DTYPE_FLOAT32)
            return train_fail(err, err_len, GRAF_ERROR_DTYPE_MISMATCH,
                              "train: all-reduce: the gradient of %s is not float32", name);
        *n += graf_tensor_numel(&g);
    }
    return GRAF_SUCCESS;
}

/* Copies every gradient into (to_host 1) or out of (0) t->pack. Reads are
 * waited for; writes stay queued (the in-order queue runs them before
 * RMSprop; t->pack is not touched again before the next drained read). */
static graf_status copy_gradients(graf_trainer *t, int generator, int to_host, char *err, size_t err_len)
{
    cl_command_queue q = graf_context_queue(t->ctx);
    size_t count = generator ? graf_generator_param_count(t->g) : graf_discriminator_param_count(t->d), at = 0;
    for (size_t i = 0; i < count; ++i) {
        const char *name;
        graf_tensor g;
        graf_status st = network_grad(t, generator, i, &name, &g);
        if (st) return st;
        size_t n = graf_tensor_numel(&g);
        if (!g.buffer || !n) continue;
        cl_int e = to_host ? clEnqueueReadBuffer(q, g.buffer, CL_FALSE, g.offset, n * sizeof(float), t->pack + at, 0,
                                                 NULL, NULL)
                           : clEnqueueWriteBuffer(q, g.buffer, CL_FALSE, g.offset, n * sizeof(float), t->pack + at,
                                                  0, NULL, NULL);
        if (e != CL_SUCCESS)
            return train_fail(err, err_len, (graf_status)e, "train: all-reduce: copying the gradient of %s", name);
        at += n;
    }
    if (to_host) {
        cl_int e = clFinish(q);
        if (e != CL_SUCCESS) return train_fail(err, err_len, (graf_status)e, "train: all-reduce: reading gradients");
    }
    return GRAF_SUCCESS;
}

graf_status train_allreduce_gradients(graf_trainer *t, int generator, double *seconds, char *err, size_t err_len)
{
    if (!t->allreduce) return GRAF_SUCCESS;
    const char *net = generator ? "generator" : "discriminator";
    graf_status st = graf_context_finish(t->ctx); /* the backward's time is not the exchange's */
    if (st) return train_fail(err, err_len, st, "train: iteration %lld: %s backward", (long long)t->iteration, net);
    const double t0 = now_seconds();
    size_t n;
    TRY(fused_size(t, generator, &n, err, err_len));
    if (n > t->pack_elems) {
        float *p = realloc(t->pack, n * sizeof *p);
        if (!p) return train_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "train: all-reduce buffer of %zu floats", n);
        t->pack = p;
        t->pack_elems = n;
    }
    TRY(copy_gradients(t, generator, 1, err, err_len));
    /* Each loss is a mean over this process's B images (R1 over its B·K²
     * pixels), so its gradient is (1/B)·Σ over them: weighting by B/B_global
     * turns the sum over processes into the global batch's (1/B_global)·Σ. */
    if (t->B != t->B_global) {
        const float w = (float)((double)t->B / (double)t->B_global);
        for (size_t i = 0; i < n; ++i) t->pack[i] *= w;
    }
    char msg[512] = "";
    st = t->allreduce(t->allreduce_user, t->pack, n, GRAF_DTYPE_FLOAT32, msg, sizeof msg);
    if (st)
        return train_fail(err, err_len, st, "train: iteration %lld: all-reduce of the %s's %zu gradients: %s",
                          (long long)t->iteration, net, n, msg[0] ? msg : "failed");
    TRY(copy_gradients(t, generator, 0, err, err_len));
    *seconds += now_seconds() - t0;
    return GRAF_SUCCESS;
}

graf_status train_allreduce_losses(graf_trainer *t, graf_train_stats *s, char *err, size_t err_len)
{
    if (!t->allreduce) return GRAF_SUCCESS;
    const double w = (double)t->B / (double)t->B_global;
    double losses[4] = {w * s->loss_d_real, w * s->loss_d_fake, w * s->loss_r1, w * s->loss_g};
    char msg[512] = "";
    graf_status st = t->allreduce(t->allreduce_user, losses, 4, GRAF_DTYPE_FLOAT64, msg, sizeof msg);
    if (st)
        return train_fail(err, err_len, st, "train: iteration %lld: all-reduce of the losses: %s",
                          (long long)t->iteration, msg[0] ? msg : "failed");
    s->loss_d_real = losses[0];
    s->loss_d_fake = losses[1];
    s->loss_r1 = losses[2];
    s->loss_g = losses[3];
    return GRAF_SUCCESS;
}
