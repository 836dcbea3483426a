"""The keypoint model's anatomy: which joints form each hand and arm, read from names and parts.

Proves: the hands of every built-in model hold the joints their names say, in `hand` order, with
the side, elbow and shoulder by name; a JSON model's hands are found whatever its order, prefix or
part names; the palm centre is the wrist/middle-MCP midpoint; chirality is +1 on right hands and
flips on a mirrored hand; each model's anatomy is its own (a changed model reads its own); and the
stages that need hands (zoom groups, masking, lifter, tracking, 3D metrics, ring size) agree with it.
"""
from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from pifhands.skeletons import get_model
from pifhands.skeletons.anatomy import (LEFT_MIRROR, Hand, chirality, hand_order, handedness, palm_centre,
                                        read_anatomy)
from pifhands.skeletons.builtin import FINGERS, HAND_NAMES

BUILTIN = ("hand", "hand-body-nzl", "body-mpii", "wholebody")


def _names(model, idx):
    return [model.keypoints[i] if i is not None else None for i in idx]


def test_the_hand_model_is_one_side_less_hand_in_its_own_order():
    m = get_model("hand")
    (h,) = m.hands()
    assert (h.part, h.side, h.elbow, h.shoulder) == ("hand", None, None, None)
    assert h.joints == tuple(range(21)) and _names(m, h.joints) == list(HAND_NAMES)
    assert m.hand(None) == h and m.hand("left") is None and not m.anatomy.sided
    assert m.arm(None).wrist == 0 and m.arm("left") is None


def test_hand_body_nzl_has_a_left_and_a_right_hand_with_their_arms():
    m = get_model("hand-body-nzl")
    left, right = m.hands()
    for h, side in ((left, "left"), (right, "right")):
        assert h.side == side and h.part == f"{side}_hand" and m.hand(side) == h
        assert _names(m, h.joints) == [f"{side}_{n}" for n in HAND_NAMES]
        assert m.keypoints[h.elbow] == f"{side}_elbow" and m.keypoints[h.shoulder] == f"{side}_shoulder"
        arm = m.arm(side)
        assert (arm.wrist, arm.elbow, arm.shoulder) == (h.wrist, h.elbow, h.shoulder)
    assert m.anatomy.sided and m.hand(None) is None
    assert _names(m, m.anatomy.arm_joints) == ["left_elbow", "right_elbow", "left_shoulder", "right_shoulder"]
    assert _names(m, m.anatomy.hand_joints["right"]) == [f"right_{n}" for n in HAND_NAMES]


def test_body_mpii_has_no_hand_but_its_wrists_elbows_and_shoulders():
    m = get_model("body-mpii")
    assert m.hands() == () and m.hand("left") is None and m.hand(None) is None
    for side in ("left", "right"):
        arm = m.arm(side)
        assert _names(m, (arm.wrist, arm.elbow, arm.shoulder)) == [f"{side}_wrist", f"{side}_elbow", f"{side}_shoulder"]
        assert _names(m, m.anatomy.hand_joints[side]) == [f"{side}_wrist"]
    assert m.arm(None) is None


def test_wholebody_hands_are_rooted_at_their_hand_root_beside_the_body_wrist():
    m = get_model("wholebody")
    left, right = m.hands()
    for h, side in ((left, "left"), (right, "right")):
        assert h.side == side
        assert _names(m, h.joints) == [f"{side}_hand_root"] + [f"{side}_{n}" for n in HAND_NAMES[1:]]
        assert m.keypoints[h.elbow] == f"{side}_elbow" and m.keypoints[h.shoulder] == f"{side}_shoulder"
        assert m.keypoints[m.arm(side).wrist] == f"{side}_wrist" and m.arm(side).wrist != h.wrist
        assert set(h.joints) == set(m.parts[f"{side}_hand"])


def test_roles_finger_chains_and_finger_joints():
    m = get_model("hand-body-nzl")
    h = m.hand("right")
    for f in FINGERS:
        assert _names(m, h.finger(f)) == [f"right_{f}{i}" for i in range(1, 5)]
        assert h.chains[f] == h.finger(f)
    for which, i in (("mcp", 1), ("pip", 2), ("dip", 3), ("tip", 4)):
        assert _names(m, h.finger_joint(which)) == [f"right_{f}{i}" for f in FINGERS]
    assert m.keypoints[h.joint("ring2")] == "right_ring2" and h.palm == (h.wrist, h.joint("middle1"))
    with pytest.raises(KeyError):
        h.joint("elbow")
    with pytest.raises(KeyError):
        h.finger("toe")


def _json_hand_model(tmp_path, parts, prefixes):
    names = [f"{p}{n}" for p in prefixes for n in reversed(HAND_NAMES)] + ["torso"]
    data = {"name": f"json-hands-{len(parts)}-{prefixes[0]}", "keypoints": names,
            "bones": [[names[0], names[1]]], "sigmas": [0.03] * len(names),
            "pose": [[float(i), 0.0] for i in range(len(names))],
            "parts": {part: [f"{p}{n}" for n in HAND_NAMES] for part, p in zip(parts, prefixes)}}
    path = tmp_path / f"{data['name']}.json"
    path.write_text(json.dumps(data))
    return get_model(str(path))


