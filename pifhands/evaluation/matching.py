"""One-to-one pairing of predicted instances with ground-truth instances by OKS, greedily by score.

Rule (docs/evaluation.md): predictions are visited from the highest score down (equal scores keep
their input order); each takes the not yet paired ground-truth instance with which its OKS is
highest (equal OKS: the earlier ground truth), provided that OKS exceeds `min_oks` (default 0:
any overlap at all). Crowd ground truth takes part in no pairing. A ground-truth instance left
without a partner is *unpaired*; the PCK metrics count it as missed at every threshold.

OKS here is the COCO object keypoint similarity, written out independently of pycocotools:
OKS = mean over the ground truth's labelled keypoints k of exp(-d_k² / (2 · A · (2σ_k)²)),
with d_k the distance between predicted and true keypoint and A the ground truth's OKS area
(`pifhands.evaluation.coco.oks_area`). A predicted joint that is not *used* (x = y = 0 and confidence
0, the way a COCO result says "absent") contributes 0.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from pifhands.annotations.sample import Annotation


def predicted_used(keypoints: np.ndarray) -> np.ndarray:
    """(K,) bool: the joints a prediction states (non-zero position or positive confidence)."""
    kps = np.asarray(keypoints, dtype=np.float64).reshape(-1, 3)
    return (kps[:, 0] != 0) | (kps[:, 1] != 0) | (kps[:, 2] > 0)


def oks_matrix(gt_xy: np.ndarray, gt_labelled: np.ndarray, gt_area: np.ndarray, pred_xy: np.ndarray,
               pred_used: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """(P, G) OKS between P predictions and G ground-truth instances.

    gt_xy (G, K, 2), gt_labelled (G, K) bool, gt_area (G,), pred_xy (P, K, 2), pred_used (P, K)
    bool, sigmas (K,). A ground truth with no labelled keypoint has OKS 0 with everything.
    """
    gt_xy = np.asarray(gt_xy, dtype=np.float64)
    pred_xy = np.asarray(pred_xy, dtype=np.float64)
    n_pred, n_gt = len(pred_xy), len(gt_xy)
    if n_pred == 0 or n_gt == 0:
        return np.zeros((n_pred, n_gt))
    gt_labelled = np.asarray(gt_labelled, dtype=bool)
    pred_used = np.asarray(pred_used, dtype=bool)
    kappa2 = (2.0 * np.asarray(sigmas, dtype=np.float64)) ** 2  # (K,)
    d2 = ((pred_xy[:, None] - gt_xy[None]) ** 2).sum(axis=-1)  # (P, G, K)
    scale = 2.0 * np.maximum(np.asarray(gt_area, dtype=np.float64), np.finfo(float).eps)  # (G,)
    sim = np.exp(-d2 / (scale[None, :, None] * kappa2[None, None, :]))
    weight = gt_labelled[None, :, :] & pred_used[:, None, :]
    n_lab = gt_labelled.sum(axis=1)  # (G,)
    total = np.where(weight, sim, 0.0).sum(axis=-1)
    return np.where(n_lab[None] > 0, total / np.maximum(n_lab[None], 1), 0.0)


@dataclass
class Pairing:
    """Result of `greedy_pairs`: paired (prediction, ground truth) indices with their OKS."""

    pairs: list[tuple[int, int, float]] = field(default_factory=list)
    unpaired_gt: list[int] = field(default_factory=list)
    unpaired_pred: list[int] = field(default_factory=list)

    def gt_to_pred(self, n_gt: int) -> np.ndarray:
        """(G,) index of each ground truth's prediction, -1 where unpaired."""
        out = np.full(n_gt, -1, dtype=np.int64)
        for p, g, _ in self.pairs:
            out[g] = p
        return out


def greedy_pairs(oks: np.ndarray, scores: Sequence[float], min_oks: float = 0.0,
                 gt_excluded: np.ndarray | None = None) -> Pairing:
    """Pair predictions (rows) with ground truth (columns) one-to-one, greedily by score.

    `gt_excluded` (G,) bool marks ground truth that nothing may pair with (crowd regions).
    """
    oks = np.asarray(oks, dtype=np.float64)
    n_pred, n_gt = oks.shape
    taken = np.zeros(n_gt, dtype=bool) if gt_excluded is None else np.asarray(gt_excluded, dtype=bool).copy()
    excluded = taken.copy()
    order = np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")
    result = Pairing()
    for p in order:
        row = np.where(taken, -np.inf, oks[p])
        g = int(np.argmax(row)) if n_gt else -1
        if g >= 0 and row[g] > min_oks:
            taken[g] = True
            result.pairs.append((int(p), g, float(row[g])))
        else:
            result.unpaired_pred.append(int(p))
    paired = {g for _, g, _ in result.pairs}
    result.unpaired_gt = [g for g in range(n_gt) if g not in paired and not excluded[g]]
    return result


def pair_instances(gt: Sequence[Annotation], predictions: Sequence[Annotation], sigmas: np.ndarray,
                   gt_area: Sequence[float], keypoints: Sequence[int] | None = None,
                   min_oks: float = 0.0) -> Pairing:
    """Pair `predictions` with the ground-truth instances `gt` of one image.

    `keypoints` restricts OKS to a part of the model (e.g. one hand); `gt_area` is each ground
    truth's OKS area for that part. Crowd ground truth is excluded.
    """
    sel = np.arange(len(sigmas)) if keypoints is None else np.asarray(keypoints, dtype=np.int64)
    sig = np.asarray(sigmas, dtype=np.float64)[sel]
    k = len(sel)
    gt_xy = np.array([a.keypoints[sel, :2] for a in gt]).reshape(len(gt), k, 2)
    gt_lab = np.array([a.visible[sel] for a in gt], dtype=bool).reshape(len(gt), k)
    pred_xy = np.array([a.keypoints[sel, :2] for a in predictions]).reshape(len(predictions), k, 2)
    pred_used = np.array([predicted_used(a.keypoints)[sel] for a in predictions],
                         dtype=bool).reshape(len(predictions), k)
    oks = oks_matrix(gt_xy, gt_lab, np.asarray(gt_area, dtype=np.float64), pred_xy, pred_used, sig)
    crowd = np.array([bool(a.iscrowd) for a in gt], dtype=bool)
    return greedy_pairs(oks, [a.score for a in predictions], min_oks=min_oks, gt_excluded=crowd)
