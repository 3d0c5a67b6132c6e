/* dataset.c — the two dataset layouts (Aubry's "Seeing 3D chairs" and
 * GRAF's) rendered from procedural chairs or a folder of OBJ meshes. */
#include "scene_internal.h"
#include "graf_cl/image.h"

#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <yaml.h>

#define AUBRY_AZIMUTHS 31
#define AUBRY_VIEWS 62
#define MAX_SIZE 4096u
#define MAX_MODELS 1000000u

typedef struct job {
    graf_context *ctx;
    const graf_dataset_options *o;
    const graf_scene_file *sf;
    char *err;
    size_t err_len;
    size_t models, views; /* views per model */
    int model_digits, view_digits;
    float *colour, *mask; /* one model's views */
    unsigned char *rgb8, *grey8;
    graf_camera *cams;
    float *poses; /* GRAF: [models·views, 3, 4] */
    char **names; /* model folder names */
    size_t images;
} job;

static graf_status fail(job *j, graf_status st, const char *fmt, ...) __attribute__((format(printf, 3, 4)));
static graf_status fail(job *j, graf_status st, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return graf_io_fail(j->err, j->err_len, st, "%s", msg);
}

/* mkdir -p */
static graf_status make_dirs(job *j, const char *path)
{
    char buf[4096];
    size_t n = strlen(path);
    if (n == 0 || n >= sizeof buf) return fail(j, GRAF_ERROR_INVALID_ARGUMENT, "output folder '%s': bad path", path);
    memcpy(buf, path, n + 1);
    for (size_t i = 1; i <= n; ++i) {
        if (buf[i] != '/' && buf[i] != '\0') continue;
        char c = buf[i];
        buf[i] = '\0';
        if (mkdir(buf, 0777) != 0 && errno != EEXIST)
            return fail(j, GRAF_ERROR_IO, "%s: cannot create folder (%s)", buf, strerror(errno));
        struct stat sb;
        if (stat(buf, &sb) != 0 || !S_ISDIR(sb.st_mode))
            return fail(j, GRAF_ERROR_IO, "%s: exists and is not a folder", buf);
        buf[i] = c;
    }
    return GRAF_SUCCESS;
}

static int digits(size_t n)
{
    int d = 1;
    while (n >= 10) {
        n /= 10;
        ++d;
    }
    return d;
}

static unsigned char to_u8(float x)
{
    if (!(x > 0.0f)) return 0;
    if (x >= 1.0f) return 255;
    return (unsigned char)(x * 255.0f + 0.5f);
}

static graf_status write_text(job *j, const char *path, const char *text)
{
    graf_io_piece piece = {text, strlen(text)};
    return graf_io_write_atomic(path, &piece, 1, j->err, j->err_len);
}

/* ------------------------------------------------------------ the models */

/* Builds model m into s (normalised to radius). */
static graf_status build_model(job *j, size_t m, const char *obj_path, double radius, graf_scene *s)
{
    graf_status st = obj_path ? graf_scene_load_obj(s, obj_path, j->sf->mesh_colour, j->err, j->err_len)
                              : graf_scene_add_chair(s, j->o->seed, m);
    if (st) {
        if (!obj_path) fail(j, st, "chair %zu: %s", m, graf_status_string(st));
        return st;
    }
    st = graf_scene_normalise(s, radius);
    if (st) return fail(j, st, "model %zu (%s): cannot normalise (%s)", m, j->names[m], graf_status_string(st));
    return GRAF_SUCCESS;
}

