"""Many frames' widths to one (thesis section 4.6) and a robust alternative.

- `thesis_estimate`: SciPy's Gaussian-kernel density (`scipy.stats.gaussian_kde`, Scott's bandwidth)
  and a skew-normal density fitted by maximum likelihood (`scipy.stats.skewnorm.fit`), averaged; the
  width is the mode of that average (its maximum on a fine grid over the widths +- 3 kernel bandwidths).
- `median_estimate`: the median, with a percentile bootstrap interval.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

#: grid points on which the averaged density's mode is searched
GRID = 2001


@dataclass(frozen=True)
class Combined:
    """The combined width (mm) of `n` frames: `method`, the estimate, the frames' standard deviation and
    median absolute deviation, and an interval (`low`, `high`) at `interval` coverage (the bootstrap of
    the estimate)."""

    method: str
    width_mm: float
    n: int
    std_mm: float
    mad_mm: float
    low_mm: float
    high_mm: float
    interval: float

    def to_dict(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) and np.isfinite(v) else
                    (None if isinstance(v, float) else v)) for k, v in asdict(self).items()}


def averaged_density(widths: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(gaussian_kde pdf + fitted skewnorm pdf) / 2 on `grid`; with all widths equal, a spike at them."""
    from scipy import stats

    x = np.asarray(widths, np.float64)
    if len(x) < 2 or np.ptp(x) == 0:
        out = np.zeros(len(grid))
        out[np.argmin(np.abs(grid - x.mean()))] = 1.0
        return out
    kde = stats.gaussian_kde(x)(grid)
    a, loc, scale = stats.skewnorm.fit(x)
    return 0.5 * (kde + stats.skewnorm.pdf(grid, a, loc, scale))


def density_mode(widths: np.ndarray) -> float:
    """The mode of `averaged_density` (the thesis's final measure)."""
    x = np.asarray(widths, np.float64)
    if len(x) == 1 or np.ptp(x) == 0:
        return float(x[0])
    from scipy import stats
    bw = float(stats.gaussian_kde(x).factor * x.std(ddof=1))
    grid = np.linspace(x.min() - 3 * bw, x.max() + 3 * bw, GRID)
    return float(grid[np.argmax(averaged_density(x, grid))])


def _spread(x: np.ndarray) -> tuple[float, float]:
    std = float(x.std(ddof=1)) if len(x) > 1 else 0.0
    return std, float(np.median(np.abs(x - np.median(x))))


def bootstrap_interval(widths: np.ndarray, statistic, n_boot: int, interval: float, seed: int) -> tuple[float, float]:
    """Percentile bootstrap interval of `statistic` (a function of a 1D array) at `interval` coverage."""
    x = np.asarray(widths, np.float64)
    rng = np.random.default_rng(seed)
    samples = x[rng.integers(0, len(x), (n_boot, len(x)))]
    values = np.array([statistic(s) for s in samples]) if statistic is not np.median else np.median(samples, axis=1)
    tail = 100 * (1 - interval) / 2
    lo, hi = np.percentile(values, [tail, 100 - tail])
    return float(lo), float(hi)


def median_estimate(widths: np.ndarray, n_boot: int = 2000, interval: float = 0.95, seed: int = 0) -> Combined:
    """The median width with its percentile bootstrap interval."""
    x = np.asarray(widths, np.float64)
    if len(x) == 0:
        raise ValueError("no widths to combine")
    lo, hi = bootstrap_interval(x, np.median, n_boot, interval, seed)
    return Combined("median", float(np.median(x)), len(x), *_spread(x), lo, hi, interval)


def thesis_estimate(widths: np.ndarray, n_boot: int = 0, interval: float = 0.95, seed: int = 0) -> Combined:
    """The thesis's estimate (module doc); with `n_boot` > 0 a bootstrap interval of it (each resample
    refits the skew-normal, about 0.3 s on one core, so none by default: the interval is NaN)."""
    x = np.asarray(widths, np.float64)
    if len(x) == 0:
        raise ValueError("no widths to combine")
    lo, hi = (bootstrap_interval(x, density_mode, n_boot, interval, seed) if n_boot > 0 and len(x) > 2
              else (np.nan, np.nan))
    return Combined("thesis", density_mode(x), len(x), *_spread(x), lo, hi, interval)


def combine_widths(widths: np.ndarray, method: str = "thesis", n_boot: int = 2000, interval: float = 0.95,
                   seed: int = 0) -> Combined:
    """'thesis' (no interval, see `thesis_estimate`) or 'median' (with `n_boot` bootstrap resamples)."""
    if method == "thesis":
        return thesis_estimate(widths, 0, interval, seed)
    if method == "median":
        return median_estimate(widths, n_boot, interval, seed)
    raise ValueError(f"unknown combining method {method!r} (thesis, median)")
