"""The synthetic world: determinism, ground-truth consistency, the frozen bench preset, crowding."""
from __future__ import annotations

import argparse
import hashlib
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from pifhands.annotations.sample import samples_from_coco
from pifhands.synthetic.scene import (BENCH, GENERATOR_VERSION, MODELS, PRESETS, SceneConfig,
                                      generate_scene, iter_samples, overlap_stats, scene_to_sample)
from pifhands.synthetic.writer import is_complete, write_synthetic
from pifhands.synthetic import hand as sh
from pifhands.synthetic.render import owner_id
from pifhands.skeletons import get_model

BODY = get_model("body-mpii")


@pytest.fixture(scope="module")
def bench_scenes():
    """The first 50 bench validation scenes (the docs state the figures for all 200)."""
    return [generate_scene(BENCH, (BENCH.val_seed, i)) for i in range(50)]


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_write_is_deterministic(tmp_path):
    a = write_synthetic(tmp_path / "a", 3, seed=5, preset="bench", draw=1)
    write_synthetic(tmp_path / "b", 3, seed=5, preset="bench", draw=1)
    write_synthetic(tmp_path / "c", 3, seed=6, preset="bench")
    files_a, files_b, files_c = (_tree_bytes(tmp_path / x) for x in "abc")
    assert files_a == files_b
    assert set(files_a) >= {"images/000000.jpg", "images/000002.jpg", "annotations/hand.json",
                            "annotations/hand-body-nzl.json", "annotations/body-mpii.json",
                            "scene_info.json", "overlays/000000.png"}
    for name in ("images/000000.jpg", "images/000001.jpg", "annotations/hand.json"):
        assert files_a[name] != files_c[name]
    assert a["seed"] == 5 and a["images"] == 3 and a["preset"] == "bench"
    info = json.loads(files_a["scene_info.json"])
    assert info["config"] == BENCH.to_dict()
    assert 0.0 <= info["stats"]["people_overlap_share"] <= 1.0


def test_workers_write_the_same_bytes(tmp_path):
    """Rendering in worker processes gives the files of the in-process loop, byte for byte."""
    from pifhands.synthetic.layouts import write_layout

    serial = write_synthetic(tmp_path / "one", 4, seed=3, preset="bench", draw=1, workers=1)
    parallel = write_synthetic(tmp_path / "two", 4, seed=3, preset="bench", draw=1, workers=2)
    assert serial == parallel
    assert _tree_bytes(tmp_path / "one") == _tree_bytes(tmp_path / "two")
    write_layout(tmp_path / "nzl1", "mpii-nzl", 3, seed=3, preset="bench", draw=1, workers=1)
    write_layout(tmp_path / "nzl2", "mpii-nzl", 3, seed=3, preset="bench", draw=1, workers=2)
    assert _tree_bytes(tmp_path / "nzl1") == _tree_bytes(tmp_path / "nzl2")
    assert not list(tmp_path.rglob("*.tmp"))  # every file was renamed into place


def test_default_workers_spare_small_sets():
    from pifhands.synthetic.parallel import MIN_TASKS_PER_WORKER, default_workers, resolve_workers

    assert resolve_workers(None, MIN_TASKS_PER_WORKER - 1) == 1
    assert resolve_workers(None, 10_000) == default_workers()
    assert resolve_workers(2, 1) == 1 and resolve_workers(2, 5) == 2
    with pytest.raises(ValueError):
        resolve_workers(0, 5)


def _cache_config(tmp_path: Path) -> dict:
    return {"model": "hand", "dataset": "synthetic",
            "data": {"cache_dir": str(tmp_path / "cache"), "synthetic_preset": "bench", "synthetic_seed": None}}


