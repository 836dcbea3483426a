"""Articulated people for the synthetic world: proportions, poses, placement and arm IK.

All proportions are fractions of the body height `Hb`, which follows from the hand length
(`HAND_FRACTION` of the height). Image axes: x right, y down. A figure's `lateral` vector
points to the image's right; for a person facing the camera their right side is on the image's
left.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from pifhands.skeletons import get_model
from pifhands.synthetic import hand as sh
from pifhands.synthetic.config import SceneConfig, log_uniform

HAND_FRACTION = 0.108        # hand length / body height
NOMINAL_BOX_RATIO = 0.85     # typical hand keypoint box side / hand length
SHOULDER_HALF = 0.115
TORSO = 0.29                 # thorax to pelvis
HIP_HALF = 0.055
NECK = 0.045                 # thorax to upper neck
HEAD = 0.135                 # upper neck to head top
UPPER_ARM = 0.172
FOREARM = 0.157
THIGH = 0.245
SHANK = 0.245

#: models whose instances must stay connected inside the frame (see `frame_pieces`)
FRAME_MODELS = ("hand", "hand-body-nzl", "body-mpii")
#: a bone links its ends when the middle part t in [FRAME_TRIM, 1 - FRAME_TRIM] of its segment has
#: a point at least FRAME_MARGIN px inside the image (the encoder's CAF stencil covers that part)
FRAME_TRIM = 0.15
FRAME_MARGIN = 4.0
#: placements (place and pose anew) tried per person before the person is left out of the scene
MAX_PLACEMENTS = 40
#: wrists are solid: a wrist stays at least this many hand lengths (of the smaller person) away
#: from every other wrist of the scene; the targets of two-handed poses are WRIST_TARGET_GAP apart
WRIST_MIN_GAP = 0.25
WRIST_TARGET_GAP = 0.3

SKIN_TONES = np.array([
    (255, 224, 196), (241, 194, 160), (224, 172, 130), (198, 134, 96),
    (160, 102, 66), (120, 78, 50), (86, 56, 38)], dtype=np.float64)
HAIR_COLORS = np.array([(20, 16, 14), (60, 40, 25), (110, 75, 40), (170, 130, 80), (200, 180, 140),
                        (120, 120, 120), (80, 30, 20)], dtype=np.float64)


@lru_cache(maxsize=1)
def _names() -> dict[str, int]:
    return {n: i for i, n in enumerate(get_model("body-mpii").keypoints)}


@dataclass
class Figure:
    """One person's geometry and appearance, as planned before rendering (internal)."""

    framing: str                      # 'full' or 'upper'
    hand_size: float                  # nominal hand size (px)
    height: float                     # body height Hb (px)
    facing: int                       # +1 towards the camera, -1 back to it
    body: np.ndarray = field(default_factory=lambda: np.zeros((16, 2)))
    hands: np.ndarray = field(default_factory=lambda: np.zeros((2, sh.N_KEYPOINTS + sh.N_AUX, 3)))  # left, right
    hand_length: np.ndarray = field(default_factory=lambda: np.zeros(2))  # px, as drawn
    hands_front: bool = False
    hand_order: tuple[int, int] = (0, 1)
    arm_order: tuple[int, int] = (0, 1)
    skin: np.ndarray = field(default_factory=lambda: np.zeros(3))
    shirt: np.ndarray = field(default_factory=lambda: np.zeros(3))
    trousers: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hair: np.ndarray = field(default_factory=lambda: np.zeros(3))
    shoes: np.ndarray = field(default_factory=lambda: np.zeros(3))
    long_sleeves: bool = True
    yaw: float = 0.0
    lateral: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0]))
    up: np.ndarray = field(default_factory=lambda: np.array([0.0, -1.0]))


