"""The keypoint models shipped with pifhands: `hand`, `hand-body-nzl` and `body-mpii`, as plain data."""
from __future__ import annotations

from typing import Any

FINGERS = ("thumb", "index", "middle", "ring", "little")

#: hand joint names in dataset order: 0 wrist, then 4 per finger from base to tip
HAND_NAMES = ("wrist",) + tuple(f"{f}{i}" for f in FINGERS for i in range(1, 5))

#: COCO-WholeBody's OKS sigmas for the 21 hand joints (same for left and right hands)
HAND_SIGMAS = (
    0.029, 0.022, 0.035, 0.037, 0.047, 0.026, 0.025, 0.024, 0.035, 0.018, 0.024,
    0.022, 0.026, 0.017, 0.021, 0.021, 0.032, 0.020, 0.019, 0.022, 0.031,
)

#: upright right-ish hand, palm towards the camera, fingers up; wrist at the origin, length ~1
HAND_POSE = (
    (0.0, 0.0),
    (-0.18, -0.10), (-0.30, -0.22), (-0.40, -0.33), (-0.48, -0.42),
    (-0.12, -0.45), (-0.14, -0.62), (-0.15, -0.74), (-0.16, -0.85),
    (0.00, -0.47), (0.00, -0.66), (0.00, -0.79), (0.00, -0.91),
    (0.11, -0.45), (0.13, -0.62), (0.14, -0.73), (0.15, -0.83),
    (0.21, -0.40), (0.25, -0.53), (0.27, -0.62), (0.29, -0.70),
)

#: depth lifting (docs/3d.md): how far the skin lies in front of each hand joint's centre, about the
#: radius of the wrist, the thumb's base and each finger segment of an adult hand (mm)
HAND_SURFACE_OFFSETS_MM = (
    22.0,
    16.0, 11.0, 10.0, 9.0,
    10.0, 9.0, 8.0, 7.5,
    10.0, 9.0, 8.0, 7.5,
    9.5, 8.5, 8.0, 7.0,
    9.0, 8.0, 7.5, 7.0,
)
#: typical adult hand bone lengths (mm, hand length about 185 mm), in `hand_bones` order: per finger
#: wrist to its base, then base to tip
HAND_BONE_LENGTHS_MM = (
    35.0, 45.0, 32.0, 28.0,
    85.0, 42.0, 25.0, 22.0,
    82.0, 46.0, 29.0, 23.0,
    78.0, 43.0, 28.0, 22.0,
    73.0, 35.0, 21.0, 20.0,
)
#: arm joints (mm): elbow and shoulder radii; forearm, upper arm, shoulder to shoulder lengths
ELBOW_OFFSET_MM, SHOULDER_OFFSET_MM = 40.0, 55.0
FOREARM_MM, UPPER_ARM_MM, SHOULDER_WIDTH_MM = 265.0, 295.0, 390.0

FINGER_COLORS = {"wrist": "#f0f0f0", "thumb": "#ff4040", "index": "#ffb000",
                 "middle": "#40d040", "ring": "#30a0ff", "little": "#c050ff"}


def hand_bones(offset: int = 0) -> list[tuple[int, int]]:
    """20 bones: wrist to each finger base, then base to tip along each finger."""
    bones = []
    for f in range(5):
        base = 1 + 4 * f
        bones.append((offset, offset + base))
        bones.extend((offset + base + i, offset + base + i + 1) for i in range(3))
    return bones


def _hand_colors() -> list[str]:
    return [FINGER_COLORS[n.rstrip("1234")] for n in HAND_NAMES]


def hand_model() -> dict[str, Any]:
    names = list(HAND_NAMES)
    bones = hand_bones()
    colors = _hand_colors()
    return {
        "name": "hand",
        "description": "one hand, 21 keypoints, no left/right distinction",
        "keypoints": names,
        "bones": [[names[a], names[b]] for a, b in bones],
        "sigmas": list(HAND_SIGMAS),
        "flip": {},
        "pose": [list(p) for p in HAND_POSE],
        "score_weights": [1.0] * 21,
        "keypoint_colors": colors,
        "bone_colors": [colors[b] for _, b in bones],
        "parts": {"hand": names},
        "surface_offset_mm": list(HAND_SURFACE_OFFSETS_MM),
        "bone_length_mm": list(HAND_BONE_LENGTHS_MM),
    }


BODY_MPII_NAMES = (
    "right_ankle", "right_knee", "right_hip", "left_hip", "left_knee", "left_ankle",
    "pelvis", "thorax", "upper_neck", "head_top",
    "right_wrist", "right_elbow", "right_shoulder", "left_shoulder", "left_elbow", "left_wrist",
)

