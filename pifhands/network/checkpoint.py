"""Self-describing checkpoints: tensors plus JSON-able metadata, readable with `weights_only=True`.

Layout of the saved dict::

    {"format": "pifhands-checkpoint", "format_version": 1, "pifhands_version": "...",
     "meta": {"keypoint_model": name, "keypoint_model_data": KeypointModel.to_dict(),
              "network": NetworkConfig.to_dict(), "config": full training recipe, ...},
     "state_dict": {...}, "ema_state_dict": {...} | None,
     "train_state": {"epoch", "step", "epoch_step", "optimizer", "scheduler", "rng", ...} | None}

Writes are atomic: the file is written next to its destination, then renamed over it.
"""
from __future__ import annotations

import random
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from pifhands._util.atomic import write_atomic

from pifhands import __version__
from pifhands.errors import UserError
from pifhands.skeletons import from_dict as model_from_dict
from pifhands.skeletons import register as register_model
from pifhands.network.model import NetworkConfig, PoseNetwork

FORMAT = "pifhands-checkpoint"
FORMAT_VERSION = 1


def atomic_torch_save(obj: Any, path: str | Path) -> None:
    """torch.save to a temporary file, synced, then renamed into place."""
    write_atomic(path, lambda fh: torch.save(obj, fh), mode="wb", sync=True)


def rng_state() -> dict[str, Any]:
    """Python, numpy and torch RNG states in weights_only-safe types."""
    py = random.getstate()
    np_state = np.random.get_state()
    return {
        "python": [py[0], list(py[1]), py[2]],
        "numpy": {"keys": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                  "has_gauss": int(np_state[3]), "gauss": float(np_state[4])},
        "torch": torch.get_rng_state(),
    }


def set_rng_state(state: Mapping[str, Any]) -> None:
    py = state["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = state["numpy"]
    np.random.set_state(("MT19937", n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    torch.set_rng_state(state["torch"])


def network_meta(net: PoseNetwork, config: Mapping[str, Any] | None = None, **extra: Any) -> dict[str, Any]:
    return {"keypoint_model": net.keypoint_model.name,
            "keypoint_model_data": net.keypoint_model.to_dict(),
            "network": net.config.to_dict(),
            "config": dict(config or {}), **extra}


def save_checkpoint(path: str | Path, net: PoseNetwork, config: Mapping[str, Any] | None = None,
                    ema_state: Mapping[str, torch.Tensor] | None = None,
                    train_state: Mapping[str, Any] | None = None, **meta: Any) -> None:
    atomic_torch_save({
        "format": FORMAT, "format_version": FORMAT_VERSION, "pifhands_version": __version__,
        "meta": network_meta(net, config, **meta),
        "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        "ema_state_dict": None if ema_state is None else {k: v.detach().cpu() for k, v in ema_state.items()},
        "train_state": None if train_state is None else dict(train_state),
    }, path)


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's contents (weights and self-describing meta), read with `weights_only=True`.

    >>> data = read_checkpoint("run/last.pt")  # doctest: +SKIP
    >>> data["meta"]["keypoint_model"], data["meta"]["network"]["backbone"]  # doctest: +SKIP
    """
    p = Path(path)
    if not p.is_file():
        raise UserError(f"checkpoint {p} does not exist")
    try:
        data = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as exc:
        raise UserError(f"cannot read checkpoint {p}: {type(exc).__name__}: {exc}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UserError(f"{p} is not a pifhands checkpoint")
    if int(data.get("format_version", 0)) > FORMAT_VERSION:
        raise UserError(f"{p} has checkpoint format {data['format_version']}; this pifhands reads up to {FORMAT_VERSION}")
    return data


def load_network(path_or_data: str | Path | Mapping[str, Any], use_ema: bool = True) -> PoseNetwork:
    """Rebuild the network a checkpoint describes (keypoint model from its stored data) and load its weights."""
    data = path_or_data if isinstance(path_or_data, Mapping) else read_checkpoint(path_or_data)
    meta = data["meta"]
    km = register_model(model_from_dict(meta["keypoint_model_data"]))  # samples and outputs name it
    net = PoseNetwork(km, NetworkConfig.from_dict(meta["network"]))
    state = data.get("ema_state_dict") if use_ema and data.get("ema_state_dict") else data["state_dict"]
    net.load_state_dict(state)
    net.eval()
    return net
