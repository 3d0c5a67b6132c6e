/* graf_cl/patch.h — bilinear patches of real images (GRAF's ImgToPatch). Include <graf_cl.h>. */
#ifndef GRAF_CL_PATCH_H
#define GRAF_CL_PATCH_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------- ops: patch */
/* kernels/patch.cl · pygraf_cl/patch.py · tests/test_patch.py
 *
 * Patch b samples image indices[b] at the K×K grid x = s·lin_i + dx,
 * y = s·lin_j + dy (lin = linspace(−1, 1, K); params [B, 3] = (s, dx, dy),
 * the same parameters graf_rays_patch takes), exactly as
 * grid_sample(mode='bilinear', align_corners=True, padding_mode='zeros').
 *
 * images: [N, H, W, C] dense (NHWC, the storage order of decoded images),
 *         values in [−1, 1]; or uint8 (graf_patch_extract_u8) converted on
 *         the fly as (u/255)·2 − 1 (ToTensor, then GRAF's x·2 − 1).
 * params: [B, 3], the dtype of out.
 * indices: B cl_uint image indices at byte offset indices_offset of the
 *         buffer (a multiple of 4), or NULL: patch b reads image b (B ≤ N).
 *         An index ≥ N makes that patch NaN; nothing outside images is read.
 * out:    [B, C, K, K] dense (NCHW, what the discriminator's conv takes);
 *         K comes from its shape (dims 2 and 3 must be equal, K ≥ 1).
 * No backward: real patches only need dR1/dpatch, which the discriminator
 * computes; images are never trained. */

GRAF_API graf_status graf_patch_extract(graf_context *ctx, const graf_tensor *images,
                                        const graf_tensor *params, cl_mem indices,
                                        size_t indices_offset, const graf_tensor *out,
                                        cl_event *event);

/* images: dense uint8 [nhwc[0], nhwc[1], nhwc[2], nhwc[3]] at byte offset
 * images_offset of images_buffer (the range is checked against its size). */
GRAF_API graf_status graf_patch_extract_u8(graf_context *ctx, cl_mem images_buffer,
                                           size_t images_offset, const size_t nhwc[4],
                                           const graf_tensor *params, cl_mem indices,
                                           size_t indices_offset, const graf_tensor *out,
                                           cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
