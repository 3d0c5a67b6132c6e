/* planted/conv_skipped_tap/conv.cl — kernels/conv.cl with one planted bug (marked BUG):
 * conv2d_forward skips one product of every output element. tests/test_harness.py
 * checks that tests/test_conv.py's bounds reject it and that this file differs
 * from kernels/conv.cl only there.
 *
 * conv.cl — 2-D convolution (NCHW, weight [Cout][Cin][KH][KW] as PyTorch),
 * forward and both backward passes, as implicit GEMMs with a register tile.
 *
 * Why this shape: on a CPU device the vector unit is filled best when one
 * work-item owns GRAF_TILE_M channels (explicit vectors of CONV_VW lanes)
 * times GRAF_TILE_N pixels, and the innermost loop streams one packed
 * operand as vectors and broadcasts the other as scalars (the lanes are
 * chosen so that they are never mostly empty):
 *
 *   kernel                      lanes          vectors          scalars
 *   conv2d_forward              Cout           weight panel     x (NHWC)
 *   conv2d_backward_input       Cin (>= VW)    weight panel     dy (NHWC)
 *   conv2d_backward_input_rows  row pixels     dy (NCHW)        weight
 *   conv2d_backward_weight      k = (ci,kh,kw) patch matrix     dy (NCHW)
 *
 * The host first packs the activations into zero-padded copies
 * (conv2d_pack_nhwc / _nchw) or the patch matrix (conv2d_pack_cols), so the
 * inner loops read contiguous memory and need no bounds checks, and the
 * weight into panels of GRAF_TILE_M lanes (conv2d_pack_weight_*), zero
 * beyond the last channel.
 * Every output element is one sequential sum inside one work-item:
 * deterministic, no atomics. Pixels (channels) past the end of a tile are
 * clamped onto a valid one (computed, then not stored), so no load ever
 * leaves the packed buffers. VW = CONV_VW: 16 (float32) or 8 (float64).
 */
#include "graf_common.clh"

#if GRAF_DTYPE == 1
#define CONV_VW 8
typedef double16 conv_real16;
typedef double8 realv;
#define CONV_VLOAD vload8
#define CONV_VSTORE vstore8
#else
#define CONV_VW 16
typedef float16 conv_real16;
typedef float16 realv;
#define CONV_VLOAD vload16
#define CONV_VSTORE vstore16
#endif

/* Channels (vector lanes, a multiple of CONV_VW) and pixels per work-item:
 * 2 vectors x 12 pixels = 24 accumulator registers by default. */
#ifndef GRAF_TILE_M
#define GRAF_TILE_M (2 * CONV_VW)
#endif
#ifndef GRAF_TILE_N
#define GRAF_TILE_N 12
#endif
#if GRAF_TILE_M % CONV_VW != 0 || GRAF_TILE_M == 0
#error "GRAF_TILE_M must be a positive multiple of the vector width (16 float, 8 double)"
#endif
#define TMV (GRAF_TILE_M / CONV_VW)
#define TN GRAF_TILE_N

/* ------------------------------------------------ register transpose */

/* Two-vector shuffles that swap one bit of the row and the column index;
 * log2(CONV_VW) stages transpose a square tile. */
