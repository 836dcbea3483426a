"""Sanity checks of the datasets under a data root: counts and problems per source.

`check_data_root(root)` finds every dataset folder (see `sources.DATA_ROOT_DIRS` and
datasets/README.md), reads each annotation file with the same adapters training uses and
reports, per file: images, persons (with at least one labelled keypoint), hands (with at least
one labelled keypoint) and problems. Errors: unreadable annotations, missing images, labelled
keypoints outside the image by more than the tolerance. Warnings: duplicate image files (same
content hash, different images of one source; the identical per-hand copies of one CMU frame
are expected), joint-order suspicions (hip/ankle swapped; tip-first finger order), images
with identical keypoints (FreiHAND's four renderings of each hand), images without a file name,
adapter notes.
"""
from __future__ import annotations

import hashlib
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from pifhands.errors import UserError
from pifhands.datasets.registry import (DATA_ROOT_DIRS, DATASET_NAMES, FORMATS, SYNTHETIC_NAMES, RawImage, base_dataset,
                                        detect_format, find_annotations, load_raw)

ERROR, WARNING = "error", "warning"
KINDS = ("unreadable", "missing-image", "outside", "duplicate", "joint-order", "finger-order", "same-keypoints",
         "no-image-name", "note")


@dataclass
class Problem:
    severity: str
    kind: str
    where: str
    message: str


@dataclass
class SourceReport:
    """Counts and problems of one annotation file (or hand_labels split) of one dataset."""

    dataset: str
    path: str
    format: str
    images: int = 0
    persons: int = 0
    hands: int = 0
    persons_without_keypoints: int = 0
    problems: list[Problem] = field(default_factory=list)

    def count(self, kind: str) -> int:
        return sum(1 for p in self.problems if p.kind == kind)

    @property
    def errors(self) -> int:
        return sum(1 for p in self.problems if p.severity == ERROR)

    @property
    def warnings(self) -> int:
        return sum(1 for p in self.problems if p.severity == WARNING)


def _labelled_points(im: RawImage) -> np.ndarray:
    """(N, 2) every labelled keypoint (bodies and hands) of an image."""
    parts = [p.body for p in im.persons] + [h.keypoints for p in im.persons for h in p.hands]
    if not parts:
        return np.zeros((0, 2))
    pts = np.concatenate(parts)
    return pts[pts[:, 2] > 0, :2]


def outside_points(im: RawImage, tolerance: float | None = None) -> np.ndarray:
    """Labelled keypoints further outside the image than `tolerance` px (default 2 % of the longer side + 1)."""
    if im.width <= 0 or im.height <= 0:
        return np.zeros((0, 2))
    tol = 0.02 * max(im.width, im.height) + 1.0 if tolerance is None else tolerance
    pts = _labelled_points(im)
    bad = (pts[:, 0] < -tol) | (pts[:, 1] < -tol) | (pts[:, 0] > im.width - 1 + tol) | (pts[:, 1] > im.height - 1 + tol)
    return pts[bad]


def proximal_distal_ratio(hand: np.ndarray) -> float | None:
    """Sum of first / sum of last segment lengths over the fully labelled non-thumb fingers.

    Base-first order (wrist, base .. tip) puts the proximal phalanx first, about 1.4-2x the distal
    one (1.1-3.3 on the fixtures); a tip-first order inverts the ratio (0.4-0.8 on raw RHD).
    """
    lab = hand[:, 2] > 0
    first, last = 0.0, 0.0
    n = 0
    for f in range(1, 5):
        b = 1 + 4 * f
        if lab[b:b + 4].all():
            first += float(np.linalg.norm(hand[b, :2] - hand[b + 1, :2]))
            last += float(np.linalg.norm(hand[b + 2, :2] - hand[b + 3, :2]))
            n += 1
    return first / last if n >= 2 and last > 0 else None


def finger_order_suspect(hands: Sequence[np.ndarray], threshold: float = 0.9) -> tuple[bool, int, float]:
    """Whether a set of hands looks tip-first: median proximal/distal ratio below `threshold` (>= 3 hands)."""
    ratios = [r for r in (proximal_distal_ratio(h) for h in hands) if r is not None]
    if len(ratios) < 3:
        return False, len(ratios), float("nan")
    med = float(np.median(ratios))
    return med < threshold, len(ratios), med


