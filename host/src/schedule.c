/* schedule.c — MultiStepLR and ReduceLROnPlateau, torch semantics, host only.
 * The arithmetic mirrors torch's Python (double, pow for **) so that the
 * learning rates agree bit for bit (tests/test_schedule.py checks it). */
#include "internal.h"

#include <math.h>

static graf_status bad(graf_context *ctx, const char *fn, const char *what, double v)
{
    return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: %s, got %g", fn, what, v);
}

static int finite_non_negative(double v)
{
    return v >= 0.0 && isfinite(v);
}

/* ----------------------------------------------------------- MultiStepLR */

/* The checks shared by init and validate. */
static graf_status check_multistep(graf_context *ctx, const char *fn, double base_lr,
                                   const int64_t *milestones, size_t n, double gamma)
{
    if (!finite_non_negative(base_lr)) return bad(ctx, fn, "base_lr must be finite and >= 0", base_lr);
    if (!(gamma > 0.0) || !isfinite(gamma)) return bad(ctx, fn, "gamma must be finite and > 0", gamma);
    if (n > GRAF_MULTISTEP_MAX_MILESTONES)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: %zu milestones, at most %d", fn, n,
                         GRAF_MULTISTEP_MAX_MILESTONES);
    if (n && !milestones) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: milestones is NULL", fn);
    for (size_t i = 0; i < n; ++i) {
        if (milestones[i] < 0)
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: milestones[%zu] = %lld is negative",
                             fn, i, (long long)milestones[i]);
        if (i && milestones[i] < milestones[i - 1])
            return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT,
                             "%s: milestones must be sorted: milestones[%zu] = %lld < milestones[%zu] = %lld",
                             fn, i, (long long)milestones[i], i - 1, (long long)milestones[i - 1]);
    }
    return GRAF_SUCCESS;
}

/* How many milestones equal epoch (torch's Counter lookup). */
static unsigned hits(const graf_multistep_lr *s, int64_t epoch)
{
    unsigned k = 0;
    for (uint32_t i = 0; i < s->n_milestones; ++i) k += s->milestones[i] == epoch;
    return k;
}

graf_status graf_multistep_lr_init(graf_context *ctx, graf_multistep_lr *s, double base_lr,
                                   const int64_t *milestones, size_t n, double gamma)
{
    const char *fn = "graf_multistep_lr_init";
    if (!s) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: s is NULL", fn);
    graf_status st = check_multistep(ctx, fn, base_lr, milestones, n, gamma);
    if (st) return st;
    graf_multistep_lr z = {0};
    *s = z;
    s->base_lr = base_lr;
    s->gamma = gamma;
    s->n_milestones = (uint32_t)n;
    for (size_t i = 0; i < n; ++i) s->milestones[i] = milestones[i];
    /* torch's constructor takes one step to epoch 0 from the group's lr. */
    s->lr = base_lr;
    s->last_epoch = 0;
    unsigned k = hits(s, 0);
    if (k) s->lr = s->lr * pow(gamma, (double)k);
    return GRAF_SUCCESS;
}

graf_status graf_multistep_lr_step(graf_context *ctx, graf_multistep_lr *s)
{
    if (!s) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "graf_multistep_lr_step: s is NULL");
    if (s->last_epoch == INT64_MAX)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "graf_multistep_lr_step: last_epoch overflows");
    s->last_epoch += 1;
    unsigned k = hits(s, s->last_epoch);
    if (k) s->lr = s->lr * pow(s->gamma, (double)k);
    return GRAF_SUCCESS;
}

double graf_multistep_lr_at(const graf_multistep_lr *s, int64_t epoch)
{
    if (!s) return NAN;
    unsigned k = 0; /* bisect_right: milestones ≤ epoch */
    for (uint32_t i = 0; i < s->n_milestones; ++i) k += s->milestones[i] <= epoch;
    return s->base_lr * pow(s->gamma, (double)k);
}

graf_status graf_multistep_lr_validate(graf_context *ctx, const graf_multistep_lr *s)
{
    const char *fn = "graf_multistep_lr_validate";
    if (!s) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: s is NULL", fn);
    graf_status st = check_multistep(ctx, fn, s->base_lr, s->milestones, s->n_milestones, s->gamma);
    if (st) return st;
    if (!finite_non_negative(s->lr)) return bad(ctx, fn, "lr must be finite and >= 0", s->lr);
    if (s->last_epoch < 0) return bad(ctx, fn, "last_epoch must be >= 0", (double)s->last_epoch);
    return GRAF_SUCCESS;
}

/* ----------------------------------------------------- ReduceLROnPlateau */

graf_plateau_params graf_plateau_params_default(void)
{
    graf_plateau_params p = {GRAF_PLATEAU_MIN, 0.1, 10, 1e-4, GRAF_THRESHOLD_REL, 0, 0.0, 1e-8};
    return p;
}

