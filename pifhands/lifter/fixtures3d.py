"""Readers of two 3D hand formats (RHD and InterHand2.6M, as MMPose stores its samples), in `hand` order.

- RHD (`test_rhd.json`, COCO-like): per annotation `joint_cam` (21, 3) mm in the camera frame,
  `keypoints` (21, 3) pixels, `hand_type`; per image `cam_param` {focal, princpt}. Joint order:
  wrist, then each finger (thumb, index, middle, ring, little) from the tip to its base.
- InterHand2.6M (`*_data.json`, `*_camera.json`, `*_joint_3d.json`): per frame `world_coord`
  (42, 3) mm in the world frame, right hand first (0-20) then left (21-41), each hand listing every
  finger from the tip to its base and the wrist last; per-joint `joint_valid`; per camera `campos`,
  `camrot` (camera = camrot (world - campos)), `focal`, `princpt`.

Both are mapped onto the `hand` keypoint names by the name tables below (data, not index arithmetic).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pifhands.errors import UserError
from pifhands.skeletons.builtin import FINGERS, HAND_NAMES

#: `hand` names of the joints in each format's own order
RHD_NAMES = ("wrist",) + tuple(f"{f}{i}" for f in FINGERS for i in (4, 3, 2, 1))
INTERHAND_NAMES = tuple(f"{f}{i}" for f in FINGERS for i in (4, 3, 2, 1)) + ("wrist",)
#: InterHand2.6M's two hands in its 42-joint arrays: side -> first index
INTERHAND_HAND_OFFSETS = {"right": 0, "left": 21}


def source_index(source_names: tuple[str, ...], names: tuple[str, ...] = HAND_NAMES) -> np.ndarray:
    """Index table: entry i is the position, in the source's order, of the i-th of `names`."""
    return np.array([source_names.index(n) for n in names], dtype=np.int64)


@dataclass(frozen=True)
class Hand3D:
    """One hand with 3D ground truth, in `hand` keypoint order (camera frame, millimetres)."""

    dataset: str
    file_name: str
    side: str                    # "left" or "right"
    joints_mm: np.ndarray        # (21, 3)
    valid: np.ndarray            # (21,) bool
    intrinsics: dict             # fx, fy, cx, cy (pixels)
    keypoints_2d: np.ndarray | None = None   # (21, 2) the source's own 2D labels, if any


def _load(path: Path) -> object:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise UserError(f"cannot read {path}: {e}") from None


def _array(value: object) -> np.ndarray:
    """MMPose's fixture files store some arrays as JSON text inside strings."""
    return np.asarray(json.loads(value) if isinstance(value, str) else value, dtype=np.float64)


def read_rhd(path: str | Path) -> list[Hand3D]:
    """Hands of an RHD annotation file in MMPose's COCO-like form (`joint_cam`, `cam_param`)."""
    data = _load(path)
    images = {im["id"]: im for im in data["images"]}
    order = source_index(RHD_NAMES)
    out = []
    for ann in data["annotations"]:
        im = images[ann["image_id"]]
        cam = im["cam_param"]
        joints = _array(ann["joint_cam"]).reshape(-1, 3)[order]
        kp = _array(ann["keypoints"]).reshape(21, -1)
        out.append(Hand3D("rhd", im["file_name"], ann["hand_type"], joints,
                          np.isfinite(joints).all(axis=1) & (kp[order, 2] > 0 if kp.shape[1] > 2 else True),
                          {"fx": float(cam["focal"][0]), "fy": float(cam["focal"][1]),
                           "cx": float(cam["princpt"][0]), "cy": float(cam["princpt"][1])},
                          kp[order, :2]))
    return out


def read_interhand(folder: str | Path, prefix: str = "test_interhand2.6m") -> list[Hand3D]:
    """Hands (right and left, where valid) of an InterHand2.6M sample folder, in camera coordinates."""
    folder = Path(folder)
    data = _load(folder / f"{prefix}_data.json")
    cameras = _load(folder / f"{prefix}_camera.json")
    joints3d = _load(folder / f"{prefix}_joint_3d.json")
    order = source_index(INTERHAND_NAMES)
    out = []
    for im in data["images"]:
        capture, camera, frame = str(im["capture"]), str(im["camera"]), str(im["frame_idx"])
        cams = cameras[capture]
        rot = np.asarray(cams["camrot"][camera], dtype=np.float64)
        pos = np.asarray(cams["campos"][camera], dtype=np.float64)
        fx, fy = cams["focal"][camera]
        cx, cy = cams["princpt"][camera]
        entry = joints3d[capture][frame]
        world = _array(entry["world_coord"]).reshape(42, 3)
        valid = _array(entry["joint_valid"]).reshape(42) > 0
        cam_xyz = (world - pos) @ rot.T
        for side, first in INTERHAND_HAND_OFFSETS.items():
            idx = first + order
            if not valid[idx].any():
                continue
            out.append(Hand3D("interhand2.6m", im["file_name"], side, cam_xyz[idx], valid[idx],
                              {"fx": float(fx), "fy": float(fy), "cx": float(cx), "cy": float(cy)}))
    return out


def read_fixture_hands(root: str | Path) -> list[Hand3D]:
    """The RHD and InterHand2.6M hands below an MMPose sample folder (`rhd/`, `interhand2.6m/`)."""
    root = Path(root)
    return read_rhd(root / "rhd" / "test_rhd.json") + read_interhand(root / "interhand2.6m")
