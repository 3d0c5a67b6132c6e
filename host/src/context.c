/* context.c — contexts: wrapping the caller's OpenCL objects, or choosing a
 * device from a selector ("platform:device", indices or name substrings). */
#include "internal.h"

#include <ctype.h>
#include <stdlib.h>
#include <string.h>

#define MAX_PLATFORMS 16
#define MAX_DEVICES 64
#define NO_PLATFORM_HINT                                                                       \
    "no OpenCL platform found: install an OpenCL driver and its ICD file "                    \
    "(CPUs: Debian/Ubuntu package 'pocl-opencl-icd'; the loader is 'ocl-icd-libopencl1')"

static int device_supports_fp64(cl_device_id device)
{
    cl_device_fp_config cfg = 0;
    if (clGetDeviceInfo(device, CL_DEVICE_DOUBLE_FP_CONFIG, sizeof cfg, &cfg, NULL) != CL_SUCCESS)
        return 0;
    return cfg != 0;
}

graf_status graf_context_create(cl_context context, cl_device_id device, cl_command_queue queue,
                                graf_context **out)
{
    if (!out) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "graf_context_create: out is NULL");
    *out = NULL;
    if (!context || !device)
        return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE,
                         "graf_context_create: cl_context and cl_device_id are required");

    graf_context *ctx = calloc(1, sizeof *ctx);
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_OUT_OF_HOST_MEMORY, "graf_context_create");

    cl_int err = clRetainContext(context);
    if (err != CL_SUCCESS) {
        free(ctx);
        return graf_fail(NULL, (graf_status)err, "graf_context_create: clRetainContext");
    }
    ctx->context = context;
    err = clRetainDevice(device);
    if (err != CL_SUCCESS) {
        clReleaseContext(context);
        free(ctx);
        return graf_fail(NULL, (graf_status)err, "graf_context_create: clRetainDevice");
    }
    ctx->device = device;

    if (queue) {
        err = clRetainCommandQueue(queue);
    } else {
        queue = clCreateCommandQueue(context, device, 0, &err);
    }
    if (err != CL_SUCCESS) {
        graf_context_release(ctx);
        return graf_fail(NULL, (graf_status)err, "graf_context_create: command queue");
    }
    ctx->queue = queue;
    ctx->device_has_fp64 = device_supports_fp64(device);
    *out = ctx;
    return GRAF_SUCCESS;
}

void graf_context_release(graf_context *ctx)
{
    if (!ctx) return;
    graf_program *p = ctx->programs;
    while (p) {
        graf_program *next = p->next;
        for (size_t i = 0; i < p->kernel_count; ++i) {
            clReleaseKernel(p->kernels[i].kernel);
            free(p->kernels[i].name);
        }
        free(p->kernels);
        if (p->program) clReleaseProgram(p->program);
        free(p->family);
        free(p->options);
        free(p->build_log);
        free(p);
        p = next;
    }
    if (ctx->queue) clReleaseCommandQueue(ctx->queue);
    if (ctx->device) clReleaseDevice(ctx->device);
    if (ctx->context) clReleaseContext(ctx->context);
    free(ctx);
}

cl_context graf_context_cl_context(const graf_context *ctx) { return ctx ? ctx->context : NULL; }
cl_device_id graf_context_device(const graf_context *ctx) { return ctx ? ctx->device : NULL; }
cl_command_queue graf_context_queue(const graf_context *ctx) { return ctx ? ctx->queue : NULL; }
const char *graf_context_last_error(const graf_context *ctx) { return ctx ? ctx->last_error : ""; }

void graf_context_set_fast_math(graf_context *ctx, int on)
{
    if (ctx) ctx->fast_math = on != 0;
}

int graf_context_fast_math(const graf_context *ctx) { return ctx ? ctx->fast_math : 0; }

graf_status graf_context_finish(graf_context *ctx)
{
    if (!ctx) return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "graf_context_finish: ctx is NULL");
    cl_int err = clFinish(ctx->queue);
    return err == CL_SUCCESS ? GRAF_SUCCESS : graf_fail(ctx, (graf_status)err, "clFinish");
}

/* ------------------------------------------------------------ enumeration */

typedef struct platform_list {
    cl_platform_id ids[MAX_PLATFORMS];
    cl_uint count;
} platform_list;

static graf_status list_platforms(platform_list *pl)
{
    pl->count = 0;
    cl_int err = clGetPlatformIDs(MAX_PLATFORMS, pl->ids, &pl->count);
    /* The ICD loader says -1001 (CL_PLATFORM_NOT_FOUND_KHR) when no ICD exists. */
    if (err != CL_SUCCESS || pl->count == 0) return GRAF_ERROR_NO_PLATFORM;
    if (pl->count > MAX_PLATFORMS) pl->count = MAX_PLATFORMS;
    return GRAF_SUCCESS;
}

