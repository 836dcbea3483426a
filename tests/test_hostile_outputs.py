"""Outputs that would destroy inputs, files pifhands did not write, a full disk, and runaway budgets:
one table of command x case, every command that writes through `pifhands._util.outputs_guard`.

Cases: the output is the input itself (same path), a symlink to it, a hard link to it; the output is a
file the user wrote (no list of pifhands's outputs names it); the disk fills while the output is written.
Each refusal happens before any work, names the input, and leaves every input byte as it was.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from PIL import Image

from pifhands._util import atomic
from pifhands._util.outputs_guard import MANIFEST, claim_outputs, is_pifhands_output, record_outputs
from pifhands.cli.main import main
from pifhands.errors import UserError

RECIPE = {"model": "hand", "augment": {"base_scale": 1.0}}


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> dict[str, Path]:
    """The inputs every command below reads: a tiny checkpoint, an image, a video, a synthetic data set,
    predictions with depth maps and intrinsics, a training log."""
    from pifhands.depth.depth_io import write_depth
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network
    from pifhands.skeletons import get_model

    d = tmp_path_factory.mktemp("world")
    torch.manual_seed(0)
    save_checkpoint(d / "model.pt", create_network("hand", backbone="compact-tiny"), RECIPE)
    (d / "img").mkdir()
    Image.fromarray(np.full((40, 48, 3), 90, np.uint8)).save(d / "img" / "a.png")
    writer = cv2.VideoWriter(str(d / "clip.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 5.0, (48, 40))
    for i in range(3):
        writer.write(np.full((40, 48, 3), 40 * i, np.uint8))
    writer.release()
    assert main(["synth", "--out", str(d / "data"), "--images", "1", "--workers", "1", "--no-progress"]) == 0
    assert main(["synth", "--out", str(d / "root" / "synthetic-mpii"), "--layout", "mpii", "--images", "1",
                 "--workers", "1", "--no-progress"]) == 0
    pose = np.asarray(get_model("hand").pose) * 30 + [24, 20]
    kps = np.concatenate([pose, np.ones((21, 1))], axis=1).ravel().round(2).tolist()
    (d / "pred.json").write_text(json.dumps([{"file_name": "a.png", "image_id": 1, "score": 0.8, "keypoints": kps}]))
    (d / "depth").mkdir()
    write_depth(d / "depth" / "a.png", np.full((40, 48), 700.0))
    (d / "cam.json").write_text(json.dumps({"fx": 400, "fy": 400, "cx": 24, "cy": 20}))
    (d / "log.jsonl").write_text("".join(json.dumps({"type": "train", "step": s, "epoch": 0, "loss": {"total": 1.0}})
                                         + "\n" for s in range(1, 4)))
    return {"ck": d / "model.pt", "img": d / "img" / "a.png", "video": d / "clip.mp4",
            "gt": d / "data" / "annotations" / "hand.json", "pred": d / "pred.json", "depth": d / "depth",
            "cam": d / "cam.json", "log": d / "log.jsonl", "root": d / "root"}


# ---- output == input ---------------------------------------------------------------------------
# command: (the input the output meets, the output's file name, argv(world, input, output, tmp))
SAME_AS_INPUT = {
    "predict -o": ("ck", "a.json", lambda w, i, o, t: [
        "predict", str(w["img"]), "--checkpoint", str(i), "-o", str(o.parent), "--no-progress"]),
    "predict --image-output": ("ck", "a.overlay.jpg", lambda w, i, o, t: [
        "predict", str(w["img"]), "--checkpoint", str(i), "-o", str(t / "json"), "--image-output", str(o.parent),
        "--no-progress"]),
    "predict --video-output": ("video", "v.mp4", lambda w, i, o, t: [
        "predict", str(i), "--checkpoint", str(w["ck"]), "-o", str(t / "json"), "--video-output", str(o),
        "--no-progress"]),
    "predict --jsonl": ("video", "v.mp4", lambda w, i, o, t: [
        "predict", str(i), "--checkpoint", str(w["ck"]), "--jsonl", str(o), "--no-progress"]),
    "eval --output": ("pred", "p.json", lambda w, i, o, t: [
        "eval", "--model", "hand", "--predictions", str(i), "--annotations", str(w["gt"]), "--output", str(o)]),
    "grid --recipe-file": ("gt", "hand.json", lambda w, i, o, t: [
        "grid", "--oracle", "0", "--model", "hand", "--annotations", str(i), "--write-config", "--recipe-file",
        str(o), "--out", str(t / "grid")]),
    "scan-scale --out": ("ck", "scale.json", lambda w, i, o, t: [
        "scan-scale", "--checkpoint", str(i), "--out", str(o.parent)]),
    "show-fields --out": ("ck", "fields", lambda w, i, o, t: [
        "show-fields", "--checkpoint", str(i), "--dataset", "synthetic", "--out", str(o)]),
    "show-masks --out": ("gt", "masks", lambda w, i, o, t: [
        "show-masks", "--annotations", str(i), "--dataset", "synthetic", "--out", str(o)]),
    "export --onnx": ("ck", "m.onnx", lambda w, i, o, t: [
        "export", "--checkpoint", str(i), "--onnx", str(o), "--no-check"]),
    "lift -o": ("pred", "l.json", lambda w, i, o, t: [
        "lift", str(i), "--depth", str(w["depth"]), "--intrinsics", str(w["cam"]), "-o", str(o)]),
    "ring-size --json": ("pred", "r.json", lambda w, i, o, t: [
        "ring-size", str(w["img"].parent), "--depth", str(w["depth"]), "--intrinsics", str(w["cam"]),
        "--predictions", str(i), "--json", str(o)]),
    "plot-log --out": ("log", "loss.png", lambda w, i, o, t: ["plot-log", str(i), "--out", str(o)]),
    "train --out": ("ck", "last.pt", lambda w, i, o, t: [
        "train", "--model", "hand", "--out", str(o.parent), "--resume", str(i), "--force", "--max-steps", "1"]),
}


def _place(case: str, src: Path, out: Path) -> Path:
    """The input the command is given: `src` itself, or (same path) a copy living at the output's path."""
    out.parent.mkdir(parents=True, exist_ok=True)
    if case == "same path":
        shutil.copy2(src, out)
        return out
    if case == "symlink":
        out.symlink_to(src)
    else:
        os.link(src, out)
    return src


