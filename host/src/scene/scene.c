/* scene.c — the host-side item list: adding boxes, cylinders and triangles,
 * bounds, normalisation, and the projected outline used to frame views. */
#include "scene_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

graf_status graf_scene_create(graf_scene **out)
{
    if (!out) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_create: out is NULL");
    *out = calloc(1, sizeof **out);
    return *out ? GRAF_SUCCESS
                : graf_fail(NULL, GRAF_ERROR_OUT_OF_HOST_MEMORY, "scene_create: out of memory");
}

void graf_scene_free(graf_scene *s)
{
    if (!s) return;
    free(s->items);
    free(s);
}

size_t graf_scene_item_count(const graf_scene *s)
{
    return s ? s->count : 0;
}

const double *graf_scene_item(const graf_scene *s, size_t i)
{
    return s && i < s->count ? s->items + GRAF_SCENE_ITEM_STRIDE * i : NULL;
}

graf_status graf_scene_push(graf_scene *s, const double rec[GRAF_SCENE_ITEM_STRIDE])
{
    /* Ids travel through float32 items: keep them exact. */
    if (s->count >= (1u << 24))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "scene: more than 2^24 items");
    if (s->count == s->capacity) {
        size_t cap = s->capacity ? 2 * s->capacity : 64;
        double *p = realloc(s->items, cap * GRAF_SCENE_ITEM_STRIDE * sizeof *p);
        if (!p) return graf_fail(NULL, GRAF_ERROR_OUT_OF_HOST_MEMORY, "scene: out of memory");
        s->items = p;
        s->capacity = cap;
    }
    double *dst = s->items + GRAF_SCENE_ITEM_STRIDE * s->count;
    memcpy(dst, rec, GRAF_SCENE_ITEM_STRIDE * sizeof *dst);
    dst[19] = (double)s->count++;
    return GRAF_SUCCESS;
}

static int finite3(const double *v)
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static graf_status check_rgb(const char *op, const double rgb[3])
{
    if (!rgb) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: rgb is NULL", op);
    for (int k = 0; k < 3; ++k)
        if (!(rgb[k] >= 0.0 && rgb[k] <= 1.0))
            return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "%s: rgb[%d] = %g is outside [0, 1]",
                             op, k, rgb[k]);
    return GRAF_SUCCESS;
}

/* Gram–Schmidt on the rows (x, then y, z = x × y), so near-orthonormal
 * input (from trigonometry) becomes orthonormal to rounding. */
static graf_status orthonormal(const char *op, const double *axes, double R[9])
{
    static const double eye[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    const double *a = axes ? axes : eye;
    double x[3] = {a[0], a[1], a[2]}, y[3] = {a[3], a[4], a[5]};
    double nx = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    if (!(nx > 1e-12) || !isfinite(nx))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "%s: axes row 0 is zero or not finite", op);
    for (int k = 0; k < 3; ++k) x[k] /= nx;
    double dxy = x[0] * y[0] + x[1] * y[1] + x[2] * y[2];
    for (int k = 0; k < 3; ++k) y[k] -= dxy * x[k];
    double ny = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2]);
    if (!(ny > 1e-12) || !isfinite(ny))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "%s: axes rows 0 and 1 are parallel", op);
    for (int k = 0; k < 3; ++k) y[k] /= ny;
    double z[3] = {x[1] * y[2] - x[2] * y[1], x[2] * y[0] - x[0] * y[2], x[0] * y[1] - x[1] * y[0]};
    memcpy(R, x, sizeof x);
    memcpy(R + 3, y, sizeof y);
    memcpy(R + 6, z, sizeof z);
    return GRAF_SUCCESS;
}

static graf_status add_solid(graf_scene *s, const char *op, int type, const double c[3],
                             const double *axes, const double h[3], const double rgb[3])
{
    if (!s || !c || !h) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: NULL argument", op);
    if (!finite3(c)) return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "%s: centre is not finite", op);
    for (int k = 0; k < 3; ++k)
        if (!(h[k] > 0.0) || !isfinite(h[k]))
            return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT,
                             "%s: size %d = %g must be positive and finite", op, k, h[k]);
    graf_status st = check_rgb(op, rgb);
    double rec[GRAF_SCENE_ITEM_STRIDE] = {0};
    if (!st) st = orthonormal(op, axes, rec + 4);
    if (st) return st;
    rec[0] = type;
    memcpy(rec + 1, c, 3 * sizeof *c);
    memcpy(rec + 13, h, 3 * sizeof *h);
    memcpy(rec + 16, rgb, 3 * sizeof *rgb);
    return graf_scene_push(s, rec);
}

