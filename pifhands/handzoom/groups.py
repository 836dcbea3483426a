"""The hands the zoom stage refines: a thin view over the keypoint model's anatomy (`skeletons.anatomy`).

`hand_groups(model)` lists `model.hands()`; `HandGroup` is the anatomy's `Hand` record (`part`,
`side`, `joints` in `hand` order, `elbow`, `index`). The rule that decides which joints form a
hand lives in `skeletons/anatomy.py` alone.
"""
from __future__ import annotations

from pifhands.skeletons import KeypointModel
from pifhands.skeletons.anatomy import Hand

#: one hand of a model (the anatomy's record)
HandGroup = Hand


def hand_groups(model: KeypointModel) -> list[Hand]:
    """The hands of a model, in the order of its parts (empty for a model without hands)."""
    return list(model.hands())
