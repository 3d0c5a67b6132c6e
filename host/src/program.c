/* program.c — kernel sources (embedded or from GRAF_CL_KERNEL_DIR), include
 * resolution, and the per-context program cache keyed by (device, family,
 * option string). The device is fixed per context, so the key is the pair. */
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static char *dup_string(const char *s)
{
    size_t n = strlen(s) + 1;
    char *d = malloc(n);
    if (d) memcpy(d, s, n);
    return d;
}

/* Reads the raw text of one kernels/ file. */
static graf_status read_raw(graf_context *ctx, const char *file_name, char **out, size_t *out_len)
{
    const char *dir = getenv("GRAF_CL_KERNEL_DIR");
    if (dir && *dir) {
        char path[4096];
        if ((size_t)snprintf(path, sizeof path, "%s/%s", dir, file_name) >= sizeof path)
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "kernel path too long: %s/%s", dir,
                             file_name);
        FILE *f = fopen(path, "rb");
        if (!f)
            return graf_fail(ctx, GRAF_ERROR_SOURCE_NOT_FOUND,
                             "kernel source '%s' not found (GRAF_CL_KERNEL_DIR=%s)", path, dir);
        graf_status st = GRAF_SUCCESS;
        char *text = NULL;
        long size = -1;
        if (fseek(f, 0, SEEK_END) == 0) size = ftell(f);
        if (size < 0 || fseek(f, 0, SEEK_SET) != 0) {
            st = graf_fail(ctx, GRAF_ERROR_SOURCE_NOT_FOUND, "cannot read '%s'", path);
        } else if (!(text = malloc((size_t)size + 1))) {
            st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "reading '%s'", path);
        } else if (fread(text, 1, (size_t)size, f) != (size_t)size) {
            st = graf_fail(ctx, GRAF_ERROR_SOURCE_NOT_FOUND, "short read of '%s'", path);
        }
        fclose(f);
        if (st != GRAF_SUCCESS) {
            free(text);
            return st;
        }
        text[size] = '\0';
        *out = text;
        *out_len = (size_t)size;
        return GRAF_SUCCESS;
    }
    for (size_t i = 0; i < graf_embedded_file_count; ++i) {
        if (strcmp(graf_embedded_files[i].name, file_name) != 0) continue;
        char *text = malloc(graf_embedded_files[i].size + 1);
        if (!text) return graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "copying '%s'", file_name);
        memcpy(text, graf_embedded_files[i].data, graf_embedded_files[i].size);
        text[graf_embedded_files[i].size] = '\0';
        *out = text;
        *out_len = graf_embedded_files[i].size;
        return GRAF_SUCCESS;
    }
    return graf_fail(ctx, GRAF_ERROR_SOURCE_NOT_FOUND, "no embedded kernel source '%s'",
                     file_name);
}

/* Growable output text. */
typedef struct text_buf {
    char *data;
    size_t len, cap;
} text_buf;

static int text_append(text_buf *t, const char *s, size_t n)
{
    if (t->len + n + 1 > t->cap) {
        size_t cap = t->cap ? t->cap : 4096;
        while (cap < t->len + n + 1) cap *= 2;
        char *d = realloc(t->data, cap);
        if (!d) return 0;
        t->data = d;
        t->cap = cap;
    }
    memcpy(t->data + t->len, s, n);
    t->len += n;
    t->data[t->len] = '\0';
    return 1;
}

#define MAX_INCLUDES 16

/* Replaces each line `#include "name.clh"` by that header (once per header;
 * headers may not include further headers — kept flat on purpose). Other
 * #include lines (e.g. <Random123/philox.h>) are left to the compiler. */
