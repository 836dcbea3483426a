"""The joints masking reads, as the keypoint model's anatomy names them (never by slot number).

Masking needs a person's wrists and elbows (to place hand boxes and to match people across two
annotations of an image) and, for figures and Panoptic's right hands, the keypoints of each
hand. `joints_of(model)` takes them from the model's anatomy (`skeletons.anatomy`: arms and
hand joints by name), so any model that uses the same names (a JSON model included) works.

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
from pifhands.skeletons.anatomy import SIDES

__all__ = ["SIDES", "GROUP_NAMES", "ModelJoints", "joints_of"]

#: the regions of a person figures name: label -> which of the anatomy's keypoint sets it is
GROUP_NAMES = {"left hand": "left", "right hand": "right", "arms": "arms"}


@dataclass(frozen=True)
class ModelJoints:
    """Slots of the joints masking reads in one keypoint model (only those the model names)."""

    n_keypoints: int
    wrist: int | None = None  # a one-hand model's wrist
    arms: dict[str, dict[str, int]] = field(default_factory=dict)  # side -> joint -> slot
    groups: dict[str, np.ndarray] = field(default_factory=dict)  # GROUP_NAMES entry -> its slots

    @property
    def sided(self) -> bool:
        """Whether the model's wrists carry a side (a two-handed or body model)."""
        return any("wrist" in joints for joints in self.arms.values())

    def arm(self, side: str, joint: str) -> int | None:
        """The slot of one side's 'wrist' or 'elbow', or None when the model has no such joint."""
        return self.arms.get(side, {}).get(joint)

    def group_mask(self, group: str) -> np.ndarray:
        """(K,) bool: the keypoints of one GROUP_NAMES region (all False when the model has none)."""
        mask = np.zeros(self.n_keypoints, dtype=bool)
        mask[self.groups.get(group, [])] = True
        return mask


def _find(model: KeypointModel) -> ModelJoints:
    anatomy = model.anatomy
    arms = {}
    for side in SIDES:
        arm = anatomy.arm(side)
        joints = {} if arm is None else {j: s for j, s in (("wrist", arm.wrist), ("elbow", arm.elbow)) if s is not None}
        if joints:
            arms[side] = joints
    sets = {**anatomy.hand_joints, "arms": anatomy.arm_joints}
    groups = {g: np.array(sets.get(key, ()), dtype=np.int64) for g, key in GROUP_NAMES.items()}
    unsided = anatomy.arm(None)
    return ModelJoints(n_keypoints=model.n_keypoints, wrist=None if unsided is None else unsided.wrist, arms=arms,
                       groups={g: s for g, s in groups.items() if len(s)})


@lru_cache(maxsize=None)
def _by_name(name: str) -> ModelJoints:
    return _find(get_model(name))


def joints_of(model: str | KeypointModel) -> ModelJoints:
    """The joints masking reads in a model given by name, JSON file or `KeypointModel`."""
    if isinstance(model, KeypointModel):
        return _find(model)
    return _by_name(str(model))
