"""One validator for every recipe value: `Recipe.from_config` refuses a value out of its range whether it came
from a flag, `--set`, a recipe file or a checkpoint's stored recipe, naming the key, the value and the range,
before any image is rendered or any file written."""
from __future__ import annotations

import json

import pytest
import torch

from pifhands.cli.main import main
from pifhands.errors import UserError
from pifhands.network.checkpoint import save_checkpoint
from pifhands.network.model import create_network
from pifhands.training.recipe import CONFIG_DIR, Recipe, load_recipe, merged_config, set_path

TINY = ["--model", "hand", "--dataset", "synthetic", "--train-images", "8", "--val-images", "1", "--max-steps", "1",
        "--batch-size", "2", "--no-progress", "--set", "network.backbone=compact-tiny"]

#: (dotted key, JSON value, the message's words)
CASES = [
    ("augment.base_scale", "0", "augment.base_scale must be a finite positive number, not 0"),
    ("train.val_images", "-1", "train.val_images must be an integer of 0 or more, not -1"),
    ("decoder.synthetic.seed_threshold", "7", "decoder.synthetic.seed_threshold must be a number from 0 to 1, not 7"),
    ("loss.cif_weights", "[1]", "loss.cif_weights must be three weights"),
    ("train.batch_size", "0", "train.batch_size must be a positive integer, not 0"),
    ("optim.lr", "NaN", "optim.lr must be a finite positive number, not nan"),
    ("augment.crop_size", "-5", "augment.crop_size must be a positive integer, not -5"),
]
IDS = [c[0] for c in CASES]


def _status(argv: list[str]) -> int:
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code)


def _refused(argv: list[str], capsys, needle: str) -> None:
    assert _status(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and len(err.splitlines()) == 1, err
    assert needle in err, err


def _bad(key: str, text: str) -> dict:
    """The hand recipe made tiny (what `TINY` sets), with one bad value."""
    config = load_recipe("hand")
    for k, v in (("data.train_images", 8), ("train.val_images", 1), ("train.max_steps", 1), ("train.batch_size", 2),
                 ("network.backbone", "compact-tiny"), (key, json.loads(text))):
        set_path(config, k, v)
    return config


@pytest.mark.parametrize("key, value, needle", CASES, ids=IDS)
def test_set_refused_before_anything_is_written(tmp_path, capsys, key, value, needle):
    out = tmp_path / "run"
    _refused(["train", *TINY, "--out", str(out), "--set", f"{key}={value}"], capsys, needle)
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("key, value, needle", CASES, ids=IDS)
def test_recipe_file_refused(tmp_path, capsys, key, value, needle):
    recipe = tmp_path / "bad.json"
    recipe.write_text(json.dumps(_bad(key, value)))
    out = tmp_path / "run"
    _refused(["train", "--recipe", str(recipe), "--out", str(out), "--no-progress"], capsys, needle)
    assert not out.exists() or not any(out.iterdir())


@pytest.fixture(scope="module")
def tiny_net():
    torch.manual_seed(0)
    return create_network("hand", backbone="compact-tiny").eval()


@pytest.mark.parametrize("key, value, needle", CASES, ids=IDS)
def test_checkpoint_recipe_refused_on_resume(tmp_path, capsys, tiny_net, key, value, needle):
    out = tmp_path / "run"
    out.mkdir()
    save_checkpoint(out / "last.pt", tiny_net, merged_config(_bad(key, value)))
    before = sorted(p.name for p in out.iterdir())
    _refused(["train", "--out", str(out), "--resume", "--no-progress"], capsys, needle)
    assert sorted(p.name for p in out.iterdir()) == before


def test_resume_set_refused(tmp_path, capsys, tiny_net):
    out = tmp_path / "run"
    out.mkdir()
    save_checkpoint(out / "last.pt", tiny_net, merged_config(_bad("train.epochs", "1")))
    _refused(["train", "--out", str(out), "--resume", "--no-progress", "--set", "train.batch_size=0"], capsys,
             "train.batch_size must be a positive integer, not 0")


@pytest.mark.parametrize("key, value", [
    ("decoder.default.instance_threshold", "-0.1"), ("decoder.mpii-nzl.keypoint_threshold", "1.5"),
    ("decoder.default.seed_treshold", "0.1"), ("optim.lr", "0"), ("train.epochs", "0"), ("train.max_steps", "0"),
    ("augment.flip_probability", "2"), ("augment.scale_range", "[1.4, 0.7]"), ("loss.caf_weights", "[1, 1]"),
    ("train.batch_size", "2.5"), ("train.batch_size", "true"), ("optim.lr", "\"fast\""),
])
def test_every_road_goes_through_from_config(key, value):
    with pytest.raises(UserError, match=key.split(".")[0]):
        Recipe.from_config(_bad(key, value))


@pytest.mark.parametrize("name", sorted(p.stem for p in CONFIG_DIR.glob("*.json")))
def test_shipped_recipes_pass(name):
    Recipe.from_config(load_recipe(name))


def test_defaults_pass():
    Recipe.from_config(load_recipe(None))