graf_status graf_source_load(graf_context *ctx, const char *file_name, char **out)
{
    *out = NULL;
    char *raw = NULL;
    size_t raw_len = 0;
    graf_status st = read_raw(ctx, file_name, &raw, &raw_len);
    if (st != GRAF_SUCCESS) return st;

    text_buf t = {0};
    char included[MAX_INCLUDES][64];
    int n_included = 0;
    const char *line = raw;
    while (*line && st == GRAF_SUCCESS) {
        const char *eol = strchr(line, '\n');
        size_t line_len = eol ? (size_t)(eol - line + 1) : strlen(line);
        const char *q = line;
        while (*q == ' ' || *q == '\t') ++q;
        char header[64];
        if (strncmp(q, "#include \"", 10) == 0 && sscanf(q + 10, "%63[^\"]\"", header) == 1) {
            int seen = 0;
            for (int i = 0; i < n_included; ++i) seen |= strcmp(included[i], header) == 0;
            if (!seen && n_included < MAX_INCLUDES) {
                strcpy(included[n_included++], header);
                char *htext = NULL;
                size_t hlen = 0;
                st = read_raw(ctx, header, &htext, &hlen);
                if (st == GRAF_SUCCESS && (!text_append(&t, htext, hlen) || !text_append(&t, "\n", 1)))
                    st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "including '%s'", header);
                free(htext);
            }
        } else if (!text_append(&t, line, line_len)) {
            st = graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "loading '%s'", file_name);
        }
        line += line_len;
    }
    free(raw);
    if (st != GRAF_SUCCESS) {
        free(t.data);
        return st;
    }
    if (!t.data && !text_append(&t, "", 0)) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    *out = t.data;
    return GRAF_SUCCESS;
}

const char *const *graf_kernel_families(void)
{
    static const char *names[64];
    static int filled = 0;
    if (!filled) {
        size_t k = 0;
        for (size_t i = 0; i < graf_embedded_file_count && k + 1 < 64; ++i) {
            const char *n = graf_embedded_files[i].name;
            size_t len = strlen(n);
            if (len > 3 && strcmp(n + len - 3, ".cl") == 0) names[k++] = n;
        }
        names[k] = NULL;
        filled = 1;
    }
    return names;
}

#ifndef GRAF_RANDOM123_DIR
#define GRAF_RANDOM123_DIR "/usr/include"
#endif

/* " -I <dir>" for the folder holding Random123/philox.h. */
static graf_status random123_flag(graf_context *ctx, const char *family, char *out, size_t len)
{
    const char *dir = getenv("GRAF_CL_RANDOM123_DIR");
    if (!dir || !*dir) dir = GRAF_RANDOM123_DIR;
    char probe[4096];
    snprintf(probe, sizeof probe, "%s/Random123/philox.h", dir);
    FILE *f = fopen(probe, "r");
    if (!f)
        return graf_fail(ctx, GRAF_ERROR_SOURCE_NOT_FOUND,
                         "kernel family '%s' needs Random123, but '%s' does not exist (install "
                         "librandom123-dev or set GRAF_CL_RANDOM123_DIR)",
                         family, probe);
    fclose(f);
    if (strchr(dir, ' ') || strlen(dir) + 5 >= len)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                         "Random123 folder '%s' must be shorter and contain no spaces", dir);
    snprintf(out, len, " -I %s", dir);
    return GRAF_SUCCESS;
}

