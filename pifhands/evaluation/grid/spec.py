"""What a threshold grid varies (`GridSpec`) and the rule that picks its recommended combination."""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

#: the thresholds a combination varies
THRESHOLD_KEYS = ("seed_threshold", "instance_threshold", "keypoint_threshold")
#: AP difference that counts as a tie for the recommendation
TIE_TOLERANCE = 1e-3


def recommendation_rule(tolerance: float = TIE_TOLERANCE) -> str:
    """The recommendation rule in words (`pifhands.evaluation.grid.choose.recommend`)."""
    return (f"highest AP; combinations within {tolerance:g} AP of the best tie, and the tie with the highest "
            "seed threshold wins, then the highest instance threshold, then the highest keypoint threshold")


@dataclass(frozen=True)
class GridSpec:
    """Threshold values to combine (each sorted ascending)."""

    seed_thresholds: tuple[float, ...]
    instance_thresholds: tuple[float, ...]
    keypoint_thresholds: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("seed_thresholds", "instance_thresholds", "keypoint_thresholds"):
            values = tuple(sorted({float(v) for v in getattr(self, name)}))
            if not values:
                raise ValueError(f"GridSpec.{name} is empty")
            if any(v < 0 or not math.isfinite(v) for v in values):
                raise ValueError(f"GridSpec.{name} must hold finite values >= 0, got {values}")
            object.__setattr__(self, name, values)

    def combinations(self) -> list[tuple[float, float, float]]:
        return list(itertools.product(self.seed_thresholds, self.instance_thresholds, self.keypoint_thresholds))

    def __len__(self) -> int:
        return len(self.seed_thresholds) * len(self.instance_thresholds) * len(self.keypoint_thresholds)
