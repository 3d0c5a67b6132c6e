/* graf_cl/scene.h — procedural 3D scenes rendered by kernels/scene.cl, and
 * the chair datasets built from them. Include <graf_cl.h>.
 * kernels/scene.cl · host/src/scene/ · pygraf_cl/scene.py · tests/test_scene.py
 *
 * A scene is a list of items in world coordinates (+z up): oriented boxes,
 * closed cylinders and triangles, each with an RGB colour in [0,1]. Before
 * rendering it is put under a BVH (graf_bvh_build) and copied to a device
 * (graf_scene_upload). The renderer traces one primary ray per sample and,
 * when asked, one shadow ray; its effects are compiled in only when the
 * render settings ask for them (graf_render_settings.features), so a kernel
 * built without an effect contains none of its code.
 *
 *     graf_scene *s;  graf_scene_create(&s);
 *     graf_scene_add_chair(s, seed, model_index);    // or graf_scene_load_obj
 *     graf_scene_normalise(s, 1.0);                  // bbox centred, half-diagonal 1
 *     graf_bvh bvh;  graf_bvh_build(s, 4, &bvh, err, sizeof err);
 *     graf_scene_device *dev;  graf_scene_upload(ctx, &bvh, GRAF_DTYPE_FLOAT32, &dev);
 *     graf_scene_render_blocking(ctx, dev, &settings, cams, n_views, 64, 64, rgb, mask, depth);
 *
 * ---------------------------------------------------------------- layouts
 * item [20] (GRAF_SCENE_ITEM_STRIDE reals):
 *   0      type: 0 box, 1 cylinder, 2 triangle
 *   box, cylinder: 1-3 centre c; 4-12 rotation R row-major whose rows are
 *          the local x, y, z axes in world coordinates (local = R·(p − c));
 *          13-15 half sizes (cylinder: radius, radius, half height along
 *          local z; caps included)
 *   triangle: 1-3 v0, 4-6 v1, 7-9 v2 (two-sided)
 *   16-18  colour; 19 id (the item's index in the scene, kept through the
 *          BVH's reordering; exact as a float below 2^24 items)
 * node [6] reals: bounds lo xyz, hi xyz; link [2] int32: a leaf is
 *   (first item, count > 0); an interior node is (right child, −1 − split
 *   axis) and its left child is the next node (depth-first order).
 * camera [20] (GRAF_SCENE_CAMERA_STRIDE): 0-11 c2w row-major 3×4 (columns:
 *   camera x, y, z axes and the eye; the camera looks along −z, y up),
 *   12 focal f, 13 cx, 14 cy, 15 orthographic (0/1), 16-18 unit direction
 *   towards the light in world coordinates, 19 unused. Pixel (i, j) (column,
 *   row from the top) samples the camera-frame direction ((i−cx)/f,
 *   −(j−cy)/f, −1) — GRAF's pinhole (reference/graf.md §2.1: no half-pixel
 *   offset, direction not normalised, so t is depth along the optical axis).
 *   Orthographic: origin eye + ((i−cx)/f)·x + (−(j−cy)/f)·y, direction −z.
 * params [10] (GRAF_SCENE_PARAM_COUNT): intensity, ambient, specular,
 *   shininess, shadow strength, shadow bias, samples, background rgb.
 *
 * ---------------------------------------------------------------- shading
 * For a sample that hits an item of colour a with normal n (facing the
 * ray), light l, view v = −d/|d|:
 *   direct = intensity·max(n·l, 0)            with shading_lambert, else 1 (flat)
 *   vis    = 1 − strength·[shadow ray hits]   with shadows (the ray starts
 *            at p + bias·n; with Lambert it is cast only where n·l > 0)
 *   c      = a·(direct·vis + ambient) + [n·l > 0]·specular·max(n·h,0)^shininess·vis,
 *            h = normalize(l + v), ambient only with `ambient`, the highlight
 *            only with shading_specular; then min(c, 1).
 * A sample that misses takes the background colour (background_colour) or
 * 0 (premultiplied colour; mask then carries alpha). With antialias the
 * pixel averages `samples` samples at offsets ((k+½)/n − ½, frac(½ + k·φ⁻¹)
 * − ½) pixels (a rank-1 lattice; sample 0 of 1 is the pixel itself).
 * mask = fraction of samples that hit; depth = mean t of those (0: none).
 */
#ifndef GRAF_CL_SCENE_H
#define GRAF_CL_SCENE_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