def test_cache_is_keyed_by_generator_version(tmp_path, monkeypatch):
    from pifhands.training import records

    config = _cache_config(tmp_path)
    folder = records.synthetic_cache(config, "train", 2)
    assert folder.name == f"bench-train-2-seedpreset-v{GENERATOR_VERSION}"
    train = records.synthetic_records(config, "train", 2, workers=1)
    assert [Path(p).name for p, _ in train] == ["000000.jpg", "000001.jpg"]
    assert is_complete(folder, 2, preset="bench", split="train")
    assert not is_complete(folder, 3, preset="bench", split="train")
    assert not is_complete(folder, 2, seed=5, preset="bench", split="train")
    monkeypatch.setattr(records, "GENERATOR_VERSION", GENERATOR_VERSION + 1)
    assert records.synthetic_cache(config, "train", 2) != folder
    assert records.synthetic_cache(config, "train", 2).name.endswith(f"-v{GENERATOR_VERSION + 1}")
    from pifhands.synthetic import writer

    monkeypatch.setattr(writer, "GENERATOR_VERSION", GENERATOR_VERSION + 1)
    assert not is_complete(folder, 2, preset="bench", split="train")  # a folder of the old generator


def test_interrupted_render_is_rendered_again(tmp_path, monkeypatch):
    from pifhands.synthetic import writer
    from pifhands.training import records

    config = _cache_config(tmp_path)
    folder = records.synthetic_cache(config, "val", 3)
    complete = records.synthetic_records(config, "val", 3, workers=1)
    want = _tree_bytes(folder)

    def interrupted(out, results):
        (out / "annotations" / "hand.json").write_text("{")  # half a file, as a crash would leave it
        raise KeyboardInterrupt

    monkeypatch.setattr(writer, "_write_annotations", interrupted)
    with pytest.raises(KeyboardInterrupt):
        writer.write_synthetic(folder, 3, preset="bench", split="val", workers=1)
    assert (folder / "images" / "000002.jpg").is_file() and not (folder / writer.INFO_FILE).exists()
    assert not is_complete(folder, 3, preset="bench", split="val")
    monkeypatch.undo()
    again = records.synthetic_records(config, "val", 3, workers=1)
    assert _tree_bytes(folder) == want
    assert [(p, s.image_id, len(s.annotations)) for p, s in again] == [
        (p, s.image_id, len(s.annotations)) for p, s in complete]


def test_public_face():
    import subprocess
    import sys

    import pifhands.synthetic as synthetic

    assert set(synthetic.__all__) >= {"generate_scene", "scene_to_sample", "iter_samples", "write_synthetic",
                                      "write_layout", "PRESETS", "SceneConfig", "GENERATOR_VERSION"}
    for name in synthetic.__all__:
        assert getattr(synthetic, name) is not None
    assert synthetic.write_synthetic is write_synthetic and synthetic.PRESETS is PRESETS
    light = "import sys, pifhands.synthetic; assert 'cv2' not in sys.modules, 'cv2 imported'"
    subprocess.run([sys.executable, "-c", light], check=True)


def test_images_of_a_split_are_independent():
    a = generate_scene(BENCH, (BENCH.val_seed, 0))
    b = generate_scene(BENCH, (BENCH.val_seed, 1))
    c = generate_scene(BENCH, (BENCH.val_seed, 0))
    assert not np.array_equal(a.image, b.image)
    assert np.array_equal(a.image, c.image)
    assert a.image.shape == (641, 641, 3) and a.image.dtype == np.uint8


def test_wrist_is_shared_by_hand_and_body(bench_scenes):
    lw, rw = BODY.index("left_wrist"), BODY.index("right_wrist")
    for scene in bench_scenes:
        for p in scene.people:
            assert p.body.shape == (16, 3) and p.left_hand.shape == (21, 3) and p.right_hand.shape == (21, 3)
            np.testing.assert_array_equal(p.left_hand[0], p.body[lw])
            np.testing.assert_array_equal(p.right_hand[0], p.body[rw])


def test_left_is_the_persons_left(bench_scenes):
    """Facing the camera, the person's left shoulder is on the image's right."""
    ls, rs = BODY.index("left_shoulder"), BODY.index("right_shoulder")
    for scene in bench_scenes:
        for p in scene.people:
            dx = p.body[ls, 0] - p.body[rs, 0]
            assert (dx > 0) == (p.facing == "front")


