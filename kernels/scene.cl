/* scene.cl — a ray tracer for procedural scenes: oriented boxes, capped
 * cylinders and triangles under one BVH. Outputs colour, coverage and depth.
 *
 * Every lighting effect is compiled in only when its GRAF_FEATURE_* flag is
 * set (the host derives the flags from a scene file); a kernel built without
 * a flag contains none of that effect's code:
 *   SHADING_LAMBERT   diffuse term intensity·max(n·l, 0) (else flat: 1)
 *   SHADING_SPECULAR  Blinn-Phong highlight ks·max(n·h, 0)^shininess
 *   SHADOWS           one shadow ray per shaded sample towards the light
 *   AMBIENT           + ambient, added to the diffuse factor
 *   ANTIALIAS         `samples` rays per pixel on a fixed rank-1 lattice
 *   BACKGROUND_COLOUR missed samples take a colour (else 0: premultiplied)
 * Per hit sample: c = min(albedo·(direct·vis + ambient) + spec·vis, 1).
 *
 * Layouts (host/include/graf_cl/scene.h documents them for users):
 *   items [n, 20]  0 type (0 box, 1 cylinder, 2 triangle)
 *                  box/cylinder: 1-3 centre, 4-12 rows of R (local = R·(p−c)),
 *                  13-15 half sizes (cylinder: radius, radius, half height
 *                  along local z); triangle: 1-3 v0, 4-6 v1, 7-9 v2;
 *                  16-18 colour, 19 the item's id (its index before the BVH
 *                  reordered the items).
 *   nodes [m, 6]   lo xyz, hi xyz;  links [m, 2] int: a leaf is (first,
 *                  count > 0); an interior node is (right child, −1 − split
 *                  axis), its left child is the next node (depth-first).
 *   cams  [v, 20]  0-11 c2w row-major 3×4 (columns: camera x, y, z, eye),
 *                  12 focal f (px per unit of the z = −1 plane; for
 *                  orthographic px per world unit), 13 cx, 14 cy, 15 1 when
 *                  orthographic, 16-18 unit direction towards the light.
 *                  Pixel (i, j) looks along ((i−cx)/f, −(j−cy)/f, −1) in the
 *                  camera frame (GRAF's convention: no half-pixel offset;
 *                  a host wanting pixel centres moves cx, cy by 0.5).
 *   params [10]    intensity, ambient, specular, shininess, shadow strength,
 *                  shadow bias, samples, background rgb (only the entries
 *                  of compiled-in effects are read).
 * Primary directions are not normalised, so t is depth along the optical
 * axis (GRAF's z_vals convention). Normals face the incoming ray.
 */
#include "graf_common.clh"

/* No a·b+c contraction: results then do not depend on how the compiler fuses
 * the code around an effect, which the specialisation tests rely on. */
#pragma OPENCL FP_CONTRACT OFF

#ifndef GRAF_FEATURE_SHADING_LAMBERT
#define GRAF_FEATURE_SHADING_LAMBERT 0
#endif
#ifndef GRAF_FEATURE_SHADING_SPECULAR
#define GRAF_FEATURE_SHADING_SPECULAR 0
#endif
#ifndef GRAF_FEATURE_SHADOWS
#define GRAF_FEATURE_SHADOWS 0
#endif
#ifndef GRAF_FEATURE_AMBIENT
#define GRAF_FEATURE_AMBIENT 0
#endif
#ifndef GRAF_FEATURE_ANTIALIAS
#define GRAF_FEATURE_ANTIALIAS 0
#endif
#ifndef GRAF_FEATURE_BACKGROUND_COLOUR
#define GRAF_FEATURE_BACKGROUND_COLOUR 0
#endif

#define SCENE_ITEM_STRIDE 20
#define SCENE_CAM_STRIDE 20
#define SCENE_BOX 0
#define SCENE_CYLINDER 1
#define SCENE_TRIANGLE 2
/* Traversal stack; the host builds trees at most 48 levels deep. */
#define SCENE_STACK 64

#define P_INTENSITY 0
#define P_AMBIENT 1
#define P_SPECULAR 2
#define P_SHININESS 3
#define P_SHADOW_STRENGTH 4
#define P_SHADOW_BIAS 5
#define P_SAMPLES 6
#define P_BACKGROUND 7

#if GRAF_DTYPE == 1
typedef double3 real3;
#else
typedef float3 real3;
#endif

#define SCENE_INF ((real)INFINITY)

