"""Source adapters on the real fixtures (skipped when absent) and on hand-written miniature files."""
from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
import scipy.io as sio

from pifhands.datasets.checks import proximal_distal_ratio, render_overlay
from pifhands.datasets.registry import (DATASET_NAMES, FORMATS, detect_format, hip_ankle_swapped,
                                        image_path, load_raw, load_source)
from pifhands.errors import UserError
from pifhands.skeletons import get_model
from tests.helpers import FIXTURES

MMPOSE = FIXTURES / "mmpose_samples"
VAL = FIXTURES / "mpii_val_mat"
needs_fixtures = pytest.mark.skipif(not (MMPOSE.is_dir() and VAL.is_dir()), reason="shared fixtures not present")
DOC_IMAGES = Path(__file__).resolve().parents[1] / "docs" / "images"


@pytest.fixture(scope="module")
def val_raw():
    return load_raw("mpii", VAL / "detections.mat")


# ---- MPII ---------------------------------------------------------------------------------------
@needs_fixtures
def test_mpii_validation_mat(val_raw):
    persons = [p for im in val_raw for p in im.persons]
    assert len(persons) == 2958 and len(val_raw) == 2729
    assert all(len(p.extra["head_box"]) == 4 and p.extra["head_size"] > 0 for p in persons)
    assert all((p.body[:, 2] > 0).any() for p in persons)
    assert sorted(p.extra["val_index"] for p in persons) == list(range(2958))
    named = [im for im in val_raw if im.file_name]
    assert sorted(im.file_name for im in named) == sorted(p.name for p in (VAL / "images").glob("*.jpg"))
    assert all(im.width == 1280 or im.width > 0 for im in named)
    cross = {c["image"]: c for c in json.loads((VAL / "crosswalk_mmpose_test_mpii.json").read_text())}
    for im in named:
        c = cross[im.file_name]
        (p,) = im.persons
        np.testing.assert_allclose(p.extra["head_box"], np.asarray(c["head_rect_x1y1x2y2"]) - 1.0)
        assert p.extra["head_size"] == pytest.approx(c["PCKh_head_size_0.6xdiag"])
        for pt in c["annopoints"]:  # 1-based in the file, 0-based here
            np.testing.assert_allclose(p.body[pt["id"], :2], [pt["x"] - 1.0, pt["y"] - 1.0])
            assert p.body[pt["id"], 2] == (1.0 if pt["is_visible"] == 0 else 2.0)
    # the one validation person whose left hip and left ankle are swapped in MPII's ground truth
    flagged = [p.extra["val_index"] for p in persons if p.extra.get("order_suspect")]
    assert flagged == [247] and not persons[0].extra.get("order_fixed")


@needs_fixtures
def test_mpii_gtvalid_layout_matches(val_raw):
    raw = load_raw("mpii", VAL / "detections_our_format.mat")
    a = {p.extra["val_index"]: p for im in val_raw for p in im.persons}
    b = {p.extra["val_index"]: p for im in raw for p in im.persons}
    assert len(b) == 2958 and sum(bool(im.file_name) for im in raw) == 5
    for k in range(0, 2958, 97):
        lab = a[k].body[:, 2] > 0
        np.testing.assert_array_equal(lab, b[k].body[:, 2] > 0)
        np.testing.assert_allclose(a[k].body[lab, :2], b[k].body[lab, :2], atol=1e-4)
        np.testing.assert_allclose(a[k].extra["head_box"], b[k].extra["head_box"], atol=1e-4)


@needs_fixtures
def test_mpii_json(val_raw):
    path = MMPOSE / "mpii" / "test_mpii.json"
    assert detect_format(path) == "mpii-json"
    samples = load_source("mpii", path, "body-mpii", head_boxes=VAL / "detections.mat")
    assert len(samples) == 5 and all(len(s.annotations) == 1 for s in samples)
    by_name = {im.file_name: im.persons[0] for im in val_raw if im.file_name}
    for s in samples:
        (a,) = s.annotations
        ref = by_name[s.file_name]
        lab = a.keypoints[:, 2] > 0
        np.testing.assert_array_equal(lab, ref.body[:, 2] > 0)
        np.testing.assert_allclose(a.keypoints[lab, :2], ref.body[lab, :2])
        assert a.extra["head_box"] == ref.extra["head_box"] and image_path(s).is_file()
    assert sum((~(s.annotations[0].keypoints[:, 2] > 0)).sum() for s in samples) == 4  # (-1, -1) joints


@needs_fixtures
def test_mpii_for_hand_models(val_raw):
    samples = load_source("mpii", VAL / "detections.mat", "hand-body-nzl")
    km = get_model("hand-body-nzl")
    known = samples[0].known_types
    assert set(np.flatnonzero(known)) == {0, 21, 42, 43, 44, 45}
    s = next(s for s in samples if s.file_name == "005808361.jpg")
    np.testing.assert_allclose(s.annotations[0].keypoints[km.index("right_elbow"), :2], [797.0, 339.0])
    with pytest.raises(UserError, match="annotates no keypoint"):
        load_source("mpii", VAL / "detections.mat", "hand")


