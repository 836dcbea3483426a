"""The figure of `pifhands show-masks`: one row per keypoint model, one panel per column.

The views come from `pifhands.masking.inspection.strategy_views` (plain data: a `MaskView` per
strategy, an `MpiiView` or None for MPII's complete annotation); this module only draws them.

    >>> rows = [("hand", strategy_views(sample, index, size=(w, h)))]   # doctest: +SKIP
    >>> write_png("masks.png", render(image, rows, panel=240), palette=128)   # doctest: +SKIP
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

import numpy as np

__all__ = ["COLUMNS", "Window", "window_for", "draw_view", "draw_mpii", "render", "write_png"]

#: the figure's columns, in order (as `pifhands.masking.inspection.COLUMNS`)
COLUMNS = ("MPII (complete)", "default", "privileged", "fusion")


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.42, color=(255, 255, 255)) -> None:
    import cv2

    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - th - 3), (x + tw + 2, y + base), (0, 0, 0), -1)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


class Window:
    """The part of the image a panel shows (x0, y0, x1, y1 in pixels) and its zoom f."""

    def __init__(self, box: Sequence[float], f: float) -> None:
        self.x0, self.y0, self.x1, self.y1 = (int(v) for v in box)
        self.f = float(f)
        self.origin = np.array([self.x0, self.y0], dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        return max(1, round((self.x1 - self.x0) * self.f)), max(1, round((self.y1 - self.y0) * self.f))

    def crop(self, image: np.ndarray) -> np.ndarray:
        import cv2

        part = image[self.y0:self.y1, self.x0:self.x1]
        interp = cv2.INTER_AREA if self.f < 1 else cv2.INTER_LINEAR
        if part.dtype == bool:
            return cv2.resize(part.astype(np.uint8), self.size, interpolation=cv2.INTER_NEAREST).astype(bool)
        return cv2.resize(part, self.size, interpolation=interp)

    def rect(self, img: np.ndarray, box: Sequence[float], color: tuple[int, int, int], thickness: int = 1) -> None:
        import cv2

        x, y, w, h = box
        p0 = (int(round((x - self.x0) * self.f)), int(round((y - self.y0) * self.f)))
        p1 = (int(round((x + w - self.x0) * self.f)), int(round((y + h - self.y0) * self.f)))
        cv2.rectangle(img, p0, p1, color, thickness, cv2.LINE_AA)

    def annotations(self, anns: Sequence[Any]) -> list:
        """Copies of the annotations with their keypoints in panel pixels."""
        out = []
        for a in anns:
            b = a.copy()
            b.keypoints[:, :2] = (b.keypoints[:, :2] - self.origin) * self.f
            out.append(b)
        return out


def window_for(image: np.ndarray, rows: Sequence[tuple[str, dict[str, Any]]], panel: int, crop: bool) -> Window:
    """The whole image, or (crop) the region of every annotation and ignore region, padded by a quarter."""
    h, w = image.shape[:2]
    box = [0, 0, w, h]
    if crop:
        pts = []
        for _, views in rows:
            for col in COLUMNS[1:]:
                v = views[col]
                for a in v.sample.annotations:
                    pts.extend(a.keypoints[a.visible, :2])
                for x, y, bw, bh in [*v.ignore_boxes, *v.supervised_boxes]:
                    pts.extend([(x, y), (x + bw, y + bh)])
        if pts:
            pts = np.asarray(pts, dtype=np.float64)
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            pad = 0.25 * float((hi - lo).max()) + 8
            lo, hi = np.maximum(lo - pad, 0), np.minimum(hi + pad, [w, h])
            box = [int(lo[0]), int(lo[1]), int(np.ceil(hi[0])), int(np.ceil(hi[1]))]
    f = panel / max(box[2] - box[0], box[3] - box[1])
    return Window(box, min(f, 4.0))


def draw_view(image: np.ndarray, view: Any, win: Window, title: str) -> np.ndarray:
    """One panel: ignored pixels darkened, ignore boxes outlined (white), supervised boxes (green), annotations."""
    from pifhands.viz.draw import draw_annotations

    out = win.crop(image).copy()
    ign = win.crop(view.ignored)
    out[ign] = (0.3 * out[ign]).astype(np.uint8)
    for box in view.ignore_boxes:
        win.rect(out, box, (255, 255, 255))
    for box in view.supervised_boxes:
        win.rect(out, box, (80, 255, 80))
    out = draw_annotations(out, win.annotations(view.sample.annotations), view.sample.model, mark_occluded=True)
    _text(out, title, (4, 14))
    if view.note:
        _text(out, view.note, (4, out.shape[0] - 6), 0.36)
    _text(out, f"no loss: {100 * ign.mean():.0f}% of this view", (4, 30), 0.36)
    return out


def _people(n: int) -> str:
    return f"{n} person" if n == 1 else f"{n} people"


def draw_mpii(image: np.ndarray, view: Any, win: Window, title: str = "MPII") -> np.ndarray:
    """The MPII panel: every person's body, unannotated ones boxed red, matched ones green."""
    from pifhands.annotations.sample import Annotation
    from pifhands.viz.draw import draw_annotations

    out = win.crop(image)
    if view is None:
        out = (0.5 * out).astype(np.uint8)
        _text(out, "no MPII annotation", (4, 14))
        return out
    anns = []
    for body, box, matched in zip(view.bodies, view.boxes, view.matched):
        if body is not None:
            kps = np.array(body, dtype=np.float64)
            kps[:, :2] = (kps[:, :2] - win.origin) * win.f
            anns.append(Annotation("body-mpii", kps))
        if box is not None:
            win.rect(out, box, (60, 220, 60) if matched else (255, 60, 60), 2)
    out = draw_annotations(out, anns, "body-mpii")
    n = len(view.matched)
    _text(out, f"{title}: {_people(n)}, {n - sum(view.matched)} not in MPII+NZL", (4, 14))
    return out


def render(image: np.ndarray, rows: Sequence[tuple[str, dict[str, Any]]], panel: int = 280,
           crop: bool = False) -> np.ndarray:
    """The figure: one row per (model, views), columns `COLUMNS`, panels of longer side `panel`."""
    if not rows:
        raise ValueError("render needs at least one row of views")
    win = window_for(image, rows, panel, crop)
    grid = []
    for model, views in rows:
        titles = views.get("_titles", {})
        cells = [draw_mpii(image, views["MPII (complete)"], win, titles.get("MPII (complete)", "MPII"))]
        for col in COLUMNS[1:]:
            cells.append(draw_view(image, views[col], win, f"{model}: {titles.get(col, col)}"))
        gap = np.full((cells[0].shape[0], 3, 3), 255, np.uint8)
        row = cells[0]
        for c in cells[1:]:
            row = np.concatenate([row, gap, c], axis=1)
        grid.append(row)
    out = grid[0]
    for r in grid[1:]:
        out = np.concatenate([out, np.full((3, out.shape[1], 3), 255, np.uint8), r], axis=0)
    return out


def write_png(path: str | Path, rgb: np.ndarray, palette: int = 0) -> None:
    """Write an RGB figure as PNG, with an adaptive `palette`-colour palette when palette > 0."""
    from PIL import Image

    im = Image.fromarray(np.ascontiguousarray(rgb))
    if palette > 0:
        im = im.quantize(colors=min(int(palette), 256), method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    im.save(path, optimize=True)
