"""Data fusion: several sources in one training set, mixed by weight, with a strategy applied.

A fused dataset is named by joining source names with '+' (`mpii-nzl+panoptic`,
`synthetic-mpii-nzl+synthetic-panoptic`). `load_training_records` reads every source from a data
root, builds MPII's complete annotation (the privileged information) from the companion MPII
folder when the strategy needs it, applies the strategy and returns a `FusedRecords`: one list of
(image path, Sample) with the sources one after the other, their sizes and their weights.

`WeightedSourceSampler` then draws each epoch a seeded order in which source s contributes
round(w_s * epoch length) items (largest remainders, so the counts add up exactly), each
source walking through its own per-epoch permutation (repeating it when oversampled), and the
whole sequence shuffled together. It yields `(index, item_seed)` pairs exactly like
`pifhands.training.datasets.EpochSampler`, and can start part-way into an epoch, so resumed runs see
the same batches.

    >>> from pifhands.masking.mixing import load_training_records, WeightedSourceSampler
    >>> fused = load_training_records("mpii-nzl+panoptic", "datasets", "hand-body-nzl", "train",
    ...                               strategy="fusion", weights="0.7,0.3")              # doctest: +SKIP
    >>> sampler = WeightedSourceSampler(fused.sizes, fused.weights, seed=0, epoch=0)    # doctest: +SKIP
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
from torch.utils.data import Sampler

from pifhands.errors import UserError
from pifhands.annotations.sample import Sample
from pifhands.masking.strategies import (PRIVILEGED_STRATEGIES, STRATEGIES, MaskConfig, MpiiIndex, apply_to_records, mpii_index)

LOG = logging.getLogger(__name__)

__all__ = ["split_dataset_name", "parse_weights", "mix_counts", "FusedRecords", "WeightedSourceSampler",
           "companion_mpii", "load_mpii_index", "load_training_records", "fuse"]

Record = tuple[Any, Sample]

#: the MPII set holding the complete body annotation of each MPII+NZL-like set's frames
COMPANIONS = {"mpii-nzl": "mpii", "synthetic-mpii-nzl": "synthetic-mpii"}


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
        if isinstance(weights, str):
            pairs = {}
            for item in weights.split(","):
                if "=" not in item:
                    raise UserError(f"--dataset-weights {weights!r}: mix NAME=W and plain numbers")
                k, v = item.split("=", 1)
                pairs[k.strip()] = v
        else:
            pairs = dict(weights)
        unknown = sorted(set(pairs) - set(names))
        if unknown:
            raise UserError(f"--dataset-weights names {', '.join(unknown)}, not among {', '.join(names)}")
        missing = [k for k in names if k not in pairs]
        if missing:
            raise UserError(f"--dataset-weights gives no weight for {', '.join(missing)}")
        w = np.array([_number(pairs[k], weights) for k in names])
    else:
        items = weights.split(",") if isinstance(weights, str) else list(weights)
        if len(items) != n:
            raise UserError(f"--dataset-weights has {len(items)} values for {n} sources ({', '.join(names)})")
        w = np.array([_number(v, weights) for v in items])
    if (w < 0).any() or not np.isfinite(w).all() or w.sum() <= 0:
        raise UserError(f"--dataset-weights {weights!r}: weights must be >= 0 with a positive sum")
    return w / w.sum()


def _number(value: Any, whole: Any) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise UserError(f"--dataset-weights {whole!r}: {value!r} is not a number") from None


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
    if strategy not in STRATEGIES:
        raise UserError(f"unknown strategy {strategy!r}: choose one of {', '.join(STRATEGIES)}")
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


def companion_mpii(name: str) -> str | None:
    """The MPII dataset whose complete annotation covers `name`'s frames ('mpii-nzl' -> 'mpii'), or None."""
    return COMPANIONS.get(name)


def load_mpii_index(folder: str | Path, dataset: str = "mpii", split: str | None = None) -> MpiiIndex:
    """MPII's complete body annotation in `folder` (a data-root folder of `mpii` or `synthetic-mpii`).

    Reads every annotation file there (only those whose name holds the split word when some
    do: the synthetic twins reuse file names across splits), the RELEASE .mat with all its
    images (`split='all'`), as `body-mpii`, with the annorects that have no joints.
    """
    from pifhands.datasets.registry import load_source, split_annotations

    folder = Path(folder)
    if not folder.exists():
        raise UserError(f"privileged masking needs MPII's complete annotation: {folder} does not exist "
                        f"(put {dataset} there, see datasets/README.md)")
    found = split_annotations(dataset, folder, split)
    samples: list[Sample] = []
    for path, fmt in found:
        options = {"split": "all"} if fmt == "mpii-mat" else {}
        samples.extend(load_source(dataset, path, "body-mpii", fmt, **options))
    return mpii_index(samples)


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
    if strategy not in STRATEGIES:
        raise UserError(f"unknown strategy {strategy!r}: choose one of {', '.join(STRATEGIES)}")
    root = Path(data_root)
    lists = []
    for name in names:
        recs = list(load_records(name, root / name, model, split))
        lists.append(recs[: n or None])
    index = None
    if strategy in PRIVILEGED_STRATEGIES + ("fusion",):
        index = {}
        for name in names:
            comp = companion_mpii(name)
            if comp is None:
                continue
            folder = Path(mpii_folder) if mpii_folder is not None else root / comp
            index.update(load_mpii_index(folder, comp, split))
        if strategy in PRIVILEGED_STRATEGIES and not any(companion_mpii(nm) for nm in names):
            LOG.warning("strategy %s: none of %s is an MPII+NZL-like set; nothing to mask", strategy, dataset)
    fused = fuse(lists, names, weights, strategy, index, mask_config)
    for name, s in fused.summary.items():
        LOG.info("%s (%s, %s): %s", name, split, strategy, ", ".join(f"{k} {v}" for k, v in s.items()))
    return fused