@pytest.mark.parametrize("case", ["same path", "symlink", "hard link"])
@pytest.mark.parametrize("command", sorted(SAME_AS_INPUT))
def test_an_output_that_is_an_input_is_refused_before_any_work(world, tmp_path, capsys, command, case):
    key, name, argv = SAME_AS_INPUT[command]
    src = tmp_path / "in" / world[key].name
    src.parent.mkdir()
    shutil.copy2(world[key], src)
    out = tmp_path / "out" / name
    given = _place(case, src, out)
    before = given.read_bytes()
    rc = main(argv(world, given, out, tmp_path))
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "is the input" in err and "Traceback" not in err, err
    assert given.read_bytes() == before
    assert out.is_symlink() == (case == "symlink")
    assert not list(tmp_path.rglob("*.tmp"))


# ---- files pifhands did not write ---------------------------------------------------------------
# command: (the user's files, relative to the output, argv(world, output folder))
FOREIGN = {
    "predict -o": (["a.json"], lambda w, o: ["predict", str(w["img"]), "--checkpoint", str(w["ck"]), "-o", str(o),
                                            "--no-progress"]),
    "predict (an image named like an overlay)": (["a.overlay.jpg"], lambda w, o: [
        "predict", str(w["img"]), "--checkpoint", str(w["ck"]), "-o", str(o), "--image-output", "--no-progress"]),
    "predict --video-output": (["v.mp4"], lambda w, o: [
        "predict", str(w["video"]), "--checkpoint", str(w["ck"]), "-o", str(o), "--video-output", str(o / "v.mp4")]),
    "predict --jsonl": (["clip.jsonl"], lambda w, o: [
        "predict", str(w["video"]), "--checkpoint", str(w["ck"]), "-o", str(o)]),
    "eval --output": (["stats.json"], lambda w, o: [
        "eval", "--model", "hand", "--predictions", str(w["pred"]), "--annotations", str(w["gt"]), "--output",
        str(o / "stats.json")]),
    "eval --plots": (["pck.png"], lambda w, o: [
        "eval", "--model", "hand", "--predictions", str(w["pred"]), "--annotations", str(w["gt"]), "--plots",
        str(o)]),
    "synth --out": (["images/000000.jpg", "annotations/hand.json"], lambda w, o: [
        "synth", "--out", str(o), "--images", "1", "--workers", "1", "--no-progress"]),
    "grid --out": (["grid.csv"], lambda w, o: [
        "grid", "--oracle", "0", "--model", "hand", "--annotations", str(w["gt"]), "--out", str(o)]),
    "scan-scale --out": (["scale.png"], lambda w, o: ["scan-scale", "--checkpoint", str(w["ck"]), "--out", str(o)]),
    "show-fields --out": (["overview.png"], lambda w, o: [
        "show-fields", "--checkpoint", str(w["ck"]), "--dataset", "synthetic", "--out", str(o)]),
    "show-masks --out": (["masks_mine.png"], lambda w, o: [
        "show-masks", "--annotations", str(w["gt"]), "--dataset", "synthetic", "--out", str(o)]),
    "export --onnx": (["m.onnx"], lambda w, o: ["export", "--checkpoint", str(w["ck"]), "--onnx", str(o / "m.onnx")]),
    "lift -o": (["pred.json"], lambda w, o: [
        "lift", str(w["pred"]), "--depth", str(w["depth"]), "--intrinsics", str(w["cam"]), "-o", str(o)]),
    "ring-size --json": (["r.json"], lambda w, o: [
        "ring-size", str(w["img"].parent), "--depth", str(w["depth"]), "--intrinsics", str(w["cam"]),
        "--predictions", str(w["pred"]), "--json", str(o / "r.json")]),
    "plot-log --out": (["loss.png"], lambda w, o: ["plot-log", str(w["log"]), "--out", str(o / "loss.png")]),
    "train-lifter -o": (["l.pt"], lambda w, o: ["train-lifter", "-o", str(o / "l.pt"), "--steps", "1"]),
    "check-data --json": (["report.json"], lambda w, o: [
        "check-data", "--data-root", str(w["root"]), "--json", str(o / "report.json")]),
}


