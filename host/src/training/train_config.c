/* train_config.c — GRAF's training configs: GRAF's configs/default.yaml
 * values, a GRAF YAML file merged over them (GRAF's load_config), then
 * "key=value" overrides, into graf_train_config; checked; and back out as
 * JSON. Every key is one row of the table below; docs/training.md lists
 * them with their meaning. */
#include "../io/files.h"

#include <cjson/cJSON.h>
#include <ctype.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define GRAF_PI 3.14159265358979323846

/* ------------------------------------------------------------- the keys */

typedef enum kind {
    K_UINT,   /* unsigned field, integer text, range-checked */
    K_I64,    /* int64_t field */
    K_U64,    /* uint64_t field, any 64-bit unsigned integer */
    K_DOUBLE, /* double field */
    K_BOOL,   /* int field, 0/1 */
    K_STRING, /* char[size] field */
    K_SPECIAL, /* read and written by name (read_special, write_special) */
    K_IGNORE_INT, K_IGNORE_BOOL, K_IGNORE_STRING /* GRAF's, type-checked, no effect here */
} kind;

typedef struct spec {
    const char *key;
    kind kind;
    size_t offset, size; /* the field (size: strings only) */
    double lo, hi;       /* range of numbers, inclusive … */
    int open;            /* … except lo (OPEN_LO) or hi (OPEN_HI) */
} spec;

#define OPEN_LO 1
#define OPEN_HI 2
#define F(member) offsetof(graf_train_config, member), sizeof(((graf_train_config *)0)->member)
#define NONE 0, 0
#define ANY -HUGE_VAL, HUGE_VAL, 0

/* GRAF's keys in default.yaml's order, then ours (training.seed, r1_*,
 * nerf.lindisp, nerf.chunk_rays, nerf.stable_compositing, data.crop, data.flip). */
static const spec SPECS[] = {
    {"expname", K_STRING, F(expname), ANY},
    {"data.datadir", K_STRING, F(datadir), ANY},
    {"data.type", K_STRING, F(data_type), ANY},
    {"data.imsize", K_UINT, F(imsize), 1, 4096, 0},
    {"data.white_bkgd", K_BOOL, F(generator.white_background), ANY},
    {"data.near", K_DOUBLE, F(generator.near), 0, HUGE_VAL, OPEN_LO},
    {"data.far", K_DOUBLE, F(generator.far), 0, HUGE_VAL, OPEN_LO},
    {"data.radius", K_SPECIAL, NONE, ANY},
    {"data.fov", K_DOUBLE, F(fov), 0, 180, OPEN_LO | OPEN_HI},
    {"data.orthographic", K_SPECIAL, NONE, ANY},
    {"data.umin", K_DOUBLE, F(poses.umin), ANY},
    {"data.umax", K_DOUBLE, F(poses.umax), ANY},
    {"data.vmin", K_DOUBLE, F(poses.vmin), 0, 1, 0},
    {"data.vmax", K_DOUBLE, F(poses.vmax), 0, 1, 0},
    {"data.crop", K_UINT, F(center_crop), 0, 65536, 0},
    {"data.flip", K_BOOL, F(random_flip), ANY},
    {"nerf.i_embed", K_SPECIAL, NONE, ANY},
    {"nerf.use_viewdirs", K_BOOL, F(generator.use_viewdirs), ANY},
    {"nerf.multires", K_UINT, F(generator.multires), 0, 32, 0},
    {"nerf.multires_views", K_UINT, F(generator.multires_views), 0, 32, 0},
    {"nerf.N_samples", K_UINT, F(generator.n_samples), 1, 4096, 0},
    {"nerf.N_importance", K_SPECIAL, NONE, ANY},
    {"nerf.netdepth", K_UINT, F(generator.depth), 1, 16, 0},
    {"nerf.netwidth", K_UINT, F(generator.width), 2, 4096, 0},
    {"nerf.netdepth_fine", K_IGNORE_INT, NONE, 1, 16, 0},
    {"nerf.netwidth_fine", K_IGNORE_INT, NONE, 1, 4096, 0},
    {"nerf.perturb", K_DOUBLE, F(perturb), 0, HUGE_VAL, 0},
    {"nerf.raw_noise_std", K_DOUBLE, F(raw_noise_std), 0, HUGE_VAL, 0},
    {"nerf.decrease_noise", K_BOOL, F(decrease_noise), ANY},
    {"nerf.lindisp", K_BOOL, F(generator.lindisp), ANY},
    {"nerf.chunk_rays", K_SPECIAL, NONE, ANY},
    {"nerf.stable_compositing", K_BOOL, F(generator.stable_compositing), ANY},
    {"z_dist.type", K_SPECIAL, NONE, ANY},
    {"z_dist.dim", K_UINT, F(generator.z_dim), 1, 4096, 0},
    {"z_dist.dim_appearance", K_UINT, F(generator.dim_appearance), 0, 4096, 0},
    {"ray_sampler.min_scale", K_DOUBLE, F(min_scale), 0, 1, OPEN_LO},
    {"ray_sampler.max_scale", K_DOUBLE, F(max_scale), 0, 1, OPEN_LO},
    {"ray_sampler.scale_anneal", K_DOUBLE, F(scale_anneal), ANY},
    {"ray_sampler.N_samples", K_SPECIAL, NONE, ANY},
    {"discriminator.ndf", K_SPECIAL, NONE, ANY},
    {"discriminator.hflip", K_BOOL, F(hflip), ANY},
    {"training.outdir", K_STRING, F(outdir), ANY},
    {"training.model_file", K_IGNORE_STRING, NONE, ANY},
    {"training.monitoring", K_IGNORE_STRING, NONE, ANY},
    {"training.use_amp", K_SPECIAL, NONE, ANY},
    {"training.nworkers", K_IGNORE_INT, NONE, 0, 1024, 0},
    {"training.batch_size", K_UINT, F(batch_size), 1, 65536, 0},
    {"training.chunk", K_IGNORE_INT, NONE, 1, (double)LONG_MAX, 0},
    {"training.netchunk", K_IGNORE_INT, NONE, 1, (double)LONG_MAX, 0},
    {"training.lr_g", K_DOUBLE, F(lr_g), 0, HUGE_VAL, 0},
    {"training.lr_d", K_DOUBLE, F(lr_d), 0, HUGE_VAL, 0},
    {"training.lr_anneal", K_DOUBLE, F(lr_anneal), 0, HUGE_VAL, OPEN_LO},
    {"training.lr_anneal_every", K_SPECIAL, NONE, ANY},
    {"training.equalize_lr", K_IGNORE_BOOL, NONE, ANY},
    {"training.gan_type", K_SPECIAL, NONE, ANY},
    {"training.reg_type", K_SPECIAL, NONE, ANY},
    {"training.reg_param", K_DOUBLE, F(reg_param), 0, HUGE_VAL, 0},
    {"training.optimizer", K_SPECIAL, NONE, ANY},
    {"training.n_test_samples_with_same_shape_code", K_UINT, F(test_appearance_codes), 0, 64, 0},
    {"training.take_model_average", K_BOOL, F(take_model_average), ANY},
    {"training.model_average_beta", K_DOUBLE, F(model_average_beta), 0, 1, 0},
    {"training.model_average_reinit", K_SPECIAL, NONE, ANY},
    {"training.restart_every", K_SPECIAL, NONE, ANY},
    {"training.save_best", K_SPECIAL, NONE, ANY},
    {"training.fid_every", K_IGNORE_INT, NONE, (double)LONG_MIN, (double)LONG_MAX, 0},
    {"training.print_every", K_I64, F(print_every), 1, (double)LONG_MAX, 0},
    {"training.sample_every", K_I64, F(sample_every), 1, (double)LONG_MAX, 0},
    {"training.save_every", K_DOUBLE, F(save_every), 0, HUGE_VAL, 0},
    {"training.backup_every", K_I64, F(backup_every), 1, (double)LONG_MAX, 0},
    {"training.video_every", K_IGNORE_INT, NONE, (double)LONG_MIN, (double)LONG_MAX, 0},
    {"training.seed", K_U64, F(seed), ANY},
    {"training.r1_method", K_SPECIAL, NONE, ANY},
    {"training.r1_normalisation", K_SPECIAL, NONE, ANY},
};
#define N_SPECS (sizeof SPECS / sizeof *SPECS)

