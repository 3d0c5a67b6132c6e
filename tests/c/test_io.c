/* test_io.c — safetensors and .npy round trips, and every kind of malformed
 * file (including each truncation of a valid one) gives a named status and
 * a message with the path, never a crash (run under ASan in CI). */
#include "check.h"

#include <dirent.h>
#include <signal.h>
#include <stdint.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

static char dir[] = "/tmp/graf_cl_io_XXXXXX";

static void path_in(char *buf, size_t len, const char *name) { snprintf(buf, len, "%s/%s", dir, name); }

static void write_bytes(const char *path, const void *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    CHECK(f != NULL);
    if (!f) return;
    CHECK(fwrite(data, 1, n, f) == n);
    fclose(f);
}

static unsigned char *read_bytes(const char *path, size_t *n)
{
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    *n = (size_t)ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *b = malloc(*n + 1);
    if (fread(b, 1, *n, f) != *n) *n = 0;
    fclose(f);
    return b;
}

static void test_safetensors_roundtrip(void)
{
    char path[512];
    path_in(path, sizeof path, "a.safetensors");
    float w[6] = {1, 2, 3, 4, 5, 6.5f};
    double b[3] = {-1, 0.25, 1e300};
    unsigned char u[5] = {0, 1, 2, 254, 255};
    size_t sw[2] = {2, 3}, sb[1] = {3}, su[1] = {5};
    graf_safetensors_writer *wr = NULL;
    CHECK_STATUS(graf_safetensors_writer_new(&wr), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "generator.pts_linears.0.weight", GRAF_FILE_F32, 2, sw, w), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "generator.pts_linears.0.bias", GRAF_FILE_F64, 1, sb, b), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "u8", GRAF_FILE_U8, 1, su, u), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "scalar", GRAF_FILE_F32, 0, NULL, w), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_add(wr, "u8", GRAF_FILE_U8, 1, su, u), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_safetensors_writer_metadata(wr, "it", "1234"), GRAF_SUCCESS);
    CHECK_STATUS(graf_safetensors_writer_save(wr, path, NULL, 0), GRAF_SUCCESS);
    graf_safetensors_writer_free(wr);

    graf_safetensors *st = NULL;
    char err[512];
    CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_SUCCESS);
    CHECK(graf_safetensors_count(st) == 4);
    const graf_file_tensor *t = graf_safetensors_find(st, "generator.pts_linears.0.weight");
    CHECK(t && t->dtype == GRAF_FILE_F32 && t->ndim == 2 && t->shape[0] == 2 && t->shape[1] == 3);
    float back[6];
    CHECK_STATUS(graf_file_tensor_to_f32(t, back, 6, err, sizeof err), GRAF_SUCCESS);
    CHECK(memcmp(back, w, sizeof w) == 0);
    CHECK_STATUS(graf_file_tensor_to_f32(t, back, 5, err, sizeof err), GRAF_ERROR_SHAPE_MISMATCH);
    t = graf_safetensors_find(st, "generator.pts_linears.0.bias");
    CHECK(t && t->dtype == GRAF_FILE_F64 && memcmp(t->data, b, sizeof b) == 0);
    t = graf_safetensors_find(st, "scalar");
    CHECK(t && t->ndim == 0 && t->numel == 1);
    t = graf_safetensors_find(st, "u8");
    CHECK_STATUS(graf_file_tensor_to_f32(t, back, 5, err, sizeof err), GRAF_ERROR_DTYPE_MISMATCH);
    CHECK(strstr(err, "'u8'") != NULL);
    CHECK(graf_safetensors_find(st, "missing") == NULL);
    CHECK(graf_safetensors_metadata(st, "it") && strcmp(graf_safetensors_metadata(st, "it"), "1234") == 0);
    graf_safetensors_free(st);

    /* Every truncation of the valid file is rejected with a message naming it. */
    size_t n = 0;
    unsigned char *bytes = read_bytes(path, &n);
    CHECK(bytes && n > 100);
    char cut[512];
    path_in(cut, sizeof cut, "cut.safetensors");
    int accepted = 0;
    for (size_t len = 0; bytes && len < n; ++len) {
        write_bytes(cut, bytes, len);
        err[0] = '\0';
        graf_status s = graf_safetensors_load(cut, &st, err, sizeof err);
        if (s == GRAF_SUCCESS) {
            accepted++;
            graf_safetensors_free(st);
        } else {
            CHECK(s == GRAF_ERROR_PARSE);
            CHECK(strstr(err, "cut.safetensors") != NULL);
        }
    }
    CHECK(accepted == 0);
    /* Flipping bytes of the header never crashes (result may be valid JSON). */
    for (size_t i = 8; bytes && i < 80; ++i) {
        unsigned char saved = bytes[i];
        bytes[i] = (unsigned char)(saved ^ 0x5a);
        write_bytes(cut, bytes, n);
        if (graf_safetensors_load(cut, &st, err, sizeof err) == GRAF_SUCCESS) graf_safetensors_free(st);
        bytes[i] = saved;
    }
    free(bytes);
    unlink(cut);
    unlink(path);
}

