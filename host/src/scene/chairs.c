/* chairs.c — procedural chairs from a seed: a seat, a back (solid or
 * slats), four splayed legs (boxes or cylinders), optional arms, per-part
 * colours. Units are metre-like; +x is the front, +z up, the floor z = 0. */
#include "scene_internal.h"

#include <math.h>
#include <string.h>

static void hsv(double h, double s, double v, double rgb[3])
{
    h = (h - floor(h)) * 6.0;
    int i = (int)h;
    double f = h - i, p = v * (1 - s), q = v * (1 - s * f), t = v * (1 - s * (1 - f));
    const double tab[6][3] = {{v, t, p}, {q, v, p}, {p, v, t}, {p, q, v}, {t, p, v}, {v, p, q}};
    memcpy(rgb, tab[i % 6], sizeof tab[0]);
}

/* Wood, painted, fabric or metal, by chance. */
static void material(scene_rng *r, double rgb[3])
{
    double u = scene_rng_uniform(r);
    if (u < 0.35) hsv(scene_rng_range(r, 0.04, 0.11), scene_rng_range(r, 0.45, 0.8), scene_rng_range(r, 0.3, 0.75), rgb);
    else if (u < 0.75) hsv(scene_rng_uniform(r), scene_rng_range(r, 0.3, 0.85), scene_rng_range(r, 0.35, 0.9), rgb);
    else if (u < 0.9) hsv(scene_rng_uniform(r), scene_rng_range(r, 0.05, 0.25), scene_rng_range(r, 0.2, 0.6), rgb);
    else hsv(scene_rng_uniform(r), scene_rng_range(r, 0.0, 0.06), scene_rng_range(r, 0.5, 0.85), rgb);
}

/* Rows x, y, z with z = the unit axis a; x is world x made perpendicular. */
static void frame_along(const double a[3], double R[9])
{
    double x[3] = {1, 0, 0};
    if (fabs(a[0]) > 0.9) { x[0] = 0; x[1] = 1; }
    double d = x[0] * a[0] + x[1] * a[1] + x[2] * a[2];
    for (int k = 0; k < 3; ++k) x[k] -= d * a[k];
    double n = sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]);
    for (int k = 0; k < 3; ++k) x[k] /= n;
    double y[3] = {a[1] * x[2] - a[2] * x[1], a[2] * x[0] - a[0] * x[2], a[0] * x[1] - a[1] * x[0]};
    memcpy(R, x, sizeof x);
    memcpy(R + 3, y, sizeof y);
    memcpy(R + 6, a, 3 * sizeof *a);
}

/* A rod (box or cylinder) of thickness th from p to q. */
static graf_status rod(graf_scene *s, int cylinder, const double p[3], const double q[3], double th,
                       const double rgb[3])
{
    double a[3], c[3], len = 0;
    for (int k = 0; k < 3; ++k) {
        a[k] = p[k] - q[k];
        c[k] = 0.5 * (p[k] + q[k]);
        len += a[k] * a[k];
    }
    len = sqrt(len);
    for (int k = 0; k < 3; ++k) a[k] /= len;
    double R[9];
    frame_along(a, R);
    if (cylinder) return graf_scene_add_cylinder(s, c, R, 0.5 * th, 0.5 * len, rgb);
    const double h[3] = {0.5 * th, 0.5 * th, 0.5 * len};
    return graf_scene_add_box(s, c, R, h, rgb);
}

