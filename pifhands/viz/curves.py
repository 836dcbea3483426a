"""Training curves: the loss and AP figures of a run, and the per-term loss panels of `pifhands plot-log`.

The functions take plain series (x values and named y values); reading a training log and
picking its series is `pifhands.training.log`'s part.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from pifhands.viz.figure import new_figure, save_figure

#: titles of the panels of the entries logged beside the loss terms
EXTRA_TITLES = {"lr": "learning rate", "grad_norm": "gradient norm (before clipping)"}
#: validation metrics of the AP panel, with their line styles
AP_PANEL_STYLES = (("AP", "o-"), ("AR", "s--"), ("AP50", "^:"))


def moving_average(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average that ignores NaN (same length as `values`)."""
    if window <= 1 or len(values) == 0:
        return values
    ok = np.isfinite(values)
    v = np.where(ok, values, 0.0)
    kernel = np.ones(window)
    num = np.convolve(v, kernel, mode="same")
    den = np.convolve(ok.astype(np.float64), kernel, mode="same")
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, num / den, np.nan)


#: what the validation loss is measured on (it is not comparable with the training loss of crops)
VAL_LOSS_LABEL = "validation loss (whole images, no augmentation)"


def plot_training_loss(steps: Sequence[float], terms: Mapping[str, Sequence[float]], path: str | Path,
                       val_steps: Sequence[float] = (), val_loss: Sequence[float] | None = None) -> Path:
    """Every training loss term per step (`total` thick; augmented crops) and, in a panel of its
    own, the validation loss per epoch (whole images: another scale, so never on the same axes)."""
    fig = new_figure(12 if val_loss is not None else 8, 5)
    axes = fig.subplots(1, 2 if val_loss is not None else 1, squeeze=False).reshape(-1)
    ax = axes[0]
    for k, values in terms.items():
        ax.plot(steps, values, label=k, lw=2 if k == "total" else 1)
    ax.set_yscale("symlog")
    ax.set_xlabel("step")
    ax.set_ylabel("training loss (per image, augmented crops)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    if val_loss is not None:
        vax = axes[1]
        vax.plot(val_steps, val_loss, "ko-", label="val total")
        vax.set_xlabel("step")
        vax.set_ylabel(VAL_LOSS_LABEL)
        vax.set_title(VAL_LOSS_LABEL, fontsize=9)
        vax.grid(alpha=0.3)
    return save_figure(fig, path, tight_layout=True)


def plot_validation_ap(minutes: Sequence[float], metrics: Mapping[str, Sequence[float]], path: str | Path) -> Path:
    """Validation metrics (AP, AR, ...) against training minutes, on a 0..1 axis."""
    fig = new_figure(6, 4)
    ax = fig.subplots()
    for k, values in metrics.items():
        ax.plot(minutes, values, "o-", label=k)
    ax.set_xlabel("training minutes")
    ax.set_ylabel("OKS")
    ax.set_ylim(0, 1)
    ax.legend()
    ax.grid(alpha=0.3)
    return save_figure(fig, path, tight_layout=True)


def plot_loss_panels(x: np.ndarray, terms: Mapping[str, np.ndarray], path: str | Path, *, xlabel: str,
                     val_x: np.ndarray, val_terms: Mapping[str, np.ndarray],
                     extras: Mapping[str, np.ndarray] | None = None, ap: Mapping[str, np.ndarray] | None = None,
                     smooth: int | None = None, title: str = "", log_scale: bool = True) -> Path:
    """One panel per loss term (logged values thin, their moving average thick, validation dots), then
    one per extra entry (`lr`, `grad_norm`) and one for AP/AR when `ap` is given; one PNG.

    `smooth`: moving-average window in log records (default about 1/30 of the records; 1 = off).
    """
    extras = dict(extras or {})
    n_panels = len(terms) + len(extras) + (1 if ap else 0)
    cols = min(3, n_panels)
    rows = math.ceil(n_panels / cols)
    fig = new_figure(4.6 * cols, 3.2 * rows)
    axes = fig.subplots(rows, cols, squeeze=False).reshape(-1)
    for ax in axes[n_panels:]:
        ax.set_axis_off()
    window = smooth if smooth is not None else max(1, len(x) // 30)
    for ax, (term, y) in zip(axes, terms.items()):
        _term_panel(ax, term, x, y, val_x, val_terms.get(term), window, log_scale)
    k = len(terms)
    for name, y in extras.items():
        _extra_panel(axes[k], name, x, y)
        k += 1
    if ap:
        _ap_panel(axes[k], val_x, ap)
    for ax in axes[:n_panels]:
        ax.set_xlabel(xlabel, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    return save_figure(fig, path, tight_layout=True)


def _term_panel(ax, term: str, x: np.ndarray, y: np.ndarray, val_x: np.ndarray, val_y: np.ndarray | None,
                window: int, log_scale: bool) -> None:
    ax.plot(x, y, color="#7aa6d6", linewidth=0.7, label="train")
    if window > 1:
        ax.plot(x, moving_average(y, window), color="#1f4e8c", linewidth=1.8, label=f"train, mean of {window}")
    finite = y[np.isfinite(y)]
    if log_scale and len(finite) and finite.min() > 0:
        ax.set_yscale("log")
    ax.set_title(term, fontsize=9)
    handles, labels = ax.get_legend_handles_labels()
    if val_y is not None and np.isfinite(val_y).any():
        vax = ax.twinx()  # whole images, not crops: its own scale, on the right
        vax.plot(val_x, val_y, "ko", markersize=4, label="validation (whole images, right axis)")
        vax.tick_params(labelsize=7)
        h, lab = vax.get_legend_handles_labels()
        handles, labels = handles + h, labels + lab
    ax.legend(handles, labels, fontsize=6)


def _extra_panel(ax, name: str, x: np.ndarray, y: np.ndarray) -> None:
    ax.plot(x, y, color="#666666", linewidth=1.0)
    finite = y[np.isfinite(y)]
    if name == "grad_norm" and len(finite) and finite.min() > 0:
        ax.set_yscale("log")
    ax.set_title(EXTRA_TITLES.get(name, name), fontsize=9)


def _ap_panel(ax, val_x: np.ndarray, ap: Mapping[str, np.ndarray]) -> None:
    for key, style in AP_PANEL_STYLES:
        y = ap.get(key)
        if y is not None and np.isfinite(y).any():
            ax.plot(val_x, y, style, label=key)
    ax.set_ylim(0, 1)
    ax.set_title("validation OKS AP / AR", fontsize=9)
    ax.legend(fontsize=6)
