"""The long end-to-end checks, left out of the default run (`python -m pytest -m slow`):

- `pip install .` (not editable) into a fresh virtual environment, then `pifhands train --model
  hand --dataset synthetic --max-minutes 1` from another folder with an empty cache: training
  starts within three minutes (the synthetic set is rendered first, with progress) and ends with
  a checkpoint;
- the 12-joint JSON keypoint model of `test_json_model.py` trained for a minute on the synthetic
  world, then predicted and evaluated from its checkpoint.
"""
from __future__ import annotations

import json
import os
import subprocess
import time
import venv
from pathlib import Path

import pytest

from tests.test_json_model import LOW_THRESHOLDS, MODEL, cli

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


def first_train_record(log: Path) -> bool:
    if not log.is_file():
        return False
    return any(json.loads(line).get("type") == "train" for line in log.read_text().splitlines() if line.strip())


def test_fresh_install_trains_for_a_minute_from_another_folder(tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    subprocess.run([str(env_dir / "bin" / "pip"), "install", "-q", str(ROOT)], check=True, capture_output=True,
                   timeout=1800)
    work, home = tmp_path / "elsewhere", tmp_path / "home"
    work.mkdir()
    home.mkdir()
    env = {**os.environ, "HOME": str(home)}  # an empty synthetic cache
    start = time.monotonic()
    proc = subprocess.Popen([str(env_dir / "bin" / "pifhands"), "train", "--model", "hand", "--dataset", "synthetic",
                             "--max-minutes", "1", "--out", "run"], cwd=work, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    started_after = None
    while proc.poll() is None and started_after is None:
        if first_train_record(work / "run" / "log.jsonl"):
            started_after = time.monotonic() - start
        time.sleep(1)
    out, err = proc.communicate(timeout=1200)
    assert proc.returncode == 0, err[-3000:]
    assert "synth:" in err  # the render's progress bar
    assert started_after is not None and started_after < 180, started_after
    assert (work / "run" / "last.pt").is_file()


def test_json_model_trains_for_a_minute_then_predicts_and_evaluates(tmp_path):
    model_file = tmp_path / "hand-tips-12.json"
    model_file.write_text(json.dumps(MODEL))
    run = tmp_path / "run"
    assert cli("train", "--model", str(model_file), "--dataset", "synthetic", "--max-minutes", "1",
               "--train-images", "400", "--val-images", "4", "--out", str(run), "--no-progress",
               "--set", f"data.cache_dir={tmp_path / 'cache'}") == 0
    assert cli("synth", "--preset", "bench", "--images", "3", "--out", str(tmp_path / "images")) == 0
    preds = tmp_path / "preds"
    assert cli("predict", str(tmp_path / "images" / "images"), "--checkpoint", str(run / "last.pt"), "-o",
               str(preds), "--image-output", *LOW_THRESHOLDS) == 0
    records = [json.loads(p.read_text()) for p in sorted(preds.glob("*.json"))]
    assert len(records) == 3 and all(r["model"] == MODEL["name"] for r in records)
    stats = tmp_path / "stats.json"
    assert cli("eval", "--checkpoint", str(run / "last.pt"), "--model", str(model_file), "--images", "3",
               "--output", str(stats), *LOW_THRESHOLDS) == 0
    result = json.loads(stats.read_text())
    assert result["n_gt"] > 0 and 0.0 <= result["AP"] <= 1.0