@pytest.mark.parametrize("command", sorted(FOREIGN))
def test_a_file_pifhands_did_not_write_is_never_replaced(world, tmp_path, capsys, command):
    names, argv = FOREIGN[command]
    out = tmp_path / "out"
    for name in names:
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        (out / name).write_bytes(b"the user's own " + name.encode())
    rc = main(argv(world, out))
    err = capsys.readouterr().err
    expected = "exists; pass --force" if command == "train-lifter -o" else "not written by pifhands"  # stricter
    assert rc == 2 and expected in err and "Traceback" not in err, err
    for name in names:
        assert (out / name).read_bytes() == b"the user's own " + name.encode()
    assert not (out / MANIFEST).exists()  # refused before anything was claimed


def test_what_pifhands_wrote_it_may_replace_and_force_overrides(tmp_path, world, capsys):
    out = tmp_path / "loss.png"
    assert main(["plot-log", str(world["log"]), "--out", str(out)]) == 0
    assert is_pifhands_output(out)
    assert main(["plot-log", str(world["log"]), "--out", str(out)]) == 0  # its own output: replaced
    user = tmp_path / "user.bin"
    user.write_bytes(b"mine")
    with pytest.raises(UserError, match="pass --force"):
        claim_outputs([("-o", user)], force_flag="--force")
    assert claim_outputs([("-o", user)], force=True) == [user] and is_pifhands_output(user)
    capsys.readouterr()


def test_a_recipe_file_that_is_not_a_recipe_is_refused(world, tmp_path, capsys):
    stats = tmp_path / "stats.json"
    stats.write_text(json.dumps({"AP": 0.5}))
    for target, why in ((world["gt"], "is the input"), (stats, "not a recipe")):
        before = target.read_bytes()
        rc = main(["grid", "--oracle", "0", "--model", "hand", "--annotations", str(world["gt"]), "--write-config",
                   "--recipe-file", str(target), "--out", str(tmp_path / "g")])
        assert rc == 2 and why in capsys.readouterr().err
        assert target.read_bytes() == before
    coco = tmp_path / "coco.json"
    shutil.copy2(world["gt"], coco)  # a COCO annotation file that is no input of the run
    rc = main(["grid", "--oracle", "0", "--model", "hand", "--annotations", str(world["gt"]), "--write-config",
               "--recipe-file", str(coco), "--out", str(tmp_path / "g")])
    assert rc == 2 and "not a recipe" in capsys.readouterr().err
    assert "decoder" not in json.loads(coco.read_text())


