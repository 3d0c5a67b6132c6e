/* graf_cl/core.h — status codes, logging, contexts, build options, programs and
 * tensor descriptors: what every op builds on. Include <graf_cl.h>. */
#ifndef GRAF_CL_CORE_H
#define GRAF_CL_CORE_H

#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>
#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#if defined(__GNUC__) && defined(GRAF_CL_BUILDING)
#define GRAF_API __attribute__((visibility("default")))
#else
#define GRAF_API
#endif

/* ------------------------------------------------------------------ status */

typedef enum graf_status {
    GRAF_SUCCESS = 0,
    /* -1 … -1999: OpenCL error codes, passed through as the driver gave them */
    GRAF_ERROR_INVALID_ARGUMENT = -2001, /* a value out of its range         */
    GRAF_ERROR_NULL_HANDLE = -2002,      /* a required pointer or handle     */
    GRAF_ERROR_OUT_OF_HOST_MEMORY = -2003,
    GRAF_ERROR_NO_PLATFORM = -2004,      /* no OpenCL platform installed     */
    GRAF_ERROR_NO_DEVICE = -2005,        /* platforms, but no device         */
    GRAF_ERROR_DEVICE_NOT_FOUND = -2006, /* GRAF_CL_DEVICE matched nothing   */
    GRAF_ERROR_BUFFER_TOO_SMALL = -2007, /* tensor extends past its cl_mem   */
    GRAF_ERROR_SIZE_OVERFLOW = -2008,    /* shape × strides overflows size_t */
    GRAF_ERROR_SHAPE_MISMATCH = -2009,
    GRAF_ERROR_DTYPE_MISMATCH = -2010,
    GRAF_ERROR_BUILD_FAILED = -2011,     /* see graf_program_build_log()     */
    GRAF_ERROR_KERNEL_NOT_FOUND = -2012,
    GRAF_ERROR_SOURCE_NOT_FOUND = -2013, /* no such kernel family / file     */
    GRAF_ERROR_UNSUPPORTED = -2014,      /* e.g. float64 without cl_khr_fp64 */
    GRAF_ERROR_NOT_CONTIGUOUS = -2015,   /* op needs a dense tensor          */
    GRAF_ERROR_MISALIGNED = -2016,       /* offset not a multiple of dtype   */
    /* -2100 …: files and configuration */
    GRAF_ERROR_IO = -2101,               /* cannot open, read or write a file */
    GRAF_ERROR_PARSE = -2102,            /* a file's contents are malformed   */
    GRAF_ERROR_MISSING = -2103,          /* a required tensor or key is absent */
    GRAF_ERROR_CONFIG = -2104,           /* a configuration value is invalid  */
    GRAF_ERROR_NUMERIC = -2105           /* a loss or gradient became NaN/Inf */
} graf_status;

/* A short, constant name for any status, OpenCL codes included. */
GRAF_API const char *graf_status_string(graf_status status);

/* Process-wide log sink; silent until one is set. level: 0 error, 1 warning,
 * 2 info, 3 debug. Errors are also kept per context (last_error below). */
typedef void (*graf_log_fn)(int level, const char *message, void *user);
GRAF_API void graf_set_log_callback(graf_log_fn fn, void *user);
/* A ready-made sink that prints to stderr. */
GRAF_API void graf_log_to_stderr(int level, const char *message, void *user);

/* ----------------------------------------------------------------- context */

typedef struct graf_context graf_context;

/* Wraps the caller's objects: cl_context and device are retained, never
 * re-enumerated. queue may be NULL: an in-order queue is then created. */
GRAF_API graf_status graf_context_create(cl_context context, cl_device_id device,
                                         cl_command_queue queue, graf_context **out);

/* Picks a device. selector: NULL → $GRAF_CL_DEVICE → first device.
 * Grammar: "P:D" or "D"; P and D are indices or case-insensitive substrings
 * of the platform and device names ("pocl:0", "1", "nvidia:"). */
GRAF_API graf_status graf_context_create_default(const char *selector, graf_context **out);

GRAF_API void graf_context_release(graf_context *ctx);

GRAF_API cl_context graf_context_cl_context(const graf_context *ctx);
GRAF_API cl_device_id graf_context_device(const graf_context *ctx);
GRAF_API cl_command_queue graf_context_queue(const graf_context *ctx);
/* Blocks until everything enqueued on the context's queue has finished. */
GRAF_API graf_status graf_context_finish(graf_context *ctx);
/* "" when nothing went wrong yet; the newest error otherwise. */
GRAF_API const char *graf_context_last_error(const graf_context *ctx);
/* Fast math for every kernel this context builds from now on: on = 1 ORs
 * fast_math (GRAF_FAST_MATH: native exp/log, -cl-fast-relaxed-math) into the
 * build options of every op and graf_program_get call, including the ops
 * that choose their options themselves (conv, mlp, norm, ...), so a C
 * program can measure what accuracy costs (docs/accuracy-vs-time.md).
 * 0 (the default) leaves each op's own choice. Programs already built stay
 * cached; fast builds are separate cache entries. */
GRAF_API void graf_context_set_fast_math(graf_context *ctx, int on);
GRAF_API int graf_context_fast_math(const graf_context *ctx);

/* Calls fn once per device of every platform, in selector order.
 * Returns GRAF_ERROR_NO_PLATFORM when there is none. */
