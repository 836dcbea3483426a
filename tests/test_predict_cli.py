"""`pifhands predict` as a user meets it: safe unique output names, its own outputs never read back,
a progress bar and a summary, a full disk, mistakes caught before the network runs, overlays."""
from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from pifhands._util.outputs_guard import MANIFEST
from pifhands.errors import UserError


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny")
    p = tmp_path_factory.mktemp("ck") / "model.pt"
    save_checkpoint(p, net, {"model": "hand", "augment": {"base_scale": 1.0}})
    return p


def _args(*argv: str) -> argparse.Namespace:
    from pifhands.cli import predict as cmd

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    return parser.parse_args(["predict", *argv])


def _run(*argv: str) -> int:
    args = _args(*argv)
    return args.func(args)


def _image(path: Path, value: int = 90) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.full((24, 32, 3), value, np.uint8)).save(path)
    return path


def test_output_names_never_leave_the_folder_and_never_collide():
    from pifhands.cli.predict import output_names

    paths = [Path("/000000.jpg"), Path("imgs/000000.jpg"), Path("coll/A/p/q/r/000000.jpg"),
             Path("coll/B/p/q/r/000000.jpg"), Path("x/a.jpg"), Path("x/a.png"), Path("../up/..hidden.jpg"),
             Path("y/b c.jpg"), Path("y/b_c.jpg")]
    names = output_names(paths)
    assert len(set(names.values())) == len(paths)
    for name in names.values():
        assert "/" not in name and not name.startswith(".") and ".." not in name.split("__")
    assert names[Path("x/a.jpg")] != names[Path("x/a.png")]


def test_colliding_stems_write_one_file_each_inside_the_output(tmp_path, checkpoint, monkeypatch):
    """Point 11: equal stems in deep folders get one JSON each, all inside -o (none at / or beside it)."""
    monkeypatch.chdir(tmp_path)
    inputs = ([_image(tmp_path / "coll" / side / "p/q/r/000000.jpg") for side in "AB"]
              + [_image(tmp_path / "000000.jpg")])
    out = tmp_path / "out"
    rc = _run(*map(str, inputs), "coll/A/p/q/r/000000.jpg", "--checkpoint", str(checkpoint), "-o", str(out),
              "--image-output", "--no-progress")  # A named twice: predicted once
    assert rc == 0
    written = sorted(p.name for p in out.iterdir() if p.name != MANIFEST)
    assert len([n for n in written if n.endswith(".json")]) == 3
    assert len([n for n in written if n.endswith(".overlay.jpg")]) == 3
    sources = {json.loads((out / n).read_text())["image"] for n in written if n.endswith(".json")}
    assert sources == {str(p) for p in inputs}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["000000.jpg", "coll", "out"]


def test_output_folder_inside_the_input_is_not_read_back(tmp_path, checkpoint, monkeypatch, capsys):
    """Point 18: a second run with the default -o inside the input tree predicts the same images."""
    monkeypatch.chdir(tmp_path)
    for i in range(2):
        _image(tmp_path / f"img{i}.jpg")
    for _ in range(2):
        assert _run(".", "--checkpoint", str(checkpoint), "--image-output", "--no-progress") == 0
        assert "predict: 2 images of 2" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "predictions").iterdir()) == [
        MANIFEST, "img0.json", "img0.overlay.jpg", "img1.json", "img1.overlay.jpg"]