def _rot(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _hsv_color(rng: np.random.Generator, s: tuple[float, float], v: tuple[float, float]) -> np.ndarray:
    h = rng.uniform(0.0, 6.0)
    sat, val = rng.uniform(*s), rng.uniform(*v)
    i = int(h) % 6
    f = h - int(h)
    p, q, t = val * (1 - sat), val * (1 - f * sat), val * (1 - (1 - f) * sat)
    return 255.0 * np.array([(val, t, p), (q, val, p), (p, val, t), (p, q, val), (t, p, val), (val, p, q)][i])


def _appearance(rng: np.random.Generator, fig: Figure) -> None:
    k = rng.uniform(0, len(SKIN_TONES) - 1)
    i = int(k)
    base = SKIN_TONES[i] + (k - i) * (SKIN_TONES[min(i + 1, len(SKIN_TONES) - 1)] - SKIN_TONES[i])
    fig.skin = np.clip(base * rng.uniform(0.92, 1.08, 3), 0, 255)
    fig.shirt = _hsv_color(rng, (0.0, 0.9), (0.15, 0.95))
    fig.trousers = _hsv_color(rng, (0.0, 0.6), (0.1, 0.6))
    fig.hair = np.clip(HAIR_COLORS[rng.integers(len(HAIR_COLORS))] * rng.uniform(0.85, 1.15), 0, 255)
    fig.shoes = _hsv_color(rng, (0.0, 0.4), (0.05, 0.4))
    fig.long_sleeves = bool(rng.random() < 0.6)


def plan_figure(rng: np.random.Generator, cfg: SceneConfig, n_people: int) -> Figure:
    """Framing, size, facing and appearance of one person (no placement yet)."""
    upper = bool(rng.random() < cfg.upper_body_share)
    lo, hi = cfg.upper_size_range(n_people) if upper else cfg.hand_size_full
    s = log_uniform(rng, lo, hi)
    height = s / NOMINAL_BOX_RATIO / HAND_FRACTION
    facing = -1 if rng.random() < cfg.back_facing_share else 1
    fig = Figure(framing="upper" if upper else "full", hand_size=s, height=height, facing=facing)
    _appearance(rng, fig)
    fig.hands_front = bool(rng.random() < cfg.hands_in_front_share)
    fig.hand_order = (0, 1) if rng.random() < 0.5 else (1, 0)
    fig.arm_order = (0, 1) if rng.random() < 0.5 else (1, 0)
    return fig


def _anchor(rng: np.random.Generator, cfg: SceneConfig, fig: Figure, placed: list[Figure]) -> np.ndarray:
    """Thorax position: upper-body people have their pelvis below the image border."""
    w, h, hb = cfg.width, cfg.height, fig.height
    if fig.framing == "upper":
        # pelvis 0.01 .. 0.12 Hb below the bottom border, head top (nearly) inside
        y_lo = max(0.13 * hb, h - (TORSO - 0.01) * hb)
        y_hi = max(y_lo, h - (TORSO - 0.12) * hb)
        y = rng.uniform(y_lo, y_hi)
    else:
        y_lo, y_hi = 0.16 * hb, h - 0.78 * hb
        y = rng.uniform(y_lo, y_hi) if y_hi > y_lo else 0.5 * (y_lo + y_hi) + rng.normal(0.0, 0.05 * h)
    x = rng.uniform(0.08 * w, 0.92 * w)
    if placed and rng.random() < cfg.overlap_share:
        other = placed[rng.integers(len(placed))]
        reach = SHOULDER_HALF * (hb + other.height)
        x = other.body[_names()["thorax"], 0] + rng.choice([-1.0, 1.0]) * rng.uniform(0.25, 1.3) * reach
        if fig.framing == "full" and other.framing == "full":
            y = other.body[_names()["thorax"], 1] + rng.normal(0.0, 0.15 * other.height)
    return np.array([x, y])


def _ik(shoulder: np.ndarray, target: np.ndarray, l1: float, l2: float, outward: np.ndarray,
        down: np.ndarray, flip: bool) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and wrist of a two-link arm reaching for `target` (clamped to the reachable ring)."""
    d_vec = target - shoulder
    d = float(np.hypot(*d_vec))
    direction = d_vec / d if d > 1e-9 else -down
    d = float(np.clip(d, abs(l1 - l2) + 1e-3 * (l1 + l2), 0.98 * (l1 + l2)))
    wrist = shoulder + direction * d
    cos_a = np.clip((l1 * l1 + d * d - l2 * l2) / (2 * l1 * d), -1.0, 1.0)
    a = float(np.arccos(cos_a))
    e1 = shoulder + l1 * _rot(direction, a)
    e2 = shoulder + l1 * _rot(direction, -a)
    score = lambda e: float((e - shoulder) @ outward + 0.5 * (e - shoulder) @ down)  # noqa: E731
    best, other = (e1, e2) if score(e1) >= score(e2) else (e2, e1)
    return (other if flip else best), wrist


def _wrist_targets(rng: np.random.Generator, cfg: SceneConfig, fig: Figure, shoulders: np.ndarray,
                   reach: np.ndarray, placed: list[Figure]) -> tuple[np.ndarray, int | None]:
    """Wrist targets for the (left, right) arm; also the arm index that reaches to another hand."""
    n = _names()
    hb = fig.height
    thorax = fig.body[n["thorax"]]
    lat, up = fig.lateral, fig.up
    targets = np.zeros((2, 2))
    for arm in range(2):
        side = np.sign((shoulders[arm] - thorax) @ lat) or 1.0  # image side of this shoulder
        mode = rng.random()
        signing = 0.7 if fig.framing == "upper" else 0.35
        relaxed = 0.0 if fig.framing == "upper" else 0.35
        if mode < signing:  # signing space: in front of chest and face
            tx = side * rng.uniform(-0.5, 1.5) * SHOULDER_HALF * hb
            ty = rng.uniform(-0.12, 0.3) * hb
            targets[arm] = thorax + tx * lat - ty * up
        elif mode < signing + relaxed:  # hanging down, a little out
            direction = _rot(-up, -side * rng.uniform(-0.05, 0.45))
            targets[arm] = shoulders[arm] + direction * rng.uniform(0.85, 1.0) * reach[arm]
        else:  # anywhere the arm can go
            ang = rng.uniform(-np.pi, np.pi)
            targets[arm] = shoulders[arm] + np.array([np.cos(ang), np.sin(ang)]) * rng.uniform(0.45, 1.0) * reach[arm]
    if rng.random() < cfg.hands_together_share:
        c = thorax + rng.uniform(-0.5, 0.5) * SHOULDER_HALF * hb * lat - rng.uniform(-0.1, 0.25) * hb * up
        gap = rng.uniform(0.1, 0.6) * HAND_FRACTION * hb
        for arm in range(2):
            side = np.sign((shoulders[arm] - thorax) @ lat) or 1.0
            targets[arm] = c + side * 0.5 * gap * lat + rng.normal(0.0, 0.1 * HAND_FRACTION * hb, 2)
        # wrists are solid: keep the two targets a wrist's thickness apart
        sep = targets[1] - targets[0]
        dist = float(np.hypot(*sep))
        need = WRIST_TARGET_GAP * HAND_FRACTION * hb
        if dist < need:
            unit = sep / dist if dist > 1e-9 else lat
            mid = 0.5 * (targets[0] + targets[1])
            targets[0], targets[1] = mid - 0.5 * need * unit, mid + 0.5 * need * unit
    reaching = None
    if placed and rng.random() < cfg.hand_reach_share:
        # another person's hand within reach of one of this person's arms
        boxes = [(f.hands[k, :sh.N_KEYPOINTS, :2].min(axis=0), f.hands[k, :sh.N_KEYPOINTS, :2].max(axis=0))
                 for f in placed for k in range(2)]
        arm = int(rng.integers(2))
        order = rng.permutation(len(boxes))
        for j in order:
            lo, hi = boxes[j]
            point = lo + rng.uniform(-0.1, 1.1, 2) * (hi - lo)
            for a in (arm, 1 - arm):
                if np.hypot(*(point - shoulders[a])) < 0.97 * reach[a]:
                    targets[a] = point
                    reaching = a
                    break
            if reaching is not None:
                break
    return targets, reaching


def _pose_torso(rng: np.random.Generator, cfg: SceneConfig, fig: Figure,
                placed: list[Figure]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Place the person, lean and turn it; fills thorax, shoulders, neck, head and pelvis.

    Returns the person's right side (a unit image vector) and the two hip positions.
    """
    n = _names()
    hb = fig.height
    fig.body[n["thorax"]] = _anchor(rng, cfg, fig, placed)
    lean = float(np.clip(rng.normal(0.0, np.radians(7.0)), -np.radians(25), np.radians(25)))
    up = _rot(np.array([0.0, -1.0]), lean)
    lat = _rot(np.array([1.0, 0.0]), lean)
    fig.up, fig.lateral = up, lat
    fig.yaw = float(rng.uniform(-1.0, 1.0) * np.radians(60.0))
    width = np.cos(fig.yaw)
    thorax = fig.body[n["thorax"]]
    # the person's right side is on the image's left when they face the camera
    right = -fig.facing * lat
    shoulder_lat = _rot(right, rng.normal(0.0, np.radians(4.0)))
    fig.body[n["right_shoulder"]] = thorax + shoulder_lat * SHOULDER_HALF * hb * width
    fig.body[n["left_shoulder"]] = thorax - shoulder_lat * SHOULDER_HALF * hb * width
    head_up = _rot(up, rng.normal(0.0, np.radians(10.0)))
    fig.body[n["upper_neck"]] = thorax + up * NECK * hb
    fig.body[n["head_top"]] = fig.body[n["upper_neck"]] + head_up * HEAD * hb
    pelvis = thorax - up * TORSO * hb * rng.uniform(0.92, 1.0)
    hips = {"right": pelvis + right * HIP_HALF * hb * width, "left": pelvis - right * HIP_HALF * hb * width}
    if fig.framing == "upper":  # keep pelvis and hips below the image: move the figure down if needed
        lowest = min(pelvis[1], hips["right"][1], hips["left"][1])
        drop = max(0.0, cfg.height + 0.01 * hb - lowest)
        for name in ("thorax", "right_shoulder", "left_shoulder", "upper_neck", "head_top"):
            fig.body[n[name], 1] += drop
        pelvis = pelvis + (0.0, drop)
        hips = {k: v + (0.0, drop) for k, v in hips.items()}
    fig.body[n["pelvis"]] = pelvis
    return right, hips


def _pose_legs(rng: np.random.Generator, fig: Figure, right: np.ndarray, hips: dict[str, np.ndarray]) -> None:
    """Hips, knees and ankles: thighs out a little, knees bend a little, sometimes a stride."""
    n = _names()
    hb, up, lat = fig.height, fig.up, fig.lateral
    stride = rng.uniform(0.1, 0.35) if rng.random() < 0.25 else 0.0
    for side_name in ("right", "left"):
        side = right if side_name == "right" else -right
        hip = hips[side_name]
        out = float(side @ lat)  # +1 if this leg is on the image's right
        spread = out * (rng.uniform(0.0, 0.2) + stride) + rng.normal(0.0, 0.05)
        thigh_dir = _rot(-up, -spread)
        knee = hip + thigh_dir * THIGH * hb * rng.uniform(0.85, 1.0)
        shank_dir = _rot(thigh_dir, rng.normal(0.0, 0.15))
        ankle = knee + shank_dir * SHANK * hb * rng.uniform(0.85, 1.0)
        fig.body[n[f"{side_name}_hip"]] = hip
        fig.body[n[f"{side_name}_knee"]] = knee
        fig.body[n[f"{side_name}_ankle"]] = ankle


def _pose_arms(rng: np.random.Generator, cfg: SceneConfig, fig: Figure,
               placed: list[Figure]) -> tuple[list[np.ndarray], int | None]:
    """Elbows and wrists by inverse kinematics (random foreshortening of each segment), hands posed.

    Returns the two hands' unit points (left, right) rotated along their forearms, and the arm
    reaching to another person's hand (None if none).
    """
    n = _names()
    hb, up, thorax = fig.height, fig.up, fig.body[n["thorax"]]
    shoulders = np.stack([fig.body[n["left_shoulder"]], fig.body[n["right_shoulder"]]])
    l1 = UPPER_ARM * hb * rng.uniform(0.65, 1.0, 2)
    l2 = FOREARM * hb * rng.uniform(0.55, 1.0, 2)
    targets, reaching = _wrist_targets(rng, cfg, fig, shoulders, l1 + l2, placed)
    flips = rng.random(2) < 0.15
    hands_local = [sh.sample_hand(rng, left=True), sh.sample_hand(rng, left=False)]
    posed = []
    for arm, side_name in enumerate(("left", "right")):
        outward = shoulders[arm] - thorax
        outward = outward / max(1e-9, float(np.hypot(*outward)))
        elbow, wrist = _ik(shoulders[arm], targets[arm], l1[arm], l2[arm], outward, -up, bool(flips[arm]))
        fig.body[n[f"{side_name}_elbow"]] = elbow
        fig.body[n[f"{side_name}_wrist"]] = wrist
        fore = wrist - elbow
        posed.append(sh.pose_hand(hands_local[arm], float(np.arctan2(fore[1], fore[0]))))
    return posed, reaching


def _scale_hands(fig: Figure, posed: list[np.ndarray]) -> None:
    """Hands at the wrists, scaled so that their keypoint boxes average to the nominal hand size."""
    n = _names()
    body_hand = HAND_FRACTION * fig.height
    ratio = 0.5 * (sh.box_side(posed[0]) + sh.box_side(posed[1]))
    length = float(np.clip(fig.hand_size / max(ratio, 1e-6), 0.8 * body_hand, 1.35 * body_hand))
    for arm, side_name in enumerate(("left", "right")):
        wrist = fig.body[n[f"{side_name}_wrist"]]
        pts = posed[arm] * length
        pts[:, :2] += wrist
        fig.hands[arm] = pts
        fig.hand_length[arm] = length


def build_figure(rng: np.random.Generator, cfg: SceneConfig, fig: Figure, placed: list[Figure]) -> None:
    """Place the person and pose body, arms and hands (fills fig.body, fig.hands)."""
    right, hips = _pose_torso(rng, cfg, fig, placed)
    _pose_legs(rng, fig, right, hips)
    posed, reaching = _pose_arms(rng, cfg, fig, placed)
    _scale_hands(fig, posed)
    if reaching is not None:
        fig.hands_front = fig.hands_front or bool(rng.random() < 0.5)


# ---- the frame rule: no limb leaves the frame and comes back ----------------------------------


@lru_cache(maxsize=1)
def _frame_graphs() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Per instance of each FRAME_MODELS model: indices into a person's 58 points, bones (B, 2) into those."""
    body = list(get_model("body-mpii").keypoints)
    hand = list(get_model("hand").keypoints)
    wrist = {"left": body.index("left_wrist"), "right": body.index("right_wrist")}

    def point(name: str) -> int:  # 0-15 body, 16-36 left hand, 37-57 right hand; hand wrist = body wrist
        if name in body:
            return body.index(name)
        side, rest = name.split("_", 1)
        k = hand.index(rest)
        return wrist[side] if k == 0 else (16 if side == "left" else 37) + k

    graphs = []
    for m in FRAME_MODELS:
        km = get_model(m)
        bones = np.asarray(km.bones, dtype=np.int64).reshape(-1, 2)
        if all(n in hand for n in km.keypoints):
            for side in ("left", "right"):
                graphs.append((np.array([point(f"{side}_{n}") for n in km.keypoints]), bones))
        else:
            graphs.append((np.array([point(n) for n in km.keypoints]), bones))
    return tuple(graphs)


def figure_points(fig: Figure) -> np.ndarray:
    """(58, 2) keypoints of a figure: body (MPII order), left hand, right hand (wrists = body wrists)."""
    n = _names()
    hands = fig.hands[:, :sh.N_KEYPOINTS, :2].copy()
    hands[0, 0], hands[1, 0] = fig.body[n["left_wrist"]], fig.body[n["right_wrist"]]
    return np.concatenate([fig.body, hands[0], hands[1]])


def _segments_meet_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                       t0: float, t1: float) -> np.ndarray:
    """(N,) bool: segment a + t (b - a), t in [t0, t1], meets the box [lo, hi] (Liang-Barsky clipping)."""
    d = b - a
    tmin = np.full(len(a), t0)
    tmax = np.full(len(a), t1)
    ok = np.ones(len(a), dtype=bool)
    for ax in range(2):
        flat = np.abs(d[:, ax]) < 1e-12
        ok &= ~flat | ((a[:, ax] >= lo[ax]) & (a[:, ax] <= hi[ax]))
        with np.errstate(divide="ignore", invalid="ignore"):
            u = (lo[ax] - a[:, ax]) / d[:, ax]
            v = (hi[ax] - a[:, ax]) / d[:, ax]
        tmin = np.where(flat, tmin, np.maximum(tmin, np.minimum(u, v)))
        tmax = np.where(flat, tmax, np.minimum(tmax, np.maximum(u, v)))
    return ok & (tmin <= tmax)