#define GRAF_SCENE_ITEM_STRIDE 20
#define GRAF_SCENE_CAMERA_STRIDE 20
#define GRAF_SCENE_PARAM_COUNT 10
/* Deepest BVH built; the kernel's traversal stack holds 64 entries. */
#define GRAF_SCENE_MAX_DEPTH 48

typedef enum graf_scene_item_type {
    GRAF_SCENE_BOX = 0,
    GRAF_SCENE_CYLINDER = 1,
    GRAF_SCENE_TRIANGLE = 2
} graf_scene_item_type;

/* The scene effects, a subset of graf_feature. */
#define GRAF_SCENE_EFFECTS                                                                     \
    (GRAF_FEATURE_SHADING_LAMBERT | GRAF_FEATURE_SHADING_SPECULAR | GRAF_FEATURE_SHADOWS |   \
     GRAF_FEATURE_AMBIENT | GRAF_FEATURE_ANTIALIAS | GRAF_FEATURE_BACKGROUND_COLOUR)

/* ------------------------------------------------------------------ scenes */

typedef struct graf_scene graf_scene;

GRAF_API graf_status graf_scene_create(graf_scene **out);
GRAF_API void graf_scene_free(graf_scene *scene);
GRAF_API size_t graf_scene_item_count(const graf_scene *scene);
/* The i-th item record (GRAF_SCENE_ITEM_STRIDE doubles), or NULL. */
GRAF_API const double *graf_scene_item(const graf_scene *scene, size_t i);

/* axes: 9 doubles, rows = the item's local x, y, z axes in world
 * coordinates (orthonormalised here); NULL = world axes. Sizes must be
 * positive and finite, colours in [0, 1]. */
GRAF_API graf_status graf_scene_add_box(graf_scene *scene, const double centre[3],
                                        const double *axes, const double half[3],
                                        const double rgb[3]);
GRAF_API graf_status graf_scene_add_cylinder(graf_scene *scene, const double centre[3],
                                             const double *axes, double radius,
                                             double half_height, const double rgb[3]);
/* v: v0, v1, v2 (9 doubles). Zero-area triangles are skipped (never hit). */
GRAF_API graf_status graf_scene_add_triangle(graf_scene *scene, const double v[9],
                                             const double rgb[3]);

/* Appends the triangles of a Wavefront OBJ file (v and f records; f may use
 * v, v/vt, v//vn, v/vt/vn, negative indices; polygons are fanned; vt, vn,
 * o, g, s, usemtl, mtllib, l and comments are ignored). A malformed record
 * is GRAF_ERROR_PARSE with "path:line: what" in err; a file without faces
 * is GRAF_ERROR_PARSE too. */
GRAF_API graf_status graf_scene_load_obj(graf_scene *scene, const char *path, const double rgb[3],
                                         char *err, size_t err_len);

/* Exact axis-aligned bounds of all items; GRAF_ERROR_MISSING when empty. */
GRAF_API graf_status graf_scene_bounds(const graf_scene *scene, double lo[3], double hi[3]);
/* Moves the bounds' centre to the origin and scales the scene so that the
 * bounds' half-diagonal is `radius`: every item then lies in the sphere of
 * that radius. */
GRAF_API graf_status graf_scene_normalise(graf_scene *scene, double radius);

/* Appends procedural chair `index` of family `seed`: a seat, a back (solid
 * or 2–5 slats between posts, tilted), four legs (boxes or cylinders,
 * splayed), arms on about 40 % of chairs; proportions and per-part colours
 * drawn from a generator seeded by (seed, index) alone, so chair k is the
 * same whatever the number of chairs. Front faces +x, up +z, unnormalised. */
GRAF_API graf_status graf_scene_add_chair(graf_scene *scene, uint64_t seed, uint64_t index);

/* --------------------------------------------------------------------- BVH */

typedef struct graf_bvh {
    size_t n_items, n_nodes;
    int depth;      /* levels; ≤ GRAF_SCENE_MAX_DEPTH */
    double *items;  /* [n_items, 20], reordered so that leaves are contiguous */
    double *nodes;  /* [n_nodes, 6] */
    int32_t *links; /* [n_nodes, 2] */
} graf_bvh;

/* Median split on the widest centroid axis; leaves hold ≤ leaf_size items
 * (1 … 255) unless the depth limit is reached. Node bounds are padded
 * outwards by 2^-16 of the scene's size so that the kernel's rounding never
 * culls a hit. An empty scene gives an empty tree. */
GRAF_API graf_status graf_bvh_build(const graf_scene *scene, unsigned leaf_size, graf_bvh *out,
                                    char *err, size_t err_len);