static int spec_index(const char *key)
{
    for (size_t i = 0; i < N_SPECS; ++i)
        if (strcmp(SPECS[i].key, key) == 0) return (int)i;
    return -1;
}

/* Levenshtein distance, for "did you mean". */
static size_t edit_distance(const char *a, const char *b)
{
    size_t n = strlen(b), row[256];
    if (n >= 256) return (size_t)-1;
    for (size_t j = 0; j <= n; ++j) row[j] = j;
    for (size_t i = 1; a[i - 1]; ++i) {
        size_t diag = row[0];
        row[0] = i;
        for (size_t j = 1; j <= n; ++j) {
            size_t up = row[j];
            size_t best = diag + (tolower((unsigned char)a[i - 1]) != tolower((unsigned char)b[j - 1]));
            if (row[j - 1] + 1 < best) best = row[j - 1] + 1;
            if (up + 1 < best) best = up + 1;
            row[j] = best;
            diag = up;
        }
    }
    return row[n];
}

/* The nearest known key: one with the same last part in another section
 * (nerf.chunk → training.chunk), else the smallest edit distance. */
static const char *nearest_key(const char *key)
{
    const char *tail = strrchr(key, '.');
    tail = tail ? tail + 1 : key;
    for (size_t i = 0; i < N_SPECS; ++i) {
        const char *t = strrchr(SPECS[i].key, '.');
        if (strcmp(t ? t + 1 : SPECS[i].key, tail) == 0) return SPECS[i].key;
    }
    const char *best = SPECS[0].key;
    size_t best_d = (size_t)-1;
    for (size_t i = 0; i < N_SPECS; ++i) {
        size_t d = edit_distance(key, SPECS[i].key);
        if (d < best_d) best_d = d, best = SPECS[i].key;
    }
    return best;
}

/* ------------------------------------------------------------ defaults */

graf_train_config graf_train_config_default(void)
{
    graf_train_config c;
    memset(&c, 0, sizeof c);
    /* data: GRAF's default.yaml (carla at 64², fov 90, radius 3.4, near 1, far 6) */
    snprintf(c.data_type, sizeof c.data_type, "carla");
    snprintf(c.datadir, sizeof c.datadir, "data/carla");
    c.imsize = 64;
    c.fov = 90.0;
    c.orthographic = 0;
    c.poses.umin = 0.0;
    c.poses.umax = 1.0;
    c.poses.vmin = 0.0;
    c.poses.vmax = 0.45642212862617093; /* polar 85° */
    c.poses.rmin = c.poses.rmax = 3.4;
    c.center_crop = 0;
    c.random_flip = 0;
    /* nerf, z_dist */
    c.generator = graf_generator_config_default(); /* 8×256, skip 4, PE 10/4, z 256/128, 64 samples */
    c.generator.near = 1.0;
    c.generator.far = 6.0;
    c.generator.white_background = 1;
    c.generator.radius_max = 0.0; /* a fixed radius: no per-ray near/far shift */
    c.generator.lindisp = 0;
    c.generator.n_importance = 0;
    c.generator.stable_compositing = 0;
    c.perturb = 1.0;
    c.raw_noise_std = 1.0;
    c.decrease_noise = 1;
    /* ray_sampler */
    c.patch = 32; /* √1024 */
    c.min_scale = 0.25;
    c.max_scale = 1.0;
    c.scale_anneal = 0.0025;
    /* discriminator */
    c.discriminator = graf_discriminator_config_default();
    c.discriminator.imsize = c.patch;
    c.discriminator.ndf = 64;
    c.hflip = 0;
    /* training */
    c.batch_size = 8;
    c.lr_g = 5e-4;
    c.lr_d = 1e-4;
    c.lr_anneal = 0.5;
    c.n_milestones = 3;
    c.milestones[0] = 50000;
    c.milestones[1] = 100000;
    c.milestones[2] = 200000;
    c.reg_param = 10.0;
    c.r1_method = GRAF_R1_EXACT;
    c.r1_normalisation = GRAF_R1_PER_PIXEL;
    c.take_model_average = 1;
    c.model_average_beta = 0.999;
    c.rmsprop_alpha = 0.99;
    c.rmsprop_eps = 1e-8;
    c.save_every = 900.0;
    c.backup_every = 50000;
    c.sample_every = 500;
    c.print_every = 10;
    c.seed = 0;
    snprintf(c.outdir, sizeof c.outdir, "./results");
    snprintf(c.expname, sizeof c.expname, "default");
    c.test_appearance_codes = 4;
    return c;
}