#if defined(__clang__) && !defined(GRAF_CONV_PORTABLE_SHUFFLE)
#define CONV_SHUFFLE(x, y, ...) __builtin_shufflevector(x, y, __VA_ARGS__)
#if GRAF_DTYPE == 1
#define CONV_TR_LO1(x, y) CONV_SHUFFLE(x, y, 0, 8, 2, 10, 4, 12, 6, 14)
#define CONV_TR_HI1(x, y) CONV_SHUFFLE(x, y, 1, 9, 3, 11, 5, 13, 7, 15)
#define CONV_TR_LO2(x, y) CONV_SHUFFLE(x, y, 0, 1, 8, 9, 4, 5, 12, 13)
#define CONV_TR_HI2(x, y) CONV_SHUFFLE(x, y, 2, 3, 10, 11, 6, 7, 14, 15)
#define CONV_TR_LO4(x, y) CONV_SHUFFLE(x, y, 0, 1, 2, 3, 8, 9, 10, 11)
#define CONV_TR_HI4(x, y) CONV_SHUFFLE(x, y, 4, 5, 6, 7, 12, 13, 14, 15)
#else
#define CONV_TR_LO1(x, y) CONV_SHUFFLE(x, y, 0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30)
#define CONV_TR_HI1(x, y) CONV_SHUFFLE(x, y, 1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31)
#define CONV_TR_LO2(x, y) CONV_SHUFFLE(x, y, 0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29)
#define CONV_TR_HI2(x, y) CONV_SHUFFLE(x, y, 2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31)
#define CONV_TR_LO4(x, y) CONV_SHUFFLE(x, y, 0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27)
#define CONV_TR_HI4(x, y) CONV_SHUFFLE(x, y, 4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31)
#define CONV_TR_LO8(x, y) CONV_SHUFFLE(x, y, 0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23)
#define CONV_TR_HI8(x, y) CONV_SHUFFLE(x, y, 8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31)
#endif
#else /* OpenCL's shuffle2, for compilers without the clang builtin */
#if GRAF_DTYPE == 1
#define CONV_TR_LO1(x, y) shuffle2(x, y, (ulong8)(0, 8, 2, 10, 4, 12, 6, 14))
#define CONV_TR_HI1(x, y) shuffle2(x, y, (ulong8)(1, 9, 3, 11, 5, 13, 7, 15))
#define CONV_TR_LO2(x, y) shuffle2(x, y, (ulong8)(0, 1, 8, 9, 4, 5, 12, 13))
#define CONV_TR_HI2(x, y) shuffle2(x, y, (ulong8)(2, 3, 10, 11, 6, 7, 14, 15))
#define CONV_TR_LO4(x, y) shuffle2(x, y, (ulong8)(0, 1, 2, 3, 8, 9, 10, 11))
#define CONV_TR_HI4(x, y) shuffle2(x, y, (ulong8)(4, 5, 6, 7, 12, 13, 14, 15))
#else
#define CONV_TR_LO1(x, y) shuffle2(x, y, (uint16)(0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30))
#define CONV_TR_HI1(x, y) shuffle2(x, y, (uint16)(1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31))
#define CONV_TR_LO2(x, y) shuffle2(x, y, (uint16)(0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29))
#define CONV_TR_HI2(x, y) shuffle2(x, y, (uint16)(2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31))
#define CONV_TR_LO4(x, y) shuffle2(x, y, (uint16)(0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27))
#define CONV_TR_HI4(x, y) shuffle2(x, y, (uint16)(4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31))
#define CONV_TR_LO8(x, y) shuffle2(x, y, (uint16)(0, 1, 2, 3, 4, 5, 6, 7, 16, 17, 18, 19, 20, 21, 22, 23))
#define CONV_TR_HI8(x, y) shuffle2(x, y, (uint16)(8, 9, 10, 11, 12, 13, 14, 15, 24, 25, 26, 27, 28, 29, 30, 31))
#endif
#endif

#define CONV_TR_STAGE(r, b)                                                                \
    _Pragma("unroll") for (int i_ = 0; i_ < CONV_VW; ++i_) if (!(i_ & (b))) {             \
        const realv lo_ = CONV_TR_LO##b(r[i_], r[i_ | (b)]);                               \
        const realv hi_ = CONV_TR_HI##b(r[i_], r[i_ | (b)]);                               \
        r[i_] = lo_;                                                                       \
        r[i_ | (b)] = hi_;                                                                 \
    }

/* r[i][j] <-> r[j][i] for a CONV_VW x CONV_VW tile held in CONV_VW vectors. */
inline void conv_transpose(realv *r)
{
    CONV_TR_STAGE(r, 1)
    CONV_TR_STAGE(r, 2)
    CONV_TR_STAGE(r, 4)
#if CONV_VW == 16
    CONV_TR_STAGE(r, 8)
#endif
}

/* ------------------------------------------------------------ packing */

/* dst[n][hp][wp][cp] = src[n][cp][hp-pt][wp-pl] inside, 0 in the borders and
 * for cp >= C. One work-item per dst pixel (n, hp, wp), looping over the
 * channels: two divisions per pixel, not per element. */
__kernel void conv2d_pack_nhwc(const uint pixels, const uint C, const uint H, const uint W,
                               const uint Hp, const uint Wp, const uint Cp, const uint pt,
                               const uint pl,
                               __global const real *src, const ulong src_off,
                               __global real *dst, const ulong dst_off)
{
    const uint i = get_global_id(0);
    if (i >= pixels) return;
    const uint wp = i % Wp, t = i / Wp;
    const uint hp = t % Hp, n = t / Hp;
    const int h = (int)hp - (int)pt, w = (int)wp - (int)pl;
    __global real *out = dst + dst_off + (ulong)i * Cp;
    uint c = 0;
    if (h >= 0 && h < (int)H && w >= 0 && w < (int)W) {
        __global const real *in = src + src_off + ((ulong)n * C * H + (uint)h) * W + (uint)w;
        for (; c < C; ++c) out[c] = in[(ulong)c * H * W];
    }
    for (; c < Cp; ++c) out[c] = REAL_C(0.0);
}

/* The same copy for C >= CONV_VW, in tiles: a work-item reads CONV_VW
 * channel rows of CONV_VW consecutive source pixels (flat index over H*W),
 * transposes them in registers (conv_transpose below) and writes CONV_VW
 * pixels of CONV_VW channels, whole cache lines both ways. It writes only
 * the source pixels' channels [0, C); conv2d_pack_nhwc_fill writes the
 * rest (the zero border and channels [C, Cp)). Partial tiles go element by
 * element. Global: (ceil(C / CONV_VW), ceil(H*W / CONV_VW), N). */
