"""The RGB-D synthetic world: the synthetic scenes with a depth map per image and 3D ground truth.

Each person of a scene (`pifhands.synthetic.scene`) is given a 3D layout consistent with a pinhole
camera (`DepthWorldConfig.focal_px`, principal point at the image centre) and with its 2D ground
truth, which stays exactly what the RGB world draws:

- a person stands at the depth at which its drawn body height is a real height drawn from
  `body_height_mm`; depths follow the painter's order (someone drawn later is at least
  `min_gap_mm` nearer) unless that would make someone taller than `max_height_mm`, so overlaps in
  the depth map mostly agree with the image (where they do not, the depth map's own z-buffer is
  what the 3D ground truth and its occlusion flags follow);
- shoulders and hips turn in depth with the person's yaw; thighs and shanks keep their real
  length (the 2D world's proportions of the height), the part their drawing lacks going into
  depth (thighs forward, shanks back); a wrist lies at the depth that gives its hand a real length
  drawn from `hand_length_mm` (within the arm's reach of the shoulder), its elbow where both arm
  segments best keep their lengths; a hand's joints take the hand model's own local depth at
  its wrist's scale;
- every 3D joint is the back-projection of its 2D ground truth at that depth.

The depth map is a z-buffer over capsules around the 3D skeleton (a sphere at each joint, a capsule
along each bone, palm and head shapes), composited in the RGB image's painter's order (each person
with its hands, far to near, then the hands drawn in front of everyone; `painter_layers`), so that
what the image shows in front is what the depth map shows in front: where the 2D world's layout puts
a farther part over a nearer one, the depth map does too (a depth inversion no camera would see,
kept so that image and depth agree); radii: the keypoint models' `surface_offset_mm` times a
factor per body part (`radius_error`: uniform within +-, or exactly +- with `radius_mode`
'extreme'), over a tilted wall. Then the sensor: Gaussian noise of `noise_mm_at_1m` x (z / 1 m) ^
`noise_growth` (2 by default),
flying pixels (a mix of both sides) on a share of the depth edges, and holes (blobs and speckle,
exactly `hole_share` of the pixels), 0 in the written 16-bit PNG (mm); off by default, a real
camera's effects (`sensor`): quantisation growing with the square of the distance, no depth at
silhouette edges and on dark or glossy parts, a depth-to-colour misregistration.

Ground truth per annotation: `extra['keypoints_3d']` (K x [x, y, z] mm, camera frame) and
`extra['keypoints_3d_occluded']` (K x 0/1: the clean depth map does not show the joint's own
surface: a later layer covers its pixel, or something lies in front of its surface), written as `pifhands_extra` in the
COCO JSON.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from pifhands._util.atomic import write_bytes_atomic, write_text_atomic
from pifhands.annotations.sample import Sample, samples_to_coco
from pifhands.depth.camera import Intrinsics, back_project, write_intrinsics
from pifhands.depth.depth_io import encode_depth_png
from pifhands.skeletons import get_model
from pifhands.synthetic import body as sb
from pifhands.synthetic import hand as sh
from pifhands.synthetic.config import GENERATOR_VERSION, SceneConfig, get_preset
from pifhands.synthetic.parallel import render_map
from pifhands.synthetic.render import PART_BODY, PART_LEFT, owner_id
from pifhands.synthetic.scene import MODELS, Scene, generate_scene, overlap_stats, scene_to_sample

#: bumped whenever the depth maps or 3D ground truth for a config and seed change on purpose
DEPTH_VERSION = 1
#: the spawn key that separates the depth world's random stream from the RGB scene's
_DEPTH_STREAM = 3
RADIUS_MODES = ("uniform", "extreme")
#: a joint is occluded in the depth map when the clean depth at its pixel lies this far in front of its surface
OCCLUSION_MARGIN_MM = 10.0
#: palm shapes: the helper points of `synthetic.hand` (wrist corners 21, 22; knuckle edges 23, 24) and MCPs
_PALM_CAPSULES = ((5, 9), (9, 13), (13, 17), (21, 22), (0, 21), (0, 22), (21, 23), (22, 24), (23, 5), (24, 17))
_PALM_RADIUS_MM = 10.0
HEAD_RADIUS = 0.42  # of the neck to head-top length


@dataclass(frozen=True)
class DepthWorldConfig:
    """The camera, the 3D layout and the depth sensor of the RGB-D world (see the module doc)."""

    focal_px: float = 600.0
    body_height_mm: tuple[float, float] = (1550.0, 1900.0)
    max_height_mm: float = 1950.0
    hand_length_mm: tuple[float, float] = (165.0, 205.0)
    min_gap_mm: float = 300.0
    radius_error: float = 0.2
    radius_mode: str = "uniform"
    noise_mm_at_1m: float = 1.0
    noise_growth: float = 2.0
    hole_share: float = 0.05
    hole_blob_px: float = 3.0
    flying_share: float = 0.5
    edge_jump_mm: float = 50.0
    wall_gap_mm: tuple[float, float] = (500.0, 3000.0)
    max_range_mm: float = 15000.0
    quant_mm_at_1m: float = 0.0
    edge_dropout_px: int = 0
    dark_share: float = 0.0
    dark_dropout: float = 0.6
    misregistration_px: float = 0.0

    def __post_init__(self) -> None:
        if self.radius_mode not in RADIUS_MODES:
            raise ValueError(f"DepthWorldConfig.radius_mode must be one of {RADIUS_MODES}, got {self.radius_mode!r}")
        for name in ("hole_share", "flying_share", "dark_share", "dark_dropout"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DepthWorldConfig.{name} must lie in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.radius_error < 1.0:
            raise ValueError(f"DepthWorldConfig.radius_error must lie in [0, 1), got {self.radius_error}")
        if self.focal_px <= 0 or self.noise_mm_at_1m < 0 or self.min_gap_mm < 0:
            raise ValueError("DepthWorldConfig: focal_px must be > 0, noise and gap >= 0")
        if self.quant_mm_at_1m < 0 or self.edge_dropout_px < 0 or self.misregistration_px < 0:
            raise ValueError("DepthWorldConfig: quant_mm_at_1m, edge_dropout_px and misregistration_px must be >= 0")

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()}


@dataclass
class RGBDScene:
    """A scene with its depth: `depth_mm` as the sensor gives it (NaN: no reading), `clean_mm` the
    exact z-buffer, `owner` the part id at each pixel (as `Scene.owner`; 0 the wall), and per person
    (drawing order) `points_3d` (58, 3) mm (body in MPII order, left hand, right hand),
    `occluded_3d` (58,) bool and `radii_mm` (58,) the radius drawn at each joint."""

    scene: Scene
    intrinsics: Intrinsics
    depth_mm: np.ndarray
    clean_mm: np.ndarray
    owner: np.ndarray
    points_3d: list[np.ndarray]
    occluded_3d: list[np.ndarray]
    radii_mm: list[np.ndarray]


def camera_for(scene_config: SceneConfig, config: DepthWorldConfig) -> Intrinsics:
    """The world's pinhole camera: focal `focal_px`, principal point at the image centre, 1 mm depth units."""
    return Intrinsics(fx=config.focal_px, fy=config.focal_px, cx=(scene_config.width - 1) / 2.0,
                      cy=(scene_config.height - 1) / 2.0)


