"""Articulated hands for the synthetic world: finger kinematics within joint limits, 3D rotation.

Local frame of a *right* hand, palm towards the camera, fingers up: x to the thumb side, y down,
z towards the camera. Unit: the hand length (wrist to the tip of the extended middle finger).
Keypoint order is the dataset order (0 wrist, 1-4 thumb CMC->tip, 5-8 index MCP->tip, ...,
17-20 little); after the 21 keypoints come `N_AUX` helper points used to draw the palm.
"""
from __future__ import annotations

import numpy as np

N_KEYPOINTS = 21
#: helper points after the keypoints: wrist corner (thumb side), wrist corner (little side),
#: index knuckle edge, little knuckle edge
N_AUX = 4

# ---- anatomy (unit hand length) ---------------------------------------------------------
_MCP = np.array([[0.115, -0.445, 0.0], [0.035, -0.47, 0.0], [-0.045, -0.45, 0.0], [-0.12, -0.41, 0.0]])
_SEGMENTS = np.array([[0.215, 0.13, 0.11], [0.24, 0.15, 0.12], [0.22, 0.145, 0.115], [0.175, 0.11, 0.10]])
_REST_SPREAD = np.radians([7.0, 0.0, -6.0, -13.0])  # finger direction, positive towards the thumb
_THUMB_CMC = np.array([0.10, -0.10, 0.0])
_THUMB_SEGMENTS = np.array([0.21, 0.16, 0.13])
_THUMB_REST = np.radians(36.0)
_AUX = np.array([[0.14, 0.0, 0.0], [-0.13, 0.0, 0.0], [0.16, -0.43, 0.0], [-0.16, -0.38, 0.0]])

# ---- joint limits (degrees) ---------------------------------------------------------------
#: flexion of MCP, PIP, DIP for the four fingers (negative: hyperextension)
FINGER_FLEX_LIMITS = ((-15.0, 90.0), (0.0, 105.0), (0.0, 75.0))
#: side-to-side abduction at the MCP joint, +- this, for index, middle, ring, little
FINGER_ABDUCTION_LIMITS = (12.0, 8.0, 10.0, 16.0)
#: thumb flexion of CMC, MCP, IP and its abduction range
THUMB_FLEX_LIMITS = ((0.0, 45.0), (0.0, 55.0), (-10.0, 75.0))
THUMB_ABDUCTION_LIMITS = (-20.0, 20.0)
#: wrist: deviation of the hand from the forearm in the image plane, and flexion (pitch)
WRIST_DEVIATION = 45.0
WRIST_PITCH = 60.0

_FLEX_LO = np.radians([lo for lo, _ in FINGER_FLEX_LIMITS])
_FLEX_HI = np.radians([hi for _, hi in FINGER_FLEX_LIMITS])
_THUMB_LO = np.radians([lo for lo, _ in THUMB_FLEX_LIMITS])
_THUMB_HI = np.radians([hi for _, hi in THUMB_FLEX_LIMITS])
_ABD = np.radians(FINGER_ABDUCTION_LIMITS)

#: keypoint chains for drawing: thumb from its CMC, fingers from their MCP
FINGER_CHAINS = ((1, 2, 3, 4), (5, 6, 7, 8), (9, 10, 11, 12), (13, 14, 15, 16), (17, 18, 19, 20))
#: points whose convex hull is the palm
PALM_POINTS = (0, 21, 1, 23, 5, 9, 13, 17, 24, 22)