#: COCO body sigmas where MPII has the same joint; pelvis as a hip, thorax and neck as shoulders,
#: head top as an ear (our choice, MPII has no OKS constants of its own)
BODY_MPII_SIGMAS = (0.089, 0.087, 0.107, 0.107, 0.087, 0.089, 0.107, 0.079, 0.079, 0.035,
                    0.062, 0.072, 0.079, 0.079, 0.072, 0.062)

#: upright person facing the camera (its right side on the image's left), height ~ 1.7, y down
BODY_MPII_POSE = (
    (-0.12, 1.70), (-0.12, 1.22), (-0.12, 0.78), (0.12, 0.78), (0.12, 1.22), (0.12, 1.70),
    (0.0, 0.78), (0.0, 0.18), (0.0, 0.10), (0.0, -0.15),
    (-0.30, 0.80), (-0.28, 0.50), (-0.20, 0.18), (0.20, 0.18), (0.28, 0.50), (0.30, 0.80),
)

#: skin in front of each MPII joint's centre (mm): ankle, knee, hip, trunk, neck radii; head top, wrist,
#: elbow, shoulder (the wrist as the hand model's)
BODY_MPII_SURFACE_OFFSETS_MM = (35.0, 50.0, 80.0, 80.0, 50.0, 35.0, 110.0, 110.0, 55.0, 30.0,
                                22.0, ELBOW_OFFSET_MM, SHOULDER_OFFSET_MM, SHOULDER_OFFSET_MM, ELBOW_OFFSET_MM, 22.0)
#: typical adult bone lengths (mm, height about 1.7 m), in BODY_MPII_BONES order
BODY_MPII_BONE_LENGTHS_MM = (420.0, 430.0, 95.0, 95.0, 430.0, 420.0, 500.0, 80.0, 230.0,
                             FOREARM_MM, UPPER_ARM_MM, SHOULDER_WIDTH_MM / 2, SHOULDER_WIDTH_MM / 2, UPPER_ARM_MM,
                             FOREARM_MM)

BODY_MPII_BONES = (
    (0, 1), (1, 2), (2, 6), (3, 6), (3, 4), (4, 5), (6, 7), (7, 8), (8, 9),
    (10, 11), (11, 12), (12, 7), (13, 7), (13, 14), (14, 15),
)


def body_mpii_model() -> dict[str, Any]:
    names = list(BODY_MPII_NAMES)
    colors = []
    for n in names:
        colors.append("#ff6040" if n.startswith("right") else "#40a0ff" if n.startswith("left") else "#f0d040")
    return {
        "name": "body-mpii",
        "description": "the 16 MPII Human Pose body joints in MPII's order",
        "keypoints": names,
        "bones": [[names[a], names[b]] for a, b in BODY_MPII_BONES],
        "sigmas": list(BODY_MPII_SIGMAS),
        "flip": {n: ("left" + n[5:] if n.startswith("right") else "right" + n[4:])
                 for n in names if n.startswith(("left", "right"))},
        "pose": [list(p) for p in BODY_MPII_POSE],
        "score_weights": [1.0] * 16,
        "keypoint_colors": colors,
        "bone_colors": [colors[b] for _, b in BODY_MPII_BONES],
        "parts": {"body": names},
        "surface_offset_mm": list(BODY_MPII_SURFACE_OFFSETS_MM),
        "bone_length_mm": list(BODY_MPII_BONE_LENGTHS_MM),
    }


#: the arm joints of hand-body-nzl, after the two hands
NZL_ARM_NAMES = ("left_elbow", "right_elbow", "left_shoulder", "right_shoulder")
NZL_ARM_SIGMAS = (0.072, 0.072, 0.079, 0.079)