/* -------------------------------------------------------------- reading */

/* One key being read: from which document, named how in messages. */
typedef struct reader {
    const graf_config *doc;
    const char *key;
    const char *loc; /* "file:line" or "--set 'k=v'" */
    char *err;
    size_t err_len;
} reader;

static const char *text_of(const reader *r)
{
    const char *v = "";
    char scratch[8];
    if (graf_config_get_string(r->doc, r->key, &v, scratch, sizeof scratch)) v = "";
    return v;
}

static graf_status bad(const reader *r, const char *what)
{
    return graf_io_fail(r->err, r->err_len, GRAF_ERROR_CONFIG, "%s: '%s' must be %s, got '%s'", r->loc, r->key,
                        what, text_of(r));
}

static void describe_range(const spec *s, int integer, char *out, size_t n)
{
    const char *type = integer ? "an integer" : "a number";
    /* the long range's ends (±9.2e18) stand for "no bound" */
    int has_lo = isfinite(s->lo) && s->lo > -9e18, has_hi = isfinite(s->hi) && s->hi < 9e18;
    int open_lo = s->open & OPEN_LO, open_hi = s->open & OPEN_HI;
    if (has_lo && has_hi)
        snprintf(out, n, "%s in %s%.15g, %.15g%s", type, open_lo ? "(" : "[", s->lo, s->hi, open_hi ? ")" : "]");
    else if (has_lo)
        snprintf(out, n, "%s %s %.15g", type, open_lo ? ">" : "≥", s->lo);
    else
        snprintf(out, n, "%s", integer ? "an integer" : "a finite number");
}

static int in_range(const spec *s, double v)
{
    if ((s->open & OPEN_LO) ? !(v > s->lo) : !(v >= s->lo)) return 0;
    return (s->open & OPEN_HI) ? v < s->hi : v <= s->hi;
}

static graf_status read_long(const reader *r, const spec *s, long *out)
{
    char scratch[8], what[160];
    describe_range(s, 1, what, sizeof what);
    if (graf_config_get_long(r->doc, r->key, out, scratch, sizeof scratch)) return bad(r, what);
    /* the range test in long arithmetic: no rounding through double at the ends */
    if ((isfinite(s->lo) && s->lo > (double)LONG_MIN && *out < (long)s->lo) ||
        (isfinite(s->hi) && s->hi < (double)LONG_MAX && *out > (long)s->hi) ||
        ((s->open & OPEN_LO) && *out == (long)s->lo) || ((s->open & OPEN_HI) && *out == (long)s->hi))
        return bad(r, what);
    return GRAF_SUCCESS;
}

static graf_status read_double(const reader *r, const spec *s, double *out)
{
    char scratch[8], what[160];
    describe_range(s, 0, what, sizeof what);
    if (graf_config_get_double(r->doc, r->key, out, scratch, sizeof scratch) || !in_range(s, *out))
        return bad(r, what);
    return GRAF_SUCCESS;
}

static graf_status read_bool(const reader *r, int *out)
{
    char scratch[8];
    if (graf_config_get_bool(r->doc, r->key, out, scratch, sizeof scratch)) return bad(r, "true or false");
    return GRAF_SUCCESS;
}

/* value must be one of choices (NULL-terminated); *index receives which. */
static graf_status read_choice(const reader *r, const char *const *choices, int *index)
{
    const char *v = text_of(r);
    for (int i = 0; choices[i]; ++i)
        if (strcmp(v, choices[i]) == 0) {
            *index = i;
            return GRAF_SUCCESS;
        }
    char what[256] = "one of";
    for (int i = 0; choices[i]; ++i)
        snprintf(what + strlen(what), sizeof what - strlen(what), "%s '%s'", i ? "," : "", choices[i]);
    return bad(r, what);
}

/* GRAF's options that libgraf_cl does not implement: accepted only at the
 * value that means "off", so a file asking for them fails loudly. */
static graf_status read_must_be_false(const reader *r, const char *why)
{
    int b;
    graf_status st = read_bool(r, &b);
    if (st) return st;
    if (b)
        return graf_io_fail(r->err, r->err_len, GRAF_ERROR_CONFIG, "%s: '%s: %s' is not supported: %s", r->loc,
                            r->key, text_of(r), why);
    return GRAF_SUCCESS;
}

static graf_status unsupported(const reader *r, const char *why)
{
    return graf_io_fail(r->err, r->err_len, GRAF_ERROR_CONFIG, "%s: '%s: %s' is not supported: %s", r->loc, r->key,
                        text_of(r), why);
}

/* "a,b,c" → sorted milestones (torch's MultiStepLR counts them, so order
 * does not matter there); one number n → GRAF's StepLR(step_size n), which
 * is the milestones n, 2n, … as far as the table holds. */
