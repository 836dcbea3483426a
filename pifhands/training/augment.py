"""Training augmentations: one affine warp (rescale, rotation, horizontal flip, crop/pad) plus colour jitter.

Geometry is applied to the image, the keypoints, the ignore boxes and the ignore mask together.
A horizontal flip also permutes the keypoint types with the model's flip map (in `hand-body-nzl`
the left hand becomes the right hand). Pixel centres sit at integer coordinates, so a flip maps
x to (W - 1) - x.

Every random draw comes from the `numpy.random.Generator` passed in, so a (seed, epoch, index)
triple reproduces a training sample exactly.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict
from typing import Any, Mapping

import cv2
import numpy as np

from pifhands._util.image_io import PAD_VALUE
from pifhands.annotations.sample import Annotation, Sample
from pifhands.skeletons import get_model



@dataclass(frozen=True)
class AugmentConfig:
    crop_size: int = 321              # square output side; k * stride + 1
    base_scale: float = 1.0           # fixed rescale before the random one (train at reduced resolution)
    scale_range: tuple[float, float] = (0.7, 1.4)  # random rescale factor, log-uniform
    rotate_degrees: float = 20.0      # uniform in [-r, r]
    flip_probability: float = 0.5
    crop_bias: float = 0.7            # probability of centring the crop on a random instance
    jitter: float = 0.3               # strength of colour jitter (0 = off)
    blur_probability: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "AugmentConfig":
        d = dict(data)
        if "scale_range" in d:
            d["scale_range"] = tuple(float(v) for v in d["scale_range"])
        return cls(**d)


def _affine(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    return points @ m[:, :2].T + m[:, 2]


def transform_sample(sample: Sample, m: np.ndarray, scale: float, flip: bool, width: int, height: int) -> Sample:
    """Apply the 2x3 affine `m` (source px -> output px) to every geometric part of a sample."""
    km = get_model(sample.model)
    perm = np.asarray(km.flip, dtype=np.int64) if flip else None
    anns = []
    for a in sample.annotations:
        kps = a.keypoints.copy()
        area = a.instance_area() * scale * scale
        kps[:, :2] = _affine(kps[:, :2], m)
        known = a.known.copy()
        if perm is not None:
            kps, known = kps[perm], known[perm]
        bbox = None
        if a.iscrowd or a.bbox is not None:
            bbox = _box_through(a.box()[None], m)[0]
        anns.append(Annotation(a.model, kps, known, a.score, bbox, area, a.iscrowd, dict(a.extra)))
    boxes = _box_through(sample.ignore_boxes, m)
    unlabelled = _box_through(sample.unlabelled_boxes, m)
    mask = None
    if sample.ignore_mask is not None:
        mask = cv2.warpAffine(np.asarray(sample.ignore_mask, dtype=np.uint8), m, (width, height),
                              flags=cv2.INTER_NEAREST, borderValue=0).astype(bool)
    known_types = sample.known_types
    if known_types is not None and perm is not None:
        known_types = np.asarray(known_types, dtype=bool)[perm]
    return Sample(sample.image_id, sample.file_name, width, height, sample.model, anns, boxes, mask,
                  known_types, sample.source, dict(sample.extra), unlabelled)


def _box_through(boxes: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Axis-aligned boxes (x, y, w, h) around the transformed corners of each box."""
    if len(boxes) == 0:
        return boxes
    x, y, w, h = boxes.T
    corners = np.stack([np.stack([x, y], 1), np.stack([x + w, y], 1),
                        np.stack([x, y + h], 1), np.stack([x + w, y + h], 1)], axis=1)  # (N, 4, 2)
    t = corners @ m[:, :2].T + m[:, 2]
    lo, hi = t.min(axis=1), t.max(axis=1)
    return np.concatenate([lo, hi - lo], axis=1)


def _instance_centres(sample: Sample) -> np.ndarray:
    centres = []
    for a in sample.annotations:
        vis = a.visible
        if vis.any() and not a.iscrowd:
            centres.append(a.keypoints[vis, :2].mean(axis=0))
    return np.asarray(centres).reshape(-1, 2)