def _release_mat(path: Path) -> None:
    """A hand-made miniature of mpii_human_pose_v1_u12_1.mat with the release's irregularities."""
    def points(rows):
        arr = np.zeros((1, len(rows)), dtype=[("x", object), ("y", object), ("id", object), ("is_visible", object)])
        for k, (jid, x, y, vis) in enumerate(rows):
            arr["id"][0, k], arr["x"][0, k], arr["y"][0, k], arr["is_visible"][0, k] = jid, x, y, vis
        return arr

    fields = [("x1", object), ("y1", object), ("x2", object), ("y2", object), ("annopoints", object),
              ("scale", object), ("objpos", object)]
    rects0 = np.zeros((1, 2), dtype=fields)
    full = [(j, 101.0 + j, 201.0 + 2 * j, 1) for j in range(16)]
    full[8] = (8, 109.0, 217.0, np.zeros((0, 0)))  # empty is_visible, as for neck/head in MPII
    full[3] = (3, 104.0, 207.0, "0")  # string visibility
    for name, value in zip(("x1", "y1", "x2", "y2"), (11.0, 21.0, 51.0, 71.0)):
        rects0[name][0, 0] = value
    rects0["annopoints"][0, 0] = {"point": points(full)}
    rects0["scale"][0, 0], rects0["objpos"][0, 0] = 1.5, {"x": 300.0, "y": 200.0}
    for name in ("x1", "y1", "x2", "y2", "annopoints"):  # a person with no joints, only objpos/scale
        rects0[name][0, 1] = np.zeros((0, 0))
    rects0["scale"][0, 1], rects0["objpos"][0, 1] = 2.0, {"x": 400.0, "y": 220.0}
    single_rect = {"x1": 1.0, "y1": 1.0, "x2": 31.0, "y2": 41.0, "scale": 1.0, "objpos": {"x": 5.0, "y": 5.0},
                   "annopoints": {"point": {"id": 15, "x": 60.0, "y": 70.0, "is_visible": "1"}}}
    annolist = np.zeros((1, 4), dtype=[("image", object), ("annorect", object)])
    names = ("000000001.jpg", "000000002.jpg", "000000003.jpg", "000000004.jpg")
    for k, name in enumerate(names):
        annolist["image"][0, k] = {"name": name}
    annolist["annorect"][0, 0] = rects0
    annolist["annorect"][0, 1] = single_rect  # one person: a struct, not an array
    annolist["annorect"][0, 2] = np.zeros((0, 0))  # no people
    annolist["annorect"][0, 3] = {"scale": 3.0, "objpos": {"x": 50.0, "y": 60.0}}  # test image
    single = np.empty((4, 1), dtype=object)
    single[0, 0], single[1, 0], single[2, 0], single[3, 0] = np.array([[2]]), np.array([[1]]), np.zeros((0, 0)), 1
    sio.savemat(str(path), {"RELEASE": {"annolist": annolist, "img_train": np.array([[1, 1, 1, 0]]),
                                        "single_person": single, "act": np.zeros((4, 1))}})


def test_mpii_release_miniature(tmp_path):
    path = tmp_path / "mpii_human_pose_v1_u12_1.mat"
    _release_mat(path)
    assert detect_format(path) == "mpii-mat"
    raw = load_raw("mpii", path)
    assert [im.file_name for im in raw] == ["000000001.jpg", "000000002.jpg", "000000003.jpg"]
    p = raw[0].persons[0]
    np.testing.assert_allclose(p.body[:, 0], 100.0 + np.arange(16) + (np.arange(16) == 8) * 0)
    assert p.body[8].tolist() == [108.0, 216.0, 2.0] and p.body[3, 2] == 1.0 and p.body[0, 2] == 2.0
    assert p.extra["head_box"] == [10.0, 20.0, 50.0, 70.0] and p.extra["objpos"] == [299.0, 199.0]
    assert p.extra["mpii_annorect_idx"] == 0 and p.extra["single_person"] is False
    (empty,) = raw[0].extra["unannotated_people"]
    assert empty["mpii_annorect_idx"] == 1 and empty["scale"] == 2.0 and empty["single_person"] is True
    assert len(raw[1].persons) == 1 and raw[1].persons[0].body[15].tolist() == [59.0, 69.0, 2.0]
    assert raw[2].persons == [] and raw[0].width == 0  # no images on disk
    assert [im.file_name for im in load_raw("mpii", path, split="test")] == ["000000004.jpg"]
    samples = load_source("mpii", path, "body-mpii")
    assert [len(s.annotations) for s in samples] == [1, 1, 0] and samples[2].known_types.all()


