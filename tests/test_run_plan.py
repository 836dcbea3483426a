"""A run owns its budget: the plan's schedule over it, the run folder's files, resuming a finished run."""
from __future__ import annotations

import hashlib
import itertools

import numpy as np
import pytest
import torch

from pifhands.cli.main import main
from pifhands.training import recipe as cfg
from pifhands.training.log import read_log
from pifhands.training.plan import RunPlan
from pifhands.training.trainer import Trainer
from tests.test_train import _one_torch_thread, tiny_config, toy_records  # noqa: F401 - its autouse fixture


def ticking(seconds: float):
    """A clock that advances `seconds` at every reading (one reading per training step)."""
    counter = itertools.count()
    return lambda: next(counter) * seconds


def test_a_time_budget_decays_the_learning_rate_to_its_floor_whatever_the_epochs():
    conf = tiny_config(epochs=1000, max_minutes=0.5, val_images=0, log_every=5)
    conf["optim"].update(lr=0.004, min_lr_ratio=0.02, warmup_steps=2, schedule="cosine")
    plan = RunPlan.from_recipe(conf, steps_per_epoch=3)
    assert plan.clock == "time" and plan.total_steps == 3000
    assert plan.progress(30, 15.0) == pytest.approx(0.5)  # half the minutes: half-way, though 1 % of the steps


def test_trainer_lr_reaches_the_floor_at_the_end_of_a_time_budget(tmp_path):
    conf = tiny_config(epochs=1000, max_minutes=0.25, val_images=0, log_every=4)
    conf["optim"].update(lr=0.004, min_lr_ratio=0.02, warmup_steps=2)
    t = Trainer(conf, tmp_path, toy_records(4), progress=False, clock=ticking(1.0))  # 1 s a step: 15 steps
    t.run()
    assert t.step == 15 and t.ended_by.startswith("time budget")
    train = [r for r in read_log(tmp_path / "log.jsonl") if r["type"] == "train"]
    assert train[-1]["step"] == 15
    assert train[-1]["lr"] == pytest.approx(0.004 * 0.02, rel=0.05)
    assert max(r["lr"] for r in train) > 0.5 * 0.004  # it decayed from the top, not started low


def test_zoom_network_lr_reaches_its_floor_at_the_end_of_its_minutes():
    from pifhands.handzoom.bank import CropBank, bank_size
    from pifhands.handzoom.config import ZoomConfig
    from pifhands.handzoom.train import train_zoom

    rng = np.random.default_rng(0)
    config = ZoomConfig(batch_size=4, widths=(8, 8, 8), lr=0.002, min_lr_ratio=0.05, warmup_steps=2)
    size = bank_size(config)
    joints = np.concatenate([rng.uniform(10, size - 10, (6, 21, 2)), np.full((6, 21, 1), 2.0)], axis=2)
    bank = CropBank(rng.integers(0, 255, (6, size, size, 3), dtype=np.uint8), joints.astype(np.float32), size)
    _, run = train_zoom(bank, config, minutes=0.2, log_every=5, clock=ticking(0.5))
    assert run.history[-1]["step"] == run.steps and run.steps > 5
    assert run.history[-1]["lr"] == pytest.approx(0.002 * 0.05, rel=0.05)


def test_no_epoch_files_by_default_and_keep_epochs_keeps_the_newest(tmp_path):
    Trainer(tiny_config(epochs=3, val_images=0), tmp_path / "a", toy_records(4), progress=False).run()
    assert sorted(p.name for p in (tmp_path / "a").glob("*.pt")) == ["last.pt", "model.pt"]
    Trainer(tiny_config(epochs=3, val_images=0, keep_epochs=2), tmp_path / "b", toy_records(4), progress=False).run()
    kept = sorted(p.name for p in (tmp_path / "b").glob("*.pt"))
    assert kept == ["epoch002.pt", "epoch003.pt", "last.pt", "model.pt"]


