/* render.c — host wrappers of kernels/scene.cl: the device copy of a scene,
 * the renderer, the intersection entry point, and a blocking convenience. */
#include "scene_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define SCENE_WG 64u
/* Pixels per launch of the blocking renderer (bounds its buffers). */
#define BATCH_PIXELS ((size_t)1 << 20)

struct graf_scene_device {
    graf_dtype dtype;
    cl_mem items, nodes, links;
    size_t n_items, n_nodes;
};

static cl_mem make_buffer(graf_context *ctx, size_t bytes, void *host, graf_status *st)
{
    cl_int e = CL_SUCCESS;
    cl_mem m = clCreateBuffer(graf_context_cl_context(ctx),
                              host ? CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR : CL_MEM_READ_WRITE,
                              bytes ? bytes : 16, host, &e);
    if (e != CL_SUCCESS) *st = graf_fail(ctx, (graf_status)e, "scene: creating a %zu-byte buffer", bytes);
    return m;
}

/* Converts n doubles to dtype; round: −1 down, +1 up, 0 nearest. */
static void *convert(const double *src, size_t n, graf_dtype dt, const int *round)
{
    void *out = malloc((n ? n : 1) * graf_dtype_size(dt));
    if (!out) return NULL;
    if (dt == GRAF_DTYPE_FLOAT64) {
        memcpy(out, src, n * sizeof *src);
        return out;
    }
    float *f = out;
    for (size_t i = 0; i < n; ++i) {
        f[i] = (float)src[i];
        if (round && round[i % 6] < 0 && (double)f[i] > src[i]) f[i] = nextafterf(f[i], -INFINITY);
        if (round && round[i % 6] > 0 && (double)f[i] < src[i]) f[i] = nextafterf(f[i], INFINITY);
    }
    return out;
}

void graf_scene_device_free(graf_scene_device *d)
{
    if (!d) return;
    if (d->items) clReleaseMemObject(d->items);
    if (d->nodes) clReleaseMemObject(d->nodes);
    if (d->links) clReleaseMemObject(d->links);
    free(d);
}

graf_status graf_scene_upload(graf_context *ctx, const graf_bvh *bvh, graf_dtype dtype,
                              graf_scene_device **out)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_upload: context is NULL");
    if (!bvh || !out) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_upload: NULL argument");
    *out = NULL;
    if (!graf_dtype_size(dtype)) return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "scene_upload: unknown dtype");
    if (dtype == GRAF_DTYPE_FLOAT64 && !ctx->device_has_fp64)
        return graf_fail(ctx, GRAF_ERROR_UNSUPPORTED, "scene_upload: the device has no float64");
    if (bvh->n_nodes && (!bvh->items || !bvh->nodes || !bvh->links))
        return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_upload: the BVH has no arrays");
    if (bvh->depth > GRAF_SCENE_MAX_DEPTH)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "scene_upload: BVH depth %d exceeds %d",
                         bvh->depth, GRAF_SCENE_MAX_DEPTH);
    graf_scene_device *d = calloc(1, sizeof *d);
    static const int outwards[6] = {-1, -1, -1, 1, 1, 1};
    void *items = convert(bvh->items, bvh->n_items * GRAF_SCENE_ITEM_STRIDE, dtype, NULL);
    void *nodes = convert(bvh->nodes, bvh->n_nodes * 6, dtype, outwards);
    graf_status st = GRAF_SUCCESS;
    if (!d || !items || !nodes) {
        st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "scene_upload: out of memory");
        goto done;
    }
    d->dtype = dtype;
    d->n_items = bvh->n_items;
    d->n_nodes = bvh->n_nodes;
    const size_t es = graf_dtype_size(dtype);
    d->items = make_buffer(ctx, bvh->n_items * GRAF_SCENE_ITEM_STRIDE * es, bvh->n_items ? items : NULL, &st);
    if (!st) d->nodes = make_buffer(ctx, bvh->n_nodes * 6 * es, bvh->n_nodes ? nodes : NULL, &st);
    if (!st) d->links = make_buffer(ctx, bvh->n_nodes * 2 * sizeof(int32_t), bvh->n_nodes ? bvh->links : NULL, &st);
done:
    free(items);
    free(nodes);
    if (st) graf_scene_device_free(d);
    else *out = d;
    return st;
}

