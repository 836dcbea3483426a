"""Hostile annotation files: NaN, inf, huge and negative coordinates, wrong lengths, missing fields,
null or text values, repeated ids, file names leaving the dataset folder, broken .mat files; and
NaN in ground truth or predictions must not give a wrong score."""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

import numpy as np
import pytest

from pifhands.errors import UserError
from tests.helpers import posed_instance

W, H = 200, 160


def _hand(x0: float = 60.0, y0: float = 50.0) -> list[float]:
    ann = posed_instance("hand", (x0, y0), 60)
    return [round(float(v), 2) for v in ann.keypoints.reshape(-1)]


def _coco_hands(folder: Path, annotations: list[dict], images: list[dict] | None = None) -> Path:
    images = images if images is not None else [{"id": 1, "file_name": "a.jpg", "width": W, "height": H}]
    path = folder / "hands.json"
    path.write_text(json.dumps({"images": images, "annotations": annotations,
                                "categories": [{"id": 1, "name": "hand"}]}))
    return path


def _load(path: Path):
    from pifhands.datasets.registry import load_source

    return load_source("freihand", path, "hand")


def _entry(kps: list, **extra) -> dict:
    return {"id": 1, "image_id": 1, "category_id": 1, "keypoints": kps, "bbox": [30, 20, 60, 60], **extra}


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "huge", "1e300"])
def test_broken_coordinates_become_unlabelled_with_a_warning(tmp_path, caplog, value):
    kps = _hand()
    kps[3] = {"nan": float("nan"), "inf": float("inf"), "-inf": float("-inf"), "huge": 1e7, "1e300": 1e300}[value]
    path = _coco_hands(tmp_path, [_entry(kps)])
    with caplog.at_level(logging.WARNING):
        samples = _load(path)
    ann = samples[0].annotations[0]
    assert ann.keypoints[1, 2] == 0 and (ann.keypoints[0, 2] > 0) and ann.n_labelled == 20
    assert np.isfinite(ann.keypoints).all()
    assert any("taken as not labelled" in r.getMessage() for r in caplog.records)


def test_slightly_negative_coordinates_stay(tmp_path, caplog):
    kps = _hand(10, 10)
    kps[0] = -4.0
    with caplog.at_level(logging.WARNING):
        ann = _load(_coco_hands(tmp_path, [_entry(kps)]))[0].annotations[0]
    assert ann.keypoints[0, 0] == -4.0 and ann.keypoints[0, 2] > 0 and not caplog.records


