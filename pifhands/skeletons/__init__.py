"""Keypoint models as data, and the registry that finds them by name or file."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pifhands.skeletons.builtin import BUILTIN
from pifhands.skeletons.model import KeypointModel, KeypointModelError, from_dict, load, validate

__all__ = ["KeypointModel", "KeypointModelError", "get_model", "list_models", "from_dict", "load", "validate"]


def list_models() -> list[str]:
    """Names of the built-in keypoint models."""
    return sorted(BUILTIN)


@lru_cache(maxsize=None)
def _builtin(name: str) -> KeypointModel:
    return from_dict(BUILTIN[name]())


def get_model(name_or_path: str | Path | KeypointModel) -> KeypointModel:
    """A built-in model by name, or a user model from a JSON file path."""
    if isinstance(name_or_path, KeypointModel):
        return name_or_path
    key = str(name_or_path)
    if key in BUILTIN:
        return _builtin(key)
    if key.endswith(".json") or Path(key).is_file():
        return load(key)
    raise KeypointModelError(
        f"unknown keypoint model {key!r}: choose one of {', '.join(list_models())} or give a JSON file")
