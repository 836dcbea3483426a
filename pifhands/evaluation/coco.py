"""OKS keypoint AP/AR through pycocotools' COCOeval with a keypoint model's sigmas.

Area rule (the OKS scale), stated per part and source (see `oks_area`, docs/evaluation.md):

- a hand (the `hand` model's instances, or a hand part of a larger model): the stated `area` of
  a hand instance if the source gives one (OneHand10K, FreiHAND, RHD), else the area of the
  source's hand box (COCO-WholeBody `lefthand_box`/`righthand_box`, the hand `bbox` of the COCO-
  style sets and of mmpose's hand_labels conversion; a part may carry one in
  `annotation.extra['hand_boxes'][part]`), else the tight box of the hand's labelled keypoints
  enlarged by KEYPOINT_BOX_ENLARGE per side about its centre (CMU hand_labels tree, Panoptic,
  the synthetic world, and every hand part of `hand-body-nzl`, whose instances keep no hand box);
- any other instance or part (bodies, whole `hand-body-nzl` instances, the arms part): the
  instance's stated `area`, else the person's area where the source states one
  (`extra['person_area']`, kept by the COCO-WholeBody reader), else its `bbox` area, else the
  tight box of its labelled keypoints (MPII, Panoptic, the synthetic world).

These rules are the `oks-handbox` protocol (`pifhands.evaluation.protocols`): the hand OKS
scaled by the hand's own box departs from the official COCO-WholeBody evaluation, which scales
every part by the person's area (the `coco-wholebody` protocol).

Sides shorter than 1 px count as 1 px. The same area decides the size bins: "small" is area <
32² (instance size, the square root of the area, below 32 px), "large" the rest.
Ground-truth keypoints of types the source does not annotate are treated as not labelled.
Ignore boxes of a sample become crowd regions: detections inside them count neither way.

Per part (`evaluate_oks_parts`, COCO-WholeBody style): only the part's keypoints and sigmas
count; a ground-truth instance enters a part's evaluation when it has a labelled keypoint of the
part (for a hand part: a labelled joint other than the wrist, because `hand-body-nzl` fills the
wrist from the body where a hand is not annotated), and only images whose source annotates every
type of the part are evaluated for it (Panoptic, say, has no left hands).
"""
from __future__ import annotations

import contextlib
import io
from typing import Iterable, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.skeletons import KeypointModel, get_model

SIZE_BINS = {"all": (0.0, 1e10), "small": (0.0, 32.0 ** 2), "large": (32.0 ** 2, 1e10)}

#: a hand without a box of its own: its labelled keypoints' tight box, each side times this
#: (about the centre); the median hand box of the COCO-WholeBody fixtures is 1.2x its keypoint
#: box per side (1.6x in area)
KEYPOINT_BOX_ENLARGE = 1.25


def part_name(model: KeypointModel, keypoints: Sequence[int] | None) -> str | None:
    """The name of the model part these keypoints form (None: not exactly one part)."""
    if keypoints is None:
        return next(iter(model.parts)) if len(model.parts) == 1 and \
            len(next(iter(model.parts.values()))) == model.n_keypoints else None
    key = sorted(int(k) for k in keypoints)
    for name, idx in model.parts.items():
        if sorted(idx) == key:
            return name
    return None


def is_hand_part(model: KeypointModel, keypoints: Sequence[int] | None) -> bool:
    """Whether these keypoints (None: the whole model) are one hand of the model."""
    name = part_name(model, keypoints)
    return name is not None and "hand" in name


def _labelled_box(a: Annotation, sel: np.ndarray) -> np.ndarray | None:
    lab = a.visible[sel]
    if not lab.any():
        return None
    xy = a.keypoints[sel][lab, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return np.array([lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]])


