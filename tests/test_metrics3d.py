"""3D metrics against a separately written plain-loop computation on fixed arrays."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from pifhands.evaluation.metrics3d import palm_centre_fn, palm_centre_indices, pose3d_metrics


def _fixed_arrays():
    rng = np.random.default_rng(1234)
    n, k = 7, 21
    gt = rng.normal(0, 40, (n, k, 3)) + np.array([0, 0, 600.0])
    rot = Rotation.from_rotvec(rng.normal(0, 0.3, (n, 3))).as_matrix()
    pred = 1.1 * np.einsum("nij,nkj->nki", rot, gt - gt.mean(1, keepdims=True)) + gt.mean(1, keepdims=True) \
        + rng.normal(0, 8, (n, k, 3)) + np.array([5.0, -3.0, 20.0])
    valid = rng.random((n, k)) > 0.15
    valid[3] = False                       # an instance without ground truth
    valid[4, :] = False
    valid[4, [0, 9]] = True                # root only: too few joints for Procrustes
    valid[5, 9] = False                    # no middle MCP: no root-relative figure
    pred[2, 5] = np.nan                    # a valid joint not predicted: missed
    return pred, gt, valid


def _loop_errors(pred, gt, valid, variant, wrist, middle):
    """Per (instance, joint) errors, one at a time: None = not counted, inf = missed."""
    n, k, _ = gt.shape
    out = [[None] * k for _ in range(n)]
    for i in range(n):
        joints = [j for j in range(k) if valid[i, j]]
        if variant == "absolute":
            for j in joints:
                d = pred[i, j] - gt[i, j]
                out[i][j] = math.sqrt(sum(x * x for x in d)) if np.all(np.isfinite(d)) else math.inf
        elif variant == "root_relative":
            if not (valid[i, wrist] and valid[i, middle]):
                continue
            g_root = [(gt[i, wrist, c] + gt[i, middle, c]) / 2 for c in range(3)]
            p_root = [(pred[i, wrist, c] + pred[i, middle, c]) / 2 for c in range(3)]
            for j in joints:
                d = [(pred[i, j, c] - p_root[c]) - (gt[i, j, c] - g_root[c]) for c in range(3)]
                out[i][j] = math.sqrt(sum(x * x for x in d)) if all(math.isfinite(x) for x in d) else math.inf
        else:  # procrustes: Kabsch through scipy's align_vectors, then the least-squares scale
            used = [j for j in joints if np.all(np.isfinite(pred[i, j]))]
            if len(used) < 3:
                continue
            p = pred[i, used]
            g = gt[i, used]
            pm, gm = p.mean(0), g.mean(0)
            r, _ = Rotation.align_vectors(g - gm, p - pm)
            rp = r.apply(p - pm)
            s = float(np.sum(rp * (g - gm)) / np.sum((p - pm) ** 2))
            for j in joints:
                if not np.all(np.isfinite(pred[i, j])):
                    out[i][j] = math.inf
                    continue
                a = s * r.apply(pred[i, j] - pm) + gm
                out[i][j] = float(np.linalg.norm(a - gt[i, j]))
    return out


def _loop_summary(errs, thresholds):
    flat = [e for row in errs for e in row if e is not None and math.isfinite(e)]
    k = len(errs[0])
    aucs, curve = [], [0.0] * len(thresholds)
    used = 0
    for j in range(k):
        col = [row[j] for row in errs if row[j] is not None]
        if not col:
            continue
        used += 1
        pck = [sum(1 for e in col if e <= t) / len(col) for t in thresholds]
        area = 0.0
        for a in range(len(thresholds) - 1):
            area += (pck[a] + pck[a + 1]) / 2 * (thresholds[a + 1] - thresholds[a])
        aucs.append(area / (thresholds[-1] - thresholds[0]))
        curve = [c + p for c, p in zip(curve, pck)]
    return sum(flat) / len(flat), sum(aucs) / len(aucs), [c / used for c in curve]


@pytest.mark.parametrize("variant", ["absolute", "root_relative", "procrustes"])
def test_metrics_equal_a_plain_loop(variant):
    pred, gt, valid = _fixed_arrays()
    wrist, middle = palm_centre_indices("hand")
    assert (wrist, middle) == (0, 9)
    got = pose3d_metrics(pred, gt, valid, root_fn=palm_centre_fn("hand"))[variant]
    errs = _loop_errors(pred, gt, valid, variant, wrist, middle)
    for name, lo in (("0_50", 0.0), ("20_50", 20.0)):
        thresholds = [lo + (50.0 - lo) * i / 19 for i in range(20)]
        mpjpe, auc, curve = _loop_summary(errs, thresholds)
        assert got["mpjpe"] == pytest.approx(mpjpe, rel=1e-9)
        assert got["auc"][name] == pytest.approx(auc, rel=1e-9)
        assert got["pck"][name]["pck"] == pytest.approx(curve, rel=1e-9)
    n_counted = sum(1 for row in errs for e in row if e is not None)
    assert got["n_joints"] == n_counted
    assert got["n_missed"] == sum(1 for row in errs for e in row if e is not None and math.isinf(e))
    assert got["n_instances"] == sum(1 for row in errs if any(e is not None for e in row))


def test_exact_and_similar_predictions():
    _, gt, valid = _fixed_arrays()
    root = palm_centre_fn("hand")
    same = pose3d_metrics(gt, gt, valid, root_fn=root)
    assert same["absolute"]["mpjpe"] == 0.0 and same["absolute"]["auc"]["0_50"] == pytest.approx(1.0)
    # a scaled, rotated, shifted copy: Procrustes undoes it, root-relative does not
    rot = Rotation.from_rotvec([0.2, -0.4, 0.1]).as_matrix()
    moved = 0.8 * gt @ rot.T + np.array([10.0, 20.0, 30.0])
    m = pose3d_metrics(moved, gt, valid, root_fn=root)
    assert m["procrustes"]["mpjpe"] < 1e-6
    assert m["root_relative"]["mpjpe"] > 10.0
    # a pure translation is all the absolute error and none of the root-relative error
    shifted = gt + np.array([3.0, 4.0, 0.0])
    t = pose3d_metrics(shifted, gt, valid, root_fn=root)
    assert t["absolute"]["mpjpe"] == pytest.approx(5.0)
    assert t["root_relative"]["mpjpe"] == pytest.approx(0.0, abs=1e-9)


def test_a_mirror_is_not_aligned_away():
    _, gt, valid = _fixed_arrays()
    mirrored = gt * np.array([-1.0, 1.0, 1.0])
    assert pose3d_metrics(mirrored, gt, valid)["procrustes"]["mpjpe"] > 5.0


def test_shape_errors():
    with pytest.raises(ValueError):
        pose3d_metrics(np.zeros((2, 21, 3)), np.zeros((2, 21, 2)), np.ones((2, 21), bool))
