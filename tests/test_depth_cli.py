"""`pifhands lift` on a tiny made-up predictions file: 3D fields added; a bad input leaves nothing written."""
from __future__ import annotations

import json

import numpy as np
import pytest

from pifhands.cli.main import main
from pifhands.depth.depth_io import read_depth, write_depth
from pifhands.depth.results import lift_file
from pifhands.depth.camera import Intrinsics
from pifhands.errors import UserError
from pifhands.skeletons import get_model


def _setup(tmp_path):
    km = get_model("hand")
    depth = np.full((200, 240), 700.0)
    depth[::5, ::3] = np.nan
    (tmp_path / "depth").mkdir()
    write_depth(tmp_path / "depth" / "img1.png", depth)
    write_depth(tmp_path / "depth" / "000001.png", depth)  # found by image_id alone
    pose = np.asarray(km.pose) * 110 + [120, 150]  # a hand about 180 mm long at 700 mm
    kps = np.concatenate([pose, np.ones((21, 1))], axis=1)
    kps[20] = 0  # not found
    entries = [{"file_name": "img1.jpg", "image_id": 1, "score": 0.8, "keypoints": kps.ravel().round(2).tolist()},
               {"image_id": 1, "score": 0.5, "keypoints": kps.ravel().round(2).tolist(), "model": "hand"}]
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps(entries))
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 400, "fy": 400, "cx": 80, "cy": 60}))
    return pred, cam


def test_depth_png_round_trip_and_errors(tmp_path):
    d = np.array([[0.0, 512.0], [np.nan, 65535.0]])
    write_depth(tmp_path / "d.png", d)
    back = read_depth(tmp_path / "d.png")
    assert np.isnan(back[0, 0]) and np.isnan(back[1, 0]) and back[0, 1] == 512.0 and back[1, 1] == 65535.0
    assert read_depth(tmp_path / "d.png", depth_scale_mm=0.5)[0, 1] == 256.0
    import cv2
    cv2.imwrite(str(tmp_path / "eight.png"), np.zeros((4, 4), np.uint8))
    for name, size in (("eight.png", None), ("d.png", (3, 2)), ("none.png", None)):
        with pytest.raises(UserError):
            read_depth(tmp_path / name, size=size)


def test_lift_cli_adds_3d_fields(tmp_path, capsys):
    pred, cam = _setup(tmp_path)
    out = tmp_path / "out.json"
    assert main(["lift", str(pred), "--depth", str(tmp_path / "depth"), "--intrinsics", str(cam), "-o", str(out)]) == 0
    data = json.loads(out.read_text())
    original = json.loads(pred.read_text())
    assert len(data) == 2
    for e, o in zip(data, original):
        assert {k: e[k] for k in o} == o  # the input's fields untouched
        assert len(e["keypoints_3d"]) == 63 and len(e["keypoints_3d_status"]) == 21
        assert e["keypoints_3d_status"][20] == "missing" and e["keypoints_3d"][60:] == [None, None, None]
        assert set(e["keypoints_3d_status"][:20]) == {"measured"}
        z = np.array(e["keypoints_3d"][2:60:3])
        assert np.allclose(z, 700.0 + np.asarray(get_model("hand").surface_offset_mm[:20]))
    assert "measured 40" in capsys.readouterr().out


def test_lift_bad_inputs_write_nothing(tmp_path):
    pred, cam = _setup(tmp_path)
    intr = Intrinsics(400, 400, 80, 60)
    out = tmp_path / "out.json"
    bad = tmp_path / "bad.json"
    cases = [[{"file_name": "img1.jpg", "score": 1, "keypoints": [1, 2, 3, 4]}],  # no model has 1.33 keypoints
             [{"file_name": "other.jpg", "score": 1, "keypoints": [0.0] * 63}],  # no depth map
             {"not": "a list"}]
    for data in cases:
        bad.write_text(json.dumps(data))
        with pytest.raises(UserError):
            lift_file(bad, tmp_path / "depth", intr, out)
        assert not out.exists() and not list(tmp_path.glob(".out.json*"))
    bad.write_text("[{")
    with pytest.raises(UserError):
        lift_file(bad, tmp_path / "depth", intr, out)
    with pytest.raises(UserError):  # never over the input
        lift_file(pred, tmp_path / "depth", intr, pred)
    assert main(["lift", str(pred), "--depth", str(tmp_path / "nowhere"), "--intrinsics", str(cam),
                 "-o", str(out)]) == 2
    assert not out.exists()


def test_a_predict_record_is_lifted_and_its_image_size_checked(tmp_path):
    from pifhands.depth.results import lift_predictions

    pred, _ = _setup(tmp_path)
    entry = json.loads(pred.read_text())[0]
    record = {"image": "/x/img1.jpg", "file_name": "img1.jpg", "width": 240, "height": 200, "model": "hand",
              "annotations": [{k: v for k, v in entry.items() if k != "file_name"}]}
    out = lift_predictions(record, tmp_path / "depth", Intrinsics(400, 400, 80, 60))
    assert "file_name" not in out["annotations"][0] and len(out["annotations"][0]["keypoints_3d"]) == 63
    with pytest.raises(UserError):  # a depth map of another size than the record's image
        lift_predictions({**record, "width": 320}, tmp_path / "depth", Intrinsics(400, 400, 80, 60))


