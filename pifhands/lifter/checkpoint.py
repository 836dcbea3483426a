"""A trained lifter as a self-describing file, and lifting 2D hands with it.

The file is a `lifter` artefact (`pifhands._util.artefact`, read with `torch.load(...,
weights_only=True)`): its meta holds the network name and config, the keypoint model (its full
definition), the normalisation, the assumed hand size and the training summary; its payload the
weights. Files of format 1 (`version` and the meta at the top level) still load.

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

from pifhands._util.artefact import KINDS, artefact_dict, read_artefact, write_artefact
from pifhands.errors import UserError
from pifhands.lifter.features import HandIndex, centre_on_palm, input_features
from pifhands.lifter.graph import adjacency, normalised_adjacency
from pifhands.lifter.network import LifterConfig, create_lifter
from pifhands.skeletons import KeypointModel, from_dict
from pifhands.synthetic.hand import hand_points

KIND = "lifter"
FORMAT = "pifhands-" + KIND
FORMAT_VERSION = KINDS[KIND].version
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

    def meta(self) -> dict:
        """What describes the lifter (plain data): the artefact's meta."""
        return {"name": f"lifter-{self.lifter.kind}",
                "lifter": self.lifter.to_dict(), "skeleton": self.model.to_dict(),
                "reference_bone": ["wrist", "middle1"], "root": "palm centre 0.5 (wrist + middle1)",
                "hand_length_mm": self.hand_length_mm, "reference_bone_ratio": REFERENCE_BONE_RATIO,
                "training": self.training}

    def to_dict(self) -> dict:
        """The dict a lifter file holds (a `lifter` artefact)."""
        return artefact_dict(KIND, self.meta(), {"state_dict": self.state_dict})

    def network(self) -> torch.nn.Module:
        net = create_lifter(self.lifter, normalised_adjacency(adjacency(self.model)))
        net.load_state_dict(self.state_dict)
        net.eval()
        return net


def save_lifter(bundle: LifterBundle, path: str | Path) -> None:
    """Write a lifter file atomically (the folder is made if needed)."""
    write_artefact(path, KIND, bundle.meta(), {"state_dict": bundle.state_dict})


def load_lifter(path: str | Path) -> LifterBundle:
    """Read a lifter file (format 1 or 2); anything else (a missing file, a 2D checkpoint) is a one-line
    UserError (train a lifter with `pifhands train-lifter`)."""
    art = read_artefact(path, KIND)
    meta = art.meta
    try:
        return LifterBundle(LifterConfig.from_dict(meta["lifter"]), from_dict(meta["skeleton"]),
                            dict(art.payload["state_dict"]), dict(meta.get("training") or {}),
                            float(meta.get("hand_length_mm", DEFAULT_HAND_LENGTH_MM)))
    except (KeyError, TypeError) as exc:
        raise UserError(f"{path}: malformed lifter file ({type(exc).__name__}: {exc})") from None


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
