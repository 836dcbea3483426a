"""COCO-WholeBody and the COCO-style hand sets (FreiHAND, OneHand10K, RHD as converted by mmpose).

COCO-WholeBody: per person `keypoints` (17 COCO body joints), `lefthand_kpts` / `righthand_kpts`
(21 each, the person's own left/right), `lefthand_box` / `righthand_box` (x, y, w, h) and
`lefthand_valid` / `righthand_valid`. A hand that is not valid counts as not labelled, and its
region (the file's hand box, else the box estimated from the labelled wrist and elbow,
`pifhands.annotations.handbox`) becomes an unlabelled box (`Sample.unlabelled_boxes`): no loss there in
training, and no crowd region in evaluation. Hand flags
may be fractional (0.04 .. 0.4 in some valid hands): any positive flag is labelled, as in the
official evaluation. The same holds for the face (`face_kpts`, 68, `face_valid`, `face_box`)
and the feet (`foot_kpts`, 6, `foot_valid`; the file has no foot box): a part not valid is not
labelled, and its region becomes an unlabelled box for the models that read it
(`RawImage.part_regions`): the file's face box, else a square around the labelled nose, eyes
and ears (`FACE_RULE`); for feet a square around each labelled ankle (`FOOT_RULE`). COCO's
nose, eyes and ears are the person's `head` part, so that with the body, feet, face and hands a
person holds all 133 keypoints of the `wholebody` model. Body joints go to MPII's order where MPII has them (ankles,
knees, hips, wrists, elbows, shoulders); pelvis and thorax are the midpoints of the hips and of the
shoulders where both are labelled (so that legs and arms stay connected through MPII's
skeleton); upper neck and head top are not annotated.
Crowd annotations become ignore boxes. Each person keeps its box and area (`person_bbox`,
`person_area` in its extra: the OKS area of the arms part of `hand-body-nzl` and of whole
instances), and each image keeps its annotations as the file states them (`OFFICIAL_GT` in its
extra, crowds and people without keypoints included) for the official protocols
(`pifhands.evaluation.protocols`).

Hand sets: one hand per annotation (`keypoints` flat or nested 21 x 3), side unknown, so they
serve the `hand` model only. RHD ships its fingers tip-first (0 wrist, 1 thumb tip .. 4 thumb
base, ...); `finger_order='tip-first'` (the default for `rhd`) reverses each finger to base-first.

Coordinates are 0-based pixels as in COCO; file_name is as in the JSON, relative to the image
root: the first of the JSON's folder, `../<train|val>2017`, `../images`, `images/` and `..` that
holds the first images (or `image_root=`).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pifhands.errors import UserError
from pifhands.annotations.handbox import estimate_hand_box, square
from pifhands.datasets.records import (N_BODY, N_HAND, PART_SIZES, Coverage, RawHand, RawImage, RawPerson, as_points,
                                       check_body_order, check_unique_ids, fill_sizes, read_json_file,
                                       resolve_image_root)
from pifhands.datasets.formats import register_format
from pifhands.skeletons.builtin import BODY_MPII_NAMES

#: COCO body joint index for each MPII joint (-1: COCO has no such joint)
COCO_FOR_MPII = np.array([16, 14, 12, 11, 13, 15, -1, -1, -1, -1, 10, 8, 6, 5, 7, 9])
#: MPII joints derived as the midpoint of two COCO-labelled MPII joints: pelvis of the hips,
#: thorax of the shoulders (how COCO bodies are commonly put into MPII's order)
DERIVED_MPII = {6: (2, 3), 7: (12, 13)}
COCO_BODY_COVERAGE = tuple(bool(v >= 0) or j in DERIVED_MPII for j, v in enumerate(COCO_FOR_MPII))
WHOLEBODY = Coverage(body=COCO_BODY_COVERAGE, left_hand=True, right_hand=True, parts=("head", "feet", "face"))
HAND_SET = Coverage(unsided_hands=True)


def _open(path: Path, data: dict[str, Any] | None, image_root: Path | str | None) -> tuple[dict[str, Any], Path]:
    """A COCO file's content (`data` when the caller parsed it already) and its image root."""
    path = Path(path)
    data = read_json_file(path) if data is None else data
    return data, _coco_root(path, data, image_root)


