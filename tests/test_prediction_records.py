"""The prediction record (`annotations.prediction`): one shape that predict, lift, ring-size and eval write
and read; folders of records chain from command to command; 3D points are never taken for camera-frame
millimetres unless their frame says so; every eval road writes one stats layout."""
from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from pifhands._util.outputs_guard import MANIFEST
from pifhands.annotations.prediction import (CAMERA_MM, ROOT_RELATIVE_MM, DetectionRecord, ImageRecord,
                                             PredictionFile, camera_points, frame_of, match_images,
                                             read_annotations, read_prediction_file, read_prediction_files)
from pifhands.annotations.sample import Annotation
from pifhands.cli.main import main
from pifhands.errors import UserError
from tests.helpers import FIXTURES, needs_fixture

LOW = ["--seed-threshold", "0.005", "--instance-threshold", "0", "--keypoint-threshold", "0", "--cif-threshold",
       "0.005", "--caf-threshold", "0.005"]  # an untrained network: low thresholds so that it finds hands


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """The synthetic RGB-D world (two images, depth maps, intrinsics) and a small untrained hand network."""
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    d = tmp_path_factory.mktemp("rgbd")
    assert main(["synth", "--out", str(d / "w"), "--images", "2", "--depth", "--preset", "bench",
                 "--no-progress"]) == 0
    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny")
    with torch.no_grad():  # head weights that make the fields vary (the init's are nearly constant)
        for p in (net.cif.conv.weight, net.caf.conv.weight):
            p.add_(0.3 * torch.randn_like(p))
    save_checkpoint(d / "model.pt", net, {"model": "hand", "augment": {"base_scale": 0.5}})
    return d


def _texts(folder: Path) -> dict[str, str]:
    return {p.name: p.read_text() for p in sorted(folder.iterdir()) if p.name != MANIFEST}


def test_predict_lift_ring_size_chain_on_folders(world, tmp_path, capsys):
    w, P, L = world / "w", tmp_path / "P", tmp_path / "L"
    assert main(["predict", str(w / "images"), "--checkpoint", str(world / "model.pt"), "-o", str(P),
                 "--long-edge", "129", "--no-progress", *LOW]) == 0
    written = _texts(P)
    assert sorted(written) == ["000000.json", "000001.json"]
    cam = ["--depth", str(w / "depth"), "--intrinsics", str(w / "intrinsics.json")]
    assert main(["lift", str(P), *cam, "-o", str(L)]) == 0
    assert _texts(P) == written  # the inputs untouched
    assert sorted(_texts(L)) == sorted(written)
    n = 0
    for name in written:
        before, after = read_prediction_file(P / name).records[0], read_prediction_file(L / name).records[0]
        assert after.file_name == before.file_name == name.replace(".json", ".jpg")
        for b, a in zip(before.detections, after.detections, strict=True):
            np.testing.assert_array_equal(a.keypoints, b.keypoints)
            assert a.keypoints_3d_frame == CAMERA_MM and a.keypoints_3d_source == "depth"
            assert a.keypoints_3d.shape == (21, 3) and len(a.keypoints_3d_status) == 21
            n += 1
    assert n > 0
    # no output replaces an input: the predictions folder itself, or the depth maps' folder
    capsys.readouterr()
    for out, why in ((P, "the predictions folder itself"), (w / "depth", "lies in the input"),
                     (P / "lifted", "inside the predictions folder"), (tmp_path / "L.json", "not a file")):
        assert main(["lift", str(P), *cam, "-o", str(out)]) == 2
        assert why in capsys.readouterr().err
    assert _texts(P) == written and sorted(p.name for p in (w / "depth").iterdir()) == ["000000.png", "000001.png"]
    # one image without its depth map: nothing is written, the error names what was looked for
    partial = tmp_path / "partial_depth"
    partial.mkdir()
    (partial / "000000.png").write_bytes((w / "depth" / "000000.png").read_bytes())
    bad = tmp_path / "L_bad"
    assert main(["lift", str(P), "--depth", str(partial), "--intrinsics", str(w / "intrinsics.json"),
                 "-o", str(bad)]) == 2
    assert "no depth map for 000001.jpg" in capsys.readouterr().err and not bad.exists()
    # ring-size on the frames with the predictions folder (and with the lifted one): each frame its own map
    for preds in (P, L):
        out = tmp_path / f"ring_{preds.name}.json"
        rc = main(["ring-size", str(w / "images"), *cam, "--predictions", str(preds), "--json", str(out)])
        data = json.loads(out.read_text())
        assert rc == (0 if data["frames_ok"] else 1) and data["frames_total"] == 2
        assert [Path(f["depth"]).name for f in data["frames"]] == ["000000.png", "000001.png"]
        assert all(f["status"] == "ok" or f["reason"] for f in data["frames"])


