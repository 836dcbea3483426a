"""One training run per output folder: a lock with the pid, no silent reuse
of a finished run's folder, --force to start afresh, killed writes' temporary files removed."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pifhands.cli.main import main
from pifhands.errors import RunFailure, UserError
from pifhands.training.run_folder import LOCK_NAME, RunFolder
from pifhands.training.trainer import Trainer
from tests.test_train import tiny_config, toy_records


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_second_process_is_refused_while_the_first_holds_the_folder(tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": sleeper.pid}))
        with pytest.raises(RunFailure, match=f"in use by training process {sleeper.pid}"):
            RunFolder(tmp_path).__enter__()
        assert (tmp_path / LOCK_NAME).is_file()  # the owner's lock stays
    finally:
        sleeper.kill()
        sleeper.wait()


def test_a_lock_of_a_killed_process_is_taken_over_and_released(tmp_path):
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": _dead_pid()}))
    with RunFolder(tmp_path):
        assert json.loads((tmp_path / LOCK_NAME).read_text())["pid"] == os.getpid()
    assert not (tmp_path / LOCK_NAME).exists()


def test_temporary_files_of_killed_writes_are_removed(tmp_path):
    dead, alive = _dead_pid(), os.getppid()
    stale = tmp_path / f".last.pt.{dead}.x1y2.tmp"
    busy = tmp_path / f".log.jsonl.{alive}.abcd.tmp"
    stale.write_bytes(b"half")
    busy.write_bytes(b"being written")
    with RunFolder(tmp_path) as folder:
        assert stale in folder.removed
    assert not stale.exists() and busy.exists()


def test_a_finished_run_is_not_overwritten_without_resume_or_force(tmp_path, capsys):
    out = tmp_path / "run"
    Trainer(tiny_config(epochs=1, val_images=0), out, toy_records(2), progress=False).run()
    (out / "epoch009.pt").write_bytes(b"stale epoch of an older run")
    before = (out / "last.pt").read_bytes()
    args = ["train", "--out", str(out), "--model", "hand", "--dataset", "synthetic", "--no-progress"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--resume" in err and "--force" in err
    assert (out / "last.pt").read_bytes() == before
    with pytest.raises(UserError):
        RunFolder(out).__enter__()
    with RunFolder(out, force=True) as folder:
        assert {p.name for p in folder.removed} >= {"last.pt", "model.pt", "log.jsonl", "epoch009.pt"}
    assert not list(out.glob("*.pt")) and not (out / "log.jsonl").exists()


def test_out_naming_a_file_is_refused(tmp_path):
    target = tmp_path / "file"
    target.write_text("x")
    with pytest.raises(UserError, match="is a file"):
        RunFolder(target).__enter__()
