"""Frames in, a ring size out: per frame the hand and its ring finger's joints (2D, and 3D from the
entry or from the 3D stage's depth lifting), the width (`width.measure_width`), then the frames
combined (`combine`) and the sizes (`sizes`). Frames that fail are reported with their reason and
never enter the combination.

Keypoints come as COCO-results-style entries (what `pifhands predict` writes and `pifhands lift`
reads): `keypoints` (x, y, score per keypoint), optionally `score`, `model` and `keypoints_3d` with its
`keypoints_3d_frame` (used only in the camera frame, `camera_mm`).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Sequence

import numpy as np

from pifhands.annotations.prediction import camera_points
from pifhands.depth.camera import Intrinsics
from pifhands.depth.config import LiftConfig
from pifhands.depth.lifting import lift_keypoints
from pifhands.errors import UserError
from pifhands.ringsize.combine import Combined, median_estimate, thesis_estimate
from pifhands.ringsize.config import RingSizeConfig
from pifhands.ringsize.sizes import sizes_for
from pifhands.ringsize.width import FrameWidth, measure_width
from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.anatomy import SIDES as HANDS, handedness

#: the ring finger's base (MCP) and next (PIP) joint in `hand` order
RING_JOINTS = ("ring1", "ring2")


def joint_index(model: KeypointModel, name: str, hand: str | None) -> int:
    """A hand joint's index by its `hand` name (`ring1`) in the model's hand of that side (its one side-less
    hand in a model whose hands carry no side), from the model's anatomy."""
    if has_sides(model):
        if hand is None:
            raise UserError(f"model {model.name} has a left and a right hand: say which with --hand left|right")
        found = model.hand(hand)
    else:
        found = model.hand(None)
    if found is None:
        raise UserError(f"model {model.name} has no joint named {name!r} (ring-size needs a hand model's ring finger)")
    return found.joint(name)


def has_sides(model: KeypointModel) -> bool:
    """Whether the model's hands carry a side (`left` / `right`)."""
    return model.anatomy.sided


def _flat(values: Any, k: int) -> np.ndarray | None:
    if not isinstance(values, list) or len(values) not in (3 * k,) and len(values) != k:
        return None
    arr = np.array([np.nan if v is None else v for v in np.asarray(values, dtype=object).reshape(-1)], np.float64)
    return arr.reshape(k, 3)


def hand_side(points_3d: np.ndarray, model: KeypointModel) -> str | None:
    """'right' or 'left' from the 3D joints of the model's side-less hand (camera frame, y down), by
    `skeletons.anatomy.handedness`; None when undecided or the model has no such hand."""
    found = model.hand(None)
    return None if found is None else handedness(points_3d, found)


@dataclass
class FrameResult:
    """One frame: its name, the entry used (index, or None), the measurement."""

    name: str
    width: FrameWidth
    entry: int | None = None
    depth: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"frame": self.name, "depth": self.depth, "entry": self.entry, **self.width.to_dict()}