def hand_body_nzl_model() -> dict[str, Any]:
    """Left hand (0-20), right hand (21-41), elbows (42, 43), shoulders (44, 45)."""
    left = [f"left_{n}" for n in HAND_NAMES]
    right = [f"right_{n}" for n in HAND_NAMES]
    names = left + right + list(NZL_ARM_NAMES)
    le, re, ls, rs = (names.index(n) for n in NZL_ARM_NAMES)
    bones = hand_bones(0) + hand_bones(21) + [(0, le), (21, re), (le, ls), (re, rs), (ls, rs)]
    # person faces the camera: its right side is on the image's left (negative x); hands raised
    hand_scale = 0.8
    right_pose = [(-1.7 + x * hand_scale, -0.2 + y * hand_scale) for x, y in HAND_POSE]
    left_pose = [(1.7 - x * hand_scale, -0.2 + y * hand_scale) for x, y in HAND_POSE]
    arm_pose = [(1.5, 1.2), (-1.5, 1.2), (1.0, 0.0), (-1.0, 0.0)]
    hand_colors = _hand_colors()
    colors = hand_colors + hand_colors + ["#40a0ff", "#ff6040", "#40a0ff", "#ff6040"]
    return {
        "name": "hand-body-nzl",
        "description": "both hands joined through wrists, elbows and shoulders (MPII+NZL); left and right distinct",
        "keypoints": names,
        "bones": [[names[a], names[b]] for a, b in bones],
        "sigmas": list(HAND_SIGMAS) * 2 + list(NZL_ARM_SIGMAS),
        "flip": {**{left_kp: r for left_kp, r in zip(left, right)}, **{r: left_kp for left_kp, r in zip(left, right)},
                 "left_elbow": "right_elbow", "right_elbow": "left_elbow",
                 "left_shoulder": "right_shoulder", "right_shoulder": "left_shoulder"},
        "pose": [list(p) for p in left_pose + right_pose + arm_pose],
        "score_weights": [1.0] * len(names),
        "keypoint_colors": colors,
        "bone_colors": [colors[b] for _, b in bones],
        "parts": {"left_hand": left, "right_hand": right, "body": list(NZL_ARM_NAMES)},
        "surface_offset_mm": list(HAND_SURFACE_OFFSETS_MM) * 2 + [ELBOW_OFFSET_MM, ELBOW_OFFSET_MM,
                                                                   SHOULDER_OFFSET_MM, SHOULDER_OFFSET_MM],
        "bone_length_mm": list(HAND_BONE_LENGTHS_MM) * 2 + [FOREARM_MM, FOREARM_MM, UPPER_ARM_MM, UPPER_ARM_MM,
                                                             SHOULDER_WIDTH_MM],
    }


BUILTIN = {
    "hand": hand_model,
    "hand-body-nzl": hand_body_nzl_model,
    "body-mpii": body_mpii_model,
}


# ---- wholebody: COCO-WholeBody's 133 keypoints ----------------------------------------------------
#: COCO's 17 body joints in COCO's order (COCO-WholeBody `keypoints`)
COCO_BODY_NAMES = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
    "left_knee", "right_knee", "left_ankle", "right_ankle",
)
#: COCO-WholeBody `foot_kpts`, in its order
WHOLEBODY_FOOT_NAMES = ("left_big_toe", "left_small_toe", "left_heel", "right_big_toe", "right_small_toe", "right_heel")
#: COCO-WholeBody `face_kpts`: the 68 points of the 300W (iBUG) layout
WHOLEBODY_FACE_NAMES = tuple(f"face_{i}" for i in range(68))


def wholebody_hand_names(side: str) -> tuple[str, ...]:
    """A COCO-WholeBody hand (`lefthand_kpts` / `righthand_kpts`): its root, then our finger names."""
    return (f"{side}_hand_root",) + tuple(f"{side}_{n}" for n in HAND_NAMES[1:])


#: the official OKS sigmas of COCO-WholeBody, part by part (its evaluation code and paper)
COCO_BODY_SIGMAS = (0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062,
                    0.107, 0.107, 0.087, 0.087, 0.089, 0.089)
WHOLEBODY_FOOT_SIGMAS = (0.068, 0.066, 0.066, 0.092, 0.094, 0.094)
WHOLEBODY_FACE_SIGMAS = (
    0.042, 0.043, 0.044, 0.043, 0.040, 0.035, 0.031, 0.025, 0.020, 0.023, 0.029, 0.032, 0.037, 0.038, 0.043,
    0.041, 0.045, 0.013, 0.012, 0.011, 0.011, 0.012, 0.012, 0.011, 0.011, 0.013, 0.015, 0.009, 0.007, 0.007,
    0.007, 0.012, 0.009, 0.008, 0.016, 0.010, 0.017, 0.011, 0.009, 0.011, 0.009, 0.007, 0.013, 0.008, 0.011,
    0.012, 0.010, 0.034, 0.008, 0.008, 0.009, 0.008, 0.008, 0.007, 0.010, 0.008, 0.009, 0.009, 0.009, 0.007,
    0.007, 0.008, 0.011, 0.008, 0.008, 0.008, 0.010, 0.008,
)

