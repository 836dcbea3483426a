"""The official COCO-WholeBody evaluation (Jin et al., ECCV 2020), part by part, and COCO's own.

Definition (the one of COCO-WholeBody's evaluation, a pycocotools COCOeval per part):

- parts: body (`keypoints`, 17), foot (`foot_kpts`, 6), face (`face_kpts`, 68), left hand
  (`lefthand_kpts`, 21), right hand (`righthand_kpts`, 21) and wholebody (all 133, in that
  order), each with its official sigmas (`wholebody` keypoint model);
- OKS scale: the person's `area` as the file states it, for every part (not the part's box);
- a ground-truth person is an *ignored* target of a part when none of the part's keypoints is
  labelled (flag > 0), or when it is a crowd: it stays in the evaluation and a detection matched
  to it (OKS with its doubled box, pycocotools' rule for targets without keypoints) counts
  neither way;
- a detection enters a part when one of its part's keypoints has a positive score (flag > 0);
  its score is the part's (`foot_score`, `face_score`, `lefthand_score`, `righthand_score`,
  `wholebody_score`) where the result states one, else `score`; its area (for the medium and
  large ranges) is the box of its body `keypoints`, zeros included, as the results loader sets;
- pycocotools' keypoint defaults: 20 detections per image, OKS thresholds 0.50:0.05:0.95, area
  ranges all, medium (32²–96²), large (> 96²); figures AP, AP50, AP75, APm, APl, AR, AR50, AR75,
  ARm, ARl, as pycocotools' summary prints them (-1 where a range has no target).

`coco` is the body part alone with COCO's own rules: the ground truth's `num_keypoints` decides
ignored targets, and every detection enters (COCO's keypoint AP, pycocotools unchanged).
"""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pifhands.annotations.sample import Annotation, Sample
from pifhands.datasets.readers.coco import OFFICIAL_GT
from pifhands.errors import UserError
from pifhands.skeletons import KeypointModel, get_model

#: result / ground-truth field of each part of the `wholebody` model, in the official order
FIELDS = {"body": "keypoints", "foot": "foot_kpts", "face": "face_kpts", "left_hand": "lefthand_kpts",
          "right_hand": "righthand_kpts"}
#: the part score a result may state (the official evaluation falls back to `score`)
SCORE_KEYS = {"body": "score", "foot": "foot_score", "face": "face_score", "left_hand": "lefthand_score",
              "right_hand": "righthand_score", "wholebody": "wholebody_score"}
#: the parts the protocol reports, in the official order
PARTS = ("body", "foot", "face", "left_hand", "right_hand", "wholebody")
#: other models' names for a `wholebody` keypoint (the hand roots are the hands' wrists)
ALIASES = {"left_hand_root": "left_wrist", "right_hand_root": "right_wrist"}
FIGURES = ("AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl")


def part_fields(part: str) -> tuple[str, ...]:
    """The result fields a part reads (wholebody: all five, in order)."""
    return tuple(FIELDS.values()) if part == "wholebody" else (FIELDS[part],)


def part_sigmas(part: str) -> np.ndarray:
    """The official sigmas of a part (those of the `wholebody` model)."""
    km = get_model("wholebody")
    sig = km.sigmas_array()
    return sig if part == "wholebody" else sig[list(km.parts[part])]


def _points(entry: Mapping[str, Any], fields: Sequence[str]) -> np.ndarray:
    """(sum of lengths, 3) keypoints of the fields, zeros where a field is absent."""
    km = get_model("wholebody")
    sizes = {f: len(km.parts[p]) for p, f in FIELDS.items()}
    rows = []
    for f in fields:
        v = entry.get(f)
        rows.append(np.zeros((sizes[f], 3)) if not v else np.asarray(v, dtype=np.float64).reshape(sizes[f], 3))
    return np.concatenate(rows)


