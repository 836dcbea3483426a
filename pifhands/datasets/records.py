"""The source-neutral record every adapter fills, and the small helpers the adapters share.

Each adapter reads one on-disk format into `RawImage`s: per person the 16 MPII body joints, the
hands (21 joints each, with their side when the source knows it), the further parts only
COCO-WholeBody has (`PART_SIZES`: COCO's head points, the feet, the face) and bookkeeping in
`extra`; per image what the source annotates at all (`Coverage`). `pifhands.datasets.mapping.to_samples`
then maps the records onto a keypoint model by keypoint names, in one place for every source.

All coordinates here are 0-based pixels (the centre of the top-left pixel is (0, 0)); visibility
follows COCO: 0 not labelled, 1 labelled but occluded, 2 labelled and visible.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from pifhands.errors import UserError


#: MPII joint ids (the order of body-mpii)
R_ANKLE, R_KNEE, R_HIP, L_HIP, L_KNEE, L_ANKLE, PELVIS, THORAX, UPPER_NECK, HEAD_TOP = range(10)
R_WRIST, R_ELBOW, R_SHOULDER, L_SHOULDER, L_ELBOW, L_WRIST = range(10, 16)

N_BODY, N_HAND = 16, 21
#: the further parts of a person record, by name, and their joint counts: `head` (COCO's nose, left
#: and right eye, left and right ear), `feet` and `face` (COCO-WholeBody's `foot_kpts`, `face_kpts`)
PART_SIZES = {"head": 5, "feet": 6, "face": 68}


@dataclass
class RawHand:
    """One hand: (21, 3) keypoints in dataset hand order, its side if known and an optional box."""

    keypoints: np.ndarray
    side: str | None = None  # 'left' | 'right' (the person's side) | None: unknown
    box: np.ndarray | None = None  # x, y, w, h as shipped
    area: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.keypoints = np.asarray(self.keypoints, dtype=np.float64).reshape(N_HAND, 3)
        if self.side not in (None, "left", "right"):
            raise ValueError(f"hand side must be 'left', 'right' or None, got {self.side!r}")

    @property
    def n_labelled(self) -> int:
        return int((self.keypoints[:, 2] > 0).sum())


@dataclass
class RawPerson:
    """One annotated person: MPII body joints (16, 3; zeros where absent), hands and further parts
    (`parts`: name in `PART_SIZES` -> (n, 3) in that part's order; a part left out is all zeros)."""

    body: np.ndarray = field(default_factory=lambda: np.zeros((N_BODY, 3)))
    hands: list[RawHand] = field(default_factory=list)
    bbox: np.ndarray | None = None  # x, y, w, h of the person as shipped (COCO)
    area: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    parts: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.body = np.asarray(self.body, dtype=np.float64).reshape(N_BODY, 3)
        unknown = [name for name in self.parts if name not in PART_SIZES]
        if unknown:
            raise ValueError(f"unknown person parts {unknown}; parts are {', '.join(PART_SIZES)}")
        self.parts = {name: np.asarray(v, dtype=np.float64).reshape(PART_SIZES[name], 3)
                      for name, v in self.parts.items()}

    def part(self, name: str) -> np.ndarray:
        """(n, 3) keypoints of a further part (`PART_SIZES`), zeros if this person has none."""
        return self.parts.get(name, np.zeros((PART_SIZES[name], 3)))

    def hand(self, side: str) -> RawHand | None:
        for h in self.hands:
            if h.side == side:
                return h
        return None

    @property
    def left_hand(self) -> np.ndarray:
        """(21, 3) left hand keypoints, zeros if this person has none (the writers' interface)."""
        h = self.hand("left")
        return h.keypoints if h is not None else np.zeros((N_HAND, 3))

    @property
    def right_hand(self) -> np.ndarray:
        h = self.hand("right")
        return h.keypoints if h is not None else np.zeros((N_HAND, 3))


@dataclass(frozen=True)
class Coverage:
    """What a source annotates at all: which body joints, which hands."""

    body: tuple[bool, ...] = (False,) * N_BODY
    left_hand: bool = False
    right_hand: bool = False
    unsided_hands: bool = False  # hands whose side the source does not give (FreiHAND, ...)
    parts: tuple[str, ...] = ()  # the further parts (`PART_SIZES`) the source annotates

    @staticmethod
    def full_body() -> tuple[bool, ...]:
        return (True,) * N_BODY

    def body_array(self) -> np.ndarray:
        return np.asarray(self.body, dtype=bool)


@dataclass
class RawImage:
    """One image of a source with every annotated person."""

    file_name: str  # relative to image_root (see `image_root`)
    width: int
    height: int
    persons: list[RawPerson]
    coverage: Coverage
    image_id: int = 0
    image_root: str = ""  # absolute directory the file name is relative to
    ignore_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # x, y, w, h
    extra: dict[str, Any] = field(default_factory=dict)
    unlabelled_boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))  # see Sample
    #: further part name -> (n, 4) boxes where a person's part is not labelled although the source
    #: annotates that part: unlabelled boxes only for the models that read the part
    part_regions: dict[str, np.ndarray] = field(default_factory=dict)

    def path(self) -> Path:
        return Path(self.image_root) / self.file_name


