"""Metric plots as PNG files: PCK curves and per-joint bars (matplotlib's Agg canvas, no display).

The figures are drawn on `matplotlib.figure.Figure` with an Agg canvas directly, so that importing
this module changes no global matplotlib state (backend, rcParams) of the caller.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

from pifhands.viz.figure import new_figure, save_figure


def _figure(width: float, height: float):
    return new_figure(width, height)


def _save(fig, path: str | Path) -> Path:
    return save_figure(fig, path, tight_layout=True)


def _clean(values: Sequence[float | None]) -> list[float]:
    return [math.nan if v is None else float(v) for v in values]


def plot_pck_curves(curves: Mapping[str, tuple[Sequence[float], Sequence[float | None]]], path: str | Path, *,
                    xlabel: str = "threshold", ylabel: str = "PCK", title: str = "",
                    percent: bool = True) -> Path:
    """One line per entry of `curves` (label -> (thresholds, values in 0..1)); returns the path."""
    fig = _figure(6.0, 4.2)
    ax = fig.add_subplot(1, 1, 1)
    scale = 100.0 if percent else 1.0
    for label, (x, y) in curves.items():
        yy = [v * scale for v in _clean(y)]
        ax.plot(list(x), yy, label=label, linewidth=2.0 if label.lower() in ("mean", "hands", "all") else 1.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"{ylabel} (%)" if percent else ylabel)
    ax.set_ylim(0, 100 if percent else 1.0)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    if len(curves) > 1:
        ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


def plot_per_joint(values: Mapping[str, float | None], path: str | Path, *, ylabel: str = "PCK",
                   title: str = "", percent: bool = True, reference: float | None = None) -> Path:
    """Bars of a per-joint metric (joint name -> value in 0..1; None bars are left empty)."""
    names = list(values)
    scale = 100.0 if percent else 1.0
    heights = [v * scale for v in _clean([values[n] for n in names])]
    fig = _figure(max(5.0, 0.32 * len(names) + 1.5), 4.2)
    ax = fig.add_subplot(1, 1, 1)
    xs = list(range(len(names)))
    ax.bar(xs, [0.0 if math.isnan(h) else h for h in heights], color="#4a7fb5")
    for x, h in zip(xs, heights):
        if math.isnan(h):
            ax.text(x, 1.0, "n/a", ha="center", va="bottom", fontsize=7, rotation=90)
    if reference is not None:
        ax.axhline(reference * scale, color="#c04040", linewidth=1.0, linestyle="--", label="mean")
        ax.legend(loc="lower right", fontsize=8)
    ax.set_xticks(xs)
    ax.set_xticklabels(names, rotation=70, ha="right", fontsize=8)
    ax.set_ylabel(f"{ylabel} (%)" if percent else ylabel)
    ax.set_ylim(0, 100 if percent else 1.0)
    ax.grid(True, axis="y", alpha=0.3)
    if title:
        ax.set_title(title)
    return _save(fig, path)