typedef struct scene_hit {
    real t;
    real id; /* −1: nothing hit */
    real3 n;
    real3 albedo;
} scene_hit;

typedef struct scene_data {
    __global const real *items;
    __global const real *nodes;
    __global const int *links;
    uint n_nodes;
} scene_data;

inline real3 scene_load3(__global const real *p)
{
    return (real3)(p[0], p[1], p[2]);
}

/* R·v and Rᵀ·v for an item's rotation (rows at it[4..12]). */
inline real3 scene_to_local(__global const real *it, const real3 v)
{
    return (real3)(it[4] * v.x + it[5] * v.y + it[6] * v.z,
                   it[7] * v.x + it[8] * v.y + it[9] * v.z,
                   it[10] * v.x + it[11] * v.y + it[12] * v.z);
}

inline real3 scene_to_world(__global const real *it, const real3 v)
{
    return (real3)(it[4] * v.x + it[7] * v.y + it[10] * v.z,
                   it[5] * v.x + it[8] * v.y + it[11] * v.z,
                   it[6] * v.x + it[9] * v.y + it[12] * v.z);
}

/* Narrows [*tn, *tf] to the slab |o + t·d| ≤ h. face codes: ±(axis+1) is the
 * outward normal of the face crossed. A ray parallel to the slab (d == 0)
 * either lies inside it for all t or never: no division by zero. */
inline int scene_slab(const real o, const real d, const real h, const int axis, real *tn,
                      real *tf, int *fn, int *ff)
{
    if (d == REAL_C(0.0)) return o >= -h && o <= h;
    real t1 = (-h - o) / d, t2 = (h - o) / d;
    int f1 = -(axis + 1), f2 = axis + 1;
    if (t1 > t2) {
        const real tt = t1; t1 = t2; t2 = tt;
        const int ft = f1; f1 = f2; f2 = ft;
    }
    if (t1 > *tn) { *tn = t1; *fn = f1; }
    if (t2 < *tf) { *tf = t2; *ff = f2; }
    return 1;
}

/* The side of the infinite cylinder x² + y² ≤ r²: interval [t1, t2], face 4.
 * Stable roots (no cancellation between −b and √disc). */
inline int scene_tube(const real3 o, const real3 d, const real r, real *tn, real *tf, int *fn,
                      int *ff)
{
    const real a = d.x * d.x + d.y * d.y;
    const real c = o.x * o.x + o.y * o.y - r * r;
    if (a == REAL_C(0.0)) return c <= REAL_C(0.0);
    const real b = o.x * d.x + o.y * d.y;
    const real disc = b * b - a * c;
    if (disc < REAL_C(0.0)) return 0;
    const real s = sqrt(disc);
    const real q = -(b + copysign(s, b));
    real t1, t2;
    if (q == REAL_C(0.0)) { /* b = 0 and tangent: one root */
        t1 = REAL_C(0.0); t2 = REAL_C(0.0);
    } else {
        t1 = q / a; t2 = c / q;
        if (t1 > t2) { const real tt = t1; t1 = t2; t2 = tt; }
    }
    if (t1 > *tn) { *tn = t1; *fn = 4; }
    if (t2 < *tf) { *tf = t2; *ff = 4; }
    return 1;
}

/* Box or cylinder (a convex solid): entry, or exit when the origin is inside. */
inline int scene_solid(__global const real *it, const real3 ow, const real3 dw, const real tmin,
                       real *t_out, real3 *n_out)
{
    const real3 o = scene_to_local(it, ow - scene_load3(it + 1));
    const real3 d = scene_to_local(it, dw);
    real tn = -SCENE_INF, tf = SCENE_INF;
    int fn = 0, ff = 0;
    int ok;
    if (it[0] == (real)SCENE_BOX) {
        ok = scene_slab(o.x, d.x, it[13], 0, &tn, &tf, &fn, &ff) &&
             scene_slab(o.y, d.y, it[14], 1, &tn, &tf, &fn, &ff) &&
             scene_slab(o.z, d.z, it[15], 2, &tn, &tf, &fn, &ff);
    } else {
        ok = scene_tube(o, d, it[13], &tn, &tf, &fn, &ff) &&
             scene_slab(o.z, d.z, it[15], 2, &tn, &tf, &fn, &ff);
    }
    if (!ok || tn > tf) return 0;
    real t;
    int face;
    if (tn > tmin) { t = tn; face = fn; }
    else if (tf > tmin) { t = tf; face = ff; }
    else return 0;
    if (face == 0 || !(t < SCENE_INF)) return 0; /* unbounded: a zero direction */
    real3 nl;
    if (face == 4) {
        const real3 p = o + t * d;
        nl = normalize((real3)(p.x, p.y, REAL_C(0.0)));
    } else {
        const real sgn = face > 0 ? REAL_C(1.0) : REAL_C(-1.0);
        const int axis = (face > 0 ? face : -face) - 1;
        nl = (real3)(axis == 0 ? sgn : REAL_C(0.0), axis == 1 ? sgn : REAL_C(0.0),
                     axis == 2 ? sgn : REAL_C(0.0));
    }
    *t_out = t;
    *n_out = scene_to_world(it, nl);
    return 1;
}

