/* discriminator_internal.h — the discriminator's state, shared by
 * discriminator.c (config, parameters, files), discriminator_forward.c
 * (forward, backward, GAN loss) and discriminator_r1.c (R1). */
#ifndef GRAF_DISCRIMINATOR_INTERNAL_H
#define GRAF_DISCRIMINATOR_INTERNAL_H

#include "../internal.h"

#define DSC_MAX_CONVS 6

/* One spectrally-normalised conv and what follows it in the Sequential. */
typedef struct dsc_conv {
    unsigned index;           /* Sequential index: main.<index>.weight_* */
    size_t cin, cout, stride, pad;
    size_t in_side, out_side; /* spatial sides of its input and output */
    int has_norm;             /* InstanceNorm2d after it */
    int has_act;              /* LeakyReLU after it (all but the last conv) */
    unsigned act_index;       /* the LeakyReLU's Sequential index */
    char name[3][40];         /* weight_orig, weight_u, weight_v */
    cl_mem w, u, v, grad, w_sn, sigma;
} dsc_conv;

/* One pass's activations per conv s (capacity: cap images).
 * in[s]: the conv's input; pre[s]: its output; act[s]: the LeakyReLU input
 * (the instance norm's output, or pre[s] itself without a norm). */
typedef struct dsc_pass {
    cl_mem in[DSC_MAX_CONVS], pre[DSC_MAX_CONVS], normed[DSC_MAX_CONVS];
    cl_mem mean[DSC_MAX_CONVS], rstd[DSC_MAX_CONVS];
} dsc_pass;

struct graf_discriminator {
    graf_context *ctx;
    graf_discriminator_config cfg;
    size_t esize;             /* bytes per element */
    size_t n_convs;
    dsc_conv conv[DSC_MAX_CONVS];

    /* batch state */
    size_t cap;               /* images the buffers hold */
    size_t batch;             /* B of the saved forward */
    int saved;                /* 1 while a forward's state may be used */
    int flipped;
    double flip_p;
    dsc_pass base;            /* the forward's activations */
    dsc_pass aux;             /* R1: tangents (exact) or the shifted pass (FD) */
    cl_mem flip_u;            /* [cap] copy of the forward's flip_u */
    cl_mem g[2], h[2];        /* ping-pong gradients, [cap · largest activation] */
    cl_mem ones;              /* [cap] of 1 */
    cl_mem ws;                /* conv workspace */
    size_t ws_elems;
    cl_mem sn_ws;             /* spectral norm workspace [8ndf + 1] */
    cl_mem wtmp[2];           /* weight-sized temporaries */
};

/* GRAF's Sequential for cfg as convs (geometry and names only); returns
 * their number. */
size_t dsc_define(const graf_discriminator_config *cfg, dsc_conv *conv);

/* Tensor views of the model's dtype. */
graf_tensor dsc_t1(const graf_discriminator *d, cl_mem b, size_t n);
graf_tensor dsc_t4(const graf_discriminator *d, cl_mem b, size_t n, size_t c, size_t h, size_t w);
graf_tensor dsc_weight(const graf_discriminator *d, const dsc_conv *c, cl_mem b);
/* conv s's input / output as [B][C][S][S] in buffer b. */
graf_tensor dsc_in(const graf_discriminator *d, size_t s, cl_mem b, size_t B);
graf_tensor dsc_out(const graf_discriminator *d, size_t s, cl_mem b, size_t B);
graf_tensor dsc_ws(const graf_discriminator *d);
graf_tensor dsc_sn_ws(const graf_discriminator *d);
graf_conv2d_params dsc_params(const dsc_conv *c);
/* The largest activation of one image, in elements. */
size_t dsc_max_act(const graf_discriminator *d);
/* Grows the batch buffers to hold B images. */
graf_status dsc_reserve(graf_discriminator *d, size_t B);
/* grad_w += alpha · spectral_norm_backward(dw_sn): dw_sn in wtmp[0]. */
graf_status dsc_add_weight_grad(graf_discriminator *d, size_t s, double alpha);
/* The reverse pass of a pass p with masks from `masks` (normally p itself):
 * dy [B] at the logits → gradients into grad (scaled by alpha) and, when
 * d_in is not NULL, ∂/∂in[0] into d_in. */
graf_status dsc_reverse(graf_discriminator *d, const dsc_pass *p, const dsc_pass *masks,
                        const graf_tensor *dy, double alpha, const graf_tensor *d_in);
/* A forward of p from p->in[0] with the saved W/σ; masks NULL: its own
 * LeakyReLU masks, else those of `masks` (frozen). Output: logits view. */
graf_status dsc_pass_forward(graf_discriminator *d, const dsc_pass *p, const dsc_pass *masks,
                             const graf_tensor *logits);
/* act[s] of a pass (the normed buffer or the conv output). */
cl_mem dsc_act(const graf_discriminator *d, const dsc_pass *p, size_t s);

#endif