MALFORMED = {
    "20 keypoints": lambda: [_entry(_hand()[:60])],
    "keypoints missing": lambda: [{"id": 1, "image_id": 1, "bbox": [0, 0, 1, 1]}],
    "keypoints null": lambda: [_entry(None)],
    "keypoints text": lambda: [_entry("x" * 63)],
    "a text value": lambda: [_entry(_hand()[:62] + ["oops"])],
    "image_id missing": lambda: [{"id": 1, "keypoints": _hand()}],
    "image_id null": lambda: [{"id": 1, "image_id": None, "keypoints": _hand()}],
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_annotations_are_one_line_errors_naming_the_file(tmp_path, case):
    path = _coco_hands(tmp_path, MALFORMED[case]())
    with pytest.raises(UserError) as info:
        _load(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("images", [
    [{"id": 1, "width": W, "height": H}],  # file_name missing
    [{"file_name": "a.jpg", "width": W, "height": H}],  # id missing
    [{"id": 1, "file_name": "a.jpg", "width": "wide", "height": H}],
])
def test_malformed_image_entries(tmp_path, images):
    with pytest.raises(UserError, match="malformed"):
        _load(_coco_hands(tmp_path, [_entry(_hand())], images))


def test_repeated_image_ids_are_refused(tmp_path):
    images = [{"id": 1, "file_name": n, "width": W, "height": H} for n in ("a.jpg", "b.jpg")]
    with pytest.raises(UserError, match="image id 1 appears more than once"):
        _load(_coco_hands(tmp_path, [_entry(_hand())], images))


def test_file_names_leaving_the_dataset_folder_are_skipped(tmp_path, caplog):
    data = tmp_path / "data"
    data.mkdir()
    names = ["a.jpg", "../../etc/passwd", "/etc/hostname", "sub/../../x.jpg", "sub/ok.jpg"]
    images = [{"id": i + 1, "file_name": n, "width": W, "height": H} for i, n in enumerate(names)]
    anns = [{**_entry(_hand()), "id": i + 1, "image_id": i + 1} for i in range(len(names))]
    with caplog.at_level(logging.WARNING):
        samples = _load(_coco_hands(data, anns, images))
    assert sorted(s.file_name for s in samples) == ["a.jpg", "sub/ok.jpg"]
    assert any("leaves the dataset folders" in r.getMessage() for r in caplog.records)


def test_panoptic_and_mpii_json_missing_fields(tmp_path):
    from pifhands.datasets.registry import load_source

    pan = tmp_path / "hands_v143_14817.json"
    pan.write_text(json.dumps({"root": [{"img_width": W, "img_height": H, "joint_self": [[1, 2, 1]] * 21}]}))
    with pytest.raises(UserError, match="lacks the field 'img_paths'"):
        load_source("panoptic", pan, "hand")
    mpii = tmp_path / "valid.json"
    mpii.write_text(json.dumps([{"image": "a.jpg", "joints": [[1, 2]] * 15, "joints_vis": [1] * 16}]))
    with pytest.raises(UserError, match="malformed mpii-json"):
        load_source("mpii", mpii, "body-mpii")


@pytest.mark.parametrize("content", [b"", b"MATLAB 5.0 MAT-file" + b"\x00" * 40, b"\x00" * 200])
def test_broken_mat_files_do_not_abort_the_search(tmp_path, content):
    from pifhands.datasets.registry import detect_format, find_annotations

    folder = tmp_path / "mpii"
    folder.mkdir()
    (folder / "broken.mat").write_bytes(content)
    with pytest.raises(UserError, match="MATLAB"):
        detect_format(folder / "broken.mat")
    assert find_annotations("mpii", folder) == []


def test_cmu_hand_file_with_nan_points(tmp_path, caplog):
    from pifhands.datasets.registry import load_source

    split = tmp_path / "hand_labels" / "manual_test"
    split.mkdir(parents=True)
    pts = np.asarray(_hand(), dtype=float).reshape(21, 3)
    pts[:, 2] = 1
    pts[5, 0] = float("nan")
    (split / "000001_01_l.json").write_text(json.dumps({"hand_pts": pts.tolist(), "is_left": 1}))
    with caplog.at_level(logging.WARNING):
        samples = load_source("mpii-nzl", split, "hand")
    assert samples[0].annotations[0].n_labelled == 20 and np.isfinite(samples[0].annotations[0].keypoints).all()


# ---- scores ---------------------------------------------------------------------------------------
def _ground_truth(tmp_path: Path, nan: bool):
    kps = _hand()
    if nan:
        kps[0] = float("nan")
    return _load(_coco_hands(tmp_path, [_entry(kps)]))


def test_nan_in_ground_truth_does_not_give_junk_predictions_ap_1(tmp_path):
    """Point 12: one NaN coordinate in the ground truth made junk predictions score AP 1.000."""
    from pifhands.annotations.sample import Annotation
    from pifhands.evaluation.coco import evaluate_oks

    samples = _ground_truth(tmp_path, nan=True)
    junk = Annotation("hand", np.c_[np.full((21, 2), 150.0), np.ones(21)], score=0.9)
    assert evaluate_oks(samples, {1: [junk]}, "hand")["AP"] < 0.1
    good = samples[0].annotations[0].copy()
    good.score = 0.9
    assert evaluate_oks(samples, {1: [good]}, "hand")["AP"] > 0.99


def _results(tmp_path: Path, keypoints: list) -> Path:
    path = tmp_path / "results.json"
    path.write_text(json.dumps([{"image_id": 1, "category_id": 1, "keypoints": keypoints, "score": 0.9}]))
    return path


def test_nan_predictions_score_nothing(tmp_path, caplog):
    """Point 12: all-NaN predictions scored AP 0.663 through `eval --predictions`."""
    from pifhands.annotations.prediction import read_annotations as read_predictions
    from pifhands.evaluation.coco import evaluate_oks

    samples = _ground_truth(tmp_path, nan=False)
    with caplog.at_level(logging.WARNING):
        preds = read_predictions(str(_results(tmp_path, [float("nan")] * 63)), "hand")
    assert preds == {1: []} or preds.get(1, []) == []
    assert evaluate_oks(samples, preds, "hand")["AP"] == 0.0
    half = np.asarray(_hand(), dtype=float)
    half[: 30] = float("nan")
    preds = read_predictions(str(_results(tmp_path, half.tolist())), "hand")
    stats = evaluate_oks(samples, preds, "hand")
    assert np.isfinite(preds[1][0].keypoints).all() and stats["AP"] < 0.5


@pytest.mark.parametrize("keypoints", [[1.0] * 60, "x", None, [1.0] * 62 + ["a"]])
def test_malformed_predictions_are_one_line_errors(tmp_path, keypoints):
    from pifhands.annotations.prediction import read_annotations as read_predictions

    with pytest.raises(UserError) as info:
        read_predictions(str(_results(tmp_path, keypoints)), "hand")
    assert "results.json" in str(info.value) and "\n" not in str(info.value)


# ---- the encoder ----------------------------------------------------------------------------------
@pytest.mark.parametrize("far", [1e4, 1e7, 1e20, 1e300])
def test_huge_coordinates_cost_no_memory_in_the_encoder(far):
    """Point 17: a joint at 1e7 added 1.6 GB, larger ones asked for 896 PiB; now it is not labelled."""
    from pifhands.fields.encoder import encode_annotations

    ann = posed_instance("hand", (60, 60), 50)
    broken = ann.copy()
    broken.keypoints[3, :2] = [far, -far]
    unlabelled = ann.copy()
    unlabelled.keypoints[3] = 0.0
    start = time.process_time()
    got = encode_annotations([broken], "hand", 128, 128).to_dict()
    assert time.process_time() - start < 0.5
    want = encode_annotations([unlabelled], "hand", 128, 128).to_dict()
    for key in ("cif_conf", "caf_conf"):
        np.testing.assert_array_equal(got[key], want[key])


def test_off_frame_joint_within_an_image_side_keeps_its_bones():
    from pifhands.fields.encoder import encode_annotations
    from pifhands.skeletons import get_model

    ann = posed_instance("hand", (20, 60), 50)
    ann.keypoints[0, :2] = [-60, 60]  # the wrist 60 px left of a 128 px image
    t = encode_annotations([ann], "hand", 128, 128)
    b = [i for i, bone in enumerate(get_model("hand").bones) if 0 in bone]
    assert np.nansum(t.caf_conf[b]) > 0
