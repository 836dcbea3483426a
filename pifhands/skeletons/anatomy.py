"""Which joints of a keypoint model form each hand and arm, read from its names and parts as plain data.

Every stage that needs a model's hands asks here (`KeypointModel.hands()`, `.hand(side)`,
`.arm(side)`, `.anatomy`), so the rules below are the only place they are written:

- A part is a hand when its keypoint names, with one common prefix removed, are the 21 names of
  the `hand` model (`HAND_NAMES`) in any order; the hand's root may be named `wrist` or
  `hand_root` (COCO-WholeBody's name for a hand's own wrist point beside the body's wrist).
  `Hand.joints[i]` is the model index of hand joint i in `hand` order: the wrist, then per finger
  (thumb, index, middle, ring, little) joints 1 to 4 from base to tip (MCP, PIP, DIP, tip; for
  the thumb CMC, MCP, IP, tip). The hand's side is the one its part's name starts with
  (`left...` / `right...`), else the one its prefix starts with, else None (the `hand` model does
  not say which hand it is); its elbow and shoulder are the keypoints named prefix + `elbow` /
  `shoulder` when the model has them.
- An arm is a side's `wrist`, `elbow` and `shoulder` by name (`left_wrist`, ...; the unprefixed
  names give the side-less arm), whatever parts they sit in: a body model without hands has
  arms too.
- `hand_joints[side]`: every keypoint named side + `_` + a hand joint name (a subset of a hand is
  enough); `arm_joints`: the elbows and shoulders that carry a side.

The palm centre is 0.5 (wrist + middle MCP); chirality is the sign of
det[index MCP - wrist, little MCP - wrist, thumb tip - wrist] in the camera frame (x right, y
down, z away from the camera): +1 for a right hand, -1 for a left one.

    >>> from pifhands.skeletons import get_model
    >>> [(h.part, h.side, h.wrist, h.elbow) for h in get_model("hand-body-nzl").hands()]
    [('left_hand', 'left', 0, 42), ('right_hand', 'right', 21, 43)]
    >>> get_model("body-mpii").hands(), get_model("body-mpii").arm("left").wrist
    ((), 15)
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from pifhands.skeletons.builtin import FINGERS, HAND_NAMES

__all__ = ["SIDES", "HAND_ROOT_NAMES", "FINGER_JOINTS", "LEFT_MIRROR", "VIEWER_Z_TO_CAMERA",
           "Hand", "Arm", "Anatomy", "read_anatomy",
           "hand_order", "palm_centre", "chirality", "handedness"]

#: the two sides, in the order arms and `hand_joints` list them
SIDES = ("left", "right")
#: the names a hand's root joint (role `wrist`) may carry after the hand's prefix
HAND_ROOT_NAMES = ("wrist", "hand_root")
#: the joints of each finger chain, base to tip (1 to 4), by the role names of `Hand.finger_joint`
FINGER_JOINTS = ("mcp", "pip", "dip", "tip")
#: a left hand is a right hand mirrored in x (camera frame)
LEFT_MIRROR = (-1.0, 1.0, 1.0)
#: a frame whose z points towards the viewer (x right, y down) to the camera frame (z away from it):
#: a mirror, so a hand built in such a frame keeps its chirality in the camera frame only through it
VIEWER_Z_TO_CAMERA = (1.0, 1.0, -1.0)
_ARM_ROLES = ("wrist", "elbow", "shoulder")


@dataclass(frozen=True)
class Hand:
    """One hand of a model: `joints[i]` is the model index of hand joint i (`hand` order, see the module doc)."""

    part: str
    side: str | None
    joints: tuple[int, ...]
    elbow: int | None = None
    shoulder: int | None = None

    @property
    def index(self) -> np.ndarray:
        """(21,) int64 model indices of the hand's joints in `hand` order."""
        return np.asarray(self.joints, dtype=np.int64)

    @property
    def wrist(self) -> int:
        """Model index of the hand's wrist (its root)."""
        return self.joints[0]

    def joint(self, role: str) -> int:
        """Model index of one hand joint by its `hand` name ('wrist', 'thumb1' ... 'little4')."""
        try:
            return self.joints[HAND_NAMES.index(role)]
        except ValueError:
            raise KeyError(f"{role!r} is not a hand joint (one of {', '.join(HAND_NAMES)})") from None

    def finger(self, name: str) -> tuple[int, ...]:
        """Model indices of one finger's chain, base to tip ('thumb', 'index', 'middle', 'ring', 'little')."""
        if name not in FINGERS:
            raise KeyError(f"{name!r} is not a finger (one of {', '.join(FINGERS)})")
        f = FINGERS.index(name)
        return self.joints[1 + 4 * f: 5 + 4 * f]

    def finger_joint(self, which: str) -> tuple[int, ...]:
        """Model indices of one joint of every finger, thumb to little ('mcp', 'pip', 'dip', 'tip')."""
        if which not in FINGER_JOINTS:
            raise KeyError(f"{which!r} is not a finger joint (one of {', '.join(FINGER_JOINTS)})")
        j = FINGER_JOINTS.index(which)
        return tuple(self.joints[1 + 4 * f + j] for f in range(len(FINGERS)))

    @property
    def chains(self) -> dict[str, tuple[int, ...]]:
        """Finger name -> its chain of model indices, base to tip."""
        return {f: self.finger(f) for f in FINGERS}

    @property
    def palm(self) -> tuple[int, int]:
        """Model indices of the wrist and the middle MCP, whose midpoint is the palm centre."""
        return self.joints[0], self.joint("middle1")

    def reindexed(self, order: Sequence[int]) -> "Hand":
        """The same hand in an array that holds the model's keypoints `order` (e.g. a part, or the hand itself)."""
        pos = {int(k): i for i, k in enumerate(order)}
        missing = [k for k in self.joints if k not in pos]
        if missing:
            raise KeyError(f"hand {self.part!r}: keypoints {missing} are not among the given ones")
        return replace(self, joints=tuple(pos[k] for k in self.joints), elbow=pos.get(self.elbow),
                       shoulder=pos.get(self.shoulder))

    def local(self) -> "Hand":
        """The hand in an array cut to its own joints (`points[..., hand.index, :]`): joints 0..20."""
        return self.reindexed(self.joints)


