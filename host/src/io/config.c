/* config.c — YAML flattened to dotted keys with libyaml's event parser. */
#include "files.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <yaml.h>

#define MAX_DEPTH 16
/* More keys and sections than this are refused (a clear error, not a slow
 * parse); see graf_cl/config.h. */
#define MAX_KEYS ((size_t)1 << 20)

typedef struct entry {
    char *key, *value;
    int line;
} entry;

/* A key whose value is a mapping or a list ("data" of `data: {fov: 30}`). */
typedef struct section {
    char *key;
    int line, is_list;
} section;

/* Every key and section, found by hashing: slot value i + 1 is entries[i],
 * -(i + 1) is sections[i], 0 is empty. Capacity is a power of two kept at
 * least twice the number of names, so lookups stay O(1). */
struct graf_config {
    char *name;
    entry *entries;
    size_t count, cap;
    section *sections;
    size_t section_count, section_cap;
    long *slots;
    size_t slot_cap;
};

void graf_config_free(graf_config *cfg)
{
    if (!cfg) return;
    for (size_t i = 0; i < cfg->count; ++i) {
        free(cfg->entries[i].key);
        free(cfg->entries[i].value);
    }
    for (size_t i = 0; i < cfg->section_count; ++i) free(cfg->sections[i].key);
    free(cfg->entries);
    free(cfg->sections);
    free(cfg->slots);
    free(cfg->name);
    free(cfg);
}

static char *dup_n(const char *s, size_t n)
{
    char *d = malloc(n + 1);
    if (d) {
        memcpy(d, s, n);
        d[n] = '\0';
    }
    return d;
}

static size_t hash_key(const char *key) /* FNV-1a */
{
    uint64_t h = 1469598103934665603ull;
    for (const unsigned char *p = (const unsigned char *)key; *p; ++p) h = (h ^ *p) * 1099511628211ull;
    return (size_t)(h ^ h >> 29);
}

static const char *slot_key(const graf_config *cfg, long v)
{
    return v > 0 ? cfg->entries[v - 1].key : cfg->sections[-v - 1].key;
}

/* The slot holding key, or the empty slot where it would go. */
static long *slot_of(const graf_config *cfg, const char *key)
{
    size_t mask = cfg->slot_cap - 1;
    for (size_t i = hash_key(key) & mask;; i = (i + 1) & mask)
        if (!cfg->slots[i] || strcmp(slot_key(cfg, cfg->slots[i]), key) == 0) return &cfg->slots[i];
}

/* Makes room for one more name (rehashing into a table twice as large). */
static int grow_slots(graf_config *cfg)
{
    size_t names = cfg->count + cfg->section_count;
    if (cfg->slot_cap && 2 * (names + 1) <= cfg->slot_cap) return 1;
    size_t cap = cfg->slot_cap ? 2 * cfg->slot_cap : 64;
    long *old = cfg->slots;
    size_t old_cap = cfg->slot_cap;
    if (!(cfg->slots = calloc(cap, sizeof *cfg->slots))) {
        cfg->slots = old;
        return 0;
    }
    cfg->slot_cap = cap;
    for (size_t i = 0; i < old_cap; ++i)
        if (old[i]) *slot_of(cfg, slot_key(cfg, old[i])) = old[i];
    free(old);
    return 1;
}

static const entry *find(const graf_config *cfg, const char *key)
{
    if (!cfg || !key || !cfg->slot_cap) return NULL;
    long v = *slot_of(cfg, key);
    return v > 0 ? &cfg->entries[v - 1] : NULL;
}

static const section *find_section(const graf_config *cfg, const char *key)
{
    if (!cfg || !key || !cfg->slot_cap) return NULL;
    long v = *slot_of(cfg, key);
    return v < 0 ? &cfg->sections[-v - 1] : NULL;
}

/* A name may appear once: a second `nerf:` section is as wrong as a second
 * `nerf.N_samples`. Returns the free slot for key, or NULL with err set. */
static long *claim_name(graf_config *cfg, const char *key, int line, graf_status *s, char *err, size_t err_len)
{
    if (cfg->count + cfg->section_count >= MAX_KEYS) {
        *s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: more than %zu keys and sections", cfg->name,
                          line, (size_t)MAX_KEYS);
        return NULL;
    }
    if (!grow_slots(cfg)) {
        *s = graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "%s:%d: out of memory", cfg->name, line);
        return NULL;
    }
    long *slot = slot_of(cfg, key);
    if (*slot) {
        int first = *slot > 0 ? cfg->entries[*slot - 1].line : cfg->sections[-*slot - 1].line;
        *s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: key '%s' repeats line %d", cfg->name, line, key,
                          first);
        return NULL;
    }
    return slot;
}

