"""Field metadata: the contract between encoders, heads, losses and the decoder.

Coordinates: field cell (i, j) sits at pixel (j * stride, i * stride); input sizes of
k * stride + 1 make this hold at both borders.

Decoded fields (what the network head returns in every mode, and what the decoder reads),
all positions and lengths in input-image pixels:

- CIF, shape (K, 5, H, W): confidence in [0, 1], x, y (absolute keypoint position),
  b (spread of the position, > 0), s (keypoint scale = instance size * sigma_k).
- CAF, shape (B, 9, H, W): confidence, x1, y1, x2, y2 (absolute positions of both bone ends),
  b1, b2 (spreads), s1, s2 (scales of both ends).

Targets (what the encoders produce, what the losses read):

- CIF: `conf` (K, H, W) with 1 = positive, 0 = negative, NaN = ignored;
  `xy` (K, 2, H, W) absolute keypoint position at positive cells (NaN elsewhere);
  `scale` (K, H, W) at positive cells (NaN elsewhere).
- CAF: `conf` (B, H, W) as above; `xy1`, `xy2` (B, 2, H, W); `scale1`, `scale2` (B, H, W).
"""
from __future__ import annotations

from dataclasses import dataclass, asdict
from typing import Any

import numpy as np

from pifhands.skeletons import KeypointModel

CIF_CHANNELS = ("confidence", "x", "y", "b", "scale")
CAF_CHANNELS = ("confidence", "x1", "y1", "x2", "y2", "b1", "b2", "scale1", "scale2")


@dataclass(frozen=True)
class FieldConfig:
    """Encoder constants shared by training targets and the oracle."""

    stride: int = 8
    cif_radius: float = 1.5      # Chebyshev radius (field cells) of the positive patch around a keypoint
    caf_radius: float = 0.75     # distance (field cells) from the bone line for positive cells
    caf_trim: float = 0.15       # fraction of the bone at each end that is not part of the stencil
    min_scale: float = 1.0       # pixels; floor on keypoint scales
    # occluded keypoints (v = 1): "positive" (CIF positives like visible ones) or "ignore" (their
    # CIF patch is ignored: no confidence target, no regression; bones still end at them)
    occluded: str = "positive"

    def __post_init__(self) -> None:
        if self.occluded not in ("positive", "ignore"):
            raise ValueError(f"fields.occluded must be 'positive' or 'ignore', not {self.occluded!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def field_shape(width: int, height: int, stride: int) -> tuple[int, int]:
    """(H, W) of the field grid for an input image of this size."""
    return (height - 1) // stride + 1, (width - 1) // stride + 1


def keypoint_scales(model: KeypointModel, instance_scale: float, min_scale: float = 1.0) -> np.ndarray:
    """Per-keypoint scale (pixels) of an instance of the given size (sqrt of its area)."""
    return np.maximum(instance_scale * model.sigmas_array(), min_scale)
