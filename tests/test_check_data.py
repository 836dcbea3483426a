"""`pifhands check-data` on miniature data roots with injected problems, and on the fixtures."""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from pifhands.cli import check_data
from pifhands.datasets.checks import check_data_root, duplicate_groups
from pifhands.datasets.layouts import (write_cmu_hands, write_mpii_json, write_mpii_release, write_panoptic_hands)
from tests.test_layouts import make_images
from tests.helpers import FIXTURES



def run_cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    check_data.register(parser.add_subparsers())
    args = parser.parse_args(["check-data", *argv])
    return args.func(args)


def build_root(tmp_path: Path, inject: bool = True) -> Path:
    """mpii (RELEASE .mat + annot JSON), mpii-nzl (per-hand tree), panoptic (hands_v143), coco-wholebody."""
    root = tmp_path / "data"
    images = make_images(tmp_path, n=3)
    write_mpii_release(images, root / "mpii")
    json_path = write_mpii_json(images, root / "mpii", split="valid", head_boxes=False)
    split = write_cmu_hands(images, root / "mpii-nzl", annotated=[[True, False, True]] * 3)
    v143 = write_panoptic_hands(images, root / "panoptic")
    coco = root / "coco-wholebody" / "annotations"
    coco.mkdir(parents=True)
    shutil.copyfile(images[0].image, root / "coco-wholebody" / "val.png")
    p = images[0].persons[0]
    body17 = np.zeros((17, 3))
    body17[[5, 6, 7, 8, 9, 10, 11, 12]] = p["body"][[13, 12, 14, 11, 15, 10, 3, 2]]
    ann = {"id": 1, "image_id": 7, "category_id": 1, "iscrowd": 0, "bbox": [0, 0, 10, 10], "area": 100,
           "keypoints": body17.reshape(-1).tolist(), "num_keypoints": 8,
           "lefthand_kpts": p["left_hand"].reshape(-1).tolist(), "righthand_kpts": [0.0] * 63,
           "lefthand_valid": True, "righthand_valid": False, "lefthand_box": [0, 0, 5, 5], "righthand_box": [0] * 4}
    (coco / "coco_wholebody_val_v1.0.json").write_text(json.dumps(
        {"images": [{"id": 7, "file_name": "val.png", "width": 160, "height": 120}], "annotations": [ann]}))
    if inject:
        (split / "scene001_03_r.jpg").unlink()  # a missing image
        data = json.loads(v143.read_text())
        data["root"][4]["joint_self"][3][0] = -50.0  # a keypoint at x = -50
        v143.write_text(json.dumps(data))
        imgs = v143.parent / "imgs"
        shutil.copyfile(imgs / "00000001.jpg", imgs / "00000003.jpg")  # a duplicated file
        rows = json.loads(json_path.read_text())
        joints = rows[1]["joints"]
        joints[3], joints[5] = joints[5], joints[3]  # left hip <-> left ankle
        json_path.write_text(json.dumps(rows))
    return root


def test_injected_problems(tmp_path, capsys):
    root = build_root(tmp_path)
    assert run_cli(["--data-root", str(root)]) == 1
    out = capsys.readouterr().out
    assert "dataset" in out.splitlines()[0] and "missing" in out.splitlines()[0]
    reports = {(r.dataset, Path(r.path).name): r for r in check_data_root(root)}
    assert set(reports) == {("mpii", "mpii_human_pose_v1_u12_1.mat"), ("mpii", "valid.json"),
                            ("mpii-nzl", "manual_train"), ("panoptic", "hands_v143_14817.json"),
                            ("coco-wholebody", "coco_wholebody_val_v1.0.json")}
    counts = {k: (r.images, r.persons, r.hands) for k, r in reports.items()}
    assert counts[("mpii", "mpii_human_pose_v1_u12_1.mat")] == (3, 9, 0)
    assert counts[("mpii", "valid.json")] == (3, 9, 0)
    assert counts[("mpii-nzl", "manual_train")] == (3, 6, 12)  # person 2 of each image unannotated
    assert counts[("panoptic", "hands_v143_14817.json")] == (3, 9, 9)
    assert counts[("coco-wholebody", "coco_wholebody_val_v1.0.json")] == (1, 1, 1)
    nzl = reports[("mpii-nzl", "manual_train")]
    assert nzl.count("missing-image") == 1 and nzl.errors == 1 and nzl.count("duplicate") == 0
    pan = reports[("panoptic", "hands_v143_14817.json")]
    assert pan.count("outside") == 1 and pan.count("duplicate") == 1 and pan.errors == 1
    js = reports[("mpii", "valid.json")]
    assert js.count("joint-order") == 1 and js.errors == 0
    assert reports[("mpii", "mpii_human_pose_v1_u12_1.mat")].problems == []
    assert reports[("coco-wholebody", "coco_wholebody_val_v1.0.json")].problems == []
    for text in ("missing-image", "scene001_03_r.jpg", "outside", "(-50.0,", "duplicate", "00000003.jpg",
                 "left_hip<->left_ankle"):
        assert text in out