# ---- ground truth -----------------------------------------------------------------------------------
def ground_truth(samples: Sequence[Sample]) -> tuple[list[dict], list[dict]]:
    """COCO images and annotations as the file states them, from samples of the COCO-WholeBody reader."""
    images, anns = [], []
    for s in samples:
        entries = s.extra.get(OFFICIAL_GT)
        if entries is None:
            raise UserError("the coco-wholebody and coco protocols need COCO-WholeBody (or COCO) ground truth: "
                            "--dataset coco-wholebody --annotations FILE")
        images.append({"id": int(s.image_id), "width": int(s.width), "height": int(s.height)})
        anns.extend({**e, "image_id": int(s.image_id)} for e in entries)
    return images, anns


def read_ground_truth(path: str | Path) -> tuple[list[dict], list[dict]]:
    """Images and annotations of a COCO-WholeBody (or COCO keypoints) file, through its reader."""
    from pifhands.datasets.readers.coco import read_wholebody

    records = read_wholebody(Path(path))
    images = [{"id": r.image_id, "width": r.width, "height": r.height} for r in records]
    anns = [{**e, "image_id": r.image_id} for r in records for e in r.extra[OFFICIAL_GT]]
    return images, anns


# ---- results ------------------------------------------------------------------------------------------
def is_results_file(path: str | Path) -> bool:
    """Whether `path` is one JSON list of COCO keypoint results (`image_id`, `keypoints`, `score`)."""
    p = Path(path)
    if not p.is_file() or p.suffix != ".json":
        return False
    try:
        data = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return isinstance(data, list) and bool(data) and all(isinstance(d, dict) and "image_id" in d and "keypoints" in d
                                                         and "score" in d for d in data[:5])


def is_official_results(path: str | Path, protocol: str | None = None) -> bool:
    """Whether `path` is a results file in the official format: COCO-WholeBody's (a part field
    such as `foot_kpts` present), or with `protocol='coco'` COCO's (17 keypoints per result)."""
    if not is_results_file(path):
        return False
    first = json.loads(Path(path).read_text())[0]
    if any(f in first for f in tuple(FIELDS.values())[1:]):
        return protocol in (None, "coco-wholebody", "coco")
    return protocol == "coco" and len(first["keypoints"]) == 3 * 17


def read_results(path: str | Path) -> list[dict]:
    """The entries of an official results file (a JSON list); an error naming the file otherwise."""
    if not is_results_file(path):
        raise UserError(f"{path} is not a COCO results file (a JSON list of image_id, keypoints, score, ...)")
    return json.loads(Path(path).read_text())


def results_from_predictions(predictions: Mapping[int, Sequence[Annotation]], model: KeypointModel | str
                             ) -> tuple[list[dict], dict[str, tuple[int, int]]]:
    """Our predictions in the official results format, by keypoint names, and each part's coverage.

    Coverage: part -> (keypoints of the part the model names, keypoints of the part). Keypoints
    the model does not name are (0, 0, 0), as a results file states "not predicted".
    """
    km = get_model(model)
    wb = get_model("wholebody")
    index = {n: i for i, n in enumerate(km.keypoints)}
    source = np.array([index.get(n, index.get(ALIASES.get(n, ""), -1)) for n in wb.keypoints], dtype=np.int64)
    coverage = {p: (int((source[list(idx)] >= 0).sum()), len(idx)) for p, idx in wb.parts.items()}
    coverage["wholebody"] = (int((source >= 0).sum()), wb.n_keypoints)
    out = []
    for image_id, anns in predictions.items():
        for a in anns:
            kps = np.zeros((wb.n_keypoints, 3))
            kps[source >= 0] = a.keypoints[source[source >= 0]]
            entry: dict[str, Any] = {"image_id": int(image_id), "category_id": 1, "score": float(a.score)}
            for p, f in FIELDS.items():
                entry[f] = kps[list(wb.parts[p])].reshape(-1).tolist()
            out.append(entry)
    return out, coverage


# ---- evaluation ---------------------------------------------------------------------------------------
def _summary(evaluator) -> dict[str, float]:
    with contextlib.redirect_stdout(io.StringIO()):
        evaluator.summarize()
    return {k: float(v) for k, v in zip(FIGURES, evaluator.stats)}