def _same_keypoint_images(images: Sequence[RawImage]) -> list[list[str]]:
    """Groups of (named) images whose labelled keypoints are all identical (to 0.01 px)."""
    groups: dict[bytes, list[str]] = defaultdict(list)
    for im in images:
        pts = _labelled_points(im)
        if len(pts) and im.file_name:
            groups[np.round(pts * 100).astype(np.int64).tobytes()].append(im.file_name)
    return [g for g in groups.values() if len(g) > 1]


def _file_hash(path: Path) -> str:
    h = hashlib.blake2b(digest_size=16)
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def duplicate_groups(files_by_image: Sequence[Sequence[Path]]) -> list[list[Path]]:
    """Groups of identical files (by size, then content hash) that belong to different images."""
    owner: dict[Path, int] = {}
    for i, files in enumerate(files_by_image):
        for f in files:
            owner.setdefault(f, i)
    by_size: dict[int, list[Path]] = defaultdict(list)
    for f in owner:
        try:
            by_size[f.stat().st_size].append(f)
        except OSError:
            continue
    groups = []
    for same_size in by_size.values():
        if len({owner[f] for f in same_size}) < 2:
            continue
        by_hash: dict[str, list[Path]] = defaultdict(list)
        for f in same_size:
            by_hash[_file_hash(f)].append(f)
        for g in by_hash.values():
            if len({owner[f] for f in g}) > 1:
                groups.append(sorted(g))
    return groups


def check_images(images: Sequence[RawImage], dataset: str, path: str, fmt: str, hash_files: bool = True,
                 outside_tolerance: float | None = None) -> SourceReport:
    """Count and check the records read from one annotation file."""
    rep = SourceReport(dataset, path, fmt, images=len(images))
    files_by_image: list[list[Path]] = []
    hands: list[np.ndarray] = []
    unnamed = 0
    for im in images:
        rep.persons += sum(1 for p in im.persons if (p.body[:, 2] > 0).any() or any(h.n_labelled for h in p.hands))
        rep.hands += sum(1 for p in im.persons for h in p.hands if h.n_labelled)
        rep.persons_without_keypoints += len(im.extra.get("unannotated_people", []))
        where = im.file_name or f"image id {im.image_id}"
        if im.file_name:
            files = [Path(im.image_root) / f for f in im.extra.get("hand_files", [im.file_name])]
            present = [f for f in files if f.is_file()]
            for f in files:
                if not f.is_file():
                    rep.problems.append(Problem(ERROR, "missing-image", str(f), "image file does not exist"))
            files_by_image.append(present)
        else:
            unnamed += 1
        bad = outside_points(im, outside_tolerance)
        if len(bad):
            x, y = bad[0]
            rep.problems.append(Problem(ERROR, "outside", where,
                                        f"{len(bad)} keypoint(s) outside the {im.width}x{im.height} image, "
                                        f"e.g. ({x:.1f}, {y:.1f})"))
        for k, p in enumerate(im.persons):
            for s in p.extra.get("order_suspect", []):
                fixed = " (repaired on load)" if p.extra.get("order_fixed") and s.startswith("left") else ""
                ids = ", ".join(f"{key} {p.extra[key]}" for key in ("val_index", "mpii_annorect_idx", "coco_id")
                                if key in p.extra)
                rep.problems.append(Problem(WARNING, "joint-order", where,
                                            f"person {k}{f' ({ids})' if ids else ''}: {s} look swapped{fixed}"))
            hands.extend(h.keypoints for h in p.hands if h.n_labelled)
            for note in p.extra.get("problems", []):
                rep.problems.append(Problem(WARNING, "note", where, note))
    same = _same_keypoint_images(images)
    if same:
        rep.problems.append(Problem(WARNING, "same-keypoints", path,
                                    f"{sum(len(g) for g in same)} images in {len(same)} groups carry identical "
                                    f"keypoints (e.g. {', '.join(same[0][:4])}); keep each group in one split"))
    suspect, n_hands, median = finger_order_suspect(hands)
    if suspect:
        rep.problems.append(Problem(WARNING, "finger-order", path,
                                    f"finger joints look tip-first: median proximal/distal segment ratio "
                                    f"{median:.2f} over {n_hands} hands (base-first hands give 1.4-2)"))
    if unnamed:
        rep.problems.append(Problem(WARNING, "no-image-name", path,
                                    f"{unnamed} image(s) have no file name (this layout names none; "
                                    "join them through a RELEASE .mat)"))
    if hash_files:
        for g in duplicate_groups(files_by_image):
            rep.problems.append(Problem(WARNING, "duplicate", str(g[0]),
                                        f"same content as {', '.join(str(f) for f in g[1:])}"))
    return rep


