"""Depth lifting with partial 2D: joints missing in 2D are unknowns, not evidence against the ones given;
a wrong reading next to a trusted joint is still dropped, with its reason; `pifhands lift` counts the reasons."""
from __future__ import annotations

import json

import numpy as np

from pifhands.depth.camera import Intrinsics
from pifhands.depth.config import LiftConfig
from pifhands.depth.depth_io import write_depth
from pifhands.depth.lifting import (ACCEPTED, BREAKS_BONE, MEASURED, MISSING, OCCLUDED, PriorShape, lift_keypoints)
from pifhands.skeletons import get_model

INTR = Intrinsics(fx=500.0, fy=500.0, cx=160.0, cy=120.0)
FINGERS = ("index", "middle", "ring", "little")


def _hand(scale=3.0):
    """A flat upright hand over a surface receding 0.5 mm per pixel downwards, with 1 mm noise and 10 % of
    the pixels without a reading: (model, keypoints (1, 21, 3), depth map, each joint's true depth)."""
    km = get_model("hand")
    pose = np.asarray(km.pose) * 40.0 * scale
    kps = np.ones((1, km.n_keypoints, 3))
    kps[0, :, :2] = pose - pose.mean(axis=0) + np.array([160.0, 120.0])
    rng = np.random.default_rng(5)
    yy = np.arange(240, dtype=np.float64)[:, None].repeat(320, axis=1)
    depth = 600.0 + 0.5 * (yy - 120.0) + rng.normal(0.0, 1.0, yy.shape)
    depth[rng.random(depth.shape) < 0.1] = np.nan
    joint_z = 600.0 + 0.5 * (kps[0, :, 1] - 120.0) + np.asarray(km.surface_offset_mm)
    return km, kps, depth, joint_z


def _only(km, kps, keep):
    """The keypoints with all but `keep` (names) missing, written as COCO writes a missing joint: 0, 0, 0."""
    out = kps.copy()
    gone = np.setdiff1d(np.arange(km.n_keypoints), [km.index(n) for n in keep])
    out[0, gone] = 0.0
    return out, gone


def _cover(depth, kps, j, dz, half=4):
    x, y = np.round(kps[0, j, :2]).astype(int)
    depth[y - half:y + half + 1, x - half:x + half + 1] += dz


def test_tips_and_wrist_alone_lift_every_depth_visible_joint():
    km, kps, depth, joint_z = _hand()
    keep = ["wrist"] + [f"{f}4" for f in ("thumb",) + FINGERS]
    given, gone = _only(km, kps, keep)
    res = lift_keypoints(given, depth, INTR, km, LiftConfig())
    idx = [km.index(n) for n in keep]
    assert (res.status[0, idx] == MEASURED).all()
    assert (res.status[0, gone] == MISSING).all() and np.isnan(res.points[0, gone]).all()
    assert np.abs(res.points[0, idx, 2] - joint_z[idx]).max() < 12.0  # a plane: the offsets, scaled


def test_dip_and_mcp_missing_keep_the_fingers_when_the_thumb_is_read_on_an_occluder():
    km, kps, depth, joint_z = _hand()
    # the thumb's last three joints read on something 280 mm in front: their bones come out too short, and
    # what is left of the hand (DIPs and MCPs missing) holds no bone group large enough to show its size
    for j in ("thumb2", "thumb3", "thumb4"):
        _cover(depth, kps, km.index(j), -280.0, half=8)
    keep = [n for n in km.keypoints if not (n[:-1] in FINGERS and n[-1] in "13")]
    given, _ = _only(km, kps, keep)
    res = lift_keypoints(given, depth, INTR, km, LiftConfig())
    fingers = [km.index(n) for n in keep if n[:-1] in FINGERS] + [km.index("wrist")]
    assert np.isin(res.status[0, fingers], ACCEPTED).mean() >= 0.9
    ok = np.isin(res.status[0], ACCEPTED)
    assert np.abs(res.points[0, ok, 2] - joint_z[ok]).max() < 12.0  # none of the occluder readings kept


def test_a_wrong_reading_beside_a_trusted_joint_is_still_dropped_with_its_reason():
    km, kps, depth, joint_z = _hand()
    _cover(depth, kps, km.index("index4"), 700.0, half=6)  # the window sees the wall behind
    _cover(depth, kps, km.index("ring4"), -150.0, half=3)  # something in front of the tip
    keep = [n for n in km.keypoints if not (n[:-1] in FINGERS and n[-1] in "13")]
    given, _ = _only(km, kps, keep)
    res = lift_keypoints(given, depth, INTR, km, LiftConfig())
    assert res.status[0, km.index("index4")] == BREAKS_BONE
    assert res.status[0, km.index("ring4")] == OCCLUDED
    others = [km.index(n) for n in keep if n not in ("index4", "ring4")]
    assert (res.status[0, others] == MEASURED).all()
    # the dropped joints keep a position from their trusted neighbours along the chain
    assert abs(res.points[0, km.index("index4"), 2] - joint_z[km.index("index2")]) < 15.0