def test_model_pt_holds_weights_only_and_predicts_as_last_pt(tmp_path):
    from pifhands.inference.predictor import Predictor

    conf = tiny_config(epochs=2, val_images=0)
    conf["optim"]["ema_decay"] = 0.5
    records = toy_records(4)
    Trainer(conf, tmp_path, records, progress=False).run()
    data = torch.load(tmp_path / "model.pt", weights_only=True)
    assert data["train_state"] is None and data["ema_state_dict"] is None
    assert all(v.dtype == torch.float32 for v in data["state_dict"].values() if v.is_floating_point())
    last = torch.load(tmp_path / "last.pt", weights_only=True)
    for k, v in last["ema_state_dict"].items():  # the EMA weights, which prediction uses
        assert torch.equal(data["state_dict"][k], v)
    image = records[0][0]
    weights, resumable = Predictor(str(tmp_path / "model.pt")), Predictor(str(tmp_path / "last.pt"))
    fields_a, _ = weights.forward(weights.preprocess([image]))
    fields_b, _ = resumable.forward(resumable.preprocess([image]))
    np.testing.assert_array_equal(fields_a[0].cif, fields_b[0].cif)  # the same network, to the bit
    np.testing.assert_array_equal(fields_a[0].caf, fields_b[0].caf)
    a, b = weights.predict_image(image), resumable.predict_image(image)
    assert [x.keypoints.tolist() for x in a] == [y.keypoints.tolist() for y in b]


def _hashes(folder):
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _train(tmp_path, out, *extra):
    return main(["train", "--model", "hand", "--dataset", "synthetic", "--backbone", "compact-tiny",
                 "--train-images", "8", "--val-images", "0", "--crop-size", "65", "--batch-size", "2",
                 "--workers", "0", "--threads", "1", "--no-progress", "--out", str(out),
                 "--set", f"data.cache_dir={tmp_path / 'cache'}", *extra])


def test_resuming_a_finished_run_writes_nothing_and_more_epochs_continue(tmp_path, capsys):
    out = tmp_path / "run"
    assert _train(tmp_path, out, "--epochs", "1") == 0
    assert {"last.pt", "model.pt", "log.jsonl", "hand_zoom.json"} <= {p.name for p in out.iterdir()}
    from pifhands.inference.predictor import Predictor
    assert Predictor(str(out / "model.pt")).hand_zoom is not None  # the weights file carries the zoom network
    before = _hashes(out)
    capsys.readouterr()
    assert _train(tmp_path, out, "--resume") == 0
    said = capsys.readouterr().out
    assert "finished" in said and "--epochs" in said and "--max-minutes" in said
    assert _hashes(out) == before  # no log line, plot or checkpoint rewritten; the lock is gone
    # more epochs: the scene network trains on, then the zoom network again for its new budget
    assert _train(tmp_path, out, "--resume", "--epochs", "2", "--keep-epochs", "1") == 0
    assert sorted(p.name for p in out.glob("*.pt")) == ["epoch002.pt", "last.pt", "model.pt"]
    data = torch.load(out / "last.pt", weights_only=True)
    assert data["train_state"]["step"] == 8 and data["train_state"]["finished"]
    assert data["hand_zoom"]["meta"]["plan"] == RunPlan.from_recipe(data["meta"]["config"]).zoom_key(8)
    zoom = [r for r in read_log(out / "log.jsonl") if r["type"] == "zoom"]
    assert zoom and zoom[-1]["step"] == round(8 * 6.0 * 0.35 / 0.65) and all("lr" in r for r in zoom)


def test_a_finished_scene_network_without_its_zoom_network_trains_only_the_zoom(tmp_path):
    out = tmp_path / "run"
    assert _train(tmp_path, out, "--epochs", "1", "--no-hand-zoom") == 0
    scene = torch.load(out / "last.pt", weights_only=True)
    assert "hand_zoom" not in scene
    assert _train(tmp_path, out, "--resume", "--set", "hand_zoom.enabled=true") == 0
    data = torch.load(out / "last.pt", weights_only=True)
    assert data["train_state"]["step"] == scene["train_state"]["step"]  # no scene step more
    for k, v in scene["state_dict"].items():
        assert torch.equal(data["state_dict"][k], v)
    assert "hand_zoom" in data and "hand_zoom" in torch.load(out / "model.pt", weights_only=True)
    train = [r for r in read_log(out / "log.jsonl") if r["type"] == "train"]
    assert not any(r["step"] > scene["train_state"]["step"] for r in train)


def test_a_retired_setting_of_an_older_recipe_is_read_and_dropped():
    old = cfg.load_recipe("hand")
    old["optim"]["schedule_clock"] = "steps"
    recipe = cfg.Recipe.from_config(old)
    assert "schedule_clock" not in recipe.config["optim"]
    config, changed = cfg.resumed_config(old, {"train.epochs": 40})
    assert changed == {"train.epochs": (30, 40)} and "schedule_clock" not in config["optim"]
