"""`pifhands train-lifter` writes a lifter file; `pifhands predict --lifter` reads it."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from PIL import Image

from pifhands.cli.main import main
from pifhands.errors import UserError


def test_train_lifter_then_predict_with_it(tmp_path, capsys):
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    lifter = tmp_path / "lifter.pt"
    assert main(["train-lifter", "-o", str(lifter), "--steps", "3", "--hidden", "8", "--blocks", "1",
                 "--batch-size", "16", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "train-lifter" in out and "steps" in out and lifter.is_file()
    saved = torch.load(lifter, weights_only=True)["meta"]
    assert saved["training"]["steps"] == 3
    assert saved["lifter"]["joint_weights"] and saved["lifter"]["learn_adjacency"]  # the default: per-joint weights
    with pytest.raises(UserError, match="exists"):
        from pifhands.cli import train_lifter
        import argparse
        parser = argparse.ArgumentParser()
        train_lifter.register(parser.add_subparsers())
        args = parser.parse_args(["train-lifter", "-o", str(lifter)])
        args.func(args)

    torch.manual_seed(0)
    ck = tmp_path / "model.pt"
    save_checkpoint(ck, create_network("hand", backbone="compact-tiny"),
                    {"model": "hand", "augment": {"base_scale": 1.0}})
    image = tmp_path / "im" / "a.png"
    image.parent.mkdir()
    Image.fromarray(np.full((24, 32, 3), 90, np.uint8)).save(image)
    low = ["--seed-threshold", "0", "--instance-threshold", "0", "--keypoint-threshold", "0", "--cif-threshold", "0",
           "--caf-threshold", "0"]  # an untrained network: thresholds at zero so that it finds something
    assert main(["predict", str(image), "--checkpoint", str(ck), "--lifter", str(lifter), "-o", str(tmp_path / "p"),
                 "--no-progress", *low]) == 0
    record = json.loads((tmp_path / "p" / "a.json").read_text())
    assert record["annotations"] and all(a.get("keypoints_3d_source") == "lifter" for a in record["annotations"])
    # a missing lifter file is a one-line error before any image is predicted
    assert main(["predict", str(image), "--checkpoint", str(ck), "--lifter", str(tmp_path / "none.pt"),
                 "-o", str(tmp_path / "q"), "--no-progress"]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_train_lifter_graph_weights_and_refine_reach_the_file(tmp_path, capsys):
    lifter = tmp_path / "lifter.pt"
    assert main(["train-lifter", "-o", str(lifter), "--steps", "2", "--hidden", "4", "--blocks", "1",
                 "--batch-size", "8", "--weights", "shared", "--refine", "--no-progress"]) == 0
    assert "shared weights, refined" in capsys.readouterr().out
    saved = torch.load(lifter, weights_only=True)["meta"]["lifter"]
    assert {k: saved[k] for k in ("joint_weights", "per_joint", "learn_adjacency", "refine")} == {
        "joint_weights": False, "per_joint": False, "learn_adjacency": False, "refine": True}