def test_progress_bar_and_summary_instead_of_a_line_per_image(tmp_path, checkpoint, capsys, caplog):
    """Point 7: a tqdm bar (counts) on stderr, a summary table at the end, no INFO line per image."""
    for i in range(3):
        _image(tmp_path / "in" / f"{i}.png")
    (tmp_path / "in" / "bad.jpg").write_bytes(b"junk")
    caplog.set_level(logging.INFO)
    args = _args(str(tmp_path / "in"), "--checkpoint", str(checkpoint), "-o", str(tmp_path / "out"))
    assert args.func(args) == 1  # one file skipped
    captured = capsys.readouterr()
    assert "predict" in captured.err and "4/4" in captured.err  # the bar
    assert "skipped" in captured.err and "bad.jpg" in captured.err
    for row in ("predict: 3 images of 4", "images predicted", "skipped (unreadable)", "instances found", "JSON folder"):
        assert row in captured.out
    assert not [r for r in caplog.records if r.levelno >= logging.INFO and "instances" in r.getMessage()]


def test_disk_full_stops_with_a_summary_and_keeps_what_was_written(tmp_path, checkpoint, monkeypatch, capsys):
    """Point 16: ENOSPC at the 3rd JSON: exit 1, one error line, 2 whole files, no temp file, a summary."""
    from pifhands._util import atomic

    for i in range(5):
        _image(tmp_path / "in" / f"{i}.png")
    real = atomic.write_atomic
    calls = {"n": 0}

    def filling(path, write, *a, **k):
        calls["n"] += Path(path).name != MANIFEST  # the list of written files is written first
        if calls["n"] == 3:
            def half(f):
                f.write('{"cut')
                raise OSError(28, "No space left on device")
            return real(path, half, *a, **k)
        return real(path, write, *a, **k)

    monkeypatch.setattr(atomic, "write_atomic", filling)
    args = _args(str(tmp_path / "in"), "--checkpoint", str(checkpoint), "-o", str(tmp_path / "out"), "--no-progress")
    assert args.func(args) == 1
    captured = capsys.readouterr()
    assert "No space left on device" in captured.err and "free disk space" in captured.err
    assert "Traceback" not in captured.err
    assert "not predicted" in captured.out and "predict: 2 images of 5" in captured.out
    files = sorted(p for p in (tmp_path / "out").iterdir() if p.name != MANIFEST)
    assert [p.name for p in files] == ["0.json", "1.json"]
    for p in files:
        assert json.loads(p.read_text())["model"] == "hand"


@pytest.mark.parametrize("flag", ["-o", "--image-output"])
def test_output_naming_a_file_fails_before_the_network_loads(tmp_path, flag):
    _image(tmp_path / "a.png")
    (tmp_path / "taken").write_text("mine")
    argv = [str(tmp_path / "a.png"), "--checkpoint", str(tmp_path / "no-such.pt"), flag, str(tmp_path / "taken")]
    with pytest.raises(UserError, match="is a file, not a folder"):
        _run(*argv)
    assert (tmp_path / "taken").read_text() == "mine"


def test_cuda_without_gpu_fails_before_the_network_loads(tmp_path, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    argv = [str(_image(tmp_path / "a.png")), "--checkpoint", str(tmp_path / "no-such.pt"), "--device", "cuda",
            "-o", str(tmp_path / "out")]
    with pytest.raises(UserError, match="no usable CUDA GPU"):
        _run(*argv)


def test_no_images_names_the_paths(tmp_path):
    argv = [str(tmp_path / "nothing*.jpg"), "--checkpoint", "x.pt", "-o", str(tmp_path / "out")]
    with pytest.raises(UserError, match="no images found in .*nothing"):
        _run(*argv)


def test_overlay_says_zero_instances_and_draws_scores():
    """Point 8: an overlay with nothing found is not the bare image; found instances show their score."""
    from pifhands.viz.draw import draw_annotations, draw_predictions
    from tests.helpers import posed_instance

    image = np.full((120, 160, 3), 200, np.uint8)
    empty = draw_predictions(image, [], "hand")
    assert (empty != image).any()
    ann = posed_instance("hand", (80, 70), 60)
    ann.score = 0.87
    with_score = draw_predictions(image, [ann], "hand")
    plain = draw_annotations(image, [ann], "hand")
    assert (with_score != plain).sum() > (empty != image).sum() * 0.5  # caption and score text drawn
