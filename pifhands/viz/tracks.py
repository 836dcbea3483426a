"""Video overlays: skeletons with their track ids (and their hands' ids), and a frame caption."""
from __future__ import annotations

from typing import Mapping, Sequence

import cv2
import numpy as np

from pifhands.annotations.sample import Annotation
from pifhands.skeletons import KeypointModel
from pifhands.viz.draw import draw_annotations, draw_caption


def _label(out: np.ndarray, text: str, xy: tuple[int, int], base: int) -> None:
    cv2.putText(out, text, xy, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * base, (0, 0, 0), 3 * base, cv2.LINE_AA)
    cv2.putText(out, text, xy, cv2.FONT_HERSHEY_SIMPLEX, 0.45 * base, (255, 255, 0), base, cv2.LINE_AA)


def draw_tracks(image_rgb: np.ndarray, annotations: Sequence[Annotation], ids: Sequence[int],
                hand_ids: Sequence[Mapping[str, int]], model: KeypointModel, caption: str = "") -> np.ndarray:
    """A copy of the frame with the skeletons, `#id` above each instance, `h<id>` at each tracked
    hand's joints (`model.parts`) and `caption` in the corner."""
    out = draw_annotations(image_rgb, annotations, model)
    base = max(1, int(round(min(out.shape[:2]) / 400)))
    for ann, tid, hands in zip(annotations, ids, hand_ids):
        kps = np.asarray(ann.keypoints, dtype=np.float64)
        ok = (kps[:, 2] > 0) & np.isfinite(kps[:, :2]).all(axis=1) & (np.abs(kps[:, :2]) < 1e6).all(axis=1)
        if not ok.any():
            continue
        x, y = kps[ok, 0].min(), kps[ok, 1].min()
        _label(out, f"#{tid}", (int(x), max(12, int(y) - 4)), base)
        for part, hid in hands.items():
            idx = np.asarray(model.parts.get(part, ()), dtype=np.int64)
            sel = idx[ok[idx]] if len(idx) else idx
            if len(sel):
                cx, cy = kps[sel, :2].mean(axis=0)
                _label(out, f"h{hid}", (int(cx) + 6, int(cy)), base)
    return draw_caption(out, caption) if caption else out
