/* render_demo.c — link libgraf_cl from a C application: load a generator
 * checkpoint, render one view of one latent code, write a PNG.
 *
 *   cc render_demo.c $(pkg-config --cflags --libs graf_cl) -o render_demo
 *   ./render_demo model.safetensors out.png [size] [azimuth_deg] [seed]
 */
#include <graf_cl.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

/* GRAF's look-at (graf.md §2.2): camera on the sphere, looking at the origin, +z up. */
static void camera_pose(double azimuth_deg, double polar_deg, double radius, float c2w[12])
{
    double th = azimuth_deg * 3.14159265358979 / 180, ph = polar_deg * 3.14159265358979 / 180;
    double eye[3] = {sin(ph) * cos(th) * radius, sin(ph) * sin(th) * radius, cos(ph) * radius};
    double z[3] = {eye[0] / radius, eye[1] / radius, eye[2] / radius};
    double x[3] = {-z[1], z[0], 0}; /* up × z with up = (0, 0, 1) */
    double nx = sqrt(x[0] * x[0] + x[1] * x[1]);
    x[0] /= nx, x[1] /= nx;
    double y[3] = {z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]};
    for (int r = 0; r < 3; ++r) {
        c2w[4 * r + 0] = (float)x[r];
        c2w[4 * r + 1] = (float)y[r];
        c2w[4 * r + 2] = (float)z[r];
        c2w[4 * r + 3] = (float)eye[r];
    }
}

int main(int argc, char **argv)
{
    if (argc < 3) {
        fprintf(stderr, "usage: %s model.safetensors out.png [size] [azimuth_deg] [seed]\n", argv[0]);
        return 2;
    }
    size_t size = argc > 3 ? (size_t)atoi(argv[3]) : 64;
    double azimuth = argc > 4 ? atof(argv[4]) : 30.0;
    unsigned seed = argc > 5 ? (unsigned)atoi(argv[5]) : 1;
    char err[512];
    graf_safetensors *st = NULL;
    if (graf_safetensors_load(argv[1], &st, err, sizeof err)) {
        fprintf(stderr, "%s\n", err);
        return 1;
    }
    const char *prefix = graf_safetensors_find(st, "generator_test.pts_linears.0.weight") ? "generator_test" : "generator";
    graf_generator_config cfg = graf_generator_config_default();
    graf_context *ctx = NULL;
    graf_generator *g = NULL;
    float *z = NULL, *rgb = NULL;
    unsigned char *px = NULL;
    int rc = 1;
    if (graf_generator_config_from_checkpoint(st, prefix, &cfg, err, sizeof err)) goto report;
    if (graf_context_create_default(NULL, &ctx) || graf_generator_create(ctx, &cfg, &g)) {
        snprintf(err, sizeof err, "%s", ctx ? graf_context_last_error(ctx) : "no OpenCL device");
        goto report;
    }
    if (graf_generator_load(g, st, prefix, err, sizeof err)) goto report;

    z = malloc(cfg.z_dim * sizeof *z);
    rgb = malloc(size * size * 3 * sizeof *rgb);
    px = malloc(size * size * 3);
    if (!z || !rgb || !px) goto report;
    srand(seed);
    for (unsigned i = 0; i < cfg.z_dim; i += 2) { /* N(0, 1) by Box–Muller */
        double u1 = (rand() + 1.0) / (RAND_MAX + 2.0), u2 = rand() / (RAND_MAX + 1.0);
        z[i] = (float)(sqrt(-2 * log(u1)) * cos(2 * 3.14159265358979 * u2));
        if (i + 1 < cfg.z_dim) z[i + 1] = (float)(sqrt(-2 * log(u1)) * sin(2 * 3.14159265358979 * u2));
    }
    float c2w[12];
    camera_pose(azimuth, 60.0, 10.0, c2w);
    double focal = size / 2.0 / tan(30.0 * 3.14159265358979 / 360.0); /* fov 30° */
    if (graf_generator_render(g, z, c2w, 1, size, focal, rgb, NULL, NULL)) {
        snprintf(err, sizeof err, "%s", graf_context_last_error(ctx));
        goto report;
    }
    for (size_t i = 0; i < size * size * 3; ++i) {
        float v = rgb[i] < 0 ? 0 : rgb[i] > 1 ? 1 : rgb[i];
        px[i] = (unsigned char)lrintf(v * 255);
    }
    if (graf_image_write(argv[2], (int)size, (int)size, 3, px, err, sizeof err)) goto report;
    printf("wrote %s (%zux%zu, %s)\n", argv[2], size, size, prefix);
    rc = 0;
report:
    if (rc) fprintf(stderr, "render_demo: %s\n", err);
    free(z);
    free(rgb);
    free(px);
    graf_generator_release(g);
    graf_context_release(ctx);
    graf_safetensors_free(st);
    return rc;
}
