"""Where recipes live and the decoder thresholds they hold per keypoint model and dataset.

A recipe is `configs/<model>.json`; its `decoder` section maps dataset names to threshold sets,
with `default` as the fallback: `decoder.default` updated by `decoder.<dataset>`.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Mapping

from pifhands.decoder import DecoderConfig



def _config_dir() -> Path:
    """The recipes: inside an installed wheel (pifhands/configs), else configs/ of a source checkout."""
    package = Path(__file__).resolve().parents[1]
    shipped = package / "configs"
    return shipped if shipped.is_dir() else package.parent / "configs"


CONFIG_DIR = _config_dir()


def recipe_file(model: str) -> Path:
    return CONFIG_DIR / f"{Path(model).stem}.json"


def read_recipe(model: str) -> dict[str, Any]:
    """The raw recipe of a keypoint model ({} when there is none)."""
    path = recipe_file(model)
    if not path.is_file():
        return {}
    return json.loads(path.read_text())


def decoder_settings(recipe: Mapping[str, Any], dataset: str | None) -> dict[str, Any]:
    """`decoder.default` updated by `decoder.<dataset>`."""
    section = recipe.get("decoder") or {}
    out = dict(section.get("default", {}))
    if dataset:
        out.update(section.get(dataset, {}))
    return out


def decoder_config_for(model: str, dataset: str | None = None, base: DecoderConfig = DecoderConfig()) -> DecoderConfig:
    """The recipe's decoder thresholds for this model and dataset, over the decoder defaults."""
    settings = decoder_settings(read_recipe(model), dataset)
    known = set(DecoderConfig.__dataclass_fields__)
    return base.updated(**{k: v for k, v in settings.items() if k in known})
