/* conv.c — host wrappers of kernels/conv.cl (pygraf_cl/conv.py mirrors this). */
#include "../internal.h"

#define CONV_PACK_WG 64u      /* local size of the packing and bias kernels */
#define CONV_COLS_WG 16u      /* local size (dim 0) of conv2d_pack_cols */
#define CONV_TILE_WG 16u      /* local size (dim 1) of the register-tile packing kernel */
#define CONV_DEFAULT_WG_X 4u
#define CONV_MAX_INDEX 0xffffffffull /* the kernels index with 32-bit uint */

typedef struct geom {
    size_t N, Cin, H, W, Cout, KH, KW, sh, sw, ph, pw, OH, OW;
    unsigned tm, tn, wg;
    size_t Hp, Wp, PT, PL, OHp, OWp, cob, cib; /* derived, see make_geom */
    int dx_rows; /* the input gradient runs with lanes over row pixels (Cin < VW) */
    size_t col_blocks, OWq; /* rows mode: VW-column blocks per phase row, padded dy width */
    size_t Kp;              /* weight gradient: patch-matrix columns, Cin*KH*KW padded to tm */
} geom;

graf_conv2d_params graf_conv2d_params_make(unsigned stride, unsigned pad)
{
    graf_conv2d_params p = {stride, stride, pad, pad, 0, 0, 0};
    return p;
}

static unsigned vector_width(graf_dtype d) { return d == GRAF_DTYPE_FLOAT64 ? 8u : 16u; }

static size_t cdiv(size_t a, size_t b) { return (a + b - 1) / b; }

/* a*b*c*d ≤ CONV_MAX_INDEX, else 0 (so that sums of parts are checked too). */
static int product(size_t *out, size_t a, size_t b, size_t c, size_t d)
{
    unsigned long long v = 1, f[4] = {a, b, c, d};
    for (int i = 0; i < 4; ++i) {
        if (f[i] && v > CONV_MAX_INDEX / f[i]) return 0;
        v *= f[i];
    }
    *out = (size_t)v;
    return 1;
}


/* Workspace parts of each op, in elements; 0 when one overflows 32 bits. */
static int parts(const geom *g, graf_conv2d_op op, size_t out[2])
{
    int ok;
    switch (op) {
    case GRAF_CONV2D_FORWARD:
        ok = product(&out[0], g->N, g->Hp, g->Wp, g->Cin) &&
             product(&out[1], g->cob * g->tm, g->KH, g->KW, g->Cin);
        break;
    case GRAF_CONV2D_BACKWARD_INPUT:
        if (g->dx_rows) { /* padded NCHW dy only; the weight is read as it is */
            ok = product(&out[0], g->N, g->Cout, g->OHp, g->OWq);
            out[1] = 0;
        } else
            ok = product(&out[0], g->N, g->OHp, g->OWp, g->Cout) &&
                 product(&out[1], g->cib * g->tm, g->KH, g->KW, g->Cout);
        break;
    default: /* the patch matrix [Kp / tm][P][tm]; dy is read as it is */
        ok = product(&out[0], g->N, g->OH, g->OW, g->Kp);
        out[1] = 0;
        break;
    }
    return ok && out[0] <= CONV_MAX_INDEX - out[1];
}

/* Default tiling for an op whose lanes run over `lanes` channels (Cout for
 * the forward, Cin for the input gradient, Cin*KH*KW weight columns for the
 * weight gradient): up to 4
 * vectors of channels, no more than needed, and as many pixels as keep the
 * accumulators in registers (20 at 64 x 5 for float32). pygraf_cl/conv.py
 * default_tile is the same rule. */
static void default_tile(graf_dtype dtype, size_t lanes, unsigned *tm, unsigned *tn)
{
    static const unsigned pixels[4] = {8, 8, 6, 5};
    unsigned vw = vector_width(dtype);
    size_t vectors = cdiv(lanes, vw);
    if (vectors > 4) vectors = 4;
    *tm = vw * (unsigned)vectors;
    *tn = pixels[vectors - 1];
}

