/* graf_cl/io.h — files: safetensors checkpoints and .npy arrays. Include <graf_cl.h>.
 *
 * Host-side only (no OpenCL). Every loader validates what it reads and, on a
 * malformed, truncated or missing file, returns a status and writes a
 * one-line message naming the file and the problem into err (err may be NULL;
 * the message also goes to the log callback). Writers are atomic: they write
 * PATH.tmp-XXXXXX, flush it to disk and rename it over PATH, so an
 * interrupted write never leaves a half-written file behind.
 *
 * Checkpoint names follow GRAF's PyTorch state dicts with a module prefix:
 * "generator.pts_linears.0.weight", "generator_test.…", "discriminator.…";
 * linear weights are [out, in], as in PyTorch.
 */
#ifndef GRAF_CL_IO_H
#define GRAF_CL_IO_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Element types found in files (safetensors names in comments). */
typedef enum graf_file_dtype {
    GRAF_FILE_F32 = 0, /* "F32" */
    GRAF_FILE_F64,     /* "F64" */
    GRAF_FILE_F16,     /* "F16" */
    GRAF_FILE_BF16,    /* "BF16" */
    GRAF_FILE_I64,     /* "I64" */
    GRAF_FILE_I32,     /* "I32" */
    GRAF_FILE_U8,      /* "U8"  */
    GRAF_FILE_I8,      /* "I8"  */
    GRAF_FILE_BOOL     /* "BOOL" */
} graf_file_dtype;
GRAF_API size_t graf_file_dtype_size(graf_file_dtype dtype);
GRAF_API const char *graf_file_dtype_name(graf_file_dtype dtype);

#define GRAF_FILE_MAX_DIMS 8

/* One tensor of a loaded file; data points into the file's memory. */
typedef struct graf_file_tensor {
    const char *name;
    graf_file_dtype dtype;
    int ndim;
    size_t shape[GRAF_FILE_MAX_DIMS];
    size_t numel, nbytes;
    const void *data; /* little-endian, C order; not necessarily aligned */
} graf_file_tensor;

/* ------------------------------------------------------------- safetensors */

typedef struct graf_safetensors graf_safetensors;

/* Loading follows the format strictly: a UTF-8 JSON header (no NUL bytes,
 * only space padding after it), no key twice in any object, tensors' data
 * back to back from offset 0 to the end of the file with no gap, overlap or
 * unused byte. Limits: a header of at most 100 MiB, at most 2^20 tensors. */

GRAF_API graf_status graf_safetensors_load(const char *path, graf_safetensors **out, char *err,
                                           size_t err_len);
GRAF_API void graf_safetensors_free(graf_safetensors *st);
GRAF_API size_t graf_safetensors_count(const graf_safetensors *st);
/* Tensors in file order of their data offsets. */
GRAF_API const graf_file_tensor *graf_safetensors_at(const graf_safetensors *st, size_t index);
/* NULL when absent. */
GRAF_API const graf_file_tensor *graf_safetensors_find(const graf_safetensors *st, const char *name);
/* A "__metadata__" string value, or NULL. */
GRAF_API const char *graf_safetensors_metadata(const graf_safetensors *st, const char *key);
/* Copies a float tensor (F32 or F64 in the file) into dst as float32,
 * checking its element count; errors name the tensor. */
GRAF_API graf_status graf_file_tensor_to_f32(const graf_file_tensor *t, float *dst, size_t count,
                                             char *err, size_t err_len);

typedef struct graf_safetensors_writer graf_safetensors_writer;

GRAF_API graf_status graf_safetensors_writer_new(graf_safetensors_writer **out);
/* Copies data (numel · dtype size bytes). Names must be unique. */
GRAF_API graf_status graf_safetensors_writer_add(graf_safetensors_writer *w, const char *name,
                                                 graf_file_dtype dtype, int ndim,
                                                 const size_t *shape, const void *data);
GRAF_API graf_status graf_safetensors_writer_metadata(graf_safetensors_writer *w, const char *key,
                                                      const char *value);
/* Writes atomically; the writer stays usable (and must still be freed). */
GRAF_API graf_status graf_safetensors_writer_save(const graf_safetensors_writer *w,
                                                  const char *path, char *err, size_t err_len);
GRAF_API void graf_safetensors_writer_free(graf_safetensors_writer *w);

/* --------------------------------------------------------------------- npy */

/* A loaded .npy array (versions 1.0–3.0, little-endian or byte-order
 * neutral, C order; dtypes <f4 <f8 |u1 <i8 <i4). */
typedef struct graf_npy {
    graf_file_tensor tensor; /* name is the path */
    void *storage;
} graf_npy;

GRAF_API graf_status graf_npy_load(const char *path, graf_npy *out, char *err, size_t err_len);
GRAF_API void graf_npy_free(graf_npy *npy);
/* Writes a C-order array atomically (F32, F64 or U8). */
GRAF_API graf_status graf_npy_save(const char *path, graf_file_dtype dtype, int ndim,
                                   const size_t *shape, const void *data, char *err,
                                   size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