/* A dense tensor of the scene's dtype with exactly this shape. */
static graf_status check_tensor(graf_context *ctx, const char *op, const graf_tensor *t,
                                const char *name, graf_dtype dt, int ndim, const size_t *shape)
{
    if (!t) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: tensor '%s' is NULL", op, name);
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    if (t->dtype != dt)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' is not of the scene's dtype", op, name);
    int same = t->ndim == ndim;
    for (int k = 0; same && k < ndim; ++k) same = t->shape[k] == shape[k];
    if (!same) {
        char want[96] = "", *w = want;
        for (int k = 0; k < ndim; ++k) w += snprintf(w, (size_t)(want + sizeof want - w), "%s%zu", k ? ", " : "", shape[k]);
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor '%s' must have shape [%s]", op, name, want);
    }
    return GRAF_SUCCESS;
}

typedef struct arg_list {
    graf_context *ctx;
    cl_kernel k;
    const char *name;
    cl_uint i;
    graf_status st;
} arg_list;

static void arg(arg_list *a, size_t size, const void *v)
{
    if (!a->st) a->st = graf_set_arg(a->ctx, a->k, a->name, a->i, size, v);
    a->i++;
}

static void arg_mem(arg_list *a, cl_mem m, cl_ulong off)
{
    arg(a, sizeof m, &m);
    arg(a, sizeof off, &off);
}

static void arg_tensor(arg_list *a, const graf_tensor *t)
{
    arg_mem(a, t->buffer, graf_tensor_elem_offset(t));
}

static void arg_scene(arg_list *a, const graf_scene_device *s)
{
    arg_mem(a, s->items, 0);
    arg_mem(a, s->nodes, 0);
    arg_mem(a, s->links, 0);
}

static graf_status enqueue(arg_list *a, size_t n, cl_event *ev)
{
    if (a->st) return a->st;
    size_t local = SCENE_WG, global = graf_round_up(n, SCENE_WG);
    if (n && !global) return graf_fail(a->ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: %zu work-items overflow", a->name, n);
    return graf_enqueue(a->ctx, a->k, a->name, 1, &global, &local, ev);
}

graf_status graf_scene_render(graf_context *ctx, const graf_scene_device *scene,
                              const graf_render_settings *rs, const graf_tensor *cams,
                              const graf_tensor *params, size_t width, size_t height,
                              const graf_tensor *colour, const graf_tensor *mask,
                              const graf_tensor *depth, cl_event *ev)
{
    static const char *op = "scene_render";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_render: context is NULL");
    if (!scene || !rs) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_render: scene or settings is NULL");
    if (rs->dtype != scene->dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "scene_render: settings dtype differs from the scene's");
    if (rs->features & ~(uint32_t)GRAF_SCENE_EFFECTS)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "scene_render: features 0x%x include flags that are not scene effects",
                         (unsigned)rs->features);
    if (width < 1 || height < 1 || width > 65535 || height > 65535)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "scene_render: image size %zux%zu must be 1 … 65535 per side", width, height);
    if (!cams) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_render: tensor 'cams' is NULL");
    const size_t v = cams->ndim >= 1 ? cams->shape[0] : 0;
    const size_t cs[2] = {v, GRAF_SCENE_CAMERA_STRIDE}, ps[1] = {GRAF_SCENE_PARAM_COUNT};
    const size_t is[4] = {v, height, width, 3};
    if (v > 0xFFFFFFFFu || (v && width * height > SIZE_MAX / 3 / v))
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "scene_render: %zu views of %zux%zu overflow", v, width, height);
    graf_status st = check_tensor(ctx, op, cams, "cams", scene->dtype, 2, cs);
    if (!st) st = check_tensor(ctx, op, params, "params", scene->dtype, 1, ps);
    if (!st) st = check_tensor(ctx, op, colour, "colour", scene->dtype, 4, is);
    if (!st) st = check_tensor(ctx, op, mask, "mask", scene->dtype, 3, is);
    if (!st) st = check_tensor(ctx, op, depth, "depth", scene->dtype, 3, is);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = scene->dtype;
    o.wg_x = SCENE_WG;
    o.features = rs->features;
    arg_list a = {ctx, NULL, "scene_render", 0, GRAF_SUCCESS};
    a.st = graf_get_kernel(ctx, "scene", &o, a.name, &a.k);
    cl_uint nv = (cl_uint)v, w = (cl_uint)width, h = (cl_uint)height, nn = (cl_uint)scene->n_nodes;
    arg(&a, sizeof nv, &nv);
    arg(&a, sizeof w, &w);
    arg(&a, sizeof h, &h);
    arg(&a, sizeof nn, &nn);
    arg_scene(&a, scene);
    arg_tensor(&a, cams);
    arg_tensor(&a, params);
    arg_tensor(&a, colour);
    arg_tensor(&a, mask);
    arg_tensor(&a, depth);
    return enqueue(&a, v * width * height, ev);
}