static graf_status make_geom(graf_context *ctx, const char *op, graf_conv2d_op which,
                             graf_dtype dtype, const size_t xs[4], const size_t ws[4],
                             const graf_conv2d_params *p, geom *g)
{
    if (!p) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: params is NULL", op);
    if (!graf_dtype_size(dtype))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: unknown dtype %d", op, (int)dtype);
    for (int i = 0; i < 4; ++i) {
        if (!xs[i] || !ws[i])
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                             "%s: empty shape (x dim %d = %zu, weight dim %d = %zu)", op, i, xs[i],
                             i, ws[i]);
        if (xs[i] > CONV_MAX_INDEX || ws[i] > CONV_MAX_INDEX)
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: dimension %d exceeds 2^32", op, i);
    }
    if (ws[1] != xs[1])
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: weight has %zu input channels, x has %zu", op, ws[1], xs[1]);
    if (!p->stride_h || !p->stride_w)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: stride must be >= 1, got %ux%u", op,
                         p->stride_h, p->stride_w);
    if (p->pad_h > 0xffffu || p->pad_w > 0xffffu)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: padding %ux%u out of range", op,
                         p->pad_h, p->pad_w);
    g->N = xs[0], g->Cin = xs[1], g->H = xs[2], g->W = xs[3];
    g->Cout = ws[0], g->KH = ws[2], g->KW = ws[3];
    g->sh = p->stride_h, g->sw = p->stride_w, g->ph = p->pad_h, g->pw = p->pad_w;
    if (g->H + 2 * g->ph < g->KH || g->W + 2 * g->pw < g->KW)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: kernel %zux%zu larger than the padded input %zux%zu", op, g->KH,
                         g->KW, g->H + 2 * g->ph, g->W + 2 * g->pw);
    g->OH = (g->H + 2 * g->ph - g->KH) / g->sh + 1;
    g->OW = (g->W + 2 * g->pw - g->KW) / g->sw + 1;

    unsigned vw = vector_width(dtype), dtm, dtn;
    g->dx_rows = g->Cin < vw;
    default_tile(dtype,
                 which == GRAF_CONV2D_FORWARD          ? g->Cout
                 : which == GRAF_CONV2D_BACKWARD_INPUT ? g->Cin
                                                       : g->Cin * g->KH * g->KW,
                 &dtm, &dtn);
    if (which == GRAF_CONV2D_FORWARD && g->Cin * g->KH * g->KW < 128 && dtm > 2 * vw) {
        dtm = 2 * vw; /* a short reduction: more, smaller tiles (measured on 3->128) */
        dtn = 8;
    }
    if (which == GRAF_CONV2D_BACKWARD_INPUT && g->dx_rows) { /* 4 rows x min(Cin, 8) channels */
        dtm = 4 * vw;
        dtn = g->Cin < 8 ? (unsigned)g->Cin : 8;
    }
    g->tm = p->tile_m ? p->tile_m : dtm;
    g->tn = p->tile_n ? p->tile_n : dtn;
    g->wg = p->wg_x ? p->wg_x : CONV_DEFAULT_WG_X;
    if (g->tm % vw || g->tm > 64 || g->tn > 64 || g->wg > 1024)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: tiling %u,%u,%u: tile_m must be a multiple of %u up to 64, tile_n "
                         "1..64, wg_x 1..1024", op, g->tm, g->tn, g->wg, vw);

    /* Packed input (forward, weight gradient): every tap of every output
     * pixel lands inside [Hp][Wp], with ph, pw zero rows/columns before. */
    g->Hp = (g->OH - 1) * g->sh + g->KH;
    g->Wp = (g->OW - 1) * g->sw + g->KW;
    /* Packed dy (input gradient): oh = (ih + ph - kh)/sh ranges from
     * -PT to (H - 1 + ph)/sh over all input pixels and taps. */
    g->PT = g->KH - 1 > g->ph ? (g->KH - 1 - g->ph) / g->sh : 0;
    g->PL = g->KW - 1 > g->pw ? (g->KW - 1 - g->pw) / g->sw : 0;
    size_t oh_end = (g->H - 1 + g->ph) / g->sh + 1, ow_end = (g->W - 1 + g->pw) / g->sw + 1;
    g->OHp = g->PT + (oh_end > g->OH ? oh_end : g->OH);
    g->OWp = g->PL + (ow_end > g->OW ? ow_end : g->OW);
    g->cob = cdiv(g->Cout, g->tm);
    g->cib = cdiv(g->Cin, g->tm);
    g->col_blocks = cdiv(cdiv(g->W, g->sw), vw);
    g->Kp = cdiv(g->Cin * g->KH * g->KW, g->tm) * g->tm;
    g->OWq = g->PL + (g->sw - 1 + g->pw) / g->sw + g->col_blocks * vw;

    size_t tmp[2], outn;
    for (int o = 0; o < 3; ++o)
        if (!parts(g, (graf_conv2d_op)o, tmp))
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: workspace exceeds 2^32 elements", op);
    if (!product(&outn, g->N, g->Cout, g->OH, g->OW) || !product(&outn, g->N, g->Cin, g->H, g->W) ||
        !product(&outn, g->Cout, g->Cin, g->KH, g->KW))
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: a tensor exceeds 2^32 elements", op);
    return GRAF_SUCCESS;
}

graf_status graf_conv2d_workspace_elements(graf_conv2d_op op, graf_dtype dtype,
                                           const size_t x_shape[4], const size_t w_shape[4],
                                           const graf_conv2d_params *params, size_t *elements)
{
    if (!x_shape || !w_shape || !elements)
        return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE,
                         "conv2d_workspace_elements: x_shape, w_shape and elements are required");
    if (op < GRAF_CONV2D_FORWARD || op > GRAF_CONV2D_BACKWARD_WEIGHT)
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "conv2d_workspace_elements: op %d",
                         (int)op);
    geom g;
    graf_status st =
        make_geom(NULL, "conv2d_workspace_elements", op, dtype, x_shape, w_shape, params, &g);
    if (st) return st;
    size_t p[2];
    parts(&g, op, p);
    *elements = p[0] + p[1];
    return GRAF_SUCCESS;
}

