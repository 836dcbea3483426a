"""Writers of the real datasets' on-disk layouts, from generic per-person arrays.

Input: `LayoutImage`s, each an image (a file to copy or link, or RGB pixels to encode) with
its persons. A person is any object or mapping with `body` (16, 3: MPII joints in MPII order),
`left_hand` and `right_hand` (21, 3 each, dataset hand order), optionally `head_box`
(x1, y1, x2, y2); coordinates are 0-based pixels, v in {0, 1, 2} (0 = not labelled). Missing
parts may be None. The adapters in `pifhands.datasets.registry` read every layout back:

- `write_cmu_hands`: `hand_labels/<split>/<image>_<NN>_<l|r>.json` + a full-frame jpg per hand
  (NN = person index + 1; `annotated` chooses the people who get files at all);
- `write_mpii_json`: HRNet/mmpose `annot/<split>.json` (+ `annot/gt_<split>.mat` head boxes)
  with images in `images/`;
- `write_mpii_release`: an MPII RELEASE-style `.mat` with images in `images/`;
- `write_panoptic_hands`: `hand143_panopticdb/hands_v143_14817.json`, one entry per right hand,
  images `imgs/%08d.jpg`.

What does not survive a layout: CMU hand_pts and the MPII JSON keep only 'labelled' (v 1 comes
back as 2); CMU mpii_body_pts and the RELEASE .mat keep v 1 / 2.
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import cv2
import numpy as np
import scipy.io as sio

N_BODY, N_HAND = 16, 21
HEAD_TOP, UPPER_NECK = 9, 8

Annotated = Sequence[Sequence[bool]] | Callable[[int, int], bool] | None


@dataclass
class LayoutImage:
    """One image to write: its name in the layout, size, persons and pixels (path or array)."""

    file_name: str
    width: int
    height: int
    persons: Sequence[Any] = field(default_factory=list)
    image: str | Path | np.ndarray | None = None  # a file, or (H, W, 3) uint8 RGB pixels; None: no image


def _part(person: Any, name: str, n: int) -> np.ndarray:
    value = person.get(name) if isinstance(person, Mapping) else getattr(person, name, None)
    if value is None:
        return np.zeros((n, 3))
    arr = np.asarray(value, dtype=np.float64).reshape(n, 3)
    out = arr.copy()
    out[out[:, 2] <= 0] = 0.0
    return out


def _head_box(person: Any) -> list[float] | None:
    """The person's head box, else one derived from upper neck and head top (height = their distance)."""
    box = person.get("head_box") if isinstance(person, Mapping) else getattr(person, "head_box", None)
    if box is not None:
        return [float(v) for v in np.asarray(box, dtype=np.float64).reshape(4)]
    body = _part(person, "body", N_BODY)
    if body[HEAD_TOP, 2] > 0 and body[UPPER_NECK, 2] > 0:
        c = 0.5 * (body[HEAD_TOP, :2] + body[UPPER_NECK, :2])
        d = float(np.linalg.norm(body[HEAD_TOP, :2] - body[UPPER_NECK, :2]))
        return [c[0] - 0.375 * d, c[1] - 0.5 * d, c[0] + 0.375 * d, c[1] + 0.5 * d]
    return None


def _is_annotated(annotated: Annotated, i: int, j: int) -> bool:
    if annotated is None:
        return True
    if callable(annotated):
        return bool(annotated(i, j))
    return bool(annotated[i][j])


