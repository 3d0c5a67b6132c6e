"""Learning-rate schedules for one parameter group, mirroring
host/src/schedule.c (graf_cl/schedule.h): torch.optim.lr_scheduler's
MultiStepLR and ReduceLROnPlateau semantics, with the same argument checks
as the C side (ValueError naming the argument). Pure Python, no device.

State is a plain dict (``state_dict()`` / ``load_state_dict()``) holding the
same fields as the C structs, so that checkpoints carry either.
"""
import bisect
import math


def _finite_non_negative(name, value):
    if not (value >= 0 and math.isfinite(value)):
        raise ValueError(f"{name} must be finite and >= 0, got {value}")


def _check_multistep(base_lr, milestones, gamma, max_milestones=32):
    _finite_non_negative("base_lr", base_lr)
    if not (gamma > 0 and math.isfinite(gamma)):
        raise ValueError(f"gamma must be finite and > 0, got {gamma}")
    if len(milestones) > max_milestones:
        raise ValueError(f"{len(milestones)} milestones, at most {max_milestones}")
    for i, m in enumerate(milestones):
        if int(m) != m or m < 0:
            raise ValueError(f"milestones[{i}] = {m} is not an integer >= 0")
        if i and m < milestones[i - 1]:
            raise ValueError(f"milestones must be sorted: milestones[{i}] = {m} < "
                             f"milestones[{i - 1}] = {milestones[i - 1]}")


def multistep_lr(base_lr, milestones, gamma, epoch):
    """Closed form: base_lr · gamma^(number of milestones ≤ epoch)."""
    return base_lr * gamma ** bisect.bisect_right(sorted(milestones), epoch)


class MultiStepLR:
    """torch.optim.lr_scheduler.MultiStepLR for one group. ``lr`` is the
    current learning rate (torch's get_last_lr()[0]); ``step()`` advances one
    epoch/iteration with torch's chainable update lr ← lr·gamma^k."""

    def __init__(self, base_lr, milestones, gamma=0.1):
        milestones = list(milestones)
        _check_multistep(base_lr, milestones, gamma)
        self.base_lr, self.gamma = float(base_lr), float(gamma)
        self.milestones = list(milestones)
        self.last_epoch = 0
        self.lr = self.base_lr
        k = self.milestones.count(0)  # torch's constructor steps to epoch 0
        if k:
            self.lr = self.lr * self.gamma ** k

    def step(self):
        self.last_epoch += 1
        k = self.milestones.count(self.last_epoch)
        if k:
            self.lr = self.lr * self.gamma ** k
        return self.lr

    def lr_at(self, epoch):
        return multistep_lr(self.base_lr, self.milestones, self.gamma, epoch)

    def state_dict(self):
        return {"base_lr": self.base_lr, "gamma": self.gamma, "lr": self.lr,
                "last_epoch": self.last_epoch, "milestones": list(self.milestones)}

    def load_state_dict(self, state):
        _check_multistep(state["base_lr"], state["milestones"], state["gamma"])
        _finite_non_negative("lr", state["lr"])
        if state["last_epoch"] < 0:
            raise ValueError(f"last_epoch must be >= 0, got {state['last_epoch']}")
        self.base_lr, self.gamma, self.lr = state["base_lr"], state["gamma"], state["lr"]
        self.last_epoch, self.milestones = state["last_epoch"], list(state["milestones"])


class ReduceLROnPlateau:
    """torch.optim.lr_scheduler.ReduceLROnPlateau for one group; ``step(metric)``
    returns True when the lr was reduced. Stricter than torch in what it
    accepts (as the C side): factor in [0, 1); patience, cooldown ≥ 0;
    threshold, min_lr, eps finite ≥ 0."""

    def __init__(self, lr, mode="min", factor=0.1, patience=10, threshold=1e-4,
                 threshold_mode="rel", cooldown=0, min_lr=0.0, eps=1e-8):
        params = dict(mode=mode, factor=factor, patience=patience, threshold=threshold,
                      threshold_mode=threshold_mode, cooldown=cooldown, min_lr=min_lr, eps=eps)
        self._check_params(params)
        _finite_non_negative("lr", lr)
        self.__dict__.update(params)
        self.lr = float(lr)
        self.best = math.inf if mode == "min" else -math.inf
        self.num_bad_epochs = 0
        self.cooldown_counter = 0
        self.last_epoch = 0

    @staticmethod
    def _check_params(p):
        if p["mode"] not in ("min", "max"):
            raise ValueError(f"mode {p['mode']!r} is neither 'min' nor 'max'")
        if p["threshold_mode"] not in ("rel", "abs"):
            raise ValueError(f"threshold_mode {p['threshold_mode']!r} is neither 'rel' nor 'abs'")
        if not 0.0 <= p["factor"] < 1.0:
            raise ValueError(f"factor must be in [0, 1), got {p['factor']}")
        for name in ("patience", "cooldown"):
            if int(p[name]) != p[name] or p[name] < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {p[name]}")
        for name in ("threshold", "min_lr", "eps"):
            _finite_non_negative(name, p[name])

    def _is_better(self, a, best):
        if self.mode == "min":
            return a < best * (1.0 - self.threshold) if self.threshold_mode == "rel" \
                else a < best - self.threshold
        return a > best * (self.threshold + 1.0) if self.threshold_mode == "rel" \
            else a > best + self.threshold

    def step(self, metric):
        current = float(metric)
        self.last_epoch += 1
        if self._is_better(current, self.best):
            self.best = current
            self.num_bad_epochs = 0
        else:
            self.num_bad_epochs += 1
        if self.cooldown_counter > 0:
            self.cooldown_counter -= 1
            self.num_bad_epochs = 0  # bad epochs in cooldown do not count
        reduced = False
        if self.num_bad_epochs > self.patience:
            new_lr = max(self.lr * self.factor, self.min_lr)
            if self.lr - new_lr > self.eps:
                self.lr = new_lr
                reduced = True
            self.cooldown_counter = self.cooldown
            self.num_bad_epochs = 0
        return reduced

    _FIELDS = ("mode", "factor", "patience", "threshold", "threshold_mode", "cooldown", "min_lr",
               "eps", "lr", "best", "num_bad_epochs", "cooldown_counter", "last_epoch")

    def state_dict(self):
        return {f: getattr(self, f) for f in self._FIELDS}

    def load_state_dict(self, state):
        self._check_params(state)
        _finite_non_negative("lr", state["lr"])
        if math.isnan(state["best"]):
            raise ValueError("best must not be NaN")
        for name in ("num_bad_epochs", "cooldown_counter", "last_epoch"):
            if state[name] < 0:
                raise ValueError(f"{name} must be >= 0, got {state[name]}")
        for f in self._FIELDS:
            setattr(self, f, state[f])