graf_status graf_scene_intersect(graf_context *ctx, const graf_scene_device *scene,
                                 const graf_tensor *origins, const graf_tensor *dirs, double tmin,
                                 const graf_tensor *t, const graf_tensor *normal,
                                 const graf_tensor *id, cl_event *ev)
{
    static const char *op = "scene_intersect";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_intersect: context is NULL");
    if (!scene) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_intersect: scene is NULL");
    if (!origins) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_intersect: tensor 'origins' is NULL");
    if (!isfinite(tmin)) return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "scene_intersect: tmin is not finite");
    const size_t n = origins->ndim >= 1 ? origins->shape[0] : 0;
    const size_t s3[2] = {n, 3}, s1[1] = {n};
    graf_status st = check_tensor(ctx, op, origins, "origins", scene->dtype, 2, s3);
    if (!st) st = check_tensor(ctx, op, dirs, "dirs", scene->dtype, 2, s3);
    if (!st) st = check_tensor(ctx, op, t, "t", scene->dtype, 1, s1);
    if (!st) st = check_tensor(ctx, op, normal, "normal", scene->dtype, 2, s3);
    if (!st) st = check_tensor(ctx, op, id, "id", scene->dtype, 1, s1);
    if (st) return st;
    graf_build_options o = graf_build_options_default();
    o.dtype = scene->dtype;
    o.wg_x = SCENE_WG;
    arg_list a = {ctx, NULL, "scene_intersect", 0, GRAF_SUCCESS};
    a.st = graf_get_kernel(ctx, "scene", &o, a.name, &a.k);
    cl_ulong n64 = n;
    cl_uint nn = (cl_uint)scene->n_nodes;
    arg(&a, sizeof n64, &n64);
    arg(&a, sizeof nn, &nn);
    arg_scene(&a, scene);
    if (scene->dtype == GRAF_DTYPE_FLOAT64) {
        arg(&a, sizeof tmin, &tmin);
    } else {
        float f = (float)tmin;
        arg(&a, sizeof f, &f);
    }
    arg_tensor(&a, origins);
    arg_tensor(&a, dirs);
    arg_tensor(&a, t);
    arg_tensor(&a, normal);
    arg_tensor(&a, id);
    return enqueue(&a, n, ev);
}

/* ------------------------------------------------------------- blocking */

static graf_status read_back(graf_context *ctx, cl_mem m, graf_dtype dt, size_t n, float *dst, void *tmp)
{
    if (!dst) return GRAF_SUCCESS;
    cl_int e = clEnqueueReadBuffer(graf_context_queue(ctx), m, CL_TRUE, 0, n * graf_dtype_size(dt),
                                   dt == GRAF_DTYPE_FLOAT32 ? (void *)dst : tmp, 0, NULL, NULL);
    if (e != CL_SUCCESS) return graf_fail(ctx, (graf_status)e, "scene_render_blocking: reading results");
    if (dt == GRAF_DTYPE_FLOAT64)
        for (size_t i = 0; i < n; ++i) dst[i] = (float)((const double *)tmp)[i];
    return GRAF_SUCCESS;
}

