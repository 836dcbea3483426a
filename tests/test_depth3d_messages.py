"""The 3D lines of `eval` never contradict each other: a variant with nothing to score says why, not
'0 missed' beside another variant's misses."""
from __future__ import annotations

import numpy as np

from pifhands.evaluation.depth3d import format_3d
from pifhands.evaluation.metrics3d import pose3d_metrics


def test_nothing_lifted_reads_the_same_in_every_variant():
    rng = np.random.default_rng(0)
    gt = rng.normal(0.0, 40.0, (4, 21, 3)) + [0.0, 0.0, 600.0]
    pred = np.full_like(gt, np.nan)
    metrics = pose3d_metrics(pred, gt, np.ones((4, 21), bool), root_fn=lambda p: p[:, 0])
    line = format_3d({"model": "hand", "n_instances": 4, "parts": {"hand": metrics}}).splitlines()[1]
    assert "absolute: no joint lifted (84 of 84 joints missed)" in line
    assert "procrustes: not scored (no instance with at least 3 lifted joints to align)" in line
    assert "0 missed" not in line
