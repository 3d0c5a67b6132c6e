/* driver.c — a main() for the fuzz targets when libFuzzer is not linked in
 * (tests/fuzz/README.md):
 *
 *   fuzz_X_loop FILE|DIR...                 replay: every file once; a file
 *                                           named ok-* must be accepted and
 *                                           bad-* refused (the regression
 *                                           corpus: meson test runs it)
 *   fuzz_X_loop --write-seeds DIR           the target's valid seed inputs
 *   fuzz_X_loop --mutate SECONDS [--seed N] DIR...
 *                                           a mutation loop from the seeds
 *                                           and DIRs' files for SECONDS
 *
 * A crash, sanitizer report or input running past 10 s writes the input to
 * fuzz-crash-<target> (or $GRAF_CL_FUZZ_ARTIFACT) before the process dies. */
#include "fuzz.h"

#include <dirent.h>
#include <fcntl.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define MAX_INPUT (1 << 16)
#define INPUT_SECONDS 10

static const char *target = "fuzz";
static const uint8_t *current;
static size_t current_size;

/* Async-signal-safe: open/write/close only. */
static void save_current(const char *why)
{
    const char *path = getenv("GRAF_CL_FUZZ_ARTIFACT");
    char buf[512];
    if (!path) {
        snprintf(buf, sizeof buf, "fuzz-crash-%s", target);
        path = buf;
    }
    int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
    if (fd >= 0) {
        if (current_size && write(fd, current, current_size) < 0) { /* nothing more to do */ }
        close(fd);
    }
    const char *msg[] = {"\nfuzz: ", why, "; the input is in ", path, "\n"};
    for (int i = 0; i < 5; ++i)
        if (write(2, msg[i], strlen(msg[i])) < 0) break;
}

void __sanitizer_set_death_callback(void (*callback)(void)) __attribute__((weak));
static void on_sanitizer_death(void) { save_current("sanitizer report"); }

static void on_signal(int sig)
{
    save_current(sig == SIGALRM ? "input ran past 10 s (a hang?)" : "crash");
    signal(sig, SIG_DFL);
    raise(sig == SIGALRM ? SIGABRT : sig);
}

static void run_one(const uint8_t *data, size_t size)
{
    current = data;
    current_size = size;
    alarm(INPUT_SECONDS);
    LLVMFuzzerTestOneInput(data, size);
    alarm(0);
    current = NULL; /* a leak report at exit must not save a freed input */
    current_size = 0;
}

/* --------------------------------------------------------------- corpus */

typedef struct corpus {
    uint8_t **data;
    size_t *size;
    size_t count, cap;
} corpus;

static void corpus_add(corpus *c, const void *data, size_t size)
{
    if (size > MAX_INPUT) size = MAX_INPUT;
    if (c->count == c->cap) {
        c->cap = c->cap ? 2 * c->cap : 64;
        c->data = realloc(c->data, c->cap * sizeof *c->data);
        c->size = realloc(c->size, c->cap * sizeof *c->size);
        if (!c->data || !c->size) abort();
    }
    c->data[c->count] = malloc(size ? size : 1);
    if (!c->data[c->count]) abort();
    memcpy(c->data[c->count], data, size);
    c->size[c->count++] = size;
}

static void corpus_free(corpus *c)
{
    for (size_t i = 0; i < c->count; ++i) free(c->data[i]);
    free(c->data);
    free(c->size);
}

static void add_seed(const char *name, const void *data, size_t size, void *user)
{
    (void)name;
    corpus_add(user, data, size);
}

static unsigned char *read_all(const char *path, size_t *size)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    unsigned char *buf = malloc(MAX_INPUT);
    *size = buf ? fread(buf, 1, MAX_INPUT, f) : 0;
    fclose(f);
    return buf;
}

/* Calls visit for path, or for each regular file in it when a folder (sorted). */
static int for_each_file(const char *path, int (*visit)(const char *file, void *user), void *user)
{
    struct stat sb;
    if (stat(path, &sb) != 0) {
        fprintf(stderr, "fuzz: %s: no such file or folder\n", path);
        return 1;
    }
    if (!S_ISDIR(sb.st_mode)) return visit(path, user);
    struct dirent **names;
    int n = scandir(path, &names, NULL, alphasort), failures = 0;
    for (int i = 0; i < n; ++i) {
        char file[4096];
        snprintf(file, sizeof file, "%s/%s", path, names[i]->d_name);
        if (names[i]->d_name[0] != '.' && stat(file, &sb) == 0 && S_ISREG(sb.st_mode)) failures += visit(file, user);
        free(names[i]);
    }
    free(names);
    return failures;
}

