/* fuzz_safetensors.c — graf_safetensors_load, then every accessor on what it accepted. */
#include "fuzz.h"

#include <stdlib.h>
#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    const char *path = fuzz_write_temp(data, size, ".safetensors");
    graf_safetensors *st = NULL;
    char err[512];
    fuzz_accepted = path && graf_safetensors_load(path, &st, err, sizeof err) == GRAF_SUCCESS;
    for (size_t i = 0; st && i < graf_safetensors_count(st); ++i) {
        const graf_file_tensor *t = graf_safetensors_at(st, i);
        if (graf_safetensors_find(st, t->name) != t) abort(); /* names are unique */
        volatile unsigned char sum = 0;
        for (size_t b = 0; b < t->nbytes; ++b) sum += ((const unsigned char *)t->data)[b];
        if (t->numel <= 4096) {
            float out[4096];
            graf_file_tensor_to_f32(t, out, t->numel, err, sizeof err);
        }
    }
    graf_safetensors_metadata(st, "format");
    graf_safetensors_free(st);
    return 0;
}

void fuzz_seeds(fuzz_emit_fn emit, void *user)
{
    static const char *const headers[] = {
        "{\"__metadata__\":{\"format\":\"pt\"},\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
        "\"b\":{\"dtype\":\"F64\",\"shape\":[],\"data_offsets\":[8,16]},\"c\":{\"dtype\":\"U8\",\"shape\":[0,3],"
        "\"data_offsets\":[16,16]}}  ",
        "{}",
    };
    static const size_t data_bytes[] = {16, 0};
    for (int k = 0; k < 2; ++k) {
        size_t n = strlen(headers[k]);
        unsigned char buf[512] = {0};
        for (int i = 0; i < 8; ++i) buf[i] = (unsigned char)((uint64_t)n >> (8 * i));
        memcpy(buf + 8, headers[k], n);
        for (size_t i = 0; i < data_bytes[k]; ++i) buf[8 + n + i] = (unsigned char)(i * 37);
        emit(k ? "empty" : "three", buf, 8 + n + data_bytes[k], user);
    }
}