static void expect_bad_header(const char *json, const char *fragment)
{
    char path[512], err[512] = "";
    path_in(path, sizeof path, "bad.safetensors");
    unsigned char buf[1024];
    size_t len = strlen(json);
    for (int i = 0; i < 8; ++i) buf[i] = (unsigned char)((uint64_t)len >> (8 * i));
    memcpy(buf + 8, json, len);
    memset(buf + 8 + len, 0, 16); /* 16 data bytes */
    write_bytes(path, buf, 8 + len + 16);
    graf_safetensors *st = NULL;
    graf_status s = graf_safetensors_load(path, &st, err, sizeof err);
    CHECK(s == GRAF_ERROR_PARSE);
    if (!strstr(err, fragment)) fprintf(stderr, "message '%s' lacks '%s'\n", err, fragment);
    CHECK(strstr(err, fragment) != NULL);
    CHECK(st == NULL);
    unlink(path);
}

static void test_safetensors_malformed(void)
{
    expect_bad_header("[1, 2]", "not a JSON object");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [2]}}", "needs dtype, shape");
    expect_bad_header("{\"a\": {\"dtype\": \"Q7\", \"shape\": [1], \"data_offsets\": [0, 4]}}", "unsupported dtype");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [5], \"data_offsets\": [0, 20]}}", "outside");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [3], \"data_offsets\": [0, 8]}}", "need 12");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [-1], \"data_offsets\": [0, 4]}}", "bad shape");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [0, 8]},"
                      " \"b\": {\"dtype\": \"F32\", \"shape\": [2], \"data_offsets\": [4, 12]}}", "overlap");
    expect_bad_header("{\"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [0, 4]},"
                      " \"a\": {\"dtype\": \"F32\", \"shape\": [1], \"data_offsets\": [4, 8]}}", "twice");
    expect_bad_header("{\"__metadata__\": {\"k\": 3}}", "not a string");
    char err[256] = "";
    graf_safetensors *st = NULL;
    CHECK_STATUS(graf_safetensors_load("/nonexistent/x.safetensors", &st, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent/x.safetensors") != NULL);
    CHECK_STATUS(graf_safetensors_load(dir, &st, err, sizeof err), GRAF_ERROR_IO); /* a folder */
    CHECK_STATUS(graf_safetensors_load("x", NULL, err, sizeof err), GRAF_ERROR_NULL_HANDLE);
    /* Header length larger than the file. */
    char path[512];
    path_in(path, sizeof path, "len.safetensors");
    unsigned char huge[16] = {0xff, 0xff, 0xff, 0xff, 0, 0, 0, 0, '{', '}'};
    write_bytes(path, huge, 10);
    CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "header length") != NULL);
    unlink(path);
}

/* A safetensors file from raw header bytes (any length, NULs allowed) and
 * data_len zero data bytes; returns the load status, err holds the message. */
static graf_status load_raw(const char *header, size_t header_len, size_t data_len, char *err, size_t err_len)
{
    char path[512];
    path_in(path, sizeof path, "raw.safetensors");
    size_t n = 8 + header_len + data_len;
    unsigned char *buf = calloc(1, n);
    for (int i = 0; i < 8; ++i) buf[i] = (unsigned char)((uint64_t)header_len >> (8 * i));
    memcpy(buf + 8, header, header_len);
    write_bytes(path, buf, n);
    free(buf);
    graf_safetensors *st = NULL;
    err[0] = '\0';
    graf_status s = graf_safetensors_load(path, &st, err, err_len);
    CHECK((s == GRAF_SUCCESS) == (st != NULL));
    graf_safetensors_free(st);
    unlink(path);
    return s;
}

