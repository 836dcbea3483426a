"""Where a hand should be, from the arm that holds it: the estimated hand box.

Used by privileged masking (`pifhands.masking.boxes`) for people a hand set leaves out, and by
the COCO-WholeBody adapter for hands its annotators marked invalid (regions without loss in
training: ignore boxes there, `Sample.unlabelled_boxes` here).
The rule and its measured coverage are in docs/masking.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

@dataclass(frozen=True)
class HandBoxRule:
    """A square centred on the wrist moved along the elbow -> wrist direction by `hand_shift`
    forearm lengths, with side `hand_side` forearm lengths; without an elbow: centred on the
    wrist, side `hand_side_head` head sizes (0.6 x head-box diagonal), else `hand_side_person`
    person heights (200 px x MPII scale). Sides are at least `min_side` px."""

    hand_shift: float = 0.5
    hand_side: float = 1.6
    hand_side_head: float = 2.2
    hand_side_person: float = 0.4
    min_side: float = 8.0


def square(centre: np.ndarray, side: float) -> np.ndarray:
    """x, y, w, h of a square around a centre."""
    return np.array([centre[0] - side / 2, centre[1] - side / 2, side, side])


def estimate_hand_box(wrist: np.ndarray, elbow: np.ndarray | None = None, head_size: float | None = None,
                      person_scale: float | None = None, rule: HandBoxRule = HandBoxRule()) -> np.ndarray:
    """The estimated box (x, y, w, h) of the hand at this wrist (see `HandBoxRule`)."""
    wrist = np.asarray(wrist, dtype=np.float64)[:2]
    if elbow is not None:
        forearm = wrist - np.asarray(elbow, dtype=np.float64)[:2]
        length = float(np.linalg.norm(forearm))
        if length > 0:
            return square(wrist + rule.hand_shift * forearm, max(rule.hand_side * length, rule.min_side))
    if head_size:
        return square(wrist, max(rule.hand_side_head * head_size, rule.min_side))
    if person_scale:
        return square(wrist, max(rule.hand_side_person * 200.0 * person_scale, rule.min_side))
    return square(wrist, rule.min_side)