__kernel void conv2d_pack_nhwc_tiles(const uint C, const uint H, const uint W, const uint Hp,
                                     const uint Wp, const uint Cp, const uint pt, const uint pl,
                                     __global const real *src, const ulong src_off,
                                     __global real *dst, const ulong dst_off)
{
    const uint c0 = get_global_id(0) * CONV_VW, f0 = get_global_id(1) * CONV_VW;
    const uint n = get_global_id(2), HW = H * W;
    if (f0 >= HW || c0 >= C) return;
    __global const real *in = src + src_off + ((ulong)n * C + c0) * HW + f0;
    __global real *out = dst + dst_off + (ulong)n * Hp * Wp * Cp + c0;
    if (f0 + CONV_VW <= HW && c0 + CONV_VW <= C) {
        realv r[CONV_VW];
        _Pragma("unroll") for (int l = 0; l < CONV_VW; ++l) r[l] = CONV_VLOAD(0, in + (ulong)l * HW);
        conv_transpose(r);
        _Pragma("unroll") for (int t = 0; t < CONV_VW; ++t) {
            const uint f = f0 + t, h = f / W, w = f % W;
            CONV_VSTORE(r[t], 0, out + ((ulong)(h + pt) * Wp + w + pl) * Cp);
        }
    } else {
        for (uint f = f0; f < min(f0 + CONV_VW, HW); ++f) {
            const uint h = f / W, w = f % W;
            for (uint c = c0; c < min(c0 + CONV_VW, C); ++c)
                out[((ulong)(h + pt) * Wp + w + pl) * Cp + (c - c0)] = in[(ulong)(c - c0) * HW + (f - f0)];
        }
    }
}

/* Completes conv2d_pack_nhwc_tiles: zeros in the border pixels and in the
 * channels [C, Cp) of the others. One work-item per destination pixel. */
__kernel void conv2d_pack_nhwc_fill(const uint pixels, const uint C, const uint H, const uint W,
                                    const uint Hp, const uint Wp, const uint Cp, const uint pt,
                                    const uint pl, __global real *dst, const ulong dst_off)
{
    const uint i = get_global_id(0);
    if (i >= pixels) return;
    const uint wp = i % Wp, t = i / Wp, hp = t % Hp;
    const int h = (int)hp - (int)pt, w = (int)wp - (int)pl;
    const uint first = h >= 0 && h < (int)H && w >= 0 && w < (int)W ? C : 0;
    __global real *out = dst + dst_off + (ulong)i * Cp;
    for (uint c = first; c < Cp; ++c) out[c] = REAL_C(0.0);
}

/* Weight panels. Both are transposes of w with the lanes (TILE_M channels)
 * innermost. A work-item moves CONV_VW lanes x all taps of one other
 * channel: it reads CONV_VW runs of KH*KW contiguous elements of w and
 * writes KH*KW runs of CONV_VW contiguous elements, so both sides move whole
 * cache lines. Full blocks of CONV_VW taps go through conv_transpose; a
 * partial block (KH*KW not a multiple of CONV_VW) is copied element by
 * element. conv_pack_taps: lane l's taps start at in + l*lane_stride
 * (nlanes valid lanes, zeros beyond); tap t's CONV_VW lanes go to
 * out + t*tap_stride. */
inline void conv_pack_taps(__global const real *in, const ulong lane_stride, const uint nlanes,
                           const uint taps, __global real *out, const ulong tap_stride)
{
    uint t0 = 0;
    for (; t0 + CONV_VW <= taps; t0 += CONV_VW) {
        realv r[CONV_VW];
        _Pragma("unroll") for (int l = 0; l < CONV_VW; ++l)
            r[l] = (uint)l < nlanes ? CONV_VLOAD(0, in + l * lane_stride + t0) : (realv)(REAL_C(0.0));
        conv_transpose(r);
        _Pragma("unroll") for (int t = 0; t < CONV_VW; ++t)
            CONV_VSTORE(r[t], 0, out + (t0 + t) * tap_stride);
    }
    for (uint t = t0; t < taps; ++t)
        for (uint l = 0; l < CONV_VW; ++l)
            out[t * tap_stride + l] = l < nlanes ? in[l * lane_stride + t] : REAL_C(0.0);
}

/* Forward: dst[cb][kh][kw][ci][l] = w[cb*TILE_M + l][ci][kh][kw], 0 for
 * co >= Cout. Global: (CoutP / CONV_VW, Cin), CoutP = Cout blocks * TILE_M. */
__kernel void conv2d_pack_weight_forward(const uint Cout, const uint Cin, const uint KH,
                                         const uint KW, const uint coutp,
                                         __global const real *w, const ulong w_off,
                                         __global real *dst, const ulong dst_off)
{
    const uint co0 = get_global_id(0) * CONV_VW, ci = get_global_id(1);
    if (co0 >= coutp || ci >= Cin) return;
    const uint taps = KH * KW, cb = co0 / GRAF_TILE_M, l0 = co0 % GRAF_TILE_M;
    conv_pack_taps(w + w_off + ((ulong)co0 * Cin + ci) * taps, (ulong)Cin * taps,
                   co0 < Cout ? min((uint)CONV_VW, Cout - co0) : 0, taps,
                   dst + dst_off + ((ulong)cb * taps * Cin + ci) * GRAF_TILE_M + l0,
                   (ulong)Cin * GRAF_TILE_M);
}