def frame_pieces(points: np.ndarray, width: int, height: int) -> int:
    """The largest number of disconnected pieces of labelled joints over the instances of FRAME_MODELS.

    A joint is labelled when it lies in the image (0 <= x <= W - 1, 0 <= y <= H - 1). Two labelled
    joints are linked by a bone between them whose middle part (t in [FRAME_TRIM, 1 - FRAME_TRIM])
    meets the image shrunk by FRAME_MARGIN. Paths through out-of-frame joints do not count: the
    real datasets' layouts cannot say that a joint lies out of frame, so only such links survive
    there. 1 (or 0 with nothing labelled) means every instance of the person is one piece.
    """
    xy = np.asarray(points, dtype=np.float64)[:, :2]
    inside = (xy[:, 0] >= 0) & (xy[:, 0] <= width - 1) & (xy[:, 1] >= 0) & (xy[:, 1] <= height - 1)
    lo = np.array([FRAME_MARGIN, FRAME_MARGIN])
    hi = np.array([width - 1 - FRAME_MARGIN, height - 1 - FRAME_MARGIN])
    worst = 0
    for idx, bones in _frame_graphs():
        lab = inside[idx]
        n_lab = int(lab.sum())
        if n_lab <= 1:
            worst = max(worst, n_lab)
            continue
        p = xy[idx]
        link = lab[bones[:, 0]] & lab[bones[:, 1]]
        link &= _segments_meet_box(p[bones[:, 0]], p[bones[:, 1]], lo, hi, FRAME_TRIM, 1.0 - FRAME_TRIM)
        parent = list(range(len(idx)))

        def find(i: int) -> int:
            while parent[i] != i:
                parent[i] = parent[parent[i]]
                i = parent[i]
            return i

        for a, b in bones[link].tolist():
            parent[find(a)] = find(b)
        worst = max(worst, len({find(i) for i in np.flatnonzero(lab).tolist()}))
    return worst