# ---- what a reader hands over is checked in one place --------------------------------------------
@dataclass
class SanityReport:
    """What `sanitize_images` changed: keypoints taken as not labelled, images dropped, and why."""

    nonfinite: int = 0
    far: int = 0
    outside_root: list[str] = field(default_factory=list)

    def messages(self, source: str) -> list[str]:
        out = []
        if self.nonfinite:
            out.append(f"{source}: {self.nonfinite} labelled keypoints with NaN/inf coordinates taken as not labelled")
        if self.far:
            out.append(f"{source}: {self.far} labelled keypoints more than an image side outside their image "
                       "taken as not labelled")
        if self.outside_root:
            out.append(f"{source}: {len(self.outside_root)} images skipped whose file name leaves the dataset "
                       f"folders (absolute or with '..'), first: {self.outside_root[0]!r}")
        return out


def _clean_points(kps: np.ndarray, width: int, height: int, report: SanityReport) -> np.ndarray:
    """`kps` (K, 3) with labelled points that are not finite, or far outside a known image size, unlabelled."""
    kps = np.array(kps, dtype=np.float64, copy=True)
    vis = np.nan_to_num(kps[:, 2], nan=0.0, posinf=0.0, neginf=0.0)
    kps[:, 2] = vis
    labelled = vis > 0
    finite = np.isfinite(kps[:, :2]).all(axis=1)
    bad = labelled & ~finite
    report.nonfinite += int(bad.sum())
    if width > 0 and height > 0:
        reach = float(max(width, height))
        with np.errstate(invalid="ignore"):
            far = labelled & finite & ((kps[:, 0] < -reach) | (kps[:, 0] > width + reach)
                                       | (kps[:, 1] < -reach) | (kps[:, 1] > height + reach))
        report.far += int(far.sum())
        bad |= far
    kps[bad] = 0.0
    kps[~labelled & ~finite, :2] = 0.0
    return kps


def inside_roots(file_name: str, roots: Sequence[str | Path]) -> bool:
    """Whether a relative `file_name` stays inside one of `roots` once joined (lexically: symlinks allowed)."""
    if not file_name:
        return True
    for root in roots:
        base = os.path.normpath(os.path.abspath(root))
        joined = os.path.normpath(os.path.join(base, file_name))
        if joined == base or joined.startswith(base.rstrip(os.sep) + os.sep):
            return True
    return False


def sanitize_images(images: list[RawImage], roots: Sequence[str | Path]) -> tuple[list[RawImage], SanityReport]:
    """The images whose files lie inside `roots` (and their own image root), with broken keypoints
    (NaN/inf, or more than an image side outside the image) taken as not labelled, and a report."""
    report = SanityReport()
    kept = []
    for im in images:
        if not inside_roots(im.file_name, [im.image_root or "."] + list(roots)) or "\0" in im.file_name:
            report.outside_root.append(im.file_name)
            continue
        for person in im.persons:
            person.body = _clean_points(person.body, im.width, im.height, report)
            for hand in person.hands:
                hand.keypoints = _clean_points(hand.keypoints, im.width, im.height, report)
            person.parts = {name: _clean_points(v, im.width, im.height, report) for name, v in person.parts.items()}
        kept.append(im)
    return kept, report


# ---- small helpers shared by the adapters --------------------------------------------------------
def read_json_file(path: Path | str, what: str = "") -> Any:
    """The parsed content of a JSON file; an error naming the file (as `what` + path) if it cannot be read."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"cannot read {what}{path}: {exc}") from None


def check_unique_ids(entries: Sequence[dict[str, Any]], what: str = "image") -> None:
    """A UserError naming the first repeated `id` among COCO entries (their annotations would be ambiguous)."""
    seen: set[int] = set()
    for e in entries:
        i = int(e["id"])
        if i in seen:
            raise UserError(f"{what} id {i} appears more than once; ids must be unique (which {what} do its "
                            f"annotations belong to?)")
        seen.add(i)


def as_points(data: Any, n: int, flag_map: str = "label") -> np.ndarray:
    """(n, 3) float array from a nested list [[x, y, flag], ...] or a flat list.

    `flag_map='label'`: flag > 0 means labelled, written as v = 2 (sources without occlusion info).
    `flag_map='coco'`: the flag is already a COCO visibility (0, 1, 2), kept (values > 2 become 2).
    """
    arr = np.asarray(data, dtype=np.float64)
    if arr.size == 0:
        return np.zeros((n, 3))
    arr = arr.reshape(n, -1)
    out = np.zeros((n, 3))
    out[:, :2] = arr[:, :2]
    flag = arr[:, 2] if arr.shape[1] > 2 else np.ones(n)
    if flag_map == "label":
        out[:, 2] = np.where(flag > 0, 2.0, 0.0)
    else:
        out[:, 2] = np.clip(np.round(flag), 0, 2)
    out[out[:, 2] == 0, :2] = 0.0
    return out


def head_box_flat(box: Any) -> list[float] | None:
    """A head box as [x1, y1, x2, y2] from [[x1, y1], [x2, y2]] or a flat list; None if absent."""
    if box is None:
        return None
    arr = np.asarray(box, dtype=np.float64).reshape(-1)
    if arr.size != 4 or not np.isfinite(arr).all():
        return None
    return [float(v) for v in arr]


def pckh_head_size(box: Sequence[float] | None) -> float | None:
    """MPII's PCKh normaliser: 0.6 x the head box diagonal."""
    if box is None:
        return None
    x1, y1, x2, y2 = box
    return float(0.6 * np.hypot(x2 - x1, y2 - y1))


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) from the image header, (0, 0) if the file is missing or unreadable."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            return int(im.width), int(im.height)
    except (OSError, ValueError):
        return 0, 0


