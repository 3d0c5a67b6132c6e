/* graf_cl/discriminator.h — GRAF's patch discriminator with R1. Include <graf_cl.h>.
 *
 *     graf_discriminator_config cfg = graf_discriminator_config_default();  // imsize 32, ndf 64
 *     graf_discriminator_config_from_checkpoint(st, "discriminator", &cfg, err, n); // or init below
 *     graf_discriminator *d;
 *     graf_discriminator_create(ctx, &cfg, &d);
 *     graf_discriminator_load(d, st, "discriminator", err, n);     // or graf_discriminator_init(d, seed, 0)
 *
 *     // GRAF's D step (graf.md §5): real loss, its backward, R1, then fake.
 *     graf_discriminator_zero_grad(d);
 *     graf_discriminator_forward(d, &x_real, &flip_u, 0.5, 1, &logits);
 *     graf_gan_loss(ctx, &logits, 1.0, &loss_real, &d_logits);
 *     graf_discriminator_backward(d, &d_logits, NULL);
 *     graf_discriminator_r1(d, 10.0, GRAF_R1_PER_PIXEL, GRAF_R1_EXACT, 0.0, &r1);
 *     graf_discriminator_forward(d, &x_fake, &flip_u2, 0.5, 1, &logits);
 *     graf_gan_loss(ctx, &logits, 0.0, &loss_fake, &d_logits);
 *     graf_discriminator_backward(d, &d_logits, NULL);
 *     // ... an optimiser step over graf_discriminator_param(d, i, ...)
 *
 * The network (graf.md §4) is GRAF's DCDiscriminator `main` Sequential:
 * spectral_norm(Conv2d(4×4, bias=False)) layers, stride 2, padding 1, each
 * followed by InstanceNorm2d (affine off, eps in_eps) and LeakyReLU(slope),
 * and a last 4×4 conv (stride 1, no padding) to one logit per patch:
 *   imsize  16: nc → 4ndf (IN) → 8ndf (IN) → 1                    convs main.0, 3, 6
 *               (not GRAF's: its 32 variant without the first stage, for
 *               CPU-sized training patches)
 *   imsize  32: nc → 2ndf (IN) → 4ndf (IN) → 8ndf (IN) → 1        convs main.0, 3, 6, 9
 *   imsize  64: nc → ndf → 2ndf (IN) → 4ndf (IN) → 8ndf (IN) → 1   main.0, 2, 5, 8, 11
 *   imsize 128: nc → ndf/2 → ndf (IN) → … → 8ndf (IN) → 1          main.0, 2, 5, 8, 11, 14
 * (the first conv of the 64 and 128 variants has no instance norm).
 * Parameters keep GRAF's state-dict names and torch's layouts:
 *   main.<i>.weight_orig [Cout][Cin][4][4], main.<i>.weight_u [Cout],
 *   main.<i>.weight_v [Cin·16]; a checkpoint prefixes them ("discriminator.").
 *
 * Element type: cfg.dtype. Every tensor passed in (x, flip_u, logits,
 * d_logits, d_x) is dense and of that dtype. Inputs are [B][nc][K][K] with
 * K = imsize (NCHW, channels in [-1, 1] as GRAF feeds them); B may change
 * from call to call (buffers grow with the largest B seen).
 *
 * State rule. forward keeps the batch's activations (and W/σ); backward
 * reads them (any number of times, e.g. the D loss and then the G loss's
 * d_x); r1 reads them and then marks them consumed, so the next backward or
 * r1 needs a new forward. GRAF's order is therefore: forward(real),
 * backward(real loss), r1, forward(fake), backward(fake loss).
 *
 * Gradients ACCUMULATE (backward and r1 add into them) until zero_grad.
 * Ops enqueue on the context's queue; the functions that return a host
 * value (r1, graf_gan_loss, init, load, save) block until it is ready.
 */
#ifndef GRAF_CL_DISCRIMINATOR_H
#define GRAF_CL_DISCRIMINATOR_H

#include "core.h"
#include "io.h"