/* Validated, dense, 4-D (or, for dims == 1, 1-D) tensor of the given dtype. */
static graf_status check(graf_context *ctx, const char *op, const graf_tensor *t, const char *name,
                         int dims, graf_dtype dtype)
{
    graf_status st = graf_tensor_validate(ctx, t, name);
    if (st) return st;
    if (!graf_tensor_is_contiguous(t))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor '%s' must be dense", op, name);
    if (t->ndim != dims)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH, "%s: tensor '%s' must be %d-D, is %d-D", op,
                         name, dims, t->ndim);
    if (t->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor '%s' dtype differs from x's",
                         op, name);
    return GRAF_SUCCESS;
}

static graf_status check_shape(graf_context *ctx, const char *op, const graf_tensor *t,
                               const char *name, size_t a, size_t b, size_t c, size_t d)
{
    const size_t want[4] = {a, b, c, d};
    for (int i = 0; i < t->ndim; ++i)
        if (t->shape[i] != want[i])
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                             "%s: tensor '%s' dim %d is %zu, expected %zu", op, name, i,
                             t->shape[i], want[i]);
    return GRAF_SUCCESS;
}

static graf_status check_workspace(graf_context *ctx, const char *op, const graf_tensor *ws,
                                   graf_dtype dtype, const geom *g, graf_conv2d_op which,
                                   size_t p[2])
{
    graf_status st = graf_tensor_validate(ctx, ws, "workspace");
    if (st) return st;
    if (!graf_tensor_is_contiguous(ws))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor 'workspace' must be dense", op);
    if (ws->dtype != dtype)
        return graf_fail(ctx, GRAF_ERROR_DTYPE_MISMATCH, "%s: tensor 'workspace' dtype differs", op);
    parts(g, which, p);
    if (graf_tensor_numel(ws) < p[0] + p[1])
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: tensor 'workspace' has %zu elements, needs %zu", op,
                         graf_tensor_numel(ws), p[0] + p[1]);
    return GRAF_SUCCESS;
}

/* Sequential kernel-argument setter: stops at the first failure. */
typedef struct args {
    graf_context *ctx;
    cl_kernel k;
    const char *name;
    cl_uint i;
    graf_status st;
} args;

static void arg_u(args *a, size_t v)
{
    cl_uint x = (cl_uint)v;
    if (!a->st) a->st = graf_set_arg(a->ctx, a->k, a->name, a->i++, sizeof x, &x);
}

static void arg_mem(args *a, cl_mem buf, cl_ulong off)
{
    if (!a->st) a->st = graf_set_arg(a->ctx, a->k, a->name, a->i++, sizeof buf, buf ? &buf : NULL);
    if (!a->st) a->st = graf_set_arg(a->ctx, a->k, a->name, a->i++, sizeof off, &off);
}

static void arg_t(args *a, const graf_tensor *t) { arg_mem(a, t->buffer, graf_tensor_elem_offset(t)); }

/* An optional bias: a NULL buffer when there is none (has_bias = 0). */
static void arg_bias(args *a, const graf_tensor *b)
{
    if (b) arg_t(a, b);
    else arg_mem(a, NULL, 0);
}

static graf_status begin(graf_context *ctx, const graf_build_options *o, const char *name, args *a)
{
    a->ctx = ctx, a->name = name, a->i = 0;
    a->st = graf_get_kernel(ctx, "conv", o, name, &a->k);
    return a->st;
}

static graf_status launch(args *a, size_t g0, size_t g1, size_t local, cl_event *ev)
{
    if (a->st) return a->st;
    size_t global[2] = {graf_round_up(g0, local), g1}, loc[2] = {local, 1};
    return graf_enqueue(a->ctx, a->k, a->name, 2, global, loc, ev);
}

/* The work-group along dim 1 (local size 1 x local1): PoCL then does not try
 * to vectorise the vector code of the weight packs across work-items. */
static graf_status launch_dim1(args *a, size_t g0, size_t g1, size_t local1, cl_event *ev)
{
    if (a->st) return a->st;
    size_t global[2] = {g0, graf_round_up(g1, local1)}, loc[2] = {1, local1};
    return graf_enqueue(a->ctx, a->k, a->name, 2, global, loc, ev);
}

static graf_build_options options_for(graf_dtype dtype, const geom *g)
{
    graf_build_options o = graf_build_options_default();
    o.dtype = dtype;
    o.wg_x = g->wg;
    o.tile_m = g->tm;
    o.tile_n = g->tn;
    return o;
}

/* NCHW src [N][C][H][W] → dst [N][Hp][Wp][Cp], zero outside, at element
 * offset dst_off of the workspace buffer. With at least a vector's worth of
 * channels through register tiles, then the zero border / padding channels
 * by a second kernel if there are any (pygraf_cl/conv.py _pack_nhwc). */
