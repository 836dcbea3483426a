"""The strategies' names and every constant of masking (`MaskConfig`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from pifhands.annotations.handbox import HandBoxRule

__all__ = ["STRATEGIES", "PRIVILEGED_STRATEGIES", "MaskConfig"]

#: the masking strategies by name; `privileged-random` is the ablation's control (the privileged
#: boxes' sizes at random places)
STRATEGIES = ("default", "privileged", "fusion", "privileged-random")
#: the strategies that mask MPII+NZL frames by privileged masking alone (they need the MPII index)
PRIVILEGED_STRATEGIES = ("privileged", "privileged-random")


@dataclass(frozen=True)
class MaskConfig:
    """Every constant of the masking strategies (docs/masking.md gives their measured effect).

    Hand box (`hand` model, privileged): a square, centred on the wrist moved along the
    elbow -> wrist direction by `hand_shift` forearm lengths, with side `hand_side` forearm
    lengths; without a labelled elbow: centred on the wrist, side `hand_side_head` head sizes
    (MPII's PCKh head size, 0.6 x head-box diagonal); without either: `hand_side_person`
    person heights (200 px x MPII scale). Sides are at least `min_side` px.

    Whole-body box (`hand-body-nzl`, privileged): the box of all labelled joints, padded on
    every side by `body_pad` head sizes (without a head size: `body_pad_share` of its longer
    side). Hands reach beyond the wrists by about one head size.

    People without any joint in MPII (annorects with only objpos / scale / head box;
    `mask_jointless`): a box `jointless_width` x `jointless_height` person heights around
    objpos (else one hanging from the head box), for both models, since their hands could be
    anywhere on them.

    Inverse masking (fusion, Panoptic): the supervised box around each annotated hand is the
    box of its labelled keypoints padded by `inverse_pad` of its longer side, at least
    `inverse_min_pad` px (16 px: two stride-8 cells, more than the 1.5-cell reach of a
    keypoint's positive patch, so that at training scales >= 0.75 the hand's own positives lie
    inside its box; the encoder keeps positives supervised wherever they fall).

    Matching: `head_iou` (head-box IoU that makes two people the same), `wrist_match`
    (wrist distance, in head sizes, for the last-resort match; `wrist_match_px` when no head
    size is known).

    Control (`privileged-random`): `random_seed` seeds where the boxes of the same sizes go.
    """

    hand_shift: float = HandBoxRule.hand_shift
    hand_side: float = HandBoxRule.hand_side
    hand_side_head: float = HandBoxRule.hand_side_head
    hand_side_person: float = HandBoxRule.hand_side_person
    min_side: float = HandBoxRule.min_side
    body_pad: float = 1.0
    body_pad_share: float = 0.15
    mask_jointless: bool = True
    jointless_width: float = 0.8
    jointless_height: float = 1.1
    inverse_pad: float = 0.25
    inverse_min_pad: float = 16.0
    head_iou: float = 0.3
    wrist_match: float = 0.5
    wrist_match_px: float = 30.0
    random_seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "MaskConfig":
        return cls(**dict(data or {}))

    def hand_box_rule(self) -> HandBoxRule:
        """The hand-box constants as `pifhands.annotations.handbox` takes them."""
        return HandBoxRule(self.hand_shift, self.hand_side, self.hand_side_head, self.hand_side_person,
                           self.min_side)
