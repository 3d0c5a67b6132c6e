/* test_config.c — YAML configs: flattening, typed reads, and errors that
 * name the file, line and key. */
#include "check.h"

#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char *graf_like =
    "expname: carla_128\n"
    "data:\n"
    "  imsize: 128\n"
    "  fov: 30.0\n"
    "  radius: 9.5,10.5\n"
    "  white_bkgd: True\n"
    "  near: 7.5\n"
    "nerf:\n"
    "  N_samples: 64\n"
    "  lr: 5e-4\n"
    "training:\n"
    "  lr_anneal_every: 50000,100000,200000\n"
    "  milestones: [1, 2, 3]\n"
    "  empty:\n";

static void expect_parse_error(const char *yaml, const char *fragment)
{
    graf_config *cfg = NULL;
    char err[512] = "";
    graf_status st = graf_config_parse(yaml, strlen(yaml), "x.yaml", &cfg, err, sizeof err);
    if (st != GRAF_ERROR_PARSE || !strstr(err, fragment))
        fprintf(stderr, "'%s': %s '%s', wanted '%s'\n", yaml, graf_status_string(st), err, fragment);
    CHECK(st == GRAF_ERROR_PARSE);
    CHECK(strstr(err, fragment) != NULL);
    CHECK(cfg == NULL);
    graf_config_free(cfg);
}

/* Issue 11: a section given twice is an error (its keys no longer merge). */
static void test_duplicate_sections(void)
{
    expect_parse_error("nerf:\n  a: 1\ndata:\n  b: 2\nnerf:\n  c: 3\n", "x.yaml:5: key 'nerf' repeats line 1");
    expect_parse_error("graf:\n  fov: 1\ngraf:\n  fov: 2\n", "key 'graf' repeats line 1");
    expect_parse_error("a:\n  b:\n    c: 1\n  b: [1]\n", "key 'a.b' repeats line 2");
    expect_parse_error("a: 1\na:\n  b: 2\n", "key 'a' repeats line 1");
    expect_parse_error("a:\n  b: 2\na: 1\n", "key 'a' repeats line 1");
    const char *ok = "a:\n  - {b: 1}\n  - {b: 2}\nc: [[1, 2], [3]]\nd: {0: x, 1: y}\n";
    graf_config *cfg = NULL;
    char err[256];
    CHECK_STATUS(graf_config_parse(ok, strlen(ok), "ok.yaml", &cfg, err, sizeof err), GRAF_SUCCESS);
    CHECK(graf_config_has(cfg, "a.1.b") && graf_config_has(cfg, "c.1.0") && graf_config_has(cfg, "d.1"));
    CHECK(graf_config_is_list(cfg, "a") && graf_config_is_list(cfg, "c") && graf_config_is_list(cfg, "c.0"));
    CHECK(!graf_config_is_list(cfg, "d") && !graf_config_is_list(cfg, "a.0") && !graf_config_is_list(cfg, "a.0.b"));
    CHECK(!graf_config_is_list(cfg, "nothing") && !graf_config_has(cfg, "a"));
    graf_config_free(cfg);
}

/* Issue 11: 200,000 keys parse in about a second (each key once scanned every
 * earlier one: minutes), and the last one repeating the first is found. */
static void test_many_keys(void)
{
    enum { N = 200000 };
    size_t cap = (size_t)N * 24 + 64, len = 0;
    char *text = malloc(cap);
    for (int i = 0; i < N; ++i) len += (size_t)snprintf(text + len, cap - len, "key_%d: %d\n", i, i);
    graf_config *cfg = NULL;
    char err[256];
    CHECK_STATUS(graf_config_parse(text, len, "many.yaml", &cfg, err, sizeof err), GRAF_SUCCESS);
    CHECK(graf_config_count(cfg) == N);
    long v = -1;
    CHECK_STATUS(graf_config_get_long(cfg, "key_123457", &v, err, sizeof err), GRAF_SUCCESS);
    CHECK(v == 123457);
    graf_config_free(cfg);
    len += (size_t)snprintf(text + len, cap - len, "key_0: again\n");
    CHECK_STATUS(graf_config_parse(text, len, "many.yaml", &cfg, err, sizeof err), GRAF_ERROR_PARSE);
    CHECK(strstr(err, "many.yaml:200001: key 'key_0' repeats line 1") != NULL);
    free(text);
}

