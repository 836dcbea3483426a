"""MPII Human Pose: the original RELEASE .mat, the per-person validation .mat layouts and the JSON conversion.

Coordinates: MPII's .mat files are MATLAB 1-based (the centre of the top-left pixel is (1, 1)),
and so is the HRNet/mmpose JSON conversion, which copies them unchanged (its missing joints are
(-1, -1) with joints_vis 0). Every reader here subtracts 1 from x and y (keypoints, head boxes,
objpos, centre), giving 0-based pixels; the writers in `pifhands.datasets.layouts` add it back.

Visibility: `is_visible` 1 -> v 2, 0 -> v 1 (labelled, occluded), empty (MPII leaves it empty for
upper neck and head top, which come from the head rectangle) -> v 2. The JSON conversion keeps
only 'annotated', so its labelled joints get v 2.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io as sio
from scipy.io.matlab import MatReadError
from scipy.spatial import cKDTree

from pifhands.errors import UserError
from pifhands.datasets.records import (N_BODY, Coverage, RawImage, RawPerson, check_body_order,
                                       fill_sizes, pckh_head_size, read_json_file, resolve_image_root)
from pifhands.datasets.formats import register_format

FULL_BODY = Coverage(body=Coverage.full_body())


# ---- robust access to scipy's mat_struct trees (squeeze_me=True) --------------------------------
def _items(x: Any) -> list[Any]:
    """A struct array, cell array, single struct or empty value as a list."""
    if x is None:
        return []
    if isinstance(x, np.ndarray):
        return list(x.reshape(-1)) if x.size else []
    return [x]


def _get(s: Any, name: str) -> Any:
    v = getattr(s, name, None)
    if isinstance(v, np.ndarray) and v.size == 0:
        return None
    return v


def _num(x: Any) -> float | None:
    """A number from an int, float, numeric string or 1-element array; None if empty or absent."""
    if x is None:
        return None
    if isinstance(x, np.ndarray):
        if x.size != 1:
            return None
        x = x.reshape(-1)[0]
    if isinstance(x, (bytes, str)):
        x = x.strip()
        if not x:
            return None
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def _visibility(flag: Any) -> float:
    v = _num(flag)
    return 2.0 if v is None or v >= 1 else 1.0


def _loadmat(path: Path) -> dict[str, Any]:
    try:
        return sio.loadmat(str(path), struct_as_record=False, squeeze_me=True)
    except (ValueError, OSError, NotImplementedError, MatReadError, TypeError, IndexError) as exc:
        raise UserError(f"cannot read {path} as a MATLAB file: {exc or type(exc).__name__}") from None


def _rect_person(r: Any, image_name: str, j: int) -> RawPerson:
    """One MPII annorect as a person (joints may be absent: body all zero)."""
    body = np.zeros((N_BODY, 3))
    for pt in _items(_get(_get(r, "annopoints"), "point")):
        jid, x, y = _num(_get(pt, "id")), _num(_get(pt, "x")), _num(_get(pt, "y"))
        if jid is None or x is None or y is None or not 0 <= jid < N_BODY:
            continue
        body[int(jid)] = (x - 1.0, y - 1.0, _visibility(_get(pt, "is_visible")))
    extra: dict[str, Any] = {"mpii_image": image_name, "mpii_annorect_idx": j, "is_mpii": True}
    corners = [_num(_get(r, k)) for k in ("x1", "y1", "x2", "y2")]
    if all(c is not None for c in corners):
        box = [c - 1.0 for c in corners]
        extra["head_box"] = box
        extra["head_size"] = pckh_head_size(box)
    scale = _num(_get(r, "scale"))
    if scale is not None:
        extra["scale"] = scale
    objpos = _get(r, "objpos")
    ox, oy = _num(_get(objpos, "x")), _num(_get(objpos, "y"))
    if ox is not None and oy is not None:
        extra["objpos"] = [ox - 1.0, oy - 1.0]
    return RawPerson(body=body, extra=extra)


def _split_people(persons: list[RawPerson]) -> tuple[list[RawPerson], list[dict[str, Any]]]:
    """Persons with joints, and the bookkeeping of those without (kept for masking)."""
    with_joints = [p for p in persons if (p.body[:, 2] > 0).any()]
    without = [dict(p.extra) for p in persons if not (p.body[:, 2] > 0).any()]
    return with_joints, without


def _mpii_root(path: Path, image_root: Path | str | None, names: list[str]) -> Path:
    d = path.parent if path.is_file() else path
    return resolve_image_root([d / "images", d.parent / "images", d], names, image_root)


# ---- RELEASE ------------------------------------------------------------------------------------
@register_format("mpii-mat", ("mpii",), "MPII RELEASE .mat (mpii_human_pose_v1_u12_1.mat)")
def read_release(path: Path, image_root: Path | str | None = None, split: str = "train",
                 fix_order: bool = False) -> list[RawImage]:
    """The original `mpii_human_pose_v1_u12_1.mat` (variable RELEASE).

    `split`: 'train' (img_train == 1, the images with joints), 'test' or 'all'. Every annorect
    becomes a person; those without joints go to `extra['unannotated_people']`.
    """
    m = _loadmat(path)
    if "RELEASE" not in m:
        raise UserError(f"{path}: no RELEASE variable; not an MPII release file")
    rel = m["RELEASE"]
    annolist = _items(_get(rel, "annolist"))
    train = np.atleast_1d(np.asarray(_get(rel, "img_train") if _get(rel, "img_train") is not None
                                     else np.ones(len(annolist)), dtype=np.int64)).reshape(-1)
    single = _items(_get(rel, "single_person"))
    if split not in ("train", "test", "all"):
        raise UserError(f"MPII split must be train, test or all, not {split!r}")
    images: list[RawImage] = []
    for i, entry in enumerate(annolist):
        is_train = bool(train[i]) if i < len(train) else True
        if (split == "train" and not is_train) or (split == "test" and is_train):
            continue
        name = str(_get(_get(entry, "image"), "name") or "")
        persons = [_rect_person(r, name, j) for j, r in enumerate(_items(_get(entry, "annorect")))]
        singles = {int(v) - 1 for v in np.atleast_1d(single[i]).reshape(-1)} if i < len(single) and \
            single[i] is not None and np.size(single[i]) else set()
        for j, p in enumerate(persons):
            p.extra["single_person"] = j in singles
        check_body_order(persons, fix_order)
        with_joints, without = _split_people(persons)
        images.append(RawImage(file_name=name, width=0, height=0, persons=with_joints, coverage=FULL_BODY,
                               image_id=i + 1, extra={"mpii_image": name, "release_img_index": i + 1,
                                                      "img_train": is_train, "unannotated_people": without}))
    root = _mpii_root(path, image_root, [im.file_name for im in images])
    for im in images:
        im.image_root = str(root)
    fill_sizes(images)
    return images


# ---- per-person validation layouts --------------------------------------------------------------
def _val_image_names(path: Path, n: int, release: Path | str | None) -> dict[int, str]:
    """RELEASE image index (1-based) -> image name, from a RELEASE .mat or a crosswalk file."""
    names: dict[int, str] = {}
    if release is not None:
        rel = _loadmat(Path(release))["RELEASE"]
        for i, entry in enumerate(_items(_get(rel, "annolist"))):
            names[i + 1] = str(_get(_get(entry, "image"), "name") or "")
        return names
    for cw in sorted(path.parent.glob("crosswalk*.json")):
        try:
            rows = json.loads(cw.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        for row in rows if isinstance(rows, list) else []:
            if "RELEASE_img_index_1based" in row and "image" in row:
                names[int(row["RELEASE_img_index_1based"])] = str(row["image"])
    return names


def _group_val(persons: list[RawPerson], img_index: np.ndarray, person_index: np.ndarray, names: dict[int, str],
               path: Path, image_root: Path | str | None, fix_order: bool) -> list[RawImage]:
    for k, p in enumerate(persons):
        p.extra.update({"val_index": k, "release_img_index": int(img_index[k]),
                        "mpii_annorect_idx": int(person_index[k]) - 1, "is_mpii": True,
                        "mpii_image": names.get(int(img_index[k]), "")})
    check_body_order(persons, fix_order)
    order = np.argsort(img_index, kind="stable")
    uniq, starts = np.unique(img_index[order], return_index=True)
    groups = np.split(order, starts[1:])
    images = []
    for idx, members in zip(uniq, groups):
        name = names.get(int(idx), "")
        with_joints, without = _split_people([persons[k] for k in members])
        images.append(RawImage(file_name=name, width=0, height=0, persons=with_joints, coverage=FULL_BODY,
                               image_id=int(idx), extra={"mpii_image": name, "release_img_index": int(idx),
                                                         "unannotated_people": without}))
    root = _mpii_root(path, image_root, [im.file_name for im in images])
    for im in images:
        im.image_root = str(root)
    fill_sizes([im for im in images if im.file_name])
    return images


@register_format("mpii-mat-val", ("mpii",), "MPII per-person validation .mat (annolist + RELEASE_img_index)")
def read_val_mat(path: Path, image_root: Path | str | None = None, release: Path | str | None = None,
                 fix_order: bool = False) -> list[RawImage]:
    """The per-person validation layout (annolist(1xN).annorect + RELEASE_img_index/person_index).

    It carries no image names: persons are grouped by RELEASE_img_index and named through a
    RELEASE .mat (`release=`) or a `crosswalk*.json` beside the file; others keep file_name ''.
    """
    m = _loadmat(path)
    annolist = _items(m.get("annolist"))
    n = len(annolist)
    img_index = np.asarray(m.get("RELEASE_img_index", np.arange(1, n + 1)), dtype=np.int64).reshape(-1)
    person_index = np.asarray(m.get("RELEASE_person_index", np.ones(n)), dtype=np.int64).reshape(-1)
    if len(img_index) != n or len(person_index) != n:
        raise UserError(f"{path}: RELEASE_img_index/person_index do not match annolist ({n} entries)")
    names = _val_image_names(path, n, release)
    persons = []
    for k, entry in enumerate(annolist):
        rects = _items(_get(entry, "annorect"))
        persons.append(_rect_person(rects[0], "", 0) if rects else RawPerson())
    return _group_val(persons, img_index, person_index, names, path, image_root, fix_order)


@register_format("mpii-mat-gtvalid", ("mpii",), "HRNet gt_valid.mat arrays (pos_gt_src, jnt_missing, headboxes_src)")
def read_gtvalid_mat(path: Path, image_root: Path | str | None = None, release: Path | str | None = None,
                     fix_order: bool = False) -> list[RawImage]:
    """HRNet's `gt_valid.mat` arrays: pos_gt_src (16, 2, N), jnt_missing (16, N), headboxes_src (2, 2, N).

    Same person order as the per-person layout; grouped by image through a `detections.mat`
    beside it (RELEASE indices) when there is one, else one image per person.
    """
    m = _loadmat(path)
    try:
        pos = np.asarray(m["pos_gt_src"], dtype=np.float64).transpose(2, 0, 1)
        missing = np.asarray(m["jnt_missing"]).astype(bool).T
        heads = np.asarray(m["headboxes_src"], dtype=np.float64).transpose(2, 0, 1)
    except KeyError as exc:
        raise UserError(f"{path}: lacks {exc.args[0]}; not a gt_valid.mat layout") from None
    n = len(pos)
    img_index, person_index = np.arange(1, n + 1), np.ones(n, dtype=np.int64)
    sibling = path.parent / "detections.mat"
    if sibling.is_file() and sibling != path:
        try:
            s = sio.loadmat(str(sibling), variable_names=["RELEASE_img_index", "RELEASE_person_index"], squeeze_me=True)
        except (ValueError, OSError, NotImplementedError, MatReadError) as exc:
            raise UserError(f"cannot read {sibling} as a MATLAB file: {exc or type(exc).__name__}") from None
        if "RELEASE_img_index" in s and np.size(s["RELEASE_img_index"]) == n:
            img_index = np.asarray(s["RELEASE_img_index"], dtype=np.int64).reshape(-1)
            person_index = np.asarray(s["RELEASE_person_index"], dtype=np.int64).reshape(-1)
    body = np.zeros((n, N_BODY, 3))
    body[:, :, :2] = pos - 1.0
    body[:, :, 2] = np.where(missing, 0.0, 2.0)
    body[missing, :2] = 0.0
    persons = []
    for k in range(n):
        box = [float(v) for v in (heads[k].reshape(-1) - 1.0)]
        persons.append(RawPerson(body=body[k], extra={"head_box": box, "head_size": pckh_head_size(box)}))
    return _group_val(persons, img_index, person_index, _val_image_names(path, n, release), path, image_root,
                      fix_order)


# ---- JSON conversion ----------------------------------------------------------------------------
def _joint_vector(body: np.ndarray) -> np.ndarray:
    """(32,) positions of the labelled joints, unlabelled ones far away (matching key)."""
    return np.where(body[:, 2:3] > 0, body[:, :2], -1e6).reshape(-1)


class _HeadBoxIndex:
    """Head boxes of a validation .mat (either layout), looked up by joint positions (0.05 px)."""

    def __init__(self, mat: Path) -> None:
        try:
            names = {w[0] for w in sio.whosmat(str(mat))}
        except (ValueError, OSError, NotImplementedError, MatReadError) as exc:
            raise UserError(f"cannot read head boxes {mat} as a MATLAB file: {exc or type(exc).__name__}") from None
        reader = read_gtvalid_mat if "pos_gt_src" in names else read_val_mat
        persons = [p for im in reader(mat) for p in im.persons if "head_box" in p.extra]
        self.extras = [{"head_box": p.extra["head_box"], "head_size": p.extra["head_size"]} for p in persons]
        self.tree = cKDTree(np.stack([_joint_vector(p.body) for p in persons])) if persons else None

    def lookup(self, body: np.ndarray) -> dict[str, Any]:
        if self.tree is None:
            return {}
        dist, k = self.tree.query(_joint_vector(body), distance_upper_bound=0.05)
        return dict(self.extras[k]) if np.isfinite(dist) else {}


@register_format("mpii-json", ("mpii",), "MPII JSON conversion (image, center, scale, joints, joints_vis)")
def read_json(path: Path, image_root: Path | str | None = None, head_boxes: Path | str | None = None,
              fix_order: bool = False) -> list[RawImage]:
    """The HRNet/mmpose conversion: a list of {image, center, scale, joints (16x2), joints_vis (16)}.

    Head boxes are joined from a validation .mat (`head_boxes=`, else `gt_<stem>.mat` or
    `gt_valid.mat` beside the file, as in HRNet's annot/ folder) by identical joint positions.
    """
    rows = read_json_file(path)
    if not isinstance(rows, list):
        raise UserError(f"{path}: an MPII JSON conversion is a list of persons")
    if head_boxes is None:
        head_boxes = next((c for c in (path.parent / f"gt_{path.stem}.mat", path.parent / "gt_valid.mat")
                           if c.is_file()), None)
    heads = _HeadBoxIndex(Path(head_boxes)) if head_boxes is not None else None
    by_image: dict[str, list[RawPerson]] = {}
    for k, row in enumerate(rows):
        joints = np.asarray(row.get("joints", np.zeros((N_BODY, 2))), dtype=np.float64).reshape(N_BODY, 2)
        vis = np.asarray(row.get("joints_vis", np.ones(N_BODY)), dtype=np.float64).reshape(N_BODY)
        lab = (vis > 0) & ~(joints == -1).all(axis=1)
        body = np.zeros((N_BODY, 3))
        body[lab, :2] = joints[lab] - 1.0
        body[lab, 2] = 2.0
        name = str(row.get("image", ""))
        extra: dict[str, Any] = {"mpii_image": name, "json_index": k, "is_mpii": True}
        if "center" in row:
            extra["center"] = [float(v) - 1.0 for v in row["center"]]
        if "scale" in row:
            extra["scale"] = float(row["scale"])
        if heads is not None:
            extra.update(heads.lookup(body))
        by_image.setdefault(name, []).append(RawPerson(body=body, extra=extra))
    images = []
    for i, (name, persons) in enumerate(by_image.items()):
        for j, p in enumerate(persons):
            p.extra["person_in_image"] = j
        check_body_order(persons, fix_order)
        images.append(RawImage(file_name=name, width=0, height=0, persons=persons, coverage=FULL_BODY,
                               image_id=i + 1, extra={"mpii_image": name, "unannotated_people": []}))
    root = _mpii_root(path, image_root, list(by_image))
    for im in images:
        im.image_root = str(root)
    fill_sizes(images)
    return images