def _coco_root(path: Path, data: dict[str, Any], image_root: Path | str | None) -> Path:
    d = path.parent
    split = "train2017" if "train" in path.name else "val2017"
    names = [im.get("file_name", "") for im in data.get("images", [])[:8]]
    return resolve_image_root([d, d.parent / split, d.parent / "images", d / "images", d.parent], names, image_root)


def coco_body_to_mpii(kps: np.ndarray) -> np.ndarray:
    """(17, 3) COCO body -> (16, 3) MPII order: pelvis and thorax derived (`DERIVED_MPII`) where both
    of their joints are labelled, upper neck and head top zero (COCO has no counterpart)."""
    out = np.zeros((N_BODY, 3))
    have = COCO_FOR_MPII >= 0
    out[have] = kps[COCO_FOR_MPII[have]]
    for j, (a, b) in DERIVED_MPII.items():
        if out[a, 2] > 0 and out[b, 2] > 0:
            out[j, :2] = 0.5 * (out[a, :2] + out[b, :2])
            out[j, 2] = min(out[a, 2], out[b, 2])
    return out


def _images(data: dict[str, Any]) -> list[dict[str, Any]]:
    return list(data.get("images", []))


def _annotated_images(data: dict[str, Any]):
    """For every image of a COCO dict: (image entry, its non-crowd annotations, its crowd boxes)."""
    check_unique_ids(_images(data))
    by_image: dict[int, list[dict[str, Any]]] = {}
    for a in data.get("annotations", []):
        by_image.setdefault(int(a["image_id"]), []).append(a)
    for im in _images(data):
        anns, crowd = [], []
        for a in by_image.get(int(im["id"]), []):
            if a.get("iscrowd", 0):
                crowd.append(a.get("bbox", [0, 0, 0, 0]))
            else:
                anns.append(a)
        yield im, anns, crowd


def _raw_image(im: dict[str, Any], persons: list[RawPerson], coverage: Coverage, root: Path,
               crowd: list[Any], **fields: Any) -> RawImage:
    """The record of one COCO image entry: its persons, crowd boxes as ignore boxes."""
    return RawImage(file_name=im["file_name"], width=int(im.get("width", 0)), height=int(im.get("height", 0)),
                    persons=persons, coverage=coverage, image_id=int(im["id"]), image_root=str(root),
                    ignore_boxes=np.asarray(crowd, dtype=np.float64).reshape(-1, 4), **fields)


#: the key of `RawImage.extra` (and so `Sample.extra`) under which the image's ground truth is kept
#: as the file states it, crowds and people without keypoints included (the official protocols read it)
OFFICIAL_GT = "coco_wholebody_gt"
#: the per-person fields the official COCO / COCO-WholeBody evaluations read
OFFICIAL_FIELDS = ("id", "bbox", "area", "iscrowd", "num_keypoints", "keypoints", "foot_kpts", "face_kpts",
                   "lefthand_kpts", "righthand_kpts")


