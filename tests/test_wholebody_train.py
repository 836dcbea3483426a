"""Training the `wholebody` model on COCO-WholeBody: the reader's 133 keypoints in the official
order, invalid parts unlabelled (with their regions), a one-step `pifhands train` on a tiny
constructed folder, predict / eval with its checkpoint, and the coco-wholebody protocol on an oracle."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from pifhands.cli.main import main
from pifhands.network.checkpoint import read_checkpoint
from tests.helpers import FIXTURES, needs_fixture, posed_instance
from tests.test_protocol_wholebody import BODY, FIELDS, FOOT, HAND, face_sigmas, reference

WB = FIXTURES / "mmpose_samples" / "coco" / "test_coco_wholebody.json"
#: where each official field lies in the `wholebody` model's 133 keypoints (the official order)
SPANS = {"keypoints": (0, 17), "foot_kpts": (17, 23), "face_kpts": (23, 91), "lefthand_kpts": (91, 112),
         "righthand_kpts": (112, 133)}


def _official(ann: dict) -> np.ndarray:
    """(133, 3): a file entry's five fields one after the other, as the official evaluation stacks them."""
    return np.concatenate([np.asarray(ann[f], dtype=np.float64).reshape(-1, 3) for f in FIELDS])


def _entry(kps: np.ndarray, ann_id: int, image_id: int, **fields) -> dict:
    """A COCO-WholeBody annotation of 133 keypoints (official order), every part valid unless `fields` say so."""
    lab = kps[kps[:, 2] > 0, :2]
    lo, hi = lab.min(axis=0), lab.max(axis=0)
    out = {"id": ann_id, "image_id": image_id, "category_id": 1, "iscrowd": 0,
           "bbox": [float(lo[0]), float(lo[1]), float(hi[0] - lo[0]), float(hi[1] - lo[1])],
           "area": float(np.prod(hi - lo)) * 0.7, "num_keypoints": int((kps[:17, 2] > 0).sum()),
           "face_valid": True, "foot_valid": True, "lefthand_valid": True, "righthand_valid": True,
           "face_box": [0, 0, 0, 0], "lefthand_box": [0, 0, 0, 0], "righthand_box": [0, 0, 0, 0]}
    for f, (a, b) in SPANS.items():
        out[f] = kps[a:b].reshape(-1).tolist()
    out.update(fields)
    return out


def _two_people(tmp_path: Path) -> tuple[Path, dict]:
    """One image: person 1 fully labelled with distinct values; person 2 with its face, left hand and
    feet marked invalid (its file still lists face points, which must not be read)."""
    k1 = np.column_stack([np.arange(133) + 10.0, np.full(133, 50.0), np.full(133, 2.0)])
    k1[5, 2] = 1.0  # an occluded shoulder keeps its flag
    k1[100, 2] = 0.3  # a fractional hand flag counts as labelled (occluded)
    k1[[9, 10, 91, 112], 1] = (61, 62, 63, 64)  # body wrists and hand roots: four different points
    k2 = np.column_stack([np.arange(133) * 0.5 + 200.0, np.full(133, 300.0), np.full(133, 2.0)])
    k2[0:5] = ((240, 150, 2), (236, 146, 2), (244, 146, 2), (230, 148, 2), (250, 148, 2))  # nose, eyes, ears
    k2[15], k2[16] = (225, 380, 2), (255, 380, 2)  # ankles
    k2[[7, 9]] = ((220, 240, 2), (220, 270, 2))  # left elbow, left wrist
    invalid = _entry(k2, 2, 1, face_valid=False, face_box=[228, 136, 26, 28], lefthand_valid=False,
                     foot_valid=False)
    invalid["foot_kpts"] = [0.0] * 18
    invalid["lefthand_kpts"] = [0.0] * 63
    data = {"images": [{"id": 1, "file_name": "a.jpg", "width": 400, "height": 420}],
            "annotations": [_entry(k1, 1, 1), invalid], "categories": [{"id": 1, "name": "person"}]}
    path = tmp_path / "coco_wholebody_val_v1.0.json"
    path.write_text(json.dumps(data))
    return path, data


