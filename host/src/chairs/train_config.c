/* train_config.c — the chairs training configuration (graf_cl/chairs.h):
 * defaults, YAML files, and the text a checkpoint stores (the same YAML). */
#include "chairs_internal.h"

#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const SPREAD_KEYS[8] = {"dx", "dy", "angle", "zoom", "squeeze", "saturation", "brightness", "hue"};

graf_chairs_train_config graf_chairs_train_config_default(void)
{
    graf_chairs_train_config c;
    memset(&c, 0, sizeof c);
    c.size = 64;
    c.batch = 64;
    c.lr = 5e-4;
    c.beta1 = 0.9;
    c.beta2 = 0.999;
    c.eps = 1e-6;
    c.plateau_factor = 0.5;
    c.plateau_patience = 2;
    c.eval_every = 500;
    c.loss = graf_chairs_loss_config_default();
    c.background = GRAF_AUGMENT_BLACK;
    c.split = GRAF_CHAIRS_SPLIT_DEFAULT;
    c.aug_c0 = 0.0;
    c.aug_c1 = 1.0;
    c.aug_gamma = 1e-5;
    graf_augment_spreads_default(c.spread);
    c.seed = 0;
    return c;
}

static graf_status bad(char *err, size_t len, const char *what)
{
    if (err && len) snprintf(err, len, "chairs config: %s", what);
    return GRAF_ERROR_CONFIG;
}

graf_status graf_chairs_train_config_validate(const graf_chairs_train_config *c, char *err, size_t len)
{
    if (!c) return bad(err, len, "NULL config");
    if (c->size != 64 && c->size != 128) return bad(err, len, "size must be 64 or 128");
    if (c->batch < 1 || c->batch > 4096) return bad(err, len, "batch must be in [1, 4096]");
    if (!(isfinite(c->lr) && c->lr >= 0)) return bad(err, len, "lr must be finite and >= 0");
    if (!(c->beta1 >= 0 && c->beta1 < 1 && c->beta2 >= 0 && c->beta2 < 1)) return bad(err, len, "betas must be in [0, 1)");
    if (!(isfinite(c->eps) && c->eps >= 0)) return bad(err, len, "eps must be finite and >= 0");
    if (!(c->plateau_factor >= 0 && c->plateau_factor < 1)) return bad(err, len, "plateau.factor must be in [0, 1)");
    if (c->plateau_patience < 0) return bad(err, len, "plateau.patience must be >= 0");
    if (c->eval_every < 1) return bad(err, len, "eval_every must be >= 1");
    if (!(isfinite(c->loss.lambda) && c->loss.lambda >= 0)) return bad(err, len, "loss.lambda must be finite and >= 0");
    if (c->loss.mask_loss != GRAF_CHAIRS_MASK_SQUARED && c->loss.mask_loss != GRAF_CHAIRS_MASK_BCE)
        return bad(err, len, "loss.mask must be squared or bce");
    if (c->background != GRAF_AUGMENT_BLACK && c->background != GRAF_AUGMENT_WHITE)
        return bad(err, len, "target must be black or white");
    if (c->split != GRAF_CHAIRS_SPLIT_DEFAULT && c->split != GRAF_CHAIRS_SPLIT_INTERPOLATION)
        return bad(err, len, "split must be default or interpolation");
    if (!(isfinite(c->aug_c0) && isfinite(c->aug_c1) && c->aug_c0 >= 0 && c->aug_c1 >= 0 && isfinite(c->aug_gamma) &&
          c->aug_gamma >= 0))
        return bad(err, len, "augment.c0, c1 and gamma must be finite and >= 0");
    for (int k = 0; k < 8; ++k)
        if (!(isfinite(c->spread[k]) && c->spread[k] >= 0)) return bad(err, len, "augment.spread values must be >= 0");
    return GRAF_SUCCESS;
}