static void expect_raw_refused(const char *header, size_t header_len, size_t data_len, const char *fragment)
{
    char err[512];
    graf_status s = load_raw(header, header_len, data_len, err, sizeof err);
    if (s != GRAF_ERROR_PARSE || !strstr(err, fragment) || !strstr(err, "raw.safetensors"))
        fprintf(stderr, "header '%.*s' (+%zu bytes): %s '%s', wanted '%s'\n", (int)header_len, header, data_len,
                graf_status_string(s), err, fragment);
    CHECK(s == GRAF_ERROR_PARSE);
    CHECK(strstr(err, fragment) != NULL);
    CHECK(strchr(err, '\n') == NULL);
}
#define REFUSED(literal, data_len, fragment) expect_raw_refused(literal, sizeof literal - 1, data_len, fragment)

/* Issue 11: what the format forbids is refused, and a second __metadata__
 * (which once wrote past the end of the metadata arrays) is a duplicate key. */
static void test_safetensors_forbidden(void)
{
    char err[512];
    /* Valid baselines: the refusals below differ from these in one way each. */
    const char ok[] = "{\"a\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]},"
                      "\"b\":{\"dtype\":\"U8\",\"shape\":[0],\"data_offsets\":[4,4]},"
                      "\"c\":{\"dtype\":\"U8\",\"shape\":[2],\"data_offsets\":[4,6]}}   ";
    CHECK_STATUS(load_raw(ok, sizeof ok - 1, 6, err, sizeof err), GRAF_SUCCESS);
    CHECK_STATUS(load_raw("{}", 2, 0, err, sizeof err), GRAF_SUCCESS);
    const char meta_ok[] = "{\"__metadata__\":{\"a\":\"1\",\"b\":\"2\"}}";
    CHECK_STATUS(load_raw(meta_ok, sizeof meta_ok - 1, 0, err, sizeof err), GRAF_SUCCESS);

    REFUSED("{\"__metadata__\":{\"a\":\"1\",\"b\":\"2\",\"c\":\"3\"},\"__metadata__\":{\"d\":\"4\"}}", 0,
            "'__metadata__' appears twice");
    REFUSED("{\"__metadata__\":{\"a\":\"1\",\"a\":\"2\"}}", 0, "'a' appears twice");
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"dtype\":\"F32\",\"shape\":[4],\"data_offsets\":[0,4]}}", 4,
            "'dtype' appears twice");
    /* After the JSON: spaces are padding, anything else is garbage. */
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}xyz", 4, "after the JSON header");
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}\0\0\0", 4, "NUL");
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}{}", 4, "after the JSON header");
    REFUSED(" {}", 0, "not a JSON object");
    /* Not UTF-8: a stray continuation byte, an overlong '/', a surrogate, a cut sequence. */
    REFUSED("{\"a\x80\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}", 4, "not UTF-8");
    REFUSED("{\"a\xc0\xaf\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}", 4, "not UTF-8");
    REFUSED("{\"a\xed\xa0\x80\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}", 4, "not UTF-8");
    REFUSED("{\"__metadata__\":{\"k\":\"\xe2\x82\"}}", 0, "not UTF-8");
    REFUSED("{\"a\\u0000b\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}", 4, "NUL");
    const char utf8_ok[] = "{\"\xc3\xa9t\xe2\x82\xac\xf0\x9f\x98\x80\\\\u0000\":{\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[0,1]}}";
    CHECK_STATUS(load_raw(utf8_ok, sizeof utf8_ok - 1, 1, err, sizeof err), GRAF_SUCCESS);
    /* The data section is exactly the tensors, back to back. */
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]}}", 5, "1 unused data bytes after");
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[2,6]}}", 6, "2 unused data bytes before tensor 'a'");
    REFUSED("{\"a\":{\"dtype\":\"U8\",\"shape\":[2],\"data_offsets\":[0,2]},"
            "\"b\":{\"dtype\":\"U8\",\"shape\":[2],\"data_offsets\":[3,5]}}", 5, "1 unused data bytes before tensor 'b'");
    REFUSED("{\"__metadata__\":{}}", 3, "3 unused data bytes after");
    /* Echoed names stay on one line and short. */
    REFUSED("{\"a\\nb\":{\"dtype\":\"Q\\n7\",\"shape\":[4],\"data_offsets\":[0,4]}}", 4, "'a?b' has unsupported dtype 'Q?7'");
}

