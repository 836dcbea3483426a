"""`run_grid`: decode and score every threshold combination of a `GridSpec` on cached fields.

Three ways to reach a combination's predictions (see the package docstring):

- *shared growth*: one growth per image at the lowest seed threshold, finished once per seed
  threshold with instance and keypoint thresholds 0 and every instance kept; `derive` filters
  it to each (instance, keypoint) pair;
- *shared decoding*: where seeds are not visited in score order, one decoding per image and
  seed threshold at thresholds 0, filtered by `derive` (images whose decoding hit
  `max_instances` are decoded directly for instance thresholds the cap may have cut into);
- *exact*: every combination decoded directly.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

from pifhands.annotations.sample import Annotation, Sample
from pifhands.decoder import CompositeFieldDecoder, DecoderConfig, Grown
from pifhands.evaluation.coco import evaluate_oks, evaluate_oks_parts
from pifhands.evaluation.fieldcache import FieldCache, decode_entry, finish_entry, grow_entry
from pifhands.evaluation.grid.counts import match_counts
from pifhands.evaluation.grid.derivation import derive
from pifhands.evaluation.grid.spec import GridSpec
from pifhands.skeletons import KeypointModel

_COUNT_COLUMNS = ("duplicate_rate", "miss_rate", "false_positive_rate", "n_predictions", "n_duplicates", "n_gt",
                  "n_missed", "predictions_per_image")


def score_combination(samples: Sequence[Sample], predictions: Mapping[int, list[Annotation]], km: KeypointModel,
                      parts: bool = False, max_detections: int = 100) -> dict[str, Any]:
    """One row's metrics: OKS AP/AR (and `AP_<part>` with `parts`; None where a part cannot be
    scored), duplicate, miss and false-positive rates."""
    if parts:
        scored = evaluate_oks_parts(samples, predictions, km, max_detections=max_detections)
    else:
        scored = {"all": evaluate_oks(samples, predictions, km, max_detections=max_detections)}
    row = {k: scored["all"].get(k) for k in ("AP", "AP50", "AP75", "AR", "AP_small", "AP_large")}
    if parts:
        for name, idx in km.parts.items():
            if len(idx) != km.n_keypoints:
                row[f"AP_{name}"] = scored[name]["AP"] if name in scored else None
    counts = match_counts(samples, predictions, km, max_detections=max_detections)
    row.update({k: counts[k] for k in _COUNT_COLUMNS})
    return row


@dataclass
class _Run:
    """One grid run: the cache, the images, the fixed decoder knobs, and what the run has spent."""

    cache: FieldCache
    samples: list[Sample]
    keys: list[int]
    base: DecoderConfig
    parts: bool
    max_detections: int
    decode_seconds: float = 0.0
    metric_seconds: float = 0.0
    decodings: int = 0
    grown: dict[int, Grown | None] = field(default_factory=dict)

    def decoder(self, seed: float, instance: float, keypoint: float) -> CompositeFieldDecoder:
        """A decoder with these three thresholds and every other knob from `base`."""
        return CompositeFieldDecoder(self.cache.model, self.cache.stride, self.base.updated(
            seed_threshold=seed, instance_threshold=instance, keypoint_threshold=keypoint))


@dataclass
class _SeedDecodings:
    """What one seed threshold's combinations share: decodings at thresholds 0 per image, and
    the lowest score kept by those that reached `max_instances` (decoded directly below it)."""

    shared: dict[int, list[Annotation]] = field(default_factory=dict)
    capped: dict[int, float] = field(default_factory=dict)
    seconds: float = 0.0


def _cached_keys(cache: FieldCache, samples: Sequence[Sample]) -> list[int]:
    keys = [int(s.image_id) for s in samples]
    missing = [k for k in keys if k not in cache]
    if missing:
        raise KeyError(f"{len(missing)} images are not in the field cache (first: {missing[0]})")
    return keys


def _grow_shared(run: _Run, lowest_seed: float) -> dict[int, Grown | None]:
    """One growth per image at the lowest seed threshold; {} when some image's seeds were not
    visited in score order (then one growth does not serve every seed threshold, see `Grown`)."""
    t0 = time.perf_counter()
    decoder = run.decoder(lowest_seed, 0.0, 0.0)
    grown = {}
    for key in run.keys:
        grown[key] = grow_entry(run.cache, key, decoder)
        run.decodings += 1
    run.decode_seconds += time.perf_counter() - t0
    return grown if all(g is None or g.monotone for g in grown.values()) else {}


def _seed_decodings(run: _Run, seed: float, exact: bool) -> _SeedDecodings:
    """The decodings one seed threshold's combinations share (none when `exact`)."""
    out = _SeedDecodings()
    t0 = time.perf_counter()
    decoder = None if exact else run.decoder(seed, 0.0, 0.0)
    if run.grown:
        # finishing keeps every instance: `derive` applies the cap per combination, after its
        # thresholds, as a direct decoding would (fragment merging still takes part among the
        # `max_instances` strongest, as it does in a direct decoding)
        out.shared = {key: finish_entry(run.cache, key, decoder, run.grown[key], seed, keep_all=True)
                      for key in run.keys}
    elif not exact:
        for key in run.keys:
            out.shared[key] = decode_entry(run.cache, key, decoder)
            run.decodings += 1
            if len(out.shared[key]) >= run.base.max_instances:
                out.capped[key] = min(a.score for a in out.shared[key])
    out.seconds = time.perf_counter() - t0
    run.decode_seconds += out.seconds
    return out


