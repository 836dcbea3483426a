"""Geometric transforms of annotations that keep their keypoint types consistent (flip maps)."""
from __future__ import annotations

import numpy as np

from pifhands.skeletons import get_model
from pifhands.annotations.sample import Annotation, Sample


def hflip_annotation(ann: Annotation, width: int) -> Annotation:
    """Mirror an instance in an image of this width: x -> width - 1 - x, types swapped by the flip map."""
    flip = np.asarray(get_model(ann.model).flip)
    out = ann.copy()
    out.keypoints[flip] = ann.keypoints
    out.keypoints[:, 0] = width - 1 - out.keypoints[:, 0]
    out.known[flip] = ann.known
    if ann.outside is not None:
        out.outside[flip] = ann.outside
    if ann.bbox is not None:
        x, y, w, h = ann.bbox
        out.bbox = np.array([width - 1 - x - w, y, w, h])
    side = ann.extra.get("side")
    if side in ("left", "right") and get_model(ann.model).flip == tuple(range(len(flip))):
        out.extra["side"] = "right" if side == "left" else "left"  # a mirrored left hand looks right
    return out


def hflip_sample(sample: Sample) -> Sample:
    """Mirror a whole sample (instances, ignore boxes and mask, per-type flags)."""
    width = sample.width
    flip = np.asarray(sample.keypoint_model().flip)
    known = None
    if sample.known_types is not None:
        known = np.asarray(sample.known_types, dtype=bool).copy()
        known[flip] = sample.known_types
    return Sample(image_id=sample.image_id, file_name=sample.file_name, width=width, height=sample.height,
                  model=sample.model, annotations=[hflip_annotation(a, width) for a in sample.annotations],
                  ignore_boxes=_mirror_boxes(sample.ignore_boxes, width),
                  ignore_mask=None if sample.ignore_mask is None else sample.ignore_mask[:, ::-1].copy(),
                  known_types=known, source=sample.source, extra=dict(sample.extra),
                  unlabelled_boxes=_mirror_boxes(sample.unlabelled_boxes, width))


def _mirror_boxes(boxes: np.ndarray, width: int) -> np.ndarray:
    """x, y, w, h boxes mirrored in an image of this width."""
    out = boxes.copy()
    out[:, 0] = width - 1 - boxes[:, 0] - boxes[:, 2]
    return out
