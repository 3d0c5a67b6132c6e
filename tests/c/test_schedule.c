/* test_schedule.c — MultiStepLR and ReduceLROnPlateau (host only, no device).
 *
 * With no arguments: fixed sequences against values derived by hand below,
 * save/restore, and bad arguments → named status.
 * With arguments it prints a schedule's learning rates, for the C-vs-Python
 * parity test in tests/test_schedule.py:
 *   test_schedule multistep BASE_LR GAMMA M1,M2,...|- STEPS
 *     → STEPS+1 lines "lr closed_form_lr" for epochs 0..STEPS
 *   test_schedule plateau LR MODE FACTOR PATIENCE THRESHOLD TMODE COOLDOWN MIN_LR EPS METRIC...
 *     → one line per metric "lr reduced num_bad_epochs cooldown_counter best"
 *   test_schedule batch < lines   (each line one of the above, without the
 *     program name; each answer ends with a line "end")
 * Numbers are printed with %.17g (round-trip exact). Rejected arguments
 * print "error STATUS_NAME" and exit 3. */
#include "check.h"

#include <math.h>
#include <string.h>

/* -------------------------------------------------------------- log capture */

static char last_message[1024];

static void capture(int level, const char *message, void *user)
{
    (void)level;
    (void)user;
    snprintf(last_message, sizeof last_message, "%s", message);
}

/* The call returned `want` and its message names `word`. */
#define CHECK_FAILS(expr, want, word)                                                          \
    do {                                                                                       \
        last_message[0] = 0;                                                                   \
        CHECK_STATUS(expr, want);                                                              \
        if (!strstr(last_message, word)) {                                                     \
            fprintf(stderr, "%s:%d: message '%s' does not name '%s'\n", __FILE__, __LINE__,     \
                    last_message, word);                                                       \
            check_failures++;                                                                  \
        }                                                                                      \
    } while (0)

/* ---------------------------------------------------------------- MultiStepLR */

static void test_multistep_graf(void)
{
    /* GRAF (graf.md §5): lr_g 5e-4, lr_d 1e-4, milestones 50k/100k/200k, gamma 0.5.
     * Halving is exact in binary floating point (no subnormals here), so the
     * expected values are the decimal constants themselves: 5e-4·0.5 is the
     * double nearest 2.5e-4, and so on. */
    const int64_t ms[] = {50000, 100000, 200000};
    const double base[2] = {5e-4, 1e-4};
    const double want[2][4] = {{5e-4, 2.5e-4, 1.25e-4, 6.25e-5}, {1e-4, 5e-5, 2.5e-5, 1.25e-5}};
    for (int g = 0; g < 2; ++g) {
        graf_multistep_lr s;
        CHECK_STATUS(graf_multistep_lr_init(NULL, &s, base[g], ms, 3, 0.5), GRAF_SUCCESS);
        CHECK(s.lr == want[g][0] && s.last_epoch == 0);
        for (int64_t it = 1; it <= 200001; ++it) {
            CHECK_STATUS(graf_multistep_lr_step(NULL, &s), GRAF_SUCCESS);
            int k = (it >= 50000) + (it >= 100000) + (it >= 200000);
            if (s.lr != want[g][k]) {
                fprintf(stderr, "multistep graf: it %lld lr %.17g, want %.17g\n", (long long)it, s.lr,
                        want[g][k]);
                check_failures++;
                break;
            }
        }
        CHECK(s.last_epoch == 200001);
        /* Closed form at any iteration, including before 0 and far beyond. */
        CHECK(graf_multistep_lr_at(&s, -5) == want[g][0]);
        CHECK(graf_multistep_lr_at(&s, 49999) == want[g][0]);
        CHECK(graf_multistep_lr_at(&s, 50000) == want[g][1]);
        CHECK(graf_multistep_lr_at(&s, 100000) == want[g][2]);
        CHECK(graf_multistep_lr_at(&s, 199999) == want[g][2]);
        CHECK(graf_multistep_lr_at(&s, 200000) == want[g][3]);
        CHECK(graf_multistep_lr_at(&s, 1000000000) == want[g][3]);
    }
}

