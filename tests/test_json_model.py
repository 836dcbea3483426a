"""A keypoint model the code has never seen, given as a JSON file, end to end through the CLI.

The model: the wrists and fingertips of both hands (12 joints, named as the hand models name
them), a bone from each wrist to each of its fingertips and one between the wrists, which makes a
person one connected instance (without it the decoder finds each hand as an instance of its
own). It runs through synth, the oracle, training on the synthetic world and on a real
source's layout (so the datasets' mapping by keypoint names fills it), prediction with
overlays, and evaluation of the checkpoint.
"""
from __future__ import annotations

import json

import pytest

from pifhands import skeletons
from pifhands.cli.main import main

TIPS = ("thumb4", "index4", "middle4", "ring4", "little4")
SIDES = ("left", "right")
NAMES = [f"{side}_{joint}" for side in SIDES for joint in ("wrist",) + TIPS]

#: upright person facing the camera (its left hand on the image's right), hands raised; y down
LEFT_POSE = [[1.7, -0.2], [2.1, -0.55], [1.8, -0.9], [1.7, -0.95], [1.6, -0.9], [1.5, -0.75]]
COLORS = ["#f0f0f0", "#ff4040", "#ffb000", "#40d040", "#30a0ff", "#c050ff"]

MODEL = {
    "name": "hand-tips-12",
    "description": "wrists and fingertips of both hands",
    "keypoints": NAMES,
    "bones": [[f"{side}_wrist", f"{side}_{tip}"] for side in SIDES for tip in TIPS] + [["left_wrist", "right_wrist"]],
    "sigmas": [0.029, 0.047, 0.035, 0.024, 0.021, 0.031] * 2,
    "flip": {f"{a}_{joint}": f"{b}_{joint}" for a, b in (SIDES, SIDES[::-1]) for joint in ("wrist",) + TIPS},
    "pose": LEFT_POSE + [[-x, y] for x, y in LEFT_POSE],
    "score_weights": [1.0] * 12,
    "keypoint_colors": COLORS * 2,
    "bone_colors": COLORS[1:] * 2 + ["#f0f0f0"],
    "parts": {f"{side}_hand": [f"{side}_{joint}" for joint in ("wrist",) + TIPS] for side in SIDES},
}

#: the fast settings of the training tests: a tiny network on small crops, one short epoch
FAST_TRAIN = ["--backbone", "compact-tiny", "--crop-size", "65", "--epochs", "1", "--batch-size", "2",
              "--workers", "0", "--val-images", "2", "--no-progress"]
#: thresholds low enough that a barely trained network predicts something to draw and score
LOW_THRESHOLDS = ["--seed-threshold", "0.005", "--instance-threshold", "0.0", "--keypoint-threshold", "0.0",
                  "--cif-threshold", "0.005", "--caf-threshold", "0.005"]


def cli(*argv: str) -> int:
    """One `pifhands` command, as in a fresh process: no model is known from an earlier command."""
    skeletons.forget()
    return main(list(argv))


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("model") / "hand-tips-12.json"
    path.write_text(json.dumps(MODEL, indent=1))
    return path


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    """The synthetic world written in the on-disk layout of MPII+NZL (CMU hand_labels)."""
    root = tmp_path_factory.mktemp("root")
    for split, n in (("train", 4), ("val", 2)):
        assert cli(*["synth", "--layout", "mpii-nzl", "--split", split, "--images", str(n), "--preset", "bench",
                     "--workers", "1", "--out", str(root / "synthetic-mpii-nzl")]) == 0
    return root


@pytest.fixture(scope="module")
def checkpoint(model_file, data_root, tmp_path_factory):
    """A network of the JSON model trained for a few steps on the real-layout source."""
    out = tmp_path_factory.mktemp("run-real")
    assert cli("train", "--model", str(model_file), "--dataset", "synthetic-mpii-nzl", "--data-root",
               str(data_root), "--out", str(out), *FAST_TRAIN) == 0
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    config = log[0].get("config", log[0])
    assert config["model"] == str(model_file)
    assert any("loss" in rec for rec in log[1:]), "no training step was logged"
    return out / "last.pt"