def test_a_prior_shape_places_the_dropped_joints_of_a_partial_hand():
    km, kps, depth, joint_z = _hand()
    _cover(depth, kps, km.index("middle4"), -35.0)  # a thin occluder: no chain breaks
    keep = [n for n in km.keypoints if not (n[:-1] in FINGERS and n[-1] in "13")]
    given, gone = _only(km, kps, keep)
    shape = np.zeros((1, 1, km.n_keypoints, 3))
    shape[0, 0, :, 2] = joint_z - 1000.0
    res = lift_keypoints(given, depth, INTR, km, LiftConfig(), prior=PriorShape(shape, np.zeros(km.n_keypoints,
                                                                                                  np.int64)))
    tip = km.index("middle4")
    assert res.status[0, tip] == OCCLUDED
    assert abs(res.points[0, tip, 2] - joint_z[tip]) < 3.0  # from the placed shape, not the occluder
    assert (res.status[0, gone] == MISSING).all()


def test_lift_cli_prints_the_dropped_readings_by_reason(tmp_path, capsys):
    from pifhands.cli.main import main

    km, kps, depth, _ = _hand()
    _cover(depth, kps, km.index("index4"), 700.0, half=6)
    depth[:, 300:] = np.nan
    given = kps.copy()
    given[0, km.index("little4"), :2] = (330.0, 60.0)  # off the depth map's right edge
    (tmp_path / "depth").mkdir()
    write_depth(tmp_path / "depth" / "a.png", np.nan_to_num(depth, nan=0.0))
    pred = tmp_path / "pred.json"
    pred.write_text(json.dumps([{"file_name": "a.jpg", "image_id": 1, "score": 0.9, "model": "hand",
                                 "keypoints": given[0].round(2).ravel().tolist()}]))
    cam = tmp_path / "cam.json"
    cam.write_text(json.dumps({"fx": 500, "fy": 500, "cx": 160, "cy": 120}))
    out = tmp_path / "out.json"
    assert main(["lift", str(pred), "--depth", str(tmp_path / "depth"), "--intrinsics", str(cam), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dropped 2 readings: breaks_bone 1" in text and "no_depth 1" in text
    status = json.loads(out.read_text())[0]["keypoints_3d_status"]
    assert status[km.index("index4")] == "breaks_bone" and status[km.index("little4")] == "no_depth"


def test_the_lifter_prior_takes_partial_hands():
    from pifhands.lifter.network import LifterConfig
    from pifhands.lifter.results import depth_prior
    from pifhands.lifter.train import TrainConfig, train_lifter

    train = TrainConfig(max_steps=3, minutes=1.0, pool=2000, val_hands=64)
    bundle = train_lifter(LifterConfig(kind="graph", hidden=8, blocks=1), train).bundle
    km, kps, depth, joint_z = _hand()
    prior = depth_prior(bundle)
    # the DIPs missing: the lifter still gives the hand a shape (the missing joints' too, unused)
    given, gone = _only(km, kps, [n for n in km.keypoints if not (n[:-1] in FINGERS and n[-1] == "3")])
    shape = prior(km, given)
    assert np.isfinite(shape.points).all()
    _cover(depth, kps, km.index("ring4"), 700.0, half=6)
    res = lift_keypoints(given, depth, INTR, km, LiftConfig(), prior=shape)
    tip = km.index("ring4")
    assert res.status[0, tip] == BREAKS_BONE and np.isfinite(res.points[0, tip]).all()  # placed by the shape
    assert (res.status[0, gone] == MISSING).all()
    # without the middle MCP the lifter gives no shape: the neighbours place the dropped joint instead
    given, gone = _only(km, kps, [n for n in km.keypoints if not (n[:-1] in FINGERS and n[-1] in "13")])
    shape = prior(km, given)
    assert np.isnan(shape.points).all()
    res = lift_keypoints(given, depth, INTR, km, LiftConfig(), prior=shape)
    assert res.status[0, tip] == BREAKS_BONE
    assert abs(res.points[0, tip, 2] - joint_z[km.index("ring2")]) < 15.0


def test_the_realistic_sensor_effects_do_what_they_say():
    from pifhands.synthetic.depth import DepthWorldConfig, sensor

    clean = np.full((60, 80), 3000.0)
    clean[20:40, 30:50] = 1000.0  # a box in front of a wall
    owner = np.zeros((60, 80), np.uint16)
    owner[20:40, 30:50] = 1
    quiet = dict(noise_mm_at_1m=0.0, flying_share=0.0, hole_share=0.0)
    plain = sensor(clean, np.random.default_rng(0), DepthWorldConfig(**quiet), owner)
    assert np.array_equal(plain, clean)  # all off: the clean map
    step = sensor(clean + 0.4, np.random.default_rng(0), DepthWorldConfig(**quiet, quant_mm_at_1m=2.0), owner)
    units = step / (2.0 * ((clean + 0.4) / 1000.0) ** 2)  # steps of 2 mm x (z / 1 m)^2
    assert np.allclose(units, np.round(units)) and not np.allclose(step, clean + 0.4)
    edge = sensor(clean, np.random.default_rng(0), DepthWorldConfig(**quiet, edge_dropout_px=1), owner)
    assert np.isnan(edge[18:22, 40]).all() and np.isfinite(edge[30, 40]) and np.isfinite(edge[16, 40])
    dark = sensor(clean, np.random.default_rng(0), DepthWorldConfig(**quiet, dark_share=1.0, dark_dropout=0.5), owner)
    assert 0.35 < np.isnan(dark[20:40, 30:50]).mean() < 0.65 and np.isfinite(dark[owner == 0]).all()
    moved = sensor(clean, np.random.default_rng(0), DepthWorldConfig(**quiet, misregistration_px=3.0), owner)
    box = np.argwhere(moved == 1000.0)
    shift = box.min(axis=0) - (20, 30)
    assert 1 <= np.hypot(*shift) <= 3.5 and len(box) == 400