def resolve_image_root(candidates: Iterable[Path], probe: Sequence[str], explicit: Path | str | None = None) -> Path:
    """The first candidate directory holding one of the first probe file names (else the first one)."""
    if explicit is not None:
        return Path(explicit).resolve()
    cands = [Path(c).resolve() for c in candidates]
    probe = [p for p in probe if p][:8]
    for c in cands:
        if any((c / p).is_file() for p in probe):
            return c
    return cands[0]


def fill_sizes(images: list[RawImage]) -> None:
    """Read width/height from the image header where the annotation does not give them.

    Each file is read once per call (records of one image share it); nothing is kept between calls.
    """
    sizes: dict[Path, tuple[int, int]] = {}
    for im in images:
        if im.width <= 0 or im.height <= 0:
            path = im.path()
            if path not in sizes:
                sizes[path] = image_size(path)
            im.width, im.height = sizes[path]


# ---- joint-order geometry -----------------------------------------------------------------------
def hip_ankle_swapped(body: np.ndarray, side: str = "left") -> np.ndarray:
    """Which persons (N, 16, 3 MPII bodies) look as if hip and ankle of `side` were swapped.

    MPII's pelvis is the midpoint of the hips (within 1.5 % of the torso for 99 % of the
    validation persons). Test 1, when pelvis and both hips are labelled: the given hip puts that
    midpoint more than 0.25 torso away from the pelvis while the ankle in its place puts it within
    half that error. Test 2, when the other hip is missing: the ankle lies within half the
    hip-pelvis distance of the pelvis, and the hip more than half a torso away.
    """
    b = np.asarray(body, dtype=np.float64).reshape(-1, N_BODY, 3)
    hip, ank, other = (L_HIP, L_ANKLE, R_HIP) if side == "left" else (R_HIP, R_ANKLE, L_HIP)
    lab = b[:, :, 2] > 0
    xy = b[:, :, :2]
    torso = np.linalg.norm(xy[:, THORAX] - xy[:, PELVIS], axis=1)
    hip_width = 2.0 * np.linalg.norm(xy[:, other] - xy[:, PELVIS], axis=1)
    scale = np.where(lab[:, THORAX] & (torso > 0), torso, hip_width)
    scale = np.where(scale > 0, scale, np.nan)
    with np.errstate(invalid="ignore", divide="ignore"):
        e_asis = np.linalg.norm(xy[:, PELVIS] - 0.5 * (xy[:, other] + xy[:, hip]), axis=1) / scale
        e_swap = np.linalg.norm(xy[:, PELVIS] - 0.5 * (xy[:, other] + xy[:, ank]), axis=1) / scale
        test1 = lab[:, [PELVIS, other, hip, ank]].all(axis=1) & (e_asis > 0.25) & (e_swap < 0.5 * e_asis)
        d_hip = np.linalg.norm(xy[:, hip] - xy[:, PELVIS], axis=1)
        d_ank = np.linalg.norm(xy[:, ank] - xy[:, PELVIS], axis=1)
        test2 = (lab[:, [PELVIS, hip, ank, THORAX]].all(axis=1) & ~lab[:, other]
                 & (d_ank < 0.5 * d_hip) & (d_hip > 0.5 * torso))
    return np.nan_to_num(test1 | test2).astype(bool)


def swap_hip_ankle(body: np.ndarray, side: str = "left") -> np.ndarray:
    """A copy of one (16, 3) body with hip and ankle of `side` exchanged."""
    hip, ank = (L_HIP, L_ANKLE) if side == "left" else (R_HIP, R_ANKLE)
    out = np.array(body, dtype=np.float64, copy=True)
    out[[hip, ank]] = out[[ank, hip]]
    return out


def check_body_order(persons: list[RawPerson], fix: bool) -> int:
    """Flag (and with `fix` repair) persons whose left hip and left ankle look swapped; the count."""
    if not persons:
        return 0
    bodies = np.stack([p.body for p in persons])
    n = 0
    for side in ("left", "right"):
        for i in np.flatnonzero(hip_ankle_swapped(bodies, side)):
            p = persons[i]
            p.extra.setdefault("order_suspect", []).append(f"{side}_hip<->{side}_ankle")
            if fix and side == "left":
                p.body = swap_hip_ankle(p.body, side)
                p.extra["order_fixed"] = True
            n += 1
    return n
