"""PCK-type metrics: PCKh for MPII bodies, hand PCK (head- or box-normalised), EPE and AUC.

Definitions (also in docs/evaluation.md):

- Pairing: predictions meet the ground truth through `pifhands.evaluation.matching` (one-to-one by OKS,
  greedily by score) for every evaluated part separately (each hand of `hand-body-nzl` on its
  own), or by order (`pairing="order"`: the i-th prediction of an image belongs to its i-th
  ground-truth instance, the single-person protocol of MPII's reference evaluation).
- A ground-truth keypoint counts when it is labelled (v > 0) and of a type the source annotates.
  An unpaired ground-truth instance counts as missed at every threshold (error +inf).
- A predicted joint counts when its confidence is positive; a prediction whose confidences are
  all zero (a results file without joint scores) counts by position, a joint at (0, 0) absent.
  A joint of a paired instance that is not predicted is missed at every threshold.
- A keypoint is correct at threshold t when its error <= t x the instance's normaliser.
- PCKh (MPII): normaliser = head size = 0.6 x head-box diagonal (`extra['head_size']`, which the
  MPII adapters set). Per joint PCKh = correct / labelled over all persons. The standard table:
  Head = head top; Shoulder, Elbow, Wrist, Hip, Knee, Ankle = the mean of the left and right
  joint's PCKh; Mean = correct / labelled pooled over all joints but pelvis and thorax (upper
  neck included), i.e. the count-weighted mean of the 14 joints. Curve: thresholds 0 .. 0.5 in
  steps of 0.01.
- Hand PCK: normaliser = head size (MPII+NZL: `extra['head_size']`) or the hand box's longer
  side (`pifhands.evaluation.coco.hand_box`: the source's box, else the enlarged keypoint box).
  Thresholds: 0 .. 1 in steps of 0.05 (head), 0 .. 0.5 in steps of 0.025 (box). A hand without
  a normaliser is left out of the normalised PCK (counted in `n_without_normaliser`).
- EPE: mean pixel error over the labelled keypoints of paired instances that are predicted.
- AUC: mean PCK over the 20 pixel thresholds 0, 1.5, ..., 28.5 px (20 evenly spaced steps of
  30 px / 20 from 0 towards 30 px), missed keypoints included.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.skeletons import KeypointModel, get_model
from pifhands.evaluation.coco import hand_box, oks_area, part_instance, part_known
from pifhands.evaluation.matching import pair_instances

PCKH_THRESHOLDS = np.round(np.arange(51) * 0.01, 10)
HEAD_THRESHOLDS = np.round(np.arange(21) * 0.05, 10)
BOX_THRESHOLDS = np.round(np.arange(21) * 0.025, 10)
AUC_PIXEL_THRESHOLDS = np.arange(20) * (30.0 / 20)

#: the headline thresholds of each normaliser
HEADLINE = {"head": (0.1, 0.2, 0.5, 0.7, 1.0), "box": (0.05, 0.1, 0.2), "pckh": (0.1, 0.5)}

#: MPII's standard table: column -> body-mpii joint names (averaged); Mean excludes these
MPII_TABLE = (
    ("Head", ("head_top",)),
    ("Shoulder", ("left_shoulder", "right_shoulder")),
    ("Elbow", ("left_elbow", "right_elbow")),
    ("Wrist", ("left_wrist", "right_wrist")),
    ("Hip", ("left_hip", "right_hip")),
    ("Knee", ("left_knee", "right_knee")),
    ("Ankle", ("left_ankle", "right_ankle")),
)
MPII_MEAN_EXCLUDES = ("pelvis", "thorax")


@dataclass
class KeypointErrors:
    """Per ground-truth instance and keypoint: the pixel error of its paired prediction.

    errors (N, K): nan where the keypoint is not labelled, +inf where it is missed (instance
    unpaired or joint not predicted). norm (N,): each instance's normaliser (nan: none).
    """

    names: tuple[str, ...]
    errors: np.ndarray
    norm: np.ndarray
    paired: np.ndarray
    image_ids: np.ndarray

    @property
    def labelled(self) -> np.ndarray:
        return ~np.isnan(self.errors)

    @property
    def n_instances(self) -> int:
        return int(len(self.errors))

    def concat(self, other: "KeypointErrors") -> "KeypointErrors":
        if other.names and self.names and len(other.names) != len(self.names):
            raise ValueError("cannot pool errors of parts with different keypoint counts")
        return KeypointErrors(self.names or other.names, np.concatenate([self.errors, other.errors]),
                              np.concatenate([self.norm, other.norm]), np.concatenate([self.paired, other.paired]),
                              np.concatenate([self.image_ids, other.image_ids]))


def _predicted(kps: np.ndarray) -> np.ndarray:
    conf = kps[:, 2]
    if (conf > 0).any():
        return conf > 0
    return (kps[:, 0] != 0) | (kps[:, 1] != 0)


def _normaliser(a: Annotation, model: KeypointModel, keypoints: Sequence[int] | None, kind: str | None) -> float:
    if kind is None:
        return math.nan
    if kind == "head":
        v = a.extra.get("head_size")
        return float(v) if v is not None and float(v) > 0 else math.nan
    if kind == "box":
        box = hand_box(a, model, keypoints)
        return float(max(box[2], box[3])) if box is not None and max(box[2], box[3]) > 0 else math.nan
    raise ValueError(f"unknown normaliser {kind!r}: head, box or None")


def collect_errors(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                   model: KeypointModel | str, keypoints: Sequence[int] | None = None,
                   normaliser: str | None = None, pairing: str = "oks", min_oks: float = 0.0,
                   report: Callable[[Annotation], bool] | None = None) -> KeypointErrors:
    """Errors of the ground-truth instances (or their part `keypoints`) against paired predictions.

    Only images whose source annotates the whole part are used; a ground truth enters when it
    has a labelled keypoint of the part (for a hand part: not only the wrist). With `report`,
    every such ground truth still takes part in the pairing, but only those for which
    `report(annotation)` holds get a row (e.g. the right hands of a model without sides, paired
    among all hands so that a left-hand prediction cannot take a right hand's place).
    """
    km = get_model(model)
    sel = np.arange(km.n_keypoints) if keypoints is None else np.asarray(keypoints, dtype=np.int64)
    part = None if keypoints is None else [int(k) for k in sel]
    names = tuple(km.keypoints[k] for k in sel)
    errors, norms, paired, ids = [], [], [], []
    for s in samples:
        if not part_known(s, None if keypoints is None else sel):
            continue
        preds = list(predictions.get(s.image_id, ()))
        chosen = [i for i, a in enumerate(s.annotations) if not a.iscrowd and part_instance(a, km, sel)]
        if pairing == "oks":
            gts = [s.annotations[i] for i in chosen]
            areas = [oks_area(a, km, part) for a in gts]
            partner = pair_instances(gts, preds, km.sigmas_array(), areas, keypoints=part,
                                     min_oks=min_oks).gt_to_pred(len(gts))
        elif pairing == "order":
            partner = np.array([i if i < len(preds) else -1 for i in chosen], dtype=np.int64)
        else:
            raise ValueError(f"unknown pairing {pairing!r}: oks or order")
        for j, i in enumerate(chosen):
            a = s.annotations[i]
            if report is not None and not report(a):
                continue
            lab = a.visible[sel]
            err = np.full(len(sel), np.nan)
            err[lab] = np.inf
            p = int(partner[j])
            if p >= 0:
                pk = preds[p].keypoints[sel]
                ok = lab & _predicted(preds[p].keypoints)[sel]
                err[ok] = np.linalg.norm(pk[ok, :2] - a.keypoints[sel][ok, :2], axis=1)
            errors.append(err)
            norms.append(_normaliser(a, km, part, normaliser))
            paired.append(p >= 0)
            ids.append(int(s.image_id))
    k = len(sel)
    return KeypointErrors(names, np.array(errors, dtype=np.float64).reshape(-1, k), np.array(norms, dtype=np.float64),
                          np.array(paired, dtype=bool), np.array(ids, dtype=np.int64))


# ---- the metrics on collected errors --------------------------------------------------------------
def pck_counts(errors: KeypointErrors, thresholds: Sequence[float], normalised: bool = True
               ) -> tuple[np.ndarray, np.ndarray]:
    """(T, K) correct and (K,) labelled counts at these thresholds (x normaliser, or pixels)."""
    err = errors.errors
    lab = errors.labelled
    if normalised:
        has = np.isfinite(errors.norm)
        err, lab, norm = err[has], lab[has], errors.norm[has]
    else:
        norm = np.ones(len(err))
    t = np.asarray(thresholds, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        correct = (err[None] <= t[:, None, None] * norm[None, :, None]) & lab[None]
    return correct.sum(axis=1), lab.sum(axis=0)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    num = np.asarray(num, dtype=np.float64)
    den = np.asarray(den, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / np.maximum(den, 1), np.nan)


def pck(errors: KeypointErrors, thresholds: Sequence[float], normalised: bool = True,
        joints: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(T, K) per-joint PCK and (T,) PCK pooled over `joints` (default all) at the thresholds."""
    correct, labelled = pck_counts(errors, thresholds, normalised)
    use = np.arange(len(labelled)) if joints is None else np.asarray(joints, dtype=np.int64)
    return _ratio(correct, labelled[None]), _ratio(correct[:, use].sum(axis=1), labelled[use].sum())


def epe(errors: KeypointErrors) -> tuple[float, int]:
    """Mean pixel error over predicted labelled keypoints of paired instances, and their count."""
    e = errors.errors[np.isfinite(errors.errors)]
    return (float(e.mean()) if e.size else math.nan), int(e.size)


def auc(errors: KeypointErrors, pixel_thresholds: Sequence[float] = AUC_PIXEL_THRESHOLDS) -> float:
    """Mean pooled pixel PCK over the thresholds (missed keypoints count as wrong)."""
    _, pooled = pck(errors, pixel_thresholds, normalised=False)
    return float(np.mean(pooled)) if pooled.size and np.isfinite(pooled).all() else math.nan


def _num(v: float) -> float | None:
    return None if v is None or not np.isfinite(v) else float(v)


def _key(t: float) -> str:
    return f"{float(t):g}"


# ---- MPII PCKh ------------------------------------------------------------------------------------
def pckh_summary(errors: KeypointErrors, thresholds: Sequence[float] = PCKH_THRESHOLDS) -> dict:
    """MPII's per-joint table at the headline thresholds, per-joint values and the curve."""
    names = errors.names
    index = {n: i for i, n in enumerate(names)}
    missing = [n for _, group in MPII_TABLE for n in group if n not in index]
    if missing:
        raise ValueError(f"PCKh needs the MPII joints; missing {', '.join(missing)}")
    t_all = np.unique(np.concatenate([np.asarray(thresholds, dtype=np.float64), HEADLINE["pckh"]]))
    mean_joints = [i for i, n in enumerate(names) if n not in MPII_MEAN_EXCLUDES]
    per_joint, mean = pck(errors, t_all, normalised=True, joints=mean_joints)

    def table(ti: int) -> dict[str, float | None]:
        row = {col: _num(float(np.mean(per_joint[ti, [index[n] for n in group]]))) for col, group in MPII_TABLE}
        row["Mean"] = _num(mean[ti])
        return row

    out: dict = {"normaliser": "head size = 0.6 x head-box diagonal"}
    for t in HEADLINE["pckh"]:
        ti = int(np.argmin(np.abs(t_all - t)))
        out[f"PCKh@{_key(t)}"] = table(ti)
        out[f"per_joint@{_key(t)}"] = {n: _num(per_joint[ti, i]) for i, n in enumerate(names)}
    curve_idx = [int(np.argmin(np.abs(t_all - t))) for t in thresholds]
    curve = {"thresholds": [float(t) for t in thresholds], "Mean": [_num(mean[i]) for i in curve_idx]}
    for col, group in MPII_TABLE:
        curve[col] = [_num(float(np.mean(per_joint[i, [index[n] for n in group]]))) for i in curve_idx]
    out["curve"] = curve
    _, labelled = pck_counts(errors, [0.0])
    out.update({"n_persons": errors.n_instances, "n_paired": int(errors.paired.sum()),
                "n_without_head_size": int((~np.isfinite(errors.norm)).sum()),
                "n_joints": int(labelled[mean_joints].sum())})
    return out


def mpii_pckh(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
              model: KeypointModel | str = "body-mpii", pairing: str = "oks", min_oks: float = 0.0,
              thresholds: Sequence[float] = PCKH_THRESHOLDS) -> dict:
    """PCKh of MPII bodies (`body-mpii` instances with `extra['head_size']`); see the module docstring."""
    errors = collect_errors(samples, predictions, model, normaliser="head", pairing=pairing, min_oks=min_oks)
    return pckh_summary(errors, thresholds)


# ---- hands ----------------------------------------------------------------------------------------
def hand_parts(model: KeypointModel | str) -> dict[str, tuple[int, ...] | None]:
    """The model's hands: part name -> keypoint indices (None: the whole instance is a hand)."""
    km = get_model(model)
    out: dict[str, tuple[int, ...] | None] = {}
    for name, idx in km.parts.items():
        if "hand" in name:
            out[name] = None if len(idx) == km.n_keypoints else tuple(idx)
    return out


def hand_summary(errors: KeypointErrors, normaliser: str, thresholds: Sequence[float] | None = None) -> dict:
    """Normalised PCK (headline, per joint, curve), EPE and AUC of collected hand errors."""
    if thresholds is None:
        thresholds = HEAD_THRESHOLDS if normaliser == "head" else BOX_THRESHOLDS
    headline = HEADLINE[normaliser]
    t_all = np.unique(np.concatenate([np.asarray(thresholds, dtype=np.float64), headline]))
    per_joint, pooled = pck(errors, t_all, normalised=True)
    e, n_e = epe(errors)
    out: dict = {"normaliser": {"head": "head size", "box": "hand box, longer side"}[normaliser]}
    for t in headline:
        ti = int(np.argmin(np.abs(t_all - t)))
        out[f"PCK@{_key(t)}"] = _num(pooled[ti])
    main = headline[-1] if normaliser == "box" else 0.5
    ti = int(np.argmin(np.abs(t_all - main)))
    out["per_joint_threshold"] = float(main)
    out["per_joint"] = {n: _num(per_joint[ti, i]) for i, n in enumerate(errors.names)}
    idx = [int(np.argmin(np.abs(t_all - t))) for t in thresholds]
    out["curve"] = {"thresholds": [float(t) for t in thresholds], "PCK": [_num(pooled[i]) for i in idx]}
    _, px = pck(errors, AUC_PIXEL_THRESHOLDS, normalised=False)
    out["pixel_curve"] = {"thresholds": [float(t) for t in AUC_PIXEL_THRESHOLDS], "PCK": [_num(v) for v in px]}
    out["EPE"] = _num(e)
    out["AUC"] = _num(auc(errors))
    out.update({"n_hands": errors.n_instances, "n_paired": int(errors.paired.sum()),
                "n_missed": int((~errors.paired).sum()), "n_keypoints": int(errors.labelled.sum()),
                "n_epe_keypoints": n_e, "n_without_normaliser": int((~np.isfinite(errors.norm)).sum())})
    return out


def hand_metrics(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                 model: KeypointModel | str, normaliser: str = "box", pairing: str = "oks",
                 min_oks: float = 0.0) -> dict[str, dict]:
    """Hand PCK/EPE/AUC per hand of the model (and pooled over both hands as 'hands')."""
    km = get_model(model)
    samples = list(samples)
    out: dict[str, dict] = {}
    pooled: KeypointErrors | None = None
    for name, idx in hand_parts(km).items():
        errors = collect_errors(samples, predictions, km, keypoints=idx, normaliser=normaliser,
                                pairing=pairing, min_oks=min_oks)
        if errors.n_instances == 0:
            continue
        out[name] = hand_summary(errors, normaliser)
        generic = tuple(n.split("_", 1)[1] if n.startswith(("left_", "right_")) else n for n in errors.names)
        errors = KeypointErrors(generic, errors.errors, errors.norm, errors.paired, errors.image_ids)
        pooled = errors if pooled is None else pooled.concat(errors)
    if len(out) > 1 and pooled is not None:
        out["hands"] = hand_summary(pooled, normaliser)
    return out