def sample_finger_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Random joint angles within the limits: flexion (5, 3) and abduction (5,), radians, thumb first.

    Each finger gets a curl level: extended, fully curled or anywhere between (handshapes of
    sign languages mix these), plus per-joint noise; the DIP joint follows the PIP joint.
    """
    mode = rng.random(5)
    curl = np.where(mode < 0.4, rng.uniform(0.0, 0.15, 5),
                    np.where(mode < 0.7, rng.uniform(0.75, 1.0, 5), rng.uniform(0.0, 1.0, 5)))
    noise = rng.normal(0.0, np.radians(8.0), (5, 3))
    flex = np.empty((5, 3))
    fingers = curl[1:, None] * _FLEX_HI[None, :] + noise[1:]
    fingers[:, 2] = 0.7 * fingers[:, 1] + noise[1:, 2]  # DIP couples to PIP
    flex[1:] = np.clip(fingers, _FLEX_LO, _FLEX_HI)
    flex[0] = np.clip(curl[0] * _THUMB_HI + noise[0], _THUMB_LO, _THUMB_HI)
    abduction = np.empty(5)
    abduction[0] = rng.uniform(*np.radians(THUMB_ABDUCTION_LIMITS))
    # curled fingers close up, extended ones may spread
    abduction[1:] = rng.uniform(-1.0, 1.0, 4) * _ABD * (1.0 - 0.7 * curl[1:])
    return flex, abduction


def hand_points(flex: np.ndarray, abduction: np.ndarray) -> np.ndarray:
    """(21 + N_AUX, 3) local 3D points of a right hand with these joint angles (see module doc)."""
    pts = np.zeros((N_KEYPOINTS + N_AUX, 3))
    # four fingers at once: flexion turns each finger from its palm-plane direction towards +z
    a = _REST_SPREAD + abduction[1:]
    d0 = np.stack([np.sin(a), -np.cos(a), np.zeros(4)], axis=1)            # (4, 3)
    theta = np.cumsum(flex[1:], axis=1)                                      # (4, 3)
    z = np.array([0.0, 0.0, 1.0])
    seg = _SEGMENTS[:, :, None] * (d0[:, None, :] * np.cos(theta)[..., None] + z * np.sin(theta)[..., None])
    joints = _MCP[:, None, :] + np.concatenate([np.zeros((4, 1, 3)), np.cumsum(seg, axis=1)], axis=1)
    pts[5:21] = joints.reshape(16, 3)
    # thumb: bends across the palm and towards the palm side
    at = _THUMB_REST + abduction[0]
    dt = np.array([np.sin(at), -np.cos(at), 0.0])
    bend = np.array([-0.55, 0.0, 0.85])
    bend -= (bend @ dt) * dt
    bend /= np.linalg.norm(bend)
    th = np.cumsum(flex[0])
    tseg = _THUMB_SEGMENTS[:, None] * (dt[None, :] * np.cos(th)[:, None] + bend[None, :] * np.sin(th)[:, None])
    pts[1] = _THUMB_CMC
    pts[2:5] = _THUMB_CMC + np.cumsum(tseg, axis=0)
    pts[N_KEYPOINTS:] = _AUX
    return pts


def rotation(angle: float, pitch: float, roll: float) -> np.ndarray:
    """3x3 rotation: roll about the hand's long axis, then pitch (wrist flexion), then in-plane
    rotation so that the fingers (local -y) point along the image angle `angle` (radians)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    g = angle + np.pi / 2
    cg, sg = np.cos(g), np.sin(g)
    ry = np.array([[cr, 0.0, sr], [0.0, 1.0, 0.0], [-sr, 0.0, cr]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    rz = np.array([[cg, -sg, 0.0], [sg, cg, 0.0], [0.0, 0.0, 1.0]])
    return rz @ rx @ ry


def sample_hand(rng: np.random.Generator, left: bool) -> dict:
    """A random hand pose: joint angles and orientation (the in-plane angle is set later).

    Returns a dict with 'local' (21 + N_AUX, 3) unit points (mirrored for a left hand),
    'pitch', 'roll' and 'deviation' (radians).
    """
    flex, abduction = sample_finger_pose(rng)
    local = hand_points(flex, abduction)
    if left:
        local[:, 0] = -local[:, 0]
    # palm or back towards the camera, rarely edge-on
    roll = float(rng.choice([0.0, np.pi]) + rng.normal(0.0, np.radians(35.0)))
    pitch = float(np.clip(rng.normal(0.0, np.radians(25.0)), -np.radians(WRIST_PITCH), np.radians(WRIST_PITCH)))
    deviation = float(rng.uniform(-1.0, 1.0) * np.radians(WRIST_DEVIATION))
    return {"local": local, "pitch": pitch, "roll": roll, "deviation": deviation}


def pose_hand(hand: dict, angle: float) -> np.ndarray:
    """(21 + N_AUX, 3) unit points rotated so that the hand points along `angle` + its deviation."""
    rot = rotation(angle + hand["deviation"], hand["pitch"], hand["roll"])
    return hand["local"] @ rot.T


def box_side(points: np.ndarray) -> float:
    """Longer side of the axis-aligned box of the 21 keypoints (x, y)."""
    xy = points[:N_KEYPOINTS, :2]
    return float((xy.max(axis=0) - xy.min(axis=0)).max())
