"""What the lifter sees and predicts: 2D keypoints centred and scaled, 3D root-relative over a reference bone.

- Input per joint: (x, y, present, side). (x, y) = (uv - palm centre) / s, the palm centre
  0.5 (wrist + middle MCP) in the image and s the RMS distance of the present joints from it;
  absent joints are (0, 0, 0); side is +1 for a right hand, -1 for a left one.
- Output per joint: (X - palm centre) / |middle MCP - wrist| in 3D (the reference bone).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pifhands.skeletons import KeypointModel


@dataclass(frozen=True)
class HandIndex:
    """Model indices of the joints the normalisation uses."""

    wrist: int
    middle1: int

    @classmethod
    def of(cls, model: KeypointModel) -> "HandIndex":
        """The palm joints (wrist, middle MCP) of the model's first hand, as its anatomy gives them."""
        hands = model.hands()
        if not hands:
            raise ValueError(f"keypoint model {model.name!r} has no hand")
        return cls(*hands[0].palm)


def input_features(uv: np.ndarray, present: np.ndarray, side: np.ndarray, idx: HandIndex) -> np.ndarray:
    """(N, K, 2) pixels, (N, K) bool, (N,) +-1 -> (N, K, 4) float32 features (see module doc)."""
    uv = np.asarray(uv, dtype=np.float64)
    present = np.asarray(present, dtype=bool) & np.isfinite(uv).all(axis=-1)
    root = 0.5 * (uv[:, idx.wrist] + uv[:, idx.middle1])
    c = np.where(present[..., None], uv - root[:, None], 0.0)
    count = np.maximum(present.sum(axis=1), 1)
    s = np.sqrt((c ** 2).sum(axis=(1, 2)) / count)
    s = np.where(s > 1e-9, s, 1.0)
    xy = c / s[:, None, None]
    side_col = np.broadcast_to(np.asarray(side, dtype=np.float64)[:, None, None], present.shape + (1,))
    return np.concatenate([xy, present[..., None].astype(np.float64), side_col], axis=-1).astype(np.float32)


def centre_on_palm(pred, idx: HandIndex):
    """Predictions (N, K, 3), numpy or torch, moved so that their own palm centre is at the origin."""
    return pred - 0.5 * (pred[:, idx.wrist:idx.wrist + 1] + pred[:, idx.middle1:idx.middle1 + 1])


def reference_bone(joints: np.ndarray, idx: HandIndex) -> np.ndarray:
    """(N,) length of wrist -> middle MCP in 3D."""
    return np.linalg.norm(joints[:, idx.middle1] - joints[:, idx.wrist], axis=-1)


def targets(joints: np.ndarray, idx: HandIndex) -> np.ndarray:
    """(N, K, 3) camera-frame joints -> root-relative joints over the reference bone (float32)."""
    root = 0.5 * (joints[:, idx.wrist] + joints[:, idx.middle1])
    return ((joints - root[:, None]) / reference_bone(joints, idx)[:, None, None]).astype(np.float32)