/* 200,000 tensors load in well under the test's time limit (the duplicate
 * check once compared every pair: minutes), each found by name, and a
 * duplicate among them is still found. */
static void test_safetensors_many_tensors(void)
{
    enum { N = 200000 };
    size_t cap = (size_t)N * 96 + 64, len = 0; /* each entry is under 80 bytes */
    char *h = malloc(cap);
    len += (size_t)snprintf(h + len, cap - len, "{");
    for (int i = 0; i < N; ++i)
        len += (size_t)snprintf(h + len, cap - len, "%s\"t%d\":{\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[%d,%d]}",
                                i ? "," : "", i, i, i + 1);
    len += (size_t)snprintf(h + len, cap - len, "}");
    char path[512], err[512];
    path_in(path, sizeof path, "many.safetensors");
    size_t n = 8 + len + N;
    unsigned char *buf = calloc(1, n);
    for (int i = 0; i < 8; ++i) buf[i] = (unsigned char)((uint64_t)len >> (8 * i));
    memcpy(buf + 8, h, len);
    for (int i = 0; i < N; ++i) buf[8 + len + (size_t)i] = (unsigned char)i;
    write_bytes(path, buf, n);
    graf_safetensors *st = NULL;
    CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_SUCCESS);
    CHECK(graf_safetensors_count(st) == N);
    int found = 0;
    for (int i = 0; st && i < N; i += 997) {
        char name[32];
        snprintf(name, sizeof name, "t%d", i);
        const graf_file_tensor *t = graf_safetensors_find(st, name);
        found += t && t->numel == 1 && *(const unsigned char *)t->data == (unsigned char)i;
    }
    CHECK(found == (N + 996) / 997);
    graf_safetensors_free(st);
    /* Rename the last tensor to the first one's name ("t199999" -> "t0\"   "). */
    char *last = strstr(h, "\"t199999\"");
    CHECK(last != NULL);
    if (last) {
        memcpy(last, "\"t0\"     ", 9);
        memcpy(buf + 8, h, len);
        write_bytes(path, buf, n);
        CHECK_STATUS(graf_safetensors_load(path, &st, err, sizeof err), GRAF_ERROR_PARSE);
        CHECK(strstr(err, "'t0' appears twice") != NULL);
    }
    free(buf);
    free(h);
    unlink(path);
}

/* A version-1.0 .npy header around dict (plus 8 data bytes), lengths exact. */
static void write_npy_header(const char *path, const char *dict)
{
    unsigned char buf[256] = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0};
    size_t n = strlen(dict) + 1; /* the dict and its '\n' */
    buf[8] = (unsigned char)n;
    buf[9] = 0;
    memcpy(buf + 10, dict, n - 1);
    buf[10 + n - 1] = '\n';
    write_bytes(path, buf, 10 + n + 8);
}