def test_lifting_a_ground_truth_folder_matches_each_image_to_its_own_depth_map(world, tmp_path):
    """Records of the world's true 2D joints, one file per image, lifted by folder: the measured joints land
    near the true 3D joints, which a depth map of another image would not give."""
    from pifhands.annotations.sample import samples_from_coco

    w, P, L = world / "w", tmp_path / "P", tmp_path / "L"
    samples = samples_from_coco(json.loads((w / "annotations" / "hand.json").read_text()), model="hand")
    P.mkdir()
    for s in samples:
        anns = [Annotation("hand", a.keypoints, score=1.0) for a in s.annotations if a.n_labelled >= 5]
        rec = ImageRecord.from_annotations(anns, w / "images" / s.file_name, s.width, s.height, "hand",
                                           [str(i) for i in range(21)])
        (P / f"{Path(s.file_name).stem}.json").write_text(PredictionFile([rec], "record").to_text())
    assert main(["lift", str(P), "--depth", str(w / "depth"), "--intrinsics", str(w / "intrinsics.json"),
                 "-o", str(L), "--visibility"]) == 0
    errors = []
    for s in samples:
        dets = read_prediction_file(L / f"{Path(s.file_name).stem}.json").records[0].detections
        truth = [a for a in s.annotations if a.n_labelled >= 5]
        for d, a in zip(dets, truth, strict=True):
            ok = np.array([st == "measured" for st in d.keypoints_3d_status])
            gt = np.array([[np.nan if v is None else v for v in p] for p in a.extra["keypoints_3d"]])
            errors += list(np.linalg.norm(d.keypoints_3d[ok] - gt[ok], axis=1))
    assert len(errors) > 20 and np.nanmedian(errors) < 25.0


def _ring_capture(tmp_path: Path, n: int = 4):
    from pifhands.ringsize.synth import RingHandConfig, render_frames, write_frames

    frames = render_frames(RingHandConfig(ring_width_mm=19.0, noise_mm_at_50cm=1.0), n, seed=11)
    paths = write_frames(tmp_path / "capture", frames, with_3d=False)
    entries = json.loads(paths["predictions"].read_text())
    return paths, entries


def _record_folder(folder: Path, entries: list[dict], transform=lambda rec: rec) -> Path:
    """One `pifhands predict`-style record per frame, written by the record module."""
    folder.mkdir()
    for e in entries:
        det = DetectionRecord.from_json({k: v for k, v in e.items() if k not in ("file_name", "model")})
        rec = transform(ImageRecord(detections=[det], file_name=e["file_name"], model="hand"))
        (folder / f"{Path(e['file_name']).stem}.json").write_text(PredictionFile([rec], "record").to_text())
    return folder


def _lifter(path: Path) -> Path:
    from pifhands.lifter.checkpoint import LifterBundle, save_lifter
    from pifhands.lifter.graph import adjacency, normalised_adjacency
    from pifhands.lifter.network import LifterConfig, create_lifter
    from pifhands.skeletons import get_model

    torch.manual_seed(0)
    config = LifterConfig(hidden=8, blocks=1)
    net = create_lifter(config, normalised_adjacency(adjacency(get_model("hand"))))
    save_lifter(LifterBundle(config, get_model("hand"), net.state_dict()), path)
    return path


def test_ring_size_never_takes_palm_centred_points_for_camera_mm(tmp_path, capsys):
    from pifhands.lifter.checkpoint import load_lifter
    from pifhands.lifter.results import lift_record

    paths, entries = _ring_capture(tmp_path)
    bundle = load_lifter(_lifter(tmp_path / "lifter.pt"))
    lifted = _record_folder(tmp_path / "lifted", entries, lambda rec: lift_record(rec, bundle))
    frames = read_prediction_files(lifted)
    assert all(d.keypoints_3d_frame == ROOT_RELATIVE_MM for pf in frames for _, d in pf.detections())
    # the same records as an older predict --lifter wrote them: the frame unnamed, or named "palm-centred"
    old = tmp_path / "old"
    old.mkdir()
    for i, p in enumerate(sorted(lifted.iterdir())):
        data = json.loads(p.read_text())
        for a in data["annotations"]:
            if i % 2:
                a["keypoints_3d_frame"] = "palm-centred"
            else:
                del a["keypoints_3d_frame"]
        (old / p.name).write_text(json.dumps(data))
    plain = _record_folder(tmp_path / "plain", entries)
    common = [str(paths["images"]), "--depth", str(paths["depth"]), "--intrinsics", str(paths["intrinsics"])]
    results = {}
    for name, folder in (("plain", plain), ("lifted", lifted), ("old", old)):
        out = tmp_path / f"{name}.json"
        assert main(["ring-size", *common, "--predictions", str(folder), "--json", str(out)]) == 0
        results[name] = json.loads(out.read_text())
        err = capsys.readouterr().err
        assert ("root_relative_mm" in err) == (name != "plain")  # it says so
    assert abs(results["plain"]["width_mm"] - 19.0) < 1.5
    # lifted from the depth map like points without 3D, not measured around palm-centred coordinates
    for name in ("lifted", "old"):
        assert results[name]["width_mm"] == results["plain"]["width_mm"]
        assert [f["width_mm"] for f in results[name]["frames"]] == [f["width_mm"] for f in results["plain"]["frames"]]


