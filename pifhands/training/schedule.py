"""Learning-rate schedules as pure functions of training progress (nothing hidden to restore)."""
from __future__ import annotations

import math
from typing import Any, Mapping


def lr_factor(step: int, progress: float, optim: Mapping[str, Any]) -> float:
    """Multiplier of the base learning rate at `step` (warm-up) and `progress` in 0..1 (decay)."""
    warm = int(optim.get("warmup_steps", 0) or 0)
    w = min(1.0, 0.1 + 0.9 * step / warm) if warm > 0 else 1.0
    p = min(max(progress, 0.0), 1.0)
    kind = optim.get("schedule", "cosine")
    lo = float(optim.get("min_lr_ratio", 0.0))
    if kind == "cosine":
        d = lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * p))
    elif kind == "step":
        passed = sum(1 for m in optim.get("step_milestones", []) if p >= float(m))
        d = float(optim.get("step_gamma", 0.1)) ** passed
    elif kind == "constant":
        d = 1.0
    else:
        raise ValueError(f"unknown schedule {kind!r} (cosine, step, constant)")
    return w * d
