/* fuzz_config.c — graf_config_parse, then every typed read of every key. */
#include "fuzz.h"

#include <string.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    graf_config *cfg = NULL;
    char err[512];
    fuzz_accepted = graf_config_parse((const char *)data, size, "fuzz.yaml", &cfg, err, sizeof err) == GRAF_SUCCESS;
    for (size_t i = 0; cfg && i < graf_config_count(cfg); ++i) {
        const char *value = NULL;
        int line = 0, b = 0;
        const char *key = graf_config_key_at(cfg, i, &value, &line);
        if (!key || !value || line < 1 || !graf_config_has(cfg, key)) __builtin_trap();
        double d, lo, hi;
        long l;
        const char *s;
        graf_config_get_double(cfg, key, &d, err, sizeof err);
        graf_config_get_double_in(cfg, key, -1.0, 1.0, &d, err, sizeof err);
        graf_config_get_long(cfg, key, &l, err, sizeof err);
        graf_config_get_long_in(cfg, key, 0, 4096, &l, err, sizeof err);
        graf_config_get_bool(cfg, key, &b, err, sizeof err);
        graf_config_get_string(cfg, key, &s, err, sizeof err);
        graf_config_get_range(cfg, key, &lo, &hi, err, sizeof err);
        graf_config_is_list(cfg, key);
    }
    static const char *const allowed[] = {"data.*", "nerf.N_samples", "training", NULL};
    if (cfg) graf_config_check_keys(cfg, allowed, err, sizeof err);
    graf_config_free(cfg);
    return 0;
}

void fuzz_seeds(fuzz_emit_fn emit, void *user)
{
    static const char graf[] =
        "expname: carla_128\ndata:\n  type: carla\n  imsize: 128\n  fov: 30.0\n  radius: 9.5,10.5\n"
        "  white_bkgd: True\nnerf:\n  N_samples: 64\n  lr: 5e-4\ntraining:\n  milestones: [1, 2, 3]\n"
        "  nested: {a: [x, {b: 1}], c: \"q\\n\"}\n  empty:\n";
    emit("graf", graf, sizeof graf - 1, user);
}