static graf_status render_model(job *j, const graf_scene *s)
{
    graf_bvh bvh;
    graf_scene_device *dev = NULL;
    graf_status st = graf_bvh_build(s, 4, &bvh, j->err, j->err_len);
    if (st) return st;
    st = graf_scene_upload(j->ctx, &bvh, j->sf->render.dtype, &dev);
    if (!st)
        st = graf_scene_render_blocking(j->ctx, dev, &j->sf->render, j->cams, j->views, j->o->size,
                                        j->o->size, j->colour, j->mask, NULL);
    if (st && j->err && j->err_len) { /* device errors are kept by the context; build logs span lines */
        snprintf(j->err, j->err_len, "%s", graf_context_last_error(j->ctx));
        for (char *c = j->err; *c; ++c)
            if ((unsigned char)*c < 0x20) *c = ' ';
    }
    graf_scene_device_free(dev);
    graf_bvh_free(&bvh);
    return st;
}

static graf_status write_png(job *j, const char *path, int channels, const float *src)
{
    const size_t n = j->o->size * j->o->size;
    unsigned char *dst = channels == 3 ? j->rgb8 : j->grey8;
    for (size_t i = 0; i < n * (size_t)channels; ++i) dst[i] = to_u8(src[i]);
    graf_status st = graf_image_write(path, (int)j->o->size, (int)j->o->size, channels, dst, j->err, j->err_len);
    if (!st) j->images++;
    return st;
}

/* ------------------------------------------------------------------ Aubry */

/* Frames view k on the object: the bounds of its projected outline, plus the
 * margin, squared, mapped onto S×S pixel centres. */
static graf_status aubry_camera(job *j, const graf_scene *s, size_t k, graf_camera *cam)
{
    const double d = j->sf->aubry_distance;
    const double el = (k < AUBRY_AZIMUTHS ? 20.0 : 30.0) * GRAF_PI / 180.0;
    const double az = (double)(k % AUBRY_AZIMUTHS) * 360.0 / AUBRY_AZIMUTHS * GRAF_PI / 180.0;
    const double eye[3] = {d * cos(el) * cos(az), d * cos(el) * sin(az), d * sin(el)};
    static const double origin[3] = {0, 0, 0};
    graf_camera_look_at(eye, origin, cam);
    double b[4];
    graf_status st = graf_scene_project_bounds(s, cam, b);
    if (st) return fail(j, st, "aubry.distance %g: the model does not fit in front of the camera", d);
    const double side = fmax(b[1] - b[0], b[3] - b[2]) * (1.0 + 2.0 * j->sf->aubry_margin);
    if (!(side > 0.0)) return fail(j, GRAF_ERROR_INVALID_ARGUMENT, "view %zu: the object has no extent", k);
    const double xc = 0.5 * (b[0] + b[1]), yc = 0.5 * (b[2] + b[3]), S = (double)j->o->size;
    cam->focal = S / side;
    cam->cx = (0.5 * side - xc) * cam->focal - 0.5; /* pixel centres: x(i) = left + (i + ½)·side/S */
    cam->cy = (0.5 * side + yc) * cam->focal - 0.5;
    cam->orthographic = 0;
    return GRAF_SUCCESS;
}

static graf_status aubry_model(job *j, size_t m, const graf_scene *s)
{
    graf_status st = GRAF_SUCCESS;
    for (size_t k = 0; k < AUBRY_VIEWS && !st; ++k) st = aubry_camera(j, s, k, &j->cams[k]);
    if (!st) st = render_model(j, s);
    char dir[4096];
    if (!st && snprintf(dir, sizeof dir, "%s/%s/renders", j->o->out_dir, j->names[m]) >= (int)sizeof dir)
        st = fail(j, GRAF_ERROR_INVALID_ARGUMENT, "output path too long");
    if (!st) st = make_dirs(j, dir);
    const int r = (int)lround(100.0 * j->sf->aubry_distance);
    const size_t plane = j->o->size * j->o->size;
    for (size_t k = 0; k < AUBRY_VIEWS && !st; ++k) {
        const int p = k < AUBRY_AZIMUTHS ? 20 : 30, t = (int)((k % AUBRY_AZIMUTHS) * 360 / AUBRY_AZIMUTHS);
        char path[4352];
        snprintf(path, sizeof path, "%s/image_%03zu_p%03d_t%03d_r%03d.png", dir, k, p, t, r);
        st = write_png(j, path, 3, j->colour + 3 * plane * k);
        snprintf(path, sizeof path, "%s/mask_%03zu_p%03d_t%03d_r%03d.png", dir, k, p, t, r);
        if (!st) st = write_png(j, path, 1, j->mask + plane * k);
    }
    return st;
}

