/* graf_cl/chairs.h — the generator of "Learning to Generate Chairs"
 * (Dosovitskiy, Springenberg, Brox): chair identity, view and transformation
 * in, an RGB image and a mask out. Include <graf_cl.h>.
 *
 *     graf_chairs_config cfg = graf_chairs_config_default();   // 64 px
 *     cfg.classes = 64;                                        // chairs in the data
 *     graf_chairs *net;
 *     graf_chairs_create(ctx, &cfg, &net);
 *     graf_chairs_init(net, seed);                 // or graf_chairs_load(net, st, ...)
 *     graf_chairs_forward(net, &onehot, &view, &theta, &rgb, &mask);
 *     graf_chairs_loss(net, &rgb, &mask, &t_rgb, &t_mask, &loss_cfg, &loss, &d_rgb, &d_mask);
 *     graf_chairs_backward(net, &d_rgb, &d_mask);  // gradients of every parameter
 *     graf_tensor p, g; graf_chairs_params(net, &p, &g);   // one flat buffer each: Adam in one launch
 *
 * The network (the authors' released configs, chairs.md §A.2; ReLU after
 * every layer except the two outputs):
 *   class c [B, classes] (one-hot, or a blend of two for morphs)
 *       → fc1_class 512 → fc2_class 512 ┐
 *   view v [B, 4] = [sin el, cos el, sin az, cos az]  (the authors' order)
 *       → fc1_view 512 → fc2_view 512   ├ concatenated [B, 1536] → fc3 1024 → fc4 1024
 *   θ [B, 8] (graf_cl/augment.h's transformation vector)
 *       → fc1_theta 512 → fc2_theta 512 ┘
 *   RGB stream:  fc5_rgb 16384 = 256×8×8 → upconv1_rgb 256 (16²) → upconv2_rgb 92 (32²)
 *                → upconv3_rgb 3 (64², output) | 128 px: 92 (64²) → upconv4_rgb 3 (128²)
 *   mask stream: fc5_mask 8192 = 128×8×8 → upconv1_mask 92 → upconv2_mask 32
 *                → upconv3_mask 3 (64², output) | 128 px: 32 → upconv4_mask 3 (128²)
 * Every up-conv is the authors' DECONVOLUTION (kernel 5, stride 2, pad 2,
 * output 2H) = torch ConvTranspose2d(k=5, s=2, p=2, output_padding=1); the
 * mask output has 3 channels (the authors' 3-channel mask target) and is the
 * pre-activation: the squared loss compares it with the mask as is, the BCE
 * loss treats it as logits.
 *
 * Parameters are named "chairs.<layer>.weight" / ".bias" with torch's
 * layouts: Linear weight [out, in], ConvTranspose2d weight [in, out, 5, 5];
 * graf_chairs_param lists them in that (state-dict) order, and one flat
 * buffer holds them all (and one their gradients).
 *
 * Element type: cfg.dtype; every tensor passed in is dense and of that
 * dtype. B may change between calls (buffers grow with the largest B).
 * forward copies its inputs and keeps the activations; backward reads them
 * and OVERWRITES the gradients (one batch's ∂L/∂parameter, no accumulation).
 * Ops enqueue on the context's queue; init, load, save and loss block.
 */
#ifndef GRAF_CL_CHAIRS_H
#define GRAF_CL_CHAIRS_H

#include "core.h"
#include "io.h"
#include "augment.h"

