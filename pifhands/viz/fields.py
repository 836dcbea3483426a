"""The fields debugger: a network's CIF/CAF fields beside the targets it was trained on.

    >>> from pifhands.training.field_views import training_view
    >>> view = training_view(net, image, sample, augment_config, field_config, seed=3)   # doctest: +SKIP
    >>> render_cif_panel(view, view.model.index("wrist"), "cif_wrist.png")            # doctest: +SKIP

A `FieldsView` holds one training sample after augmentation (image and annotations), its
targets (`pifhands.fields.encoder.encode_sample`) and the network's decoded fields for the very
same augmented image. Panels (PNG, matplotlib's Agg canvas, no global state changed):

- `render_cif_panel(view, k, path)`: for keypoint type k, (1) the augmented image with that
  type's ground truth and the sample's ignore regions, (2) the target with its mask: positive
  cells white, negative black, ignored red, (3) the predicted confidence, (4) regression
  vectors: from each target-positive cell to its keypoint (green) and from each confident
  predicted cell to the predicted position (orange), with the predicted spread b as a circle,
  (5) predicted against target scale at the positive cells.
- `render_caf_panel(view, b, path)`: the same for bone b, with vectors to both bone ends
  (green/blue targets, orange/magenta predictions) and both ends' scales.
- `render_overview(view, path, "cif" | "caf")`: target-with-mask and predicted confidence of
  every type (or bone) side by side, one small tile each.

Cell (i, j) is drawn at pixel (j·stride, i·stride), so fields and image overlay exactly.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pifhands.annotations.sample import Sample
from pifhands.skeletons import KeypointModel
from pifhands.viz.figure import new_figure, save_figure

POSITIVE = (1.0, 1.0, 1.0)
NEGATIVE = (0.08, 0.08, 0.1)
IGNORED = (0.85, 0.15, 0.15)
#: predicted cells above this confidence (and the top ones) get a regression vector
VECTOR_CONFIDENCE = 0.3
MAX_VECTORS = 60


@dataclass
class FieldsView:
    """One augmented training sample with its targets and the network's decoded fields."""

    image: np.ndarray          # (H, W, 3) uint8, the network input
    sample: Sample             # the augmented annotations
    targets: Any               # pifhands.fields.encoder.Targets
    cif: np.ndarray            # (K, 5, h, w) decoded
    caf: np.ndarray            # (B, 9, h, w) decoded
    stride: int
    model: KeypointModel
    description: str = ""

    @property
    def grid(self) -> tuple[int, int]:
        return self.cif.shape[2:]


def state_image(conf: np.ndarray) -> np.ndarray:
    """(H, W, 3) float RGB of a target confidence map: positive, negative, ignored (NaN) colours."""
    out = np.empty(conf.shape + (3,), dtype=np.float32)
    out[:] = NEGATIVE
    out[np.isnan(conf)] = IGNORED
    pos = np.nan_to_num(conf, nan=0.0) > 0.5
    out[pos] = POSITIVE
    return out


def state_counts(conf: np.ndarray) -> dict[str, int]:
    finite = np.isfinite(conf)
    return {"positive": int((finite & (conf > 0.5)).sum()), "negative": int((finite & (conf <= 0.5)).sum()),
            "ignored": int((~finite).sum())}


def safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "x"


# ---- drawing helpers ---------------------------------------------------------------------------------
def _figure(width: float, height: float, dpi: int = 80):
    return new_figure(width, height, dpi)


def _extent(view: FieldsView) -> tuple[float, float, float, float]:
    gh, gw = view.grid
    s = view.stride
    return (-s / 2, (gw - 1) * s + s / 2, (gh - 1) * s + s / 2, -s / 2)


def _image_axes(ax, view: FieldsView, alpha: float = 1.0) -> None:
    h, w = view.image.shape[:2]
    ax.imshow(view.image, alpha=alpha, extent=(-0.5, w - 0.5, h - 0.5, -0.5), interpolation="nearest")
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def _ignore_regions(ax, view: FieldsView) -> None:
    from matplotlib.patches import Rectangle

    for x, y, w, h in view.sample.ignore_boxes:
        ax.add_patch(Rectangle((x, y), w, h, fill=False, edgecolor="red", linestyle="--", linewidth=1.0))
    mask = view.sample.ignore_mask
    if mask is not None and np.asarray(mask).any():
        h, w = view.image.shape[:2]
        overlay = np.zeros((h, w, 4), dtype=np.float32)
        overlay[np.asarray(mask, dtype=bool)] = (1.0, 0.0, 0.0, 0.35)
        ax.imshow(overlay, extent=(-0.5, w - 0.5, h - 0.5, -0.5), interpolation="nearest")