static int replay(const char *file, void *user)
{
    (void)user;
    size_t size = 0;
    unsigned char *data = read_all(file, &size);
    if (!data) {
        fprintf(stderr, "fuzz: %s: cannot read\n", file);
        return 1;
    }
    run_one(data, size);
    free(data);
    const char *base = strrchr(file, '/') ? strrchr(file, '/') + 1 : file;
    int want = !strncmp(base, "ok-", 3) ? 1 : !strncmp(base, "bad-", 4) ? 0 : -1;
    if (want >= 0 && fuzz_accepted != want) {
        fprintf(stderr, "fuzz: %s: %s, expected %s\n", file, fuzz_accepted ? "accepted" : "refused",
                want ? "accepted" : "refused");
        return 1;
    }
    return 0;
}

static int add_file(const char *file, void *user)
{
    size_t size = 0;
    unsigned char *data = read_all(file, &size);
    if (data) corpus_add(user, data, size);
    free(data);
    return 0;
}

/* ------------------------------------------------------------- mutation */

static uint64_t rng_state;
static uint64_t next_random(void)
{
    rng_state ^= rng_state << 13;
    rng_state ^= rng_state >> 7;
    rng_state ^= rng_state << 17;
    return rng_state;
}
static size_t below(size_t n) { return n ? (size_t)(next_random() % n) : 0; }

/* Tokens that matter to these formats: JSON/YAML/Python syntax, escapes,
 * numbers at the edges, the safetensors key. */
static const char *const tokens[] = {
    "{", "}", "[", "]", "(", ")", ",", ":", "\"", "'", "\n", "\\", "\\u0000", "\\ud800", "- ", ": ", "&a", "*a",
    "---", "0", "-1", "1e400", "nan", "4294967296", "18446744073709551616", "9007199254740993", "True", "False",
    "__metadata__", "data_offsets", "dtype", "shape", "F32", "descr", "<f4", "fortran_order", "\xc0\xaf", "\xed\xa0\x80",
    "v 0 0 0\n", "f 1 2 3\n", "f -9 1 2\n", "\x00"};

static size_t mutate(uint8_t *buf, size_t size, const corpus *c)
{
    int ops = 1 + (int)below(6);
    for (int op = 0; op < ops; ++op) {
        size_t at = below(size + 1);
        switch (below(8)) {
        case 0: if (size) buf[below(size)] ^= (uint8_t)(1u << below(8)); break;
        case 1: if (size) buf[below(size)] = (uint8_t)next_random(); break;
        case 2: /* delete a run */
            if (size) {
                size_t n = 1 + below(size - at < 16 ? size - at + 1 : 16);
                if (at + n > size) n = size - at;
                memmove(buf + at, buf + at + n, size - at - n);
                size -= n;
            }
            break;
        case 3: /* duplicate a run (of at most 256 bytes) */
            if (size && size + 256 <= MAX_INPUT) {
                uint8_t run[256];
                size_t from = below(size), n = 1 + below(size - from);
                if (n > sizeof run) n = sizeof run;
                memcpy(run, buf + from, n);
                memmove(buf + at + n, buf + at, size - at);
                memcpy(buf + at, run, n);
                size += n;
            }
            break;
        case 4: case 5: { /* insert a token */
            const char *t = tokens[below(sizeof tokens / sizeof *tokens)];
            size_t n = strlen(t) ? strlen(t) : 1;
            if (size + n <= MAX_INPUT) {
                memmove(buf + at + n, buf + at, size - at);
                memcpy(buf + at, t, n);
                size += n;
            }
            break;
        }
        case 6: /* splice in part of another input */
            if (c->count) {
                size_t k = below(c->count), from = below(c->size[k]), n = below(c->size[k] - from + 1);
                if (n > 256) n = 256;
                if (size + n <= MAX_INPUT) {
                    memmove(buf + at + n, buf + at, size - at);
                    memcpy(buf + at, c->data[k] + from, n);
                    size += n;
                }
            }
            break;
        case 7: /* an 8-byte little-endian length (safetensors) near the edges */
            if (size >= 8) {
                static const uint64_t edges[] = {0, 1, 7, 8, 0xffffffffu, 0x7fffffffffffffffu, ~(uint64_t)0};
                uint64_t v = below(2) ? edges[below(7)] : (uint64_t)below(size * 2);
                for (int i = 0; i < 8; ++i) buf[i] = (uint8_t)(v >> (8 * i));
            }
            break;
        }
    }
    return size;
}

