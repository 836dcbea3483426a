"""Lifted 3D hands in prediction records: `keypoints_3d` from a learned lifter, for every hand of a model.

A model's hands and their sides are its anatomy's (`KeypointModel.hands()`, `skeletons.anatomy`); a
hand without a side takes `default_side` (the `hand` model does not say which hand it is). Each hand is palm-centred on
its own: `keypoints_3d` holds x, y, z in mm per keypoint, relative to that hand's palm centre (the record's frame
`root_relative_mm`, never camera coordinates), at the lifter's assumed hand length (`keypoints_3d_hand_length_mm`);
keypoints outside any hand, and hands without a wrist or middle MCP, are null.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from pifhands.annotations.prediction import ROOT_RELATIVE_MM, ImageRecord
from pifhands.depth.lifting import PriorFn, PriorShape
from pifhands.errors import UserError
from pifhands.lifter.checkpoint import LifterBundle, lift_hands
from pifhands.skeletons import KeypointModel, get_model
from pifhands.skeletons.anatomy import Hand

SIDES = {"right": 1.0, "left": -1.0}


def hand_sign(hand: Hand, default_side: str) -> float:
    """+1 right, -1 left: the hand's side, or the default for a hand without one."""
    return SIDES[hand.side or default_side]


def lift_keypoints(bundle: LifterBundle, model: KeypointModel, keypoints: np.ndarray,
                   default_side: str = "right", hand_length_mm: float | None = None, net=None) -> np.ndarray:
    """(N, K, 3) COCO keypoints (x, y, confidence) of a model -> (N, K, 3) palm-centred mm per hand, NaN elsewhere."""
    if default_side not in SIDES:
        raise UserError(f"hand side must be 'right' or 'left', not {default_side!r}")
    kp = np.asarray(keypoints, dtype=np.float64).reshape(-1, model.n_keypoints, 3)
    out = np.full(kp.shape, np.nan)
    groups = model.hands()
    if not groups:
        raise UserError(f"keypoint model {model.name!r} has no hand (a part with the 21 hand joint names) to lift")
    net = bundle.network() if net is None else net
    for g in groups:
        hand = kp[:, g.index]
        side = np.full(len(kp), hand_sign(g, default_side))
        out[:, g.index] = lift_hands(bundle, hand[..., :2], hand[..., 2] > 0, side, hand_length_mm, net)
    return out


def lift_record(record: ImageRecord | dict[str, Any], bundle: LifterBundle, default_side: str = "right",
                hand_length_mm: float | None = None, net=None) -> ImageRecord | dict[str, Any]:
    """A copy of a prediction record (`annotations.prediction.ImageRecord`, or its JSON object) whose
    detections gain the lifter's `keypoints_3d`, in the frame `root_relative_mm` (each hand about its palm
    centre), with the assumed hand length; given JSON, JSON comes back."""
    if isinstance(record, dict):
        return lift_record(ImageRecord.from_json(record, "record"), bundle, default_side, hand_length_mm, net).to_json()
    length = bundle.hand_length_mm if hand_length_mm is None else hand_length_mm
    if not record.detections:
        return replace(record)
    model = get_model(record.model)
    kp = np.stack([d.keypoints for d in record.detections])
    lifted = lift_keypoints(bundle, model, kp, default_side, length, net)
    return replace(record, detections=[d.with_3d(pts, ROOT_RELATIVE_MM, "lifter", hand_length_mm=float(length),
                                                 decimals=None) for d, pts in zip(record.detections, lifted)])


def depth_prior(bundle: LifterBundle, hand_length_mm: float | None = None, net=None) -> PriorFn:
    """The lifter as a prior of depth lifting (`depth.lifting.PriorShape`): each hand's palm-centred shape,
    a group per hand; a hand whose part names no side gets both handednesses as candidates (the depth
    readings choose). Models without a hand give no prior."""
    net = bundle.network() if net is None else net

    def prior(model: KeypointModel, keypoints: np.ndarray) -> PriorShape | None:
        groups = model.hands()
        if not groups:
            return None
        group = np.full(model.n_keypoints, -1, dtype=np.int64)
        for g_id, g in enumerate(groups):
            group[g.index] = g_id
        points = np.stack([lift_keypoints(bundle, model, keypoints, side, hand_length_mm, net) for side in SIDES])
        return PriorShape(points=points, group=group)

    return prior
