"""What training reads: datasets under a data root, MPII's complete annotation beside them, a strategy applied.

    >>> fused = load_training_records("mpii-nzl+panoptic", "datasets", "hand-body-nzl", "train",
    ...                               strategy="fusion", weights="0.7,0.3")              # doctest: +SKIP
    >>> fused.sampler(seed=0, epoch=0)                                                  # doctest: +SKIP
"""
from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from pifhands.masking.config import PRIVILEGED_STRATEGIES, MaskConfig
from pifhands.masking.mixing import FusedRecords, check_strategy, fuse, split_dataset_name
from pifhands.masking.mpii_index import MpiiIndex, companion_index, companion_mpii

LOG = logging.getLogger(__name__)

__all__ = ["load_training_records", "strategy_index"]


def strategy_index(strategy: str, names: list[str], data_root: str | Path, split: str,
                   mpii_folder: str | Path | None = None) -> MpiiIndex | None:
    """The MPII index a strategy needs for these datasets (None for strategies that need none)."""
    if strategy not in PRIVILEGED_STRATEGIES + ("fusion",):
        return None
    if strategy in PRIVILEGED_STRATEGIES and not any(companion_mpii(nm) for nm in names):
        LOG.warning("strategy %s: none of %s is an MPII+NZL-like set; nothing to mask", strategy, "+".join(names))
    return companion_index(names, data_root, split, mpii_folder)


def load_training_records(dataset: str, data_root: str | Path, model: str, split: str = "train",
                          strategy: str = "default", weights: Any = None, mask_config: MaskConfig = MaskConfig(),
                          n: int | None = None, mpii_folder: str | Path | None = None) -> FusedRecords:
    """Records of one or several ('+'-joined) datasets under `data_root`, strategy applied, with weights.

    `privileged` and `fusion` read MPII's complete annotation from `mpii_folder`, else from the
    companion folder beside the MPII+NZL-like source (`<data_root>/mpii` for `mpii-nzl`,
    `<data_root>/synthetic-mpii` for `synthetic-mpii-nzl`), of the same split. `n` caps each
    source's records (before mixing).
    """
    from pifhands.datasets.registry import load_records

    names = split_dataset_name(dataset)
    check_strategy(strategy)
    root = Path(data_root)
    lists = [list(load_records(name, root / name, model, split))[: n or None] for name in names]
    index = strategy_index(strategy, names, root, split, mpii_folder)
    fused = fuse(lists, names, weights, strategy, index, mask_config)
    for name, s in fused.summary.items():
        LOG.info("%s (%s, %s): %s", name, split, strategy, ", ".join(f"{k} {v}" for k, v in s.items()))
    return fused
