"""Step 4, second part, and step 5: instance scores, keypoint NMS, thresholds, the fitted pose.

`scored_annotations` takes the (merged) instances of one image to the decoder's output: scores
them, suppresses keypoints that sit on a better instance's, applies the keypoint and instance
thresholds and, with `force_complete`, places the joints never reached where the reference
pose fitted to the found ones puts them.
"""
from __future__ import annotations

import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.decoder.config import FIT_MIN_JOINTS, DecoderConfig
from pifhands.decoder.skeleton import SkeletonTables


def scored_annotations(data: np.ndarray, scales: np.ndarray, skeleton: SkeletonTables, config: DecoderConfig,
                       extent: tuple[float, float], keep_all: bool = False) -> list[Annotation]:
    """(N, K, 3) keypoints and (N, K) scales of one image as Annotations above the thresholds, best first.

    `keep_all` keeps every instance above the thresholds instead of the `max_instances` best.
    """
    weight, factor = expected_weight(data, extent, skeleton)
    fitted = fit_pose(data, data[:, :, 2] > 0, skeleton.pose) if config.force_complete else None
    score = instance_scores(data[:, :, 2], skeleton.weights, weight, factor)
    order = np.argsort(-score, kind="stable")
    data, scales, weight, factor = data[order], scales[order], weight[order], factor[order]
    if config.nms and len(data) > 1:
        keypoint_nms(data, scales, config.occupancy_min_radius)
    conf = data[:, :, 2]
    conf[conf < config.keypoint_threshold] = 0.0
    score = instance_scores(conf, skeleton.weights, weight, factor)
    keep = np.nonzero(score >= max(config.instance_threshold, 1e-12))[0]
    keep = keep[np.argsort(-score[keep], kind="stable")]
    if not keep_all:
        keep = keep[:config.max_instances]
    out = []
    for n in keep:
        kps = data[n].copy()
        if fitted is not None:
            missing = (kps[:, 0] == 0) & (kps[:, 1] == 0)
            kps[missing, 0] = fitted[order[n], missing].real
            kps[missing, 1] = fitted[order[n], missing].imag
        out.append(Annotation(model=skeleton.name, keypoints=kps, score=float(score[n]),
                              extra={"scales": [round(float(s), 3) for s in scales[n]]}))
    return out


def instance_scores(conf: np.ndarray, weights: np.ndarray, weight: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """Score-weighted mean confidence over the expected joints, times the small-instance factor."""
    return (conf * weights).sum(axis=1) / weight * factor


def expected_weight(data: np.ndarray, extent: tuple[float, float],
                    skeleton: SkeletonTables) -> tuple[np.ndarray, np.ndarray]:
    """Per instance: score weight of the joints that should be in the image, and the small-instance factor.

    Expected are the joints found inside the image, and the missing ones whose nearest found joint
    along the skeleton is inside it; joints found outside it with a reliable confidence count too
    (a score is a mean confidence, at most the best joint's); the factor is min(1, reliable joints / FIT_MIN_JOINTS).
    """
    # every joint reached has a position, also off-frame ones whose confidence is ~0 (there is
    # no CIF evidence outside the image)
    found = data[:, :, 2] > 0
    reliable = data[:, :, 2] > 1e-3
    width, height = extent
    x, y = data[:, :, 0], data[:, :, 1]
    inside = found & (x >= 0) & (x <= width) & (y >= 0) & (y <= height)
    # a missing joint is expected in the image when the found joint nearest to it along the
    # skeleton is (an arm that leaves the frame takes its hand along; a finger does not)
    hops = np.where(found[:, None, :], skeleton.hops[None], np.inf)  # (N, K, K): joint -> found joint
    nearest = np.argmin(hops, axis=2)  # (N, K)
    expected = np.take_along_axis(inside, nearest, axis=1)
    expected |= inside
    # joints found outside the image with a reliable confidence count as well, so that a score is
    # a mean and never exceeds the best confidence (an instance found only off-frame included)
    counted = expected | reliable
    weight = (counted * skeleton.weights).sum(axis=1)
    weight = np.where(weight > 0, weight, (found * skeleton.weights).sum(axis=1))
    weight = np.maximum(weight, 1e-9)
    factor = np.minimum(1.0, reliable.sum(axis=1) / FIT_MIN_JOINTS)
    return weight, factor


def fit_pose(data: np.ndarray, found: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(N, K) complex positions of the reference pose fitted (rotation, scale, shift) to the found joints.

    Instances with fewer than two joints get their found positions and NaN elsewhere.
    """
    p = pose[:, 0] + 1j * pose[:, 1]  # (K,)
    q = data[:, :, 0] + 1j * data[:, :, 1]  # (N, K)
    m = found.astype(np.float64)
    n = np.maximum(m.sum(axis=1, keepdims=True), 1.0)
    pc = (m * p).sum(axis=1, keepdims=True) / n
    qc = (m * q).sum(axis=1, keepdims=True) / n
    num = (m * (q - qc) * np.conj(p - pc)).sum(axis=1, keepdims=True)
    den = (m * np.abs(p - pc) ** 2).sum(axis=1, keepdims=True)
    a = np.where(den > 0, num / np.maximum(den, 1e-12), 0.0)
    fitted = a * (p - pc) + qc
    few = found.sum(axis=1) < 2
    fitted[few] = np.where(found[few], q[few], np.nan + 0j)
    return np.where(found, q, fitted)


def keypoint_nms(data: np.ndarray, scales: np.ndarray, min_radius: float) -> None:
    """Zero keypoints that sit on the same-type keypoint of a higher-scoring instance (in place).

    Instances come best first; a keypoint covers those within its scale (at least `min_radius`).
    """
    conf = data[:, :, 2]
    n, k = conf.shape
    alive = conf > 0  # (N, K); suppressed keypoints still suppress lower ones, as they stand
    radius2 = np.maximum(scales, min_radius) ** 2
    above = np.tri(n, k=-1, dtype=bool)[:, :, None]  # [j, i]: i ranks above j
    suppressed = np.zeros_like(alive)
    step = max(1, _NMS_CHUNK // max(n * n, 1))  # types per batch, to bound the (N, N, types) arrays
    for t0 in range(0, k, step):
        t = slice(t0, t0 + step)
        xy = data[:, t, :2]
        d2 = ((xy[:, None] - xy[None, :]) ** 2).sum(axis=3)  # [j, i, type]
        near = (d2 < radius2[None, :, t]) & alive[None, :, t] & above
        suppressed[:, t] = near.any(axis=1) & alive[:, t]
    conf[suppressed] = 0.0


#: elements of the pairwise arrays keypoint NMS builds at once
_NMS_CHUNK = 1 << 20