GRAF_API void graf_bvh_free(graf_bvh *bvh);

/* ---------------------------------------------------------- render settings */

typedef struct graf_render_settings {
    graf_dtype dtype;       /* of the device scene and the outputs */
    uint32_t features;      /* OR of GRAF_SCENE_EFFECTS bits */
    double light[3];        /* towards the light, unit */
    int light_in_camera;    /* 1: light[] is in the camera frame (x right, y up,
                               z towards the viewer), 0: world frame */
    double intensity, ambient, specular, shininess;
    double shadow_strength, shadow_bias;
    int samples;            /* antialiasing samples per pixel, 1 … 256 */
    double background[3];
} graf_render_settings;

/* Flat shading, no effects, float32; light (0, 0, 1) in the camera frame. */
GRAF_API graf_render_settings graf_render_settings_default(void);
/* The params [10] record of the settings (see the layouts above). */
GRAF_API void graf_render_params(const graf_render_settings *rs, double out[GRAF_SCENE_PARAM_COUNT]);

/* ------------------------------------------------------------ scene files */

/* A scene file: what to render (effects, light) and how the two dataset
 * layouts place their cameras. configs/scenes/chairs.yaml is the default
 * (graf_scene_file_default equals it); docs/scene.md describes every key:
 *
 *   shading: flat | lambert | specular      (specular = Lambert + highlight)
 *   light: {direction: [x, y, z], frame: camera | world, intensity: 1}
 *   specular: {strength: 0.3, shininess: 32}
 *   ambient: 0.25                           present → compiled in
 *   shadows: {strength: 0.6, bias: 1e-4}    or `shadows: true|false`
 *   antialias: {samples: 4}                 or `antialias: 4`
 *   background: [1, 1, 1]                   present → compiled in
 *   aubry: {distance: 2.5, margin: 0.04}
 *   graf:  {fov: 30, radius: 10, u: "0,1", v: "0.25,0.45642", views: 62,
 *           object_radius: 2}
 *   meshes: {colour: [0.7, 0.7, 0.7]}
 *
 * Unknown keys are GRAF_ERROR_CONFIG "file:line: unknown key 'k'"; bad
 * values name file, line and key. */
typedef struct graf_scene_file {
    graf_render_settings render;
    double aubry_distance; /* camera distance, in units of the model's radius (1) */
    double aubry_margin;   /* border around the object, a fraction of its longer side */
    double graf_fov;       /* degrees, full angle */
    double graf_radius[2]; /* camera distance range */
    double graf_u[2], graf_v[2];
    double graf_object_radius; /* models are normalised to this radius */
    long graf_views;           /* views per model */
    double mesh_colour[3];
} graf_scene_file;

GRAF_API graf_scene_file graf_scene_file_default(void);
GRAF_API graf_status graf_scene_file_load(const char *path, graf_scene_file *out, char *err,
                                          size_t err_len);
/* name stands for the path in messages. */
GRAF_API graf_status graf_scene_file_parse(const char *text, size_t len, const char *name,
                                           graf_scene_file *out, char *err, size_t err_len);

/* ----------------------------------------------------------------- cameras */

typedef struct graf_camera {
    double c2w[12];    /* row-major 3×4 */
    double focal, cx, cy;
    int orthographic;
} graf_camera;

/* GRAF's look-at (graf.md §2.2): z = normalize(eye − target), x = normalize
 * (up × z) with up = +z, y = z × x, norms guarded by 1e-5; c2w = [x y z | eye].
 * Leaves the intrinsics alone. */
GRAF_API void graf_camera_look_at(const double eye[3], const double target[3], graf_camera *cam);
/* GRAF's pose sampler for one (u, v, radius): θ = 2πu, φ = arccos(1 − 2v),
 * eye = r·(sinφ cosθ, sinφ sinθ, cosφ), looking at the origin. */
GRAF_API void graf_camera_graf_pose(double u, double v, double radius, graf_camera *cam);
/* The camera [20] record, with the settings' light turned into world space. */
GRAF_API void graf_camera_pack(const graf_camera *cam, const graf_render_settings *rs,
                               double out[GRAF_SCENE_CAMERA_STRIDE]);

/* ------------------------------------------------------------------ device */

typedef struct graf_scene_device graf_scene_device;

/* Copies a BVH's items, nodes and links to the context's device in dtype
 * (node bounds rounded outwards). Blocks until copied. */