def hand_box(a: Annotation, model: KeypointModel | str, keypoints: Sequence[int] | None = None
             ) -> np.ndarray | None:
    """x, y, w, h of one hand of `a`: the source's hand box, else its enlarged keypoint box.

    `keypoints` selects the hand part (None: the whole instance is a hand, as in `hand`).
    None when the hand has no labelled keypoint and no box.
    """
    km = get_model(model)
    name = part_name(km, keypoints)
    if keypoints is None or (name is not None and len(km.parts[name]) == km.n_keypoints):
        if a.bbox is not None and a.bbox[2] > 0 and a.bbox[3] > 0:
            return np.asarray(a.bbox, dtype=np.float64)
        sel = np.arange(km.n_keypoints)
    else:
        boxes = a.extra.get("hand_boxes") or {}
        if name in boxes and boxes[name] is not None and np.all(np.asarray(boxes[name])[2:] > 0):
            return np.asarray(boxes[name], dtype=np.float64).reshape(4)
        sel = np.asarray(keypoints, dtype=np.int64)
    box = _labelled_box(a, sel)
    if box is None:
        return None
    cx, cy = box[0] + box[2] / 2.0, box[1] + box[3] / 2.0
    w, h = box[2] * KEYPOINT_BOX_ENLARGE, box[3] * KEYPOINT_BOX_ENLARGE
    return np.array([cx - w / 2.0, cy - h / 2.0, w, h])


def oks_area(a: Annotation, model: KeypointModel | str, keypoints: Sequence[int] | None = None,
             min_side: float = 1.0) -> float:
    """The area that scales OKS for instance `a` (or its part `keypoints`); see the module docstring."""
    km = get_model(model)
    if not is_hand_part(km, keypoints):
        person = a.extra.get("person_area")
        if (a.area is None or a.area <= 0) and person is not None and float(person) > 0:
            return float(person)  # the person's area where the source states one (COCO-WholeBody)
        return a.instance_area(min_side)
    whole = keypoints is None or len(keypoints) == km.n_keypoints
    if whole and a.area is not None and a.area > 0:
        return float(a.area)
    box = hand_box(a, km, keypoints)
    if box is None:
        return float(min_side * min_side)
    return float(max(box[2], min_side) * max(box[3], min_side))


def part_instance(a: Annotation, model: KeypointModel, sel: np.ndarray) -> bool:
    """Whether ground truth `a` counts as an instance of the part `sel` (see the module docstring)."""
    lab = a.visible[sel]
    if len(sel) < model.n_keypoints and is_hand_part(model, sel.tolist()):
        # the hand's own joints, not only a wrist that is also the arm's (the model's anatomy says which)
        arm_wrists = {arm.wrist for side in ("left", "right", None) if (arm := model.arm(side)) is not None}
        own = np.array([k not in arm_wrists for k in sel.tolist()])
        return bool((lab & own).any())
    return bool(lab.any())


def part_known(sample: Sample, sel: np.ndarray | None) -> bool:
    """Whether the sample's source annotates every keypoint type of the part."""
    if sel is None:
        return True
    return bool(sample.types_known()[sel].all())


def _gt_dict(samples: Sequence[Sample], model: KeypointModel, keypoints: np.ndarray | None,
             visible_only: bool = False) -> dict:
    images, anns = [], []
    part = None if keypoints is None else [int(k) for k in keypoints]
    for s in samples:
        images.append({"id": int(s.image_id), "width": int(s.width), "height": int(s.height)})
        for a in s.annotations:
            kps = a.keypoints.copy()
            lab = a.visible
            if visible_only:  # occluded joints (v = 1) are not scored; a person without visible ones is ignored
                lab = lab & (kps[:, 2] >= 2)
            kps[~lab] = 0.0
            if keypoints is not None:
                if not a.iscrowd and not part_instance(a, model, keypoints):
                    continue
                sel = np.zeros(len(kps), dtype=bool)
                sel[keypoints] = True
                kps[~sel] = 0.0
                lab = lab & sel
            kps[lab, 2] = 2.0
            x, y, w, h = a.box()
            anns.append({"id": len(anns) + 1, "image_id": int(s.image_id), "category_id": 1,
                         "keypoints": kps.reshape(-1).tolist(), "num_keypoints": int(lab.sum()),
                         "area": oks_area(a, model, part), "bbox": [float(x), float(y), float(w), float(h)],
                         "iscrowd": int(a.iscrowd)})
        for x, y, w, h in s.ignore_boxes:
            anns.append({"id": len(anns) + 1, "image_id": int(s.image_id), "category_id": 1,
                         "keypoints": [0.0] * (3 * model.n_keypoints), "num_keypoints": 0,
                         "area": float(w * h), "bbox": [float(x), float(y), float(w), float(h)], "iscrowd": 1})
    return {"images": images, "annotations": anns,
            "categories": [{"id": 1, "name": model.name, "keypoints": list(model.keypoints),
                            "skeleton": [[a + 1, b + 1] for a, b in model.bones]}]}


