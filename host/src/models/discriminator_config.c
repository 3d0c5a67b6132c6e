/* discriminator_config.c — the discriminator's configuration, its layer
 * list (GRAF's Sequential), and its shape from a checkpoint. */
#include "discriminator_internal.h"
#include "../io/files.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

graf_discriminator_config graf_discriminator_config_default(void)
{
    graf_discriminator_config c;
    memset(&c, 0, sizeof c);
    c.imsize = 32;
    c.ndf = 64;
    c.nc = 3;
    c.dtype = GRAF_DTYPE_FLOAT32;
    c.sn_eps = 1e-12;
    c.in_eps = 1e-5;
    c.slope = 0.2;
    return c;
}

graf_status graf_discriminator_config_validate(const graf_discriminator_config *c, char *err, size_t err_len)
{
#define BAD(...) return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, __VA_ARGS__)
    if (!c) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "discriminator config is NULL");
    if (c->imsize != 16 && c->imsize != 32 && c->imsize != 64 && c->imsize != 128)
        BAD("discriminator: imsize %u must be 16, 32, 64 or 128", c->imsize);
    if (c->ndf < 1 || c->ndf > 4096) BAD("discriminator: ndf %u not in 1..4096", c->ndf);
    if (c->imsize == 128 && c->ndf % 2) BAD("discriminator: ndf %u must be even for imsize 128 (its first conv has ndf/2)", c->ndf);
    if (c->nc < 1 || c->nc > 64) BAD("discriminator: nc %u not in 1..64", c->nc);
    if (c->dtype != GRAF_DTYPE_FLOAT32 && c->dtype != GRAF_DTYPE_FLOAT64)
        BAD("discriminator: dtype %d is neither float32 nor float64", (int)c->dtype);
    if (!(c->sn_eps > 0) || !isfinite(c->sn_eps)) BAD("discriminator: sn_eps %g must be > 0 and finite", c->sn_eps);
    if (!(c->in_eps > 0) || !isfinite(c->in_eps)) BAD("discriminator: in_eps %g must be > 0 and finite", c->in_eps);
    if (!(c->slope >= 0 && c->slope <= 1)) BAD("discriminator: slope %g not in [0, 1]", c->slope);
#undef BAD
    return GRAF_SUCCESS;
}

/* GRAF's Sequential (graf.md §4) as convs; returns their number. */
size_t dsc_define(const graf_discriminator_config *c, dsc_conv *conv)
{
    size_t ndf = c->ndf, chans[DSC_MAX_CONVS + 1], stages;
    int norm[DSC_MAX_CONVS];
    if (c->imsize == 16) { /* libgraf_cl's CPU-sized patches: GRAF's 32 variant without its first stage */
        size_t ch[] = {c->nc, 4 * ndf, 8 * ndf};
        memcpy(chans, ch, sizeof ch);
        stages = 2;
    } else if (c->imsize == 32) {
        size_t ch[] = {c->nc, 2 * ndf, 4 * ndf, 8 * ndf};
        memcpy(chans, ch, sizeof ch);
        stages = 3;
    } else if (c->imsize == 64) {
        size_t ch[] = {c->nc, ndf, 2 * ndf, 4 * ndf, 8 * ndf};
        memcpy(chans, ch, sizeof ch);
        stages = 4;
    } else {
        size_t ch[] = {c->nc, ndf / 2, ndf, 2 * ndf, 4 * ndf, 8 * ndf};
        memcpy(chans, ch, sizeof ch);
        stages = 5;
    }
    for (size_t s = 0; s < stages; ++s) norm[s] = c->imsize <= 32 || s > 0;
    unsigned idx = 0;
    size_t side = c->imsize;
    for (size_t s = 0; s <= stages; ++s) {
        dsc_conv *v = &conv[s];
        memset(v, 0, sizeof *v);
        int last = s == stages;
        v->index = idx;
        v->cin = chans[s];
        v->cout = last ? 1 : chans[s + 1];
        v->stride = last ? 1 : 2;
        v->pad = last ? 0 : 1;
        v->in_side = side;
        v->out_side = last ? side - 3 : side / 2;
        v->has_norm = !last && norm[s];
        v->has_act = !last;
        v->act_index = idx + 1 + (unsigned)v->has_norm;
        snprintf(v->name[0], sizeof v->name[0], "main.%u.weight_orig", idx);
        snprintf(v->name[1], sizeof v->name[1], "main.%u.weight_u", idx);
        snprintf(v->name[2], sizeof v->name[2], "main.%u.weight_v", idx);
        idx += 2 + (unsigned)v->has_norm;
        side = v->out_side;
    }
    return stages + 1;
}


