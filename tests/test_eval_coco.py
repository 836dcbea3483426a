"""OKS AP of `evaluate_oks` against pycocotools' COCOeval on hand-built COCO objects.

The expected values never pass through our adapters or metric code: the fixture JSON is read
with `json`, the ground truth and results dicts are built here, and COCOeval runs on them with
COCO-WholeBody's hand sigmas written out below. Our side reads the same files through
`load_source` and scores `Annotation`s with `evaluate_oks` / `evaluate_oks_parts`.
"""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
import pytest
from tests.helpers import FIXTURES

WHOLEBODY = FIXTURES / "mmpose_samples" / "coco" / "test_coco_wholebody.json"
ONEHAND = FIXTURES / "mmpose_samples" / "onehand10k" / "test_onehand10k.json"
needs_fixtures = pytest.mark.skipif(not (WHOLEBODY.is_file() and ONEHAND.is_file()),
                                    reason="shared fixtures not present")

#: COCO-WholeBody's hand OKS sigmas, written out independently of pifhands.skeletons
HAND_SIGMAS = [0.029, 0.022, 0.035, 0.037, 0.047, 0.026, 0.025, 0.024, 0.035, 0.018, 0.024,
               0.022, 0.026, 0.017, 0.021, 0.021, 0.032, 0.020, 0.019, 0.022, 0.031]
#: our stated area rule for a hand without a box: keypoint box, each side x 1.25
ENLARGE = 1.25
TOL = 1e-9