static graf_status check_plateau_params(graf_context *ctx, const char *fn, const graf_plateau_params *p)
{
    if (p->mode != GRAF_PLATEAU_MIN && p->mode != GRAF_PLATEAU_MAX)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: mode %d is neither min nor max", fn,
                         (int)p->mode);
    if (p->threshold_mode != GRAF_THRESHOLD_REL && p->threshold_mode != GRAF_THRESHOLD_ABS)
        return graf_fail(ctx, GRAF_ERROR_INVALID_ARGUMENT, "%s: threshold_mode %d is neither rel nor abs",
                         fn, (int)p->threshold_mode);
    if (!(p->factor >= 0.0 && p->factor < 1.0)) return bad(ctx, fn, "factor must be in [0, 1)", p->factor);
    if (p->patience < 0) return bad(ctx, fn, "patience must be >= 0", (double)p->patience);
    if (p->cooldown < 0) return bad(ctx, fn, "cooldown must be >= 0", (double)p->cooldown);
    if (!finite_non_negative(p->threshold))
        return bad(ctx, fn, "threshold must be finite and >= 0", p->threshold);
    if (!finite_non_negative(p->min_lr)) return bad(ctx, fn, "min_lr must be finite and >= 0", p->min_lr);
    if (!finite_non_negative(p->eps)) return bad(ctx, fn, "eps must be finite and >= 0", p->eps);
    return GRAF_SUCCESS;
}

graf_status graf_plateau_lr_init(graf_context *ctx, graf_plateau_lr *s, double lr,
                                 const graf_plateau_params *params)
{
    const char *fn = "graf_plateau_lr_init";
    if (!s) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: s is NULL", fn);
    if (!params) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: params is NULL", fn);
    graf_status st = check_plateau_params(ctx, fn, params);
    if (st) return st;
    if (!finite_non_negative(lr)) return bad(ctx, fn, "lr must be finite and >= 0", lr);
    s->params = *params;
    s->lr = lr;
    s->best = params->mode == GRAF_PLATEAU_MIN ? INFINITY : -INFINITY;
    s->num_bad_epochs = 0;
    s->cooldown_counter = 0;
    s->last_epoch = 0;
    return GRAF_SUCCESS;
}

static int is_better(const graf_plateau_params *p, double a, double best)
{
    if (p->mode == GRAF_PLATEAU_MIN)
        return p->threshold_mode == GRAF_THRESHOLD_REL ? a < best * (1.0 - p->threshold)
                                                       : a < best - p->threshold;
    return p->threshold_mode == GRAF_THRESHOLD_REL ? a > best * (p->threshold + 1.0)
                                                   : a > best + p->threshold;
}

graf_status graf_plateau_lr_step(graf_context *ctx, graf_plateau_lr *s, double metric, int *reduced)
{
    if (reduced) *reduced = 0;
    if (!s) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "graf_plateau_lr_step: s is NULL");
    const graf_plateau_params *p = &s->params;
    s->last_epoch += 1;
    if (is_better(p, metric, s->best)) {
        s->best = metric;
        s->num_bad_epochs = 0;
    } else {
        s->num_bad_epochs += 1;
    }
    if (s->cooldown_counter > 0) {
        s->cooldown_counter -= 1;
        s->num_bad_epochs = 0; /* bad epochs in cooldown do not count */
    }
    if (s->num_bad_epochs > p->patience) {
        const double old_lr = s->lr;
        const double new_lr = fmax(old_lr * p->factor, p->min_lr);
        if (old_lr - new_lr > p->eps) {
            s->lr = new_lr;
            if (reduced) *reduced = 1;
        }
        s->cooldown_counter = p->cooldown;
        s->num_bad_epochs = 0;
    }
    return GRAF_SUCCESS;
}

graf_status graf_plateau_lr_validate(graf_context *ctx, const graf_plateau_lr *s)
{
    const char *fn = "graf_plateau_lr_validate";
    if (!s) return graf_fail(ctx, GRAF_ERROR_NULL_HANDLE, "%s: s is NULL", fn);
    graf_status st = check_plateau_params(ctx, fn, &s->params);
    if (st) return st;
    if (!finite_non_negative(s->lr)) return bad(ctx, fn, "lr must be finite and >= 0", s->lr);
    if (isnan(s->best)) return bad(ctx, fn, "best must not be NaN", s->best);
    if (s->num_bad_epochs < 0) return bad(ctx, fn, "num_bad_epochs must be >= 0", (double)s->num_bad_epochs);
    if (s->cooldown_counter < 0)
        return bad(ctx, fn, "cooldown_counter must be >= 0", (double)s->cooldown_counter);
    if (s->last_epoch < 0) return bad(ctx, fn, "last_epoch must be >= 0", (double)s->last_epoch);
    return GRAF_SUCCESS;
}
