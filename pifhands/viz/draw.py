"""Skeleton overlays for any keypoint model: ground truth or predictions.

Colours come from the keypoint model (`keypoint_colors`, `bone_colors`); images are RGB in
and out.
"""
from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.model import hex_to_bgr

_SHIFT = 4
_FIX = float(1 << _SHIFT)
_FAR = 1e6


def _rgb(color: str) -> tuple[int, int, int]:
    b, g, r = hex_to_bgr(color)
    return r, g, b


def _pt(xy: np.ndarray) -> tuple[int, int]:
    return int(round(float(xy[0]) * _FIX)), int(round(float(xy[1]) * _FIX))


def draw_annotations(image_rgb: np.ndarray, annotations: Sequence[Annotation],
                     model: str | KeypointModel | None = None, *, keypoint_threshold: float = 0.0,
                     show_scores: bool = False, show_boxes: bool = False, mark_occluded: bool = False,
                     line_width: int | None = None, radius: int | None = None) -> np.ndarray:
    """A copy of `image_rgb` with the instances' skeletons drawn.

    A keypoint is drawn when its third value (visibility for ground truth, confidence for
    predictions) exceeds `keypoint_threshold` and its type is known; a bone when both ends are.
    `model`: the keypoint model of all annotations (default: each annotation's own model).
    `show_scores` writes each instance's score at its box; `show_boxes` draws the box;
    `mark_occluded` draws ground-truth keypoints with v == 1 as rings instead of dots.
    `line_width`, `radius`: pixels; default: from each instance's size.

    Example::

        overlay = draw_annotations(image, sample.annotations, "hand", show_scores=True)
    """
    out = np.ascontiguousarray(image_rgb, dtype=np.uint8).copy()
    h, w = out.shape[:2]
    base = max(1, int(round(min(h, w) / 400)))
    for ann in annotations:
        km = get_model(model if model is not None else ann.model)
        kps = np.asarray(ann.keypoints, dtype=np.float64)
        if len(kps) != km.n_keypoints:
            raise ValueError(f"annotation has {len(kps)} keypoints, model {km.name!r} has {km.n_keypoints}")
        known = ann.known if ann.known is not None else np.ones(len(kps), bool)
        # points beyond _FAR px are not drawn: OpenCV's fixed-point coordinates are 32-bit
        ok = (kps[:, 2] > keypoint_threshold) & known & (np.abs(kps[:, :2]) < _FAR).all(axis=1)
        if not ok.any():
            continue
        xy = kps[ok, :2]
        size = float(np.hypot(*(xy.max(axis=0) - xy.min(axis=0))))
        lw = line_width or int(np.clip(round(size / 60), 1, 3 * base))
        r = radius or lw + 1
        for (a, b), color in zip(km.bones, km.bone_colors):
            if ok[a] and ok[b]:
                cv2.line(out, _pt(kps[a]), _pt(kps[b]), _rgb(color), lw, cv2.LINE_AA, _SHIFT)
        for k in np.flatnonzero(ok):
            color = _rgb(km.keypoint_colors[k])
            centre = _pt(kps[k])
            if mark_occluded and kps[k, 2] == 1:
                cv2.circle(out, centre, int(r * _FIX), color, 1, cv2.LINE_AA, _SHIFT)
            else:
                cv2.circle(out, centre, int(r * _FIX), color, -1, cv2.LINE_AA, _SHIFT)
                cv2.circle(out, centre, int(r * _FIX), (0, 0, 0), 1, cv2.LINE_AA, _SHIFT)
        if show_boxes or show_scores:
            box = np.asarray(ann.box(), dtype=np.float64)
            if not ((np.abs(box) < _FAR).all()):
                box = np.r_[xy.min(axis=0), xy.max(axis=0) - xy.min(axis=0)]
            x, y, bw, bh = (float(v) for v in box)
            if show_boxes:
                cv2.rectangle(out, _pt((x, y)), _pt((x + bw, y + bh)), (255, 255, 255), 1, cv2.LINE_AA, _SHIFT)
            if show_scores:
                org = (int(x), max(10, int(y) - 3))
                text = f"{ann.score:.2f}"
                cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * base, (0, 0, 0), 3 * base, cv2.LINE_AA)
                cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * base, (255, 255, 255), base, cv2.LINE_AA)
    return out


def draw_caption(image_rgb: np.ndarray, text: str) -> np.ndarray:
    """A copy of `image_rgb` with `text` in white on a dark band at its top-left corner."""
    out = np.ascontiguousarray(image_rgb, dtype=np.uint8).copy()
    h, w = out.shape[:2]
    base = max(1, int(round(min(h, w) / 400)))
    scale = 0.45 * base
    (tw, th), baseline = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, base)
    pad = 3 * base
    x2, y2 = min(w, tw + 2 * pad), min(h, th + baseline + 2 * pad)
    out[:y2, :x2] = (out[:y2, :x2].astype(np.float32) * 0.35).astype(np.uint8)
    cv2.putText(out, text, (pad, pad + th), cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), base, cv2.LINE_AA)
    return out


def draw_predictions(image_rgb: np.ndarray, annotations: Sequence[Annotation],
                     model: str | KeypointModel | None = None) -> np.ndarray:
    """The overlay `pifhands predict` writes: skeletons with their scores, and the instance count
    in the corner ("0 instances" when nothing was found, so an empty result is not the bare image)."""
    out = draw_annotations(image_rgb, annotations, model, show_scores=True)
    n = len(annotations)
    return draw_caption(out, f"{n} instance{'' if n == 1 else 's'}")