static double now_seconds(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static char *fetch_build_log(cl_program program, cl_device_id device)
{
    size_t size = 0;
    if (clGetProgramBuildInfo(program, device, CL_PROGRAM_BUILD_LOG, 0, NULL, &size) != CL_SUCCESS)
        return dup_string("(no build log)");
    char *log = malloc(size + 1);
    if (!log) return NULL;
    if (clGetProgramBuildInfo(program, device, CL_PROGRAM_BUILD_LOG, size, log, NULL) != CL_SUCCESS)
        size = 0;
    log[size] = '\0';
    return log;
}

graf_status graf_program_get(graf_context *ctx, const char *family,
                             const graf_build_options *options, graf_program **out)
{
    if (out) *out = NULL;
    if (!ctx || !family || !options || !out)
        return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "graf_program_get: NULL argument");
    if (options->dtype == GRAF_DTYPE_FLOAT64 && !ctx->device_has_fp64)
        return graf_fail(ctx, GRAF_ERROR_UNSUPPORTED,
                         "kernel family '%s': float64 requested but the device has no cl_khr_fp64",
                         family);

    graf_build_options o = *options;
    if (ctx->fast_math) o.fast_math = 1;
    char opts[1024];
    size_t needed = 0;
    graf_status st = graf_build_options_string(&o, opts, sizeof opts, &needed);
    if (st != GRAF_SUCCESS) return graf_fail(ctx, st, "kernel family '%s': bad build options", family);
    if (needed >= sizeof opts)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "build options longer than %zu",
                         sizeof opts);

    for (graf_program *p = ctx->programs; p; p = p->next) {
        if (strcmp(p->family, family) == 0 && strcmp(p->options, opts) == 0) {
            *out = p;
            return p->program ? GRAF_SUCCESS : GRAF_ERROR_BUILD_FAILED;
        }
    }

    char file_name[256];
    if ((size_t)snprintf(file_name, sizeof file_name, "%s.cl", family) >= sizeof file_name)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "kernel family name too long");
    char *source = NULL;
    st = graf_source_load(ctx, file_name, &source);
    if (st != GRAF_SUCCESS) return st;

    graf_program *p = calloc(1, sizeof *p);
    if (!p || !(p->family = dup_string(family)) || !(p->options = dup_string(opts))) {
        free(source);
        if (p) free(p->family);
        free(p);
        return graf_fail(ctx, GRAF_ERROR_OUT_OF_HOST_MEMORY, "graf_program_get");
    }
    p->owner = ctx;

    /* Sources that use Random123 get its folder as an include path. It is not
     * part of the option string: it says where a header is, not what code
     * is generated, and it differs between machines. */
    char flags[sizeof opts + 4200];
    snprintf(flags, sizeof flags, "%s", opts);
    if (strstr(source, "<Random123/")) {
        st = random123_flag(ctx, family, flags + strlen(flags), sizeof flags - strlen(flags));
        if (st != GRAF_SUCCESS) {
            free(source);
            free(p->family);
            free(p->options);
            free(p);
            return st;
        }
    }

    cl_int err;
    const char *src = source;
    cl_program program = clCreateProgramWithSource(ctx->context, 1, &src, NULL, &err);
    free(source);
    double t0 = now_seconds();
    if (err == CL_SUCCESS) err = clBuildProgram(program, 1, &ctx->device, flags, NULL, NULL);
    p->build_seconds = now_seconds() - t0;
    if (program) p->build_log = fetch_build_log(program, ctx->device);
    if (!p->build_log) p->build_log = dup_string("");

    p->next = ctx->programs; /* failed builds are cached too: same inputs, same failure */
    ctx->programs = p;
    *out = p;
    if (err != CL_SUCCESS) {
        if (program) clReleaseProgram(program);
        return graf_fail(ctx, GRAF_ERROR_BUILD_FAILED,
                         "kernel family '%s' failed to build with '%s' (OpenCL %d): %.600s", family,
                         opts, (int)err, p->build_log ? p->build_log : "");
    }
    p->program = program;
    graf_log(3, "built '%s' in %.3f s with '%s'", family, p->build_seconds, opts);
    return GRAF_SUCCESS;
}

const char *graf_program_build_log(const graf_program *p) { return p && p->build_log ? p->build_log : ""; }
double graf_program_build_seconds(const graf_program *p) { return p ? p->build_seconds : 0.0; }
const char *graf_program_options(const graf_program *p) { return p ? p->options : ""; }

graf_status graf_program_kernel(graf_program *p, const char *name, cl_kernel *out)
{
    if (out) *out = NULL;
    if (!p || !name || !out) return graf_fail(p ? p->owner : NULL, GRAF_ERROR_NULL_HANDLE,
                                              "graf_program_kernel: NULL argument");
    if (!p->program)
        return graf_fail(p->owner, GRAF_ERROR_BUILD_FAILED, "kernel '%s': family '%s' did not build",
                         name, p->family);
    for (size_t i = 0; i < p->kernel_count; ++i) {
        if (strcmp(p->kernels[i].name, name) == 0) {
            *out = p->kernels[i].kernel;
            return GRAF_SUCCESS;
        }
    }
    cl_int err;
    cl_kernel k = clCreateKernel(p->program, name, &err);
    if (err != CL_SUCCESS)
        return graf_fail(p->owner, GRAF_ERROR_KERNEL_NOT_FOUND, "no kernel '%s' in family '%s' (%d)",
                         name, p->family, (int)err);
    if (p->kernel_count == p->kernel_capacity) {
        size_t cap = p->kernel_capacity ? 2 * p->kernel_capacity : 8;
        graf_kernel_entry *e = realloc(p->kernels, cap * sizeof *e);
        if (!e) {
            clReleaseKernel(k);
            return graf_fail(p->owner, GRAF_ERROR_OUT_OF_HOST_MEMORY, "kernel table");
        }
        p->kernels = e;
        p->kernel_capacity = cap;
    }
    char *copy = dup_string(name);
    if (!copy) {
        clReleaseKernel(k);
        return graf_fail(p->owner, GRAF_ERROR_OUT_OF_HOST_MEMORY, "kernel name");
    }
    p->kernels[p->kernel_count].name = copy;
    p->kernels[p->kernel_count].kernel = k;
    p->kernel_count++;
    *out = k;
    return GRAF_SUCCESS;
}
