/* graf_cl/rng.h — counter-based random numbers (Philox4x32-10). Include <graf_cl.h>. */
#ifndef GRAF_CL_RNG_H
#define GRAF_CL_RNG_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* --------------------------------------------------------------- ops: rng */
/* kernels/rng.cl · pygraf_cl/rng.py · tests/test_rng.py
 *
 * A draw is keyed by seed (64 bits → the Philox key), stream (32 bits) and
 * counter (64 bits, counted in *elements* of the output). Output element i
 * is a function of (seed, stream, counter + i mod 2^64) only — never of the
 * work-group size or of how a draw is split — so drawing n values and then
 * continuing at counter + n never repeats one. Philox block k of a draw is
 * philox4x32_10(ctr = {k_lo, k_hi, stream, 0}, key = {seed_lo, seed_hi});
 * kernels/rng.cl lists which of its words feed which element.
 *
 * Uniform and normal draws of one dtype read the same words: use distinct
 * streams (or counters) for draws that must be independent.
 * No gradients: random numbers only ever enter training as inputs.
 *
 * out: a dense tensor of any shape, float32 or float64. */

/* U[0,1): float32 from 24 random bits (k·2^-24, like torch.rand), float64
 * from 53 bits (k·2^-53). */
GRAF_API graf_status graf_rng_uniform(graf_context *ctx, uint64_t seed, uint32_t stream,
                                      uint64_t counter, const graf_tensor *out, cl_event *event);

/* N(0,1) by Box–Muller: elements 2m and 2m+1 are sqrt(−2 ln u1)·cos(2π u2)
 * and ·sin(2π u2), u1 ∈ (0,1] (so the log is finite) and u2 ∈ [0,1) from
 * the words of pair m. Magnitudes are bounded by sqrt(2·24·ln 2) ≈ 5.77
 * (float32) and ≈ 8.57 (float64). */
GRAF_API graf_status graf_rng_normal(graf_context *ctx, uint64_t seed, uint32_t stream,
                                     uint64_t counter, const graf_tensor *out, cl_event *event);

/* The raw 32-bit words: element i is word counter + i of the draw (word
 * 4k + j is word j of block k). graf_tensor has no integer dtype, so the
 * output is `count` cl_uint values at byte `offset` of `buffer` (offset a
 * multiple of 4; the range is checked against the buffer's size). */
GRAF_API graf_status graf_rng_philox_raw(graf_context *ctx, uint64_t seed, uint32_t stream,
                                         uint64_t counter, cl_mem buffer, size_t offset,
                                         size_t count, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
