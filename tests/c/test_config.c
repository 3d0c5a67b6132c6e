/* test_config.c — YAML configs: flattening, typed reads, and errors that
 * name the file, line and key. */
#include "check.h"

#include <string.h>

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
    return check_report("test_config");
}
