/* graf-cl inspect FILE… — what a .safetensors or .npy file holds: one line
 * per tensor with dtype, shape and the sum of its values (a cheap checksum
 * that tests compare with numpy). */
#include "commands.h"
#include "graf_cl.h"

#include <stdio.h>
#include <string.h>

static double tensor_sum(const graf_file_tensor *t)
{
    const unsigned char *p = t->data;
    double s = 0;
    for (size_t i = 0; i < t->numel; ++i) {
        switch (t->dtype) {
        case GRAF_FILE_F32: { float v; memcpy(&v, p + 4 * i, 4); s += v; break; }
        case GRAF_FILE_F64: { double v; memcpy(&v, p + 8 * i, 8); s += v; break; }
        case GRAF_FILE_I64: { long long v; memcpy(&v, p + 8 * i, 8); s += (double)v; break; }
        case GRAF_FILE_I32: { int v; memcpy(&v, p + 4 * i, 4); s += v; break; }
        case GRAF_FILE_U8: case GRAF_FILE_BOOL: s += p[i]; break;
        case GRAF_FILE_I8: s += (signed char)p[i]; break;
        default: return 0.0; /* half types: no checksum */
        }
    }
    return s;
}

static void print_tensor(const graf_file_tensor *t)
{
    printf("%s %s [", t->name, graf_file_dtype_name(t->dtype));
    for (int d = 0; d < t->ndim; ++d) printf("%s%zu", d ? ", " : "", t->shape[d]);
    printf("] sum=%.17g\n", tensor_sum(t));
}

static int ends_with(const char *s, const char *suffix)
{
    size_t n = strlen(s), m = strlen(suffix);
    return n >= m && strcmp(s + n - m, suffix) == 0;
}

int cmd_inspect(int argc, char **argv)
{
    if (argc < 2) {
        fprintf(stderr, "usage: graf-cl inspect FILE.safetensors|FILE.npy ...\n");
        return 2;
    }
    int rc = 0;
    for (int i = 1; i < argc; ++i) {
        char err[1024] = "";
        if (ends_with(argv[i], ".npy")) {
            graf_npy npy;
            if (graf_npy_load(argv[i], &npy, err, sizeof err) != GRAF_SUCCESS) {
                fprintf(stderr, "graf-cl inspect: %s\n", err);
                rc = 1;
                continue;
            }
            print_tensor(&npy.tensor);
            graf_npy_free(&npy);
        } else {
            graf_safetensors *st = NULL;
            if (graf_safetensors_load(argv[i], &st, err, sizeof err) != GRAF_SUCCESS) {
                fprintf(stderr, "graf-cl inspect: %s\n", err);
                rc = 1;
                continue;
            }
            for (size_t k = 0; k < graf_safetensors_count(st); ++k) print_tensor(graf_safetensors_at(st, k));
            graf_safetensors_free(st);
        }
    }
    return rc;
}
