/* elementwise.h — shared launcher for element-wise kernels whose arguments
 * are (n, [scalars...], t0, off0, t1, off1, ...). */
#ifndef GRAF_OPS_ELEMENTWISE_H
#define GRAF_OPS_ELEMENTWISE_H

#include "../internal.h"

#define GRAF_EW_MAX_TENSORS 4
#define GRAF_EW_MAX_SCALARS 2

typedef struct graf_ew_call {
    const char *family, *kernel;
    int n_scalars;
    double scalars[GRAF_EW_MAX_SCALARS]; /* passed as the kernels' `real` */
    int n_tensors;
    const graf_tensor *tensors[GRAF_EW_MAX_TENSORS];
    const char *names[GRAF_EW_MAX_TENSORS];
} graf_ew_call;

/* Validates every tensor (dense, same dtype, same element count), builds or
 * reuses the kernel, and enqueues one work-item per element. */
graf_status graf_ew_launch(graf_context *ctx, const graf_ew_call *call, cl_event *event);

#endif