@dataclass(frozen=True)
class Arm:
    """One side's wrist, elbow and shoulder by name (model indices; None where the model has no such joint)."""

    side: str | None
    wrist: int | None = None
    elbow: int | None = None
    shoulder: int | None = None


@dataclass(frozen=True)
class Anatomy:
    """A model's hands (in the order of its parts), its arms and its keypoints by side (see the module doc)."""

    hands: tuple[Hand, ...] = ()
    arms: tuple[Arm, ...] = ()
    hand_joints: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    arm_joints: tuple[int, ...] = ()

    def hand(self, side: str | None) -> Hand | None:
        """The first hand of that side (None: the first side-less hand), or None when there is none."""
        return next((h for h in self.hands if h.side == side), None)

    def arm(self, side: str | None) -> Arm | None:
        """The arm of that side (None: the side-less `wrist`/`elbow`/`shoulder`), or None when there is none."""
        return next((a for a in self.arms if a.side == side), None)

    @property
    def sided(self) -> bool:
        """Whether the model's hands carry a side."""
        return any(h.side is not None for h in self.hands)


def _side_of(name: str) -> str | None:
    low = name.lower()
    return next((s for s in SIDES if low.startswith(s)), None)


def _hand_prefix(names: Sequence[str]) -> str | None:
    """The common prefix that turns a part's names into the 21 hand joint names, or None."""
    if len(names) != len(HAND_NAMES):
        return None
    roots = [(n, r) for n in names for r in HAND_ROOT_NAMES if n.endswith(r)]
    if len(roots) != 1:
        return None
    name, root = roots[0]
    prefix = name[: len(name) - len(root)]
    rest = sorted(n[len(prefix):] if n.startswith(prefix) else n for n in names if n != name)
    return prefix if rest == sorted(HAND_NAMES[1:]) else None


def read_anatomy(keypoints: Sequence[str], parts: Mapping[str, Sequence[int]]) -> Anatomy:
    """A model's anatomy from its keypoint names and parts (index lists), by the rules of the module doc."""
    slot = {n: i for i, n in enumerate(keypoints)}
    hands = []
    for part, idx in parts.items():
        names = [keypoints[i] for i in idx]
        prefix = _hand_prefix(names)
        if prefix is None:
            continue
        by_role = {}
        for i, n in zip(idx, names):
            role = n[len(prefix):]
            by_role["wrist" if role in HAND_ROOT_NAMES else role] = int(i)
        side = _side_of(part) or _side_of(prefix)
        hands.append(Hand(part=part, side=side, joints=tuple(by_role[r] for r in HAND_NAMES),
                          elbow=slot.get(prefix + "elbow"), shoulder=slot.get(prefix + "shoulder")))
    arms = []
    for side in SIDES + (None,):
        prefix = "" if side is None else f"{side}_"
        found = {r: slot.get(prefix + r) for r in _ARM_ROLES}
        if any(v is not None for v in found.values()):
            arms.append(Arm(side=side, **found))
    hand_joints = {side: tuple(slot[f"{side}_{n}"] for n in HAND_NAMES if f"{side}_{n}" in slot) for side in SIDES}
    arm_joints = tuple(slot[f"{side}_{r}"] for r in ("elbow", "shoulder") for side in SIDES if f"{side}_{r}" in slot)
    return Anatomy(hands=tuple(hands), arms=tuple(arms), hand_joints={s: j for s, j in hand_joints.items() if j},
                   arm_joints=arm_joints)


def hand_order(side: str | None = None) -> Hand:
    """A hand in an array of its own 21 joints in `hand` order (what the lifter and the zoom network hold)."""
    return Hand(part="hand", side=side, joints=tuple(range(len(HAND_NAMES))))


def palm_centre(points: np.ndarray, hand: Hand) -> np.ndarray:
    """0.5 (wrist + middle MCP) of points (..., K, D) indexed like `hand` -> (..., D)."""
    wrist, middle = hand.palm
    points = np.asarray(points)
    return 0.5 * (points[..., wrist, :] + points[..., middle, :])


def chirality(joints: np.ndarray, hand: Hand) -> np.ndarray:
    """Sign of det[index MCP - wrist, little MCP - wrist, thumb tip - wrist] per hand, (N, K, 3) -> (N,):
    +1 right, -1 left in the camera frame (0 degenerate, NaN where a joint is not finite)."""
    joints = np.asarray(joints, dtype=np.float64)
    w, i, little, t = hand.wrist, hand.joint("index1"), hand.joint("little1"), hand.joint("thumb4")
    m = np.stack([joints[:, i] - joints[:, w], joints[:, little] - joints[:, w], joints[:, t] - joints[:, w]], axis=1)
    with np.errstate(invalid="ignore"):
        return np.sign(np.linalg.det(m))


def handedness(points: np.ndarray, hand: Hand) -> str | None:
    """'right' or 'left' from one hand's 3D joints (K, 3) in the camera frame by `chirality`; None if undecided."""
    sign = float(chirality(np.asarray(points, dtype=np.float64)[None], hand)[0])
    if not np.isfinite(sign) or sign == 0:
        return None
    return "right" if sign > 0 else "left"