# ---- the reference: plain dicts and pycocotools ------------------------------------------------
def reference_eval(images: list[dict], gts: list[dict], dts: list[dict], sigmas: list[float]) -> dict[str, float]:
    """AP, AP50, AP75, AR of COCOeval(keypoints) at 100 detections per image, all areas."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    k = len(sigmas)
    gt = COCO()
    gt.dataset = {"images": images, "annotations": [dict(g, id=i + 1, category_id=1) for i, g in enumerate(gts)],
                  "categories": [{"id": 1, "name": "thing", "keypoints": [str(i) for i in range(k)], "skeleton": []}]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes([dict(d, category_id=1) for d in dts])
        ev = COCOeval(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = np.array(sigmas)
        ev.params.imgIds = [im["id"] for im in images]
        ev.params.maxDets = [100]
        ev.params.areaRng = [[0.0, 1e10]]
        ev.params.areaRngLbl = ["all"]
        ev.evaluate()
        ev.accumulate()
    prec, rec = ev.eval["precision"][:, :, 0, 0, 0], ev.eval["recall"][:, 0, 0, 0]

    def mean(v):
        v = v[v > -1]
        return float(v.mean()) if v.size else -1.0

    i50, i75 = int(np.argmin(np.abs(ev.params.iouThrs - 0.5))), int(np.argmin(np.abs(ev.params.iouThrs - 0.75)))
    return {"AP": mean(prec), "AP50": mean(prec[i50]), "AP75": mean(prec[i75]), "AR": mean(rec)}


def perturb(kps: np.ndarray, rng: np.random.Generator, size: float, noise: float, drop: float) -> np.ndarray:
    """(K, 3) prediction from (K, 2+) truth: Gaussian noise of `noise` x size px, joints dropped to (0, 0, 0)."""
    out = np.zeros((len(kps), 3))
    out[:, :2] = kps[:, :2] + rng.normal(0.0, noise * size, (len(kps), 2))
    out[:, 2] = rng.uniform(0.3, 1.0, len(kps))
    gone = rng.random(len(kps)) < drop
    out[gone] = 0.0
    return out


def false_detection(width: float, height: float, size: float, rng: np.random.Generator, k: int = 21) -> np.ndarray:
    centre = rng.uniform([0.1 * width, 0.1 * height], [0.9 * width, 0.9 * height])
    out = np.zeros((k, 3))
    out[:, :2] = centre + rng.normal(0.0, 0.3 * size, (k, 2))
    out[:, 2] = rng.uniform(0.1, 0.6, k)
    return out


def hand_truth(data: dict, drop_gt: float, rng: np.random.Generator) -> list[dict]:
    """One record per labelled COCO-WholeBody hand: image, (21, 2) xy, labelled mask, box, side.

    `drop_gt` unlabels that share of ground-truth keypoints (written back into `data`)."""
    out = []
    for a in data["annotations"]:
        if a.get("iscrowd", 0):
            continue
        for side in ("left", "right"):
            if not a[f"{side}hand_valid"]:
                continue
            kps = np.asarray(a[f"{side}hand_kpts"], dtype=float).reshape(21, 3)
            if drop_gt:
                gone = rng.random(21) < drop_gt
                kps[gone] = 0.0
                a[f"{side}hand_kpts"] = kps.reshape(-1).tolist()
            lab = kps[:, 2] > 0
            if not lab.any():
                continue
            out.append({"image_id": a["image_id"], "xy": kps[:, :2], "lab": lab, "box": list(a[f"{side}hand_box"]),
                        "side": side, "person": a, "body": np.asarray(a["keypoints"], dtype=float).reshape(17, 3)})
    return out


def coco_gt(image_id: int, xy: np.ndarray, lab: np.ndarray, area: float) -> dict:
    kps = np.zeros((len(xy), 3))
    kps[lab, :2] = xy[lab]
    kps[lab, 2] = 2
    x0, y0 = xy[lab].min(axis=0)
    x1, y1 = xy[lab].max(axis=0)
    return {"image_id": image_id, "keypoints": kps.reshape(-1).tolist(), "num_keypoints": int(lab.sum()),
            "area": float(area), "bbox": [float(x0), float(y0), float(x1 - x0), float(y1 - y0)], "iscrowd": 0}


def make_predictions(truth: list[dict], images: dict[int, dict], rng: np.random.Generator, noise: float,
                     drop: float, extra: int) -> list[dict]:
    """COCO results: a perturbed copy of most true hands, some missed, `extra` false ones per image; shuffled."""
    dts = []
    for t in truth:
        if rng.random() < 0.1:
            continue  # a missed hand
        size = float(np.sqrt(t["box"][2] * t["box"][3]))
        for _ in range(1 + int(rng.random() < 0.2)):  # sometimes a duplicate
            dts.append({"image_id": t["image_id"], "xy3": perturb(t["xy"], rng, size, noise, drop),
                        "score": float(rng.uniform(0.2, 1.0))})
    for image_id, im in images.items():
        for _ in range(extra):
            dts.append({"image_id": image_id, "xy3": false_detection(im["width"], im["height"], 20.0, rng),
                        "score": float(rng.uniform(0.0, 0.9))})
    order = rng.permutation(len(dts))
    return [dts[i] for i in order]


def ours(path: Path, dataset: str, model: str, dts: list[dict], keypoints=None) -> dict:
    from pifhands.annotations.sample import Annotation
    from pifhands.datasets.registry import load_source
    from pifhands.evaluation.coco import evaluate_oks

    samples = load_source(dataset, path, model)
    preds: dict[int, list] = {}
    for d in dts:
        preds.setdefault(d["image_id"], []).append(Annotation(model, d["xy3"], score=d["score"]))
    return evaluate_oks(samples, preds, model, keypoints=keypoints)


def assert_same(got: dict, want: dict) -> None:
    for key in ("AP", "AP50", "AP75", "AR"):
        assert abs(got[key] - want[key]) <= TOL, (key, got[key], want[key])


# ---- COCO-WholeBody hands through the `hand` model ---------------------------------------------
@needs_fixtures
@pytest.mark.parametrize("seed,noise,drop,drop_gt,extra", [
    (0, 0.0, 0.0, 0.0, 0),     # exact copies
    (1, 0.04, 0.0, 0.0, 2),    # noise and false detections
    (2, 0.08, 0.15, 0.0, 3),   # dropped predicted joints
    (3, 0.05, 0.1, 0.2, 2),    # ground-truth joints dropped as well
])
def test_wholebody_hands_match_cocoeval(tmp_path, seed, noise, drop, drop_gt, extra):
    rng = np.random.default_rng(seed)
    data = json.loads(WHOLEBODY.read_text())
    truth = hand_truth(data, drop_gt, rng)
    path = tmp_path / "wholebody.json"
    path.write_text(json.dumps(data))
    images = {im["id"]: im for im in data["images"]}
    gts = [coco_gt(t["image_id"], t["xy"], t["lab"], t["box"][2] * t["box"][3]) for t in truth]
    dts = make_predictions(truth, images, rng, noise, drop, extra)
    want = reference_eval(list(images.values()), gts, [{"image_id": d["image_id"], "score": d["score"],
                                                        "keypoints": d["xy3"].reshape(-1).tolist()} for d in dts],
                          HAND_SIGMAS)
    got = ours(path, "coco-wholebody", "hand", dts)
    assert_same(got, want)
    if noise == 0 and extra == 0:
        assert got["AP"] > 0.85  # copies of 90 % of the hands, a few duplicates
    assert got["n_gt"] == len(gts)


# ---- OneHand10K (stated areas) -----------------------------------------------------------------
@needs_fixtures
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_onehand10k_matches_cocoeval(seed):
    rng = np.random.default_rng(10 + seed)
    data = json.loads(ONEHAND.read_text())
    images = {im["id"]: im for im in data["images"]}
    truth, gts = [], []
    for a in data["annotations"]:
        kps = np.asarray(a["keypoints"], dtype=float).reshape(21, 3)
        lab = kps[:, 2] > 0
        truth.append({"image_id": a["image_id"], "xy": kps[:, :2], "lab": lab, "box": a["bbox"]})
        gts.append(coco_gt(a["image_id"], kps[:, :2], lab, a["area"]))
    dts = make_predictions(truth, images, rng, noise=0.03 * (seed + 1), drop=0.1 * seed, extra=2)
    want = reference_eval(list(images.values()), gts, [{"image_id": d["image_id"], "score": d["score"],
                                                        "keypoints": d["xy3"].reshape(-1).tolist()} for d in dts],
                          HAND_SIGMAS)
    got = ours(ONEHAND, "onehand10k", "hand", dts)
    assert_same(got, want)


# ---- per part: the hands of hand-body-nzl on COCO-WholeBody -------------------------------------
@needs_fixtures
@pytest.mark.parametrize("side", ["left", "right"])
def test_wholebody_hand_parts_match_cocoeval(side):
    """A `hand-body-nzl` hand part: 21 keypoints with the hand sigmas; a hand counts when a joint
    other than the wrist is labelled; no hand box survives the mapping, so the area is the
    enlarged keypoint box; the wrist falls back to COCO's body wrist where the hand lacks it."""
    rng = np.random.default_rng(7 if side == "left" else 8)
    data = json.loads(WHOLEBODY.read_text())
    images = {im["id"]: im for im in data["images"]}
    body_wrist = 9 if side == "left" else 10
    truth, gts = [], []
    for a in data["annotations"]:
        kps = np.asarray(a[f"{side}hand_kpts"], dtype=float).reshape(21, 3)
        lab = (kps[:, 2] > 0) & bool(a[f"{side}hand_valid"])
        xy = kps[:, :2].copy()
        body = np.asarray(a["keypoints"], dtype=float).reshape(17, 3)
        if not lab[0] and body[body_wrist, 2] > 0:
            xy[0], lab[0] = body[body_wrist, :2], True
        if not lab[1:].any():
            continue
        x0, y0 = xy[lab].min(axis=0)
        x1, y1 = xy[lab].max(axis=0)
        area = max((x1 - x0) * ENLARGE, 1.0) * max((y1 - y0) * ENLARGE, 1.0)
        truth.append({"image_id": a["image_id"], "xy": xy, "lab": lab, "box": [x0, y0, x1 - x0, y1 - y0]})
        gts.append(coco_gt(a["image_id"], xy, lab, area))
    assert gts
    dts = make_predictions(truth, images, rng, noise=0.05, drop=0.1, extra=2)
    want = reference_eval(list(images.values()), gts, [{"image_id": d["image_id"], "score": d["score"],
                                                        "keypoints": d["xy3"].reshape(-1).tolist()} for d in dts],
                          HAND_SIGMAS)
    offset = 0 if side == "left" else 21
    full = []
    for d in dts:  # the same hands as 46-keypoint hand-body-nzl instances
        kps = np.zeros((46, 3))
        kps[offset:offset + 21] = d["xy3"]
        full.append({"image_id": d["image_id"], "xy3": kps, "score": d["score"]})
    got = ours(WHOLEBODY, "coco-wholebody", "hand-body-nzl", full, keypoints=list(range(offset, offset + 21)))
    assert_same(got, want)
    assert got["n_gt"] == len(gts)