graf_status graf_scene_render_blocking(graf_context *ctx, const graf_scene_device *scene,
                                       const graf_render_settings *rs, const graf_camera *cams,
                                       size_t n_views, size_t width, size_t height, float *colour,
                                       float *mask, float *depth)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "scene_render_blocking: context is NULL");
    if (!scene || !rs || (n_views && !cams))
        return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "scene_render_blocking: NULL argument");
    if (width < 1 || height < 1 || width > 65535 || height > 65535)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "scene_render_blocking: image size %zux%zu must be 1 … 65535 per side", width, height);
    if (!n_views) return GRAF_SUCCESS;
    const size_t plane = width * height;
    size_t batch = BATCH_PIXELS / plane;
    if (batch < 1) batch = 1;
    if (batch > n_views) batch = n_views;
    const graf_dtype dt = scene->dtype;
    const size_t es = graf_dtype_size(dt);
    graf_status st = GRAF_SUCCESS;
    double *cam_rec = malloc(batch * GRAF_SCENE_CAMERA_STRIDE * sizeof *cam_rec);
    double par[GRAF_SCENE_PARAM_COUNT];
    graf_render_params(rs, par);
    void *par_dt = convert(par, GRAF_SCENE_PARAM_COUNT, dt, NULL);
    void *tmp = dt == GRAF_DTYPE_FLOAT64 ? malloc(batch * plane * 3 * es) : NULL;
    cl_mem bc = NULL, bp = NULL, bcol = NULL, bmask = NULL, bdepth = NULL;
    if (!cam_rec || !par_dt || (dt == GRAF_DTYPE_FLOAT64 && !tmp)) {
        st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "scene_render_blocking: out of memory");
        goto done;
    }
    bc = make_buffer(ctx, batch * GRAF_SCENE_CAMERA_STRIDE * es, NULL, &st);
    if (!st) bp = make_buffer(ctx, GRAF_SCENE_PARAM_COUNT * es, par_dt, &st);
    if (!st) bcol = make_buffer(ctx, batch * plane * 3 * es, NULL, &st);
    if (!st) bmask = make_buffer(ctx, batch * plane * es, NULL, &st);
    if (!st) bdepth = make_buffer(ctx, batch * plane * es, NULL, &st);
    for (size_t v0 = 0; !st && v0 < n_views; v0 += batch) {
        const size_t nb = n_views - v0 < batch ? n_views - v0 : batch;
        for (size_t k = 0; k < nb; ++k) graf_camera_pack(&cams[v0 + k], rs, cam_rec + GRAF_SCENE_CAMERA_STRIDE * k);
        void *cam_dt = convert(cam_rec, nb * GRAF_SCENE_CAMERA_STRIDE, dt, NULL);
        if (!cam_dt) {
            st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "scene_render_blocking: out of memory");
            break;
        }
        cl_int e = clEnqueueWriteBuffer(graf_context_queue(ctx), bc, CL_TRUE, 0,
                                        nb * GRAF_SCENE_CAMERA_STRIDE * es, cam_dt, 0, NULL, NULL);
        free(cam_dt);
        if (e != CL_SUCCESS) {
            st = graf_fail(ctx, (graf_status)e, "scene_render_blocking: writing cameras");
            break;
        }
        graf_tensor tc = {bc, 0, dt, 2, {nb, GRAF_SCENE_CAMERA_STRIDE}, {0}};
        graf_tensor tp = graf_tensor_1d(bp, 0, dt, GRAF_SCENE_PARAM_COUNT);
        graf_tensor tcol = {bcol, 0, dt, 4, {nb, height, width, 3}, {0}};
        graf_tensor tm = {bmask, 0, dt, 3, {nb, height, width}, {0}};
        graf_tensor td = {bdepth, 0, dt, 3, {nb, height, width}, {0}};
        st = graf_scene_render(ctx, scene, rs, &tc, &tp, width, height, &tcol, &tm, &td, NULL);
        if (!st) st = read_back(ctx, bcol, dt, nb * plane * 3, colour ? colour + v0 * plane * 3 : NULL, tmp);
        if (!st) st = read_back(ctx, bmask, dt, nb * plane, mask ? mask + v0 * plane : NULL, tmp);
        if (!st) st = read_back(ctx, bdepth, dt, nb * plane, depth ? depth + v0 * plane : NULL, tmp);
    }
done:
    if (bc) clReleaseMemObject(bc);
    if (bp) clReleaseMemObject(bp);
    if (bcol) clReleaseMemObject(bcol);
    if (bmask) clReleaseMemObject(bmask);
    if (bdepth) clReleaseMemObject(bdepth);
    free(cam_rec);
    free(par_dt);
    free(tmp);
    return st;
}
