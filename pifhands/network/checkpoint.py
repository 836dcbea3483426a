"""Self-describing checkpoints: tensors plus JSON-able metadata, readable with `weights_only=True`.

A checkpoint is the `checkpoint` kind of pifhands' one artefact format (`pifhands._util.artefact`);
the saved dict::

    {"format": "pifhands-checkpoint", "format_version": 1, "pifhands_version": "...",
     "meta": {"keypoint_model": name, "keypoint_model_data": KeypointModel.to_dict(),
              "network": NetworkConfig.to_dict(), "config": full training recipe, ...},
     "state_dict": {...}, "ema_state_dict": {...} | None,
     "train_state": {"epoch", "step", "epoch_step", "optimizer", "scheduler", "rng", ...} | None,
     "hand_zoom": a hand-zoom artefact's dict (a run's last.pt, when it has a zoom network)}

Writes are atomic: the file is written next to its destination, then renamed over it.
"""
from __future__ import annotations

import random
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from pifhands._util.artefact import KINDS, read_artefact, write_artefact

from pifhands.errors import UserError
from pifhands.skeletons import from_dict as model_from_dict
from pifhands.skeletons import register as register_model
from pifhands.network.model import NetworkConfig, PoseNetwork

KIND = "checkpoint"
FORMAT = "pifhands-" + KIND
FORMAT_VERSION = KINDS[KIND].version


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
                    train_state: Mapping[str, Any] | None = None,
                    hand_zoom: Mapping[str, Any] | None = None, **meta: Any) -> None:
    """A checkpoint to resume training from (`hand_zoom`: the zoom network's entry, when there is one)."""
    write_artefact(path, KIND, network_meta(net, config, **meta), {
        "state_dict": {k: v.detach().cpu() for k, v in net.state_dict().items()},
        "ema_state_dict": None if ema_state is None else {k: v.detach().cpu() for k, v in ema_state.items()},
        "train_state": None if train_state is None else dict(train_state),
        **({"hand_zoom": dict(hand_zoom)} if hand_zoom else {}),
    })


def save_weights(path: str | Path, net: PoseNetwork, config: Mapping[str, Any] | None = None,
                 ema_state: Mapping[str, torch.Tensor] | None = None,
                 hand_zoom: Mapping[str, Any] | None = None, **meta: Any) -> None:
    """The weights prediction needs (a run's `model.pt`): float32 tensors, the EMA weights when given,
    the zoom network's entry; no optimiser, RNG or training state. Read like any checkpoint."""
    state = net.state_dict() if ema_state is None else ema_state
    weights = "ema" if ema_state is not None else "trained"
    write_artefact(path, KIND, network_meta(net, config, weights=weights, **meta), {
        "state_dict": {k: v.detach().cpu().float() if v.is_floating_point() else v.detach().cpu()
                       for k, v in state.items()},
        "ema_state_dict": None, "train_state": None,
        **({"hand_zoom": dict(hand_zoom)} if hand_zoom else {}),
    })


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """A checkpoint's contents (weights and self-describing meta), read with `weights_only=True`.

    >>> data = read_checkpoint("run/last.pt")  # doctest: +SKIP
    >>> data["meta"]["keypoint_model"], data["meta"]["network"]["backbone"]  # doctest: +SKIP
    """
    art = read_artefact(path, KIND)
    data = art.to_dict()
    check_layout(data, path)
    return data


def check_layout(data: Mapping[str, Any], source: str | Path) -> None:
    """Raise a UserError naming the first missing or malformed part of a checkpoint's contents."""
    meta = data.get("meta")
    if not isinstance(meta, Mapping):
        raise UserError(f"{source}: malformed checkpoint: 'meta' is {type(meta).__name__}, not a mapping")
    for key in ("keypoint_model_data", "network"):
        if not isinstance(meta.get(key), Mapping):
            raise UserError(f"{source}: malformed checkpoint: meta[{key!r}] is missing or not a mapping")
    if meta.get("config") is not None and not isinstance(meta.get("config"), Mapping):
        raise UserError(f"{source}: malformed checkpoint: meta['config'] is not a mapping")
    for key in ("state_dict", "ema_state_dict"):
        state = data.get(key)
        if key == "ema_state_dict" and state is None:
            continue
        if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise UserError(f"{source}: malformed checkpoint: {key!r} is not a mapping of tensors")


def load_weights(net: torch.nn.Module, state: Mapping[str, torch.Tensor], source: str | Path) -> None:
    """`net.load_state_dict(state)`; weights of another network give a UserError naming the first mismatch."""
    try:
        net.load_state_dict(state)
    except RuntimeError as exc:
        detail = next((ln.strip() for ln in str(exc).splitlines()[1:] if ln.strip()), str(exc)[:200])
        raise UserError(f"{source}: the weights do not fit this network ({detail[:200]}); give a checkpoint "
                        f"of the same keypoint model and backbone") from None


def resolve_device(name: str) -> torch.device:
    """The torch device `name`; a UserError naming the fix when it does not exist on this machine."""
    try:
        device = torch.device(name)
    except RuntimeError as exc:
        raise UserError(f"unknown device {name!r} ({exc}); use cpu, cuda or cuda:N") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError(f"device {name!r} asked for, but this machine has no usable CUDA GPU; use --device cpu")
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise UserError(f"device {name!r}: this machine has {torch.cuda.device_count()} CUDA GPU(s)")
    elif device.type == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise UserError(f"device {name!r} is not available here; use --device cpu")
    return device


def load_network(path_or_data: str | Path | Mapping[str, Any], use_ema: bool = True,
                 source: str | None = None) -> PoseNetwork:
    """Rebuild the network a checkpoint describes (keypoint model from its stored data) and load its weights;
    `source` names the file in messages when its contents are given."""
    data = path_or_data if isinstance(path_or_data, Mapping) else read_checkpoint(path_or_data)
    if source is None:
        source = path_or_data if not isinstance(path_or_data, Mapping) else "checkpoint"
    check_layout(data, source)
    meta = data["meta"]
    try:
        km = model_from_dict(meta["keypoint_model_data"])
        net_config = NetworkConfig.from_dict(meta["network"])
    except UserError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{source}: malformed checkpoint meta ({type(exc).__name__}: {exc})") from None
    km = register_model(km)  # samples and outputs name it
    try:
        net = PoseNetwork(km, net_config)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{source}: the checkpoint describes a network this pifhands cannot build ({exc})") from None
    state = data.get("ema_state_dict") if use_ema and data.get("ema_state_dict") else data["state_dict"]
    load_weights(net, state, source)
    net.eval()
    return net