# ---- 3D layout ---------------------------------------------------------------------------------
def _names58() -> list[str]:
    body = list(get_model("body-mpii").keypoints)
    hand = list(get_model("hand").keypoints)
    return body + [f"left_{n}" for n in hand] + [f"right_{n}" for n in hand]


def _person_depths(figs: Sequence[sb.Figure], rng: np.random.Generator, config: DepthWorldConfig) -> np.ndarray:
    heights = rng.uniform(*config.body_height_mm, len(figs))
    drawn = np.array([f.height for f in figs])
    z = config.focal_px * heights / drawn
    tallest = config.focal_px * config.max_height_mm / drawn
    for p in range(len(figs) - 2, -1, -1):  # drawn earlier = farther, unless that makes a giant
        z[p] = min(max(z[p], z[p + 1] + config.min_gap_mm), max(z[p], tallest[p]))
    return z


def _segment_dz(a_px: np.ndarray, b_px: np.ndarray, length_mm: float, mm_per_px: float) -> float:
    """The depth a segment needs beyond its drawn length to keep its real length."""
    drawn = float(np.hypot(*(b_px - a_px))) * mm_per_px
    return float(np.sqrt(max(length_mm ** 2 - drawn ** 2, 0.0)))


def _ray_point(xy: np.ndarray, z: np.ndarray | float, f: float, c: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64)
    return np.stack([(xy[0] - c[0]) * z / f, (xy[1] - c[1]) * z / f, z], axis=-1)


