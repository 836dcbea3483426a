"""A synthetic RGB-D hand of known finger widths: the synthetic world's kinematic hand held open with
its fingers spread (how one shows a hand to be measured), capsules around its skeleton with a chosen
ring-finger width, rendered to a depth map through a pinhole camera from many viewpoints, with the
RGB-D world's sensor (depth noise growing with distance, holes, flying pixels at edges).

The truth is exact: the ring finger's proximal phalanx (`ring1` to `ring2`) is a cylinder of
diameter `ring_width_mm` (both joint spheres and the capsule between them have that radius x 2).
The other fingers' widths are fixed ratios of it, the hand's length about `length_per_width` times
it. The hand's pose: fingers nearly straight, spread apart (abduction drawn near the joint limits),
the thumb anywhere in its range, the knuckles `knuckle_gap` finger widths apart (`widen_palm`); the view: palm or back
towards the camera, turned about the hand's long axis by up to `max_roll_deg`, tilted by up to `max_pitch_deg`, any
in-plane angle, the ring's place at a depth in `distance_mm` near the image centre, a tilted wall behind.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from pifhands.annotations.prediction import CAMERA_MM
from pifhands.depth.camera import Intrinsics, project
from pifhands.skeletons.anatomy import LEFT_MIRROR, VIEWER_Z_TO_CAMERA, hand_order, handedness
from pifhands.skeletons import get_model
from pifhands.skeletons.builtin import FINGERS
from pifhands.synthetic import hand as sh
from pifhands.synthetic.depth import DepthWorldConfig, hand_capsules, render_capsules, sensor, wall

#: finger widths (MCP and PIP joints) relative to the ring finger's, thumb to little
FINGER_WIDTH_RATIOS = (1.15, 0.97, 1.04, 1.0, 0.88)
#: DIP joint and fingertip radii relative to the finger's base
DISTAL_RATIOS = (0.9, 0.8)


@dataclass(frozen=True)
class RingHandConfig:
    """The synthetic hand, its camera and its sensor (module doc)."""

    ring_width_mm: float = 18.0
    length_per_width: float = 10.0
    length_jitter: float = 0.05
    width: int = 640
    height: int = 480
    focal_px: float = 600.0
    distance_mm: tuple[float, float] = (400.0, 600.0)
    offset_px: float = 80.0
    noise_mm_at_50cm: float = 1.5
    hole_share: float = 0.05
    flying_share: float = 0.5
    wall_gap_mm: tuple[float, float] = (300.0, 1000.0)
    max_roll_deg: float = 60.0
    max_pitch_deg: float = 30.0
    spread: tuple[float, float] = (0.6, 1.0)
    knuckle_gap: float = 1.1
    left: bool = False

    def depth_world(self) -> DepthWorldConfig:
        """The RGB-D world's sensor with this noise: sigma = noise_mm_at_1m (z / 1 m)^2, so 4x the 50 cm sigma."""
        return DepthWorldConfig(focal_px=self.focal_px, noise_mm_at_1m=4.0 * self.noise_mm_at_50cm, noise_growth=2.0,
                                hole_share=self.hole_share, flying_share=self.flying_share)

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass
class RingHandFrame:
    """One rendered frame: `depth_mm` as the sensor gives it (NaN: no reading), `clean_mm` the exact
    z-buffer, the 21 joints in 3D (camera frame, mm) and in pixels, the intrinsics and the true width."""

    depth_mm: np.ndarray
    clean_mm: np.ndarray
    intrinsics: Intrinsics
    joints_3d: np.ndarray
    joints_2d: np.ndarray
    ring_width_mm: float
    hand_length_mm: float


