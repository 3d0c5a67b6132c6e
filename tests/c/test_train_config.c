/* test_train_config.c — GRAF's training configs: GRAF's own files load
 * unchanged with GRAF's values (reference/graf.md §6), the chairs configs
 * load, errors name file:line:key and the nearest key, overrides, and the
 * JSON round trip. No device needed. */
#include "check.h"

#include <cjson/cJSON.h>
#include <math.h>
#include <string.h>
#include <unistd.h>

static char err[1024];

/* A file of the repository, found from this file's path as compiled
 * (relative to the build folder, where meson runs tests) or the usual
 * working folders. */
static const char *repo_file(const char *rel)
{
    static char path[2048];
    char here[1024];
    snprintf(here, sizeof here, "%s", __FILE__);
    char *slash = strrchr(here, '/');
    if (slash) *slash = '\0';
    const char *prefixes[] = {slash ? here : ".", "..", "."};
    const char *ups[] = {"/../../", "/", "/"};
    for (int i = 0; i < 3; ++i) {
        snprintf(path, sizeof path, "%s%s%s", prefixes[i], ups[i], rel);
        if (access(path, R_OK) == 0) return path;
    }
    fprintf(stderr, "cannot find %s\n", rel);
    check_failures++;
    return rel;
}

static graf_train_config load(const char *rel)
{
    graf_train_config c;
    memset(&c, 0, sizeof c);
    graf_status st = graf_train_config_load(repo_file(rel), NULL, 0, &c, err, sizeof err);
    if (st) fprintf(stderr, "%s: %s\n", rel, err);
    CHECK_STATUS(st, GRAF_SUCCESS);
    return c;
}

static const char *tmp_path(void)
{
    static char path[64];
    snprintf(path, sizeof path, "/tmp/test_train_config_%d.yaml", (int)getpid());
    return path;
}

/* Loads text as a file; returns the status, message in err. */
static graf_status load_text(const char *text, graf_train_config *c)
{
    FILE *f = fopen(tmp_path(), "w");
    if (!f) {
        check_failures++;
        return GRAF_ERROR_IO;
    }
    fputs(text, f);
    fclose(f);
    graf_status st = graf_train_config_load(tmp_path(), NULL, 0, c, err, sizeof err);
    remove(tmp_path());
    return st;
}

static graf_status load_set(const char *override, graf_train_config *c)
{
    const char *sets[] = {override};
    return graf_train_config_load(NULL, sets, 1, c, err, sizeof err);
}

static int near(double a, double b, double tol) { return fabs(a - b) <= tol; }

/* What every GRAF config shares (graf.md §6: "Settings shared by every config"). */
static void check_graf_shared(const graf_train_config *c)
{
    CHECK(c->patch == 32 && c->discriminator.imsize == 32 && c->discriminator.ndf == 64 && c->discriminator.nc == 3);
    CHECK(c->generator.n_samples == 64 && c->generator.n_importance == 0);
    CHECK(c->generator.depth == 8 && c->generator.width == 256 && c->generator.width_views == 128);
    CHECK(c->generator.skip == 4 && c->generator.multires == 10 && c->generator.multires_views == 4);
    CHECK(c->generator.z_dim == 256 && c->generator.dim_appearance == 128);
    CHECK(c->perturb == 1.0 && c->raw_noise_std == 1.0 && c->decrease_noise == 1);
    CHECK(c->generator.lindisp == 0 && c->generator.stable_compositing == 0);
    CHECK(c->max_scale == 1.0);
    CHECK(c->batch_size == 8 || c->batch_size == 2);
    CHECK(c->lr_g == 5e-4 && c->lr_d == 1e-4 && c->lr_anneal == 0.5);
    CHECK(c->n_milestones == 3 && c->milestones[0] == 50000 && c->milestones[1] == 100000 &&
          c->milestones[2] == 200000);
    CHECK(c->reg_param == 10.0 && c->r1_method == GRAF_R1_EXACT && c->r1_normalisation == GRAF_R1_PER_PIXEL);
    CHECK(c->take_model_average == 1 && c->model_average_beta == 0.999);
    CHECK(c->rmsprop_alpha == 0.99 && c->rmsprop_eps == 1e-8);
    CHECK(c->save_every == 900 && c->backup_every == 50000 && c->sample_every == 500 && c->print_every == 10);
    CHECK(c->test_appearance_codes == 4 && c->seed == 0 && c->orthographic == 0);
    CHECK(strcmp(c->outdir, "./results") == 0);
}