def _color(hexcolor: str) -> tuple[float, float, float]:
    h = hexcolor.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4))


def _confident_cells(conf: np.ndarray, threshold: float = VECTOR_CONFIDENCE, limit: int = MAX_VECTORS):
    """(i, j) of the cells whose predicted confidence exceeds `threshold`, strongest first, at most `limit`."""
    flat = np.flatnonzero(conf > threshold)
    if len(flat) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    flat = flat[np.argsort(-conf.reshape(-1)[flat], kind="stable")][:limit]
    return np.divmod(flat, conf.shape[1])


def _conf_axes(ax, view: FieldsView, conf: np.ndarray, title: str) -> Any:
    _image_axes(ax, view, alpha=0.35)
    im = ax.imshow(conf, cmap="viridis", vmin=0.0, vmax=1.0, alpha=0.85, extent=_extent(view), interpolation="nearest")
    ax.set_title(title, fontsize=8)
    return im


def _target_axes(ax, view: FieldsView, conf: np.ndarray, title: str) -> None:
    _image_axes(ax, view, alpha=0.35)
    ax.imshow(state_image(conf), alpha=0.85, extent=_extent(view), interpolation="nearest")
    c = state_counts(conf)
    ax.set_title(f"{title}\n{c['positive']} pos / {c['negative']} neg / {c['ignored']} ignored", fontsize=8)


def _scale_axes(ax, target: Sequence[np.ndarray], predicted: Sequence[np.ndarray], labels: Sequence[str]) -> None:
    top = 1.0
    for t, p, label, color in zip(target, predicted, labels, ("#2a9d2a", "#3060d0")):
        ok = np.isfinite(t)
        if ok.any():
            ax.scatter(t[ok], p[ok], s=10, color=color, label=label, alpha=0.8)
            top = max(top, float(np.nanmax(t[ok])), float(np.nanmax(p[ok])))
    ax.plot([0, 1.05 * top], [0, 1.05 * top], color="grey", linewidth=0.8, linestyle=":")
    ax.set_xlim(0, 1.05 * top)
    ax.set_ylim(0, 1.05 * top)
    ax.set_xlabel("target scale (px)", fontsize=7)
    ax.set_ylabel("predicted scale (px)", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.set_title("scale at positive cells", fontsize=8)
    if any(np.isfinite(t).any() for t in target):
        ax.legend(fontsize=6, loc="upper left")
    else:
        ax.text(0.5, 0.5, "no positive cells", ha="center", va="center", transform=ax.transAxes, fontsize=8)


def _zoom(ax, view: FieldsView, xs: Sequence[np.ndarray], ys: Sequence[np.ndarray]) -> bool:
    """Zoom the axes onto the points (with a margin of two cells); False when there are none."""
    x = np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1) for v in xs] or [np.zeros(0)])
    y = np.concatenate([np.asarray(v, dtype=np.float64).reshape(-1) for v in ys] or [np.zeros(0)])
    ok = np.isfinite(x) & np.isfinite(y)
    if not ok.any():
        return False
    h, w = view.image.shape[:2]
    margin = 2.0 * view.stride
    x0, x1 = max(-0.5, x[ok].min() - margin), min(w - 0.5, x[ok].max() + margin)
    y0, y1 = max(-0.5, y[ok].min() - margin), min(h - 0.5, y[ok].max() + margin)
    side = max(x1 - x0, y1 - y0, 4.0 * view.stride)
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    ax.set_xlim(cx - side / 2, cx + side / 2)
    ax.set_ylim(cy + side / 2, cy - side / 2)
    return True


def _arrows(ax, x0, y0, x1, y1, color: str, width: float = 0.004) -> None:
    if len(x0) == 0:
        return
    ax.quiver(x0, y0, x1 - x0, y1 - y0, angles="xy", scale_units="xy", scale=1, color=color, width=width,
              headwidth=4, headlength=5)


# ---- panels ----------------------------------------------------------------------------------------------
def _panel_figure(dpi: int):
    """The five-axes figure of a detail panel."""
    fig = _figure(17.0, 3.9, dpi)
    return fig, fig.subplots(1, 5)


def _input_axes(ax, view: FieldsView) -> None:
    """The input image with the sample's ignore regions."""
    _image_axes(ax, view)
    _ignore_regions(ax, view)


def _confidence_axes(fig, axes, view: FieldsView, t_conf: np.ndarray, p_conf: np.ndarray):
    """Axes 2-4 of a detail panel: the target with its mask, the predicted confidence (with a
    colour bar), the image under the vectors; returns the target-positive cells (i, j)."""
    _target_axes(axes[1], view, t_conf, "target: white pos, black neg, red ignored")
    im = _conf_axes(axes[2], view, p_conf, f"predicted confidence (max {np.nanmax(p_conf):.2f})")
    fig.colorbar(im, ax=axes[2], fraction=0.046, pad=0.02)
    _image_axes(axes[3], view, alpha=0.5)
    return np.nonzero(np.nan_to_num(t_conf, nan=0.0) > 0.5)


