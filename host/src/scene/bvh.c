/* bvh.c — a bounding volume hierarchy over scene items, flattened
 * depth-first for the kernel's iterative traversal (layout in scene.h). */
#include "scene_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct keyed {
    double key;
    size_t idx;
} keyed;

typedef struct builder {
    const graf_scene *scene;
    double *lo, *hi, *cen; /* per item, [n, 3] */
    size_t *order;         /* items in leaf order */
    size_t n_order;
    keyed *scratch;
    double *nodes;
    int32_t *links;
    size_t n_nodes, cap_nodes;
    unsigned leaf_size;
    double pad;
    int depth;
} builder;

static int by_key(const void *a, const void *b)
{
    const keyed *x = a, *y = b;
    if (x->key != y->key) return x->key < y->key ? -1 : 1;
    return x->idx < y->idx ? -1 : (x->idx > y->idx); /* ties by index: deterministic */
}

static graf_status new_node(builder *b, size_t *out)
{
    if (b->n_nodes == b->cap_nodes) {
        size_t cap = b->cap_nodes ? 2 * b->cap_nodes : 64;
        double *n = realloc(b->nodes, cap * 6 * sizeof *n);
        if (!n) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
        b->nodes = n;
        int32_t *l = realloc(b->links, cap * 2 * sizeof *l);
        if (!l) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
        b->links = l;
        b->cap_nodes = cap;
    }
    *out = b->n_nodes++;
    return GRAF_SUCCESS;
}

static graf_status build(builder *b, size_t *idx, size_t n, int depth, size_t *out)
{
    size_t me;
    graf_status st = new_node(b, &me);
    if (st) return st;
    if (depth + 1 > b->depth) b->depth = depth + 1;
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    double clo[3] = {INFINITY, INFINITY, INFINITY}, chi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < n; ++i)
        for (int k = 0; k < 3; ++k) {
            lo[k] = fmin(lo[k], b->lo[3 * idx[i] + k]);
            hi[k] = fmax(hi[k], b->hi[3 * idx[i] + k]);
            clo[k] = fmin(clo[k], b->cen[3 * idx[i] + k]);
            chi[k] = fmax(chi[k], b->cen[3 * idx[i] + k]);
        }
    for (int k = 0; k < 3; ++k) {
        b->nodes[6 * me + k] = lo[k] - b->pad;
        b->nodes[6 * me + 3 + k] = hi[k] + b->pad;
    }
    int axis = 0;
    for (int k = 1; k < 3; ++k)
        if (chi[k] - clo[k] > chi[axis] - clo[axis]) axis = k;
    if (n <= b->leaf_size || depth + 1 >= GRAF_SCENE_MAX_DEPTH || !(chi[axis] > clo[axis])) {
        b->links[2 * me] = (int32_t)b->n_order;
        b->links[2 * me + 1] = (int32_t)n;
        for (size_t i = 0; i < n; ++i) b->order[b->n_order++] = idx[i];
        *out = me;
        return GRAF_SUCCESS;
    }
    for (size_t i = 0; i < n; ++i) b->scratch[i] = (keyed){b->cen[3 * idx[i] + axis], idx[i]};
    qsort(b->scratch, n, sizeof *b->scratch, by_key);
    for (size_t i = 0; i < n; ++i) idx[i] = b->scratch[i].idx;
    size_t mid = n / 2, left, right;
    st = build(b, idx, mid, depth + 1, &left);
    if (!st) st = build(b, idx + mid, n - mid, depth + 1, &right);
    if (st) return st;
    (void)left; /* always me + 1: depth-first */
    b->links[2 * me] = (int32_t)right;
    b->links[2 * me + 1] = -1 - axis;
    *out = me;
    return GRAF_SUCCESS;
}

graf_status graf_bvh_build(const graf_scene *s, unsigned leaf_size, graf_bvh *out, char *err,
                           size_t err_len)
{
    if (!s || !out) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "bvh_build: NULL argument");
    memset(out, 0, sizeof *out);
    if (leaf_size < 1 || leaf_size > 255)
        return graf_io_fail(err, err_len, GRAF_ERROR_INVALID_ARGUMENT,
                            "bvh_build: leaf_size %u must be in 1 … 255", leaf_size);
    const size_t n = s->count;
    if (n == 0) return GRAF_SUCCESS;
    builder b = {.scene = s, .leaf_size = leaf_size};
    b.lo = malloc(3 * n * sizeof *b.lo);
    b.hi = malloc(3 * n * sizeof *b.hi);
    b.cen = malloc(3 * n * sizeof *b.cen);
    b.order = malloc(n * sizeof *b.order);
    b.scratch = malloc(n * sizeof *b.scratch);
    size_t *idx = malloc(n * sizeof *idx);
    graf_status st = GRAF_SUCCESS;
    if (!b.lo || !b.hi || !b.cen || !b.order || !b.scratch || !idx) {
        st = GRAF_ERROR_OUT_OF_HOST_MEMORY;
        goto done;
    }
    double big = 0.0, glo[3] = {INFINITY, INFINITY, INFINITY}, ghi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < n; ++i) {
        graf_scene_item_bounds(s->items + GRAF_SCENE_ITEM_STRIDE * i, b.lo + 3 * i, b.hi + 3 * i);
        for (int k = 0; k < 3; ++k) {
            b.cen[3 * i + k] = 0.5 * (b.lo[3 * i + k] + b.hi[3 * i + k]);
            big = fmax(big, fmax(fabs(b.lo[3 * i + k]), fabs(b.hi[3 * i + k])));
            glo[k] = fmin(glo[k], b.lo[3 * i + k]);
            ghi[k] = fmax(ghi[k], b.hi[3 * i + k]);
        }
        idx[i] = i;
    }
    double extent = fmax(ghi[0] - glo[0], fmax(ghi[1] - glo[1], ghi[2] - glo[2]));
    b.pad = 0x1.0p-16 * (big + extent);
    size_t root;
    st = build(&b, idx, n, 0, &root);
    if (st) goto done;
    out->items = malloc(n * GRAF_SCENE_ITEM_STRIDE * sizeof *out->items);
    if (!out->items) {
        st = GRAF_ERROR_OUT_OF_HOST_MEMORY;
        goto done;
    }
    for (size_t i = 0; i < n; ++i)
        memcpy(out->items + GRAF_SCENE_ITEM_STRIDE * i, s->items + GRAF_SCENE_ITEM_STRIDE * b.order[i],
               GRAF_SCENE_ITEM_STRIDE * sizeof *out->items);
    out->n_items = n;
    out->n_nodes = b.n_nodes;
    out->nodes = b.nodes;
    out->links = b.links;
    out->depth = b.depth;
    b.nodes = NULL;
    b.links = NULL;
done:
    free(b.lo);
    free(b.hi);
    free(b.cen);
    free(b.order);
    free(b.scratch);
    free(b.nodes);
    free(b.links);
    free(idx);
    if (st == GRAF_ERROR_OUT_OF_HOST_MEMORY)
        return graf_io_fail(err, err_len, st, "bvh_build: out of memory (%zu items)", n);
    return st;
}

void graf_bvh_free(graf_bvh *bvh)
{
    if (!bvh) return;
    free(bvh->items);
    free(bvh->nodes);
    free(bvh->links);
    memset(bvh, 0, sizeof *bvh);
}