static void test_graf_files(void)
{
    /* default.yaml is exactly graf_train_config_default() */
    graf_train_config d = graf_train_config_default(), c = load("configs/graf/default.yaml");
    CHECK_STATUS(graf_train_config_validate(&d, err, sizeof err), GRAF_SUCCESS);
    char *jd = graf_train_config_to_json(&d), *jc = graf_train_config_to_json(&c);
    CHECK(jd && jc && strcmp(jd, jc) == 0);
    free(jd);
    free(jc);
    check_graf_shared(&c);
    CHECK(c.imsize == 64 && c.fov == 90 && c.generator.near == 1 && c.generator.far == 6);
    CHECK(c.poses.rmin == 3.4 && c.poses.rmax == 3.4 && c.generator.radius_max == 0);
    CHECK(c.poses.umin == 0 && c.poses.umax == 1 && c.poses.vmin == 0 && c.poses.vmax == 0.45642212862617093);
    CHECK(c.min_scale == 0.25 && c.scale_anneal == 0.0025);
    CHECK(strcmp(c.expname, "default") == 0 && strcmp(c.data_type, "carla") == 0);

    c = load("configs/graf/carla.yaml");
    check_graf_shared(&c);
    CHECK(strcmp(c.expname, "carla_128") == 0 && strcmp(c.datadir, "data/carla") == 0);
    CHECK(c.imsize == 128 && c.fov == 30 && c.generator.near == 7.5 && c.generator.far == 12.5);
    CHECK(c.poses.rmin == 10 && c.poses.rmax == 10 && c.generator.radius_max == 0);
    CHECK(c.generator.white_background == 1 && c.center_crop == 0 && c.random_flip == 0 && c.hflip == 0);
    CHECK(near(graf_train_config_focal(&c, 128), 238.85, 0.005)); /* graf.md §2.1 */
    CHECK(near(graf_train_config_focal(&c, 64), 119.43, 0.005));

    c = load("configs/graf/celebA.yaml");
    check_graf_shared(&c);
    CHECK(strcmp(c.data_type, "celebA") == 0 && c.imsize == 64 && c.fov == 10);
    CHECK(c.poses.rmin == 9.5 && c.poses.rmax == 10.5 && c.generator.radius_max == 10.5);
    CHECK(c.generator.white_background == 0);
    CHECK(c.center_crop == 108 && c.random_flip == 1); /* get_data: CenterCrop(108), RandomHorizontalFlip */
    CHECK(c.poses.umin == 0 && c.poses.umax == 0.25);
    CHECK(c.poses.vmin == 0.32898992833716556 && c.poses.vmax == 0.45642212862617093);
    CHECK(near(graf_train_config_focal(&c, 64), 365.76, 0.005));

    c = load("configs/graf/celebAHQ.yaml");
    check_graf_shared(&c);
    CHECK(strcmp(c.data_type, "celebA_hq") == 0 && c.imsize == 256 && c.fov == 10);
    CHECK(c.center_crop == 650 && c.random_flip == 1 && c.generator.white_background == 0);
    CHECK(c.min_scale == 0.125 && c.scale_anneal == 0.0019);

    c = load("configs/graf/cats.yaml");
    check_graf_shared(&c);
    CHECK(c.imsize == 64 && c.fov == 10 && c.poses.rmin == 10 && c.poses.rmax == 10);
    CHECK(c.center_crop == 0 && c.random_flip == 1 && c.generator.white_background == 0);
    CHECK(c.poses.umax == 0.19444444444444445);

    c = load("configs/graf/cub.yaml");
    check_graf_shared(&c);
    CHECK(strcmp(c.expname, "cub_64") == 0 && c.imsize == 64 && c.fov == 30);
    CHECK(c.generator.use_viewdirs == 0 && c.hflip == 1);
    CHECK(c.poses.rmin == 9 && c.poses.rmax == 11 && c.generator.radius_max == 11);
    CHECK(c.poses.vmin == 0.24999999999999994 && c.poses.vmax == 0.5435778713738291);
    CHECK(c.generator.white_background == 1 && c.center_crop == 0 && c.random_flip == 0);

    c = load("configs/graf/debug.yaml");
    check_graf_shared(&c);
    CHECK(c.batch_size == 2 && strcmp(c.data_type, "cub") == 0 && c.poses.rmin == 10);
}