def render_cif_panel(view: FieldsView, k: int, path: str | Path, dpi: int = 80) -> Path:
    """The CIF detail panel of keypoint type k (see the module docstring)."""
    from matplotlib.patches import Circle

    km, s = view.model, view.stride
    name = km.keypoints[k]
    t_conf = view.targets.cif_conf[k]
    p_conf = view.cif[k, 0]
    fig, axes = _panel_figure(dpi)
    # 1: image with the ground truth of this type
    _input_axes(axes[0], view)
    col = _color(km.keypoint_colors[k])
    for a in view.sample.annotations:
        if a.visible[k]:
            axes[0].plot(a.keypoints[k, 0], a.keypoints[k, 1], "o", color=col, markeredgecolor="black", markersize=6)
    axes[0].set_title(f"input, ground truth '{name}'", fontsize=8)
    fig.suptitle(f"CIF '{name}' (type {k}): {view.description}", fontsize=9)
    # 2: target and mask; 3: prediction; 4: regression vectors over the image
    pi, pj = _confidence_axes(fig, axes, view, t_conf, p_conf)
    ax = axes[3]
    _arrows(ax, pj * s, pi * s, view.targets.cif_xy[k, 0, pi, pj], view.targets.cif_xy[k, 1, pi, pj], "#20c020")
    qi, qj = _confident_cells(p_conf)
    px, py = view.cif[k, 1, qi, qj], view.cif[k, 2, qi, qj]
    _arrows(ax, qj * s, qi * s, px, py, "#ff8c00")
    for x, y, b in zip(px, py, view.cif[k, 3, qi, qj]):
        ax.add_patch(Circle((x, y), float(b), fill=False, edgecolor="#ff8c00", linewidth=0.6, alpha=0.7))
    zoomed = _zoom(ax, view, [pj * s, view.targets.cif_xy[k, 0, pi, pj], qj * s, px],
                   [pi * s, view.targets.cif_xy[k, 1, pi, pj], qi * s, py])
    ax.set_title(f"regression{' (zoomed)' if zoomed else ''}: target (green, {len(pi)}) /\npredicted "
                 f"conf>{VECTOR_CONFIDENCE:g} (orange, {len(qi)}; circle = spread b)", fontsize=8)
    # 5: scales
    _scale_axes(axes[4], [view.targets.cif_scale[k, pi, pj]], [view.cif[k, 4, pi, pj]], ["keypoint scale"])
    fig.tight_layout()
    return _save(fig, path)


