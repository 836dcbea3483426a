"""The one rasteriser of ignore regions (annotations.regions): boxes and masks on pixel and cell grids."""
from __future__ import annotations

import numpy as np
import pytest

from pifhands.annotations.regions import ignored_region, in_boxes, mask_at_cells
from pifhands.annotations.sample import Sample
from pifhands.fields.encoder import _cell_ignore_mask, encode_sample
from pifhands.fields.meta import FieldConfig, field_shape
from pifhands.masking.inspection import ignored_pixels
from pifhands.masking.inverse import OutsideBoxesMask


def _reference(boxes: np.ndarray, grid_shape: tuple[int, int], stride: int) -> np.ndarray:
    """Cell by cell: x <= u <= x + w and y <= v <= y + h for some box."""
    out = np.zeros(grid_shape, dtype=bool)
    for i in range(grid_shape[0]):
        for j in range(grid_shape[1]):
            u, v = j * stride, i * stride
            out[i, j] = any(x <= u <= x + w and y <= v <= y + h for x, y, w, h in boxes)
    return out


def test_fractional_boxes_include_both_edges():
    grid = in_boxes(np.array([[0.5, 0.0, 2.0, 1.0]]), (3, 5))
    assert grid.astype(int).tolist() == [[0, 1, 1, 0, 0], [0, 1, 1, 0, 0], [0, 0, 0, 0, 0]]
    # an edge exactly on a pixel is inside; a hair short of it is not
    assert in_boxes(np.array([[1.0, 1.0, 2.0, 0.0]]), (3, 5))[1].tolist() == [False, True, True, True, False]
    assert not in_boxes(np.array([[1.0001, 0.0, 0.9998, 2.0]]), (3, 5)).any()
    assert not in_boxes(np.zeros((0, 4)), (3, 5)).any()


def test_boxes_partly_or_wholly_outside_the_image():
    grid = in_boxes(np.array([[-3.2, -1.0, 5.0, 2.5], [4.5, 2.0, 100.0, 100.0], [-50, -50, 10, 10]]), (4, 6))
    expected = np.zeros((4, 6), dtype=bool)
    expected[:2, :2] = True  # u <= 1.8, v <= 1.5
    expected[2:, 5] = True  # u >= 4.5, v >= 2
    assert np.array_equal(grid, expected)


@pytest.mark.parametrize("seed", range(6))
def test_matches_the_cell_by_cell_rule(seed):
    rng = np.random.default_rng(seed)
    stride = int(rng.choice([1, 2, 4, 8]))
    grid = (int(rng.integers(1, 14)), int(rng.integers(1, 14)))
    boxes = np.c_[rng.uniform(-20, 60, 5), rng.uniform(-20, 60, 5), rng.uniform(0, 40, 5), rng.uniform(0, 40, 5)]
    boxes[::2] = np.round(boxes[::2])
    assert np.array_equal(in_boxes(boxes, grid, stride), _reference(boxes, grid, stride))


@pytest.mark.parametrize("stride", [1, 2, 4, 8, 16])
def test_cells_are_the_pixels_at_their_positions(stride):
    rng = np.random.default_rng(stride)
    h, w = 83, 121
    boxes = np.c_[rng.uniform(-30, w, 6), rng.uniform(-30, h, 6), rng.uniform(0, 50, 6), rng.uniform(0, 50, 6)]
    mask = rng.random((h, w)) < 0.1
    pixels = ignored_region(boxes, mask, (h, w))
    grid = field_shape(w, h, stride)
    assert np.array_equal(ignored_region(boxes, mask, grid, stride), pixels[::stride, ::stride][: grid[0], : grid[1]])
    # the encoder's cells and the pixels masking reports agree on a sample
    sample = Sample(1, "x.jpg", w, h, "hand", [], ignore_boxes=boxes, ignore_mask=mask)
    assert np.array_equal(_cell_ignore_mask(sample, h, w, stride, grid), ignored_pixels(sample)[::stride, ::stride])


def test_masks_are_read_clamped_to_their_edge():
    mask = np.zeros((3, 4), dtype=bool)
    mask[2, 3] = True
    cells = mask_at_cells(mask, (3, 3), stride=2)  # positions 0, 2, 4: 4 reads the last row / column
    assert cells.astype(int).tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 1]]


def test_inverse_mask_encoder_and_pixels_share_the_rule():
    boxes = np.array([[10.5, 7.25, 30.0, 20.0], [-5.0, 40.0, 12.0, 30.0]])
    mask = OutsideBoxesMask(64, 56, boxes)
    assert np.array_equal(mask.inside(), in_boxes(boxes, (56, 64)))
    sample = Sample(1, "x.jpg", 64, 56, "hand", [], ignore_mask=mask)
    config = FieldConfig()
    conf = encode_sample(sample, config=config).cif_conf[0]
    s = config.stride
    assert np.array_equal(np.isnan(conf), ~mask.inside()[::s, ::s][: conf.shape[0], : conf.shape[1]])
