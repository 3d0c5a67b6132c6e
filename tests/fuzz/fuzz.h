/* fuzz.h — what every parser's fuzz target provides (tests/fuzz/README.md).
 *
 * LLVMFuzzerTestOneInput is libFuzzer's entry point: it feeds one input to
 * the parser and must never crash, hang, leak or trip a sanitizer, whatever
 * the bytes. fuzz_seeds emits valid inputs to start mutating from, written
 * with the library's own writers where it has them. fuzz_accepted is set by
 * the target: 1 when the parser took the input as valid (driver.c checks a
 * regression corpus' ok-* / bad-* names against it). */
#ifndef GRAF_FUZZ_H
#define GRAF_FUZZ_H

#include "graf_cl.h"

#include <stddef.h>
#include <stdint.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

typedef void (*fuzz_emit_fn)(const char *name, const void *data, size_t size, void *user);
void fuzz_seeds(fuzz_emit_fn emit, void *user);

extern int fuzz_accepted;

/* The loaders read files: the input goes to one temporary file per process
 * (in $GRAF_CL_FUZZ_TMPDIR, else /dev/shm, else $TMPDIR), rewritten for each input. suffix picks the format where
 * the extension matters (".png"). Returns its path, or NULL. */
const char *fuzz_write_temp(const uint8_t *data, size_t size, const char *suffix);

#endif
