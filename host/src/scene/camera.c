/* camera.c — GRAF's camera conventions (reference/graf.md §2.1–2.2) and the
 * renderer's camera records. */
#include "scene_internal.h"

#include <math.h>
#include <string.h>

static double guarded_norm(const double v[3])
{
    return fmax(sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]), 1e-5);
}

static void cross(const double a[3], const double b[3], double out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

void graf_camera_look_at(const double eye[3], const double target[3], graf_camera *cam)
{
    static const double up[3] = {0.0, 0.0, 1.0};
    double z[3] = {eye[0] - target[0], eye[1] - target[1], eye[2] - target[2]}, x[3], y[3];
    double n = guarded_norm(z);
    for (int k = 0; k < 3; ++k) z[k] /= n;
    cross(up, z, x);
    n = guarded_norm(x);
    for (int k = 0; k < 3; ++k) x[k] /= n;
    cross(z, x, y);
    n = guarded_norm(y);
    for (int k = 0; k < 3; ++k) y[k] /= n;
    for (int k = 0; k < 3; ++k) {
        cam->c2w[4 * k + 0] = x[k];
        cam->c2w[4 * k + 1] = y[k];
        cam->c2w[4 * k + 2] = z[k];
        cam->c2w[4 * k + 3] = eye[k];
    }
}

void graf_camera_graf_pose(double u, double v, double radius, graf_camera *cam)
{
    const double theta = 2.0 * GRAF_PI * u, phi = acos(1.0 - 2.0 * v);
    const double eye[3] = {radius * sin(phi) * cos(theta), radius * sin(phi) * sin(theta),
                           radius * cos(phi)};
    static const double origin[3] = {0, 0, 0};
    graf_camera_look_at(eye, origin, cam);
}

void graf_camera_pack(const graf_camera *cam, const graf_render_settings *rs,
                      double out[GRAF_SCENE_CAMERA_STRIDE])
{
    memset(out, 0, GRAF_SCENE_CAMERA_STRIDE * sizeof *out);
    memcpy(out, cam->c2w, 12 * sizeof *out);
    out[12] = cam->focal;
    out[13] = cam->cx;
    out[14] = cam->cy;
    out[15] = cam->orthographic ? 1.0 : 0.0;
    double l[3];
    if (rs->light_in_camera) {
        const double *m = cam->c2w; /* world = R·l: R's columns are the camera axes */
        for (int k = 0; k < 3; ++k)
            l[k] = m[4 * k] * rs->light[0] + m[4 * k + 1] * rs->light[1] + m[4 * k + 2] * rs->light[2];
    } else {
        memcpy(l, rs->light, sizeof l);
    }
    double n = sqrt(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    for (int k = 0; k < 3; ++k) out[16 + k] = n > 0 ? l[k] / n : 0.0;
}
