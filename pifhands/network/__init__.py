"""Backbones, heads, losses, the model container and self-describing checkpoints.

Modules: `backbones` (the registry: `create_backbone`, `register_backbone`), `heads` (CIF/CAF heads,
`decode_fields`), `losses` (`composite_loss`), `model` (`PoseNetwork`, `create_network`), `checkpoint`
(`save_checkpoint`, `load_network`, `read_checkpoint`). The names below are imported on first use
(importing the package does not load torch).

    >>> from pifhands.network import create_network                      # doctest: +SKIP
    >>> net = create_network("hand", backbone="compact-tiny")              # doctest: +SKIP
"""
from __future__ import annotations

from pifhands._util.lazy import lazy_names

#: public name -> the module that defines it (imported on first use: they need torch)
_PUBLIC = {
    "create_backbone": "pifhands.network.backbones",
    "list_backbones": "pifhands.network.backbones",
    "register_backbone": "pifhands.network.backbones",
    "load_network": "pifhands.network.checkpoint",
    "read_checkpoint": "pifhands.network.checkpoint",
    "save_checkpoint": "pifhands.network.checkpoint",
    "HeadConfig": "pifhands.network.heads",
    "decode_fields": "pifhands.network.heads",
    "LossConfig": "pifhands.network.losses",
    "composite_loss": "pifhands.network.losses",
    "NetworkConfig": "pifhands.network.model",
    "PoseNetwork": "pifhands.network.model",
    "create_network": "pifhands.network.model",
}

__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_names(__name__, _PUBLIC, globals())
