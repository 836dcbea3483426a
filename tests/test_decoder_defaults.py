"""Which decoder thresholds a command uses when the user names none."""
from __future__ import annotations

import argparse

from pifhands.cli.common import DECODER_FLAGS, decoder_config_from_args

RECIPE = {"dataset": "synthetic",
          "decoder": {"default": {"seed_threshold": 0.2, "instance_threshold": 0.15},
                      "synthetic": {"seed_threshold": 0.1, "instance_threshold": 0.05},
                      "mpii-nzl": {"seed_threshold": 0.01}}}


def _args(**given) -> argparse.Namespace:
    values = {k: None for k in DECODER_FLAGS}
    values.update(given)
    return argparse.Namespace(**values)


def test_checkpoint_trained_on_synthetic_uses_the_synthetic_thresholds():
    cfg = decoder_config_from_args(_args(), RECIPE, None)
    assert (cfg.seed_threshold, cfg.instance_threshold) == (0.1, 0.05)


def test_a_named_dataset_and_the_command_line_win():
    assert decoder_config_from_args(_args(), RECIPE, "mpii-nzl").seed_threshold == 0.01
    cfg = decoder_config_from_args(_args(seed_threshold=0.3), RECIPE, None)
    assert (cfg.seed_threshold, cfg.instance_threshold) == (0.3, 0.05)


def test_recipe_without_dataset_uses_its_default_section():
    recipe = {k: v for k, v in RECIPE.items() if k != "dataset"}
    assert decoder_config_from_args(_args(), recipe, None).seed_threshold == 0.2


def test_stored_recipe_rule_defaults_to_the_training_dataset():
    from pifhands.decoder import DecoderConfig
    from pifhands.inference.thresholds import stored_decoder_config, training_dataset, training_scale

    assert training_dataset(RECIPE) == "synthetic" and training_dataset({}) is None
    assert training_dataset({"dataset": ""}) is None and training_dataset(None) is None
    c = stored_decoder_config(RECIPE)
    assert (c.seed_threshold, c.instance_threshold) == (0.1, 0.05)            # decoder.synthetic
    assert c.keypoint_threshold == DecoderConfig().keypoint_threshold          # built-in
    assert stored_decoder_config(RECIPE, "mpii-nzl").instance_threshold == 0.15  # named set over default
    assert stored_decoder_config(RECIPE, "coco").seed_threshold == 0.2        # no set: decoder.default
    assert stored_decoder_config(RECIPE, None, {"seed_threshold": 0.4, "nms": None}).seed_threshold == 0.4
    assert stored_decoder_config(None) == DecoderConfig()
    assert training_scale({"augment": {"base_scale": 0.5}}) == 0.5 and training_scale({}) == 1.0


def test_library_roads_resolve_a_checkpoint_as_the_command_line_does(tmp_path):
    """Predictor (from a file, and a network with its recipe), the ONNX metadata and the scale
    scan take the stored recipe's training-dataset thresholds and training scale, as
    `decoder_config_from_args` does for the commands."""
    import torch

    from pifhands.evaluation.scale_scan import scan_scale
    from pifhands.inference.export import onnx_metadata
    from pifhands.inference.predictor import Predictor
    from pifhands.inference.thresholds import stored_decoder_config
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network
    from pifhands.synthetic import scene

    torch.manual_seed(0)
    net = create_network("hand", backbone="compact-tiny").eval()
    recipe = {**RECIPE, "model": "hand", "augment": {"base_scale": 0.25}}
    ck = tmp_path / "model.pt"
    save_checkpoint(ck, net, recipe)
    wanted = decoder_config_from_args(_args(), recipe, None)
    assert wanted == stored_decoder_config(recipe) and wanted.seed_threshold == 0.1
    assert Predictor(str(ck)).decoder_config == wanted and Predictor(str(ck)).scale == 0.25
    assert Predictor(str(ck), dataset="mpii-nzl").decoder_config == decoder_config_from_args(_args(), recipe,
                                                                                             "mpii-nzl")
    assert Predictor(net, recipe=recipe).decoder_config == wanted and Predictor(net, recipe=recipe).scale == 0.25
    meta = onnx_metadata(net, recipe)
    assert meta["decoder"] == wanted.to_dict() and meta["decoder_dataset"] == "synthetic"
    assert meta["recipe_decoder"] == RECIPE["decoder"]
    pairs = list(scene.iter_samples("bench", "val", 1, "hand"))
    result = scan_scale(str(ck), pairs)
    assert result["decoder"] == wanted.to_dict() and [r["scale"] for r in result["results"]] == [0.25]
    assert result["results"][0]["long_edge"] == round(641 * 0.25)
