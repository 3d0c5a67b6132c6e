/* graf_cl.h — libgraf_cl, generative radiance fields on OpenCL.
 *
 * A tour in five steps (examples/relu_demo.c is this tour as a program):
 *
 *   1. Make a context. Either wrap what your application already has,
 *
 *          graf_context *ctx;
 *          graf_status st = graf_context_create(my_cl_context, my_device,
 *                                               my_queue_or_NULL, &ctx);
 *
 *      or let the library pick a device: GRAF_CL_DEVICE="platform:device"
 *      (indices or case-insensitive name substrings) or the first device.
 *
 *          st = graf_context_create_default(NULL, &ctx);
 *
 *   2. Describe your buffers. A graf_tensor is a cl_mem plus a byte offset,
 *      an element type and a shape; it owns nothing.
 *
 *          graf_tensor x = graf_tensor_1d(buf_x, 0, GRAF_DTYPE_FLOAT32, n);
 *
 *   3. Call an op. Ops validate every descriptor (NULL buffers, offsets,
 *      buffers too small, size overflow) before they enqueue anything, then
 *      enqueue on the context's queue and return. They never block unless
 *      their name says so; pass a cl_event* to get the kernel's event.
 *
 *          st = graf_relu_forward(ctx, &x, &y, NULL);
 *
 *   4. Check the status. Every function returns a graf_status: GRAF_SUCCESS,
 *      an OpenCL error code passed through unchanged (negative, above -2000),
 *      or a library code (-2000 and below). graf_status_string() names it and
 *      graf_context_last_error() says what exactly was wrong. The library
 *      never aborts or exits on bad input.
 *
 *   5. Release. graf_context_release() frees the programs it built and the
 *      OpenCL objects it retained; your own cl_context and queue stay yours.
 *
 * Models: graf_cl/generator.h and graf_cl/discriminator.h (GRAF's D with R1).
 *
 * Threading: a graf_context is not thread-safe; use one per thread.
 * Kernels: sources are embedded in the library. GRAF_CL_KERNEL_DIR=<folder>
 * makes it read kernels/ from that folder instead (development override).
 */
#ifndef GRAF_CL_H
#define GRAF_CL_H

/* The runtime every op builds on. */
#include "graf_cl/core.h"

/* One header per kernel family: kernels/<family>.cl, host/src/ops/<family>.c,
 * pygraf_cl/<family>.py, tests/test_<family>.py. */
#include "graf_cl/activations.h"
#include "graf_cl/reduce.h"
#include "graf_cl/loss.h"
#include "graf_cl/optim.h"
#include "graf_cl/encoding.h"
#include "graf_cl/sampling.h"
#include "graf_cl/compositing.h"
#include "graf_cl/mlp.h"
#include "graf_cl/schedule.h"
#include "graf_cl/rng.h"
#include "graf_cl/poses.h"
#include "graf_cl/rays.h"
#include "graf_cl/patch.h"
#include "graf_cl/conv.h"
#include "graf_cl/norm.h"
#include "graf_cl/spectral_norm.h"
#include "graf_cl/scene.h"
#include "graf_cl/elementwise.h"
#include "graf_cl/augment.h"

/* Files: safetensors checkpoints, .npy arrays, YAML configurations, images. */
#include "graf_cl/io.h"
#include "graf_cl/config.h"
#include "graf_cl/image.h"

/* Models, assembled from the ops above. */
#include "graf_cl/generator.h"
#include "graf_cl/discriminator.h"
#include "graf_cl/chairs.h"

/* Training: image-folder datasets and GRAF's D/G loop. */
#include "graf_cl/image_folder.h"
#include "graf_cl/trainer.h"

#endif /* GRAF_CL_H */