static graf_status read_milestones(const reader *r, graf_train_config *c)
{
    const char *v = text_of(r);
    int64_t m[GRAF_MULTISTEP_MAX_MILESTONES];
    uint32_t n = 0;
    const char *p = v;
    const char *what = "'a,b,c' (MultiStepLR milestones, integers ≥ 0) or one integer ≥ 1 (StepLR's step)";
    while (isspace((unsigned char)*p)) ++p;
    if (!*p) { /* ours: an empty value, no annealing */
        c->n_milestones = 0;
        return GRAF_SUCCESS;
    }
    while (*p) {
        if (n == GRAF_MULTISTEP_MAX_MILESTONES) {
            char msg[128];
            snprintf(msg, sizeof msg, "at most %d milestones", GRAF_MULTISTEP_MAX_MILESTONES);
            return bad(r, msg);
        }
        while (isspace((unsigned char)*p)) ++p;
        if (!isdigit((unsigned char)*p)) return bad(r, what);
        char *end;
        errno = 0;
        long long x = strtoll(p, &end, 10);
        if (errno == ERANGE) return bad(r, what);
        p = end;
        while (isspace((unsigned char)*p)) ++p;
        if (*p && *p != ',') return bad(r, what);
        m[n++] = (int64_t)x;
        if (*p == ',') {
            ++p;
            if (!*p) return bad(r, what);
        }
    }
    if (n == 0) return bad(r, what);
    if (n == 1 && !strchr(v, ',')) {
        int64_t step = m[0];
        if (step < 1) return bad(r, what);
        for (n = 0; n < GRAF_MULTISTEP_MAX_MILESTONES && step <= INT64_MAX / (int64_t)(n + 1); ++n)
            m[n] = step * (int64_t)(n + 1);
    }
    for (uint32_t i = 1; i < n; ++i) /* insertion sort: n ≤ 32 */
        for (uint32_t j = i; j > 0 && m[j - 1] > m[j]; --j) {
            int64_t t = m[j];
            m[j] = m[j - 1];
            m[j - 1] = t;
        }
    c->n_milestones = n;
    memcpy(c->milestones, m, n * sizeof *m);
    return GRAF_SUCCESS;
}

/* What load() remembers across keys: the derived values need to know which
 * keys were given (data.crop's default follows data.type). */
typedef struct loaded {
    int crop_given, flip_given, radius_is_range, reg_none;
} loaded;

static graf_status read_special(const reader *r, graf_train_config *c, loaded *l)
{
    const char *k = r->key;
    graf_status st = GRAF_SUCCESS;
    long n;
    int i;
    if (!strcmp(k, "data.radius")) {
        double lo, hi;
        char scratch[8];
        if (graf_config_get_range(r->doc, k, &lo, &hi, scratch, sizeof scratch) || !(lo > 0))
            return bad(r, "a radius > 0 or a range 'lo,hi' with 0 < lo ≤ hi");
        c->poses.rmin = lo;
        c->poses.rmax = hi;
        l->radius_is_range = strchr(text_of(r), ',') != NULL;
    } else if (!strcmp(k, "data.orthographic")) {
        st = read_must_be_false(r, "only the pinhole camera is implemented (GRAF's get_rays_ortho is not)");
    } else if (!strcmp(k, "nerf.i_embed")) {
        static const spec any = {"", K_UINT, NONE, ANY};
        if (!(st = read_long(r, &any, &n)) && n != 0)
            st = unsupported(r, "only i_embed 0 (the positional encoding; -1, no encoding, is not implemented)");
    } else if (!strcmp(k, "nerf.N_importance")) {
        static const spec any = {"", K_UINT, NONE, 0, 4096, 0};
        if (!(st = read_long(r, &any, &n)) && n != 0)
            st = unsupported(r, "GRAF then trains a second (fine) network, which libgraf_cl does not; "
                                "hierarchical sampling exists for rendering only (graf-cl render)");
    } else if (!strcmp(k, "nerf.chunk_rays")) {
        static const spec range = {"", K_UINT, NONE, 1, 1 << 20, 0};
        if (!(st = read_long(r, &range, &n))) c->generator.chunk_rays = (size_t)n;
    } else if (!strcmp(k, "z_dist.type")) {
        static const char *const choices[] = {"gauss", NULL};
        if (read_choice(r, choices, &i)) st = unsupported(r, "only 'gauss' (z ~ N(0, I)) is implemented");
    } else if (!strcmp(k, "ray_sampler.N_samples")) {
        static const spec range = {"", K_UINT, NONE, 1, 128 * 128, 0};
        if (!(st = read_long(r, &range, &n))) {
            long side = lround(sqrt((double)n));
            if (side * side != n) return bad(r, "a square (the patch is √N_samples on a side: 1024 = 32²)");
            c->patch = (unsigned)side;
        }
    } else if (!strcmp(k, "discriminator.ndf")) {
        static const spec range = {"", K_UINT, NONE, 1, 4096, 0};
        if (!(st = read_long(r, &range, &n))) c->discriminator.ndf = (unsigned)n;
    } else if (!strcmp(k, "training.use_amp")) {
        st = read_must_be_false(r, "training runs in the model's precision (float32); GRAF's default is False");
    } else if (!strcmp(k, "training.model_average_reinit")) {
        st = read_must_be_false(r, "the EMA generator is never reset to the generator on resume");
    } else if (!strcmp(k, "training.lr_anneal_every")) {
        st = read_milestones(r, c);
    } else if (!strcmp(k, "training.gan_type")) {
        static const char *const choices[] = {"standard", NULL};
        if (read_choice(r, choices, &i))
            st = unsupported(r, "only 'standard' (BCE with logits, non-saturating G loss) is implemented");
    } else if (!strcmp(k, "training.reg_type")) {
        static const char *const choices[] = {"real", "none", NULL};
        if (read_choice(r, choices, &i))
            st = unsupported(r, "only 'real' (R1 on the real patches) and 'none' are implemented");
        else
            l->reg_none = i == 1; /* GAN_stability's 'none': no regulariser, whatever reg_param says */
    } else if (!strcmp(k, "training.optimizer")) {
        static const char *const choices[] = {"rmsprop", NULL};
        if (read_choice(r, choices, &i))
            st = unsupported(r, "only 'rmsprop' (torch's RMSprop, alpha 0.99, eps 1e-8) is implemented");
    } else if (!strcmp(k, "training.restart_every")) {
        static const spec any = {"", K_I64, NONE, (double)LONG_MIN, (double)LONG_MAX, 0};
        if (!(st = read_long(r, &any, &n)) && n > 0)
            st = unsupported(r, "GRAF's exit-for-requeue; bound a run with graf-cl train --minutes and --resume");
    } else if (!strcmp(k, "training.save_best")) {
        static const char *const choices[] = {"fid", "kid", NULL};
        st = read_choice(r, choices, &i); /* GRAF asserts these; no FID during training here */
    } else if (!strcmp(k, "training.r1_method")) {
        static const char *const choices[] = {"exact", "finite_difference", NULL};
        if (!(st = read_choice(r, choices, &i))) c->r1_method = i ? GRAF_R1_FINITE_DIFFERENCE : GRAF_R1_EXACT;
    } else if (!strcmp(k, "training.r1_normalisation")) {
        static const char *const choices[] = {"per_pixel", "per_image", NULL};
        if (!(st = read_choice(r, choices, &i))) c->r1_normalisation = i ? GRAF_R1_PER_IMAGE : GRAF_R1_PER_PIXEL;
    } else {
        st = graf_io_fail(r->err, r->err_len, GRAF_ERROR_CONFIG, "%s: '%s' has no reader (a bug)", r->loc, k);
    }
    return st;
}

