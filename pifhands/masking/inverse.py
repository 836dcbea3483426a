"""Inverse masking of one Panoptic sample: loss only inside a padded box around each annotated hand."""
from __future__ import annotations

from typing import Any

import numpy as np

from pifhands.annotations.regions import in_boxes
from pifhands.annotations.sample import Sample
from pifhands.masking.boxes import supervised_boxes
from pifhands.masking.config import MaskConfig
from pifhands.masking.privileged import with_changes

__all__ = ["OutsideBoxesMask", "inverse_mask_sample"]


class OutsideBoxesMask:
    """A (height, width) bool ignore mask that is True outside every box, built only when read.

    Behaves as an array wherever numpy converts it (`np.asarray(mask)`, which the augmentation
    and the encoder do), but stores only the boxes: a Panoptic training set of thousands of
    full-resolution images keeps a few numbers per image instead of a mask each. Pixel (u, v)
    is inside a box x, y, w, h when x <= u <= x + w and y <= v <= y + h, the rule of
    `pifhands.annotations.regions` that the encoder applies to cells.
    """

    def __init__(self, width: int, height: int, boxes: np.ndarray, base: np.ndarray | None = None) -> None:
        if width <= 0 or height <= 0:
            raise ValueError(f"an ignore mask needs the image size, got {width} x {height}")
        self.width, self.height = int(width), int(height)
        self.boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 4)
        self.base = None if base is None else np.asarray(base, dtype=bool)

    shape = property(lambda self: (self.height, self.width))
    ndim = 2
    dtype = np.dtype(bool)

    def inside(self) -> np.ndarray:
        """(height, width) bool: pixels inside at least one box (the supervised ones)."""
        return in_boxes(self.boxes, self.shape)

    def materialize(self) -> np.ndarray:
        mask = ~self.inside()
        if self.base is not None:
            mask |= self.base
        return mask

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        mask = self.materialize()
        return mask if dtype is None else mask.astype(dtype)

    def __getitem__(self, item: Any) -> Any:
        return self.materialize()[item]

    def __repr__(self) -> str:
        return f"OutsideBoxesMask({self.width}x{self.height}, {len(self.boxes)} boxes)"


def inverse_mask_sample(sample: Sample, config: MaskConfig = MaskConfig()) -> Sample:
    """A Panoptic sample whose loss is confined to the boxes around its annotated hands.

    The ignore mask is True outside the padded box of every instance (`supervised_boxes`), and
    `known_types` is made explicit, so every type the source does not annotate stays ignored
    everywhere (in `hand-body-nzl`: everything but the right hand). An image without instances
    is ignored completely.
    """
    boxes = supervised_boxes(sample, config)
    base = None if sample.ignore_mask is None else np.asarray(sample.ignore_mask, dtype=bool)
    mask = OutsideBoxesMask(sample.width, sample.height, boxes, base)
    return with_changes(sample, ignore_mask=mask, known_types=sample.types_known().copy(),
                        extra={"masking": {"strategy": "inverse", "status": "masked",
                                           "supervised_boxes": [[round(float(v), 2) for v in b] for b in boxes]}})
