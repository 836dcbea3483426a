"""The hand zoom stage: hand groups as data, crop geometry, the network's start, learning, merging."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from pifhands.annotations.sample import Annotation, Sample
from pifhands.handzoom import crops
from pifhands.handzoom.bank import build_bank, hand_crops_of_sample
from pifhands.handzoom.config import ZoomConfig
from pifhands.handzoom.groups import hand_groups
from pifhands.handzoom.network import HandZoomNet
from pifhands.handzoom.stage import HandZoom, suppress_duplicates, zoom_state
from pifhands.handzoom.train import draw_batch, random_maps, train_zoom, warp_batch
from pifhands.skeletons import from_dict, get_model
from pifhands.skeletons.builtin import HAND_NAMES, HAND_POSE


def test_hand_groups_are_read_from_the_model_data():
    assert [g.part for g in hand_groups(get_model("hand"))] == ["hand"]
    hbn = get_model("hand-body-nzl")
    left, right = hand_groups(hbn)
    assert hbn.keypoints[left.joints[0]] == "left_wrist" and hbn.keypoints[right.joints[4]] == "right_thumb4"
    assert hbn.keypoints[left.elbow] == "left_elbow" and hbn.keypoints[right.elbow] == "right_elbow"
    assert hand_groups(get_model("body-mpii")) == []
    # a user's model: other prefix, other order, no elbow
    names = [f"l_{n}" for n in reversed(HAND_NAMES)]
    user = from_dict({"name": "user-hand", "keypoints": names, "bones": [[names[0], names[1]]],
                      "sigmas": [0.03] * 21, "pose": [[float(i), 0.0] for i in range(21)],
                      "parts": {"lh": names}})
    (g,) = hand_groups(user)
    assert [user.keypoints[i] for i in g.joints] == [f"l_{n}" for n in HAND_NAMES] and g.elbow is None


@pytest.mark.parametrize("side", [30.0, 200.0])  # enlarged, and shrunk by more than 2x (area path)
def test_crop_maps_points_as_it_moves_pixels(side):
    image = np.zeros((400, 400, 3), np.uint8)
    point = np.array([[213.0, 187.0]])
    image[187, 213] = 255
    if side > 100:  # a blob, so that area averaging keeps a clear maximum
        image[185:190, 211:216] = 255
    square = np.array([[200.0, 190.0, side]])
    m = crops.crop_matrices(square, 64, 0.7)
    crop = crops.cut(image, m, 64)[0, :, :, 0].astype(float)
    expected = crops.apply(m, point[None])[0, 0]
    y, x = np.unravel_index(np.argmax(crop), crop.shape)
    assert abs(x - expected[0]) <= 1.0 and abs(y - expected[1]) <= 1.0
    back = crops.apply(crops.invert(m), crops.apply(m, point[None]))
    np.testing.assert_allclose(back[0], point, atol=1e-9)


def test_batch_warp_moves_pixels_and_joints_alike():
    size, config = 102, ZoomConfig(crop_size=64)
    pts = np.array([[30.0, 40.0], [60, 50], [51, 51], [70, 30]])
    images = torch.zeros(4, 3, size, size)
    for i, (x, y) in enumerate(pts.astype(int)):
        images[i, :, y, x] = 1.0
    m = random_maps(4, config, size, np.random.default_rng(1))
    out = warp_batch(images, m, config.crop_size)
    for i in range(4):
        heat = out[i, 0] - out[i, 0].min()
        idx = int(heat.argmax())
        expected = m[i, :, :2] @ pts[i] + m[i, :, 2]
        assert abs(idx % config.crop_size - expected[0]) <= 1.0 and abs(idx // config.crop_size - expected[1]) <= 1.0


@pytest.mark.parametrize("unshuffle, stride", [(1, 2), (2, 4), (2, 2)])
def test_untrained_network_answers_the_mean_pose(unshuffle, stride):
    config = ZoomConfig(crop_size=64, prior_sigma=6.0, unshuffle=unshuffle, heatmap_stride=stride)
    mean_pose = 20 + 24 * (np.asarray(HAND_POSE) - np.asarray(HAND_POSE).min(0))
    net = HandZoomNet(config, mean_pose).eval()
    with torch.no_grad():
        out = net(torch.rand(3, 3, config.crop_size, config.crop_size))
    # zero-initialised head: every crop gets the prior's soft-argmax, the mean pose
    np.testing.assert_allclose(out["xy"].numpy(), np.broadcast_to(mean_pose, (3, 21, 2)), atol=1.0)
    assert out["log_p"].shape == (3, 21, (64 // stride) ** 2)  # heatmap cells of `stride` crop pixels


def test_unshuffle_settings_are_checked():
    for bad in ({"unshuffle": 3}, {"unshuffle": 2, "heatmap_stride": 1}, {"unshuffle": 2, "heatmap_stride": 3}):
        with pytest.raises(ValueError):
            ZoomConfig(**bad)


def _hand_sample(rng: np.random.Generator, n: int = 3) -> tuple[np.ndarray, Sample]:
    """An image with n drawn hands (a disc per joint, brighter towards the tips) and their labels."""
    import cv2
    image = np.full((160, 160 * n, 3), 60, np.uint8)
    anns = []
    for i in range(n):
        angle = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
        xy = (np.asarray(HAND_POSE) @ rot.T) * 70 + [80 + 160 * i, 80]
        for k, (x, y) in enumerate(xy):
            cv2.circle(image, (int(round(x)), int(round(y))), 3, (40 + 10 * k, 250 - 10 * k, 128), -1)
        anns.append(Annotation("hand", np.column_stack([xy, np.full(21, 2.0)])))
    return image, Sample(image_id=1, file_name="x.png", width=160 * n, height=160, model="hand", annotations=anns)


def test_bank_and_training_learn_joint_positions():
    rng = np.random.default_rng(0)
    records = [_hand_sample(rng) for _ in range(4)]
    config = ZoomConfig(crop_size=32, widths=(8, 16, 32), prior_sigma=3.0, target_sigma=1.0, batch_size=12,
                        rotate_degrees=10.0, lr=0.01, warmup_steps=5)
    bank = build_bank(records, config)
    assert len(bank) == 12 and bank.images.shape[1:] == (52, 52, 3)
    crops_, joints = draw_batch(bank, np.arange(12), config, np.random.default_rng(1), augment=False)

    def error(net: HandZoomNet) -> float:
        with torch.no_grad():
            return float((net(crops_)["xy"] - joints[:, :, :2]).norm(dim=-1).mean())

    start = HandZoomNet(config, bank.mean_pose(config.crop_size)).eval()
    net, run = train_zoom(bank, config, steps=60, seed=0)
    assert run.steps == 60 and run.crops_seen == 60 * 12
    assert error(net) < 0.6 * error(start)
    # a time budget already spent (the crop cutting used the whole share) ends at once, never hangs
    spent, run0 = train_zoom(bank, config, minutes=0.0, seed=0)
    assert run0.steps == 0 and error(spent) == error(start)


def test_hands_without_enough_labels_are_not_crops():
    rng = np.random.default_rng(0)
    image, sample = _hand_sample(rng, 2)
    sample.annotations[1].keypoints[5:, 2] = 0  # 5 labelled joints < min_labelled 6
    images, joints = hand_crops_of_sample(image, sample, ZoomConfig())
    assert len(images) == 1 and joints.shape == (1, 21, 3)


class _FixedZoom(HandZoom):
    """A zoom stage whose network answers given joints (to test the merging rule alone)."""

    def __init__(self, xy: np.ndarray, conf: np.ndarray, **overrides):
        config = ZoomConfig(passes=1, **overrides)
        super().__init__(HandZoomNet(config, np.zeros((21, 2))))
        self._xy, self._conf = xy, conf

    def estimate(self, image, squares):
        return np.repeat(self._xy[None], len(squares), 0), np.repeat(self._conf[None], len(squares), 0)


def test_refine_keeps_identity_and_replaces_weaker_joints_only():
    model = get_model("hand-body-nzl")
    kp = np.zeros((46, 3))
    left, right = hand_groups(model)
    kp[left.index, :2] = np.asarray(HAND_POSE) * 30 + 100
    kp[left.index, 2] = 0.3
    kp[left.index[5], 2] = 0.9                  # one strong scene joint stays
    kp[[42, 44], :2] = [[130, 160], [120, 200]]  # left elbow and shoulder
    kp[[42, 44], 2] = 0.5
    person = Annotation("hand-body-nzl", kp, score=0.4)
    zoom_xy = np.asarray(HAND_POSE) * 30 + 101
    stage = _FixedZoom(zoom_xy, np.full(21, 0.8), score="product", nms_iou=1.0)
    (out,) = stage.refine(np.zeros((300, 300, 3), np.uint8), [person], model)
    new = out.keypoints
    assert np.allclose(new[left.index[:5], :2], zoom_xy[:5]) and np.allclose(new[left.index[:5], 2], 0.8)
    assert np.allclose(new[left.index[5]], kp[left.index[5]])          # the stronger scene joint kept
    assert np.allclose(new[[42, 44]], kp[[42, 44]])                    # arms untouched
    # the right hand had no joints and no wrist: nothing to box, left as it was
    assert np.allclose(new[right.index], 0)
    assert out.score == pytest.approx(np.sqrt(0.4 * new[:, 2].mean()))
    assert np.allclose(person.keypoints, kp)                            # the input is not changed


def test_refine_boxes_a_hand_from_its_forearm():
    model = get_model("hand-body-nzl")
    left, _ = hand_groups(model)
    kp = np.zeros((46, 3))
    kp[left.index[0]] = [100, 100, 0.5]   # only the wrist
    kp[left.elbow] = [100, 160, 0.5]
    seen = []

    class Recording(_FixedZoom):
        def estimate(self, image, squares):
            seen.append(np.array(squares))
            return super().estimate(image, squares)
    stage = Recording(np.asarray(HAND_POSE) * 30 + 100, np.full(21, 0.8))
    stage.refine(np.zeros((300, 300, 3), np.uint8), [Annotation("hand-body-nzl", kp)], model)
    (squares,) = seen
    assert squares.shape == (1, 3)
    assert squares[0, 1] < 100  # moved beyond the wrist, away from the elbow


def test_duplicates_of_one_hand_are_suppressed():
    model = get_model("hand")
    kp = np.column_stack([np.asarray(HAND_POSE) * 40 + 100, np.full(21, 0.9)])
    a = Annotation("hand", kp, score=0.9)
    b = Annotation("hand", kp + [3.0, 2.0, 0], score=0.5)   # a few pixels off: OKS with hand sigmas < 0.5
    far = Annotation("hand", kp + [200, 0, 0], score=0.3)
    kept = suppress_duplicates([b, a, far], model, 0.5)
    assert [k.score for k in kept] == [0.9, 0.3]
    # a person (hand-body-nzl) is never dropped for a hand it shares with a stronger fragment
    hbn = get_model("hand-body-nzl")
    left, _ = hand_groups(hbn)
    person_kp = np.zeros((46, 3))
    person_kp[left.index] = kp
    person_kp[[42, 44]] = [[100, 200, 0.5], [120, 260, 0.5]]
    fragment_kp = np.zeros((46, 3))
    fragment_kp[left.index] = kp
    person = Annotation("hand-body-nzl", person_kp, score=0.3)
    fragment = Annotation("hand-body-nzl", fragment_kp, score=0.8)
    weaker_fragment = Annotation("hand-body-nzl", fragment_kp.copy(), score=0.2)
    kept = suppress_duplicates([person, fragment, weaker_fragment], hbn, 0.5)
    assert [k.score for k in kept] == [0.8, 0.3]


def test_zoom_checkpoint_round_trip_and_predictor(tmp_path):
    from pifhands.inference.predictor import Predictor
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network

    config = ZoomConfig()
    net = HandZoomNet(config, np.random.default_rng(0).uniform(10, 50, (21, 2)))
    with torch.no_grad():
        net.head.bias.normal_()
    state = zoom_state(net, steps=3)
    path = tmp_path / "last.pt"
    save_checkpoint(path, create_network("hand", backbone="compact-tiny"), {"model": "hand"}, hand_zoom=state)
    data = torch.load(path, weights_only=True)
    again = HandZoom.from_checkpoint(data)
    x = torch.rand(2, 3, config.crop_size, config.crop_size)
    with torch.no_grad():
        np.testing.assert_allclose(again.net(x)["xy"].numpy(), net.eval()(x)["xy"].numpy(), atol=1e-5)
    assert Predictor(str(path)).hand_zoom is not None
    assert Predictor(str(path), hand_zoom=False).hand_zoom is None
    # settings given at prediction replace the stored ones (the network stays the checkpoint's)
    assert Predictor(str(path)).hand_zoom.config.passes == config.passes
    assert Predictor(str(path), hand_zoom={"passes": 3}).hand_zoom.config.passes == 3


def test_zoom_passes_on_the_command_line():
    import argparse

    from pifhands.cli.common import add_hand_zoom_argument, hand_zoom_setting

    parser = argparse.ArgumentParser()
    add_hand_zoom_argument(parser)
    assert hand_zoom_setting(parser.parse_args([])) is True
    assert hand_zoom_setting(parser.parse_args(["--zoom-passes", "3"])) == {"passes": 3}
    assert hand_zoom_setting(parser.parse_args(["--no-hand-zoom", "--zoom-passes", "3"])) is False
    assert hand_zoom_setting(parser.parse_args(["--no-zoom-flip"])) == {"flip_test": False}
    with pytest.raises(SystemExit):
        parser.parse_args(["--zoom-passes", "0"])


def test_recipe_section_and_unknown_settings():
    from pifhands.training.recipe import ZoomSettings, default_config

    section = default_config()["hand_zoom"]
    assert ZoomSettings.from_dict(section) == ZoomSettings()
    assert ZoomSettings.from_dict(section).config == ZoomConfig()
    with pytest.raises(ValueError, match="unknown hand_zoom"):
        ZoomConfig.from_dict(section)  # the run's budget keys are the recipe's, not the zoom network's
    with pytest.raises(ValueError, match="unknown hand_zoom"):
        ZoomConfig.from_dict({"crop_sise": 64})
    # a checkpoint of an earlier version stored a setting since retired: still readable
    assert ZoomConfig.from_dict({**ZoomConfig().to_dict(), "nms_oks": 0.6}) == ZoomConfig()
    with pytest.raises(ValueError):
        ZoomConfig(crop_size=63)


def _checkpoint_with_zoom(tmp_path, entry=None):
    from pifhands.network.checkpoint import save_checkpoint
    from pifhands.network.model import create_network
    from pifhands.training import recipe

    path = tmp_path / "last.pt"
    config = recipe.load_recipe("hand")
    entry = zoom_state(HandZoomNet(ZoomConfig(), np.full((21, 2), 16.0))) if entry is None else entry
    save_checkpoint(path, create_network("hand", backbone="compact-tiny"), config, hand_zoom=entry)
    return path


@pytest.mark.parametrize("flag, expected", [([], True), (["--no-hand-zoom"], False)])
def test_eval_uses_the_checkpoints_zoom_unless_told_not_to(tmp_path, flag, expected):
    import json
    from pifhands.cli.main import main

    path = _checkpoint_with_zoom(tmp_path)
    out = tmp_path / "stats.json"
    rc = main(["eval", "--checkpoint", str(path), "--images", "1", "--no-progress", "--output", str(out), *flag])
    assert rc == 0
    assert json.loads(out.read_text())["hand_zoom"] is expected


def test_a_damaged_zoom_entry_is_a_clear_error(tmp_path):
    from pifhands.errors import UserError
    from pifhands.inference.predictor import Predictor

    damaged = {"format": "pifhands-hand-zoom", "format_version": 1, "meta": {"config": {}}}
    path = _checkpoint_with_zoom(tmp_path, damaged)
    with pytest.raises(UserError, match="hand zoom"):
        Predictor(str(path))
    assert Predictor(str(path), hand_zoom=False).hand_zoom is None


def test_zoom_steps_of_a_run_without_time_limit():
    from pifhands.training import recipe
    from pifhands.training.plan import RunPlan

    config = recipe.load_recipe("hand")
    plan = RunPlan.from_recipe(config)
    assert plan.zoom and plan.zoom_budget(0.0, 100).steps == round(100 * 6.0 * 0.35 / 0.65)
    config["train"]["max_minutes"] = 20.0
    assert RunPlan.from_recipe(config).scene_minutes == pytest.approx(13.0)
    assert RunPlan.from_recipe(config).zoom_budget(60.0 * 12.5, 100).minutes == pytest.approx(7.5)
    config["train"]["max_minutes"] = None
    config["hand_zoom"]["steps"] = 7
    assert RunPlan.from_recipe(config).zoom_budget(0.0, 100).steps == 7
    assert not RunPlan.from_recipe(recipe.load_recipe("body-mpii")).zoom  # no hands: no zoom network


@pytest.mark.parametrize("extra, zoomed", [([], True), (["--no-hand-zoom"], False)])
def test_train_stores_the_zoom_network_in_last_pt(tmp_path, extra, zoomed):
    import json
    from pifhands.cli.main import main

    out = tmp_path / "run"
    rc = main(["train", "--model", "hand", "--dataset", "synthetic", "--backbone", "compact-tiny",
               "--train-images", "8", "--val-images", "0", "--crop-size", "65", "--batch-size", "2", "--epochs", "1",
               "--workers", "0", "--threads", "1", "--no-progress", "--out", str(out),
               "--set", f"data.cache_dir={tmp_path / 'cache'}", *extra])
    assert rc == 0
    data = torch.load(out / "last.pt", weights_only=True)
    weights = torch.load(out / "model.pt", weights_only=True)
    assert ("hand_zoom" in data) is zoomed and ("hand_zoom" in weights) is zoomed
    assert sorted(p.name for p in out.glob("*.pt")) == ["last.pt", "model.pt"]  # no separate zoom file
    if zoomed:
        summary = json.loads((out / "hand_zoom.json").read_text())
        assert summary["steps"] == round(4 * 6.0 * 0.35 / 0.65) and summary["hand_crops"] > 0
        assert HandZoom.from_checkpoint(data) is not None


def test_few_found_joints_get_the_box_side_their_forearm_or_scale_expects():
    model = get_model("hand-body-nzl")
    left, _ = hand_groups(model)
    kp = np.zeros((46, 3))
    kp[left.index[0]] = [100, 100, 0.5]      # wrist and thumb base, 4 px apart: a tiny spread
    kp[left.index[1]] = [103, 97, 0.5]
    kp[left.elbow] = [100, 160, 0.5]         # forearm 60 px
    stage = HandZoom(HandZoomNet(ZoomConfig(), np.zeros((21, 2))), sizes={"side_per_forearm": 0.75})
    sq = stage._square(Annotation("hand-body-nzl", kp), left, model.sigmas_array())
    assert sq[2] == pytest.approx(45.0)      # 0.75 x 60, not the 4-px spread
    # without an elbow: the decoder's per-joint scales over the sigmas estimate the instance scale
    hand = get_model("hand")
    (g,) = hand_groups(hand)
    kp = np.zeros((21, 3))
    kp[[0, 1]] = [[100, 100, 0.5], [103, 97, 0.5]]
    scales = list(hand.sigmas_array() * 40.0)
    stage.sizes = {"side_per_scale": 1.25}
    sq = stage._square(Annotation("hand", kp, extra={"scales": scales}), g, hand.sigmas_array())
    assert sq[2] == pytest.approx(50.0)


def test_size_ratios_are_measured_on_the_training_hands():
    from pifhands.handzoom.bank import size_ratios

    rng = np.random.default_rng(0)
    _, sample = _hand_sample(rng, 2)
    ratios = size_ratios([sample])
    expected = np.median([crops.joint_square(a.keypoints[:, :2], np.ones(21, bool), 1.0)[2] / a.scale()
                          for a in sample.annotations])
    assert ratios["side_per_scale"] == pytest.approx(expected, rel=1e-3) and "side_per_forearm" not in ratios


def test_the_mirror_test_maps_heatmaps_back_onto_the_crop():
    """A stand-in network whose heatmap is the crop's brightness per cell: the mirrored crop's
    heatmap, mirrored back, must land on the same cells, so the average keeps one sharp mode."""
    import torch.nn.functional as F

    from pifhands.handzoom.network import cell_centres

    config = ZoomConfig(flip_test=True, passes=1)
    stride, n = config.heatmap_stride, config.crop_size // config.heatmap_stride

    class Brightness(torch.nn.Module):
        centres = cell_centres(config.crop_size, stride)
        joints = HandZoomNet.joints  # the real network's decode of heatmaps

        def forward(self, x):
            cells = F.avg_pool2d(x.mean(1, keepdim=True), stride).flatten(1)  # (B, n * n)
            log_p = torch.log_softmax(40.0 * cells, dim=-1)[:, None].repeat(1, 21, 1)
            return {"log_p": log_p, "visible": torch.zeros(len(x), 21)}

    stage = HandZoom(HandZoomNet(config, np.full((21, 2), 16.0)))
    stage.net = Brightness()
    stage.net.config = config
    x = torch.zeros(1, 3, config.crop_size, config.crop_size)
    x[..., 20:22, 24:26] = 1.0  # a bright spot right of the crop's centre line
    xy, conf = stage._with_mirror(x, stage.net(x))
    np.testing.assert_allclose(xy[0].numpy(), np.tile([[24.5, 20.5]], (21, 1)), atol=0.3)
    assert torch.allclose(conf, torch.full_like(conf, 0.5))
    assert n * stride == config.crop_size