def test_hip_ankle_geometry():
    pose = np.asarray(get_model("body-mpii").pose) * 100 + 300
    body = np.c_[pose, np.full(16, 2.0)]
    swapped = body.copy()
    swapped[[3, 5]] = swapped[[5, 3]]
    no_rhip = swapped.copy()
    no_rhip[2] = 0.0
    right = body.copy()
    right[[2, 0]] = right[[0, 2]]
    assert hip_ankle_swapped(np.stack([body, swapped, no_rhip]), "left").tolist() == [False, True, True]
    assert hip_ankle_swapped(np.stack([body, right]), "right").tolist() == [False, True]


# ---- CMU MPII+NZL -------------------------------------------------------------------------------
def _hand(center, scale=10.0):
    pose = np.asarray(get_model("hand").pose) * scale + center
    return np.c_[pose, np.ones(21)].tolist()


def _cmu_tree(root: Path, swap: bool = True) -> Path:
    """Hand-written hand_labels: an MPII frame with two people (one hand missing), an NZSL frame."""
    split = root / "hand_labels" / "manual_train"
    split.mkdir(parents=True)
    pose = np.asarray(get_model("body-mpii").pose) * 60 + [200, 60]
    body = np.c_[pose, np.ones(16)]
    if swap:
        body[[3, 5]] = body[[5, 3]]
    files = {
        "000123456_01_l": dict(hand_pts=_hand((230, 110)), is_left=1, mpii_body_pts=body.tolist(),
                               head_box=[[190, 40], [210, 70]], head_size=30.0, hand_box_center=[230, 105],
                               mpii_image="000123456.jpg", mpii_annorect_idx=0, is_mpii=1),
        "000123456_01_r": dict(hand_pts=_hand((170, 110)), is_left=0, mpii_body_pts=body.tolist(),
                               head_box=[[190, 40], [210, 70]], head_size=30.0, hand_box_center=[170, 105],
                               mpii_image="000123456.jpg", mpii_annorect_idx=0, is_mpii=1),
        "000123456_03_r": dict(hand_pts=_hand((60, 100)), is_left=0, mpii_body_pts=(body - [140, 0, 0]).tolist(),
                               head_box=[50, 40, 70, 70], head_size=30.0, hand_box_center=[60, 95],
                               mpii_image="000123456.jpg", mpii_annorect_idx=2, is_mpii=1),
        "story.flv_000040_l": dict(hand_pts=_hand((150, 150)), is_left=1, head_size=40.0, is_mpii=0),
        "story.flv_000040_r": dict(hand_pts=_hand((100, 150)), is_left=0, head_size=40.0, is_mpii=0),
    }
    for stem, rec in files.items():
        (split / f"{stem}.json").write_text(json.dumps(rec))
        frame = "mpii" if stem.startswith("000") else "nzsl"
        cv2.imwrite(str(split / f"{stem}.jpg"), np.full((240, 320, 3), 90 if frame == "mpii" else 160, np.uint8))
    (split / "story.flv_000040_r.json").write_text(json.dumps({**files["story.flv_000040_r"],
                                                               "hand_pts": [[0, 0, 0]] * 21}))
    return split


def test_cmu_per_hand_tree(tmp_path):
    split = _cmu_tree(tmp_path)
    hand_labels = split.parent
    assert detect_format(hand_labels) == detect_format(split) == "cmu-hands"
    assert detect_format(split / "000123456_01_l.json") == "cmu-hands"
    raw = load_raw("mpii-nzl", hand_labels)
    assert [im.extra["image_key"] for im in raw] == ["000123456", "story.flv_000040"]
    mpii_frame, nzsl = raw
    assert mpii_frame.file_name == "manual_train/000123456_01_l.jpg" \
        and (mpii_frame.width, mpii_frame.height) == (320, 240)
    assert len(mpii_frame.extra["hand_files"]) == 3 and mpii_frame.extra["mpii_image"] == "000123456.jpg"
    assert [p.extra["mpii_annorect_idx"] for p in mpii_frame.persons] == [0, 2]
    first = mpii_frame.persons[0]
    assert {h.side for h in first.hands} == {"left", "right"} and first.extra["head_box"] == [190, 40, 210, 70]
    assert first.extra["order_suspect"] == ["left_hip<->left_ankle"] and first.extra["order_fixed"]
    pose = np.asarray(get_model("body-mpii").pose) * 60 + [200, 60]
    np.testing.assert_allclose(first.body[:, :2], pose)  # repaired
    assert not nzsl.coverage.body[0] and nzsl.coverage.left_hand

    samples = load_source("mpii-nzl", hand_labels, "hand-body-nzl")
    km = get_model("hand-body-nzl")
    s0, s1 = samples
    assert s0.known_types.all() and len(s0.annotations) == 2
    a = s0.annotations[0]
    assert a.extra["mpii_image"] == "000123456.jpg" and a.extra["is_mpii"] is True
    np.testing.assert_allclose(a.keypoints[km.index("left_elbow"), :2], pose[14])
    np.testing.assert_allclose(a.keypoints[0, :2], np.asarray(_hand((230, 110)))[0, :2])
    assert (s0.annotations[1].keypoints[1:21, 2] == 0).all()  # person 3: right hand only (wrist from body)
    assert s1.known_types[:42].all() and not s1.known_types[42:].any()  # NZSL: no body points
    hands = load_source("mpii-nzl", hand_labels, "hand")
    assert [len(s.annotations) for s in hands] == [3, 1]
    assert [a.extra["is_left"] for a in hands[0].annotations] == [True, False, False]
    flag_only = load_raw("mpii-nzl", hand_labels, fix_order=False)[0].persons[0]
    assert "order_fixed" not in flag_only.extra and flag_only.body[3, 1] > flag_only.body[5, 1]
    with pytest.raises(UserError):
        load_source("mpii-nzl", hand_labels, "hand", split="manual_test")


