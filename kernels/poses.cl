/* poses.cl — GRAF's camera poses (graf/utils.py: to_sphere, look_at;
 * Generator.sample_pose), one work-item per pose.
 *
 * Output c2w [B, rows, 4], row-major, rows = 3 or 4: c2w[b] = [R | eye]
 * with R's columns x, y, z; rows == 4 appends (0, 0, 0, 1).
 *   θ = 2πu (azimuth), φ = arccos(1 − 2v) (polar, from +z),
 *   eye = r·(sinφ cosθ, sinφ sinθ, cosφ), looking at the origin, up = +z:
 *   z = eye / max(|eye|, ε), x = (up × z) / max(|up × z|, ε),
 *   y = (z × x) / max(|z × x|, ε), ε = 1e-5 exactly as GRAF.
 * At a pole (sinφ = 0) up × z = 0, so x = y = 0 and R = [0 0 z]: finite,
 * rank 1, and what GRAF returns. Within sinφ < 1e-5 of a pole x is not
 * unit length — GRAF again.
 *
 * Accuracy: sinφ and cosφ are computed as 2·sqrt(v(1 − v)) and 1 − 2v (the
 * same numbers as sin(arccos(1 − 2v)), without arccos' ill-conditioning at
 * v → 0); u = umin + (umax − umin)·U and v likewise are carried as
 * unevaluated float pairs and the angle is reduced to a quarter turn
 * exactly, so entries near a zero of sin/cos stay accurate relative to the
 * pose scale. These error-free steps need FP_CONTRACT off (and are not
 * guaranteed under GRAF_FAST_MATH). No gradients: poses are sampled inputs.
 */
#include "graf_common.clh"
#pragma OPENCL FP_CONTRACT OFF

#if GRAF_DTYPE == 1
#define POSE_PI_2 M_PI_2
#else
#define POSE_PI_2 M_PI_2_F
#endif
#define POSE_EPS REAL_C(1e-5)

/* s + e == a + b exactly (Knuth). */
inline void pose_two_sum(const real a, const real b, real *s, real *e)
{
    const real t = a + b;
    const real bb = t - a;
    *e = (a - (t - bb)) + (b - bb);
    *s = t;
}

/* lo + (hi − lo)·t as *h + *l, with an error near u²·|result|. */
inline void pose_lerp(const real lo, const real hi, const real t, real *h, real *l)
{
    real span, span_e, s, s_e;
    pose_two_sum(hi, -lo, &span, &span_e);
    const real p = span * t;
    const real p_e = fma(span, t, -p);
    pose_two_sum(lo, p, &s, &s_e);
    *h = s;
    *l = s_e + (p_e + span_e * t);
}

/* sin and cos of (q + f)·π/2, q an integer, |f| ≤ about 1/2. */
inline void pose_sincos_quadrant(const real q, const real f, real *s, real *c)
{
    const real a = f * POSE_PI_2;
    const real s0 = sin(a), c0 = cos(a);
    switch ((int)(q - REAL_C(4.0) * floor(q * REAL_C(0.25)))) {
    case 0: *s = s0; *c = c0; break;
    case 1: *s = c0; *c = -s0; break;
    case 2: *s = -s0; *c = -c0; break;
    default: *s = -c0; *c = s0; break;
    }
}

/* sin, cos of 2π(h + l) turns: 4h and 4h − rint(4h) are exact. */
inline void pose_sincos_turns(const real h, const real l, real *s, real *c)
{
    const real t = REAL_C(4.0) * h;
    const real q = rint(t);
    pose_sincos_quadrant(q, (t - q) + REAL_C(4.0) * l, s, c);
}

/* sin, cos of an angle in degrees: fmod and a − 90q are exact. */
inline void pose_sincos_degrees(const real deg, real *s, real *c)
{
    const real a = fmod(deg, REAL_C(360.0));
    const real q = rint(a / REAL_C(90.0));
    pose_sincos_quadrant(q, (a - REAL_C(90.0) * q) / REAL_C(90.0), s, c);
}

