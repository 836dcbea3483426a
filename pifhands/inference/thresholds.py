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
decoded defaulting to the one it was trained on (the stored recipe's `dataset`). `StoredRecipe` is
the typed view of what decoding reads of a recipe (its training dataset, decoder threshold sets and
training scale); every road that decodes a checkpoint (`Predictor`, `pifhands predict` with either
backend, `export`'s metadata, `eval --checkpoint`, `grid`, `scan-scale`, the trainer's validation)
takes one and asks it (`StoredRecipe.decoder_config`; `stored_decoder_config` is the same rule on a
recipe dict).

    >>> stored = {"dataset": "synthetic", "decoder": {"default": {"seed_threshold": 0.2},
    ...                                               "synthetic": {"seed_threshold": 0.1}}}
    >>> stored_decoder_config(stored).seed_threshold, stored_decoder_config(stored, "mpii").seed_threshold
    (0.1, 0.2)
"""
from __future__ import annotations

from dataclasses import dataclass, field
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


@dataclass(frozen=True)
class StoredRecipe:
    """What decoding a checkpoint reads of the recipe it stores: the dataset it was trained on, the
    recipe's decoder threshold sets (`default` and one per dataset) and its training scale
    (`augment.base_scale`, 1.0 for a checkpoint that stores no recipe)."""

    dataset: str | None = None
    decoder_sets: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    base_scale: float = 1.0
    #: the whole merged recipe it was read from (what an export or a backend stores beside it)
    config: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def from_config(cls, recipe: Any) -> "StoredRecipe":
        """From a merged recipe dict, a typed training recipe (anything with a `config` dict), itself, or None."""
        if isinstance(recipe, cls):
            return recipe
        if recipe is not None and not isinstance(recipe, Mapping):
            recipe = getattr(recipe, "config", None)
        data = dict(recipe or {})
        name = data.get("dataset")
        sets = {str(k): dict(v or {}) for k, v in (data.get("decoder") or {}).items()}
        scale = float((data.get("augment") or {}).get("base_scale", 1.0))
        return cls(name if isinstance(name, str) and name else None, sets, scale, data)

    @classmethod
    def of_checkpoint(cls, data: Mapping[str, Any]) -> "StoredRecipe":
        """The stored recipe of a checkpoint's contents (`read_checkpoint(path)`)."""
        return cls.from_config(checkpoint_recipe(data))

    def decoder_settings(self, dataset: str | None = None) -> dict[str, Any]:
        """`decoder.default` updated by `decoder.<dataset>` (None: the training dataset's)."""
        return recipe_decoder_settings({"decoder": self.decoder_sets}, self.dataset if dataset is None else dataset)

    def decoder_config(self, dataset: str | None = None,
                       overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
        """The decoder settings in force: overrides > `decoder.<dataset>` (None: the training dataset)
        > `decoder.default` > `DecoderConfig()` (`resolve_decoder_config`)."""
        return resolve_decoder_config({"decoder": self.decoder_sets}, self.dataset if dataset is None else dataset,
                                      overrides)


def training_dataset(recipe: Mapping[str, Any] | None) -> str | None:
    """The dataset a stored recipe was trained on (its `dataset`), None when it names none."""
    return StoredRecipe.from_config(recipe).dataset


def stored_decoder_config(recipe: Any, dataset: str | None = None,
                          overrides: Mapping[str, Any] | None = None) -> DecoderConfig:
    """The decoder settings for a checkpoint's stored recipe (`StoredRecipe.decoder_config`): for
    `dataset`, which defaults (None) to the recipe's training dataset."""
    return StoredRecipe.from_config(recipe).decoder_config(dataset, overrides)


def checkpoint_recipe(data: Mapping[str, Any]) -> dict[str, Any]:
    """The recipe a checkpoint stores (`read_checkpoint(path)["meta"]["config"]`; {} when it stores none)."""
    return dict((data.get("meta") or {}).get("config") or {})


def training_scale(recipe: Any) -> float:
    """The resize factor a stored recipe trained at (`StoredRecipe.base_scale`): the input size every
    road predicts at unless told otherwise."""
    return StoredRecipe.from_config(recipe).base_scale
