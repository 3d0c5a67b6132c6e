/* rotate_demo.c — link libgraf_cl from a C application: load a generator
 * checkpoint, turn the camera once around one latent code, write the
 * views as an animated GIF.
 *
 *   cc rotate_demo.c $(pkg-config --cflags --libs graf_cl) -lm -o rotate_demo
 *   ./rotate_demo model.safetensors turn.gif [size] [frames] [fov] [radius] [near] [far] [seed]
 *
 * Defaults are GRAF's carla camera: 64 pixels, 40 frames, fov 30°,
 * radius 10, near 7.5, far 12.5, the camera 30° above the horizon.
 * (graf-cl sample does the same from a training run's own config.)
 */
#include <graf_cl.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#define FAIL(...) do { snprintf(err, sizeof err, __VA_ARGS__); goto report; } while (0)

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: %s model.safetensors out.gif [size] [frames] [fov] [radius] [near] [far] [seed]\n",
                argv[0]);
        return 2;
    }
    size_t size = argc > 3 ? (size_t)atoi(argv[3]) : 64, frames = argc > 4 ? (size_t)atoi(argv[4]) : 40;
    double fov = argc > 5 ? atof(argv[5]) : 30, radius = argc > 6 ? atof(argv[6]) : 10;
    double near = argc > 7 ? atof(argv[7]) : 7.5, far = argc > 8 ? atof(argv[8]) : 12.5;
    uint64_t seed = argc > 9 ? (uint64_t)atoll(argv[9]) : 1;
    if (size < 1 || size > 1024 || frames < 1 || frames > 1000) {
        fprintf(stderr, "rotate_demo: size must be 1..1024 and frames 1..1000\n");
        return 2;
    }
    char err[600] = "";
    graf_safetensors *st = NULL;
    graf_context *ctx = NULL;
    graf_generator *g = NULL;
    cl_mem z_mem = NULL, angle_mem = NULL, pose_mem = NULL;
    float *z = NULL, *angles = NULL, *c2w = NULL, *rgb = NULL;
    unsigned char *gif = NULL;
    int rc = 1;

    /* 1. The network: its shape from the tensors, the averaged copy if there is one. */
    if (graf_safetensors_load(argv[1], &st, err, sizeof err)) goto report;
    const char *prefix = graf_safetensors_find(st, "generator_test.pts_linears.0.weight") ? "generator_test" : "generator";
    graf_generator_config cfg = graf_generator_config_default();
    if (graf_generator_config_from_checkpoint(st, prefix, &cfg, err, sizeof err)) goto report;
    cfg.near = near;
    cfg.far = far;
    if (graf_generator_config_validate(&cfg, err, sizeof err)) goto report;
    if (graf_context_create_default(NULL, &ctx)) FAIL("no OpenCL device");
    if (graf_generator_create(ctx, &cfg, &g)) FAIL("%s", graf_context_last_error(ctx));
    if (graf_generator_load(g, st, prefix, err, sizeof err)) goto report;

    /* 2. One latent code z ~ N(0, 1) from the counter-based RNG, and one pose
     *    per frame (GRAF's look-at) computed on the device. */
    cl_context cl = graf_context_cl_context(ctx);
    cl_command_queue q = graf_context_queue(ctx);
    cl_int e1, e2, e3;
    z_mem = clCreateBuffer(cl, CL_MEM_READ_WRITE, cfg.z_dim * sizeof(float), NULL, &e1);
    angle_mem = clCreateBuffer(cl, CL_MEM_READ_WRITE, 3 * frames * sizeof(float), NULL, &e2);
    pose_mem = clCreateBuffer(cl, CL_MEM_READ_WRITE, 12 * frames * sizeof(float), NULL, &e3);
    z = malloc(cfg.z_dim * sizeof *z);
    angles = malloc(3 * frames * sizeof *angles);
    c2w = malloc(12 * frames * sizeof *c2w);
    rgb = malloc(size * size * 3 * sizeof *rgb);
    gif = malloc(frames * size * size * 3);
    if (e1 || e2 || e3 || !z || !angles || !c2w || !rgb || !gif) FAIL("out of memory");
    graf_tensor tz = graf_tensor_1d(z_mem, 0, GRAF_DTYPE_FLOAT32, cfg.z_dim);
    if (graf_rng_normal(ctx, seed, 0, 0, &tz, NULL)) FAIL("%s", graf_context_last_error(ctx));
    for (size_t f = 0; f < frames; ++f) {
        angles[f] = (float)(0.1 + 360.0 * (double)f / (double)frames); /* azimuth, degrees */
        angles[frames + f] = 60.0f;                                     /* polar angle from +z */
        angles[2 * frames + f] = (float)radius;
    }
    if (clEnqueueWriteBuffer(q, angle_mem, CL_TRUE, 0, 3 * frames * sizeof(float), angles, 0, NULL, NULL))
        FAIL("writing to the device failed");
    graf_tensor az = graf_tensor_1d(angle_mem, 0, GRAF_DTYPE_FLOAT32, frames);
    graf_tensor polar = graf_tensor_1d(angle_mem, frames * sizeof(float), GRAF_DTYPE_FLOAT32, frames);
    graf_tensor r = graf_tensor_1d(angle_mem, 2 * frames * sizeof(float), GRAF_DTYPE_FLOAT32, frames);
    graf_tensor poses = {pose_mem, 0, GRAF_DTYPE_FLOAT32, 3, {frames, 3, 4}, {0}};
    if (graf_poses_from_angles(ctx, &az, &polar, &r, &poses, NULL)) FAIL("%s", graf_context_last_error(ctx));
    if (clEnqueueReadBuffer(q, z_mem, CL_TRUE, 0, cfg.z_dim * sizeof(float), z, 0, NULL, NULL) ||
        clEnqueueReadBuffer(q, pose_mem, CL_TRUE, 0, 12 * frames * sizeof(float), c2w, 0, NULL, NULL))
        FAIL("reading from the device failed");

    /* 3. Render each frame (host arrays in and out) and write the GIF. */
    double focal = (double)size / 2.0 / tan(fov * 3.14159265358979 / 360.0);
    for (size_t f = 0; f < frames; ++f) {
        if (graf_generator_render(g, z, c2w + 12 * f, 1, size, focal, rgb, NULL, NULL))
            FAIL("rendering failed: %s", graf_context_last_error(ctx));
        for (size_t i = 0; i < size * size * 3; ++i) {
            float v = rgb[i] < 0 ? 0 : rgb[i] > 1 ? 1 : rgb[i];
            gif[f * size * size * 3 + i] = (unsigned char)lrintf(v * 255);
        }
    }
    if (graf_image_write_gif(argv[2], (int)size, (int)size, 3, gif, frames, 20, err, sizeof err)) goto report;
    printf("wrote %s (%zu frames of %zux%zu, %s)\n", argv[2], frames, size, size, prefix);
    rc = 0;
report:
    if (rc) fprintf(stderr, "rotate_demo: %s\n", err);
    if (z_mem) clReleaseMemObject(z_mem);
    if (angle_mem) clReleaseMemObject(angle_mem);
    if (pose_mem) clReleaseMemObject(pose_mem);
    free(z);
    free(angles);
    free(c2w);
    free(rgb);
    free(gif);
    graf_generator_release(g);
    graf_context_release(ctx);
    graf_safetensors_free(st);
    return rc;
}