def spread_pose(rng: np.random.Generator, spread: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles of an open hand with spread fingers: flexion (5, 3), abduction (5,) radians."""
    flex = np.zeros((5, 3))
    flex[1:, 0] = np.radians(rng.uniform(-5.0, 12.0, 4))
    flex[1:, 1] = np.radians(rng.uniform(0.0, 15.0, 4))
    flex[1:, 2] = 0.7 * flex[1:, 1]
    lo, hi = np.radians(sh.THUMB_FLEX_LIMITS).T
    flex[0] = rng.uniform(lo, hi)
    limits = np.radians(sh.FINGER_ABDUCTION_LIMITS)
    amount = rng.uniform(*spread, 4)
    abduction = np.zeros(5)
    abduction[0] = rng.uniform(*np.radians(sh.THUMB_ABDUCTION_LIMITS))
    # index and middle towards the thumb, ring and little away from it: the ring finger stands free
    abduction[1:] = amount * limits * np.array([1.0, 0.4, -1.0, -1.0])
    return flex, abduction


def widen_palm(local: np.ndarray, gap: float) -> np.ndarray:
    """Unit-length local points with the four fingers' chains moved sideways so that neighbouring
    knuckles (MCP joints) lie `gap` x their mean width apart (the world's 2D hand has narrow knuckles
    for fingers this wide; a real hand's knuckle spacing is about one finger width). The ring
    finger stays; the palm's knuckle-edge helper points follow the index and little fingers."""
    out = local.copy()
    hand = hand_order()
    fingers = FINGERS[1:]  # index, middle, ring, little
    mcp = list(hand.finger_joint("mcp")[1:])
    widths = np.asarray(FINGER_WIDTH_RATIOS[1:]) / 10.0  # finger width / hand length at length_per_width 10
    target = np.zeros(4)  # MCP x of index, middle, ring, little; ring (2) kept where the model has it
    target[2] = local[hand.joint("ring1"), 0]
    # + towards the index side (x is mirrored on a left hand)
    sign = np.sign(local[hand.joint("index1"), 0] - local[hand.joint("little1"), 0])
    for f in (1, 0):
        target[f] = target[f + 1] + sign * gap * 0.5 * (widths[f] + widths[f + 1])
    target[3] = target[2] - sign * gap * 0.5 * (widths[2] + widths[3])
    shift = target - local[mcp, 0]
    for f, finger in enumerate(fingers):
        out[list(hand.finger(finger)), 0] += shift[f]
    out[sh.N_KEYPOINTS + 2, 0] += shift[0]
    out[sh.N_KEYPOINTS + 3, 0] += shift[3]
    return out


def joint_radii(ring_width_mm: float) -> np.ndarray:
    """(21,) sphere radius (mm) of each joint: fingers by `FINGER_WIDTH_RATIOS`, the wrist from the model."""
    hand = hand_order()
    r = np.empty(len(hand.joints))
    r[hand.wrist] = get_model("hand").surface_offset_mm[hand.wrist] * ring_width_mm / 18.0
    for finger, ratio in zip(FINGERS, FINGER_WIDTH_RATIOS):
        base = 0.5 * ring_width_mm * ratio
        r[list(hand.finger(finger))] = [base, base, base * DISTAL_RATIOS[0], base * DISTAL_RATIOS[1]]
    return r


def render_frame(config: RingHandConfig, rng: np.random.Generator) -> RingHandFrame:
    """One frame of the hand from a random viewpoint (module doc)."""
    flex, abduction = spread_pose(rng, config.spread)
    local = widen_palm(sh.hand_points(flex, abduction), config.knuckle_gap)
    roll = float(rng.choice([0.0, np.pi]) + np.radians(rng.uniform(-config.max_roll_deg, config.max_roll_deg)))
    pitch = float(np.radians(rng.uniform(-config.max_pitch_deg, config.max_pitch_deg)))
    angle = float(rng.uniform(-np.pi, np.pi))
    posed = local @ sh.rotation(angle, pitch, roll).T * VIEWER_Z_TO_CAMERA
    if config.left:
        posed = posed * LEFT_MIRROR
    length = config.length_per_width * config.ring_width_mm * (1.0 + rng.uniform(-1.0, 1.0) * config.length_jitter)
    pts = posed * length
    hand = hand_order()
    ring = 0.5 * (pts[hand.joint("ring1")] + pts[hand.joint("ring2")])
    z = rng.uniform(*config.distance_mm)
    offset = rng.uniform(-config.offset_px, config.offset_px, 2)
    target = np.array([offset[0] * z / config.focal_px, offset[1] * z / config.focal_px, z])
    pts = pts - ring + target
    intr = Intrinsics(fx=config.focal_px, fy=config.focal_px, cx=(config.width - 1) / 2.0, cy=(config.height - 1) / 2.0)
    a, b, r = hand_capsules(pts[:21], pts[21:], joint_radii(config.ring_width_mm),
                            10.0 * length / 185.0)
    back = wall(rng, intr, config.width, config.height, float(pts[:, 2].max()) + rng.uniform(*config.wall_gap_mm))
    clean, _ = render_capsules(a, b, r, np.ones(len(a), np.uint16), intr, config.width, config.height, back)
    depth = sensor(clean, rng, config.depth_world())
    return RingHandFrame(depth_mm=depth, clean_mm=clean, intrinsics=intr, joints_3d=pts[:21],
                         joints_2d=project(pts[:21], intr), ring_width_mm=config.ring_width_mm,
                         hand_length_mm=float(length))


def render_frames(config: RingHandConfig, n: int, seed: int) -> list[RingHandFrame]:
    """`n` frames of one hand (one seed: one hand size, a new pose and viewpoint per frame)."""
    rng = np.random.default_rng(seed)
    scale = 1.0 + rng.uniform(-1.0, 1.0) * config.length_jitter
    fixed = replace(config, length_per_width=config.length_per_width * scale, length_jitter=0.0)
    return [render_frame(fixed, rng) for _ in range(n)]


def hand_side_ok(frame: RingHandFrame, side: str) -> bool:
    """Whether the frame's joints have the handedness of `side` (`skeletons.anatomy.handedness`)."""
    return handedness(frame.joints_3d, hand_order()) == side


def frame_entry(frame: RingHandFrame, file_name: str, with_3d: bool = True) -> dict[str, Any]:
    """The frame's ground truth as a predictions entry of the `hand` model (2D keypoints, score 1,
    and the true 3D joints as `keypoints_3d` in the camera frame, mm, unless `with_3d` is off)."""
    kps = np.c_[frame.joints_2d, np.ones(len(frame.joints_2d))]
    entry: dict[str, Any] = {"file_name": file_name, "model": "hand", "score": 1.0,
                             "keypoints": np.round(kps, 3).reshape(-1).tolist()}
    if with_3d:
        entry["keypoints_3d"] = np.round(frame.joints_3d, 3).reshape(-1).tolist()
        entry["keypoints_3d_frame"] = CAMERA_MM
        entry["keypoints_3d_source"] = "ground truth"
    return entry


def write_frames(out_dir: str | Path, frames: list[RingHandFrame], with_3d: bool = True) -> dict[str, Path]:
    """A folder a user's capture would look like: images/NNNNNN.png (the depth drawn in grey: the world has
    no colour), depth/NNNNNN.png (16-bit mm), intrinsics.json, and the ground truth as predictions.json."""
    import cv2

    from pifhands._util.atomic import write_bytes_atomic, write_json_atomic
    from pifhands.depth.camera import write_intrinsics
    from pifhands.depth.depth_io import write_depth

    out = Path(out_dir)
    entries = []
    for i, frame in enumerate(frames):
        name = f"{i:06d}.png"
        d = frame.depth_mm
        near = np.nanmin(d) if np.isfinite(d).any() else 0.0
        grey = np.where(np.isfinite(d), 255 - np.clip((d - near) / 4.0, 0, 255), 0).astype(np.uint8)
        ok, buf = cv2.imencode(".png", grey)
        write_bytes_atomic(out / "images" / name, buf.tobytes())
        write_depth(out / "depth" / name, d)
        entries.append(frame_entry(frame, name, with_3d))
    write_intrinsics(out / "intrinsics.json", frames[0].intrinsics)
    write_json_atomic(out / "predictions.json", entries)
    return {"images": out / "images", "depth": out / "depth", "intrinsics": out / "intrinsics.json",
            "predictions": out / "predictions.json"}


def write_capture(out_dir: str | Path, config: "RingHandConfig", n_frames: int, seed: int = 0,
                  hand: str = "right") -> tuple[dict[str, Path], dict[str, Any]]:
    """A ring-size capture of `n_frames` rendered frames (`write_frames`) and its truth, `truth.json`: the
    ring-finger width, the ring sizes it gives, the hand, its length, the frames, the seed and the config.
    Returns the paths written and the truth."""
    from pifhands._util.atomic import write_json_atomic
    from pifhands.ringsize.sizes import sizes_for

    frames = render_frames(config, n_frames, seed)
    out = Path(out_dir)
    paths = write_frames(out, frames)
    truth = {"ring_width_mm": config.ring_width_mm, "sizes": sizes_for(config.ring_width_mm), "hand": hand,
             "hand_length_mm": frames[0].hand_length_mm, "frames": n_frames, "seed": seed,
             "config": config.to_dict()}
    paths["truth"] = write_json_atomic(out / "truth.json", truth)
    return paths, truth