/* Möller–Trumbore, two-sided; a ray in the triangle's plane (det 0) misses. */
inline int scene_triangle(__global const real *it, const real3 o, const real3 d, const real tmin,
                          real *t_out, real3 *n_out)
{
    const real3 v0 = scene_load3(it + 1);
    const real3 e1 = scene_load3(it + 4) - v0, e2 = scene_load3(it + 7) - v0;
    const real3 pv = cross(d, e2);
    const real det = dot(e1, pv);
    if (det == REAL_C(0.0)) return 0;
    const real inv = REAL_C(1.0) / det;
    const real3 tv = o - v0;
    const real u = dot(tv, pv) * inv;
    if (u < REAL_C(0.0) || u > REAL_C(1.0)) return 0;
    const real3 qv = cross(tv, e1);
    const real v = dot(d, qv) * inv;
    if (v < REAL_C(0.0) || u + v > REAL_C(1.0)) return 0;
    const real t = dot(e2, qv) * inv;
    if (!(t > tmin) || !(t < SCENE_INF)) return 0;
    *t_out = t;
    *n_out = normalize(cross(e1, e2));
    return 1;
}

inline int scene_item(__global const real *it, const real3 o, const real3 d, const real tmin,
                      real *t, real3 *n)
{
    return it[0] == (real)SCENE_TRIANGLE ? scene_triangle(it, o, d, tmin, t, n)
                                         : scene_solid(it, o, d, tmin, t, n);
}

/* Can the ray meet the node's box within [tmin, tmax]? */
inline int scene_node(__global const real *nb, const real3 o, const real3 d, const real3 inv,
                      const real tmin, const real tmax)
{
    real tn = tmin, tf = tmax;
    if (d.x == REAL_C(0.0)) {
        if (o.x < nb[0] || o.x > nb[3]) return 0;
    } else {
        const real t1 = (nb[0] - o.x) * inv.x, t2 = (nb[3] - o.x) * inv.x;
        tn = fmax(tn, fmin(t1, t2)); tf = fmin(tf, fmax(t1, t2));
    }
    if (d.y == REAL_C(0.0)) {
        if (o.y < nb[1] || o.y > nb[4]) return 0;
    } else {
        const real t1 = (nb[1] - o.y) * inv.y, t2 = (nb[4] - o.y) * inv.y;
        tn = fmax(tn, fmin(t1, t2)); tf = fmin(tf, fmax(t1, t2));
    }
    if (d.z == REAL_C(0.0)) {
        if (o.z < nb[2] || o.z > nb[5]) return 0;
    } else {
        const real t1 = (nb[2] - o.z) * inv.z, t2 = (nb[5] - o.z) * inv.z;
        tn = fmax(tn, fmin(t1, t2)); tf = fmin(tf, fmax(t1, t2));
    }
    return tn <= tf;
}

/* Nearest hit beyond tmin (any_hit: the first one found, for shadow rays).
 * Iterative, near child first, with a fixed stack. */
