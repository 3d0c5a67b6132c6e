/* generator_early_stop.c — early ray termination for rendering
 * (graf_generator_config.early_stop_transmittance = ε > 0).
 *
 * A chunk's points are marched in blocks of GRAF_EARLY_STOP_BLOCK samples.
 * Before each block the rays still alive (transmittance T ≥ ε after the
 * samples so far) are compacted: their points and view directions are packed
 * into the MLP's input buffers, so a block costs R_alive · block points, and
 * a ray that is already opaque costs nothing more. Samples never evaluated
 * are empty space in the composite (σ_raw = 0: α = 0, weight 0), and the
 * ordinary compositing kernel renders the whole chunk at the end.
 *
 * Why the error is bounded by ε: the composite of a ray is Σ_k w_k c_k with
 * w_k = α_k T_k; skipping every sample from k0 on drops Σ_{k≥k0} w_k ≤ T_k0
 * (up to GRAF's 1e-10 per sample) of weight. Colours lie in [0, 1], so rgb
 * moves by less than T_k0 < ε (with a white background too: the dropped
 * weight's colour is replaced by white), acc by less than ε and depth by less
 * than ε·far. T is walked on the host in double, with the compositing
 * kernel's formula for the mode in use (compositing.cl).
 *
 * The compaction is done on the host (read back, pack, write): it is a copy
 * of R·block·3 floats per block, small beside the MLP's R·block·width² work,
 * and free on a CPU device where the buffers are host memory. */
#include "generator_internal.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef struct march {
    float *pts, *dirs, *z, *raw, *block_pts, *block_dirs, *block_raw;
    double *trans, *optical_depth, *dnorm;
    size_t *alive;
} march;

static void march_free(march *m)
{
    free(m->pts);
    free(m->dirs);
    free(m->z);
    free(m->raw);
    free(m->block_pts);
    free(m->block_dirs);
    free(m->block_raw);
    free(m->trans);
    free(m->optical_depth);
    free(m->dnorm);
    free(m->alive);
}