GRAF_API graf_status graf_scene_upload(graf_context *ctx, const graf_bvh *bvh, graf_dtype dtype,
                                       graf_scene_device **out);
GRAF_API void graf_scene_device_free(graf_scene_device *dev);

/* Enqueues the renderer. cams [v, 20], params [10] and the outputs colour
 * [v, height, width, 3], mask [v, height, width], depth [v, height, width]
 * are dense tensors of the scene's dtype. Builds the kernel variant of
 * rs->features (cached per feature set). */
GRAF_API graf_status graf_scene_render(graf_context *ctx, const graf_scene_device *scene,
                                       const graf_render_settings *rs, const graf_tensor *cams,
                                       const graf_tensor *params, size_t width, size_t height,
                                       const graf_tensor *colour, const graf_tensor *mask,
                                       const graf_tensor *depth, cl_event *event);

/* Enqueues the intersection entry point: origins, dirs [n, 3] → t [n]
 * (+inf: miss), normal [n, 3] (facing the ray; 0: miss), id [n] (item id;
 * −1: miss) — dense tensors of the scene's dtype. */
GRAF_API graf_status graf_scene_intersect(graf_context *ctx, const graf_scene_device *scene,
                                          const graf_tensor *origins, const graf_tensor *dirs,
                                          double tmin, const graf_tensor *t,
                                          const graf_tensor *normal, const graf_tensor *id,
                                          cl_event *event);

/* Renders n_views cameras into host memory and BLOCKS until done: colour
 * [n, h, w, 3], mask and depth [n, h, w] as float (any may be NULL). Views
 * are rendered in batches of at most 2^20 pixels. */
GRAF_API graf_status graf_scene_render_blocking(graf_context *ctx, const graf_scene_device *scene,
                                                const graf_render_settings *rs,
                                                const graf_camera *cams, size_t n_views,
                                                size_t width, size_t height, float *colour,
                                                float *mask, float *depth);

/* ---------------------------------------------------------------- datasets */

typedef enum graf_dataset_layout {
    /* OUT/<model>/renders/image_VVV_pEEE_tAAA_rDDD.png and mask_… beside
     * them: 31 azimuths floor(k·360/31) × elevations 20°, 30° (VVV = view
     * index 0…61, elevation-major), camera at distance d looking at the
     * model's centre, rDDD = round(100·d). Each view is framed on the
     * object's projected bounds plus the margin, squared — the crop, pad
     * to square and resize of chairs.md §A.5 done by the camera, so the
     * S×S image is rendered directly. Masks are coverage ×255. */
    GRAF_LAYOUT_AUBRY = 0,
    /* OUT/images/MMMM_VVV.png, OUT/poses.npy [N, 3, 4] float32 c2w in the
     * images' sorted order, OUT/camera.yaml: GRAF poses u, v, radius,
     * focal (S/2)/tan(fov/2), principal point S/2. */
    GRAF_LAYOUT_GRAF = 1
} graf_dataset_layout;

typedef void (*graf_dataset_progress_fn)(size_t models_done, size_t models, size_t images,
                                         void *user);

typedef struct graf_dataset_options {
    const char *out_dir;      /* created if missing */
    graf_dataset_layout layout;
    size_t models;            /* chairs: how many; meshes: ignored (one per .obj) */
    size_t size;              /* image side in pixels, 1 … 4096 */
    uint64_t seed;
    const graf_scene_file *scene; /* NULL: graf_scene_file_default() */
    const char *mesh_dir;     /* meshes: the folder of .obj files */
    graf_dataset_progress_fn progress; /* after each model; may be NULL */
    void *user;
} graf_dataset_options;

/* Checks sizes, counts and the layout without a device (graf_dataset_chairs
 * and _meshes check again): GRAF_ERROR_INVALID_ARGUMENT naming the value. */
GRAF_API graf_status graf_dataset_check(const graf_dataset_options *options, char *err,
                                        size_t err_len);
/* Renders options->models procedural chairs (mesh_dir must be NULL). Deterministic for a seed on a
 * given device. Errors (bad sizes, unwritable folders, device failures)
 * return a status and a message in err. */
GRAF_API graf_status graf_dataset_chairs(graf_context *ctx, const graf_dataset_options *options,
                                         char *err, size_t err_len);
/* Renders every *.obj of options->mesh_dir (sorted by name; the model folder
 * is the file name without .obj), coloured scene->mesh_colour. */
GRAF_API graf_status graf_dataset_meshes(graf_context *ctx, const graf_dataset_options *options,
                                         char *err, size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
