"""Learning-rate schedules as pure functions of training progress (nothing hidden to restore).

Progress is the run plan's (`pifhands.training.plan.RunPlan.progress`): the spent fraction of the
budget that ends the run first, so the decay reaches its floor when the run ends.
"""
from __future__ import annotations

import math

from pifhands.training.recipe import OptimSettings


def lr_factor(step: int, progress: float, optim: OptimSettings) -> float:
    """Multiplier of the base learning rate at `step` (warm-up) and `progress` in 0..1 (decay).

    Warm-up: from 0.1 to 1 over `warmup_steps`; decay: `cosine` to `min_lr_ratio` at progress 1,
    `step` (times `step_gamma` at each of `step_milestones`) or `constant`.
    """
    warm = int(optim.warmup_steps)
    w = min(1.0, 0.1 + 0.9 * step / warm) if warm > 0 else 1.0
    p = min(max(progress, 0.0), 1.0)
    kind = optim.schedule
    lo = float(optim.min_lr_ratio)
    if kind == "cosine":
        d = lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * p))
    elif kind == "step":
        passed = sum(1 for m in optim.step_milestones if p >= float(m))
        d = float(optim.step_gamma) ** passed
    elif kind == "constant":
        d = 1.0
    else:
        raise ValueError(f"unknown schedule {kind!r} (cosine, step, constant)")
    return w * d