def evaluate_part(images: Sequence[dict], gt_anns: Sequence[dict], results: Sequence[dict], part: str,
                  official: bool = True) -> dict[str, Any]:
    """pycocotools' COCOeval of one part (see the module docstring); `official=False`: COCO's rules."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    fields = part_fields(part)
    sigmas = part_sigmas(part)
    gts = []
    for g in gt_anns:
        kps = _points(g, fields)
        n = int((kps[:, 2] > 0).sum()) if official else int(g.get("num_keypoints", (kps[:, 2] > 0).sum()))
        gts.append({"id": len(gts) + 1, "image_id": int(g["image_id"]),  # ids renumbered: unique, non-zero
                    "category_id": 1, "keypoints": kps.reshape(-1).tolist(), "num_keypoints": n,
                    "area": float(g["area"]), "bbox": [float(v) for v in g["bbox"]],
                    "iscrowd": int(g.get("iscrowd", 0))})
    image_ids = {int(im["id"]) for im in images}
    dts, boxes = [], []
    for r in results:
        if int(r["image_id"]) not in image_ids:
            continue
        kps = _points(r, fields)
        if official and not (kps[:, 2] > 0).any():
            continue  # the official evaluation leaves out a detection without a scored keypoint of the part
        body = _points(r, ("keypoints",))
        lo, hi = body[:, :2].min(axis=0), body[:, :2].max(axis=0)
        boxes.append([float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])])
        dts.append({"image_id": int(r["image_id"]), "category_id": 1, "keypoints": kps.reshape(-1).tolist(),
                    "score": float(r.get(SCORE_KEYS[part], r["score"]))})
    n_targets = sum(1 for g in gts if g["num_keypoints"] > 0 and not g["iscrowd"])
    out: dict[str, Any] = {"n_gt": n_targets, "n_detections": len(dts)}
    if not dts:
        out.update({k: (0.0 if n_targets else -1.0) for k in FIGURES})
        return out
    gt = COCO()
    gt.dataset = {"images": [dict(im) for im in images], "annotations": gts,
                  "categories": [{"id": 1, "name": "person"}]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dts)
        if official:  # the results loader boxes a detection around its body keypoints
            for d, box in zip(dt.dataset["annotations"], boxes):
                d["bbox"], d["area"] = box, box[2] * box[3]
        ev = COCOeval(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = np.asarray(sigmas, dtype=np.float64)
        ev.params.imgIds = sorted(image_ids)
        ev.evaluate()
        ev.accumulate()
    out.update(_summary(ev))
    return out


def evaluate_wholebody(images: Sequence[dict], gt_anns: Sequence[dict], results: Sequence[dict],
                       coverage: Mapping[str, tuple[int, int]] | None = None) -> dict[str, dict[str, Any]]:
    """Every part of the official evaluation; a part the predictions do not cover in full is
    reported as not predicted (`coverage`: part -> (named, total); None: a results file, all)."""
    out: dict[str, dict[str, Any]] = {}
    for part in PARTS:
        have, total = (coverage or {}).get(part, (1, 1))
        if coverage is not None and have < total:
            out[part] = {"predicted": False, "covered": f"{have}/{total}"}
            continue
        out[part] = {"predicted": True, **evaluate_part(images, gt_anns, results, part)}
    return out


def coco_wholebody(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
                   model: KeypointModel | str) -> dict[str, dict[str, Any]]:
    """The coco-wholebody protocol of our predictions (image id -> instances of `model`)."""
    images, anns = ground_truth(samples)
    results, coverage = results_from_predictions(predictions, model)
    return evaluate_wholebody(images, anns, results, coverage)


def coco_keypoints(samples: Sequence[Sample], predictions: Mapping[int, Sequence[Annotation]],
                   model: KeypointModel | str) -> dict[str, Any]:
    """The coco protocol: COCO's 17-keypoint AP (pycocotools' defaults, COCO sigmas, the file's areas)."""
    images, anns = ground_truth(samples)
    results, coverage = results_from_predictions(predictions, model)
    have, total = coverage["body"]
    if have == 0:
        raise UserError(f"model {get_model(model).name!r} predicts none of COCO's 17 keypoints; the coco protocol "
                        "needs a body model (for example wholebody)")
    return {"body": {"covered": f"{have}/{total}", **evaluate_part(images, anns, results, "body", official=False)}}
