"""Synthetic 3D hands for training and validating the lifter: the synthetic world's kinematic hand,
posed at random within its joint limits, both sides, random sizes and random pinhole cameras.

Camera frame: x right, y down, z away from the camera (millimetres). The world's hand is built in a
local frame whose z points *towards* the camera, so its right hand becomes camera-frame 3D with
z negated (a mirror: without it, its right hands would come out left-handed); a left hand is the
right hand mirrored in x. With these, det[index MCP - wrist, little MCP - wrist, thumb tip - wrist]
(`skeletons.anatomy.chirality`) is positive on every right hand and negative on every left one, as on the
real datasets.
The world's thumb may lie flat in the palm plane, which no real thumb does (its CMC joint sits in
front of the palm); here the thumb's CMC flexion starts at `thumb_cmc_min_deg`.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from pifhands.skeletons.anatomy import LEFT_MIRROR, VIEWER_Z_TO_CAMERA
from pifhands.synthetic.hand import N_KEYPOINTS, hand_points, sample_finger_pose

#: the local-to-camera mirror of the world's right hand (its local z points towards the camera)
RIGHT_TO_CAMERA = VIEWER_Z_TO_CAMERA


@dataclass(frozen=True)
class SynthConfig:
    """Ranges of the generated hands and cameras."""

    hand_length_mm: tuple[float, float] = (160.0, 210.0)   # wrist to the tip of the extended middle finger
    focal_px: tuple[float, float] = (250.0, 1500.0)
    distance_mm: tuple[float, float] = (250.0, 1200.0)     # depth of the palm centre
    offset_px: float = 250.0                               # palm centre's pixel offset from the principal point, +-
    noise_frac: tuple[float, float] = (0.0, 0.025)         # 2D noise sigma as a fraction of the 2D hand box side
    thumb_cmc_min_deg: float = 10.0
    drop_prob: float = 0.05                                # chance per hand of losing a few joints (not wrist/middle1)

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> "SynthConfig":
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})


def articulations(n: int, rng: np.random.Generator, thumb_cmc_min_deg: float = 10.0) -> np.ndarray:
    """(n, 21, 3) right hands in camera orientation, unit hand length, wrist at the origin."""
    out = np.empty((n, N_KEYPOINTS, 3))
    floor = np.radians(thumb_cmc_min_deg)
    for i in range(n):  # one kinematic chain per hand: the world's hand model is per hand
        flex, abduction = sample_finger_pose(rng)
        flex[0, 0] = max(flex[0, 0], floor)
        out[i] = hand_points(flex, abduction)[:N_KEYPOINTS]
    return out * RIGHT_TO_CAMERA


def place_hands(local: np.ndarray, rng: np.random.Generator, config: SynthConfig = SynthConfig(),
                root: tuple[int, int] = (0, 9)) -> dict[str, np.ndarray]:
    """Random side, size, orientation and camera for each articulated hand (vectorised).

    Returns joints_mm (n, 21, 3) camera frame, uv (n, 21, 2) noisy pixels, uv_clean, side (n,)
    (+1 right, -1 left), intrinsics (n, 4) fx fy cx cy, hand_length_mm (n,), present (n, 21) bool.
    """
    n = len(local)
    side = np.where(rng.random(n) < 0.5, 1.0, -1.0)
    pts = np.where(side[:, None, None] > 0, local, local * LEFT_MIRROR)
    length = rng.uniform(*config.hand_length_mm, n)
    centre = 0.5 * (pts[:, root[0]] + pts[:, root[1]])
    rot = Rotation.random(n, random_state=rng).as_matrix()
    pts = np.einsum("nij,nkj->nki", rot, pts - centre[:, None]) * length[:, None, None]
    f = rng.uniform(*config.focal_px, n)
    z = rng.uniform(*config.distance_mm, n)
    offset = rng.uniform(-config.offset_px, config.offset_px, (n, 2))
    cam_centre = np.c_[offset / f[:, None] * z[:, None], z]
    joints = pts + cam_centre[:, None]
    joints[..., 2] = np.maximum(joints[..., 2], 30.0)  # never behind the camera (only the nearest, largest hands)
    cx = cy = np.zeros(n)
    uv_clean = f[:, None, None] * joints[..., :2] / joints[..., 2:3]
    side_px = np.ptp(uv_clean, axis=1).max(axis=1)
    sigma = rng.uniform(*config.noise_frac, n) * side_px
    uv = uv_clean + rng.normal(size=uv_clean.shape) * sigma[:, None, None]
    present = np.ones((n, N_KEYPOINTS), dtype=bool)
    drop = rng.random(n) < config.drop_prob
    if drop.any():
        lost = rng.random((int(drop.sum()), N_KEYPOINTS)) < 0.15
        lost[:, list(root)] = False
        present[drop] = ~lost
    return {"joints_mm": joints, "uv": uv, "uv_clean": uv_clean, "side": side,
            "intrinsics": np.stack([f, f, cx, cy], axis=1), "hand_length_mm": length, "present": present}


def sample_hands(n: int, seed: int, config: SynthConfig = SynthConfig()) -> dict[str, np.ndarray]:
    """`n` random hands from one seed (articulations and placements)."""
    rng = np.random.default_rng(seed)
    return place_hands(articulations(n, rng, config.thumb_cmc_min_deg), rng, config)

