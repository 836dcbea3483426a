"""The `wholebody` keypoint model: COCO-WholeBody's 133 keypoints as data, usable end to end."""
import numpy as np
import pytest

from pifhands.annotations.sample import Sample
from pifhands.skeletons import get_model
from tests.helpers import posed_instance


def test_layout_follows_coco_wholebody():
    m = get_model("wholebody")
    assert m.n_keypoints == 133
    # official order: keypoints (17), foot_kpts (6), face_kpts (68), lefthand_kpts (21), righthand_kpts (21)
    sizes = {name: len(idx) for name, idx in m.parts.items()}
    assert sizes == {"body": 17, "foot": 6, "face": 68, "left_hand": 21, "right_hand": 21}
    assert m.parts["foot"] == tuple(range(17, 23)) and m.parts["face"] == tuple(range(23, 91))
    assert m.parts["left_hand"] == tuple(range(91, 112)) and m.parts["right_hand"] == tuple(range(112, 133))
    assert m.keypoints[:3] == ("nose", "left_eye", "right_eye") and m.keypoints[16] == "right_ankle"
    assert m.keypoints[17] == "left_big_toe" and m.keypoints[22] == "right_heel"
    assert m.keypoints[91] == "left_hand_root" and m.keypoints[95] == "left_thumb4"


def test_sigmas_are_the_official_ones():
    m = get_model("wholebody")
    s = m.sigmas_array()
    # values of the official evaluation: COCO body, foot, a few face points, the hands
    assert s[:17] == pytest.approx([0.026, 0.025, 0.025, 0.035, 0.035, 0.079, 0.079, 0.072, 0.072, 0.062, 0.062,
                                    0.107, 0.107, 0.087, 0.087, 0.089, 0.089])
    assert s[17:23] == pytest.approx([0.068, 0.066, 0.066, 0.092, 0.094, 0.094])
    assert (s[23], s[23 + 16], s[23 + 30], s[23 + 47], s[23 + 67]) == pytest.approx((0.042, 0.045, 0.007, 0.034, 0.008))
    assert s[91:112] == pytest.approx(get_model("hand").sigmas_array()) and np.array_equal(s[91:112], s[112:])


def test_flip_map_and_skeleton():
    m = get_model("wholebody")
    name = m.keypoints
    flip = {name[i]: name[j] for i, j in enumerate(m.flip)}
    assert flip["left_eye"] == "right_eye" and flip["nose"] == "nose" and flip["left_heel"] == "right_heel"
    assert flip["left_hand_root"] == "right_hand_root" and flip["left_index3"] == "right_index3"
    assert (flip["face_0"], flip["face_8"], flip["face_36"], flip["face_40"], flip["face_48"], flip["face_66"]) == \
        ("face_16", "face_8", "face_45", "face_47", "face_54", "face_66")
    target, reverse = m.bone_flip()
    assert sorted(target.tolist()) == list(range(m.n_bones))
    # a tree over all 133 joints: one instance per person for the greedy decoder
    assert m.n_bones == m.n_keypoints - 1
    reached, frontier = {0}, [0]
    while frontier:
        k = frontier.pop()
        for a, b in m.bones:
            for u, v in ((a, b), (b, a)):
                if u == k and v not in reached:
                    reached.add(v)
                    frontier.append(v)
    assert len(reached) == 133
    # the reference pose is mirror-symmetric under the flip map
    pose = np.asarray(m.pose)
    assert np.allclose(pose[list(m.flip), 0], -pose[:, 0]) and np.allclose(pose[list(m.flip), 1], pose[:, 1])


def test_oracle_decodes_two_wholebody_people():
    from pifhands.evaluation.oracle import run_oracle

    people = [posed_instance("wholebody", (160.0, 200.0), 300.0), posed_instance("wholebody", (420.0, 210.0), 320.0)]
    stats = run_oracle([Sample(1, "a.png", 600, 420, "wholebody", people)], "wholebody")
    assert stats["n_predictions"] == 2 and stats["AP"] > 0.9