/* ------------------------------------------------------------------- GRAF */

static graf_status graf_model(job *j, size_t m, const graf_scene *s)
{
    const graf_scene_file *f = j->sf;
    scene_rng r = scene_rng_seed(j->o->seed, SCENE_RNG_STREAM_POSES, m);
    const double S = (double)j->o->size;
    for (size_t k = 0; k < j->views; ++k) {
        const double u = scene_rng_range(&r, f->graf_u[0], f->graf_u[1]);
        const double v = scene_rng_range(&r, f->graf_v[0], f->graf_v[1]);
        const double rad = scene_rng_range(&r, f->graf_radius[0], f->graf_radius[1]);
        graf_camera *c = &j->cams[k];
        graf_camera_graf_pose(u, v, rad, c);
        c->focal = 0.5 * S / tan(0.5 * f->graf_fov * GRAF_PI / 180.0);
        c->cx = c->cy = 0.5 * S; /* GRAF: (i − W/2)/f, no half-pixel offset */
        c->orthographic = 0;
        float *pose = j->poses + 12 * (m * j->views + k);
        for (int e = 0; e < 12; ++e) pose[e] = (float)c->c2w[e];
    }
    graf_status st = render_model(j, s);
    const size_t plane = j->o->size * j->o->size;
    for (size_t k = 0; k < j->views && !st; ++k) {
        char path[4352];
        snprintf(path, sizeof path, "%s/images/%0*zu_%0*zu.png", j->o->out_dir, j->model_digits, m,
                 j->view_digits, k);
        st = write_png(j, path, 3, j->colour + 3 * plane * k);
    }
    return st;
}

static graf_status graf_finish(job *j)
{
    const graf_scene_file *f = j->sf;
    char path[4352], text[2048];
    size_t shape[3] = {j->models * j->views, 3, 4};
    snprintf(path, sizeof path, "%s/poses.npy", j->o->out_dir);
    graf_status st = graf_npy_save(path, GRAF_FILE_F32, 3, shape, j->poses, j->err, j->err_len);
    if (st) return st;
    snprintf(text, sizeof text,
             "# GRAF camera of this dataset (reference/graf.md §2.1-2.2): poses.npy holds one\n"
             "# c2w [3, 4] per image of images/ in sorted order; rays ((i-W/2)/f, -(j-H/2)/f, -1).\n"
             "size: %zu\nfov: %.17g\nfocal: %.17g\nradius: %.17g,%.17g\nu: %.17g,%.17g\n"
             "v: %.17g,%.17g\nobject_radius: %.17g\nmodels: %zu\nviews_per_model: %zu\n",
             j->o->size, f->graf_fov, 0.5 * (double)j->o->size / tan(0.5 * f->graf_fov * GRAF_PI / 180.0),
             f->graf_radius[0], f->graf_radius[1], f->graf_u[0], f->graf_u[1], f->graf_v[0], f->graf_v[1],
             f->graf_object_radius, j->models, j->views);
    snprintf(path, sizeof path, "%s/camera.yaml", j->o->out_dir);
    return write_text(j, path, text);
}

/* ------------------------------------------------------------------ driver */

/* libyaml's emitter writes into a growing buffer (it quotes whatever a
 * mesh's name holds: quotes, colons, newlines). */
typedef struct text_buffer {
    char *data;
    size_t used, cap;
    int failed;
} text_buffer;

