"""`synth --video` (a moving scene and its ground truth per frame) and `synth --ring-size` (an RGB-D capture
of a hand of known ring-finger width) from the command line; one --preset default for every command."""
from __future__ import annotations

import json

import cv2
import pytest

from pifhands.cli.main import build_parser, main


def test_a_video_clip_has_its_frames_and_a_ground_truth_line_per_frame(tmp_path, capsys):
    clip = tmp_path / "clip.mp4"
    assert main(["synth", "--video", str(clip), "--frames", "5", "--fps", "10", "--no-progress"]) == 0
    capture = cv2.VideoCapture(str(clip))
    frames = 0
    while capture.read()[0]:
        frames += 1
    assert frames == 5 and capture.get(cv2.CAP_PROP_FPS) == pytest.approx(10.0)
    capture.release()
    for model in ("hand", "hand-body-nzl", "body-mpii"):
        lines = [json.loads(line) for line in (tmp_path / f"clip.{model}.jsonl").read_text().splitlines()]
        assert [r["frame"] for r in lines] == list(range(5)) and lines[1]["timestamp"] == pytest.approx(0.1)
        assert all(r["model"] == model and r["annotations"] for r in lines)
        tracks = [sorted(a["track_id"] for a in r["annotations"]) for r in lines]
        assert len(set(tracks[0])) == len(tracks[0])  # one id per instance
    nzl = json.loads((tmp_path / "clip.hand-body-nzl.jsonl").read_text().splitlines()[0])["annotations"][0]
    assert nzl["hands"] == {"left_hand": 2 * nzl["track_id"], "right_hand": 2 * nzl["track_id"] + 1}
    assert "clip.hand.jsonl" in capsys.readouterr().out


def test_the_clip_reads_back_as_predictions(tmp_path):
    from pifhands.annotations.prediction import read_prediction_file

    clip = tmp_path / "c.avi"
    assert main(["synth", "--video", str(clip), "--frames", "2", "--no-progress"]) == 0
    read = read_prediction_file(tmp_path / "c.hand.jsonl")
    assert read.layout == "lines" and [r.frame for r in read.records] == [0, 1]


def test_video_refusals(tmp_path, capsys):
    assert main(["synth", "--video", str(tmp_path / "clip.gif"), "--frames", "2", "--no-progress"]) == 2
    assert ".mp4" in capsys.readouterr().err
    assert main(["synth", "--video", str(tmp_path / "c.mp4"), "--depth", "--no-progress"]) == 2
    assert "--depth" in capsys.readouterr().err
    assert main(["synth", "--video", str(tmp_path / "c.mp4"), "--frames", "0", "--no-progress"]) == 2
    with pytest.raises(SystemExit):
        build_parser().parse_args(["synth", "--video", "c.mp4", "--out", "x"])


def test_a_ring_size_capture_is_measured_by_ring_size(tmp_path, capsys):
    out = tmp_path / "capture"
    assert main(["synth", "--ring-size", str(out), "--frames", "2", "--ring-width", "19", "--no-progress"]) == 0
    assert sorted(p.name for p in (out / "images").iterdir()) == ["000000.png", "000001.png"]
    assert sorted(p.name for p in (out / "depth").iterdir()) == ["000000.png", "000001.png"]
    assert json.loads((out / "intrinsics.json").read_text())["fx"] > 0
    truth = json.loads((out / "truth.json").read_text())
    assert truth["ring_width_mm"] == 19.0 and truth["frames"] == 2 and truth["hand"] == "right"
    entries = json.loads((out / "predictions.json").read_text())
    assert len(entries) == 2 and all(len(e["keypoints_3d"]) == 63 for e in entries)
    capsys.readouterr()
    result = tmp_path / "ring.json"
    assert main(["ring-size", str(out / "images"), "--depth", str(out / "depth"), "--intrinsics",
                 str(out / "intrinsics.json"), "--predictions", str(out / "predictions.json"), "--json",
                 str(result)]) == 0
    measured = json.loads(result.read_text())
    assert measured["frames_ok"] >= 1 and abs(measured["width_mm"] - 19.0) < 1.0


@pytest.mark.parametrize("argv", [["synth", "--out", "x"], ["show-masks", "--out", "x"], ["eval", "--oracle"], ["grid"],
                                  ["scan-scale", "--checkpoint", "c"]])
def test_every_command_defaults_to_the_bench_preset(argv):
    assert build_parser().parse_args(argv).preset == "bench"


def test_train_defaults_to_the_bench_preset():
    from pifhands.training.recipe import default_config

    assert build_parser().parse_args(["train", "--out", "x"]).preset is None  # the recipe decides
    assert default_config()["data"]["synthetic_preset"] == "bench"


def test_clips_and_captures_replace_only_their_own_files(tmp_path, capsys):
    out = tmp_path / "capture"
    assert main(["synth", "--ring-size", str(out), "--frames", "1", "--no-progress"]) == 0
    assert main(["synth", "--ring-size", str(out), "--frames", "1", "--no-progress"]) == 0  # its own files
    (out / "notes.txt").write_text("mine")
    assert main(["synth", "--ring-size", str(out), "--frames", "1", "--no-progress"]) == 2
    assert (out / "notes.txt").read_text() == "mine"
    foreign = tmp_path / "c.hand.jsonl"
    foreign.write_text("mine\n")
    assert main(["synth", "--video", str(tmp_path / "c.mp4"), "--frames", "1", "--no-progress"]) == 2
    assert foreign.read_text() == "mine\n" and not (tmp_path / "c.mp4").exists()
    assert main(["synth", "--out", str(tmp_path / "set"), "--frames", "3", "--no-progress"]) == 2
    assert "--frames applies to --video and --ring-size" in capsys.readouterr().err
