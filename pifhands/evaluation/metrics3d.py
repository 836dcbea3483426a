"""3D pose metrics on millimetre arrays: MPJPE (absolute, root-relative, Procrustes-aligned) and PCK-3D / AUC.

Definitions (written from the protocols, not from any evaluation code):

- Inputs: `pred` and `gt` (N, K, 3) in mm, `valid` (N, K) bool (ground truth labelled). A joint
  counts when it is valid; a valid joint whose prediction is not finite is *missed*: error +inf,
  wrong at every PCK threshold, left out of the means (counted in `n_missed`).
- MPJPE: mean Euclidean error over all counted joints pooled (mm); `median` beside it;
  `per_joint` the mean of each joint type over the instances.
- Absolute: `pred` against `gt` as given (camera frame).
- Root-relative (RHD/STB protocol): each skeleton minus its own root, the root given by `root_fn`
  ((N, K, 3) -> (N, 3)); `palm_centre_fn` gives the palm centre 0.5 (wrist + middle MCP) of one of
  the model's hands (`KeypointModel.hand(side)`, `skeletons.anatomy.palm_centre`). An instance whose ground-truth root
  cannot be formed (a root joint not valid) is left out of this variant.
- Procrustes-aligned (FreiHAND): per instance, the similarity transform (scale s, rotation R,
  translation t, no reflection) minimising sum |s R p + t - g|^2 over the instance's counted
  joints (Umeyama's closed form) is applied to the prediction; fewer than 3 counted joints -> the
  instance is left out of this variant.
- PCK-3D: for each joint type, the fraction of its counted instances with error <= t (mm);
  the curve is the mean over joint types (types with no counted instance left out).
- AUC (Zimmermann & Brox): per joint type, the trapezoid integral of its PCK over the thresholds,
  divided by (t_max - t_min); then the mean over joint types. Default curves: 20 thresholds evenly
  from 0 to 50 mm and from 20 to 50 mm.
"""
from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.anatomy import Hand, palm_centre

RootFn = Callable[[np.ndarray], np.ndarray]

#: the default PCK-3D curves: name -> thresholds (mm)
DEFAULT_THRESHOLDS_MM: dict[str, np.ndarray] = {
    "0_50": np.linspace(0.0, 50.0, 20),
    "20_50": np.linspace(20.0, 50.0, 20),
}


def _hand(model: KeypointModel | str, side: str | None) -> Hand:
    km = get_model(model) if isinstance(model, str) else model
    hand = km.hand(side)
    if hand is None:
        raise KeyError(f"keypoint model {km.name!r} has no {side or 'side-less'} hand")
    return hand


def palm_centre_indices(model: KeypointModel | str, side: str | None = None) -> tuple[int, int]:
    """Indices of the wrist and the middle-finger MCP (`middle1`) of the model's hand of `side` (None: side-less)."""
    return _hand(model, side).palm


def palm_centre_fn(model: KeypointModel | str, side: str | None = None) -> RootFn:
    """Root function: 0.5 (wrist + middle MCP) of the hand of `side` in each skeleton, (N, K, 3) -> (N, 3)."""
    hand = _hand(model, side)

    def root(points: np.ndarray) -> np.ndarray:
        return palm_centre(points, hand)

    return root