def test_zoom_flags_and_joint_scales_survive_the_json_and_load_back(world, tmp_path):
    from pifhands.inference.outputs import write_outputs

    kps = np.c_[np.arange(42.0).reshape(21, 2), np.full(21, 0.8)]
    scales = [round(2.0 + 0.1 * k, 3) for k in range(21)]
    a = Annotation("hand", kps, score=0.7, extra={"scales": scales, "hand_zoom": True, "zoom_passes": 2})
    rec = ImageRecord.from_annotations([a], tmp_path / "000007.jpg", 64, 48, "hand", [str(k) for k in range(21)])
    write_outputs(rec, "000007", tmp_path, None)
    raw = json.loads((tmp_path / "000007.json").read_text())
    assert raw["annotations"][0]["pifhands_extra"] == {"scales": scales, "hand_zoom": True, "zoom_passes": 2}
    back = read_prediction_file(tmp_path / "000007.json").records[0]
    assert back.image_id == 7 and back.detections[0].extra == a.extra
    got = read_annotations(tmp_path / "000007.json", "hand")[7][0]
    assert got.extra == a.extra and np.allclose(got.keypoints, kps) and got.score == pytest.approx(0.7)
    # the decoder's per-joint scales in what `pifhands predict` wrote, read back by eval's reader
    P = tmp_path / "P"
    assert main(["predict", str(world / "w" / "images" / "000000.jpg"), "--checkpoint", str(world / "model.pt"),
                 "-o", str(P), "--long-edge", "129", "--no-progress", *LOW]) == 0
    written = json.loads((P / "000000.json").read_text())["annotations"]
    assert written and all(len(d["pifhands_extra"]["scales"]) == 21 for d in written)
    loaded = read_annotations(P, "hand")[0]
    assert [x.extra["scales"] for x in loaded] == [d["pifhands_extra"]["scales"] for d in written]


def test_older_files_keep_loading_with_their_frame_inferred(tmp_path, caplog):
    kps = [1.0, 2.0, 0.9] * 21
    pts = [10.0, 20.0, 700.0] * 21
    status = ["measured"] * 21
    # after `lift`: statuses, no frame: camera mm
    assert frame_of({"keypoints_3d": pts, "keypoints_3d_status": status}) == (CAMERA_MM, False)
    # after `predict --lifter`: the lifter's source, its hand length, or its old frame name: root-relative
    for old in ({"keypoints_3d_source": "lifter"}, {"keypoints_3d_hand_length_mm": 185.0},
                {"keypoints_3d_frame": "palm-centred", "keypoints_3d_source": "lifter"}):
        entry = {"keypoints": kps, "keypoints_3d": pts, **old}
        assert frame_of(entry) == (ROOT_RELATIVE_MM, False)
        assert camera_points(entry, 21) is None
        d = DetectionRecord.from_json(entry)
        assert d.camera_points() is None and d.to_json()["keypoints_3d_frame"] == ROOT_RELATIVE_MM
        assert "keypoints_3d" not in d.to_annotations("hand", 21)[0].extra  # eval leaves them out
    # neither: camera mm, with a warning naming the file
    path = tmp_path / "old.json"
    path.write_text(json.dumps([{"image_id": 3, "keypoints": kps, "score": 0.5, "keypoints_3d": pts}]))
    with caplog.at_level(logging.WARNING):
        pf = read_prediction_file(path)
    assert pf.layout == "results" and pf.records[0].detections[0].keypoints_3d_frame == CAMERA_MM
    assert "old.json" in caplog.text and "keypoints_3d_frame" in caplog.text
    # written back, the layout and every field read stay as they were, the frame now named
    back = json.loads(pf.to_text())
    assert back[0]["keypoints"] == kps and back[0]["keypoints_3d"] == pts and back[0]["image_id"] == 3
    with pytest.raises(UserError, match="keypoints_3d_frame"):
        DetectionRecord.from_json({"keypoints": kps, "keypoints_3d": pts, "keypoints_3d_frame": "world"})
    # video lines written before the record: "instances"
    lines = tmp_path / "clip.jsonl"
    lines.write_text(json.dumps({"frame": 0, "timestamp": 0.0, "width": 8, "height": 8, "model": "hand",
                                 "instances": [{"track_id": 4, "score": 0.5, "keypoints": kps, "bbox": [0, 0, 1, 1],
                                                "hands": {}}]}) + "\n")
    rec = read_prediction_file(lines).records[0]
    assert rec.frame == 0 and rec.detections[0].track_id == 4


