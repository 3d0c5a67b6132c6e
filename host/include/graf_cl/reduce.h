/* graf_cl/reduce.h — sums. Include <graf_cl.h>. */
#ifndef GRAF_CL_REDUCE_H
#define GRAF_CL_REDUCE_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* ------------------------------------------------------------ ops: reduce */
/* kernels/reduce.cl · pygraf_cl/reduce.py · tests/test_reduce.py */

/* y (one element) = sum of all of x, pairwise. scratch: a dense tensor of the
 * same dtype with at least graf_reduce_sum_scratch_elements(n) elements. */
GRAF_API size_t graf_reduce_sum_scratch_elements(size_t n);
GRAF_API graf_status graf_reduce_sum(graf_context *ctx, const graf_tensor *x,
                                     const graf_tensor *scratch, const graf_tensor *y,
                                     cl_event *event);
/* x [rows, cols] → y [rows]: the sum of each row. */
GRAF_API graf_status graf_reduce_sum_rows(graf_context *ctx, const graf_tensor *x,
                                          const graf_tensor *y, cl_event *event);

#ifdef __cplusplus
}
#endif
#endif
