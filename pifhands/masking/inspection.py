"""Checks and figures of masking: the no-loss pixels of a sample, and how well the hand box holds real hands."""
from __future__ import annotations

from typing import Any, Iterable

import numpy as np

from pifhands.annotations.regions import ignored_region
from pifhands.annotations.sample import Annotation, Sample
from pifhands.masking.boxes import hand_box
from pifhands.masking.config import MaskConfig
from pifhands.masking.joints import joints_of
from pifhands.masking.matching import annotated_people
from pifhands.masking.mpii_index import MPII_MODEL, MpiiPerson

__all__ = ["ignored_pixels", "stand_in_people", "hand_contained", "hand_box_check"]


def ignored_pixels(sample: Sample) -> np.ndarray:
    """(height, width) bool: the pixels the sample's ignore boxes and ignore mask leave without loss.

    The rasteriser the encoder uses (`pifhands.annotations.regions`) at stride 1; for figures and checks.
    """
    return ignored_region(sample.ignore_boxes, sample.ignore_mask, (int(sample.height), int(sample.width)))


def stand_in_people(sample: Sample) -> list[MpiiPerson]:
    """MPII-side stand-ins for the people a sample annotates (wrists, elbows, head box / size).

    For checks of the box rules on real annotated hands (docs/masking.md, `show-masks
    --hold-out`): the people are treated as if MPII listed them and MPII+NZL did not.
    """
    mpii = joints_of(MPII_MODEL)
    out = []
    for p in annotated_people(sample):
        body = np.zeros((mpii.n_keypoints, 3))
        for joint, found in (("wrist", p.wrists), ("elbow", p.elbows)):
            for side, xy in found.items():
                slot = mpii.arm(side, joint)
                if slot is not None:
                    body[slot] = (*xy, 2.0)
        out.append(MpiiPerson(body=body, head_box=p.head_box, head_size=p.head_size))
    return out


def hand_contained(box: np.ndarray, hand: Annotation | np.ndarray) -> bool:
    """Whether every labelled keypoint of a hand (an Annotation or (21, 3) array) lies in an x, y, w, h box."""
    kps = hand.keypoints if isinstance(hand, Annotation) else np.asarray(hand, dtype=np.float64)
    lab = kps[:, 2] > 0
    if not lab.any():
        return True
    xy = kps[lab, :2]
    return bool(((xy[:, 0] >= box[0]) & (xy[:, 0] <= box[0] + box[2])
                 & (xy[:, 1] >= box[1]) & (xy[:, 1] <= box[1] + box[3])).all())


def _check_rows(hands: Iterable[tuple[MpiiPerson, str, np.ndarray]], config: MaskConfig
                ) -> dict[str, list[tuple[bool, float]]]:
    """Per rule ('elbow', 'head'): (hand contained, box area / hand's own square area) for each usable hand."""
    rows: dict[str, list[tuple[bool, float]]] = {"elbow": [], "head": []}
    for person, side, hand in hands:
        hand = np.asarray(hand, dtype=np.float64).reshape(-1, 3)
        lab = (hand[:, 2] > 0) & np.isfinite(hand[:, :2]).all(axis=1)
        box = hand_box(person, side, config)
        if box is None or lab.sum() < 2:
            continue
        rule = "elbow" if person.has_forearm(side) else "head"
        if rule == "head" and not person.head_size:
            continue
        side_len = max(float(np.ptp(hand[lab, :2], axis=0).max()), 1.0)
        rows[rule].append((hand_contained(box, hand), float(box[2] * box[3]) / side_len ** 2))
    return rows


def hand_box_check(hands: Iterable[tuple[MpiiPerson, str, np.ndarray]], config: MaskConfig = MaskConfig()
                   ) -> dict[str, Any]:
    """How often `hand_box` contains the real hand: over (person, side, (21, 3) hand keypoints) triples.

    A hand counts when its MPII wrist is labelled and it has at least two labelled keypoints;
    it is contained when all of them lie in the box. Reported per rule (`elbow`: forearm
    rule; `head`: no elbow, head-size rule), with the median ratio of box area to the hand's
    own keypoint-box area (square of its longer side).
    """
    rows = _check_rows(hands, config)
    out: dict[str, Any] = {}
    for rule, r in list(rows.items()) + [("all", rows["elbow"] + rows["head"])]:
        ok = [c for c, _ in r]
        out[rule] = {"hands": len(r), "contained": int(sum(ok)),
                     "share": round(float(np.mean(ok)), 4) if r else None,
                     "median_area_ratio": round(float(np.median([a for _, a in r])), 2) if r else None}
    return out