static graf_status add_entry(graf_config *cfg, const char *key, const char *value, size_t vlen, int line,
                             char *err, size_t err_len)
{
    graf_status s = GRAF_SUCCESS;
    long *slot = claim_name(cfg, key, line, &s, err, err_len);
    if (!slot) return s;
    if (cfg->count == cfg->cap) {
        size_t cap = cfg->cap ? cfg->cap * 2 : 32;
        entry *e = realloc(cfg->entries, cap * sizeof *e);
        if (!e) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
        cfg->entries = e;
        cfg->cap = cap;
    }
    entry *e = &cfg->entries[cfg->count];
    e->key = dup_n(key, strlen(key));
    e->value = dup_n(value, vlen);
    e->line = line;
    if (!e->key || !e->value) {
        free(e->key);
        free(e->value);
        return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    }
    cfg->count++;
    *slot = (long)cfg->count;
    return GRAF_SUCCESS;
}

static graf_status add_section(graf_config *cfg, const char *key, int is_list, int line, char *err, size_t err_len)
{
    graf_status s = GRAF_SUCCESS;
    long *slot = claim_name(cfg, key, line, &s, err, err_len);
    if (!slot) return s;
    if (cfg->section_count == cfg->section_cap) {
        size_t cap = cfg->section_cap ? cfg->section_cap * 2 : 16;
        section *e = realloc(cfg->sections, cap * sizeof *e);
        if (!e) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
        cfg->sections = e;
        cfg->section_cap = cap;
    }
    section *sec = &cfg->sections[cfg->section_count];
    if (!(sec->key = dup_n(key, strlen(key)))) return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    sec->line = line;
    sec->is_list = is_list;
    cfg->section_count++;
    *slot = -(long)cfg->section_count;
    return GRAF_SUCCESS;
}

/* The parser's nesting: a mapping expects keys and values in turn; a
 * sequence numbers its items. prefix_len is where this level's key starts. */
typedef struct level {
    int is_sequence;
    int expecting_key; /* mappings only */
    long next_index;   /* sequences only */
    int key_line;      /* mappings: the line of the key just read */
    size_t prefix_len;
} level;

