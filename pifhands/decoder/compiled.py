"""Step 3 compiled: the one-by-one growth of `pifhands.decoder.onebyone`, as machine code (Numba).

The same rule, seed after seed and connection after connection, on the lookups that growth in
waves uses (`waves.WaveIndex`: CAF rows and CIF votes in one table sorted by cell key, the rows
around a position a few contiguous slices of it). On a skeleton without cycles each joint is
reached from one joint only, so the connections of an instance are made in the breadth-first
order of the skeleton's rooted trees (`skeleton.RootedTrees`) and the instance is the one the
strongest-first frontier of one-by-one growth finds. The candidates of a look-up are visited in
the order one-by-one growth visits them (rows of cells from the top, cells from the left, rows in
filing order), so the instances are those of `onebyone` to the last bits of the exponentials.

Numba compiles the kernel on its first call and caches the machine code beside this file (or in
Numba's user cache where that is not writable); `available()` says whether it can be used.
"""
from __future__ import annotations

import functools
import os

import numpy as np

from pifhands.decoder.config import DecoderConfig
from pifhands.decoder.skeleton import SkeletonTables

#: set to 1 to decode without the compiled kernel (NumPy growth in waves, or one by one)
DISABLE_ENV = "PIFHANDS_NO_JIT"


@functools.lru_cache(maxsize=1)
def _kernel():
    """The compiled growth function, or None when Numba is missing or disabled."""
    if os.environ.get(DISABLE_ENV, "") not in ("", "0"):
        return None
    try:
        from pifhands.decoder import _kernels
    except ImportError:
        return None
    return _kernels.grow


def available() -> bool:
    """Whether growth can run compiled (Numba importable and not disabled by $PIFHANDS_NO_JIT)."""
    return _kernel() is not None


def grow_compiled(scores: np.ndarray, types: np.ndarray, xs: np.ndarray, ys: np.ndarray, scales: np.ndarray,
                  index, skeleton: SkeletonTables, config: DecoderConfig,
                  cap: int) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[float]]:
    """Step 3 as `onebyone.grow_one_by_one` does it, compiled (the skeleton must be a forest;
    `index` is a `waves.WaveIndex`)."""
    kernel = _kernel()
    if kernel is None:
        raise RuntimeError(f"the compiled decoder needs Numba (pip install numba) and ${DISABLE_ENV} unset")
    if not skeleton.is_forest:
        raise ValueError(f"keypoint model {skeleton.name!r} has cycles: compiled growth needs a forest")
    gh, gw = index.grid
    tree = skeleton.trees
    grown, taken = kernel(index.table.keys, index.table.rows, np.ascontiguousarray(index.hr, dtype=np.float64),
                          float(index.cell), float(index.stride), gh, gw, index.vote_group,
                          tree.start, tree.count, tree.src, tree.dst, tree.out, tree.back,
                          np.ascontiguousarray(scores, dtype=np.float64), np.ascontiguousarray(types, dtype=np.int64),
                          np.ascontiguousarray(xs, dtype=np.float64), np.ascontiguousarray(ys, dtype=np.float64),
                          np.ascontiguousarray(scales, dtype=np.float64), float(config.min_sigma),
                          float(config.occupancy_min_radius), bool(config.reverse_match),
                          bool(config.refine_with_cif), int(cap))
    instances = [(g[:, :3].copy(), g[:, 3].copy()) for g in grown]
    return instances, scores[taken].tolist()