/* Reads the keys present in cfg over *c. */
static graf_status read_keys(const graf_config *cfg, graf_chairs_train_config *c, char *err, size_t len)
{
    static const char *const allowed[] = {"size", "batch", "lr", "beta1", "beta2", "eps", "plateau.factor",
                                          "plateau.patience", "eval_every", "loss.mask", "loss.lambda", "target",
                                          "split", "augment.c0", "augment.c1", "augment.gamma",
                                          "augment.spread.dx", "augment.spread.dy", "augment.spread.angle",
                                          "augment.spread.zoom", "augment.spread.squeeze",
                                          "augment.spread.saturation", "augment.spread.brightness",
                                          "augment.spread.hue", "seed", "data.*", "train.*", NULL};
    graf_status st = graf_config_check_keys(cfg, allowed, err, len);
    if (st) return st;
    long v;
#define LONG_KEY(key, lo, hi, field)                                                          \
    if (!st && graf_config_has(cfg, key)) {                                                    \
        st = graf_config_get_long_in(cfg, key, lo, hi, &v, err, len);                          \
        if (!st) field = v;                                                                    \
    }
#define DOUBLE_KEY(key, lo, hi, field) \
    if (!st && graf_config_has(cfg, key)) st = graf_config_get_double_in(cfg, key, lo, hi, &field, err, len);
    LONG_KEY("size", 64, 128, c->size);
    LONG_KEY("batch", 1, 4096, c->batch);
    DOUBLE_KEY("lr", 0, 1e3, c->lr);
    DOUBLE_KEY("beta1", 0, 0.999999, c->beta1);
    DOUBLE_KEY("beta2", 0, 0.999999999, c->beta2);
    DOUBLE_KEY("eps", 0, 1, c->eps);
    DOUBLE_KEY("plateau.factor", 0, 0.999999, c->plateau_factor);
    LONG_KEY("plateau.patience", 0, 1000000, c->plateau_patience);
    LONG_KEY("eval_every", 1, 100000000, c->eval_every);
    DOUBLE_KEY("loss.lambda", 0, 1e6, c->loss.lambda);
    DOUBLE_KEY("augment.c0", 0, 100, c->aug_c0);
    DOUBLE_KEY("augment.c1", 0, 100, c->aug_c1);
    DOUBLE_KEY("augment.gamma", 0, 1e3, c->aug_gamma);
    char key[64];
    for (int k = 0; k < 8 && !st; ++k) {
        snprintf(key, sizeof key, "augment.spread.%s", SPREAD_KEYS[k]);
        DOUBLE_KEY(key, 0, 100, c->spread[k]);
    }
    LONG_KEY("seed", 0, LONG_MAX, c->seed);
#undef LONG_KEY
#undef DOUBLE_KEY
    const char *s;
    struct { const char *key, *a, *b; int *field; } choices[3] = {
        {"loss.mask", "squared", "bce", (int *)&c->loss.mask_loss},
        {"target", "black", "white", (int *)&c->background},
        {"split", "default", "interpolation", (int *)&c->split}};
    for (int i = 0; i < 3 && !st; ++i) {
        if (!graf_config_has(cfg, choices[i].key)) continue;
        st = graf_config_get_string(cfg, choices[i].key, &s, err, len);
        if (st) break;
        if (!strcmp(s, choices[i].a)) *choices[i].field = 0;
        else if (!strcmp(s, choices[i].b)) *choices[i].field = 1;
        else {
            if (err && len)
                snprintf(err, len, "chairs config: key '%s': '%s' is neither %s nor %s", choices[i].key, s, choices[i].a,
                         choices[i].b);
            st = GRAF_ERROR_CONFIG;
        }
    }
    return st;
}

graf_status graf_chairs_train_config_load(const char *path, graf_chairs_train_config *c, char *err, size_t len)
{
    graf_config *cfg;
    graf_status st = graf_config_load(path, &cfg, err, len);
    if (st) return st;
    graf_chairs_train_config tmp = *c;
    st = read_keys(cfg, &tmp, err, len);
    graf_config_free(cfg);
    if (!st) st = graf_chairs_train_config_validate(&tmp, err, len);
    if (!st) *c = tmp;
    return st;
}

graf_status ch_train_config_parse(const char *text, const char *name, graf_chairs_train_config *c, char *err,
                                  size_t len)
{
    graf_config *cfg;
    graf_status st = graf_config_parse(text, strlen(text), name, &cfg, err, len);
    if (st) return st;
    graf_chairs_train_config tmp = graf_chairs_train_config_default();
    st = read_keys(cfg, &tmp, err, len);
    graf_config_free(cfg);
    if (!st) st = graf_chairs_train_config_validate(&tmp, err, len);
    if (!st) *c = tmp;
    return st;
}

graf_status ch_train_config_text(const graf_chairs_train_config *c, char **out)
{
    char *buf = malloc(4096);
    if (!buf) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    int n = snprintf(buf, 4096,
                     "size: %u\nbatch: %u\nlr: %.17g\nbeta1: %.17g\nbeta2: %.17g\neps: %.17g\n"
                     "plateau: {factor: %.17g, patience: %lld}\neval_every: %u\n"
                     "loss: {mask: %s, lambda: %.17g}\ntarget: %s\nsplit: %s\n"
                     "augment:\n  c0: %.17g\n  c1: %.17g\n  gamma: %.17g\n  spread:\n",
                     c->size, c->batch, c->lr, c->beta1, c->beta2, c->eps, c->plateau_factor,
                     (long long)c->plateau_patience, c->eval_every,
                     c->loss.mask_loss == GRAF_CHAIRS_MASK_BCE ? "bce" : "squared", c->loss.lambda,
                     c->background == GRAF_AUGMENT_WHITE ? "white" : "black",
                     c->split == GRAF_CHAIRS_SPLIT_INTERPOLATION ? "interpolation" : "default", c->aug_c0, c->aug_c1,
                     c->aug_gamma);
    for (int k = 0; k < 8; ++k) n += snprintf(buf + n, 4096 - n, "    %s: %.17g\n", SPREAD_KEYS[k], c->spread[k]);
    snprintf(buf + n, 4096 - n, "seed: %llu\n", (unsigned long long)c->seed);
    *out = buf;
    return GRAF_SUCCESS;
}

graf_status graf_chairs_train_config_from_checkpoint(const char *path, graf_chairs_train_config *c, char *err,
                                                     size_t len)
{
    graf_safetensors *sf;
    graf_status st = graf_safetensors_load(path, &sf, err, len);
    if (st) return st;
    const char *text = graf_safetensors_metadata(sf, "config");
    if (!text) {
        if (err && len) snprintf(err, len, "%s: checkpoint metadata has no 'config' (not written by chairs train)", path);
        st = GRAF_ERROR_MISSING;
    } else {
        st = ch_train_config_parse(text, path, c, err, len);
    }
    graf_safetensors_free(sf);
    return st;
}