static void test_multistep_chainable_and_repeats(void)
{
    /* gamma 0.3, milestones 1, 2, 3: torch's step() multiplies the current
     * lr (0.3 → 0.09 → 0.09·0.3 = 0.027 after rounding), while the closed
     * form is 0.3³ by pow = 0.026999999999999996: they differ in the last
     * bit at epoch 3, and step() must be the chainable one. */
    const int64_t ms[] = {1, 2, 3};
    graf_multistep_lr s;
    CHECK_STATUS(graf_multistep_lr_init(NULL, &s, 1.0, ms, 3, 0.3), GRAF_SUCCESS);
    double lr = 1.0;
    for (int e = 1; e <= 4; ++e) {
        graf_multistep_lr_step(NULL, &s);
        if (e <= 3) lr = lr * 0.3;
        CHECK(s.lr == lr);
    }
    CHECK(s.lr == 0.027);
    CHECK(graf_multistep_lr_at(&s, 3) == 0.026999999999999996);

    /* A repeated milestone decays by gamma^count at once (torch's Counter):
     * {0, 3, 3}, gamma 0.1: init applies milestone 0 → 0.1; epoch 3 →
     * 0.1 · 0.1² = 0.1 · 0.010000000000000002 = 0.0010000000000000002. */
    const int64_t rep[] = {0, 3, 3};
    CHECK_STATUS(graf_multistep_lr_init(NULL, &s, 1.0, rep, 3, 0.1), GRAF_SUCCESS);
    CHECK(s.lr == 0.1);
    graf_multistep_lr_step(NULL, &s);
    graf_multistep_lr_step(NULL, &s);
    CHECK(s.lr == 0.1);
    graf_multistep_lr_step(NULL, &s);
    CHECK(s.lr == 0.0010000000000000002);
    CHECK(graf_multistep_lr_at(&s, 2) == 0.1 && graf_multistep_lr_at(&s, 3) == pow(0.1, 3));

    /* No milestones: constant. */
    CHECK_STATUS(graf_multistep_lr_init(NULL, &s, 0.25, NULL, 0, 0.5), GRAF_SUCCESS);
    for (int e = 0; e < 5; ++e) graf_multistep_lr_step(NULL, &s);
    CHECK(s.lr == 0.25 && graf_multistep_lr_at(&s, 99) == 0.25);
}

static void test_multistep_save_restore(void)
{
    const int64_t ms[] = {2, 4, 7};
    graf_multistep_lr a, saved;
    CHECK_STATUS(graf_multistep_lr_init(NULL, &a, 0.7, ms, 3, 0.3), GRAF_SUCCESS);
    for (int e = 0; e < 3; ++e) graf_multistep_lr_step(NULL, &a);
    memcpy(&saved, &a, sizeof a); /* what a checkpoint writes */
    graf_multistep_lr b;
    memcpy(&b, &saved, sizeof b); /* ... and reads back */
    CHECK_STATUS(graf_multistep_lr_validate(NULL, &b), GRAF_SUCCESS);
    for (int e = 0; e < 6; ++e) {
        graf_multistep_lr_step(NULL, &a);
        graf_multistep_lr_step(NULL, &b);
        CHECK(a.lr == b.lr && a.last_epoch == b.last_epoch);
    }
    /* A corrupted state is caught. */
    b = saved;
    b.milestones[1] = 1;
    CHECK_FAILS(graf_multistep_lr_validate(NULL, &b), GRAF_ERROR_INVALID_ARGUMENT, "sorted");
    b = saved;
    b.n_milestones = GRAF_MULTISTEP_MAX_MILESTONES + 1;
    CHECK_FAILS(graf_multistep_lr_validate(NULL, &b), GRAF_ERROR_INVALID_ARGUMENT, "milestones");
    b = saved;
    b.lr = NAN;
    CHECK_FAILS(graf_multistep_lr_validate(NULL, &b), GRAF_ERROR_INVALID_ARGUMENT, "lr");
    b = saved;
    b.last_epoch = -1;
    CHECK_FAILS(graf_multistep_lr_validate(NULL, &b), GRAF_ERROR_INVALID_ARGUMENT, "last_epoch");
}