def test_visibility_follows_image_and_owner_buffer(bench_scenes):
    lw, rw = BODY.index("left_wrist"), BODY.index("right_wrist")
    counts = np.zeros(3, int)
    for scene in bench_scenes:
        h, w = scene.image.shape[:2]
        for i, p in enumerate(scene.people):
            kp = np.concatenate([p.body, p.left_hand, p.right_hand])
            v = kp[:, 2]
            assert set(np.unique(v)) <= {0.0, 1.0, 2.0}
            inside = (kp[:, 0] >= 0) & (kp[:, 0] <= w - 1) & (kp[:, 1] >= 0) & (kp[:, 1] <= h - 1)
            np.testing.assert_array_equal(v == 0, ~inside)
            xi = np.clip(np.round(kp[:, 0]), 0, w - 1).astype(int)
            yi = np.clip(np.round(kp[:, 1]), 0, h - 1).astype(int)
            o = scene.owner[yi, xi]
            part = np.array([0] * 16 + [1] * 21 + [2] * 21)
            accepted = (o == 0) | (o == np.array([owner_id(i, k) for k in part]))
            for wrist, side in ((lw, 1), (rw, 2)):
                accepted[wrist] |= o[wrist] == owner_id(i, side)
            accepted[16], accepted[37] = accepted[lw], accepted[rw]
            np.testing.assert_array_equal(v[inside] == 2, accepted[inside])
            counts += np.bincount(v.astype(int), minlength=3)
            if p.framing == "upper":  # hips and legs below the image
                for name in ("pelvis", "left_hip", "right_hip", "left_ankle"):
                    assert p.body[BODY.index(name), 2] == 0
    assert counts[1] > 0.05 * counts.sum() and counts[2] > 0.4 * counts.sum()


def test_lone_person_is_visible_where_not_behind_own_hands():
    cfg = replace(BENCH, people=(1, 1), upper_body_share=0.0, hands_together_share=0.0, back_facing_share=0.0)
    scene = generate_scene(cfg, (1, 2))
    p = scene.people[0]
    body_v = p.body[:, 2]
    assert (body_v[body_v > 0] == 2).mean() > 0.7


def test_counts_per_model(bench_scenes):
    for scene in bench_scenes[:10]:
        n_people = len(scene.people)
        for model in MODELS:
            km = get_model(model)
            sample = scene_to_sample(scene, model, image_id=7, file_name="x.jpg")
            assert sample.model == km.name and sample.image_id == 7
            for ann in sample.annotations:
                assert ann.keypoints.shape == (km.n_keypoints, 3) and ann.n_labelled > 0
            if model == "hand":
                expected = sum((p.hand(s)[:, 2] > 0).any() for p in scene.people for s in ("left", "right"))
                assert len(sample.annotations) == expected
                for ann in sample.annotations:
                    person = scene.people[ann.extra["person"]]
                    np.testing.assert_array_equal(ann.keypoints, person.hand(ann.extra["side"]))
                    np.testing.assert_allclose(ann.bbox, ann.keypoint_box())
            else:
                assert len(sample.annotations) <= n_people
            if model == "hand-body-nzl":
                for ann in sample.annotations:
                    person = scene.people[ann.extra["person"]]
                    np.testing.assert_array_equal(ann.keypoints[km.index("left_thumb4")], person.left_hand[4])
                    np.testing.assert_array_equal(ann.keypoints[km.index("right_elbow")],
                                                  person.body[BODY.index("right_elbow")])
            if model == "body-mpii":
                for ann in sample.annotations:
                    np.testing.assert_array_equal(ann.keypoints, scene.people[ann.extra["person"]].body)


def test_coco_round_trip(tmp_path):
    write_synthetic(tmp_path, 2, preset="bench", split="val")
    for model in MODELS:
        data = json.loads((tmp_path / "annotations" / f"{model}.json").read_text())
        back = samples_from_coco(data)
        direct = [s for _, s in iter_samples("bench", "val", 2, model)]
        assert [s.image_id for s in back] == [1, 2] and back[0].file_name == "000000.jpg"
        for a, b in zip(back, direct):
            assert len(a.annotations) == len(b.annotations)
            for x, y in zip(a.annotations, b.annotations):
                np.testing.assert_allclose(x.keypoints, y.keypoints, atol=1e-3)
                assert x.extra == y.extra