def test_predict_checks_the_depth_maps_before_loading_a_network(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.jpg"), np.zeros((8, 8, 3), np.uint8))
    (tmp_path / "depth").mkdir()
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 1, "fy": 1, "cx": 0, "cy": 0}))
    args = ["predict", str(tmp_path / "a.jpg"), "--checkpoint", str(tmp_path / "none.pt"), "-o", str(tmp_path / "o")]
    assert main(args + ["--depth", str(tmp_path / "depth"), "--intrinsics", str(cam)]) == 2  # no a.png
    assert main(args + ["--depth", str(tmp_path / "depth")]) == 2  # --intrinsics missing


def test_3d_scores_of_the_ground_truth_itself_are_zero():
    from dataclasses import replace as dc_replace

    from pifhands.evaluation.depth3d import score_3d
    from pifhands.synthetic.config import PRESETS
    from pifhands.synthetic.depth import generate_rgbd_scene, rgbd_to_sample

    cfg = dc_replace(PRESETS["bench"], width=240, height=240, people=(1, 1), upper_body_share=1.0,
                     hand_size_upper=(60.0, 80.0))
    sample = rgbd_to_sample(generate_rgbd_scene(cfg, (5, 0)), "hand", 1, "000000.jpg")
    preds = {1: [dc_replace(a, score=0.9, extra=dict(a.extra)) for a in sample.annotations]}
    report = score_3d([sample], preds, "hand")
    assert report["n_instances"] == len(sample.annotations) > 0
    m = report["parts"]["hand"]
    assert m["absolute"]["mpjpe"] < 1e-3 and m["absolute"]["auc"]["0_50"] > 0.94
    assert m["root_relative"]["mpjpe"] < 1e-3


def test_lift_cli_reads_coco_visibility_and_a_lifter_prior(tmp_path, capsys):
    pred, cam = _setup(tmp_path)
    entries = json.loads(pred.read_text())
    values = entries[0]["keypoints"]
    values[2::3] = [2 * v for v in values[2::3]]  # ground truth: v = 2 visible, 0 not labelled
    values[3 * 8 + 2] = 1  # index4: labelled, covered (COCO v = 1)
    pred.write_text(json.dumps(entries))
    out = tmp_path / "out.json"
    args = ["lift", str(pred), "--depth", str(tmp_path / "depth"), "--intrinsics", str(cam), "-o", str(out)]
    assert main(args) == 0
    assert json.loads(out.read_text())[0]["keypoints_3d_status"][8] == "measured"  # a score is no visibility
    assert main(args + ["--visibility"]) == 0
    status = json.loads(out.read_text())[0]["keypoints_3d_status"]
    assert status[8] == "occluded" and status.count("measured") == 19
    from pifhands.lifter.checkpoint import LifterBundle, save_lifter
    from pifhands.lifter.graph import adjacency, normalised_adjacency
    from pifhands.lifter.network import LifterConfig, create_lifter

    lifter = tmp_path / "lifter.pt"  # an untrained lifter: its shapes are arbitrary, the path is what is tested
    config = LifterConfig(hidden=8, blocks=1)
    net = create_lifter(config, normalised_adjacency(adjacency(get_model("hand"))))
    save_lifter(LifterBundle(config, get_model("hand"), net.state_dict()), lifter)
    assert main(args + ["--lifter", str(lifter), "--prior-front-mm", "1e6"]) == 0  # a prior that judges nothing
    assert json.loads(out.read_text())[0]["keypoints_3d_status"][:20] == ["measured"] * 20
    assert main(args + ["--lifter", str(tmp_path / "none.pt")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_predict_with_depth_and_lifter_lifts_by_depth_with_the_lifter_as_prior(tmp_path):
    import argparse

    from pifhands.annotations.prediction import ImageRecord
    from pifhands.cli.predict import _depth_lifting, _learned_lifting
    from pifhands.lifter.checkpoint import LifterBundle, save_lifter
    from pifhands.lifter.graph import adjacency, normalised_adjacency
    from pifhands.lifter.network import LifterConfig, create_lifter

    pred, cam = _setup(tmp_path)
    config = LifterConfig(hidden=8, blocks=1)
    save_lifter(LifterBundle(config, get_model("hand"), create_lifter(
        config, normalised_adjacency(adjacency(get_model("hand")))).state_dict()), tmp_path / "l.pt")
    args = argparse.Namespace(depth=str(tmp_path / "depth"), intrinsics=str(cam), depth_window=0.5,
                              depth_statistic="median", no_surface_correction=False, prior_front_mm=1e6,
                              surface_fit="sphere", lifter=str(tmp_path / "l.pt"),
                              hand_length_mm=None, lifter_side="right")
    image = tmp_path / "img1.jpg"
    lift = _learned_lifting(args, _depth_lifting(args, [image]))
    entry = json.loads(pred.read_text())[0]
    record = ImageRecord.from_json({"image": str(image), "file_name": "img1.jpg", "model": "hand",
                                    "annotations": [entry]})
    out = lift(record).to_json()["annotations"][0]
    assert out["keypoints_3d_frame"] == "camera_mm"
    assert out["keypoints_3d_status"][:20] == ["measured"] * 20  # depth lifting, not the lifter's own 3D
    assert out["keypoints_3d_source"] == "depth"
    z = np.array(out["keypoints_3d"][2:60:3])
    assert np.allclose(z, 700.0 + np.asarray(get_model("hand").surface_offset_mm[:20]))