def measure_frame(depth_mm: np.ndarray, intr: Intrinsics, entries: Sequence[dict], hand: str | None = None,
                  config: RingSizeConfig = RingSizeConfig(), model: str | None = None,
                  lift: LiftConfig = LiftConfig(), keep_steps: bool = False) -> tuple[FrameWidth, int | None]:
    """The width in one frame from its keypoint entries: the best-scoring hand of the wanted side with
    both ring joints, lifted with the depth map where the entry has no `keypoints_3d` in camera-frame mm
    (`annotations.prediction.camera_points`: the learned lifter's root-relative points are lifted anew)."""
    candidates = []
    for i, e in enumerate(entries):
        km = get_model(e.get("model") or model or "hand")
        kps = _flat(e.get("keypoints"), km.n_keypoints)
        if kps is None:
            raise UserError(f"an entry's keypoints do not fit model {km.name} ({km.n_keypoints} keypoints)")
        sides = [hand] if has_sides(km) and hand else ([None] if not has_sides(km) else list(HANDS))
        for side in sides:
            a, b = (joint_index(km, n, side) for n in RING_JOINTS)
            if np.isfinite(kps[[a, b], :2]).all() and (np.nan_to_num(kps[[a, b], 2]) > 0).all():
                candidates.append((float(e.get("score", 1.0)), i, km, kps, a, b))
    candidates.sort(key=lambda c: -c[0])
    if not candidates:
        return FrameWidth(ok=False, reason="no-finger: no hand with both ring-finger joints in this frame"), None
    rejected_side = 0
    for _, i, km, kps, a, b in candidates:
        pts = camera_points(entries[i], km.n_keypoints)  # 3D points in another frame are never taken for camera mm
        pts = pts if pts is not None else lift_keypoints(kps[None], depth_mm, intr, km, lift).points[0]
        if hand is not None and not has_sides(km):
            if hand_side(pts, km) != hand:
                rejected_side += 1
                continue
        return measure_width(depth_mm, intr, kps[a, :2], kps[b, :2], pts[a], pts[b], config, keep_steps), i
    return FrameWidth(ok=False, reason=f"no-finger: no {hand} hand among the {rejected_side} found "
                                       "(handedness from the lifted joints)"), None


@dataclass
class RingSizeResult:
    """Every frame's measurement and, from the frames measured, the combined width and the sizes."""

    frames: list[FrameResult]
    config: RingSizeConfig
    thesis: Combined | None = None
    median: Combined | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def ok_widths(self) -> np.ndarray:
        return np.array([f.width.width_mm for f in self.frames if f.width.ok])

    @property
    def combined(self) -> Combined | None:
        return self.thesis if self.config.combine == "thesis" else self.median

    def failures(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for f in self.frames:
            if not f.width.ok:
                out[f.width.kind] = out.get(f.width.kind, 0) + 1
        return out

    def to_dict(self) -> dict[str, Any]:
        best = self.combined
        width = best.width_mm if best is not None else float("nan")
        return {"frames_total": len(self.frames), "frames_ok": int(len(self.ok_widths)),
                "frames_failed": len(self.frames) - int(len(self.ok_widths)), "failures": self.failures(),
                "method": self.config.combine, "width_mm": None if best is None else round(width, 3),
                "spread": None if best is None else {"std_mm": round(best.std_mm, 3), "mad_mm": round(best.mad_mm, 3),
                                                     "median_interval_mm": None if self.median is None else
                                                     [round(self.median.low_mm, 3), round(self.median.high_mm, 3)],
                                                     "interval": self.config.interval},
                **sizes_for(width, self.config.size_rule), "size_rule": self.config.size_rule,
                "thesis": None if self.thesis is None else self.thesis.to_dict(),
                "median": None if self.median is None else self.median.to_dict(),
                "frames": [f.to_dict() for f in self.frames], "config": self.config.to_dict(), **self.extra}


def combine_frames(frames: list[FrameResult], config: RingSizeConfig = RingSizeConfig()) -> RingSizeResult:
    """The frames' result with both combinations of the widths measured (none without any)."""
    result = RingSizeResult(frames=frames, config=config)
    widths = result.ok_widths
    if len(widths):
        result.thesis = thesis_estimate(widths, 0, config.interval, config.seed)
        result.median = median_estimate(widths, config.bootstrap, config.interval, config.seed)
    return result


def ring_size(frames: Iterable[tuple[str, np.ndarray, Sequence[dict]]], intr: Intrinsics, hand: str | None = None,
              config: RingSizeConfig = RingSizeConfig(), model: str | None = None,
              lift: LiftConfig = LiftConfig()) -> RingSizeResult:
    """The ring size from (name, depth map in mm, keypoint entries) per frame (module doc)."""
    if hand is not None and hand not in HANDS:
        raise UserError(f"hand must be left or right, got {hand!r}")
    out = []
    for name, depth_mm, entries in frames:
        width, entry = measure_frame(depth_mm, intr, entries, hand, config, model, lift)
        out.append(FrameResult(name=name, width=width, entry=entry))
    return combine_frames(out, config)