static void test_multistep_bad_arguments(void)
{
    graf_multistep_lr s;
    const int64_t ok[] = {1, 5}, unsorted[] = {5, 1}, negative[] = {-1, 3};
    int64_t many[GRAF_MULTISTEP_MAX_MILESTONES + 1];
    for (int i = 0; i <= GRAF_MULTISTEP_MAX_MILESTONES; ++i) many[i] = i;
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, ok, 2, 0.0), GRAF_ERROR_INVALID_ARGUMENT, "gamma");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, ok, 2, -0.5), GRAF_ERROR_INVALID_ARGUMENT, "gamma");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, ok, 2, NAN), GRAF_ERROR_INVALID_ARGUMENT, "gamma");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, ok, 2, INFINITY), GRAF_ERROR_INVALID_ARGUMENT,
                "gamma");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, unsorted, 2, 0.5), GRAF_ERROR_INVALID_ARGUMENT,
                "sorted");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, negative, 2, 0.5), GRAF_ERROR_INVALID_ARGUMENT,
                "negative");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, many, GRAF_MULTISTEP_MAX_MILESTONES + 1, 0.5),
                GRAF_ERROR_INVALID_ARGUMENT, "milestones");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, -1.0, ok, 2, 0.5), GRAF_ERROR_INVALID_ARGUMENT, "base_lr");
    CHECK_FAILS(graf_multistep_lr_init(NULL, &s, 1.0, NULL, 2, 0.5), GRAF_ERROR_NULL_HANDLE, "milestones");
    CHECK_FAILS(graf_multistep_lr_init(NULL, NULL, 1.0, ok, 2, 0.5), GRAF_ERROR_NULL_HANDLE, "s");
    CHECK_FAILS(graf_multistep_lr_step(NULL, NULL), GRAF_ERROR_NULL_HANDLE, "s");
    CHECK(isnan(graf_multistep_lr_at(NULL, 0)));
    /* Duplicates are allowed (sorted, not strictly). */
    const int64_t dup[] = {3, 3};
    CHECK_STATUS(graf_multistep_lr_init(NULL, &s, 1.0, dup, 2, 0.5), GRAF_SUCCESS);
}

/* ---------------------------------------------------------- ReduceLROnPlateau */

typedef struct plateau_expect {
    double metric, lr;
    int reduced;
    int64_t bad, cooldown;
} plateau_expect;

static void run_plateau(const char *name, graf_plateau_lr *s, const plateau_expect *e, int n)
{
    for (int i = 0; i < n; ++i) {
        int reduced = -1;
        CHECK_STATUS(graf_plateau_lr_step(NULL, s, e[i].metric, &reduced), GRAF_SUCCESS);
        if (s->lr != e[i].lr || reduced != e[i].reduced || s->num_bad_epochs != e[i].bad ||
            s->cooldown_counter != e[i].cooldown) {
            fprintf(stderr,
                    "%s epoch %d (metric %g): lr %.17g reduced %d bad %lld cooldown %lld; want "
                    "%.17g %d %lld %lld\n",
                    name, i + 1, e[i].metric, s->lr, reduced, (long long)s->num_bad_epochs,
                    (long long)s->cooldown_counter, e[i].lr, e[i].reduced, (long long)e[i].bad,
                    (long long)e[i].cooldown);
            check_failures++;
        }
        CHECK(s->last_epoch == i + 1);
    }
}

static void test_plateau_min_rel(void)
{
    /* min, factor 0.5, patience 2, threshold 0.1 rel, cooldown 1, min_lr 0.1,
     * eps 1e-8, lr 1. "Better" means m < best·0.9. By hand:
     *  1: 10 < inf → best 10            |  2–3: 9.5, 9.2 ≥ 9 → bad 1, 2
     *  4: 9.1 → bad 3 > 2 → lr 0.5, cooldown 1, bad 0
     *  5: 8 < 9 → best 8, bad 0; cooldown 1 → 0
     *  6–8: 8 ≥ 7.2 → bad 1, 2, 3 → lr 0.25, cooldown 1
     *  9: bad 1, then cooldown → 0, bad 0 | 10–12: bad 1, 2, 3 → lr 0.125
     *  13: cooldown | 14–16: → max(0.0625, 0.1) = 0.1 (0.125 − 0.1 > eps)
     *  17: cooldown | 18–20: → max(0.05, 0.1) = 0.1: lr − new = 0 ≤ eps, so
     *  no change (reduced 0), yet cooldown restarts and bad resets. */
    graf_plateau_params p = graf_plateau_params_default();
    p.factor = 0.5;
    p.patience = 2;
    p.threshold = 0.1;
    p.cooldown = 1;
    p.min_lr = 0.1;
    graf_plateau_lr s;
    CHECK_STATUS(graf_plateau_lr_init(NULL, &s, 1.0, &p), GRAF_SUCCESS);
    CHECK(s.best == INFINITY && s.lr == 1.0);
    const plateau_expect e[] = {
        {10, 1, 0, 0, 0},    {9.5, 1, 0, 1, 0},   {9.2, 1, 0, 2, 0},    {9.1, 0.5, 1, 0, 1},
        {8, 0.5, 0, 0, 0},   {8, 0.5, 0, 1, 0},   {8, 0.5, 0, 2, 0},    {8, 0.25, 1, 0, 1},
        {8, 0.25, 0, 0, 0},  {8, 0.25, 0, 1, 0},  {8, 0.25, 0, 2, 0},   {8, 0.125, 1, 0, 1},
        {8, 0.125, 0, 0, 0}, {8, 0.125, 0, 1, 0}, {8, 0.125, 0, 2, 0},  {8, 0.1, 1, 0, 1},
        {8, 0.1, 0, 0, 0},   {8, 0.1, 0, 1, 0},   {8, 0.1, 0, 2, 0},    {8, 0.1, 0, 0, 1},
    };
    run_plateau("min/rel", &s, e, (int)(sizeof e / sizeof e[0]));
    CHECK(s.best == 8);
}

