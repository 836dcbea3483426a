"""Depth lifting: the k = 3 fill is seed 002's rule exactly, the window statistic is what it says, a
joint that breaks the skeleton is rejected (or flagged occluded), and every keypoint gets a status."""
from __future__ import annotations

import numpy as np

from pifhands.depth.camera import Intrinsics
from pifhands.depth.config import LiftConfig
from pifhands.depth.lifting import (BREAKS_BONE, FILLED, MEASURED, MISSING, NO_DEPTH, OCCLUDED, OFF_SURFACE, REJECTED,
                                    STATUSES, PriorShape,
                                    ValidPixels, lift_keypoints, place_prior, window_depths)
from pifhands.skeletons import get_model

INTR = Intrinsics(fx=500.0, fy=500.0, cx=160.0, cy=120.0)


def _hand_keypoints(centre=(160.0, 120.0), scale=3.0) -> np.ndarray:
    """A flat upright hand (the model's reference pose) facing the camera, confidence 1."""
    km = get_model("hand")
    pose = np.asarray(km.pose) * 40.0 * scale
    kps = np.ones((1, km.n_keypoints, 3))
    kps[0, :, :2] = pose - pose.mean(axis=0) + np.asarray(centre)
    return kps


def test_k3_fill_equals_brute_force():
    rng = np.random.default_rng(1)
    depth = rng.uniform(400, 900, (60, 80))
    depth[rng.random(depth.shape) < 0.7] = np.nan
    depth[20:40, 30:55] = np.nan  # a large hole: windows inside it are empty
    q = rng.uniform([31, 21], [53, 38], (40, 2))
    mean, _ = ValidPixels(depth).nearest_mean(q, 3)
    rows, cols = np.nonzero(np.isfinite(depth))
    for (x, y), got in zip(q, mean):
        d2 = (cols - x) ** 2 + (rows - y) ** 2
        nearest = np.argsort(d2, kind="stable")[:3]
        assert abs(got - depth[rows[nearest], cols[nearest]].mean()) < 1e-9
    # the same through lift_keypoints: a keypoint in the hole is 'filled' with that mean
    km = get_model("hand")
    kps = np.zeros((1, km.n_keypoints, 3))
    kps[0, 0] = (40.2, 30.6, 1.0)
    # (a lone joint: a fill with no bone to check it counts as no reading unless loose_fill_dropped is off)
    config = LiftConfig(surface_correction=False, max_window_px=2, window=0.1, loose_fill_dropped=False)
    res = lift_keypoints(kps, depth, INTR, km, config)
    rows, cols = np.nonzero(np.isfinite(depth))
    d2 = (cols - 40.2) ** 2 + (rows - 30.6) ** 2
    assert res.status[0, 0] == FILLED
    assert lift_keypoints(kps, depth, INTR, km, LiftConfig(surface_correction=False)).status[0, 0] == NO_DEPTH
    assert abs(res.surface_mm[0, 0] - depth[rows, cols][np.argsort(d2)[:3]].mean()) < 1e-9


def test_window_median_matches_a_hand_computation():
    rng = np.random.default_rng(2)
    depth = rng.uniform(500, 700, (50, 50))
    depth[rng.random(depth.shape) < 0.3] = np.nan
    xy = np.array([[20.3, 30.6], [1.2, 0.4], [48.9, 25.0]])
    half = np.array([2, 3, 1])
    got = window_depths(depth, xy, half, "median")
    for (x, y), h, g in zip(xy, half, got):
        cx, cy = int(round(x)), int(round(y))
        block = depth[max(cy - h, 0):cy + h + 1, max(cx - h, 0):cx + h + 1]
        assert abs(g - np.nanmedian(block)) < 1e-9
    near = window_depths(depth, xy[:1], half[:1], "near", near_band_mm=20.0)
    block = depth[29:34, 18:23]
    vals = block[np.isfinite(block)]
    front = np.percentile(vals, 10)
    assert abs(near[0] - np.median(vals[vals <= front + 20.0])) < 1e-9


def test_surface_correction_and_back_projection():
    km = get_model("hand")
    depth = np.full((240, 320), 600.0)
    kps = _hand_keypoints()
    on = lift_keypoints(kps, depth, INTR, km, LiftConfig())
    off = lift_keypoints(kps, depth, INTR, km, LiftConfig(surface_correction=False))
    assert (on.status == MEASURED).all()
    assert np.allclose(on.points[0, :, 2] - off.points[0, :, 2], km.surface_offset_mm)
    z = on.points[0, :, 2]
    assert np.allclose(on.points[0, :, 0], (kps[0, :, 0] - INTR.cx) * z / INTR.fx)


def test_an_outlier_joint_is_rejected_and_an_occluded_one_flagged():
    km = get_model("hand")
    kps = _hand_keypoints()
    depth = np.full((240, 320), 600.0)
    tip = km.index("index4")
    x, y = np.round(kps[0, tip, :2]).astype(int)
    depth[y - 6:y + 7, x - 6:x + 7] = 1400.0  # a gap: the window sees the wall behind
    mid = km.index("ring2")
    x, y = np.round(kps[0, mid, :2]).astype(int)
    depth[y - 3:y + 4, x - 3:x + 4] = 250.0  # something in front of one joint
    res = lift_keypoints(kps, depth, INTR, km, LiftConfig())
    assert res.status[0, tip] == BREAKS_BONE
    assert res.status[0, mid] == OCCLUDED
    others = np.setdiff1d(np.arange(km.n_keypoints), [tip, mid])
    assert (res.status[0, others] == MEASURED).all()
    # the flagged joints keep a position from their neighbours along the bones
    assert abs(res.points[0, tip, 2] - res.points[0, km.index("index3"), 2]) < 1.0
    assert np.isfinite(res.points[0, mid]).all() and res.points[0, mid, 2] > 590


