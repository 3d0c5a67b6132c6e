/* graf_cl/schedule.h — learning-rate schedules (host only, no device):
 * torch.optim.lr_scheduler.MultiStepLR and ReduceLROnPlateau for one
 * parameter group. Include <graf_cl.h>.
 *
 * host/src/schedule.c · pygraf_cl/schedule.py · tests/test_schedule.py,
 * tests/c/test_schedule.c
 *
 * Each schedule is a plain struct with no pointers: copying it saves the
 * whole state (a checkpoint writes its fields; after reading them back,
 * *_validate checks them). Every function that can fail takes an optional
 * context (NULL is allowed: the message then goes only to the log
 * callback) and returns GRAF_ERROR_INVALID_ARGUMENT naming the argument, or
 * GRAF_ERROR_NULL_HANDLE for a missing pointer. */
#ifndef GRAF_CL_SCHEDULE_H
#define GRAF_CL_SCHEDULE_H

#include "core.h"

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* ----------------------------------------------------------- MultiStepLR */

#define GRAF_MULTISTEP_MAX_MILESTONES 32

/* lr(e) = base_lr · gamma^(number of milestones ≤ e). GRAF steps it every
 * iteration (graf.md §5): milestones {50000, 100000, 200000}, gamma 0.5.
 * Iteration i (0-based) trains with the lr the schedule holds after i steps
 * (torch: optimizer.step() then scheduler.step()). */
typedef struct graf_multistep_lr {
    double base_lr, gamma;
    double lr;            /* the current lr, as torch's get_last_lr()[0] */
    int64_t last_epoch;   /* 0 after init, +1 per graf_multistep_lr_step */
    uint32_t n_milestones;
    /* non-decreasing, each ≥ 0; a milestone listed k times decays by gamma^k
     * (torch keeps them in a Counter) */
    int64_t milestones[GRAF_MULTISTEP_MAX_MILESTONES];
} graf_multistep_lr;

/* base_lr finite ≥ 0; gamma finite > 0; n ≤ GRAF_MULTISTEP_MAX_MILESTONES;
 * milestones sorted (non-decreasing) and ≥ 0. Leaves last_epoch 0 and lr as
 * torch does after construction (a milestone 0 applies at once). */
GRAF_API graf_status graf_multistep_lr_init(graf_context *ctx, graf_multistep_lr *s,
                                            double base_lr, const int64_t *milestones, size_t n,
                                            double gamma);
/* last_epoch += 1; at a milestone hit k times, lr ← lr · gamma^k — torch's
 * chainable form, bit for bit (it can differ from the closed form below in
 * the last bit after several decays). */
GRAF_API graf_status graf_multistep_lr_step(graf_context *ctx, graf_multistep_lr *s);
/* The closed form base_lr · gamma^bisect_right(milestones, epoch) at any
 * epoch/iteration (torch's _get_closed_form_lr); epochs < 0 give base_lr. */
GRAF_API double graf_multistep_lr_at(const graf_multistep_lr *s, int64_t epoch);
/* Checks a restored state: the init rules, plus lr finite ≥ 0 and last_epoch ≥ 0. */
GRAF_API graf_status graf_multistep_lr_validate(graf_context *ctx, const graf_multistep_lr *s);

/* ----------------------------------------------------- ReduceLROnPlateau */

typedef enum graf_plateau_mode { GRAF_PLATEAU_MIN = 0, GRAF_PLATEAU_MAX = 1 } graf_plateau_mode;
typedef enum graf_threshold_mode {
    GRAF_THRESHOLD_REL = 0,
    GRAF_THRESHOLD_ABS = 1
} graf_threshold_mode;

/* torch's arguments. Ranges accepted: factor in [0, 1) (torch: < 1);
 * patience, cooldown ≥ 0; threshold, min_lr, eps finite ≥ 0. (torch accepts
 * negative patience/threshold and a negative factor; they make no sense and
 * are rejected here.) Chairs (NYU): factor 0.5, patience 2 on the
 * validation loss. */
typedef struct graf_plateau_params {
    graf_plateau_mode mode;
    double factor;
    int64_t patience;
    double threshold;
    graf_threshold_mode threshold_mode;
    int64_t cooldown;
    double min_lr, eps;
} graf_plateau_params;

/* torch's defaults: min, factor 0.1, patience 10, threshold 1e-4, rel,
 * cooldown 0, min_lr 0, eps 1e-8. */
GRAF_API graf_plateau_params graf_plateau_params_default(void);

typedef struct graf_plateau_lr {
    graf_plateau_params params;
    double lr;
    double best;             /* +inf (min) / −inf (max) until a metric improves it */
    int64_t num_bad_epochs;
    int64_t cooldown_counter;
    int64_t last_epoch;      /* number of steps taken */
} graf_plateau_lr;

/* lr: the optimiser's starting lr (finite ≥ 0). */
GRAF_API graf_status graf_plateau_lr_init(graf_context *ctx, graf_plateau_lr *s, double lr,
                                          const graf_plateau_params *params);
/* One epoch's metric, exactly torch's step(metrics): "better" is
 *   min/rel: m < best·(1 − threshold)   min/abs: m < best − threshold
 *   max/rel: m > best·(1 + threshold)   max/abs: m > best + threshold
 * (a NaN metric is never better); better → best = m, bad epochs 0, else
 * bad epochs + 1; in cooldown: counter − 1 and bad epochs 0; bad epochs >
 * patience → new = max(lr·factor, min_lr), applied only if lr − new > eps,
 * then cooldown restarts and bad epochs 0. *reduced (may be NULL) is 1 when
 * lr changed. */
GRAF_API graf_status graf_plateau_lr_step(graf_context *ctx, graf_plateau_lr *s, double metric,
                                          int *reduced);
/* Checks a restored state: the parameter ranges, lr finite ≥ 0, best not
 * NaN, counters ≥ 0. */
GRAF_API graf_status graf_plateau_lr_validate(graf_context *ctx, const graf_plateau_lr *s);

#ifdef __cplusplus
}
#endif
#endif