def procrustes_align(pred: np.ndarray, gt: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each prediction mapped by the similarity transform that best fits it to its ground truth.

    `weight` (N, K) is 1 on the joints that take part. Returns the aligned (N, K, 3) predictions and
    a (N,) bool of the instances that could be aligned (>= 3 joints, non-degenerate); others are NaN.
    """
    w = weight.astype(np.float64)
    count = w.sum(axis=1)
    ok = count >= 3
    safe = np.where(ok, count, 1.0)[:, None]
    p = np.where(w[..., None] > 0, pred, 0.0)
    g = np.where(w[..., None] > 0, gt, 0.0)
    mu_p = (w[..., None] * p).sum(axis=1) / safe
    mu_g = (w[..., None] * g).sum(axis=1) / safe
    pc = (p - mu_p[:, None]) * w[..., None]
    gc = (g - mu_g[:, None]) * w[..., None]
    cov = np.einsum("nki,nkj->nij", gc, pc) / safe[:, :, None]
    var_p = (pc ** 2).sum(axis=(1, 2)) / safe[:, 0]
    u, sv, vt = np.linalg.svd(cov)
    reflect = np.sign(np.linalg.det(u @ vt))
    reflect = np.where(reflect == 0, 1.0, reflect)
    d = np.ones((len(w), 3))
    d[:, 2] = reflect
    rot = np.einsum("nij,nj,njk->nik", u, d, vt)
    ok &= var_p > 1e-12
    scale = (sv * d).sum(axis=1) / np.where(var_p > 1e-12, var_p, 1.0)
    aligned = scale[:, None, None] * np.einsum("nij,nkj->nki", rot, pred - mu_p[:, None]) + mu_g[:, None]
    aligned[~ok] = np.nan
    return aligned, ok


def _joint_errors(pred: np.ndarray, gt: np.ndarray, counted: np.ndarray) -> np.ndarray:
    """(N, K) errors in mm: NaN where not counted, +inf where counted but not predicted."""
    err = np.linalg.norm(pred - gt, axis=-1)
    err = np.where(np.isfinite(err), err, np.inf)
    return np.where(counted, err, np.nan)


def pck_curves(errors: np.ndarray, thresholds_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Per-joint PCK (K, T), the mean curve (T,) and the AUC (trapezoid per joint, normalised, mean over joints)."""
    t = np.asarray(thresholds_mm, dtype=np.float64)
    counted = ~np.isnan(errors)
    n = counted.sum(axis=0)
    hits = (np.where(counted, errors, np.inf)[..., None] <= t).sum(axis=0)  # (K, T)
    have = n > 0
    per_joint = np.full((errors.shape[1], len(t)), np.nan)
    per_joint[have] = hits[have] / n[have, None]
    if not have.any():
        return per_joint, np.full(len(t), np.nan), float("nan")
    span = t[-1] - t[0]
    curves = per_joint[have]
    area = (0.5 * (curves[:, 1:] + curves[:, :-1]) * np.diff(t)).sum(axis=1)
    auc_joint = area / span if span > 0 else curves[:, 0]
    return per_joint, per_joint[have].mean(axis=0), float(auc_joint.mean())


def _summary(errors: np.ndarray, thresholds_mm: Mapping[str, np.ndarray], n_instances: int) -> dict:
    finite = errors[np.isfinite(errors)]
    counted = ~np.isnan(errors)
    with np.errstate(invalid="ignore"):
        fin = np.where(np.isfinite(errors), errors, np.nan)
        n_fin = np.isfinite(errors).sum(axis=0)
        per_joint = np.where(n_fin > 0, np.nansum(fin, axis=0) / np.maximum(n_fin, 1), np.nan)
    out = {
        "mpjpe": float(finite.mean()) if finite.size else float("nan"),
        "median": float(np.median(finite)) if finite.size else float("nan"),
        "per_joint": per_joint.tolist(),
        "n_instances": int(n_instances),
        "n_joints": int(counted.sum()),
        "n_missed": int(np.isinf(errors).sum()),
        "pck": {},
        "auc": {},
    }
    for name, t in thresholds_mm.items():
        _, curve, auc = pck_curves(errors, t)
        out["pck"][name] = {"thresholds_mm": np.asarray(t, dtype=float).tolist(), "pck": curve.tolist()}
        out["auc"][name] = auc
    return out


def pose3d_metrics(pred: np.ndarray, gt: np.ndarray, valid: np.ndarray, root_fn: RootFn | None = None,
                   thresholds_mm: Mapping[str, np.ndarray] | None = None) -> dict:
    """MPJPE and PCK-3D/AUC of predictions against ground truth, absolute, root-relative and Procrustes-aligned.

    Returns {"absolute": {...}, "procrustes": {...}, "root_relative": {...} (when `root_fn` is given)},
    each with mpjpe, median, per_joint, n_instances, n_joints, n_missed, pck curves and auc per range.
    """
    pred = np.asarray(pred, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    valid = np.asarray(valid, dtype=bool)
    if pred.shape != gt.shape or pred.ndim != 3 or pred.shape[-1] != 3 or valid.shape != pred.shape[:2]:
        raise ValueError(f"pose3d_metrics wants pred, gt (N, K, 3) and valid (N, K); got "
                         f"{pred.shape}, {gt.shape}, {valid.shape}")
    thresholds_mm = DEFAULT_THRESHOLDS_MM if thresholds_mm is None else thresholds_mm
    valid = valid & np.isfinite(gt).all(axis=-1)
    gt = np.where(valid[..., None], gt, np.nan)
    has = valid.any(axis=1)

    result = {"absolute": _summary(_joint_errors(pred, gt, valid), thresholds_mm, int(has.sum()))}

    predicted = np.isfinite(pred).all(axis=-1)
    aligned, ok = procrustes_align(pred, gt, valid & predicted)
    counted = valid & ok[:, None]
    result["procrustes"] = _summary(_joint_errors(aligned, gt, counted), thresholds_mm, int(ok.sum()))

    if root_fn is not None:
        gt_root = root_fn(gt)
        pred_root = root_fn(pred)
        rooted = np.isfinite(gt_root).all(axis=-1)
        counted = valid & rooted[:, None]
        errors = _joint_errors(pred - pred_root[:, None], gt - gt_root[:, None], counted)
        result["root_relative"] = _summary(errors, thresholds_mm, int((rooted & has).sum()))
    return result