def _combination_predictions(run: _Run, shared: _SeedDecodings, seed: float, instance: float, keypoint: float,
                             exact: bool) -> dict[int, list[Annotation]]:
    """Each image's predictions at one combination: derived from the shared decoding, or decoded directly."""
    direct = set(run.keys) if exact else {key for key, low in shared.capped.items() if instance <= low}
    decoder = run.decoder(seed, instance, keypoint) if direct else None
    predictions: dict[int, list[Annotation]] = {}
    for key in run.keys:
        if key in direct:
            predictions[key] = decode_entry(run.cache, key, decoder)
            run.decodings += 1
        else:
            predictions[key] = derive(shared.shared[key], instance, keypoint, run.cache.model, run.base.max_instances)
    return predictions


def _combination_row(run: _Run, shared: _SeedDecodings, seed: float, instance: float, keypoint: float,
                     exact: bool) -> dict[str, Any]:
    """The thresholds, metrics and seconds of one combination."""
    t0 = time.perf_counter()
    predictions = _combination_predictions(run, shared, seed, instance, keypoint, exact)
    t1 = time.perf_counter()
    row: dict[str, Any] = {"seed_threshold": seed, "instance_threshold": instance, "keypoint_threshold": keypoint}
    row.update(score_combination(run.samples, predictions, run.cache.model, run.parts, run.max_detections))
    t2 = time.perf_counter()
    row["decode_seconds"] = t1 - t0
    row["metric_seconds"] = t2 - t1
    run.decode_seconds += t1 - t0
    run.metric_seconds += t2 - t1
    return row


def run_grid(cache: FieldCache, samples: Sequence[Sample], spec: GridSpec, base_config: DecoderConfig | None = None,
             exact: bool = False, parts: bool = False, max_detections: int = 100,
             progress: Callable[[int], Any] | None = None) -> dict[str, Any]:
    """Decode and score every combination of `spec` on the cached fields of `samples`.

    Args:
        cache: a filled `FieldCache` (keys = the samples' image ids).
        base_config: `DecoderConfig` for every knob the grid does not vary.
        exact: decode every combination directly instead of sharing decodings.
        parts: also compute AP per part of the keypoint model (`AP_<part>` columns).
        progress: called as progress(total) -> a tqdm-like object with update(n) and close().

    Returns {"rows": [one dict per combination], "timing": {...}, "decodings": n} where each row
    holds the three thresholds and the metrics of the package docstring.
    """
    samples = list(samples)
    run = _Run(cache, samples, _cached_keys(cache, samples), base_config or DecoderConfig(), parts, max_detections)
    bar = progress(len(spec)) if progress else None
    rows: list[dict[str, Any]] = []
    try:
        if not exact:
            run.grown = _grow_shared(run, spec.seed_thresholds[0])
        for seed in spec.seed_thresholds:
            shared = _seed_decodings(run, seed, exact)
            pairs = itertools.product(spec.instance_thresholds, spec.keypoint_thresholds)
            for n, (instance, keypoint) in enumerate(pairs):
                row = _combination_row(run, shared, seed, instance, keypoint, exact)
                if n == 0:  # the shared decodings are counted with the seed threshold's first row
                    row["decode_seconds"] += shared.seconds
                rows.append(row)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return {"rows": rows, "decodings": run.decodings, "images": len(run.keys), "combinations": len(spec),
            "exact": bool(exact), "base_decoder": run.base.to_dict(),
            "timing": {"decode_seconds": run.decode_seconds, "metric_seconds": run.metric_seconds}}