def render_caf_panel(view: FieldsView, b: int, path: str | Path, dpi: int = 80) -> Path:
    """The CAF detail panel of bone b (see the module docstring)."""
    km, s = view.model, view.stride
    ia, ib = km.bones[b]
    name = f"{km.keypoints[ia]} -> {km.keypoints[ib]}"
    t_conf = view.targets.caf_conf[b]
    p_conf = view.caf[b, 0]
    fig, axes = _panel_figure(dpi)
    _input_axes(axes[0], view)
    col = _color(km.bone_colors[b])
    for a in view.sample.annotations:
        ends = a.bone_ends
        if ends[ia] and ends[ib]:
            axes[0].plot(a.keypoints[[ia, ib], 0], a.keypoints[[ia, ib], 1], "-", color=col, linewidth=2.5)
    axes[0].set_title("input, ground truth bone", fontsize=8)
    fig.suptitle(f"CAF {name} (bone {b}): {view.description}", fontsize=9)
    pi, pj = _confidence_axes(fig, axes, view, t_conf, p_conf)
    ax = axes[3]
    cx, cy = pj * s, pi * s
    _arrows(ax, cx, cy, view.targets.caf_xy1[b, 0, pi, pj], view.targets.caf_xy1[b, 1, pi, pj], "#20c020")
    _arrows(ax, cx, cy, view.targets.caf_xy2[b, 0, pi, pj], view.targets.caf_xy2[b, 1, pi, pj], "#3070ff")
    qi, qj = _confident_cells(p_conf, limit=MAX_VECTORS // 2)
    _arrows(ax, qj * s, qi * s, view.caf[b, 1, qi, qj], view.caf[b, 2, qi, qj], "#ff8c00")
    _arrows(ax, qj * s, qi * s, view.caf[b, 3, qi, qj], view.caf[b, 4, qi, qj], "#e040e0")
    zoomed = _zoom(ax, view, [cx, view.targets.caf_xy1[b, 0, pi, pj], view.targets.caf_xy2[b, 0, pi, pj],
                              qj * s, view.caf[b, 1, qi, qj], view.caf[b, 3, qi, qj]],
                   [cy, view.targets.caf_xy1[b, 1, pi, pj], view.targets.caf_xy2[b, 1, pi, pj],
                    qi * s, view.caf[b, 2, qi, qj], view.caf[b, 4, qi, qj]])
    ax.set_title(f"to both ends{' (zoomed)' if zoomed else ''}: target (green/blue, {len(pi)}) /\npredicted "
                 f"conf>{VECTOR_CONFIDENCE:g} (orange/magenta, {len(qi)})", fontsize=8)
    _scale_axes(axes[4], [view.targets.caf_scale1[b, pi, pj], view.targets.caf_scale2[b, pi, pj]],
                [view.caf[b, 7, pi, pj], view.caf[b, 8, pi, pj]], [km.keypoints[ia], km.keypoints[ib]])
    fig.tight_layout()
    return _save(fig, path)


def render_overview(view: FieldsView, path: str | Path, kind: str = "cif", columns: int = 7,
                    indices: Sequence[int] | None = None, dpi: int = 80) -> Path:
    """Target-with-mask beside predicted confidence for every type ("cif") or bone ("caf"),
    drawn as one mosaic (tile pairs: target | prediction)."""
    import matplotlib

    km = view.model
    if kind == "cif":
        targets, preds = view.targets.cif_conf, view.cif[:, 0]
        names = list(km.keypoints)
    elif kind == "caf":
        targets, preds = view.targets.caf_conf, view.caf[:, 0]
        names = [f"{km.keypoints[a]}-{km.keypoints[b]}" for a, b in km.bones]
    else:
        raise ValueError(f"kind must be 'cif' or 'caf', not {kind!r}")
    idx = list(range(len(names))) if indices is None else list(indices)
    columns = max(1, min(columns, len(idx)))
    rows = max(1, math.ceil(len(idx) / columns))
    gh, gw = view.grid
    gap, label_h = max(1, gw // 10), max(3, gh // 4)
    cell_w, cell_h = 2 * gw + 3 * gap, gh + label_h + gap
    mosaic = np.ones((rows * cell_h, columns * cell_w, 3), dtype=np.float32)
    cmap = matplotlib.colormaps["viridis"]
    spots = []
    for n, f in enumerate(idx):
        r, c = divmod(n, columns)
        y0, x0 = r * cell_h + label_h, c * cell_w + gap
        mosaic[y0:y0 + gh, x0:x0 + gw] = state_image(targets[f])
        mosaic[y0:y0 + gh, x0 + gw + gap:x0 + 2 * gw + gap] = cmap(np.clip(np.nan_to_num(preds[f]), 0, 1))[..., :3]
        spots.append((x0 + gw + gap / 2, y0 - 0.5, f"{names[f]} ({np.nanmax(preds[f]):.2f})"))
    scale = 0.09 if gw < 40 else 0.05
    fig = _figure(max(6.0, columns * cell_w * scale), max(2.0, rows * cell_h * scale + 0.5), dpi)
    ax = fig.add_subplot(1, 1, 1)
    ax.imshow(mosaic, interpolation="nearest")
    ax.set_axis_off()
    for x, y, text in spots:
        ax.text(x, y, text, ha="center", va="bottom", fontsize=6)
    ax.set_title(f"{kind.upper()} {view.description}\neach pair: target (white pos, black neg, red ignored) | "
                 f"predicted confidence 0..1 (max in brackets)", fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _save(fig, path: str | Path) -> Path:
    return save_figure(fig, path)


def render_all(view: FieldsView, folder: str | Path, types: Sequence[int] | None = None,
               bones: Sequence[int] | None = None, overview: bool = True, dpi: int = 80) -> list[Path]:
    """Overviews plus one detail panel per selected type and bone (None: all) into `folder`."""
    folder = Path(folder)
    km = view.model
    out = []
    if overview:
        out.append(render_overview(view, folder / "overview_cif.png", "cif", dpi=dpi))
        if km.n_bones:
            out.append(render_overview(view, folder / "overview_caf.png", "caf", dpi=dpi))
    for k in (range(km.n_keypoints) if types is None else types):
        out.append(render_cif_panel(view, k, folder / f"cif_{k:02d}_{safe_name(km.keypoints[k])}.png", dpi=dpi))
    for b in (range(km.n_bones) if bones is None else bones):
        a, c = km.bones[b]
        out.append(render_caf_panel(view, b, folder / f"caf_{b:02d}_{safe_name(km.keypoints[a])}-"
                                                      f"{safe_name(km.keypoints[c])}.png", dpi=dpi))
    return out