def test_reader_gives_all_133_keypoints_in_the_official_order_and_invalid_parts_unlabelled(tmp_path):
    from pifhands.annotations.sample import samples_from_coco, samples_to_coco
    from pifhands.datasets.mapping import mapping_for
    from pifhands.datasets.registry import load_source
    from pifhands.fields.encoder import encode_sample
    from pifhands.skeletons import get_model

    path, data = _two_people(tmp_path)
    km = get_model("wholebody")
    assert mapping_for("wholebody").parts == ("face", "left_hand", "right_hand", "body", "feet", "head")
    sample = load_source("coco-wholebody", path, "wholebody")[0]
    assert sample.known_types.all() and len(sample.known_types) == 133  # the source annotates every type
    full, part = sample.annotations
    want = _official(data["annotations"][0])
    np.testing.assert_array_equal(full.keypoints[:, :2], want[:, :2])
    assert full.keypoints[5, 2] == 1 and full.keypoints[100, 2] == 1 \
        and (np.delete(full.keypoints[:, 2], [5, 100]) == 2).all()
    # the body's wrists are the body's, the hand roots the hands' first joints
    assert full.keypoints[[km.index("left_wrist"), km.index("left_hand_root"),
                           km.index("right_hand_root")], 1].tolist() == [61, 63, 64]
    assert full.bbox.tolist() == data["annotations"][0]["bbox"] and full.area == data["annotations"][0]["area"]
    # person 2: face, feet and left hand not labelled; body, head and right hand as stated
    lab = part.keypoints[:, 2] > 0
    off = {f: lab[a:b] for f, (a, b) in SPANS.items()}
    assert not off["face_kpts"].any() and not off["foot_kpts"].any() and not off["lefthand_kpts"].any()
    assert off["keypoints"].all() and off["righthand_kpts"].all()
    np.testing.assert_array_equal(part.keypoints[lab, :2], _official(data["annotations"][1])[lab, :2])
    # regions without loss: the stated face box, a square on each ankle, the box the left forearm points to
    boxes = np.asarray(sample.unlabelled_boxes)
    assert len(boxes) == 4
    assert [228, 136, 26, 28] in boxes.tolist()
    centres = boxes[:, :2] + boxes[:, 2:] / 2
    for ankle in ((225, 380), (255, 380)):
        assert np.isclose(centres, ankle).all(axis=1).any()
    assert np.isclose(centres, (220, 285)).all(axis=1).any()  # wrist + half the elbow -> wrist forearm
    # a model without face or feet keeps only the hand region
    assert len(load_source("coco-wholebody", path, "hand-body-nzl")[0].unlabelled_boxes) == 1
    t = encode_sample(sample)
    face = list(km.parts["face"])
    assert np.isnan(t.cif_conf[face, round(150 / 8), round(241 / 8)]).all()  # person 2's face: no loss
    assert (t.cif_conf[face, round(50 / 8), :] == 1).any()                   # person 1's face: positive
    back = samples_from_coco(samples_to_coco([sample], "wholebody"), "wholebody")[0]
    np.testing.assert_allclose(back.annotations[0].keypoints, full.keypoints)
    np.testing.assert_allclose(back.unlabelled_boxes, sample.unlabelled_boxes, atol=1e-3)


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_fixture_people_keep_every_official_keypoint_their_box_and_area():
    from pifhands.datasets.registry import load_source

    data = json.loads(WB.read_text())
    by_id = {a["id"]: a for a in data["annotations"]}
    samples = load_source("coco-wholebody", WB, "wholebody")
    anns = [a for s in samples for a in s.annotations]
    assert len(anns) == sum(1 for a in data["annotations"] if (_official(a)[:, 2] > 0).any()) == 12
    for a in anns:
        g = by_id[a.extra["coco_id"]]
        want = _official(g)
        np.testing.assert_array_equal(a.keypoints[:, 2] > 0, want[:, 2] > 0)
        np.testing.assert_allclose(a.keypoints[want[:, 2] > 0, :2], want[want[:, 2] > 0, :2])
        assert a.bbox.tolist() == g["bbox"] and a.area == g["area"]
        for valid, field in (("face_valid", "face_kpts"), ("foot_valid", "foot_kpts"),
                             ("lefthand_valid", "lefthand_kpts"), ("righthand_valid", "righthand_kpts")):
            if not g[valid]:
                s, e = SPANS[field]
                assert not (a.keypoints[s:e, 2] > 0).any()
    # every invalid face with a stated box or labelled head points is a region without loss
    n_faces = sum(1 for g in data["annotations"] if not g["face_valid"] and not g["iscrowd"]
                  and (any(g["face_box"]) or any(v > 0 for v in g["keypoints"][2:15:3])))
    image_names = {s.image_id: s for s in samples}
    assert n_faces > 0
    regions = sum(len(s.unlabelled_boxes) for s in image_names.values())
    n_hands = sum(1 for g in data["annotations"] for side in ("left", "right") if not g[f"{side}hand_valid"]
                  and (any(g[f"{side}hand_box"]) or g["keypoints"][3 * (9 if side == "left" else 10) + 2] > 0))
    n_feet = sum(1 for g in data["annotations"] if not g["foot_valid"]
                 for j in (15, 16) if g["keypoints"][3 * j + 2] > 0)
    assert regions == n_faces + n_hands + n_feet