static void test_plateau_max_abs(void)
{
    /* max, factor 0.1, patience 0, threshold 0.5 abs, cooldown 0, lr 1.
     * "Better" means m > best + 0.5:
     *  1: 1 > −inf → best 1 | 2: 1.4 ≤ 1.5 → bad 1 > 0 → lr 1·0.1 = 0.1
     *  3: 1.6 > 1.5 → best 1.6 | 4: 2.2 > 2.1 → best 2.2
     *  5: NaN is never better → lr 0.1·0.1 = 0.010000000000000002
     *  6: 2.0 ≤ 2.7 → lr 0.010000000000000002·0.1 = 0.0010000000000000002 */
    graf_plateau_params p = graf_plateau_params_default();
    p.mode = GRAF_PLATEAU_MAX;
    p.threshold_mode = GRAF_THRESHOLD_ABS;
    p.threshold = 0.5;
    p.patience = 0;
    graf_plateau_lr s;
    CHECK_STATUS(graf_plateau_lr_init(NULL, &s, 1.0, &p), GRAF_SUCCESS);
    CHECK(s.best == -INFINITY);
    const plateau_expect e[] = {
        {1, 1, 0, 0, 0},   {1.4, 0.1, 1, 0, 0}, {1.6, 0.1, 0, 0, 0},
        {2.2, 0.1, 0, 0, 0}, {NAN, 0.010000000000000002, 1, 0, 0},
        {2.0, 0.0010000000000000002, 1, 0, 0},
    };
    run_plateau("max/abs", &s, e, (int)(sizeof e / sizeof e[0]));
    CHECK(s.best == 2.2);
}

static void test_plateau_eps_and_min_abs(void)
{
    /* min/abs, threshold 1: "better" means m < best − 1. patience 1, factor
     * 0.5, eps 1e-8, lr 3e-8: 1: 5 → best 5 | 2: 4.5 → bad 1 | 3: 4.2 → bad 2
     * > 1 → 1.5e-8 (3e-8 − 1.5e-8 = 1.5e-8 > eps) | 4: 3.9 < 4 → best 3.9
     * | 5, 6: bad 1, 2 → new 7.5e-9, but 1.5e-8 − 7.5e-9 = 7.5e-9 ≤ eps:
     * unchanged. */
    graf_plateau_params p = graf_plateau_params_default();
    p.threshold_mode = GRAF_THRESHOLD_ABS;
    p.threshold = 1.0;
    p.patience = 1;
    p.factor = 0.5;
    graf_plateau_lr s;
    CHECK_STATUS(graf_plateau_lr_init(NULL, &s, 3e-8, &p), GRAF_SUCCESS);
    const plateau_expect e[] = {
        {5, 3e-8, 0, 0, 0},   {4.5, 3e-8, 0, 1, 0},   {4.2, 1.5e-8, 1, 0, 0},
        {3.9, 1.5e-8, 0, 0, 0}, {3.9, 1.5e-8, 0, 1, 0}, {3.9, 1.5e-8, 0, 0, 0},
    };
    run_plateau("min/abs eps", &s, e, (int)(sizeof e / sizeof e[0]));
}

