/* test_scene.c — the scene host code: scene files (defaults, unknown keys
 * and bad values naming file:line:key), OBJ parsing errors naming
 * file:line, BVH invariants and traversal equal to brute force, chairs
 * that are deterministic and distinct, GRAF's look-at, argument checks of
 * the render/intersect/dataset entry points. */
#include "check.h"

#include <dirent.h>
#include <math.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <unistd.h>

static char dir[] = "/tmp/graf_cl_scene_XXXXXX";

static const char *write_file(const char *name, const char *text)
{
    static char path[512];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    FILE *f = fopen(path, "wb");
    if (!f) {
        perror(path);
        exit(1);
    }
    fputs(text, f);
    fclose(f);
    return path;
}

/* ------------------------------------------------------------ scene files */

static int same_file(const graf_scene_file *a, const graf_scene_file *b)
{
    const graf_render_settings *x = &a->render, *y = &b->render;
    int same = x->dtype == y->dtype && x->features == y->features &&
               x->light_in_camera == y->light_in_camera && x->samples == y->samples &&
               x->intensity == y->intensity && x->ambient == y->ambient &&
               x->specular == y->specular && x->shininess == y->shininess &&
               x->shadow_strength == y->shadow_strength && x->shadow_bias == y->shadow_bias;
    for (int k = 0; k < 3; ++k)
        same = same && x->light[k] == y->light[k] && x->background[k] == y->background[k] &&
               a->mesh_colour[k] == b->mesh_colour[k];
    for (int k = 0; k < 2; ++k)
        same = same && a->graf_radius[k] == b->graf_radius[k] && a->graf_u[k] == b->graf_u[k] &&
               a->graf_v[k] == b->graf_v[k];
    return same && a->aubry_distance == b->aubry_distance && a->aubry_margin == b->aubry_margin &&
           a->graf_fov == b->graf_fov && a->graf_object_radius == b->graf_object_radius &&
           a->graf_views == b->graf_views;
}

static void expect_error(const char *text, graf_status want, const char *needle1, const char *needle2)
{
    graf_scene_file f;
    char err[512] = "";
    graf_status st = graf_scene_file_parse(text, strlen(text), "scene.yaml", &f, err, sizeof err);
    CHECK_STATUS(st, want);
    if (!strstr(err, needle1) || (needle2 && !strstr(err, needle2))) {
        fprintf(stderr, "message '%s' lacks '%s' / '%s' (for: %s)\n", err, needle1, needle2 ? needle2 : "", text);
        check_failures++;
    }
}

