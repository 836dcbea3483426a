"""Training strategies: functions from samples to samples that add ignore regions and per-type masks.

Three strategies (the thesis, chapter 5.4; docs/masking.md):

- `default`: the samples as they come.
- `privileged` (privileged masking): in MPII+NZL frames taken from MPII, the people that MPII's
  complete body annotation of the *same image* lists but MPII+NZL left unannotated get ignore
  boxes, so that their real hands are never taught as background. `hand-body-nzl`: the
  person's whole-body box (all labelled joints, padded); `hand`: one box per hand, extrapolated
  from the elbow through the wrist (`hand_box`).
- `fusion` (data fusion): privileged masking on MPII+NZL samples plus *inverse masking* on
  Panoptic samples: an ignore mask that is True everywhere except inside a padded box around
  each annotated (right) hand, on top of the per-type flags the adapter already set (only the
  types Panoptic annotates are known). Mixing the two sources with weights is
  `pifhands.masking.mixing`'s job.

Every function here is pure: input samples are never modified (the results are new `Sample`s
sharing the annotation objects), there is no global state, and all constants live in
`MaskConfig`. The complete MPII annotation comes in as an `MpiiIndex` built from `body-mpii`
samples of the MPII source (`mpii_index`).

    >>> from pifhands.datasets.registry import load_source
    >>> from pifhands.annotations import strategies
    >>> nzl = load_source("mpii-nzl", "datasets/mpii-nzl/hand_labels", "hand")           # doctest: +SKIP
    >>> mpii = strategies.mpii_index(load_source("mpii", "datasets/mpii/mpii_human_pose_v1_u12_1.mat",
    ...                                          "body-mpii", split="all"))              # doctest: +SKIP
    >>> masked = strategies.apply_strategy("privileged", nzl, mpii)                     # doctest: +SKIP

People are matched across the two annotations of an image in this order: (1) the same MPII
annorect index (`mpii_annorect_idx`), accepted unless both sides carry head boxes that do not
overlap (head-box IoU below `MaskConfig.head_iou`: the index then belongs to another
convention); (2) the best head-box overlap (IoU >= `head_iou`); (3) the nearest MPII wrist to an
annotated wrist of the same side, within `wrist_match` head sizes. MPII people matched by none
of these are the unannotated ones.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.annotations.handbox import ARM_JOINTS, HandBoxRule, estimate_hand_box

LOG = logging.getLogger(__name__)

__all__ = ["STRATEGIES", "PRIVILEGED_STRATEGIES", "MaskConfig", "MpiiPerson", "MpiiIndex", "OutsideBoxesMask", "mpii_index", "image_key",
           "annotated_people", "match_people", "hand_box", "body_box", "jointless_box", "privileged_regions",
           "privileged_sample", "privileged_random_sample", "random_boxes_like", "inverse_mask_sample", "default",
           "privileged", "inverse_masking", "fusion",
           "apply_strategy", "apply_to_records", "ignored_pixels", "masking_source", "is_mpii_frame",
           "stand_in_people", "hand_contained", "hand_box_check", "supervised_boxes", "AnnotatedPerson"]

#: the strategy names `--strategy` accepts; `privileged-random` is the ablation's control (the
#: privileged boxes' sizes at random places)
STRATEGIES = ("default", "privileged", "fusion", "privileged-random")
#: the strategies that mask MPII+NZL frames by privileged masking alone (they need the MPII index)
PRIVILEGED_STRATEGIES = ("privileged", "privileged-random")
#: seeds the random places of `privileged-random`
RANDOM_BOX_SALT = 0x524E44  # "RND"

#: hand-body-nzl: wrist slot of each side and the elbow slots (42 left elbow, 43 right elbow)
_NZL_WRIST = {"left": 0, "right": 21}
_NZL_ELBOW = {"left": 42, "right": 43}
_N_HAND = 21


@dataclass(frozen=True)
class MaskConfig:
    """Every constant of the masking strategies (docs/masking.md gives their measured effect).

    Hand box (`hand` model, privileged): a square, centred on the wrist moved along the
    elbow -> wrist direction by `hand_shift` forearm lengths, with side `hand_side` forearm
    lengths; without a labelled elbow: centred on the wrist, side `hand_side_head` head sizes
    (MPII's PCKh head size, 0.6 x head-box diagonal); without either: `hand_side_person`
    person heights (200 px x MPII scale). Sides are at least `min_side` px.

    Whole-body box (`hand-body-nzl`, privileged): the box of all labelled joints, padded on
    every side by `body_pad` head sizes (without a head size: `body_pad_share` of its longer
    side). Hands reach beyond the wrists by about one head size.

    People without any joint in MPII (annorects with only objpos / scale / head box;
    `mask_jointless`): a box `jointless_width` x `jointless_height` person heights around
    objpos (else one hanging from the head box), for both models, since their hands could be
    anywhere on them.

    Inverse masking (fusion, Panoptic): the supervised box around each annotated hand is the
    box of its labelled keypoints padded by `inverse_pad` of its longer side, at least
    `inverse_min_pad` px (16 px: two stride-8 cells, more than the 1.5-cell reach of a
    keypoint's positive patch, so that at training scales >= 0.75 the hand's own positives lie
    inside its box; the encoder keeps positives supervised wherever they fall).

    Matching: `head_iou` (head-box IoU that makes two people the same), `wrist_match`
    (wrist distance, in head sizes, for the last-resort match; `wrist_match_px` when no head
    size is known).

    Control (`privileged-random`): `random_seed` seeds where the boxes of the same sizes go.
    """

    hand_shift: float = HandBoxRule.hand_shift
    hand_side: float = HandBoxRule.hand_side
    hand_side_head: float = HandBoxRule.hand_side_head
    hand_side_person: float = HandBoxRule.hand_side_person
    min_side: float = HandBoxRule.min_side
    body_pad: float = 1.0
    body_pad_share: float = 0.15
    mask_jointless: bool = True
    jointless_width: float = 0.8
    jointless_height: float = 1.1
    inverse_pad: float = 0.25
    inverse_min_pad: float = 16.0
    head_iou: float = 0.3
    wrist_match: float = 0.5
    wrist_match_px: float = 30.0
    random_seed: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> "MaskConfig":
        return cls(**dict(data or {}))


# ---- the complete annotation: MPII people per image --------------------------------------------
@dataclass
class MpiiPerson:
    """One person of MPII's complete annotation of an image (0-based pixels, MPII joint order)."""

    body: np.ndarray  # (16, 3); zeros where not labelled (all zeros for a person without joints)
    annorect_idx: int | None = None
    head_box: np.ndarray | None = None  # x1, y1, x2, y2
    head_size: float | None = None  # 0.6 x head-box diagonal (PCKh)
    objpos: np.ndarray | None = None  # x, y
    scale: float | None = None  # person height / 200 px

    def __post_init__(self) -> None:
        self.body = np.asarray(self.body, dtype=np.float64).reshape(16, 3)
        if self.head_box is not None:
            self.head_box = np.asarray(self.head_box, dtype=np.float64).reshape(4)
            if self.head_size is None:
                x1, y1, x2, y2 = self.head_box
                self.head_size = float(0.6 * np.hypot(x2 - x1, y2 - y1))
        if self.objpos is not None:
            self.objpos = np.asarray(self.objpos, dtype=np.float64).reshape(2)

    @property
    def labelled(self) -> np.ndarray:
        return (self.body[:, 2] > 0) & np.isfinite(self.body[:, :2]).all(axis=1)

    @property
    def has_joints(self) -> bool:
        return bool(self.labelled.any())

    def wrist(self, side: str) -> np.ndarray | None:
        j = ARM_JOINTS[side][0]
        return self.body[j, :2].copy() if self.labelled[j] else None

    def has_forearm(self, side: str) -> bool:
        """Whether wrist and elbow of this side are labelled and apart (the forearm rule applies)."""
        wj, ej = ARM_JOINTS[side]
        return bool(self.labelled[wj] and self.labelled[ej]
                    and np.linalg.norm(self.body[wj, :2] - self.body[ej, :2]) > 0)

    @classmethod
    def from_extra(cls, body: np.ndarray | None, extra: Mapping[str, Any]) -> "MpiiPerson":
        """From an adapter's per-person bookkeeping (mpii_annorect_idx, head_box, head_size, objpos, scale)."""
        idx, hs, scale = extra.get("mpii_annorect_idx"), extra.get("head_size"), extra.get("scale")
        return cls(body=np.zeros((16, 3)) if body is None else body,
                   annorect_idx=None if idx is None else int(idx), head_box=extra.get("head_box"),
                   head_size=None if hs is None else float(hs), objpos=extra.get("objpos"),
                   scale=None if scale is None else float(scale))


#: image key (the MPII file name without folders) -> the people of MPII's annotation of that image
MpiiIndex = dict[str, list[MpiiPerson]]


def image_key(name: str | None) -> str:
    """The key both annotations of an MPII image share: its file name without folders."""
    return Path(str(name or "")).name


def mpii_index(samples: Iterable[Sample], include_jointless: bool = True) -> MpiiIndex:
    """Index `body-mpii` samples of the MPII source (any layout) by image name.

    Each annotation becomes an `MpiiPerson` (its extra gives annorect index, head box, head size,
    objpos, scale); with `include_jointless`, also the annorects without joints that the
    adapters keep in `sample.extra['unannotated_people']`. Samples of one image found in several
    files are merged.
    """
    index: MpiiIndex = {}
    for s in samples:
        if s.model != "body-mpii":
            raise ValueError(f"mpii_index needs body-mpii samples (every MPII joint), got {s.model!r}")
        key = image_key(s.extra.get("mpii_image") or s.file_name)
        if not key:
            continue
        people = index.setdefault(key, [])
        for a in s.annotations:
            people.append(MpiiPerson.from_extra(a.keypoints, a.extra))
        if include_jointless:
            for extra in s.extra.get("unannotated_people", []) or []:
                people.append(MpiiPerson.from_extra(None, extra))
    return index


# ---- the annotated people of an MPII+NZL sample ---------------------------------------------------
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


def _labelled_xy(kps: np.ndarray, k: int) -> np.ndarray | None:
    if kps[k, 2] > 0 and np.isfinite(kps[k, :2]).all():
        return kps[k, :2].copy()
    return None


def annotated_people(sample: Sample) -> list[AnnotatedPerson]:
    """The people of a sample: `hand` instances grouped by `extra['person']`, one per person otherwise."""
    people: dict[Any, AnnotatedPerson] = {}
    for i, a in enumerate(sample.annotations):
        if a.iscrowd:
            continue
        key = a.extra.get("person", f"ann{i}")
        p = people.get(key)
        if p is None:
            idx = a.extra.get("mpii_annorect_idx")
            box = a.extra.get("head_box")
            hs = a.extra.get("head_size")
            p = people[key] = AnnotatedPerson(key=key, annorect_idx=None if idx is None else int(idx),
                                              head_box=None if box is None else np.asarray(box, float).reshape(4),
                                              head_size=None if hs is None else float(hs))
        p.annotations.append(i)
        kps = a.keypoints
        if a.model == "hand":
            side = {True: "left", False: "right"}.get(a.extra.get("is_left"))
            w = _labelled_xy(kps, 0)
            if side is not None and w is not None:
                p.wrists[side] = w
            elif w is not None:
                p.wrists.setdefault("any%d" % i, w)
        elif a.model == "hand-body-nzl":
            for side in ("left", "right"):
                w = _labelled_xy(kps, _NZL_WRIST[side])
                if w is not None:
                    p.wrists[side] = w
                e = _labelled_xy(kps, _NZL_ELBOW[side])
                if e is not None:
                    p.elbows[side] = e
    return list(people.values())


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    """IoU of two x1, y1, x2, y2 boxes."""
    iw = min(a[2], b[2]) - max(a[0], b[0])
    ih = min(a[3], b[3]) - max(a[1], b[1])
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def match_people(annotated: Sequence[AnnotatedPerson], people: Sequence[MpiiPerson],
                 config: MaskConfig = MaskConfig()) -> tuple[list[int | None], list[str]]:
    """For each annotated person the index of its MPII person (or None), and how each was matched.

    Order: annorect index (checked against the head boxes when both have one), head-box IoU,
    wrist distance (module docstring). Every MPII person is matched at most once.
    """
    match: list[int | None] = [None] * len(annotated)
    how = ["none"] * len(annotated)
    taken: set[int] = set()
    # (1) annorect index
    by_idx = {p.annorect_idx: j for j, p in enumerate(people) if p.annorect_idx is not None}
    for i, a in enumerate(annotated):
        j = by_idx.get(a.annorect_idx) if a.annorect_idx is not None else None
        if j is None or j in taken:
            continue
        other = people[j]
        if a.head_box is not None and other.head_box is not None and _iou(a.head_box, other.head_box) < config.head_iou:
            continue
        match[i], how[i] = j, "annorect_idx"
        taken.add(j)
    # (2) head-box overlap, best pairs first
    pairs = []
    for i, a in enumerate(annotated):
        if match[i] is not None or a.head_box is None:
            continue
        for j, p in enumerate(people):
            if j not in taken and p.head_box is not None:
                iou = _iou(a.head_box, p.head_box)
                if iou >= config.head_iou:
                    pairs.append((-iou, i, j))
    for _, i, j in sorted(pairs):
        if match[i] is None and j not in taken:
            match[i], how[i] = j, "head_box"
            taken.add(j)
    # (3) wrists
    pairs = []
    for i, a in enumerate(annotated):
        if match[i] is not None or not a.wrists:
            continue
        for j, p in enumerate(people):
            if j in taken:
                continue
            hs = p.head_size or a.head_size
            limit = config.wrist_match * hs if hs else config.wrist_match_px
            dists = []
            for side, w in a.wrists.items():
                sides = (side,) if side in ARM_JOINTS else tuple(ARM_JOINTS)
                cand = [p.wrist(s) for s in sides]
                cand = [np.linalg.norm(w - c) for c in cand if c is not None]
                if cand:
                    dists.append(min(cand))
            if dists and min(dists) <= limit:
                pairs.append((min(dists) / limit, i, j))
    for _, i, j in sorted(pairs):
        if match[i] is None and j not in taken:
            match[i], how[i] = j, "wrist"
            taken.add(j)
    return match, how


# ---- regions ------------------------------------------------------------------------------------
def hand_box(person: MpiiPerson, side: str, config: MaskConfig = MaskConfig()) -> np.ndarray | None:
    """The estimated box (x, y, w, h) of one hand of an MPII person; None without a labelled wrist.

    The rule of `pifhands.annotations.handbox` with this config's constants: with a labelled elbow,
    centre = wrist + hand_shift * (wrist - elbow), side = hand_side * forearm length; without,
    centre = wrist, side = hand_side_head * head size (or hand_side_person * 200 * scale).
    """
    wj, ej = ARM_JOINTS[side]
    if not person.labelled[wj]:
        return None
    rule = HandBoxRule(config.hand_shift, config.hand_side, config.hand_side_head, config.hand_side_person,
                       config.min_side)
    elbow = person.body[ej, :2] if person.has_forearm(side) else None
    return estimate_hand_box(person.body[wj, :2], elbow, person.head_size, person.scale, rule)


def body_box(person: MpiiPerson, config: MaskConfig = MaskConfig()) -> np.ndarray | None:
    """The padded box (x, y, w, h) of all labelled joints of an MPII person; None without joints."""
    lab = person.labelled
    if not lab.any():
        return None
    xy = person.body[lab, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if person.head_box is not None:  # the head rectangle is part of the person too
        lo = np.minimum(lo, person.head_box[:2])
        hi = np.maximum(hi, person.head_box[2:])
    pad = config.body_pad * person.head_size if person.head_size else config.body_pad_share * float((hi - lo).max())
    pad = max(pad, config.min_side / 2)
    return np.array([lo[0] - pad, lo[1] - pad, hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad])


def jointless_box(person: MpiiPerson, config: MaskConfig = MaskConfig()) -> np.ndarray | None:
    """A box for an MPII person without joints: around objpos (200 px x scale tall), else below the head box."""
    if person.objpos is not None and person.scale:
        height = 200.0 * person.scale
        w, h = config.jointless_width * height, config.jointless_height * height
        return np.array([person.objpos[0] - w / 2, person.objpos[1] - h / 2, w, h])
    if person.head_box is not None and person.head_size:
        x1, y1, x2, y2 = person.head_box
        cx = 0.5 * (x1 + x2)
        height = (y2 - y1) * 7.5  # MPII head rectangles are about 1/7.5 of a standing person
        w = config.jointless_width * height
        return np.array([cx - w / 2, y1 - 0.1 * height, w, config.jointless_height * height])
    return None


def _clip(box: np.ndarray, width: int, height: int) -> np.ndarray | None:
    """Clip an x, y, w, h box to the image (None if nothing is left); unchanged when the size is unknown."""
    if width <= 0 or height <= 0:
        return box
    x0, y0 = max(box[0], 0.0), max(box[1], 0.0)
    x1, y1 = min(box[0] + box[2], width - 1.0), min(box[1] + box[3], height - 1.0)
    if x1 <= x0 or y1 <= y0:
        return None
    return np.array([x0, y0, x1 - x0, y1 - y0])


def privileged_regions(sample: Sample, people: Sequence[MpiiPerson], config: MaskConfig = MaskConfig()
                       ) -> tuple[np.ndarray, list[dict[str, Any]]]:
    """Ignore boxes (N, 4) for the MPII people of this image that the sample does not annotate.

    Returns the boxes and, per box, a JSON-clean record (which MPII person, which kind of box).
    """
    annotated = annotated_people(sample)
    match, _ = match_people(annotated, people, config)
    matched = {j for j in match if j is not None}
    boxes, info = [], []
    for j, person in enumerate(people):
        if j in matched:
            continue
        found: list[tuple[str, np.ndarray | None]] = []
        if not person.has_joints:
            if config.mask_jointless:
                found.append(("person-without-joints", jointless_box(person, config)))
        elif sample.model == "hand":
            found.extend((f"{side}-hand", hand_box(person, side, config)) for side in ("left", "right"))
        else:
            found.append(("body", body_box(person, config)))
        for kind, box in found:
            box = None if box is None else _clip(box, sample.width, sample.height)
            if box is None:
                continue
            boxes.append(box)
            info.append({"mpii_person": j, "annorect_idx": person.annorect_idx, "kind": kind})
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4), info


def _with(sample: Sample, **changes: Any) -> Sample:
    """A new Sample with some fields replaced (annotations list copied, extra dict copied)."""
    extra = dict(sample.extra)
    extra.update(changes.pop("extra", {}))
    return replace(sample, annotations=list(sample.annotations), extra=extra, **changes)


def masking_source(sample: Sample) -> str:
    """'mpii-nzl', 'panoptic' or '' : which masking a sample's source calls for (synthetic twins included)."""
    from pifhands.datasets.registry import SYNTHETIC_NAMES

    src = SYNTHETIC_NAMES.get(sample.source, sample.source)
    return src if src in ("mpii-nzl", "panoptic") else ""


def is_mpii_frame(sample: Sample) -> bool:
    """Whether an MPII+NZL sample's frame comes from MPII (its `is_mpii` flag, or any instance's)."""
    if sample.extra.get("is_mpii") is not None:
        return bool(sample.extra["is_mpii"])
    return any(bool(a.extra.get("is_mpii")) for a in sample.annotations)


def privileged_sample(sample: Sample, index: MpiiIndex, config: MaskConfig = MaskConfig()) -> Sample:
    """One MPII+NZL sample with ignore boxes over the people MPII annotates and it does not.

    NZSL frames and frames the index does not hold come back unchanged (a copy) with
    `extra['masking']` saying why.
    """
    if sample.model not in ("hand", "hand-body-nzl"):
        raise ValueError(f"privileged masking serves the hand and hand-body-nzl models, not {sample.model!r}")
    if not is_mpii_frame(sample):
        return _with(sample, extra={"masking": {"strategy": "privileged", "status": "not an MPII frame"}})
    key = image_key(sample.extra.get("mpii_image") or next(
        (a.extra.get("mpii_image") for a in sample.annotations if a.extra.get("mpii_image")), ""))
    people = index.get(key)
    if people is None:
        return _with(sample, extra={"masking": {"strategy": "privileged", "status": "image not in the MPII index",
                                                "mpii_image": key}})
    boxes, info = privileged_regions(sample, people, config)
    return _with(sample, ignore_boxes=np.concatenate([sample.ignore_boxes, boxes]),
                 extra={"masking": {"strategy": "privileged", "status": "masked", "mpii_image": key,
                                    "mpii_people": len(people),
                                    "unannotated_people": len({r["mpii_person"] for r in info}),
                                    "regions": info}})


def random_boxes_like(boxes: np.ndarray, width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """Boxes (x, y, w, h) of the same sizes as `boxes`, each placed uniformly at random inside the image."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w = np.minimum(boxes[:, 2], width - 1.0)
    h = np.minimum(boxes[:, 3], height - 1.0)
    x = rng.uniform(0.0, 1.0, len(boxes)) * (width - 1.0 - w)
    y = rng.uniform(0.0, 1.0, len(boxes)) * (height - 1.0 - h)
    return np.stack([x, y, w, h], axis=1)


def privileged_random_sample(sample: Sample, index: MpiiIndex, config: MaskConfig = MaskConfig()) -> Sample:
    """The ablation's control: privileged masking's boxes, each moved to a random place of the image.

    The same number of boxes of the same sizes (so the same ignored area, up to overlaps), but
    wherever chance puts them instead of over the unannotated people. The places depend only on
    `config.random_seed` and the image id.
    """
    masked = privileged_sample(sample, index, config)
    info = masked.extra["masking"]
    n0 = len(sample.ignore_boxes)
    added = masked.ignore_boxes[n0:]
    if info["status"] != "masked" or not len(added):
        return _with(masked, extra={"masking": dict(info, strategy="privileged-random")})
    rng = np.random.default_rng([int(config.random_seed), int(sample.image_id) & 0x7FFFFFFF, RANDOM_BOX_SALT])
    moved = random_boxes_like(added, sample.width, sample.height, rng)
    return _with(masked, ignore_boxes=np.concatenate([sample.ignore_boxes, moved]),
                 extra={"masking": dict(info, strategy="privileged-random",
                                        random_boxes=[[round(float(v), 2) for v in b] for b in moved])})


# ---- inverse masking -----------------------------------------------------------------------------
class OutsideBoxesMask:
    """A (height, width) bool ignore mask that is True outside every box, built only when read.

    Behaves as an array wherever numpy converts it (`np.asarray(mask)`, which the augmentation
    and the encoder do), but stores only the boxes: a Panoptic training set of thousands of
    full-resolution images keeps a few numbers per image instead of a mask each. Pixel (u, v)
    is inside a box x, y, w, h when x <= u <= x + w and y <= v <= y + h, as the encoder tests
    cell positions against ignore boxes.
    """

    def __init__(self, width: int, height: int, boxes: np.ndarray, base: np.ndarray | None = None) -> None:
        if width <= 0 or height <= 0:
            raise ValueError(f"an ignore mask needs the image size, got {width} x {height}")
        self.width, self.height = int(width), int(height)
        self.boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        self.base = None if base is None else np.asarray(base, dtype=bool)

    shape = property(lambda self: (self.height, self.width))
    ndim = 2
    dtype = np.dtype(bool)

    def inside(self) -> np.ndarray:
        """(height, width) bool: pixels inside at least one box (the supervised ones)."""
        out = np.zeros(self.shape, dtype=bool)
        u = np.arange(self.width)
        v = np.arange(self.height)
        for x, y, w, h in self.boxes:
            cols = (u >= x) & (u <= x + w)
            rows = (v >= y) & (v <= y + h)
            out[np.ix_(rows, cols)] = True
        return out

    def materialize(self) -> np.ndarray:
        mask = ~self.inside()
        if self.base is not None:
            mask |= self.base
        return mask

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        mask = self.materialize()
        return mask if dtype is None else mask.astype(dtype)

    def __getitem__(self, item: Any) -> Any:
        return self.materialize()[item]

    def __repr__(self) -> str:
        return f"OutsideBoxesMask({self.width}x{self.height}, {len(self.boxes)} boxes)"


def supervised_boxes(sample: Sample, config: MaskConfig = MaskConfig()) -> np.ndarray:
    """(N, 4) padded boxes around each instance's labelled keypoints of known types (x, y, w, h)."""
    boxes = []
    known = sample.types_known()
    for a in sample.annotations:
        vis = a.visible & known & np.isfinite(a.keypoints[:, :2]).all(axis=1)
        if a.iscrowd or not vis.any():
            continue
        xy = a.keypoints[vis, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = max(config.inverse_pad * float((hi - lo).max()), config.inverse_min_pad)
        boxes.append([lo[0] - pad, lo[1] - pad, hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad])
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)


def inverse_mask_sample(sample: Sample, config: MaskConfig = MaskConfig()) -> Sample:
    """A Panoptic sample whose loss is confined to the boxes around its annotated hands.

    The ignore mask is True outside the padded box of every instance (`supervised_boxes`), and
    `known_types` is made explicit, so every type the source does not annotate stays ignored
    everywhere (in `hand-body-nzl`: everything but the right hand). An image without instances
    is ignored completely.
    """
    boxes = supervised_boxes(sample, config)
    base = None if sample.ignore_mask is None else np.asarray(sample.ignore_mask, dtype=bool)
    mask = OutsideBoxesMask(sample.width, sample.height, boxes, base)
    return _with(sample, ignore_mask=mask, known_types=sample.types_known().copy(),
                 extra={"masking": {"strategy": "inverse", "status": "masked",
                                    "supervised_boxes": [[round(float(v), 2) for v in b] for b in boxes]}})


# ---- the strategies -------------------------------------------------------------------------------
def default(samples: Iterable[Sample]) -> list[Sample]:
    """The samples as they come (a new list, the same objects)."""
    return list(samples)


def privileged(samples: Iterable[Sample], index: MpiiIndex, config: MaskConfig = MaskConfig(),
               randomised: bool = False) -> list[Sample]:
    """Privileged masking on the MPII+NZL samples; other sources pass unchanged.

    `randomised`: the control `privileged-random` (`privileged_random_sample`) instead.
    """
    out = []
    n_frames = n_found = 0
    one = privileged_random_sample if randomised else privileged_sample
    for s in samples:
        if masking_source(s) == "mpii-nzl":
            s2 = one(s, index, config)
            status = s2.extra["masking"]["status"]
            n_frames += status != "not an MPII frame"
            n_found += status == "masked"
            out.append(s2)
        else:
            out.append(s)
    if n_frames and n_found < n_frames:
        LOG.warning("privileged masking: %d of %d MPII frames are not in the MPII index (left unmasked)",
                    n_frames - n_found, n_frames)
    return out


def inverse_masking(samples: Iterable[Sample], config: MaskConfig = MaskConfig()) -> list[Sample]:
    """Inverse masking on the Panoptic samples; other sources pass unchanged."""
    return [inverse_mask_sample(s, config) if masking_source(s) == "panoptic" else s for s in samples]


def fusion(samples: Iterable[Sample], index: MpiiIndex | None, config: MaskConfig = MaskConfig()) -> list[Sample]:
    """Privileged masking on MPII+NZL samples and inverse masking on Panoptic samples."""
    samples = list(samples)
    if index is None:
        index = {}
    return inverse_masking(privileged(samples, index, config), config)


def apply_strategy(name: str, samples: Iterable[Sample], index: MpiiIndex | None = None,
                   config: MaskConfig = MaskConfig()) -> list[Sample]:
    """Apply strategy `name` ('default', 'privileged', 'fusion', or the control 'privileged-random') to samples.

    `index` (from `mpii_index`) is required by 'privileged' and 'fusion' when the samples hold
    MPII+NZL frames from MPII.
    """
    samples = list(samples)
    if name == "default":
        return default(samples)
    if name not in STRATEGIES:
        raise ValueError(f"unknown strategy {name!r}: choose one of {', '.join(STRATEGIES)}")
    needs_index = any(masking_source(s) == "mpii-nzl" and is_mpii_frame(s) for s in samples)
    if needs_index and index is None:
        raise ValueError(f"strategy {name!r} needs MPII's complete annotation (an MpiiIndex) for the MPII+NZL "
                         "frames taken from MPII")
    if name in PRIVILEGED_STRATEGIES:
        return privileged(samples, index or {}, config, randomised=name == "privileged-random")
    return fusion(samples, index, config)


def apply_to_records(name: str, records: Sequence[tuple[Any, Sample]], index: MpiiIndex | None = None,
                     config: MaskConfig = MaskConfig()) -> list[tuple[Any, Sample]]:
    """The same on training records (image reference, Sample): the references are kept."""
    samples = apply_strategy(name, [s for _, s in records], index, config)
    return [(ref, s) for (ref, _), s in zip(records, samples)]


# ---- inspection ---------------------------------------------------------------------------------
def ignored_pixels(sample: Sample) -> np.ndarray:
    """(height, width) bool: the pixels the sample's ignore boxes and ignore mask leave without loss.

    Uses the encoder's rule for boxes (x <= u <= x + w, y <= v <= y + h); for figures and checks.
    """
    h, w = int(sample.height), int(sample.width)
    out = np.zeros((h, w), dtype=bool)
    u, v = np.arange(w), np.arange(h)
    for x, y, bw, bh in sample.ignore_boxes:
        out[np.ix_((v >= y) & (v <= y + bh), (u >= x) & (u <= x + bw))] = True
    if sample.ignore_mask is not None:
        m = np.asarray(sample.ignore_mask, dtype=bool)
        out |= m[:h, :w]
    return out


def stand_in_people(sample: Sample) -> list[MpiiPerson]:
    """MPII-side stand-ins for the people a sample annotates (wrists, elbows, head box / size).

    For checks of the box rules on real annotated hands (docs/masking.md, `show-masks
    --hold-out`): the people are treated as if MPII listed them and MPII+NZL did not.
    """
    out = []
    for p in annotated_people(sample):
        body = np.zeros((16, 3))
        for side, (wj, ej) in ARM_JOINTS.items():
            if side in p.wrists:
                body[wj] = (*p.wrists[side], 2.0)
            if side in p.elbows:
                body[ej] = (*p.elbows[side], 2.0)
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


def hand_box_check(hands: Iterable[tuple[MpiiPerson, str, np.ndarray]], config: MaskConfig = MaskConfig()
                   ) -> dict[str, Any]:
    """How often `hand_box` contains the real hand: over (person, side, (21, 3) hand keypoints) triples.

    A hand counts when its MPII wrist is labelled and it has at least two labelled keypoints;
    it is contained when all of them lie in the box. Reported per rule (`elbow`: forearm
    rule; `head`: no elbow, head-size rule), with the median ratio of box area to the hand's
    own keypoint-box area (square of its longer side).
    """
    rows: dict[str, list[tuple[bool, float]]] = {"elbow": [], "head": []}
    for person, side, hand in hands:
        hand = np.asarray(hand, dtype=np.float64).reshape(_N_HAND, 3)
        lab = (hand[:, 2] > 0) & np.isfinite(hand[:, :2]).all(axis=1)
        box = hand_box(person, side, config)
        if box is None or lab.sum() < 2:
            continue
        rule = "elbow" if person.has_forearm(side) else "head"
        if rule == "head" and not person.head_size:
            continue
        side_len = max(float(np.ptp(hand[lab, :2], axis=0).max()), 1.0)
        rows[rule].append((hand_contained(box, hand), float(box[2] * box[3]) / side_len ** 2))
    out: dict[str, Any] = {}
    for rule, r in list(rows.items()) + [("all", rows["elbow"] + rows["head"])]:
        ok = [c for c, _ in r]
        out[rule] = {"hands": len(r), "contained": int(sum(ok)),
                     "share": round(float(np.mean(ok)), 4) if r else None,
                     "median_area_ratio": round(float(np.median([a for _, a in r])), 2) if r else None}
    return out