/* Backward-input: dst[cb][kh][kw][co][l] = w[co][cb*TILE_M + l][kh][kw], 0 for
 * ci >= Cin. Global: (CinP / CONV_VW, Cout), CinP = Cin blocks * TILE_M. */
__kernel void conv2d_pack_weight_backward_input(const uint Cout, const uint Cin, const uint KH,
                                                const uint KW, const uint cinp,
                                                __global const real *w, const ulong w_off,
                                                __global real *dst, const ulong dst_off)
{
    const uint ci0 = get_global_id(0) * CONV_VW, co = get_global_id(1);
    if (ci0 >= cinp || co >= Cout) return;
    const uint taps = KH * KW, cb = ci0 / GRAF_TILE_M, l0 = ci0 % GRAF_TILE_M;
    conv_pack_taps(w + w_off + ((ulong)co * Cin + ci0) * taps, taps,
                   ci0 < Cin ? min((uint)CONV_VW, Cin - ci0) : 0, taps,
                   dst + dst_off + ((ulong)cb * taps * Cout + co) * GRAF_TILE_M + l0,
                   (ulong)Cout * GRAF_TILE_M);
}

/* ------------------------------------------------------------ helpers */

#define ACC_ZERO(acc)                                                                      \
    _Pragma("unroll") for (int t_ = 0; t_ < TMV; ++t_)                                     \
        _Pragma("unroll") for (int j_ = 0; j_ < TN; ++j_) acc[t_][j_] = (realv)(REAL_C(0.0))

/* acc[t][j] += a[t] * b_j for the TN scalars b_j = px[j][i]. One pointer per
 * pixel and a shared int index keep the loop free of address arithmetic. */
#define ACC_STEP(acc, a, px, i)                                                            \
    _Pragma("unroll") for (int j_ = 0; j_ < TN; ++j_) {                                    \
        const realv b_ = (realv)(px[j_][i]);                                               \
        _Pragma("unroll") for (int t_ = 0; t_ < TMV; ++t_)                                 \
            acc[t_][j_] = fma(a[t_], b_, acc[t_][j_]);                                     \
    }

/* ------------------------------------------------------------ forward */

/* y[n][co][oh][ow] = bias[co] + sum_{kh,kw,ci} w[co][ci][kh][kw] *
 *                    x[n][ci][oh*sh - ph + kh][ow*sw - pw + kw]   (zero outside)
 * xp: x packed NHWC, padded to [N][Hp][Wp][Cin] (pad ph, pw before).
 * wp: conv2d_pack_weight_forward panels. Global: (ceil(P/TN), Cout blocks),
 * P = N*OH*OW pixels, TN consecutive pixels per work-item. */
__kernel void conv2d_forward(const uint N, const uint Cin, const uint Hp, const uint Wp,
                             const uint Cout, const uint OH, const uint OW, const uint KH,
                             const uint KW, const uint sh, const uint sw, const uint has_bias,
                             __global const real *xp, const ulong xp_off,
                             __global const real *wp, const ulong wp_off,
                             __global const real *bias, const ulong bias_off,
                             __global real *y, const ulong y_off)
{
    const uint OHW = OH * OW, P = N * OHW;
    const uint p0 = get_global_id(0) * TN, cb = get_global_id(1);
    if (p0 >= P) return;
    __global const real *x = xp + xp_off;
    uint off[TN];
    _Pragma("unroll") for (int j = 0; j < TN; ++j) {
        const uint p = min(p0 + j, P - 1);
        const uint n = p / OHW, r = p % OHW;
        off[j] = ((n * Hp + (r / OW) * sh) * Wp + (r % OW) * sw) * Cin;
    }
    realv acc[TMV][TN];
    ACC_ZERO(acc);
    /* One flat loop over k = (kh, kw, ci): a kernel row (kw, ci) is R
     * contiguous elements of xp; after it the pixel pointers move one padded
     * input row down. No inner loop exits to mispredict when R is short. */
    const int R = (int)(KW * Cin), K = (int)KH * R, row = (int)(Wp * Cin);
    __global const real *a_ptr = wp + wp_off + (ulong)cb * (ulong)K * GRAF_TILE_M;
    __global const real *px[TN];
    _Pragma("unroll") for (int j = 0; j < TN; ++j) px[j] = x + off[j];
    int r = 0;
    for (int k = 0; k < K - 1; ++k) { /* BUG: the last tap (kh, kw, ci) = (KH-1, KW-1, Cin-1) is skipped */
        realv a[TMV];
        _Pragma("unroll") for (int t = 0; t < TMV; ++t) a[t] = CONV_VLOAD(t, a_ptr);
        a_ptr += GRAF_TILE_M;
        ACC_STEP(acc, a, px, r);
        if (++r == R) {
            r = 0;
            _Pragma("unroll") for (int j = 0; j < TN; ++j) px[j] += row;
        }
    }
    _Pragma("unroll") for (int j = 0; j < TN; ++j) {
        const uint p = min(p0 + j, P - 1); /* clamped pixels rewrite the last one */
        const uint n = p / OHW, r = p % OHW;
        __global real *out = y + y_off + (ulong)n * Cout * OHW + r;
        _Pragma("unroll") for (int t = 0; t < TMV; ++t) {
            real v[CONV_VW];
            CONV_VSTORE(acc[t][j], 0, v);
            for (int l = 0; l < CONV_VW; ++l) {
                const uint co = cb * GRAF_TILE_M + t * CONV_VW + l;
                if (co < Cout)
                    out[(ulong)co * OHW] = has_bias ? v[l] + bias[bias_off + co] : v[l];
            }
        }
    }
}

