/* activations.c — host wrappers of kernels/activations.cl. */
#include "elementwise.h"

static graf_status forward(graf_context *ctx, const char *kernel, int n_scalars, double a,
                           double b, const graf_tensor *x, const graf_tensor *y, cl_event *ev)
{
    graf_ew_call c = {"activations", kernel, n_scalars, {a, b}, 2, {x, y}, {"x", "y"}};
    return graf_ew_launch(ctx, &c, ev);
}

static graf_status backward(graf_context *ctx, const char *kernel, int n_scalars, double a,
                            double b, const graf_tensor *x, const graf_tensor *dy,
                            const graf_tensor *dx, cl_event *ev)
{
    graf_ew_call c = {"activations", kernel, n_scalars, {a, b}, 3, {x, dy, dx}, {"x", "dy", "dx"}};
    return graf_ew_launch(ctx, &c, ev);
}

graf_status graf_relu_forward(graf_context *ctx, const graf_tensor *x, const graf_tensor *y,
                              cl_event *ev)
{
    return forward(ctx, "relu_forward", 0, 0, 0, x, y, ev);
}

graf_status graf_relu_backward(graf_context *ctx, const graf_tensor *x, const graf_tensor *dy,
                               const graf_tensor *dx, cl_event *ev)
{
    return backward(ctx, "relu_backward", 0, 0, 0, x, dy, dx, ev);
}

graf_status graf_leaky_relu_forward(graf_context *ctx, double slope, const graf_tensor *x,
                                    const graf_tensor *y, cl_event *ev)
{
    return forward(ctx, "leaky_relu_forward", 1, slope, 0, x, y, ev);
}

graf_status graf_leaky_relu_backward(graf_context *ctx, double slope, const graf_tensor *x,
                                     const graf_tensor *dy, const graf_tensor *dx, cl_event *ev)
{
    return backward(ctx, "leaky_relu_backward", 1, slope, 0, x, dy, dx, ev);
}

graf_status graf_sigmoid_forward(graf_context *ctx, const graf_tensor *x, const graf_tensor *y,
                                 cl_event *ev)
{
    return forward(ctx, "sigmoid_forward", 0, 0, 0, x, y, ev);
}

graf_status graf_sigmoid_backward(graf_context *ctx, const graf_tensor *x, const graf_tensor *dy,
                                  const graf_tensor *dx, cl_event *ev)
{
    return backward(ctx, "sigmoid_backward", 0, 0, 0, x, dy, dx, ev);
}

static graf_status check_softplus(graf_context *ctx, double beta)
{
    if (!(beta > 0.0))
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "softplus: beta must be > 0, got %g",
                         beta);
    return GRAF_SUCCESS;
}

graf_status graf_softplus_forward(graf_context *ctx, double beta, double threshold,
                                  const graf_tensor *x, const graf_tensor *y, cl_event *ev)
{
    graf_status st = check_softplus(ctx, beta);
    return st ? st : forward(ctx, "softplus_forward", 2, beta, threshold, x, y, ev);
}

graf_status graf_softplus_backward(graf_context *ctx, double beta, double threshold,
                                   const graf_tensor *x, const graf_tensor *dy,
                                   const graf_tensor *dx, cl_event *ev)
{
    graf_status st = check_softplus(ctx, beta);
    return st ? st : backward(ctx, "softplus_backward", 2, beta, threshold, x, dy, dx, ev);
}

graf_status graf_affine_forward(graf_context *ctx, double alpha, double beta, const graf_tensor *x,
                                const graf_tensor *y, cl_event *ev)
{
    return forward(ctx, "affine_forward", 2, alpha, beta, x, y, ev);
}

graf_status graf_affine_backward(graf_context *ctx, double alpha, double beta, const graf_tensor *x,
                                 const graf_tensor *dy, const graf_tensor *dx, cl_event *ev)
{
    return backward(ctx, "affine_backward", 2, alpha, beta, x, dy, dx, ev);
}
