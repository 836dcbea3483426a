"""Ground truth onto a keypoint model by keypoint names: one name table per record part, one gather.

Every part of a neutral record has a table of the keypoint names it holds, in the order of its
array (`PERSON_PARTS` for the parts of a `RawPerson`, `HAND_PART` for a `RawHand` on its own):
the MPII body joints as `body-mpii` names them, the hand joints as `hand` names them, with
`left_` / `right_` in front for the hands of a person, and COCO-WholeBody's further parts as
`wholebody` names them (`head`: nose, eyes, ears; `feet`; `face`). A keypoint model whose names
all appear there can be filled from any source:

- A model that names plain hand joints only (`wrist`, `thumb1`, ...) gets one instance per hand,
  whatever its side.
- Any other model gets one instance per person, from the fewest person parts that name all of
  its keypoints, taken greedily (the part that names most of the keypoints still open first;
  ties in the order of `PERSON_PARTS`). A name that more than one of these parts holds (the
  wrists: in the body and in a hand) is read from the first part where it is labelled, else
  from the first part that holds it. So `body-mpii` reads the body only; `hand-body-nzl` reads
  both hands, then the body for its arms, and a hand wrist that is not labelled takes the
  body's.
- A model that names a hand root (`left_hand_root`, `right_hand_root`: COCO-WholeBody's name for
  a hand's first joint, as `wholebody` has it beside the body's wrist) reads that hand's first
  joint under the root's name, and its `left_wrist` / `right_wrist` from the body alone.
- A keypoint type is known (annotated by the source) where the source annotates it in any of
  those parts (`Coverage`); keypoints of unknown types are zero.
- An instance keeps the box and area of the part it comes from when one part serves the model
  (a hand's box, the person's box for a body-only model), and the person's box and area when the
  model reads the body and the head (the whole person the box was drawn around: `wholebody`);
  otherwise its box follows from the keypoints.
- Unlabelled regions: a record's `unlabelled_boxes` go to every model; its `part_regions` (a
  further part a person's annotators left out, e.g. COCO-WholeBody's `face_valid: false`) only
  to the models that read that part.

A name that no part holds is an error that lists it.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.datasets.records import N_BODY, N_HAND, PART_SIZES, Coverage, RawHand, RawImage, RawPerson
from pifhands.errors import UserError
from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.builtin import (BODY_MPII_NAMES, COCO_BODY_NAMES, HAND_NAMES, WHOLEBODY_FACE_NAMES,
                                        WHOLEBODY_FOOT_NAMES)

__all__ = ["PERSON_PARTS", "HAND_PART", "KeypointMapping", "mapping_for", "to_samples", "select_keypoints"]

#: the keypoint names each part of a person record holds, in the order of its array
PERSON_PARTS: dict[str, tuple[str, ...]] = {
    "left_hand": tuple(f"left_{n}" for n in HAND_NAMES),
    "right_hand": tuple(f"right_{n}" for n in HAND_NAMES),
    "body": tuple(BODY_MPII_NAMES),
    "head": tuple(COCO_BODY_NAMES[:5]),
    "feet": tuple(WHOLEBODY_FOOT_NAMES),
    "face": tuple(WHOLEBODY_FACE_NAMES),
}

#: the names of a hand record on its own (side unknown or not asked for)
HAND_PART: dict[str, tuple[str, ...]] = {"hand": tuple(HAND_NAMES)}

_SIDED_HANDS = ("left_hand", "right_hand")
#: a model naming a side's hand root reads the hand's first joint under it (see the module docstring)
HAND_ROOTS = {"left_hand": "left_hand_root", "right_hand": "right_hand_root"}
assert len(PERSON_PARTS["body"]) == N_BODY and len(HAND_PART["hand"]) == N_HAND
assert all(len(PERSON_PARTS[name]) == n for name, n in PART_SIZES.items())


@dataclass(frozen=True)
class KeypointMapping:
    """Where each keypoint of a model comes from in a record.

    `source[p, k]` is the row of keypoint k in part `parts[p]` of the record's rows (`-1`: that
    part does not hold it); the rows of a person are its parts' arrays one after the other in
    `PERSON_PARTS` order, the rows of a hand its 21 joints.
    """

    model: str
    per_hand: bool
    parts: tuple[str, ...]
    source: np.ndarray  # (P, K) int

    def known(self, known_rows: np.ndarray) -> np.ndarray:
        """(K,) bool: the model's types annotated where the record rows' flags (R,) say so."""
        have = self.source >= 0
        return (have & known_rows[np.where(have, self.source, 0)]).any(axis=0)

    def gather(self, rows: np.ndarray, known: np.ndarray) -> np.ndarray:
        """(N, K, 3) keypoints of N records' rows (N, R, 3); types not `known` (K,) are zero."""
        have = self.source >= 0
        values = np.where(have[None, :, :, None], rows[:, np.where(have, self.source, 0)], 0.0)  # (N, P, K, 3)
        rank = np.where(values[..., 2] > 0, 2, have.astype(np.int64)[None])  # labelled, then held
        first = rank.argmax(axis=1)  # (N, K): the first part of the best rank
        kps = np.take_along_axis(values, first[:, None, :, None], axis=1)[:, 0]
        kps[:, ~known] = 0.0
        return kps


