"""Choosing from a grid's rows: the recommended combination and the duplicates/misses trade-off."""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from pifhands.evaluation.grid.spec import THRESHOLD_KEYS, TIE_TOLERANCE


def _thresholds(row: Mapping[str, Any]) -> tuple[float, ...]:
    return tuple(float(row[k]) for k in THRESHOLD_KEYS)


def recommend(rows: Sequence[Mapping[str, Any]], metric: str = "AP",
              tolerance: float = TIE_TOLERANCE) -> dict[str, Any] | None:
    """The recommended row by the stated rule (`recommendation_rule`); None when no combination
    scores above 0 (the fields find nothing at any threshold: no setting is better than another)."""
    valid = [r for r in rows if r.get(metric) is not None and math.isfinite(float(r[metric]))]
    if not valid:
        raise ValueError(f"no combination has a {metric}")
    best = max(float(r[metric]) for r in valid)
    if best <= 0.0:
        return None
    ties = [r for r in valid if float(r[metric]) >= best - tolerance]
    return dict(max(ties, key=_thresholds))


def tradeoff_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Duplicate and miss rates at the lowest and at the highest combination of thresholds."""
    lo = min(rows, key=_thresholds)
    hi = max(rows, key=_thresholds)

    def pick(r: Mapping[str, Any]) -> dict[str, Any]:
        return {k: r[k] for k in THRESHOLD_KEYS + ("AP", "duplicate_rate", "miss_rate")}

    return {"lowest": pick(lo), "highest": pick(hi),
            "duplicates_fall_with_thresholds": lo["duplicate_rate"] >= hi["duplicate_rate"],
            "misses_rise_with_thresholds": hi["miss_rate"] >= lo["miss_rate"]}