def official_entries(annotations: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The fields of an image's annotations that the official evaluations read (absent ones left out)."""
    return [{k: a[k] for k in OFFICIAL_FIELDS if k in a} for a in annotations]


def _part_points(a: dict[str, Any], key: str, n: int, valid: bool) -> tuple[np.ndarray, np.ndarray]:
    """(n, 3) keypoints of one part field, with COCO visibilities (any positive flag is labelled; an
    invalid part is not labelled at all), and the raw flags."""
    raw = np.asarray(a.get(key) or np.zeros(3 * n), dtype=np.float64).reshape(n, 3)
    flags = raw[:, 2]
    v = np.where(flags <= 0, 0.0, np.where(flags >= 2, 2.0, 1.0))
    if not valid:
        v[:] = 0.0
    return np.where(v[:, None] > 0, np.column_stack([raw[:, :2], v]), 0.0), flags


def _stated_box(value: Any) -> np.ndarray | None:
    """A part box (x, y, w, h) as the file states it; None where absent or all zeros."""
    return np.asarray(value, dtype=np.float64) if value is not None and np.any(value) else None


@dataclass(frozen=True)
class RegionRule:
    """An unlabelled face or foot: a square centred on the labelled points it is estimated from, with
    side `spread` times their largest extent, at least `person` times the person box's longer side
    and at least `min_side` px (our choice, in the spirit of `pifhands.annotations.handbox`)."""

    spread: float
    person: float
    min_side: float = 8.0

    def box(self, points: np.ndarray, person_box: Any) -> np.ndarray | None:
        """The square (x, y, w, h) around the labelled points (N, 3); None when none is labelled."""
        pts = points[points[:, 2] > 0, :2]
        if not len(pts):
            return None
        extent = float(np.ptp(pts, axis=0).max())
        longer = float(max(person_box[2], person_box[3])) if person_box is not None and len(person_box) == 4 else 0.0
        return square(pts.mean(axis=0), max(self.spread * extent, self.person * longer, self.min_side))


#: COCO body joint ids of the ankles
COCO_LEFT_ANKLE, COCO_RIGHT_ANKLE = 15, 16
#: a face from COCO's nose, eyes and ears (their extent is about a face's width)
FACE_RULE = RegionRule(spread=1.6, person=0.12)
#: a foot from its ankle (a foot is about 0.15 of a standing person's height; the square spans it either way)
FOOT_RULE = RegionRule(spread=0.0, person=0.3)


def _further_parts(a: dict[str, Any], coco_body: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, list]]:
    """A person's head, feet and face, and the regions of the face and feet its annotators left out."""
    face, _ = _part_points(a, "face_kpts", PART_SIZES["face"], bool(a.get("face_valid", False)))
    feet, _ = _part_points(a, "foot_kpts", PART_SIZES["feet"], bool(a.get("foot_valid", False)))
    parts = {"head": coco_body[:5].copy(), "feet": feet, "face": face}
    regions: dict[str, list] = {"face": [], "feet": []}
    if not a.get("face_valid", False):
        box = _stated_box(a.get("face_box"))
        box = box if box is not None else FACE_RULE.box(coco_body[:5], a.get("bbox"))
        if box is not None:
            regions["face"].append(box)
    if not a.get("foot_valid", False):
        for ankle in (COCO_LEFT_ANKLE, COCO_RIGHT_ANKLE):
            box = FOOT_RULE.box(coco_body[ankle:ankle + 1], a.get("bbox"))
            if box is not None:
                regions["feet"].append(box)
    return parts, regions


