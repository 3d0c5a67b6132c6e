/* chairs_internal.h — the chairs generator's state, shared by network.c
 * (config, parameters, files), forward.c (forward, backward) and loss.c. */
#ifndef GRAF_CHAIRS_INTERNAL_H
#define GRAF_CHAIRS_INTERNAL_H

#include "../internal.h"

#define CH_FC 10        /* fully connected layers */
#define CH_MAX_UP 4     /* up-convolutions per stream (128 px) */
#define CH_MAX_PARAMS (2 * (CH_FC + 2 * CH_MAX_UP))
#define CH_HIDDEN 512   /* per-input FC width */
#define CH_CAT (3 * CH_HIDDEN)
#define CH_TRUNK 1024
#define CH_SEED_SIDE 8  /* fc5's 8×8 feature maps */

enum { FC1_CLASS, FC2_CLASS, FC1_VIEW, FC2_VIEW, FC1_THETA, FC2_THETA, FC3, FC4, FC5_RGB, FC5_MASK };

typedef struct ch_fc {
    const char *name;
    size_t in, out;
    size_t w, b;  /* parameter indices */
    cl_mem wt;    /* [in, out]: the transposed weight the forward reads */
} ch_fc;

typedef struct ch_up {
    char name[24];
    size_t cin, cout, in_side; /* output side 2·in_side */
    int relu;                  /* all but the stream's last */
    size_t w, b;
} ch_up;

typedef struct ch_param {
    char name[64];
    int ndim;
    size_t shape[4];
    size_t offset, numel; /* elements in the flat buffers */
    size_t fan_out;       /* torch's fan_out (weights), 0 for biases */
} ch_param;

/* A stream's activations: act[0] = fc5's output (the first up-conv's input),
 * act[l] = up-conv l's output for l < n_up (ReLU applied). */
typedef struct ch_stream {
    size_t fc;        /* FC5_RGB or FC5_MASK */
    size_t n_up;
    ch_up up[CH_MAX_UP];
    cl_mem act[CH_MAX_UP];
} ch_stream;

struct graf_chairs {
    graf_context *ctx;
    graf_chairs_config cfg;
    size_t esize;
    ch_fc fc[CH_FC];
    ch_stream stream[2]; /* 0 RGB, 1 mask */
    size_t n_params;
    ch_param param[CH_MAX_PARAMS];
    size_t total;        /* elements of the flat buffers */
    cl_mem values, grads;
    int wt_stale;        /* the transposed FC weights need refreshing */

    /* batch state */
    size_t cap, batch;
    int saved;
    cl_mem in_class, in_view, in_theta;   /* copies of the inputs */
    cl_mem h1[3], cat, h3, h4;            /* trunk activations */
    cl_mem d_a, d_b;                      /* ping-pong gradients, [cap · largest activation] */
    cl_mem d_h1, d_cat, d_h3, d_h4;
    cl_mem ws;                            /* up-conv workspace */
    size_t ws_elems;
    cl_mem scratch;                       /* linear backward_weight / reduce scratch */
    size_t scratch_elems;
    cl_mem loss_tmp, loss_sum;            /* loss: per-element terms, 2 sums */
};

graf_tensor ch_vec(const graf_chairs *n, cl_mem b, size_t offset_elems, size_t count);
graf_tensor ch_mat(const graf_chairs *n, cl_mem b, size_t offset_elems, size_t rows, size_t cols,
                   size_t ld);
graf_tensor ch_img(const graf_chairs *n, cl_mem b, size_t B, size_t c, size_t side);
graf_tensor ch_param_tensor(const graf_chairs *n, size_t index, cl_mem flat);
graf_conv_transpose2d_params ch_up_params(void);
cl_mem ch_buffer(graf_chairs *n, size_t elems, graf_status *st, const char *what);
graf_status ch_reserve(graf_chairs *n, size_t B);
/* Refreshes the transposed FC weights when stale. */
graf_status ch_refresh_wt(graf_chairs *n);

/* The config as the YAML a checkpoint stores, and back (train_config.c). */
graf_status ch_train_config_text(const graf_chairs_train_config *c, char **out);
graf_status ch_train_config_parse(const char *text, const char *name, graf_chairs_train_config *c, char *err,
                                  size_t len);

typedef struct ch_view {
    unsigned model, elevation, azimuth_index, elevation_index;
    double azimuth;  /* exact: 360·k / views at this elevation */
    int heldout;
} ch_view;

struct graf_chairs_data {
    graf_chairs_split split;
    size_t classes, count, cap, side, n_heldout;
    char **model_names;
    ch_view *views;
    unsigned char *host; /* [count, side, side, 4] RGBA, mask in alpha */
    cl_mem images;       /* the same on the device */
};

#endif