@needs_fixtures
def test_cmu_hands_coco_fixture():
    path = MMPOSE / "panoptic" / "test_panoptic.json"
    assert detect_format(path) == "cmu-hands-coco"
    raw = load_raw("mpii-nzl", path)
    assert len(raw) == 2 and sum(len(im.persons) for im in raw) == 2
    assert sum(len(p.hands) for im in raw for p in im.persons) == 4
    mpii_frame = next(im for im in raw if im.extra["is_mpii"])
    assert mpii_frame.extra["mpii_image"] == "005880453.jpg" and mpii_frame.width == 1280
    assert mpii_frame.extra["hand_files"] == ["005880453_01_l.jpg", "005880453_01_r.jpg"]
    samples = load_source("mpii-nzl", path, "hand-body-nzl")
    assert all(s.known_types[:42].all() and not s.known_types[42:].any() for s in samples)
    assert all(len(s.annotations) == 1 and s.annotations[0].n_labelled == 42 for s in samples)
    hands = load_source("mpii-nzl", path, "hand")
    assert sorted(a.extra["is_left"] for s in hands for a in s.annotations) == [False, False, True, True]
    assert all(a.extra["head_size"] > 0 for s in hands for a in s.annotations)
    with pytest.raises(UserError, match="mpii-nzl"):
        load_source("panoptic", path, "hand")


# ---- Panoptic -----------------------------------------------------------------------------------
def test_panoptic_miniature(tmp_path):
    folder = tmp_path / "hand143_panopticdb"
    (folder / "imgs").mkdir(parents=True)
    entries = []
    for i in range(3):
        rel = f"imgs/{i + 1:08d}.jpg"
        cv2.imwrite(str(folder / rel), np.zeros((60, 80, 3), np.uint8))
        pts = np.asarray(_hand((40, 40), 5.0))
        pts[5, 2] = 0
        entries.append({"img_paths": rel, "img_width": 80, "img_height": 60, "objpos": [40, 40],
                        "joint_self": pts.tolist(), "scale_provided": 0.3, "isValidation": int(i == 2)})
    (folder / "hands_v143_14817.json").write_text(json.dumps({"root": entries}))
    path = folder / "hands_v143_14817.json"
    assert detect_format(path) == "panoptic-v143"
    samples = load_source("panoptic", path, "hand-body-nzl")
    assert len(samples) == 3 and samples[0].file_name == "imgs/00000001.jpg" and image_path(samples[0]).is_file()
    a = samples[0].annotations[0]
    assert a.known[21:42].all() and not a.known[:21].any() and a.keypoints[21 + 5, 2] == 0
    assert samples[0].extra["hands_annotated"] == "right"
    assert len(load_source("panoptic", path, "hand", split="val")) == 1
    with pytest.raises(UserError):
        load_source("panoptic", path, "body-mpii")


