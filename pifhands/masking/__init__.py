"""Masking strategies for partially annotated sources: no loss where a source says nothing.

MPII+NZL annotates only some people of its MPII frames, Panoptic only right hands. The strategies
(the thesis, chapter 5.4; docs/masking.md) turn such regions into ignore regions:

- `default`: the samples as they come;
- `privileged` (privileged masking): ignore boxes over the people that MPII's complete annotation
  of the same image lists and MPII+NZL leaves out (`privileged-random`: the same boxes at random
  places, the ablation's control);
- `fusion`: privileged masking on MPII+NZL plus *inverse masking* on Panoptic (loss only inside a
  box around each annotated hand, only for the types Panoptic annotates), the sources mixed by weight.

Modules: `config` (names, `MaskConfig`), `joints` (the joints read, by keypoint name),
`mpii_index` (MPII's complete annotation), `matching` (who is who), `boxes`, `privileged`,
`inverse`, `strategies` (by name), `mixing` (weights, sampler, `fuse`), `loading` (from a data
root), `inspection` (no-loss pixels, hand-box checks). Every function is pure: input samples are
never modified and what a strategy did is in `sample.extra['masking']`.

    >>> from pifhands.masking import apply_strategy, load_mpii_index
    >>> from pifhands.datasets.registry import load_source
    >>> nzl = load_source("mpii-nzl", "datasets/mpii-nzl/hand_labels", "hand")              # doctest: +SKIP
    >>> masked = apply_strategy("privileged", nzl, load_mpii_index("datasets/mpii"))       # doctest: +SKIP
    >>> masked[0].extra["masking"]["unannotated_people"]                                    # doctest: +SKIP
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it (imported on first use: mixing needs torch)
_PUBLIC = {
    "PRIVILEGED_STRATEGIES": "pifhands.masking.config",
    "STRATEGIES": "pifhands.masking.config",
    "MaskConfig": "pifhands.masking.config",
    "ignored_pixels": "pifhands.masking.inspection",
    "OutsideBoxesMask": "pifhands.masking.inverse",
    "load_training_records": "pifhands.masking.loading",
    "FusedRecords": "pifhands.masking.mixing",
    "WeightedSourceSampler": "pifhands.masking.mixing",
    "fuse": "pifhands.masking.mixing",
    "parse_weights": "pifhands.masking.mixing",
    "MpiiIndex": "pifhands.masking.mpii_index",
    "MpiiPerson": "pifhands.masking.mpii_index",
    "load_mpii_index": "pifhands.masking.mpii_index",
    "apply_strategy": "pifhands.masking.strategies",
    "apply_to_records": "pifhands.masking.strategies",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
