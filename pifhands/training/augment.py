"""Training augmentations: one affine warp (rescale, rotation, horizontal flip, crop/pad) plus colour jitter.

Geometry is applied to the image, the keypoints, the ignore boxes and the ignore mask together.
A horizontal flip also permutes the keypoint types with the model's flip map (in `hand-body-nzl`
the left hand becomes the right hand). Pixel centres sit at integer coordinates, so a flip maps
x to (W - 1) - x.

Every random draw comes from the `numpy.random.Generator` passed in, so a (seed, epoch, index)
triple reproduces a training sample exactly.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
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
    """Apply the 2x3 affine `m` (source px -> output px) to every geometric part of a sample.

    The copies keep every other field of the annotations and the sample (`outside`, `extra`, ...):
    they are made with `dataclasses.replace`, so a field added later is carried over as well.
    """
    km = get_model(sample.model)
    perm = np.asarray(km.flip, dtype=np.int64) if flip else None
    anns = [_transform_annotation(a, m, scale, perm) for a in sample.annotations]
    mask = None
    if sample.ignore_mask is not None:
        mask = cv2.warpAffine(np.asarray(sample.ignore_mask, dtype=np.uint8), m, (width, height),
                              flags=cv2.INTER_NEAREST, borderValue=0).astype(bool)
    known_types = sample.known_types
    if known_types is not None and perm is not None:
        known_types = np.asarray(known_types, dtype=bool)[perm]
    return replace(sample, width=width, height=height, annotations=anns,
                   ignore_boxes=_box_through(sample.ignore_boxes, m), ignore_mask=mask, known_types=known_types,
                   extra=dict(sample.extra), unlabelled_boxes=_box_through(sample.unlabelled_boxes, m))


def _transform_annotation(a: Annotation, m: np.ndarray, scale: float, perm: np.ndarray | None) -> Annotation:
    """One instance through the affine `m`; `perm` (a flip) permutes the per-keypoint arrays."""
    kps = a.keypoints.copy()
    kps[:, :2] = _affine(kps[:, :2], m)
    known = a.known.copy()
    outside = None if a.outside is None else a.outside.copy()
    if perm is not None:
        kps, known = kps[perm], known[perm]
        outside = None if outside is None else outside[perm]
    bbox = None
    if a.iscrowd or a.bbox is not None:
        bbox = _box_through(a.box()[None], m)[0]
    return replace(a, keypoints=kps, known=known, bbox=bbox, area=a.instance_area() * scale * scale,
                   extra=dict(a.extra), outside=outside)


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
    scale, angle, flip = _draw_geometry(config, rng) if train else (config.base_scale, 0.0, False)
    image, pre, rest = _pre_shrink(image, scale)
    h1, w1 = image.shape[:2]
    rot = _rotation(rest, angle, flip)
    # centre of the transformed image at the origin for now
    m = np.concatenate([rot, (-rot @ np.array([(w1 - 1) / 2, (h1 - 1) / 2]))[:, None]], axis=1)
    if train:
        out_w = out_h = config.crop_size
        m[:, 2] += _crop_offset(sample, config, rng, pre, m, np.abs(rot) @ np.array([w1 - 1, h1 - 1]) / 2)
    else:
        out_w, out_h = max(1, round(w0 * scale)), max(1, round(h0 * scale))
        m[:, 2] += np.array([(out_w - 1) / 2, (out_h - 1) / 2])
    full = m @ np.vstack([pre, [0, 0, 1]])
    out = cv2.warpAffine(image, m, (out_w, out_h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                         borderValue=PAD_VALUE)
    new_sample = transform_sample(sample, full, scale, flip, out_w, out_h)
    if train:
        out = _photometric(out, config, rng)
    return out, new_sample


def _draw_geometry(config: AugmentConfig, rng: np.random.Generator) -> tuple[float, float, bool]:
    """The random scale (log-uniform, times `base_scale`), rotation in degrees and flip of one sample."""
    lo, hi = config.scale_range
    scale = config.base_scale * float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    angle = float(rng.uniform(-config.rotate_degrees, config.rotate_degrees)) if config.rotate_degrees else 0.0
    flip = bool(rng.random() < config.flip_probability)
    return scale, angle, flip


def _pre_shrink(image: np.ndarray, scale: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Below 0.8, shrink with area interpolation first (no aliasing): the image, its 2x3 map and the scale left."""
    if scale >= 0.8:
        return image, np.array([[1.0, 0, 0], [0, 1.0, 0]]), scale
    h0, w0 = image.shape[:2]
    sw, sh = max(1, round(w0 * scale)), max(1, round(h0 * scale))
    image = cv2.resize(image, (sw, sh), interpolation=cv2.INTER_AREA)
    fx, fy = sw / w0, sh / h0  # area resize maps pixel centres as x' = (x + 0.5) f - 0.5
    pre = np.array([[fx, 0, 0.5 * fx - 0.5], [0, fy, 0.5 * fy - 0.5]], dtype=np.float64)
    return image, pre, scale / ((sw / w0 + sh / h0) / 2)


def _rotation(scale: float, angle: float, flip: bool) -> np.ndarray:
    """The 2x2 linear part: scale times rotation by `angle` degrees, after a horizontal mirror if `flip`."""
    a = np.deg2rad(angle)
    rot = scale * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    if flip:
        rot = rot @ np.array([[-1.0, 0], [0, 1.0]])
    return rot


def _crop_offset(sample: Sample, config: AugmentConfig, rng: np.random.Generator, pre: np.ndarray,
                 m: np.ndarray, extent: np.ndarray) -> np.ndarray:
    """Translation that places the crop: on a random instance (`crop_bias`) or anywhere in the image.

    `m` maps the pre-shrunk image with its centre at the origin; `extent` is the half-size of the
    warped image. The crop stays inside the warped image where the image is large enough.
    """
    half = np.array([config.crop_size - 1, config.crop_size - 1]) / 2
    centres = _instance_centres(sample)
    if len(centres) and rng.random() < config.crop_bias:
        src = centres[rng.integers(len(centres))]
        target = _affine((np.r_[src, 1.0] @ np.vstack([pre, [0, 0, 1]]).T)[None, :2], m)[0]
        target = target + rng.uniform(-0.25, 0.25, size=2) * half * 2
    else:
        slack = np.maximum(extent - half, 0)
        target = rng.uniform(-slack, slack) if slack.any() else np.zeros(2)
    lim = np.maximum(extent - half, 0)
    return half - np.clip(target, -lim, lim)


def _photometric(image: np.ndarray, config: AugmentConfig, rng: np.random.Generator) -> np.ndarray:
    """Colour jitter, then an occasional Gaussian blur (training only)."""
    if config.jitter > 0:
        image = colour_jitter(image, config.jitter, rng)
    if config.blur_probability > 0 and rng.random() < config.blur_probability:
        image = cv2.GaussianBlur(image, (0, 0), float(rng.uniform(0.3, 1.2)))
    return image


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
