"""Training recipes: nested JSON dicts with defaults, deep-merged overrides and typed views.

A recipe (configs/<model>.json) overrides `default_config()`; the command line overrides the
recipe (`--set optim.lr=0.001`, or the named flags of `pifhands train`). The merged dict is what
the JSON-lines log and every checkpoint store.
"""
from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any, Mapping

from pifhands.errors import UserError
from pifhands.training.recipe_files import CONFIG_DIR
from pifhands.training.recipe_files import decoder_settings as recipe_decoder_settings
from pifhands.training.augment import AugmentConfig
from pifhands.masking.strategies import MaskConfig
from pifhands.fields.meta import FieldConfig
from pifhands.network.heads import HeadConfig
from pifhands.network.losses import LossConfig



def default_config() -> dict[str, Any]:
    return {
        "model": "hand",
        "dataset": "synthetic",
        "data": {"root": "datasets", "synthetic_preset": "bench", "train_images": 2000, "val_images": 200,
                 "synthetic_seed": None, "cache_dir": None,
                 "strategy": "default", "dataset_weights": None, "mpii_folder": None},
        "network": {"backbone": "compact", "backbone_options": {}, "head": HeadConfig().to_dict(),
                    "pretrained": None},
        "fields": FieldConfig().to_dict(),
        "loss": LossConfig().to_dict(),
        "augment": AugmentConfig().to_dict(),
        "optim": {"optimizer": "adamw", "lr": 2e-3, "momentum": 0.9, "nesterov": True, "weight_decay": 1e-4,
                  "warmup_steps": 100, "schedule": "cosine", "schedule_clock": "steps",
                  "step_milestones": [0.7, 0.9], "step_gamma": 0.1, "min_lr_ratio": 0.02,
                  "clip_grad_norm": 5.0, "ema_decay": 0.0, "amp": True},
        "train": {"epochs": 10, "batch_size": 8, "workers": 1, "seed": 0, "max_minutes": None,
                  "max_steps": None, "checkpoint_every": 0, "log_every": 10, "val_images": 50,
                  "val_every": 1, "threads": None, "device": "auto"},
        "decoder": {"default": {"seed_threshold": 0.2, "instance_threshold": 0.15, "keypoint_threshold": 0.15}},
        "masking": MaskConfig().to_dict(),
    }


def deep_merge(base: Mapping[str, Any], update: Mapping[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(dict(base))
    for k, v in update.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def recipe_path(name: str) -> Path:
    p = Path(name)
    if p.suffix == ".json" or p.is_file():
        return p
    return CONFIG_DIR / f"{name}.json"


def load_recipe(name_or_path: str | None) -> dict[str, Any]:
    """Defaults merged with a recipe (a name in configs/ or a JSON path); None: defaults only."""
    config = default_config()
    if name_or_path is None:
        return config
    p = recipe_path(name_or_path)
    if not p.is_file():
        raise UserError(f"no recipe {p}; recipes: {', '.join(sorted(q.stem for q in CONFIG_DIR.glob('*.json')))}")
    try:
        recipe = json.loads(p.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"recipe {p} is not valid JSON: {exc}") from None
    recipe.pop("_comment", None)
    return deep_merge(config, recipe)


def parse_value(text: str) -> Any:
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def set_path(config: dict[str, Any], dotted: str, value: Any) -> None:
    """Set `a.b.c = value`; the path must exist (catches typos) unless its parent is free-form."""
    keys = dotted.split(".")
    node = config
    for k in keys[:-1]:
        if not isinstance(node.get(k), dict):
            raise UserError(f"--set {dotted}: {k!r} is not a section of the configuration")
        node = node[k]
    free_form = keys[0] in ("decoder",) or keys[-2:-1] == ["backbone_options"]
    if keys[-1] not in node and not free_form:
        raise UserError(f"--set {dotted}: unknown key {keys[-1]!r}; known: {', '.join(sorted(node))}")
    node[keys[-1]] = value


def apply_overrides(config: dict[str, Any], assignments: list[str]) -> dict[str, Any]:
    for item in assignments or []:
        if "=" not in item:
            raise UserError(f"--set expects KEY=VALUE, got {item!r}")
        key, value = item.split("=", 1)
        set_path(config, key.strip(), parse_value(value))
    return config


def augment_config(config: Mapping[str, Any]) -> AugmentConfig:
    return AugmentConfig.from_dict(config["augment"])


def field_config(config: Mapping[str, Any]) -> FieldConfig:
    """The encoder's constants; their stride must be the network head's (targets and outputs share one grid)."""
    fields = FieldConfig(**config["fields"])
    head_stride = ((config.get("network") or {}).get("head") or {}).get("stride")
    if head_stride is not None and int(head_stride) != fields.stride:
        raise UserError(f"fields.stride ({fields.stride}) differs from network.head.stride ({head_stride}): "
                        f"the targets must lie on the network's field grid; set both, e.g. "
                        f"--set fields.stride={head_stride} --set network.head.stride={head_stride}")
    return fields


def loss_config(config: Mapping[str, Any]) -> LossConfig:
    return LossConfig.from_dict(config["loss"])


def decoder_settings(config: Mapping[str, Any], dataset: str | None = None) -> dict[str, Any]:
    """The decoder thresholds for a dataset (default: the config's own dataset)."""
    return recipe_decoder_settings(config, dataset or config.get("dataset", ""))
