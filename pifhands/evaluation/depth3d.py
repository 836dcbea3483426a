"""3D scores of lifted predictions: pairing with the ground truth by OKS, then `metrics3d.pose3d_metrics` per part.

Ground truth in 3D is `extra['keypoints_3d']` ((K, 3) mm, camera frame) of the ground-truth
annotations (the RGB-D synthetic world writes it; the 3D readers fill it); a lifted prediction
carries the same field (and `keypoints_3d_status`). Each image's predictions are paired with its
ground truth one-to-one by OKS (`evaluation.matching`); a labelled ground-truth joint whose
prediction is missing or has no 3D position counts as missed. Where the ground truth says which
joints the depth map does not show (`keypoints_3d_occluded`), the scores are repeated over the
joints it does show (`parts_depth_visible`). Parts are the model's `parts`; a part that holds one of
the model's hands (`KeypointModel.hands()`, the first such hand) is also scored root-relative to
that hand's palm centre 0.5 (wrist + middle MCP).
"""
from __future__ import annotations

from collections import Counter
from typing import Callable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.errors import UserError
from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.anatomy import palm_centre


def _metrics3d():
    try:
        from pifhands.evaluation import metrics3d
    except ImportError:  # pragma: no cover - the module ships with pifhands
        raise UserError("3D metrics need pifhands.evaluation.metrics3d, which this installation lacks") from None
    return metrics3d


def points_3d(a: Annotation, k: int) -> np.ndarray | None:
    """(K, 3) mm of an annotation's `keypoints_3d` (NaN where null), or None when it has none."""
    raw = a.extra.get("keypoints_3d")
    if raw is None:
        return None
    try:
        arr = np.array([[np.nan if v is None else float(v) for v in row] for row in np.asarray(raw, dtype=object)
                        .reshape(k, 3)], dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"keypoints_3d of an annotation is not {k} x 3 numbers") from None
    return arr


def has_3d_ground_truth(samples: Sequence[Sample]) -> bool:
    return any("keypoints_3d" in a.extra for s in samples for a in s.annotations)


def has_3d_predictions(predictions: Mapping[int, Sequence[Annotation]]) -> bool:
    return any("keypoints_3d" in a.extra for anns in predictions.values() for a in anns)


def gather_3d(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
              model: KeypointModel | str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Counter]:
    """Paired arrays pred (N, K, 3), gt (N, K, 3), valid (N, K), occluded (N, K) (the ground truth's
    `keypoints_3d_occluded`, False where it has none) over the ground-truth instances with 3D, and the
    statuses of the paired predictions' labelled joints."""
    from pifhands.evaluation.coco import oks_area
    from pifhands.evaluation.matching import pair_instances

    km = get_model(model)
    k = km.n_keypoints
    preds, gts, valids, hidden = [], [], [], []
    statuses: Counter = Counter()
    for s in samples:
        gt = [a for a in s.annotations if not a.iscrowd and "keypoints_3d" in a.extra]
        if not gt:
            continue
        cand = list(predictions.get(s.image_id, []))
        match = pair_instances(gt, cand, km.sigmas_array(), [oks_area(a, km) for a in gt]).gt_to_pred(len(gt))
        for g, a in enumerate(gt):
            gts.append(points_3d(a, k))
            valids.append(a.visible.copy())
            occ = a.extra.get("keypoints_3d_occluded")
            hidden.append(np.asarray(occ, dtype=bool).reshape(k) if occ is not None else np.zeros(k, bool))
            p = cand[match[g]] if match[g] >= 0 else None
            pts = points_3d(p, k) if p is not None else None
            preds.append(np.full((k, 3), np.nan) if pts is None else pts)
            if p is not None and "keypoints_3d_status" in p.extra:
                statuses.update(st for st, v in zip(p.extra["keypoints_3d_status"], a.visible) if v)
    if not gts:
        return np.zeros((0, k, 3)), np.zeros((0, k, 3)), np.zeros((0, k), bool), np.zeros((0, k), bool), statuses
    return np.stack(preds), np.stack(gts), np.stack(valids), np.stack(hidden), statuses


def _hand_root(km: KeypointModel, sel: list[int]) -> Callable[[np.ndarray], np.ndarray] | None:
    """The palm centre of the first of the model's hands that lies in `sel`, on arrays cut to `sel`; None without."""
    inside = set(sel)
    hand = next((h for h in km.hands() if inside.issuperset(h.joints)), None)
    if hand is None:
        return None
    local = hand.reindexed(sel)
    return lambda p: palm_centre(p, local)


def score_3d(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
             model: KeypointModel | str) -> dict:
    """3D metrics per part (and 'all' when the model has several parts), the statuses, instance counts."""
    metrics3d = _metrics3d()
    km = get_model(model)
    pred, gt, valid, occluded, statuses = gather_3d(samples, predictions, km)
    parts = {p: list(idx) for p, idx in km.parts.items()} or {"all": list(range(km.n_keypoints))}
    if len(parts) > 1:
        parts = {"all": list(range(km.n_keypoints)), **parts}
    out = {"model": km.name, "n_instances": int(len(gt)), "statuses_of_labelled_joints": dict(statuses),
           "parts": {}, "parts_depth_visible": {}}
    for key, mask in (("parts", valid), ("parts_depth_visible", valid & ~occluded)):
        if key == "parts_depth_visible" and not occluded.any():
            continue
        for name, sel in parts.items():
            v = mask[:, sel]
            keep = v.any(axis=1)
            if keep.any():
                out[key][name] = metrics3d.pose3d_metrics(pred[keep][:, sel], gt[keep][:, sel], v[keep],
                                                          root_fn=_hand_root(km, sel))
    return out


def format_3d(report: Mapping) -> str:
    """A few lines: per part, MPJPE absolute / root-relative / Procrustes and AUC 0-50 / 20-50."""
    lines = [f"3D ({report['model']}, {report['n_instances']} ground-truth instances with 3D; labelled joints, "
             "then those the depth map shows)"]
    rows = [(n, m) for n, m in report["parts"].items()]
    rows += [(f"{n} (depth-visible)", m) for n, m in report.get("parts_depth_visible", {}).items()]
    for name, m in rows:
        cells = []
        for variant in ("absolute", "root_relative", "procrustes"):
            if variant in m:
                v = m[variant]
                if not np.isfinite(v["mpjpe"]) and not v["n_joints"]:  # nothing counted: nothing was missed either
                    cells.append(f"{variant}: not scored (no instance with at least 3 lifted joints to align)"
                                 if variant == "procrustes" else f"{variant}: not scored (no ground-truth root)")
                    continue
                if not np.isfinite(v["mpjpe"]):
                    cells.append(f"{variant}: no joint lifted ({v['n_missed']} of {v['n_joints']} joints missed)")
                    continue
                cells.append(f"{variant} MPJPE {v['mpjpe']:.1f} mm (AUC 0-50 {v['auc']['0_50']:.3f}, "
                             f"20-50 {v['auc']['20_50']:.3f}; {v['n_missed']} of {v['n_joints']} joints missed)")
        lines.append(f"  {name}: " + "; ".join(cells))
    if report.get("statuses_of_labelled_joints"):
        total = sum(report["statuses_of_labelled_joints"].values())
        lines.append("  statuses: " + ", ".join(f"{k} {100 * v / total:.1f} %" for k, v in
                                                 sorted(report["statuses_of_labelled_joints"].items())))
    return "\n".join(lines)
