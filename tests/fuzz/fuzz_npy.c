/* fuzz_npy.c — graf_npy_load, then a read of every data byte it accepted. */
#include "fuzz.h"

#include <stdio.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    const char *path = fuzz_write_temp(data, size, ".npy");
    graf_npy npy;
    char err[512];
    fuzz_accepted = path && graf_npy_load(path, &npy, err, sizeof err) == GRAF_SUCCESS;
    if (fuzz_accepted) {
        volatile unsigned char sum = 0;
        for (size_t b = 0; b < npy.tensor.nbytes; ++b) sum += ((const unsigned char *)npy.tensor.data)[b];
        graf_npy_free(&npy);
    }
    return 0;
}

void fuzz_seeds(fuzz_emit_fn emit, void *user)
{
    static const char *const dicts[] = {
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (5,), }",
        "{'descr': '<f8', 'fortran_order': False, 'shape': (), }",
    };
    static const size_t data_bytes[] = {24, 5, 8};
    for (int k = 0; k < 3; ++k) {
        unsigned char buf[256] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
        size_t n = strlen(dicts[k]), hlen = (10 + n + 1 + 63) / 64 * 64 - 10;
        buf[8] = (unsigned char)hlen;
        memset(buf + 10, ' ', hlen);
        memcpy(buf + 10, dicts[k], n);
        buf[10 + hlen - 1] = '\n';
        char name[16];
        snprintf(name, sizeof name, "seed%d", k);
        emit(name, buf, 10 + hlen + data_bytes[k], user);
    }
}
