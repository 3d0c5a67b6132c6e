/* graf-cl train — GRAF's training loop over an image folder (graf_cl/trainer.h).
 *
 *   graf-cl train CONFIG.yaml [--out DIR] [--data DIR] [--iterations N] [--minutes M]
 *                 [--resume] [--trace DIR] [--set key=value]… [--profile]
 *
 * --iterations N stops when the iteration counter reaches N (so a resumed
 * run stops at the same total); --minutes M after M minutes of training.
 * DIR (default training.outdir/expname) receives model.safetensors (every
 * training.save_every seconds, at the end, on Ctrl-C), model_%08d backups
 * every backup_every iterations, log.jsonl (one JSON object per logged
 * iteration) and the test grid every sample_every iterations. --resume
 * continues from DIR/model.safetensors. --profile drains the queue between
 * the phases of each step and logs their times ("phases" in log.jsonl). Exit: 0 done, 1 training stopped
 * on an error (the last checkpoint is intact), 2 bad arguments or input.
 *
 * Started by mpirun (docs/mpi.md), each process trains its share of the
 * global batch on its own OpenCL device (GRAF_CL_DEVICE may list one per
 * local rank, comma-separated) and the gradients are summed over MPI
 * (train_parallel.h); rank 0 alone writes checkpoints, the log and the
 * grids (--save-all-ranks: every rank r > 0 also writes model.rank<r>.safetensors
 * at the end, to check that the processes hold the same model). */
#include "commands.h"
#include "graf_cl.h"
#include "sample_images.h"
#include "train_parallel.h"

#include <errno.h>
#include <math.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#define MAX_SETS 256

typedef struct train_args {
    const char *config, *out, *data, *trace;
    const char *sets[MAX_SETS];
    size_t n_sets;
    long long iterations; /* -1: no limit */
    double minutes;       /* < 0: no limit */
    int resume, profile, save_all_ranks;
} train_args;

static volatile sig_atomic_t g_stop;
static void on_signal(int sig)
{
    (void)sig;
    g_stop = 1;
}

static int fail(int code, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int fail(int code, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "graf-cl train: ");
    vfprintf(stderr, fmt, ap);
    fputc('\n', stderr);
    va_end(ap);
    return code;
}

static int usage(void)
{
    fprintf(stderr, "usage: graf-cl train CONFIG.yaml [--out DIR] [--data DIR] [--iterations N] [--minutes M]\n"
                    "                     [--resume] [--trace DIR] [--set key=value]... [--profile]\n"
                    "                     [--save-all-ranks]   (under mpirun: docs/mpi.md)\n");
    return 2;
}