static graf_status pack_nhwc(graf_context *ctx, const graf_build_options *o, const graf_tensor *src,
                             size_t N, size_t C, size_t H, size_t W, size_t Hp, size_t Wp,
                             size_t Cp, size_t pt, size_t pl, cl_mem dst, cl_ulong dst_off)
{
    args a;
    size_t vw = vector_width(o->dtype), pixels = N * Hp * Wp;
    if (C >= vw) {
        if (begin(ctx, o, "conv2d_pack_nhwc_tiles", &a)) return a.st;
        arg_u(&a, C), arg_u(&a, H), arg_u(&a, W), arg_u(&a, Hp), arg_u(&a, Wp), arg_u(&a, Cp);
        arg_u(&a, pt), arg_u(&a, pl);
        arg_t(&a, src), arg_mem(&a, dst, dst_off);
        if (a.st) return a.st;
        size_t global[3] = {cdiv(C, vw), graf_round_up(cdiv(H * W, vw), CONV_TILE_WG), N};
        size_t local[3] = {1, CONV_TILE_WG, 1};
        graf_status st = graf_enqueue(ctx, a.k, a.name, 3, global, local, NULL);
        if (st || (Hp == H && Wp == W && Cp == C && !pt && !pl)) return st;
        if (begin(ctx, o, "conv2d_pack_nhwc_fill", &a)) return a.st;
        arg_u(&a, pixels), arg_u(&a, C), arg_u(&a, H), arg_u(&a, W), arg_u(&a, Hp), arg_u(&a, Wp);
        arg_u(&a, Cp), arg_u(&a, pt), arg_u(&a, pl), arg_mem(&a, dst, dst_off);
        return launch(&a, pixels, 1, CONV_PACK_WG, NULL);
    }
    if (begin(ctx, o, "conv2d_pack_nhwc", &a)) return a.st;
    arg_u(&a, pixels), arg_u(&a, C), arg_u(&a, H), arg_u(&a, W), arg_u(&a, Hp), arg_u(&a, Wp);
    arg_u(&a, Cp), arg_u(&a, pt), arg_u(&a, pl);
    arg_t(&a, src), arg_mem(&a, dst, dst_off);
    return launch(&a, pixels, 1, CONV_PACK_WG, NULL);
}

/* A weight panel: work-items of one vector of lanes x one other channel;
 * lanes_padded = blocks * tile_m of the lane channels. */
static graf_status pack_weight(graf_context *ctx, const graf_build_options *o, const char *kernel,
                               const graf_tensor *w, const geom *g, size_t lanes_padded,
                               size_t others, cl_mem dst, cl_ulong dst_off)
{
    args a;
    if (begin(ctx, o, kernel, &a)) return a.st;
    arg_u(&a, g->Cout), arg_u(&a, g->Cin), arg_u(&a, g->KH), arg_u(&a, g->KW);
    arg_u(&a, lanes_padded);
    arg_t(&a, w), arg_mem(&a, dst, dst_off);
    return launch_dim1(&a, lanes_padded / vector_width(o->dtype), others, CONV_PACK_WG, NULL);
}

/* db [C] = sum of dy [N][C][P] over n and p. */
static graf_status backward_bias(graf_context *ctx, const graf_build_options *o, size_t N, size_t C,
                                 size_t P, const graf_tensor *dy, const graf_tensor *db,
                                 cl_event *ev)
{
    args b;
    if (begin(ctx, o, "conv2d_backward_bias", &b)) return b.st;
    arg_u(&b, N), arg_u(&b, C), arg_u(&b, P);
    arg_t(&b, dy), arg_t(&b, db);
    return launch(&b, C, 1, CONV_PACK_WG, ev);
}

static void shape4(const graf_tensor *t, size_t s[4])
{
    for (int i = 0; i < 4; ++i) s[i] = t->shape[i];
}

/* The three ops, named `op` in their errors (conv2d_* or the
 * conv_transpose2d_* op that runs them with the roles swapped). */
static graf_status forward_impl(const char *op, graf_context *ctx, const graf_tensor *x,
                                const graf_tensor *weight, const graf_tensor *bias,
                                const graf_tensor *y, const graf_conv2d_params *params,
                                const graf_tensor *workspace, cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_tensor_validate(ctx, x, "x");
    if (st) return st;
    graf_dtype dt = x->dtype;
    if ((st = check(ctx, op, x, "x", 4, dt)) || (st = check(ctx, op, weight, "weight", 4, dt)) ||
        (st = check(ctx, op, y, "y", 4, dt)) || (bias && (st = check(ctx, op, bias, "bias", 1, dt))))
        return st;
    size_t xs[4], ws[4], p[2];
    shape4(x, xs), shape4(weight, ws);
    geom g;
    if ((st = make_geom(ctx, op, GRAF_CONV2D_FORWARD, dt, xs, ws, params, &g))) return st;
    if ((st = check_shape(ctx, op, y, "y", g.N, g.Cout, g.OH, g.OW))) return st;
    if (bias && (st = check_shape(ctx, op, bias, "bias", g.Cout, 0, 0, 0))) return st;
    if ((st = check_workspace(ctx, op, workspace, dt, &g, GRAF_CONV2D_FORWARD, p))) return st;

    graf_build_options o = options_for(dt, &g);
    cl_ulong base = graf_tensor_elem_offset(workspace);
    if ((st = pack_nhwc(ctx, &o, x, g.N, g.Cin, g.H, g.W, g.Hp, g.Wp, g.Cin, g.ph, g.pw,
                        workspace->buffer, base)))
        return st;
    if ((st = pack_weight(ctx, &o, "conv2d_pack_weight_forward", weight, &g, g.cob * g.tm, g.Cin,
                          workspace->buffer, base + p[0])))
        return st;
    args a;
    if (begin(ctx, &o, "conv2d_forward", &a)) return a.st;
    arg_u(&a, g.N), arg_u(&a, g.Cin), arg_u(&a, g.Hp), arg_u(&a, g.Wp), arg_u(&a, g.Cout);
    arg_u(&a, g.OH), arg_u(&a, g.OW), arg_u(&a, g.KH), arg_u(&a, g.KW), arg_u(&a, g.sh);
    arg_u(&a, g.sw), arg_u(&a, bias != NULL);
    arg_mem(&a, workspace->buffer, base), arg_mem(&a, workspace->buffer, base + p[0]);
    arg_bias(&a, bias), arg_t(&a, y);
    return launch(&a, cdiv(g.N * g.OH * g.OW, g.tn), g.cob, g.wg, ev);
}