def dataset_folders(root: str | Path, datasets: Iterable[str] | None = None) -> list[tuple[str, Path]]:
    """(dataset, folder) for every dataset folder present under a data root."""
    root = Path(root)
    if not root.is_dir():
        raise UserError(f"data root {root} is not a folder")
    wanted = list(datasets) if datasets else list(DATASET_NAMES) + list(SYNTHETIC_NAMES)
    out = []
    for name in wanted:
        if name not in DATA_ROOT_DIRS:
            raise UserError(f"unknown dataset {name!r}")
        for d in DATA_ROOT_DIRS[name]:
            if (root / d).is_dir():
                out.append((name, root / d))
                break
    return out


def missing_annotations_message(name: str, folder: Path, max_files: int = 4) -> str:
    """Why no annotation file of dataset `name` was found in `folder`: the formats looked for, and
    what the annotation-like files there are instead."""
    base = base_dataset(name)
    formats = [f"{f} ({spec.description})" for f, spec in FORMATS.items() if base in spec.datasets]
    candidates = sorted(p for pattern in ("*.json", "*.mat", "*/*.json", "*/*.mat") for p in folder.glob(pattern))
    seen = []
    for p in candidates[:max_files]:
        try:
            fmt = detect_format(p)
            seen.append(f"{p.relative_to(folder)} is {fmt}, a format of {', '.join(FORMATS[fmt].datasets)}")
        except UserError:
            seen.append(f"{p.relative_to(folder)} is in no known format")
    files = ("; " + "; ".join(seen)) if seen else "; no .json or .mat file is there"
    return (f"no {name} annotation file found in this folder: looked for .json/.mat files here and in its "
            f"subfolders in the formats {'; '.join(formats) or '(none registered)'}{files} (see datasets/README.md)")


def expected_folders() -> str:
    """The documented folder names of the datasets under a data root."""
    return ", ".join(list(DATASET_NAMES) + list(SYNTHETIC_NAMES))


def check_data_root(root: str | Path, datasets: Iterable[str] | None = None, hash_files: bool = True,
                    outside_tolerance: float | None = None) -> list[SourceReport]:
    """Reports for every annotation file of every dataset found under `root`."""
    reports = []
    for name, folder in dataset_folders(root, datasets):
        found = find_annotations(name, folder)
        if not found:
            rep = SourceReport(name, str(folder), "-")
            rep.problems.append(Problem(ERROR, "unreadable", str(folder), missing_annotations_message(name, folder)))
            reports.append(rep)
            continue
        for path, fmt in found:
            try:
                images = load_raw(name, path, fmt)
            except (UserError, OSError, ValueError, KeyError, TypeError) as exc:
                rep = SourceReport(name, str(path), fmt)
                rep.problems.append(Problem(ERROR, "unreadable", str(path), f"{type(exc).__name__}: {exc}"))
                reports.append(rep)
                continue
            reports.append(check_images(images, name, str(path), fmt, hash_files, outside_tolerance))
    return reports


def format_table(reports: Sequence[SourceReport], root: str | Path | None = None, max_examples: int = 5) -> str:
    """A plain-text table of the reports, then up to `max_examples` problems of each kind per source."""
    prefixes = [] if root is None else sorted({str(Path(root)) + "/", str(Path(root).resolve()) + "/"}, key=len)[::-1]

    def rel(text: str) -> str:
        for prefix in prefixes:
            text = text.replace(prefix, "")
        return text

    head = ("dataset", "format", "annotations", "images", "persons", "hands", "missing", "outside", "duplicate",
            "order", "other", "status")
    rows = [head]
    for r in reports:
        other = len(r.problems) - sum(r.count(k) for k in ("missing-image", "outside", "duplicate", "joint-order"))
        status = "ERROR" if r.errors else ("warn" if r.warnings else "ok")
        rows.append((r.dataset, r.format, rel(r.path), str(r.images), str(r.persons), str(r.hands),
                     str(r.count("missing-image")), str(r.count("outside")), str(r.count("duplicate")),
                     str(r.count("joint-order")), str(other), status))
    widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    for r in reports:
        by_kind: dict[str, list[Problem]] = defaultdict(list)
        for p in r.problems:
            by_kind[p.kind].append(p)
        for kind in KINDS:
            probs = by_kind.get(kind, [])
            for p in probs[:max_examples]:
                lines.append(f"{p.severity}: {r.dataset} {kind}: {rel(p.where)}: {rel(p.message)}")
            if len(probs) > max_examples:
                lines.append(f"{probs[0].severity}: {r.dataset} {kind}: ... and {len(probs) - max_examples} more")
    return "\n".join(lines)