def test_check_outputs_is_linear_in_the_number_of_paths(tmp_path):
    from pifhands._util.outputs_guard import check_outputs

    def seconds(n: int) -> float:
        ins = [tmp_path / f"i{k}.png" for k in range(n)]
        outs = [tmp_path / "o" / f"i{k}.json" for k in range(n)]
        t = time.perf_counter()
        check_outputs(outs, ins)
        return time.perf_counter() - t

    assert seconds(4000) < 2.0  # pairwise, 16 million comparisons


# ---- a full disk ---------------------------------------------------------------------------------
class _FullDiskFile:
    """A file whose writes fail as a full disk does (a part of the data written first)."""

    def __init__(self, f) -> None:
        self.f = f

    def write(self, data):
        self.f.write(data[: max(1, len(data) // 2)])
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name):
        return getattr(self.f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.f.close()


class _FullDiskOS:
    """`os` for `_util.atomic`: every temporary file fills the disk, but the list of written files."""

    def __getattr__(self, name):
        return getattr(os, name)

    @staticmethod
    def fdopen(fd, *a, **k):
        f = os.fdopen(fd, *a, **k)
        return f if MANIFEST in os.readlink(f"/proc/self/fd/{fd}") else _FullDiskFile(f)


# command: (the output file, relative to the test's folder, argv(world, test folder))
FULL_DISK = {
    "predict -o": ("out/a.json", lambda w, t: ["predict", str(w["img"]), "--checkpoint", str(w["ck"]), "-o",
                                              str(t / "out"), "--no-progress"]),
    "predict --jsonl": ("out/v.jsonl", lambda w, t: ["predict", str(w["video"]), "--checkpoint", str(w["ck"]),
                                                    "--jsonl", str(t / "out" / "v.jsonl"), "--no-progress"]),
    "eval --output": ("out/stats.json", lambda w, t: [
        "eval", "--oracle", "--model", "hand", "--images", "1", "--no-progress", "--output",
        str(t / "out" / "stats.json")]),
    "synth --out": ("out/annotations/hand.json", lambda w, t: [
        "synth", "--out", str(t / "out"), "--images", "1", "--workers", "1", "--no-progress"]),
    "export --onnx": ("out/m.onnx", lambda w, t: ["export", "--checkpoint", str(w["ck"]), "--onnx",
                                                 str(t / "out" / "m.onnx"), "--no-check"]),
    "lift -o": ("out/l.json", lambda w, t: ["lift", str(w["pred"]), "--depth", str(w["depth"]), "--intrinsics",
                                           str(w["cam"]), "-o", str(t / "out" / "l.json")]),
    "plot-log --out": ("out/loss.png", lambda w, t: ["plot-log", str(w["log"]), "--out", str(t / "out" / "loss.png")]),
    "train-lifter -o": ("out/l.pt", lambda w, t: ["train-lifter", "-o", str(t / "out" / "l.pt"), "--force", "--steps",
                                                 "1", "--no-progress"]),
    "check-data --json": ("out/report.json", lambda w, t: [
        "check-data", "--data-root", str(w["root"]), "--json", str(t / "out" / "report.json")]),
}


@pytest.mark.skipif(not Path("/proc/self/fd").is_dir(), reason="needs /proc to tell the list's writes apart")
@pytest.mark.parametrize("command", sorted(FULL_DISK))
def test_a_full_disk_leaves_the_previous_output_and_no_temporary_file(world, tmp_path, capsys, monkeypatch, command):
    rel, argv = FULL_DISK[command]
    target = tmp_path / rel
    target.parent.mkdir(parents=True)
    target.write_bytes(b"previous run")
    record_outputs(tmp_path / "out", [target.relative_to(tmp_path / "out").as_posix()])  # pifhands wrote it
    monkeypatch.setattr(atomic, "os", _FullDiskOS())
    from pifhands.lifter import train as lifter_train
    small = lifter_train.TrainConfig
    monkeypatch.setattr(lifter_train, "TrainConfig", lambda **k: small(pool=256, val_hands=16, **k))  # seconds
    real_open = open

    def full_open(path, mode="r", *a, **k):  # the video's JSON lines are streamed, not written atomically
        f = real_open(path, mode, *a, **k)
        return _FullDiskFile(f) if "w" in mode and Path(path) == target else f

    monkeypatch.setattr("pifhands.video.run.open", full_open, raising=False)
    rc = main(argv(world, tmp_path))
    err = capsys.readouterr().err
    assert rc in (1, 2), err
    lines = [line for line in err.splitlines() if "error:" in line]
    assert len(lines) == 1 and ("No space left" in lines[0] or "free disk" in lines[0]), err
    assert "Traceback" not in err
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith(".tmp")]
    if command != "predict --jsonl":  # streamed lines: those written before the disk filled are kept
        assert target.read_bytes() == b"previous run"


# ---- budgets and costs ---------------------------------------------------------------------------
def test_a_step_budget_bounds_the_zoom_network_whatever_the_minutes():
    from pifhands.training.plan import RunPlan

    config = {"model": "hand", "train": {"max_minutes": 1e9, "max_steps": 2}}
    plan = RunPlan.from_recipe(config)
    budget = plan.zoom_budget(scene_seconds=3.0, scene_steps=2)
    assert budget.steps is not None and budget.steps <= 2 * plan.zoom_step_ratio * 10  # in proportion, not 1e9 min
    assert budget.steps == plan.zoom_budget(0.0, 2).steps
    assert RunPlan.from_recipe({"model": "hand", "train": {"max_steps": 2}}).zoom_budget(0.0, 2).steps == budget.steps
    minutes_only = RunPlan.from_recipe({"model": "hand", "train": {"max_minutes": 5}}).zoom_budget(60.0, 100)
    assert minutes_only.steps is None and minutes_only.minutes == pytest.approx(4.0)


def test_the_zoom_training_gets_both_limits(monkeypatch):
    from pifhands.training import zoom as zoom_run
    from pifhands.training.plan import RunPlan, ZoomBudget

    seen = {}

    class Stop(Exception):
        pass

    def fake_train(bank, config, minutes=None, steps=None, **k):
        seen.update(minutes=minutes, steps=steps)
        raise Stop

    monkeypatch.setattr(zoom_run, "build_bank", lambda *a, **k: [])
    monkeypatch.setattr(zoom_run, "train_zoom", fake_train)
    plan = RunPlan.from_recipe({"model": "hand", "train": {"max_minutes": 1e9, "max_steps": 2}})
    with pytest.raises(Stop):
        zoom_run.train_run_zoom({"model": "hand"}, plan, [], ".", ZoomBudget(1e9, 7), 2, progress=False)
    assert seen == {"minutes": pytest.approx(1e9, rel=1e-6), "steps": 7}


def _model_data(n: int) -> dict:
    names = [f"j{i}" for i in range(n)]
    return {"name": f"big{n}", "keypoints": names, "bones": [[names[i], names[i + 1]] for i in range(n - 1)],
            "sigmas": [0.05] * n, "pose": [[float(i), 0.0] for i in range(n)]}


def test_reading_a_keypoint_model_is_linear_in_its_joints():
    from pifhands.skeletons.model import KeypointModelError, from_dict

    def seconds(n: int) -> float:
        data = _model_data(n)
        t = time.perf_counter()
        from_dict(data).anatomy
        return time.perf_counter() - t

    small, big = min(seconds(2000) for _ in range(2)), seconds(20000)
    assert big < 2.0  # quadratic: 7 s
    assert big < 40 * max(small, 1e-3)  # 10x the joints: about 10x the time, not 100x
    bad = _model_data(20000)
    bad["keypoints"][7] = "j3"
    with pytest.raises(KeypointModelError, match="repeated: j3"):
        from_dict(bad)
    bad = _model_data(5)
    bad["sigmas"][2] = -1.0
    with pytest.raises(KeypointModelError, match="OKS sigma of 'j2'"):
        from_dict(bad)