static void test_scene_files(void)
{
    /* the built-in default is configs/scenes/chairs.yaml */
    /* found from this file's path as compiled (relative to the build folder,
     * where meson runs tests), or from the usual working folders */
    char here[1024];
    snprintf(here, sizeof here, "%s", __FILE__);
    char *slash = strrchr(here, '/');
    if (slash) snprintf(slash, (size_t)(here + sizeof here - slash), "/../../configs/scenes/chairs.yaml");
    const char *candidates[] = {here, "../configs/scenes/chairs.yaml", "configs/scenes/chairs.yaml"};
    char err[512] = "";
    int found = 0;
    for (size_t i = 0; i < sizeof candidates / sizeof *candidates && !found; ++i) {
        if (access(candidates[i], R_OK) != 0) continue;
        found = 1;
        graf_scene_file f, d = graf_scene_file_default();
        CHECK_STATUS(graf_scene_file_load(candidates[i], &f, err, sizeof err), GRAF_SUCCESS);
        CHECK(same_file(&f, &d));
    }
    CHECK(found);

    graf_scene_file f;
    const char *all = "shading: specular\nspecular: {strength: 0.5, shininess: 10}\nambient: 0.1\n"
                      "shadows: true\nantialias: 9\nbackground: [0, 0.5, 1]\nprecision: float64\n"
                      "light: {direction: [0, 0, 2], frame: world, intensity: 0.5}\n";
    CHECK_STATUS(graf_scene_file_parse(all, strlen(all), "all.yaml", &f, err, sizeof err), GRAF_SUCCESS);
    CHECK(f.render.features == GRAF_SCENE_EFFECTS);
    CHECK(f.render.samples == 9 && f.render.ambient == 0.1 && f.render.specular == 0.5);
    CHECK(f.render.light[2] == 1.0 && !f.render.light_in_camera && f.render.dtype == GRAF_DTYPE_FLOAT64);
    CHECK(f.render.background[1] == 0.5);
    const char *none = "aubry: {distance: 3}\n";
    CHECK_STATUS(graf_scene_file_parse(none, strlen(none), "none.yaml", &f, err, sizeof err), GRAF_SUCCESS);
    CHECK(f.render.features == 0 && f.aubry_distance == 3.0); /* flat, nothing compiled in */
    const char *off = "shadows: false\nshading: flat\n";
    CHECK_STATUS(graf_scene_file_parse(off, strlen(off), "off.yaml", &f, err, sizeof err), GRAF_SUCCESS);
    CHECK(f.render.features == 0);

    expect_error("shading: lambert\nshadowz: true\n", GRAF_ERROR_CONFIG, "scene.yaml:2", "'shadowz'");
    expect_error("light:\n  direction: [0, 0, 1]\n  colour: red\n", GRAF_ERROR_CONFIG, "scene.yaml:3", "'light.colour'");
    expect_error("shading: phong\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'shading'");
    expect_error("antialias: {samples: 0}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'antialias.samples'");
    expect_error("antialias: 2.5\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'antialias'");
    expect_error("background: [1, 1]\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'background'");
    expect_error("background: [1, 1, 2]\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'background.2'");
    expect_error("shading: lambert\nspecular: {strength: 1}\n", GRAF_ERROR_CONFIG, "scene.yaml:2", "'specular'");
    expect_error("light: {direction: [0, 0, 0]}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'light.direction'");
    expect_error("ambient: lots\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'ambient'");
    /* Issue 11: only the documented shapes (a list of 3), and no section twice. */
    expect_error("light: {direction: {0: 1, x: 5}}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'light.direction'");
    expect_error("light: {direction: {0: 1, 1: 0, 2: 0}}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'light.direction'");
    expect_error("background: {0: 1, 1: 1, 2: 1, x: 0}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'background'");
    expect_error("meshes: {colour: 0.5}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'meshes.colour'");
    expect_error("graf:\n  fov: 20\ngraf:\n  views: 3\n", GRAF_ERROR_PARSE, "scene.yaml:3", "'graf' repeats line 1");
    expect_error("aubry: {distance: 0.5}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'aubry.distance'");
    expect_error("graf: {radius: 1, object_radius: 2}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'graf.radius'");
    expect_error("graf: {v: \"0.5,0.2\"}\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "'graf.v'");
    expect_error("shadows: maybe\n", GRAF_ERROR_CONFIG, "scene.yaml:1", "shadows");
    expect_error("shading: [lambert\n", GRAF_ERROR_PARSE, "scene.yaml", NULL);
    CHECK_STATUS(graf_scene_file_load("/nonexistent/scene.yaml", &f, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent/scene.yaml") != NULL);
}

/* -------------------------------------------------------------------- OBJ */

static void expect_obj_error(const char *text, const char *needle)
{
    graf_scene *s;
    graf_scene_create(&s);
    char err[512] = "";
    const char *path = write_file("bad.obj", text);
    CHECK_STATUS(graf_scene_load_obj(s, path, (double[3]){0.5, 0.5, 0.5}, err, sizeof err), GRAF_ERROR_PARSE);
    char want[600];
    snprintf(want, sizeof want, "%s%s", path, needle);
    if (!strstr(err, want)) {
        fprintf(stderr, "OBJ error '%s' lacks '%s'\n", err, want);
        check_failures++;
    }
    CHECK(graf_scene_item_count(s) == 0); /* all or nothing */
    graf_scene_free(s);
}

static void test_obj(void)
{
    const double grey[3] = {0.5, 0.5, 0.5};
    const char *cube =
        "# a unit cube with every face record form\nmtllib cube.mtl\no cube\n"
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 0 0 1\nv 1 0 1\nv 1 1 1\nv 0 1 1 1.0\n"
        "vt 0 0\nvn 0 0 1\ns off\nusemtl grey\n"
        "f 1 4 3 2\nf 5/1 6/1 7/1 8/1\nf 1//1 2//1 6//1 5//1\nf 2/1/1 3/1/1 7/1/1 6/1/1\n"
        "f -5 -1 -2 -6\nf 1 5 8 4\n";
    graf_scene *s;
    graf_scene_create(&s);
    char err[512] = "";
    CHECK_STATUS(graf_scene_load_obj(s, write_file("cube.obj", cube), grey, err, sizeof err), GRAF_SUCCESS);
    CHECK(graf_scene_item_count(s) == 12);
    double lo[3], hi[3];
    CHECK_STATUS(graf_scene_bounds(s, lo, hi), GRAF_SUCCESS);
    CHECK(lo[0] == 0 && lo[2] == 0 && hi[0] == 1 && hi[1] == 1 && hi[2] == 1);
    CHECK_STATUS(graf_scene_normalise(s, 2.0), GRAF_SUCCESS);
    CHECK_STATUS(graf_scene_bounds(s, lo, hi), GRAF_SUCCESS);
    CHECK(fabs(hi[0] - 2 / sqrt(3.0)) < 1e-12 && fabs(lo[1] + 2 / sqrt(3.0)) < 1e-12);
    graf_scene_free(s);

    expect_obj_error("v 0 0 0\nv 1 0\nf 1 2 3\n", ":2: vertex needs 3 coordinates");
    expect_obj_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n", ":4: vertex index 4 out of range");
    expect_obj_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n", ":4: vertex index 0 out of range");
    expect_obj_error("v 0 0 zero\n", ":1: vertex coordinate 'zero'");
    expect_obj_error("v 0 0 nan\n", ":1: vertex coordinate 'nan'");
    expect_obj_error("v 0 0 0\nv 1 0 0\nf 1 2\n", ":3: face needs at least 3 vertices");
    expect_obj_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 x3\n", ":4: face vertex 'x3'");
    expect_obj_error("v 0 0 0\nfoo 1 2\n", ":2: unknown statement 'foo'");
    expect_obj_error("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 -4\n", ":5: vertex index -4 out of range");
    expect_obj_error("# only vertices\nv 0 0 0\n", ": no faces");
    graf_scene_create(&s);
    CHECK_STATUS(graf_scene_load_obj(s, "/nonexistent.obj", grey, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent.obj") != NULL);
    graf_scene_free(s);
}

/* -------------------------------------------------------------------- BVH */

static double urand(unsigned *state)
{
    *state = *state * 1103515245u + 12345u;
    return ((*state >> 8) & 0xFFFFFF) / (double)0x1000000;
}

static void random_scene(graf_scene *s, unsigned seed, int n)
{
    const double rgb[3] = {0.2, 0.4, 0.6};
    for (int i = 0; i < n; ++i) {
        double c[3] = {urand(&seed) * 6 - 3, urand(&seed) * 6 - 3, urand(&seed) * 6 - 3};
        double axes[9] = {urand(&seed) - 0.5, urand(&seed) - 0.5, urand(&seed) - 0.5,
                          urand(&seed) - 0.5, urand(&seed) - 0.5, urand(&seed) - 0.5, 0, 0, 0};
        double h[3] = {0.05 + 0.4 * urand(&seed), 0.05 + 0.4 * urand(&seed), 0.05 + 0.4 * urand(&seed)};
        if (i % 3 == 0) graf_scene_add_box(s, c, axes, h, rgb);
        else if (i % 3 == 1) graf_scene_add_cylinder(s, c, axes, h[0], h[1], rgb);
        else {
            double v[9];
            for (int k = 0; k < 9; ++k) v[k] = c[k % 3] + urand(&seed) - 0.5;
            graf_scene_add_triangle(s, v, rgb);
        }
    }
}

/* Exact bounds of an item, derived independently of host/src/scene. */
static void item_bounds(const double *it, double lo[3], double hi[3])
{
    for (int k = 0; k < 3; ++k) {
        if (it[0] == GRAF_SCENE_TRIANGLE) {
            lo[k] = fmin(it[1 + k], fmin(it[4 + k], it[7 + k]));
            hi[k] = fmax(it[1 + k], fmax(it[4 + k], it[7 + k]));
            continue;
        }
        double e = 0; /* box: Σ |axis_j[k]|·h_j; cylinder: |a_k|·hh + r·√(1 − a_k²) */
        if (it[0] == GRAF_SCENE_BOX)
            for (int j = 0; j < 3; ++j) e += fabs(it[4 + 3 * j + k]) * it[13 + j];
        else
            e = fabs(it[10 + k]) * it[15] + it[13] * sqrt(fmax(0, 1 - it[10 + k] * it[10 + k]));
        lo[k] = it[1 + k] - e;
        hi[k] = it[1 + k] + e;
    }
}

static void check_bvh(const graf_scene *s, const graf_bvh *b, unsigned leaf)
{
    char *seen = calloc(b->n_items, 1);
    int ok = b->n_items == graf_scene_item_count(s) && b->depth <= GRAF_SCENE_MAX_DEPTH;
    for (size_t n = 0; n < b->n_nodes && ok; ++n) {
        const double *nb = b->nodes + 6 * n;
        int32_t a = b->links[2 * n], c = b->links[2 * n + 1];
        if (c > 0) { /* leaf: items inside its box, each exactly once, unchanged */
            ok = a >= 0 && (size_t)(a + c) <= b->n_items && (unsigned)c <= leaf;
            for (int32_t i = a; ok && i < a + c; ++i) {
                const double *it = b->items + GRAF_SCENE_ITEM_STRIDE * i;
                size_t id = (size_t)it[19];
                ok = id < b->n_items && !seen[id] &&
                     memcmp(it, graf_scene_item(s, id), GRAF_SCENE_ITEM_STRIDE * sizeof *it) == 0;
                if (ok) seen[id] = 1;
                double lo[3], hi[3];
                item_bounds(it, lo, hi);
                for (int k = 0; k < 3 && ok; ++k) ok = lo[k] >= nb[k] && hi[k] <= nb[3 + k];
            }
        } else { /* interior: split axis code, left child next, children inside */
            ok = c >= -3 && a > (int32_t)n + 1 && (size_t)a < b->n_nodes;
            for (int k = 0; k < 3 && ok; ++k)
                ok = b->nodes[6 * (n + 1) + k] >= nb[k] && b->nodes[6 * (n + 1) + 3 + k] <= nb[3 + k] &&
                     b->nodes[6 * a + k] >= nb[k] && b->nodes[6 * a + 3 + k] <= nb[3 + k];
        }
    }
    for (size_t i = 0; i < b->n_items; ++i) ok = ok && seen[i];
    CHECK(ok);
    free(seen);
}

static void test_bvh(void)
{
    graf_scene *s;
    graf_scene_create(&s);
    random_scene(s, 11, 3000);
    char err[256];
    for (unsigned leaf = 1; leaf <= 8; leaf *= 2) {
        graf_bvh b;
        CHECK_STATUS(graf_bvh_build(s, leaf, &b, err, sizeof err), GRAF_SUCCESS);
        CHECK(b.depth > 5 && b.depth <= GRAF_SCENE_MAX_DEPTH);
        check_bvh(s, &b, leaf);
        graf_bvh_free(&b);
    }
    graf_bvh b;
    CHECK_STATUS(graf_bvh_build(s, 0, &b, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "leaf_size") != NULL);
    graf_scene_free(s);

    /* identical centroids: one leaf, however many items (no endless split) */
    graf_scene_create(&s);
    const double c[3] = {0, 0, 0}, h[3] = {1, 1, 1}, rgb[3] = {1, 1, 1};
    for (int i = 0; i < 40; ++i) graf_scene_add_box(s, c, NULL, h, rgb);
    CHECK_STATUS(graf_bvh_build(s, 4, &b, err, sizeof err), GRAF_SUCCESS);
    CHECK(b.n_nodes == 1 && b.links[1] == 40);
    graf_bvh_free(&b);
    graf_scene_free(s);

    graf_scene_create(&s); /* empty scene: empty tree */
    CHECK_STATUS(graf_bvh_build(s, 4, &b, err, sizeof err), GRAF_SUCCESS);
    CHECK(b.n_nodes == 0 && b.n_items == 0);
    graf_scene_free(s);
}

/* ----------------------------------------------------------------- chairs */

static int same_scene(const graf_scene *a, const graf_scene *b)
{
    size_t n = graf_scene_item_count(a);
    if (n != graf_scene_item_count(b)) return 0;
    for (size_t i = 0; i < n; ++i)
        if (memcmp(graf_scene_item(a, i), graf_scene_item(b, i), GRAF_SCENE_ITEM_STRIDE * sizeof(double)))
            return 0;
    return 1;
}

static void test_chairs(void)
{
    enum { N = 24 };
    graf_scene *c[N], *again, *other;
    int kinds[3] = {0, 0, 0};
    size_t counts[N];
    for (int i = 0; i < N; ++i) {
        graf_scene_create(&c[i]);
        CHECK_STATUS(graf_scene_add_chair(c[i], 5, (uint64_t)i), GRAF_SUCCESS);
        size_t n = graf_scene_item_count(c[i]);
        CHECK(n >= 6 && n <= 20);
        counts[i] = n;
        for (size_t k = 0; k < n; ++k) kinds[(int)graf_scene_item(c[i], k)[0]]++;
        for (int j = 0; j < i; ++j) CHECK(!same_scene(c[i], c[j])); /* N distinct models */
    }
    CHECK(kinds[GRAF_SCENE_BOX] > 0 && kinds[GRAF_SCENE_CYLINDER] > 0 && kinds[GRAF_SCENE_TRIANGLE] == 0);
    int varied = 0; /* solid or slatted backs, with or without arms: counts vary */
    for (int i = 1; i < N; ++i) varied += counts[i] != counts[0];
    CHECK(varied > 0);
    graf_scene_create(&again);
    graf_scene_create(&other);
    graf_scene_add_chair(again, 5, 7);
    graf_scene_add_chair(other, 6, 7);
    CHECK(same_scene(again, c[7]));   /* deterministic, independent of N */
    CHECK(!same_scene(other, c[7]));  /* another seed, another chair */
    double lo[3], hi[3];
    CHECK_STATUS(graf_scene_bounds(c[3], lo, hi), GRAF_SUCCESS);
    CHECK(fabs(lo[2]) < 1e-12 && hi[2] > 0.6 && hi[2] < 1.3); /* legs on the floor, a chair's height */
    CHECK_STATUS(graf_scene_normalise(c[3], 1.0), GRAF_SUCCESS);
    CHECK_STATUS(graf_scene_bounds(c[3], lo, hi), GRAF_SUCCESS);
    double r2 = 0;
    for (int k = 0; k < 3; ++k) {
        CHECK(fabs(lo[k] + hi[k]) < 1e-12);
        r2 += 0.25 * (hi[k] - lo[k]) * (hi[k] - lo[k]);
    }
    CHECK(fabs(r2 - 1.0) < 1e-12);
    for (int i = 0; i < N; ++i) graf_scene_free(c[i]);
    graf_scene_free(again);
    graf_scene_free(other);
}

/* ----------------------------------------------------------------- camera */

static void test_camera(void)
{
    graf_camera cam;
    const double eye[3] = {4, 0, 0}, at[3] = {0, 0, 0};
    graf_camera_look_at(eye, at, &cam);
    /* GRAF: z = +x (towards the camera), x = up × z = +y, y = z × x = +z */
    const double want[12] = {0, 0, 1, 4, 1, 0, 0, 0, 0, 1, 0, 0};
    for (int k = 0; k < 12; ++k) CHECK(fabs(cam.c2w[k] - want[k]) < 1e-15);
    graf_camera_graf_pose(0.25, 0.5, 10.0, &cam); /* θ = 90°, φ = 90°: eye on +y */
    CHECK(fabs(cam.c2w[3]) < 1e-12 && fabs(cam.c2w[7] - 10) < 1e-12 && fabs(cam.c2w[11]) < 1e-12);
    graf_render_settings rs = graf_render_settings_default(); /* light (0,0,1) in the camera frame */
    double rec[GRAF_SCENE_CAMERA_STRIDE];
    graf_camera_pack(&cam, &rs, rec);
    CHECK(fabs(rec[16]) < 1e-12 && fabs(rec[17] - 1) < 1e-12 && fabs(rec[18]) < 1e-12); /* towards the eye */
}

/* ----------------------------------------------------------------- device */

static void test_device(graf_context *ctx)
{
    graf_scene *s;
    graf_scene_create(&s);
    random_scene(s, 3, 600);
    char err[256];
    graf_bvh deep, flat;
    CHECK_STATUS(graf_bvh_build(s, 1, &deep, err, sizeof err), GRAF_SUCCESS);
    CHECK_STATUS(graf_bvh_build(s, 255, &flat, err, sizeof err), GRAF_SUCCESS);
    graf_scene_device *dd = NULL, *df = NULL;
    CHECK_STATUS(graf_scene_upload(ctx, &deep, GRAF_DTYPE_FLOAT32, &dd), GRAF_SUCCESS);
    CHECK_STATUS(graf_scene_upload(ctx, &flat, GRAF_DTYPE_FLOAT32, &df), GRAF_SUCCESS);

    /* the same nearest hits through a 600-item tree and through ~3 leaves */
    enum { R = 777 };
    float o[R * 3], d[R * 3];
    unsigned seed = 99;
    for (int i = 0; i < R * 3; ++i) {
        o[i] = (float)(urand(&seed) * 14 - 7);
        d[i] = (float)(urand(&seed) * 6 - 3) - o[i]; /* towards the items' region */
    }
    cl_context cl = graf_context_cl_context(ctx);
    cl_int e;
    cl_mem bo = clCreateBuffer(cl, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, sizeof o, o, &e);
    cl_mem bd = clCreateBuffer(cl, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, sizeof d, d, &e);
    cl_mem out = clCreateBuffer(cl, CL_MEM_READ_WRITE, 2 * 5 * R * sizeof(float), NULL, &e);
    graf_tensor to = graf_tensor_2d(bo, 0, GRAF_DTYPE_FLOAT32, R, 3);
    graf_tensor td = graf_tensor_2d(bd, 0, GRAF_DTYPE_FLOAT32, R, 3);
    for (int which = 0; which < 2; ++which) {
        size_t base = (size_t)which * 5 * R * sizeof(float);
        graf_tensor t = graf_tensor_1d(out, base, GRAF_DTYPE_FLOAT32, R);
        graf_tensor n = graf_tensor_2d(out, base + R * sizeof(float), GRAF_DTYPE_FLOAT32, R, 3);
        graf_tensor id = graf_tensor_1d(out, base + 4 * R * sizeof(float), GRAF_DTYPE_FLOAT32, R);
        CHECK_STATUS(graf_scene_intersect(ctx, which ? df : dd, &to, &td, 0.0, &t, &n, &id, NULL), GRAF_SUCCESS);
    }
    float *res = malloc(2 * 5 * R * sizeof(float));
    clEnqueueReadBuffer(graf_context_queue(ctx), out, CL_TRUE, 0, 2 * 5 * R * sizeof(float), res, 0, NULL, NULL);
    CHECK(memcmp(res, res + 5 * R, 5 * R * sizeof(float)) == 0);
    int hits = 0;
    for (int i = 0; i < R; ++i) hits += res[4 * R + i] >= 0;
    CHECK(hits > R / 4);

    /* argument checks name what is wrong */
    graf_tensor t = graf_tensor_1d(out, 0, GRAF_DTYPE_FLOAT32, R);
    graf_tensor n = graf_tensor_2d(out, R * sizeof(float), GRAF_DTYPE_FLOAT32, R, 3);
    graf_tensor bad = graf_tensor_2d(bd, 0, GRAF_DTYPE_FLOAT32, R - 1, 3);
    CHECK_STATUS(graf_scene_intersect(ctx, dd, &to, &bad, 0.0, &t, &n, &t, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'dirs'") != NULL);
    CHECK_STATUS(graf_scene_intersect(NULL, dd, &to, &td, 0.0, &t, &n, &t, NULL), GRAF_ERROR_NULL_HANDLE);
    CHECK_STATUS(graf_scene_intersect(ctx, dd, &to, &td, NAN, &t, &n, &t, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    graf_tensor t64 = graf_tensor_1d(out, 0, GRAF_DTYPE_FLOAT64, R);
    CHECK_STATUS(graf_scene_intersect(ctx, dd, &to, &td, 0.0, &t64, &n, &t, NULL), GRAF_ERROR_DTYPE_MISMATCH);

    graf_render_settings rs = graf_render_settings_default();
    graf_tensor cams = graf_tensor_2d(out, 0, GRAF_DTYPE_FLOAT32, 2, GRAF_SCENE_CAMERA_STRIDE);
    graf_tensor par = graf_tensor_1d(out, 0, GRAF_DTYPE_FLOAT32, GRAF_SCENE_PARAM_COUNT);
    graf_tensor col = {out, 0, GRAF_DTYPE_FLOAT32, 4, {2, 4, 5, 3}, {0}};
    graf_tensor m = {out, 0, GRAF_DTYPE_FLOAT32, 3, {2, 4, 5}, {0}};
    graf_tensor m_bad = {out, 0, GRAF_DTYPE_FLOAT32, 3, {2, 5, 4}, {0}};
    CHECK_STATUS(graf_scene_render(ctx, dd, &rs, &cams, &par, 5, 4, &col, &m, &m, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_scene_render(ctx, dd, &rs, &cams, &par, 5, 4, &col, &m_bad, &m, NULL), GRAF_ERROR_SHAPE_MISMATCH);
    CHECK(strstr(graf_context_last_error(ctx), "'mask'") != NULL);
    CHECK_STATUS(graf_scene_render(ctx, dd, &rs, &cams, &par, 0, 4, &col, &m, &m, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    rs.features = GRAF_FEATURE_DENSITY_NOISE;
    CHECK_STATUS(graf_scene_render(ctx, dd, &rs, &cams, &par, 5, 4, &col, &m, &m, NULL), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(graf_context_last_error(ctx), "not scene effects") != NULL);
    rs = graf_render_settings_default();
    rs.dtype = GRAF_DTYPE_FLOAT64;
    CHECK_STATUS(graf_scene_render(ctx, dd, &rs, &cams, &par, 5, 4, &col, &m, &m, NULL), GRAF_ERROR_DTYPE_MISMATCH);
    CHECK_STATUS(graf_scene_render(ctx, NULL, &rs, &cams, &par, 5, 4, &col, &m, &m, NULL), GRAF_ERROR_NULL_HANDLE);
    rs = graf_render_settings_default();
    CHECK_STATUS(graf_scene_render_blocking(ctx, dd, &rs, NULL, 0, 4, 4, NULL, NULL, NULL), GRAF_SUCCESS);
    CHECK_STATUS(graf_scene_render_blocking(ctx, dd, &rs, NULL, 1, 4, 4, NULL, NULL, NULL), GRAF_ERROR_NULL_HANDLE);

    /* a box straight below an orthographic camera: 8×6 of 16×16 pixels */
    graf_scene *box;
    graf_scene_create(&box);
    const double c[3] = {0, 0, 0}, h[3] = {0.4, 0.3, 0.1}, rgb[3] = {0.25, 0.5, 1.0};
    graf_scene_add_box(box, c, NULL, h, rgb);
    graf_bvh bb;
    graf_bvh_build(box, 4, &bb, err, sizeof err);
    graf_scene_device *db = NULL;
    CHECK_STATUS(graf_scene_upload(ctx, &bb, GRAF_DTYPE_FLOAT32, &db), GRAF_SUCCESS);
    graf_camera cam = {{1, 0, 0, 0.0, 0, 1, 0, 0.0, 0, 0, 1, 5.0}, 10.0, 7.5, 7.5, 1};
    float colour[16 * 16 * 3], mask[16 * 16], depth[16 * 16];
    CHECK_STATUS(graf_scene_render_blocking(ctx, db, &rs, &cam, 1, 16, 16, colour, mask, depth), GRAF_SUCCESS);
    int covered = 0, right = 1;
    for (int j = 0; j < 16; ++j)
        for (int i = 0; i < 16; ++i) {
            double x = (i - 7.5) / 10.0, y = -(j - 7.5) / 10.0;
            int inside = fabs(x) <= 0.4 && fabs(y) <= 0.3;
            covered += mask[16 * j + i] == 1.0f;
            right = right && (mask[16 * j + i] == 1.0f) == inside &&
                    (!inside || (colour[3 * (16 * j + i) + 2] == 1.0f && fabsf(depth[16 * j + i] - 4.9f) < 1e-5f));
        }
    CHECK(covered == 8 * 6 && right);
    graf_scene_device_free(db);
    graf_bvh_free(&bb);
    graf_scene_free(box);

    clReleaseMemObject(bo);
    clReleaseMemObject(bd);
    clReleaseMemObject(out);
    free(res);
    graf_scene_device_free(dd);
    graf_scene_device_free(df);
    graf_bvh_free(&deep);
    graf_bvh_free(&flat);
    graf_scene_free(s);
}

/* --------------------------------------------------------------- datasets */

static void test_dataset_errors(graf_context *ctx)
{
    char err[512] = "", out[600];
    snprintf(out, sizeof out, "%s/out", dir);
    graf_dataset_options o = {out, GRAF_LAYOUT_AUBRY, 1, 0, 0, NULL, NULL, NULL, NULL};
    CHECK_STATUS(graf_dataset_chairs(ctx, &o, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "size 0") != NULL);
    o.size = 5000;
    CHECK_STATUS(graf_dataset_chairs(ctx, &o, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "size 5000") != NULL);
    o.size = 8;
    o.models = 0;
    CHECK_STATUS(graf_dataset_chairs(ctx, &o, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK(strstr(err, "0 models") != NULL);
    o.layout = (graf_dataset_layout)7;
    o.models = 1;
    CHECK_STATUS(graf_dataset_chairs(ctx, &o, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    o.layout = GRAF_LAYOUT_GRAF;
    o.mesh_dir = "/nonexistent/meshes";
    CHECK_STATUS(graf_dataset_meshes(ctx, &o, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent/meshes") != NULL);
    o.mesh_dir = dir; /* holds bad.obj: the error names its line */
    write_file("bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\n");
    CHECK_STATUS(graf_dataset_meshes(ctx, &o, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "bad.obj:5:") != NULL);
    o.out_dir = "/proc/graf_cl_cannot_write_here";
    o.mesh_dir = NULL;
    CHECK(graf_dataset_chairs(ctx, &o, err, sizeof err) == GRAF_ERROR_IO);
}

/* Issue 11: on a full disk (a file-size limit here) the first image write
 * fails, the dataset stops with that error, and nothing is left under an
 * image's name (once: hundreds of zero-byte PNGs). The first run fills the
 * context's program cache, so the limited run builds nothing. */
static void test_dataset_full_disk(graf_context *ctx)
{
    char err[512] = "", out[600], images[640];
    graf_scene_file sf = graf_scene_file_default();
    sf.graf_views = 2;
    snprintf(out, sizeof out, "%s/warm", dir);
    graf_dataset_options o = {out, GRAF_LAYOUT_GRAF, 1, 32, 0, &sf, NULL, NULL, NULL};
    CHECK_STATUS(graf_dataset_chairs(ctx, &o, err, sizeof err), GRAF_SUCCESS);
    snprintf(out, sizeof out, "%s/full", dir);
    struct rlimit saved, small;
    CHECK(getrlimit(RLIMIT_FSIZE, &saved) == 0);
    small = saved;
    small.rlim_cur = 300; /* each 32x32 chair PNG needs more */
    void (*old_handler)(int) = signal(SIGXFSZ, SIG_IGN);
    CHECK(setrlimit(RLIMIT_FSIZE, &small) == 0);
    graf_status st = graf_dataset_chairs(ctx, &o, err, sizeof err);
    setrlimit(RLIMIT_FSIZE, &saved);
    signal(SIGXFSZ, old_handler);
    CHECK(st == GRAF_ERROR_IO);
    CHECK(strstr(err, "images/0000_000.png") != NULL && strstr(err, "write failed") != NULL);
    snprintf(images, sizeof images, "%s/images", out);
    DIR *d = opendir(images);
    int left = 0;
    for (struct dirent *e; d && (e = readdir(d));) left += e->d_name[0] != '.';
    if (d) closedir(d);
    CHECK(left == 0); /* neither an image nor a temporary */
    snprintf(images, sizeof images, "%s/dataset.yaml", out);
    CHECK(access(images, F_OK) != 0);
}

int main(void)
{
    if (!mkdtemp(dir)) {
        perror("mkdtemp");
        return 1;
    }
    test_scene_files();
    test_obj();
    test_bvh();
    test_chairs();
    test_camera();
    graf_context *ctx = test_context_or_skip();
    test_device(ctx);
    test_dataset_errors(ctx);
    test_dataset_full_disk(ctx);
    graf_context_release(ctx);
    char cmd[600];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
    if (system(cmd) != 0) fprintf(stderr, "could not remove %s\n", dir);
    return check_report("test_scene");
}
