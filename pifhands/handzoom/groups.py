"""Which keypoints of a keypoint model form a hand, read from the model's own data.

A part of the model is a hand when its keypoint names, with one common prefix removed, are the
21 names of the `hand` model in any order (`left_wrist`, `left_thumb1`, ...). The forearm joint
that the hand box falls back on is the keypoint named prefix + `elbow` when the model has it.
Nothing here names a particular model: a user's model with `l_wrist`, `l_thumb1`, ... parts
gets the zoom stage too.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pifhands.skeletons import KeypointModel
from pifhands.skeletons.builtin import HAND_NAMES


@dataclass(frozen=True)
class HandGroup:
    """One hand of a model: `joints[i]` is the model index of hand joint i (`hand` order)."""

    part: str
    joints: tuple[int, ...]
    elbow: int | None = None

    @property
    def index(self) -> np.ndarray:
        return np.asarray(self.joints, dtype=np.int64)


def _prefix(names: list[str]) -> str | None:
    wrist = [n for n in names if n.endswith("wrist")]
    if len(wrist) != 1:
        return None
    prefix = wrist[0][: -len("wrist")]
    if sorted(n[len(prefix):] if n.startswith(prefix) else n for n in names) != sorted(HAND_NAMES):
        return None
    return prefix


def hand_groups(model: KeypointModel) -> list[HandGroup]:
    """The hands of a model, in the order of its parts (empty for a model without hands)."""
    groups = []
    for part, idx in model.parts.items():
        names = [model.keypoints[i] for i in idx]
        prefix = _prefix(names)
        if prefix is None:
            continue
        by_name = {model.keypoints[i][len(prefix):]: i for i in idx}
        elbow_name = prefix + "elbow"
        elbow = model.keypoints.index(elbow_name) if elbow_name in model.keypoints else None
        groups.append(HandGroup(part, tuple(by_name[n] for n in HAND_NAMES), elbow))
    return groups
