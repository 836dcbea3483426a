"""The boxes masking draws (x, y, w, h): around an MPII person's hands or body, around annotated hands.

Privileged masking covers an unannotated MPII person with `hand_box`es (the `hand` model) or one
`body_box` (two-handed models), or a `jointless_box` when MPII gives the person no joints;
inverse masking supervises only inside the `supervised_boxes` of a sample's own instances.
"""
from __future__ import annotations

import numpy as np

from pifhands.annotations.handbox import estimate_hand_box
from pifhands.annotations.sample import Sample
from pifhands.masking.config import MaskConfig
from pifhands.masking.mpii_index import MpiiPerson

__all__ = ["hand_box", "body_box", "jointless_box", "clip_box", "random_boxes_like", "supervised_boxes"]


def hand_box(person: MpiiPerson, side: str, config: MaskConfig = MaskConfig()) -> np.ndarray | None:
    """The estimated box (x, y, w, h) of one hand of an MPII person; None without a labelled wrist.

    The rule of `pifhands.annotations.handbox` with this config's constants: with a labelled elbow,
    centre = wrist + hand_shift * (wrist - elbow), side = hand_side * forearm length; without,
    centre = wrist, side = hand_side_head * head size (or hand_side_person * 200 * scale).
    """
    wrist = person.joint(side, "wrist")
    if wrist is None:
        return None
    elbow = person.joint(side, "elbow") if person.has_forearm(side) else None
    return estimate_hand_box(wrist, elbow, person.head_size, person.scale, config.hand_box_rule())


def body_box(person: MpiiPerson, config: MaskConfig = MaskConfig()) -> np.ndarray | None:
    """The padded box (x, y, w, h) of all labelled joints of an MPII person; None without joints."""
    lab = person.labelled
    if not lab.any():
        return None
    xy = person.body[lab, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    if person.head_box is not None:  # the head rectangle is part of the person too
        lo = np.minimum(lo, person.head_box[:2])
        hi = np.maximum(hi, person.head_box[2:])
    pad = config.body_pad * person.head_size if person.head_size else config.body_pad_share * float((hi - lo).max())
    pad = max(pad, config.min_side / 2)
    return np.array([lo[0] - pad, lo[1] - pad, hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad])


def jointless_box(person: MpiiPerson, config: MaskConfig = MaskConfig()) -> np.ndarray | None:
    """A box for an MPII person without joints: around objpos (200 px x scale tall), else below the head box."""
    if person.objpos is not None and person.scale:
        height = 200.0 * person.scale
        w, h = config.jointless_width * height, config.jointless_height * height
        return np.array([person.objpos[0] - w / 2, person.objpos[1] - h / 2, w, h])
    if person.head_box is not None and person.head_size:
        x1, y1, x2, y2 = person.head_box
        cx = 0.5 * (x1 + x2)
        height = (y2 - y1) * 7.5  # MPII head rectangles are about 1/7.5 of a standing person
        w = config.jointless_width * height
        return np.array([cx - w / 2, y1 - 0.1 * height, w, config.jointless_height * height])
    return None


def clip_box(box: np.ndarray, width: int, height: int) -> np.ndarray | None:
    """Clip an x, y, w, h box to the image (None if nothing is left); unchanged when the size is unknown."""
    if width <= 0 or height <= 0:
        return box
    x0, y0 = max(box[0], 0.0), max(box[1], 0.0)
    x1, y1 = min(box[0] + box[2], width - 1.0), min(box[1] + box[3], height - 1.0)
    if x1 <= x0 or y1 <= y0:
        return None
    return np.array([x0, y0, x1 - x0, y1 - y0])


def random_boxes_like(boxes: np.ndarray, width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """Boxes (x, y, w, h) of the same sizes as `boxes`, each placed uniformly at random inside the image."""
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
    w = np.minimum(boxes[:, 2], width - 1.0)
    h = np.minimum(boxes[:, 3], height - 1.0)
    x = rng.uniform(0.0, 1.0, len(boxes)) * (width - 1.0 - w)
    y = rng.uniform(0.0, 1.0, len(boxes)) * (height - 1.0 - h)
    return np.stack([x, y, w, h], axis=1)


def supervised_boxes(sample: Sample, config: MaskConfig = MaskConfig()) -> np.ndarray:
    """(N, 4) padded boxes around each instance's labelled keypoints of known types (x, y, w, h)."""
    boxes = []
    known = sample.types_known()
    for a in sample.annotations:
        vis = a.visible & known & np.isfinite(a.keypoints[:, :2]).all(axis=1)
        if a.iscrowd or not vis.any():
            continue
        xy = a.keypoints[vis, :2]
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = max(config.inverse_pad * float((hi - lo).max()), config.inverse_min_pad)
        boxes.append([lo[0] - pad, lo[1] - pad, hi[0] - lo[0] + 2 * pad, hi[1] - lo[1] + 2 * pad])
    return np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
