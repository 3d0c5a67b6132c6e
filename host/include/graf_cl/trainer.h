/* graf_cl/trainer.h — GRAF's adversarial training loop. Include <graf_cl.h>.
 *
 *     graf_train_config cfg;
 *     const char *sets[] = {"data.imsize=64"};                      // --set overrides
 *     graf_train_config_load("configs/chairs_small.yaml", sets, 1, &cfg, err, n);
 *     graf_image_folder *data;   graf_image_folder_open(ctx, &dataset_options, &data, err, n);
 *     graf_trainer *t;      graf_trainer_create(ctx, &cfg, data, &t, err, n);
 *     graf_trainer_init(t, err, n);          // or graf_trainer_load(t, checkpoint, err, n)
 *     while (graf_trainer_iteration(t) < 1000) {
 *         graf_train_stats s;
 *         if (graf_trainer_step(t, NULL, &s, err, n)) break;   // NaN/Inf stops here, named
 *         if (time to save) graf_trainer_save(t, "out/model.safetensors", err, n);
 *     }
 *     graf_generator *ema = graf_trainer_generator(t, 1);       // GRAF's generator_test
 *
 * One step is GRAF's iteration `it` (0-based, = graf_trainer_iteration
 * before the call), in GRAF's order (graf.md §5, train.py):
 *   1. real patches: B dataset images (epoch permutations, drop_last), each
 *      optionally flipped (data.random_flip) and cut at its own patch
 *      (scale ∈ [min_scale_t(it), max_scale], offsets), bilinear, in [−1, 1];
 *   2. D step: zero D's gradients; D(real) (training mode: one power
 *      iteration), BCE(·, 1), backward; R1 = reg_param·mean over pixels of
 *      Σ_c (∂ΣD/∂x)² (GRAF's per-pixel normalisation), backward; fakes from
 *      B fresh z and poses rendered with perturb and density noise of std
 *      noise_std(it − 1) (GRAF sets the noise after the D step, so the D step
 *      sees the previous iteration's value; std(−1) = raw_noise_std), no
 *      generator gradients; D(fake), BCE(·, 0), backward; RMSprop on D;
 *   3. G step: noise_std(it) = raw_noise_std·(1 − min(it, 4999)/5000) when
 *      decrease_noise (from the iteration number, so a resumed run gets it
 *      right: GRAF's resume bug, §8.1.2, fixed); B fresh z and poses; rgb·2−1;
 *      D(fake) in training mode (its power iteration updates u, v, as
 *      torch's D.train() does); BCE(·, 1) (non-saturating); backward into G
 *      only; RMSprop on G; EMA generator_test ← β·ema + (1 − β)·G;
 *   4. both MultiStepLR schedules step; it ← it + 1.
 * D's horizontal flip (discriminator.hflip) is drawn per forward.
 *
 * Randomness: every draw is a function of (training.seed, it, purpose,
 * global image index) through the counter-based Philox RNG, never of
 * earlier draws, so a run is deterministic for a seed and device, a resumed
 * run continues bit-identically, and an N-process run can draw exactly the
 * 1-process run's numbers (docs/trace.md lists the purposes).
 *
 * Checkpoints are safetensors with GRAF's names (graf.md §9):
 * generator.*, generator_test.*, discriminator.*, g_optimizer.state.<i>.square_avg,
 * d_optimizer.state.<i>.square_avg (i: the parameter's index in GRAF's
 * named_parameters order, as pygraf_cl.convert_graf writes them), and
 * metadata: iteration, seed, the resolved config (JSON of dotted keys),
 * dataset.files (JSON list), the schedules' state, format "graf_cl.train/1".
 * Writes are atomic (temporary file, fsync, rename, fsync of the folder).
 *
 * Nothing here aborts or exits: every failure returns a status and a
 * one-line message in err.
 */
#ifndef GRAF_CL_TRAINER_H
#define GRAF_CL_TRAINER_H