int main(int argc, char **argv)
{
    const char *slash = strrchr(argv[0], '/');
    target = slash ? slash + 1 : argv[0];
    signal(SIGSEGV, on_signal);
    signal(SIGBUS, on_signal);
    signal(SIGFPE, on_signal);
    signal(SIGILL, on_signal);
    signal(SIGABRT, on_signal);
    signal(SIGALRM, on_signal);
    if (__sanitizer_set_death_callback) __sanitizer_set_death_callback(on_sanitizer_death);
    setenv("GRAF_CL_LOG_LEVEL", "-1", 0); /* the library's error log would flood the output */

    if (argc == 3 && !strcmp(argv[1], "--write-seeds")) {
        corpus seeds = {0};
        fuzz_seeds(add_seed, &seeds);
        for (size_t i = 0; i < seeds.count; ++i) {
            char path[4096];
            snprintf(path, sizeof path, "%s/seed-%zu", argv[2], i);
            FILE *f = fopen(path, "wb");
            int ok = f && fwrite(seeds.data[i], 1, seeds.size[i], f) == seeds.size[i];
            if (f && fclose(f) != 0) ok = 0;
            if (!ok) {
                fprintf(stderr, "fuzz: cannot write %s\n", path);
                corpus_free(&seeds);
                return 1;
            }
        }
        corpus_free(&seeds);
        return 0;
    }
    if (argc >= 3 && !strcmp(argv[1], "--mutate")) {
        double seconds = atof(argv[2]);
        int first = 3;
        rng_state = (uint64_t)time(NULL) * 2654435761u + (uint64_t)getpid();
        if (argc >= 5 && !strcmp(argv[3], "--seed")) {
            rng_state = strtoull(argv[4], NULL, 10) * 2654435761u + 1;
            first = 5;
        }
        uint64_t seed = rng_state;
        corpus c = {0};
        fuzz_seeds(add_seed, &c);
        for (int i = first; i < argc; ++i) for_each_file(argv[i], add_file, &c);
        if (!c.count) corpus_add(&c, "", 0);
        uint8_t *buf = malloc(MAX_INPUT);
        size_t runs = 0, accepted = 0;
        struct timespec t0, t;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        do {
            size_t k = below(c.count), size = c.size[k];
            memcpy(buf, c.data[k], size);
            size = mutate(buf, size, &c);
            run_one(buf, size);
            ++runs;
            if (fuzz_accepted && ++accepted % 64 == 1 && c.count < 4096) corpus_add(&c, buf, size);
            clock_gettime(CLOCK_MONOTONIC, &t);
        } while ((double)(t.tv_sec - t0.tv_sec) + 1e-9 * (double)(t.tv_nsec - t0.tv_nsec) < seconds);
        printf("%s: %zu mutated inputs in %.0f s (%zu accepted), seed %llu: no crash\n", target, runs, seconds,
               accepted, (unsigned long long)seed);
        corpus_free(&c);
        free(buf);
        return 0;
    }
    if (argc < 2 || argv[1][0] == '-') {
        fprintf(stderr, "usage: %s FILE|DIR... | --write-seeds DIR | --mutate SECONDS [--seed N] [DIR...]\n", target);
        return 2;
    }
    int failures = 0;
    corpus seeds = {0};
    fuzz_seeds(add_seed, &seeds); /* the seeds must be accepted: they are valid by construction */
    for (size_t i = 0; i < seeds.count; ++i) {
        run_one(seeds.data[i], seeds.size[i]);
        if (!fuzz_accepted) fprintf(stderr, "fuzz: seed %zu refused\n", i), ++failures;
    }
    corpus_free(&seeds);
    for (int i = 1; i < argc; ++i) failures += for_each_file(argv[i], replay, NULL);
    printf("%s: %s\n", target, failures ? "FAILED" : "every corpus file as expected, no crash");
    return failures ? 1 : 0;
}