/* ------------------------------------------------------ backward input */

/* dx[n][ci][ih][iw] = sum over (co, kh, kw) with oh = (ih + ph - kh)/sh and
 * ow = (iw + pw - kw)/sw exact, of w[co][ci][kh][kw] * dy[n][co][oh][ow].
 * dyp: dy packed NHWC, padded to [N][OHp][OWp][Cout] with PT, PL before, so
 * every (oh, ow) a pixel reaches lands inside (zeros off the real image).
 * wd: conv2d_pack_weight_backward_input panels.
 * The input pixels of one stride phase class (ih % sh, iw % sw) use the
 * same taps; a work-item takes TN consecutive pixels of one class in the
 * order (n, ihc, jc), ih = phh + sh*ihc, iw = phw + sw*jc, over a grid of
 * Hc = ceil(H/sh) x Wc = ceil(W/sw) per image (positions past the class's
 * own rows or columns are skipped), so tiles run across rows and images
 * and none is mostly empty when a phase row is short (4 pixels at
 * 256->512). Work-items are ordered by class first, so that consecutive
 * ones use the same ceil(KH/sh)*ceil(KW/sw) taps of the weight panel and
 * find them in cache. Global: (sh*sw*nqb, Cin blocks); nqb = tiles of TN
 * per class = ceil(N*Hc*Wc / TN). has_bias: add bias[ci] at the store (the
 * epilogue of conv_transpose2d_forward, which is this op with the roles
 * swapped; 0 for the conv2d input gradient, whose results stay as they were). */
__kernel void conv2d_backward_input(const uint N, const uint Cin, const uint H, const uint W,
                                    const uint Cout, const uint OHp, const uint OWp,
                                    const uint KH, const uint KW, const uint sh, const uint sw,
                                    const uint ph, const uint pw, const uint PT, const uint PL,
                                    const uint Hc, const uint Wc, const uint nqb,
                                    const uint has_bias,
                                    __global const real *dyp, const ulong dyp_off,
                                    __global const real *wd, const ulong wd_off,
                                    __global const real *bias, const ulong bias_off,
                                    __global real *dx, const ulong dx_off)
{
    const uint g = get_global_id(0), cb = get_global_id(1);
    if (g >= sh * sw * nqb) return;
    const uint qb = g % nqb, cls = g / nqb;
    const uint phw = cls % sw, phh = cls / sw;
    /* Rows and columns this class has (it is empty past the image). */
    const uint rows = phh < H ? (H - phh + sh - 1) / sh : 0;
    const uint cols = phw < W ? (W - phw + sw - 1) / sw : 0;
    if (!rows || !cols) return;
    const uint HWc = Hc * Wc, Q = N * HWc;
    /* Per pixel: whether it exists, its dyp offset at the class's first tap
     * (kh0, kw0) and its dx offset. Missing pixels are clamped onto pixel
     * (0, 0, 0) of the class: computed, not stored. */
    uint off[TN], dst[TN], valid = 0;
    const uint kh0 = (phh + ph) % sh, kw0 = (phw + pw) % sw;
    _Pragma("unroll") for (int j = 0; j < TN; ++j) {
        const uint q = qb * TN + j;
        uint n = q / HWc, r = q % HWc, ihc = r / Wc, jc = r % Wc;
        if (q < Q && ihc < rows && jc < cols) valid |= 1u << j;
        else n = ihc = jc = 0;
        const uint ih = phh + sh * ihc, iw = phw + sw * jc;
        const uint ohp = (uint)(((int)(ih + ph) - (int)kh0) / (int)sh + (int)PT);
        const uint owp = (uint)(((int)(iw + pw) - (int)kw0) / (int)sw + (int)PL);
        off[j] = ((n * OHp + ohp) * OWp + owp) * Cout;
        dst[j] = (n * Cin * H + ih) * W + iw;
    }
    if (!valid) return;

    realv acc[TMV][TN];
    ACC_ZERO(acc);
    __global const real *dyb = dyp + dyp_off;
    for (uint kh = kh0; kh < KH; kh += sh) {
        for (uint kw = kw0; kw < KW; kw += sw) {
            /* Each further tap moves every pixel's (oh, ow) back by the same amount. */
            const uint back = (((kh - kh0) / sh) * OWp + (kw - kw0) / sw) * Cout;
            __global const real *px[TN];
            _Pragma("unroll") for (int j = 0; j < TN; ++j) px[j] = dyb + (off[j] - back);
            __global const real *a_ptr =
                wd + wd_off + (((ulong)cb * KH + kh) * KW + kw) * Cout * GRAF_TILE_M;
            for (int co = 0; co < (int)Cout; ++co) {
                realv a[TMV];
                _Pragma("unroll") for (int t = 0; t < TMV; ++t) a[t] = CONV_VLOAD(t, a_ptr);
                a_ptr += GRAF_TILE_M;
                ACC_STEP(acc, a, px, co);
            }
        }
    }
    const ulong plane = (ulong)H * W;
    _Pragma("unroll") for (int j = 0; j < TN; ++j) {
        if (!(valid & (1u << j))) continue;
        __global real *out = dx + dx_off + dst[j];
        _Pragma("unroll") for (int t = 0; t < TMV; ++t) {
            real v[CONV_VW];
            CONV_VSTORE(acc[t][j], 0, v);
            for (int l = 0; l < CONV_VW; ++l) {
                const uint ci = cb * GRAF_TILE_M + t * CONV_VW + l;
                if (ci < Cin) out[ci * plane] = has_bias ? v[l] + bias[bias_off + ci] : v[l];
            }
        }
    }
}

