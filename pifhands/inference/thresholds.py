"""The decoder settings in force, resolved in one place and one order.

    >>> resolve_decoder_config({"decoder": {"default": {"seed_threshold": 0.2},
    ...                                     "mpii": {"seed_threshold": 0.1}}},
    ...                        "mpii", {"instance_threshold": 0.05}).seed_threshold
    0.1

Order, the first that states a setting wins: the overrides (the command line; None means "not
given") > the recipe's `decoder.<dataset>` > the recipe's `decoder.default` > the built-in
default (`DecoderConfig()`). A recipe is the merged training configuration dict (a recipe file,
or the one a checkpoint stores).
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
