"""Who is who across the two annotations of an MPII image: MPII+NZL's people matched to MPII's.

People are matched in this order: (1) the same MPII annorect index (`mpii_annorect_idx`),
accepted unless both sides carry head boxes that do not overlap (head-box IoU below
`MaskConfig.head_iou`: the index then belongs to another convention); (2) the best head-box
overlap (IoU >= `head_iou`); (3) the nearest MPII wrist to an annotated wrist of the same side,
within `wrist_match` head sizes. MPII people matched by none of these are the unannotated ones.

    >>> match, how = match_people(annotated_people(sample), index[key])    # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.masking.config import MaskConfig
from pifhands.masking.joints import SIDES, joints_of
from pifhands.masking.mpii_index import MpiiPerson

__all__ = ["AnnotatedPerson", "annotated_people", "box_iou", "match_people"]


@dataclass
class AnnotatedPerson:
    """One person that MPII+NZL annotates in an image (gathered from its hand or person instances)."""

    key: Any
    annorect_idx: int | None = None
    head_box: np.ndarray | None = None
    head_size: float | None = None
    wrists: dict[str, np.ndarray] = field(default_factory=dict)  # side -> (x, y)
    elbows: dict[str, np.ndarray] = field(default_factory=dict)
    annotations: list[int] = field(default_factory=list)  # indices into sample.annotations

    @classmethod
    def from_extra(cls, key: Any, extra: dict[str, Any]) -> "AnnotatedPerson":
        """An empty person with the annorect index, head box and head size an instance's extra holds."""
        idx, box, hs = extra.get("mpii_annorect_idx"), extra.get("head_box"), extra.get("head_size")
        return cls(key=key, annorect_idx=None if idx is None else int(idx),
                   head_box=None if box is None else np.asarray(box, float).reshape(4),
                   head_size=None if hs is None else float(hs))


def _labelled_xy(kps: np.ndarray, k: int | None) -> np.ndarray | None:
    if k is not None and kps[k, 2] > 0 and np.isfinite(kps[k, :2]).all():
        return kps[k, :2].copy()
    return None


def _add_arms(person: AnnotatedPerson, a: Annotation, i: int) -> None:
    """Record an instance's wrists and elbows: per side when the model's joints carry one, else its one wrist."""
    joints, kps = joints_of(a.model), a.keypoints
    if joints.sided:
        for side in SIDES:
            w = _labelled_xy(kps, joints.arm(side, "wrist"))
            if w is not None:
                person.wrists[side] = w
            e = _labelled_xy(kps, joints.arm(side, "elbow"))
            if e is not None:
                person.elbows[side] = e
        return
    side = {True: "left", False: "right"}.get(a.extra.get("is_left"))
    w = _labelled_xy(kps, joints.wrist)
    if side is not None and w is not None:
        person.wrists[side] = w
    elif w is not None:
        person.wrists.setdefault("any%d" % i, w)


def annotated_people(sample: Sample) -> list[AnnotatedPerson]:
    """The people of a sample: hand instances grouped by `extra['person']`, one per person otherwise."""
    people: dict[Any, AnnotatedPerson] = {}
    for i, a in enumerate(sample.annotations):
        if a.iscrowd:
            continue
        key = a.extra.get("person", f"ann{i}")
        if key not in people:
            people[key] = AnnotatedPerson.from_extra(key, a.extra)
        people[key].annotations.append(i)
        _add_arms(people[key], a, i)
    return list(people.values())


def box_iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two x1, y1, x2, y2 boxes."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def _take_best(pairs: list[tuple[float, int, int]], match: list[int | None], how: list[str], taken: set[int],
               rule: str) -> None:
    """Accept (cost, annotated, MPII) pairs cheapest first, each side at most once."""
    for _, i, j in sorted(pairs):
        if match[i] is None and j not in taken:
            match[i], how[i] = j, rule
            taken.add(j)


def _by_annorect(annotated: Sequence[AnnotatedPerson], people: Sequence[MpiiPerson], config: MaskConfig,
                 match: list[int | None], how: list[str], taken: set[int]) -> None:
    by_idx = {p.annorect_idx: j for j, p in enumerate(people) if p.annorect_idx is not None}
    for i, a in enumerate(annotated):
        j = by_idx.get(a.annorect_idx) if a.annorect_idx is not None else None
        if j is None or j in taken:
            continue
        other = people[j]
        if (a.head_box is not None and other.head_box is not None
                and box_iou(a.head_box, other.head_box) < config.head_iou):
            continue
        match[i], how[i] = j, "annorect_idx"
        taken.add(j)


def _head_box_pairs(annotated: Sequence[AnnotatedPerson], people: Sequence[MpiiPerson], config: MaskConfig,
                    match: list[int | None], taken: set[int]) -> list[tuple[float, int, int]]:
    pairs = []
    for i, a in enumerate(annotated):
        if match[i] is not None or a.head_box is None:
            continue
        for j, p in enumerate(people):
            if j not in taken and p.head_box is not None:
                iou = box_iou(a.head_box, p.head_box)
                if iou >= config.head_iou:
                    pairs.append((-iou, i, j))
    return pairs


def _wrist_distance(a: AnnotatedPerson, p: MpiiPerson) -> float | None:
    """The smallest distance of an annotated wrist to an MPII wrist of its side (either side when unknown)."""
    dists = []
    for side, w in a.wrists.items():
        sides = (side,) if side in SIDES else SIDES
        cand = [p.wrist(s) for s in sides]
        cand = [np.linalg.norm(w - c) for c in cand if c is not None]
        if cand:
            dists.append(min(cand))
    return min(dists) if dists else None


def _wrist_pairs(annotated: Sequence[AnnotatedPerson], people: Sequence[MpiiPerson], config: MaskConfig,
                 match: list[int | None], taken: set[int]) -> list[tuple[float, int, int]]:
    pairs = []
    for i, a in enumerate(annotated):
        if match[i] is not None or not a.wrists:
            continue
        for j, p in enumerate(people):
            if j in taken:
                continue
            hs = p.head_size or a.head_size
            limit = config.wrist_match * hs if hs else config.wrist_match_px
            d = _wrist_distance(a, p)
            if d is not None and d <= limit:
                pairs.append((d / limit, i, j))
    return pairs


def match_people(annotated: Sequence[AnnotatedPerson], people: Sequence[MpiiPerson],
                 config: MaskConfig = MaskConfig()) -> tuple[list[int | None], list[str]]:
    """For each annotated person the index of its MPII person (or None), and how each was matched.

    Order: annorect index (checked against the head boxes when both have one), head-box IoU,
    wrist distance (module docstring). Every MPII person is matched at most once.
    """
    match: list[int | None] = [None] * len(annotated)
    how = ["none"] * len(annotated)
    taken: set[int] = set()
    _by_annorect(annotated, people, config, match, how, taken)
    _take_best(_head_box_pairs(annotated, people, config, match, taken), match, how, taken, "head_box")
    _take_best(_wrist_pairs(annotated, people, config, match, taken), match, how, taken, "wrist")
    return match, how