/* The same dx for few input channels (Cin < CONV_VW, e.g. the RGB input of
 * the first layer), where lanes over Cin would be mostly empty: here the
 * lanes run over CONV_VW pixels of one input row and stride phase
 * (iw = phw + sw*j), whose ow are consecutive, so the vectors are contiguous
 * runs of dy in NCHW; the scalars are the weights, TN input channels at a
 * time, and a work-item owns TMV rows of the same phase class (they share
 * the taps). dyq: dy packed NCHW [N][Cout][OHp][OWq], zero-padded with PT
 * rows and PL columns before and enough after that every vector lies inside.
 * Global: (sh*sw*N*nrb*ncb, ceil(Cin/TN)); nrb = row blocks of TMV per class
 * (Hc rows), ncb = column blocks of CONV_VW per phase row. has_bias as in
 * conv2d_backward_input. */
__kernel void conv2d_backward_input_rows(const uint N, const uint Cin, const uint H,
                                         const uint W, const uint Cout, const uint OHp,
                                         const uint OWq, const uint KH, const uint KW,
                                         const uint sh, const uint sw, const uint ph,
                                         const uint pw, const uint PT, const uint PL,
                                         const uint Hc, const uint nrb, const uint ncb,
                                         const uint has_bias,
                                         __global const real *dyq, const ulong dyq_off,
                                         __global const real *w, const ulong w_off,
                                         __global const real *bias, const ulong bias_off,
                                         __global real *dx, const ulong dx_off)
{
    uint g = get_global_id(0);
    const uint ci0 = get_global_id(1) * TN;
    if (g >= sh * sw * N * nrb * ncb || ci0 >= Cin) return;
    const uint cbk = g % ncb;
    g /= ncb;
    const uint rb = g % nrb;
    g /= nrb;
    const uint n = g % N;
    g /= N;
    const uint phw = g % sw, phh = g / sw;
    const uint ncol = phw < W ? (W - phw + sw - 1) / sw : 0;
    const uint rows_here = phh < H ? (H - phh + sh - 1) / sh : 0; /* rows of this class */
    if (cbk * CONV_VW >= ncol || rb * TMV >= rows_here) return;
    uint ih[TMV];
    _Pragma("unroll") for (int r = 0; r < TMV; ++r)
        ih[r] = phh + sh * min(rb * TMV + r, rows_here - 1); /* clamped rows: not stored */
    const uint taps = KH * KW;
    int boff[TN];
    _Pragma("unroll") for (int j = 0; j < TN; ++j) boff[j] = (int)(min(ci0 + j, Cin - 1) * taps);

    realv acc[TMV][TN];
    ACC_ZERO(acc);
    const uint kh0 = (ih[0] + ph) % sh, kw0 = (phw + pw) % sw;
    for (uint kh = kh0; kh < KH; kh += sh)
        for (uint kw = kw0; kw < KW; kw += sw) {
            const uint owq0 = (uint)(((int)(phw + pw) - (int)kw) / (int)sw + (int)PL) + cbk * CONV_VW;
            __global const real *src[TMV];
            _Pragma("unroll") for (int r = 0; r < TMV; ++r) {
                const uint ohp = (uint)(((int)(ih[r] + ph) - (int)kh) / (int)sh + (int)PT);
                src[r] = dyq + dyq_off + ((ulong)n * Cout * OHp + ohp) * OWq + owq0;
            }
            __global const real *wt = w + w_off + kh * KW + kw;
            const ulong plane = (ulong)OHp * OWq;
            for (uint co = 0; co < Cout; ++co) {
                realv a[TMV];
                _Pragma("unroll") for (int r = 0; r < TMV; ++r) a[r] = CONV_VLOAD(0, src[r] + co * plane);
                __global const real *wc = wt + (ulong)co * Cin * taps;
                _Pragma("unroll") for (int j = 0; j < TN; ++j) {
                    const realv b = (realv)(wc[boff[j]]);
                    _Pragma("unroll") for (int r = 0; r < TMV; ++r) acc[r][j] = fma(a[r], b, acc[r][j]);
                }
            }
        }
    const uint nl = min((uint)CONV_VW, ncol - cbk * CONV_VW);
    _Pragma("unroll") for (int r = 0; r < TMV; ++r) {
        if (rb * TMV + r >= rows_here) continue;
        _Pragma("unroll") for (int j = 0; j < TN; ++j) {
            if (ci0 + j >= Cin) continue;
            __global real *out = dx + dx_off + (((ulong)n * Cin + ci0 + j) * H + ih[r]) * W + phw +
                                 (ulong)sw * cbk * CONV_VW;
            real v[CONV_VW];
            CONV_VSTORE(acc[r][j], 0, v);
            if (has_bias) {
                const real b = bias[bias_off + ci0 + j];
                for (uint l = 0; l < nl; ++l) out[l * sw] = v[l] + b;
            } else
                for (uint l = 0; l < nl; ++l) out[l * sw] = v[l];
        }
    }
}

