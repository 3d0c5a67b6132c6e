/* scene_internal.h — what the files in host/src/scene/ share. */
#ifndef GRAF_SCENE_INTERNAL_H
#define GRAF_SCENE_INTERNAL_H

#include "../internal.h"
#include "../io/files.h"
#include "graf_cl/scene.h"

#include <stdint.h>

#define GRAF_PI 3.14159265358979323846

struct graf_scene {
    double *items; /* [count, GRAF_SCENE_ITEM_STRIDE] */
    size_t count, capacity;
};

/* Appends one item record (its id is set to its index). */
graf_status graf_scene_push(graf_scene *s, const double rec[GRAF_SCENE_ITEM_STRIDE]);
/* Exact axis-aligned bounds of one item record. */
void graf_scene_item_bounds(const double *item, double lo[3], double hi[3]);
/* Bounds [x0, x1] × [y0, y1] on the z = −1 plane of the camera of every
 * item's outline (box corners, cylinder caps as circumscribed 64-gons,
 * triangle vertices). Every point must lie in front of the camera:
 * GRAF_ERROR_INVALID_ARGUMENT otherwise. */
graf_status graf_scene_project_bounds(const graf_scene *s, const graf_camera *cam, double b[4]);

/* splitmix64: a tiny, portable, seedable generator; the same numbers on
 * every machine, which is what makes datasets reproducible. */
typedef struct scene_rng {
    uint64_t state;
} scene_rng;

static inline uint64_t scene_rng_next(scene_rng *r)
{
    uint64_t z = (r->state += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

/* A generator for stream `index` of family `seed` (independent streams). */
static inline scene_rng scene_rng_seed(uint64_t seed, uint64_t stream, uint64_t index)
{
    scene_rng r = {seed ^ 0x243F6A8885A308D3ull};
    r.state ^= scene_rng_next(&r) + stream * 0x9E3779B97F4A7C15ull;
    r.state ^= scene_rng_next(&r) + index * 0xD1B54A32D192ED03ull;
    scene_rng_next(&r);
    return r;
}

/* Uniform in [0, 1) with 53 random bits. */
static inline double scene_rng_uniform(scene_rng *r)
{
    return (double)(scene_rng_next(r) >> 11) * 0x1.0p-53;
}

static inline double scene_rng_range(scene_rng *r, double lo, double hi)
{
    return lo + (hi - lo) * scene_rng_uniform(r);
}

#define SCENE_RNG_STREAM_CHAIRS 1u
#define SCENE_RNG_STREAM_POSES 2u
#define SCENE_RNG_STREAM_COLOURS 3u

#endif