static void test_chairs_files(void)
{
    graf_train_config s = load("configs/chairs_small.yaml");
    CHECK(s.imsize == 32 && s.patch == 16 && s.discriminator.imsize == 16 && s.batch_size == 8);
    CHECK(s.generator.depth == 4 && s.generator.width == 64 && s.generator.width_views == 32 && s.generator.skip == -1);
    CHECK(s.generator.z_dim == 64 && s.generator.dim_appearance == 32 && s.generator.n_samples == 24);
    CHECK(s.generator.white_background == 1 && s.fov == 30 && s.poses.rmin == 10 && s.poses.rmax == 10);
    CHECK(s.poses.vmin == 0.25 && s.poses.vmax == 0.45642 && s.generator.near == 8 && s.generator.far == 12);
    CHECK(s.min_scale == 0.5 && s.max_scale == 1 && s.scale_anneal == 0 && s.discriminator.ndf == 32);
    CHECK(s.center_crop == 0 && s.random_flip == 0);

    graf_train_config t = load("configs/chairs_tiny.yaml");
    CHECK(t.imsize == 32 && t.patch == 16 && t.batch_size == 2 && t.discriminator.ndf == 8);
    CHECK(t.generator.depth == 2 && t.generator.width == 32 && t.generator.width_views == 16 && t.generator.skip == -1);
    CHECK(t.generator.radius_max == 10.5 && t.n_milestones == 2 && t.milestones[1] == 4);
}

/* err names every needle. */
static void check_err(const char *what, const char *a, const char *b, const char *c)
{
    int ok = strstr(err, a) && (!b || strstr(err, b)) && (!c || strstr(err, c));
    if (!ok) fprintf(stderr, "%s: message '%s' lacks '%s' / '%s' / '%s'\n", what, err, a, b ? b : "", c ? c : "");
    CHECK(ok);
}

static void test_unknown_keys(void)
{
    graf_train_config c;
    CHECK_STATUS(load_text("expname: x\ndata:\n  fov: 30\n  imsze: 64\n", &c), GRAF_ERROR_CONFIG);
    check_err("typo", ":4:", "'data.imsze'", "'data.imsize'");
    CHECK(strstr(err, tmp_path()) != NULL);
    CHECK_STATUS(load_text("nerf:\n  chunk: 1024\n", &c), GRAF_ERROR_CONFIG); /* GRAF has it under training */
    check_err("moved", ":2:", "'nerf.chunk'", "'training.chunk'");
    CHECK_STATUS(load_text("trainng:\n  lr_g: 0.1\n", &c), GRAF_ERROR_CONFIG);
    check_err("section typo", "'trainng.lr_g'", "'training.lr_g'", NULL);
    CHECK_STATUS(load_text("training:\n  lr_anneal_every: [1, 2]\n", &c), GRAF_ERROR_CONFIG);
    check_err("list", "'training.lr_anneal_every.0'", "'training.lr_anneal_every'", NULL);
    CHECK_STATUS(load_set("data.imsize_=4", &c), GRAF_ERROR_CONFIG);
    check_err("override typo", "--set 'data.imsize_=4'", "'data.imsize'", NULL);
    CHECK_STATUS(load_set("data.imsize", &c), GRAF_ERROR_CONFIG);
    check_err("no '='", "--set 'data.imsize'", "key=value", NULL);
    CHECK_STATUS(load_set("=4", &c), GRAF_ERROR_CONFIG);
    check_err("no key", "--set '=4'", NULL, NULL);
    CHECK_STATUS(load_set("data imsize=4", &c), GRAF_ERROR_CONFIG);
    check_err("bad key", "is not a key", NULL, NULL);
    CHECK_STATUS(graf_train_config_load("/nonexistent/x.yaml", NULL, 0, &c, err, sizeof err), GRAF_ERROR_IO);
    check_err("missing file", "/nonexistent/x.yaml", NULL, NULL);
    CHECK_STATUS(graf_train_config_load(NULL, NULL, 0, NULL, err, sizeof err), GRAF_ERROR_NULL_HANDLE);
}

/* override → GRAF_ERROR_CONFIG naming the key and the value. */
static void rejects(const char *override, const char *key, const char *value)
{
    graf_train_config c = graf_train_config_default();
    graf_status st = load_set(override, &c);
    if (st != GRAF_ERROR_CONFIG) fprintf(stderr, "override '%s' gave %s, not a config error\n", override, graf_status_string(st));
    CHECK(st == GRAF_ERROR_CONFIG);
    check_err(override, key, value, NULL);
}