static graf_status read_buf(graf_generator *g, cl_mem buf, size_t off_elems, size_t elems, float *host, const char *what)
{
    cl_int e = clEnqueueReadBuffer(graf_context_queue(g->ctx), buf, CL_TRUE, off_elems * sizeof(float),
                                   elems * sizeof(float), host, 0, NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(g->ctx, (graf_status)e, "generator early stop: reading %s", what);
}

static graf_status write_buf(graf_generator *g, cl_mem buf, size_t elems, const float *host, const char *what)
{
    cl_int e = clEnqueueWriteBuffer(graf_context_queue(g->ctx), buf, CL_TRUE, 0, elems * sizeof(float), host, 0,
                                    NULL, NULL);
    return e == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(g->ctx, (graf_status)e, "generator early stop: writing %s", what);
}

/* T after sample k of ray r, as compositing.cl walks it: GRAF's cumprod of
 * (exp(−σδ) + 1e−10), or exp(−Σσδ) in the stable mode. */
static void step_transmittance(const graf_generator *g, march *m, size_t r, size_t k, size_t Ns, float sigma_raw)
{
    double sigma = sigma_raw > 0 ? (double)sigma_raw : 0.0;
    int last = k + 1 == Ns;
    double delta = (last ? 1e10 : (double)m->z[r * Ns + k + 1] - (double)m->z[r * Ns + k]) * m->dnorm[r];
    double x = sigma * delta;
    if (g->cfg.stable_compositing) {
        m->optical_depth[r] += x;
        m->trans[r] = last && sigma > 0 ? 0.0 : exp(-m->optical_depth[r]);
    } else {
        m->trans[r] *= exp(-x) + 1e-10;
    }
}

graf_status gen_early_stop_chunk(graf_generator *g, graf_generator *net, const graf_generator_batch *bt,
                                 const gen_chunk *c, const graf_tensor *rgb_all, int with_maps, size_t Ns, cl_mem zbuf)
{
    const size_t R = c->R, block = GRAF_EARLY_STOP_BLOCK, ray0 = c->b * c->rays + c->r0;
    const double eps = g->cfg.early_stop_transmittance;
    march m = {0};
    m.pts = malloc(R * Ns * 3 * sizeof *m.pts);
    m.dirs = malloc(R * 3 * sizeof *m.dirs);
    m.z = malloc(R * Ns * sizeof *m.z);
    m.raw = calloc(R * Ns * 4, sizeof *m.raw); /* σ_raw = 0 where never evaluated: empty space */
    m.block_pts = malloc(R * block * 3 * sizeof *m.block_pts);
    m.block_dirs = malloc(R * 3 * sizeof *m.block_dirs);
    m.block_raw = malloc(R * block * 4 * sizeof *m.block_raw);
    m.trans = malloc(R * sizeof *m.trans);
    m.optical_depth = calloc(R, sizeof *m.optical_depth);
    m.dnorm = malloc(R * sizeof *m.dnorm);
    m.alive = malloc(R * sizeof *m.alive);
    graf_status st = GRAF_SUCCESS;
    if (!m.pts || !m.dirs || !m.z || !m.raw || !m.block_pts || !m.block_dirs || !m.block_raw || !m.trans ||
        !m.optical_depth || !m.dnorm || !m.alive)
        st = graf_fail(g->ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "generator early stop: %zu rays of %zu samples", R, Ns);
    float *rays_d = m.block_pts; /* |d| per ray, read through the block buffer before it is used */
    if (!st) st = read_buf(g, net->pts, 0, R * Ns * 3, m.pts, "points");
    if (!st) st = read_buf(g, net->viewdirs, 0, R * 3, m.dirs, "view directions");
    if (!st) st = read_buf(g, zbuf, 0, R * Ns, m.z, "depths");
    if (!st) st = read_buf(g, g->rays_d, ray0 * 3, R * 3, rays_d, "ray directions");
    if (st) {
        march_free(&m);
        return st;
    }
    for (size_t r = 0; r < R; ++r) {
        const float *d = rays_d + r * 3;
        m.dnorm[r] = sqrt((double)d[0] * d[0] + (double)d[1] * d[1] + (double)d[2] * d[2]);
        m.trans[r] = 1.0;
    }

    for (size_t k0 = 0; k0 < Ns && !st; k0 += block) {
        size_t nb = Ns - k0 < block ? Ns - k0 : block, n_alive = 0;
        for (size_t r = 0; r < R; ++r)
            if (m.trans[r] >= eps) m.alive[n_alive++] = r;
        if (!n_alive) break;
        for (size_t a = 0; a < n_alive; ++a) {
            size_t r = m.alive[a];
            memcpy(m.block_pts + a * nb * 3, m.pts + (r * Ns + k0) * 3, nb * 3 * sizeof *m.pts);
            memcpy(m.block_dirs + a * 3, m.dirs + r * 3, 3 * sizeof *m.dirs);
        }
        gen_chunk live = {c->b, c->r0, n_alive, c->rays};
        st = write_buf(g, net->pts, n_alive * nb * 3, m.block_pts, "block points");
        if (!st) st = write_buf(g, net->viewdirs, n_alive * 3, m.block_dirs, "block view directions");
        if (!st) st = gen_chunk_mlp(net, bt, &live, nb);
        if (!st) st = read_buf(g, net->raw, 0, n_alive * nb * 4, m.block_raw, "block raw");
        if (st) break;
        g->points_evaluated += n_alive * nb;
        for (size_t a = 0; a < n_alive; ++a) {
            size_t r = m.alive[a];
            memcpy(m.raw + (r * Ns + k0) * 4, m.block_raw + a * nb * 4, nb * 4 * sizeof *m.raw);
            for (size_t k = 0; k < nb; ++k) step_transmittance(g, &m, r, k0 + k, Ns, m.block_raw[(a * nb + k) * 4 + 3]);
        }
    }
    if (!st) st = write_buf(g, net->raw, R * Ns * 4, m.raw, "raw");
    if (!st) st = gen_chunk_composite(g, bt, c, rgb_all, with_maps, Ns, zbuf, net->raw);
    march_free(&m);
    return st;
}