static cl_uint list_devices(cl_platform_id platform, cl_device_id *ids)
{
    cl_uint n = 0;
    if (clGetDeviceIDs(platform, CL_DEVICE_TYPE_ALL, MAX_DEVICES, ids, &n) != CL_SUCCESS) return 0;
    return n > MAX_DEVICES ? MAX_DEVICES : n;
}

static void platform_name(cl_platform_id p, char *buf, size_t len)
{
    buf[0] = '\0';
    clGetPlatformInfo(p, CL_PLATFORM_NAME, len, buf, NULL);
    buf[len - 1] = '\0';
}

static void device_name(cl_device_id d, char *buf, size_t len)
{
    buf[0] = '\0';
    clGetDeviceInfo(d, CL_DEVICE_NAME, len, buf, NULL);
    buf[len - 1] = '\0';
}

graf_status graf_enumerate_devices(graf_device_fn fn, void *user)
{
    platform_list pl;
    if (list_platforms(&pl) != GRAF_SUCCESS)
        return graf_fail(NULL, GRAF_ERROR_NO_PLATFORM, NO_PLATFORM_HINT);
    for (cl_uint p = 0; p < pl.count; ++p) {
        char pname[256], dname[256];
        cl_device_id devs[MAX_DEVICES];
        platform_name(pl.ids[p], pname, sizeof pname);
        cl_uint nd = list_devices(pl.ids[p], devs);
        for (cl_uint d = 0; d < nd; ++d) {
            device_name(devs[d], dname, sizeof dname);
            if (fn) fn(p, pname, d, dname, user);
        }
    }
    return GRAF_SUCCESS;
}

/* ---------------------------------------------------------------- selector */

/* A selector part matches when empty, equal to the index, or a
 * case-insensitive substring of the name. */
static int part_matches(const char *part, size_t part_len, unsigned index, const char *name)
{
    if (part_len == 0) return 1;
    int all_digits = 1;
    for (size_t i = 0; i < part_len; ++i)
        if (!isdigit((unsigned char)part[i])) all_digits = 0;
    if (all_digits) {
        unsigned long v = strtoul(part, NULL, 10);
        return v == index;
    }
    size_t name_len = strlen(name);
    for (size_t start = 0; start + part_len <= name_len; ++start) {
        size_t k = 0;
        while (k < part_len &&
               tolower((unsigned char)name[start + k]) == tolower((unsigned char)part[k]))
            ++k;
        if (k == part_len) return 1;
    }
    return 0;
}

graf_status graf_context_create_default(const char *selector, graf_context **out)
{
    if (!out)
        return graf_fail(NULL, GRAF_ERROR_NULL_HANDLE, "graf_context_create_default: out is NULL");
    *out = NULL;
    if (!selector) selector = getenv("GRAF_CL_DEVICE");
    if (!selector) selector = "";

    /* "P:D" splits at the first ':'; a bare "D" applies to every platform. */
    const char *colon = strchr(selector, ':');
    const char *pp = colon ? selector : "";
    size_t pp_len = colon ? (size_t)(colon - selector) : 0;
    const char *dp = colon ? colon + 1 : selector;
    size_t dp_len = strlen(dp);

    platform_list pl;
    if (list_platforms(&pl) != GRAF_SUCCESS)
        return graf_fail(NULL, GRAF_ERROR_NO_PLATFORM, NO_PLATFORM_HINT);

    int any_device = 0;
    for (cl_uint p = 0; p < pl.count; ++p) {
        char pname[256];
        platform_name(pl.ids[p], pname, sizeof pname);
        cl_device_id devs[MAX_DEVICES];
        cl_uint nd = list_devices(pl.ids[p], devs);
        if (nd) any_device = 1;
        if (!part_matches(pp, pp_len, p, pname)) continue;
        for (cl_uint d = 0; d < nd; ++d) {
            char dname[256];
            device_name(devs[d], dname, sizeof dname);
            if (!part_matches(dp, dp_len, d, dname)) continue;
            cl_int err;
            cl_context_properties props[] = {CL_CONTEXT_PLATFORM,
                                             (cl_context_properties)pl.ids[p], 0};
            cl_context c = clCreateContext(props, 1, &devs[d], NULL, NULL, &err);
            if (err != CL_SUCCESS)
                return graf_fail(NULL, (graf_status)err, "clCreateContext for device '%s'", dname);
            graf_status st = graf_context_create(c, devs[d], NULL, out);
            clReleaseContext(c); /* the graf_context holds its own reference */
            if (st == GRAF_SUCCESS) graf_log(2, "using OpenCL device '%s' on '%s'", dname, pname);
            return st;
        }
    }
    if (!any_device)
        return graf_fail(NULL, GRAF_ERROR_NO_DEVICE,
                         "OpenCL platforms exist but expose no device; for CPUs install "
                         "'pocl-opencl-icd'");
    return graf_fail(NULL, GRAF_ERROR_DEVICE_NOT_FOUND,
                     "no OpenCL device matches selector '%s' (GRAF_CL_DEVICE); "
                     "'graf-cl devices' lists them",
                     selector);
}
