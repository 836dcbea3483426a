"""Checks and figures of masking: the no-loss pixels of a sample, how well the hand box holds real
hands, and what `pifhands show-masks` draws (each strategy's view of a sample, as plain data that
`pifhands.viz.masks` draws).

    >>> sources = figure_sources("synthetic-mpii-nzl", root, "hand", "train")        # doctest: +SKIP
    >>> name, records, index = sources[0]                                            # doctest: +SKIP
    >>> views = strategy_views(records[0][1], index)     # {column: MaskView | MpiiView}  # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from pifhands.annotations.regions import ignored_region
from pifhands.annotations.sample import Annotation, Sample
from pifhands.masking.boxes import hand_box
from pifhands.masking.config import MaskConfig
from pifhands.masking.joints import joints_of
from pifhands.masking.matching import annotated_people
from pifhands.masking.mpii_index import MPII_MODEL, MpiiPerson

__all__ = ["ignored_pixels", "stand_in_people", "hand_contained", "hand_box_check", "COLUMNS", "MaskView", "MpiiView",
           "as_panoptic", "strategy_views", "pick_samples", "figure_sources", "unknown_types_note"]

#: the columns of a show-masks figure: MPII's complete annotation, then the sample after each strategy
COLUMNS = ("MPII (complete)", "default", "privileged", "fusion")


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


# ---- what show-masks draws ---------------------------------------------------------------------------
@dataclass
class MaskView:
    """A sample after one strategy, ready to draw: its annotations, the pixels without loss (full
    image), the ignore boxes, the supervised boxes of inverse masking and a note on the types its
    source does not annotate ('' when it annotates all)."""

    sample: Sample
    ignored: np.ndarray
    ignore_boxes: list
    supervised_boxes: list
    note: str


@dataclass
class MpiiView:
    """MPII's complete annotation of a frame: each person's body keypoints ((16, 3) or None), body
    box (x, y, w, h or None) and whether MPII+NZL annotates that person."""

    bodies: list
    boxes: list
    matched: list


def unknown_types_note(sample: Sample) -> str:
    """'ignored types: ...' for the types the sample's source does not annotate ('' if it annotates all).

    Regions of a person (`masking.joints.GROUP_NAMES`) when they cover the model, else keypoint names.
    """
    from pifhands.skeletons import get_model

    known = sample.types_known()
    if known.all():
        return ""
    groups = joints_of(sample.model).groups
    if groups and sum(len(g) for g in groups.values()) == len(known):
        off = [g for g, r in groups.items() if not known[r].any()]
        part = [g for g, r in groups.items() if known[r].any() and not known[r].all()]
        text = ", ".join(off + [f"part of {g}" for g in part])
    else:
        text = ", ".join(n for n, k in zip(get_model(sample.model).keypoints, known) if not k)
    return f"ignored types: {text}"


def mask_view(sample: Sample, width: int, height: int) -> MaskView:
    """The drawable view of a masked sample in an image of `width` x `height` pixels."""
    return MaskView(sample, ignored_pixels(replace(sample, width=width, height=height)), list(sample.ignore_boxes),
                    list(getattr(sample.ignore_mask, "boxes", [])), unknown_types_note(sample))


def mpii_view(persons: Sequence[MpiiPerson], match: Sequence[int | None]) -> MpiiView:
    """The drawable view of MPII's people of a frame, `match` the MPII+NZL person each annotated one is."""
    from pifhands.masking.boxes import body_box

    matched = {j for j in match if j is not None}
    return MpiiView([p.body.copy() if p.has_joints else None for p in persons], [body_box(p) for p in persons],
                    [j in matched for j in range(len(persons))])


def as_panoptic(sample: Sample) -> Sample:
    """The sample as Panoptic would annotate it: right hands only."""
    joints = joints_of(sample.model)
    if not joints.sided:  # one hand per instance: keep the right ones
        anns = [a for a in sample.annotations if a.extra.get("is_left") is False]
        known = np.ones(joints.n_keypoints, dtype=bool)
    else:
        known = joints.group_mask("right hand")
        anns = []
        for a in sample.annotations:
            b = a.copy()
            b.known = b.known & known
            anns.append(b)
    return replace(sample, annotations=anns, known_types=known, source="panoptic")


