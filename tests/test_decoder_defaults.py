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
