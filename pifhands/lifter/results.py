"""Lifted 3D hands in prediction records: `keypoints_3d` from a learned lifter, for every hand of a model.

A model's hands are found from its parts by name (`handzoom.groups`); a hand's side comes from its
part's name (`left...` / `right...`), else from `default_side` (the `hand` model does not say which
hand it is). Each hand is palm-centred on its own: `keypoints_3d` holds x, y, z in mm per keypoint,
relative to that hand's palm centre, at the lifter's assumed hand length (`keypoints_3d_hand_length_mm`);
keypoints outside any hand, and hands without a wrist or middle MCP, are null.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from pifhands.depth.lifting import PriorFn, PriorShape
from pifhands.errors import UserError
from pifhands.handzoom.groups import hand_groups
from pifhands.lifter.checkpoint import LifterBundle, lift_hands
from pifhands.skeletons import KeypointModel, get_model

SIDES = {"right": 1.0, "left": -1.0}


def group_side(part: str, default_side: str) -> float:
    """+1 right, -1 left, from the part's name or the default."""
    named = _named_side(part)
    return SIDES[default_side] if named is None else named


def lift_keypoints(bundle: LifterBundle, model: KeypointModel, keypoints: np.ndarray,
                   default_side: str = "right", hand_length_mm: float | None = None, net=None) -> np.ndarray:
    """(N, K, 3) COCO keypoints (x, y, confidence) of a model -> (N, K, 3) palm-centred mm per hand, NaN elsewhere."""
    if default_side not in SIDES:
        raise UserError(f"hand side must be 'right' or 'left', not {default_side!r}")
    kp = np.asarray(keypoints, dtype=np.float64).reshape(-1, model.n_keypoints, 3)
    out = np.full(kp.shape, np.nan)
    groups = hand_groups(model)
    if not groups:
        raise UserError(f"keypoint model {model.name!r} has no hand (a part with the 21 hand joint names) to lift")
    net = bundle.network() if net is None else net
    for g in groups:
        hand = kp[:, g.index]
        side = np.full(len(kp), group_side(g.part, default_side))
        out[:, g.index] = lift_hands(bundle, hand[..., :2], hand[..., 2] > 0, side, hand_length_mm, net)
    return out


def lift_record(record: dict[str, Any], bundle: LifterBundle, default_side: str = "right",
                hand_length_mm: float | None = None, net=None) -> dict[str, Any]:
    """A copy of a `pifhands predict` record whose annotations gain `keypoints_3d` from the lifter."""
    model = get_model(record["model"])
    anns = record.get("annotations", [])
    length = bundle.hand_length_mm if hand_length_mm is None else hand_length_mm
    if not anns:
        return dict(record)
    kp = np.array([a["keypoints"] for a in anns], dtype=np.float64)
    lifted = lift_keypoints(bundle, model, kp, default_side, length, net)
    new = []
    for a, pts in zip(anns, lifted):
        flat = pts.reshape(-1)
        new.append({**a, "keypoints_3d": [float(v) if np.isfinite(v) else None for v in flat],
                    "keypoints_3d_source": "lifter", "keypoints_3d_frame": "palm-centred",
                    "keypoints_3d_hand_length_mm": float(length)})
    return {**record, "annotations": new}


def _named_side(part: str) -> float | None:
    name = part.lower()
    return next((sign for side, sign in SIDES.items() if name.startswith(side)), None)


def depth_prior(bundle: LifterBundle, hand_length_mm: float | None = None, net=None) -> PriorFn:
    """The lifter as a prior of depth lifting (`depth.lifting.PriorShape`): each hand's palm-centred shape,
    a group per hand; a hand whose part names no side gets both handednesses as candidates (the depth
    readings choose). Models without a hand give no prior."""
    net = bundle.network() if net is None else net

    def prior(model: KeypointModel, keypoints: np.ndarray) -> PriorShape | None:
        groups = hand_groups(model)
        if not groups:
            return None
        group = np.full(model.n_keypoints, -1, dtype=np.int64)
        for g_id, g in enumerate(groups):
            group[g.index] = g_id
        points = np.stack([lift_keypoints(bundle, model, keypoints, side, hand_length_mm, net) for side in SIDES])
        return PriorShape(points=points, group=group)

    return prior
