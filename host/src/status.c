/* status.c — status names and the log sink. */
#include "internal.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static graf_log_fn log_fn = NULL;
static void *log_user = NULL;

void graf_set_log_callback(graf_log_fn fn, void *user)
{
    log_fn = fn;
    log_user = user;
}

/* Prints levels up to $GRAF_CL_LOG_LEVEL (0 error … 3 debug; default 1). */
void graf_log_to_stderr(int level, const char *message, void *user)
{
    static const char *const names[] = {"error", "warning", "info", "debug"};
    (void)user;
    const char *env = getenv("GRAF_CL_LOG_LEVEL");
    int max_level = env && *env ? atoi(env) : 1;
    if (level > max_level) return;
    fprintf(stderr, "graf_cl %s: %s\n", (level >= 0 && level < 4) ? names[level] : "log", message);
}

static void emit(int level, const char *fmt, va_list ap)
{
    if (!log_fn) return;
    char msg[1024];
    vsnprintf(msg, sizeof msg, fmt, ap);
    log_fn(level, msg, log_user);
}

void graf_log(int level, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    emit(level, fmt, ap);
    va_end(ap);
}

graf_status graf_fail(graf_context *ctx, graf_status status, const char *fmt, ...)
{
    char msg[1024];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (ctx) {
        /* Truncation is fine here: the message is for people. */
        size_t room = sizeof ctx->last_error;
        int n = snprintf(ctx->last_error, room, "%.900s", msg);
        if (n > 0 && (size_t)n < room)
            snprintf(ctx->last_error + n, room - (size_t)n, " (%s)", graf_status_string(status));
    }
    graf_log(0, "%s (%s)", msg, graf_status_string(status));
    return status;
}

const char *graf_status_string(graf_status status)
{
    switch ((int)status) {
    case GRAF_SUCCESS: return "GRAF_SUCCESS";
    case GRAF_ERROR_INVALID_ARGUMENT: return "GRAF_ERROR_INVALID_ARGUMENT";
    case GRAF_ERROR_NULL_HANDLE: return "GRAF_ERROR_NULL_HANDLE";
    case GRAF_ERROR_OUT_OF_HOST_MEMORY: return "GRAF_ERROR_OUT_OF_HOST_MEMORY";
    case GRAF_ERROR_NO_PLATFORM: return "GRAF_ERROR_NO_PLATFORM";
    case GRAF_ERROR_NO_DEVICE: return "GRAF_ERROR_NO_DEVICE";
    case GRAF_ERROR_DEVICE_NOT_FOUND: return "GRAF_ERROR_DEVICE_NOT_FOUND";
    case GRAF_ERROR_BUFFER_TOO_SMALL: return "GRAF_ERROR_BUFFER_TOO_SMALL";
    case GRAF_ERROR_SIZE_OVERFLOW: return "GRAF_ERROR_SIZE_OVERFLOW";
    case GRAF_ERROR_SHAPE_MISMATCH: return "GRAF_ERROR_SHAPE_MISMATCH";
    case GRAF_ERROR_DTYPE_MISMATCH: return "GRAF_ERROR_DTYPE_MISMATCH";
    case GRAF_ERROR_BUILD_FAILED: return "GRAF_ERROR_BUILD_FAILED";
    case GRAF_ERROR_KERNEL_NOT_FOUND: return "GRAF_ERROR_KERNEL_NOT_FOUND";
    case GRAF_ERROR_SOURCE_NOT_FOUND: return "GRAF_ERROR_SOURCE_NOT_FOUND";
    case GRAF_ERROR_UNSUPPORTED: return "GRAF_ERROR_UNSUPPORTED";
    case GRAF_ERROR_NOT_CONTIGUOUS: return "GRAF_ERROR_NOT_CONTIGUOUS";
    case GRAF_ERROR_MISALIGNED: return "GRAF_ERROR_MISALIGNED";
    case GRAF_ERROR_IO: return "GRAF_ERROR_IO";
    case GRAF_ERROR_PARSE: return "GRAF_ERROR_PARSE";
    case GRAF_ERROR_MISSING: return "GRAF_ERROR_MISSING";
    case GRAF_ERROR_CONFIG: return "GRAF_ERROR_CONFIG";
    case GRAF_ERROR_NUMERIC: return "GRAF_ERROR_NUMERIC";
    /* The OpenCL codes a library user meets most; the rest get a generic name. */
    case CL_DEVICE_NOT_FOUND: return "CL_DEVICE_NOT_FOUND";
    case CL_DEVICE_NOT_AVAILABLE: return "CL_DEVICE_NOT_AVAILABLE";
    case CL_MEM_OBJECT_ALLOCATION_FAILURE: return "CL_MEM_OBJECT_ALLOCATION_FAILURE";
    case CL_OUT_OF_RESOURCES: return "CL_OUT_OF_RESOURCES";
    case CL_OUT_OF_HOST_MEMORY: return "CL_OUT_OF_HOST_MEMORY";
    case CL_BUILD_PROGRAM_FAILURE: return "CL_BUILD_PROGRAM_FAILURE";
    case CL_INVALID_VALUE: return "CL_INVALID_VALUE";
    case CL_INVALID_PLATFORM: return "CL_INVALID_PLATFORM";
    case CL_INVALID_DEVICE: return "CL_INVALID_DEVICE";
    case CL_INVALID_CONTEXT: return "CL_INVALID_CONTEXT";
    case CL_INVALID_COMMAND_QUEUE: return "CL_INVALID_COMMAND_QUEUE";
    case CL_INVALID_MEM_OBJECT: return "CL_INVALID_MEM_OBJECT";
    case CL_INVALID_BUILD_OPTIONS: return "CL_INVALID_BUILD_OPTIONS";
    case CL_INVALID_KERNEL_NAME: return "CL_INVALID_KERNEL_NAME";
    case CL_INVALID_KERNEL_ARGS: return "CL_INVALID_KERNEL_ARGS";
    case CL_INVALID_ARG_VALUE: return "CL_INVALID_ARG_VALUE";
    case CL_INVALID_ARG_SIZE: return "CL_INVALID_ARG_SIZE";
    case CL_INVALID_WORK_GROUP_SIZE: return "CL_INVALID_WORK_GROUP_SIZE";
    case CL_INVALID_WORK_DIMENSION: return "CL_INVALID_WORK_DIMENSION";
    case CL_INVALID_GLOBAL_OFFSET: return "CL_INVALID_GLOBAL_OFFSET";
    case CL_INVALID_EVENT: return "CL_INVALID_EVENT";
    case CL_INVALID_BUFFER_SIZE: return "CL_INVALID_BUFFER_SIZE";
    default: break;
    }
    if ((int)status < 0 && (int)status > -2000) return "CL_ERROR (an OpenCL error code)";
    return "GRAF_ERROR_UNKNOWN";
}
