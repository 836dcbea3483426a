"""Keypoint models as data, and the registry that finds them by name or file.

    >>> from pifhands.skeletons import get_model
    >>> get_model("hand").n_keypoints
    21

A model read from a JSON file (`get_model("my_model.json")`) or handed to `register` is found by
its name from then on, in this process: samples, annotations and checkpoints name their model,
and whoever reads them looks the name up here. A name stands for one definition: the built-in
names cannot be taken by another, and a second, different definition under a name already in use
is refused (two runs in one process can never silently swap a model under each other's samples);
`forget(name)` releases a name.

Modules: `model` (KeypointModel, validation, `from_dict`, `load`), `builtin` (the built-in models' data),
`registry` (`get_model`, `list_models`, `register`, `forget`), `anatomy` (hands, arms, palm centre,
chirality). The names below are imported on first use.
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it
_PUBLIC = {
    "KeypointModel": "pifhands.skeletons.model",
    "KeypointModelError": "pifhands.skeletons.model",
    "from_dict": "pifhands.skeletons.model",
    "load": "pifhands.skeletons.model",
    "validate": "pifhands.skeletons.model",
    "forget": "pifhands.skeletons.registry",
    "get_model": "pifhands.skeletons.registry",
    "list_models": "pifhands.skeletons.registry",
    "register": "pifhands.skeletons.registry",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