# ---- fixture-free checks of the per-part wrapper and the area rule ------------------------------
def test_parts_wrapper_and_area_rule():
    from pifhands.annotations.sample import Annotation, Sample
    from pifhands.evaluation.coco import KEYPOINT_BOX_ENLARGE, evaluate_oks, evaluate_oks_parts, oks_area
    from pifhands.skeletons import get_model
    from tests.helpers import posed_instance

    km = get_model("hand-body-nzl")
    gt = posed_instance("hand-body-nzl", (200.0, 150.0), 160.0)
    sample = Sample(1, "", 400, 300, "hand-body-nzl", annotations=[gt])
    pred = gt.copy()
    pred.keypoints[:, :2] += 1.0
    pred.score = 0.9
    parts = evaluate_oks_parts([sample], {1: [pred]}, "hand-body-nzl")
    assert set(parts) == {"all", "left_hand", "right_hand", "body"}
    for name, idx in km.parts.items():
        assert parts[name]["AP"] == evaluate_oks([sample], {1: [pred]}, km, keypoints=list(idx))["AP"]
    left = list(km.parts["left_hand"])
    xy = gt.keypoints[left, :2]
    w, h = np.ptp(xy, axis=0)
    assert oks_area(gt, km, left) == pytest.approx(w * h * KEYPOINT_BOX_ENLARGE ** 2)
    assert oks_area(gt, km, list(km.parts["body"])) == pytest.approx(gt.instance_area())
    hand = Annotation("hand", gt.keypoints[left], bbox=[0, 0, 30, 40])
    assert oks_area(hand, "hand") == 1200.0
    hand.area = 999.0
    assert oks_area(hand, "hand") == 999.0