def augment(image: np.ndarray, sample: Sample, config: AugmentConfig, rng: np.random.Generator,
            train: bool = True) -> tuple[np.ndarray, Sample]:
    """Random geometric + colour augmentation to a `crop_size` square (train) or a plain rescale (eval)."""
    h0, w0 = image.shape[:2]
    if train:
        lo, hi = config.scale_range
        scale = config.base_scale * float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
        angle = float(rng.uniform(-config.rotate_degrees, config.rotate_degrees)) if config.rotate_degrees else 0.0
        flip = bool(rng.random() < config.flip_probability)
    else:
        scale, angle, flip = config.base_scale, 0.0, False
    # pre-shrink with area interpolation (no aliasing), then one warp for the rest
    if scale < 0.8:
        sw, sh = max(1, round(w0 * scale)), max(1, round(h0 * scale))
        image = cv2.resize(image, (sw, sh), interpolation=cv2.INTER_AREA)
        fx, fy = sw / w0, sh / h0  # area resize maps pixel centres as x' = (x + 0.5) f - 0.5
        pre = np.array([[fx, 0, 0.5 * fx - 0.5], [0, fy, 0.5 * fy - 0.5]], dtype=np.float64)
        rest = scale / ((sw / w0 + sh / h0) / 2)
    else:
        pre = np.array([[1.0, 0, 0], [0, 1.0, 0]])
        rest = scale
    h1, w1 = image.shape[:2]
    c = np.array([(w1 - 1) / 2, (h1 - 1) / 2])
    a = np.deg2rad(angle)
    rot = rest * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    if flip:
        rot = rot @ np.array([[-1.0, 0], [0, 1.0]])
    # centre of the transformed image at the origin for now
    m = np.concatenate([rot, (-rot @ c)[:, None]], axis=1)
    if train:
        out_w = out_h = config.crop_size
        half = np.array([out_w - 1, out_h - 1]) / 2
        centres = _instance_centres(sample)
        extent = np.abs(rot) @ np.array([w1 - 1, h1 - 1]) / 2  # half-size of the warped image
        if len(centres) and rng.random() < config.crop_bias:
            src = centres[rng.integers(len(centres))]
            target = _affine((np.r_[src, 1.0] @ np.vstack([pre, [0, 0, 1]]).T)[None, :2], m)[0]
            target = target + rng.uniform(-0.25, 0.25, size=2) * half * 2
        else:
            slack = np.maximum(extent - half, 0)
            target = rng.uniform(-slack, slack) if slack.any() else np.zeros(2)
        # keep the crop inside the warped image where the image is large enough; centre otherwise
        lim = np.maximum(extent - half, 0)
        target = np.clip(target, -lim, lim)
        m[:, 2] += half - target
    else:
        out_w, out_h = max(1, round(w0 * scale)), max(1, round(h0 * scale))
        m[:, 2] += np.array([(out_w - 1) / 2, (out_h - 1) / 2])
    full = m @ np.vstack([pre, [0, 0, 1]])
    out = cv2.warpAffine(image, m, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=PAD_VALUE)
    new_sample = transform_sample(sample, full, scale, flip, out_w, out_h)
    if train and config.jitter > 0:
        out = colour_jitter(out, config.jitter, rng)
    if train and config.blur_probability > 0 and rng.random() < config.blur_probability:
        out = cv2.GaussianBlur(out, (0, 0), float(rng.uniform(0.3, 1.2)))
    return out, new_sample


def colour_jitter(image: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, saturation and a small hue shift (uint8 RGB in and out)."""
    img = image.astype(np.float32)
    brightness = 1.0 + rng.uniform(-strength, strength)
    contrast = 1.0 + rng.uniform(-strength, strength)
    saturation = 1.0 + rng.uniform(-strength, strength)
    gray = img.mean(axis=2, keepdims=True)
    img = gray + (img - gray) * saturation
    mean = img.mean()
    img = (img - mean) * contrast + mean * brightness
    if strength > 0:
        shift = rng.uniform(-0.05, 0.05) * strength * 255 * np.array([1.0, -0.5, -0.5], dtype=np.float32)
        img = img + rng.permutation(shift)
    return np.clip(img, 0, 255).astype(np.uint8)