def test_iter_samples_matches_generate_scene():
    (img, sample), = list(iter_samples(BENCH, "train", 1, "hand", start=4))
    scene = generate_scene(BENCH, (BENCH.train_seed, 4))
    assert np.array_equal(img, scene.image)
    assert sample.image_id == 5 and sample.file_name == "000004.jpg"
    assert len(sample.annotations) == len(scene_to_sample(scene, "hand", 5, "000004.jpg").annotations)


def test_bench_preset_is_frozen():
    """Changing the bench world changes every benchmark figure: do it only on purpose."""
    assert PRESETS["bench"] is BENCH
    assert BENCH.to_dict() == {
        "width": 641, "height": 641, "people": [1, 6], "upper_body_share": 0.5,
        "hand_size_full": [20.0, 56.0], "hand_size_upper": [32.0, 213.0],
        "crowd_exponent": 0.5, "crowd_reference": 2, "overlap_share": 0.5,
        "hands_together_share": 0.3, "hand_reach_share": 0.3, "hands_in_front_share": 0.15,
        "back_facing_share": 0.1, "background_kinds": ["gradient", "noise", "stripes", "tiles"],
        "background_shapes": [0, 20], "distractor_share": 0.3, "lighting": [0.0, 0.45],
        "brightness": [0.7, 1.2], "tint": [0.9, 1.1], "blur_share": 0.3, "blur_sigma": [0.5, 1.5],
        "noise_sigma": [1.0, 7.0], "jpeg_quality": 92, "val_seed": 641, "train_seed": 642,
    }
    assert BENCH.hand_size == (20.0, 213.0)
    assert replace(BENCH, people=(20, 20)).people == (20, 20)


def test_bench_geometry_fingerprint():
    """The keypoint geometry of bench val images 0-2; a change here needs GENERATOR_VERSION bumped
    and the benchmarks' reference figures re-measured."""
    h = hashlib.sha256()
    for i in range(3):
        for p in generate_scene(BENCH, (BENCH.val_seed, i)).people:
            for part in (p.body, p.left_hand, p.right_hand):
                h.update(np.round(part[:, :2], 2).astype(np.float64).tobytes())
    assert GENERATOR_VERSION == 2
    assert h.hexdigest()[:16] == BENCH_FINGERPRINT


BENCH_FINGERPRINT = "3891f1dfac81a4e9"  # GENERATOR_VERSION 2


def _pieces(ann, width: int, height: int, through_outside: bool, margin: float = 4.0) -> int:
    """Pieces of an instance's labelled joints joined by bones whose middle 70 % has a point
    `margin` px inside the image (sampled; independent of synthetic_body.frame_pieces). Bones end
    at labelled joints and, `through_outside`, at out-of-frame joints too (as the encoder has it)."""
    km = get_model(ann.model)
    lab = ann.visible
    ends = ann.bone_ends if through_outside else lab
    parent = list(range(km.n_keypoints))

    def find(i):
        while parent[i] != i:
            i = parent[i]
        return i

    t = np.linspace(0.15, 0.85, 141)[:, None]
    for a, b in km.bones:
        if not (ends[a] and ends[b]):
            continue
        pts = ann.keypoints[a, :2] + t * (ann.keypoints[b, :2] - ann.keypoints[a, :2])
        inside = ((pts >= margin) & (pts <= np.array([width - 1, height - 1]) - margin)).all(axis=1)
        if inside.any():
            parent[find(a)] = find(b)
    return len({find(i) for i in np.flatnonzero(lab)})


def test_no_limb_leaves_the_frame_and_comes_back(bench_scenes):
    """Every instance's labelled joints form one piece through bones whose middle lies in the frame."""
    n_cut = 0
    for scene in bench_scenes:
        h, w = scene.image.shape[:2]
        for model in MODELS:
            for ann in scene_to_sample(scene, model, 1, "x.jpg").annotations:
                assert ann.outside is not None
                np.testing.assert_array_equal(ann.outside, ann.keypoints[:, 2] == 0)  # all unlabelled are out of frame
                # one piece for the encoder, and even without out-of-frame joints (the real layouts)
                assert _pieces(ann, w, h, True) == 1, (scene.seed, model, ann.extra)
                assert _pieces(ann, w, h, False) == 1, (scene.seed, model, ann.extra)
                n_cut += bool(ann.outside.any())
    assert n_cut > 50  # people cut by the border are still common