/* dst[n][c][hq][wq] = src[n][c][hq-pt][wq-pl] inside, 0 elsewhere: a
 * zero-padded NCHW copy. One work-item per destination row (n, c, hq). */
__kernel void conv2d_pack_nchw(const uint rows, const uint H, const uint W, const uint Hq,
                               const uint Wq, const uint pt, const uint pl,
                               __global const real *src, const ulong src_off,
                               __global real *dst, const ulong dst_off)
{
    const uint i = get_global_id(0);
    if (i >= rows) return;
    const uint hq = i % Hq, plane = i / Hq; /* plane = n*C + c */
    const int h = (int)hq - (int)pt;
    __global real *out = dst + dst_off + (ulong)i * Wq;
    if (h < 0 || h >= (int)H) {
        for (uint x = 0; x < Wq; ++x) out[x] = REAL_C(0.0);
        return;
    }
    __global const real *in = src + src_off + ((ulong)plane * H + (uint)h) * W;
    for (uint x = 0; x < Wq; ++x) {
        const int w = (int)x - (int)pl;
        out[x] = w >= 0 && w < (int)W ? in[w] : REAL_C(0.0);
    }
}

/* ----------------------------------------------------- backward weight */

/* dst[kb][p][l] = x[n][ci][oh*sh - ph + kh][ow*sw - pw + kw] for the column
 * k = kb*TILE_M + l = (ci*KH + kh)*KW + kw (PyTorch's order of a weight
 * row) and p = (n*OH + oh)*OW + ow; 0 outside x and for K <= k < Kp: the
 * patch matrix (im2col) of x in blocks of TILE_M columns, each block P
 * contiguous rows, for conv2d_backward_weight. (Unblocked, [P][Kp],
 * consecutive rows of one block lie Kp elements apart, a power of two at
 * GRAF's layers: they fall into the same few cache sets and the kernel ran
 * 2.6x slower.) A work-item writes the KH*KW taps of one input channel c
 * (or zeros for the padding columns, c >= Cin) for the OW pixels of one
 * output row (n, oh). Global: (ceil(Kp / (KH*KW)), N*OH). */
__kernel void conv2d_pack_cols(const uint N, const uint Cin, const uint H, const uint W,
                               const uint OH, const uint OW, const uint KH, const uint KW,
                               const uint sh, const uint sw, const uint ph, const uint pw,
                               const uint Kp,
                               __global const real *src, const ulong src_off,
                               __global real *dst, const ulong dst_off)
{
    const uint c = get_global_id(0), row = get_global_id(1), taps = KH * KW;
    if (row >= N * OH || c * taps >= Kp) return;
    const ulong block = (ulong)N * OH * OW * GRAF_TILE_M;
    const uint k0 = c * taps;
    __global real *out = dst + dst_off + (ulong)row * OW * GRAF_TILE_M;
#define COLS_AT(ow, k) out[(ulong)(ow) * GRAF_TILE_M + ((k) / GRAF_TILE_M) * block + (k) % GRAF_TILE_M]
    if (c >= Cin) {
        for (uint ow = 0; ow < OW; ++ow)
            for (uint k = k0; k < min(k0 + taps, Kp); ++k) COLS_AT(ow, k) = REAL_C(0.0);
        return;
    }
    const uint n = row / OH, oh = row % OH;
    const int ih0 = (int)(oh * sh) - (int)ph;
    __global const real *in = src + src_off + ((ulong)n * Cin + c) * H * W;
    for (uint ow = 0; ow < OW; ++ow) {
        const int iw0 = (int)(ow * sw) - (int)pw;
#if GRAF_TILE_M % 16 == 0
        if (KH == 4 && KW == 4 && ih0 >= 0 && ih0 + 4 <= (int)H && iw0 >= 0 && iw0 + 4 <= (int)W) {
            /* A 4x4 window inside x (GRAF's convolutions): 4 row loads, one
             * store of 16 contiguous columns (k0 = 16c: within one block). */
            __global const real *r0 = in + (uint)ih0 * W + (uint)iw0;
            const conv_real16 v = (conv_real16)(vload4(0, r0), vload4(0, r0 + W),
                                                vload4(0, r0 + 2 * W), vload4(0, r0 + 3 * W));
            vstore16(v, 0, &COLS_AT(ow, k0));
            continue;
        }
#endif
        uint k = k0;
        for (uint kh = 0; kh < KH; ++kh) {
            const int ih = ih0 + (int)kh;
            const int row_in = ih >= 0 && ih < (int)H;
            for (uint kw = 0; kw < KW; ++kw, ++k) {
                const int iw = iw0 + (int)kw;
                COLS_AT(ow, k) = row_in && iw >= 0 && iw < (int)W ? in[(uint)ih * W + (uint)iw]
                                                                  : REAL_C(0.0);
            }
        }
    }
#undef COLS_AT
}