#include "core.h"
#include "image_folder.h"
#include "discriminator.h"
#include "generator.h"
#include "io.h"
#include "poses.h"
#include "schedule.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------- the config */

#define GRAF_TRAIN_PATH_MAX 1024

/* GRAF's YAML keys (configs/default.yaml of GRAF, merged with the file);
 * the loader fills every field from GRAF's defaults first. */
typedef struct graf_train_config {
    /* data.* */
    char data_type[64];                   /* data.type (informative: carla, celebA, cub, chairs, …) */
    char datadir[GRAF_TRAIN_PATH_MAX];    /* data.datadir: the image folder */
    unsigned imsize;                      /* data.imsize */
    double fov;                           /* data.fov, degrees (full angle) */
    int orthographic;                     /* data.orthographic: must be 0 (not supported; an error says so) */
    graf_pose_ranges poses;               /* data.umin/umax/vmin/vmax, data.radius ("a,b" range) */
    unsigned center_crop;                 /* data.crop (0: none) — celebA's CenterCrop(108) */
    int random_flip;                      /* data.flip: RandomHorizontalFlip of real images */
    /* nerf.*, z_dist.*, data.near/far/white_bkgd → the generator */
    graf_generator_config generator;
    double perturb;                       /* nerf.perturb (1: stratified jitter on in training) */
    double raw_noise_std;                 /* nerf.raw_noise_std */
    int decrease_noise;                   /* nerf.decrease_noise */
    /* ray_sampler.* */
    unsigned patch;                       /* √ray_sampler.N_samples (32) */
    double min_scale, max_scale, scale_anneal;
    /* discriminator.* (imsize = patch; ndf) */
    graf_discriminator_config discriminator;
    int hflip;                            /* discriminator.hflip */
    /* training.* */
    unsigned batch_size;
    double lr_g, lr_d;
    double lr_anneal;                     /* MultiStepLR gamma */
    uint32_t n_milestones;
    int64_t milestones[GRAF_MULTISTEP_MAX_MILESTONES]; /* training.lr_anneal_every "a,b,c" */
    double reg_param;                     /* R1 weight (GRAF: 10) */
    graf_r1_method r1_method;             /* training.r1_method: exact | finite_difference */
    graf_r1_normalisation r1_normalisation; /* training.r1_normalisation: per_pixel (GRAF) | per_image */
    int take_model_average;
    double model_average_beta;
    double rmsprop_alpha, rmsprop_eps;    /* 0.99, 1e-8 (torch's RMSprop defaults, as GRAF) */
    double save_every;                    /* seconds between model.safetensors writes (900) */
    int64_t backup_every;                 /* iterations between model_%08d backups (50000) */
    int64_t sample_every;                 /* iterations between test grids (500) */
    int64_t print_every;                  /* iterations between log lines (10) */
    uint64_t seed;                        /* training.seed (0) */
    char outdir[GRAF_TRAIN_PATH_MAX];     /* training.outdir */
    char expname[256];                    /* expname: GRAF writes to outdir/expname */
    unsigned test_appearance_codes;       /* training.n_test_samples_with_same_shape_code (4): the test
                                             grid's appearance codes per shape (batch_size shapes) */
} graf_train_config;

/* GRAF's default.yaml values (graf.md §2, §5, §6). */
GRAF_API graf_train_config graf_train_config_default(void);

/* Loads a GRAF-style YAML file over the defaults, then applies overrides
 * ("key=value", dotted keys: "data.imsize=128", "nerf.N_samples=32").
 * Unknown key → GRAF_ERROR_CONFIG naming file:line:key and the nearest known
 * key; a wrong type or range names key and value. path may be NULL
 * (defaults + overrides). Keys GRAF has but training here ignores
 * (nworkers, monitoring, fid_every, …) are accepted and listed in docs/training.md. */
GRAF_API graf_status graf_train_config_load(const char *path, const char *const *overrides,
                                            size_t n_overrides, graf_train_config *cfg, char *err,
                                            size_t err_len);
