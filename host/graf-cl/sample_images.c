/* sample_images.c — GRAF's test grid and sweeps (sample_images.h). */
#include "sample_images.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const double PI = 3.14159265358979323846;

static int failf(char *err, size_t err_len, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static int failf(char *err, size_t err_len, const char *fmt, ...)
{
    if (err && err_len) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err, err_len, fmt, ap);
        va_end(ap);
    }
    return 1;
}

/* ----------------------------------------------------------------- camera */

sample_camera sample_camera_from_train_config(const graf_train_config *cfg)
{
    sample_camera cam;
    cam.fov = cfg->fov;
    cam.poses = cfg->poses;
    cam.near = cfg->generator.near;
    cam.far = cfg->generator.far;
    return cam;
}

double sample_focal(const sample_camera *cam, size_t size)
{
    return (double)size / 2.0 / tan(cam->fov * PI / 360.0);
}

int sample_camera_check(const sample_camera *cam, char *err, size_t err_len)
{
    const graf_pose_ranges *r = &cam->poses;
    if (!(cam->fov > 0 && cam->fov < 180)) return failf(err, err_len, "fov must be in (0, 180) degrees, got %g", cam->fov);
    if (!(cam->near > 0 && cam->far > cam->near)) return failf(err, err_len, "need 0 < near < far, got %g and %g", cam->near, cam->far);
    if (!(isfinite(r->umin) && isfinite(r->umax) && r->umin <= r->umax))
        return failf(err, err_len, "need umin <= umax, got %g and %g", r->umin, r->umax);
    if (!(r->vmin >= 0 && r->vmin <= r->vmax && r->vmax <= 1))
        return failf(err, err_len, "need 0 <= vmin <= vmax <= 1, got %g and %g", r->vmin, r->vmax);
    if (!(r->rmin > 0 && r->rmin <= r->rmax && isfinite(r->rmax)))
        return failf(err, err_len, "need 0 < radius min <= max, got %g and %g", r->rmin, r->rmax);
    return 0;
}

/* ------------------------------------------------------- device scratch */

/* One float32 buffer on the context's device, read back after a draw. */
typedef struct scratch {
    cl_mem mem;
    size_t n;
} scratch;

static int scratch_new(graf_context *ctx, size_t n, scratch *s, char *err, size_t err_len)
{
    cl_int rc;
    s->n = n;
    s->mem = clCreateBuffer(graf_context_cl_context(ctx), CL_MEM_READ_WRITE, n * sizeof(float), NULL, &rc);
    if (rc != CL_SUCCESS) return failf(err, err_len, "cannot allocate %zu floats on the device (OpenCL error %d)", n, rc);
    return 0;
}

static void scratch_free(scratch *s)
{
    if (s->mem) clReleaseMemObject(s->mem);
    s->mem = NULL;
}

static graf_tensor tensor_of(const scratch *s, int ndim, size_t d0, size_t d1, size_t d2)
{
    graf_tensor t;
    memset(&t, 0, sizeof t);
    t.buffer = s->mem;
    t.dtype = GRAF_DTYPE_FLOAT32;
    t.ndim = ndim;
    t.shape[0] = d0;
    t.shape[1] = d1;
    t.shape[2] = d2;
    return t;
}

static int scratch_read(graf_context *ctx, const scratch *s, float *dst, char *err, size_t err_len)
{
    cl_int rc = clEnqueueReadBuffer(graf_context_queue(ctx), s->mem, CL_TRUE, 0, s->n * sizeof(float), dst, 0, NULL, NULL);
    if (rc != CL_SUCCESS) return failf(err, err_len, "reading back from the device failed (OpenCL error %d)", rc);
    return 0;
}

static int op_failed(graf_context *ctx, const char *what, char *err, size_t err_len)
{
    return failf(err, err_len, "%s failed: %s", what, graf_context_last_error(ctx));
}

/* ---------------------------------------------------------------- colours */