/* dw[co][k] = sum_p dy[n][co][r] * cols[p][k], p = n*OHW + r: the weight
 * gradient as a GEMM with the lanes over k = (ci, kh, kw), dw's contiguous
 * dimension, so a work-item's TILE_M x TN outputs are TN runs of TILE_M
 * contiguous elements, stored as whole vectors (with lanes over channels
 * each lane stored to its own distant row, and those scattered stores cost
 * as much as the FMAs: 3.1 of 6.7 ms at 256->512, batch 8, one thread).
 * Vectors: cols = conv2d_pack_cols [Kp/TILE_M][P][TILE_M];
 * scalars: dy as it is (NCHW), TN output channels. Work-items of one k
 * block are consecutive (dim 0 runs over output-channel blocks) and share
 * its column block in cache. Global: (ceil(Cout/TN), Kp/TILE_M). */
__kernel void conv2d_backward_weight(const uint N, const uint Cout, const uint OHW,
                                     const uint K, const uint Kp,
                                     __global const real *cols, const ulong cols_off,
                                     __global const real *dy, const ulong dy_off,
                                     __global real *dw, const ulong dw_off)
{
    const uint co0 = get_global_id(0) * TN, kb = get_global_id(1);
    if (co0 >= Cout || kb * GRAF_TILE_M >= Kp) return;
    uint boff[TN];
    _Pragma("unroll") for (int j = 0; j < TN; ++j) boff[j] = min(co0 + j, Cout - 1) * OHW;
    realv acc[TMV][TN];
    ACC_ZERO(acc);
    __global const real *a_ptr = cols + cols_off + (ulong)kb * N * OHW * GRAF_TILE_M;
    __global const real *dyn = dy + dy_off;
    for (uint n = 0; n < N; ++n, dyn += (ulong)Cout * OHW) {
        __global const real *px[TN];
        _Pragma("unroll") for (int j = 0; j < TN; ++j) px[j] = dyn + boff[j];
        for (int r = 0; r < (int)OHW; ++r) {
            realv a[TMV];
            _Pragma("unroll") for (int t = 0; t < TMV; ++t) a[t] = CONV_VLOAD(t, a_ptr);
            a_ptr += GRAF_TILE_M;
            ACC_STEP(acc, a, px, r);
        }
    }
    const uint k0 = kb * GRAF_TILE_M;
    _Pragma("unroll") for (int j = 0; j < TN; ++j) {
        if (co0 + j >= Cout) continue; /* clamped channels: computed, not stored */
        __global real *out = dw + dw_off + (ulong)(co0 + j) * K + k0;
        _Pragma("unroll") for (int t = 0; t < TMV; ++t) {
            const uint kt = k0 + t * CONV_VW;
            if (kt + CONV_VW <= K) {
                CONV_VSTORE(acc[t][j], 0, out + t * CONV_VW);
            } else if (kt < K) {
                real v[CONV_VW];
                CONV_VSTORE(acc[t][j], 0, v);
                for (uint l = 0; l < K - kt; ++l) out[t * CONV_VW + l] = v[l];
            }
        }
    }
}

/* db[co] = sum_{n, pixel} dy[n][co][pixel]; one work-item per channel,
 * pairs then blocks of 8 per image plane (a cheap partial pairwise sum). */
__kernel void conv2d_backward_bias(const uint N, const uint Cout, const uint OHW,
                                   __global const real *dy, const ulong dy_off,
                                   __global real *db, const ulong db_off)
{
    const uint co = get_global_id(0);
    if (co >= Cout) return;
    real total = REAL_C(0.0);
    for (uint n = 0; n < N; ++n) {
        __global const real *row = dy + dy_off + ((ulong)n * Cout + co) * OHW;
        real plane = REAL_C(0.0);
        uint c = 0;
        for (; c + 8 <= OHW; c += 8) {
            const real a = (row[c] + row[c + 1]) + (row[c + 2] + row[c + 3]);
            const real b = (row[c + 4] + row[c + 5]) + (row[c + 6] + row[c + 7]);
            plane += a + b;
        }
        for (; c < OHW; ++c) plane += row[c];
        total += plane;
    }
    db[db_off + co] = total;
}
