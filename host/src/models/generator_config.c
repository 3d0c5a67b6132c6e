/* generator_config.c — a network's shape from a checkpoint's tensors. */
#include "generator_internal.h"
#include "../io/files.h"

#include <stdio.h>
#include <string.h>

static const graf_file_tensor *tensor(const graf_safetensors *st, const char *prefix, const char *name)
{
    char full[160];
    snprintf(full, sizeof full, "%s.%s", prefix, name);
    return graf_safetensors_find(st, full);
}

static int is_matrix(const graf_file_tensor *t) { return t && t->ndim == 2; }

graf_status graf_generator_config_from_checkpoint(const graf_safetensors *st, const char *prefix,
                                                  graf_generator_config *cfg, char *err, size_t err_len)
{
    if (!st || !prefix || !cfg) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "config_from_checkpoint: NULL argument");
    const graf_file_tensor *w0 = tensor(st, prefix, "pts_linears.0.weight");
    if (!is_matrix(w0))
        return graf_io_fail(err, err_len, GRAF_ERROR_MISSING, "checkpoint has no 2-D '%s.pts_linears.0.weight'", prefix);
    size_t width = w0->shape[0], in_pts = w0->shape[1];
    unsigned depth = 1;
    int skip = -1;
    char name[64];
    for (;; ++depth) {
        snprintf(name, sizeof name, "pts_linears.%u.weight", depth);
        const graf_file_tensor *w = tensor(st, prefix, name);
        if (!w) break;
        if (depth >= GEN_MAX_DEPTH)
            return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s: more than %d trunk layers", prefix, GEN_MAX_DEPTH);
        if (!is_matrix(w) || w->shape[0] != width || (w->shape[1] != width && w->shape[1] != width + in_pts))
            return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH,
                                "'%s.%s' must be [%zu, %zu] or [%zu, %zu] (a skip layer)", prefix, name, width, width, width,
                                width + in_pts);
        if (w->shape[1] == width + in_pts && width + in_pts != width) {
            if (skip >= 0)
                return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s: more than one skip layer (%d and %u)", prefix, skip,
                                    depth - 1);
            skip = (int)depth - 1;
        }
    }
    const graf_file_tensor *wv = tensor(st, prefix, "views_linears.0.weight");
    const graf_file_tensor *wr = tensor(st, prefix, "rgb_linear.weight");
    const graf_file_tensor *wa = tensor(st, prefix, "alpha_linear.weight");
    const graf_file_tensor *wf = tensor(st, prefix, "feature_linear.weight");
    if (!is_matrix(wv) || !is_matrix(wr) || !is_matrix(wa) || !is_matrix(wf))
        return graf_io_fail(err, err_len, GRAF_ERROR_MISSING,
                            "checkpoint lacks one of '%s.views_linears.0.weight', rgb_linear, alpha_linear, feature_linear "
                            "(a GRAF generator always has the view branch)", prefix);
    if (wv->shape[1] < width)
        return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH, "'%s.views_linears.0.weight' has fewer inputs than the trunk width",
                            prefix);
    size_t width_views = wv->shape[0], in_views = wv->shape[1] - width;
    if (wr->shape[0] != 3 || wr->shape[1] != width_views || wa->shape[0] != 1 || wa->shape[1] != width ||
        wf->shape[0] != width || wf->shape[1] != width)
        return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH, "%s: head shapes disagree with trunk width %zu and colour width %zu",
                            prefix, width, width_views);

    /* The inputs: the encodings' widths follow from multires (kept from cfg),
     * what remains of each input is that part of the latent code. */
    size_t pe_x = 3 + 6 * (size_t)cfg->multires, pe_d = cfg->use_viewdirs ? 3 + 6 * (size_t)cfg->multires_views : 0;
    if (in_pts < pe_x || in_views < pe_d)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG,
                            "%s: the checkpoint's inputs are %zu (points) and %zu (views) wide, narrower than the encodings "
                            "(multires %u → %zu, multires_views %u → %zu)",
                            prefix, in_pts, in_views, cfg->multires, pe_x, cfg->multires_views, pe_d);
    cfg->z_dim = (unsigned)(in_pts - pe_x + in_views - pe_d);
    cfg->dim_appearance = (unsigned)(in_views - pe_d);
    cfg->depth = depth;
    cfg->width = (unsigned)width;
    cfg->width_views = (unsigned)width_views;
    cfg->skip = skip;
    return GRAF_SUCCESS;
}