/* bias [Cin] (may be NULL) is added to dx in the compute kernel's store. */
static graf_status backward_input_impl(const char *op, graf_context *ctx, const graf_tensor *dy,
                                       const graf_tensor *weight, const graf_tensor *bias,
                                       const graf_tensor *dx, const graf_conv2d_params *params,
                                       const graf_tensor *workspace, cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_tensor_validate(ctx, dy, "dy");
    if (st) return st;
    graf_dtype dt = dy->dtype;
    if ((st = check(ctx, op, dy, "dy", 4, dt)) || (st = check(ctx, op, weight, "weight", 4, dt)) ||
        (st = check(ctx, op, dx, "dx", 4, dt)) ||
        (bias && (st = check(ctx, op, bias, "bias", 1, dt))))
        return st;
    size_t xs[4], ws[4], p[2];
    shape4(dx, xs), shape4(weight, ws);
    geom g;
    if ((st = make_geom(ctx, op, GRAF_CONV2D_BACKWARD_INPUT, dt, xs, ws, params, &g))) return st;
    if ((st = check_shape(ctx, op, dy, "dy", g.N, g.Cout, g.OH, g.OW))) return st;
    if (bias && (st = check_shape(ctx, op, bias, "bias", g.Cin, 0, 0, 0))) return st;
    if ((st = check_workspace(ctx, op, workspace, dt, &g, GRAF_CONV2D_BACKWARD_INPUT, p))) return st;

    graf_build_options o = options_for(dt, &g);
    cl_ulong base = graf_tensor_elem_offset(workspace);
    if (g.dx_rows) { /* few input channels: lanes over the pixels of a row */
        args pk;
        size_t rows = g.N * g.Cout * g.OHp;
        if (begin(ctx, &o, "conv2d_pack_nchw", &pk)) return pk.st;
        arg_u(&pk, rows), arg_u(&pk, g.OH), arg_u(&pk, g.OW), arg_u(&pk, g.OHp), arg_u(&pk, g.OWq);
        arg_u(&pk, g.PT), arg_u(&pk, g.PL), arg_t(&pk, dy), arg_mem(&pk, workspace->buffer, base);
        if ((st = launch(&pk, rows, 1, CONV_PACK_WG, NULL))) return st;
        size_t hc = cdiv(g.H, g.sh), nrb = cdiv(hc, g.tm / vector_width(dt));
        size_t items = g.sh * g.sw * g.N * nrb * g.col_blocks;
        if (items > CONV_MAX_INDEX)
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: too many work-items", op);
        args a;
        if (begin(ctx, &o, "conv2d_backward_input_rows", &a)) return a.st;
        arg_u(&a, g.N), arg_u(&a, g.Cin), arg_u(&a, g.H), arg_u(&a, g.W), arg_u(&a, g.Cout);
        arg_u(&a, g.OHp), arg_u(&a, g.OWq), arg_u(&a, g.KH), arg_u(&a, g.KW), arg_u(&a, g.sh);
        arg_u(&a, g.sw), arg_u(&a, g.ph), arg_u(&a, g.pw), arg_u(&a, g.PT), arg_u(&a, g.PL);
        arg_u(&a, hc), arg_u(&a, nrb), arg_u(&a, g.col_blocks), arg_u(&a, bias != NULL);
        arg_mem(&a, workspace->buffer, base), arg_t(&a, weight);
        arg_bias(&a, bias), arg_t(&a, dx);
        return launch(&a, items, cdiv(g.Cin, g.tn), g.wg, ev);
    }
    if ((st = pack_nhwc(ctx, &o, dy, g.N, g.Cout, g.OH, g.OW, g.OHp, g.OWp, g.Cout, g.PT, g.PL,
                        workspace->buffer, base)))
        return st;
    if ((st = pack_weight(ctx, &o, "conv2d_pack_weight_backward_input", weight, &g, g.cib * g.tm,
                          g.Cout, workspace->buffer, base + p[0])))
        return st;
    /* Work-items: (phase class, tile of tile_n pixels of the class in (n, row, column) order). */
    size_t hc = cdiv(g.H, g.sh), wc = cdiv(g.W, g.sw), nqb = cdiv(g.N * hc * wc, g.tn);
    size_t items = g.sh * g.sw * nqb;
    if (items > CONV_MAX_INDEX)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: too many work-items", op);
    args a;
    if (begin(ctx, &o, "conv2d_backward_input", &a)) return a.st;
    arg_u(&a, g.N), arg_u(&a, g.Cin), arg_u(&a, g.H), arg_u(&a, g.W), arg_u(&a, g.Cout);
    arg_u(&a, g.OHp), arg_u(&a, g.OWp), arg_u(&a, g.KH), arg_u(&a, g.KW), arg_u(&a, g.sh);
    arg_u(&a, g.sw), arg_u(&a, g.ph), arg_u(&a, g.pw), arg_u(&a, g.PT), arg_u(&a, g.PL);
    arg_u(&a, hc), arg_u(&a, wc), arg_u(&a, nqb), arg_u(&a, bias != NULL);
    arg_mem(&a, workspace->buffer, base), arg_mem(&a, workspace->buffer, base + p[0]);
    arg_bias(&a, bias), arg_t(&a, dx);
    return launch(&a, items, g.cib, g.wg, ev);
}