def _offsets(table: dict[str, tuple[str, ...]]) -> dict[str, int]:
    out, start = {}, 0
    for part, names in table.items():
        out[part] = start
        start += len(names)
    return out


def _greedy_cover(names: Sequence[str], table: dict[str, tuple[str, ...]]) -> list[str]:
    """The parts that hold all `names`: each time the part holding most of the names still open."""
    open_names, chosen = set(names), []
    while open_names:
        gain = {part: len(open_names.intersection(held)) for part, held in table.items() if part not in chosen}
        best = max(gain, key=lambda part: gain[part])  # first of the largest, in table order
        chosen.append(best)
        open_names -= set(table[best])
    return chosen


def _unknown_names_error(model: KeypointModel, missing: Sequence[str]) -> UserError:
    return UserError(
        f"keypoint model {model.name!r} names keypoints no dataset record holds: {', '.join(missing)}. "
        f"The records hold the MPII body joints ({', '.join(PERSON_PARTS['body'])}), the hand joints "
        f"({', '.join(HAND_PART['hand'])}) with 'left_' or 'right_' in front for a person's hands "
        f"(left_hand_root / right_hand_root for their first joint beside the body's wrist), COCO's head "
        f"points ({', '.join(PERSON_PARTS['head'])}), the feet ({', '.join(PERSON_PARTS['feet'])}), the "
        f"face (face_0 .. face_67), and the plain hand joint names for a model of one hand")


def _person_table(names: Sequence[str]) -> dict[str, tuple[str, ...]]:
    """`PERSON_PARTS` as a model with these names reads it: a named hand root names its hand's first joint."""
    table = dict(PERSON_PARTS)
    for part, root in HAND_ROOTS.items():
        if root in names:
            table[part] = (root,) + table[part][1:]
    return table


def mapping_for(model: str | KeypointModel) -> KeypointMapping:
    """How the records fill `model`, found by its keypoint names (see the module docstring)."""
    km = get_model(model)
    names = km.keypoints
    per_hand = all(n in HAND_PART["hand"] for n in names)
    table = HAND_PART if per_hand else _person_table(names)
    held = {n for part in table.values() for n in part}
    missing = [n for n in names if n not in held]
    if missing:
        raise _unknown_names_error(km, missing)
    parts = _greedy_cover(names, table)
    offsets = _offsets(table)
    source = np.full((len(parts), len(names)), -1, dtype=np.int64)
    for p, part in enumerate(parts):
        row = {n: offsets[part] + i for i, n in enumerate(table[part])}
        source[p] = [row.get(n, -1) for n in names]
    return KeypointMapping(km.name, per_hand, tuple(parts), source)


# ---- the rows of a record -----------------------------------------------------------------------
def _person_rows(p: RawPerson) -> np.ndarray:
    """(137, 3): the parts' arrays in `PERSON_PARTS` order (zeros for a missing hand or part)."""
    hands = {side: np.zeros((N_HAND, 3)) for side in ("left", "right")}
    for h in p.hands:
        if h.side is not None:
            hands[h.side] = h.keypoints
    parts = {"left_hand": hands["left"], "right_hand": hands["right"], "body": p.body,
             **{name: p.part(name) for name in PART_SIZES}}
    return np.concatenate([parts[name] for name in PERSON_PARTS])


def _known_rows(coverage: Coverage, per_hand: bool) -> np.ndarray:
    """(R,) bool: which rows of a record a source with this coverage annotates."""
    if per_hand:
        return np.full(N_HAND, coverage.left_hand or coverage.right_hand or coverage.unsided_hands)
    parts = {"left_hand": np.full(N_HAND, coverage.left_hand), "right_hand": np.full(N_HAND, coverage.right_hand),
             "body": coverage.body_array(),
             **{name: np.full(n, name in coverage.parts) for name, n in PART_SIZES.items()}}
    return np.concatenate([parts[name] for name in PERSON_PARTS])


def known_types(coverage: Coverage, mapping: KeypointMapping) -> np.ndarray:
    """(K,) bool: the types of the mapped model that a source with this coverage annotates."""
    return mapping.known(_known_rows(coverage, mapping.per_hand))


# ---- instances ----------------------------------------------------------------------------------
def _person_box(p: RawPerson, parts: tuple[str, ...]) -> tuple[Any, Any]:
    """The box and area an instance of one person keeps: those of its only part, if it has one."""
    if parts == ("body",) or {"body", "head"} <= set(parts):
        return p.bbox, p.area
    if len(parts) == 1 and parts[0] in _SIDED_HANDS:
        hand = p.hand(parts[0][:-len("_hand")])
        if hand is not None:
            return hand.box, hand.area
    return None, None