static void test_npy(void)
{
    char path[512], err[512];
    path_in(path, sizeof path, "a.npy");
    float data[2 * 3 * 4];
    for (int i = 0; i < 24; ++i) data[i] = (float)i * 0.5f - 3.0f;
    size_t shape[3] = {2, 3, 4};
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_F32, 3, shape, data, err, sizeof err), GRAF_SUCCESS);
    graf_npy npy;
    CHECK_STATUS(graf_npy_load(path, &npy, err, sizeof err), GRAF_SUCCESS);
    CHECK(npy.tensor.ndim == 3 && npy.tensor.shape[2] == 4 && npy.tensor.dtype == GRAF_FILE_F32);
    CHECK(memcmp(npy.tensor.data, data, sizeof data) == 0);
    graf_npy_free(&npy);
    size_t one[1] = {5};
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_F64, 1, one, (double[]){1, 2, 3, 4, 5}, err, sizeof err), GRAF_SUCCESS);
    CHECK_STATUS(graf_npy_load(path, &npy, err, sizeof err), GRAF_SUCCESS);
    CHECK(npy.tensor.ndim == 1 && npy.tensor.shape[0] == 5 && npy.tensor.dtype == GRAF_FILE_F64);
    graf_npy_free(&npy);

    size_t n = 0;
    unsigned char *bytes = read_bytes(path, &n);
    char cut[512];
    path_in(cut, sizeof cut, "cut.npy");
    int accepted = 0;
    for (size_t len = 0; bytes && len < n; ++len) {
        write_bytes(cut, bytes, len);
        if (graf_npy_load(cut, &npy, err, sizeof err) == GRAF_SUCCESS) {
            accepted++;
            graf_npy_free(&npy);
        } else {
            CHECK(strstr(err, "cut.npy") != NULL);
        }
    }
    CHECK(accepted == 0);
    free(bytes);
    write_npy_header(cut, "{'descr': '<f4', 'fortran_order': True, 'shape': (1,), }");
    CHECK_STATUS(graf_npy_load(cut, &npy, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "Fortran") != NULL);
    write_npy_header(cut, "{'descr': '<c8', 'fortran_order': False, 'shape': (), }");
    CHECK_STATUS(graf_npy_load(cut, &npy, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "unsupported dtype") != NULL);
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_I64, 1, one, data, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_npy_load("/nonexistent.npy", &npy, err, sizeof err), GRAF_ERROR_IO);
    unlink(cut);
    unlink(path);
}

/* Issue 11: the header is read as strictly as numpy reads it. */
static void test_npy_header_strict(void)
{
    char path[512], err[512];
    path_in(path, sizeof path, "h.npy");
    static const struct { const char *shape; int ndim; } ok[] = {
        {"()", 0}, {"(2,)", 1}, {"(1, 2)", 2}, {"(1, 2,)", 2}, {"( 1 ,2 )", 2}, {"(0, 0)", 2}};
    for (size_t i = 0; i < sizeof ok / sizeof *ok; ++i) {
        char dict[128];
        snprintf(dict, sizeof dict, "{'descr': '|u1', 'fortran_order': False, 'shape': %s, }", ok[i].shape);
        write_npy_header(path, dict);
        graf_npy npy;
        graf_status st = graf_npy_load(path, &npy, err, sizeof err);
        if (st) fprintf(stderr, "shape %s refused: %s\n", ok[i].shape, err);
        CHECK(st == GRAF_SUCCESS && npy.tensor.ndim == ok[i].ndim);
        if (!st) graf_npy_free(&npy);
    }
    static const char *const bad[] = {
        "{'descr': '|u1', 'fortran_order': False, 'shape': (2 3), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (1,,,2), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (,), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (4), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (2,3, }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (-1,), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (99999999999999999999999,), }",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (2,), 'shape': (3,)}",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (2,), 'extra': 1}",
        "{'descr': '|u1', 'fortran_order': Falsey, 'shape': (2,)}",
        "{'descr': '|u1', 'fortran_order': False, 'shape': (2,)} junk",
        "{'descr': '|u1', 'fortran_order': False}",
        "{'descr': '|u1' 'fortran_order': False, 'shape': (2,)}",
        "{'descr': '<f4x', 'fortran_order': False, 'shape': (2,)}",
        "{'descr': '|u1\n', 'fortran_order': False, 'shape': (2,)}",
    };
    for (size_t i = 0; i < sizeof bad / sizeof *bad; ++i) {
        write_npy_header(path, bad[i]);
        graf_npy npy;
        err[0] = '\0';
        graf_status st = graf_npy_load(path, &npy, err, sizeof err);
        if (st != GRAF_ERROR_PARSE) fprintf(stderr, "header %s: %s\n", bad[i], graf_status_string(st));
        CHECK(st == GRAF_ERROR_PARSE);
        CHECK(strstr(err, "h.npy") != NULL && strchr(err, '\n') == NULL);
        if (!st) graf_npy_free(&npy);
    }
    unlink(path);
}

static void test_atomic_write_leaves_no_temp(void)
{
    char path[512], err[512];
    snprintf(path, sizeof path, "%s/no-such-dir/x.npy", dir);
    size_t one[1] = {1};
    float v = 1;
    CHECK_STATUS(graf_npy_save(path, GRAF_FILE_F32, 1, one, &v, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "no-such-dir") != NULL);
}

