"""CMU hand keypoints 'hand_labels' (MPII + New Zealand Sign Language frames), two layouts.

1. The per-hand JSON tree as CMU ships it: `hand_labels/manual_train|manual_test/<name>.json`
   beside `<name>.jpg`, one file per annotated hand, where `<name>` is `<image>_<NN>_<l|r>` for
   MPII frames (NN: the person) and `<video>.flv_<frame>_<l|r>` for NZSL frames (one signer).
   Fields: hand_pts (21 x [x, y, flag], flag 1 = labelled), is_left, head_size, head_box
   ([[x1, y1], [x2, y2]] or flat), hand_box_center, mpii_body_pts (16 x [x, y, flag], MPII joint
   order, flag 1 visible / 0 occluded; (0, 0) or a negative flag = not labelled), mpii_image,
   mpii_annorect_idx, is_mpii. The per-hand jpgs are full frames, identical for all hands of one
   image; a sample's file_name is the first of them (all are in extra['hand_files']).
2. The COCO-style conversion (mmpose names it 'panoptic', but it holds these MPII+NZSL hands):
   one image entry per hand file, keypoints 63, bbox, head_size, dataset 'mpii' | 'nzsl'.

Hands are grouped into one image per `<image>` with every annotated person and both hands.
Coordinates are kept as shipped (0-based pixels; mpii_body_pts copied from MPII may carry its
1-based offset, which is below a pixel's worth of PCKh). `is_left` is the person's left hand.
Body joints are checked against MPII's order: a left hip/left ankle swap (a known converter bug)
is detected by geometry and repaired by default (`fix_order=False` only flags it).
"""
from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from pifhands.errors import UserError
from pifhands.datasets.records import (N_BODY, N_HAND, Coverage, RawHand, RawImage, RawPerson, as_points,
                                       check_body_order, check_unique_ids, fill_sizes, head_box_flat,
                                       read_json_file, resolve_image_root)
from pifhands.datasets.formats import register_format

_MPII_NAME = re.compile(r"^(?P<image>.+)_(?P<person>\d{2})_(?P<side>[lr])$")
_ONE_PERSON_NAME = re.compile(r"^(?P<image>.+)_(?P<side>[lr])$")
SPLITS = ("manual_train", "manual_test")


def parse_hand_name(stem: str) -> tuple[str, str, str | None]:
    """'005880453_01_l' -> ('005880453', '01', 'left'); 'ex2_2.flv_000040_r' -> ('ex2_2.flv_000040', '00', 'right')."""
    m = _MPII_NAME.match(stem)
    if m:
        return m["image"], m["person"], "left" if m["side"] == "l" else "right"
    m = _ONE_PERSON_NAME.match(stem)
    if m:
        return m["image"], "00", "left" if m["side"] == "l" else "right"
    return stem, "00", None


def body_points(data: Any) -> np.ndarray:
    """(16, 3) from CMU's mpii_body_pts: flag >= 0.95 visible (v 2), else labelled occluded (v 1) unless absent."""
    arr = np.asarray(data, dtype=np.float64)
    out = np.zeros((N_BODY, 3))
    if arr.size == 0:
        return out
    arr = arr.reshape(N_BODY, -1)
    flag = arr[:, 2] if arr.shape[1] > 2 else np.ones(N_BODY)
    present = (flag >= 0) & ~(arr[:, :2] == 0).all(axis=1) & np.isfinite(arr[:, :2]).all(axis=1)
    out[present, :2] = arr[present, :2]
    out[present, 2] = np.where(flag[present] >= 0.95, 2.0, 1.0)
    return out


def _read_hand_json(path: Path) -> dict[str, Any]:
    return read_json_file(path, "hand file ")


def _hand_dirs(path: Path, split: str | None) -> list[Path]:
    if path.is_file():
        return [path.parent]
    subs = [path / s for s in SPLITS if (path / s).is_dir()]
    if split is not None:
        subs = [path / split] if (path / split).is_dir() else []
        if not subs:
            raise UserError(f"{path} has no {split}/ folder")
    return subs or [path]


@register_format("cmu-hands", ("mpii-nzl",), "CMU hand_labels per-hand JSON tree", is_dir=True)
def read_hand_tree(path: Path, image_root: Path | str | None = None, split: str | None = None,
                   fix_order: bool = True) -> list[RawImage]:
    """The per-hand JSON tree: a `hand_labels` folder (both splits, or `split=`), one split folder or one file.

    file_name is relative to the folder given (for a single file: its folder).
    """
    path = Path(path)
    root = Path(image_root).resolve() if image_root is not None else (path.parent if path.is_file() else path).resolve()
    files = [path] if path.is_file() else [f for d in _hand_dirs(path, split) for f in sorted(d.glob("*.json"))]
    groups: dict[tuple[str, str], dict[str, list[tuple[Path, dict[str, Any], str | None]]]] = {}
    for f in files:
        data = _read_hand_json(f)
        if "hand_pts" not in data:
            continue
        image, person, side = parse_hand_name(f.stem)
        key = (str(f.parent.resolve()), image)
        groups.setdefault(key, {}).setdefault(person, []).append((f, data, side))
    images: list[RawImage] = []
    for (folder, image), people in groups.items():
        hand_files: list[str] = []
        read = [_tree_person(key, people[key], root, hand_files) for key in sorted(people)]
        persons = [person for person, _ in read]
        has_body = any(given for _, given in read)
        is_mpii = any(bool(p.extra.get("is_mpii", False)) for p in persons)
        check_body_order(persons, fix_order)
        hand_files.sort()
        cov = Coverage(body=(has_body,) * N_BODY, left_hand=True, right_hand=True)
        images.append(RawImage(file_name=hand_files[0], width=0, height=0, persons=persons, coverage=cov,
                               image_id=len(images) + 1, image_root=str(root),
                               extra={"image_key": image, "hand_files": hand_files, "is_mpii": is_mpii,
                                      "mpii_image": next((p.extra["mpii_image"] for p in persons
                                                          if p.extra.get("mpii_image")), "")}))
    fill_sizes(images)
    return images