def test_frame_pieces_counts_a_limb_that_comes_back():
    from pifhands.synthetic.body import frame_pieces

    pts = np.full((58, 2), 50.0)
    body = {n: i for i, n in enumerate(BODY.keypoints)}
    pts[:16] = [[100.0 + 10 * i, 100.0] for i in range(16)]
    pts[16:37] = pts[body["left_wrist"]]
    pts[37:] = pts[body["right_wrist"]]
    assert frame_pieces(pts, 640, 640) == 1
    # right arm: shoulder in, elbow and wrist far out of frame to the left, the hand back in
    pts[body["right_elbow"]] = [-400.0, 100.0]
    pts[body["right_wrist"]] = [-800.0, 100.0]
    pts[37:] = [-800.0, 100.0]
    pts[38:] = [[20.0 + i, 120.0] for i in range(20)]  # the fingers come back into the image
    assert frame_pieces(pts, 640, 640) >= 2
    # a shoulder out of frame with its elbow and hand inside: in-frame links only, two pieces
    pts[body["right_elbow"]], pts[body["right_wrist"]] = [160.0, 250.0], [200.0, 300.0]
    pts[37:] = [200.0, 300.0]
    pts[38:] = [[200.0 + i, 320.0] for i in range(20)]
    assert frame_pieces(pts, 640, 640) == 1
    pts[body["right_shoulder"]] = [-30.0, 100.0]
    assert frame_pieces(pts, 640, 640) == 2


def test_wrists_are_solid(bench_scenes):
    """No two wrists of a scene come closer than a quarter hand length (of the smaller person)."""
    from pifhands.synthetic.body import NOMINAL_BOX_RATIO, WRIST_MIN_GAP

    lw, rw = BODY.index("left_wrist"), BODY.index("right_wrist")
    for scene in bench_scenes:
        wrists = [(p.body[k, :2], p.hand_size / NOMINAL_BOX_RATIO) for p in scene.people for k in (lw, rw)]
        for i in range(len(wrists)):
            for j in range(i + 1, len(wrists)):
                gap = WRIST_MIN_GAP * min(wrists[i][1], wrists[j][1])
                assert np.hypot(*(wrists[i][0] - wrists[j][0])) >= gap - 1e-2


def test_bench_crowding(bench_scenes):
    st = overlap_stats(bench_scenes)
    assert st["images"] == 50
    assert st["people_overlap_share"] >= 0.25
    assert st["hands_touching_share"] >= 0.25
    assert st["hands_ge32_share"] >= 0.5
    assert sum(st["hand_size_hist"]) == st["hands"]
    sizes = [max(np.ptp(p.hand(s)[p.hand(s)[:, 2] > 0, :2], axis=0))
             for sc in bench_scenes for p in sc.people for s in ("left", "right") if (p.hand(s)[:, 2] > 0).any()]
    assert max(sizes) <= 641 / 3 * 1.3 and np.percentile(sizes, 5) >= 10


def test_nominal_hand_size_is_the_mean_box(bench_scenes):
    ratios = []
    for scene in bench_scenes:
        for p in scene.people:
            boxes = [float(np.ptp(p.hand(s)[:, :2], axis=0).max()) for s in ("left", "right")]
            ratios.append(np.mean(boxes) / p.hand_size)
    ratios = np.asarray(ratios)
    assert np.mean(np.abs(ratios - 1) < 0.01) > 0.8  # the rest: scale clamped for extreme poses


def test_finger_poses_within_joint_limits():
    rng = np.random.default_rng(0)
    lo = np.radians([[lo for lo, _ in sh.FINGER_FLEX_LIMITS]] * 4)
    hi = np.radians([[hi for _, hi in sh.FINGER_FLEX_LIMITS]] * 4)
    for _ in range(300):
        flex, abd = sh.sample_finger_pose(rng)
        assert np.all(flex[1:] >= lo - 1e-9) and np.all(flex[1:] <= hi + 1e-9)
        assert np.all(np.abs(abd[1:]) <= np.radians(sh.FINGER_ABDUCTION_LIMITS) + 1e-9)
        t_lo, t_hi = np.radians(sh.THUMB_FLEX_LIMITS).T
        assert np.all(flex[0] >= t_lo - 1e-9) and np.all(flex[0] <= t_hi + 1e-9)
        pts = sh.hand_points(flex, abd)
        # bones keep their lengths whatever the flexion
        assert np.isclose(np.linalg.norm(pts[12] - pts[11]), 0.12)


