/* compositing.cl — NeRF volume rendering along each ray (graf.md §3),
 * forward and backward, one work-item per ray.
 *
 * Per sample k of a ray with N samples (raw [N,4] = 3 rgb logits, σ_raw):
 *   δ_k = (z[k+1] − z[k])·|d|, the last δ = 1e10·|d|;  σ_k = ReLU(σ_raw + noise)
 *   α_k = 1 − exp(−σ_k δ_k)  (computed as −expm1, the same function)
 *   GRAF mode (default):  T_k = Π_{j<k} (1 − α_j + 1e−10)   (exclusive cumprod)
 *   GRAF_FEATURE_STABLE_COMPOSITING:  T_k = exp(−Σ_{j<k} σ_j δ_j), and the last
 *     interval is taken as infinite: α_last = [σ_last > 0]. A finite 1e10
 *     interval gives dα/dσ = δ·exp(−σδ) ≈ 1e10 for σ ≈ 0 (GRAF's gradient
 *     spike); its limit, an opaque backdrop, has the same forward value
 *     unless 0 < σ_last·1e10·|d| < ~17 (float32) and a zero derivative.
 *   w_k = α_k T_k;  rgb = Σ w_k sigmoid(logits_k);  depth = Σ w_k z_k;  acc = Σ w_k
 *   disp = 1 / max(1e−10, depth / (acc + 1e−10));  white background: rgb += 1 − acc.
 * Sums are compensated (Kahan): ~2 eps instead of N·eps.
 * Opaque to overflow: once σ_k = +Inf or σ_k·δ_k overflows, α_k = 1 and
 * ∂α_k/∂x = exp(−∞) = 0; stable mode's optical depth Σx is then +Inf, T is 0
 * exactly and the later samples contribute nothing (graf_kahan_add keeps an
 * infinite sum infinite instead of NaN); GRAF mode's T shrinks by 1e−10 per
 * sample as GRAF's does. Both modes' forward and backward stay finite.
 *
 * Backward, O(N) per ray: with G_k = Σ_c g_rgb_c·c_kc + G_depth·z_k + G_acc the
 * gradient of the loss with respect to w_k, and f_j the factor T shrinks by at
 * sample j (1 − α_j + 1e−10, or exp(−σ_j δ_j) in stable mode),
 *   ∂L/∂(σ_k δ_k) = T_k · ∂α_k/∂(σ_k δ_k) · (G_k − R_k),
 *   R_k = Σ_{i>k} G_i α_i Π_{k<j<i} f_j,   R_{N−1} = 0,  R_{k−1} = G_k α_k + f_k R_k,
 * a reverse scan with no division (T can underflow to 0; dividing by it, as a
 * cumprod's backward does, is what goes wrong). R_k is parked in d_raw's σ slot
 * between the reverse scan and the final forward pass.
 */
#include "graf_common.clh"

#define COMP_EPS REAL_C(1e-10) /* GRAF's epsilon in T, acc and disp */
#define COMP_FAR REAL_C(1e10)  /* GRAF's last interval */

/* forward out_mask bits (rgb is always written) */
#define COMP_OUT_DEPTH 1u
#define COMP_OUT_ACC 2u
#define COMP_OUT_DISP 4u
#define COMP_OUT_WEIGHTS 8u
/* backward grad_mask bits: which upstream gradients are given */
#define COMP_GRAD_RGB 1u
#define COMP_GRAD_DEPTH 2u
#define COMP_GRAD_ACC 4u
#define COMP_GRAD_DISP 8u

inline real comp_sigmoid(const real v)
{
    const real e = GRAF_EXP(-fabs(v));
    const real r = REAL_C(1.0) / (REAL_C(1.0) + e);
    return v >= REAL_C(0.0) ? r : e * r;
}

/* Everything about sample k that depends on it alone. */
typedef struct comp_sample {
    real a;     /* σ_raw + noise, the ReLU's input */
    real delta; /* interval length times |d| */
    real x;     /* σ·δ */
    real alpha;
    real dadx;  /* ∂α/∂x */
    real f;     /* factor T shrinks by across this sample */
} comp_sample;

inline comp_sample comp_load(__global const real *raw, __global const real *zr,
                             __global const real *nr, const uint k, const uint n,
                             const real dnorm)
{
    comp_sample s;
    s.a = raw[4 * (ulong)k + 3];
#ifdef GRAF_FEATURE_DENSITY_NOISE
    s.a += nr[k];
#endif
    const real sigma = s.a > REAL_C(0.0) ? s.a : REAL_C(0.0);
    const int last = k + 1 == n;
    s.delta = (last ? COMP_FAR : zr[k + 1] - zr[k]) * dnorm;
    s.x = sigma * s.delta;
#ifdef GRAF_FEATURE_STABLE_COMPOSITING
    if (last) {
        s.alpha = sigma > REAL_C(0.0) ? REAL_C(1.0) : REAL_C(0.0);
        s.dadx = REAL_C(0.0);
        s.f = REAL_C(0.0);
        return s;
    }
    s.dadx = GRAF_EXP(-s.x);
    s.f = s.dadx;
#else
    s.dadx = GRAF_EXP(-s.x);
    s.f = s.dadx + COMP_EPS; /* 1 − α + 1e−10 without the cancellation */
#endif
    s.alpha = -expm1(-s.x);
    return s;
}

