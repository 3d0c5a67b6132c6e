/* sample_images.h — the pictures `graf-cl sample` and `graf-cl train` write
 * of a generator: GRAF's test grid and its rotation/elevation sweeps.
 * Public API of libgraf_cl only.
 *
 *     sample_camera cam = sample_camera_from_train_config(&cfg);
 *     sample_write_grid(ctx, g, &cam, 64, seed, 8, 4, "grid_rgb.png", "grid_depth.png", err, n);
 *     sample_write_sweep(ctx, g, &cam, 64, seed, SAMPLE_SWEEP_AZIMUTH, 0,
 *                        "rotate_rgb.gif", "rotate_depth.gif", err, n);
 *
 * The test grid (GRAF's train.py, graf.md §5 "Logging"): S shape codes ×
 * A appearance codes (graf-cl train and sample: S = SAMPLE_GRID_SHAPES = 8,
 * GRAF's training.batch_size in all its configs; A =
 * n_test_samples_with_same_shape_code = 4), one pose per shape code. Row s,
 * column a shows z = [shape_s, appearance_a] seen from pose_s. Everything is
 * drawn from the counter-based RNG with the given seed, so a grid is the
 * same for a seed at every iteration of a run, and row s does not depend on
 * S nor column a on A:
 *   shape_s      = the first z_dim − dim_appearance entries of row s of
 *                  N(0, 1) [S, z_dim], graf_rng_normal(seed, stream 40, counter 0);
 *   appearance_a = the last dim_appearance entries of row a of
 *                  N(0, 1) [A, z_dim], graf_rng_normal(seed, stream 41, counter 0);
 *   pose_s       = row s of graf_poses_sample(seed, stream 42, counter 0),
 *                  the training pose distribution (u, v and radius ranges).
 * (GRAF draws a fresh appearance code for each of its S·A cells and tiles
 * them 8 to a row; here the A appearance codes are shared by every row, so a
 * column shows one appearance on every shape.)
 * Cells are size×size, SAMPLE_GRID_PAD black pixels between and around
 * them: cell (s, a) starts at x = PAD + a·(size + PAD), y = PAD + s·(size + PAD).
 *
 * Depth images: the expected depth of the visible surface,
 * d = depth / (acc + 1e−10) (GRAF's disparity inverted), mapped to
 * t = (d − near)/(far − near) clamped to [0, 1] and coloured with viridis,
 * near yellow, far purple; transparent pixels fade to the far colour:
 * colour = acc·viridis(1 − t) + (1 − acc)·viridis(0).
 *
 * Sweeps (GRAF's eval.py --rotation_elevation, graf.md §7): the grid's first
 * SAMPLE_SWEEP_CODES codes of column 0 (rows 0…3 with appearance 0), side
 * by side in each frame (SAMPLE_SWEEP_CODES·size × size), rendered
 * at the largest radius. Azimuth: frames at 360·u for u in [umin, umax)
 * (end excluded) at the mean polar angle; elevation: polar angles in
 * [φ(vmin), φ(vmax)) at the mean azimuth; angles at least 0.1° (GRAF's
 * get_render_poses). Default frames (frames = 0): GRAF's min(⌊range in
 * degrees⌋, 20), at least 1; fps = min(⌊frames/2⌋, 25), at least 1.
 *
 * Every function returns 0, or non-zero with a one-line message in err
 * naming the file or the problem. Rendering is graf_generator_render
 * (deterministic: no jitter, no noise), one frame or grid row at a time.
 */
#ifndef GRAF_CL_SAMPLE_IMAGES_H
#define GRAF_CL_SAMPLE_IMAGES_H

#include "graf_cl.h"

#define SAMPLE_GRID_SHAPES 8
#define SAMPLE_GRID_APPEARANCES 4
#define SAMPLE_GRID_PAD 2
#define SAMPLE_SWEEP_CODES 4

#define SAMPLE_STREAM_SHAPE 40
#define SAMPLE_STREAM_APPEARANCE 41
#define SAMPLE_STREAM_POSE 42

/* How the generator is looked at. */
typedef struct sample_camera {
    double fov;             /* degrees, full angle (data.fov) */
    graf_pose_ranges poses; /* data.umin/umax/vmin/vmax/radius */
    double near, far;       /* the depth colour map's range (data.near/far) */
} sample_camera;

sample_camera sample_camera_from_train_config(const graf_train_config *cfg);
/* GRAF's focal length in pixels at size: size/2 / tan(fov/2). */
double sample_focal(const sample_camera *cam, size_t size);
/* Range checks: fov in (0, 180), 0 < near < far, valid pose ranges. */
int sample_camera_check(const sample_camera *cam, char *err, size_t err_len);

/* The grid's codes and poses: z [S·A, z_dim] and c2w [S·A, 3, 4], cell
 * s·A + a (row-major), as above. */
int sample_grid_codes(graf_context *ctx, const graf_generator_config *gcfg, const sample_camera *cam,
                      uint64_t seed, size_t shapes, size_t appearances, float *z, float *c2w, char *err,
                      size_t err_len);

/* Renders the shapes × appearances grid with size×size cells and writes
 * rgb_path and depth_path (PNG; either may be NULL). */
int sample_write_grid(graf_context *ctx, graf_generator *g, const sample_camera *cam, size_t size,
                      uint64_t seed, size_t shapes, size_t appearances, const char *rgb_path,
                      const char *depth_path, char *err, size_t err_len);

typedef enum sample_sweep { SAMPLE_SWEEP_AZIMUTH, SAMPLE_SWEEP_ELEVATION } sample_sweep;

/* GRAF's frame count for a sweep over the camera's range. */
size_t sample_sweep_default_frames(const sample_camera *cam, sample_sweep kind);
/* c2w [frames, 3, 4] of a sweep (frames ≥ 1). */
int sample_sweep_poses(graf_context *ctx, const sample_camera *cam, sample_sweep kind, size_t frames,
                       float *c2w, char *err, size_t err_len);
/* Renders a sweep (frames = 0: GRAF's count) and writes the animated GIFs
 * rgb_path and depth_path (either may be NULL). */
int sample_write_sweep(graf_context *ctx, graf_generator *g, const sample_camera *cam, size_t size,
                       uint64_t seed, sample_sweep kind, size_t frames, const char *rgb_path,
                       const char *depth_path, char *err, size_t err_len);

/* 8-bit colours of a rendered image, for callers that tile their own:
 * rgb [n, 3] in [0, 1] → bytes; depth, acc [n] → viridis bytes [n, 3]. */
void sample_rgb_to_bytes(const float *rgb, size_t n, unsigned char *out);
void sample_depth_to_bytes(const float *depth, const float *acc, size_t n, double near, double far,
                           unsigned char *out);

#endif