# ---- COCO-WholeBody and hand sets ---------------------------------------------------------------
@needs_fixtures
def test_coco_wholebody():
    path = MMPOSE / "coco" / "test_coco_wholebody.json"
    data = json.loads(path.read_text())
    assert detect_format(path) == "coco-wholebody"
    hands = load_source("coco-wholebody", path, "hand")
    n_valid = sum(a["lefthand_valid"] + a["righthand_valid"] for a in data["annotations"])
    assert sum(len(s.annotations) for s in hands) == n_valid == 10
    nzl = load_source("coco-wholebody", path, "hand-body-nzl")
    km = get_model("hand-body-nzl")
    assert len(nzl) == 4 and sum(len(s.annotations) for s in nzl) == 12
    ann = next(a for a in data["annotations"] if a["id"] == 442619)  # right hand only
    inst = next(a for s in nzl for a in s.annotations if a.extra["coco_id"] == 442619)
    body = np.asarray(ann["keypoints"], dtype=float).reshape(17, 3)
    np.testing.assert_allclose(inst.keypoints[km.index("left_elbow"), :2], body[7, :2])
    np.testing.assert_allclose(inst.keypoints[km.index("right_shoulder"), :2], body[6, :2])
    np.testing.assert_allclose(inst.keypoints[21:42, :2], np.asarray(ann["righthand_kpts"]).reshape(21, 3)[:, :2])
    np.testing.assert_allclose(inst.keypoints[0, :2], body[9, :2])  # left hand invalid: wrist from the body
    assert (inst.keypoints[1:21, 2] == 0).all() and inst.known.all()
    fractional = next(a for s in hands for a in s.annotations if a.extra.get("fractional_flags"))
    assert fractional.n_labelled == 21
    mpii = load_source("coco-wholebody", path, "body-mpii")
    assert mpii[0].known_types.sum() == 14 and not mpii[0].known_types[8:10].any()  # pelvis, thorax derived
    derived = 0
    for a in (a for s in mpii for a in s.annotations):
        k = a.keypoints
        if a.visible[2] and a.visible[3]:  # both hips: pelvis is their midpoint
            np.testing.assert_allclose(k[6, :2], (k[2, :2] + k[3, :2]) / 2)
            derived += 1
        else:
            assert not a.visible[6]
        if a.visible[12] and a.visible[13]:
            np.testing.assert_allclose(k[7, :2], (k[12, :2] + k[13, :2]) / 2)
    assert derived > 0


@needs_fixtures
@pytest.mark.parametrize("name,n", [("freihand", 8), ("onehand10k", 4), ("rhd", 3)])
def test_hand_sets(name, n):
    path = MMPOSE / name / f"test_{name}.json"
    assert detect_format(path) == "coco-hand"
    samples = load_source(name, path, "hand")
    assert len(samples) == n and sum(len(s.annotations) for s in samples) == n
    assert all(image_path(s).is_file() and s.width > 0 for s in samples)
    ratios = [proximal_distal_ratio(a.keypoints) for s in samples for a in s.annotations]
    assert np.median([r for r in ratios if r is not None]) > 1.0  # base-first after loading (RHD reversed)
    with pytest.raises(UserError):
        load_source(name, path, "hand-body-nzl")


@needs_fixtures
def test_rhd_is_tip_first_as_shipped():
    path = MMPOSE / "rhd" / "test_rhd.json"
    raw = load_raw("rhd", path, finger_order="base-first")
    ratios = [proximal_distal_ratio(h.keypoints) for im in raw for p in im.persons for h in p.hands]
    assert max(ratios) < 0.9


def test_registry_and_errors(tmp_path):
    assert DATASET_NAMES == ("mpii", "mpii-nzl", "panoptic", "coco-wholebody", "freihand", "onehand10k", "rhd")
    assert {"mpii-mat", "mpii-mat-val", "mpii-json", "cmu-hands", "cmu-hands-coco", "panoptic-v143",
            "coco-wholebody", "coco-hand"} <= set(FORMATS)
    with pytest.raises(UserError, match="unknown dataset"):
        load_source("nope", tmp_path, "hand")
    with pytest.raises(UserError, match="does not exist"):
        detect_format(tmp_path / "missing.json")
    (tmp_path / "body.json").write_text(json.dumps({"images": [], "annotations": [{"keypoints": [0] * 51}]}))
    with pytest.raises(UserError, match="17 keypoints"):
        detect_format(tmp_path / "body.json")
    split = _cmu_tree(tmp_path / "t")
    with pytest.raises(UserError, match="holds"):
        load_source("mpii", split, "hand")
    with pytest.raises(UserError, match="option"):
        load_source("mpii-nzl", split, "hand", finger_order="tip-first")
    assert len(load_source("synthetic-mpii-nzl", split, "hand")) == 2


# ---- overlays -----------------------------------------------------------------------------------
DOC_SOURCES = [  # name, annotations, model, images drawn side by side, crop to the instances
    ("mpii", VAL / "detections.mat", "body-mpii", ["005808361.jpg"], False),
    ("mpii-nzl", MMPOSE / "panoptic" / "test_panoptic.json", "hand-body-nzl",
     ["005880453_01_l.jpg", "ex2_2.flv_000040_l.jpg"], True),
    ("coco-wholebody", MMPOSE / "coco" / "test_coco_wholebody.json", "hand-body-nzl", ["000000197388.jpg"], False),
    ("freihand", MMPOSE / "freihand" / "test_freihand.json", "hand", ["00017620.jpg", "00050180.jpg"], False),
    ("onehand10k", MMPOSE / "onehand10k" / "test_onehand10k.json", "hand", ["1402.jpg", "33.jpg"], False),
    ("rhd", MMPOSE / "rhd" / "test_rhd.json", "hand", ["00111.png", "01111.png"], False),
]


def _side_by_side(images: list[np.ndarray], max_height: int = 300) -> np.ndarray:
    height = min(max_height, max(im.shape[0] for im in images))
    return np.hstack([cv2.resize(im, (max(1, round(im.shape[1] * height / im.shape[0])), height)) for im in images])


