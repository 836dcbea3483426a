"""Data fusion: several sources in one training set, mixed by weight, with a strategy applied.

A fused dataset is named by joining source names with '+' (`mpii-nzl+panoptic`,
`synthetic-mpii-nzl+synthetic-panoptic`). `fuse` applies a strategy to each source's records and
concatenates them into a `FusedRecords`: one list of (image path, Sample) with the sources one
after the other, their sizes and their weights (`masking.loading.load_training_records` reads
them from a data root first).

`WeightedSourceSampler` then draws each epoch a seeded order in which source s contributes
round(w_s * epoch length) items (largest remainders, so the counts add up exactly), each
source walking through its own per-epoch permutation (repeating it when oversampled), and the
whole sequence shuffled together. It yields `(index, item_seed)` pairs exactly like
`pifhands.training.datasets.EpochSampler`, and can start part-way into an epoch, so resumed runs see
the same batches.

    >>> from pifhands.masking.mixing import fuse, WeightedSourceSampler
    >>> fused = fuse([nzl_records, panoptic_records], ["mpii-nzl", "panoptic"], "0.7,0.3",
    ...              strategy="fusion", index=mpii)                                   # doctest: +SKIP
    >>> sampler = WeightedSourceSampler(fused.sizes, fused.weights, seed=0, epoch=0)    # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterator, Sequence

import numpy as np
from torch.utils.data import Sampler

from pifhands.errors import UserError
from pifhands.annotations.sample import Sample
from pifhands.masking.config import PRIVILEGED_STRATEGIES, STRATEGIES, MaskConfig
from pifhands.masking.mpii_index import MpiiIndex
from pifhands.masking.strategies import apply_to_records

__all__ = ["split_dataset_name", "parse_weights", "mix_counts", "FusedRecords", "WeightedSourceSampler", "fuse",
           "check_strategy"]

Record = tuple[Any, Sample]

#: names that lived here before the masking package was split, kept importable (pifhands.training.records)
_MOVED = {"load_training_records": "pifhands.masking.loading", "companion_mpii": "pifhands.masking.mpii_index",
          "load_mpii_index": "pifhands.masking.mpii_index", "COMPANIONS": "pifhands.masking.mpii_index"}


def __getattr__(name: str) -> Any:
    if name in _MOVED:
        import importlib

        return getattr(importlib.import_module(_MOVED[name]), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def split_dataset_name(name: str) -> list[str]:
    """'mpii-nzl+panoptic' -> ['mpii-nzl', 'panoptic'] (no empty or repeated parts)."""
    parts = [p.strip() for p in str(name).split("+")]
    if not all(parts):
        raise UserError(f"dataset {name!r}: empty part in a '+'-joined name")
    if len(set(parts)) != len(parts):
        raise UserError(f"dataset {name!r} names a source twice")
    return parts


def parse_weights(weights: str | Sequence[float] | dict[str, float] | None, names: Sequence[str]) -> np.ndarray:
    """Normalised source weights from '0.7,0.3', 'mpii-nzl=0.7,panoptic=0.3', a list or a dict.

    None gives equal weights. Weights must be >= 0 with a positive sum.
    """
    n = len(names)
    if weights is None or (isinstance(weights, str) and not weights.strip()):
        w = np.ones(n)
    elif isinstance(weights, dict) or (isinstance(weights, str) and "=" in weights):
        w = _named_weights(weights, names)
    else:
        items = weights.split(",") if isinstance(weights, str) else list(weights)
        if len(items) != n:
            raise UserError(f"{len(items)} source weights for {n} sources ({', '.join(names)})")
        w = np.array([_number(v, weights) for v in items])
    if (w < 0).any() or not np.isfinite(w).all() or w.sum() <= 0:
        raise UserError(f"source weights {weights!r}: weights must be >= 0 with a positive sum")
    return w / w.sum()


def _named_weights(weights: str | dict[str, float], names: Sequence[str]) -> np.ndarray:
    """The weights of 'NAME=W,...' or a dict, in the order of `names` (every name once, no others)."""
    if isinstance(weights, str):
        pairs = {}
        for item in weights.split(","):
            if "=" not in item:
                raise UserError(f"source weights {weights!r} mix NAME=W and plain numbers")
            k, v = item.split("=", 1)
            pairs[k.strip()] = v
    else:
        pairs = dict(weights)
    unknown = sorted(set(pairs) - set(names))
    if unknown:
        raise UserError(f"source weights name {', '.join(unknown)}, not among the sources {', '.join(names)}")
    missing = [k for k in names if k not in pairs]
    if missing:
        raise UserError(f"source weights give no weight for {', '.join(missing)}")
    return np.array([_number(pairs[k], weights) for k in names])


def _number(value: Any, whole: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise UserError(f"source weights {whole!r}: {value!r} is not a number") from None


def check_strategy(strategy: str) -> None:
    """Raise `UserError` unless `strategy` is one of `STRATEGIES`."""
    if strategy not in STRATEGIES:
        raise UserError(f"unknown strategy {strategy!r}: choose one of {', '.join(STRATEGIES)}")


def mix_counts(weights: Sequence[float], total: int, sizes: Sequence[int] | None = None) -> np.ndarray:
    """Items per source in an epoch of `total`: proportional to the weights, summing to `total`.

    Largest-remainder rounding; sources of size 0 (if `sizes` is given) get nothing.
    """
    w = np.asarray(weights, dtype=np.float64).copy()
    if sizes is not None:
        w[np.asarray(sizes) == 0] = 0.0
    if w.sum() <= 0 or total <= 0:
        return np.zeros(len(w), dtype=np.int64)
    exact = w / w.sum() * total
    counts = np.floor(exact).astype(np.int64)
    rest = total - counts.sum()
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:rest]] += 1
    return counts


class WeightedSourceSampler(Sampler):
    """Seeded, resumable per-epoch order over concatenated sources, mixed by weight.

    Args:
        sizes: records per source, in the order they are concatenated.
        weights: one weight per source (normalised here).
        seed, epoch: the order depends on (seed, epoch) only.
        start: skip the first `start` items of the epoch (resuming part-way).
        length: items per epoch (default: all records once, sum(sizes)).

    Yields (global record index, item seed), as `EpochSampler` does.
    """

    def __init__(self, sizes: Sequence[int], weights: Sequence[float], seed: int, epoch: int, start: int = 0,
                 length: int | None = None) -> None:
        self.sizes = [int(s) for s in sizes]
        if len(weights) != len(self.sizes):
            raise ValueError(f"{len(weights)} weights for {len(self.sizes)} sources")
        self.weights = np.asarray(weights, dtype=np.float64)
        self.seed, self.epoch, self.start = int(seed), int(epoch), int(start)
        self.length = sum(self.sizes) if length is None else int(length)

    def counts(self) -> np.ndarray:
        return mix_counts(self.weights, self.length, self.sizes)

    def order(self) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng([self.seed, self.epoch, 0x46555345])  # "FUSE"
        offsets = np.concatenate([[0], np.cumsum(self.sizes)])[:-1]
        picks = []
        for s, (size, count) in enumerate(zip(self.sizes, self.counts())):
            if count == 0:
                continue
            reps = -(-int(count) // size)
            local = np.concatenate([rng.permutation(size) for _ in range(reps)])[:count]
            picks.append(offsets[s] + local)
        idx = np.concatenate(picks) if picks else np.zeros(0, dtype=np.int64)
        idx = idx[rng.permutation(len(idx))]
        seeds = rng.integers(0, 2**62, size=len(idx))
        return idx.astype(np.int64), seeds

    def __iter__(self) -> Iterator[tuple[int, int]]:
        idx, seeds = self.order()
        for i in range(self.start, len(idx)):
            yield int(idx[i]), int(seeds[i])

    def __len__(self) -> int:
        return max(0, self.length - self.start)


@dataclass
class FusedRecords:
    """Records of several sources concatenated, with their names, sizes and mixing weights.

    A sequence of (image path, Sample) like a plain record list; `sampler(seed, epoch, start)`
    gives the weighted order of an epoch.
    """

    records: list[Record]
    names: list[str]
    sizes: list[int]
    weights: np.ndarray
    strategy: str = "default"
    mask_config: MaskConfig = field(default_factory=MaskConfig)
    summary: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.records)

    def __iter__(self) -> Iterator[Record]:
        return iter(self.records)

    def __getitem__(self, index: int) -> Record:
        return self.records[index]

    def source_of(self, index: int) -> str:
        """The source name of record `index`."""
        edges = np.cumsum(self.sizes)
        return self.names[int(np.searchsorted(edges, index, side="right"))]

    def sampler(self, seed: int, epoch: int, start: int = 0, length: int | None = None) -> WeightedSourceSampler:
        return WeightedSourceSampler(self.sizes, self.weights, seed, epoch, start, length)


def fuse(record_lists: Sequence[Sequence[Record]], names: Sequence[str], weights: Any = None,
         strategy: str = "default", index: MpiiIndex | None = None,
         mask_config: MaskConfig = MaskConfig()) -> FusedRecords:
    """Apply `strategy` to each source's records and concatenate them (in-memory sources)."""
    if len(record_lists) != len(names):
        raise ValueError(f"{len(record_lists)} record lists for {len(names)} names")
    check_strategy(strategy)
    w = parse_weights(weights, list(names))
    records: list[Record] = []
    sizes = []
    summary: dict[str, Any] = {}
    for name, recs in zip(names, record_lists):
        try:
            masked = apply_to_records(strategy, list(recs), index, mask_config)
        except ValueError as exc:
            raise UserError(f"{name}: {exc}") from None
        records.extend(masked)
        sizes.append(len(masked))
        summary[name] = _summary(masked)
    return FusedRecords(records, list(names), sizes, w, strategy, mask_config, summary)


def _summary(records: Sequence[Record]) -> dict[str, int]:
    out = {"samples": len(records), "masked": 0, "unannotated_people": 0, "ignore_regions": 0, "inverse": 0,
           "not_in_index": 0}
    for _, s in records:
        m = s.extra.get("masking") or {}
        if m.get("strategy") in PRIVILEGED_STRATEGIES:
            if m.get("status") == "masked":
                out["masked"] += 1
                out["unannotated_people"] += int(m.get("unannotated_people", 0))
                out["ignore_regions"] += len(m.get("regions", []))
            elif m.get("status") == "image not in the MPII index":
                out["not_in_index"] += 1
        elif m.get("strategy") == "inverse":
            out["inverse"] += 1
    return out