inline void pose_write(const real st, const real ct, const real sp, const real cp, const real r,
                       const uint rows, __global real *o)
{
    const real ex = sp * ct * r, ey = sp * st * r, ez = cp * r;
    const real nz = fmax(sqrt(ex * ex + ey * ey + ez * ez), POSE_EPS);
    const real zx = ex / nz, zy = ey / nz, zz = ez / nz;
    /* up × z with up = (0, 0, 1). */
    real xx = -zy, xy = zx, xz = REAL_C(0.0);
    const real nx = fmax(sqrt(xx * xx + xy * xy + xz * xz), POSE_EPS);
    xx /= nx;
    xy /= nx;
    xz /= nx;
    real yx = zy * xz - zz * xy, yy = zz * xx - zx * xz, yz = zx * xy - zy * xx;
    const real ny = fmax(sqrt(yx * yx + yy * yy + yz * yz), POSE_EPS);
    yx /= ny;
    yy /= ny;
    yz /= ny;
    o[0] = xx; o[1] = yx; o[2] = zx; o[3] = ex;
    o[4] = xy; o[5] = yy; o[6] = zy; o[7] = ey;
    o[8] = xz; o[9] = yz; o[10] = zz; o[11] = ez;
    if (rows == 4) {
        o[12] = REAL_C(0.0); o[13] = REAL_C(0.0); o[14] = REAL_C(0.0); o[15] = REAL_C(1.0);
    }
}

/* uniforms [B, 3]: per pose the draws (U_u, U_v, U_r) in [0, 1), mapped to
 * u = umin + (umax − umin)·U_u (numpy.random.uniform's form), v and r alike
 * (rmin == rmax: the fixed radius rmin). */
__kernel void poses_from_uniforms(const ulong B, const uint rows,
                                  const real umin, const real umax, const real vmin,
                                  const real vmax, const real rmin, const real rmax,
                                  __global const real *uniforms, const ulong uniforms_off,
                                  __global real *c2w, const ulong c2w_off)
{
    const size_t b = get_global_id(0);
    if (b >= B) return;
    __global const real *U = uniforms + uniforms_off + 3 * (ulong)b;
    real uh, ul, vh, vl, st, ct, ch, ce, oh, oe;
    pose_lerp(umin, umax, U[0], &uh, &ul);
    pose_sincos_turns(uh, ul, &st, &ct);
    pose_lerp(vmin, vmax, U[1], &vh, &vl);
    pose_two_sum(REAL_C(1.0), REAL_C(-2.0) * vh, &ch, &ce);
    const real cp = ch + (ce - REAL_C(2.0) * vl);          /* 1 − 2v   */
    pose_two_sum(REAL_C(1.0), -vh, &oh, &oe);
    const real sp = REAL_C(2.0) * sqrt(vh * (oh + (oe - vl))); /* 2√(v(1−v)) */
    const real r = rmin + (rmax - rmin) * U[2];
    pose_write(st, ct, sp, cp, r, rows, c2w + c2w_off + (ulong)b * rows * 4);
}

/* azimuth, polar [B] in degrees (polar from +z), radius [B]:
 * eye = r·(sinφ cosθ, sinφ sinθ, cosφ) with θ = azimuth, φ = polar. */
__kernel void poses_from_angles(const ulong B, const uint rows,
                                __global const real *azimuth, const ulong azimuth_off,
                                __global const real *polar, const ulong polar_off,
                                __global const real *radius, const ulong radius_off,
                                __global real *c2w, const ulong c2w_off)
{
    const size_t b = get_global_id(0);
    if (b >= B) return;
    real st, ct, sp, cp;
    pose_sincos_degrees(azimuth[azimuth_off + b], &st, &ct);
    pose_sincos_degrees(polar[polar_off + b], &sp, &cp);
    pose_write(st, ct, sp, cp, radius[radius_off + b], rows, c2w + c2w_off + (ulong)b * rows * 4);
}