/* db (may be NULL) = the sum of db_of [N][C][H][W] over n and pixels: dy for
 * conv2d, the other operand for the transposed op. */
static graf_status backward_weight_impl(const char *op, graf_context *ctx, const graf_tensor *x,
                                        const graf_tensor *dy, const graf_tensor *dw,
                                        const graf_tensor *db, const graf_tensor *db_of,
                                        const graf_conv2d_params *params,
                                        const graf_tensor *workspace, cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_tensor_validate(ctx, x, "x");
    if (st) return st;
    graf_dtype dt = x->dtype;
    if ((st = check(ctx, op, x, "x", 4, dt)) || (st = check(ctx, op, dy, "dy", 4, dt)) ||
        (st = check(ctx, op, dw, "dw", 4, dt)) || (db && (st = check(ctx, op, db, "db", 1, dt))))
        return st;
    size_t xs[4], ws[4], p[2];
    shape4(x, xs), shape4(dw, ws);
    geom g;
    if ((st = make_geom(ctx, op, GRAF_CONV2D_BACKWARD_WEIGHT, dt, xs, ws, params, &g))) return st;
    if ((st = check_shape(ctx, op, dy, "dy", g.N, g.Cout, g.OH, g.OW))) return st;
    if (db && (st = check_shape(ctx, op, db, "db", db_of->shape[1], 0, 0, 0))) return st;
    if ((st = check_workspace(ctx, op, workspace, dt, &g, GRAF_CONV2D_BACKWARD_WEIGHT, p))) return st;

    graf_build_options o = options_for(dt, &g);
    cl_ulong base = graf_tensor_elem_offset(workspace);
    size_t taps = g.KH * g.KW, items = cdiv(g.Cout, g.tn), blocks = g.Kp / g.tm;
    args pk, a;
    if (begin(ctx, &o, "conv2d_pack_cols", &pk)) return pk.st;
    arg_u(&pk, g.N), arg_u(&pk, g.Cin), arg_u(&pk, g.H), arg_u(&pk, g.W), arg_u(&pk, g.OH);
    arg_u(&pk, g.OW), arg_u(&pk, g.KH), arg_u(&pk, g.KW), arg_u(&pk, g.sh), arg_u(&pk, g.sw);
    arg_u(&pk, g.ph), arg_u(&pk, g.pw), arg_u(&pk, g.Kp);
    arg_t(&pk, x), arg_mem(&pk, workspace->buffer, base);
    if ((st = launch(&pk, cdiv(g.Kp, taps), g.N * g.OH, CONV_COLS_WG, NULL))) return st;
    if (begin(ctx, &o, "conv2d_backward_weight", &a)) return a.st;
    arg_u(&a, g.N), arg_u(&a, g.Cout), arg_u(&a, g.OH * g.OW), arg_u(&a, g.Cin * taps);
    arg_u(&a, g.Kp);
    arg_mem(&a, workspace->buffer, base), arg_t(&a, dy), arg_t(&a, dw);
    if (!db) return launch(&a, items, blocks, g.wg, ev);
    if ((st = launch(&a, items, blocks, g.wg, NULL))) return st;
    return backward_bias(ctx, &o, db_of->shape[0], db_of->shape[1],
                         db_of->shape[2] * db_of->shape[3], db_of, db, ev);
}

graf_status graf_conv2d_forward(graf_context *ctx, const graf_tensor *x, const graf_tensor *weight,
                                const graf_tensor *bias, const graf_tensor *y,
                                const graf_conv2d_params *params, const graf_tensor *workspace,
                                cl_event *ev)
{
    return forward_impl("conv2d_forward", ctx, x, weight, bias, y, params, workspace, ev);
}