graf_status graf_config_parse(const char *text, size_t len, const char *name, graf_config **out, char *err,
                              size_t err_len)
{
    if (!out) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "config_parse: out is NULL");
    *out = NULL;
    if (!name) name = "<config>";
    graf_config *cfg = calloc(1, sizeof *cfg);
    if (!cfg || !(cfg->name = dup_n(name, strlen(name)))) {
        free(cfg);
        return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    }
    yaml_parser_t parser;
    if (!yaml_parser_initialize(&parser)) {
        graf_config_free(cfg);
        return GRAF_ERROR_OUT_OF_HOST_MEMORY;
    }
    yaml_parser_set_input_string(&parser, (const unsigned char *)text, len);

    level stack[MAX_DEPTH];
    int depth = 0; /* number of open collections */
    char key[1024] = "";
    graf_status s = GRAF_SUCCESS;
    int done = 0, documents = 0;
    while (!done && s == GRAF_SUCCESS) {
        yaml_event_t ev;
        if (!yaml_parser_parse(&parser, &ev)) {
            s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%zu: %s", name, parser.problem_mark.line + 1,
                             parser.problem ? parser.problem : "YAML syntax error");
            break;
        }
        int line = (int)ev.start_mark.line + 1;
        level *top = depth ? &stack[depth - 1] : NULL;
        switch (ev.type) {
        case YAML_STREAM_END_EVENT: done = 1; break;
        case YAML_DOCUMENT_START_EVENT:
            if (++documents > 1)
                s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: more than one YAML document", name, line);
            break;
        case YAML_ALIAS_EVENT:
            s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: YAML aliases are not supported", name, line);
            break;
        case YAML_SCALAR_EVENT: {
            const char *v = (const char *)ev.data.scalar.value;
            size_t vlen = ev.data.scalar.length;
            if (!top) {
                if (vlen) s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: expected a mapping at the top", name, line);
            } else if (!top->is_sequence && top->expecting_key) {
                if (!vlen || memchr(v, '.', vlen) || top->prefix_len + vlen + 2 >= sizeof key) {
                    s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: key '%.*s' is empty, too long or has a '.'",
                                     name, line, (int)vlen, v);
                    break;
                }
                key[top->prefix_len] = '\0';
                if (top->prefix_len) strcat(key, ".");
                strncat(key, v, vlen);
                top->expecting_key = 0;
                top->key_line = line;
            } else {
                if (top->is_sequence) {
                    key[top->prefix_len] = '\0';
                    snprintf(key + top->prefix_len, sizeof key - top->prefix_len, "%s%ld",
                             top->prefix_len ? "." : "", top->next_index++);
                }
                s = add_entry(cfg, key, v, vlen, line, err, err_len);
                if (!top->is_sequence) top->expecting_key = 1;
            }
            break;
        }
        case YAML_MAPPING_START_EVENT:
        case YAML_SEQUENCE_START_EVENT: {
            if (depth == MAX_DEPTH) {
                s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: nested deeper than %d", name, line, MAX_DEPTH);
                break;
            }
            if (!top && ev.type == YAML_SEQUENCE_START_EVENT) {
                s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: expected a mapping at the top", name, line);
                break;
            }
            if (top && !top->is_sequence && top->expecting_key) {
                s = graf_io_fail(err, err_len, GRAF_ERROR_PARSE, "%s:%d: a key must be a plain value", name, line);
                break;
            }
            if (top && top->is_sequence) {
                key[top->prefix_len] = '\0';
                snprintf(key + top->prefix_len, sizeof key - top->prefix_len, "%s%ld",
                         top->prefix_len ? "." : "", top->next_index++);
            }
            if (top) {
                s = add_section(cfg, key, ev.type == YAML_SEQUENCE_START_EVENT,
                                top->is_sequence ? line : top->key_line, err, err_len);
                if (s != GRAF_SUCCESS) break;
            }
            level *l = &stack[depth++];
            l->is_sequence = ev.type == YAML_SEQUENCE_START_EVENT;
            l->expecting_key = 1;
            l->next_index = 0;
            l->prefix_len = top ? strlen(key) : 0;
            break;
        }
        case YAML_MAPPING_END_EVENT:
        case YAML_SEQUENCE_END_EVENT:
            depth--;
            if (depth > 0 && !stack[depth - 1].is_sequence) stack[depth - 1].expecting_key = 1;
            break;
        default: break;
        }
        yaml_event_delete(&ev);
    }
    yaml_parser_delete(&parser);
    if (s != GRAF_SUCCESS) {
        graf_config_free(cfg);
        return s;
    }
    *out = cfg;
    return GRAF_SUCCESS;
}

graf_status graf_config_load(const char *path, graf_config **out, char *err, size_t err_len)
{
    if (out) *out = NULL;
    unsigned char *text = NULL;
    size_t size = 0;
    graf_status s = graf_io_read_file(path, &text, &size, err, err_len);
    if (s != GRAF_SUCCESS) return s;
    s = graf_config_parse((const char *)text, size, path, out, err, err_len);
    free(text);
    return s;
}

size_t graf_config_count(const graf_config *cfg) { return cfg ? cfg->count : 0; }

const char *graf_config_key_at(const graf_config *cfg, size_t i, const char **value, int *line)
{
    if (!cfg || i >= cfg->count) return NULL;
    if (value) *value = cfg->entries[i].value;
    if (line) *line = cfg->entries[i].line;
    return cfg->entries[i].key;
}

int graf_config_has(const graf_config *cfg, const char *key) { return find(cfg, key) != NULL; }

int graf_config_is_list(const graf_config *cfg, const char *key)
{
    const section *sec = find_section(cfg, key);
    return sec && sec->is_list;
}

static graf_status lookup(const graf_config *cfg, const char *key, const entry **e, char *err, size_t err_len)
{
    if (!cfg || !key) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "config: NULL argument");
    *e = find(cfg, key);
    if (!*e) return graf_io_fail(err, err_len, GRAF_ERROR_MISSING, "%s: key '%s' is missing", cfg->name, key);
    return GRAF_SUCCESS;
}

static int parse_double(const char *text, double *out)
{
    char *end;
    errno = 0;
    while (isspace((unsigned char)*text)) ++text;
    if (!*text) return 0;
    double v = strtod(text, &end);
    while (isspace((unsigned char)*end)) ++end;
    if (*end || errno == ERANGE || !isfinite(v)) return 0;
    *out = v;
    return 1;
}

graf_status graf_config_get_double(const graf_config *cfg, const char *key, double *out, char *err, size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    char shown[GRAF_IO_SHOWN];
    if (!parse_double(e->value, out))
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: '%s' must be a finite number, got '%s'",
                            cfg->name, e->line, key, graf_io_shown(e->value, shown));
    return GRAF_SUCCESS;
}