static void test_plateau_save_restore(void)
{
    graf_plateau_params p = graf_plateau_params_default();
    p.patience = 1;
    p.cooldown = 2;
    graf_plateau_lr a, b;
    CHECK_STATUS(graf_plateau_lr_init(NULL, &a, 0.1, &p), GRAF_SUCCESS);
    const double m[] = {3, 3, 3, 2, 2.5, 2.5, 2.5, 2.5, 1, 1, 1, 1, 1};
    for (int i = 0; i < 3; ++i) graf_plateau_lr_step(NULL, &a, m[i], NULL);
    memcpy(&b, &a, sizeof a); /* checkpoint */
    CHECK_STATUS(graf_plateau_lr_validate(NULL, &b), GRAF_SUCCESS);
    for (int i = 3; i < 13; ++i) {
        graf_plateau_lr_step(NULL, &a, m[i], NULL);
        graf_plateau_lr_step(NULL, &b, m[i], NULL);
        CHECK(a.lr == b.lr && a.best == b.best && a.num_bad_epochs == b.num_bad_epochs &&
              a.cooldown_counter == b.cooldown_counter && a.last_epoch == b.last_epoch);
    }
    graf_plateau_lr c = a;
    c.best = NAN;
    CHECK_FAILS(graf_plateau_lr_validate(NULL, &c), GRAF_ERROR_INVALID_ARGUMENT, "best");
    c = a;
    c.num_bad_epochs = -1;
    CHECK_FAILS(graf_plateau_lr_validate(NULL, &c), GRAF_ERROR_INVALID_ARGUMENT, "num_bad_epochs");
    c = a;
    c.cooldown_counter = -2;
    CHECK_FAILS(graf_plateau_lr_validate(NULL, &c), GRAF_ERROR_INVALID_ARGUMENT, "cooldown_counter");
    c = a;
    c.params.factor = 1.0;
    CHECK_FAILS(graf_plateau_lr_validate(NULL, &c), GRAF_ERROR_INVALID_ARGUMENT, "factor");
}

static void test_plateau_bad_arguments(void)
{
    graf_plateau_lr s;
    const graf_plateau_params d = graf_plateau_params_default();
    CHECK(d.mode == GRAF_PLATEAU_MIN && d.factor == 0.1 && d.patience == 10 && d.threshold == 1e-4 &&
          d.threshold_mode == GRAF_THRESHOLD_REL && d.cooldown == 0 && d.min_lr == 0 && d.eps == 1e-8);
    graf_plateau_params p;
#define BAD(field, value, word)                                                                \
    do {                                                                                       \
        p = d;                                                                                 \
        p.field = value;                                                                       \
        CHECK_FAILS(graf_plateau_lr_init(NULL, &s, 0.1, &p), GRAF_ERROR_INVALID_ARGUMENT, word); \
    } while (0)
    BAD(factor, 1.0, "factor");
    BAD(factor, 1.5, "factor");
    BAD(factor, -0.1, "factor");
    BAD(factor, NAN, "factor");
    BAD(patience, -1, "patience");
    BAD(cooldown, -1, "cooldown");
    BAD(threshold, NAN, "threshold");
    BAD(threshold, -1e-4, "threshold");
    BAD(min_lr, -1.0, "min_lr");
    BAD(eps, INFINITY, "eps");
    BAD(mode, (graf_plateau_mode)7, "mode");
    BAD(threshold_mode, (graf_threshold_mode)3, "threshold_mode");
#undef BAD
    CHECK_FAILS(graf_plateau_lr_init(NULL, &s, -0.1, &d), GRAF_ERROR_INVALID_ARGUMENT, "lr");
    CHECK_FAILS(graf_plateau_lr_init(NULL, &s, 0.1, NULL), GRAF_ERROR_NULL_HANDLE, "params");
    CHECK_FAILS(graf_plateau_lr_init(NULL, NULL, 0.1, &d), GRAF_ERROR_NULL_HANDLE, "s");
    CHECK_FAILS(graf_plateau_lr_step(NULL, NULL, 1.0, NULL), GRAF_ERROR_NULL_HANDLE, "s");
    p = d;
    p.factor = 0.0; /* allowed: drop straight to min_lr */
    CHECK_STATUS(graf_plateau_lr_init(NULL, &s, 0.1, &p), GRAF_SUCCESS);
}