/* viridis (matplotlib's, CC0) at 17 evenly spaced stops, interpolated linearly. */
static const unsigned char VIRIDIS[17][3] = {
    {68, 1, 84},     {72, 24, 106},   {71, 45, 123},  {66, 64, 134},  {59, 82, 139},   {51, 99, 141},
    {44, 114, 142},  {38, 130, 142},  {33, 145, 140}, {31, 160, 136}, {40, 174, 128},  {63, 188, 115},
    {94, 201, 98},   {132, 212, 75},  {173, 220, 48}, {216, 226, 25}, {253, 231, 37},
};

static void viridis(double t, double out[3])
{
    t = t < 0 ? 0 : t > 1 ? 1 : t;
    double x = t * 16.0;
    int i = (int)x;
    if (i > 15) i = 15;
    double f = x - i;
    for (int c = 0; c < 3; ++c) out[c] = (1 - f) * VIRIDIS[i][c] + f * VIRIDIS[i + 1][c];
}

static unsigned char to_byte(double v)
{
    v = v < 0 ? 0 : v > 255 ? 255 : v;
    return (unsigned char)lrint(v);
}

void sample_rgb_to_bytes(const float *rgb, size_t n, unsigned char *out)
{
    for (size_t i = 0; i < n * 3; ++i) {
        float v = rgb[i];
        v = v < 0 ? 0 : v > 1 ? 1 : v; /* a NaN passes the clamp: it becomes 0 below */
        out[i] = isfinite(v) ? (unsigned char)lrintf(v * 255.0f) : 0;
    }
}

void sample_depth_to_bytes(const float *depth, const float *acc, size_t n, double near, double far,
                           unsigned char *out)
{
    double far_colour[3], c[3];
    viridis(0, far_colour);
    for (size_t i = 0; i < n; ++i) {
        double a = acc[i];
        a = isfinite(a) ? (a < 0 ? 0 : a > 1 ? 1 : a) : 0;
        double d = depth[i] / (acc[i] + 1e-10);
        double t = isfinite(d) ? (d - near) / (far - near) : 1;
        viridis(1 - t, c);
        for (int k = 0; k < 3; ++k) out[3 * i + k] = to_byte(a * c[k] + (1 - a) * far_colour[k]);
    }
}

/* ------------------------------------------------------------------ grid */

int sample_grid_codes(graf_context *ctx, const graf_generator_config *gcfg, const sample_camera *cam,
                      uint64_t seed, size_t shapes, size_t appearances, float *z, float *c2w, char *err,
                      size_t err_len)
{
    const size_t S = shapes, A = appearances, Z = gcfg->z_dim;
    if (S < 1 || A < 1 || S > 1024 || A > 1024)
        return failf(err, err_len, "a grid of %zu shape × %zu appearance codes: need 1 to 1024 of each", S, A);
    const size_t zs = Z - gcfg->dim_appearance;
    if (sample_camera_check(cam, err, err_len)) return 1;
    scratch shape_draw = {0}, app_draw = {0}, uniforms = {0}, poses = {0};
    float *host = malloc((S + A) * Z * sizeof *host);
    int rc = !host ? failf(err, err_len, "out of host memory") : 0;
    if (!rc) rc = scratch_new(ctx, S * Z, &shape_draw, err, err_len);
    if (!rc) rc = scratch_new(ctx, A * Z, &app_draw, err, err_len);
    if (!rc) rc = scratch_new(ctx, S * 3, &uniforms, err, err_len);
    if (!rc) rc = scratch_new(ctx, S * 12, &poses, err, err_len);
    graf_tensor ts = tensor_of(&shape_draw, 2, S, Z, 0), ta = tensor_of(&app_draw, 2, A, Z, 0);
    graf_tensor tu = tensor_of(&uniforms, 2, S, 3, 0), tp = tensor_of(&poses, 3, S, 3, 4);
    if (!rc && graf_rng_normal(ctx, seed, SAMPLE_STREAM_SHAPE, 0, &ts, NULL)) rc = op_failed(ctx, "drawing shape codes", err, err_len);
    if (!rc && graf_rng_normal(ctx, seed, SAMPLE_STREAM_APPEARANCE, 0, &ta, NULL))
        rc = op_failed(ctx, "drawing appearance codes", err, err_len);
    if (!rc && graf_poses_sample(ctx, seed, SAMPLE_STREAM_POSE, 0, &cam->poses, &tu, &tp, NULL))
        rc = op_failed(ctx, "drawing poses", err, err_len);
    if (!rc) rc = scratch_read(ctx, &shape_draw, host, err, err_len);
    if (!rc) rc = scratch_read(ctx, &app_draw, host + S * Z, err, err_len);
    float *pose_rows = NULL;
    if (!rc && !(pose_rows = malloc(S * 12 * sizeof *pose_rows))) rc = failf(err, err_len, "out of host memory");
    if (!rc) rc = scratch_read(ctx, &poses, pose_rows, err, err_len);
    for (size_t s = 0; !rc && s < S; ++s)
        for (size_t a = 0; a < A; ++a) {
            float *cell = z + (s * A + a) * Z;
            memcpy(cell, host + s * Z, zs * sizeof *cell);
            memcpy(cell + zs, host + (S + a) * Z + zs, (Z - zs) * sizeof *cell);
            memcpy(c2w + (s * A + a) * 12, pose_rows + s * 12, 12 * sizeof *c2w);
        }
    free(pose_rows);
    free(host);
    scratch_free(&shape_draw);
    scratch_free(&app_draw);
    scratch_free(&uniforms);
    scratch_free(&poses);
    return rc;
}

