"""Privileged masking of one MPII+NZL sample: ignore boxes over the people MPII lists and it leaves out.

`hand` model: one box per hand (`boxes.hand_box`); two-handed models (`hand-body-nzl`): the
person's whole-body box (`boxes.body_box`); people MPII gives no joints: `boxes.jointless_box`.
`privileged_random_sample` is the ablation's control: the same boxes at random places.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any, Sequence

import numpy as np

from pifhands.annotations.sample import Sample
from pifhands.masking.boxes import body_box, clip_box, hand_box, jointless_box, random_boxes_like
from pifhands.masking.config import MaskConfig
from pifhands.masking.joints import SIDES, joints_of
from pifhands.masking.matching import annotated_people, match_people
from pifhands.masking.mpii_index import MpiiIndex, MpiiPerson, image_key

__all__ = ["RANDOM_BOX_SALT", "masking_source", "is_mpii_frame", "with_changes", "privileged_regions",
           "privileged_sample", "privileged_random_sample"]

#: seeds the random places of `privileged-random`
RANDOM_BOX_SALT = 0x524E44  # "RND"


def with_changes(sample: Sample, **changes: Any) -> Sample:
    """A new Sample with some fields replaced (annotations list copied, `extra` copied and updated)."""
    extra = dict(sample.extra)
    extra.update(changes.pop("extra", {}))
    return replace(sample, annotations=list(sample.annotations), extra=extra, **changes)


def masking_source(sample: Sample) -> str:
    """'mpii-nzl', 'panoptic' or '' : which masking a sample's source calls for (synthetic twins included)."""
    from pifhands.datasets.registry import SYNTHETIC_NAMES

    src = SYNTHETIC_NAMES.get(sample.source, sample.source)
    return src if src in ("mpii-nzl", "panoptic") else ""


def is_mpii_frame(sample: Sample) -> bool:
    """Whether an MPII+NZL sample's frame comes from MPII (its `is_mpii` flag, or any instance's)."""
    if sample.extra.get("is_mpii") is not None:
        return bool(sample.extra["is_mpii"])
    return any(bool(a.extra.get("is_mpii")) for a in sample.annotations)


def _person_boxes(person: MpiiPerson, model: str, config: MaskConfig) -> list[tuple[str, np.ndarray | None]]:
    """(kind, box or None) for one unannotated MPII person: its hands (one-hand models) or its body."""
    if not person.has_joints:
        return [("person-without-joints", jointless_box(person, config))] if config.mask_jointless else []
    if not joints_of(model).sided:
        return [(f"{side}-hand", hand_box(person, side, config)) for side in SIDES]
    return [("body", body_box(person, config))]


def privileged_regions(sample: Sample, people: Sequence[MpiiPerson], config: MaskConfig = MaskConfig()
                       ) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """Ignore boxes (N, 4) for the MPII people of this image that the sample does not annotate.

    Returns the boxes and, per box, a JSON-clean record (which MPII person, which kind of box).
    """
    match, _ = match_people(annotated_people(sample), people, config)
    matched = {j for j in match if j is not None}
    boxes, info = [], []
    for j, person in enumerate(people):
        if j in matched:
            continue
        for kind, box in _person_boxes(person, sample.model, config):
            box = None if box is None else clip_box(box, sample.width, sample.height)
            if box is None:
                continue
            boxes.append(box)
            info.append({"mpii_person": j, "annorect_idx": person.annorect_idx, "kind": kind})
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4), info


def _check_model(model: str) -> None:
    joints = joints_of(model)
    if joints.wrist is None and not joints.sided:
        raise ValueError(f"privileged masking needs a model with wrists (a 'wrist', or 'left_wrist' and "
                         f"'right_wrist'), not {model!r}")


def privileged_sample(sample: Sample, index: MpiiIndex, config: MaskConfig = MaskConfig()) -> Sample:
    """One MPII+NZL sample with ignore boxes over the people MPII annotates and it does not.

    NZSL frames and frames the index does not hold come back unchanged (a copy) with
    `extra['masking']` saying why.
    """
    _check_model(sample.model)
    if not is_mpii_frame(sample):
        return with_changes(sample, extra={"masking": {"strategy": "privileged", "status": "not an MPII frame"}})
    key = image_key(sample.extra.get("mpii_image") or next(
        (a.extra.get("mpii_image") for a in sample.annotations if a.extra.get("mpii_image")), ""))
    people = index.get(key)
    if people is None:
        return with_changes(sample, extra={"masking": {"strategy": "privileged",
                                                       "status": "image not in the MPII index", "mpii_image": key}})
    boxes, info = privileged_regions(sample, people, config)
    return with_changes(sample, ignore_boxes=np.concatenate([sample.ignore_boxes, boxes]),
                        extra={"masking": {"strategy": "privileged", "status": "masked", "mpii_image": key,
                                           "mpii_people": len(people),
                                           "unannotated_people": len({r["mpii_person"] for r in info}),
                                           "regions": info}})


def privileged_random_sample(sample: Sample, index: MpiiIndex, config: MaskConfig = MaskConfig()) -> Sample:
    """The ablation's control: privileged masking's boxes, each moved to a random place of the image.

    The same number of boxes of the same sizes (so the same ignored area, up to overlaps), but
    wherever chance puts them instead of over the unannotated people. The places depend only on
    `config.random_seed` and the image id.
    """
    masked = privileged_sample(sample, index, config)
    info = masked.extra["masking"]
    added = masked.ignore_boxes[len(sample.ignore_boxes):]
    if info["status"] != "masked" or not len(added):
        return with_changes(masked, extra={"masking": dict(info, strategy="privileged-random")})
    rng = np.random.default_rng([int(config.random_seed), int(sample.image_id) & 0x7FFFFFFF, RANDOM_BOX_SALT])
    moved = random_boxes_like(added, sample.width, sample.height, rng)
    return with_changes(masked, ignore_boxes=np.concatenate([sample.ignore_boxes, moved]),
                        extra={"masking": dict(info, strategy="privileged-random",
                                               random_boxes=[[round(float(v), 2) for v in b] for b in moved])})
