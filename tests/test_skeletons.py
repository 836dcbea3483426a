import json

import numpy as np
import pytest

from pifhands.skeletons import KeypointModelError, from_dict, get_model, list_models, load
from pifhands.skeletons.builtin import HAND_NAMES, hand_model


def test_builtin_models_have_the_documented_layout():
    assert list_models() == ["body-mpii", "hand", "hand-body-nzl", "wholebody"]
    hand = get_model("hand")
    assert hand.n_keypoints == 21 and hand.n_bones == 20
    assert hand.keypoints[0] == "wrist" and hand.keypoints[1:5] == ("thumb1", "thumb2", "thumb3", "thumb4")
    assert hand.keypoints[17:] == ("little1", "little2", "little3", "little4")
    assert hand.flip == tuple(range(21))
    nzl = get_model("hand-body-nzl")
    assert nzl.n_keypoints == 46
    assert nzl.keypoints[0] == "left_wrist" and nzl.keypoints[21] == "right_wrist"
    assert nzl.keypoints[42:] == ("left_elbow", "right_elbow", "left_shoulder", "right_shoulder")
    bones = {tuple(nzl.keypoints[i] for i in b) for b in nzl.bones}
    assert {("left_wrist", "left_elbow"), ("left_elbow", "left_shoulder"),
            ("left_shoulder", "right_shoulder"), ("right_wrist", "right_elbow")} <= bones
    assert nzl.flip[0] == 21 and nzl.flip[44] == 45
    mpii = get_model("body-mpii")
    assert mpii.keypoints[0] == "right_ankle" and mpii.keypoints[9] == "head_top" and mpii.keypoints[15] == "left_wrist"


def test_hand_sigmas_are_coco_wholebody():
    hand, nzl = get_model("hand"), get_model("hand-body-nzl")
    assert hand.sigmas[0] == pytest.approx(0.029) and hand.sigmas[4] == pytest.approx(0.047)
    assert nzl.sigmas[:21] == hand.sigmas and nzl.sigmas[21:42] == hand.sigmas


@pytest.mark.parametrize("name", ["hand", "hand-body-nzl", "body-mpii"])
def test_bone_flip_maps_bones_to_bones(name):
    m = get_model(name)
    target, reverse = m.bone_flip()
    assert sorted(target.tolist()) == list(range(m.n_bones))
    for i, (a, b) in enumerate(m.bones):
        ta, tb = m.bones[target[i]]
        if reverse[i]:
            ta, tb = tb, ta
        assert (m.flip[a], m.flip[b]) == (ta, tb)


def test_round_trip_through_dict_and_file(tmp_path):
    m = get_model("hand-body-nzl")
    path = tmp_path / "model.json"
    path.write_text(json.dumps(m.to_dict()))
    assert load(path) == m
    assert get_model(str(path)) == m


def _broken(**changes):
    data = hand_model()
    data.update(changes)
    return data


def test_unknown_keypoint_in_bone_is_rejected():
    data = _broken(bones=[["wrist", "thumb1"], ["thumb1", "sixth_finger"]], bone_colors=["#ffffff"] * 2)
    with pytest.raises(KeypointModelError, match="sixth_finger"):
        from_dict(data)


def test_flip_map_must_be_an_involution():
    data = _broken(flip={"thumb1": "index1", "index1": "middle1", "middle1": "thumb1"})
    with pytest.raises(KeypointModelError, match="involution"):
        from_dict(data)


def test_sigmas_must_be_positive_and_one_per_keypoint():
    with pytest.raises(KeypointModelError, match="must be positive"):
        from_dict(_broken(sigmas=[0.03] * 20 + [0.0]))
    with pytest.raises(KeypointModelError, match="one per keypoint"):
        from_dict(_broken(sigmas=[0.03] * 20))


def test_flip_map_must_send_bones_to_bones():
    # mirror thumb and index: wrist-thumb1 maps to wrist-index1 (a bone), thumb1-thumb2 to index1-index2 ...
    ok = from_dict(_broken(flip={f"thumb{i}": f"index{i}" for i in range(1, 5)} |
                           {f"index{i}": f"thumb{i}" for i in range(1, 5)}))
    assert ok.flip[1] == 5
    with pytest.raises(KeypointModelError, match="is not a bone"):
        from_dict(_broken(flip={"thumb1": "thumb4", "thumb4": "thumb1"}))


def test_unknown_model_name_says_what_exists():
    with pytest.raises(KeypointModelError, match="hand-body-nzl"):
        get_model("foot")


def test_user_model_from_file(tmp_path):
    data = {"name": "finger", "keypoints": ["base", "mid", "tip"], "bones": [["base", "mid"], ["mid", "tip"]],
            "sigmas": [0.02, 0.02, 0.02], "pose": [[0, 0], [0, -1], [0, -2]]}
    path = tmp_path / "finger.json"
    path.write_text(json.dumps(data))
    m = get_model(str(path))
    assert m.n_bones == 2 and len(m.bone_colors) == 2 and m.score_weights == (1.0, 1.0, 1.0)
    assert np.all(m.sigmas_array() > 0) and HAND_NAMES[0] == "wrist"


def test_a_model_read_from_a_file_is_found_by_its_name(tmp_path):
    """Samples and checkpoints name their model: a file's model is found by that name afterwards,
    a different definition under a name in use is refused until the name is forgotten; built-in
    names stay built in."""
    from pifhands.skeletons import forget, register

    data = {"name": "finger-by-name", "keypoints": ["base", "tip"], "bones": [["base", "tip"]],
            "sigmas": [0.02, 0.02], "pose": [[0, 0], [0, -1]]}
    path = tmp_path / "finger.json"
    path.write_text(json.dumps(data))
    with pytest.raises(KeypointModelError, match="unknown keypoint model"):
        get_model("finger-by-name")
    assert get_model(str(path)) is get_model("finger-by-name")
    assert get_model(str(path)) is get_model("finger-by-name")  # the same file again: the same model
    path.write_text(json.dumps({**data, "sigmas": [0.05, 0.05]}))
    with pytest.raises(KeypointModelError, match="already in use"):
        get_model(str(path))
    assert get_model("finger-by-name").sigmas == (0.02, 0.02)
    forget("finger-by-name")
    assert get_model(str(path)).sigmas == (0.05, 0.05)
    forget()
    with pytest.raises(KeypointModelError, match="unknown keypoint model"):
        get_model("finger-by-name")
    assert register(get_model("hand")) is get_model("hand")
    with pytest.raises(KeypointModelError, match="built-in"):
        register(from_dict({**hand_model(), "sigmas": [0.05] * 21}))