static graf_status read_key(const reader *r, const spec *s, graf_train_config *c, loaded *l)
{
    char *field = (char *)c + s->offset;
    long n;
    double d;
    int b;
    graf_status st = GRAF_SUCCESS;
    switch (s->kind) {
    case K_UINT:
        if (!(st = read_long(r, s, &n))) *(unsigned *)field = (unsigned)n;
        break;
    case K_I64:
        if (!(st = read_long(r, s, &n))) *(int64_t *)field = (int64_t)n;
        break;
    case K_U64: {
        const char *v = text_of(r);
        char *end;
        errno = 0;
        unsigned long long u = strtoull(v, &end, 10);
        if (!isdigit((unsigned char)v[0]) || *end || errno == ERANGE || u > UINT64_MAX)
            return bad(r, "an integer in [0, 18446744073709551615]");
        *(uint64_t *)field = (uint64_t)u;
        break;
    }
    case K_DOUBLE:
        if (!(st = read_double(r, s, &d))) *(double *)field = d;
        break;
    case K_BOOL:
        if (!(st = read_bool(r, &b))) *(int *)field = b;
        break;
    case K_STRING: {
        const char *v = text_of(r);
        if (strlen(v) >= s->size) {
            char what[64];
            snprintf(what, sizeof what, "at most %zu characters", s->size - 1);
            return bad(r, what);
        }
        memcpy(field, v, strlen(v) + 1);
        break;
    }
    case K_SPECIAL: st = read_special(r, c, l); break;
    case K_IGNORE_INT: st = read_long(r, s, &n); break;
    case K_IGNORE_BOOL: st = read_bool(r, &b); break;
    case K_IGNORE_STRING: break;
    }
    if (!st && !strcmp(s->key, "data.crop")) l->crop_given = 1;
    if (!st && !strcmp(s->key, "data.flip")) l->flip_given = 1;
    return st;
}

/* Applies every key of doc; loc_of names key i's place in messages. */
static graf_status apply_doc(const graf_config *doc, const char *path, const char *override, graf_train_config *c,
                             loaded *l, char *err, size_t err_len)
{
    for (size_t i = 0; i < graf_config_count(doc); ++i) {
        int line = 0;
        const char *key = graf_config_key_at(doc, i, NULL, &line);
        char loc[GRAF_TRAIN_PATH_MAX + 64];
        if (override) snprintf(loc, sizeof loc, "--set '%s'", override);
        else snprintf(loc, sizeof loc, "%s:%d", path, line);
        if (!strcmp(key, "inherit_from") && !override) continue; /* handled by load_file */
        int idx = spec_index(key);
        if (idx < 0)
            return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s: unknown key '%s' (nearest known key: '%s')", loc,
                                key, nearest_key(key));
        reader r = {doc, key, loc, err, err_len};
        graf_status st = read_key(&r, &SPECS[idx], c, l);
        if (st) return st;
    }
    return GRAF_SUCCESS;
}

/* GAN_stability's load_config: a file may name `inherit_from: other.yaml`,
 * which is loaded first (over the defaults); GRAF opens it relative to the
 * working folder, and so do we, falling back to the including file's folder. */
static graf_status load_file(const char *path, int depth, graf_train_config *c, loaded *l, char *err, size_t err_len)
{
    if (depth > 8)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "%s: inherit_from nests deeper than 8 files", path);
    graf_config *doc = NULL;
    graf_status st = graf_config_load(path, &doc, err, err_len);
    if (st) return st;
    if (graf_config_has(doc, "inherit_from")) {
        const char *parent = NULL;
        graf_config_get_string(doc, "inherit_from", &parent, err, err_len);
        char alt[2 * GRAF_TRAIN_PATH_MAX];
        const char *use = parent;
        FILE *f = fopen(parent, "rb");
        if (f) fclose(f);
        else if (parent[0] != '/' && strrchr(path, '/')) {
            snprintf(alt, sizeof alt, "%.*s/%s", (int)(strrchr(path, '/') - path), path, parent);
            use = alt;
        }
        st = load_file(use, depth + 1, c, l, err, err_len);
    }
    if (!st) st = apply_doc(doc, path, NULL, c, l, err, err_len);
    graf_config_free(doc);
    return st;
}

/* "key=value" → a one-key YAML document (the value double-quoted, so it is
 * text whatever it holds), parsed by config.c like a file. GRAF's
 * "data:imsize" spelling is accepted for "data.imsize". */
