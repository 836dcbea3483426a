"""coco-wholebody and coco protocols against pycocotools called directly on the same files.

The reference is written from the protocol's definition (COCO-WholeBody's evaluation: a
pycocotools COCOeval per part with the part's sigmas and the person's `area`; a person without
labelled keypoints of the part is an ignored target; a detection without a scored keypoint of
the part is left out; the results loader boxes a detection around its body `keypoints`), not
from the project's code.
"""
from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys

import numpy as np
import pytest

from tests.helpers import FIXTURES, needs_fixture

WB = FIXTURES / "mmpose_samples" / "coco" / "test_coco_wholebody.json"
COCO_FILE = FIXTURES / "mmpose_samples" / "coco" / "test_coco.json"
FIELDS = ("keypoints", "foot_kpts", "face_kpts", "lefthand_kpts", "righthand_kpts")
SIZES = (17, 6, 68, 21, 21)
BODY = [0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062, 0.107, 0.107, 0.087, 0.087,
        0.089, 0.089]
FOOT = [0.068, 0.066, 0.066, 0.092, 0.094, 0.094]
HAND = [0.029, 0.022, 0.035, 0.037, 0.047, 0.026, 0.025, 0.024, 0.035, 0.018, 0.024, 0.022, 0.026, 0.017, 0.021,
        0.021, 0.032, 0.020, 0.019, 0.022, 0.031]


def face_sigmas():
    from pifhands.skeletons.builtin import WHOLEBODY_FACE_SIGMAS
    return list(WHOLEBODY_FACE_SIGMAS)


