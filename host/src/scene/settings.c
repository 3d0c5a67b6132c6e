/* settings.c — render settings and scene files (YAML): which effects to
 * compile in, their parameters, and the dataset layouts' cameras. */
#include "scene_internal.h"

#include <math.h>
#include <stdio.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>

graf_render_settings graf_render_settings_default(void)
{
    graf_render_settings rs;
    memset(&rs, 0, sizeof rs);
    rs.dtype = GRAF_DTYPE_FLOAT32;
    rs.light[2] = 1.0;
    rs.light_in_camera = 1;
    rs.intensity = 1.0;
    rs.specular = 0.3;
    rs.shininess = 32.0;
    rs.shadow_strength = 1.0;
    rs.shadow_bias = 1e-4;
    rs.samples = 1;
    rs.background[0] = rs.background[1] = rs.background[2] = 1.0;
    return rs;
}

void graf_render_params(const graf_render_settings *rs, double out[GRAF_SCENE_PARAM_COUNT])
{
    out[0] = rs->intensity;
    out[1] = rs->ambient;
    out[2] = rs->specular;
    out[3] = rs->shininess;
    out[4] = rs->shadow_strength;
    out[5] = rs->shadow_bias;
    out[6] = rs->samples;
    memcpy(out + 7, rs->background, 3 * sizeof *out);
}

/* Everything but the effects: what a scene file that names nothing gets. */
static graf_scene_file base_file(void)
{
    graf_scene_file f;
    memset(&f, 0, sizeof f);
    f.render = graf_render_settings_default();
    f.aubry_distance = 2.5;
    f.aubry_margin = 0.04;
    f.graf_fov = 30.0;
    f.graf_radius[0] = f.graf_radius[1] = 10.0;
    f.graf_u[0] = 0.0;
    f.graf_u[1] = 1.0;
    f.graf_v[0] = 0.25;    /* polar 60° … */
    f.graf_v[1] = 0.45642; /* … 85°: 5° to 30° above the horizon */
    f.graf_object_radius = 2.0;
    f.graf_views = 62;
    f.mesh_colour[0] = f.mesh_colour[1] = f.mesh_colour[2] = 0.7;
    return f;
}

static void normalise3(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    for (int k = 0; k < 3; ++k) v[k] /= n;
}

/* Must equal configs/scenes/chairs.yaml (tests/c/test_scene.c checks). */
graf_scene_file graf_scene_file_default(void)
{
    graf_scene_file f = base_file();
    graf_render_settings *r = &f.render;
    r->features = GRAF_FEATURE_SHADING_LAMBERT | GRAF_FEATURE_SHADOWS | GRAF_FEATURE_AMBIENT |
                  GRAF_FEATURE_ANTIALIAS | GRAF_FEATURE_BACKGROUND_COLOUR;
    r->light[0] = -0.4;
    r->light[1] = 0.6;
    r->light[2] = 0.7;
    normalise3(r->light);
    r->light_in_camera = 1;
    r->intensity = 0.75;
    r->ambient = 0.3;
    r->shadow_strength = 0.5;
    r->shadow_bias = 1e-4;
    r->samples = 4;
    return f;
}

/* ------------------------------------------------------------------ parser */

static const char *const allowed_keys[] = {
    "precision", "shading", "light.direction.*", "light.frame", "light.intensity",
    "specular.strength", "specular.shininess", "ambient", "shadows", "shadows.strength",
    "shadows.bias", "antialias", "antialias.samples", "background.*", "aubry.distance",
    "aubry.margin", "graf.fov", "graf.radius", "graf.u", "graf.v", "graf.views",
    "graf.object_radius", "meshes.colour.*", NULL};

typedef struct parse_ctx {
    const graf_config *cfg;
    const char *name;
    char *err;
    size_t err_len;
} parse_ctx;

static int line_of(const graf_config *cfg, const char *key)
{
    for (size_t i = 0; i < graf_config_count(cfg); ++i) {
        int line;
        const char *k = graf_config_key_at(cfg, i, NULL, &line);
        if (strcmp(k, key) == 0 || (strncmp(k, key, strlen(key)) == 0 && k[strlen(key)] == '.'))
            return line;
    }
    return 0;
}

static int has_section(const graf_config *cfg, const char *prefix)
{
    size_t n = strlen(prefix);
    for (size_t i = 0; i < graf_config_count(cfg); ++i) {
        const char *k = graf_config_key_at(cfg, i, NULL, NULL);
        if (strcmp(k, prefix) == 0 || (strncmp(k, prefix, n) == 0 && k[n] == '.')) return 1;
    }
    return 0;
}

#define BAD(p, key, ...) bad_value(p, key, __VA_ARGS__)