def _tiny_folder(root: Path, size: int = 97) -> Path:
    """<root>/coco-wholebody: a train and a val file of one drawn person each (all 133 keypoints)."""
    folder = root / "coco-wholebody"
    (folder / "annotations").mkdir(parents=True)
    for split in ("train", "val"):
        (folder / f"{split}2017").mkdir()
        a = posed_instance("wholebody", (48.0, 50.0), 80.0)
        img = np.full((size, size, 3), 30, np.uint8)
        for x, y, _ in a.keypoints:
            cv2.circle(img, (int(x), int(y)), 1, (200, 220, 90), -1)
        cv2.imwrite(str(folder / f"{split}2017" / "000000000001.jpg"), img)
        data = {"images": [{"id": 1, "file_name": "000000000001.jpg", "width": size, "height": size}],
                "annotations": [_entry(a.keypoints, 7, 1)], "categories": [{"id": 1, "name": "person"}]}
        (folder / "annotations" / f"coco_wholebody_{split}_v1.0.json").write_text(json.dumps(data))
    return folder


def test_the_recipe_trains_wholebody_on_coco_wholebody_without_a_hand_zoom():
    from pifhands.training import recipe as cfg

    text = (Path(__file__).resolve().parents[1] / "configs" / "wholebody.json").read_text()
    assert "hand_zoom" not in text
    c = cfg.load_recipe("wholebody")
    assert (c["model"], c["dataset"]) == ("wholebody", "coco-wholebody") and not c["hand_zoom"]["enabled"]


def test_one_training_step_then_predict_and_eval_with_the_checkpoint(tmp_path, capsys):
    folder = _tiny_folder(tmp_path / "data")
    out = tmp_path / "run"
    threads = torch.get_num_threads()
    try:
        rc = main(["train", "--model", "wholebody", "--dataset", "coco-wholebody",
                   "--data-root", str(tmp_path / "data"),
                   "--out", str(out), "--epochs", "1", "--batch-size", "1", "--crop-size", "65",
                   "--backbone", "compact-tiny", "--val-images", "1", "--workers", "0", "--threads", "1",
                   "--no-progress"])
    finally:
        torch.set_num_threads(threads)
    assert rc == 0
    meta = read_checkpoint(out / "last.pt")["meta"]
    config = meta["config"]
    assert meta["keypoint_model"] == "wholebody" and config["dataset"] == "coco-wholebody"
    assert config["augment"]["base_scale"] == 1.0  # from configs/wholebody.json
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert (log[0]["n_train"], log[0]["n_val"]) == (1, 1)  # the train and val files, one person each
    assert [r["step"] for r in log if r.get("type") == "train"] == [1]
    assert np.isfinite(next(r for r in log if "val_loss" in r)["val_loss"])
    preds = tmp_path / "preds"
    assert main(["predict", "--checkpoint", str(out / "last.pt"), str(folder / "val2017"), "-o", str(preds),
                 "--no-progress"]) == 0
    written = json.loads((preds / "000000000001.json").read_text())
    assert written["model"] == "wholebody" and len(written["keypoint_names"]) == 133
    stats_path = tmp_path / "stats.json"
    assert main(["eval", "--checkpoint", str(out / "last.pt"), "--dataset", "coco-wholebody", "--annotations",
                 str(folder / "annotations" / "coco_wholebody_val_v1.0.json"), "--output", str(stats_path),
                 "--no-progress"]) == 0
    stats = json.loads(stats_path.read_text())
    protocol = stats["metrics"]["protocol"]
    assert stats["model"] == "wholebody" and protocol["protocol"] == "coco-wholebody"
    assert all(protocol["results"][p]["predicted"] for p in ("body", "foot", "face",
                                                             "left_hand", "right_hand", "wholebody"))
    assert protocol["results"]["face"]["n_gt"] == 1


