/* graf_cl/augment.h — the chairs generator's target augmentation: the
 * transformation θ that the network receives, drawn on the device and
 * applied to the target image and mask by one kernel. Include <graf_cl.h>.
 *
 * kernels/augment.cl · pygraf_cl/augment.py · tests/test_augment.py
 *
 *     double spread[8]; graf_augment_spreads_default(spread);
 *     double c = graf_augment_schedule(0.0, 1.0, 1e-5, iteration);
 *     graf_rng_uniform(ctx, seed, stream, 8 * first_image, &theta, NULL);   // u [B, 8]
 *     graf_augment_theta(ctx, &theta, spread, c, &theta, NULL);             // in place
 *     graf_augment_target_u8(ctx, images, 0, nhwc, indices, 0, &theta,
 *                            GRAF_AUGMENT_BLACK, &rgb, &mask, NULL);
 *
 * θ [B, 8] per image — the authors' 8 effective parameters (chairs.md §A.1,
 * the non-zero fields of their 28-slot AugmentationCoeff, in field order,
 * the saturation slot once), multiplicative ones as logs so that θ = 0 is
 * the identity bit for bit:
 *   θ0 dx, θ1 dy   translation in output widths / heights (+x right, +y down)
 *   θ2 angle       rotation, radians (+: +x turns towards +y, clockwise on screen)
 *   θ3 log zoom_x, θ4 log zoom_y   (> 0 enlarges; zoom·squeeze, zoom/squeeze)
 *   θ5 log saturation   chroma scale about the grey axis (1,1,1)
 *   θ6 log brightness   R, G, B all scaled (the authors' lmult_mult)
 *   θ7 hue              chroma rotation about the grey axis, radians
 *
 * Spatial: output pixel q (centred, in output pixels) samples the source at
 * r = diag(1/zoom_x, 1/zoom_y)·R(−angle)·(q − (dx, dy)·S), i.e. exactly
 * torch.nn.functional.affine_grid + grid_sample(bilinear,
 * align_corners=False, padding_mode='zeros') with that 2×3 matrix in
 * normalised coordinates. The image is resampled premultiplied by its mask
 * (the chair "on black") together with the mask, so outside the source both
 * are empty background.
 * Colour (image only, after resampling, on the premultiplied colour p):
 *   p' = b·[grey(p) + s·rotate_h(chroma(p))], clamped to [0, m'],
 * with b = e^θ6, s = e^θ5, h = θ7 (the formula is in kernels/augment.cl).
 * The authors rotate and scale in a per-image PCA colour space; this uses
 * the fixed grey axis instead (same three effects, no data-dependent basis).
 */
#ifndef GRAF_CL_AUGMENT_H
#define GRAF_CL_AUGMENT_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ----------------------------------------------------------- ops: augment */

#define GRAF_AUGMENT_PARAMS 8

/* What the target's background becomes. */
typedef enum graf_augment_background {
    GRAF_AUGMENT_BLACK = 0, /* rgb = colour × mask: the authors' target (chairs.md §A.3) */
    GRAF_AUGMENT_WHITE = 1  /* rgb = colour × mask + (1 − mask): composited on white */
} graf_augment_background;

/* The spreads of the authors' 64-px and 128-px configs (chairs.md §A.1), in
 * the order graf_augment_theta draws them: dx 0.1, dy 0.1, angle 0.2,
 * log zoom 0.3, log squeeze 0.1, log saturation 0.7, log brightness 0.7,
 * hue 1.5. */
GRAF_API void graf_augment_spreads_default(double spread[GRAF_AUGMENT_PARAMS]);

/* The authors' ramp of the spreads over training:
 *   coeff = c0 + (c1 − c0)·(2 / (1 + e^(−gamma·iteration)) − 1)
 * (64 px: c0 0, c1 1, gamma 1e-5; 128 px: c0 0.2). Host only. */
GRAF_API double graf_augment_schedule(double c0, double c1, double gamma, uint64_t iteration);

/* theta [B, 8] from uniforms u [B, 8] in [0, 1): x_k = (2u_k − 1)·spread_k·coeff
 * for dx, dy, angle, log zoom, log squeeze, log saturation, log brightness,
 * hue; θ3 = log zoom + log squeeze, θ4 = log zoom − log squeeze, the others
 * x_k. u and theta dense, one dtype; theta may be u itself (in place).
 * spread: 8 finite values ≥ 0; coeff finite ≥ 0. */
GRAF_API graf_status graf_augment_theta(graf_context *ctx, const graf_tensor *u,
                                        const double spread[GRAF_AUGMENT_PARAMS], double coeff,
                                        const graf_tensor *theta, cl_event *event);

/* The augmented targets of a batch.
 * images: [N, H, H, 4] dense NHWC — RGB in [0, 1] and the mask (coverage in
 *   [0, 1]) as channel 3; square (the chair renders are).
 * indices: B cl_uint image indices at byte offset indices_offset of the
 *   buffer (a multiple of 4), or NULL: target b is image b (B ≤ N). An index
 *   ≥ N makes that target NaN; nothing outside images is read.
 * theta: [B, 8], the dtype of the outputs.
 * rgb: [B, 3, S, S] and mask: [B, CM, S, S] dense (NCHW), CM 1 or 3 (the
 *   authors' mask target has 3 channels); S from rgb's shape, any size
 *   (128-px renders into a 64-px target: each output pixel averages 2×2).
 * The outputs must not overlap each other or the inputs. */
GRAF_API graf_status graf_augment_target(graf_context *ctx, const graf_tensor *images,
                                         cl_mem indices, size_t indices_offset,
                                         const graf_tensor *theta,
                                         graf_augment_background background,
                                         const graf_tensor *rgb, const graf_tensor *mask,
                                         cl_event *event);

/* The same for uint8 images (value u/255): dense [nhwc[0], nhwc[1], nhwc[2],
 * nhwc[3] = 4] at byte offset images_offset of images_buffer (the range is
 * checked against the buffer's size). */
GRAF_API graf_status graf_augment_target_u8(graf_context *ctx, cl_mem images_buffer,
                                            size_t images_offset, const size_t nhwc[4],
                                            cl_mem indices, size_t indices_offset,
                                            const graf_tensor *theta,
                                            graf_augment_background background,
                                            const graf_tensor *rgb, const graf_tensor *mask,
                                            cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