def test_the_model_is_new_and_loads():
    from pifhands.skeletons import from_dict, list_models

    km = from_dict(MODEL)
    assert km.name not in list_models() and km.n_keypoints == 12 and km.n_bones == 11
    assert set(km.to_dict()) == set(MODEL)
    assert km.keypoints[km.flip[km.index("left_ring4")]] == "right_ring4"


def test_synth_and_oracle_score_the_json_model(model_file, tmp_path):
    assert cli("synth", "--preset", "bench", "--images", "2", "--workers", "1", "--out", str(tmp_path / "s")) == 0
    assert (tmp_path / "s" / "images" / "000001.jpg").is_file()
    stats_file = tmp_path / "oracle.json"
    assert cli("eval", "--oracle", "--model", str(model_file), "--dataset", "synthetic", "--images", "6",
               "--output", str(stats_file)) == 0
    stats = json.loads(stats_file.read_text())
    assert stats["n_gt"] > 10
    assert stats["AP"] > 0.95 and stats["AR"] > 0.95


def test_real_layout_records_fill_the_json_model_by_names(model_file, data_root):
    from pifhands.datasets.registry import load_records
    from pifhands.skeletons import get_model

    nzl = dict(load_records("synthetic-mpii-nzl", data_root / "synthetic-mpii-nzl", "hand-body-nzl", "val"))
    tips = dict(load_records("synthetic-mpii-nzl", data_root / "synthetic-mpii-nzl", str(model_file), "val"))
    assert tips and tips.keys() == nzl.keys()
    full, km = get_model("hand-body-nzl"), get_model(str(model_file))
    rows = [full.index(name) for name in km.keypoints]
    n = 0
    for path, sample in tips.items():
        assert sample.model == km.name and sample.known_types.tolist() == nzl[path].known_types[rows].tolist()
        by_person = {a.extra["person"]: a for a in nzl[path].annotations}
        for ann in sample.annotations:
            assert (ann.keypoints == by_person[ann.extra["person"]].keypoints[rows]).all()
            n += int(ann.n_labelled)
    assert n > 0


def test_training_on_the_synthetic_world(model_file, tmp_path):
    out = tmp_path / "run"
    assert cli("train", "--model", str(model_file), "--dataset", "synthetic", "--train-images", "16",
               "--out", str(out), "--set", f"data.cache_dir={tmp_path / 'cache'}", *FAST_TRAIN) == 0
    assert (out / "last.pt").is_file()


def test_predict_writes_json_and_draws_overlays(data_root, checkpoint, tmp_path):
    image = sorted((data_root / "synthetic-mpii-nzl" / "hand_labels" / "manual_test").glob("*.jpg"))[0]
    preds, overlays = tmp_path / "preds", tmp_path / "overlays"
    assert cli("predict", str(image), "--checkpoint", str(checkpoint), "-o", str(preds),
               "--image-output", str(overlays), *LOW_THRESHOLDS) == 0
    record = json.loads((preds / f"{image.stem}.json").read_text())
    assert record["model"] == MODEL["name"] and record["annotations"]
    assert all(len(a["keypoints"]) == 3 * 12 for a in record["annotations"])
    drawn = [p for p in overlays.iterdir() if not p.name.startswith(".")]  # the list of written files aside
    assert len(drawn) == 1 and drawn[0].stat().st_size > 0


def test_eval_scores_the_checkpoint(model_file, data_root, checkpoint, tmp_path):
    stats_file = tmp_path / "eval.json"
    assert cli("eval", "--checkpoint", str(checkpoint), "--model", str(model_file), "--dataset", "synthetic-mpii-nzl",
               "--annotations", str(data_root / "synthetic-mpii-nzl" / "hand_labels" / "manual_test"),
               "--output", str(stats_file)) == 0
    stats = json.loads(stats_file.read_text())
    assert stats["model"] == MODEL["name"] and stats["n_gt"] > 0 and 0.0 <= stats["AP"] <= 1.0