inline scene_hit scene_trace(const scene_data *s, const real3 o, const real3 d, const real tmin,
                             const int any_hit)
{
    scene_hit h;
    h.t = SCENE_INF;
    h.id = REAL_C(-1.0);
    h.n = (real3)(REAL_C(0.0));
    h.albedo = (real3)(REAL_C(0.0));
    if (s->n_nodes == 0 || (d.x == REAL_C(0.0) && d.y == REAL_C(0.0) && d.z == REAL_C(0.0)))
        return h;
    const real3 inv = (real3)(REAL_C(1.0)) / d;
    int stack[SCENE_STACK];
    int sp = 0, node = 0;
    for (;;) {
        if (scene_node(s->nodes + 6 * (size_t)node, o, d, inv, tmin, h.t)) {
            const int a = s->links[2 * (size_t)node], b = s->links[2 * (size_t)node + 1];
            if (b > 0) {
                for (int k = a; k < a + b; ++k) {
                    __global const real *it = s->items + SCENE_ITEM_STRIDE * (size_t)k;
                    real t;
                    real3 n;
                    if (scene_item(it, o, d, tmin, &t, &n) && t < h.t) {
                        h.t = t;
                        h.n = n;
                        h.id = it[19];
                        h.albedo = scene_load3(it + 16);
                        if (any_hit) return h;
                    }
                }
            } else {
                const int axis = -1 - b;
                const real da = axis == 0 ? d.x : (axis == 1 ? d.y : d.z);
                int near = node + 1, far = a;
                if (da < REAL_C(0.0)) { near = a; far = node + 1; }
                if (sp < SCENE_STACK) stack[sp++] = far;
                node = near;
                continue;
            }
        }
        if (sp == 0) break;
        node = stack[--sp];
    }
    if (h.id >= REAL_C(0.0) && dot(h.n, d) > REAL_C(0.0)) h.n = -h.n;
    return h;
}

/* Intersection entry point (tests, picking): nearest hit per ray.
 * origins, dirs [n, 3]; t [n] (+inf: miss), normal [n, 3] (0: miss), id [n]
 * (−1: miss). Directions need not be unit: t is in units of |d|. */
__kernel void scene_intersect(const ulong n, const uint n_nodes,
                              __global const real *items, const ulong items_off,
                              __global const real *nodes, const ulong nodes_off,
                              __global const int *links, const ulong links_off,
                              const real tmin,
                              __global const real *origins, const ulong origins_off,
                              __global const real *dirs, const ulong dirs_off,
                              __global real *t, const ulong t_off,
                              __global real *normal, const ulong normal_off,
                              __global real *id, const ulong id_off)
{
    const size_t i = get_global_id(0);
    if (i >= n) return;
    scene_data s = {items + items_off, nodes + nodes_off, links + links_off, n_nodes};
    const real3 o = scene_load3(origins + origins_off + 3 * i);
    const real3 d = scene_load3(dirs + dirs_off + 3 * i);
    const scene_hit h = scene_trace(&s, o, d, tmin, 0);
    t[t_off + i] = h.t;
    normal[normal_off + 3 * i] = h.n.x;
    normal[normal_off + 3 * i + 1] = h.n.y;
    normal[normal_off + 3 * i + 2] = h.n.z;
    id[id_off + i] = h.id;
}

/* The colour of a hit sample (see the file comment for the formula). */
inline real3 scene_shade(const scene_data *s, __global const real *par, const scene_hit *h,
                         const real3 o, const real3 d, const real3 l)
{
#if GRAF_FEATURE_SHADING_LAMBERT || GRAF_FEATURE_SHADING_SPECULAR || GRAF_FEATURE_SHADOWS
    const real ndl = dot(h->n, l);
#endif
#if GRAF_FEATURE_SHADOWS
    real vis = REAL_C(1.0);
#if GRAF_FEATURE_SHADING_LAMBERT
    if (ndl > REAL_C(0.0)) /* elsewhere every lit term is 0 anyway */
#endif
    {
        const real3 p = o + h->t * d + par[P_SHADOW_BIAS] * h->n;
        const scene_hit sh = scene_trace(s, p, l, REAL_C(0.0), 1);
        const real occluded = sh.id >= REAL_C(0.0) ? REAL_C(1.0) : REAL_C(0.0);
        vis = REAL_C(1.0) - par[P_SHADOW_STRENGTH] * occluded;
    }
#endif
#if GRAF_FEATURE_SHADING_LAMBERT
    real direct = par[P_INTENSITY] * fmax(ndl, REAL_C(0.0));
#else
    real direct = REAL_C(1.0); /* flat */
#endif
#if GRAF_FEATURE_SHADOWS
    direct = direct * vis;
#endif
#if GRAF_FEATURE_AMBIENT
    direct = direct + par[P_AMBIENT];
#endif
    real3 c = h->albedo * direct;
#if GRAF_FEATURE_SHADING_SPECULAR
    if (ndl > REAL_C(0.0)) {
        const real3 hv = normalize(l - normalize(d));
        real spec = par[P_SPECULAR] * pow(fmax(dot(h->n, hv), REAL_C(0.0)), par[P_SHININESS]);
#if GRAF_FEATURE_SHADOWS
        spec = spec * vis;
#endif
        c = c + spec;
    }
#endif
    return fmin(c, REAL_C(1.0));
}