/* ------------------------------------------------------------ command line */

static int print_error(graf_status st)
{
    printf("error %s\n", graf_status_string(st));
    return 3;
}

static int cli_multistep(int argc, char **argv)
{
    if (argc != 6) return fprintf(stderr, "usage: multistep BASE GAMMA M1,M2|- STEPS\n"), 2;
    int64_t ms[64];
    size_t n = 0;
    if (strcmp(argv[4], "-")) {
        for (char *tok = strtok(argv[4], ","); tok && n < 64; tok = strtok(NULL, ","))
            ms[n++] = strtoll(tok, NULL, 10);
    }
    graf_multistep_lr s;
    graf_status st = graf_multistep_lr_init(NULL, &s, strtod(argv[2], NULL), ms, n, strtod(argv[3], NULL));
    if (st) return print_error(st);
    long long steps = strtoll(argv[5], NULL, 10);
    printf("%.17g %.17g\n", s.lr, graf_multistep_lr_at(&s, 0));
    for (long long e = 1; e <= steps; ++e) {
        graf_multistep_lr_step(NULL, &s);
        printf("%.17g %.17g\n", s.lr, graf_multistep_lr_at(&s, e));
    }
    return 0;
}

static int cli_plateau(int argc, char **argv)
{
    if (argc < 11)
        return fprintf(stderr, "usage: plateau LR MODE FACTOR PATIENCE THRESHOLD TMODE COOLDOWN "
                               "MIN_LR EPS METRIC...\n"), 2;
    graf_plateau_params p;
    p.mode = !strcmp(argv[3], "min") ? GRAF_PLATEAU_MIN
             : !strcmp(argv[3], "max") ? GRAF_PLATEAU_MAX : (graf_plateau_mode)99;
    p.factor = strtod(argv[4], NULL);
    p.patience = strtoll(argv[5], NULL, 10);
    p.threshold = strtod(argv[6], NULL);
    p.threshold_mode = !strcmp(argv[7], "rel") ? GRAF_THRESHOLD_REL
                       : !strcmp(argv[7], "abs") ? GRAF_THRESHOLD_ABS : (graf_threshold_mode)99;
    p.cooldown = strtoll(argv[8], NULL, 10);
    p.min_lr = strtod(argv[9], NULL);
    p.eps = strtod(argv[10], NULL);
    graf_plateau_lr s;
    graf_status st = graf_plateau_lr_init(NULL, &s, strtod(argv[2], NULL), &p);
    if (st) return print_error(st);
    for (int i = 11; i < argc; ++i) {
        int reduced = 0;
        graf_plateau_lr_step(NULL, &s, strtod(argv[i], NULL), &reduced);
        printf("%.17g %d %lld %lld %.17g\n", s.lr, reduced, (long long)s.num_bad_epochs,
               (long long)s.cooldown_counter, s.best);
    }
    return 0;
}

/* "batch": one command line per stdin line (without the program name),
 * each answer followed by a line "end" — one process for many cases. */
static int cli_batch(void)
{
    static char line[1 << 16];
    while (fgets(line, sizeof line, stdin)) {
        static char program[] = "test_schedule";
        char *args[512];
        int n = 1;
        args[0] = program;
        for (char *tok = strtok(line, " \t\n"); tok && n < 512; tok = strtok(NULL, " \t\n"))
            args[n++] = tok;
        if (n > 1 && !strcmp(args[1], "multistep")) cli_multistep(n, args);
        else if (n > 1 && !strcmp(args[1], "plateau")) cli_plateau(n, args);
        else printf("error unknown command\n");
        printf("end\n");
    }
    return 0;
}

int main(int argc, char **argv)
{
    if (argc > 1 && !strcmp(argv[1], "multistep")) return cli_multistep(argc, argv);
    if (argc > 1 && !strcmp(argv[1], "plateau")) return cli_plateau(argc, argv);
    if (argc > 1 && !strcmp(argv[1], "batch")) return cli_batch();
    graf_set_log_callback(capture, NULL);
    test_multistep_graf();
    test_multistep_chainable_and_repeats();
    test_multistep_save_restore();
    test_multistep_bad_arguments();
    test_plateau_min_rel();
    test_plateau_max_abs();
    test_plateau_eps_and_min_abs();
    test_plateau_save_restore();
    test_plateau_bad_arguments();
    return check_report("test_schedule");
}