#define MAX_INDEX 32 /* Sequential indices searched for convs */

static const graf_file_tensor *find(const graf_safetensors *st, const char *prefix, unsigned i, const char *what)
{
    char name[160];
    snprintf(name, sizeof name, "%s.main.%u.%s", prefix, i, what);
    return graf_safetensors_find(st, name);
}

graf_status graf_discriminator_config_from_checkpoint(const graf_safetensors *st, const char *prefix,
                                                      graf_discriminator_config *cfg, char *err, size_t err_len)
{
    if (!st || !prefix || !cfg)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "discriminator_config_from_checkpoint: NULL argument");
    size_t convs = 0;
    for (unsigned i = 0; i < MAX_INDEX; ++i) convs += find(st, prefix, i, "weight_orig") != NULL;
    const unsigned imsize = convs == 3 ? 16 : convs == 4 ? 32 : convs == 5 ? 64 : convs == 6 ? 128 : 0;
    if (!imsize)
        return graf_io_fail(err, err_len, convs ? GRAF_ERROR_CONFIG : GRAF_ERROR_MISSING,
                            "checkpoint has %zu '%s.main.<i>.weight_orig' tensors; a GRAF discriminator has 3 (imsize 16), "
                            "4 (32), 5 (64) or 6 (128)", convs, prefix);
    const graf_file_tensor *w0 = find(st, prefix, 0, "weight_orig");
    if (!w0 || w0->ndim != 4 || w0->shape[2] != 4 || w0->shape[3] != 4)
        return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH, "'%s.main.0.weight_orig' must be [Cout, nc, 4, 4]", prefix);
    graf_discriminator_config c = *cfg;
    c.imsize = imsize;
    c.nc = (unsigned)w0->shape[1];
    /* the first conv has 4ndf (16), 2ndf (32), ndf (64) or ndf/2 (128) outputs */
    size_t first = w0->shape[0];
    size_t ndf = imsize == 16 ? first / 4 : imsize == 32 ? first / 2 : imsize == 64 ? first : first * 2;
    if ((imsize == 16 && first % 4) || (imsize == 32 && first % 2) || ndf < 1 || ndf > 4096)
        return graf_io_fail(err, err_len, GRAF_ERROR_SHAPE_MISMATCH, "'%s.main.0.weight_orig' has %zu outputs: no ndf fits imsize %u",
                            prefix, first, imsize);
    c.ndf = (unsigned)ndf;
    graf_status s = graf_discriminator_config_validate(&c, err, err_len);
    if (s) return s;
    dsc_conv conv[DSC_MAX_CONVS];
    size_t n = dsc_define(&c, conv);
    for (size_t k = 0; k < n; ++k) {
        const graf_file_tensor *w = find(st, prefix, conv[k].index, "weight_orig");
        if (!w || w->ndim != 4 || w->shape[0] != conv[k].cout || w->shape[1] != conv[k].cin || w->shape[2] != 4 ||
            w->shape[3] != 4)
            return graf_io_fail(err, err_len, w ? GRAF_ERROR_SHAPE_MISMATCH : GRAF_ERROR_MISSING,
                                "'%s.%s' must be [%zu, %zu, 4, 4] for imsize %u, ndf %zu%s", prefix, conv[k].name[0],
                                conv[k].cout, conv[k].cin, imsize, ndf, w ? "" : " (missing)");
    }
    *cfg = c;
    return GRAF_SUCCESS;
}
