"""A trained lifter as a self-describing file, and lifting 2D hands with it.

The file is a plain dict of strings, numbers, lists and tensors (`torch.load(..., weights_only=True)`
reads it): format, version, network name and config, the keypoint model (its full definition),
the normalisation, the assumed hand size and the training summary.

Scale: the network predicts joints relative to the palm centre in units of the reference bone
(wrist -> middle MCP). `lift` turns them into millimetres with an assumed hand length
(`hand_length_mm`, 185 mm by default: the middle of the training range 160-210 mm), i.e. a reference
bone of `REFERENCE_BONE_RATIO` x 185 = 87 mm. A hand's true size cannot be read from one image,
so the figures are root-relative millimetres *at that assumed size*.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from pifhands.errors import UserError
from pifhands.lifter.features import HandIndex, centre_on_palm, input_features
from pifhands.lifter.graph import adjacency, normalised_adjacency
from pifhands.lifter.network import LifterConfig, create_lifter
from pifhands.skeletons import KeypointModel, from_dict
from pifhands.synthetic.hand import hand_points

FORMAT = "pifhands-lifter"
VERSION = 1
DEFAULT_HAND_LENGTH_MM = 185.0


def _reference_bone_ratio() -> float:
    """Wrist -> middle MCP of the synthetic world's hand, in hand lengths."""
    p = hand_points(np.zeros((5, 3)), np.zeros(5))
    return float(np.linalg.norm(p[9] - p[0]))


REFERENCE_BONE_RATIO = _reference_bone_ratio()


@dataclass
class LifterBundle:
    lifter: LifterConfig
    model: KeypointModel
    state_dict: dict
    training: dict = field(default_factory=dict)
    hand_length_mm: float = DEFAULT_HAND_LENGTH_MM

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": VERSION, "name": f"lifter-{self.lifter.kind}",
                "lifter": self.lifter.to_dict(), "skeleton": self.model.to_dict(),
                "reference_bone": ["wrist", "middle1"], "root": "palm centre 0.5 (wrist + middle1)",
                "hand_length_mm": self.hand_length_mm, "reference_bone_ratio": REFERENCE_BONE_RATIO,
                "training": self.training, "state_dict": self.state_dict}

    def network(self) -> torch.nn.Module:
        net = create_lifter(self.lifter, normalised_adjacency(adjacency(self.model)))
        net.load_state_dict(self.state_dict)
        net.eval()
        return net


def save_lifter(bundle: LifterBundle, path: str | Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(bundle.to_dict(), tmp)
    tmp.replace(path)


def load_lifter(path: str | Path) -> LifterBundle:
    """Read a lifter file; anything else (a missing file, a 2D checkpoint) is a one-line UserError."""
    try:
        data = torch.load(Path(path), map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise UserError(f"lifter file {path} does not exist") from None
    except Exception as e:  # noqa: BLE001 - torch raises many kinds for a file that is not its own
        raise UserError(f"cannot read lifter file {path}: {type(e).__name__}: {str(e).splitlines()[0][:200]}") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise UserError(f"{path} is not a pifhands lifter (train one with `pifhands train-lifter`)")
    if data.get("version") != VERSION:
        raise UserError(f"{path}: lifter file version {data.get('version')}, this pifhands reads {VERSION}")
    return LifterBundle(LifterConfig.from_dict(data["lifter"]), from_dict(data["skeleton"]), data["state_dict"],
                        data.get("training", {}), float(data.get("hand_length_mm", DEFAULT_HAND_LENGTH_MM)))


def lift_normalised(net: torch.nn.Module, uv: np.ndarray, present: np.ndarray, side: np.ndarray,
                    idx: HandIndex) -> np.ndarray:
    """(N, 21, 2) pixels -> (N, 21, 3) palm-centred joints in reference-bone units."""
    x = torch.from_numpy(input_features(uv, present, side, idx))
    with torch.no_grad():
        return centre_on_palm(net(x), idx).numpy().astype(np.float64)


def lift_hands(bundle: LifterBundle, uv: np.ndarray, present: np.ndarray, side: np.ndarray,
               hand_length_mm: float | None = None, net: torch.nn.Module | None = None) -> np.ndarray:
    """(N, 21, 2) pixels of hands in `hand` order, (N, 21) bool, (N,) +1 right / -1 left -> (N, 21, 3)
    palm-centred millimetres at the assumed hand length (NaN for hands without wrist and middle MCP)."""
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 21, 2)
    present = np.asarray(present, dtype=bool).reshape(-1, 21)
    idx = HandIndex.of(bundle.model)
    net = bundle.network() if net is None else net
    out = lift_normalised(net, uv, present, np.asarray(side, dtype=np.float64), idx)
    length = bundle.hand_length_mm if hand_length_mm is None else hand_length_mm
    out *= REFERENCE_BONE_RATIO * length
    out[~(present[:, idx.wrist] & present[:, idx.middle1])] = np.nan
    return out