def test_one_matching_rule_by_stem_and_by_image_id(tmp_path):
    a = DetectionRecord(np.ones((21, 3)), file_name="dir/a.jpg")
    b = DetectionRecord(np.ones((21, 3)) * 2, image_id=12)
    files = [PredictionFile([ImageRecord(detections=[a, b])], "results")]
    got = match_images([tmp_path / "a.png", tmp_path / "000012.png", tmp_path / "c.png"], files)
    assert [len(v) for v in got.values()] == [1, 1, 0]
    assert got[tmp_path / "000012.png"][0].image_id == 12
    twins = [PredictionFile([ImageRecord(detections=[a, DetectionRecord(np.ones((21, 3)), file_name="a.png")])],
                            "results")]
    assert match_images([tmp_path / "a.png"], twins)[tmp_path / "a.png"][0].file_name == "a.png"
    with pytest.raises(UserError, match="stem"):
        match_images([tmp_path / "a.bmp"], twins)


@needs_fixture("mmpose_samples/coco/test_coco_wholebody.json")
def test_both_eval_roads_write_one_stats_layout(tmp_path):
    from pifhands.datasets.mapping import to_samples
    from pifhands.datasets.readers.coco import read_wholebody
    from pifhands.evaluation.report import SUMMARY_KEYS, stats_protocol
    from tests.test_protocol_wholebody import perturbed_results

    wb = FIXTURES / "mmpose_samples" / "coco" / "test_coco_wholebody.json"
    official = tmp_path / "official.json"
    official.write_text(json.dumps(perturbed_results(json.loads(wb.read_text()), 2)))
    samples = to_samples(read_wholebody(wb), "hand-body-nzl", "coco-wholebody")
    ours = tmp_path / "ours.json"
    ours.write_text(json.dumps([{"image_id": s.image_id, "category_id": 1, "score": 0.9,
                                 "keypoints": a.keypoints.reshape(-1).tolist()}
                                for s in samples for a in s.annotations]))
    stats = {}
    for name, path in (("official", official), ("ours", ours)):
        out = tmp_path / f"stats_{name}.json"
        assert main(["eval", "--model", "hand-body-nzl", "--dataset", "coco-wholebody", "--annotations", str(wb),
                     "--predictions", str(path), "--output", str(out)]) == 0
        stats[name] = json.loads(out.read_text())
    assert set(stats["official"]) == set(stats["ours"])
    for s in stats.values():
        assert set(SUMMARY_KEYS) <= set(s) and isinstance(s["AP"], float)
        assert stats_protocol(s)["protocol"] == "coco-wholebody" and "results" in stats_protocol(s)
        assert "protocol" not in s and "results" not in s
    assert stats["official"]["AP"] == stats["official"]["metrics"]["protocol"]["results"]["wholebody"]["AP"]
    oracle = tmp_path / "oracle.json"
    assert main(["eval", "--oracle", "--model", "hand", "--images", "2", "--no-progress", "--output", str(oracle)]) == 0
    o = json.loads(oracle.read_text())
    assert set(SUMMARY_KEYS) <= set(o) and stats_protocol(o)["protocol"]


def test_eval_names_a_dataset_by_data_root_as_train_does(tmp_path, capsys):
    from pifhands.synthetic.layouts import write_layout

    root = tmp_path / "datasets"
    write_layout(root / "synthetic-mpii", "mpii", 2, preset="bench", split="val")
    common = ["eval", "--oracle", "--model", "body-mpii", "--dataset", "synthetic-mpii", "--no-progress"]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert main(common + ["--data-root", str(root), "--output", str(a)]) == 0
    annotations = root / "synthetic-mpii" / "annot" / "valid.json"
    assert main(common + ["--annotations", str(annotations), "--output", str(b)]) == 0
    sa, sb = json.loads(a.read_text()), json.loads(b.read_text())
    assert sa["n_gt"] == sb["n_gt"] > 0 and sa["AP"] == sb["AP"]
    capsys.readouterr()
    assert main(common + ["--data-root", str(root), "--annotations", str(annotations)]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(common + ["--data-root", str(tmp_path / "nowhere")]) == 2
    assert "--data-root" in capsys.readouterr().err
