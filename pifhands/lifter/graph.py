"""The lifter's graph: adjacency from a keypoint model's bones, and its symmetric normalisation."""
from __future__ import annotations

import numpy as np

from pifhands.skeletons import KeypointModel


def adjacency(model: KeypointModel) -> np.ndarray:
    """(K, K) 0/1 matrix: 1 where a bone joins two keypoints (either direction), 0 elsewhere (no self loops)."""
    k = model.n_keypoints
    a = np.zeros((k, k))
    if model.bones:
        bones = np.asarray(model.bones, dtype=np.int64)
        a[bones[:, 0], bones[:, 1]] = 1.0
        a[bones[:, 1], bones[:, 0]] = 1.0
    return a


def normalised_adjacency(a: np.ndarray) -> np.ndarray:
    """D^-1/2 (A + I) D^-1/2, the degree D counted with the self loop."""
    a = a + np.eye(len(a))
    d = 1.0 / np.sqrt(a.sum(axis=1))
    return a * d[:, None] * d[None, :]