typedef void (*graf_device_fn)(unsigned platform_index, const char *platform_name,
                               unsigned device_index, const char *device_name, void *user);
GRAF_API graf_status graf_enumerate_devices(graf_device_fn fn, void *user);

/* ----------------------------------------------------------- build options */

typedef enum graf_dtype { GRAF_DTYPE_FLOAT32 = 0, GRAF_DTYPE_FLOAT64 = 1 } graf_dtype;
GRAF_API size_t graf_dtype_size(graf_dtype dtype); /* 0 for an unknown dtype */

/* Effects and modes a kernel is specialised for. A flag that is not set is
 * not compiled at all (the kernel sees no -DGRAF_FEATURE_<NAME>). The order
 * of this list is the order of the option string. */
typedef enum graf_feature {
    GRAF_FEATURE_STABLE_COMPOSITING = 1u << 0, /* log-space transmittance   */
    GRAF_FEATURE_WHITE_BACKGROUND = 1u << 1,
    GRAF_FEATURE_DENSITY_NOISE = 1u << 2,
    GRAF_FEATURE_SHADING_LAMBERT = 1u << 3,
    GRAF_FEATURE_SHADING_SPECULAR = 1u << 4,
    GRAF_FEATURE_SHADOWS = 1u << 5,
    GRAF_FEATURE_AMBIENT = 1u << 6,
    GRAF_FEATURE_ANTIALIAS = 1u << 7,
    GRAF_FEATURE_BACKGROUND_COLOUR = 1u << 8
} graf_feature;
#define GRAF_FEATURE_COUNT 9
/* The name used in option strings and scene files ("shadows"), or NULL. */
GRAF_API const char *graf_feature_name(unsigned bit_index);

/* Everything that changes a kernel's compiled code. Zero-initialise, or
 * start from graf_build_options_default(). */
typedef struct graf_build_options {
    graf_dtype dtype;
    int fast_math;        /* 1: -cl-fast-relaxed-math and native_exp/log      */
    unsigned wg_x, wg_y;  /* work-group shape the kernels are built for; 0 → 64×1 */
    unsigned tile_m, tile_n; /* register tile of blocked kernels; 0 → kernel default */
    uint32_t features;    /* OR of graf_feature                               */
} graf_build_options;

GRAF_API graf_build_options graf_build_options_default(void);

/* The one function that turns options into OpenCL build flags. Writes a
 * NUL-terminated string into buf (if len allows) and the length it needs,
 * without the NUL, into *needed (may be NULL). pygraf_cl emits the same
 * bytes for the same options (tests/test_options.py proves it). */
GRAF_API graf_status graf_build_options_string(const graf_build_options *options, char *buf,
                                               size_t len, size_t *needed);

/* ---------------------------------------------------------------- programs */

/* A built kernel family (one .cl file) for one device and option string.
 * Owned by the context's cache: never released by the caller. */
typedef struct graf_program graf_program;

/* Builds kernels/<family>.cl (from the embedded copy or GRAF_CL_KERNEL_DIR)
 * or returns the cached build for the same (device, source, options). On a
 * compile error returns GRAF_ERROR_BUILD_FAILED and still gives *out so that
 * the log can be read; such a program holds no kernels. */
GRAF_API graf_status graf_program_get(graf_context *ctx, const char *family,
                                      const graf_build_options *options, graf_program **out);
GRAF_API const char *graf_program_build_log(const graf_program *program);
GRAF_API double graf_program_build_seconds(const graf_program *program);
GRAF_API const char *graf_program_options(const graf_program *program);
/* The cl_kernel of that name, created once and owned by the program. */
GRAF_API graf_status graf_program_kernel(graf_program *program, const char *name, cl_kernel *out);

/* Names of the embedded kernel families, NULL-terminated. */
GRAF_API const char *const *graf_kernel_families(void);

/* ----------------------------------------------------------------- tensors */

#define GRAF_MAX_DIMS 4

/* A view of part of a cl_mem. strides are in elements; all-zero strides mean
 * dense row-major (C order). The descriptor owns nothing. */
typedef struct graf_tensor {
    cl_mem buffer;
    size_t offset; /* bytes from the start of buffer; a multiple of the dtype size */
    graf_dtype dtype;
    int ndim;      /* 0 … GRAF_MAX_DIMS; 0 is a scalar */
    size_t shape[GRAF_MAX_DIMS];
    ptrdiff_t strides[GRAF_MAX_DIMS];
} graf_tensor;

GRAF_API graf_tensor graf_tensor_1d(cl_mem buffer, size_t offset, graf_dtype dtype, size_t n);
GRAF_API graf_tensor graf_tensor_2d(cl_mem buffer, size_t offset, graf_dtype dtype, size_t rows,
                                    size_t cols);
/* Number of elements (product of the shape; 1 for a scalar). */
GRAF_API size_t graf_tensor_numel(const graf_tensor *t);
/* 1 when the strides describe dense row-major storage. */
GRAF_API int graf_tensor_is_contiguous(const graf_tensor *t);
/* Checks buffer, ndim, alignment, overflow and that every element addressed
 * lies inside the cl_mem. name appears in the error message. */
GRAF_API graf_status graf_tensor_validate(graf_context *ctx, const graf_tensor *t,
                                          const char *name);

#ifdef __cplusplus
}
#endif
#endif /* GRAF_CL_CORE_H */
