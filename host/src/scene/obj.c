/* obj.c — Wavefront OBJ triangles: v and f records, with errors that name
 * the file and line. */
#include "scene_internal.h"

#include <errno.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Statements that are valid OBJ but carry nothing a silhouette needs. */
static const char *const ignored[] = {
    "vt", "vn", "vp", "o", "g", "s", "usemtl", "mtllib", "l", "p", "cstype", "deg", "bmat",
    "step", "curv", "curv2", "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con", "mg",
    "bevel", "c_interp", "d_interp", "lod", "usemap", "maplib", "shadow_obj", "trace_obj",
    "ctech", "stech", NULL};

typedef struct obj_state {
    const char *path;
    int line;
    double *v; /* [nv, 3] */
    size_t nv, cap;
    size_t faces;
    char *err;
    size_t err_len;
} obj_state;

#define OBJ_FAIL(o, ...)                                                                           \
    graf_io_fail((o)->err, (o)->err_len, GRAF_ERROR_PARSE, __VA_ARGS__)

static char *next_token(char **p)
{
    char *s = *p;
    while (*s == ' ' || *s == '\t' || *s == '\r') ++s;
    if (!*s) {
        *p = s;
        return NULL;
    }
    char *t = s;
    while (*s && *s != ' ' && *s != '\t' && *s != '\r') ++s;
    if (*s) *s++ = '\0';
    *p = s;
    return t;
}

static graf_status vertex(obj_state *o, char *rest)
{
    double x[7];
    int n = 0;
    for (char *tok; (tok = next_token(&rest));) {
        if (n == 7) return OBJ_FAIL(o, "%s:%d: vertex has more than 7 numbers", o->path, o->line);
        char *end;
        errno = 0;
        x[n] = strtod(tok, &end);
        char shown[GRAF_IO_SHOWN];
        if (*end || end == tok || errno == ERANGE || !isfinite(x[n]))
            return OBJ_FAIL(o, "%s:%d: vertex coordinate '%s' is not a finite number", o->path,
                            o->line, graf_io_shown(tok, shown));
        ++n;
    }
    /* x y z, optionally w, or x y z r g b (vertex colours), optionally w */
    if (n != 3 && n != 4 && n != 6 && n != 7)
        return OBJ_FAIL(o, "%s:%d: vertex needs 3 coordinates, has %d numbers", o->path, o->line, n);
    if (n == 4 || n == 7) {
        double w = x[n - 1];
        if (!(w != 0.0))
            return OBJ_FAIL(o, "%s:%d: vertex weight w is 0", o->path, o->line);
        x[0] /= w; x[1] /= w; x[2] /= w;
    }
    if (o->nv == o->cap) {
        size_t cap = o->cap ? 2 * o->cap : 1024;
        double *p = realloc(o->v, cap * 3 * sizeof *p);
        if (!p) return graf_io_fail(o->err, o->err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY,
                                    "%s:%d: out of memory", o->path, o->line);
        o->v = p;
        o->cap = cap;
    }
    memcpy(o->v + 3 * o->nv++, x, 3 * sizeof *x);
    return GRAF_SUCCESS;
}

/* "i", "i/j", "i//k", "i/j/k" → 0-based vertex index. */
static graf_status face_index(obj_state *o, const char *tok, size_t *out)
{
    char *end;
    errno = 0;
    long i = strtol(tok, &end, 10);
    char shown[GRAF_IO_SHOWN];
    if (end == tok || errno == ERANGE || (*end && *end != '/'))
        return OBJ_FAIL(o, "%s:%d: face vertex '%s' is not an index", o->path, o->line, graf_io_shown(tok, shown));
    for (const char *q = end; *q; ++q)
        if (!((*q >= '0' && *q <= '9') || *q == '/' || *q == '-'))
            return OBJ_FAIL(o, "%s:%d: face vertex '%s' is not an index", o->path, o->line,
                            graf_io_shown(tok, shown));
    long k = i > 0 ? i - 1 : (long)o->nv + i; /* negative: relative to the end */
    if (i == 0 || k < 0 || (size_t)k >= o->nv)
        return OBJ_FAIL(o, "%s:%d: vertex index %ld out of range (%zu vertices so far)", o->path,
                        o->line, i, o->nv);
    *out = (size_t)k;
    return GRAF_SUCCESS;
}

static graf_status face(obj_state *o, graf_scene *s, char *rest, const double rgb[3])
{
    size_t first = 0, prev = 0, count = 0;
    for (char *tok; (tok = next_token(&rest));) {
        size_t k = 0;
        graf_status st = face_index(o, tok, &k);
        if (st) return st;
        if (count == 0) first = k;
        if (count >= 2) { /* fan */
            double v[9];
            memcpy(v, o->v + 3 * first, 3 * sizeof *v);
            memcpy(v + 3, o->v + 3 * prev, 3 * sizeof *v);
            memcpy(v + 6, o->v + 3 * k, 3 * sizeof *v);
            st = graf_scene_add_triangle(s, v, rgb);
            if (st) return graf_io_fail(o->err, o->err_len, st, "%s:%d: %s", o->path, o->line,
                                        graf_status_string(st));
        }
        prev = k;
        ++count;
    }
    if (count < 3)
        return OBJ_FAIL(o, "%s:%d: face needs at least 3 vertices, has %zu", o->path, o->line, count);
    o->faces++;
    return GRAF_SUCCESS;
}

graf_status graf_scene_load_obj(graf_scene *s, const char *path, const double rgb[3], char *err,
                                size_t err_len)
{
    if (!s || !path || !rgb)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "scene_load_obj: NULL argument");
    for (int k = 0; k < 3; ++k)
        if (!(rgb[k] >= 0.0 && rgb[k] <= 1.0))
            return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                                "scene_load_obj: rgb[%d] = %g is outside [0, 1]", k, rgb[k]);
    unsigned char *data;
    size_t size;
    graf_status st = graf_io_read_file(path, &data, &size, err, err_len);
    if (st) return st;
    obj_state o = {.path = path, .err = err, .err_len = err_len};
    const size_t items_before = s->count;
    char *p = (char *)data, *stop = (char *)data + size;
    while (!st && p < stop) {
        char *eol = memchr(p, '\n', (size_t)(stop - p));
        if (!eol) eol = stop;
        *eol = '\0';
        ++o.line;
        if (memchr(p, '\0', (size_t)(eol - p)) != NULL) {
            st = OBJ_FAIL(&o, "%s:%d: NUL byte (not a text file)", path, o.line);
            break;
        }
        char *hash = strchr(p, '#');
        if (hash) *hash = '\0';
        char *rest = p, *kw = next_token(&rest);
        if (kw) {
            if (strcmp(kw, "v") == 0) {
                st = vertex(&o, rest);
            } else if (strcmp(kw, "f") == 0 || strcmp(kw, "fo") == 0) {
                st = face(&o, s, rest, rgb);
            } else {
                int known = 0;
                for (const char *const *q = ignored; *q && !known; ++q) known = strcmp(*q, kw) == 0;
                if (!known) st = OBJ_FAIL(&o, "%s:%d: unknown statement '%.32s'", path, o.line, kw);
            }
        }
        p = eol + 1;
    }
    if (!st && o.faces == 0) st = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s: no faces", path);
    if (st) s->count = items_before; /* all or nothing */
    free(o.v);
    free(data);
    return st;
}