static double now_seconds(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int parse_args(int argc, char **argv, train_args *a)
{
    memset(a, 0, sizeof *a);
    a->iterations = -1;
    a->minutes = -1;
    for (int i = 1; i < argc; ++i) {
        const char *f = argv[i];
        int has_value = i + 1 < argc;
        if (!strcmp(f, "--resume")) {
            a->resume = 1;
        } else if (!strcmp(f, "--profile")) {
            a->profile = 1;
        } else if (!strcmp(f, "--save-all-ranks")) {
            a->save_all_ranks = 1;
        } else if (!strcmp(f, "--out") || !strcmp(f, "--data") || !strcmp(f, "--trace") || !strcmp(f, "--set") ||
                   !strcmp(f, "--iterations") || !strcmp(f, "--minutes")) {
            if (!has_value) return fail(2, "%s needs a value", f);
            const char *v = argv[++i];
            char *end;
            if (!strcmp(f, "--out")) a->out = v;
            else if (!strcmp(f, "--data")) a->data = v;
            else if (!strcmp(f, "--trace")) a->trace = v;
            else if (!strcmp(f, "--set")) {
                if (a->n_sets == MAX_SETS) return fail(2, "more than %d --set options", MAX_SETS);
                a->sets[a->n_sets++] = v;
            } else if (!strcmp(f, "--iterations")) {
                errno = 0;
                a->iterations = strtoll(v, &end, 10);
                if (errno || *end || end == v || a->iterations < 0)
                    return fail(2, "--iterations: '%s' is not a count >= 0", v);
            } else {
                a->minutes = strtod(v, &end);
                if (*end || end == v || !(a->minutes >= 0) || !isfinite(a->minutes))
                    return fail(2, "--minutes: '%s' is not a finite number >= 0", v);
            }
        } else if (f[0] == '-') {
            fail(2, "unknown option '%s'", f);
            return usage();
        } else if (!a->config) {
            a->config = f;
        } else {
            return fail(2, "unexpected argument '%s' (one CONFIG.yaml)", f);
        }
    }
    if (!a->config) return usage();
    return 0;
}

/* mkdir -p */
static int make_dirs(const char *path, char *err, size_t err_len)
{
    char buf[GRAF_TRAIN_PATH_MAX];
    if (snprintf(buf, sizeof buf, "%s", path) >= (int)sizeof buf) {
        snprintf(err, err_len, "%s: path too long", path);
        return -1;
    }
    for (char *p = buf + 1;; ++p) {
        if (*p == '/' || !*p) {
            char c = *p;
            *p = 0;
            if (mkdir(buf, 0777) && errno != EEXIST) {
                snprintf(err, err_len, "%.900s: cannot create folder (%s)", buf, strerror(errno));
                return -1;
            }
            *p = c;
            if (!c) break;
        }
    }
    struct stat s;
    if (stat(path, &s) || !S_ISDIR(s.st_mode)) {
        snprintf(err, err_len, "%s: not a folder", path);
        return -1;
    }
    return 0;
}

static int file_exists(const char *path)
{
    struct stat s;
    return stat(path, &s) == 0 && S_ISREG(s.st_mode);
}

/* One line of log.jsonl; the keys are docs/training.md's "Log". */
static void log_line(FILE *log, const graf_train_stats *s, double it_per_s, double elapsed, int profile,
                     const train_parallel *par)
{
    fprintf(log,
            "{\"iteration\": %lld, \"loss_d_real\": %.9g, \"loss_d_fake\": %.9g, \"loss_r1\": %.9g, "
            "\"loss_g\": %.9g, \"lr_g\": %.9g, \"lr_d\": %.9g, \"min_scale\": %.9g, \"noise_std\": %.9g, "
            "\"noise_std_d\": %.9g, \"it_per_s\": %.6g, \"seconds\": %.3f, \"step_seconds\": %.6g",
            (long long)s->iteration, s->loss_d_real, s->loss_d_fake, s->loss_r1, s->loss_g, s->lr_g, s->lr_d,
            s->min_scale, s->noise_std_g, s->noise_std_d, it_per_s, elapsed, s->seconds);
    if (par->active)
        fprintf(log, ", \"ranks\": %d, \"allreduce_seconds\": %.6g, \"mpi_seconds\": %.6g", par->size,
                s->allreduce_seconds, par->mpi_seconds);
    if (par->split_wait) fprintf(log, ", \"mpi_wait_seconds\": %.6g", par->wait_seconds);
    if (profile) {
        fprintf(log, ", \"phases\": {");
        for (int p = 0; p < GRAF_TRAIN_PHASES; ++p)
            fprintf(log, "%s\"%s\": %.6g", p ? ", " : "", graf_train_phase_name(p), s->phase_seconds[p]);
        fputc('}', log);
    }
    fputs("}\n", log);
    fflush(log);
}

static void progress(const graf_train_stats *s, double it_per_s, long long target, double remaining_s, int tty)
{
    char eta[32] = "";
    if (remaining_s >= 0 && isfinite(remaining_s))
        snprintf(eta, sizeof eta, " ETA %dm%02ds", (int)(remaining_s / 60), (int)fmod(remaining_s, 60));
    char tgt[32] = "";
    if (target >= 0) snprintf(tgt, sizeof tgt, "/%lld", target);
    fprintf(stderr, "%sit %lld%s  %.2f it/s  D %.4f+%.4f  R1 %.4f  G %.4f  scale %.3f  noise %.4f%s%s",
            tty ? "\r" : "", (long long)s->iteration + 1, tgt, it_per_s, s->loss_d_real, s->loss_d_fake, s->loss_r1,
            s->loss_g, s->min_scale, s->noise_std_g, eta, tty ? "\033[K" : "\n");
    fflush(stderr);
}

/* state_%06d / draws_%06d for iteration i of the trace (docs/trace.md). */
static int trace_state(graf_trainer *t, const char *dir, long long i, char *err, size_t err_len)
{
    char path[GRAF_TRAIN_PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/state_%06lld.safetensors", dir, i);
    return graf_trainer_save(t, path, err, err_len) ? -1 : 0;
}

static int trace_draws(graf_safetensors_writer *w, const char *dir, long long i, char *err, size_t err_len)
{
    char path[GRAF_TRAIN_PATH_MAX + 32];
    snprintf(path, sizeof path, "%s/draws_%06lld.safetensors", dir, i);
    return graf_safetensors_writer_save(w, path, err, err_len) ? -1 : 0;
}

/* GRAF's test grid of the EMA generator: DIR/samples/grid_%08d_{rgb,depth}.png,
 * the same codes and poses at every iteration (sample_images.h). */
static int write_test_grid(graf_context *ctx, graf_trainer *t, const graf_train_config *cfg, const char *out,
                           long long it, char *err, size_t err_len)
{
    char dir[GRAF_TRAIN_PATH_MAX + 16], rgb[GRAF_TRAIN_PATH_MAX + 64], depth[GRAF_TRAIN_PATH_MAX + 64];
    snprintf(dir, sizeof dir, "%s/samples", out);
    if (make_dirs(dir, err, err_len)) return -1;
    snprintf(rgb, sizeof rgb, "%s/grid_%08lld_rgb.png", dir, it);
    snprintf(depth, sizeof depth, "%s/grid_%08lld_depth.png", dir, it);
    sample_camera cam = sample_camera_from_train_config(cfg);
    return sample_write_grid(ctx, graf_trainer_generator(t, 1), &cam, cfg->imsize, cfg->seed, SAMPLE_GRID_SHAPES,
                             cfg->test_appearance_codes ? cfg->test_appearance_codes : SAMPLE_GRID_APPEARANCES,
                             rgb, depth, err, err_len);
}

typedef struct run_state {
    graf_context *ctx;
    graf_image_folder *data;
    graf_trainer *t;
    FILE *log;
} run_state;

static void run_release(run_state *r)
{
    if (r->log) fclose(r->log);
    graf_trainer_release(r->t);
    graf_image_folder_release(r->data);
    graf_context_release(r->ctx);
}

/* This process's OpenCL device selector: entry local_rank mod n of a
 * comma-separated GRAF_CL_DEVICE (one device per process of a machine);
 * NULL when it is unset (the library's default device). */
static const char *device_selector(int local_rank, char *buf, size_t len)
{
    const char *list = getenv("GRAF_CL_DEVICE");
    if (!list) return NULL;
    size_t n = 1;
    for (const char *c = list; *c; ++c) n += *c == ',';
    size_t pick = (size_t)local_rank % n;
    const char *start = list;
    for (size_t k = 0; k < pick; ++k) start = strchr(start, ',') + 1;
    const char *end = strchr(start, ',');
    snprintf(buf, len, "%.*s", (int)(end ? (size_t)(end - start) : strlen(start)), start);
    return buf;
}

static int train_loop(train_args *a, graf_train_config *cfg, train_parallel *par);

int cmd_train(int argc, char **argv)
{
    train_args a;
    int rc = parse_args(argc, argv, &a);
    if (rc) return rc;
    char err[1024] = "";
    graf_train_config cfg;
    if (graf_train_config_load(a.config, a.sets, a.n_sets, &cfg, err, sizeof err)) return fail(2, "%s", err);
    if (a.data) snprintf(cfg.datadir, sizeof cfg.datadir, "%s", a.data);
    train_parallel par;
    if (train_parallel_start(&par, &argc, &argv, err, sizeof err)) return fail(2, "%s", err);
    /* Any failure of one process ends them all (train_parallel_end). */
    return train_parallel_end(&par, train_loop(&a, &cfg, &par));
}

static int train_loop(train_args *args, graf_train_config *cfgp, train_parallel *par)
{
    train_args a = *args;
    graf_train_config cfg = *cfgp;
    char err[1024] = "";
    int rc;
    const int lead = par->rank == 0; /* writes checkpoints, the log, grids, progress */
    if (par->size > 1 && a.trace)
        return fail(2, "--trace records one process's draws; run it without mpirun (the draws are the same)");

    char out[GRAF_TRAIN_PATH_MAX];
    int n_out = a.out ? snprintf(out, sizeof out, "%s", a.out)
                      : snprintf(out, sizeof out, "%s/%s", cfg.outdir, cfg.expname[0] ? cfg.expname : "graf");
    if (n_out < 0 || (size_t)n_out >= sizeof out - 64) return fail(2, "the output folder's path is too long");
    if (make_dirs(out, err, sizeof err)) return fail(2, "%s", err);
    if (a.trace && make_dirs(a.trace, err, sizeof err)) return fail(2, "%s", err);
    char model[GRAF_TRAIN_PATH_MAX + 32], logpath[GRAF_TRAIN_PATH_MAX + 32];
    snprintf(model, sizeof model, "%s/model.safetensors", out);
    snprintf(logpath, sizeof logpath, "%s/log.jsonl", out);
    if (a.resume && !file_exists(model)) return fail(2, "--resume: %s does not exist", model);

    run_state r = {0};
    char selector_buf[256];
    const char *selector = device_selector(par->local_rank, selector_buf, sizeof selector_buf);
    if (graf_context_create_default(selector, &r.ctx))
        return fail(2, "no OpenCL device%s%s (%s)", selector ? " matches " : "", selector ? selector : "",
                    "graf-cl devices lists them");
    graf_image_folder_options dopt = graf_image_folder_options_default();
    dopt.path = cfg.datadir;
    dopt.imsize = cfg.imsize;
    dopt.center_crop = cfg.center_crop;
    if (graf_image_folder_open(r.ctx, &dopt, &r.data, err, sizeof err)) {
        run_release(&r);
        return fail(2, "%s", err);
    }
    if (graf_trainer_create(r.ctx, &cfg, r.data, &r.t, err, sizeof err)) {
        run_release(&r);
        return fail(2, "%s", err);
    }
    if (par->active) {
        size_t first, local;
        if (graf_trainer_shard_of(cfg.batch_size, par->rank, par->size, &first, &local, err, sizeof err) ||
            graf_trainer_set_shard(r.t, first, local, err, sizeof err)) {
            run_release(&r);
            return fail(2, "%s", err);
        }
        graf_trainer_set_allreduce(r.t, train_parallel_allreduce, par);
        if (lead)
            fprintf(stderr, "graf-cl train: %d processes, %zu of the batch of %u images each (rank 0)\n", par->size,
                    local, cfg.batch_size);
    }
    if (a.resume) {
        graf_safetensors *st;
        int bad = graf_safetensors_load(model, &st, err, sizeof err) != GRAF_SUCCESS;
        if (!bad) {
            bad = graf_trainer_load(r.t, st, err, sizeof err) != GRAF_SUCCESS;
            graf_safetensors_free(st);
        }
        if (bad) {
            run_release(&r);
            return fail(2, "--resume %s: %s", model, err);
        }
    } else if (graf_trainer_init(r.t, err, sizeof err)) {
        run_release(&r);
        return fail(1, "%s", err);
    }
    if (lead) {
        r.log = fopen(logpath, a.resume ? "a" : "w");
        if (!r.log) {
            run_release(&r);
            return fail(2, "%s: cannot open for writing (%s)", logpath, strerror(errno));
        }
    }
    if (a.trace && trace_state(r.t, a.trace, graf_trainer_iteration(r.t), err, sizeof err)) {
        run_release(&r);
        return fail(1, "%s", err);
    }

    graf_trainer_set_profiling(r.t, a.profile);
    signal(SIGINT, on_signal);
    signal(SIGTERM, on_signal);
    const int tty = isatty(STDERR_FILENO);
    const double start = now_seconds();
    double last_save = start, ema_rate = 0;
    const long long first = graf_trainer_iteration(r.t);
    rc = 0;
    for (;;) {
        long long it = graf_trainer_iteration(r.t);
        if (a.iterations >= 0 && it >= a.iterations) break;
        int stop = g_stop || (a.minutes >= 0 && now_seconds() - start >= a.minutes * 60.0);
        /* Every process stops at the same iteration (a signal or the clock
         * may reach them at different moments). */
        if (train_parallel_any(par, stop)) break;
        graf_safetensors_writer *draws = NULL;
        if (a.trace && graf_safetensors_writer_new(&draws)) {
            rc = fail(1, "out of memory");
            break;
        }
        graf_train_stats s;
        par->mpi_seconds = par->wait_seconds = 0;
        graf_status st = graf_trainer_step(r.t, draws, &s, err, sizeof err);
        if (!st && draws && (trace_draws(draws, a.trace, it + 1, err, sizeof err) ||
                             trace_state(r.t, a.trace, it + 1, err, sizeof err)))
            st = GRAF_ERROR_IO;
        graf_safetensors_writer_free(draws);
        if (st) {
            if (tty) fputc('\n', stderr);
            if (par->size > 1) rc = fail(1, "rank %d: %s (the last checkpoint, if any, is untouched)", par->rank, err);
            else if (file_exists(model)) rc = fail(1, "%s (the last checkpoint, %s, is untouched)", err, model);
            else rc = fail(1, "%s (no checkpoint was written)", err);
            break;
        }
        if (!lead) continue;
        double rate = 1.0 / (s.seconds > 0 ? s.seconds : 1e-9);
        ema_rate = ema_rate ? 0.9 * ema_rate + 0.1 * rate : rate;
        double elapsed = now_seconds() - start;
        long long done = it + 1;
        if (cfg.print_every <= 1 || done % cfg.print_every == 0 || it == first) {
            log_line(r.log, &s, ema_rate, elapsed, a.profile, par);
            double remaining = -1;
            if (a.iterations >= 0) remaining = (double)(a.iterations - done) / ema_rate;
            if (a.minutes >= 0) {
                double left = a.minutes * 60.0 - elapsed;
                remaining = remaining < 0 || left < remaining ? left : remaining;
            }
            progress(&s, ema_rate, a.iterations, remaining, tty);
        }
        if (cfg.backup_every > 0 && done % cfg.backup_every == 0) {
            char backup[GRAF_TRAIN_PATH_MAX + 64];
            snprintf(backup, sizeof backup, "%s/model_%08lld.safetensors", out, done);
            if (graf_trainer_save(r.t, backup, err, sizeof err)) {
                rc = fail(1, "%s", err);
                break;
            }
        }
        if (cfg.sample_every > 0 && (done % cfg.sample_every == 0 || (done < cfg.sample_every && done % 100 == 0))) {
            if (write_test_grid(r.ctx, r.t, &cfg, out, done, err, sizeof err)) {
                rc = fail(1, "%s", err);
                break;
            }
        }
        if (now_seconds() - last_save >= cfg.save_every) {
            if (graf_trainer_save(r.t, model, err, sizeof err)) {
                rc = fail(1, "%s", err);
                break;
            }
            last_save = now_seconds();
        }
    }
    if (tty && lead) fputc('\n', stderr);
    if (rc == 0 && lead) {
        if (graf_trainer_save(r.t, model, err, sizeof err)) rc = fail(1, "%s", err);
        else if (cfg.sample_every > 0 && write_test_grid(r.ctx, r.t, &cfg, out, graf_trainer_iteration(r.t), err, sizeof err))
            rc = fail(1, "%s", err);
        else
            fprintf(stderr, "graf-cl train: %lld iterations; %s%s\n", (long long)graf_trainer_iteration(r.t), model,
                    g_stop ? " (interrupted)" : "");
    } else if (rc == 0 && a.save_all_ranks) {
        char mine[GRAF_TRAIN_PATH_MAX + 64];
        snprintf(mine, sizeof mine, "%s/model.rank%d.safetensors", out, par->rank);
        if (graf_trainer_save(r.t, mine, err, sizeof err)) rc = fail(1, "%s", err);
    }
    run_release(&r);
    return rc;
}