def test_the_protocol_on_a_wholebody_oracle_of_separate_people_is_perfect(tmp_path):
    from pifhands.datasets.registry import load_source
    from pifhands.evaluation.oracle import oracle_predictions
    from pifhands.evaluation.protocols import evaluate_protocol
    from pifhands.decoder.config import DecoderConfig
    from pifhands.fields.encoder import FieldConfig

    images, anns = [], []
    for i, centre in enumerate(((80.0, 100.0), (250.0, 110.0))):
        a = posed_instance("wholebody", centre, 150.0)
        anns.append(_entry(a.keypoints, 1 + i, 1))
    images.append({"id": 1, "file_name": "a.jpg", "width": 330, "height": 220})
    path = tmp_path / "wb.json"
    path.write_text(json.dumps({"images": images, "annotations": anns, "categories": [{"id": 1, "name": "person"}]}))
    samples = load_source("coco-wholebody", path, "wholebody")
    predictions, _ = oracle_predictions(samples, "wholebody", FieldConfig(), DecoderConfig(), 0.0, 0, None)
    assert len(predictions[1]) == 2
    got = evaluate_protocol(None, samples, predictions, "wholebody", "coco-wholebody")
    assert got["protocol"] == "coco-wholebody"
    for part in ("body", "foot", "face", "left_hand", "right_hand", "wholebody"):
        assert got["results"][part]["AP"] == pytest.approx(1.0), part


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_the_protocol_on_the_fixture_oracle_equals_pycocotools():
    """Oracle predictions of the fixture, put into the official results format by the field spans
    (not by the project's converter), scored by pycocotools per part with the file's annotations."""
    from pifhands.datasets.registry import load_source
    from pifhands.decoder.config import DecoderConfig
    from pifhands.evaluation.oracle import oracle_predictions
    from pifhands.evaluation.protocols import evaluate_protocol
    from pifhands.fields.encoder import FieldConfig

    data = json.loads(WB.read_text())
    samples = load_source("coco-wholebody", WB, "wholebody")
    predictions, _ = oracle_predictions(samples, "wholebody", FieldConfig(), DecoderConfig(instance_threshold=0.0),
                                        0.0, 0, None)
    results = []
    for image_id, preds in predictions.items():
        for p in preds:
            entry = {"image_id": int(image_id), "category_id": 1, "score": float(p.score)}
            entry.update({f: p.keypoints[a:b].reshape(-1).tolist() for f, (a, b) in SPANS.items()})
            results.append(entry)
    got = evaluate_protocol("coco-wholebody", samples, predictions, "wholebody", "coco-wholebody")["results"]
    sigmas = {"body": BODY, "foot": FOOT, "face": face_sigmas(), "left_hand": HAND, "right_hand": HAND}
    fields = dict(zip(("body", "foot", "face", "left_hand", "right_hand"), FIELDS))
    keys = ("AP", "AP50", "AP75", "APm", "APl", "AR", "AR50", "AR75", "ARm", "ARl")
    for part, field in fields.items():
        assert [got[part][k] for k in keys] == pytest.approx(reference(data, results, (field,), sigmas[part]), abs=1e-4)
    wholebody = BODY + FOOT + face_sigmas() + HAND + HAND
    assert [got["wholebody"][k] for k in keys] == pytest.approx(reference(data, results, FIELDS, wholebody), abs=1e-4)
    assert got["face"]["AP"] == pytest.approx(1.0) and got["left_hand"]["AP"] == pytest.approx(1.0)