def test_a_json_model_hands_by_prefix_and_side_from_the_part_or_the_prefix(tmp_path):
    m = _json_hand_model(tmp_path, ["Lh", "right_paw"], ["left_", "q_"])
    a, b = m.hands()
    assert _names(m, a.joints) == [f"left_{n}" for n in HAND_NAMES] and a.side == "left"  # from the prefix
    assert _names(m, b.joints) == [f"q_{n}" for n in HAND_NAMES] and b.side == "right"  # from the part name
    assert a.elbow is None and b.shoulder is None
    plain = _json_hand_model(tmp_path, ["mine"], ["x_"])
    (h,) = plain.hands()
    assert h.side is None and _names(plain, h.joints) == [f"x_{n}" for n in HAND_NAMES]


def test_a_part_missing_a_hand_joint_is_no_hand():
    names = [f"left_{n}" for n in HAND_NAMES]
    assert read_anatomy(names, {"left_hand": list(range(21))}).hands
    assert read_anatomy(names, {"left_hand": list(range(20))}).hands == ()
    renamed = names[:20] + ["left_pinky4"]
    assert read_anatomy(renamed, {"left_hand": list(range(21))}).hands == ()
    two_roots = names[:20] + ["left_hand_root"]
    two_roots[0] = "left_wrist"
    assert read_anatomy(two_roots, {"left_hand": list(range(21))}).hands == ()


def test_palm_centre_is_the_midpoint_of_wrist_and_middle_mcp():
    m = get_model("hand-body-nzl")
    h = m.hand("right")
    rng = np.random.default_rng(3)
    pts = rng.normal(size=(5, m.n_keypoints, 3))
    want = 0.5 * (pts[:, m.index("right_wrist")] + pts[:, m.index("right_middle1")])
    assert np.array_equal(palm_centre(pts, h), want)
    assert np.array_equal(palm_centre(pts[2], h), want[2])
    assert np.array_equal(palm_centre(pts[:, h.index], h.local()), want)
    assert np.array_equal(palm_centre(pts[:, h.index], hand_order()), want)
    assert not np.allclose(palm_centre(pts, m.hand("left")), want)


def _right_hands(n: int = 8) -> np.ndarray:
    from pifhands.lifter.synth import articulations

    return articulations(n, np.random.default_rng(5))  # right hands, camera frame, `hand` order


def test_chirality_of_a_mirrored_hand_flips():
    right = _right_hands()
    assert np.array_equal(chirality(right, hand_order()), np.ones(len(right)))
    left = right * LEFT_MIRROR
    assert np.array_equal(chirality(left, hand_order()), -np.ones(len(right)))
    assert handedness(right[0], hand_order()) == "right" and handedness(left[0], hand_order()) == "left"
    assert handedness(np.zeros((21, 3)), hand_order()) is None
    assert handedness(np.full((21, 3), np.nan), hand_order()) is None


def test_chirality_reads_the_hand_where_the_model_keeps_it():
    m = get_model("hand-body-nzl")
    right = _right_hands(3)
    pts = np.zeros((3, m.n_keypoints, 3))
    pts[:, m.hand("right").index] = right
    pts[:, m.hand("left").index] = right * LEFT_MIRROR
    assert np.array_equal(chirality(pts, m.hand("right")), np.ones(3))
    assert np.array_equal(chirality(pts, m.hand("left")), -np.ones(3))


def test_each_model_reads_its_own_anatomy():
    m = get_model("hand-body-nzl")
    assert m.anatomy is m.anatomy and len(m.hands()) == 2
    bare = replace(m, name="hand-body-nzl-no-parts", parts={})
    assert bare.hands() == () and bare.arm("left") == m.arm("left")
    assert len(get_model("hand-body-nzl").hands()) == 2
    assert bare == replace(m, name="hand-body-nzl-no-parts", parts={})  # the cache is no field


@pytest.mark.parametrize("name", BUILTIN)
def test_the_stages_agree_with_the_model_hands(name):
    from pifhands.evaluation.depth3d import _hand_root
    from pifhands.evaluation.metrics3d import palm_centre_indices
    from pifhands.handzoom.groups import hand_groups
    from pifhands.lifter.results import hand_sign
    from pifhands.masking.joints import joints_of
    from pifhands.ringsize.measure import has_sides, joint_index
    from pifhands.video.tracking import VideoTracker

    m = get_model(name)
    hands = m.hands()
    assert hand_groups(m) == list(hands)
    tracked = VideoTracker(m).groups
    assert tracked == [h for h in hands if len(h.joints) < m.n_keypoints]
    assert has_sides(m) == any(h.side for h in hands)
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(2, m.n_keypoints, 3))
    for h in hands:
        assert hand_sign(h, "right") == (-1.0 if h.side == "left" else 1.0)
        assert palm_centre_indices(m, h.side) == h.palm
        assert joint_index(m, "ring1", h.side) == h.joint("ring1")
        sel = list(m.parts[h.part])
        assert np.array_equal(_hand_root(m, sel)(pts[:, sel]), palm_centre(pts, h))
    joints = joints_of(m)
    for side in ("left", "right"):
        arm = m.arm(side)
        assert joints.arm(side, "wrist") == (arm.wrist if arm else None)
        assert joints.arm(side, "elbow") == (arm.elbow if arm else None)
        assert joints.group_mask(f"{side} hand").nonzero()[0].tolist() == sorted(m.anatomy.hand_joints.get(side, ()))
    assert joints.wrist == (m.arm(None).wrist if m.arm(None) else None)


def test_hand_records_are_plain_data():
    h = get_model("hand-body-nzl").hand("left")
    assert isinstance(h, Hand) and h == Hand(h.part, h.side, h.joints, h.elbow, h.shoulder)
    assert h.index.dtype == np.int64 and h.index.tolist() == list(h.joints)
    with pytest.raises(KeyError):
        h.reindexed(h.joints[:5])
