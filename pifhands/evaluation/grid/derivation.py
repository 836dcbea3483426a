"""One decoding at instance and keypoint thresholds 0 serves every pair of them (see the package docstring)."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.skeletons import KeypointModel, get_model


def derive(annotations: Sequence[Annotation], instance_threshold: float, keypoint_threshold: float,
           model: KeypointModel | str, max_instances: int = 100) -> list[Annotation]:
    """The instances a decoding with these two thresholds returns, from the decoding of the same
    fields with both thresholds at 0 (see the package docstring); new Annotation objects."""
    km = get_model(model)
    w = np.asarray(km.score_weights, dtype=np.float64)
    scored = []
    for a in annotations:
        conf = a.keypoints[:, 2]
        total = float((conf * w).sum())
        if total <= 0.0:
            continue
        kept = conf >= keypoint_threshold
        score = a.score * float((conf * kept * w).sum()) / total
        if score < max(instance_threshold, 1e-12):
            continue
        scored.append((score, a, kept))
    order = sorted(range(len(scored)), key=lambda n: -scored[n][0])[:max_instances]
    out = []
    for n in order:
        score, a, kept = scored[n]
        b = a.copy()
        b.keypoints[~kept, 2] = 0.0
        b.score = score
        out.append(b)
    return out