static void test_images(void)
{
    char path[512], err[512];
    path_in(path, sizeof path, "a.png");
    for (int channels = 1; channels <= 4; ++channels) {
        if (channels == 2) continue;
        int w = 7, h = 5;
        unsigned char px[7 * 5 * 4];
        for (int i = 0; i < w * h * channels; ++i) px[i] = (unsigned char)(i * 37 + channels);
        CHECK_STATUS(graf_image_write(path, w, h, channels, px, err, sizeof err), GRAF_SUCCESS);
        graf_image img;
        CHECK_STATUS(graf_image_read(path, 0, &img, err, sizeof err), GRAF_SUCCESS);
        CHECK(img.width == w && img.height == h && img.channels == channels);
        CHECK(img.pixels && memcmp(img.pixels, px, (size_t)(w * h * channels)) == 0); /* PNG is lossless */
        graf_image_free(&img);
        CHECK_STATUS(graf_image_read(path, 3, &img, err, sizeof err), GRAF_SUCCESS);
        CHECK(img.channels == 3);
        if (channels == 1) CHECK(img.pixels[0] == px[0] && img.pixels[1] == px[0] && img.pixels[2] == px[0]);
        if (channels >= 3) CHECK(img.pixels[3] == px[channels] && img.pixels[5] == px[channels + 2]);
        graf_image_free(&img);
    }
    unsigned char one[3] = {1, 2, 3};
    CHECK_STATUS(graf_image_write(path, 0, 1, 3, one, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    CHECK_STATUS(graf_image_write(path, 1, 1, 2, one, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    char noext[512];
    path_in(noext, sizeof noext, "noext");
    CHECK_STATUS(graf_image_write(noext, 1, 1, 3, one, err, sizeof err), GRAF_ERROR_INVALID_ARGUMENT);
    graf_image img;
    CHECK_STATUS(graf_image_read("/nonexistent.png", 0, &img, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent.png") != NULL);
    char junk[512];
    path_in(junk, sizeof junk, "junk.png");
    write_bytes(junk, "this is not a png", 17);
    graf_status st = graf_image_read(junk, 0, &img, err, sizeof err);
    CHECK(st == GRAF_ERROR_IO || st == GRAF_ERROR_PARSE);
    CHECK(strstr(err, "junk.png") != NULL);
    unlink(junk);
    unlink(path);
}

/* An uncompressed baseline RGB TIFF, written by hand: OpenImageIO 2.4 here
 * records an Exif error on every TIFF it writes, so graf_image_write refuses. */
static void write_plain_tiff(const char *path, int w, int h, const unsigned char *px)
{
    enum { N_TAGS = 10 };
    size_t ifd = 8, bps = ifd + 2 + 12 * N_TAGS + 4, data = bps + 6, n = data + (size_t)w * h * 3;
    unsigned char *b = calloc(1, n);
    memcpy(b, "II*\0", 4);
    b[4] = (unsigned char)ifd;
    b[ifd] = N_TAGS;
    static const uint16_t tags[N_TAGS] = {256, 257, 258, 259, 262, 273, 277, 278, 279, 284};
    const uint32_t values[N_TAGS] = {(uint32_t)w, (uint32_t)h, (uint32_t)bps, 1, 2, (uint32_t)data, 3, (uint32_t)h,
                                     (uint32_t)(w * h * 3), 1};
    for (int i = 0; i < N_TAGS; ++i) {
        unsigned char *e = b + ifd + 2 + 12 * i;
        int is_long = tags[i] == 273 || tags[i] == 279 || tags[i] == 256 || tags[i] == 257 || tags[i] == 278;
        e[0] = (unsigned char)tags[i];
        e[1] = (unsigned char)(tags[i] >> 8);
        e[2] = is_long ? 4 : 3;                  /* LONG or SHORT */
        e[4] = tags[i] == 258 ? 3 : 1;           /* BitsPerSample: 3 values at bps */
        for (int k = 0; k < 4; ++k) e[8 + k] = (unsigned char)(values[i] >> (8 * k));
    }
    for (int k = 0; k < 3; ++k) b[bps + 2 * k] = 8;
    memcpy(b + data, px, (size_t)w * h * 3);
    write_bytes(path, b, n);
    free(b);
}

/* How many entries of the test folder start with prefix. */
static int count_prefixed(const char *prefix)
{
    DIR *d = opendir(dir);
    int n = 0;
    for (struct dirent *e; d && (e = readdir(d));) n += strncmp(e->d_name, prefix, strlen(prefix)) == 0;
    if (d) closedir(d);
    return n;
}

/* Issue 11: images are checked after every read and write, and written
 * atomically: a failed write (here a full disk, simulated by a file-size
 * limit) is an error that leaves nothing under the final name. */
static void test_images_checked(void)
{
    enum { W = 64, H = 64 };
    static unsigned char px[W * H * 3];
    uint32_t x = 12345;
    for (size_t i = 0; i < sizeof px; ++i) px[i] = (unsigned char)((x = x * 1664525u + 1013904223u) >> 24);
    char path[512], err[512];
    static const char *const exts[] = {".png", ".bmp", ".jpg"};
    for (int i = 0; i < 3; ++i) {
        snprintf(path, sizeof path, "%s/fmt%s", dir, exts[i]);
        CHECK_STATUS(graf_image_write(path, W, H, 3, px, err, sizeof err), GRAF_SUCCESS);
        graf_image img;
        CHECK_STATUS(graf_image_read(path, 0, &img, err, sizeof err), GRAF_SUCCESS);
        CHECK(img.width == W && img.height == H && img.channels == 3);
        if (i < 2) CHECK(img.pixels && memcmp(img.pixels, px, sizeof px) == 0); /* lossless ones */
        graf_image_free(&img);
    }
    /* A TIFF cut short by 500 bytes is an error, not an image of zeros. */
    snprintf(path, sizeof path, "%s/fmt.tif", dir);
    write_plain_tiff(path, W, H, px);
    {
        graf_image img;
        CHECK_STATUS(graf_image_read(path, 0, &img, err, sizeof err), GRAF_SUCCESS);
        CHECK(img.width == W && img.height == H && img.pixels && memcmp(img.pixels, px, sizeof px) == 0);
        graf_image_free(&img);
    }
    size_t n = 0;
    unsigned char *bytes = read_bytes(path, &n);
    CHECK(bytes && n > 1000);
    if (bytes && n > 1000) {
        write_bytes(path, bytes, n - 500);
        graf_image img;
        err[0] = '\0';
        CHECK_STATUS(graf_image_read(path, 0, &img, err, sizeof err), GRAF_ERROR_PARSE);
        CHECK(strstr(err, "fmt.tif") != NULL && strchr(err, '\n') == NULL);
        graf_image_free(&img);
    }
    free(bytes);
    unlink(path);
    /* A FIFO is refused at once. */
    snprintf(path, sizeof path, "%s/fifo.png", dir);
    CHECK(mkfifo(path, 0600) == 0);
    graf_image img;
    CHECK_STATUS(graf_image_read(path, 0, &img, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "not a regular file") != NULL);
    unlink(path);
    /* "Full disk": 1,000 bytes may be written; the noise PNG needs ~12,000. */
    snprintf(path, sizeof path, "%s/full.png", dir);
    struct rlimit saved, small;
    CHECK(getrlimit(RLIMIT_FSIZE, &saved) == 0);
    small = saved;
    small.rlim_cur = 1000;
    void (*old_handler)(int) = signal(SIGXFSZ, SIG_IGN);
    CHECK(setrlimit(RLIMIT_FSIZE, &small) == 0);
    err[0] = '\0';
    graf_status st = graf_image_write(path, W, H, 3, px, err, sizeof err);
    setrlimit(RLIMIT_FSIZE, &saved);
    signal(SIGXFSZ, old_handler);
    CHECK(st == GRAF_ERROR_IO);
    CHECK(strstr(err, "full.png") != NULL);
    CHECK(access(path, F_OK) != 0);
    CHECK(count_prefixed("full.png") == 0); /* no temporary either */
    for (int i = 0; i < 3; ++i) {
        snprintf(path, sizeof path, "%s/fmt%s", dir, exts[i]);
        unlink(path);
    }
}

int main(void)
{
    if (!mkdtemp(dir)) return 1;
    test_images();
    test_images_checked();
    test_safetensors_roundtrip();
    test_safetensors_malformed();
    test_safetensors_forbidden();
    test_safetensors_many_tensors();
    test_npy();
    test_npy_header_strict();
    test_atomic_write_leaves_no_temp();
    rmdir(dir);
    return check_report("test_io");
}