def _place_image(image: LayoutImage, dest: Path, link: str, first: Path | None) -> Path | None:
    """Put the image at `dest` (copy, hardlink or symlink; arrays are encoded); the file written."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    if dest.exists() or dest.is_symlink():
        dest.unlink()
    src: Path | None = first
    if src is None and image.image is not None and not isinstance(image.image, np.ndarray):
        src = Path(image.image).resolve()
        if src.suffix.lower() != dest.suffix.lower():  # re-encode into the layout's image type
            pixels = cv2.imread(str(src), cv2.IMREAD_COLOR)
            if pixels is None:
                raise FileNotFoundError(f"cannot read image {src}")
            cv2.imwrite(str(dest), pixels)
            return dest
    if src is None:
        if image.image is None:
            return None
        pixels = np.asarray(image.image)
        cv2.imwrite(str(dest), pixels[:, :, ::-1] if pixels.ndim == 3 and pixels.shape[2] == 3 else pixels)
        return dest
    if link == "symlink":
        dest.symlink_to(src.resolve())
    elif link == "hardlink":
        try:
            os.link(src, dest)
        except OSError:
            shutil.copyfile(src, dest)
    elif link == "copy":
        shutil.copyfile(src, dest)
    else:
        raise ValueError(f"link must be copy, hardlink or symlink, not {link!r}")
    return dest


def _labelled_box(kps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xy = kps[kps[:, 2] > 0, :2]
    if not len(xy):
        return np.zeros(2), np.zeros(2)
    return xy.min(axis=0), xy.max(axis=0)


def _flag_points(kps: np.ndarray, body: bool) -> list[list[float]]:
    """Rows [x, y, flag]: hands 1 labelled / 0 not; bodies 1 visible / 0 occluded, absent -> (0, 0, 0)."""
    out = np.zeros((len(kps), 3))
    lab = kps[:, 2] > 0
    out[lab, :2] = kps[lab, :2]
    out[lab, 2] = (kps[lab, 2] >= 2) if body else 1.0
    return out.round(4).tolist()


# ---- (a) CMU hand_labels per-hand JSON tree -----------------------------------------------------
def write_cmu_hands(images: Sequence[LayoutImage], out_dir: str | Path, split: str = "manual_train",
                    annotated: Annotated = None, link: str = "copy", is_mpii: bool = True) -> Path:
    """Write `out_dir/hand_labels/<split>/`; returns that split folder.

    `annotated[i][j]` (or `annotated(i, j)`) False leaves person j of image i without any file,
    as MPII+NZL leaves some people of MPII frames unannotated. A hand without labelled keypoints
    gets no file. `mpii_annorect_idx` is the person's 0-based index in `image.persons`.
    """
    folder = Path(out_dir) / "hand_labels" / split
    folder.mkdir(parents=True, exist_ok=True)
    for i, image in enumerate(images):
        stem = Path(image.file_name).stem
        first: Path | None = None
        for j, person in enumerate(image.persons):
            if not _is_annotated(annotated, i, j):
                continue
            body = _part(person, "body", N_BODY)
            head = _head_box(person)
            for side, attr in (("l", "left_hand"), ("r", "right_hand")):
                hand = _part(person, attr, N_HAND)
                if not (hand[:, 2] > 0).any():
                    continue
                name = f"{stem}_{j + 1:02d}_{side}"
                lo, hi = _labelled_box(hand)
                record: dict[str, Any] = {
                    "hand_pts": _flag_points(hand, body=False),
                    "is_left": int(side == "l"),
                    "hand_box_center": (0.5 * (lo + hi)).round(4).tolist(),
                    "mpii_body_pts": _flag_points(body, body=True),
                    "mpii_image": image.file_name,
                    "mpii_annorect_idx": j,
                    "is_mpii": int(is_mpii),
                }
                if head is not None:
                    record["head_box"] = [[round(head[0], 4), round(head[1], 4)],
                                          [round(head[2], 4), round(head[3], 4)]]
                    record["head_size"] = round(float(0.6 * np.hypot(head[2] - head[0], head[3] - head[1])), 4)
                (folder / f"{name}.json").write_text(json.dumps(record))
                written = _place_image(image, folder / f"{name}.jpg", link if first is None else "hardlink", first)
                first = first or written
    return folder


# ---- (b) MPII JSON conversion and RELEASE .mat --------------------------------------------------
def _center_scale(body: np.ndarray) -> tuple[list[float], float]:
    lo, hi = _labelled_box(body)
    return (0.5 * (lo + hi)).tolist(), float(max(hi[1] - lo[1], hi[0] - lo[0]) * 1.15 / 200.0)


def write_mpii_json(images: Sequence[LayoutImage], out_dir: str | Path, split: str = "train",
                    link: str = "copy", head_boxes: bool = True) -> Path:
    """Write `out_dir/annot/<split>.json` (1-based joints, missing (-1, -1)) and images to `out_dir/images/`.

    Every person with a labelled body joint is an entry; center = the joints' box centre, scale =
    1.15 x its longer side / 200 (MPII's person scale). With `head_boxes`, also
    `annot/gt_<split>.mat` (HRNet gt_valid layout) so that the reader gets head boxes back.
    """
    out_dir = Path(out_dir)
    (out_dir / "annot").mkdir(parents=True, exist_ok=True)
    rows, pos, missing, heads = [], [], [], []
    for image in images:
        _place_image(image, out_dir / "images" / image.file_name, link, None)
        for person in image.persons:
            body = _part(person, "body", N_BODY)
            lab = body[:, 2] > 0
            if not lab.any():
                continue
            joints = np.where(lab[:, None], body[:, :2] + 1.0, -1.0)
            center, scale = _center_scale(body)
            rows.append({"image": image.file_name, "center": [round(c + 1.0, 4) for c in center],
                         "scale": round(scale, 6), "joints": joints.round(4).tolist(),
                         "joints_vis": lab.astype(int).tolist()})
            head = _head_box(person)
            pos.append(np.where(lab[:, None], body[:, :2] + 1.0, 0.0))
            missing.append(~lab)
            heads.append(np.asarray(head if head is not None else [0, 0, 0, 0], dtype=np.float64).reshape(2, 2) + 1.0)
    path = out_dir / "annot" / f"{split}.json"
    path.write_text(json.dumps(rows))
    if head_boxes and rows:
        sio.savemat(str(out_dir / "annot" / f"gt_{split}.mat"), {
            "pos_gt_src": np.stack(pos).transpose(1, 2, 0), "jnt_missing": np.stack(missing).T.astype(np.uint8),
            "headboxes_src": np.stack(heads).transpose(1, 2, 0),
            "dataset_joints": np.array([["rank", "rkne", "rhip", "lhip", "lkne", "lank", "pelv", "thor", "neck",
                                         "head", "rwri", "relb", "rsho", "lsho", "lelb", "lwri"]], dtype=object)})
    return path


def _struct_array(rows: list[dict[str, Any]], fields: Sequence[str]) -> np.ndarray:
    arr = np.zeros((1, len(rows)), dtype=[(f, object) for f in fields])
    for k, row in enumerate(rows):
        for f in fields:
            arr[f][0, k] = row.get(f, np.zeros((0, 0)))
    return arr


def write_mpii_release(images: Sequence[LayoutImage], out_dir: str | Path,
                       name: str = "mpii_human_pose_v1_u12_1.mat", link: str = "copy",
                       img_train: Sequence[bool] | None = None) -> Path:
    """Write an MPII RELEASE-style .mat (1-based coordinates) and the images to `out_dir/images/`.

    Every person becomes an annorect with its head rectangle, scale, objpos and annopoints
    (labelled joints only; is_visible 1 for v 2, 0 for v 1); people without joints get empty
    annopoints, as in the release.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    annolist = []
    for image in images:
        _place_image(image, out_dir / "images" / image.file_name, link, None)
        rects = []
        for person in image.persons:
            body = _part(person, "body", N_BODY)
            lab = np.flatnonzero(body[:, 2] > 0)
            rect: dict[str, Any] = {}
            head = _head_box(person)
            if head is not None:
                rect.update({k: float(v) + 1.0 for k, v in zip(("x1", "y1", "x2", "y2"), head)})
            if len(lab):
                points = [{"id": int(k), "x": float(body[k, 0]) + 1.0, "y": float(body[k, 1]) + 1.0,
                           "is_visible": int(body[k, 2] >= 2)} for k in lab]
                rect["annopoints"] = {"point": _struct_array(points, ("x", "y", "id", "is_visible"))}
                center, scale = _center_scale(body)
                rect["scale"] = scale
                rect["objpos"] = {"x": center[0] + 1.0, "y": center[1] + 1.0}
            rects.append(rect)
        annolist.append({"image": {"name": image.file_name},
                         "annorect": _struct_array(rects, ("x1", "y1", "x2", "y2", "annopoints", "scale", "objpos"))})
    train = np.ones(len(images)) if img_train is None else np.asarray(img_train, dtype=np.float64)
    single = np.empty((len(images), 1), dtype=object)
    for i in range(len(images)):
        single[i, 0] = np.zeros((0, 0))
    release = {"annolist": _struct_array(annolist, ("image", "annorect")), "img_train": train.reshape(1, -1),
               "single_person": single}
    path = out_dir / name
    sio.savemat(str(path), {"RELEASE": release})
    return path


# ---- (c) Panoptic hands_v143 --------------------------------------------------------------------
def write_panoptic_hands(images: Sequence[LayoutImage], out_dir: str | Path, link: str = "copy",
                         name: str = "hands_v143_14817.json", validation: bool | None = None,
                         number_from: int = 1) -> Path:
    """Write `out_dir/hand143_panopticdb/<name>` with one entry per labelled right hand, images `imgs/%08d.jpg`.

    All right hands of one image share its img_paths (numbered by image, from `number_from`);
    images without a right hand are not written. With `validation` set, every entry carries
    `isValidation` (0/1) and the entries of the other split already in the file are kept, so
    that a train and a val set share one file as the split flag tells them apart.
    """
    folder = Path(out_dir) / "hand143_panopticdb"
    (folder / "imgs").mkdir(parents=True, exist_ok=True)
    entries = []
    path = folder / name
    if validation is not None and path.is_file():
        try:
            kept = json.loads(path.read_text()).get("root", [])
        except (OSError, json.JSONDecodeError, AttributeError):
            kept = []
        entries = [e for e in kept if isinstance(e, dict) and "isValidation" in e
                   and bool(e["isValidation"]) != validation]
    for i, image in enumerate(images):
        rel = f"imgs/{i + number_from:08d}.jpg"
        hands = [_part(p, "right_hand", N_HAND) for p in image.persons]
        hands = [h for h in hands if (h[:, 2] > 0).any()]
        if not hands:
            continue
        _place_image(image, folder / rel, link, None)
        for hand in hands:
            lo, hi = _labelled_box(hand)
            entry = {"img_paths": rel, "img_width": int(image.width), "img_height": int(image.height),
                     "objpos": (0.5 * (lo + hi)).round(4).tolist(),
                     "joint_self": _flag_points(hand, body=False)}
            if validation is not None:
                entry["isValidation"] = int(validation)
            entries.append(entry)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"root": entries}))
    tmp.replace(path)
    return path