def _tree_person(person_key: str, entries: list[tuple[Path, dict[str, Any], str | None]], root: Path,
                 hand_files: list[str]) -> tuple[RawPerson, bool]:
    """One person of the per-hand tree from its hand files (their image names go to `hand_files`),
    and whether the files give the person's body."""
    hands, body, extra = [], None, {"person_key": person_key}
    for f, data, name_side in entries:
        side = name_side
        if "is_left" in data:
            side = "left" if int(data["is_left"]) else "right"
            if name_side is not None and side != name_side:
                extra.setdefault("problems", []).append(f"{f.name}: is_left disagrees with the file name")
        hand_extra = {"hand_file": f.name}
        if data.get("hand_box_center") is not None:
            hand_extra["hand_box_center"] = [float(v) for v in data["hand_box_center"]]
        hands.append(RawHand(as_points(data["hand_pts"], N_HAND, "label"), side=side, extra=hand_extra))
        jpg = f.with_suffix(".jpg")
        hand_files.append(str(jpg.resolve().relative_to(root)) if jpg.resolve().is_relative_to(root)
                          else str(jpg.resolve()))
        if data.get("mpii_body_pts") is not None and np.size(data["mpii_body_pts"]):
            b = body_points(data["mpii_body_pts"])
            if body is not None and not np.allclose(b, body):
                extra.setdefault("problems", []).append(f"{f.name}: mpii_body_pts differ between hands")
            body = b if body is None else body
        for k in ("mpii_image", "mpii_annorect_idx", "head_size", "is_mpii"):
            if data.get(k) is not None:
                extra[k] = data[k]
        box = head_box_flat(data.get("head_box"))
        if box is not None:
            extra["head_box"] = box
    if "is_mpii" in extra:
        extra["is_mpii"] = bool(extra["is_mpii"])
    person = RawPerson(body=body if body is not None else np.zeros((N_BODY, 3)), hands=hands, extra=extra)
    return person, body is not None


@register_format("cmu-hands-coco", ("mpii-nzl",), "COCO-style conversion of CMU hand_labels (mmpose 'panoptic')")
def read_hand_coco(path: Path, image_root: Path | str | None = None,
                   data: dict[str, Any] | None = None) -> list[RawImage]:
    """The COCO-style conversion of hand_labels (mmpose 'panoptic'): hands regrouped per image."""
    path = Path(path)
    if data is None:
        data = read_json_file(path)
    check_unique_ids(data.get("images", []))
    images_by_id = {int(im["id"]): im for im in data.get("images", [])}
    groups: dict[str, dict[str, list[tuple[dict[str, Any], dict[str, Any], str | None]]]] = {}
    for ann in data.get("annotations", []):
        im = images_by_id.get(int(ann["image_id"]))
        if im is None:
            continue
        stem = Path(im["file_name"]).stem
        image, person, side = parse_hand_name(stem)
        prefix = str(Path(im["file_name"]).parent)
        groups.setdefault(f"{prefix}/{image}", {}).setdefault(person, []).append((im, ann, side))
    root = resolve_image_root([path.parent, path.parent / "images", path.parent.parent],
                              [im["file_name"] for im in data.get("images", [])], image_root)
    images: list[RawImage] = []
    for key, people in groups.items():
        persons, files, first = [], [], None
        for person_key in sorted(people):
            hands, extra = [], {"person_key": person_key}
            for im, ann, side in people[person_key]:
                first = first or im
                files.append(im["file_name"])
                hands.append(RawHand(as_points(ann["keypoints"], N_HAND, "label"), side=side,
                                     box=np.asarray(ann["bbox"], dtype=np.float64) if "bbox" in ann else None,
                                     area=ann.get("area"),
                                     extra={"hand_file": Path(im["file_name"]).name, "coco_id": ann.get("id")}))
                if "head_size" in ann:
                    extra["head_size"] = float(ann["head_size"])
                if "dataset" in ann:
                    extra["is_mpii"] = ann["dataset"] == "mpii"
            persons.append(RawPerson(hands=hands, extra=extra))
        files.sort()
        is_mpii = any(p.extra.get("is_mpii", False) for p in persons)
        images.append(RawImage(file_name=files[0], width=int(first.get("width", 0)), height=int(first.get("height", 0)),
                               persons=persons, coverage=Coverage(left_hand=True, right_hand=True),
                               image_id=len(images) + 1, image_root=str(root),
                               extra={"image_key": key.rsplit("/", 1)[-1], "hand_files": files, "is_mpii": is_mpii,
                                      "mpii_image": key.rsplit("/", 1)[-1] + ".jpg" if is_mpii else ""}))
    fill_sizes(images)
    return images