#: the 300W face layout's mirror pairs (0-based; the other points lie on the mid line)
FACE_MIRROR_PAIRS = (
    *((i, 16 - i) for i in range(8)), (17, 26), (18, 25), (19, 24), (20, 23), (21, 22), (31, 35), (32, 34),
    (36, 45), (37, 44), (38, 43), (39, 42), (40, 47), (41, 46), (48, 54), (49, 53), (50, 52), (55, 59),
    (56, 58), (60, 64), (61, 63), (65, 67),
)

#: a tree over the face (pairs of face point numbers), closed under the mirror pairs: nose bridge
#: and base, brows and jaw from the bridge top, eyes from their inner corners, the mouth from the
#: nose base and the chin from the lower lip
FACE_BONES = (
    (30, 29), (29, 28), (28, 27), (30, 33), (33, 32), (32, 31), (33, 34), (34, 35),
    (27, 21), (21, 20), (20, 19), (19, 18), (18, 17), (27, 22), (22, 23), (23, 24), (24, 25), (25, 26),
    (17, 0), (0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7),
    (26, 16), (16, 15), (15, 14), (14, 13), (13, 12), (12, 11), (11, 10), (10, 9),
    (27, 39), (39, 38), (38, 37), (37, 36), (39, 40), (40, 41),
    (27, 42), (42, 43), (43, 44), (44, 45), (42, 47), (47, 46),
    (33, 51), (51, 50), (50, 49), (49, 48), (51, 52), (52, 53), (53, 54),
    (51, 62), (62, 61), (61, 60), (62, 63), (63, 64), (62, 66), (66, 65), (66, 67),
    (66, 57), (57, 56), (56, 55), (57, 58), (58, 59), (57, 8),
)

#: the body as a tree (by name): the nose to the eyes and ears and to both shoulders, arms, torso
#: sides, legs, feet, hands. A flip-symmetric tree joins the two sides of the body only through
#: joints on the mid line; here that is the nose alone, so that a person whose ear or eye is not
#: labelled (a face turned aside) stays one instance
WHOLEBODY_BODY_BONES = (
    ("nose", "left_eye"), ("nose", "right_eye"), ("left_eye", "left_ear"), ("right_eye", "right_ear"),
    ("nose", "left_shoulder"), ("nose", "right_shoulder"),
    ("left_shoulder", "left_elbow"), ("left_elbow", "left_wrist"), ("right_shoulder", "right_elbow"),
    ("right_elbow", "right_wrist"), ("left_shoulder", "left_hip"), ("right_shoulder", "right_hip"),
    ("left_hip", "left_knee"), ("left_knee", "left_ankle"), ("right_hip", "right_knee"), ("right_knee", "right_ankle"),
    ("left_ankle", "left_big_toe"), ("left_ankle", "left_small_toe"), ("left_ankle", "left_heel"),
    ("right_ankle", "right_big_toe"), ("right_ankle", "right_small_toe"), ("right_ankle", "right_heel"),
    ("left_wrist", "left_hand_root"), ("right_wrist", "right_hand_root"), ("nose", "face_30"),
)

#: upright person facing the camera (its right side on the image's left), height ~ 1.7, y down
_COCO_BODY_POSE = (
    (0.0, -0.05), (0.04, -0.09), (-0.04, -0.09), (0.09, -0.06), (-0.09, -0.06), (0.20, 0.18), (-0.20, 0.18),
    (0.28, 0.50), (-0.28, 0.50), (0.30, 0.80), (-0.30, 0.80), (0.12, 0.78), (-0.12, 0.78),
    (0.12, 1.22), (-0.12, 1.22), (0.12, 1.70), (-0.12, 1.70),
)
_FOOT_POSE = ((0.16, 1.78), (0.20, 1.76), (0.11, 1.73), (-0.16, 1.78), (-0.20, 1.76), (-0.11, 1.73))