static int append_output(void *user, unsigned char *bytes, size_t size)
{
    text_buffer *b = user;
    if (b->used + size + 1 > b->cap) {
        size_t cap = b->cap ? b->cap : 4096;
        while (cap < b->used + size + 1) cap *= 2;
        char *d = realloc(b->data, cap);
        if (!d) return b->failed = 1, 0;
        b->data = d;
        b->cap = cap;
    }
    memcpy(b->data + b->used, bytes, size);
    b->used += size;
    return 1;
}

static int emit_scalar(yaml_emitter_t *e, const char *text, int quoted)
{
    yaml_event_t ev;
    return yaml_scalar_event_initialize(&ev, NULL, NULL, (yaml_char_t *)text, (int)strlen(text), 1, 1,
                                        quoted ? YAML_DOUBLE_QUOTED_SCALAR_STYLE : YAML_ANY_SCALAR_STYLE) &&
           yaml_emitter_emit(e, &ev);
}

static int emit_pair(yaml_emitter_t *e, const char *key, const char *value)
{
    return emit_scalar(e, key, 0) && emit_scalar(e, value, 0);
}

static graf_status write_index(job *j, const char *generator)
{
    yaml_emitter_t e;
    yaml_event_t ev;
    text_buffer out = {NULL, 0, 0, 0};
    static const char comment[] = "# written by graf-cl dataset; deterministic for the seed\n";
    append_output(&out, (unsigned char *)comment, sizeof comment - 1);
    if (!yaml_emitter_initialize(&e)) return fail(j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
    yaml_emitter_set_output(&e, append_output, &out);
    yaml_emitter_set_unicode(&e, 1);
    yaml_emitter_set_width(&e, -1);
    char size[32], seed[32], views[32];
    snprintf(size, sizeof size, "%zu", j->o->size);
    snprintf(seed, sizeof seed, "%llu", (unsigned long long)j->o->seed);
    snprintf(views, sizeof views, "%zu", j->views);
    int ok = yaml_stream_start_event_initialize(&ev, YAML_UTF8_ENCODING) && yaml_emitter_emit(&e, &ev) &&
             yaml_document_start_event_initialize(&ev, NULL, NULL, NULL, 1) && yaml_emitter_emit(&e, &ev) &&
             yaml_mapping_start_event_initialize(&ev, NULL, NULL, 1, YAML_BLOCK_MAPPING_STYLE) &&
             yaml_emitter_emit(&e, &ev) && emit_pair(&e, "generator", generator) &&
             emit_pair(&e, "layout", j->o->layout == GRAF_LAYOUT_AUBRY ? "aubry" : "graf") &&
             emit_pair(&e, "size", size) && emit_pair(&e, "seed", seed) && emit_pair(&e, "views_per_model", views) &&
             emit_scalar(&e, "models", 0) &&
             yaml_sequence_start_event_initialize(&ev, NULL, NULL, 1, YAML_BLOCK_SEQUENCE_STYLE) &&
             yaml_emitter_emit(&e, &ev);
    for (size_t m = 0; ok && m < j->models; ++m) ok = emit_scalar(&e, j->names[m], 1);
    ok = ok && yaml_sequence_end_event_initialize(&ev) && yaml_emitter_emit(&e, &ev) &&
         yaml_mapping_end_event_initialize(&ev) && yaml_emitter_emit(&e, &ev) &&
         yaml_document_end_event_initialize(&ev, 1) && yaml_emitter_emit(&e, &ev) &&
         yaml_stream_end_event_initialize(&ev) && yaml_emitter_emit(&e, &ev) && yaml_emitter_flush(&e);
    const char *problem = e.problem;
    yaml_emitter_delete(&e);
    graf_status st;
    if (!ok || out.failed) {
        st = fail(j, out.failed ? GRAF_ERROR_OUT_OF_HOST_MEMORY : GRAF_ERROR_IO, "%s/dataset.yaml: %s", j->o->out_dir,
                  out.failed ? "out of memory" : problem ? problem : "YAML emitter failed");
    } else {
        char path[4352];
        snprintf(path, sizeof path, "%s/dataset.yaml", j->o->out_dir);
        graf_io_piece piece = {out.data, out.used};
        st = graf_io_write_atomic(path, &piece, 1, j->err, j->err_len);
    }
    free(out.data);
    return st;
}

static graf_status run(job *j, char **obj_paths, const char *generator)
{
    const graf_dataset_options *o = j->o;
    j->views = o->layout == GRAF_LAYOUT_AUBRY ? AUBRY_VIEWS : (size_t)j->sf->graf_views;
    j->model_digits = digits(j->models ? j->models - 1 : 0);
    if (j->model_digits < 4) j->model_digits = 4;
    j->view_digits = digits(j->views - 1);
    if (j->view_digits < 3) j->view_digits = 3;
    const size_t plane = o->size * o->size;
    j->colour = malloc(j->views * plane * 3 * sizeof *j->colour);
    j->mask = malloc(j->views * plane * sizeof *j->mask);
    j->rgb8 = malloc(plane * 3);
    j->grey8 = malloc(plane);
    j->cams = calloc(j->views, sizeof *j->cams);
    if (o->layout == GRAF_LAYOUT_GRAF) j->poses = malloc(j->models * j->views * 12 * sizeof *j->poses);
    if (!j->colour || !j->mask || !j->rgb8 || !j->grey8 || !j->cams || (o->layout == GRAF_LAYOUT_GRAF && !j->poses))
        return fail(j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory for %zu views of %zux%zu", j->views, o->size, o->size);
    graf_status st = make_dirs(j, o->out_dir);
    if (!st && o->layout == GRAF_LAYOUT_GRAF) {
        char dir[4352];
        snprintf(dir, sizeof dir, "%s/images", o->out_dir);
        st = make_dirs(j, dir);
    }
    const double radius = o->layout == GRAF_LAYOUT_AUBRY ? 1.0 : j->sf->graf_object_radius;
    for (size_t m = 0; m < j->models && !st; ++m) {
        graf_scene *s = NULL;
        st = graf_scene_create(&s);
        if (!st) st = build_model(j, m, obj_paths ? obj_paths[m] : NULL, radius, s);
        if (!st) st = o->layout == GRAF_LAYOUT_AUBRY ? aubry_model(j, m, s) : graf_model(j, m, s);
        graf_scene_free(s);
        if (!st && o->progress) o->progress(m + 1, j->models, j->images, o->user);
    }
    if (!st && o->layout == GRAF_LAYOUT_GRAF) st = graf_finish(j);
    if (!st) st = write_index(j, generator);
    return st;
}

graf_status graf_dataset_check(const graf_dataset_options *o, char *err, size_t err_len)
{
    if (!o || !o->out_dir)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "dataset: NULL options or output folder");
    if (o->size < 1 || o->size > MAX_SIZE)
        return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                            "dataset: size %zu is impossible (must be 1 … %u pixels)", o->size, MAX_SIZE);
    if (o->layout != GRAF_LAYOUT_AUBRY && o->layout != GRAF_LAYOUT_GRAF)
        return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, "dataset: unknown layout %d", (int)o->layout);
    if (!o->mesh_dir && (o->models < 1 || o->models > MAX_MODELS))
        return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                            "dataset: %zu models is impossible (must be 1 … %u)", o->models, MAX_MODELS);
    return GRAF_SUCCESS;
}

