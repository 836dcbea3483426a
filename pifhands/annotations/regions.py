"""Ignore regions as boolean grids: the one rasteriser of boxes and masks, for pixels and field cells.

A grid of shape (rows, cols) with stride s places cell (i, j) at pixel (u, v) = (j * s, i * s);
stride 1 is the pixel grid itself. A cell lies in an x, y, w, h box when x <= u <= x + w and
y <= v <= y + h (both edges included, fractional boxes allowed, boxes may reach outside the
image). A (height, width) mask is read at each cell's pixel, clamped to the mask's last row and
column. The encoder (`fields.encoder`) and the masking strategies (`masking`) both rasterise here,
so a region that is ignored in training is the region the figures show.

    >>> in_boxes(np.array([[0.5, 0.0, 2.0, 1.0]]), (2, 4)).astype(int).tolist()
    [[0, 1, 1, 0], [0, 1, 1, 0]]
    >>> in_boxes(np.array([[0.5, 0.0, 2.0, 1.0]]), (1, 2), stride=2).astype(int).tolist()
    [[0, 1]]
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["cell_positions", "in_boxes", "mask_at_cells", "ignored_region"]


def cell_positions(grid_shape: tuple[int, int], stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (rows' v, columns' u) of the cells of a grid with this stride."""
    rows, cols = grid_shape
    return np.arange(rows) * stride, np.arange(cols) * stride


def in_boxes(boxes: np.ndarray, grid_shape: tuple[int, int], stride: int = 1) -> np.ndarray:
    """(rows, cols) bool: cells whose pixel position lies in at least one x, y, w, h box."""
    boxes = np.asarray(boxes).reshape(-1, 4)
    v, u = cell_positions(grid_shape, stride)
    x, y = boxes[:, 0:1], boxes[:, 1:2]
    cols = (u[None, :] >= x) & (u[None, :] <= x + boxes[:, 2:3])  # (N, cols)
    rows = (v[None, :] >= y) & (v[None, :] <= y + boxes[:, 3:4])  # (N, rows)
    # a cell is inside when some box holds both its row and its column: a product over the boxes
    hits = rows.T.astype(np.float32) @ cols.astype(np.float32)
    return hits > 0


def mask_at_cells(mask: Any, grid_shape: tuple[int, int], stride: int = 1) -> np.ndarray:
    """(rows, cols) bool: a (height, width) mask read at each cell's pixel (clamped to the mask's edge)."""
    mask = np.asarray(mask, dtype=bool)
    mh, mw = mask.shape
    v, u = cell_positions(grid_shape, stride)
    return mask[np.ix_(np.clip(v, 0, mh - 1), np.clip(u, 0, mw - 1))]


def ignored_region(boxes: np.ndarray, mask: Any | None, grid_shape: tuple[int, int], stride: int = 1) -> np.ndarray:
    """(rows, cols) bool: cells in any box or set in the mask (None: no mask)."""
    region = in_boxes(boxes, grid_shape, stride)
    if mask is not None:
        region |= mask_at_cells(mask, grid_shape, stride)
    return region