#: where a detection's unused joints go for pycocotools: far from any image, so that they add
#: exactly nothing to an OKS (the detection's area is then set from its used joints)
_FAR = -1.0e6


def _dt_list(predictions: Mapping[int, Sequence[Annotation]], keypoints: np.ndarray | None) -> list[dict]:
    """COCO results, one per prediction with a used joint (of the part): position non-zero or
    confidence positive. Unused joints contribute nothing to OKS (pycocotools reads every
    coordinate, so they are parked far away) and do not stretch the detection's box."""
    out = []
    for image_id, anns in predictions.items():
        for a in anns:
            kps = a.keypoints.copy()
            used = (kps[:, 0] != 0) | (kps[:, 1] != 0) | (kps[:, 2] > 0)
            if keypoints is not None:
                sel = np.zeros(len(kps), dtype=bool)
                sel[keypoints] = True
                used &= sel
            if not used.any():
                continue
            kps[~used] = (_FAR, _FAR, 0.0)
            xy = kps[used, :2]
            lo, hi = xy.min(axis=0), xy.max(axis=0)
            out.append({"image_id": int(image_id), "category_id": 1, "keypoints": kps.reshape(-1).tolist(),
                        "score": float(a.score), "pifhands_used": used.tolist(),
                        "pifhands_box": [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])]})
    return out


def _fix_detection_boxes(dt) -> None:
    """pycocotools' loadRes boxes a keypoint result around all its coordinates: use the used joints."""
    for d in dt.dataset["annotations"]:
        box = d.get("pifhands_box")
        if box is not None:
            d["bbox"] = list(box)
            d["area"] = float(box[2] * box[3])


def region_similarity(xy: np.ndarray, used: np.ndarray, box: Sequence[float], area: float,
                      sigmas: np.ndarray) -> float:
    """Similarity of a detection with a region without keypoints (crowd / ignore box): the mean
    over its used joints of exp(-d² / (2 · area · (2σ)²)), d = the joint's distance to the box
    (0 inside). A detection that lies in the region scores 1 and is ignored there."""
    x, y, w, h = (float(v) for v in box)
    p = np.asarray(xy, dtype=np.float64)[used]
    dx = np.maximum(0.0, np.maximum(x - p[:, 0], p[:, 0] - (x + w)))
    dy = np.maximum(0.0, np.maximum(y - p[:, 1], p[:, 1] - (y + h)))
    k2 = (2.0 * np.asarray(sigmas, dtype=np.float64)[used]) ** 2
    e = (dx ** 2 + dy ** 2) / (2.0 * max(float(area), np.finfo(float).eps) * k2)
    return float(np.exp(-e).mean()) if len(p) else 0.0


def _evaluator_class():
    """COCOeval whose regions without keypoints (crowd / ignore boxes) are compared with the
    detections' used joints only (`region_similarity`); every other OKS is pycocotools' own."""
    from pycocotools.cocoeval import COCOeval

    class UsedJointsCOCOeval(COCOeval):
        def computeOks(self, imgId, catId):  # noqa: N802 (pycocotools' name)
            ious = super().computeOks(imgId, catId)
            gts = self._gts[imgId, catId]
            dts = self._dts[imgId, catId]
            if len(ious) == 0 or not any(g["num_keypoints"] == 0 for g in gts):
                return ious
            order = np.argsort([-d["score"] for d in dts], kind="mergesort")[: self.params.maxDets[-1]]
            dts = [dts[i] for i in order]
            ious = np.array(ious, dtype=np.float64, copy=True)
            sigmas = np.asarray(self.params.kpt_oks_sigmas, dtype=np.float64)
            for j, g in enumerate(gts):
                if g["num_keypoints"] != 0:
                    continue
                for i, d in enumerate(dts):
                    xy = np.asarray(d["keypoints"], dtype=np.float64).reshape(-1, 3)[:, :2]
                    used = np.asarray(d.get("pifhands_used", np.ones(len(xy), dtype=bool)), dtype=bool)
                    ious[i, j] = region_similarity(xy, used, g["bbox"], g["area"], sigmas)
            return ious

    return UsedJointsCOCOeval


