"""A depth map to a point cloud: every valid pixel back-projected through the intrinsics, vectorised."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pifhands.depth.camera import Intrinsics, back_project


@dataclass
class Cloud:
    """Camera-frame points (N, 3) mm and the pixel (N, 2) int column, row each came from."""

    points: np.ndarray
    pixels: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    def subset(self, mask: np.ndarray) -> "Cloud":
        return Cloud(self.points[mask], self.pixels[mask])


def depth_to_cloud(depth_mm: np.ndarray, intr: Intrinsics,
                   box: tuple[int, int, int, int] | None = None) -> Cloud:
    """The valid pixels of a depth map (mm, NaN = no reading) as 3D points; `box` (x0, y0, x1, y1),
    inclusive, limits it to a window of the map."""
    depth = np.asarray(depth_mm, dtype=np.float64)
    if depth.ndim != 2:
        raise ValueError(f"a depth map is 2D, got shape {depth.shape}")
    h, w = depth.shape
    x0, y0, x1, y1 = (0, 0, w - 1, h - 1) if box is None else box
    x0, y0, x1, y1 = max(int(x0), 0), max(int(y0), 0), min(int(x1), w - 1), min(int(y1), h - 1)
    if x1 < x0 or y1 < y0:
        return Cloud(np.zeros((0, 3)), np.zeros((0, 2), np.int64))
    window = depth[y0:y1 + 1, x0:x1 + 1]
    rows, cols = np.nonzero(np.isfinite(window) & (window > 0))
    z = window[rows, cols]
    pixels = np.stack([cols + x0, rows + y0], axis=1).astype(np.int64)
    return Cloud(back_project(pixels.astype(np.float64), z, intr), pixels)
