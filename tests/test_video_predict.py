"""`pifhands predict VIDEO`: one valid JSON line per frame with track ids, and the annotated video."""
from __future__ import annotations

import json
from dataclasses import replace

import cv2
import numpy as np
import pytest
import torch

from pifhands.cli.main import main
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network
from pifhands.synthetic.clip import generate_clip
from pifhands.synthetic.config import BENCH

FRAMES, FPS = 10, 10.0
RECIPE = {"model": "hand", "augment": {"base_scale": 1.0},
          "decoder": {"default": {"seed_threshold": 0.005, "instance_threshold": 0.0, "keypoint_threshold": 0.0,
                                  "cif_threshold": 0.005}}}


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("video")
    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny")
    with torch.no_grad():  # head weights that make the fields vary (the init's are nearly constant)
        for p in (net.cif.conv.weight, net.caf.conv.weight):
            p.add_(0.3 * torch.randn_like(p))
    save_checkpoint(d / "model.pt", net, RECIPE)
    config = replace(BENCH, people=(2, 2), width=320, height=240)
    writer = cv2.VideoWriter(str(d / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), FPS, (320, 240))
    assert writer.isOpened()
    for scene in generate_clip(config, 4, FRAMES):
        writer.write(cv2.cvtColor(scene.image, cv2.COLOR_RGB2BGR))
    writer.release()
    return d


def test_predict_video_writes_one_line_per_frame(inputs, tmp_path):
    out = tmp_path / "out"
    argv = ["predict", str(inputs / "clip.mp4"), "--checkpoint", str(inputs / "model.pt"), "-o", str(out),
            "--video-output", str(tmp_path / "annotated.avi"), "--long-edge", "161", "--no-progress"]
    assert main(argv) == 0
    lines = (out / "clip.jsonl").read_text().splitlines()
    assert len(lines) == FRAMES
    records = [json.loads(line) for line in lines]      # every line is valid JSON
    assert [r["frame"] for r in records] == list(range(FRAMES))
    np.testing.assert_allclose([r["timestamp"] for r in records], np.arange(FRAMES) / FPS, atol=1e-3)
    assert all(r["width"] == 320 and r["height"] == 240 and r["model"] == "hand" for r in records)
    found = [i for r in records for i in r["annotations"]]
    assert found and all(isinstance(i["track_id"], int) and len(i["keypoints"]) == 63 for i in found)
    # within a frame, ids are distinct
    assert all(len({i["track_id"] for i in r["annotations"]}) == len(r["annotations"]) for r in records)
    # the lines read back as prediction records
    from pifhands.annotations.prediction import read_prediction_file

    back = read_prediction_file(out / "clip.jsonl")
    assert back.layout == "lines" and [r.frame for r in back.records] == list(range(FRAMES))
    assert [d.track_id for r in back.records for d in r.detections] == [i["track_id"] for i in found]
    video = cv2.VideoCapture(str(tmp_path / "annotated.avi"))
    n = 0
    while video.read()[0]:
        n += 1
    assert n == FRAMES


def test_video_errors(inputs, tmp_path, capsys):
    ck = str(inputs / "model.pt")
    assert main(["predict", str(tmp_path / "missing.mp4"), "--checkpoint", ck]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["predict", str(inputs / "clip.mp4"), str(inputs / "clip.mp4"), "--checkpoint", ck]) == 2
    assert "one video at a time" in capsys.readouterr().err
    assert main(["predict", "--checkpoint", ck]) == 2
    assert main(["predict", str(inputs / "clip.mp4"), "--checkpoint", ck, "--video-output",
                 str(tmp_path / "x.gif"), "-o", str(tmp_path)]) == 2
    assert "--video-output" in capsys.readouterr().err


@pytest.mark.parametrize("flags", [["--depth", "x"], ["--lifter", "l.pt"], ["--image-output"], ["--batch-size", "4"],
                                   ["--intrinsics", "cam.json", "--depth-window", "2"]])
def test_video_refuses_the_flags_it_cannot_honour(inputs, tmp_path, capsys, flags):
    out = tmp_path / "out"
    rc = main(["predict", str(inputs / "clip.mp4"), "--checkpoint", str(inputs / "model.pt"), "-o", str(out),
               "--no-progress", *flags])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot honour" in err and flags[0] in err
    assert not out.exists()  # refused before anything was written


def test_images_refuse_the_video_flags(inputs, tmp_path, capsys):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((16, 16, 3), np.uint8))
    out = tmp_path / "out"
    rc = main(["predict", str(tmp_path / "a.png"), "--checkpoint", str(inputs / "model.pt"), "-o", str(out),
               "--video-output", str(tmp_path / "v.avi"), "--max-frames", "3"])
    err = capsys.readouterr().err
    assert rc == 2 and "--video-output, --max-frames are for a video" in err and not out.exists()
