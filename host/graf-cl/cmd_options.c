/* graf-cl options — prints graf_build_options_string() for the flags given,
 * so that tests can compare the C and Python option builders. */
#include "commands.h"
#include "graf_cl.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static int parse_uint(const char *flag, const char *text, unsigned *out)
{
    char *end = NULL;
    unsigned long v = strtoul(text, &end, 10);
    if (!*text || *end || v > 1u << 20) {
        fprintf(stderr, "graf-cl options: %s expects a non-negative integer, got '%s'\n", flag, text);
        return 0;
    }
    *out = (unsigned)v;
    return 1;
}

static int parse_features(const char *list, uint32_t *out)
{
    char buf[512];
    snprintf(buf, sizeof buf, "%s", list);
    for (char *tok = strtok(buf, ","); tok; tok = strtok(NULL, ",")) {
        int found = 0;
        for (unsigned b = 0; b < GRAF_FEATURE_COUNT; ++b)
            if (strcmp(tok, graf_feature_name(b)) == 0) {
                *out |= 1u << b;
                found = 1;
            }
        if (!found) {
            fprintf(stderr, "graf-cl options: unknown feature '%s'\n", tok);
            return 0;
        }
    }
    return 1;
}

int cmd_options(int argc, char **argv)
{
    graf_build_options o = graf_build_options_default();
    for (int i = 1; i < argc; ++i) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        int ok = 1;
        if (strcmp(a, "--fast-math") == 0) {
            o.fast_math = 1;
            continue;
        }
        if (!v) {
            fprintf(stderr, "graf-cl options: %s needs a value\n", a);
            return 2;
        }
        ++i;
        if (strcmp(a, "--dtype") == 0) {
            if (strcmp(v, "float32") == 0) o.dtype = GRAF_DTYPE_FLOAT32;
            else if (strcmp(v, "float64") == 0) o.dtype = GRAF_DTYPE_FLOAT64;
            else {
                fprintf(stderr, "graf-cl options: --dtype is float32 or float64, got '%s'\n", v);
                return 2;
            }
        } else if (strcmp(a, "--wg-x") == 0) ok = parse_uint(a, v, &o.wg_x);
        else if (strcmp(a, "--wg-y") == 0) ok = parse_uint(a, v, &o.wg_y);
        else if (strcmp(a, "--tile-m") == 0) ok = parse_uint(a, v, &o.tile_m);
        else if (strcmp(a, "--tile-n") == 0) ok = parse_uint(a, v, &o.tile_n);
        else if (strcmp(a, "--features") == 0) ok = parse_features(v, &o.features);
        else {
            fprintf(stderr, "graf-cl options: unknown flag '%s'\n", a);
            return 2;
        }
        if (!ok) return 2;
    }
    char buf[1024];
    graf_status st = graf_build_options_string(&o, buf, sizeof buf, NULL);
    if (st != GRAF_SUCCESS) {
        fprintf(stderr, "graf-cl options: %s\n", graf_status_string(st));
        return 1;
    }
    printf("%s\n", buf);
    return 0;
}