static graf_status apply_override(const char *ov, graf_train_config *c, loaded *l, char *err, size_t err_len)
{
    const char *eq = ov ? strchr(ov, '=') : NULL;
    if (!ov || !eq || eq == ov)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "--set '%s': expected key=value (e.g. data.imsize=128)",
                            ov ? ov : "(null)");
    size_t klen = (size_t)(eq - ov);
    char key[256];
    if (klen >= sizeof key)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "--set '%s': the key is too long", ov);
    for (size_t i = 0; i < klen; ++i) {
        char ch = ov[i] == ':' ? '.' : ov[i];
        int ok = isalnum((unsigned char)ch) || ch == '_' || (ch == '.' && i > 0 && i + 1 < klen && key[i - 1] != '.');
        if (!ok) return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "--set '%s': '%.*s' is not a key", ov, (int)klen, ov);
        key[i] = ch;
    }
    key[klen] = '\0';
    if (spec_index(key) < 0)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "--set '%s': unknown key '%s' (nearest known key: '%s')", ov,
                            key, nearest_key(key));
    const char *value = eq + 1;
    size_t cap = 2 * strlen(ov) + 64, used = 0;
    char *yaml = malloc(cap);
    if (!yaml) return graf_io_fail(err, err_len, GRAF_ERROR_OUT_OF_HOST_MEMORY, "--set: out of memory");
    int depth = 0;
    for (const char *part = key;; ++depth) {
        const char *dot = strchr(part, '.');
        size_t plen = dot ? (size_t)(dot - part) : strlen(part);
        used += (size_t)snprintf(yaml + used, cap - used, "%*s%.*s:%s", 2 * depth, "", (int)plen, part, dot ? "\n" : " \"");
        if (!dot) break;
        part = dot + 1;
    }
    for (const char *v = value; *v; ++v) {
        if ((unsigned char)*v < 0x20) {
            free(yaml);
            return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, "--set '%s': the value holds a control character", ov);
        }
        if (*v == '"' || *v == '\\') yaml[used++] = '\\';
        yaml[used++] = *v;
    }
    used += (size_t)snprintf(yaml + used, cap - used, "\"\n");
    graf_config *doc = NULL;
    char name[300];
    snprintf(name, sizeof name, "--set '%.250s'", ov);
    graf_status st = graf_config_parse(yaml, used, name, &doc, err, err_len);
    free(yaml);
    if (st) return st;
    st = apply_doc(doc, NULL, ov, c, l, err, err_len);
    graf_config_free(doc);
    return st;
}

/* The values that follow from others (GRAF's build_models and get_data). */
static graf_status derive(graf_train_config *c, const loaded *l, char *err, size_t err_len)
{
    /* NeRF(D, W, skips=[4]): layer 5 takes [input, h]; with D ≤ 4 there is no
     * such layer, with D = 5 GRAF's concatenation after the last layer breaks
     * the density head. */
    if (c->generator.depth == 5)
        return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG,
                            "nerf.netdepth 5 does not build in GRAF (its skip after layer 4 would feed the heads "
                            "width + input); use ≤ 4 (no skip) or ≥ 6");
    c->generator.skip = c->generator.depth > 5 ? 4 : -1;
    c->generator.width_views = c->generator.width / 2; /* views_linears: W + input_views → W // 2 */
    /* a "lo,hi" radius is a tuple in GRAF: each ray's near/far shift by r_max − r_cam */
    c->generator.radius_max = l->radius_is_range ? c->poses.rmax : 0.0;
    c->discriminator.imsize = c->patch; /* int(√ray_sampler.N_samples) */
    if (l->reg_none) c->reg_param = 0.0;
    /* get_data: CenterCrop(108) + flip for celebA, CenterCrop(650) + flip for celebA_hq, flip for cats */
    if (!l->crop_given)
        c->center_crop = !strcmp(c->data_type, "celebA") ? 108 : !strcmp(c->data_type, "celebA_hq") ? 650 : 0;
    if (!l->flip_given)
        c->random_flip = !strcmp(c->data_type, "celebA") || !strcmp(c->data_type, "celebA_hq") ||
                         !strcmp(c->data_type, "cats");
    return GRAF_SUCCESS;
}

graf_status graf_train_config_load(const char *path, const char *const *overrides, size_t n_overrides,
                                   graf_train_config *cfg, char *err, size_t err_len)
{
    if (!cfg) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "train_config_load: cfg is NULL");
    if (n_overrides && !overrides)
        return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "train_config_load: overrides is NULL");
    graf_train_config c = graf_train_config_default();
    loaded l = {0, 0, 0, 0};
    graf_status st = path ? load_file(path, 0, &c, &l, err, err_len) : GRAF_SUCCESS;
    for (size_t i = 0; !st && i < n_overrides; ++i) st = apply_override(overrides[i], &c, &l, err, err_len);
    if (!st) st = derive(&c, &l, err, err_len);
    if (!st) st = graf_train_config_validate(&c, err, err_len);
    if (!st) *cfg = c;
    return st;
}

/* ------------------------------------------------------------- checking */

static int terminated(const char *s, size_t n) { return memchr(s, '\0', n) != NULL; }