static void test_bad_values(void)
{
    rejects("data.imsize=abc", "data.imsize", "abc");
    rejects("data.imsize=0", "data.imsize", "'0'");
    rejects("data.imsize=5000", "data.imsize", "5000");
    rejects("data.imsize=-64", "data.imsize", "-64");
    rejects("data.imsize=4294967360", "data.imsize", "4294967360"); /* 2^32 + 64: no 32-bit wrap to 64 */
    rejects("data.imsize=64.5", "data.imsize", "64.5");
    rejects("training.batch_size=18446744073709551617", "training.batch_size", "18446744073709551617");
    rejects("data.fov=180", "--set 'data.fov=180'", "(0, 180)");
    rejects("data.fov=nan", "data.fov", "nan");
    rejects("data.radius=0", "data.radius", "'0'");
    rejects("data.radius=10,9", "data.radius", "10,9");
    rejects("data.vmax=1.5", "data.vmax", "1.5");
    rejects("data.white_bkgd=maybe", "data.white_bkgd", "maybe");
    rejects("data.orthographic=True", "data.orthographic", "True");
    rejects("data.datadir=bad\tpath", "control character", NULL);
    rejects("nerf.i_embed=-1", "nerf.i_embed", "-1");
    rejects("nerf.N_importance=64", "nerf.N_importance", "64");
    rejects("nerf.netdepth=17", "nerf.netdepth", "17");
    rejects("nerf.netdepth=5", "nerf.netdepth", "5");
    rejects("z_dist.type=uniform", "z_dist.type", "uniform");
    rejects("z_dist.dim_appearance=300", "dim_appearance", "300");
    rejects("ray_sampler.N_samples=1000", "ray_sampler.N_samples", "1000");
    rejects("ray_sampler.N_samples=64", "ray_sampler.N_samples", "64"); /* 8²: no discriminator for it */
    rejects("ray_sampler.min_scale=0", "ray_sampler.min_scale", "'0'");
    rejects("training.gan_type=wgan", "training.gan_type", "wgan");
    rejects("training.reg_type=wgangp", "training.reg_type", "wgangp");
    rejects("training.optimizer=adam", "training.optimizer", "adam");
    rejects("training.use_amp=true", "training.use_amp", "true");
    rejects("training.model_average_reinit=true", "training.model_average_reinit", "true");
    rejects("training.restart_every=3600", "training.restart_every", "3600");
    rejects("training.lr_anneal_every=50000,x", "training.lr_anneal_every", "50000,x");
    rejects("training.lr_anneal_every=-5", "training.lr_anneal_every", "-5");
    rejects("training.lr_g=-1e-4", "training.lr_g", "-1e-4");
    rejects("training.model_average_beta=1.5", "training.model_average_beta", "1.5");
    rejects("training.seed=-1", "training.seed", "-1");
    rejects("training.seed=18446744073709551616", "training.seed", "18446744073709551616");
    rejects("training.r1_method=autograd", "training.r1_method", "autograd");
    rejects("training.r1_normalisation=sum", "training.r1_normalisation", "sum");
    rejects("training.save_best=is", "training.save_best", "is");
}