graf_status graf_conv2d_backward_input(graf_context *ctx, const graf_tensor *dy,
                                       const graf_tensor *weight, const graf_tensor *dx,
                                       const graf_conv2d_params *params,
                                       const graf_tensor *workspace, cl_event *ev)
{
    return backward_input_impl("conv2d_backward_input", ctx, dy, weight, NULL, dx, params,
                               workspace, ev);
}

graf_status graf_conv2d_backward_weight(graf_context *ctx, const graf_tensor *x,
                                        const graf_tensor *dy, const graf_tensor *dw,
                                        const graf_tensor *db, const graf_conv2d_params *params,
                                        const graf_tensor *workspace, cl_event *ev)
{
    return backward_weight_impl("conv2d_backward_weight", ctx, x, dy, dw, db, dy, params,
                                workspace, ev);
}

/* ------------------------------------------------------------ conv transpose */

graf_conv_transpose2d_params graf_conv_transpose2d_params_make(unsigned stride, unsigned pad,
                                                               unsigned output_padding)
{
    graf_conv_transpose2d_params p = {stride, stride, pad, pad, output_padding, output_padding,
                                      0, 0, 0};
    return p;
}

/* Checks the conv-transpose arguments in its own terms (x [N][C1][H][W],
 * weight [C1][C2][KH][KW]) and gives the output shape ys [N][C2][OH][OW] and
 * the params of the convolution whose roles it swaps. For output_padding <
 * stride that convolution of a ys-shaped input has exactly H x W outputs:
 * (OH + 2p - KH)/s + 1 = H - 1 + floor(output_padding/s) + 1. */
static graf_status transpose_shapes(graf_context *ctx, const char *op, const size_t xs[4],
                                    const size_t ws[4], const graf_conv_transpose2d_params *p,
                                    size_t ys[4], graf_conv2d_params *cp)
{
    if (!p) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: params is NULL", op);
    for (int i = 0; i < 4; ++i) {
        if (!xs[i] || !ws[i])
            return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                             "%s: empty shape (x dim %d = %zu, weight dim %d = %zu)", op, i, xs[i],
                             i, ws[i]);
        if (xs[i] > CONV_MAX_INDEX || ws[i] > CONV_MAX_INDEX)
            return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: dimension %d exceeds 2^32", op, i);
    }
    if (ws[0] != xs[1])
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: weight has %zu input channels (dim 0), x has %zu", op, ws[0], xs[1]);
    if (!p->stride_h || !p->stride_w)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: stride must be >= 1, got %ux%u", op,
                         p->stride_h, p->stride_w);
    if (p->output_padding_h >= p->stride_h || p->output_padding_w >= p->stride_w)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "%s: output_padding %ux%u must be smaller than the stride %ux%u", op,
                         p->output_padding_h, p->output_padding_w, p->stride_h, p->stride_w);
    if (p->pad_h > 0xffffu || p->pad_w > 0xffffu)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: padding %ux%u out of range", op,
                         p->pad_h, p->pad_w);
    /* < 2^64: (2^32 - 2) * (2^32 - 1) + 2 * 2^32 */
    typedef unsigned long long ull;
    ull fh = (ull)(xs[2] - 1) * p->stride_h + ws[2] + p->output_padding_h;
    ull fw = (ull)(xs[3] - 1) * p->stride_w + ws[3] + p->output_padding_w;
    ull ch = 2ull * p->pad_h, cw = 2ull * p->pad_w;
    if (fh <= ch || fw <= cw)
        return graf_fail(ctx, GRAF_ERROR_SHAPE_MISMATCH,
                         "%s: output would be empty (%lld x %lld) with padding %ux%u", op,
                         (long long)fh - (long long)ch, (long long)fw - (long long)cw, p->pad_h,
                         p->pad_w);
    if (fh - ch > CONV_MAX_INDEX || fw - cw > CONV_MAX_INDEX)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: output dimension exceeds 2^32", op);
    ys[0] = xs[0], ys[1] = ws[1], ys[2] = (size_t)(fh - ch), ys[3] = (size_t)(fw - cw);
    graf_conv2d_params c = {p->stride_h, p->stride_w, p->pad_h, p->pad_w,
                            p->tile_m, p->tile_n, p->wg_x};
    *cp = c;
    return GRAF_SUCCESS;
}

graf_status graf_conv_transpose2d_workspace_elements(graf_conv2d_op op, graf_dtype dtype,
                                                     const size_t x_shape[4],
                                                     const size_t w_shape[4],
                                                     const graf_conv_transpose2d_params *params,
                                                     size_t *elements)
{
    const char *name = "conv_transpose2d_workspace_elements";
    if (!x_shape || !w_shape || !elements)
        return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE,
                         "%s: x_shape, w_shape and elements are required", name);
    /* The conv2d op each transposed op runs. */
    static const graf_conv2d_op runs[3] = {GRAF_CONV2D_BACKWARD_INPUT, GRAF_CONV2D_FORWARD,
                                           GRAF_CONV2D_BACKWARD_WEIGHT};
    if (op < GRAF_CONV2D_FORWARD || op > GRAF_CONV2D_BACKWARD_WEIGHT)
        return graf_fail(NULL, GRAF_ERROR_INVALID_ARGUMENT, "%s: op %d", name, (int)op);
    size_t ys[4];
    graf_conv2d_params cp;
    graf_status st = transpose_shapes(NULL, name, x_shape, w_shape, params, ys, &cp);
    if (st) return st;
    geom g;
    if ((st = make_geom(NULL, name, runs[op], dtype, ys, w_shape, &cp, &g))) return st;
    size_t p[2];
    parts(&g, runs[op], p);
    *elements = p[0] + p[1];
    return GRAF_SUCCESS;
}