#ifdef __cplusplus
extern "C" {
#endif

#define GRAF_CHAIRS_VIEW_DIM 4
#define GRAF_CHAIRS_THETA_DIM 8
#define GRAF_CHAIRS_MASK_CHANNELS 3

typedef struct graf_chairs_config {
    unsigned classes;  /* one-hot size: the number of chairs (the paper: 809) */
    unsigned size;     /* output side: 64 or 128 */
    graf_dtype dtype;  /* float32 (or float64 for tests) */
} graf_chairs_config;

/* classes 809, size 64, float32. */
GRAF_API graf_chairs_config graf_chairs_config_default(void);
/* classes 1 … 1,000,000, size 64 or 128, a known dtype; err names the field. */
GRAF_API graf_status graf_chairs_config_validate(const graf_chairs_config *cfg, char *err,
                                                 size_t err_len);
/* classes from chairs.fc1_class.weight [512, classes], size from the number
 * of chairs.upconv<i>_rgb layers (3: 64, 4: 128); dtype stays as cfg says.
 * Every tensor's shape is then checked by graf_chairs_load. */
GRAF_API graf_status graf_chairs_config_from_checkpoint(const graf_safetensors *st,
                                                        graf_chairs_config *cfg, char *err,
                                                        size_t err_len);

typedef struct graf_chairs graf_chairs;

/* Allocates the parameters (zero: init or load them). */
GRAF_API graf_status graf_chairs_create(graf_context *ctx, const graf_chairs_config *cfg,
                                        graf_chairs **out);
GRAF_API void graf_chairs_release(graf_chairs *net);
GRAF_API const graf_chairs_config *graf_chairs_get_config(const graf_chairs *net);

/* He initialisation as torch's kaiming_normal_(mode='fan_out',
 * nonlinearity='relu'): weight ~ N(0, 2/fan_out) with torch's fan_out
 * (Linear: out; ConvTranspose2d [in, out, 5, 5]: in·25), biases 0 — what
 * the NYU re-implementation and the later (PAMI) version of the paper use
 * with Adam (chairs.md §A.4; the CVPR configs used small Gaussians with SGD).
 * Parameter i's normals come from the counter RNG (seed, stream i). Blocks. */
GRAF_API graf_status graf_chairs_init(graf_chairs *net, uint64_t seed);
/* Every chairs.* parameter (F32 or F64, torch's exact shape); a missing,
 * misshapen or non-finite tensor is an error naming it. Blocks. */
GRAF_API graf_status graf_chairs_load(graf_chairs *net, const graf_safetensors *st, char *err,
                                      size_t err_len);
/* Adds every chairs.* parameter, in the model's dtype, to a writer. Blocks. */
GRAF_API graf_status graf_chairs_save(graf_chairs *net, graf_safetensors_writer *w);

/* rgb [B, 3, S, S] and mask [B, 3, S, S] (pre-activation) for class [B,
 * classes], view [B, 4], theta [B, 8]. Keeps copies of the inputs and the
 * activations for backward. */
GRAF_API graf_status graf_chairs_forward(graf_chairs *net, const graf_tensor *class_in,
                                         const graf_tensor *view, const graf_tensor *theta,
                                         const graf_tensor *rgb, const graf_tensor *mask);
/* For d_rgb, d_mask = ∂L/∂rgb, ∂L/∂mask of the last forward: writes every
 * parameter's gradient (overwritten). */
GRAF_API graf_status graf_chairs_backward(graf_chairs *net, const graf_tensor *d_rgb,
                                          const graf_tensor *d_mask);

/* The parameters in state-dict order: name ("chairs.fc1_class.weight"),
 * value and gradient as dense views (torch's shapes) into the flat buffers.
 * Writing through a view is allowed (the next forward sees it). */
GRAF_API size_t graf_chairs_param_count(const graf_chairs *net);
GRAF_API graf_status graf_chairs_param(graf_chairs *net, size_t index, const char **name,
                                       graf_tensor *value, graf_tensor *grad);
/* The flat buffers: every parameter back to back in state-dict order, 1-D
 * of graf_chairs_param_elements elements (an optimiser step over these is
 * one launch). Writing through them is allowed. */
GRAF_API size_t graf_chairs_param_elements(const graf_chairs *net);
GRAF_API graf_status graf_chairs_params(graf_chairs *net, graf_tensor *value, graf_tensor *grad);

/* The post-ReLU activations of the last forward, in network order: fc1_class,
 * fc1_view, fc1_theta [B, 512], fc2 (the concatenation) [B, 1536], fc3, fc4
 * [B, 1024], then per stream (rgb, mask) fc5_<s> [B, C·64] and the hidden
 * up-convs upconv<l>_<s> [B, C, H, H]. Their signs are the ReLU masks; for
 * tests and diagnostics (valid until the next forward). */
GRAF_API size_t graf_chairs_activation_count(const graf_chairs *net);
GRAF_API graf_status graf_chairs_activation(graf_chairs *net, size_t index, const char **name,
                                            graf_tensor *out);

/* -------------------------------------------------------------- the loss */

typedef enum graf_chairs_mask_loss {
    GRAF_CHAIRS_MASK_SQUARED = 0, /* Σ (mask − m)²: the authors' Euclidean loss */
    GRAF_CHAIRS_MASK_BCE = 1      /* Σ BCE(sigmoid(mask), m): the mask output as logits */
} graf_chairs_mask_loss;

typedef struct graf_chairs_loss_config {
    graf_chairs_mask_loss mask_loss;
    double lambda; /* weight of the mask term (0.1 with the squared loss, as the authors) */
} graf_chairs_loss_config;

/* squared, λ = 0.1. */
GRAF_API graf_chairs_loss_config graf_chairs_loss_config_default(void);

typedef struct graf_chairs_loss_value {
    double rgb;   /* (1/B) Σ_b Σ_pixels,channels (rgb − t_rgb)²: the per-image SSE, batch mean */
    double mask;  /* (1/B) Σ (mask − t_mask)², or (1/B) Σ BCE */
    double total; /* rgb + λ·mask */
} graf_chairs_loss_value;

/* The training loss of one batch (all [B, 3, S, S]): *value (host) and its
 * gradients d_rgb = 2(rgb − t)/B, d_mask = λ·2(mask − m)/B or λ(σ(mask) − m)/B.
 * The authors' Caffe loss, 10·Σ/(2B) for RGB and 1·Σ/(2B) for the mask, is
 * 5× this one with λ = 0.1 (chairs.md §A.3). Blocks for the value. */
GRAF_API graf_status graf_chairs_loss(graf_chairs *net, const graf_tensor *rgb,
                                      const graf_tensor *mask, const graf_tensor *target_rgb,
                                      const graf_tensor *target_mask,
                                      const graf_chairs_loss_config *cfg,
                                      graf_chairs_loss_value *value, const graf_tensor *d_rgb,
                                      const graf_tensor *d_mask);

/* The view input [sin el, cos el, sin az, cos az] of angles in degrees. */
GRAF_API void graf_chairs_view_vector(double elevation_deg, double azimuth_deg, double out[4]);

/* ---------------------------------------------------- data (Aubry layout) */
/* A folder written by `graf-cl dataset chairs --layout aubry`: every
 * <model>/renders/image_VVV_pEEE_tAAA_rDDD.png with its mask_… file, models
 * in sorted folder order (= class index), views in VVV order. The azimuth of
 * a view is the exact camera angle 360·k/n (k its rank among the model's
 * views at that elevation; the file's tAAA label is floored). Images are
 * packed as uint8 RGBA (mask in alpha, what graf_augment_target_u8 reads)
 * and kept on the device.
 * Held-out views (validation, the paper's unseen views):
 *   DEFAULT: view (elevation rank e, azimuth rank k) when (k + 3e) % 8 == 0
 *            (8 of Aubry's 62 views per chair, spread over both elevations);
 *   INTERPOLATION: every other azimuth (k odd) at every elevation. */
typedef enum graf_chairs_split {
    GRAF_CHAIRS_SPLIT_DEFAULT = 0,
    GRAF_CHAIRS_SPLIT_INTERPOLATION = 1
} graf_chairs_split;

typedef struct graf_chairs_data graf_chairs_data;

typedef struct graf_chairs_view {
    unsigned model;   /* class index */
    double elevation, azimuth; /* degrees */
    int heldout;
} graf_chairs_view;

GRAF_API graf_status graf_chairs_data_open(graf_context *ctx, const char *dir, graf_chairs_split split,
                                           graf_chairs_data **out, char *err, size_t err_len);
GRAF_API void graf_chairs_data_release(graf_chairs_data *data);
GRAF_API size_t graf_chairs_data_classes(const graf_chairs_data *data);
GRAF_API size_t graf_chairs_data_count(const graf_chairs_data *data);
GRAF_API size_t graf_chairs_data_side(const graf_chairs_data *data);
GRAF_API const char *graf_chairs_data_model(const graf_chairs_data *data, size_t model);
GRAF_API graf_status graf_chairs_data_view(const graf_chairs_data *data, size_t index, graf_chairs_view *out);
/* Host copy of view `index`: side·side·4 bytes RGBA. */
GRAF_API const unsigned char *graf_chairs_data_pixels(const graf_chairs_data *data, size_t index);

/* ------------------------------------------------------------ evaluation */
/* The paper's unseen-view comparison on the data's held-out views, at θ = 0:
 * the mean per-pixel squared error (over pixels and channels, images in
 * [0, 1] composited on white with their masks) of the network's rendering,
 * and of the nearest-neighbour baseline — the training view of the same
 * chair whose camera direction is closest in angle. */
typedef struct graf_chairs_eval {
    size_t views;            /* held-out views scored */
    double network_error;    /* per-pixel squared error of the network */
    double neighbour_error;  /* the same for the nearest training view */
    double heldout_loss;     /* the training loss (graf_chairs_loss total) on them, image mean */
} graf_chairs_eval;

/* lcfg: the loss the network was trained with (its mask loss decides how the
 * mask output becomes coverage: as is, or through a sigmoid); background:
 * the target the RGB output was trained against. batch: images per forward. */
GRAF_API graf_status graf_chairs_evaluate(graf_chairs *net, const graf_chairs_data *data,
                                          const graf_chairs_loss_config *lcfg,
                                          graf_augment_background background, size_t batch,
                                          graf_chairs_eval *out);

/* ----------------------------------------------------------- training */
/* One iteration (graf_chairs_trainer_step), all draws keyed by (seed,
 * iteration, image slot) through Philox, never sequential, so a resumed run
 * repeats an uninterrupted one bit for bit:
 *   1. B training views: view index = train[⌊u·n_train⌋], u from Philox
 *      (key seed, counter {b, iteration, iteration >> 32, 1});
 *   2. θ: graf_rng_uniform(seed, stream 2, counter 8·B·iteration) [B, 8],
 *      then graf_augment_theta with the spreads × schedule(iteration);
 *   3. targets: graf_augment_target_u8 (background as configured), one-hot
 *      class and view vectors of the drawn views;
 *   4. forward, graf_chairs_loss, backward, one Adam step (torch's) over the
 *      flat parameters at the plateau schedule's lr.
 * graf_chairs_trainer_end_epoch feeds a held-out metric to
 * ReduceLROnPlateau (torch's semantics; the caller decides when: every
 * eval_every iterations). A checkpoint holds everything: parameters, Adam's
 * exp_avg/exp_avg_sq and step, the schedule, the iteration and the config;
 * graf_chairs_trainer_save writes it atomically. */
typedef struct graf_chairs_train_config {
    unsigned size;            /* 64 or 128 */
    unsigned batch;           /* images per iteration (64) */
    double lr, beta1, beta2, eps; /* Adam: 5e-4, 0.9, 0.999, 1e-6 */
    double plateau_factor;    /* 0.5 */
    int64_t plateau_patience; /* 2 */
    unsigned eval_every;      /* iterations between held-out evaluations (500) */
    graf_chairs_loss_config loss;
    graf_augment_background background; /* the RGB target: black (authors) or white */
    graf_chairs_split split;
    double aug_c0, aug_c1, aug_gamma;   /* augmentation ramp (0, 1, 1e-5) */
    double spread[8];                   /* graf_augment_spreads_default */
    uint64_t seed;
} graf_chairs_train_config;

GRAF_API graf_chairs_train_config graf_chairs_train_config_default(void);
/* Reads a YAML file over *cfg (keys: size, batch, lr, beta1, beta2, eps,
 * plateau.factor, plateau.patience, eval_every, loss.mask (squared|bce),
 * loss.lambda, target (black|white), split (default|interpolation),
 * augment.c0, .c1, .gamma, augment.spread.{dx,dy,angle,zoom,squeeze,
 * saturation,brightness,hue}, seed); an unknown key or bad value is an
 * error naming the file, line and key. */
GRAF_API graf_status graf_chairs_train_config_load(const char *path, graf_chairs_train_config *cfg,
                                                   char *err, size_t err_len);
/* The config a training checkpoint was written with. */
GRAF_API graf_status graf_chairs_train_config_from_checkpoint(const char *path, graf_chairs_train_config *cfg,
                                                              char *err, size_t err_len);
GRAF_API graf_status graf_chairs_train_config_validate(const graf_chairs_train_config *cfg, char *err,
                                                       size_t err_len);

typedef struct graf_chairs_trainer graf_chairs_trainer;

/* A fresh run: the network for data's classes, He-initialised from cfg.seed. */
GRAF_API graf_status graf_chairs_trainer_create(graf_context *ctx, const graf_chairs_train_config *cfg,
                                                const graf_chairs_data *data, graf_chairs_trainer **out,
                                                char *err, size_t err_len);
GRAF_API void graf_chairs_trainer_release(graf_chairs_trainer *t);
GRAF_API graf_status graf_chairs_trainer_step(graf_chairs_trainer *t, graf_chairs_loss_value *loss);
GRAF_API graf_status graf_chairs_trainer_end_epoch(graf_chairs_trainer *t, double heldout_metric,
                                                   int *reduced);
GRAF_API graf_chairs *graf_chairs_trainer_network(graf_chairs_trainer *t);
GRAF_API const graf_chairs_train_config *graf_chairs_trainer_config(const graf_chairs_trainer *t);
GRAF_API uint64_t graf_chairs_trainer_iteration(const graf_chairs_trainer *t);
GRAF_API double graf_chairs_trainer_lr(const graf_chairs_trainer *t);
/* The whole state, atomically (chairs.* plus adam.*, metadata format
 * "graf_cl.chairs/1", iteration, schedule, config). Blocks. */
GRAF_API graf_status graf_chairs_trainer_save(graf_chairs_trainer *t, const char *path, char *err,
                                              size_t err_len);
/* Restores a checkpoint written by _save: the run continues exactly where
 * it stopped (the checkpoint's config replaces t's; its classes must match
 * the data's). Blocks. */
GRAF_API graf_status graf_chairs_trainer_resume(graf_chairs_trainer *t, const char *path, char *err,
                                                size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
