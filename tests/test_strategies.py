"""Masking strategies (default, privileged, fusion), the fusion sampler and show-masks."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pifhands.masking import mixing as fusion
from pifhands.masking import strategies as st
from pifhands.masking.boxes import body_box, hand_box, jointless_box
from pifhands.masking.inspection import hand_box_check, ignored_pixels, stand_in_people
from pifhands.masking.inverse import inverse_mask_sample
from pifhands.masking.matching import annotated_people, match_people
from pifhands.masking.mpii_index import MpiiPerson, image_key, load_mpii_index
from pifhands.masking.privileged import privileged_sample
from pifhands.masking.loading import load_training_records
from pifhands.annotations.sample import Annotation, Sample
from pifhands.datasets.registry import load_raw, load_source
from pifhands.errors import UserError

from .helpers import posed_instance
from tests.helpers import FIXTURES

MMPOSE = FIXTURES / "mmpose_samples"
CMU = MMPOSE / "panoptic" / "test_panoptic.json"
needs_fixtures = pytest.mark.skipif(not CMU.is_file(), reason="shared fixtures not present")


def _body(**joints) -> np.ndarray:
    names = {"r_wrist": 10, "r_elbow": 11, "l_elbow": 14, "l_wrist": 15, "head_top": 9, "pelvis": 6}
    b = np.zeros((16, 3))
    for k, (x, y) in joints.items():
        b[names[k]] = (x, y, 2)
    return b


# ---- geometry --------------------------------------------------------------------------------------
def test_hand_box_follows_the_forearm_and_falls_back_to_head_size():
    c = st.MaskConfig()
    p = MpiiPerson(_body(l_elbow=(0, 0), l_wrist=(100, 0)), head_box=[0, -200, 30, -160])
    box = hand_box(p, "left", c)  # centre wrist + 0.5 * forearm = (150, 0), side 1.6 * 100
    assert np.allclose(box, [150 - 80, -80, 160, 160])
    p2 = MpiiPerson(_body(r_wrist=(50, 60)), head_size=40.0)
    assert np.allclose(hand_box(p2, "right", c), [50 - 44, 60 - 44, 88, 88])
    assert hand_box(p2, "left", c) is None  # no wrist, no box
    p3 = MpiiPerson(_body(r_wrist=(50, 60)), scale=2.0)
    assert np.allclose(hand_box(p3, "right", c)[2], 0.4 * 400)


def test_body_box_covers_joints_head_and_a_head_size_of_margin():
    p = MpiiPerson(_body(l_wrist=(10, 50), pelvis=(40, 90)), head_box=[20, 0, 40, 20])
    hs = p.head_size
    assert np.isclose(hs, 0.6 * np.hypot(20, 20))
    assert np.allclose(body_box(p), [10 - hs, 0 - hs, 30 + 2 * hs, 90 + 2 * hs])
    assert body_box(MpiiPerson(np.zeros((16, 3)))) is None


def test_jointless_person_box_from_objpos_and_scale():
    p = MpiiPerson(np.zeros((16, 3)), objpos=[100, 200], scale=1.0)
    assert np.allclose(jointless_box(p), [100 - 80, 200 - 110, 160, 220])


# ---- matching ----------------------------------------------------------------------------------------
def _nzl_hand(wrist, left=True, **extra) -> Annotation:
    kps = np.zeros((21, 3))
    kps[0] = (*wrist, 2)
    kps[8] = (wrist[0] + 10, wrist[1] + 10, 2)
    return Annotation("hand", kps, extra={"is_left": left, **extra})


def test_matching_by_index_then_head_box_then_wrist():
    people = [MpiiPerson(_body(l_wrist=(100, 100)), annorect_idx=0, head_box=[90, 0, 110, 20]),
              MpiiPerson(_body(l_wrist=(300, 100)), annorect_idx=1, head_box=[290, 0, 310, 20]),
              MpiiPerson(_body(r_wrist=(500, 100)), annorect_idx=2, head_box=[490, 0, 510, 20])]
    # (1) index, confirmed by the head box
    a = annotated_people(Sample(1, "x", 600, 300, "hand", [_nzl_hand((100, 100), person=0, mpii_annorect_idx=0,
                                                                        head_box=[91, 1, 111, 21])]))
    assert match_people(a, people) == ([0], ["annorect_idx"])
    # (2) an index of another convention (1-based): the head boxes disagree, the head box decides
    a = annotated_people(Sample(1, "x", 600, 300, "hand", [_nzl_hand((100, 100), person=0, mpii_annorect_idx=1,
                                                                        head_box=[90, 0, 110, 20])]))
    assert match_people(a, people) == ([0], ["head_box"])
    # (3) neither index nor head box: the nearest wrist of the same side within half a head size
    a = annotated_people(Sample(1, "x", 600, 300, "hand", [_nzl_hand((305, 102), person=0)]))
    assert match_people(a, people) == ([1], ["wrist"])
    a = annotated_people(Sample(1, "x", 600, 300, "hand", [_nzl_hand((505, 102), left=True, person=0)]))
    assert match_people(a, people) == ([None], ["none"])  # person 2 has only a right wrist there


def _frame(model="hand"):
    """An MPII+NZL-like frame annotating person 0 of three MPII people (one without joints)."""
    hands = [_nzl_hand((100, 100), True, person=0, mpii_annorect_idx=0, is_mpii=True),
             _nzl_hand((60, 100), False, person=0, mpii_annorect_idx=0, is_mpii=True)]
    sample = Sample(1, "img_00_l.jpg", 640, 480, "hand", hands, source="mpii-nzl",
                    extra={"is_mpii": True, "mpii_image": "img.jpg"})
    people = [MpiiPerson(_body(l_wrist=(100, 100), r_wrist=(60, 100)), annorect_idx=0, head_box=[70, 10, 90, 40]),
              MpiiPerson(_body(l_wrist=(400, 200), l_elbow=(400, 150), r_wrist=(350, 200), head_top=(380, 60)),
                            annorect_idx=1, head_box=[370, 60, 390, 90]),
              MpiiPerson(np.zeros((16, 3)), annorect_idx=2, objpos=[560, 300], scale=0.5)]
    return sample, {"img.jpg": people}


def test_privileged_masks_exactly_the_unannotated_people_and_is_pure():
    sample, index = _frame()
    before = (sample.ignore_boxes.copy(), dict(sample.extra), len(sample.annotations))
    out = st.privileged([sample], index)[0]
    kinds = sorted(r["kind"] for r in out.extra["masking"]["regions"])
    assert kinds == ["left-hand", "person-without-joints", "right-hand"]
    assert {r["annorect_idx"] for r in out.extra["masking"]["regions"]} == {1, 2}
    assert out.extra["masking"]["unannotated_people"] == 2
    # the input sample is untouched
    assert np.array_equal(sample.ignore_boxes, before[0]) and sample.extra == before[1]
    assert len(sample.annotations) == before[2] and "masking" not in sample.extra
    # no jointless boxes when asked so
    out2 = st.privileged([sample], index, st.MaskConfig(mask_jointless=False))[0]
    assert len(out2.ignore_boxes) == 2
    # hand-body-nzl: one whole-body box per unannotated person with joints
    nzl = Sample(1, "img_00_l.jpg", 640, 480, "hand-body-nzl",
                 [Annotation("hand-body-nzl", np.r_[np.zeros((21, 3)), np.zeros((25, 3))],
                             extra={"person": 0, "mpii_annorect_idx": 0})], source="mpii-nzl",
                 extra={"is_mpii": True, "mpii_image": "img.jpg"})
    out3 = st.privileged([nzl], index)[0]
    assert sorted(r["kind"] for r in out3.extra["masking"]["regions"]) == ["body", "person-without-joints"]
    box = out3.ignore_boxes[0]
    assert box[0] < 350 and box[0] + box[2] > 400 and box[1] < 60 and box[1] + box[3] > 200


def test_privileged_random_control_moves_the_same_boxes_elsewhere():
    sample, index = _frame()
    real = st.privileged([sample], index)[0]
    control = st.apply_strategy("privileged-random", [sample], index)[0]
    n0 = len(sample.ignore_boxes)
    a, b = real.ignore_boxes[n0:], control.ignore_boxes[n0:]
    assert len(a) == len(b) > 0 and control.extra["masking"]["strategy"] == "privileged-random"
    np.testing.assert_allclose(b[:, 2:], a[:, 2:])  # same sizes: the same ignored area
    assert not np.allclose(b[:, :2], a[:, :2])  # in other places
    assert (b[:, 0] >= 0).all() and (b[:, 0] + b[:, 2] <= sample.width - 1 + 1e-9).all()
    assert (b[:, 1] >= 0).all() and (b[:, 1] + b[:, 3] <= sample.height - 1 + 1e-9).all()
    again = st.apply_strategy("privileged-random", [sample], index)[0]
    np.testing.assert_array_equal(again.ignore_boxes, control.ignore_boxes)  # seeded by image id
    other = st.apply_strategy("privileged-random", [sample], index, st.MaskConfig(random_seed=1))[0]
    assert not np.allclose(other.ignore_boxes[n0:, :2], b[:, :2])


def test_privileged_leaves_other_frames_alone():
    sample, index = _frame()
    nzsl = replace(sample, extra={"is_mpii": False, "mpii_image": ""})
    assert st.privileged([nzsl], index)[0].extra["masking"]["status"] == "not an MPII frame"
    missing = st.privileged([sample], {})[0]
    assert missing.extra["masking"]["status"] == "image not in the MPII index" and not len(missing.ignore_boxes)
    panoptic = replace(sample, source="panoptic")
    assert st.privileged([panoptic], index)[0] is panoptic
    assert st.default([sample])[0] is sample
    with pytest.raises(ValueError, match="MpiiIndex"):
        st.apply_strategy("privileged", [sample])
    with pytest.raises(ValueError, match="unknown strategy"):
        st.apply_strategy("bogus", [sample])


# ---- inverse masking ----------------------------------------------------------------------------------
def test_inverse_mask_is_true_outside_the_padded_hand_boxes():
    ann = posed_instance("hand", (100.0, 80.0), 40.0)
    sample = Sample(1, "p.jpg", 200, 160, "hand", [ann], source="synthetic-panoptic")
    out = st.fusion([sample], None)[0]
    mask = out.ignore_mask
    assert isinstance(mask, st.OutsideBoxesMask) and mask.shape == (160, 200)
    arr = np.asarray(mask)
    x, y, w, h = mask.boxes[0]
    assert np.allclose(out.extra["masking"]["supervised_boxes"][0], mask.boxes[0], atol=0.01)
    lo = ann.keypoints[:, :2].min(axis=0)
    assert np.isclose(x, lo[0] - 16.0)  # 0.25 * 40 px < 16 px minimum pad
    inside = ~arr
    ys, xs = np.nonzero(inside)
    assert xs.min() == int(np.ceil(x)) and xs.max() == int(np.floor(x + w))
    assert arr.sum() + inside.sum() == arr.size and inside.sum() < 0.35 * arr.size
    assert np.array_equal(np.asarray(mask, dtype=np.uint8), arr.astype(np.uint8))
    assert out.known_types is not None and sample.ignore_mask is None
    # an image without instances is ignored everywhere
    empty = inverse_mask_sample(replace(sample, annotations=[]))
    assert np.asarray(empty.ignore_mask).all()


# ---- the synthetic world, written in the real layouts -------------------------------------------------
@pytest.fixture(scope="module")
def synthetic_root(tmp_path_factory):
    from pifhands.synthetic.layouts import LAYOUT_DATASETS, write_layout

    root = tmp_path_factory.mktemp("synroot")
    for layout, name in LAYOUT_DATASETS.items():
        write_layout(root / name, layout, 8, preset="default", split="train")
    return root


def _scene_people(root: Path):
    from pifhands.synthetic.layouts import iter_layout_scenes

    info = json.loads((root / "synthetic-mpii-nzl" / "scene_info.json").read_text())
    scenes = {ls.file_name: ls for ls in iter_layout_scenes("default", "train", info["images"])}
    return info, scenes


def test_privileged_on_synthetic_layouts_masks_the_left_out_people(synthetic_root):
    info, scenes = _scene_people(synthetic_root)
    index = load_mpii_index(synthetic_root / "synthetic-mpii", "synthetic-mpii", "train")
    n_hands = n_contained = n_left_out = 0
    for model in ("hand", "hand-body-nzl"):
        samples = load_source("synthetic-mpii-nzl", synthetic_root / "synthetic-mpii-nzl" / "hand_labels", model)
        for s in st.privileged(samples, index):
            assert s.extra["masking"]["status"] == "masked"
            key = image_key(s.extra["mpii_image"])
            ls, people = scenes[key], index[key]
            # who is who: MPII people to scene people by their (identical) head boxes
            scene_id = [next(k for k, q in enumerate(ls.scene.people) if np.allclose(q.head_box, p.head_box))
                        for p in people]
            match, _ = match_people(annotated_people(s), people)
            unmatched = {scene_id[j] for j in range(len(people)) if j not in match}
            annotated = set(ls.eligible) - set(ls.unannotated)
            assert not unmatched & annotated
            assert set(ls.unannotated) & set(scene_id) <= unmatched
            n_left_out += len(set(ls.unannotated) & set(scene_id)) * (model == "hand")
            ign = ignored_pixels(s)
            for p in ls.unannotated:
                person = ls.scene.people[p]
                parts = [person.left_hand, person.right_hand] + ([person.body] if model != "hand" else [])
                for kps in parts:
                    lab = kps[:, 2] > 0
                    if lab.sum() < 2 or (model == "hand" and kps[0, 2] == 0):
                        continue
                    xy = np.clip(np.round(kps[lab, :2]).astype(int), 0, [s.width - 1, s.height - 1])
                    covered = bool(ign[xy[:, 1], xy[:, 0]].all())
                    if model == "hand":
                        n_hands += 1
                        n_contained += covered
                    else:
                        assert covered  # the whole-body box holds every joint and both hands
    assert n_left_out >= 5 and n_hands >= 5 and n_contained / n_hands >= 0.85


def test_fusion_records_from_a_data_root(synthetic_root):
    fused = load_training_records("synthetic-mpii-nzl+synthetic-panoptic", synthetic_root, "hand-body-nzl",
                                  "train", strategy="fusion", weights="synthetic-mpii-nzl=3,synthetic-panoptic=1")
    assert fused.names == ["synthetic-mpii-nzl", "synthetic-panoptic"] and len(fused) == sum(fused.sizes)
    assert list(fused) == fused.records and fused[0] is fused.records[0]
    assert len(list(fused.sampler(seed=0, epoch=0))) == len(fused)
    assert np.allclose(fused.weights, [0.75, 0.25])
    s_nzl = fused.summary["synthetic-mpii-nzl"]
    assert s_nzl["masked"] == fused.sizes[0] and s_nzl["unannotated_people"] > 0 and s_nzl["not_in_index"] == 0
    assert fused.summary["synthetic-panoptic"]["inverse"] == fused.sizes[1]
    last = fused.records[-1][1]
    assert fused.source_of(len(fused) - 1) == "synthetic-panoptic"
    assert not last.types_known()[:21].any() and last.types_known()[21:42].all()
    default = load_training_records("synthetic-mpii-nzl", synthetic_root, "hand", "train")
    assert all("masking" not in s.extra for _, s in default.records)
    with pytest.raises(UserError, match="does not exist"):
        load_training_records("synthetic-mpii-nzl", synthetic_root, "hand", "train", strategy="privileged",
                                     mpii_folder=synthetic_root / "nowhere")


# ---- the weighted sampler ----------------------------------------------------------------------------
def test_mix_counts_and_weights():
    assert fusion.mix_counts([0.7, 0.3], 10).tolist() == [7, 3]
    assert fusion.mix_counts([1, 1, 1], 10).sum() == 10
    assert fusion.mix_counts([0.5, 0.5], 10, sizes=[0, 4]).tolist() == [0, 10]
    names = ["a", "b"]
    assert np.allclose(fusion.parse_weights("1,3", names), [0.25, 0.75])
    assert np.allclose(fusion.parse_weights("b=1, a=1", names), [0.5, 0.5])
    assert np.allclose(fusion.parse_weights(None, names), [0.5, 0.5])
    for bad in ("1", "a=1", "c=1,a=1,b=1", "x,1", "-1,2", "0,0"):
        with pytest.raises(UserError):
            fusion.parse_weights(bad, names)
    assert fusion.split_dataset_name("mpii-nzl+panoptic") == ["mpii-nzl", "panoptic"]
    with pytest.raises(UserError):
        fusion.split_dataset_name("mpii-nzl++panoptic")


def test_weighted_sampler_is_seeded_exact_and_resumable():
    sampler = fusion.WeightedSourceSampler([10, 40], [0.5, 0.5], seed=3, epoch=1)
    order = list(sampler)
    assert len(order) == len(sampler) == 50
    idx = np.array([i for i, _ in order])
    assert (idx < 10).sum() == 25  # source 0 oversampled to its weight: each record 2 or 3 times
    counts = np.bincount(idx[idx < 10], minlength=10)
    assert counts.min() >= 2 and counts.max() <= 3
    assert len(set(idx[idx >= 10])) == 25  # source 1 undersampled without repeats
    assert order == list(fusion.WeightedSourceSampler([10, 40], [0.5, 0.5], seed=3, epoch=1))
    assert order != list(fusion.WeightedSourceSampler([10, 40], [0.5, 0.5], seed=3, epoch=2))
    assert order[20:] == list(fusion.WeightedSourceSampler([10, 40], [0.5, 0.5], seed=3, epoch=1, start=20))
    assert len(list(fusion.WeightedSourceSampler([10, 40], [1, 0], seed=0, epoch=0, length=7))) == 7


# ---- real data: the box rules on annotated hands --------------------------------------------------------
@needs_fixtures
def test_hand_boxes_contain_real_hands():
    # MPII+NZL (CMU's COCO-style conversion keeps no elbow): the head-size rule around each wrist
    triples = []
    for im in load_raw("mpii-nzl", CMU):
        for p in im.persons:
            body = np.zeros((16, 3))
            for h in p.hands:
                body[15 if h.side == "left" else 10] = h.keypoints[0]
            person = MpiiPerson(body, head_size=p.extra["head_size"])
            triples.extend((person, h.side, h.keypoints) for h in p.hands)
    check = hand_box_check(triples)
    assert check["head"]["hands"] == 4 and check["head"]["share"] == 1.0
    # COCO-WholeBody: real body wrists and elbows with real hands, the forearm rule
    triples = [(MpiiPerson(p.body), h.side, h.keypoints)
               for im in load_raw("coco-wholebody", MMPOSE / "coco" / "test_coco_wholebody.json")
               for p in im.persons for h in p.hands if h.side]
    check = hand_box_check(triples)
    assert check["elbow"]["hands"] == 9 and check["elbow"]["share"] == 1.0


@needs_fixtures
def test_real_cmu_frame_through_the_strategies():
    for model in ("hand", "hand-body-nzl"):
        samples = load_source("mpii-nzl", CMU, model)
        out = st.apply_strategy("fusion", samples, {})
        mpii = [s for s in out if s.extra.get("is_mpii")]
        assert len(mpii) == 1 and mpii[0].extra["masking"]["status"] == "image not in the MPII index"
        nzsl = [s for s in out if not s.extra.get("is_mpii")]
        assert nzsl[0].extra["masking"]["status"] == "not an MPII frame"
        # held out: the stand-ins' boxes cover the frame's real hands
        s = mpii[0]
        key = image_key(s.extra["mpii_image"])
        held = privileged_sample(replace(s, annotations=[]), {key: stand_in_people(s)})
        ign = ignored_pixels(held)
        for a in s.annotations:
            xy = np.round(a.keypoints[a.visible, :2]).astype(int)
            assert ign[xy[:, 1], xy[:, 0]].all()


# ---- show-masks -------------------------------------------------------------------------------------
@needs_fixtures
def test_show_masks_on_the_real_frame(tmp_path):
    from pifhands.cli.main import main

    assert main(["show-masks", "--annotations", str(CMU), "--dataset", "mpii-nzl", "--hold-out", "--crop",
                 "--images", "1", "--panel", "160", "--out", str(tmp_path)]) == 0
    files = sorted(tmp_path.glob("masks_*.png"))
    assert [f.name for f in files] == ["masks_mpii-nzl_005880453_01_l.png"]
    import cv2

    img = cv2.imread(str(files[0]))
    assert img.shape[0] > 2 * 60 and img.shape[1] > 4 * 60  # two rows (models) of four panels


def test_show_masks_on_synthetic_layouts(tmp_path):
    from pifhands.cli.main import main

    assert main(["show-masks", "--synthetic", "--synthetic-images", "3", "--images", "1", "--model", "hand",
                 "--panel", "128", "--out", str(tmp_path)]) == 0
    names = sorted(f.name for f in tmp_path.glob("masks_*.png"))
    assert len(names) == 2 and names[0].startswith("masks_synthetic-mpii-nzl_")
    assert names[1].startswith("masks_synthetic-panoptic_")
    assert main(["show-masks", "--out", str(tmp_path)]) == 2  # no source given


# ---- joints by name ----------------------------------------------------------------------------------
def test_joints_are_found_by_name_in_a_model_never_seen(tmp_path):
    """A JSON model with hand-body-nzl's joint names in another order masks as hand-body-nzl does."""
    from pifhands.cli.show_masks import _as_panoptic
    from pifhands.masking.joints import joints_of
    from pifhands.skeletons import get_model

    names = ["right_elbow", "left_index4", "left_wrist", "right_wrist", "left_elbow", "right_index4"]
    flip = {n: ("left" + n[5:] if n.startswith("right") else "right" + n[4:]) for n in names}
    path = tmp_path / "arms.json"
    path.write_text(json.dumps({"name": "arms", "keypoints": names, "sigmas": [0.05] * 6, "flip": flip,
                                "pose": [[i, i] for i in range(6)],
                                "bones": [["left_wrist", "left_elbow"], ["right_wrist", "right_elbow"],
                                          ["left_wrist", "left_index4"], ["right_wrist", "right_index4"]]}))
    joints = joints_of(str(path))
    assert joints.sided and joints.wrist is None
    assert joints.arms == {"left": {"wrist": 2, "elbow": 4}, "right": {"wrist": 3, "elbow": 0}}
    assert joints.group_mask("right hand").tolist() == [False, False, False, True, False, True]
    nzl = get_model("hand-body-nzl")
    xy = {"left_wrist": (100, 100), "left_elbow": (100, 150), "right_wrist": (60, 100), "right_elbow": (60, 150)}

    def person(model_names, model):
        kps = np.zeros((len(model_names), 3))
        for n, p in xy.items():
            kps[model_names.index(n)] = (*p, 2)
        return Annotation(model, kps, extra={"person": 0, "mpii_annorect_idx": 0})

    ours = annotated_people(Sample(1, "a.jpg", 640, 480, str(path), [person(names, str(path))]))[0]
    theirs = annotated_people(Sample(1, "a.jpg", 640, 480, "hand-body-nzl", [person(list(nzl.keypoints), nzl.name)]))[0]
    for side in ("left", "right"):
        assert np.array_equal(ours.wrists[side], theirs.wrists[side])
        assert np.array_equal(ours.elbows[side], theirs.elbows[side])
    # privileged masking: the whole-body box, as for hand-body-nzl
    sample, index = _frame()
    ann = person(names, str(path))
    masked = privileged_sample(Sample(1, "img_00_l.jpg", 640, 480, str(path), [ann], source="mpii-nzl",
                                      extra={"is_mpii": True, "mpii_image": "img.jpg"}), index)
    assert sorted(r["kind"] for r in masked.extra["masking"]["regions"]) == ["body", "person-without-joints"]
    # Panoptic's view: the right hand's joints only
    seen = _as_panoptic(Sample(1, "a.jpg", 640, 480, str(path), [ann], source="mpii-nzl"))
    assert seen.known_types.tolist() == [False, False, False, True, False, True]
    with pytest.raises(ValueError, match="wrists"):
        privileged_sample(Sample(1, "b.jpg", 64, 48, _no_wrist_model(tmp_path), [], source="mpii-nzl"), index)