def summary(reports: Sequence[SourceReport]) -> dict[str, Any]:
    """Totals for JSON output."""
    kinds: Counter[str] = Counter(p.kind for r in reports for p in r.problems)
    return {"sources": [{"dataset": r.dataset, "path": r.path, "format": r.format, "images": r.images,
                         "persons": r.persons, "hands": r.hands,
                         "persons_without_keypoints": r.persons_without_keypoints,
                         "errors": r.errors, "warnings": r.warnings,
                         "problems": [vars(p) for p in r.problems]} for r in reports],
            "errors": sum(r.errors for r in reports), "warnings": sum(r.warnings for r in reports),
            "problem_counts": dict(kinds)}


#: the keypoint model each dataset's overlays are drawn in
OVERLAY_MODEL = {"mpii": "body-mpii", "mpii-nzl": "hand-body-nzl", "panoptic": "hand-body-nzl",
                 "coco-wholebody": "hand-body-nzl", "freihand": "hand", "onehand10k": "hand", "rhd": "hand",
                 "synthetic-mpii": "body-mpii", "synthetic-mpii-nzl": "hand-body-nzl",
                 "synthetic-panoptic": "hand-body-nzl"}


def render_overlay(sample: Any, max_side: int = 960, crop: bool = False) -> np.ndarray | None:
    """The sample's image (BGR) with its instances drawn (head boxes in white); None if unreadable.

    `crop`: cut to the instances' keypoints (padded by half their extent, at least 40 px) and
    scale the crop to `max_side` (enlarging at most 4x); otherwise only shrink to `max_side`.
    """
    import cv2

    from pifhands.viz.draw import draw_annotations
    from pifhands.datasets.registry import image_path

    bgr = cv2.imread(str(image_path(sample)), cv2.IMREAD_COLOR)
    if bgr is None:
        return None
    offset = np.zeros(2)
    pts = [a.keypoints[a.visible, :2] for a in sample.annotations]
    pts = np.concatenate(pts) if pts else np.zeros((0, 2))
    if crop and len(pts):
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        pad = np.maximum(0.5 * (hi - lo).max(), 40.0)
        x0, y0 = np.maximum(np.floor(lo - pad), 0).astype(int)
        x1, y1 = np.minimum(np.ceil(hi + pad), [bgr.shape[1], bgr.shape[0]]).astype(int)
        bgr, offset = bgr[y0:y1, x0:x1], np.array([x0, y0], dtype=np.float64)
    scale = max_side / max(bgr.shape[:2])
    scale = min(scale, 4.0) if crop else min(scale, 1.0)  # crops may be enlarged (up to 4x)
    anns = []
    for a in sample.annotations:
        b = a.copy()
        b.keypoints[:, :2] = (b.keypoints[:, :2] - offset) * scale
        anns.append(b)
    if scale != 1.0:
        bgr = cv2.resize(bgr, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
    small = bgr
    rgb = draw_annotations(np.ascontiguousarray(small[:, :, ::-1]), anns, sample.model)
    out = np.ascontiguousarray(rgb[:, :, ::-1])
    for a in sample.annotations:
        box = a.extra.get("head_box")
        if box is not None:
            x1, y1, x2, y2 = (int(round(v)) for v in ((np.asarray(box).reshape(2, 2) - offset) * scale).reshape(-1))
            cv2.rectangle(out, (x1, y1), (x2, y2), (255, 255, 255), 1, cv2.LINE_AA)
    return out


def write_overlays(reports: Sequence[SourceReport], out_dir: Path, per_source: int = 2) -> list[Path]:
    """Draw the first `per_source` images (with instances) of every readable source into `out_dir`."""
    import cv2

    from pifhands.datasets.registry import load_source

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for r in reports:
        if r.format == "-" or any(p.kind == "unreadable" for p in r.problems):
            continue
        try:
            samples = load_source(r.dataset, r.path, OVERLAY_MODEL.get(r.dataset, "hand"), r.format)
        except UserError:
            continue
        n = 0
        for s in samples:
            if n >= per_source or not s.annotations:
                continue
            img = render_overlay(s)
            if img is None:
                continue
            name = f"{r.dataset}_{Path(r.path).stem}_{Path(s.file_name).stem}.jpg"
            cv2.imwrite(str(out_dir / name), img, [cv2.IMWRITE_JPEG_QUALITY, 85])
            written.append(out_dir / name)
            n += 1
    return written