graf_status graf_train_config_validate(const graf_train_config *c, char *err, size_t err_len)
{
#define BAD(...) return graf_io_fail(err, err_len, GRAF_ERROR_CONFIG, __VA_ARGS__)
    if (!c) return graf_io_fail(err, err_len, GRAF_ERROR_NULL_HANDLE, "train config is NULL");
    if (!terminated(c->data_type, sizeof c->data_type) || !terminated(c->datadir, sizeof c->datadir) ||
        !terminated(c->outdir, sizeof c->outdir) || !terminated(c->expname, sizeof c->expname))
        BAD("train config: a text field (data.type, data.datadir, training.outdir, expname) is not NUL-terminated");
    /* data */
    if (c->imsize < 1 || c->imsize > 4096) BAD("data.imsize %u not in 1..4096", c->imsize);
    if (!strcmp(c->data_type, "celebA") && c->imsize > 128)
        BAD("data.imsize %u: GRAF allows at most 128 for data.type celebA (its 108-pixel crops); use celebA_hq",
            c->imsize);
    if (!(c->fov > 0 && c->fov < 180)) BAD("data.fov %g must be in (0, 180) degrees", c->fov);
    if (c->orthographic) BAD("data.orthographic: only the pinhole camera is implemented");
    const graf_pose_ranges *p = &c->poses;
    if (!isfinite(p->umin) || !isfinite(p->umax) || !(p->umin <= p->umax))
        BAD("data.umin %g, data.umax %g: need finite umin ≤ umax", p->umin, p->umax);
    if (!(p->vmin >= 0 && p->vmin <= p->vmax && p->vmax <= 1))
        BAD("data.vmin %g, data.vmax %g: need 0 ≤ vmin ≤ vmax ≤ 1", p->vmin, p->vmax);
    if (!(p->rmin > 0 && p->rmin <= p->rmax && isfinite(p->rmax)))
        BAD("data.radius %g,%g: need 0 < lo ≤ hi", p->rmin, p->rmax);
    if (!(c->generator.near > 0) || !(c->generator.far > c->generator.near) || !isfinite(c->generator.far))
        BAD("data.near %g, data.far %g: need 0 < near < far", c->generator.near, c->generator.far);
    if (!(c->generator.radius_max == 0 || c->generator.radius_max == p->rmax))
        BAD("generator.radius_max %g must be 0 (a fixed radius) or data.radius's upper end %g", c->generator.radius_max,
            p->rmax);
    if (p->rmin != p->rmax && c->generator.radius_max == 0)
        BAD("data.radius %g,%g is a range: generator.radius_max must be %g (GRAF shifts each ray's near/far by it)",
            p->rmin, p->rmax, p->rmax);
    if (c->generator.radius_max > 0 && !(p->rmax - p->rmin <= c->generator.near))
        BAD("data.radius %g,%g: GRAF needs hi − lo ≤ data.near (%g)", p->rmin, p->rmax, c->generator.near);
    if (c->center_crop > 65536) BAD("data.crop %u exceeds 65536", c->center_crop);
    /* nerf, z_dist */
    if (c->generator.n_importance)
        BAD("nerf.N_importance %u: training has no fine network (GRAF trains one then); use 0",
            c->generator.n_importance);
    if (!c->generator.use_viewdirs && c->generator.dim_appearance == 0)
        BAD("nerf.use_viewdirs false with z_dist.dim_appearance 0 builds GRAF's NeRF without its colour branch, "
            "which libgraf_cl's generator always has");
    if (!(c->perturb >= 0) || !isfinite(c->perturb)) BAD("nerf.perturb %g must be ≥ 0", c->perturb);
    if (!(c->raw_noise_std >= 0) || !isfinite(c->raw_noise_std))
        BAD("nerf.raw_noise_std %g must be ≥ 0", c->raw_noise_std);
    graf_status st = graf_generator_config_validate(&c->generator, err, err_len);
    if (st) return st;
    /* ray_sampler, discriminator */
    if (c->patch < 1 || c->patch > c->imsize)
        BAD("ray_sampler.N_samples %llu: the patch side %u must be in 1..data.imsize (%u)",
            (unsigned long long)c->patch * c->patch, c->patch, c->imsize);
    if (!(c->min_scale > 0 && c->min_scale <= c->max_scale && c->max_scale <= 1))
        BAD("ray_sampler.min_scale %g, max_scale %g: need 0 < min_scale ≤ max_scale ≤ 1", c->min_scale, c->max_scale);
    if (!isfinite(c->scale_anneal)) BAD("ray_sampler.scale_anneal must be finite");
    if (c->discriminator.imsize != c->patch)
        BAD("discriminator imsize %u must equal the patch side %u (√ray_sampler.N_samples)", c->discriminator.imsize,
            c->patch);
    char why[256];
    if (graf_discriminator_config_validate(&c->discriminator, why, sizeof why))
        BAD("ray_sampler.N_samples %llu (patch %u²), discriminator.ndf %u: %s",
            (unsigned long long)c->patch * c->patch, c->patch, c->discriminator.ndf, why);
    /* training */
    if (c->batch_size < 1 || c->batch_size > 65536) BAD("training.batch_size %u not in 1..65536", c->batch_size);
    if (!(c->lr_g >= 0) || !isfinite(c->lr_g)) BAD("training.lr_g %g must be ≥ 0", c->lr_g);
    if (!(c->lr_d >= 0) || !isfinite(c->lr_d)) BAD("training.lr_d %g must be ≥ 0", c->lr_d);
    if (!(c->lr_anneal > 0) || !isfinite(c->lr_anneal)) BAD("training.lr_anneal %g must be > 0", c->lr_anneal);
    if (c->n_milestones > GRAF_MULTISTEP_MAX_MILESTONES)
        BAD("training.lr_anneal_every: %u milestones, at most %d", c->n_milestones, GRAF_MULTISTEP_MAX_MILESTONES);
    for (uint32_t i = 0; i < c->n_milestones; ++i)
        if (c->milestones[i] < 0 || (i && c->milestones[i] < c->milestones[i - 1]))
            BAD("training.lr_anneal_every: milestones must be ≥ 0 and sorted");
    if (!(c->reg_param >= 0) || !isfinite(c->reg_param)) BAD("training.reg_param %g must be ≥ 0", c->reg_param);
    if (c->r1_method != GRAF_R1_EXACT && c->r1_method != GRAF_R1_FINITE_DIFFERENCE)
        BAD("training.r1_method %d is neither exact nor finite_difference", (int)c->r1_method);
    if (c->r1_normalisation != GRAF_R1_PER_PIXEL && c->r1_normalisation != GRAF_R1_PER_IMAGE)
        BAD("training.r1_normalisation %d is neither per_pixel nor per_image", (int)c->r1_normalisation);
    if (!(c->model_average_beta >= 0 && c->model_average_beta <= 1))
        BAD("training.model_average_beta %g not in [0, 1]", c->model_average_beta);
    if (!(c->rmsprop_alpha >= 0 && c->rmsprop_alpha < 1)) BAD("RMSprop alpha %g not in [0, 1)", c->rmsprop_alpha);
    if (!(c->rmsprop_eps > 0) || !isfinite(c->rmsprop_eps)) BAD("RMSprop eps %g must be > 0", c->rmsprop_eps);
    if (!(c->save_every >= 0) || !isfinite(c->save_every)) BAD("training.save_every %g must be ≥ 0 seconds", c->save_every);
    if (c->backup_every < 1) BAD("training.backup_every %lld must be ≥ 1", (long long)c->backup_every);
    if (c->sample_every < 1) BAD("training.sample_every %lld must be ≥ 1", (long long)c->sample_every);
    if (c->print_every < 1) BAD("training.print_every %lld must be ≥ 1", (long long)c->print_every);
    if (c->test_appearance_codes > 64)
        BAD("training.n_test_samples_with_same_shape_code %u exceeds 64", c->test_appearance_codes);
#undef BAD
    return GRAF_SUCCESS;
}