#ifdef __cplusplus
extern "C" {
#endif

/* R1 = γ·Σ g²/N with g = ∂(Σ_b D(x_b))/∂x on the real batch (GAN_stability's
 * compute_grad2, no ½ factor: pass γ/2 for the paper's (γ/2)·‖g‖²). */
typedef enum graf_r1_normalisation {
    GRAF_R1_PER_PIXEL = 0, /* GRAF: N = B·K·K (channels summed, mean over pixels) */
    GRAF_R1_PER_IMAGE = 1  /* N = B (mean over images of ‖g_b‖²) */
} graf_r1_normalisation;

typedef enum graf_r1_method {
    /* torch's autograd.grad(create_graph=True) then backward, computed as a
     * tangent forward along g followed by one reverse pass (forward over
     * reverse); LeakyReLU'' = 0 and W/σ does not depend on x. */
    GRAF_R1_EXACT = 0,
    /* dR/dθ ≈ (c/ε)[∇θS(x+εg) − ∇θS(x−εg)], c = γ/N, with the LeakyReLU
     * masks of the pass at x (so the function along the segment is smooth):
     * O(ε²) truncation + rounding u/ε. Two extra forward/backward passes. */
    GRAF_R1_FINITE_DIFFERENCE = 1
} graf_r1_method;

typedef struct graf_discriminator_config {
    unsigned imsize;   /* patch side K: 32 (GRAF), 64, 128, or 16 (CPU configs) */
    unsigned ndf;      /* base width (64); even for imsize 128 */
    unsigned nc;       /* input channels (3) */
    graf_dtype dtype;  /* the model's element type (float32) */
    double sn_eps;     /* spectral norm's normalize eps (torch 1e-12) */
    double in_eps;     /* instance norm eps (torch 1e-5) */
    double slope;      /* LeakyReLU negative slope (0.2), in [0, 1] */
} graf_discriminator_config;

GRAF_API graf_discriminator_config graf_discriminator_config_default(void);

/* Reads imsize (from the number of prefix.main.<i>.weight_orig tensors:
 * 4, 5 or 6 convs), ndf and nc (from the first conv's shape) and checks
 * every conv's shape against that architecture; dtype and the eps/slope
 * values stay as cfg says. An error names the tensor. */
GRAF_API graf_status graf_discriminator_config_from_checkpoint(const graf_safetensors *st,
                                                               const char *prefix,
                                                               graf_discriminator_config *cfg,
                                                               char *err, size_t err_len);
/* Checks ranges: imsize ∈ {16, 32, 64, 128}, 1 ≤ ndf ≤ 4096 (even for 128),
 * 1 ≤ nc ≤ 64, eps > 0 and finite, 0 ≤ slope ≤ 1, dtype known. */
GRAF_API graf_status graf_discriminator_config_validate(const graf_discriminator_config *cfg,
                                                        char *err, size_t err_len);

typedef struct graf_discriminator graf_discriminator;

/* Allocates parameters (weights zero, u and v zero: init or load them). */
GRAF_API graf_status graf_discriminator_create(graf_context *ctx,
                                               const graf_discriminator_config *cfg,
                                               graf_discriminator **out);
GRAF_API void graf_discriminator_release(graf_discriminator *d);
GRAF_API const graf_discriminator_config *graf_discriminator_get_config(const graf_discriminator *d);

/* torch's initialisation from the counter RNG (seed, stream): weight_orig
 * U(−1/√fan_in, 1/√fan_in), fan_in = Cin·16 (Conv2d's kaiming_uniform,
 * a = √5), and u, v drawn N(0, 1) then normalised (spectral_norm's start).
 * Draws are consecutive in counter space from 0. Blocks. */
GRAF_API graf_status graf_discriminator_init(graf_discriminator *d, uint64_t seed, uint32_t stream);
/* Loads every prefix.main.<i>.weight_orig/_u/_v (F32 or F64; any shape with
 * the right element count for u and v, torch's exact shape for weights). A
 * missing, misshapen or non-finite tensor is an error naming it. Blocks. */
GRAF_API graf_status graf_discriminator_load(graf_discriminator *d, const graf_safetensors *st,
                                             const char *prefix, char *err, size_t err_len);
/* Adds the prefix.* tensors in torch's shapes and the model's dtype (F32 or
 * F64) to a checkpoint writer. Blocks. */
GRAF_API graf_status graf_discriminator_save(graf_discriminator *d, graf_safetensors_writer *w,
                                             const char *prefix);

/* logits [B] = D(x) for x [B][nc][K][K].
 * flip_u: NULL (no flip) or B values; image b is mirrored along its width
 *   when flip_u[b] < flip_p (graf_image_hflip: uniforms and p = 0.5 are
 *   GRAF's random flip). The values are copied: flip_u may change after.
 * train 1: one power iteration per conv, u and v UPDATED in place (torch's
 *   training mode); 0: u and v only read (evaluation mode).
 * Keeps the activations, W/σ and the flip for backward and r1. */
GRAF_API graf_status graf_discriminator_forward(graf_discriminator *d, const graf_tensor *x,
                                                const graf_tensor *flip_u, double flip_p,
                                                int train, const graf_tensor *logits);
/* For d_logits [B] = ∂L/∂logits of the last forward: ADDS ∂L/∂weight_orig
 * (through W/σ with u, v, σ constant, as autograd) to the gradients, and
 * writes d_x [B][nc][K][K] = ∂L/∂x (through the flip) unless d_x is NULL. */
GRAF_API graf_status graf_discriminator_backward(graf_discriminator *d, const graf_tensor *d_logits,
                                                 const graf_tensor *d_x);
/* R1 on the last forward's input (the real batch), with that forward's W/σ
 * (the graph torch differentiates): *value (host) = R, and ∂R/∂weight_orig
 * ADDED to the gradients. gamma ≥ 0 and finite. fd_step (finite
 * difference only): the largest pixel of x moves by ±fd_step along g; 0
 * takes the default, 5e-3 for float32 and 1e-4 for float64 (measured error
 * 2e-4..2e-3 and ~1e-7 of the gradient's scale against the exact method).
 * Consumes the saved state (see above); blocks. */
GRAF_API graf_status graf_discriminator_r1(graf_discriminator *d, double gamma,
                                           graf_r1_normalisation normalisation,
                                           graf_r1_method method, double fd_step, double *value);
/* The input of the n-th LeakyReLU (n = 0, 1, …, in network order) as the
 * last forward saved it, [B][C][H][W]: its sign decides the slope. For tests
 * and diagnostics; valid until the next forward. *seq_index (may be NULL)
 * receives the LeakyReLU's index in GRAF's Sequential. */
GRAF_API graf_status graf_discriminator_leaky_relu_input(graf_discriminator *d, size_t n,
                                                         graf_tensor *out, unsigned *seq_index);
GRAF_API size_t graf_discriminator_leaky_relu_count(const graf_discriminator *d);

GRAF_API graf_status graf_discriminator_zero_grad(graf_discriminator *d);
/* The state in torch's state-dict order (main.<i>.weight_orig, _u, _v per
 * conv): name, value and gradient as dense tensors of the model's dtype.
 * u and v have no gradient: *grad is a zero-size tensor (ndim 1, shape 0,
 * buffer NULL). The tensors stay owned by d. */
GRAF_API size_t graf_discriminator_param_count(const graf_discriminator *d);
GRAF_API graf_status graf_discriminator_param(graf_discriminator *d, size_t index, const char **name,
                                              graf_tensor *value, graf_tensor *grad);

/* GRAF's objective (gan_type standard): *loss (host) = mean over the B
 * logits of BCE-with-logits against target_value (1: real, or the
 * non-saturating G loss; 0: fake), and d_logits [B] = ∂loss/∂logits on the
 * device (logits and d_logits dense, one dtype, B elements, not aliased).
 * Blocks for the loss. */
GRAF_API graf_status graf_gan_loss(graf_context *ctx, const graf_tensor *logits, double target_value,
                                   double *loss, const graf_tensor *d_logits);

#ifdef __cplusplus
}
#endif
#endif
