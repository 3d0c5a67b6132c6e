/* rng.cl — counter-based random numbers: Philox4x32-10 (Random123).
 *
 * One draw is keyed by (seed, stream, counter). Philox block k of a draw is
 *     philox4x32_10(ctr = {k_lo, k_hi, stream, 0}, key = {seed_lo, seed_hi})
 * and yields 4 words; the draw's raw word sequence is block 0's 4 words,
 * then block 1's, ... Element e (e = counter + i for output index i, mod
 * 2^64) of each distribution uses these words, in elements of that dtype:
 *
 *   rng_philox_raw          word e
 *   rng_uniform  float32    word e >> 8, times 2^-24            → [0, 1)
 *   rng_uniform  float64    words 2e (lo), 2e+1 (hi): top 53 bits of
 *                           hi:lo, times 2^-53                   → [0, 1)
 *   rng_normal   float32    pair m = e/2: u1 from word 2m as ((w>>8)+1)·2^-24
 *                           ∈ (0,1], u2 from word 2m+1 as (w>>8)·2^-24
 *   rng_normal   float64    pair m = e/2: u1 from words 4m, 4m+1 (53 bits,
 *                           +1, ∈ (0,1]), u2 from words 4m+2, 4m+3 (∈ [0,1))
 *   normal: element 2m = sqrt(−2 ln u1)·cos(2π u2), element 2m+1 = … ·sin(2π u2)
 *
 * So an element depends only on (seed, stream, counter + i): never on the
 * work-group size or on how a draw is split. Uniform and normal draws of one
 * dtype read the same words: give independent draws distinct streams or
 * non-overlapping counters. Word 3 of the counter is 0 (reserved).
 *
 * Each work-item computes one Philox block and writes the (up to 4, or 2)
 * elements of the draw that fall in it. Nothing here needs a gradient.
 */
#include "graf_common.clh"
#include <Random123/philox.h>

/* Elements per Philox block (4 words; float64 values take 2 words each). */
#if GRAF_DTYPE == 1
#define RNG_PER_BLOCK 2
#define RNG_PI_2 M_PI_2
#else
#define RNG_PER_BLOCK 4
#define RNG_PI_2 M_PI_2_F
#endif

inline philox4x32_ctr_t rng_block(const ulong seed, const uint stream, const ulong block)
{
    philox4x32_ctr_t c = {{(uint)block, (uint)(block >> 32), stream, 0u}};
    philox4x32_key_t k = {{(uint)seed, (uint)(seed >> 32)}};
    return philox4x32_R(10, c, k);
}

/* Block index of work-item g and the element range it covers: output
 * indices [first, first + per) ∩ [0, n), where first may be negative. */
#define RNG_SETUP(PER)                                                          \
    const ulong g = get_global_id(0);                                           \
    const ulong phase = counter % (PER);                                        \
    if (g >= (phase + n + (PER) - 1) / (PER)) return;                           \
    /* counter/PER + g, wrapping like counter + i does (PER divides 2^64). */   \
    const ulong block = (counter / (PER) + g) & (~0UL / (PER));                 \
    const philox4x32_ctr_t r = rng_block(seed, stream, block);                  \
    const long first = (long)(g * (PER)) - (long)phase

/* Writes element w (0 ≤ w < PER) of this block if it is part of the draw. */
#define RNG_STORE(PER, w, value)                                                \
    do {                                                                        \
        const long i_ = first + (w);                                            \
        if (i_ >= 0 && (ulong)i_ < n) out[out_off + (ulong)i_] = (value);       \
    } while (0)

/* cos and sin of 2π·t for t = k·2^-b ∈ [0, 1] exactly: reduced to a quarter
 * turn without rounding (4t and 4t − q are exact), so values near the zeros
 * of cos/sin keep their relative accuracy. */
inline void rng_sincos_turn(const real t, real *s, real *c)
{
    const real q4 = REAL_C(4.0) * t;
    const real q = rint(q4);
    const real a = (q4 - q) * RNG_PI_2; /* |a| ≤ π/4 */
    const real s0 = sin(a), c0 = cos(a);
    switch ((int)q & 3) {
    case 0: *s = s0; *c = c0; break;
    case 1: *s = c0; *c = -s0; break;
    case 2: *s = -s0; *c = -c0; break;
    default: *s = -c0; *c = s0; break;
    }
}

#if GRAF_DTYPE == 1
/* Top 53 bits of hi:lo. */
inline ulong rng_bits53(const uint lo, const uint hi)
{
    return ((ulong)hi << 21) | (ulong)(lo >> 11);
}
#endif

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void rng_philox_raw(const ulong n, const ulong seed, const uint stream, const ulong counter,
                    __global uint *out, const ulong out_off)
{
    RNG_SETUP(4);
    for (int w = 0; w < 4; ++w) RNG_STORE(4, w, r.v[w]);
}

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void rng_uniform(const ulong n, const ulong seed, const uint stream, const ulong counter,
                 __global real *out, const ulong out_off)
{
    RNG_SETUP(RNG_PER_BLOCK);
#if GRAF_DTYPE == 1
    const double scale = 0x1.0p-53;
    RNG_STORE(2, 0, (double)rng_bits53(r.v[0], r.v[1]) * scale);
    RNG_STORE(2, 1, (double)rng_bits53(r.v[2], r.v[3]) * scale);
#else
    const float scale = 0x1.0p-24f;
    for (int w = 0; w < 4; ++w) RNG_STORE(4, w, (float)(r.v[w] >> 8) * scale);
#endif
}

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void rng_normal(const ulong n, const ulong seed, const uint stream, const ulong counter,
                __global real *out, const ulong out_off)
{
    RNG_SETUP(RNG_PER_BLOCK);
#if GRAF_DTYPE == 1
    const double scale = 0x1.0p-53;
    const double u1 = (double)(rng_bits53(r.v[0], r.v[1]) + 1) * scale; /* (0, 1] */
    const double u2 = (double)rng_bits53(r.v[2], r.v[3]) * scale;       /* [0, 1) */
    const double rad = sqrt(-2.0 * GRAF_LOG(u1));
    double s, c;
    rng_sincos_turn(u2, &s, &c);
    RNG_STORE(2, 0, rad * c);
    RNG_STORE(2, 1, rad * s);
#else
    const float scale = 0x1.0p-24f;
    for (int p = 0; p < 2; ++p) {
        const float u1 = (float)((r.v[2 * p] >> 8) + 1) * scale; /* (0, 1]: log(u1) finite */
        const float u2 = (float)(r.v[2 * p + 1] >> 8) * scale;   /* [0, 1) */
        const float rad = sqrt(-2.0f * GRAF_LOG(u1));
        float s, c;
        rng_sincos_turn(u2, &s, &c);
        RNG_STORE(4, 2 * p, rad * c);
        RNG_STORE(4, 2 * p + 1, rad * s);
    }
#endif
}
