"""The decoder settings in force, resolved in one place and one order.

    >>> resolve_decoder_config({"decoder": {"default": {"seed_threshold": 0.2},
    ...                                     "mpii": {"seed_threshold": 0.1}}},
    ...                        "mpii", {"instance_threshold": 0.05}).seed_threshold
    0.1

Order, the first that states a setting wins: the overrides (the command line; None means "not
given") > the recipe's `decoder.<dataset>` > the recipe's `decoder.default` > the built-in
default (`DecoderConfig()`). A recipe is the merged training configuration dict (a recipe file,
or the one a checkpoint stores).

A checkpoint is decoded by the same rule applied to the recipe it stores, with the dataset being
decoded defaulting to the one it was trained on (the stored recipe's `dataset`): every road that
decodes a checkpoint (`Predictor`, `pifhands predict` with either backend, `export`'s metadata,
`eval --checkpoint`, `grid`, `scan-scale`, the trainer's validation) calls `stored_decoder_config`.

    >>> stored = {"dataset": "synthetic", "decoder": {"default": {"seed_threshold": 0.2},
    ...                                               "synthetic": {"seed_threshold": 0.1}}}
    >>> stored_decoder_config(stored).seed_threshold, stored_decoder_config(stored, "mpii").seed_threshold
    (0.1, 0.2)
"""
from __future__ import annotations

from typing import Any, Mapping

from pifhands.decoder import DecoderConfig

_KNOWN = frozenset(DecoderConfig.__dataclass_fields__)


def recipe_decoder_settings(recipe: Mapping[str, Any] | None, dataset: str | None = None) -> dict[str, Any]:
    """`decoder.default` of a recipe updated by `decoder.<dataset>` (a plain dict, possibly empty)."""
    section = (recipe or {}).get("decoder") or {}
    out = dict(section.get("default", {}))
    if dataset:
        out.update(section.get(dataset, {}))
    return out


def as_decoder_config(settings: DecoderConfig | Mapping[str, Any] | None) -> DecoderConfig:
    """A `DecoderConfig` from itself, a dict of its fields (over the built-in defaults), or None."""
    if isinstance(settings, DecoderConfig):
        return settings
    values = {k: v for k, v in dict(settings or {}).items() if not str(k).startswith("_")}
    unknown = sorted(set(values) - _KNOWN)
    if unknown:
        raise ValueError(f"not decoder settings: {', '.join(unknown)}; known: {', '.join(sorted(_KNOWN))}")
    return DecoderConfig().updated(**values)


def resolve_decoder_config(recipe: Mapping[str, Any] | None = None, dataset: str | None = None,
                           overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
    """The decoder settings: overrides > recipe `decoder.<dataset>` > recipe `decoder.default` > built-in."""
    return as_decoder_config(recipe_decoder_settings(recipe, dataset)).updated(**dict(overrides or {}))


def training_dataset(recipe: Mapping[str, Any] | None) -> str | None:
    """The dataset a stored recipe was trained on (its `dataset`), None when it names none."""
    name = (recipe or {}).get("dataset")
    return name if isinstance(name, str) and name else None


def stored_decoder_config(recipe: Mapping[str, Any] | None, dataset: str | None = None,
                          overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
    """The decoder settings for a checkpoint's stored recipe: `resolve_decoder_config` for `dataset`,
    which defaults (None) to the recipe's training dataset."""
    return resolve_decoder_config(recipe, training_dataset(recipe) if dataset is None else dataset, overrides)


def checkpoint_recipe(data: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe a checkpoint stores (`read_checkpoint(path)["meta"]["config"]`; {} when it stores none)."""
    return dict((data.get("meta") or {}).get("config") or {})


def training_scale(recipe: Mapping[str, Any] | None) -> float:
    """The resize factor a stored recipe trained at (`augment.base_scale`, 1.0 when absent): the input
    size every road predicts at unless told otherwise."""
    return float(((recipe or {}).get("augment") or {}).get("base_scale", 1.0))
