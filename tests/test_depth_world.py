"""The RGB-D synthetic world renders depth consistent with its 3D ground truth."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from pifhands.depth.camera import project
from pifhands.synthetic.config import PRESETS
from pifhands.synthetic.depth import DepthWorldConfig, capsule_depth, generate_rgbd_scene, rgbd_to_sample


def test_capsule_depth_is_the_exact_surface():
    a, b, r = np.array([-40.0, 10.0, 600.0]), np.array([30.0, -20.0, 650.0]), 12.0
    ys, xs = np.mgrid[0:100, 0:100]
    rays = np.stack([(xs.ravel() - 50) / 300.0, (ys.ravel() - 50) / 300.0, np.ones(xs.size)], axis=1)
    t = capsule_depth(rays, a, b, r)
    hit = np.isfinite(t)
    assert 50 < hit.sum() < 9000
    # a hit lies on the surface: distance r from the segment ...
    p = t[hit, None] * rays[hit]
    s = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    dist = np.linalg.norm(p - (a + s[:, None] * (b - a)), axis=1)
    assert np.abs(dist - r).max() < 1e-6
    # ... and nothing of the capsule lies nearer on that ray (sampled points in front are outside)
    q = (t[hit, None] - 0.5) * rays[hit]
    s = np.clip((q - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    assert (np.linalg.norm(q - (a + s[:, None] * (b - a)), axis=1) > r).all()


def test_rgbd_scene_depth_matches_its_3d_ground_truth():
    cfg = replace(PRESETS["bench"], width=240, height=240, people=(1, 1), upper_body_share=1.0,
                  hand_size_upper=(60.0, 80.0))
    rgbd = generate_rgbd_scene(cfg, (5, 0), DepthWorldConfig(hole_share=0.1, noise_mm_at_1m=1.0))
    sample = rgbd_to_sample(rgbd, "hand", 1, "000000.jpg")
    assert sample.annotations
    checked = 0
    for ann in sample.annotations:
        gt = np.asarray(ann.extra["keypoints_3d"])
        occ = np.asarray(ann.extra["keypoints_3d_occluded"]).astype(bool)
        lab = ann.keypoints[:, 2] > 0
        # the 3D ground truth projects onto the 2D ground truth
        assert np.abs(project(gt[lab], rgbd.intrinsics) - ann.keypoints[lab, :2]).max() < 1e-3
        p = ann.extra["person"]
        side = 16 if ann.extra["side"] == "left" else 37
        radius = rgbd.radii_mm[p][side:side + 21]
        xi, yi = np.round(ann.keypoints[:, 0]).astype(int), np.round(ann.keypoints[:, 1]).astype(int)
        show = lab & ~occ
        clean = rgbd.clean_mm[yi[show], xi[show]]
        # where the depth map shows a joint, its surface lies about one radius in front of it
        front = gt[show, 2] - clean
        assert (front > radius[show] - 3.0).mean() > 0.9 and (front < radius[show] + 10.0).all()
        checked += int(show.sum())
    assert checked >= 10
    d = rgbd.depth_mm
    assert abs(np.isnan(d).mean() - 0.1) < 0.01  # the holes asked for (nothing lies beyond the range)
    fine = np.isfinite(d)
    assert np.median(np.abs(d[fine] - rgbd.clean_mm[fine])) < 10.0