/* Range and consistency checks (imsize ≥ patch, batch ≥ 1, lr ≥ 0, …). */
GRAF_API graf_status graf_train_config_validate(const graf_train_config *cfg, char *err,
                                                size_t err_len);
/* The resolved config as JSON {"data.imsize": "64", …} (every key, GRAF's
 * names; keys without effect here are left out); free() the string. NULL
 * when out of memory. Passing every pair as a "key=value" override to
 * graf_train_config_load(NULL, …) rebuilds the config. */
GRAF_API char *graf_train_config_to_json(const graf_train_config *cfg);
/* focal length in pixels at `size` for cfg->fov (graf.md §2.1). */
GRAF_API double graf_train_config_focal(const graf_train_config *cfg, size_t size);

/* ------------------------------------------------------------ the trainer */

typedef struct graf_trainer graf_trainer;

/* Builds G, its EMA copy, D, the optimiser states and scratch. data stays
 * the caller's and must outlive the trainer. Parameters start at zero:
 * call graf_trainer_init or graf_trainer_load. */
GRAF_API graf_status graf_trainer_create(graf_context *ctx, const graf_train_config *cfg,
                                         graf_image_folder *data, graf_trainer **out, char *err,
                                         size_t err_len);
GRAF_API void graf_trainer_release(graf_trainer *t);

/* Fresh start: torch's default initialisations from (seed, fixed streams),
 * EMA = G, optimiser states zero, iteration 0. */
GRAF_API graf_status graf_trainer_init(graf_trainer *t, char *err, size_t err_len);
/* Resume from a checkpoint written by graf_trainer_save (or converted from
 * GRAF's model.pt: missing optimiser states start at zero, a missing
 * generator_test copies generator). Shapes must match the config. */
GRAF_API graf_status graf_trainer_load(graf_trainer *t, const graf_safetensors *st, char *err,
                                       size_t err_len);
/* The full state into a writer (what a checkpoint holds) … */
GRAF_API graf_status graf_trainer_add_state(graf_trainer *t, graf_safetensors_writer *w, char *err,
                                            size_t err_len);
/* … and written atomically to path. */
GRAF_API graf_status graf_trainer_save(graf_trainer *t, const char *path, char *err, size_t err_len);

/* Completed iterations. */
GRAF_API int64_t graf_trainer_iteration(const graf_trainer *t);

enum {
    GRAF_TRAIN_PHASE_REAL = 0,     /* real patches: gather, cut, flip */
    GRAF_TRAIN_PHASE_D_REAL,       /* D(real), its loss and backward */
    GRAF_TRAIN_PHASE_R1,           /* R1 and its parameter gradient */
    GRAF_TRAIN_PHASE_D_RENDER,     /* the D step's fakes (no gradients) */
    GRAF_TRAIN_PHASE_D_FAKE,       /* D(fake), its loss and backward */
    GRAF_TRAIN_PHASE_D_UPDATE,     /* gradient check and RMSprop on D */
    GRAF_TRAIN_PHASE_G_RENDER,     /* the G step's forward render */
    GRAF_TRAIN_PHASE_G_D,          /* D(G(z)), the G loss, its backward to the rays */
    GRAF_TRAIN_PHASE_G_BACKWARD,   /* the generator's backward (replays the render) */
    GRAF_TRAIN_PHASE_G_UPDATE,     /* gradient check, RMSprop on G, EMA, schedules */
    GRAF_TRAIN_PHASES
};

typedef struct graf_train_stats {
    int64_t iteration;          /* the iteration just done (0-based) */
    double loss_d_real, loss_d_fake, loss_r1, loss_g;
    double lr_g, lr_d;          /* the learning rates this iteration used */
    double min_scale;           /* the patch sampler's lower scale this iteration */
    double noise_std_d, noise_std_g;
    double seconds;             /* wall time of the step */
    /* With graf_trainer_set_profiling on: wall time of each phase (the queue
     * is drained between phases, which costs a little). Zeros otherwise. */
    double phase_seconds[GRAF_TRAIN_PHASES];
    /* With an all-reduce hook (below): wall time of the two gradient
     * exchanges (copy out, the hook, copy back), after the queue drained. */
    double allreduce_seconds;
} graf_train_stats;