/* transpose_shapes of the x-shaped tensor x (dx for the input gradient) and
 * the weight tensor, both already checked 4-D. */
static graf_status transpose_prologue(graf_context *ctx, const char *op, const graf_tensor *x,
                                      const graf_tensor *w,
                                      const graf_conv_transpose2d_params *params, size_t ys[4],
                                      graf_conv2d_params *cp)
{
    size_t xs[4], ws[4];
    shape4(x, xs), shape4(w, ws);
    return transpose_shapes(ctx, op, xs, ws, params, ys, cp);
}

graf_status graf_conv_transpose2d_forward(graf_context *ctx, const graf_tensor *x,
                                          const graf_tensor *weight, const graf_tensor *bias,
                                          const graf_tensor *y,
                                          const graf_conv_transpose2d_params *params,
                                          const graf_tensor *workspace, cl_event *ev)
{
    const char *op = "conv_transpose2d_forward";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_tensor_validate(ctx, x, "x");
    if (st) return st;
    graf_dtype dt = x->dtype;
    if ((st = check(ctx, op, x, "x", 4, dt)) || (st = check(ctx, op, weight, "weight", 4, dt)) ||
        (st = check(ctx, op, y, "y", 4, dt)) || (bias && (st = check(ctx, op, bias, "bias", 1, dt))))
        return st;
    size_t ys[4];
    graf_conv2d_params cp;
    if ((st = transpose_prologue(ctx, op, x, weight, params, ys, &cp))) return st;
    if ((st = check_shape(ctx, op, y, "y", ys[0], ys[1], ys[2], ys[3]))) return st;
    if (bias && (st = check_shape(ctx, op, bias, "bias", ys[1], 0, 0, 0))) return st;
    return backward_input_impl(op, ctx, x, weight, bias, y, &cp, workspace, ev);
}

graf_status graf_conv_transpose2d_backward_input(graf_context *ctx, const graf_tensor *dy,
                                                 const graf_tensor *weight, const graf_tensor *dx,
                                                 const graf_conv_transpose2d_params *params,
                                                 const graf_tensor *workspace, cl_event *ev)
{
    const char *op = "conv_transpose2d_backward_input";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_tensor_validate(ctx, dy, "dy");
    if (st) return st;
    graf_dtype dt = dy->dtype;
    if ((st = check(ctx, op, dy, "dy", 4, dt)) || (st = check(ctx, op, weight, "weight", 4, dt)) ||
        (st = check(ctx, op, dx, "dx", 4, dt)))
        return st;
    size_t ys[4];
    graf_conv2d_params cp;
    if ((st = transpose_prologue(ctx, op, dx, weight, params, ys, &cp))) return st;
    if ((st = check_shape(ctx, op, dy, "dy", ys[0], ys[1], ys[2], ys[3]))) return st;
    return forward_impl(op, ctx, dy, weight, NULL, dx, &cp, workspace, ev);
}

graf_status graf_conv_transpose2d_backward_weight(graf_context *ctx, const graf_tensor *x,
                                                  const graf_tensor *dy, const graf_tensor *dw,
                                                  const graf_tensor *db,
                                                  const graf_conv_transpose2d_params *params,
                                                  const graf_tensor *workspace, cl_event *ev)
{
    const char *op = "conv_transpose2d_backward_weight";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", op);
    graf_status st = graf_tensor_validate(ctx, x, "x");
    if (st) return st;
    graf_dtype dt = x->dtype;
    if ((st = check(ctx, op, x, "x", 4, dt)) || (st = check(ctx, op, dy, "dy", 4, dt)) ||
        (st = check(ctx, op, dw, "dw", 4, dt)) || (db && (st = check(ctx, op, db, "db", 1, dt))))
        return st;
    size_t ys[4];
    graf_conv2d_params cp;
    if ((st = transpose_prologue(ctx, op, x, dw, params, ys, &cp))) return st;
    if ((st = check_shape(ctx, op, dy, "dy", ys[0], ys[1], ys[2], ys[3]))) return st;
    if (db && (st = check_shape(ctx, op, db, "db", ys[1], 0, 0, 0))) return st;
    /* conv2d's weight gradient with x and dy swapped; db sums this op's dy
     * (C2 channels), not the conv2d's "dy" (x). */
    return backward_weight_impl(op, ctx, dy, x, dw, db, dy, &cp, workspace, ev);
}
