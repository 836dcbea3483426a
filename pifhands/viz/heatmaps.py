"""Heatmaps of a decoder threshold grid: seed (rows) x instance (columns) threshold, one panel per
keypoint threshold, one PNG per metric (rows as `pifhands.evaluation.grid.run_grid` makes them)."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from pifhands.viz.figure import new_figure, save_figure

#: metrics drawn as heatmaps, with their colour direction (True: higher is better)
HEATMAP_METRICS = {"AP": True, "AR": True, "duplicate_rate": False, "miss_rate": False}

_Key = tuple[float, float, float]


def tick_decimals(span: float, ticks: int = 5) -> int:
    """Decimals that tell `ticks` evenly spaced values over `span` apart (at least 2 for values in 0..1)."""
    step = span / max(1, ticks) if span > 0 else 0.01
    return max(0, math.ceil(-math.log10(step)))


def _percent_or_decimals(percent: bool, vmin: float = 0.0, vmax: float = 1.0):
    """A colour bar formatter: percent for rates, decimals otherwise, as many as the range needs
    for distinct ticks (never an offset)."""
    from matplotlib.ticker import FuncFormatter

    if percent:
        d = tick_decimals(100.0 * (vmax - vmin))
        return FuncFormatter(lambda v, _: f"{100 * v:.{d}f}")
    d = max(2, tick_decimals(vmax - vmin))
    return FuncFormatter(lambda v, _: f"{v:.{d}f}")


def _colour_range(values: Sequence[Any]) -> tuple[float, float]:
    """The colour scale's (vmin, vmax): the finite values with a margin, within [0, 1]."""
    finite = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    lo, hi = (min(finite), max(finite)) if finite else (0.0, 1.0)
    pad = max(0.05 * (hi - lo), 0.01)
    vmin, vmax = max(0.0, lo - pad), min(1.0, hi + pad)
    return (0.0, 1.0) if vmax <= vmin else (vmin, vmax)


def _label_cells(ax, grid: np.ndarray, metric: str, higher_better: bool, vmin: float, vmax: float) -> None:
    """Write each finite cell's value, white on dark and black on light colours."""
    for a in range(grid.shape[0]):
        for b in range(grid.shape[1]):
            v = grid[a, b]
            if np.isfinite(v):
                frac = (v - vmin) / (vmax - vmin)
                light = frac < 0.55 if higher_better else frac > 0.45
                txt = f"{100 * v:.1f}" if metric.endswith("rate") else f"{v:.3f}"
                ax.text(b, a, txt, ha="center", va="center", fontsize=7, color="white" if light else "black")


def _panel(ax, index: Mapping[_Key, Mapping[str, Any]], seeds: list[float], insts: list[float], k: float,
           metric: str, higher_better: bool, vmin: float, vmax: float, recommended: Mapping[str, Any] | None):
    """One keypoint threshold's seed x instance panel; returns the image for the colour bar."""
    from matplotlib.patches import Rectangle

    grid = np.array([[np.nan if index[(s, i, k)].get(metric) is None else float(index[(s, i, k)][metric])
                      for i in insts] for s in seeds])
    image = ax.imshow(grid, cmap="viridis" if higher_better else "magma_r", vmin=vmin, vmax=vmax, aspect="auto",
                      origin="lower")
    _label_cells(ax, grid, metric, higher_better, vmin, vmax)
    if recommended is not None and float(recommended["keypoint_threshold"]) == k:
        a = seeds.index(float(recommended["seed_threshold"]))
        b = insts.index(float(recommended["instance_threshold"]))
        ax.add_patch(Rectangle((b - 0.5, a - 0.5), 1, 1, fill=False, edgecolor="red", linewidth=2))
    ax.set_xticks(range(len(insts)))
    ax.set_xticklabels([f"{v:g}" for v in insts], fontsize=7)
    ax.set_yticks(range(len(seeds)))
    ax.set_yticklabels([f"{v:g}" for v in seeds], fontsize=7)
    ax.set_xlabel("instance threshold", fontsize=8)
    ax.set_title(f"keypoint threshold {k:g}", fontsize=8)
    return image


def plot_heatmaps(rows: Sequence[Mapping[str, Any]], folder: str | Path, prefix: str = "grid",
                  metrics: Mapping[str, bool] = HEATMAP_METRICS, recommended: Mapping[str, Any] | None = None,
                  title: str = "") -> list[Path]:
    """One PNG per metric: seed (rows) x instance (columns) threshold, one panel per keypoint threshold."""
    seeds = sorted({float(r["seed_threshold"]) for r in rows})
    insts = sorted({float(r["instance_threshold"]) for r in rows})
    kps = sorted({float(r["keypoint_threshold"]) for r in rows})
    index = {(float(r["seed_threshold"]), float(r["instance_threshold"]), float(r["keypoint_threshold"])): r
             for r in rows}
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for metric, higher_better in metrics.items():
        fig = new_figure(1.6 + (0.62 * len(insts) + 0.5) * len(kps), 1.6 + 0.42 * len(seeds),
                         layout="constrained")
        axes = fig.subplots(1, len(kps), squeeze=False)[0]
        vmin, vmax = _colour_range([index[(s, i, k)].get(metric) for s in seeds for i in insts for k in kps])
        image = None
        for ax, k in zip(axes, kps):
            image = _panel(ax, index, seeds, insts, k, metric, higher_better, vmin, vmax, recommended)
        axes[0].set_ylabel("seed threshold", fontsize=8)
        label = f"{metric} (%)" if metric.endswith("rate") else metric
        bar = fig.colorbar(image, ax=list(axes), shrink=0.9)
        bar.formatter = _percent_or_decimals(metric.endswith("rate"), vmin, vmax)
        bar.update_ticks()
        bar.set_label(label, fontsize=8)
        bar.ax.tick_params(labelsize=7)
        fig.suptitle(f"{title + ': ' if title else ''}{label}", fontsize=9)
        paths.append(save_figure(fig, folder / f"{prefix}_{metric}.png"))
    return paths
