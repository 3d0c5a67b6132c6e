/* check.h — the few macros the C tests share. Exit 77 tells meson "skipped". */
#ifndef GRAF_TEST_CHECK_H
#define GRAF_TEST_CHECK_H

#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>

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

/* A context on the default device, or exit 77 when the machine has none. */
static inline graf_context *test_context_or_skip(void)
{
    graf_context *ctx = NULL;
    graf_status st = graf_context_create_default(NULL, &ctx);
    if (st == GRAF_ERROR_NO_PLATFORM || st == GRAF_ERROR_NO_DEVICE) {
        fprintf(stderr, "no OpenCL device: skipping (%s)\n", graf_status_string(st));
        exit(77);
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