graf_status graf_config_get_double_in(const graf_config *cfg, const char *key, double lo, double hi, double *out,
                                      char *err, size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    double v;
    char shown[GRAF_IO_SHOWN];
    if (!parse_double(e->value, &v) || !(v >= lo && v <= hi))
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: '%s' must be a number in [%g, %g], got '%s'",
                            cfg->name, e->line, key, lo, hi, graf_io_shown(e->value, shown));
    *out = v;
    return GRAF_SUCCESS;
}

/* A base-10 integer filling the whole value (surrounding blanks allowed). */
static int parse_long(const char *text, long *out)
{
    char *end;
    errno = 0;
    while (isspace((unsigned char)*text)) ++text;
    if (!*text) return 0;
    long v = strtol(text, &end, 10);
    while (isspace((unsigned char)*end)) ++end;
    if (*end || errno == ERANGE) return 0;
    *out = v;
    return 1;
}

graf_status graf_config_get_long(const graf_config *cfg, const char *key, long *out, char *err, size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    char shown[GRAF_IO_SHOWN];
    if (!parse_long(e->value, out))
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: '%s' must be an integer, got '%s'",
                            cfg->name, e->line, key, graf_io_shown(e->value, shown));
    return GRAF_SUCCESS;
}

graf_status graf_config_get_long_in(const graf_config *cfg, const char *key, long lo, long hi, long *out,
                                    char *err, size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    long v;
    char shown[GRAF_IO_SHOWN];
    if (!parse_long(e->value, &v) || v < lo || v > hi)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: '%s' must be an integer in [%ld, %ld], got '%s'",
                            cfg->name, e->line, key, lo, hi, graf_io_shown(e->value, shown));
    *out = v;
    return GRAF_SUCCESS;
}

graf_status graf_config_get_bool(const graf_config *cfg, const char *key, int *out, char *err, size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    static const char *const yes[] = {"true", "yes", "on"}, *const no[] = {"false", "no", "off"};
    for (int i = 0; i < 3; ++i) {
        if (!strcasecmp(e->value, yes[i])) { *out = 1; return GRAF_SUCCESS; }
        if (!strcasecmp(e->value, no[i])) { *out = 0; return GRAF_SUCCESS; }
    }
    char shown[GRAF_IO_SHOWN];
    return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: '%s' must be true or false, got '%s'",
                        cfg->name, e->line, key, graf_io_shown(e->value, shown));
}

graf_status graf_config_get_string(const graf_config *cfg, const char *key, const char **out, char *err,
                                   size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    *out = e->value;
    return GRAF_SUCCESS;
}

graf_status graf_config_get_range(const graf_config *cfg, const char *key, double *lo, double *hi, char *err,
                                  size_t err_len)
{
    const entry *e;
    graf_status s = lookup(cfg, key, &e, err, err_len);
    if (s) return s;
    const char *comma = strchr(e->value, ',');
    if (!comma) {
        if (!parse_double(e->value, lo)) goto bad;
        *hi = *lo;
        return GRAF_SUCCESS;
    }
    char first[128];
    size_t n = (size_t)(comma - e->value);
    if (n >= sizeof first) goto bad;
    memcpy(first, e->value, n);
    first[n] = '\0';
    if (!parse_double(first, lo) || !parse_double(comma + 1, hi) || *hi < *lo) goto bad;
    return GRAF_SUCCESS;
bad:;
    char shown[GRAF_IO_SHOWN];
    return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: '%s' must be a number or 'lo,hi' with lo <= hi, got '%s'",
                        cfg->name, e->line, key, graf_io_shown(e->value, shown));
}

static int matches(const char *pattern, const char *key)
{
    size_t n = strlen(pattern);
    if (n >= 2 && pattern[n - 2] == '.' && pattern[n - 1] == '*')
        return strncmp(pattern, key, n - 1) == 0;
    return strcmp(pattern, key) == 0;
}

graf_status graf_config_check_keys(const graf_config *cfg, const char *const *allowed, char *err, size_t err_len)
{
    if (!cfg || !allowed) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "config_check_keys: NULL argument");
    for (size_t i = 0; i < cfg->count; ++i) {
        int ok = 0;
        for (const char *const *p = allowed; *p && !ok; ++p) ok = matches(*p, cfg->entries[i].key);
        if (!ok)
            return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s:%d: unknown key '%s'", cfg->name,
                                cfg->entries[i].line, cfg->entries[i].key);
    }
    return GRAF_SUCCESS;
}
