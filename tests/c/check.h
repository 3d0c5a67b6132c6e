/* check.h — the few macros the C tests share. Exit 77 tells meson "skipped"
 * (never under CI: see test_skip_code). */
#ifndef GRAF_TEST_CHECK_H
#define GRAF_TEST_CHECK_H

#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int check_failures = 0;

#define CHECK(cond)                                                                            \
    do {                                                                                       \
        if (!(cond)) {                                                                         \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond);          \
            check_failures++;                                                                  \
        }                                                                                      \
    } while (0)

#define CHECK_STATUS(expr, want)                                                               \
    do {                                                                                       \
        graf_status got_ = (expr);                                                             \
        if (got_ != (want)) {                                                                  \
            fprintf(stderr, "%s:%d: %s returned %s, expected %s\n", __FILE__, __LINE__, #expr, \
                    graf_status_string(got_), graf_status_string(want));                       \
            check_failures++;                                                                  \
        }                                                                                      \
    } while (0)

/* Under meson (GRAF_CL_BUILD_DIR set) or CI (CI=true) a missing device or
 * extension fails the test; elsewhere it is a skip. */
static inline int test_under_ci(void)
{
    const char *build = getenv("GRAF_CL_BUILD_DIR"), *ci = getenv("CI");
    return (build && *build) || (ci && (!strcmp(ci, "true") || !strcmp(ci, "TRUE")));
}

/* Exit code for "this machine cannot run the test": 77 (meson's skip), or 1
 * under CI. */
static inline int test_skip_code(const char *why)
{
    if (test_under_ci()) {
        fprintf(stderr, "%s: a failure, not a skip (GRAF_CL_BUILD_DIR or CI=true is set)\n", why);
        return 1;
    }
    fprintf(stderr, "%s: skipping\n", why);
    return 77;
}

/* A context on the default device, or exit 77 when the machine has none. */
static inline graf_context *test_context_or_skip(void)
{
    graf_context *ctx = NULL;
    graf_status st = graf_context_create_default(NULL, &ctx);
    if (st == GRAF_ERROR_NO_PLATFORM || st == GRAF_ERROR_NO_DEVICE) {
        fprintf(stderr, "no OpenCL device (%s)\n", graf_status_string(st));
        exit(test_skip_code("no OpenCL device"));
    }
    if (st != GRAF_SUCCESS) {
        fprintf(stderr, "context creation failed: %s\n", graf_status_string(st));
        exit(1);
    }
    return ctx;
}

static inline int check_report(const char *name)
{
    if (check_failures) fprintf(stderr, "%s: %d check(s) failed\n", name, check_failures);
    else printf("%s: all checks passed\n", name);
    return check_failures ? 1 : 0;
}

#endif