/* A width×height canvas of 3-byte pixels, black. */
static unsigned char *canvas_new(size_t width, size_t height)
{
    return calloc(width * height * 3, 1);
}

/* Copies a size×size tile to (x0, y0) of a canvas `width` pixels wide. */
static void canvas_put(unsigned char *canvas, size_t width, size_t x0, size_t y0, const unsigned char *tile,
                       size_t size)
{
    for (size_t y = 0; y < size; ++y) memcpy(canvas + ((y0 + y) * width + x0) * 3, tile + y * size * 3, size * 3);
}

/* Renders B views into rgb/depth bytes [B, size, size, 3]. */
static int render_bytes(graf_context *ctx, graf_generator *g, const sample_camera *cam, const float *z,
                        const float *c2w, size_t B, size_t size, unsigned char *rgb_bytes,
                        unsigned char *depth_bytes, char *err, size_t err_len)
{
    size_t n = B * size * size;
    float *rgb = malloc(n * 3 * sizeof *rgb), *depth = malloc(n * sizeof *depth), *acc = malloc(n * sizeof *acc);
    int rc = 0;
    if (!rgb || !depth || !acc) rc = failf(err, err_len, "out of host memory for %zu pixels", n);
    else if (graf_generator_render(g, z, c2w, B, size, sample_focal(cam, size), rgb, depth, acc))
        rc = op_failed(ctx, "rendering", err, err_len);
    if (!rc) {
        sample_rgb_to_bytes(rgb, n, rgb_bytes);
        sample_depth_to_bytes(depth, acc, n, cam->near, cam->far, depth_bytes);
    }
    free(rgb);
    free(depth);
    free(acc);
    return rc;
}