static graf_status check_options(graf_context *ctx, const graf_dataset_options *o, char *err,
                                 size_t err_len)
{
    if (!ctx) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "dataset: context is NULL");
    return graf_dataset_check(o, err, err_len);
}

static void free_job(job *j)
{
    free(j->colour);
    free(j->mask);
    free(j->rgb8);
    free(j->grey8);
    free(j->cams);
    free(j->poses);
    if (j->names)
        for (size_t m = 0; m < j->models; ++m) free(j->names[m]);
    free(j->names);
}

graf_status graf_dataset_chairs(graf_context *ctx, const graf_dataset_options *o, char *err, size_t err_len)
{
    if (err && err_len) err[0] = '\0';
    if (o && o->mesh_dir) return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT, "dataset chairs: mesh_dir must be NULL");
    graf_status st = check_options(ctx, o, err, err_len);
    if (st) return st;
    graf_scene_file def = graf_scene_file_default();
    job j = {ctx, o, o->scene ? o->scene : &def, err, err_len, o->models, 0, 0, 0, NULL, NULL, NULL,
             NULL, NULL, NULL, NULL, 0};
    j.names = calloc(o->models, sizeof *j.names);
    if (!j.names) st = fail(&j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
    for (size_t m = 0; !st && m < o->models; ++m) {
        char name[64];
        const int w = digits(o->models - 1) < 4 ? 4 : digits(o->models - 1); /* ≤ 7 */
        snprintf(name, sizeof name, "chair_%0*zu", w & 15, m);
        if (!(j.names[m] = strdup(name))) st = fail(&j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
    }
    if (!st) st = run(&j, NULL, "chairs");
    free_job(&j);
    return st;
}

static int by_name(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

graf_status graf_dataset_meshes(graf_context *ctx, const graf_dataset_options *o, char *err, size_t err_len)
{
    if (err && err_len) err[0] = '\0';
    if (o && !o->mesh_dir) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "dataset meshes: no input folder");
    graf_status st = check_options(ctx, o, err, err_len);
    if (st) return st;
    DIR *d = opendir(o->mesh_dir);
    if (!d) return graf_io_fail(err, err_len, GRAF_ERROR_IO, "%s: cannot open folder (%s)", o->mesh_dir, strerror(errno));
    graf_scene_file def = graf_scene_file_default();
    job j = {ctx, o, o->scene ? o->scene : &def, err, err_len, 0, 0, 0, 0, NULL, NULL, NULL, NULL,
             NULL, NULL, NULL, 0};
    char **files = NULL;
    size_t n = 0, cap = 0;
    for (struct dirent *e; !st && (e = readdir(d));) {
        size_t len = strlen(e->d_name);
        if (len <= 4 || strcmp(e->d_name + len - 4, ".obj") != 0) continue;
        if (n == cap) {
            char **p = realloc(files, (cap = cap ? 2 * cap : 64) * sizeof *p);
            if (!p) {
                st = fail(&j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
                break;
            }
            files = p;
        }
        if (!(files[n] = strdup(e->d_name))) st = fail(&j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
        else ++n;
    }
    closedir(d);
    if (!st && n == 0) st = graf_io_fail(err, err_len, GRAF_ERROR_MISSING, "%s: no .obj files", o->mesh_dir);
    char **paths = NULL;
    if (!st) {
        qsort(files, n, sizeof *files, by_name);
        j.models = n;
        j.names = calloc(n, sizeof *j.names);
        paths = calloc(n, sizeof *paths);
        if (!j.names || !paths) st = fail(&j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
        for (size_t m = 0; !st && m < n; ++m) {
            size_t len = strlen(files[m]), plen = strlen(o->mesh_dir) + len + 2;
            j.names[m] = strndup(files[m], len - 4);
            paths[m] = malloc(plen);
            if (!j.names[m] || !paths[m]) st = fail(&j, GRAF_ERROR_OUT_OF_HOST_MEMORY, "out of memory");
            else snprintf(paths[m], plen, "%s/%s", o->mesh_dir, files[m]);
        }
    }
    if (!st) st = run(&j, paths, "meshes");
    for (size_t m = 0; m < n; ++m) {
        free(files[m]);
        if (paths) free(paths[m]);
    }
    free(files);
    free(paths);
    free_job(&j);
    return st;
}
