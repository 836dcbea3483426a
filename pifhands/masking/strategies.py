"""The training strategies by name, over lists of samples (or training records).

- `default`: the samples as they come.
- `privileged`: privileged masking (`masking.privileged`) on MPII+NZL samples; `privileged-random`
  the ablation's control.
- `fusion`: privileged masking on MPII+NZL samples plus inverse masking (`masking.inverse`) on
  Panoptic samples; mixing the sources by weight is `masking.mixing`'s job.

Each strategy acts on the samples of its source (synthetic twins included) and passes the others
through; inputs are never modified.

    >>> masked = apply_strategy("privileged", nzl_samples, mpii_index)    # doctest: +SKIP
"""
from __future__ import annotations

import logging
from typing import Any, Iterable, Sequence

from pifhands.annotations.sample import Sample
from pifhands.masking.config import PRIVILEGED_STRATEGIES, STRATEGIES, MaskConfig
from pifhands.masking.inverse import OutsideBoxesMask, inverse_mask_sample
from pifhands.masking.mpii_index import MpiiIndex
from pifhands.masking.privileged import (is_mpii_frame, masking_source, privileged_random_sample,
                                         privileged_sample)

# kept importable from here for the callers of the one-module layout (pifhands.training.recipe,
# pifhands.training.records, pifhands.cli.train)
from pifhands.masking.mpii_index import MpiiPerson  # noqa: F401

LOG = logging.getLogger(__name__)

__all__ = ["default", "privileged", "inverse_masking", "fusion", "apply_strategy", "apply_to_records",
           "STRATEGIES", "PRIVILEGED_STRATEGIES", "MaskConfig", "OutsideBoxesMask"]


def default(samples: Iterable[Sample]) -> list[Sample]:
    """The samples as they come (a new list, the same objects)."""
    return list(samples)


def privileged(samples: Iterable[Sample], index: MpiiIndex, config: MaskConfig = MaskConfig(),
               randomised: bool = False) -> list[Sample]:
    """Privileged masking on the MPII+NZL samples; other sources pass unchanged.

    `randomised`: the control `privileged-random` (`privileged_random_sample`) instead.
    """
    out = []
    n_frames = n_found = 0
    one = privileged_random_sample if randomised else privileged_sample
    for s in samples:
        if masking_source(s) == "mpii-nzl":
            s2 = one(s, index, config)
            status = s2.extra["masking"]["status"]
            n_frames += status != "not an MPII frame"
            n_found += status == "masked"
            out.append(s2)
        else:
            out.append(s)
    if n_frames and n_found < n_frames:
        LOG.warning("privileged masking: %d of %d MPII frames are not in the MPII index (left unmasked)",
                    n_frames - n_found, n_frames)
    return out


def inverse_masking(samples: Iterable[Sample], config: MaskConfig = MaskConfig()) -> list[Sample]:
    """Inverse masking on the Panoptic samples; other sources pass unchanged."""
    return [inverse_mask_sample(s, config) if masking_source(s) == "panoptic" else s for s in samples]


def fusion(samples: Iterable[Sample], index: MpiiIndex | None, config: MaskConfig = MaskConfig()) -> list[Sample]:
    """Privileged masking on MPII+NZL samples and inverse masking on Panoptic samples."""
    samples = list(samples)
    if index is None:
        index = {}
    return inverse_masking(privileged(samples, index, config), config)


def apply_strategy(name: str, samples: Iterable[Sample], index: MpiiIndex | None = None,
                   config: MaskConfig = MaskConfig()) -> list[Sample]:
    """Apply strategy `name` ('default', 'privileged', 'fusion', or the control 'privileged-random') to samples.

    `index` (from `mpii_index`) is required by 'privileged' and 'fusion' when the samples hold
    MPII+NZL frames from MPII.
    """
    samples = list(samples)
    if name == "default":
        return default(samples)
    if name not in STRATEGIES:
        raise ValueError(f"unknown strategy {name!r}: choose one of {', '.join(STRATEGIES)}")
    needs_index = any(masking_source(s) == "mpii-nzl" and is_mpii_frame(s) for s in samples)
    if needs_index and index is None:
        raise ValueError(f"strategy {name!r} needs MPII's complete annotation (an MpiiIndex) for the MPII+NZL "
                         "frames taken from MPII")
    if name in PRIVILEGED_STRATEGIES:
        return privileged(samples, index or {}, config, randomised=name == "privileged-random")
    return fusion(samples, index, config)


def apply_to_records(name: str, records: Sequence[tuple[Any, Sample]], index: MpiiIndex | None = None,
                     config: MaskConfig = MaskConfig()) -> list[tuple[Any, Sample]]:
    """The same on training records (image reference, Sample): the references are kept."""
    samples = apply_strategy(name, [s for _, s in records], index, config)
    return [(ref, s) for (ref, _), s in zip(records, samples)]