def figure_ok(fig: Figure, cfg: SceneConfig, placed: list[Figure]) -> bool:
    """The placement rules: the frame rule (`frame_pieces` <= 1), and wrists are solid: each of
    the person's wrists stays WRIST_MIN_GAP hand lengths (of the smaller person) away from its
    other wrist and from every wrist of the people placed before."""
    n = _names()
    wrists = fig.body[[n["left_wrist"], n["right_wrist"]]]
    if float(np.hypot(*(wrists[0] - wrists[1]))) < WRIST_MIN_GAP * HAND_FRACTION * fig.height:
        return False
    for other in placed:
        gap = WRIST_MIN_GAP * HAND_FRACTION * min(fig.height, other.height)
        d = wrists[:, None, :] - other.body[[n["left_wrist"], n["right_wrist"]]][None, :, :]
        if float(np.hypot(d[..., 0], d[..., 1]).min()) < gap:
            return False
    return frame_pieces(figure_points(fig), cfg.width, cfg.height) <= 1


def plan_scene(rng: np.random.Generator, cfg: SceneConfig) -> list[Figure]:
    """All people of a scene, posed and placed, in drawing order (far to near).

    The frame rule: a person whose labelled joints would fall apart into several pieces in any
    keypoint model (`frame_pieces` > 1: a limb leaves the frame and comes back) is placed and
    posed anew, up to MAX_PLACEMENTS times; a person that still breaks it is left out.
    """
    n_people = int(rng.integers(cfg.people[0], cfg.people[1] + 1))
    figs = [plan_figure(rng, cfg, n_people) for _ in range(n_people)]
    depth = np.log([f.hand_size for f in figs]) + rng.normal(0.0, 0.3, n_people)
    figs = [figs[i] for i in np.argsort(depth, kind="stable")]
    placed: list[Figure] = []
    for fig in figs:
        hands_front = fig.hands_front
        for _ in range(MAX_PLACEMENTS):
            fig.hands_front = hands_front
            build_figure(rng, cfg, fig, placed)
            if figure_ok(fig, cfg, placed):
                placed.append(fig)
                break
    return placed