/* Walks T forward: call with the sample's x after using T_k. */
typedef struct comp_trans {
    real t;          /* T_k */
    real s, s_comp;  /* stable mode: Σ x_j (compensated) */
} comp_trans;

inline comp_trans comp_trans_start(void)
{
    comp_trans tr;
    tr.t = REAL_C(1.0);
    tr.s = REAL_C(0.0);
    tr.s_comp = REAL_C(0.0);
    return tr;
}

inline void comp_trans_step(comp_trans *tr, const comp_sample *s)
{
#ifdef GRAF_FEATURE_STABLE_COMPOSITING
    graf_kahan_add(&tr->s, &tr->s_comp, s->x);
    tr->t = GRAF_EXP(-tr->s);
#else
    tr->t *= s->f;
#endif
}

inline real comp_norm3(__global const real *d)
{
    return sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
}

__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void composite_forward(const ulong n_rays, const uint n,
                       __global const real *raw, const ulong raw_off,
                       __global const real *z, const ulong z_off,
                       __global const real *rays_d, const ulong d_off,
                       __global const real *noise, const ulong noise_off,
                       const uint out_mask,
                       __global real *rgb, const ulong rgb_off,
                       __global real *depth, const ulong depth_off,
                       __global real *acc, const ulong acc_off,
                       __global real *disp, const ulong disp_off,
                       __global real *weights, const ulong w_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *rr = raw + raw_off + (ulong)r * n * 4;
    __global const real *zr = z + z_off + (ulong)r * n;
    __global const real *nr = noise + noise_off + (ulong)r * n;
    __global real *wr = weights + w_off + (ulong)r * n;
    const real dnorm = comp_norm3(rays_d + d_off + 3 * (ulong)r);

    real c0 = 0, c0c = 0, c1 = 0, c1c = 0, c2 = 0, c2c = 0;
    real dep = 0, depc = 0, ac = 0, acc_c = 0;
    comp_trans tr = comp_trans_start();
    for (uint k = 0; k < n; ++k) {
        const comp_sample s = comp_load(rr, zr, nr, k, n, dnorm);
        const real w = s.alpha * tr.t;
        graf_kahan_add(&c0, &c0c, w * comp_sigmoid(rr[4 * k + 0]));
        graf_kahan_add(&c1, &c1c, w * comp_sigmoid(rr[4 * k + 1]));
        graf_kahan_add(&c2, &c2c, w * comp_sigmoid(rr[4 * k + 2]));
        graf_kahan_add(&dep, &depc, w * zr[k]);
        graf_kahan_add(&ac, &acc_c, w);
        if (out_mask & COMP_OUT_WEIGHTS) wr[k] = w;
        comp_trans_step(&tr, &s);
    }
#ifdef GRAF_FEATURE_WHITE_BACKGROUND
    const real bg = REAL_C(1.0) - ac;
    c0 += bg;
    c1 += bg;
    c2 += bg;
#endif
    __global real *out = rgb + rgb_off + 3 * (ulong)r;
    out[0] = c0;
    out[1] = c1;
    out[2] = c2;
    if (out_mask & COMP_OUT_DEPTH) depth[depth_off + r] = dep;
    if (out_mask & COMP_OUT_ACC) acc[acc_off + r] = ac;
    if (out_mask & COMP_OUT_DISP)
        disp[disp_off + r] = REAL_C(1.0) / fmax(COMP_EPS, dep / (ac + COMP_EPS));
}

/* ∂L/∂w_k given the colours' logits and the folded depth/acc gradients. */
inline real comp_grad_w(__global const real *rr, const uint k, const real g0, const real g1,
                        const real g2, const real g_depth, const real g_acc, const real zk)
{
    return g0 * comp_sigmoid(rr[4 * k + 0]) + g1 * comp_sigmoid(rr[4 * k + 1]) +
           g2 * comp_sigmoid(rr[4 * k + 2]) + g_depth * zk + g_acc;
}

/* σ'(v) = σ(v)·σ(−v), without the cancellation of σ(1 − σ). */
inline real comp_dsigmoid(const real v)
{
    return comp_sigmoid(v) * comp_sigmoid(-v);
}

/* d_raw [R,N,4] from the upstream gradients of rgb [R,3], depth, acc, disp [R]
 * (absent ones are zero; grad_mask says which are given). d_raw must not
 * overlap any input: it holds R_k between the passes. */
