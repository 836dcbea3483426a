"""The registry of keypoint models: the built-in ones by name, user models read from JSON files or
registered, by name from then on, in this process (`get_model`, `list_models`, `register`, `forget`)."""
from __future__ import annotations

from dataclasses import fields, replace
from functools import lru_cache
from pathlib import Path

from pifhands.skeletons.builtin import BUILTIN
from pifhands.skeletons.model import KeypointModel, KeypointModelError, from_dict, load

#: user models by name (read from files or registered), in this process
_USER_MODELS: dict[str, KeypointModel] = {}


def list_models() -> list[str]:
    """Names of the built-in keypoint models."""
    return sorted(BUILTIN)


@lru_cache(maxsize=None)
def _builtin(name: str) -> KeypointModel:
    return from_dict(BUILTIN[name]())


def register(model: KeypointModel) -> KeypointModel:
    """Make a user model findable by its name (`get_model(model.name)`); returns it.

    A built-in name may only be registered with the built-in definition itself.
    """
    if model.name in BUILTIN:
        builtin = _builtin(model.name)
        if not model.surface_offset_mm and not model.bone_length_mm:
            # a description written before the models held 3D data (an older checkpoint) takes the built-in's
            model = replace(model, surface_offset_mm=builtin.surface_offset_mm, bone_length_mm=builtin.bone_length_mm)
        if model != builtin:
            what = [f.name for f in fields(builtin) if getattr(model, f.name) != getattr(builtin, f.name)]
            raise KeypointModelError(f"keypoint model {model.name!r} differs from the built-in model of that "
                                     f"name ({', '.join(what) or 'its data'}): a checkpoint trained with an "
                                     "earlier definition of it must be trained again; a model of your own "
                                     "needs a name of its own")
        return model
    known = _USER_MODELS.setdefault(model.name, model)
    if known != model:
        raise KeypointModelError(f"a different keypoint model named {model.name!r} is already in use in this "
                                 "process: give this one a name of its own (or forget the other first)")
    return known


def forget(name: str | None = None) -> None:
    """Release a registered user model's name (all of them with None); built-in models stay."""
    if name is None:
        _USER_MODELS.clear()
    else:
        _USER_MODELS.pop(name, None)


def get_model(name_or_path: str | Path | KeypointModel) -> KeypointModel:
    """A built-in model by name, a user model from a JSON file path, or one read/registered before by name."""
    if isinstance(name_or_path, KeypointModel):
        return name_or_path
    key = str(name_or_path)
    if key in BUILTIN:
        return _builtin(key)
    if key.endswith(".json") or Path(key).is_file():
        return register(load(key))
    if key in _USER_MODELS:
        return _USER_MODELS[key]
    raise KeypointModelError(
        f"unknown keypoint model {key!r}: choose one of {', '.join(list_models())} or give a JSON file")