/* Phases of a step, for profiles (bench/bench_train.py, docs/performance-train.md). */
GRAF_API const char *graf_train_phase_name(int phase);
/* on = 1: drain the queue after each phase and time it into stats.phase_seconds. */
GRAF_API void graf_trainer_set_profiling(graf_trainer *t, int on);

/* One GRAF iteration (above). draws: NULL, or a writer that receives every
 * random draw and loss of the iteration under docs/trace.md's names.
 * A non-finite loss or gradient returns GRAF_ERROR_NUMERIC naming the
 * iteration and the quantity; the parameters may then be partly updated,
 * so reload the last checkpoint to continue. */
GRAF_API graf_status graf_trainer_step(graf_trainer *t, graf_safetensors_writer *draws,
                                       graf_train_stats *stats, char *err, size_t err_len);

/* ------------------------------------------------- data parallelism */
/* Synchronous data parallelism (docs/mpi.md): P processes each hold the
 * same trainer (same config, same checkpoint) and each trains its share of
 * the global batch of training.batch_size images. The library knows
 * nothing of MPI: the caller gives a sum over the processes.
 *
 *     graf_trainer_set_shard(t, first, local, err, n);   // global images first … first+local−1
 *     graf_trainer_set_allreduce(t, my_allreduce, comm);  // e.g. MPI_Allreduce(MPI_IN_PLACE, …, MPI_SUM)
 *
 * A process draws its images' latents, poses, patches, flips and jitter
 * at their global indices (docs/trace.md), so together the processes draw
 * exactly what one process draws at the same global batch. After each
 * network's backward, every gradient of that network is copied into one
 * host buffer, multiplied by local/global (the losses and R1 are means
 * over the local batch: this makes the sum the global-batch mean; exact
 * when local/global is a power of two), summed by the hook, and copied
 * back before the gradient check and RMSprop; the four losses are summed
 * the same way (float64) so stats hold global means. Spectral norm's u, v
 * need no exchange: the power iteration reads only W (identical on every
 * process after the synchronous update), never the batch. EMA and the
 * schedules follow from identical parameters.
 *
 * The hook sums `count` values in place over every process (dtype float32
 * for gradients, float64 for losses) and must give every process the same
 * bits; it is called the same number of times, in the same order, on every
 * process (2 gradient calls and 1 loss call per step). A non-zero return
 * stops the step with its message. */
typedef graf_status (*graf_trainer_allreduce_fn)(void *user, void *data, size_t count, graf_dtype dtype,
                                                 char *err, size_t err_len);

/* This process trains global images first … first + local − 1 of each
 * batch (0 < local, first + local ≤ training.batch_size). Default: all. */
GRAF_API graf_status graf_trainer_set_shard(graf_trainer *t, size_t first, size_t local, char *err,
                                            size_t err_len);
/* Even split for process `rank` of `size`: the first batch % size ranks
 * get one image more. Error when batch < size (a rank without images). */
GRAF_API graf_status graf_trainer_shard_of(size_t batch, int rank, int size, size_t *first, size_t *local,
                                           char *err, size_t err_len);
/* fn NULL: no exchange (a single process). */
GRAF_API void graf_trainer_set_allreduce(graf_trainer *t, graf_trainer_allreduce_fn fn, void *user);

/* The models (owned by the trainer): ema = 1 → generator_test. */
GRAF_API graf_generator *graf_trainer_generator(graf_trainer *t, int ema);
GRAF_API graf_discriminator *graf_trainer_discriminator(graf_trainer *t);

#ifdef __cplusplus
}
#endif
#endif