int sample_write_grid(graf_context *ctx, graf_generator *g, const sample_camera *cam, size_t size,
                      uint64_t seed, size_t shapes, size_t appearances, const char *rgb_path,
                      const char *depth_path, char *err, size_t err_len)
{
    const size_t S = shapes, A = appearances, P = SAMPLE_GRID_PAD;
    if (S < 1 || A < 1 || S > 1024 || A > 1024)
        return failf(err, err_len, "a grid of %zu shape × %zu appearance codes: need 1 to 1024 of each", S, A);
    const graf_generator_config *gcfg = graf_generator_get_config(g);
    const size_t Z = gcfg->z_dim;
    if (size < 1 || size > 4096) return failf(err, err_len, "grid cells of %zu pixels: need 1 to 4096", size);
    const size_t width = P + A * (size + P), height = P + S * (size + P);
    float *z = malloc(S * A * Z * sizeof *z), *c2w = malloc(S * A * 12 * sizeof *c2w);
    unsigned char *rgb_canvas = canvas_new(width, height), *depth_canvas = canvas_new(width, height);
    unsigned char *rgb_row = malloc(A * size * size * 3), *depth_row = malloc(A * size * size * 3);
    int rc = 0;
    if (!z || !c2w || !rgb_canvas || !depth_canvas || !rgb_row || !depth_row)
        rc = failf(err, err_len, "out of host memory for a %zux%zu grid", width, height);
    if (!rc) rc = sample_grid_codes(ctx, gcfg, cam, seed, S, A, z, c2w, err, err_len);
    for (size_t s = 0; !rc && s < S; ++s) { /* one row (shape code) per render */
        rc = render_bytes(ctx, g, cam, z + s * A * Z, c2w + s * A * 12, A, size, rgb_row, depth_row, err, err_len);
        for (size_t a = 0; !rc && a < A; ++a) {
            size_t x0 = P + a * (size + P), y0 = P + s * (size + P);
            canvas_put(rgb_canvas, width, x0, y0, rgb_row + a * size * size * 3, size);
            canvas_put(depth_canvas, width, x0, y0, depth_row + a * size * size * 3, size);
        }
    }
    if (!rc && rgb_path && graf_image_write(rgb_path, (int)width, (int)height, 3, rgb_canvas, err, err_len)) rc = 1;
    if (!rc && depth_path && graf_image_write(depth_path, (int)width, (int)height, 3, depth_canvas, err, err_len)) rc = 1;
    free(z);
    free(c2w);
    free(rgb_canvas);
    free(depth_canvas);
    free(rgb_row);
    free(depth_row);
    return rc;
}

/* ----------------------------------------------------------------- sweeps */

/* GRAF's polar angle of v in degrees: arccos(1 − 2v). */
static double polar_deg(double v)
{
    return acos(1 - 2 * v) * 180.0 / PI;
}

static void sweep_range(const sample_camera *cam, sample_sweep kind, double *lo, double *hi)
{
    if (kind == SAMPLE_SWEEP_AZIMUTH) {
        *lo = 360.0 * cam->poses.umin;
        *hi = 360.0 * cam->poses.umax;
    } else {
        *lo = polar_deg(cam->poses.vmin);
        *hi = polar_deg(cam->poses.vmax);
    }
}

size_t sample_sweep_default_frames(const sample_camera *cam, sample_sweep kind)
{
    double lo, hi;
    sweep_range(cam, kind, &lo, &hi);
    double range = floor(hi - lo);
    size_t frames = range >= 20 ? 20 : range >= 1 ? (size_t)range : 1;
    return frames;
}

int sample_sweep_poses(graf_context *ctx, const sample_camera *cam, sample_sweep kind, size_t frames,
                       float *c2w, char *err, size_t err_len)
{
    if (sample_camera_check(cam, err, err_len)) return 1;
    if (frames < 1) return failf(err, err_len, "a sweep needs at least one frame");
    double lo, hi, az_lo, az_hi, po_lo, po_hi;
    sweep_range(cam, kind, &lo, &hi);
    sweep_range(cam, SAMPLE_SWEEP_AZIMUTH, &az_lo, &az_hi);
    sweep_range(cam, SAMPLE_SWEEP_ELEVATION, &po_lo, &po_hi);
    float *angles = malloc(frames * 3 * sizeof *angles);
    if (!angles) return failf(err, err_len, "out of host memory");
    for (size_t f = 0; f < frames; ++f) { /* numpy.linspace(lo, hi, frames + 1)[:-1], at least 0.1° */
        double swept = fmax(0.1, lo + (hi - lo) * (double)f / (double)frames);
        double az = kind == SAMPLE_SWEEP_AZIMUTH ? swept : fmax(0.1, 0.5 * (az_lo + az_hi));
        double po = kind == SAMPLE_SWEEP_ELEVATION ? swept : fmax(0.1, 0.5 * (po_lo + po_hi));
        angles[f] = (float)az;
        angles[frames + f] = (float)po;
        angles[2 * frames + f] = (float)cam->poses.rmax;
    }
    scratch in = {0}, out = {0};
    int rc = scratch_new(ctx, frames * 3, &in, err, err_len);
    if (!rc) rc = scratch_new(ctx, frames * 12, &out, err, err_len);
    if (!rc && clEnqueueWriteBuffer(graf_context_queue(ctx), in.mem, CL_TRUE, 0, frames * 3 * sizeof(float), angles,
                                    0, NULL, NULL) != CL_SUCCESS)
        rc = failf(err, err_len, "writing the sweep's angles to the device failed");
    if (!rc) {
        graf_tensor az = tensor_of(&in, 1, frames, 0, 0), po = az, radius = az, t = tensor_of(&out, 3, frames, 3, 4);
        po.offset = frames * sizeof(float);
        radius.offset = 2 * frames * sizeof(float);
        if (graf_poses_from_angles(ctx, &az, &po, &radius, &t, NULL)) rc = op_failed(ctx, "sweep poses", err, err_len);
    }
    if (!rc) rc = scratch_read(ctx, &out, c2w, err, err_len);
    scratch_free(&in);
    scratch_free(&out);
    free(angles);
    return rc;
}

