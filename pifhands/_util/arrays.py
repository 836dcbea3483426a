"""Small vectorised array helpers shared across layers."""
from __future__ import annotations

import numpy as np


def row_nanmedian(values: np.ndarray) -> np.ndarray:
    """np.nanmedian along the rows of a 2D array (NaN for rows without a number), by one sort: for
    many short rows at once, without nanmedian's per-row overhead and all-NaN warnings."""
    values = np.asarray(values, dtype=np.float64)
    if values.shape[1] == 0:
        return np.full(len(values), np.nan)
    s = np.sort(values, axis=1)  # NaN last
    n = (~np.isnan(s)).sum(axis=1)
    rows = np.arange(len(s))
    lo = s[rows, np.maximum(n - 1, 0) // 2]
    hi = s[rows, np.minimum(n // 2, s.shape[1] - 1)]
    return np.where(n == 0, np.nan, np.where(n % 2 == 1, hi, (lo + hi) / 2))