def _no_wrist_model(tmp_path) -> str:
    path = tmp_path / "tips.json"
    path.write_text(json.dumps({"name": "tips", "keypoints": ["a", "b"], "sigmas": [0.05, 0.05],
                                "pose": [[0, 0], [1, 1]], "bones": [["a", "b"]]}))
    return str(path)


def test_library_errors_name_no_command_line_flag(tmp_path):
    for bad in ("1", "a=1", "c=1,a=1,b=1", "x,1", "-1,2", "0,0"):
        with pytest.raises(UserError) as err:
            fusion.parse_weights(bad, ["a", "b"])
        assert "--" not in str(err.value)
    with pytest.raises(UserError, match="unknown strategy") as err:
        fusion.fuse([[]], ["a"], strategy="bogus")
    assert "--" not in str(err.value)


def test_companion_index_reads_only_the_companions(synthetic_root):
    from pifhands.masking.mpii_index import companion_index

    index = companion_index(["synthetic-mpii-nzl", "synthetic-panoptic"], synthetic_root, "train")
    assert index.keys() == load_mpii_index(synthetic_root / "synthetic-mpii", "synthetic-mpii", "train").keys()
    assert companion_index(["synthetic-panoptic"], synthetic_root, "train") == {}
    assert companion_index(["synthetic-mpii-nzl"], synthetic_root / "nowhere", "train", missing_ok=True) == {}
    with pytest.raises(UserError, match="does not exist"):
        companion_index(["synthetic-mpii-nzl"], synthetic_root / "nowhere", "train")