def test_ignore_regions_and_dropped_joints():
    """A detection inside an ignore box counts neither way; a dropped joint adds nothing to OKS."""
    from pifhands.annotations.sample import Sample
    from pifhands.evaluation.coco import evaluate_oks
    from tests.helpers import posed_instance

    gt = posed_instance("hand", (60.0, 60.0), 40.0)
    sample = Sample(1, "", 300, 200, "hand", annotations=[gt], ignore_boxes=[[180, 40, 80, 80]])
    good = gt.copy()
    good.score = 0.5
    inside = posed_instance("hand", (220.0, 80.0), 40.0)
    inside.score = 0.9
    assert evaluate_oks([sample], {1: [good, inside]}, "hand")["AP"] == pytest.approx(1.0)
    no_ignore = Sample(1, "", 300, 200, "hand", annotations=[gt])
    assert evaluate_oks([no_ignore], {1: [good, inside]}, "hand")["AP"] < 0.9
    # the same hand with all but 5 joints dropped: OKS = 5/21, below every threshold
    sparse = gt.copy()
    sparse.keypoints[5:] = 0.0
    assert evaluate_oks([no_ignore], {1: [sparse]}, "hand")["AP"] == 0.0


def test_visible_only_scores_only_the_visible_joints():
    """COCO scores occluded joints (v = 1); `visible_only` leaves them out, and a person with none visible."""
    from pifhands.annotations.sample import Sample
    from pifhands.evaluation.coco import evaluate_oks
    from tests.helpers import posed_instance

    gt = posed_instance("hand", (60.0, 60.0), 40.0)
    gt.keypoints[14:, 2] = 1.0               # a third of the joints hidden
    hidden = posed_instance("hand", (200.0, 60.0), 40.0)
    hidden.keypoints[:, 2] = 1.0             # a hand with no visible joint at all
    sample = Sample(1, "", 300, 200, "hand", annotations=[gt, hidden])
    seen = gt.copy()
    seen.keypoints[14:] = 0.0                # the prediction leaves the hidden joints out
    seen.score = 0.8
    assert evaluate_oks([sample], {1: [seen]}, "hand")["AP"] < 0.5   # OKS 14/21 against both truths
    vis = evaluate_oks([sample], {1: [seen]}, "hand", visible_only=True)
    assert vis["AP"] == pytest.approx(1.0) and vis["AR"] == pytest.approx(1.0)
    assert vis["n_gt"] == 1                  # the wholly hidden hand is not a target there