def _summaries(evaluator) -> dict[str, float]:
    """AP/AR figures per size bin from an accumulated COCOeval (-1 where undefined)."""
    precision = evaluator.eval["precision"]  # T, R, K, A, M
    recall = evaluator.eval["recall"]  # T, K, A, M
    thresholds = evaluator.params.iouThrs
    out: dict[str, float] = {}

    def mean(values: np.ndarray) -> float:
        v = values[values > -1]
        return float(v.mean()) if v.size else -1.0

    for a, label in enumerate(evaluator.params.areaRngLbl):
        suffix = "" if label == "all" else f"_{label}"
        out[f"AP{suffix}"] = mean(precision[:, :, :, a, -1])
        out[f"AR{suffix}"] = mean(recall[:, :, a, -1])
        if label == "all":
            for t in (0.5, 0.75):
                ti = int(np.argmin(np.abs(thresholds - t)))
                out[f"AP{int(t * 100)}"] = mean(precision[ti, :, :, a, -1])
                out[f"AR{int(t * 100)}"] = mean(recall[ti, :, a, -1])
    return out


def evaluate_oks(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                 model: KeypointModel | str, keypoints: Sequence[int] | None = None,
                 max_detections: int = 100, visible_only: bool = False) -> dict[str, float]:
    """COCO keypoint AP/AR of `predictions` (image id -> annotations) against `samples`.

    `visible_only` scores only the visible joints (v = 2) of the ground truth, a diagnostic
    beside COCO's rule, which also scores occluded ones (v = 1) that no image shows.

    `keypoints` restricts the evaluation to a part of the model (e.g. the left hand): only those
    keypoints' sigmas and positions count, as COCO-WholeBody's per-part evaluation does, and only
    the images whose source annotates the whole part (see the module docstring).
    """
    from pycocotools.coco import COCO

    km = get_model(model)
    sel = None if keypoints is None else np.asarray(keypoints, dtype=np.int64)
    samples = [s for s in samples if part_known(s, sel)]
    gt = COCO()
    gt.dataset = _gt_dict(samples, km, sel, visible_only)
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
    image_ids = {int(s.image_id) for s in samples}
    dts = _dt_list({k: v for k, v in predictions.items() if int(k) in image_ids}, sel)
    n_gt = sum(1 for a in gt.dataset["annotations"] if a["num_keypoints"] > 0)
    if n_gt == 0:
        raise ValueError("the ground truth has no labelled keypoints to evaluate against")
    if not dts:  # nothing predicted: the figures COCOeval gives, 0 where there is ground truth, -1 where none
        result = {k: 0.0 for k in ("AP", "AP50", "AP75", "AR", "AR50", "AR75")}
        areas = [a["area"] for a in gt.dataset["annotations"] if a["num_keypoints"] > 0 and not a["iscrowd"]]
        for label, (lo, hi) in SIZE_BINS.items():
            if label != "all":
                value = 0.0 if any(lo <= x <= hi for x in areas) else -1.0
                result[f"AP_{label}"] = result[f"AR_{label}"] = value
        result.update({"n_gt": n_gt, "n_predictions": 0})
        return result
    with contextlib.redirect_stdout(io.StringIO()):
        dt = gt.loadRes(dts)
        _fix_detection_boxes(dt)
        ev = _evaluator_class()(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = km.sigmas_array()  # joints outside the part are unlabelled in the GT
        ev.params.imgIds = [int(s.image_id) for s in samples]
        ev.params.maxDets = [max_detections]
        ev.params.areaRng = [list(v) for v in SIZE_BINS.values()]
        ev.params.areaRngLbl = list(SIZE_BINS)
        ev.evaluate()
        ev.accumulate()
    result = _summaries(ev)
    result.update({"n_gt": n_gt, "n_predictions": len(dts)})
    return result


def evaluate_oks_parts(samples: Iterable[Sample], predictions: Mapping[int, Sequence[Annotation]],
                       model: KeypointModel | str, max_detections: int = 100,
                       whole_parts: bool = False) -> dict[str, dict[str, float]]:
    """COCO-WholeBody style: AP/AR over all keypoints ("all") and per part of the model.

    A part that covers the whole model is not repeated unless `whole_parts` (then it is scored
    as a part, with its keypoints); a part no image can be scored on (its types are not
    annotated, or no ground truth has it) is left out.
    """
    km = get_model(model)
    samples = list(samples)
    out = {"all": evaluate_oks(samples, predictions, km, max_detections=max_detections)}
    for name, idx in km.parts.items():
        if len(idx) == km.n_keypoints and not whole_parts:
            continue
        try:
            out[name] = evaluate_oks(samples, predictions, km, keypoints=list(idx), max_detections=max_detections)
        except ValueError:
            continue
    return out
