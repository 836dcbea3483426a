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
    labels: list[tuple[str, tuple[int, int]]] = []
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
                labels.append((f"{ann.score:.2f}", (int(x), max(10, int(y) - 3))))
    # the scores last, over every skeleton, each moved off the labels placed before it
    sizes = [_label_size(text, base) for text, _ in labels]
    for (text, _), org in zip(labels, place_labels([a for _, a in labels], sizes, (h, w))):
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * base, (0, 0, 0), 3 * base, cv2.LINE_AA)
        cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * base, (255, 255, 255), base, cv2.LINE_AA)
    return out


def _label_size(text: str, base: int) -> tuple[int, int, int]:
    """Width, height above the baseline and depth below it of a score label, its outline included."""
    (tw, th), below = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.4 * base, 3 * base)
    return tw, th, below


def label_box(origin: tuple[int, int], size: tuple[int, int, int]) -> tuple[int, int, int, int]:
    """The (x0, y0, x1, y1) pixels a label of `size` (`_label_size`) covers when written at `origin`
    (its baseline's left end, as cv2.putText takes it)."""
    (x, y), (tw, th, below) = origin, size
    return x, y - th, x + tw, y + below


def _overlaps(a: tuple[int, int, int, int], b: tuple[int, int, int, int]) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def place_labels(anchors: Sequence[tuple[int, int]], sizes: Sequence[tuple[int, int, int]],
                 image_shape: tuple[int, int], tries: int = 12) -> list[tuple[int, int]]:
    """Where to write each label so that none covers an earlier one: at its anchor if that is free, else
    moved down or up by whole label heights (nearest first, kept inside the image); a label with no free
    place within `tries` steps stays at its anchor."""
    h = image_shape[0]
    placed: list[tuple[int, int, int, int]] = []
    out: list[tuple[int, int]] = []
    for (x, y), size in zip(anchors, sizes):
        step = size[1] + size[2] + 1
        chosen = (x, y)
        for k in range(2 * tries + 1):
            dy = ((k + 1) // 2) * step * (1 if k % 2 else -1)
            candidate = (x, y + dy)
            box = label_box(candidate, size)
            if box[1] < 0 or box[3] > h:
                continue
            if not any(_overlaps(box, other) for other in placed):
                chosen = candidate
                break
        placed.append(label_box(chosen, size))
        out.append(chosen)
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
