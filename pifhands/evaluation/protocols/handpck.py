"""The hand-pck protocol: PCK at a fraction of the hand box, EPE and AUC over 0–30 px.

Definition (the top-down hand benchmarks as mmpose reports them for OneHand10K, FreiHAND, RHD,
Panoptic and CMU's hand sets):

- normaliser: the longer side of the hand box (`pifhands.evaluation.coco.hand_box`: the source's
  box, else the keypoint box enlarged); on MPII+NZL the head size, as its authors publish;
- a keypoint is correct at threshold t when its error is *below* t × normaliser (strictly);
- PCK@t: the fraction of correct keypoints of each joint, averaged over the joints that have a
  labelled keypoint; a keypoint of a hand no prediction was paired with, or not predicted, is
  wrong; hands without a normaliser are left out of PCK (`n_without_normaliser`);
- EPE: the mean pixel error over the predicted labelled keypoints of paired hands;
- AUC: the mean over the 20 pixel thresholds 0, 1.5, …, 28.5 px (i · 30 / 20) of the same
  joint-averaged PCK with the threshold in pixels.

Pairing of bottom-up predictions with the ground truth: `pifhands.evaluation.matching` (one to
one by OKS, greedily by score), each hand part on its own.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.evaluation.pck import KeypointErrors, collect_errors, epe, hand_parts
from pifhands.skeletons import KeypointModel, get_model

DEFAULT_THRESHOLD = 0.2
AUC_MAX_PX = 30.0
AUC_STEPS = 20


def joint_mean_pck(errors: np.ndarray, limits: np.ndarray) -> float:
    """Mean over joints of the fraction of labelled keypoints with error < limit.

    errors (N, K): nan not labelled, inf missed; limits (N,) per instance (the threshold in pixels).
    """
    lab = ~np.isnan(errors)
    with np.errstate(invalid="ignore"):
        correct = (errors < limits[:, None]) & lab
    n = lab.sum(axis=0)
    per_joint = correct.sum(axis=0)[n > 0] / n[n > 0]
    return float(per_joint.mean()) if per_joint.size else math.nan


def hand_pck_summary(errors: KeypointErrors, threshold: float = DEFAULT_THRESHOLD) -> dict[str, Any]:
    """PCK@threshold, EPE and AUC of collected hand errors (see the module docstring)."""
    has = np.isfinite(errors.norm)
    pck = joint_mean_pck(errors.errors[has], threshold * errors.norm[has])
    steps = [AUC_MAX_PX * i / AUC_STEPS for i in range(AUC_STEPS)]
    n = errors.n_instances
    curve = [joint_mean_pck(errors.errors, np.full(n, t)) for t in steps]
    e, n_e = epe(errors)
    none = lambda v: None if not np.isfinite(v) else float(v)  # noqa: E731
    return {f"PCK@{threshold:g}": none(pck), "EPE": none(e),
            "AUC": none(float(np.mean(curve))) if curve and all(np.isfinite(curve)) else None,
            "n_hands": n, "n_paired": int(errors.paired.sum()), "n_keypoints": int((~np.isnan(errors.errors)).sum()),
            "n_epe_keypoints": n_e, "n_without_normaliser": int((~has).sum())}


def hand_pck(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]], model: KeypointModel | str,
             normaliser: str = "box", threshold: float = DEFAULT_THRESHOLD) -> dict[str, dict[str, Any]]:
    """The hand-pck protocol per hand of the model, and pooled over both hands as `hands`."""
    km = get_model(model)
    samples = list(samples)
    out: dict[str, dict[str, Any]] = {}
    pooled: KeypointErrors | None = None
    for name, idx in hand_parts(km).items():
        errors = collect_errors(samples, predictions, km, keypoints=idx, normaliser=normaliser)
        if errors.n_instances == 0:
            continue
        out[name] = {"normaliser": {"box": "hand box, longer side", "head": "head size"}[normaliser],
                     **hand_pck_summary(errors, threshold)}
        generic = tuple(n.split("_", 1)[1] if n.startswith(("left_", "right_")) else n for n in errors.names)
        errors = KeypointErrors(generic, errors.errors, errors.norm, errors.paired, errors.image_ids)
        pooled = errors if pooled is None else pooled.concat(errors)
    if len(out) > 1 and pooled is not None:
        out["hands"] = {"normaliser": out[next(iter(out))]["normaliser"], **hand_pck_summary(pooled, threshold)}
    return out