def _face_pose() -> list[tuple[float, float]]:
    """A schematic 300W face about 0.2 wide around the nose; the person's right on the image's left.

    The points of the person's right half and of the mid line are placed, the others mirrored.
    """
    import math

    pts: dict[int, tuple[float, float]] = {}
    for i in range(9):  # jaw, from the right ear (0) round to the chin (8)
        a = math.pi * i / 16.0
        pts[i] = (-0.09 * math.cos(a), -0.07 + 0.1 * math.sin(a))
    for j in range(5):  # right brow, outer (17) to inner (21)
        t = j / 4.0
        pts[17 + j] = (-0.075 + 0.055 * t, -0.105 - 0.01 * math.sin(math.pi * t))
    for j in range(4):  # nose bridge, top (27) to tip (30)
        pts[27 + j] = (0.0, -0.09 + 0.013 * j)
    pts[31], pts[32], pts[33] = (-0.02, -0.03), (-0.01, -0.033), (0.0, -0.035)
    eye = ((-0.058, -0.075), (-0.046, -0.082), (-0.034, -0.082), (-0.022, -0.075), (-0.034, -0.069), (-0.046, -0.069))
    pts.update({36 + j: xy for j, xy in enumerate(eye)})  # right eye: outer corner, top, inner corner, bottom
    outer = ((-0.03, -0.005), (-0.02, -0.013), (-0.008, -0.017), (0.0, -0.015))  # 48-51: corner to top middle
    pts.update({48 + j: xy for j, xy in enumerate(outer)})
    pts[57], pts[58], pts[59] = (0.0, 0.01), (-0.012, 0.008), (-0.022, 0.003)  # bottom middle to corner
    pts[60], pts[61], pts[62] = (-0.02, -0.005), (-0.01, -0.008), (0.0, -0.009)
    pts[66], pts[67] = (0.0, -0.001), (-0.01, -0.002)
    for a, b in FACE_MIRROR_PAIRS:
        have, other = (a, b) if a in pts else (b, a)
        pts[other] = (-pts[have][0], pts[have][1])
    return [(x, y - 0.02) for x, y in (pts[i] for i in range(68))]


def wholebody_model() -> dict[str, Any]:
    """COCO-WholeBody: body (0-16), feet (17-22), face (23-90), left hand (91-111), right hand (112-132)."""
    left, right = wholebody_hand_names("left"), wholebody_hand_names("right")
    names = list(COCO_BODY_NAMES + WHOLEBODY_FOOT_NAMES + WHOLEBODY_FACE_NAMES + left + right)
    index = {n: i for i, n in enumerate(names)}
    face0, hand0 = index["face_0"], {"left": index[left[0]], "right": index[right[0]]}
    bones = [(index[a], index[b]) for a, b in WHOLEBODY_BODY_BONES]
    bones += [(face0 + a, face0 + b) for a, b in FACE_BONES]
    bones += hand_bones(hand0["left"]) + hand_bones(hand0["right"])

    def mirror(n: str) -> str:
        if n.startswith("left_"):
            return "right_" + n[5:]
        if n.startswith("right_"):
            return "left_" + n[6:]
        return n

    flip = {n: mirror(n) for n in names if mirror(n) != n}
    for a, b in FACE_MIRROR_PAIRS:
        flip[f"face_{a}"], flip[f"face_{b}"] = f"face_{b}", f"face_{a}"
    hand_scale = 0.12
    hand_pose = {side: [(sign * 0.30 - sign * x * hand_scale, 0.83 + y * hand_scale) for x, y in HAND_POSE]
                 for side, sign in (("left", 1.0), ("right", -1.0))}
    pose = list(_COCO_BODY_POSE) + list(_FOOT_POSE) + _face_pose() + hand_pose["left"] + hand_pose["right"]
    parts = {"body": list(COCO_BODY_NAMES), "foot": list(WHOLEBODY_FOOT_NAMES), "face": list(WHOLEBODY_FACE_NAMES),
             "left_hand": list(left), "right_hand": list(right)}
    # each part weighs the same in an instance's score (the weights average 1 over the joints): with
    # one weight per joint the face's 68 points would be half of it, and a person whose face and
    # hands are not seen (or, in COCO-WholeBody, marked invalid) would score at most 23 / 133
    weight = {n: len(names) / (len(parts) * len(members)) for members in parts.values() for n in members}
    colors = (["#f0d040" if not n.startswith(("left", "right")) else "#40a0ff" if n.startswith("left") else "#ff6040"
               for n in COCO_BODY_NAMES + WHOLEBODY_FOOT_NAMES]
              + ["#f0f0f0"] * 68 + _hand_colors() + _hand_colors())
    return {
        "name": "wholebody",
        "description": "COCO-WholeBody's 133 keypoints: 17 body, 6 foot, 68 face, 21 per hand, with its sigmas",
        "keypoints": names,
        "bones": [[names[a], names[b]] for a, b in bones],
        "sigmas": list(COCO_BODY_SIGMAS + WHOLEBODY_FOOT_SIGMAS + WHOLEBODY_FACE_SIGMAS + HAND_SIGMAS + HAND_SIGMAS),
        "flip": flip,
        "pose": [list(p) for p in pose],
        "score_weights": [weight[n] for n in names],
        "keypoint_colors": colors,
        "bone_colors": [colors[b] for _, b in bones],
        "parts": parts,
    }


BUILTIN["wholebody"] = wholebody_model