__kernel __attribute__((reqd_work_group_size(GRAF_WG_X, 1, 1)))
void composite_backward(const ulong n_rays, const uint n,
                        __global const real *raw, const ulong raw_off,
                        __global const real *z, const ulong z_off,
                        __global const real *rays_d, const ulong d_off,
                        __global const real *noise, const ulong noise_off,
                        const uint grad_mask,
                        __global const real *g_rgb, const ulong g_rgb_off,
                        __global const real *g_depth_in, const ulong g_depth_off,
                        __global const real *g_acc_in, const ulong g_acc_off,
                        __global const real *g_disp_in, const ulong g_disp_off,
                        __global real *d_raw, const ulong d_raw_off)
{
    const size_t r = get_global_id(0);
    if (r >= n_rays) return;
    __global const real *rr = raw + raw_off + (ulong)r * n * 4;
    __global const real *zr = z + z_off + (ulong)r * n;
    __global const real *nr = noise + noise_off + (ulong)r * n;
    __global real *dr = d_raw + d_raw_off + (ulong)r * n * 4;
    const real dnorm = comp_norm3(rays_d + d_off + 3 * (ulong)r);

    real g0 = 0, g1 = 0, g2 = 0, g_depth = 0, g_acc = 0;
    if (grad_mask & COMP_GRAD_RGB) {
        __global const real *g = g_rgb + g_rgb_off + 3 * (ulong)r;
        g0 = g[0];
        g1 = g[1];
        g2 = g[2];
    }
    if (grad_mask & COMP_GRAD_DEPTH) g_depth = g_depth_in[g_depth_off + r];
    if (grad_mask & COMP_GRAD_ACC) g_acc = g_acc_in[g_acc_off + r];
#ifdef GRAF_FEATURE_WHITE_BACKGROUND
    g_acc -= g0 + g1 + g2; /* rgb += 1 − acc */
#endif

    /* Pass 1, only for disp: depth and acc, then fold disp's gradient in.
     * disp = 1/m, m = max(1e−10, q), q = depth/(acc + 1e−10); torch's max
     * splits the gradient in half on a tie. */
    if (grad_mask & COMP_GRAD_DISP) {
        const real g_disp = g_disp_in[g_disp_off + r];
        real dep = 0, depc = 0, ac = 0, acc_c = 0;
        comp_trans tr = comp_trans_start();
        for (uint k = 0; k < n; ++k) {
            const comp_sample s = comp_load(rr, zr, nr, k, n, dnorm);
            const real w = s.alpha * tr.t;
            graf_kahan_add(&dep, &depc, w * zr[k]);
            graf_kahan_add(&ac, &acc_c, w);
            comp_trans_step(&tr, &s);
        }
        const real den = ac + COMP_EPS;
        const real q = dep / den;
        const real tau = q > COMP_EPS ? REAL_C(1.0) : (q == COMP_EPS ? REAL_C(0.5) : REAL_C(0.0));
        if (tau != REAL_C(0.0)) {
            const real m = fmax(COMP_EPS, q);
            const real g_q = -g_disp * tau / (m * m); /* ∂L/∂q */
            g_depth += g_q / den;
            g_acc -= g_q * q / den; /* ∂q/∂acc = −depth/den² = −q/den */
        }
    }

    /* Pass 2, reverse: R_k into d_raw's σ slot. */
    real rsum = REAL_C(0.0);
    for (uint kk = n; kk-- > 0;) {
        const comp_sample s = comp_load(rr, zr, nr, kk, n, dnorm);
        dr[4 * kk + 3] = rsum;
        const real gw = comp_grad_w(rr, kk, g0, g1, g2, g_depth, g_acc, zr[kk]);
        rsum = gw * s.alpha + s.f * rsum;
    }

    /* Pass 3, forward: T_k, then every gradient of sample k. */
    comp_trans tr = comp_trans_start();
    for (uint k = 0; k < n; ++k) {
        const comp_sample s = comp_load(rr, zr, nr, k, n, dnorm);
        const real w = s.alpha * tr.t;
        const real gw = comp_grad_w(rr, k, g0, g1, g2, g_depth, g_acc, zr[k]);
        const real rk = dr[4 * k + 3];
        const real dx = tr.t * s.dadx * (gw - rk);
        dr[4 * k + 0] = g0 * w * comp_dsigmoid(rr[4 * k + 0]);
        dr[4 * k + 1] = g1 * w * comp_dsigmoid(rr[4 * k + 1]);
        dr[4 * k + 2] = g2 * w * comp_dsigmoid(rr[4 * k + 2]);
        dr[4 * k + 3] = s.a > REAL_C(0.0) ? dx * s.delta : REAL_C(0.0);
        comp_trans_step(&tr, &s);
    }
}