def _held_out_views(sample: Sample) -> tuple[dict[str, Any], tuple[list[MpiiPerson], list[None]]]:
    """--hold-out: the sample's own people as MPII stand-ins, and its right hands as Panoptic's."""
    from pifhands.masking.inverse import inverse_mask_sample
    from pifhands.masking.mpii_index import image_key
    from pifhands.masking.privileged import privileged_sample

    key = image_key(sample.extra.get("mpii_image") or sample.file_name)
    stand_ins = stand_in_people(sample)
    hidden = privileged_sample(
        replace(sample, annotations=[], extra={**sample.extra, "is_mpii": True, "mpii_image": key}),
        {key: stand_ins})
    views = {"privileged": replace(hidden, annotations=list(sample.annotations)),
             "fusion": inverse_mask_sample(as_panoptic(sample)),
             "_titles": {"privileged": "privileged (held out)", "fusion": "inverse (as Panoptic)",
                         "MPII (complete)": "stand-ins"}}
    return views, (stand_ins, [None] * len(stand_ins))


def strategy_views(sample: Sample, index: dict, hold_out: bool = False, size: tuple[int, int] | None = None
                   ) -> dict[str, Any]:
    """{column of `COLUMNS`: MaskView, or for 'MPII (complete)' an MpiiView or None; '_titles': column titles}
    for one sample; `size` (width, height) of its image, default the sample's own."""
    from pifhands.masking import strategies as st
    from pifhands.masking.matching import match_people
    from pifhands.masking.mpii_index import image_key
    from pifhands.masking.privileged import is_mpii_frame, masking_source

    width, height = size or (int(sample.width), int(sample.height))
    views: dict[str, Any] = {"default": st.default([sample])[0]}
    source = masking_source(sample)
    people = None
    if hold_out and source == "mpii-nzl":
        held, people = _held_out_views(sample)
        views.update(held)
    else:
        views["privileged"] = st.apply_strategy("privileged", [sample], index)[0]
        views["fusion"] = st.apply_strategy("fusion", [sample], index)[0]
        if source == "mpii-nzl" and is_mpii_frame(sample):
            key = image_key(sample.extra.get("mpii_image") or sample.file_name)
            if key in index:
                match, _ = match_people(annotated_people(sample), index[key])
                people = (index[key], match)
    out: dict[str, Any] = {col: mask_view(views[col], width, height) for col in COLUMNS[1:]}
    out["MPII (complete)"] = None if people is None else mpii_view(*people)
    out["_titles"] = views.get("_titles", {})
    return out


def pick_samples(records: list, index: dict, n: int, hold_out: bool = False) -> list:
    """The first `n` (reference, sample) records, MPII+NZL samples where privileged masking has
    something to do (unannotated people) first."""
    from pifhands.masking.strategies import privileged

    if hold_out or not index:
        return records[:n]
    scored = []
    for k, (ref, s) in enumerate(records):
        m = privileged([s], index)[0].extra.get("masking", {})
        scored.append((-int(m.get("unannotated_people", 0) > 0), k))
    return [records[k] for _, k in sorted(scored)[:n]]


def figure_sources(dataset: str, root: str | Path | None, model: str, split: str, *,
                   annotations: str | Path | None = None, mpii: str | Path | None = None,
                   hold_out: bool = False) -> list[tuple[str, list, dict]]:
    """Per source of `dataset` ('+'-joined names under the data root `root`, or one annotation file
    `annotations` with `root` None): (name, [(image reference, sample)], MPII index)."""
    from pifhands.datasets.registry import base_dataset, image_path, load_records, load_source
    from pifhands.errors import UserError
    from pifhands.masking.mixing import split_dataset_name
    from pifhands.masking.mpii_index import companion_index

    if root is None:
        if "+" in dataset:
            raise UserError("--annotations reads one dataset; name it with --dataset")
        records = [(str(image_path(s)), s) for s in load_source(dataset, annotations, model)]
        index = {} if mpii is None else companion_index([base_dataset(dataset)], ".", split, mpii)
        return [(dataset, records, index)]
    out = []
    for name in split_dataset_name(dataset):
        records = list(load_records(name, Path(root) / name, model, split))
        index = {} if hold_out else companion_index([name], root, split, mpii, missing_ok=True)
        out.append((name, records, index))
    return out