def test_every_keypoint_gets_a_status():
    km = get_model("hand-body-nzl")
    rng = np.random.default_rng(3)
    depth = rng.normal(800.0, 2.0, (240, 320))
    depth[rng.random(depth.shape) < 0.2] = np.nan
    depth[:, :40] = np.nan
    kps = np.ones((5, km.n_keypoints, 3))
    kps[..., :2] = rng.uniform([-30, -30], [350, 270], (5, km.n_keypoints, 2))
    kps[:, ::7, 2] = 0.0  # not found in 2D
    kps[0, 3, 0] = np.nan
    res = lift_keypoints(kps, depth, INTR, km, LiftConfig())
    assert set(np.unique(res.status)) <= set(range(len(STATUSES)))
    has2d = np.isfinite(kps[..., :2]).all(axis=2) & (kps[..., 2] > 0)
    assert (res.status[~has2d] == MISSING).all() and (res.status[has2d] != MISSING).all()
    # accepted keypoints have a finite 3D point; random 2D positions stretch bones, so many are rejected
    ok = has2d & np.isin(res.status, [MEASURED, FILLED])
    assert ok.any() and np.isfinite(res.points[ok]).all()
    assert np.isin(res.status, [BREAKS_BONE, OFF_SURFACE, NO_DEPTH]).any() and not (res.status == REJECTED).any()
    assert np.isnan(res.points[~has2d]).all()


def _tilted_hand_covered(joint: str, in_front_mm: float):
    """The flat hand over a depth map whose surface recedes by 0.5 mm per pixel downwards (the fingers up,
    nearer), with a small occluder `in_front_mm` in front of one joint: (model, keypoints, depth map,
    the joint's index, each joint's true depth)."""
    km = get_model("hand")
    kps = _hand_keypoints()
    yy = np.arange(240, dtype=np.float64)[:, None].repeat(320, axis=1)
    depth = 600.0 + 0.5 * (yy - 120.0)
    joint_z = 600.0 + 0.5 * (kps[0, :, 1] - 120.0) + np.asarray(km.surface_offset_mm)
    j = km.index(joint)
    x, y = np.round(kps[0, j, :2]).astype(int)
    depth[y - 4:y + 5, x - 4:x + 5] -= in_front_mm
    return km, kps, depth, j, joint_z


def test_a_covered_joint_is_occluded_and_not_read():
    km, kps, depth, tip, _ = _tilted_hand_covered("middle4", 25.0)  # a thin occluder: its reading breaks no bone
    plain = lift_keypoints(kps, depth, INTR, km, LiftConfig())
    assert plain.status[0, tip] == MEASURED
    hidden = np.zeros((1, km.n_keypoints), bool)
    hidden[0, tip] = True
    res = lift_keypoints(kps, depth, INTR, km, LiftConfig(), hidden=hidden)
    assert res.status[0, tip] == OCCLUDED
    assert (res.status[0, np.arange(km.n_keypoints) != tip] == MEASURED).all()
    # its depth is its neighbour's (the only accepted one), not the occluder's
    assert abs(res.points[0, tip, 2] - res.points[0, km.index("middle3"), 2]) < 1e-6


def test_a_prior_shape_flags_a_joint_read_in_front_and_places_it():
    km, kps, depth, tip, joint_z = _tilted_hand_covered("ring4", 35.0)
    assert lift_keypoints(kps, depth, INTR, km, LiftConfig()).status[0, tip] == MEASURED  # no bone breaks
    shape = np.zeros((1, km.n_keypoints, 3))
    shape[0, :, 2] = joint_z - 1000.0  # the true relative depths, any origin
    group = np.zeros(km.n_keypoints, np.int64)
    mirrored = shape.copy()
    mirrored[0, :, 2] = -(joint_z - 1000.0)
    for candidates in (shape[None], np.stack([mirrored, shape])):  # the mirrored candidate must lose
        res = lift_keypoints(kps, depth, INTR, km, LiftConfig(), prior=PriorShape(candidates, group))
        assert res.status[0, tip] == OCCLUDED
        assert (res.status[0, np.arange(km.n_keypoints) != tip] == MEASURED).all()
        assert abs(res.points[0, tip, 2] - joint_z[tip]) < 1.5  # placed by the prior, not by the occluder
    # the threshold: an offset under prior_front_mm stays measured
    res = lift_keypoints(kps, depth, INTR, km, LiftConfig(prior_front_mm=40.0), prior=PriorShape(shape[None], group))
    assert res.status[0, tip] == MEASURED
    # too few accepted joints to place the prior: no judgement
    placed = place_prior(joint_z[None], PriorShape(shape[None], group), np.arange(km.n_keypoints)[None] < 3, 4)
    assert np.isnan(placed).all()
