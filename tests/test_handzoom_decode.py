"""The zoom network's decode: a perfect heatmap (the training target) maps back to the image joint
exactly, through the decode and through the stage's crop and inverse map; a joint is its
heatmap's strongest mode, not the expectation between several."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from pifhands.handzoom import crops
from pifhands.handzoom.config import ZoomConfig
from pifhands.handzoom.network import HandZoomNet, cell_centres, peak
from pifhands.handzoom.stage import HandZoom
from pifhands.handzoom.train import heatmap_targets
from pifhands.skeletons.builtin import HAND_POSE


def _hands(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """n hands (n, 21, 2) in image pixels, rotated, 55-165 px across, and their joint squares."""
    pose = np.asarray(HAND_POSE, dtype=np.float64)
    pose = (pose - pose.mean(0)) / np.ptp(pose, axis=0).max()
    angle = rng.uniform(0, 2 * np.pi, n)
    rot = np.stack([np.stack([np.cos(angle), -np.sin(angle)], -1), np.stack([np.sin(angle), np.cos(angle)], -1)], -2)
    xy = np.einsum("nij,kj->nki", rot, pose) * rng.uniform(55, 165, (n, 1, 1)) + rng.uniform(100, 500, (n, 1, 2))
    squares = np.array([crops.joint_square(h, np.ones(21, bool), 8.0) for h in xy])
    return xy, squares


@pytest.mark.parametrize("crop_size, stride", [(32, 2), (64, 4)])
def test_a_perfect_heatmap_decodes_to_the_image_joint(crop_size, stride):
    """Image joints -> crop -> the training target as the network's heatmap -> decode -> image."""
    config = ZoomConfig(crop_size=crop_size, heatmap_stride=stride, unshuffle=stride // 2,
                        target_sigma=stride / 2)  # the recipe's sigma in cells (1 crop px at stride 2)
    xy, squares = _hands(40, np.random.default_rng(3))
    m = crops.crop_matrices(squares, config.crop_size, config.box_fraction)
    in_crop = torch.as_tensor(crops.apply(m, xy), dtype=torch.float64)
    centres = cell_centres(config.crop_size, config.heatmap_stride).double()
    target = heatmap_targets(in_crop, centres, config.target_sigma)
    n = config.crop_size // stride
    # image pixels, hands up to 165 px: the peak is exact (a Gaussian's log is quadratic); the
    # expectation of a Gaussian sampled at half a cell's sigma is off by up to 0.1 crop px
    for decoded, mean, most in ((peak(target.log(), centres, n, stride), 1e-3, 1e-2), (target @ centres, 0.3, 0.6)):
        error = np.linalg.norm(crops.apply(crops.invert(m), decoded.numpy()) - xy, axis=-1)
        assert error.mean() < mean and error.max() < most, (error.mean(), error.max())


def test_the_stage_maps_a_perfect_heatmap_back_to_the_image_joints():
    """HandZoom.estimate on an image, with a network whose heatmaps are each hand's target (whatever
    the crop shows, so without the mirror test, which tests/test_handzoom.py checks on its own)."""
    config = ZoomConfig(flip_test=False)
    xy, squares = _hands(4, np.random.default_rng(5))
    image = np.zeros((700, 700, 3), np.uint8)
    net = HandZoomNet(config, np.full((21, 2), 16.0)).eval()
    stage = HandZoom(net)
    centres = cell_centres(config.crop_size, config.heatmap_stride).double()
    n = config.crop_size // config.heatmap_stride
    for hand, square in zip(xy, squares):
        m = crops.crop_matrices(square[None], config.crop_size, config.box_fraction)
        target = heatmap_targets(torch.as_tensor(crops.apply(m, hand[None])), centres, config.target_sigma)
        with torch.no_grad():
            net.prior.copy_(target[0].log().reshape(21, n, n).float())
        found, _ = stage.estimate(image, square[None])
        assert np.abs(found[0] - hand).max() < 0.02  # image pixels (float32 network)


def test_peak_takes_the_strongest_mode_and_the_network_reports_it():
    config = ZoomConfig()
    centres = cell_centres(config.crop_size, config.heatmap_stride)
    strong, weak = torch.tensor([[[10.3, 12.8]]]), torch.tensor([[[21.0, 18.0]]])
    p = 0.6 * heatmap_targets(strong, centres, 1.5) + 0.4 * heatmap_targets(weak, centres, 1.5)
    mode = peak(p.log(), centres, 16, config.heatmap_stride)
    mean = p @ centres
    assert float((mode - strong).norm()) < 0.1          # the stronger mode, to a tenth of a pixel
    assert float((mean - strong).norm()) > 4.0          # the expectation lies between the two
    # the network: `xy` is the mode of its heatmaps, `xy_soft` their expectation (what the loss takes)
    net = HandZoomNet(config, np.full((21, 2), 16.0)).eval()
    with torch.no_grad():
        net.prior.copy_(torch.log(p.expand(1, 21, -1).reshape(21, 16, 16) + 1e-12))
        out = net(torch.rand(1, 3, 32, 32))
    torch.testing.assert_close(out["xy"][0], mode[0].expand(21, 2), atol=1e-4, rtol=0)
    torch.testing.assert_close(out["xy_soft"][0], mean[0].expand(21, 2), atol=1e-4, rtol=0)
    soft = HandZoomNet(ZoomConfig(decode="soft"), np.full((21, 2), 16.0)).eval()
    soft.load_state_dict(net.state_dict())
    with torch.no_grad():
        torch.testing.assert_close(soft(torch.rand(1, 3, 32, 32))["xy"], out["xy_soft"], atol=1e-4, rtol=0)
