/* graf-cl dataset chairs|meshes — renders a chair dataset in the layout of
 * "Seeing 3D chairs" (Aubry) or of GRAF, from procedural chairs or a folder
 * of OBJ meshes (docs/scene.md). Public API only. */
#include "commands.h"
#include "graf_cl.h"
#include "graf_cl/scene.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static void usage(FILE *out)
{
    fprintf(out,
            "usage: graf-cl dataset chairs --out DIR [--models N] [--size S] [--layout aubry|graf]\n"
            "                              [--scene SCENE.yaml] [--seed K]\n"
            "       graf-cl dataset meshes --in FOLDER_OF_OBJ --out DIR [--size S] [--layout aubry|graf]\n"
            "                              [--scene SCENE.yaml] [--seed K]\n"
            "defaults: --models 64 --size 64 --layout aubry --seed 0, the scene of\n"
            "configs/scenes/chairs.yaml; GRAF_CL_DEVICE picks the device.\n");
}

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

typedef struct progress {
    double start;
    int tty;
} progress;

static void on_model(size_t done, size_t models, size_t images, void *user)
{
    const progress *p = user;
    const double t = now() - p->start;
    if (p->tty) {
        fprintf(stderr, "\rdataset: model %zu/%zu, %zu images, %.1f s", done, models, images, t);
    } else if (done == models || done % (models / 10 ? models / 10 : 1) == 0) {
        fprintf(stderr, "dataset: model %zu/%zu, %zu images, %.1f s\n", done, models, images, t);
    }
    fflush(stderr);
}

static int whole(const char *flag, const char *s, unsigned long long *out)
{
    char *end;
    errno = 0;
    if (!s || *s == '-' || *s == '\0') goto bad;
    *out = strtoull(s, &end, 10);
    if (*end || errno == ERANGE) goto bad;
    return 1;
bad:
    fprintf(stderr, "graf-cl dataset: %s needs a whole number ≥ 0, got '%s'\n", flag, s ? s : "");
    return 0;
}

int cmd_dataset(int argc, char **argv)
{
    if (argc < 2 || strcmp(argv[1], "-h") == 0 || strcmp(argv[1], "--help") == 0) {
        usage(argc < 2 ? stderr : stdout);
        return argc < 2 ? 2 : 0;
    }
    const int meshes = strcmp(argv[1], "meshes") == 0;
    if (!meshes && strcmp(argv[1], "chairs") != 0) {
        fprintf(stderr, "graf-cl dataset: unknown source '%s' (chairs or meshes)\n", argv[1]);
        usage(stderr);
        return 2;
    }
    graf_dataset_options o;
    memset(&o, 0, sizeof o);
    o.layout = GRAF_LAYOUT_AUBRY;
    unsigned long long models = 64, size = 64, seed = 0;
    const char *scene_path = NULL;
    for (int i = 2; i < argc; ++i) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        int ok = 1;
        if (strcmp(a, "--out") == 0 && v) o.out_dir = v;
        else if (strcmp(a, "--in") == 0 && v && meshes) o.mesh_dir = v;
        else if (strcmp(a, "--models") == 0 && v && !meshes) ok = whole(a, v, &models);
        else if (strcmp(a, "--size") == 0 && v) ok = whole(a, v, &size);
        else if (strcmp(a, "--seed") == 0 && v) ok = whole(a, v, &seed);
        else if (strcmp(a, "--scene") == 0 && v) scene_path = v;
        else if (strcmp(a, "--layout") == 0 && v) {
            if (strcmp(v, "aubry") == 0) o.layout = GRAF_LAYOUT_AUBRY;
            else if (strcmp(v, "graf") == 0) o.layout = GRAF_LAYOUT_GRAF;
            else {
                fprintf(stderr, "graf-cl dataset: --layout must be aubry or graf, got '%s'\n", v);
                return 2;
            }
        } else {
            fprintf(stderr, "graf-cl dataset: unexpected argument '%s'%s\n", a,
                    v ? "" : " (or its value is missing)");
            usage(stderr);
            return 2;
        }
        if (!ok) return 2;
        ++i;
    }
    if (!o.out_dir || (meshes && !o.mesh_dir)) {
        fprintf(stderr, "graf-cl dataset: %s is required\n", o.out_dir ? "--in" : "--out");
        usage(stderr);
        return 2;
    }
    o.models = (size_t)models;
    o.size = (size_t)size;
    o.seed = seed;
    char err[1024] = "";
    graf_scene_file sf;
    if (scene_path) {
        if (graf_scene_file_load(scene_path, &sf, err, sizeof err)) {
            fprintf(stderr, "graf-cl dataset: %s\n", err);
            return 1;
        }
        o.scene = &sf;
    }
    if (graf_dataset_check(&o, err, sizeof err)) { /* before the (slow) device start */
        fprintf(stderr, "graf-cl %s\n", err);
        return 1;
    }
    graf_context *ctx = NULL;
    graf_status st = graf_context_create_default(NULL, &ctx);
    if (st) {
        fprintf(stderr, "graf-cl dataset: no OpenCL device (%s)\n", graf_status_string(st));
        return 1;
    }
    progress p = {now(), isatty(2)};
    o.progress = on_model;
    o.user = &p;
    st = meshes ? graf_dataset_meshes(ctx, &o, err, sizeof err) : graf_dataset_chairs(ctx, &o, err, sizeof err);
    if (p.tty) fputc('\n', stderr);
    graf_context_release(ctx);
    if (st) {
        fprintf(stderr, "graf-cl dataset: %s (%s)\n", err[0] ? err : "failed", graf_status_string(st));
        return 1;
    }
    fprintf(stderr, "dataset: done in %.1f s → %s\n", now() - p.start, o.out_dir);
    return 0;
}
