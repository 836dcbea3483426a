"""Rendering of synthetic scenes with OpenCV: backgrounds, people, hands, light, blur and noise.

People are drawn into the RGB image and, with the same shapes, into an owner-id buffer
(uint16, 0 = background) from which visibility is read. Owner ids of person p:
`1 + 3p` body, `2 + 3p` left hand, `3 + 3p` right hand (see `owner_id`).
"""
from __future__ import annotations

import cv2
import numpy as np
from scipy.special import ndtri

from pifhands.synthetic import hand as sh
from pifhands.synthetic.body import SKIN_TONES, Figure, _names
from pifhands.synthetic.config import SceneConfig

SHIFT = 4
_FIX = float(1 << SHIFT)
AA = cv2.LINE_AA
#: standard normal quantiles for 256 equiprobable bins (noise via a look-up table)
_NOISE_LUT = ndtri((np.arange(256) + 0.5) / 256.0).astype(np.float32)

PART_BODY, PART_LEFT, PART_RIGHT = 0, 1, 2


def owner_id(person: int, part: int) -> int:
    """Owner-buffer id of a person's part (PART_BODY, PART_LEFT or PART_RIGHT)."""
    return 1 + 3 * person + part


def _pt(xy: np.ndarray) -> tuple[int, int]:
    return int(round(float(xy[0]) * _FIX)), int(round(float(xy[1]) * _FIX))


def _pts(xy: np.ndarray) -> np.ndarray:
    return np.round(np.asarray(xy)[:, :2] * _FIX).astype(np.int32)


def _col(c: np.ndarray) -> tuple[float, float, float]:
    return float(c[0]), float(c[1]), float(c[2])


