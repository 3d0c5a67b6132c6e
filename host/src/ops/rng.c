/* rng.c — host wrappers of kernels/rng.cl. */
#include "../internal.h"

/* Launches `name` over the Philox blocks covering elements [counter, counter + n). */
static graf_status launch(graf_context *ctx, const char *name, graf_dtype dtype, unsigned per_block,
                          uint64_t seed, uint32_t stream, uint64_t counter, cl_mem buffer,
                          cl_ulong elem_offset, size_t n, cl_event *ev)
{
    graf_build_options o = graf_build_options_default();
    o.dtype = dtype;
    cl_kernel k;
    graf_status st = graf_get_kernel(ctx, "rng", &o, name, &k);
    if (st) return st;
    cl_ulong n64 = n, seed64 = seed, ctr64 = counter;
    cl_uint stream32 = stream;
    st = graf_set_arg(ctx, k, name, 0, sizeof n64, &n64);
    if (!st) st = graf_set_arg(ctx, k, name, 1, sizeof seed64, &seed64);
    if (!st) st = graf_set_arg(ctx, k, name, 2, sizeof stream32, &stream32);
    if (!st) st = graf_set_arg(ctx, k, name, 3, sizeof ctr64, &ctr64);
    if (!st) st = graf_set_arg(ctx, k, name, 4, sizeof(cl_mem), &buffer);
    if (!st) st = graf_set_arg(ctx, k, name, 5, sizeof elem_offset, &elem_offset);
    if (st) return st;
    size_t phase = (size_t)(counter % per_block);
    if (n > SIZE_MAX - phase - per_block)
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: %zu elements", name, n);
    size_t blocks = n ? (phase + n + per_block - 1) / per_block : 0;
    size_t local = o.wg_x, global = graf_round_up(blocks, local);
    if (blocks && !global) return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: global size", name);
    return graf_enqueue(ctx, k, name, 1, &global, &local, ev);
}

static graf_status real_draw(graf_context *ctx, const char *name, uint64_t seed, uint32_t stream,
                             uint64_t counter, const graf_tensor *out, cl_event *ev)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    graf_status st = graf_tensor_validate(ctx, out, "out");
    if (st) return st;
    if (!graf_tensor_is_contiguous(out))
        return graf_fail(ctx, GRAF_ERROR_NOT_CONTIGUOUS, "%s: tensor 'out' must be dense", name);
    unsigned per_block = out->dtype == GRAF_DTYPE_FLOAT64 ? 2 : 4;
    return launch(ctx, name, out->dtype, per_block, seed, stream, counter, out->buffer,
                  graf_tensor_elem_offset(out), graf_tensor_numel(out), ev);
}

graf_status graf_rng_uniform(graf_context *ctx, uint64_t seed, uint32_t stream, uint64_t counter,
                             const graf_tensor *out, cl_event *ev)
{
    return real_draw(ctx, "rng_uniform", seed, stream, counter, out, ev);
}

graf_status graf_rng_normal(graf_context *ctx, uint64_t seed, uint32_t stream, uint64_t counter,
                            const graf_tensor *out, cl_event *ev)
{
    return real_draw(ctx, "rng_normal", seed, stream, counter, out, ev);
}

graf_status graf_rng_philox_raw(graf_context *ctx, uint64_t seed, uint32_t stream, uint64_t counter,
                                cl_mem buffer, size_t offset, size_t count, cl_event *ev)
{
    const char *name = "rng_philox_raw";
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "%s: context is NULL", name);
    if (!buffer) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: 'buffer' is NULL", name);
    if (offset % sizeof(cl_uint))
        return graf_fail(ctx, GRAF_ERROR_MISALIGNED, "%s: byte offset %zu is not a multiple of 4",
                         name, offset);
    if (count > (SIZE_MAX - offset) / sizeof(cl_uint))
        return graf_fail(ctx, GRAF_ERROR_SIZE_OVERFLOW, "%s: offset + 4·count overflows", name);
    size_t mem_size = 0;
    cl_int err = clGetMemObjectInfo(buffer, CL_MEM_SIZE, sizeof mem_size, &mem_size, NULL);
    if (err != CL_SUCCESS)
        return graf_fail(ctx, (graf_status)err, "%s: 'buffer' is not a valid cl_mem", name);
    if (offset + count * sizeof(cl_uint) > mem_size)
        return graf_fail(ctx, GRAF_ERROR_BUFFER_TOO_SMALL,
                         "%s: 'buffer' needs bytes [%zu, %zu) but holds %zu", name, offset,
                         offset + count * sizeof(cl_uint), mem_size);
    return launch(ctx, name, GRAF_DTYPE_FLOAT32, 4, seed, stream, counter, buffer,
                  (cl_ulong)(offset / sizeof(cl_uint)), count, ev);
}