graf_status graf_scene_add_chair(graf_scene *s, uint64_t seed, uint64_t index)
{
    if (!s) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_add_chair: scene is NULL");
    scene_rng r = scene_rng_seed(seed, SCENE_RNG_STREAM_CHAIRS, index);
    const size_t before = s->count;
    /* proportions */
    const double sw = scene_rng_range(&r, 0.40, 0.62), sd = scene_rng_range(&r, 0.38, 0.56);
    const double st_ = scene_rng_range(&r, 0.03, 0.09), sh = scene_rng_range(&r, 0.40, 0.56);
    const int cyl_legs = scene_rng_uniform(&r) < 0.5;
    const double lt = scene_rng_range(&r, 0.025, 0.065);
    const double splay = scene_rng_uniform(&r) < 0.5 ? scene_rng_range(&r, 2.0, 11.0) * GRAF_PI / 180 : 0.0;
    const double inset = scene_rng_range(&r, 0.0, 0.04);
    const double bh = scene_rng_range(&r, 0.30, 0.62), tilt = scene_rng_range(&r, 0.0, 18.0) * GRAF_PI / 180;
    const double bt = scene_rng_range(&r, 0.02, 0.05);
    const int slats = scene_rng_uniform(&r) < 0.5 ? 0 : 2 + (int)(scene_rng_uniform(&r) * 4); /* 2…5 */
    const int arms = scene_rng_uniform(&r) < 0.4;
    /* colours: the back and arms often match the seat or the legs */
    double seat_c[3], leg_c[3], back_c[3], arm_c[3];
    material(&r, seat_c);
    material(&r, leg_c);
    if (scene_rng_uniform(&r) < 0.6) memcpy(back_c, seat_c, sizeof back_c);
    else material(&r, back_c);
    memcpy(arm_c, scene_rng_uniform(&r) < 0.5 ? leg_c : seat_c, sizeof arm_c);

    graf_status st;
    { /* seat */
        const double c[3] = {0, 0, sh - 0.5 * st_}, h[3] = {0.5 * sd, 0.5 * sw, 0.5 * st_};
        st = graf_scene_add_box(s, c, NULL, h, seat_c);
    }
    /* legs: from under the seat's corners to the floor, splayed outwards */
    const double leg_len = sh - st_, out = leg_len * tan(splay);
    for (int k = 0; k < 4 && !st; ++k) {
        const double sx = k & 1 ? 1 : -1, sy = k & 2 ? 1 : -1;
        const double top[3] = {sx * (0.5 * sd - inset - 0.5 * lt), sy * (0.5 * sw - inset - 0.5 * lt), sh - st_};
        const double bot[3] = {top[0] + sx * out * 0.7071, top[1] + sy * out * 0.7071, 0.0};
        st = rod(s, cyl_legs, top, bot, lt, leg_c);
    }
    /* back: pivots about the seat's rear top edge, leaning back by tilt */
    const double up[3] = {-sin(tilt), 0, cos(tilt)}, thick[3] = {cos(tilt), 0, sin(tilt)};
    const double pivot[3] = {-0.5 * sd + 0.5 * bt, 0, sh};
    double R[9] = {thick[0], thick[1], thick[2], 0, 1, 0, up[0], up[1], up[2]};
    if (!st && slats == 0) {
        const double c[3] = {pivot[0] + up[0] * 0.5 * bh, 0, pivot[2] + up[2] * 0.5 * bh};
        const double h[3] = {0.5 * bt, 0.5 * sw, 0.5 * bh};
        st = graf_scene_add_box(s, c, R, h, back_c);
    } else if (!st) {
        const double pw = scene_rng_range(&r, 0.03, 0.05), rail = scene_rng_range(&r, 0.05, 0.10);
        const double slat_w = scene_rng_range(&r, 0.02, 0.045);
        for (int side = -1; side <= 1 && !st; side += 2) { /* posts */
            const double y = side * (0.5 * sw - 0.5 * pw);
            const double c[3] = {pivot[0] + up[0] * 0.5 * bh, y, pivot[2] + up[2] * 0.5 * bh};
            const double h[3] = {0.5 * bt, 0.5 * pw, 0.5 * bh};
            st = graf_scene_add_box(s, c, R, h, back_c);
        }
        if (!st) { /* top rail */
            const double a = bh - 0.5 * rail;
            const double c[3] = {pivot[0] + up[0] * a, 0, pivot[2] + up[2] * a};
            const double h[3] = {0.5 * bt, 0.5 * sw - pw, 0.5 * rail};
            st = graf_scene_add_box(s, c, R, h, back_c);
        }
        const double span = sw - 2 * pw, sl = bh - rail;
        for (int k = 0; k < slats && !st; ++k) { /* slats between the posts */
            const double y = -0.5 * span + span * (k + 1) / (slats + 1);
            const double c[3] = {pivot[0] + up[0] * 0.5 * sl, y, pivot[2] + up[2] * 0.5 * sl};
            const double h[3] = {0.35 * bt, 0.5 * slat_w, 0.5 * sl};
            st = graf_scene_add_box(s, c, R, h, back_c);
        }
    }
    if (!st && arms) {
        const double ah = scene_rng_range(&r, 0.17, 0.28), aw = scene_rng_range(&r, 0.04, 0.07);
        const double at = scene_rng_range(&r, 0.025, 0.04), al = sd * scene_rng_range(&r, 0.75, 0.95);
        for (int side = -1; side <= 1 && !st; side += 2) {
            const double y = side * (0.5 * sw - 0.5 * aw);
            const double c[3] = {0.5 * sd - 0.5 * al, y, sh + ah}, h[3] = {0.5 * al, 0.5 * aw, 0.5 * at};
            st = graf_scene_add_box(s, c, NULL, h, arm_c);
            const double xf = 0.5 * sd - 0.6 * aw;
            const double p[3] = {xf, y, sh + ah - 0.5 * at}, q[3] = {xf, y, sh};
            if (!st) st = rod(s, cyl_legs, p, q, 0.8 * aw, arm_c);
        }
    }
    if (st) s->count = before;
    return st;
}
