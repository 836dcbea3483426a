"""--resume rebuilds the saved run and its log holds each step once."""
from __future__ import annotations

import json
import logging
import shutil

import torch

from pifhands.cli.main import main
from pifhands.training.log import drop_records_after, read_log
from pifhands.training.trainer import Trainer
from tests.test_train import tiny_config, toy_records


def _train_args(out, cache, *extra):
    return ["train", "--out", str(out), "--no-progress", *extra, "--set", f"data.cache_dir={cache}"]


def test_resume_restores_the_run_and_names_each_changed_value(tmp_path, caplog):
    torch.set_num_threads(1)
    out, cache = tmp_path / "run", tmp_path / "cache"
    assert main(_train_args(out, cache, "--model", "hand", "--dataset", "synthetic", "--backbone", "compact-tiny",
                            "--train-images", "4", "--val-images", "2", "--crop-size", "65", "--batch-size", "2",
                            "--epochs", "1", "--workers", "0", "--threads", "1")) == 0
    with caplog.at_level(logging.WARNING):
        # no --dataset, --model or --train-images: all come back from the checkpoint
        assert main(["train", "--out", str(out), "--resume", "--epochs", "2", "--no-progress"]) == 0
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING and "--resume" in r.getMessage()]
    assert warnings == ["--resume: train.epochs changed from 1 to 2 (given again on the command line)"]
    records = read_log(out / "log.jsonl")
    assert records[0]["type"] == "config"
    resumed = [r for r in records if r["type"] == "resume"]
    assert len(resumed) == 1
    config = resumed[0]["config"]
    assert (config["dataset"], config["model"], config["data"]["train_images"], config["train"]["val_images"]) == \
        ("synthetic", "hand", 4, 2)
    assert "val_images" not in config["data"]  # one validation count in the saved recipe: train.val_images
    assert torch.load(out / "last.pt", weights_only=True)["train_state"]["step"] == 4


def test_resume_refuses_another_network(tmp_path, capsys):
    out = tmp_path / "run"
    conf = tiny_config(epochs=1, val_images=0)
    Trainer(conf, out, toy_records(2), progress=False).run()
    assert main(["train", "--out", str(out), "--resume", "--backbone", "resnet18"]) == 2
    err = capsys.readouterr().err
    assert "network.backbone 'compact-tiny'" in err and "new --out" in err
    assert main(["train", "--out", str(out), "--resume", "--recipe", "hand"]) == 2


def test_a_resume_from_an_older_checkpoint_logs_each_step_once(tmp_path):
    """A run killed after logging steps its last checkpoint does not hold: on resume those steps
    run again, and the log keeps only the second run of them."""
    recs = toy_records(4)
    Trainer(tiny_config(epochs=1), tmp_path, recs, toy_records(1, seed=3), progress=False).run()
    shutil.copy(tmp_path / "last.pt", tmp_path / "epoch1-copy.pt")
    Trainer(tiny_config(epochs=2), tmp_path, recs, toy_records(1, seed=3), resume=True, progress=False).run()
    shutil.copy(tmp_path / "epoch1-copy.pt", tmp_path / "last.pt")  # as if killed before the epoch-2 checkpoint
    with open(tmp_path / "log.jsonl", "a") as fh:
        fh.write('{"type": "train", "step": 9, "lo')  # and a cut-off line
    Trainer(tiny_config(epochs=2), tmp_path, recs, toy_records(1, seed=3), resume=True, progress=False).run()
    records = read_log(tmp_path / "log.jsonl")
    for kind in ("train", "val"):
        steps = [r["step"] for r in records if r["type"] == kind]
        assert steps == sorted(set(steps)), (kind, steps)
    assert [r["step"] for r in records if r["type"] == "train"] == [1, 2, 3, 4]
    assert (tmp_path / "log.jsonl").read_text().count('"lo\n') == 0


def test_drop_records_after_keeps_config_and_earlier_steps(tmp_path):
    log = tmp_path / "log.jsonl"
    lines = [{"type": "config"}, {"type": "train", "step": 1}, {"type": "val", "step": 2},
             {"type": "train", "step": 3}]
    log.write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert drop_records_after(log, 2)
    assert [r.get("step") for r in read_log(log)] == [None, 1, 2]
    assert not drop_records_after(tmp_path / "missing.jsonl", 0)


def test_epochs_count_from_one_in_the_log(tmp_path):
    recs = toy_records(4)
    Trainer(tiny_config(epochs=1, val_images=1), tmp_path, recs, toy_records(1, seed=3), progress=False).run()
    records = read_log(tmp_path / "log.jsonl")
    assert {r["epoch"] for r in records if r["type"] in ("train", "val")} == {1}
