"""Faults during `pifhands predict`: kill -9 mid-run while a second process writes into the same
output folder; nothing half-written is visible, and a rerun completes and cleans up."""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import torch
from PIL import Image

N_IMAGES = 30


def _setup(tmp_path: Path) -> Path:
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    torch.manual_seed(0)
    ck = tmp_path / "ck.pt"
    save_checkpoint(ck, create_network("hand", backbone="compact-tiny"),
                    {"model": "hand", "augment": {"base_scale": 1.0}})
    rng = np.random.default_rng(0)
    (tmp_path / "in").mkdir()
    for i in range(N_IMAGES):
        Image.fromarray(rng.integers(0, 255, (90, 120, 3), dtype=np.uint8)).save(tmp_path / "in" / f"{i:03d}.png")
    return ck


def _predict(tmp_path: Path, ck: Path) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1]), "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, "-m", "pifhands", "predict", str(tmp_path / "in"),
                             "-o", str(tmp_path / "out"),
                             "--checkpoint", str(ck), "--no-progress", "--image-output"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _outputs(out: Path) -> list[Path]:
    return sorted(p for p in out.glob("*.json")) if out.is_dir() else []


def _run_here(tmp_path: Path, ck: Path) -> int:
    from pifhands.cli import predict as cmd

    parser = argparse.ArgumentParser()
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(["predict", str(tmp_path / "in"), "-o", str(tmp_path / "out"), "--checkpoint", str(ck),
                              "--no-progress", "--image-output"])
    return args.func(args)


def test_kill_9_during_prediction_beside_a_second_writer(tmp_path):
    """A second process (this one) predicts into the folder while the first is killed with -9."""
    ck = _setup(tmp_path)
    killed = _predict(tmp_path, ck)
    try:
        deadline = time.monotonic() + 60
        while len(_outputs(tmp_path / "out")) < 3 and time.monotonic() < deadline and killed.poll() is None:
            time.sleep(0.005)
        assert killed.poll() is None, "the run ended before it could be killed"
        timer = threading.Timer(0.05, os.kill, (killed.pid, signal.SIGKILL))
        timer.start()
        assert _run_here(tmp_path, ck) == 0  # writes while the other process writes, then alone
        timer.join()
        assert killed.wait(10) == -signal.SIGKILL
    finally:
        if killed.poll() is None:
            killed.kill()
    out = tmp_path / "out"
    visible = sorted(p.name for p in out.iterdir() if not p.name.startswith("."))
    assert visible == sorted([f"{i:03d}.json" for i in range(N_IMAGES)] +
                             [f"{i:03d}.overlay.jpg" for i in range(N_IMAGES)])
    for p in _outputs(out):
        rec = json.loads(p.read_text())  # whole JSON, from one writer or the other
        assert rec["model"] == "hand" and rec["file_name"] == p.stem + ".png"
    for p in out.glob("*.overlay.jpg"):
        assert Image.open(p).size == (120, 90)
    # a rerun completes and removes the killed writer's temp files
    assert _run_here(tmp_path, ck) == 0
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == [".pifhands-outputs"]  # no temp file