def test_config_validation():
    with pytest.raises(ValueError):
        SceneConfig(people=(3, 1))
    with pytest.raises(ValueError):
        SceneConfig(overlap_share=1.5)
    with pytest.raises(ValueError):
        SceneConfig(background_kinds=("plasma",))
    assert set(PRESETS) >= {"default", "bench"}


def test_synth_command(tmp_path, capsys):
    from pifhands.cli import synth

    parser = argparse.ArgumentParser()
    synth.register(parser.add_subparsers())
    args = parser.parse_args(["synth", "--out", str(tmp_path), "--images", "2", "--preset", "bench",
                              "--draw", "1"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "touching another hand" in out and "overlapping" in out
    assert (tmp_path / "images" / "000001.jpg").is_file() and (tmp_path / "overlays" / "000000.png").is_file()
    info = json.loads((tmp_path / "scene_info.json").read_text())
    assert info["seed"] == BENCH.val_seed and info["split"] == "val"


def test_draw_annotations_any_model():
    from pifhands.annotations.sample import Annotation
    from pifhands.viz.draw import draw_annotations

    img = np.zeros((100, 120, 3), np.uint8)
    km = get_model("hand")
    kps = np.zeros((km.n_keypoints, 3))
    kps[:, 0] = np.linspace(10, 100, km.n_keypoints)
    kps[:, 1] = 50
    kps[:, 2] = 0.9
    kps[5:, 2] = 0.1  # below the threshold: not drawn
    ann = Annotation("hand", kps, score=0.77)
    out = draw_annotations(img, [ann], "hand", keypoint_threshold=0.5, show_scores=True)
    assert out.shape == img.shape and img.sum() == 0 and out.sum() > 0
    assert out[:, 60:].sum() == 0  # keypoints 5.. and their bones are below the threshold
    out2 = draw_annotations(img[:, :, ::-1], [ann], None)
    assert out2.sum() > out.sum() * 0.5


# ---- the real layouts (pifhands synth --layout) ------------------------------------------------------
@pytest.fixture(scope="module")
def layout_sets(tmp_path_factory):
    """Bench val images 0-3 written in the three real layouts, and the same scenes in memory."""
    from pifhands.synthetic.layouts import iter_layout_scenes, write_layout

    root = tmp_path_factory.mktemp("layouts")
    infos = {layout: write_layout(root / f"synthetic-{layout}", layout, 4, preset="bench", split="val")
             for layout in ("mpii-nzl", "mpii", "panoptic")}
    memory = list(iter_layout_scenes("bench", "val", 4))
    return root, infos, memory


def _expected(scene, model):
    """In-memory ground truth by (person, side) key."""
    return {(a.extra["person"], a.extra.get("side")): a for a in scene_to_sample(scene, model, 1, "x").annotations}


def _same(read, want, keeps_occlusion):
    """Labelled joints, their positions and (where the layout keeps it) their visibility agree."""
    lab = want.keypoints[:, 2] > 0
    np.testing.assert_array_equal(read.keypoints[:, 2] > 0, lab)
    np.testing.assert_allclose(read.keypoints[lab, :2], want.keypoints[lab, :2], atol=1e-3)
    v = np.where(keeps_occlusion, want.keypoints[:, 2], np.where(lab, 2.0, 0.0))
    np.testing.assert_array_equal(read.keypoints[:, 2], v)


def test_mpii_nzl_layout_reads_back(layout_sets):
    from pifhands.datasets.registry import image_path, load_source

    root, infos, memory = layout_sets
    info = infos["mpii-nzl"]
    unannotated = {ls.file_name: ls.unannotated for ls in memory if ls.unannotated}
    assert info["unannotated"] == unannotated and info["unannotated_share"] == 0.4
    assert sum(map(len, unannotated.values())) >= 2
    assert abs(info["unannotated_people"] - 0.4 * info["eligible_people"]) <= 0.5
    on_disk = json.loads((root / "synthetic-mpii-nzl" / "scene_info.json").read_text())
    assert on_disk["unannotated"] == unannotated and on_disk["dataset"] == "synthetic-mpii-nzl"
    folder = root / "synthetic-mpii-nzl" / "hand_labels"
    n_occluded = 0
    for model in MODELS:
        samples = load_source("synthetic-mpii-nzl", folder, model)
        assert [s.extra["image_key"] for s in samples] == [f"{ls.index:06d}" for ls in memory]
        for s, ls in zip(samples, memory):
            assert image_path(s).is_file() and (s.width, s.height) == (641, 641)
            assert s.extra["mpii_image"] == ls.file_name
            expected = _expected(ls.scene, model)
            persons = {a.extra["mpii_annorect_idx"] for a in s.annotations}
            assert persons == set(ls.eligible) - set(ls.unannotated)  # the chosen people have no file at all
            km = get_model(model)
            for a in s.annotations:
                p = a.extra["mpii_annorect_idx"]
                side = None if model != "hand" else ("left" if a.extra["is_left"] else "right")
                want = expected[(p, side)]
                if model == "body-mpii":  # mpii_body_pts keeps occluded / visible
                    _same(a, want, np.ones(16, bool))
                    n_occluded += int((a.keypoints[:, 2] == 1).sum())
                    assert np.allclose(a.extra["head_box"], ls.scene.people[p].head_box, atol=1e-3)
                elif model == "hand":  # hand_pts keeps 'labelled' only
                    _same(a, want, np.zeros(21, bool))
                else:  # hands from hand_pts, elbows and shoulders from mpii_body_pts
                    _same(a, want, np.arange(km.n_keypoints) >= 42)
    assert n_occluded > 0


def test_mpii_layout_annotates_every_body(layout_sets):
    from pifhands.datasets.registry import image_path, load_source

    root, infos, memory = layout_sets
    path = root / "synthetic-mpii" / "annot" / "valid.json"
    assert infos["mpii"]["written"]["annotations"] == "annot/valid.json"
    for model in ("body-mpii", "hand-body-nzl"):
        samples = load_source("synthetic-mpii", path, model)
        assert [s.file_name for s in samples] == [ls.file_name for ls in memory]
        for s, ls in zip(samples, memory):
            assert image_path(s).is_file()
            people = [p for p, person in enumerate(ls.scene.people) if (person.body[:, 2] > 0).any()]
            assert len(s.annotations) == len(people)  # unannotated people of the MPII+NZL twin included
            expected = _expected(ls.scene, model)
            km = get_model(model)
            for a, p in zip(s.annotations, people):
                want = expected[(p, None)].copy()
                if model == "hand-body-nzl":  # MPII annotates the body: wrists, elbows, shoulders
                    want.keypoints[~s.known_types] = 0.0
                _same(a, want, np.zeros(km.n_keypoints, bool))
                if model == "body-mpii":
                    assert np.allclose(a.extra["head_box"], ls.scene.people[p].head_box, atol=1e-3)
    # the twin's images are the MPII+NZL set's images, byte for byte
    nzl = root / "synthetic-mpii-nzl" / "hand_labels" / "manual_test"
    twin = (root / "synthetic-mpii" / "images" / "000001.jpg").read_bytes()
    assert twin == next(nzl.glob("000001_*.jpg")).read_bytes()


def test_panoptic_layout_annotates_every_right_hand(layout_sets):
    from pifhands.datasets.registry import load_source

    root, infos, memory = layout_sets
    path = root / "synthetic-panoptic" / "hand143_panopticdb" / "hands_v143_14817.json"
    from pifhands.synthetic.layouts import PANOPTIC_VAL_FIRST

    by_name = {f"imgs/{ls.index + PANOPTIC_VAL_FIRST:08d}.jpg": ls for ls in memory}
    for model in ("hand", "hand-body-nzl"):
        samples = load_source("synthetic-panoptic", path, model)
        with_right = [name for name, ls in by_name.items()
                      if any((p.right_hand[:, 2] > 0).any() for p in ls.scene.people)]
        assert [s.file_name for s in samples] == with_right
        for s in samples:
            ls = by_name[s.file_name]
            people = [p for p, person in enumerate(ls.scene.people) if (person.right_hand[:, 2] > 0).any()]
            assert len(s.annotations) == len(people)
            expected = _expected(ls.scene, model)
            for a, p in zip(s.annotations, people):
                if model == "hand":
                    _same(a, expected[(p, "right")], np.zeros(21, bool))
                else:
                    want = expected[(p, None)].copy()
                    want.keypoints[~s.known_types] = 0.0  # only right-hand types are known
                    assert s.known_types[21:42].all() and s.known_types.sum() == 21
                    _same(a, want, np.zeros(46, bool))


def test_layouts_are_deterministic_and_prefix_stable(tmp_path):
    from pifhands.synthetic.layouts import iter_layout_scenes, write_layout

    for layout in ("mpii-nzl", "mpii"):
        write_layout(tmp_path / "a" / layout, layout, 2, seed=9, preset="bench")
        write_layout(tmp_path / "b" / layout, layout, 2, seed=9, preset="bench")
    assert _tree_bytes(tmp_path / "a") == _tree_bytes(tmp_path / "b")  # the .mat header included
    write_layout(tmp_path / "c", "mpii-nzl", 4, seed=9, preset="bench")
    write_layout(tmp_path / "c", "mpii-nzl", 2, seed=9, preset="bench")  # a smaller set over a larger one
    assert _tree_bytes(tmp_path / "c") == _tree_bytes(tmp_path / "a" / "mpii-nzl")
    short = [ls.unannotated for ls in iter_layout_scenes("bench", "val", 6, unannotated_share=0.4)]
    long = [ls.unannotated for ls in iter_layout_scenes("bench", "val", 12, unannotated_share=0.4)]
    assert short == long[:6] and sum(map(len, long)) > 0
    none = [ls.unannotated for ls in iter_layout_scenes("bench", "val", 6, unannotated_share=0.0)]
    assert not any(none)
    with pytest.raises(ValueError):
        next(iter_layout_scenes("bench", "val", 1, unannotated_share=1.5))


def test_synth_command_layout(tmp_path, capsys):
    from pifhands.cli import synth
    from pifhands.errors import UserError

    parser = argparse.ArgumentParser()
    synth.register(parser.add_subparsers())
    args = parser.parse_args(["synth", "--out", str(tmp_path / "nzl"), "--images", "2", "--preset", "bench",
                              "--layout", "mpii-nzl", "--unannotated-share", "0.5", "--split", "train"])
    assert args.func(args) == 0
    assert "unannotated people" in capsys.readouterr().out
    info = json.loads((tmp_path / "nzl" / "scene_info.json").read_text())
    assert info["layout"] == "mpii-nzl" and info["unannotated_share"] == 0.5 and info["seed"] == BENCH.train_seed
    assert (tmp_path / "nzl" / "hand_labels" / "manual_train").is_dir()
    args = parser.parse_args(["synth", "--out", str(tmp_path / "m"), "--images", "1", "--layout", "mpii",
                              "--unannotated-share", "0.5"])
    with pytest.raises(UserError):
        args.func(args)


def test_panoptic_train_and_val_share_one_file_without_colliding(tmp_path):
    from pifhands.datasets.registry import load_records
    from pifhands.synthetic.layouts import write_layout

    folder = tmp_path / "synthetic-panoptic"
    write_layout(folder, "panoptic", 3, preset="bench", split="train")
    write_layout(folder, "panoptic", 2, preset="bench", split="val")
    train = load_records("synthetic-panoptic", folder, "hand", split="train")
    val = load_records("synthetic-panoptic", folder, "hand", split="val")
    assert train and val
    assert not {p for p, _ in train} & {p for p, _ in val}
    # writing val again (smaller) replaces only val: train entries and images stay
    write_layout(folder, "panoptic", 1, preset="bench", split="val")
    again = load_records("synthetic-panoptic", folder, "hand", split="train")
    assert [p for p, _ in again] == [p for p, _ in train]
    assert all(Path(p).is_file() for p, _ in again)
    assert len(load_records("synthetic-panoptic", folder, "hand", split="val")) <= len(val)
    assert (folder / "scene_info_train.json").is_file() and (folder / "scene_info_val.json").is_file()
