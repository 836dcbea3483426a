"""The joints masking reads, found by keypoint name in a keypoint model (never by slot number).

Masking needs a person's wrists and elbows (to place hand boxes and to match people across two
annotations of an image) and, for figures and Panoptic's right hands, the keypoints of each
hand. The names come from the tables below; `joints_of(model)` looks them up once in the
model's keypoint names, so any model that uses the same names (a JSON model included) works.

    >>> j = joints_of("hand-body-nzl")
    >>> j.arm("right", "wrist"), j.arm("left", "elbow"), j.sided
    (21, 42, True)
    >>> joints_of("hand").wrist, joints_of("hand").sided
    (0, False)
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.builtin import HAND_NAMES, NZL_ARM_NAMES

__all__ = ["SIDES", "ARM_NAMES", "HAND_WRIST", "NAME_GROUPS", "ModelJoints", "joints_of"]

#: the two sides of a person, in the order masking visits them
SIDES = ("left", "right")
#: side -> joint -> keypoint name, for models whose joints carry a side (two hands, bodies)
ARM_NAMES = {side: {"wrist": f"{side}_wrist", "elbow": f"{side}_elbow"} for side in SIDES}
#: the wrist of a one-hand model (the hand's side comes from its annotation's `is_left`)
HAND_WRIST = "wrist"
#: regions of a person by the names of their keypoints, as figures name them
NAME_GROUPS = {
    "left hand": tuple(f"left_{n}" for n in HAND_NAMES),
    "right hand": tuple(f"right_{n}" for n in HAND_NAMES),
    "arms": NZL_ARM_NAMES,
}


@dataclass(frozen=True)
class ModelJoints:
    """Slots of the joints masking reads in one keypoint model (only those the model names)."""

    n_keypoints: int
    wrist: int | None = None  # a one-hand model's wrist
    arms: dict[str, dict[str, int]] = field(default_factory=dict)  # side -> joint -> slot
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # NAME_GROUPS entry -> its slots

    @property
    def sided(self) -> bool:
        """Whether the model's wrists carry a side (a two-handed or body model)."""
        return any("wrist" in joints for joints in self.arms.values())

    def arm(self, side: str, joint: str) -> int | None:
        """The slot of one side's 'wrist' or 'elbow', or None when the model has no such joint."""
        return self.arms.get(side, {}).get(joint)

    def group_mask(self, group: str) -> np.ndarray:
        """(K,) bool: the keypoints of one NAME_GROUPS region (all False when the model has none)."""
        mask = np.zeros(self.n_keypoints, dtype=bool)
        mask[self.groups.get(group, [])] = True
        return mask


def _find(model: KeypointModel) -> ModelJoints:
    slot = {name: i for i, name in enumerate(model.keypoints)}
    arms = {side: {j: slot[n] for j, n in names.items() if n in slot} for side, names in ARM_NAMES.items()}
    groups = {g: np.array([slot[n] for n in names if n in slot], dtype=np.int64) for g, names in NAME_GROUPS.items()}
    return ModelJoints(n_keypoints=len(model.keypoints), wrist=slot.get(HAND_WRIST),
                       arms={side: j for side, j in arms.items() if j},
                       groups={g: s for g, s in groups.items() if len(s)})


@lru_cache(maxsize=None)
def _by_name(name: str) -> ModelJoints:
    return _find(get_model(name))


def joints_of(model: str | KeypointModel) -> ModelJoints:
    """The joints masking reads in a model given by name, JSON file or `KeypointModel`."""
    if isinstance(model, KeypointModel):
        return _find(model)
    return _by_name(str(model))