@needs_fixtures
@pytest.mark.parametrize("name,path,model,file_names,crop", DOC_SOURCES)
def test_overlays(tmp_path, name, path, model, file_names, crop):
    """Overlays render; with PIFHANDS_DOC_IMAGES=1 they are also written to docs/images/source_<name>.png."""
    by_name = {s.file_name: s for s in load_source(name, path, model)}
    panels = []
    for file_name in file_names:
        sample = by_name[file_name]
        for a in sample.annotations:
            xy = a.keypoints[a.visible, :2]
            assert (xy >= -2).all() and (xy[:, 0] <= sample.width + 2).all() and (xy[:, 1] <= sample.height + 2).all()
        img = render_overlay(sample, max_side=480, crop=crop)
        assert img is not None and max(img.shape[:2]) <= 480
        panels.append(img)
    if os.environ.get("PIFHANDS_DOC_IMAGES"):
        DOC_IMAGES.mkdir(parents=True, exist_ok=True)
        out = DOC_IMAGES / f"source_{name}.png"
        cv2.imwrite(str(out), panels[0] if len(panels) == 1 else _side_by_side(panels),
                    [cv2.IMWRITE_PNG_COMPRESSION, 9])
        assert out.stat().st_size < 300_000


@needs_fixtures
def test_panoptic_layout_overlay(tmp_path):
    """No Panoptic image ships with the fixtures: COCO-WholeBody right hands written as hands_v143 and read back."""
    from pifhands.datasets.layouts import LayoutImage, write_panoptic_hands

    raw = [im for im in load_raw("coco-wholebody", MMPOSE / "coco" / "test_coco_wholebody.json")
           if im.file_name == "000000000785.jpg"]
    images = [LayoutImage(im.file_name, im.width, im.height, im.persons, im.path()) for im in raw]
    path = write_panoptic_hands(images, tmp_path, link="symlink")
    (sample,) = load_source("panoptic", path, "hand-body-nzl")
    want = [p.right_hand for p in raw[0].persons if (p.right_hand[:, 2] > 0).any()]
    assert len(sample.annotations) == len(want) > 0
    for a, w in zip(sample.annotations, want):
        np.testing.assert_allclose(a.keypoints[21:42, :2], np.where(w[:, 2:] > 0, w[:, :2], 0.0), atol=1e-3)
    img = render_overlay(sample, max_side=480, crop=True)
    assert img is not None
    if os.environ.get("PIFHANDS_DOC_IMAGES"):
        cv2.imwrite(str(DOC_IMAGES / "source_panoptic.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])


@needs_fixtures
def test_samples_serialise_to_coco(tmp_path):
    from pifhands.annotations.sample import samples_from_coco, samples_to_coco

    cases = [("mpii", VAL / "detections.mat", "body-mpii"),
             ("mpii-nzl", MMPOSE / "panoptic" / "test_panoptic.json", "hand-body-nzl"),
             ("mpii-nzl", _cmu_tree(tmp_path).parent, "hand"),
             ("coco-wholebody", MMPOSE / "coco" / "test_coco_wholebody.json", "hand-body-nzl"),
             ("rhd", MMPOSE / "rhd" / "test_rhd.json", "hand")]
    for name, path, model in cases:
        samples = load_source(name, path, model)
        back = samples_from_coco(json.loads(json.dumps(samples_to_coco(samples, model))), model)
        assert len(back) == len(samples)
        for a, b in zip(samples, back):
            assert len(a.annotations) == len(b.annotations)
            for x, y in zip(a.annotations, b.annotations):
                np.testing.assert_allclose(x.keypoints, y.keypoints, atol=1e-3)
                np.testing.assert_array_equal(x.known, y.known)



def test_coco_wholebody_invalid_hands_get_no_loss_and_no_crowd(tmp_path):
    """An unannotated hand is not background in training (its box, or the box its arm points
    to, gets no loss), and evaluation does not treat it as a crowd region either."""
    from pifhands.annotations.sample import samples_from_coco, samples_to_coco
    from pifhands.training.augment import AugmentConfig, augment
    from pifhands.annotations.geometry import hflip_sample
    from pifhands.fields.encoder import encode_sample

    body = np.zeros((17, 3))
    body[9] = (60, 100, 2)   # left wrist (COCO order)
    body[7] = (60, 70, 2)    # left elbow
    body[10] = (140, 100, 2)  # right wrist
    right = np.zeros((21, 3))
    right[:, 0] = np.linspace(135, 150, 21)
    right[:, 1] = np.linspace(105, 125, 21)
    right[:, 2] = 2
    ann = {"id": 1, "image_id": 1, "category_id": 1, "iscrowd": 0, "bbox": [40, 20, 120, 180], "area": 21600,
           "keypoints": body.ravel().tolist(), "num_keypoints": 3,
           "lefthand_kpts": [0.0] * 63, "lefthand_valid": False, "lefthand_box": [0, 0, 0, 0],
           "righthand_kpts": right.ravel().tolist(), "righthand_valid": True, "righthand_box": [132, 102, 22, 26],
           "face_kpts": [0.0] * 204, "face_valid": False, "foot_kpts": [0.0] * 18, "foot_valid": False}
    path = tmp_path / "wb.json"
    path.write_text(json.dumps({"images": [{"id": 1, "file_name": "a.jpg", "width": 200, "height": 220}],
                                "annotations": [ann], "categories": [{"id": 1, "name": "person"}]}))
    sample = load_source("coco-wholebody", path, "hand", fmt="coco-wholebody")[0]
    assert len(sample.annotations) == 1 and len(sample.ignore_boxes) == 0  # no crowd region
    assert len(sample.unlabelled_boxes) == 1
    x, y, w, h = sample.unlabelled_boxes[0]
    # elbow (60, 70) -> wrist (60, 100): centred half a forearm beyond the wrist, 1.6 forearms wide
    assert (x + w / 2, y + h / 2) == pytest.approx((60, 115)) and w == pytest.approx(48)
    t = encode_sample(sample)
    assert np.isnan(t.cif_conf[:, round(115 / 8), round(60 / 8)]).all()    # the left hand: no loss
    assert (t.cif_conf[:, 2, 20] == 0).all()                                # background: negative
    assert (t.cif_conf == 1).any()                                           # the right hand: positive
    # the box survives flips, augmentation and the COCO JSON round trip
    flipped = hflip_sample(sample)
    assert flipped.unlabelled_boxes[0][0] == pytest.approx(200 - 1 - x - w)
    _, aug = augment(np.zeros((220, 200, 3), np.uint8), sample, AugmentConfig(base_scale=0.5), np.random.default_rng(0),
                     train=False)
    assert aug.unlabelled_boxes[0][2] == pytest.approx(w * 0.5, rel=0.05)
    back = samples_from_coco(samples_to_coco([sample], "hand"), "hand")[0]
    np.testing.assert_allclose(back.unlabelled_boxes, sample.unlabelled_boxes, atol=1e-3)


# ---- mapping onto a keypoint model by names -------------------------------------------------------
def _user_model(name, keypoints, bones=()):
    """A model the code has not seen, registered so that samples naming it find it."""
    from pifhands.skeletons import from_dict, register

    return register(from_dict({"name": name, "keypoints": list(keypoints), "bones": [list(b) for b in bones],
                      "sigmas": [0.03] * len(keypoints), "pose": [[0.0, float(i)] for i in range(len(keypoints))]}))


def _person_record(coverage=None):
    """One person with distinct, labelled values everywhere: body joint j at (j, 1000), hand joint
    i at (100 + i, 2000) (left) or (200 + i, 2000) (right); the left hand's wrist unlabelled."""
    from pifhands.datasets.records import Coverage, RawHand, RawImage, RawPerson

    body = np.column_stack([np.arange(16), np.full(16, 1000.0), np.full(16, 2.0)])
    hands = []
    for side, x0 in (("left", 100), ("right", 200)):
        kps = np.column_stack([x0 + np.arange(21.0), np.full(21, 2000.0), np.full(21, 2.0)])
        if side == "left":
            kps[0] = 0.0
        hands.append(RawHand(kps, side=side, box=np.array([x0, 2000, 20, 5.0]), area=100.0))
    person = RawPerson(body=body, hands=hands, bbox=np.array([0, 0, 300, 3000.0]), area=9e5)
    coverage = coverage or Coverage(body=Coverage.full_body(), left_hand=True, right_hand=True)
    return RawImage("a.jpg", 400, 3000, [person], coverage)


def test_any_model_of_known_names_is_filled_by_names():
    from pifhands.datasets.mapping import mapping_for, to_samples

    tips = _user_model("tips", ["left_wrist", "left_thumb4", "left_index4", "left_middle4",
                                "right_wrist", "right_little4", "right_ring4", "left_elbow"])
    # the fewest parts that hold every name, the part holding most of the open names first
    assert mapping_for(tips).parts == ("left_hand", "right_hand", "body")
    ann = to_samples([_person_record()], tips, "test")[0].annotations[0]
    # left wrist: not labelled in the hand, so the body's (MPII 15); tips from the hands; elbow from the body (14)
    assert ann.keypoints[:, 0].tolist() == [15, 104, 108, 112, 200, 220, 216, 14] and ann.known.all()
    assert ann.bbox is None  # the instance spans several parts: its box follows from the keypoints
    # a body-only model reads the body alone, with the person's box
    wrists = _user_model("wrists", ["left_wrist", "right_wrist"])
    assert mapping_for(wrists).parts == ("body",)
    ann = to_samples([_person_record()], wrists, "test")[0].annotations[0]
    assert ann.keypoints[:, 0].tolist() == [15, 10] and ann.bbox.tolist() == [0, 0, 300, 3000]
    # one sided hand: that hand's box; plain hand names: one instance per hand
    right = to_samples([_person_record()], _user_model("rt", ["right_index4", "right_wrist"]), "test")[0]
    assert right.annotations[0].bbox.tolist() == [200, 2000, 20, 5]
    plain = to_samples([_person_record()], _user_model("plain", ["little4", "wrist"]), "test")[0]
    assert [a.keypoints[:, 0].tolist() for a in plain.annotations] == [[120, 0], [220, 200]]
    assert [a.extra["is_left"] for a in plain.annotations] == [True, False]


def test_known_types_follow_the_parts_that_hold_each_name():
    from pifhands.datasets.mapping import to_samples
    from pifhands.datasets.records import Coverage

    body_only = Coverage(body=Coverage.full_body())
    tips = _user_model("tips", ["left_wrist", "left_thumb4", "left_elbow"])
    s = to_samples([_person_record(body_only)], tips, "test")[0]
    assert s.known_types.tolist() == [True, False, True]  # the wrist is known through the body
    assert s.annotations[0].keypoints[1].tolist() == [0, 0, 0]
    hands_only = Coverage(left_hand=True, right_hand=True)
    with pytest.raises(UserError, match="annotates no keypoint type"):
        to_samples([_person_record(hands_only)], _user_model("legs", ["left_knee", "right_ankle"]), "test")


def test_names_nobody_holds_are_named_in_the_error():
    from pifhands.datasets.mapping import mapping_for, to_samples
    from pifhands.datasets.records import Coverage

    with pytest.raises(UserError, match="left_toe, chin"):
        mapping_for(_user_model("feet", ["left_toe", "left_ankle", "chin"]))
    with pytest.raises(UserError, match="wrist"):  # plain hand names and a person's joints do not mix
        mapping_for(_user_model("mixed", ["wrist", "left_elbow"]))
    with pytest.raises(UserError, match="no left/right side"):
        to_samples([_person_record(Coverage(unsided_hands=True, left_hand=True))],
                   _user_model("tips", ["left_wrist", "left_thumb4"]), "test")


def test_samples_of_a_larger_model_serve_a_smaller_one_by_names():
    """The synthetic world's hand-body-nzl samples, cut to a 12-joint model by names, equal the
    world's own samples of that model."""
    from dataclasses import asdict

    from pifhands.datasets.mapping import select_keypoints
    from pifhands.synthetic import scene as synthetic

    names = [f"{s}_{j}" for s in ("left", "right")
             for j in ("wrist", "thumb4", "index4", "middle4", "ring4", "little4")]
    tips = _user_model("tips-select", names, [(f"{s}_wrist", f"{s}_thumb4") for s in ("left", "right")])
    full = [s for _, s in synthetic.iter_samples("bench", "val", 3, "hand-body-nzl")]
    direct = [s for _, s in synthetic.iter_samples("bench", "val", 3, tips)]
    cut = select_keypoints(full, tips)
    assert sum(len(s.annotations) for s in direct) > 0
    for a, b in zip(cut, direct):
        assert a.model == b.model == "tips-select" and len(a.annotations) == len(b.annotations)
        for x, y in zip(a.annotations, b.annotations):
            for key, value in asdict(x).items():
                np.testing.assert_array_equal(value, asdict(y)[key], err_msg=key)
    with pytest.raises(UserError, match="left_elbow"):
        select_keypoints(direct, "hand-body-nzl")


# ---- no state between loads -----------------------------------------------------------------------
def test_loads_read_the_files_as_they_are_now(tmp_path):
    """Loads in one process share nothing: files rewritten in place (same mtime) are read anew."""
    def hand_set(x):
        kps = [[x + i, 10.0, 2] for i in range(21)]
        return {"images": [{"id": 1, "file_name": "h.png", "width": 0, "height": 0}],
                "annotations": [{"id": 1, "image_id": 1, "keypoints": sum(kps, []), "bbox": [0, 0, 30, 30]}]}

    def rewrite(path, write):
        stamp = path.stat().st_mtime_ns
        write()
        os.utime(path, ns=(stamp, stamp))

    path, image = tmp_path / "hands.json", tmp_path / "h.png"
    path.write_text(json.dumps(hand_set(1)))
    cv2.imwrite(str(image), np.zeros((40, 50, 3), np.uint8))
    first = load_source("freihand", path, "hand")[0]
    assert detect_format(path) == "coco-hand"  # detection parses this file: nothing may keep it
    rewrite(path, lambda: path.write_text(json.dumps(hand_set(2))))
    rewrite(image, lambda: cv2.imwrite(str(image), np.zeros((60, 70, 3), np.uint8)))
    second = load_source("freihand", path, "hand")[0]
    assert first.annotations[0].keypoints[0, 0] == 1 and second.annotations[0].keypoints[0, 0] == 2
    assert (first.width, first.height) == (50, 40) and (second.width, second.height) == (70, 60)