def person_depths(fig: sb.Figure, z_person: float, rng: np.random.Generator, config: DepthWorldConfig,
                  centre: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Depths (mm) of a figure's 16 body joints and of its two hands' 21 + N_AUX points each.

    A wrist lies at the depth that gives its hand a real length drawn from `hand_length_mm`,
    within the arm's reach of its shoulder; the elbow at the depth that best keeps both arm segments'
    lengths.
    """
    n = sb._names()
    f = config.focal_px
    height_mm = fig.height * z_person / f
    mm_px = z_person / f
    face = 1.0 if fig.facing > 0 else -1.0
    z = np.full(16, z_person)
    turn = np.sin(fig.yaw)
    for side, sign in (("right", 1.0), ("left", -1.0)):
        z[n[f"{side}_shoulder"]] = z_person + sign * turn * sb.SHOULDER_HALF * height_mm
        z[n[f"{side}_hip"]] = z_person + sign * turn * sb.HIP_HALF * height_mm
        hip, knee, ankle = (fig.body[n[f"{side}_{j}"]] for j in ("hip", "knee", "ankle"))
        z[n[f"{side}_knee"]] = z[n[f"{side}_hip"]] - face * _segment_dz(hip, knee, sb.THIGH * height_mm, mm_px)
        z[n[f"{side}_ankle"]] = z[n[f"{side}_knee"]] + face * _segment_dz(knee, ankle, sb.SHANK * height_mm, mm_px)
    hand_mm = rng.uniform(*config.hand_length_mm, 2)
    l1, l2 = sb.UPPER_ARM * height_mm, sb.FOREARM * height_mm
    candidates = np.linspace(-1.0, 1.0, 201) * (l1 + l2)
    for arm, side in enumerate(("left", "right")):
        s_xy, e_xy, w_xy = (fig.body[n[f"{side}_{j}"]] for j in ("shoulder", "elbow", "wrist"))
        shoulder = _ray_point(s_xy, z[n[f"{side}_shoulder"]], f, centre)
        zw = f * hand_mm[arm] / max(float(fig.hand_length[arm]), 1e-6)
        reach = 0.95 * (l1 + l2)
        lateral = np.hypot(*(_ray_point(w_xy, zw, f, centre)[:2] - shoulder[:2]))
        room = np.sqrt(max(reach ** 2 - lateral ** 2, 0.0))
        zw = float(np.clip(zw, shoulder[2] - room, shoulder[2] + room))
        wrist = _ray_point(w_xy, zw, f, centre)
        elbows = _ray_point(e_xy, np.maximum(shoulder[2] + candidates, 1.0), f, centre)
        cost = ((np.linalg.norm(elbows - shoulder, axis=1) - l1) ** 2
                + (np.linalg.norm(elbows - wrist, axis=1) - l2) ** 2)
        z[n[f"{side}_elbow"]] = elbows[int(cost.argmin()), 2]
        z[n[f"{side}_wrist"]] = zw
    hands = np.zeros((2, sh.N_KEYPOINTS + sh.N_AUX))
    for arm, side in enumerate(("left", "right")):
        zw = z[n[f"{side}_wrist"]]
        local = fig.hands[arm, :, 2]  # px, + towards the camera
        hands[arm] = zw - (local - local[0]) * zw / f
    return z, hands


def _radius_factors(rng: np.random.Generator, config: DepthWorldConfig) -> np.ndarray:
    """One radius factor per part (body, left hand, right hand)."""
    if config.radius_mode == "extreme":
        return 1.0 + config.radius_error * rng.choice([-1.0, 1.0], 3)
    return 1.0 + config.radius_error * rng.uniform(-1.0, 1.0, 3)


def _joint_radii(factors: np.ndarray) -> np.ndarray:
    """(58,) radius (mm) of each joint's sphere, by name from the keypoint models' surface offsets."""
    body, hand = get_model("body-mpii"), get_model("hand")
    return np.concatenate([np.asarray(body.surface_offset_mm) * factors[0],
                           np.asarray(hand.surface_offset_mm) * factors[1],
                           np.asarray(hand.surface_offset_mm) * factors[2]])


def _capsules(points: np.ndarray, aux: np.ndarray, radii: np.ndarray, factors: np.ndarray,
              person: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Capsules (A (C, 3), B (C, 3), radius (C,), owner id (C,)) of one person: spheres at the joints,
    capsules along the bones, palm and head."""
    body = get_model("body-mpii")
    a_list, b_list, r_list, o_list = [], [], [], []

    def add(a: np.ndarray, b: np.ndarray, r: np.ndarray, oid: int) -> None:
        a_list.append(a), b_list.append(b)
        r_list.append(np.broadcast_to(r, len(a))), o_list.append(np.full(len(a), oid))

    bb = np.asarray(body.bones)
    body_oid = owner_id(person, PART_BODY)
    add(points[:16], points[:16], radii[:16], body_oid)
    add(points[bb[:, 0]], points[bb[:, 1]], np.minimum(radii[bb[:, 0]], radii[bb[:, 1]]), body_oid)
    n = sb._names()
    un, ht = points[n["upper_neck"]], points[n["head_top"]]
    add((0.5 * (un + ht))[None], (0.5 * (un + ht))[None],
        np.array([HEAD_RADIUS * np.linalg.norm(ht - un)]), body_oid)
    for k in range(2):
        sl = slice(16 + 21 * k, 37 + 21 * k)
        for c, part in zip(hand_capsules(points[sl], aux[k], radii[sl], _PALM_RADIUS_MM * factors[1 + k]),
                           (a_list, b_list, r_list)):
            part.append(c)
        o_list.append(np.full(len(a_list[-1]), owner_id(person, PART_LEFT + k)))
    return (np.concatenate(a_list), np.concatenate(b_list), np.concatenate(r_list).astype(np.float64),
            np.concatenate(o_list))


def hand_capsules(points: np.ndarray, aux: np.ndarray, radii: np.ndarray, palm_radius_mm: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Capsules (A (C, 3), B (C, 3), radius (C,)) of one hand: a sphere at each of its 21 joints (`radii`),
    a capsule along each bone of the `hand` model (the smaller radius of its two ends) and the palm's
    capsules through the `N_AUX` helper points `aux` (4, 3) of `synthetic.hand`."""
    hb = np.asarray(get_model("hand").bones)
    palm = np.asarray(_PALM_CAPSULES)
    allp = np.concatenate([points, aux])
    a = np.concatenate([points, points[hb[:, 0]], allp[palm[:, 0]]])
    b = np.concatenate([points, points[hb[:, 1]], allp[palm[:, 1]]])
    r = np.concatenate([radii, np.minimum(radii[hb[:, 0]], radii[hb[:, 1]]), np.full(len(palm), palm_radius_mm)])
    return a, b, r.astype(np.float64)


# ---- rendering ---------------------------------------------------------------------------------
def capsule_depth(rays: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Depth z (mm) at which each ray (P, 3), of z component 1, first meets the capsule a-b of radius r
    (inf where it misses): the nearer of the two end spheres and the cylinder between them."""
    best = np.full(len(rays), np.inf)
    dd = np.einsum("ij,ij->i", rays, rays)
    for c in (a, b):
        dc = rays @ c
        disc = dc * dc - dd * (c @ c - r * r)
        hit = disc >= 0
        t = (dc - np.sqrt(np.where(hit, disc, 0.0))) / dd
        best = np.where(hit & (t > 0), np.minimum(best, t), best)
    axis = b - a
    length = float(np.linalg.norm(axis))
    if length > 1e-9:
        w = axis / length
        d_perp = rays - np.outer(rays @ w, w)
        a_perp = a - (a @ w) * w
        qa = np.einsum("ij,ij->i", d_perp, d_perp)
        qb = d_perp @ a_perp
        qc = a_perp @ a_perp - r * r
        disc = qb * qb - qa * qc
        hit = (disc >= 0) & (qa > 1e-12)
        t = (qb - np.sqrt(np.where(hit, disc, 0.0))) / np.where(qa > 1e-12, qa, 1.0)
        s = (t[:, None] * rays - a) @ w
        hit &= (t > 0) & (s >= 0) & (s <= length)
        best = np.where(hit, np.minimum(best, t), best)
    return best


def render_capsules(a: np.ndarray, b: np.ndarray, radius: np.ndarray, owner: np.ndarray, intr: Intrinsics,
                    width: int, height: int, background: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Z-buffer (H, W) mm and owner ids over `background` (H, W) mm: each capsule over its projected box."""
    depth = background.copy()
    own = np.zeros((height, width), np.uint16)
    for i in range(len(a)):
        za, zb = a[i, 2], b[i, 2]
        zmin = min(za, zb) - radius[i]
        if zmin <= 1.0:
            continue
        ends = np.array([a[i], b[i]])
        uv = np.stack([intr.fx * ends[:, 0] / ends[:, 2] + intr.cx, intr.fy * ends[:, 1] / ends[:, 2] + intr.cy], 1)
        pad = radius[i] * max(intr.fx, intr.fy) / zmin + 2.0
        x0, y0 = np.floor(uv.min(axis=0) - pad).astype(int)
        x1, y1 = np.ceil(uv.max(axis=0) + pad).astype(int)
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width - 1), min(y1, height - 1)
        if x1 < x0 or y1 < y0:
            continue
        ys, xs = np.mgrid[y0:y1 + 1, x0:x1 + 1]
        rays = np.stack([(xs.ravel() - intr.cx) / intr.fx, (ys.ravel() - intr.cy) / intr.fy,
                         np.ones(xs.size)], axis=1)
        t = capsule_depth(rays, a[i], b[i], float(radius[i])).reshape(xs.shape)
        patch = depth[y0:y1 + 1, x0:x1 + 1]
        nearer = t < patch
        patch[nearer] = t[nearer]
        own[y0:y1 + 1, x0:x1 + 1][nearer] = owner[i]
    return depth, own


def wall(rng: np.random.Generator, intr: Intrinsics, width: int, height: int, z0: float) -> np.ndarray:
    """A tilted plane through depth z0 on the optical axis (mm per pixel)."""
    nx, ny = rng.uniform(-0.3, 0.3, 2)
    xs = (np.arange(width) - intr.cx) / intr.fx
    ys = (np.arange(height) - intr.cy) / intr.fy
    denom = 1.0 + nx * xs[None, :] + ny * ys[:, None]
    return z0 / np.maximum(denom, 0.2)


def sensor(clean: np.ndarray, rng: np.random.Generator, config: DepthWorldConfig,
           owner: np.ndarray | None = None) -> np.ndarray:
    """The depth a sensor reports: noise growing with distance, flying pixels at edges, holes (NaN); with
    the realistic effects on (off by default): quantisation in steps of `quant_mm_at_1m` x (z / 1 m)^2 (a
    stereo or structured-light camera's disparity step), no reading within `edge_dropout_px` of a depth
    edge (silhouettes), dark or glossy parts (each part of `owner` with probability `dark_share`) losing
    `dark_dropout` of their pixels, and the whole map shifted against the colour image by 1 to
    `misregistration_px` px in a random direction (a depth-to-colour misregistration)."""
    z = clean + rng.normal(0.0, 1.0, clean.shape) * config.noise_mm_at_1m * (clean / 1000.0) ** config.noise_growth
    edge_any = None
    if config.flying_share > 0 or config.edge_dropout_px > 0:
        pad = np.pad(clean, 1, mode="edge")
        neigh = np.stack([pad[:-2, 1:-1], pad[2:, 1:-1], pad[1:-1, :-2], pad[1:-1, 2:]])
        diff = neigh - clean[None]
        pick = np.abs(diff).argmax(axis=0)
        jump = np.take_along_axis(diff, pick[None], axis=0)[0]
        edge_any = np.abs(jump) > config.edge_jump_mm
    if config.flying_share > 0:
        edge = edge_any & (rng.random(clean.shape) < config.flying_share)
        z = np.where(edge, clean + rng.uniform(0.2, 0.8, clean.shape) * jump, z)
    if config.hole_share > 0:
        field = rng.random(clean.shape).astype(np.float32)
        if config.hole_blob_px > 0:
            blob = cv2.GaussianBlur(rng.standard_normal(clean.shape).astype(np.float32), (0, 0), config.hole_blob_px)
            field = 0.5 * field / field.std() + blob / max(float(blob.std()), 1e-9)
        cut = np.quantile(field, 1.0 - config.hole_share)
        z = np.where(field > cut, np.nan, z)
    if config.quant_mm_at_1m > 0:
        step = config.quant_mm_at_1m * (np.maximum(clean, 1.0) / 1000.0) ** 2
        z = np.round(z / step) * step
    if config.edge_dropout_px > 0:
        size = 2 * int(config.edge_dropout_px) + 1
        near_edge = cv2.dilate(edge_any.astype(np.uint8), np.ones((size, size), np.uint8)) > 0
        z = np.where(near_edge, np.nan, z)
    if config.dark_share > 0 and owner is not None:
        parts = np.unique(owner[owner > 0])
        dark = parts[rng.random(len(parts)) < config.dark_share]
        lost = np.isin(owner, dark) & (rng.random(clean.shape) < config.dark_dropout)
        z = np.where(lost, np.nan, z)
    if config.misregistration_px > 0:
        r = rng.uniform(1.0, max(config.misregistration_px, 1.0))
        angle = rng.uniform(0.0, 2.0 * np.pi)
        dx, dy = int(round(r * np.cos(angle))), int(round(r * np.sin(angle)))
        shifted = np.full_like(z, np.nan)
        h, w = z.shape
        shifted[max(dy, 0):h + min(dy, 0), max(dx, 0):w + min(dx, 0)] = \
            z[max(-dy, 0):h + min(-dy, 0), max(-dx, 0):w + min(-dx, 0)]
        z = shifted
    z[(z <= 0) | (z > config.max_range_mm)] = np.nan
    return z


def _depth_rng(seed: Any) -> np.random.Generator:
    seq = seed if isinstance(seed, (list, tuple)) else [seed]
    return np.random.default_rng(np.random.SeedSequence([int(s) for s in seq] + [_DEPTH_STREAM]))


def rgbd_from_scene(scene: Scene, config: DepthWorldConfig = DepthWorldConfig()) -> RGBDScene:
    """The depth map and 3D ground truth of a rendered scene (deterministic for its seed and `config`)."""
    if scene.figures is None:
        raise ValueError("the scene carries no figures: render it with generate_scene")
    rng = _depth_rng(scene.seed)
    cfg = scene.config
    intr = camera_for(cfg, config)
    figs = scene.figures
    people = scene.people
    z_people = _person_depths(figs, rng, config) if figs else np.zeros(0)
    points, radii, caps = [], [], []
    for p, (fig, person) in enumerate(zip(figs, people)):
        z_body, z_hands = person_depths(fig, float(z_people[p]), rng, config, np.array([intr.cx, intr.cy]))
        factors = _radius_factors(rng, config)
        xy = np.concatenate([person.body[:, :2], person.left_hand[:, :2], person.right_hand[:, :2]])
        zz = np.concatenate([z_body, z_hands[0, :21], z_hands[1, :21]])
        zz[16], zz[37] = z_body[sb._names()["left_wrist"]], z_body[sb._names()["right_wrist"]]
        pts = back_project(xy, zz, intr)
        aux = np.stack([back_project(fig.hands[k, 21:, :2], z_hands[k, 21:], intr) for k in range(2)])
        r = _joint_radii(factors)
        points.append(pts)
        radii.append(r)
        caps.append(_capsules(pts, aux, r, factors, p))
    far = float(z_people.max()) if len(z_people) else 2000.0
    clean = wall(rng, intr, cfg.width, cfg.height, far + rng.uniform(*config.wall_gap_mm))
    own = np.zeros((cfg.height, cfg.width), np.uint16)
    layer_of = np.zeros(3 * len(figs) + 1, np.int64)  # owner id -> painter's layer (0 the wall)
    for rank, layer in enumerate(painter_layers(figs), start=1):
        sel = [np.isin(c[3], layer) for c in caps]
        a, b, r, o = (np.concatenate([c[i][m] for c, m in zip(caps, sel)]) for i in range(4))
        depth_l, own_l = render_capsules(a, b, r, o, intr, cfg.width, cfg.height, np.full_like(clean, np.inf))
        hit = np.isfinite(depth_l)
        clean[hit], own[hit] = depth_l[hit], own_l[hit]
        layer_of[list(layer)] = rank
    depth = sensor(clean, rng, config, own)
    occluded = []
    for p, (pts, r) in enumerate(zip(points, radii)):
        uv = np.stack([intr.fx * pts[:, 0] / pts[:, 2] + intr.cx, intr.fy * pts[:, 1] / pts[:, 2] + intr.cy], 1)
        inside = (uv[:, 0] >= 0) & (uv[:, 0] <= cfg.width - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= cfg.height - 1)
        xi = np.clip(np.round(uv[:, 0]), 0, cfg.width - 1).astype(int)
        yi = np.clip(np.round(uv[:, 1]), 0, cfg.height - 1).astype(int)
        wrist_r = np.maximum(r[[10, 15]], r[[37, 16]])  # the body's and the hand's wrist sphere
        rr = r.copy()
        rr[[10, 15]] = rr[[37, 16]] = wrist_r
        part = np.concatenate([np.full(16, owner_id(p, PART_BODY)), np.full(21, owner_id(p, PART_LEFT)),
                               np.full(21, owner_id(p, PART_LEFT + 1))])
        later = layer_of[own[yi, xi]] > layer_of[part]
        occluded.append(inside & ((clean[yi, xi] < pts[:, 2] - rr - OCCLUSION_MARGIN_MM) | later))
    return RGBDScene(scene=scene, intrinsics=intr, depth_mm=depth, clean_mm=clean, owner=own, points_3d=points,
                     occluded_3d=occluded, radii_mm=radii)


def painter_layers(figs: Sequence[sb.Figure]) -> list[tuple[int, ...]]:
    """The owner ids of each layer in the RGB image's drawing order: every person with its hands, far to
    near, then the hands drawn in front of everyone (`Figure.hands_front`)."""
    layers = []
    for p, fig in enumerate(figs):
        ids = [owner_id(p, PART_BODY)]
        if not fig.hands_front:
            ids += [owner_id(p, PART_LEFT), owner_id(p, PART_LEFT + 1)]
        layers.append(tuple(ids))
    for p, fig in enumerate(figs):
        if fig.hands_front:
            layers.extend((owner_id(p, PART_LEFT + side),) for side in fig.hand_order)
    return layers


def generate_rgbd_scene(scene_config: SceneConfig, seed: int | Sequence[int],
                        config: DepthWorldConfig = DepthWorldConfig()) -> RGBDScene:
    """Render one scene (`generate_scene`) and its depth; deterministic for (configs, seed)."""
    return rgbd_from_scene(generate_scene(scene_config, seed), config)


def rgbd_to_sample(rgbd: RGBDScene, model: str, image_id: int, file_name: str) -> Sample:
    """The scene's ground truth in one keypoint model, with `keypoints_3d` and `keypoints_3d_occluded` in each
    annotation's `extra`."""
    sample = scene_to_sample(rgbd.scene, model, image_id=image_id, file_name=file_name)
    km = get_model(model)
    names = {n: i for i, n in enumerate(_names58())}
    hand_names = set(get_model("hand").keypoints)
    for ann in sample.annotations:
        p = ann.extra["person"]
        if "side" in ann.extra and all(k in hand_names for k in km.keypoints):
            idx = [names[f"{ann.extra['side']}_{k}"] for k in km.keypoints]
        else:
            idx = [names[k] for k in km.keypoints]
        ann.extra["keypoints_3d"] = np.round(rgbd.points_3d[p][idx], 3).tolist()
        ann.extra["keypoints_3d_occluded"] = rgbd.occluded_3d[p][idx].astype(int).tolist()
    sample.extra["intrinsics"] = rgbd.intrinsics.to_dict()
    return sample


# ---- writing -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Task:
    scene_config: SceneConfig
    depth_config: DepthWorldConfig
    base_seed: int
    index: int
    out_dir: str


def _render(task: _Task) -> tuple[dict[str, Sample], list]:
    from pifhands.synthetic.writer import encode_jpeg

    rgbd = generate_rgbd_scene(task.scene_config, (task.base_seed, task.index), task.depth_config)
    out, name = Path(task.out_dir), f"{task.index:06d}.jpg"
    write_bytes_atomic(out / "images" / name, encode_jpeg(rgbd.scene.image, task.scene_config.jpeg_quality))
    write_bytes_atomic(out / "depth" / f"{task.index:06d}.png", encode_depth_png(rgbd.depth_mm))
    samples = {m: rgbd_to_sample(rgbd, m, image_id=task.index + 1, file_name=name) for m in MODELS}
    return samples, rgbd.scene.people


def write_rgbd(out_dir: str | Path, n_images: int, seed: int | None = None, preset: str | SceneConfig = "bench",
               split: str = "val", config: DepthWorldConfig = DepthWorldConfig(), *, progress: bool = False,
               workers: int | None = None) -> dict[str, Any]:
    """Write an RGB-D set: images/%06d.jpg, depth/%06d.png (16-bit, mm), intrinsics.json,
    annotations/{hand,hand-body-nzl,body-mpii}.json (with the 3D ground truth) and scene_info.json (last)."""
    from pifhands.synthetic.writer import INFO_FILE, preset_name

    cfg = get_preset(preset)
    base = cfg.split_seed(split) if seed is None else int(seed)
    out = Path(out_dir)
    for sub in ("images", "depth", "annotations"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    (out / INFO_FILE).unlink(missing_ok=True)
    tasks = [_Task(cfg, config, base, i, str(out)) for i in range(n_images)]
    results = list(render_map(_render, tasks, workers, progress=progress, desc="synth rgbd"))
    write_intrinsics(out / "intrinsics.json", camera_for(cfg, config))
    counts = {}
    for m in MODELS:
        data = samples_to_coco([r[0][m] for r in results], m)
        write_text_atomic(out / "annotations" / f"{m}.json", json.dumps(data, separators=(",", ":")))
        counts[m] = len(data["annotations"])
    info = {"generator_version": GENERATOR_VERSION, "depth_version": DEPTH_VERSION, "layout": "coco",
            "preset": preset_name(preset, cfg), "config": cfg.to_dict(), "depth_config": config.to_dict(),
            "split": split, "seed": base, "images": n_images, "instances": counts,
            "stats": overlap_stats(r[1] for r in results)}
    write_text_atomic(out / INFO_FILE, json.dumps(info, indent=1, sort_keys=True))
    return info


__all__ = ["DepthWorldConfig", "RGBDScene", "camera_for", "generate_rgbd_scene", "rgbd_from_scene", "rgbd_to_sample",
           "write_rgbd", "capsule_depth", "render_capsules", "hand_capsules", "sensor", "wall", "DEPTH_VERSION"]
_ = replace  # dataclasses.replace: the documented way to change a DepthWorldConfig