int sample_write_sweep(graf_context *ctx, graf_generator *g, const sample_camera *cam, size_t size,
                       uint64_t seed, sample_sweep kind, size_t frames, const char *rgb_path,
                       const char *depth_path, char *err, size_t err_len)
{
    const size_t C = SAMPLE_SWEEP_CODES;
    const graf_generator_config *gcfg = graf_generator_get_config(g);
    const size_t Z = gcfg->z_dim;
    if (size < 1 || size > 4096) return failf(err, err_len, "sweep frames of %zu pixels: need 1 to 4096", size);
    if (frames == 0) frames = sample_sweep_default_frames(cam, kind);
    if (frames > 10000) return failf(err, err_len, "%zu frames: at most 10000", frames);
    const size_t frame_bytes = C * size * size * 3, width = C * size;
    float *z = malloc(C * Z * sizeof *z), *grid_c2w = malloc(C * 12 * sizeof *grid_c2w);
    float *poses = malloc(frames * 12 * sizeof *poses), *c2w = malloc(C * 12 * sizeof *c2w);
    unsigned char *rgb = malloc(frames * frame_bytes), *depth = malloc(frames * frame_bytes);
    unsigned char *rgb_tiles = malloc(frame_bytes), *depth_tiles = malloc(frame_bytes);
    int rc = 0;
    if (!grid_c2w || !z || !poses || !c2w || !rgb || !depth || !rgb_tiles || !depth_tiles)
        rc = failf(err, err_len, "out of host memory for %zu frames of %zux%zu", frames, width, size);
    /* the grid's cells (c, 0): rows 0 … C−1 of any grid, appearance 0 */
    if (!rc) rc = sample_grid_codes(ctx, gcfg, cam, seed, C, 1, z, grid_c2w, err, err_len);
    if (!rc) rc = sample_sweep_poses(ctx, cam, kind, frames, poses, err, err_len);
    for (size_t f = 0; !rc && f < frames; ++f) {
        for (size_t c = 0; c < C; ++c) memcpy(c2w + c * 12, poses + f * 12, 12 * sizeof *c2w);
        rc = render_bytes(ctx, g, cam, z, c2w, C, size, rgb_tiles, depth_tiles, err, err_len);
        for (size_t c = 0; !rc && c < C; ++c) {
            canvas_put(rgb + f * frame_bytes, width, c * size, 0, rgb_tiles + c * size * size * 3, size);
            canvas_put(depth + f * frame_bytes, width, c * size, 0, depth_tiles + c * size * size * 3, size);
        }
    }
    double fps = floor((double)frames / 2.0);
    fps = fps < 1 ? 1 : fps > 25 ? 25 : fps;
    if (!rc && rgb_path && graf_image_write_gif(rgb_path, (int)width, (int)size, 3, rgb, frames, fps, err, err_len)) rc = 1;
    if (!rc && depth_path && graf_image_write_gif(depth_path, (int)width, (int)size, 3, depth, frames, fps, err, err_len))
        rc = 1;
    free(grid_c2w);
    free(z);
    free(poses);
    free(c2w);
    free(rgb);
    free(depth);
    free(rgb_tiles);
    free(depth_tiles);
    return rc;
}