double graf_train_config_focal(const graf_train_config *cfg, size_t size)
{
    if (!cfg) return NAN;
    return 0.5 * (double)size / tan(0.5 * cfg->fov * GRAF_PI / 180.0); /* graf.md §2.1 */
}

/* --------------------------------------------------------------- JSON */

/* The shortest text that reads back as the same double. */
static void format_double(double v, char *out, size_t n)
{
    if (v == floor(v) && fabs(v) < 1e15) { /* 900, not 9e+02 */
        snprintf(out, n, "%.0f", v);
        return;
    }
    for (int digits = 1; digits <= 17; ++digits) {
        snprintf(out, n, "%.*g", digits, v);
        if (strtod(out, NULL) == v) return;
    }
}

/* A special key's resolved value; 0 when the key has none to show. */
static int write_special(const graf_train_config *c, const char *k, char *out, size_t n)
{
    char a[40], b[40];
    if (!strcmp(k, "data.radius")) {
        format_double(c->poses.rmin, a, sizeof a);
        format_double(c->poses.rmax, b, sizeof b);
        if (c->generator.radius_max > 0) snprintf(out, n, "%s,%s", a, b);
        else snprintf(out, n, "%s", a);
    } else if (!strcmp(k, "data.orthographic") || !strcmp(k, "training.use_amp") ||
               !strcmp(k, "training.model_average_reinit")) {
        snprintf(out, n, "false");
    } else if (!strcmp(k, "nerf.i_embed")) {
        snprintf(out, n, "0");
    } else if (!strcmp(k, "nerf.N_importance")) {
        snprintf(out, n, "%u", c->generator.n_importance);
    } else if (!strcmp(k, "nerf.chunk_rays")) {
        snprintf(out, n, "%zu", c->generator.chunk_rays);
    } else if (!strcmp(k, "z_dist.type")) {
        snprintf(out, n, "gauss");
    } else if (!strcmp(k, "ray_sampler.N_samples")) {
        snprintf(out, n, "%llu", (unsigned long long)c->patch * c->patch);
    } else if (!strcmp(k, "discriminator.ndf")) {
        snprintf(out, n, "%u", c->discriminator.ndf);
    } else if (!strcmp(k, "training.lr_anneal_every")) {
        size_t used = 0;
        out[0] = '\0';
        for (uint32_t i = 0; i < c->n_milestones && i < GRAF_MULTISTEP_MAX_MILESTONES && used < n; ++i)
            used += (size_t)snprintf(out + used, n - used, "%s%lld", i ? "," : "", (long long)c->milestones[i]);
    } else if (!strcmp(k, "training.gan_type")) {
        snprintf(out, n, "standard");
    } else if (!strcmp(k, "training.reg_type")) {
        snprintf(out, n, "real"); /* 'none' reads back as reg_param 0 */
    } else if (!strcmp(k, "training.optimizer")) {
        snprintf(out, n, "rmsprop");
    } else if (!strcmp(k, "training.restart_every")) {
        snprintf(out, n, "-1");
    } else if (!strcmp(k, "training.r1_method")) {
        snprintf(out, n, "%s", c->r1_method == GRAF_R1_FINITE_DIFFERENCE ? "finite_difference" : "exact");
    } else if (!strcmp(k, "training.r1_normalisation")) {
        snprintf(out, n, "%s", c->r1_normalisation == GRAF_R1_PER_IMAGE ? "per_image" : "per_pixel");
    } else {
        return 0; /* training.save_best: GRAF's FID bookkeeping, nothing here */
    }
    return 1;
}

char *graf_train_config_to_json(const graf_train_config *c)
{
    if (!c) return NULL;
    cJSON *root = cJSON_CreateObject();
    if (!root) return NULL;
    char text[GRAF_TRAIN_PATH_MAX + 32 * 24];
    int ok = 1;
    for (size_t i = 0; i < N_SPECS && ok; ++i) {
        const spec *s = &SPECS[i];
        const char *field = (const char *)c + s->offset;
        int show = 1;
        switch (s->kind) {
        case K_UINT: snprintf(text, sizeof text, "%u", *(const unsigned *)field); break;
        case K_I64: snprintf(text, sizeof text, "%lld", (long long)*(const int64_t *)field); break;
        case K_U64: snprintf(text, sizeof text, "%llu", (unsigned long long)*(const uint64_t *)field); break;
        case K_DOUBLE: format_double(*(const double *)field, text, sizeof text); break;
        case K_BOOL: snprintf(text, sizeof text, "%s", *(const int *)field ? "true" : "false"); break;
        case K_STRING: snprintf(text, sizeof text, "%.*s", (int)s->size, field); break;
        case K_SPECIAL: show = write_special(c, s->key, text, sizeof text); break;
        default: show = 0; /* GRAF's keys without effect here hold no resolved value */
        }
        if (show) ok = cJSON_AddStringToObject(root, s->key, text) != NULL;
    }
    char *json = ok ? cJSON_PrintUnformatted(root) : NULL;
    cJSON_Delete(root);
    return json;
}