/* One camera sample at pixel coordinates (px, py): colour, hit, depth. */
inline real3 scene_sample(const scene_data *s, __global const real *cam,
                          __global const real *par, const real px, const real py, int *hit,
                          real *depth)
{
    const real x = (px - cam[13]) / cam[12], y = -(py - cam[14]) / cam[12];
    real3 o, d;
    const real3 eye = (real3)(cam[3], cam[7], cam[11]);
    if (cam[15] != REAL_C(0.0)) { /* orthographic: parallel rays along −z_cam */
        o = eye + (real3)(cam[0] * x + cam[1] * y, cam[4] * x + cam[5] * y,
                          cam[8] * x + cam[9] * y);
        d = (real3)(-cam[2], -cam[6], -cam[10]);
    } else {
        o = eye;
        d = (real3)(cam[0] * x + cam[1] * y - cam[2], cam[4] * x + cam[5] * y - cam[6],
                    cam[8] * x + cam[9] * y - cam[10]);
    }
    const scene_hit h = scene_trace(s, o, d, REAL_C(0.0), 0);
    if (h.id >= REAL_C(0.0)) {
        *hit = 1;
        *depth = h.t;
        return scene_shade(s, par, &h, o, d, scene_load3(cam + 16));
    }
    *hit = 0;
    *depth = REAL_C(0.0);
#if GRAF_FEATURE_BACKGROUND_COLOUR
    return scene_load3(par + P_BACKGROUND);
#else
    return (real3)(REAL_C(0.0));
#endif
}

/* colour [v, h, w, 3], mask [v, h, w] (fraction of samples that hit),
 * depth [v, h, w] (mean depth of the samples that hit; 0 where none). */
__kernel void scene_render(const uint n_views, const uint width, const uint height,
                           const uint n_nodes,
                           __global const real *items, const ulong items_off,
                           __global const real *nodes, const ulong nodes_off,
                           __global const int *links, const ulong links_off,
                           __global const real *cams, const ulong cams_off,
                           __global const real *params, const ulong params_off,
                           __global real *colour, const ulong colour_off,
                           __global real *mask, const ulong mask_off,
                           __global real *depth, const ulong depth_off)
{
    const size_t g = get_global_id(0);
    const size_t plane = (size_t)width * height;
    if (g >= plane * n_views) return;
    const uint i = (uint)(g % width), j = (uint)((g / width) % height);
    const size_t v = g / plane;
    scene_data s = {items + items_off, nodes + nodes_off, links + links_off, n_nodes};
    __global const real *cam = cams + cams_off + SCENE_CAM_STRIDE * v;
    __global const real *par = params + params_off;
    real3 c;
    real cover, z;
#if GRAF_FEATURE_ANTIALIAS
    /* Rank-1 lattice: sample k at ((k+½)/n − ½, frac(½ + k·φ⁻¹) − ½) pixels;
     * one sample sits at the pixel's own position, as without antialiasing. */
    const int n = max((int)par[P_SAMPLES], 1);
    real3 acc = (real3)(REAL_C(0.0));
    real hits = REAL_C(0.0), zsum = REAL_C(0.0);
    for (int k = 0; k < n; ++k) {
        const real ox = ((real)k + REAL_C(0.5)) / (real)n - REAL_C(0.5);
        const real w = REAL_C(0.5) + (real)k * REAL_C(0.6180339887498949);
        const real oy = (w - floor(w)) - REAL_C(0.5);
        int hit;
        real zk;
        acc = acc + scene_sample(&s, cam, par, (real)i + ox, (real)j + oy, &hit, &zk);
        if (hit) { hits = hits + REAL_C(1.0); zsum = zsum + zk; }
    }
    const real inv = REAL_C(1.0) / (real)n;
    c = acc * inv;
    cover = hits * inv;
    z = hits > REAL_C(0.0) ? zsum / hits : REAL_C(0.0);
#else
    int hit;
    c = scene_sample(&s, cam, par, (real)i, (real)j, &hit, &z);
    cover = hit ? REAL_C(1.0) : REAL_C(0.0);
#endif
    colour[colour_off + 3 * g] = c.x;
    colour[colour_off + 3 * g + 1] = c.y;
    colour[colour_off + 3 * g + 2] = c.z;
    mask[mask_off + g] = cover;
    depth[depth_off + g] = z;
}