static void test_consistency(void)
{
    graf_train_config c;
    const char *small_image[] = {"data.imsize=16"};
    CHECK_STATUS(graf_train_config_load(NULL, small_image, 1, &c, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("patch > image", "data.imsize", "16", NULL);
    const char *near_far[] = {"data.near=7", "data.far=6"};
    CHECK_STATUS(graf_train_config_load(NULL, near_far, 2, &c, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("near/far", "data.near", "data.far", NULL);
    const char *wide_radius[] = {"data.radius=1,10"}; /* GRAF asserts r_max − r_min ≤ near (1) */
    CHECK_STATUS(graf_train_config_load(NULL, wide_radius, 1, &c, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("radius range", "data.radius", "data.near", NULL);
    const char *v_order[] = {"data.vmin=0.5", "data.vmax=0.25"};
    CHECK_STATUS(graf_train_config_load(NULL, v_order, 2, &c, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("v order", "data.vmin", "data.vmax", NULL);
    const char *no_colour[] = {"nerf.use_viewdirs=false", "z_dist.dim_appearance=0"};
    CHECK_STATUS(graf_train_config_load(NULL, no_colour, 2, &c, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("no colour branch", "nerf.use_viewdirs", NULL, NULL);
    const char *celeb_big[] = {"data.type=celebA", "data.imsize=256"};
    CHECK_STATUS(graf_train_config_load(NULL, celeb_big, 2, &c, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("celebA ≤ 128", "celebA", "256", NULL);

    graf_train_config d = graf_train_config_default();
    d.batch_size = 0;
    CHECK_STATUS(graf_train_config_validate(&d, err, sizeof err), GRAF_ERROR_CONFIG);
    check_err("batch 0", "training.batch_size", NULL, NULL);
    d = graf_train_config_default();
    d.poses.rmax = 3.5; /* a range without GRAF's per-ray shift */
    CHECK_STATUS(graf_train_config_validate(&d, err, sizeof err), GRAF_ERROR_CONFIG);
    d.generator.radius_max = 3.5;
    CHECK_STATUS(graf_train_config_validate(&d, err, sizeof err), GRAF_SUCCESS);
    CHECK_STATUS(graf_train_config_validate(NULL, err, sizeof err), GRAF_ERROR_NULL_HANDLE);
}

static void test_overrides(void)
{
    graf_train_config c;
    const char *sets[] = {"data.imsize=128", "data:fov=45", "training.lr_anneal_every=300,100,200",
                          "data.type=celebA", "nerf.netdepth=4", "nerf.netwidth=65", "training.seed=18446744073709551615",
                          "data.datadir=/data/with \"quotes\" and \\ back: slash # not a comment",
                          "data.imsize=96" /* the last one wins */};
    CHECK_STATUS(graf_train_config_load(repo_file("configs/graf/carla.yaml"), sets, sizeof sets / sizeof *sets, &c,
                                        err, sizeof err),
                 GRAF_SUCCESS);
    CHECK(c.imsize == 96 && c.fov == 45 && c.generator.near == 7.5);
    CHECK(c.n_milestones == 3 && c.milestones[0] == 100 && c.milestones[1] == 200 && c.milestones[2] == 300);
    CHECK(c.center_crop == 108 && c.random_flip == 1); /* follow data.type, as GRAF's get_data */
    CHECK(c.generator.depth == 4 && c.generator.skip == -1 && c.generator.width == 65 && c.generator.width_views == 32);
    CHECK(c.seed == UINT64_MAX);
    CHECK(strcmp(c.datadir, "/data/with \"quotes\" and \\ back: slash # not a comment") == 0);

    const char *crop_given[] = {"data.crop=0", "data.flip=false", "data.type=celebA"};
    CHECK_STATUS(graf_train_config_load(NULL, crop_given, 3, &c, err, sizeof err), GRAF_SUCCESS);
    CHECK(c.center_crop == 0 && c.random_flip == 0);

    const char *step_lr[] = {"training.lr_anneal_every=1000"}; /* GRAF: an integer means StepLR(1000) */
    CHECK_STATUS(graf_train_config_load(NULL, step_lr, 1, &c, err, sizeof err), GRAF_SUCCESS);
    CHECK(c.n_milestones == GRAF_MULTISTEP_MAX_MILESTONES && c.milestones[0] == 1000 && c.milestones[1] == 2000 &&
          c.milestones[GRAF_MULTISTEP_MAX_MILESTONES - 1] == 1000 * GRAF_MULTISTEP_MAX_MILESTONES);
    const char *no_anneal[] = {"training.lr_anneal_every="};
    CHECK_STATUS(graf_train_config_load(NULL, no_anneal, 1, &c, err, sizeof err), GRAF_SUCCESS);
    CHECK(c.n_milestones == 0);

    const char *no_reg[] = {"training.reg_type=none", "training.reg_param=5"};
    CHECK_STATUS(graf_train_config_load(NULL, no_reg, 2, &c, err, sizeof err), GRAF_SUCCESS);
    CHECK(c.reg_param == 0);
    const char *ours[] = {"training.r1_method=finite_difference", "training.r1_normalisation=per_image",
                          "nerf.lindisp=true", "nerf.chunk_rays=256", "nerf.stable_compositing=on",
                          "training.equalize_lr=True", "training.nworkers=0", "expname="};
    CHECK_STATUS(graf_train_config_load(NULL, ours, 8, &c, err, sizeof err), GRAF_SUCCESS);
    CHECK(c.r1_method == GRAF_R1_FINITE_DIFFERENCE && c.r1_normalisation == GRAF_R1_PER_IMAGE);
    CHECK(c.generator.lindisp == 1 && c.generator.chunk_rays == 256 && c.generator.stable_compositing == 1);
    CHECK(c.expname[0] == '\0');

    /* GAN_stability's inherit_from: the parent first, then the file */
    char text[4096];
    snprintf(text, sizeof text, "inherit_from: %s\ndata:\n  imsize: 128\n", repo_file("configs/graf/celebA.yaml"));
    CHECK_STATUS(load_text(text, &c), GRAF_SUCCESS);
    CHECK(c.imsize == 128 && c.fov == 10 && c.center_crop == 108 && strcmp(c.expname, "celebA_64") == 0);
}

/* to_json → every pair as an override onto nothing → the same JSON. */
static void round_trip(const char *what, const graf_train_config *c)
{
    char *json = graf_train_config_to_json(c);
    CHECK(json != NULL);
    if (!json) return;
    cJSON *root = cJSON_Parse(json);
    CHECK(root && cJSON_IsObject(root));
    const char *sets[128];
    char *owned[128];
    size_t n = 0;
    const cJSON *item;
    cJSON_ArrayForEach(item, root)
    {
        CHECK(cJSON_IsString(item) && n < 128);
        if (!cJSON_IsString(item) || n >= 128) break;
        size_t len = strlen(item->string) + strlen(item->valuestring) + 2;
        owned[n] = malloc(len);
        snprintf(owned[n], len, "%s=%s", item->string, item->valuestring);
        sets[n] = owned[n];
        ++n;
    }
    CHECK(n >= 60); /* every key with a value: GRAF's and ours */
    graf_train_config back;
    graf_status st = graf_train_config_load(NULL, sets, n, &back, err, sizeof err);
    if (st) fprintf(stderr, "%s: reloading its JSON: %s\n", what, err);
    CHECK_STATUS(st, GRAF_SUCCESS);
    char *again = st ? NULL : graf_train_config_to_json(&back);
    if (again && strcmp(json, again)) fprintf(stderr, "%s: JSON changed:\n%s\n%s\n", what, json, again);
    CHECK(again && strcmp(json, again) == 0);
    if (!st) {
        CHECK(back.imsize == c->imsize && back.fov == c->fov && back.poses.rmin == c->poses.rmin &&
              back.poses.rmax == c->poses.rmax && back.poses.vmax == c->poses.vmax);
        CHECK(back.generator.radius_max == c->generator.radius_max && back.center_crop == c->center_crop &&
              back.random_flip == c->random_flip && back.generator.skip == c->generator.skip);
        CHECK(back.n_milestones == c->n_milestones && back.seed == c->seed && back.patch == c->patch);
        CHECK(strcmp(back.datadir, c->datadir) == 0 && strcmp(back.expname, c->expname) == 0);
    }
    const cJSON *imsize = cJSON_GetObjectItemCaseSensitive(root, "data.imsize");
    char want[32];
    snprintf(want, sizeof want, "%u", c->imsize);
    CHECK(cJSON_IsString(imsize) && strcmp(imsize->valuestring, want) == 0);
    CHECK(cJSON_GetObjectItemCaseSensitive(root, "training.nworkers") == NULL); /* ignored keys hold nothing */
    for (size_t i = 0; i < n; ++i) free(owned[i]);
    free(again);
    cJSON_Delete(root);
    free(json);
}

static void test_json(void)
{
    const char *files[] = {"configs/graf/default.yaml", "configs/graf/carla.yaml", "configs/graf/celebA.yaml",
                           "configs/graf/celebAHQ.yaml", "configs/graf/cats.yaml", "configs/graf/cub.yaml",
                           "configs/graf/debug.yaml", "configs/chairs_small.yaml", "configs/chairs_tiny.yaml"};
    for (size_t i = 0; i < sizeof files / sizeof *files; ++i) {
        graf_train_config c = load(files[i]);
        round_trip(files[i], &c);
    }
    graf_train_config c;
    const char *odd[] = {"training.seed=18446744073709551615", "training.lr_g=0.1", "data.umax=0.19444444444444445",
                         "training.lr_anneal_every=7", "training.reg_type=none", "data.crop=0", "data.flip=true"};
    CHECK_STATUS(graf_train_config_load(NULL, odd, 7, &c, err, sizeof err), GRAF_SUCCESS);
    round_trip("odd values", &c);
    CHECK(graf_train_config_to_json(NULL) == NULL);
}

int main(void)
{
    test_graf_files();
    test_chairs_files();
    test_unknown_keys();
    test_bad_values();
    test_consistency();
    test_overrides();
    test_json();
    return check_report("test_train_config");
}
