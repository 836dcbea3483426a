"""Layout writers: write generic person arrays, read them back with the source adapters, same keypoints."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io as sio

from pifhands.datasets.layouts import (LayoutImage, write_cmu_hands, write_mpii_json,
                                       write_mpii_release, write_panoptic_hands)
from pifhands.datasets.registry import detect_format, image_path, load_raw, load_source
from pifhands.skeletons import get_model


def make_person(rng: np.random.Generator, center: tuple[float, float], height: float,
                hands: tuple[bool, bool] = (True, True)) -> dict[str, np.ndarray]:
    """A plausible person: body-mpii reference pose (pelvis = hip midpoint), hands at the wrists."""
    pose = np.asarray(get_model("body-mpii").pose, dtype=np.float64)
    body = np.zeros((16, 3))
    body[:, :2] = (pose - pose.mean(axis=0)) / 1.9 * height + center + rng.normal(0, 0.3, (16, 2))
    body[6, :2] = 0.5 * (body[2, :2] + body[3, :2])
    body[:, 2] = rng.choice([1.0, 2.0], 16, p=[0.2, 0.8])
    hand_pose = np.asarray(get_model("hand").pose, dtype=np.float64)
    out = {"body": body.round(3)}
    for side, wrist, keep in (("left_hand", 15, hands[0]), ("right_hand", 10, hands[1])):
        h = np.zeros((21, 3))
        if keep:
            h[:, :2] = body[wrist, :2] + hand_pose * 0.12 * height * np.array([1 if side == "left_hand" else -1, 1])
            h[:, 2] = 2.0
            h[rng.random(21) < 0.15] = 0.0
            h[0] = [body[wrist, 0], body[wrist, 1], 2.0]
        out[side] = h.round(3)
    return out


def make_images(tmp_path: Path, n: int = 3, seed: int = 0) -> list[LayoutImage]:
    rng = np.random.default_rng(seed)
    images = []
    for i in range(n):
        pixels = np.full((120, 160, 3), 40 * i + 20, np.uint8)
        pixels[::7] = 255
        src = tmp_path / "src" / f"scene{i:03d}.png"
        src.parent.mkdir(parents=True, exist_ok=True)
        import cv2

        cv2.imwrite(str(src), pixels)
        persons = [make_person(rng, (40 + 40 * j, 60), 70, hands=(j != 1, True)) for j in range(3)]
        images.append(LayoutImage(f"scene{i:03d}.jpg", 160, 120, persons, src))
    return images


def _vis(v: np.ndarray) -> np.ndarray:
    return np.where(v > 0, 2.0, 0.0)


def test_cmu_hands_round_trip(tmp_path):
    images = make_images(tmp_path)
    annotated = [[True, False, True]] * 3
    split = write_cmu_hands(images, tmp_path / "out", annotated=annotated, link="hardlink")
    assert split.name == "manual_train" and split.parent.name == "hand_labels"
    assert detect_format(split.parent) == "cmu-hands"
    names = sorted(p.name for p in split.glob("*.json"))
    assert "scene000_01_l.json" in names and "scene000_03_r.json" in names
    assert not any("_02_" in n for n in names)  # person 1 left unannotated
    rec = json.loads((split / "scene000_01_l.json").read_text())
    assert len(rec["hand_pts"]) == 21 and len(rec["mpii_body_pts"]) == 16 and rec["is_left"] == 1
    assert np.asarray(rec["head_box"]).shape == (2, 2) and rec["mpii_annorect_idx"] == 0

    raw = load_raw("mpii-nzl", split.parent)
    assert len(raw) == 3
    for im, src in zip(raw, images):
        assert [p.extra["mpii_annorect_idx"] for p in im.persons] == [0, 2]
        assert len(im.extra["hand_files"]) == 4 and image_path_exists(im)
        for p, j in zip(im.persons, (0, 2)):
            want = src.persons[j]
            np.testing.assert_allclose(p.body, want["body"], atol=1e-3)  # v 1/2 survive in mpii_body_pts
            np.testing.assert_allclose(p.left_hand[:, :2], want["left_hand"][:, :2], atol=1e-3)
            np.testing.assert_array_equal(p.right_hand[:, 2], _vis(want["right_hand"][:, 2]))
            assert "order_suspect" not in p.extra

    samples = load_source("mpii-nzl", split.parent, "hand-body-nzl")
    km = get_model("hand-body-nzl")
    for s, src in zip(samples, images):
        assert s.known_types.all() and len(s.annotations) == 2
        for a, j in zip(s.annotations, (0, 2)):
            want = src.persons[j]
            np.testing.assert_allclose(a.keypoints[21:42, :2], want["right_hand"][:, :2], atol=1e-3)
            np.testing.assert_allclose(a.keypoints[km.index("left_elbow"), :2], want["body"][14, :2], atol=1e-3)
            np.testing.assert_allclose(a.keypoints[km.index("right_shoulder"), :2], want["body"][12, :2], atol=1e-3)
    hands = load_source("mpii-nzl", split.parent, "hand")
    assert sum(len(s.annotations) for s in hands) == 3 * 4
    assert {a.extra["is_left"] for s in hands for a in s.annotations} == {True, False}


def image_path_exists(im) -> bool:
    return all((Path(im.image_root) / f).is_file() for f in im.extra["hand_files"])


def test_mpii_json_round_trip(tmp_path):
    images = make_images(tmp_path)
    path = write_mpii_json(images, tmp_path / "mpii", split="valid")
    assert path.name == "valid.json" and (path.parent / "gt_valid.mat").is_file()
    rows = json.loads(path.read_text())
    assert len(rows) == 9 and set(rows[0]) == {"image", "center", "scale", "joints", "joints_vis"}
    samples = load_source("mpii", path, "body-mpii")
    assert [s.file_name for s in samples] == [im.file_name for im in images]
    for s, src in zip(samples, images):
        assert image_path(s).is_file() and (s.width, s.height) == (160, 120)
        for a, want in zip(s.annotations, src.persons):
            np.testing.assert_allclose(a.keypoints[:, :2], want["body"][:, :2], atol=1e-3)
            np.testing.assert_array_equal(a.keypoints[:, 2], _vis(want["body"][:, 2]))
            assert len(a.extra["head_box"]) == 4 and a.extra["head_size"] > 0


def test_mpii_release_round_trip(tmp_path):
    images = make_images(tmp_path)
    images[0].persons[1]["body"][:] = 0.0  # a person without joints
    path = write_mpii_release(images, tmp_path / "mpii")
    assert detect_format(path) == "mpii-mat"
    raw = load_raw("mpii", path)
    assert len(raw) == 3 and len(raw[0].persons) == 2 and len(raw[0].extra["unannotated_people"]) == 1
    for im, src in zip(raw, images):
        want = [p for p in src.persons if (p["body"][:, 2] > 0).any()]
        for p, w in zip(im.persons, want):
            np.testing.assert_allclose(p.body, w["body"], atol=1e-6)  # is_visible keeps v 1 / 2
    samples = load_source("mpii", path, "hand-body-nzl")
    assert samples[0].known_types.sum() == 6  # wrists, elbows, shoulders


def test_panoptic_round_trip(tmp_path):
    images = make_images(tmp_path)
    path = write_panoptic_hands(images, tmp_path / "out", link="symlink")
    assert path.parent.name == "hand143_panopticdb" and detect_format(path) == "panoptic-v143"
    root = json.loads(path.read_text())["root"]
    assert len(root) == 9 and root[0]["img_paths"] == "imgs/00000001.jpg"
    assert set(root[0]) >= {"img_paths", "joint_self", "objpos", "img_width", "img_height"}
    samples = load_source("panoptic", path, "hand-body-nzl")
    known = samples[0].known_types
    assert known[21:42].all() and not known[:21].any() and not known[42:].any()
    for s, src in zip(samples, images):
        assert image_path(s).is_file() and len(s.annotations) == 3
        for a, w in zip(s.annotations, src.persons):
            np.testing.assert_allclose(a.keypoints[21:42, :2], w["right_hand"][:, :2], atol=1e-3)
            assert (a.keypoints[:21, 2] == 0).all()
    hands = load_source("panoptic", path, "hand")
    assert sum(len(s.annotations) for s in hands) == 9


def test_writers_accept_objects_and_arrays(tmp_path):
    class Person:  # the synthetic generator's interface
        def __init__(self, d):
            self.body, self.left_hand, self.right_hand = d["body"], d["left_hand"], d["right_hand"]

    rng = np.random.default_rng(3)
    img = LayoutImage("a.jpg", 100, 80, [Person(make_person(rng, (50, 40), 60))],
                      np.zeros((80, 100, 3), np.uint8))
    split = write_cmu_hands([img], tmp_path)
    assert len(list(split.glob("*.jpg"))) == 2
    s = load_source("mpii-nzl", split, "hand")
    assert s[0].width == 100 and len(s[0].annotations) == 2
    m = sio.loadmat(str(write_mpii_release([img], tmp_path / "m")), struct_as_record=False, squeeze_me=True)
    assert m["RELEASE"].annolist.image.name == "a.jpg"


@pytest.mark.parametrize("link", ["copy", "hardlink", "symlink"])
def test_link_modes(tmp_path, link):
    images = make_images(tmp_path, n=1)
    split = write_cmu_hands(images, tmp_path / link, link=link)
    jpgs = sorted(split.glob("*.jpg"))
    assert len(jpgs) == 5 and all(j.stat().st_size == jpgs[0].stat().st_size for j in jpgs)