def test_clean_root_and_options(tmp_path, capsys):
    root = build_root(tmp_path, inject=False)
    assert run_cli(["--data-root", str(root), "--json", str(tmp_path / "r.json")]) == 0
    summary = json.loads((tmp_path / "r.json").read_text())
    assert summary["errors"] == 0 and len(summary["sources"]) == 5
    shutil.copyfile(root / "panoptic" / "hand143_panopticdb" / "imgs" / "00000001.jpg",
                    root / "panoptic" / "hand143_panopticdb" / "imgs" / "00000002.jpg")
    assert run_cli(["--data-root", str(root), "--dataset", "panoptic"]) == 0  # a warning only
    assert run_cli(["--data-root", str(root), "--dataset", "panoptic", "--strict"]) == 1
    assert run_cli(["--data-root", str(root), "--dataset", "panoptic", "--no-hash"]) == 0
    overlays = tmp_path / "ov"
    assert run_cli(["--data-root", str(root), "--dataset", "mpii-nzl", "--overlays", str(overlays)]) == 0
    assert len(list(overlays.glob("*.jpg"))) == 2
    capsys.readouterr()


def test_duplicates_within_one_image_are_expected(tmp_path):
    a, b, c = (tmp_path / n for n in ("a.jpg", "b.jpg", "c.jpg"))
    for f in (a, b):
        f.write_bytes(b"same")
    c.write_bytes(b"diff")
    assert duplicate_groups([[a, b], [c]]) == []
    assert duplicate_groups([[a], [b, c]]) == [[a, b]]


def test_missing_root(tmp_path):
    from pifhands.errors import UserError

    with pytest.raises(UserError):
        run_cli(["--data-root", str(tmp_path / "nope")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="no dataset folder"):
        run_cli(["--data-root", str(tmp_path / "empty")])


@pytest.mark.skipif(not (FIXTURES / "mmpose_samples").is_dir(), reason="shared fixtures not present")
def test_fixture_root(tmp_path, capsys):
    root = tmp_path / "fixtures_root"
    root.mkdir()
    for name, target in (("mpii", FIXTURES / "mpii_val_mat"), ("mpii-nzl", FIXTURES / "mmpose_samples" / "panoptic"),
                         ("coco-wholebody", FIXTURES / "mmpose_samples" / "coco"),
                         ("freihand", FIXTURES / "mmpose_samples" / "freihand"),
                         ("rhd", FIXTURES / "mmpose_samples" / "rhd")):
        (root / name).symlink_to(target)
    assert run_cli(["--data-root", str(root)]) == 0
    out = capsys.readouterr().out
    reports = {(r.dataset, Path(r.path).name): r for r in check_data_root(root, hash_files=False)}
    val = reports[("mpii", "detections.mat")]
    assert (val.images, val.persons) == (2729, 2958) and val.count("joint-order") == 1
    assert (reports[("mpii-nzl", "test_panoptic.json")].images,
            reports[("mpii-nzl", "test_panoptic.json")].hands) == (2, 4)
    assert reports[("coco-wholebody", "test_coco_wholebody.json")].hands == 10
    assert all(r.errors == 0 for r in reports.values())
    assert "2958" in out