@register_format("coco-wholebody", ("coco-wholebody",), "COCO-WholeBody v1.0 JSON")
def read_wholebody(path: Path, image_root: Path | str | None = None,
                   data: dict[str, Any] | None = None) -> list[RawImage]:
    """COCO-WholeBody keypoint file (v1.0)."""
    data, root = _open(path, data, image_root)
    by_image: dict[int, list[dict[str, Any]]] = {}
    for a in data.get("annotations", []):
        by_image.setdefault(int(a["image_id"]), []).append(a)
    images = []
    for im, anns, crowd in _annotated_images(data):
        persons = []
        unsure = []  # hands marked invalid: no loss there in training (Sample.unlabelled_boxes)
        part_regions: dict[str, list] = {"face": [], "feet": []}
        for a in anns:
            coco_body = as_points(a.get("keypoints", []), 17, "coco")
            body = coco_body_to_mpii(coco_body)
            parts, regions = _further_parts(a, coco_body)
            for name, boxes in regions.items():
                part_regions[name].extend(boxes)
            hands = []
            for side in ("left", "right"):
                kps, flags = _part_points(a, f"{side}hand_kpts", N_HAND, bool(a.get(f"{side}hand_valid", False)))
                box = _stated_box(a.get(f"{side}hand_box"))
                if not a.get(f"{side}hand_valid", False):
                    region = box if box is not None else _arm_hand_box(body, side, a.get("bbox"))
                    if region is not None:
                        unsure.append(region)
                extra = {"fractional_flags": True} if ((flags > 0) & (flags < 1)).any() else {}
                hands.append(RawHand(kps, side=side, box=box, extra=extra))
            persons.append(RawPerson(body=body, hands=hands, bbox=np.asarray(a["bbox"], dtype=np.float64),
                                     area=a.get("area"), extra={"coco_id": a.get("id"), "person_area": a.get("area"),
                                                                "person_bbox": a.get("bbox")}, parts=parts))
        check_body_order(persons, fix=False)
        images.append(_raw_image(im, persons, WHOLEBODY, root, crowd,
                                 unlabelled_boxes=np.asarray(unsure, dtype=np.float64).reshape(-1, 4),
                                 extra={OFFICIAL_GT: official_entries(by_image.get(int(im["id"]), []))},
                                 part_regions={k: np.asarray(v, dtype=np.float64).reshape(-1, 4)
                                               for k, v in part_regions.items() if v}))
    fill_sizes(images)
    return images


#: the record's body joints by name (the person's own side), as `datasets.mapping` reads them
_BODY = BODY_MPII_NAMES


def _arm_hand_box(body: np.ndarray, side: str, person_box) -> np.ndarray | None:
    """Where an unannotated hand is, from its labelled wrist (and elbow): `pifhands.annotations.handbox`."""
    wj, ej = _BODY.index(f"{side}_wrist"), _BODY.index(f"{side}_elbow")
    if body[wj, 2] <= 0:
        return None
    elbow = body[ej, :2] if body[ej, 2] > 0 else None
    height = float(person_box[3]) if person_box is not None and len(person_box) == 4 else 0.0
    return estimate_hand_box(body[wj, :2], elbow, person_scale=height / 200.0 if height > 0 else None)


def reverse_fingers(kps: np.ndarray) -> np.ndarray:
    """Reverse the 4 joints of every finger (tip-first <-> base-first); the wrist stays."""
    order = np.concatenate([[0], *[np.arange(4 * f + 4, 4 * f, -1) for f in range(5)]])
    return kps[..., order, :]


@register_format("coco-hand", ("freihand", "onehand10k", "rhd"), "COCO-style 21-keypoint hand JSON")
def read_hand_set(path: Path, image_root: Path | str | None = None, data: dict[str, Any] | None = None,
                  finger_order: str = "base-first") -> list[RawImage]:
    """A COCO-style 21-keypoint hand file, one hand per annotation."""
    if finger_order not in ("base-first", "tip-first"):
        raise UserError(f"finger_order must be base-first or tip-first, not {finger_order!r}")
    data, root = _open(path, data, image_root)
    images = []
    for im, anns, crowd in _annotated_images(data):
        persons = []
        for a in anns:
            kps = as_points(a["keypoints"], N_HAND, "coco")
            kps[kps[:, 2] > 0, 2] = 2.0  # these sets flag 'labelled' only
            if finger_order == "tip-first":
                kps = reverse_fingers(kps)
            extra = {"coco_id": a.get("id")}
            if "hand_type" in a:
                extra["hand_type"] = a["hand_type"]
            hand = RawHand(kps, side=None, box=np.asarray(a["bbox"], dtype=np.float64) if "bbox" in a else None,
                           area=a.get("area"), extra=extra)
            persons.append(RawPerson(hands=[hand], extra=dict(extra)))
        extra_im = {k: im[k] for k in ("cam_param",) if k in im}
        images.append(_raw_image(im, persons, HAND_SET, root, crowd, extra=extra_im))
    fill_sizes(images)
    return images
