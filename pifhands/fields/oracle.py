"""Oracle fields: ground-truth targets turned into the network's decoded-field layout.

`targets_to_fields` is what a perfect network would output (optionally with a documented noise
model); `canvas_size` is the image size to encode a sample on when its source states none.
"""
from __future__ import annotations

import numpy as np

from pifhands.annotations.sample import Sample
from pifhands.fields.encoder import Targets


def canvas_size(sample: Sample, stride: int) -> tuple[int, int]:
    """Image size to encode on: the sample's, grown to hold all its labelled keypoints when the
    source does not state a size (e.g. MPII's per-person validation file)."""
    width, height = sample.width, sample.height
    for a in sample.annotations:
        xy = a.keypoints[a.visible, :2]
        if len(xy):
            width = max(width, int(np.ceil(xy[:, 0].max())) + 2)
            height = max(height, int(np.ceil(xy[:, 1].max())) + 2)
    # k * stride + 1 keeps the field grid aligned with both borders
    return (-(-(width - 1) // stride) * stride + 1, -(-(height - 1) // stride) * stride + 1)


def targets_to_fields(targets: Targets, stride: int, spread: float = 1.0, rng: np.random.Generator | None = None,
                      noise: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Turn targets into decoded-field arrays (the oracle), optionally with noise of strength `noise`.

    Noise model, per unit of strength: confidence speckle (10 % of cells get U(0, 0.5 * noise)),
    a background level of 0.05 * noise everywhere, positive confidences scaled by
    U(1 - 0.3 * noise, 1), and position jitter of 0.3 * noise * keypoint scale (at least
    0.5 * noise px).
    """
    cif_conf = np.nan_to_num(targets.cif_conf, nan=0.0).astype(np.float32)
    caf_conf = np.nan_to_num(targets.caf_conf, nan=0.0).astype(np.float32)
    k, gh, gw = cif_conf.shape
    b = caf_conf.shape[0]
    # cells without a target point at themselves, as an untrained head would
    gy, gx = (np.mgrid[0:gh, 0:gw] * stride).astype(np.float32)

    def filled(values: np.ndarray, default: np.ndarray | float) -> np.ndarray:
        return np.where(np.isfinite(values), values, default).astype(np.float32)

    cif = np.empty((k, 5, gh, gw), dtype=np.float32)
    cif[:, 0] = cif_conf
    cif[:, 1] = filled(targets.cif_xy[:, 0], gx)
    cif[:, 2] = filled(targets.cif_xy[:, 1], gy)
    cif[:, 3] = spread
    cif[:, 4] = filled(targets.cif_scale, 1.0)
    caf = np.empty((b, 9, gh, gw), dtype=np.float32)
    caf[:, 0] = caf_conf
    caf[:, 1] = filled(targets.caf_xy1[:, 0], gx)
    caf[:, 2] = filled(targets.caf_xy1[:, 1], gy)
    caf[:, 3] = filled(targets.caf_xy2[:, 0], gx)
    caf[:, 4] = filled(targets.caf_xy2[:, 1], gy)
    caf[:, 5:7] = spread
    caf[:, 7] = filled(targets.caf_scale1, 1.0)
    caf[:, 8] = filled(targets.caf_scale2, 1.0)
    if noise > 0:
        rng = rng or np.random.default_rng(0)
        _add_noise(cif, caf, noise, rng)
    return cif, caf


def _add_noise(cif: np.ndarray, caf: np.ndarray, strength: float, rng: np.random.Generator) -> None:
    for field, scale_channels, xy_channels in ((cif, (4,), ((1, 2),)), (caf, (7, 8), ((1, 2), (3, 4)))):
        conf = field[:, 0]
        positive = conf > 0
        conf[positive] *= rng.uniform(1.0 - 0.3 * strength, 1.0, size=int(positive.sum())).astype(np.float32)
        speckle = rng.random(conf.shape) < 0.1
        conf[speckle] = np.maximum(conf[speckle],
                                   rng.uniform(0, 0.5 * strength, size=int(speckle.sum())).astype(np.float32))
        np.maximum(conf, 0.05 * strength, out=conf)
        for (cx, cy), sc in zip(xy_channels, scale_channels):
            sigma = np.maximum(0.3 * strength * field[:, sc], 0.5 * strength)
            field[:, cx] += (rng.standard_normal(sigma.shape) * sigma).astype(np.float32)
            field[:, cy] += (rng.standard_normal(sigma.shape) * sigma).astype(np.float32)