/* Issue 11: numbers are range-checked when read, naming key and value. */
static void test_ranges(void)
{
    const char *yaml = "nerf:\n  N_samples: 4294967300\n  big: 99999999999999999999999\n  multires: 10\n"
                       "data:\n  imsize: -1\n  fov: 1e400\n  near: 0.5\n  text: \"a\\nb\"\n  pad: ' 7 '\n";
    graf_config *cfg = NULL;
    char err[256];
    CHECK_STATUS(graf_config_parse(yaml, strlen(yaml), "r.yaml", &cfg, err, sizeof err), GRAF_SUCCESS);
    long l = 0;
    double d = 0;
    CHECK_STATUS(graf_config_get_long_in(cfg, "nerf.N_samples", 1, 4096, &l, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "r.yaml:2: 'nerf.N_samples' must be an integer in [1, 4096], got '4294967300'") != NULL);
    CHECK_STATUS(graf_config_get_long_in(cfg, "nerf.big", 0, 10, &l, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "'nerf.big'") != NULL);
    CHECK_STATUS(graf_config_get_long_in(cfg, "nerf.multires", 0, 32, &l, err, sizeof err), GRAF_SUCCESS);
    CHECK(l == 10);
    CHECK_STATUS(graf_config_get_long_in(cfg, "data.imsize", 1, 16384, &l, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "'data.imsize'") && strstr(err, "got '-1'"));
    CHECK_STATUS(graf_config_get_long_in(cfg, "data.pad", 1, 10, &l, err, sizeof err), GRAF_SUCCESS);
    CHECK(l == 7);
    CHECK_STATUS(graf_config_get_long_in(cfg, "data.missing", 1, 10, &l, err, sizeof err), GRAF_ERROR_MISSING);
    CHECK_STATUS(graf_config_get_double_in(cfg, "data.fov", 0, 180, &d, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "'data.fov'") && strstr(err, "1e400"));
    CHECK_STATUS(graf_config_get_double_in(cfg, "data.near", 1, 2, &d, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "'data.near' must be a number in [1, 2], got '0.5'") != NULL);
    CHECK_STATUS(graf_config_get_double_in(cfg, "data.near", 0, 2, &d, err, sizeof err), GRAF_SUCCESS);
    CHECK(d == 0.5);
    /* An echoed value with a newline stays on one line. */
    CHECK_STATUS(graf_config_get_double(cfg, "data.text", &d, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strchr(err, '\n') == NULL && strstr(err, "'a?b'") != NULL);
    graf_config_free(cfg);
}

/* Issue 11: a FIFO is refused at once (opening it used to wait for a writer). */
static void test_fifo(void)
{
    char dir[] = "/tmp/graf_cl_config_XXXXXX", path[256], err[256];
    if (!mkdtemp(dir)) return;
    snprintf(path, sizeof path, "%s/fifo.yaml", dir);
    CHECK(mkfifo(path, 0600) == 0);
    graf_config *cfg = NULL;
    CHECK_STATUS(graf_config_load(path, &cfg, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "fifo.yaml: not a regular file") != NULL);
    CHECK_STATUS(graf_config_load(dir, &cfg, err, sizeof err), GRAF_ERROR_IO);
    unlink(path);
    rmdir(dir);
}

int main(void)
{
    graf_config *cfg = NULL;
    char err[512] = "";
    CHECK_STATUS(graf_config_parse(graf_like, strlen(graf_like), "carla.yaml", &cfg, err, sizeof err), GRAF_SUCCESS);
    double d = 0, lo = 0, hi = 0;
    long l = 0;
    int b = 0;
    const char *s = NULL;
    CHECK_STATUS(graf_config_get_double(cfg, "data.fov", &d, err, sizeof err), GRAF_SUCCESS);
    CHECK(d == 30.0);
    CHECK_STATUS(graf_config_get_double(cfg, "nerf.lr", &d, err, sizeof err), GRAF_SUCCESS);
    CHECK(d == 5e-4);
    CHECK_STATUS(graf_config_get_long(cfg, "data.imsize", &l, err, sizeof err), GRAF_SUCCESS);
    CHECK(l == 128);
    CHECK_STATUS(graf_config_get_bool(cfg, "data.white_bkgd", &b, err, sizeof err), GRAF_SUCCESS);
    CHECK(b == 1);
    CHECK_STATUS(graf_config_get_range(cfg, "data.radius", &lo, &hi, err, sizeof err), GRAF_SUCCESS);
    CHECK(lo == 9.5 && hi == 10.5);
    CHECK_STATUS(graf_config_get_range(cfg, "data.near", &lo, &hi, err, sizeof err), GRAF_SUCCESS);
    CHECK(lo == 7.5 && hi == 7.5);
    CHECK_STATUS(graf_config_get_string(cfg, "expname", &s, err, sizeof err), GRAF_SUCCESS);
    CHECK(s && strcmp(s, "carla_128") == 0);
    CHECK_STATUS(graf_config_get_long(cfg, "training.milestones.2", &l, err, sizeof err), GRAF_SUCCESS);
    CHECK(l == 3);
    CHECK(graf_config_has(cfg, "training.empty"));

    CHECK_STATUS(graf_config_get_double(cfg, "data.missing", &d, err, sizeof err), GRAF_ERROR_MISSING);
    CHECK(strstr(err, "carla.yaml") && strstr(err, "data.missing"));
    CHECK_STATUS(graf_config_get_long(cfg, "data.fov", &l, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "carla.yaml:4") && strstr(err, "'data.fov'"));
    CHECK_STATUS(graf_config_get_double(cfg, "expname", &d, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK_STATUS(graf_config_get_bool(cfg, "data.fov", &b, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK_STATUS(graf_config_get_range(cfg, "training.lr_anneal_every", &lo, &hi, err, sizeof err), GRAF_ERROR_CONFIG);

    const char *const allowed[] = {"expname", "data.*", "nerf.N_samples", "nerf.lr", "training.*", NULL};
    CHECK_STATUS(graf_config_check_keys(cfg, allowed, err, sizeof err), GRAF_SUCCESS);
    const char *const strict[] = {"expname", "data.*", "nerf.N_samples", NULL};
    CHECK_STATUS(graf_config_check_keys(cfg, strict, err, sizeof err), GRAF_ERROR_CONFIG);
    CHECK(strstr(err, "carla.yaml:10") && strstr(err, "unknown key 'nerf.lr'"));
    graf_config_free(cfg);

    const char *bad[] = {"a: [1, 2\n", "a: 1\na: 2\n", "- 1\n- 2\n", "a: &x 1\nb: *x\n", "a: 1\n---\nb: 2\n",
                         "? [1, 2]\n: 3\n", "a.b: 1\n"};
    const char *why[] = {"carla", "repeats line 1", "mapping at the top", "aliases", "more than one",
                         "plain value", "has a '.'"};
    for (int i = 0; i < 7; ++i) {
        err[0] = '\0';
        graf_status st = graf_config_parse(bad[i], strlen(bad[i]), "carla.yaml", &cfg, err, sizeof err);
        CHECK(st == GRAF_ERROR_PARSE);
        if (!strstr(err, why[i])) fprintf(stderr, "case %d: '%s' lacks '%s'\n", i, err, why[i]);
        CHECK(strstr(err, why[i]) != NULL);
        CHECK(cfg == NULL);
    }
    CHECK_STATUS(graf_config_load("/nonexistent.yaml", &cfg, err, sizeof err), GRAF_ERROR_IO);
    CHECK(strstr(err, "/nonexistent.yaml") != NULL);
    test_duplicate_sections();
    test_many_keys();
    test_ranges();
    test_fifo();
    return check_report("test_config");
}