def _hand_annotations(mapping: KeypointMapping, im: RawImage, known: np.ndarray) -> list[Annotation]:
    """One instance per hand with a labelled keypoint of a known type."""
    hands: list[tuple[int, RawPerson, RawHand]] = [(pi, p, h) for pi, p in enumerate(im.persons) for h in p.hands]
    if not hands:
        return []
    kps = mapping.gather(np.stack([h.keypoints for _, _, h in hands]), known)
    anns = []
    for (pi, p, h), k in zip(hands, kps):
        if not (k[:, 2] > 0).any():
            continue
        extra = {**p.extra, **h.extra, "person": pi, "is_left": None if h.side is None else h.side == "left"}
        anns.append(Annotation(mapping.model, k.copy(), known.copy(), bbox=h.box, area=h.area, extra=extra))
    return anns


def _person_annotations(mapping: KeypointMapping, im: RawImage, known: np.ndarray) -> list[Annotation]:
    """One instance per person with a labelled keypoint of a known type."""
    if not im.persons:
        return []
    kps = mapping.gather(np.stack([_person_rows(p) for p in im.persons]), known)
    anns = []
    for pi, (p, k) in enumerate(zip(im.persons, kps)):
        if not (k[:, 2] > 0).any():
            continue
        bbox, area = _person_box(p, mapping.parts)
        extra = {**p.extra, "person": pi, "hands": [h.side for h in p.hands if h.n_labelled and h.side]}
        anns.append(Annotation(mapping.model, k.copy(), known.copy(), bbox=bbox, area=area, extra=extra))
    return anns


def _check_sides(mapping: KeypointMapping, im: RawImage, source: str) -> None:
    if im.coverage.unsided_hands and any(part in _SIDED_HANDS for part in mapping.parts):
        raise UserError(f"{source}: the hands of this source have no left/right side; it can serve "
                        f"models of one hand only (such as 'hand'), not {mapping.model!r}")


def to_samples(images: Sequence[RawImage], model: str | KeypointModel, source: str) -> list[Sample]:
    """Map raw records onto `model` by keypoint names: one instance per hand or per person.

    Instances without any labelled keypoint of a known type are dropped; such persons (and MPII's
    persons without joints) stay listed in `sample.extra['unannotated_people']` when the adapter
    put them there, for the masking strategies.
    """
    mapping = mapping_for(model)
    if images and not any(known_types(im.coverage, mapping).any() for im in images):
        raise UserError(f"{source} annotates no keypoint type of model {mapping.model!r}")
    instances = _hand_annotations if mapping.per_hand else _person_annotations
    samples: list[Sample] = []
    for im in images:
        _check_sides(mapping, im, source)
        known = known_types(im.coverage, mapping)
        samples.append(Sample(image_id=im.image_id, file_name=im.file_name, width=im.width, height=im.height,
                              model=mapping.model, annotations=instances(mapping, im, known),
                              ignore_boxes=im.ignore_boxes, known_types=known.copy(), source=source,
                              extra={**im.extra, "image_root": im.image_root},
                              unlabelled_boxes=_unlabelled_boxes(im, mapping)))
    return samples


def _unlabelled_boxes(im: RawImage, mapping: KeypointMapping) -> np.ndarray:
    """The image's unlabelled boxes and the regions of the further parts the model reads."""
    boxes = [np.asarray(im.unlabelled_boxes, dtype=np.float64).reshape(-1, 4)]
    boxes += [np.asarray(im.part_regions[p], dtype=np.float64).reshape(-1, 4) for p in mapping.parts
              if p in im.part_regions]
    return boxes[0] if len(boxes) == 1 else np.concatenate(boxes)


# ---- samples of a larger model --------------------------------------------------------------------
def select_keypoints(samples: Sequence[Sample], model: str | KeypointModel) -> list[Sample]:
    """Samples of a model whose keypoint names include all of `model`'s, in `model`, by names.

    Each instance keeps the keypoints, known and off-frame flags of those names and its extra;
    instances left without a labelled keypoint are dropped, and boxes and areas go with a changed
    keypoint set (they follow from the keypoints). E.g. the synthetic world's `hand-body-nzl`
    files serve any model of hand and arm joints.
    """
    target = get_model(model)
    out = []
    for s in samples:
        full = s.keypoint_model()
        missing = [n for n in target.keypoints if n not in full.keypoints]
        if missing:
            raise UserError(f"samples of keypoint model {full.name!r} have no keypoint {', '.join(missing)} "
                            f"of model {target.name!r}")
        if full.keypoints == target.keypoints:
            out.append(s)
            continue
        rows = np.array([full.index(n) for n in target.keypoints], dtype=np.int64)
        anns = [replace(a, model=target.name, keypoints=a.keypoints[rows], known=a.known[rows], bbox=None,
                        area=None, extra=dict(a.extra), outside=None if a.outside is None else a.outside[rows])
                for a in s.annotations if (a.keypoints[rows, 2] > 0).any()]
        known = None if s.known_types is None else np.asarray(s.known_types, dtype=bool)[rows]
        out.append(replace(s, model=target.name, annotations=anns, known_types=known, extra=dict(s.extra)))
    return out
