/* graf_cl/config.h — YAML configuration files (GRAF-style configs, scene
 * files), read with libyaml. Include <graf_cl.h>.
 *
 * A file is flattened into dotted keys: `data: {fov: 30}` is "data.fov",
 * list items are "key.0", "key.1", … . Values stay text until asked for with
 * a type; every error names the file, the line and the key:
 *
 *     graf_config *cfg;
 *     char err[512];
 *     if (graf_config_load("configs/carla.yaml", &cfg, err, sizeof err)) { puts(err); ... }
 *     double fov;
 *     graf_config_get_double(cfg, "data.fov", &fov, err, sizeof err);
 *
 * Unknown keys are an error only when the caller says which keys exist
 * (graf_config_check_keys), so a typo never passes silently. A key or
 * section given twice (`nerf:` twice) is a parse error.
 *
 * Limits (each refused with a clear error): 2^20 keys and sections, keys of
 * up to 1023 bytes, 16 levels of nesting.
 */
#ifndef GRAF_CL_CONFIG_H
#define GRAF_CL_CONFIG_H

#include "core.h"

#ifdef __cplusplus
extern "C" {
#endif

typedef struct graf_config graf_config;

GRAF_API graf_status graf_config_load(const char *path, graf_config **out, char *err, size_t err_len);
/* name is used in messages in place of a path. */
GRAF_API graf_status graf_config_parse(const char *text, size_t len, const char *name,
                                       graf_config **out, char *err, size_t err_len);
GRAF_API void graf_config_free(graf_config *cfg);

GRAF_API size_t graf_config_count(const graf_config *cfg);
/* The i-th key in file order, its value text and line (1-based). */
GRAF_API const char *graf_config_key_at(const graf_config *cfg, size_t i, const char **value, int *line);
GRAF_API int graf_config_has(const graf_config *cfg, const char *key);
/* 1 when key was written as a YAML list (`key: [a, b]`), not a mapping or value. */
GRAF_API int graf_config_is_list(const graf_config *cfg, const char *key);

/* GRAF_ERROR_MISSING when absent, GRAF_ERROR_CONFIG when not of that type.
 * Booleans accept true/false/yes/no/on/off (any case), as YAML 1.1. */
GRAF_API graf_status graf_config_get_double(const graf_config *cfg, const char *key, double *out,
                                            char *err, size_t err_len);
GRAF_API graf_status graf_config_get_long(const graf_config *cfg, const char *key, long *out,
                                          char *err, size_t err_len);
GRAF_API graf_status graf_config_get_bool(const graf_config *cfg, const char *key, int *out,
                                          char *err, size_t err_len);
GRAF_API graf_status graf_config_get_string(const graf_config *cfg, const char *key, const char **out,
                                            char *err, size_t err_len);
/* The same, but a value outside [lo, hi] is a GRAF_ERROR_CONFIG naming the
 * key and the value: read every number this way, so that, say, 4294967300
 * never becomes 4 in a 32-bit field. */
GRAF_API graf_status graf_config_get_long_in(const graf_config *cfg, const char *key, long lo, long hi,
                                             long *out, char *err, size_t err_len);
GRAF_API graf_status graf_config_get_double_in(const graf_config *cfg, const char *key, double lo,
                                               double hi, double *out, char *err, size_t err_len);
/* A number, or a "lo,hi" range (GRAF's radius: "9.5,10.5"); a number gives lo == hi. */
GRAF_API graf_status graf_config_get_range(const graf_config *cfg, const char *key, double *lo,
                                           double *hi, char *err, size_t err_len);

/* Every key must match one pattern of allowed (NULL-terminated); a pattern
 * ending in ".*" allows everything below that prefix. */
GRAF_API graf_status graf_config_check_keys(const graf_config *cfg, const char *const *allowed,
                                            char *err, size_t err_len);

#ifdef __cplusplus
}
#endif
#endif