graf_status graf_scene_add_box(graf_scene *s, const double centre[3], const double *axes,
                               const double half[3], const double rgb[3])
{
    return add_solid(s, "scene_add_box", GRAF_SCENE_BOX, centre, axes, half, rgb);
}

graf_status graf_scene_add_cylinder(graf_scene *s, const double centre[3], const double *axes,
                                    double radius, double half_height, const double rgb[3])
{
    const double h[3] = {radius, radius, half_height};
    return add_solid(s, "scene_add_cylinder", GRAF_SCENE_CYLINDER, centre, axes, h, rgb);
}

graf_status graf_scene_add_triangle(graf_scene *s, const double v[9], const double rgb[3])
{
    if (!s || !v) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_add_triangle: NULL argument");
    if (!finite3(v) || !finite3(v + 3) || !finite3(v + 6))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "scene_add_triangle: vertex not finite");
    graf_status st = check_rgb("scene_add_triangle", rgb);
    if (st) return st;
    double e1[3], e2[3];
    for (int k = 0; k < 3; ++k) {
        e1[k] = v[3 + k] - v[k];
        e2[k] = v[6 + k] - v[k];
    }
    double n[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                   e1[0] * e2[1] - e1[1] * e2[0]};
    if (n[0] == 0.0 && n[1] == 0.0 && n[2] == 0.0) return GRAF_SUCCESS; /* degenerate: never hit */
    double rec[GRAF_SCENE_ITEM_STRIDE] = {0};
    rec[0] = GRAF_SCENE_TRIANGLE;
    memcpy(rec + 1, v, 9 * sizeof *v);
    memcpy(rec + 16, rgb, 3 * sizeof *rgb);
    return graf_scene_push(s, rec);
}

void graf_scene_item_bounds(const double *it, double lo[3], double hi[3])
{
    if ((int)it[0] == GRAF_SCENE_TRIANGLE) {
        for (int k = 0; k < 3; ++k) {
            lo[k] = fmin(it[1 + k], fmin(it[4 + k], it[7 + k]));
            hi[k] = fmax(it[1 + k], fmax(it[4 + k], it[7 + k]));
        }
        return;
    }
    const double *R = it + 4, *h = it + 13;
    for (int k = 0; k < 3; ++k) {
        double ext;
        if ((int)it[0] == GRAF_SCENE_BOX) {
            ext = fabs(R[k]) * h[0] + fabs(R[3 + k]) * h[1] + fabs(R[6 + k]) * h[2];
        } else { /* a disk of radius r perpendicular to axis a spans r·√(1 − a_k²) */
            double a = R[6 + k];
            ext = fabs(a) * h[2] + h[0] * sqrt(fmax(0.0, 1.0 - a * a));
        }
        lo[k] = it[1 + k] - ext;
        hi[k] = it[1 + k] + ext;
    }
}

graf_status graf_scene_bounds(const graf_scene *s, double lo[3], double hi[3])
{
    if (!s || !lo || !hi) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_bounds: NULL argument");
    if (!s->count) return graf_fail(NULL, GRAF_ERROR_MISSING, "scene_bounds: the scene is empty");
    for (int k = 0; k < 3; ++k) {
        lo[k] = INFINITY;
        hi[k] = -INFINITY;
    }
    for (size_t i = 0; i < s->count; ++i) {
        double a[3], b[3];
        graf_scene_item_bounds(s->items + GRAF_SCENE_ITEM_STRIDE * i, a, b);
        for (int k = 0; k < 3; ++k) {
            lo[k] = fmin(lo[k], a[k]);
            hi[k] = fmax(hi[k], b[k]);
        }
    }
    return GRAF_SUCCESS;
}