def reference(gt_data: dict, results: list[dict], fields: tuple[str, ...], sigmas,
              official: bool = True) -> list[float]:
    """pycocotools' 10 keypoint figures of the fields `fields` (concatenated), written from the definition."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    def cat(entry):
        return sum((list(entry.get(f) or [0.0] * (3 * SIZES[FIELDS.index(f)])) for f in fields), [])

    anns = []
    for i, a in enumerate(gt_data["annotations"]):
        k = cat(a)
        n = sum(1 for v in k[2::3] if v > 0) if official else a["num_keypoints"]
        anns.append({"id": i + 1, "image_id": a["image_id"], "category_id": 1, "keypoints": k, "num_keypoints": n,
                     "area": a["area"], "bbox": a["bbox"], "iscrowd": a["iscrowd"]})
    dts = []
    for r in results:
        k = cat(r)
        if official and not any(v > 0 for v in k[2::3]):
            continue
        part_score = {"foot_kpts": "foot_score", "face_kpts": "face_score", "lefthand_kpts": "lefthand_score",
                      "righthand_kpts": "righthand_score"}.get(fields[0]) if len(fields) == 1 else "wholebody_score"
        score = r.get(part_score, r["score"]) if official and part_score else r["score"]
        dts.append({"image_id": r["image_id"], "category_id": 1, "keypoints": k, "score": score,
                    "body": r["keypoints"]})
    gt = COCO()
    gt.dataset = {"images": gt_data["images"], "annotations": anns, "categories": [{"id": 1, "name": "person"}]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt.createIndex()
        dt = gt.loadRes(dts)
        if official:
            for d in dt.dataset["annotations"]:
                x, y = d["body"][0::3], d["body"][1::3]
                d["area"] = (max(x) - min(x)) * (max(y) - min(y))
        ev = COCOeval(gt, dt, "keypoints")
        ev.params.kpt_oks_sigmas = np.array(sigmas)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return list(ev.stats)


def perturbed_results(data: dict, seed: int) -> list[dict]:
    """Official-format results from the ground truth: noise, dropped joints, a duplicate, a false person."""
    rng = np.random.default_rng(seed)
    out = []
    for a in data["annotations"]:
        if rng.random() < 0.15:
            continue  # a missed person
        r = {"image_id": a["image_id"], "category_id": 1, "score": float(rng.uniform(0.2, 1.0))}
        for f in FIELDS:
            k = np.asarray(a[f], dtype=np.float64).reshape(-1, 3).copy()
            scale = np.sqrt(a["area"]) * 0.03
            k[:, :2] += rng.normal(0, scale, size=(len(k), 2))
            k[:, 2] = np.where(rng.random(len(k)) < 0.9, rng.uniform(0.1, 1.0, len(k)), 0.0)
            r[f] = k.reshape(-1).tolist()
        r["lefthand_score"] = float(rng.uniform(0, 1))
        out.append(r)
    dup = dict(out[0])
    dup["score"] = 0.05
    out.append(dup)
    false = {f: (np.array([[50.0 + i, 60.0 + i, 0.5] for i in range(n)]).reshape(-1).tolist())
             for f, n in zip(FIELDS, SIZES)}
    out.append({"image_id": data["images"][0]["id"], "category_id": 1, "score": 0.95, **false})
    return out


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
@pytest.mark.parametrize("seed", [0, 1])
def test_results_file_per_part_equals_pycocotools(tmp_path, seed):
    from pifhands.evaluation.protocols import score_results_file

    data = json.loads(WB.read_text())
    results = perturbed_results(data, seed)
    path = tmp_path / "results.json"
    path.write_text(json.dumps(results))
    got = score_results_file(WB, path)["results"]
    sig = {"body": BODY, "foot": FOOT, "face": face_sigmas(), "left_hand": HAND, "right_hand": HAND}
    for part, field in zip(sig, FIELDS):
        want = reference(data, results, (field,), sig[part])
        have = [got[part][k] for k in ("AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl")]
        assert have == pytest.approx(want, abs=1e-4), part
    whole = reference(data, results, FIELDS, BODY + FOOT + face_sigmas() + HAND + HAND)
    assert got["wholebody"]["AP"] == pytest.approx(whole[0], abs=1e-4) \
        and got["wholebody"]["AR"] == pytest.approx(whole[5], abs=1e-4)
    assert 0.05 < got["body"]["AP"] < 0.99  # the case is not trivial


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_people_without_part_keypoints_stay_as_ignored_targets(tmp_path):
    """A detection on a person whose hand is not labelled is absorbed, not a false positive."""
    from pifhands.evaluation.protocols import score_results_file

    data = json.loads(WB.read_text())
    a = next(a for a in data["annotations"] if not a["lefthand_valid"] and a["num_keypoints"] > 10)
    x, y, w, h = a["bbox"]
    guess = np.array([[x + w / 2 + i, y + h / 2, 0.9] for i in range(21)]).reshape(-1).tolist()
    results = [{"image_id": a["image_id"], "category_id": 1, "score": 0.99, "keypoints": a["keypoints"],
                "lefthand_kpts": guess}]
    for b in data["annotations"]:
        if b["lefthand_valid"]:
            results.append({"image_id": b["image_id"], "category_id": 1, "score": 0.5, "keypoints": b["keypoints"],
                            "lefthand_kpts": b["lefthand_kpts"]})
    path = tmp_path / "r.json"
    path.write_text(json.dumps(results))
    got = score_results_file(WB, path)["results"]["left_hand"]
    assert got["AP"] == pytest.approx(reference(data, results, ("lefthand_kpts",), HAND)[0], abs=1e-4)
    assert got["AP"] == pytest.approx(1.0)  # the guess inside the unlabelled person's doubled box counts neither way


@needs_fixture("mmpose_samples/coco/test_coco.json")
def test_coco_protocol_equals_pycocotools(tmp_path):
    from pifhands.evaluation.protocols import score_results_file

    data = json.loads(COCO_FILE.read_text())
    rng = np.random.default_rng(3)
    results = []
    for a in data["annotations"]:
        k = np.asarray(a["keypoints"], dtype=np.float64).reshape(17, 3)
        k[:, :2] += rng.normal(0, 2.0 + 0.02 * np.sqrt(a["area"]), size=(17, 2))
        k[:, 2] = rng.uniform(0.0, 1.0, 17)
        results.append({"image_id": a["image_id"], "category_id": 1, "keypoints": k.reshape(-1).tolist(),
                        "score": float(rng.uniform(0.1, 1.0))})
    path = tmp_path / "coco_results.json"
    path.write_text(json.dumps(results))
    got = score_results_file(COCO_FILE, path, "coco")["results"]["body"]
    want = reference(data, results, ("keypoints",), BODY, official=False)
    assert [got[k] for k in ("AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl")] == \
        pytest.approx(want, abs=1e-4)
    assert 0.05 < got["AP"] < 0.99


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
@pytest.mark.parametrize("seed", [0, 5])
def test_hand_body_nzl_predictions_equal_the_hands_scored_with_the_persons_area(seed):
    """Our model's predictions under coco-wholebody: its hands equal pycocotools on the same
    hands with the person's area; the parts it does not cover in full are not predicted."""
    from pifhands.annotations.sample import Annotation
    from pifhands.datasets.mapping import to_samples
    from pifhands.datasets.readers.coco import read_wholebody
    from pifhands.evaluation.protocols import evaluate_protocol

    data = json.loads(WB.read_text())
    samples = to_samples(read_wholebody(WB), "hand-body-nzl", "coco-wholebody")
    rng = np.random.default_rng(seed)
    predictions, results = {}, []
    for s in samples:
        for a in s.annotations:
            k = a.keypoints.copy()
            k[:, :2] += rng.normal(0, 1.5, size=(46, 2))
            k[:, 2] = np.where(a.keypoints[:, 2] > 0, rng.uniform(0.1, 1.0, 46), 0.0)
            k[k[:, 2] == 0, :2] = 0.0
            score = float(rng.uniform(0.1, 1.0))
            predictions.setdefault(s.image_id, []).append(Annotation("hand-body-nzl", k, score=score))
            body = np.zeros((17, 3))  # the arms, by name, in COCO's body order
            for coco_i, nzl_i in ((5, 44), (6, 45), (7, 42), (8, 43), (9, 0), (10, 21)):
                body[coco_i] = k[nzl_i]
            results.append({"image_id": s.image_id, "score": score, "keypoints": body.reshape(-1).tolist(),
                            "lefthand_kpts": k[:21].reshape(-1).tolist(),
                            "righthand_kpts": k[21:42].reshape(-1).tolist()})
    got = evaluate_protocol("coco-wholebody", samples, predictions, "hand-body-nzl", "coco-wholebody")["results"]
    for part, field in (("left_hand", "lefthand_kpts"), ("right_hand", "righthand_kpts")):
        want = reference(data, results, (field,), HAND)
        have = [got[part][k] for k in ("AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl")]
        assert have == pytest.approx(want, abs=1e-4), part
        assert got[part]["n_gt"] == sum(1 for a in data["annotations"] if any(v > 0 for v in a[field][2::3]))
    assert 0.05 < got["left_hand"]["AP"] < 0.99
    assert got["body"] == {"predicted": False, "covered": "6/17"} and got["face"]["predicted"] is False
    assert got["wholebody"]["predicted"] is False


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_one_command_scores_an_official_results_file(tmp_path):
    data = json.loads(WB.read_text())
    results = perturbed_results(data, 2)
    path, out = tmp_path / "results.json", tmp_path / "stats.json"
    path.write_text(json.dumps(results))
    proc = subprocess.run([sys.executable, "-m", "pifhands", "eval", "--dataset", "coco-wholebody", "--annotations",
                           str(WB), "--predictions", str(path), "--output", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    stats = json.loads(out.read_text())
    protocol = stats["metrics"]["protocol"]  # the layout of every stats file
    assert protocol["protocol"] == "coco-wholebody" and "left_hand" in proc.stdout
    assert protocol["results"]["foot"]["AP"] == pytest.approx(reference(data, results, ("foot_kpts",), FOOT)[0],
                                                              abs=1e-4)
    assert stats["AP"] == protocol["results"]["wholebody"]["AP"]
