/* trainer_internal.h — the trainer's state, shared by trainer.c (the
 * iteration, the draws) and trainer_state.c (checkpoints, resume). */
#ifndef GRAF_TRAINER_INTERNAL_H
#define GRAF_TRAINER_INTERNAL_H

#include "../internal.h"

/* RNG streams of the trainer's draws (docs/trace.md). The generator's own
 * jitter and noise streams are 1 and 2 (generator_internal.h). */
enum {
    TRAIN_STREAM_PERMUTATION = 16,
    TRAIN_STREAM_REAL_FLIP = 17,
    TRAIN_STREAM_REAL_PATCH = 18,
    TRAIN_STREAM_REAL_D_FLIP = 19,
    TRAIN_STREAM_D_BASE = 20, /* + 0 z, 1 poses, 2 patch, 3 flip */
    TRAIN_STREAM_G_BASE = 30,
    TRAIN_STREAM_G_INIT = 100,
    TRAIN_STREAM_D_INIT = 101
};
enum { TRAIN_DRAW_Z = 0, TRAIN_DRAW_POSES = 1, TRAIN_DRAW_PATCH = 2, TRAIN_DRAW_FLIP = 3 };

/* One network's RMSprop state: square_avg per parameter that has a gradient. */
typedef struct train_optimiser {
    size_t n;              /* parameters of the model (D: weight_orig, u, v …) */
    cl_mem *square_avg;    /* [n]; NULL where the parameter has no gradient */
    int64_t steps;         /* optimiser steps taken (torch's state 'step') */
    graf_multistep_lr schedule;
} train_optimiser;

/* The fake-image phase of an iteration: the D step's fakes or the G step's. */
typedef struct train_phase_buffers {
    cl_mem z, pose_u, c2w, patch_u, patch, flip_u;
} train_phase_buffers;

struct graf_trainer {
    graf_context *ctx;
    graf_train_config cfg;
    graf_image_folder *data;
    graf_generator *g, *g_ema;
    graf_discriminator *d;
    train_optimiser opt_g, opt_d;
    int64_t iteration;     /* completed iterations */
    uint64_t seed;

    size_t B, P, PP;       /* batch (this process's share), patch side, rays per patch */
    /* Data parallelism (trainer_parallel.c, docs/mpi.md): this process
     * trains global images b0 … b0 + B − 1 of the batch of B_global
     * (= training.batch_size); allreduce sums across the processes. */
    size_t b0, B_global;
    graf_trainer_allreduce_fn allreduce;
    void *allreduce_user;
    float *pack;           /* host buffer of the fused gradient, pack_elems floats */
    size_t pack_elems;
    double focal;          /* pixels at data.imsize */

    /* host epoch permutation (recomputed when the epoch changes) */
    uint32_t *perm;
    int64_t perm_epoch;

    /* device scratch */
    cl_mem real_u, real_patch_u, real_patch, real_extract_patch, real_raw, real_x, real_d_flip_u;
    train_phase_buffers phase[2];
    cl_mem rgb, x_fake, logits, d_logits, d_x, d_rgb, reduce_scratch, reduce_out;
    size_t reduce_scratch_elems;
    int profiling;
};

/* Returns the status of a call that failed (its message is already in err). */
#define TRY(call)                                      \
    do {                                               \
        graf_status try_st_ = (call);                  \
        if (try_st_ != GRAF_SUCCESS) return try_st_;   \
    } while (0)

/* err helper: formats into err (may be NULL) and returns status. */
graf_status train_fail(char *err, size_t err_len, graf_status status, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* Reads a dense float32 device buffer into host memory (blocking). */
graf_status train_read(graf_trainer *t, cl_mem buf, size_t count, float *host);
/* Writes host floats into a device buffer (blocking). */
graf_status train_write(graf_trainer *t, cl_mem buf, size_t count, const float *host);

/* The RMSprop state tensors (trainer_state.c). */
graf_status train_optimisers_create(graf_trainer *t, char *err, size_t err_len);
void train_optimisers_release(graf_trainer *t);
graf_status train_schedules_init(graf_trainer *t, char *err, size_t err_len);

/* Data parallelism (trainer_parallel.c). Without an all-reduce hook both
 * return at once, so a single process computes exactly what it did before. */
/* Sums the network's gradients over the processes (one fused buffer),
 * scaled so they are the global batch's mean gradient; generator 0: D, 1: G.
 * *seconds += the time it took (the queue drained first). */
graf_status train_allreduce_gradients(graf_trainer *t, int generator, double *seconds, char *err, size_t err_len);
/* The step's four losses as global-batch means. */
graf_status train_allreduce_losses(graf_trainer *t, graf_train_stats *s, char *err, size_t err_len);

#endif