graf_status graf_scene_normalise(graf_scene *s, double radius)
{
    if (!(radius > 0.0) || !isfinite(radius))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "scene_normalise: radius %g must be positive",
                         radius);
    double lo[3], hi[3];
    graf_status st = graf_scene_bounds(s, lo, hi);
    if (st) return st;
    double c[3], half2 = 0.0;
    for (int k = 0; k < 3; ++k) {
        c[k] = 0.5 * (lo[k] + hi[k]);
        half2 += 0.25 * (hi[k] - lo[k]) * (hi[k] - lo[k]);
    }
    if (!(half2 > 0.0))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "scene_normalise: the scene has no extent");
    const double scale = radius / sqrt(half2);
    for (size_t i = 0; i < s->count; ++i) {
        double *it = s->items + GRAF_SCENE_ITEM_STRIDE * i;
        if ((int)it[0] == GRAF_SCENE_TRIANGLE) {
            for (int v = 0; v < 3; ++v)
                for (int k = 0; k < 3; ++k) it[1 + 3 * v + k] = (it[1 + 3 * v + k] - c[k]) * scale;
        } else {
            for (int k = 0; k < 3; ++k) {
                it[1 + k] = (it[1 + k] - c[k]) * scale;
                it[13 + k] *= scale;
            }
        }
    }
    return GRAF_SUCCESS;
}

/* ------------------------------------------------------ projected outline */

typedef struct proj {
    const graf_camera *cam;
    double b[4];
    int behind;
} proj;

static void project(proj *p, const double w[3])
{
    const double *m = p->cam->c2w;
    double d[3] = {w[0] - m[3], w[1] - m[7], w[2] - m[11]};
    /* camera coordinates: Rᵀ·d (columns of R are the camera axes) */
    double x = m[0] * d[0] + m[4] * d[1] + m[8] * d[2];
    double y = m[1] * d[0] + m[5] * d[1] + m[9] * d[2];
    double z = m[2] * d[0] + m[6] * d[1] + m[10] * d[2];
    if (!(z < 0.0)) {
        p->behind = 1;
        return;
    }
    x /= -z;
    y /= -z;
    p->b[0] = fmin(p->b[0], x);
    p->b[1] = fmax(p->b[1], x);
    p->b[2] = fmin(p->b[2], y);
    p->b[3] = fmax(p->b[3], y);
}

/* local (a, b, c) → world for a solid item */
static void local_point(const double *it, double a, double b, double c, double w[3])
{
    const double *R = it + 4;
    for (int k = 0; k < 3; ++k) w[k] = it[1 + k] + R[k] * a + R[3 + k] * b + R[6 + k] * c;
}

graf_status graf_scene_project_bounds(const graf_scene *s, const graf_camera *cam, double b[4])
{
    proj p = {cam, {INFINITY, -INFINITY, INFINITY, -INFINITY}, 0};
    /* A 64-gon circumscribing the circle: its outline contains the disk,
     * and lies within r·(1/cos(π/64) − 1) ≈ 0.12 % of r outside it. */
    const int N = 64;
    const double grow = 1.0 / cos(GRAF_PI / N);
    for (size_t i = 0; i < s->count && !p.behind; ++i) {
        const double *it = s->items + GRAF_SCENE_ITEM_STRIDE * i;
        double w[3];
        switch ((int)it[0]) {
        case GRAF_SCENE_TRIANGLE:
            for (int v = 0; v < 3; ++v) project(&p, it + 1 + 3 * v);
            break;
        case GRAF_SCENE_BOX:
            for (int c = 0; c < 8; ++c) {
                local_point(it, (c & 1 ? 1 : -1) * it[13], (c & 2 ? 1 : -1) * it[14],
                            (c & 4 ? 1 : -1) * it[15], w);
                project(&p, w);
            }
            break;
        default:
            for (int k = 0; k < N; ++k) {
                double phi = (2.0 * GRAF_PI * k) / N, r = it[13] * grow;
                for (int cap = -1; cap <= 1; cap += 2) {
                    local_point(it, r * cos(phi), r * sin(phi), cap * it[15], w);
                    project(&p, w);
                }
            }
        }
    }
    if (p.behind || !(p.b[0] <= p.b[1]))
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT,
                         "scene: part of the object is behind the camera (camera too close)");
    memcpy(b, p.b, sizeof p.b);
    return GRAF_SUCCESS;
}
