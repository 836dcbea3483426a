"""Duplicates, misses and false positives of predictions under COCO's greedy OKS matching."""
from __future__ import annotations

from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.evaluation.coco import oks_area
from pifhands.evaluation.matching import oks_matrix, predicted_used
from pifhands.skeletons import KeypointModel, get_model

#: OKS from which a prediction reaches a ground truth
MATCH_OKS = 0.5


def _greedy_match(oks: np.ndarray, oks_threshold: float) -> tuple[int, int, int, int]:
    """(true positives, duplicates, false positives, missed ground truths) of one image's
    (P, G) OKS matrix, predictions best first: each takes the free ground truth it reaches best."""
    reach = oks >= oks_threshold
    matched = np.zeros(oks.shape[1], dtype=bool)
    n_tp = n_dup = n_fp = 0
    for p in range(oks.shape[0]):
        free = reach[p] & ~matched
        if free.any():
            matched[int(np.argmax(np.where(free, oks[p], -np.inf)))] = True
            n_tp += 1
        elif reach[p].any():
            n_dup += 1
        else:
            n_fp += 1
    return n_tp, n_dup, n_fp, int((~reach.any(axis=0)).sum())


def _image_oks(gts: list[Annotation], preds: list[Annotation], known: np.ndarray, km: KeypointModel) -> np.ndarray:
    """(P, G) OKS of one image's predictions against its ground truths."""
    gt_xy = np.stack([a.keypoints[:, :2] for a in gts])
    gt_lab = np.stack([a.visible & known for a in gts])
    gt_area = np.array([oks_area(a, km) for a in gts])
    pred_xy = np.stack([a.keypoints[:, :2] for a in preds])
    pred_used = np.stack([predicted_used(a.keypoints) for a in preds])
    return oks_matrix(gt_xy, gt_lab, gt_area, pred_xy, pred_used, km.sigmas_array())


def match_counts(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                 model: KeypointModel | str, oks_threshold: float = MATCH_OKS,
                 max_detections: int = 100) -> dict[str, Any]:
    """Counts of true positives, duplicates, false positives and missed ground truth (see the
    package docstring of `pifhands.evaluation.grid`)."""
    km = get_model(model)
    n_pred = n_dup = n_tp = n_fp = n_gt = n_missed = 0
    n_images = 0
    for s in samples:
        n_images += 1
        gts = [a for a in s.annotations if not a.iscrowd and a.n_labelled > 0]
        preds = sorted(predictions.get(int(s.image_id), ()), key=lambda a: -a.score)[:max_detections]
        n_gt += len(gts)
        n_pred += len(preds)
        if not gts:
            n_fp += len(preds)
            continue
        if not preds:
            n_missed += len(gts)
            continue
        tp, dup, fp, missed = _greedy_match(_image_oks(gts, preds, s.types_known(), km), oks_threshold)
        n_tp, n_dup, n_fp, n_missed = n_tp + tp, n_dup + dup, n_fp + fp, n_missed + missed
    return {"n_images": n_images, "n_predictions": n_pred, "n_true_positives": n_tp, "n_duplicates": n_dup,
            "n_false_positives": n_fp, "n_gt": n_gt, "n_missed": n_missed,
            "duplicate_rate": n_dup / n_pred if n_pred else 0.0,
            "false_positive_rate": n_fp / n_pred if n_pred else 0.0,
            "miss_rate": n_missed / n_gt if n_gt else 0.0,
            "predictions_per_image": n_pred / n_images if n_images else 0.0}