static graf_status bad_value(parse_ctx *p, const char *key, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static graf_status bad_value(parse_ctx *p, const char *key, const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return graf_io_fail(p->err, p->err_len, GRAF_ERROR_CONFIG, "%s:%d: key '%s': %s", p->name,
                        line_of(p->cfg, key), key, msg);
}

/* Optional number in [lo, hi]: unchanged when absent. */
static graf_status num(parse_ctx *p, const char *key, double lo, double hi, double *out)
{
    if (!graf_config_has(p->cfg, key)) return GRAF_SUCCESS;
    double v;
    graf_status st = graf_config_get_double(p->cfg, key, &v, p->err, p->err_len);
    if (st) return st;
    if (!(v >= lo && v <= hi)) return BAD(p, key, "%g is outside [%g, %g]", v, lo, hi);
    *out = v;
    return GRAF_SUCCESS;
}

/* key.0 … key.2, all three and no more, written as a YAML list: the
 * mapping {0: 1, 1: 2, 2: 3, x: 5} flattens to the same keys plus one. */
static graf_status vec3(parse_ctx *p, const char *key, double lo, double hi, double out[3])
{
    if (!has_section(p->cfg, key)) return GRAF_SUCCESS;
    if (!graf_config_is_list(p->cfg, key)) return BAD(p, key, "needs a list of exactly 3 numbers");
    char k[64];
    for (int i = 0; i < 4; ++i) {
        snprintf(k, sizeof k, "%s.%d", key, i);
        int present = graf_config_has(p->cfg, k);
        if (i == 3 ? present : !present) return BAD(p, key, "needs a list of exactly 3 numbers");
        if (i < 3) {
            graf_status st = num(p, k, lo, hi, &out[i]);
            if (st) return st;
        }
    }
    return GRAF_SUCCESS;
}

static graf_status range(parse_ctx *p, const char *key, double lo, double hi, double out[2])
{
    if (!graf_config_has(p->cfg, key)) return GRAF_SUCCESS;
    double a, b;
    graf_status st = graf_config_get_range(p->cfg, key, &a, &b, p->err, p->err_len);
    if (st) return st;
    if (!(a >= lo && b <= hi && a <= b)) return BAD(p, key, "range %g,%g must lie in [%g, %g], low ≤ high", a, b, lo, hi);
    out[0] = a;
    out[1] = b;
    return GRAF_SUCCESS;
}

static graf_status word(parse_ctx *p, const char *key, const char *const *choices, int *out)
{
    if (!graf_config_has(p->cfg, key)) return GRAF_SUCCESS;
    const char *s;
    graf_status st = graf_config_get_string(p->cfg, key, &s, p->err, p->err_len);
    if (st) return st;
    for (int i = 0; choices[i]; ++i)
        if (strcmp(s, choices[i]) == 0) {
            *out = i;
            return GRAF_SUCCESS;
        }
    return BAD(p, key, "'%s' is not one of the choices (%s%s%s%s%s)", s, choices[0],
               choices[1] ? ", " : "", choices[1] ? choices[1] : "", choices[2] ? ", " : "",
               choices[2] ? choices[2] : "");
}

/* A flag that is either a scalar (`shadows: true`) or a section. */
static graf_status flag_section(parse_ctx *p, const char *key, int *on)
{
    if (!has_section(p->cfg, key)) return GRAF_SUCCESS;
    *on = 1;
    if (graf_config_has(p->cfg, key)) {
        const char *v;
        graf_status st = graf_config_get_string(p->cfg, key, &v, p->err, p->err_len);
        if (st) return st;
        if (*v == '\0') return GRAF_SUCCESS; /* `shadows:` with nothing: on, defaults */
        return graf_config_get_bool(p->cfg, key, on, p->err, p->err_len);
    }
    return GRAF_SUCCESS;
}

static graf_status parse(parse_ctx *p, graf_scene_file *f)
{
    const graf_config *c = p->cfg;
    graf_render_settings *r = &f->render;
    graf_status st = graf_config_check_keys(c, allowed_keys, p->err, p->err_len);
    static const char *const precisions[] = {"float32", "float64", NULL};
    static const char *const shadings[] = {"flat", "lambert", "specular", NULL};
    static const char *const frames[] = {"world", "camera", NULL};
    int prec = 0, shading = 0, frame = 1;
    if (!st) st = word(p, "precision", precisions, &prec);
    if (!st) st = word(p, "shading", shadings, &shading);
    if (st) return st;
    r->dtype = prec ? GRAF_DTYPE_FLOAT64 : GRAF_DTYPE_FLOAT32;
    if (shading >= 1) r->features |= GRAF_FEATURE_SHADING_LAMBERT;
    if (shading == 2) r->features |= GRAF_FEATURE_SHADING_SPECULAR;
    if (shading < 2 && has_section(c, "specular"))
        return BAD(p, "specular", "has no effect unless 'shading: specular'");

    st = vec3(p, "light.direction", -1e6, 1e6, r->light);
    if (!st) st = word(p, "light.frame", frames, &frame);
    if (!st) st = num(p, "light.intensity", 0.0, 1e6, &r->intensity);
    if (!st) st = num(p, "specular.strength", 0.0, 1e6, &r->specular);
    if (!st) st = num(p, "specular.shininess", 1e-6, 1e6, &r->shininess);
    if (st) return st;
    double ln = sqrt(r->light[0] * r->light[0] + r->light[1] * r->light[1] + r->light[2] * r->light[2]);
    if (!(ln > 1e-12)) return BAD(p, "light.direction", "must not be zero");
    normalise3(r->light);
    r->light_in_camera = frame;

    if (graf_config_has(c, "ambient")) {
        r->features |= GRAF_FEATURE_AMBIENT;
        st = num(p, "ambient", 0.0, 1e6, &r->ambient);
        if (st) return st;
    }
    int on = 0;
    st = flag_section(p, "shadows", &on);
    if (!st && on) {
        r->features |= GRAF_FEATURE_SHADOWS;
        st = num(p, "shadows.strength", 0.0, 1.0, &r->shadow_strength);
        if (!st) st = num(p, "shadows.bias", 0.0, 1.0, &r->shadow_bias);
    }
    if (st) return st;
    if (has_section(c, "antialias")) {
        const char *key = graf_config_has(c, "antialias") ? "antialias" : "antialias.samples";
        double n = 1;
        st = num(p, key, 1, 256, &n);
        if (st) return st;
        if (n != floor(n)) return BAD(p, key, "samples must be a whole number, got %g", n);
        r->samples = (int)n;
        r->features |= GRAF_FEATURE_ANTIALIAS;
    }
    if (has_section(c, "background")) {
        r->features |= GRAF_FEATURE_BACKGROUND_COLOUR;
        st = vec3(p, "background", 0.0, 1.0, r->background);
        if (st) return st;
    }

    st = num(p, "aubry.distance", 1.05, 9.99, &f->aubry_distance);
    if (!st) st = num(p, "aubry.margin", 0.0, 1.0, &f->aubry_margin);
    if (!st) st = num(p, "graf.fov", 0.1, 179.0, &f->graf_fov);
    if (!st) st = num(p, "graf.object_radius", 1e-6, 1e6, &f->graf_object_radius);
    if (!st) st = range(p, "graf.radius", 1e-6, 1e6, f->graf_radius);
    if (!st) st = range(p, "graf.u", 0.0, 1.0, f->graf_u);
    if (!st) st = range(p, "graf.v", 0.0, 1.0, f->graf_v);
    if (!st && graf_config_has(c, "graf.views")) {
        st = graf_config_get_long(c, "graf.views", &f->graf_views, p->err, p->err_len);
        if (!st && !(f->graf_views >= 1 && f->graf_views <= 100000))
            st = BAD(p, "graf.views", "%ld is outside [1, 100000]", f->graf_views);
    }
    if (!st) st = vec3(p, "meshes.colour", 0.0, 1.0, f->mesh_colour);
    if (st) return st;
    if (!(f->graf_radius[0] > 1.05 * f->graf_object_radius))
        return BAD(p, has_section(c, "graf.radius") ? "graf.radius" : "graf.object_radius",
                   "the camera (radius %g) must stay outside the object (radius %g)",
                   f->graf_radius[0], f->graf_object_radius);
    return GRAF_SUCCESS;
}

graf_status graf_scene_file_parse(const char *text, size_t len, const char *name,
                                  graf_scene_file *out, char *err, size_t err_len)
{
    if (!text || !out)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "scene_file_parse: NULL argument");
    if (!name) name = "<scene>";
    graf_config *cfg;
    graf_status st = graf_config_parse(text, len, name, &cfg, err, err_len);
    if (st) return st;
    graf_scene_file f = base_file();
    parse_ctx p = {cfg, name, err, err_len};
    st = parse(&p, &f);
    graf_config_free(cfg);
    if (!st) *out = f;
    return st;
}

graf_status graf_scene_file_load(const char *path, graf_scene_file *out, char *err, size_t err_len)
{
    unsigned char *data;
    size_t size;
    graf_status st = graf_io_read_file(path, &data, &size, err, err_len);
    if (st) return st;
    st = graf_scene_file_parse((const char *)data, size, path, out, err, err_len);
    free(data);
    return st;
}
