"""Crop geometry: a square around a hand, the affine map into a fixed-size crop and back.

Coordinates follow the annotations' convention (integer values at pixel centres), which is
also OpenCV's for `warpAffine`, so a point maps with the same matrix the pixels move with.
"""
from __future__ import annotations

import cv2
import numpy as np

from pifhands._util.image_io import PAD_VALUE  # outside the image, as the scene network pads


def joint_square(xy: np.ndarray, valid: np.ndarray, min_side: float) -> np.ndarray | None:
    """(cx, cy, side) of the square around the valid joints' box; None with fewer than two."""
    pts = np.asarray(xy, dtype=np.float64)[np.asarray(valid, dtype=bool)]
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 2:
        return None
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2
    return np.array([centre[0], centre[1], max(float((hi - lo).max()), min_side)])


def crop_matrices(squares: np.ndarray, crop_size: int, box_fraction: float) -> np.ndarray:
    """(N, 2, 3) affine maps from image pixels into crops where each square fills `box_fraction`."""
    squares = np.asarray(squares, dtype=np.float64).reshape(-1, 3)
    k = crop_size * box_fraction / squares[:, 2]
    half = (crop_size - 1) / 2
    m = np.zeros((len(squares), 2, 3))
    m[:, 0, 0] = k
    m[:, 1, 1] = k
    m[:, 0, 2] = half - k * squares[:, 0]
    m[:, 1, 2] = half - k * squares[:, 1]
    return m


def invert(m: np.ndarray) -> np.ndarray:
    """Inverse of (N, 2, 3) affine maps."""
    full = np.zeros((len(m), 3, 3))
    full[:, :2] = m
    full[:, 2, 2] = 1.0
    return np.linalg.inv(full)[:, :2]


def apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, K, 2) through maps (N, 2, 3)."""
    return np.einsum("nij,nkj->nki", m[:, :, :2], points) + m[:, None, :, 2]


def cut(image: np.ndarray, m: np.ndarray, crop_size: int) -> np.ndarray:
    """(N, S, S, 3) uint8 crops of an RGB image through maps (N, 2, 3); grey outside the image."""
    out = np.empty((len(m), crop_size, crop_size, 3), dtype=np.uint8)
    for i, mi in enumerate(m):  # one warp per crop: a few per image
        # shrinking by more than ~1.5x: warp at f times the size, then area-average (no aliasing)
        f = int(min(4, np.floor(1.0 / max(abs(np.linalg.det(mi[:, :2])) ** 0.5, 1e-6))))
        if f >= 2:
            mf = mi * f
            mf[:, 2] += (f - 1) / 2
            big = cv2.warpAffine(image, mf, (crop_size * f, crop_size * f), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_CONSTANT, borderValue=PAD_VALUE)
            out[i] = cv2.resize(big, (crop_size, crop_size), interpolation=cv2.INTER_AREA)
        else:
            out[i] = cv2.warpAffine(image, mi, (crop_size, crop_size), flags=cv2.INTER_LINEAR,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=PAD_VALUE)
    return out