# ---- people ----------------------------------------------------------------------------------
def _limb(img: np.ndarray, own: np.ndarray, a: np.ndarray, b: np.ndarray, color: np.ndarray,
          thickness: float, oid: int) -> None:
    th = max(1, int(round(thickness)))
    pa, pb = _pt(a), _pt(b)
    if th >= 4:
        cv2.line(img, pa, pb, _col(0.6 * color), th + 2 * max(1, th // 10), AA, SHIFT)
    cv2.line(img, pa, pb, _col(color), th, AA, SHIFT)
    cv2.line(own, pa, pb, oid, th, cv2.LINE_8, SHIFT)


def _chain(img: np.ndarray, own: np.ndarray, xy: np.ndarray, color: np.ndarray, thickness: float,
           oid: int) -> None:
    th = max(1, int(round(thickness)))
    p = [_pts(xy)]
    if th >= 4:
        cv2.polylines(img, p, False, _col(0.62 * color), th + 2 * max(1, th // 8), AA, SHIFT)
    cv2.polylines(img, p, False, _col(color), th, AA, SHIFT)
    cv2.polylines(own, p, False, oid, th, cv2.LINE_8, SHIFT)


def draw_hand(img: np.ndarray, own: np.ndarray, fig: Figure, side: int, oid: int) -> None:
    """Palm polygon and five fingers of hand `side` (0 left, 1 right), far parts first."""
    pts = fig.hands[side]
    length = float(fig.hand_length[side])
    xy, z = pts[:, :2], pts[:, 2]
    palm_idx = list(sh.PALM_POINTS)
    hull = cv2.convexHull(_pts(xy[palm_idx]))
    # palm side towards the camera? (sign of the palm normal, mirrored for the left hand)
    v1, v2 = pts[5] - pts[0], pts[17] - pts[0]
    normal_z = v1[0] * v2[1] - v1[1] * v2[0]
    palm_front = (normal_z < 0) if side == 1 else (normal_z > 0)
    skin = fig.skin
    items = [(float(z[palm_idx].mean()), -1)]
    for f, chain in enumerate(sh.FINGER_CHAINS):
        items.append((float(z[list(chain[1:])].mean()) + 0.02 * length, f))
    items.sort()
    for _, f in items:
        if f < 0:
            color = np.minimum(255.0, skin * (1.1 if palm_front else 0.96))
            cv2.fillConvexPoly(img, hull, _col(color), AA, SHIFT)
            if length >= 24:
                cv2.polylines(img, [hull], True, _col(0.65 * skin), max(1, int(length // 60)), AA, SHIFT)
            cv2.fillConvexPoly(own, hull, oid, cv2.LINE_8, SHIFT)
        else:
            width = (0.105 if f == 0 else 0.09) * length
            _chain(img, own, xy[list(sh.FINGER_CHAINS[f])], skin, width, oid)


def head_ellipse(fig: Figure) -> tuple[np.ndarray, float, float, float]:
    """Centre, semi-axes (along and across the neck-to-head-top axis) and angle (deg) of the head."""
    n = _names()
    un, ht = fig.body[n["upper_neck"]], fig.body[n["head_top"]]
    axis = ht - un
    length = float(np.hypot(*axis))
    return un + 0.5 * axis, 0.5 * length, 0.36 * length, float(np.degrees(np.arctan2(axis[1], axis[0])))


def head_box(fig: Figure) -> np.ndarray:
    """x1, y1, x2, y2 of the drawn head (hair included)."""
    centre, major, minor, angle = head_ellipse(fig)
    a, b, t = 1.04 * major, 1.06 * minor, np.radians(angle)
    half = np.array([np.hypot(a * np.cos(t), b * np.sin(t)), np.hypot(a * np.sin(t), b * np.cos(t))])
    return np.concatenate([centre - half, centre + half])


def _draw_head(img: np.ndarray, own: np.ndarray, fig: Figure, oid: int) -> None:
    centre, major, minor, angle = head_ellipse(fig)
    if major < 1e-6:
        return
    direction = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    perp = np.array([-direction[1], direction[0]])
    ax = (max(1, int(round(major * 1.04 * _FIX))), max(1, int(round(minor * 1.06 * _FIX))))
    cv2.ellipse(img, _pt(centre), ax, angle, 0, 360, _col(fig.hair), -1, AA, SHIFT)
    cv2.ellipse(own, _pt(centre), ax, angle, 0, 360, oid, -1, cv2.LINE_8, SHIFT)
    if fig.facing < 0:
        return
    face_c = centre - direction * 0.1 * major + perp * 0.12 * minor * np.sin(fig.yaw)
    fax = (max(1, int(round(major * 0.9 * _FIX))), max(1, int(round(minor * 0.92 * _FIX))))
    cv2.ellipse(img, _pt(face_c), fax, angle, 0, 360, _col(fig.skin), -1, AA, SHIFT)
    if minor >= 5:
        dark = _col(0.35 * fig.skin)
        r = max(1, int(round(0.1 * minor * _FIX)))
        shift = np.sin(fig.yaw) * 0.35 * minor
        for s in (-1.0, 1.0):
            eye = face_c + direction * 0.12 * major + perp * (s * 0.38 * minor * np.cos(fig.yaw) + shift)
            cv2.circle(img, _pt(eye), r, dark, -1, AA, SHIFT)
        mouth = face_c - direction * 0.45 * major + perp * shift
        half = perp * 0.25 * minor
        cv2.line(img, _pt(mouth - half), _pt(mouth + half), dark, max(1, int(round(0.06 * minor))), AA, SHIFT)


def draw_body(img: np.ndarray, own: np.ndarray, fig: Figure, person: int, with_hands: bool) -> None:
    """A whole person in painter's order (and its hands unless `with_hands` is False)."""
    n = _names()
    b, hb = fig.body, fig.height
    oid = owner_id(person, PART_BODY)

    def legs() -> None:
        foot = fig.lateral * 0.05 * hb * np.sin(fig.yaw) * fig.facing - fig.up * 0.012 * hb
        for side in ("right", "left"):
            hip, knee, ankle = b[n[f"{side}_hip"]], b[n[f"{side}_knee"]], b[n[f"{side}_ankle"]]
            _limb(img, own, hip, knee, fig.trousers, 0.085 * hb, oid)
            _limb(img, own, knee, ankle, fig.trousers, 0.062 * hb, oid)
            _limb(img, own, ankle, ankle + foot, fig.shoes, 0.04 * hb, oid)

    def torso() -> None:
        thorax, pelvis = b[n["thorax"]], b[n["pelvis"]]
        _limb(img, own, thorax, b[n["upper_neck"]], fig.skin, 0.05 * hb, oid)
        rs, ls = b[n["right_shoulder"]], b[n["left_shoulder"]]
        rh, lh = b[n["right_hip"]], b[n["left_hip"]]
        lift = fig.up * 0.02 * hb
        quad = np.stack([rs + 0.12 * (rs - thorax) + lift, ls + 0.12 * (ls - thorax) + lift,
                         lh + 0.6 * (lh - pelvis), rh + 0.6 * (rh - pelvis)])
        poly = _pts(quad)
        cv2.fillConvexPoly(img, poly, _col(fig.shirt), AA, SHIFT)
        cv2.polylines(img, [poly], True, _col(0.6 * fig.shirt), max(1, int(0.006 * hb)), AA, SHIFT)
        cv2.fillConvexPoly(own, poly, oid, cv2.LINE_8, SHIFT)
        _draw_head(img, own, fig, oid)

    def arms() -> None:
        fore_color = fig.shirt if fig.long_sleeves else fig.skin
        for arm in fig.arm_order:
            side = ("left", "right")[arm]
            s, e, w = b[n[f"{side}_shoulder"]], b[n[f"{side}_elbow"]], b[n[f"{side}_wrist"]]
            _limb(img, own, s, e, fig.shirt, 0.052 * hb, oid)
            _limb(img, own, e, w, fore_color, 0.04 * hb, oid)

    def hands() -> None:
        if with_hands:
            for side in fig.hand_order:
                draw_hand(img, own, fig, side, owner_id(person, PART_LEFT + side))

    steps = (legs, torso, arms, hands) if fig.facing > 0 else (legs, arms, hands, torso)
    for step in steps:
        step()


# ---- background --------------------------------------------------------------------------------
def _color(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.0, 255.0, 3)


def _smooth_field(rng: np.random.Generator, size: int, octaves: int, base: int) -> np.ndarray:
    """Multi-octave value noise in [0, 1] on a size x size grid."""
    field = np.zeros((size, size), np.float32)
    amp = 1.0
    for o in range(octaves):
        res = min(size, base * (2 ** o))
        grid = rng.random((res, res), dtype=np.float32)
        field += amp * cv2.resize(grid, (size, size), interpolation=cv2.INTER_CUBIC)
        amp *= 0.55
    lo, hi = float(field.min()), float(field.max())
    return (field - lo) / max(hi - lo, 1e-6)


def _base_texture(rng: np.random.Generator, kind: str, w: int, h: int) -> np.ndarray:
    """The (h, w, 3) base texture of a background kind: a gradient, smooth noise or tiles."""
    c0, c1 = _color(rng), _color(rng)
    small = 64
    if kind == "noise":
        f = _smooth_field(rng, small * 2, int(rng.integers(3, 6)), int(rng.integers(2, 6)))
        base = c0[None, None, :] + f[..., None] * (c1 - c0)[None, None, :]
    else:
        ang = rng.uniform(0, 2 * np.pi)
        t = np.linspace(-0.5, 0.5, small, dtype=np.float32)
        proj = np.cos(ang) * t[None, :] + np.sin(ang) * t[:, None] + 0.5
        contrast = rng.uniform(0.1, 1.0)
        base = c0[None, None, :] + (contrast * proj)[..., None] * (c1 - c0)[None, None, :]
    base = np.clip(base, 0, 255).astype(np.uint8)
    if kind != "tiles":
        return cv2.resize(base, (w, h), interpolation=cv2.INTER_LINEAR)
    # one colour per tile, jittered, with grout lines
    ts = int(rng.integers(16, 120))
    ny, nx = h // ts + 1, w // ts + 1
    grid = cv2.resize(base, (nx, ny), interpolation=cv2.INTER_AREA).astype(np.float32)
    grid = np.clip(grid * rng.uniform(0.75, 1.25, (ny, nx, 1)), 0, 255).astype(np.uint8)
    img = cv2.resize(grid, (nx * ts, ny * ts), interpolation=cv2.INTER_NEAREST)[:h, :w].copy()
    grout = _col(_color(rng))
    gw = max(1, int(ts * rng.uniform(0.03, 0.12)))
    for x in range(0, w, ts):
        cv2.line(img, (x, 0), (x, h - 1), grout, gw)
    for y in range(0, h, ts):
        cv2.line(img, (0, y), (w - 1, y), grout, gw)
    return img


def _stripes(rng: np.random.Generator, img: np.ndarray) -> np.ndarray:
    """Parallel stripes of one colour blended over the image."""
    h, w = img.shape[:2]
    color = _col(_color(rng))
    period = rng.uniform(8.0, 80.0)
    ang = rng.uniform(0, np.pi)
    nrm, d = np.array([np.cos(ang), np.sin(ang)]), np.array([-np.sin(ang), np.cos(ang)])
    centre, reach = np.array([w / 2, h / 2]), 0.75 * (w + h)
    th = max(1, int(period * rng.uniform(0.2, 0.6)))
    overlay = img.copy()
    for t in np.arange(-reach, reach, period):
        c = centre + nrm * t
        cv2.line(overlay, _pt(c - d * reach), _pt(c + d * reach), color, th, AA, SHIFT)
    alpha = rng.uniform(0.3, 1.0)
    return cv2.addWeighted(overlay, alpha, img, 1.0 - alpha, 0.0)


def _distractors(rng: np.random.Generator, img: np.ndarray) -> None:
    """Skin-coloured blobs and sticks (hard negatives), drawn into `img`."""
    h, w = img.shape[:2]
    for _ in range(int(rng.integers(1, 5))):
        skin = SKIN_TONES[int(rng.integers(len(SKIN_TONES)))] * rng.uniform(0.9, 1.1)
        c = rng.uniform(0, 1, 2) * (w, h)
        size = rng.uniform(6, 0.15 * min(w, h))
        if rng.random() < 0.5:
            axes = (int(size * _FIX), int(size * rng.uniform(0.3, 1.0) * _FIX))
            cv2.ellipse(img, _pt(c), axes, rng.uniform(0, 180), 0, 360, _col(skin), -1, AA, SHIFT)
        else:
            pts = c + np.cumsum(rng.normal(0, size, (int(rng.integers(2, 4)), 2)), axis=0)
            cv2.polylines(img, [_pts(pts)], False, _col(skin), max(1, int(size * 0.25)), AA, SHIFT)


def render_background(rng: np.random.Generator, cfg: SceneConfig) -> np.ndarray:
    """A textured (H, W, 3) uint8 RGB background: base texture, random shapes, distractors."""
    h, w = cfg.height, cfg.width
    kind = cfg.background_kinds[int(rng.integers(len(cfg.background_kinds)))]
    img = _base_texture(rng, kind, w, h)
    if kind == "stripes":
        img = _stripes(rng, img)
    n_shapes = int(rng.integers(cfg.background_shapes[0], cfg.background_shapes[1] + 1))
    if n_shapes:
        overlay = img.copy()
        for i in range(n_shapes):
            target = overlay if i % 2 else img
            _random_shape(rng, target, _color(rng), w, h)
        alpha = rng.uniform(0.3, 0.9)
        img = cv2.addWeighted(overlay, alpha, img, 1.0 - alpha, 0.0)
    if rng.random() < cfg.distractor_share:
        _distractors(rng, img)
    return img


def _random_shape(rng: np.random.Generator, img: np.ndarray, color: np.ndarray, w: int, h: int) -> None:
    kind = int(rng.integers(5))
    c = rng.uniform(-0.1, 1.1, 2) * (w, h)
    size = rng.uniform(0.03, 0.5) * min(w, h)
    col = _col(color)
    filled = rng.random() < 0.7
    th = -1 if filled else max(1, int(rng.uniform(1, 0.05 * size + 2)))
    if kind == 0:
        d = rng.uniform(0.2, 1.0, 2) * size
        cv2.rectangle(img, _pt(c - d), _pt(c + d), col, th, AA, SHIFT)
    elif kind == 1:
        cv2.circle(img, _pt(c), int(size * _FIX), col, th, AA, SHIFT)
    elif kind == 2:
        axes = (int(size * _FIX), int(size * rng.uniform(0.2, 1.0) * _FIX))
        cv2.ellipse(img, _pt(c), axes, rng.uniform(0, 180), 0, 360, col, th, AA, SHIFT)
    elif kind == 3:
        k = int(rng.integers(3, 7))
        ang = np.sort(rng.uniform(0, 2 * np.pi, k))
        pts = c + size * rng.uniform(0.4, 1.0, (k, 1)) * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        if filled:
            cv2.fillPoly(img, [_pts(pts)], col, AA, SHIFT)
        else:
            cv2.polylines(img, [_pts(pts)], True, col, th, AA, SHIFT)
    else:
        d = rng.normal(0, size, 2)
        cv2.line(img, _pt(c - d), _pt(c + d), col, max(1, int(rng.uniform(1, 0.1 * size + 2))), AA, SHIFT)


# ---- camera --------------------------------------------------------------------------------------
def finish(rng: np.random.Generator, cfg: SceneConfig, img: np.ndarray) -> np.ndarray:
    """Lighting field, brightness and tint, optional Gaussian blur, sensor noise; uint8 RGB out."""
    h, w = img.shape[:2]
    if rng.random() < cfg.blur_share:
        img = cv2.GaussianBlur(img, (0, 0), rng.uniform(*cfg.blur_sigma))
    strength = rng.uniform(*cfg.lighting)
    res = int(rng.integers(2, 5))
    scale = rng.uniform(*cfg.brightness) * rng.uniform(*cfg.tint, 3)
    field = (1.0 + strength * rng.uniform(-1.0, 1.0, (res, res, 1))) * scale[None, None, :]
    # gain in 1/128 steps (noise dithers the steps away); uint8 arithmetic keeps this fast
    field_q = np.clip(np.round(field * 128.0), 0, 255).astype(np.uint8)
    gain = cv2.resize(cv2.resize(field_q, (24, 24), interpolation=cv2.INTER_CUBIC), (w, h),
                      interpolation=cv2.INTER_LINEAR)
    lit = cv2.multiply(img, gain, scale=1.0 / 128.0)
    sigma = float(rng.uniform(*cfg.noise_sigma))
    raw = np.frombuffer(rng.bytes(h * w * 3), dtype=np.uint8).reshape(h, w, 3)
    noise = cv2.LUT(raw, np.round(_NOISE_LUT * sigma).astype(np.int16))
    return cv2.add(lit, noise, dtype=cv2.CV_8U)  # saturates
